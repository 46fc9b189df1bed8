//! Build script: records the git commit the binary is built from, for `ctmesh --version`
//! (`CTMESH_COMMIT`, read by `ctmesh::VERSION`).
//!
//! The commit comes from, in order:
//! 1. `CTMESH_BUILD_COMMIT` in the environment, for packagers building a tree without `.git`;
//! 2. `git rev-parse HEAD`, when this crate's folder is the top of a git work tree (not a
//!    tarball unpacked somewhere inside another repository, whose commit is not ours);
//! 3. the `sha1` cargo writes into `.cargo_vcs_info.json` when it packages a crate
//!    (`cargo package`, crates.io);
//! 4. otherwise `unknown`.
//!
//! Nothing here can fail the build: no git, no `.git`, a repository git refuses to read, all
//! end in `unknown`. Uncommitted changes are not marked: the commit is the one HEAD names.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Hex digits of the commit shown, as `git log --oneline` shows them for a repository this size.
const SHORT: usize = 12;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=CTMESH_BUILD_COMMIT");
    let dir = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));

    let commit = from_env()
        .or_else(|| from_git(&dir))
        .or_else(|| from_cargo_vcs_info(&dir))
        .unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=CTMESH_COMMIT={commit}");
}

/// A commit name worth printing: non-empty, and only letters, digits, `.`, `-`, `_`.
fn clean(s: &str) -> Option<String> {
    let s = s.trim();
    let ok = !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'));
    ok.then(|| s.to_string())
}

fn short(hash: &str) -> Option<String> {
    let hash = hash.trim();
    if hash.len() < SHORT || !hash.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    Some(hash[..SHORT].to_ascii_lowercase())
}

fn from_env() -> Option<String> {
    clean(&std::env::var("CTMESH_BUILD_COMMIT").ok()?)
}

/// `git rev-parse ARGS` in `dir`, its first line, or None for any failure.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8(out.stdout).ok()?;
    Some(text.lines().next()?.trim().to_string())
}

fn from_git(dir: &Path) -> Option<String> {
    let top = git(dir, &["rev-parse", "--show-toplevel"])?;
    let same = match (Path::new(&top).canonicalize(), dir.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if !same {
        return None;
    }
    let commit = short(&git(dir, &["rev-parse", "HEAD"])?)?;
    watch_head(dir);
    Some(commit)
}

/// Reruns this script when HEAD moves: HEAD itself (checkout), the branch's ref (commit) or,
/// while the ref is packed, `packed-refs` and the folder the loose ref would appear in.
/// `--git-path` resolves each in the right folder, also in a linked work tree.
fn watch_head(dir: &Path) {
    let path = |name: &str| {
        git(dir, &["rev-parse", "--git-path", name]).map(|p| {
            let p = PathBuf::from(p);
            if p.is_absolute() { p } else { dir.join(p) }
        })
    };
    let mut watched = Vec::new();
    watched.extend(path("HEAD"));
    watched.extend(path("packed-refs"));
    if let Some(branch) = git(dir, &["symbolic-ref", "-q", "HEAD"])
        && let Some(file) = path(&branch)
    {
        if file.exists() {
            watched.push(file);
        } else if let Some(parent) = file.parent() {
            watched.push(parent.to_path_buf());
        }
    }
    // A path that does not exist would rerun the script on every build.
    for p in watched.into_iter().filter(|p| p.exists()) {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}

/// The commit cargo recorded when it packaged this crate: `{"git": {"sha1": "…"}, …}`.
fn from_cargo_vcs_info(dir: &Path) -> Option<String> {
    let file = dir.join(".cargo_vcs_info.json");
    let text = std::fs::read_to_string(&file).ok()?;
    println!("cargo:rerun-if-changed={}", file.display());
    let after = &text[text.find("\"sha1\"")? + "\"sha1\"".len()..];
    let value = after.trim_start().strip_prefix(':')?.trim_start();
    let value = value.strip_prefix('"')?;
    short(&value[..value.find('"')?])
}
