//! Volumes in: every format a CT volume reaches ctmesh in, behind one [`Volume`].
//!
//! A reader only parses its header and says where the voxels are ([`Source`]): either
//! uncompressed at an offset in a file ([`Payload::Mapped`]), which is memory-mapped and
//! never read whole, or behind a decoder ([`Payload::Decoded`]: gzip NRRD, compressed
//! MetaImage, TIFF), which is run once, streaming, into a raw cache file that is then
//! mapped. Either way the result is a [`MappedVolume`], so memory stays bounded by what the
//! pipeline reads at a time, whatever the volume size.
//!
//! Axis 0 is x and varies fastest, then y, then z. Voxel `(i,j,k)` has its centre at
//! `origin + (i·sx, j·sy, k·sz)` (CONTRACT.md).

pub mod cache;
pub mod dicom;
pub mod dtype;
pub mod folder;
pub mod images;
pub mod mapped;
pub mod metaimage;
pub mod nrrd;
pub mod raw;
pub mod skyscan;
pub mod tiff;
pub mod vendor;
pub mod writer;
pub mod zarr;

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::grid::Extent;
pub use dtype::{DType, Endian};
pub use mapped::MappedVolume;

/// What a volume is: its shape, voxel type and placement in space.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct VolumeInfo {
    pub dims: [u64; 3],
    pub dtype: DType,
    pub spacing: [f64; 3],
    pub origin: [f64; 3],
}

impl VolumeInfo {
    pub fn voxel_count(&self) -> u64 {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn byte_len(&self) -> u64 {
        self.voxel_count() * self.dtype.size() as u64
    }

    /// Physical position of voxel centre `p`.
    pub fn world(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + p[a] * self.spacing[a])
    }
}

/// Samples of a box in the form they were read: f32, or a volume's own 16-bit unsigned
/// samples ([`Volume::read_box_u16`]).
#[derive(Clone, Copy, Debug)]
pub enum Samples<'a> {
    F32(&'a [f32]),
    U16(&'a [u16]),
}

impl Samples<'_> {
    pub fn len(&self) -> usize {
        match self {
            Samples::F32(v) => v.len(),
            Samples::U16(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Any CT volume, read as f32 boxes.
pub trait Volume: Send + Sync {
    fn info(&self) -> &VolumeInfo;

    /// Fills `out` (length `ext.len()`, x fastest) with the voxels of `ext` as f32. `ext` may
    /// reach outside the volume: such voxels take the value of the nearest voxel inside
    /// (edge replication, METHOD.md "Bricks"). Every entry of `out` is written (callers
    /// reuse buffers without clearing them).
    fn read_box(&self, ext: &Extent, out: &mut [f32]);

    /// [`Volume::read_box`] in the volume's own 16-bit unsigned samples, for a volume that
    /// stores them (half the bytes of f32 for a stage that converts as it reads); `false`,
    /// with `out` untouched, for any other.
    fn read_box_u16(&self, ext: &Extent, out: &mut [u16]) -> bool {
        let _ = (ext, out);
        false
    }
}

/// A decoder that writes the voxels, x fastest, in the [`Source`]'s dtype and endianness.
pub trait Decoder: Send {
    /// Writes every voxel to `out`; must write exactly `info.byte_len()` bytes or fail.
    fn decode(&mut self, out: &mut dyn Write) -> Result<(), VolumeError>;
}

/// A decoder of a chunked format that writes disjoint runs of voxels (x fastest, in the
/// [`Source`]'s dtype and endianness) at their byte offsets in the volume.
pub trait BlockDecoder: Send {
    /// Writes every voxel once; the runs must add up to exactly `info.byte_len()` bytes.
    fn decode(&mut self, out: &mut cache::BlockWriter) -> Result<(), VolumeError>;
}

/// Where a reader found the voxels.
pub enum Payload {
    /// Uncompressed, contiguous from `offset` in `path`.
    Mapped {
        path: PathBuf,
        offset: u64,
        endian: Endian,
    },
    /// To be decoded into a cache file first; `path` names the data file in messages.
    Decoded {
        path: PathBuf,
        endian: Endian,
        decoder: Box<dyn Decoder>,
    },
    /// To be decoded block by block into a cache file first (a chunked format).
    Blocks {
        path: PathBuf,
        endian: Endian,
        decoder: Box<dyn BlockDecoder>,
    },
}

/// A parsed header.
pub struct Source {
    pub info: VolumeInfo,
    pub payload: Payload,
}

/// Flags that describe a headerless raw volume (`.raw`/`.vol`), and where to put caches.
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    pub dims: Option<[u64; 3]>,
    pub dtype: Option<DType>,
    pub spacing: Option<[f64; 3]>,
    pub origin: Option<[f64; 3]>,
    pub big_endian: bool,
    /// Folder for decoded caches; the system temporary folder when `None`.
    pub cache_dir: Option<PathBuf>,
}

/// Errors of the volume readers. Each names the file and the field at fault.
#[derive(Debug, thiserror::Error)]
pub enum VolumeError {
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source: a chain printer (`{:#}`) would say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: field '{field}': {message}")]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error(
        "{path}: data is shorter than the header says: expected {expected} bytes{at}, found {found}"
    )]
    Truncated {
        path: PathBuf,
        expected: u64,
        found: u64,
        /// e.g. " from offset 312"
        at: String,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("{flag}: {message}")]
    Flag { flag: String, message: String },
}

impl VolumeError {
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        VolumeError::Io {
            path: path.to_path_buf(),
            error,
        }
    }

    pub fn field(path: &Path, field: &str, message: impl Into<String>) -> Self {
        VolumeError::Field {
            path: path.to_path_buf(),
            field: field.to_string(),
            message: message.into(),
        }
    }

    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        VolumeError::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// The format an input path names, by its extension, or what a folder holds
/// ([`folder::classify`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Format {
    Nrrd,
    MetaImage,
    Tiff,
    TiffFolder,
    /// A folder of PNG, BMP or JPEG slices.
    ImageFolder(folder::SliceKind),
    /// One PNG, BMP or JPEG file: a volume of one slice.
    Image,
    Raw,
    Vgi,
    Pcr,
    Xtekct,
    /// A Bruker SkyScan reconstruction: its log.
    SkyScan(PathBuf),
    /// One DICOM file (multi-frame, or one slice).
    Dicom,
    /// A folder of DICOM files, one series.
    DicomFolder(Vec<PathBuf>),
    /// A Zarr array or OME-Zarr group (a folder).
    Zarr,
}

