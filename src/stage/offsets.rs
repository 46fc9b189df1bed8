//! METHOD.md Step 2, "Offset-points": the two points `q = p ± (d/2)·n` beside every kept
//! edge-point, each moved downhill in `|g|` to where its material can be read.
//!
//! The descent follows METHOD.md — `q ← q − (d/2)·∇|g|(q)/|∇|g|(q)|`, stopping before a step
//! whose direction turns against the previous displacement — with two additions, because in
//! flat, noisy regions the direction rarely reverses and the published descent ran to its
//! cap for 68–98 % of the points:
//! - a principled stop: once `|g(q)|` is down to `max(T_low, 5 % of |g(p)|)` the point is
//!   in the flat part of its material (for a Gaussian edge profile, 5 % of the peak is
//!   2.45 σ from the edge) and moves no further;
//! - a cap on the steps, counted.
//!
//! **Thin parts** (METHOD.md, "What the published method does": a part thinner than the blur
//! never reaches its material's range). A plate of width `w` and contrast `Δ` over a base
//! value `b`, blurred by a Gaussian of width σ, has the profile
//! `b + Δ·[Φ((s + w/2)/σ) − Φ((s − w/2)/σ)]` across it: a ridge of height
//! `P = Δ·erf(w/(2√2σ))` and area `A = ∫(I − b) = Δ·w` (blur preserves area). The descent of
//! an offset-point on the part's side ends on or near that ridge — from a face, but also from
//! a part's rim, where the edge normal runs *along* the part. So the ridge is read where the
//! point ended, across the part: along the principal axis of the Hessian of `I` at `q` (the
//! eigenvector of the eigenvalue of largest magnitude; negative: a ridge, positive: a valley,
//! such as a thin gap). Along that axis the profile is sampled every `d/2` by Catmull-Rom
//! interpolation (trilinear interpolation flattens a peak by up to 4 % between grid points,
//! Catmull-Rom by under 1 %), its top found by climbing from `q`, and its two feet by
//! descending from the top on either side (both walks go on through wiggles of up to
//! `2·noise`). It is a ridge if it falls back on both sides by at least half its height and
//! stands `4·noise` above its lower foot. Its height, area and foot are then those of the
//! least-squares fit of `b + A·G(t − t0; τ)` (a Gaussian of width τ over a base) between where
//! the walks stopped: the extremes the walks find are biased by noise (a foot read from the
//! lowest samples sits about a noise deviation low, which raises `A` over the ~10 voxels of
//! the profile), the fit is not; and a box of width `w` blurred by σ is a Gaussian of width
//! `√(σ² + w²/12)` to within 0.3 % of its height for `w ≤ 1.25σ` (1.2 % at `w = 2σ`; parts
//! thicker still come close to their material's value). The [`Ridge`] is
//! `(P = A/(τ√(2π)), A, b)`. A step to a flat material has one foot only, and is no ridge. How a material
//! explains `(P, A, b)` under the blur, and how the blur is known well enough for it, is the
//! data term's business ([`super::energy`]).
//!
//! A point whose value lies within a given material's tolerance and within [`RIDGE_NOISE`]
//! noise deviations of its value reads that material: no ridge is looked for there
//! ([`ridge_of`]). A ridge stands that far above its foot at least, so a part whose ridge
//! ends there reaches its material, and what the walks find on a plateau is the noise's.
//! On the reconstructed scans this halves the offsets stage (1024×1024×240 part: 6.7 →
//! 3.3 s) and moves the figures by little: steel in plastic, spurious area 16.1 → 13.0 %,
//! label accuracy 77.1 → 80.8 %, median error 0.141 → 0.131 voxel; every other scan within
//! 0.1 % of label accuracy and 0.004 voxel of median error. Noise-free data reads every
//! ridge as before.
//!
//! **A thin part's faces.** Its blur pushes the maxima of `|g|` apart, to about `±σ` from
//! its middle whatever its width, so Step 1 puts both faces of a part thinner than the blur
//! too far out. Where a ridge's axis runs along the edge's normal (a face, not a rim), the
//! distance from the edge-point to the fitted middle is kept ([`Offsets::centres`]); once
//! the graph-cut has named the part's material and the other side's, [`thin_shift`] puts the
//! point half the part's width `w = A/(v_part − b)` from the middle (at least half a voxel:
//! the labels live on the grid). On a cone-beam scan of a hollow aluminium sphere with a
//! 1.5-voxel wall, median vertex error 0.47 → 0.15 voxel.
//!
//! A rod (a wire) or a ball curves across every line through its middle: the Hessian at the
//! ridge's fitted middle has two (three) large eigenvalues of the ridge's sign
//! ([`crate::stage::thin::Shape`], kept in [`Offsets::shapes`]). There the principal axis
//! is no guide to the normal (it may run along the wire's surface), so the middle along
//! the normal is fitted on the profile along the normal itself, and [`thin_shift`] puts the
//! point at the part's radius `R = rσ` from it, `r` the size whose blurred chord through
//! the middle has the ridge's area: `a(r) = A/((v_part − b)σ)`. A plate's rule would put a
//! wire's surface at `A/(2Δ)`, under its radius (the chord through the axis is its widest).
//! Rods of radius 0.6–1.6 under σ = 1 are placed within 0.05 voxel (their `|g|` maxima lie
//! up to 0.45 outside); on the reconstructed `wire` scan the edge-points around the
//! 2-voxel wire sit at a median radius of 1.10 (1.40 before), the mesh's vertices 1.27
//! (1.40; the dual contouring's vertices of so curved a surface stand outside it), median
//! vertex error 0.143 → 0.138 voxel (ISO50 0.141, which loses both wires) and folded edges
//! 10 → 0.
//!
//! **Where the edge is a step** (neither side a ridge), its own profile gives the blur:
//! `σ = (I(p + 3.5σ₀n) − I(p − 3.5σ₀n)) / (√(2π)·∂I/∂n(p))`
//! ([`OffsetPoint::step_sigma`], with `σ₀` the prior blur and the slope a central difference
//! over `±d/10`) — and its position. Step 1 put the point at the maximum of `|g|` from three
//! samples of a central-difference gradient: a second derivative of the data, whose noise
//! on a reconstructed scan (ramp-filtered, 5–7 % of the contrast per voxel at I0 = 10³)
//! scatters the points more than ISO50's level crossings. Here the whole profile across the
//! edge, `I(p + t·n)` for `|t| ≤ 2.5σ + d` every `d/2` (Catmull-Rom), is fitted by the
//! blurred step `b + Δ·Φ((t − t₀)/σ)` ([`StepFit`]: least squares, linearised in `t₀`,
//! twice), and the point moves to `t₀`: the fit weighs every sample by what it says about
//! the position, reads the levels `b`, `b + Δ` on the spot (so cupping and drift do not
//! move it, as they move ISO50), and where those levels agree with two given materials'
//! values within their own uncertainty takes those values instead. A profile the model does
//! not fit (a second interface, a junction, a thin part within its reach) keeps the point
//! where it was; one whose blur is wider or lopsided than the fit assumes (a cone-beam
//! scan's faces far from its central plane) takes the crossing of the half level between
//! its flat sides (`half_level`). Measured on an FBP scan of an aluminium cylinder at
//! I0 = 10⁵, median vertex error 0.042 → 0.033 voxel (ISO50 0.037); on the cupping phantom
//! 0.082 → 0.024 (ISO50 0.076); on a cone-beam block, 0.047 (ISO50 0.046) where the
//! gradient maxima sat a voxel inside its far faces.
//!
//! Fields between grid points are trilinear interpolations of grid values (METHOD.md
//! notation): `I`, `g` (central differences, physical units), `∇|g|` (central differences
//! of the grid `|g|`) and the Hessian (second central differences); the profiles read `I` by
//! Catmull-Rom.

use crate::geom::{dot, floor_i64};
use crate::grid::Extent;
use crate::stage::regions::nearest_material;
use crate::stage::thin::Shape;

/// Steps of the descent at most (each `d/2`): four voxels of travel.
pub const DEFAULT_MAX_STEPS: u32 = 8;
/// The descent stops where `|g|` is down to this fraction of the edge's `|g(p)|`.
pub const STOP_FRACTION: f64 = 0.05;
/// How far the profile through an offset-point reaches on either side, in units of the
/// blur σ (plus a voxel): the feet of a plate of width `w` lie `w/2 + 3σ` from its middle.
const RIDGE_REACH_SIGMAS: f64 = 5.0;
/// The profiles are sampled every this many `d`.
const PROFILE_STEP: f64 = 0.5;
/// The walks along a profile go on through wiggles up to this many noise deviations.
const WALK_NOISE: f64 = 2.0;
/// A ridge falls back by at least this share of its height on both sides.
const RIDGE_FALL: f64 = 0.5;
/// A ridge stands at least this many noise deviations above its foot.
const RIDGE_NOISE: f64 = 4.0;
/// Gauss-Newton iterations of a ridge's fit at most.
const FIT_ITERATIONS: usize = 12;
/// A step's slope is the central difference over ± this many `d` (its error, `h²/6σ²`
/// relative, is below 0.2 % for σ ≥ 1 voxel).
const STEP_SLOPE: f64 = 0.1;
/// A step's rise is read this many prior σ either side of its edge-point (99.98 % of it).
const STEP_REACH_SIGMAS: f64 = 3.5;
/// Stencil radius of the samples beyond the point sampled: ∇|g| trilinear needs the cell
/// (1), `|g|`'s central difference (1) and `g`'s (1); Catmull-Rom and the Hessian need 2.
const STENCIL: f64 = 3.0;

#[derive(Clone, Debug)]
pub struct OffsetParams {
    pub spacing: [f64; 3],
    pub max_steps: u32,
    /// `T_low` of the hysteresis (gradient units): below it the descent stops.
    pub t_low: f64,
    /// Width of the blur (PSF ⊕ voxel), physical units, that sets how far the thin-part
    /// profiles reach; `None` measures no ridge and no step.
    pub sigma: Option<f64>,
    /// Standard deviation of the noise of one voxel (CT value); 0 for noise-free data.
    pub noise: f64,
    /// The materials' values, for the levels of a step ([`StepFit`]).
    pub material_values: Vec<f64>,
    /// Their tolerances, in the same order.
    pub material_tols: Vec<f64>,
}

impl OffsetParams {
    pub fn d(&self) -> f64 {
        self.spacing.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    /// Half-length (physical) of the profile through an offset-point.
    fn ridge_reach(&self) -> f64 {
        self.sigma
            .map_or(0.0, |s| RIDGE_REACH_SIGMAS * s + self.d())
    }

    /// The halo a brick needs so every sample of every offset point of its core's
    /// edge-points lies inside its sample extent: the edge-point's sub-voxel offset from its
    /// voxel (≤ 1.5 voxels), the offset and the descent (`d/2` each step), the profile
    /// through the point where it ended, plus the stencil. (The step profile, `3.5σ` about
    /// the edge-point, reaches less far.)
    pub fn halo(&self) -> [u64; 3] {
        let d = self.d();
        let travel = (0.5 + 0.5 * self.max_steps as f64) * d;
        // A shoulder's profile (half_level) reads SHOULDER_REACH beyond the offset-point.
        let reach = travel + self.ridge_reach().max(SHOULDER_REACH * d);
        std::array::from_fn(|a| (1.5 + reach / self.spacing[a] + STENCIL).ceil() as u64)
    }
}

/// A kept edge-point as this stage needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeInput {
    /// Voxel units.
    pub pos: [f64; 3],
    /// Unit normal in physical space.
    pub normal: [f64; 3],
    pub gmag: f32,
}

/// Why a descent ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Stop {
    /// `|g|` down to the flat level.
    Flat,
    /// The next step would have turned back (METHOD.md's rule).
    Reversed,
    /// `∇|g|` vanished.
    Stationary,
    /// The step cap was reached.
    Capped,
}

/// One offset-point after its descent.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OffsetPoint {
    /// Voxel units.
    pub pos: [f64; 3],
    /// `I(q)`.
    pub value: f32,
    /// `|g(q)|`.
    pub gmag: f32,
    /// The ridge (or valley) of a thin part across the point, if it stands on one.
    pub ridge: Option<Ridge>,
    /// The blur (physical) of the edge-point's own profile where it is a step — neither
    /// side a ridge; the same on both sides.
    pub step_sigma: Option<f32>,
    pub steps: u8,
    pub stop: Stop,
}

