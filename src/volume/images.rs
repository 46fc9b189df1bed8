//! Folders of 2D PNG, BMP or JPEG slices (the TIFF ones are `tiff.rs`'s), one slice per
//! file in natural order (`folder.rs`), read with the `image` crate. Reading a volume is no
//! METHOD.md step; this is where the pipeline's input comes from.
//!
//! ctmesh takes one grey sample per pixel, as the crate decodes it:
//! - 8-bit grey (PNG `L`, JPEG greyscale, and PNG grey at 1, 2 or 4 bits, which the crate
//!   widens to 8) → u8; 16-bit grey PNG → u16 (PNG's network byte order is the crate's to
//!   undo);
//! - RGB or RGBA pixels whose three channels are equal and whose alpha is opaque → u8 or
//!   u16 of that value. This is how an 8-bit BMP with a grey palette (what scanners and
//!   NRecon write) and a PNG with a grey palette decode: the crate expands palettes to RGB.
//!   The first pixel that is not grey is refused, naming its position and colour.
//! - Grey with alpha, float and anything else is refused, naming the colour type.
//!
//! A JPEG is lossy: its values are the decoded ones, within a few grey levels of what was
//! scanned. Placement: origin 0, spacing 1: PNG `pHYs`, BMP pixels-per-metre and JPEG
//! density are print resolutions, not voxel sizes, and are ignored (a SkyScan log beside
//! the slices gives the voxel size, `skyscan.rs`).
//!
//! The header pass reads every slice's header (size and colour type, no pixels), so a
//! slice of another size or type is an error naming it before any voxel is decoded. The
//! [`Decoder`] then decodes one slice at a time (memory: one slice), checks it again, and
//! writes its voxels little endian, x fastest.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::{ColorType, ImageDecoder, ImageReader};

use super::folder::{SliceKind, file_name, list_files};
use super::{DType, Decoder, Endian, Payload, Source, VolumeError, VolumeInfo};

/// What every slice of a folder must share.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SliceShape {
    width: u32,
    height: u32,
    dtype: DType,
}

impl SliceShape {
    fn mismatch(&self, expected: &SliceShape) -> Option<String> {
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

    fn voxels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// Parses a folder of `kind` slices (every `*.png`, … of it).
pub fn read_folder(dir: &Path, kind: SliceKind) -> Result<Source, VolumeError> {
    let slices = list_files(dir, |n| SliceKind::of_name(n) == Some(kind))?;
    if slices.is_empty() {
        return Err(VolumeError::format(
            dir,
            format!(
                "the folder holds no {} slice ({})",
                kind.name(),
                kind.patterns()
            ),
        ));
    }
    read_slice_files(dir, slices)
}

/// Parses the 2D slices `slices` of `dir` in that order (a folder's, or the ones a SkyScan
/// log names), reading each one's header.
pub fn read_slice_files(dir: &Path, slices: Vec<PathBuf>) -> Result<Source, VolumeError> {
    let Some(first_path) = slices.first() else {
        return Err(VolumeError::format(dir, "the folder holds no slice"));
    };
    let first = slice_shape(first_path)?.0;
    let first_name = file_name(first_path);
    for slice in &slices[1..] {
        let shape = slice_shape(slice)?.0;
        if let Some(diff) = shape.mismatch(&first) {
            return Err(VolumeError::format(
                slice,
                format!(
                    "{diff} like {first_name} (every slice of a folder must have the same size \
                     and sample type)"
                ),
            ));
        }
    }
    Ok(Source {
        info: VolumeInfo {
            dims: [first.width as u64, first.height as u64, slices.len() as u64],
            dtype: first.dtype,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        },
        payload: Payload::Decoded {
            path: dir.to_path_buf(),
            endian: Endian::Little,
            decoder: Box::new(SlicesDecoder {
                slices,
                shape: first,
            }),
        },
    })
}

/// Decodes each slice file in order.
struct SlicesDecoder {
    slices: Vec<PathBuf>,
    shape: SliceShape,
}

impl Decoder for SlicesDecoder {
    fn decode(&mut self, out: &mut dyn Write) -> Result<(), VolumeError> {
        let mut buf = Vec::new();
        let mut grey = Vec::new();
        for slice in &self.slices {
            let (shape, color, dec) = slice_shape(slice)?;
            if let Some(diff) = shape.mismatch(&self.shape) {
                return Err(VolumeError::format(
                    slice,
                    format!("{diff} like the first slice"),
                ));
            }
            let total = usize::try_from(dec.total_bytes()).map_err(|_| {
                VolumeError::format(slice, "the slice is too large for this machine")
            })?;
            buf.resize(total, 0);
            dec.read_image(&mut buf)
                .map_err(|e| image_error(slice, e))?;
            let bytes = grey_samples(slice, &shape, color, &buf, &mut grey)?;
            out.write_all(bytes)
                .map_err(|e| VolumeError::io(slice, e))?;
        }
        Ok(())
    }
}

/// The slice's samples as little-endian grey values: `buf` itself for grey pixels, else the
/// first channel of each pixel copied into `grey`, after checking the pixel is grey.
fn grey_samples<'a>(
    path: &Path,
    shape: &SliceShape,
    color: ColorType,
    buf: &'a [u8],
    grey: &'a mut Vec<u8>,
) -> Result<&'a [u8], VolumeError> {
    let size = shape.dtype.size();
    let channels = color.channel_count() as usize;
    let need = shape.voxels() * size * channels;
    if buf.len() < need {
        return Err(VolumeError::format(
            path,
            format!("decoded to {} bytes, expected {need}", buf.len()),
        ));
    }
    // The crate hands samples over in the host's byte order.
    let sample = |s: &[u8]| -> u32 {
        if size == 1 {
            s[0] as u32
        } else {
            u16::from_ne_bytes([s[0], s[1]]) as u32
        }
    };
    if channels == 1 {
        if cfg!(target_endian = "big") && size == 2 {
            grey.clear();
            grey.extend(
                buf[..need]
                    .chunks_exact(2)
                    .flat_map(|s| (sample(s) as u16).to_le_bytes()),
            );
            return Ok(grey);
        }
        return Ok(&buf[..need]);
    }
    let opaque = if size == 1 { 0xff } else { 0xffff };
    grey.clear();
    grey.reserve(shape.voxels() * size);
    for (n, px) in buf[..need].chunks_exact(channels * size).enumerate() {
        let mut c = [0u32; 4];
        for (v, s) in c.iter_mut().zip(px.chunks_exact(size)) {
            *v = sample(s);
        }
        let alpha_ok = channels < 4 || c[3] == opaque;
        if c[0] != c[1] || c[1] != c[2] || !alpha_ok {
            let (x, y) = (n % shape.width as usize, n / shape.width as usize);
            return Err(VolumeError::format(
                path,
                format!(
                    "pixel ({x}, {y}) has colour {:?} ({color:?}): ctmesh reads grey slices \
                     (every pixel's red, green and blue equal, alpha opaque)",
                    &c[..channels]
                ),
            ));
        }
        if size == 1 {
            grey.push(c[0] as u8);
        } else {
            grey.extend_from_slice(&(c[0] as u16).to_le_bytes());
        }
    }
    Ok(grey)
}

