//! DICOM volumes in (CT, and DICONDE, the same encoding for industrial NDE): a folder of
//! one file per slice, or one multi-frame file, read with the dicom-rs crates
//! (`dicom-object` for the data sets, `dicom-pixeldata` for encapsulated pixel data).
//! Reading a volume is no METHOD.md step; this is where the pipeline's input comes from.
//!
//! The header pass reads every file up to its Pixel Data (never the pixels) and checks each
//! field below; the [`Decoder`] then writes one slice at a time into the cache, little
//! endian, x fastest, after the rescale. Tag numbers are those of PS3.6 (the data
//! dictionary); the module each field comes from is PS3.3's:
//! - **Transfer Syntax UID (0002,0010)**: native (Implicit VR Little Endian, Explicit VR
//!   Little and Big Endian), Deflated Explicit VR Little Endian, and the encapsulated
//!   syntaxes dicom-rs decodes in pure Rust: RLE Lossless, JPEG (baseline; extended and
//!   lossless as far as `jpeg-decoder` decodes them — a frame it cannot is an error naming
//!   the file and frame), JPEG 2000 and High-Throughput JPEG 2000 (`openjp2`, the Rust port
//!   of OpenJPEG). Any other (JPEG-LS, JPEG XL, MPEG, …) is refused with its name before any
//!   pixel is read: their decoders are C++ libraries (CharLS) or not built here.
//! - **Rows (0028,0010), Columns (0028,0011)** → x size Columns, y size Rows, equal in every
//!   file. **Number of Frames (0028,0008)** (Multi-frame module; 1 when absent).
//! - **Samples per Pixel (0028,0002)** = 1 and **Photometric Interpretation (0028,0004)**
//!   `MONOCHROME2` or `MONOCHROME1` (Image Pixel module); colour is refused. MONOCHROME1
//!   only says how to display the values (low is white), so its values are read as they
//!   are, like MONOCHROME2's: CT values, not grey levels.
//! - **Bits Allocated (0028,0100)** 8, 16 or 32; **Bits Stored (0028,0101)** ≤ it, with
//!   **High Bit (0028,0102)** = Bits Stored − 1; **Pixel Representation (0028,0103)** 0
//!   (unsigned) or 1 (two's complement). Bits above Bits Stored are masked off (they may
//!   hold overlays) and signed values are sign-extended from Bits Stored.
//! - **Rescale Slope (0028,1053), Rescale Intercept (0028,1052)** (CT Image module; in a
//!   multi-frame file, the Pixel Value Transformation Sequence (0028,9145) of the frame's
//!   functional groups): `stored · slope + intercept` is what is cached, so `ctmesh info`
//!   and the materials' values are in the rescaled units (HU). The cache type holds every
//!   rescaled value of the series exactly: the stored type when every slope is 1 and every
//!   intercept 0; else, with integer slopes and intercepts, the first of u8, i16, u16, i32
//!   that holds the range the Bits Stored allow; else f32.
//! - **Image Orientation (Patient) (0020,0037)** (Image Plane module; Plane Orientation
//!   Sequence (0020,9116) of a multi-frame file): must be the identity, row direction
//!   (1, 0, 0) and column direction (0, 1, 0) within 1e-4 (CONTRACT.md reads axis-aligned
//!   grids without a direction matrix). A tilted orientation is refused, and so is an
//!   axis-aligned one that permutes or flips the axes, each saying so.
//! - **Image Position (Patient) (0020,0032)** (Image Plane module; Plane Position Sequence
//!   (0020,9113) per frame): the centre of the slice's first voxel. Slices are ordered by
//!   it projected on the slice normal (row × column direction, here +z), not by file name or
//!   Instance Number; the first is the origin. Every slice must share x and y (within 1 %
//!   of a pixel: a sheared, gantry-tilted series is refused) and the steps along the
//!   normal must be equal within 1 % — a missing slice shows as a double step and is
//!   refused naming the two files around it, as are two slices at one position.
//! - **Pixel Spacing (0028,0030)** (Pixel Measures Sequence (0028,9110) in a multi-frame
//!   file): row spacing \ column spacing, i.e. y then x. The z spacing is the step between
//!   the slices' positions — **Slice Thickness (0018,0050) is not the spacing** and is
//!   ignored. A multi-frame file without per-frame positions takes its z step from
//!   **Spacing Between Slices (0018,0088)** and its first frame's position from the file's
//!   Image Position (Patient); a volume of one slice takes Spacing Between Slices, or 1.
//! - **Series Instance UID (0020,000E)**: a folder must hold one series.
//!
//! Units: patient coordinates are millimetres, so are spacing and origin. Float Pixel Data
//! (7FE0,0008) and Double Float Pixel Data (7FE0,0009) are refused.
//!
//! Memory: a native multi-frame file is never read whole — its Pixel Data is found once by
//! `dicom-parser`'s lazy reader and each frame is read from its offset. A file of one slice
//! is read whole (one slice). An encapsulated (compressed) multi-frame file is held in
//! memory compressed while its frames are decoded one at a time, and a deflated one
//! inflated: the dicom-rs decoders read from an in-memory object.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_encoding::TransferSyntaxIndex;
use dicom_encoding::transfer_syntax::Endianness;
use dicom_object::mem::InMemElement;
use dicom_object::{DefaultDicomObject, FileMetaTable, InMemDicomObject, OpenFileOptions, Tag};
use dicom_parser::StatefulDecode;
use dicom_parser::dataset::LazyDataToken;
use dicom_parser::dataset::lazy_read::LazyDataSetReader;
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;