impl Format {
    pub fn of(path: &Path) -> Result<Format, VolumeError> {
        if path.is_dir() {
            return Ok(match folder::classify(path)? {
                folder::FolderKind::Zarr => Format::Zarr,
                folder::FolderKind::SkyScan { log } => Format::SkyScan(log),
                folder::FolderKind::Dicom { files } => Format::DicomFolder(files),
                folder::FolderKind::Slices {
                    kind: folder::SliceKind::Tiff,
                } => Format::TiffFolder,
                folder::FolderKind::Slices { kind } => Format::ImageFolder(kind),
            });
        }
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        Ok(match ext.as_str() {
            "nrrd" | "nhdr" => Format::Nrrd,
            "mha" | "mhd" => Format::MetaImage,
            "tif" | "tiff" => Format::Tiff,
            "raw" | "vol" => Format::Raw,
            "vgi" => Format::Vgi,
            "pcr" => Format::Pcr,
            "xtekct" => Format::Xtekct,
            "png" | "bmp" | "jpg" | "jpeg" => Format::Image,
            "log" => Format::SkyScan(path.to_path_buf()),
            "dcm" | "dicom" => Format::Dicom,
            _ if folder::has_dicm(path) => Format::Dicom,
            _ => {
                return Err(VolumeError::format(
                    path,
                    format!(
                        "unknown volume format '.{ext}': expected .nrrd, .nhdr, .mha, .mhd, .tif, .tiff, \
                         .raw, .vol, .vgi, .pcr, .xtekct, .dcm, a SkyScan .log, or a folder (of TIFF, \
                         PNG, BMP, JPEG or DICOM slices, a SkyScan reconstruction, a Zarr array)"
                    ),
                ));
            }
        })
    }
}

/// Parses the header of `path` without touching the voxels.
pub fn read_source(path: &Path, opts: &OpenOptions) -> Result<Source, VolumeError> {
    if !path.exists() {
        return Err(VolumeError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        ));
    }
    let source = match Format::of(path)? {
        Format::Nrrd => nrrd::read_header(path)?,
        Format::MetaImage => metaimage::read_header(path)?,
        Format::Tiff => tiff::read_multipage(path)?,
        Format::TiffFolder => tiff::read_folder(path)?,
        Format::Raw => raw::read_header(path, opts)?,
        Format::Vgi => vendor::read_vgi(path)?,
        Format::Pcr => vendor::read_pcr(path)?,
        Format::Xtekct => vendor::read_xtekct(path)?,
        Format::ImageFolder(kind) => images::read_folder(path, kind)?,
        Format::Image => {
            let dir = path.parent().unwrap_or(Path::new("."));
            images::read_slice_files(dir, vec![path.to_path_buf()])?
        }
        Format::SkyScan(log) => skyscan::read(&log)?,
        Format::Dicom => dicom::read_file(path)?,
        Format::DicomFolder(files) => dicom::read_folder(path, &files)?,
        Format::Zarr => zarr::read(path)?,
    };
    validate_info(path, &source.info)?;
    Ok(source)
}

/// Opens any supported volume: parses its header, then maps its data (decoding it into a
/// cache file first where it is compressed).
pub fn open(path: &Path, opts: &OpenOptions) -> Result<MappedVolume, VolumeError> {
    let source = read_source(path, opts)?;
    match source.payload {
        Payload::Mapped {
            path: data,
            offset,
            endian,
        } => MappedVolume::open(&data, offset, endian, source.info),
        Payload::Decoded {
            path: data,
            endian,
            mut decoder,
        } => {
            let file = cache::decode_to_cache(
                &data,
                &source.info,
                decoder.as_mut(),
                opts.cache_dir.as_deref(),
            )?;
            MappedVolume::from_cache(file, &data, endian, source.info)
        }
        Payload::Blocks {
            path: data,
            endian,
            mut decoder,
        } => {
            let file = cache::decode_blocks_to_cache(
                &data,
                &source.info,
                decoder.as_mut(),
                opts.cache_dir.as_deref(),
            )?;
            MappedVolume::from_cache(file, &data, endian, source.info)
        }
    }
}

fn validate_info(path: &Path, info: &VolumeInfo) -> Result<(), VolumeError> {
    if info.dims.contains(&0) {
        return Err(VolumeError::field(
            path,
            "dims",
            format!("every size must be positive, got {:?}", info.dims),
        ));
    }
    if info
        .dims
        .iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(d))
        .and_then(|n| n.checked_mul(8))
        .is_none()
    {
        return Err(VolumeError::field(
            path,
            "dims",
            format!("{:?} is too large", info.dims),
        ));
    }
    if let Some(s) = info.spacing.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(VolumeError::field(
            path,
            "spacing",
            format!("expected positive finite spacings, got {s}"),
        ));
    }
    if info.origin.iter().any(|o| !o.is_finite()) {
        return Err(VolumeError::field(
            path,
            "origin",
            format!("expected finite numbers, got {:?}", info.origin),
        ));
    }
    Ok(())
}
