//! The driver of `ctmesh info` (and of `extract --materials auto`): the passes over the
//! bricks that gather [`crate::suggest`]'s evidence in bounded memory, each a parallel loop
//! whose per-brick results are merged as they arrive.
//!
//! 1. **range** — the finite values' range, for the histogram's bins;
//! 2. **histogram** — the joint (value, `|g|`) and (value, flatness) histograms and each z
//!    slab's value histogram
//!    ([`suggest::brick::joint`]); *global*: the spikes and the noise ([`suggest::prepare`]),
//!    so the edge threshold `T = max(6a, span/(200·d))`, clear of the noise;
//! 3. **survey** — Step 1's blur profiles above `T` (one maximum in [`SURVEY_EVERY`]);
//!    *global*: the blur, the median of the profiles of the stronger edges;
//! 4. **edges** — a hashed share of the edge-points above `T` (at most about
//!    [`EDGE_BUDGET`] over the volume) with the values on both their sides
//!    ([`suggest::brick::edge_samples`]); *global*: [`suggest::suggest`].
//!
//! Memory: a brick's samples and its joint histogram (a few MB) per brick in flight, the
//! merged histograms, the blur profiles of a share of the maxima and the sampled edges
//! (about 40 bytes each). Every result is merged in brick order and the edges sorted by
//! global index, so the suggestions do not depend on the bricks or the threads.

use crate::grid::BrickGrid;
use crate::pipeline::{BrickData, Driver, SampleForm};
use crate::stage::edges::sigma::{NOISE_HIGH, NOISE_LOW};
use crate::stage::edges::{self, BlurProfile, EdgeError, EdgeParams, EdgeScratch};
use crate::stage::offsets::{DEFAULT_MAX_STEPS, OffsetParams};
use crate::stats::{Histogram, Range};
use crate::suggest::brick::{self, EdgeSampling, JointHistogram, Slabs};
use crate::suggest::{self, Evidence, Suggestions};
use crate::volume::Volume;

/// One maximum in this many gets a blur profile in the survey.
pub const SURVEY_EVERY: u64 = 8;
/// About this many edge-points are sampled over the volume.
pub const EDGE_BUDGET: u64 = 400_000;
/// The blur profiles inverted at most (the first by a hash of their index).
const BLUR_SAMPLES: usize = 20_000;
/// The blur is the median over the profiles with `|g|` at least this share of the 90th
/// percentile: the stronger edges, the material boundaries rather than a fill's cut.
const BLUR_STRONG: f32 = 0.5;
/// The edge threshold is at least this share of the values' span per voxel.
const SPAN_FLOOR: f64 = 0.005;

/// What the passes found.
pub struct Analysis {
    pub range: Range,
    pub histogram: Histogram,
    pub suggestions: Suggestions,
}

/// The passes over `volume` (module docs).
pub fn analyse(volume: &dyn Volume, driver: &Driver, brick: [u64; 3]) -> Analysis {
    let info = volume.info().clone();
    let d = info.spacing.iter().copied().fold(f64::INFINITY, f64::min);
    let grid = BrickGrid::new(info.dims, brick, [0; 3]);

    // 1. The range.
    let mut range = Range::default();
    let _ = driver.map_bricks(
        "range",
        SampleForm::F32,
        volume,
        &grid,
        |b: &BrickData, _: &mut ()| Ok::<_, ()>(Range::of(&b.values)),
        |_, r| {
            range.merge(&r);
            Ok(())
        },
    );
    let bins = Histogram::for_range(&range, !info.dtype.is_float());

    // 2. The joint histogram and the slabs'.
    let empty = JointHistogram::like(&bins, d);
    let slabs = Slabs::of(info.dims[2]);
    let mut gradient = empty.empty_like();
    let mut flatness = empty.empty_like();
    let mut slab_counts = vec![vec![0u64; empty.bins]; slabs.count];
    let jgrid = BrickGrid::new(info.dims, brick, brick::JOINT_HALO);
    let _ = driver.map_bricks(
        "histogram",
        SampleForm::F32,
        volume,
        &jgrid,
        |b: &BrickData, _: &mut ()| {
            Ok::<_, ()>(brick::joint(
                &b.values,
                &b.brick.sample,
                &b.brick.core,
                info.spacing,
                &empty,
                slabs,
            ))
        },
        |_, r| {
            gradient.merge(&r.gradient);
            flatness.merge(&r.flatness);
            for (s, c) in r.slabs {
                for (a, b) in slab_counts[s].iter_mut().zip(&c) {
                    *a += b;
                }
            }
            Ok(())
        },
    );
    let histogram = gradient.marginal();
    let prep = suggest::prepare(&gradient, d);
    let t_edge = (NOISE_HIGH * prep.a).max(SPAN_FLOOR * (prep.span.1 - prep.span.0) / d);

    // 3–4. The blur, and the edges with both their sides.
    let (sigma, edges, every) = if t_edge > 0.0 && t_edge.is_finite() {
        edge_evidence(volume, driver, brick, &gradient, &prep, t_edge).unwrap_or((
            None,
            Vec::new(),
            1,
        ))
    } else {
        (None, Vec::new(), 1)
    };
    let evidence = Evidence {
        gradient,
        flatness,
        slabs: slab_counts,
        slab_height: slabs.height,
        edges,
        edge_every: every,
        sigma,
        d,
        dtype: info.dtype,
    };
    let suggestions = suggest::suggest(&evidence);
    Analysis {
        range,
        histogram,
        suggestions,
    }
}

