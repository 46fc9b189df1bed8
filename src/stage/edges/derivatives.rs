//! Derivatives at grid points, in physical units (METHOD.md Step 1 and "Numerics"):
//! the gradient `g` by central differences (the sweep every voxel goes through,
//! [`GradientRing`]), the Hessian `H = ∇g` by central differences of `g`, hence
//! `φ = eᵀHe`, and the fourth-order gradient the default normals use. Each reads a [`Field`]
//! at a flat offset with precomputed strides; the callers guarantee the stencil lies inside.

use crate::grid::Extent;

/// A sample type Step 1 reads: f32, or a volume's own 16-bit unsigned samples (converted
/// exactly as they are read, so that both give the same bits).
pub trait Sample: Copy + Send + Sync + 'static {
    fn f32(self) -> f32;
    fn f64(self) -> f64;

    /// [`gradient_row`] over rows of this type.
    fn gradient_row(rows: [&[Self]; 6], half: [f32; 3], out: [&mut [f32]; 3]);
}

impl Sample for f32 {
    #[inline(always)]
    fn f32(self) -> f32 {
        self
    }

    #[inline(always)]
    fn f64(self) -> f64 {
        self as f64
    }

    #[inline]
    fn gradient_row(rows: [&[f32]; 6], half: [f32; 3], out: [&mut [f32]; 3]) {
        gradient_row(rows, half, out)
    }
}

impl Sample for u16 {
    #[inline(always)]
    fn f32(self) -> f32 {
        self as f32
    }

    #[inline(always)]
    fn f64(self) -> f64 {
        self as f64
    }

    #[inline]
    fn gradient_row(rows: [&[u16]; 6], half: [f32; 3], out: [&mut [f32]; 3]) {
        gradient_row_u16(rows, half, out)
    }
}

/// A scalar field over `extent`, x fastest.
pub struct Field<'a, T = f32> {
    pub values: &'a [T],
    pub extent: Extent,
    pub sy: usize,
    pub sz: usize,
}

impl<T> Clone for Field<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Field<'_, T> {}

impl<'a, T> Field<'a, T> {
    pub fn new(values: &'a [T], extent: Extent) -> Field<'a, T> {
        let s = extent.strides();
        Field {
            values,
            extent,
            sy: s[1],
            sz: s[2],
        }
    }

    #[inline(always)]
    pub fn offset(&self, p: [i64; 3]) -> usize {
        self.extent.offset_of(p)
    }

    #[inline]
    fn strides(&self) -> [usize; 3] {
        [1, self.sy, self.sz]
    }
}

/// Physical derivative coefficients for a spacing.
#[derive(Clone, Copy, Debug)]
pub struct Steps {
    /// `1/(2 s_i)`: central differences.
    pub half: [f64; 3],
    /// `1/(12 s_i)`: fourth-order central differences.
    pub twelfth: [f64; 3],
    /// `1/(4 s_i s_j)`: central differences of central differences.
    pub quarter: [[f64; 3]; 3],
}

impl Steps {
    pub fn new(spacing: [f64; 3]) -> Steps {
        Steps {
            half: spacing.map(|s| 0.5 / s),
            twelfth: spacing.map(|s| 1.0 / (12.0 * s)),
            quarter: std::array::from_fn(|i| {
                std::array::from_fn(|j| 0.25 / (spacing[i] * spacing[j]))
            }),
        }
    }
}

/// Planes of the gradient held at a time: the widest stencil on `g` (Catmull-Rom, the blur
/// profile) reads `v ± 2` ([`super::CUBIC_RADIUS`]).
pub const RING: usize = 5;

/// The gradient by central differences on the planes (`z` = const) of a region, computed
/// plane by plane in increasing `z`; the last [`RING`] planes are kept, in a ring, as three
/// component arrays. A brick's sweep thus stays in cache (five planes of a 128² core are
/// about 1 MB) where the whole region's gradient would not.
#[derive(Default)]
pub struct GradientRing {
    region: Option<Extent>,
    nx: usize,
    plane: usize,
    gx: Vec<f32>,
    gy: Vec<f32>,
    gz: Vec<f32>,
    /// One row's `|g|²`.
    m2: Vec<f32>,
    /// The planes held: `[lo, hi)`, global `z`, at most [`RING`] of them.
    lo: i64,
    hi: i64,
}

/// What [`GradientRing::push_plane`] looks for in a plane of the core.
pub struct Scan<'a> {
    pub core: &'a Extent,
    /// Core voxels with `|g|² > floor2` are candidates.
    pub floor2: f32,
    /// Where their positions go, in x-fastest order.
    pub candidates: &'a mut Vec<u32>,
    /// With a histogram, every core voxel's `|g|²` is counted.
    pub hist: Option<&'a mut super::sigma::GradientHistogram>,
}

