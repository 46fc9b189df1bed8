//! Meshes out: the multi-material triangle mesh, the seam merge of per-brick pieces, the
//! writers (PLY, VTK XML PolyData, OBJ, STL) and an independent checker.
//!
//! Where this sits in the pipeline (METHOD.md, Step 3, "Dual Contouring on the input grid"):
//! [`crate::stage::contour`] turns each brick into a [`MeshPiece`] — vertices keyed by a
//! global 64-bit key, polygons referencing keys — and [`merge`] welds the pieces into one
//! [`Mesh`] by key (no tolerance: every key has exactly one owner), triangulates and maps
//! voxel units to physical coordinates. The writers follow CONTRACT.md ("The mesh"):
//!
//! * a face's normal (counter-clockwise winding, right-hand rule) points from
//!   `material_back` into `material_front`; a face between two materials appears once;
//! * vertices are in physical coordinates, `origin + p·spacing` for a position `p` in voxel
//!   units (voxel centres at integer `p`);
//! * every file is written under a temporary name and renamed when complete
//!   ([`crate::fsutil::AtomicFile`]).
//!
//! [`check`] looks at a finished [`Mesh`] only — it knows nothing of how it was made — and
//! counts, per material, what would make that material's boundary not a closed, oriented,
//! edge-manifold surface.

pub mod check;
pub mod merge;
pub mod obj;
pub mod ply;
pub mod points;
pub mod stl;
pub mod threemf;
pub mod vtp;

use std::path::PathBuf;

pub use check::{MaterialCheck, MeshCheck, SurfaceCheck, check, check_surface};
pub use merge::{
    Beyond, Merger, MeshOut, MeshPiece, NO_VERTEX, OUTSIDE, Pass, Quad, Solids, Totals, merge,
    merge_slabs, solids,
};
pub use obj::write_obj;
pub use ply::{PlyFormat, PlyStream, PlyWriter, read_ply, write_ply, write_ply_to};
pub use stl::{stl_paths, write_stl, write_stl_of};
pub use threemf::write_3mf;
pub use vtp::VtpWriter;

/// A multi-material triangle mesh. `faces[i]` separates `back[i]` (behind its normal) from
/// `front[i]` (in front of it); vertices are shared between faces and unique by position.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Physical coordinates.
    pub vertices: Vec<[f32; 3]>,
    /// Counter-clockwise seen from the front.
    pub faces: Vec<[u32; 3]>,
    pub front: Vec<u8>,
    pub back: Vec<u8>,
}

impl Mesh {
    /// The faces with `material` on one side, wound so that their normal points out of it
    /// (faces where `material` is behind keep their winding; where it is in front, flipped).
    pub fn outward_faces(&self, material: u8) -> impl Iterator<Item = [u32; 3]> + '_ {
        self.faces
            .iter()
            .zip(self.front.iter().zip(&self.back))
            .filter_map(move |(&f, (&fr, &bk))| {
                if bk == material && fr != material {
                    Some(f)
                } else if fr == material && bk != material {
                    Some([f[0], f[2], f[1]])
                } else {
                    None
                }
            })
    }

    /// The largest material index on any face, if there is a face.
    pub fn max_material(&self) -> Option<u8> {
        self.front.iter().chain(&self.back).copied().max()
    }
}

/// How voxel-unit positions map to physical coordinates: `origin + p·spacing`
/// (CONTRACT.md: voxel `(i,j,k)` has its centre at `origin + (i·sx, j·sy, k·sz)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub origin: [f64; 3],
    pub spacing: [f64; 3],
}

impl Frame {
    /// Physical = voxel units.
    pub fn voxel() -> Frame {
        Frame {
            origin: [0.0; 3],
            spacing: [1.0; 3],
        }
    }

    pub fn of(info: &crate::volume::VolumeInfo) -> Frame {
        Frame {
            origin: info.origin,
            spacing: info.spacing,
        }
    }

    #[inline]
    pub fn to_physical(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + p[a] * self.spacing[a])
    }
}