/// An [`OffsetPoint`] as a fixed-size record of plain numbers, for the arrays the driver
/// may keep in a mapped file (`pipeline::spill`); [`PackedOffset::unpack`] returns the
/// point bit for bit.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackedOffset {
    pos: [f64; 3],
    value: f32,
    gmag: f32,
    /// `peak`, `area`, `base`; zero without a ridge.
    ridge: [f32; 3],
    /// Zero without a step blur.
    step_sigma: f32,
    steps: u8,
    /// [`Stop`] as 0–3.
    stop: u8,
    /// Bit 0: a ridge; bit 1: a step blur.
    flags: u8,
    _pad: [u8; 5],
}

impl PackedOffset {
    pub fn pack(q: &OffsetPoint) -> PackedOffset {
        let r = q.ridge.unwrap_or(Ridge {
            peak: 0.0,
            area: 0.0,
            base: 0.0,
        });
        PackedOffset {
            pos: q.pos,
            value: q.value,
            gmag: q.gmag,
            ridge: [r.peak, r.area, r.base],
            step_sigma: q.step_sigma.unwrap_or(0.0),
            steps: q.steps,
            stop: match q.stop {
                Stop::Flat => 0,
                Stop::Reversed => 1,
                Stop::Stationary => 2,
                Stop::Capped => 3,
            },
            flags: q.ridge.is_some() as u8 | (q.step_sigma.is_some() as u8) << 1,
            _pad: [0; 5],
        }
    }

    pub fn unpack(&self) -> OffsetPoint {
        OffsetPoint {
            pos: self.pos,
            value: self.value,
            gmag: self.gmag,
            ridge: (self.flags & 1 != 0).then_some(Ridge {
                peak: self.ridge[0],
                area: self.ridge[1],
                base: self.ridge[2],
            }),
            step_sigma: (self.flags & 2 != 0).then_some(self.step_sigma),
            steps: self.steps,
            stop: match self.stop {
                0 => Stop::Flat,
                1 => Stop::Reversed,
                2 => Stop::Stationary,
                _ => Stop::Capped,
            },
        }
    }
}

/// A ridge (or valley) of the profile across a thin part: signed height `peak` and area
/// `area` (physical length × CT value) over the value `base` at its lower foot.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ridge {
    pub peak: f32,
    pub area: f32,
    pub base: f32,
}

impl Ridge {
    /// The ridge height a plate of contrast `delta` (same sign as `peak`) and the observed
    /// area would show under a blur of width `sigma` (physical units); `None` if `delta`
    /// is on the wrong side.
    pub fn predicted_peak(&self, delta: f64, sigma: f64) -> Option<f64> {
        if delta * self.peak as f64 <= 0.0 {
            return None;
        }
        let w = self.area as f64 / delta;
        Some(delta * erf(w / (2.0 * std::f64::consts::SQRT_2 * sigma)))
    }
}

/// Trilinear and cubic fields over a brick's samples.
pub struct Fields<'a> {
    ext: Extent,
    shape: [usize; 3],
    stride: [usize; 3],
    values: &'a [f32],
    gmag: Vec<f32>,
    inv2s: [f32; 3],
    spacing: [f64; 3],
}

