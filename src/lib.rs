//! ctmesh: multi-material interface surfaces from industrial CT volumes, after Ohtake &
//! Suzuki's edge-based method (`../shared/METHOD.md` restates every formula).
//!
//! The pipeline, and where each part lives:
//!
//! | phase | module |
//! |---|---|
//! | read a volume (NRRD, MetaImage, TIFF, raw, vendor headers), memory-mapped | [`volume`] |
//! | cut it into bricks: core ⊆ padded ⊆ volume, half-open, 64-bit | [`grid`] |
//! | three-vectors | [`geom`] |
//! | run stages over bricks through bounded channels, ordered sink, progress | [`pipeline`] |
//! | the phases of `ctmesh extract`, in order | [`pipeline::extract`] |
//! | Step 1: edge-points, blur, thresholds; hysteresis across bricks | [`stage::edges`], [`stage::hysteresis`] |
//! | Step 2: offset-points, the graph, the energy | [`stage::offsets`], [`stage::graph`], [`stage::energy`] |
//! | Step 2: max-flow and α-expansion, independent of CT | [`maxflow`] |
//! | Step 3: implicit functions, labels away from interfaces, contouring | [`stage::implicit`], [`stage::regions`], [`stage::contour`] |
//! | the ISO50 baseline (`--method iso`) | [`stage::iso`] |
//! | meshes: seam merge, the per-material solids (box closure), PLY/VTP/OBJ/STL, the independent checker | [`mesh`] |
//! | materials from flags or a TOML file | [`materials`] |
//! | histogram, range ([`stats`]); the materials suggested from the edges and the histogram (`ctmesh info`, `extract --materials auto`) | [`suggest`], [`pipeline::info`] |
//! | analytic test volumes with truth (`ctmesh phantom`); a mesh's accuracy against it | [`phantom`], [`phantom::accuracy`] |
//! | the job report: volumes, components, the comparison with ISO50, the page (`--report`, `ctmesh report`) | [`report`] |
//! | the commands behind the binary | [`commands`] |
//! | shell completions and man pages from the same clap definitions | [`commands::completions`], [`commands::man`] |
//!
//! The binary (`src/main.rs`) only parses arguments ([`cli`]), derives the job settings
//! ([`config`]) and maps errors to exit codes.

pub mod cli;
pub mod commands;
pub mod config;
pub mod fsutil;
pub mod geom;
pub mod grid;
pub mod materials;
pub mod maxflow;
pub mod mesh;
pub mod phantom;
pub mod picture;
pub mod pipeline;
pub mod report;
pub mod simd;
pub mod stage;
pub mod stats;
pub mod suggest;
pub mod volume;

/// The crate version and the git commit it was built from, as `ctmesh --version` shows it:
/// `0.1.0 (commit 82bacde1a2b3)`, or `(commit unknown)` for a build outside git (`build.rs`
/// says where the commit comes from).
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("CTMESH_COMMIT"),
    ")"
);