use super::folder::file_name;
use super::{DType, Decoder, Endian, Payload, Source, VolumeError, VolumeInfo};

/// Tolerance of a direction cosine against the identity orientation.
const ORIENTATION_TOL: f64 = 1e-4;
/// Tolerance of the slices' x and y positions (in pixels) and of their steps along the
/// normal (relative to the mean step).
const POSITION_TOL: f64 = 1e-2;

/// The pixel layout every file of a volume must share.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Layout {
    rows: u32,
    cols: u32,
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
}

impl Layout {
    fn frame_bytes(&self) -> u64 {
        self.rows as u64 * self.cols as u64 * (self.bits_allocated / 8) as u64
    }

    /// The first difference from `expected`, as "Rows (0028,0010) 64, expected 65".
    fn mismatch(&self, expected: &Layout) -> Option<String> {
        let pairs = [
            ("Rows (0028,0010)", self.rows as i64, expected.rows as i64),
            (
                "Columns (0028,0011)",
                self.cols as i64,
                expected.cols as i64,
            ),
            (
                "Bits Allocated (0028,0100)",
                self.bits_allocated as i64,
                expected.bits_allocated as i64,
            ),
            (
                "Bits Stored (0028,0101)",
                self.bits_stored as i64,
                expected.bits_stored as i64,
            ),
            (
                "Pixel Representation (0028,0103)",
                self.signed as i64,
                expected.signed as i64,
            ),
        ];
        pairs
            .iter()
            .find(|(_, a, b)| a != b)
            .map(|(f, a, b)| format!("{f} {a}, expected {b}"))
    }

    /// The range of stored values Bits Stored allows.
    fn stored_range(&self) -> (f64, f64) {
        let b = self.bits_stored as i32;
        if self.signed {
            (-(2f64.powi(b - 1)), 2f64.powi(b - 1) - 1.0)
        } else {
            (0.0, 2f64.powi(b) - 1.0)
        }
    }
}

/// How a file's frames are reached.
#[derive(Clone, Debug)]
enum Frames {
    /// Native pixel data at `offset` in the file, frames one after the other.
    Native { offset: u64, big_endian: bool },
    /// Read the object and decode each frame with dicom-pixeldata.
    Decode,
}

/// One file of the volume, after its header pass.
#[derive(Clone, Debug)]
struct FileInfo {
    path: PathBuf,
    frames: Frames,
}

/// One slice of the volume: a frame of a file, where it lies and its rescale.
#[derive(Clone, Debug)]
struct Plane {
    file: usize,
    frame: u32,
    position: [f64; 3],
    slope: f64,
    intercept: f64,
}

/// What the header of one file says.
struct Header {
    layout: Layout,
    frames: Frames,
    series: Option<String>,
    orientation: [f64; 6],
    pixel_spacing: [f64; 2],
    spacing_between: Option<f64>,
    planes: Vec<Plane>,
}

/// Parses one DICOM file: a multi-frame volume, or a volume of one slice.
pub fn read_file(path: &Path) -> Result<Source, VolumeError> {
    read_series(path, &[path.to_path_buf()])
}

/// Parses the DICOM files `files` (a folder's) as one series.
pub fn read_folder(dir: &Path, files: &[PathBuf]) -> Result<Source, VolumeError> {
    read_series(dir, files)
}

fn read_series(source: &Path, files: &[PathBuf]) -> Result<Source, VolumeError> {
    let mut infos = Vec::with_capacity(files.len());
    let mut planes = Vec::new();
    let mut first: Option<(Header, PathBuf)> = None;
    for (n, path) in files.iter().enumerate() {
        let mut h = read_header(path, n)?;
        if let Some((f, fpath)) = &first {
            let fname = file_name(fpath);
            if let Some(diff) = h.layout.mismatch(&f.layout) {
                return Err(VolumeError::format(
                    path,
                    format!(
                        "{diff} like {fname} (every slice of a series must have the same size \
                         and sample type)"
                    ),
                ));
            }
            if h.series != f.series {
                return Err(VolumeError::field(
                    path,
                    "Series Instance UID (0020,000E)",
                    format!(
                        "{}, but {fname} is of series {}: a folder must hold one series",
                        h.series.as_deref().unwrap_or("(none)"),
                        f.series.as_deref().unwrap_or("(none)")
                    ),
                ));
            }
            check_same_orientation(path, &h.orientation, &f.orientation, &fname)?;
            let ps_tol = f.pixel_spacing.iter().map(|s| s * 1e-6).fold(0.0, f64::max);
            if (0..2).any(|a| (h.pixel_spacing[a] - f.pixel_spacing[a]).abs() > ps_tol) {
                return Err(VolumeError::field(
                    path,
                    "Pixel Spacing (0028,0030)",
                    format!(
                        "{:?}, but {fname} has {:?}: every slice must have the same",
                        h.pixel_spacing, f.pixel_spacing
                    ),
                ));
            }
        } else {
            check_orientation(path, &h.orientation)?;
        }
        planes.append(&mut h.planes);
        infos.push(FileInfo {
            path: path.clone(),
            frames: h.frames.clone(),
        });
        if first.is_none() {
            first = Some((h, path.clone()));
        }
    }
    let Some((f, _)) = first else {
        return Err(VolumeError::format(
            source,
            "the folder holds no DICOM file",
        ));
    };
    let names: Vec<String> = infos.iter().map(|i| file_name(&i.path)).collect();
    // Frames of a file are named as such only where the file has more than one.
    let mut frames_of = vec![0usize; infos.len()];
    for p in &planes {
        frames_of[p.file] += 1;
    }
    let label = |p: &Plane| {
        if frames_of[p.file] > 1 {
            format!("{} frame {}", names[p.file], p.frame)
        } else {
            names[p.file].clone()
        }
    };
    let (planes, dz) = order_planes(planes, f.pixel_spacing, f.spacing_between, label).map_err(
        |(file, message)| {
            VolumeError::field(
                &infos[file].path,
                "Image Position (Patient) (0020,0032)",
                message,
            )
        },
    )?;
    let dtype = cache_type(&f.layout, &planes);
    let origin = planes[0].position;
    let info = VolumeInfo {
        dims: [
            f.layout.cols as u64,
            f.layout.rows as u64,
            planes.len() as u64,
        ],
        dtype,
        spacing: [f.pixel_spacing[1], f.pixel_spacing[0], dz],
        origin,
    };
    Ok(Source {
        info,
        payload: Payload::Decoded {
            path: source.to_path_buf(),
            endian: Endian::Little,
            decoder: Box::new(DicomDecoder {
                files: infos,
                planes,
                layout: f.layout,
                dtype,
            }),
        },
    })
}

