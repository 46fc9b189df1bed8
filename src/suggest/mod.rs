//! The materials a volume holds, suggested from its edges and its histogram (`ctmesh info`,
//! `ctmesh extract --materials auto`).
//!
//! A histogram peak shows a material that fills many voxels; a small or thin part fills too
//! few for a peak, and reconstruction artefacts make peaks of their own. The edges show
//! every material that has a surface: on both sides of a strong edge the profile levels
//! off at the values of the two materials that meet there (METHOD.md Step 2's offset-points
//! descend to exactly there), and a thin part's side stands on a ridge whose height and
//! area tell its material under the blur (`stage::offsets`, "Thin parts"). So the evidence
//! ([`Evidence`], gathered brick by brick in bounded memory by `pipeline::info` from
//! [`brick`]'s functions) is
//!
//! - the joint histogram of (value, `|g|`) over all voxels ([`brick::JointHistogram`]): its
//!   value marginal is the histogram; the voxels whose `|g|` is at the noise are a
//!   material's inside, whose spread is that material's noise where it is;
//! - the value histogram of each z slab;
//! - a hashed share of the Canny edge-points above a noise-proof threshold, each with the
//!   values (or ridges) on both its sides ([`brick::EdgeSample`]);
//! - the blur of the edge profiles (`stage::edges::sigma`).
//!
//! [`suggest`] combines them:
//!
//! 1. **Fills and clips.** A bin that holds many voxels and ten times its neighbours is one
//!    value repeated: the field of view's fill, values clipped at the type's limit. Where the
//!    data has noise (wider than two bins) such a spike is narrower than the noise of any
//!    material, so it is set aside and its voxels and edge readings left out of the rest.
//! 2. **Noise.** `a`, the Maxwell scale of `|g|` (median / 1.538) over the remaining voxels,
//!    most of which lie inside materials; `s = a·√2·d` is a voxel's noise deviation.
//! 3. **Blur and readings.** The blur σ is the median of the strong step edges' own
//!    estimates (both sides levelled off on no ridge, contrast above `6s`, no fill beside
//!    them), else the survey's. A side reads where its profile levels off: on no ridge, or
//!    on a ridge whose fitted width is at least [`RIDGE_WIDE`] blur widths (a part thick
//!    enough to level off between its faces: a small ball, a pin). Both readings of a step
//!    are moved out to the plateaus the blurred step tends to ([`plateaus`]: the sides
//!    stop where `|g|` has fallen to a share of the edge's, short of the plateau by the
//!    Gaussian tail beyond) — but a side on a ball or a rod that levels off reads the
//!    value its middle and ridge area imply ([`crate::stage::thin`]: such a part's middle stays short of
//!    its material, by 4 % for a ball 2.9 blur widths in radius). The joint histogram's
//!    value bins reach an eighth of the range beyond both ends, where these readings of
//!    parts that never reach their value lie.
//! 4. **Candidates.** Peaks of the step readings, smoothed by `s`, with at least
//!    [`MIN_READINGS`] readings; and peaks of the flat voxels' histogram (`|g| < 3a`)
//!    holding at least [`MIN_BULK_SHARE`] of the voxels. Candidates closer than
//!    [`MERGE_SPREADS`] of their spreads are one.
//! 5. **Each material's inside.** Its range reaches halfway (in units of the two spreads)
//!    to its neighbours; its inside is the voxels of that range whose `|g|` is below both
//!    `3·a_j` — `a_j` the gradient noise of the voxels at its value, its own noise, higher
//!    in metal — and `1/20` of its weakest edge's gradient maximum, so at least 2.4 blur
//!    widths from its surfaces where they are clear of the noise. The value is the inside's
//!    median, the spread its robust deviation (1.4826·MAD), where it has at least
//!    [`MIN_INSIDE`] voxels; else (a small part) the edge readings'.
//! 6. **Thin parts.** A ridge of height `P` and area `A` over a foot `b` is what a plate of
//!    contrast `Δ` and width `w = A/Δ` shows under the blur σ where
//!    `P = Δ·erf(w/(2√2σ))` (a rod's or a ball's, told by the Hessian at the middle, in
//!    [`crate::stage::thin`]). A ridge that no candidate predicts is inverted for `Δ`, from the value at
//!    its fitted middle over its foot's material (the fitted Gaussian's height overshoots
//!    a plate that levels off, by 5 % at 4 blur widths, and sinks its foot, which
//!    [`FOOT_SHARE`] allows for; the middles of rims and corners, which slope along the
//!    part, are left out); where
//!    the inversion is well conditioned — the blur measured on step edges, and `Δ` known to
//!    ±6 % for a ridge height known to 2 % and a blur to 5 % ([`WELL_CONDITIONED`]: a plate
//!    at least about [`THIN_TOLD`] blur widths thick) — the ridges that agree on `b + Δ`
//!    make a thin-only material. Thinner parts show their area more than their value (the
//!    thin limit `P → A/(σ√(2π))`; a rod or a ball needs a radius of about 2.2 or 2.6 blur
//!    widths); their material cannot be told and `info` says so, with the value it reads
//!    above, where such ridges are [`UNKNOWN_SHARE`] of all on materials' feet or where
//!    they agree on their tops above every material suggested ([`AGREE_SHARE`]: a small
//!    inclusion, whose ridges are few).
//! 7. **Artefacts set aside** (each with its reason): a candidate pinned at the type's limit
//!    or at 0 with no surface (no edge readings), and a candidate without a surface whose
//!    voxels lie in one slab of the volume (a cone-beam band).
//! 8. **Tolerances** from each material's noise where it is: `3·spread`, or as far as the
//!    2 % and 98 % quantiles of its inside where they lie further (a drift, as cupping),
//!    at most 45 % of the gap to its nearest neighbour (so no two ranges overlap) and at
//!    least 2 % of it. Values and tolerances are rounded as `-m` prints them.

pub mod brick;

use serde::Serialize;

use crate::stage::edges::sigma::MAXWELL_MEDIAN;
use crate::stage::offsets::{Ridge, Stop, erf};
use crate::stage::thin;
use crate::stats::{Histogram, fmt_num, round_num};
use crate::volume::DType;
use brick::{EdgeSample, G_BINS, JointHistogram};

/// Everything [`suggest`] reads, gathered over the bricks.
#[derive(Clone, Debug)]
pub struct Evidence {
    /// (value, `|g|`) of every voxel ([`brick::joint`]).
    pub gradient: JointHistogram,
    /// (value, flatness) of every voxel ([`brick::JointBrick::flatness`]).
    pub flatness: JointHistogram,
    /// Per z slab (`slab_height` planes each), the value counts in the histograms' bins.
    pub slabs: Vec<Vec<u64>>,
    pub slab_height: u64,
    /// The sampled edge-points, sorted by global index.
    pub edges: Vec<EdgeSample>,
    /// One edge-point in this many was sampled.
    pub edge_every: u64,
    /// The blur of the edge profiles, voxels of `d`; `None` without edges.
    pub sigma: Option<f64>,
    /// The smallest spacing.
    pub d: f64,
    pub dtype: DType,
}

/// Where a suggested value comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The median of the material's inside (voxels away from its surfaces).
    Inside,
    /// The median of the values its edges level off at (a part too small for an inside).
    Edges,
    /// The ridges of thin parts, inverted under the blur (no part reaches the value).
    Thin,
}

/// A suggested material, ready to paste as `-m NAME=VALUE+-TOL`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Suggestion {
    pub name: String,
    pub value: f64,
    pub tol: f64,
    /// Share of the volume's voxels in its range.
    pub fraction: f64,
    /// Its noise deviation where it is (the spread of its inside, or of its readings).
    pub spread: f64,
    /// Voxels of its inside.
    pub voxels: u64,
    /// Sides of sampled strong step edges that read it.
    pub edges: u64,
    /// Sampled thin-part ridges it explains.
    pub thin: u64,
    pub source: Source,
}

