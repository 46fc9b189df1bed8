//! Step 1 of METHOD.md: sub-voxel edge-points with normals, as a pure function over a brick.
//!
//! [`detect`] takes a brick's samples (its sample extent: the core grown by [`halo`], values
//! outside the volume replicating the edge voxel; as f32, or as a u16 volume's own samples,
//! which give the same bits at half the bytes) and returns, for each voxel of the core
//! that is a 3D Canny edge-voxel with `|g| > floor`, its sub-voxel point, unit normal, `|g|`,
//! global index and (for a sample of them) a blur estimate, sorted by global index. The
//! hysteresis that decides which to keep is global ([`super::hysteresis`]) and its thresholds
//! follow the data's blur and noise ([`sigma`]), so the driver runs two passes over the bricks:
//!
//! 1. [`survey`] per brick (`blur_floor` from [`sigma::estimation_floors`]): blur samples and a
//!    `|g|` histogram, at a fraction of `detect`'s cost. `ctmesh extract` surveys bricks one
//!    [`SURVEY_SLAB`] high, one slab in four first and the others only if those gave too few
//!    edge profiles (`pipeline::extract::step1`);
//! 2. [`sigma::estimate_blur`] (or `--psf`, widened by [`sigma::field_sigma`] if smoothing) →
//!    [`sigma::thresholds`] → [`sigma::noise_low`] on the merged histogram → `(T_high, T_low)`;
//! 3. [`detect_labelled`] per brick with `floor = T_low`, `prune = Some(Prune { T_low,
//!    T_high })`, `blur_every = 0`, which gives the pruning's local hysteresis components too
//!    (what [`super::hysteresis::local_components`] would find) →
//!    [`super::hysteresis::resolve`] over the seams → [`super::hysteresis::keep`].
//!
//! Per brick:
//! 1. optional pre-smoothing ([`smooth`], `--smooth SIGMA`);
//! 2. the sweep, plane by plane in `z`: `g` by central differences in physical units on the
//!    core grown by two voxels (the reach of Catmull-Rom and of the blur profile), held in a
//!    ring of five planes ([`derivatives::GradientRing`]), and the core voxels of each plane
//!    with `|g| > floor` — the only per-voxel work;
//! 3. as soon as the plane above is computed, non-maximum suppression at those voxels
//!    ([`suppression`]): `u± = v ± t·e(v)`, `t = d/max|e_i|`, the gradient *vectors*
//!    trilinearly interpolated at `u±` (bilinearly on the faces `u±` lie on), then their
//!    squared norms, in f32, eight voxels at a time;
//! 4. optionally ([`Prune`]) the local components the hysteresis would drop are dropped;
//! 5. at the remaining maxima only, the ring swept again up through the brick: the sub-voxel
//!    point ([`Subvoxel`]), the normal ([`Normals`]), the blur estimate
//!    ([`sigma::invert_profile`]). The survey, which prunes nothing, does this in the first
//!    sweep, two planes behind.
//!
//! The default numerics go beyond both the paper and METHOD.md's "Numerics" (measured in
//! `tests/edges.rs`): the point is the maximum of the Gaussian through `|g(u−)|, |g(v)|,
//! |g(u+)|` with `g(u±)` by Catmull-Rom (≈ 0.002 voxel on a blurred plane, where the zero of
//! `φ` reaches 0.016 and the paper's parabola 0.08), the normal `e(p)` from fourth-order
//! differences. `φ = eᵀHe`, for the options that use it, is cached per grid point for the
//! brick (computed on first use), so its cost follows the number of maxima.
//!
//! The hottest kernels (the gradient rows and the candidates of step 2, the suppression of
//! step 3 with AVX2 gathers, the Catmull-Rom norms of step 5) are compiled for AVX2 as well
//! and chosen at run time ([`crate::simd`]): the same IEEE operations, so the same bits on
//! every machine.
//!
//! Everything a core voxel's result depends on is computed from the samples within [`halo`]
//! of it by the same arithmetic in every brick: results are bit-identical whatever the brick
//! shape (METHOD.md "Bricks"); with [`Prune`] the set of points a brick returns depends on the
//! brick, the kept points after the hysteresis do not.

pub mod derivatives;
pub mod sigma;
pub mod smooth;
pub mod subvoxel;
pub mod suppression;
#[cfg(test)]
mod testing;

use crate::grid::{Extent, global_index};
pub use crate::volume::Samples;
use derivatives::{Around, Field, GradientRing, Sample, Scan, Steps, gradient4_at, phi_at};
pub use sigma::{
    BlurEstimate, BlurProfile, BlurSample, DataThresholds, GradientHistogram, Thresholds,
    data_thresholds, estimate_blur, estimate_blur_from, estimate_sigma, estimation_floors,
    field_sigma, noise_low, thresholds,
};
use subvoxel::{
    cells, gaussian_offset, interpolate_gradient_cubic, parabola_offset, zero_crossing,
};

/// Errors of Step 1. The parameter errors name the flag at fault.
#[derive(Debug, thiserror::Error)]
pub enum EdgeError {
    #[error("-m/--material: {0}")]
    Materials(String),
    #[error("{flag}: expected a positive, finite width in voxels, got {value}")]
    Sigma { flag: String, value: f64 },
    #[error("--smooth: expected at most {max} voxels, got {value}")]
    SmoothTooWide { value: f64, max: f64 },
    #[error("spacing: expected three positive, finite values, got {0:?}")]
    Spacing([f64; 3]),
    #[error(
        "brick core {:?}: the sample extent {:?} does not cover the core grown by the halo {:?}",
        .0.core,
        .0.sample,
        .0.halo
    )]
    Halo(Box<HaloMismatch>),
    #[error("brick core {core:?}: {len} samples for a sample extent of {expected} voxels")]
    Samples {
        core: Extent,
        len: usize,
        expected: u64,
    },
    #[error("brick core {core:?} is not inside the volume of {dims:?} voxels")]
    Core { core: Extent, dims: [u64; 3] },
}

