//! Industrial scanners' headers beside a raw volume: VGStudio `.vgi`, GE phoenix `.pcr`,
//! Nikon `.xtekct`. Reading a volume is no METHOD.md step; this is where the pipeline's
//! input comes from. Each reader parses the INI-like header and points at the
//! uncompressed voxels ([`Payload::Mapped`]); the data file's length is checked against the
//! header before anything is mapped.
//!
//! Data files are looked for relative to the header's folder. Headers often carry the
//! scanner PC's absolute Windows path (`S:\CT_DATA\…\scan.vol`), so when the named path is
//! not there, its last component (after `\` or `/`) is looked for beside the header. A
//! missing data file is an error naming every place looked at.
//!
//! Exactly these fields are honoured (keys and section names in any case; the first
//! occurrence of a section wins); everything else is ignored.
//!
//! **VGStudio `.vgi`** (as read by open_iA's `iAVGIFileIO` and simplnx's
//! `ReadVolumeGraphicsFileFilter`): `key = value` lines in `[sections]`, grouped under
//! `{volume1}`-style block lines.
//! - `[file1] Size` = X Y Z (required); `Name` = data file (required);
//!   `SkipHeader` = bytes before the voxels (default 0).
//! - `[file1] Datatype` with `BitsPerElement`: `unsigned integer` 8/16/32 → u8/u16/u32,
//!   `signed integer` (or `integer`) 8/16/32 → i8/i16/i32, `float` 32/64 → f32/f64.
//!   Without `Datatype`, `BitsPerElement` 8/16/32 → u8/u16/f32 (open_iA's mapping); with
//!   neither, f32 (simplnx's defaults: `float`, 32).
//! - `[file1] Endian` = `little`/`big`, if present (neither source reads one; both assume
//!   little endian, the default here).
//! - `[geometry] resolution` = spacing, three values or one for all axes (open_iA); absent,
//!   spacing 1.
//! - `[geometry] position` = origin (open_iA; simplnx leaves the origin 0); absent, 0.
//! - `[geometry] rotate` other than the identity and `scale` other than 1 1 1 are refused
//!   rather than ignored. `unit` is not converted: spacing and origin stay in its unit.
//!
//! **GE phoenix `.pcr`** (pi2's `itl2::pcr`, SlicerMorph's `GEVolImport`; a datos|x 2.4
//! example in the tomo-meta documentation): `key=value` lines in `[sections]`.
//! - `[VolumeData] Volume_SizeX`, `Volume_SizeY`, `Volume_SizeZ` (required).
//! - `[VolumeData] Format` (required), the voxel type code: 5 → u16 (pi2, SlicerMorph),
//!   10 → f32 (SlicerMorph), 1 or 3 → u8 (SlicerMorph's current and earlier readers; 3, 5
//!   and 10 are also GE MicroView's codes for u8, u16 and float). Other codes are refused.
//! - `VoxelSizeRec` = isotropic spacing (it lives in `[VolumeData]`; like SlicerMorph, any
//!   section is accepted); absent: 1.
//! - `[VolumeData] VOL_File` = data file; absent or not found: the `.vol` with the header's
//!   stem (pi2's search order). Little endian, no header bytes. `Min`/`Max` (the float
//!   range the integers stand for) are not applied: values stay raw.
//!
//! **Nikon `.xtekct`** (the CT Pro reconstruction parameters, as read by CCPi's
//! `XtekReader` and CIL's `NikonDataReader`): `key=value` lines under `[XTekCT]`.
//! - `VoxelsX`, `VoxelsY`, `VoxelsZ` (required); `VoxelSizeX`, `VoxelSizeY`, `VoxelSizeZ` =
//!   spacing (a missing Y or Z takes X; all absent: 1).
//! - The data file is the `.vol` with the header's stem, else `Name` + `.vol`: 32-bit float,
//!   little endian, no header bytes — what CT Pro writes (it also writes a `.vgi` beside
//!   the `.vol`; open that one if the volume was exported in another type).
//! - `OffsetX/Y/Z` are the reconstruction volume's shift in the scanner's geometry, not the
//!   position of voxel 0: the origin stays 0.

