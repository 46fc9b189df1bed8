//! `ctmesh report MESH.ply -o DIR`, and the report that `ctmesh extract … --report DIR`
//! writes after its mesh: the analysis of [`crate::report`], the ISO50 baseline run on the
//! same volume through the driver, the pictures drawn from the volume's slices, and the
//! three files.
//!
//! From a job the mesh is the per-material solids (the contouring's box closure included,
//! [`crate::config::ExtractConfig::writes_solids`]), so every material is a closed solid.
//! From a PLY alone it is the interface mesh as `extract` writes it: with `--volume` its box
//! is known (the surrounding material's volume, the caps, which components touch the
//! border), without it those figures are left out.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};

use crate::cli::{Method, ReportArgs, TuningArgs};
use crate::config::{ExtractConfig, RunConfig, flag_error, open_options, read_materials};
use crate::materials::Material;
use crate::mesh::points::read_points;
use crate::mesh::{Frame, Mesh, OUTSIDE, Solids, read_ply};
use crate::phantom::Truth;
use crate::phantom::accuracy::{figures, truth_components};
use crate::picture::histogram::{self, Band};
use crate::picture::render::{RenderOptions, View, render};
use crate::picture::slice::{self, AXES, Marker, Plane, SliceInput, markers, section};
use crate::pipeline::Driver;
use crate::pipeline::extract;
use crate::report::pictures::report_scale;
use crate::report::{
    Accuracy, Job, MeshSummary, Picture, Report, Surface, VolumeBox, VolumeSummary, analyse,
    compare, interface_mesh,
};
use crate::volume::{self, Volume};

/// The edge-points near a slice, for its picture.
pub type MarkersFor<'a> = &'a dyn Fn(&Plane) -> Vec<Marker>;

/// What a report is made from.
pub struct Inputs<'a> {
    /// The flag that named the report's folder, for errors.
    pub flag: &'static str,
    pub title: String,
    /// Where the mesh came from, for the page.
    pub source: String,
    /// The per-material solids of a job, or a PLY as `extract` writes it.
    pub mesh: &'a Mesh,
    pub names: Vec<String>,
    pub materials: Vec<Material>,
    /// The volume and its path, when known.
    pub volume: Option<(&'a dyn Volume, &'a Path)>,
    /// The settings to run ISO50 with on the volume; `None` leaves the comparison out,
    /// `iso_note` saying why.
    pub iso: Option<ExtractConfig>,
    pub iso_note: Option<String>,
    pub markers: Option<MarkersFor<'a>>,
    pub job: Option<Job>,
    pub truth: Option<(Truth, PathBuf)>,
    /// Brick edge for the histogram's passes over the volume.
    pub brick: [u64; 3],
}

/// Reads a truth file given with `flag`, checked against the volume's size.
pub fn read_truth(flag: &str, path: &Path, dims: Option<[u64; 3]>) -> Result<Truth> {
    let t = Truth::read(path).map_err(|e| anyhow!("{flag}: {e}"))?;
    if let Some(d) = dims
        && d != t.scene.size
    {
        return Err(flag_error(
            flag,
            format!(
                "{}: the truth is of a {}×{}×{} volume, the input is {}×{}×{}",
                path.display(),
                t.scene.size[0],
                t.scene.size[1],
                t.scene.size[2],
                d[0],
                d[1],
                d[2]
            ),
        )
        .into());
    }
    Ok(t)
}

