//! Step 1 speed on a real volume (issue 3): METHOD.md Step 1 exactly as `ctmesh extract`
//! runs it — `pipeline::extract::step1`: the survey, the blur and the thresholds, `detect`
//! with pruning and each brick's local hysteresis, the hysteresis across bricks — on the
//! memory-mapped volume, and in the same run two baselines over the same driver and bricks:
//! a read-only pass (the reader thread's `read_box` alone) and a plain gradient-magnitude
//! pass (central differences, `|g|` per core voxel, summed).
//!
//! Prints, per pass, the best wall time of `--repeat` runs, MVoxel/s, the gradient pass's
//! time over Step 1's (the ratio the issue asks for), peak RSS (VmHWM, reset before each
//! pass where the kernel allows) and peak anonymous memory (RssAnon, sampled every 5 ms), and
//! a digest of the kept edge-points (index, position, normal, |g| bits, in order) so that a
//! faster build can be checked for bit-identical output.
//!
//!     cargo bench --bench step1 -- VOLUME [-m NAME=VALUE+-TOL ...] [--threads N]
//!         [--brick N|X,Y,Z] [--repeat N] [--step1-only]
//!
//! `VOLUME` may also come from `CTMESH_BENCH_VOLUME`; without `-m` the materials are read
//! from the `flags` of the phantom's truth file beside it (`NAME.truth.json`).
//! `scripts/bench-step1` builds, generates the 1024×1024×240 `part` phantom if missing and
//! runs this.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

mod common;

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use ctmesh::cli::{Cli, Command};
use ctmesh::config::{ExtractConfig, parse_triple};
use ctmesh::grid::BrickGrid;
use ctmesh::pipeline::extract::{self, EdgeReport, ExtractError};
use ctmesh::pipeline::{BrickData, Driver, Memory, Progress, SampleForm};
use ctmesh::stage::edges::{self, EdgeParams, EdgePoint};
use ctmesh::volume::{self, OpenOptions, Volume};

struct Args {
    volume: PathBuf,
    materials: Vec<String>,
    threads: usize,
    brick: [u64; 3],
    repeat: usize,
    /// Step 1 only, no baselines (for profiling).
    step1_only: bool,
}

fn parse_args() -> Result<Args> {
    let mut volume = std::env::var_os("CTMESH_BENCH_VOLUME").map(PathBuf::from);
    let mut materials = Vec::new();
    let mut threads = 2;
    let mut brick = ctmesh::config::DEFAULT_BRICK;
    let mut repeat = 3;
    let mut step1_only = false;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |flag: &str| it.next().ok_or_else(|| anyhow!("{flag}: expected a value"));
        match a.as_str() {
            // cargo bench passes --bench to every bench binary.
            "--bench" => {}
            "-m" | "--material" => materials.push(value("-m")?),
            "--threads" => {
                threads = value("--threads")?
                    .parse()
                    .map_err(|_| anyhow!("--threads: expected a positive integer"))?;
                if threads == 0 {
                    bail!("--threads: expected at least 1");
                }
            }
            "--brick" => {
                brick = parse_triple("--brick", &value("--brick")?, "N or X,Y,Z", true)?;
                if brick.contains(&0) {
                    bail!("--brick: edge lengths must be positive");
                }
            }
            "--repeat" => {
                repeat = value("--repeat")?
                    .parse()
                    .map_err(|_| anyhow!("--repeat: expected a positive integer"))?;
                repeat = repeat.max(1);
            }
            "--step1-only" => step1_only = true,
            s if s.starts_with('-') => bail!("unknown option {s}"),
            s => volume = Some(PathBuf::from(s)),
        }
    }
    let volume = volume.ok_or_else(|| {
        anyhow!("no volume: give its path (or CTMESH_BENCH_VOLUME); see scripts/bench-step1")
    })?;
    if materials.is_empty() {
        materials = truth_flags(&volume)?;
    }
    Ok(Args {
        volume,
        materials,
        threads,
        brick,
        repeat,
        step1_only,
    })
}

