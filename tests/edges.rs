//! Step 1 (METHOD.md) against analytic truth: blurred planes and spheres made here in closed
//! form, with an erf independent of the library's. Figures are printed with `eprintln!`
//! (run with `--nocapture` to see them); the asserted bounds are the issue's acceptance
//! criteria.

use ctmesh::grid::{BrickGrid, Extent, global_coord};
use ctmesh::pipeline::{BrickData, Driver, Progress, SampleForm};
use ctmesh::stage::edges::sigma::{BOX_VARIANCE, MAX_SIGMA_VOXELS};
use ctmesh::stage::edges::{
    BrickEdges, EdgeError, EdgeParams, EdgePoint, EdgeScratch, EdgeStats, GradientHistogram,
    Normals, Prune, Subvoxel, Thresholds, detect, detect_labelled, estimate_blur_from,
    estimation_floors, halo, noise_low, survey, thresholds,
};
use ctmesh::stage::hysteresis::{keep, local_components, resolve};
use ctmesh::volume::{DType, Samples, Volume, VolumeInfo};

// ---------------------------------------------------------------------------------------
// Truth: erf by its Maclaurin series (|x| < 2.5) and its continued fraction (beyond).

fn erf(x: f64) -> f64 {
    if x < 0.0 {
        return -erf(-x);
    }
    if x < 2.5 {
        let x2 = x * x;
        let (mut term, mut sum) = (x, x);
        for n in 1..200 {
            term *= -x2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        1.0 - erfc_cf(x)
    }
}

/// erfc(x) = e^{−x²}/√π · 1/(x + ½/(x + 1/(x + (3/2)/(x + …)))), for x ≥ 2.5.
fn erfc_cf(x: f64) -> f64 {
    let mut f = x;
    for k in (1..80).rev() {
        f = x + (k as f64 / 2.0) / f;
    }
    (-x * x).exp() / (std::f64::consts::PI.sqrt() * f)
}

fn phi(z: f64) -> f64 {
    0.5 * (1.0 + erf(z / std::f64::consts::SQRT_2))
}

#[test]
fn truth_erf_matches_tabulated_values() {
    for (x, want) in [
        (0.5, 0.520_499_877_813_046_5),
        (1.0, 0.842_700_792_949_714_9),
        (2.0, 0.995_322_265_018_952_7),
        (2.4, 0.999_311_486_103_355),
    ] {
        assert!((erf(x) - want).abs() < 1e-14, "erf({x})");
    }
    for (x, want) in [
        (3.0, 2.209_049_699_858_544_5e-5),
        (5.0, 1.537_459_794_428_034_7e-12),
    ] {
        assert!((erfc_cf(x) / want - 1.0).abs() < 1e-12, "erfc({x})");
    }
}

// ---------------------------------------------------------------------------------------
// Volumes.

struct Vol {
    info: VolumeInfo,
    values: Vec<f32>,
}

impl Vol {
    /// Point sampling of `f` at the voxel centres (voxel coordinates).
    fn from_fn(dims: [u64; 3], spacing: [f64; 3], f: impl Fn([f64; 3]) -> f64) -> Vol {
        let values = Extent::from_dims(dims)
            .points()
            .map(|p| f(p.map(|c| c as f64)) as f32)
            .collect();
        Vol {
            info: VolumeInfo {
                dims,
                dtype: DType::F32,
                spacing,
                origin: [0.0; 3],
            },
            values,
        }
    }

    fn dims(&self) -> [u64; 3] {
        self.info.dims
    }

    fn at(&self, p: [i64; 3]) -> f32 {
        let d = self.info.dims;
        let c: [i64; 3] = std::array::from_fn(|a| p[a].clamp(0, d[a] as i64 - 1));
        self.values[(c[0] as u64 + d[0] * (c[1] as u64 + d[1] * c[2] as u64)) as usize]
    }

    /// Adds zero-mean Gaussian noise of deviation `sd` from a seeded hash of each voxel.
    fn add_noise(&mut self, sd: f64, seed: u64) {
        for (i, v) in self.values.iter_mut().enumerate() {
            let u1 = (hash(seed ^ (2 * i as u64)) >> 11) as f64 / (1u64 << 53) as f64;
            let u2 = (hash(seed ^ (2 * i as u64 + 1)) >> 11) as f64 / (1u64 << 53) as f64;
            let g = (-2.0 * (1.0 - u1).ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
            *v += (sd * g) as f32;
        }
    }
}

impl Volume for Vol {
    fn info(&self) -> &VolumeInfo {
        &self.info
    }
    fn read_box(&self, ext: &Extent, out: &mut [f32]) {
        for (n, p) in ext.points().enumerate() {
            out[n] = self.at(p);
        }
    }
}

fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

const M0: f64 = 100.0;
const M1: f64 = 1100.0;

fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / l)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A plane `n·x = c` blurred by σ (point sampling): `m0` on the `n·x > c` side.
fn plane(dims: [u64; 3], n: [f64; 3], c: f64, sigma: f64) -> Vol {
    Vol::from_fn(dims, [1.0; 3], |x| {
        M0 + (M1 - M0) * phi((c - dot(n, x)) / sigma)
    })
}

/// A ball of radius `r0` (material `M1`) blurred by σ: the closed form at distance `r`.
fn blurred_ball(r: f64, r0: f64, sigma: f64) -> f64 {
    let r = r.max(1e-9);
    let s2 = sigma * std::f64::consts::SQRT_2;
    let a = 0.5 * (erf((r0 - r) / s2) + erf((r0 + r) / s2));
    let b = sigma / (r * (2.0 * std::f64::consts::PI).sqrt())
        * ((-(r0 - r).powi(2) / (2.0 * sigma * sigma)).exp()
            - (-(r0 + r).powi(2) / (2.0 * sigma * sigma)).exp());
    M0 + (M1 - M0) * (a - b)
}

fn sphere(dims: [u64; 3], centre: [f64; 3], r0: f64, sigma: f64) -> Vol {
    Vol::from_fn(dims, [1.0; 3], |x| {
        let d = [x[0] - centre[0], x[1] - centre[1], x[2] - centre[2]];
        blurred_ball(dot(d, d).sqrt(), r0, sigma)
    })
}

/// The same ball integrated over each voxel's box (partial volume) by 3×3×3-point
/// Gauss–Legendre quadrature; voxels farther than 4σ + 1 from the surface take the point
/// value (the box changes it by less than 10⁻⁴ of the contrast there).
fn sphere_box(dims: [u64; 3], centre: [f64; 3], r0: f64, sigma: f64) -> Vol {
    let gl = [
        (-0.387_298_334_620_741_7, 5.0 / 18.0),
        (0.0, 8.0 / 18.0),
        (0.387_298_334_620_741_7, 5.0 / 18.0),
    ];
    Vol::from_fn(dims, [1.0; 3], |x| {
        let d = [x[0] - centre[0], x[1] - centre[1], x[2] - centre[2]];
        let r = dot(d, d).sqrt();
        if (r - r0).abs() > 4.0 * sigma + 1.0 {
            return blurred_ball(r, r0, sigma);
        }
        let mut sum = 0.0;
        for (a, wa) in gl {
            for (b, wb) in gl {
                for (c, wc) in gl {
                    let q = [d[0] + a, d[1] + b, d[2] + c];
                    sum += wa * wb * wc * blurred_ball(dot(q, q).sqrt(), r0, sigma);
                }
            }
        }
        sum
    })
}

// ---------------------------------------------------------------------------------------
// Running the stage.

/// `detect` over every brick of `core` shape, in a plain sequential loop; points sorted by
/// global index (each brick's list must already be strictly increasing).
fn detect_all(
    vol: &Vol,
    core: [u64; 3],
    params: &EdgeParams,
    floor: f32,
) -> (Vec<EdgePoint>, EdgeStats) {
    let grid = BrickGrid::new(vol.dims(), core, halo(params));
    let mut scratch = EdgeScratch::default();
    let mut all = Vec::new();
    let mut stats = EdgeStats::default();
    for b in grid.bricks() {
        let mut s = vec![0.0; b.sample.len() as usize];
        vol.read_box(&b.sample, &mut s);
        let e = detect(
            Samples::F32(&s),
            &b.sample,
            &b.core,
            params,
            floor,
            &mut scratch,
        )
        .unwrap();
        assert!(
            e.points.windows(2).all(|w| w[0].index < w[1].index),
            "brick {} unsorted",
            b.index
        );
        for p in &e.points {
            assert!(b.core.contains(global_coord(vol.dims(), p.index)));
        }
        stats.candidates += e.stats.candidates;
        stats.maxima += e.stats.maxima;
        stats.pruned += e.stats.pruned;
        stats.fallbacks += e.stats.fallbacks;
        all.extend(e.points);
    }
    all.sort_by_key(|p| p.index);
    (all, stats)
}

/// The samples of every brick of `grid`.
fn brick_samples(vol: &Vol, grid: &BrickGrid) -> Vec<(Extent, Extent, Vec<f32>)> {
    grid.bricks()
        .map(|b| {
            let mut s = vec![0.0; b.sample.len() as usize];
            vol.read_box(&b.sample, &mut s);
            (b.sample, b.core, s)
        })
        .collect()
}

/// The full Step 1 on bricks of `core` shape, as the driver runs it: unless `rule` is given,
/// an estimation pass (floor = the blur floor, so only points that could be strong) and
/// [`estimate_blur`]; then the thresholds, the main pass with floor `T_low` (pruned if
/// `prune`), the hysteresis across bricks. Returns the kept points and σ.
fn step1_with(
    vol: &Vol,
    core: [u64; 3],
    params: &EdgeParams,
    rule: Option<Thresholds>,
    prune: bool,
) -> (Vec<EdgePoint>, f64) {
    let m = [M0, M1];
    let spacing = vol.info.spacing;
    let (_, blur_floor) = estimation_floors(&m, spacing).unwrap();
    let grid = BrickGrid::new(vol.dims(), core, halo(params));
    let data = brick_samples(vol, &grid);
    let mut scratch = EdgeScratch::default();
    // The survey pass: blur samples and the |g| histogram.
    let est = EdgeParams {
        blur_floor: blur_floor as f32,
        ..params.clone()
    };
    let mut samples = Vec::new();
    let mut hist = GradientHistogram::default();
    for (s, k, v) in &data {
        let sv = survey(Samples::F32(v), s, k, &est, &mut scratch).unwrap();
        samples.extend(sv.blur);
        hist.merge(&sv.histogram);
    }
    let (rule, sigma) = match rule {
        Some(r) => (r, f64::NAN),
        None => {
            let e = estimate_blur_from(&samples, &m, spacing)
                .unwrap()
                .0
                .expect("no blur estimate");
            (Thresholds::Blur { sigma: e.sigma }, e.sigma)
        }
    };
    let (hi, lo) = thresholds(&m, spacing, rule).unwrap();
    let lo = noise_low(lo, hi, &hist);
    let main = EdgeParams {
        prune: prune.then_some(Prune {
            t_low: lo,
            t_high: hi,
        }),
        blur_every: 0,
        ..params.clone()
    };
    let (bricks, locals, seams) = if prune {
        // The pruning's own components, checked against a fresh labelling of its points.
        let mut out = (Vec::new(), Vec::new(), Vec::new());
        for (s, k, v) in &data {
            let (b, l, seam) =
                detect_labelled(Samples::F32(v), s, k, &main, lo as f32, &mut scratch).unwrap();
            let (l2, seam2) = local_components(&b, lo, hi);
            assert_eq!(seam, seam2, "core {k:?}: seam");
            assert_eq!(l, l2, "core {k:?}: local components");
            let all = vec![true; seam.strong.len()];
            assert_eq!(l.kept_points(&all), l2.kept_points(&all), "core {k:?}");
            let none = vec![false; seam.strong.len()];
            assert_eq!(l.kept_points(&none), l2.kept_points(&none), "core {k:?}");
            out.0.push(b);
            out.1.push(l);
            out.2.push(seam);
        }
        out
    } else {
        let bricks: Vec<BrickEdges> = data
            .iter()
            .map(|(s, k, v)| detect(Samples::F32(v), s, k, &main, lo as f32, &mut scratch).unwrap())
            .collect();
        let (locals, seams): (Vec<_>, Vec<_>) =
            bricks.iter().map(|b| local_components(b, lo, hi)).unzip();
        (bricks, locals, seams)
    };
    let resolved = resolve(&grid, &seams).unwrap();
    let mut kept: Vec<EdgePoint> = bricks
        .iter()
        .zip(&locals)
        .zip(&resolved)
        .flat_map(|((b, l), r)| keep(b, l, r))
        .collect();
    kept.sort_by_key(|p| p.index);
    (kept, sigma)
}

fn step1(
    vol: &Vol,
    core: [u64; 3],
    params: &EdgeParams,
    rule: Option<Thresholds>,
) -> (Vec<EdgePoint>, f64) {
    step1_with(vol, core, params, rule, true)
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let a = a.map(|x| x as f64);
    dot(a, b).abs().min(1.0).acos().to_degrees()
}

fn interior(p: &EdgePoint, dims: [u64; 3], margin: f64) -> bool {
    (0..3).all(|a| p.p[a] >= margin && p.p[a] <= dims[a] as f64 - 1.0 - margin)
}

const PLANE_DIMS: [u64; 3] = [20, 20, 20];

/// Plane errors over several orientations and sub-voxel offsets: (position errors, normal
/// errors in degrees), points at least 5 voxels inside.
fn plane_errors(
    params: &EdgeParams,
    sigma: f64,
    noise: f64,
    smooth: Option<f64>,
    orientations: usize,
) -> (Vec<f64>, Vec<f64>, usize) {
    let dims = PLANE_DIMS;
    let normals = [
        [1.0, 0.3, 0.2],
        [0.5, 0.8, 0.3],
        [1.0, 1.0, 1.0],
        [0.2, 0.1, 1.0],
    ];
    let (mut pos, mut ang, mut far) = (Vec::new(), Vec::new(), 0);
    for (k, n) in normals.iter().take(orientations).enumerate() {
        let n = unit(*n);
        for off in [0.0, 0.25, 0.5, 0.75] {
            let c = dot(n, [9.5, 9.5, 9.5]) + off + 0.1 * k as f64;
            let mut vol = plane(dims, n, c, sigma);
            if noise > 0.0 {
                vol.add_noise(noise * (M1 - M0), 7 + k as u64);
            }
            let p = EdgeParams {
                smooth,
                ..params.clone()
            };
            let kept = if noise > 0.0 {
                step1(&vol, [12, 12, 12], &p, None).0
            } else {
                let (t, _) = thresholds(&[M0, M1], [1.0; 3], Thresholds::Blur { sigma }).unwrap();
                detect_all(&vol, [12, 12, 12], &p, (0.1 * t) as f32).0
            };
            for q in kept.iter().filter(|q| interior(q, dims, 5.0)) {
                let e = (dot(n, q.p) - c).abs();
                if e > 2.0 {
                    far += 1;
                    continue;
                }
                pos.push(e);
                ang.push(angle_deg(q.n, n));
            }
        }
    }
    (pos, ang, far)
}

// ---------------------------------------------------------------------------------------
// Accuracy.

#[test]
fn blurred_plane_default_numerics_reach_the_issue_accuracy_and_the_paper_numerics_are_measured() {
    let dims = PLANE_DIMS;
    let (mut pos, mut ang, far) = plane_errors(&EdgeParams::new(dims, [1.0; 3]), 1.0, 0.0, None, 4);
    let (mean_pos, p95_ang) = (mean(&pos), percentile(&mut ang, 0.95));
    let max_pos = percentile(&mut pos, 1.0);
    eprintln!(
        "plane σ=1, default: {} points, mean |position error| {mean_pos:.4} voxel (max {max_pos:.4}), p95 normal error {p95_ang:.3}°",
        pos.len()
    );
    assert_eq!(far, 0);
    assert!(pos.len() > 1200);
    assert!(mean_pos <= 0.02, "mean position error {mean_pos}");
    assert!(p95_ang <= 1.0, "p95 normal error {p95_ang}");

    let (pos_p, mut ang_p, _) = plane_errors(&EdgeParams::paper(dims, [1.0; 3]), 1.0, 0.0, None, 4);
    let (mean_p, p95_p) = (mean(&pos_p), percentile(&mut ang_p, 0.95));
    eprintln!(
        "plane σ=1, paper (parabola + ∇φ): mean |position error| {mean_p:.4} voxel, p95 normal error {p95_p:.3}°"
    );
    // The paper's choices are measurably worse (METHOD.md: ~0.06 voxel, ~5°).
    assert!(mean_p > mean_pos && p95_p > p95_ang);
    for (sub, nor) in [
        (Subvoxel::ZeroCrossing, Normals::Gradient),
        (Subvoxel::ZeroCrossing, Normals::Paper),
        (Subvoxel::Parabola, Normals::Gradient),
        (Subvoxel::Gaussian, Normals::Paper),
    ] {
        let p = EdgeParams {
            subvoxel: sub,
            normals: nor,
            ..EdgeParams::new(dims, [1.0; 3])
        };
        let (pos, mut ang, _) = plane_errors(&p, 1.0, 0.0, None, 4);
        eprintln!(
            "plane σ=1, {sub:?} + {nor:?} normals: mean |position error| {:.4} voxel, p95 normal error {:.3}°",
            mean(&pos),
            percentile(&mut ang, 0.95)
        );
    }
}

#[test]
fn parabola_moves_toward_the_true_edge_not_away_from_it() {
    // An axis-aligned plane at x = 10.3: the edge-voxel is x = 10 and the parabola must move
    // the point to +x (the paper's printed sign would move it to 9.7 or beyond).
    let dims = [21, 8, 8];
    let vol = plane(dims, [1.0, 0.0, 0.0], 10.3, 1.0);
    let (pts, _) = detect_all(&vol, [21, 8, 8], &EdgeParams::paper(dims, [1.0; 3]), 1.0);
    assert!(!pts.is_empty());
    for p in &pts {
        assert_eq!(global_coord(dims, p.index)[0], 10);
        assert!(p.p[0] > 10.2 && p.p[0] < 10.4, "{:?}", p.p);
    }
}

#[test]
fn blurred_sphere_is_found_within_the_issue_accuracy() {
    let dims = [48, 48, 48];
    let centre = [23.7, 24.2, 23.9];
    let vol = sphere(dims, centre, 20.0, 1.0);
    let (t, _) = thresholds(&[M0, M1], [1.0; 3], Thresholds::Blur { sigma: 1.0 }).unwrap();
    for (name, params) in [
        ("default", EdgeParams::new(dims, [1.0; 3])),
        ("paper", EdgeParams::paper(dims, [1.0; 3])),
    ] {
        let (pts, _) = detect_all(&vol, [24, 24, 24], &params, (0.1 * t) as f32);
        let mut signed: Vec<f64> = pts
            .iter()
            .map(|p| {
                let d = [p.p[0] - centre[0], p.p[1] - centre[1], p.p[2] - centre[2]];
                dot(d, d).sqrt() - 20.0
            })
            .collect();
        let mut abs: Vec<f64> = signed.iter().map(|d| d.abs()).collect();
        let mut ang: Vec<f64> = pts
            .iter()
            .map(|p| {
                angle_deg(
                    p.n,
                    unit([p.p[0] - centre[0], p.p[1] - centre[1], p.p[2] - centre[2]]),
                )
            })
            .collect();
        let (med, m, p95) = (
            percentile(&mut abs, 0.5),
            mean(&signed),
            percentile(&mut ang, 0.95),
        );
        let med_signed = percentile(&mut signed, 0.5);
        eprintln!(
            "sphere R=20 σ=1, {name}: {} points, median |distance| {med:.4} voxel, signed mean {m:+.4}, signed median {med_signed:+.4}, p95 normal error {p95:.3}°",
            pts.len()
        );
        assert!(pts.len() > 4000);
        assert!(abs.iter().all(|&d| d < 0.6), "a point far from the sphere");
        if name == "default" {
            assert!(med <= 0.07, "median |distance| {med}");
        }
    }
}

#[test]
fn noise_figures_with_and_without_smoothing() {
    let dims = PLANE_DIMS;
    let mut p95 = std::collections::HashMap::new();
    for noise in [0.01, 0.03] {
        for smooth in [None, Some(1.0)] {
            let (pos, mut ang, far) =
                plane_errors(&EdgeParams::new(dims, [1.0; 3]), 1.0, noise, smooth, 2);
            let mut pos2 = pos.clone();
            let (mp, med, p) = (
                mean(&pos),
                percentile(&mut pos2, 0.5),
                percentile(&mut ang, 0.95),
            );
            eprintln!(
                "plane σ=1, noise {:.0} %, smooth {smooth:?}: {} kept points near the plane, {far} farther than 2 voxels; mean |position error| {mp:.4}, median {med:.4} voxel, p95 normal error {p:.2}°",
                noise * 100.0,
                pos.len()
            );
            assert!(pos.len() > 500, "edges lost");
            assert!(mp < 0.15, "mean position error {mp}");
            p95.insert((noise.to_bits(), smooth.is_some()), p);
        }
    }
    // Smoothing must pay off on the noisier scan.
    assert!(p95[&(0.03f64.to_bits(), true)] < p95[&(0.03f64.to_bits(), false)]);
}

// ---------------------------------------------------------------------------------------
// Invariance and halo.

/// A small scene with curvature, a plane, noise: many candidates near every brick face.
fn scene() -> Vol {
    let dims = [30, 27, 23];
    let n = unit([0.3, 1.0, 0.4]);
    let mut v = Vol::from_fn(dims, [1.0; 3], |x| {
        let d = [x[0] - 14.3, x[1] - 12.6, x[2] - 11.2];
        let ball = blurred_ball(dot(d, d).sqrt(), 7.0, 1.0) - M0;
        let slab = (M1 - M0) * 0.4 * phi((dot(n, x) - 20.0) / 1.2);
        M0 + ball + slab
    });
    v.add_noise(0.02 * (M1 - M0), 3);
    v
}

fn bits(p: &EdgePoint) -> (u64, [u64; 3], [u32; 3], u32, u32) {
    (
        p.index,
        p.p.map(f64::to_bits),
        p.n.map(f32::to_bits),
        p.g.to_bits(),
        p.sigma.to_bits(),
    )
}

fn option_sets(dims: [u64; 3]) -> Vec<(&'static str, EdgeParams)> {
    let low = EdgeParams {
        blur_every: 1,
        blur_floor: 200.0,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    vec![
        ("default", low.clone()),
        (
            "paper",
            EdgeParams {
                subvoxel: Subvoxel::Parabola,
                normals: Normals::Paper,
                ..low.clone()
            },
        ),
        (
            "smooth 0.8",
            EdgeParams {
                smooth: Some(0.8),
                ..low.clone()
            },
        ),
        (
            "zero crossing + paper normals, anisotropic",
            EdgeParams {
                subvoxel: Subvoxel::ZeroCrossing,
                normals: Normals::Paper,
                spacing: [0.8, 1.0, 1.3],
                ..low
            },
        ),
    ]
}

#[test]
fn edge_points_are_bit_identical_for_every_brick_shape_and_thread_count() {
    let vol = scene();
    let dims = vol.dims();
    let floor = 30.0;
    for (name, params) in option_sets(dims) {
        let (whole, st) = detect_all(&vol, dims, &params, floor);
        assert!(whole.len() > 1000, "{name}: too few points to test");
        assert!(whole.iter().filter(|p| p.sigma.is_finite()).count() > 100);
        let want: Vec<_> = whole.iter().map(bits).collect();
        for core in [[16, 16, 16], [17, 23, 31], [5, 7, 9]] {
            let (pts, s) = detect_all(&vol, core, &params, floor);
            let got: Vec<_> = pts.iter().map(bits).collect();
            assert!(
                got == want,
                "{name}: core {core:?} differs from the whole volume"
            );
            assert_eq!(s, st, "{name}: stats differ for core {core:?}");
        }
        // Through the driver, 1 and 2 threads: results arrive in brick order.
        let grid = BrickGrid::new(dims, [17, 23, 31], halo(&params));
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let driver = Driver::new(threads, Progress::quiet()).unwrap();
            let mut got = Vec::new();
            driver
                .map_bricks(
                    "edges",
                    SampleForm::F32,
                    &vol,
                    &grid,
                    |d: &BrickData, s: &mut EdgeScratch| {
                        detect(
                            Samples::F32(&d.values),
                            &d.brick.sample,
                            &d.brick.core,
                            &params,
                            floor,
                            s,
                        )
                    },
                    |_, e: BrickEdges| {
                        got.extend(e.points.iter().map(bits));
                        Ok(())
                    },
                )
                .unwrap();
            runs.push(got);
        }
        assert!(runs[0] == runs[1], "{name}: 1 and 2 threads differ");
        let mut sorted = runs[0].clone();
        sorted.sort_by_key(|b| b.0);
        assert!(sorted == want, "{name}: the driver's result differs");
        eprintln!(
            "{name}: {} points, halo {:?}, identical for all brick shapes and threads",
            want.len(),
            halo(&params)
        );
    }
}

/// Held by the tests that switch `ctmesh::simd::force_portable` (a process-wide choice),
/// so that one's AVX2 run is not another's baseline run.
fn kernel_choice() -> std::sync::MutexGuard<'static, ()> {
    static CHOICE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    CHOICE.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn the_avx2_kernels_give_the_baseline_kernels_bits() {
    // ctmesh::simd compiles the hot kernels twice and picks AVX2 where the CPU has it; the
    // two must agree to the bit (no fused multiply-add, no reassociation), or the output
    // would depend on the machine.
    let _choice = kernel_choice();
    let vol = scene();
    let dims = vol.dims();
    let floor = 30.0;
    if !ctmesh::simd::avx2() {
        eprintln!("this CPU has no AVX2 (or it is not x86-64): only the baseline kernels run");
        return;
    }
    for (name, params) in option_sets(dims) {
        let (fast, fast_stats) = detect_all(&vol, [17, 23, 31], &params, floor);
        ctmesh::simd::force_portable(true);
        assert!(!ctmesh::simd::avx2());
        let (base, base_stats) = detect_all(&vol, [17, 23, 31], &params, floor);
        ctmesh::simd::force_portable(false);
        assert!(fast.len() > 1000, "{name}: too few points to test");
        assert!(
            fast.iter().map(bits).eq(base.iter().map(bits)),
            "{name}: the AVX2 and baseline kernels differ"
        );
        assert_eq!(fast_stats, base_stats, "{name}");
    }
}

#[test]
fn pruning_keeps_exactly_what_the_hysteresis_keeps_for_every_brick_shape() {
    let vol = scene();
    let dims = vol.dims();
    let rule = Some(Thresholds::Blur { sigma: 1.0 });
    let params = EdgeParams::new(dims, [1.0; 3]);
    let (want, _) = step1_with(&vol, dims, &params, rule, false);
    assert!(want.len() > 500);
    let want: Vec<_> = want.iter().map(bits).collect();
    for core in [[30, 27, 23], [16, 16, 16], [17, 23, 31], [5, 7, 9]] {
        for prune in [false, true] {
            let (kept, _) = step1_with(&vol, core, &params, rule, prune);
            let got: Vec<_> = kept.iter().map(bits).collect();
            assert!(
                got == want,
                "core {core:?}, prune {prune}: kept points differ"
            );
        }
    }
    // And pruning does drop the noise maxima.
    let (hi, lo) = thresholds(&[M0, M1], [1.0; 3], Thresholds::Blur { sigma: 1.0 }).unwrap();
    let pruned = EdgeParams {
        prune: Some(Prune {
            t_low: lo,
            t_high: hi,
        }),
        ..params
    };
    let (pts, st) = detect_all(&vol, [16, 16, 16], &pruned, lo as f32);
    eprintln!(
        "noisy scene, bricks 16³: {} maxima, {} pruned, {} left, {} kept after hysteresis",
        st.maxima,
        st.pruned,
        pts.len(),
        want.len()
    );
    assert!(st.pruned > 0 && st.pruned + pts.len() as u64 == st.maxima);
}

#[test]
fn survey_samples_are_detects_for_every_brick_shape_and_its_histogram_sees_the_noise() {
    let vol = scene();
    let dims = vol.dims();
    let params = EdgeParams {
        blur_every: 3,
        blur_floor: 200.0,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    let sample_bits = |b: &ctmesh::stage::edges::BlurSample| (b.g.to_bits(), b.sigma.to_bits());
    let (pts, _) = detect_all(&vol, dims, &params, 200.0);
    let mut want: Vec<_> = pts
        .iter()
        .filter_map(|p| p.blur_sample())
        .map(|b| sample_bits(&b))
        .collect();
    want.sort();
    assert!(want.len() > 100);
    let mut whole_hist = None;
    for core in [[30, 27, 23], [16, 16, 16], [5, 7, 9]] {
        let grid = BrickGrid::new(dims, core, halo(&params));
        let mut scratch = EdgeScratch::default();
        let mut got = Vec::new();
        let mut hist = GradientHistogram::default();
        for (s, k, v) in brick_samples(&vol, &grid) {
            let sv = survey(Samples::F32(&v), &s, &k, &params, &mut scratch).unwrap();
            got.extend(
                sv.blur
                    .iter()
                    .filter_map(|b| b.sample([1.0; 3]))
                    .map(|b| sample_bits(&b)),
            );
            hist.merge(&sv.histogram);
        }
        got.sort();
        assert!(
            got == want,
            "core {core:?}: survey samples differ from detect's"
        );
        assert_eq!(hist.total(), Extent::from_dims(dims).len());
        match &whole_hist {
            None => whole_hist = Some(hist),
            Some(h) => assert_eq!(h, &hist, "core {core:?}: histogram differs"),
        }
    }
    // On pure white noise of deviation s the median |g| by central differences is the
    // Maxwell median, 1.5382 · s/√2.
    let mut flat = Vol::from_fn([24, 24, 24], [1.0; 3], |_| M0);
    flat.add_noise(20.0, 5);
    let grid = BrickGrid::new(flat.dims(), [12, 12, 12], halo(&params));
    let mut scratch = EdgeScratch::default();
    let mut hist = GradientHistogram::default();
    let flat_params = EdgeParams {
        dims: flat.dims(),
        ..params.clone()
    };
    for (s, k, v) in brick_samples(&flat, &grid) {
        hist.merge(
            &survey(Samples::F32(&v), &s, &k, &flat_params, &mut scratch)
                .unwrap()
                .histogram,
        );
    }
    let med = hist.quantile(0.5).unwrap();
    let want = 1.5382 * 20.0 / 2f64.sqrt();
    eprintln!(
        "white noise s = 20: median |g| {med:.2} (Maxwell {want:.2}); the noisy scene, mostly edges: {:.2}",
        whole_hist.unwrap().quantile(0.5).unwrap()
    );
    assert!(
        (med / want - 1.0).abs() < 0.04,
        "median |g| {med} vs {want}"
    );
}

/// The samples of `core` grown by `pad`, from the volume.
fn read(vol: &Vol, core: &Extent, pad: u64) -> (Extent, Vec<f32>) {
    let ext = core.pad_by([pad; 3]);
    let mut s = vec![0.0; ext.len() as usize];
    vol.read_box(&ext, &mut s);
    (ext, s)
}

#[test]
fn sixteen_bit_samples_give_the_bits_of_the_same_values_as_f32() {
    // `ctmesh extract` hands Step 1 a u16 volume's own samples (half the bytes), converted
    // as they are read; the points, stats and survey must be those of the f32 path.
    let _choice = kernel_choice();
    let vol = scene();
    let dims = vol.dims();
    let core = Extent::new([8, 6, 5], [21, 19, 17]);
    for (name, params) in option_sets(dims) {
        let (ext, s) = read(&vol, &core, halo(&params)[0]);
        let raw: Vec<u16> = s
            .iter()
            .map(|v| v.round().clamp(0.0, 65535.0) as u16)
            .collect();
        let as_f32: Vec<f32> = raw.iter().map(|&v| v as f32).collect();
        let mut scratch = EdgeScratch::default();
        let mut points = |samples: Samples| {
            let e = detect(samples, &ext, &core, &params, 5.0, &mut scratch).unwrap();
            (e.points.iter().map(bits).collect::<Vec<_>>(), e.stats)
        };
        let f = points(Samples::F32(&as_f32));
        assert!(f.0.len() > 100, "{name}: too few points to test");
        assert!(
            points(Samples::U16(&raw)) == f,
            "{name}: u16 samples give other points (or stats) than their f32 values"
        );
        // The baseline kernels (no AVX2) read u16 to the same bits.
        ctmesh::simd::force_portable(true);
        let baseline = points(Samples::U16(&raw));
        ctmesh::simd::force_portable(false);
        assert!(baseline == f, "{name}: the baseline u16 kernels differ");
        // And the comparison can fail: other values give other points.
        let shifted: Vec<u16> = raw
            .iter()
            .map(|&v| v.saturating_add((v % 3) * 40))
            .collect();
        assert!(points(Samples::U16(&shifted)).0 != f.0, "{name}");
        let sf = survey(Samples::F32(&as_f32), &ext, &core, &params, &mut scratch).unwrap();
        let su = survey(Samples::U16(&raw), &ext, &core, &params, &mut scratch).unwrap();
        assert!(!sf.blur.is_empty(), "{name}: no blur samples to compare");
        assert_eq!(su, sf, "{name}: the survey differs");
    }
}

#[test]
fn nothing_beyond_the_halo_matters_and_the_outermost_halo_layer_does() {
    let vol = scene();
    let dims = vol.dims();
    let core = Extent::new([8, 6, 5], [21, 19, 17]);
    for (name, params) in option_sets(dims) {
        let h = halo(&params)[0];
        let mut scratch = EdgeScratch::default();
        let (ext, s) = read(&vol, &core, h);
        let clean = detect(Samples::F32(&s), &ext, &core, &params, 5.0, &mut scratch).unwrap();
        assert!(clean.points.len() > 100);
        // Garbage beyond the halo changes nothing.
        let (wide, mut sw) = read(&vol, &core, h + 2);
        let inner = core.pad_by([h; 3]);
        for (n, p) in wide.points().enumerate() {
            if !inner.contains(p) {
                sw[n] = if n % 2 == 0 { f32::NAN } else { 1e9 };
            }
        }
        let garbage = detect(Samples::F32(&sw), &wide, &core, &params, 5.0, &mut scratch).unwrap();
        assert!(
            garbage
                .points
                .iter()
                .map(bits)
                .eq(clean.points.iter().map(bits)),
            "{name}: a sample beyond the halo {h} changed the result"
        );
        // The outermost layer of the halo is read: the halo is no wider than the stencils.
        let mut sp = s.clone();
        let layer = core.pad_by([h - 1; 3]);
        for (n, p) in ext.points().enumerate() {
            if !layer.contains(p) {
                sp[n] += 500.0 * (1.0 + (n % 7) as f32);
            }
        }
        let perturbed = detect(Samples::F32(&sp), &ext, &core, &params, 5.0, &mut scratch).unwrap();
        assert!(
            !perturbed
                .points
                .iter()
                .map(bits)
                .eq(clean.points.iter().map(bits)),
            "{name}: the layer at distance {h} is never read, the halo is too wide"
        );
        // One voxel less of halo is refused, not silently clamped.
        let (small, ss) = read(&vol, &core, h - 1);
        assert!(matches!(
            detect(Samples::F32(&ss), &small, &core, &params, 5.0, &mut scratch),
            Err(EdgeError::Halo(_))
        ));
    }
}

#[test]
fn halo_follows_the_options() {
    let dims = [10, 10, 10];
    assert_eq!(halo(&EdgeParams::new(dims, [1.0; 3])), [3; 3]);
    assert_eq!(halo(&EdgeParams::paper(dims, [1.0; 3])), [4; 3]);
    let parabola_gradient = EdgeParams {
        subvoxel: Subvoxel::Parabola,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    assert_eq!(halo(&parabola_gradient), [3; 3]);
    let zero = EdgeParams {
        subvoxel: Subvoxel::ZeroCrossing,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    assert_eq!(halo(&zero), [3; 3]);
    assert_eq!(
        halo(&EdgeParams {
            smooth: Some(1.0),
            ..EdgeParams::new(dims, [1.0; 3])
        }),
        [7; 3]
    );
    assert_eq!(
        halo(&EdgeParams {
            smooth: Some(0.6),
            ..EdgeParams::paper(dims, [1.0; 3])
        }),
        [7; 3]
    );
}

#[test]
fn bad_parameters_and_buffers_are_errors_not_panics() {
    let dims = [10, 10, 10];
    let core = Extent::new([2, 2, 2], [6, 6, 6]);
    let ext = core.pad_by([3; 3]);
    let s = vec![0.0; ext.len() as usize];
    let mut scratch = EdgeScratch::default();
    let p = EdgeParams::new(dims, [1.0; 3]);
    assert!(matches!(
        detect(Samples::F32(&s[1..]), &ext, &core, &p, 0.0, &mut scratch),
        Err(EdgeError::Samples { .. })
    ));
    let outside = Extent::new([8, 2, 2], [12, 6, 6]);
    assert!(matches!(
        detect(Samples::F32(&s), &ext, &outside, &p, 0.0, &mut scratch),
        Err(EdgeError::Core { .. })
    ));
    let bad = EdgeParams {
        smooth: Some(-1.0),
        ..p.clone()
    };
    let err = detect(Samples::F32(&s), &ext, &core, &bad, 0.0, &mut scratch).unwrap_err();
    assert!(err.to_string().starts_with("--smooth"), "{err}");
    let wide = EdgeParams {
        smooth: Some(100.0),
        ..p.clone()
    };
    assert!(matches!(
        wide.validate(),
        Err(EdgeError::SmoothTooWide { .. })
    ));
    let spacing = EdgeParams {
        spacing: [1.0, f64::NAN, 1.0],
        ..p
    };
    assert!(matches!(spacing.validate(), Err(EdgeError::Spacing(_))));
    // A flat volume has no edge and no error.
    assert!(
        detect(
            Samples::F32(&s),
            &ext,
            &core,
            &EdgeParams::new(dims, [1.0; 3]),
            0.0,
            &mut scratch
        )
        .unwrap()
        .points
        .is_empty()
    );
}

// ---------------------------------------------------------------------------------------
// Thresholds that follow the blur.

/// Fraction of Fibonacci directions whose surface point has a kept point within 1.5 voxels.
fn coverage(kept: &[EdgePoint], centre: [f64; 3], r0: f64) -> f64 {
    let n = 400;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut hit = 0;
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let rho = (1.0 - z * z).sqrt();
        let a = golden * i as f64;
        let s = [
            centre[0] + r0 * rho * a.cos(),
            centre[1] + r0 * rho * a.sin(),
            centre[2] + r0 * z,
        ];
        if kept.iter().any(|p| {
            let d = [p.p[0] - s[0], p.p[1] - s[1], p.p[2] - s[2]];
            dot(d, d) < 1.5 * 1.5
        }) {
            hit += 1;
        }
    }
    hit as f64 / n as f64
}

#[test]
fn thresholds_follow_the_blur_from_half_a_voxel_to_two_and_a_half() {
    let r0 = 11.0;
    let dims = [36, 36, 36];
    let centre = [17.6, 18.3, 17.8];
    let params = EdgeParams {
        blur_every: 1,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    for sigma in [0.5, 1.0, 1.5, 2.0, 2.5] {
        let vol = sphere(dims, centre, r0, sigma);
        let (kept, est) = step1(&vol, [16, 16, 16], &params, None);
        let cov = coverage(&kept, centre, r0);
        let (t_high, _) = thresholds(&[M0, M1], [1.0; 3], Thresholds::Blur { sigma: est }).unwrap();
        let (paper, _) = step1(&vol, [16, 16, 16], &params, Some(Thresholds::Paper));
        let near = kept
            .iter()
            .filter(|p| {
                let d = [p.p[0] - centre[0], p.p[1] - centre[1], p.p[2] - centre[2]];
                (dot(d, d).sqrt() - r0).abs() < 1.0
            })
            .count();
        eprintln!(
            "sphere R={r0} PSF σ={sigma}: estimated σ {est:.4} ({:+.1} %), T_high {t_high:.1} (κ' {:.3}), {} kept, coverage {:.1} %, paper rule keeps {}",
            100.0 * (est / sigma - 1.0),
            t_high * sigma * (2.0 * std::f64::consts::PI).sqrt() / (M1 - M0),
            kept.len(),
            100.0 * cov,
            paper.len()
        );
        assert!(
            (est / sigma - 1.0).abs() <= 0.15,
            "σ {sigma}: estimated {est}"
        );
        assert!(cov >= 0.98, "σ {sigma}: coverage {cov}");
        assert!(
            near as f64 >= 0.98 * kept.len() as f64,
            "σ {sigma}: stray kept points"
        );
        if sigma >= 1.5 {
            // The published rule finds no edge on these (METHOD.md).
            assert!(
                paper.is_empty(),
                "paper rule kept {} at σ {sigma}",
                paper.len()
            );
        }
    }
}

#[test]
fn blur_estimate_with_partial_volume_and_noise() {
    let r0 = 10.0;
    let dims = [32, 32, 32];
    let centre = [15.6, 16.3, 15.8];
    let params = EdgeParams {
        blur_every: 1,
        ..EdgeParams::new(dims, [1.0; 3])
    };
    // Box-integrated data: the profile's width is PSF ⊕ voxel box.
    for sigma in [0.5, 1.0] {
        let vol = sphere_box(dims, centre, r0, sigma);
        let (kept, est) = step1(&vol, [16, 16, 16], &params, None);
        let eff = (sigma * sigma + BOX_VARIANCE).sqrt();
        eprintln!(
            "box-sampled sphere PSF σ={sigma}: estimated σ {est:.4}, PSF ⊕ box {eff:.4} ({:+.1} %), vs PSF alone {:+.1} %; {} kept",
            100.0 * (est / eff - 1.0),
            100.0 * (est / sigma - 1.0),
            kept.len()
        );
        assert!((est / eff - 1.0).abs() <= 0.15, "σ {sigma}: {est} vs {eff}");
        assert!(coverage(&kept, centre, r0) >= 0.98);
    }
    // Noise: 2 % of the contrast.
    for sigma in [0.5, 1.0, 2.0] {
        let mut vol = sphere(dims, centre, r0, sigma);
        vol.add_noise(0.02 * (M1 - M0), 11);
        let (kept, est) = step1(&vol, [16, 16, 16], &params, None);
        let cov = coverage(&kept, centre, r0);
        eprintln!(
            "sphere PSF σ={sigma}, noise 2 %: estimated σ {est:.4} ({:+.1} %), {} kept, coverage {:.1} %",
            100.0 * (est / sigma - 1.0),
            kept.len(),
            100.0 * cov
        );
        assert!((est / sigma - 1.0).abs() <= 0.15, "σ {sigma}: {est}");
        assert!(cov >= 0.98);
    }
    let _ = MAX_SIGMA_VOXELS;
}