fn dicom_error(path: &Path, what: &str, e: impl std::fmt::Display) -> VolumeError {
    VolumeError::format(
        path,
        format!("{what}: not a readable DICOM file (truncated or corrupt?): {e}"),
    )
}

/// Reads the header of file number `n` (up to its Pixel Data) and checks every field.
fn read_header(path: &Path, n: usize) -> Result<Header, VolumeError> {
    let obj = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(path)
        .map_err(|e| dicom_error(path, "header", e))?;
    let ts_uid = obj.meta().transfer_syntax().to_string();
    let ts = TransferSyntaxRegistry.get(&ts_uid).ok_or_else(|| {
        VolumeError::field(
            path,
            "Transfer Syntax UID (0002,0010)",
            format!("unknown transfer syntax '{ts_uid}'"),
        )
    })?;
    if !ts.can_decode_all() {
        return Err(VolumeError::field(
            path,
            "Transfer Syntax UID (0002,0010)",
            format!(
                "{} ({ts_uid}) is not decoded by ctmesh (it reads native, deflated, RLE \
                 Lossless, JPEG and JPEG 2000 DICOM): convert the series, e.g. with \
                 `gdcmconv --raw`",
                ts.name()
            ),
        ));
    }
    for (tag, name) in [
        (tags::FLOAT_PIXEL_DATA, "Float Pixel Data (7FE0,0008)"),
        (
            tags::DOUBLE_FLOAT_PIXEL_DATA,
            "Double Float Pixel Data (7FE0,0009)",
        ),
    ] {
        if obj.get(tag).is_some() {
            return Err(VolumeError::field(
                path,
                name,
                "floating-point pixel data is refused: ctmesh reads integer Pixel Data (7FE0,0010)",
            ));
        }
    }
    let root: &InMemDicomObject = &obj;
    let int = |tag: Tag, name: &str, default: Option<u32>| -> Result<u32, VolumeError> {
        match root.get(tag) {
            None => default.ok_or_else(|| VolumeError::field(path, name, "missing")),
            Some(e) => e.to_int::<u32>().map_err(|_| {
                VolumeError::field(
                    path,
                    name,
                    format!("expected a non-negative integer, got {}", show(e)),
                )
            }),
        }
    };
    // Image Pixel module (PS3.3 C.7.6.3).
    let rows = int(tags::ROWS, "Rows (0028,0010)", None)?;
    let cols = int(tags::COLUMNS, "Columns (0028,0011)", None)?;
    let samples = int(
        tags::SAMPLES_PER_PIXEL,
        "Samples per Pixel (0028,0002)",
        Some(1),
    )?;
    if samples != 1 {
        return Err(VolumeError::field(
            path,
            "Samples per Pixel (0028,0002)",
            format!("{samples} refused: ctmesh reads one grey sample per pixel"),
        ));
    }
    let photometric = root
        .get(tags::PHOTOMETRIC_INTERPRETATION)
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    if photometric != "MONOCHROME2" && photometric != "MONOCHROME1" {
        return Err(VolumeError::field(
            path,
            "Photometric Interpretation (0028,0004)",
            format!("'{photometric}' refused: expected MONOCHROME2 or MONOCHROME1 (grey)"),
        ));
    }
    let bits_allocated = int(tags::BITS_ALLOCATED, "Bits Allocated (0028,0100)", None)?;
    if ![8, 16, 32].contains(&bits_allocated) {
        return Err(VolumeError::field(
            path,
            "Bits Allocated (0028,0100)",
            format!("{bits_allocated} refused: expected 8, 16 or 32"),
        ));
    }
    let bits_stored = int(
        tags::BITS_STORED,
        "Bits Stored (0028,0101)",
        Some(bits_allocated),
    )?;
    if bits_stored == 0 || bits_stored > bits_allocated {
        return Err(VolumeError::field(
            path,
            "Bits Stored (0028,0101)",
            format!("{bits_stored}: expected 1 to Bits Allocated ({bits_allocated})"),
        ));
    }
    let high_bit = int(
        tags::HIGH_BIT,
        "High Bit (0028,0102)",
        Some(bits_stored - 1),
    )?;
    if high_bit != bits_stored - 1 {
        return Err(VolumeError::field(
            path,
            "High Bit (0028,0102)",
            format!(
                "{high_bit} refused: expected Bits Stored − 1 = {} (values aligned to bit 0)",
                bits_stored - 1
            ),
        ));
    }
    let signed = match int(
        tags::PIXEL_REPRESENTATION,
        "Pixel Representation (0028,0103)",
        Some(0),
    )? {
        0 => false,
        1 => true,
        v => {
            return Err(VolumeError::field(
                path,
                "Pixel Representation (0028,0103)",
                format!("{v}: expected 0 (unsigned) or 1 (signed)"),
            ));
        }
    };
    let layout = Layout {
        rows,
        cols,
        bits_allocated: bits_allocated as u16,
        bits_stored: bits_stored as u16,
        signed,
    };
    if rows == 0 || cols == 0 {
        return Err(VolumeError::field(
            path,
            if rows == 0 {
                "Rows (0028,0010)"
            } else {
                "Columns (0028,0011)"
            },
            "expected a positive size, got 0",
        ));
    }
    // Multi-frame module (PS3.3 C.7.6.6).
    let frames = int(
        tags::NUMBER_OF_FRAMES,
        "Number of Frames (0028,0008)",
        Some(1),
    )?;
    if frames == 0 {
        return Err(VolumeError::field(
            path,
            "Number of Frames (0028,0008)",
            "expected a positive integer, got 0",
        ));
    }
    let series = root
        .get(tags::SERIES_INSTANCE_UID)
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim_end_matches(['\0', ' ']).to_string());

    // Multi-frame functional groups (PS3.3 C.7.6.16): per frame, then shared, then the
    // root data set (the Image Plane and CT Image modules of a single-frame file).
    let shared = first_item(root, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let per_frame = root
        .get(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items());
    let lookup = |frame: usize, seq: Tag, tag: Tag| -> Option<&InMemElement> {
        in_group(per_frame.and_then(|p| p.get(frame)), seq, tag)
            .or_else(|| in_group(shared, seq, tag))
            .or_else(|| root.get(tag))
    };
    let floats = |e: Option<&InMemElement>,
                  name: &str,
                  count: usize|
     -> Result<Option<Vec<f64>>, VolumeError> {
        let Some(e) = e else { return Ok(None) };
        match e.to_multi_float64() {
            Ok(v) if v.len() == count && v.iter().all(|x| x.is_finite()) => Ok(Some(v)),
            _ => Err(VolumeError::field(
                path,
                name,
                format!("expected {count} numbers, got {}", show(e)),
            )),
        }
    };
    const IOP: &str = "Image Orientation (Patient) (0020,0037)";
    const IPP: &str = "Image Position (Patient) (0020,0032)";
    const PS: &str = "Pixel Spacing (0028,0030)";
    let orientation = floats(
        lookup(
            0,
            tags::PLANE_ORIENTATION_SEQUENCE,
            tags::IMAGE_ORIENTATION_PATIENT,
        ),
        IOP,
        6,
    )?
    .ok_or_else(|| VolumeError::field(path, IOP, "missing"))?;
    let pixel_spacing = floats(
        lookup(0, tags::PIXEL_MEASURES_SEQUENCE, tags::PIXEL_SPACING),
        PS,
        2,
    )?
    .ok_or_else(|| VolumeError::field(path, PS, "missing"))?;
    if pixel_spacing.iter().any(|s| *s <= 0.0) {
        return Err(VolumeError::field(
            path,
            PS,
            format!("expected positive spacings, got {pixel_spacing:?}"),
        ));
    }
    let spacing_between = floats(
        lookup(
            0,
            tags::PIXEL_MEASURES_SEQUENCE,
            tags::SPACING_BETWEEN_SLICES,
        ),
        "Spacing Between Slices (0018,0088)",
        1,
    )?
    .map(|v| v[0].abs())
    .filter(|s| *s > 0.0);
    let mut planes = Vec::with_capacity(frames as usize);
    let per_frame_positions = per_frame.is_some_and(|p| {
        p.iter()
            .any(|g| first_item(g, tags::PLANE_POSITION_SEQUENCE).is_some())
    });
    for k in 0..frames as usize {
        if k > 0 {
            let o = floats(
                lookup(
                    k,
                    tags::PLANE_ORIENTATION_SEQUENCE,
                    tags::IMAGE_ORIENTATION_PATIENT,
                ),
                IOP,
                6,
            )?;
            if let Some(o) = o {
                check_same_orientation(
                    path,
                    &o,
                    &orientation,
                    &format!("frame 0 of {}", file_name(path)),
                )?;
            }
        }
        let position = if per_frame_positions || k == 0 {
            floats(
                lookup(
                    k,
                    tags::PLANE_POSITION_SEQUENCE,
                    tags::IMAGE_POSITION_PATIENT,
                ),
                IPP,
                3,
            )?
            .ok_or_else(|| {
                VolumeError::field(
                    path,
                    IPP,
                    if frames > 1 {
                        format!("missing for frame {k} (Plane Position Sequence (0020,9113))")
                    } else {
                        "missing".to_string()
                    },
                )
            })?
        } else {
            // No per-frame positions: frames follow the first along the normal, Spacing
            // Between Slices apart.
            let dz = spacing_between.ok_or_else(|| {
                VolumeError::field(
                    path,
                    IPP,
                    format!(
                        "{frames} frames without a position each (Plane Position Sequence \
                         (0020,9113)) and no Spacing Between Slices (0018,0088): the frames \
                         cannot be placed"
                    ),
                )
            })?;
            let p0 = &planes
                .first()
                .map(|p: &Plane| p.position)
                .unwrap_or([0.0; 3]);
            let nrm = normal(&orientation);
            (0..3).map(|a| p0[a] + k as f64 * dz * nrm[a]).collect()
        };
        let rescale = |tag: Tag, name: &str, default: f64| -> Result<f64, VolumeError> {
            Ok(floats(
                lookup(k, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE, tag),
                name,
                1,
            )?
            .map_or(default, |v| v[0]))
        };
        let slope = rescale(tags::RESCALE_SLOPE, "Rescale Slope (0028,1053)", 1.0)?;
        let intercept = rescale(
            tags::RESCALE_INTERCEPT,
            "Rescale Intercept (0028,1052)",
            0.0,
        )?;
        if slope == 0.0 {
            return Err(VolumeError::field(
                path,
                "Rescale Slope (0028,1053)",
                "expected a non-zero number, got 0",
            ));
        }
        planes.push(Plane {
            file: n,
            frame: k as u32,
            position: [position[0], position[1], position[2]],
            slope,
            intercept,
        });
    }
    let frames_access = if frames > 1 && ts.is_codec_free() {
        let offset = pixel_data_offset(path, &layout, frames, ts)?;
        Frames::Native {
            offset,
            big_endian: ts.endianness() == Endianness::Big,
        }
    } else {
        Frames::Decode
    };
    Ok(Header {
        layout,
        frames: frames_access,
        series,
        orientation: std::array::from_fn(|i| orientation[i]),
        pixel_spacing: [pixel_spacing[0], pixel_spacing[1]],
        spacing_between,
        planes,
    })
}