/// A sample extent too small for the halo (a driver error, boxed to keep results small).
#[derive(Debug)]
pub struct HaloMismatch {
    pub core: Extent,
    pub sample: Extent,
    pub halo: [u64; 3],
}

/// Where on the gradient line the edge-point goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Subvoxel {
    /// The paper: the maximum of the parabola through `|g(u−)|, |g(v)|, |g(u+)|` (trilinear,
    /// as the non-maximum suppression reads them; METHOD.md's corrected sign).
    Parabola,
    /// The zero of `φ = eᵀHe` (`H` by central differences of `g`, as the paper) along the
    /// gradient line, by bisection on trilinear `φ`, started from the parabola (METHOD.md
    /// "Numerics": 0.016 voxel against 0.061).
    ZeroCrossing,
    /// The maximum of the Gaussian through `|g(u−)|, |g(v)|, |g(u+)|`, with `g(u±)` by
    /// tricubic Catmull-Rom: exact for the Gaussian gradient profile of a blurred step.
    #[default]
    Gaussian,
}

/// How the normal is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Normals {
    /// The paper: `∇φ` by central differences at grid points, trilinear at `p`.
    Paper,
    /// `e(p)`: the fourth-order central-difference gradient, trilinear at `p`
    /// (METHOD.md "Numerics": 0.7° against 4.8° at the 95th percentile).
    #[default]
    Gradient,
}

/// Parameters of Step 1.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeParams {
    /// Volume dimensions (voxels), for global indices.
    pub dims: [u64; 3],
    /// Voxel spacing (physical); `d` is the smallest.
    pub spacing: [f64; 3],
    /// Pre-smoothing: σ in voxels of a separable Gaussian.
    pub smooth: Option<f64>,
    pub subvoxel: Subvoxel,
    pub normals: Normals,
    /// Points with `|g|` above this get a blur estimate (see [`sigma::estimation_floors`]).
    pub blur_floor: f32,
    /// One point in `blur_every`, chosen by a hash of its global index, gets a blur estimate
    /// (the inversion costs a few µs; a few thousand points make a steady median); 0: none
    /// (the main pass, once [`survey`] has given the blur).
    pub blur_every: u64,
    /// When the hysteresis thresholds are known: drop, before the sub-voxel work, the local
    /// components the hysteresis would drop anyway (see [`Prune`]).
    pub prune: Option<Prune>,
}

/// The planes of a slab of `ctmesh extract`'s survey (`pipeline::extract::SURVEY_EVERY`).
pub const SURVEY_SLAB: i64 = 16;

/// Hysteresis thresholds for pruning inside [`detect`]: the maxima are joined into local
/// components (26-connected, `|g| > t_low`) as [`super::hysteresis::local_components`] does,
/// and a component is dropped when it is weak (no `|g| > t_high`) and does not touch the
/// core's seam layer — the hysteresis would drop it whatever the other bricks hold. What
/// remains keeps its every bit, so the kept points after the global hysteresis are the same
/// with or without pruning, for any brick shape; noise maxima, most of the maxima of a noisy
/// scan, then cost no sub-voxel work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prune {
    pub t_low: f64,
    pub t_high: f64,
}

/// The default share of points that get a blur estimate.
pub const BLUR_EVERY: u64 = 32;

impl EdgeParams {
    /// The default numerics (zero of `φ`, fourth-order gradient normals), no smoothing.
    pub fn new(dims: [u64; 3], spacing: [f64; 3]) -> EdgeParams {
        EdgeParams {
            dims,
            spacing,
            smooth: None,
            subvoxel: Subvoxel::default(),
            normals: Normals::default(),
            blur_floor: 0.0,
            blur_every: BLUR_EVERY,
            prune: None,
        }
    }

    /// The paper's choices: parabola and `∇φ` normals.
    pub fn paper(dims: [u64; 3], spacing: [f64; 3]) -> EdgeParams {
        EdgeParams {
            subvoxel: Subvoxel::Parabola,
            normals: Normals::Paper,
            ..EdgeParams::new(dims, spacing)
        }
    }

    /// `d`: the smallest spacing.
    pub fn d(&self) -> f64 {
        self.spacing.iter().copied().fold(f64::INFINITY, f64::min)
    }

    pub fn validate(&self) -> Result<(), EdgeError> {
        if !self.spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(EdgeError::Spacing(self.spacing));
        }
        if let Some(s) = self.smooth {
            if !(s.is_finite() && s > 0.0) {
                return Err(EdgeError::Sigma {
                    flag: "--smooth".into(),
                    value: s,
                });
            }
            if s > MAX_SMOOTH {
                return Err(EdgeError::SmoothTooWide {
                    value: s,
                    max: MAX_SMOOTH,
                });
            }
        }
        Ok(())
    }
}

/// The widest pre-smoothing accepted (voxels): its halo is `4σ`.
pub const MAX_SMOOTH: f64 = 16.0;

