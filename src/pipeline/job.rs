//! A job's work folder (issue 6: `--work-dir`, `--resume`).
//!
//! The folder holds `manifest.json` — the ctmesh version, the checkpoint format, a
//! fingerprint of the input and every parameter that shapes the result — and one folder of
//! checkpoint units per phase ([`super::checkpoint`]). A resume is accepted only when the
//! manifest it would write equals the one found; otherwise it is refused with the first
//! difference named. Without `--work-dir` a temporary folder is used for what must spill
//! (mesh pieces) and removed at the end; nothing is checkpointed then.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use xxhash_rust::xxh3::xxh3_64;

use super::checkpoint::{CheckpointError, FORMAT_VERSION, UnitStore, write_atomic};
use crate::volume::VolumeInfo;

pub const MANIFEST: &str = "manifest.json";

/// Errors of the work folder. Each names the flag and the folder.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("--work-dir {}: {message}", path.display())]
    WorkDir { path: PathBuf, message: String },
    #[error("--resume: {message}")]
    Refused { message: String },
    /// Holds its cause in the message, so it is not also the source (see
    /// [`CheckpointError`]).
    #[error("--work-dir: {0}")]
    Checkpoint(CheckpointError),
}

impl From<CheckpointError> for JobError {
    fn from(e: CheckpointError) -> Self {
        JobError::Checkpoint(e)
    }
}

/// What identifies an input: its header values and a hash of all its voxel bytes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fingerprint {
    pub dims: [u64; 3],
    pub dtype: String,
    pub spacing: [f64; 3],
    pub origin: [f64; 3],
    pub bytes: u64,
    /// xxh3-64 over the xxh3-64 of each 64 MiB chunk, in order (hex).
    pub xxh3: String,
}

impl Fingerprint {
    /// Hashes `data` (the volume's voxel bytes, mapped) in parallel chunks on `pool`.
    pub fn of(info: &VolumeInfo, data: &[u8], pool: &rayon::ThreadPool) -> Fingerprint {
        Fingerprint {
            dims: info.dims,
            dtype: info.dtype.name().to_string(),
            spacing: info.spacing,
            origin: info.origin,
            bytes: data.len() as u64,
            xxh3: format!("{:016x}", chunked_hash(data, 64 << 20, pool)),
        }
    }
}

/// xxh3-64 over the xxh3-64 of each `chunk` bytes of `data`, in order, the chunks hashed
/// in parallel on `pool`.
fn chunked_hash(data: &[u8], chunk: usize, pool: &rayon::ThreadPool) -> u64 {
    let sums: Vec<u8> = pool.install(|| {
        data.par_chunks(chunk)
            .map(|c| xxh3_64(c).to_le_bytes())
            .collect::<Vec<_>>()
            .concat()
    });
    xxh3_64(&sums)
}

/// Which job a work folder holds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    pub ctmesh: String,
    pub checkpoint_format: u32,
    pub input: Fingerprint,
    /// Flag → value, for every flag that changes the result (not outputs, threads, progress).
    pub parameters: BTreeMap<String, String>,
}

impl Manifest {
    pub fn new(input: Fingerprint, parameters: BTreeMap<String, String>) -> Manifest {
        Manifest {
            ctmesh: env!("CARGO_PKG_VERSION").to_string(),
            checkpoint_format: FORMAT_VERSION,
            input,
            parameters,
        }
    }

    /// Why a job with manifest `self` cannot go on as `now`, if it cannot.
    pub fn difference(&self, now: &Manifest, dir: &Path) -> Option<String> {
        let dir = dir.display();
        if self.ctmesh != now.ctmesh || self.checkpoint_format != now.checkpoint_format {
            return Some(format!(
                "the job in {dir} was started by ctmesh {} (checkpoint format {}), this is ctmesh {} (format {}); start a new job in another folder",
                self.ctmesh, self.checkpoint_format, now.ctmesh, now.checkpoint_format
            ));
        }
        if self.input != now.input {
            let what = if self.input.dims != now.input.dims {
                format!("dims {:?}, not {:?}", self.input.dims, now.input.dims)
            } else if self.input.dtype != now.input.dtype {
                format!("dtype {}, not {}", self.input.dtype, now.input.dtype)
            } else if self.input.spacing != now.input.spacing
                || self.input.origin != now.input.origin
            {
                "another spacing or origin".to_string()
            } else {
                "other voxel values (content hash differs)".to_string()
            };
            return Some(format!(
                "the input is not the volume the job in {dir} was started on: that one had {what}"
            ));
        }
        let keys: std::collections::BTreeSet<&String> = self
            .parameters
            .keys()
            .chain(now.parameters.keys())
            .collect();
        for k in keys {
            let (a, b) = (self.parameters.get(k), now.parameters.get(k));
            if a != b {
                let show = |v: Option<&String>| v.map_or("(not given)".to_string(), |s| s.clone());
                return Some(format!(
                    "the job in {dir} was started with {k} {}, not {}; drop --resume or use another --work-dir",
                    show(a),
                    show(b)
                ));
            }
        }
        None
    }
}

