//! The multi-material PLY of CONTRACT.md ("The mesh"), binary little endian by default or
//! ASCII. The header is exactly:
//!
//! ```text
//! ply
//! format binary_little_endian 1.0      (or: format ascii 1.0)
//! element vertex V
//! property float x
//! property float y
//! property float z
//! element face F
//! property list uchar uint vertex_indices
//! property uchar material_front
//! property uchar material_back
//! end_header
//! ```
//!
//! Every face is a triangle whose normal (counter-clockwise, right-hand rule) points from
//! `material_back` into `material_front`.
//!
//! With colours ([`PlyStream::colored`], `--colors`) three more face properties follow
//! `material_back`:
//!
//! ```text
//! property uchar red
//! property uchar green
//! property uchar blue
//! ```
//!
//! the colour of the face's material pair in the palette of the pictures
//! ([`crate::picture::palette::pair_colour`], as `ctmesh render` draws it), which MeshLab
//! and other viewers show as face colours. [`read_ply`] reads both forms.

use std::io::Write;
use std::path::Path;

use super::{Mesh, MeshError, MeshOut};
use crate::fsutil::AtomicFile;
use crate::picture::palette::pair_colour;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PlyFormat {
    #[default]
    BinaryLittleEndian,
    Ascii,
}

/// Writes `mesh` to `path` (atomically: temporary name, renamed when complete).
pub fn write_ply(path: &Path, mesh: &Mesh, format: PlyFormat) -> Result<(), MeshError> {
    let mut w = PlyWriter::create(path, format)?;
    send(mesh, &mut w)?;
    w.commit()
}

/// Writes `mesh` as PLY to any writer.
pub fn write_ply_to(w: &mut dyn Write, mesh: &Mesh, format: PlyFormat) -> std::io::Result<()> {
    let mut s = PlyStream::new(w, format);
    send(mesh, &mut s).map_err(|e| match e {
        MeshError::Io { error, .. } => error,
        e => std::io::Error::other(e.to_string()),
    })?;
    s.flush()
}

fn send(mesh: &Mesh, out: &mut dyn MeshOut) -> Result<(), MeshError> {
    out.begin(mesh.vertices.len() as u64, mesh.faces.len() as u64)?;
    for v in &mesh.vertices {
        out.vertex(*v)?;
    }
    for (i, f) in mesh.faces.iter().enumerate() {
        out.face(*f, mesh.front[i], mesh.back[i])?;
    }
    Ok(())
}

/// A PLY written as the mesh streams by ([`MeshOut`]): the header from the counts, then
/// each vertex and face as it comes.
pub struct PlyStream<W: Write> {
    w: W,
    format: PlyFormat,
    colors: bool,
    buf: Vec<u8>,
}

impl<W: Write> PlyStream<W> {
    pub fn new(w: W, format: PlyFormat) -> PlyStream<W> {
        PlyStream {
            w,
            format,
            colors: false,
            buf: Vec::with_capacity(1 << 16),
        }
    }

    /// With `red, green, blue` per face (the material pair's colour), or without.
    pub fn colored(mut self, colors: bool) -> PlyStream<W> {
        self.colors = colors;
        self
    }

    fn io(&mut self) -> std::io::Result<()> {
        if self.buf.len() >= (1 << 16) - 64 {
            self.w.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes out what is buffered.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.w.write_all(&self.buf)?;
        self.buf.clear();
        self.w.flush()
    }

    pub fn get_ref(&self) -> &W {
        &self.w
    }

    fn into_inner(mut self) -> std::io::Result<W> {
        self.flush()?;
        Ok(self.w)
    }
}

fn stream_error(e: std::io::Error) -> MeshError {
    MeshError::Io {
        path: Default::default(),
        error: e,
    }
}

impl<W: Write> MeshOut for PlyStream<W> {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        let fmt = match self.format {
            PlyFormat::BinaryLittleEndian => "binary_little_endian",
            PlyFormat::Ascii => "ascii",
        };
        let colors = if self.colors { COLOR_PROPERTIES } else { "" };
        write!(
            self.buf,
            "ply\nformat {fmt} 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n\
             property float z\nelement face {faces}\nproperty list uchar uint vertex_indices\n\
             property uchar material_front\nproperty uchar material_back\n{colors}end_header\n"
        )
        .map_err(stream_error)
    }

