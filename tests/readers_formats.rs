//! The DICOM, slice-folder (PNG, BMP, JPEG), SkyScan and Zarr readers and the 3MF output,
//! against fixtures written by independent writers (pydicom, Pillow, zarr-python, numpy;
//! scripts/make-format-fixtures.py). Every fixture is the same scene, a block of one
//! material in another with a known texture:
//!
//!     block(C)(i, j, k) = inside · C + (i + 3 j + 7 k) mod 11,
//!     inside = 3 ≤ i < 9, 3 ≤ j < 7, 3 ≤ k < 7,   dims (12, 10, 10),
//!
//! plus a base value and a rescale per fixture (repeated here from the script). Each is
//! checked voxel by voxel through `volume::open` + `read_box`, with dims, dtype, spacing and
//! origin; `ctmesh info --json` reports the same; `ctmesh extract` meshes the block where the
//! spacing and origin put it. Bad inputs run through the binary: non-zero exit, one stderr
//! line naming the file and the field.

mod common;

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use ctmesh::grid::Extent;
use ctmesh::mesh::{Mesh, read_ply};
use ctmesh::volume::{self, DType, OpenOptions, Payload, Volume};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

const D: [u64; 3] = [12, 10, 10];

fn inside(i: i64, j: i64, k: i64) -> bool {
    (3..9).contains(&i) && (3..7).contains(&j) && (3..7).contains(&k)
}

/// The scene with contrast `c`.
fn block(c: f64) -> impl Fn(i64, i64, i64) -> f64 {
    move |i, j, k| if inside(i, j, k) { c } else { 0.0 } + ((i + 3 * j + 7 * k) % 11) as f64
}

/// What a fixture should read as.
struct Want {
    dtype: DType,
    spacing: [f64; 3],
    origin: [f64; 3],
    /// Largest difference allowed between a voxel and the formula (0 but for JPEG).
    tol: f64,
}

fn want(dtype: DType, spacing: [f64; 3], origin: [f64; 3]) -> Want {
    Want {
        dtype,
        spacing,
        origin,
        tol: 0.0,
    }
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= 1e-9 * (1.0 + y.abs()))
}

