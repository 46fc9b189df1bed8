//! How a mesh compares with a scene's analytic truth, as a CT user would judge it: closed
//! components per material, spurious interface area, label accuracy, vertex error. The
//! yardstick of the reconstructed-scan tests (`tests/scans.rs`), and what `ctmesh demo` and
//! a job report with `--truth` print for both methods.
//!
//! Every figure is independent of how the mesh was made: the truth is the scene's exact
//! `material_at` and `distance_to_interface`, the components come from a supersampled
//! voxelisation of the truth.

use super::Scene;
use crate::mesh::{Mesh, check};

/// Distances (voxels) along a face's normal at which its two materials are looked up.
pub const LABEL_REACH: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

/// The figures of one mesh against its truth.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Figures {
    /// Per material: closed surface components in the mesh and in the truth.
    pub components: Vec<(usize, usize)>,
    /// Share of the interface area (outer cap excluded) farther than one voxel from every
    /// true interface.
    pub spurious: f64,
    /// Share of the interface area whose two materials are the truth's in front of and
    /// behind the face, at one of the distances [`LABEL_REACH`] along its normal (within a
    /// voxel, as for the spurious area: placement is the vertex error's business).
    pub label_accuracy: f64,
    /// Median and 95th percentile of the vertices' distances to the nearest true interface
    /// (voxels; vertices on the outer cap excluded).
    pub median: f64,
    pub p95: f64,
    pub faces: usize,
    /// Folded edges ([`crate::mesh::check`]), summed over the materials.
    pub folds: usize,
}

impl Figures {
    /// Sum over materials of `|mesh − truth|` components.
    pub fn component_error(&self) -> usize {
        self.components.iter().map(|(m, t)| m.abs_diff(*t)).sum()
    }

    pub fn row(&self) -> String {
        let comps: Vec<String> = self
            .components
            .iter()
            .map(|(m, t)| format!("{m}/{t}"))
            .collect();
        format!(
            "comps {:<14} spurious {:6.2} %  labels {:6.2} %  median {:.3}  p95 {:.3}  folds {}",
            comps.join(" "),
            100.0 * self.spurious,
            100.0 * self.label_accuracy,
            self.median,
            self.p95,
            self.folds
        )
    }
}

/// A face's centroid, unit normal (from back into front) and area.
pub struct Face {
    pub centroid: [f64; 3],
    pub normal: [f64; 3],
    pub area: f64,
}

/// Face `k` of `mesh`; `None` for a face of zero area.
pub fn face(mesh: &Mesh, k: usize) -> Option<Face> {
    let v = mesh.faces[k].map(|i| mesh.vertices[i as usize].map(f64::from));
    let n = crate::geom::triangle_normal(v);
    let len = crate::geom::norm(n);
    (len > 0.0).then(|| Face {
        centroid: std::array::from_fn(|a| (v[0][a] + v[1][a] + v[2][a]) / 3.0),
        normal: n.map(|c| c / len),
        area: 0.5 * len,
    })
}

