//! The job report (`ctmesh extract … --report DIR`, `ctmesh report MESH.ply`): what a CT user
//! reads off a finished mesh, as `DIR/report.json`, a static `DIR/report.html` and
//! `DIR/components.csv` (`docs/report.md` is the JSON's schema).
//!
//! * [`solids`] — per material its volume (the divergence theorem over its closed surface),
//!   the interface area per material pair, and the closed components (solids with their
//!   cavities: pores, inclusions) with volume, area, bounding box, centroid, equivalent
//!   diameter, sphericity and whether they touch the volume's border;
//! * [`compare`] — where the surface differs from ISO50's on the same volume: the area whose
//!   two materials differ, and the distance between the surfaces;
//! * [`pictures`] — the existing PNG pictures (slices with the mesh and edge-points, the
//!   render, the histogram), encoded for embedding;
//! * [`html`] — the page: one file, no script, readable at a phone's width and in print.
//!
//! Everything here is a pure function of the meshes, the volume's header and the job's
//! figures; running the job, the ISO50 baseline and reading the volume are the commands'
//! ([`crate::commands::report`]).

pub mod compare;
pub mod html;
pub mod pictures;
pub mod solids;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::fsutil::AtomicFile;
use crate::materials::Material;
use crate::phantom::accuracy::Figures;
use crate::pipeline::extract::{EdgeReport, MeshReport};
use crate::pipeline::progress::StageRecord;
use crate::volume::VolumeInfo;
pub use compare::{Comparison, Surface, compare};
pub use pictures::Picture;
pub use solids::{Analysis, Component, VolumeBox, analyse, interface_mesh};

/// Errors of writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source.
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// The mesh the report is about.
#[derive(Clone, Debug, Serialize)]
pub struct MeshSummary {
    /// Where it came from: the job's output, or the PLY read.
    pub source: String,
    pub vertices: usize,
    pub faces: usize,
}

/// The volume's header and box.
#[derive(Clone, Debug, Serialize)]
pub struct VolumeSummary {
    pub path: String,
    pub dims: [u64; 3],
    pub dtype: String,
    pub spacing: [f64; 3],
    pub origin: [f64; 3],
    pub box_min: [f64; 3],
    pub box_max: [f64; 3],
    pub box_volume: f64,
    pub voxel_volume: f64,
}

impl VolumeSummary {
    pub fn of(path: &Path, info: &VolumeInfo) -> VolumeSummary {
        let b = VolumeBox::of(info);
        VolumeSummary {
            path: path.display().to_string(),
            dims: info.dims,
            dtype: info.dtype.name().to_string(),
            spacing: info.spacing,
            origin: info.origin,
            box_min: b.min(),
            box_max: b.max(),
            box_volume: b.volume(),
            voxel_volume: b.voxel_volume(),
        }
    }

    pub fn bounds(&self) -> VolumeBox {
        VolumeBox {
            dims: self.dims,
            origin: self.origin,
            spacing: self.spacing,
        }
    }
}

/// One material's row.
#[derive(Clone, Debug, Serialize)]
pub struct MaterialRow {
    pub index: u8,
    pub name: String,
    /// Its representative value and tolerance (`-m NAME=VALUE±TOL`), when given.
    pub value: Option<f64>,
    pub tol: Option<f64>,
    pub volume: Option<f64>,
    /// Share of the volume's box.
    pub volume_fraction: Option<f64>,
    pub area: f64,
    pub interface_area: f64,
    pub border_area: Option<f64>,
    pub components: usize,
    /// The same material's volume by the ISO50 surface, when compared.
    pub volume_iso50: Option<f64>,
}

/// One material pair's interface.
#[derive(Clone, Debug, Serialize)]
pub struct InterfaceRow {
    pub materials: [String; 2],
    pub indices: [u8; 2],
    pub area: f64,
}