/// The `-m` flags of a phantom, from the `flags` of `NAME.truth.json` beside `NAME.nrrd`.
fn truth_flags(volume: &Path) -> Result<Vec<String>> {
    let truth = volume.with_extension("truth.json");
    let text = std::fs::read_to_string(&truth)
        .with_context(|| format!("{}: no -m given and no truth file", truth.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| truth.display().to_string())?;
    let flags = json["flags"]
        .as_str()
        .ok_or_else(|| anyhow!("{}: no 'flags' string", truth.display()))?;
    let words: Vec<&str> = flags.split_whitespace().collect();
    let mut out = Vec::new();
    for w in words.chunks(2) {
        match w {
            ["-m", m] => out.push(m.to_string()),
            _ => bail!(
                "{}: 'flags' is not a list of -m NAME=VALUE+-TOL",
                truth.display()
            ),
        }
    }
    Ok(out)
}

/// Peak anonymous memory, sampled on a thread of its own.
struct AnonSampler {
    peak: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl AnonSampler {
    fn start() -> AnonSampler {
        let peak = Arc::new(AtomicU64::new(Memory::now().rss_anon_bytes));
        let stop = Arc::new(AtomicBool::new(false));
        let (p, s) = (peak.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                p.fetch_max(Memory::now().rss_anon_bytes, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        AnonSampler {
            peak,
            stop,
            handle: Some(handle),
        }
    }

    fn finish(mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        self.peak
            .load(Ordering::Relaxed)
            .max(Memory::now().rss_anon_bytes)
    }
}

/// Resets VmHWM to the current RSS (Linux ≥ 4.0); false where not allowed.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

#[derive(Clone, Copy)]
struct Measure {
    wall: f64,
    /// Process CPU time: on a shared machine, steadier than the wall time.
    cpu: f64,
    peak_rss: u64,
    peak_anon: u64,
}

impl Measure {
    fn best(self, other: Option<Measure>) -> Measure {
        match other {
            None => self,
            Some(o) => Measure {
                wall: self.wall.min(o.wall),
                cpu: self.cpu.min(o.cpu),
                peak_rss: self.peak_rss.max(o.peak_rss),
                peak_anon: self.peak_anon.max(o.peak_anon),
            },
        }
    }
}

fn measure<T>(f: impl FnOnce() -> Result<T>) -> Result<(Measure, T)> {
    // Freed heap goes back to the system first, so that each pass's anonymous memory is its
    // own. SAFETY: malloc_trim only releases free memory of glibc's allocator.
    unsafe { libc::malloc_trim(0) };
    reset_peak_rss();
    let sampler = AnonSampler::start();
    let t0 = Instant::now();
    let c0 = common::cpu_seconds_of(libc::CLOCK_PROCESS_CPUTIME_ID);
    let r = f()?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = common::cpu_seconds_of(libc::CLOCK_PROCESS_CPUTIME_ID) - c0;
    let peak_anon = sampler.finish();
    Ok((
        Measure {
            wall,
            cpu,
            peak_rss: Memory::now().peak_rss_bytes,
            peak_anon,
        },
        r,
    ))
}

/// The read-only baseline: every brick's samples read by the driver, one value per brick kept.
fn read_only(volume: &dyn Volume, grid: &BrickGrid, driver: &Driver) -> Result<f64> {
    let mut sum = 0.0f64;
    driver.map_bricks(
        "read",
        SampleForm::F32,
        volume,
        grid,
        |b: &BrickData, _: &mut ()| Ok::<_, ExtractError>(b.values[b.values.len() / 2] as f64),
        |_, v| {
            sum += v;
            Ok(())
        },
    )?;
    Ok(sum)
}

/// The gradient-magnitude baseline: `|g|` by central differences (physical units) at every
/// core voxel, summed per brick in f64 so that nothing can be optimised away.
fn gradient_magnitude(volume: &dyn Volume, grid: &BrickGrid, driver: &Driver) -> Result<f64> {
    let spacing = volume.info().spacing;
    let half: [f32; 3] = spacing.map(|s| (0.5 / s) as f32);
    let mut sum = 0.0f64;
    driver.map_bricks(
        "gradient",
        SampleForm::F32,
        volume,
        grid,
        |b: &BrickData, _: &mut ()| {
            let (sample, core, s) = (&b.brick.sample, &b.brick.core, &b.values);
            let mut total = 0.0f64;
            for z in core.min[2]..core.max[2] {
                for y in core.min[1]..core.max[1] {
                    let mut row = 0.0f32;
                    common::gradient_row(s, sample, core, (y, z), half, |_, g| row += g);
                    total += row as f64;
                }
            }
            Ok::<_, ExtractError>(total)
        },
        |_, v| {
            sum += v;
            Ok(())
        },
    )?;
    Ok(sum)
}

/// What Step 1 produced and how long each part took.
struct Step1 {
    /// Survey, detection, hysteresis across bricks (wall seconds).
    seconds: [f64; 3],
    report: EdgeReport,
    points: ctmesh::pipeline::spill::Spill<EdgePoint>,
}

/// `pipeline::extract::step1`, as `ctmesh extract` calls it (no work folder).
fn step1(volume: &dyn Volume, cfg: &ExtractConfig, driver: &Driver) -> Result<Step1> {
    let mut report = EdgeReport::default();
    let s = extract::step1(cfg, volume, driver, None, &mut report)?;
    Ok(Step1 {
        seconds: s.seconds,
        report,
        points: s.points,
    })
}

/// FNV-1a over every bit of the kept points, in order.
fn digest(points: &[EdgePoint]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for e in points {
        eat(e.index);
        e.p.iter().for_each(|c| eat(c.to_bits()));
        e.n.iter().for_each(|c| eat(c.to_bits() as u64));
        eat(e.g.to_bits() as u64);
        eat(e.sigma.to_bits() as u64);
    }
    h
}

fn mb(b: u64) -> f64 {
    b as f64 / (1u64 << 20) as f64
}

fn main() -> Result<()> {
    let args = parse_args()?;
    // The job as `ctmesh extract VOLUME -m … --brick … --threads …` would configure it.
    let mut argv: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        args.volume.display().to_string(),
    ];
    for m in &args.materials {
        argv.extend(["-m".to_string(), m.clone()]);
    }
    let unused = std::env::temp_dir().join("ctmesh-step1-bench.ply");
    argv.extend([
        "--edge-points".to_string(),
        unused.display().to_string(),
        "--brick".to_string(),
        args.brick.map(|v| v.to_string()).join(","),
        "--threads".to_string(),
        args.threads.to_string(),
    ]);
    let Command::Extract(a) = Cli::try_parse_from(argv)?.command else {
        bail!("not an extract command")
    };
    let cfg = ExtractConfig::from_args(&a)?;
    let vol = volume::open(&args.volume, &OpenOptions::default())?;
    let info = vol.info().clone();
    let driver = Driver::new(args.threads, Progress::quiet())?;
    let voxels = info.voxel_count();
    let halo = edges::halo(&EdgeParams::new(info.dims, info.spacing));
    let grid = BrickGrid::new(info.dims, args.brick, halo);
    let mvs = |s: f64| voxels as f64 / s / 1e6;
    println!(
        "step1 bench: {} ({:?} {}, {:.1} MVoxel), {} threads on {} cores, brick {:?}, halo {}, \
         {} bricks, best of {}",
        args.volume.display(),
        info.dims,
        info.dtype,
        voxels as f64 / 1e6,
        args.threads,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        args.brick,
        halo[0],
        grid.len(),
        args.repeat,
    );
    if !reset_peak_rss() {
        println!("(VmHWM cannot be reset here: peak RSS is the process's so far)");
    }
    // A first read brings the mapped file into the page cache for every pass alike.
    read_only(&vol, &grid, &driver)?;

    // The reader alone, on this thread: what one reader thread can feed the workers; with
    // the buffer cleared first, as `Driver::map_bricks` does, and without.
    let mut reader_cpu = [f64::INFINITY; 2];
    let mut buf = Vec::new();
    for _ in 0..args.repeat {
        for (clear, best) in reader_cpu.iter_mut().enumerate() {
            let c0 = common::cpu_seconds_of(libc::CLOCK_THREAD_CPUTIME_ID);
            for b in grid.bricks() {
                if clear == 0 {
                    buf.clear();
                }
                buf.resize(b.sample.len() as usize, 0.0);
                vol.read_box(&b.sample, &mut buf);
            }
            *best = best.min(common::cpu_seconds_of(libc::CLOCK_THREAD_CPUTIME_ID) - c0);
        }
    }
    let samples = grid.bricks().map(|b| b.sample.len()).sum::<u64>() as f64;
    println!(
        "read_box alone      CPU {:7.3} s  {:7.1} MVoxel/s of cores ({:.1} MVoxel/s of samples); \
         {:.3} s of it clearing the buffer first",
        reader_cpu[0],
        mvs(reader_cpu[0]),
        samples / reader_cpu[0] / 1e6,
        reader_cpu[0] - reader_cpu[1]
    );
    drop(buf);
    let (mut read, mut grad, mut s1) = (None, None, None);
    let mut parts = [f64::INFINITY; 3];
    let mut last = None;
    let mut check = 0.0;
    for _ in 0..args.repeat {
        if !args.step1_only {
            let (m, _) = measure(|| read_only(&vol, &grid, &driver))?;
            read = Some(m.best(read));
            let (m, c) = measure(|| gradient_magnitude(&vol, &grid, &driver))?;
            check = c;
            grad = Some(m.best(grad));
        }
        let (m, r) = measure(|| step1(&vol, &cfg, &driver))?;
        s1 = Some(m.best(s1));
        for (p, t) in parts.iter_mut().zip(r.seconds) {
            *p = p.min(t);
        }
        last = Some(r);
    }
    let (s1, r) = s1.zip(last).ok_or_else(|| anyhow!("no run"))?;
    let line = |name: &str, m: &Measure| {
        println!(
            "{name:20} wall {:7.3} s  {:7.1} MVoxel/s  CPU {:7.3} s  peak RSS {:7.1} MB  \
             peak anon {:7.1} MB",
            m.wall,
            mvs(m.wall),
            m.cpu,
            mb(m.peak_rss),
            mb(m.peak_anon)
        )
    };
    if let Some(m) = &read {
        line("read only", m);
    }
    if let Some(m) = &grad {
        line("gradient magnitude", m);
    }
    line("step 1", &s1);
    println!(
        "step 1 parts (best): survey {:.3} s ({:.1} MVoxel/s), detect {:.3} s ({:.1} MVoxel/s), \
         hysteresis {:.3} s",
        parts[0],
        mvs(parts[0]),
        parts[1],
        mvs(parts[1]),
        parts[2],
    );
    if let (Some(read), Some(grad)) = (read, grad) {
        println!(
            "ratio gradient magnitude / step 1: wall {:.3}, CPU {:.3}  (read only / step 1: \
             wall {:.3}, CPU {:.3})",
            grad.wall / s1.wall,
            grad.cpu / s1.cpu,
            read.wall / s1.wall,
            read.cpu / s1.cpu
        );
    }
    println!("blur: {}", r.report.sigma_source);
    println!(
        "result: σ {} voxels, T_high {:.4}, T_low {:.4}, {} candidates, {} kept, digest {:016x}{}",
        r.report
            .sigma_voxels
            .map_or("-".to_string(), |s| format!("{s:.4}")),
        r.report.t_high,
        r.report.t_low,
        r.report.candidates,
        r.points.len(),
        digest(&r.points),
        grad.map_or(String::new(), |_| format!(" (gradient sum {check:.6e})"))
    );
    Ok(())
}