/// The shape of a slice, its colour type and its decoder (no pixel read yet).
fn slice_shape(path: &Path) -> Result<(SliceShape, ColorType, impl ImageDecoder), VolumeError> {
    let mut reader = ImageReader::open(path)
        .map_err(|e| VolumeError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| VolumeError::io(path, e))?;
    // One decoded slice is the memory bound by design; a slice of a large scan can pass the
    // crate's default limit.
    reader.no_limits();
    let dec = reader.into_decoder().map_err(|e| image_error(path, e))?;
    let (width, height) = dec.dimensions();
    let color = dec.color_type();
    let dtype = match color {
        ColorType::L8 | ColorType::Rgb8 | ColorType::Rgba8 => DType::U8,
        ColorType::L16 | ColorType::Rgb16 | ColorType::Rgba16 => DType::U16,
        other => {
            return Err(VolumeError::format(
                path,
                format!(
                    "colour type {other:?} refused: ctmesh reads 8- or 16-bit grey slices \
                     (one sample per pixel, or RGB with equal channels)"
                ),
            ));
        }
    };
    Ok((
        SliceShape {
            width,
            height,
            dtype,
        },
        color,
        dec,
    ))
}

fn image_error(path: &Path, e: image::ImageError) -> VolumeError {
    let hint = match e {
        image::ImageError::IoError(_) => " (truncated or corrupt file?)",
        _ => "",
    };
    VolumeError::format(path, format!("not a readable image{hint}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHAPE: SliceShape = SliceShape {
        width: 2,
        height: 2,
        dtype: DType::U8,
    };

    #[test]
    fn grey_rgb_pixels_give_their_value_and_a_colour_pixel_is_named() {
        let p = Path::new("s.bmp");
        let rgb = [1, 1, 1, 2, 2, 2, 3, 3, 3, 200, 200, 200];
        let mut g = Vec::new();
        let s = grey_samples(p, &SHAPE, ColorType::Rgb8, &rgb, &mut g).unwrap();
        assert_eq!(s, [1, 2, 3, 200]);
        let bad = [1, 1, 1, 2, 2, 2, 3, 4, 3, 200, 200, 200];
        let e = grey_samples(p, &SHAPE, ColorType::Rgb8, &bad, &mut g)
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.bmp") && e.contains("pixel (0, 1)"), "{e}");
        let rgba = [5, 5, 5, 255, 6, 6, 6, 128, 0, 0, 0, 255, 0, 0, 0, 255];
        let e = grey_samples(p, &SHAPE, ColorType::Rgba8, &rgba, &mut g)
            .unwrap_err()
            .to_string();
        assert!(e.contains("pixel (1, 0)"), "{e}");
    }

    #[test]
    fn grey_pixels_pass_through_and_short_buffers_are_refused() {
        let mut g = Vec::new();
        let p = Path::new("s.png");
        assert_eq!(
            grey_samples(p, &SHAPE, ColorType::L8, &[9, 8, 7, 6], &mut g).unwrap(),
            [9, 8, 7, 6]
        );
        assert!(grey_samples(p, &SHAPE, ColorType::L8, &[9, 8, 7], &mut g).is_err());
    }
}
