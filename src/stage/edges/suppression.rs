//! Step 1 of METHOD.md, the 3D Canny non-maximum suppression: is `|g(v)|` larger than
//! `|g(u±)|`, `u± = v ± t·e` (`e = g/|g|`, `t = d/max|e_i|`, `d` the smallest spacing),
//! with `g(u±)` trilinearly interpolated?
//!
//! The test runs at every voxel with `|g| > T_low` — in a noisy scan most of them noise —
//! and is the hottest of Step 1, so it is written for that:
//! - in f32, the precision the gradient ring holds, and on squared norms (no roots);
//! - `u± − v = ±(d/s_i)·g_i/max_j|g_j|` voxels along axis `i` (spacing `s_i`): no
//!   normalisation, and on the dominant axis `k` (the first of the largest `|g_i|`) exactly
//!   `±1` where `s_k = d`. Then `u±` lie on the faces `v ± e_k`, where the trilinear
//!   interpolation is bilinear over the face: four corners, not eight. Along the other axes a
//!   cell starts at `v − 1` for a negative offset and at `v` otherwise, so every corner read
//!   is within one voxel of `v` (planes `z ± 1`, the ring's);
//! - eight voxels at a time with AVX2 gathers where the CPU has them ([`magnitudes8`]), by
//!   the same IEEE operations as the scalar [`magnitudes`], so with the same bits.
//!
//! Where the dominant axis's spacing is larger than `d` (anisotropic voxels), `u±` is inside
//! the cell and the full trilinear interpolation is taken, by the scalar code.

use super::derivatives::Around;

/// `(|g(v)|², |g(u−)|², |g(u+)|²)` at one voxel.
pub type Magnitudes = [f32; 3];

/// The non-maximum suppression's test on [`Magnitudes`]: `|g(v)| > |g(u+)|` and
/// `|g(v)| > |g(u−)|` (false where any is NaN).
#[inline(always)]
pub fn is_maximum([m2, a2, c2]: Magnitudes) -> bool {
    if m2 <= c2 { false } else { m2 > a2 }
}

/// `d / s_i`: the offsets' scale per axis (exactly 1 on the axes of spacing `d`).
pub fn scales(spacing: [f64; 3]) -> [f32; 3] {
    let d = spacing.iter().copied().fold(f64::INFINITY, f64::min);
    spacing.map(|s| (d / s) as f32)
}

#[inline(always)]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[inline(always)]
fn squared(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1]) + v[2] * v[2]
}

/// The dominant axis: the first of the largest `|g_i|` (2 where they are NaN).
#[inline(always)]
fn dominant(a: [f32; 3]) -> usize {
    if a[0] >= a[1] && a[0] >= a[2] {
        0
    } else if a[1] >= a[2] {
        1
    } else {
        2
    }
}

/// [`Magnitudes`] at the voxel of in-plane offset `q` of the plane `g` is around
/// (`g.plane[2]` its slot); `ds` from [`scales`].
#[inline]
pub fn magnitudes(g: &Around, q: u32, ds: [f32; 3]) -> Magnitudes {
    let o = g.plane[2] + q as usize;
    let v = [g.gx[o], g.gy[o], g.gz[o]];
    let abs = v.map(f32::abs);
    let k = dominant(abs);
    let gmax = abs[k];
    let delta = [
        v[0] / gmax * ds[0],
        v[1] / gmax * ds[1],
        v[2] / gmax * ds[2],
    ];
    let face = ds[k] == 1.0;
    let plus = interpolate(g, q, delta, k, face);
    let minus = interpolate(g, q, delta.map(|x| -x), k, face);
    [squared(v), squared(minus), squared(plus)]
}

