//! Flags of `gsr embed`.

use std::path::PathBuf;

use clap::Args;

use super::{EmbedCacheArgs, FeatureNormArg};

/// Flags of `gsr embed`.
#[derive(Debug, Args)]
pub struct EmbedArgs {
    /// The dataset: a robomimic .hdf5 file, a LeRobot directory (image or video features)
    /// or a diffusion_policy .zarr replay buffer (a directory, or zipped as .zarr.zip).
    pub dataset: PathBuf,
    /// The encoder: `tcn` (a small convolutional encoder trained here on the
    /// dataset's frames with the time-contrastive objective; no weights needed),
    /// `resnet18=PATH`, `resnet34=PATH`, `resnet50=PATH`, `resnet=PATH` (a
    /// torchvision or R3M checkpoint, .safetensors or PyTorch .pt/.pth; frames
    /// resized to 256, centre-cropped to 224, ImageNet mean/std), or
    /// `dinov2=PATH` (a DINOv2 ViT-S/B/L/14 checkpoint in the official, timm or
    /// Hugging Face transformers layout, with or without registers; the class
    /// token; bicubic resize to 256, crop 224).
    #[arg(long, default_value = "tcn")]
    pub encoder: String,
    /// Cameras to embed, comma-separated, concatenated in this order [default:
    /// every image key].
    #[arg(long, value_delimiter = ',')]
    pub image_keys: Option<Vec<String>>,
    /// Low-dim keys appended after the embeddings, comma-separated (e.g. the
    /// robot's proprioception) [default: none].
    #[arg(long, value_delimiter = ',')]
    pub obs_keys: Vec<String>,
    /// Normalisation of the --obs-keys before they are appended; normalised
    /// columns are then scaled to the embeddings' mean column standard
    /// deviation, so each weighs like an average embedding column (`none`:
    /// as stored).
    #[arg(long, value_enum, default_value = "zscore", requires = "obs_keys")]
    pub feature_norm: FeatureNormArg,
    /// Train the paper's adapter (MLP [512, 256] to 128, time-contrastive, tau
    /// 0.1, batch 128, lr 3e-4) on the embeddings and write its outputs.
    #[arg(long)]
    pub adapter: bool,
    /// Training steps of the adapter.
    #[arg(long, default_value_t = 2000, requires = "adapter")]
    pub adapter_steps: usize,
    /// Training steps of the `tcn` encoder.
    #[arg(long, default_value_t = 1000)]
    pub tcn_steps: usize,
    /// Seed of the `tcn` encoder's and the adapter's training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only the demos of robomimic's mask/<KEY>, or the episodes of RLDS split KEY.
    #[arg(long)]
    pub filter_key: Option<String>,
    /// Frames per encoder batch (one batch per thread at a time).
    #[arg(long, default_value_t = gsr_pipeline::embed::DEFAULT_BATCH)]
    pub batch_size: usize,
    /// Output .npz (features, episode_ends, success, provenance).
    #[arg(long)]
    pub out: PathBuf,
    /// Where embeddings are cached.
    #[command(flatten)]
    pub cache: EmbedCacheArgs,
    /// Worker threads: a pretrained encoder embeds one batch per thread at a
    /// time (default: all cores). The features do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}
