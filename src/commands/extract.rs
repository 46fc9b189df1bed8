//! `ctmesh extract`: the main job (CONTRACT.md).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::Interrupted;
use crate::cli::{ExtractArgs, Method};
use crate::config::{ExtractConfig, MeshFormat};
use crate::mesh::obj::write_obj;
use crate::mesh::ply::{PlyFormat, PlyWriter};
use crate::mesh::points::{PointRecord, write_points_from};
use crate::mesh::stl::write_stl_of;
use crate::mesh::threemf::write_3mf;
use crate::mesh::{Beyond, Mesh, MeshError, MeshOut, Solids, Tee, VtpWriter};
use crate::phantom::Truth;
use crate::picture::slice::{Marker, Plane, markers};
use crate::pipeline::extract::{self, EdgeResult};
use crate::pipeline::extract::{ExtractError, MeshReport};
use crate::pipeline::job::{Fingerprint, Manifest, WorkDir};
use crate::pipeline::{Halt, Memory};
use crate::report::Job;
use crate::volume::writer::NrrdBrickWriter;
use crate::volume::{self, Volume};

pub fn run(args: &ExtractArgs) -> Result<()> {
    let mut cfg = ExtractConfig::from_args(args)?;
    let vol = volume::open(&cfg.input, &cfg.open)?;
    let driver = cfg.run.driver()?;
    if cfg.auto_materials {
        let flags = suggest_materials(&mut cfg, &vol, &driver)?;
        crate::commands::write_stdout(format!("{flags}\n").as_bytes()).context("stdout")?;
    }
    for w in &cfg.warnings {
        eprintln!("ctmesh: warning: {w}");
    }
    let truth = match &cfg.truth {
        Some(p) => Some((
            super::report::read_truth("--truth", p, Some(vol.info().dims))?,
            p.clone(),
        )),
        None => None,
    };
    let work = match &cfg.work_dir {
        Some(dir) => {
            let fp = Fingerprint::of(vol.info(), vol.data(), driver.pool());
            WorkDir::open(dir, cfg.resume, &Manifest::new(fp, cfg.job_parameters()))?
        }
        None => WorkDir::temporary()?,
    };
    if let Some(d) = &cfg.report {
        std::fs::create_dir_all(d).with_context(|| format!("--report {}", d.display()))?;
    }
    crate::pipeline::install_interrupt_handler()?;
    let r = run_job(&cfg, &vol, &driver, &work, truth);
    match r {
        Err(e)
            if matches!(
                e.downcast_ref(),
                Some(ExtractError::Halt(Halt::Interrupted))
            ) =>
        {
            Err(match &cfg.work_dir {
                Some(d) => anyhow::Error::new(Interrupted(format!(
                    "interrupted; finished work is saved in {0}: go on with --resume --work-dir {0}",
                    d.display()
                ))),
                None => anyhow::Error::new(Interrupted(
                    "interrupted (give --work-dir DIR to make a job resumable)".into(),
                )),
            })
        }
        r => r,
    }
}

/// `--materials auto`: the materials the volume suggests ([`crate::pipeline::info`]) become
/// the job's, as if given with `-m`; returns those flags, one line. Fewer than two is an
/// error that names what was found.
pub fn suggest_materials(
    cfg: &mut ExtractConfig,
    vol: &dyn Volume,
    driver: &crate::pipeline::Driver,
) -> Result<String> {
    let a = crate::pipeline::info::analyse(vol, driver, cfg.run.brick);
    let s = a.suggestions;
    if s.materials.len() < 2 {
        let found = match s.materials.first() {
            Some(m) => format!("only {}", m.flag()),
            None => "none".to_string(),
        };
        return Err(crate::config::flag_error(
            "--materials",
            format!(
                "auto: {} suggests fewer than two materials ({found}); give them with -m NAME=VALUE+-TOL (see ctmesh info)",
                cfg.input.display()
            ),
        )
        .into());
    }
    cfg.materials = s.to_materials();
    cfg.warnings = crate::materials::validate(&cfg.materials)?;
    driver.progress().message(&format!(
        "--materials auto: {} materials suggested from the edges and the histogram (blur {}, noise {}); the run is repeated exactly with the -m flags printed",
        s.materials.len(),
        s.sigma
            .map_or("-".to_string(), |x| format!("{x:.2} voxels")),
        crate::stats::fmt_num(s.noise)
    ));
    Ok(s.flags())
}

