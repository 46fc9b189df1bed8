//! The blurred thin part (METHOD.md, "What the published method does": a part thinner than
//! the blur never reaches its material's value): what a plate, a rod or a ball shows across
//! its middle under a Gaussian blur, for the offsets stage, which places such parts' faces
//! ([`super::offsets::thin_shift`]), and for the suggestions, which read their materials
//! ([`crate::suggest`], step 6).
//!
//! A part of contrast `Δ` over its surroundings, blurred by a Gaussian of width σ, shows
//! across its middle a ridge whose height over the foot is `P = Δ·h(r)` and whose area (the
//! integral of the profile over its foot, along the line through the middle) is
//! `A = Δ·σ·a(r)`, `r` the part's size in blur widths. Three shapes, told apart by how many
//! directions the part curves in at its middle ([`Shape::of_hessian`]):
//! - a **plate** of width `w = rσ`: `h = erf(r/(2√2))`, `a = r`;
//! - a **rod** of radius `R = rσ` (the line across its axis): `h = 1 − e^{−r²/2}`,
//!   `a = E[2√(r² − y²)]` over `y ~ N(0, 1)`;
//! - a **ball** of radius `R = rσ`: `h = erf(r/√2) − √(2/π)·r·e^{−r²/2}`,
//!   `a = E[2√(r² − ρ²)]` over the 2D normal's radius `ρ`.
//!
//! (`a` is the line integral of the blurred part through its middle: the part's chord
//! lengths, projected along the line, blurred across it.) All three share the thin limit
//! `P → A/(σ√(2π))`: a part far thinner than the blur shows its area, not its value.

use std::sync::OnceLock;

use crate::stage::offsets::erf;

/// The shape of a thin part, by the directions it curves in at its middle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Shape {
    Plate,
    Rod,
    Ball,
}

/// Another eigenvalue of the Hessian at the middle, of the principal one's sign, counts as
/// a direction the part curves in where it is at least this share of the principal one.
const CURVES_SHARE: f64 = 0.5;

impl Shape {
    /// From the eigenvalues of the Hessian at the part's middle: one large one a plate, two
    /// a rod, three a ball.
    pub fn of_hessian(eigen: [f64; 3]) -> Shape {
        let main = eigen
            .iter()
            .copied()
            .max_by(|x, y| x.abs().total_cmp(&y.abs()))
            .unwrap_or(0.0);
        let curved = eigen
            .iter()
            .filter(|&&l| l * main > 0.0 && l.abs() >= CURVES_SHARE * main.abs())
            .count();
        match curved {
            3 => Shape::Ball,
            2 => Shape::Rod,
            _ => Shape::Plate,
        }
    }

    /// `h(r)`, the middle's height as a share of the contrast.
    pub fn height(self, r: f64) -> f64 {
        let r = r.max(0.0);
        match self {
            Shape::Plate => erf(r / (2.0 * std::f64::consts::SQRT_2)),
            Shape::Rod => 1.0 - (-0.5 * r * r).exp(),
            Shape::Ball => {
                erf(r / std::f64::consts::SQRT_2)
                    - (2.0 / std::f64::consts::PI).sqrt() * r * (-0.5 * r * r).exp()
            }
        }
    }

    /// `a(r)`, the area across the middle in units of `Δ·σ`.
    pub fn area(self, r: f64) -> f64 {
        let r = r.max(0.0);
        match self {
            Shape::Plate => r,
            // y = r·sin θ: 2r²·∫ cos²θ·φ(r sin θ) dθ over (−π/2, π/2).
            Shape::Rod => {
                let phi = |y: f64| (-0.5 * y * y).exp() / (2.0 * std::f64::consts::PI).sqrt();
                2.0 * r
                    * r
                    * midpoint(
                        -std::f64::consts::FRAC_PI_2,
                        std::f64::consts::FRAC_PI_2,
                        |t| t.cos().powi(2) * phi(r * t.sin()),
                    )
            }
            // ρ = r·sin θ: 2r³·∫ cos²θ·sin θ·e^{−r² sin²θ/2} dθ over (0, π/2).
            Shape::Ball => {
                2.0 * r.powi(3)
                    * midpoint(0.0, std::f64::consts::FRAC_PI_2, |t| {
                        let s = t.sin();
                        t.cos().powi(2) * s * (-0.5 * r * r * s * s).exp()
                    })
            }
        }
    }

