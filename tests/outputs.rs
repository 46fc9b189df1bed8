//! The outputs other tools open, end to end through the binary: the `.vtp` read back by a
//! small reader of its own (XML attributes, zlib blocks) against the PLY of the same run
//! and byte-identical for any brick size and thread count; the STL solids against the
//! phantom's analytic volumes; the coloured PLY against the pictures' palette; and error
//! lines that say each thing once.

mod common;

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use common::*;
use ctmesh::mesh::{Mesh, check_surface, read_ply};
use ctmesh::picture::palette::{pair_colour, pair_index};

// ---------------------------------------------------------------------------------------
// A reader of VTK XML PolyData as ctmesh writes it (appended, raw, zlib, UInt64 headers)

/// One array of a `.vtp`: its XML attributes and its decompressed bytes.
struct VtpArray {
    attrs: HashMap<String, String>,
    bytes: Vec<u8>,
}

struct Vtp {
    /// The `<VTKFile>` and `<Piece>` attributes.
    file: HashMap<String, String>,
    piece: HashMap<String, String>,
    /// `CellData Scalars=…`.
    cell_scalars: Option<String>,
    /// By name; the section ("FieldData", "CellData", "Points", "Polys") is in `attrs`.
    arrays: HashMap<String, VtpArray>,
}

fn attributes(tag: &str) -> HashMap<String, String> {
    let mut out = HashMap::new();
    let mut rest = tag;
    while let Some(eq) = rest.find("=\"") {
        let key = rest[..eq]
            .rsplit([' ', '\n', '<'])
            .next()
            .unwrap()
            .to_string();
        let after = &rest[eq + 2..];
        let end = after.find('"').expect("closing quote");
        out.insert(key, after[..end].to_string());
        rest = &after[end + 1..];
    }
    out
}

fn u64_at(b: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap())
}

/// Decompresses the array at `offset` of the appended block `data`; checks the block
/// header's sizes against the blocks.
fn read_blocks(data: &[u8], offset: usize) -> Vec<u8> {
    let h = &data[offset..];
    let (n, block, last) = (
        u64_at(h, 0) as usize,
        u64_at(h, 1) as usize,
        u64_at(h, 2) as usize,
    );
    assert_eq!(block, 32768, "block size");
    let mut at = offset + 8 * (3 + n);
    let mut out = Vec::new();
    for k in 0..n {
        let size = u64_at(h, 3 + k) as usize;
        let mut z = flate2::read::ZlibDecoder::new(&data[at..at + size]);
        let mut raw = Vec::new();
        z.read_to_end(&mut raw).unwrap();
        let want = if k + 1 == n && last != 0 { last } else { block };
        assert_eq!(raw.len(), want, "block {k} of {n}");
        out.extend(raw);
        at += size;
    }
    out
}

fn read_vtp(path: &Path) -> Vtp {
    let bytes = std::fs::read(path).unwrap();
    let tag = b"<AppendedData encoding=\"raw\">";
    let start = bytes
        .windows(tag.len())
        .position(|w| w == tag)
        .expect("<AppendedData encoding=\"raw\">");
    let underscore = start + bytes[start..].iter().position(|&c| c == b'_').unwrap();
    let xml = std::str::from_utf8(&bytes[..underscore]).expect("the XML part is text");
    let data = &bytes[underscore + 1..];
    assert!(bytes.ends_with(b"</AppendedData>\n</VTKFile>\n"));
    let tag = |name: &str| -> HashMap<String, String> {
        let i = xml
            .find(&format!("<{name} "))
            .unwrap_or_else(|| panic!("<{name}>"));
        attributes(&xml[i..i + xml[i..].find('>').unwrap()])
    };
    let file = tag("VTKFile");
    let piece = tag("Piece");
    let cell_scalars = tag("CellData").get("Scalars").cloned();
    let mut arrays = HashMap::new();
    let mut section = "";
    for line in xml.lines().map(str::trim) {
        for s in ["FieldData", "CellData", "PointData", "Points", "Polys"] {
            if line.starts_with(&format!("<{s}")) {
                section = s;
            }
        }
        if line.starts_with("<DataArray ") || line.starts_with("<Array ") {
            let mut attrs = attributes(line);
            assert_eq!(attrs["format"], "appended", "{line}");
            let bytes = read_blocks(data, attrs["offset"].parse().unwrap());
            attrs.insert("section".into(), section.into());
            arrays.insert(attrs["Name"].clone(), VtpArray { attrs, bytes });
        }
    }
    Vtp {
        file,
        piece,
        cell_scalars,
        arrays,
    }
}