use std::path::{Path, PathBuf};

use super::{DType, Endian, Payload, Source, VolumeError, VolumeInfo};

/// Headers larger than this are refused unread: they are not headers.
const MAX_HEADER_BYTES: u64 = 4 << 20;

/// Parses a VGStudio `.vgi` header.
pub fn read_vgi(path: &Path) -> Result<Source, VolumeError> {
    let ini = Ini::parse(&read_header(path)?);
    let dims = parse_dims(path, "[file1] Size", ini.require(path, "file1", "Size")?)?;
    let name = ini.require(path, "file1", "Name")?;
    let bits = ini
        .get("file1", "BitsPerElement")
        .map(|s| parse_u64(path, "[file1] BitsPerElement", s))
        .transpose()?;
    let dtype = vgi_dtype(ini.get("file1", "Datatype"), bits)
        .map_err(|m| VolumeError::field(path, "[file1] Datatype", m))?;
    let skip = ini
        .get("file1", "SkipHeader")
        .map(|s| parse_u64_or_zero(path, "[file1] SkipHeader", s))
        .transpose()?
        .unwrap_or(0);
    let endian = match ini.get("file1", "Endian") {
        None => Endian::Little,
        Some(e) if e.eq_ignore_ascii_case("little") => Endian::Little,
        Some(e) if e.eq_ignore_ascii_case("big") => Endian::Big,
        Some(e) => {
            return Err(VolumeError::field(
                path,
                "[file1] Endian",
                format!("expected little or big, got '{e}'"),
            ));
        }
    };
    let spacing = match ini.get("geometry", "resolution") {
        None => [1.0; 3],
        Some(s) => match parse_floats(s).as_deref() {
            Some([r]) if positive(*r) => [*r; 3],
            Some([x, y, z]) if [x, y, z].iter().all(|v| positive(**v)) => [*x, *y, *z],
            _ => {
                return Err(VolumeError::field(
                    path,
                    "[geometry] resolution",
                    format!("expected one or three positive numbers, got '{s}'"),
                ));
            }
        },
    };
    let origin = match ini.get("geometry", "position") {
        None => [0.0; 3],
        Some(s) => match parse_floats(s).as_deref() {
            Some([x, y, z]) if [x, y, z].iter().all(|v| v.is_finite()) => [*x, *y, *z],
            _ => {
                return Err(VolumeError::field(
                    path,
                    "[geometry] position",
                    format!("expected three numbers, got '{s}'"),
                ));
            }
        },
    };
    if let Some(s) = ini.get("geometry", "rotate") {
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        if parse_floats(s).as_deref() != Some(&identity[..]) {
            return Err(VolumeError::field(
                path,
                "[geometry] rotate",
                format!(
                    "a rotated volume is refused (ctmesh reads axis-aligned grids): expected \
                     1 0 0 0 1 0 0 0 1, got '{s}'"
                ),
            ));
        }
    }
    if let Some(s) = ini.get("geometry", "scale")
        && parse_floats(s).as_deref() != Some(&[1.0, 1.0, 1.0][..])
    {
        return Err(VolumeError::field(
            path,
            "[geometry] scale",
            format!("a scaled volume is refused: expected 1 1 1, got '{s}'"),
        ));
    }
    let data = find_data(path, "[file1] Name", &named_candidates(path, name))?;
    let info = VolumeInfo {
        dims,
        dtype,
        spacing,
        origin,
    };
    check_data_len(path, &data, skip, &info)?;
    Ok(mapped(info, data, skip, endian))
}

