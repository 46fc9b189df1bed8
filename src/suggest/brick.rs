//! The per-brick evidence of [`super`]: pure functions over a brick's samples, which the
//! driver (`pipeline::info`) runs over every brick and merges.
//!
//! - [`joint`]: the histograms of (value, `|g|`) and of (value, flatness) over the core's
//!   voxels, `g` by central differences in physical units, flatness the largest `|g|` of a
//!   voxel and its six neighbours (so a halo of two voxels), and the value histogram of each
//!   z slab of the volume the core meets. Their value marginal is the volume's histogram;
//!   the flatness columns tell the voxels inside a material (flat: at the noise) from those
//!   on its surfaces and thin parts, and give each material's noise where it is.
//! - [`edge_samples`]: for a hashed share of the Canny edge-points above a threshold, the
//!   values on both sides of the edge where its profile has levelled off (the offset-points'
//!   descent, [`offsets::sides`]), or the ridge of the thin part a side stands on.
//!
//! Both depend only on the samples within their halo of each core voxel and on global
//! indices, so what the bricks give, merged and sorted, does not depend on the brick shape.

use crate::grid::{Extent, global_index};
use crate::stage::edges::{self, EdgeError, EdgeParams, EdgeScratch, Samples};
use crate::stage::offsets::{self, EdgeInput, OffsetParams, Ridge, Stop};
use crate::stage::thin::Shape;
use crate::stats::Histogram;

/// The joint histogram's value bins reach this share of the volume's range beyond it at
/// both ends ([`JointHistogram::like`]).
pub const PAD_SHARE: f64 = 0.125;
/// `|g|` bins per octave of the joint histogram.
pub const G_PER_OCTAVE: f64 = 4.0;
/// `|g|` bins: bin 0 below [`JointHistogram::g_min`], then [`G_PER_OCTAVE`] per octave.
pub const G_BINS: usize = 72;

/// The counts of voxels per (value bin, `|g|` bin): value bins as a [`Histogram`]'s (`lo`,
/// `hi`, `bins`), `|g|` bins logarithmic from `g_min` ([`JointHistogram::g_bin`]).
#[derive(Clone, Debug, PartialEq)]
pub struct JointHistogram {
    pub lo: f64,
    pub hi: f64,
    pub bins: usize,
    /// Upper end of `|g|` bin 0 (CT value per physical length).
    pub g_min: f64,
    /// `counts[value_bin · G_BINS + g_bin]`.
    pub counts: Vec<u64>,
}

impl JointHistogram {
    /// Empty, over the value bins of `h`; `|g|` bins reaching up from
    /// `span/d · 2^(2 − G_BINS/G_PER_OCTAVE)` (the steepest step a central difference sees
    /// is `span/(2d)` per axis).
    ///
    /// The value bins go on [`PAD_SHARE`] of their count beyond both ends of `h`'s (the
    /// same width): the values read on the edges of a part too small to reach its
    /// material's value, and the plateaus inferred from them, lie beyond every voxel's.
    pub fn like(h: &Histogram, d: f64) -> JointHistogram {
        let span = (h.hi - h.lo).max(f64::MIN_POSITIVE);
        let octaves = (G_BINS - 1) as f64 / G_PER_OCTAVE;
        let n = h.counts.len();
        let pad = (n as f64 * PAD_SHARE).ceil() as usize;
        let width = h.bin_width();
        let bins = n + 2 * pad;
        JointHistogram {
            lo: h.lo - pad as f64 * width,
            hi: h.hi + pad as f64 * width,
            bins,
            g_min: span / d * (2.0f64).powf(2.0 - octaves),
            counts: vec![0; bins * G_BINS],
        }
    }

    pub fn empty_like(&self) -> JointHistogram {
        JointHistogram {
            counts: vec![0; self.counts.len()],
            ..*self
        }
    }

    /// The `|g|` bin of a gradient magnitude.
    #[inline]
    pub fn g_bin(&self, g: f64) -> usize {
        if g.is_nan() || g < self.g_min {
            return 0;
        }
        if g == f64::INFINITY {
            return G_BINS - 1;
        }
        let k = 1.0 + (G_PER_OCTAVE * (g / self.g_min).log2()).floor();
        (k as usize).min(G_BINS - 1)
    }

    /// The `|g|` range `[lower, upper)` of a `|g|` bin.
    pub fn g_range(&self, k: usize) -> (f64, f64) {
        if k == 0 {
            return (0.0, self.g_min);
        }
        let at = |j: usize| self.g_min * (2.0f64).powf(j as f64 / G_PER_OCTAVE);
        (at(k - 1), at(k))
    }

    /// The value bin of a value (clamped, as [`Histogram::add`]).
    #[inline]
    pub fn value_bin(&self, v: f64) -> usize {
        let b = ((v - self.lo) * self.bins as f64 / (self.hi - self.lo)) as i64;
        b.clamp(0, self.bins as i64 - 1) as usize
    }