impl Vtp {
    fn array(&self, name: &str, section: &str, ty: &str) -> &[u8] {
        let a = self
            .arrays
            .get(name)
            .unwrap_or_else(|| panic!("no array {name}"));
        assert_eq!(a.attrs["section"], section, "{name}");
        assert_eq!(a.attrs["type"], ty, "{name}");
        &a.bytes
    }

    fn strings(&self, name: &str) -> Vec<String> {
        let a = &self.arrays[name];
        assert_eq!(
            (a.attrs["section"].as_str(), a.attrs["type"].as_str()),
            ("FieldData", "String")
        );
        let v: Vec<String> = a
            .bytes
            .split(|&b| b == 0)
            .map(|s| String::from_utf8(s.to_vec()).unwrap())
            .collect();
        // Every string ends with a zero byte: the split leaves one empty string after.
        assert_eq!(v.last().map(String::as_str), Some(""));
        let v = v[..v.len() - 1].to_vec();
        assert_eq!(v.len().to_string(), a.attrs["NumberOfTuples"], "{name}");
        v
    }
}

fn extract_ok(case: &Case, out: &Path, extra: &[&str]) {
    let (code, _, err) = case.extract(out, extra);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn the_vtp_reads_back_with_the_plys_vertices_faces_and_labels() {
    let case = phantom("three", Some([36, 32, 30]), None, None);
    let (ply, vtp) = (case.path("m.ply"), case.path("m.vtp"));
    extract_ok(&case, &ply, &[]);
    extract_ok(&case, &vtp, &[]);
    let mesh = read_ply(&ply).unwrap();
    let v = read_vtp(&vtp);
    assert!(mesh.faces.len() > 1000);
    for (k, want) in [
        ("type", "PolyData"),
        ("byte_order", "LittleEndian"),
        ("header_type", "UInt64"),
        ("compressor", "vtkZLibDataCompressor"),
    ] {
        assert_eq!(v.file[k], want, "{k}");
    }
    let (nv, nf) = (mesh.vertices.len(), mesh.faces.len());
    assert_eq!(v.piece["NumberOfPoints"], nv.to_string());
    assert_eq!(v.piece["NumberOfPolys"], nf.to_string());
    assert_eq!(v.cell_scalars.as_deref(), Some("pair"));

    let points = v.array("Points", "Points", "Float32");
    assert_eq!(v.arrays["Points"].attrs["NumberOfComponents"], "3");
    let f32s: Vec<f32> = points
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let want: Vec<f32> = mesh.vertices.iter().flatten().copied().collect();
    assert!(f32s == want, "points differ from the PLY's vertices");

    let i64s = |b: &[u8]| -> Vec<i64> {
        b.chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    };
    let conn = i64s(v.array("connectivity", "Polys", "Int64"));
    let want: Vec<i64> = mesh.faces.iter().flatten().map(|&i| i as i64).collect();
    assert!(conn == want, "connectivity differs from the PLY's faces");
    let offsets = i64s(v.array("offsets", "Polys", "Int64"));
    assert_eq!(offsets, (1..=nf as i64).map(|k| 3 * k).collect::<Vec<_>>());

    assert_eq!(
        v.array("material_front", "CellData", "UInt8"),
        &mesh.front[..]
    );
    assert_eq!(
        v.array("material_back", "CellData", "UInt8"),
        &mesh.back[..]
    );
    let pair: Vec<u16> = v
        .array("pair", "CellData", "UInt16")
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let want: Vec<u16> = (0..nf)
        .map(|i| pair_index(mesh.front[i], mesh.back[i]) as u16)
        .collect();
    assert_eq!(pair, want);
    let range = |name: &str| {
        let a = &v.arrays[name].attrs;
        (a["RangeMin"].clone(), a["RangeMax"].clone())
    };
    assert_eq!(range("pair"), ("0".into(), "2".into()));

    let names = v.strings("material_names");
    assert_eq!(names, ["air", "aluminium", "steel"]);
    let pairs = v.strings("pair_names");
    assert_eq!(pairs, ["air__aluminium", "air__steel", "aluminium__steel"]);
    assert_eq!(pairs[pair_index(2, 1)], "aluminium__steel");
}

#[test]
fn the_vtp_of_an_empty_mesh_is_valid() {
    // A volume of one material's values: no edge, an empty mesh (a warning, not an error).
    let case = phantom("sphere", Some([12, 12, 12]), None, None);
    let out = case.path("e.vtp");
    let vol = case.volume.display().to_string();
    let (code, _, err) = ctmesh(&[
        "extract",
        &vol,
        "-m",
        "a=-5000+-100",
        "-m",
        "b=-9000+-100",
        "-o",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = read_vtp(&out);
    assert_eq!(v.piece["NumberOfPoints"], "0");
    assert_eq!(v.piece["NumberOfPolys"], "0");
    assert!(v.array("connectivity", "Polys", "Int64").is_empty());
    assert_eq!(v.strings("material_names"), ["a", "b"]);
}

#[test]
fn vtp_and_stl_bytes_do_not_depend_on_brick_size_or_threads() {
    let case = phantom("three", Some([34, 30, 28]), None, None);
    let run = |brick: &str, threads: &str| -> Vec<Vec<u8>> {
        let tag = format!("b{brick}-t{threads}").replace(',', "x");
        let dir = case.path(&tag);
        std::fs::create_dir(&dir).unwrap();
        let args = ["--brick", brick, "--threads", threads];
        extract_ok(&case, &dir.join("m.vtp"), &args);
        extract_ok(&case, &dir.join("m.stl"), &args);
        ["m.vtp", "air.stl", "aluminium.stl", "steel.stl"]
            .map(|f| std::fs::read(dir.join(f)).unwrap())
            .to_vec()
    };
    let reference = run("64", "1");
    for (brick, threads) in [("64", "2"), ("9,11,13", "1"), ("9,11,13", "2")] {
        let got = run(brick, threads);
        for (k, name) in ["m.vtp", "air.stl", "aluminium.stl", "steel.stl"]
            .iter()
            .enumerate()
        {
            assert!(
                got[k] == reference[k],
                "brick {brick}, threads {threads}: {name} differs"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// STL solids

/// A binary STL welded by exact position: (faces, positions, signed volume).
fn read_stl(path: &Path) -> (Vec<[u32; 3]>, usize, f64) {
    let b = std::fs::read(path).unwrap();
    assert!(
        b.len() >= 84 && !b.starts_with(b"solid"),
        "{}",
        path.display()
    );
    let n = u32::from_le_bytes(b[80..84].try_into().unwrap()) as usize;
    assert_eq!(b.len(), 84 + 50 * n);
    let f = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
    let (mut faces, mut vol) = (Vec::with_capacity(n), 0.0);
    for i in 0..n {
        let o = 84 + 50 * i + 12;
        let t: [[f32; 3]; 3] =
            std::array::from_fn(|k| std::array::from_fn(|a| f(o + 12 * k + 4 * a)));
        faces.push(t.map(|v| {
            let next = ids.len() as u32;
            *ids.entry(v.map(f32::to_bits)).or_insert(next)
        }));
        let [a, c, d] = t.map(|v| v.map(f64::from));
        vol += (a[0] * (c[1] * d[2] - c[2] * d[1]) - a[1] * (c[0] * d[2] - c[2] * d[0])
            + a[2] * (c[0] * d[1] - c[1] * d[0]))
            / 6.0;
    }
    (faces, ids.len(), vol)
}

/// Volume of the box `[lo, hi]` below the plane `n·x < c` (`n[2] > 0`): the integral of
/// the clipped height over x and y, by a fine midpoint rule in x and the exact
/// piecewise-linear integral in y.
fn box_below_plane(lo: [f64; 3], hi: [f64; 3], n: [f64; 3], c: f64) -> f64 {
    let steps = 4000;
    let dx = (hi[0] - lo[0]) / steps as f64;
    let mut vol = 0.0;
    for i in 0..steps {
        let x = lo[0] + (i as f64 + 0.5) * dx;
        // z(y) = (c − n0 x − n1 y)/n2, clipped to [lo2, hi2]; integrate over y finely.
        let ys = 4000;
        let dy = (hi[1] - lo[1]) / ys as f64;
        for j in 0..ys {
            let y = lo[1] + (j as f64 + 0.5) * dy;
            let z = (c - n[0] * x - n[1] * y) / n[2];
            vol += (z.clamp(lo[2], hi[2]) - lo[2]) * dx * dy;
        }
    }
    vol
}

#[test]
fn each_stl_is_a_closed_solid_with_the_phantoms_analytic_volume() {
    // A tilted aluminium/air plane through the whole volume: both materials touch the box,
    // the aluminium closed by its caps there, the air (the surrounding material) by the box
    // closure. Aluminium = the box below the plane, air = the box less that.
    let case = phantom("plane", Some([32, 32, 32]), None, None);
    let out = case.path("solids/part.stl");
    std::fs::create_dir(case.path("solids")).unwrap();
    extract_ok(&case, &out, &[]);
    let ctmesh::phantom::Shape::HalfSpace { normal, offset } = case.scene.primitives[0].shape
    else {
        panic!("the plane phantom is a half-space")
    };
    // The box: half a voxel outside the outer voxel centres.
    let (lo, hi) = ([-0.5; 3], case.scene.size.map(|s| s as f64 - 0.5));
    let box_volume: f64 = (0..3).map(|a| hi[a] - lo[a]).product();
    let al = box_below_plane(lo, hi, normal, offset);
    let mut total = 0.0;
    for (name, truth) in [("air", box_volume - al), ("aluminium", al)] {
        let path = case.path(&format!("solids/{name}.stl"));
        let (faces, _, vol) = read_stl(&path);
        let s = check_surface(&faces);
        assert!(s.is_closed_manifold(), "{name}.stl: {s:?}");
        assert_eq!(
            (s.components, s.euler),
            (1, 2),
            "{name}.stl: one sphere-like solid"
        );
        let err = vol / truth - 1.0;
        eprintln!(
            "{name}: volume {vol:.1}, analytic {truth:.1} ({:+.4} %)",
            100.0 * err
        );
        assert!(err.abs() < 0.005, "{name}: volume {vol}, analytic {truth}");
        total += vol;
    }
    assert!(
        (total / box_volume - 1.0).abs() < 1e-4,
        "{total} vs the box {box_volume}"
    );
    assert!(!out.exists(), "the given file name only chooses the folder");
}

#[test]
fn three_material_solids_are_closed_positive_and_fill_the_box() {
    // Air around an aluminium block with a steel pin and ball poking out: every solid
    // closed, the air a box with the parts as its cavity.
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let out = case.path("x.stl");
    extract_ok(&case, &out, &[]);
    let mesh = read_ply(&{
        let p = case.path("x.ply");
        extract_ok(&case, &p, &[]);
        p
    })
    .unwrap();
    let box_volume: f64 = case.scene.size.iter().map(|&s| s as f64).product();
    let mut total = 0.0;
    for (j, name) in ["air", "aluminium", "steel"].iter().enumerate() {
        let (faces, _, vol) = read_stl(&case.path(&format!("{name}.stl")));
        let s = check_surface(&faces);
        assert!(s.is_closed_manifold(), "{name}.stl: {s:?}");
        assert!(vol > 0.0, "{name}: volume {vol}");
        // Inside the volume the solid's volume is the one its mesh faces enclose (the air's
        // is the box less the parts).
        if j > 0 {
            let enclosed = enclosed(&mesh, j as u8);
            assert!(
                (vol / enclosed - 1.0).abs() < 1e-6,
                "{name}: {vol} vs {enclosed}"
            );
        }
        total += vol;
    }
    assert!(
        (total / box_volume - 1.0).abs() < 1e-4,
        "{total} vs the box {box_volume}"
    );
}

fn enclosed(mesh: &Mesh, j: u8) -> f64 {
    mesh.outward_faces(j)
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].map(f64::from));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

#[test]
fn stl_materials_writes_only_the_chosen_solids() {
    let case = phantom("three", Some([24, 24, 24]), None, None);
    let out = case.path("x.stl");
    extract_ok(&case, &out, &["--stl-materials", "steel,aluminium"]);
    assert!(case.path("steel.stl").exists() && case.path("aluminium.stl").exists());
    assert!(!case.path("air.stl").exists());
    let (code, _, err) = case.extract(&out, &["--stl-materials", "steel,wood"]);
    assert_ne!(code, 0);
    assert!(
        err.contains("--stl-materials") && err.contains("'wood'"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------
// The coloured PLY

#[test]
fn colored_ply_gives_each_face_its_pairs_palette_colour() {
    let case = phantom("three", Some([28, 26, 24]), None, None);
    let (plain, colored, text) = (case.path("m.ply"), case.path("c.ply"), case.path("ca.ply"));
    extract_ok(&case, &plain, &[]);
    extract_ok(&case, &colored, &["--colors"]);
    extract_ok(&case, &text, &["--colors", "--ascii"]);
    let mesh = read_ply(&plain).unwrap();
    // The coloured file reads as the same mesh (render and slice take it).
    assert_eq!(read_ply(&colored).unwrap(), mesh);
    assert_eq!(read_ply(&text).unwrap(), mesh);
    let bytes = std::fs::read(&colored).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(
        header.ends_with(
            "property uchar material_front\nproperty uchar material_back\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
        ),
        "{header}"
    );
    let faces = &bytes[end + 12 * mesh.vertices.len()..];
    assert_eq!(faces.len(), 18 * mesh.faces.len());
    let mut seen = std::collections::BTreeSet::new();
    for (i, r) in faces.chunks_exact(18).enumerate() {
        let (front, back) = (r[13], r[14]);
        assert_eq!((front, back), (mesh.front[i], mesh.back[i]));
        assert_eq!([r[15], r[16], r[17]], pair_colour(front, back), "face {i}");
        seen.insert([r[15], r[16], r[17]]);
    }
    assert_eq!(seen.len(), 3, "three pairs, three colours");
    let text = std::fs::read_to_string(&text).unwrap();
    let first_face = text
        .lines()
        .skip_while(|l| *l != "end_header")
        .nth(1 + mesh.vertices.len())
        .unwrap();
    let [r, g, b] = pair_colour(mesh.front[0], mesh.back[0]);
    assert!(
        first_face.ends_with(&format!(" {r} {g} {b}")),
        "{first_face}"
    );
    // Colours are for the PLY only.
    let (code, _, err) = case.extract(&case.path("m.obj"), &["--colors"]);
    assert_ne!(code, 0);
    assert!(err.contains("--colors"), "{err}");
}

// ---------------------------------------------------------------------------------------
// Error lines

#[test]
fn repeated_clauses_are_found() {
    assert_eq!(
        repeated_clause("ctmesh: error: nope.nrrd: no such file or folder: no such file or folder"),
        Some("no such file or folder".into())
    );
    let disk = "ctmesh: error: out.ply: No space left on device (os error 28) at path \"d/.out.ply.x.part\"";
    assert_eq!(
        repeated_clause(&format!("{disk}: {}", &disk[15..])),
        Some("out.ply".into())
    );
    assert_eq!(repeated_clause(disk), None);
}

#[test]
fn every_error_line_of_the_commands_says_each_thing_once() {
    let case = phantom("three", Some([20, 20, 20]), None, None);
    let dir = case.dir.path();
    let vol = case.volume.display().to_string();
    let missing = dir.join("nope.nrrd").display().to_string();
    let missing_ply = dir.join("nope.ply").display().to_string();
    let ply = dir.join("m.ply").display().to_string();
    extract_ok(&case, Path::new(&ply), &[]);
    let not_ply = dir.join("bad.ply");
    std::fs::write(&not_ply, b"ply\nformat ascii 1.0\n").unwrap();
    let not_ply = not_ply.display().to_string();
    // A folder that exists but where nothing can be created.
    let unwritable = "/proc";
    let out = |name: &str| format!("{unwritable}/{name}");
    let m = ["-m", "air=1000+-600", "-m", "al=12000+-1500"];
    let mut cases: Vec<Vec<String>> = Vec::new();
    let mut add = |args: &[&str]| cases.push(args.iter().map(|s| s.to_string()).collect());
    add(&["info", &missing]);
    add(&["info", &vol, "--histogram", &out("h.png")]);
    add(&[
        "extract",
        &missing,
        m[0],
        m[1],
        m[2],
        m[3],
        "-o",
        &out("x.ply"),
    ]);
    for o in ["x.ply", "x.vtp", "x.obj", "x.stl"] {
        add(&["extract", &vol, m[0], m[1], m[2], m[3], "-o", &out(o)]);
    }
    for (flag, o) in [("--labels", "l.nrrd"), ("--edge-points", "e.ply")] {
        add(&["extract", &vol, m[0], m[1], m[2], m[3], flag, &out(o)]);
    }
    let wd = out("wd");
    add(&[
        "extract",
        &vol,
        m[0],
        m[1],
        m[2],
        m[3],
        "-o",
        &ply,
        "--work-dir",
        &wd,
    ]);
    let obj = dir.join("m.obj").display().to_string();
    add(&[
        "extract", &vol, m[0], m[1], m[2], m[3], "-o", &obj, "--colors",
    ]);
    add(&["phantom", "sphere", "-o", &out("p.nrrd")]);
    add(&[
        "render",
        &missing_ply,
        "-o",
        &dir.join("r.png").display().to_string(),
    ]);
    add(&[
        "render",
        &not_ply,
        "-o",
        &dir.join("r.png").display().to_string(),
    ]);
    add(&["render", &ply, "-o", &out("r.png")]);
    let slice = dir.join("s.png").display().to_string();
    add(&[
        "slice",
        &vol,
        m[0],
        m[1],
        m[2],
        m[3],
        "--mesh",
        &missing_ply,
        "-o",
        &slice,
    ]);
    add(&[
        "slice", &vol, m[0], m[1], m[2], m[3], "--mesh", &not_ply, "-o", &slice,
    ]);
    add(&["slice", &missing, m[0], m[1], m[2], m[3], "-o", &slice]);
    add(&["demo", "--dir", &out("demo")]);
    add(&[
        "extract",
        &vol,
        m[0],
        m[1],
        m[2],
        m[3],
        "--report",
        &out("rep"),
    ]);
    add(&["report", &ply, "-o", &out("rep")]);
    let rep = dir.join("rep").display().to_string();
    add(&["report", &missing_ply, "-o", &rep]);
    add(&["report", &not_ply, "-o", &rep]);
    add(&["report", &ply, "-o", &rep, "--volume", &missing]);
    let mut failures = Vec::new();
    for args in &cases {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = ctmesh(&refs);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        eprintln!("{}", lines.join(" | "));
        if code == 0 || lines.len() != 1 {
            failures.push(format!("{args:?}: exit {code}, stderr {err:?}"));
        } else if let Some(c) = repeated_clause(lines[0]) {
            failures.push(format!("{args:?}: '{c}' twice in {}", lines[0]));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_full_disk_is_said_once_through_every_wrapper() {
    use ctmesh::mesh::MeshError;
    use ctmesh::phantom::PhantomError;
    use ctmesh::picture::PictureError;
    use ctmesh::pipeline::extract::ExtractError;
    use ctmesh::pipeline::job::JobError;
    use ctmesh::pipeline::{CheckpointError, Halt};
    use ctmesh::volume::VolumeError;
    use std::path::PathBuf;
    // What the temporary-file crate makes of ENOSPC on an output's temporary.
    let full = || {
        let e = std::io::Error::from_raw_os_error(28);
        std::io::Error::new(e.kind(), format!("{e} at path \"d/.out.part\""))
    };
    let p = || PathBuf::from("d/out.ply");
    let ckpt = || CheckpointError::Io {
        path: PathBuf::from("w/edges/0.ckpt"),
        error: full(),
    };
    let errors: Vec<anyhow::Error> = vec![
        MeshError::Io {
            path: p(),
            error: full(),
        }
        .into(),
        ExtractError::Mesh(MeshError::Io {
            path: p(),
            error: full(),
        })
        .into(),
        ExtractError::Halt(Halt::Checkpoint(ckpt())).into(),
        ExtractError::Job(JobError::Checkpoint(ckpt())).into(),
        ExtractError::LabelVolume {
            path: p(),
            error: full(),
        }
        .into(),
        VolumeError::Io {
            path: p(),
            error: full(),
        }
        .into(),
        PhantomError::Io {
            path: p(),
            error: full(),
        }
        .into(),
        PictureError::Io {
            path: p(),
            error: full(),
        }
        .into(),
        anyhow::Error::from(full()).context("--edge-points d/e.ply"),
    ];
    for e in errors {
        // As the binary prints it: the error and its causes, joined.
        let line = format!("ctmesh: error: {e:#}");
        assert_said_once(&line);
        assert!(line.contains("No space left on device"), "{line}");
    }
}
