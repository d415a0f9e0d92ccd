//! One module per subcommand.

mod bench;
mod demo;
mod embed;
mod eval;
mod generate;
mod plot;
mod rank;
mod report;
mod results;
mod study;
mod sweep;
mod train;
mod weight;

use anyhow::{Context, Result};

use crate::args::{Command, ResultsCommand};

/// Runs a parsed `gsr` command.
pub fn run(command: Command) -> Result<()> {
    // Only the commands that run burn read its device setting.
    if matches!(
        command,
        Command::Train(_)
            | Command::Eval(_)
            | Command::Demo(_)
            | Command::Study(_)
            | Command::Embed(_)
    ) {
        gsr_learn::device::check_device_env()?;
    }
    match command {
        Command::Weight(args) => weight::run(&args),
        Command::Gen(args) => generate::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Study(args) => study::run(&args),
        Command::Rank(args) => rank::run(&args),
        Command::PlotResults(args) => plot::run(&args),
        Command::Results(ResultsCommand::Table(args)) => results::table(&args),
        Command::Results(ResultsCommand::Benchmark(args)) => results::benchmark(&args),
        Command::Results(ResultsCommand::Docs(args)) => results::docs(&args),
        Command::Results(ResultsCommand::Merge(args)) => results::merge(&args),
        Command::Embed(args) => embed::run(&args),
        Command::Bench { args } => bench::run(&args),
    }
}

/// The worker pool of a weighting run, with its memory budget set for the
/// process ([`gsr_core::memory::set_budget`]).
pub(crate) fn workers(args: &crate::args::WorkerArgs) -> Result<rayon::ThreadPool> {
    gsr_core::memory::set_budget(args.memory.map(|gb| (gb * 1e9) as u64));
    thread_pool(args.threads)
}

/// A rayon pool of `threads` workers (all cores when `None`; 0 is refused).
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start worker threads")
}

/// Writes a results file (`gsr eval --report`, `gsr bench ... --report`):
/// `value` with the `provenance` of the run beside it (a key of the object,
/// or `{"results": value, "provenance": ...}` for a list), naming the
/// `datasets` it read.
pub fn write_result(
    path: &std::path::Path,
    value: &impl serde::Serialize,
    datasets: Vec<gsr_env::DatasetFingerprint>,
) -> Result<()> {
    let provenance = serde_json::to_value(gsr_env::Provenance::now(
        gsr_env::Provenance::command_line(),
        datasets,
        rayon::current_num_threads(),
    ))?;
    let json = match serde_json::to_value(value).context("serialising the results")? {
        serde_json::Value::Object(mut map) => {
            map.insert("provenance".into(), provenance);
            serde_json::Value::Object(map)
        }
        other => serde_json::json!({"results": other, "provenance": provenance}),
    };
    write_report(path, &json)
}

/// Writes a report as JSON, atomically.
pub(crate) fn write_report(path: &std::path::Path, report: &impl serde::Serialize) -> Result<()> {
    Ok(gsr_pipeline::weigh::write_json(path, report)?)
}