impl Suggestion {
    pub fn flag(&self) -> String {
        format!(
            "-m {}={}+-{}",
            self.name,
            fmt_num(self.value),
            fmt_num(self.tol)
        )
    }
}

/// What [`suggest`] set aside as no material, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SetAside {
    pub value: f64,
    pub voxels: u64,
    /// Sides of sampled edges that read it.
    pub edges: u64,
    pub reason: String,
}

/// The suggestions, what was set aside, and the figures they rest on.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Suggestions {
    pub materials: Vec<Suggestion>,
    pub set_aside: Vec<SetAside>,
    /// A voxel's noise deviation `s` over the volume (from the median `|g|`).
    pub noise: f64,
    /// The blur of the edge profiles, voxels.
    pub sigma: Option<f64>,
    /// Edge-points sampled, and one in how many.
    pub edges_sampled: u64,
    pub edge_every: u64,
    /// What else a user should know (thin parts whose material cannot be told).
    pub notes: Vec<String>,
}

impl Suggestions {
    /// The `-m` flags of every material, one line.
    pub fn flags(&self) -> String {
        self.materials
            .iter()
            .map(Suggestion::flag)
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// The suggestions as materials for a job.
    pub fn to_materials(&self) -> Vec<crate::materials::Material> {
        self.materials
            .iter()
            .map(|s| crate::materials::Material {
                name: s.name.clone(),
                value: s.value,
                tol: s.tol,
            })
            .collect()
    }
}

/// A bin is a spike (one repeated value) with at least this many times the counts of each
/// of its two neighbours on either side ...
const SPIKE_RATIO: f64 = 10.0;
/// ... and at least this share of the voxels (and [`SPIKE_MIN`] voxels).
const SPIKE_SHARE: f64 = 1e-3;
const SPIKE_MIN: u64 = 50;
/// The data has noise (and a spike is narrower than it) when `s` is at least this many bins
/// and the spikes hold less than this share of the voxels.
const NOISY_BINS: f64 = 2.0;
const NOISY_SPIKES: f64 = 0.5;
/// Step edges count when their two readings differ by this many noise deviations.
const STEP_CONTRAST: f64 = 6.0;
/// A ridge's fitted Gaussian at least this many blur widths wide is a part's plateau (a
/// plate that wide, about 6 blur widths thick, reaches its contrast to 0.3 %).
const RIDGE_WIDE: f64 = 2.0;
/// A side has levelled off when its `|g|` is down to this share of the edge's.
const LEVEL_SHARE: f32 = 0.25;
/// A levelled side's value a voxel beyond stays within this share of the step's contrast.
const LEVEL_BEYOND: f32 = 0.2;
/// A candidate from the edges needs this many readings (sampled sides).
pub const MIN_READINGS: f64 = 24.0;
/// A candidate from the histogram needs this share of the flat voxels (and [`MIN_INSIDE`]).
pub const MIN_BULK_SHARE: f64 = 0.002;
/// A material's value comes from its inside when that has this many voxels.
pub const MIN_INSIDE: f64 = 64.0;
/// In noise-free data, spreads count as at least this share of the values' span.
const NOISE_FREE_SPREAD: f64 = 0.03;
/// Candidates closer than this many of their spreads are one material.
pub const MERGE_SPREADS: f64 = 3.0;
/// Peaks lower than this share of a higher neighbour's, above the valley between, are its
/// shoulders.
const PROMINENCE: f64 = 0.6;
/// Candidates that never touch are one material when closer than this share of their
/// contrast to the others ([`merge`]).
const NEAR_SHARE: f64 = 0.3;
/// A part too small for an inside is a material when its readings spread at most this
/// many times as far as a reading's noise.
const TIGHT_READINGS: f64 = 2.0;
/// Peaks are measured within this many of their deviations.
const WINDOW_SPREADS: f64 = 4.0;
/// Two candidates are one material when the flat voxels' density between them stays above
/// this share of its value at the lower of them ([`Flat`]) ...
const VALLEY: f64 = 0.5;
/// ... which is at least this many voxels per bin; flat meaning `|g|` below this share of
/// the gradient maximum of an edge between them.
const MIN_VALLEY_DENSITY: f64 = 4.0;
const DRIFT_GRADIENT: f64 = 0.35;
/// Flat voxels: flatness below this many times the median flatness (over the volume, or
/// of the voxels at a material's value: its own noise) ...
const FLAT_NOISE: f64 = 2.0;
/// ... or below this share of the gradient maximum of the material's weakest edge, where
/// that is higher (a drift inside it, as cupping, is no edge): 2.1 blur widths from the
/// edge, whose partial volume is then 2 % of its contrast.
const FLAT_EDGE: f64 = 0.12;
/// ... but not above this share of it (1.7 blur widths from the edge, a partial volume of
/// 4.5 % of its contrast), where the noise is higher (the insides are then partly noise's).
const FLAT_CAP: f64 = 0.25;
/// The 2–98 % range of a material's inside is taken within this many spreads of its value.
const DRIFT_SPREADS: f64 = 5.0;
/// The median of a noise's flatness over its lower quartile (about).
const NOISE_Q25: f64 = 1.25;
/// `√(2π)`.
const SQRT_2PI: f64 = 2.506_628_274_631_000_7;
/// A ridge is explained by a material whose plate of the ridge's area stands at least as
/// high, less this share (and [`EXPLAIN_NOISE`] noise deviations).
const EXPLAIN_SHARE: f64 = 0.1;
const EXPLAIN_NOISE: f64 = 3.0;
/// A ridge's foot lies within this many spreads of a material's value, and this share of
/// its height (a Gaussian fitted to a part that levels off sinks its base, by 2–3 % of
/// the contrast for a plate 4 blur widths thick or a ball 2.7 in radius).
const FOOT_SPREADS: f64 = 3.0;
const FOOT_SHARE: f64 = 0.05;
/// The relative precision of a ridge's height for its inversion (the fit's) ...
const RIDGE_PRECISION: f64 = 0.02;
/// ... and of the blur.
const BLUR_PRECISION: f64 = 0.05;
/// A ridge's inversion is well conditioned when, within those precisions, its contrast is
/// known to this ratio (±6 %: a plate at least about [`THIN_TOLD`] blur widths thick).
const WELL_CONDITIONED: f64 = 1.12;
/// See [`WELL_CONDITIONED`].
const THIN_TOLD: f64 = 3.6;
/// Ridges no material explains and no inversion can place are worth a note when they are
/// this share of the ridges on materials' feet.
const UNKNOWN_SHARE: f64 = 0.1;
/// Unexplained ridges whose tops lie within this share of their height of each other (10 %
/// to 90 %) are one kind of part, worth a note however few.
const AGREE_SHARE: f64 = 0.1;
/// A thin-only material needs this many agreeing ridges.
pub const MIN_THIN: f64 = 12.0;
/// A candidate without a surface whose voxels lie in one slab by this share is a band.
const ONE_SLAB_SHARE: f64 = 0.8;
/// At most this many materials are suggested (the best supported).
pub const MAX_MATERIALS: usize = 8;
/// Tolerances: at most this share of the gap to the nearest neighbour ...
const TOL_MAX_GAP: f64 = 0.45;
/// ... and at least this share.
const TOL_MIN_GAP: f64 = 0.02;

/// A material while the suggestion is made.
#[derive(Clone, Debug)]
struct Cand {
    value: f64,
    spread: f64,
    /// Step readings near it, flat voxels near it.
    readings: f64,
    bulk: f64,
    /// Interior voxels and the inside's quantiles.
    inside: f64,
    q02: f64,
    q98: f64,
    thin: u64,
    source: Source,
    /// Share of all voxels in its range, and of those in its fullest slab.
    fraction: f64,
    one_slab: Option<(usize, f64)>,
    /// Where two parts of one material that read differently were merged: the values its
    /// readings span (their median is its value).
    span: Option<(f64, f64)>,
}

/// Bins of a density: value of bin `i`'s centre, bin of a value.
#[derive(Clone, Copy, Debug)]
struct Bins {
    lo: f64,
    width: f64,
    n: usize,
}

impl Bins {
    fn centre(&self, i: f64) -> f64 {
        self.lo + (i + 0.5) * self.width
    }
    fn of(&self, v: f64) -> usize {
        (((v - self.lo) / self.width) as i64).clamp(0, self.n as i64 - 1) as usize
    }
}

/// Gaussian smoothing of `c` by `sigma` bins (truncated at 4σ, renormalised at the ends).
fn smooth(c: &[f64], sigma: f64) -> Vec<f64> {
    let sigma = sigma.max(0.5);
    let r = (4.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let n = c.len() as i64;
    (0..n)
        .map(|i| {
            let (mut s, mut w) = (0.0, 0.0);
            for (j, kv) in (-r..=r).zip(&k) {
                let t = i + j;
                if t >= 0 && t < n {
                    s += kv * c[t as usize];
                    w += kv;
                }
            }
            s / w
        })
        .collect()
}

/// The prominent peaks of a smoothed density: local maxima that fall, toward every higher
/// peak, to a valley below [`PROMINENCE`] of their height.
fn peaks(s: &[f64]) -> Vec<usize> {
    let n = s.len();
    let all: Vec<usize> = (0..n)
        .filter(|&i| {
            let l = if i > 0 { s[i - 1] } else { f64::NEG_INFINITY };
            let r = if i + 1 < n {
                s[i + 1]
            } else {
                f64::NEG_INFINITY
            };
            s[i] > 0.0 && s[i] >= l && s[i] > r
        })
        .collect();
    all.iter()
        .copied()
        .filter(|&p| {
            all.iter().all(|&q| {
                if q == p || s[q] < s[p] || (s[q] == s[p] && q > p) {
                    return true;
                }
                let (a, b) = if q < p { (q, p) } else { (p, q) };
                let valley = s[a..=b].iter().copied().fold(f64::INFINITY, f64::min);
                valley <= PROMINENCE * s[p]
            })
        })
        .collect()
}

/// Weighted quantile (value) of the counts `c` over bins `[a, b]` (linear within a bin).
fn quantile(c: &[f64], bins: Bins, a: usize, b: usize, q: f64) -> f64 {
    let total: f64 = c[a..=b].iter().sum();
    if total <= 0.0 {
        return bins.centre((a + b) as f64 / 2.0);
    }
    let want = q * total;
    let mut seen = 0.0;
    for (i, &v) in c.iter().enumerate().take(b + 1).skip(a) {
        if v > 0.0 && seen + v >= want {
            let f = ((want - seen) / v).clamp(0.0, 1.0);
            return bins.lo + (i as f64 + f) * bins.width;
        }
        seen += v;
    }
    bins.lo + (b + 1) as f64 * bins.width
}

/// The peak of the counts `c` near `start` (the highest of their smoothing by `h` bins
/// within `reach` of it): its bin and width, `(HWHM of its wider side)/1.1774` — the
/// deviation of a Gaussian peak, and for a skewed one (a material whose value drifts) its
/// spread toward the drift; `None` if there are no counts there.
fn peak_near(c: &[f64], bins: Bins, start: f64, reach: f64, h: f64) -> Option<(usize, f64)> {
    let s = smooth(c, h);
    let (a, b) = (bins.of(start - reach), bins.of(start + reach));
    let p = (a..=b).max_by(|&x, &y| s[x].total_cmp(&s[y]).then(y.cmp(&x)))?;
    if s[p] <= 0.0 {
        return None;
    }
    let half = 0.5 * s[p];
    let left = (0..p).rev().find(|&i| s[i] < half).map_or(p, |i| p - i);
    let right = (p + 1..s.len())
        .find(|&i| s[i] < half)
        .map_or(s.len() - 1 - p, |i| i - p);
    let hwhm = left.max(right).max(1) as f64 * bins.width;
    Some((p, hwhm / 1.1774))
}

/// Median, robust deviation (1.4826·MAD) and mass of the counts within `±WINDOW_SPREADS`
/// deviations (`spread`, fixed) of a peak, the window's centre moved to the median until it
/// settles.
fn local_stats(c: &[f64], bins: Bins, start: f64, spread: f64) -> (f64, f64, f64) {
    let w = WINDOW_SPREADS * spread.max(bins.width);
    let mut m = start;
    let mut out = (m, spread, 0.0);
    for _ in 0..8 {
        let (a, b) = (bins.of(m - w), bins.of(m + w));
        let mass: f64 = c[a..=b].iter().sum();
        if mass <= 0.0 {
            break;
        }
        let med = quantile(c, bins, a, b, 0.5);
        let mut dev: Vec<(f64, f64)> = (a..=b)
            .map(|i| ((bins.centre(i as f64) - med).abs(), c[i]))
            .filter(|d| d.1 > 0.0)
            .collect();
        dev.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut seen = 0.0;
        let mut mad = 0.0;
        for (d, wt) in dev {
            seen += wt;
            if seen >= 0.5 * mass {
                mad = d;
                break;
            }
        }
        // Bins quantise the deviation: at least a third of a bin.
        out = (med, (1.4826 * mad).max(bins.width / 3.0), mass);
        let done = (med - m).abs() <= 0.5 * bins.width;
        m = med;
        if done {
            break;
        }
    }
    out
}

/// The spikes of a histogram (see the module docs, 1.).
fn spikes(h: &[u64], total: u64) -> Vec<usize> {
    let n = h.len();
    let min = SPIKE_MIN.max((SPIKE_SHARE * total as f64) as u64);
    (0..n)
        .filter(|&i| {
            let c = h[i];
            if c < min {
                return false;
            }
            let near = [i.wrapping_sub(2), i.wrapping_sub(1), i + 1, i + 2]
                .iter()
                .filter(|&&j| j < n)
                .map(|&j| h[j])
                .max()
                .unwrap_or(0);
            c as f64 >= SPIKE_RATIO * near as f64
        })
        .collect()
}

/// The share of `joint`'s voxels in value bin `b` whose `|g|` lies below `t`, as a count
/// (the bin straddling `t` counted by its geometric fraction).
fn flat_count(joint: &JointHistogram, b: usize, t: f64) -> f64 {
    let row = &joint.counts[b * G_BINS..(b + 1) * G_BINS];
    let mut sum = 0.0;
    for (k, &c) in row.iter().enumerate() {
        if c == 0 {
            continue;
        }
        let (lo, hi) = joint.g_range(k);
        if hi <= t {
            sum += c as f64;
        } else if lo < t {
            let f = if k == 0 {
                t / hi
            } else {
                (t / lo).ln() / (hi / lo).ln()
            };
            sum += c as f64 * f.clamp(0.0, 1.0);
        }
    }
    sum
}

/// The width of a ridge's fitted Gaussian (physical): `|area| / (|peak|·√(2π))`.
fn ridge_width(r: &Ridge) -> f64 {
    (r.area as f64 / (r.peak as f64 * SQRT_2PI)).abs()
}

/// The readings of one side: its value where it levelled off, if it did on a step — no
/// ridge, or one at least `wide` wide (physical), `|g|` down to [`LEVEL_SHARE`] of the
/// edge's, the value a voxel beyond and the rise above the surroundings across within
/// [`LEVEL_BEYOND`] of the step's contrast (`other`: the other side's value).
fn level(s: &brick::Side, g: f32, other: f32, wide: Option<f64>) -> Option<f64> {
    let contrast = (s.value - other).abs();
    let flat = (s.beyond - s.value).abs() <= LEVEL_BEYOND * contrast
        && s.across.abs() <= LEVEL_BEYOND * contrast;
    let plateau = s
        .ridge
        .is_none_or(|r| wide.is_some_and(|w| ridge_width(&r) >= w));
    (plateau && s.stop != Stop::Capped && s.gmag <= LEVEL_SHARE * g && s.value.is_finite() && flat)
        .then_some(s.value as f64)
}

/// The plateaus of a blurred step whose sides read `u` and `v` where its `|g|` is down to
/// `gmag[0]` and `gmag[1]` from the edge's `g`: under a Gaussian blur a side `t` blur
/// widths from the edge, where `|g|` has fallen to `exp(−t²/2)` of `g`, still lacks
/// `1 − Φ(t)` of the contrast (0.7 % where the offset-points stop at 5 % of the edge's
/// `|g|`, more on a part too small for its sides to descend that far). The noise's share
/// of `|g|²` (`3a²`, `a` its Maxwell scale) is taken off first, so sides at the noise are
/// on their plateaus. Unchanged where the sides are too close to the edge for the model
/// (`Φ(t_u) + Φ(t_v) − 1` below one half).
fn plateaus(u: f64, v: f64, gmag: [f32; 2], g: f32, a: f64) -> (f64, f64) {
    let phi = |gm: f32| {
        let signal = (gm as f64).powi(2) - 3.0 * a * a;
        if !(signal > 0.0 && (g as f64) > 0.0) {
            return 1.0;
        }
        let r = (signal.sqrt() / g as f64).clamp(1e-12, 1.0);
        let t = (-2.0 * r.ln()).sqrt();
        0.5 * (1.0 + erf(t / std::f64::consts::SQRT_2))
    };
    let (pu, pv) = (phi(gmag[0]), phi(gmag[1]));
    let reach = pu + pv - 1.0;
    if reach.is_nan() || reach < 0.5 {
        return (u, v);
    }
    let delta = (v - u) / reach;
    (u - delta * (1.0 - pu), v + delta * (1.0 - pv))
}

/// Steps 1–2 of the module docs, which the driver needs before the edges are sampled:
/// the value bins kept (spikes left out where the data has noise), the spikes set aside,
/// the gradient noise scale `a` and a voxel's noise deviation `s = a·√2·d`.
#[derive(Clone, Debug, PartialEq)]
pub struct Prepared {
    pub keep: Vec<bool>,
    pub spikes: Vec<usize>,
    pub a: f64,
    pub noise: f64,
    /// Whether the data has noise (wider than two bins, the spikes a minority).
    pub noisy: bool,
    /// The 0.1 % and 99.9 % quantiles of the kept voxels' values.
    pub span: (f64, f64),
}

pub fn prepare(joint: &JointHistogram, d: f64) -> Prepared {
    let hist = joint.marginal();
    let total = hist.total();
    let n = hist.counts.len();
    let width = hist.bin_width();
    let spike_bins = spikes(&hist.counts, total);
    let mut keep = vec![true; n];
    for &b in &spike_bins {
        keep[b] = false;
    }
    let noise_of = |keep: &[bool]| {
        let mut c = [0u64; G_BINS];
        for (b, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            for (o, v) in c
                .iter_mut()
                .zip(&joint.counts[b * G_BINS..(b + 1) * G_BINS])
            {
                *o += v;
            }
        }
        joint.g_quantile(&c, 0.5) / MAXWELL_MEDIAN
    };
    let mut a = noise_of(&keep);
    // Noisy data: the voxels that are no spike (most of them) spread wider than two bins.
    // In noise-free data every material is a spike and the rest are its surfaces.
    let in_spikes: u64 = spike_bins.iter().map(|&b| hist.counts[b]).sum();
    let noisy = a * std::f64::consts::SQRT_2 * d >= NOISY_BINS * width
        && (in_spikes as f64) < NOISY_SPIKES * total as f64;
    let mut set = Vec::new();
    if noisy && !spike_bins.is_empty() && spike_bins.len() < n {
        set = spike_bins;
    } else {
        keep.iter_mut().for_each(|k| *k = true);
        a = noise_of(&keep);
    }
    let kept: Vec<f64> = hist
        .counts
        .iter()
        .zip(&keep)
        .map(|(&c, &k)| if k { c as f64 } else { 0.0 })
        .collect();
    let bins = Bins {
        lo: hist.lo,
        width,
        n,
    };
    let span = if n > 0 {
        (
            quantile(&kept, bins, 0, n - 1, 0.001),
            quantile(&kept, bins, 0, n - 1, 0.999),
        )
    } else {
        (0.0, 0.0)
    };
    Prepared {
        keep,
        spikes: set,
        a,
        noise: a * std::f64::consts::SQRT_2 * d,
        noisy,
        span,
    }
}

/// The materials the evidence suggests (module docs).
pub fn suggest(ev: &Evidence) -> Suggestions {
    let joint = &ev.flatness;
    let mut hist = joint.marginal();
    let total = hist.total();
    let mut out = Suggestions {
        sigma: ev.sigma,
        edges_sampled: ev.edges.len() as u64,
        edge_every: ev.edge_every,
        ..Suggestions::default()
    };
    if total == 0 || hist.counts.len() < 2 {
        return out;
    }
    let bins = Bins {
        lo: hist.lo,
        width: hist.bin_width(),
        n: hist.counts.len(),
    };
    let d = ev.d;

    // 1–2. Spikes, and the noise of the rest.
    let Prepared {
        keep,
        spikes: spikes_set,
        a,
        noise: s0,
        noisy,
        span,
    } = prepare(&ev.gradient, d);
    // Noise-free data (a phantom) has no noise to tell a drift from two materials by: its
    // materials are taken to lie at least a few per cent of the values' span apart.
    let min_spread = if noisy {
        0.0
    } else {
        NOISE_FREE_SPREAD * (span.1 - span.0)
    };
    out.noise = s0;
    for &b in &spikes_set {
        hist.counts[b] = 0;
    }

    // 3. The blur: the median of the step edges' own estimates (both sides levelled off,
    // on no ridge), the fill's cut left out (the survey's where there are none).
    let contrast_min = (STEP_CONTRAST * s0).max(3.0 * bins.width);
    let near_spike = (2.0 * s0).max(2.0 * bins.width);
    // The spike a value lies within the noise of, if any.
    let fill_of = |x: f64| {
        spikes_set
            .iter()
            .copied()
            .find(|&b| (x - bins.centre(b as f64)).abs() <= near_spike)
    };
    let step_sigmas: Vec<f64> = ev
        .edges
        .iter()
        .filter_map(|e| {
            let [p, q] = &e.sides;
            match [level(p, e.g, q.value, None), level(q, e.g, p.value, None)] {
                [Some(u), Some(v)]
                    if (u - v).abs() >= contrast_min
                        && fill_of(u).is_none()
                        && fill_of(v).is_none()
                        && e.sigma.is_finite()
                        && e.sigma > 0.0 =>
                {
                    Some(e.sigma as f64)
                }
                _ => None,
            }
        })
        .collect();
    let sigma = crate::stage::edges::estimate_sigma(&step_sigmas).or(ev.sigma);
    out.sigma = sigma;

    // 3. The readings; a side on a ridge at least [`RIDGE_WIDE`] blur widths wide is
    // on a part thick enough to level off between its faces (a small ball, a pin).
    let wide = sigma.map(|s| RIDGE_WIDE * s * d);
    let mut readings = vec![0.0; bins.n];
    let mut spike_edges = vec![0u64; bins.n];
    // Per ridge: its fit's height, area and foot, the value at its fitted middle and the
    // part's shape there.
    let mut ridges: Vec<(f64, f64, f64, f64, thin::Shape)> = Vec::new();
    let mut reading_list: Vec<(f64, f64)> = Vec::new();
    let mut steps: Vec<(f64, f64)> = Vec::new();
    // A side on a ball or a rod that levels off reads its middle, which the blur keeps
    // short of the material (by 4 % on a ball 2.9 blur widths in radius): the material's
    // value is the one such a part of that middle and ridge area shows (the edge's other
    // side its surroundings), and the step's extrapolation to its plateaus leaves it.
    let lifted = |s: &brick::Side, other: f32| -> Option<f64> {
        let (r, sig) = (s.ridge?, sigma? * d);
        let p = (s.top - other) as f64;
        let same_sign = p * r.peak as f64 > 0.0;
        if s.shape == thin::Shape::Plate || !same_sign {
            return None;
        }
        thin::ridge_contrast(p.abs(), (r.area as f64).abs(), sig, s.shape)
            .map(|dl| other as f64 + p.signum() * dl)
    };
    for e in &ev.edges {
        let [p, q] = &e.sides;
        let lv = [level(p, e.g, q.value, wide), level(q, e.g, p.value, wide)];
        for s in &e.sides {
            if let Some(r) = s.ridge
                && r.peak.is_finite()
                && r.area.is_finite()
                && r.base.is_finite()
                && r.peak != 0.0
                && s.top.is_finite()
                && !wide.is_some_and(|w| ridge_width(&r) >= w)
            {
                ridges.push((
                    r.peak as f64,
                    r.area as f64,
                    r.base as f64,
                    s.top as f64,
                    s.shape,
                ));
            }
        }
        if let [Some(u), Some(v)] = lv
            && (u - v).abs() >= contrast_min
        {
            let (u, v) = plateaus(u, v, [p.gmag, q.gmag], e.g, a);
            let (u, v) = (
                lifted(p, q.value).unwrap_or(u),
                lifted(q, p.value).unwrap_or(v),
            );
            steps.push((u, v));
            for x in [u, v] {
                // A reading within the noise of a fill is the fill's (the interpolation
                // across its cut mixes a little of the material beside it in).
                match fill_of(x) {
                    Some(b) => spike_edges[b] += 1,
                    None => readings[bins.of(x)] += 1.0,
                }
            }
            for (x, sd) in [(u, p), (v, q)] {
                if fill_of(x).is_none() {
                    reading_list.push((x, (sd.beyond - sd.value).abs() as f64));
                }
            }
        }
    }
    let h = (s0 / bins.width).max(1.0);

    // 4. The flat voxels: their flatness within a factor of the median (the noise's).
    let flatness_of = |lo: usize, hi: usize| {
        let mut c = [0u64; G_BINS];
        for b in (lo..=hi).filter(|&b| keep[b]) {
            for (o, v) in c
                .iter_mut()
                .zip(&joint.counts[b * G_BINS..(b + 1) * G_BINS])
            {
                *o += v;
            }
        }
        joint.g_quantile(&c, 0.5)
    };
    let t_flat = (FLAT_NOISE * flatness_of(0, bins.n - 1)).max(joint.g_min);
    let flat_at = |t: f64| -> Vec<f64> {
        (0..bins.n)
            .map(|b| {
                if keep[b] {
                    flat_count(joint, b, t)
                } else {
                    0.0
                }
            })
            .collect()
    };
    let flat = flat_at(t_flat);
    let flat_total: f64 = flat.iter().sum();

    // 4. Candidates from both.
    let mut cands: Vec<Cand> = Vec::new();
    let new_cand = |value: f64, spread: f64| Cand {
        value,
        spread,
        readings: 0.0,
        bulk: 0.0,
        inside: 0.0,
        q02: value,
        q98: value,
        thin: 0,
        source: Source::Inside,
        fraction: 0.0,
        one_slab: None,
        span: None,
    };
    let e_smooth = smooth(&readings, h);
    let width_at = |s: &[f64], p: usize| -> f64 {
        let half = 0.5 * s[p];
        let left = (0..p).rev().find(|&i| s[i] < half).map_or(p, |i| p - i);
        let right = (p + 1..s.len())
            .find(|&i| s[i] < half)
            .map_or(s.len() - 1 - p, |i| i - p);
        (left.max(right).max(1) as f64 * bins.width / 1.1774).max(s0)
    };
    for p in peaks(&e_smooth) {
        let (m, s, mass) = local_stats(
            &readings,
            bins,
            bins.centre(p as f64),
            width_at(&e_smooth, p),
        );
        if mass >= MIN_READINGS {
            let mut c = new_cand(m, s);
            c.readings = mass;
            cands.push(c);
        }
    }
    let f_smooth = smooth(&flat, h);
    for p in peaks(&f_smooth) {
        let (m, s, mass) = local_stats(&flat, bins, bins.centre(p as f64), width_at(&f_smooth, p));
        if mass >= MIN_INSIDE && mass >= MIN_BULK_SHARE * flat_total {
            let mut c = new_cand(m, s);
            c.bulk = mass;
            cands.push(c);
        }
    }
    cands.sort_by(|x, y| x.value.total_cmp(&y.value));
    merge(&mut cands, None, &steps, min_spread);

    // 5. Each material's inside; candidates with no valley between them in the flat voxels
    // (the threshold as loose as the weakest edge allows) are one material.
    let flat_voxels = Flat {
        joint,
        keep: &keep,
        bins,
        t_flat,
        sigma_phys: sigma.unwrap_or(1.0) * d,
        h,
    };
    for _ in 0..3 {
        inside(&mut cands, &flat_voxels, &readings, &reading_list);
        cands.sort_by(|x, y| x.value.total_cmp(&y.value));
        // Neither an inside nor a surface: no material (a thin part's top, a junction).
        cands.retain(|c| c.readings >= MIN_READINGS || c.inside >= MIN_INSIDE);
        merge(&mut cands, Some(&flat_voxels), &steps, min_spread);
    }

    // 6. Thin parts: a ridge on a material's flat (its foot) is explained by a material on
    // its side that could raise it — a plate of that material and the ridge's area stands
    // at least as high (a rod, a ball or a part beside another stands lower); the others
    // are parts of a brighter material than any candidate, found where their inversion
    // is well conditioned.
    let mut implied_list: Vec<(f64, f64)> = Vec::new();
    let mut unknown = 0u64;
    let mut unknown_peak: Vec<f64> = Vec::new();
    // The blur of a thin part's profile is no step's: where no step edge measured it (the
    // survey's estimate, on thin parts only, is theirs and biased), no ridge is inverted.
    let blur_of_steps = step_sigmas.len() as f64 >= MIN_READINGS;
    if let Some(sig) = sigma.map(|s| s * d) {
        for &(peak, area, base, top, shape) in &ridges {
            let sign = peak.signum();
            let (p, ar) = (peak.abs(), area.abs());
            let Some(k) = nearest(&cands, base) else {
                break;
            };
            let foot = &cands[k];
            if area * peak <= 0.0
                || !keep[bins.of(base)]
                || (base - foot.value).abs()
                    > FOOT_SPREADS * foot.spread.max(s0) + FOOT_SHARE * peak.abs()
            {
                continue;
            }
            let noise = foot.spread.max(s0);
            let explained = cands
                .iter()
                .enumerate()
                .filter(|(_, c)| (c.value - base) * sign > 0.0)
                .filter(|(_, c)| {
                    // The material as far as it reads on the ridge's side (its drift).
                    let reach = if sign > 0.0 {
                        c.q98.max(c.value)
                    } else {
                        c.q02.min(c.value)
                    };
                    let dl = (reach - base).abs();
                    let pj = dl * erf(ar / (2.0 * std::f64::consts::SQRT_2 * sig * dl));
                    p <= (1.0 + EXPLAIN_SHARE) * pj + EXPLAIN_NOISE * noise
                })
                .min_by(|x, y| {
                    (x.1.value - base)
                        .abs()
                        .total_cmp(&(y.1.value - base).abs())
                })
                .map(|(j, _)| j);
            if let Some(j) = explained {
                cands[j].thin += 1;
                continue;
            }
            if sign < 0.0 {
                // A dark band darker than every material: a streak more often than a gap.
                continue;
            }
            // The plate's own height over its foot's material: the value on its top, where
            // the fit's height is not (a Gaussian fitted to a plate thick enough to tell
            // overshoots its flat top, by 5 % at 4 blur widths, and sinks its base).
            let p = top - foot.value;
            // A lower ridge, or a sharper blur, for a plate of the same area: a lower contrast.
            let lo = thin::ridge_contrast(
                p * (1.0 - RIDGE_PRECISION),
                ar,
                sig * (1.0 - BLUR_PRECISION),
                shape,
            );
            let hi = thin::ridge_contrast(
                p * (1.0 + RIDGE_PRECISION),
                ar,
                sig * (1.0 + BLUR_PRECISION),
                shape,
            );
            match (thin::ridge_contrast(p, ar, sig, shape), lo, hi) {
                (Some(dl), Some(l), Some(u)) if blur_of_steps && u / l <= WELL_CONDITIONED => {
                    let v = foot.value + dl;
                    implied_list.push((v, noise));
                }
                _ => {
                    unknown += 1;
                    unknown_peak.push(base + p);
                }
            }
        }
    }
    let mut thin_made = false;
    // The values implied lie above every voxel's where the plates fall short of them: the
    // value bins go on as far (to at most four times the histogram's span).
    let tbins = Bins {
        n: implied_list
            .iter()
            .map(|&(v, _)| ((v - bins.lo) / bins.width).ceil())
            .fold(bins.n as f64, f64::max)
            .min(4.0 * bins.n as f64) as usize,
        ..bins
    };
    implied_list.retain(|&(v, _)| v < tbins.lo + tbins.n as f64 * tbins.width);
    let mut implied = vec![0.0; tbins.n];
    for &(v, _) in &implied_list {
        implied[tbins.of(v)] += 1.0;
    }
    if implied_list.len() as f64 >= MIN_THIN {
        let smoothed = smooth(&implied, h.max(0.01 * (bins.n as f64)));
        // Beyond every candidate's reach (its drift and noise): else it is that one's.
        let top = cands
            .iter()
            .map(|c| c.q98.max(c.value) + MERGE_SPREADS * c.spread)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut made: Vec<f64> = Vec::new();
        for p in peaks(&smoothed) {
            let v0 = tbins.centre(p as f64);
            let (m, s, mass) = local_stats(&implied, tbins, v0, (0.05 * v0.abs()).max(s0));
            if mass >= MIN_THIN
                && m > top
                && made.iter().all(|&v| (v - m).abs() > MERGE_SPREADS * s)
            {
                made.push(m);
                let noise = implied_list
                    .iter()
                    .min_by(|x, y| (x.0 - m).abs().total_cmp(&(y.0 - m).abs()))
                    .map_or(s0, |x| x.1);
                let mut c = new_cand(m, noise.max(s));
                c.thin = mass as u64;
                c.source = Source::Thin;
                cands.push(c);
                thin_made = true;
            }
        }
        cands.sort_by(|x, y| x.value.total_cmp(&y.value));
    }
    let explained: u64 = cands.iter().map(|c| c.thin).sum();
    unknown_peak.sort_by(f64::total_cmp);
    // Ridges that agree on their tops, above every material suggested, are one kind of
    // part (a small inclusion too small to tell), however few beside the rest.
    let agree = unknown_peak.len() as f64 >= MIN_THIN && {
        let q = |f: f64| unknown_peak[((unknown_peak.len() - 1) as f64 * f) as usize];
        let foot = cands.first().map_or(0.0, |c| c.value);
        let brightest = cands
            .iter()
            .map(|c| c.value)
            .fold(f64::NEG_INFINITY, f64::max);
        q(0.1) > brightest && q(0.9) - q(0.1) <= AGREE_SHARE * (q(0.5) - foot).abs()
    };
    if unknown as f64 >= MIN_THIN
        && !thin_made
        && (agree || unknown as f64 >= UNKNOWN_SHARE * (explained + unknown) as f64)
    {
        let top = unknown_peak[unknown_peak.len() * 9 / 10];
        let why = if blur_of_steps {
            format!(
                "under the blur ({:.2} voxels) a plate thinner than about {THIN_TOLD} blur widths, a rod or a ball under about 2.2 or 2.6 in radius, shows its area more than its value",
                sigma.unwrap_or(0.0)
            )
        } else {
            "no step edge measures the blur their inversion needs".to_string()
        };
        out.notes.push(format!(
            "{unknown} sampled ridges of small or thin parts are no material suggested ({why}); their material reads above {} (add it with -m if it is one)",
            fmt_num(top)
        ));
    }

    // The ranges and slabs of every candidate, for the fractions and the band test.
    ranges(
        &mut cands,
        &hist,
        total as f64,
        &ev.slabs,
        bins,
        &spikes_set,
    );

    // 7. Artefacts.
    for &b in &spikes_set {
        let v = bins.centre(b as f64);
        let edges = spike_edges[b];
        let surface = if edges > 0 {
            format!(", beside {edges} sampled edges")
        } else {
            String::new()
        };
        out.set_aside.push(SetAside {
            value: v,
            voxels: joint.counts[b * G_BINS..(b + 1) * G_BINS].iter().sum(),
            edges,
            reason: format!(
                "one repeated value (in {}..{}), narrower than the noise ({}){surface}: a fill or clipped value, no material",
                fmt_num(bins.lo + b as f64 * bins.width),
                fmt_num(bins.lo + (b + 1) as f64 * bins.width),
                fmt_num(s0)
            ),
        });
    }
    let limits = ev.dtype.limits();
    let mut kept: Vec<Cand> = Vec::new();
    for c in cands {
        let surface = c.readings >= MIN_READINGS || c.thin as f64 >= MIN_THIN;
        let pin = (c.spread + bins.width).max(2.0 * bins.width);
        let pinned_at = [Some(0.0), limits.map(|l| l.0), limits.map(|l| l.1)]
            .into_iter()
            .flatten()
            .find(|&l| (c.value - l).abs() <= pin);
        let voxels = (c.fraction * total as f64).round() as u64;
        if let Some(l) = pinned_at
            && !surface
        {
            out.set_aside.push(SetAside {
                value: c.value,
                voxels,
                edges: c.readings as u64,
                reason: format!("pinned at {} with no surface around it", fmt_num(l)),
            });
            continue;
        }
        if let Some((slab, share)) = c.one_slab
            && !surface
            && ev.slabs.len() >= 3
        {
            let z0 = slab as u64 * ev.slab_height;
            out.set_aside.push(SetAside {
                value: c.value,
                voxels,
                edges: c.readings as u64,
                reason: format!(
                    "no surface, and {:.0} % of its voxels in one slab (z {}..{}): a band, such as a cone-beam artefact's",
                    100.0 * share,
                    z0,
                    z0 + ev.slab_height
                ),
            });
            continue;
        }
        if c.readings < MIN_READINGS && c.inside < MIN_INSIDE && c.source != Source::Thin {
            continue;
        }
        kept.push(c);
    }
    // The best supported, if too many.
    if kept.len() > MAX_MATERIALS {
        let tr: f64 = kept.iter().map(|c| c.readings).sum::<f64>().max(1.0);
        let score = |c: &Cand| c.readings / tr + c.fraction + c.thin as f64 / tr;
        kept.sort_by(|x, y| score(y).total_cmp(&score(x)));
        kept.truncate(MAX_MATERIALS);
        kept.sort_by(|x, y| x.value.total_cmp(&y.value));
    }

    // 8. Tolerances and names.
    let values: Vec<f64> = kept.iter().map(|c| c.value).collect();
    out.materials = kept
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let gap = values
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != k)
                .map(|(_, v)| (v - c.value).abs())
                .fold(f64::INFINITY, f64::min);
            let mut tol = (3.0 * c.spread).max(c.value - c.q02).max(c.q98 - c.value);
            if c.source == Source::Thin {
                tol = tol.max(0.1 * gap);
            }
            if gap.is_finite() {
                tol = tol.min(TOL_MAX_GAP * gap).max(TOL_MIN_GAP * gap);
            }
            // As printed: the flags repeat the run exactly.
            let tol = round_num(tol.max(bins.width).max(f64::MIN_POSITIVE));
            Suggestion {
                name: if k == 0 {
                    "air".to_string()
                } else {
                    format!("material{k}")
                },
                value: round_num(c.value),
                tol,
                fraction: c.fraction,
                spread: c.spread,
                voxels: c.inside.round() as u64,
                edges: c.readings.round() as u64,
                thin: c.thin,
                source: c.source,
            }
        })
        .collect();
    out
}

