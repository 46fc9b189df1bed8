//! Legends: a band of entries — a swatch and a label — flowed left to right and wrapped
//! into as many rows as the band's width needs. Every picture puts its legend in a band of
//! its own, so it never covers data.

use super::raster::{GLYPH, Image, LINE_HEIGHT, Rect, Rgb, text_width};

/// What stands before an entry's label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Swatch {
    /// No swatch: a plain text entry (a title, a note).
    None,
    /// A filled square.
    Fill(Rgb),
    /// A short thick line.
    Line(Rgb),
    /// A square split down the middle: the two sides of an edge-point marker.
    Split(Rgb, Rgb),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub swatch: Swatch,
    pub text: String,
}

impl Entry {
    pub fn new(swatch: Swatch, text: impl Into<String>) -> Entry {
        Entry {
            swatch,
            text: text.into(),
        }
    }

    fn width(&self) -> i64 {
        let sw = if self.swatch == Swatch::None {
            0
        } else {
            SWATCH + 4
        };
        sw + text_width(&self.text)
    }
}

const PAD: i64 = 6;
const GAP: i64 = 16;
const SWATCH: i64 = 10;
const ROW: i64 = LINE_HEIGHT + 3;

/// Where each entry goes in a band `width` pixels wide: `(x, row)`. An entry wider than the
/// band takes a row of its own (its label is cut at the band's edge when drawn).
fn flow(entries: &[Entry], width: i64) -> Vec<(i64, i64)> {
    let mut out = Vec::with_capacity(entries.len());
    let (mut x, mut row) = (PAD, 0);
    for e in entries {
        let w = e.width();
        if x > PAD && x + w > width - PAD {
            x = PAD;
            row += 1;
        }
        out.push((x, row));
        x += w + GAP;
    }
    out
}

/// The height of the band that holds `entries` in `width` pixels.
pub fn height(entries: &[Entry], width: i64) -> i64 {
    let rows = flow(entries, width).last().map_or(0, |&(_, r)| r + 1);
    2 * PAD + rows * ROW - (ROW - LINE_HEIGHT)
}

/// Draws `entries` into `band` of `img`: background `bg`, text `fg`.
pub fn draw(img: &mut Image, band: Rect, entries: &[Entry], bg: Rgb, fg: Rgb) {
    img.fill_rect(band, bg);
    let max_x = band.x + band.w - PAD;
    for (e, (x, row)) in entries.iter().zip(flow(entries, band.w)) {
        let (x, y) = (band.x + x, band.y + PAD + row * ROW);
        let sy = y + (GLYPH - SWATCH) / 2 - 1;
        let tx = match e.swatch {
            Swatch::None => x,
            Swatch::Fill(c) => {
                img.fill_rect(Rect::new(x, sy, SWATCH, SWATCH), c);
                x + SWATCH + 4
            }
            Swatch::Line(c) => {
                img.fill_rect(Rect::new(x, sy + SWATCH / 2 - 1, SWATCH, 3), c);
                x + SWATCH + 4
            }
            Swatch::Split(a, b) => {
                img.fill_rect(Rect::new(x, sy, SWATCH / 2, SWATCH), a);
                img.fill_rect(Rect::new(x + SWATCH / 2, sy, SWATCH / 2, SWATCH), b);
                x + SWATCH + 4
            }
        };
        img.text(tx, y, &e.text, fg, max_x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_wrap_into_rows_and_the_band_fits_them() {
        let es: Vec<Entry> = (0..6)
            .map(|i| Entry::new(Swatch::Fill([200, 0, i]), format!("entry{i}")))
            .collect();
        // Each entry is 14 + 48 = 62 pixels wide plus a 16-pixel gap.
        let wide = height(&es, 1000);
        let narrow = height(&es, 2 * 78 + 2 * PAD);
        assert_eq!(wide, 2 * PAD + LINE_HEIGHT);
        assert_eq!(narrow, 2 * PAD + 2 * ROW + LINE_HEIGHT);
        let mut img = Image::new(200, narrow as u32, [0; 3]);
        let band = img.rect();
        draw(&mut img, band, &es, [1; 3], [255; 3]);
        for i in 0..6u8 {
            assert!(img.pixels.contains(&[200, 0, i]), "swatch {i} missing");
        }
        assert!(img.pixels.contains(&[255; 3]));
    }
}