    fn vertex(&mut self, v: [f32; 3]) -> Result<(), MeshError> {
        match self.format {
            PlyFormat::BinaryLittleEndian => {
                for c in v {
                    self.buf.extend_from_slice(&c.to_le_bytes());
                }
            }
            // `{}` prints the shortest text that reads back to the same f32.
            PlyFormat::Ascii => {
                writeln!(self.buf, "{} {} {}", v[0], v[1], v[2]).map_err(stream_error)?
            }
        }
        self.io().map_err(stream_error)
    }

    fn face(&mut self, f: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        let rgb = self.colors.then(|| pair_colour(front, back));
        match self.format {
            PlyFormat::BinaryLittleEndian => {
                self.buf.push(3);
                for c in f {
                    self.buf.extend_from_slice(&c.to_le_bytes());
                }
                self.buf.push(front);
                self.buf.push(back);
                if let Some(rgb) = rgb {
                    self.buf.extend_from_slice(&rgb);
                }
            }
            PlyFormat::Ascii => {
                write!(self.buf, "3 {} {} {} {front} {back}", f[0], f[1], f[2])
                    .map_err(stream_error)?;
                if let Some([r, g, b]) = rgb {
                    write!(self.buf, " {r} {g} {b}").map_err(stream_error)?;
                }
                self.buf.push(b'\n');
            }
        }
        self.io().map_err(stream_error)
    }
}

/// A PLY file written as the mesh streams by, renamed into place by [`PlyWriter::commit`].
pub struct PlyWriter {
    path: std::path::PathBuf,
    s: PlyStream<AtomicFile>,
}

impl PlyWriter {
    pub fn create(path: &Path, format: PlyFormat) -> Result<PlyWriter, MeshError> {
        let f = AtomicFile::create(path).map_err(MeshError::io(path))?;
        Ok(PlyWriter {
            path: path.to_path_buf(),
            s: PlyStream::new(f, format),
        })
    }

    /// With `red, green, blue` per face, or without ([`PlyStream::colored`]).
    pub fn colored(mut self, colors: bool) -> PlyWriter {
        self.s = self.s.colored(colors);
        self
    }

    pub fn commit(self) -> Result<(), MeshError> {
        let io = MeshError::io(&self.path);
        let f = self.s.into_inner().map_err(MeshError::io(&self.path))?;
        f.commit().map_err(io)
    }

    fn named(&self, e: MeshError) -> MeshError {
        match e {
            MeshError::Io { error, .. } => MeshError::Io {
                path: self.path.clone(),
                error,
            },
            e => e,
        }
    }
}

impl MeshOut for PlyWriter {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.s.begin(vertices, faces).map_err(|e| self.named(e))
    }
    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        self.s.vertex(p).map_err(|e| self.named(e))
    }
    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        self.s.face(t, front, back).map_err(|e| self.named(e))
    }
}

/// The face properties `--colors` adds.
const COLOR_PROPERTIES: &str = "property uchar red\nproperty uchar green\nproperty uchar blue\n";

/// The text of a PLY header and the offset of the body after its `end_header` line.
pub(crate) fn split_header(bytes: &[u8]) -> Result<(&str, usize), String> {
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .ok_or("no 'end_header' line")?
        + 11;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "the header is not text")?;
    Ok((header, end))
}

/// The count `N` of the header's `element NAME N` line.
pub(crate) fn element_count(header: &str, name: &str) -> Result<usize, String> {
    header
        .lines()
        .find_map(|l| l.strip_prefix(&format!("element {name} ")))
        .and_then(|v| v.trim().parse().ok())
        .ok_or_else(|| format!("no 'element {name} N' line"))
}

