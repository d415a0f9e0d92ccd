//! `gsr weight DATASET --out OUT`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use gsr_core::compute_weights;
use gsr_data::copy::{lerobot_copy, robomimic_copy};
use gsr_data::weights::{self, WeightsFormat};

use gsr_core::FrameBlocks;
use gsr_data::dataset::FrameIds;
use gsr_data::open::Opened;

use super::load;
use super::report::{report_camera, write_report_dir};
use super::{thread_pool, write_report};
use crate::args::WeightArgs;
use gsr_pipeline::Bars;

use crate::output::say;

/// Reads the dataset, computes the weights, writes them (and the report, and
/// the dataset copy when asked).
pub fn run(args: &WeightArgs) -> Result<()> {
    let format = WeightsFormat::from_path(&args.out)?;
    if let Some(dir) = args.report_dir.as_ref().filter(|d| d.exists()) {
        bail!("{}: already exists; choose a new directory", dir.display());
    }
    let outputs: Vec<&Path> = [
        Some(&args.out),
        args.report.as_ref(),
        args.report_dir.as_ref(),
        args.write_copy.as_ref(),
    ]
    .into_iter()
    .flatten()
    .map(PathBuf::as_path)
    .collect();
    gsr_atomic::refuse_clashes(&[&args.data.dataset], &outputs)?;
    let params = args.run.gsr.params();
    params.validate()?;
    let pool = thread_pool(args.run.threads)?;
    let t = std::time::Instant::now();
    let progress = Bars::new();
    let (data, camera, mut out, frame_ids, description) = if args.out_of_core {
        let (out, frame_ids, description) = out_of_core(args, &params, &pool, &progress)?;
        (None, None, out, frame_ids, description)
    } else {
        let data = pool.install(|| load(&args.data, Some(params.stride)))?;
        let camera = match &args.report_dir {
            Some(_) => report_camera(&data, args.pictures.report_camera.as_deref())?,
            None => None,
        };
        if args.write_copy.is_some()
            && !matches!(data.opened, Opened::Robomimic(_) | Opened::Lerobot(_))
        {
            bail!(
                "--write-copy writes robomimic and LeRobot datasets; for this input use the sidecar (--out)"
            );
        }
        say!(
            "{} (read in {:.3}s)",
            data.description,
            t.elapsed().as_secs_f64()
        );
        let out = pool
            .install(|| compute_weights(data.features.view(), &data.episodes, &params, &progress))
            .with_context(|| args.data.dataset.display().to_string())?;
        let (frame_ids, description) = (data.frame_ids.clone(), data.description.clone());
        (Some(data), camera, out, frame_ids, description)
    };
    out.normalize(args.run.normalize.into());
    let w = out.frame_weights_f32();
    // Every output is staged and appears only when all are written.
    let mut staging = gsr_atomic::Staging::new();
    let out_path = staging.path_for(&args.out);
    match format {
        WeightsFormat::Npy => weights::write_npy(&out_path, &w)?,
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
                (weights::FEATURES_KEY.to_string(), description),
            ];
            weights::write_parquet(&out_path, &w, &frame_ids, metadata)?
        }
    }
    if let (Some(dest), Some(data)) = (&args.write_copy, &data) {
        let staged = staging.path_for(dest);
        match &data.opened {
            Opened::Robomimic(r) => robomimic_copy(r, &data.episode_ids, &w, &staged)?,
            Opened::Lerobot(l) => lerobot_copy(l, &data.frame_ids, &w, &staged)?,
            _ => bail!("--write-copy writes robomimic and LeRobot datasets"),
        }
    }
    if let Some(path) = &args.report {
        write_report(&staging.path_for(path), &out.report)?;
    }
    if let (Some(dir), Some(data)) = (&args.report_dir, &data) {
        write_report_dir(
            &staging.path_for(dir),
            &args.data.dataset,
            data,
            &params,
            &out,
            camera.as_deref(),
        )?;
    }
    staging.commit()?;
    if let Some(dest) = &args.write_copy {
        say!("wrote a copy with weights: {}", dest.display());
    }
    say!("{}", out.report.summary_text());
    if args.out_of_core {
        let peak = progress
            .stage_peaks()
            .iter()
            .filter_map(|p| p.1)
            .reduce(f64::max);
        if let Some(mib) = peak {
            say!("peak resident memory: {mib:.0} MiB");
        }
    }
    say!(
        "wrote {} (total {:.3}s)",
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `--out-of-core`: the weights of a feature `.npz` whose `features` are
/// streamed in row blocks, with the frame identities and the description
/// of the features.
fn out_of_core(
    args: &WeightArgs,
    params: &gsr_core::GsrParams,
    pool: &rayon::ThreadPool,
    progress: &Bars,
) -> Result<(gsr_core::GsrOutput, FrameIds, String)> {
    let d = &args.data;
    let path = &d.dataset;
    let format = match d.format {
        Some(f) => f.into(),
        None => gsr_data::Format::detect(path)?,
    };
    if format != gsr_data::Format::Npz
        || d.obs_keys.is_some()
        || d.feature_norm.is_some()
        || d.filter_key.is_some()
        || d.frames.encoder_spec()?.is_some()
    {
        bail!(
            "{}: --out-of-core reads the `features` of an .npz feature file (as `gsr embed` \
             or np.savez write them), with no --obs-keys, --feature-norm, --filter-key or --encoder",
            path.display()
        );
    }
    let npz = gsr_data::npz::read_npz_blocks(path)?;
    let episodes = gsr_core::Episodes::new(
        &npz.episode_ends,
        gsr_core::FrameBlocks::frames(&npz.features),
        npz.success.as_deref(),
    )
    .with_context(|| path.display().to_string())?;
    let description = format!(
        "features: the npz array `features` ({} frames x {} columns, {}), as given, read out of core",
        npz.features.frames(),
        npz.features.dim(),
        npz.features.dtype()
    );
    say!("{description}");
    let out = pool
        .install(|| compute_weights(&npz.features, &episodes, params, progress))
        .with_context(|| path.display().to_string())?;
    let frame_ids = FrameIds::numbered(&npz.episode_ends, npz.episode_index.as_deref());
    Ok((out, frame_ids, description))
}
