//! METHOD.md Step 2, "Energy": the data term `D_j(q)` and the smoothness term `S(q1, q2)`
//! of the multilabel graph-cut, `E = Σ_k D_{l_k}(q_k) + λ Σ_{(k1,k2)} S(q_k1, q_k2)·[l_k1 ≠ l_k2]`.
//!
//! Two data terms:
//! - [`DataTerm::Paper`], as published: `D_j(q) = min(|g(q)|, T_g)` where
//!   `I(q) ∈ [m_j − ε_j, m_j + ε_j]`, else `T_g`.
//! - [`DataTerm::Robust`] (default), for what the published term cannot stand
//!   (METHOD.md, "What the published method does"):
//!   - *drift* (cupping, beam hardening, cone-beam): instead of a hard range, a robust
//!     distance `ρ(t) = t²/(1 + t²)` with `t = |I(q) − m_j|/ε_j`, so a material read 17 %
//!     low is still far closer to its own value than to its neighbours', and the costs
//!     stay bounded by `T_g` like the paper's;
//!   - *thin parts*: where the offset-point stands on the ridge (or valley) of a thin part
//!     ([`super::offsets::Ridge`]: height `P`, area `A` over the foot `b`), its raw value says
//!     little; the material is read from the ridge instead (below);
//!   - *confidence*: a point that could not descend out of the edge (`|g(q)|` still high)
//!     is less sure of its reading, so its costs are pulled toward the uniform `T_g` by
//!     `min(|g(q)|/T_g, 1)`, as the paper's `min(|g|, T_g)` does for in-range points.
//!
//! **A thin part's material.** The foot `b` lies in some material `k` (the nearest by
//! `|b − m_k|/ε_k`); the part is of another material `j` on the ridge's side of it
//! (`(m_j − m_k)·P > 0`). A plate of `j` has contrast `Δ_j = m_j − b`, so its width is
//! `w_j = A/Δ_j` and, under the blur σ, its ridge `P_j = Δ_j·erf(w_j/(2√2σ))`. With
//! `t_j = (P − P_j)/s_j`, `s_j² = (δ·P)² + (½ε_j·∂P_j/∂Δ_j)²` — the relative precision `δ`
//! of a predicted ridge (mostly that of σ, see [`DataBlur`]) and the material's own
//! tolerance, read as two deviations — the negative log-likelihood of `j` is
//! `χ_j = t_j² + 2·ln max(|Δ_j|, |P|)`. The logarithm is the Jacobian `dw/dA = 1/Δ_j` of a
//! uniform prior on the part's width: where the ridge cannot tell two materials apart (plates
//! much thinner than σ show only their area, `P → A/(σ√(2π))` whatever `Δ`), it favours the
//! one that needs the wider part. The score of `j` is `ρ` of its excess over the best
//! material `*`, `χ_j − χ_* + t_*²` (so the best keeps its own misfit `t_*²`), and 1 for a
//! material that cannot make the ridge — except the foot's own material `k`, the
//! hypothesis that there is no part and the ridge is the foot's noise or an artefact (a
//! metal streak's dark band): its score is the raw reading's, `ρ(P/ε_k)`, so a ridge that
//! no part explains better than that (a valley three blurs wide, which a gap of its area
//! would show narrower and deeper) stays the material around it. On a cone-beam scan of
//! steel in plastic, spurious interface area 32 % → 19 % (ISO50 21 %); on thin fins beside
//! gaps, components 13 → 8 where there is 1 (ISO50 2), label accuracy 80 → 89 % (ISO50 87 %).
//! A ridge no material can make (a valley between two thin plates, whose foot is no
//! material) is no evidence: the raw value is read.
//!
//! `S(q1, q2) = max(T_g − |I(q1) − I(q2)|/|q1 − q2|, 0)`, with `T_g` the paper's
//! `min|Δm|/(2d)` (METHOD.md: "`T_g` in the energy can stay").

