//! Step 1 throughput (METHOD.md, `src/stage/edges`): `detect` on every brick of a synthetic
//! multi-material volume (256×256×120, three materials, PSF σ = 1 voxel; without noise and
//! with noise of 1 % of the smallest contrast), in voxels per second, beside a plain
//! gradient-magnitude pass over the same bricks as the baseline of the ratio. Samples are
//! read before timing (the driver reads on its own thread).
//!
//! The two passes the driver runs: the survey (blur samples above the blur floor and the
//! `|g|` histogram) and the main pass (floor = `T_low` of the estimated blur held above the
//! noise, pruned by the hysteresis thresholds). Besides criterion's wall-clock figures it
//! prints thread-CPU-time throughput, steadier on a shared machine.
//!
//!     cargo bench --bench edges

mod common;

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ctmesh::grid::{BrickGrid, Extent};
use ctmesh::stage::edges::{
    BLUR_EVERY, BlurProfile, EdgeParams, EdgeScratch, EdgeStats, GradientHistogram, Prune,
    Subvoxel, Thresholds, detect, estimate_blur_from, estimation_floors, halo, noise_low, survey,
    thresholds,
};
use ctmesh::volume::Samples;
use rayon::prelude::*;

const DIMS: [u64; 3] = [256, 256, 120];
const MATERIALS: [f64; 3] = [1000.0, 12000.0, 30000.0];

fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Air around an aluminium block with spherical holes and a steel rod, blurred by a
/// separable Gaussian (σ = 1 voxel), plus Gaussian noise.
fn volume(noise: f64) -> Vec<f32> {
    let [nx, ny, nz] = DIMS.map(|d| d as usize);
    let mut v = vec![0f32; nx * ny * nz];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let (fx, fy, fz) = (x as f64, y as f64, z as f64);
                let mut m = MATERIALS[0];
                if (30.0..226.0).contains(&fx)
                    && (40.0..216.0).contains(&fy)
                    && (10.0..110.0).contains(&fz)
                {
                    m = MATERIALS[1];
                    for (cx, cy, cz, r) in [
                        (80.0, 90.0, 60.0, 25.0),
                        (170.0, 150.0, 55.0, 30.0),
                        (100.0, 170.0, 40.0, 18.0),
                    ] {
                        if (fx - cx) * (fx - cx) + (fy - cy) * (fy - cy) + (fz - cz) * (fz - cz)
                            < r * r
                        {
                            m = MATERIALS[0];
                        }
                    }
                }
                if (fx - 190.0).powi(2) + (fy - 80.0).powi(2) < 15.0 * 15.0 {
                    m = MATERIALS[2];
                }
                v[x + nx * (y + ny * z)] = m as f32;
            }
        }
    }
    // Separable Gaussian σ = 1, radius 4, clamped at the border.
    let w: Vec<f32> = {
        let raw: Vec<f64> = (-4i64..=4).map(|k| (-(k * k) as f64 / 2.0).exp()).collect();
        let s: f64 = raw.iter().sum();
        raw.iter().map(|x| (x / s) as f32).collect()
    };
    let strides = [1, nx, nx * ny];
    for (axis, &n) in [nx, ny, nz].iter().enumerate() {
        let st = strides[axis];
        let src = v.clone();
        for i in 0..v.len() {
            let c = (i / st) % n;
            let mut acc = 0.0;
            for (k, wk) in w.iter().enumerate() {
                let j = (c as i64 + k as i64 - 4).clamp(0, n as i64 - 1) as usize;
                acc += wk * src[i - c * st + j * st];
            }
            v[i] = acc;
        }
    }
    let sd = noise * (MATERIALS[1] - MATERIALS[0]);
    for (i, x) in v.iter_mut().enumerate() {
        let u1 = (hash(2 * i as u64) >> 11) as f64 / (1u64 << 53) as f64;
        let u2 = (hash(2 * i as u64 + 1) >> 11) as f64 / (1u64 << 53) as f64;
        *x +=
            (sd * (-2.0 * (1.0 - u1).ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32;
    }
    v
}

/// The brick samples of `grid`, read with edge replication.
fn bricks(vol: &[f32], grid: &BrickGrid) -> Vec<(Extent, Extent, Vec<f32>)> {
    let d = DIMS.map(|x| x as i64);
    grid.bricks()
        .map(|b| {
            let s: Vec<f32> = b
                .sample
                .points()
                .map(|p| {
                    let c: [i64; 3] = std::array::from_fn(|a| p[a].clamp(0, d[a] - 1));
                    vol[(c[0] + d[0] * (c[1] + d[1] * c[2])) as usize]
                })
                .collect();
            (b.sample, b.core, s)
        })
        .collect()
}

/// The baseline: |g| by central differences over each core, written to `out`.
fn gradient_magnitude(bricks: &[(Extent, Extent, Vec<f32>)], out: &mut Vec<f32>) -> f32 {
    let mut check = 0.0;
    for (sample, core, s) in bricks {
        out.clear();
        out.resize(core.len() as usize, 0.0);
        let nx = core.shape()[0] as usize;
        let mut row = 0;
        for z in core.min[2]..core.max[2] {
            for y in core.min[1]..core.max[1] {
                let o = &mut out[row * nx..(row + 1) * nx];
                common::gradient_row(s, sample, core, (y, z), [0.5; 3], |x, g| o[x] = g);
                row += 1;
            }
        }
        check += out[out.len() / 2];
    }
    check
}

type Bricks = [(Extent, Extent, Vec<f32>)];

fn survey_pass(
    data: &Bricks,
    params: &EdgeParams,
    scratch: &mut EdgeScratch,
) -> (Vec<BlurProfile>, GradientHistogram, EdgeStats) {
    let mut blur = Vec::new();
    let mut hist = GradientHistogram::default();
    let mut st = EdgeStats::default();
    for (s, k, v) in data {
        let sv = survey(Samples::F32(v), s, k, params, scratch).expect("survey");
        blur.extend(sv.blur);
        hist.merge(&sv.histogram);
        st.candidates += sv.stats.candidates;
        st.maxima += sv.stats.maxima;
    }
    (blur, hist, st)
}

fn main_pass(
    data: &Bricks,
    params: &EdgeParams,
    floor: f32,
    scratch: &mut EdgeScratch,
) -> (usize, EdgeStats) {
    let mut n = 0;
    let mut st = EdgeStats::default();
    for (s, k, v) in data {
        let e = detect(Samples::F32(v), s, k, params, floor, scratch).expect("detect");
        n += e.points.len();
        st.candidates += e.stats.candidates;
        st.maxima += e.stats.maxima;
        st.pruned += e.stats.pruned;
    }
    (n, st)
}

fn bench(c: &mut Criterion) {
    let voxels = DIMS.iter().product::<u64>();
    let (_, blur_floor) = estimation_floors(&MATERIALS, [1.0; 3]).expect("materials");
    let estimation = EdgeParams {
        blur_floor: blur_floor as f32,
        blur_every: BLUR_EVERY,
        ..EdgeParams::new(DIMS, [1.0; 3])
    };

    let mut g = c.benchmark_group("step1");
    g.throughput(Throughput::Elements(voxels));
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(4));

    for noise in [0.0, 0.01] {
        let vol = volume(noise);
        let tag = format!("noise{}", (noise * 100.0) as u32);
        let paper_halo = halo(&EdgeParams::paper(DIMS, [1.0; 3]));
        let data = bricks(&vol, &BrickGrid::new(DIMS, [128, 128, 128], paper_halo));
        let mut scratch = EdgeScratch::default();
        let mvs = |secs: f64| voxels as f64 / secs / 1e6;

        // The thresholds as the driver derives them: σ from the survey, T_low above the noise.
        let t0 = common::cpu_seconds();
        let (blur, hist, sst) = survey_pass(&data, &estimation, &mut scratch);
        let t_survey = common::cpu_seconds() - t0;
        let est = estimate_blur_from(&blur, &MATERIALS, [1.0; 3])
            .expect("materials")
            .0
            .expect("blur");
        let rule = Thresholds::Blur { sigma: est.sigma };
        let (t_high, t_low) = thresholds(&MATERIALS, [1.0; 3], rule).expect("thresholds");
        let low = noise_low(t_low, t_high, &hist);
        let prune = Some(Prune { t_low: low, t_high });
        // The main pass needs no blur estimates: the survey gave the blur.
        let main = EdgeParams {
            prune,
            blur_every: 0,
            ..EdgeParams::new(DIMS, [1.0; 3])
        };
        let paper = EdgeParams {
            prune,
            blur_every: 0,
            ..EdgeParams::paper(DIMS, [1.0; 3])
        };
        let zero = EdgeParams {
            subvoxel: Subvoxel::ZeroCrossing,
            ..main.clone()
        };
        eprintln!(
            "{tag}: survey {} candidates, {} maxima, {} blur samples -> σ {:.3} voxel; T_high {t_high:.0}, \
             T_low {t_low:.0}, with the noise floor {low:.0} (median |g| {:.0}); survey CPU {:.1} MVoxel/s",
            sst.candidates,
            sst.maxima,
            blur.len(),
            est.sigma,
            hist.quantile(0.5).unwrap_or(0.0),
            mvs(t_survey)
        );

        let mut out = Vec::new();
        let t0 = common::cpu_seconds();
        gradient_magnitude(&data, &mut out);
        let t_grad = common::cpu_seconds() - t0;
        eprintln!("{tag}: gradient magnitude CPU {:.1} MVoxel/s", mvs(t_grad));
        g.bench_function(BenchmarkId::new("gradient_magnitude", &tag), |b| {
            b.iter(|| gradient_magnitude(&data, &mut out))
        });
        g.bench_function(BenchmarkId::new("survey_pass", &tag), |b| {
            b.iter(|| survey_pass(&data, &estimation, &mut scratch).0.len())
        });
        let passes = [
            ("main_pass", &main),
            ("main_pass_zero_crossing", &zero),
            ("main_pass_paper", &paper),
        ];
        for (name, params) in passes {
            let t0 = common::cpu_seconds();
            let (n, st) = main_pass(&data, params, low as f32, &mut scratch);
            let t = common::cpu_seconds() - t0;
            eprintln!(
                "{tag} {name}: {} candidates, {} maxima, {} pruned, {n} points; CPU {:.1} MVoxel/s \
                 (survey + this pass {:.1}; gradient pass {:.1}, ratio {:.3})",
                st.candidates,
                st.maxima,
                st.pruned,
                mvs(t),
                mvs(t + t_survey),
                mvs(t_grad),
                t_grad / (t + t_survey)
            );
            g.bench_function(BenchmarkId::new(name, &tag), |b| {
                b.iter(|| main_pass(&data, params, low as f32, &mut scratch).0)
            });
        }
        // Both passes over 64³ bricks in parallel on 2 rayon threads, one scratch per worker.
        let data64 = bricks(&vol, &BrickGrid::new(DIMS, [64, 64, 64], paper_halo));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        g.bench_function(BenchmarkId::new("both_passes_rayon2_64", &tag), |b| {
            b.iter(|| {
                pool.install(|| {
                    let blur: usize = data64
                        .par_iter()
                        .map_init(EdgeScratch::default, |scratch, (s, k, v)| {
                            survey(Samples::F32(v), s, k, &estimation, scratch)
                                .expect("survey")
                                .blur
                                .len()
                        })
                        .sum();
                    let points: usize = data64
                        .par_iter()
                        .map_init(EdgeScratch::default, |scratch, (s, k, v)| {
                            detect(Samples::F32(v), s, k, &main, low as f32, scratch)
                                .expect("detect")
                                .points
                                .len()
                        })
                        .sum();
                    blur + points
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