/// A value as a message shows it.
fn show(e: &InMemElement) -> String {
    e.to_str()
        .map(|s| format!("'{}'", s.trim()))
        .unwrap_or_else(|_| "a value of another type".into())
}

/// Attribute `tag` of the first item of sequence `seq` in the functional group `g`.
fn in_group(g: Option<&InMemDicomObject>, seq: Tag, tag: Tag) -> Option<&InMemElement> {
    first_item(g?, seq)?.get(tag)
}

fn first_item(obj: &InMemDicomObject, seq: Tag) -> Option<&InMemDicomObject> {
    obj.get(seq)?.items()?.first()
}

fn normal(o: &[f64]) -> [f64; 3] {
    let (r, c) = (&o[0..3], &o[3..6]);
    [
        r[1] * c[2] - r[2] * c[1],
        r[2] * c[0] - r[0] * c[2],
        r[0] * c[1] - r[1] * c[0],
    ]
}

/// Refuses any orientation but the identity, saying whether it is tilted or only permutes
/// or flips the axes.
fn check_orientation(path: &Path, o: &[f64; 6]) -> Result<(), VolumeError> {
    let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    if o.iter()
        .zip(identity)
        .all(|(a, b)| (a - b).abs() <= ORIENTATION_TOL)
    {
        return Ok(());
    }
    let axis_aligned = o.chunks(3).all(|d| {
        let big = d
            .iter()
            .filter(|v| (v.abs() - 1.0).abs() <= ORIENTATION_TOL)
            .count();
        let zero = d.iter().filter(|v| v.abs() <= ORIENTATION_TOL).count();
        big == 1 && zero == 2
    });
    let shown: Vec<String> = o.iter().map(|v| format!("{v}")).collect();
    let why = if axis_aligned {
        "the axes are permuted or flipped"
    } else {
        "a tilted (oblique) series is refused"
    };
    Err(VolumeError::field(
        path,
        "Image Orientation (Patient) (0020,0037)",
        format!(
            "{}: {why}: ctmesh reads axis-aligned grids, expected 1\\0\\0\\0\\1\\0 \
             (rows along +x, columns along +y); resample the series first",
            shown.join("\\")
        ),
    ))
}