/// Central differences: `g` at a grid point reads ±1.
pub const GRADIENT_RADIUS: u64 = 1;
/// Fourth-order central differences: ±2.
pub const GRADIENT4_RADIUS: u64 = 2;
/// `H = ∇g` by central differences of `g`: ±1 beyond `g`.
pub const HESSIAN_RADIUS: u64 = 1;
/// `∇φ` by central differences of `φ` (the paper's normal): ±1 beyond `φ`.
pub const PHI_GRADIENT_RADIUS: u64 = 1;
/// Trilinear interpolation at points within one voxel of `v` (`u±`, the gradient line, `p`).
pub const INTERPOLATION_RADIUS: u64 = 1;
/// Catmull-Rom interpolation at points within one voxel of `v`: nodes `v ± 2`.
pub const CUBIC_RADIUS: u64 = 2;
/// The blur profile reads `|g|` on `v ± 2` along one axis.
pub const PROFILE_RADIUS: u64 = 2;

/// Radius of `φ` at a grid point.
const PHI_RADIUS: u64 = GRADIENT_RADIUS + HESSIAN_RADIUS;

/// How far beyond a core voxel the *field* (samples, smoothed if asked) is read, per sub-step.
fn field_radius(params: &EdgeParams) -> u64 {
    // Non-maximum suppression and the parabola: trilinear g on v ± 1.
    let nms = INTERPOLATION_RADIUS + GRADIENT_RADIUS;
    // The Gaussian fit: Catmull-Rom g on v ± 2; the blur profile: g on v ± 2.
    let cubic = CUBIC_RADIUS.max(PROFILE_RADIUS) + GRADIENT_RADIUS;
    let position = match params.subvoxel {
        Subvoxel::Parabola => nms,
        Subvoxel::ZeroCrossing => INTERPOLATION_RADIUS + PHI_RADIUS,
        Subvoxel::Gaussian => cubic,
    };
    let normal = match params.normals {
        Normals::Paper => INTERPOLATION_RADIUS + PHI_GRADIENT_RADIUS + PHI_RADIUS,
        Normals::Gradient => INTERPOLATION_RADIUS + GRADIENT4_RADIUS,
    };
    nms.max(cubic).max(position).max(normal)
}

/// The halo Step 1 needs around a core: the widest stencil chain of its sub-steps plus the
/// smoothing radius. Default numerics: 3 (Catmull-Rom `g`, fourth-order normals); the
/// paper's: 4 (`∇φ`); `--smooth σ` adds `⌈4σ⌉`.
pub fn halo(params: &EdgeParams) -> [u64; 3] {
    let smooth = params.smooth.map_or(0, smooth::smooth_radius);
    [field_radius(params) + smooth; 3]
}

/// One edge-point.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EdgePoint {
    /// Global index of the edge-voxel `v` (x fastest).
    pub index: u64,
    /// Sub-voxel point, global voxel coordinates (the centre of voxel `(i,j,k)` is
    /// `(i,j,k)`); within one voxel of `v` on each axis.
    pub p: [f64; 3],
    /// Unit normal in physical space, unoriented.
    pub n: [f32; 3],
    /// `|g(v)|`, CT value per physical length.
    pub g: f32,
    /// Blur estimate σ (voxels of `d`) from this point's profile; NaN where none was made.
    pub sigma: f32,
}

impl EdgePoint {
    /// The blur sample of this point, if it has one.
    pub fn blur_sample(&self) -> Option<BlurSample> {
        self.sigma.is_finite().then_some(BlurSample {
            g: self.g,
            sigma: self.sigma,
        })
    }
}

/// Counts of one brick (summed over bricks they do not depend on the brick shape).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EdgeStats {
    /// Core voxels with `|g| > floor`.
    pub candidates: u64,
    /// Of these, edge-voxels (local maxima); in [`survey`], the sampled ones only.
    pub maxima: u64,
    /// Of these, dropped by [`Prune`] (brick-dependent: only kept points are invariant).
    pub pruned: u64,
    /// Points where the chosen rule found no maximum (no zero of `φ` on the gradient line,
    /// or Catmull-Rom samples that are not a peak): they keep the parabola's point.
    pub fallbacks: u64,
}

/// The edge-points of one brick's core, sorted by global index.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BrickEdges {
    pub core: Extent,
    pub dims: [u64; 3],
    pub points: Vec<EdgePoint>,
    pub stats: EdgeStats,
}

/// Buffers reused from brick to brick.
#[derive(Default)]
pub struct EdgeScratch {
    smoothed: Vec<f32>,
    tmp_a: Vec<f32>,
    tmp_b: Vec<f32>,
    ring: GradientRing,
    /// The candidates (ring offsets) of the plane just computed, and of the plane before it.
    next: Vec<u32>,
    candidates: Vec<u32>,
    maxima: Vec<Maximum>,
    /// Per plane of the gradient extent, the rows the maxima of that plane read; the rows
    /// of the plane being computed.
    rows_of: Vec<bool>,
    need: Vec<bool>,
    /// `φ` per grid point of the brick, NaN until computed.
    phi: Vec<f32>,
    /// The survey's blur profiles.
    profiles: Vec<BlurProfile>,
    /// The pruning's local hysteresis components, restricted to the points kept.
    components: Option<(
        crate::stage::hysteresis::LocalComponents,
        crate::stage::hysteresis::Seam,
    )>,
}

/// An edge-voxel found by the non-maximum suppression: 28 bytes, since a noisy scan has
/// tens of millions before the pruning.
#[derive(Clone, Copy)]
struct Maximum {
    /// Offset within a plane of the gradient ring.
    q: u32,
    /// The voxel, counted from the gradient ring region's first ([`Ctx::ring_min`]).
    at: [u32; 3],
    /// `|g(v)|` (the f64 norm, rounded), `|g(u−)|²`, `|g(u+)|²` (the suppression's).
    g: f32,
    a2: f32,
    c2: f32,
}

