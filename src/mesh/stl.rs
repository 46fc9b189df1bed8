//! One binary STL per material (CONTRACT.md: "`.stl` (one closed STL per material:
//! `NAME.stl` beside the given path, each oriented outward)"): each file is the closed
//! surface of that material's region of the volume, so a slicer or CAD tool reads it as a
//! solid whose volume is the material's volume, and the volumes of all materials add up to
//! the volume's box.
//!
//! Naming: for `-o DIR/anything.stl` the files are `DIR/NAME.stl`, one for every named
//! material (also one with no face: an empty, valid STL), or for those chosen
//! ([`write_stl_of`], `--stl-materials`); the given file name itself only chooses the
//! folder. [`stl_paths`] is the one place that decides this.
//!
//! The mesh is the solids ([`super::Solids`]): the interface mesh with the outside of the
//! volume labelled [`OUTSIDE`] on the caps, plus the box closure of the surrounding
//! material. Material `j`'s file holds every face with `j` on one side, oriented out of `j`:
//! faces with `material_back == j` keep their winding, faces with `material_front == j` are
//! flipped. So a material inside the volume gets its interfaces; one that reaches the box,
//! its interfaces and its caps there; the surrounding material (the one the contouring puts
//! around the volume, material 0), its interfaces and the box closure — the box's faces where it
//! touches them — which makes it a box with the other materials as cavities, not the
//! inside-out surface of the others that its interfaces alone would be.
//! The facet normal is the unit normal of the wound triangle (zero for a degenerate one).
//! The 80-byte header names the material and never starts with `solid` (which some readers
//! take for ASCII STL).
//!
//! All files are written under temporary names first and renamed only once every one of
//! them is complete.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Mesh, MeshError, OUTSIDE, check_names};
use crate::fsutil::AtomicFile;

/// The files [`write_stl`] writes for `path`: `names[j]` → `folder(path)/names[j].stl`.
pub fn stl_paths(path: &Path, names: &[String]) -> Result<Vec<PathBuf>, MeshError> {
    check_names(path, names)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok(names.iter().map(|n| dir.join(format!("{n}.stl"))).collect())
}

/// Writes one STL per material of the solids `mesh`; returns the paths written.
pub fn write_stl(path: &Path, mesh: &Mesh, names: &[String]) -> Result<Vec<PathBuf>, MeshError> {
    let all: Vec<u8> = (0..names.len() as u8).collect();
    write_stl_of(path, mesh, names, &all)
}

/// Writes the STL of each material in `materials` (indices into `names`, in that order);
/// returns the paths written.
pub fn write_stl_of(
    path: &Path,
    mesh: &Mesh,
    names: &[String],
    materials: &[u8],
) -> Result<Vec<PathBuf>, MeshError> {
    let paths = stl_paths(path, names)?;
    if let Some(m) = mesh
        .front
        .iter()
        .chain(&mesh.back)
        .copied()
        .filter(|&m| m != OUTSIDE)
        .max()
        && m as usize >= names.len()
    {
        return Err(MeshError::UnnamedMaterial {
            path: path.to_path_buf(),
            material: m,
            given: names.len(),
        });
    }
    let mut files = Vec::with_capacity(materials.len());
    let mut written = Vec::with_capacity(materials.len());
    for &j in materials {
        let p = &paths[j as usize];
        let mut f = AtomicFile::create(p).map_err(MeshError::io(p))?;
        write_material(&mut f, mesh, j, &names[j as usize]).map_err(MeshError::io(p))?;
        files.push(f);
        written.push(p.clone());
    }
    for (f, p) in files.into_iter().zip(&written) {
        f.commit().map_err(MeshError::io(p))?;
    }
    Ok(written)
}

fn write_material(w: &mut dyn Write, mesh: &Mesh, material: u8, name: &str) -> std::io::Result<()> {
    let mut header = [0u8; 80];
    let text = format!("ctmesh binary STL, material {material} ({name}), outward normals");
    let n = text.len().min(80);
    header[..n].copy_from_slice(&text.as_bytes()[..n]);
    w.write_all(&header)?;
    let count = mesh.outward_faces(material).count();
    let count = u32::try_from(count).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{count} triangles do not fit a binary STL"),
        )
    })?;
    w.write_all(&count.to_le_bytes())?;
    let mut rec = [0u8; 50];
    for f in mesh.outward_faces(material) {
        let v = f.map(|i| mesh.vertices[i as usize]);
        let n = unit_normal(v);
        let mut o = 0;
        for x in n.iter().chain(v.iter().flatten()) {
            rec[o..o + 4].copy_from_slice(&x.to_le_bytes());
            o += 4;
        }
        rec[48] = 0;
        rec[49] = 0;
        w.write_all(&rec)?;
    }
    Ok(())
}

fn unit_normal(v: [[f32; 3]; 3]) -> [f32; 3] {
    let d = |a: usize, i: usize| v[a][i] as f64 - v[0][i] as f64;
    let n = [
        d(1, 1) * d(2, 2) - d(1, 2) * d(2, 1),
        d(1, 2) * d(2, 0) - d(1, 0) * d(2, 2),
        d(1, 0) * d(2, 1) - d(1, 1) * d(2, 0),
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        n.map(|x| (x / len) as f32)
    } else {
        [0.0; 3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_are_named_after_the_materials_beside_the_given_path() {
        let names = vec!["air".to_string(), "steel".to_string()];
        let p = stl_paths(Path::new("out/part.stl"), &names).unwrap();
        assert_eq!(
            p,
            vec![PathBuf::from("out/air.stl"), PathBuf::from("out/steel.stl")]
        );
        let p = stl_paths(Path::new("part.stl"), &names).unwrap();
        assert_eq!(p[0], PathBuf::from("./air.stl"));
    }

    #[test]
    fn unit_normal_follows_the_right_hand_rule() {
        let n = unit_normal([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]);
        assert_eq!(n, [0.0, 0.0, 1.0]);
        assert_eq!(unit_normal([[1.0; 3]; 3]), [0.0; 3]);
    }
}
