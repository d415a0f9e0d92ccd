//! The HTML report of a weighting run (`gsr weight --report-dir`, `gsr
//! report`) and the page directories of `gsr sweep`: figures, the
//! episodes' groups, and pictures from one of the dataset's cameras.

use std::path::Path;

use gsr_core::{GsrOutput, GsrParams};
use gsr_data::DatasetSource;
use gsr_data::open::{Loaded, Opened};
use gsr_report::{Figure, FrameImage, FrameImages, GsrPageInput, gsr_page};

use crate::error::{PipelineError, invalid};

/// The skill-level filter keys of robomimic's multi-human datasets, used to
/// group episodes when they carry no operator attribute.
const SKILL_KEYS: [&str; 3] = ["better", "okay", "worse"];

/// A group per loaded episode: its operator when every episode names one,
/// else its robomimic skill filter key (`better` / `okay` / `worse`, others
/// `other`) when the file has those keys; `None` when neither exists.
pub fn episode_groups(data: &Loaded) -> Result<Option<Vec<String>>, PipelineError> {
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
        .collect::<Result<_, PipelineError>>()?;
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
pub fn write_page_dir(
    dir: &Path,
    figures: &[Figure],
    files: &[(&str, &[u8])],
) -> Result<(), PipelineError> {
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
pub fn report_camera(data: &Loaded, wanted: Option<&str>) -> Result<Option<String>, PipelineError> {
    if wanted == Some("none") {
        return Ok(None);
    }
    let Some(source) = data.opened.source() else {
        if let Some(key) = wanted {
            return invalid(format!(
                "--report-camera {key}: an .npz holds no camera frames"
            ));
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
            return invalid(format!(
                "--report-camera {key}: not an image key of {} (image keys: {})",
                source.path().display(),
                if images.is_empty() {
                    "none".to_string()
                } else {
                    images.join(", ")
                }
            ));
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
/// ([`report_camera`]) if any; returns how many figures it holds.
pub fn write_report_dir(
    dir: &Path,
    dataset: &Path,
    data: &Loaded,
    params: &GsrParams,
    out: &GsrOutput,
    camera: Option<&str>,
) -> Result<usize, PipelineError> {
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
    Ok(page.figures.len())
}