/// The folder of one job.
pub struct WorkDir {
    root: PathBuf,
    /// Checkpoints are kept (a `--work-dir` was given).
    persistent: bool,
    _temp: Option<tempfile::TempDir>,
    /// The job folder's [`LOCK`], held while this process works on it.
    _lock: Option<std::fs::File>,
}

/// The file of a job folder that a process holds an exclusive lock on (`flock`, released
/// when the process ends, however it ends): a second process on the same folder is refused
/// before it reads or removes anything.
pub const LOCK: &str = "lock";

/// Takes the job folder's lock, or says who holds it.
fn lock(dir: &Path) -> Result<std::fs::File, JobError> {
    let path = dir.join(LOCK);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| dir_error(dir, format!("cannot open its {LOCK} file: {e}")))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(dir_error(
            dir,
            format!(
                "another ctmesh process is working on this job ({} is locked); wait for it to end or use another folder",
                path.display()
            ),
        )),
        Err(std::fs::TryLockError::Error(e)) => Err(dir_error(
            dir,
            format!("cannot lock {}: {e}", path.display()),
        )),
    }
}

fn dir_error(path: &Path, message: impl Into<String>) -> JobError {
    JobError::WorkDir {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl WorkDir {
    /// A temporary folder for spilling, removed when dropped; no checkpoints.
    pub fn temporary() -> Result<WorkDir, JobError> {
        let t = tempfile::Builder::new()
            .prefix("ctmesh-job.")
            .tempdir()
            .map_err(|e| {
                dir_error(
                    &std::env::temp_dir(),
                    format!("cannot create a temporary work folder: {e}"),
                )
            })?;
        Ok(WorkDir {
            root: t.path().to_path_buf(),
            persistent: false,
            _temp: Some(t),
            _lock: None,
        })
    }

    /// A job's folder. A new job needs an empty or absent folder; `resume` needs a folder
    /// whose manifest equals `manifest`.
    pub fn open(dir: &Path, resume: bool, manifest: &Manifest) -> Result<WorkDir, JobError> {
        let mpath = dir.join(MANIFEST);
        let held;
        if resume {
            // Before anything is read or removed: a unit half-written by a live process is
            // not a leftover.
            held = if dir.is_dir() { Some(lock(dir)?) } else { None };
            let text = std::fs::read_to_string(&mpath).map_err(|_| JobError::Refused {
                message: format!(
                    "{} holds no ctmesh job (no {MANIFEST}); start one without --resume",
                    dir.display()
                ),
            })?;
            let found: Manifest = serde_json::from_str(&text).map_err(|e| JobError::Refused {
                message: format!("{}: not a ctmesh job manifest: {e}", mpath.display()),
            })?;
            if let Some(why) = found.difference(manifest, dir) {
                return Err(JobError::Refused { message: why });
            }
            remove_partial_units(dir);
        } else {
            if dir.exists() {
                if !dir.is_dir() {
                    return Err(dir_error(dir, "exists and is not a folder"));
                }
                if mpath.exists() {
                    return Err(dir_error(
                        dir,
                        "holds a job already; pass --resume to go on with it, or choose another folder",
                    ));
                }
                let mut entries =
                    std::fs::read_dir(dir).map_err(|e| dir_error(dir, e.to_string()))?;
                if entries.next().is_some() {
                    return Err(dir_error(
                        dir,
                        "is not empty and holds no ctmesh job; choose an empty or new folder",
                    ));
                }
            } else {
                std::fs::create_dir_all(dir)
                    .map_err(|e| dir_error(dir, format!("cannot create it: {e}")))?;
            }
            held = Some(lock(dir)?);
            let mut text = serde_json::to_string_pretty(manifest)
                .map_err(|e| dir_error(dir, e.to_string()))?;
            text.push('\n');
            write_atomic(&mpath, text.as_bytes())?;
        }
        Ok(WorkDir {
            root: dir.to_path_buf(),
            persistent: true,
            _temp: None,
            _lock: held,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn is_persistent(&self) -> bool {
        self.persistent
    }

    /// The checkpoint units of `stage`, if this job keeps checkpoints.
    pub fn checkpoints(&self, stage: &str) -> Result<Option<UnitStore>, JobError> {
        if !self.persistent {
            return Ok(None);
        }
        Ok(Some(UnitStore::open(&self.root, stage)?))
    }

    /// The folder for scratch arrays ([`crate::pipeline::spill::Spill`]): rebuilt by
    /// every run, never resumed from.
    pub fn scratch(&self) -> PathBuf {
        self.root.join("scratch")
    }

    /// Units of `stage` that must go to disk whether or not the job keeps checkpoints.
    pub fn spill(&self, stage: &str) -> Result<UnitStore, JobError> {
        Ok(UnitStore::open(&self.root, stage)?)
    }
}

/// Removes what a killed run left half-written: the temporary files of units being saved
/// (`STAGE/.unit.*.part`) and the scratch arrays, which every run makes anew.
fn remove_partial_units(root: &Path) {
    let Ok(stages) = std::fs::read_dir(root) else {
        return;
    };
    for stage in stages.flatten() {
        if stage.file_name() == "scratch" {
            let _ = std::fs::remove_dir_all(stage.path());
            continue;
        }
        let Ok(files) = std::fs::read_dir(stage.path()) else {
            continue;
        };
        for f in files.flatten() {
            let name = f.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(".unit.") && name.ends_with(".part") {
                let _ = std::fs::remove_file(f.path());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(lambda: &str, hash: &str) -> Manifest {
        let mut p = BTreeMap::new();
        p.insert("--lambda".to_string(), lambda.to_string());
        p.insert("--brick".to_string(), "128,128,128".to_string());
        Manifest::new(
            Fingerprint {
                dims: [4, 4, 4],
                dtype: "u16".into(),
                spacing: [1.0; 3],
                origin: [0.0; 3],
                bytes: 128,
                xxh3: hash.into(),
            },
            p,
        )
    }

    #[test]
    fn a_new_job_writes_its_manifest_and_a_resume_must_match_it() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("job");
        let m = manifest("1", "ab");
        assert!(
            WorkDir::open(&dir, true, &m).is_err(),
            "nothing to resume yet"
        );
        WorkDir::open(&dir, false, &m).unwrap();
        // Starting again over it is refused; resuming it is fine.
        let e = WorkDir::open(&dir, false, &m).err().unwrap().to_string();
        assert!(e.contains("holds a job already"), "{e}");
        WorkDir::open(&dir, true, &m).unwrap();
        let e = WorkDir::open(&dir, true, &manifest("2", "ab"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.starts_with("--resume: "), "{e}");
        assert!(e.contains("--lambda 1, not 2"), "{e}");
        let e = WorkDir::open(&dir, true, &manifest("1", "cd"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("content hash differs"), "{e}");
    }

    #[test]
    fn a_resume_removes_half_written_units_and_old_scratch_but_keeps_the_units() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("job");
        let m = manifest("1", "ab");
        let w = WorkDir::open(&dir, false, &m).unwrap();
        let store = w.checkpoints("edges").unwrap().unwrap();
        store.save(3, &7u64).unwrap();
        let half = dir.join("edges").join(".unit.x1y2.part");
        std::fs::write(&half, b"half").unwrap();
        std::fs::create_dir_all(w.scratch()).unwrap();
        std::fs::write(w.scratch().join("points"), b"old").unwrap();
        drop(w);
        let w = WorkDir::open(&dir, true, &m).unwrap();
        assert!(!half.exists() && !w.scratch().exists());
        let store = w.checkpoints("edges").unwrap().unwrap();
        assert_eq!(store.load::<u64>(3).unwrap().unwrap(), 7);
    }

    #[test]
    fn a_job_folder_in_use_is_refused_and_its_half_written_units_are_left_alone() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("job");
        let m = manifest("1", "ab");
        let first = WorkDir::open(&dir, false, &m).unwrap();
        std::fs::create_dir_all(dir.join("edges")).unwrap();
        let half = dir.join("edges").join(".unit.x1y2.part");
        std::fs::write(&half, b"being written").unwrap();
        // A second opening (another process, as far as the lock is concerned) is refused
        // before it removes anything, with or without --resume.
        let e = WorkDir::open(&dir, true, &m).err().unwrap().to_string();
        assert!(
            e.starts_with("--work-dir ") && e.contains("another ctmesh process"),
            "{e}"
        );
        assert!(half.exists());
        let e = WorkDir::open(&dir, false, &m).err().unwrap().to_string();
        assert!(e.contains("holds a job already"), "{e}");
        // Once the first is done (or dead), the job resumes.
        drop(first);
        WorkDir::open(&dir, true, &m).unwrap();
        assert!(!half.exists());
    }

    #[test]
    fn a_folder_with_other_files_is_not_taken() {
        let t = tempfile::tempdir().unwrap();
        std::fs::write(t.path().join("notes.txt"), "mine").unwrap();
        let e = WorkDir::open(t.path(), false, &manifest("1", "ab"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("is not empty"), "{e}");
    }

    #[test]
    fn the_fingerprint_sees_one_changed_byte_and_not_the_thread_count() {
        let mut data: Vec<u8> = (0..300_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let p1 = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let p3 = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        // Small chunks, so that the threads really split the data.
        let a = chunked_hash(&data, 4096, &p1);
        assert_eq!(a, chunked_hash(&data, 4096, &p3));
        assert_ne!(
            a,
            chunked_hash(&data, 8192, &p1),
            "the chunking is part of the hash"
        );
        data[123_456] ^= 1;
        assert_ne!(a, chunked_hash(&data, 4096, &p3));
        // The fingerprint is this hash with the volume's header values.
        let info = VolumeInfo {
            dims: [1000, 100, 3],
            dtype: crate::volume::DType::U8,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        };
        let f = Fingerprint::of(&info, &data, &p3);
        assert_eq!(
            f.xxh3,
            format!("{:016x}", chunked_hash(&data, 64 << 20, &p1))
        );
        assert_eq!((f.bytes, f.dtype.as_str()), (300_000, "u8"));
    }
}