fn run_job(
    cfg: &ExtractConfig,
    vol: &volume::MappedVolume,
    driver: &crate::pipeline::Driver,
    work: &WorkDir,
    truth: Option<(Truth, PathBuf)>,
) -> Result<()> {
    let w = Some(work);
    match cfg.method {
        Method::Edge => {
            let mut r = extract::edges_and_labels_in(cfg, vol, driver, w)?;
            // The offset-points served the graph-cut; meshing needs only the edge-points
            // and their labels (two 56-byte offset-points per edge-point freed).
            drop(std::mem::take(&mut r.offsets));
            if let Some(p) = &cfg.edge_points {
                write_edge_points(p, &r, vol, cfg.ascii)
                    .with_context(|| format!("--edge-points {}", p.display()))?;
            }
            if r.report.kept == 0 {
                eprintln!(
                    "ctmesh: warning: no edge was found in {}",
                    cfg.input.display()
                );
            }
            driver.progress().message(&format!(
                "edges: blur {} ({}), thresholds {:.4} / {:.4}, {} candidates, {} kept, {} moved onto their fitted step, {} onto a thin part's face; offsets: {} capped of {}; graph: {} edges, {} components, {} rounds, {} labels changed by the graph-cut (energy {:.6e} to {:.6e}; {} cut blocks, {} sweeps, {} block solves)",
                r.report.sigma_voxels.map_or("-".to_string(), |s| format!("{s:.3} voxels")),
                r.report.sigma_source,
                r.report.t_high,
                r.report.t_low,
                r.report.candidates,
                r.report.kept,
                r.report.refined,
                r.report.thin_placed,
                r.report.stops_capped,
                r.report.offset_points,
                r.report.graph_edges,
                r.report.components,
                r.report.max_rounds,
                r.report.changed_by_graphcut,
                r.report.energy_initial,
                r.report.energy_final,
                r.report.cut_blocks,
                r.report.sweeps,
                r.report.block_solves,
            ));
            if cfg.output.is_some() || cfg.labels.is_some() || cfg.report.is_some() {
                let mut labels = label_writer(cfg, vol)?;
                let mut out = MeshOutput::create(cfg)?;
                // With a report the solids are kept beside the output as it is written.
                let mut solids = Solids::new();
                let mut both = None;
                let sink = with_solids(cfg, &mut out, &mut solids, &mut both);
                let m = extract::mesh_edges_in(cfg, vol, driver, &r, labels.as_mut(), w, sink)?;
                finish(cfg, m.clone(), out, labels, driver)?;
                if let Some(dir) = &cfg.report {
                    job_report(cfg, vol, driver, dir, Some(&r), m, solids.finish(), truth)?;
                }
            }
        }
        Method::Iso => {
            let mut labels = label_writer(cfg, vol)?;
            let mut out = MeshOutput::create(cfg)?;
            let mut solids = Solids::new();
            let mut both = None;
            let sink = with_solids(cfg, &mut out, &mut solids, &mut both);
            let m = extract::mesh_iso_in(cfg, vol, driver, labels.as_mut(), w, sink)?;
            finish(cfg, m.clone(), out, labels, driver)?;
            if let Some(dir) = &cfg.report {
                job_report(cfg, vol, driver, dir, None, m, solids.finish(), truth)?;
            }
        }
    }
    Ok(())
}

/// Where the mesh goes: the output, and with a report (which needs the solids) the solids
/// beside it, through `both`.
fn with_solids<'a>(
    cfg: &ExtractConfig,
    out: &'a mut MeshOutput,
    solids: &'a mut Solids,
    both: &'a mut Option<Tee<'a>>,
) -> &'a mut dyn MeshOut {
    if cfg.report.is_some() {
        both.insert(Tee(out, solids))
    } else {
        out
    }
}

