//! `gsr report`: the HTML report of a run, a weighting job that writes its
//! page only ([`crate::args::ReportArgs::job`]).

use anyhow::Result;

use crate::args::ReportArgs;

/// Runs `gsr report`.
pub fn run(args: &ReportArgs) -> Result<()> {
    let job = args.job()?;
    let cache = args.data.read.cache_for(job.features.encoder.is_some())?;
    super::weight::run_job(&job, cache.as_ref(), &args.run.workers)
}