impl Maximum {
    /// The voxel, global coordinates (`ring_min`: [`Ctx::ring_min`]).
    #[inline]
    fn v(&self, ring_min: [i64; 3]) -> [i64; 3] {
        [
            ring_min[0] + self.at[0] as i64,
            ring_min[1] + self.at[1] as i64,
            ring_min[2] + self.at[2] as i64,
        ]
    }
}

/// `φ` on demand, cached per grid point.
struct PhiCache<'a> {
    values: &'a mut [f32],
    extent: Extent,
    sy: usize,
    sz: usize,
}

impl PhiCache<'_> {
    #[inline]
    fn get<T: Sample>(&mut self, o: usize, field: &Field<T>, fo: usize, steps: &Steps) -> f64 {
        let v = self.values[o];
        if !v.is_nan() {
            return v as f64;
        }
        let phi = phi_at(field, fo, steps) as f32;
        self.values[o] = phi;
        phi as f64
    }
}

/// splitmix64: decorrelates neighbouring global indices for the blur sample (and for the
/// edge sample of [`crate::suggest`]).
#[inline]
pub(crate) fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

#[inline(always)]
fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[inline]
fn offset_by(o: usize, d: [isize; 3], sy: usize, sz: usize) -> usize {
    (o as isize + d[0] + d[1] * sy as isize + d[2] * sz as isize) as usize
}

/// The gradient line through a voxel: `|g|`, `e`, `t`, `dir` (voxels per unit `s`), `delta
/// = t·dir` (the displacement of `u+` from `v`, in voxels) and, where `u±` lie on faces of
/// the 3×3×3 block, the faces' axis.
#[derive(Clone, Copy)]
struct Line {
    m: f64,
    e: [f64; 3],
    t: f64,
    dir: [f64; 3],
    delta: [f64; 3],
    face: Option<usize>,
}

/// The gradient line through a voxel of gradient `g` (`d` the smallest spacing, `s` the
/// inverse spacings): `|g|`, e, t, dir (voxels per unit s), t·dir — the non-maximum
/// suppression's `u±` (trilinear interpolation is as cheap inside the block as on its faces,
/// so they are taken as the products give them, within an ulp of the faces). Written out
/// rather than through array closures, which are not always inlined here, the hottest
/// arithmetic of Step 1.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn line_parts(g: [f64; 3], d: f64, s: [f64; 3]) -> (f64, [f64; 3], f64, [f64; 3], [f64; 3]) {
    let m = norm(g);
    let inv = 1.0 / m;
    let e = [g[0] * inv, g[1] * inv, g[2] * inv];
    let emax = e[0].abs().max(e[1].abs()).max(e[2].abs());
    let t = d / emax;
    let dir = [e[0] * s[0], e[1] * s[1], e[2] * s[2]];
    (m, e, t, dir, [dir[0] * t, dir[1] * t, dir[2] * t])
}

/// [`line_parts`] as a [`Line`] for the sub-voxel work (`unit[i]`: whether axis `i` has
/// spacing `d`). Along the dominant axis `k` of `e` (the first of the largest `|e_i|`),
/// `|delta_k| = d/s_k`: exactly 1 where `s_k = d`, which is set exactly (the products give
/// `1 ± 1 ulp`), so that `u±` lie on the faces `v ± e_k` and Catmull-Rom there needs the
/// face's nodes only.
#[inline(always)]
fn gradient_line(g: [f64; 3], d: f64, s: [f64; 3], unit: [bool; 3]) -> Line {
    let (m, e, t, dir, mut delta) = line_parts(g, d, s);
    let (ax, ay, az) = (e[0].abs(), e[1].abs(), e[2].abs());
    let k = if ax >= ay && ax >= az {
        0
    } else if ay >= az {
        1
    } else {
        2
    };
    // (`e` is NaN only where `g = 0`: no face then.)
    let face = (unit[k] && e[k].is_finite()).then(|| {
        delta[k] = if e[k] < 0.0 { -1.0 } else { 1.0 };
        k
    });
    Line {
        m,
        e,
        t,
        dir,
        delta,
        face,
    }
}

/// `g` by Catmull-Rom at `v + delta` on `line` (on the face where it has one: the same
/// values from a quarter of the nodes).
#[inline(always)]
fn cubic_on(g: &Around, line: &Line, delta: [f64; 3]) -> [f64; 3] {
    match line.face {
        Some(k) => subvoxel::interpolate_gradient_cubic_face(g, k, delta),
        None => interpolate_gradient_cubic(g, delta),
    }
}

crate::simd::kernel! {
    /// The gradient line and `|g(u−)|, |g(u+)|` by Catmull-Rom at four voxels
    /// ([`Ctx::cubic4`]), each on its face where it has one ([`cubic_on`]).
    fn cubic_norms4(g: &Around, q: [u32; 4], d: f64, s: [f64; 3], unit: [bool; 3]) -> [(Line, (f64, f64)); 4] {
        std::array::from_fn(|l| {
            let at = Around {
                plane: g.plane.map(|p| p + q[l] as usize),
                ..*g
            };
            let line = gradient_line(at.at([0, 0, 0]), d, s, unit);
            (line, cubic_norms(&at, &line))
        })
    }
}

/// `|g(u−)|, |g(u+)|` by Catmull-Rom on `line` through the voxel `g` is around.
#[inline(always)]
fn cubic_norms(g: &Around, line: &Line) -> (f64, f64) {
    let dl = line.delta;
    (
        norm(cubic_on(g, line, [-dl[0], -dl[1], -dl[2]])),
        norm(cubic_on(g, line, dl)),
    )
}