/// The candidate whose range holds `v` (nearest in units of spread).
fn nearest(cands: &[Cand], v: f64) -> Option<usize> {
    (0..cands.len()).min_by(|&x, &y| {
        let d = |c: &Cand| (v - c.value).abs() / c.spread.max(f64::MIN_POSITIVE);
        d(&cands[x]).total_cmp(&d(&cands[y]))
    })
}

/// The flat voxels (inside materials): where [`inside`] finds each material's inside, and
/// how [`merge`] tells one material from two (the flat voxels' density between them).
struct Flat<'a> {
    joint: &'a JointHistogram,
    keep: &'a [bool],
    bins: Bins,
    /// The flatness threshold of the volume's noise.
    t_flat: f64,
    /// The blur, physical.
    sigma_phys: f64,
    /// Smoothing, bins.
    h: f64,
}

impl Flat<'_> {
    /// Whether values `a < b` are one material whose value drifts: its flat voxels fill the
    /// middle of `[a, b]` (everywhere at least [`VALLEY`] of their density at the lower
    /// end, itself at least [`MIN_VALLEY_DENSITY`]), flat meaning below [`DRIFT_GRADIENT`]
    /// of the gradient maximum an edge between `a` and `b` would have. Across an edge the
    /// values in the middle lie within a blur width of it, where `|g|` is above that, so
    /// two materials always show a valley; a drift (cupping) is wider than any edge.
    fn none_between(&self, a: f64, b: f64) -> bool {
        let bins = self.bins;
        let t = (DRIFT_GRADIENT * (b - a) / (self.sigma_phys * SQRT_2PI)).max(self.t_flat);
        let r = (4.0 * self.h).ceil() as usize;
        let (i, j) = (bins.of(a), bins.of(b));
        let (lo, hi) = (i.saturating_sub(r), (j + r).min(bins.n - 1));
        let f: Vec<f64> = (lo..=hi)
            .map(|k| {
                if self.keep[k] {
                    flat_count(self.joint, k, t)
                } else {
                    0.0
                }
            })
            .collect();
        let f = smooth(&f, self.h);
        let (i, j) = (i - lo, j - lo);
        let ends = f[i].min(f[j]);
        let band = (j - i) / 5;
        let valley = f[i + band..=j - band]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        ends >= MIN_VALLEY_DENSITY && valley >= VALLEY * ends
    }
}

