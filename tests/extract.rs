//! `ctmesh extract` end to end on phantoms with analytic truth: closed manifold meshes,
//! accuracy, invariance over bricks and threads, and the paper's effects against ISO50.

mod common;

use common::figures::{face, inside_volume};
use common::*;
use ctmesh::mesh::check;

fn assert_closed_manifold(name: &str, mesh: &ctmesh::mesh::Mesh) {
    let c = check(mesh);
    let problems = c.problems();
    assert!(problems.is_empty(), "{name}: {problems:?}");
}

#[test]
fn every_material_boundary_is_closed_manifold_and_oriented_on_the_phantoms() {
    for (name, size) in [
        ("sphere", None),
        ("plane", None),
        ("three", None),
        ("touching", None),
        ("thinplate", None),
    ] {
        let case = phantom(name, size, None, None);
        for method in ["edge", "iso"] {
            let mesh = case.mesh(&format!("{name}-{method}.ply"), &["--method", method]);
            // ISO50 loses the thin plate altogether (see the Fig. 11 test); the edge method
            // must find every part.
            assert!(
                method == "iso" || !mesh.faces.is_empty(),
                "{name} ({method}): empty mesh"
            );
            assert_closed_manifold(&format!("{name} ({method})"), &mesh);
        }
    }
}

/// Distances of the mesh vertices to the analytic interface, in voxels (spacing 1).
fn vertex_distances(case: &Case, mesh: &ctmesh::mesh::Mesh) -> (Vec<f64>, Vec<f64>) {
    let mut abs = Vec::new();
    let mut signed = Vec::new();
    for v in &mesh.vertices {
        let x = v.map(f64::from);
        // Vertices on the volume's outer cap (half a voxel outside) are not interfaces.
        if (0..3).any(|a| x[a] < 0.0 || x[a] > (case.scene.size[a] - 1) as f64) {
            continue;
        }
        let d = case.scene.signed_distance(x, 0);
        abs.push(d.abs());
        signed.push(d);
    }
    (abs, signed)
}

#[test]
fn vertices_lie_on_the_analytic_plane_and_sphere() {
    for (name, limit) in [("plane", 0.03), ("sphere", 0.07)] {
        let case = phantom(name, None, None, None);
        let mesh = case.mesh(&format!("{name}.ply"), &[]);
        let (mut abs, signed) = vertex_distances(&case, &mesh);
        let med = median(&mut abs);
        eprintln!(
            "{name}: {} vertices, median |d| {med:.4} voxel, signed mean {:+.4} voxel",
            abs.len(),
            mean(&signed)
        );
        assert!(abs.len() > 500, "{name}: too few interface vertices");
        assert!(med <= limit, "{name}: median distance {med} > {limit}");
    }
}

#[test]
fn output_bytes_do_not_depend_on_brick_size_or_threads() {
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let reference = {
        let out = case.path("ref.ply");
        let (code, _, err) = case.extract(&out, &["--brick", "64", "--threads", "1"]);
        assert_eq!(code, 0, "{err}");
        std::fs::read(out).unwrap()
    };
    assert!(reference.len() > 10_000);
    for brick in ["16", "17,23,31", "5,7,9"] {
        for threads in ["1", "2"] {
            let out = case.path(&format!("b{brick}-t{threads}.ply").replace(',', "x"));
            let (code, _, err) = case.extract(&out, &["--brick", brick, "--threads", threads]);
            assert_eq!(code, 0, "{err}");
            assert!(
                std::fs::read(&out).unwrap() == reference,
                "brick {brick}, threads {threads}: output differs"
            );
        }
    }
}

