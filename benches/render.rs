//! `ctmesh render` throughput (`src/picture/render.rs`): a finely tessellated torus of
//! 5 000 000 triangles (2 500 000 vertices, bands of three material pairs) drawn at
//! 1024×1024 from the iso view — vertex transform, per-worker z-buffers, merge, shading
//! (the PNG encoding is not timed). Reported in triangles per second; a plain line with
//! the seconds of one render is printed first.
//!
//!     cargo bench --bench render

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ctmesh::mesh::Mesh;
use ctmesh::picture::render::{RenderOptions, View, render};

/// A torus (major radius 40, minor 14) of `nu × nv` quads, two triangles each, wound so
/// the normals point out of the tube; bands of material pairs (0,1), (0,2), (1,2) around
/// the ring.
fn torus(nu: usize, nv: usize) -> Mesh {
    let (big, small) = (40.0f64, 14.0f64);
    let mut m = Mesh {
        vertices: Vec::with_capacity(nu * nv),
        faces: Vec::with_capacity(2 * nu * nv),
        front: Vec::with_capacity(2 * nu * nv),
        back: Vec::with_capacity(2 * nu * nv),
    };
    for i in 0..nu {
        let a = i as f64 / nu as f64 * std::f64::consts::TAU;
        for j in 0..nv {
            let b = j as f64 / nv as f64 * std::f64::consts::TAU;
            let r = big + small * b.cos();
            m.vertices.push([
                (r * a.cos()) as f32,
                (r * a.sin()) as f32,
                (small * b.sin()) as f32,
            ]);
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
    for i in 0..nu {
        let (front, back) = [(0, 1), (0, 2), (1, 2)][i * 6 / nu % 3];
        for j in 0..nv {
            let (p, q, r, s) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            m.faces.push([p, q, r]);
            m.faces.push([p, r, s]);
            m.front.extend([front; 2]);
            m.back.extend([back; 2]);
        }
    }
    m
}

fn bench(c: &mut Criterion) {
    let mesh = torus(2000, 1250);
    let tris = mesh.faces.len() as u64;
    let opts = RenderOptions {
        width: 1024,
        height: 1024,
        view: View::Iso,
    };
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let r = render(&mesh, &[], &opts);
        best = best.min(t.elapsed().as_secs_f64());
        assert!(r.covered > 100_000, "the torus fills much of the picture");
    }
    println!(
        "render: {tris} triangles at 1024×1024 on {} threads: {best:.3} s ({:.1} M triangles/s)",
        rayon::current_num_threads(),
        tris as f64 / best / 1e6
    );
    let mut g = c.benchmark_group("render");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(8))
        .throughput(Throughput::Elements(tris));
    g.bench_function("torus_5M_1024x1024_iso", |b| {
        b.iter(|| render(&mesh, &[], &opts).covered)
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
