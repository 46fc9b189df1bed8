//! What the benches share: CPU clocks, and the row kernel of the plain gradient-magnitude
//! pass that Step 1's speed is compared against.
// Each bench is its own crate and uses only some of these.
#![allow(dead_code)]

use ctmesh::grid::Extent;

/// CPU time (s) of `clock`: `libc::CLOCK_THREAD_CPUTIME_ID` or `CLOCK_PROCESS_CPUTIME_ID`.
/// The machine is shared, so wall time alone overstates the cost.
pub fn cpu_seconds_of(clock: libc::clockid_t) -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec to the valid pointer it is given.
    unsafe { libc::clock_gettime(clock, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// CPU time (s) of the calling thread.
pub fn cpu_seconds() -> f64 {
    cpu_seconds_of(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// The baseline's work on one core row `(y, z)` of a brick: `|g|` by central differences,
/// `half[a] = 1/(2·s_a)`, handed to `f(x offset in the row, |g|)`. `s` is laid out over
/// `sample`, which holds `core` grown by one voxel.
#[inline]
pub fn gradient_row(
    s: &[f32],
    sample: &Extent,
    core: &Extent,
    (y, z): (i64, i64),
    half: [f32; 3],
    mut f: impl FnMut(usize, f32),
) {
    let st = sample.strides();
    let nx = core.shape()[0] as usize;
    let i0 = sample.offset_of([core.min[0], y, z]);
    let (xm, xp) = (&s[i0 - 1..i0 - 1 + nx], &s[i0 + 1..i0 + 1 + nx]);
    let (ym, yp) = (
        &s[i0 - st[1]..i0 - st[1] + nx],
        &s[i0 + st[1]..i0 + st[1] + nx],
    );
    let (zm, zp) = (
        &s[i0 - st[2]..i0 - st[2] + nx],
        &s[i0 + st[2]..i0 + st[2] + nx],
    );
    for x in 0..nx {
        let gx = (xp[x] - xm[x]) * half[0];
        let gy = (yp[x] - ym[x]) * half[1];
        let gz = (zp[x] - zm[x]) * half[2];
        f(x, (gx * gx + gy * gy + gz * gz).sqrt());
    }
}