    pub fn merge(&mut self, o: &JointHistogram) {
        for (a, b) in self.counts.iter_mut().zip(&o.counts) {
            *a += b;
        }
    }

    /// The value histogram (the sum over `|g|` bins).
    pub fn marginal(&self) -> Histogram {
        Histogram {
            lo: self.lo,
            hi: self.hi,
            counts: self
                .counts
                .chunks_exact(G_BINS)
                .map(|c| c.iter().sum())
                .collect(),
        }
    }

    /// The counts of the value bins `bins`, per `|g|` bin.
    pub fn g_counts(&self, bins: std::ops::Range<usize>) -> [u64; G_BINS] {
        let mut out = [0u64; G_BINS];
        for b in bins {
            for (o, c) in out
                .iter_mut()
                .zip(&self.counts[b * G_BINS..(b + 1) * G_BINS])
            {
                *o += c;
            }
        }
        out
    }

    /// The `q`-quantile of `|g|` over per-bin counts `c` (geometric within a bin); 0 when
    /// empty.
    pub fn g_quantile(&self, c: &[u64; G_BINS], q: f64) -> f64 {
        let total: u64 = c.iter().sum();
        if total == 0 {
            return 0.0;
        }
        let want = q.clamp(0.0, 1.0) * total as f64;
        let mut seen = 0.0;
        for (k, &n) in c.iter().enumerate() {
            let next = seen + n as f64;
            if next >= want && n > 0 {
                let f = ((want - seen) / n as f64).clamp(0.0, 1.0);
                let (lo, hi) = self.g_range(k);
                return if k == 0 {
                    f * hi
                } else {
                    lo * (hi / lo).powf(f)
                };
            }
            seen = next;
        }
        self.g_range(G_BINS - 1).1
    }
}

/// The z slabs of the volume whose histograms [`joint`] keeps: at most [`MAX_SLABS`], each
/// at least [`MIN_SLAB`] planes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slabs {
    pub height: u64,
    pub count: usize,
}

/// See [`Slabs`].
pub const MAX_SLABS: u64 = 8;
/// See [`Slabs`].
pub const MIN_SLAB: u64 = 4;

impl Slabs {
    pub fn of(depth: u64) -> Slabs {
        let height = depth.div_ceil(MAX_SLABS).max(MIN_SLAB).max(1);
        Slabs {
            height,
            count: depth.div_ceil(height).max(1) as usize,
        }
    }

    pub fn of_z(&self, z: i64) -> usize {
        ((z.max(0) as u64 / self.height) as usize).min(self.count - 1)
    }
}

/// What [`joint`] gives for one brick.
#[derive(Clone, Debug)]
pub struct JointBrick {
    /// (value, `|g|`): the noise.
    pub gradient: JointHistogram,
    /// (value, the largest `|g|` of the voxel and its six neighbours): a voxel is flat, inside
    /// a material, when this is at the noise (a thin part's ridge top, where `|g|` vanishes,
    /// is not: its neighbours across the part are steep).
    pub flatness: JointHistogram,
    /// The value counts of the slabs the core meets, with each slab's number.
    pub slabs: Vec<(usize, Vec<u64>)>,
}

/// The halo [`joint`] needs: `g` by central differences at the core's neighbours.
pub const JOINT_HALO: [u64; 3] = [2; 3];

