//! The blur of the data and the hysteresis thresholds that follow it (METHOD.md Step 1,
//! "Hysteresis", and "What the published method does on blurred test volumes").
//!
//! The paper's `T_g = min|Δm|/(2d)` is the gradient maximum of a step spread over two voxels.
//! Under a Gaussian PSF of width σ the gradient of a step Δ peaks near `Δ/(σ√(2π))`, below
//! `Δ/(2d)` once σ ≳ 0.8 voxel, so the published rule finds no strong edge on blurred data.
//! Here the thresholds follow σ, which the user gives (`--psf`) or which is estimated from the
//! edge profiles themselves:
//!
//! * **Per point** ([`invert_profile`]): at an edge-voxel `v`, the grid values `a, b, c` of
//!   `|g|` at `v − j·e_k, v, v + j·e_k` (`k` the axis closest to the normal) are samples of the
//!   gradient profile across the edge, `h = j·s_k·|n_k|` apart. Grid values, so no
//!   interpolation error. `j = 2` while `a, c` at `j = 2` exceed [`WIDE_TAIL`]`·b` (the wider
//!   baseline measures a wide profile's curvature well above the noise, and `v ± 2e_k` play no
//!   part in the non-maximum suppression that selects `b`, whose noise would bias it); else
//!   `j = 1` (a sharp profile's tails at `j = 2` drown in noise). For a Gaussian profile
//!   `ln(b²/(ac)) = h²/σ²` whatever the sub-voxel offset of the peak; the central
//!   differences widen the profile by a box per axis (half width `s_i·|n_i|`), which
//!   matters at σ ≲ 1 voxel. So σ is found by inverting
//!   the exact model of what central differences see on a blurred plane,
//!   `|g|(s) ∝ √(Σ n_i² F_i(s)²)`, `F_i(s) = [Φ((s + s_i|n_i|)/σ) − Φ((s − s_i|n_i|)/σ)]/(2 s_i|n_i|)`,
//!   at the measured offsets of the three samples from the sub-voxel point: exact for a plane,
//!   whatever its orientation and offset.
//! * **Globally** ([`estimate_blur`]): the median over the strong points, where "strong" is the
//!   high threshold of the current estimate (a fixed point, started from the largest supported
//!   blur so that no real edge is left out at first).
//!
//! The σ estimated is the Gaussian width of the edge profile *in the field the gradients are
//! taken on*: the PSF, ⊕ the voxel box if the data integrates over voxels (partial volume;
//! it adds `1/12` voxel² along any normal), ⊕ the pre-smoothing if any. That is the width the
//! thresholds need, since it sets the height of the gradient maxima; [`field_sigma`] and
//! [`psf_without_box`] convert.
//!
//! **Thresholds** ([`thresholds`]): `T_high = κ·min|Δm|·P(σ)`, where `P(σ)` is the smallest
//! gradient maximum an edge-voxel of a unit step can have under blur σ, as the central
//! differences measure it (an axis-aligned step half a voxel off the voxel centres, along the
//! coarsest axis): `P(σ) = [Φ(1.5s/σ) − Φ(−0.5s/σ)]/(2s)`. As σ → 0, `P → 1/(2s)`: the paper's
//! `T_g` is this rule with κ = 1 and no blur. In the form `T_high = κ'·min|Δm|/(σ√(2π))`,
//! `κ' = κ·P(σ)·σ√(2π)` runs from 0.26 at σ = 0.5 voxel to 0.48 at 2.5 ([`kappa_gaussian`]).
//! `κ = 0.5`: half the weakest expected maximum, so an edge stays strong through a 15 % error
//! in σ, noise, curvature, cupping (METHOD.md saw −17 %) and thin walls whose two edges
//! overlap. `T_low = T_high/10`, the paper's ratio.

use super::EdgeError;

/// Margin of the high threshold below the weakest expected gradient maximum.
pub const KAPPA: f64 = 0.5;
/// `T_low = LOW_RATIO · T_high` (the paper's ratio).
pub const LOW_RATIO: f64 = 0.1;
/// The largest blur (voxels) the estimator is set up for: pass 1's floors are the thresholds
/// of this blur, so no edge of a supported blur is missed before σ is known.
pub const MAX_SIGMA_VOXELS: f64 = 4.0;
/// The smallest blur (voxels) the per-point inversion resolves; sharper profiles clamp here.
pub const MIN_SIGMA_VOXELS: f64 = 0.1;
/// The blur profile uses the samples at `v ± 2e_k` while both exceed this share of `|g(v)|`.
pub const WIDE_TAIL: f64 = 0.2;
/// Variance (voxel²) the voxel box adds along any unit normal: `Σ n_i²/12`.
pub const BOX_VARIANCE: f64 = 1.0 / 12.0;

