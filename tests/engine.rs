//! The out-of-core engine (issue 6). Resumable jobs: `ctmesh extract --work-dir DIR` killed with SIGKILL at several
//! points (early, during the graph-cut, during meshing) and resumed gives the same bytes as
//! an uninterrupted run; finished units are not redone; a resume with other parameters or
//! another input is refused; a corrupt or truncated checkpoint is detected and redone;
//! Ctrl-C stops cleanly and leaves a resumable job; without `--work-dir` the temporary
//! folder is removed. Memory: mesh pieces beyond their share of `--memory-limit` spill to
//! the work folder and are welded slab by slab into the same bytes.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::*;

/// The bytes a job writes: the mesh, the label volume and the edge-points.
fn outputs(dir: &Path) -> Vec<Vec<u8>> {
    ["m.ply", "l.nrrd", "e.ply"]
        .iter()
        .map(|n| std::fs::read(dir.join(n)).unwrap_or_else(|e| panic!("{n}: {e}")))
        .collect()
}

struct Job<'a> {
    case: &'a Case,
    extra: Vec<String>,
}

impl Job<'_> {
    fn args(&self, out: &Path, work: Option<&Path>, resume: bool) -> Vec<String> {
        let mut a: Vec<String> = vec!["extract".into(), self.case.volume.display().to_string()];
        a.extend(self.case.flags.iter().cloned());
        for (flag, name) in [
            ("-o", "m.ply"),
            ("--labels", "l.nrrd"),
            ("--edge-points", "e.ply"),
        ] {
            a.extend([flag.into(), out.join(name).display().to_string()]);
        }
        if !self.extra.iter().any(|e| e == "--brick") {
            a.extend(["--brick".into(), "16".into()]);
        }
        a.extend(["--threads".into(), "2".into()]);
        a.extend(["--progress".into(), "json".into()]);
        if let Some(w) = work {
            a.extend(["--work-dir".into(), w.display().to_string()]);
        }
        if resume {
            a.push("--resume".into());
        }
        a.extend(self.extra.iter().cloned());
        a
    }

    /// Runs to the end; returns (exit code, stderr).
    fn run(&self, out: &Path, work: Option<&Path>, resume: bool) -> (i32, String) {
        std::fs::create_dir_all(out).unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_ctmesh"))
            .args(self.args(out, work, resume))
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    }

    /// Starts the job and sends `signal` to it once a progress line satisfies `when`;
    /// returns the exit status (None: killed by a signal), stderr, and whether the signal
    /// was sent before the job ended.
    fn interrupt(
        &self,
        out: &Path,
        work: &Path,
        resume: bool,
        signal: i32,
        when: impl Fn(&serde_json::Value) -> bool,
    ) -> (Option<i32>, String, bool) {
        std::fs::create_dir_all(out).unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_ctmesh"));
        cmd.args(self.args(out, Some(work), resume));
        signal_when(cmd, signal, when)
    }
}

/// Runs `cmd`, sends `signal` once a JSON progress line on its stderr satisfies `when`:
/// (exit code, stderr, whether the signal was sent).
fn signal_when(
    mut cmd: Command,
    signal: i32,
    when: impl Fn(&serde_json::Value) -> bool,
) -> (Option<i32>, String, bool) {
    let mut child = cmd.stderr(Stdio::piped()).spawn().unwrap();
    let mut log = String::new();
    let mut sent = false;
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        log.push_str(&line);
        log.push('\n');
        if !sent && serde_json::from_str::<serde_json::Value>(&line).is_ok_and(|v| when(&v)) {
            // libc::kill on our own child's pid.
            unsafe { libc::kill(child.id() as i32, signal) };
            sent = true;
        }
    }
    let status = child.wait().unwrap();
    (status.code(), log, sent)
}

fn stage_at(stage: &'static str, min_done: u64) -> impl Fn(&serde_json::Value) -> bool {
    move |v| v["stage"] == stage && v["done"].as_u64().is_some_and(|d| d >= min_done)
}

