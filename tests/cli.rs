//! The binary end to end: `ctmesh info` on raw volumes, and bad flags giving one clear line.

mod common;

use std::path::Path;

use common::ctmesh;

/// A u16 volume of three materials in slabs (air, aluminium, steel) with a deterministic
/// ±200 ripple, written little or big endian.
fn write_three_slabs(path: &Path, dims: [usize; 3], big_endian: bool) {
    let mut bytes = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let base = match i * 3 / dims[0] {
                    0 => 1000u16,
                    1 => 12000,
                    _ => 30000,
                };
                let ripple = ((i * 7 + j * 13 + k * 29) % 401) as i32 - 200;
                let v = (base as i32 + ripple) as u16;
                bytes.extend_from_slice(&if big_endian {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            }
        }
    }
    std::fs::write(path, bytes).unwrap();
}

fn one_line(stderr: &str) -> &str {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    common::assert_said_once(lines[0]);
    lines[0]
}

#[test]
fn info_json_reports_the_header_range_and_suggests_the_three_materials() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("slabs.raw");
    write_three_slabs(&p, [60, 20, 10], true);
    let (code, out, err) = ctmesh(&[
        "info",
        p.to_str().unwrap(),
        "--dims",
        "60,20,10",
        "--dtype",
        "u16",
        "--big-endian",
        "--spacing",
        "0.5,0.5,2",
        "--origin",
        "-1,2,3",
        "--json",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["dims"], serde_json::json!([60, 20, 10]));
    assert_eq!(v["dtype"], "u16");
    assert_eq!(v["spacing"], serde_json::json!([0.5, 0.5, 2.0]));
    assert_eq!(v["origin"], serde_json::json!([-1.0, 2.0, 3.0]));
    assert_eq!(v["min"], 800.0);
    assert_eq!(v["max"], 30200.0);
    assert_eq!(v["bytes"], 60 * 20 * 10 * 2);
    let s = v["suggested"].as_array().unwrap();
    assert_eq!(s.len(), 3, "{s:?}");
    for (m, want) in s.iter().zip([1000.0, 12000.0, 30000.0]) {
        let value = m["value"].as_f64().unwrap();
        let tol = m["tol"].as_f64().unwrap();
        assert!((value - want).abs() < 150.0, "{m}");
        assert!(
            tol > 0.0 && (value - tol) <= want - 150.0 && value + tol >= want + 150.0,
            "range misses the ripple: {m}"
        );
    }
    assert!(v["flags"].as_str().unwrap().starts_with("-m air="));
}

#[test]
fn info_is_the_same_for_every_brick_size_and_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("slabs.raw");
    write_three_slabs(&p, [33, 17, 9], false);
    let run = |extra: &[&str]| {
        let mut args = vec![
            "info",
            p.to_str().unwrap(),
            "--dims",
            "33,17,9",
            "--dtype",
            "u16",
            "--json",
            "-q",
        ];
        args.extend_from_slice(extra);
        let (code, out, err) = ctmesh(&args);
        assert_eq!(code, 0, "{err}");
        out
    };
    let reference = run(&["--brick", "64", "--threads", "1"]);
    for extra in [
        ["--brick", "4"],
        ["--brick", "5,7,3"],
        ["--brick", "1,17,2"],
    ] {
        for threads in ["1", "2"] {
            let mut a = extra.to_vec();
            a.extend(["--threads", threads]);
            assert_eq!(run(&a), reference, "{a:?}");
        }
    }
}

#[test]
fn text_info_prints_ready_to_paste_flags() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.vol");
    write_three_slabs(&p, [30, 10, 4], false);
    let (code, out, err) = ctmesh(&[
        "info",
        p.to_str().unwrap(),
        "--dims",
        "30,10,4",
        "--dtype",
        "u16",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("30 x 10 x 4"), "{out}");
    let flags = out
        .lines()
        .skip_while(|l| !l.contains("suggested materials"))
        .nth(1)
        .unwrap();
    assert_eq!(flags.matches("-m ").count(), 3, "{flags}");
}

#[test]
fn bad_flags_and_inputs_give_one_line_naming_the_flag_or_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.raw");
    std::fs::write(&p, vec![0u8; 1000]).unwrap();
    let ps = p.to_str().unwrap();
    let missing = dir.path().join("nothing.nrrd");
    let unknown = dir.path().join("scan.xyz");
    std::fs::write(&unknown, b"x").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["info", ps, "--dtype", "u8"], "--dims"),
        (vec!["info", ps, "--dims", "10,10,10"], "--dtype"),
        (
            vec!["info", ps, "--dims", "0,10,10", "--dtype", "u8"],
            "--dims",
        ),
        (
            vec!["info", ps, "--dims", "10,-1,10", "--dtype", "u8"],
            "--dims",
        ),
        (
            vec!["info", ps, "--dims", "10,10", "--dtype", "u8"],
            "--dims",
        ),
        (
            vec!["info", ps, "--dims", "10,10,10", "--dtype", "q16"],
            "--dtype",
        ),
        (
            vec!["info", ps, "--dims", "10,10,10", "--dtype", "u16"],
            "v.raw",
        ),
        (
            vec![
                "info",
                ps,
                "--dims",
                "10,10,10",
                "--dtype",
                "u8",
                "--spacing",
                "1,x,1",
            ],
            "--spacing",
        ),
        (
            vec![
                "info",
                ps,
                "--dims",
                "10,10,10",
                "--dtype",
                "u8",
                "--spacing",
                "1,0,1",
            ],
            "--spacing",
        ),
        (
            vec![
                "info", ps, "--dims", "10,10,10", "--dtype", "u8", "--brick", "0",
            ],
            "--brick",
        ),
        (
            vec![
                "info",
                ps,
                "--dims",
                "10,10,10",
                "--dtype",
                "u8",
                "--threads",
                "0",
            ],
            "--threads",
        ),
        (
            vec![
                "info",
                ps,
                "--dims",
                "10,10,10",
                "--dtype",
                "u8",
                "--threads",
                "many",
            ],
            "--threads",
        ),
        (vec!["info", missing.to_str().unwrap()], "nothing.nrrd"),
        (vec!["info", unknown.to_str().unwrap()], "scan.xyz"),
        (vec!["info"], "INPUT"),
        (vec!["frobnicate"], "frobnicate"),
    ];
    for (args, name) in cases {
        let (code, out, err) = ctmesh(&args);
        assert_ne!(code, 0, "{args:?} succeeded: {out}");
        let line = one_line(&err);
        assert!(
            line.contains(name),
            "{args:?}: '{line}' does not name {name}"
        );
    }
}

