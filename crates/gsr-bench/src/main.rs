//! `gsr-bench`: gsr's developer benchmarks, apart from the product binary
//! (`gsr bench ...` runs this one). Each prints its numbers, and with
//! `--report` writes them as a results file with the run's provenance.

mod args;
mod embed;
mod sim;
mod train;
mod weights;

use std::process::ExitCode;

use args::{BenchCommand, Cli};

fn main() -> ExitCode {
    gsr_cli::app::main(|cli: &Cli| cli.verbose, |cli| run(cli.command))
}

/// Runs a parsed benchmark.
fn run(command: BenchCommand) -> anyhow::Result<()> {
    // Only the benchmarks that run burn read its device setting.
    if matches!(command, BenchCommand::Train(_) | BenchCommand::Embed(_)) {
        gsr_learn::device::check_device_env()?;
    }
    match command {
        BenchCommand::Weights(args) => weights::run(&args),
        BenchCommand::Sim(args) => sim::run(&args),
        BenchCommand::Train(args) => train::run(&args),
        BenchCommand::Embed(args) => embed::run(&args),
    }
}
