//! The driver of `ctmesh extract`: the method's phases in order, each a parallel loop over
//! bricks (or a global step over assembled data), each phase's bulk data freed when the
//! next no longer needs it (OpenVDB's `VolumeToMesh`).
//!
//! 1. **edges** — per brick, METHOD.md Step 1's edge-voxels with sub-voxel points and normals
//!    (with a low floor, since the thresholds are not known yet);
//!    *global*: the blur estimate, the hysteresis thresholds, the hysteresis traced across
//!    bricks.
//! 2. **offsets** — per brick, the two descended offset-points of each kept edge-point;
//!    *global*: the edge-point graph, the energy, α-expansion per connected component.
//! 3. **regions** — per brick, `f_j` and `l(x)` on the core, kept as runs along x; the
//!    components of grid points where no `f_j` is defined; *global*: their labels, across
//!    bricks.
//! 4. **contour** — per brick, the finished labels of the core and its one-point halo read
//!    from phase 3's runs, `f_j` evaluated only at the ends of crossed edges, dual
//!    contouring of the core's cells and edges; the pieces merged by 64-bit vertex key.

use crate::config::{ExtractConfig, Smoothing};
use crate::grid::{Brick, BrickGrid, Extent, global_coord, global_index};
use crate::materials::min_contrast;
use crate::mesh::{Frame, Mesh, MeshError, MeshOut, MeshPiece, Pass, Quad, Totals, merge_slabs};
use crate::pipeline::SampleForm;
use crate::pipeline::job::{JobError, WorkDir};
use crate::pipeline::spill::Spill;
use crate::pipeline::{BrickData, Driver, Halt, UnitStore};
use crate::stage::contour::{self, ContourParams, ContourScratch, ContourStats, LabelBrick};
use crate::stage::cut;
use crate::stage::edges::EdgePoint;
use crate::stage::edges::sigma::GradientHistogram;
use crate::stage::edges::{
    self, BlurProfile, BrickEdges, EdgeParams, EdgeScratch, Prune, Thresholds,
};
use crate::stage::energy::{self, DataBlur, DataTerm, EnergyParams};
use crate::stage::hysteresis;
use crate::stage::implicit::{self, ImplicitParams, OrientedPoint};
use crate::stage::iso::{self, IsoField};
use crate::stage::offsets::{self, EdgeInput, OffsetParams, PackedOffset, Stop};
use crate::stage::regions::{self, RegionBrick};
use crate::stage::topology::{self, FloorReport};
use crate::volume::Volume;
use crate::volume::VolumeInfo;
use crate::volume::writer::NrrdBrickWriter;
use rayon::prelude::*;