/// Passes 3 and 4: the blur (voxels) and the sampled edges, sorted by global index, with
/// the sampling rate.
#[allow(clippy::type_complexity)]
fn edge_evidence(
    volume: &dyn Volume,
    driver: &Driver,
    brick: [u64; 3],
    joint: &JointHistogram,
    prep: &suggest::Prepared,
    t_edge: f64,
) -> Result<(Option<f64>, Vec<brick::EdgeSample>, u64), EdgeError> {
    let info = volume.info().clone();
    let d = info.spacing.iter().copied().fold(f64::INFINITY, f64::min);
    let mut params = EdgeParams::new(info.dims, info.spacing);
    params.blur_floor = t_edge as f32;
    params.blur_every = SURVEY_EVERY;
    let sgrid = BrickGrid::new(info.dims, brick, edges::halo(&params));
    let mut profiles: Vec<BlurProfile> = Vec::new();
    driver.map_bricks(
        "survey",
        SampleForm::Native,
        volume,
        &sgrid,
        |b: &BrickData, scratch: &mut EdgeScratch| {
            edges::survey(
                b.samples(),
                &b.brick.sample,
                &b.brick.core,
                &params,
                scratch,
            )
        },
        |_, s| {
            profiles.extend(s.blur);
            Ok(())
        },
    )?;
    let Some(sigma) = blur_of(&mut profiles, info.spacing, driver) else {
        return Ok((None, Vec::new(), 1));
    };
    drop(profiles);

    // About three voxels above the threshold per maximum across a blurred edge.
    let above: u64 = (0..joint.bins)
        .filter(|&b| prep.keep[b])
        .map(|b| {
            let row = &joint.counts[b * brick::G_BINS..(b + 1) * brick::G_BINS];
            (0..brick::G_BINS)
                .filter(|&k| joint.g_range(k).0 >= t_edge)
                .map(|k| row[k])
                .sum::<u64>()
        })
        .sum();
    let every = (above / 3).div_ceil(EDGE_BUDGET).max(1);
    let mut eparams = EdgeParams::new(info.dims, info.spacing);
    eparams.blur_every = 1;
    eparams.blur_floor = t_edge as f32;
    let sampling = EdgeSampling {
        edges: eparams,
        floor: t_edge as f32,
        every,
        offsets: OffsetParams {
            spacing: info.spacing,
            max_steps: DEFAULT_MAX_STEPS,
            t_low: NOISE_LOW * prep.a,
            // The survey's blur may be a fill's sharp cut's: the profiles read far enough
            // for a blur of a voxel at least.
            sigma: Some(sigma.max(1.0) * d),
            noise: prep.noise,
            material_values: Vec::new(),
            material_tols: Vec::new(),
        },
    };
    let egrid = BrickGrid::new(info.dims, brick, sampling.halo());
    let mut samples = Vec::new();
    driver.map_bricks(
        "edges",
        SampleForm::F32,
        volume,
        &egrid,
        |b: &BrickData, scratch: &mut EdgeScratch| {
            brick::edge_samples(
                &b.values,
                &b.brick.sample,
                &b.brick.core,
                &sampling,
                scratch,
            )
        },
        |_, s| {
            samples.extend(s);
            Ok(())
        },
    )?;
    samples.sort_by_key(|s| s.index);
    Ok((Some(sigma), samples, every))
}

/// The blur (voxels) from the survey's profiles: a hashed share inverted on the driver's
/// pool, the median over the stronger edges.
fn blur_of(profiles: &mut [BlurProfile], spacing: [f64; 3], driver: &Driver) -> Option<f64> {
    use rayon::prelude::*;
    profiles.sort_by_key(|p| (edges::mix(p.index), p.index));
    let take = profiles.len().min(BLUR_SAMPLES);
    let samples: Vec<edges::BlurSample> = driver.pool().install(|| {
        profiles[..take]
            .par_iter()
            .filter_map(|p| p.sample(spacing))
            .collect()
    });
    if samples.is_empty() {
        return None;
    }
    let mut g: Vec<f32> = samples.iter().map(|s| s.g).collect();
    g.sort_by(f32::total_cmp);
    let strong = BLUR_STRONG * g[(g.len() * 9 / 10).min(g.len() - 1)];
    let sig: Vec<f64> = samples
        .iter()
        .filter(|s| s.g >= strong)
        .map(|s| s.sigma as f64)
        .collect();
    edges::estimate_sigma(&sig)
}
