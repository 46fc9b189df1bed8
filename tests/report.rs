//! The job report against phantom truth: material volumes, closed components (pores,
//! inclusions, a part cut by the field of view) and their border flags, by
//! `ctmesh extract --report` and by `ctmesh report` on the PLY it wrote; the comparison
//! with ISO50 on the three-material phantom, where ISO50's spurious aluminium layer between
//! air and steel is known from the scene.

mod common;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use common::{assert_said_once, ctmesh};
use ctmesh::phantom::named::{Options, build};
use ctmesh::phantom::{Material, Primitive, Rendering, Scene, Shape, Truth};
use ctmesh::pipeline::{Driver, Progress};
use ctmesh::volume::DType;
use serde_json::Value;

fn ball(centre: [f64; 3], radius: f64, material: usize) -> Primitive {
    Primitive {
        shape: Shape::Sphere { centre, radius },
        material,
        priority: 2,
    }
}

fn cuboid(centre: [f64; 3], half: [f64; 3], degrees: [f64; 3], material: usize) -> Primitive {
    Primitive {
        shape: Shape::cuboid(centre, half, degrees),
        material,
        priority: 1,
    }
}

/// An aluminium casting in air with a round and a box-shaped pore and a steel ball inside
/// it, and a steel plate above it that the volume's top face cuts. PSF 0.5 voxel: a
/// blurred ball's surface lies about (σ² + 1/12)/R inside the true one, so at σ = 1 a pore
/// of radius 7.5 voxels would read 4 % small; at 0.5 it stays within the 2 % asked of the
/// components.
fn casting() -> Scene {
    let m = |name: &str, value: f64| Material {
        name: name.into(),
        value,
    };
    let mut pore = cuboid([50.0, 50.0, 40.0], [6.0, 5.0, 4.5], [10.0, 20.0, 30.0], 0);
    pore.priority = 2;
    Scene {
        name: "casting".into(),
        size: [80, 80, 80],
        spacing: [1.0; 3],
        origin: [0.0; 3],
        seed: 3,
        psf: 0.5,
        noise: 0.01,
        dtype: DType::F32,
        materials: vec![
            m("air", 1000.0),
            m("aluminium", 12000.0),
            m("steel", 30000.0),
        ],
        background: 0,
        primitives: vec![
            cuboid([38.2, 41.1, 36.7], [24.0, 21.0, 16.0], [3.0, -2.0, 5.0], 1),
            ball([28.0, 38.0, 33.0], 7.5, 0),
            pore,
            ball([44.0, 30.0, 38.0], 7.0, 2),
            cuboid([40.1, 40.1, 71.7], [27.3, 27.3, 10.0], [0.0; 3], 2),
        ],
        cupping: None,
        rendering: Rendering::Sampled,
    }
}

/// One closed component of the truth.
struct Truly {
    material: &'static str,
    volume: f64,
    centroid: [f64; 3],
    touches_border: bool,
}

fn ball_volume(r: f64) -> f64 {
    4.0 / 3.0 * PI * r * r * r
}

/// The casting's components and material volumes, from its primitives.
fn casting_truth() -> (Vec<Truly>, [f64; 3]) {
    let pore = ball_volume(7.5);
    let box_pore = 8.0 * 6.0 * 5.0 * 4.5;
    let inclusion = ball_volume(7.0);
    // The plate reaches z = 81.7, the box's face is at 79.5.
    let plate = 54.6 * 54.6 * (79.5 - 61.7);
    let block = 8.0 * 24.0 * 21.0 * 16.0;
    let al = block - pore - box_pore - inclusion;
    let steel = inclusion + plate;
    let air = 80f64.powi(3) - al - steel;
    let comps = vec![
        Truly {
            material: "aluminium",
            volume: al,
            // The block's centre less its cavities' moments.
            centroid: std::array::from_fn(|a| {
                let c = [
                    [38.2, 41.1, 36.7],
                    [28.0, 38.0, 33.0],
                    [50.0, 50.0, 40.0],
                    [44.0, 30.0, 38.0],
                ];
                (block * c[0][a] - pore * c[1][a] - box_pore * c[2][a] - inclusion * c[3][a]) / al
            }),
            touches_border: false,
        },
        Truly {
            material: "air",
            volume: pore,
            centroid: [28.0, 38.0, 33.0],
            touches_border: false,
        },
        Truly {
            material: "air",
            volume: box_pore,
            centroid: [50.0, 50.0, 40.0],
            touches_border: false,
        },
        Truly {
            material: "steel",
            volume: inclusion,
            centroid: [44.0, 30.0, 38.0],
            touches_border: false,
        },
        Truly {
            material: "steel",
            volume: plate,
            centroid: [40.1, 40.1, (61.7 + 79.5) / 2.0],
            touches_border: true,
        },
    ];
    (comps, [air, al, steel])
}

