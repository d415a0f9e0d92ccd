//! Features from camera frames: every frame of the chosen cameras through an
//! encoder (a pretrained ResNet from a weights file, or a small encoder
//! trained here on the dataset's own frames), one embedding per camera
//! concatenated (paper §IV-A), optionally the paper's time-contrastive
//! adapter on top and low-dim keys appended. The result is the `.npz` that
//! `gsr weight` reads, with a record of how it was made.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::prelude::*;
use gsr_data::FeatureArray;
use gsr_data::dataset::{DatasetSource, Format, FrameIds};
use gsr_data::features::{FeatureNorm, FeatureOptions, build_features};
use gsr_data::open::{Loaded, Opened};
use gsr_env::ImageKey;
use gsr_learn::vision::contrastive::{
    ContrastiveConfig, Embed, LossPoints, adapter_seeded, train_contrastive,
};
use gsr_learn::vision::conv::{ConvEncoder, ConvEncoderConfig};
use gsr_learn::vision::frozen::{
    FrozenNet, PretrainedKind, load_pretrained, sha256, tcn_frames, tcn_input,
};
use gsr_learn::vision::preprocess::Preprocess;
use gsr_learn::vision::pretrained::rows_of;
use ndarray::{Array2, Array4, Axis};
use serde::{Deserialize, Serialize};

use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, refused};
use crate::observer::Observer;

/// Which encoder turns frames into embeddings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum EncoderSpec {
    /// A small convolutional encoder trained on this dataset's frames with
    /// the time-contrastive objective (needs no weights file).
    Tcn {
        /// Its sizes.
        #[serde(default)]
        net: ConvEncoderConfig,
        /// Its training (default 1000 steps of 32 triplets).
        #[serde(default = "tcn_training")]
        train: ContrastiveConfig,
    },
    /// A torchvision-layout ResNet-18/34/50 (or R3M) from a weights file.
    Resnet {
        /// `.safetensors`, `.pt` or `.pth`.
        weights: PathBuf,
        /// 18, 34 or 50; checked against the file when given.
        #[serde(default)]
        depth: Option<usize>,
        /// Frame preparation (default: torchvision's ImageNet transform).
        #[serde(default = "Preprocess::imagenet")]
        preprocess: Preprocess,
    },
    /// A DINOv2 ViT (S/B/L with 14 px patches, with or without registers)
    /// from a weights file in the official / timm or Hugging Face layout.
    Dinov2 {
        /// `.safetensors`, `.pt` or `.pth`.
        weights: PathBuf,
        /// Frame preparation (default: DINOv2's bicubic `Resize(256)`,
        /// `CenterCrop(224)`, ImageNet mean / std).
        #[serde(default = "Preprocess::dinov2")]
        preprocess: Preprocess,
    },
}

/// The self-trained encoder's default training: shorter and smaller than
/// the adapter's (frames cost more than feature rows).
fn tcn_training() -> ContrastiveConfig {
    ContrastiveConfig {
        steps: 1000,
        batch_size: 32,
        ..ContrastiveConfig::default()
    }
}

impl EncoderSpec {
    /// The self-trained encoder with its defaults.
    pub fn tcn() -> Self {
        EncoderSpec::Tcn {
            net: ConvEncoderConfig::default(),
            train: tcn_training(),
        }
    }

    /// Parses the command line's `--encoder`: `tcn`, `resnet18|resnet34|
    /// resnet50|resnet=PATH` (R3M files load as ResNets) or `dinov2=PATH`.
    pub fn parse(text: &str) -> Result<Self, PipelineError> {
        if text == "tcn" {
            return Ok(Self::tcn());
        }
        let (name, path) = text.split_once('=').ok_or_else(|| {
            refused(format!(
                "encoder '{text}' is not 'tcn', 'resnet18=PATH' (resnet34, resnet50, resnet) or 'dinov2=PATH'"
            ))
        })?;
        if name == "dinov2" {
            return Ok(EncoderSpec::Dinov2 {
                weights: PathBuf::from(path),
                preprocess: Preprocess::dinov2(),
            });
        }
        let depth = match name {
            "resnet" | "r3m" => None,
            "resnet18" | "r3m18" => Some(18),
            "resnet34" | "r3m34" => Some(34),
            "resnet50" | "r3m50" => Some(50),
            other => {
                return Err(refused(format!(
                    "encoder '{other}' is not tcn, resnet18, resnet34, resnet50, resnet or dinov2"
                )));
            }
        };
        Ok(EncoderSpec::Resnet {
            weights: PathBuf::from(path),
            depth,
            preprocess: Preprocess::imagenet(),
        })
    }
}

