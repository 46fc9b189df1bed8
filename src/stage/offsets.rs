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
//! **Thin parts.** A plate thinner than the blur never reaches its material's value: the
//! descent ends on the ridge of the blurred profile, whose height is only
//! `P = Δ·erf(w/(2√2σ))` for a plate of width `w` and contrast `Δ`. Blur preserves area, so
//! along the normal `A = ∫(I − I_out) = Δ·w`. Where the profile beyond the offset point falls
//! back toward the value on the edge's other side (a ridge or a valley, not a step to a third
//! material), the offset point carries this evidence as a [`Ridge`] `(P, A, I_out)`: a
//! material `j` of contrast `Δ_j = m_j − I_out` explains it if `|Δ_j| ≥ |P|` and its predicted
//! ridge `Δ_j·erf((A/Δ_j)/(2√2σ))` matches `P` (the data term in [`super::energy`] scores
//! this). For plates much thinner than σ only `A` is measurable, so materials brighter than
//! the ridge are told apart only weakly — which is the physics, not the method.
//!
//! Fields between grid points are trilinear interpolations of grid values (METHOD.md
//! notation): `I`, `g` (central differences, physical units) and `∇|g|` (central differences
//! of the grid `|g|`).

use crate::grid::Extent;

/// Steps of the descent at most (each `d/2`): four voxels of travel.
pub const DEFAULT_MAX_STEPS: u32 = 8;
/// The descent stops where `|g|` is down to this fraction of the edge's `|g(p)|`.
pub const STOP_FRACTION: f64 = 0.05;
/// How far along the normal (in units of σ, plus a voxel) the thin-part profile is read.
const THIN_REACH_SIGMAS: f64 = 3.0;
/// Stencil radius of a trilinear sample of `∇|g|`: the cell (1) plus `|g|`'s central
/// difference (1) plus `g`'s central difference (1).
const STENCIL: f64 = 3.0;
/// The ridge's area is integrated until the excess falls below this fraction of its peak.
const TAIL: f64 = 0.01;

#[derive(Clone, Debug)]
pub struct OffsetParams {
    pub spacing: [f64; 3],
    pub max_steps: u32,
    /// `T_low` of the hysteresis (gradient units): below it the descent stops.
    pub t_low: f64,
    /// Width of the blur (PSF ⊕ voxel), physical units, for the thin-part correction;
    /// `None` disables it.
    pub sigma: Option<f64>,
}

impl OffsetParams {
    pub fn d(&self) -> f64 {
        self.spacing.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    fn thin_reach(&self) -> f64 {
        self.sigma
            .map_or(0.0, |s| THIN_REACH_SIGMAS * 2.0 * s + 2.0 * self.d())
    }

    /// The halo a brick needs so every sample of every offset point of its core's
    /// edge-points lies inside its sample extent: the edge-point's sub-voxel offset from its
    /// voxel (≤ 1.5 voxels), the offset and the descent (`d/2` each step), or the thin-part
    /// profile, whichever reaches further, plus the stencil.
    pub fn halo(&self) -> [u64; 3] {
        let d = self.d();
        let travel = (0.5 + 0.5 * self.max_steps as f64) * d;
        let reach = travel.max(self.thin_reach());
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
    /// Evidence of a thin part on this side, where the profile is a ridge or a valley.
    pub ridge: Option<Ridge>,
    pub steps: u8,
    pub stop: Stop,
}

/// A ridge (or valley) of the profile along the normal: signed peak excess `peak` and area
/// `area` (physical length × CT value) over the value `out` on the edge's other side.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ridge {
    pub peak: f32,
    pub area: f32,
    pub out: f32,
}

impl Ridge {
    /// The ridge height a part of contrast `delta` (same sign as `peak`) and the observed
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

/// Trilinear fields over a brick's samples.
pub struct Fields<'a> {
    ext: Extent,
    stride: [usize; 3],
    values: &'a [f32],
    gmag: Vec<f32>,
    inv2s: [f32; 3],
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
            stride,
            values,
            gmag,
            inv2s,
        }
    }

    /// Cell and weights of a trilinear sample at `x` (voxel units).
    #[inline]
    fn cell(&self, x: [f64; 3]) -> (usize, [f32; 3]) {
        let l: [f64; 3] = std::array::from_fn(|a| x[a] - self.ext.min[a] as f64);
        let i: [usize; 3] = std::array::from_fn(|a| l[a].floor().max(0.0) as usize);
        let t: [f32; 3] = std::array::from_fn(|a| (l[a] - i[a] as f64) as f32);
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
        steps: steps as u8,
        stop,
    }
}