/// The (value, `|g|`) and (value, flatness) counts of the core's finite voxels and the value
/// counts of each slab the core meets ([`JointBrick`]). `values` is laid out over `sample`,
/// which must contain `core` grown by [`JOINT_HALO`]; a non-finite neighbour makes `|g|`
/// infinite (the top bin).
pub fn joint(
    values: &[f32],
    sample: &Extent,
    core: &Extent,
    spacing: [f64; 3],
    empty: &JointHistogram,
    slabs: Slabs,
) -> JointBrick {
    let mut gradient = empty.empty_like();
    let mut flatness = empty.empty_like();
    let mut out: Vec<(usize, Vec<u64>)> = Vec::new();
    if core.is_empty() || !sample.contains_extent(&core.pad_by(JOINT_HALO)) {
        return JointBrick {
            gradient,
            flatness,
            slabs: out,
        };
    }
    let shape = sample.shape().map(|s| s as usize);
    let (sy, sz) = (shape[0], shape[0] * shape[1]);
    let inv2 = spacing.map(|s| 0.5 / s);
    // |g| on the core grown by one, laid out over that extent.
    let grown = core.pad_by([1; 3]);
    let gs = grown.shape().map(|s| s as usize);
    let (gy, gz) = (gs[0], gs[0] * gs[1]);
    let mut gmag = vec![0f64; grown.len() as usize];
    for z in grown.min[2]..grown.max[2] {
        for y in grown.min[1]..grown.max[1] {
            let row = (y - sample.min[1]) as usize * sy + (z - sample.min[2]) as usize * sz;
            let grow = (y - grown.min[1]) as usize * gy + (z - grown.min[2]) as usize * gz;
            for x in grown.min[0]..grown.max[0] {
                let i = row + (x - sample.min[0]) as usize;
                let gx = (values[i + 1] as f64 - values[i - 1] as f64) * inv2[0];
                let gyv = (values[i + sy] as f64 - values[i - sy] as f64) * inv2[1];
                let gzv = (values[i + sz] as f64 - values[i - sz] as f64) * inv2[2];
                let g = (gx * gx + gyv * gyv + gzv * gzv).sqrt();
                gmag[grow + (x - grown.min[0]) as usize] =
                    if g.is_nan() { f64::INFINITY } else { g };
            }
        }
    }
    for z in core.min[2]..core.max[2] {
        let slab = slabs.of_z(z);
        if out.last().is_none_or(|(s, _)| *s != slab) {
            out.push((slab, vec![0; empty.bins]));
        }
        let counts = &mut out.last_mut().expect("pushed above").1;
        for y in core.min[1]..core.max[1] {
            let row = (y - sample.min[1]) as usize * sy + (z - sample.min[2]) as usize * sz;
            let grow = (y - grown.min[1]) as usize * gy + (z - grown.min[2]) as usize * gz;
            for x in core.min[0]..core.max[0] {
                let v = values[row + (x - sample.min[0]) as usize] as f64;
                if !v.is_finite() {
                    continue;
                }
                let j = grow + (x - grown.min[0]) as usize;
                let g = gmag[j];
                let flat = g
                    .max(gmag[j - 1])
                    .max(gmag[j + 1])
                    .max(gmag[j - gy])
                    .max(gmag[j + gy])
                    .max(gmag[j - gz])
                    .max(gmag[j + gz]);
                let b = gradient.value_bin(v);
                let (kg, kf) = (gradient.g_bin(g), flatness.g_bin(flat));
                gradient.counts[b * G_BINS + kg] += 1;
                flatness.counts[b * G_BINS + kf] += 1;
                counts[b] += 1;
            }
        }
    }
    JointBrick {
        gradient,
        flatness,
        slabs: out,
    }
}

/// One side of a sampled edge: where its offset-point ended and what it read there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Side {
    /// `I(q)`.
    pub value: f32,
    /// `|g(q)|`.
    pub gmag: f32,
    /// `I` a voxel further along the edge's normal on this side, and how far `I(q)` stands
    /// above its surroundings across a thin part ([`offsets::Around`], [`BEYOND`] away).
    pub beyond: f32,
    pub across: f32,
    pub stop: Stop,
    /// The ridge (or valley) of the thin part the point stands on, if any, and `I` at its
    /// fitted middle ([`offsets::Around::top`]; NaN without a ridge).
    pub ridge: Option<Ridge>,
    pub top: f32,
    /// The part's shape at that middle ([`offsets::Around::shape`]).
    pub shape: Shape,
}

/// A sampled edge-point: its global index, `|g|` and both sides (`+n` first).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeSample {
    pub index: u64,
    /// The z of its voxel (for the slab it lies in).
    pub z: u32,
    pub g: f32,
    /// Step 1's blur estimate from the point's own profile (voxels; NaN where none).
    pub sigma: f32,
    pub sides: [Side; 2],
}

/// What [`edge_samples`] needs.
#[derive(Clone, Debug)]
pub struct EdgeSampling {
    /// Step 1's parameters (no pruning; a blur estimate at every point above
    /// `blur_floor`, `blur_every` 1).
    pub edges: EdgeParams,
    /// Edge-points with `|g|` above this (gradient units) are sampled.
    pub floor: f32,
    /// One edge-point in `every`, by a hash of its global index.
    pub every: u64,
    pub offsets: OffsetParams,
}

impl EdgeSampling {
    /// The halo the bricks need: Step 1's and the offset-points'.
    pub fn halo(&self) -> [u64; 3] {
        let (a, b) = (edges::halo(&self.edges), self.offsets.halo());
        std::array::from_fn(|i| a[i].max(b[i]))
    }

    fn sampled(&self, index: u64) -> bool {
        self.every <= 1 || edges::mix(index ^ SAMPLE_SALT).is_multiple_of(self.every)
    }
}

/// How far beyond an offset-point (voxels of `d`, along the edge's normal) [`Side::beyond`]
/// reads.
pub const BEYOND: f64 = 1.0;

/// Decorrelates the edge sample from Step 1's blur sample (which keeps `mix(index) ≡ 0`).
const SAMPLE_SALT: u64 = 0x2545_F491_4F6C_DD1D;