impl GradientRing {
    /// Starts over on `region` (the planes are computed by [`GradientRing::push_plane`]).
    pub fn reset(&mut self, region: Extent) {
        let s = region.shape().map(|s| s as usize);
        self.nx = s[0];
        self.plane = s[0] * s[1];
        let len = RING * self.plane;
        // Every entry read is written first: no need to clear what is reused.
        for v in [&mut self.gx, &mut self.gy, &mut self.gz] {
            if v.len() < len {
                v.resize(len, 0.0);
            }
        }
        self.region = Some(region);
        self.lo = region.min[2];
        self.hi = region.min[2];
    }

    fn region(&self) -> Extent {
        self.region.unwrap_or(Extent::new([0; 3], [0; 3]))
    }

    /// The next plane to compute.
    pub fn next_plane(&self) -> i64 {
        self.hi
    }

    /// Whether planes `[z0, z1)` are all held.
    pub fn holds(&self, z0: i64, z1: i64) -> bool {
        self.lo <= z0 && z1 <= self.hi
    }

    /// The start of plane `z`'s slot in the component arrays.
    #[inline]
    fn slot(&self, z: i64) -> usize {
        ((z - self.region().min[2]) as usize % RING) * self.plane
    }

    /// The voxels of a row of the region (what in-plane offsets count rows by).
    #[inline]
    pub fn row_length(&self) -> u32 {
        self.nx as u32
    }

    /// Offset of `(x, y)` within a plane.
    #[inline]
    pub fn in_plane(&self, x: i64, y: i64) -> u32 {
        let r = self.region();
        ((x - r.min[0]) as usize + self.nx * (y - r.min[1]) as usize) as u32
    }

    /// Makes plane `z` the next to compute, unless it is held or next already: planes
    /// skipped over are not computed, and the ring starts over if `z` lies below it.
    pub fn seek(&mut self, z: i64) {
        if z < self.lo || z > self.hi {
            self.lo = z;
            self.hi = z;
        }
    }

    /// Computes the next plane from `field` (which must hold the region grown by one voxel),
    /// `half` the central-difference coefficients `1/(2 s_i)`; with `scan`, in a plane of its
    /// core, lists the candidates (and counts the histogram). The only per-voxel work of
    /// Step 1.
    pub fn push_plane<T: Sample>(&mut self, field: &Field<T>, half: [f32; 3], scan: Option<Scan>) {
        self.push(field, half, scan, None);
    }

