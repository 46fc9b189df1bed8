//! TIFF volumes in: a multi-page file whose pages are the z slices, or a folder of 2D slices.
//! Reading a volume is no METHOD.md step; this is where the pipeline's input comes from.
//!
//! Both forms are read with the `tiff` crate, which decodes strips and tiles, uncompressed
//! or LZW, Deflate, PackBits (and the JPEG/fax codecs it also carries), with the horizontal
//! and floating-point predictors, in either byte order. ctmesh accepts grey pages of one
//! sample per pixel: 8/16/32-bit unsigned or signed integers, 32- or 64-bit floats. RGB,
//! palette and multi-sample pages, other bit depths (1, 12, …), 16-bit floats and 64-bit
//! integers are refused with a message naming the page. (The crate inverts WhiteIsZero
//! pages, so such a page reads as it is displayed.)
//!
//! The header pass ([`read_multipage`], [`read_folder`]) reads the image file directories
//! only: the first page's shape and sample type, then every other page (or every slice
//! file's first directory), so a page or slice of another size or type is an error naming
//! it before any voxel is decoded: `slice0007.tif: width 64, expected 65 like
//! slice0000.tif`. The [`Decoder`] then decodes one page at a time (memory: one slice),
//! checks each page again, and writes its voxels little endian, x fastest.
//!
//! A folder is every regular `*.tif`/`*.tiff` file in it (extension in any case; names
//! starting with `.` are skipped), in natural order (`slice2` before `slice10`, via
//! `alphanumeric-sort`); each must hold exactly one page.
//!
//! Placement: origin 0; spacing 1 unless the (first) page carries ImageJ metadata, an
//! `ImageDescription` starting `ImageJ=`. Of it, ctmesh honours:
//! - `spacing=` → z spacing;
//! - `unit=` (other than `pixel`) → XResolution and YResolution, pixels per unit, give
//!   x and y spacing as their reciprocals (ImageJ's calibration; without `unit=` those tags
//!   are usually a print resolution and are ignored);
//! - `images=` → must match the pages found, except for ImageJ's own layout of stacks over
//!   4 GiB: one directory, uncompressed contiguous strips, the other `images − 1` slices
//!   following the first, which is then memory-mapped directly ([`Payload::Mapped`]);
//! - `channels=` or `frames=` above 1 → refused (the pages would not all be z slices).

use std::collections::HashMap;
use std::ffi::OsStr;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};

use tiff::decoder::ifd::Value;
use tiff::decoder::{Decoder as TiffReader, DecodingResult, DecodingSampleType, Limits};
use tiff::tags::{ByteOrder, Tag};
use tiff::{ColorType, TiffError};

use super::folder::{SliceKind, file_name, list_files};
use super::{DType, Decoder, Endian, Payload, Source, VolumeError, VolumeInfo};

type Reader = TiffReader<BufReader<File>>;

/// What every page of a volume must share.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PageShape {
    width: u32,
    height: u32,
    dtype: DType,
}

impl PageShape {
    fn byte_len(&self) -> usize {
        self.width as usize * self.height as usize * self.dtype.size()
    }

    /// The first difference from `expected`, as "width 64, expected 65".
    fn mismatch(&self, expected: &PageShape) -> Option<String> {
        if self.width != expected.width {
            Some(format!("width {}, expected {}", self.width, expected.width))
        } else if self.height != expected.height {
            Some(format!(
                "height {}, expected {}",
                self.height, expected.height
            ))
        } else if self.dtype != expected.dtype {
            Some(format!(
                "sample type {}, expected {}",
                self.dtype, expected.dtype
            ))
        } else {
            None
        }
    }
}