/// The job's report (`--report DIR`): the driver's figures so far, the solids just made,
/// and for the edge method the edge-points for the slices and the ISO50 baseline.
#[allow(clippy::too_many_arguments)]
fn job_report(
    cfg: &ExtractConfig,
    vol: &volume::MappedVolume,
    driver: &crate::pipeline::Driver,
    dir: &Path,
    edges: Option<&EdgeResult>,
    mesh: MeshReport,
    solids: Mesh,
    truth: Option<(Truth, PathBuf)>,
) -> Result<()> {
    let progress = driver.progress();
    let job = Job {
        input: cfg.input.display().to_string(),
        method: format!("{:?}", cfg.method).to_lowercase(),
        materials: cfg.materials.clone(),
        parameters: cfg.job_parameters(),
        threads: driver.threads(),
        edges: edges.map(|r| r.report.clone()),
        mesh,
        seconds: progress.elapsed(),
        peak_rss_bytes: Memory::now().peak_rss_bytes,
        stages: progress.stages(),
    };
    let spacing = vol.info().spacing;
    let marks_for = |plane: &Plane| -> Vec<Marker> {
        match edges {
            Some(r) => markers(
                r.points.iter().zip(&r.labels).map(|(e, l)| (e.p, e.n, *l)),
                spacing,
                plane,
            ),
            None => Vec::new(),
        }
    };
    let shown = cfg.input.file_name().map_or_else(
        || cfg.input.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let source = match &cfg.output {
        Some((p, _)) => p.display().to_string(),
        None => "not written (no -o)".to_string(),
    };
    let (iso, iso_note) = match cfg.method {
        Method::Edge => (Some(super::report::iso_config(cfg, dir)), None),
        Method::Iso => (
            None,
            Some("Not compared: the job's mesh is the ISO50 surface (--method iso).".to_string()),
        ),
    };
    let inputs = super::report::Inputs {
        flag: "--report",
        title: format!("ctmesh report: {shown}"),
        source,
        mesh: &solids,
        names: cfg.materials.iter().map(|m| m.name.clone()).collect(),
        materials: cfg.materials.clone(),
        volume: Some((vol, &cfg.input)),
        iso,
        iso_note,
        markers: Some(&marks_for),
        job: Some(job),
        truth,
        brick: cfg.run.brick,
    };
    super::report::make(dir, inputs, driver)?;
    Ok(())
}

fn label_writer(cfg: &ExtractConfig, vol: &dyn Volume) -> Result<Option<NrrdBrickWriter>> {
    let Some(p) = &cfg.labels else {
        return Ok(None);
    };
    let mut info = vol.info().clone();
    info.dtype = crate::volume::DType::U8;
    let names: Vec<String> = cfg
        .materials
        .iter()
        .enumerate()
        .map(|(i, m)| format!("label {i}: {}", m.name))
        .collect();
    Ok(Some(
        NrrdBrickWriter::create(p, &info, &names)
            .with_context(|| format!("--labels {}", p.display()))?,
    ))
}

/// Where the mesh goes as it is welded: a PLY or VTP streams straight to its file; OBJ
/// (grouped by material pair), STL and 3MF (one solid per material, the box closure
/// included) are written from the mesh in memory; with only --labels asked, nowhere.
enum MeshOutput {
    Ply(PlyWriter),
    Vtp(Box<VtpWriter>),
    Obj(Mesh),
    Stl(Solids),
    Nowhere,
}

impl MeshOutput {
    fn create(cfg: &ExtractConfig) -> Result<MeshOutput> {
        Ok(match &cfg.output {
            Some((path, MeshFormat::Ply)) => {
                let f = if cfg.ascii {
                    PlyFormat::Ascii
                } else {
                    PlyFormat::BinaryLittleEndian
                };
                MeshOutput::Ply(PlyWriter::create(path, f)?.colored(cfg.colors))
            }
            Some((path, MeshFormat::Vtp)) => {
                let names: Vec<String> = cfg.materials.iter().map(|m| m.name.clone()).collect();
                MeshOutput::Vtp(Box::new(VtpWriter::create(path, &names)?))
            }
            Some((_, MeshFormat::Obj)) => MeshOutput::Obj(Mesh::default()),
            Some((_, MeshFormat::Stl | MeshFormat::ThreeMf)) => MeshOutput::Stl(Solids::new()),
            None => MeshOutput::Nowhere,
        })
    }

    fn sink(&mut self) -> Option<&mut dyn MeshOut> {
        match self {
            MeshOutput::Ply(w) => Some(w),
            MeshOutput::Vtp(w) => Some(w.as_mut()),
            MeshOutput::Obj(m) => Some(m),
            MeshOutput::Stl(s) => Some(s),
            MeshOutput::Nowhere => None,
        }
    }
}

impl MeshOut for MeshOutput {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.sink().map_or(Ok(()), |s| s.begin(vertices, faces))
    }
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.sink().map_or(Ok(()), |s| s.vertex(p))
    }
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        self.sink().map_or(Ok(()), |s| s.face(t, front, back))
    }
    fn box_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        self.sink()
            .map_or(Ok(()), |s| s.box_face(t, front, back, beyond))
    }
    fn closure_vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.sink().map_or(Ok(()), |s| s.closure_vertex(p))
    }
    fn closure_face(
        &mut self,
        t: [u32; 3],
        front: u8,
        back: u8,
        beyond: Beyond,
    ) -> Result<(), MeshError> {
        self.sink()
            .map_or(Ok(()), |s| s.closure_face(t, front, back, beyond))
    }
}