    fn push<T: Sample>(
        &mut self,
        field: &Field<T>,
        half: [f32; 3],
        mut scan: Option<Scan>,
        rows: Option<&[bool]>,
    ) {
        let region = self.region();
        let z = self.hi;
        debug_assert!(z < region.max[2]);
        debug_assert!(field.extent.contains_extent(&region.pad_by([1, 1, 1])));
        let nx = self.nx;
        let (sy, sz) = (field.sy, field.sz);
        let f = field.values;
        let base = self.slot(z);
        let scan_rows = scan
            .as_ref()
            .filter(|s| z >= s.core.min[2] && z < s.core.max[2])
            .map(|s| {
                (
                    s.core.min[1],
                    s.core.max[1],
                    (s.core.min[0] - region.min[0]) as usize,
                    (s.core.max[0] - region.min[0]) as usize,
                )
            });
        self.m2.resize(nx, 0.0);
        let m2_row = &mut self.m2;
        for (row, y) in (region.min[1]..region.max[1]).enumerate() {
            if rows.is_some_and(|r| !r[row]) {
                continue;
            }
            let i0 = field.offset([region.min[0], y, z]);
            let xm = &f[i0 - 1..i0 - 1 + nx];
            let xp = &f[i0 + 1..i0 + 1 + nx];
            let ym = &f[i0 - sy..i0 - sy + nx];
            let yp = &f[i0 + sy..i0 + sy + nx];
            let zm = &f[i0 - sz..i0 - sz + nx];
            let zp = &f[i0 + sz..i0 + sz + nx];
            let o0 = base + row * nx;
            let gx = &mut self.gx[o0..o0 + nx];
            let gy = &mut self.gy[o0..o0 + nx];
            let gz = &mut self.gz[o0..o0 + nx];
            T::gradient_row([xm, xp, ym, yp, zm, zp], half, [gx, gy, gz]);
            let (Some((y0, y1, cx0, cx1)), Some(s)) = (scan_rows, scan.as_mut()) else {
                continue;
            };
            if y < y0 || y >= y1 {
                continue;
            }
            let (gx, gy, gz) = (&gx[cx0..cx1], &gy[cx0..cx1], &gz[cx0..cx1]);
            let m2 = &mut m2_row[..cx1 - cx0];
            magnitude_row([gx, gy, gz], m2);
            // The candidates' ring offsets follow from their place in the row.
            candidates_row(m2, s.floor2, (row * nx + cx0) as u32, s.candidates);
            if let Some(h) = s.hist.as_deref_mut() {
                for &m in m2.iter() {
                    h.add_squared(m);
                }
            }
        }
        self.hi = z + 1;
        self.lo = self.lo.max(self.hi - RING as i64);
    }

    /// [`Self::push_plane`] without a scan, computing only the rows `r` (counted from the
    /// region's first) with `rows[r]`: the others keep stale values, which the caller must
    /// not read.
    pub fn push_plane_rows<T: Sample>(&mut self, field: &Field<T>, half: [f32; 3], rows: &[bool]) {
        self.push(field, half, None, Some(rows));
    }

    /// The slots of planes `z − 2 ..= z + 2` (clamped to the region), for [`Self::around`].
    #[inline]
    pub fn planes(&self, z: i64) -> [usize; RING] {
        let r = self.region();
        std::array::from_fn(|k| self.slot((z + k as i64 - 2).clamp(r.min[2], r.max[2] - 1)))
    }

    /// The gradient around the voxel at in-plane offset `q` of the plane whose
    /// [`Self::planes`] are given; the planes a caller reads (`z ± 1` for trilinear
    /// interpolation, `z ± 2` for Catmull-Rom and the blur profile) must be held.
    #[inline]
    pub fn around(&self, planes: &[usize; RING], q: u32) -> Around<'_> {
        Around {
            gx: &self.gx,
            gy: &self.gy,
            gz: &self.gz,
            plane: planes.map(|p| p + q as usize),
            sy: self.nx,
        }
    }
}

/// Central differences along a row: `g_i = (f(x + e_i) − f(x − e_i)) · half_i`, `rows` the
/// field rows at `x ∓ e_x, y ∓ 1, z ∓ 1`, each sample converted to f32 (exactly) as it is
/// read.
#[inline(always)]
fn central_differences<T: Sample>(rows: [&[T]; 6], half: [f32; 3], out: [&mut [f32]; 3]) {
    let [xm, xp, ym, yp, zm, zp] = rows;
    let [gx, gy, gz] = out;
    let n = gx.len();
    let (xm, xp, ym, yp, zm, zp) = (&xm[..n], &xp[..n], &ym[..n], &yp[..n], &zm[..n], &zp[..n]);
    let (gy, gz) = (&mut gy[..n], &mut gz[..n]);
    for x in 0..n {
        gx[x] = (xp[x].f32() - xm[x].f32()) * half[0];
        gy[x] = (yp[x].f32() - ym[x].f32()) * half[1];
        gz[x] = (zp[x].f32() - zm[x].f32()) * half[2];
    }
}

