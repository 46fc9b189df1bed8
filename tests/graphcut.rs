//! METHOD.md Step 2 end to end on phantoms: how many offset-points get the true material of
//! the place they end at, by the data term alone and after the graph-cut, for the robust and
//! the published data terms; and invariance of the labels over bricks and threads.

mod common;

use clap::Parser;
use common::*;
use ctmesh::cli::{Cli, Command};
use ctmesh::config::ExtractConfig;
use ctmesh::pipeline::extract::{EdgeResult, edges_and_labels};
use ctmesh::pipeline::{Driver, Progress};
use ctmesh::stage::energy::{EnergyParams, data_costs};

fn run(case: &Case, extra: &[&str]) -> (ExtractConfig, EdgeResult) {
    let mut args: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        case.volume.display().to_string(),
    ];
    args.extend(case.flags.iter().cloned());
    args.extend([
        "--edge-points".into(),
        case.path("e.ply").display().to_string(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let Command::Extract(a) = Cli::try_parse_from(args).unwrap().command else {
        unreachable!()
    };
    let cfg = ExtractConfig::from_args(&a).unwrap();
    let vol = ctmesh::volume::open(&cfg.input, &cfg.open).unwrap();
    let threads = cfg.run.threads;
    let r = edges_and_labels(
        &cfg,
        &vol,
        &Driver::new(threads, Progress::quiet()).unwrap(),
    )
    .unwrap();
    (cfg, r)
}

/// `(points judged, wrong by the data term alone, wrong after the graph-cut)` over the
/// offset-points for which `select(true material)` holds.
fn score(
    case: &Case,
    cfg: &ExtractConfig,
    r: &EdgeResult,
    select: impl Fn(usize) -> bool,
) -> (usize, usize, usize) {
    let t_g = ctmesh::materials::min_contrast(&cfg.materials) / 2.0;
    let p = EnergyParams {
        data_term: cfg.data_term,
        t_g,
        lambda: cfg.lambda,
        blur: r.report.data_blur,
        spacing: [1.0; 3],
    };
    let (mut n, mut wrong_data, mut wrong_cut) = (0, 0, 0);
    let mut costs = Vec::new();
    for (o, l) in r.offsets.iter().zip(&r.labels) {
        let o = o.map(|q| q.unpack());
        for side in 0..2 {
            let q = &o[side];
            let truth = case.scene.material_at(q.pos);
            if !select(truth) {
                continue;
            }
            n += 1;
            costs.clear();
            data_costs(q, &cfg.materials, &p, &mut costs);
            let argmin = (0..costs.len())
                .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
                .unwrap();
            wrong_data += (argmin != truth) as usize;
            wrong_cut += (l[side] as usize != truth) as usize;
        }
    }
    (n, wrong_data, wrong_cut)
}

#[test]
fn offset_points_of_the_three_material_part_get_their_true_material() {
    let case = phantom("three", None, None, None);
    for (term, min_share) in [("robust", 0.99), ("paper", 0.0)] {
        let (cfg, r) = run(&case, &["--data-term", term]);
        let (n, wd, wc) = score(&case, &cfg, &r, |_| true);
        let share = 1.0 - wc as f64 / n as f64;
        eprintln!(
            "three, {term} data term: {n} offset-points, {wd} wrong by the data term alone, {wc} after the graph-cut ({:.2} % right)",
            100.0 * share
        );
        assert!(n > 5000);
        assert!(share >= min_share, "{term}: {share}");
    }
}

#[test]
fn thin_plates_and_shells_keep_their_material_on_their_inner_sides() {
    // Aluminium plates 0.8, 1.2 and 2 voxels thick, a 1-voxel steel plate (its ridge peaks
    // below aluminium's value) and a 1-voxel aluminium shell, under a PSF of 1.6 voxels:
    // nothing inside reaches its material's range.
    let case = phantom("plates", None, None, None);
    let (al, steel) = (1, 2);
    let mut shares = Vec::new();
    for term in ["robust", "paper"] {
        let (cfg, r) = run(&case, &["--data-term", term]);
        if term == "robust" {
            let blur = r.report.data_blur.expect("the data term's blur");
            let truth = (1.6f64 * 1.6 + 1.0 / 12.0).sqrt();
            eprintln!(
                "plates: Step 1's blur {:.3}, the data term's {:.3} (PSF ⊕ voxel box {truth:.3}) from {} profiles, precision {:.3}",
                r.report.sigma_voxels.unwrap_or(f64::NAN),
                blur.sigma,
                blur.votes,
                blur.precision
            );
            assert!(
                (blur.sigma / truth - 1.0).abs() < 0.03,
                "the data term's blur {blur:?} against {truth}"
            );
        }
        for (name, m) in [("aluminium plates and shell", al), ("steel plate", steel)] {
            let (n, wd, wc) = score(&case, &cfg, &r, |t| t == m);
            let share = 1.0 - wc as f64 / n as f64;
            eprintln!(
                "plates, {term} data term, {name}: {n} offset-points inside, {wd} wrong by the data term alone, {wc} after the graph-cut ({:.1} % right)",
                100.0 * share
            );
            assert!(n > 3000, "{name}: {n} offset-points inside");
            shares.push(share);
        }
    }
    // Issue 4 asks for ≥ 95 % on the aluminium parts; the robust term reaches 100 % on both
    // the aluminium parts and the steel plate (99.5 % by the data term alone).
    assert!(
        shares[0] >= 0.98 && shares[1] >= 0.98,
        "robust data term: {:.3} of the points inside the thin aluminium parts and {:.3} inside the steel plate are right",
        shares[0],
        shares[1]
    );
    assert!(
        shares[2] < 0.1 && shares[3] < 0.1,
        "the published data term was expected to lose the thin parts: {:.3}, {:.3}",
        shares[2],
        shares[3]
    );
}

#[test]
fn labels_do_not_depend_on_bricks_or_threads() {
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let (_, reference) = run(&case, &["--brick", "64", "--threads", "1"]);
    for (brick, threads) in [("16", "2"), ("17,23,31", "1"), ("5,7,9", "2")] {
        let (_, r) = run(&case, &["--brick", brick, "--threads", threads]);
        assert_eq!(
            r.labels, reference.labels,
            "brick {brick}, threads {threads}"
        );
        assert_eq!(r.points.len(), reference.points.len());
        for (a, b) in r.points.iter().zip(&reference.points) {
            assert_eq!(
                (a.index, a.p.map(f64::to_bits), a.n.map(f32::to_bits)),
                (b.index, b.p.map(f64::to_bits), b.n.map(f32::to_bits))
            );
        }
    }
}

/// The graph-cut runs over fixed cut blocks of 128³ voxels (`stage::cut`). On a volume of
/// 3 × 2 × 1 blocks it is compared with the exact α-expansion of the whole graph, built
/// here from the points by `graph::build` as the paper describes it; and the labels must
/// not change when the points, offset-points and candidates go to scratch files.
#[test]
fn blocked_graph_cut_against_the_whole_graph_and_spilled_arrays() {
    use ctmesh::maxflow::{PottsProblem, solve};
    use ctmesh::stage::energy::smoothness;
    use ctmesh::stage::graph::{Neighbours, build};

    let case = phantom("part", Some([300, 150, 40]), None, Some(0.03));
    let (cfg, r) = run(&case, &["--threads", "2", "--brick", "64"]);
    assert_eq!(r.report.cut_blocks, 6);
    let dims = r.grid.volume.shape();
    let k = cfg.materials.len();
    let p = EnergyParams {
        data_term: cfg.data_term,
        t_g: ctmesh::materials::min_contrast(&cfg.materials) / 2.0,
        lambda: cfg.lambda,
        blur: r.report.data_blur,
        spacing: [1.0; 3],
    };
    let voxels: Vec<u64> = r.points.iter().map(|e| e.index).collect();
    let normals: Vec<[f64; 3]> = r.points.iter().map(|e| e.n.map(f64::from)).collect();
    // The positions the graph-cut saw: before the thin parts' faces were placed.
    let mut positions: Vec<[f64; 3]> = r.points.iter().map(|e| e.p).collect();
    for &(k, s) in &r.thin_shifts {
        let (p, n) = (&mut positions[k as usize], r.points[k as usize].n);
        for a in 0..3 {
            p[a] -= s as f64 * n[a] as f64;
        }
    }
    let which = Neighbours::AlongSurface {
        positions: &positions,
        spacing: [1.0; 3],
    };
    let offs: Vec<_> = r.offsets.iter().map(|o| o.map(|q| q.unpack())).collect();
    let node = |n: u32| &offs[(n / 2) as usize][(n % 2) as usize];
    let edges: Vec<(u32, u32, f32)> = build(dims, &voxels, &normals, which)
        .into_iter()
        .map(|(a, b)| (a, b, smoothness(node(a), node(b), &p)))
        .collect();
    assert_eq!(
        edges.len() as u64,
        r.report.graph_edges,
        "every edge counted once"
    );
    let mut unary = Vec::new();
    for q in offs.iter().flatten() {
        data_costs(q, &cfg.materials, &p, &mut unary);
    }
    let problem = PottsProblem::new(k, unary, edges).unwrap();
    let whole = solve(&problem);
    let ours: Vec<u32> = r.labels.iter().flatten().map(|&l| l as u32).collect();
    let e_ours = problem.energy(&ours).unwrap() as f64;
    let e_start = problem.energy(&problem.argmin_labels()).unwrap() as f64;
    let e_whole = whole.energy as f64;
    let differ = ours
        .iter()
        .zip(&whole.labels)
        .filter(|(a, b)| a != b)
        .count();
    let changed = r.report.changed_by_graphcut;
    eprintln!(
        "blocked graph-cut: {} nodes, energy {e_start:.6e} → {e_ours:.6e} (whole graph {e_whole:.6e}, ratio {:.7}); {changed} labels changed, {differ} differ from the whole graph's; {} sweeps, {} block solves",
        ours.len(),
        e_ours / e_whole,
        r.report.sweeps,
        r.report.block_solves
    );
    assert!(
        (e_ours - r.report.energy_final).abs() <= 1e-5 * e_ours,
        "reported energy {} against {e_ours}",
        r.report.energy_final
    );
    assert!(
        changed > 50,
        "the graph-cut should have work to do: {changed}"
    );
    assert!(e_ours < e_start);
    assert!(
        e_ours <= e_whole * (1.0 + 1e-4),
        "blocked {e_ours} against the whole graph's {e_whole}"
    );
    assert!(
        (differ as f64) < 0.05 * changed as f64,
        "{differ} labels differ from the whole graph's ({changed} changed by the cut)"
    );

    // The same job with every global array in scratch files, other bricks, one thread:
    // the same offset-points bit for bit (their samples must not depend on where a
    // brick starts), hence the same labels.
    let mut small = cfg.clone();
    small.run.memory_limit = 64;
    small.run.brick = [37, 29, 23];
    let vol = ctmesh::volume::open(&small.input, &small.open).unwrap();
    let work = ctmesh::pipeline::job::WorkDir::temporary().unwrap();
    let driver = Driver::new(1, Progress::quiet()).unwrap();
    let s =
        ctmesh::pipeline::extract::edges_and_labels_in(&small, &vol, &driver, Some(&work)).unwrap();
    assert!(s.points.is_mapped() && s.offsets.is_mapped());
    assert!(
        std::fs::read_dir(work.root().join("candidates"))
            .unwrap()
            .count()
            > 10,
        "the candidates went to the work folder"
    );
    assert_eq!(s.labels, r.labels);
    assert!(
        s.points
            .iter()
            .zip(&r.points)
            .all(|(a, b)| a.index == b.index && a.p.map(f64::to_bits) == b.p.map(f64::to_bits))
    );
    // Bit for bit (`==` would fail on the NaN a field may hold).
    let bits = |o: &ctmesh::stage::offsets::PackedOffset| format!("{:?}", o.unpack());
    let differ = (0..r.offsets.len())
        .filter(|&i| (0..2).any(|j| bits(&s.offsets[i][j]) != bits(&r.offsets[i][j])))
        .count();
    assert_eq!(differ, 0, "offset-points differ");
}
