//! Bruker SkyScan reconstructions: the 2D slices NRecon writes (`sample_rec00000150.bmp`,
//! `.png`, `.tif` or `.jpg`, one per section) with its log (`sample_rec.log`) beside them.
//! Reading a volume is no METHOD.md step; this is where the pipeline's input comes from.
//!
//! INPUT is the folder or the log itself. The log is an INI-like text (`key=value` under
//! `[System]`, `[Acquisition]`, `[Reconstruction]`, …; `vendor.rs`'s parser: keys and
//! sections in any case, the first occurrence wins), as NRecon writes it and as the
//! Bruker "SkyScan NRecon user manual" and the readers of the format (ImageJ's
//! `SkyScan_Reader`, 3D Slicer's SlicerMorph `SkyscanReconImport`, pyvista/tomopy users'
//! scripts) take it. Exactly these `[Reconstruction]` fields are honoured; every other is
//! ignored:
//! - `Pixel Size (um)` (required): the voxel size in micrometres, given in mm like the
//!   other scanner headers (÷ 1000) as the x and y spacing (SlicerMorph's import does the
//!   same), and times `Section to Section Step` (default 1) as the z spacing.
//! - `Filename Prefix` (default: the log's name without `.log`) and `Filename Index Length`
//!   (the digits of the section number; any count when absent): a slice is
//!   `PREFIX` + section number + `.` + an image extension; other files (the `_spr.bmp`
//!   preview, notes) are ignored.
//! - `Result File Type` (`BMP`, `PNG`, `TIF`/`TIFF`, `JPG`/`JPEG`): the slices' format; when
//!   absent, the one format the slices are found in.
//! - `First Section`, `Last Section`, `Section to Section Step`: the sections the slices
//!   are, every one required (a missing one is an error naming its file); when absent, the
//!   slices found, which must then be consecutive. `Sections Count`, when present, must be
//!   their number.
//! - `Result Image Width (pixels)`, `Result Image Height (pixels)`: checked against the
//!   slices' size.
//! - Placement: section `s` lies at z = `s` · `Pixel Size` (NRecon numbers sections from the
//!   bottom of the reconstructed stack at full resolution), so the origin is
//!   (0, 0, First Section · Pixel Size) in mm: two ranges of one scan read as one frame.
//!
//! `Minimum`/`Maximum for CS to Image Conversion` (the attenuation range the grey values
//! stand for) are not applied: values stay the slices' grey values, as for the other
//! scanners. The slices themselves are read by `images.rs` (BMP, PNG, JPEG) or `tiff.rs`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::folder::{SliceKind, list_files};
use super::vendor::{Ini, parse_positive, read_header};
use super::{Source, VolumeError, images, tiff};

const SEC: &str = "Reconstruction";