/// `g(v + d)` (see the module docs): bilinear on the face `k` when `face`, else trilinear.
#[inline(always)]
fn interpolate(g: &Around, q: u32, d: [f32; 3], k: usize, face: bool) -> [f32; 3] {
    let b = d.map(|x| if x < 0.0 { -1isize } else { 0 });
    let f = [d[0] - b[0] as f32, d[1] - b[1] as f32, d[2] - b[2] as f32];
    let sy = g.sy as isize;
    let at = |plane: isize, x: isize, y: isize| -> usize {
        (g.plane[(2 + plane) as usize] as isize + q as isize + x + y * sy) as usize
    };
    let c = [g.gx, g.gy, g.gz];
    if face {
        let mut o = b;
        o[k] = if d[k] < 0.0 { -1 } else { 1 };
        let pa = at(o[2], o[0], o[1]);
        let (s1, f1) = if k == 0 { (g.sy, f[1]) } else { (1, f[0]) };
        let (pb, f2) = if k == 2 {
            (pa + g.sy, f[1])
        } else {
            (at(o[2] + 1, o[0], o[1]), f[2])
        };
        c.map(|c| lerp(lerp(c[pa], c[pa + s1], f1), lerp(c[pb], c[pb + s1], f1), f2))
    } else {
        let (p0, p1) = (at(b[2], b[0], b[1]), at(b[2] + 1, b[0], b[1]));
        let (s, sy) = (1, g.sy);
        c.map(|c| {
            let y0 = lerp(
                lerp(c[p0], c[p0 + s], f[0]),
                lerp(c[p0 + sy], c[p0 + sy + s], f[0]),
                f[1],
            );
            let y1 = lerp(
                lerp(c[p1], c[p1 + s], f[0]),
                lerp(c[p1 + sy], c[p1 + sy + s], f[0]),
                f[1],
            );
            lerp(y0, y1, f[2])
        })
    }
}

/// [`magnitudes`] at eight voxels of one plane, `[m², a², c²]` lane by lane: by AVX2 gathers
/// where the CPU has them and every lane's `u±` is on a face, else lane by lane; the same
/// bits either way.
#[inline]
pub fn magnitudes8(g: &Around, q: &[u32; 8], ds: [f32; 3]) -> [[f32; 8]; 3] {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() && gathers_in_bounds(g, q) {
        // SAFETY: the CPU has AVX2, and every index the gathers form is within the three
        // component slices (`gathers_in_bounds`).
        if let Some(r) = unsafe { avx2::magnitudes8(g, q, ds) } {
            return r;
        }
    }
    let mut out = [[0.0f32; 8]; 3];
    for (l, &ql) in q.iter().enumerate() {
        let m = magnitudes(g, ql, ds);
        for i in 0..3 {
            out[i][l] = m[i];
        }
    }
    out
}

