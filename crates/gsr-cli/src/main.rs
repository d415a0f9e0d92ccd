//! `gsr`: GSR demonstration weights from the command line.
//!
//! Thin binary: [`args`] defines the flags, [`commands`] runs each subcommand.

mod args;
mod commands;
mod output;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = args::Cli::parse();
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
