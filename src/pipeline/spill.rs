//! Global arrays that may not fit the memory limit: the kept edge-points and their
//! offset-points, one fixed-size record per point. Small arrays stay in a `Vec`; large ones
//! live in a scratch file of the job's work folder mapped read-write (memmap2), so their
//! pages are file-backed — the kernel writes them back and drops them under memory
//! pressure, and they never count as anonymous memory. Either way the array reads and
//! writes as a slice, so no stage can tell the two apart and the results are the same.

use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};

use memmap2::MmapMut;

/// Records that may be kept as raw bytes of a mapped file.
///
/// # Safety
/// Every bit pattern of `Self`'s fields must be a valid value (no `bool`, `enum`,
/// reference or `Option`), so that a zero-filled file, or a record read back from one,
/// is a valid `Self`. Padding is allowed: the bytes are only ever read as `Self`.
pub unsafe trait Plain: Copy + Send + Sync + 'static {}

// SAFETY: numbers, every bit pattern valid.
unsafe impl Plain for u8 {}
unsafe impl Plain for u32 {}
unsafe impl Plain for u64 {}
unsafe impl Plain for f32 {}
unsafe impl Plain for f64 {}
// SAFETY: an array of plain records is plain.
unsafe impl<T: Plain, const N: usize> Plain for [T; N] {}
// SAFETY: `EdgePoint` is `u64`, `[f64; 3]`, `[f32; 3]`, `f32`, `f32` (plus tail padding).
unsafe impl Plain for crate::stage::edges::EdgePoint {}
// SAFETY: `Curvature` is `[f64; 6]` and `f64` (`repr(C)`, no padding).
unsafe impl Plain for crate::stage::implicit::Curvature {}
// SAFETY: `PackedOffset` holds only numbers (see its definition).
unsafe impl Plain for crate::stage::offsets::PackedOffset {}

/// An array of `len` plain records, zero-filled on creation.
pub struct Spill<T: Plain> {
    store: Store<T>,
    len: usize,
}

enum Store<T> {
    Memory(Vec<T>),
    Mapped { map: MmapMut, path: PathBuf },
}

impl<T: Plain> Spill<T> {
    /// In memory.
    pub fn in_memory(len: usize) -> Spill<T> {
        // SAFETY: `Plain` makes the all-zero pattern a valid `T`.
        let zero: T = unsafe { std::mem::zeroed() };
        Spill {
            store: Store::Memory(vec![zero; len]),
            len,
        }
    }

    /// In the file `path` (created, or truncated), mapped; the file is removed when the
    /// array is dropped. An empty array needs no file.
    pub fn mapped(path: &Path, len: usize) -> std::io::Result<Spill<T>> {
        let bytes = len
            .checked_mul(std::mem::size_of::<T>())
            .ok_or_else(|| std::io::Error::other("spill array too large"))?;
        if bytes == 0 {
            return Ok(Spill::in_memory(len));
        }
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)?;
        file.set_len(bytes as u64)?;
        // SAFETY: the file is ours (a fresh scratch file of the work folder, removed on
        // drop); nothing else maps or truncates it while the map lives.
        let map = unsafe { MmapMut::map_mut(&file)? };
        Ok(Spill {
            store: Store::Mapped {
                map,
                path: path.to_path_buf(),
            },
            len,
        })
    }

    /// In a file of `dir` named `name` when `mapped`, else in memory.
    pub fn new(dir: Option<&Path>, name: &str, len: usize) -> std::io::Result<Spill<T>> {
        match dir {
            Some(d) => {
                std::fs::create_dir_all(d)?;
                Spill::mapped(&d.join(name), len)
            }
            None => Ok(Spill::in_memory(len)),
        }
    }

    pub fn is_mapped(&self) -> bool {
        matches!(self.store, Store::Mapped { .. })
    }

    /// Bytes of the records.
    pub fn bytes(&self) -> u64 {
        (self.len * std::mem::size_of::<T>()) as u64
    }

    /// Bytes of anonymous memory held: the records in memory, none when mapped.
    pub fn heap_bytes(&self) -> u64 {
        if self.is_mapped() { 0 } else { self.bytes() }
    }
}

impl<T: Plain> Deref for Spill<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        match &self.store {
            Store::Memory(v) => v,
            // SAFETY: the map holds `len` records (its length was set from `len`), is
            // page-aligned (so aligned for `T`), and every bit pattern is a valid `T`.
            Store::Mapped { map, .. } => unsafe {
                std::slice::from_raw_parts(map.as_ptr() as *const T, self.len)
            },
        }
    }
}

impl<T: Plain> DerefMut for Spill<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        match &mut self.store {
            Store::Memory(v) => v,
            // SAFETY: as in `deref`, and the map is borrowed mutably through `self`.
            Store::Mapped { map, .. } => unsafe {
                std::slice::from_raw_parts_mut(map.as_mut_ptr() as *mut T, self.len)
            },
        }
    }
}

impl<'a, T: Plain> IntoIterator for &'a Spill<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl<T: Plain + std::fmt::Debug> std::fmt::Debug for Spill<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Spill")
            .field("len", &self.len)
            .field("mapped", &self.is_mapped())
            .finish()
    }
}

impl<T: Plain> Drop for Spill<T> {
    fn drop(&mut self) {
        if let Store::Mapped { path, .. } = &self.store {
            let _ = std::fs::remove_file(path);
        }
    }
}

impl<T: Plain> Default for Spill<T> {
    fn default() -> Self {
        Spill::in_memory(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapped_and_memory_arrays_hold_the_same_records_and_the_file_goes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.scratch");
        let mut m: Spill<[f64; 3]> = Spill::mapped(&path, 100_000).unwrap();
        let mut v: Spill<[f64; 3]> = Spill::in_memory(100_000);
        assert!(m.is_mapped() && !v.is_mapped());
        assert!(m.iter().all(|r| *r == [0.0; 3]));
        for (k, (a, b)) in m.iter_mut().zip(v.iter_mut()).enumerate() {
            *a = [k as f64, -(k as f64), 0.5];
            *b = *a;
        }
        assert_eq!(&m[..], &v[..]);
        assert_eq!((m.heap_bytes(), v.heap_bytes()), (0, 2_400_000));
        assert_eq!(m[99_999], [99_999.0, -99_999.0, 0.5]);
        assert_eq!(
            std::fs::metadata(&path).unwrap().len(),
            100_000 * 24,
            "the records are in the file"
        );
        drop(m);
        assert!(!path.exists(), "the scratch file is removed with its array");
        let e: Spill<u64> = Spill::mapped(&dir.path().join("e"), 0).unwrap();
        assert!(e.is_empty() && !dir.path().join("e").exists());
    }
}
