//! `ctmesh extract`: the main job (CONTRACT.md).

use anyhow::{Context, Result};

use crate::cli::{ExtractArgs, Method};
use crate::config::{ExtractConfig, MeshFormat};
use crate::mesh::obj::write_obj;
use crate::mesh::ply::{PlyFormat, write_ply};
use crate::mesh::points::{PointRecord, write_points};
use crate::mesh::stl::write_stl;
use crate::pipeline::Halt;
use crate::pipeline::extract::{self, EdgeResult};
use crate::pipeline::extract::{ExtractError, MeshResult};
use crate::pipeline::job::{Fingerprint, Manifest, WorkDir};
use crate::volume::writer::NrrdBrickWriter;
use crate::volume::{self, Volume};

pub fn run(args: &ExtractArgs) -> Result<()> {
    let cfg = ExtractConfig::from_args(args)?;
    let vol = volume::open(&cfg.input, &cfg.open)?;
    let driver = cfg.run.driver()?;
    for w in &cfg.warnings {
        eprintln!("ctmesh: warning: {w}");
    }
    let work = match &cfg.work_dir {
        Some(dir) => {
            let fp = Fingerprint::of(vol.info(), vol.data(), driver.pool());
            WorkDir::open(dir, cfg.resume, &Manifest::new(fp, cfg.job_parameters()))?
        }
        None => WorkDir::temporary()?,
    };
    crate::pipeline::install_interrupt_handler()?;
    let r = run_job(&cfg, &vol, &driver, &work);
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

/// A job stopped by Ctrl-C; the binary exits with 130 for it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Interrupted(pub String);

fn run_job(
    cfg: &ExtractConfig,
    vol: &volume::MappedVolume,
    driver: &crate::pipeline::Driver,
    work: &WorkDir,
) -> Result<()> {
    let w = Some(work);
    match cfg.method {
        Method::Edge => {
            let r = extract::edges_and_labels_in(cfg, vol, driver, w)?;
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
                "edges: blur {} ({}), thresholds {:.4} / {:.4}, {} candidates, {} kept; offsets: {} capped of {}; graph: {} edges, {} components, {} rounds, {} labels changed by the graph-cut",
                r.report.sigma_voxels.map_or("-".to_string(), |s| format!("{s:.3} voxels")),
                r.report.sigma_source,
                r.report.t_high,
                r.report.t_low,
                r.report.candidates,
                r.report.kept,
                r.report.stops_capped,
                r.report.offset_points,
                r.report.graph_edges,
                r.report.components,
                r.report.max_rounds,
                r.report.changed_by_graphcut,
            ));
            if cfg.output.is_some() || cfg.labels.is_some() {
                let mut labels = label_writer(cfg, vol)?;
                let m = extract::mesh_edges_in(cfg, vol, driver, &r, labels.as_mut(), w)?;
                finish(cfg, m, labels, driver)?;
            }
        }
        Method::Iso => {
            let mut labels = label_writer(cfg, vol)?;
            let m = extract::mesh_iso_in(cfg, vol, driver, labels.as_mut(), w)?;
            finish(cfg, m, labels, driver)?;
        }
    }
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

fn finish(
    cfg: &ExtractConfig,
    m: MeshResult,
    labels: Option<NrrdBrickWriter>,
    driver: &crate::pipeline::Driver,
) -> Result<()> {
    let names: Vec<String> = cfg.materials.iter().map(|m| m.name.clone()).collect();
    if let Some((path, format)) = &cfg.output {
        match format {
            MeshFormat::Ply => {
                let f = if cfg.ascii {
                    PlyFormat::Ascii
                } else {
                    PlyFormat::BinaryLittleEndian
                };
                write_ply(path, &m.mesh, f)?;
            }
            MeshFormat::Obj => write_obj(path, &m.mesh, &names)?,
            MeshFormat::Stl => {
                write_stl(path, &m.mesh, &names)?;
            }
        }
    }
    if let (Some(w), Some(p)) = (labels, &cfg.labels) {
        w.finish()
            .with_context(|| format!("--labels {}", p.display()))?;
    }
    if m.report.faces == 0 {
        eprintln!(
            "ctmesh: warning: the mesh is empty (no interface between the materials was found)"
        );
    }
    driver.progress().message(&format!(
        "mesh: {} vertices, {} faces ({} grid points labelled by region, {} midpoint crossings, {} inconsistent crossings)",
        m.report.vertices, m.report.faces, m.report.region_points, m.report.midpoint_fallbacks, m.report.inconsistent_crossings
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
    let recs: Vec<PointRecord> = r
        .points
        .iter()
        .zip(&r.labels)
        .map(|(e, l)| PointRecord {
            pos: info.world(e.p).map(|v| v as f32),
            normal: e.n,
            gmag: e.g,
            label_plus: l[0],
            label_minus: l[1],
        })
        .collect();
    write_points(path, &recs, ascii)
}
