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
