//! `ctmesh extract` on reconstructed scans: the fixtures of `tests/data/scans/` were made by
//! `scripts/simulate-scan.py` (RTK: forward projection of a phantom with a polychromatic
//! beam, scatter, detector blur and Poisson noise, then filtered back-projection or FDK), so
//! their noise is ramp-filtered and correlated, stronger in dense material and along
//! streaks, and their artefacts are a reconstruction's (cupping, metal streaks, cone-beam
//! bands, the field of view). The materials are given right (the truth's flags); the edge
//! method must be at least as good as ISO50 on every figure, and right in absolute terms.

mod common;

use std::path::{Path, PathBuf};

use common::ctmesh;
use common::figures::{Figures, LABEL_REACH, face, figures, inside_volume, truth_components};
use common::scans::{data, fixtures};
use ctmesh::mesh::read_ply;
use ctmesh::phantom::Truth;

fn run(volume: &Path, truth: &Truth, out: &Path, extra: &[&str]) -> ctmesh::mesh::Mesh {
    let mut args: Vec<String> = vec!["extract".into(), volume.display().to_string()];
    args.extend(truth.flags.split_whitespace().map(String::from));
    args.extend(["-o".into(), out.display().to_string(), "-q".into()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let (code, err) = match std::env::var("CTMESH_BIN") {
        // Development: another build of ctmesh, e.g. an earlier commit's.
        Ok(bin) => {
            let o = std::process::Command::new(bin)
                .args(&args)
                .output()
                .unwrap();
            (
                o.status.code().unwrap_or(-1),
                String::from_utf8_lossy(&o.stderr).into_owned(),
            )
        }
        Err(_) => {
            let refs: Vec<&str> = args.iter().map(String::as_str).collect();
            let (code, _, err) = ctmesh(&refs);
            (code, err)
        }
    };
    assert_eq!(code, 0, "{}: {err}", volume.display());
    read_ply(out).unwrap()
}

/// The edge method's figures (with `extra` flags) and ISO50's on one scan, printed.
fn compare(
    name: &str,
    volume: &Path,
    truth: &Truth,
    dir: &Path,
    extra: &[&str],
) -> (Figures, Figures) {
    let comps = truth_components(&truth.scene, 2);
    let edge = run(volume, truth, &dir.join("edge.ply"), extra);
    let iso = run(volume, truth, &dir.join("iso.ply"), &["--method", "iso"]);
    let e = figures(&truth.scene, &edge, &comps);
    let i = figures(&truth.scene, &iso, &comps);
    eprintln!("{name:<28} edge {}", e.row());
    eprintln!("{:<28} iso  {}", "", i.row());
    (e, i)
}

/// Edge and ISO50 figures of every fixture.
fn measure() -> Vec<(String, Figures, Figures)> {
    let dir = tempfile::tempdir().unwrap();
    fixtures()
        .into_iter()
        .map(|f| {
            let truth = Truth::read(&data().join(&f.truth)).unwrap();
            let (e, i) = compare(&f.name, &data().join(&f.file), &truth, dir.path(), &[]);
            (f.name, e, i)
        })
        .collect()
}

/// Where the edge method does not yet reach a bar (issue 15 is open on these): the bound it
/// holds now, so that it cannot get worse unseen. Every figure not listed must reach the
/// bar: components no further from the truth than ISO50's, spurious area at most 1 % (or
/// ISO50's, where ISO50 is worse), label accuracy at least 98 % (or ISO50's), median vertex
/// error at most ISO50's.
struct Open {
    name: &'static str,
    components: Option<usize>,
    spurious: Option<f64>,
    labels: Option<f64>,
    median: Option<f64>,
}

const fn open(name: &'static str) -> Open {
    Open {
        name,
        components: None,
        spurious: None,
        labels: None,
        median: None,
    }
}

const OPEN: &[Open] = &[
    // At I0 10⁴–10⁵ on the aluminium cylinder: both methods sit 0.04 voxel inside it (the
    // detector blurs intensities, not their logarithm), and the edges' planes no longer
    // offset that with the outward bias of flat planes on a convex surface.
    Open {
        median: Some(0.046),
        ..open("ctl_air_al_i0_1e4")
    },
    Open {
        median: Some(0.040),
        ..open("ctl_air_al_i0_1e5")
    },
    // A box's sharp edges: dual contouring of ISO50's crossings keeps them sharper.
    Open {
        median: Some(0.034),
        ..open("ctl_plastic_al_i0_1e5")
    },
    // Metal streaks: edge-points along the streaks.
    // Components off by 8 in all (ISO50 14).
    Open {
        components: Some(8),
        ..open("steel_in_plastic")
    },
    Open {
        spurious: Some(0.027),
        labels: Some(0.968),
        ..open("steel_in_al")
    },
    Open {
        median: Some(0.050),
        ..open("cone_al_block")
    },
    Open {
        components: Some(5),
        spurious: Some(0.022),
        labels: Some(0.958),
        ..open("cone_steel_al_poly")
    },
    // Thin walls next to thin gaps, a thin shell: parts under a voxel cannot be held by
    // labels on the grid, and the implicit functions average a thin part's two faces and
    // bias curved ones outward (issue 16).
    Open {
        components: Some(16),
        spurious: Some(0.027),
        median: Some(0.315),
        ..open("thin_fins")
    },
    Open {
        labels: Some(0.77),
        ..open("thin_fins_tight")
    },
    Open {
        median: Some(0.085),
        ..open("thin_shell")
    },
];

#[test]
fn on_reconstructed_scans_the_edge_method_reaches_iso50s_figures_or_holds_its_open_bound() {
    let rows = measure();
    assert!(
        rows.len() >= 18,
        "expected the fixture set, got {}",
        rows.len()
    );
    let none = open("");
    let mut failures = Vec::new();
    for (name, e, i) in &rows {
        let o = OPEN.iter().find(|o| o.name == name).unwrap_or(&none);
        let comps = o.components.unwrap_or(i.component_error());
        if e.component_error() > comps {
            failures.push(format!(
                "{name}: components {:?} (ISO50 {:?}, bound {comps})",
                e.components, i.components
            ));
        }
        let spurious = o.spurious.unwrap_or(0.01_f64.max(i.spurious));
        if e.spurious > spurious {
            failures.push(format!(
                "{name}: spurious {:.2} % (ISO50 {:.2} %, bound {:.2} %)",
                100.0 * e.spurious,
                100.0 * i.spurious,
                100.0 * spurious
            ));
        }
        let labels = o.labels.unwrap_or(0.98_f64.min(i.label_accuracy));
        if e.label_accuracy < labels {
            failures.push(format!(
                "{name}: label accuracy {:.2} % (ISO50 {:.2} %, bound {:.2} %)",
                100.0 * e.label_accuracy,
                100.0 * i.label_accuracy,
                100.0 * labels
            ));
        }
        let median = o.median.unwrap_or(i.median);
        if e.median > median {
            failures.push(format!(
                "{name}: median error {:.3} (ISO50 {:.3}, bound {median:.3})",
                e.median, i.median
            ));
        }
        // A bound that ISO50's own figure meets is no longer open.
        if o.median.is_some_and(|_| e.median <= i.median) {
            failures.push(format!(
                "{name}: median {:.3} now reaches ISO50's {:.3}: close the bound",
                e.median, i.median
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Development: the figures of the volumes named in `CTMESH_SCANS` (space-separated NRRD
/// paths, each with its truth beside it), with extra flags from `CTMESH_FLAGS`.
#[test]
#[ignore]
fn figures_of_named_scans() {
    let dir = tempfile::tempdir().unwrap();
    let extra: Vec<String> = std::env::var("CTMESH_FLAGS")
        .unwrap_or_default()
        .split_whitespace()
        .map(String::from)
        .collect();
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    for v in std::env::var("CTMESH_SCANS")
        .unwrap_or_default()
        .split_whitespace()
    {
        let volume = PathBuf::from(v);
        let truth = Truth::read(&volume.with_extension("truth.json")).unwrap();
        let ep = dir.path().join("ep.ply");
        let eps = ep.display().to_string();
        let mut with_points = extra.clone();
        with_points.extend(["--edge-points", eps.as_str()]);
        let name = volume.file_name().unwrap().to_string_lossy();
        compare(&name, &volume, &truth, dir.path(), &with_points);
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let points = ctmesh::mesh::points::read_points(&ep).unwrap();
        let two: Vec<_> = points
            .iter()
            .filter(|p| p.label_plus != p.label_minus)
            .collect();
        let distance = two
            .iter()
            .map(|p| truth.scene.distance_to_interface(p.pos.map(f64::from)))
            .collect();
        // The bias: the median signed distance from the region of the higher of the two
        // materials (negative inside it), of the edge-points and of both meshes' faces.
        let signed = |x: [f64; 3], a: u8, b: u8| truth.scene.signed_distance(x, a.max(b) as usize);
        let points_signed = two
            .iter()
            .map(|p| signed(p.pos.map(f64::from), p.label_plus, p.label_minus))
            .collect();
        let mut iso_area = 0.0;
        for m in ["edge", "iso"] {
            let mesh = ctmesh::mesh::ply::read_ply(&dir.path().join(format!("{m}.ply"))).unwrap();
            if m == "iso" {
                iso_area = mesh
                    .faces
                    .iter()
                    .map(|f| {
                        let p = f.map(|v| mesh.vertices[v as usize].map(f64::from));
                        let (u, w) = (
                            std::array::from_fn::<f64, 3, _>(|k| p[1][k] - p[0][k]),
                            std::array::from_fn::<f64, 3, _>(|k| p[2][k] - p[0][k]),
                        );
                        0.5 * ctmesh::geom::norm(ctmesh::geom::cross(u, w))
                    })
                    .sum::<f64>();
            }
            let faces = mesh.faces.iter().zip(mesh.front.iter().zip(&mesh.back));
            let s = faces
                .map(|(f, (&a, &b))| {
                    let x = std::array::from_fn(|k| {
                        f.iter()
                            .map(|&v| mesh.vertices[v as usize][k] as f64)
                            .sum::<f64>()
                            / 3.0
                    });
                    signed(x, a, b)
                })
                .collect();
            eprintln!("  {m} faces: median signed {:+.3}", median(s));
            if std::env::var("CTMESH_DUMP").is_ok() {
                dump_wrong_faces(&truth.scene, &mesh);
            }
        }
        eprintln!(
            "  edge-points: {} kept ({:.2} per unit of ISO50's area {:.0}), {} with two labels, median distance {:.3}, median signed {:+.3}",
            points.len(),
            points.len() as f64 / iso_area,
            iso_area,
            two.len(),
            median(distance),
            median(points_signed)
        );
    }
}

/// Development (`CTMESH_DUMP` set): where a mesh's spurious and mislabelled area lies, by
/// 4-voxel cell and material pair, the largest 25 first.
fn dump_wrong_faces(scene: &ctmesh::phantom::Scene, mesh: &ctmesh::mesh::Mesh) {
    use std::collections::BTreeMap;
    // (cell, front, back) → (area, spurious area, mislabelled area)
    type Cell = ([i64; 3], u8, u8);
    let mut cells: BTreeMap<Cell, (f64, f64, f64)> = BTreeMap::new();
    for k in 0..mesh.faces.len() {
        let Some(f) = face(mesh, k) else { continue };
        if !inside_volume(scene, f.centroid) {
            continue;
        }
        let c = f.centroid;
        let spurious = scene.distance_to_interface(c) > 1.0;
        let at = |s: f64| scene.material_at(std::array::from_fn(|a| c[a] + s * f.normal[a]));
        let (front, back) = (mesh.front[k] as usize, mesh.back[k] as usize);
        let right = LABEL_REACH
            .iter()
            .any(|&t| at(t) == front && at(-t) == back);
        let key = (
            c.map(|x| (x / 4.0).floor() as i64),
            mesh.front[k],
            mesh.back[k],
        );
        let e = cells.entry(key).or_default();
        e.0 += f.area;
        if spurious {
            e.1 += f.area;
        }
        if !right {
            e.2 += f.area;
        }
    }
    let mut v: Vec<_> = cells.into_iter().filter(|(_, e)| e.1 + e.2 > 0.0).collect();
    v.sort_by(|a, b| (b.1.1 + b.1.2).total_cmp(&(a.1.1 + a.1.2)));
    for ((cell, f, b), (area, sp, wrong)) in v.iter().take(25) {
        eprintln!(
            "    cell {:?} front {f} back {b}: area {area:.1} spurious {sp:.1} mislabelled {wrong:.1}",
            cell.map(|x| x * 4)
        );
    }
}

/// The pre-smoothing a run chose, from its report: `(width, why)`.
fn smoothing_of(volume: &Path, truth: &Truth, dir: &Path, extra: &[&str]) -> (Option<f64>, String) {
    let rep = dir.join("report");
    let r = rep.display().to_string();
    let mut flags = vec!["--report", r.as_str()];
    flags.extend(extra);
    run(volume, truth, &dir.join("s.ply"), &flags);
    let text = std::fs::read_to_string(rep.join("report.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let e = &v["job"]["edges"];
    (
        e["smooth"].as_f64(),
        e["smooth_source"].as_str().unwrap().to_string(),
    )
}

#[test]
fn the_noisiest_scans_are_smoothed_by_default_the_quiet_ones_not_and_the_flag_decides() {
    let dir = tempfile::tempdir().unwrap();
    let scan = |n: &str| {
        let v = data().join(format!("{n}.nrrd"));
        let t = Truth::read(&data().join(format!("{n}.truth.json"))).unwrap();
        (v, t)
    };
    // FBP at I0 = 10³: noise 6.7 % of the contrast.
    let (v, t) = scan("ctl_air_plastic_i0_1e3");
    let (w, why) = smoothing_of(&v, &t, dir.path(), &[]);
    assert_eq!(w, Some(ctmesh::stage::edges::smooth::AUTO_WIDTH), "{why}");
    assert!(why.starts_with("auto: noise 6."), "{why}");
    // The choice does not depend on the bricks: the same mesh, byte for byte.
    let a = std::fs::read(dir.path().join("s.ply")).unwrap();
    run(
        &v,
        &t,
        &dir.path().join("b.ply"),
        &["--brick", "20,24,28", "--threads", "1"],
    );
    assert_eq!(a, std::fs::read(dir.path().join("b.ply")).unwrap());
    // `--smooth 0` turns it off, and changes the mesh.
    let (w, why) = smoothing_of(&v, &t, dir.path(), &["--smooth", "0"]);
    assert_eq!((w, why.as_str()), (None, "--smooth 0"));
    assert_ne!(a, std::fs::read(dir.path().join("s.ply")).unwrap());
    let (w, _) = smoothing_of(&v, &t, dir.path(), &["--smooth", "1.2"]);
    assert_eq!(w, Some(1.2));
    // At I0 = 10⁵ (0.7 %) nothing is smoothed.
    let (v, t) = scan("ctl_air_plastic_i0_1e5");
    let (w, why) = smoothing_of(&v, &t, dir.path(), &[]);
    assert_eq!(w, None, "{why}");
    assert!(why.starts_with("auto: noise 0."), "{why}");
}