/// The ridge evidence of `near` (the offset point on side `side`) over `out`, the value on
/// the other side; `None` where the profile is a step rather than a ridge or valley.
fn ridge(
    f: &Fields,
    e: &EdgeInput,
    side: f64,
    near: f32,
    out: f32,
    prm: &OffsetParams,
) -> Option<Ridge> {
    prm.sigma?;
    let peak = (near - out) as f64;
    if peak == 0.0 {
        return None;
    }
    let sgn = peak.signum();
    let reach = prm.thin_reach();
    let h = 0.25 * prm.d();
    let at = |t: f64| -> f64 {
        let x: [f64; 3] =
            std::array::from_fn(|a| e.pos[a] + side * t * e.normal[a] / prm.spacing[a]);
        sgn * (f.value(x) as f64 - out as f64)
    };
    // Along this side: the largest excess, until the profile falls back near `out`.
    let (mut best, mut area, mut returned, mut t) = (0.0f64, 0.0f64, false, 0.0f64);
    while t <= reach {
        let v = at(t);
        best = best.max(v);
        if t > 0.0 && v < TAIL * best {
            returned = true;
            break;
        }
        area += v.max(0.0) * h;
        t += h;
    }
    if !returned || best < 0.5 * sgn * peak {
        return None;
    }
    // Back across the edge, the rise from the other side.
    let mut t = h;
    while t <= reach {
        let v = at(-t);
        if v < TAIL * best {
            break;
        }
        area += v.max(0.0) * h;
        t += h;
    }
    Some(Ridge {
        peak: (sgn * best) as f32,
        area: (sgn * area) as f32,
        out,
    })
}

/// Both offset-points (`+n` side first) of every edge-point. `values` is laid out over
/// `ext`, which must cover `core.pad_by(params.halo())` for edge-points in `core`.
pub fn offsets(
    values: &[f32],
    ext: &Extent,
    edges: &[EdgeInput],
    params: &OffsetParams,
) -> Vec<[OffsetPoint; 2]> {
    let f = Fields::new(values, ext, params.spacing);
    edges
        .iter()
        .map(|e| {
            let mut plus = descend(&f, e, 1.0, params);
            let mut minus = descend(&f, e, -1.0, params);
            let (p0, m0) = (plus.value, minus.value);
            plus.ridge = ridge(&f, e, 1.0, p0, m0, params);
            minus.ridge = ridge(&f, e, -1.0, m0, p0, params);
            [plus, minus]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phi(x: f64) -> f64 {
        0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2))
    }

    /// A volume over `ext` from a function of x only.
    fn volume(ext: &Extent, f: impl Fn(f64) -> f64) -> Vec<f32> {
        ext.points().map(|p| f(p[0] as f64) as f32).collect()
    }

    fn params(sigma: Option<f64>) -> OffsetParams {
        OffsetParams {
            spacing: [1.0; 3],
            max_steps: DEFAULT_MAX_STEPS,
            t_low: 10.0,
            sigma,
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
    fn offset_points_of_a_blurred_step_descend_into_the_flat_materials() {
        let ext = Extent::new([-12, -6, -6], [28, 6, 6]);
        let sigma = 1.2;
        let v = volume(&ext, |x| 1000.0 + 11000.0 * phi((x - 8.3) / sigma));
        let e = EdgeInput {
            pos: [8.3, 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
            gmag: (11000.0 / (sigma * (2.0 * std::f64::consts::PI).sqrt())) as f32,
        };
        let r = offsets(&v, &ext, &[e], &params(Some(sigma)));
        let [plus, minus] = r[0];
        assert!(
            plus.pos[0] > 8.3 + 2.0 && minus.pos[0] < 8.3 - 2.0,
            "{plus:?} {minus:?}"
        );
        assert!((plus.value - 12000.0).abs() < 600.0, "{plus:?}");
        assert!((minus.value - 1000.0).abs() < 600.0, "{minus:?}");
        assert_eq!(plus.stop, Stop::Flat);
        assert_eq!(minus.stop, Stop::Flat);
        // A step is not a thin part.
        assert_eq!(plus.ridge, None);
        assert_eq!(minus.ridge, None);
    }

    #[test]
    fn a_thin_plate_under_heavy_blur_leaves_ridge_evidence_that_fits_its_material() {
        let ext = Extent::new([-14, -6, -6], [30, 6, 6]);
        let sigma = 1.6;
        for width in [0.8, 1.2, 2.0] {
            let (a, b) = (8.0, 8.0 + width);
            // A box of width `width` blurred by a Gaussian: Φ((x−a)/σ) − Φ((x−b)/σ).
            let v = volume(&ext, |x| {
                1000.0 + 29000.0 * (phi((x - a) / sigma) - phi((x - b) / sigma))
            });
            // The edge-point sits at the profile's steepest point, left of the ridge.
            let slope = |x: f64| {
                phi((x - a) / sigma) - phi((x - b) / sigma) - phi((x - 0.01 - a) / sigma)
                    + phi((x - 0.01 - b) / sigma)
            };
            let px = (0..4000)
                .map(|k| a + width / 2.0 - k as f64 * 0.001)
                .max_by(|x, y| slope(*x).total_cmp(&slope(*y)))
                .unwrap();
            let e = EdgeInput {
                pos: [px, 0.0, 0.0],
                normal: [1.0, 0.0, 0.0],
                gmag: 5000.0,
            };
            let [plus, minus] = offsets(&v, &ext, &[e], &params(Some(sigma)))[0];
            assert!(plus.value < 0.7 * 30000.0, "the raw ridge is low: {plus:?}");
            let r = plus.ridge.expect("a ridge");
            assert!(
                (r.area as f64 - 29000.0 * width).abs() < 0.03 * 29000.0 * width,
                "width {width}: {r:?}"
            );
            let steel = r.predicted_peak(29000.0, sigma).unwrap();
            assert!(
                (steel - r.peak as f64).abs() < 0.03 * r.peak as f64,
                "width {width}: steel predicts {steel}, {r:?}"
            );
            assert!(r.predicted_peak(-500.0, sigma).is_none());
            assert_eq!(minus.ridge, None, "the air side is a flat, not a thin part");
        }
    }
}