/// Errors of the extract phases.
#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error(transparent)]
    Edges(#[from] edges::EdgeError),
    #[error(transparent)]
    Hysteresis(#[from] hysteresis::HysteresisError),
    /// Holds its cause in the message, so it is not also the source.
    #[error("graph-cut: {0}")]
    Maxflow(crate::maxflow::MaxflowError),
    #[error(transparent)]
    Contour(#[from] contour::ContourError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("--labels {}: {error}", path.display())]
    LabelVolume {
        path: std::path::PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Halt(#[from] Halt),
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("work folder: {0}")]
    Spill(String),
}

impl From<crate::maxflow::MaxflowError> for ExtractError {
    fn from(e: crate::maxflow::MaxflowError) -> Self {
        ExtractError::Maxflow(e)
    }
}

/// Bytes per kept edge-point of the arrays that may go to scratch files: the point and its
/// two packed offset-points.
pub const SPILL_BYTES_PER_POINT: u64 =
    (std::mem::size_of::<EdgePoint>() + std::mem::size_of::<[PackedOffset; 2]>()) as u64;

/// The checkpoint units of `stage` when the job keeps them.
fn units(work: Option<&WorkDir>, stage: &str) -> Result<Option<UnitStore>, ExtractError> {
    Ok(match work {
        Some(w) => w.checkpoints(stage)?,
        None => None,
    })
}

/// The contouring's parameters for `cfg`: the box closure only when the output is the
/// per-material solids (STL), the one output that reads it (on a large volume it is
/// millions of polygons the other writers would merge and drop).
fn contour_params(cfg: &ExtractConfig) -> ContourParams {
    ContourParams {
        closure: cfg.writes_solids(),
        ..ContourParams::default()
    }
}

/// The checkpoint units of the contour phase: with the box closure they are another stage
/// (`contour-closure`), so a job resumed with an STL output after one without never takes
/// pieces that lack the closure (it redoes the contouring; the phases before it are
/// reused), and one resumed without it does not carry the closure along.
fn contour_units(
    work: Option<&WorkDir>,
    params: &ContourParams,
) -> Result<Option<UnitStore>, ExtractError> {
    units(
        work,
        if params.closure {
            "contour-closure"
        } else {
            "contour"
        },
    )
}

/// The graph-cut's result, saved as one unit.
#[derive(serde::Serialize, serde::Deserialize)]
struct GraphcutUnit {
    labels: Vec<[u8; 2]>,
    data_blur: Option<DataBlur>,
    graph_edges: u64,
    components: u64,
    max_rounds: u64,
    moves: u64,
    energy_initial: f64,
    energy_final: f64,
    changed_by_graphcut: u64,
    cut_blocks: u64,
    sweeps: u64,
    block_solves: u64,
}

/// What the edge phases found, with the figures a user wants to see.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EdgeReport {
    /// Blur of the field the gradients were taken on (voxels), and where it came from.
    pub sigma_voxels: Option<f64>,
    pub sigma_source: String,
    pub t_high: f64,
    pub t_low: f64,
    /// Maxwell scale of the gradient noise (CT value per physical length).
    pub noise_scale: f64,
    /// The pre-smoothing of the gradients (voxels; `None`: none), and why (`--smooth`, or the
    /// noise share of the smallest contrast that chose it).
    pub smooth: Option<f64>,
    pub smooth_source: String,
    /// The blur the data term reads thin parts with (physical units).
    pub data_blur: Option<DataBlur>,
    pub candidates: u64,
    pub kept: u64,
    pub offset_points: u64,
    /// Edge-points moved onto the least-squares step through their profile.
    pub refined: u64,
    /// Edge-points moved onto the face of the thin part beside them.
    pub thin_placed: u64,
    pub stops_flat: u64,
    pub stops_reversed: u64,
    pub stops_stationary: u64,
    pub stops_capped: u64,
    pub graph_edges: u64,
    pub components: u64,
    pub max_rounds: u64,
    pub moves: u64,
    pub energy_initial: f64,
    pub energy_final: f64,
    /// Offset-points whose label differs from the data term's own choice.
    pub changed_by_graphcut: u64,
    /// Cut blocks, sweeps over them, and block solves of the graph-cut ([`cut`]).
    pub cut_blocks: u64,
    pub sweeps: u64,
    pub block_solves: u64,
}

/// The kept edge-points in global voxel-index order — an order no brick size or thread
/// count can change, so the graph's node numbers and the implicit functions' summation order
/// are fixed — with their offset-points and the labels of those (`[+n side, −n side]`).
pub struct EdgeResult {
    pub grid: BrickGrid,
    pub points: Spill<EdgePoint>,
    /// Per brick of `grid`: the positions in `points` of the points of its core.
    pub by_brick: Vec<Vec<u32>>,
    /// Per point, its two offset-points (`[+n side, −n side]`, see [`PackedOffset::unpack`]).
    pub offsets: Spill<[PackedOffset; 2]>,
    pub labels: Vec<[u8; 2]>,
    /// The points moved onto a thin part's face after the graph-cut, with the shift along
    /// their normal (physical): `points` hold the moved positions, the graph-cut saw them
    /// before.
    pub thin_shifts: Vec<(u32, f32)>,
    pub report: EdgeReport,
}

impl EdgeResult {
    /// Heap bytes held in memory (a mapped array's pages are file-backed, not counted).
    pub fn heap_bytes(&self) -> u64 {
        self.points.heap_bytes()
            + self.offsets.heap_bytes()
            + (self.labels.capacity() * 2) as u64
            + (self.thin_shifts.capacity() * 8) as u64
            + self
                .by_brick
                .iter()
                .map(|v| v.capacity() as u64 * 4 + 24)
                .sum::<u64>()
    }
}

/// Step 1's parameters from the job.
pub fn edge_params(cfg: &ExtractConfig, volume: &dyn Volume) -> EdgeParams {
    let info = volume.info();
    let mut p = EdgeParams::new(info.dims, info.spacing);
    p.smooth = match cfg.smooth {
        Smoothing::Width(s) => Some(s),
        // Auto is resolved by the survey ([`step1`]).
        Smoothing::Auto | Smoothing::Off => None,
    };
    p.subvoxel = cfg.subvoxel;
    p.normals = cfg.normals;
    p
}

/// Phases 1 and 2: edge-points, offset-points, labels.
pub fn edges_and_labels(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
) -> Result<EdgeResult, ExtractError> {
    edges_and_labels_in(cfg, volume, driver, None)
}

/// Step 1 as a job runs it: the kept edge-points in global voxel-index order, by brick,
/// with the figures of [`EdgeReport`] it fills (blur, thresholds, counts).
pub struct Step1 {
    pub grid: BrickGrid,
    pub points: Spill<EdgePoint>,
    /// Per brick of `grid`: the positions in `points` of the points of its core.
    pub by_brick: Vec<Vec<u32>>,
    /// Step 1's parameters as phase 1b ran them.
    pub params: EdgeParams,
    /// Where the global arrays go: `None` in memory, else this folder's scratch files.
    pub spill_dir: Option<std::path::PathBuf>,
    /// Wall seconds of the survey, of the detection and of the hysteresis across bricks.
    pub seconds: [f64; 3],
}

/// The survey reads slabs of [`edges::SURVEY_SLAB`] planes in rounds, each only if the
/// rounds before found fewer than [`SURVEY_MIN_PROFILES`] usable edge profiles for the blur
/// estimate: one slab in this many, away from the volume's ends (index `≡ SURVEY_EVERY/2`:
/// `"survey"`), then the slabs halfway between those (`"survey-more"`, the first of them
/// slab 0), then all the others (`"survey-rest"`); a round with no slab is skipped (and the
/// first that has some is `"survey"`). The median `|g|` (the noise) and
/// the blur are steady on an eighth of a large volume; a small part in slabs the first
/// rounds left out is found by the last. Slabs are chosen by `z` alone, so what is surveyed
/// does not depend on the bricks.
pub const SURVEY_EVERY: u64 = 8;
/// See [`SURVEY_EVERY`].
pub const SURVEY_MIN_PROFILES: usize = 2000;

/// The survey's rounds ([`SURVEY_EVERY`]) over the slabs of `slabs`, those with slabs only,
/// each with its stage name.
fn survey_rounds(slabs: &BrickGrid) -> Vec<(&'static str, Vec<Brick>)> {
    let mut rounds: [Vec<Brick>; 3] = Default::default();
    for b in slabs.bricks() {
        let z = b.coord[2];
        // Away from the volume's ends first: the halves, then the multiples.
        let r = if z % SURVEY_EVERY == SURVEY_EVERY / 2 {
            0
        } else if z.is_multiple_of(SURVEY_EVERY / 2) {
            1
        } else {
            2
        };
        rounds[r].push(b);
    }
    // The first round with slabs is "survey" (a volume of fewer than five slabs has none
    // halfway), the last "survey-rest".
    rounds
        .into_iter()
        .enumerate()
        .filter(|(_, b)| !b.is_empty())
        .enumerate()
        .map(|(k, (r, b))| match (k, r) {
            (0, _) => ("survey", b),
            (_, 2) => ("survey-rest", b),
            _ => ("survey-more", b),
        })
        .collect()
}

/// A brick's detected candidates with their local hysteresis components (computed on the
/// worker while the points are in cache): the checkpoint unit of phase 1b.
#[derive(serde::Serialize, serde::Deserialize)]
struct EdgesUnit {
    edges: BrickEdges,
    local: hysteresis::LocalComponents,
    seam: hysteresis::Seam,
}

/// A brick's candidates waiting for the global hysteresis: in memory, or unit `.1` of a
/// store of [`EdgesUnit`]s.
enum HeldEdges {
    Memory(BrickEdges),
    Disk(UnitStore, u64),
    Taken,
}

impl HeldEdges {
    /// The candidates, from memory or read back; each is taken once.
    fn take(&mut self) -> Result<BrickEdges, ExtractError> {
        match std::mem::replace(self, HeldEdges::Taken) {
            HeldEdges::Memory(t) => Ok(t),
            HeldEdges::Disk(store, i) => store
                .load_required::<EdgesUnit>(i)
                .map(|u| u.edges)
                .map_err(|e| ExtractError::Halt(Halt::Checkpoint(e))),
            HeldEdges::Taken => unreachable!("held candidates are taken once"),
        }
    }
}

/// The survey's bricks: slabs of [`edges::SURVEY_SLAB`] planes, the job's brick wide.
fn survey_slabs(cfg: &ExtractConfig, dims: [u64; 3], params: &EdgeParams) -> BrickGrid {
    let shape = [
        cfg.run.brick[0],
        cfg.run.brick[1],
        edges::SURVEY_SLAB as u64,
    ];
    BrickGrid::new(dims, shape, edges::halo(params))
}

/// The pre-smoothing and why: given, or chosen from the noise of the unsmoothed gradients
/// on the survey's first slabs (cheap, and the same slabs whatever the bricks;
/// [`edges::smooth::auto_width`]).
fn choose_smoothing(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    params: &EdgeParams,
) -> Result<(Option<f64>, String), ExtractError> {
    match cfg.smooth {
        Smoothing::Width(s) => return Ok((Some(s), "--smooth".to_string())),
        Smoothing::Off => return Ok((None, "--smooth 0".to_string())),
        Smoothing::Auto => {}
    }
    let raw = EdgeParams {
        smooth: None,
        ..params.clone()
    };
    let slabs = survey_slabs(cfg, volume.info().dims, &raw);
    let first = survey_rounds(&slabs)
        .into_iter()
        .next()
        .map(|(_, b)| b)
        .unwrap_or_default();
    let mut hist = GradientHistogram::default();
    driver.map_some_bricks_saved(
        "noise",
        SampleForm::Native,
        volume,
        &first,
        None,
        |b: &BrickData, scratch: &mut EdgeScratch| {
            edges::survey(b.samples(), &b.brick.sample, &b.brick.core, &raw, scratch)
                .map(|s| s.histogram)
                .map_err(ExtractError::from)
        },
        |_, h| {
            hist.merge(&h);
            Ok(())
        },
    )?;
    let noise = edges::sigma::noise_scale(&hist) * std::f64::consts::SQRT_2 * params.d();
    let contrast = min_contrast(&cfg.materials);
    let why = format!(
        "auto: noise {:.1} % of the smallest contrast",
        100.0 * noise / contrast
    );
    Ok((edges::smooth::auto_width(noise, contrast), why))
}

/// METHOD.md Step 1 over the bricks: the survey, the blur and the thresholds, the
/// detection with in-brick pruning, the hysteresis across bricks. Finished units go to
/// (and come from) `work`'s checkpoints.
pub fn step1(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    work: Option<&WorkDir>,
    report: &mut EdgeReport,
) -> Result<Step1, ExtractError> {
    let info = volume.info().clone();
    let values: Vec<f64> = cfg.materials.iter().map(|m| m.value).collect();
    let mut params = edge_params(cfg, volume);
    let (_, blur_floor) = edges::estimation_floors(&values, info.spacing)?;
    params.blur_floor = blur_floor as f32;
    let mut seconds = [0.0; 3];
    let clock = std::time::Instant::now();

    let (smooth, source) = choose_smoothing(cfg, volume, driver, &params)?;
    params.smooth = smooth;
    report.smooth = smooth;
    report.smooth_source = source;

    // Phase 1a, the survey: blur profiles and the |g| histogram, before any threshold is
    // known. Its bricks are one slab of SURVEY_SLAB planes high, read in the rounds of
    // SURVEY_EVERY while they find too few profiles.
    let grid = BrickGrid::new(info.dims, cfg.run.brick, edges::halo(&params));
    let slabs = survey_slabs(cfg, info.dims, &params);
    let mut samples: Vec<BlurProfile> = Vec::new();
    let mut gradients = GradientHistogram::default();
    // The profiles are inverted on the driver's pool, a share of them (`estimate_blur_from`).
    let estimate = |samples: &[BlurProfile]| {
        driver
            .pool()
            .install(|| edges::estimate_blur_from(samples, &values, info.spacing))
    };
    let needs_blur = cfg.psf.is_none() && !cfg.paper_thresholds;
    // The estimate from the profiles surveyed so far, once made.
    let mut blur = None;
    for (k, (stage, bricks)) in survey_rounds(&slabs).into_iter().enumerate() {
        if k > 0 {
            if !needs_blur {
                break;
            }
            let est = estimate(&samples)?;
            if est.0.is_some_and(|e| e.used >= SURVEY_MIN_PROFILES) {
                blur = Some(est);
                break;
            }
        }
        driver.map_some_bricks_saved(
            stage,
            SampleForm::Native,
            volume,
            &bricks,
            units(work, stage)?.as_ref(),
            |b: &BrickData, scratch: &mut EdgeScratch| {
                edges::survey(
                    b.samples(),
                    &b.brick.sample,
                    &b.brick.core,
                    &params,
                    scratch,
                )
                .map_err(ExtractError::from)
            },
            |_, s| {
                samples.extend(s.blur);
                gradients.merge(&s.histogram);
                Ok(())
            },
        )?;
    }

    // Global: the blur and the thresholds that follow it.
    let rule = if cfg.paper_thresholds {
        report.sigma_source = "paper".into();
        Thresholds::Paper
    } else if let Some(psf) = cfg.psf {
        report.sigma_source = "--psf".into();
        Thresholds::Blur {
            sigma: edges::field_sigma(psf, smooth),
        }
    } else {
        let (est, inverted) = match blur {
            Some(b) => b,
            None => estimate(&samples)?,
        };
        match est {
            Some(est) => {
                report.sigma_source = format!(
                    "estimated from {} edge profiles ({inverted} of {} inverted)",
                    est.used,
                    samples.len()
                );
                Thresholds::Blur { sigma: est.sigma }
            }
            None => {
                report.sigma_source = "no edge profiles: the paper's thresholds".into();
                Thresholds::Paper
            }
        }
    };
    drop(samples);
    let (t_high, t_low) = match rule {
        Thresholds::Paper => edges::thresholds(&values, info.spacing, rule)?,
        Thresholds::Blur { sigma } => {
            report.sigma_voxels = Some(sigma);
            let d = edges::data_thresholds(&values, info.spacing, sigma, &gradients)?;
            report.noise_scale = d.noise_scale;
            (d.high, d.low)
        }
    };
    report.t_high = t_high;
    report.t_low = t_low;
    drop(gradients);
    seconds[0] = clock.elapsed().as_secs_f64();

    // Phase 1b: the edge-points above T_low, weak components that cannot reach a strong edge
    // dropped inside each brick already, and each brick's local hysteresis components.
    // The candidates wait for the global hysteresis in memory while they fit an eighth of
    // the memory limit, and in the work folder beyond it (in the job's own checkpoint where
    // there is one); only their components and seams stay in memory.
    params.blur_every = 0;
    params.prune = Some(Prune { t_low, t_high });
    let edge_units = units(work, "edges")?;
    let share = cfg.run.memory_limit / 8;
    let mut held: Vec<HeldEdges> = Vec::with_capacity(grid.len() as usize);
    let (mut locals, mut seams) = (Vec::new(), Vec::new());
    let mut in_memory = 0u64;
    let mut spill: Option<UnitStore> = None;
    driver.map_bricks_saved(
        "edges",
        SampleForm::Native,
        volume,
        &grid,
        edge_units.as_ref(),
        |b: &BrickData, scratch: &mut EdgeScratch| {
            let (edges, local, seam) = edges::detect_labelled(
                b.samples(),
                &b.brick.sample,
                &b.brick.core,
                &params,
                t_low as f32,
                scratch,
            )?;
            Ok::<_, ExtractError>(EdgesUnit { edges, local, seam })
        },
        |brick, u| {
            report.candidates += u.edges.points.len() as u64;
            let bytes = (u.edges.points.len() * std::mem::size_of::<EdgePoint>()) as u64;
            let h = match work {
                Some(w) if in_memory + bytes > share => {
                    // The job's checkpoint holds the unit already; else it is spilled.
                    let store = match (&edge_units, &spill) {
                        (Some(s), _) => s.clone(),
                        (None, Some(s)) => s.clone(),
                        (None, None) => spill.insert(w.spill("candidates")?).clone(),
                    };
                    if edge_units.is_none() {
                        store.save(brick.index, &u).map_err(Halt::from)?;
                    }
                    HeldEdges::Disk(store, brick.index)
                }
                _ => {
                    in_memory += bytes;
                    HeldEdges::Memory(u.edges)
                }
            };
            locals.push(u.local);
            seams.push(u.seam);
            held.push(h);
            Ok(())
        },
    )?;
    seconds[1] = clock.elapsed().as_secs_f64() - seconds[0];

    // Global: hysteresis across bricks, on the driver's pool.
    let resolved = driver
        .pool()
        .install(|| hysteresis::resolve(&grid, &seams))?;
    drop(seams);
    let kept: Vec<Vec<bool>> = driver.pool().install(|| {
        locals
            .par_iter()
            .zip(&resolved)
            .map(|(l, r)| l.kept_points(r))
            .collect()
    });
    drop((locals, resolved));
    report.kept = kept.iter().flatten().filter(|&&k| k).count() as u64;
    // The points and offset-points are global arrays of fixed-size records: in memory when
    // they fit an eighth of the memory limit, else in mapped scratch files of the work
    // folder (file-backed pages the kernel can write back and drop).
    let spill_dir = match work {
        Some(w) if report.kept * SPILL_BYTES_PER_POINT > share => Some(w.scratch()),
        _ => None,
    };
    if spill_dir.is_some() {
        driver.progress().message(&format!(
            "the {} edge-points and their offset-points ({:.1} GiB) go to scratch files of the work folder",
            report.kept,
            (report.kept * SPILL_BYTES_PER_POINT) as f64 / (1u64 << 30) as f64
        ));
    }
    // Sorted by global voxel index one slab of bricks at a time, the slabs in parallel:
    // every point of a slab comes after every point of the slabs below it, so each slab
    // fills its own range of the array.
    let mut points: Spill<EdgePoint> =
        Spill::new(spill_dir.as_deref(), "points", report.kept as usize)
            .map_err(|e| spill_error(&spill_dir, e))?;
    let per_slab = (grid.counts[0] * grid.counts[1]) as usize;
    // Each slab also lists, per brick, the positions of its points in the array.
    let mut ranges: Vec<(usize, &mut [EdgePoint])> = Vec::with_capacity(grid.counts[2] as usize);
    let mut rest: &mut [EdgePoint] = &mut points;
    let mut start = 0usize;
    for slab_kept in kept.chunks(per_slab) {
        let n = slab_kept.iter().flatten().filter(|&&k| k).count();
        let (here, after) = rest.split_at_mut(n);
        ranges.push((start, here));
        rest = after;
        start += n;
    }
    let lists: Vec<Vec<Vec<u32>>> = driver.pool().install(|| {
        held.par_chunks_mut(per_slab)
            .zip(kept.par_chunks(per_slab))
            .zip(ranges.into_par_iter())
            .with_max_len(1)
            .enumerate()
            .map(|(bz, ((slab_bricks, slab_kept), (start, out)))| {
                let mut kept_of: Vec<Vec<EdgePoint>> = Vec::with_capacity(slab_bricks.len());
                for (h, k) in slab_bricks.iter_mut().zip(slab_kept) {
                    let b = h.take()?;
                    kept_of.push(
                        b.points
                            .iter()
                            .zip(k)
                            .filter_map(|(p, &keep)| keep.then_some(*p))
                            .collect(),
                    );
                }
                Ok::<_, ExtractError>(merge_slab(&grid, bz as u64, &kept_of, start, out))
            })
            .collect::<Result<_, _>>()
    })?;
    drop((held, kept));
    let by_brick: Vec<Vec<u32>> = lists.into_iter().flatten().collect();
    seconds[2] = clock.elapsed().as_secs_f64() - seconds[0] - seconds[1];
    Ok(Step1 {
        grid,
        points,
        by_brick,
        params,
        spill_dir,
        seconds,
    })
}

/// The kept points of slab `bz` of the bricks (`kept_of[b]`, each sorted, brick `b` of the
/// slab in grid order) written to `out` in global voxel-index order — row by row (`z`,
/// then `y`), the bricks' runs of that row in `x` order: a merge without comparisons. Also,
/// per brick, the positions (counted from `start`) of its points.
fn merge_slab(
    grid: &BrickGrid,
    bz: u64,
    kept_of: &[Vec<EdgePoint>],
    start: usize,
    out: &mut [EdgePoint],
) -> Vec<Vec<u32>> {
    let dims = grid.volume.shape();
    let mut by: Vec<Vec<u32>> = kept_of
        .iter()
        .map(|k| Vec::with_capacity(k.len()))
        .collect();
    let mut at = vec![0usize; kept_of.len()];
    let mut n = 0usize;
    let cx = grid.counts[0] as usize;
    let core = grid.brick(bz * grid.counts[0] * grid.counts[1]).core;
    for z in core.min[2]..core.max[2] {
        for byi in 0..grid.counts[1] as usize {
            let row_core = grid
                .brick((byi * cx) as u64 + bz * grid.counts[0] * grid.counts[1])
                .core;
            for y in row_core.min[1]..row_core.max[1] {
                let row_end = global_index(dims, [0, y, z]) + dims[0];
                for bxi in 0..cx {
                    let b = bxi + cx * byi;
                    let pts = &kept_of[b];
                    let c = &mut at[b];
                    while *c < pts.len() && pts[*c].index < row_end {
                        out[n] = pts[*c];
                        by[b].push((start + n) as u32);
                        n += 1;
                        *c += 1;
                    }
                }
            }
        }
    }
    debug_assert_eq!(n, out.len());
    debug_assert!(out.windows(2).all(|w| w[0].index < w[1].index));
    by
}

fn spill_error(dir: &Option<std::path::PathBuf>, e: std::io::Error) -> ExtractError {
    ExtractError::Spill(format!(
        "cannot make a scratch array in {}: {e}",
        dir.as_deref()
            .unwrap_or(std::path::Path::new("."))
            .display()
    ))
}

/// [`edges_and_labels`] in a job's work folder: finished units are saved there, and those
/// an earlier run saved are taken instead of being redone.
pub fn edges_and_labels_in(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    work: Option<&WorkDir>,
) -> Result<EdgeResult, ExtractError> {
    let info = volume.info().clone();
    let mut report = EdgeReport::default();
    let Step1 {
        grid,
        mut points,
        by_brick,
        params,
        spill_dir,
        ..
    } = step1(cfg, volume, driver, work, &mut report)?;
    let d = params.d();
    let t_low = report.t_low;
    let spill_err = |e: std::io::Error| spill_error(&spill_dir, e);

    // Phase 2: offset-points, read from the unsmoothed data, whose blur is the field's
    // less the pre-smoothing.
    let raw_sigma = raw_blur(&report, d);
    let oparams = OffsetParams {
        spacing: info.spacing,
        max_steps: cfg.max_steps,
        t_low,
        sigma: raw_sigma,
        noise: report.noise_scale * std::f64::consts::SQRT_2 * d,
        material_values: cfg.materials.iter().map(|m| m.value).collect(),
        material_tols: cfg.materials.iter().map(|m| m.tol).collect(),
    };
    let ogrid = BrickGrid::new(info.dims, cfg.run.brick, oparams.halo());
    let mut offs: Spill<[PackedOffset; 2]> =
        Spill::new(spill_dir.as_deref(), "offsets", points.len()).map_err(spill_err)?;
    // The blur votes of the thin-part score (sorted before use, so their order is free).
    let mut votes: Vec<f64> = Vec::new();
    let mut shifts = vec![0f32; points.len()];
    let mut centres = vec![[f32::NAN; 2]; points.len()];
    let mut shapes = vec![[crate::stage::thin::Shape::Plate; 2]; points.len()];
    driver.map_bricks_saved(
        "offsets",
        SampleForm::F32,
        volume,
        &ogrid,
        units(work, "offsets")?.as_ref(),
        |b: &BrickData, _: &mut ()| {
            let inputs: Vec<EdgeInput> = by_brick[b.brick.index as usize]
                .iter()
                .map(|&k| {
                    let e = &points[k as usize];
                    EdgeInput {
                        pos: e.p,
                        normal: e.n.map(f64::from),
                        gmag: e.g,
                    }
                })
                .collect();
            Ok::<_, ExtractError>(offsets::offsets(
                &b.values,
                &b.brick.sample,
                &inputs,
                &oparams,
            ))
        },
        |brick, o: offsets::Offsets| {
            if raw_sigma.is_some() && cfg.psf.is_none() {
                energy::votes(&o.pairs, &cfg.materials, &mut votes);
            }
            let ks = &by_brick[brick.index as usize];
            for ((((&k, q), &s), &c), &sh) in ks
                .iter()
                .zip(&o.pairs)
                .zip(&o.shifts)
                .zip(&o.centres)
                .zip(&o.shapes)
            {
                shifts[k as usize] = s;
                centres[k as usize] = c;
                shapes[k as usize] = sh;
                offs[k as usize] = q.map(|p| PackedOffset::pack(&p));
                for p in q {
                    match p.stop {
                        Stop::Flat => report.stops_flat += 1,
                        Stop::Reversed => report.stops_reversed += 1,
                        Stop::Stationary => report.stops_stationary += 1,
                        Stop::Capped => report.stops_capped += 1,
                    }
                }
            }
            Ok(())
        },
    )?;
    report.offset_points = 2 * report.kept;
    // Step edges onto their fitted steps (after every brick has read the points).
    for (k, &s) in shifts.iter().enumerate() {
        if s != 0.0 {
            let e = &mut points[k];
            let n = e.n;
            for ((p, n), sp) in e.p.iter_mut().zip(n).zip(info.spacing) {
                *p += s as f64 * n as f64 / sp;
            }
            report.refined += 1;
        }
    }
    drop(shifts);

    // Global: the energy and α-expansion over the cut blocks — one unit of work.
    let store = units(work, "graphcut")?;
    let saved = match store.as_ref().and_then(|s| s.load::<GraphcutUnit>(0)) {
        Some(Ok(u)) if u.labels.len() == points.len() => {
            driver
                .progress()
                .message("graphcut: 1 of 1 graphs taken from checkpoints");
            Some(u)
        }
        Some(r) => {
            let why = match r {
                Err(e) => e.to_string(),
                Ok(u) => format!(
                    "graphcut unit: {} labelled points, {} kept now",
                    u.labels.len(),
                    points.len()
                ),
            };
            driver
                .progress()
                .message(&format!("checkpoint {why}; redoing that unit"));
            None
        }
        None => None,
    };
    let unit = match saved {
        Some(u) => u,
        None => {
            if crate::pipeline::interrupted() {
                return Err(Halt::Interrupted.into());
            }
            let u = graphcut(cfg, &info, driver, &points, &offs, votes, raw_sigma)?;
            if let Some(s) = &store {
                s.save(0, &u).map_err(Halt::from)?;
            }
            u
        }
    };
    report.data_blur = unit.data_blur;
    report.graph_edges = unit.graph_edges;
    report.components = unit.components;
    report.max_rounds = unit.max_rounds;
    report.moves = unit.moves;
    report.energy_initial = unit.energy_initial;
    report.energy_final = unit.energy_final;
    report.changed_by_graphcut = unit.changed_by_graphcut;
    report.cut_blocks = unit.cut_blocks;
    report.sweeps = unit.sweeps;
    report.block_solves = unit.block_solves;
    let labels = unit.labels;
    // Edges beside thin parts onto the parts' faces, now that their materials are known.
    let mut thin_shifts = Vec::new();
    for (k, c) in centres.iter().enumerate() {
        let l = labels[k];
        if l[0] == l[1] {
            continue;
        }
        let pair = offs[k].map(|q| q.unpack());
        let values = l.map(|m| cfg.materials[m as usize].value);
        if let Some(s) =
            offsets::thin_face_shift(&pair, *c, shapes[k], values, d, raw_sigma).map(|s| s as f32)
        {
            let e = &mut points[k];
            let n = e.n;
            for ((p, n), sp) in e.p.iter_mut().zip(n).zip(info.spacing) {
                *p += s as f64 * n as f64 / sp;
            }
            thin_shifts.push((k as u32, s));
        }
    }
    report.thin_placed = thin_shifts.len() as u64;
    drop(centres);
    drop(shapes);
    Ok(EdgeResult {
        grid,
        points,
        by_brick,
        offsets: offs,
        labels,
        thin_shifts,
        report,
    })
}

/// METHOD.md Step 2's energy and its minimisation by α-expansion over the cut blocks
/// ([`cut`]); the labels of the offset-points `[+n side, −n side]`.
fn graphcut(
    cfg: &ExtractConfig,
    info: &VolumeInfo,
    driver: &Driver,
    points: &[EdgePoint],
    offs: &[[PackedOffset; 2]],
    votes: Vec<f64>,
    raw_sigma: Option<f64>,
) -> Result<GraphcutUnit, ExtractError> {
    let d = EdgeParams::new(info.dims, info.spacing).d();
    let k = cfg.materials.len();
    let eparams = EnergyParams {
        data_term: cfg.data_term,
        t_g: min_contrast(&cfg.materials) / (2.0 * d),
        lambda: cfg.lambda,
        blur: raw_sigma.map(|s| match cfg.psf {
            Some(_) => DataBlur::given(s),
            None => energy::data_blur_of_votes(votes, s),
        }),
        spacing: info.spacing,
    };
    let data_blur = eparams.blur;
    let input = cut::CutInput {
        dims: info.dims,
        spacing: info.spacing,
        points,
        offsets: offs,
        materials: &cfg.materials,
        energy: eparams,
        along_surface: cfg.data_term == DataTerm::Robust,
    };
    let pool = driver.pool();
    // The start: every offset-point's own choice by the data term.
    let initial: Vec<[u8; 2]> = pool.install(|| {
        offs.par_chunks(1 << 16)
            .flat_map_iter(|c| {
                let mut costs = Vec::with_capacity(k);
                c.iter()
                    .map(|q| cut::argmin_labels(q, &input, &mut costs))
                    .collect::<Vec<_>>()
            })
            .collect()
    });
    let blocks = cut::blocks(info.dims);
    let rows = cut::RowIndex::new(points, info.dims);
    let all: Vec<crate::grid::Brick> = blocks.bricks().collect();
    let mut labels = initial.clone();
    let mut dirty = vec![true; all.len()];
    let mut block_components = vec![0u64; all.len()];
    let (mut sweeps, mut block_solves, mut moves, mut max_rounds) = (0u64, 0u64, 0u64, 0u64);
    let mut stage = Some(
        driver
            .progress()
            .stage("graphcut", all.len() as u64, "blocks"),
    );
    while dirty.iter().any(|&x| x) && (sweeps as usize) < cut::MAX_SWEEPS {
        sweeps += 1;
        for colour in 0..8 {
            if crate::pipeline::interrupted() {
                return Err(Halt::Interrupted.into());
            }
            let todo: Vec<usize> = (0..all.len())
                .filter(|&b| dirty[b] && cut::colour(&all[b]) == colour)
                .collect();
            let solved: Vec<(cut::BlockGraph, cut::BlockSolution)> = pool.install(|| {
                todo.par_iter()
                    .with_max_len(1)
                    .map(|&b| {
                        let g = cut::block_graph(&input, &rows, &all[b]);
                        let s = cut::solve_block(&g, k, &labels)?;
                        if let Some(st) = &stage {
                            st.inc(1);
                        }
                        Ok((g, s))
                    })
                    .collect::<Result<_, crate::maxflow::MaxflowError>>()
            })?;
            for (&b, (g, s)) in todo.iter().zip(solved) {
                dirty[b] = false;
                block_solves += 1;
                moves += s.moves;
                max_rounds = max_rounds.max(s.rounds);
                block_components[b] = s.components;
                if s.changed {
                    // Only the blocks whose ring holds a changed point see a change.
                    for (&p, l) in g.own.iter().zip(&s.labels) {
                        if labels[p as usize] != *l {
                            labels[p as usize] = *l;
                            let v = global_coord(info.dims, points[p as usize].index);
                            for n in cut::blocks_touching(&blocks, v) {
                                if n != b as u64 {
                                    dirty[n as usize] = true;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    // The energy before and after, each edge counted by one block.
    let sums: Vec<(f64, f64, u64)> = pool.install(|| {
        all.par_iter()
            .with_max_len(1)
            .map(|b| {
                let g = cut::block_graph(&input, &rows, b);
                let (e0, n) = cut::block_energy(&g, k, &initial);
                let (e1, _) = cut::block_energy(&g, k, &labels);
                (e0, e1, n)
            })
            .collect()
    });
    if let Some(st) = stage.take() {
        st.finish();
    }
    let changed_by_graphcut = initial
        .iter()
        .zip(&labels)
        .map(|(a, b)| (a[0] != b[0]) as u64 + (a[1] != b[1]) as u64)
        .sum();
    Ok(GraphcutUnit {
        labels,
        data_blur,
        graph_edges: sums.iter().map(|s| s.2).sum(),
        components: block_components.iter().sum(),
        max_rounds,
        moves,
        energy_initial: sums.iter().map(|s| s.0).sum(),
        energy_final: sums.iter().map(|s| s.1).sum(),
        changed_by_graphcut,
        cut_blocks: all.len() as u64,
        sweeps,
        block_solves,
    })
}

/// What the meshing phases did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MeshReport {
    /// Grid points where no `f_j` was defined, labelled by their region.
    pub region_points: u64,
    pub regions: u64,
    /// The component floor ([`crate::stage::topology`]).
    pub floor: FloorReport,
    pub vertices: u64,
    pub faces: u64,
    pub midpoint_fallbacks: u64,
    pub inconsistent_crossings: u64,
    pub clamped_vertices: u64,
    pub face_vertices: u64,
    /// Mesh pieces that went to the work folder to keep within the memory limit.
    pub spilled_pieces: u64,
}

/// A finished mesh and, if asked, the label volume was written.
pub struct MeshResult {
    pub mesh: Mesh,
    pub report: MeshReport,
}

/// The data's own blur (physical): the field's `sigma_voxels` less the pre-smoothing.
fn raw_blur(report: &EdgeReport, d: f64) -> Option<f64> {
    report.sigma_voxels.map(|s| {
        (s * s - report.smooth.unwrap_or(0.0).powi(2))
            .max(0.01)
            .sqrt()
            * d
    })
}

/// The oriented point sets `P_j` near `region` (METHOD.md Step 3): `(p, +n)` joins
/// `P_{l+}` and `(p, −n)` joins `P_{l−}` where the two sides' labels differ.
fn oriented_points(res: &EdgeResult, region: &Extent) -> Vec<OrientedPoint> {
    let g = &res.grid;
    let vol = g.volume;
    let r = region.intersect(&vol);
    let mut out = Vec::new();
    if r.is_empty() {
        return out;
    }
    let lo: [u64; 3] = std::array::from_fn(|a| r.min[a] as u64 / g.core_shape[a]);
    let hi: [u64; 3] = std::array::from_fn(|a| (r.max[a] - 1) as u64 / g.core_shape[a]);
    for bz in lo[2]..=hi[2] {
        for by in lo[1]..=hi[1] {
            for bx in lo[0]..=hi[0] {
                let bi = (bx + g.counts[0] * (by + g.counts[1] * bz)) as usize;
                let ks = &res.by_brick[bi];
                debug_assert!(ks.windows(2).all(|w| w[0] < w[1]));
                // Both lists ascend: the thin shifts are walked beside the brick's points.
                let shifts = &res.thin_shifts;
                let mut t = shifts.partition_point(|s| ks.first().is_some_and(|&k| s.0 < k));
                for &k in ks {
                    let (e, l) = (&res.points[k as usize], res.labels[k as usize]);
                    if l[0] == l[1] || !region.contains(global_coord(vol.shape(), e.index)) {
                        continue;
                    }
                    let id = 2 * k as u64;
                    let n = e.n.map(f64::from);
                    while t < shifts.len() && shifts[t].0 < k {
                        t += 1;
                    }
                    let slab = shifts.get(t).is_some_and(|s| s.0 == k);
                    out.push(OrientedPoint {
                        id,
                        pos: e.p,
                        normal: n,
                        material: l[0],
                        slab,
                    });
                    out.push(OrientedPoint {
                        id: id + 1,
                        pos: e.p,
                        normal: n.map(|c| -c),
                        material: l[1],
                        slab,
                    });
                }
            }
        }
    }
    out
}

/// Phases 3 and 4 for the edge method: implicit functions, labels for every grid point,
/// closed multi-material dual contouring, and the label volume if asked.
pub fn mesh_edges(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    res: &EdgeResult,
    labels_out: Option<&mut NrrdBrickWriter>,
) -> Result<MeshResult, ExtractError> {
    let mut mesh = Mesh::default();
    let report = mesh_edges_in(cfg, volume, driver, res, labels_out, None, &mut mesh)?;
    Ok(MeshResult { mesh, report })
}

/// [`mesh_edges`] in a job's work folder (see [`edges_and_labels_in`]), the mesh streamed
/// into `out`; pieces beyond a quarter of the memory limit spill to the work folder.
pub fn mesh_edges_in(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    res: &EdgeResult,
    labels_out: Option<&mut NrrdBrickWriter>,
    work: Option<&WorkDir>,
    out: &mut dyn MeshOut,
) -> Result<MeshReport, ExtractError> {
    let info = volume.info().clone();
    let dims = info.dims;
    let n = cfg.materials.len();
    let values: Vec<f64> = cfg.materials.iter().map(|m| m.value).collect();
    // The labels from the plain partition of unity; the crossings from a smoother one, whose
    // thin parts' faces are slabbed (implicit.rs, "Crossings").
    let iparams = ImplicitParams {
        spacing: info.spacing,
        n_materials: n,
        slab: 0.0,
        smoothing: implicit::SMOOTHING,
        blur: 0.0,
    };
    // With --curvature-correction, the data's own blur (the field's less the pre-smoothing).
    let d = iparams.d();
    let blur = raw_blur(&res.report, d)
        .filter(|_| cfg.curvature_correction)
        .unwrap_or(0.0);
    let cross_params = ImplicitParams {
        slab: implicit::SLAB,
        smoothing: implicit::CROSSING_SMOOTHING,
        blur,
        ..iparams.clone()
    };
    let reach = iparams.reach();
    let mut report = MeshReport::default();

    // The sites' curvatures, fitted once for phases 3 and 4, brick by brick (each a pure
    // function of a point's neighbours; a resume fits them again): per point, its shape
    // operator and mean curvature. In memory while they fit an eighth of the memory limit,
    // else in a scratch file of the work folder.
    let bytes = res.points.len() as u64 * std::mem::size_of::<implicit::Curvature>() as u64;
    let cdir = match work {
        Some(w) if bytes > cfg.run.memory_limit / 8 => Some(w.scratch()),
        _ => None,
    };
    let mut curv: Spill<implicit::Curvature> =
        Spill::new(cdir.as_deref(), "curvatures", res.points.len())
            .map_err(|e| spill_error(&cdir, e))?;
    let chalo = implicit::curvature_halo(&iparams);
    let cgrid = BrickGrid::new(dims, cfg.run.brick, [0; 3]);
    driver.run_ordered_saved(
        "curvature",
        "bricks",
        cgrid.bricks(),
        |b: &Brick| b.index,
        None,
        Ok::<_, ExtractError>,
        |b: Brick, _: &mut ()| {
            let pts = oriented_points(res, &b.core.pad_by(chalo));
            Ok(implicit::curvatures(pts, &iparams, &b.core))
        },
        |_, list: Vec<(u64, implicit::Curvature)>| {
            for (id, c) in list {
                curv[(id / 2) as usize] = c;
            }
            Ok(())
        },
    )?;
    let known = |id: u64| Some(curv[(id / 2) as usize]);
    let known: implicit::Known = Some(&known);

    // Phase 3: labels on each core, kept as runs with the regions where none is defined.
    // The point floor reads the values around each core (the halo); every later use of the
    // grid is of its cores.
    let halo = if cfg.value_floor {
        topology::POINT_REACH
    } else {
        0
    };
    let grid = BrickGrid::new(dims, cfg.run.brick, [halo; 3]);
    let mut regions: Vec<RegionBrick> = Vec::with_capacity(grid.len() as usize);
    let mut trimmed = 0;
    driver.map_bricks_saved(
        "regions",
        SampleForm::F32,
        volume,
        &grid,
        units(work, "regions")?.as_ref(),
        |b: &BrickData, _: &mut ()| {
            let core = b.brick.core;
            let f = implicit::evaluate_known(
                oriented_points(res, &core.pad_by(reach)),
                &core,
                &iparams,
                known,
            );
            let mut labels = f.labels();
            let sample = b.brick.sample;
            let trimmed = if cfg.value_floor {
                topology::point_floor(&mut labels, &core, &b.values, &sample, &values)
            } else {
                0
            };
            let core_values = sample.crop(&b.values, &core);
            let r = regions::local_regions(&core, &labels, &core_values, &values);
            Ok::<_, ExtractError>((r, trimmed))
        },
        |_, (r, t)| {
            report.region_points += r.value_count.iter().sum::<u64>();
            trimmed += t;
            regions.push(r);
            Ok(())
        },
    )?;
    let resolved = regions::resolve(&grid, &regions, &values);
    report.regions = resolved.iter().map(|r| r.len() as u64).sum();
    // Global: every component of the labels supported by the values (ISO50's topology as
    // the floor).
    let run_labels = regions::run_labels(&regions, &resolved);
    drop(resolved);
    let run_labels = if cfg.value_floor {
        let (l, floor) = topology::floor(&grid, &regions, &run_labels, &values);
        report.floor = topology::FloorReport { trimmed, ..floor };
        l
    } else {
        run_labels
    };

    // Phase 4: contour every brick, with phase 3's labels (undefined points taking their
    // region's) and f_j evaluated only where the contouring asks. The mesh pieces held in
    // memory get what the limit's quarter leaves beside the global structures held now:
    // phase 3's labels and the edge-points' labels and brick lists.
    let held = regions.iter().map(RegionBrick::heap_bytes).sum::<u64>() + res.heap_bytes();
    let budget = piece_budget(cfg).saturating_sub(held);
    let cparams = contour_params(cfg);
    let mut sink = MeshSink::new(labels_out, &grid, budget, work);
    driver.run_ordered_saved(
        "contour",
        "bricks",
        grid.bricks(),
        |b: &Brick| b.index,
        contour_units(work, &cparams)?.as_ref(),
        Ok::<_, ExtractError>,
        |b: Brick, scratch: &mut ContourScratch| {
            let core = b.core;
            let lext = contour::label_extent(&core).intersect(&grid.volume);
            let labels = regions::final_labels(&grid, &regions, &run_labels, &lext);
            let core_final = lext.crop(&labels, &core);
            let fext = contour::field_extent(&core, dims);
            let field = implicit::CrossingField::new_known(
                oriented_points(res, &fext.pad_by(reach)),
                &fext,
                &cross_params,
                &iparams,
                known,
            );
            let out = contour::contour_brick(
                &core,
                dims,
                &LabelBrick {
                    extent: lext,
                    labels,
                },
                &field,
                &cparams,
                scratch,
            )?;
            Ok((core_final, out))
        },
        |seq, (core_final, piece)| sink.take(seq, &grid.brick(seq).core, &core_final, piece),
    )?;
    drop(regions);
    sink.finish(&info, report, out, driver.progress())
}

/// The bytes of mesh pieces held in memory: a quarter of the memory limit.
fn piece_budget(cfg: &ExtractConfig) -> u64 {
    cfg.run.memory_limit / 4
}

/// Mesh pieces by brick, held in memory while they fit `budget` bytes and spilled to the
/// work folder beyond it (issue 6), then welded slab by slab into the output
/// ([`crate::mesh::merge_slabs`]): the mesh never has to be in memory whole.
pub struct PieceStore<'a> {
    /// Bricks per slab (one layer of bricks in z).
    per_slab: u64,
    slabs: Vec<Vec<Slot>>,
    budget: u64,
    in_memory: u64,
    work: Option<&'a WorkDir>,
    spill: Option<UnitStore>,
    totals: Totals,
    /// Pieces written to the work folder.
    pub spilled: u64,
}

enum Slot {
    Memory(MeshPiece),
    /// Spilled: unit `.1` of the store.
    Disk(UnitStore, u64),
}

fn piece_bytes(p: &MeshPiece) -> u64 {
    ((p.vertices.len() + p.closure_vertices.len()) * std::mem::size_of::<(u64, [f64; 3])>()
        + (p.quads.len() + p.closure_quads.len()) * std::mem::size_of::<Quad>()) as u64
}

impl<'a> PieceStore<'a> {
    pub fn new(grid: &BrickGrid, budget: u64, work: Option<&'a WorkDir>) -> PieceStore<'a> {
        PieceStore {
            per_slab: grid.counts[0] * grid.counts[1],
            slabs: (0..grid.counts[2]).map(|_| Vec::new()).collect(),
            budget,
            in_memory: 0,
            work,
            spill: None,
            totals: Totals::default(),
            spilled: 0,
        }
    }

    /// Takes the piece of brick `index`; pieces come in brick order.
    pub fn push(&mut self, index: u64, piece: MeshPiece) -> Result<(), ExtractError> {
        self.totals += Totals::of(&piece);
        let bytes = piece_bytes(&piece);
        let slot = match self.work {
            Some(w) if self.in_memory + bytes > self.budget => {
                let store = match &self.spill {
                    Some(s) => s.clone(),
                    None => self.spill.insert(w.spill("pieces")?).clone(),
                };
                store.save(index, &piece).map_err(Halt::from)?;
                self.spilled += 1;
                Slot::Disk(store, index)
            }
            _ => {
                self.in_memory += bytes;
                Slot::Memory(piece)
            }
        };
        self.slabs[(index / self.per_slab) as usize].push(slot);
        Ok(())
    }

    /// Welds everything into `out`, reporting slabs done (two passes) to `progress`.
    pub fn finish(
        mut self,
        frame: &Frame,
        out: &mut dyn MeshOut,
        progress: &crate::pipeline::Progress,
    ) -> Result<(), ExtractError> {
        let stage = progress.stage("merge", 2 * self.slabs.len() as u64, "slab passes");
        let slabs = &mut self.slabs;
        merge_slabs(slabs.len(), self.totals, frame, out, |s, pass| {
            stage.inc(1);
            slabs[s]
                .iter_mut()
                .map(|slot| match (slot, pass) {
                    (Slot::Memory(p), Pass::Vertices) => Ok(p.vertices_only()),
                    (Slot::Memory(p), Pass::Faces) => Ok(std::mem::take(p)),
                    (Slot::Disk(store, i), _) => store
                        .load_required(*i)
                        .map_err(|e| ExtractError::Halt(Halt::Checkpoint(e))),
                })
                .collect()
        })?;
        stage.finish();
        Ok(())
    }
}

/// Where contoured bricks go, in brick order: the label volume (if asked), the
/// contouring counts and the pieces of the mesh.
struct MeshSink<'w> {
    labels_out: Option<&'w mut NrrdBrickWriter>,
    pieces: PieceStore<'w>,
    stats: ContourStats,
}

impl<'w> MeshSink<'w> {
    fn new(
        labels_out: Option<&'w mut NrrdBrickWriter>,
        grid: &BrickGrid,
        budget: u64,
        work: Option<&'w WorkDir>,
    ) -> Self {
        MeshSink {
            labels_out,
            pieces: PieceStore::new(grid, budget, work),
            stats: ContourStats::default(),
        }
    }

    fn take(
        &mut self,
        brick: u64,
        core: &Extent,
        labels: &[u8],
        out: contour::ContourOutput,
    ) -> Result<(), ExtractError> {
        if let Some(w) = self.labels_out.as_deref_mut() {
            w.write_box(core, labels)
                .map_err(|error| ExtractError::LabelVolume {
                    path: w.path().to_path_buf(),
                    error,
                })?;
        }
        self.stats += out.stats;
        self.pieces.push(brick, out.piece)
    }

    fn finish(
        self,
        info: &VolumeInfo,
        mut report: MeshReport,
        out: &mut dyn MeshOut,
        progress: &crate::pipeline::Progress,
    ) -> Result<MeshReport, ExtractError> {
        report.vertices = self.pieces.totals.vertices;
        report.faces = self.pieces.totals.triangles;
        report.spilled_pieces = self.pieces.spilled;
        report.midpoint_fallbacks = self.stats.midpoint_fallbacks;
        report.inconsistent_crossings = self.stats.inconsistent_crossings;
        report.clamped_vertices = self.stats.clamped_vertices;
        report.face_vertices = self.stats.face_vertices;
        self.pieces.finish(&Frame::of(info), out, progress)?;
        Ok(report)
    }
}

/// `--method iso`: the ISO50 surface, by the same contouring (see [`crate::stage::iso`]).
pub fn mesh_iso(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    labels_out: Option<&mut NrrdBrickWriter>,
) -> Result<MeshResult, ExtractError> {
    let mut mesh = Mesh::default();
    let report = mesh_iso_in(cfg, volume, driver, labels_out, None, &mut mesh)?;
    Ok(MeshResult { mesh, report })
}

/// [`mesh_iso`] in a job's work folder, streamed into `out`.
pub fn mesh_iso_in(
    cfg: &ExtractConfig,
    volume: &dyn Volume,
    driver: &Driver,
    labels_out: Option<&mut NrrdBrickWriter>,
    work: Option<&WorkDir>,
    out: &mut dyn MeshOut,
) -> Result<MeshReport, ExtractError> {
    let info = volume.info().clone();
    let dims = info.dims;
    let grid = BrickGrid::new(dims, cfg.run.brick, [contour::LABEL_HALO + iso::HALO; 3]);
    let cparams = contour_params(cfg);
    let mut sink = MeshSink::new(labels_out, &grid, piece_budget(cfg), work);
    driver.map_bricks_saved(
        "contour",
        SampleForm::F32,
        volume,
        &grid,
        contour_units(work, &cparams)?.as_ref(),
        |b: &BrickData, scratch: &mut ContourScratch| {
            let field = IsoField::new(&b.values, &b.brick.sample, &cfg.materials);
            let lext = contour::label_extent(&b.brick.core).intersect(&grid.volume);
            let labels = field.labels(&lext);
            let core_final = lext.crop(&labels.labels, &b.brick.core);
            let out =
                contour::contour_brick(&b.brick.core, dims, &labels, &field, &cparams, scratch)?;
            Ok::<_, ExtractError>((core_final, out))
        },
        |brick, (core_final, piece)| sink.take(brick.index, &brick.core, &core_final, piece),
    )?;
    sink.finish(&info, MeshReport::default(), out, driver.progress())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The slab indices (`z` brick coordinates) of each round, with its stage.
    fn rounds(slabs: u64) -> Vec<(&'static str, Vec<u64>)> {
        let h = edges::SURVEY_SLAB as u64;
        let grid = BrickGrid::new([8, 8, slabs * h], [8, 8, h], [2; 3]);
        survey_rounds(&grid)
            .into_iter()
            .map(|(s, b)| (s, b.iter().map(|b| b.coord[2]).collect()))
            .collect()
    }

    #[test]
    fn the_survey_reads_an_eighth_away_from_the_ends_then_halfway_then_the_rest() {
        assert_eq!(
            rounds(15),
            vec![
                ("survey", vec![4, 12]),
                ("survey-more", vec![0, 8]),
                ("survey-rest", vec![1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14]),
            ]
        );
        // Too few slabs for one halfway: the multiples come first, and are "survey".
        assert_eq!(
            rounds(3),
            vec![("survey", vec![0]), ("survey-rest", vec![1, 2])]
        );
        assert_eq!(rounds(1), vec![("survey", vec![0])]);
    }
}