/// One closed component's row.
#[derive(Clone, Debug, Serialize)]
pub struct ComponentRow {
    /// 1, 2, … by decreasing volume.
    pub id: usize,
    pub material: String,
    pub material_index: u8,
    pub volume: f64,
    /// `volume` over a voxel's volume (when the volume is known).
    pub volume_voxels: Option<f64>,
    pub area: f64,
    pub border_area: f64,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    pub centroid: [f64; 3],
    pub equivalent_diameter: f64,
    pub sphericity: Option<f64>,
    pub cavities: usize,
    pub touches_border: Option<bool>,
    /// Material 0's part joined to the outside of the box (a report from a PLY alone).
    pub outside: bool,
}

/// The job that made the mesh, as the driver recorded it.
#[derive(Clone, Debug, Serialize)]
pub struct Job {
    pub input: String,
    pub method: String,
    pub materials: Vec<Material>,
    /// Every setting that shapes the result (the manifest's), flag → value.
    pub parameters: BTreeMap<String, String>,
    pub threads: usize,
    /// Step 1 and Step 2's figures (the edge method only).
    pub edges: Option<EdgeReport>,
    pub mesh: MeshReport,
    /// Wall time and peak resident memory of the whole job, and per stage.
    pub seconds: f64,
    pub peak_rss_bytes: u64,
    pub stages: Vec<StageRecord>,
}

/// The accuracy against a phantom's truth (`--truth`).
#[derive(Clone, Debug, Serialize)]
pub struct Accuracy {
    pub truth: String,
    /// Closed surfaces per material of the truth (the figures' `components` pair mesh with
    /// it).
    pub truth_components: Vec<usize>,
    pub job: Figures,
    pub iso50: Option<Figures>,
}

/// A picture's entry in the JSON (the page embeds the image itself).
#[derive(Clone, Debug, Serialize)]
pub struct PictureInfo {
    pub id: String,
    pub title: String,
    pub caption: String,
    pub width: u32,
    pub height: u32,
}

/// The whole report: what `report.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub ctmesh: String,
    pub title: String,
    pub mesh: MeshSummary,
    pub volume: Option<VolumeSummary>,
    pub materials: Vec<MaterialRow>,
    pub interfaces: Vec<InterfaceRow>,
    pub components: Vec<ComponentRow>,
    pub job: Option<Job>,
    pub iso50: Option<Comparison>,
    /// Why there is no comparison with ISO50, when there is none.
    pub iso50_note: Option<String>,
    pub accuracy: Option<Accuracy>,
    pub pictures: Vec<PictureInfo>,
    pub warnings: Vec<String>,
}

/// `names[j]`, or `material j` past the names given.
pub fn name_of(names: &[String], j: u8) -> String {
    names
        .get(j as usize)
        .cloned()
        .unwrap_or_else(|| format!("material {j}"))
}

impl Report {
    /// The report's body from the analysis of the mesh: materials, interfaces, components.
    /// `names` and `materials` (either may be shorter than the mesh's materials) name
    /// them; the rest of the sections start empty.
    pub fn new(
        title: String,
        mesh: MeshSummary,
        volume: Option<VolumeSummary>,
        names: &[String],
        materials: &[Material],
        a: &Analysis,
    ) -> Report {
        let count = a.materials.len().max(names.len());
        let bounds = volume.as_ref().map(VolumeSummary::bounds);
        let rows = (0..count)
            .map(|j| {
                let t = a.materials.get(j).cloned().unwrap_or_default();
                let m = materials.get(j);
                let volume = if j < a.materials.len() {
                    t.volume
                } else {
                    bounds.map(|_| 0.0)
                };
                MaterialRow {
                    index: j as u8,
                    name: name_of(names, j as u8),
                    value: m.map(|m| m.value),
                    tol: m.map(|m| m.tol),
                    volume,
                    volume_fraction: bounds.and_then(|b| volume.map(|v| v / b.volume())),
                    area: t.area,
                    interface_area: t.interface_area,
                    border_area: bounds.map(|_| t.border_area.unwrap_or(0.0)),
                    components: t.components,
                    volume_iso50: None,
                }
            })
            .collect();
        let interfaces = a
            .interfaces
            .iter()
            .map(|&(x, y, area)| InterfaceRow {
                materials: [name_of(names, x), name_of(names, y)],
                indices: [x, y],
                area,
            })
            .collect();
        let voxel = bounds.map(|b| b.voxel_volume());
        let components = a
            .components
            .iter()
            .enumerate()
            .map(|(i, c)| ComponentRow {
                id: i + 1,
                material: name_of(names, c.material),
                material_index: c.material,
                volume: c.volume,
                volume_voxels: voxel.map(|v| c.volume / v),
                area: c.area,
                border_area: c.border_area,
                bbox_min: c.bbox_min,
                bbox_max: c.bbox_max,
                centroid: c.centroid,
                equivalent_diameter: c.equivalent_diameter(),
                sphericity: c.sphericity(),
                cavities: c.cavities,
                touches_border: c.touches_border,
                outside: c.outside,
            })
            .collect();
        Report {
            ctmesh: crate::VERSION.to_string(),
            title,
            mesh,
            volume,
            materials: rows,
            interfaces,
            components,
            job: None,
            iso50: None,
            iso50_note: None,
            accuracy: None,
            pictures: Vec::new(),
            warnings: a.warnings.clone(),
        }
    }

