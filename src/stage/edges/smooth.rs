//! Pre-smoothing for noisy scans (`--smooth SIGMA`): a separable Gaussian of width σ voxels
//! on every axis, truncated at [`SMOOTH_TRUNCATION`]·σ, whose radius joins the halo. It
//! shapes Step 1 only — which maxima of `|g|` are kept, and their normals; the offset-points,
//! the step fits and the thin parts read the unsmoothed data.
//!
//! **Its width by default** ([`auto_width`]). The noise a reconstruction leaves, against the
//! smallest contrast between two materials, decides: with `r = s/min|Δm|` (`s` the noise of
//! one voxel, from the median `|g|` of the unsmoothed survey's first slabs), no smoothing
//! below [`AUTO_FROM`], [`AUTO_WIDTH`] from [`AUTO_FULL`] up, linear in between (and none
//! where that is under [`AUTO_MIN`]). At `r` of 5–14 % (filtered back-projections at
//! I0 = 10³) the normals of the unsmoothed gradient tilt the step fits' lines, and noise
//! maxima join the edges, more than the noise moves ISO50's level crossings; at `r` of
//! 1–2 % smoothing only widens the field (and a thin part's profile in it) for nothing.
//! On the FBP scans of `tests/data/scans/`, median vertex error with and without it:
//! air|plastic at I0 = 10³ 0.119 / 0.136 voxel (ISO50 0.129), air|aluminium 0.091 / 0.108
//! (0.102), plastic|aluminium 0.173 / 0.213 (0.176) with label accuracy 99.70 / 96.94 %
//! (99.21 %) and spurious area 0.02 / 1.05 % (0.02 %), and at I0 = 10⁴ 0.059 / 0.069
//! (0.062).
//!
//! Each pass sums its taps in one fixed order per output voxel, so a smoothed value is the
//! same whichever brick computes it — the condition for bit-identical edge-points
//! (METHOD.md "Bricks").

use crate::grid::Extent;

/// The kernel is cut at this many σ (the dropped mass is below 10⁻⁴).
pub const SMOOTH_TRUNCATION: f64 = 4.0;

/// The noise share `r` of the smallest contrast below which nothing is smoothed.
pub const AUTO_FROM: f64 = 0.02;
/// ... and from which [`AUTO_WIDTH`] is.
pub const AUTO_FULL: f64 = 0.04;
/// The widest smoothing chosen by default (voxels).
pub const AUTO_WIDTH: f64 = 0.7;
/// The narrowest (voxels): below it, none.
pub const AUTO_MIN: f64 = 0.3;

/// The pre-smoothing chosen for noise `noise` per voxel against the smallest contrast
/// `contrast` between two materials (both CT values): `None` where there is no noise to
/// speak of.
pub fn auto_width(noise: f64, contrast: f64) -> Option<f64> {
    if !(noise > 0.0 && contrast > 0.0) {
        return None;
    }
    let r = noise / contrast;
    let w = AUTO_WIDTH * ((r - AUTO_FROM) / (AUTO_FULL - AUTO_FROM)).clamp(0.0, 1.0);
    // A narrower kernel is all but a single tap (its neighbours' weights under 0.4 %):
    // none is as good and costs nothing.
    (w >= AUTO_MIN).then_some(w)
}

/// Stencil radius (voxels) of the smoothing of width `sigma` voxels.
pub fn smooth_radius(sigma: f64) -> u64 {
    (SMOOTH_TRUNCATION * sigma).ceil() as u64
}

/// Normalised taps `w_{−r} … w_r`.
pub fn gaussian_weights(sigma: f64) -> Vec<f32> {
    let r = smooth_radius(sigma) as i64;
    let raw: Vec<f64> = (-r..=r)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|w| (w / sum) as f32).collect()
}