/// Errors of merging and writing meshes.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The message holds the cause (`error`), which is therefore not also given as the
    /// error's source: a chain printer (`{:#}`) would say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("mesh merge: vertex key {key} was emitted twice (by two bricks or twice by one)")]
    DuplicateKey { key: u64 },
    #[error("mesh merge: the face of grid edge {edge} was emitted twice")]
    DuplicateFace { edge: u64 },
    #[error(
        "mesh merge: the face of grid edge {edge} refers to vertex key {key}, which no piece emitted"
    )]
    MissingVertex { key: u64, edge: u64 },
    #[error("mesh merge: the pieces hold {found} {what}, their counts said {expected}")]
    Count {
        what: &'static str,
        expected: u64,
        found: u64,
    },
    #[error("mesh merge: {count} vertices do not fit the 32-bit vertex indices of the output")]
    TooManyVertices { count: u64 },
    #[error("{path}: material {material} has a face but no name (names given: {given})")]
    UnnamedMaterial {
        path: PathBuf,
        material: u8,
        given: usize,
    },
    #[error("{path}: material name {name:?} cannot be used: {reason}")]
    BadName {
        path: PathBuf,
        name: String,
        reason: &'static str,
    },
}

impl MeshError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> MeshError + '_ {
        move |error| MeshError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

/// Material names must be usable as OBJ group names and file names: non-empty, no
/// whitespace, no control characters, no path separators, not `.` or `..`.
pub(crate) fn check_names(path: &std::path::Path, names: &[String]) -> Result<(), MeshError> {
    for name in names {
        let reason = if name.is_empty() {
            Some("it is empty")
        } else if name == "." || name == ".." {
            Some("it is a relative folder name")
        } else if name.chars().any(|c| c.is_whitespace()) {
            Some("it contains whitespace")
        } else if name.chars().any(|c| c.is_control()) {
            Some("it contains a control character")
        } else if name.contains('/') || name.contains('\\') {
            Some("it contains a path separator")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(MeshError::BadName {
                path: path.to_path_buf(),
                name: name.clone(),
                reason,
            });
        }
    }
    Ok(())
}

/// Fails if a face uses a material beyond `names`.
pub(crate) fn check_named(
    path: &std::path::Path,
    mesh: &Mesh,
    names: &[String],
) -> Result<(), MeshError> {
    match mesh.max_material() {
        Some(m) if m as usize >= names.len() => Err(MeshError::UnnamedMaterial {
            path: path.to_path_buf(),
            material: m,
            given: names.len(),
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outward_faces_flip_where_the_material_is_in_front() {
        let mesh = Mesh {
            vertices: vec![[0.0; 3]; 4],
            faces: vec![[0, 1, 2], [1, 2, 3], [0, 2, 3]],
            front: vec![1, 0, 2],
            back: vec![0, 2, 1],
        };
        let m0: Vec<_> = mesh.outward_faces(0).collect();
        assert_eq!(m0, vec![[0, 1, 2], [1, 3, 2]]);
        let m1: Vec<_> = mesh.outward_faces(1).collect();
        assert_eq!(m1, vec![[0, 2, 1], [0, 2, 3]]);
        let m2: Vec<_> = mesh.outward_faces(2).collect();
        assert_eq!(m2, vec![[1, 2, 3], [0, 3, 2]]);
        assert_eq!(mesh.max_material(), Some(2));
    }

    #[test]
    fn names_that_break_files_or_groups_are_refused() {
        let p = std::path::Path::new("out.obj");
        for bad in ["", "a b", "a/b", "..", "x\ty"] {
            let e = check_names(p, &[bad.to_string()]).unwrap_err();
            assert!(e.to_string().contains("out.obj"), "{e}");
        }
        check_names(p, &["air".into(), "Al-6061".into(), "steel_2".into()]).unwrap();
    }

    #[test]
    fn frame_maps_voxel_centres_to_origin_plus_spacing() {
        let f = Frame {
            origin: [10.0, -2.0, 0.5],
            spacing: [0.5, 2.0, 1.0],
        };
        assert_eq!(f.to_physical([2.0, 1.5, -0.5]), [11.0, 1.0, 0.0]);
    }
}
