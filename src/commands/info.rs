//! `ctmesh info`: what a volume is and which materials its edges and histogram suggest,
//! computed through the driver in bounded memory ([`crate::pipeline::info`],
//! [`crate::suggest`]), with what was set aside as no material and why. With
//! `--histogram H.png` it also draws the histogram with the material ranges — those given
//! with `-m`/`--materials`, else the suggested ones ([`crate::picture::histogram`]).

use std::io::Write;

use anyhow::{Context, Result};
use serde_json::json;

use crate::cli::InfoArgs;
use crate::config::{RunConfig, flag_error, open_options, read_materials};
use crate::materials::Material;
use crate::picture::histogram::{self, Band};
use crate::picture::raster::{check_png_path, write_png};
use crate::pipeline::Driver;
use crate::stats::{Histogram, Range, fmt_num};
use crate::suggest::{Source, Suggestions};
use crate::volume::{self, Volume, VolumeInfo};

/// Everything `info` reports.
pub struct Report {
    pub info: VolumeInfo,
    pub range: Range,
    pub histogram: Histogram,
    pub suggested: Suggestions,
}

/// Range, histogram and suggested materials of a whole volume, brick by brick.
pub fn analyse(volume: &dyn Volume, driver: &Driver, brick: [u64; 3]) -> Report {
    let a = crate::pipeline::info::analyse(volume, driver, brick);
    Report {
        info: volume.info().clone(),
        range: a.range,
        histogram: a.histogram,
        suggested: a.suggestions,
    }
}

/// The materials given for the histogram picture, if any (checked like `extract`'s, but
/// one is enough: a band needs no partner).
fn given_materials(args: &InfoArgs) -> Result<Vec<Material>> {
    let m = &args.pictures.materials;
    if crate::config::auto_materials(m) && m.materials.is_empty() {
        // The suggested ones: what the picture shows without -m.
        return Ok(Vec::new());
    }
    let ms = read_materials(m)?;
    if !ms.is_empty() && args.pictures.histogram.is_none() {
        let flag = if m.materials.is_empty() {
            "--materials"
        } else {
            "-m/--material"
        };
        return Err(flag_error(flag, "is only used with --histogram H.png").into());
    }
    Ok(ms)
}

/// Analyses the volume and, with `--histogram`, draws its picture.
pub fn analyse_and_draw(args: &InfoArgs) -> Result<Report> {
    let run = RunConfig::from_args(&args.run)?;
    let opts = open_options(&args.input.raw)?;
    if let Some(p) = &args.pictures.histogram {
        check_png_path("--histogram", p)?;
    }
    let given = given_materials(args)?;
    let vol = volume::open(&args.input.input, &opts)?;
    let driver = run.driver()?;
    let r = analyse(&vol, &driver, run.brick);
    if let Some(p) = &args.pictures.histogram {
        let bands: Vec<Band> = if given.is_empty() {
            r.suggested
                .materials
                .iter()
                .map(|s| Band {
                    name: s.name.clone(),
                    value: s.value,
                    tol: s.tol,
                })
                .collect()
        } else {
            given
                .iter()
                .map(|m| Band {
                    name: m.name.clone(),
                    value: m.value,
                    tol: m.tol,
                })
                .collect()
        };
        let input = &args.input.input;
        let shown = input.file_name().map_or_else(
            || input.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let title = format!("{shown}: value histogram, log counts");
        let (img, _) = histogram::draw(&r.histogram, &bands, &title, given.is_empty());
        write_png(p, &img)?;
    }
    Ok(r)
}

pub fn run(args: &InfoArgs) -> Result<()> {
    let r = analyse_and_draw(args)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", to_json(&r)).context("stdout")?;
    } else {
        write_text(&mut out, &args.input.input.display().to_string(), &r).context("stdout")?;
        if let Some(p) = &args.pictures.histogram {
            writeln!(out, "  histogram picture: {}", p.display()).context("stdout")?;
        }
    }
    Ok(())
}

