//! The commands behind the binary. Each takes its parsed arguments, derives its settings
//! through [`crate::config`], runs the phases through one [`crate::pipeline::Driver`], and
//! returns an error that names the file, field or flag at fault.

pub mod demo;
pub mod extract;
pub mod info;
pub mod phantom;
pub mod render;
pub mod slice;

/// A command stopped by Ctrl-C or SIGTERM (its message says what was kept); the binary
/// exits with 130 for it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Interrupted(pub String);