/// Merges neighbours that are one material: closer than [`MERGE_SPREADS`] of the smaller
/// spread; or with no valley between them in the flat voxels ([`Flat`]: one material
/// whose value drifts, as cupping makes it, reads differently at its surfaces and inside);
/// or, once the insides are known, never touching (fewer than [`MIN_READINGS`] step edges
/// between them), closer than [`NEAR_SHARE`] of their contrast to the others, and one of
/// them without an inside or without a surface of its own (parts of one material that read
/// differently: a ball and a pin of steel in aluminium, a part's surface that beam
/// hardening reads higher than its inside; two such materials that never touch are taken
/// for one); or, once the insides are known, one without an inside whose value lies within
/// the 2–98 % range of the other's inside, widened by its spread (steps within that
/// material, as a ripple or a streak makes, are no part of their own: it keeps its value).
/// Else the better supported keeps its value, or for parts the readings' median over both;
/// the supports add up.
fn merge(cands: &mut Vec<Cand>, valleys: Option<&Flat>, steps: &[(f64, f64)], min_spread: f64) {
    let score = |c: &Cand| c.readings.max(1.0).ln() + (c.bulk + c.inside).max(1.0).ln();
    let window = |c: &Cand| {
        let (lo, hi) = c.span.unwrap_or((c.value, c.value));
        (
            lo - WINDOW_SPREADS * c.spread,
            hi + WINDOW_SPREADS * c.spread,
        )
    };
    let mut k = 0;
    while k + 1 < cands.len() {
        let (a, b) = (&cands[k], &cands[k + 1]);
        let close =
            (b.value - a.value).abs() < MERGE_SPREADS * a.spread.min(b.spread).max(min_spread);
        // Beyond each other's noise: parts of one material, its value over both.
        let apart = (b.value - a.value).abs() >= MERGE_SPREADS * a.spread.min(b.spread);
        let drift = !close && valleys.is_some_and(|v| v.none_between(a.value, b.value));
        let weak = |c: &Cand| c.inside < MIN_INSIDE || c.readings < MIN_READINGS;
        // Within the range another's inside takes: steps inside that material (a ripple,
        // a streak), no part of its own.
        let covers = |w: &Cand, m: &Cand| {
            w.inside < MIN_INSIDE
                && m.inside >= MIN_INSIDE
                && w.value >= m.q02 - m.spread
                && w.value <= m.q98 + m.spread
        };
        let covered = !close && valleys.is_some() && (covers(a, b) || covers(b, a));
        let parts = !close && !drift && !covered && valleys.is_some() && (weak(a) || weak(b)) && {
            let outer = [
                k.checked_sub(1).map(|j| a.value - cands[j].value),
                cands.get(k + 2).map(|c| c.value - b.value),
            ]
            .into_iter()
            .flatten()
            .fold(f64::INFINITY, f64::min);
            let (wa, wb) = (window(a), window(b));
            let inside = |x: f64, w: (f64, f64)| x >= w.0 && x <= w.1;
            let touching = steps
                .iter()
                .filter(|&&(u, v)| {
                    (inside(u, wa) && inside(v, wb)) || (inside(v, wa) && inside(u, wb))
                })
                .count() as f64;
            outer.is_finite() && b.value - a.value <= NEAR_SHARE * outer && touching < MIN_READINGS
        };
        if close || drift || covered || parts {
            let (keep, other) = if covered {
                if covers(a, b) { (k + 1, k) } else { (k, k + 1) }
            } else if score(a) >= score(b) {
                (k, k + 1)
            } else {
                (k + 1, k)
            };
            let o = cands[other].clone();
            let c = &mut cands[keep];
            if parts || (close && apart) {
                let (wa, wb) = (
                    c.span.unwrap_or((c.value, c.value)),
                    o.span.unwrap_or((o.value, o.value)),
                );
                c.span = Some((wa.0.min(wb.0), wa.1.max(wb.1)));
            }
            c.readings += o.readings;
            c.bulk += o.bulk;
            c.spread = c.spread.max(o.spread);
            c.thin += o.thin;
            cands.remove(other);
        } else {
            k += 1;
        }
    }
}