/// Opens `rel`, checks its description and every voxel against `f`.
fn check(rel: &str, w: &Want, f: impl Fn(i64, i64, i64) -> f64) {
    let vol =
        volume::open(&data(rel), &OpenOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let info = vol.info();
    assert_eq!(info.dims, D, "{rel}: dims");
    assert_eq!(info.dtype, w.dtype, "{rel}: dtype");
    assert!(
        close(info.spacing, w.spacing),
        "{rel}: spacing {:?}",
        info.spacing
    );
    assert!(
        close(info.origin, w.origin),
        "{rel}: origin {:?}",
        info.origin
    );
    let ext = Extent::from_dims(D);
    let mut out = vec![f32::NAN; ext.len() as usize];
    vol.read_box(&ext, &mut out);
    let mut worst = 0.0f64;
    for (p, got) in ext.points().zip(&out) {
        let d = (*got as f64 - f(p[0], p[1], p[2]) as f32 as f64).abs();
        assert!(
            d <= w.tol,
            "{rel}: voxel {p:?}: {got} vs {}",
            f(p[0], p[1], p[2])
        );
        worst = worst.max(d);
    }
    if w.tol > 0.0 {
        eprintln!("{rel}: largest difference from the formula {worst}");
    }
}

#[test]
fn a_dicom_ct_series_is_ordered_by_position_rescaled_and_masked_to_bits_stored() {
    // Stored u16 (12 bits) = block + 1024, intercept −1024: i16 of the block itself, the
    // files named out of z order, an overlay bit on one slice. Pixel Spacing 0.5\0.25 (y\x),
    // z steps 2.5 (Slice Thickness says 5: not the spacing).
    check(
        "dicom/ct_series",
        &want(DType::I16, [0.25, 0.5, 2.5], [-12.5, 30.0, 10.0]),
        block(2000.0),
    );
}

#[test]
fn an_rle_series_with_a_fractional_slope_is_read_as_f32_in_falling_file_order() {
    // Stored i16 = block − 50, slope 0.5, intercept −100; positions fall as the files go.
    let b = block(2000.0);
    check(
        "dicom/rle_series",
        &want(DType::F32, [0.25, 0.5, 1.25], [-12.5, 30.0, -6.25]),
        move |i, j, k| (b(i, j, k) - 50.0) * 0.5 - 100.0,
    );
}

#[test]
fn an_enhanced_multiframe_file_is_placed_by_its_functional_groups_and_mapped_frame_by_frame() {
    // Stored u16 = block + 1000, shared intercept −1000 (16 bits stored: i32), per-frame
    // positions in falling z 0.3 apart; its icon's Pixel Data is not the image's.
    check(
        "dicom/enhanced_multiframe.dcm",
        &want(DType::I32, [0.1, 0.2, 0.3], [1.0, 2.0, 3.0]),
        block(2000.0),
    );
}

#[test]
fn an_rle_multiframe_file_without_positions_steps_by_spacing_between_slices() {
    check(
        "dicom/rle_multiframe.dcm",
        &want(DType::U8, [0.75, 0.75, 1.5], [0.0, 0.0, -4.0]),
        block(200.0),
    );
}

#[test]
fn a_jpeg_baseline_multiframe_file_decodes_frame_by_frame() {
    // Pillow's JPEGs (quality 100) of block(200) + 20, encapsulated one per frame: lossy.
    check(
        "dicom/jpeg_multiframe.dcm",
        &Want {
            tol: 4.0,
            ..want(DType::U8, [1.0; 3], [0.0; 3])
        },
        |i, j, k| block(200.0)(i, j, k) + 20.0,
    );
}

#[test]
fn a_jpeg_2000_lossless_series_decodes_exactly() {
    // OpenJPEG's codestreams (through Pillow) of block + 1000, decoded by the Rust port.
    check(
        "dicom/j2k_series",
        &want(DType::U16, [0.5, 0.5, 2.0], [0.0; 3]),
        |i, j, k| block(2000.0)(i, j, k) + 1000.0,
    );
}

#[test]
fn the_dicom_decoder_writes_one_slice_at_a_time() {
    struct Chunks(Vec<usize>);
    impl std::io::Write for Chunks {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.push(buf.len());
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    for rel in ["dicom/ct_series", "dicom/enhanced_multiframe.dcm"] {
        let src = volume::read_source(&data(rel), &OpenOptions::default()).unwrap();
        let size = src.info.dtype.size();
        let Payload::Decoded { mut decoder, .. } = src.payload else {
            panic!("{rel}: DICOM is decoded");
        };
        let mut out = Chunks(Vec::new());
        decoder.decode(&mut out).unwrap();
        assert_eq!(out.0, vec![12 * 10 * size; 10], "{rel}");
    }
}

#[test]
fn png_bmp_and_jpeg_slice_folders_read_in_natural_order() {
    let u8s = |i, j, k| block(180.0)(i, j, k) + 20.0;
    let one = [1.0; 3];
    let zero = [0.0; 3];
    check("slices/png8", &want(DType::U8, one, zero), u8s);
    check("slices/bmp8", &want(DType::U8, one, zero), u8s);
    check("slices/png16", &want(DType::U16, one, zero), |i, j, k| {
        block(30000.0)(i, j, k) + 1000.0
    });
    // Lossy: within a few grey levels (quality 100, no chroma subsampling).
    check(
        "slices/jpeg8",
        &Want {
            tol: 4.0,
            ..want(DType::U8, one, zero)
        },
        u8s,
    );
}

#[test]
fn one_png_is_a_volume_of_one_slice() {
    let vol = volume::open(&data("slices/png16/img_3.png"), &OpenOptions::default()).unwrap();
    assert_eq!(vol.info().dims, [12, 10, 1]);
    let ext = Extent::from_dims([12, 10, 1]);
    let mut out = vec![0f32; 120];
    vol.read_box(&ext, &mut out);
    for (p, got) in ext.points().zip(&out) {
        assert_eq!(*got as f64, block(30000.0)(p[0], p[1], 2) + 1000.0, "{p:?}");
    }
}

#[test]
fn skyscan_logs_give_the_pixel_size_in_mm_the_section_range_and_the_step() {
    let u8s = |i, j, k| block(180.0)(i, j, k) + 20.0;
    // Pixel Size 12.5 um, sections 40 … 49: origin z 40 · 0.0125 mm.
    let w = want(DType::U8, [0.0125; 3], [0.0, 0.0, 0.5]);
    check("skyscan/bmp", &w, u8s);
    check("skyscan/bmp/sample_rec.log", &w, u8s);
    // TIFF slices, the format found (the log names none), 7.5 um.
    check(
        "skyscan/tif16",
        &want(DType::U16, [0.0075; 3], [0.0; 3]),
        |i, j, k| block(30000.0)(i, j, k) + 1000.0,
    );
    // 4 um, every second section from 100: z spacing 8 um, origin z 0.4 mm.
    check(
        "skyscan/png16",
        &want(DType::U16, [0.004, 0.004, 0.008], [0.0, 0.0, 0.4]),
        |i, j, k| block(30000.0)(i, j, k) + 1000.0,
    );
}

#[test]
fn zarr_v2_and_v3_arrays_read_chunk_by_chunk() {
    let v = |i, j, k| block(2000.0)(i, j, k) + 1000.0;
    let (one, zero) = ([1.0; 3], [0.0; 3]);
    check("zarr/v2_u16.zarr", &want(DType::U16, one, zero), v);
    check(
        "zarr/v3_f32.zarr",
        &want(DType::F32, one, zero),
        move |i, j, k| v(i, j, k) + 0.25,
    );
    // Big-endian bytes in shards; x ≥ 8 is at the fill value, its chunks never stored.
    check(
        "zarr/v3_sharded_i16.zarr",
        &want(DType::I16, one, zero),
        move |i, j, k| if i >= 8 { -7.0 } else { -v(i, j, k) },
    );
}

#[test]
fn ome_zarr_level_zero_takes_its_scale_translation_and_units() {
    let v = |i, j, k| block(2000.0)(i, j, k) + 1000.0;
    // 0.4: (c, z, y, x) micrometres, scale (20, 5, 2.5) and translation (100, 50, 25), then
    // the multiscale's scale 2.
    check(
        "zarr/ome_v04.zarr",
        &want(DType::U16, [0.005, 0.01, 0.04], [0.05, 0.1, 0.2]),
        v,
    );
    // 0.5: (z, y, x) millimetres, scale (0.3, 0.2, 0.1), translation (−1, 2, 3).
    check(
        "zarr/ome_v05.zarr",
        &want(DType::U16, [0.1, 0.2, 0.3], [3.0, 2.0, -1.0]),
        v,
    );
}

fn ctmesh(args: &[&str]) -> (i32, String, String) {
    common::ctmesh(args)
}

/// The good fixtures, their materials for `extract` (background and block), dims, spacing
/// and origin, and the value range `info` must report.
struct Case {
    rel: &'static str,
    air: f64,
    block: f64,
    spacing: [f64; 3],
    origin: [f64; 3],
    range: (f64, f64),
}

const CASES: &[Case] = &[
    Case {
        rel: "dicom/ct_series",
        air: 5.0,
        block: 2005.0,
        spacing: [0.25, 0.5, 2.5],
        origin: [-12.5, 30.0, 10.0],
        range: (0.0, 2010.0),
    },
    Case {
        rel: "dicom/rle_series",
        air: -122.5,
        block: 877.5,
        spacing: [0.25, 0.5, 1.25],
        origin: [-12.5, 30.0, -6.25],
        range: (-125.0, 880.0),
    },
    Case {
        rel: "dicom/enhanced_multiframe.dcm",
        air: 5.0,
        block: 2005.0,
        spacing: [0.1, 0.2, 0.3],
        origin: [1.0, 2.0, 3.0],
        range: (0.0, 2010.0),
    },
    Case {
        rel: "dicom/rle_multiframe.dcm",
        air: 5.0,
        block: 205.0,
        spacing: [0.75, 0.75, 1.5],
        origin: [0.0, 0.0, -4.0],
        range: (0.0, 210.0),
    },
    Case {
        rel: "dicom/jpeg_multiframe.dcm",
        air: 25.0,
        block: 225.0,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        range: (f64::NAN, f64::NAN),
    },
    Case {
        rel: "dicom/j2k_series",
        air: 1005.0,
        block: 3005.0,
        spacing: [0.5, 0.5, 2.0],
        origin: [0.0; 3],
        range: (1000.0, 3010.0),
    },
    Case {
        rel: "slices/png16",
        air: 1005.0,
        block: 31005.0,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        range: (1000.0, 31010.0),
    },
    Case {
        rel: "slices/bmp8",
        air: 25.0,
        block: 205.0,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        range: (20.0, 210.0),
    },
    Case {
        rel: "slices/jpeg8",
        air: 25.0,
        block: 205.0,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        range: (f64::NAN, f64::NAN),
    },
    Case {
        rel: "skyscan/bmp",
        air: 25.0,
        block: 205.0,
        spacing: [0.0125; 3],
        origin: [0.0, 0.0, 0.5],
        range: (20.0, 210.0),
    },
    Case {
        rel: "zarr/v2_u16.zarr",
        air: 1005.0,
        block: 3005.0,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        range: (1000.0, 3010.0),
    },
    Case {
        rel: "zarr/ome_v05.zarr",
        air: 1005.0,
        block: 3005.0,
        spacing: [0.1, 0.2, 0.3],
        origin: [3.0, 2.0, -1.0],
        range: (1000.0, 3010.0),
    },
];

#[test]
fn info_reports_each_format_s_dims_placement_and_rescaled_range() {
    for c in CASES {
        let path = data(c.rel);
        let (code, out, err) = ctmesh(&["info", path.to_str().unwrap(), "--json"]);
        assert_eq!(code, 0, "{}: {err}", c.rel);
        let j: serde_json::Value = serde_json::from_str(&out).unwrap();
        let nums = |k: &str| -> Vec<f64> {
            j[k].as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        assert_eq!(nums("dims"), [12.0, 10.0, 10.0], "{}", c.rel);
        let s = nums("spacing");
        let o = nums("origin");
        assert!(close([s[0], s[1], s[2]], c.spacing), "{}: {s:?}", c.rel);
        assert!(close([o[0], o[1], o[2]], c.origin), "{}: {o:?}", c.rel);
        if !c.range.0.is_nan() {
            assert_eq!(j["min"].as_f64(), Some(c.range.0), "{}", c.rel);
            assert_eq!(j["max"].as_f64(), Some(c.range.1), "{}", c.rel);
        }
    }
}

fn signed_volume(t: [[f32; 3]; 3]) -> f64 {
    let [a, b, c] = t.map(|p| p.map(f64::from));
    (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0]))
        / 6.0
}

#[test]
fn extract_meshes_the_block_where_each_format_places_it() {
    let dir = tempfile::tempdir().unwrap();
    for (n, c) in CASES.iter().enumerate() {
        let out = dir.path().join(format!("m{n}.ply"));
        let path = data(c.rel);
        let tol = (c.block - c.air) / 4.0;
        let (air, steel) = (
            format!("air={}+-{tol}", c.air),
            format!("steel={}+-{tol}", c.block),
        );
        let (code, _, err) = ctmesh(&[
            "extract",
            path.to_str().unwrap(),
            "-m",
            &air,
            "-m",
            &steel,
            "-o",
            out.to_str().unwrap(),
            "-q",
            "--threads",
            "2",
        ]);
        assert_eq!(code, 0, "{}: {err}", c.rel);
        let mesh = read_ply(&out).unwrap();
        assert!(!mesh.faces.is_empty(), "{}", c.rel);
        // The block lies inside: every face is between air and steel.
        assert!(
            mesh.front
                .iter()
                .zip(&mesh.back)
                .all(|(&f, &b)| f.min(b) == 0 && f.max(b) == 1),
            "{}: faces other than air | steel",
            c.rel
        );
        // The block is voxels 3 … 8, 3 … 6, 3 … 6: its volume 6·4·4 voxels, its centre at
        // voxel (5.5, 4.5, 4.5) where the spacing and origin put it.
        let voxel: f64 = c.spacing.iter().product();
        let want = 6.0 * 4.0 * 4.0 * voxel;
        let (got, centre) = volume_and_centroid(&mesh, 1);
        eprintln!(
            "{}: steel volume {got:.5} (block {want:.5}), centroid {centre:?}",
            c.rel
        );
        // The method rounds and shifts the faces of so small a block (4 voxels thick) by a
        // fraction of a voxel: the volume says the spacing is right (a wrong unit or step is
        // off by 2× or more), the centroid says the origin and the order of the slices are.
        assert!(
            (got / want - 1.0).abs() < 0.2,
            "{}: steel volume {got}, the block's {want}",
            c.rel
        );
        for (a, mid) in [5.5, 4.5, 4.5].into_iter().enumerate() {
            let w = c.origin[a] + mid * c.spacing[a];
            assert!(
                (centre[a] - w).abs() <= 0.1 * c.spacing[a],
                "{}: axis {a}: the steel's centroid at {}, the block's at {w}",
                c.rel,
                centre[a]
            );
        }
    }
}

/// The volume enclosed by material `j`'s outward faces, and its centroid.
fn volume_and_centroid(mesh: &Mesh, j: u8) -> (f64, [f64; 3]) {
    let (mut vol, mut moment) = (0.0, [0.0; 3]);
    for f in mesh.outward_faces(j) {
        let t = f.map(|i| mesh.vertices[i as usize]);
        let v = signed_volume(t);
        vol += v;
        for (a, m) in moment.iter_mut().enumerate() {
            // The tetrahedron (0, a, b, c) has its centroid at (a + b + c) / 4.
            *m += v * t.iter().map(|p| p[a] as f64).sum::<f64>() / 4.0;
        }
    }
    (vol, moment.map(|m| m / vol))
}

/// One object of a 3MF model: its name, vertices and triangles.
struct Object {
    name: String,
    vertices: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
}

/// The value of attribute `key` in the tag text `tag`.
fn attr<'a>(tag: &'a str, key: &str) -> Option<&'a str> {
    let at = tag.find(&format!(" {key}=\""))? + key.len() + 3;
    let end = tag[at..].find('"')?;
    Some(&tag[at..at + end])
}

