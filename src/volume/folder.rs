//! What a folder given as INPUT holds: a Zarr array or OME-Zarr group, a Bruker SkyScan
//! reconstruction (its `.log` beside the slices), a DICOM series, or a stack of 2D slices of
//! one image format (TIFF, PNG, BMP, JPEG). Reading a volume is no METHOD.md step; this
//! only picks the reader.
//!
//! The rules, in order:
//! 1. `zarr.json` (Zarr v3), `.zarray` or `.zgroup` (Zarr v2) in the folder: Zarr.
//! 2. A `*.log` file whose text has a `[Reconstruction]` section (what NRecon writes beside
//!    its `*_rec*` slices): SkyScan.
//! 3. Any `*.dcm`/`*.dicom` file, or — with no slice image in the folder — any file whose
//!    bytes 128..132 are `DICM` (DICOM files often have no extension; a `DICOMDIR` index is
//!    not a slice): a DICOM series.
//! 4. Slice images of exactly one format (extension in any case; `*.jpg` and `*.jpeg` are
//!    one format, as are `*.tif` and `*.tiff`): a folder of that format's slices. Two
//!    formats in one folder are refused, naming one file of each.
//!
//! Names starting with `.` are skipped everywhere, and so is anything but a regular file.
//! Slices are taken in natural order (`slice2` before `slice10`, `alphanumeric-sort`), ties
//! broken bytewise so the order never depends on the directory listing.

use std::cmp::Ordering;
use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::VolumeError;
use crate::fsutil::has_extension;

/// The 2D image formats a slice folder may hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SliceKind {
    Tiff,
    Png,
    Bmp,
    Jpeg,
}

impl SliceKind {
    pub const ALL: [SliceKind; 4] = [
        SliceKind::Tiff,
        SliceKind::Png,
        SliceKind::Bmp,
        SliceKind::Jpeg,
    ];

    /// The kind a file name's extension names, if any.
    pub fn of_name(name: &OsStr) -> Option<SliceKind> {
        let ext = Path::new(name).extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "tif" | "tiff" => SliceKind::Tiff,
            "png" => SliceKind::Png,
            "bmp" => SliceKind::Bmp,
            "jpg" | "jpeg" => SliceKind::Jpeg,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            SliceKind::Tiff => "TIFF",
            SliceKind::Png => "PNG",
            SliceKind::Bmp => "BMP",
            SliceKind::Jpeg => "JPEG",
        }
    }

    /// The extensions of the kind, as a message spells them.
    pub fn patterns(self) -> &'static str {
        match self {
            SliceKind::Tiff => "*.tif, *.tiff",
            SliceKind::Png => "*.png",
            SliceKind::Bmp => "*.bmp",
            SliceKind::Jpeg => "*.jpg, *.jpeg",
        }
    }
}

/// What [`classify`] found in a folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FolderKind {
    Zarr,
    SkyScan { log: PathBuf },
    Dicom { files: Vec<PathBuf> },
    Slices { kind: SliceKind },
}

/// Decides what `dir` holds (the rules of the module doc).
pub fn classify(dir: &Path) -> Result<FolderKind, VolumeError> {
    if ["zarr.json", ".zarray", ".zgroup"]
        .iter()
        .any(|n| dir.join(n).is_file())
    {
        return Ok(FolderKind::Zarr);
    }
    let files = list_files(dir, |_| true)?;
    for f in &files {
        if has_extension(f, "log") && is_reconstruction_log(f) {
            return Ok(FolderKind::SkyScan { log: f.clone() });
        }
    }
    let mut by_kind: Vec<(SliceKind, &PathBuf)> = Vec::new();
    for kind in SliceKind::ALL {
        if let Some(f) = files
            .iter()
            .find(|f| f.file_name().and_then(SliceKind::of_name) == Some(kind))
        {
            by_kind.push((kind, f));
        }
    }
    let dcm: Vec<PathBuf> = files
        .iter()
        .filter(|f| has_extension(f, "dcm") || has_extension(f, "dicom"))
        .cloned()
        .collect();
    if !dcm.is_empty() {
        return Ok(FolderKind::Dicom { files: dcm });
    }
    if by_kind.is_empty() {
        // A DICOMDIR (the index of a DICOM medium) has the preamble but no image.
        let tagged: Vec<PathBuf> = files
            .iter()
            .filter(|f| !file_name(f).eq_ignore_ascii_case("DICOMDIR") && has_dicm(f))
            .cloned()
            .collect();
        if !tagged.is_empty() {
            return Ok(FolderKind::Dicom { files: tagged });
        }
    }
    match by_kind.as_slice() {
        [] => Err(VolumeError::format(
            dir,
            "the folder holds no TIFF, PNG, BMP, JPEG or DICOM slice, no Zarr array \
             (.zarray, zarr.json) and no SkyScan reconstruction log",
        )),
        [(kind, _)] => Ok(FolderKind::Slices { kind: *kind }),
        [(a, fa), (b, fb), ..] => Err(VolumeError::format(
            dir,
            format!(
                "the folder holds slices of two formats ({} {} and {} {}): a slice folder \
                 needs one format",
                a.name(),
                file_name(fa),
                b.name(),
                file_name(fb)
            ),
        )),
    }
}