/// Parses a GE phoenix `.pcr` header.
pub fn read_pcr(path: &Path) -> Result<Source, VolumeError> {
    let ini = Ini::parse(&read_header(path)?);
    let mut dims = [0u64; 3];
    for (d, key) in dims
        .iter_mut()
        .zip(["Volume_SizeX", "Volume_SizeY", "Volume_SizeZ"])
    {
        let field = format!("[VolumeData] {key}");
        *d = parse_u64(path, &field, ini.require(path, "VolumeData", key)?)?;
    }
    let format = ini.require(path, "VolumeData", "Format")?;
    let dtype = format
        .trim()
        .parse::<i64>()
        .ok()
        .and_then(pcr_dtype)
        .ok_or_else(|| {
            VolumeError::field(
                path,
                "[VolumeData] Format",
                format!(
                    "'{format}' is not a voxel type code ctmesh knows (1 or 3 = u8, 5 = u16, \
                     10 = f32); read the .vol as raw with --dims and --dtype instead"
                ),
            )
        })?;
    let spacing = match ini
        .get("VolumeData", "VoxelSizeRec")
        .map(|v| ("[VolumeData] VoxelSizeRec".to_string(), v))
        .or_else(|| {
            ini.find_key("VoxelSizeRec")
                .map(|(sec, v)| (format!("[{sec}] VoxelSizeRec"), v))
        }) {
        None => [1.0; 3],
        Some((field, v)) => [parse_positive(path, &field, v)?; 3],
    };
    let mut candidates = match ini.get("VolumeData", "VOL_File") {
        Some(name) if !name.trim().is_empty() => named_candidates(path, name),
        _ => Vec::new(),
    };
    candidates.push(path.with_extension("vol"));
    candidates.dedup();
    let data = find_data(path, "[VolumeData] VOL_File", &candidates)?;
    let info = VolumeInfo {
        dims,
        dtype,
        spacing,
        origin: [0.0; 3],
    };
    check_data_len(path, &data, 0, &info)?;
    Ok(mapped(info, data, 0, Endian::Little))
}

/// Parses a Nikon `.xtekct` header.
pub fn read_xtekct(path: &Path) -> Result<Source, VolumeError> {
    let ini = Ini::parse(&read_header(path)?);
    let mut dims = [0u64; 3];
    for (d, key) in dims.iter_mut().zip(["VoxelsX", "VoxelsY", "VoxelsZ"]) {
        *d = parse_u64(
            path,
            &format!("[XTekCT] {key}"),
            ini.require(path, "XTekCT", key)?,
        )?;
    }
    let mut size = [None; 3];
    for (s, key) in size
        .iter_mut()
        .zip(["VoxelSizeX", "VoxelSizeY", "VoxelSizeZ"])
    {
        *s = ini
            .get("XTekCT", key)
            .map(|v| parse_positive(path, &format!("[XTekCT] {key}"), v))
            .transpose()?;
    }
    let sx = size[0].unwrap_or(1.0);
    let spacing = [sx, size[1].unwrap_or(sx), size[2].unwrap_or(sx)];
    let mut candidates = vec![path.with_extension("vol")];
    if let Some(name) = ini.get("XTekCT", "Name").filter(|n| !n.trim().is_empty()) {
        let beside = header_dir(path).join(format!("{}.vol", base_name(name.trim())));
        if !candidates.contains(&beside) {
            candidates.push(beside);
        }
    }
    let data = find_data(path, "[XTekCT] Name", &candidates)?;
    let info = VolumeInfo {
        dims,
        dtype: DType::F32,
        spacing,
        origin: [0.0; 3],
    };
    check_data_len(path, &data, 0, &info)?;
    Ok(mapped(info, data, 0, Endian::Little))
}

