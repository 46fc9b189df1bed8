//! The baseline users compare against (`--method iso`): the conventional ISO50 surface, the
//! isosurface midway between each pair of adjacent material values, extracted by the same
//! dual contouring as the edge-based method so the two differ only in how the interface is
//! determined.
//!
//! With `f_j(x) = −|I(x) − m_j|`, `argmax_j f_j` is the material nearest in value — the
//! interval between the midpoints of the sorted material values — and `f_j1 − f_j2` is zero
//! exactly where `I = (m_j1 + m_j2)/2`, linear along an edge between the two values: the
//! crossing METHOD.md's formula computes is the ISO50 crossing.

use crate::grid::Extent;
use crate::materials::Material;
use crate::stage::contour::{ImplicitField, LabelBrick};
use crate::stage::regions::nearest_material;

/// Stencil of the field: `∇I` at a point takes central differences at the cell corners.
pub const HALO: u64 = 2;

/// The ISO50 field over a brick's samples.
pub struct IsoField<'a> {
    ext: Extent,
    values: &'a [f32],
    materials: Vec<f64>,
}

impl<'a> IsoField<'a> {
    /// `values` is laid out over `ext`.
    pub fn new(values: &'a [f32], ext: &Extent, materials: &[Material]) -> IsoField<'a> {
        IsoField {
            ext: *ext,
            values,
            materials: materials.iter().map(|m| m.value).collect(),
        }
    }

    fn at(&self, p: [i64; 3]) -> f32 {
        let c: [i64; 3] = std::array::from_fn(|a| p[a].clamp(self.ext.min[a], self.ext.max[a] - 1));
        self.values[self.ext.offset_of(c)]
    }

    /// The nearest material in value (ties: the lower index).
    pub fn label(&self, p: [i64; 3]) -> u8 {
        self.nearest(self.at(p))
    }

    #[inline]
    fn nearest(&self, v: f32) -> u8 {
        nearest_material(v as f64, &self.materials) as u8
    }

    /// Labels over `extent` (which must lie inside the samples), read row by row.
    pub fn labels(&self, extent: &Extent) -> LabelBrick {
        let mut labels = Vec::with_capacity(extent.len() as usize);
        for r in self.ext.rows_of(extent) {
            labels.extend(self.values[r].iter().map(|&v| self.nearest(v)));
        }
        LabelBrick {
            extent: *extent,
            labels,
        }
    }

    fn grad_at(&self, p: [i64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| {
            let mut lo = p;
            let mut hi = p;
            lo[a] -= 1;
            hi[a] += 1;
            0.5 * (self.at(hi) as f64 - self.at(lo) as f64)
        })
    }

    /// [`Self::grad_at`] and the value at grid point offset `o`, all of whose neighbours lie
    /// inside the samples (no clamping: the same numbers).
    #[inline]
    fn inner_at(&self, o: usize, st: [usize; 3]) -> (f32, [f64; 3]) {
        let v = self.values;
        (
            v[o],
            std::array::from_fn(|a| 0.5 * (v[o + st[a]] as f64 - v[o - st[a]] as f64)),
        )
    }
}

impl ImplicitField for IsoField<'_> {
    fn value(&self, j: u8, p: [i64; 3]) -> Option<f32> {
        let m = *self.materials.get(j as usize)?;
        Some(-((self.at(p) as f64 - m).abs()) as f32)
    }

    fn gradient(&self, j: u8, x: [f64; 3]) -> Option<[f64; 3]> {
        let m = *self.materials.get(j as usize)?;
        // Trilinear I and ∇I at x.
        let b: [i64; 3] = std::array::from_fn(|a| crate::geom::floor_i64(x[a]));
        let t: [f64; 3] = std::array::from_fn(|a| x[a] - b[a] as f64);
        // Every stencil point inside the samples: read them directly.
        let inner = (0..3).all(|a| b[a] > self.ext.min[a] && b[a] + 2 < self.ext.max[a]);
        let st = self.ext.strides();
        let (mut v, mut g) = (0.0, [0.0; 3]);
        for c in 0..8 {
            let o = [c & 1, (c >> 1) & 1, c >> 2];
            let w: f64 = (0..3)
                .map(|a| if o[a] == 1 { t[a] } else { 1.0 - t[a] })
                .product();
            let p = [b[0] + o[0] as i64, b[1] + o[1] as i64, b[2] + o[2] as i64];
            let (vp, gp) = if inner {
                self.inner_at(self.ext.offset_of(p), st)
            } else {
                (self.at(p), self.grad_at(p))
            };
            v += w * vp as f64;
            for a in 0..3 {
                g[a] += w * gp[a];
            }
        }
        let s = if v >= m { -1.0 } else { 1.0 };
        Some(g.map(|c| s * c))
    }
}
