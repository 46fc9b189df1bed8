//! Voxel types and their conversion to f32.

use serde::{Deserialize, Serialize};

/// A voxel type, spelled as for `--dtype`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    F32,
    F64,
}

/// Byte order of multi-byte voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Endian {
    Little,
    Big,
}

impl DType {
    pub const ALL: [DType; 8] = [
        DType::U8,
        DType::I8,
        DType::U16,
        DType::I16,
        DType::U32,
        DType::I32,
        DType::F32,
        DType::F64,
    ];

    /// Bytes per voxel.
    pub fn size(self) -> usize {
        match self {
            DType::U8 | DType::I8 => 1,
            DType::U16 | DType::I16 => 2,
            DType::U32 | DType::I32 | DType::F32 => 4,
            DType::F64 => 8,
        }
    }

    /// The `--dtype` spelling.
    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "u8",
            DType::I8 => "i8",
            DType::U16 => "u16",
            DType::I16 => "i16",
            DType::U32 => "u32",
            DType::I32 => "i32",
            DType::F32 => "f32",
            DType::F64 => "f64",
        }
    }

    /// Parses the `--dtype` spelling.
    pub fn parse(s: &str) -> Option<DType> {
        DType::ALL.into_iter().find(|d| d.name() == s)
    }

    pub fn is_float(self) -> bool {
        matches!(self, DType::F32 | DType::F64)
    }

    /// The smallest and largest value an integer type holds; `None` for floats.
    pub fn limits(self) -> Option<(f64, f64)> {
        match self {
            DType::U8 => Some((0.0, u8::MAX as f64)),
            DType::I8 => Some((i8::MIN as f64, i8::MAX as f64)),
            DType::U16 => Some((0.0, u16::MAX as f64)),
            DType::I16 => Some((i16::MIN as f64, i16::MAX as f64)),
            DType::U32 => Some((0.0, u32::MAX as f64)),
            DType::I32 => Some((i32::MIN as f64, i32::MAX as f64)),
            DType::F32 | DType::F64 => None,
        }
    }
}

impl std::fmt::Display for DType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

crate::simd::kernel! {
    /// Converts `out.len()` voxels stored in `bytes` (exactly `out.len() · dtype.size()` bytes)
    /// to f32. One match per call, a tight loop per type; compiled for AVX2 too, chosen at run
    /// time (exact conversions either way).
    pub fn decode_into(dtype: DType, endian: Endian, bytes: &[u8], out: &mut [f32]) {
        assert_eq!(
            bytes.len(),
            out.len() * dtype.size(),
            "decode_into: length mismatch"
        );
        macro_rules! conv {
            ($t:ty, $n:expr) => {{
                let it = bytes.chunks_exact($n).zip(out.iter_mut());
                match endian {
                    Endian::Little => {
                        it.for_each(|(b, o)| *o = <$t>::from_le_bytes(b.try_into().unwrap()) as f32)
                    }
                    Endian::Big => {
                        it.for_each(|(b, o)| *o = <$t>::from_be_bytes(b.try_into().unwrap()) as f32)
                    }
                }
            }};
        }
        match dtype {
            DType::U8 => bytes
                .iter()
                .zip(out.iter_mut())
                .for_each(|(b, o)| *o = *b as f32),
            DType::I8 => bytes
                .iter()
                .zip(out.iter_mut())
                .for_each(|(b, o)| *o = *b as i8 as f32),
            DType::U16 => conv!(u16, 2),
            DType::I16 => conv!(i16, 2),
            DType::U32 => conv!(u32, 4),
            DType::I32 => conv!(i32, 4),
            DType::F32 => conv!(f32, 4),
            DType::F64 => conv!(f64, 8),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_every_type_in_both_byte_orders() {
        let cases: [(DType, Vec<u8>, f32); 8] = [
            (DType::U8, vec![200], 200.0),
            (DType::I8, vec![0xF6], -10.0),
            (DType::U16, 40000u16.to_le_bytes().to_vec(), 40000.0),
            (DType::I16, (-1234i16).to_le_bytes().to_vec(), -1234.0),
            (DType::U32, 3_000_000u32.to_le_bytes().to_vec(), 3_000_000.0),
            (DType::I32, (-70000i32).to_le_bytes().to_vec(), -70000.0),
            (DType::F32, 1.5f32.to_le_bytes().to_vec(), 1.5),
            (DType::F64, (-2.25f64).to_le_bytes().to_vec(), -2.25),
        ];
        for (dt, le, want) in cases {
            let mut out = [0.0f32];
            decode_into(dt, Endian::Little, &le, &mut out);
            assert_eq!(out[0], want, "{dt} little");
            let be: Vec<u8> = le.iter().rev().copied().collect();
            decode_into(dt, Endian::Big, &be, &mut out);
            assert_eq!(out[0], want, "{dt} big");
            assert_eq!(DType::parse(dt.name()), Some(dt));
        }
    }
}
