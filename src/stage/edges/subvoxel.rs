//! Interpolation around an edge-voxel and the sub-voxel position along the gradient line,
//! for METHOD.md Step 1 ("Edge-voxels", "Sub-voxel edge-point") and its "Numerics".
//!
//! Every point interpolated here lies within one voxel of `v` on each axis (`u±`, `p`, the
//! points of the gradient line between them). The cell used on an axis is `[v−1, v]` for a
//! negative displacement and `[v, v+1]` otherwise, so trilinear interpolation never leaves
//! `v ± 1` ([`super::INTERPOLATION_RADIUS`]) and Catmull-Rom never leaves `v ± 2`
//! ([`super::CUBIC_RADIUS`]); the choice depends on `v` alone, never on the brick.
//!
//! The three sub-voxel rules ([`super::Subvoxel`]), measured on a blurred plane (σ = 1 voxel):
//! the paper's parabola through `|g(u−)|, |g(v)|, |g(u+)|` is exact only for a parabola and
//! reads trilinear `|g(u±)|` (≈ 0.08 voxel); the zero of trilinear `φ` (≈ 0.016) is limited by
//! how coarsely `φ`, which changes sign across about one voxel, is sampled — linear and cubic
//! interpolation do equally badly; the maximum of the *Gaussian* through the same three
//! samples (the log-parabola) is exact for the Gaussian gradient profile of a blurred step
//! whatever its sub-voxel offset, and with `g(u±)` by Catmull-Rom it reaches ≈ 0.002.

use super::derivatives::Around;

/// The cell (`-1`: `[v−1, v]`, `0`: `[v, v+1]`) and the fraction inside it for a displacement
/// `delta` (voxels, within `[−1, 1]`) from `v`.
#[inline(always)]
pub fn cell(delta: f64) -> (isize, f64) {
    if delta < 0.0 {
        (-1, delta + 1.0)
    } else {
        (0, delta)
    }
}

#[inline(always)]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Trilinear interpolation of the corner values `c[dx + 2·dy + 4·dz]` at fractions `f`.
#[inline]
pub fn trilinear(c: &[f64; 8], f: [f64; 3]) -> f64 {
    let y0 = lerp(lerp(c[0], c[1], f[0]), lerp(c[2], c[3], f[0]), f[1]);
    let y1 = lerp(lerp(c[4], c[5], f[0]), lerp(c[6], c[7], f[0]), f[1]);
    lerp(y0, y1, f[2])
}

/// The cells and fractions of displacement `delta` from `v`.
#[inline(always)]
pub fn cells(delta: [f64; 3]) -> ([isize; 3], [f64; 3]) {
    let c = [cell(delta[0]), cell(delta[1]), cell(delta[2])];
    ([c[0].0, c[1].0, c[2].0], [c[0].1, c[1].1, c[2].1])
}

/// Index into a 3×3×3 block (offsets −1..=1, x fastest) of the corner `d` of a cell.
#[inline]
fn block_index(d: [isize; 3]) -> usize {
    ((d[0] + 1) + 3 * (d[1] + 1) + 9 * (d[2] + 1)) as usize
}

/// Trilinear interpolation in a 3×3×3 block of grid values around `v` at `v + delta`.
#[inline]
pub fn block_trilinear(block: &[f64; 27], delta: [f64; 3]) -> f64 {
    let (b, f) = cells(delta);
    let c: [f64; 8] = std::array::from_fn(|k| {
        block[block_index([
            b[0] + (k & 1) as isize,
            b[1] + ((k >> 1) & 1) as isize,
            b[2] + ((k >> 2) & 1) as isize,
        ])]
    });
    trilinear(&c, f)
}

/// The gradient vector interpolated by tricubic Catmull-Rom at `v + delta`, `g` the gradient
/// around `v` (which must hold `v ± 2`).
#[inline(always)]
pub fn interpolate_gradient_cubic(g: &Around, delta: [f64; 3]) -> [f64; 3] {
    let (b, f) = cells(delta);
    let (wx, wy, wz) = (catmull_rom(f[0]), catmull_rom(f[1]), catmull_rom(f[2]));
    // The weights of the 4×4 rows of nodes, and the first node of each plane of them: one
    // before the cell on each axis.
    let mut wzy = [0.0f64; 16];
    for (k, wzk) in wz.iter().enumerate() {
        for (j, wyj) in wy.iter().enumerate() {
            wzy[4 * k + j] = wzk * wyj;
        }
    }
    let first: [usize; 4] =
        std::array::from_fn(|k| g.offset([b[0] - 1, b[1] - 1, b[2] - 1 + k as isize]));
    [
        cubic_in(g.gx, &first, g.sy, &wzy, &wx),
        cubic_in(g.gy, &first, g.sy, &wzy, &wx),
        cubic_in(g.gz, &first, g.sy, &wzy, &wx),
    ]
}

