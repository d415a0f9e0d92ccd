//! `gsr`: GSR demonstration weights from the command line.
//!
//! Thin binary over the gsr-cli library: [`gsr_cli::args`] defines the
//! flags, [`gsr_cli::commands`] runs each subcommand.

use std::process::ExitCode;

fn main() -> ExitCode {
    gsr_cli::app::main(
        |cli: &gsr_cli::args::Cli| cli.verbose,
        |cli| gsr_cli::commands::run(cli.command),
    )
}