    /// The size `r` whose area is `x` (`a⁻¹`, from a table; `None` beyond it, where the
    /// part levels off, or for `x ≤ 0`).
    pub fn size_at_area(self, x: f64) -> Option<f64> {
        match locate(&tables()[self as usize].area, x) {
            At::Inside(i, f) => {
                let r0 = i as f64 * R_STEP;
                Some(r0 + f * ((i + 1) as f64 * R_STEP - r0))
            }
            At::None | At::Beyond => None,
        }
    }

    /// `h` at the size whose area is `x` (`a⁻¹`, from a table; beyond it the part levels
    /// off, `h = 1` to 1e-15).
    fn height_at_area(self, x: f64) -> f64 {
        let t = &tables()[self as usize];
        match locate(&t.area, x) {
            At::None => 0.0,
            // Below the first step the thin limit holds: h/a = 1/√(2π).
            At::Inside(0, _) => x / (2.0 * std::f64::consts::PI).sqrt(),
            At::Inside(i, f) => t.height[i - 1] + f * (t.height[i] - t.height[i - 1]),
            At::Beyond => 1.0,
        }
    }
}

/// Where a value falls in a table of `r = (i + 1)·R_STEP`.
enum At {
    /// No size: NaN or `x ≤ 0`.
    None,
    /// Between entries `i − 1` and `i` (`r = 0, a = 0` before entry 0), at the fraction `f`.
    Inside(usize, f64),
    Beyond,
}

fn locate(area: &[f64], x: f64) -> At {
    if x.is_nan() || x <= 0.0 {
        return At::None;
    }
    let i = area.partition_point(|&a| a < x);
    if i >= area.len() {
        return At::Beyond;
    }
    let a0 = if i == 0 { 0.0 } else { area[i - 1] };
    At::Inside(i, (x - a0) / (area[i] - a0))
}

/// Midpoint rule over 128 panels (the integrands are smooth on closed intervals).
fn midpoint(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    const N: usize = 128;
    let h = (b - a) / N as f64;
    (0..N).map(|i| f(a + (i as f64 + 0.5) * h)).sum::<f64>() * h
}

/// `a(r)` and `h(r)` from `r = 0` to [`R_MAX`] every [`R_STEP`].
struct Table {
    area: Vec<f64>,
    height: Vec<f64>,
}

const R_STEP: f64 = 0.005;
const R_MAX: f64 = 12.0;

fn tables() -> &'static [Table; 3] {
    static TABLES: OnceLock<[Table; 3]> = OnceLock::new();
    TABLES.get_or_init(|| {
        [Shape::Plate, Shape::Rod, Shape::Ball].map(|s| {
            let n = (R_MAX / R_STEP) as usize + 1;
            let r = (1..=n).map(|i| i as f64 * R_STEP);
            Table {
                area: r.clone().map(|r| s.area(r)).collect(),
                height: r.map(|r| s.height(r)).collect(),
            }
        })
    })
}