#[test]
fn demo_writes_closed_meshes_labels_and_one_stl_per_material() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("demo");
    let (code, out, err) = ctmesh(&["demo", "--dir", d.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("every material closed and manifold: true"),
        "{out}"
    );
    let mesh = ctmesh::mesh::read_ply(&d.join("three.ply")).unwrap();
    assert!(mesh.faces.len() > 1000);
    assert!(ctmesh::mesh::check(&mesh).problems().is_empty());
    let pairs: std::collections::BTreeSet<(u8, u8)> = mesh
        .front
        .iter()
        .zip(&mesh.back)
        .map(|(&f, &b)| (f.min(b), f.max(b)))
        .collect();
    assert_eq!(
        pairs.len(),
        3,
        "air/aluminium, air/steel and aluminium/steel interfaces: {pairs:?}"
    );
    for m in ["air", "aluminium", "steel"] {
        assert!(
            d.join(format!("{m}.stl")).metadata().unwrap().len() > 84,
            "{m}.stl"
        );
    }
    let labels = ctmesh::volume::open(&d.join("three_labels.nrrd"), &Default::default()).unwrap();
    assert_eq!(ctmesh::volume::Volume::info(&labels).dims, [64, 64, 64]);
    // The pictures the README shows: decodable PNGs, each more than one colour.
    for name in ["three_slice.png", "three_render.png", "three_histogram.png"] {
        let f = std::fs::File::open(d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut r = png::Decoder::new(std::io::BufReader::new(f))
            .read_info()
            .unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert!(info.width >= 256 && info.height >= 256, "{name}: {info:?}");
        let px = &buf[..info.buffer_size()];
        let colours: std::collections::BTreeSet<&[u8]> = px.chunks(3).collect();
        assert!(colours.len() > 8, "{name}: {} colours", colours.len());
    }
}

#[test]
fn bad_extract_flags_give_one_line_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.raw");
    write_three_slabs(&p, [30, 10, 4], false);
    let ps = p.to_str().unwrap().to_string();
    let out = |name: &str| dir.path().join(name).display().to_string();
    let base = ["extract", &ps, "--dims", "30,10,4", "--dtype", "u16"];
    let two = ["-m", "air=1000+-600", "-m", "al=12000+-1500"];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "-m".into(),
                "air=1000+-600".into(),
                "-o".into(),
                out("m.ply"),
            ],
            "at least two materials",
        ),
        (
            vec![
                "-m".into(),
                "air=1000+-600".into(),
                "-m".into(),
                "air=9000+-600".into(),
                "-o".into(),
                out("m.ply"),
            ],
            "given twice",
        ),
        (
            vec![
                "-m".into(),
                "air=1000+-0".into(),
                "-m".into(),
                "al=12000+-1500".into(),
                "-o".into(),
                out("m.ply"),
            ],
            "TOL must be positive",
        ),
        (
            vec!["-o".into(), out("m.xyz")],
            "expected a .ply, .vtp, .obj, .stl or .3mf file",
        ),
        (
            vec!["-o".into(), out("m.obj"), "--colors".into()],
            "--colors",
        ),
        (
            vec![
                "-o".into(),
                out("m.stl"),
                "--stl-materials".into(),
                "al,wood".into(),
            ],
            "--stl-materials: 'wood' is not a material",
        ),
        (
            vec![
                "-o".into(),
                out("m.ply"),
                "--stl-materials".into(),
                "al".into(),
            ],
            "--stl-materials",
        ),
        (vec!["-o".into(), out("missing/m.ply")], "does not exist"),
        (vec!["--labels".into(), out("l.raw")], "--labels"),
        (vec!["--edge-points".into(), out("e.txt")], "--edge-points"),
        (vec![], "nothing to write"),
        (
            vec!["-o".into(), out("m.ply"), "--psf".into(), "0".into()],
            "--psf",
        ),
        (
            vec!["-o".into(), out("m.ply"), "--lambda".into(), "-1".into()],
            "--lambda",
        ),
        (
            vec!["-o".into(), out("m.ply"), "--smooth".into(), "-0.5".into()],
            "--smooth: expected 0 (no pre-smoothing) or a width",
        ),
        (
            vec![
                "-o".into(),
                out("m.ply"),
                "--max-steps".into(),
                "1000".into(),
            ],
            "--max-steps",
        ),
    ];
    for (extra, want) in cases {
        let mut args: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        // The material cases bring their own -m flags.
        if !extra.iter().any(|a| a == "-m") {
            args.extend(two.iter().map(|s| s.to_string()));
        }
        args.extend(extra.iter().cloned());
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, _, err) = ctmesh(&refs);
        assert_ne!(code, 0, "{args:?} succeeded");
        let line = one_line(&err);
        assert!(
            line.contains(want),
            "{args:?}: '{line}' does not say '{want}'"
        );
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "{args:?} left a file behind"
        );
    }
}