    /// Adds the comparison with ISO50 and ISO50's volume per material.
    pub fn with_iso50(&mut self, c: Comparison, iso: &Analysis) {
        for row in &mut self.materials {
            row.volume_iso50 = iso
                .materials
                .get(row.index as usize)
                .and_then(|t| t.volume)
                .or(self.volume.as_ref().map(|_| 0.0));
        }
        self.iso50 = Some(c);
    }

    pub fn to_json(&self) -> String {
        // Plain data with string keys: serialising cannot fail.
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// `components.csv`: one row per component, largest first.
    pub fn components_csv(&self) -> String {
        let mut s = String::from(
            "id,material,volume,volume_voxels,area,border_area,bbox_min_x,bbox_min_y,bbox_min_z,bbox_max_x,bbox_max_y,bbox_max_z,centroid_x,centroid_y,centroid_z,equivalent_diameter,sphericity,cavities,touches_border\n",
        );
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
        for c in &self.components {
            let cells: Vec<String> = [
                c.id.to_string(),
                csv_field(&c.material),
                c.volume.to_string(),
                opt(c.volume_voxels),
                c.area.to_string(),
                c.border_area.to_string(),
            ]
            .into_iter()
            .chain(c.bbox_min.iter().map(f64::to_string))
            .chain(c.bbox_max.iter().map(f64::to_string))
            .chain(c.centroid.iter().map(f64::to_string))
            .chain([
                c.equivalent_diameter.to_string(),
                opt(c.sphericity),
                c.cavities.to_string(),
                c.touches_border.map_or(String::new(), |b| b.to_string()),
            ])
            .collect();
            s.push_str(&cells.join(","));
            s.push('\n');
        }
        s
    }
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The three files of a report in `dir`.
pub fn paths(dir: &Path) -> [PathBuf; 3] {
    ["report.json", "report.html", "components.csv"].map(|n| dir.join(n))
}

/// Writes `report.json`, `report.html` and `components.csv` into `dir` (created if
/// absent), each under a temporary name, renamed once all three are complete.
pub fn write(
    dir: &Path,
    report: &Report,
    pictures: &[Picture],
) -> Result<[PathBuf; 3], ReportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |error| ReportError::Io { path, error }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let paths = paths(dir);
    let bodies = [
        report.to_json().into_bytes(),
        html::page(report, pictures).into_bytes(),
        report.components_csv().into_bytes(),
    ];
    let mut files = Vec::with_capacity(3);
    for (p, body) in paths.iter().zip(&bodies) {
        let mut f = AtomicFile::create(p).map_err(io(p))?;
        f.write_all(body).map_err(io(p))?;
        files.push(f);
    }
    for (f, p) in files.into_iter().zip(&paths) {
        f.commit().map_err(io(p))?;
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("air"), "air");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("a\"b"), "\"a\"\"b\"");
    }
}
