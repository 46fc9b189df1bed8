//! Progress for people and servers: indicatif bars on a terminal, one JSON object per line
//! on stderr for job schedulers (`--progress json`), or nothing (`--quiet`).
//!
//! Only the driver ([`super`]) creates stages; stages of the method never see this.
//!
//! Every finished stage is also recorded ([`StageRecord`]: wall time, units, the largest
//! resident memory seen while it ran), whatever the display, so a job report can list the
//! time and memory per stage ([`Progress::stages`]).

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ProgressMode {
    /// Bars when stderr is a terminal, nothing otherwise.
    Auto,
    /// Bars.
    Bar,
    /// One JSON object per line on stderr.
    Json,
    /// Nothing.
    Quiet,
}

/// Memory of this process, from /proc/self/status (zero where unavailable).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Memory {
    pub rss_bytes: u64,
    /// Resident anonymous memory: what the process itself allocated, apart from mapped file
    /// pages the kernel can drop.
    pub rss_anon_bytes: u64,
    pub peak_rss_bytes: u64,
}

impl Memory {
    pub fn now() -> Memory {
        let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
            return Memory::default();
        };
        let field = |name: &str| {
            s.lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
                .map_or(0, |kb| kb * 1024)
        };
        Memory {
            rss_bytes: field("VmRSS:"),
            rss_anon_bytes: field("RssAnon:"),
            peak_rss_bytes: field("VmHWM:"),
        }
    }
}

enum Sink {
    Quiet,
    Bars(MultiProgress),
    Json(Mutex<()>),
}

/// One finished stage, as [`Progress::stages`] lists it.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageRecord {
    pub name: String,
    /// Its work units and what they are ("bricks", "blocks", …).
    pub units: u64,
    pub unit: String,
    /// Wall seconds from its start to its end.
    pub seconds: f64,
    /// The largest resident memory sampled while it ran (at its start, its end, and at
    /// least every [`MEMORY_SAMPLE`] of its progress), and of it the anonymous part.
    pub peak_rss_bytes: u64,
    pub peak_rss_anon_bytes: u64,
}

/// How often a running stage samples the process's memory for its [`StageRecord`].
pub const MEMORY_SAMPLE: Duration = Duration::from_millis(100);

/// The job's progress reporter; cheap to clone.
#[derive(Clone)]
pub struct Progress {
    sink: Arc<Sink>,
    start: Instant,
    /// The finished stages, in the order they finished.
    log: Arc<Mutex<Vec<StageRecord>>>,
}

impl Progress {
    pub fn new(mode: ProgressMode) -> Progress {
        let sink = match mode {
            ProgressMode::Quiet => Sink::Quiet,
            ProgressMode::Json => Sink::Json(Mutex::new(())),
            ProgressMode::Bar => {
                Sink::Bars(MultiProgress::with_draw_target(ProgressDrawTarget::stderr()))
            }
            ProgressMode::Auto if std::io::stderr().is_terminal() => {
                Sink::Bars(MultiProgress::with_draw_target(ProgressDrawTarget::stderr()))
            }
            ProgressMode::Auto => Sink::Quiet,
        };
        Progress {
            sink: Arc::new(sink),
            start: Instant::now(),
            log: Arc::new(Mutex::new(Vec::new())),
        }
    }