/// Writes `scene` as a volume in `dir`; returns its path and `-m` flags.
fn write(scene: &Scene, dir: &Path) -> (PathBuf, Vec<String>) {
    let vol = dir.join(format!("{}.nrrd", scene.name));
    let driver = Driver::new(2, Progress::quiet()).unwrap();
    let h = ctmesh::commands::phantom::default_slab_height(scene);
    ctmesh::commands::phantom::generate(scene, &vol, &driver, h).unwrap();
    let flags = Truth::of(scene)
        .flags
        .split_whitespace()
        .map(String::from)
        .collect();
    (vol, flags)
}

fn run(args: &[String]) -> String {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, out, err) = ctmesh(&refs);
    assert_eq!(code, 0, "ctmesh {}: {err}", args.join(" "));
    out
}

fn read_report(dir: &Path) -> Value {
    for f in ["report.json", "report.html", "components.csv"] {
        assert!(dir.join(f).is_file(), "{f} missing in {}", dir.display());
    }
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, got {v}"))
}

fn dist(a: [f64; 3], b: &Value) -> f64 {
    (0..3)
        .map(|i| (a[i] - f(&b[i])).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The report's component nearest to `t` among those of its material.
fn nearest<'a>(report: &'a Value, t: &Truly) -> &'a Value {
    report["components"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["material"] == t.material && !c["outside"].as_bool().unwrap())
        .min_by(|a, b| {
            dist(t.centroid, &a["centroid"]).total_cmp(&dist(t.centroid, &b["centroid"]))
        })
        .unwrap_or_else(|| panic!("no {} component", t.material))
}

fn counts(report: &Value) -> Vec<(String, usize)> {
    report["materials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["name"].as_str().unwrap().to_string(),
                m["components"].as_u64().unwrap() as usize,
            )
        })
        .collect()
}

