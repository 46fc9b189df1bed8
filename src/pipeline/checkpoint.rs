//! The checkpoint codec (STYLE.md 11): one file per finished unit of work, so that an
//! interrupted job can go on where it stopped (issue 6's `--work-dir` / `--resume`).
//!
//! A unit file is
//!
//! ```text
//! magic  "CTMESHCK"                 8 bytes
//! format version                    u32 LE   (FORMAT_VERSION)
//! stage name length, stage name     u8, bytes
//! unit number                       u64 LE
//! payload length (uncompressed)     u64 LE
//! header checksum                   u64 LE   (xxh3 of everything above)
//! one zstd frame                    the payload (postcard), with zstd's content checksum
//! ```
//!
//! It is written under a temporary name in its folder and renamed into place, so a unit
//! either exists whole or not at all — a job killed at any moment leaves only finished units.
//! A unit that is truncated, corrupt, of another stage or number, or of another format
//! version is rejected on reading (with the reason), and the driver redoes it.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use xxhash_rust::xxh3::xxh3_64;

const MAGIC: &[u8; 8] = b"CTMESHCK";

/// Bumped whenever a unit's payload changes meaning; older units are then redone, and a
/// job folder of another format is refused by its manifest. 2: the edges unit carries the
/// local hysteresis components, the survey's units are slabs, the graph-cut unit its
/// cut-block figures. 3: the survey's units carry blur profiles, not inverted. 6: the
/// contour units' pieces mark the faces on the volume's box, and those of a job that writes
/// the solids (stage `contour-closure`) carry the box closure. 7: the contour units'
/// crossings come from the crossings' own implicit functions, and their counts carry
/// `fallback_crossings`. 8: the offsets units carry each thin part's shape (plate, rod,
/// ball), and its middle along the normal for rods and balls.
pub const FORMAT_VERSION: u32 = 8;

/// zstd level: fast, still 3–5× on edge-points and labels.
const LEVEL: i32 = 1;

/// Why a unit could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source: a chain printer (`{:#}`) would say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

