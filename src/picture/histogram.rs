//! `ctmesh info --histogram H.png`: the value histogram with the material ranges.
//!
//! The counts of [`crate::stats::Histogram`] are drawn as bars on a log scale
//! (`log10(1 + count)`, so a single voxel still shows), one bar per pixel column holding
//! the largest count of the bins that column overlaps. Each material's range `m ± ε` is a
//! shaded band of its colour (`palette::material_colour`), blended over the plot with
//! weight [`BAND_ALPHA`], its name above it. The value axis spans the histogram's range
//! and every band: `lo = min(h.lo, m_j − ε_j)`, `hi = max(h.hi, m_j + ε_j)`, mapped
//! linearly onto the plot's columns ([`HistogramLayout::x_of`]).

use super::legend::{self, Entry, Swatch};
use super::palette::material_colour;
use super::raster::{Image, LINE_HEIGHT, Rect, Rgb, blend, text_width};
use crate::stats::{Histogram, fmt_num};

/// A material range to shade.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    pub name: String,
    pub value: f64,
    pub tol: f64,
}

/// Width of the picture.
pub const WIDTH: u32 = 1024;
/// The plot area.
pub const PLOT: Rect = Rect {
    x: 72,
    y: 60,
    w: 936,
    h: 300,
};
/// Weight of a band's colour over what lies beneath.
pub const BAND_ALPHA: f64 = 0.45;
/// Colours beneath the bands: the plot's background, its grid lines, the bars.
pub const PLOT_BG: Rgb = [255, 255, 255];
pub const GRID: Rgb = [222, 222, 222];
pub const BAR: Rgb = [96, 96, 96];
const AXIS: Rgb = [0, 0, 0];
const TEXT: Rgb = [20, 20, 20];
const LEGEND_BG: Rgb = [240, 240, 240];

/// Where the histogram picture put things.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HistogramLayout {
    /// The value axis, `[lo, hi]`.
    pub axis: [f64; 2],
    pub plot: Rect,
    pub legend: Rect,
}

impl HistogramLayout {
    /// The continuous x coordinate of value `v`.
    pub fn x_of(&self, v: f64) -> f64 {
        let [lo, hi] = self.axis;
        self.plot.x as f64 + (v - lo) / (hi - lo) * self.plot.w as f64
    }

    /// The value at continuous x coordinate `x`.
    pub fn value_at(&self, x: f64) -> f64 {
        let [lo, hi] = self.axis;
        lo + (x - self.plot.x as f64) / self.plot.w as f64 * (hi - lo)
    }
}

/// Nice tick positions (1, 2 or 5 times a power of ten) for about `n` ticks over `[lo, hi]`.
fn ticks(lo: f64, hi: f64, n: f64) -> Vec<f64> {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return vec![lo];
    }
    let raw = span / n;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// Draws the histogram of `title` with `bands` (`suggested` says whether they came from