/// Reads a 3MF package back: the zip's parts, the model's unit and its objects.
fn read_3mf(path: &Path) -> (Vec<String>, String, Vec<Object>) {
    let mut zip = zip::ZipArchive::new(std::fs::File::open(path).unwrap()).unwrap();
    let parts: Vec<String> = zip.file_names().map(|n| n.unwrap().into_owned()).collect();
    let mut xml = String::new();
    zip.by_name("3D/3dmodel.model")
        .unwrap()
        .read_to_string(&mut xml)
        .unwrap();
    let model = &xml[xml.find("<model").unwrap()..];
    let unit = attr(&model[..model.find('>').unwrap()], "unit")
        .unwrap()
        .to_string();
    let mut objects = Vec::new();
    for chunk in xml.split("<object ").skip(1) {
        let head = format!(" {}", &chunk[..chunk.find('>').unwrap()]);
        let body = &chunk[..chunk.find("</object>").unwrap()];
        let num = |t: &str, k: &str| attr(t, k).unwrap().to_string();
        // Each tag's attributes, after a space as `attr` looks for them.
        let tags = |name: &str| -> Vec<String> {
            body.split(name).skip(1).map(|t| format!(" {t}")).collect()
        };
        let vertices = tags("<vertex ")
            .iter()
            .map(|t| ["x", "y", "z"].map(|k| num(t, k).parse::<f32>().unwrap()))
            .collect();
        let triangles = tags("<triangle ")
            .iter()
            .map(|t| ["v1", "v2", "v3"].map(|k| num(t, k).parse::<u32>().unwrap()))
            .collect();
        objects.push(Object {
            name: num(&head, "name"),
            vertices,
            triangles,
        });
    }
    (parts, unit, objects)
}

