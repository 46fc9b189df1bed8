//! `ctmesh demo`: the README's first command. Makes the three-material phantom (air,
//! aluminium, steel with triple junctions), describes it, and runs the whole job on it — the
//! edge-based method (as PLY, STL solids, VTK PolyData and a coloured PLY, with its report
//! in `report/`, which compares it with ISO50 and, since the demo knows the truth, both with
//! the truth) and the ISO50 baseline — writing everything into `--dir`; it prints both
//! methods' accuracy against the truth, and draws the README's pictures of it: the middle z-slice of the edge run (`three_slice.png`),
//! the edge mesh rendered (`three_render.png`) and the histogram with the materials'
//! ranges (`three_histogram.png`).

use anyhow::{Context, Result};
use clap::Parser;

use crate::cli::{Cli, Command, DemoArgs};
use crate::mesh::{check, read_ply};
use crate::phantom::Truth;
use crate::phantom::named::{Options, build};

fn run_cli(args: &[String]) -> Result<()> {
    let cli = Cli::try_parse_from(args)
        .map_err(|e| anyhow::anyhow!("{}", e.to_string().lines().next().unwrap_or("")))?;
    match cli.command {
        Command::Extract(a) => super::extract::run(&a),
        Command::Info(a) => super::info::run(&a),
        Command::Slice(a) => super::slice::run(&a),
        Command::Render(a) => super::render::run(&a),
        _ => unreachable!("the demo runs info, extract, slice and render"),
    }
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let dir = &args.dir;
    std::fs::create_dir_all(dir).with_context(|| format!("--dir {}", dir.display()))?;
    let run = crate::config::RunConfig::from_args(&args.run)?;
    let driver = run.driver()?;
    let scene = build(
        "three",
        &Options {
            size: None,
            seed: 1,
            psf: None,
            noise: None,
        },
    )?;
    let volume = dir.join("three.nrrd");
    let h = super::phantom::default_slab_height(&scene);
    super::phantom::generate(&scene, &volume, &driver, h)?;
    let truth = Truth::of(&scene);
    println!(
        "1. phantom: {} (truth in {})",
        volume.display(),
        dir.join("three.truth.json").display()
    );
    println!("   materials: {}", truth.flags);

    let p = |name: &str| dir.join(name).display().to_string();
    let mut common: Vec<String> = truth.flags.split_whitespace().map(String::from).collect();
    if let Some(b) = &args.run.brick {
        common.extend(["--brick".into(), b.clone()]);
    }
    if let Some(t) = args.run.threads {
        common.extend(["--threads".into(), t.to_string()]);
    }
    let quiet = args.run.quiet;
    if quiet {
        common.push("-q".into());
    }

    println!("2. ctmesh info {}", volume.display());
    run_cli(&["ctmesh".into(), "info".into(), volume.display().to_string()])?;

    let edge_out = p("three.ply");
    let mut a: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        volume.display().to_string(),
    ];
    a.extend(common.iter().cloned());
    let report_dir = dir.join("report");
    a.extend([
        "-o".into(),
        edge_out.clone(),
        "--edge-points".into(),
        p("three_edges.ply"),
        "--labels".into(),
        p("three_labels.nrrd"),
        "--report".into(),
        report_dir.display().to_string(),
        "--truth".into(),
        p("three.truth.json"),
    ]);
    println!("3. ctmesh extract (edge method, with its report) → {edge_out}");
    run_cli(&a)?;
    let mut a: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        volume.display().to_string(),
    ];
    a.extend(common.iter().cloned());
    a.extend(["-o".into(), p("three.stl")]);
    run_cli(&a)?;
    // The same mesh for other viewers: ParaView (VTK XML PolyData with the materials as
    // cell arrays) and MeshLab (a PLY with the pairs' colours per face).
    for (out, extra) in [("three.vtp", None), ("three_colors.ply", Some("--colors"))] {
        let mut a: Vec<String> = vec![
            "ctmesh".into(),
            "extract".into(),
            volume.display().to_string(),
        ];
        a.extend(common.iter().cloned());
        a.extend(["-o".into(), p(out)]);
        a.extend(extra.map(String::from));
        run_cli(&a)?;
    }
    let iso_out = p("three_iso.ply");
    let mut a: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        volume.display().to_string(),
    ];
    a.extend(common.iter().cloned());
    a.extend([
        "-o".into(),
        iso_out.clone(),
        "--method".into(),
        "iso".into(),
    ]);
    println!("4. ctmesh extract --method iso (the ISO50 baseline) → {iso_out}");
    run_cli(&a)?;

    for (what, path) in [("edge method", &edge_out), ("ISO50", &iso_out)] {
        let mesh = read_ply(std::path::Path::new(path))?;
        let c = check(&mesh);
        println!(
            "   {what}: {} vertices, {} triangles; every material closed and manifold: {}",
            mesh.vertices.len(),
            mesh.faces.len(),
            c.problems().is_empty()
        );
    }
    print_accuracy(&report_dir)?;
    println!(
        "   one closed solid (STL) per material: {}",
        ["air", "aluminium", "steel"]
            .map(|m| p(&format!("{m}.stl")))
            .join(", ")
    );
    println!(
        "   for ParaView: {}; coloured by material pair (MeshLab): {}",
        p("three.vtp"),
        p("three_colors.ply")
    );

    // The pictures: what the edge run saw and made.
    let volume_s = volume.display().to_string();
    let materials: Vec<String> = truth.flags.split_whitespace().map(String::from).collect();
    let mut run_flags: Vec<String> = Vec::new();
    if let Some(t) = args.run.threads {
        run_flags.extend(["--threads".into(), t.to_string()]);
    }
    if quiet {
        run_flags.push("-q".into());
    }
    let slice_out = p("three_slice.png");
    println!("5. pictures: ctmesh slice → {slice_out}");
    let mut a: Vec<String> = vec!["ctmesh".into(), "slice".into(), volume_s.clone()];
    a.extend(materials.iter().cloned());
    a.extend([
        "--mesh".into(),
        edge_out.clone(),
        "--edge-points".into(),
        p("three_edges.ply"),
        "-o".into(),
        slice_out,
    ]);
    a.extend(run_flags.iter().cloned());
    run_cli(&a)?;
    let render_out = p("three_render.png");
    println!("   ctmesh render → {render_out}");
    let mut a: Vec<String> = vec![
        "ctmesh".into(),
        "render".into(),
        edge_out.clone(),
        "-o".into(),
        render_out,
        "--size".into(),
        "800,600".into(),
        "--names".into(),
        truth
            .scene
            .materials
            .iter()
            .map(|m| m.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
    ];
    a.extend(run_flags.iter().cloned());
    run_cli(&a)?;
    let hist_out = p("three_histogram.png");
    println!("   ctmesh info --histogram → {hist_out}");
    let mut a: Vec<String> = vec![
        "ctmesh".into(),
        "info".into(),
        volume_s,
        "--histogram".into(),
        hist_out,
    ];
    a.extend(materials.iter().cloned());
    a.extend(run_flags.iter().cloned());
    // The description was printed in step 2; here only the picture is wanted.
    run_quiet_info(&a)?;
    Ok(())
}

