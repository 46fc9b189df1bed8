//! 3MF out (`-o OUT.3mf`): one mesh object per material, the same closed, outward-oriented
//! solid as that material's STL (`stl.rs`: its faces of the solids, [`Mesh::outward_faces`],
//! the box closure included), named after the material, for additive manufacturing and the
//! CAD tools that read 3MF.
//!
//! The file is the 3MF core specification's package (3MF Consortium, "3D Manufacturing
//! Format, Core Specification" 1.3, with the Open Packaging Conventions it builds on): a
//! zip of
//! - `[Content_Types].xml` — the `rels` and `model` content types;
//! - `_rels/.rels` — the start-part relationship to the model;
//! - `3D/3dmodel.model` — `<model unit="millimeter">` with a `<basematerials>` group (one
//!   `<base>` per material, its name and the colour `ctmesh render` gives it) and, in
//!   `<resources>`, one `<object type="model" name="NAME" pid=… pindex=…>` per material
//!   whose solid has a face, its `<mesh>` holding only the vertices its triangles use
//!   (indices renumbered per object, so the object is closed by index: every edge is used by
//!   exactly two of its triangles, in opposite directions); then a `<build>` item per object.
//!
//! Coordinates are the mesh's physical ones (spacing and origin of the volume), written as
//! the shortest decimal that reads back as the same f32. The unit is millimetre, the unit
//! the scanner readers give (DICOM, the vendors' headers, SkyScan, OME-Zarr); a volume
//! without a unit (spacing 1) is in voxels. A material with no face gets no object (3MF
//! has no empty mesh object); [`write_3mf`] returns the names it left out. The model is
//! deflated into a temporary file in the output's folder and renamed when complete.

use std::io::{Seek, Write};
use std::path::Path;

use zip::ZipWriter;
use zip::write::SimpleFileOptions;

use super::{Mesh, MeshError, OUTSIDE, check_names};
use crate::fsutil::AtomicFile;
use crate::picture::palette::material_colour;

const CONTENT_TYPES: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
 <Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
 <Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"#;

const RELS: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
 <Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"#;

/// The path of the model part inside the package.
pub const MODEL_PART: &str = "3D/3dmodel.model";

/// Writes the solids `mesh` (materials and the outside, [`super::Solids::finish`]) as a 3MF
/// package at `path`; returns the names of the materials left out for having no face.
pub fn write_3mf(path: &Path, mesh: &Mesh, names: &[String]) -> Result<Vec<String>, MeshError> {
    check_names(path, names)?;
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
    let io = MeshError::io(path);
    let mut file = AtomicFile::create(path).map_err(MeshError::io(path))?;
    let empty = write_package(&mut file, mesh, names).map_err(io)?;
    file.commit().map_err(MeshError::io(path))?;
    Ok(empty)
}

/// Writes the package into `out`; returns the names of the materials with no face.
pub fn write_package<W: Write + Seek>(
    out: W,
    mesh: &Mesh,
    names: &[String],
) -> std::io::Result<Vec<String>> {
    let mut zip = ZipWriter::new(out);
    let deflate = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("[Content_Types].xml", deflate)
        .map_err(zip_error)?;
    zip.write_all(CONTENT_TYPES.as_bytes())?;
    zip.start_file("_rels/.rels", deflate).map_err(zip_error)?;
    zip.write_all(RELS.as_bytes())?;
    zip.start_file(MODEL_PART, deflate.large_file(true))
        .map_err(zip_error)?;
    let empty = {
        let mut w = std::io::BufWriter::with_capacity(1 << 20, &mut zip);
        let empty = write_model(&mut w, mesh, names)?;
        w.flush()?;
        empty
    };
    zip.finish().map_err(zip_error)?;
    Ok(empty)
}

fn zip_error(e: zip::result::ZipError) -> std::io::Error {
    match e {
        zip::result::ZipError::Io(e) => e,
        e => std::io::Error::other(e),
    }
}