/// A slice of `vol` with `mesh`'s interfaces (and `marks`) drawn on it. A slice longer than
/// [`MAX_SLICE`] voxels is drawn from every `k`-th voxel (nearest, no filtering) so the
/// picture stays a page's; the lines and edge-points keep their full-resolution positions.
fn slice_image(
    vol: &dyn Volume,
    plane: Plane,
    window: [f64; 2],
    names: &[String],
    mesh: &Mesh,
    marks: &[Marker],
    what: &str,
) -> crate::picture::raster::Image {
    let info = vol.info();
    let [nu, nv] = plane.size();
    let k = nu.max(nv).div_ceil(MAX_SLICE).max(1);
    let [au, av] = plane.axes();
    let mut dims = plane.dims;
    dims[au] = nu.div_ceil(k);
    dims[av] = nv.div_ceil(k);
    let shown = Plane {
        dims,
        axis: plane.axis,
        index: plane.index,
    };
    // One row of the plane at a time, every k-th of them.
    let full = plane.extent();
    let mut row = vec![0f32; nu as usize];
    let mut values = Vec::with_capacity((dims[au] * dims[av]) as usize);
    for v in (0..nv).step_by(k as usize) {
        let mut e = full;
        e.min[av] = full.min[av] + v as i64;
        e.max[av] = e.min[av] + 1;
        vol.read_box(&e, &mut row);
        values.extend(row.iter().step_by(k as usize));
    }
    let to_shown = |c: f64| (c + 0.5) / k as f64 - 0.5;
    let mut segments = section(mesh, &Frame::of(info), &plane);
    for s in &mut segments {
        s.a = s.a.map(to_shown);
        s.b = s.b.map(to_shown);
    }
    let marks: Vec<Marker> = marks
        .iter()
        .map(|m| Marker {
            pos: m.pos.map(to_shown),
            ..*m
        })
        .collect();
    let caption = format!(
        "{} = {} (0..{}){}, {what}",
        AXES[plane.axis],
        plane.index,
        info.dims[plane.axis] - 1,
        if k > 1 {
            format!(", every {k}th voxel")
        } else {
            String::new()
        }
    );
    slice::draw(&SliceInput {
        plane: shown,
        values: &values,
        window,
        names,
        markers: &marks,
        segments: &segments,
        scale: report_scale(shown.size()),
        caption,
    })
    .0
}

/// The longest side of a report's slice, in voxels drawn.
pub const MAX_SLICE: u64 = 1024;