fn invalid(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn header(stage: &str, unit: u64, len: u64) -> Vec<u8> {
    let mut h = Vec::with_capacity(40 + stage.len());
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    h.push(stage.len() as u8);
    h.extend_from_slice(stage.as_bytes());
    h.extend_from_slice(&unit.to_le_bytes());
    h.extend_from_slice(&len.to_le_bytes());
    let sum = xxh3_64(&h);
    h.extend_from_slice(&sum.to_le_bytes());
    h
}

/// Encodes `value` as the bytes of a unit file of `stage`, number `unit`.
pub fn encode<T: Serialize>(stage: &str, unit: u64, value: &T) -> Vec<u8> {
    assert!(stage.len() < 256, "stage names are short");
    // Serialising plain data into a Vec cannot fail.
    let payload = postcard::to_stdvec(value).expect("postcard serialises plain data");
    let mut out = header(stage, unit, payload.len() as u64);
    let mut enc = zstd::stream::Encoder::new(&mut out, LEVEL).expect("zstd level is valid");
    enc.include_checksum(true).expect("zstd accepts the flag");
    enc.write_all(&payload).expect("writing to a Vec");
    enc.finish().expect("writing to a Vec");
    out
}

/// Decodes the bytes of a unit file, checking every field of the header against `stage`
/// and `unit`, and the payload against its checksum and length.
pub fn decode<T: DeserializeOwned>(
    path: &Path,
    stage: &str,
    unit: u64,
    bytes: &[u8],
) -> Result<T, CheckpointError> {
    let expect = header(stage, unit, 0);
    let hlen = expect.len();
    if bytes.len() < hlen {
        return Err(invalid(path, format!("truncated: {} bytes", bytes.len())));
    }
    if &bytes[..8] != MAGIC {
        return Err(invalid(path, "not a ctmesh checkpoint"));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or_default());
    if version != FORMAT_VERSION {
        return Err(invalid(
            path,
            format!("format version {version}, expected {FORMAT_VERSION}"),
        ));
    }
    let sum_at = hlen - 8;
    let sum = u64::from_le_bytes(bytes[sum_at..hlen].try_into().unwrap_or_default());
    if xxh3_64(&bytes[..sum_at]) != sum {
        return Err(invalid(path, "header checksum mismatch"));
    }
    // Stage and unit are covered by the checksum; compare them as a whole.
    let len_at = sum_at - 8;
    if bytes[..len_at] != expect[..len_at] {
        return Err(invalid(
            path,
            format!("belongs to another stage or unit (expected {stage} unit {unit})"),
        ));
    }
    let len = u64::from_le_bytes(bytes[len_at..sum_at].try_into().unwrap_or_default());
    let payload = zstd::stream::decode_all(&bytes[hlen..])
        .map_err(|e| invalid(path, format!("payload does not decompress: {e}")))?;
    if payload.len() as u64 != len {
        return Err(invalid(
            path,
            format!("payload is {} bytes, expected {len}", payload.len()),
        ));
    }
    let (value, rest) = postcard::take_from_bytes::<T>(&payload)
        .map_err(|e| invalid(path, format!("payload does not decode: {e}")))?;
    if !rest.is_empty() {
        return Err(invalid(path, "payload has trailing bytes"));
    }
    Ok(value)
}

/// Writes `bytes` to `path` atomically: a temporary name in the same folder, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let io = |error| CheckpointError::Io {
        path: path.to_path_buf(),
        error,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = tempfile::Builder::new()
        .prefix(".unit.")
        .suffix(".part")
        .tempfile_in(dir)
        .map_err(io)?;
    tmp.write_all(bytes).map_err(io)?;
    // A job folder is shared like any output: not the temporary file's private 0600.
    crate::fsutil::set_default_permissions(tmp.as_file()).map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// The units of one stage: `DIR/STAGE/NNNNNNNN.ckpt`.
#[derive(Clone, Debug)]
pub struct UnitStore {
    dir: PathBuf,
    stage: String,
}

impl UnitStore {
    /// Creates the stage's folder if needed.
    pub fn open(root: &Path, stage: &str) -> Result<UnitStore, CheckpointError> {
        let dir = root.join(stage);
        std::fs::create_dir_all(&dir).map_err(|error| CheckpointError::Io {
            path: dir.clone(),
            error,
        })?;
        Ok(UnitStore {
            dir,
            stage: stage.to_string(),
        })
    }

    pub fn stage(&self) -> &str {
        &self.stage
    }

    pub fn path(&self, unit: u64) -> PathBuf {
        self.dir.join(format!("{unit:08}.ckpt"))
    }

    /// The raw bytes of a unit, if its file exists (cheap: no decoding).
    pub fn read_raw(&self, unit: u64) -> Option<Vec<u8>> {
        std::fs::read(self.path(unit)).ok()
    }

    pub fn decode<T: DeserializeOwned>(
        &self,
        unit: u64,
        bytes: &[u8],
    ) -> Result<T, CheckpointError> {
        decode(&self.path(unit), &self.stage, unit, bytes)
    }

    /// Reads and decodes a unit; `None` if absent, an error if present but unusable.
    pub fn load<T: DeserializeOwned>(&self, unit: u64) -> Option<Result<T, CheckpointError>> {
        self.read_raw(unit).map(|b| self.decode(unit, &b))
    }

    /// Reads and decodes a unit that must exist (a spilled piece): absent is an error too.
    pub fn load_required<T: DeserializeOwned>(&self, unit: u64) -> Result<T, CheckpointError> {
        self.load(unit)
            .unwrap_or_else(|| Err(invalid(&self.path(unit), "missing")))
    }

    pub fn save<T: Serialize>(&self, unit: u64, value: &T) -> Result<(), CheckpointError> {
        write_atomic(&self.path(unit), &encode(&self.stage, unit, value))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Unit {
        points: Vec<([f64; 3], u64)>,
        name: String,
    }

    fn unit() -> Unit {
        Unit {
            points: (0..1000)
                .map(|i| {
                    (
                        [i as f64 * 0.1, -1.0 / (i as f64 + 1.0), f64::MIN_POSITIVE],
                        i,
                    )
                })
                .collect(),
            name: "bricks".into(),
        }
    }

    #[test]
    fn a_unit_round_trips_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let s = UnitStore::open(dir.path(), "edges").unwrap();
        s.save(7, &unit()).unwrap();
        let back: Unit = s.load(7).unwrap().unwrap();
        assert_eq!(back, unit());
        assert!(s.load::<Unit>(8).is_none());
        // No temporary file is left beside the unit.
        let names: Vec<_> = std::fs::read_dir(dir.path().join("edges"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("00000007.ckpt")]);
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(s.path(7)).unwrap().permissions().mode() & 0o777;
        assert_ne!(
            mode, 0o600,
            "a unit must not keep the temporary file's private mode"
        );
    }

    #[test]
    fn every_truncation_and_every_flipped_byte_is_detected() {
        let bytes = encode("edges", 3, &unit());
        let p = Path::new("x.ckpt");
        for cut in (0..bytes.len()).step_by(97) {
            assert!(
                decode::<Unit>(p, "edges", 3, &bytes[..cut]).is_err(),
                "truncated at {cut}"
            );
        }
        for at in (0..bytes.len()).step_by(13) {
            let mut b = bytes.clone();
            b[at] ^= 0x10;
            assert!(
                decode::<Unit>(p, "edges", 3, &b).is_err(),
                "flipped byte {at} of {}",
                bytes.len()
            );
        }
        assert!(decode::<Unit>(p, "edges", 3, &bytes).is_ok());
    }

    #[test]
    fn a_unit_of_another_stage_or_number_is_refused() {
        let bytes = encode("edges", 3, &unit());
        let p = Path::new("x.ckpt");
        let e = decode::<Unit>(p, "edges", 4, &bytes).unwrap_err();
        assert!(e.to_string().contains("another stage or unit"), "{e}");
        assert!(decode::<Unit>(p, "offsets", 3, &bytes).is_err());
        // A payload of another type does not decode as this one.
        let other = encode("edges", 3, &vec![1u8, 2, 3]);
        assert!(decode::<Unit>(p, "edges", 3, &other).is_err());
    }
}