/// The voxel type of a `.vgi` `[file1]` block (see the module doc).
fn vgi_dtype(datatype: Option<&str>, bits: Option<u64>) -> Result<DType, String> {
    let Some(t) = datatype.map(|t| t.trim().to_ascii_lowercase()) else {
        return match bits.unwrap_or(32) {
            8 => Ok(DType::U8),
            16 => Ok(DType::U16),
            32 => Ok(DType::F32),
            b => Err(format!(
                "no Datatype, and BitsPerElement {b} is not 8, 16 or 32"
            )),
        };
    };
    let kind = if t.contains("float") || t.contains("real") {
        "float"
    } else if t.contains("unsigned") {
        "unsigned"
    } else if t.contains("signed") || t == "integer" || t == "int" {
        "signed"
    } else {
        return Err(format!(
            "expected 'unsigned integer', 'signed integer' or 'float', got '{t}'"
        ));
    };
    let bits = match (bits, kind) {
        (Some(b), _) => b,
        (None, "float") => 32,
        (None, _) => return Err(format!("'{t}' needs BitsPerElement (8, 16 or 32)")),
    };
    match (kind, bits) {
        ("unsigned", 8) => Ok(DType::U8),
        ("unsigned", 16) => Ok(DType::U16),
        ("unsigned", 32) => Ok(DType::U32),
        ("signed", 8) => Ok(DType::I8),
        ("signed", 16) => Ok(DType::I16),
        ("signed", 32) => Ok(DType::I32),
        ("float", 32) => Ok(DType::F32),
        ("float", 64) => Ok(DType::F64),
        _ => Err(format!("'{t}' with BitsPerElement {bits} is not supported")),
    }
}

/// The voxel type of a `.pcr` `Format` code (see the module doc).
fn pcr_dtype(code: i64) -> Option<DType> {
    match code {
        1 | 3 => Some(DType::U8),
        5 => Some(DType::U16),
        10 => Some(DType::F32),
        _ => None,
    }
}

fn mapped(info: VolumeInfo, data: PathBuf, offset: u64, endian: Endian) -> Source {
    Source {
        info,
        payload: Payload::Mapped {
            path: data,
            offset,
            endian,
        },
    }
}

/// An INI-like header: `[section]` lines, `key = value` or `key=value` lines, `{block}`
/// lines (VGStudio) that only group sections, `;`/`#` comments. Section and key names
/// compare without case; the first occurrence wins.
#[derive(Debug, Default)]
pub(super) struct Ini {
    entries: Vec<(String, String, String)>,
}

impl Ini {
    pub(super) fn parse(text: &str) -> Ini {
        let mut ini = Ini::default();
        let mut section = String::new();
        for line in text.lines() {
            let line = line.trim_start_matches('\u{feff}').trim();
            if line.is_empty() || line.starts_with(';') || line.starts_with('#') {
                continue;
            }
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                section = name.trim().to_ascii_lowercase();
            } else if line.starts_with('{') && line.ends_with('}') {
                // A VGStudio block: its sections follow.
                section.clear();
            } else if let Some((k, v)) = line.split_once('=') {
                ini.entries.push((
                    section.clone(),
                    k.trim().to_ascii_lowercase(),
                    v.trim().to_string(),
                ));
            }
        }
        ini
    }

    pub(super) fn get(&self, section: &str, key: &str) -> Option<&str> {
        self.entries
            .iter()
            .find(|(s, k, _)| s.eq_ignore_ascii_case(section) && k.eq_ignore_ascii_case(key))
            .map(|(_, _, v)| v.as_str())
    }

    /// The first `key` in any section, with the section's name.
    fn find_key(&self, key: &str) -> Option<(&str, &str)> {
        self.entries
            .iter()
            .find(|(_, k, _)| k.eq_ignore_ascii_case(key))
            .map(|(s, _, v)| (s.as_str(), v.as_str()))
    }

    pub(super) fn require(
        &self,
        path: &Path,
        section: &str,
        key: &str,
    ) -> Result<&str, VolumeError> {
        self.get(section, key).ok_or_else(|| {
            VolumeError::field(
                path,
                &format!("[{section}] {key}"),
                "missing from the header",
            )
        })
    }
}

