//! The fixed colours of every picture: one per material index (light, for edge-point
//! markers and histogram bands) and one per unordered material pair (saturated, for
//! interface lines and rendered faces). No palette colour is grey (`R = G = B`), so a
//! picture's overlay can be told from its CT greys, and the two tables share no colour.
//!
//! The first six pairs (every pair of up to four materials) have hues at least 45° apart,
//! the first twelve at least 20°; later indices step by the golden angle, which keeps
//! neighbours apart but may come close to an earlier colour.

use super::raster::Rgb;

/// Materials 0…7; the rest are generated (see [`material_colour`]).
const MATERIALS: [Rgb; 8] = [
    [110, 190, 255], // light blue
    [255, 185, 80],  // light orange
    [160, 235, 120], // light green
    [255, 140, 215], // pink
    [190, 160, 255], // lavender
    [245, 240, 120], // light yellow
    [120, 240, 220], // aquamarine
    [255, 150, 140], // salmon
];

/// Hues (degrees) of the pairs in [`pair_index`] order: (0,1), (0,2), (1,2), (0,3), …
pub const PAIR_HUES: [f64; 12] = [
    0.0, 50.0, 120.0, 190.0, 235.0, 295.0, 25.0, 85.0, 155.0, 212.0, 265.0, 325.0,
];

/// A fully saturated colour of hue `h` degrees at value `v` (0…1).
pub fn hue(h: f64, v: f64) -> Rgb {
    let h = h.rem_euclid(360.0) / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [r, g, b].map(|c: f64| (c * v * 255.0).round() as u8)
}

/// The hue of a colour in degrees, `None` for greys.
pub fn hue_of(c: Rgb) -> Option<f64> {
    let [r, g, b] = c.map(f64::from);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    if d == 0.0 {
        return None;
    }
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    };
    Some(60.0 * h)
}

/// The colour of material `j`.
pub fn material_colour(j: u8) -> Rgb {
    match MATERIALS.get(j as usize) {
        Some(&c) => c,
        None => {
            // Light tints of golden-angle hues: half saturation, full value.
            let c = hue(17.0 + 137.508 * j as f64, 1.0);
            c.map(|v| 128 + v / 2)
        }
    }
}

/// The position of the unordered pair `{a, b}` (`a ≠ b`) in the order (0,1), (0,2), (1,2),
/// (0,3), (1,3), (2,3), …: `hi·(hi−1)/2 + lo`.
pub fn pair_index(a: u8, b: u8) -> usize {
    let (lo, hi) = (a.min(b) as usize, a.max(b) as usize);
    hi * hi.saturating_sub(1) / 2 + lo
}

/// The hue of pair `{a, b}` in degrees.
pub fn pair_hue(a: u8, b: u8) -> f64 {
    let k = pair_index(a, b);
    PAIR_HUES
        .get(k)
        .copied()
        .unwrap_or_else(|| (7.0 + 137.508 * k as f64).rem_euclid(360.0))
}

/// The colour of the unordered pair `{a, b}`: saturated, value 0.9. A face between one
/// material and itself (which ctmesh never writes) gets the darkest grey-free colour of
/// that material's hue.
pub fn pair_colour(a: u8, b: u8) -> Rgb {
    if a == b {
        return super::raster::scale(material_colour(a), 0.5);
    }
    hue(pair_hue(a, b), 0.9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_are_numbered_without_gaps_and_symmetric() {
        let mut seen = Vec::new();
        for hi in 1..=20u8 {
            for lo in 0..hi {
                assert_eq!(pair_index(lo, hi), pair_index(hi, lo));
                seen.push(pair_index(lo, hi));
            }
        }
        let n = seen.len();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen, (0..n).collect::<Vec<_>>());
    }

    #[test]
    fn colours_are_not_grey_distinct_and_hues_read_back() {
        let mut all: Vec<Rgb> = (0..=254).map(material_colour).collect();
        for hi in 1..12u8 {
            for lo in 0..hi {
                all.push(pair_colour(lo, hi));
            }
        }
        for c in &all {
            assert!(hue_of(*c).is_some(), "{c:?} is grey");
        }
        let first: Vec<Rgb> = all[..8]
            .iter()
            .chain(&all[255..255 + 12])
            .copied()
            .collect();
        for (i, a) in first.iter().enumerate() {
            for b in &first[..i] {
                assert_ne!(a, b);
            }
        }
        for (k, a) in PAIR_HUES[..6].iter().enumerate() {
            for b in &PAIR_HUES[..k] {
                let d = (a - b).abs();
                assert!(d.min(360.0 - d) >= 45.0);
            }
        }
        for (k, &h) in PAIR_HUES.iter().enumerate() {
            let got = hue_of(hue(h, 0.9)).unwrap();
            assert!((got - h).abs() < 1.0, "pair {k}: {got} vs {h}");
            // Shading scales the colour, which keeps its hue within rounding.
            let dark = hue_of(crate::picture::raster::scale(hue(h, 0.9), 0.3)).unwrap();
            let d = (dark - h).abs();
            assert!(d.min(360.0 - d) < 3.0, "pair {k} shaded: {dark} vs {h}");
        }
    }
}