/// Step 1 on one brick: the edge-voxels of `core` with `|g| > floor` (gradient units: CT value
/// per physical length), with sub-voxel points and normals. `samples` is laid out over
/// `sample`, which must contain `core` grown by [`halo`]`(params)`.
pub fn detect(
    samples: Samples,
    sample: &Extent,
    core: &Extent,
    params: &EdgeParams,
    floor: f32,
    scratch: &mut EdgeScratch,
) -> Result<BrickEdges, EdgeError> {
    run(samples, sample, core, params, floor, scratch, None)
}

/// [`detect`] with pruning (`params.prune` set), and the local hysteresis components of the
/// points it returns — what [`crate::stage::hysteresis::local_components`] finds for them
/// (the same components, numbered in the same order) — found once for the pruning instead
/// of twice.
pub fn detect_labelled(
    samples: Samples,
    sample: &Extent,
    core: &Extent,
    params: &EdgeParams,
    floor: f32,
    scratch: &mut EdgeScratch,
) -> Result<
    (
        BrickEdges,
        crate::stage::hysteresis::LocalComponents,
        crate::stage::hysteresis::Seam,
    ),
    EdgeError,
> {
    let edges = run(samples, sample, core, params, floor, scratch, None)?;
    let (local, seam) = match (scratch.components.take(), params.prune) {
        (Some(c), _) => c,
        (None, Some(pr)) => crate::stage::hysteresis::local_components(&edges, pr.t_low, pr.t_high),
        (None, None) => {
            crate::stage::hysteresis::local_components(&edges, floor as f64, f64::INFINITY)
        }
    };
    Ok((edges, local, seam))
}

/// What the survey pass learns from one brick.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Survey {
    /// Blur profiles of the edge-voxels with `|g| > params.blur_floor` chosen by
    /// `params.blur_every` (the same points as [`detect`] gives blur samples at, with the
    /// same values once inverted: [`BlurProfile::sample`]), for [`estimate_blur_from`].
    pub blur: Vec<BlurProfile>,
    /// `|g|` of every core voxel, for
    /// the noise floor of `T_low` ([`sigma::noise_low`]).
    pub histogram: sigma::GradientHistogram,
    pub stats: EdgeStats,
}

/// The survey pass, run before the thresholds are known: the sweep with the histogram,
/// the non-maximum suppression above the blur floor, and the sub-voxel work only at the
/// points sampled for the blur — a small fraction of [`detect`]'s cost.
pub fn survey(
    samples: Samples,
    sample: &Extent,
    core: &Extent,
    params: &EdgeParams,
    scratch: &mut EdgeScratch,
) -> Result<Survey, EdgeError> {
    let mut histogram = sigma::GradientHistogram::default();
    scratch.profiles.clear();
    let e = run(
        samples,
        sample,
        core,
        params,
        params.blur_floor,
        scratch,
        Some(&mut histogram),
    )?;
    Ok(Survey {
        blur: std::mem::take(&mut scratch.profiles),
        histogram,
        stats: e.stats,
    })
}

/// What every voxel's sub-steps share.
struct Ctx<'a, T> {
    params: &'a EdgeParams,
    field: Field<'a, T>,
    steps: Steps,
    d: f64,
    inv_spacing: [f64; 3],
    /// The axes whose spacing is `d`.
    unit: [bool; 3],
    /// `d / s_i`, for the suppression ([`suppression::scales`]).
    scales: [f32; 3],
    /// The first voxel of the gradient ring's region, which [`Maximum`]s count from.
    ring_min: [i64; 3],
    needs_phi: bool,
}