/// Every file below `dir`.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The finished units of `stage` (not the temporary file of one being written when the
/// run was killed).
fn units(work: &Path, stage: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(work.join(stage))
        .map(|d| {
            d.map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|x| x == "ckpt"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// How many units of `stage` a run says it took from checkpoints.
fn reused(log: &str, stage: &str) -> u64 {
    log.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["message"].as_str().map(String::from))
        .filter_map(|m| {
            let rest = m.strip_prefix(&format!("{stage}: "))?;
            let (n, tail) = rest.split_once(" of ")?;
            tail.contains("taken from checkpoints")
                .then(|| n.parse::<u64>().ok())
                .flatten()
        })
        .sum()
}

fn case() -> Case {
    phantom("part", Some([96, 96, 48]), None, None)
}

#[test]
fn a_job_killed_at_any_point_and_resumed_writes_the_same_bytes() {
    let case = case();
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let (code, err) = job.run(&case.path("ref"), None, false);
    assert_eq!(code, 0, "{err}");
    let reference = outputs(&case.path("ref"));

    // One job killed three times — early, during the graph-cut, during meshing — and
    // resumed each time.
    let work = case.path("job");
    let out = case.path("out");
    type When = Box<dyn Fn(&serde_json::Value) -> bool>;
    let kills: [(&str, When); 3] = [
        ("edges", Box::new(stage_at("edges", 20))),
        ("graphcut", Box::new(stage_at("graphcut", 0))),
        ("contour", Box::new(stage_at("contour", 60))),
    ];
    let mut resume = false;
    for (at, when) in kills.iter() {
        let (status, log, sent) = job.interrupt(&out, &work, resume, libc::SIGKILL, when);
        assert!(sent, "the job ended before the kill {at}:\n{log}");
        assert_eq!(status, None, "not killed {at}:\n{log}");
        assert!(
            !out.join("m.ply").exists(),
            "a mesh appeared though killed {at}"
        );
        resume = true;
    }
    // What the killed runs finished is there; the resume takes it and does the rest.
    let done_edges = units(&work, "edges").len() as u64;
    let done_contour = units(&work, "contour").len() as u64;
    assert!(
        done_edges == 6 * 6 * 3,
        "edges finished before the graph-cut"
    );
    assert!(
        (60..108).contains(&done_contour),
        "{done_contour} contour units"
    );
    let (code, log) = job.run(&out, Some(&work), true);
    assert_eq!(code, 0, "{log}");
    assert_eq!(reused(&log, "edges"), done_edges, "{log}");
    assert_eq!(reused(&log, "contour"), done_contour, "{log}");
    assert_eq!(reused(&log, "graphcut"), 1, "{log}");
    assert!(outputs(&out) == reference, "resumed output differs");
    // Nothing half-written is left in the job's folder after the resume.
    let leftovers: Vec<_> = walk(&work)
        .into_iter()
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.ends_with(".part") || p.components().any(|c| c.as_os_str() == "scratch")
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // Resuming a finished job redoes nothing and writes the same bytes again.
    let out2 = case.path("out2");
    let (code, log) = job.run(&out2, Some(&work), true);
    assert_eq!(code, 0, "{log}");
    assert_eq!(reused(&log, "regions"), 108);
    assert!(outputs(&out2) == reference);
}

#[test]
fn jobs_killed_at_random_moments_resume_to_the_same_bytes() {
    let case = phantom("three", Some([48, 40, 36]), None, None);
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let (code, err) = job.run(&case.path("ref"), None, false);
    assert_eq!(code, 0, "{err}");
    let reference = outputs(&case.path("ref"));
    // Kill after the n-th progress line, for several n, each in a fresh job.
    for n in [1usize, 5, 9, 14, 20] {
        let work = case.path(&format!("job{n}"));
        let out = case.path(&format!("out{n}"));
        let count = std::sync::atomic::AtomicUsize::new(0);
        let (status, log, sent) = job.interrupt(&out, &work, false, libc::SIGKILL, |_| {
            count.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1 >= n
        });
        assert!(
            sent && status.is_none(),
            "not killed after line {n}:\n{log}"
        );
        assert!(!out.join("m.ply").exists(), "a mesh appeared though killed");
        let (code, log) = job.run(&out, Some(&work), true);
        assert_eq!(code, 0, "kill after line {n}: {log}");
        assert!(
            outputs(&out) == reference,
            "kill after line {n}: output differs"
        );
    }
}

#[test]
fn a_resume_with_other_parameters_or_another_input_is_refused() {
    let case = phantom("three", Some([32, 32, 32]), None, None);
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let work = case.path("job");
    let (code, err) = job.run(&case.path("a"), Some(&work), false);
    assert_eq!(code, 0, "{err}");

    let check = |code: i32, err: &str, needle: &str, out: &Path| {
        assert_ne!(code, 0, "accepted: {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "one line expected: {err}");
        assert!(lines[0].contains("--resume"), "{err}");
        assert!(lines[0].contains(needle), "'{needle}' not in: {err}");
        assert!(!out.join("m.ply").exists(), "refused, yet wrote a mesh");
    };
    let other = Job {
        case: &case,
        extra: vec!["--lambda".into(), "2".into()],
    };
    let (code, err) = other.run(&case.path("b"), Some(&work), true);
    check(code, &err, "--lambda 1, not 2", &case.path("b"));
    let other = Job {
        case: &case,
        extra: vec!["--brick".into(), "8".into()],
    };
    let (code, err) = other.run(&case.path("c"), Some(&work), true);
    check(code, &err, "--brick", &case.path("c"));

    // The same path, another volume.
    let moved = phantom("three", Some([32, 32, 32]), Some(1.4), None);
    std::fs::copy(&moved.volume, &case.volume).unwrap();
    let (code, err) = job.run(&case.path("d"), Some(&work), true);
    check(code, &err, "not the volume", &case.path("d"));

    // A new job over a folder that holds one, and a resume of nothing.
    let (code, err) = job.run(&case.path("e"), Some(&work), false);
    assert_ne!(code, 0);
    assert!(
        err.contains("--work-dir") && err.contains("--resume"),
        "{err}"
    );
    let (code, err) = job.run(&case.path("f"), Some(&case.path("nothing")), true);
    assert_ne!(code, 0);
    assert!(err.contains("no ctmesh job"), "{err}");
}

#[test]
fn a_corrupt_or_truncated_checkpoint_is_detected_and_redone() {
    let case = phantom("three", Some([40, 36, 34]), None, None);
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let work = case.path("job");
    let (code, err) = job.run(&case.path("a"), Some(&work), false);
    assert_eq!(code, 0, "{err}");
    let reference = outputs(&case.path("a"));

    let edges = units(&work, "edges");
    let mut bytes = std::fs::read(&edges[3]).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    std::fs::write(&edges[3], &bytes).unwrap();
    let contour = units(&work, "contour");
    let len = std::fs::metadata(&contour[5]).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&contour[5])
        .unwrap()
        .set_len(len / 3)
        .unwrap();
    std::fs::write(units(&work, "graphcut").pop().unwrap(), b"garbage").unwrap();

    let (code, log) = job.run(&case.path("b"), Some(&work), true);
    assert_eq!(code, 0, "{log}");
    let redone = log.matches("redoing that unit").count();
    assert_eq!(redone, 3, "{log}");
    assert_eq!(reused(&log, "edges"), edges.len() as u64 - 1);
    assert_eq!(reused(&log, "contour"), contour.len() as u64 - 1);
    assert!(outputs(&case.path("b")) == reference);
    // The redone units were saved again, whole: a further resume takes every unit.
    let (code, log) = job.run(&case.path("c"), Some(&work), true);
    assert_eq!(code, 0, "{log}");
    assert_eq!(log.matches("redoing that unit").count(), 0, "{log}");
    assert_eq!(reused(&log, "edges"), edges.len() as u64);
}

/// The triangles of a binary STL welded by exact position.
fn stl_faces(path: &Path) -> Vec<[u32; 3]> {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let n = u32::from_le_bytes(b[80..84].try_into().unwrap()) as usize;
    assert_eq!(b.len(), 84 + 50 * n, "{}", path.display());
    let mut ids = std::collections::HashMap::new();
    (0..n)
        .map(|i| {
            std::array::from_fn(|k| {
                let o = 84 + 50 * i + 12 + 12 * k;
                let next = ids.len() as u32;
                *ids.entry(b[o..o + 12].to_vec()).or_insert(next)
            })
        })
        .collect()
}

#[test]
fn a_job_resumed_with_an_stl_output_redoes_the_contouring_with_the_box_closure() {
    // Only the STL solids need the box closure, so a job that wrote a PLY saved contour
    // units without it. Resumed with an STL output it must not take them: it redoes the
    // contouring (into units of its own) and takes every phase before it.
    let case = phantom("three", Some([32, 32, 30]), None, None);
    let work = case.path("job");
    let run = |out: &str, job: bool, resume: bool| -> String {
        let out = case.path(out);
        std::fs::create_dir_all(out.parent().unwrap()).unwrap();
        let mut a: Vec<String> = vec!["extract".into(), case.volume.display().to_string()];
        a.extend(case.flags.iter().cloned());
        a.extend(["-o".into(), out.display().to_string()]);
        a.extend(["--brick", "16", "--threads", "2", "--progress", "json"].map(String::from));
        if job {
            a.extend(["--work-dir".into(), work.display().to_string()]);
        }
        if resume {
            a.push("--resume".into());
        }
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        let (code, _, err) = ctmesh(&refs);
        assert_eq!(code, 0, "{err}");
        err
    };
    let solids = ["air.stl", "aluminium.stl", "steel.stl"];
    let read = |dir: &str| solids.map(|f| std::fs::read(case.path(dir).join(f)).unwrap());
    run("ref/m.stl", false, false);
    let reference = read("ref");

    run("a/m.ply", true, false);
    let contour = units(&work, "contour").len() as u64;
    assert_eq!(contour, 8);
    assert!(units(&work, "contour-closure").is_empty());

    let log = run("b/m.stl", true, true);
    assert_eq!(reused(&log, "contour"), 0, "{log}");
    assert_eq!(reused(&log, "regions"), 8, "{log}");
    assert_eq!(reused(&log, "graphcut"), 1, "{log}");
    assert_eq!(units(&work, "contour-closure").len() as u64, contour);
    assert!(read("b") == reference, "resumed solids differ");
    for f in solids {
        let s = ctmesh::mesh::check_surface(&stl_faces(&case.path("b").join(f)));
        assert!(s.is_closed_manifold(), "{f}: {s:?}");
    }

    // Either output resumed again takes its own units, and writes the same bytes.
    let log = run("c/m.stl", true, true);
    assert_eq!(reused(&log, "contour"), contour, "{log}");
    assert!(read("c") == reference);
    let log = run("d/m.ply", true, true);
    assert_eq!(reused(&log, "contour"), contour, "{log}");
    assert!(
        std::fs::read(case.path("d/m.ply")).unwrap()
            == std::fs::read(case.path("a/m.ply")).unwrap()
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_leaves_a_resumable_job() {
    let case = case();
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let (code, err) = job.run(&case.path("ref"), None, false);
    assert_eq!(code, 0, "{err}");
    let work = case.path("job");
    let out = case.path("out");
    let (status, log, sent) =
        job.interrupt(&out, &work, false, libc::SIGINT, stage_at("offsets", 10));
    assert!(sent, "{log}");
    assert_eq!(status, Some(130), "{log}");
    let last = log.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("ctmesh: error: interrupted") && last.contains("--resume"),
        "{last}"
    );
    // Nothing half-written beside the outputs.
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
    let (code, log) = job.run(&out, Some(&work), true);
    assert_eq!(code, 0, "{log}");
    assert!(reused(&log, "offsets") >= 10, "{log}");
    assert!(outputs(&out) == outputs(&case.path("ref")));
}

#[test]
fn without_a_work_dir_the_temporary_one_is_removed() {
    let case = phantom("three", Some([32, 32, 32]), None, None);
    let tmp = case.path("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let out = case.path("out");
    std::fs::create_dir_all(&out).unwrap();
    let job = Job {
        case: &case,
        extra: vec![],
    };
    let o = Command::new(env!("CARGO_BIN_EXE_ctmesh"))
        .args(job.args(&out, None, false))
        .env("TMPDIR", &tmp)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let left: Vec<_> = std::fs::read_dir(&tmp).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn mesh_pieces_spilled_to_disk_weld_into_the_same_bytes() {
    use clap::Parser;
    use ctmesh::cli::{Cli, Command as Cmd};
    use ctmesh::config::ExtractConfig;
    use ctmesh::mesh::{PlyFormat, PlyStream, write_ply_to};
    use ctmesh::pipeline::extract::{edges_and_labels, mesh_edges, mesh_edges_in};
    use ctmesh::pipeline::job::WorkDir;
    use ctmesh::pipeline::{Driver, Progress};

    let case = phantom("three", Some([40, 36, 34]), None, None);
    let mut args: Vec<String> = vec![
        "ctmesh".into(),
        "extract".into(),
        case.volume.display().to_string(),
    ];
    args.extend(case.flags.iter().cloned());
    args.extend(["-o".into(), case.path("m.ply").display().to_string()]);
    args.extend(["--brick".into(), "8,16,12".into()]);
    let Cmd::Extract(a) = Cli::try_parse_from(args).unwrap().command else {
        unreachable!()
    };
    let mut cfg = ExtractConfig::from_args(&a).unwrap();
    let vol = ctmesh::volume::open(&cfg.input, &cfg.open).unwrap();
    let driver = Driver::new(2, Progress::quiet()).unwrap();
    let r = edges_and_labels(&cfg, &vol, &driver).unwrap();

    let whole = mesh_edges(&cfg, &vol, &driver, &r, None).unwrap();
    let mut expected = Vec::new();
    write_ply_to(&mut expected, &whole.mesh, PlyFormat::BinaryLittleEndian).unwrap();
    assert!(whole.report.faces > 1000);

    // A limit so small that every piece goes to disk.
    cfg.run.memory_limit = 64;
    let work = WorkDir::temporary().unwrap();
    let mut streamed = PlyStream::new(Vec::new(), PlyFormat::BinaryLittleEndian);
    let report = mesh_edges_in(&cfg, &vol, &driver, &r, None, Some(&work), &mut streamed).unwrap();
    streamed.flush().unwrap();
    let pieces = units(work.root(), "pieces").len() as u64;
    assert_eq!(report.spilled_pieces, pieces);
    // Every piece that holds anything went to disk (empty ones take no memory).
    assert!((15..=45).contains(&pieces), "{pieces} of 45 pieces spilled");
    assert!(streamed.get_ref() == &expected, "spilled merge differs");
}

#[test]
fn ctrl_c_stops_the_phantom_and_leaves_no_partial_file() {
    // 60 slabs of 8 planes; the signal goes once two are done.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.nrrd");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ctmesh"));
    cmd.args(["phantom", "part", "--size", "384,384,480", "--brick", "8"])
        .args(["--progress", "json", "--threads", "2", "-o"])
        .arg(&out);
    let (code, log, sent) = signal_when(cmd, libc::SIGINT, stage_at("phantom", 2));
    assert!(sent, "{log}");
    assert_eq!(code, Some(130), "{log}");
    let last = log.lines().last().unwrap_or_default();
    assert_eq!(
        last, "ctmesh: error: interrupted; nothing was written",
        "{log}"
    );
    // Neither the volume, nor its truth, nor the temporary file being written.
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}
