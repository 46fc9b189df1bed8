//! The bitmap every picture is drawn into: an RGB image with clipped pixel writes, filled
//! and blended rectangles, 1-pixel (or thicker) lines, discs, 8×8 bitmap text (`font8x8`,
//! ASCII and Latin-1 so `±` prints), and the PNG writer (8-bit RGB, written under a
//! temporary name and renamed when complete, like every ctmesh output).
//!
//! Coordinates: pixel `(x, y)` covers `[x, x+1) × [y, y+1)`, `y` down; continuous positions
//! (line ends, disc centres) are in the same units, so a pixel's centre is `(x+0.5, y+0.5)`.

use std::io::Write;
use std::path::Path;

use super::PictureError;
use crate::fsutil::AtomicFile;

/// An 8-bit sRGB colour.
pub type Rgb = [u8; 3];

/// Width of a glyph, and of every character of [`Image::text`], in pixels.
pub const GLYPH: i64 = 8;

/// The height of a line of text with its spacing.
pub const LINE_HEIGHT: i64 = 12;

/// An axis-aligned box of pixels `[x, x+w) × [y, y+h)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x: i64,
    pub y: i64,
    pub w: i64,
    pub h: i64,
}

impl Rect {
    pub fn new(x: i64, y: i64, w: i64, h: i64) -> Rect {
        Rect { x, y, w, h }
    }

    pub fn contains(&self, x: i64, y: i64) -> bool {
        x >= self.x && x < self.x + self.w && y >= self.y && y < self.y + self.h
    }

    fn intersect(&self, o: &Rect) -> Rect {
        let x0 = self.x.max(o.x);
        let y0 = self.y.max(o.y);
        let x1 = (self.x + self.w).min(o.x + o.w);
        let y1 = (self.y + self.h).min(o.y + o.h);
        Rect::new(x0, y0, (x1 - x0).max(0), (y1 - y0).max(0))
    }
}

/// An RGB image, rows top to bottom, x fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Rgb>,
}

/// `alpha·over + (1 − alpha)·under`, rounded; what [`Image::blend_rect`] writes.
pub fn blend(over: Rgb, under: Rgb, alpha: f64) -> Rgb {
    std::array::from_fn(|c| {
        (alpha * over[c] as f64 + (1.0 - alpha) * under[c] as f64)
            .round()
            .clamp(0.0, 255.0) as u8
    })
}

/// `c` scaled by `k` (≥ 0), rounded and clamped: keeps the hue.
pub fn scale(c: Rgb, k: f64) -> Rgb {
    c.map(|v| (v as f64 * k).round().clamp(0.0, 255.0) as u8)
}

/// The 8×8 bitmap of `c` (row by row, bit 0 leftmost); a box for characters the font lacks.
pub fn glyph(c: char) -> [u8; 8] {
    let u = c as u32;
    if u < 128 {
        font8x8::legacy::BASIC_LEGACY[u as usize]
    } else if (0xA0..0x100).contains(&u) {
        font8x8::legacy::LATIN_LEGACY[(u - 0xA0) as usize]
    } else {
        [0x7E, 0x42, 0x42, 0x42, 0x42, 0x42, 0x7E, 0x00]
    }
}

/// Width of `s` as [`Image::text`] draws it.
pub fn text_width(s: &str) -> i64 {
    GLYPH * s.chars().count() as i64
}

impl Image {
    pub fn new(width: u32, height: u32, fill: Rgb) -> Image {
        Image {
            width,
            height,
            pixels: vec![fill; width as usize * height as usize],
        }
    }

    /// The whole image as a rectangle.
    pub fn rect(&self) -> Rect {
        Rect::new(0, 0, self.width as i64, self.height as i64)
    }

    /// The pixel at `(x, y)`, `None` outside.
    pub fn get(&self, x: i64, y: i64) -> Option<Rgb> {
        self.rect()
            .contains(x, y)
            .then(|| self.pixels[(y as usize) * self.width as usize + x as usize])
    }

