//! VTK XML PolyData (`.vtp`), as ParaView and every VTK reader (`vtkXMLPolyDataReader`)
//! open it: the multi-material mesh with its labels as cell arrays, so the mesh can be
//! coloured, thresholded or split by material without a plugin.
//!
//! The file is what VTK's own writer makes in its default mode — binary appended data,
//! zlib-compressed in blocks — with UInt64 headers:
//!
//! ```text
//! <VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64"
//!          compressor="vtkZLibDataCompressor">
//!   <PolyData>
//!     <FieldData>  material_names (String, one per material, in label order)
//!                  pair_names     (String, "A__B" for pair id k, see below)
//!     <Piece NumberOfPoints="V" NumberOfPolys="F" …>
//!       <CellData Scalars="pair">  material_front, material_back (UInt8), pair (UInt16)
//!       <Points>                   Points (Float32 × 3, physical coordinates)
//!       <Polys>                    connectivity, offsets (Int64; triangles)
//!   <AppendedData encoding="raw">_ … </AppendedData>
//! ```
//!
//! Each array in the appended block is `[number of blocks, block size, size of the last
//! block (0: full), compressed size of each block]` as UInt64, then the blocks, each
//! compressed on its own with zlib ([`BLOCK`] bytes of data each, the last one shorter).
//!
//! The faces and their winding are the PLY's (CONTRACT.md): triangles, counter-clockwise
//! seen from `material_front`, the normal pointing from `material_back` into
//! `material_front`. `pair` is the id of the unordered pair `{front, back}` in the order
//! (0,1), (0,2), (1,2), (0,3), … — `hi·(hi−1)/2 + lo`, the numbering the pictures use
//! ([`crate::picture::palette::pair_index`]) — and is the active cell scalar, so ParaView
//! colours the mesh by material pair as it opens it; `pair_names[k]` names pair `k`.
//!
//! **Streaming.** The mesh arrives as it is welded ([`MeshOut`]: the vertices, then the
//! faces), but the file holds each array whole, one after the other, with the XML header
//! (which gives every array's offset in the appended block) in front. So each array is
//! compressed block by block as its values arrive into an unnamed temporary file in the
//! output's folder, keeping only the current block and the list of compressed block sizes
//! in memory (8 bytes per 32 KiB of data); at [`VtpWriter::commit`] every offset is known,
//! and the header and the arrays are copied into the output (written under a temporary
//! name and renamed, like every output). The output's folder needs room for the
//! compressed mesh twice while it is written; the temporary files have no name, so
//! nothing of them is left behind however the process ends.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use flate2::Compression;
use flate2::write::ZlibEncoder;

use super::{MeshError, MeshOut, check_names};
use crate::fsutil::AtomicFile;
use crate::picture::palette::pair_index;

/// Uncompressed bytes per compressed block (VTK's default).
pub const BLOCK: usize = 32 * 1024;

/// zlib level. VTK's writer uses 5 by default; on the arrays of a 384×384×96 `part` mesh
/// level 1 compresses 2.3 times as fast for 2.4 % more bytes (both a quarter of the raw
/// arrays), and the writer keeps up with the merge.
const LEVEL: u32 = 1;

/// One array of the appended block, compressed as it grows.
struct Column {
    file: BufWriter<File>,
    block: Vec<u8>,
    /// Compressed size of every block written.
    sizes: Vec<u64>,
    len: u64,
}

impl Column {
    fn new(dir: &Path) -> std::io::Result<Column> {
        Ok(Column {
            file: BufWriter::with_capacity(1 << 16, tempfile::tempfile_in(dir)?),
            block: Vec::with_capacity(BLOCK),
            sizes: Vec::new(),
            len: 0,
        })
    }

    fn push(&mut self, mut bytes: &[u8]) -> std::io::Result<()> {
        while !bytes.is_empty() {
            let n = (BLOCK - self.block.len()).min(bytes.len());
            self.block.extend_from_slice(&bytes[..n]);
            bytes = &bytes[n..];
            if self.block.len() == BLOCK {
                self.flush_block()?;
            }
        }
        Ok(())
    }

    fn flush_block(&mut self) -> std::io::Result<()> {
        if self.block.is_empty() {
            return Ok(());
        }
        let z = compress(&self.block)?;
        self.file.write_all(&z)?;
        self.sizes.push(z.len() as u64);
        self.len += self.block.len() as u64;
        self.block.clear();
        Ok(())
    }