/// One component of [`interpolate_gradient_cubic`]: the rows of four nodes weighted and
/// summed node by node (a row is four lanes: no gathering), then the x weights.
#[inline(always)]
fn cubic_in(a: &[f32], first: &[usize; 4], sy: usize, wzy: &[f64; 16], wx: &[f64; 4]) -> f64 {
    let mut acc = [0.0f64; 4];
    for (k, &f) in first.iter().enumerate() {
        for j in 0..4 {
            let r = f + j * sy;
            let row: &[f32; 4] = a[r..r + 4].try_into().expect("four nodes");
            let w = wzy[4 * k + j];
            for x in 0..4 {
                acc[x] += w * row[x] as f64;
            }
        }
    }
    wx[0] * acc[0] + wx[1] * acc[1] + wx[2] * acc[2] + wx[3] * acc[3]
}

/// [`interpolate_gradient_cubic`] where the point lies on a face of the 3×3×3 block
/// (`delta[k] = ±1` exactly, as [`super`]'s gradient line puts `u±` when the spacing along
/// its dominant axis `k` is the smallest): the Catmull-Rom weights along `k` are then `0, 1,
/// 0, 0` or `0, 0, 1, 0`, so only the face's 4×4 nodes count. They are weighed and summed in
/// the order `interpolate_gradient_cubic` takes them, where the others add zeros: the same
/// values (a zero's sign aside) from a quarter of the nodes.
#[inline(always)]
pub fn interpolate_gradient_cubic_face(g: &Around, k: usize, delta: [f64; 3]) -> [f64; 3] {
    let (b, f) = cells(delta);
    let (wx, wy, wz) = (catmull_rom(f[0]), catmull_rom(f[1]), catmull_rom(f[2]));
    // The node (0..4, from one before the cell) of the face along `k`.
    let live = if delta[k] < 0.0 { 1 } else { 2 };
    let first = |kz: usize| g.offset([b[0] - 1, b[1] - 1, b[2] - 1 + kz as isize]);
    match k {
        // The plane z = ±1: four rows of four nodes.
        2 => {
            let f0 = first(live);
            let rows = [f0, f0 + g.sy, f0 + 2 * g.sy, f0 + 3 * g.sy];
            [
                cubic_rows(g.gx, &rows, &wy, &wx),
                cubic_rows(g.gy, &rows, &wy, &wx),
                cubic_rows(g.gz, &rows, &wy, &wx),
            ]
        }
        // The plane y = ±1: one row in each of the four planes.
        1 => {
            let rows = [0, 1, 2, 3].map(|kz| first(kz) + live * g.sy);
            [
                cubic_rows(g.gx, &rows, &wz, &wx),
                cubic_rows(g.gy, &rows, &wz, &wx),
                cubic_rows(g.gz, &rows, &wz, &wx),
            ]
        }
        // The plane x = ±1: one node in each of the sixteen rows.
        _ => {
            let firsts = [0, 1, 2, 3].map(|kz| first(kz) + live);
            [
                cubic_column(g.gx, &firsts, g.sy, &wz, &wy),
                cubic_column(g.gy, &firsts, g.sy, &wz, &wy),
                cubic_column(g.gz, &firsts, g.sy, &wz, &wy),
            ]
        }
    }
}

/// Four rows of four nodes weighted by `w` and summed node by node, then the x weights (as
/// [`cubic_in`] sums the rows whose weight is not zero).
#[inline(always)]
fn cubic_rows(a: &[f32], rows: &[usize; 4], w: &[f64; 4], wx: &[f64; 4]) -> f64 {
    let mut acc = [0.0f64; 4];
    for (&r, w) in rows.iter().zip(w) {
        let row: &[f32; 4] = a[r..r + 4].try_into().expect("four nodes");
        for x in 0..4 {
            acc[x] += w * row[x] as f64;
        }
    }
    wx[0] * acc[0] + wx[1] * acc[1] + wx[2] * acc[2] + wx[3] * acc[3]
}

/// The nodes `firsts[kz] + j·sy` weighted by `wz[kz]·wy[j]` (as [`cubic_in`] sums the one
/// column whose x weight is not zero).
#[inline(always)]
fn cubic_column(a: &[f32], firsts: &[usize; 4], sy: usize, wz: &[f64; 4], wy: &[f64; 4]) -> f64 {
    let mut acc = 0.0f64;
    for (&f, wzk) in firsts.iter().zip(wz) {
        for (j, wyj) in wy.iter().enumerate() {
            acc += wzk * wyj * a[f + j * sy] as f64;
        }
    }
    acc
}