crate::simd::kernel! {
    /// [`central_differences`] on f32 rows. Compiled for AVX2 too, chosen at run time (the
    /// same IEEE operations, so the same bits; likewise [`gradient_row_u16`],
    /// [`magnitude_row`] and [`candidates_row`]).
    fn gradient_row(rows: [&[f32]; 6], half: [f32; 3], out: [&mut [f32]; 3]) {
        central_differences(rows, half, out)
    }
}

crate::simd::kernel! {
    /// [`central_differences`] on a volume's own 16-bit samples.
    fn gradient_row_u16(rows: [&[u16]; 6], half: [f32; 3], out: [&mut [f32]; 3]) {
        central_differences(rows, half, out)
    }
}

crate::simd::kernel! {
    /// `|g|²` along a row.
    fn magnitude_row(g: [&[f32]; 3], m2: &mut [f32]) {
        let n = m2.len();
        let (gx, gy, gz) = (&g[0][..n], &g[1][..n], &g[2][..n]);
        for x in 0..n {
            m2[x] = gx[x] * gx[x] + gy[x] * gy[x] + gz[x] * gz[x];
        }
    }
}

/// The ring offsets `q0 + i` of the voxels `i` of a row with `|g|² > floor2` (`m2`), in
/// order: with AVX2, eight voxels to a compare whose mask picks, from a table, the
/// permutation that packs the offsets to the left, stored eight at a time (most voxels of a
/// CT volume lie inside materials; most candidates come in runs along an edge). The same
/// list either way.
#[inline]
pub fn candidates_row(m2: &[f32], floor2: f32, q0: u32, out: &mut Vec<u32>) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU has AVX2.
        unsafe { candidates_avx2(m2, floor2, q0, out) };
        return;
    }
    candidates_portable(m2, floor2, q0, out);
}

/// [`candidates_row`] lane by lane, eight voxels to a test (a test per voxel would be
/// noise to the branch predictor inside materials).
fn candidates_portable(m2: &[f32], floor2: f32, q0: u32, out: &mut Vec<u32>) {
    let mut chunks = m2.chunks_exact(8);
    for (c, chunk) in (&mut chunks).enumerate() {
        if chunk.iter().fold(false, |any, &m| any | (m > floor2)) {
            for (j, &m) in chunk.iter().enumerate() {
                if m > floor2 {
                    out.push(q0 + (c * 8 + j) as u32);
                }
            }
        }
    }
    let rest = m2.len() - chunks.remainder().len();
    for (j, &m) in chunks.remainder().iter().enumerate() {
        if m > floor2 {
            out.push(q0 + (rest + j) as u32);
        }
    }
}

/// For each 8-bit mask, the lanes set in it, in order, then zeros.
const LEFT_PACK: [[u8; 8]; 256] = {
    let mut t = [[0u8; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut n, mut lane) = (0, 0);
        while lane < 8 {
            if mask & (1 << lane) != 0 {
                t[mask][n] = lane as u8;
                n += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
};

/// [`candidates_row`] with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn candidates_avx2(m2: &[f32], floor2: f32, q0: u32, out: &mut Vec<u32>) {
    use std::arch::x86_64::*;
    // At most one offset per voxel: the stores below stay within the capacity.
    out.reserve(m2.len());
    let floor = _mm256_set1_ps(floor2);
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let mut chunks = m2.chunks_exact(8);
    for (c, chunk) in (&mut chunks).enumerate() {
        // SAFETY: `chunk` is eight f32.
        let v = unsafe { _mm256_loadu_ps(chunk.as_ptr()) };
        let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(v, floor)) as usize;
        if mask == 0 {
            continue;
        }
        // SAFETY: a table row is eight bytes, the 64 bits loaded.
        let pick = unsafe { _mm_loadl_epi64(LEFT_PACK[mask].as_ptr() as *const __m128i) };
        let q = _mm256_add_epi32(
            _mm256_set1_epi32((q0 + (c * 8) as u32) as i32),
            _mm256_permutevar8x32_epi32(lanes, _mm256_cvtepu8_epi32(pick)),
        );
        let len = out.len();
        // SAFETY: `len + 8 ≤ capacity`: `len` is at most the length before this row plus
        // `8c`, the capacity at least that length plus `m2.len() ≥ 8(c + 1)`; the lanes
        // past the `popcount(mask)` kept are written but not counted in the length.
        unsafe {
            _mm256_storeu_si256(out.as_mut_ptr().add(len) as *mut __m256i, q);
            out.set_len(len + mask.count_ones() as usize);
        }
    }
    let rest = m2.len() - chunks.remainder().len();
    candidates_portable(chunks.remainder(), floor2, q0 + rest as u32, out);
}

/// The gradient around one voxel `v` of a [`GradientRing`]: offsets of `v + (0, 0, dz)` for
/// `dz = −2..=2`.
#[derive(Clone, Copy)]
pub struct Around<'a> {
    pub gx: &'a [f32],
    pub gy: &'a [f32],
    pub gz: &'a [f32],
    pub plane: [usize; RING],
    pub sy: usize,
}

