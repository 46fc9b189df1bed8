//! What an installed ctmesh shows besides its work: `--version` (the crate version and the
//! commit it was built from), the shell completions and the man pages. The subcommands and
//! options checked are read from the same clap definitions the binary parses with
//! (`ctmesh::cli::Cli` through `CommandFactory`), so a new flag is checked without editing
//! this file; a few known ones are named as well, in case that reading came back empty.

mod common;

use std::path::Path;
use std::process::Command;

use clap::CommandFactory;
use common::ctmesh;
use ctmesh::cli::Cli;

/// The subcommands a user can type (clap's own `help` aside).
fn subcommands() -> Vec<String> {
    Cli::command()
        .get_subcommands()
        .filter(|s| !s.is_hide_set())
        .map(|s| s.get_name().to_string())
        .collect()
}

/// The long flags of a subcommand, without the dashes.
fn long_flags(subcommand: &str) -> Vec<String> {
    let cmd = Cli::command();
    let sub = cmd
        .find_subcommand(subcommand)
        .unwrap_or_else(|| panic!("no subcommand {subcommand}"));
    sub.get_arguments()
        .filter(|a| !a.is_hide_set())
        .filter_map(|a| a.get_long().map(String::from))
        .collect()
}

/// roff as a reader sees it: `\-` is a hyphen.
fn unroff(s: &str) -> String {
    s.replace("\\-", "-")
}

fn one_line(stderr: &str) -> &str {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    lines[0]
}

/// HEAD's commit, when this crate's folder is the top of a git work tree (as build.rs asks).
fn git_head() -> Option<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let git = |args: &[&str]| -> Option<String> {
        let out = Command::new("git")
            .args(args)
            .current_dir(dir)
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    let top = git(&["rev-parse", "--show-toplevel"])?;
    if Path::new(&top).canonicalize().ok()? != dir.canonicalize().ok()? {
        return None;
    }
    git(&["rev-parse", "HEAD"])
}

#[test]
fn version_shows_the_crate_version_and_the_commit_it_was_built_from() {
    let expected_commit = match (option_env!("CTMESH_BUILD_COMMIT"), git_head()) {
        (Some(given), _) => Some(given.trim().to_string()),
        (None, Some(head)) => Some(head[..12].to_string()),
        (None, None) => None,
    };
    for flag in ["--version", "-V"] {
        let (code, out, err) = ctmesh(&[flag]);
        assert_eq!(code, 0, "{flag}: {err}");
        let line = out.trim_end();
        let prefix = format!("ctmesh {} (commit ", env!("CARGO_PKG_VERSION"));
        let commit = line
            .strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(')'))
            .unwrap_or_else(|| panic!("{flag}: expected '{prefix}…)', got '{line}'"));
        match &expected_commit {
            Some(c) => assert_eq!(commit, c, "{flag}: built from HEAD {c}"),
            None => assert!(!commit.is_empty(), "{flag}: '{line}'"),
        }
        assert_eq!(line, format!("ctmesh {}", ctmesh::VERSION));
    }
}

#[test]
fn completions_name_every_subcommand_in_each_shell() {
    let subs = subcommands();
    for known in ["info", "extract", "demo", "completions", "man"] {
        assert!(subs.iter().any(|s| s == known), "{known} not in {subs:?}");
    }
    // How each shell's script names a subcommand, as clap_complete writes it.
    let marker = |shell: &str, s: &str| match shell {
        "bash" => format!("ctmesh,{s})"),
        "zsh" => format!("({s})"),
        _ => format!("-a \"{s}\""),
    };
    for shell in ["bash", "zsh", "fish"] {
        let (code, out, err) = ctmesh(&["completions", shell]);
        assert_eq!(code, 0, "{shell}: {err}");
        assert!(err.is_empty(), "{shell}: {err}");
        assert!(out.len() > 1000, "{shell}: a script of {} bytes", out.len());
        for s in &subs {
            let m = marker(shell, s);
            assert!(out.contains(&m), "{shell}: no {m}");
        }
        for flag in ["--material", "--max-steps", "--memory-limit"] {
            let bare = &flag[2..];
            assert!(
                out.contains(flag) || out.contains(bare),
                "{shell}: no {flag}"
            );
        }
    }
    // The other shells clap_complete knows are generated too.
    for shell in ["elvish", "powershell"] {
        let (code, out, err) = ctmesh(&["completions", shell]);
        assert_eq!(code, 0, "{shell}: {err}");
        for s in &subs {
            assert!(out.contains(s.as_str()), "{shell}: no {s}");
        }
    }
}

