//! The one memory-mapped volume every reader ends in, and its clamped box reads.

use std::fs::File;
use std::path::Path;

use memmap2::Mmap;

use super::DType;
use super::dtype::{Endian, decode_into};
use super::{Volume, VolumeError, VolumeInfo};
use crate::grid::Extent;

/// Voxels stored contiguously (x fastest) in a mapped file.
pub struct MappedVolume {
    info: VolumeInfo,
    map: Mmap,
    offset: usize,
    endian: Endian,
    /// Keeps an unnamed cache file alive for as long as it is mapped.
    _cache: Option<File>,
}

fn map_file(file: &File, path: &Path) -> Result<Mmap, VolumeError> {
    // SAFETY: memmap2 requires that the file is not modified (truncated, written) by anyone
    // while it is mapped. Inputs are CT volumes the user hands us to read; ctmesh never
    // writes them, and a cache file is unnamed and private to this process. If another
    // process truncates an input mid-run, reads past the new end fault (SIGBUS) — the
    // documented cost of mapping, which `ripgrep` and every mmap reader accept.
    unsafe { Mmap::map(file) }.map_err(|e| VolumeError::io(path, e))
}

impl MappedVolume {
    /// Maps `path`, whose voxels start at byte `offset`.
    pub fn open(
        path: &Path,
        offset: u64,
        endian: Endian,
        info: VolumeInfo,
    ) -> Result<Self, VolumeError> {
        let file = File::open(path).map_err(|e| VolumeError::io(path, e))?;
        let len = file.metadata().map_err(|e| VolumeError::io(path, e))?.len();
        let need = info.byte_len();
        if len < offset.saturating_add(need) {
            return Err(VolumeError::Truncated {
                path: path.to_path_buf(),
                expected: need,
                found: len.saturating_sub(offset),
                at: format!(" from offset {offset}"),
            });
        }
        let map = map_file(&file, path)?;
        Ok(MappedVolume {
            info,
            map,
            offset: offset as usize,
            endian,
            _cache: None,
        })
    }

    /// Maps a cache file holding exactly the decoded voxels of `source`.
    pub fn from_cache(
        file: File,
        source: &Path,
        endian: Endian,
        info: VolumeInfo,
    ) -> Result<Self, VolumeError> {
        let map = map_file(&file, source)?;
        if (map.len() as u64) < info.byte_len() {
            return Err(VolumeError::Truncated {
                path: source.to_path_buf(),
                expected: info.byte_len(),
                found: map.len() as u64,
                at: " after decoding".into(),
            });
        }
        Ok(MappedVolume {
            info,
            map,
            offset: 0,
            endian,
            _cache: Some(file),
        })
    }

    /// The raw bytes of every voxel, in global linear order and the file's byte order
    /// (for fingerprinting the input of a resumable job).
    pub fn data(&self) -> &[u8] {
        &self.map[self.offset..self.offset + self.info.byte_len() as usize]
    }
}

impl Volume for MappedVolume {
    fn info(&self) -> &VolumeInfo {
        &self.info
    }

    fn read_box(&self, ext: &Extent, out: &mut [f32]) {
        let (dt, endian) = (self.info.dtype, self.endian);
        self.read_rows(ext, out, |bytes, o| decode_into(dt, endian, bytes, o));
    }

    fn read_box_u16(&self, ext: &Extent, out: &mut [u16]) -> bool {
        if self.info.dtype != DType::U16 {
            return false;
        }
        // The byte order chosen once per box, not per sample.
        match self.endian {
            Endian::Little => self.read_rows(ext, out, |b, o| copy_u16(b, o, u16::from_le_bytes)),
            Endian::Big => self.read_rows(ext, out, |b, o| copy_u16(b, o, u16::from_be_bytes)),
        }
        true
    }
}

impl MappedVolume {
    /// The clamped box read of [`Volume::read_box`], `decode` turning the bytes of the part
    /// of a row inside the volume into its samples.
    fn read_rows<T: Copy>(&self, ext: &Extent, out: &mut [T], decode: impl Fn(&[u8], &mut [T])) {
        assert_eq!(
            out.len() as u64,
            ext.len(),
            "read_box: buffer does not match the extent"
        );
        if out.is_empty() {
            return;
        }
        let d = self.info.dims;
        let dt = self.info.dtype;
        let size = dt.size();
        let clamp = |v: i64, a: usize| v.clamp(0, d[a] as i64 - 1) as u64;
        let sx = ext.shape()[0] as usize;
        // The part of each row inside the volume; the rest replicates the edge voxels.
        let x_in0 = ext.min[0].clamp(0, d[0] as i64);
        let x_in1 = ext.max[0].clamp(0, d[0] as i64);
        let inside = x_in1 > x_in0;
        let (lead, inner, x0) = if inside {
            (
                (x_in0 - ext.min[0]) as usize,
                (x_in1 - x_in0) as usize,
                x_in0 as u64,
            )
        } else {
            // The whole row lies beyond one face: every voxel is that face's edge voxel.
            let beyond_far = ext.max[0] > 0;
            (
                if beyond_far { sx } else { 0 },
                1,
                if beyond_far { d[0] - 1 } else { 0 },
            )
        };
        // The first byte of the in-volume part of row (y, z): rows are a few hundred bytes
        // far apart in the file, so each starts with a cache (and TLB) miss; fetching a few
        // rows ahead hides it.
        let row_start = |y: i64, z: i64| {
            self.offset + (x0 + d[0] * (clamp(y, 1) + d[1] * clamp(z, 2))) as usize * size
        };
        let row_bytes = inner * size;
        let ny = ext.shape()[1] as usize;
        let rows = out.len() / sx;
        let row_at =
            |r: usize| row_start(ext.min[1] + (r % ny) as i64, ext.min[2] + (r / ny) as i64);
        for r in 0..PREFETCH_ROWS.min(rows) {
            prefetch(&self.map, row_at(r), row_bytes);
        }
        for (r, o) in out.chunks_exact_mut(sx).enumerate() {
            if r + PREFETCH_ROWS < rows {
                prefetch(&self.map, row_at(r + PREFETCH_ROWS), row_bytes);
            }
            let b = row_at(r);
            if inside {
                decode(&self.map[b..b + row_bytes], &mut o[lead..lead + inner]);
                let first = o[lead];
                let last = o[lead + inner - 1];
                o[..lead].fill(first);
                o[lead + inner..].fill(last);
            } else {
                let v = &mut o[..1];
                decode(&self.map[b..b + size], v);
                let v = v[0];
                o.fill(v);
            }
        }
    }
}