fn finish(
    cfg: &ExtractConfig,
    m: MeshReport,
    out: MeshOutput,
    labels: Option<NrrdBrickWriter>,
    driver: &crate::pipeline::Driver,
) -> Result<()> {
    let names: Vec<String> = cfg.materials.iter().map(|m| m.name.clone()).collect();
    match (out, &cfg.output) {
        (MeshOutput::Ply(w), _) => w.commit()?,
        (MeshOutput::Vtp(w), _) => w.commit()?,
        (MeshOutput::Obj(mesh), Some((path, _))) => write_obj(path, &mesh, &names)?,
        (MeshOutput::Stl(solids), Some((path, MeshFormat::ThreeMf))) => {
            for name in write_3mf(path, &solids.finish(), &names)? {
                eprintln!(
                    "ctmesh: warning: material {name} has no face: {} holds no object for it",
                    path.display()
                );
            }
        }
        (MeshOutput::Stl(solids), Some((path, _))) => {
            let all: Vec<u8> = (0..names.len() as u8).collect();
            let which = cfg.stl_materials.as_deref().unwrap_or(&all);
            write_stl_of(path, &solids.finish(), &names, which)?;
        }
        _ => {}
    }
    if let (Some(w), Some(p)) = (labels, &cfg.labels) {
        w.finish()
            .with_context(|| format!("--labels {}", p.display()))?;
    }
    if m.faces == 0 {
        eprintln!(
            "ctmesh: warning: the mesh is empty (no interface between the materials was found)"
        );
    }
    if m.floor.unsupported > 0 {
        driver.progress().message(&format!(
            "labels: {} of {} components not supported by the values, relabelled ({} grid points)",
            m.floor.unsupported, m.floor.components, m.floor.points
        ));
    }
    if m.floor.trimmed > 0 {
        driver.progress().message(&format!(
            "labels: {} grid points given ISO50's label, the values nowhere near their material",
            m.floor.trimmed
        ));
    }
    driver.progress().message(&format!(
        "mesh: {} vertices, {} faces ({} grid points labelled by region, {} midpoint crossings, {} inconsistent crossings, {} pieces spilled to disk)",
        m.vertices, m.faces, m.region_points, m.midpoint_fallbacks, m.inconsistent_crossings, m.spilled_pieces
    ));
    Ok(())
}

fn write_edge_points(
    path: &std::path::Path,
    r: &EdgeResult,
    vol: &dyn Volume,
    ascii: bool,
) -> std::io::Result<()> {
    let info = vol.info();
    let recs = r.points.iter().zip(&r.labels).map(|(e, l)| PointRecord {
        pos: info.world(e.p).map(|v| v as f32),
        normal: e.n,
        gmag: e.g,
        label_plus: l[0],
        label_minus: l[1],
    });
    write_points_from(path, r.points.len(), recs, ascii)
}
