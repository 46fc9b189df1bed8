//! NRRD and MetaImage readers end to end.
//!
//! Good inputs: fixtures written by independent writers (pynrrd, SimpleITK) and hand-written
//! headers (scripts/make_fixtures_nrrd_mha.py, all read back by ITK when made). Each holds a
//! known formula of the voxel index, checked at every voxel, plus dims, dtype, spacing and
//! origin.
//!
//! Bad inputs: built in a temporary folder and run through the `ctmesh info` binary, which
//! must exit non-zero with exactly one stderr line naming the file and the field at fault,
//! and never panic.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use ctmesh::grid::Extent;
use ctmesh::volume::{self, DType, OpenOptions, Volume};

const DIMS: [u64; 3] = [7, 5, 3];
const PLACED: ([f64; 3], [f64; 3]) = ([0.5, 0.25, 2.0], [-1.0, 2.5, 10.0]);
const UNIT: ([f64; 3], [f64; 3]) = ([1.0; 3], [0.0; 3]);

/// The fixture formula (see the script): f = i + 10 j + 100 k, per type.
fn expected(dtype: DType, [i, j, k]: [i64; 3]) -> f32 {
    let f = (i + 10 * j + 100 * k) as f64;
    (match dtype {
        DType::U8 => f,
        DType::I8 => f - 128.0,
        DType::U16 => f + 60000.0,
        DType::I16 => f - 30000.0,
        DType::U32 => 65537.0 * f,
        DType::I32 => 65537.0 * f - 8_000_000.0,
        DType::F32 => f / 4.0 - 20.5,
        DType::F64 => f / 8.0 - 3.0,
    }) as f32
}

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// Opens a fixture and checks its header and every voxel.
fn check(rel: &str, dtype: DType, dims: [u64; 3], (spacing, origin): ([f64; 3], [f64; 3])) {
    let cache = tempfile::tempdir().unwrap();
    let opts = OpenOptions {
        cache_dir: Some(cache.path().to_path_buf()),
        ..OpenOptions::default()
    };
    let v = volume::open(&data(rel), &opts).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let info = v.info();
    assert_eq!(info.dims, dims, "{rel} dims");
    assert_eq!(info.dtype, dtype, "{rel} dtype");
    assert_eq!(info.spacing, spacing, "{rel} spacing");
    assert_eq!(info.origin, origin, "{rel} origin");
    let ext = Extent::new([0; 3], dims.map(|d| d as i64));
    let mut out = vec![f32::NAN; ext.len() as usize];
    v.read_box(&ext, &mut out);
    for (n, p) in ext.points().enumerate() {
        assert_eq!(out[n], expected(dtype, p), "{rel} voxel {p:?}");
    }
}

#[test]
fn pynrrd_attached_raw_and_gzip_in_both_byte_orders() {
    check("nrrd/u8_raw.nrrd", DType::U8, DIMS, PLACED);
    check(
        "nrrd/i8_raw.nrrd",
        DType::I8,
        DIMS,
        ([0.7, 0.8, 0.9], [0.0; 3]),
    );
    check("nrrd/i16_gzip.nrrd", DType::I16, DIMS, PLACED);
    check("nrrd/u16_big_raw.nrrd", DType::U16, DIMS, PLACED);
    check("nrrd/u32_big_gzip.nrrd", DType::U32, DIMS, UNIT);
    check("nrrd/i32_raw.nrrd", DType::I32, DIMS, UNIT);
}

#[test]
fn pynrrd_detached_raw_gzip_and_text() {
    check("nrrd/f32_detached.nhdr", DType::F32, DIMS, PLACED);
    check("nrrd/f64_detached_gz.nhdr", DType::F64, DIMS, PLACED);
    check("nrrd/i16_text.nrrd", DType::I16, DIMS, UNIT);
}

#[test]
fn nrrd_byte_skip_positive_and_minus_one_and_line_skip() {
    // 16 junk bytes before and a trailer after the data.
    check("nrrd/byte_skip.nhdr", DType::U16, DIMS, PLACED);
    // Data are the last bytes of the file, after a preamble of unstated length.
    check("nrrd/byte_skip_minus1.nhdr", DType::U16, DIMS, PLACED);
    // Three text lines, then two bytes, then the data.
    check("nrrd/line_skip.nhdr", DType::U16, DIMS, PLACED);
    // Attached: line and byte skip count from the end of the header.
    check("nrrd/attached_line_skip.nrrd", DType::U16, DIMS, PLACED);
    // gzip: the byte skip counts decompressed bytes (as teem does).
    check("nrrd/gzip_byte_skip.nhdr", DType::U16, DIMS, PLACED);
}

