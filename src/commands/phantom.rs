//! `ctmesh phantom NAME -o OUT.nrrd`: renders a named phantom slab by slab through the
//! driver (load = slab index, work = [`Renderer::render_slab`] on the pool, sink = the NRRD
//! writer in slab order) and writes its truth to `OUT.truth.json`. Memory is bounded by the
//! slabs in flight: a slab holds about 16 M voxels by default (`--brick` sets its height in
//! z-planes with its z edge), plus a z-halo of ⌈4σ⌉ planes per worker.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use crate::cli::PhantomArgs;
use crate::config::{RunConfig, parse_triple};
use crate::fsutil::AtomicFile;
use crate::phantom::render::SlabScratch;
use crate::phantom::{Options, PHANTOMS, PhantomError, Renderer, Scene, Truth, build_named};
use crate::pipeline::Driver;
use crate::volume::writer::NrrdWriter;

/// Voxels per slab when `--brick` does not say.
pub const SLAB_VOXELS: u64 = 1 << 24;

/// The most bytes a slab's working buffers may take (one z-plane plus halo per worker).
const MAX_SLAB_BYTES: u64 = 8 << 30;

/// What [`generate`] wrote.
#[derive(Clone, Debug)]
pub struct Generated {
    pub volume: PathBuf,
    pub truth: PathBuf,
    pub slab_height: u64,
    pub slabs: u64,
}

/// Slab height (z-planes) holding about [`SLAB_VOXELS`] voxels.
pub fn default_slab_height(scene: &Scene) -> u64 {
    let plane = scene.size[0] * scene.size[1];
    (SLAB_VOXELS / plane.max(1)).clamp(1, scene.size[2].max(1))
}

/// `OUT.nrrd` → `OUT.truth.json`; the output must be an attached `.nrrd`.
pub fn truth_path(out: &Path) -> Result<PathBuf, PhantomError> {
    let ok = crate::fsutil::has_extension(out, "nrrd");
    if !ok {
        return Err(PhantomError::Flag {
            flag: "--output".into(),
            message: format!("expected a path ending in .nrrd, got '{}'", out.display()),
        });
    }
    Ok(Truth::path_for(out))
}

/// Renders `scene` into `out` (NRRD) in slabs of `slab_height` planes on the driver's pool,
/// then writes the truth beside it. Both files appear only when complete.
pub fn generate(
    scene: &Scene,
    out: &Path,
    driver: &Driver,
    slab_height: u64,
) -> Result<Generated, PhantomError> {
    let truth = truth_path(out)?;
    let renderer = Renderer::new(scene)?;
    let [nx, ny, nz] = scene.size;
    let h = slab_height.clamp(1, nz);
    let planes = h + 2 * renderer.halo();
    let bytes = (nx as u128) * (ny as u128) * (planes as u128) * 4;
    if bytes > MAX_SLAB_BYTES as u128 {
        return Err(PhantomError::Flag {
            flag: "--size".into(),
            message: format!(
                "a slab of {nx}×{ny}×{planes} voxels (with its halo) needs more than {} GiB",
                MAX_SLAB_BYTES >> 30
            ),
        });
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| PhantomError::Io { path, error: e }
    };
    let comments = vec![format!(
        "ctmesh phantom '{}'; truth in {}",
        scene.name,
        truth
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    )];
    let keys = vec![("ctmesh_phantom".to_string(), scene.name.clone())];
    let mut writer =
        NrrdWriter::create(out, &scene.volume_info(), &comments, &keys).map_err(io(out))?;
    let slabs: Vec<(u64, u64)> = (0..nz.div_ceil(h))
        .map(|i| (i * h, ((i + 1) * h).min(nz)))
        .collect();
    let count = slabs.len() as u64;
    // Stopped at the next slab by Ctrl-C: the temporary output is removed as `writer` drops.
    driver.run_ordered(
        "phantom",
        "slabs",
        slabs.into_iter(),
        || PhantomError::Interrupted,
        Ok::<_, PhantomError>,
        |(z0, z1), scratch: &mut SlabScratch| Ok(renderer.render_slab(z0, z1, scratch)),
        |_, values: Vec<f32>| writer.write_f32(&values).map_err(io(out)),
    )?;
    writer.finish().map_err(io(out))?;
    let mut f = AtomicFile::create(&truth).map_err(io(&truth))?;
    f.write_all(Truth::of(scene).to_json().as_bytes())
        .and_then(|()| f.write_all(b"\n"))
        .map_err(io(&truth))?;
    f.commit().map_err(io(&truth))?;
    Ok(Generated {
        volume: out.to_path_buf(),
        truth,
        slab_height: h,
        slabs: count,
    })
}

/// The `--list` text: one line per phantom.
pub fn list() -> String {
    let mut s = String::new();
    for (name, size, what) in PHANTOMS {
        s.push_str(&format!(
            "{name:<10} {:>14}  {what}\n",
            format!("{}x{}x{}", size[0], size[1], size[2])
        ));
    }
    s
}

pub fn run(args: &PhantomArgs) -> Result<()> {
    if args.list {
        print!("{}", list());
        return Ok(());
    }
    let name = args
        .name
        .as_deref()
        .context("expected a phantom name (see ctmesh phantom --list)")?;
    let out = args
        .output
        .as_deref()
        .context("--output: expected the NRRD file to write")?;
    let size = match &args.size {
        None => None,
        Some(s) => Some(parse_triple::<u64>(
            "--size",
            s,
            "three whole numbers X,Y,Z (or one N for a cube)",
            true,
        )?),
    };
    let run = RunConfig::from_args(&args.run)?;
    let scene = build_named(
        name,
        &Options {
            size,
            seed: args.seed,
            psf: args.psf,
            noise: args.noise,
        },
    )?;
    let driver = run.driver()?;
    let height = if args.run.brick.is_some() {
        run.brick[2]
    } else {
        default_slab_height(&scene)
    };
    crate::pipeline::install_interrupt_handler()?;
    let start = Instant::now();
    let g = match generate(&scene, out, &driver, height) {
        Err(PhantomError::Interrupted) => {
            return Err(anyhow::Error::new(super::Interrupted(
                PhantomError::Interrupted.to_string(),
            )));
        }
        r => r?,
    };
    if !args.run.quiet {
        let [x, y, z] = scene.size;
        println!(
            "wrote {} ({x}x{y}x{z} {}, {} slabs of {} planes, {:.1} s) and {}",
            g.volume.display(),
            scene.dtype,
            g.slabs,
            g.slab_height,
            start.elapsed().as_secs_f64(),
            g.truth.display()
        );
        println!("materials: {}", scene.flags());
    }
    Ok(())
}
