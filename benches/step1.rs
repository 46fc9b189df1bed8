//! Step 1 speed on a real volume (issue 3): METHOD.md Step 1 exactly as
//! `pipeline::extract::edges_and_labels` runs it — the survey over every brick, the blur and
//! the thresholds, `detect` with pruning, the hysteresis across bricks — through
//! `Driver::map_bricks` on the memory-mapped volume, and in the same run two baselines over
//! the same driver and bricks: a read-only pass (the reader thread's `read_box` alone) and a
//! plain gradient-magnitude pass (central differences, `|g|` per core voxel, summed).
//!
//! Prints, per pass, the best wall time of `--repeat` runs, MVoxel/s, the gradient pass's
//! time over Step 1's (the ratio the issue asks for), peak RSS (VmHWM, reset before each
//! pass where the kernel allows) and peak anonymous memory (RssAnon, sampled every 5 ms), and
//! a digest of the kept edge-points (index, position, normal, |g| bits, in order) so that a
//! faster build can be checked for bit-identical output.
//!
//!     cargo bench --bench step1 -- VOLUME [-m NAME=VALUE+-TOL ...] [--threads N]
//!         [--brick N|X,Y,Z] [--repeat N] [--step1-only] [--proposed] [--survey-every K]
//!         [--blur-every K]
//!
//! `--proposed` runs the driver changes that leave every result as it is (the hysteresis's
//! local step on the workers, the kept points merged by a stable sort); `--survey-every`
//! and `--blur-every` thin the survey, which may move the thresholds (the digest tells).
//!
//! `VOLUME` may also come from `CTMESH_BENCH_VOLUME`; without `-m` the materials are read
//! from the `flags` of the phantom's truth file beside it (`NAME.truth.json`).
//! `scripts/bench-step1` builds, generates the 1024×1024×240 `part` phantom if missing and
//! runs this.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use ctmesh::config::parse_triple;
use ctmesh::grid::{BrickGrid, global_coord};
use ctmesh::materials;
use ctmesh::pipeline::extract::ExtractError;
use ctmesh::pipeline::{BrickData, Driver, Memory, Progress};
use ctmesh::stage::edges::{
    self, BlurSample, BrickEdges, EdgeParams, EdgePoint, EdgeScratch, EdgeStats, GradientHistogram,
    Prune, Thresholds,
};
use ctmesh::stage::hysteresis;
use ctmesh::volume::{self, OpenOptions, Volume};

struct Args {
    volume: PathBuf,
    materials: Vec<String>,
    threads: usize,
    brick: [u64; 3],
    repeat: usize,
    /// Step 1 only, no baselines (for profiling).
    step1_only: bool,
    variant: Variant,
}