    /// Sets one pixel; nothing happens outside the image.
    #[inline]
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as u64) < self.width as u64 && (y as u64) < self.height as u64 {
            self.pixels[y as usize * self.width as usize + x as usize] = c;
        }
    }

    pub fn fill_rect(&mut self, r: Rect, c: Rgb) {
        let r = r.intersect(&self.rect());
        let w = self.width as usize;
        for y in r.y..r.y + r.h {
            let row = y as usize * w;
            self.pixels[row + r.x as usize..row + (r.x + r.w) as usize].fill(c);
        }
    }

    /// Blends `c` over every pixel of `r` with weight `alpha` (see [`blend`]).
    pub fn blend_rect(&mut self, r: Rect, c: Rgb, alpha: f64) {
        let r = r.intersect(&self.rect());
        let w = self.width as usize;
        for y in r.y..r.y + r.h {
            let row = y as usize * w;
            for p in &mut self.pixels[row + r.x as usize..row + (r.x + r.w) as usize] {
                *p = blend(c, *p, alpha);
            }
        }
    }

    /// A line from `a` to `b` (continuous pixel coordinates): every pixel containing one of
    /// its samples, taken at most half a pixel apart, painted as a `thickness`-pixel square
    /// centred on it; only pixels inside `clip` change.
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], c: Rgb, thickness: u32, clip: Rect) {
        if !(a.iter().chain(&b).all(|v| v.is_finite())) {
            return;
        }
        let clip = clip.intersect(&self.rect());
        let len = (b[0] - a[0]).abs().max((b[1] - a[1]).abs());
        // A line far outside the picture would take many steps for nothing.
        let steps = ((2.0 * len).ceil() as i64).clamp(1, 1 << 20);
        let t = thickness.max(1) as i64;
        let lo = (t - 1) / 2;
        for s in 0..=steps {
            let f = s as f64 / steps as f64;
            let x = (a[0] + f * (b[0] - a[0])).floor() as i64;
            let y = (a[1] + f * (b[1] - a[1])).floor() as i64;
            for dy in 0..t {
                for dx in 0..t {
                    let (px, py) = (x - lo + dx, y - lo + dy);
                    if clip.contains(px, py) {
                        self.put(px, py, c);
                    }
                }
            }
        }
    }

    /// The pixels whose centres lie within `r` of `centre`, inside `clip`, coloured by
    /// `colour(dx, dy)` of the offset from the centre; at least the pixel holding the centre.
    pub fn disc(&mut self, centre: [f64; 2], r: f64, clip: Rect, colour: impl Fn(f64, f64) -> Rgb) {
        let clip = clip.intersect(&self.rect());
        let (cx, cy) = (centre[0], centre[1]);
        if !(cx.is_finite() && cy.is_finite()) {
            return;
        }
        let x0 = (cx - r - 0.5).floor() as i64;
        let x1 = (cx + r - 0.5).ceil() as i64;
        let y0 = (cy - r - 0.5).floor() as i64;
        let y1 = (cy + r - 0.5).ceil() as i64;
        let mut any = false;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r && clip.contains(x, y) {
                    self.put(x, y, colour(dx, dy));
                    any = true;
                }
            }
        }
        let (x, y) = (cx.floor() as i64, cy.floor() as i64);
        if !any && clip.contains(x, y) {
            self.put(x, y, colour(0.0, 0.0));
        }
    }

    /// Draws `s` with its top-left corner at `(x, y)`; returns the x after it. Characters
    /// past `max_x` are left out.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb, max_x: i64) -> i64 {
        let mut cx = x;
        for ch in s.chars() {
            if cx + GLYPH > max_x {
                break;
            }
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        self.put(cx + col, y + row as i64, c);
                    }
                }
            }
            cx += GLYPH;
        }
        cx
    }

    /// The pixels as bytes, `R G B` per pixel.
    pub fn as_bytes(&self) -> &[u8] {
        self.pixels.as_flattened()
    }
}

/// Encodes `img` as an 8-bit RGB PNG into `w`.
pub fn encode_png(w: impl Write, img: &Image) -> Result<(), png::EncodingError> {
    let mut enc = png::Encoder::new(w, img.width, img.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Balanced);
    let mut writer = enc.write_header()?;
    writer.write_image_data(img.as_bytes())?;
    writer.finish()
}