/// `erfc(x)`: Numerical Recipes' Chebyshev fit (`erfcc`), fractional error below 1.2·10⁻⁷
/// everywhere, one `exp`. Plenty for fitting blur widths.
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let ans = t * poly.exp();
    if x >= 0.0 { ans } else { 2.0 - ans }
}

/// `P(X > x)` for a standard normal `X`.
fn upper_tail(x: f64) -> f64 {
    0.5 * erfc(x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Standard normal probability of `[lo, hi]`, computed from the nearer tail so that it keeps
/// its relative accuracy far from 0.
pub fn normal_mass(lo: f64, hi: f64) -> f64 {
    if lo >= 0.0 {
        upper_tail(lo) - upper_tail(hi)
    } else if hi <= 0.0 {
        upper_tail(-hi) - upper_tail(-lo)
    } else {
        1.0 - upper_tail(-lo) - upper_tail(hi)
    }
}

/// Mean of the Gaussian density of width `sigma` over `[s − a, s + a]` (what a central
/// difference with half step `a` measures of a blurred unit step at offset `s`).
fn box_mean(s: f64, a: f64, sigma: f64) -> f64 {
    let w = a / sigma;
    let u = s / sigma;
    if w < 0.05 {
        // Second-order expansion: the interval is too short for a difference of tails.
        let pdf = (-0.5 * u * u).exp() / (sigma * (2.0 * std::f64::consts::PI).sqrt());
        pdf * (1.0 + w * w * (u * u - 1.0) / 6.0)
    } else {
        normal_mass(u - w, u + w) / (2.0 * a)
    }
}

/// `|g|` by central differences at profile coordinate `s` (physical) of a unit step with
/// unit normal `n`, blurred by a Gaussian of width `sigma` (physical).
pub fn model_gradient(s: f64, n: [f64; 3], spacing: [f64; 3], sigma: f64) -> f64 {
    let mut sum = 0.0;
    for i in 0..3 {
        let f = box_mean(s, spacing[i] * n[i].abs(), sigma);
        sum += n[i] * n[i] * f * f;
    }
    sum.sqrt()
}

/// The measured profile of one edge-voxel: `curvature = ln(b²/(a·c))` of three samples of
/// `|g|` at profile coordinates (physical, along the normal from the edge) `offset − step`,
/// `offset`, `offset + step`: `v` and the two points `u± = v ± t·e` of the gradient line.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Profile {
    pub curvature: f64,
    pub offset: f64,
    pub step: f64,
}

/// σ (physical) of the Gaussian blur that makes the central-difference model of a blurred
/// plane reproduce `profile`; `None` when the profile is not a peak along its axis. Clamped
/// to `[MIN_SIGMA_VOXELS, MAX_SIGMA_VOXELS]·d` (a profile sharper or flatter than the model can
/// represent counts at the bound, so a median is not biased by dropping it).
pub fn invert_profile(profile: &Profile, n: [f64; 3], spacing: [f64; 3]) -> Option<f64> {
    let r = profile.curvature;
    if !r.is_finite() || r <= 0.0 {
        return None;
    }
    let step = profile.step;
    let (sa, sb, sc) = (profile.offset - step, profile.offset, profile.offset + step);
    let d = spacing.iter().copied().fold(f64::INFINITY, f64::min);
    // f(x) = R_model(e^x) − R_measured: decreasing in x (a wider blur, a flatter peak).
    let f = |x: f64| -> f64 {
        let sigma = x.exp();
        let mb = model_gradient(sb, n, spacing, sigma);
        let ma = model_gradient(sa, n, spacing, sigma);
        let mc = model_gradient(sc, n, spacing, sigma);
        (mb * mb / (ma * mc)).ln() - r
    };
    let (mut lo, mut hi) = ((MIN_SIGMA_VOXELS * d).ln(), (MAX_SIGMA_VOXELS * d).ln());
    let (mut flo, mut fhi) = (f(lo), f(hi));
    if fhi >= 0.0 {
        return Some(hi.exp());
    }
    if flo.is_nan() || flo <= 0.0 {
        return Some(lo.exp());
    }
    // Illinois (regula falsi that halves the value at an end kept twice), bisecting while
    // f(lo) is not finite.
    let mut last_moved = 0i32; // −1: lo moved last, +1: hi moved last
    for _ in 0..100 {
        if hi - lo < 1e-9 {
            break;
        }
        let mut x = if flo.is_finite() {
            (lo * fhi - hi * flo) / (fhi - flo)
        } else {
            0.5 * (lo + hi)
        };
        if !(x > lo && x < hi) {
            x = 0.5 * (lo + hi);
        }
        let fx = f(x);
        if fx == 0.0 {
            return Some(x.exp());
        }
        if fx > 0.0 || fx.is_nan() {
            lo = x;
            flo = fx;
            if last_moved < 0 {
                fhi *= 0.5;
            }
            last_moved = -1;
        } else {
            hi = x;
            fhi = fx;
            if last_moved > 0 && flo.is_finite() {
                flo *= 0.5;
            }
            last_moved = 1;
        }
    }
    Some((0.5 * (lo + hi)).exp())
}

/// The median of the finite, positive estimates (`None` if there is none): the robust
/// combination of per-point blur estimates.
pub fn estimate_sigma(estimates: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = estimates
        .iter()
        .copied()
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

/// Which hysteresis thresholds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Thresholds {
    /// The paper: `T_g = min|Δm|/(2d)`, `T_low = T_g/10`.
    Paper,
    /// Following the blur: `sigma` is the width (voxels of `d`) of the edge profile in the
    /// field the gradients are taken on (see [`field_sigma`]).
    Blur { sigma: f64 },
}

/// Smallest gradient maximum (per unit step, physical) an edge-voxel can have under a blur of
/// physical width `sigma` with grid step `s`: the axis-aligned step half a voxel off, as the
/// central differences measure it. Tends to `1/(2s)` as `sigma → 0`.
pub fn peak_gradient(sigma: f64, s: f64) -> f64 {
    if sigma <= 0.0 {
        return 1.0 / (2.0 * s);
    }
    normal_mass(-0.5 * s / sigma, 1.5 * s / sigma) / (2.0 * s)
}

/// κ' such that the [`Thresholds::Blur`] high threshold equals `κ'·min|Δm|/(σ√(2π))`
/// (isotropic spacing `d`, σ in voxels).
pub fn kappa_gaussian(sigma_voxels: f64) -> f64 {
    KAPPA * peak_gradient(sigma_voxels, 1.0) * sigma_voxels * (2.0 * std::f64::consts::PI).sqrt()
}

fn min_contrast(materials: &[f64]) -> Result<f64, EdgeError> {
    if materials.len() < 2 {
        return Err(EdgeError::Materials(format!(
            "expected at least two materials, got {}",
            materials.len()
        )));
    }
    if let Some(v) = materials.iter().find(|v| !v.is_finite()) {
        return Err(EdgeError::Materials(format!(
            "expected finite material values, got {v}"
        )));
    }
    let mut min = f64::INFINITY;
    for (i, a) in materials.iter().enumerate() {
        for b in &materials[i + 1..] {
            min = min.min((a - b).abs());
        }
    }
    if min <= 0.0 {
        return Err(EdgeError::Materials(
            "two materials have the same value: no contrast to threshold".into(),
        ));
    }
    Ok(min)
}

fn check_spacing(spacing: [f64; 3]) -> Result<(), EdgeError> {
    if spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
        Ok(())
    } else {
        Err(EdgeError::Spacing(spacing))
    }
}