fn check_same_orientation(
    path: &Path,
    o: &[f64],
    first: &[f64],
    first_name: &str,
) -> Result<(), VolumeError> {
    if o.iter()
        .zip(first)
        .any(|(a, b)| (a - b).abs() > ORIENTATION_TOL)
    {
        return Err(VolumeError::field(
            path,
            "Image Orientation (Patient) (0020,0037)",
            format!("{o:?}, but {first_name} has {first:?}: every slice must have the same"),
        ));
    }
    Ok(())
}

/// Orders the planes along the normal (+z) and finds their step. An error names the file
/// index of the plane at fault and says what is wrong, naming planes by `label`.
fn order_planes(
    mut planes: Vec<Plane>,
    pixel_spacing: [f64; 2],
    spacing_between: Option<f64>,
    label: impl Fn(&Plane) -> String,
) -> Result<(Vec<Plane>, f64), (usize, String)> {
    // The normal of the identity orientation is +z: the projection is the z coordinate.
    planes.sort_by(|a, b| a.position[2].total_cmp(&b.position[2]));
    let p0 = planes[0].position;
    let xy_tol = POSITION_TOL * pixel_spacing[0].min(pixel_spacing[1]);
    for p in &planes[1..] {
        if (0..2).any(|a| (p.position[a] - p0[a]).abs() > xy_tol) {
            return Err((
                p.file,
                format!(
                    "{} is at x, y = {}, {} but {} at {}, {}: a sheared (gantry-tilted) \
                     series is refused; resample it first",
                    label(p),
                    p.position[0],
                    p.position[1],
                    label(&planes[0]),
                    p0[0],
                    p0[1]
                ),
            ));
        }
    }
    if planes.len() == 1 {
        return Ok((planes, spacing_between.unwrap_or(1.0)));
    }
    let steps: Vec<f64> = planes
        .windows(2)
        .map(|w| w[1].position[2] - w[0].position[2])
        .collect();
    // The median step is the series' own: a missing slice is one step twice as long, found
    // against it whichever step it is.
    let mut sorted = steps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    for (w, &step) in planes.windows(2).zip(&steps) {
        let (a, b) = (&w[0], &w[1]);
        if step <= median.abs() * POSITION_TOL || median <= 0.0 {
            return Err((
                b.file,
                format!(
                    "{} and {} are both at z = {}: two slices at one position",
                    label(a),
                    label(b),
                    b.position[2]
                ),
            ));
        }
        if (step - median).abs() > median * POSITION_TOL {
            return Err((
                b.file,
                format!(
                    "uneven slice spacing: {} at z = {} is {step} mm after {} at z = {}, the \
                     other slices {median} mm apart{}",
                    label(b),
                    b.position[2],
                    label(a),
                    a.position[2],
                    if step > median {
                        " (a missing slice?)"
                    } else {
                        ""
                    }
                ),
            ));
        }
    }
    let n = planes.len();
    let dz = (planes[n - 1].position[2] - p0[2]) / (n - 1) as f64;
    Ok((planes, dz))
}