/// Parses the header of a multi-page TIFF: one page per z slice.
pub fn read_multipage(path: &Path) -> Result<Source, VolumeError> {
    let mut tif = open(path, "page 0")?;
    let first = page_shape(&mut tif, path, "page 0")?;
    let meta = ImageJ::of(&mut tif);
    meta.check_single_channel(path)?;
    let mut pages = 1u64;
    while tif.more_images() {
        let what = format!("page {pages}");
        tif.next_image().map_err(|e| tiff_error(path, &what, e))?;
        let shape = page_shape(&mut tif, path, &what)?;
        if let Some(diff) = shape.mismatch(&first) {
            return Err(VolumeError::format(
                path,
                format!(
                    "{what}: {diff} like page 0 (every page must have the same size and sample type)"
                ),
            ));
        }
        pages += 1;
    }
    let info = |nz: u64| VolumeInfo {
        dims: [first.width as u64, first.height as u64, nz],
        dtype: first.dtype,
        spacing: meta.spacing,
        origin: [0.0; 3],
    };
    if let Some(images) = meta.images
        && images != pages
    {
        if pages == 1 && images > 1 {
            let mut tif = open(path, "page 0")?;
            let (offset, endian) = contiguous_strips(&mut tif, path, &first, images)?;
            return Ok(Source {
                info: info(images),
                payload: Payload::Mapped {
                    path: path.to_path_buf(),
                    offset,
                    endian,
                },
            });
        }
        return Err(VolumeError::field(
            path,
            "ImageDescription",
            format!("ImageJ says images={images}, but the file has {pages} pages"),
        ));
    }
    Ok(Source {
        info: info(pages),
        payload: Payload::Decoded {
            path: path.to_path_buf(),
            endian: Endian::Little,
            decoder: Box::new(PagesDecoder {
                path: path.to_path_buf(),
                shape: first,
                pages,
            }),
        },
    })
}

/// Parses a folder of 2D TIFF slices, checking each slice's first directory.
pub fn read_folder(dir: &Path) -> Result<Source, VolumeError> {
    read_slice_files(dir, list_slices(dir)?)
}

/// Parses the 2D TIFF slices `slices` of `dir`, in that order (a folder's, or the ones a
/// SkyScan log names), checking each slice's first directory.
pub fn read_slice_files(dir: &Path, slices: Vec<PathBuf>) -> Result<Source, VolumeError> {
    let Some(first_path) = slices.first() else {
        return Err(VolumeError::format(
            dir,
            "the folder holds no TIFF slice (*.tif, *.tiff)",
        ));
    };
    let mut tif = open(first_path, "first page")?;
    let first = page_shape(&mut tif, first_path, "first page")?;
    let meta = ImageJ::of(&mut tif);
    meta.check_single_channel(first_path)?;
    check_one_page(&tif, first_path)?;
    let first_name = file_name(first_path);
    for slice in &slices[1..] {
        let mut tif = open(slice, "first page")?;
        let shape = page_shape(&mut tif, slice, "first page")?;
        if let Some(diff) = shape.mismatch(&first) {
            return Err(VolumeError::format(
                slice,
                format!(
                    "{diff} like {first_name} (every slice of a folder must have the same size and sample type)"
                ),
            ));
        }
        check_one_page(&tif, slice)?;
    }
    let info = VolumeInfo {
        dims: [first.width as u64, first.height as u64, slices.len() as u64],
        dtype: first.dtype,
        spacing: meta.spacing,
        origin: [0.0; 3],
    };
    Ok(Source {
        info,
        payload: Payload::Decoded {
            path: dir.to_path_buf(),
            endian: Endian::Little,
            decoder: Box::new(FolderDecoder {
                slices,
                shape: first,
            }),
        },
    })
}

/// Decodes the pages of one multi-page file in order.
struct PagesDecoder {
    path: PathBuf,
    shape: PageShape,
    pages: u64,
}

impl Decoder for PagesDecoder {
    fn decode(&mut self, out: &mut dyn Write) -> Result<(), VolumeError> {
        let mut tif = open(&self.path, "page 0")?;
        let mut buf = DecodingResult::U8(Vec::new());
        for k in 0..self.pages {
            let what = format!("page {k}");
            if k > 0 {
                tif.next_image()
                    .map_err(|e| tiff_error(&self.path, &what, e))?;
            }
            let shape = page_shape(&mut tif, &self.path, &what)?;
            if let Some(diff) = shape.mismatch(&self.shape) {
                return Err(VolumeError::format(
                    &self.path,
                    format!("{what}: {diff} like page 0"),
                ));
            }
            write_page(&mut tif, &mut buf, &shape, &self.path, &what, out)?;
        }
        Ok(())
    }
}

/// Decodes the first page of each slice file in order.
struct FolderDecoder {
    slices: Vec<PathBuf>,
    shape: PageShape,
}