/// The sampled edge-points of the core (Step 1 above `sampling.floor`, one in
/// `sampling.every`) with both their sides, sorted by global index. `samples` (f32, for
/// the offset-points' fields) is laid out over `sample`, which must contain the core grown
/// by [`EdgeSampling::halo`].
pub fn edge_samples(
    values: &[f32],
    sample: &Extent,
    core: &Extent,
    sampling: &EdgeSampling,
    scratch: &mut EdgeScratch,
) -> Result<Vec<EdgeSample>, EdgeError> {
    let found = edges::detect(
        Samples::F32(values),
        sample,
        core,
        &sampling.edges,
        sampling.floor,
        scratch,
    )?;
    let points: Vec<_> = found
        .points
        .iter()
        .filter(|p| sampling.sampled(p.index))
        .collect();
    let inputs: Vec<EdgeInput> = points
        .iter()
        .map(|p| EdgeInput {
            pos: p.p,
            normal: p.n.map(f64::from),
            gmag: p.g,
        })
        .collect();
    let d = sampling.edges.d();
    let sides = offsets::sides(values, sample, &inputs, &sampling.offsets, BEYOND * d);
    let dims = sampling.edges.dims;
    Ok(points
        .iter()
        .zip(sides)
        .map(|(p, (pair, around))| {
            debug_assert_eq!(
                global_index(dims, crate::grid::global_coord(dims, p.index)),
                p.index
            );
            let side = |q: &offsets::OffsetPoint, a: offsets::Around| Side {
                value: q.value,
                gmag: q.gmag,
                beyond: a.beyond,
                across: a.across,
                stop: q.stop,
                ridge: q.ridge,
                top: a.top,
                shape: a.shape,
            };
            EdgeSample {
                index: p.index,
                z: (p.index / (dims[0] * dims[1])) as u32,
                g: p.g,
                sigma: p.sigma,
                sides: [side(&pair[0], around[0]), side(&pair[1], around[1])],
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_bins_are_logarithmic_and_quantiles_fall_in_them() {
        let h = Histogram {
            lo: 0.0,
            hi: 1000.0,
            counts: vec![0; 10],
        };
        let j = JointHistogram::like(&h, 1.0);
        assert_eq!(j.g_bin(0.0), 0);
        assert_eq!(j.g_bin(f64::NAN), 0);
        assert_eq!(j.g_bin(j.g_min), 1);
        assert_eq!(j.g_bin(2.0 * j.g_min), 1 + G_PER_OCTAVE as usize);
        assert_eq!(j.g_bin(1e300), G_BINS - 1);
        // The top bin reaches past a full-span step.
        assert!(j.g_range(G_BINS - 1).1 >= 2.0 * 1000.0);
        for g in [3.7, 50.0, 480.0] {
            let k = j.g_bin(g);
            let (lo, hi) = j.g_range(k);
            assert!(
                lo <= g && g < hi * (1.0 + 1e-12),
                "{g}: bin {k} [{lo}, {hi})"
            );
            let mut c = [0u64; G_BINS];
            c[k] = 10;
            let q = j.g_quantile(&c, 0.5);
            assert!(q >= lo && q <= hi);
        }
    }

    #[test]
    fn the_joint_histogram_counts_each_core_voxel_once_with_its_gradient() {
        // A ramp along x: |g| = 3 everywhere inside.
        let sample = Extent::new([-2, -2, -2], [10, 8, 7]);
        let values: Vec<f32> = sample.points().map(|p| 3.0 * p[0] as f32).collect();
        let core = Extent::new([0, 0, 0], [8, 6, 5]);
        let h = Histogram {
            lo: -10.0,
            hi: 30.0,
            counts: vec![0; 40],
        };
        let empty = JointHistogram::like(&h, 1.0);
        let slabs = Slabs::of(5);
        let b = joint(&values, &sample, &core, [1.0; 3], &empty, slabs);
        assert_eq!(b.gradient.counts.iter().sum::<u64>(), core.len());
        let k = empty.g_bin(3.0);
        for j in [&b.gradient, &b.flatness] {
            let at_k: u64 = j.counts.chunks(G_BINS).map(|c| c[k]).sum();
            assert_eq!(at_k, core.len());
        }
        assert_eq!(
            b.slabs.iter().map(|s| s.1.iter().sum::<u64>()).sum::<u64>(),
            core.len()
        );
        assert_eq!(b.gradient.marginal().total(), core.len());
    }

    #[test]
    fn slabs_cover_the_depth() {
        for depth in [1, 3, 4, 9, 64, 1000] {
            let s = Slabs::of(depth);
            assert!(s.count as u64 <= MAX_SLABS);
            assert!(s.count as u64 * s.height >= depth);
            assert_eq!(s.of_z(depth as i64 - 1), s.count - 1);
        }
    }
}
