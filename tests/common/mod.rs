//! Shared helpers of the end-to-end tests: phantoms with truth, the binary, meshes.
#![allow(dead_code)]

pub mod figures;
pub mod scans;

use std::path::{Path, PathBuf};
use std::process::Command;

use ctmesh::mesh::{Mesh, read_ply};
use ctmesh::phantom::named::{Options, build};
use ctmesh::phantom::{Scene, Truth};
use ctmesh::pipeline::{Driver, Progress};

/// A phantom written to a temporary folder, with its truth.
pub struct Case {
    pub dir: tempfile::TempDir,
    pub volume: PathBuf,
    pub scene: Scene,
    pub flags: Vec<String>,
}

pub fn phantom(name: &str, size: Option<[u64; 3]>, psf: Option<f64>, noise: Option<f64>) -> Case {
    let dir = tempfile::tempdir().unwrap();
    let scene = build(
        name,
        &Options {
            size,
            seed: 7,
            psf,
            noise,
        },
    )
    .unwrap();
    let volume = dir.path().join(format!("{name}.nrrd"));
    let driver = Driver::new(2, Progress::quiet()).unwrap();
    let h = ctmesh::commands::phantom::default_slab_height(&scene);
    ctmesh::commands::phantom::generate(&scene, &volume, &driver, h).unwrap();
    let flags = Truth::of(&scene)
        .flags
        .split_whitespace()
        .map(String::from)
        .collect();
    Case {
        dir,
        volume,
        scene,
        flags,
    }
}

pub fn ctmesh(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ctmesh"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

impl Case {
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Runs `ctmesh extract` on the case with its truth's materials, into `out`.
    pub fn extract(&self, out: &Path, extra: &[&str]) -> (i32, String, String) {
        let mut args: Vec<String> = vec!["extract".into(), self.volume.display().to_string()];
        args.extend(self.flags.iter().cloned());
        args.extend(["-o".into(), out.display().to_string(), "-q".into()]);
        args.extend(extra.iter().map(|s| s.to_string()));
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        ctmesh(&refs)
    }

    pub fn mesh(&self, name: &str, extra: &[&str]) -> Mesh {
        let out = self.path(name);
        let (code, _, err) = self.extract(&out, extra);
        assert_eq!(code, 0, "extract failed: {err}");
        read_ply(&out).unwrap()
    }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Whether an error line says each thing once: split into clauses at ": ", no clause may
/// appear twice (a cause printed by its wrapper and again as the wrapper's source reads
/// `file: cause: cause`). Returns the repeated clause.
pub fn repeated_clause(line: &str) -> Option<String> {
    let clauses: Vec<&str> = line
        .split(": ")
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .collect();
    for (i, c) in clauses.iter().enumerate() {
        if clauses[..i].contains(c) {
            return Some(c.to_string());
        }
    }
    None
}

/// Panics if `line` repeats a clause (see [`repeated_clause`]).
pub fn assert_said_once(line: &str) {
    if let Some(c) = repeated_clause(line) {
        panic!("the error line says '{c}' twice: {line}");
    }
}