#[test]
fn nrrd_two_dimensional_and_four_dimensional_with_a_size_one_axis() {
    check(
        "nrrd/slice_2d.nrrd",
        DType::F32,
        [7, 5, 1],
        ([0.5, 0.25, 1.0], [0.0; 3]),
    );
    check("nrrd/signed_char_4d.nrrd", DType::I8, DIMS, PLACED);
}

#[test]
fn simpleitk_metaimage_local_and_detached_plain_and_compressed() {
    check("mha/u16.mha", DType::U16, DIMS, PLACED);
    check("mha/f32_compressed.mha", DType::F32, DIMS, PLACED);
    check("mha/i16.mhd", DType::I16, DIMS, PLACED);
    check("mha/u8_compressed.mhd", DType::U8, DIMS, PLACED);
    check("mha/i8.mha", DType::I8, DIMS, PLACED);
    check("mha/u32_compressed.mha", DType::U32, DIMS, PLACED);
    check("mha/i32.mhd", DType::I32, DIMS, PLACED);
    check("mha/f64_compressed.mhd", DType::F64, DIMS, PLACED);
    check(
        "mha/u8_2d.mha",
        DType::U8,
        [7, 5, 1],
        ([0.5, 0.25, 1.0], [-1.0, 2.5, 0.0]),
    );
}

#[test]
fn metaimage_msb_header_size_long_and_text() {
    check("mha/i16_msb.mha", DType::I16, DIMS, PLACED);
    check("mha/header_size_minus1.mhd", DType::U16, DIMS, PLACED);
    check("mha/header_size_40.mhd", DType::U16, DIMS, PLACED);
    // MET_LONG is 32-bit; zlib data end at CompressedDataSize, before trailing bytes.
    check("mha/long_zlib_size.mha", DType::I32, DIMS, PLACED);
    check("mha/f32_text.mha", DType::F32, DIMS, PLACED);
}

// ---------------------------------------------------------------------------------------
// Bad inputs through the binary.

const NRRD_U16: &str = "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 7 5 3\nendian: little\n";

fn u16_bytes(n: usize) -> Vec<u8> {
    (0..n as u16).flat_map(|v| v.to_le_bytes()).collect()
}

