//! The `ctmesh` binary: parse, run, map errors to exit codes. All the work is in the library.

use std::process::ExitCode;

use clap::Parser;
use ctmesh::cli::{Cli, Command};
use ctmesh::commands;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                    ExitCode::from(2)
                } else {
                    ExitCode::SUCCESS
                };
            }
            // One line: clap's message (which names the flag), without the usage block.
            let text = e.render().to_string();
            let msg: Vec<&str> = text
                .lines()
                .take_while(|l| !l.starts_with("Usage:") && !l.trim_start().starts_with("tip:"))
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            let msg = msg.join(" ");
            eprintln!(
                "ctmesh: {} (see ctmesh --help)",
                msg.trim_start_matches("error: ")
            );
            return ExitCode::from(2);
        }
    };
    let result = match &cli.command {
        Command::Info(a) => commands::info::run(a),
        Command::Phantom(a) => commands::phantom::run(a),
        Command::Extract(a) => commands::extract::run(a),
        Command::Demo(a) => commands::demo::run(a),
        Command::Slice(a) => commands::slice::run(a),
        Command::Render(a) => commands::render::run(a),
        Command::Report(a) => commands::report::run(a),
        Command::Completions(a) => commands::completions::run(a),
        Command::Man(a) => commands::man::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, joined.
            let msg = format!("{e:#}").replace('\n', " ");
            eprintln!("ctmesh: error: {msg}");
            if e.downcast_ref::<commands::Interrupted>().is_some() {
                ExitCode::from(130)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