pub fn to_json(r: &Report) -> serde_json::Value {
    let i = &r.info;
    json!({
        "dims": i.dims,
        "dtype": i.dtype.name(),
        "spacing": i.spacing,
        "origin": i.origin,
        "bytes": i.byte_len(),
        "voxels": i.voxel_count(),
        "min": r.range.min,
        "max": r.range.max,
        "mean": r.range.mean(),
        "non_finite": r.range.non_finite,
        "percentiles": {
            "p01": r.histogram.quantile(0.01),
            "p50": r.histogram.quantile(0.50),
            "p99": r.histogram.quantile(0.99),
        },
        "histogram": { "lo": r.histogram.lo, "hi": r.histogram.hi, "bins": r.histogram.counts.len() },
        "noise": r.suggested.noise,
        "blur": r.suggested.sigma,
        "edges_sampled": r.suggested.edges_sampled,
        "edge_every": r.suggested.edge_every,
        "suggested": r.suggested.materials,
        "flags": r.suggested.flags(),
        "set_aside": r.suggested.set_aside,
        "notes": r.suggested.notes,
    })
}

fn write_text(out: &mut impl Write, name: &str, r: &Report) -> std::io::Result<()> {
    let i = &r.info;
    writeln!(out, "{name}")?;
    writeln!(
        out,
        "  dims     {} x {} x {}  ({} voxels)",
        i.dims[0],
        i.dims[1],
        i.dims[2],
        i.voxel_count()
    )?;
    writeln!(out, "  dtype    {}  ({} bytes)", i.dtype, i.byte_len())?;
    writeln!(
        out,
        "  spacing  {} {} {}",
        i.spacing[0], i.spacing[1], i.spacing[2]
    )?;
    writeln!(
        out,
        "  origin   {} {} {}",
        i.origin[0], i.origin[1], i.origin[2]
    )?;
    writeln!(
        out,
        "  range    {} .. {}  (mean {})",
        fmt_num(r.range.min),
        fmt_num(r.range.max),
        fmt_num(r.range.mean())
    )?;
    if r.range.non_finite > 0 {
        writeln!(
            out,
            "  warning  {} voxels are NaN or infinite and were left out",
            r.range.non_finite
        )?;
    }
    let h = &r.histogram;
    writeln!(
        out,
        "  percentiles  1%: {}  50%: {}  99%: {}",
        fmt_num(h.quantile(0.01)),
        fmt_num(h.quantile(0.5)),
        fmt_num(h.quantile(0.99))
    )?;
    let sg = &r.suggested;
    writeln!(
        out,
        "  noise    {} per voxel; blur {}; {} edge-points sampled (1 in {})",
        fmt_num(sg.noise),
        sg.sigma
            .map_or("- (no edge)".to_string(), |s| format!("{s:.2} voxels")),
        sg.edges_sampled,
        sg.edge_every
    )?;
    writeln!(out, "  materials (value ± tolerance; what supports it):")?;
    for s in &sg.materials {
        let from = match s.source {
            Source::Inside => "value of its inside",
            Source::Edges => "value from its edges",
            Source::Thin => "value from thin parts' ridges",
        };
        writeln!(
            out,
            "    {:<10} {:>10} ± {:<8} noise {:<7} {:5.1} % of voxels, {} inside, {} edge sides, {} thin ridges ({from})",
            s.name,
            fmt_num(s.value),
            fmt_num(s.tol),
            fmt_num(s.spread),
            100.0 * s.fraction,
            s.voxels,
            s.edges,
            s.thin,
        )?;
    }
    for a in &sg.set_aside {
        writeln!(
            out,
            "  set aside  {} ({} voxels): {}",
            fmt_num(a.value),
            a.voxels,
            a.reason
        )?;
    }
    for n in &sg.notes {
        writeln!(out, "  note     {n}")?;
    }
    writeln!(out, "  suggested materials:")?;
    writeln!(out, "    {}", sg.flags())?;
    Ok(())
}