/// Catmull-Rom weights of the nodes `−1, 0, 1, 2` at fraction `t ∈ [0, 1)`.
#[inline]
fn catmull_rom(t: f64) -> [f64; 4] {
    let (t2, t3) = (t * t, t * t * t);
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

impl<'a> Fields<'a> {
    /// `values` is laid out over `ext`. `|g|` is computed at every grid point with a full
    /// central-difference stencil inside `ext` (the outer layer is left 0 and never read
    /// when the halo is right).
    pub fn new(values: &'a [f32], ext: &Extent, spacing: [f64; 3]) -> Fields<'a> {
        let s = ext.shape().map(|v| v as usize);
        let stride = [1, s[0], s[0] * s[1]];
        let inv2s = spacing.map(|v| (0.5 / v) as f32);
        let mut gmag = vec![0f32; values.len()];
        if s.iter().all(|&v| v >= 3) {
            for z in 1..s[2] - 1 {
                for y in 1..s[1] - 1 {
                    let row = y * stride[1] + z * stride[2];
                    for x in 1..s[0] - 1 {
                        let i = row + x;
                        let gx = (values[i + 1] - values[i - 1]) * inv2s[0];
                        let gy = (values[i + stride[1]] - values[i - stride[1]]) * inv2s[1];
                        let gz = (values[i + stride[2]] - values[i - stride[2]]) * inv2s[2];
                        gmag[i] = (gx * gx + gy * gy + gz * gz).sqrt();
                    }
                }
            }
        }
        Fields {
            ext: *ext,
            shape: s,
            stride,
            values,
            gmag,
            inv2s,
            spacing,
        }
    }

    /// Cell and weights of a trilinear sample at `x` (voxel units). Fractions are taken
    /// from the global coordinate (`x − ⌊x⌋`, exact), never from `x − ext.min`, which
    /// rounds when the extent starts below 0: the samples must not depend on the brick.
    #[inline]
    fn cell(&self, x: [f64; 3]) -> (usize, [f32; 3]) {
        let i: [usize; 3] =
            std::array::from_fn(|a| (floor_i64(x[a]) - self.ext.min[a]).max(0) as usize);
        let t: [f32; 3] =
            std::array::from_fn(|a| (x[a] - (i[a] as i64 + self.ext.min[a]) as f64) as f32);
        (i[0] + self.stride[1] * i[1] + self.stride[2] * i[2], t)
    }

    #[inline]
    fn trilinear(&self, x: [f64; 3], mut f: impl FnMut(usize) -> [f32; 3]) -> [f32; 3] {
        let (base, t) = self.cell(x);
        let mut acc = [0f32; 3];
        for corner in 0..8 {
            let (cx, cy, cz) = (corner & 1, (corner >> 1) & 1, corner >> 2);
            let w = (if cx == 1 { t[0] } else { 1.0 - t[0] })
                * (if cy == 1 { t[1] } else { 1.0 - t[1] })
                * (if cz == 1 { t[2] } else { 1.0 - t[2] });
            let v = f(base + cx + cy * self.stride[1] + cz * self.stride[2]);
            for a in 0..3 {
                acc[a] += w * v[a];
            }
        }
        acc
    }

    /// `I(x)`.
    pub fn value(&self, x: [f64; 3]) -> f32 {
        self.trilinear(x, |i| [self.values[i], 0.0, 0.0])[0]
    }

    /// `I(x)` by tricubic Catmull-Rom interpolation (nodes beyond the extent replicate its
    /// border).
    pub fn value_cubic(&self, x: [f64; 3]) -> f64 {
        let mut idx = [[0usize; 4]; 3];
        let mut w = [[0f64; 4]; 3];
        for a in 0..3 {
            let fi = floor_i64(x[a]);
            let f = fi as f64;
            w[a] = catmull_rom(x[a] - f);
            let top = self.shape[a] as i64 - 1;
            let base = fi - self.ext.min[a];
            for (k, slot) in idx[a].iter_mut().enumerate() {
                *slot = (base + k as i64 - 1).clamp(0, top) as usize * self.stride[a];
            }
        }
        let mut acc = 0.0;
        // Where the four x taps are not clamped they are consecutive: one slice of four
        // (one bounds check), the same products summed in the same order.
        let run = idx[0][3] == idx[0][0] + 3;
        for (&oz, &wz) in idx[2].iter().zip(&w[2]) {
            let mut plane = 0.0;
            for (&oy, &wy) in idx[1].iter().zip(&w[1]) {
                let line: f64 = if run {
                    let o = oz + oy + idx[0][0];
                    let taps: &[f32; 4] = self.values[o..o + 4].try_into().unwrap();
                    taps.iter().zip(&w[0]).map(|(&v, &wx)| wx * v as f64).sum()
                } else {
                    let row = &self.values[oz + oy..];
                    idx[0]
                        .iter()
                        .zip(&w[0])
                        .map(|(&ox, &wx)| wx * row[ox] as f64)
                        .sum()
                };
                plane += wy * line;
            }
            acc += wz * plane;
        }
        acc
    }

    /// `I(x + t·n)` by Catmull-Rom, for a unit direction `n` and a distance `t` (physical;
    /// `x` in voxel units).
    pub fn value_along(&self, x: [f64; 3], n: [f64; 3], t: f64) -> f64 {
        self.value_cubic(std::array::from_fn(|a| x[a] + t * n[a] / self.spacing[a]))
    }

    /// The Hessian of `I` at `x` (physical units): trilinear interpolation of second
    /// central differences at the grid points.
    pub fn hessian(&self, x: [f64; 3]) -> [[f64; 3]; 3] {
        let mut base = [0usize; 3];
        let mut t = [0f64; 3];
        for a in 0..3 {
            let hi = self.shape[a].saturating_sub(3).max(1) as i64;
            let f = (floor_i64(x[a]) - self.ext.min[a]).clamp(1, hi);
            base[a] = f as usize;
            t[a] = (x[a] - (f + self.ext.min[a]) as f64).clamp(0.0, 1.0);
        }
        let (v, s, sp) = (self.values, self.stride, self.spacing);
        let at = |i: usize| v[i] as f64;
        let mut h = [0f64; 6];
        for corner in 0..8 {
            let c = [corner & 1, (corner >> 1) & 1, corner >> 2];
            let w: f64 = (0..3)
                .map(|a| if c[a] == 1 { t[a] } else { 1.0 - t[a] })
                .product();
            if w == 0.0 {
                continue;
            }
            let i: usize = (0..3).map(|a| (base[a] + c[a]) * s[a]).sum();
            let centre = at(i);
            for a in 0..3 {
                h[a] += w * (at(i + s[a]) + at(i - s[a]) - 2.0 * centre) / (sp[a] * sp[a]);
            }
            for (k, (a, b)) in [(0, 1), (0, 2), (1, 2)].into_iter().enumerate() {
                let cross = at(i + s[a] + s[b]) - at(i + s[a] - s[b]) - at(i - s[a] + s[b])
                    + at(i - s[a] - s[b]);
                h[3 + k] += w * cross / (4.0 * sp[a] * sp[b]);
            }
        }
        [[h[0], h[3], h[4]], [h[3], h[1], h[5]], [h[4], h[5], h[2]]]
    }

    /// `g(x)`, the trilinear interpolation of the grid gradients.
    pub fn gradient(&self, x: [f64; 3]) -> [f32; 3] {
        let (v, s, h) = (self.values, self.stride, self.inv2s);
        self.trilinear(x, |i| {
            [
                (v[i + 1] - v[i - 1]) * h[0],
                (v[i + s[1]] - v[i - s[1]]) * h[1],
                (v[i + s[2]] - v[i - s[2]]) * h[2],
            ]
        })
    }

    /// `∇|g|(x)`.
    pub fn grad_gmag(&self, x: [f64; 3]) -> [f32; 3] {
        let (g, s, h) = (&self.gmag, self.stride, self.inv2s);
        self.trilinear(x, |i| {
            [
                (g[i + 1] - g[i - 1]) * h[0],
                (g[i + s[1]] - g[i - s[1]]) * h[1],
                (g[i + s[2]] - g[i - s[2]]) * h[2],
            ]
        })
    }
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `erf`, from Step 1's `erfc` (fractional error below 1.2·10⁻⁷).
pub fn erf(x: f64) -> f64 {
    1.0 - super::edges::sigma::erfc(x)
}

/// The eigenvalue of largest magnitude of the symmetric matrix `m` and its unit
/// eigenvector (cyclic Jacobi rotations).
pub fn principal_axis(m: [[f64; 3]; 3]) -> (f64, [f64; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..32 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        if off.is_nan() || off <= 1e-30 * diag {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            // `√(θ² + 1)` without the library's hypot (a call): |θ| is far below overflow
            // here, and above 1e150 the rotation is the identity to f64 precision.
            let root = if theta.abs() < 1e150 {
                (theta * theta + 1.0).sqrt()
            } else {
                theta.abs()
            };
            let t = if theta >= 0.0 { 1.0 } else { -1.0 } / (theta.abs() + root);
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (kp, kq) = (row[p], row[q]);
                row[p] = c * kp - s * kq;
                row[q] = s * kp + c * kq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let (kp, kq) = (row[p], row[q]);
                row[p] = c * kp - s * kq;
                row[q] = s * kp + c * kq;
            }
        }
    }
    let i = (0..3)
        .max_by(|&x, &y| a[x][x].abs().total_cmp(&a[y][y].abs()))
        .unwrap_or(0);
    (a[i][i], [v[0][i], v[1][i], v[2][i]])
}

/// The descent of one offset-point from `p` towards `side · n`.
fn descend(f: &Fields, e: &EdgeInput, side: f64, prm: &OffsetParams) -> OffsetPoint {
    let d = prm.d();
    let sp = prm.spacing;
    let stop_level = prm.t_low.max(STOP_FRACTION * e.gmag as f64) as f32;
    let mut disp: [f64; 3] = std::array::from_fn(|a| side * 0.5 * d * e.normal[a]);
    let mut q: [f64; 3] = std::array::from_fn(|a| e.pos[a] + disp[a] / sp[a]);
    let mut steps = 0u32;
    let stop = loop {
        if norm(f.gradient(q)) <= stop_level {
            break Stop::Flat;
        }
        if steps >= prm.max_steps {
            break Stop::Capped;
        }
        let gg = f.grad_gmag(q);
        let len = norm(gg) as f64;
        if len == 0.0 {
            break Stop::Stationary;
        }
        let next: [f64; 3] = std::array::from_fn(|a| -0.5 * d * gg[a] as f64 / len);
        if next[0] * disp[0] + next[1] * disp[1] + next[2] * disp[2] < 0.0 {
            break Stop::Reversed;
        }
        for a in 0..3 {
            q[a] += next[a] / sp[a];
        }
        disp = next;
        steps += 1;
    };
    let value = f.value(q);
    OffsetPoint {
        pos: q,
        value,
        gmag: norm(f.gradient(q)),
        ridge: None,
        step_sigma: None,
        steps: steps as u8,
        stop,
    }
}

/// The profile `sgn·I(q + t·u)` at `t = (i − k)·h`, `i ∈ [0, 2k]`, sampled by Catmull-Rom on
/// first use (most walks stop well before the ends).
struct Profile<'p, 'a> {
    f: &'p Fields<'a>,
    q: [f64; 3],
    /// `h·u` in voxel units.
    step: [f64; 3],
    k: usize,
    sgn: f64,
    y: &'p mut Vec<f64>,
}

impl Profile<'_, '_> {
    fn len(&self) -> usize {
        self.y.len()
    }

    fn at(&mut self, i: usize) -> f64 {
        if self.y[i].is_nan() {
            let t = i as f64 - self.k as f64;
            let x: [f64; 3] = std::array::from_fn(|a| self.q[a] + t * self.step[a]);
            self.y[i] = self.sgn * self.f.value_cubic(x);
        }
        self.y[i]
    }

    /// From `from`, in direction `dir`, while the profile does not turn against `sense`
    /// (+1: climbing, −1: descending) by more than `tol`: the index of the extreme reached
    /// and the index where the walk stopped.
    fn walk(&mut self, from: usize, dir: isize, sense: f64, tol: f64) -> (usize, usize) {
        let (mut j, mut best) = (from, from);
        let mut extreme = self.at(from);
        loop {
            let Some(next) = j.checked_add_signed(dir).filter(|&n| n < self.len()) else {
                return (best, j);
            };
            let v = self.at(next);
            if sense * (v - extreme) < -tol {
                return (best, j);
            }
            j = next;
            if sense * (v - extreme) > 0.0 {
                (best, extreme) = (j, v);
            }
        }
    }

    /// Mean over `j ± 2` samples (within range): a foot's level, steadier than one sample
    /// under noise.
    fn level(&mut self, j: usize) -> f64 {
        let (lo, hi) = (j.saturating_sub(2), (j + 2).min(self.len() - 1));
        (lo..=hi).map(|i| self.at(i)).sum::<f64>() / (hi - lo + 1) as f64
    }
}

/// The least-squares fit of `b + A·G(t − t0; τ)` (`G` the unit-area Gaussian of width τ) to
/// the samples `y[i]` at `t = i·h`: `(b, A, t0, τ)`. `b` and `A` are solved in closed form
/// for each `(t0, ln τ)`, which Gauss-Newton (numerical Jacobian, halved steps) refines from
/// `start`.
fn fit_gaussian(y: &[f64], h: f64, start: (f64, f64)) -> Option<(f64, f64, f64, f64)> {
    let n = y.len() as f64;
    let sy: f64 = y.iter().sum();
    let norm = 1.0 / (2.0 * std::f64::consts::PI).sqrt();
    // Residuals into `r` for (t0, ln τ); the linear coefficients and the sum of squares.
    let eval = |t0: f64, lt: f64, r: &mut Vec<f64>| -> Option<(f64, f64, f64)> {
        let tau = lt.exp();
        if !(tau.is_finite() && tau > 1e-3 * h) {
            return None;
        }
        // exp(−u²/2) at u = (i·h − t0)/τ by recurrence: three exponentials, not one a sample.
        let (du, u0) = (h / tau, -t0 / tau);
        let (mut e, mut ratio, decay) = (
            (-0.5 * u0 * u0).exp(),
            (-u0 * du - 0.5 * du * du).exp(),
            (-du * du).exp(),
        );
        r.clear();
        r.extend((0..y.len()).map(|_| {
            let g = norm / tau * e;
            e *= ratio;
            ratio *= decay;
            g
        }));
        let (sg, sgg, sgy) = r.iter().zip(y).fold((0.0, 0.0, 0.0), |(a, b, c), (g, v)| {
            (a + g, b + g * g, c + g * v)
        });
        let det = n * sgg - sg * sg;
        if det.is_nan() || det.abs() <= 1e-12 * n * sgg {
            return None;
        }
        let amp = (n * sgy - sg * sy) / det;
        let base = (sy - amp * sg) / n;
        let mut rss = 0.0;
        for (g, v) in r.iter_mut().zip(y) {
            *g = base + amp * *g - v;
            rss += *g * *g;
        }
        Some((base, amp, rss))
    };
    let (mut t0, mut lt) = (start.0, start.1.ln());
    let (mut r0, mut r1, mut r2) = (Vec::new(), Vec::new(), Vec::new());
    let (mut base, mut amp, mut rss) = eval(t0, lt, &mut r0)?;
    let (dt, dl) = (1e-4 * h, 1e-4);
    for _ in 0..FIT_ITERATIONS {
        eval(t0 + dt, lt, &mut r1)?;
        eval(t0, lt + dl, &mut r2)?;
        // Normal equations of the numerical Jacobian J = [(r1 − r0)/dt, (r2 − r0)/dl].
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for ((&e0, &e1), &e2) in r0.iter().zip(&r1).zip(&r2) {
            let (j1, j2) = ((e1 - e0) / dt, (e2 - e0) / dl);
            a11 += j1 * j1;
            a12 += j1 * j2;
            a22 += j2 * j2;
            b1 += j1 * e0;
            b2 += j2 * e0;
        }
        let det = a11 * a22 - a12 * a12;
        if det.is_nan() || det <= 0.0 {
            break;
        }
        let (mut s1, mut s2) = (-(a22 * b1 - a12 * b2) / det, -(a11 * b2 - a12 * b1) / det);
        let mut improved = false;
        for _ in 0..8 {
            if let Some((b, a, e)) = eval(t0 + s1, lt + s2, &mut r1)
                && e < rss
            {
                (t0, lt, base, amp) = (t0 + s1, lt + s2, b, a);
                improved = rss - e > 1e-12 * rss;
                rss = e;
                std::mem::swap(&mut r0, &mut r1);
                break;
            }
            s1 *= 0.5;
            s2 *= 0.5;
        }
        if !improved {
            break;
        }
    }
    Some((base, amp, t0, lt.exp()))
}

/// The ridge or valley of a thin part across `q`, if `q` stands on one (see the module
/// docs). `buf` is scratch.
fn ridge_at(
    f: &Fields,
    q: [f64; 3],
    prm: &OffsetParams,
    buf: &mut Vec<f64>,
) -> Option<(Ridge, Axis)> {
    prm.sigma?;
    let (lambda, u) = principal_axis(f.hessian(q));
    ridge_along(f, q, u, lambda, prm, buf)
}

/// [`ridge_at`] along the unit direction `u` (physical), `lambda` the curvature of `I`
/// along it (its sign: a ridge or a valley).
fn ridge_along(
    f: &Fields,
    q: [f64; 3],
    u: [f64; 3],
    lambda: f64,
    prm: &OffsetParams,
    buf: &mut Vec<f64>,
) -> Option<(Ridge, Axis)> {
    prm.sigma?;
    if lambda.is_nan() || lambda == 0.0 {
        return None;
    }
    // Work on `sgn·I`, so that the part is always a ridge.
    let h = PROFILE_STEP * prm.d();
    let k = (prm.ridge_reach() / h).ceil() as usize;
    buf.clear();
    buf.resize(2 * k + 1, f64::NAN);
    let mut y = Profile {
        f,
        q,
        step: std::array::from_fn(|a| h * u[a] / prm.spacing[a]),
        k,
        sgn: if lambda < 0.0 { 1.0 } else { -1.0 },
        y: buf,
    };
    let tol = WALK_NOISE * prm.noise;
    let (up_l, up_r) = (y.walk(k, -1, 1.0, tol).0, y.walk(k, 1, 1.0, tol).0);
    let top = if y.at(up_l) > y.at(up_r) { up_l } else { up_r };
    if top == 0 || top == 2 * k {
        return None;
    }
    let ((foot_l, end_l), (foot_r, end_r)) =
        (y.walk(top, -1, -1.0, tol), y.walk(top, 1, -1.0, tol));
    let (yl, yr) = (y.level(foot_l), y.level(foot_r));
    let rough = y.at(top) - yl.min(yr);
    if rough.is_nan()
        || rough <= RIDGE_NOISE * prm.noise
        || y.at(top) - yl.max(yr) < RIDGE_FALL * rough
    {
        return None;
    }
    let sgn = y.sgn;
    let y = &y.y[..];
    // The ridge between where the walks down stopped, fitted.
    let span = &y[end_l..=end_r];
    let rough_area = span.iter().map(|v| v - yl.min(yr)).sum::<f64>() * h;
    let width = (rough_area / (rough * (2.0 * std::f64::consts::PI).sqrt())).max(h);
    let (base, area, t0, tau) = fit_gaussian(span, h, ((top - end_l) as f64 * h, width))?;
    let height = area / (tau * (2.0 * std::f64::consts::PI).sqrt());
    if !(area > 0.0 && height > RIDGE_NOISE * prm.noise && tau > h && tau < prm.ridge_reach()) {
        return None;
    }
    // The fitted centre, `t` along `u` from `q`.
    let t = end_l as f64 * h + t0 - k as f64 * h;
    Some((
        Ridge {
            peak: (sgn * height) as f32,
            area: (sgn * area) as f32,
            base: (sgn * base) as f32,
        },
        Axis {
            centre: std::array::from_fn(|a| q[a] + t * u[a] / prm.spacing[a]),
            dir: u,
        },
    ))
}

/// The ridge the offset-point `q` stands on ([`ridge_at`]), none where its value lies within
/// [`RIDGE_NOISE`] noise deviations of a given material's value (and its tolerance): it
/// reads that material, and no ridge is looked for (module docs, "Thin parts").
fn ridge_of(
    f: &Fields,
    q: &OffsetPoint,
    prm: &OffsetParams,
    buf: &mut Vec<f64>,
) -> Option<(Ridge, Axis)> {
    let v = q.value as f64;
    let reach = RIDGE_NOISE * prm.noise;
    let in_range = prm
        .material_values
        .iter()
        .zip(&prm.material_tols)
        .any(|(m, t)| (v - m).abs() <= t.min(reach));
    if in_range {
        None
    } else {
        ridge_at(f, q.pos, prm, buf)
    }
}

/// Where a ridge's fitted middle lies (voxel units) and the axis across the part
/// (physical unit vector).
#[derive(Clone, Copy, Debug)]
struct Axis {
    centre: [f64; 3],
    dir: [f64; 3],
}

/// The blur (physical) of the step profile through the edge-point `e`.
fn step_sigma(f: &Fields, e: &EdgeInput, prm: &OffsetParams) -> Option<f32> {
    let sigma = prm.sigma?;
    let at = |t: f64| f.value_along(e.pos, e.normal, t);
    let h = STEP_SLOPE * prm.d();
    let slope = (at(h) - at(-h)) / (2.0 * h);
    let reach = STEP_REACH_SIGMAS * sigma;
    let rise = at(reach) - at(-reach);
    let s = rise / (slope * (2.0 * std::f64::consts::PI).sqrt());
    (s.is_finite() && s > 0.0).then_some(s as f32)
}

/// The least-squares blurred step through the profile across a step edge (module docs,
/// "Where the edge is a step"): the samples `y_i = I(p + t_i·n)`, `t_i = (i − k)·h`, fitted
/// by `b + Δ·Φ((t − t₀)/σ)` linearised about `t₀ = 0`,
/// `b + Δ·Φ(t/σ) − (Δ·t₀)·φ(t/σ)/σ`: linear in `(b, Δ, Δ·t₀)`, so the fit is a fixed
/// `3 × N` matrix applied to the samples, made once per blur.
pub struct StepFit {
    /// Rows of `(AᵀA)⁻¹Aᵀ`: `b`, `Δ`, `Δ·t₀`.
    rows: [Vec<f64>; 3],
    /// The model's columns at the samples: `1`, `Φ(t_i/σ)`, `−φ(t_i/σ)/σ`.
    cols: [Vec<f64>; 3],
    h: f64,
    k: usize,
    /// Standard errors of the levels `b` and `b + Δ` for samples of unit noise.
    level_se: (f64, f64),
}

impl StepFit {
    /// The fit for a blur `sigma` (physical) on a grid of interval `d`: samples every
    /// [`STEP_FIT_STEP`]·`d` over `±(STEP_FIT_SIGMAS·σ + d)`.
    pub fn new(sigma: f64, d: f64) -> Option<StepFit> {
        let h = STEP_FIT_STEP * d;
        let k = ((STEP_FIT_SIGMAS * sigma + d) / h).ceil() as usize;
        let n = 2 * k + 1;
        let t = |i: usize| (i as f64 - k as f64) * h;
        let norm = 1.0 / (2.0 * std::f64::consts::PI).sqrt();
        let cols: [Vec<f64>; 3] = [
            vec![1.0; n],
            (0..n)
                .map(|i| 0.5 * (1.0 + erf(t(i) / (sigma * std::f64::consts::SQRT_2))))
                .collect(),
            (0..n)
                .map(|i| -norm * (-0.5 * (t(i) / sigma).powi(2)).exp() / sigma)
                .collect(),
        ];
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        for a in 0..3 {
            for b in 0..3 {
                ata[(a, b)] = (0..n).map(|i| cols[a][i] * cols[b][i]).sum();
            }
        }
        let inv = ata.try_inverse()?;
        let rows = std::array::from_fn(|a| {
            (0..n)
                .map(|i| (0..3).map(|b| inv[(a, b)] * cols[b][i]).sum())
                .collect()
        });
        let level_se = (
            inv[(0, 0)].sqrt(),
            (inv[(0, 0)] + 2.0 * inv[(0, 1)] + inv[(1, 1)]).sqrt(),
        );
        Some(StepFit {
            rows,
            cols,
            h,
            k,
            level_se,
        })
    }

    /// The shift `t₀` (physical, along `n`) of the step through the edge-point at `pos`
    /// (normal `n`), iterated about the first estimate until a step is below
    /// [`STEP_FIT_SETTLED`] (twice at most); `None` where the profile is no
    /// clean step (the fit's rms residual above [`STEP_FIT_RESIDUAL`] of its contrast) or
    /// the shift is beyond [`STEP_FIT_MAX_SHIFT`]·`d`. Where the fitted levels lie within
    /// [`STEP_FIT_LEVEL_SE`] standard errors of two given materials' values (nearest to
    /// each), the shift is fitted again with those values as the levels: known levels make
    /// a steadier position than levels read from the same noisy profile, and drifted ones
    /// (cupping) are not taken.
    pub fn shift(
        &self,
        f: &Fields,
        pos: [f64; 3],
        n: [f64; 3],
        prm: &OffsetParams,
        y: &mut Vec<f64>,
    ) -> Option<f64> {
        let sample = |t0: f64, y: &mut Vec<f64>| {
            y.clear();
            y.extend(
                (0..2 * self.k + 1)
                    .map(|i| f.value_along(pos, n, t0 + (i as f64 - self.k as f64) * self.h)),
            );
        };
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>();
        let within = |t0: f64| t0.abs() <= STEP_FIT_MAX_SHIFT * prm.d();
        let (mut t0, mut levels, mut noise) = (0.0, (0.0, 0.0), 0.0);
        for _ in 0..2 {
            sample(t0, y);
            let c: [f64; 3] = std::array::from_fn(|a| dot(&self.rows[a], y));
            if c[1] == 0.0 || !c[1].is_finite() {
                return None;
            }
            let rss: f64 = y
                .iter()
                .enumerate()
                .map(|(i, v)| (v - c[0] - c[1] * self.cols[1][i] - c[2] * self.cols[2][i]).powi(2))
                .sum();
            if (rss / y.len() as f64).sqrt() > STEP_FIT_RESIDUAL * c[1].abs() {
                return None;
            }
            noise = (rss / (y.len() - 3) as f64).sqrt();
            let dt = c[2] / c[1];
            t0 += dt;
            if !within(t0) {
                return None;
            }
            levels = (c[0], c[0] + c[1]);
            // The linearisation's error is second order in the step: small enough now.
            if dt.abs() <= STEP_FIT_SETTLED * prm.d() {
                break;
            }
        }
        let near = |v: f64, se: f64| {
            nearest_value(v, &prm.material_values)
                .filter(|m| (v - m).abs() <= STEP_FIT_LEVEL_SE * se * noise)
        };
        if let (Some(lo), Some(hi)) = (
            near(levels.0, self.level_se.0),
            near(levels.1, self.level_se.1),
        ) && lo != hi
        {
            // `y − lo − (hi − lo)·Φ = (hi − lo)·t₀·(−φ/σ)`: the shift column alone. From the
            // free fit's position one step is second-order close.
            sample(t0, y);
            let r: f64 = y
                .iter()
                .enumerate()
                .map(|(i, v)| self.cols[2][i] * (v - lo - (hi - lo) * self.cols[1][i]))
                .sum();
            t0 += r / dot(&self.cols[2], &self.cols[2]) / (hi - lo);
            if !within(t0) {
                return None;
            }
        }
        Some(t0)
    }
}

/// Where the profile is no blurred step of the expected width (the blur is wider or
/// lopsided, as a cone-beam scan blurs faces far from its central plane along the axis):
/// the crossing of the half level between the two sides' flat values, read at the
/// offset-points (which descend as far as the edge is wide) and [`HALF_LEVEL_SAMPLES`]
/// beyond them along `n` — or, where a descent ran out of steps on a long tail, the given
/// material's value nearest that reading; the crossing nearest the edge-point within
/// [`HALF_LEVEL_MAX_SHIFT`]·`d`, linear between samples `d/4` apart. This is ISO50 with
/// the local levels.
///
/// Where one side stands on its material's flat and the other on a *shoulder* of the same
/// step (its descent ran out, or stopped between two maxima of `|g|` with `|g|` still
/// [`SHOULDER_GMAG`] of the edge's, and beyond it the profile climbs on to the next given
/// material's value within its tolerance), the shoulder's level is that material's value
/// and the crossing may lie up to [`SHOULDER_MAX_SHIFT`]·`d` toward it: on a cone-beam scan
/// of an aluminium block with steel parts, whose bottom face lies 24 voxels off the central
/// plane and spreads over eight, the spurious interface area falls from 4.7 % to 2.2 %
/// (ISO50 1.8 %). Where a side stands on such a shoulder, this crossing goes before the
/// step fit, which takes the steep half of a lopsided step for the whole: on a cone-beam
/// scan of an aluminium cylinder with steel parts, whose end faces lie 22 voxels off the
/// plane, the spurious area falls from 5.0 % to 2.6 % and the label accuracy rises from
/// 94.2 % to 97.0 % (ISO50 0.8 %, 99.2 %).
fn half_level(f: &Fields, e: &EdgeInput, pair: &[OffsetPoint; 2], prm: &OffsetParams) -> HalfLevel {
    let d = prm.d();
    let at = |x: [f64; 3], t: f64| f.value_along(x, e.normal, t);
    let on_material = |v: f64| on_material(v, prm);
    // A side's level, and where it stands on a shoulder, the level beyond it.
    let level = |q: &OffsetPoint, side: f64| -> (f64, Option<f64>) {
        let local = (0..HALF_LEVEL_SAMPLES)
            .map(|k| at(q.pos, side * k as f64 * 0.5 * d))
            .sum::<f64>()
            / HALF_LEVEL_SAMPLES as f64;
        // A descent that ran out of steps before the flat stands on the edge's tail: its
        // side's level is the given material's that the tail heads to.
        let plain = match q.stop {
            Stop::Capped => nearest_value(local, &prm.material_values).unwrap_or(local),
            _ => local,
        };
        // On a shoulder ([`on_shoulder`]) the profile goes on climbing (descending on the
        // −n side) until it reaches, within its tolerance, the given material's value next
        // beyond the reading — that value is the level. (A thin part's ridge turns back
        // before.)
        let shoulder = on_shoulder(q, e, prm);
        // The farthest the profile climbs (in this side's sense) from the reading on.
        let climb = || {
            let mut far = side * at(q.pos, 0.0);
            for k in 1..=(SHOULDER_REACH / 0.5) as usize {
                let v = side * at(q.pos, side * k as f64 * 0.5 * d);
                if v < far {
                    break;
                }
                far = v;
            }
            far
        };
        let beyond = shoulder
            .then(|| material_beyond(local, side, &prm.material_values))
            .flatten()
            .filter(|&j| {
                let tol = prm.material_tols.get(j).copied().unwrap_or(0.0);
                climb() >= side * prm.material_values[j] - tol
            });
        (plain, beyond.map(|j| prm.material_values[j]))
    };
    let (hi, lo) = (level(&pair[0], 1.0), level(&pair[1], -1.0));
    // One wide step between two materials: the other side stands on its material's flat.
    let (hi, hi_wide, lo, lo_wide) = match (hi, lo) {
        ((_, Some(h)), (l, None)) if on_material(l) => (h, true, l, false),
        ((h, None), (_, Some(l))) if on_material(h) => (h, false, l, true),
        ((h, _), (l, _)) => (h, false, l, false),
    };
    let half = 0.5 * (hi + lo);
    let wide = hi_wide || lo_wide;
    if !(hi - lo).is_finite() || hi == lo {
        return HalfLevel { shift: None, wide };
    }
    let h = 0.25 * d;
    // The crossing of a wide step lies toward its shoulder, up to SHOULDER_MAX_SHIFT.
    let reach = |wide: bool| {
        if wide {
            SHOULDER_MAX_SHIFT
        } else {
            HALF_LEVEL_MAX_SHIFT
        }
    };
    let steps = [reach(hi_wide), reach(lo_wide)].map(|r| (r / 0.25).round() as i64);
    let g = |i: i64| at(e.pos, i as f64 * h) - half;
    let g0 = g(0);
    // Outward from the point, the first sign change on either side (the nearer wins).
    let mut prev = [g0, g0];
    for i in 1..=steps[0].max(steps[1]) {
        for (k, dir) in [1i64, -1].into_iter().enumerate() {
            if i > steps[k] {
                continue;
            }
            let v = g(dir * i);
            if (v > 0.0) != (prev[k] > 0.0) {
                let frac = prev[k] / (prev[k] - v);
                let shift = Some(dir as f64 * (i as f64 - 1.0 + frac) * h);
                return HalfLevel { shift, wide };
            }
            prev[k] = v;
        }
    }
    HalfLevel { shift: None, wide }
}

/// What [`half_level`] finds.
#[derive(Clone, Copy, Debug)]
struct HalfLevel {
    /// The shift along `n` (physical) to the crossing, if there is one within reach.
    shift: Option<f64>,
    /// Whether one side stands on a confirmed shoulder of a wide step.
    wide: bool,
}

/// Whether `v` lies within the tolerance of the given material nearest it.
fn on_material(v: f64, prm: &OffsetParams) -> bool {
    let j = nearest_material(v, &prm.material_values);
    prm.material_tols
        .get(j)
        .is_some_and(|&tol| (v - prm.material_values[j]).abs() <= tol)
}

/// Whether an offset-point may stand on a *shoulder* of one wide step (a cone-beam scan's
/// faces far from its central plane) rather than on its material's flat: its descent ran
/// out of steps, or stopped between two maxima of `|g|` while `|g|` is still
/// [`SHOULDER_GMAG`] of the edge's, on a reading that is no given material's within its
/// tolerance (a thin layer between two others reads its own).
fn on_shoulder(q: &OffsetPoint, e: &EdgeInput, prm: &OffsetParams) -> bool {
    !on_material(q.value as f64, prm)
        && match q.stop {
            Stop::Capped => true,
            Stop::Reversed => q.gmag as f64 >= SHOULDER_GMAG * e.gmag as f64,
            _ => false,
        }
}

/// The material whose value is nearest `v` on the side `sense` of it (+1: above, −1: below).
fn material_beyond(v: f64, sense: f64, values: &[f64]) -> Option<usize> {
    (0..values.len())
        .filter(|&j| (values[j] - v) * sense > 0.0)
        .min_by(|&a, &b| (values[a] - v).abs().total_cmp(&(values[b] - v).abs()))
}

/// The value among `values` nearest `v` (ISO50's choice: [`nearest_material`]).
fn nearest_value(v: f64, values: &[f64]) -> Option<f64> {
    values.get(nearest_material(v, values)).copied()
}

/// Samples per side of the flat levels of [`half_level`] (`d/2` apart from the offset-point
/// outward).
const HALF_LEVEL_SAMPLES: usize = 3;
/// A descent that stops between two maxima of `|g|` with `|g|` still at this share of the
/// edge's stands on a shoulder of the step, not on its flat ([`half_level`]).
const SHOULDER_GMAG: f64 = 0.5;
/// The half-level crossing lies at most this many `d` from the edge-point ...
const HALF_LEVEL_MAX_SHIFT: f64 = 1.5;
/// ... and this many toward a shoulder ([`SHOULDER_GMAG`]), whose step is wider.
const SHOULDER_MAX_SHIFT: f64 = 2.5;
/// A shoulder's profile reaches its material's value within this many `d` beyond it.
const SHOULDER_REACH: f64 = 3.0;

/// The step fit samples every this many `d`.
const STEP_FIT_STEP: f64 = 0.5;
/// ... over this many blur σ (plus a voxel) either side of the edge-point.
const STEP_FIT_SIGMAS: f64 = 2.5;
/// A profile whose rms residual from the fitted step exceeds this share of its contrast is
/// no clean step (another interface, a junction, a thin part within reach).
const STEP_FIT_RESIDUAL: f64 = 0.08;
/// A fitted level is taken for a given material's value within this many of its standard
/// errors (the fit's residual as the noise): closer than its own uncertainty, not drifted.
const STEP_FIT_LEVEL_SE: f64 = 4.0;
/// A fit step below this many `d` ends the iteration (the next would move the point by
/// its square, under a hundredth of a voxel).
const STEP_FIT_SETTLED: f64 = 0.1;
/// The fitted step lies at most this many `d` from the edge-point.
const STEP_FIT_MAX_SHIFT: f64 = 0.75;

/// Both offset-points (`+n` side first) of every edge-point, and where the edge is a step,
/// the shift along `n` (physical) that puts the point on its fitted step ([`StepFit`]).
/// `values` is laid out over `ext`, which must cover `core.pad_by(params.halo())` for
/// edge-points in `core`.
pub fn offsets(
    values: &[f32],
    ext: &Extent,
    edges: &[EdgeInput],
    params: &OffsetParams,
) -> Offsets {
    let f = Fields::new(values, ext, params.spacing);
    let mut buf = Vec::new();
    let fit = params.sigma.and_then(|s| StepFit::new(s, params.d()));
    let mut shifts = Vec::with_capacity(edges.len());
    let mut centres = Vec::with_capacity(edges.len());
    let mut shapes = Vec::with_capacity(edges.len());
    let pairs = edges
        .iter()
        .map(|e| {
            let mut pair = [descend(&f, e, 1.0, params), descend(&f, e, -1.0, params)];
            let mut centre = [f32::NAN; 2];
            let mut shape = [Shape::Plate; 2];
            for ((q, c), sh) in pair.iter_mut().zip(centre.iter_mut()).zip(&mut shape) {
                let r = ridge_of(&f, q, params, &mut buf);
                q.ridge = r.map(|r| r.0);
                let Some((_, axis)) = r else { continue };
                let along_n = |axis: &Axis| {
                    (0..3)
                        .map(|a| (axis.centre[a] - e.pos[a]) * params.spacing[a] * e.normal[a])
                        .sum::<f64>() as f32
                };
                *sh = shape_at(&f, axis.centre);
                if *sh != Shape::Plate {
                    // A rod or a ball curves across every line through its middle: its
                    // middle along the edge's normal is the fit along the normal.
                    let hn = f.hessian(q.pos).map(|row| dot(row, e.normal));
                    let curv = dot(e.normal, hn);
                    if let Some((_, on_n)) =
                        ridge_along(&f, q.pos, e.normal, curv, params, &mut buf)
                    {
                        *c = along_n(&on_n);
                    }
                } else if dot(axis.dir, e.normal).abs() >= THIN_AXIS_COS {
                    *c = along_n(&axis);
                }
            }
            centres.push(centre);
            shapes.push(shape);
            let mut shift = 0.0;
            if pair.iter().all(|q| q.ridge.is_none()) {
                let s = step_sigma(&f, e, params);
                for q in pair.iter_mut() {
                    q.step_sigma = s;
                }
                if let Some(fit) = &fit {
                    // A wide step, one side on a confirmed shoulder: the step fit reads
                    // the steeper half of it as the whole (its lower level the
                    // shoulder's), so the half level between the materials goes first.
                    let wide = pair
                        .iter()
                        .any(|q| on_shoulder(q, e, params))
                        .then(|| half_level(&f, e, &pair, params))
                        .filter(|h| h.wide);
                    shift = match wide {
                        Some(h) => h
                            .shift
                            .or_else(|| fit.shift(&f, e.pos, e.normal, params, &mut buf)),
                        None => fit
                            .shift(&f, e.pos, e.normal, params, &mut buf)
                            .or_else(|| half_level(&f, e, &pair, params).shift),
                    }
                    .unwrap_or(0.0);
                }
            }
            shifts.push(shift as f32);
            pair
        })
        .collect();
    Offsets {
        pairs,
        shifts,
        centres,
        shapes,
    }
}

/// The shape of the part whose ridge's fitted middle is `x`, from the Hessian there.
fn shape_at(f: &Fields, x: [f64; 3]) -> Shape {
    let h = f.hessian(x);
    let e = nalgebra::Matrix3::from_fn(|i, j| h[i][j]).symmetric_eigenvalues();
    Shape::of_hessian([e[0], e[1], e[2]])
}

/// What [`sides`] reads around an offset-point besides the point itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Around {
    /// `I` the given distance further along the edge's normal on the point's side.
    pub beyond: f32,
    /// The largest `|I(q) − (I(q + h·u) + I(q − h·u))/2|` over the principal axis `u` of the
    /// Hessian at `q` and the three grid axes, `h` the same distance: how far `q` stands
    /// above (or below) its surroundings across a thin part or beside a junction, which a
    /// material's plateau does not.
    pub across: f32,
    /// On a ridge (or valley), `I` at its fitted middle: the part's own height, which a
    /// Gaussian fitted to a part thick enough to level off overshoots. NaN elsewhere, and
    /// where the middle slopes along the part by more than [`TOP_SLOPE`] of the ridge's
    /// height per blur width (beyond [`TOP_NOISE`] noise deviations per voxel): near a
    /// rim or a corner, where the part falls short of its height (by 1.2 % at that slope).
    pub top: f32,
    /// With [`Around::top`], the part's shape there ([`shape_at`]).
    pub shape: Shape,
}

/// See [`Around::top`]: `φ(2.27) = 0.03`, `1 − Φ(2.27) = 1.2 %`.
const TOP_SLOPE: f64 = 0.03;
const TOP_NOISE: f64 = 3.0;

/// The two descended offset-points of every edge-point (`+n` side first), each with the
/// ridge of the thin part it stands on, if any, and the values around it ([`Around`],
/// `reach` physical away) — what [`offsets`] reads of the values on both sides of an
/// edge, without placing the edge (no step fit, no half level), for [`crate::suggest`],
/// which reads the materials off them before any is known (a side stands on a material's
/// plateau where the values around are the same). The same points as [`offsets`] gives,
/// bit for bit. `values` is laid out over `ext`, which must cover
/// `core.pad_by(params.halo())` for edge-points in `core`, and `reach` must be at most the
/// ridge reach.
pub fn sides(
    values: &[f32],
    ext: &Extent,
    edges: &[EdgeInput],
    params: &OffsetParams,
    reach: f64,
) -> Vec<([OffsetPoint; 2], [Around; 2])> {
    let f = Fields::new(values, ext, params.spacing);
    let mut buf = Vec::new();
    edges
        .iter()
        .map(|e| {
            let mut pair = [descend(&f, e, 1.0, params), descend(&f, e, -1.0, params)];
            let (mut tops, mut shapes) = ([f32::NAN; 2], [Shape::Plate; 2]);
            for ((q, top), shape) in pair.iter_mut().zip(&mut tops).zip(&mut shapes) {
                let found = ridge_of(&f, q, params, &mut buf);
                q.ridge = found.map(|r| r.0);
                if let Some((r, axis)) = found
                    && let Some(sigma) = params.sigma
                {
                    // Its slope along the part (across it, the middle is flat).
                    let g = f.gradient(axis.centre).map(f64::from);
                    let across = dot(g, axis.dir);
                    let along = crate::geom::norm(crate::geom::sub(
                        g,
                        crate::geom::scale(axis.dir, across),
                    ));
                    let flat = TOP_SLOPE * (r.peak as f64).abs() / sigma
                        + TOP_NOISE * params.noise / params.d();
                    if along <= flat {
                        *top = f.value_cubic(axis.centre) as f32;
                        *shape = shape_at(&f, axis.centre);
                    }
                }
            }
            let around = [1.0, -1.0].map(|side: f64| {
                let q = pair[(side < 0.0) as usize].pos;
                let (_, u) = principal_axis(f.hessian(q));
                let at = |n: [f64; 3], t: f64| f.value_along(q, n, t);
                let centre = at(u, 0.0);
                let across = [u, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
                    .iter()
                    .map(|&v| (centre - 0.5 * (at(v, reach) + at(v, -reach))).abs())
                    .fold(0.0, f64::max);
                Around {
                    beyond: at(e.normal, side * reach) as f32,
                    across: across as f32,
                    top: tops[(side < 0.0) as usize],
                    shape: shapes[(side < 0.0) as usize],
                }
            });
            (pair, around)
        })
        .collect()
}

/// What [`offsets`] finds for a brick's edge-points, one entry per point.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Offsets {
    /// Both offset-points, `+n` side first.
    pub pairs: Vec<[OffsetPoint; 2]>,
    /// Where the edge is a step, the shift along `n` (physical) onto its fitted step.
    pub shifts: Vec<f32>,
    /// Per side, where that side's offset-point stands on a thin part whose axis runs
    /// along `n`: the signed distance along `n` (physical) from the edge-point to the
    /// part's fitted middle; NaN elsewhere ([`thin_shift`]).
    pub centres: Vec<[f32; 2]>,
    /// Per side, the shape of that thin part (a plate where there is none), which sets its
    /// faces' distance from its middle ([`thin_shift`]).
    pub shapes: Vec<[Shape; 2]>,
}

/// The axis across a thin part and an edge's normal agree to this cosine at least for the
/// edge to be placed on the part's face ([`thin_shift`]): a face, not a rim.
const THIN_AXIS_COS: f64 = 0.9;
/// A part is thin, and its face is placed from its area, while its ridge stands below this
/// share of its contrast (a plate of width `3.3σ` reaches 90 %; wider, the edge-points sit
/// on their faces already).
const THIN_PEAK: f64 = 0.9;
/// A thin part keeps at least this many `d` either side of its middle: the labels live on
/// the grid, and a part thinner than a voxel there would fall between its grid points.
const THIN_MIN_HALF: f64 = 0.5;
/// A thin part's base agrees with the other side's material within this share of the
/// contrast.
const THIN_BASE: f64 = 0.25;

/// [`thin_shift`] for an edge-point whose offset-points are `pair`, with `centres` from
/// [`Offsets::centres`] and `values` the values of the materials the graph-cut gave its two
/// sides: where exactly one side stands on a ridge.
pub fn thin_face_shift(
    pair: &[OffsetPoint; 2],
    centres: [f32; 2],
    shapes: [Shape; 2],
    values: [f64; 2],
    d: f64,
    sigma: Option<f64>,
) -> Option<f64> {
    (0..2).find_map(|s| {
        let ridge = pair[s].ridge?;
        if pair[1 - s].ridge.is_some() {
            return None;
        }
        thin_shift(
            &ridge,
            centres[s],
            [values[s], values[1 - s]],
            d,
            shapes[s],
            sigma,
        )
    })
}

/// The shift along `n` (physical) that puts an edge-point on the face of the thin part
/// beside it, once the graph-cut has named the part's material and the other side's
/// (METHOD.md, "What the published method does": a part thinner than the blur pushes the
/// maxima of `|g|` apart, to about `±σ` from its middle whatever its width). Blur keeps a
/// part's area, so its width is `w = A/(v_part − b)` with `A` and `b` its ridge's area and
/// base and `v_part` the material's value, and its faces lie `w/2` either side of the
/// ridge's middle. `centre` is the distance along `n` from the edge-point to the ridge's
/// middle, `values` the values of the part's and the other side's materials. `None` where this does not hold
/// together: the base is not the other material, the part is not thin, or the face would
/// move further than the middle is.
pub fn thin_shift(
    ridge: &Ridge,
    centre: f32,
    values: [f64; 2],
    d: f64,
    shape: Shape,
    sigma: Option<f64>,
) -> Option<f64> {
    let (area, base, peak) = (ridge.area as f64, ridge.base as f64, ridge.peak as f64);
    let contrast = values[0] - base;
    let c = centre as f64;
    if !c.is_finite()
        || contrast * area <= 0.0
        || (base - values[1]).abs() > THIN_BASE * (values[0] - values[1]).abs()
        || peak / contrast >= THIN_PEAK
    {
        return None;
    }
    let half = match shape {
        Shape::Plate => 0.5 * area / contrast,
        // A rod's or a ball's radius `rσ`, `a(r) = A/(Δσ)` (`stage::thin`).
        Shape::Rod | Shape::Ball => {
            let sigma = sigma?;
            sigma * shape.size_at_area(area / (contrast * sigma))?
        }
    }
    .max(THIN_MIN_HALF * d);
    let shift = c - c.signum() * half;
    (shift.abs() <= c.abs()).then_some(shift)
}

#[cfg(test)]
mod tests {
    #[test]
    fn packed_offsets_unpack_bit_for_bit() {
        let base = OffsetPoint {
            pos: [1.25, -3.5, 1e9],
            value: -0.0,
            gmag: f32::MIN_POSITIVE,
            ridge: None,
            step_sigma: None,
            steps: 255,
            stop: Stop::Flat,
        };
        let ridge = Ridge {
            peak: -0.0,
            area: 3.5,
            base: f32::MAX,
        };
        for stop in [Stop::Flat, Stop::Reversed, Stop::Stationary, Stop::Capped] {
            for r in [None, Some(ridge)] {
                for s in [None, Some(0.0), Some(1.7)] {
                    let q = OffsetPoint {
                        ridge: r,
                        step_sigma: s,
                        stop,
                        ..base
                    };
                    let back = PackedOffset::pack(&q).unpack();
                    assert_eq!(back, q);
                    assert_eq!(back.value.to_bits(), q.value.to_bits());
                    assert_eq!(
                        back.ridge.map(|r| r.peak.to_bits()),
                        q.ridge.map(|r| r.peak.to_bits())
                    );
                }
            }
        }
        assert_eq!(std::mem::size_of::<PackedOffset>(), 56, "no hidden padding");
    }

    use super::*;

    fn phi(x: f64) -> f64 {
        0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2))
    }

    /// A volume over `ext` from a function of the voxel position.
    fn volume(ext: &Extent, f: impl Fn([f64; 3]) -> f64) -> Vec<f32> {
        ext.points()
            .map(|p| f(p.map(|c| c as f64)) as f32)
            .collect()
    }

    fn params(sigma: Option<f64>) -> OffsetParams {
        OffsetParams {
            spacing: [1.0; 3],
            max_steps: DEFAULT_MAX_STEPS,
            t_low: 10.0,
            sigma,
            noise: 0.0,
            material_values: Vec::new(),
            material_tols: Vec::new(),
        }
    }

    /// A plate `[a, a + w]` of contrast `delta` over `base` along coordinate `axis`,
    /// blurred by `sigma`.
    fn plate(x: [f64; 3], axis: usize, a: f64, w: f64, delta: f64, base: f64, sigma: f64) -> f64 {
        base + delta * (phi((x[axis] - a) / sigma) - phi((x[axis] - a - w) / sigma))
    }

    #[test]
    fn samples_do_not_depend_on_where_the_extent_starts() {
        let f = |p: [f64; 3]| (0.3 * p[0]).sin() * 1e4 + (0.2 * p[1] * p[2]).cos() * 3e3;
        let at = [
            Extent::new([-17, -17, -17], [40, 40, 40]),
            Extent::new([5, 3, 7], [40, 40, 40]),
        ];
        let vols: Vec<Vec<f32>> = at.iter().map(|e| volume(e, f)).collect();
        let fields: Vec<Fields> = at
            .iter()
            .zip(&vols)
            .map(|(e, v)| Fields::new(v, e, [1.0, 0.7, 1.3]))
            .collect();
        let mut s = 5u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let x = [
                12.0 + 20.0 * rnd(),
                10.0 + 22.0 * rnd(),
                11.0 + 20.0 * rnd(),
            ];
            let (a, b) = (&fields[0], &fields[1]);
            assert_eq!(a.value(x).to_bits(), b.value(x).to_bits(), "{x:?}");
            assert_eq!(
                a.value_cubic(x).to_bits(),
                b.value_cubic(x).to_bits(),
                "{x:?}"
            );
            assert_eq!(
                a.gradient(x).map(f32::to_bits),
                b.gradient(x).map(f32::to_bits)
            );
            assert_eq!(
                a.grad_gmag(x).map(f32::to_bits),
                b.grad_gmag(x).map(f32::to_bits)
            );
            let (ha, hb) = (a.hessian(x), b.hessian(x));
            assert_eq!(
                ha.map(|r| r.map(f64::to_bits)),
                hb.map(|r| r.map(f64::to_bits)),
                "{x:?}"
            );
        }
    }

    #[test]
    fn erf_is_accurate() {
        for (x, want) in [
            (0.0, 0.0),
            (0.5, 0.520499877813),
            (1.0, 0.842700792950),
            (2.0, 0.995322265019),
            (-1.0, -0.842700792950),
        ] {
            assert!((erf(x) - want).abs() < 2e-7, "erf({x})");
        }
    }

    #[test]
    fn cubic_values_and_the_hessian_are_exact_for_a_quadratic() {
        let ext = Extent::new([-4, -5, -3], [6, 5, 7]);
        let q = |x: [f64; 3]| {
            3.0 + 0.5 * x[0] - 2.0 * x[1] + 0.25 * x[0] * x[0] - 0.75 * x[1] * x[2]
                + 1.5 * x[2] * x[2]
                + 0.5 * x[0] * x[2]
        };
        let v = volume(&ext, q);
        let spacing = [1.0; 3];
        let f = Fields::new(&v, &ext, spacing);
        for x in [[0.3, -0.7, 1.2], [1.9, 0.05, -0.45], [-1.5, 2.25, 3.0]] {
            assert!((f.value_cubic(x) - q(x)).abs() < 1e-3, "{x:?}");
            let h = f.hessian(x);
            let want = [[0.5, 0.0, 0.5], [0.0, 0.0, -0.75], [0.5, -0.75, 3.0]];
            for a in 0..3 {
                for b in 0..3 {
                    assert!((h[a][b] - want[a][b]).abs() < 1e-4, "{x:?}: {h:?}");
                }
            }
        }
    }

    #[test]
    fn the_principal_axis_is_the_eigenvector_of_the_largest_magnitude() {
        // R·diag(1, −4, 2)·Rᵀ for a rotation R.
        let (c, s) = (0.6f64, 0.8f64);
        let r = [
            [c, -s, 0.0],
            [s * 0.6, c * 0.6, -0.8],
            [s * 0.8, c * 0.8, 0.6],
        ];
        let l = [1.0, -4.0, 2.0];
        let m: [[f64; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| r[i][k] * l[k] * r[j][k]).sum())
        });
        let (lambda, u) = principal_axis(m);
        assert!((lambda + 4.0).abs() < 1e-9, "{lambda}");
        let dot: f64 = (0..3).map(|i| u[i] * r[i][1]).sum();
        assert!((dot.abs() - 1.0).abs() < 1e-9, "{u:?}");
        assert_eq!(principal_axis([[0.0; 3]; 3]).0, 0.0);
    }

    /// A tilted blurred step `lo + (hi − lo)·Φ(s/σ)`, `s` the signed distance to the plane
    /// through `at` with normal `n`; its edge-point put `off` along `n` from the plane.
    fn tilted_step(lo: f64, hi: f64, sigma: f64, off: f64) -> (Extent, Vec<f32>, EdgeInput) {
        let ext = Extent::new([-10, -10, -10], [11, 11, 11]);
        let n = normalize([0.3, -0.2, 0.93]);
        let at = [0.27, -0.41, 0.13];
        let v = volume(&ext, |x| {
            let s: f64 = (0..3).map(|a| (x[a] - at[a]) * n[a]).sum();
            lo + (hi - lo) * phi(s / sigma)
        });
        let e = EdgeInput {
            pos: std::array::from_fn(|a| at[a] + off * n[a]),
            normal: n,
            gmag: ((hi - lo) / (sigma * (2.0 * std::f64::consts::PI).sqrt())) as f32,
        };
        (ext, v, e)
    }

    fn normalize(v: [f64; 3]) -> [f64; 3] {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / l)
    }

    #[test]
    fn a_step_edge_moves_onto_its_fitted_step_whatever_its_levels() {
        let sigma = 1.1;
        for (lo, hi, off) in [
            (1000.0, 12000.0, 0.4),
            (1000.0, 12000.0, -0.55),
            // Levels drifted far from the given materials (cupping): read on the spot.
            (2500.0, 9800.0, 0.3),
            (12000.0, 1000.0, 0.2),
        ] {
            let (ext, v, e) = tilted_step(lo, hi, sigma, off);
            let mut prm = params(Some(sigma));
            prm.material_values = vec![1000.0, 12000.0];
            let Offsets { pairs, shifts, .. } = offsets(&v, &ext, &[e], &prm);
            assert!(pairs[0].iter().all(|q| q.ridge.is_none()));
            let shift = shifts[0] as f64;
            // Catmull-Rom samples of a trilinear field: within 0.01 voxel of the plane.
            assert!(
                (shift + off).abs() < 0.01,
                "levels {lo}..{hi}, off {off}: shift {shift}"
            );
        }
    }

    #[test]
    fn a_wide_or_lopsided_step_takes_its_half_level_crossing() {
        // Blurred three times wider than the fit assumes: the fit does not explain it, the
        // half level between the flat sides does.
        let (ext, v, e) = tilted_step(1000.0, 12000.0, 2.4, 0.6);
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let prm = params(Some(0.8));
        let fit = StepFit::new(0.8, 1.0).unwrap();
        assert_eq!(fit.shift(&f, e.pos, e.normal, &prm, &mut Vec::new()), None);
        let side = |s: f64| OffsetPoint {
            pos: std::array::from_fn(|a| e.pos[a] + s * e.normal[a]),
            value: 0.0,
            gmag: 0.0,
            ridge: None,
            step_sigma: None,
            steps: 8,
            stop: Stop::Flat,
        };
        let t = half_level(&f, &e, &[side(8.5), side(-9.0)], &prm)
            .shift
            .unwrap();
        assert!((t + 0.6).abs() < 0.02, "{t}");
        // A descent that ran out on the tail reads the given material instead.
        let mut near = [side(3.0), side(-3.0)];
        near[1].stop = Stop::Capped;
        let mut prm = prm;
        prm.material_values = vec![1000.0, 12000.0];
        let t = half_level(&f, &e, &near, &prm).shift.unwrap();
        let free = half_level(&f, &e, &[side(3.0), side(-3.0)], &params(Some(0.8)))
            .shift
            .unwrap();
        assert!((t + 0.6).abs() < (free + 0.6).abs(), "{t} vs {free}");
    }

    #[test]
    fn a_step_with_a_shoulder_takes_the_half_level_of_its_materials() {
        // One face blurred by two bumps 3.4 voxels apart (as a cone-beam scan smears faces
        // far from its central plane): |g| has two maxima, the descent from the first
        // stops between them on a shoulder near the half level, and the face, by symmetry,
        // lies midway between the maxima. The shoulder's local level would pull the point
        // back toward the first maximum.
        let ext = Extent::new([-12, -6, -6], [28, 6, 6]);
        let (sigma, face, gap) = (1.0, 8.3, 3.4);
        let step = |x: [f64; 3]| {
            1000.0
                + 5500.0 * phi((x[0] - face + 0.5 * gap) / sigma)
                + 5500.0 * phi((x[0] - face - 0.5 * gap) / sigma)
        };
        let v = volume(&ext, step);
        let first = face - 0.5 * gap;
        let e = EdgeInput {
            pos: [first, 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
            gmag: (5500.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt())) as f32,
        };
        let mut prm = params(Some(sigma));
        prm.material_values = vec![1000.0, 12000.0];
        prm.material_tols = vec![1500.0, 1500.0];
        let o = offsets(&v, &ext, &[e], &prm);
        let [plus, minus] = o.pairs[0];
        assert_eq!(plus.stop, Stop::Reversed, "{plus:?}");
        assert!((plus.pos[0] - face).abs() < 0.5, "{plus:?}");
        assert!((minus.value - 1000.0).abs() < 100.0, "{minus:?}");
        let placed = first + o.shifts[0] as f64;
        assert!(
            (placed - face).abs() < 0.05,
            "placed at {placed}, face {face}"
        );
        // Without the materials' tolerances the shoulder is not confirmed: the local level.
        prm.material_tols = vec![0.0, 0.0];
        let local = first + offsets(&v, &ext, &[e], &prm).shifts[0] as f64;
        assert!(local < face - 0.5, "local level {local}");
        // A plate whose ridge turns back short of the material keeps its local level: the
        // same shoulder, then down again (a thin part two voxels wide).
        let plate = |x: [f64; 3]| step(x) - 5500.0 * phi((x[0] - face - 0.5 * gap - 2.0) / sigma);
        let v = volume(&ext, plate);
        prm.material_tols = vec![1500.0, 1500.0];
        let o = offsets(&v, &ext, &[e], &prm);
        assert!(first + (o.shifts[0] as f64) < face - 0.5, "{:?}", o.shifts);
    }

    #[test]
    fn a_lopsided_wide_step_takes_its_half_level_before_the_fit_of_its_steep_half() {
        // A cone-beam face far from the central plane (an aluminium cylinder's bottom face,
        // 22 voxels off the plane, its profile along z as reconstructed): a gentle rise out
        // of the air, then a steep one on to the aluminium. The steep half alone fits a
        // clean step of about the blur's width, which the step fit takes for the whole and
        // places the face on it, two voxels up; the half level between the two materials
        // (ISO50 on the local flats) lies on the gentle rise.
        const PROFILE: [f64; 18] = [
            963.0, 994.0, 974.0, 918.0, 947.0, 963.0, 1285.0, 1781.0, 2145.0, 2499.0, 2887.0,
            3361.0, 4017.0, 4492.0, 4728.0, 4889.0, 4700.0, 4700.0,
        ];
        let ext = Extent::new([-12, -6, -6], [28, 6, 6]);
        let v = volume(&ext, |x| PROFILE[x[0].clamp(0.0, 17.0) as usize]);
        let e = EdgeInput {
            pos: [11.3, 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
            gmag: 600.0,
        };
        let mut prm = params(Some(1.1));
        prm.material_values = vec![984.0, 4612.0];
        prm.material_tols = vec![370.0, 325.0];
        // Where the profile (linear between samples) crosses the half level of the given
        // values (the aluminium side's level is read locally, a little higher).
        let half = 0.5 * (984.0 + 4612.0);
        let k = PROFILE.iter().position(|&p| p > half).unwrap();
        let crossing = (k - 1) as f64 + (half - PROFILE[k - 1]) / (PROFILE[k] - PROFILE[k - 1]);
        let o = offsets(&v, &ext, &[e], &prm);
        let [plus, minus] = o.pairs[0];
        assert!(on_shoulder(&minus, &e, &prm), "{minus:?}");
        assert!(!on_shoulder(&plus, &e, &prm), "{plus:?}");
        let placed = e.pos[0] + o.shifts[0] as f64;
        assert!(
            (placed - crossing).abs() < 0.3,
            "placed at {placed}, half level at {crossing}"
        );
        // Without the materials' tolerances no side is a shoulder: the step fit's place,
        // up on the steep half.
        prm.material_tols = vec![0.0, 0.0];
        let fitted = e.pos[0] + offsets(&v, &ext, &[e], &prm).shifts[0] as f64;
        assert!(
            fitted > crossing + 1.0,
            "fitted at {fitted}, half level at {crossing}"
        );
    }

    #[test]
    fn a_descent_that_stops_on_a_thin_layer_of_a_material_reads_no_shoulder() {
        // Air, two voxels of aluminium, steel: the + side's descent stops on the aluminium
        // with |g| still high (the steel's rise begins), and beyond it the profile climbs to
        // the steel. The reading is aluminium's, so the air face keeps its local half level
        // (pulled a little by the steel's rise) and is not moved onto the steel's.
        let ext = Extent::new([-12, -6, -6], [28, 6, 6]);
        let sigma = 0.6;
        let v = volume(&ext, |x| {
            1000.0 + 5500.0 * phi(x[0] / sigma) + 23500.0 * phi((x[0] - 2.0) / sigma)
        });
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let e = EdgeInput {
            pos: [0.0; 3],
            normal: [1.0, 0.0, 0.0],
            gmag: 4000.0,
        };
        let side = |x: f64, stop: Stop| OffsetPoint {
            pos: [x, 0.0, 0.0],
            value: f.value([x, 0.0, 0.0]),
            gmag: 4000.0,
            ridge: None,
            step_sigma: None,
            steps: 2,
            stop,
        };
        let pair = [side(0.9, Stop::Reversed), side(-2.5, Stop::Flat)];
        let mut prm = params(Some(sigma));
        prm.material_values = vec![1000.0, 6500.0, 30000.0];
        prm.material_tols = vec![1000.0, 1000.0, 1000.0];
        let t = half_level(&f, &e, &pair, &prm).shift.unwrap();
        assert!(t < 1.0, "the air face pulled toward the steel: {t}");
        // Read as between materials (aluminium without a tolerance), the same descent is a
        // shoulder of a step from air to steel, whose half level lies in the steel's rise.
        prm.material_tols = vec![1000.0, 0.0, 1000.0];
        let t = half_level(&f, &e, &pair, &prm).shift;
        assert!(t.is_some_and(|t| t > 1.5), "{t:?}");
    }

    #[test]
    fn offset_points_of_a_blurred_step_descend_into_the_flat_materials() {
        let ext = Extent::new([-12, -6, -6], [28, 6, 6]);
        let sigma = 1.2;
        let v = volume(&ext, |x| 1000.0 + 11000.0 * phi((x[0] - 8.3) / sigma));
        let e = EdgeInput {
            pos: [8.3, 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
            gmag: (11000.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt())) as f32,
        };
        let r = offsets(&v, &ext, &[e], &params(Some(sigma))).pairs;
        let [plus, minus] = r[0];
        assert!(
            plus.pos[0] > 8.3 + 2.0 && minus.pos[0] < 8.3 - 2.0,
            "{plus:?} {minus:?}"
        );
        assert!((plus.value - 12000.0).abs() < 600.0, "{plus:?}");
        assert!((minus.value - 1000.0).abs() < 600.0, "{minus:?}");
        assert_eq!(plus.stop, Stop::Flat);
        assert_eq!(minus.stop, Stop::Flat);
        // A step is not a thin part, and its profile gives the blur.
        assert_eq!(plus.ridge, None);
        assert_eq!(minus.ridge, None);
        let s = plus.step_sigma.expect("a step's blur") as f64;
        assert!((s / sigma - 1.0).abs() < 0.01, "{s}");
        assert_eq!(minus.step_sigma, plus.step_sigma);
    }

    /// The edge-point of a blurred plate `[a, a + w]` along x: the steepest point left of it.
    fn plate_edge(a: f64, w: f64, sigma: f64) -> f64 {
        let slope = |x: f64| {
            phi((x - a) / sigma) - phi((x - a - w) / sigma) - phi((x - 0.01 - a) / sigma)
                + phi((x - 0.01 - a - w) / sigma)
        };
        (0..4000)
            .map(|k| a + w / 2.0 - k as f64 * 0.001)
            .max_by(|x, y| slope(*x).total_cmp(&slope(*y)))
            .unwrap()
    }

    #[test]
    fn a_thin_plate_under_heavy_blur_leaves_ridge_evidence_that_fits_its_material() {
        let ext = Extent::new([-14, -6, -6], [30, 6, 6]);
        let sigma = 1.6;
        for width in [0.8, 1.2, 2.0] {
            for a in [8.0, 8.3, 8.5] {
                let v = volume(&ext, |x| plate(x, 0, a, width, 29000.0, 1000.0, sigma));
                let e = EdgeInput {
                    pos: [plate_edge(a, width, sigma), 0.0, 0.0],
                    normal: [1.0, 0.0, 0.0],
                    gmag: 5000.0,
                };
                let [plus, minus] = offsets(&v, &ext, &[e], &params(Some(sigma))).pairs[0];
                assert!(plus.value < 0.7 * 30000.0, "the raw ridge is low: {plus:?}");
                let r = plus.ridge.expect("a ridge");
                let case = format!("width {width} at {a}: {r:?}");
                assert!((r.base - 1000.0).abs() < 0.001 * 29000.0, "{case}");
                assert!(
                    (r.area as f64 - 29000.0 * width).abs() < 0.01 * 29000.0 * width,
                    "{case}"
                );
                let steel = r.predicted_peak(29000.0, sigma).unwrap();
                assert!(
                    (steel / r.peak as f64 - 1.0).abs() < 0.01,
                    "{case}: {steel}"
                );
                assert!(r.predicted_peak(-500.0, sigma).is_none());
                assert_eq!(minus.ridge, None, "the air side is a flat, not a thin part");
                assert_eq!(plus.step_sigma, None, "a plate's face is no step");
            }
        }
    }

    #[test]
    fn a_point_within_a_materials_range_reads_it_and_no_ridge_is_looked_for() {
        // A 4-voxel plate under σ = 1.6 peaks at 79 % of its contrast, 6 000 below steel;
        // the descent stops on its flank, 7 000 below.
        let ext = Extent::new([-14, -6, -6], [30, 6, 6]);
        let sigma = 1.6;
        let (a, width) = (8.0, 4.0);
        let v = volume(&ext, |x| plate(x, 0, a, width, 29000.0, 1000.0, sigma));
        let e = EdgeInput {
            pos: [plate_edge(a, width, sigma), 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
            gmag: 5000.0,
        };
        let with = |steel_tol: f64, noise: f64| OffsetParams {
            material_values: vec![1000.0, 30000.0],
            material_tols: vec![2000.0, steel_tol],
            noise,
            ..params(Some(sigma))
        };
        let top = offsets(&v, &ext, &[e], &with(1.0, 0.0)).pairs[0][0];
        let off = 30000.0 - top.value as f64;
        assert!(off > 5000.0 && off < 8000.0, "{top:?}");
        // Within steel's tolerance and within RIDGE_NOISE deviations of its value: steel.
        let near = 1.1 * off / RIDGE_NOISE;
        let inside = offsets(&v, &ext, &[e], &with(8000.0, near));
        let [plus, minus] = inside.pairs[0];
        assert_eq!(plus.pos, top.pos, "the same descent");
        assert_eq!(plus.ridge, None, "in steel's range: steel, no ridge");
        assert!(inside.centres[0][0].is_nan());
        assert_eq!(minus.ridge, None);
        // Beyond the tolerance, or beyond the noise's reach: read from its ridge.
        for (tol, noise) in [(2000.0, near), (8000.0, 0.5 * off / RIDGE_NOISE)] {
            let o = offsets(&v, &ext, &[e], &with(tol, noise));
            assert!(o.pairs[0][0].ridge.is_some(), "tol {tol}, noise {noise}");
            assert!(o.centres[0][0].is_finite());
        }
    }

    #[test]
    fn edge_points_beside_a_thin_part_move_onto_its_faces() {
        // Plates and gaps of 1–3 voxels under σ = 1.6: the maxima of |g| lie up to 0.9
        // voxel outside the faces; from its ridge's area and middle each face is found.
        let ext = Extent::new([-14, -6, -6], [30, 6, 6]);
        let sigma = 1.6;
        for (delta, base) in [(29000.0, 1000.0), (-11000.0, 12000.0)] {
            for width in [1.2, 2.0, 3.0] {
                for a in [8.0, 8.3] {
                    let v = volume(&ext, |x| plate(x, 0, a, width, delta, base, sigma));
                    let left = plate_edge(a, width, sigma);
                    let right = 2.0 * a + width - left;
                    let case = format!("{delta} width {width} at {a}");
                    assert!(a - left > 0.1, "{case}: the maximum lies outside the face");
                    for (pos, normal, face) in [(left, 1.0, a), (right, -1.0, a + width)] {
                        let e = EdgeInput {
                            pos: [pos, 0.0, 0.0],
                            normal: [normal, 0.0, 0.0],
                            gmag: 5000.0,
                        };
                        let o = offsets(&v, &ext, &[e], &params(Some(sigma)));
                        let r = o.pairs[0][0].ridge.expect("the part's side is a ridge");
                        assert_eq!(o.shapes[0][0], Shape::Plate, "{case}");
                        assert!(o.centres[0][1].is_nan(), "{case}: the outside is flat");
                        let values = [base + delta, base];
                        let shift =
                            thin_shift(&r, o.centres[0][0], values, 1.0, Shape::Plate, None)
                                .unwrap();
                        let placed = pos + normal * shift;
                        assert!((placed - face).abs() < 0.03, "{case}: {placed} for {face}");
                        // The base is not the other side's material: no placement.
                        let wrong = [base + delta, base + 0.5 * delta];
                        assert_eq!(
                            thin_shift(&r, o.centres[0][0], wrong, 1.0, Shape::Plate, None),
                            None
                        );
                    }
                }
            }
        }
        // A part whose ridge comes within 10 % of its contrast (a plate of 3.5σ) is wide
        // enough for its edge-points to sit on its faces: left where they are; 3σ is moved.
        for (width, moved) in [(3.5 * sigma, false), (3.0 * sigma, true)] {
            let r = Ridge {
                peak: (29000.0 * erf(width / (2.0 * std::f64::consts::SQRT_2 * sigma))) as f32,
                area: (29000.0 * width) as f32,
                base: 1000.0,
            };
            let got = thin_shift(
                &r,
                2.0 * sigma as f32,
                [30000.0, 1000.0],
                1.0,
                Shape::Plate,
                None,
            );
            assert_eq!(got.is_some(), moved, "width {width}: {got:?}");
        }
    }

    #[test]
    fn edge_points_around_a_thin_rod_move_onto_its_surface() {
        // Rods of radius 0.8–1.6 along z, off the grid, under σ = 1: the maxima of |g| lie
        // 0.3–0.6 voxel outside them, and a plate's rule (half its ridge's area over its
        // contrast) would put them 0.2–0.5 voxel inside. Read as rods, from their ridges'
        // area and their middles along the normal, they are placed within 0.06 voxel.
        let ext = Extent::new([-12, -12, -5], [12, 12, 5]);
        let sigma = 1.0;
        let (delta, base) = (29000.0, 1000.0);
        let centre = [0.3, -0.2];
        for radius in [0.6, 0.8, 1.0, 1.6] {
            // The blurred rod at distance ρ from its axis: the blur's mass over the disk,
            // by quadrature over it.
            let rod = |rho: f64| {
                let (nr, nt) = (48, 96);
                let mut sum = 0.0;
                for i in 0..nr {
                    let r = (i as f64 + 0.5) * radius / nr as f64;
                    for j in 0..nt {
                        let t = (j as f64 + 0.5) * std::f64::consts::TAU / nt as f64;
                        let (dx, dy) = (r * t.cos() - rho, r * t.sin());
                        sum += r * (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp();
                    }
                }
                sum * (radius / nr as f64) * (std::f64::consts::TAU / nt as f64)
                    / (std::f64::consts::TAU * sigma * sigma)
            };
            // The rod runs along z: one value per (x, y).
            let (lo, w) = (ext.min, ext.shape()[0] as i64);
            let plane: Vec<f64> = (lo[1]..ext.max[1])
                .flat_map(|y| (lo[0]..ext.max[0]).map(move |x| (x, y)))
                .map(|(x, y)| {
                    let (dx, dy) = (x as f64 - centre[0], y as f64 - centre[1]);
                    base + delta * rod((dx * dx + dy * dy).sqrt())
                })
                .collect();
            let v = volume(&ext, |x| {
                plane[(x[0] as i64 - lo[0] + w * (x[1] as i64 - lo[1])) as usize]
            });
            // Where |dI/dρ| peaks.
            let rho_max = (1..300)
                .map(|i| i as f64 * 0.01)
                .max_by(|&a, &b| {
                    let g = |r: f64| rod(r - 1e-3) - rod(r + 1e-3);
                    g(a).total_cmp(&g(b))
                })
                .unwrap();
            if radius < 1.1 {
                assert!(rho_max - radius > 0.15, "{radius}: the maximum {rho_max}");
            }
            for angle in [0.0f64, 0.6, 2.2] {
                let n = [angle.cos(), angle.sin(), 0.0];
                let e = EdgeInput {
                    pos: [centre[0] + rho_max * n[0], centre[1] + rho_max * n[1], 0.1],
                    normal: n,
                    gmag: 5000.0,
                };
                let o = offsets(&v, &ext, &[e], &params(Some(sigma)));
                let case = format!("radius {radius} at {angle}");
                let r = o.pairs[0][1].ridge.expect("the rod's side is a ridge");
                assert_eq!(o.shapes[0][1], Shape::Rod, "{case}");
                let values = [base + delta, base];
                let shift = thin_shift(&r, o.centres[0][1], values, 1.0, Shape::Rod, Some(sigma))
                    .unwrap_or_else(|| panic!("{case}: not placed"));
                let placed = rho_max + shift;
                assert!((placed - radius).abs() < 0.06, "{case}: {placed}");
                // As a plate it would land inside.
                let plate =
                    thin_shift(&r, o.centres[0][1], values, 1.0, Shape::Plate, None).unwrap();
                assert!(
                    rho_max + plate < radius - 0.09,
                    "{case}: as a plate {}",
                    rho_max + plate
                );
            }
        }
    }

    #[test]
    fn a_point_inside_a_plate_near_its_rim_reads_the_ridge_across_the_plate() {
        // A plate thin along z; the point's edge normal (its rim) would run along x, but the
        // ridge is read along the Hessian's principal axis.
        let ext = Extent::new([-6, -6, -14], [6, 6, 16]);
        let sigma = 1.6;
        let v = volume(&ext, |x| plate(x, 2, 0.3, 1.0, 11000.0, 1000.0, sigma));
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let mut buf = Vec::new();
        for z in [0.8, 1.5, -0.4] {
            let r = ridge_at(&f, [0.2, -0.1, z], &params(Some(sigma)), &mut buf)
                .expect("ridge")
                .0;
            assert!((r.area - 11000.0).abs() < 110.0, "{z}: {r:?}");
            let want = 11000.0 * erf(1.0 / (2.0 * std::f64::consts::SQRT_2 * sigma));
            assert!((r.peak as f64 / want - 1.0).abs() < 0.01, "{z}: {r:?}");
        }
    }

    #[test]
    fn a_thin_gap_is_a_valley_over_the_material_around_it() {
        let ext = Extent::new([-6, -6, -14], [6, 6, 16]);
        let sigma = 1.3;
        let v = volume(&ext, |x| plate(x, 2, 1.0, 1.5, -11000.0, 12000.0, sigma));
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let r = ridge_at(&f, [0.0, 0.0, 1.9], &params(Some(sigma)), &mut Vec::new())
            .unwrap()
            .0;
        assert!((r.base - 12000.0).abs() < 0.001 * 11000.0, "{r:?}");
        assert!(
            (r.area + 11000.0 * 1.5).abs() < 0.01 * 11000.0 * 1.5,
            "{r:?}"
        );
        assert!(r.peak < 0.0 && r.peak > -11000.0, "{r:?}");
    }

    /// Uniform deviates in `[−0.5, 0.5)`.
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    #[test]
    fn under_noise_the_fitted_ridge_stays_unbiased() {
        // A 1-voxel steel-like plate along z, white noise of 1 % of its contrast per voxel:
        // the walks' extremes are biased by the noise, the fit is not.
        let ext = Extent::new([-16, -16, -14], [16, 16, 16]);
        let sigma = 1.6;
        let dev = 290.0;
        let mut rnd = uniform(5);
        let v: Vec<f32> = ext
            .points()
            .map(|p| {
                let x = p.map(|c| c as f64);
                (plate(x, 2, 0.3, 1.0, 29000.0, 1000.0, sigma) + dev * 12f64.sqrt() * rnd()) as f32
            })
            .collect();
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let mut prm = params(Some(sigma));
        prm.noise = dev;
        let (mut n, mut peak, mut area) = (0.0, 0.0, 0.0);
        for i in 0..100 {
            let x = [(i % 10) as f64 - 4.5, (i / 10) as f64 - 4.5, 0.8];
            if let Some((r, _)) = ridge_at(&f, x, &prm, &mut Vec::new()) {
                n += 1.0;
                peak += r.peak as f64;
                area += r.area as f64;
            }
        }
        assert!(n >= 95.0, "{n} ridges of 100");
        let want = 29000.0 * erf(1.0 / (2.0 * std::f64::consts::SQRT_2 * sigma));
        assert!(
            (peak / n / want - 1.0).abs() < 0.01,
            "mean peak {} for {want}",
            peak / n
        );
        assert!(
            (area / n / 29000.0 - 1.0).abs() < 0.02,
            "mean area {}",
            area / n
        );
    }

    #[test]
    fn noise_in_a_flat_material_is_no_ridge() {
        let ext = Extent::new([-10, -10, -10], [10, 10, 10]);
        let mut rnd = uniform(11);
        // Uniform noise of deviation 200/√12 ≈ 58.
        let v: Vec<f32> = ext
            .points()
            .map(|_| (12000.0 + 200.0 * rnd()) as f32)
            .collect();
        let f = Fields::new(&v, &ext, [1.0; 3]);
        let mut prm = params(Some(1.0));
        prm.noise = 200.0 / 12f64.sqrt();
        let mut found = 0;
        for k in 0..200 {
            let x = [
                (k % 7) as f64 * 0.37 - 1.0,
                (k % 5) as f64 * 0.41 - 1.0,
                (k % 11) as f64 * 0.13 - 0.7,
            ];
            found += ridge_at(&f, x, &prm, &mut Vec::new()).is_some() as usize;
        }
        assert!(found <= 4, "{found} of 200 noise points read as thin parts");
    }
}
