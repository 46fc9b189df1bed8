//! The driver: the only place that owns threads, channels, progress and (later) checkpoints.
//!
//! A phase is an ordered map over work items (usually bricks): one reader thread loads items
//! (for bricks: reads the sample extent from the mapped volume) and sends them through a
//! bounded crossbeam channel to workers on the rayon pool; results flow back through a
//! second channel to the sink on the calling thread, which restores the sequence order
//! before handing them on. A token channel bounds the items between reader and sink, so
//! memory is bounded by `in_flight` bricks whatever the volume size, and output order never
//! depends on thread timing (polars-stream's morsel sequence numbers; OpenVDB's
//! `VolumeToMesh` phases).

pub mod checkpoint;
pub mod extract;
pub mod info;
pub mod job;
pub mod progress;
pub mod spill;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use crossbeam_channel::{bounded, unbounded};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::grid::{Brick, BrickGrid};
use crate::volume::Volume;
pub use checkpoint::{CheckpointError, UnitStore};
pub use progress::{Memory, Progress, ProgressMode};

/// Errors of the driver itself.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("--threads: could not start {threads} worker threads: {message}")]
    ThreadPool { threads: usize, message: String },
    #[error("could not install the Ctrl-C handler: {0}")]
    Signal(String),
}

/// Why a resumable phase stopped early.
#[derive(Debug, thiserror::Error)]
pub enum Halt {
    /// Ctrl-C (SIGINT) or SIGTERM: every finished unit is saved.
    #[error("interrupted")]
    Interrupted,
    /// Holds its cause in the message, so it is not also the source.
    #[error("checkpoint: {0}")]
    Checkpoint(CheckpointError),
}

impl From<CheckpointError> for Halt {
    fn from(e: CheckpointError) -> Self {
        Halt::Checkpoint(e)
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

/// Makes Ctrl-C (and SIGTERM) ask the driver to stop at the next unit boundary instead of
/// killing the process, so finished units stay saved and temporary files are removed.
/// A second Ctrl-C while stopping exits at once.
/// Installing it again (a second job in the same process) is a no-op.
pub fn install_interrupt_handler() -> Result<(), PipelineError> {
    static INSTALLED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| {
                if STOP.swap(true, Ordering::SeqCst) {
                    std::process::exit(130);
                }
            })
            .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(PipelineError::Signal)
}

/// Whether a stop was asked for.
pub fn interrupted() -> bool {
    STOP.load(Ordering::SeqCst)
}

pub use crate::volume::Samples;

/// A brick's samples: laid out over `brick.sample`, x fastest, with voxels outside the
/// volume replicating the edge voxel; as f32 in `values` or, where the stage asked for
/// [`SampleForm::Native`] and the volume stores 16-bit unsigned samples, as those in
/// `native` (`values` then empty).
pub struct BrickData {
    pub brick: Brick,
    pub values: Vec<f32>,
    pub native: Vec<u16>,
}

/// The samples a brick stage takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleForm {
    /// f32, whatever the volume stores.
    F32,
    /// The volume's own samples where they are 16-bit unsigned (half the bytes to read
    /// and hold: the stage converts them as it reads), else f32.
    Native,
}

impl BrickData {
    pub fn samples(&self) -> Samples<'_> {
        if self.values.is_empty() && !self.native.is_empty() {
            Samples::U16(&self.native)
        } else {
            Samples::F32(&self.values)
        }
    }
}

/// Owns the worker pool and the progress reporter for one job.
pub struct Driver {
    pool: rayon::ThreadPool,
    threads: usize,
    in_flight: usize,
    /// Bytes the bricks in flight may take (samples and per-brick results); `None`: no limit.
    brick_budget: Option<u64>,
    progress: Progress,
}

/// How a phase's units are saved and found again (only phases whose results serialise).
trait Codec<T>: Sync {
    /// The unit's saved result, if there is a usable one.
    fn load(&self, unit: u64, progress: &Progress) -> Option<T>;
    fn save(&self, unit: u64, t: &T) -> Result<(), CheckpointError>;
}

impl<T: Serialize + DeserializeOwned> Codec<T> for UnitStore {
    fn load(&self, unit: u64, progress: &Progress) -> Option<T> {
        match UnitStore::load(self, unit)? {
            Ok(t) => Some(t),
            Err(e) => {
                progress.message(&format!("checkpoint {e}; redoing that unit"));
                None
            }
        }
    }