/// Makes the report of `inp` and writes it into `dir`.
pub fn make(dir: &Path, inp: Inputs, driver: &Driver) -> Result<Report> {
    let progress = driver.progress().clone();
    let info = inp.volume.map(|(v, _)| v.info().clone());
    let bounds = info.as_ref().map(VolumeBox::of);
    let solids_given = inp
        .mesh
        .front
        .iter()
        .chain(&inp.mesh.back)
        .any(|&m| m == OUTSIDE);
    let clock = std::time::Instant::now();
    let a = driver.pool().install(|| analyse(inp.mesh, bounds.as_ref()));
    progress.message(&format!(
        "report: {} components of {} materials ({:.2} s)",
        a.components.len(),
        a.materials.len(),
        clock.elapsed().as_secs_f64()
    ));
    let interfaces = if solids_given {
        interface_mesh(inp.mesh)
    } else {
        inp.mesh.clone()
    };
    let mut report = Report::new(
        inp.title.clone(),
        MeshSummary {
            source: inp.source.clone(),
            vertices: interfaces.vertices.len(),
            faces: interfaces.faces.len(),
        },
        inp.volume
            .zip(info.as_ref())
            .map(|((_, p), i)| VolumeSummary::of(p, i)),
        &inp.names,
        &inp.materials,
        &a,
    );
    report.job = inp.job;
    let mut pictures: Vec<Picture> = Vec::new();

    // ISO50 on the same volume.
    let mut iso_mesh: Option<Mesh> = None;
    match (&inp.iso, inp.volume, bounds.as_ref()) {
        (Some(cfg), Some((vol, _)), Some(b)) => {
            let mut solids = Solids::new();
            extract::mesh_iso_in(cfg, vol, driver, None, None, &mut solids)?;
            let iso = solids.finish();
            let clock = std::time::Instant::now();
            let c = driver
                .pool()
                .install(|| compare(&Surface::of(&interfaces, b), &Surface::of(&iso, b), b));
            progress.message(&format!(
                "report: against ISO50 {:.2} % of the surface differs ({} of {}), distance median {} p95 {} ({:.2} s)",
                100.0 * c.differing_fraction,
                crate::stats::fmt_num(c.differing_area),
                crate::stats::fmt_num(c.area),
                crate::stats::fmt_num(c.distance_median),
                crate::stats::fmt_num(c.distance_p95),
                clock.elapsed().as_secs_f64()
            ));
            let clock = std::time::Instant::now();
            let ia = driver.pool().install(|| analyse(&iso, Some(b)));
            progress.message(&format!(
                "report: ISO50's volumes ({:.2} s)",
                clock.elapsed().as_secs_f64()
            ));
            report.with_iso50(c, &ia);
            iso_mesh = Some(interface_mesh(&iso));
        }
        _ => {
            report.iso50_note = Some(inp.iso_note.clone().unwrap_or_else(|| {
                "Not compared: the comparison needs the volume (--volume) and the materials (-m)."
                    .into()
            }));
        }
    }

    // Accuracy against a phantom's truth.
    if let Some((t, path)) = &inp.truth {
        let comps = truth_components(&t.scene, 2);
        report.accuracy = Some(Accuracy {
            truth: path.display().to_string(),
            job: figures(&t.scene, &interfaces, &comps),
            iso50: iso_mesh.as_ref().map(|m| figures(&t.scene, m, &comps)),
            truth_components: comps,
        });
    }

    // Pictures.
    if let (Some((vol, vpath)), Some(info)) = (inp.volume, info.as_ref()) {
        let have_values = !inp.materials.is_empty();
        let window = if have_values {
            slice::window(&inp.materials)
        } else {
            let r = crate::commands::info::analyse(vol, driver, inp.brick).range;
            [r.min, r.max]
        };
        for axis in [2usize, 1, 0] {
            let plane = Plane::new(info.dims, axis, info.dims[axis] / 2)?;
            let marks = inp.markers.map(|f| f(&plane)).unwrap_or_default();
            let what = if marks.is_empty() {
                "interfaces"
            } else {
                "edge-points, interfaces"
            };
            let img = slice_image(vol, plane, window, &inp.names, &interfaces, &marks, what);
            pictures.push(Picture::new(
                &format!("slice-{}", AXES[axis]),
                &format!("Middle {} slice", AXES[axis]),
                format!(
                    "Voxels {} = {}, grey from {} to {}; the mesh's interfaces as lines coloured by material pair{}.",
                    AXES[axis],
                    plane.index,
                    crate::stats::fmt_num(window[0]),
                    crate::stats::fmt_num(window[1]),
                    if marks.is_empty() {
                        String::new()
                    } else {
                        format!(
                            ", the {} edge-points within half a voxel as discs split along their normal in the colours of their two sides' materials",
                            marks.len()
                        )
                    }
                ),
                &img,
            ));
        }
        if let (Some(c), Some(iso)) = (&report.iso50, &iso_mesh)
            && let Some(s) = c.slice
        {
            let plane = Plane::new(info.dims, s.axis, s.index)?;
            for (id, mesh, who) in [
                ("differ-job", &interfaces, "this mesh"),
                ("differ-iso50", iso, "ISO50"),
            ] {
                let img = slice_image(vol, plane, window, &inp.names, mesh, &[], who);
                pictures.push(Picture::new(
                    id,
                    &format!("Where the surfaces differ most: {who}"),
                    format!(
                        "The {} slice {} holds the most differing area ({} of both surfaces' differing faces); {who}'s interfaces drawn on it.",
                        AXES[s.axis],
                        s.index,
                        crate::stats::fmt_num(s.differing_area)
                    ),
                    &img,
                ));
            }
        }
        if have_values {
            let r = crate::commands::info::analyse(vol, driver, inp.brick);
            let bands: Vec<Band> = inp
                .materials
                .iter()
                .map(|m| Band {
                    name: m.name.clone(),
                    value: m.value,
                    tol: m.tol,
                })
                .collect();
            let shown = vpath.file_name().map_or_else(
                || vpath.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            let (img, _) = histogram::draw(
                &r.histogram,
                &bands,
                &format!("{shown}: value histogram, log counts"),
                false,
            );
            pictures.push(Picture::new(
                "histogram",
                "Histogram",
                "The volume's values (log counts) with each material's range value ± tol shaded in its colour.".into(),
                &img,
            ));
        }
    }
    if !interfaces.faces.is_empty() {
        let opts = RenderOptions {
            width: 800,
            height: 600,
            view: View::Iso,
        };
        let r = driver
            .pool()
            .install(|| render(&interfaces, &inp.names, &opts));
        pictures.push(Picture::new(
            "render",
            "The mesh",
            "Seen from (+1, +1, +1), z up, orthographic; faces coloured by material pair, darker where seen from behind.".into(),
            &r.image,
        ));
    }
    report.pictures = pictures.iter().map(Picture::info).collect();
    let paths =
        crate::report::write(dir, &report, &pictures).map_err(|e| anyhow!("{}: {e}", inp.flag))?;
    progress.message(&format!(
        "report: {} materials, {} components; wrote {}",
        report.materials.len(),
        report.components.len(),
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    Ok(report)
}

/// The settings of an ISO50 run for a report of `cfg`'s job: the same volume, materials and
/// bricks, no outputs, no work folder (its checkpoints would be the job's contouring's), the
/// box closure on (the solids' volumes).
pub fn iso_config(cfg: &ExtractConfig, dir: &Path) -> ExtractConfig {
    let mut c = cfg.clone();
    c.method = Method::Iso;
    c.output = None;
    c.labels = None;
    c.edge_points = None;
    c.work_dir = None;
    c.resume = false;
    c.report = Some(dir.to_path_buf());
    c
}

/// `ctmesh report MESH.ply -o DIR [--volume V -m …]`.
pub fn run(args: &ReportArgs) -> Result<()> {
    if !crate::fsutil::has_extension(&args.mesh, "ply") {
        return Err(flag_error(
            "MESH",
            format!("{}: expected a .ply file", args.mesh.display()),
        )
        .into());
    }
    crate::config::report_dir("-o/--output", &args.output)?;
    let raw_given = args.raw.dims.is_some()
        || args.raw.dtype.is_some()
        || args.raw.spacing.is_some()
        || args.raw.origin.is_some()
        || args.raw.big_endian;
    if args.volume.is_none() && raw_given {
        return Err(flag_error(
            "--dims/--dtype/--spacing/--origin/--big-endian",
            "describe a raw --volume: give --volume V",
        )
        .into());
    }
    let run = RunConfig::from_args(&args.run)?;
    let driver = run.driver()?;
    let mats = read_materials(&args.materials)?;
    let mesh = read_ply(&args.mesh)?;
    if !mats.is_empty() {
        for w in crate::materials::validate(&mats)? {
            eprintln!("ctmesh: warning: {w}");
        }
    }
    if let Some(m) = mesh.max_material()
        && !mats.is_empty()
        && m as usize >= mats.len()
    {
        return Err(flag_error(
            "-m/--material",
            format!(
                "{} has faces of material {m}, but {} materials are given",
                args.mesh.display(),
                mats.len()
            ),
        )
        .into());
    }
    let names: Vec<String> = mats.iter().map(|m| m.name.clone()).collect();
    let vol = match &args.volume {
        Some(p) => Some(volume::open(p, &open_options(&args.raw)?)?),
        None => None,
    };
    let dims = vol.as_ref().map(|v| v.info().dims);
    let truth = match &args.truth {
        Some(p) => Some((read_truth("--truth", p, dims)?, p.clone())),
        None => None,
    };
    let (iso, iso_note) = match (&args.volume, args.no_iso50, mats.len()) {
        (_, true, _) => (None, Some("Not compared (--no-iso50).".to_string())),
        (None, _, _) => (
            None,
            Some("Not compared: the comparison runs ISO50 on the volume (--volume).".into()),
        ),
        (Some(_), _, n) if n < 2 => (
            None,
            Some(
                "Not compared: ISO50 needs the materials the mesh was made with (-m NAME=VALUE±TOL …)."
                    .into(),
            ),
        ),
        (Some(p), _, _) => {
            let input = crate::cli::InputArgs {
                input: p.clone(),
                raw: args.raw.clone(),
            };
            let tuning = TuningArgs {
                psf: None,
                smooth: None,
                thresholds: crate::cli::ThresholdArg::Blur,
                subvoxel: crate::cli::SubvoxelArg::Gaussian,
                normals: crate::cli::NormalsArg::Gradient,
                data_term: crate::cli::DataTermArg::Robust,
                lambda: 1.0,
                max_steps: crate::stage::offsets::DEFAULT_MAX_STEPS,
                floor: crate::cli::FloorArg::Values,
                curvature_correction: false,
            };
            let cfg = ExtractConfig::for_phases(&input, &args.materials, &tuning, run.clone())?;
            (Some(iso_config(&cfg, &args.output)), None)
        }
    };
    let points = match &args.edge_points {
        Some(ep) => read_points(ep).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => anyhow!("--edge-points: {e}"),
            _ => anyhow!("--edge-points: {}: {e}", ep.display()),
        })?,
        None => Vec::new(),
    };
    let marks_for = |plane: &Plane| -> Vec<Marker> {
        let Some(v) = &vol else {
            return Vec::new();
        };
        let info = v.info();
        let inv = info.spacing.map(|s| 1.0 / s);
        markers(
            points.iter().map(|r| {
                let p: [f64; 3] =
                    std::array::from_fn(|a| (r.pos[a] as f64 - info.origin[a]) * inv[a]);
                (p, r.normal, [r.label_plus, r.label_minus])
            }),
            info.spacing,
            plane,
        )
    };
    let shown = args.mesh.file_name().map_or_else(
        || args.mesh.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let inputs = Inputs {
        flag: "-o/--output",
        title: format!("ctmesh report: {shown}"),
        source: args.mesh.display().to_string(),
        mesh: &mesh,
        names,
        materials: mats,
        volume: vol
            .as_ref()
            .zip(args.volume.as_deref())
            .map(|(v, p)| (v as &dyn Volume, p)),
        iso,
        iso_note,
        markers: Some(&marks_for),
        job: None,
        truth,
        brick: run.brick,
    };
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("-o/--output {}", args.output.display()))?;
    crate::pipeline::install_interrupt_handler()?;
    let r = make(&args.output, inputs, &driver)?;
    if !args.run.quiet {
        print_summary(&r, &args.output);
    }
    Ok(())
}

/// A few lines on stdout: the materials, the components, the comparison.
pub fn print_summary(r: &Report, dir: &Path) {
    for m in &r.materials {
        println!(
            "  {:<12} volume {:>12}  area {:>12}  {} components",
            m.name,
            m.volume.map_or("-".to_string(), crate::stats::fmt_num),
            crate::stats::fmt_num(m.area),
            m.components
        );
    }
    if let Some(c) = &r.iso50 {
        println!(
            "  against ISO50: {:.2} % of the surface differs ({} of {}), distance median {} p95 {}",
            100.0 * c.differing_fraction,
            crate::stats::fmt_num(c.differing_area),
            crate::stats::fmt_num(c.area),
            crate::stats::fmt_num(c.distance_median),
            crate::stats::fmt_num(c.distance_p95)
        );
    }
    println!(
        "  report: {}",
        crate::report::paths(dir)
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
}