/// The split between two neighbouring candidates: where their distances in units of their
/// spreads are equal.
fn split(a: &Cand, b: &Cand) -> f64 {
    let (sa, sb) = (
        a.spread.max(f64::MIN_POSITIVE),
        b.spread.max(f64::MIN_POSITIVE),
    );
    (a.value * sb + b.value * sa) / (sa + sb)
}

/// Step 5 of the module docs: each candidate's inside, value and spread.
fn inside(cands: &mut [Cand], flat: &Flat, readings: &[f64], reading_list: &[(f64, f64)]) {
    let Flat {
        joint,
        keep,
        bins,
        t_flat,
        sigma_phys,
        h,
    } = *flat;
    let n = cands.len();
    let snapshot: Vec<Cand> = cands.to_vec();
    for (k, c) in cands.iter_mut().enumerate() {
        let lo = if k > 0 {
            split(&snapshot[k - 1], &snapshot[k])
        } else {
            f64::NEG_INFINITY
        };
        let hi = if k + 1 < n {
            split(&snapshot[k], &snapshot[k + 1])
        } else {
            f64::INFINITY
        };
        let gap = [k.checked_sub(1), (k + 1 < n).then_some(k + 1)]
            .into_iter()
            .flatten()
            .map(|j| (snapshot[j].value - c.value).abs())
            .fold(f64::INFINITY, f64::min);
        let (b_lo, b_hi) = (
            bins.of(lo.max(bins.lo)),
            bins.of(hi.min(bins.lo + bins.n as f64 * bins.width)),
        );
        // Its own gradient noise: the voxels at its value.
        let w = (2.0 * c.spread).min(0.25 * gap);
        let (v_lo, v_hi) = (
            bins.of((c.value - w).max(lo)),
            bins.of((c.value + w).min(hi)),
        );
        let mut g = [0u64; G_BINS];
        for b in (v_lo..=v_hi).filter(|&b| keep[b]) {
            for (o, v) in g
                .iter_mut()
                .zip(&joint.counts[b * G_BINS..(b + 1) * G_BINS])
            {
                *o += v;
            }
        }
        // The lower quartile: the voxels at its value that lie inside it are the flattest
        // (those on its edges are not); ×1.25 is a noise's median. Not beyond a share of
        // its weakest edge's gradient maximum, whose partial volume would shift it.
        let mut t = (FLAT_NOISE * NOISE_Q25 * joint.g_quantile(&g, 0.25)).max(t_flat);
        if gap.is_finite() {
            let edge = gap / (sigma_phys * SQRT_2PI);
            t = t
                .min(FLAT_CAP * edge)
                .max(FLAT_EDGE * edge)
                .max(t_flat.min(FLAT_CAP * edge));
        }
        let t = t.max(joint.g_min);
        let counts: Vec<f64> = (0..bins.n)
            .map(|b| {
                if b >= b_lo && b <= b_hi && keep[b] {
                    flat_count(joint, b, t)
                } else {
                    0.0
                }
            })
            .collect();
        // The inside is the voxels of its peak (within the window of its spread): flat
        // voxels elsewhere in its range are another's tail.
        let peak = peak_near(&counts, bins, c.value, 2.0 * c.spread, h)
            .map(|(p, width)| local_stats(&counts, bins, bins.centre(p as f64), width));
        c.inside = peak.map_or(0.0, |p| p.2);
        if let Some((m, s, mass)) = peak
            && mass >= MIN_INSIDE
        {
            // The quantiles within its drift's reach (beyond, the tails are edges').
            let (w_lo, w_hi) = (
                bins.of((m - DRIFT_SPREADS * s).max(lo)).max(b_lo),
                bins.of((m + DRIFT_SPREADS * s).min(hi)).min(b_hi),
            );
            c.q02 = quantile(&counts, bins, w_lo, w_hi, 0.02);
            c.q98 = quantile(&counts, bins, w_lo, w_hi, 0.98);
            c.value = m;
            c.spread = s;
            c.source = Source::Inside;
        } else if c.source != Source::Thin {
            let (r_lo, r_hi) = (bins.of(lo.max(bins.lo)), b_hi);
            let r: f64 = readings[r_lo..=r_hi].iter().sum();
            if r >= MIN_READINGS
                && let Some((p, width)) = peak_near(readings, bins, c.value, 2.0 * c.spread, h)
            {
                let (m, s, mass) = match c.span {
                    // Parts of one material: the median over all of them.
                    Some((a, b)) => {
                        let (wa, wb) = (
                            bins.of(a - WINDOW_SPREADS * c.spread),
                            bins.of(b + WINDOW_SPREADS * c.spread),
                        );
                        let m = quantile(readings, bins, wa, wb, 0.5);
                        (
                            m,
                            c.spread.max(0.5 * (b - a)),
                            readings[wa..=wb].iter().sum(),
                        )
                    }
                    None => local_stats(readings, bins, bins.centre(p as f64), width),
                };
                // A part's plateau spreads as its noise, which the readings' own steps
                // to the value a voxel beyond show; readings that spread far wider are
                // thin parts' tops or junctions of different values, no material.
                let w = WINDOW_SPREADS * s;
                let mut dev: Vec<f64> = reading_list
                    .iter()
                    .filter(|r| (r.0 - m).abs() <= w)
                    .map(|r| r.1)
                    .collect();
                dev.sort_by(f64::total_cmp);
                let local = dev
                    .get(dev.len() / 2)
                    .map_or(0.0, |d| 1.4826 * d / std::f64::consts::SQRT_2);
                if s <= TIGHT_READINGS * local.max(bins.width) {
                    c.value = m;
                    c.spread = s;
                    c.readings = c.readings.max(mass);
                    c.q02 = quantile(readings, bins, r_lo, r_hi, 0.02).max(m - 3.0 * s);
                    c.q98 = quantile(readings, bins, r_lo, r_hi, 0.98).min(m + 3.0 * s);
                    c.source = Source::Edges;
                } else {
                    c.readings = 0.0;
                    c.bulk = 0.0;
                }
            }
        }
    }
}

