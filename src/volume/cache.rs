//! Decoding compressed volumes once into an unnamed raw cache file that is then mapped — so
//! a gzip NRRD of any size costs disk, not memory. A [`Decoder`] streams the voxels in order;
//! a [`BlockDecoder`] (a chunked format, Zarr) writes disjoint runs of them at their places.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use super::{BlockDecoder, Decoder, VolumeError, VolumeInfo};

/// Counts what passes through, so a decoder that writes too little or too much is caught.
struct Counting<W> {
    inner: W,
    written: u64,
    limit: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.written + buf.len() as u64 > self.limit {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "decoded data is longer than the header says",
            ));
        }
        let n = self.inner.write(buf)?;
        self.written += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

fn cache_file(dir: Option<&Path>) -> Result<(File, PathBuf), VolumeError> {
    let dir = dir
        .map(Path::to_path_buf)
        .unwrap_or_else(std::env::temp_dir);
    let file = tempfile::tempfile_in(&dir).map_err(|e| VolumeError::io(&dir, e))?;
    Ok((file, dir))
}

/// Runs `decoder` into a fresh unnamed file in `dir` (the system temporary folder when
/// `None`) and checks it wrote exactly the volume's bytes.
pub fn decode_to_cache(
    source: &Path,
    info: &VolumeInfo,
    decoder: &mut dyn Decoder,
    dir: Option<&Path>,
) -> Result<File, VolumeError> {
    let (file, dir) = cache_file(dir)?;
    let mut out = Counting {
        inner: BufWriter::with_capacity(1 << 20, file),
        written: 0,
        limit: info.byte_len(),
    };
    decoder.decode(&mut out)?;
    out.flush().map_err(|e| VolumeError::io(&dir, e))?;
    if out.written != info.byte_len() {
        return Err(VolumeError::Truncated {
            path: source.to_path_buf(),
            expected: info.byte_len(),
            found: out.written,
            at: " after decoding".into(),
        });
    }
    out.inner
        .into_inner()
        .map_err(|e| VolumeError::io(&dir, e.into_error()))
}

/// The cache file of a [`BlockDecoder`]: runs of bytes written at their offsets, each
/// inside the volume, their lengths counted.
pub struct BlockWriter {
    file: File,
    dir: PathBuf,
    len: u64,
    written: u64,
}

impl BlockWriter {
    /// Writes `bytes` at byte `offset` of the volume (x fastest, in the source's dtype and
    /// endianness).
    pub fn write_at(&mut self, offset: u64, bytes: &[u8]) -> Result<(), VolumeError> {
        let end = offset.checked_add(bytes.len() as u64);
        if end.is_none_or(|e| e > self.len) {
            return Err(VolumeError::io(
                &self.dir,
                io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!(
                        "a decoded block of {} bytes at {offset} ends past the volume's {} bytes",
                        bytes.len(),
                        self.len
                    ),
                ),
            ));
        }
        self.file
            .write_all_at(bytes, offset)
            .map_err(|e| VolumeError::io(&self.dir, e))?;
        self.written += bytes.len() as u64;
        Ok(())
    }
}

/// Runs `decoder` into a fresh unnamed file of the volume's length in `dir` (the system
/// temporary folder when `None`) and checks its blocks added up to the volume's bytes (they
/// are disjoint by the decoder's contract).
pub fn decode_blocks_to_cache(
    source: &Path,
    info: &VolumeInfo,
    decoder: &mut dyn BlockDecoder,
    dir: Option<&Path>,
) -> Result<File, VolumeError> {
    let (file, dir) = cache_file(dir)?;
    file.set_len(info.byte_len())
        .map_err(|e| VolumeError::io(&dir, e))?;
    let mut out = BlockWriter {
        file,
        dir,
        len: info.byte_len(),
        written: 0,
    };
    decoder.decode(&mut out)?;
    if out.written != info.byte_len() {
        return Err(VolumeError::Truncated {
            path: source.to_path_buf(),
            expected: info.byte_len(),
            found: out.written,
            at: " after decoding".into(),
        });
    }
    Ok(out.file)
}