impl Decoder for FolderDecoder {
    fn decode(&mut self, out: &mut dyn Write) -> Result<(), VolumeError> {
        let mut buf = DecodingResult::U8(Vec::new());
        for slice in &self.slices {
            let mut tif = open(slice, "first page")?;
            let shape = page_shape(&mut tif, slice, "first page")?;
            if let Some(diff) = shape.mismatch(&self.shape) {
                return Err(VolumeError::format(
                    slice,
                    format!("{diff} like the first slice"),
                ));
            }
            write_page(&mut tif, &mut buf, &shape, slice, "first page", out)?;
        }
        Ok(())
    }
}

/// Decodes the current page into `buf` (reused across pages) and writes it little endian.
fn write_page(
    tif: &mut Reader,
    buf: &mut DecodingResult,
    shape: &PageShape,
    path: &Path,
    what: &str,
    out: &mut dyn Write,
) -> Result<(), VolumeError> {
    tif.read_image_to_buffer(buf)
        .map_err(|e| tiff_error(path, what, e))?;
    let mut view = buf.as_buffer(0);
    let bytes = view.as_bytes_mut();
    let need = shape.byte_len();
    if bytes.len() < need {
        return Err(VolumeError::format(
            path,
            format!("{what}: decoded to {} bytes, expected {need}", bytes.len()),
        ));
    }
    let bytes = &mut bytes[..need];
    // The crate hands samples over in the host's byte order; the cache is little endian.
    if cfg!(target_endian = "big") {
        bytes
            .chunks_exact_mut(shape.dtype.size())
            .for_each(<[u8]>::reverse);
    }
    out.write_all(bytes).map_err(|e| VolumeError::io(path, e))
}

fn open(path: &Path, what: &str) -> Result<Reader, VolumeError> {
    let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let mut limits = Limits::default();
    // One decoded page is the memory bound by design; a slice of a large scan can pass the
    // crate's 256 MiB default.
    limits.decoding_buffer_size = usize::MAX;
    limits.ifd_value_size = 64 << 20;
    Ok(TiffReader::new(BufReader::new(file))
        .map_err(|e| tiff_error(path, what, e))?
        .with_limits(limits))
}

fn tiff_error(path: &Path, what: &str, e: TiffError) -> VolumeError {
    let hint = match e {
        TiffError::IoError(_) => " (truncated or corrupt file?)",
        _ => "",
    };
    VolumeError::format(path, format!("{what}: not a readable TIFF{hint}: {e}"))
}

/// The shape and voxel type of the current page, refusing anything but one grey sample.
fn page_shape(tif: &mut Reader, path: &Path, what: &str) -> Result<PageShape, VolumeError> {
    let err = |m: String| VolumeError::format(path, format!("{what}: {m}"));
    let (width, height) = tif.dimensions().map_err(|e| tiff_error(path, what, e))?;
    let color = tif.colortype().map_err(|e| tiff_error(path, what, e))?;
    let bits = match color {
        ColorType::Gray(bits) => bits,
        ColorType::RGB(_) | ColorType::RGBA(_) | ColorType::YCbCr(_) => {
            return Err(err(format!(
                "{color:?} colour page refused: ctmesh reads one grey sample per pixel \
                 (convert the stack to greyscale first)"
            )));
        }
        ColorType::Palette(_) => {
            return Err(err(
                "palette (indexed colour) page refused: ctmesh reads grey values".into(),
            ));
        }
        ColorType::Multiband { num_samples, .. } => {
            return Err(err(format!(
                "{num_samples} samples per pixel refused: ctmesh reads one grey sample per pixel"
            )));
        }
        other => {
            return Err(err(format!(
                "{other:?} page refused: ctmesh reads one grey sample per pixel"
            )));
        }
    };
    let layout = tif
        .image_buffer_layout()
        .map_err(|e| tiff_error(path, what, e))?;
    let dtype = match layout.sample_type {
        Some(DecodingSampleType::U8) => DType::U8,
        Some(DecodingSampleType::I8) => DType::I8,
        Some(DecodingSampleType::U16) => DType::U16,
        Some(DecodingSampleType::I16) => DType::I16,
        Some(DecodingSampleType::U32) => DType::U32,
        Some(DecodingSampleType::I32) => DType::I32,
        Some(DecodingSampleType::F32) => DType::F32,
        Some(DecodingSampleType::F64) => DType::F64,
        other => {
            return Err(err(format!(
                "sample type {other:?} ({bits} bits, {:?}) refused: expected 8/16/32-bit \
                 integers or 32/64-bit floats",
                layout.sample_format
            )));
        }
    };
    if bits as usize != 8 * dtype.size() {
        return Err(err(format!(
            "{bits} bits per sample refused: expected 8, 16, 32 or 64"
        )));
    }
    Ok(PageShape {
        width,
        height,
        dtype,
    })
}