fn gz(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn cat(a: &str, b: &[u8]) -> Vec<u8> {
    let mut v = a.as_bytes().to_vec();
    v.extend_from_slice(b);
    v
}

struct Bad {
    /// The input file and its contents.
    name: &'static str,
    contents: Vec<u8>,
    /// Other files beside it.
    extra: Vec<(&'static str, Vec<u8>)>,
    /// The file the message must name (the input unless a data file is at fault).
    names: &'static str,
    /// Text the message must hold: the field, or what is wrong.
    field: &'static str,
}

fn bad(name: &'static str, contents: Vec<u8>, field: &'static str) -> Bad {
    Bad {
        name,
        contents,
        extra: vec![],
        names: name,
        field,
    }
}

fn nrrd_cases() -> Vec<Bad> {
    let full = u16_bytes(105);
    vec![
        bad(
            "truncated.nrrd",
            cat(&format!("{NRRD_U16}encoding: raw\n\n"), &full[..150]),
            "data is shorter than the header says: expected 210 bytes",
        ),
        bad(
            "truncated_gzip.nrrd",
            cat(&format!("{NRRD_U16}encoding: gzip\n\n"), &gz(&full[..150])),
            "expected 210 bytes after decoding, found 150",
        ),
        bad(
            "corrupt_gzip.nrrd",
            cat(
                &format!("{NRRD_U16}encoding: gzip\n\n"),
                b"\x1f\x8bnot really gzip data",
            ),
            "compressed data",
        ),
        bad(
            "skip_past_end.nrrd",
            cat(
                &format!("{NRRD_U16}encoding: raw\nbyte skip: 5000\n\n"),
                &full,
            ),
            "field 'byte skip'",
        ),
        bad(
            "skip_minus1_short.nrrd",
            cat(
                &format!("{NRRD_U16}encoding: raw\nbyte skip: -1\n\n"),
                &full[..100],
            ),
            "field 'byte skip'",
        ),
        bad(
            "line_skip_past_end.nrrd",
            cat(
                &format!("{NRRD_U16}encoding: raw\nline skip: 9\n\n"),
                b"one\ntwo\n",
            ),
            "field 'line skip'",
        ),
        bad(
            "unknown_type.nrrd",
            cat(
                "NRRD0004\ntype: uint12\ndimension: 3\nsizes: 7 5 3\nencoding: raw\n\n",
                &full,
            ),
            "field 'type'",
        ),
        bad(
            "int64.nrrd",
            cat(
                "NRRD0004\ntype: int64\ndimension: 3\nsizes: 7 5 3\nendian: little\nencoding: raw\n\n",
                &full,
            ),
            "field 'type': 64-bit",
        ),
        bad(
            "missing_data_file.nhdr",
            format!("{NRRD_U16}encoding: raw\ndata file: nowhere.raw\n").into_bytes(),
            "field 'data file'",
        ),
        bad(
            "list_data_file.nhdr",
            format!("{NRRD_U16}encoding: raw\ndata file: LIST\na.raw\n").into_bytes(),
            "field 'data file'",
        ),
        bad(
            "zero_size.nrrd",
            cat(
                "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 7 0 3\nencoding: raw\n\n",
                &full,
            ),
            "field 'sizes'",
        ),
        bad(
            "negative_size.nrrd",
            cat(
                "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 7 -5 3\nencoding: raw\n\n",
                &full,
            ),
            "field 'sizes'",
        ),
        bad(
            "missing_sizes.nrrd",
            cat(
                "NRRD0004\ntype: uint8\ndimension: 3\nencoding: raw\n\n",
                &full,
            ),
            "field 'sizes'",
        ),
        bad(
            "bad_spacing.nrrd",
            cat(
                &format!("{NRRD_U16}spacings: 1 abc 1\nencoding: raw\n\n"),
                &full,
            ),
            "field 'spacings'",
        ),
        bad(
            "rotated.nrrd",
            cat(
                &format!(
                    "{NRRD_U16}space: RAS\nspace directions: (0.8,0.6,0) (-0.6,0.8,0) (0,0,1)\n\
                     encoding: raw\n\n"
                ),
                &full,
            ),
            "field 'space directions': rotated or sheared axes are not supported, expected a \
             diagonal matrix, got (0.8,0.6,0) (-0.6,0.8,0) (0,0,1)",
        ),
        bad(
            "flipped.nrrd",
            cat(
                &format!(
                    "{NRRD_U16}space: RAS\nspace directions: (-1,0,0) (0,1,0) (0,0,1)\n\
                     encoding: raw\n\n"
                ),
                &full,
            ),
            "field 'space directions': axis 0 is flipped",
        ),
        bad(
            "no_endian.nrrd",
            cat(
                "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 7 5 3\nencoding: raw\n\n",
                &full,
            ),
            "field 'endian'",
        ),
        bad(
            "bzip2.nrrd",
            cat(&format!("{NRRD_U16}encoding: bzip2\n\n"), &full),
            "field 'encoding'",
        ),
        bad(
            "huge.nrrd",
            cat(
                "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4294967296 4294967296 2\n\
                 encoding: raw\n\n",
                &full,
            ),
            "field 'sizes'",
        ),
        bad("bad_magic.nrrd", cat("NRRD9\n", &full), "field 'magic'"),
        bad("binary.nrrd", full.clone(), "field 'magic'"),
        bad("empty.nrrd", vec![], "field 'magic'"),
        bad(
            "text_short.nrrd",
            b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 7 5 3\nencoding: text\n\n1 2 3\n"
                .to_vec(),
            "text data end after 3 values, expected 105",
        ),
        Bad {
            name: "detached_truncated.nhdr",
            contents: format!("{NRRD_U16}encoding: raw\ndata file: short.raw\n").into_bytes(),
            extra: vec![("short.raw", full[..20].to_vec())],
            names: "short.raw",
            field: "data is shorter than the header says",
        },
    ]
}

const MHA_HEAD: &str = "ObjectType = Image\nNDims = 3\nDimSize = 7 5 3\nElementType = MET_USHORT\n";

fn mha_cases() -> Vec<Bad> {
    let full = u16_bytes(105);
    vec![
        bad(
            "truncated.mha",
            cat(
                &format!("{MHA_HEAD}ElementDataFile = LOCAL\n"),
                &full[..150],
            ),
            "data is shorter than the header says: expected 210 bytes",
        ),
        bad(
            "truncated_zlib.mha",
            cat(
                &format!("{MHA_HEAD}CompressedData = True\nElementDataFile = LOCAL\n"),
                &zlib(&full[..200]),
            ),
            "expected 210 bytes after decoding, found 200",
        ),
        bad(
            "corrupt_zlib.mha",
            cat(
                &format!("{MHA_HEAD}CompressedData = True\nElementDataFile = LOCAL\n"),
                b"this is no zlib stream",
            ),
            "compressed data",
        ),
        bad(
            "compressed_size_past_end.mha",
            cat(
                &format!(
                    "{MHA_HEAD}CompressedData = True\nCompressedDataSize = 99999\n\
                     ElementDataFile = LOCAL\n"
                ),
                &zlib(&full),
            ),
            "field 'CompressedDataSize'",
        ),
        bad(
            "header_size_too_large.mha",
            cat(
                &format!("HeaderSize = 100000\n{MHA_HEAD}ElementDataFile = LOCAL\n"),
                &full,
            ),
            "field 'HeaderSize'",
        ),
        bad(
            "header_size_minus1_short.mha",
            cat(
                &format!("HeaderSize = -1\n{MHA_HEAD}ElementDataFile = LOCAL\n"),
                &full[..9],
            ),
            "field 'HeaderSize'",
        ),
        bad(
            "unknown_type.mha",
            cat(
                "NDims = 3\nDimSize = 7 5 3\nElementType = MET_UINT12\nElementDataFile = LOCAL\n",
                &full,
            ),
            "field 'ElementType'",
        ),
        bad(
            "long_long.mha",
            cat(
                "NDims = 3\nDimSize = 7 5 3\nElementType = MET_LONG_LONG\nElementDataFile = LOCAL\n",
                &full,
            ),
            "field 'ElementType': 64-bit",
        ),
        bad(
            "missing_data_file.mhd",
            format!("{MHA_HEAD}ElementDataFile = nowhere.raw\n").into_bytes(),
            "field 'ElementDataFile'",
        ),
        bad(
            "no_element_data_file.mha",
            MHA_HEAD.as_bytes().to_vec(),
            "field 'ElementDataFile'",
        ),
        bad(
            "zero_size.mha",
            cat(
                "NDims = 3\nDimSize = 7 0 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n",
                &full,
            ),
            "field 'DimSize'",
        ),
        bad(
            "negative_size.mha",
            cat(
                "NDims = 3\nDimSize = -7 5 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n",
                &full,
            ),
            "field 'DimSize'",
        ),
        bad(
            "missing_sizes.mha",
            cat(
                "NDims = 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n",
                &full,
            ),
            "field 'DimSize'",
        ),
        bad(
            "bad_spacing.mha",
            cat(
                &format!("{MHA_HEAD}ElementSpacing = 1 one 1\nElementDataFile = LOCAL\n"),
                &full,
            ),
            "field 'ElementSpacing'",
        ),
        bad(
            "rotated.mha",
            cat(
                &format!(
                    "{MHA_HEAD}TransformMatrix = 0.8 0.6 0 -0.6 0.8 0 0 0 1\n\
                     ElementDataFile = LOCAL\n"
                ),
                &full,
            ),
            "field 'TransformMatrix': rotated or sheared axes are not supported, expected a \
             diagonal matrix, got 0.8 0.6 0 -0.6 0.8 0 0 0 1",
        ),
        bad(
            "channels.mha",
            cat(
                &format!("{MHA_HEAD}ElementNumberOfChannels = 3\nElementDataFile = LOCAL\n"),
                &full,
            ),
            "field 'ElementNumberOfChannels'",
        ),
        bad(
            "pattern.mhd",
            format!("{MHA_HEAD}ElementDataFile = slice%03d.raw 1 3 1\n").into_bytes(),
            "field 'ElementDataFile'",
        ),
        bad(
            "binary.mha",
            vec![0u8, 1, 2, 3, 200, 10, 7, 9],
            "field 'header': line 1 is not text",
        ),
    ]
}

fn run_bad(cases: Vec<Bad>) {
    let dir = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for c in cases {
        let path = dir.path().join(c.name);
        std::fs::write(&path, &c.contents).unwrap();
        for (n, bytes) in &c.extra {
            std::fs::write(dir.path().join(n), bytes).unwrap();
        }
        let out = Command::new(env!("CARGO_BIN_EXE_ctmesh"))
            .args(["info"])
            .arg(&path)
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = stderr.lines().collect();
        let ok = !out.status.success()
            && !stderr.contains("panicked")
            && !stderr.contains("backtrace")
            && lines.len() == 1
            && lines[0].contains(c.names)
            && lines[0].contains(c.field)
            && common::repeated_clause(lines[0]).is_none();
        if !ok {
            failures.push(format!(
                "{} (exit {:?}): expected one line with '{}' and '{}', each thing said once, got: {stderr}",
                c.name,
                out.status.code(),
                c.names,
                c.field
            ));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn bad_nrrd_inputs_give_one_line_naming_file_and_field() {
    run_bad(nrrd_cases());
}

#[test]
fn bad_metaimage_inputs_give_one_line_naming_file_and_field() {
    run_bad(mha_cases());
}