#[test]
fn a_3mf_holds_one_closed_outward_object_per_material_adding_up_to_the_box() {
    let dir = tempfile::tempdir().unwrap();
    for (rel, air, steel, spacing) in [
        (
            "zarr/ome_v05.zarr",
            "air=1005+-500",
            "steel=3005+-500",
            [0.1, 0.2, 0.3],
        ),
        (
            "dicom/ct_series",
            "air=5+-500",
            "steel=2005+-500",
            [0.25, 0.5, 2.5],
        ),
    ] {
        let out = dir.path().join("part.3mf");
        let path = data(rel);
        let (code, _, err) = ctmesh(&[
            "extract",
            path.to_str().unwrap(),
            "-m",
            air,
            "-m",
            steel,
            "-o",
            out.to_str().unwrap(),
            "-q",
        ]);
        assert_eq!(code, 0, "{rel}: {err}");
        // Written under a temporary name and renamed: nothing else is left in the folder.
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, [std::ffi::OsString::from("part.3mf")], "{rel}");
        let (parts, unit, objects) = read_3mf(&out);
        for p in ["[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"] {
            assert!(
                parts.iter().any(|q| q == p),
                "{rel}: {p} missing from {parts:?}"
            );
        }
        assert_eq!(unit, "millimeter");
        let names: Vec<&str> = objects.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, ["air", "steel"], "{rel}");
        let voxel: f64 = spacing.iter().product();
        let mut total = 0.0;
        for o in &objects {
            // Closed and consistently wound: each directed edge once, its reverse once.
            let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
            for t in &o.triangles {
                assert!(t.iter().all(|&v| (v as usize) < o.vertices.len()));
                for e in 0..3 {
                    *edges.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
                }
            }
            for (&(a, b), &n) in &edges {
                assert_eq!(n, 1, "{rel} {}: edge {a}→{b} used {n} times", o.name);
                assert_eq!(
                    edges.get(&(b, a)),
                    Some(&1),
                    "{rel} {}: edge {a}–{b} used once (an open boundary)",
                    o.name
                );
            }
            let used: std::collections::HashSet<u32> =
                o.triangles.iter().flatten().copied().collect();
            assert_eq!(
                used.len(),
                o.vertices.len(),
                "{rel} {}: unused vertices",
                o.name
            );
            let vol: f64 = o
                .triangles
                .iter()
                .map(|t| signed_volume(t.map(|v| o.vertices[v as usize])))
                .sum();
            assert!(vol > 0.0, "{rel} {}: volume {vol} (inward?)", o.name);
            total += vol;
            if o.name == "steel" {
                let want = 96.0 * voxel;
                assert!(
                    (vol / want - 1.0).abs() < 0.05,
                    "{rel}: steel {vol} vs {want}"
                );
            }
        }
        let box_volume = 1200.0 * voxel;
        assert!(
            (total / box_volume - 1.0).abs() < 1e-4,
            "{rel}: {total} vs the box {box_volume}"
        );
    }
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