#[test]
fn fish_completes_every_option_of_extract() {
    let (code, out, err) = ctmesh(&["completions", "fish"]);
    assert_eq!(code, 0, "{err}");
    let flags = long_flags("extract");
    assert!(flags.len() > 20, "{flags:?}");
    let extract: Vec<&str> = out
        .lines()
        .filter(|l| l.contains("__fish_ctmesh_using_subcommand extract\""))
        .collect();
    for flag in &flags {
        let long = format!(" -l {flag} ");
        assert!(
            extract.iter().any(|l| l.contains(&long)),
            "fish: no completion of extract --{flag}"
        );
    }
}

#[test]
fn bash_completion_script_parses() {
    let (code, out, _) = ctmesh(&["completions", "bash"]);
    assert_eq!(code, 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ctmesh.bash");
    std::fs::write(&path, out).unwrap();
    match Command::new("bash").arg("-n").arg(&path).output() {
        Ok(o) => assert!(
            o.status.success(),
            "bash -n: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => eprintln!("bash not run ({e}): syntax not checked"),
    }
}

#[test]
fn completions_for_an_unknown_shell_is_one_clear_line() {
    let (code, out, err) = ctmesh(&["completions", "tcsh"]);
    assert_ne!(code, 0);
    assert!(out.is_empty(), "{out}");
    let line = one_line(&err);
    assert!(line.contains("'tcsh'"), "{line}");
    assert!(
        line.contains("bash") && line.contains("zsh") && line.contains("fish"),
        "{line}"
    );
}

#[test]
fn man_page_of_extract_names_every_option() {
    let (code, out, err) = ctmesh(&["man", "extract"]);
    assert_eq!(code, 0, "{err}");
    let page = unroff(&out);
    assert!(page.contains(".TH ctmesh-extract 1"), "{}", &page[..200]);
    let flags = long_flags("extract");
    for known in [
        "material",
        "materials",
        "output",
        "max-steps",
        "memory-limit",
        "resume",
    ] {
        assert!(flags.iter().any(|f| f == known), "{known} not in {flags:?}");
    }
    for flag in &flags {
        assert!(
            page.contains(&format!("--{flag}")),
            "man extract: no --{flag}"
        );
    }
    assert!(
        page.contains("\\fB-m\\fR, \\fB--material\\fR"),
        "man extract: -m"
    );
}

#[test]
fn every_subcommand_has_a_page_naming_its_options_and_ctmesh_1_lists_them() {
    let (code, out, err) = ctmesh(&["man"]);
    assert_eq!(code, 0, "{err}");
    let top = unroff(&out);
    assert!(top.contains(".TH ctmesh 1"), "{}", &top[..200]);
    assert!(
        top.contains(&format!("ctmesh {}", ctmesh::VERSION)),
        "version in .TH"
    );
    assert!(
        top.contains("ctmesh extract INPUT -m NAME=VALUE+-TOL"),
        "the main job"
    );
    for s in subcommands() {
        assert!(
            top.contains(&format!("ctmesh-{s}(1)")),
            "ctmesh(1): no ctmesh-{s}(1)"
        );
        let (code, out, err) = ctmesh(&["man", &s]);
        assert_eq!(code, 0, "man {s}: {err}");
        let page = unroff(&out);
        assert!(page.contains(&format!(".TH ctmesh-{s} 1")), "man {s}");
        assert!(page.contains(".SH SYNOPSIS") && page.contains(".SH DESCRIPTION"));
        for flag in long_flags(&s) {
            assert!(page.contains(&format!("--{flag}")), "man {s}: no --{flag}");
        }
    }
}

#[test]
fn man_dir_writes_the_same_pages() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("man1");
    let (code, out, err) = ctmesh(&["man", "--dir", out_dir.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let mut expected: Vec<String> = vec!["ctmesh.1".into()];
    expected.extend(subcommands().iter().map(|s| format!("ctmesh-{s}.1")));
    let mut names: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut sorted = expected.clone();
    sorted.sort();
    assert_eq!(names, sorted, "only the pages, no temporary left");
    assert_eq!(out.lines().count(), expected.len(), "{out}");
    for name in &expected {
        let written = std::fs::read_to_string(out_dir.join(name)).unwrap();
        let sub = name
            .strip_suffix(".1")
            .unwrap()
            .strip_prefix("ctmesh-")
            .map(|s| vec!["man", s])
            .unwrap_or_else(|| vec!["man"]);
        let (code, printed, _) = ctmesh(&sub);
        assert_eq!(code, 0);
        assert_eq!(written, printed, "{name} as written and as printed");
    }
}

#[test]
fn man_of_an_unknown_subcommand_is_one_clear_line() {
    let (code, out, err) = ctmesh(&["man", "nosuch"]);
    assert_ne!(code, 0);
    assert!(out.is_empty(), "{out}");
    let line = one_line(&err);
    assert!(
        line.contains("'nosuch'") && line.contains("extract"),
        "{line}"
    );
}
