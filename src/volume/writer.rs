//! Writing volumes as attached raw NRRD in bounded memory: slab by slab in file order
//! ([`NrrdWriter`], phantoms), or brick by brick in any order ([`NrrdBrickWriter`], label
//! volumes). Either file appears only when complete.

use std::io::{self, Write};
use std::os::unix::fs::FileExt;
use std::path::Path;

use crate::grid::Extent;

use super::{DType, VolumeInfo};
use crate::fsutil::AtomicFile;

/// The text of a raw little-endian NRRD header, ending with its blank line.
pub fn header(info: &VolumeInfo, comments: &[String], keys: &[(String, String)]) -> String {
    let mut h = String::from("NRRD0004\n");
    for c in comments {
        h.push_str(&format!("# {c}\n"));
    }
    let [sx, sy, sz] = info.spacing;
    let [ox, oy, oz] = info.origin;
    h.push_str(&format!("type: {}\n", nrrd_type(info.dtype)));
    h.push_str("dimension: 3\nspace: left-posterior-superior\n");
    h.push_str(&format!(
        "sizes: {} {} {}\n",
        info.dims[0], info.dims[1], info.dims[2]
    ));
    h.push_str(&format!(
        "space directions: ({sx:?},0,0) (0,{sy:?},0) (0,0,{sz:?})\n"
    ));
    h.push_str(&format!("space origin: ({ox:?},{oy:?},{oz:?})\n"));
    h.push_str("kinds: domain domain domain\n");
    if info.dtype.size() > 1 {
        h.push_str("endian: little\n");
    }
    h.push_str("encoding: raw\n");
    for (k, v) in keys {
        h.push_str(&format!("{k}:={v}\n"));
    }
    h.push('\n');
    h
}

/// Streams voxels (x fastest) into `path` as a little-endian raw NRRD.
pub struct NrrdWriter {
    file: AtomicFile,
    dtype: DType,
    remaining: u64,
}

fn nrrd_type(d: DType) -> &'static str {
    match d {
        DType::U8 => "uint8",
        DType::I8 => "int8",
        DType::U16 => "uint16",
        DType::I16 => "int16",
        DType::U32 => "uint32",
        DType::I32 => "int32",
        DType::F32 => "float",
        DType::F64 => "double",
    }
}

impl NrrdWriter {
    /// Writes the header; `comments` become `# ` lines, `keys` become `key:=value` pairs.
    pub fn create(
        path: &Path,
        info: &VolumeInfo,
        comments: &[String],
        keys: &[(String, String)],
    ) -> io::Result<Self> {
        let mut file = AtomicFile::create(path)?;
        file.write_all(header(info, comments, keys).as_bytes())?;
        Ok(NrrdWriter {
            file,
            dtype: info.dtype,
            remaining: info.voxel_count(),
        })
    }

    /// Appends voxels given as f32, rounded and saturated to an integer dtype.
    pub fn write_f32(&mut self, values: &[f32]) -> io::Result<()> {
        self.take(values.len())?;
        let mut buf = Vec::with_capacity(values.len() * self.dtype.size());
        macro_rules! put {
            ($t:ty) => {
                for &v in values {
                    buf.extend_from_slice(&(v.round() as $t).to_le_bytes());
                }
            };
        }
        match self.dtype {
            DType::U8 => put!(u8),
            DType::I8 => put!(i8),
            DType::U16 => put!(u16),
            DType::I16 => put!(i16),
            DType::U32 => put!(u32),
            DType::I32 => put!(i32),
            DType::F32 => values
                .iter()
                .for_each(|v| buf.extend_from_slice(&v.to_le_bytes())),
            DType::F64 => values
                .iter()
                .for_each(|v| buf.extend_from_slice(&(*v as f64).to_le_bytes())),
        }
        self.file.write_all(&buf)
    }

    /// Appends u8 voxels (label volumes).
    pub fn write_u8(&mut self, values: &[u8]) -> io::Result<()> {
        assert_eq!(self.dtype, DType::U8);
        self.take(values.len())?;
        self.file.write_all(values)
    }

    fn take(&mut self, n: usize) -> io::Result<()> {
        if n as u64 > self.remaining {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "more voxels than the NRRD header declares",
            ));
        }
        self.remaining -= n as u64;
        Ok(())
    }

    /// Renames the finished file into place; fails if fewer voxels than declared were written.
    pub fn finish(self) -> io::Result<()> {
        if self.remaining != 0 {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{} voxels short of the NRRD header", self.remaining),
            ));
        }
        self.file.commit()
    }
}