/// The type of the cache: one that holds every rescaled value exactly (module doc).
fn cache_type(layout: &Layout, planes: &[Plane]) -> DType {
    let stored = match (layout.bits_allocated, layout.signed) {
        (8, false) => DType::U8,
        (8, true) => DType::I8,
        (16, false) => DType::U16,
        (16, true) => DType::I16,
        (_, false) => DType::U32,
        (_, true) => DType::I32,
    };
    if planes.iter().all(|p| p.slope == 1.0 && p.intercept == 0.0) {
        return stored;
    }
    let integral = |v: f64| v.fract() == 0.0 && v.abs() < 2f64.powi(31);
    if !planes
        .iter()
        .all(|p| integral(p.slope) && integral(p.intercept))
    {
        return DType::F32;
    }
    let (lo, hi) = layout.stored_range();
    let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in planes {
        for v in [lo * p.slope + p.intercept, hi * p.slope + p.intercept] {
            min = min.min(v);
            max = max.max(v);
        }
    }
    let fits = |a: f64, b: f64| min >= a && max <= b;
    if fits(0.0, 255.0) {
        DType::U8
    } else if fits(-32768.0, 32767.0) {
        DType::I16
    } else if fits(0.0, 65535.0) {
        DType::U16
    } else if fits(-2147483648.0, 2147483647.0) {
        DType::I32
    } else {
        DType::F32
    }
}

/// Where the root data set's native Pixel Data starts in `path`, found by the lazy reader
/// without reading any value: after the meta group, each element's header is read and its
/// value skipped (sequences are entered, so an icon's Pixel Data inside one is not taken).
fn pixel_data_offset(
    path: &Path,
    layout: &Layout,
    frames: u32,
    ts: &dicom_encoding::TransferSyntax,
) -> Result<u64, VolumeError> {
    let err = |e: &dyn std::fmt::Display| dicom_error(path, "Pixel Data (7FE0,0010)", e);
    let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let len = file.metadata().map_err(|e| VolumeError::io(path, e))?.len();
    let mut r = BufReader::new(file);
    let mut pre = [0u8; 132];
    r.read_exact(&mut pre).map_err(|e| err(&e))?;
    if &pre[128..] == b"DICM" {
        r.seek(SeekFrom::Start(128)).map_err(|e| err(&e))?;
    } else {
        r.seek(SeekFrom::Start(0)).map_err(|e| err(&e))?;
    }
    FileMetaTable::from_reader(&mut r).map_err(|e| err(&e))?;
    let mut reader = LazyDataSetReader::new_with_ts(r, ts).map_err(|e| err(&e))?;
    let mut depth = 0i32;
    while let Some(token) = reader.advance() {
        let token = token.map_err(|e| err(&e))?;
        match token {
            LazyDataToken::SequenceStart { .. } | LazyDataToken::PixelSequenceStart => depth += 1,
            LazyDataToken::SequenceEnd => depth -= 1,
            LazyDataToken::LazyValue { header, decoder }
                if depth == 0 && header.tag == tags::PIXEL_DATA =>
            {
                let offset = decoder.position();
                let need = layout.frame_bytes() * frames as u64;
                let have = header.len.get().map(u64::from).unwrap_or(0);
                let found = have.min(len.saturating_sub(offset));
                if found < need {
                    return Err(VolumeError::Truncated {
                        path: path.to_path_buf(),
                        expected: need,
                        found,
                        at: format!(
                            " in Pixel Data (7FE0,0010) ({frames} frames of {}×{}, {} bits)",
                            layout.cols, layout.rows, layout.bits_allocated
                        ),
                    });
                }
                return Ok(offset);
            }
            other => other.skip().map_err(|e| err(&e))?,
        }
    }
    Err(VolumeError::field(
        path,
        "Pixel Data (7FE0,0010)",
        "missing: the file holds no image",
    ))
}