/// Every regular, not hidden file of `dir` whose name passes `keep`, in natural order.
pub fn list_files(dir: &Path, keep: impl Fn(&OsStr) -> bool) -> Result<Vec<PathBuf>, VolumeError> {
    let entries = std::fs::read_dir(dir).map_err(|e| VolumeError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| VolumeError::io(dir, e))?.path();
        let name = path.file_name().unwrap_or_default();
        let hidden = name.as_encoded_bytes().first() == Some(&b'.');
        if !hidden && keep(name) && path.is_file() {
            files.push(path);
        }
    }
    files.sort_by(|a, b| natural_cmp(a.file_name(), b.file_name()));
    Ok(files)
}

/// Natural order of file names (digit runs compare as numbers), ties broken bytewise so the
/// order is total and does not depend on the directory listing.
pub fn natural_cmp(a: Option<&OsStr>, b: Option<&OsStr>) -> Ordering {
    let (a, b) = (a.unwrap_or_default(), b.unwrap_or_default());
    alphanumeric_sort::compare_os_str(a, b).then_with(|| a.cmp(b))
}

pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Whether `path` has the DICOM preamble's `DICM` at byte 128.
pub fn has_dicm(path: &Path) -> bool {
    let mut b = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut b))
        .is_ok()
        && &b[128..] == b"DICM"
}

/// Whether a `.log` file is a reconstruction log (NRecon's `[Reconstruction]` section).
fn is_reconstruction_log(path: &Path) -> bool {
    let Ok(meta) = std::fs::metadata(path) else {
        return false;
    };
    if meta.len() > 4 << 20 {
        return false;
    }
    std::fs::read(path).is_ok_and(|b| {
        String::from_utf8_lossy(&b)
            .lines()
            .any(|l| l.trim().eq_ignore_ascii_case("[Reconstruction]"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slice_kinds_follow_the_extension_in_any_case() {
        for (name, kind) in [
            ("a.TIF", Some(SliceKind::Tiff)),
            ("a.tiff", Some(SliceKind::Tiff)),
            ("s_rec0001.Png", Some(SliceKind::Png)),
            ("x.bmp", Some(SliceKind::Bmp)),
            ("x.JPG", Some(SliceKind::Jpeg)),
            ("x.jpeg", Some(SliceKind::Jpeg)),
            ("x.dcm", None),
            ("x", None),
            ("x.png.txt", None),
        ] {
            assert_eq!(SliceKind::of_name(OsStr::new(name)), kind, "{name}");
        }
    }

    #[test]
    fn folders_are_told_apart_by_their_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        let e = classify(p).unwrap_err().to_string();
        assert!(e.contains("no TIFF, PNG"), "{e}");
        std::fs::write(p.join("a1.png"), b"x").unwrap();
        std::fs::write(p.join("notes.txt"), b"x").unwrap();
        assert_eq!(
            classify(p).unwrap(),
            FolderKind::Slices {
                kind: SliceKind::Png
            }
        );
        std::fs::write(p.join("a2.bmp"), b"x").unwrap();
        let e = classify(p).unwrap_err().to_string();
        assert!(e.contains("PNG a1.png and BMP a2.bmp"), "{e}");
        std::fs::remove_file(p.join("a2.bmp")).unwrap();
        std::fs::write(p.join("scan_rec.log"), "[System]\n[Reconstruction]\n").unwrap();
        assert_eq!(
            classify(p).unwrap(),
            FolderKind::SkyScan {
                log: p.join("scan_rec.log")
            }
        );
        std::fs::write(p.join(".zarray"), b"{}").unwrap();
        assert_eq!(classify(p).unwrap(), FolderKind::Zarr);
    }

    #[test]
    fn dicom_files_without_an_extension_are_found_by_their_preamble() {
        let d = tempfile::tempdir().unwrap();
        let mut bytes = vec![0u8; 128];
        bytes.extend_from_slice(b"DICM");
        std::fs::write(d.path().join("IM0002"), &bytes).unwrap();
        std::fs::write(d.path().join("IM0010"), &bytes).unwrap();
        std::fs::write(d.path().join("README"), b"not dicom").unwrap();
        assert_eq!(
            classify(d.path()).unwrap(),
            FolderKind::Dicom {
                files: vec![d.path().join("IM0002"), d.path().join("IM0010")]
            }
        );
    }
}
