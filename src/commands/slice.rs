//! `ctmesh slice INPUT -m … -o SLICE.png`: one slice of a volume as a picture (see
//! [`crate::picture::slice`] for what it shows).
//!
//! Without `--mesh`, the extract phases (METHOD.md Steps 1–3, the edge method) run on a
//! slab of `2·--slab + 1` slices around the slice, clipped to the volume
//! ([`crate::picture::crop`]), not on the whole scan: a big volume costs a slab's work.
//! The slab is a volume of its own to the phases — its blur estimate, thresholds,
//! graph-cut and region labels see only the slab, whose faces replicate its edge voxels
//! like a volume's — so far from the slab's ends the result matches the whole job's, but
//! it is not guaranteed to be the same bit for bit. With `--mesh M.ply` (and optionally
//! `--edge-points E.ply`) nothing is recomputed: the picture shows those files.

use std::time::Instant;

use anyhow::{Result, anyhow};

use crate::cli::{AxisArg, SliceArgs};
use crate::config::{ExtractConfig, RunConfig};
use crate::mesh::points::read_points;
use crate::mesh::{Frame, read_ply};
use crate::picture::PictureError;
use crate::picture::crop::{self, CropVolume};
use crate::picture::raster::{check_png_path, write_png};
use crate::picture::slice::{
    self, AXES, Plane, SliceInput, check_scale, default_scale, markers, section,
};
use crate::pipeline::extract;
use crate::volume::{self, Volume};

/// The fewest slices each side of the slice in a slab: the offset-point descent reaches
/// up to 4 voxels.
pub const MIN_SLAB: u64 = 4;

/// The job settings the extract phases need, checked exactly as `extract` checks them.
fn extract_config(args: &SliceArgs) -> Result<ExtractConfig> {
    let cfg = ExtractConfig::for_phases(
        &args.input,
        &args.materials,
        &args.tuning,
        RunConfig::from_args(&args.run)?,
    )?;
    if cfg.auto_materials {
        return Err(crate::config::flag_error(
            "--materials",
            "auto is for ctmesh extract; give the -m flags (ctmesh info suggests them)",
        )
        .into());
    }
    Ok(cfg)
}

fn check_ply(flag: &str, p: &std::path::Path) -> Result<(), PictureError> {
    let ok = crate::fsutil::has_extension(p, "ply");
    if ok {
        Ok(())
    } else {
        Err(PictureError::flag(
            flag,
            format!("{}: expected a .ply file", p.display()),
        ))
    }
}

pub fn run(args: &SliceArgs) -> Result<()> {
    let start = Instant::now();
    check_png_path("-o/--output", &args.output)?;
    if let Some(m) = &args.mesh {
        check_ply("--mesh", m)?;
    }
    if let Some(e) = &args.edge_points {
        check_ply("--edge-points", e)?;
    }
    if args.slab < MIN_SLAB {
        return Err(PictureError::flag(
            "--slab",
            format!("expected at least {MIN_SLAB} slices, got {}", args.slab),
        )
        .into());
    }
    let cfg = extract_config(args)?;
    for w in &cfg.warnings {
        eprintln!("ctmesh: warning: {w}");
    }
    let vol = volume::open(&cfg.input, &cfg.open)?;
    let info = vol.info().clone();
    let axis = match args.axis {
        AxisArg::X => 0,
        AxisArg::Y => 1,
        AxisArg::Z => 2,
    };
    let index = args.index.unwrap_or(info.dims[axis] / 2);
    let plane = Plane::new(info.dims, axis, index)?;
    let size = plane.size();
    let scale = args.scale.unwrap_or_else(|| default_scale(size));
    check_scale(size, scale)?;

    let ext = plane.extent();
    let mut values = vec![0f32; ext.len() as usize];
    vol.read_box(&ext, &mut values);
    let frame = Frame::of(&info);
    let names: Vec<String> = cfg.materials.iter().map(|m| m.name.clone()).collect();

    let (segments, marks, source) = match &args.mesh {
        Some(mp) => {
            let mesh = read_ply(mp).map_err(|e| anyhow!("--mesh: {e}"))?;
            let segments = section(&mesh, &frame, &plane);
            let marks = match &args.edge_points {
                Some(ep) => {
                    // Format errors name the file; read errors do not.
                    let pts = read_points(ep).map_err(|e| match e.kind() {
                        std::io::ErrorKind::InvalidData => anyhow!("--edge-points: {e}"),
                        _ => anyhow!("--edge-points: {}: {e}", ep.display()),
                    })?;
                    let inv = info.spacing.map(|s| 1.0 / s);
                    markers(
                        pts.iter().map(|r| {
                            let p: [f64; 3] = std::array::from_fn(|a| {
                                (r.pos[a] as f64 - info.origin[a]) * inv[a]
                            });
                            (p, r.normal, [r.label_plus, r.label_minus])
                        }),
                        info.spacing,
                        &plane,
                    )
                }
                None => Vec::new(),
            };
            let shown = mp.file_name().map_or_else(
                || mp.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            (segments, marks, format!("mesh {shown}"))
        }
        None => {
            let driver = cfg.run.driver()?;
            let slab = crop::slab(info.dims, axis, index, args.slab);
            let part = CropVolume::new(&vol, slab)
                .ok_or_else(|| anyhow!("internal: the slab around the slice is empty"))?;
            let r = extract::edges_and_labels(&cfg, &part, &driver)?;
            let m = extract::mesh_edges(&cfg, &part, &driver, &r, None)?;
            let o = part.offset().map(|v| v as f64);
            let marks = markers(
                r.points.iter().zip(&r.labels).map(|(e, l)| {
                    let p: [f64; 3] = std::array::from_fn(|a| e.p[a] + o[a]);
                    (p, e.n, *l)
                }),
                info.spacing,
                &plane,
            );
            let segments = section(&m.mesh, &frame, &plane);
            let a = AXES[axis];
            (
                segments,
                marks,
                format!(
                    "extracted on {a} {}..{}",
                    slab.min[axis],
                    slab.max[axis] - 1
                ),
            )
        }
    };

    let window = slice::window(&cfg.materials);
    let caption = format!(
        "{} = {index} (0..{}), grey {} .. {}, {source}",
        AXES[axis],
        info.dims[axis] - 1,
        crate::stats::fmt_num(window[0]),
        crate::stats::fmt_num(window[1]),
    );
    let (img, _) = slice::draw(&SliceInput {
        plane,
        values: &values,
        window,
        names: &names,
        markers: &marks,
        segments: &segments,
        scale,
        caption,
    });
    write_png(&args.output, &img)?;
    if !args.run.quiet {
        println!(
            "wrote {} ({}×{} pixels, {} = {index}, scale {scale}: {} edge-points, {} mesh segments, {:.1} s)",
            args.output.display(),
            img.width,
            img.height,
            AXES[axis],
            marks.len(),
            segments.len(),
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
