//! Flags of `gsr rank`, and the [`WeighJob`] they make.

use std::path::PathBuf;

use clap::Args;
use gsr_pipeline::WeighJob;
use gsr_pipeline::weigh::{KeepSpec, Outputs, SearchSpec};

use super::{DatasetArgs, GsrArgs, WorkerArgs};

/// Flags of `gsr rank`.
#[derive(Debug, Args)]
pub struct RankArgs {
    /// Dataset and features.
    #[command(flatten)]
    pub data: DatasetArgs,
    /// The ranking to write: `.csv` or `.parquet`, one row per demo, best first.
    #[arg(long)]
    pub out: PathBuf,
    /// Write the demos to keep: into the robomimic file as filter key mask/NAME
    /// (the file is rewritten through a copy; an existing key is refused), or for
    /// other formats as NAME.json (episode indices) beside --out.
    #[arg(long, value_name = "NAME")]
    pub write_mask: Option<String>,
    /// Share of the ranked demos the mask keeps, best first (0 < share <= 1).
    #[arg(long, default_value_t = KeepSpec::DEFAULT_SHARE, requires = "write_mask")]
    pub keep: f64,
    /// Read the `features` of an .npz feature file in row blocks, keeping only the
    /// vertex rows in memory, as `gsr weight --out-of-core` [default: off].
    #[arg(long)]
    pub out_of_core: bool,
    /// Print the job (TOML) that these flags make and exit without ranking; `gsr
    /// weight --config` runs it.
    #[arg(long)]
    pub print_config: bool,
    /// Worker threads and the memory budget.
    #[command(flatten)]
    pub workers: WorkerArgs,
    /// GSR parameters.
    #[command(flatten)]
    pub gsr: GsrArgs,
}

impl RankArgs {
    /// The job of `gsr rank`: a weighting run that writes the ranking and,
    /// with --write-mask, the demos worth keeping.
    pub fn job(&self) -> anyhow::Result<WeighJob> {
        let (data, features) = self.data.read.specs(&self.data.dataset)?;
        Ok(WeighJob {
            features,
            params: self.gsr.params(),
            search: SearchSpec {
                out_of_core: self.out_of_core,
                ..SearchSpec::default()
            },
            outputs: Outputs {
                ranking: Some(self.out.clone()),
                keep: self.write_mask.as_ref().map(|name| KeepSpec {
                    name: name.clone(),
                    share: self.keep,
                }),
                ..Outputs::default()
            },
            ..WeighJob::new(data)
        })
    }
}
