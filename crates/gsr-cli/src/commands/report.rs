//! `gsr report` (and `gsr weight --report-dir`): the HTML report of a run.

use std::path::Path;

use anyhow::{Context, Result, bail};
use gsr_core::{GsrOutput, GsrParams, compute_weights};
use gsr_data::DatasetSource;
use gsr_report::{Figure, FrameImage, FrameImages, GsrPageInput, gsr_page};

use gsr_data::open::{Loaded, Opened};

use super::load;
use super::thread_pool;
use crate::args::ReportArgs;
use gsr_pipeline::Bars;

use crate::output::say;

/// The skill-level filter keys of robomimic's multi-human datasets, used to
/// group episodes when they carry no operator attribute.
const SKILL_KEYS: [&str; 3] = ["better", "okay", "worse"];

/// A group per loaded episode: its operator when every episode names one,
/// else its robomimic skill filter key (`better` / `okay` / `worse`, others
/// `other`) when the file has those keys; `None` when neither exists.
pub fn episode_groups(data: &Loaded) -> Result<Option<Vec<String>>> {
    let Some(source) = data.opened.source() else {
        return Ok(None);
    };
    let operators: Option<Vec<String>> = data
        .episode_ids
        .iter()
        .map(|&e| source.episodes()[e].operator.clone())
        .collect();
    if operators.is_some() {
        return Ok(operators);
    }
    let Opened::Robomimic(r) = &data.opened else {
        return Ok(None);
    };
    let present: Vec<&str> = SKILL_KEYS
        .into_iter()
        .filter(|k| r.filter_keys().iter().any(|f| f == k))
        .collect();
    if present.is_empty() {
        return Ok(None);
    }
    let members: Vec<(&str, Vec<usize>)> = present
        .iter()
        .map(|&k| Ok((k, r.filter(k)?)))
        .collect::<Result<_>>()?;
    Ok(Some(
        data.episode_ids
            .iter()
            .map(|e| {
                members
                    .iter()
                    .find(|(_, m)| m.contains(e))
                    .map_or("other", |(k, _)| k)
                    .to_string()
            })
            .collect(),
    ))
}

/// Writes `figures` and the named `files` into the new directory `dir`, atomically.
pub fn write_page_dir(dir: &Path, figures: &[Figure], files: &[(&str, &[u8])]) -> Result<()> {
    let figures = figures.iter().map(|f| (f.name.as_str(), f.png.as_slice()));
    let all: Vec<(&str, &[u8])> = figures.chain(files.iter().copied()).collect();
    gsr_atomic::create_dir_atomically(dir, |tmp| {
        all.iter().try_for_each(|(name, bytes)| {
            std::fs::write(tmp.join(name), bytes).map_err(|e| format!("{name}: {e}"))
        })
    })?;
    Ok(())
}

/// The frames of one camera of the dataset a run was computed from, by the
/// run's episode index.
struct DatasetFrames<'a> {
    source: &'a dyn DatasetSource,
    episode_ids: &'a [usize],
    key: String,
}

impl FrameImages for DatasetFrames<'_> {
    fn camera(&self) -> &str {
        &self.key
    }

    fn read(&self, episode: usize, frames: &[usize]) -> Result<Vec<FrameImage>, String> {
        let images = self
            .source
            .read_images(&self.key, self.episode_ids[episode], frames)
            .map_err(|e| e.to_string())?;
        let (_, height, width, channels) = images.dim();
        images
            .outer_iter()
            .map(|frame| {
                let rgb = match channels {
                    3 => frame.iter().copied().collect(),
                    1 => frame.iter().flat_map(|&v| [v; 3]).collect(),
                    c => return Err(format!("{}: {c} channels per pixel", self.key)),
                };
                Ok(FrameImage { width, height, rgb })
            })
            .collect()
    }
}

/// The camera the report shows (`--report-camera`): the one named (`none`
/// for none), else the first image key among the features' keys (the
/// `--encoder` cameras), else the dataset's first image key.
pub(crate) fn report_camera(data: &Loaded, wanted: Option<&str>) -> Result<Option<String>> {
    if wanted == Some("none") {
        return Ok(None);
    }
    let Some(source) = data.opened.source() else {
        if let Some(key) = wanted {
            bail!("--report-camera {key}: an .npz holds no camera frames");
        }
        return Ok(None);
    };
    let images: Vec<&str> = source
        .meta()
        .keys
        .iter()
        .filter(|k| k.is_image())
        .map(|k| k.name.as_str())
        .collect();
    if let Some(key) = wanted {
        if !images.contains(&key) {
            bail!(
                "--report-camera {key}: not an image key of {} (image keys: {})",
                source.path().display(),
                if images.is_empty() {
                    "none".to_string()
                } else {
                    images.join(", ")
                }
            );
        }
        return Ok(Some(key.to_string()));
    }
    let embedded = data
        .keys
        .iter()
        .map(|k| k.0.as_str())
        .find(|k| images.contains(k));
    Ok(embedded.or(images.first().copied()).map(String::from))
}

/// Renders the report of `out` (computed from `data`, read from `dataset`,
/// with `params`) into `dir`, with the frames of image key `camera`
/// ([`report_camera`]) if any.
pub fn write_report_dir(
    dir: &Path,
    dataset: &Path,
    data: &Loaded,
    params: &GsrParams,
    out: &GsrOutput,
    camera: Option<&str>,
) -> Result<()> {
    let names = data.episode_names();
    let groups = episode_groups(data)?;
    let frames = match (camera, data.opened.source()) {
        (Some(key), Some(source)) => Some(DatasetFrames {
            source,
            episode_ids: &data.episode_ids,
            key: key.to_string(),
        }),
        _ => None,
    };
    let page = gsr_page(&GsrPageInput {
        title: dataset.display().to_string(),
        description: data.description.clone(),
        params,
        output: out,
        features: data.features.view(),
        episodes: &data.episodes,
        episode_names: &names,
        groups: groups.as_deref(),
        frames: frames.as_ref().map(|f| f as &dyn FrameImages),
    })?;
    write_page_dir(dir, &page.figures, &[("report.html", page.html.as_bytes())])?;
    say!(
        "wrote {} ({} figures)",
        dir.join("report.html").display(),
        page.figures.len()
    );
    Ok(())
}

/// Runs `gsr report`.
pub fn run(args: &ReportArgs) -> Result<()> {
    if args.out.exists() {
        bail!(
            "{}: already exists; choose a new directory",
            args.out.display()
        );
    }
    gsr_atomic::refuse_clashes(&args.data.input_files()?, &[&args.out])?;
    let params = args.run.gsr.params();
    params.validate()?;
    let pool = thread_pool(args.run.threads)?;
    let data = pool.install(|| load(&args.data, Some(params.stride), None))?;
    let camera = report_camera(&data, args.pictures.report_camera.as_deref())?;
    say!("{}", data.description);
    let mut out = pool
        .install(|| compute_weights(data.features.view(), &data.episodes, &params, &Bars::new()))
        .with_context(|| args.data.dataset.display().to_string())?;
    out.normalize(args.run.normalize.into());
    crate::output::run_summary(&out.report);
    write_report_dir(
        &args.out,
        &args.data.dataset,
        &data,
        &params,
        &out,
        camera.as_deref(),
    )
}
