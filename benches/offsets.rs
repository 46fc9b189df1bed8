//! Step 2's offset-points throughput (METHOD.md "Offset-points", `src/stage/offsets.rs`) on
//! one brick-sized synthetic scene: a 96³ volume holding an aluminium ball in air and a
//! plate 1.2 voxels thick beside it (a thin part, whose ridge is read), blurred by a
//! Gaussian of σ = 1 voxel (the analytic profile of a blurred plane at each voxel's signed
//! distance) with 1 % noise, and one edge-point per voxel within half a voxel of a surface
//! (the analytic point and normal, as Step 1 would find them). In edge-points per second:
//!
//! * `offsets`: the two descents, the ridge reading where a side is no material's plateau,
//!   and the step fit of every step edge — what the pipeline's `offsets` stage runs per
//!   brick;
//! * `offsets, no materials`: the same without the materials' values, so every side's
//!   ridge is looked for (the plateau rule off).
//!
//!     cargo bench --bench offsets

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ctmesh::grid::Extent;
use ctmesh::stage::offsets::{self, DEFAULT_MAX_STEPS, EdgeInput, OffsetParams};

const N: i64 = 96;
const CENTRE: [f64; 3] = [40.3, 47.6, 48.2];
const RADIUS: f64 = 24.5;
/// The plate `x ∈ [PLATE, PLATE + THICK]`.
const PLATE: f64 = 76.2;
const THICK: f64 = 1.2;
const SIGMA: f64 = 1.0;
const AIR: f64 = 1000.0;
const AL: f64 = 12000.0;

/// The standard normal distribution function (Abramowitz–Stegun 7.1.26 through erf).
fn phi(x: f64) -> f64 {
    0.5 * (1.0 + offsets::erf(x / std::f64::consts::SQRT_2))
}

/// The blurred scene's value at `x` (voxel units).
fn value(x: [f64; 3]) -> f64 {
    let r = (0..3)
        .map(|a| (x[a] - CENTRE[a]).powi(2))
        .sum::<f64>()
        .sqrt();
    let ball = phi((RADIUS - r) / SIGMA);
    let plate = phi((x[0] - PLATE) / SIGMA) - phi((x[0] - PLATE - THICK) / SIGMA);
    AIR + (AL - AIR) * (ball + plate).min(1.0)
}

fn bench(c: &mut Criterion) {
    let ext = Extent::new([0, 0, 0], [N, N, N]);
    // Deterministic noise of 1 % of the contrast.
    let mut s = 99u64;
    let mut noise = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.0346 * (AL - AIR)
    };
    let values: Vec<f32> = ext
        .points()
        .map(|p| (value(p.map(|c| c as f64)) + noise()) as f32)
        .collect();
    // Edge-points: the ball's surface and both plate faces, one per voxel near them, kept
    // clear of the brick's border by the offsets' halo.
    let params = OffsetParams {
        spacing: [1.0; 3],
        max_steps: DEFAULT_MAX_STEPS,
        t_low: 0.05 * (AL - AIR) / (SIGMA * (2.0 * std::f64::consts::PI).sqrt()),
        sigma: Some(SIGMA),
        noise: 0.01 * (AL - AIR),
        material_values: vec![AIR, AL],
        material_tols: vec![0.1 * (AL - AIR), 0.1 * (AL - AIR)],
    };
    let halo = params.halo().map(|h| h as i64);
    let inner = Extent::new(halo, std::array::from_fn(|a| N - halo[a]));
    let gmag = ((AL - AIR) / (SIGMA * (2.0 * std::f64::consts::PI).sqrt())) as f32;
    let mut edges = Vec::new();
    for p in inner.points() {
        let v = p.map(|c| c as f64);
        let d: [f64; 3] = std::array::from_fn(|a| v[a] - CENTRE[a]);
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if (r - RADIUS).abs() < 0.5 {
            let n = d.map(|c| -c / r);
            edges.push(EdgeInput {
                pos: std::array::from_fn(|a| CENTRE[a] + RADIUS * d[a] / r),
                normal: n,
                gmag,
            });
        }
        for (face, nx) in [(PLATE, 1.0), (PLATE + THICK, -1.0)] {
            if (v[0] - face).abs() < 0.5 {
                edges.push(EdgeInput {
                    pos: [face, v[1], v[2]],
                    normal: [nx, 0.0, 0.0],
                    gmag,
                });
            }
        }
    }
    let bare = OffsetParams {
        material_values: Vec::new(),
        material_tols: Vec::new(),
        ..params.clone()
    };
    let ridges = |o: &offsets::Offsets| {
        o.pairs
            .iter()
            .flatten()
            .filter(|q| q.ridge.is_some())
            .count()
    };
    eprintln!(
        "offsets bench: {} edge-points in a {N}³ brick; sides on a ridge: {} with the materials, {} without",
        edges.len(),
        ridges(&offsets::offsets(&values, &ext, &edges, &params)),
        ridges(&offsets::offsets(&values, &ext, &edges, &bare)),
    );

    let mut g = c.benchmark_group("step2");
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(4));
    g.throughput(Throughput::Elements(edges.len() as u64));
    g.bench_function("offsets", |b| {
        b.iter(|| offsets::offsets(&values, &ext, &edges, &params))
    });
    g.bench_function("offsets, no materials", |b| {
        b.iter(|| offsets::offsets(&values, &ext, &edges, &bare))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
