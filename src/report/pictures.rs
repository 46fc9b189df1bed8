//! The report's pictures: the PNG pictures of [`crate::picture`] (slices with the mesh and
//! edge-points, the render, the histogram), encoded in memory and embedded in the page as
//! `data:` URIs (base64, RFC 4648), so the page is one file.

use super::PictureInfo;
use crate::picture::raster::{Image, encode_png};

/// One embedded picture.
#[derive(Clone, Debug)]
pub struct Picture {
    /// A short name, unique in the report (`slice-z`, `render`, …).
    pub id: String,
    pub title: String,
    pub caption: String,
    pub width: u32,
    pub height: u32,
    pub png: Vec<u8>,
}

impl Picture {
    /// Encodes `img`.
    pub fn new(id: &str, title: &str, caption: String, img: &Image) -> Picture {
        let mut png = Vec::new();
        // Encoding into memory fails only for an image of zero size, which no picture is;
        // such a picture would be left empty, and the page shows its caption alone.
        if encode_png(&mut png, img).is_err() {
            png.clear();
        }
        Picture {
            id: id.to_string(),
            title: title.to_string(),
            caption,
            width: img.width,
            height: img.height,
            png,
        }
    }

    pub fn info(&self) -> PictureInfo {
        PictureInfo {
            id: self.id.clone(),
            title: self.title.clone(),
            caption: self.caption.clone(),
            width: self.width,
            height: self.height,
        }
    }

    /// `data:image/png;base64,…`.
    pub fn data_uri(&self) -> String {
        format!("data:image/png;base64,{}", base64(&self.png))
    }
}

/// Standard base64 with padding.
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            if i <= c.len() {
                s.push(A[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// Pixels per voxel for a report's slice of `size` voxels: the slice picture's default
/// (a short side of at least 512 pixels), but no more than keeps the long side within
/// 1024 pixels (a page's picture, not a print of the scan), and at least 1.
pub fn report_scale(size: [u64; 2]) -> u32 {
    let long = size[0].max(size[1]).max(1);
    crate::picture::slice::default_scale(size)
        .min((1024 / long) as u32)
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foob"), "Zm9vYg==");
        assert_eq!(base64(b"fooba"), "Zm9vYmE=");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
        assert_eq!(base64(&[0xff, 0xfe]), "//4=");
    }

    #[test]
    fn slices_stay_within_a_page() {
        assert_eq!(report_scale([64, 64]), 8);
        assert_eq!(report_scale([1024, 240]), 1);
        assert_eq!(report_scale([300, 100]), 3);
        assert_eq!(report_scale([5000, 5000]), 1);
    }
}
