//! The stages of the method (`../shared/METHOD.md`), one module per step. Each is a pure
//! function over a brick (its samples, its parameters, a reusable scratch) or, for the
//! global steps, over assembled global data. No stage touches threads, channels, progress
//! or files: [`crate::pipeline`] does.

pub mod contour;
pub mod cut;
pub mod edges;
pub mod energy;
pub mod graph;
pub mod hysteresis;
pub mod implicit;
pub mod iso;
pub mod offsets;
pub mod regions;
pub mod thin;
pub mod topology;
