//! `ctmesh render MESH.ply -o VIEW.png`: a multi-material mesh as a picture, rasterized on
//! the driver's worker pool (see [`crate::picture::render`]).

use std::time::Instant;

use anyhow::Result;

use crate::cli::{RenderArgs, ViewArg};
use crate::config::RunConfig;
use crate::mesh::read_ply;
use crate::picture::PictureError;
use crate::picture::raster::{MAX_SIDE, check_png_path, write_png};
use crate::picture::render::{RenderOptions, View, render};

/// The fewest pixels on a side.
pub const MIN_SIDE: u64 = 16;
/// The most pixels of a picture (each worker keeps 8 bytes a pixel while rasterizing).
pub const MAX_PIXELS: u64 = 1 << 26;

/// Parses `--size W,H`.
pub fn parse_size(s: &str) -> Result<[u32; 2], PictureError> {
    let bad = || {
        PictureError::flag(
            "--size",
            format!(
                "expected W,H, two whole numbers of pixels from {MIN_SIDE} to {MAX_SIDE}, got '{s}'"
            ),
        )
    };
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [w, h] = parts.as_slice() else {
        return Err(bad());
    };
    let (w, h): (u64, u64) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !(MIN_SIDE..=MAX_SIDE).contains(&w) || !(MIN_SIDE..=MAX_SIDE).contains(&h) {
        return Err(bad());
    }
    if w * h > MAX_PIXELS {
        return Err(PictureError::flag(
            "--size",
            format!("{w}×{h} is more than {MAX_PIXELS} pixels"),
        ));
    }
    Ok([w as u32, h as u32])
}

/// Parses `--names A,B,C`.
fn parse_names(s: &str) -> Result<Vec<String>, PictureError> {
    let names: Vec<String> = s.split(',').map(|n| n.trim().to_string()).collect();
    if let Some(n) = names.iter().find(|n| n.is_empty() || n.len() > 64) {
        return Err(PictureError::flag(
            "--names",
            format!("expected NAME,NAME,… with names of 1 to 64 characters, got '{n}' in '{s}'"),
        ));
    }
    Ok(names)
}

pub fn run(args: &RenderArgs) -> Result<()> {
    let start = Instant::now();
    check_png_path("-o/--output", &args.output)?;
    let [width, height] = parse_size(&args.size)?;
    let names = match &args.names {
        Some(s) => parse_names(s)?,
        None => Vec::new(),
    };
    if !crate::fsutil::has_extension(&args.mesh, "ply") {
        return Err(PictureError::flag(
            "MESH",
            format!("{}: expected a .ply file", args.mesh.display()),
        )
        .into());
    }
    let run = RunConfig::from_args(&args.run)?;
    let mesh = read_ply(&args.mesh)?;
    if mesh.faces.is_empty() {
        eprintln!(
            "ctmesh: warning: {} has no faces; the picture is empty",
            args.mesh.display()
        );
    }
    let view = match args.view {
        ViewArg::Iso => View::Iso,
        ViewArg::X => View::X,
        ViewArg::Y => View::Y,
        ViewArg::Z => View::Z,
    };
    let driver = run.driver()?;
    let opts = RenderOptions {
        width,
        height,
        view,
    };
    let r = driver.pool().install(|| render(&mesh, &names, &opts));
    write_png(&args.output, &r.image)?;
    if !args.run.quiet {
        println!(
            "wrote {} ({width}×{height}, view {}, {} triangles, {} pixels covered, {:.2} s)",
            args.output.display(),
            view.name(),
            mesh.faces.len(),
            r.covered,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_bad_ones_name_the_flag() {
        assert_eq!(parse_size("640, 480").unwrap(), [640, 480]);
        for bad in ["0,10", "10", "a,b", "16,16,16", "20000,20", "15,100"] {
            let e = parse_size(bad).unwrap_err().to_string();
            assert!(e.starts_with("--size: ") && e.contains(bad), "{bad}: {e}");
        }
        assert!(
            parse_size("16384,16384")
                .unwrap_err()
                .to_string()
                .contains("more than")
        );
        assert!(parse_names("air,,steel").is_err());
        assert_eq!(parse_names("air, al").unwrap(), vec!["air", "al"]);
    }
}