/// The maximum of the Gaussian through `a, b, c` at `−t, 0, t` (the vertex of the parabola
/// through their logarithms): `t(ln a − ln c)/(2(ln a + ln c − 2 ln b))`. `None` unless
/// `b > a, c > 0`.
#[inline]
pub fn gaussian_offset(a: f64, b: f64, c: f64, t: f64) -> Option<f64> {
    if !(a > 0.0 && c > 0.0 && b > a && b > c) {
        return None;
    }
    let (la, lb, lc) = (a.ln(), b.ln(), c.ln());
    Some(t * (la - lc) / (2.0 * (la + lc - 2.0 * lb)))
}

/// Catmull-Rom weights of the nodes `−1, 0, 1, 2` at fraction `f` of the cell `[0, 1]`: the
/// interpolating cubic, exact for quadratics, C¹.
#[inline(always)]
pub fn catmull_rom(f: f64) -> [f64; 4] {
    let f2 = f * f;
    let f3 = f2 * f;
    [
        0.5 * (-f3 + 2.0 * f2 - f),
        0.5 * (3.0 * f3 - 5.0 * f2 + 2.0),
        0.5 * (-3.0 * f3 + 4.0 * f2 + f),
        0.5 * (f3 - f2),
    ]
}

/// The paper's parabola through `a = |g(u−)|`, `b = |g(v)|`, `c = |g(u+)|` at line
/// parameters `−t, 0, t`: its maximum at `L(a − c)/(4(a + c − 2b))` with `L = 2t` (METHOD.md's
/// sign: toward the larger neighbour). `b > a, c` keeps it within `±t/2`.
#[inline]
pub fn parabola_offset(a: f64, b: f64, c: f64, t: f64) -> f64 {
    let den = a + c - 2.0 * b;
    if den < 0.0 {
        2.0 * t * (a - c) / (4.0 * den)
    } else {
        0.0
    }
}

/// Steps of the outward search for a sign change of φ, per half line.
const SEARCH_STEPS: u32 = 4;
/// Bisection steps: the bracket shrinks to `t/4/2²⁶`, below 10⁻⁸ voxel.
const BISECTIONS: u32 = 26;

/// The zero of `φ` (trilinear in `block`) along the gradient line `v + s·dir`, `s ∈ [−t, t]`,
/// where `φ` falls through zero (the maximum of `|g|`), searched outward from `start` (the
/// parabola's point) in steps of `t/4` and refined by bisection. `None` when `φ` does not
/// change sign that way before the end of the line.
pub fn zero_crossing(block: &[f64; 27], dir: [f64; 3], t: f64, start: f64) -> Option<f64> {
    zero_along(
        |s: f64| block_trilinear(block, dir.map(|d| d * s)),
        t,
        start,
    )
}