/// `(T_high, T_low)` in gradient units (CT value per physical length) for the material
/// values `materials` (at least two, all distinct).
pub fn thresholds(
    materials: &[f64],
    spacing: [f64; 3],
    rule: Thresholds,
) -> Result<(f64, f64), EdgeError> {
    check_spacing(spacing)?;
    let delta = min_contrast(materials)?;
    let d = spacing.iter().copied().fold(f64::INFINITY, f64::min);
    let high = match rule {
        Thresholds::Paper => delta / (2.0 * d),
        Thresholds::Blur { sigma } => {
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(EdgeError::Sigma {
                    flag: "--psf".into(),
                    value: sigma,
                });
            }
            let s = spacing.iter().copied().fold(0.0, f64::max);
            KAPPA * delta * peak_gradient(sigma * d, s)
        }
    };
    Ok((high, LOW_RATIO * high))
}

/// The floors of pass 1 when σ is to be estimated: `(candidate floor, blur floor)`, the low
/// and the high threshold of the largest supported blur. Every point that could be kept
/// under any supported blur is detected, and every point that could be strong gets a blur
/// estimate.
pub fn estimation_floors(materials: &[f64], spacing: [f64; 3]) -> Result<(f64, f64), EdgeError> {
    let (high, low) = thresholds(
        materials,
        spacing,
        Thresholds::Blur {
            sigma: MAX_SIGMA_VOXELS,
        },
    )?;
    Ok((low, high))
}

/// The blur of the field the gradients are taken on, in voxels: the data's blur `psf`
/// widened by the pre-smoothing `smooth` (both voxels).
pub fn field_sigma(psf: f64, smooth: Option<f64>) -> f64 {
    let s = smooth.unwrap_or(0.0);
    (psf * psf + s * s).sqrt()
}