impl<T: Sample> Ctx<'_, T> {
    /// The gradient line through a voxel of gradient `g` ([`gradient_line`]).
    #[inline]
    fn line(&self, g: [f64; 3]) -> Line {
        gradient_line(g, self.d, self.inv_spacing, self.unit)
    }

    /// The gradient line and `|g(u−)|, |g(u+)|` by Catmull-Rom at four voxels of one plane
    /// (`q`, offsets in the plane whose origin `g` is around), lane by lane: what
    /// [`Ctx::point`] computes without them.
    #[inline]
    fn cubic4(&self, g: &Around, q: [u32; 4]) -> [(Line, (f64, f64)); 4] {
        cubic_norms4(g, q, self.d, self.inv_spacing, self.unit)
    }

    #[inline]
    fn sampled(&self, index: u64) -> bool {
        let n = self.params.blur_every;
        if n == 0 {
            return false;
        }
        let h = mix(index);
        // The same test as `is_multiple_of`, without a division in the common case.
        if n.is_power_of_two() {
            h & (n - 1) == 0
        } else {
            h.is_multiple_of(n)
        }
    }

    /// Steps 4a–4c at an edge-voxel: sub-voxel point, normal, and for the points sampled
    /// for the blur ([`Ctx::sampled`]) the blur profile, not inverted (the point's `sigma`
    /// is NaN). `cubic`: the gradient line and `|g(u−)|, |g(u+)|` by Catmull-Rom if the
    /// caller has them already (see [`Ctx::cubic4`]).
    fn point(
        &self,
        g: &Around,
        mx: &Maximum,
        cubic: Option<(Line, (f64, f64))>,
        phi: &mut PhiCache,
        stats: &mut EdgeStats,
    ) -> (EdgePoint, Option<BlurProfile>) {
        let (field, steps, params) = (&self.field, &self.steps, self.params);
        let v = mx.v(self.ring_min);
        let index = global_index(params.dims, v);
        let (a, c) = ((mx.a2 as f64).sqrt(), (mx.c2 as f64).sqrt());
        let spacing = params.spacing;
        let (line, (ac, cc)) = cubic.unwrap_or_else(|| {
            let line = self.line(g.at([0, 0, 0]));
            (line, cubic_norms(g, &line))
        });
        let (m, e, t, dir) = (line.m, line.e, line.t, line.dir);
        let fo = field.offset(v);
        let po = if self.needs_phi {
            phi.extent.offset_of(v)
        } else {
            0
        };

        // 4a. The sub-voxel point, as a parameter s along the gradient line.
        let s_par = parabola_offset(a, m, c, t);
        let s_gauss = gaussian_offset(ac, m, cc, t);
        let found = match params.subvoxel {
            Subvoxel::Parabola => Some(s_par),
            Subvoxel::Gaussian => s_gauss,
            Subvoxel::ZeroCrossing => {
                let mut block = [0.0f64; 27];
                for (k, b) in block.iter_mut().enumerate() {
                    let dd = [
                        (k % 3) as isize - 1,
                        ((k / 3) % 3) as isize - 1,
                        (k / 9) as isize - 1,
                    ];
                    *b = phi.get(
                        offset_by(po, dd, phi.sy, phi.sz),
                        field,
                        offset_by(fo, dd, field.sy, field.sz),
                        steps,
                    );
                }
                zero_crossing(&block, dir, t, s_par)
            }
        };
        let s = found.unwrap_or_else(|| {
            stats.fallbacks += 1;
            s_par
        });
        let pd = dir.map(|c| c * s);

        // 4b. The normal at p.
        let (base, frac) = cells(pd);
        let mut corners = [[0.0f64; 3]; 8];
        for (k, corner) in corners.iter_mut().enumerate() {
            let dd = [
                base[0] + (k & 1) as isize,
                base[1] + ((k >> 1) & 1) as isize,
                base[2] + ((k >> 2) & 1) as isize,
            ];
            let fc = offset_by(fo, dd, field.sy, field.sz);
            *corner = match params.normals {
                Normals::Gradient => gradient4_at(field, fc, steps),
                Normals::Paper => {
                    let pc = offset_by(po, dd, phi.sy, phi.sz);
                    let fst = [1, field.sy, field.sz];
                    let pst = [1, phi.sy, phi.sz];
                    std::array::from_fn(|i| {
                        let up = phi.get(pc + pst[i], field, fc + fst[i], steps);
                        let down = phi.get(pc - pst[i], field, fc - fst[i], steps);
                        (up - down) * steps.half[i]
                    })
                }
            };
        }
        let nv: [f64; 3] = std::array::from_fn(|i| {
            let c: [f64; 8] = std::array::from_fn(|k| corners[k][i]);
            subvoxel::trilinear(&c, frac)
        });
        let nl = norm(nv);
        let nv = if nl > 0.0 && nl.is_finite() {
            nv.map(|x| x / nl)
        } else {
            e
        };

        let p: [f64; 3] = std::array::from_fn(|i| v[i] as f64 + pd[i]);

        // 4c. The blur profile, for a sample of the points that could be strong: grid values
        // of |g| on the axis k closest to the normal, at v ± 2e_k while the profile's tails
        // there stand well above noise, else at v ± e_k (sigma.rs).
        let mut blur = None;
        if m > params.blur_floor as f64 && self.sampled(index) {
            let k = (0..3)
                .max_by(|&x, &y| nv[x].abs().total_cmp(&nv[y].abs()).then(y.cmp(&x)))
                .unwrap_or(0);
            let unit =
                |j: isize| -> [isize; 3] { std::array::from_fn(|i| if i == k { j } else { 0 }) };
            let (a2, c2) = (g.norm(unit(-2)), g.norm(unit(2)));
            let (j, aj, cj) = if a2.min(c2) > sigma::WIDE_TAIL * m {
                (2.0, a2, c2)
            } else {
                (1.0, g.norm(unit(-1)), g.norm(unit(1)))
            };
            let ne = nv[0] * e[0] + nv[1] * e[1] + nv[2] * e[2];
            let profile = sigma::Profile {
                curvature: (m * m / (aj * cj)).ln(),
                offset: -s_gauss.unwrap_or(s) * ne,
                step: j * spacing[k] * nv[k],
            };
            blur = Some(BlurProfile {
                index,
                g: m as f32,
                profile,
                normal: nv,
            });
        }

        let point = EdgePoint {
            index,
            p,
            n: nv.map(|x| x as f32),
            g: m as f32,
            sigma: f32::NAN,
        };
        (point, blur)
    }
}

/// A point of [`detect`] ([`Ctx::point`]): its blur profile, if any, inverted into it.
fn with_blur((mut p, blur): (EdgePoint, Option<BlurProfile>), spacing: [f64; 3]) -> EdgePoint {
    if let Some(s) = blur.and_then(|b| b.sample(spacing)) {
        p.sigma = s.sigma;
    }
    p
}