#[test]
fn bad_inputs_of_the_new_formats_fail_with_one_line_naming_the_file_and_the_field() {
    let cases: &[(&str, &[&str])] = &[
        (
            "dicom/bad_missing_slice",
            &[
                "IM3.dcm",
                "Image Position (Patient) (0020,0032)",
                "2 mm after IM2.dcm",
                "missing slice",
            ],
        ),
        (
            "dicom/bad_mixed_sizes",
            &["IM2.dcm", "Rows (0028,0010) 9, expected 10", "IM0.dcm"],
        ),
        (
            "dicom/bad_tilted",
            &[
                "IM0.dcm",
                "Image Orientation (Patient) (0020,0037)",
                "tilted",
            ],
        ),
        (
            "dicom/bad_two_series",
            &["IM1.dcm", "Series Instance UID (0020,000E)", "one series"],
        ),
        (
            "dicom/bad_truncated.dcm",
            &[
                "bad_truncated.dcm",
                "Pixel Data (7FE0,0010)",
                "shorter",
                "10 frames",
            ],
        ),
        (
            "dicom/bad_jpegls.dcm",
            &[
                "bad_jpegls.dcm",
                "Transfer Syntax UID (0002,0010)",
                "JPEG-LS",
                "1.2.840.10008.1.2.4.80",
            ],
        ),
        (
            "slices/bad_sizes",
            &["s2.png", "width 11, expected 12", "s0.png"],
        ),
        (
            "slices/bad_colour",
            &["s1.bmp", "pixel (5, 4)", "[255, 0, 0]", "grey"],
        ),
        ("slices/bad_truncated", &["s1.png", "truncated or corrupt"]),
        (
            "skyscan/bad_missing",
            &[
                "sample_rec.log",
                "[Reconstruction] First Section … Last Section",
                "sample_rec00000043.bmp",
                "missing",
            ],
        ),
        (
            "zarr/bad_corrupt_chunk.zarr",
            &[
                "bad_corrupt_chunk.zarr",
                "chunk [1, 1, 1]",
                "key 1.1.1",
                "deflate",
            ],
        ),
        (
            "zarr/bad_truncated_chunk.zarr",
            &["bad_truncated_chunk.zarr", "key c/1/1/1", "incomplete"],
        ),
        (
            "zarr/bad_axes.zarr",
            &["bad_axes.zarr", "dimension_names", "z, y, x"],
        ),
        (
            "zarr/bad_int64.zarr",
            &["bad_int64.zarr", "data_type", "int64"],
        ),
    ];
    for (rel, words) in cases {
        let line = info_error(rel);
        for w in *words {
            assert!(line.contains(w), "{rel}: {w:?} missing from {line:?}");
        }
    }
}