impl EncoderSpec {
    /// Its short name: `tcn`, `resnet` or `dinov2`.
    pub fn name(&self) -> &'static str {
        match self {
            EncoderSpec::Tcn { .. } => "tcn",
            EncoderSpec::Resnet { .. } => "resnet",
            EncoderSpec::Dinov2 { .. } => "dinov2",
        }
    }

    /// The weights file of a pretrained encoder (none for `tcn`).
    pub fn weights_file(&self) -> Option<&Path> {
        match self {
            EncoderSpec::Tcn { .. } => None,
            EncoderSpec::Resnet { weights, .. } | EncoderSpec::Dinov2 { weights, .. } => {
                Some(weights)
            }
        }
    }
}

/// What to embed and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbedJob {
    /// The dataset (robomimic HDF5, LeRobot directory, zarr replay buffer).
    pub dataset: PathBuf,
    /// Its format (default: detected).
    #[serde(default)]
    pub format: Option<Format>,
    /// Only the demos of robomimic's `mask/<key>`.
    #[serde(default)]
    pub filter_key: Option<String>,
    /// Cameras to embed, concatenated in this order (default: every image key).
    #[serde(default)]
    pub image_keys: Option<Vec<String>>,
    /// Low-dim keys appended after the embeddings (default: none), e.g. the
    /// robot's proprioception beside the cameras' view of the objects.
    #[serde(default)]
    pub obs_keys: Vec<String>,
    /// How the `obs_keys` are normalised before they are appended (default:
    /// z-score). Normalised columns are then multiplied by the embeddings'
    /// mean column standard deviation, so each spreads like an average
    /// embedding column and the graph's distances hear them in proportion
    /// to their count; `none` appends them as stored.
    #[serde(default)]
    pub obs_norm: FeatureNorm,
    /// The encoder.
    pub encoder: EncoderSpec,
    /// The paper's adapter on the concatenated embeddings (MLP [512, 256]
    /// to 128, time-contrastive), when set.
    #[serde(default)]
    pub adapter: Option<ContrastiveConfig>,
    /// Frames per encoder batch.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// When set, a pretrained encoder embeds only the frames that become
    /// GSR vertices at this stride (every n-th frame of an episode and its
    /// last, docs/definition.md §1), and every other frame gets the embedding of
    /// the vertex that owns it: the weights read vertex features only, so
    /// they are the same for n times less encoder work. Ignored with the
    /// adapter (it trains on every frame) and by `tcn` (which embeds every
    /// frame from memory at little cost).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertex_stride: Option<usize>,
}

/// Frames per encoder batch by default. One batch runs per worker thread;
/// at 224 px, batches of 16 ResNet-18 frames were faster than 32 or 64 here
/// (47 s vs 51 s vs 55 s for 389 frames on 2 threads) and need a third of
/// the memory (316 MB peak vs 948 MB).
pub const DEFAULT_BATCH: usize = 16;

fn default_batch() -> usize {
    DEFAULT_BATCH
}

impl EmbedJob {
    /// A job with the defaults for `dataset` and `encoder`.
    pub fn new(dataset: impl Into<PathBuf>, encoder: EncoderSpec) -> Self {
        Self {
            dataset: dataset.into(),
            format: None,
            filter_key: None,
            image_keys: None,
            obs_keys: Vec::new(),
            obs_norm: FeatureNorm::default(),
            encoder,
            adapter: None,
            batch_size: default_batch(),
            vertex_stride: None,
        }
    }

    /// [`EmbedJob::vertex_stride`] where it changes what is embedded: for a
    /// pretrained encoder without the adapter. The cache key and the
    /// provenance record this, so jobs that embed alike share an entry.
    pub fn vertex_stride_in_use(&self) -> Option<usize> {
        self.vertex_stride
            .filter(|_| self.adapter.is_none() && self.encoder.weights_file().is_some())
    }
}

/// Embedded frames, in the layout of an `.npz` feature file.
#[derive(Debug, Clone)]
pub struct Embedded {
    /// `frames x D`: the cameras' embeddings, then the low-dim keys.
    pub features: Array2<f32>,
    /// Cumulative exclusive episode ends.
    pub episode_ends: Vec<i64>,
    /// One flag per episode (true where the dataset records none).
    pub success: Vec<bool>,
    /// The dataset's index of each episode (the sidecar's `episode_index`).
    pub episode_index: Vec<i64>,
    /// How the features were made (encoder, its file and hash,
    /// preparation, cameras, training losses, seconds per stage).
    pub provenance: serde_json::Value,
}