/// the histogram itself, for the legend).
pub fn draw(
    h: &Histogram,
    bands: &[Band],
    title: &str,
    suggested: bool,
) -> (Image, HistogramLayout) {
    let mut lo = h.lo;
    let mut hi = h.hi;
    for b in bands {
        lo = lo.min(b.value - b.tol);
        hi = hi.max(b.value + b.tol);
    }
    if hi <= lo || hi.is_nan() {
        hi = lo + 1.0;
    }
    let total = h.total();
    let mut entries = vec![Entry::new(
        Swatch::None,
        format!(
            "{} voxels; material ranges {}:",
            total,
            if suggested { "suggested" } else { "given" }
        ),
    )];
    for (j, b) in bands.iter().enumerate() {
        entries.push(Entry::new(
            Swatch::Fill(material_colour(j as u8)),
            format!("{} {} ± {}", b.name, fmt_num(b.value), fmt_num(b.tol)),
        ));
    }
    let lh = legend::height(&entries, WIDTH as i64);
    let axis_bottom = PLOT.y + PLOT.h + 30;
    let layout = HistogramLayout {
        axis: [lo, hi],
        plot: PLOT,
        legend: Rect::new(0, axis_bottom, WIDTH as i64, lh),
    };
    let mut img = Image::new(WIDTH, (axis_bottom + lh) as u32, PLOT_BG);
    img.text(8, 8, title, TEXT, WIDTH as i64 - 8);

    // Column heights: the largest count of the bins each column overlaps, on a log scale.
    let n = h.counts.len();
    let bw = h.bin_width();
    let cmax = h.counts.iter().copied().max().unwrap_or(0);
    let lmax = (1.0 + cmax as f64).log10().max(f64::MIN_POSITIVE);
    let bottom = PLOT.y + PLOT.h;
    let y_of = |c: f64| bottom as f64 - (1.0 + c).log10() / lmax * PLOT.h as f64;
    // Grid lines at powers of ten.
    let mut p = 1.0;
    while p <= cmax as f64 {
        let y = y_of(p).round() as i64;
        img.fill_rect(Rect::new(PLOT.x, y, PLOT.w, 1), GRID);
        let label = if p < 1e4 {
            format!("{p}")
        } else {
            format!("1e{}", p.log10().round())
        };
        img.text(PLOT.x - 6 - text_width(&label), y - 4, &label, TEXT, PLOT.x);
        p *= 10.0;
    }
    if n > 0 && bw > 0.0 {
        for col in 0..PLOT.w {
            let x = PLOT.x + col;
            let (v0, v1) = (layout.value_at(x as f64), layout.value_at(x as f64 + 1.0));
            let b0 = ((v0 - h.lo) / bw).floor().max(0.0);
            let b1 = ((v1 - h.lo) / bw).ceil().min(n as f64);
            if b1 <= b0 {
                continue;
            }
            let c = h.counts[b0 as usize..b1 as usize]
                .iter()
                .copied()
                .max()
                .unwrap_or(0);
            if c == 0 {
                continue;
            }
            let top = y_of(c as f64).round() as i64;
            img.fill_rect(Rect::new(x, top, 1, bottom - top), BAR);
        }
    }

    // Bands: columns whose centres lie in [m − ε, m + ε].
    let mut label_end = [i64::MIN; 2];
    for (j, b) in bands.iter().enumerate() {
        let c = material_colour(j as u8);
        let xa = (layout.x_of(b.value - b.tol) - 0.5).ceil() as i64;
        let xb = (layout.x_of(b.value + b.tol) - 0.5).floor() as i64;
        let xa = xa.max(PLOT.x);
        let xb = xb.min(PLOT.x + PLOT.w - 1);
        if xb >= xa {
            img.blend_rect(Rect::new(xa, PLOT.y, xb - xa + 1, PLOT.h), c, BAND_ALPHA);
        }
        // The name above the band, on the first of two rows where it does not overlap.
        let tw = text_width(&b.name);
        let cx = layout.x_of(b.value).round() as i64;
        let tx = (cx - tw / 2).clamp(0, WIDTH as i64 - tw);
        let row = if tx > label_end[0] { 0 } else { 1 };
        let ty = 26 + row as i64 * (LINE_HEIGHT + 2);
        img.text(tx, ty, &b.name, TEXT, WIDTH as i64);
        label_end[row] = label_end[row].max(tx + tw + 4);
        img.fill_rect(
            Rect::new(cx, ty + 9, 1, PLOT.y - ty - 9),
            blend(c, TEXT, 0.6),
        );
    }

    // Axes and value ticks.
    img.fill_rect(Rect::new(PLOT.x, bottom, PLOT.w, 1), AXIS);
    img.fill_rect(Rect::new(PLOT.x - 1, PLOT.y, 1, PLOT.h + 1), AXIS);
    for t in ticks(lo, hi, 8.0) {
        let x = layout.x_of(t).round() as i64;
        img.fill_rect(Rect::new(x, bottom, 1, 5), AXIS);
        let label = fmt_num(t);
        let tw = text_width(&label);
        img.text(
            (x - tw / 2).clamp(0, WIDTH as i64 - tw),
            bottom + 9,
            &label,
            TEXT,
            WIDTH as i64,
        );
    }
    legend::draw(&mut img, layout.legend, &entries, LEGEND_BG, TEXT);
    (img, layout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_inside() {
        assert_eq!(ticks(0.0, 10.0, 5.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-430.0, 31250.0, 8.0);
        assert_eq!(t[0], 0.0);
        assert_eq!(t[1], 5000.0);
        assert!(t.iter().all(|&v| (-430.0..=31250.0).contains(&v)));
    }

    #[test]
    fn bars_rise_with_log_counts_and_bands_cover_their_range() {
        let mut h = Histogram {
            lo: 0.0,
            hi: 100.0,
            counts: vec![0; 100],
        };
        h.counts[10] = 1000;
        h.counts[80] = 10;
        let bands = [Band {
            name: "a".into(),
            value: 50.0,
            tol: 10.0,
        }];
        let (img, l) = draw(&h, &bands, "t", false);
        assert_eq!(img.width, WIDTH);
        let bar_top = |v: f64| {
            let x = l.x_of(v + 0.5).floor() as i64;
            (PLOT.y..PLOT.y + PLOT.h)
                .find(|&y| img.get(x, y) == Some(BAR))
                .unwrap_or(PLOT.y + PLOT.h)
        };
        let h1000 = PLOT.y + PLOT.h - bar_top(10.0);
        let h10 = PLOT.y + PLOT.h - bar_top(80.0);
        assert!((h1000 - PLOT.h).abs() <= 1, "{h1000}");
        let want = (11f64.log10() / 1001f64.log10() * PLOT.h as f64).round() as i64;
        assert!((h10 - want).abs() <= 1, "{h10} vs {want}");
        let tint = blend(material_colour(0), PLOT_BG, BAND_ALPHA);
        let y = PLOT.y + 5;
        let cols: Vec<i64> = (0..WIDTH as i64)
            .filter(|&x| img.get(x, y) == Some(tint))
            .collect();
        let (a, b) = (cols[0], *cols.last().unwrap());
        assert_eq!(cols.len() as i64, b - a + 1);
        assert!(
            (a as f64 - l.x_of(40.0)).abs() <= 1.0 && (b as f64 + 1.0 - l.x_of(60.0)).abs() <= 1.0
        );
    }
}
