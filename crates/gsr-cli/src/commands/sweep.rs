//! `gsr sweep`: GSR weights for a grid of alpha, beta1 and beta2 from one
//! neighbour search, as a table and overlaid weight distributions
//! ([`gsr_pipeline::WeighJob::sweep`]).

use anyhow::Result;
use gsr_pipeline::Bars;

use super::workers;
use crate::args::SweepArgs;
use crate::output::say;

/// Runs `gsr sweep`.
pub fn run(args: &SweepArgs) -> Result<()> {
    let (job, grid) = args.job()?;
    let cache = args.data.read.cache_for(job.features.encoder.is_some())?;
    let swept = workers(&args.workers)?
        .install(|| job.sweep(&grid, &args.out, cache.as_ref(), &Bars::new()))?;
    say!("{}", swept.markdown);
    say!("wrote {}", args.out.display());
    Ok(())
}