/// Each candidate's share of the voxels in its range, and its fullest slab's share.
fn ranges(
    cands: &mut [Cand],
    hist: &Histogram,
    total: f64,
    slabs: &[Vec<u64>],
    bins: Bins,
    spikes: &[usize],
) {
    let n = cands.len();
    let snapshot: Vec<Cand> = cands.to_vec();
    for (k, c) in cands.iter_mut().enumerate() {
        let lo = if k > 0 {
            bins.of(split(&snapshot[k - 1], &snapshot[k])) + 1
        } else {
            0
        };
        let hi = if k + 1 < n {
            bins.of(split(&snapshot[k], &snapshot[k + 1]))
        } else {
            bins.n - 1
        };
        if lo > hi {
            continue;
        }
        let in_range = |counts: &[u64]| -> f64 {
            (lo..=hi)
                .filter(|b| !spikes.contains(b))
                .map(|b| counts[b] as f64)
                .sum()
        };
        let mine = in_range(&hist.counts);
        c.fraction = if total > 0.0 { mine / total } else { 0.0 };
        if mine > 0.0 {
            c.one_slab = slabs
                .iter()
                .enumerate()
                .map(|(s, counts)| (s, in_range(counts) / mine))
                .filter(|x| x.1 >= ONE_SLAB_SHARE)
                .max_by(|x, y| x.1.total_cmp(&y.1));
        }
    }
}