fn check_one_page(tif: &Reader, slice: &Path) -> Result<(), VolumeError> {
    if tif.more_images() {
        return Err(VolumeError::format(
            slice,
            "holds more than one page: a folder of slices needs one 2D image per file \
             (open a multi-page file by its own name)",
        ));
    }
    Ok(())
}

/// For ImageJ's layout of stacks over 4 GiB (one directory, the slices stored one after the
/// other): where the voxels start, after checking the first page is stored so.
fn contiguous_strips(
    tif: &mut Reader,
    path: &Path,
    shape: &PageShape,
    images: u64,
) -> Result<(u64, Endian), VolumeError> {
    let refuse = |why: &str| {
        VolumeError::field(
            path,
            "ImageDescription",
            format!(
                "ImageJ says images={images} but the file has one page, and {why}, so the other \
                 slices cannot be located"
            ),
        )
    };
    let tag = |tif: &mut Reader, t: Tag| tif.find_tag_unsigned::<u64>(t).ok().flatten();
    if tag(tif, Tag::Compression).unwrap_or(1) != 1 {
        return Err(refuse("the page is compressed"));
    }
    if tag(tif, Tag::TileWidth).is_some() {
        return Err(refuse("the page is tiled"));
    }
    if tag(tif, Tag::Predictor).unwrap_or(1) != 1 {
        return Err(refuse("the page uses a predictor"));
    }
    let vec = |tif: &mut Reader, t: Tag| tif.find_tag_unsigned_vec::<u64>(t).ok().flatten();
    let (Some(offsets), Some(counts)) =
        (vec(tif, Tag::StripOffsets), vec(tif, Tag::StripByteCounts))
    else {
        return Err(refuse("its strips are not listed"));
    };
    if offsets.is_empty() || offsets.len() != counts.len() {
        return Err(refuse("its strip tables disagree"));
    }
    let contiguous = offsets
        .windows(2)
        .zip(&counts)
        .all(|(w, &c)| w[0].checked_add(c) == Some(w[1]));
    let total: u64 = counts.iter().sum();
    if !contiguous || total != shape.byte_len() as u64 {
        return Err(refuse("its strips are not one contiguous slice"));
    }
    let endian = match tif.byte_order() {
        ByteOrder::LittleEndian => Endian::Little,
        ByteOrder::BigEndian => Endian::Big,
    };
    Ok((offsets[0], endian))
}

/// What ctmesh takes from an ImageJ `ImageDescription` (see the module doc).
#[derive(Clone, Debug, PartialEq)]
struct ImageJ {
    spacing: [f64; 3],
    images: Option<u64>,
    channels: u64,
    frames: u64,
}

impl ImageJ {
    fn of(tif: &mut Reader) -> ImageJ {
        let desc = match tif.find_tag(Tag::ImageDescription) {
            Ok(Some(Value::Ascii(s))) => Some(s),
            _ => None,
        };
        let res = |tif: &mut Reader, t: Tag| match tif.find_tag(t) {
            Ok(Some(v)) => rational(v),
            _ => None,
        };
        let xres = res(tif, Tag::XResolution);
        let yres = res(tif, Tag::YResolution);
        ImageJ::parse(desc.as_deref(), xres, yres)
    }

