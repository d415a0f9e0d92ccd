//! `gsr`: GSR demonstration weights from the command line.
//!
//! Thin binary: [`args`] defines the flags, [`commands`] runs each subcommand.

mod args;
mod commands;
mod output;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches};

fn main() -> ExitCode {
    let build = gsr_env::provenance::Build::from_compile_time(
        env!("CARGO_PKG_VERSION"),
        option_env!("GSR_GIT_COMMIT"),
        option_env!("GSR_GIT_DIRTY"),
    );
    // `gsr --version` names the commit too (a leaked string: once per run).
    let version: &'static str = Box::leak(build.describe().into_boxed_str());
    gsr_env::provenance::set_build(build);
    let matches = args::Cli::command().version(version).get_matches();
    let cli = match args::Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let filter = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(filter)),
        )
        .with_writer(std::io::stderr)
        .init();
    // Ctrl-C or a kill while outputs are staged removes them before exiting.
    if let Err(e) = gsr_atomic::remove_on_termination() {
        eprintln!("warning: {e}");
    }
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", error_chain(&err));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line (messages from libraries such as
/// HDF5 may hold line breaks; they become spaces).
fn error_chain(err: &anyhow::Error) -> String {
    gsr_core::error::one_line(
        &err.chain()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join(": "),
    )
}