/// Writes the planes in order, rescaled into the cache type.
struct DicomDecoder {
    files: Vec<FileInfo>,
    planes: Vec<Plane>,
    layout: Layout,
    dtype: DType,
}

impl Decoder for DicomDecoder {
    fn decode(&mut self, out: &mut dyn Write) -> Result<(), VolumeError> {
        let frame_bytes = self.layout.frame_bytes() as usize;
        let mut raw = vec![0u8; frame_bytes];
        let mut samples = Vec::new();
        // The last object read whole, for the frames of one file decoded in turn.
        let mut held: Option<(usize, DefaultDicomObject)> = None;
        // The native multi-frame file last read from.
        let mut open: Option<(usize, File)> = None;
        for plane in &self.planes {
            let file = &self.files[plane.file];
            let path = &file.path;
            let big_endian = match &file.frames {
                Frames::Native { offset, big_endian } => {
                    if open.as_ref().is_none_or(|(n, _)| *n != plane.file) {
                        let f = File::open(path).map_err(|e| VolumeError::io(path, e))?;
                        open = Some((plane.file, f));
                    }
                    let (_, f) = open.as_mut().expect("just opened");
                    f.seek(SeekFrom::Start(
                        offset + plane.frame as u64 * frame_bytes as u64,
                    ))
                    .and_then(|_| f.read_exact(&mut raw))
                    .map_err(|e| dicom_error(path, &format!("frame {}", plane.frame), e))?;
                    *big_endian
                }
                Frames::Decode => {
                    if held.as_ref().is_none_or(|(n, _)| *n != plane.file) {
                        // The previous file's object goes before the next is read.
                        drop(held.take());
                        let obj = OpenFileOptions::new()
                            .open_file(path)
                            .map_err(|e| dicom_error(path, "Pixel Data (7FE0,0010)", e))?;
                        held = Some((plane.file, obj));
                    }
                    let (_, obj) = held.as_ref().expect("just read");
                    let what = format!("Pixel Data (7FE0,0010) frame {}", plane.frame);
                    let decoded = obj
                        .decode_pixel_data_frame(plane.frame)
                        .map_err(|e| dicom_error(path, &what, e))?;
                    let data = decoded.data();
                    if data.len() < frame_bytes {
                        return Err(VolumeError::Truncated {
                            path: path.clone(),
                            expected: frame_bytes as u64,
                            found: data.len() as u64,
                            at: format!(" in {what} after decoding"),
                        });
                    }
                    raw.copy_from_slice(&data[..frame_bytes]);
                    // dicom-rs hands decoded samples over in the host's byte order.
                    cfg!(target_endian = "big")
                }
            };
            convert(
                &raw,
                &self.layout,
                big_endian,
                plane,
                self.dtype,
                &mut samples,
            );
            out.write_all(&samples)
                .map_err(|e| VolumeError::io(path, e))?;
        }
        Ok(())
    }
}

