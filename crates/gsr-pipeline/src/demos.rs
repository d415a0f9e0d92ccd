//! Training demonstrations read from a dataset through the one feature
//! builder ([`gsr_data::open::load`]): the observation keys the policy sees,
//! concatenated in the order of their [`ObsLayout`], exactly as they will be
//! assembled when the policy acts.

use gsr_data::dataset::FrameIds;
use gsr_data::features::ColumnScaling;
use gsr_data::open::{LoadOptions, Loaded, load};
use gsr_data::{FeatureArray, FeatureNorm};
use std::sync::Arc;

use gsr_data::dataset::DatasetSource;
use gsr_env::{ImageKey, ObsLayout};
use gsr_learn::vision::frozen::FrozenCameras;
use gsr_learn::{CameraFrames, DemoSet};

use crate::builtin::task_of;
use crate::embed::{EmbedJob, EncoderSpec, camera_keys, embed_cached, image_key, load_embedded};
use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, invalid};
use crate::job::{DataSpec, FeatureSpec};
use crate::observer::{Observer, Quiet};

/// Demonstrations ready for training, with the identities of their frames.
pub struct TrainData {
    /// Observations (selected keys, concatenated, raw values) and actions per episode.
    pub demos: DemoSet,
    /// Sidecar identities of every frame, in the same order.
    pub ids: FrameIds,
    /// The observation keys and widths, in concatenation order.
    pub layout: ObsLayout,
    /// The built-in task the demos come from (`gsr gen` files).
    pub task: Option<String>,
    /// Each episode's name in the dataset.
    pub episode_names: Vec<String>,
    /// Each episode's operator, where the dataset records one.
    pub operators: Vec<Option<String>>,
    /// Whether each episode succeeded.
    pub success: Vec<bool>,
    /// What each frame's action was, where the scripted operators recorded
    /// it (`gsr gen` files; [`crate::labels`]).
    pub labels: Option<Vec<gsr_env::StepLabel>>,
    /// The encoders of cameras seen frozen ([`DataSpec::frozen_encoder`]),
    /// whose embeddings end every observation of `demos`.
    pub frozen: Option<FrozenCameras>,
}

/// Opens `data` with the feature options `features` (for GSR and IQL): its
/// low-dim keys, or with an encoder the embeddings of its camera frames
/// (read back from the embedding cache in its default place where they
/// were made before). [`load_features_with`] with the default cache and the
/// dataset's own column statistics.
pub fn load_features(
    data: &DataSpec,
    features: &FeatureSpec,
    vertex_stride: Option<usize>,
    observer: &dyn Observer,
) -> Result<Loaded, PipelineError> {
    let cache = EmbedCache::default_dir().map(EmbedCache::at);
    load_features_with(
        data,
        features,
        vertex_stride,
        cache.as_ref(),
        None,
        observer,
    )
}

/// The one feature builder of the weighting doors (the command line's
/// weighting commands and the weights of training jobs, from the command
/// line or Python): `features` checked ([`FeatureSpec::validate`]), then the
/// dataset's low-dim keys read and normalised, or with an encoder its
/// camera frames embedded, through `cache` when one is given.
///
/// `vertex_stride` is the GSR stride the features are for, if they feed GSR
/// weights only: a pretrained encoder then embeds the vertex frames alone
/// ([`EmbedJob::vertex_stride`]). `scaling`: normalise the low-dim columns
/// with these statistics (an updated saved search's) instead of the
/// dataset's own; a `norm` that differs from theirs is refused, and so are
/// statistics with an encoder, whose embeddings they do not describe.
pub fn load_features_with(
    data: &DataSpec,
    features: &FeatureSpec,
    vertex_stride: Option<usize>,
    cache: Option<&EmbedCache>,
    scaling: Option<&ColumnScaling>,
    observer: &dyn Observer,
) -> Result<Loaded, PipelineError> {
    features.validate()?;
    if let Some(encoder) = &features.encoder {
        if scaling.is_some() {
            return invalid(
                "the saved search was made from normalised dataset keys, not from encoder embeddings",
            );
        }
        let job = EmbedJob {
            format: data.format,
            filter_key: data.filter_key.clone(),
            image_keys: features.image_keys.clone(),
            obs_keys: features.obs_keys.clone().unwrap_or_default(),
            obs_norm: features.norm.unwrap_or_default(),
            vertex_stride,
            ..EmbedJob::new(&data.path, encoder.clone())
        };
        return load_embedded(&job, cache, observer);
    }
    if let (Some(saved), Some(asked)) = (scaling, features.norm)
        && asked != saved.norm
    {
        return invalid(format!(
            "feature norm {asked:?}: the saved search's features were {:?} normalised; \
             an update keeps its normalisation (leave the norm out)",
            saved.norm
        ));
    }
    Ok(load(&LoadOptions {
        dataset: data.path.clone(),
        format: data.format,
        obs_keys: features.obs_keys.clone(),
        feature_norm: features.norm,
        keep_quat_sign: features.keep_quat_sign,
        filter_key: data.filter_key.clone(),
        feature_scaling: scaling.cloned(),
    })?)
}