/// Parses a SkyScan reconstruction from its log `log` and the slices beside it.
pub fn read(log: &Path) -> Result<Source, VolumeError> {
    let ini = Ini::parse(&read_header(log)?);
    let dir = match log.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let field = |key: &str| format!("[{SEC}] {key}");
    let pixel_um = parse_positive(
        log,
        &field("Pixel Size (um)"),
        ini.require(log, SEC, "Pixel Size (um)")?,
    )?;
    let section = |key: &str| -> Result<Option<u64>, VolumeError> {
        ini.get(SEC, key)
            .map(|s| {
                s.trim().parse::<u64>().map_err(|_| {
                    VolumeError::field(
                        log,
                        &field(key),
                        format!("expected a section number (integer ≥ 0), got '{s}'"),
                    )
                })
            })
            .transpose()
    };
    let first = section("First Section")?;
    let last = section("Last Section")?;
    let step = match section("Section to Section Step")? {
        Some(0) => {
            return Err(VolumeError::field(
                log,
                &field("Section to Section Step"),
                "expected a positive integer, got '0'",
            ));
        }
        s => s.unwrap_or(1),
    };
    let prefix = ini
        .get(SEC, "Filename Prefix")
        .map(|p| p.trim().to_string())
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| {
            log.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
    let digits = section("Filename Index Length")?;
    let kind = match ini.get(SEC, "Result File Type") {
        None => None,
        Some(t) => Some(
            SliceKind::of_name(std::ffi::OsStr::new(&format!("x.{}", t.trim()))).ok_or_else(
                || {
                    VolumeError::field(
                        log,
                        &field("Result File Type"),
                        format!("expected BMP, PNG, TIF or JPG, got '{t}'"),
                    )
                },
            )?,
        ),
    };

    // Section number → slice file, of the one format.
    let mut found: BTreeMap<u64, PathBuf> = BTreeMap::new();
    let mut kinds: Vec<SliceKind> = Vec::new();
    for f in list_files(&dir, |_| true)? {
        let name = f.file_name().unwrap_or_default();
        let Some(k) = SliceKind::of_name(name) else {
            continue;
        };
        if kind.is_some_and(|want| want != k) {
            continue;
        }
        let stem = Path::new(name)
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy();
        let Some(num) = stem.strip_prefix(prefix.as_str()) else {
            continue;
        };
        let digits_ok = !num.is_empty()
            && num.bytes().all(|b| b.is_ascii_digit())
            && digits.is_none_or(|d| num.len() as u64 == d);
        if let (true, Ok(n)) = (digits_ok, num.parse::<u64>()) {
            if !kinds.contains(&k) {
                kinds.push(k);
            }
            found.insert(n, f);
        }
    }
    let kind = match (kind, kinds.as_slice()) {
        (Some(k), _) => k,
        (None, [k]) => *k,
        (None, []) => SliceKind::Bmp,
        (None, many) => {
            let names: Vec<&str> = many.iter().map(|k| k.name()).collect();
            return Err(VolumeError::field(
                log,
                &field("Result File Type"),
                format!(
                    "absent, and slices '{prefix}NNNN' were found in {}: expected one format",
                    names.join(" and ")
                ),
            ));
        }
    };
    let ext = match kind {
        SliceKind::Tiff => "tif",
        SliceKind::Png => "png",
        SliceKind::Bmp => "bmp",
        SliceKind::Jpeg => "jpg",
    };
    let slice_name = |n: u64| match digits {
        Some(d) => format!("{prefix}{n:0width$}.{ext}", width = d as usize),
        None => format!("{prefix}{n}.{ext}"),
    };
    let Some((&lo, _)) = found.first_key_value() else {
        return Err(VolumeError::field(
            log,
            &field("Filename Prefix"),
            format!(
                "no slice '{prefix}NNNN.{ext}' beside the log in {}",
                dir.display()
            ),
        ));
    };
    let hi = *found.last_key_value().map(|(n, _)| n).unwrap_or(&lo);
    let (first, last, range_field) = match (first, last) {
        (Some(f), Some(l)) => (f, l, "[Reconstruction] First Section … Last Section"),
        (Some(f), None) => (f, hi, "[Reconstruction] First Section"),
        (None, Some(l)) => (lo, l, "[Reconstruction] Last Section"),
        (None, None) => (lo, hi, "the slices' section numbers"),
    };
    if last < first {
        return Err(VolumeError::field(
            log,
            &field("Last Section"),
            format!("{last} is before First Section {first}"),
        ));
    }
    let mut slices = Vec::new();
    let mut n = first;
    while n <= last {
        match found.get(&n) {
            Some(p) => slices.push(p.clone()),
            None => {
                return Err(VolumeError::field(
                    log,
                    range_field,
                    format!(
                        "slice {} of sections {first}..={last} (step {step}) is missing from {}",
                        slice_name(n),
                        dir.display()
                    ),
                ));
            }
        }
        n += step;
    }
    if let Some(count) = section("Sections Count")?
        && count != slices.len() as u64
    {
        return Err(VolumeError::field(
            log,
            &field("Sections Count"),
            format!(
                "{count}, but sections {first}..={last} (step {step}) are {} slices",
                slices.len()
            ),
        ));
    }

    let mut source = match kind {
        SliceKind::Tiff => tiff::read_slice_files(&dir, slices)?,
        _ => images::read_slice_files(&dir, slices)?,
    };
    for (key, axis) in [
        ("Result Image Width (pixels)", 0),
        ("Result Image Height (pixels)", 1),
    ] {
        if let Some(s) = ini.get(SEC, key) {
            let want = s.trim().parse::<u64>().ok();
            let got = source.info.dims[axis];
            if want != Some(got) {
                return Err(VolumeError::field(
                    log,
                    &field(key),
                    format!("'{s}', but the slices are {got} pixels"),
                ));
            }
        }
    }
    let mm = pixel_um / 1000.0;
    source.info.spacing = [mm, mm, mm * step as f64];
    source.info.origin = [0.0, 0.0, first as f64 * mm];
    Ok(source)
}