/// The model XML; returns the names of the materials with no face.
fn write_model(w: &mut dyn Write, mesh: &Mesh, names: &[String]) -> std::io::Result<Vec<String>> {
    writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#)?;
    writeln!(
        w,
        r#"<model unit="millimeter" xml:lang="en-US" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">"#
    )?;
    writeln!(w, r#" <metadata name="Application">ctmesh</metadata>"#)?;
    writeln!(w, " <resources>")?;
    // Material ids: the base materials group is 1, the objects 2, 3, …
    writeln!(w, r#"  <basematerials id="1">"#)?;
    for (j, name) in names.iter().enumerate() {
        let [r, g, b] = material_colour(j as u8);
        writeln!(
            w,
            r##"   <base name="{}" displaycolor="#{r:02X}{g:02X}{b:02X}"/>"##,
            escape(name)
        )?;
    }
    writeln!(w, "  </basematerials>")?;
    // Index of each mesh vertex in the current object, u32::MAX where unused; reset after
    // each object through the list of the vertices it used.
    let mut local = vec![u32::MAX; mesh.vertices.len()];
    let mut used: Vec<u32> = Vec::new();
    let mut objects = Vec::new();
    let mut empty = Vec::new();
    for (j, name) in names.iter().enumerate() {
        let m = j as u8;
        if mesh.outward_faces(m).next().is_none() {
            empty.push(name.clone());
            continue;
        }
        let id = objects.len() + 2;
        objects.push(id);
        writeln!(
            w,
            r#"  <object id="{id}" type="model" name="{}" pid="1" pindex="{j}">"#,
            escape(name)
        )?;
        writeln!(w, "   <mesh>\n    <vertices>")?;
        for f in mesh.outward_faces(m) {
            for v in f {
                if local[v as usize] == u32::MAX {
                    local[v as usize] = used.len() as u32;
                    used.push(v);
                    let p = mesh.vertices[v as usize];
                    writeln!(
                        w,
                        r#"     <vertex x="{}" y="{}" z="{}"/>"#,
                        p[0], p[1], p[2]
                    )?;
                }
            }
        }
        writeln!(w, "    </vertices>\n    <triangles>")?;
        for f in mesh.outward_faces(m) {
            let [a, b, c] = f.map(|v| local[v as usize]);
            writeln!(w, r#"     <triangle v1="{a}" v2="{b}" v3="{c}"/>"#)?;
        }
        writeln!(w, "    </triangles>\n   </mesh>\n  </object>")?;
        for v in used.drain(..) {
            local[v as usize] = u32::MAX;
        }
    }
    writeln!(w, " </resources>\n <build>")?;
    for id in objects {
        writeln!(w, r#"  <item objectid="{id}"/>"#)?;
    }
    writeln!(w, " </build>\n</model>")?;
    Ok(empty)
}

/// A name as XML attribute text.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_escaped_for_xml() {
        assert_eq!(escape(r#"a&b<c>"d'"#), "a&amp;b&lt;c&gt;&quot;d&apos;");
    }

    #[test]
    fn an_object_uses_only_its_vertices_renumbered_and_empty_materials_are_left_out() {
        // A tetrahedron of material 1 inside material 0, and a material 2 with no face.
        let mesh = Mesh {
            vertices: vec![
                [9.0, 9.0, 9.0],
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            // Wound so the normal points from back (1) into front (0): out of material 1.
            faces: vec![[1, 3, 2], [1, 2, 4], [1, 4, 3], [2, 3, 4]],
            front: vec![0; 4],
            back: vec![1; 4],
        };
        let names: Vec<String> = ["air", "al", "steel"].map(String::from).to_vec();
        let mut xml = Vec::new();
        let empty = write_model(&mut xml, &mesh, &names).unwrap();
        assert_eq!(empty, ["steel"]);
        let xml = String::from_utf8(xml).unwrap();
        assert_eq!(xml.matches("<object ").count(), 2, "{xml}");
        assert!(xml.contains(r#"name="al" pid="1" pindex="1""#), "{xml}");
        // Vertex 0 (9, 9, 9) belongs to no face: no object lists it.
        assert!(!xml.contains(r#"x="9""#), "{xml}");
        assert_eq!(xml.matches("<vertex ").count(), 8);
        // Material 1's first triangle is the mesh's first face, renumbered from 0.
        assert!(xml.contains(r#"<triangle v1="0" v2="1" v3="2"/>"#), "{xml}");
    }
}