/// Whether every offset the AVX2 kernel reads — `plane + q + x + y·sy` for the planes
/// `z − 1 ..= z + 1` and `|x|, |y| ≤ 1` — is within all three component slices, and these
/// fit `i32` indices.
#[cfg(target_arch = "x86_64")]
#[inline]
fn gathers_in_bounds(g: &Around, q: &[u32; 8]) -> bool {
    let len = g.gx.len().min(g.gy.len()).min(g.gz.len());
    if len > i32::MAX as usize {
        return false;
    }
    let (lo, hi) = q
        .iter()
        .fold((u32::MAX, 0u32), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    let planes = &g.plane[1..4];
    let pmin = planes.iter().copied().min().unwrap_or(0);
    let pmax = planes.iter().copied().max().unwrap_or(0);
    pmin + lo as usize > g.sy && pmax + hi as usize + g.sy + 1 < len
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::Around;
    use std::arch::x86_64::*;

    /// [`super::magnitudes8`] with AVX2, `None` if a lane's `u±` is not on a face (its
    /// dominant axis's scale is not 1).
    ///
    /// # Safety
    /// The CPU must have AVX2, and [`super::gathers_in_bounds`] must hold for `g` and `q`.
    #[target_feature(enable = "avx2")]
    pub unsafe fn magnitudes8(g: &Around, q: &[u32; 8], ds: [f32; 3]) -> Option<[[f32; 8]; 3]> {
        // SAFETY: `q` is eight u32, the 32 bytes loaded.
        let qv = unsafe { _mm256_loadu_si256(q.as_ptr() as *const __m256i) };
        let p = g.plane.map(|p| p as i32);
        let planes = _mm256_setr_epi32(p[0], p[1], p[2], p[3], p[4], 0, 0, 0);
        let one = _mm256_set1_epi32(1);
        let two = _mm256_set1_epi32(2);
        let three = _mm256_set1_epi32(3);
        let sy = _mm256_set1_epi32(g.sy as i32);
        let ptr = [g.gx.as_ptr(), g.gy.as_ptr(), g.gz.as_ptr()];
        // SAFETY (all gathers): the indices are within the slices (the caller's contract).
        let gather = |p: *const f32, i: __m256i| unsafe { _mm256_i32gather_ps::<4>(p, i) };

        let o = _mm256_add_epi32(_mm256_permutevar8x32_epi32(planes, two), qv);
        let v = ptr.map(|p| gather(p, o));
        let sign = _mm256_set1_ps(-0.0);
        let a = v.map(|x| _mm256_andnot_ps(sign, x));
        let k0 = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(a[0], a[1]),
            _mm256_cmp_ps::<_CMP_GE_OQ>(a[0], a[2]),
        );
        let k1 = _mm256_andnot_ps(k0, _mm256_cmp_ps::<_CMP_GE_OQ>(a[1], a[2]));
        let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        let k2 = _mm256_xor_ps(_mm256_or_ps(k0, k1), all);
        let gmax = _mm256_blendv_ps(_mm256_blendv_ps(a[2], a[1], k1), a[0], k0);
        let squared = |v: [__m256; 3]| {
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(v[0], v[0]), _mm256_mul_ps(v[1], v[1])),
                _mm256_mul_ps(v[2], v[2]),
            )
        };
        let dsv = ds.map(|s| _mm256_set1_ps(s));
        if ds != [1.0; 3] {
            let dsk = _mm256_blendv_ps(_mm256_blendv_ps(dsv[2], dsv[1], k1), dsv[0], k0);
            let unit = _mm256_cmp_ps::<_CMP_EQ_OQ>(dsk, _mm256_set1_ps(1.0));
            if _mm256_movemask_ps(unit) != 0xff {
                return None;
            }
        }
        let delta: [__m256; 3] =
            std::array::from_fn(|i| _mm256_mul_ps(_mm256_div_ps(v[i], gmax), dsv[i]));
        let (k0i, k1i, k2i) = (
            _mm256_castps_si256(k0),
            _mm256_castps_si256(k1),
            _mm256_castps_si256(k2),
        );

        // |g(v + d)|² (bilinear on the faces: `super::interpolate`).
        let side = |d: [__m256; 3]| -> __m256 {
            let zero = _mm256_setzero_ps();
            // b = −1 where d < 0, else 0; f = d − b; the face's side ±1.
            let b: [__m256i; 3] =
                d.map(|x| _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(x, zero)));
            let f: [__m256; 3] =
                std::array::from_fn(|i| _mm256_sub_ps(d[i], _mm256_cvtepi32_ps(b[i])));
            let s = b.map(|b| _mm256_or_si256(b, one));
            let ox = _mm256_blendv_epi8(b[0], s[0], k0i);
            let oy = _mm256_blendv_epi8(b[1], s[1], k1i);
            let oz = _mm256_blendv_epi8(b[2], s[2], k2i);
            let base = _mm256_add_epi32(qv, _mm256_add_epi32(ox, _mm256_mullo_epi32(oy, sy)));
            let pa = _mm256_add_epi32(
                _mm256_permutevar8x32_epi32(planes, _mm256_add_epi32(oz, two)),
                base,
            );
            let above = _mm256_add_epi32(
                _mm256_permutevar8x32_epi32(planes, _mm256_add_epi32(oz, three)),
                base,
            );
            let pb = _mm256_blendv_epi8(above, _mm256_add_epi32(pa, sy), k2i);
            let s1 = _mm256_blendv_epi8(one, sy, k0i);
            let (pa1, pb1) = (_mm256_add_epi32(pa, s1), _mm256_add_epi32(pb, s1));
            let f1 = _mm256_blendv_ps(f[0], f[1], k0);
            let f2 = _mm256_blendv_ps(f[2], f[1], k2);
            let lerp = |a: __m256, b: __m256, t: __m256| {
                _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), t))
            };
            let c = ptr.map(|p| {
                lerp(
                    lerp(gather(p, pa), gather(p, pa1), f1),
                    lerp(gather(p, pb), gather(p, pb1), f1),
                    f2,
                )
            });
            squared(c)
        };
        let squared_v = squared(v);
        let plus = side(delta);
        let minus = side(delta.map(|x| _mm256_xor_ps(x, sign)));
        let mut out = [[0.0f32; 8]; 3];
        for (o, x) in out.iter_mut().zip([squared_v, minus, plus]) {
            // SAFETY: `o` is eight f32, the 32 bytes stored.
            unsafe { _mm256_storeu_ps(o.as_mut_ptr(), x) };
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Extent;
    use crate::stage::edges::testing::{around_origin, hashed_gradient};

    /// [`around_origin`] over the three components.
    fn around<'a>(ext: &Extent, g: &'a [Vec<f32>; 3]) -> Around<'a> {
        around_origin(ext, [&g[0], &g[1], &g[2]])
    }

    /// The interior voxels of plane 0 of `ext` (x, y within one of the sides), as
    /// in-plane offsets.
    fn interior(ext: &Extent) -> Vec<u32> {
        let s = ext.strides();
        let mut q = Vec::new();
        for y in ext.min[1] + 1..ext.max[1] - 1 {
            for x in ext.min[0] + 1..ext.max[0] - 1 {
                q.push(((x - ext.min[0]) as usize + (y - ext.min[1]) as usize * s[1]) as u32);
            }
        }
        q
    }

    /// The reference: the same test in f64, `u±` by the products of METHOD.md
    /// (`e`, `t = d/max|e_i|`), trilinear over eight corners at `floor`.
    fn reference(g: &Around, q: u32, spacing: [f64; 3]) -> [f64; 3] {
        let o = g.plane[2] + q as usize;
        let v = [g.gx[o] as f64, g.gy[o] as f64, g.gz[o] as f64];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let e = v.map(|x| x / n);
        let d = spacing.iter().copied().fold(f64::INFINITY, f64::min);
        let t = d / e.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let at = |sgn: f64| -> f64 {
            let u = [0, 1, 2].map(|i| sgn * t * e[i] / spacing[i]);
            let b = u.map(|x| x.floor());
            let f = [u[0] - b[0], u[1] - b[1], u[2] - b[2]];
            let mut out = [0.0f64; 3];
            for corner in 0..8 {
                let c = [corner & 1, (corner >> 1) & 1, corner >> 2];
                let w: f64 = (0..3)
                    .map(|i| if c[i] == 1 { f[i] } else { 1.0 - f[i] })
                    .product();
                if w == 0.0 {
                    continue;
                }
                let p = [0, 1, 2].map(|i| b[i] as isize + c[i] as isize);
                let idx = (g.plane[(2 + p[2]) as usize] as isize
                    + q as isize
                    + p[0]
                    + p[1] * g.sy as isize) as usize;
                for (i, comp) in [g.gx, g.gy, g.gz].iter().enumerate() {
                    out[i] += w * comp[idx] as f64;
                }
            }
            out.iter().map(|x| x * x).sum()
        };
        [n * n, at(-1.0), at(1.0)]
    }

    #[test]
    fn eight_lanes_give_the_scalar_bits_on_every_voxel() {
        let ext = Extent::new([-2, -2, -2], [29, 13, 3]);
        let g = hashed_gradient(&ext);
        let a = around(&ext, &g);
        let q = interior(&ext);
        for spacing in [
            [1.0, 1.0, 1.0],
            [0.5, 0.5, 0.5],
            [0.2, 0.2, 0.5],
            [0.3, 0.25, 0.25],
        ] {
            let ds = scales(spacing);
            let mut vector = 0;
            for shift in 0..8 {
                for grp in q[shift..].chunks_exact(8) {
                    let lanes: [u32; 8] = std::array::from_fn(|l| grp[l]);
                    let mut got = vec![magnitudes8(&a, &lanes, ds)];
                    // The AVX2 kernel itself, where it ran.
                    #[cfg(target_arch = "x86_64")]
                    if std::arch::is_x86_feature_detected!("avx2") {
                        assert!(gathers_in_bounds(&a, &lanes));
                        // SAFETY: AVX2 is there and the gathers are in bounds.
                        if let Some(m) = unsafe { avx2::magnitudes8(&a, &lanes, ds) } {
                            got.push(m);
                            vector += 1;
                        }
                    }
                    for (l, &ql) in lanes.iter().enumerate() {
                        let want = magnitudes(&a, ql, ds);
                        for m in &got {
                            for i in 0..3 {
                                assert_eq!(
                                    m[i][l].to_bits(),
                                    want[i].to_bits(),
                                    "spacing {spacing:?}, q {ql}, magnitude {i}"
                                );
                            }
                        }
                    }
                }
            }
            // Where every axis has the smallest spacing, every group is on the faces.
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") && ds == [1.0; 3] {
                assert!(vector > 100, "{vector} groups by AVX2");
            }
        }
    }

    #[test]
    fn the_magnitudes_are_the_trilinear_ones_of_method_md() {
        let ext = Extent::new([-2, -2, -2], [25, 17, 3]);
        let g = hashed_gradient(&ext);
        let a = around(&ext, &g);
        for spacing in [[1.0, 1.0, 1.0], [0.2, 0.2, 0.5], [0.7, 0.35, 0.35]] {
            let ds = scales(spacing);
            let mut faces = 0;
            for &q in &interior(&ext) {
                let o = a.plane[2] + q as usize;
                if [a.gx[o], a.gy[o], a.gz[o]] == [0.0; 3] {
                    // No gradient line (no candidate has `g = 0`): NaN either way.
                    assert!(magnitudes(&a, q, ds)[1].is_nan());
                    continue;
                }
                let got = magnitudes(&a, q, ds);
                let want = reference(&a, q, spacing);
                // f32 against f64 on values up to 8: the squares within a few 1e-5 of 192.
                for i in 0..3 {
                    assert!(
                        (got[i] as f64 - want[i]).abs() <= 1e-5 * want[i].max(1.0),
                        "spacing {spacing:?}, q {q}, magnitude {i}: {} against {}",
                        got[i],
                        want[i]
                    );
                }
                let k = dominant([a.gx[o], a.gy[o], a.gz[o]].map(f32::abs));
                faces += usize::from(ds[k] == 1.0);
            }
            // Both paths of `interpolate` are compared: the faces, and on the anisotropic
            // grids the cells.
            assert!(faces > 0, "spacing {spacing:?}: {faces} faces");
            if spacing != [1.0; 3] {
                assert!(faces < interior(&ext).len());
            }
        }
    }

    #[test]
    fn the_interpolation_is_exact_on_an_affine_gradient_field() {
        // Trilinear (and on a face, bilinear) interpolation reproduces an affine field.
        let ext = Extent::new([-2, -2, -2], [3, 3, 3]);
        let f = |p: [f32; 3]| -> [f32; 3] {
            [
                1.0 + 0.5 * p[0] - p[1] + 0.25 * p[2],
                -2.0 + 0.75 * p[1],
                0.5 - p[0] + 2.0 * p[2],
            ]
        };
        let g: [Vec<f32>; 3] =
            [0, 1, 2].map(|i| ext.points().map(|p| f(p.map(|c| c as f32))[i]).collect());
        let a = around(&ext, &g);
        let cells = [
            [0.3, -0.7, 0.9],
            [-1.0, 0.5, 0.0],
            [0.99, -0.01, -0.99],
            [0.0; 3],
        ];
        let faces = [
            (0, [1.0, -0.3, 0.6]),
            (1, [0.2, -1.0, -0.9]),
            (2, [-0.45, 0.8, 1.0]),
        ];
        let cases = cells
            .iter()
            .map(|&d| (d, 0, false))
            .chain(faces.iter().map(|&(k, d)| (d, k, true)));
        for (d, k, face) in cases {
            let got = interpolate(&a, 0, d, k, face);
            let want = f(d);
            for i in 0..3 {
                assert!(
                    (got[i] - want[i]).abs() < 1e-5,
                    "{d:?} (face {face}): {got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn a_ridge_is_a_maximum_and_its_flanks_are_not() {
        // g = (0, 0, h(z)) with h peaking at z = 0: in-plane voxels are maxima, those of the
        // planes beside are not, for any tilt of the gradient within the face.
        let ext = Extent::new([-3, -3, -3], [4, 4, 4]);
        let profile = |z: i64| 10.0 - 3.0 * (z * z) as f32;
        for (tx, ty) in [(0.0f32, 0.0f32), (0.4, -0.3), (-0.9, 0.9)] {
            let g: [Vec<f32>; 3] = [
                ext.points().map(|p| tx * profile(p[2])).collect(),
                ext.points().map(|p| ty * profile(p[2])).collect(),
                ext.points().map(|p| profile(p[2])).collect(),
            ];
            let q = ((0 - ext.min[0]) + (0 - ext.min[1]) * ext.strides()[1] as i64) as u32;
            let mut at = around(&ext, &g);
            assert!(
                is_maximum(magnitudes(&at, q, [1.0; 3])),
                "tilt ({tx}, {ty})"
            );
            // The voxel above the ridge: its `u−` is on the ridge.
            at.plane = std::array::from_fn(|k| ext.offset_of([0, 0, k as i64 - 1]));
            assert!(
                !is_maximum(magnitudes(&at, q, [1.0; 3])),
                "tilt ({tx}, {ty})"
            );
        }
    }
}
