//! The commands behind the binary. Each takes its parsed arguments, derives its settings
//! through [`crate::config`], runs the phases through one [`crate::pipeline::Driver`], and
//! returns an error that names the file, field or flag at fault. [`completions`] and [`man`]
//! process no volume: they render the clap definitions of [`crate::cli`] themselves.

pub mod completions;
pub mod demo;
pub mod extract;
pub mod info;
pub mod man;
pub mod phantom;
pub mod render;
pub mod report;
pub mod slice;

/// A command stopped by Ctrl-C or SIGTERM (its message says what was kept); the binary
/// exits with 130 for it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Interrupted(pub String);

/// Writes `bytes` to stdout whole. A reader that stops early (`ctmesh man | head`) is not an
/// error: what it did not read was not wanted.
pub fn write_stdout(bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r,
    }
}