/// Share of the mesh area whose faces do not separate the materials the truth has on their
/// two sides (sampled one voxel in front of and behind each face's centroid).
fn spurious_area(case: &Case, mesh: &ctmesh::mesh::Mesh) -> f64 {
    let (mut bad, mut total) = (0.0, 0.0);
    for k in 0..mesh.faces.len() {
        let Some(f) = face(mesh, k) else { continue };
        if !inside_volume(&case.scene, f.centroid) {
            continue; // the volume's outer cap
        }
        let at = |s: f64| {
            case.scene
                .material_at(std::array::from_fn(|a| f.centroid[a] + s * f.normal[a]))
        };
        total += f.area;
        if at(1.0) != mesh.front[k] as usize || at(-1.0) != mesh.back[k] as usize {
            bad += f.area;
        }
    }
    bad / total
}

#[test]
fn beside_a_blurred_steel_air_edge_iso50_builds_a_spurious_aluminium_layer_and_ctmesh_does_not() {
    // The paper's Fig. 2.
    let case = phantom("fig2", None, None, None);
    let edge = spurious_area(&case, &case.mesh("edge.ply", &[]));
    let iso = spurious_area(&case, &case.mesh("iso.ply", &["--method", "iso"]));
    eprintln!(
        "fig2: spurious interface area: ctmesh {:.1} %, ISO50 {:.1} %",
        100.0 * edge,
        100.0 * iso
    );
    assert!(
        iso > 0.05,
        "ISO50 was expected to build a spurious layer: {iso}"
    );
    assert!(edge < 0.5 * iso, "ctmesh {edge} vs ISO50 {iso}");
}

#[test]
fn on_a_cupped_material_the_surface_deviates_less_than_iso50() {
    // The paper's Fig. 3: values dip toward the centre and oscillate.
    let case = phantom("cupping", None, None, None);
    let dev = |mesh: &ctmesh::mesh::Mesh| {
        let (mut abs, _) = vertex_distances(&case, mesh);
        median(&mut abs)
    };
    let edge = dev(&case.mesh("edge.ply", &[]));
    let iso = dev(&case.mesh("iso.ply", &["--method", "iso"]));
    eprintln!("cupping: median vertex deviation: ctmesh {edge:.4} voxel, ISO50 {iso:.4} voxel");
    assert!(edge < iso, "ctmesh {edge} vs ISO50 {iso}");
}

#[test]
fn a_thin_plate_under_heavy_blur_stays_one_closed_part_while_iso50_loses_it() {
    // The paper's Fig. 11: a 1-voxel plate under a PSF of 1.5 voxels never reaches the
    // midpoint between air and aluminium.
    let case = phantom("thinplate", None, Some(1.5), None);
    let edge = case.mesh("edge.ply", &[]);
    let iso = case.mesh("iso.ply", &["--method", "iso"]);
    assert_closed_manifold("thinplate", &edge);
    let al = check(&edge)
        .material(1)
        .cloned()
        .expect("the plate's boundary");
    eprintln!(
        "thin plate: ctmesh {} faces, {} component(s) of aluminium; ISO50 {} faces",
        al.faces,
        al.components,
        iso.faces.len()
    );
    assert_eq!(al.components, 1, "the plate is one part");
    let iso_al = (0..iso.faces.len())
        .filter(|&k| iso.front[k] == 1 || iso.back[k] == 1)
        .count();
    assert_eq!(iso_al, 0, "ISO50 was expected to lose the plate");
}