pub(super) fn read_header(path: &Path) -> Result<String, VolumeError> {
    let len = std::fs::metadata(path)
        .map_err(|e| VolumeError::io(path, e))?
        .len();
    if len > MAX_HEADER_BYTES {
        return Err(VolumeError::format(
            path,
            format!("{len} bytes is too large for a text header (at most {MAX_HEADER_BYTES})"),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| VolumeError::io(path, e))?;
    // Scanner PCs write Latin-1 or UTF-8; only ASCII keys and numbers matter here.
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

fn parse_floats(s: &str) -> Option<Vec<f64>> {
    s.split_whitespace()
        .map(|t| t.parse::<f64>().ok())
        .collect()
}

pub(super) fn parse_u64(path: &Path, field: &str, s: &str) -> Result<u64, VolumeError> {
    match s.trim().parse::<u64>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(VolumeError::field(
            path,
            field,
            format!("expected a positive integer, got '{s}'"),
        )),
    }
}

pub(super) fn parse_u64_or_zero(path: &Path, field: &str, s: &str) -> Result<u64, VolumeError> {
    s.trim().parse::<u64>().map_err(|_| {
        VolumeError::field(
            path,
            field,
            format!("expected a byte count (integer ≥ 0), got '{s}'"),
        )
    })
}

pub(super) fn parse_positive(path: &Path, field: &str, s: &str) -> Result<f64, VolumeError> {
    match s.trim().parse::<f64>() {
        Ok(v) if positive(v) => Ok(v),
        _ => Err(VolumeError::field(
            path,
            field,
            format!("expected a positive number, got '{s}'"),
        )),
    }
}

fn parse_dims(path: &Path, field: &str, s: &str) -> Result<[u64; 3], VolumeError> {
    let parsed: Option<Vec<u64>> = s.split_whitespace().map(|t| t.parse().ok()).collect();
    match parsed.as_deref() {
        Some(&[x, y, z]) if x > 0 && y > 0 && z > 0 => Ok([x, y, z]),
        _ => Err(VolumeError::field(
            path,
            field,
            format!("expected three positive integers X Y Z, got '{s}'"),
        )),
    }
}

fn header_dir(header: &Path) -> &Path {
    header.parent().unwrap_or(Path::new("."))
}

/// The last component of a path written on any system (`C:\scans\a.vol` → `a.vol`).
fn base_name(name: &str) -> &str {
    name.rsplit(['/', '\\']).next().unwrap_or(name)
}

/// Where a data file named in a header may be: as named (relative to the header's folder),
/// then its last component beside the header.
fn named_candidates(header: &Path, name: &str) -> Vec<PathBuf> {
    let dir = header_dir(header);
    let name = name.trim();
    let mut c = vec![dir.join(name)];
    let beside = dir.join(base_name(name));
    if beside != c[0] {
        c.push(beside);
    }
    c
}

fn find_data(header: &Path, field: &str, candidates: &[PathBuf]) -> Result<PathBuf, VolumeError> {
    if let Some(found) = candidates.iter().find(|c| c.is_file()) {
        return Ok(found.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|c| c.display().to_string()).collect();
    Err(VolumeError::field(
        header,
        field,
        format!("data file not found: looked for {}", looked.join(" and ")),
    ))
}

/// Refuses a data file too short for the header, naming both.
fn check_data_len(
    header: &Path,
    data: &Path,
    offset: u64,
    info: &VolumeInfo,
) -> Result<(), VolumeError> {
    let len = std::fs::metadata(data)
        .map_err(|e| VolumeError::io(data, e))?
        .len();
    let need = info.byte_len();
    if len < offset.saturating_add(need) {
        let [x, y, z] = info.dims;
        return Err(VolumeError::Truncated {
            path: data.to_path_buf(),
            expected: need,
            found: len.saturating_sub(offset),
            at: format!(
                " from offset {offset} ({x}×{y}×{z} {} as {} says)",
                info.dtype,
                header.display()
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ini_reads_blocks_sections_and_both_spacings_case_free_first_wins() {
        let text = "\u{feff}{volume1}\n[representation]\nsize = 1 2 3\n[file1]\n\
                    SkipHeader = 64\r\nName = a b.vol\n; comment = no\n# also = no\n\
                    {volumeprimitive12}\n[Geometry]\nresolution=0.5\n[file1]\nName = second.vol\n\
                    no equals sign here\n[VolumeData]\nVOL_File=S:\\x=y\\z.vol\n";
        let ini = Ini::parse(text);
        assert_eq!(ini.get("file1", "skipheader"), Some("64"));
        assert_eq!(ini.get("FILE1", "Name"), Some("a b.vol"));
        assert_eq!(ini.get("representation", "size"), Some("1 2 3"));
        assert_eq!(ini.get("geometry", "Resolution"), Some("0.5"));
        assert_eq!(ini.get("file1", "size"), None);
        assert_eq!(ini.get("", "comment"), None);
        assert_eq!(ini.get("file1", "; comment"), None);
        // A value may hold '=' itself: only the first one splits.
        assert_eq!(ini.get("VolumeData", "VOL_File"), Some("S:\\x=y\\z.vol"));
        assert_eq!(ini.find_key("resolution"), Some(("geometry", "0.5")));
    }

    #[test]
    fn vgi_types_follow_datatype_and_bits_with_the_sources_defaults() {
        use DType::*;
        let cases: [(Option<&str>, Option<u64>, DType); 12] = [
            (Some("unsigned integer"), Some(8), U8),
            (Some("unsigned integer"), Some(16), U16),
            (Some("Unsigned Integer"), Some(32), U32),
            (Some("signed integer"), Some(8), I8),
            (Some("signed integer"), Some(16), I16),
            (Some("integer"), Some(32), I32),
            (Some("float"), Some(32), F32),
            (Some("float"), Some(64), F64),
            (Some("float"), None, F32),
            (None, Some(8), U8),
            (None, Some(16), U16),
            (None, None, F32),
        ];
        for (t, b, want) in cases {
            assert_eq!(vgi_dtype(t, b), Ok(want), "{t:?} {b:?}");
        }
        assert_eq!(vgi_dtype(None, Some(32)), Ok(F32));
        for (t, b) in [
            (Some("float"), Some(16)),
            (Some("unsigned integer"), Some(64)),
            (Some("unsigned integer"), None),
            (Some("rgba"), Some(32)),
            (None, Some(12)),
        ] {
            assert!(vgi_dtype(t, b).is_err(), "{t:?} {b:?}");
        }
    }

    #[test]
    fn pcr_format_codes_map_to_the_documented_types_only() {
        assert_eq!(pcr_dtype(1), Some(DType::U8));
        assert_eq!(pcr_dtype(3), Some(DType::U8));
        assert_eq!(pcr_dtype(5), Some(DType::U16));
        assert_eq!(pcr_dtype(10), Some(DType::F32));
        for code in [-1, 0, 2, 4, 6, 7, 8, 9, 11, 100] {
            assert_eq!(pcr_dtype(code), None, "{code}");
        }
    }

    #[test]
    fn dims_need_three_positive_integers() {
        let p = Path::new("h.vgi");
        assert_eq!(parse_dims(p, "Size", " 7  5 13 ").unwrap(), [7, 5, 13]);
        for bad in [
            "7 five 13",
            "7 5",
            "7 5 13 1",
            "7 0 13",
            "7 -5 13",
            "",
            "7.5 5 13",
        ] {
            let e = parse_dims(p, "[file1] Size", bad).unwrap_err().to_string();
            assert!(e.contains("h.vgi") && e.contains("[file1] Size"), "{e}");
        }
    }

    #[test]
    fn data_names_resolve_beside_the_header_whatever_system_wrote_them() {
        assert_eq!(base_name("S:\\CT_DATA\\a b\\scan.vol"), "scan.vol");
        assert_eq!(base_name("/data/x/scan.vol"), "scan.vol");
        assert_eq!(base_name("scan.vol"), "scan.vol");
        let h = Path::new("/d/h.pcr");
        assert_eq!(
            named_candidates(h, "S:\\CT\\scan.vol"),
            [
                PathBuf::from("/d/S:\\CT\\scan.vol"),
                PathBuf::from("/d/scan.vol")
            ]
        );
        assert_eq!(
            named_candidates(h, "scan.vol"),
            [PathBuf::from("/d/scan.vol")]
        );
        assert_eq!(
            named_candidates(h, "sub/scan.vol"),
            [
                PathBuf::from("/d/sub/scan.vol"),
                PathBuf::from("/d/scan.vol")
            ]
        );
    }
}
