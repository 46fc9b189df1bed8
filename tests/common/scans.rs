//! The reconstructed scans of `tests/data/scans` (made by `scripts/simulate-scan.py`) and
//! their list, `fixtures.json`.

use std::path::{Path, PathBuf};

/// One scan: its name, its volume and its truth (file names in [`data`]).
#[derive(serde::Deserialize)]
pub struct Fixture {
    pub name: String,
    pub file: String,
    pub truth: String,
}

/// The folder of the scans.
pub fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/scans")
}

/// Every scan `fixtures.json` lists.
pub fn fixtures() -> Vec<Fixture> {
    let text = std::fs::read_to_string(data().join("fixtures.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}
