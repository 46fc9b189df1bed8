//! `ctmesh man [SUBCOMMAND]` and `ctmesh man --dir DIR`: man pages in roff, rendered by
//! clap_mangen from the same clap definitions as `--help` ([`crate::cli::Cli`]), so they
//! cannot drift from what the binary accepts.
//!
//! The pages are laid out as git's are: ctmesh(1) has the synopsis, the global options and
//! the list of subcommands, each named ctmesh-NAME(1); each subcommand has that page of its
//! own, with its synopsis and every option. `--dir` writes them all (what the Debian package
//! installs, `scripts/package-deb.sh`).

use std::io;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::CommandFactory;

use crate::cli::{Cli, ManArgs};
use crate::fsutil::AtomicFile;

#[derive(Debug, thiserror::Error)]
pub enum ManError {
    #[error("man: no subcommand '{name}' (expected one of: {expected})")]
    UnknownSubcommand { name: String, expected: String },
    #[error("man --dir {}: {source}", path.display())]
    Write { path: PathBuf, source: io::Error },
}

/// One man page: its file name (`ctmesh-extract.1`) and its roff text.
pub struct Page {
    pub file_name: String,
    pub roff: Vec<u8>,
}

/// The command tree as the pages show it: built (so subcommands carry their `ctmesh NAME`
/// names), without clap's `help` subcommand, which has no page.
fn root() -> clap::Command {
    let mut cmd = Cli::command().disable_help_subcommand(true);
    cmd.build();
    cmd
}

fn render(cmd: clap::Command) -> Page {
    let man = clap_mangen::Man::new(cmd)
        .source(format!("ctmesh {}", crate::VERSION))
        .manual("ctmesh manual");
    let mut roff = Vec::new();
    man.render(&mut roff)
        .expect("rendering into memory does not fail");
    Page {
        file_name: man.get_filename(),
        roff,
    }
}

/// The names of the subcommands that have a page, in `--help`'s order.
pub fn subcommands() -> Vec<String> {
    root()
        .get_subcommands()
        .filter(|s| !s.is_hide_set())
        .map(|s| s.get_name().to_string())
        .collect()
}

/// ctmesh(1) for `None`, ctmesh-NAME(1) for a subcommand's name.
pub fn page(subcommand: Option<&str>) -> Result<Page, ManError> {
    let root = root();
    let Some(name) = subcommand else {
        return Ok(render(root));
    };
    let sub = root
        .get_subcommands()
        .find(|s| s.get_name() == name && !s.is_hide_set())
        .cloned()
        .ok_or_else(|| ManError::UnknownSubcommand {
            name: name.to_string(),
            expected: subcommands().join(", "),
        })?;
    Ok(render(sub))
}

/// Every page: ctmesh(1), then one per subcommand.
pub fn pages() -> Vec<Page> {
    let mut all = vec![render(root())];
    all.extend(
        subcommands()
            .iter()
            .map(|n| page(Some(n)).expect("the subcommands listed have pages")),
    );
    all
}

/// Writes every page into `dir` (each complete or not at all), returning their paths.
pub fn write_all(dir: &Path) -> Result<Vec<PathBuf>, ManError> {
    let err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ManError::Write { path, source }
    };
    std::fs::create_dir_all(dir).map_err(err(dir))?;
    let mut written = Vec::new();
    for p in pages() {
        let path = dir.join(&p.file_name);
        let mut file = AtomicFile::create(&path).map_err(err(&path))?;
        io::Write::write_all(&mut file, &p.roff).map_err(err(&path))?;
        file.commit().map_err(err(&path))?;
        written.push(path);
    }
    Ok(written)
}

pub fn run(args: &ManArgs) -> Result<()> {
    if let Some(dir) = &args.dir {
        for path in write_all(dir)? {
            println!("{}", path.display());
        }
        return Ok(());
    }
    let page = page(args.subcommand.as_deref())?;
    super::write_stdout(&page.roff).context("stdout")
}