/// Writes `img` to `path` as PNG; the file appears only when complete.
pub fn write_png(path: &Path, img: &Image) -> Result<(), PictureError> {
    let io = |error| PictureError::Io {
        path: path.to_path_buf(),
        error,
    };
    let mut f = AtomicFile::create(path).map_err(io)?;
    encode_png(&mut f, img).map_err(|e| match e {
        png::EncodingError::IoError(error) => PictureError::Io {
            path: path.to_path_buf(),
            error,
        },
        e => PictureError::Png {
            path: path.to_path_buf(),
            message: e.to_string(),
        },
    })?;
    f.commit().map_err(io)
}

/// Checks a picture path given with `flag` before any work: it ends in `.png` and its
/// folder exists.
pub fn check_png_path(flag: &str, path: &Path) -> Result<(), PictureError> {
    let ok = crate::fsutil::has_extension(path, "png");
    if !ok {
        return Err(PictureError::flag(
            flag,
            format!("{}: expected a .png file", path.display()),
        ));
    }
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() && !d.is_dir() => Err(PictureError::flag(
            flag,
            format!(
                "{}: the folder {} does not exist",
                path.display(),
                d.display()
            ),
        )),
        _ => Ok(()),
    }
}

/// The most pixels on a side of any picture.
pub const MAX_SIDE: u64 = 16384;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_cover_the_pixels_they_pass_through_and_stay_in_the_clip() {
        let mut img = Image::new(20, 10, [0; 3]);
        let clip = Rect::new(0, 0, 15, 10);
        img.line([0.5, 2.5], [19.5, 2.5], [255, 0, 0], 1, clip);
        for x in 0..20 {
            let want = if x < 15 { [255, 0, 0] } else { [0; 3] };
            assert_eq!(img.get(x, 2), Some(want), "x {x}");
            assert_eq!(img.get(x, 1), Some([0; 3]));
        }
        // A diagonal is 8-connected: every row between its ends has a pixel.
        let mut img = Image::new(10, 10, [0; 3]);
        img.line([0.2, 0.7], [9.6, 8.9], [9; 3], 1, img.rect());
        for y in 0..9 {
            assert!((0..10).any(|x| img.get(x, y) == Some([9; 3])), "row {y}");
        }
    }

    #[test]
    fn discs_and_text_land_where_asked() {
        let mut img = Image::new(16, 16, [0; 3]);
        img.disc([8.0, 8.0], 2.0, img.rect(), |dx, _| {
            if dx > 0.0 { [1, 0, 0] } else { [2, 0, 0] }
        });
        assert_eq!(img.get(8, 8), Some([1, 0, 0]));
        assert_eq!(img.get(7, 7), Some([2, 0, 0]));
        assert_eq!(img.get(8, 11), Some([0; 3]));
        let lit = img.pixels.iter().filter(|p| p[0] != 0).count();
        assert_eq!(lit, 12, "pixel centres within radius 2 of a pixel corner");

        let mut img = Image::new(40, 10, [0; 3]);
        let end = img.text(1, 1, "I±", [255; 3], 40);
        assert_eq!(end, 17);
        let lit = img.pixels.iter().filter(|p| p[0] == 255).count();
        let want: u32 = glyph('I')
            .iter()
            .chain(&glyph('±'))
            .map(|b| b.count_ones())
            .sum();
        assert_eq!(lit as u32, want);
        assert!(glyph('±').iter().any(|&b| b != 0));
    }

    #[test]
    fn png_round_trips_and_paths_are_checked() {
        let mut img = Image::new(3, 2, [10, 20, 30]);
        img.put(2, 1, [200, 100, 0]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        write_png(&p, &img).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(&buf[..info.buffer_size()], img.as_bytes());

        let e = check_png_path("-o", &dir.path().join("a.jpg")).unwrap_err();
        assert!(e.to_string().starts_with("-o: ") && e.to_string().contains(".png"));
        let e = check_png_path("-o", &dir.path().join("no/a.png")).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
    }
}
