//! `gsr train`: the job from the flags or a job file, run by the pipeline.

use anyhow::{Context, Result};
use gsr_pipeline::Bars;

use crate::args::TrainArgs;

use crate::output::{say, say_raw};

/// Runs `gsr train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    let job = args.job()?;
    job.validate()?;
    if args.print_config {
        say_raw!("{}", job.to_toml()?);
        return Ok(());
    }
    let out = args.out.as_deref().context("--out is required")?;
    let trained = job.run(Some(out), &Bars::new())?;
    let last = trained.log.loss.last().map_or(f32::NAN, |l| l.1);
    say!(
        "trained {} ({} frames, {} episodes, weights {}) for {} steps in {:.1}s, final loss {last:.4}; wrote {}",
        job.policy.kind(),
        trained.frames,
        trained.episodes,
        job.weights.label(),
        job.train.steps,
        trained.log.seconds,
        out.display()
    );
    Ok(())
}
