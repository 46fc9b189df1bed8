//! Fixtures shared by the unit tests of Step 1's kernels.

use super::derivatives::Around;
use crate::grid::Extent;

/// Three components of hashed values in `[−8, 8)` over `ext`, with a share of exact ties
/// (±2) and zeros: no structure an interpolation could be right on by accident, and the
/// components independent of each other (a swapped one shows).
pub fn hashed_gradient(ext: &Extent) -> [Vec<f32>; 3] {
    let h = |p: [i64; 3], k: u64| {
        let x = (p[0] * 73_856_093) ^ (p[1] * 19_349_663) ^ (p[2] * 83_492_791);
        let r = super::mix(x as u64 ^ (k << 32)) >> 40;
        match r % 16 {
            0 => 0.0,
            1 => 2.0,
            2 => -2.0,
            _ => r as f32 * (16.0 / 16_777_216.0) - 8.0,
        }
    };
    [1, 2, 3].map(|k| ext.points().map(|p| h(p, k)).collect())
}

/// The gradient `g` laid out over `ext` around its voxel `(0, 0, 0)`.
pub fn around_origin<'a>(ext: &Extent, g: [&'a [f32]; 3]) -> Around<'a> {
    Around {
        gx: g[0],
        gy: g[1],
        gz: g[2],
        plane: std::array::from_fn(|k| ext.offset_of([0, 0, k as i64 - 2])),
        sy: ext.strides()[1],
    }
}