/// The PSF of data that integrates over the voxel box, from its effective blur (voxels).
pub fn psf_without_box(effective: f64) -> f64 {
    (effective * effective - BOX_VARIANCE).max(0.0).sqrt()
}

/// How far above the typical noise gradient `T_low` is held (see [`noise_low`]).
pub const NOISE_FACTOR: f64 = 2.0;

/// `|g|` over the voxels of the cores, in 16 bins per octave (the bins of `|g|²` by its f32
/// exponent and top five mantissa bits): a few kB per brick, merged by adding counts.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GradientHistogram {
    pub counts: Vec<u64>,
}

/// `|g|²` bits are shifted by this much: 32 bins per octave of `|g|²`.
const HIST_SHIFT: u32 = 18;

impl Default for GradientHistogram {
    fn default() -> Self {
        GradientHistogram {
            counts: vec![0; (0x7f80_0000u32 >> HIST_SHIFT) as usize + 1],
        }
    }
}

impl GradientHistogram {
    #[inline]
    pub fn add_squared(&mut self, g2: f32) {
        let b = (g2.max(0.0).to_bits() >> HIST_SHIFT) as usize;
        if let Some(c) = self.counts.get_mut(b) {
            *c += 1;
        }
    }

    pub fn merge(&mut self, other: &GradientHistogram) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The `q`-quantile of `|g|` (bin centre; within 2.2 %), `None` if empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let total = self.total();
        if total == 0 {
            return None;
        }
        let want = (q.clamp(0.0, 1.0) * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= want {
                if b == 0 {
                    return Some(0.0);
                }
                let mid = f32::from_bits(((b as u32) << HIST_SHIFT) | (1 << (HIST_SHIFT - 1)));
                return Some((mid as f64).sqrt());
            }
        }
        None
    }
}

/// Median of a Maxwell distribution of unit scale.
pub const MAXWELL_MEDIAN: f64 = 1.538_172;
/// [`data_thresholds`] assume edges at least this blurred (voxels), whatever the estimate.
pub const MIN_THRESHOLD_SIGMA: f64 = 1.0;
/// The thinnest wall (voxels) whose faces [`data_thresholds`] keep strong.
pub const THIN_WALL: f64 = 1.0;
/// `T_high ≥ NOISE_HIGH·a` and `T_low ≥ NOISE_LOW·a`, `a` the Maxwell scale of the gradient
/// noise: a strong edge stands clear of the noise's own maxima (the 99.9th percentile of a
/// Maxwell distribution is 4.0·a); a weak one above all but 3 % of it.
pub const NOISE_HIGH: f64 = 6.0;
pub const NOISE_LOW: f64 = 3.0;

/// The hysteresis thresholds `extract` uses under [`Thresholds::Blur`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataThresholds {
    pub high: f64,
    pub low: f64,
    /// Maxwell scale `a` of the gradient noise (CT value per physical length).
    pub noise_scale: f64,
}

/// [`thresholds`] for the data at hand: the blur rule at `σ ≥` [`MIN_THRESHOLD_SIGMA`]
/// (thin walls narrow their edges' profiles, so a smaller estimate is not trusted), lowered
/// by `1 − exp(−w²/(2σ²))` for a wall [`THIN_WALL`] voxels thick (its two faces cancel part
/// of each other's gradient), and held above the gradient noise of `hist` (most voxels lie
/// in flat material, where `|g|` of white noise is Maxwell distributed with median
/// [`MAXWELL_MEDIAN`]`·a`).
pub fn data_thresholds(
    materials: &[f64],
    spacing: [f64; 3],
    sigma: f64,
    hist: &GradientHistogram,
) -> Result<DataThresholds, EdgeError> {
    let sigma_t = sigma.max(MIN_THRESHOLD_SIGMA);
    let (high, low) = thresholds(materials, spacing, Thresholds::Blur { sigma: sigma_t })?;
    let thin = 1.0 - (-(THIN_WALL * THIN_WALL) / (2.0 * sigma_t * sigma_t)).exp();
    let a = noise_scale(hist);
    Ok(DataThresholds {
        high: (thin * high).max(NOISE_HIGH * a),
        low: (thin * low).max(NOISE_LOW * a),
        noise_scale: a,
    })
}

/// The Maxwell scale of the gradient noise (CT value per physical length): the median `|g|`
/// over [`MAXWELL_MEDIAN`] (most voxels lie inside materials).
pub fn noise_scale(hist: &GradientHistogram) -> f64 {
    hist.quantile(0.5).unwrap_or(0.0) / MAXWELL_MEDIAN
}