/// Every frame of camera `key` in `episodes`, uint8 HWC, all of one size.
/// Checks that camera `key`'s frames of episode `episode` (`dim`: frames x
/// H x W x C) have the size of the episodes read before (`first`, set by
/// the first call): a camera whose frames change size between episodes is
/// refused by name, whatever reads it (policies, encoders).
pub(crate) fn same_frame_size(
    source: &dyn DatasetSource,
    key: &str,
    episode: usize,
    dim: (usize, usize, usize, usize),
    first: &mut Option<(usize, usize, usize)>,
) -> Result<(), PipelineError> {
    let (_, h, w, c) = dim;
    match *first {
        None => *first = Some((h, w, c)),
        Some(s) if s != (h, w, c) => {
            return invalid(format!(
                "{}: '{key}' of episode {} has {h}x{w}x{c} frames, the episodes before {}x{}x{}",
                source.path().display(),
                source.episodes()[episode].name,
                s.0,
                s.1,
                s.2
            ));
        }
        Some(_) => {}
    }
    Ok(())
}

fn read_camera(
    source: &dyn DatasetSource,
    key: &str,
    episodes: &[usize],
) -> Result<CameraFrames, PipelineError> {
    let mut pixels = Vec::new();
    let mut shape = None;
    for &e in episodes {
        let info = &source.episodes()[e];
        let frames = source.read_images(key, e, &(0..info.frames).collect::<Vec<_>>())?;
        same_frame_size(source, key, e, frames.dim(), &mut shape)?;
        pixels.extend(frames.iter().copied());
    }
    let (height, width, channels) = shape.unwrap_or_default();
    tracing::info!(
        "read {} frames of {key} ({height}x{width}x{channels})",
        pixels.len() / (height * width * channels).max(1)
    );
    Ok(CameraFrames {
        key: ImageKey {
            name: key.to_string(),
            height,
            width,
            channels,
        },
        pixels: Arc::new(pixels),
    })
}

/// Every frame of `cameras` in `episodes` embedded by `encoder` (a `tcn`
/// encoder is trained on those frames first, as for the weights, and both
/// go through the embedding cache): one row per frame, the cameras'
/// embeddings side by side, and the encoders.
fn embed_frozen(
    loaded: &Loaded,
    source: &dyn DatasetSource,
    data: &DataSpec,
    cameras: &[String],
    encoder: &EncoderSpec,
    observer: &dyn Observer,
) -> Result<(ndarray::Array2<f32>, FrozenCameras), PipelineError> {
    let job = EmbedJob {
        format: data.format,
        filter_key: data.filter_key.clone(),
        image_keys: Some(cameras.to_vec()),
        ..EmbedJob::new(&data.path, encoder.clone())
    };
    tracing::info!(
        "embedding the policy's cameras ({}) once",
        cameras.join(", ")
    );
    let cache = EmbedCache::default_dir().map(EmbedCache::at);
    let (embedded, nets) = embed_cached(
        &loaded.opened,
        &loaded.episode_ids,
        &job,
        cache.as_ref(),
        true,
        observer,
    )?;
    let keys = cameras
        .iter()
        .map(|key| image_key(source, key, &loaded.episode_ids))
        .collect::<Result<Vec<_>, _>>()?;
    let dims: Vec<usize> = embedded.provenance["cameras"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|c| c["dim"].as_u64().unwrap_or(0) as usize)
        .collect();
    let frozen = FrozenCameras::new(&keys, nets, &dims)?;
    Ok((embedded.features, frozen))
}