/// The accuracy of both methods against the phantom's truth, and the report's main
/// figures, as the edge run's report (`--truth`) holds them.
fn print_accuracy(report_dir: &std::path::Path) -> Result<()> {
    let path = report_dir.join("report.json");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let r: serde_json::Value =
        serde_json::from_str(&text).with_context(|| path.display().to_string())?;
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "   against the truth (vertex error in voxels; spurious area: interfaces farther than a voxel from every true one; label accuracy: the truth's materials on both sides):"
    );
    for (what, key) in [("edge method", "job"), ("ISO50      ", "iso50")] {
        let a = &r["accuracy"][key];
        if a.is_null() {
            continue;
        }
        let comps: Vec<String> = a["components"]
            .as_array()
            .map(|c| {
                c.iter()
                    .map(|p| format!("{}/{}", p[0], p[1]))
                    .collect::<Vec<_>>()
            })
            .unwrap_or_default();
        println!(
            "     {what}: median error {:.3} (p95 {:.3}), spurious area {:.2} %, label accuracy {:.2} %, components (mesh/truth) {}",
            f(&a["median"]),
            f(&a["p95"]),
            100.0 * f(&a["spurious"]),
            100.0 * f(&a["label_accuracy"]),
            comps.join(" ")
        );
    }
    let volumes: Vec<String> = r["materials"]
        .as_array()
        .map(|ms| {
            ms.iter()
                .map(|m| {
                    format!(
                        "{} {}",
                        m["name"].as_str().unwrap_or("?"),
                        crate::stats::fmt_num(f(&m["volume"]))
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    println!(
        "   report: {} ({} components; volumes {}; {:.2} % of the surface differs from ISO50's)",
        report_dir.join("report.html").display(),
        r["components"].as_array().map_or(0, Vec::len),
        volumes.join(", "),
        100.0 * f(&r["iso50"]["differing_fraction"])
    );
    Ok(())
}

/// `ctmesh info` for its picture only: its report goes nowhere.
fn run_quiet_info(args: &[String]) -> Result<()> {
    let cli = Cli::try_parse_from(args)
        .map_err(|e| anyhow::anyhow!("{}", e.to_string().lines().next().unwrap_or("")))?;
    match cli.command {
        Command::Info(a) => super::info::analyse_and_draw(&a).map(|_| ()),
        _ => unreachable!("called with info arguments"),
    }
}
