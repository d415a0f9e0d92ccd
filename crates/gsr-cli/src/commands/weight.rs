//! `gsr weight DATASET --out OUT`.

use anyhow::{Context, Result, bail};
use gsr_core::compute_weights;
use gsr_data::copy::{lerobot_copy, robomimic_copy};
use gsr_data::weights::{self, WeightsFormat};

use gsr_data::open::Opened;

use super::load;
use super::report::write_report_dir;
use super::{thread_pool, write_report};
use crate::args::WeightArgs;
use gsr_pipeline::Bars;

/// Reads the dataset, computes the weights, writes them (and the report, and
/// the dataset copy when asked).
pub fn run(args: &WeightArgs) -> Result<()> {
    let format = WeightsFormat::from_path(&args.out)?;
    if let Some(dir) = args.report_dir.as_ref().filter(|d| d.exists()) {
        bail!("{}: already exists; choose a new directory", dir.display());
    }
    let params = args.run.gsr.params();
    params.validate()?;
    let pool = thread_pool(args.run.threads)?;
    let t = std::time::Instant::now();
    let data = load(&args.data)?;
    let read_s = t.elapsed().as_secs_f64();
    if args.write_copy.is_some()
        && !matches!(data.opened, Opened::Robomimic(_) | Opened::Lerobot(_))
    {
        bail!(
            "--write-copy writes robomimic and LeRobot datasets; for this input use the sidecar (--out)"
        );
    }
    println!("{} (read in {read_s:.3}s)", data.description);
    let progress = Bars::new();
    let mut out = pool
        .install(|| compute_weights(data.features.view(), &data.episodes, &params, &progress))
        .with_context(|| args.data.dataset.display().to_string())?;
    out.normalize(args.run.normalize.into());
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
                (weights::FEATURES_KEY.to_string(), data.description.clone()),
            ];
            weights::write_parquet(&args.out, &w, &data.frame_ids, metadata)?
        }
    }
    if let Some(dest) = &args.write_copy {
        match &data.opened {
            Opened::Robomimic(r) => robomimic_copy(r, &data.episode_ids, &w, dest)?,
            Opened::Lerobot(l) => lerobot_copy(l, &data.frame_ids, &w, dest)?,
            _ => unreachable!("checked above"),
        }
        println!("wrote a copy with weights: {}", dest.display());
    }
    if let Some(path) = &args.report {
        write_report(path, &out.report)?;
    }
    if let Some(dir) = &args.report_dir {
        write_report_dir(dir, &args.data.dataset, &data, &params, &out)?;
    }
    println!("{}", out.report.summary_text());
    println!(
        "wrote {} (total {:.3}s)",
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