impl Around<'_> {
    /// The array offset of `v + d`, `d` within ±2 on z.
    #[inline(always)]
    pub fn offset(&self, d: [isize; 3]) -> usize {
        (self.plane[(d[2] + 2) as usize] as isize + d[0] + d[1] * self.sy as isize) as usize
    }

    /// The array offset of `v + q + d`, `q` an in-plane offset (this the gradient around
    /// the plane's origin).
    #[inline(always)]
    pub fn offset_from(&self, q: u32, d: [isize; 3]) -> usize {
        ((self.plane[(d[2] + 2) as usize] + q as usize) as isize + d[0] + d[1] * self.sy as isize)
            as usize
    }

    /// `g(v + d)`.
    #[inline]
    pub fn at(&self, d: [isize; 3]) -> [f64; 3] {
        let o = self.offset(d);
        [self.gx[o] as f64, self.gy[o] as f64, self.gz[o] as f64]
    }

    /// `g` at the voxel of in-plane offset `q` of the plane this is around.
    #[inline]
    pub fn at_from(&self, q: u32) -> [f64; 3] {
        let o = self.offset_from(q, [0, 0, 0]);
        [self.gx[o] as f64, self.gy[o] as f64, self.gz[o] as f64]
    }

    /// `|g(v + d)|`.
    #[inline]
    pub fn norm(&self, d: [isize; 3]) -> f64 {
        let g = self.at(d);
        (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt()
    }
}

/// The gradient by central differences at field offset `o` (f64).
#[inline]
pub fn gradient_at<T: Sample>(field: &Field<T>, o: usize, steps: &Steps) -> [f64; 3] {
    let f = field.values;
    let st = field.strides();
    std::array::from_fn(|i| (f[o + st[i]].f64() - f[o - st[i]].f64()) * steps.half[i])
}

/// `φ = eᵀHe` at field offset `o`, with `g` and `H = ∇g` by central differences (stencil
/// radius 2); 0 where `g = 0`.
pub fn phi_at<T: Sample>(field: &Field<T>, o: usize, steps: &Steps) -> f64 {
    let f = field.values;
    let st = field.strides();
    let v = |i: usize| f[i].f64();
    let g = gradient_at(field, o, steps);
    let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
    if g2 == 0.0 {
        return 0.0;
    }
    let mut h = [[0.0f64; 3]; 3];
    for i in 0..3 {
        let s = st[i];
        h[i][i] = (v(o + 2 * s) - 2.0 * v(o) + v(o - 2 * s)) * steps.quarter[i][i];
        for j in i + 1..3 {
            let t = st[j];
            h[i][j] =
                (v(o + s + t) - v(o + s - t) - v(o - s + t) + v(o - s - t)) * steps.quarter[i][j];
        }
    }
    let q = g[0] * g[0] * h[0][0]
        + g[1] * g[1] * h[1][1]
        + g[2] * g[2] * h[2][2]
        + 2.0 * (g[0] * g[1] * h[0][1] + g[0] * g[2] * h[0][2] + g[1] * g[2] * h[1][2]);
    q / g2
}

