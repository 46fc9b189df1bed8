//! The TIFF readers (multi-page, folder of slices) and the scanners' header readers (.vgi,
//! .pcr, .xtekct) against fixtures written by independent writers (tifffile, numpy; see
//! scripts/make_fixtures_tiff_vendor.py). Every fixture holds a known formula of the voxel
//! index, v(i,j,k) = i + 10 j + 100 k mapped per type, and every voxel is checked through
//! `volume::open` + `read_box`, with dims, dtype, spacing and origin. Bad inputs run through
//! the binary: non-zero exit, one stderr line naming the file and the field or slice.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use ctmesh::grid::Extent;
use ctmesh::volume::{self, DType, OpenOptions, Payload, Volume};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// The base formula of every fixture.
fn v(i: i64, j: i64, k: i64) -> f64 {
    (i + 10 * j + 100 * k) as f64
}

/// Opens `rel`, checks its description and every voxel against `f`.
fn check(
    rel: &str,
    dims: [u64; 3],
    dtype: DType,
    spacing: [f64; 3],
    origin: [f64; 3],
    f: impl Fn(i64, i64, i64) -> f64,
) {
    let vol =
        volume::open(&data(rel), &OpenOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let info = vol.info();
    assert_eq!(info.dims, dims, "{rel}: dims");
    assert_eq!(info.dtype, dtype, "{rel}: dtype");
    assert_eq!(info.spacing, spacing, "{rel}: spacing");
    assert_eq!(info.origin, origin, "{rel}: origin");
    let ext = Extent::from_dims(dims);
    let mut out = vec![f32::NAN; ext.len() as usize];
    vol.read_box(&ext, &mut out);
    let mut n = 0;
    for (p, got) in ext.points().zip(&out) {
        let want = f(p[0], p[1], p[2]) as f32;
        assert_eq!(*got, want, "{rel}: voxel {p:?}");
        n += 1;
    }
    assert_eq!(n, dims.iter().product::<u64>());
}

const D: [u64; 3] = [7, 5, 13];
const ONE: [f64; 3] = [1.0; 3];
const ZERO: [f64; 3] = [0.0; 3];

#[test]
fn multipage_tiffs_of_every_sample_type_and_compression_read_every_voxel() {
    let m256 = |i, j, k| v(i, j, k) % 256.0;
    check("tiff/u8.tif", D, DType::U8, ONE, ZERO, m256);
    check("tiff/i8.tif", D, DType::I8, ONE, ZERO, |i, j, k| {
        m256(i, j, k) - 128.0
    });
    check("tiff/u16_lzw.tif", D, DType::U16, ONE, ZERO, v);
    check("tiff/u16_deflate.tif", D, DType::U16, ONE, ZERO, v);
    check(
        "tiff/i16_packbits.tif",
        D,
        DType::I16,
        ONE,
        ZERO,
        |i, j, k| -v(i, j, k),
    );
    check("tiff/i32.tif", D, DType::I32, ONE, ZERO, |i, j, k| {
        v(i, j, k) * 100000.0 - 50_000_000.0
    });
    check("tiff/u32_be.tif", D, DType::U32, ONE, ZERO, |i, j, k| {
        v(i, j, k) * 1_000_000.0 + 3_000_000_000.0
    });
    check("tiff/f32.tif", D, DType::F32, ONE, ZERO, |i, j, k| {
        v(i, j, k) + 0.25
    });
    check("tiff/f64.tif", D, DType::F64, ONE, ZERO, |i, j, k| {
        v(i, j, k) * 0.5 - 3.0
    });
}

#[test]
fn tiled_pages_with_partial_edge_tiles_read_every_voxel() {
    let d = [37, 21, 3];
    check("tiff/f32_tiled.tif", d, DType::F32, ONE, ZERO, |i, j, k| {
        v(i, j, k) + 0.5
    });
    check("tiff/u16_tiled_lzw.tif", d, DType::U16, ONE, ZERO, v);
}

#[test]
fn imagej_metadata_gives_the_spacing() {
    check(
        "tiff/imagej_spacing.tif",
        D,
        DType::U16,
        [0.25, 0.5, 2.0],
        ZERO,
        v,
    );
}

#[test]
fn a_single_page_is_a_volume_of_one_slice() {
    check("tiff/single_page.tif", [7, 5, 1], DType::U16, ONE, ZERO, v);
}

#[test]
fn imagej_stacks_stored_contiguously_behind_one_directory_are_mapped() {
    let path = data("tiff/imagej_contiguous.tif");
    let src = volume::read_source(&path, &OpenOptions::default()).unwrap();
    assert!(
        matches!(
            src.payload,
            Payload::Mapped {
                endian: volume::Endian::Big,
                ..
            }
        ),
        "expected a big-endian mapped payload"
    );
    check(
        "tiff/imagej_contiguous.tif",
        D,
        DType::U16,
        [0.125, 0.125, 0.5],
        ZERO,
        v,
    );
}

#[test]
fn the_tiff_decoder_streams_exactly_the_volume_little_endian() {
    let path = data("tiff/u32_be.tif");
    let src = volume::read_source(&path, &OpenOptions::default()).unwrap();
    let Payload::Decoded {
        endian,
        mut decoder,
        ..
    } = src.payload
    else {
        panic!("a multi-page TIFF is decoded");
    };
    assert_eq!(endian, volume::Endian::Little);
    let mut bytes = Vec::new();
    decoder.decode(&mut bytes).unwrap();
    let want: Vec<u8> = Extent::from_dims(D)
        .points()
        .flat_map(|p| ((v(p[0], p[1], p[2]) as u32) * 1_000_000 + 3_000_000_000).to_le_bytes())
        .collect();
    assert_eq!(bytes, want);
}

#[test]
fn a_folder_of_slices_is_read_in_natural_order() {
    // slice1 … slice12 hold k = 0 … 11; lexicographic order (slice1, slice10, slice11, …)
    // would put k = 9 second.
    check("tiff/slices", [7, 5, 12], DType::U16, ONE, ZERO, v);
}

#[test]
fn a_folder_decoder_writes_every_slice_once() {
    struct Chunks(Vec<usize>);
    impl Write for Chunks {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.push(buf.len());
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let src = volume::read_source(&data("tiff/slices"), &OpenOptions::default()).unwrap();
    let Payload::Decoded { mut decoder, .. } = src.payload else {
        panic!("a folder is decoded");
    };
    let mut out = Chunks(Vec::new());
    decoder.decode(&mut out).unwrap();
    // One write per slice: the decoder holds one slice, never the volume.
    assert_eq!(out.0, vec![7 * 5 * 2; 12]);
}

#[test]
fn vgi_headers_give_type_skip_spacing_origin_and_find_windows_named_data() {
    check(
        "vendor/u16.vgi",
        D,
        DType::U16,
        [0.1, 0.2, 0.3],
        [1.5, -2.0, 3.0],
        v,
    );
    check(
        "vendor/f32.vgi",
        D,
        DType::F32,
        [0.05; 3],
        ZERO,
        |i, j, k| v(i, j, k) * 0.5 + 0.125,
    );
    check(
        "vendor/i16_be.vgi",
        D,
        DType::I16,
        [0.1, 0.2, 0.3],
        [1.5, -2.0, 3.0],
        |i, j, k| -v(i, j, k),
    );
}

#[test]
fn pcr_headers_give_type_and_spacing_and_find_the_vol() {
    check("vendor/scan.pcr", D, DType::U16, [0.0125; 3], ZERO, v);
    check(
        "vendor/recon_f32.pcr",
        D,
        DType::F32,
        [0.02; 3],
        ZERO,
        |i, j, k| v(i, j, k) - 600.5,
    );
}

#[test]
fn xtekct_headers_give_dims_and_spacing_of_the_float_vol_beside_them() {
    check(
        "vendor/nikon.xtekct",
        D,
        DType::F32,
        [0.05, 0.06, 0.07],
        ZERO,
        |i, j, k| (v(i, j, k) * 0.001 - 0.25) as f32 as f64,
    );
}

/// Runs `ctmesh info PATH` and returns its one stderr line, after checking the exit status.
fn info_error(rel: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ctmesh"))
        .args(["info"])
        .arg(data(rel))
        .output()
        .expect("run ctmesh");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "{rel}: expected failure, stderr: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{rel}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(
        lines.len(),
        1,
        "{rel}: expected one stderr line, got {stderr:?}"
    );
    common::assert_said_once(lines[0]);
    lines[0].to_string()
}

fn assert_names(rel: &str, words: &[&str]) {
    let line = info_error(rel);
    for w in words {
        assert!(line.contains(w), "{rel}: {w:?} missing from {line:?}");
    }
}

#[test]
fn bad_tiff_inputs_fail_with_one_line_naming_the_file_and_the_fault() {
    assert_names(
        "tiff/slices_mismatch",
        &["slice0007.tif", "width 64, expected 65", "slice0000.tif"],
    );
    assert_names(
        "tiff/slices_dtype",
        &["s1.tiff", "sample type i16, expected u16", "s0.tiff"],
    );
    assert_names("tiff/no_tiff", &["no_tiff", "no TIFF"]);
    assert_names(
        "tiff/pages_mismatch.tif",
        &["pages_mismatch.tif", "page 4", "width 8, expected 7"],
    );
    assert_names(
        "tiff/pages_dtype_mismatch.tif",
        &[
            "pages_dtype_mismatch.tif",
            "page 2",
            "sample type f32, expected u16",
        ],
    );
    assert_names("tiff/rgb.tif", &["rgb.tif", "page 0", "RGB"]);
    assert_names(
        "tiff/truncated.tif",
        &["truncated.tif", "page 8", "truncated"],
    );
    assert_names(
        "tiff/not_a_tiff.tif",
        &["not_a_tiff.tif", "page 0", "not a readable TIFF"],
    );
    assert_names(
        "tiff/imagej_contiguous_short.tif",
        &["imagej_contiguous_short.tif", "shorter"],
    );
}

#[test]
fn bad_vendor_headers_fail_with_one_line_naming_the_file_and_the_field() {
    assert_names(
        "vendor/missing_data.vgi",
        &["missing_data.vgi", "[file1] Name", "nothere.vol"],
    );
    assert_names(
        "vendor/bad_size.vgi",
        &["bad_size.vgi", "[file1] Size", "7 five 13"],
    );
    assert_names("vendor/short.vgi", &["u16_vg.vol", "short.vgi", "shorter"]);
    assert_names(
        "vendor/rotated.vgi",
        &["rotated.vgi", "[geometry] rotate", "0 1 0 -1 0 0 0 0 1"],
    );
    assert_names(
        "vendor/pcr_missing.pcr",
        &["pcr_missing.pcr", "VOL_File", "gone.vol", "pcr_missing.vol"],
    );
    assert_names(
        "vendor/pcr_bad_size.pcr",
        &["pcr_bad_size.pcr", "Volume_SizeY", "abc"],
    );
    assert_names(
        "vendor/pcr_bad_format.pcr",
        &["pcr_bad_format.pcr", "Format", "'7'"],
    );
    assert_names(
        "vendor/nikon_short.xtekct",
        &["nikon_short.vol", "nikon_short.xtekct", "shorter"],
    );
    assert_names(
        "vendor/nikon_missing.xtekct",
        &["nikon_missing.xtekct", "nikon_missing.vol"],
    );
    assert_names(
        "vendor/nikon_bad_size.xtekct",
        &["nikon_bad_size.xtekct", "VoxelsY", "-5"],
    );
}