pub fn inside_volume(scene: &Scene, x: [f64; 3]) -> bool {
    (0..3).all(|a| {
        let lo = scene.origin[a];
        let hi = scene.origin[a] + (scene.size[a] - 1) as f64 * scene.spacing[a];
        x[a] >= lo && x[a] <= hi
    })
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The figures of `mesh` (physical coordinates) against `scene`, whose spacing is taken as
/// the voxel.
pub fn figures(scene: &Scene, mesh: &Mesh, truth_components: &[usize]) -> Figures {
    let voxel = scene.spacing.iter().cloned().fold(f64::INFINITY, f64::min);
    let (mut spurious, mut right, mut total) = (0.0, 0.0, 0.0);
    for k in 0..mesh.faces.len() {
        let Some(Face {
            centroid: c,
            normal: n,
            area,
        }) = face(mesh, k)
        else {
            continue;
        };
        if !inside_volume(scene, c) {
            continue; // the volume's outer cap
        }
        total += area;
        if scene.distance_to_interface(c) > voxel {
            spurious += area;
        }
        let at = |s: f64| scene.material_at(std::array::from_fn(|a| c[a] + s * n[a]));
        let (front, back) = (mesh.front[k] as usize, mesh.back[k] as usize);
        if LABEL_REACH
            .iter()
            .any(|&t| at(t * voxel) == front && at(-t * voxel) == back)
        {
            right += area;
        }
    }
    let mut d: Vec<f64> = mesh
        .vertices
        .iter()
        .map(|v| v.map(f64::from))
        .filter(|&x| inside_volume(scene, x))
        .map(|x| scene.distance_to_interface(x) / voxel)
        .collect();
    let c = check(mesh);
    let components = truth_components
        .iter()
        .enumerate()
        .map(|(j, &t)| (c.material(j as u8).map_or(0, |s| s.components), t))
        .collect();
    Figures {
        components,
        spurious: if total > 0.0 { spurious / total } else { 0.0 },
        label_accuracy: if total > 0.0 { right / total } else { 0.0 },
        median: quantile(&mut d, 0.5),
        p95: quantile(&mut d, 0.95),
        faces: mesh.faces.len(),
        folds: c.folded_edges(),
    }
}

/// Closed surface components per material of the truth, as a mesh of it has them: the
/// scene voxelised at `s` samples per voxel edge over the volume's box, padded by material 0
/// (which surrounds the volume, as the mesh closes every other material at the volume's
/// faces); per 6-connected component of material `j`, the 26-connected components of the
/// rest that touch it — one closed surface each.
pub fn truth_components(scene: &Scene, s: usize) -> Vec<usize> {
    let n: [usize; 3] = std::array::from_fn(|a| scene.size[a] as usize * s + 2);
    let idx = |x: usize, y: usize, z: usize| x + n[0] * (y + n[1] * z);
    let mut label = vec![0u8; n[0] * n[1] * n[2]];
    for z in 1..n[2] - 1 {
        for y in 1..n[1] - 1 {
            for x in 1..n[0] - 1 {
                let p = [x, y, z];
                let pos: [f64; 3] = std::array::from_fn(|a| {
                    let f = (p[a] - 1) as f64 + 0.5;
                    scene.origin[a] + (f / s as f64 - 0.5) * scene.spacing[a]
                });
                label[idx(x, y, z)] = scene.material_at(pos) as u8;
            }
        }
    }
    let neighbours = |i: usize, diag: bool, out: &mut Vec<usize>| {
        out.clear();
        let (x, y, z) = (i % n[0], (i / n[0]) % n[1], i / (n[0] * n[1]));
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let m = dx.abs() + dy.abs() + dz.abs();
                    if m == 0 || (!diag && m > 1) {
                        continue;
                    }
                    let (a, b, c) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
                    if a < 0 || b < 0 || c < 0 {
                        continue;
                    }
                    let (a, b, c) = (a as usize, b as usize, c as usize);
                    if a < n[0] && b < n[1] && c < n[2] {
                        out.push(idx(a, b, c));
                    }
                }
            }
        }
    };
    let materials = scene.materials.len();
    let mut counts = vec![0usize; materials];
    let mut nb = Vec::new();
    for (j, count) in counts.iter_mut().enumerate() {
        // Components of the rest (26-connected).
        let mut rest = vec![u32::MAX; label.len()];
        let mut next = 0u32;
        let mut stack = Vec::new();
        for i in 0..label.len() {
            if label[i] as usize == j || rest[i] != u32::MAX {
                continue;
            }
            rest[i] = next;
            stack.push(i);
            while let Some(p) = stack.pop() {
                neighbours(p, true, &mut nb);
                for &q in &nb {
                    if label[q] as usize != j && rest[q] == u32::MAX {
                        rest[q] = next;
                        stack.push(q);
                    }
                }
            }
            next += 1;
        }
        // Components of j (6-connected) and the rest's components each touches.
        let mut seen = vec![false; label.len()];
        let mut touched = std::collections::BTreeSet::new();
        for i in 0..label.len() {
            if label[i] as usize != j || seen[i] {
                continue;
            }
            touched.clear();
            seen[i] = true;
            stack.push(i);
            while let Some(p) = stack.pop() {
                neighbours(p, false, &mut nb);
                for &q in &nb {
                    if label[q] as usize == j {
                        if !seen[q] {
                            seen[q] = true;
                            stack.push(q);
                        }
                    } else {
                        touched.insert(rest[q]);
                    }
                }
            }
            *count += touched.len();
        }
    }
    counts
}