fn zero_along(phi: impl Fn(f64) -> f64, t: f64, start: f64) -> Option<f64> {
    let f0 = phi(start);
    if f0 == 0.0 {
        return Some(start);
    }
    // φ > 0: |g| still rises along +dir, the maximum lies ahead.
    let forward = f0 > 0.0;
    let h = t / SEARCH_STEPS as f64;
    let mut prev = start;
    let mut bracket = None;
    for k in 1..=2 * SEARCH_STEPS {
        let s = if forward {
            (start + k as f64 * h).min(t)
        } else {
            (start - k as f64 * h).max(-t)
        };
        let f = phi(s);
        if (forward && f <= 0.0) || (!forward && f >= 0.0) {
            bracket = Some(if forward { (prev, s) } else { (s, prev) });
            break;
        }
        if s == t || s == -t {
            break;
        }
        prev = s;
    }
    // pos: φ > 0 (before the maximum), neg: φ ≤ 0.
    let (mut pos, mut neg) = bracket?;
    for _ in 0..BISECTIONS {
        let mid = 0.5 * (pos + neg);
        if phi(mid) > 0.0 {
            pos = mid;
        } else {
            neg = mid;
        }
    }
    Some(0.5 * (pos + neg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::edges::testing::{around_origin, hashed_gradient};

    #[test]
    fn cells_keep_the_stencil_within_one_voxel() {
        for d in [-1.0, -0.5, -1e-12, 0.0, 0.3, 1.0] {
            let (b, f) = cell(d);
            assert!(b == -1 || b == 0);
            assert!((0.0..=1.0).contains(&f));
            assert!((b as f64 + f - d).abs() < 1e-12);
        }
    }

    #[test]
    fn block_trilinear_reproduces_a_linear_field_and_its_zero() {
        // φ(x) = 0.3 − (x·a) is linear, so trilinear interpolation is exact.
        let a = [0.8, -0.3, 0.4];
        let block: [f64; 27] = std::array::from_fn(|i| {
            let d = [
                (i % 3) as f64 - 1.0,
                ((i / 3) % 3) as f64 - 1.0,
                (i / 9) as f64 - 1.0,
            ];
            0.3 - (d[0] * a[0] + d[1] * a[1] + d[2] * a[2])
        });
        let dir = [0.9, -0.2, 0.3];
        let dot = dir[0] * a[0] + dir[1] * a[1] + dir[2] * a[2];
        let want = 0.3 / dot;
        for start in [-0.4, 0.0, 0.2] {
            let s = zero_crossing(&block, dir, 1.0, start).unwrap();
            assert!((s - want).abs() < 1e-7, "start {start}: {s} vs {want}");
        }
        // A field that rises along the whole line has no maximum on it.
        let rising: [f64; 27] = [1.0; 27];
        assert_eq!(zero_crossing(&rising, dir, 1.0, 0.0), None);
    }

    #[test]
    fn catmull_rom_reproduces_cubics_along_each_axis_and_interpolates_nodes() {
        for f in [0.0, 0.3, 0.5, 1.0] {
            let w = catmull_rom(f);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            // Exact for quadratics: x² at nodes −1, 0, 1, 2.
            let q = w[0] * 1.0 + w[2] * 1.0 + w[3] * 4.0;
            assert!((q - f * f).abs() < 1e-14);
        }
        assert_eq!(catmull_rom(0.0), [0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn cubic_gradient_interpolation_is_exact_on_a_quadratic_gradient_field() {
        use crate::grid::Extent;
        let ext = Extent::new([-3, -3, -3], [4, 4, 4]);
        let f = |p: [f64; 3]| -> [f64; 3] {
            [
                p[0] * p[0] - p[1],
                0.5 * p[1] * p[2] + 2.0,
                p[2] * p[2] * 0.3 - p[0] * p[1],
            ]
        };
        let (mut gx, mut gy, mut gz) = (Vec::new(), Vec::new(), Vec::new());
        for p in ext.points() {
            let v = f(p.map(|c| c as f64));
            gx.push(v[0] as f32);
            gy.push(v[1] as f32);
            gz.push(v[2] as f32);
        }
        let g = around_origin(&ext, [&gx, &gy, &gz]);
        for d in [[0.3, -0.7, 0.9], [-1.0, 0.5, 0.0], [0.99, 0.99, -0.99]] {
            let got = interpolate_gradient_cubic(&g, d);
            let want = f(d);
            for i in 0..3 {
                assert!(
                    (got[i] - want[i]).abs() < 1e-5,
                    "{d:?}: {got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn catmull_rom_on_a_face_gives_the_full_stencils_values() {
        use crate::grid::Extent;
        let ext = Extent::new([-3, -3, -3], [4, 4, 4]);
        let [gx, gy, gz] = hashed_gradient(&ext);
        let g = around_origin(&ext, [&gx, &gy, &gz]);
        for k in 0..3 {
            for side in [-1.0, 1.0] {
                for (a, b) in [(0.3, -0.7), (-1.0, 0.45), (0.0, -0.0), (0.999, 1.0)] {
                    let (i, j) = match k {
                        0 => (1, 2),
                        1 => (0, 2),
                        _ => (0, 1),
                    };
                    let mut d = [0.0; 3];
                    d[k] = side;
                    d[i] = a;
                    d[j] = b;
                    let full = interpolate_gradient_cubic(&g, d);
                    let face = interpolate_gradient_cubic_face(&g, k, d);
                    assert_eq!(face, full, "face {k} at {d:?}");
                }
            }
        }
        // Off the face the two differ: the face form does not read the other planes.
        let d = [0.3, -0.7, 0.9];
        assert_ne!(
            interpolate_gradient_cubic_face(&g, 2, d),
            interpolate_gradient_cubic(&g, d)
        );
    }

    #[test]
    fn gaussian_fit_is_exact_for_a_gaussian_at_any_offset() {
        for (s0, w) in [(0.3, 1.0), (-0.45, 0.7), (0.0, 2.0)] {
            let g = |s: f64| (-(s - s0) * (s - s0) / (2.0 * w * w)).exp();
            let off = gaussian_offset(g(-1.2), g(0.0), g(1.2), 1.2).unwrap();
            assert!((off - s0).abs() < 1e-12, "{off} vs {s0}");
        }
        assert_eq!(gaussian_offset(1.0, 0.5, 0.2, 1.0), None);
    }

    #[test]
    fn parabola_peaks_toward_the_larger_neighbour() {
        // Samples of −(s − 0.3)² + 1 at s = −1, 0, 1.
        let f = |s: f64| 1.0 - (s - 0.3) * (s - 0.3);
        let off = parabola_offset(f(-1.0), f(0.0), f(1.0), 1.0);
        assert!((off - 0.3).abs() < 1e-12);
    }
}