/// 16-bit samples from their bytes, `from` their byte order.
#[inline(always)]
fn copy_u16(bytes: &[u8], out: &mut [u16], from: impl Fn([u8; 2]) -> u16) {
    for (v, b) in out.iter_mut().zip(bytes.chunks_exact(2)) {
        *v = from([b[0], b[1]]);
    }
}

/// How many rows ahead [`MappedVolume::read_box`] asks for.
const PREFETCH_ROWS: usize = 8;

/// Asks the CPU to fetch `bytes[at..at + len]` into its caches (a hint: no effect on values,
/// none on other architectures).
#[inline]
fn prefetch(bytes: &[u8], at: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let end = (at + len).min(bytes.len());
        let mut p = at;
        while p < end {
            // SAFETY: a prefetch never faults and has no visible effect; the address lies
            // inside `bytes`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(bytes.as_ptr().add(p) as *const i8) };
            p += 64;
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (bytes, at, len);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn volume(dims: [u64; 3], endian: Endian) -> (tempfile::NamedTempFile, MappedVolume) {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(b"HEADER").unwrap();
        let n = dims[0] * dims[1] * dims[2];
        for i in 0..n {
            let v = (i as u16).wrapping_mul(7);
            let b = match endian {
                Endian::Little => v.to_le_bytes(),
                Endian::Big => v.to_be_bytes(),
            };
            f.write_all(&b).unwrap();
        }
        f.flush().unwrap();
        let info = VolumeInfo {
            dims,
            dtype: DType::U16,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        };
        let v = MappedVolume::open(f.path(), 6, endian, info).unwrap();
        (f, v)
    }

    /// Brute-force clamped lookup, written independently of `read_box`.
    fn expected(dims: [u64; 3], p: [i64; 3]) -> f32 {
        let c: Vec<u64> = (0..3)
            .map(|a| p[a].max(0).min(dims[a] as i64 - 1) as u64)
            .collect();
        let i = c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        (i as u16).wrapping_mul(7) as f32
    }

    #[test]
    fn padded_reads_equal_the_clamped_whole_volume_at_corners_faces_and_interior() {
        let dims = [13, 7, 9];
        for endian in [Endian::Little, Endian::Big] {
            let (_f, v) = volume(dims, endian);
            let boxes = [
                Extent::new([-3, -3, -3], [4, 4, 4]),  // corner, reaching out
                Extent::new([10, 5, 7], [17, 11, 12]), // far corner
                Extent::new([-2, 2, 3], [15, 5, 6]),   // through both x faces
                Extent::new([3, 2, 2], [8, 5, 7]),     // interior
                Extent::new([-6, -1, 2], [-1, 3, 4]),  // entirely beyond the x=0 face
                Extent::new([14, 0, 0], [19, 2, 2]),   // entirely beyond the far x face
                Extent::new([0, 0, 0], [13, 7, 9]),    // the whole volume
            ];
            for e in boxes {
                let mut out = vec![0f32; e.len() as usize];
                v.read_box(&e, &mut out);
                let mut raw = vec![0u16; e.len() as usize];
                assert!(
                    v.read_box_u16(&e, &mut raw),
                    "a u16 volume reads its own samples"
                );
                for (n, p) in e.points().enumerate() {
                    assert_eq!(out[n], expected(dims, p), "{endian:?} box {e:?} at {p:?}");
                    assert_eq!(
                        raw[n] as f32,
                        expected(dims, p),
                        "u16: {endian:?} box {e:?} at {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn only_a_sixteen_bit_unsigned_volume_reads_its_own_samples() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(&[7u8; 64]).unwrap();
        f.flush().unwrap();
        for dtype in [DType::U8, DType::I16, DType::F32] {
            let info = VolumeInfo {
                dims: [2, 2, 2],
                dtype,
                spacing: [1.0; 3],
                origin: [0.0; 3],
            };
            let v = MappedVolume::open(f.path(), 0, Endian::Little, info).unwrap();
            let mut raw = vec![1u16; 8];
            assert!(
                !v.read_box_u16(&Extent::new([0; 3], [2; 3]), &mut raw),
                "{dtype:?}"
            );
            assert_eq!(raw, vec![1u16; 8], "{dtype:?}: the buffer is left alone");
        }
    }

    #[test]
    fn a_file_shorter_than_the_header_says_is_refused() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(&[0u8; 100]).unwrap();
        let info = VolumeInfo {
            dims: [10, 10, 1],
            dtype: DType::U8,
            spacing: [1.0; 3],
            origin: [0.0; 3],
        };
        let err = MappedVolume::open(f.path(), 8, Endian::Little, info)
            .err()
            .unwrap();
        let msg = err.to_string();
        assert!(
            msg.contains("expected 100 bytes from offset 8, found 92"),
            "{msg}"
        );
    }
}