/// The gradient by fourth-order central differences at field offset `o` (stencil radius 2).
#[inline(always)]
pub fn gradient4_at<T: Sample>(field: &Field<T>, o: usize, steps: &Steps) -> [f64; 3] {
    let f = field.values;
    let st = field.strides();
    // A loop rather than `array::from_fn`, whose closure is not always inlined here (eight
    // corners a point).
    let mut g = [0.0f64; 3];
    for i in 0..3 {
        let s = st[i];
        let (m2, m1, p1, p2) = (
            f[o - 2 * s].f64(),
            f[o - s].f64(),
            f[o + s].f64(),
            f[o + 2 * s].f64(),
        );
        g[i] = (m2 - p2 + 8.0 * (p1 - m1)) * steps.twelfth[i];
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quadratic field: central differences and its Hessian are exact.
    fn quadratic(p: [i64; 3], s: [f64; 3]) -> f32 {
        let x = p.map(|c| c as f64);
        let (x, y, z) = (x[0] * s[0], x[1] * s[1], x[2] * s[2]);
        (3.0 * x + 2.0 * y - z + 0.5 * x * x - 0.25 * y * y + 0.1 * z * z + 0.3 * x * y
            - 0.2 * y * z
            + 0.05 * x * z) as f32
    }

    #[test]
    fn derivatives_are_exact_on_a_quadratic_in_physical_units() {
        let s = [0.5, 1.0, 2.0];
        let ext = Extent::new([-3, -3, -3], [4, 4, 4]);
        let vals: Vec<f32> = ext.points().map(|p| quadratic(p, s)).collect();
        let field = Field::new(&vals, ext);
        let steps = Steps::new(s);
        let p = [1i64, -1, 0];
        let o = field.offset(p);
        let (x, y, z) = (p[0] as f64 * s[0], p[1] as f64 * s[1], p[2] as f64 * s[2]);
        let g = [
            3.0 + x + 0.3 * y + 0.05 * z,
            2.0 - 0.5 * y + 0.3 * x - 0.2 * z,
            -1.0 + 0.2 * z - 0.2 * y + 0.05 * x,
        ];
        let g2 = gradient_at(&field, o, &steps);
        let g4 = gradient4_at(&field, o, &steps);
        for i in 0..3 {
            assert!((g2[i] - g[i]).abs() < 1e-5, "g2 {i}");
            assert!((g4[i] - g[i]).abs() < 1e-5, "g4 {i}");
        }
        let h = [[1.0, 0.3, 0.05], [0.3, -0.5, -0.2], [0.05, -0.2, 0.2]];
        let n2 = g.iter().map(|a| a * a).sum::<f64>();
        let mut want = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                want += g[i] * h[i][j] * g[j];
            }
        }
        assert!((phi_at(&field, o, &steps) - want / n2).abs() < 1e-5);
    }

    #[test]
    fn the_candidate_scan_lists_every_voxel_above_the_floor_in_order() {
        // Rows of every length up to three chunks and a remainder, values hashed so that
        // every mask of eight occurs, with NaN (never a candidate) and exact ties.
        let value = |i: u64| -> f32 {
            let h = super::super::mix(i) >> 40;
            match h % 11 {
                0 => f32::NAN,
                1 => 5.0,
                _ => (h % 1000) as f32 / 100.0,
            }
        };
        let mut masks = [false; 256];
        for len in 0..=29usize {
            for start in [0u64, 1000, 77_777].map(|s| s + 100 * len as u64) {
                let m2: Vec<f32> = (0..len as u64).map(|i| value(start + i)).collect();
                for chunk in m2.chunks_exact(8) {
                    let mask = chunk
                        .iter()
                        .enumerate()
                        .fold(0, |k, (j, &m)| k | (usize::from(m > 5.0) << j));
                    masks[mask] = true;
                }
                let want: Vec<u32> = (0..len)
                    .filter(|&i| m2[i] > 5.0)
                    .map(|i| 40 + i as u32)
                    .collect();
                // What the list held before stays; the row's offsets follow.
                let mut fast = vec![7u32, 9];
                candidates_row(&m2, 5.0, 40, &mut fast);
                let mut portable = vec![7u32, 9];
                candidates_portable(&m2, 5.0, 40, &mut portable);
                assert_eq!(&fast[..2], &[7, 9]);
                assert_eq!(&fast[2..], &want[..], "length {len}");
                assert_eq!(portable, fast, "length {len}");
            }
        }
        // The 126 chunks of distinct values cover a good share of the 256 masks.
        let seen = masks.iter().filter(|&&m| m).count();
        assert!(seen > 60, "{seen} masks");
    }

    #[test]
    fn ring_planes_match_the_pointwise_gradient_and_list_candidates_in_order() {
        let s = [1.0, 0.7, 1.3];
        let ext = Extent::new([0, 0, 0], [11, 10, 12]);
        let vals: Vec<f32> = ext
            .points()
            .map(|p| ((p[0] * 5 + p[1] * 11 + p[2] * 3).rem_euclid(7)) as f32)
            .collect();
        let field = Field::new(&vals, ext);
        let core = Extent::new([3, 3, 3], [8, 7, 9]);
        let region = core.pad_by([2, 2, 2]);
        let steps = Steps::new(s);
        let half = steps.half.map(|h| h as f32);
        let floor: f32 = 3.0;
        let mut ring = GradientRing::default();
        ring.reset(region);
        let mut hist = crate::stage::edges::sigma::GradientHistogram::default();
        let (mut got, mut want) = (Vec::new(), Vec::new());
        // `g(v + d)` through the ring against central differences at every |d| ≤ 2 held.
        let check_around = |ring: &GradientRing, z: i64| {
            let planes = ring.planes(z);
            for y in core.min[1]..core.max[1] {
                for x in core.min[0]..core.max[0] {
                    let g = ring.around(&planes, ring.in_plane(x, y));
                    for d in Extent::new([-2, -2, -2], [3, 3, 3]).points() {
                        let p = [x + d[0], y + d[1], z + d[2]];
                        let w = gradient_at(&field, field.offset(p), &steps);
                        let d = d.map(|c| c as isize);
                        for (a, b) in g.at(d).iter().zip(w) {
                            assert!((a - b).abs() < 1e-5, "{p:?}");
                        }
                    }
                }
            }
        };
        for z in region.min[2]..region.max[2] {
            let mut cand = Vec::new();
            ring.push_plane(
                &field,
                half,
                Some(Scan {
                    core: &core,
                    floor2: floor * floor,
                    candidates: &mut cand,
                    hist: Some(&mut hist),
                }),
            );
            let nx = ring.row_length();
            got.extend(cand.iter().map(|&q| {
                let (x, y) = (
                    region.min[0] + (q % nx) as i64,
                    region.min[1] + (q / nx) as i64,
                );
                (x, y, z, q)
            }));
            for y in core.min[1]..core.max[1] {
                for x in core.min[0]..core.max[0] {
                    let g = gradient_at(&field, field.offset([x, y, z]), &steps);
                    if core.contains([x, y, z])
                        && (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() > floor as f64
                    {
                        want.push((x, y, z, ring.in_plane(x, y)));
                    }
                }
            }
            if z >= core.min[2] + 2 && z < core.max[2] + 2 {
                assert!(ring.holds(z - 4, z + 1));
                check_around(&ring, z - 2);
            }
        }
        assert!(!want.is_empty() && want.len() < core.len() as usize);
        assert_eq!(got, want);
        assert_eq!(hist.total(), core.len());
        // Back to the middle of the region: the ring starts over there.
        let z = core.min[2] + 2;
        ring.seek(z - 2);
        assert!(!ring.holds(z - 2, z + 3));
        while ring.next_plane() < z + 3 {
            ring.push_plane(&field, half, None);
        }
        assert!(ring.holds(z - 2, z + 3));
        check_around(&ring, z);
    }
}