    /// From the description and XResolution/YResolution (pixels per unit).
    fn parse(desc: Option<&str>, xres: Option<f64>, yres: Option<f64>) -> ImageJ {
        let mut meta = ImageJ {
            spacing: [1.0; 3],
            images: None,
            channels: 1,
            frames: 1,
        };
        let Some(desc) = desc.filter(|d| d.starts_with("ImageJ=")) else {
            return meta;
        };
        let fields: HashMap<&str, &str> = desc
            .lines()
            .filter_map(|l| l.split_once('='))
            .map(|(k, v)| (k.trim(), v.trim()))
            .collect();
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let unit = fields.get("unit").copied().unwrap_or("");
        if !unit.is_empty()
            && !unit.eq_ignore_ascii_case("pixel")
            && let Some(x) = xres.filter(|r| positive(*r))
        {
            meta.spacing[0] = 1.0 / x;
            meta.spacing[1] = 1.0 / yres.filter(|r| positive(*r)).unwrap_or(x);
        }
        if let Some(z) = fields.get("spacing").and_then(|s| s.parse::<f64>().ok()) {
            // ImageJ writes a negative spacing for inverted stacks; its size is the spacing.
            if positive(z.abs()) {
                meta.spacing[2] = z.abs();
            }
        }
        let count = |k: &str| fields.get(k).and_then(|s| s.parse::<u64>().ok());
        meta.images = count("images");
        meta.channels = count("channels").unwrap_or(1);
        meta.frames = count("frames").unwrap_or(1);
        meta
    }

    fn check_single_channel(&self, path: &Path) -> Result<(), VolumeError> {
        for (name, n) in [("channels", self.channels), ("frames", self.frames)] {
            if n > 1 {
                return Err(VolumeError::field(
                    path,
                    "ImageDescription",
                    format!(
                        "ImageJ hyperstack with {name}={n} refused: ctmesh reads one channel \
                         and one time point, every page a z slice"
                    ),
                ));
            }
        }
        Ok(())
    }
}

fn rational(v: Value) -> Option<f64> {
    match v {
        Value::Rational(n, d) if d != 0 => Some(n as f64 / d as f64),
        Value::Float(f) => Some(f as f64),
        Value::Double(f) => Some(f),
        Value::List(mut l) if l.len() == 1 => l.pop().and_then(rational),
        _ => None,
    }
}

/// Every regular `*.tif`/`*.tiff` file of `dir` (not hidden), in natural order.
fn list_slices(dir: &Path) -> Result<Vec<PathBuf>, VolumeError> {
    list_files(dir, is_tiff_name)
}

fn is_tiff_name(name: &OsStr) -> bool {
    SliceKind::of_name(name) == Some(SliceKind::Tiff)
}

#[cfg(test)]
mod tests {
    use super::super::folder::natural_cmp;
    use super::*;

    fn sorted(names: &[&str]) -> Vec<String> {
        let mut v: Vec<&OsStr> = names.iter().map(OsStr::new).collect();
        v.sort_by(|a, b| natural_cmp(Some(a), Some(b)));
        v.iter().map(|s| s.to_string_lossy().into_owned()).collect()
    }

    #[test]
    fn natural_order_puts_slice2_before_slice10() {
        let names = [
            "slice10.tif",
            "slice2.tif",
            "slice1.tif",
            "slice12.tif",
            "slice11.tif",
        ];
        assert_eq!(
            sorted(&names),
            [
                "slice1.tif",
                "slice2.tif",
                "slice10.tif",
                "slice11.tif",
                "slice12.tif"
            ]
        );
    }

    #[test]
    fn natural_order_handles_zero_padding_prefixes_and_ties() {
        // Zero-padded names keep their order; names differing only in padding are ordered
        // deterministically whichever comes first in the listing.
        let a = sorted(&["img_0010.tif", "img_0009.tif", "img_0100.tif"]);
        assert_eq!(a, ["img_0009.tif", "img_0010.tif", "img_0100.tif"]);
        let b = sorted(&["s01.tif", "s1.tif"]);
        let c = sorted(&["s1.tif", "s01.tif"]);
        assert_eq!(b, c);
        // The prefix decides before the number does.
        let d = sorted(&["b2.tif", "a10.tif", "a9.tif"]);
        assert_eq!(d, ["a9.tif", "a10.tif", "b2.tif"]);
    }

    #[test]
    fn tiff_names_match_either_extension_in_any_case() {
        for yes in ["a.tif", "a.TIFF", "slice1.Tif", "x.y.tiff"] {
            assert!(is_tiff_name(OsStr::new(yes)), "{yes}");
        }
        for no in ["a.tifx", "a.png", "tif", "a.tif.txt", "README.txt"] {
            assert!(!is_tiff_name(OsStr::new(no)), "{no}");
        }
    }