/// Reads a multi-material PLY in CONTRACT.md's form (binary little endian or ASCII), as
/// written by [`write_ply`] — for `ctmesh render`, tests and tools. Errors name the file and
/// what was wrong.
pub fn read_ply(path: &Path) -> Result<Mesh, MeshError> {
    let bytes = std::fs::read(path).map_err(MeshError::io(path))?;
    let bad =
        |m: String| MeshError::io(path)(std::io::Error::new(std::io::ErrorKind::InvalidData, m));
    let (header, end) = split_header(&bytes).map_err(bad)?;
    let (nv, nf) = (
        element_count(header, "vertex").map_err(bad)?,
        element_count(header, "face").map_err(bad)?,
    );
    let expected = "element vertex V\nproperty float x\nproperty float y\nproperty float z\nelement face F\nproperty list uchar uint vertex_indices\nproperty uchar material_front\nproperty uchar material_back\n";
    let colored = format!("{expected}{COLOR_PROPERTIES}");
    let props: String = header
        .lines()
        .filter(|l| l.starts_with("element") || l.starts_with("property"))
        .map(|l| {
            let l = if l.starts_with("element vertex") {
                "element vertex V"
            } else if l.starts_with("element face") {
                "element face F"
            } else {
                l
            };
            format!("{l}\n")
        })
        .collect();
    let colors = props == colored;
    if props != expected && !colors {
        return Err(bad(
            "the header's elements and properties are not ctmesh's multi-material PLY".into(),
        ));
    }
    let rec = if colors { 18 } else { 15 };
    let mut mesh = Mesh::default();
    if header.contains("format binary_little_endian 1.0") {
        let body = &bytes[end..];
        if body.len() != nv * 12 + nf * rec {
            return Err(bad(format!(
                "{} body bytes for {nv} vertices and {nf} triangles",
                body.len()
            )));
        }
        let f = |b: &[u8]| f32::from_le_bytes(b.try_into().unwrap());
        let u = |b: &[u8]| u32::from_le_bytes(b.try_into().unwrap());
        for v in body[..nv * 12].chunks_exact(12) {
            mesh.vertices.push([f(&v[0..4]), f(&v[4..8]), f(&v[8..12])]);
        }
        for r in body[nv * 12..].chunks_exact(rec) {
            if r[0] != 3 {
                return Err(bad(format!(
                    "a face with {} vertices; ctmesh writes triangles",
                    r[0]
                )));
            }
            mesh.faces.push([u(&r[1..5]), u(&r[5..9]), u(&r[9..13])]);
            mesh.front.push(r[13]);
            mesh.back.push(r[14]);
        }
    } else if header.contains("format ascii 1.0") {
        let text =
            std::str::from_utf8(&bytes[end..]).map_err(|_| bad("the body is not text".into()))?;
        let mut lines = text.lines();
        for _ in 0..nv {
            let l = lines
                .next()
                .ok_or_else(|| bad("fewer vertex lines than declared".into()))?;
            let v: Vec<f32> = l
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            if v.len() != 3 {
                return Err(bad(format!("vertex line '{l}'")));
            }
            mesh.vertices.push([v[0], v[1], v[2]]);
        }
        for _ in 0..nf {
            let l = lines
                .next()
                .ok_or_else(|| bad("fewer face lines than declared".into()))?;
            let v: Vec<u32> = l
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            if v.len() != 6 + 3 * colors as usize || v[0] != 3 {
                return Err(bad(format!("face line '{l}'")));
            }
            mesh.faces.push([v[1], v[2], v[3]]);
            mesh.front.push(v[4] as u8);
            mesh.back.push(v[5] as u8);
        }
    } else {
        return Err(bad(
            "expected 'format binary_little_endian 1.0' or 'format ascii 1.0'".into(),
        ));
    }
    if mesh.faces.iter().flatten().any(|&i| i as usize >= nv) {
        return Err(bad("a face refers to a vertex that does not exist".into()));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Mesh {
        Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.5, 0.0, -2.0], [0.0, 0.1, 3.0]],
            faces: vec![[0, 1, 2]],
            front: vec![2],
            back: vec![0],
        }
    }

    #[test]
    fn binary_layout_is_header_then_packed_records() {
        let mut out = Vec::new();
        write_ply_to(&mut out, &tiny(), PlyFormat::BinaryLittleEndian).unwrap();
        let head = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n";
        assert!(out.starts_with(head));
        let end = out.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let body = &out[end..];
        assert_eq!(body.len(), 3 * 12 + (1 + 12 + 2));
        assert_eq!(&body[12..16], &1.5f32.to_le_bytes());
        assert_eq!(body[36], 3);
        assert_eq!(&body[41..45], &1u32.to_le_bytes());
        assert_eq!(&body[49..51], &[2, 0]);
    }

    #[test]
    fn ascii_prints_floats_that_read_back_exactly() {
        let mut out = Vec::new();
        write_ply_to(&mut out, &tiny(), PlyFormat::Ascii).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("format ascii 1.0\n"));
        assert!(text.ends_with("end_header\n0 0 0\n1.5 0 -2\n0 0.1 3\n3 0 1 2 2 0\n"));
        assert_eq!("0.1".parse::<f32>().unwrap(), 0.1f32);
    }
}
