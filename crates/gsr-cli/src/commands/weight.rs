//! `gsr weight DATASET --out OUT`.

use anyhow::{Context, Result};
use gsr_core::{Episodes, compute_weights};
use gsr_data::npz::read_npz;
use gsr_data::weights::{self, WeightsFormat};

use super::{thread_pool, write_report};
use crate::args::WeightArgs;
use crate::progress::CliProgress;

/// Reads the dataset, computes the weights, writes them (and the report).
pub fn run(args: &WeightArgs) -> Result<()> {
    let format = WeightsFormat::from_path(&args.out)?;
    let params = args.gsr.params();
    params.validate()?;
    let pool = thread_pool(args.threads)?;
    let data = read_npz(&args.dataset)?;
    let in_file = || format!("{}", args.dataset.display());
    let episodes = Episodes::new(
        &data.episode_ends,
        data.features.frames(),
        data.success.as_deref(),
    )
    .with_context(in_file)?;
    let progress = CliProgress::new();
    let mut out = pool
        .install(|| compute_weights(data.features.view(), &episodes, &params, &progress))
        .with_context(in_file)?;
    out.normalize(args.normalize.into());
    let w = out.frame_weights_f32();
    match format {
        WeightsFormat::Npy => weights::write_npy(&args.out, &w)?,
        WeightsFormat::Parquet => {
            let metadata = vec![
                (
                    weights::PARAMS_KEY.to_string(),
                    serde_json::to_string(&params)?,
                ),
                (
                    weights::REPORT_KEY.to_string(),
                    serde_json::to_string(&out.report)?,
                ),
            ];
            weights::write_parquet(&args.out, &w, &episodes.episode_of_frames(), metadata)?
        }
    }
    if let Some(path) = &args.report {
        write_report(path, &out.report)?;
    }
    println!("{}", out.report.summary_text());
    println!("wrote {}", args.out.display());
    Ok(())
}