#[test]
fn material_volumes_components_and_border_flags_match_the_analytic_truth() {
    let dir = tempfile::tempdir().unwrap();
    let scene = casting();
    let (vol, flags) = write(&scene, dir.path());
    let (truth, volumes) = casting_truth();
    let mesh = dir.path().join("casting.ply");
    let rep = dir.path().join("report");
    let mut args: Vec<String> = vec!["extract".into(), vol.display().to_string()];
    args.extend(flags.iter().cloned());
    args.extend([
        "-o".into(),
        mesh.display().to_string(),
        "--report".into(),
        rep.display().to_string(),
        "-q".into(),
    ]);
    run(&args);
    let r = read_report(&rep);

    for (j, m) in r["materials"].as_array().unwrap().iter().enumerate() {
        let e = f(&m["volume"]) / volumes[j] - 1.0;
        eprintln!(
            "{:<10} volume {:.1} truth {:.1} ({:+.3} %)",
            m["name"],
            f(&m["volume"]),
            volumes[j],
            100.0 * e
        );
        assert!(
            e.abs() < 0.005,
            "{}: volume off by {:.3} %",
            m["name"],
            100.0 * e
        );
    }
    // The solids fill the box exactly.
    let sum: f64 = r["materials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| f(&m["volume"]))
        .sum();
    assert!((sum / 80f64.powi(3) - 1.0).abs() < 1e-5, "{sum}");
    assert_eq!(
        counts(&r),
        vec![
            ("air".into(), 3),
            ("aluminium".into(), 1),
            ("steel".into(), 2)
        ],
        "components per material"
    );
    for t in &truth {
        let c = nearest(&r, t);
        let e = f(&c["volume"]) / t.volume - 1.0;
        eprintln!(
            "{:<10} volume {:9.1} truth {:9.1} ({:+.2} %), centroid off {:.3}, border {}",
            t.material,
            f(&c["volume"]),
            t.volume,
            100.0 * e,
            dist(t.centroid, &c["centroid"]),
            c["touches_border"]
        );
        assert!(t.volume >= 50.0);
        assert!(
            e.abs() < 0.02,
            "{} component of {:.1}: volume off by {:.2} %",
            t.material,
            t.volume,
            100.0 * e
        );
        assert!(
            dist(t.centroid, &c["centroid"]) < 0.3,
            "{} centroid",
            t.material
        );
        assert_eq!(
            c["touches_border"], t.touches_border,
            "{} border flag",
            t.material
        );
    }
    // The block holds its three cavities; the surrounding air is the one that reaches the
    // border.
    let al = nearest(&r, &truth[0]);
    assert_eq!(al["cavities"], 3);
    let air: Vec<&Value> = r["components"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["material"] == "air")
        .collect();
    assert_eq!(
        air[0]["touches_border"], true,
        "the largest air is the outside"
    );
    assert_eq!(
        air.iter().filter(|c| c["touches_border"] == true).count(),
        1
    );
    // The ball pore's box is its centre ± radius.
    let p = nearest(&r, &truth[1]);
    for a in 0..3 {
        assert!((f(&p["bbox_min"][a]) - (truth[1].centroid[a] - 7.5)).abs() < 0.3);
        assert!((f(&p["bbox_max"][a]) - (truth[1].centroid[a] + 7.5)).abs() < 0.3);
    }
    let s = f(&p["sphericity"]);
    assert!(s > 0.95 && s <= 1.0, "ball pore sphericity {s}");
    // components.csv: a header and one row per component, largest first.
    let csv = std::fs::read_to_string(rep.join("components.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + r["components"].as_array().unwrap().len());
    assert!(rows[1].starts_with("1,air,"), "{}", rows[1]);

    // `ctmesh report` on the PLY with the volume: the same volumes, counts and flags, the
    // surrounding material's outside found from the box.
    let rep2 = dir.path().join("again");
    let mut args: Vec<String> = vec![
        "report".into(),
        mesh.display().to_string(),
        "-o".into(),
        rep2.display().to_string(),
        "--volume".into(),
        vol.display().to_string(),
        "--no-iso50".into(),
        "-q".into(),
    ];
    args.extend(flags.iter().cloned());
    run(&args);
    let r2 = read_report(&rep2);
    assert_eq!(counts(&r2), counts(&r), "{}", r2["components"]);
    for (a, b) in r["materials"]
        .as_array()
        .unwrap()
        .iter()
        .zip(r2["materials"].as_array().unwrap())
    {
        let (va, vb) = (f(&a["volume"]), f(&b["volume"]));
        // Air: the box closure's volume against the box less the caps' (whose vertices by
        // an interface's rim sit a little off the box plane).
        assert!(
            (va / vb - 1.0).abs() < 1e-6,
            "{}: {va} from the job, {vb} from the PLY",
            a["name"]
        );
        assert!(
            (f(&a["area"]) / f(&b["area"]) - 1.0).abs() < 1e-6,
            "{}: area",
            a["name"]
        );
    }
    for t in &truth {
        assert_eq!(nearest(&r2, t)["touches_border"], t.touches_border);
    }
    assert!(r2["iso50"].is_null() && r2["job"].is_null());

    // Without the volume the box is not known: no volume for the surrounding material, no
    // border flags, the rest the same.
    let rep3 = dir.path().join("bare");
    let mut args: Vec<String> = vec![
        "report".into(),
        mesh.display().to_string(),
        "-o".into(),
        rep3.display().to_string(),
        "-q".into(),
    ];
    args.extend(flags.iter().cloned());
    run(&args);
    let r3 = read_report(&rep3);
    assert!(r3["materials"][0]["volume"].is_null());
    for j in 1..3 {
        let (va, vb) = (
            f(&r["materials"][j]["volume"]),
            f(&r3["materials"][j]["volume"]),
        );
        assert!((va / vb - 1.0).abs() < 1e-9);
    }
    assert!(r3["components"][0]["touches_border"].is_null());
}

#[test]
fn under_a_wider_blur_small_round_pores_read_small_by_the_blurred_balls_shift() {
    // A known limit, held so it cannot get worse unseen: the surface of a blurred ball lies
    // about (σ² + 1/12)/R inside the true one (ISO50's exactly, `src/phantom/mod.rs`), and
    // the edge method's too, so a round pore's volume reads small by about 3·(σ² + 1/12)/R²
    // of it: at PSF 1, 9 % for a radius of 6 voxels and 22 % for 4; at PSF 0.5 (the casting
    // above) 1 % for 7.5. The report's volumes are the mesh's.
    let dir = tempfile::tempdir().unwrap();
    let mut scene = casting();
    scene.name = "blurred".into();
    scene.size = [48, 48, 48];
    scene.psf = 1.0;
    scene.primitives = vec![
        cuboid([23.6, 23.4, 23.5], [19.0, 19.0, 19.0], [0.0; 3], 1),
        ball([15.2, 15.9, 23.1], 6.0, 0),
        ball([32.1, 30.4, 24.3], 4.0, 0),
    ];
    let (vol, flags) = write(&scene, dir.path());
    let rep = dir.path().join("report");
    let mut args: Vec<String> = vec!["extract".into(), vol.display().to_string()];
    args.extend(flags);
    args.extend(["--report".into(), rep.display().to_string(), "-q".into()]);
    run(&args);
    let r = read_report(&rep);
    for (centre, radius) in [([15.2, 15.9, 23.1], 6.0), ([32.1, 30.4, 24.3], 4.0)] {
        let t = Truly {
            material: "air",
            volume: ball_volume(radius),
            centroid: centre,
            touches_border: false,
        };
        let c = nearest(&r, &t);
        let e = f(&c["volume"]) / t.volume - 1.0;
        let shift = (1.0 + 1.0 / 12.0) / radius;
        let expected = (1.0 - shift / radius).powi(3) - 1.0;
        eprintln!(
            "PSF 1: pore of radius {radius}: volume {:.1} of {:.1} ({:+.1} %; a blurred ball's shift gives {:+.1} %)",
            f(&c["volume"]),
            t.volume,
            100.0 * e,
            100.0 * expected
        );
        assert!(e < 0.0 && e > 1.3 * expected, "radius {radius}: {e}");
    }
}

/// The area of the interface between materials `a` and `b` of `scene` inside its box, by
/// sampling every primitive's surface finely (each interface point lies on the surface of
/// the primitive that wins there) and looking up the materials on either side.
fn interface_area(scene: &Scene, a: usize, b: usize) -> f64 {
    let lo: [f64; 3] = std::array::from_fn(|i| scene.origin[i] - 0.5 * scene.spacing[i]);
    let hi: [f64; 3] =
        std::array::from_fn(|i| scene.origin[i] + (scene.size[i] as f64 - 0.5) * scene.spacing[i]);
    let mut total = 0.0;
    let (nu, nv) = (1000usize, 1000usize);
    for prim in &scene.primitives {
        // A sample counts for the primitive whose material is inside it there: of two
        // coincident faces (fig2's blocks share their side planes) only the winner's.
        let mut add = |p: [f64; 3], n: [f64; 3], w: f64| {
            if (0..3).any(|i| p[i] < lo[i] || p[i] > hi[i]) {
                return;
            }
            let e = 1e-7;
            let outer = scene.material_at(std::array::from_fn(|i| p[i] + e * n[i]));
            let inner = scene.material_at(std::array::from_fn(|i| p[i] - e * n[i]));
            if inner == prim.material && ((outer == a && inner == b) || (outer == b && inner == a))
            {
                total += w;
            }
        };
        match &prim.shape {
            Shape::Sphere { centre, radius } => {
                let n = nu * nv;
                let w = 4.0 * PI * radius * radius / n as f64;
                for d in ctmesh::phantom::shape::fibonacci_sphere(n) {
                    add(std::array::from_fn(|i| centre[i] + radius * d[i]), d, w);
                }
            }
            Shape::Cylinder {
                a: pa,
                b: pb,
                radius,
            } => {
                let axis: [f64; 3] = std::array::from_fn(|i| pb[i] - pa[i]);
                let len = axis.iter().map(|x| x * x).sum::<f64>().sqrt();
                let u = axis.map(|x| x / len);
                let (e1, e2) = ctmesh::phantom::shape::perpendiculars(u);
                for i in 0..nu {
                    let t = (i as f64 + 0.5) / nu as f64 * 2.0 * PI;
                    let d: [f64; 3] = std::array::from_fn(|k| t.cos() * e1[k] + t.sin() * e2[k]);
                    for j in 0..nv {
                        let s = (j as f64 + 0.5) / nv as f64 * len;
                        let p = std::array::from_fn(|k| pa[k] + s * u[k] + radius * d[k]);
                        add(p, d, 2.0 * PI * radius * len / (nu * nv) as f64);
                    }
                    // The end discs, ring by ring.
                    for j in 0..nv {
                        let rho = (j as f64 + 0.5) / nv as f64 * radius;
                        let w = rho * (radius / nv as f64) * (2.0 * PI / nu as f64);
                        add(
                            std::array::from_fn(|k| pa[k] + rho * d[k]),
                            u.map(|x| -x),
                            w,
                        );
                        add(std::array::from_fn(|k| pb[k] + rho * d[k]), u, w);
                    }
                }
            }
            Shape::Cuboid {
                centre,
                half_size,
                axes,
            } => {
                for f in 0..3 {
                    let (g, h) = ((f + 1) % 3, (f + 2) % 3);
                    let w = 4.0 * half_size[g] * half_size[h] / (nu * nv) as f64;
                    for side in [-1.0, 1.0] {
                        let n = axes[f].map(|x| side * x);
                        for i in 0..nu {
                            let s = ((i as f64 + 0.5) / nu as f64 * 2.0 - 1.0) * half_size[g];
                            for j in 0..nv {
                                let t = ((j as f64 + 0.5) / nv as f64 * 2.0 - 1.0) * half_size[h];
                                let p = std::array::from_fn(|k| {
                                    centre[k]
                                        + side * half_size[f] * axes[f][k]
                                        + s * axes[g][k]
                                        + t * axes[h][k]
                                });
                                add(p, n, w);
                            }
                        }
                    }
                }
            }
            other => panic!("interface_area does not sample {}", other.kind()),
        }
    }
    total
}

#[test]
fn the_iso50_comparison_finds_the_spurious_aluminium_layer_between_air_and_steel() {
    // The three-material phantom: a steel pin and ball poke out of an aluminium block into
    // the air. ISO50's 50 % levels cross the blurred air-steel step at aluminium's value,
    // so it puts a thin aluminium layer on every air-steel face: there the edge mesh's faces
    // (air | steel) differ from ISO50's nearest (air | aluminium or aluminium | steel), and
    // ISO50's layer differs on both of its faces.
    let dir = tempfile::tempdir().unwrap();
    let scene = build(
        "fig2",
        &Options {
            size: None,
            seed: 1,
            psf: None,
            noise: None,
        },
    )
    .unwrap();
    let (vol, flags) = write(&scene, dir.path());
    let rep = dir.path().join("report");
    let mut args: Vec<String> = vec!["extract".into(), vol.display().to_string()];
    args.extend(flags.iter().cloned());
    args.extend(["--report".into(), rep.display().to_string(), "-q".into()]);
    run(&args);
    let r = read_report(&rep);
    let known = interface_area(&scene, 0, 2);
    let c = &r["iso50"];
    let (job, iso) = (f(&c["differing_area"]), f(&c["differing_area_iso50"]));
    eprintln!(
        "air-steel interface {known:.1}; differing area: edge mesh {job:.1} ({:+.1} %), ISO50 {iso:.1} ({:+.1} % of twice it); distance median {:.3} p95 {:.3}",
        100.0 * (job / known - 1.0),
        100.0 * (iso / (2.0 * known) - 1.0),
        f(&c["distance_median"]),
        f(&c["distance_p95"])
    );
    assert!(
        (known / 3024.0 - 1.0).abs() < 1e-3,
        "two 20×28×28 faces' worth: {known}"
    );
    // The blurred block's edges are rounded and the triple line sits about a voxel into the
    // steel in both meshes, so each has about 9 % less air-steel area than the sharp truth.
    assert!(
        (job / known - 1.0).abs() < 0.12,
        "edge mesh's differing area {job} against {known}"
    );
    assert!(
        (iso / (2.0 * known) - 1.0).abs() < 0.12,
        "ISO50's differing area {iso} against 2 × {known}"
    );
    // Exactly the edge mesh's air-steel faces differ (ISO50 has none), nothing else.
    let edge_air_steel = r["interfaces"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["indices"][0] == 0 && i["indices"][1] == 2)
        .map(|i| f(&i["area"]))
        .unwrap();
    assert!(
        (job - edge_air_steel).abs() < 0.01 * f(&c["area"]),
        "{job} vs {edge_air_steel}"
    );
    // ISO50 has no air-steel interface left; the edge mesh's is the truth's.
    let pair = |a: u64, b: u64| {
        c["pairs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["a"] == a && p["b"] == b)
            .cloned()
            .unwrap()
    };
    let air_steel = pair(0, 2);
    assert!(f(&air_steel["area_iso50"]) < 0.02 * known);
    assert_eq!(f(&air_steel["differing_area"]), f(&air_steel["area"]));
    // ISO50's layer: its air-aluminium face off the steel and its aluminium-steel face.
    assert!(f(&pair(0, 1)["differing_area_iso50"]) > 0.8 * known);
    assert!(f(&pair(1, 2)["differing_area_iso50"]) > 0.6 * known);
    // The layer is about 1.5 voxels thick (PSF 1.5): the surfaces lie about that apart
    // where it is, and coincide elsewhere.
    let (median, p95) = (
        f(&c["distance_median_voxels"]),
        f(&c["distance_p95_voxels"]),
    );
    assert!(
        median > 0.3 && median < 1.2 && p95 < 2.5,
        "distances {median} {p95}"
    );
    // The picture of where they differ most is a slice through the pin or the ball.
    let s = &c["slice"];
    assert!(s["differing_area"].as_f64().unwrap() > 0.0);
    let ids: Vec<&str> = r["pictures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    for id in [
        "slice-x",
        "slice-y",
        "slice-z",
        "render",
        "histogram",
        "differ-job",
        "differ-iso50",
    ] {
        assert!(ids.contains(&id), "picture {id} missing: {ids:?}");
    }
    // The job section: what the driver recorded.
    let j = &r["job"];
    assert!(j["edges"]["kept"].as_u64().unwrap() > 0);
    assert!(j["edges"]["sigma_voxels"].as_f64().unwrap() > 0.5);
    let stages: Vec<&str> = j["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    for st in [
        "edges", "offsets", "graphcut", "regions", "contour", "merge",
    ] {
        assert!(stages.contains(&st), "stage {st} missing: {stages:?}");
    }
    assert!(j["stages"][0]["peak_rss_bytes"].as_u64().unwrap() > 0);
    // The page is one file: no script, nothing from the network, every picture inline.
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    assert!(!html.to_ascii_lowercase().contains("<script"));
    assert!(!html.contains("http://") && !html.contains("https://"));
    assert_eq!(
        html.matches("<img src=\"data:image/png;base64,").count(),
        ids.len()
    );
}

#[test]
fn report_errors_are_one_line_naming_the_file_or_flag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("r").display().to_string();
    let missing = d.join("missing.ply").display().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["report".into(), missing.clone(), "-o".into(), out.clone()],
            "missing.ply",
        ),
        (
            vec!["report".into(), "mesh.obj".into(), "-o".into(), out.clone()],
            "MESH",
        ),
        (
            vec![
                "report".into(),
                missing.clone(),
                "-o".into(),
                out.clone(),
                "--dims".into(),
                "4,4,4".into(),
            ],
            "--volume",
        ),
    ];
    for (args, what) in cases {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = ctmesh(&refs);
        assert_ne!(code, 0, "{args:?}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: {err}");
        assert!(lines[0].contains(what), "{args:?}: {err}");
        assert_said_once(lines[0]);
    }
    // --truth needs --report; a truth of another size is refused before the job runs.
    let scene = build(
        "sphere",
        &Options {
            size: Some([16, 16, 16]),
            ..Options::default()
        },
    )
    .unwrap();
    let (vol, flags) = write(&scene, d);
    let other = build(
        "sphere",
        &Options {
            size: Some([20, 16, 16]),
            ..Options::default()
        },
    )
    .unwrap();
    let t = d.join("other.truth.json");
    std::fs::write(&t, Truth::of(&other).to_json()).unwrap();
    let mut args: Vec<String> = vec!["extract".into(), vol.display().to_string()];
    args.extend(flags);
    args.extend([
        "-o".into(),
        d.join("m.ply").display().to_string(),
        "--truth".into(),
        t.display().to_string(),
    ]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = ctmesh(&refs);
    assert_ne!(code, 0);
    assert!(err.contains("--report"), "{err}");
    args.extend(["--report".into(), out.clone()]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, _, err) = ctmesh(&refs);
    assert_ne!(code, 0);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--truth") && err.contains("20×16×16"), "{err}");
    assert!(
        !d.join("m.ply").exists() && !d.join("r").exists(),
        "nothing written"
    );
}
