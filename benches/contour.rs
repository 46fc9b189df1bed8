//! Step 3 throughput (METHOD.md, `src/stage/implicit`, `regions`, `contour`) on one
//! brick-sized synthetic scene: a 128³ volume (one brick) holding a tilted plane between
//! air and aluminium and a steel sphere across it, with one oriented point pair per voxel
//! next to each interface (the analytic surface point and normal, as Step 1 would find
//! them). In voxels per second:
//!
//! * `evaluate+labels`: the scatter of `f_j` over the core and `l(x)` (phase 3);
//! * `local_regions`: the runs and regions of those labels (phase 3);
//! * `lazy+contour`: the lazily evaluated field and the dual contouring of the brick
//!   from finished labels (phase 4).
//!
//! Besides criterion's wall-clock figures it prints thread-CPU-time throughput, steadier
//! on a shared machine.
//!
//!     cargo bench --bench contour

mod common;

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ctmesh::grid::{BrickGrid, Extent, global_index};
use ctmesh::stage::contour::{self, ContourParams, ContourScratch, LabelBrick};
use ctmesh::stage::implicit::{self, ImplicitParams, LazyImplicit, OrientedPoint};
use ctmesh::stage::regions;

const DIMS: [u64; 3] = [128, 128, 128];
const CENTRE: [f64; 3] = [70.3, 61.7, 66.2];
const RADIUS: f64 = 38.5;
/// The plane `n·x = C0`, aluminium below.
const C0: f64 = 60.0;

fn plane_normal() -> [f64; 3] {
    let v: [f64; 3] = [0.21, -0.34, 0.915];
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / l)
}

fn material(x: [f64; 3]) -> u8 {
    let d: f64 = (0..3)
        .map(|a| (x[a] - CENTRE[a]).powi(2))
        .sum::<f64>()
        .sqrt();
    let n = plane_normal();
    if d < RADIUS {
        2
    } else if n[0] * x[0] + n[1] * x[1] + n[2] * x[2] < C0 {
        1
    } else {
        0
    }
}

/// One point pair per voxel within half a voxel of an interface, in voxel index order.
fn scene() -> Vec<OrientedPoint> {
    let n = plane_normal();
    let mut out = Vec::new();
    for p in Extent::from_dims(DIMS).points() {
        let v = p.map(|c| c as f64);
        let r: [f64; 3] = std::array::from_fn(|a| v[a] - CENTRE[a]);
        let len = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        let sphere = (len - RADIUS, r.map(|c| c / len));
        let plane = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2] - C0, n);
        for (which, (d, nn)) in [sphere, plane].into_iter().enumerate() {
            if d.abs() >= 0.5 {
                continue;
            }
            let q: [f64; 3] = std::array::from_fn(|a| v[a] - d * nn[a]);
            let side = |s: f64| material(std::array::from_fn(|a| q[a] + s * 0.01 * nn[a]));
            let (plus, minus) = (side(1.0), side(-1.0));
            if plus == minus {
                continue;
            }
            let id = 4 * global_index(DIMS, p) + 2 * which as u64;
            out.push(OrientedPoint {
                id,
                pos: q,
                normal: nn,
                material: plus,
                slab: false,
            });
            out.push(OrientedPoint {
                id: id + 1,
                pos: q,
                normal: nn.map(|c| -c),
                material: minus,
                slab: false,
            });
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let points = scene();
    let params = ImplicitParams {
        spacing: [1.0; 3],
        n_materials: 3,
        slab: 0.0,
        smoothing: ctmesh::stage::implicit::SMOOTHING,
        blur: 0.0,
    };
    let volume = Extent::from_dims(DIMS);
    let voxels = volume.len();
    let grid = BrickGrid::new(DIMS, DIMS, [0; 3]);
    let values = vec![0f32; voxels as usize];
    let material_values = [1000.0, 12000.0, 30000.0];

    // Passes outside criterion, for the figures (the fastest of five, thread CPU time)
    // and the inputs of the later steps.
    let mvs = |t: f64| voxels as f64 / t * 1e-6;
    let fastest = |f: &mut dyn FnMut()| {
        (0..5)
            .map(|_| {
                let t0 = common::cpu_seconds();
                f();
                common::cpu_seconds() - t0
            })
            .fold(f64::INFINITY, f64::min)
    };
    let raw = implicit::evaluate(points.clone(), &volume, &params).labels();
    let t_eval = fastest(&mut || {
        std::hint::black_box(implicit::evaluate(points.clone(), &volume, &params).labels());
    });
    let r = regions::local_regions(&volume, &raw, &values, &material_values);
    let t_regions = fastest(&mut || {
        std::hint::black_box(regions::local_regions(
            &volume,
            &raw,
            &values,
            &material_values,
        ));
    });
    let bricks = vec![r];
    let resolved = regions::resolve(&grid, &bricks, &material_values);
    let labels = regions::final_labels(
        &grid,
        &bricks,
        &regions::run_labels(&bricks, &resolved),
        &volume,
    );
    let lb = LabelBrick {
        extent: volume,
        labels,
    };
    let fext = contour::field_extent(&volume, DIMS);
    let cparams = ContourParams::default();
    let mut scratch = ContourScratch::default();
    let field = LazyImplicit::new(points.clone(), &fext, &params);
    let out = contour::contour_brick(&volume, DIMS, &lb, &field, &cparams, &mut scratch)
        .expect("the brick is the volume");
    let t_contour = fastest(&mut || {
        let field = LazyImplicit::new(points.clone(), &fext, &params);
        std::hint::black_box(
            contour::contour_brick(&volume, DIMS, &lb, &field, &cparams, &mut scratch)
                .expect("the brick is the volume"),
        );
    });
    eprintln!(
        "contour bench: {} oriented points, {} runs, {} crossings, {:?} values (scattered, gathered), {} quads; \
         CPU: evaluate+labels {:.1}, local_regions {:.1}, lazy+contour {:.1} MVoxel/s",
        points.len(),
        bricks[0].labels.len(),
        out.stats.crossings,
        field.evaluated(),
        out.stats.quads,
        mvs(t_eval),
        mvs(t_regions),
        mvs(t_contour),
    );

    let mut g = c.benchmark_group("step3");
    g.sample_size(10);
    g.warm_up_time(Duration::from_secs(1));
    g.measurement_time(Duration::from_secs(4));
    g.throughput(Throughput::Elements(voxels));
    g.bench_function("evaluate+labels", |b| {
        b.iter(|| implicit::evaluate(points.clone(), &volume, &params).labels())
    });
    g.bench_function("local_regions", |b| {
        b.iter(|| regions::local_regions(&volume, &raw, &values, &material_values))
    });
    g.bench_function("lazy+contour", |b| {
        b.iter(|| {
            let field = LazyImplicit::new(points.clone(), &fext, &params);
            contour::contour_brick(&volume, DIMS, &lb, &field, &cparams, &mut scratch)
                .expect("the brick is the volume")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