    /// Finishes the last block; returns the array's bytes in the appended block (header
    /// and compressed blocks) and the file holding the blocks, rewound.
    fn finish(mut self) -> std::io::Result<(Vec<u8>, File)> {
        self.flush_block()?;
        let header = block_header(self.len, &self.sizes);
        let mut f = self.file.into_inner().map_err(|e| e.into_error())?;
        f.seek(SeekFrom::Start(0))?;
        Ok((header, f))
    }
}

fn compress(data: &[u8]) -> std::io::Result<Vec<u8>> {
    let mut z = ZlibEncoder::new(Vec::with_capacity(data.len() / 2), Compression::new(LEVEL));
    z.write_all(data)?;
    z.finish()
}

/// The UInt64 header of a compressed array of `len` bytes in blocks of these compressed
/// sizes.
fn block_header(len: u64, sizes: &[u64]) -> Vec<u8> {
    let last = len % BLOCK as u64;
    let mut h = Vec::with_capacity(8 * (3 + sizes.len()));
    for v in [sizes.len() as u64, BLOCK as u64, last]
        .into_iter()
        .chain(sizes.iter().copied())
    {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h
}

/// A whole small array, compressed: header and blocks.
fn compressed(data: &[u8]) -> std::io::Result<Vec<u8>> {
    let mut sizes = Vec::new();
    let mut body = Vec::new();
    for block in data.chunks(BLOCK) {
        let z = compress(block)?;
        sizes.push(z.len() as u64);
        body.extend_from_slice(&z);
    }
    let mut out = block_header(data.len() as u64, &sizes);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Strings as VTK stores a String array's values: each followed by a zero byte.
fn string_values<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<u8> {
    let mut v = Vec::new();
    for n in names {
        v.extend_from_slice(n.as_bytes());
        v.push(0);
    }
    v
}

/// The names of the material pairs by pair id: `names[lo]__names[hi]`.
pub fn pair_names(names: &[String]) -> Vec<String> {
    let n = names.len();
    let mut out = vec![String::new(); n * n.saturating_sub(1) / 2];
    for hi in 1..n {
        for lo in 0..hi {
            out[pair_index(lo as u8, hi as u8)] = format!("{}__{}", names[lo], names[hi]);
        }
    }
    out
}

/// The arrays whose values stream in.
struct Columns {
    points: Column,
    connectivity: Column,
    offsets: Column,
    front: Column,
    back: Column,
    pair: Column,
}

/// A `.vtp` written as the mesh streams by ([`MeshOut`]); see the module doc.
pub struct VtpWriter {
    path: PathBuf,
    names: Vec<String>,
    columns: Columns,
    /// The counts [`MeshOut::begin`] announced, and those seen.
    declared: (u64, u64),
    seen: (u64, u64),
    /// Ranges of material_front, material_back, pair (min, max).
    ranges: [(u16, u16); 3],
}

impl VtpWriter {
    /// Starts `path`; `names[j]` names material `j` in the field data.
    pub fn create(path: &Path, names: &[String]) -> Result<VtpWriter, MeshError> {
        check_names(path, names)?;
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let io = MeshError::io(path);
        let column = || Column::new(&dir);
        let columns = (|| {
            Ok::<_, std::io::Error>(Columns {
                points: column()?,
                connectivity: column()?,
                offsets: column()?,
                front: column()?,
                back: column()?,
                pair: column()?,
            })
        })()
        .map_err(io)?;
        Ok(VtpWriter {
            path: path.to_path_buf(),
            names: names.to_vec(),
            columns,
            declared: (0, 0),
            seen: (0, 0),
            ranges: [(u16::MAX, 0); 3],
        })
    }

    /// Writes the file (under a temporary name, renamed when complete).
    pub fn commit(self) -> Result<(), MeshError> {
        let path = self.path.clone();
        if self.seen != self.declared {
            return Err(MeshError::Count {
                what: "vertices and triangles in the .vtp",
                expected: self.declared.0 + self.declared.1,
                found: self.seen.0 + self.seen.1,
            });
        }
        self.write().map_err(MeshError::io(&path))
    }

    fn write(self) -> std::io::Result<()> {
        let (nv, nf) = self.seen;
        let c = self.columns;
        // The appended block, in this order: the streamed arrays (header in memory, blocks
        // in their file), then the field data (small, whole in memory).
        let mut parts: Vec<(Vec<u8>, Option<File>)> = Vec::new();
        for col in [c.points, c.connectivity, c.offsets, c.front, c.back, c.pair] {
            let (h, f) = col.finish()?;
            parts.push((h, Some(f)));
        }
        let n = self.names.len();
        parts.push((
            compressed(&string_values(self.names.iter().map(String::as_str)))?,
            None,
        ));
        let pairs = pair_names(&self.names);
        parts.push((
            compressed(&string_values(pairs.iter().map(String::as_str)))?,
            None,
        ));
        let mut offs = Vec::with_capacity(parts.len());
        let mut at = 0u64;
        for (h, f) in &parts {
            offs.push(at);
            at += h.len() as u64;
            if let Some(f) = f {
                at += f.metadata()?.len();
            }
        }
        let [front, back, pair] = self.ranges.map(|(lo, hi)| {
            if nf == 0 {
                String::new()
            } else {
                format!(" RangeMin=\"{lo}\" RangeMax=\"{hi}\"")
            }
        });
        let xml = format!(
            "<?xml version=\"1.0\"?>\n\
<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n\
  <PolyData>\n\
    <FieldData>\n\
      <Array type=\"String\" Name=\"material_names\" NumberOfTuples=\"{n}\" format=\"appended\" offset=\"{o6}\"/>\n\
      <Array type=\"String\" Name=\"pair_names\" NumberOfTuples=\"{np}\" format=\"appended\" offset=\"{o7}\"/>\n\
    </FieldData>\n\
    <Piece NumberOfPoints=\"{nv}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{nf}\">\n\
      <PointData>\n\
      </PointData>\n\
      <CellData Scalars=\"pair\">\n\
        <DataArray type=\"UInt8\" Name=\"material_front\" format=\"appended\"{front} offset=\"{o3}\"/>\n\
        <DataArray type=\"UInt8\" Name=\"material_back\" format=\"appended\"{back} offset=\"{o4}\"/>\n\
        <DataArray type=\"UInt16\" Name=\"pair\" format=\"appended\"{pair} offset=\"{o5}\"/>\n\
      </CellData>\n\
      <Points>\n\
        <DataArray type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{o0}\"/>\n\
      </Points>\n\
      <Polys>\n\
        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"appended\" offset=\"{o1}\"/>\n\
        <DataArray type=\"Int64\" Name=\"offsets\" format=\"appended\" offset=\"{o2}\"/>\n\
      </Polys>\n\
    </Piece>\n\
  </PolyData>\n\
  <AppendedData encoding=\"raw\">\n   _",
            np = pairs.len(),
            o0 = offs[0],
            o1 = offs[1],
            o2 = offs[2],
            o3 = offs[3],
            o4 = offs[4],
            o5 = offs[5],
            o6 = offs[6],
            o7 = offs[7],
        );
        let mut out = AtomicFile::create(&self.path)?;
        out.write_all(xml.as_bytes())?;
        for (h, f) in parts {
            out.write_all(&h)?;
            if let Some(mut f) = f {
                std::io::copy(&mut f, &mut out)?;
            }
        }
        out.write_all(b"\n  </AppendedData>\n</VTKFile>\n")?;
        out.commit()
    }

    fn named(&self, e: std::io::Error) -> MeshError {
        MeshError::io(&self.path)(e)
    }
}

impl MeshOut for VtpWriter {
    fn begin(&mut self, vertices: u64, faces: u64) -> Result<(), MeshError> {
        self.declared = (vertices, faces);
        Ok(())
    }

    fn vertex(&mut self, p: [f32; 3]) -> Result<(), MeshError> {
        let mut b = [0u8; 12];
        for (k, c) in p.iter().enumerate() {
            b[4 * k..4 * k + 4].copy_from_slice(&c.to_le_bytes());
        }
        self.seen.0 += 1;
        self.columns.points.push(&b).map_err(|e| self.named(e))
    }

    fn face(&mut self, t: [u32; 3], front: u8, back: u8) -> Result<(), MeshError> {
        let mut b = [0u8; 24];
        for (k, v) in t.iter().enumerate() {
            b[8 * k..8 * k + 8].copy_from_slice(&(*v as i64).to_le_bytes());
        }
        let pair = pair_index(front, back) as u16;
        for (r, v) in self
            .ranges
            .iter_mut()
            .zip([front as u16, back as u16, pair])
        {
            *r = (r.0.min(v), r.1.max(v));
        }
        self.seen.1 += 1;
        let end = 3 * self.seen.1 as i64;
        let c = &mut self.columns;
        let r = c
            .connectivity
            .push(&b)
            .and_then(|_| c.offsets.push(&end.to_le_bytes()))
            .and_then(|_| c.front.push(&[front]))
            .and_then(|_| c.back.push(&[back]))
            .and_then(|_| c.pair.push(&pair.to_le_bytes()));
        r.map_err(|e| self.named(e))
    }
}
