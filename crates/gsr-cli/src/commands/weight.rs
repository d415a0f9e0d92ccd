//! `gsr weight DATASET --out OUT` (or `--config job.toml`): the job from the
//! flags or a job file, run by the pipeline ([`gsr_pipeline::WeighJob`]).

use anyhow::Result;
use gsr_pipeline::{Bars, WeighJob, Weighed};

use super::workers;
use crate::args::WeightArgs;
use crate::output::{say, say_raw};

/// Runs `gsr weight`.
pub fn run(args: &WeightArgs) -> Result<()> {
    let job = args.job()?;
    job.validate()?;
    if args.print_config {
        say_raw!("{}", job.to_toml()?);
        return Ok(());
    }
    let cache = args.read.cache_for(job.features.encoder.is_some())?;
    run_job(&job, cache.as_ref(), &args.run.workers)
}

/// Runs a weighting job on `pool`'s workers and budget and says what it wrote: the
/// copy, the saved search, the run's summary and warnings, the report page,
/// the peak memory of a run out of core, and the weights.
pub(crate) fn run_job(
    job: &WeighJob,
    cache: Option<&gsr_pipeline::embed_cache::EmbedCache>,
    pool: &crate::args::WorkerArgs,
) -> Result<()> {
    let bars = Bars::new();
    let weighed: Weighed = workers(pool)?.install(|| job.run(cache, &bars))?;
    let out = &job.outputs;
    if let Some(dest) = &out.copy {
        say!("wrote a copy with weights: {}", dest.display());
    }
    if let Some(path) = &job.search.save {
        say!(
            "saved the neighbour search of {} vertices: {}",
            weighed.output.report.vertices,
            path.display()
        );
    }
    crate::output::run_summary(&weighed.output.report);
    if let (Some(dir), Some(figures)) = (&out.report_dir, weighed.figures) {
        say!(
            "wrote {} ({figures} figures)",
            dir.join("report.html").display()
        );
    }
    if job.search.out_of_core
        && let Some(mib) = bars.peak_mib()
    {
        say!("peak resident memory: {mib:.0} MiB");
    }
    if let Some(path) = &out.weights {
        say!("wrote {} (total {:.3}s)", path.display(), weighed.seconds);
    }
    Ok(())
}