    fn save(&self, unit: u64, t: &T) -> Result<(), CheckpointError> {
        UnitStore::save(self, unit, t)
    }
}

/// An item on its way to a worker: to compute, or already finished in an earlier run.
enum Unit<L, T> {
    Fresh(L),
    Saved(T),
}

impl Driver {
    /// `threads == 0` means one per core.
    pub fn new(threads: usize, progress: Progress) -> Result<Driver, PipelineError> {
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("ctmesh-worker-{i}"))
            .build()
            .map_err(|e| PipelineError::ThreadPool {
                threads,
                message: e.to_string(),
            })?;
        Ok(Driver {
            pool,
            threads,
            in_flight: 2 * threads + 2,
            brick_budget: None,
            progress,
        })
    }

    /// Bounds the bytes of the bricks in flight: a phase whose bricks take `b` bytes each
    /// holds at most `budget / b` of them (never fewer than one per worker plus one).
    pub fn with_brick_budget(mut self, budget: Option<u64>) -> Driver {
        self.brick_budget = budget;
        self
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The most items loaded but not yet consumed by a sink, at any moment.
    pub fn in_flight(&self) -> usize {
        self.in_flight
    }

    /// The items in flight for bricks of `bytes` each, within the brick budget.
    pub fn in_flight_for(&self, bytes: u64) -> usize {
        match self.brick_budget {
            None => self.in_flight,
            Some(b) => ((b / bytes.max(1)) as usize).clamp(self.threads + 1, self.in_flight),
        }
    }

    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// The worker pool, for global steps (graph components) that run their own parallel loops.
    pub fn pool(&self) -> &rayon::ThreadPool {
        &self.pool
    }

    /// Runs `work` over every brick of `grid` — each given its samples (as `form` asks,
    /// [`BrickData::samples`]) and a per-worker scratch `W` — and hands the results to
    /// `sink` in brick order.
    pub fn map_bricks<T, W, E, F, S>(
        &self,
        stage: &str,
        form: SampleForm,
        volume: &dyn Volume,
        grid: &BrickGrid,
        work: F,
        sink: S,
    ) -> Result<(), E>
    where
        T: Send,
        W: Default,
        E: Send,
        F: Fn(&BrickData, &mut W) -> Result<T, E> + Sync,
        S: FnMut(Brick, T) -> Result<(), E>,
    {
        let bricks: Vec<Brick> = grid.bricks().collect();
        self.bricks_inner(stage, form, volume, &bricks, None, None, work, sink)
    }

    /// [`Driver::map_bricks`] for a phase of a resumable job: a brick whose unit `store`
    /// holds (from an earlier, interrupted run) is not read nor computed again; every
    /// computed brick's result is saved there before the sink sees it. Stops with
    /// [`Halt::Interrupted`] at the next brick after Ctrl-C.
    #[allow(clippy::too_many_arguments)]
    pub fn map_bricks_saved<T, W, E, F, S>(
        &self,
        stage: &str,
        form: SampleForm,
        volume: &dyn Volume,
        grid: &BrickGrid,
        store: Option<&UnitStore>,
        work: F,
        sink: S,
    ) -> Result<(), E>
    where
        T: Send + Serialize + DeserializeOwned,
        W: Default,
        E: Send + From<Halt>,
        F: Fn(&BrickData, &mut W) -> Result<T, E> + Sync,
        S: FnMut(Brick, T) -> Result<(), E>,
    {
        let bricks: Vec<Brick> = grid.bricks().collect();
        self.map_some_bricks_saved(stage, form, volume, &bricks, store, work, sink)
    }

    /// [`Driver::map_bricks_saved`] over some bricks of a grid only, in the given order
    /// (units are numbered by brick index; bricks not listed are not read).
    #[allow(clippy::too_many_arguments)]
    pub fn map_some_bricks_saved<T, W, E, F, S>(
        &self,
        stage: &str,
        form: SampleForm,
        volume: &dyn Volume,
        bricks: &[Brick],
        store: Option<&UnitStore>,
        work: F,
        sink: S,
    ) -> Result<(), E>
    where
        T: Send + Serialize + DeserializeOwned,
        W: Default,
        E: Send + From<Halt>,
        F: Fn(&BrickData, &mut W) -> Result<T, E> + Sync,
        S: FnMut(Brick, T) -> Result<(), E>,
    {
        let codec = store.map(|s| s as &dyn Codec<T>);
        self.bricks_inner(
            stage,
            form,
            volume,
            bricks,
            codec,
            Some(&|h| E::from(h)),
            work,
            sink,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn bricks_inner<T, W, E, F, S>(
        &self,
        stage: &str,
        form: SampleForm,
        volume: &dyn Volume,
        bricks: &[Brick],
        codec: Option<&dyn Codec<T>>,
        halt: Option<&(dyn Fn(Halt) -> E + Sync)>,
        work: F,
        mut sink: S,
    ) -> Result<(), E>
    where
        T: Send,
        W: Default,
        E: Send,
        F: Fn(&BrickData, &mut W) -> Result<T, E> + Sync,
        S: FnMut(Brick, T) -> Result<(), E>,
    {
        // Buffers return here once a worker is done with them, so at most `in_flight` exist.
        let (free_tx, free_rx) = unbounded::<(Vec<f32>, Vec<u16>)>();
        let native = form == SampleForm::Native && volume.info().dtype == crate::volume::DType::U16;
        let load = |brick: Brick| -> Result<BrickData, E> {
            let (mut values, mut raw) = free_rx.try_recv().unwrap_or_default();
            // `read_box` writes every entry: only a grown buffer needs filling first.
            let n = brick.sample.len() as usize;
            if native {
                raw.resize(n, 0);
                if volume.read_box_u16(&brick.sample, &mut raw) {
                    values.clear();
                    return Ok(BrickData {
                        brick,
                        values,
                        native: raw,
                    });
                }
                raw.clear();
            }
            values.resize(n, 0.0);
            volume.read_box(&brick.sample, &mut values);
            Ok(BrickData {
                brick,
                values,
                native: raw,
            })
        };
        let work = |data: BrickData, scratch: &mut W| -> Result<T, E> {
            let r = work(&data, scratch);
            let _ = free_tx.send((data.values, data.native));
            r
        };
        // Samples, and results and scratch of about as much again.
        let bytes = bricks.first().map_or(0, |b| b.sample.len()) * if native { 2 } else { 4 } * 2;
        self.run_inner(
            stage,
            "bricks",
            bricks.iter().copied(),
            |b: &Brick| b.index,
            load,
            work,
            |seq, t| sink(bricks[seq as usize], t),
            codec,
            halt,
            self.in_flight_for(bytes),
        )
    }

    /// The general form: `load` runs on one reader thread in sequence order, `work` on the
    /// pool, `sink` on the calling thread in sequence order. Stops at the first error, and
    /// at the next item after Ctrl-C or SIGTERM (once [`install_interrupt_handler`] is
    /// installed) with the error `stopped()`: for a phase that saves nothing but must not be
    /// killed half-way, its temporary outputs being removed as they drop.
    #[allow(clippy::too_many_arguments)]
    pub fn run_ordered<I, L, T, W, E>(
        &self,
        stage: &str,
        unit: &str,
        items: impl ExactSizeIterator<Item = I> + Send,
        stopped: impl Fn() -> E + Sync,
        load: impl FnMut(I) -> Result<L, E> + Send,
        work: impl Fn(L, &mut W) -> Result<T, E> + Sync,
        sink: impl FnMut(u64, T) -> Result<(), E>,
    ) -> Result<(), E>
    where
        L: Send,
        T: Send,
        W: Default,
        E: Send,
    {
        // Without a store the only halt is the interrupt.
        let halt = |_: Halt| stopped();
        self.run_inner(
            stage,
            unit,
            items,
            |_: &I| 0,
            load,
            work,
            sink,
            None,
            Some(&halt),
            self.in_flight,
        )
    }

    /// [`Driver::run_ordered`] for a phase of a resumable job (see
    /// [`Driver::map_bricks_saved`]); `unit_of` numbers the items' units.
    #[allow(clippy::too_many_arguments)]
    pub fn run_ordered_saved<I, L, T, W, E>(
        &self,
        stage: &str,
        unit: &str,
        items: impl ExactSizeIterator<Item = I> + Send,
        unit_of: impl Fn(&I) -> u64 + Send,
        store: Option<&UnitStore>,
        load: impl FnMut(I) -> Result<L, E> + Send,
        work: impl Fn(L, &mut W) -> Result<T, E> + Sync,
        sink: impl FnMut(u64, T) -> Result<(), E>,
    ) -> Result<(), E>
    where
        L: Send,
        T: Send + Serialize + DeserializeOwned,
        W: Default,
        E: Send + From<Halt>,
    {
        let codec = store.map(|s| s as &dyn Codec<T>);
        self.run_inner(
            stage,
            unit,
            items,
            unit_of,
            load,
            work,
            sink,
            codec,
            Some(&|h| E::from(h)),
            self.in_flight,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn run_inner<I, L, T, W, E>(
        &self,
        stage: &str,
        unit: &str,
        items: impl ExactSizeIterator<Item = I> + Send,
        unit_of: impl Fn(&I) -> u64 + Send,
        load: impl FnMut(I) -> Result<L, E> + Send,
        work: impl Fn(L, &mut W) -> Result<T, E> + Sync,
        mut sink: impl FnMut(u64, T) -> Result<(), E>,
        codec: Option<&dyn Codec<T>>,
        halt: Option<&(dyn Fn(Halt) -> E + Sync)>,
        in_flight: usize,
    ) -> Result<(), E>
    where
        L: Send,
        T: Send,
        W: Default,
        E: Send,
    {
        let bar = self.progress.stage(stage, items.len() as u64, unit);
        let reused = AtomicU64::new(0);
        let mut load = load;
        let work = &work;
        let (reused_ref, progress) = (&reused, &self.progress);
        let result = std::thread::scope(|ts| {
            let (work_tx, work_rx) = bounded::<(u64, u64, Unit<L, T>)>(self.threads);
            let (res_tx, res_rx) = bounded::<(u64, Result<T, E>)>(in_flight);
            let (tok_tx, tok_rx) = bounded::<()>(in_flight);

            let reader_res = res_tx.clone();
            ts.spawn(move || {
                for (seq, item) in items.enumerate() {
                    let seq = seq as u64;
                    if tok_tx.send(()).is_err() {
                        return;
                    }
                    if let Some(h) = halt.filter(|_| interrupted()) {
                        let _ = reader_res.send((seq, Err(h(Halt::Interrupted))));
                        return;
                    }
                    let u = unit_of(&item);
                    let next = match codec.and_then(|c| c.load(u, progress)) {
                        Some(t) => {
                            reused_ref.fetch_add(1, Ordering::Relaxed);
                            Ok(Unit::Saved(t))
                        }
                        None => load(item).map(Unit::Fresh),
                    };
                    match next {
                        Ok(l) => {
                            if work_tx.send((seq, u, l)).is_err() {
                                return;
                            }
                        }
                        Err(e) => {
                            let _ = reader_res.send((seq, Err(e)));
                            return;
                        }
                    }
                }
            });

            self.pool.in_place_scope(|s| {
                for _ in 0..self.threads {
                    let rx = work_rx.clone();
                    let tx = res_tx.clone();
                    s.spawn(move |_| {
                        let mut scratch = W::default();
                        for (seq, u, l) in rx {
                            let r = match l {
                                Unit::Saved(t) => Ok(t),
                                Unit::Fresh(l) => work(l, &mut scratch).and_then(|t| {
                                    match (codec.map(|c| c.save(u, &t)), halt) {
                                        (Some(Err(e)), Some(h)) => Err(h(Halt::Checkpoint(e))),
                                        _ => Ok(t),
                                    }
                                }),
                            };
                            if tx.send((seq, r)).is_err() {
                                return;
                            }
                        }
                    });
                }
                drop(work_rx);
                drop(res_tx);

                let mut pending: BTreeMap<u64, Result<T, E>> = BTreeMap::new();
                let mut next = 0u64;
                let mut result = Ok(());
                'recv: for (seq, r) in res_rx.iter() {
                    pending.insert(seq, r);
                    while let Some(r) = pending.remove(&next) {
                        next += 1;
                        let _ = tok_rx.recv();
                        if let Err(e) = r.and_then(|t| sink(next - 1, t)) {
                            result = Err(e);
                            break 'recv;
                        }
                        bar.inc(1);
                    }
                }
                // Dropping the receivers unblocks the reader and the workers after an error.
                drop(res_rx);
                drop(tok_rx);
                result
            })
        });
        let reused = reused.into_inner();
        if reused > 0 {
            self.progress.message(&format!(
                "{stage}: {reused} of {} {unit} taken from checkpoints",
                bar.total()
            ));
        }
        if result.is_ok() {
            bar.finish();
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Extent;
    use crate::volume::{DType, VolumeInfo};

    /// A volume whose value at `p` is a hash of `p`, with edge clamping.
    struct Hashed(VolumeInfo);

    fn value(dims: [u64; 3], p: [i64; 3]) -> f32 {
        let c: [i64; 3] = std::array::from_fn(|a| p[a].clamp(0, dims[a] as i64 - 1));
        ((c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791)).rem_euclid(10007) as f32
    }

    impl Volume for Hashed {
        fn info(&self) -> &VolumeInfo {
            &self.0
        }
        fn read_box(&self, ext: &Extent, out: &mut [f32]) {
            for (n, p) in ext.points().enumerate() {
                out[n] = value(self.0.dims, p);
            }
        }
    }

    fn hashed(dims: [u64; 3]) -> Hashed {
        Hashed(VolumeInfo {
            dims,
            dtype: DType::F32,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        })
    }

    /// [`Hashed`] as a volume of 16-bit unsigned samples.
    struct Hashed16(VolumeInfo);

    impl Volume for Hashed16 {
        fn info(&self) -> &VolumeInfo {
            &self.0
        }
        fn read_box(&self, ext: &Extent, out: &mut [f32]) {
            for (n, p) in ext.points().enumerate() {
                out[n] = value(self.0.dims, p);
            }
        }
        fn read_box_u16(&self, ext: &Extent, out: &mut [u16]) -> bool {
            for (n, p) in ext.points().enumerate() {
                out[n] = value(self.0.dims, p) as u16;
            }
            true
        }
    }

    /// Every brick's samples as the stage got them: `true` where they came as u16.
    fn samples_of(v: &dyn Volume, form: SampleForm) -> Vec<(bool, Vec<f32>)> {
        let grid = BrickGrid::new(v.info().dims, [5, 4, 3], [1, 2, 1]);
        let driver = Driver::new(2, Progress::quiet()).unwrap();
        let mut out = Vec::new();
        driver
            .map_bricks(
                "test",
                form,
                v,
                &grid,
                |d: &BrickData, _: &mut ()| -> Result<_, ()> {
                    Ok(match d.samples() {
                        Samples::F32(s) => (false, s.to_vec()),
                        Samples::U16(s) => (true, s.iter().map(|&v| v as f32).collect()),
                    })
                },
                |_, r| {
                    out.push(r);
                    Ok(())
                },
            )
            .unwrap();
        out
    }

    #[test]
    fn a_stage_asking_for_native_samples_gets_a_u16_volumes_own_and_f32_of_any_other() {
        let dims = [11, 9, 7];
        let info = |dtype| VolumeInfo {
            dims,
            dtype,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        };
        let want: Vec<(bool, Vec<f32>)> = samples_of(&Hashed(info(DType::F32)), SampleForm::F32);
        assert!(want.len() > 10 && want.iter().all(|(u, _)| !u));
        // Buffers are reused from brick to brick: each brick's values are its own.
        assert!(want.windows(2).all(|w| w[0].1 != w[1].1));
        let native = samples_of(&Hashed16(info(DType::U16)), SampleForm::Native);
        assert!(
            native.iter().all(|(u, _)| *u),
            "a u16 volume gives u16 samples"
        );
        assert_eq!(
            native.iter().map(|(_, v)| v).collect::<Vec<_>>(),
            want.iter().map(|(_, v)| v).collect::<Vec<_>>()
        );
        // Asked for f32, or a volume of another type: f32.
        assert_eq!(
            samples_of(&Hashed16(info(DType::U16)), SampleForm::F32),
            want
        );
        assert_eq!(
            samples_of(&Hashed(info(DType::F32)), SampleForm::Native),
            want
        );
    }

    /// Per-voxel 3×3×3 sum over each core, collected in sink order: a stage with a halo.
    fn box_sums(dims: [u64; 3], core: [u64; 3], threads: usize) -> Vec<(u64, f32)> {
        let v = hashed(dims);
        let grid = BrickGrid::new(dims, core, [1, 1, 1]);
        let driver = Driver::new(threads, Progress::quiet()).unwrap();
        let mut out = Vec::new();
        driver
            .map_bricks(
                "test",
                SampleForm::F32,
                &v,
                &grid,
                |d: &BrickData, _: &mut ()| -> Result<Vec<(u64, f32)>, ()> {
                    let s = &d.brick.sample;
                    Ok(d.brick
                        .core
                        .points()
                        .map(|p| {
                            let mut sum = 0.0;
                            for dz in -1..=1 {
                                for dy in -1..=1 {
                                    for dx in -1..=1 {
                                        sum += d.values
                                            [s.offset_of([p[0] + dx, p[1] + dy, p[2] + dz])];
                                    }
                                }
                            }
                            (crate::grid::global_index(dims, p), sum)
                        })
                        .collect())
                },
                |_, r| {
                    out.extend(r);
                    Ok(())
                },
            )
            .unwrap();
        out
    }

    #[test]
    fn results_do_not_depend_on_threads_or_brick_size_once_sorted_and_order_is_brick_order() {
        let dims = [29, 17, 13];
        let mut reference = box_sums(dims, [29, 17, 13], 1);
        reference.sort_by_key(|r| r.0);
        for core in [[4, 4, 4], [5, 7, 3], [16, 16, 16], [1, 17, 2]] {
            let one = box_sums(dims, core, 1);
            let two = box_sums(dims, core, 2);
            let four = box_sums(dims, core, 4);
            assert_eq!(
                one, two,
                "order differs between 1 and 2 threads, core {core:?}"
            );
            assert_eq!(
                one, four,
                "order differs between 1 and 4 threads, core {core:?}"
            );
            let mut sorted = one.clone();
            sorted.sort_by_key(|r| r.0);
            assert_eq!(sorted, reference, "values differ for core {core:?}");
        }
    }

    #[test]
    fn brick_samples_equal_the_same_box_cut_from_the_volume() {
        let dims = [23, 11, 9];
        let v = hashed(dims);
        for core in [[5, 7, 3], [6, 6, 6], [23, 11, 9]] {
            let grid = BrickGrid::new(dims, core, [3, 2, 4]);
            let driver = Driver::new(2, Progress::quiet()).unwrap();
            let mut count = 0;
            driver
                .map_bricks(
                    "t",
                    SampleForm::F32,
                    &v,
                    &grid,
                    |d: &BrickData, _: &mut ()| -> Result<(), String> {
                        for (n, p) in d.brick.sample.points().enumerate() {
                            if d.values[n] != value(dims, p) {
                                return Err(format!("brick {} at {p:?}", d.brick.index));
                            }
                        }
                        Ok(())
                    },
                    |_, ()| {
                        count += 1;
                        Ok(())
                    },
                )
                .unwrap();
            assert_eq!(count, grid.len());
        }
    }

    #[test]
    fn an_error_stops_the_phase_without_hanging_and_is_returned() {
        let driver = Driver::new(2, Progress::quiet()).unwrap();
        let mut seen = Vec::new();
        let r = driver.run_ordered(
            "t",
            "items",
            0..1000u64 as usize,
            || "stopped".to_string(),
            |i| Ok(i as u64),
            |i, _: &mut ()| {
                if i == 37 {
                    Err(format!("item {i}"))
                } else {
                    Ok(i)
                }
            },
            |seq, i| {
                assert_eq!(seq, i);
                seen.push(i);
                Ok(())
            },
        );
        assert_eq!(r, Err("item 37".to_string()));
        assert_eq!(seen, (0..37).collect::<Vec<_>>());
    }

    #[test]
    fn no_more_than_in_flight_items_are_held_between_reader_and_sink() {
        use std::sync::atomic::{AtomicI64, Ordering};
        let driver = Driver::new(2, Progress::quiet()).unwrap();
        let live = AtomicI64::new(0);
        let peak = AtomicI64::new(0);
        driver
            .run_ordered(
                "t",
                "items",
                0..500usize,
                || (),
                |i| {
                    let n = live.fetch_add(1, Ordering::SeqCst) + 1;
                    peak.fetch_max(n, Ordering::SeqCst);
                    Ok::<usize, ()>(i)
                },
                |i, _: &mut ()| {
                    // Make early items slow so later ones pile up if nothing bounds them.
                    if i % 50 == 0 {
                        std::thread::sleep(std::time::Duration::from_millis(5));
                    }
                    Ok(i)
                },
                |_, _| {
                    live.fetch_sub(1, Ordering::SeqCst);
                    Ok(())
                },
            )
            .unwrap();
        assert!(peak.load(Ordering::SeqCst) <= driver.in_flight() as i64 + 1);
    }
}