/// Refuses actions that training could not use, naming the file, the
/// episode, the frame and the value: a width other than the first
/// episode's, or a value that is not finite as float32 (NaN, infinite, or
/// beyond float32's range, which training would turn into infinity).
fn check_actions<'a>(
    path: &std::path::Path,
    episode: &'a str,
    actions: &ndarray::Array2<f64>,
    first_width: &mut Option<(usize, &'a str)>,
) -> Result<(), PipelineError> {
    let (width, first) = *first_width.get_or_insert((actions.ncols(), episode));
    if actions.ncols() != width {
        return invalid(format!(
            "{}: episode {episode} has actions of {} values, episode {first} of {width}",
            path.display(),
            actions.ncols()
        ));
    }
    for (t, row) in actions.rows().into_iter().enumerate() {
        if let Some((j, v)) = row
            .iter()
            .enumerate()
            .find(|(_, v)| !(**v as f32).is_finite())
        {
            return invalid(format!(
                "{}: episode {episode} frame {t}: action value {j} is {v} (actions must be \
                 finite float32 values)",
                path.display()
            ));
        }
    }
    Ok(())
}

/// Reads the demos of `data`: raw observation values (the policy fits its
/// own normaliser) and actions, and the frames of its cameras (or their
/// embeddings, [`DataSpec::frozen_encoder`]).
pub fn read_demos(data: &DataSpec) -> Result<TrainData, PipelineError> {
    read_demos_observed(data, &Quiet)
}

/// [`read_demos`], showing the training of a frozen encoder and the
/// embedding cache's hits and writes to `observer`.
pub fn read_demos_observed(
    data: &DataSpec,
    observer: &dyn Observer,
) -> Result<TrainData, PipelineError> {
    let raw = FeatureSpec {
        obs_keys: data.obs_keys.clone(),
        norm: Some(FeatureNorm::None),
        keep_quat_sign: true,
        ..FeatureSpec::default()
    };
    let loaded = load_features(data, &raw, None, &Quiet)?;
    let Some(source) = loaded.opened.source() else {
        return invalid(format!(
            "{}: training needs observations and actions; an .npz holds features only",
            data.path.display()
        ));
    };
    let FeatureArray::F64(x) = &loaded.features else {
        return invalid("observations are read as float64");
    };
    let cameras = if data.cameras().is_empty() {
        Vec::new()
    } else {
        camera_keys(source, data.image_keys.as_deref())?
    };
    let frozen = match &data.frozen_encoder {
        Some(encoder) => Some(embed_frozen(
            &loaded, source, data, &cameras, encoder, observer,
        )?),
        None => None,
    };
    let mut demos = DemoSet::default();
    let mut success = Vec::with_capacity(loaded.episode_ids.len());
    let mut first_width: Option<(usize, &str)> = None;
    for (i, &e) in loaded.episode_ids.iter().enumerate() {
        let actions = source.read_actions(e)?;
        let frames = loaded.episodes.frame_range(i);
        let name = source.episodes()[e].name.as_str();
        if actions.nrows() != frames.len() {
            return invalid(format!(
                "{}: episode {name} has {} actions for {} frames",
                data.path.display(),
                actions.nrows(),
                frames.len()
            ));
        }
        check_actions(&data.path, name, &actions, &mut first_width)?;
        let obs = frames
            .map(|f| {
                let mut row: Vec<f32> = x.row(f).iter().map(|&v| v as f32).collect();
                if let Some((z, _)) = &frozen {
                    row.extend(z.row(f).iter().copied());
                }
                row
            })
            .collect();
        let act = actions
            .rows()
            .into_iter()
            .map(|a| a.iter().map(|&v| v as f32).collect())
            .collect();
        demos.episodes.push((obs, act));
        success.push(loaded.episodes.success(i));
    }
    if frozen.is_none() {
        demos.cameras = cameras
            .iter()
            .map(|key| read_camera(source, key, &loaded.episode_ids))
            .collect::<Result<_, _>>()?;
    }
    demos.validate()?;
    Ok(TrainData {
        layout: ObsLayout::new(loaded.keys.iter().cloned()),
        task: task_of(&loaded.opened),
        episode_names: loaded.episode_names(),
        operators: loaded
            .episode_ids
            .iter()
            .map(|&e| source.episodes()[e].operator.clone())
            .collect(),
        success,
        labels: crate::labels::frame_labels(&loaded.opened, &loaded.episode_ids)?,
        demos,
        ids: loaded.frame_ids,
        frozen: frozen.map(|(_, encoders)| encoders),
    })
}
