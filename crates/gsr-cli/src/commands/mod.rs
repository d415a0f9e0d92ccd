//! One module per subcommand.

mod bench;
mod demo;
mod embed;
mod eval;
mod generate;
mod plot;
mod rank;
mod report;
mod study;
mod sweep;
mod train;
mod weight;

use anyhow::{Context, Result};

use crate::args::{BenchCommand, Command};

/// Runs a parsed command.
pub fn run(command: Command) -> Result<()> {
    // Only the commands that run burn read its device setting.
    if matches!(
        command,
        Command::Train(_)
            | Command::Eval(_)
            | Command::Demo(_)
            | Command::Study(_)
            | Command::Embed(_)
            | Command::Bench(BenchCommand::Train(_) | BenchCommand::Embed(_))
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
        Command::Embed(args) => embed::run(&args),
        Command::Bench(BenchCommand::Weights(args)) => bench::weights(&args),
        Command::Bench(BenchCommand::Sim(args)) => bench::sim(&args),
        Command::Bench(BenchCommand::Train(args)) => bench::train(&args),
        Command::Bench(BenchCommand::Embed(args)) => bench::embed(&args),
    }
}

/// Opens the dataset the flags name (see [`gsr_data::open::load`]), with
/// embeddings of its camera frames as features under `--encoder`
/// ([`gsr_pipeline::embed::load_embedded`]).
///
/// `vertex_stride` is the GSR stride the features are for: a pretrained
/// encoder then embeds the vertex frames only
/// ([`gsr_pipeline::embed::EmbedJob::vertex_stride`]).
pub(crate) fn load(
    args: &crate::args::DatasetArgs,
    vertex_stride: Option<usize>,
) -> Result<gsr_data::open::Loaded> {
    use gsr_pipeline::embed::{EmbedJob, load_embedded};
    let Some(encoder) = args.frames.encoder_spec()? else {
        if args.cache.given() {
            anyhow::bail!("--embed-cache and --no-embed-cache are for --encoder");
        }
        return Ok(gsr_data::open::load(&args.options())?);
    };
    let job = EmbedJob {
        format: args.format.map(Into::into),
        filter_key: args.filter_key.clone(),
        image_keys: args.frames.image_keys.clone(),
        obs_keys: args.obs_keys.clone().unwrap_or_default(),
        vertex_stride,
        ..EmbedJob::new(&args.dataset, encoder)
    };
    gsr_learn::device::check_device_env()?;
    Ok(load_embedded(
        &job,
        args.cache.cache().as_ref(),
        &gsr_pipeline::Bars::new(),
    )?)
}

/// A rayon pool of `threads` workers (all cores when `None`).
pub(crate) fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start worker threads")
}

/// Writes a report as JSON, atomically.
pub(crate) fn write_report(path: &std::path::Path, report: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(report).context("serialising the report")?;
    gsr_atomic::write_bytes(path, json.as_bytes())?;
    Ok(())
}