/// Smooths `samples` (laid out over `sample`) into `out`, laid out over `target`; `sample`
/// must contain `target` grown by the radius. `tmp_a`, `tmp_b` are reused scratch.
pub(super) fn smooth<T: super::derivatives::Sample>(
    samples: &[T],
    sample: &Extent,
    target: &Extent,
    weights: &[f32],
    tmp_a: &mut Vec<f32>,
    tmp_b: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    let r = (weights.len() / 2) as i64;
    let nx = target.shape()[0] as usize;
    // Pass x: over the target's x range, on rows grown by r in y and z.
    let a = Extent::new(
        [target.min[0], target.min[1] - r, target.min[2] - r],
        [target.max[0], target.max[1] + r, target.max[2] + r],
    );
    debug_assert!(sample.contains_extent(&a.pad_by([r as u64, 0, 0])));
    reset(tmp_a, a.len() as usize);
    let mut row = 0;
    for z in a.min[2]..a.max[2] {
        for y in a.min[1]..a.max[1] {
            let base = sample.offset_of([target.min[0] - r, y, z]);
            let dst = &mut tmp_a[row * nx..(row + 1) * nx];
            for (k, &w) in weights.iter().enumerate() {
                let src = &samples[base + k..base + k + nx];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d += w * s.f32();
                }
            }
            row += 1;
        }
    }
    // Pass y: rows grown by r in z.
    let b = Extent::new(
        [target.min[0], target.min[1], target.min[2] - r],
        [target.max[0], target.max[1], target.max[2] + r],
    );
    reset(tmp_b, b.len() as usize);
    let ay = a.shape()[1] as usize;
    let mut row = 0;
    for z in b.min[2]..b.max[2] {
        for y in b.min[1]..b.max[1] {
            let dst = &mut tmp_b[row * nx..(row + 1) * nx];
            for (k, &w) in weights.iter().enumerate() {
                let src_row = (y - r + k as i64 - a.min[1]) as usize + ay * (z - a.min[2]) as usize;
                let src = &tmp_a[src_row * nx..(src_row + 1) * nx];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d += w * s;
                }
            }
            row += 1;
        }
    }
    // Pass z: the target.
    reset(out, target.len() as usize);
    let by = b.shape()[1] as usize;
    let mut row = 0;
    for z in target.min[2]..target.max[2] {
        for y in target.min[1]..target.max[1] {
            let dst = &mut out[row * nx..(row + 1) * nx];
            for (k, &w) in weights.iter().enumerate() {
                let src_row = (y - b.min[1]) as usize + by * (z - r + k as i64 - b.min[2]) as usize;
                let src = &tmp_b[src_row * nx..(src_row + 1) * nx];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d += w * s;
                }
            }
            row += 1;
        }
    }
}

fn reset(v: &mut Vec<f32>, len: usize) {
    v.clear();
    v.resize(len, 0.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_width_follows_the_noise_share_of_the_contrast() {
        let c = 7000.0;
        assert_eq!(auto_width(0.0, c), None);
        assert_eq!(auto_width(100.0, 0.0), None);
        assert_eq!(auto_width(0.015 * c, c), None);
        assert_eq!(auto_width(AUTO_FROM * c, c), None);
        let half = auto_width(0.5 * (AUTO_FROM + AUTO_FULL) * c, c).unwrap();
        assert!((half - 0.5 * AUTO_WIDTH).abs() < 1e-12, "{half}");
        assert_eq!(auto_width(AUTO_FULL * c, c), Some(AUTO_WIDTH));
        assert_eq!(auto_width(0.3 * c, c), Some(AUTO_WIDTH));
        // Rising with the noise.
        let w: Vec<f64> = (0..50)
            .map(|k| auto_width(k as f64 * 0.001 * c, c).unwrap_or(0.0))
            .collect();
        assert!(w.windows(2).all(|p| p[0] <= p[1]), "{w:?}");
    }

    #[test]
    fn weights_are_normalised_symmetric_gaussian_taps() {
        let w = gaussian_weights(1.3);
        assert_eq!(w.len(), 2 * smooth_radius(1.3) as usize + 1);
        assert!((w.iter().map(|&x| x as f64).sum::<f64>() - 1.0).abs() < 1e-6);
        for k in 0..w.len() / 2 {
            assert_eq!(w[k], w[w.len() - 1 - k]);
        }
        let r = w.len() / 2;
        let ratio = w[r + 1] as f64 / w[r] as f64;
        assert!((ratio - (-1.0 / (2.0 * 1.3 * 1.3f64)).exp()).abs() < 1e-6);
    }

    #[test]
    fn separable_passes_equal_the_direct_3d_sum() {
        let sample = Extent::new([-4, -3, -5], [9, 8, 7]);
        let vals: Vec<f32> = sample
            .points()
            .map(|p| ((p[0] * 7 + p[1] * 13 + p[2] * 29).rem_euclid(17)) as f32)
            .collect();
        let sigma = 0.6;
        let w = gaussian_weights(sigma);
        let r = (w.len() / 2) as i64;
        let target = Extent::new([-4 + r, -3 + r, -5 + r], [9 - r, 8 - r, 7 - r]);
        let (mut a, mut b, mut out) = (Vec::new(), Vec::new(), Vec::new());
        smooth(&vals, &sample, &target, &w, &mut a, &mut b, &mut out);
        for (n, p) in target.points().enumerate() {
            let mut want = 0.0f64;
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        let q = [p[0] + dx, p[1] + dy, p[2] + dz];
                        want += w[(dx + r) as usize] as f64
                            * w[(dy + r) as usize] as f64
                            * w[(dz + r) as usize] as f64
                            * vals[sample.offset_of(q)] as f64;
                    }
                }
            }
            assert!((out[n] as f64 - want).abs() < 1e-4, "{p:?}");
        }
    }
}