/// `T_low` held above the noise: `max(t_low, NOISE_FACTOR·median|g|)`, at most `t_high/2`.
/// Most voxels of a CT volume lie inside materials, so the median `|g|` is the noise's
/// (for white noise of deviation `s` per voxel, central differences give a Maxwell `|g|`
/// with median `1.54·s/(√2·d)`); twice that is exceeded by 2 % of noise voxels, whose
/// maxima then stay too sparse to chain into the edges (the paper's `T_g/10` assumes a
/// noise-free step; under blur `T_high/10` falls into the noise). Noise-free: median 0,
/// `t_low` unchanged.
pub fn noise_low(t_low: f64, t_high: f64, hist: &GradientHistogram) -> f64 {
    let median = hist.quantile(0.5).unwrap_or(0.0);
    t_low.max(NOISE_FACTOR * median).min(0.5 * t_high)
}

/// One point's contribution to the blur estimate: its `|g|` and its σ (voxels).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BlurSample {
    pub g: f32,
    pub sigma: f32,
}

/// A point's blur profile, not yet inverted: the survey keeps these and inverts a share
/// ([`estimate_blur_from`]), since an inversion costs microseconds and a few thousand make a
/// steady median.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BlurProfile {
    /// The point's global index, whose hash orders the profiles for [`estimate_blur_from`].
    pub index: u64,
    /// `|g|` at the point.
    pub g: f32,
    pub profile: Profile,
    /// The unit normal, physical.
    pub normal: [f64; 3],
}

impl BlurProfile {
    /// The point's blur sample ([`invert_profile`], σ in voxels of the smallest spacing).
    pub fn sample(&self, spacing: [f64; 3]) -> Option<BlurSample> {
        let d = spacing.iter().copied().fold(f64::INFINITY, f64::min);
        invert_profile(&self.profile, self.normal, spacing).map(|s| BlurSample {
            g: self.g,
            sigma: (s / d) as f32,
        })
    }
}

/// [`estimate_blur_from`] stops inverting profiles once its median uses this many.
pub const BLUR_ENOUGH: usize = 4096;
/// Profiles [`estimate_blur_from`] inverts at a time.
pub const BLUR_CHUNK: usize = 8192;

/// The blur from profiles ([`estimate_blur`]), inverting them [`BLUR_CHUNK`] at a time (on the
/// caller's rayon pool) in the order of a hash of their global indices — a uniform share,
/// the same whatever the bricks or threads — until the estimate uses [`BLUR_ENOUGH`] points
/// or all are inverted. Also returns how many were inverted.
pub fn estimate_blur_from(
    profiles: &[BlurProfile],
    materials: &[f64],
    spacing: [f64; 3],
) -> Result<(Option<BlurEstimate>, usize), EdgeError> {
    use rayon::prelude::*;
    let mut order: Vec<(u64, u64, usize)> = profiles
        .iter()
        .enumerate()
        .map(|(i, p)| (super::mix(p.index ^ ORDER_SALT), p.index, i))
        .collect();
    order.sort_unstable();
    let mut samples: Vec<BlurSample> = Vec::new();
    let (mut estimate, mut inverted) = (None, 0);
    for chunk in order.chunks(BLUR_CHUNK) {
        let got: Vec<Option<BlurSample>> = chunk
            .par_iter()
            .map(|&(_, _, i)| profiles[i].sample(spacing))
            .collect();
        inverted += chunk.len();
        samples.extend(got.into_iter().flatten());
        estimate = estimate_blur(&samples, materials, spacing)?;
        if estimate.is_some_and(|e| e.used >= BLUR_ENOUGH) {
            break;
        }
    }
    Ok((estimate, inverted))
}

/// Decorrelates the inversion order from the sampling (which keeps `mix(index) ≡ 0 mod n`).
const ORDER_SALT: u64 = 0x5851_F42D_4C95_7F2D;

/// The blur found in the data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlurEstimate {
    /// Voxels of `d`: the width of the edge profiles in the field gradients are taken on.
    pub sigma: f64,
    /// How many point estimates the final median used.
    pub used: usize,
    /// Fixed-point iterations run.
    pub iterations: usize,
}

