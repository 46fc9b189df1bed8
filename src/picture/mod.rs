//! Pictures as PNG files, for CT users on servers without a display: what the method saw
//! and made, drawn by hand into RGB bitmaps (no GPU, no window system).
//!
//! | picture | module | what it shows |
//! |---|---|---|
//! | `ctmesh slice` | [`slice`] | one slice's CT values, the Step 1 edge-points near it with the Step 2 labels of their two sides, and the Step 3 mesh's intersection with it |
//! | `ctmesh render` | [`render`] | a multi-material mesh, z-buffered and shaded, coloured per material pair |
//! | `ctmesh info --histogram` | [`histogram`] | the value histogram (log counts) with the material ranges `m ± ε` |
//!
//! The pieces they share: [`raster`] (the image, lines, discs, 8×8 text, the PNG writer,
//! which like every ctmesh output writes under a temporary name and renames when
//! complete), [`palette`] (one fixed colour per material and per unordered material pair),
//! [`legend`] (a band of swatches and names), and [`crop`] (a box of a volume seen as a
//! volume, so `slice` runs the extract phases on a slab around the slice only).
//!
//! Drawing is a pure function of its inputs; the commands in [`crate::commands`] read the
//! volumes and meshes, run the pipeline and write the files.

pub mod crop;
pub mod histogram;
pub mod legend;
pub mod palette;
pub mod raster;
pub mod render;
pub mod slice;

use std::path::PathBuf;

/// Errors of the pictures: a flag whose value cannot be drawn, or a file that cannot be
/// written.
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    #[error("{flag}: {message}")]
    Flag { flag: String, message: String },
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source: a chain printer (`{:#}`) would say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: PNG encoding failed: {message}")]
    Png { path: PathBuf, message: String },
}

impl PictureError {
    pub fn flag(flag: &str, message: impl Into<String>) -> PictureError {
        PictureError::Flag {
            flag: flag.to_string(),
            message: message.into(),
        }
    }
}