    #[test]
    fn imagej_spacing_needs_the_imagej_marker_and_a_unit_for_x_and_y() {
        let desc = "ImageJ=1.53t\nimages=13\nslices=13\nunit=mm\nspacing=2.5\nloop=false\n";
        let m = ImageJ::parse(Some(desc), Some(4.0), Some(2.0));
        assert_eq!(m.spacing, [0.25, 0.5, 2.5]);
        assert_eq!(m.images, Some(13));
        // Without unit=, the resolution tags are a print resolution: ignored.
        let m = ImageJ::parse(Some("ImageJ=1.53t\nspacing=3\n"), Some(72.0), Some(72.0));
        assert_eq!(m.spacing, [1.0, 1.0, 3.0]);
        // unit=pixel means uncalibrated.
        let m = ImageJ::parse(Some("ImageJ=1.5\nunit=pixel\n"), Some(4.0), None);
        assert_eq!(m.spacing, [1.0; 3]);
        // Not ImageJ: nothing is honoured, whatever the description says.
        let m = ImageJ::parse(Some("{\"shape\": [13, 5, 7]}\nspacing=2"), Some(4.0), None);
        assert_eq!(m.spacing, [1.0; 3]);
        assert_eq!(m.images, None);
        // A missing YResolution takes XResolution; a negative spacing its size.
        let m = ImageJ::parse(
            Some("ImageJ=1.5\nunit=um\nspacing=-0.5\n"),
            Some(10.0),
            None,
        );
        assert_eq!(m.spacing, [0.1, 0.1, 0.5]);
        // Nonsense values leave 1.
        let m = ImageJ::parse(Some("ImageJ=1.5\nunit=mm\nspacing=abc\n"), Some(0.0), None);
        assert_eq!(m.spacing, [1.0; 3]);
    }

    #[test]
    fn imagej_hyperstacks_with_channels_or_frames_are_refused() {
        let m = ImageJ::parse(
            Some("ImageJ=1.5\nimages=26\nchannels=2\nslices=13\n"),
            None,
            None,
        );
        let e = m.check_single_channel(Path::new("h.tif")).unwrap_err();
        assert!(e.to_string().contains("channels=2"), "{e}");
        let m = ImageJ::parse(Some("ImageJ=1.5\nframes=3\n"), None, None);
        assert!(m.check_single_channel(Path::new("h.tif")).is_err());
        let m = ImageJ::parse(Some("ImageJ=1.5\nchannels=1\nframes=1\n"), None, None);
        assert!(m.check_single_channel(Path::new("h.tif")).is_ok());
    }

    fn fixture(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/tiff")
            .join(rel)
    }

    const U16_7X5: PageShape = PageShape {
        width: 7,
        height: 5,
        dtype: DType::U16,
    };

    // The header pass refuses these files first; the decoders check every page again, in
    // case the file changed between the two passes.
    #[test]
    fn the_page_decoder_refuses_a_page_unlike_the_first_and_names_it() {
        let mut dec = PagesDecoder {
            path: fixture("pages_mismatch.tif"),
            shape: U16_7X5,
            pages: 6,
        };
        let mut out = Vec::new();
        let e = dec.decode(&mut out).unwrap_err().to_string();
        assert!(e.contains("page 4: width 8, expected 7"), "{e}");
        // Pages 0..3 were written before the bad one was met, and nothing after it.
        assert_eq!(out.len(), 4 * U16_7X5.byte_len());
    }

    #[test]
    fn the_folder_decoder_refuses_a_slice_unlike_the_first_and_names_it() {
        let dir = fixture("slices_dtype");
        let mut dec = FolderDecoder {
            slices: ["s0.tiff", "s1.tiff", "s2.tiff"]
                .iter()
                .map(|n| dir.join(n))
                .collect(),
            shape: U16_7X5,
        };
        let e = dec.decode(&mut Vec::new()).unwrap_err().to_string();
        assert!(
            e.contains("s1.tiff") && e.contains("sample type i16"),
            "{e}"
        );
    }

    #[test]
    fn mismatch_names_the_first_difference() {
        let a = PageShape {
            width: 65,
            height: 3,
            dtype: DType::U8,
        };
        let mut b = a;
        assert_eq!(b.mismatch(&a), None);
        b.width = 64;
        assert_eq!(b.mismatch(&a).as_deref(), Some("width 64, expected 65"));
        b.width = 65;
        b.dtype = DType::F32;
        assert_eq!(
            b.mismatch(&a).as_deref(),
            Some("sample type f32, expected u8")
        );
    }
}