fn run(
    samples: Samples,
    sample: &Extent,
    core: &Extent,
    params: &EdgeParams,
    floor: f32,
    scratch: &mut EdgeScratch,
    survey: Option<&mut sigma::GradientHistogram>,
) -> Result<BrickEdges, EdgeError> {
    params.validate()?;
    let halo = halo(params);
    if samples.len() as u64 != sample.len() {
        return Err(EdgeError::Samples {
            core: *core,
            len: samples.len(),
            expected: sample.len(),
        });
    }
    if !Extent::from_dims(params.dims).contains_extent(core) {
        return Err(EdgeError::Core {
            core: *core,
            dims: params.dims,
        });
    }
    let out = BrickEdges {
        core: *core,
        dims: params.dims,
        points: Vec::new(),
        stats: EdgeStats::default(),
    };
    if core.is_empty() {
        return Ok(out);
    }
    if !sample.contains_extent(&core.pad_by(halo)) {
        return Err(EdgeError::Halo(Box::new(HaloMismatch {
            core: *core,
            sample: *sample,
            halo,
        })));
    }

    // 1. The field derivatives are taken on: the samples as they were read, or smoothed.
    let reach = field_radius(params);
    let field_extent = core.pad_by([reach; 3]);
    // The same calls on either sample type.
    macro_rules! on_samples {
        ($v:ident => $e:expr) => {
            match samples {
                Samples::F32($v) => $e,
                Samples::U16($v) => $e,
            }
        };
    }
    match params.smooth {
        Some(s) => {
            let w = smooth::gaussian_weights(s);
            let mut smoothed = std::mem::take(&mut scratch.smoothed);
            on_samples!(v => smooth::smooth(
                v,
                sample,
                &field_extent,
                &w,
                &mut scratch.tmp_a,
                &mut scratch.tmp_b,
                &mut smoothed,
            ));
            let field = Field::new(&smoothed[..], field_extent);
            let r = sweep(field, core, params, floor, scratch, survey, out);
            scratch.smoothed = smoothed;
            r
        }
        None => on_samples!(v => sweep(
            Field::new(v, *sample),
            core,
            params,
            floor,
            scratch,
            survey,
            out
        )),
    }
}

