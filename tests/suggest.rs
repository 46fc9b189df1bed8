//! The materials `ctmesh info` suggests, and `extract --materials auto`, against the truth:
//! the reconstructed scans of `tests/data/scans` (their truth's materials, measured on the
//! reconstruction) and the phantoms (their scenes' materials).
//!
//! A suggestion is right when it has the truth's number of materials and each value lies
//! within 3 % of the contrast to its nearest neighbour of the truth's value; nothing may be
//! suggested for a fill or clipped band (the scans' field of view and cone-beam bands, all
//! 0).

mod common;

use std::path::Path;

use common::figures::{figures, truth_components};
use common::scans::{data, fixtures};
use common::{ctmesh, phantom};
use ctmesh::mesh::read_ply;
use ctmesh::phantom::shape::Shape;
use ctmesh::phantom::{Primitive, Scene, Truth};
use ctmesh::pipeline::{Driver, Progress};
use ctmesh::suggest::Suggestions;
use ctmesh::volume::{self, OpenOptions, Volume};

/// The suggestions for a volume, as `ctmesh info` makes them.
fn suggest(path: &Path) -> Suggestions {
    let vol = volume::open(path, &OpenOptions::default()).unwrap();
    let driver = Driver::new(2, Progress::quiet()).unwrap();
    ctmesh::pipeline::info::analyse(&vol, &driver, [128; 3]).suggestions
}