use crate::materials::Material;
use crate::stage::offsets::{OffsetPoint, Ridge, erf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataTerm {
    /// Ohtake & Suzuki's range test.
    Paper,
    /// Drift-tolerant, thin-part aware (default).
    Robust,
}

/// The blur the thin-part score reads ridges with.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DataBlur {
    /// Width of the blur (physical units).
    pub sigma: f64,
    /// Relative precision `δ` of a ridge height predicted under `sigma`.
    pub precision: f64,
    /// How many profile estimates [`data_blur`] drew on (0: `sigma` was given).
    pub votes: usize,
}

/// `δ` is at least this: Catmull-Rom flattens a peak by up to 1 %, a ridge's feet cut up to
/// 1 % of its area, and a blur estimate is good to about 1 %.
pub const PRECISION_FLOOR: f64 = 0.025;
/// Half-width (in `ln σ`) of the window whose votes are densest.
const MODE_HALF_WIDTH: f64 = 0.025;
/// Half-width (in `ln σ`) of the window about the densest one whose median and spread are
/// the blur and its precision.
const SPREAD_HALF_WIDTH: f64 = 0.10;
/// A ridge within this share of `Δ_j` of its plateau says nothing of σ.
const VOTE_MAX_FILL: f64 = 0.98;

impl DataBlur {
    /// A blur the user gave: taken as it is.
    pub fn given(sigma: f64) -> DataBlur {
        DataBlur {
            sigma,
            precision: PRECISION_FLOOR,
            votes: 0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct EnergyParams {
    pub data_term: DataTerm,
    /// `T_g = min|Δm|/(2d)`.
    pub t_g: f64,
    pub lambda: f64,
    /// The blur for the thin-part score; `None` ignores ridges.
    pub blur: Option<DataBlur>,
    pub spacing: [f64; 3],
}

#[inline]
fn rho(t: f64) -> f64 {
    let t2 = t * t;
    t2 / (1.0 + t2)
}

/// `erf⁻¹(y)` for `y ∈ (0, 1)`: Newton from a closed-form start (to `1e-12`).
fn erfinv(y: f64) -> f64 {
    let l = (1.0 - y * y).ln();
    let a = 0.147;
    let b = 2.0 / (std::f64::consts::PI * a) + 0.5 * l;
    let mut x = ((b * b - l / a).sqrt() - b).sqrt();
    for _ in 0..4 {
        let e = erf(x) - y;
        x -= e / (std::f64::consts::FRAC_2_SQRT_PI * (-x * x).exp());
    }
    x
}

/// The material the foot `b` of a ridge lies in.
fn foot_material(b: f64, materials: &[Material]) -> usize {
    (0..materials.len())
        .min_by(|&x, &y| {
            let d = |m: &Material| (b - m.value).abs() / m.tol;
            d(&materials[x]).total_cmp(&d(&materials[y]))
        })
        .unwrap_or(0)
}

/// Whether material `j` can make the ridge `r` over the foot material `k`; its contrast.
fn contrast(r: &Ridge, j: usize, k: usize, materials: &[Material]) -> Option<f64> {
    let p = r.peak as f64;
    let dl = materials[j].value - r.base as f64;
    (j != k && (materials[j].value - materials[k].value) * p > 0.0 && dl * p > 0.0).then_some(dl)
}

/// `(t_j², χ_j)` of material `j` of contrast `dl` for the ridge `r` (module docs).
fn fit(r: &Ridge, dl: f64, m: &Material, blur: &DataBlur) -> (f64, f64) {
    let (p, a) = (r.peak as f64, r.area as f64);
    let x = a / (2.0 * std::f64::consts::SQRT_2 * blur.sigma * dl);
    let ex = erf(x);
    let pj = dl * ex;
    let dpj = ex - x * std::f64::consts::FRAC_2_SQRT_PI * (-x * x).exp();
    let s = (blur.precision * p).hypot(0.5 * m.tol * dpj).max(1e-12);
    let t2 = ((p - pj) / s).powi(2);
    (t2, t2 + 2.0 * dl.abs().max(p.abs()).ln())
}

/// The thin-part scores of a ridge, `None` where no material can make it.
struct ThinFit {
    foot: usize,
    /// `χ_* − t_*²` of the best material.
    offset: f64,
}

impl ThinFit {
    fn new(r: &Ridge, materials: &[Material], blur: &DataBlur) -> Option<ThinFit> {
        let foot = foot_material(r.base as f64, materials);
        let mut best: Option<(f64, f64)> = None;
        for (j, m) in materials.iter().enumerate() {
            if let Some(dl) = contrast(r, j, foot, materials) {
                let (t2, chi) = fit(r, dl, m, blur);
                if best.is_none_or(|(c, _)| chi < c) {
                    best = Some((chi, t2));
                }
            }
        }
        best.map(|(chi, t2)| ThinFit {
            foot,
            offset: chi - t2,
        })
    }

    fn score(&self, r: &Ridge, j: usize, materials: &[Material], blur: &DataBlur) -> f64 {
        match contrast(r, j, self.foot, materials) {
            Some(dl) => {
                let c2 = (fit(r, dl, &materials[j], blur).1 - self.offset).max(0.0);
                c2 / (1.0 + c2)
            }
            None if j == self.foot => rho(r.peak as f64 / materials[j].tol),
            None => 1.0,
        }
    }
}

/// `D_j(q)` for every material, appended to `out`.
pub fn data_costs(q: &OffsetPoint, materials: &[Material], p: &EnergyParams, out: &mut Vec<f32>) {
    let tg = p.t_g;
    let v = q.value as f64;
    match p.data_term {
        DataTerm::Paper => {
            let inside = (q.gmag as f64).min(tg);
            out.extend(
                materials
                    .iter()
                    .map(|m| if m.contains(v) { inside } else { tg } as f32),
            );
        }
        DataTerm::Robust => {
            let unsure = (q.gmag as f64 / tg).min(1.0);
            let thin = match (&q.ridge, &p.blur) {
                (Some(r), Some(b)) => ThinFit::new(r, materials, b).map(|t| (r, b, t)),
                _ => None,
            };
            out.extend(materials.iter().enumerate().map(|(j, m)| {
                let score = match &thin {
                    Some((r, b, t)) => t.score(r, j, materials, b),
                    None => rho((v - m.value).abs() / m.tol),
                };
                (tg * (unsure + (1.0 - unsure) * score)) as f32
            }));
        }
    }
}

/// The blur estimates of the profiles of `offsets` (`ln σ`), appended to `out`: a step's
/// own ([`OffsetPoint::step_sigma`]) and, for a ridge, the σ under which each material
/// that can make it would (`P = Δ_j·erf(A/(2√2σΔ_j))`, solved for σ).
pub fn votes(offsets: &[[OffsetPoint; 2]], materials: &[Material], out: &mut Vec<f64>) {
    for pair in offsets {
        if let Some(s) = pair[0].step_sigma {
            out.push((s as f64).ln());
        }
        for r in pair.iter().filter_map(|q| q.ridge.as_ref()) {
            let foot = foot_material(r.base as f64, materials);
            for j in 0..materials.len() {
                let Some(dl) = contrast(r, j, foot, materials) else {
                    continue;
                };
                let fill = r.peak as f64 / dl;
                if fill < VOTE_MAX_FILL {
                    let s = r.area as f64 / (2.0 * std::f64::consts::SQRT_2 * dl * erfinv(fill));
                    if s.is_finite() && s > 0.0 {
                        out.push(s.ln());
                    }
                }
            }
        }
    }
}

/// The blur of the data as its profiles tell it, for the thin-part score: `prior` (physical,
/// Step 1's estimate) is only the fallback.
///
/// Step 1 measures σ from the curvature of `|g|` at edge-voxels, which thin walls narrow
/// (the two faces of a plate thinner than σ make a profile like a Gaussian's derivative,
/// half as wide in curvature): on a scene of thin walls it reads ~25 % low. Here every step
/// votes its own σ, and every ridge the σ each material able to make it implies; a ridge
/// cannot tell σ from its width alone, but its true material's vote agrees with every other
/// profile's and the others scatter. The blur is the median of the votes within ±10 % of
/// the densest ±2.5 % of them, and `δ` their spread there (1.4826 × the median absolute
/// deviation), at least [`PRECISION_FLOOR`].
pub fn data_blur(offsets: &[[OffsetPoint; 2]], materials: &[Material], prior: f64) -> DataBlur {
    let mut v = Vec::with_capacity(offsets.len() * 2);
    votes(offsets, materials, &mut v);
    data_blur_of_votes(v, prior)
}

/// [`data_blur`] from the [`votes`] of the offset-points, gathered in any order.
pub fn data_blur_of_votes(mut v: Vec<f64>, prior: f64) -> DataBlur {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return DataBlur {
            votes: 0,
            ..DataBlur::given(prior)
        };
    }
    // The densest window of width 2·MODE_HALF_WIDTH.
    let (mut best, mut at, mut hi) = (0, 0, 0);
    for lo in 0..v.len() {
        while hi < v.len() && v[hi] <= v[lo] + 2.0 * MODE_HALF_WIDTH {
            hi += 1;
        }
        if hi - lo > best {
            (best, at) = (hi - lo, lo);
        }
    }
    let centre = median(&v[at..at + best]);
    let lo = v.partition_point(|&x| x < centre - SPREAD_HALF_WIDTH);
    let hi = v.partition_point(|&x| x <= centre + SPREAD_HALF_WIDTH);
    let near = &v[lo..hi];
    let m = median(near);
    let mut dev: Vec<f64> = near.iter().map(|x| (x - m).abs()).collect();
    dev.sort_by(f64::total_cmp);
    DataBlur {
        sigma: m.exp(),
        precision: (1.4826 * median(&dev)).max(PRECISION_FLOOR),
        votes: near.len(),
    }
}

/// Median of sorted, non-empty `v`.
fn median(v: &[f64]) -> f64 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `λ·S(q1, q2)`.
pub fn smoothness(a: &OffsetPoint, b: &OffsetPoint, p: &EnergyParams) -> f32 {
    let dist = (0..3)
        .map(|k| ((a.pos[k] - b.pos[k]) * p.spacing[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let dv = (a.value as f64 - b.value as f64).abs();
    let s = if dist < 1e-12 {
        if dv == 0.0 { p.t_g } else { 0.0 }
    } else {
        (p.t_g - dv / dist).max(0.0)
    };
    (p.lambda * s) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::offsets::Stop;

    fn mats() -> Vec<Material> {
        vec![
            Material {
                name: "air".into(),
                value: 1000.0,
                tol: 3667.0,
            },
            Material {
                name: "al".into(),
                value: 12000.0,
                tol: 3667.0,
            },
            Material {
                name: "steel".into(),
                value: 30000.0,
                tol: 6000.0,
            },
        ]
    }

    fn point(value: f32, gmag: f32, ridge: Option<Ridge>) -> OffsetPoint {
        OffsetPoint {
            pos: [0.0; 3],
            value,
            gmag,
            ridge,
            step_sigma: None,
            steps: 2,
            stop: Stop::Flat,
        }
    }

    const SIGMA: f64 = 1.6;

    fn params(term: DataTerm) -> EnergyParams {
        EnergyParams {
            data_term: term,
            t_g: 5500.0,
            lambda: 1.0,
            blur: Some(DataBlur::given(SIGMA)),
            spacing: [1.0; 3],
        }
    }

    fn argmin(c: &[f32]) -> usize {
        (0..c.len()).min_by(|&a, &b| c[a].total_cmp(&c[b])).unwrap()
    }

    /// The ridge of a plate of width `w` and contrast `delta` over `base`, blurred by σ.
    fn plate(delta: f64, w: f64, base: f64, sigma: f64) -> Ridge {
        Ridge {
            peak: (delta * erf(w / (2.0 * std::f64::consts::SQRT_2 * sigma))) as f32,
            area: (delta * w) as f32,
            base: base as f32,
        }
    }

    fn costs(q: &OffsetPoint, term: DataTerm) -> Vec<f32> {
        let mut c = Vec::new();
        data_costs(q, &mats(), &params(term), &mut c);
        c
    }

    #[test]
    fn erfinv_inverts_erf() {
        for y in [1e-4, 0.1, 0.5, 0.9, 0.97] {
            assert!((erf(erfinv(y)) - y).abs() < 1e-9, "{y}");
        }
    }

    #[test]
    fn the_paper_term_is_the_range_test() {
        let mut m = mats();
        m[1].tol = 1500.0;
        let p = params(DataTerm::Paper);
        let mut c = Vec::new();
        data_costs(&point(12500.0, 100.0, None), &m, &p, &mut c);
        assert_eq!(c, vec![5500.0, 100.0, 5500.0]);
        c.clear();
        data_costs(&point(9960.0, 100.0, None), &m, &p, &mut c);
        assert_eq!(
            c,
            vec![5500.0; 3],
            "17 % low aluminium has no evidence under the paper's term"
        );
        // A thin part's ridge plays no part in the paper's term.
        c.clear();
        let r = plate(29000.0, 1.0, 1000.0, SIGMA);
        data_costs(&point(8000.0, 100.0, Some(r)), &m, &p, &mut c);
        assert_eq!(c, vec![5500.0; 3]);
    }

    #[test]
    fn the_robust_term_tolerates_drift() {
        for (v, want) in [(9960.0, 1), (25000.0, 2), (1900.0, 0), (12000.0, 1)] {
            let c = costs(&point(v, 50.0, None), DataTerm::Robust);
            assert_eq!(argmin(&c), want, "{v}: {c:?}");
            assert!(c.iter().all(|&x| x > 0.0 && x <= 5500.0));
        }
    }

    #[test]
    fn a_point_that_could_not_leave_the_edge_has_flat_costs() {
        let c = costs(&point(12000.0, 1e6, None), DataTerm::Robust);
        assert!(c.iter().all(|&x| (x - 5500.0).abs() < 1e-3), "{c:?}");
    }

    #[test]
    fn thin_plates_get_their_material_from_the_ridge_also_when_drifted() {
        // Air 1000, aluminium 12000, steel 30000; σ = 1.6. Plates of aluminium and steel
        // whose raw ridge reads below aluminium's value, at their nominal contrast and 17 %
        // low (cupping, beam hardening).
        for (material, w) in [(1, 0.8), (1, 1.2), (1, 2.0), (1, 3.5), (2, 1.0), (2, 1.5)] {
            for drift in [1.0, 0.83] {
                let delta = drift * (mats()[material].value - 1000.0);
                let r = plate(delta, w, 1000.0, SIGMA);
                let raw = 1000.0 + r.peak;
                let c = costs(&point(raw, 50.0, Some(r)), DataTerm::Robust);
                assert_eq!(argmin(&c), material, "{material} {w} ×{drift}: {r:?} {c:?}");
                assert!(c.iter().all(|&x| x > 0.0 && x <= 5500.0));
                if w <= 2.0 {
                    let raw_only = costs(&point(raw, 50.0, None), DataTerm::Robust);
                    assert_ne!(
                        argmin(&raw_only),
                        material,
                        "the raw value {raw} alone fails"
                    );
                }
            }
        }
    }

    #[test]
    fn a_thin_gap_is_read_as_the_lighter_material() {
        // A 1.5-voxel air gap in aluminium: a valley below the aluminium around it.
        let r = plate(-11000.0, 1.5, 12000.0, SIGMA);
        let c = costs(&point(12000.0 + r.peak, 50.0, Some(r)), DataTerm::Robust);
        assert_eq!(argmin(&c), 0, "{r:?} {c:?}");
    }

    #[test]
    fn a_valley_too_wide_for_a_thin_gap_is_the_material_around_it() {
        // A dark band in aluminium three blurs wide and a quarter of the contrast deep (a
        // metal streak): no air gap makes it — a gap of its area would show a narrower,
        // deeper valley — so it stays aluminium; a gap's own valley, as deep, is air.
        let (p, tau) = (-0.25 * 11000.0, 3.0 * SIGMA);
        let band = Ridge {
            peak: p as f32,
            area: (p * tau * (2.0 * std::f64::consts::PI).sqrt()) as f32,
            base: 12000.0,
        };
        let c = costs(
            &point(12000.0 + band.peak, 50.0, Some(band)),
            DataTerm::Robust,
        );
        assert_eq!(argmin(&c), 1, "{band:?} {c:?}");
        let w = 2.0 * SIGMA * std::f64::consts::SQRT_2 * erfinv(0.25);
        let gap = plate(-11000.0, w, 12000.0, SIGMA);
        assert!((gap.peak - band.peak).abs() < 1.0);
        let c = costs(
            &point(12000.0 + gap.peak, 50.0, Some(gap)),
            DataTerm::Robust,
        );
        assert_eq!(argmin(&c), 0, "{gap:?} {c:?}");
    }

    #[test]
    fn a_ridge_no_material_can_make_falls_back_to_the_value() {
        // The air between two thin plates is a valley whose foot (a plate's low ridge) lies
        // nearest air: nothing darker than air can make it.
        let r = Ridge {
            peak: -2000.0,
            area: -15000.0,
            base: 3100.0,
        };
        let with = costs(&point(1100.0, 50.0, Some(r)), DataTerm::Robust);
        let without = costs(&point(1100.0, 50.0, None), DataTerm::Robust);
        assert_eq!(with, without);
        assert_eq!(argmin(&with), 0);
    }

    #[test]
    fn the_blur_is_the_one_every_profile_agrees_on() {
        // Thin plates only (Step 1 reads such scenes ~25 % low): 0.8–2 voxel aluminium and
        // 1-voxel steel, and a few steps, all under σ = 1.63.
        let sigma = 1.63;
        let mut offsets = Vec::new();
        let mut k = 0u32;
        for (material, w) in [(1, 0.8), (1, 1.2), (1, 2.0), (2, 1.0), (1, 1.0)] {
            for i in 0..50 {
                // ±1 % scatter of the measured area.
                k = k.wrapping_mul(1_103_515_245).wrapping_add(12345);
                let jitter = 1.0 + 0.02 * ((k >> 16) as f64 / 65536.0 - 0.5);
                let mut r = plate(mats()[material].value - 1000.0, w, 1000.0, sigma);
                r.area *= jitter as f32;
                let q = point(1000.0 + r.peak, 10.0, Some(r));
                let air = point(1000.0, 10.0, None);
                offsets.push(if i % 2 == 0 { [q, air] } else { [air, q] });
            }
        }
        let mut step = [point(12000.0, 1.0, None), point(1000.0, 1.0, None)];
        for s in [1.62, 1.64, 1.63] {
            step[0].step_sigma = Some(s);
            offsets.push(step);
        }
        let b = data_blur(&offsets, &mats(), 1.23);
        assert!((b.sigma / sigma - 1.0).abs() < 0.01, "{b:?}");
        assert!(
            b.precision >= PRECISION_FLOOR && b.precision < 0.05,
            "{b:?}"
        );
        assert!(b.votes >= 250, "{b:?}");
        // Without any profile the prior stays.
        let none = data_blur(&[[point(1000.0, 1.0, None); 2]], &mats(), 1.23);
        assert_eq!(none.sigma, 1.23);
        assert_eq!(none.votes, 0);
    }

    #[test]
    fn smoothness_follows_the_formula() {
        let mut a = point(1000.0, 0.0, None);
        let mut b = point(3000.0, 0.0, None);
        a.pos = [0.0, 0.0, 0.0];
        b.pos = [0.0, 1.0, 0.0];
        let p = params(DataTerm::Robust);
        assert_eq!(smoothness(&a, &b, &p), 3500.0);
        b.value = 10000.0;
        assert_eq!(smoothness(&a, &b, &p), 0.0);
    }
}