/// The blur of the data from per-point estimates: the median σ over the points that are
/// strong under the thresholds of that σ (a fixed point, started from the largest supported
/// blur so that the first selection leaves no real edge out). `None` without any estimate.
pub fn estimate_blur(
    samples: &[BlurSample],
    materials: &[f64],
    spacing: [f64; 3],
) -> Result<Option<BlurEstimate>, EdgeError> {
    let mut sigma = MAX_SIGMA_VOXELS;
    let mut used = 0;
    let mut selected = Vec::with_capacity(samples.len());
    for it in 1..=32 {
        let (high, _) = thresholds(materials, spacing, Thresholds::Blur { sigma })?;
        selected.clear();
        selected.extend(
            samples
                .iter()
                .filter(|s| f64::from(s.g) > high)
                .map(|s| f64::from(s.sigma)),
        );
        let Some(next) = estimate_sigma(&selected) else {
            return Ok((used > 0).then_some(BlurEstimate {
                sigma,
                used,
                iterations: it,
            }));
        };
        used = selected.len();
        let done = (next - sigma).abs() <= 1e-9 * sigma;
        sigma = next;
        if done {
            return Ok(Some(BlurEstimate {
                sigma,
                used,
                iterations: it,
            }));
        }
    }
    Ok(Some(BlurEstimate {
        sigma,
        used,
        iterations: 32,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_matches_tabulated_values() {
        // Reference values of erfc (scipy.special.erfc).
        for (x, want) in [
            (0.5, 0.479_500_122_186_953_5),
            (1.0, 0.157_299_207_050_285_16),
            (2.0, 0.004_677_734_981_047_266),
            (3.0, 2.209_049_699_858_544_5e-5),
            (5.0, 1.537_459_794_428_034_7e-12),
            (10.0, 2.088_487_583_762_544_6e-45),
        ] {
            assert!((erfc(x) / want - 1.0).abs() < 1.2e-7, "erfc({x})");
            assert!(
                (erfc(-x) - (2.0 - want)).abs() < 1.2e-7 * want,
                "erfc(-{x})"
            );
        }
    }

    #[test]
    fn normal_mass_is_accurate_in_the_far_tail() {
        // P(5 < X < 6) = Q(5) − Q(6) = 2.8665e-7 − 9.8659e-10.
        let m = normal_mass(5.0, 6.0);
        assert!((m / (2.866_515_718_791_939e-7 - 9.865_876_450_377e-10) - 1.0).abs() < 1e-6);
        assert!((normal_mass(-1.0, 1.0) - 0.682_689_492_137_085_9).abs() < 1e-7);
    }

    /// Exact central-difference profile of a blurred plane at grid points, independent of
    /// the model's code path: differences of Φ at the two neighbours.
    fn plane_profile(n: [f64; 3], sigma: f64, offset: f64) -> Profile {
        let phi = |x: f64| 1.0 - 0.5 * erfc(x / std::f64::consts::SQRT_2);
        let grad = |s: f64| -> f64 {
            (0..3)
                .map(|i| {
                    let g = (phi((s + n[i]) / sigma) - phi((s - n[i]) / sigma)) / 2.0;
                    g * g
                })
                .sum::<f64>()
                .sqrt()
        };
        let k = (0..3)
            .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
            .unwrap();
        let (a, b, c) = (grad(offset - n[k]), grad(offset), grad(offset + n[k]));
        Profile {
            curvature: (b * b / (a * c)).ln(),
            offset,
            step: n[k],
        }
    }

    #[test]
    fn inversion_recovers_the_blur_of_a_plane_at_any_orientation_and_offset() {
        let raw = [
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0],
            [0.3, -0.8, 0.5],
        ];
        for n in raw {
            let l: f64 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
            let n = n.map(|x: f64| x / l.sqrt());
            for sigma in [0.5, 1.0, 1.7, 2.5] {
                for offset in [-0.4, 0.0, 0.25] {
                    let p = plane_profile(n, sigma, offset);
                    let s = invert_profile(&p, n, [1.0; 3]).unwrap();
                    assert!(
                        (s / sigma - 1.0).abs() < 1e-4,
                        "n {n:?} σ {sigma} offset {offset}: got {s}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_profile_that_is_not_a_peak_has_no_estimate_and_extremes_clamp() {
        let n = [1.0, 0.0, 0.0];
        let flat = Profile {
            curvature: -0.1,
            offset: 0.0,
            step: 1.0,
        };
        assert_eq!(invert_profile(&flat, n, [1.0; 3]), None);
        let sharp = Profile {
            curvature: 50.0,
            offset: 0.0,
            step: 1.0,
        };
        assert!((invert_profile(&sharp, n, [1.0; 3]).unwrap() - MIN_SIGMA_VOXELS).abs() < 1e-12);
        let wide = Profile {
            curvature: 1e-4,
            offset: 0.0,
            step: 1.0,
        };
        assert!((invert_profile(&wide, n, [1.0; 3]).unwrap() - MAX_SIGMA_VOXELS).abs() < 1e-12);
    }

    #[test]
    fn paper_rule_is_the_sharp_limit_and_blur_thresholds_drop_with_sigma() {
        let m = [100.0, 1000.0, 400.0];
        let (paper, low) = thresholds(&m, [0.5; 3], Thresholds::Paper).unwrap();
        assert_eq!(paper, 300.0 / (2.0 * 0.5));
        assert_eq!(low, paper / 10.0);
        // κ = 1 and σ → 0 would be the paper's rule.
        let (sharp, _) = thresholds(&m, [0.5; 3], Thresholds::Blur { sigma: 1e-3 }).unwrap();
        assert!((sharp / (KAPPA * paper) - 1.0).abs() < 1e-9);
        let mut last = sharp;
        for sigma in [0.5, 1.0, 1.5, 2.0, 2.5] {
            let (t, _) = thresholds(&m, [1.0; 3], Thresholds::Blur { sigma }).unwrap();
            assert!(t < last);
            last = t;
            // Below every axis-aligned central-difference maximum of the weakest step.
            let phi = |x: f64| 1.0 - 0.5 * erfc(x / std::f64::consts::SQRT_2);
            for off in [0.0, 0.25, 0.5] {
                let b = 300.0 * (phi((1.0 - off) / sigma) - phi((-1.0 - off) / sigma)) / 2.0;
                assert!(t <= KAPPA * b + 1e-9, "σ {sigma} offset {off}: {t} vs {b}");
            }
            let k = kappa_gaussian(sigma);
            assert!((t - k * 300.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt())).abs() < 1e-9);
        }
    }

    #[test]
    fn thresholds_refuse_bad_materials_and_blur() {
        assert!(matches!(
            thresholds(&[1.0], [1.0; 3], Thresholds::Paper),
            Err(EdgeError::Materials(_))
        ));
        assert!(matches!(
            thresholds(&[1.0, 1.0], [1.0; 3], Thresholds::Paper),
            Err(EdgeError::Materials(_))
        ));
        assert!(matches!(
            thresholds(&[1.0, f64::NAN], [1.0; 3], Thresholds::Paper),
            Err(EdgeError::Materials(_))
        ));
        assert!(matches!(
            thresholds(&[1.0, 2.0], [1.0; 3], Thresholds::Blur { sigma: -1.0 }),
            Err(EdgeError::Sigma { .. })
        ));
        assert!(matches!(
            thresholds(&[1.0, 2.0], [1.0, 0.0, 1.0], Thresholds::Paper),
            Err(EdgeError::Spacing(_))
        ));
    }

    #[test]
    fn blur_estimate_ignores_weak_outliers_by_its_fixed_point() {
        // 300 true edge points (σ = 1.5, |g| near the expected maximum of Δ = 100) and 700
        // weak noise maxima with a wrong σ whose |g| exceeds the lowest threshold only.
        let m = [0.0, 100.0];
        let (t_max_blur, _) = thresholds(
            &m,
            [1.0; 3],
            Thresholds::Blur {
                sigma: MAX_SIGMA_VOXELS,
            },
        )
        .unwrap();
        let mut samples = Vec::new();
        for i in 0..300 {
            samples.push(BlurSample {
                g: (100.0 * peak_gradient(1.5, 1.0) * (1.0 + 0.001 * i as f64)) as f32,
                sigma: 1.5 + 0.0001 * (i as f32 - 150.0),
            });
        }
        for i in 0..700 {
            samples.push(BlurSample {
                g: (t_max_blur * 1.2) as f32,
                sigma: 0.6 + 0.0001 * i as f32,
            });
        }
        let e = estimate_blur(&samples, &m, [1.0; 3]).unwrap().unwrap();
        assert!((e.sigma - 1.5).abs() < 0.01, "{e:?}");
        assert_eq!(e.used, 300);
        assert_eq!(estimate_blur(&[], &m, [1.0; 3]).unwrap(), None);
    }

    #[test]
    fn blur_from_profiles_inverts_a_hashed_share_whatever_their_order() {
        // Edge points of σ spread over 1.1–1.3 voxels (a plane at a range of offsets), |g|
        // above every threshold: each is used.
        let m = [0.0, 100.0];
        let n = [0.6, 0.0, 0.8];
        let profiles = |count: u64| -> Vec<BlurProfile> {
            (0..count)
                .map(|i| {
                    let sigma = 1.1 + 0.2 * ((i * 7919) % 1000) as f64 / 1000.0;
                    BlurProfile {
                        index: i * 37 + 5,
                        g: 1e4,
                        profile: plane_profile(n, sigma, 0.3 * ((i % 5) as f64 - 2.0) / 2.0),
                        normal: n,
                    }
                })
                .collect()
        };
        let bits = |e: Option<BlurEstimate>| e.map(|e| (e.sigma.to_bits(), e.used));

        // Fewer than BLUR_ENOUGH: all are inverted, the estimate is that of all samples.
        let few = profiles(1000);
        let samples: Vec<BlurSample> = few.iter().filter_map(|p| p.sample([1.0; 3])).collect();
        assert_eq!(samples.len(), 1000);
        let (e, inverted) = estimate_blur_from(&few, &m, [1.0; 3]).unwrap();
        assert_eq!(inverted, 1000);
        assert_eq!(
            bits(e),
            bits(estimate_blur(&samples, &m, [1.0; 3]).unwrap())
        );

        // Many: one chunk suffices; the share does not depend on the order the bricks
        // delivered the profiles in, and its median is the whole set's within its spread.
        let mut many = profiles(30_000);
        let (e, inverted) = estimate_blur_from(&many, &m, [1.0; 3]).unwrap();
        assert_eq!(inverted, BLUR_CHUNK);
        assert_eq!(e.unwrap().used, BLUR_CHUNK);
        many.reverse();
        many.rotate_left(12_345);
        let (again, _) = estimate_blur_from(&many, &m, [1.0; 3]).unwrap();
        assert_eq!(bits(again), bits(e));
        let all: Vec<BlurSample> = many.iter().filter_map(|p| p.sample([1.0; 3])).collect();
        let whole = estimate_blur(&all, &m, [1.0; 3]).unwrap().unwrap();
        assert!(
            (e.unwrap().sigma - whole.sigma).abs() < 0.005,
            "share {e:?}, whole {whole:?}"
        );
        assert!((whole.sigma - 1.2).abs() < 0.01, "{whole:?}");
        assert_eq!(estimate_blur_from(&[], &m, [1.0; 3]).unwrap(), (None, 0));
    }

    #[test]
    fn histogram_quantiles_and_noise_floor() {
        let mut h = GradientHistogram::default();
        assert_eq!(h.quantile(0.5), None);
        for i in 1..=1000 {
            let g = i as f32;
            h.add_squared(g * g);
        }
        let mut other = GradientHistogram::default();
        other.add_squared(0.0);
        h.merge(&other);
        assert_eq!(h.total(), 1001);
        let med = h.quantile(0.5).unwrap();
        assert!((med / 500.0 - 1.0).abs() < 0.025, "{med}");
        assert_eq!(h.quantile(0.0), Some(0.0));
        // T_low follows the noise, never past T_high / 2, and is unchanged without noise.
        assert!((noise_low(10.0, 10_000.0, &h) - 2.0 * med).abs() < 1e-9);
        assert_eq!(noise_low(10.0, 1000.0, &h), 500.0);
        assert_eq!(noise_low(10.0, 1000.0, &other), 10.0);
    }

    #[test]
    fn median_skips_invalid_estimates() {
        assert_eq!(estimate_sigma(&[3.0, f64::NAN, 1.0, 2.0, -1.0]), Some(2.0));
        assert_eq!(estimate_sigma(&[1.0, 2.0]), Some(1.5));
        assert_eq!(estimate_sigma(&[f64::NAN]), None);
    }

    #[test]
    fn field_and_box_conversions() {
        assert!((field_sigma(1.0, Some(1.0)) - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(field_sigma(1.5, None), 1.5);
        let eff = (1.0f64 + BOX_VARIANCE).sqrt();
        assert!((psf_without_box(eff) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn data_thresholds_trust_no_blur_below_a_voxel_keep_thin_walls_and_stay_above_noise() {
        let m = [1000.0, 12000.0];
        let quiet = {
            let mut h = GradientHistogram::default();
            (0..100).for_each(|_| h.add_squared(0.0));
            h
        };
        let (h1, l1) = thresholds(&m, [1.0; 3], Thresholds::Blur { sigma: 1.0 }).unwrap();
        let thin = 1.0 - (-0.5f64).exp();
        for sigma in [0.4, 1.0] {
            let d = data_thresholds(&m, [1.0; 3], sigma, &quiet).unwrap();
            assert!(
                (d.high - thin * h1).abs() < 1e-9 && (d.low - thin * l1).abs() < 1e-9,
                "σ {sigma}: {d:?}"
            );
            assert_eq!(d.noise_scale, 0.0);
        }
        // Noise of Maxwell scale a: the median |g| is 1.538·a, the floors 6a and 3a.
        let a = 400.0;
        let mut noisy = GradientHistogram::default();
        (0..100).for_each(|_| noisy.add_squared(((MAXWELL_MEDIAN * a) as f32).powi(2)));
        let d = data_thresholds(&m, [1.0; 3], 1.0, &noisy).unwrap();
        assert!((d.noise_scale - a).abs() < 0.05 * a, "{d:?}");
        assert!(
            (d.high - NOISE_HIGH * d.noise_scale).abs() < 1e-6 && d.high > thin * h1,
            "{d:?}"
        );
        assert!((d.low - NOISE_LOW * d.noise_scale).abs() < 1e-6, "{d:?}");
    }
}