/// Steps 2–5 of [`run`] on `field`, the samples or their smoothing.
fn sweep<T: Sample>(
    field: Field<T>,
    core: &Extent,
    params: &EdgeParams,
    floor: f32,
    scratch: &mut EdgeScratch,
    mut survey: Option<&mut sigma::GradientHistogram>,
    mut out: BrickEdges,
) -> Result<BrickEdges, EdgeError> {
    let needs_phi = params.subvoxel == Subvoxel::ZeroCrossing || params.normals == Normals::Paper;
    let phi_extent = core.pad_by(
        [INTERPOLATION_RADIUS
            + if params.normals == Normals::Paper {
                PHI_GRADIENT_RADIUS
            } else {
                0
            }; 3],
    );
    if needs_phi {
        scratch.phi.clear();
        scratch.phi.resize(phi_extent.len() as usize, f32::NAN);
    }
    let ps = phi_extent.strides();
    let mut phi = PhiCache {
        values: &mut scratch.phi,
        extent: phi_extent,
        sy: ps[1],
        sz: ps[2],
    };
    let grad_extent = core.pad_by([CUBIC_RADIUS.max(PROFILE_RADIUS); 3]);
    let ctx = Ctx {
        params,
        field,
        steps: Steps::new(params.spacing),
        d: params.d(),
        inv_spacing: params.spacing.map(|s| 1.0 / s),
        unit: params.spacing.map(|s| s == params.d()),
        scales: suppression::scales(params.spacing),
        ring_min: grad_extent.min,
        needs_phi,
    };
    let half = ctx.steps.half.map(|h| h as f32);

    // 2–3. The sweep: the gradient plane by plane on the core grown by the reach of
    // Catmull-Rom and the blur profile, the candidates of each core plane, the non-maximum
    // suppression of a plane once the plane above it is computed and, in the survey, the
    // sub-voxel work of a plane once the two above it are.
    let floor = floor.max(0.0);
    let floor2 = floor * floor;
    let ring = &mut scratch.ring;
    ring.reset(grad_extent);
    scratch.maxima.clear();
    let surveying = survey.is_some();
    // The planes of the core, swept once.
    let (z0, z1) = (core.min[2], core.max[2]);
    let in_part = |z: i64| z >= z0 && z < z1;
    scratch.next.clear();
    scratch.candidates.clear();
    let mut done = scratch.maxima.len();
    ring.seek(z0 - 2);
    for z in z0 - 2..z1 + 2 {
        debug_assert_eq!(ring.next_plane(), z);
        ring.push_plane(
            &ctx.field,
            half,
            Some(Scan {
                core,
                floor2,
                candidates: &mut scratch.next,
                hist: survey.as_deref_mut(),
            }),
        );
        out.stats.candidates += scratch.next.len() as u64;
        let zn = z - 1;
        if in_part(zn) {
            let planes = ring.planes(zn);
            if surveying {
                // The survey uses the sampled maxima only: no need to test the others.
                let nx = ring.row_length();
                scratch.candidates.retain(|&q| {
                    let (x, y) = (q % nx, q / nx);
                    let v = [ctx.ring_min[0] + x as i64, ctx.ring_min[1] + y as i64, zn];
                    ctx.sampled(global_index(params.dims, v))
                });
            }
            let origin = ring.around(&planes, 0);
            let (zl, nx) = ((zn - ctx.ring_min[2]) as u32, ring.row_length());
            let mut push = |q: u32, [_, a2, c2]: suppression::Magnitudes| {
                scratch.maxima.push(Maximum {
                    q,
                    at: [q % nx, q / nx, zl],
                    g: norm(origin.at_from(q)) as f32,
                    a2,
                    c2,
                });
            };
            // Eight candidates at a time (AVX2 gathers where the CPU has them).
            let mut groups = scratch.candidates.chunks_exact(8);
            for grp in &mut groups {
                let q: &[u32; 8] = grp.try_into().expect("eight");
                let [m2, a2, c2] = suppression::magnitudes8(&origin, q, ctx.scales);
                for (l, &ql) in q.iter().enumerate() {
                    let mags = [m2[l], a2[l], c2[l]];
                    if suppression::is_maximum(mags) {
                        push(ql, mags);
                    }
                }
            }
            for &q in groups.remainder() {
                let mags = suppression::magnitudes(&origin, q, ctx.scales);
                if suppression::is_maximum(mags) {
                    push(q, mags);
                }
            }
        }
        std::mem::swap(&mut scratch.candidates, &mut scratch.next);
        scratch.next.clear();
        if surveying && in_part(z - 2) {
            let planes = ring.planes(z - 2);
            // The maxima of plane z − 1 (found just above) wait for the next plane.
            let zl = (z - 2 - ctx.ring_min[2]) as u32;
            for mx in scratch.maxima[done..]
                .iter()
                .take_while(|mx| mx.at[2] == zl)
            {
                let (p, blur) = ctx.point(
                    &ring.around(&planes, mx.q),
                    mx,
                    None,
                    &mut phi,
                    &mut out.stats,
                );
                out.points.push(p);
                scratch.profiles.extend(blur);
                done += 1;
            }
        }
    }
    out.stats.maxima = scratch.maxima.len() as u64;
    if surveying {
        return Ok(out);
    }

    // 3b. Pruning: drop what the hysteresis would drop whatever the other bricks hold.
    scratch.components = None;
    if let Some(pr) = params.prune {
        let mx = &scratch.maxima;
        let (mut local, seam) = crate::stage::hysteresis::label_with(
            core,
            params.dims,
            mx.len(),
            |i| (global_index(params.dims, mx[i].v(ctx.ring_min)), mx[i].g),
            |i| mx[i].v(ctx.ring_min),
            pr.t_low,
            pr.t_high,
        );
        let keep: Vec<bool> = local
            .strong
            .iter()
            .zip(&local.seam_slot)
            .map(|(&st, &slot)| st || slot != crate::stage::hysteresis::NONE)
            .collect();
        let kept = |c: u32| c != crate::stage::hysteresis::NONE && keep[c as usize];
        let mut i = 0;
        scratch.maxima.retain(|_| {
            let c = local.component[i];
            i += 1;
            kept(c)
        });
        // The kept components, renumbered in order (the pruned ones were most of them:
        // isolated noise maxima), so that only the kept points' share is held.
        let none = crate::stage::hysteresis::NONE;
        let mut new_id = vec![none; keep.len()];
        let mut n = 0u32;
        for (c, k) in keep.iter().enumerate() {
            if *k {
                new_id[c] = n;
                n += 1;
            }
        }
        local.component = local
            .component
            .iter()
            .filter(|&&c| kept(c))
            .map(|&c| new_id[c as usize])
            .collect();
        fn compact<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
            v.iter()
                .zip(keep)
                .filter_map(|(x, &k)| k.then_some(*x))
                .collect()
        }
        local.strong = compact(&local.strong, &keep);
        local.seam_slot = compact(&local.seam_slot, &keep);
        out.stats.pruned = out.stats.maxima - scratch.maxima.len() as u64;
        scratch.components = Some((local, seam));
    }

    // 4. The sub-voxel work at the remaining maxima, in order: the gradient planes around
    // each computed again as the maxima move up through the brick.
    // Only the rows the maxima read are computed: `y ± reach` (Catmull-Rom's and the blur
    // profile's) in planes `z ± reach`. `rows_of` marks, per plane of the gradient extent,
    // the rows within reach of a maximum of that plane; a plane pushed needs the rows of
    // the maxima within reach of it.
    out.points.reserve(scratch.maxima.len());
    let gshape = grad_extent.shape().map(|s| s as usize);
    let (ny, nzg) = (gshape[1], gshape[2]);
    // The reach the gradient extent was grown by: Catmull-Rom's nodes, the blur profile.
    let reach = CUBIC_RADIUS.max(PROFILE_RADIUS) as usize;
    let rows_of = &mut scratch.rows_of;
    rows_of.clear();
    rows_of.resize(ny * nzg, false);
    for m in &scratch.maxima {
        let (zi, yi) = (m.at[2] as usize, m.at[1] as usize);
        rows_of[zi * ny + yi - reach..=zi * ny + yi + reach].fill(true);
    }
    let need = &mut scratch.need;
    need.resize(ny, false);
    let ring = &mut scratch.ring;
    let mx = &scratch.maxima;
    let mut i = 0;
    while i < mx.len() {
        let zl = mx[i].at[2];
        let z = ctx.ring_min[2] + zl as i64;
        let mut e = i + 1;
        while e < mx.len() && mx[e].at[2] == zl {
            e += 1;
        }
        ring.seek(z - 2);
        while ring.next_plane() < z + 3 {
            let p = (ring.next_plane() - grad_extent.min[2]) as usize;
            need.fill(false);
            for q in p.saturating_sub(reach)..(p + reach + 1).min(nzg) {
                for (n, &r) in need.iter_mut().zip(&rows_of[q * ny..(q + 1) * ny]) {
                    *n |= r;
                }
            }
            ring.push_plane_rows(&ctx.field, half, need);
        }
        let planes = ring.planes(z);
        let origin = ring.around(&planes, 0);
        // The Catmull-Rom samples, the costliest part, four maxima at a time.
        let mut quads = mx[i..e].chunks_exact(4);
        for quad in &mut quads {
            let cubic = ctx.cubic4(&origin, [0, 1, 2, 3].map(|l| quad[l].q));
            for (m, cu) in quad.iter().zip(cubic) {
                let p = with_blur(
                    ctx.point(
                        &ring.around(&planes, m.q),
                        m,
                        Some(cu),
                        &mut phi,
                        &mut out.stats,
                    ),
                    params.spacing,
                );
                out.points.push(p);
            }
        }
        for m in quads.remainder() {
            let p = with_blur(
                ctx.point(
                    &ring.around(&planes, m.q),
                    m,
                    None,
                    &mut phi,
                    &mut out.stats,
                ),
                params.spacing,
            );
            out.points.push(p);
        }
        i = e;
    }
    Ok(out)
}