fn parse_args() -> Result<Args> {
    let mut volume = std::env::var_os("CTMESH_BENCH_VOLUME").map(PathBuf::from);
    let mut materials = Vec::new();
    let mut threads = 2;
    let mut brick = ctmesh::config::DEFAULT_BRICK;
    let mut repeat = 3;
    let mut step1_only = false;
    let mut variant = Variant {
        proposed: false,
        survey_every: 1,
        blur_every: edges::BLUR_EVERY,
    };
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
            "--proposed" => variant.proposed = true,
            "--blur-every" => {
                variant.blur_every = value("--blur-every")?
                    .parse()
                    .map_err(|_| anyhow!("--blur-every: expected a positive integer"))?;
                if variant.blur_every == 0 {
                    bail!("--blur-every: expected at least 1");
                }
            }
            "--survey-every" => {
                variant.survey_every = value("--survey-every")?
                    .parse()
                    .map_err(|_| anyhow!("--survey-every: expected a positive integer"))?;
                if variant.survey_every == 0 {
                    bail!("--survey-every: expected at least 1");
                }
            }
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
        variant,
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

/// CPU time of this process (all threads) or of the calling thread, in seconds.
fn cpu_seconds(clock: libc::clockid_t) -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec to the valid pointer it is given.
    unsafe { libc::clock_gettime(clock, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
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
    let c0 = cpu_seconds(libc::CLOCK_PROCESS_CPUTIME_ID);
    let r = f()?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds(libc::CLOCK_PROCESS_CPUTIME_ID) - c0;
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
        volume,
        grid,
        |b: &BrickData, _: &mut ()| {
            let (sample, core, s) = (&b.brick.sample, &b.brick.core, &b.values);
            let st = sample.strides();
            let nx = core.shape()[0] as usize;
            let mut total = 0.0f64;
            for z in core.min[2]..core.max[2] {
                for y in core.min[1]..core.max[1] {
                    let i0 = sample.offset_of([core.min[0], y, z]);
                    let (xm, xp) = (&s[i0 - 1..i0 - 1 + nx], &s[i0 + 1..i0 + 1 + nx]);
                    let (ym, yp) = (
                        &s[i0 - st[1]..i0 - st[1] + nx],
                        &s[i0 + st[1]..i0 + st[1] + nx],
                    );
                    let (zm, zp) = (
                        &s[i0 - st[2]..i0 - st[2] + nx],
                        &s[i0 + st[2]..i0 + st[2] + nx],
                    );
                    let mut row = 0.0f32;
                    for x in 0..nx {
                        let gx = (xp[x] - xm[x]) * half[0];
                        let gy = (yp[x] - ym[x]) * half[1];
                        let gz = (zp[x] - zm[x]) * half[2];
                        row += (gx * gx + gy * gy + gz * gz).sqrt();
                    }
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
    survey: f64,
    detect: f64,
    hysteresis: f64,
    /// The hysteresis's local components, resolve, keep, sort, per-brick lists.
    hysteresis_parts: [f64; 5],
    sigma: Option<f64>,
    t_high: f64,
    t_low: f64,
    candidates: u64,
    blur_samples: usize,
    survey_stats: EdgeStats,
    detect_stats: EdgeStats,
    points: Vec<EdgePoint>,
}

/// Step 1 as `edges_and_labels` runs it (phase 1a survey, global thresholds, phase 1b
/// detect with pruning, global hysteresis), with the same calls in the same order.
/// `proposed`: the hysteresis's local step on the workers beside `detect`, the kept points
/// gathered into a vector of the right size and merged by a stable sort (which finds the
/// bricks' sorted runs) — changes to `edges_and_labels` that leave every result as it is.
/// `survey_every`: [`EdgeParams::survey_every`] (1: every plane, as `edges_and_labels`).
/// Both options of the survey change its blur samples and histogram, so possibly the
/// thresholds and the kept points; the digest tells.
#[derive(Clone, Copy)]
struct Variant {
    proposed: bool,
    survey_every: u64,
    /// [`EdgeParams::blur_every`] of the survey (`BLUR_EVERY`, as `edges_and_labels`).
    blur_every: u64,
}

fn step1(
    volume: &dyn Volume,
    values: &[f64],
    brick: [u64; 3],
    driver: &Driver,
    variant: Variant,
) -> Result<Step1> {
    let info = volume.info().clone();
    let mut params = EdgeParams::new(info.dims, info.spacing);
    params.survey_every = variant.survey_every;
    params.blur_every = variant.blur_every;
    let (_, blur_floor) = edges::estimation_floors(values, info.spacing)?;
    params.blur_floor = blur_floor as f32;

    let (mut survey_stats, mut detect_stats) = (EdgeStats::default(), EdgeStats::default());
    let add = |a: &mut EdgeStats, b: &EdgeStats| {
        a.candidates += b.candidates;
        a.maxima += b.maxima;
        a.pruned += b.pruned;
        a.fallbacks += b.fallbacks;
    };
    let t0 = Instant::now();
    let grid = BrickGrid::new(info.dims, brick, edges::halo(&params));
    let mut samples: Vec<BlurSample> = Vec::new();
    let mut gradients = GradientHistogram::default();
    driver.map_bricks(
        "survey",
        volume,
        &grid,
        |b: &BrickData, scratch: &mut EdgeScratch| {
            edges::survey(&b.values, &b.brick.sample, &b.brick.core, &params, scratch)
        },
        |_, s| {
            add(&mut survey_stats, &s.stats);
            samples.extend(s.blur);
            gradients.merge(&s.histogram);
            Ok(())
        },
    )?;
    let (sigma, rule) = match edges::estimate_blur(&samples, values, info.spacing)? {
        Some(est) => (Some(est.sigma), Thresholds::Blur { sigma: est.sigma }),
        None => (None, Thresholds::Paper),
    };
    let (t_high, t_low) = match rule {
        Thresholds::Paper => edges::thresholds(values, info.spacing, rule)?,
        Thresholds::Blur { sigma } => {
            let d = edges::data_thresholds(values, info.spacing, sigma, &gradients)?;
            (d.high, d.low)
        }
    };
    let survey = t0.elapsed().as_secs_f64();
    let blur_samples = samples.len();
    drop(samples);

    let t0 = Instant::now();
    params.blur_every = 0;
    params.prune = Some(Prune { t_low, t_high });
    let mut bricks: Vec<BrickEdges> = Vec::with_capacity(grid.len() as usize);
    let mut labelled = Vec::with_capacity(grid.len() as usize);
    driver.map_bricks(
        "edges",
        volume,
        &grid,
        |b: &BrickData, scratch: &mut EdgeScratch| {
            let e = edges::detect(
                &b.values,
                &b.brick.sample,
                &b.brick.core,
                &params,
                t_low as f32,
                scratch,
            )?;
            let local = variant
                .proposed
                .then(|| hysteresis::local_components(&e, t_low, t_high));
            Ok::<_, ExtractError>((e, local))
        },
        |_, (e, local)| {
            add(&mut detect_stats, &e.stats);
            bricks.push(e);
            labelled.extend(local);
            Ok(())
        },
    )?;
    let candidates = bricks.iter().map(|b| b.points.len() as u64).sum();
    let detect = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let (locals, seams): (Vec<_>, Vec<_>) = if variant.proposed {
        labelled.into_iter().unzip()
    } else {
        bricks
            .iter()
            .map(|b| hysteresis::local_components(b, t_low, t_high))
            .unzip()
    };
    let t_local = t0.elapsed().as_secs_f64();
    let resolved = hysteresis::resolve(&grid, &seams)?;
    drop(seams);
    let t_resolve = t0.elapsed().as_secs_f64();
    let mut points: Vec<EdgePoint> = if variant.proposed {
        let kept: Vec<Vec<bool>> = locals
            .iter()
            .zip(&resolved)
            .map(|(l, r)| l.kept_points(r))
            .collect();
        let n = kept.iter().flatten().filter(|&&k| k).count();
        let mut points = Vec::with_capacity(n);
        for (b, k) in bricks.iter().zip(&kept) {
            points.extend(b.points.iter().zip(k).filter(|(_, k)| **k).map(|(p, _)| *p));
        }
        points
    } else {
        bricks
            .iter()
            .zip(&locals)
            .zip(&resolved)
            .flat_map(|((b, l), r)| hysteresis::keep(b, l, r))
            .collect()
    };
    drop((bricks, locals, resolved));
    let t_keep = t0.elapsed().as_secs_f64();
    if variant.proposed {
        points.sort_by_key(|e| e.index);
    } else {
        points.sort_unstable_by_key(|e| e.index);
    }
    let t_sort = t0.elapsed().as_secs_f64();
    let mut by_brick: Vec<Vec<u32>> = vec![Vec::new(); grid.len() as usize];
    for (k, e) in points.iter().enumerate() {
        by_brick[grid.brick_of(global_coord(info.dims, e.index)) as usize].push(k as u32);
    }
    let hysteresis = t0.elapsed().as_secs_f64();
    let hysteresis_parts = [
        t_local,
        t_resolve - t_local,
        t_keep - t_resolve,
        t_sort - t_keep,
        hysteresis - t_sort,
    ];
    Ok(Step1 {
        survey,
        detect,
        hysteresis,
        hysteresis_parts,
        sigma,
        t_high,
        t_low,
        candidates,
        blur_samples,
        survey_stats,
        detect_stats,
        points,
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
    let ms = args
        .materials
        .iter()
        .map(|m| materials::parse_flag(m))
        .collect::<Result<Vec<_>, _>>()?;
    materials::validate(&ms)?;
    let values: Vec<f64> = ms.iter().map(|m| m.value).collect();
    let vol = volume::open(&args.volume, &OpenOptions::default())?;
    let info = vol.info().clone();
    let driver = Driver::new(args.threads, Progress::quiet())?;
    let voxels = info.voxel_count();
    let halo = edges::halo(&EdgeParams::new(info.dims, info.spacing));
    let grid = BrickGrid::new(info.dims, args.brick, halo);
    let mvs = |s: f64| voxels as f64 / s / 1e6;
    println!(
        "step1 bench: {} ({:?} {}, {:.1} MVoxel), {} threads on {} cores, brick {:?}, halo {}, \
         {} bricks, best of {}{}{}{}",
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
        if args.variant.proposed {
            ", proposed driver changes"
        } else {
            ""
        },
        if args.variant.survey_every > 1 {
            format!(", survey of one slab in {}", args.variant.survey_every)
        } else {
            String::new()
        },
        if args.variant.blur_every != edges::BLUR_EVERY {
            format!(", blur sample of one point in {}", args.variant.blur_every)
        } else {
            String::new()
        }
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
            let c0 = cpu_seconds(libc::CLOCK_THREAD_CPUTIME_ID);
            for b in grid.bricks() {
                if clear == 0 {
                    buf.clear();
                }
                buf.resize(b.sample.len() as usize, 0.0);
                vol.read_box(&b.sample, &mut buf);
            }
            *best = best.min(cpu_seconds(libc::CLOCK_THREAD_CPUTIME_ID) - c0);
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
    let mut hparts = [f64::INFINITY; 5];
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
        let (m, r) = measure(|| step1(&vol, &values, args.brick, &driver, args.variant))?;
        s1 = Some(m.best(s1));
        for (p, t) in parts.iter_mut().zip([r.survey, r.detect, r.hysteresis]) {
            *p = p.min(t);
        }
        for (p, t) in hparts.iter_mut().zip(r.hysteresis_parts) {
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
         hysteresis {:.3} s (local {:.3}, resolve {:.3}, keep {:.3}, sort {:.3}, per brick {:.3})",
        parts[0],
        mvs(parts[0]),
        parts[1],
        mvs(parts[1]),
        parts[2],
        hparts[0],
        hparts[1],
        hparts[2],
        hparts[3],
        hparts[4]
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
    let (a, b) = (&r.survey_stats, &r.detect_stats);
    println!(
        "survey: {} candidates, {} sampled maxima, {} blur samples; detect: {} candidates, \
         {} maxima, {} pruned, {} fallbacks",
        a.candidates, a.maxima, r.blur_samples, b.candidates, b.maxima, b.pruned, b.fallbacks
    );
    println!(
        "result: σ {} voxels, T_high {:.4}, T_low {:.4}, {} candidates, {} kept, digest {:016x}{}",
        r.sigma.map_or("-".to_string(), |s| format!("{s:.4}")),
        r.t_high,
        r.t_low,
        r.candidates,
        r.points.len(),
        digest(&r.points),
        grad.map_or(String::new(), |_| format!(" (gradient sum {check:.6e})"))
    );
    Ok(())
}
