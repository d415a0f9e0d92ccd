//! Flags of `gsr sweep`, and the [`WeighJob`] and [`Grid`] they make.

use std::path::PathBuf;

use clap::Args;
use gsr_core::{Alpha, Beta2, DEFAULT_ALPHA, GsrParams};
use gsr_pipeline::WeighJob;
use gsr_pipeline::weigh::{Grid, SearchSpec};

use super::{DatasetArgs, SearchArgs, WorkerArgs};

/// Flags of `gsr sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Dataset and features.
    #[command(flatten)]
    pub data: DatasetArgs,
    /// Directory to create: `sweep.md`, `sweep.json`, `sweep.html` and `weight_cdf.png`.
    #[arg(long)]
    pub out: PathBuf,
    /// alpha values to try, comma-separated; `auto` adds the alpha GSR chooses from the
    /// graph (as `gsr weight --alpha auto`), listed as `auto (chosen)`.
    #[arg(long, value_delimiter = ',', default_values_t = [Alpha::Value(DEFAULT_ALPHA)])]
    pub alpha: Vec<Alpha>,
    /// beta1 values to try, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0, 4.0, 8.0])]
    pub beta1: Vec<f64>,
    /// beta2 values to try, comma-separated; `auto` adds the beta2 GSR chooses for a 40%
    /// effective share (as `gsr weight --beta2 auto`), listed as `auto (chosen)`.
    #[arg(long, value_delimiter = ',', default_values_t = [GsrParams::default().beta2])]
    pub beta2: Vec<Beta2>,
    /// Read the `features` of an .npz feature file in row blocks, keeping only the
    /// vertex rows in memory, as `gsr weight --out-of-core` [default: off].
    #[arg(long)]
    pub out_of_core: bool,
    /// Worker threads and the memory budget.
    #[command(flatten)]
    pub workers: WorkerArgs,
    /// Neighbour-search settings, shared by every setting of the sweep.
    #[command(flatten)]
    pub search: SearchArgs,
}

impl SweepArgs {
    /// The job whose data, features and search parameters the sweep weighs
    /// with, and its grid of alpha, beta1 and beta2.
    pub fn job(&self) -> anyhow::Result<(WeighJob, Grid)> {
        let (data, features) = self.data.read.specs(&self.data.dataset)?;
        let grid = Grid {
            alpha: self.alpha.clone(),
            beta1: self.beta1.clone(),
            beta2: self.beta2.clone(),
        };
        // The grid sets alpha and the betas of every setting; the job holds
        // the rest (the search's parameters among them).
        let defaults = GsrParams::default();
        let params = self
            .search
            .params(defaults.alpha, defaults.beta1, defaults.beta2);
        let job = WeighJob {
            features,
            params,
            search: SearchSpec {
                out_of_core: self.out_of_core,
                ..SearchSpec::default()
            },
            ..WeighJob::new(data)
        };
        Ok((job, grid))
    }
}