/// A u8 NRRD filled brick by brick in any order (label volumes): the file is laid out at
/// its full size first, each brick's rows are written at their offsets, and the file is
/// renamed into place by [`NrrdBrickWriter::finish`].
pub struct NrrdBrickWriter {
    tmp: tempfile::NamedTempFile,
    path: std::path::PathBuf,
    header_len: u64,
    dims: [u64; 3],
    written: u64,
}

impl NrrdBrickWriter {
    pub fn create(path: &Path, info: &VolumeInfo, comments: &[String]) -> io::Result<Self> {
        assert_eq!(info.dtype, DType::U8);
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        let mut tmp = tempfile::Builder::new()
            .prefix(".labels.")
            .suffix(".part")
            .tempfile_in(dir)?;
        let h = header(info, comments, &[]);
        tmp.write_all(h.as_bytes())?;
        tmp.as_file().set_len(h.len() as u64 + info.voxel_count())?;
        Ok(NrrdBrickWriter {
            tmp,
            path: path.to_path_buf(),
            header_len: h.len() as u64,
            dims: info.dims,
            written: 0,
        })
    }

    /// The file this writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `labels` (x fastest over `ext`, which must lie in the volume).
    pub fn write_box(&mut self, ext: &Extent, labels: &[u8]) -> io::Result<()> {
        assert_eq!(labels.len() as u64, ext.len());
        let sx = ext.shape()[0] as usize;
        let f = self.tmp.as_file();
        for (row, chunk) in labels.chunks(sx.max(1)).enumerate() {
            let y = ext.min[1] + (row as i64 % ext.shape()[1] as i64);
            let z = ext.min[2] + (row as i64 / ext.shape()[1] as i64);
            let at = crate::grid::global_index(self.dims, [ext.min[0], y, z]);
            f.write_all_at(chunk, self.header_len + at)?;
        }
        self.written += ext.len();
        Ok(())
    }

    pub fn finish(self) -> io::Result<()> {
        let n = self.dims[0] * self.dims[1] * self.dims[2];
        if self.written != n {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("label volume: {} of {n} voxels written", self.written),
            ));
        }
        crate::fsutil::set_default_permissions(self.tmp.as_file())?;
        self.tmp.as_file().sync_all()?;
        self.tmp.persist(&self.path).map_err(|e| e.error)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::BrickGrid;
    use crate::volume::{Endian, MappedVolume, Volume};

    #[test]
    fn bricks_written_out_of_order_make_the_same_volume_as_slabs() {
        let dims = [13, 7, 5];
        let info = VolumeInfo {
            dims,
            dtype: DType::U8,
            spacing: [0.5, 1.0, 2.0],
            origin: [1.0, 2.0, 3.0],
        };
        let value = |p: [i64; 3]| ((p[0] * 7 + p[1] * 3 + p[2] * 11) % 251) as u8;
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.nrrd");
        let b = dir.path().join("b.nrrd");
        let mut w = NrrdWriter::create(&a, &info, &[], &[]).unwrap();
        let all: Vec<u8> = Extent::from_dims(dims).points().map(value).collect();
        w.write_u8(&all).unwrap();
        w.finish().unwrap();
        let mut bw = NrrdBrickWriter::create(&b, &info, &[]).unwrap();
        let grid = BrickGrid::new(dims, [4, 3, 2], [0; 3]);
        for i in (0..grid.len()).rev() {
            let br = grid.brick(i);
            let l: Vec<u8> = br.core.points().map(value).collect();
            bw.write_box(&br.core, &l).unwrap();
        }
        assert!(!b.exists());
        bw.finish().unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let hl = header(&info, &[], &[]).len() as u64;
        let v = MappedVolume::open(&b, hl, Endian::Little, info).unwrap();
        let mut out = vec![0f32; 455];
        v.read_box(&Extent::from_dims(dims), &mut out);
        assert!(out.iter().zip(&all).all(|(x, y)| *x == *y as f32));
    }

    #[test]
    fn an_unfinished_brick_volume_is_refused_and_leaves_nothing() {
        let info = VolumeInfo {
            dims: [4, 4, 4],
            dtype: DType::U8,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.nrrd");
        let mut w = NrrdBrickWriter::create(&p, &info, &[]).unwrap();
        w.write_box(&Extent::new([0, 0, 0], [4, 4, 2]), &[1; 32])
            .unwrap();
        assert!(w.finish().is_err());
        assert!(!p.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
