//! `gsr weight DATASET --out OUT`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use gsr_core::NeighbourSearch;
use gsr_data::copy::{lerobot_copy, robomimic_copy};
use gsr_data::npz::saved_search::{read_saved_search, write_saved_search};
use gsr_data::weights::{self, WeightsFormat};

use gsr_data::open::Opened;

use super::WeightInput;
use super::ray;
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
    // The search read by --update-search is an input too, which only
    // --save-search may replace (a search updated in place).
    let every_output: Vec<&Path> = outputs
        .iter()
        .copied()
        .chain(args.save_search.as_deref())
        .collect();
    let mut inputs = args.data.input_files()?;
    gsr_atomic::refuse_clashes(&inputs, &every_output)?;
    inputs.extend(args.update_search.clone());
    gsr_atomic::refuse_clashes(&inputs, &outputs)?;
    let mut params = args.run.gsr.params();
    params.validate()?;
    if args.ray.ray.is_some() && params.knn == gsr_core::KnnMethod::Approx {
        bail!("--ray runs the exact neighbour search; it does not take --knn approx");
    }
    let keeps_search =
        args.save_search.is_some() || args.update_search.is_some() || args.ray.ray.is_some();
    if keeps_search {
        params.knn = params.knn.for_saved_search()?;
    }
    let saved = args
        .update_search
        .as_deref()
        .map(read_saved_search)
        .transpose()?;
    let pool = thread_pool(args.run.threads)?;
    let t = std::time::Instant::now();
    let progress = Bars::new();
    let scaling = saved.as_ref().and_then(|f| f.scaling.as_ref());
    let input =
        pool.install(|| WeightInput::open(&args.data, args.out_of_core, params.stride, scaling))?;
    let data = input.loaded();
    let camera = match (&args.report_dir, data) {
        (Some(_), Some(data)) => report_camera(data, args.pictures.report_camera.as_deref())?,
        _ => None,
    };
    if args.write_copy.is_some()
        && !matches!(
            data.map(|d| &d.opened),
            Some(Opened::Robomimic(_) | Opened::Lerobot(_))
        )
    {
        bail!(
            "--write-copy writes robomimic and LeRobot datasets; for this input use the sidecar (--out)"
        );
    }
    say!(
        "{} (read in {:.3}s)",
        input.description(),
        t.elapsed().as_secs_f64()
    );
    let from_cluster = match (&args.ray.ray, data) {
        (Some(address), Some(data)) => Some(ray::search_on_cluster(
            &args.ray, address, data, &params, &args.out,
        )?),
        _ => None,
    };
    let (mut out, search) = pool
        .install(|| {
            let (features, episodes) = (input.features(), input.episodes());
            let continued = saved.as_ref().map(|f| &f.search).or(from_cluster.as_ref());
            NeighbourSearch::weigh(
                features,
                episodes,
                &params,
                continued,
                args.save_search.is_some(),
                None,
                &progress,
            )
        })
        .with_context(|| match &args.update_search {
            Some(state) => format!(
                "{} updated from {}",
                args.data.dataset.display(),
                state.display()
            ),
            None => args.data.dataset.display().to_string(),
        })?;
    out.normalize(args.run.normalize.into());
    let w = out.frame_weights_f32();
    // Every output is staged and appears only when all are written.
    let mut staging = gsr_atomic::Staging::new();
    let out_path = staging.path_for(&args.out);
    match format {
        WeightsFormat::Npy => weights::write_npy(&out_path, &w)?,
        WeightsFormat::Parquet => {
            let meta = weights::SidecarMeta {
                params: Some(params.clone()),
                report: Some(serde_json::to_value(&out.report)?),
                features: Some(input.description().to_string()),
            };
            weights::write_parquet(&out_path, &w, &input.frame_ids(), &meta)?
        }
    }
    if let (Some(dest), Some(data)) = (&args.write_copy, data) {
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
    if let (Some(path), Some(search)) = (&args.save_search, &search) {
        write_saved_search(&staging.path_for(path), search, input.scaling())?;
    }
    if let (Some(dir), Some(data)) = (&args.report_dir, data) {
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
    if let Some(path) = &args.save_search {
        say!(
            "saved the neighbour search of {} vertices: {}",
            out.report.vertices,
            path.display()
        );
    }
    crate::output::run_summary(&out.report);
    if args.out_of_core {
        let peak = progress.peak_mib();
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