/// `Δ > 0` for which a part of `shape` with a ridge of area `a` (physical length × value)
/// stands `p` high under the blur σ (physical): `Δ·h(a⁻¹(A/(Δσ))) = P`, for
/// `0 < P < A/(σ√(2π))`; `None` outside that (the thin limit or beyond).
pub fn ridge_contrast(p: f64, a: f64, sigma: f64, shape: Shape) -> Option<f64> {
    let limit = a / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    if !(p > 0.0 && a > 0.0 && sigma > 0.0 && p < limit) {
        return None;
    }
    let g = |x: f64| x * shape.height_at_area(a / (x * sigma)) - p;
    // g(P) ≤ 0 (h ≤ 1); g grows towards limit − P > 0.
    let (mut lo, mut hi) = (p, p);
    for _ in 0..200 {
        hi *= 2.0;
        if g(hi) > 0.0 {
            break;
        }
    }
    if g(hi) <= 0.0 {
        return None;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if g(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
        if hi - lo <= 1e-9 * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The line integral through the middle of the blurred part, by brute force: the
    /// part sampled on a fine grid across the line, its chords weighted by the blur.
    fn brute_area(shape: Shape, r: f64) -> f64 {
        let n = 400;
        let lim = r + 6.0;
        let h = 2.0 * lim / n as f64;
        let g = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mut sum = 0.0;
        for i in 0..n {
            let y = -lim + (i as f64 + 0.5) * h;
            for j in 0..n {
                let z = -lim + (j as f64 + 0.5) * h;
                let chord = match shape {
                    Shape::Plate => r,
                    Shape::Rod => 2.0 * (r * r - y * y).max(0.0).sqrt(),
                    Shape::Ball => 2.0 * (r * r - y * y - z * z).max(0.0).sqrt(),
                };
                sum += chord * g(y) * g(z) * h * h;
            }
        }
        sum
    }

    /// The blurred part's value at its middle, by brute force: the blur's weights summed
    /// over the grid cells inside the part (over the directions it curves in; a cell's
    /// faces on the plate's).
    fn brute_height(shape: Shape, r: f64) -> f64 {
        let h = (0.5 * r) / (0.5 * r / 0.04).ceil();
        let n = (2.0 * (r + 6.0) / h).ceil() as i64;
        let g = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt() * h;
        let c = |i: i64| (i - n / 2) as f64 * h + 0.5 * h;
        let mut sum = 0.0;
        for i in 0..n {
            let x = c(i);
            match shape {
                Shape::Plate => {
                    if x.abs() <= 0.5 * r {
                        sum += g(x);
                    }
                }
                Shape::Rod => {
                    for j in 0..n {
                        let y = c(j);
                        if x * x + y * y <= r * r {
                            sum += g(x) * g(y);
                        }
                    }
                }
                Shape::Ball => {
                    for j in 0..n {
                        let y = c(j);
                        for k in 0..n {
                            let z = c(k);
                            if x * x + y * y + z * z <= r * r {
                                sum += g(x) * g(y) * g(z);
                            }
                        }
                    }
                }
            }
        }
        sum
    }

    #[test]
    fn heights_and_areas_match_brute_force() {
        for shape in [Shape::Plate, Shape::Rod, Shape::Ball] {
            for r in [0.7, 1.5, 3.0, 4.5] {
                let (h, a) = (shape.height(r), shape.area(r));
                let (bh, ba) = (brute_height(shape, r), brute_area(shape, r));
                assert!(
                    (h - bh).abs() < 0.01,
                    "{shape:?} {r}: height {h} brute {bh}"
                );
                assert!(
                    (a / ba - 1.0).abs() < 2e-3,
                    "{shape:?} {r}: area {a} brute {ba}"
                );
            }
        }
    }

    #[test]
    fn the_contrast_is_recovered_from_height_and_area() {
        let sigma = 0.9;
        for shape in [Shape::Plate, Shape::Rod, Shape::Ball] {
            for r in [0.5, 1.2, 2.6, 4.0, 7.0] {
                let delta = 29000.0;
                let (p, a) = (delta * shape.height(r), delta * sigma * shape.area(r));
                let got = ridge_contrast(p, a, sigma, shape).unwrap();
                assert!((got / delta - 1.0).abs() < 1e-3, "{shape:?} {r}: {got}");
            }
            // Beyond the thin limit, no contrast.
            assert_eq!(ridge_contrast(1.0, 2.0, 1.0, shape), None);
        }
        // A ball read as a plate: too low a contrast (its middle stands lower for the area).
        let (p, a) = (
            29000.0 * Shape::Ball.height(2.6),
            29000.0 * sigma * Shape::Ball.area(2.6),
        );
        assert!(ridge_contrast(p, a, sigma, Shape::Plate).unwrap() < 0.97 * 29000.0);
    }

    #[test]
    fn the_size_is_recovered_from_the_area() {
        for shape in [Shape::Plate, Shape::Rod, Shape::Ball] {
            for r in [0.3, 0.9, 1.7, 3.2, 6.0] {
                let got = shape.size_at_area(shape.area(r)).unwrap();
                assert!((got - r).abs() < 2e-4, "{shape:?} {r}: {got}");
            }
            assert_eq!(shape.size_at_area(0.0), None);
            assert_eq!(shape.size_at_area(1e9), None);
        }
    }

    #[test]
    fn shapes_are_told_by_the_curved_directions() {
        assert_eq!(Shape::of_hessian([-5.0, -0.3, 0.2]), Shape::Plate);
        assert_eq!(Shape::of_hessian([-5.0, -4.0, 0.2]), Shape::Rod);
        assert_eq!(Shape::of_hessian([-5.0, -4.0, -3.0]), Shape::Ball);
        assert_eq!(Shape::of_hessian([5.0, 4.0, -3.0]), Shape::Rod);
        assert_eq!(Shape::of_hessian([5.0, -4.0, -4.0]), Shape::Plate);
    }
}
