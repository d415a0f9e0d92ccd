//! The frame of a gsr binary (`gsr`, and `gsr-bench` through this library):
//! the build stamped on provenance and `--version`, logging on stderr,
//! staged outputs removed on termination, and an error as one line.

use std::process::ExitCode;

use clap::Parser;

/// Parses the command line as `C` and runs it: `--version` names the
/// commit, `verbose` gives the `-v` count of the parsed flags (RUST_LOG
/// overrides it), and an error from `run` is printed with its causes on
/// one line and exits with status 1 (usage errors: clap's status 2).
pub fn main<C: Parser>(
    verbose: impl FnOnce(&C) -> u8,
    run: impl FnOnce(C) -> anyhow::Result<()>,
) -> ExitCode {
    let build = gsr_env::provenance::Build::from_compile_time(
        env!("CARGO_PKG_VERSION"),
        option_env!("GSR_GIT_COMMIT"),
        option_env!("GSR_GIT_DIRTY"),
    );
    // `--version` names the commit too (a leaked string: once per run).
    let version: &'static str = Box::leak(build.describe().into_boxed_str());
    gsr_env::provenance::set_build(build);
    let matches = C::command().version(version).get_matches();
    let cli = match C::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let filter = match verbose(&cli) {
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
    match run(cli) {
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