#[test]
fn json_progress_lines_parse_and_every_stage_reaches_its_total() {
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let out = case.path("p.ply");
    let mut args: Vec<String> = vec!["extract".into(), case.volume.display().to_string()];
    args.extend(case.flags.iter().cloned());
    args.extend([
        "-o".into(),
        out.display().to_string(),
        "--progress".into(),
        "json".into(),
        "--brick".into(),
        "16".into(),
    ]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = ctmesh(&refs);
    assert_eq!(code, 0, "{err}");
    let mut last: std::collections::BTreeMap<String, (u64, u64)> = Default::default();
    for line in err.lines().filter(|l| !l.trim().is_empty()) {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        if let Some(stage) = v["stage"].as_str() {
            for key in ["done", "total", "elapsed_s", "rss_bytes"] {
                assert!(v.get(key).is_some(), "{key} missing: {line}");
            }
            assert!(v.get("eta_s").is_some(), "eta_s missing: {line}");
            last.insert(
                stage.to_string(),
                (v["done"].as_u64().unwrap(), v["total"].as_u64().unwrap()),
            );
        }
    }
    let stages: Vec<&str> = last.keys().map(String::as_str).collect();
    for s in [
        "survey", "edges", "offsets", "graphcut", "regions", "contour",
    ] {
        assert!(stages.contains(&s), "stage {s} missing from {stages:?}");
    }
    for (s, (done, total)) in &last {
        assert_eq!(done, total, "stage {s} ended at {done} of {total}");
    }
    assert_eq!(last["edges"].1, 3 * 3 * 3, "40×36×34 in 16³ bricks");
}

/// The survey looks at one 16-plane slab in eight first, then at those halfway between
/// (`extract::SURVEY_EVERY`); a part that lies wholly in the slabs they leave out must be
/// found by the survey of the rest, with the blur estimated as well as from every plane.
#[test]
fn a_part_the_first_survey_misses_is_found_by_the_second() {
    // Radius 15 about z ≈ 99.5: planes 84–115, in slabs 5–7; the first rounds read slabs
    // 0 and 8, then 4 and 12 (planes 0–15, 128–143, 64–79, 192–199).
    let case = phantom("sphere", Some([48, 48, 200]), Some(1.2), None);
    let mut args: Vec<String> = vec!["extract".into(), case.volume.display().to_string()];
    args.extend(case.flags.iter().cloned());
    let pts = case.path("e.ply");
    args.extend([
        "--edge-points".into(),
        pts.display().to_string(),
        "--progress".into(),
        "json".into(),
    ]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = ctmesh(&refs);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = err
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let done = |stage: &str| {
        lines
            .iter()
            .any(|v| v["stage"] == stage && v["done"] == v["total"])
    };
    assert!(
        done("survey") && done("survey-more") && done("survey-rest"),
        "{err}"
    );
    let msg = lines
        .iter()
        .filter_map(|v| v["message"].as_str())
        .find(|m| m.starts_with("edges: blur "))
        .expect("the edges message");
    let sigma: f64 = msg["edges: blur ".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // The field's blur is the PSF (no pre-smoothing).
    assert!(
        (sigma / 1.2 - 1.0).abs() < 0.15,
        "σ {sigma} for PSF 1.2: {msg}"
    );
    let points = ctmesh::mesh::points::read_points(&pts).unwrap();
    assert!(points.len() > 2500, "{} edge-points", points.len());
}

#[test]
fn curvature_correction_moves_blurred_spheres_onto_their_radius() {
    // Under a Gaussian blur a curved surface's gradient maxima lie σ²·H toward its centre
    // of curvature (σ²/R on a sphere): 0.046 voxel on the sphere phantom (R = 20, PSF 1),
    // 0.082 on two touching spheres. --curvature-correction moves them back (measured
    // 0.008 and 0.016); without it the figures stay as they were.
    for (name, corrected_below, plain_above) in [("sphere", 0.015, 0.035), ("touching", 0.03, 0.06)]
    {
        let case = phantom(name, None, None, None);
        let comps = common::figures::truth_components(&case.scene, 2);
        let plain = case.mesh("plain.ply", &[]);
        let corrected = case.mesh("corrected.ply", &["--curvature-correction"]);
        let p = common::figures::figures(&case.scene, &plain, &comps);
        let c = common::figures::figures(&case.scene, &corrected, &comps);
        eprintln!("{name}: plain {}\n{name}: corrected {}", p.row(), c.row());
        assert!(p.median > plain_above, "{name}: plain median {}", p.median);
        assert!(
            c.median < corrected_below,
            "{name}: corrected median {}",
            c.median
        );
        assert_eq!(
            c.components, p.components,
            "{name}: the labels are the same"
        );
        assert_closed_manifold(name, &corrected);
    }
}