impl Embedded {
    /// Writes the `.npz` that `gsr weight` reads (atomically).
    pub fn write(&self, path: &Path) -> Result<(), PipelineError> {
        let text = serde_json::to_string(&self.provenance).map_err(|e| refused(e.to_string()))?;
        gsr_data::npz::write_npz(
            path,
            &self.features,
            &self.episode_ends,
            &self.success,
            &self.episode_index,
            &text,
        )?;
        Ok(())
    }
}

/// Loads the pretrained encoder of `encoder` (none for `tcn`) with what the
/// provenance records of it: kind, layout, weights file and its SHA-256,
/// frame preparation.
fn open_encoder(
    encoder: &EncoderSpec,
    device: &Device,
) -> Result<Option<(Arc<FrozenNet>, serde_json::Value)>, PipelineError> {
    let (kind, weights, preprocess) = match encoder {
        EncoderSpec::Tcn { .. } => return Ok(None),
        EncoderSpec::Resnet {
            weights,
            depth,
            preprocess,
        } => (
            PretrainedKind::Resnet { depth: *depth },
            weights,
            preprocess,
        ),
        EncoderSpec::Dinov2 {
            weights,
            preprocess,
        } => (PretrainedKind::Dinov2, weights, preprocess),
    };
    let loaded = load_pretrained(&kind, weights, device)?;
    let mut about = loaded.about;
    about["weights"] = serde_json::json!(weights);
    let digest = sha256(weights)?;
    about["sha256"] = digest.clone().into();
    about["preprocess"] = serde_json::json!(preprocess);
    let net = FrozenNet::Pretrained {
        net: loaded.net,
        kind,
        preprocess: preprocess.clone(),
        weights: weights.clone(),
        sha256: digest,
    };
    Ok(Some((Arc::new(net), about)))
}

/// The dataset's index of each chosen episode (the sidecar's `episode_index`).
fn episode_origins(source: &dyn DatasetSource, episodes: &[usize]) -> Vec<i64> {
    episodes.iter().map(|&e| source.frame_origin(e).0).collect()
}

