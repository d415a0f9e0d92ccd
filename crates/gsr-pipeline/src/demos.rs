//! Training demonstrations read from a dataset through the one feature
//! builder ([`gsr_data::open::load`]): the observation keys the policy sees,
//! concatenated in the order of their [`ObsLayout`], exactly as they will be
//! assembled when the policy acts.

use gsr_data::dataset::FrameIds;
use gsr_data::open::{LoadOptions, Loaded, load};
use gsr_data::{FeatureArray, FeatureNorm};
use gsr_env::ObsLayout;
use gsr_learn::DemoSet;

use crate::builtin::task_of;
use crate::embed::{EmbedJob, load_embedded};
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
}

/// Opens `data` with the feature options `features` (for GSR and IQL): its
/// low-dim keys, or with an encoder the embeddings of its camera frames
/// (read back from the embedding cache where they were made before).
///
/// `vertex_stride` is the GSR stride the features are for, if they feed GSR
/// weights only: a pretrained encoder then embeds the vertex frames alone
/// ([`EmbedJob::vertex_stride`]).
pub fn load_features(
    data: &DataSpec,
    features: &FeatureSpec,
    vertex_stride: Option<usize>,
    observer: &dyn Observer,
) -> Result<Loaded, PipelineError> {
    if let Some(encoder) = &features.encoder {
        let job = EmbedJob {
            format: data.format,
            filter_key: data.filter_key.clone(),
            image_keys: features.image_keys.clone(),
            obs_keys: features.obs_keys.clone().unwrap_or_default(),
            vertex_stride,
            ..EmbedJob::new(&data.path, encoder.clone())
        };
        let cache = EmbedCache::default_dir().map(EmbedCache::at);
        return load_embedded(&job, cache.as_ref(), observer);
    }
    Ok(load(&LoadOptions {
        dataset: data.path.clone(),
        format: data.format,
        obs_keys: features.obs_keys.clone(),
        feature_norm: features.norm,
        keep_quat_sign: features.keep_quat_sign,
        filter_key: data.filter_key.clone(),
    })?)
}

/// Reads the demos of `data`: raw observation values (the policy fits its
/// own normaliser) and actions.
pub fn read_demos(data: &DataSpec) -> Result<TrainData, PipelineError> {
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
    let mut demos = DemoSet::default();
    let mut success = Vec::with_capacity(loaded.episode_ids.len());
    for (i, &e) in loaded.episode_ids.iter().enumerate() {
        let actions = source.read_actions(e)?;
        let frames = loaded.episodes.frame_range(i);
        if actions.nrows() != frames.len() {
            return invalid(format!(
                "{}: episode {} has {} actions for {} frames",
                data.path.display(),
                source.episodes()[e].name,
                actions.nrows(),
                frames.len()
            ));
        }
        let obs = frames
            .map(|f| x.row(f).iter().map(|&v| v as f32).collect())
            .collect();
        let act = actions
            .rows()
            .into_iter()
            .map(|a| a.iter().map(|&v| v as f32).collect())
            .collect();
        demos.episodes.push((obs, act));
        success.push(loaded.episodes.success(i));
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
        demos,
        ids: loaded.frame_ids,
    })
}