/// Per truth material, the contrast to its nearest neighbour.
fn contrasts(truth: &[f64]) -> Vec<f64> {
    truth
        .iter()
        .enumerate()
        .map(|(i, a)| {
            truth
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, b)| (a - b).abs())
                .fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// `None` when right, else what is wrong.
fn judge(truth: &[f64], s: &Suggestions) -> Option<String> {
    let got: Vec<f64> = s.materials.iter().map(|m| m.value).collect();
    if got.len() != truth.len() {
        return Some(format!(
            "{} materials, the truth has {}",
            got.len(),
            truth.len()
        ));
    }
    for ((t, g), c) in truth.iter().zip(&got).zip(contrasts(truth)) {
        if (t - g).abs() > 0.03 * c {
            return Some(format!(
                "{g:.0} for {t:.0}: {:.1} % of the contrast {c:.0}",
                100.0 * (t - g).abs() / c
            ));
        }
    }
    None
}

fn row(name: &str, truth: &Truth, s: &Suggestions) -> String {
    let t: Vec<String> = truth
        .scene
        .materials
        .iter()
        .zip(&truth.tolerances)
        .map(|(m, tol)| format!("{}±{}", m.value, tol))
        .collect();
    let g: Vec<String> = s
        .materials
        .iter()
        .map(|m| {
            format!(
                "{}±{}",
                ctmesh::stats::fmt_num(m.value),
                ctmesh::stats::fmt_num(m.tol)
            )
        })
        .collect();
    let aside: Vec<String> = s
        .set_aside
        .iter()
        .map(|a| ctmesh::stats::fmt_num(a.value))
        .collect();
    format!(
        "| `{name}` | {} | {} | {} |",
        t.join(" "),
        g.join(" "),
        aside.join(" ")
    )
}

#[test]
fn the_suggested_materials_of_every_reconstructed_scan_are_its_true_ones() {
    let mut wrong = Vec::new();
    for f in fixtures() {
        let truth = Truth::read(&data().join(&f.truth)).unwrap();
        let s = suggest(&data().join(&f.file));
        eprintln!("{}", row(&f.name, &truth, &s));
        let values: Vec<f64> = truth.scene.materials.iter().map(|m| m.value).collect();
        if let Some(why) = judge(&values, &s) {
            wrong.push(format!("{}: {why}: {}", f.name, s.flags()));
        }
        // Every scan's field of view outside the reconstruction is 0 (and the cone-beam
        // bands clipped to it): set aside, never a material.
        assert!(
            s.set_aside.iter().any(|a| a.value.abs() < 10.0),
            "{}: the fill at 0 is not set aside: {:?}",
            f.name,
            s.set_aside
        );
        assert!(
            s.materials.iter().all(|m| m.value > 200.0),
            "{}: {}",
            f.name,
            s.flags()
        );
        for m in &s.materials {
            assert!(m.tol > 0.0 && m.spread >= 0.0 && m.fraction > 0.0, "{m:?}");
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}

/// A named phantom written at a small size, and its suggestions.
fn named(name: &str, size: [u64; 3], psf: Option<f64>, noise: Option<f64>) -> (Scene, Suggestions) {
    let case = phantom(name, Some(size), psf, noise);
    let s = suggest(&case.volume);
    (case.scene, s)
}

#[test]
fn the_suggested_materials_of_the_phantoms_are_their_true_ones() {
    let mut wrong = Vec::new();
    for (name, size, noise) in [
        ("sphere", [40, 40, 40], None),
        ("plane", [32, 32, 32], None),
        ("three", [40, 36, 34], None),
        ("touching", [48, 48, 48], None),
        ("fig2", [48, 48, 48], None),
        ("part", [128, 128, 40], None),
        ("sphere", [40, 40, 40], Some(0.05)),
    ] {
        let (scene, s) = named(name, size, None, noise);
        let values: Vec<f64> = scene.materials.iter().map(|m| m.value).collect();
        eprintln!("{name} {size:?}: {}", s.flags());
        if let Some(why) = judge(&values, &s) {
            wrong.push(format!("{name}: {why}: {}", s.flags()));
        }
        assert!(s.set_aside.is_empty(), "{name}: {:?}", s.set_aside);
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}

#[test]
fn a_cupped_material_is_one_whose_range_covers_its_drift() {
    // The aluminium dips 15 % toward the axis and ripples 3 % (which the blur mostly takes
    // off): one material, whose range holds the values its voxels take away from its
    // surfaces — the 2–98 % quantiles of those at least 2 voxels inside, noise and all.
    let case = phantom("cupping", Some([48, 48, 48]), None, Some(0.02));
    let s = suggest(&case.volume);
    assert_eq!(s.materials.len(), 2, "{}", s.flags());
    let vol = volume::open(&case.volume, &OpenOptions::default()).unwrap();
    let ext = ctmesh::grid::Extent::from_dims(Volume::info(&vol).dims);
    let mut values = vec![0f32; ext.len() as usize];
    vol.read_box(&ext, &mut values);
    let scene = &case.scene;
    let mut deep: Vec<f64> = ext
        .points()
        .zip(&values)
        .filter(|(p, _)| {
            let x = scene.voxel_centre(p.map(|c| c as u64));
            scene.material_at(x) == 1 && scene.distance_to_interface(x) >= 2.0
        })
        .map(|(_, &v)| v as f64)
        .collect();
    deep.sort_by(f64::total_cmp);
    let q = |f: f64| deep[((deep.len() - 1) as f64 * f).round() as usize];
    let (lo, hi) = (q(0.02), q(0.98));
    let v = scene.materials[1].value;
    // A drift, not noise: wider than the noise's 2–98 % (4.1 noise deviations).
    assert!(hi - lo > 0.1 * v, "{lo}..{hi}");
    let al = &s.materials[1];
    eprintln!(
        "cupping: {}; deep aluminium 2–98 %: {lo:.0}..{hi:.0}",
        s.flags()
    );
    assert!(
        al.value - al.tol <= lo && al.value + al.tol >= hi,
        "{al:?} does not cover {lo}..{hi}"
    );
    assert!((s.materials[0].value - 1000.0).abs() < 0.03 * (v - 1000.0));
}

/// The `three` phantom's air, aluminium and steel (f32, noise 2 % of the smallest contrast)
/// with `primitives`, written and suggested.
fn scene_of(name: &str, psf: f64, primitives: Vec<Primitive>) -> (Scene, Suggestions) {
    let mut s = ctmesh::phantom::named::build(
        "three",
        &ctmesh::phantom::named::Options {
            size: Some([48, 48, 40]),
            seed: 3,
            psf: Some(psf),
            noise: Some(0.02),
        },
    )
    .unwrap();
    s.name = name.into();
    s.primitives = primitives;
    let used = s.primitives.iter().map(|p| p.material).max().unwrap_or(0);
    s.materials.truncate(used + 1);
    s.validate().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.nrrd"));
    let driver = Driver::new(2, Progress::quiet()).unwrap();
    let h = ctmesh::commands::phantom::default_slab_height(&s);
    ctmesh::commands::phantom::generate(&s, &path, &driver, h).unwrap();
    let sg = suggest(&path);
    (s, sg)
}

/// [`scene_of`] with an aluminium block in air and `extra` primitives.
fn scene_with(name: &str, psf: f64, extra: Vec<Primitive>) -> (Scene, Suggestions) {
    let mut primitives = vec![Primitive {
        shape: Shape::cuboid([20.0, 24.0, 20.0], [10.0, 14.0, 11.0], [3.0, -2.0, 5.0]),
        material: 1,
        priority: 1,
    }];
    primitives.extend(extra);
    scene_of(name, psf, primitives)
}

#[test]
fn a_small_dense_inclusion_is_suggested_though_it_makes_no_histogram_peak() {
    // A steel ball beside an aluminium block in air, at two sub-voxel positions: of radius
    // 3 (113 voxels, 0.1 % of the volume), whose edges level off and read the steel; of
    // radius 2.6 (74 voxels), whose middle stays 4 % short of the steel under the blur,
    // its edges' readings lifted as a ball's; and of radius 2.45 (62 voxels), told from its
    // ridges as a ball's alone (as a plate's they read low, and their fitted foot sinks
    // below the air's noise).
    for centre in [[37.3, 24.6, 20.2], [36.6, 25.3, 19.7]] {
        for (radius, levels) in [(3.0, true), (2.6, true), (2.45, false)] {
            let (scene, s) = scene_with(
                "inclusion",
                0.8,
                vec![Primitive {
                    shape: Shape::Sphere { centre, radius },
                    material: 2,
                    priority: 2,
                }],
            );
            let values: Vec<f64> = scene.materials.iter().map(|m| m.value).collect();
            eprintln!(
                "inclusion {radius} {centre:?}: {} {:?}",
                s.flags(),
                s.materials.get(2)
            );
            assert_eq!(
                judge(&values, &s),
                None,
                "{radius} {centre:?}: {}",
                s.flags()
            );
            let steel = &s.materials[2];
            if levels {
                assert!(steel.edges > 0, "{steel:?}");
            } else {
                assert_eq!(steel.source, ctmesh::suggest::Source::Thin, "{steel:?}");
            }
        }
    }
}

/// The value `info`'s note on small or thin parts says their material reads above.
fn reads_above(s: &Suggestions, what: &str) -> f64 {
    let note = s
        .notes
        .iter()
        .find(|n| n.contains("thin parts"))
        .unwrap_or_else(|| panic!("{what}: no note on small or thin parts: {:?}", s.notes));
    note.split("reads above ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{what}: {note}"))
}

#[test]
fn thin_only_parts_too_thin_to_tell_are_no_material_and_info_says_so() {
    // Aluminium only as fins 2 voxels thick (under a blur of about a voxel they reach 68 %
    // of its contrast, and a 5 % error in the blur moves the inverted value by ±15 %), and
    // the plates phantom (plates 0.8–2 voxels thick and a 1-voxel shell under a blur of 1.6,
    // no step edge anywhere), noise-free and noisy: no value can be told, so none is
    // suggested, and a note says what reads above which value.
    let fins = (0..3)
        .map(|k| Primitive {
            shape: Shape::cuboid(
                [9.3 + 8.0 * k as f64, 24.2, 19.9],
                [1.0, 16.0, 14.0],
                [1.0, 3.0, -2.0],
            ),
            material: 1,
            priority: 1,
        })
        .collect();
    let (fins, s_fins) = scene_of("fins", 1.0, fins);
    let plates = phantom("plates", None, None, None);
    let plates_noisy = phantom("plates", None, None, Some(0.02));
    for (name, scene, s) in [
        ("fins", &fins, s_fins),
        ("plates", &plates.scene, suggest(&plates.volume)),
        (
            "plates, noise",
            &plates_noisy.scene,
            suggest(&plates_noisy.volume),
        ),
    ] {
        eprintln!("{name}: {} {:?}", s.flags(), s.notes);
        assert_eq!(s.materials.len(), 1, "{name}: {}", s.flags());
        assert!((s.materials[0].value - scene.materials[0].value).abs() < 0.03 * 11000.0);
        let al = scene.materials[1].value;
        // The value it reads above is a lower bound of the aluminium's.
        let above = reads_above(&s, name);
        assert!(
            above > s.materials[0].value && above < al,
            "{name}: {above}"
        );
    }
}

#[test]
fn extract_with_materials_auto_makes_the_mesh_of_the_true_flags() {
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let comps = truth_components(&case.scene, 2);
    let truth = case.mesh("truth.ply", &[]);
    let auto_out = case.path("auto.ply");
    let (code, out, err) = ctmesh(&[
        "extract",
        case.volume.to_str().unwrap(),
        "--materials",
        "auto",
        "-o",
        auto_out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    // One line on stdout: the -m flags, which repeat the run exactly.
    let flags: Vec<&str> = out.split_whitespace().collect();
    assert_eq!(out.trim().lines().count(), 1, "{out}");
    assert_eq!(flags.iter().filter(|&&f| f == "-m").count(), 3, "{out}");
    let auto = read_ply(&auto_out).unwrap();
    let again_out = case.path("again.ply");
    let mut args = vec!["extract", case.volume.to_str().unwrap()];
    args.extend(&flags);
    args.extend(["-o", again_out.to_str().unwrap(), "-q"]);
    let (code, _, err) = ctmesh(&args);
    assert_eq!(code, 0, "{err}");
    assert!(
        std::fs::read(&auto_out).unwrap() == std::fs::read(&again_out).unwrap(),
        "the printed flags do not repeat the run: {out}"
    );
    let (t, a) = (
        figures(&case.scene, &truth, &comps),
        figures(&case.scene, &auto, &comps),
    );
    eprintln!("true flags {}\nauto       {}", t.row(), a.row());
    assert_eq!(a.components, t.components);
    assert!(a.spurious <= t.spurious + 0.005, "{a:?} vs {t:?}");
    assert!(
        a.label_accuracy >= t.label_accuracy - 0.005,
        "{a:?} vs {t:?}"
    );
    assert!(
        a.median <= t.median + 0.01 && a.p95 <= t.p95 + 0.05,
        "{a:?} vs {t:?}"
    );
}

#[test]
fn materials_auto_refuses_flags_beside_it_and_a_volume_of_one_material() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("flat.raw");
    // One material with a ripple: no second to suggest.
    let bytes: Vec<u8> = (0..16 * 16 * 16u32)
        .map(|i| (1000 + (i * 7919) % 50) as u16)
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(&p, bytes).unwrap();
    let ps = p.to_str().unwrap();
    let out = dir.path().join("m.ply");
    let base = ["extract", ps, "--dims", "16,16,16", "--dtype", "u16"];
    for (extra, want) in [
        (
            vec!["--materials", "auto", "-m", "a=1+-1"],
            "auto takes no -m",
        ),
        (vec!["--materials", "auto"], "fewer than two materials"),
    ] {
        let mut args = base.to_vec();
        args.extend(extra);
        args.extend(["-o", out.to_str().unwrap()]);
        let (code, _, err) = ctmesh(&args);
        assert_ne!(code, 0);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(
            lines[0].contains("--materials") && lines[0].contains(want),
            "{err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn thin_only_parts_thick_enough_to_tell_are_their_material() {
    // Steel only as three plates beside an aluminium block in air, 3.5 and 5 voxels thick
    // under a blur of 0.8 (their tops 3 % and 0.2 % short of the steel), tilted off the grid: the
    // steel is told from the plates' ridges (their tops, their areas and the blur of the
    // block's step edges), and the plates' rims, which fall shorter, make no material.
    for half in [1.75, 2.5] {
        let plates = (0..3)
            .map(|k| Primitive {
                shape: Shape::cuboid(
                    [34.3 + half, 10.2 + 9.0 * k as f64, 20.1],
                    [half, 3.8, 12.0],
                    [1.0, 0.2, -0.1],
                ),
                material: 2,
                priority: 2,
            })
            .collect();
        let (scene, s) = scene_with("thin_steel", 0.8, plates);
        let values: Vec<f64> = scene.materials.iter().map(|m| m.value).collect();
        eprintln!("thin steel {}: {} {:?}", 2.0 * half, s.flags(), s.notes);
        assert_eq!(judge(&values, &s), None, "{}: {}", 2.0 * half, s.flags());
        if half < 2.0 {
            // No voxel of the thinner plates is flat: their ridges alone tell the steel.
            assert_eq!(
                s.materials[2].source,
                ctmesh::suggest::Source::Thin,
                "{:?}",
                s.materials[2]
            );
        }
    }
    // Steel only as three slanted rods of radius 2.2 (their axes 96 % of the steel): told
    // as rods from their ridges alone.
    let rods = (0..3)
        .map(|k| Primitive {
            shape: Shape::Cylinder {
                a: [33.2, 10.3 + 9.0 * k as f64, 8.1],
                b: [35.7, 11.1 + 9.0 * k as f64, 32.4],
                radius: 2.2,
            },
            material: 2,
            priority: 2,
        })
        .collect();
    let (scene, s) = scene_with("thin_rods", 0.8, rods);
    let values: Vec<f64> = scene.materials.iter().map(|m| m.value).collect();
    eprintln!("steel rods: {} {:?}", s.flags(), s.notes);
    assert_eq!(judge(&values, &s), None, "rods: {}", s.flags());
    assert_eq!(s.materials[2].source, ctmesh::suggest::Source::Thin);
}

#[test]
fn an_inclusion_too_small_to_tell_is_no_material_and_info_says_so() {
    // A steel ball of 51 voxels under a blur of 1 (measured 1.1): its middle stays at about
    // 80 % of the steel, where its inversion is not well conditioned (a 2 % error in its
    // height and 5 % in the blur move the value by more than ±6 %; a ball needs a radius of
    // about 2.6 blur widths). So no value is suggested; a note says what reads above which
    // value, though its ridges are few beside the aluminium block's.
    let (scene, s) = scene_with(
        "small_inclusion",
        1.0,
        vec![Primitive {
            shape: Shape::Sphere {
                centre: [37.0, 24.0, 20.0],
                radius: 2.3,
            },
            material: 2,
            priority: 2,
        }],
    );
    eprintln!("small inclusion: {} {:?}", s.flags(), s.notes);
    let values: Vec<f64> = scene.materials[..2].iter().map(|m| m.value).collect();
    assert_eq!(judge(&values, &s), None, "{}", s.flags());
    let above = reads_above(&s, "the inclusion");
    assert!(
        above > values[1] && above < scene.materials[2].value,
        "{above}"
    );
}