/// The cameras to embed: the ones asked for (each must be an image key) or all.
pub(crate) fn camera_keys(
    source: &dyn DatasetSource,
    asked: Option<&[String]>,
) -> Result<Vec<String>, PipelineError> {
    let images: Vec<&str> = source
        .obs_keys()
        .iter()
        .filter(|k| k.is_image())
        .map(|k| k.name.as_str())
        .collect();
    let keys: Vec<String> = match asked {
        Some(keys) => keys.to_vec(),
        None => images.iter().map(|k| k.to_string()).collect(),
    };
    if keys.is_empty() {
        return Err(refused(format!(
            "{}: no image keys to embed (keys: {})",
            source.path().display(),
            source
                .obs_keys()
                .iter()
                .map(|k| k.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    if let Some(k) = keys.iter().find(|k| !images.contains(&k.as_str())) {
        return Err(refused(format!(
            "{}: '{k}' is not an image key (image keys: {})",
            source.path().display(),
            if images.is_empty() {
                "none".into()
            } else {
                images.join(", ")
            }
        )));
    }
    Ok(keys)
}

/// Every frame of `key` in the chosen episodes, prepared for the
/// self-trained encoder and stored as uint8 (`N x C x h x w`), so that the
/// training can draw batches of them without reading the file again.
fn small_frames(
    source: &dyn DatasetSource,
    key: &str,
    episodes: &[usize],
    size: usize,
    observer: &dyn Observer,
) -> Result<Array4<u8>, PipelineError> {
    let progress = observer.weights_progress();
    let total: usize = episodes.iter().map(|&e| source.episodes()[e].frames).sum();
    progress.begin("read frames", total as u64);
    let mut parts = Vec::new();
    let mut shape = None;
    for &e in episodes {
        let n = source.episodes()[e].frames;
        let frames = source.read_images(key, e, &(0..n).collect::<Vec<_>>())?;
        crate::demos::same_frame_size(source, key, e, frames.dim(), &mut shape)?;
        parts.push(tcn_frames(size, frames.view()).map_err(|m| refused(format!("{key}: {m}")))?);
        progress.advance(n as u64);
        if progress.cancelled() {
            return Err(gsr_core::GsrError::Cancelled.into());
        }
    }
    progress.end();
    let views: Vec<_> = parts.iter().map(|p| p.view()).collect();
    ndarray::concatenate(Axis(0), &views).map_err(|e| refused(e.to_string()))
}

/// Trains the self-trained encoder on one camera's frames.
fn train_tcn(
    frames: &Array4<u8>,
    ends: &[usize],
    net: &ConvEncoderConfig,
    train: &ContrastiveConfig,
    observer: &dyn Observer,
    label: &str,
) -> Result<(ConvEncoder, LossPoints), PipelineError> {
    let device = gsr_learn::device::compute_device();
    let (_, c, h, w) = frames.dim();
    let model = net.init_seeded((c, h, w), &device.autodiff(), train.seed);
    let input = |rows: &[usize], device: &Device| tcn_input(frames, rows, device);
    observer.training(label, train.steps);
    let out = train_contrastive(model, ends, input, train, observer.step_hook());
    observer.trained();
    Ok(out?)
}

/// Embeds the frames of every chosen camera, then the adapter, then the
/// low-dim keys. Deterministic for the job's seeds. With a `cache`,
/// embeddings made before for the same job and files are read back
/// ([`EmbedCache`]) and new ones are kept there.
pub fn embed(
    job: &EmbedJob,
    cache: Option<&EmbedCache>,
    observer: &dyn Observer,
) -> Result<Embedded, PipelineError> {
    let (opened, episodes) = open_job(job)?;
    embed_opened(&opened, &episodes, job, cache, observer)
}

/// GSR input made from camera frames: the dataset opened and its episodes
/// chosen as `gsr weight` does, the embeddings as features (through the
/// `cache`, as [`embed`]), the frames' own identities for the sidecar. The
/// one-command path of `gsr weight`, `report` and `sweep` with `--encoder`.
pub fn load_embedded(
    job: &EmbedJob,
    cache: Option<&EmbedCache>,
    observer: &dyn Observer,
) -> Result<Loaded, PipelineError> {
    let (opened, episode_ids) = open_job(job)?;
    let embedded = embed_opened(&opened, &episode_ids, job, cache, observer)?;
    let source = source_of(&opened)?;
    let (frames, dim) = embedded.features.dim();
    let episodes =
        gsr_core::Episodes::new(&embedded.episode_ends, frames, Some(&embedded.success))?;
    let keys: Vec<(String, usize)> = embedded.provenance["cameras"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|c| {
            (
                c["key"].as_str().unwrap_or_default().to_string(),
                c["dim"].as_u64().unwrap_or(0) as usize,
            )
        })
        .collect();
    let description = format!(
        "features: {} embeddings of {} ({dim} columns{}{}) from {} of {} episodes",
        embedded.provenance["encoder"]["kind"]
            .as_str()
            .unwrap_or("?"),
        keys.iter()
            .map(|k| k.0.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        if job.adapter.is_some() {
            ", through the adapter"
        } else {
            ""
        },
        if job.obs_keys.is_empty() {
            String::new()
        } else {
            format!(", then {}", job.obs_keys.join(", "))
        },
        episode_ids.len(),
        source.episodes().len(),
    );
    Ok(Loaded {
        frame_ids: FrameIds::of(source, &episode_ids),
        features: FeatureArray::F32(embedded.features),
        episodes,
        episode_ids,
        keys,
        description,
        opened,
        scaling: None,
    })
}

/// [`embed_selected`] through the `cache`, if any: an entry for the same
/// key and episodes is read back; a miss is embedded and stored (a cache
/// that cannot be written is a warning, not an error).
fn embed_opened(
    opened: &Opened,
    episode_ids: &[usize],
    job: &EmbedJob,
    cache: Option<&EmbedCache>,
    observer: &dyn Observer,
) -> Result<Embedded, PipelineError> {
    Ok(embed_cached(opened, episode_ids, job, cache, false, observer)?.0)
}

/// [`embed_opened`], and with `encoders` the encoder of each camera too: a
/// pretrained one read from its file again, a self-trained one from the
/// cache beside its embeddings (an entry without them is embedded again).
pub(crate) fn embed_cached(
    opened: &Opened,
    episode_ids: &[usize],
    job: &EmbedJob,
    cache: Option<&EmbedCache>,
    encoders: bool,
    observer: &dyn Observer,
) -> Result<(Embedded, Vec<Arc<FrozenNet>>), PipelineError> {
    let Some(cache) = cache else {
        return embed_selected(opened, episode_ids, job, observer);
    };
    let source = source_of(opened)?;
    let key = EmbedCache::key(job)?;
    // An entry is used only for exactly these episodes and frame counts.
    let ends = episode_ends_of(source, episode_ids);
    match cache.read(&key)? {
        Some(hit)
            if hit.episode_index == episode_origins(source, episode_ids)
                && hit.episode_ends == ends =>
        {
            let nets = if encoders {
                cached_encoders(source, episode_ids, job, cache, &key)?
            } else {
                Some(Vec::new())
            };
            if let Some(nets) = nets {
                observer.line(&format!(
                    "embeddings read from the cache: {}",
                    cache.entry(&key).display()
                ));
                return Ok((hit, nets));
            }
        }
        Some(_) => {
            return Err(refused(format!(
                "{}: a cache entry for other episodes or frame counts than the dataset's; delete it to embed again",
                cache.entry(&key).display()
            )));
        }
        None => {}
    }
    let (made, nets) = embed_selected(opened, episode_ids, job, observer)?;
    match cache.write(&key, &made, &nets) {
        Ok(path) => observer.line(&format!("embeddings cached: {}", path.display())),
        Err(e) => tracing::warn!(error = %e, "the embedding cache was not written"),
    }
    Ok((made, nets))
}

/// The cumulative frame counts (exclusive ends) of `episodes` of `source`.
fn episode_ends_of(source: &dyn DatasetSource, episodes: &[usize]) -> Vec<i64> {
    let infos = source.episodes();
    episodes
        .iter()
        .scan(0i64, |total, &e| {
            *total += infos[e].frames as i64;
            Some(*total)
        })
        .collect()
}

/// The encoders of the cache entry `key` of `job`, one per camera; none
/// when a self-trained one is not in the cache.
fn cached_encoders(
    source: &dyn DatasetSource,
    episode_ids: &[usize],
    job: &EmbedJob,
    cache: &EmbedCache,
    key: &str,
) -> Result<Option<Vec<Arc<FrozenNet>>>, PipelineError> {
    let cameras = camera_keys(source, job.image_keys.as_deref())?;
    let device = gsr_learn::device::compute_device();
    if let Some((net, _)) = open_encoder(&job.encoder, &device)? {
        return Ok(Some(vec![net; cameras.len()]));
    }
    let EncoderSpec::Tcn { net: config, .. } = &job.encoder else {
        unreachable!("a pretrained encoder is loaded above")
    };
    let mut nets = Vec::with_capacity(cameras.len());
    for (i, camera) in cameras.iter().enumerate() {
        let file = cache.encoder_file(key, i);
        if !file.is_file() {
            return Ok(None);
        }
        let frame = image_key(source, camera, episode_ids)?;
        let net = FrozenNet::load_tcn(config, &frame, &file, &device)
            .map_err(|e| refused(format!("{}: {e}; delete it to embed again", file.display())))?;
        nets.push(Arc::new(net));
    }
    Ok(Some(nets))
}

/// Camera `name`'s frame size, read off the first frame of the first of
/// `episode_ids`.
pub(crate) fn image_key(
    source: &dyn DatasetSource,
    name: &str,
    episode_ids: &[usize],
) -> Result<ImageKey, PipelineError> {
    let first = episode_ids.first().copied().unwrap_or_default();
    let (_, height, width, channels) = source.read_images(name, first, &[0])?.dim();
    Ok(ImageKey {
        name: name.to_string(),
        height,
        width,
        channels,
    })
}

/// The frames a pretrained encoder embeds, per episode (local indices):
/// every frame, or only the GSR vertices of [`EmbedJob::vertex_stride`].
fn frames_to_embed(
    source: &dyn DatasetSource,
    episodes: &[usize],
    ends: &[usize],
    job: &EmbedJob,
) -> Result<Vec<Vec<usize>>, PipelineError> {
    let infos = source.episodes();
    let Some(stride) = job.vertex_stride_in_use() else {
        return Ok(episodes
            .iter()
            .map(|&e| (0..infos[e].frames).collect())
            .collect());
    };
    if stride == 0 {
        return Err(refused("vertex_stride must be at least 1"));
    }
    let ends: Vec<i64> = ends.iter().map(|&e| e as i64).collect();
    let layout = gsr_core::Episodes::new(&ends, ends.last().map_or(0, |&e| e as usize), None)?;
    let vertices = gsr_core::vertices::Vertices::new(&layout, stride);
    Ok((0..episodes.len())
        .map(|i| {
            let start = layout.frame_range(i).start;
            vertices.frame[vertices.first[i]..vertices.first[i + 1]]
                .iter()
                .map(|f| f - start)
                .collect()
        })
        .collect())
}

/// Embeds the `wanted` frames of each episode by camera `key` with a
/// pretrained encoder, batches in parallel over the worker threads (burn's
/// CPU kernels use one thread each), and gives every frame the embedding of
/// the last embedded frame at or before it (the vertex that owns it).
/// Deterministic: the batches are the same whatever the thread count.
#[allow(clippy::too_many_arguments)]
fn embed_pretrained(
    encoder: &FrozenNet,
    source: &dyn DatasetSource,
    key: &str,
    episodes: &[usize],
    wanted: &[Vec<usize>],
    job: &EmbedJob,
    device: &Device,
    progress: &dyn gsr_core::Progress,
) -> Result<Array2<f32>, PipelineError> {
    use rayon::prelude::*;
    let infos = source.episodes();
    let batches: Vec<(usize, &[usize])> = wanted
        .iter()
        .enumerate()
        .flat_map(|(i, frames)| frames.chunks(job.batch_size).map(move |c| (i, c)))
        .collect();
    progress.begin(
        "embed frames",
        wanted.iter().map(Vec::len).sum::<usize>() as u64,
    );
    let embedded = batches
        .par_iter()
        .map(|&(i, chunk)| {
            let e = episodes[i];
            if progress.cancelled() {
                return Err(gsr_core::GsrError::Cancelled.into());
            }
            let frames = source.read_images(key, e, chunk)?;
            let z = encoder.embed(frames.view(), device).map_err(|m| {
                refused(format!(
                    "{}: {key} of {}: {m}",
                    source.path().display(),
                    infos[e].name
                ))
            })?;
            progress.advance(chunk.len() as u64);
            Ok((z, frames.dim()))
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    progress.end();
    let mut shape = None;
    for ((_, dim), &(i, _)) in embedded.iter().zip(&batches) {
        crate::demos::same_frame_size(source, key, episodes[i], *dim, &mut shape)?;
    }
    let embedded: Vec<Array2<f32>> = embedded.into_iter().map(|(z, _)| z).collect();
    let dim = embedded.first().map_or(0, |z| z.ncols());
    let total: usize = episodes.iter().map(|&e| infos[e].frames).sum();
    let mut out = Array2::<f32>::zeros((total, dim));
    let mut batch = embedded.iter().zip(&batches).peekable();
    let mut row = 0;
    for (i, frames) in wanted.iter().enumerate() {
        // This episode's embeddings, in frame order.
        let mut mine = Vec::with_capacity(frames.len());
        while let Some((z, _)) = batch.next_if(|(_, (j, _))| *j == i) {
            mine.extend(z.outer_iter());
        }
        for t in 0..infos[episodes[i]].frames {
            let owner = frames.partition_point(|&f| f <= t) - 1;
            out.row_mut(row + t).assign(&mine[owner]);
        }
        row += infos[episodes[i]].frames;
    }
    Ok(out)
}

/// The frames' dataset behind `opened` (an `.npz` has none).
fn source_of(opened: &Opened) -> Result<&dyn DatasetSource, PipelineError> {
    opened
        .source()
        .ok_or_else(|| refused("an .npz holds features already; embed the dataset it came from"))
}

/// Opens the job's dataset and picks its episodes.
fn open_job(job: &EmbedJob) -> Result<(Opened, Vec<usize>), PipelineError> {
    if job.batch_size == 0 {
        return Err(refused("batch_size must be at least 1"));
    }
    let format = match job.format {
        Some(f) => f,
        None => Format::detect(&job.dataset)?,
    };
    Ok(gsr_data::open::select(
        &job.dataset,
        format,
        job.filter_key.as_deref(),
    )?)
}

/// [`embed`] on an opened dataset's episodes `episodes`, with each camera's
/// encoder (one network shared by every camera for a pretrained one; a
/// self-trained one per camera).
pub(crate) fn embed_selected(
    opened: &Opened,
    episodes: &[usize],
    job: &EmbedJob,
    observer: &dyn Observer,
) -> Result<(Embedded, Vec<Arc<FrozenNet>>), PipelineError> {
    let source = source_of(opened)?;
    let cameras = camera_keys(source, job.image_keys.as_deref())?;
    let infos = source.episodes();
    let ends: Vec<usize> = episode_ends_of(source, episodes)
        .into_iter()
        .map(|e| e as usize)
        .collect();
    let total = ends.last().copied().unwrap_or(0);
    let wanted = frames_to_embed(source, episodes, &ends, job)?;
    let device = gsr_learn::device::compute_device();
    let mut timings = serde_json::Map::new();
    let mut per_camera = Vec::new();
    let mut blocks: Vec<Array2<f32>> = Vec::new();
    let mut nets = Vec::with_capacity(cameras.len());
    let t0 = Instant::now();
    let pretrained = open_encoder(&job.encoder, &device)?;
    match &job.encoder {
        EncoderSpec::Tcn { net, .. } => net.validate()?,
        _ => {
            timings.insert("load encoder".into(), t0.elapsed().as_secs_f64().into());
        }
    }

    for key in &cameras {
        let scope = EmbedScope {
            source,
            episodes,
            ends: &ends,
            wanted: &wanted,
            job,
            device: &device,
        };
        let (block, about, net) = scope.camera(
            key,
            pretrained.as_ref().map(|(net, _)| net),
            &mut timings,
            observer,
        )?;
        per_camera.push(about);
        blocks.push(block);
        nets.push(net);
    }
    let views: Vec<_> = blocks.iter().map(|b| b.view()).collect();
    let mut features = ndarray::concatenate(Axis(1), &views).map_err(|e| refused(e.to_string()))?;
    let mut adapter_about = serde_json::Value::Null;
    if let Some(config) = &job.adapter {
        let t0 = Instant::now();
        let (adapted, curve) = adapt(&features, &ends, config, observer)?;
        features = adapted;
        timings.insert("adapter".into(), t0.elapsed().as_secs_f64().into());
        adapter_about =
            serde_json::json!({"widths": [512, 256, 128], "config": config, "loss": curve});
    }
    let (features, obs_scale) = append_obs_keys(features, source, episodes, job)?;
    if let Some(v) = features.iter().find(|v| !v.is_finite()) {
        return Err(refused(format!(
            "the encoder produced {v}; the frames or the weights are broken"
        )));
    }
    let pretrained_frames = pretrained
        .is_some()
        .then(|| wanted.iter().map(Vec::len).sum::<usize>());
    let encoder_about = match (&job.encoder, pretrained) {
        (_, Some((_, about))) => about,
        (EncoderSpec::Tcn { net, train }, None) => serde_json::json!({
            "kind": "tcn",
            "net": net,
            "train": train,
            "preprocess": Preprocess::centred(Some(net.image_size)),
        }),
        (EncoderSpec::Resnet { .. } | EncoderSpec::Dinov2 { .. }, None) => {
            unreachable!("loaded above")
        }
    };
    let success = episodes
        .iter()
        .map(|&e| infos[e].success.unwrap_or(true))
        .collect();
    let embedded = Embedded {
        provenance: serde_json::json!({
            "format": "gsr-embedding/1",
            "dataset": job.dataset,
            "episodes": episodes.len(),
            "frames": total,
            // Frames a pretrained encoder ran on, per camera: every frame, or
            // the vertices of `vertex_stride` (the others copy their owner's).
            "frames_embedded": pretrained_frames.unwrap_or(total),
            "vertex_stride": job.vertex_stride_in_use(),
            "encoder": encoder_about,
            "cameras": per_camera,
            "adapter": adapter_about,
            "obs_keys": job.obs_keys,
            "obs_norm": job.obs_norm.name(),
            "obs_scale": obs_scale,
            "seconds": timings,
        }),
        features,
        episode_ends: ends.iter().map(|&e| e as i64).collect(),
        episode_index: episode_origins(source, episodes),
        success,
    };
    Ok((embedded, nets))
}

/// What every camera of an embedding run shares: the dataset, its
/// episodes (cumulative frame `ends`), the frames a pretrained encoder runs
/// on (`wanted`, per episode), the job and the device.
struct EmbedScope<'a> {
    source: &'a dyn DatasetSource,
    episodes: &'a [usize],
    ends: &'a [usize],
    wanted: &'a [Vec<usize>],
    job: &'a EmbedJob,
    device: &'a Device,
}

impl EmbedScope<'_> {
    /// One camera's embeddings: through the `pretrained` network at the
    /// wanted frames, or through a self-trained encoder trained here on the
    /// camera's frames; what the provenance records of it, its timings into
    /// `timings`, and the network.
    fn camera(
        &self,
        key: &str,
        pretrained: Option<&Arc<FrozenNet>>,
        timings: &mut serde_json::Map<String, serde_json::Value>,
        observer: &dyn Observer,
    ) -> Result<(Array2<f32>, serde_json::Value, Arc<FrozenNet>), PipelineError> {
        let EmbedScope {
            source,
            episodes,
            ends,
            wanted,
            job,
            device,
        } = *self;
        let mut about = serde_json::Map::new();
        about.insert("key".into(), key.into());
        let mut t0 = Instant::now();
        let progress = observer.weights_progress();
        let mut rows = Vec::with_capacity(episodes.len());
        let net = match (&job.encoder, pretrained) {
            (_, Some(encoder)) => {
                rows.push(embed_pretrained(
                    encoder, source, key, episodes, wanted, job, device, progress,
                )?);
                encoder.clone()
            }
            (EncoderSpec::Tcn { net, train }, None) => {
                let frames = small_frames(source, key, episodes, net.image_size, observer)?;
                timings.insert(format!("read {key}"), t0.elapsed().as_secs_f64().into());
                let t1 = Instant::now();
                let (model, curve) = train_tcn(
                    &frames,
                    ends,
                    net,
                    train,
                    observer,
                    &format!("tcn encoder ({key})"),
                )?;
                timings.insert(
                    format!("train encoder {key}"),
                    t1.elapsed().as_secs_f64().into(),
                );
                about.insert(
                    "loss".into(),
                    serde_json::to_value(&curve).unwrap_or_default(),
                );
                // The frames the encoder trained on, already in memory.
                t0 = Instant::now();
                let all: Vec<usize> = (0..ends.last().copied().unwrap_or(0)).collect();
                for chunk in all.chunks(job.batch_size) {
                    rows.push(rows_of(model.embed(tcn_input(&frames, chunk, device)))?);
                }
                Arc::new(FrozenNet::Tcn {
                    net: model,
                    config: net.clone(),
                })
            }
            (EncoderSpec::Resnet { .. } | EncoderSpec::Dinov2 { .. }, None) => {
                unreachable!("loaded above")
            }
        };
        let views: Vec<_> = rows.iter().map(|r| r.view()).collect();
        let block = ndarray::concatenate(Axis(0), &views).map_err(|e| refused(e.to_string()))?;
        timings.insert(format!("embed {key}"), t0.elapsed().as_secs_f64().into());
        about.insert("dim".into(), block.ncols().into());
        Ok((block, serde_json::Value::Object(about), net))
    }
}

/// `features` with the job's low-dim keys appended (normalised, then scaled
/// to the embeddings' spread unless `obs_norm` is none), and the scale used.
fn append_obs_keys(
    features: Array2<f32>,
    source: &dyn DatasetSource,
    episodes: &[usize],
    job: &EmbedJob,
) -> Result<(Array2<f32>, serde_json::Value), PipelineError> {
    if job.obs_keys.is_empty() {
        return Ok((features, serde_json::Value::Null));
    }
    let built = build_features(
        source,
        episodes,
        &FeatureOptions {
            obs_keys: Some(job.obs_keys.clone()),
            norm: job.obs_norm,
            keep_quat_sign: false,
            scaling: None,
        },
    )?;
    let mut low = built.features.mapv(|v| v as f32);
    let mut obs_scale = serde_json::Value::Null;
    if job.obs_norm != FeatureNorm::None {
        let spread = embedding_spread(&features);
        low *= spread;
        obs_scale = spread.into();
    }
    let joined = ndarray::concatenate(Axis(1), &[features.view(), low.view()])
        .map_err(|e| refused(e.to_string()))?;
    Ok((joined, obs_scale))
}

/// The mean of the columns' standard deviations over the frames: the scale
/// normalised low-dim keys take beside the embeddings
/// ([`EmbedJob::obs_norm`]).
fn embedding_spread(features: &Array2<f32>) -> f32 {
    if features.nrows() == 0 {
        return 1.0;
    }
    let columns = features.std_axis(Axis(0), 0.0);
    columns.mean().unwrap_or(1.0)
}

/// The paper's adapter: an MLP `[D, 512, 256, 128]` on frozen features,
/// trained with the time-contrastive objective; returns the adapted features.
pub fn adapt(
    features: &Array2<f32>,
    ends: &[usize],
    config: &ContrastiveConfig,
    observer: &dyn Observer,
) -> Result<(Array2<f32>, LossPoints), PipelineError> {
    let device = gsr_learn::device::compute_device();
    let d = features.ncols();
    let model = adapter_seeded(d, &device.clone().autodiff(), config.seed);
    let input = |rows: &[usize], device: &Device| {
        let mut values = Vec::with_capacity(rows.len() * d);
        for &r in rows {
            values.extend(features.row(r).iter().copied());
        }
        Tensor::<2>::from_data(TensorData::new(values, [rows.len(), d]), device)
    };
    observer.training("adapter", config.steps);
    let out = train_contrastive(model, ends, input, config, observer.step_hook());
    observer.trained();
    let (net, curve) = out?;
    let mut parts = Vec::new();
    for start in (0..features.nrows()).step_by(4096) {
        let rows: Vec<usize> = (start..(start + 4096).min(features.nrows())).collect();
        parts.push(rows_of(net.forward(input(&rows, &device)))?);
    }
    let views: Vec<_> = parts.iter().map(|p| p.view()).collect();
    let adapted = ndarray::concatenate(Axis(0), &views).map_err(|e| refused(e.to_string()))?;
    Ok((adapted, curve))
}