    /// The stages finished so far, in the order they finished.
    pub fn stages(&self) -> Vec<StageRecord> {
        self.log.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Seconds since this reporter was made (the job's start).
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    pub fn quiet() -> Progress {
        Progress::new(ProgressMode::Quiet)
    }

    /// Starts a stage of `total` units (`unit` names them: "bricks", "nodes", …).
    pub fn stage(&self, name: &str, total: u64, unit: &str) -> Stage {
        let bar = match &*self.sink {
            Sink::Bars(m) => {
                let b = m.add(ProgressBar::new(total));
                b.set_style(
                    ProgressStyle::with_template(&format!(
                        "{{prefix:>12}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}}"
                    ))
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                b.set_prefix(name.to_string());
                Some(b)
            }
            _ => None,
        };
        let s = Stage {
            progress: self.clone(),
            name: name.to_string(),
            unit: unit.to_string(),
            total,
            done: AtomicU64::new(0),
            started: Instant::now(),
            last_json: Mutex::new(None),
            last_percent: AtomicU64::new(0),
            peak: Mutex::new((Instant::now(), Memory::now())),
            bar,
        };
        s.emit(true);
        s
    }

    /// A free-form message (a bar-safe eprintln; a JSON line with `message` in JSON mode).
    pub fn message(&self, text: &str) {
        match &*self.sink {
            Sink::Quiet => {}
            Sink::Bars(m) => {
                let _ = m.println(text);
            }
            Sink::Json(lock) => {
                let _g = lock.lock();
                let line = serde_json::json!({ "message": text, "elapsed_s": self.start.elapsed().as_secs_f64() });
                let _ = writeln!(std::io::stderr(), "{line}");
            }
        }
    }
}

/// One stage's counter.
pub struct Stage {
    progress: Progress,
    name: String,
    unit: String,
    total: u64,
    done: AtomicU64,
    started: Instant,
    last_json: Mutex<Option<Instant>>,
    /// The whole percent of `total` at the last JSON line.
    last_percent: AtomicU64,
    /// When memory was last sampled, and the largest seen (per field).
    peak: Mutex<(Instant, Memory)>,
    bar: Option<ProgressBar>,
}

impl Stage {
    pub fn inc(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
        if let Some(b) = &self.bar {
            b.inc(n);
        }
        self.sample(false);
        self.emit(false);
    }

    /// Samples the memory if [`MEMORY_SAMPLE`] has passed since the last sample (or
    /// `force`), keeping the largest values.
    fn sample(&self, force: bool) {
        let mut p = self.peak.lock().unwrap_or_else(|e| e.into_inner());
        if !force && p.0.elapsed() < MEMORY_SAMPLE {
            return;
        }
        let m = Memory::now();
        p.0 = Instant::now();
        p.1.rss_bytes = p.1.rss_bytes.max(m.rss_bytes);
        p.1.rss_anon_bytes = p.1.rss_anon_bytes.max(m.rss_anon_bytes);
    }

    pub fn total(&self) -> u64 {
        self.total
    }

    pub fn done(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }

    /// Ends the stage, reporting `done == total`.
    pub fn finish(self) {
        self.done.store(self.total, Ordering::Relaxed);
        if let Some(b) = &self.bar {
            b.finish();
        }
        self.emit(true);
        self.sample(true);
        let peak = self.peak.lock().unwrap_or_else(|e| e.into_inner()).1;
        let record = StageRecord {
            name: self.name.clone(),
            units: self.total,
            unit: self.unit.clone(),
            seconds: self.started.elapsed().as_secs_f64(),
            peak_rss_bytes: peak.rss_bytes,
            peak_rss_anon_bytes: peak.rss_anon_bytes,
        };
        self.progress
            .log
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(record);
    }

    fn emit(&self, force: bool) {
        let Sink::Json(lock) = &*self.progress.sink else {
            return;
        };
        // A line at least every whole percent of the stage and every half second, so a
        // scheduler sees steady steps on long stages without a flood on short ones.
        let done = self.done();
        let percent = (done * 100).checked_div(self.total).unwrap_or(100);
        {
            let mut last = self.last_json.lock().unwrap_or_else(|e| e.into_inner());
            let stepped = percent > self.last_percent.load(Ordering::Relaxed);
            if !force && !stepped && last.is_some_and(|t| t.elapsed() < Duration::from_millis(500))
            {
                return;
            }
            *last = Some(Instant::now());
            self.last_percent.store(percent, Ordering::Relaxed);
        }
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = if done == 0 || done >= self.total {
            if done >= self.total { 0.0 } else { f64::NAN }
        } else {
            elapsed * (self.total - done) as f64 / done as f64
        };
        let mem = Memory::now();
        let line = serde_json::json!({
            "stage": self.name,
            "done": done,
            "total": self.total,
            "elapsed_s": elapsed,
            "eta_s": if eta.is_finite() { serde_json::json!(eta) } else { serde_json::Value::Null },
            "rss_bytes": mem.rss_bytes,
            "rss_anon_bytes": mem.rss_anon_bytes,
        });
        let _g = lock.lock();
        let _ = writeln!(std::io::stderr(), "{line}");
    }
}