/// The stored samples of one frame, masked to Bits Stored, sign-extended and rescaled, as
/// little-endian `dtype` bytes in `out`.
fn convert(
    raw: &[u8],
    layout: &Layout,
    big_endian: bool,
    plane: &Plane,
    dtype: DType,
    out: &mut Vec<u8>,
) {
    let size = (layout.bits_allocated / 8) as usize;
    let bs = layout.bits_stored as u32;
    let mask: u64 = if bs >= 64 { u64::MAX } else { (1u64 << bs) - 1 };
    let stored = |b: &[u8]| -> i64 {
        let mut v: u64 = 0;
        for n in 0..size {
            let byte = if big_endian { b[n] } else { b[size - 1 - n] };
            v = (v << 8) | byte as u64;
        }
        let v = v & mask;
        if layout.signed && v >> (bs - 1) & 1 == 1 {
            v as i64 - (1i64 << bs)
        } else {
            v as i64
        }
    };
    let identity = plane.slope == 1.0 && plane.intercept == 0.0;
    out.clear();
    out.reserve(raw.len() / size * dtype.size());
    for b in raw.chunks_exact(size) {
        let s = stored(b);
        let v = if identity {
            s as f64
        } else {
            s as f64 * plane.slope + plane.intercept
        };
        // The cache type holds every value exactly (cache_type), so these casts are exact.
        match dtype {
            DType::U8 => out.push(v as u8),
            DType::I8 => out.push(v as i8 as u8),
            DType::U16 => out.extend_from_slice(&(v as u16).to_le_bytes()),
            DType::I16 => out.extend_from_slice(&(v as i16).to_le_bytes()),
            DType::U32 => out.extend_from_slice(&(v as u32).to_le_bytes()),
            DType::I32 => out.extend_from_slice(&(v as i32).to_le_bytes()),
            DType::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
            DType::F64 => out.extend_from_slice(&v.to_le_bytes()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn name(p: &Plane) -> String {
        format!("IM{}", p.file)
    }

    fn plane(file: usize, z: f64) -> Plane {
        Plane {
            file,
            frame: 0,
            position: [-10.0, 5.0, z],
            slope: 1.0,
            intercept: 0.0,
        }
    }

    #[test]
    fn planes_are_ordered_along_the_normal_whatever_their_file_order() {
        let planes = vec![plane(0, 3.0), plane(1, 1.0), plane(2, 2.0), plane(3, 0.0)];
        let (p, dz) = order_planes(planes, [0.5, 0.5], None, name).unwrap();
        assert_eq!(p.iter().map(|p| p.file).collect::<Vec<_>>(), [3, 1, 2, 0]);
        assert_eq!(dz, 1.0);
    }

    #[test]
    fn a_gap_a_duplicate_and_a_shear_are_refused_naming_the_file() {
        let gap = vec![plane(0, 0.0), plane(1, 1.0), plane(2, 3.0), plane(3, 4.0)];
        let (file, m) = order_planes(gap, [0.5, 0.5], None, name).unwrap_err();
        assert_eq!(file, 2);
        assert!(m.contains("uneven") && m.contains("missing slice"), "{m}");
        let dup = vec![plane(0, 0.0), plane(1, 1.0), plane(2, 1.0)];
        let (_, m) = order_planes(dup, [0.5, 0.5], None, name).unwrap_err();
        assert!(m.contains("two slices at one position"), "{m}");
        let mut sheared = vec![plane(0, 0.0), plane(1, 1.0)];
        sheared[1].position[1] += 0.3;
        let (file, m) = order_planes(sheared, [0.5, 0.5], None, name).unwrap_err();
        assert_eq!(file, 1);
        assert!(m.contains("sheared"), "{m}");
    }

    #[test]
    fn one_slice_takes_spacing_between_slices_or_one() {
        assert_eq!(
            order_planes(vec![plane(0, 4.0)], [1.0; 2], Some(2.5), name)
                .unwrap()
                .1,
            2.5
        );
        assert_eq!(
            order_planes(vec![plane(0, 4.0)], [1.0; 2], None, name)
                .unwrap()
                .1,
            1.0
        );
    }

    #[test]
    fn tilted_and_permuted_orientations_are_refused_saying_which() {
        let p = Path::new("s.dcm");
        assert!(check_orientation(p, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).is_ok());
        assert!(check_orientation(p, &[0.99999, 0.0, 0.0, 0.0, 1.0, 0.00001]).is_ok());
        let c = 0.5f64.sqrt();
        let e = check_orientation(p, &[c, c, 0.0, -c, c, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("tilted") && e.contains("(0020,0037)"), "{e}");
        let e = check_orientation(p, &[0.0, 1.0, 0.0, 1.0, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("permuted or flipped"), "{e}");
        let e = check_orientation(p, &[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("permuted or flipped"), "{e}");
    }

    fn layout(bits_allocated: u16, bits_stored: u16, signed: bool) -> Layout {
        Layout {
            rows: 1,
            cols: 1,
            bits_allocated,
            bits_stored,
            signed,
        }
    }

    #[test]
    fn the_cache_type_holds_every_rescaled_value() {
        let with = |slope: f64, intercept: f64| Plane {
            slope,
            intercept,
            ..plane(0, 0.0)
        };
        let u12 = layout(16, 12, false);
        assert_eq!(cache_type(&u12, &[with(1.0, 0.0)]), DType::U16);
        assert_eq!(cache_type(&u12, &[with(1.0, -1024.0)]), DType::I16);
        assert_eq!(
            cache_type(&layout(16, 16, false), &[with(1.0, -1024.0)]),
            DType::I32
        );
        assert_eq!(cache_type(&u12, &[with(0.5, -1024.0)]), DType::F32);
        assert_eq!(
            cache_type(&layout(8, 8, false), &[with(1.0, 0.0)]),
            DType::U8
        );
        assert_eq!(
            cache_type(&layout(8, 8, true), &[with(1.0, 0.0)]),
            DType::I8
        );
        assert_eq!(
            cache_type(&layout(8, 7, false), &[with(2.0, 1.0)]),
            DType::U8
        );
        assert_eq!(
            cache_type(&layout(16, 16, true), &[with(1.0, 0.0), with(1.0, 1.0)]),
            DType::I32
        );
    }

    #[test]
    fn samples_are_masked_sign_extended_and_rescaled() {
        let p = Plane {
            slope: 2.0,
            intercept: -1000.0,
            ..plane(0, 0.0)
        };
        let mut out = Vec::new();
        // 12 bits stored, signed: 0x0FFF is -1; the high nibble (an overlay) is ignored.
        convert(
            &[0xFF, 0xFF, 0x05, 0x00],
            &layout(16, 12, true),
            false,
            &p,
            DType::I16,
            &mut out,
        );
        let v: Vec<i16> = out
            .chunks(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(v, [-1002, -990]);
        convert(
            &[0x00, 0x05],
            &layout(16, 16, false),
            true,
            &p,
            DType::F32,
            &mut out,
        );
        assert_eq!(f32::from_le_bytes([out[0], out[1], out[2], out[3]]), -990.0);
    }
}
