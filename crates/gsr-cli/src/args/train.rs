//! Flags of `gsr train` (and of the training loop `gsr demo` and `gsr study` share).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::{FormatArg, FrameFeatureArgs, GsrArgs};

/// Which weights a policy trains with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightsArg {
    /// Plain BC: every frame weight 1.
    None,
    /// GSR weights computed from the training demos (GSR flags apply).
    Gsr,
    /// IQL advantage weights (the paper's IQL baseline; IQL flags apply).
    Iql,
    /// A weights sidecar (.parquet) written by `gsr weight`.
    File(PathBuf),
    /// The scripted operators' step labels: wasted steps and failed episodes weigh 0
    /// (a reference).
    Labels,
}

fn parse_weights(s: &str) -> Result<WeightsArg, String> {
    match s {
        "none" => Ok(WeightsArg::None),
        "gsr" => Ok(WeightsArg::Gsr),
        "iql" => Ok(WeightsArg::Iql),
        "labels" => Ok(WeightsArg::Labels),
        f if f.ends_with(".parquet") => Ok(WeightsArg::File(PathBuf::from(f))),
        other => Err(format!(
            "'{other}' is not none, gsr, iql, labels or a .parquet file"
        )),
    }
}

/// Policy networks, as flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// MLP on the observation history regressing the action chunk (MSE).
    Mlp,
    /// Diffusion Policy: transformer denoiser, DDIM sampling, EMA weights.
    Diffusion,
}

impl std::fmt::Display for PolicyArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Mlp => "mlp",
            Self::Diffusion => "diffusion",
        })
    }
}

/// Policy and training-loop flags (defaults from `gsr_learn::TrainConfig`,
/// `MlpConfig` and `DiffusionConfig`; some depend on the policy).
#[derive(Debug, Clone, Args)]
pub struct TrainLoopArgs {
    /// Policy network.
    #[arg(long, value_enum, default_value_t = PolicyArg::Mlp)]
    pub policy: PolicyArg,
    /// Gradient steps.
    #[arg(long, default_value_t = gsr_learn::TrainConfig::default().steps)]
    pub steps: usize,
    /// Minibatch size [default: 256 for mlp, 64 for diffusion].
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Peak learning rate (AdamW, warm-up then cosine decay) [default: 1e-3 for
    /// mlp, 1e-4 for diffusion as in the paper].
    #[arg(long)]
    pub lr: Option<f64>,
    /// How weights enter training: `loss` (sum(w*l)/sum(w)) or `sampling` (draw frames
    /// in proportion to w).
    #[arg(long, value_enum, default_value = "loss")]
    pub weighting: WeightingArg,
    /// Observations the policy sees [default: 2].
    #[arg(long)]
    pub obs_horizon: Option<usize>,
    /// Actions predicted per call [default: 8 for mlp, 16 for diffusion].
    #[arg(long)]
    pub pred_horizon: Option<usize>,
    /// Actions executed per prediction [default: 4 for mlp, 8 for diffusion].
    #[arg(long)]
    pub action_horizon: Option<usize>,
    /// Layers: hidden layers of the MLP, decoder layers of the diffusion
    /// transformer [default: 3 for mlp, 2 for diffusion; the paper's transformer has 8].
    #[arg(long)]
    pub layers: Option<usize>,
    /// Hidden width of the MLP.
    #[arg(long, default_value_t = gsr_learn::MlpConfig::default().hidden)]
    pub hidden: usize,
    /// Token width of the diffusion transformer (the paper: 256; a smaller CPU default).
    #[arg(long, default_value_t = gsr_learn::DiffusionConfig::default().embed)]
    pub embed: usize,
    /// Attention heads of the diffusion transformer (must divide --embed).
    #[arg(long, default_value_t = gsr_learn::DiffusionConfig::default().heads)]
    pub heads: usize,
    /// Diffusion timesteps of training.
    #[arg(long, default_value_t = gsr_learn::DiffusionConfig::default().train_steps)]
    pub diffusion_steps: usize,
    /// DDIM steps when acting.
    #[arg(long, default_value_t = gsr_learn::DiffusionConfig::default().inference_steps)]
    pub ddim_steps: usize,
}

/// Weighting modes, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum WeightingArg {
    /// Weighted loss.
    Loss,
    /// Weighted sampling.
    Sampling,
}

impl TrainLoopArgs {
    /// The policy: its kind's defaults, overridden by the flags given.
    pub fn policy(&self) -> gsr_learn::PolicyConfig {
        let mut policy = match self.policy {
            PolicyArg::Mlp => gsr_learn::PolicyConfig::mlp(gsr_learn::MlpConfig {
                hidden: self.hidden,
                layers: self
                    .layers
                    .unwrap_or(gsr_learn::MlpConfig::default().layers),
            }),
            PolicyArg::Diffusion => {
                gsr_learn::PolicyConfig::diffusion(gsr_learn::DiffusionConfig {
                    embed: self.embed,
                    heads: self.heads,
                    layers: self
                        .layers
                        .unwrap_or(gsr_learn::DiffusionConfig::default().layers),
                    train_steps: self.diffusion_steps,
                    inference_steps: self.ddim_steps,
                    ..gsr_learn::DiffusionConfig::default()
                })
            }
        };
        let h = &mut policy.horizons;
        h.obs = self.obs_horizon.unwrap_or(h.obs);
        h.pred = self.pred_horizon.unwrap_or(h.pred);
        h.action = self.action_horizon.unwrap_or(h.action);
        policy
    }

    /// The training settings of `policy` for `seed`.
    pub fn config(&self, policy: &gsr_learn::PolicyConfig, seed: u64) -> gsr_learn::TrainConfig {
        let defaults = gsr_learn::TrainConfig::for_policy(policy);
        gsr_learn::TrainConfig {
            steps: self.steps,
            batch_size: self.batch_size.unwrap_or(defaults.batch_size),
            lr: self.lr.unwrap_or(defaults.lr),
            seed,
            weighting: match self.weighting {
                WeightingArg::Loss => gsr_learn::Weighting::Loss,
                WeightingArg::Sampling => gsr_learn::Weighting::Sampling,
            },
            ..defaults
        }
    }
}

/// Flags of `gsr train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Training demos: a robomimic HDF5 file (e.g. from `gsr gen`), a LeRobot
    /// directory or a diffusion_policy .zarr / .zarr.zip (not with --config).
    #[arg(required_unless_present = "config")]
    pub dataset: Option<PathBuf>,
    /// A job file (.toml, or .json) as `--print-config` writes it: every setting
    /// of the run comes from it, so no other job flag may be given with it.
    #[arg(long, value_name = "JOB.toml", conflicts_with_all = JOB_FLAGS)]
    pub config: Option<PathBuf>,
    /// Print the job (TOML) that these flags make and exit without training.
    #[arg(long)]
    pub print_config: bool,
    /// Dataset format [default: detected from the path].
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Use only the demos listed in `mask/<KEY>` (robomimic), or the episodes
    /// of split KEY (RLDS: the shards named `<name>-<KEY>.tfrecord-*`).
    #[arg(long, value_name = "KEY")]
    pub filter_key: Option<String>,
    /// Observation keys the policy sees, in this order [default: every non-image key].
    #[arg(long, value_delimiter = ',', value_name = "KEY,KEY")]
    pub obs_keys: Option<Vec<String>>,
    /// Frame weights: `none` (BC), `gsr`, `iql`, a `.parquet` sidecar from `gsr weight`, or
    /// `labels` (the scripted operators' step labels of `gsr gen` and the simulator suites'
    /// recordings: every wasted step and every frame of a failed episode weighs 0; a reference
    /// for what a perfect ranking of the recorded waste reaches). With --encoder, `gsr` and
    /// `iql` weigh by camera-frame embeddings (through the embedding cache); the policy still
    /// sees --obs-keys.
    #[arg(long, default_value = "none", value_parser = parse_weights)]
    pub weights: WeightsArg,
    /// --encoder, --image-keys: the features of --weights gsr or iql.
    #[command(flatten)]
    pub frames: FrameFeatureArgs,
    /// Cameras the policy sees, in this order (image keys such as agentview_image):
    /// each goes through its own image encoder (--backbone), trained with the policy,
    /// or through --policy-encoder [default: none, a low-dim policy].
    #[arg(long, value_delimiter = ',', value_name = "KEY,KEY")]
    pub policy_image_keys: Option<Vec<String>>,
    /// See the cameras of --policy-image-keys through this encoder, frozen, instead of
    /// training one with the policy: `tcn` (trained on the demos' frames first),
    /// `resnet18=PATH` (`resnet34`, `resnet50`, `resnet`; torchvision or R3M) or
    /// `dinov2=PATH`. Every frame is embedded once and training costs what a low-dim
    /// policy's does; the checkpoint keeps the encoder [default: none, encoders trained
    /// with the policy (--backbone)].
    #[arg(long, value_name = "ENCODER", requires = "policy_image_keys")]
    pub policy_encoder: Option<String>,
    /// Image encoders of --policy-image-keys.
    #[command(flatten)]
    pub vision: VisionArgs,
    /// Seed of initialisation and minibatches (and of the IQL critics).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Checkpoint directory to create (required unless --print-config).
    #[arg(long, required_unless_present = "print_config")]
    pub out: Option<PathBuf>,
    /// Training loop.
    #[command(flatten)]
    pub train: TrainLoopArgs,
    /// GSR parameters (for --weights gsr).
    #[command(flatten)]
    pub gsr: GsrArgs,
    /// IQL parameters (for --weights iql).
    #[command(flatten)]
    pub iql: IqlArgs,
}

/// The flags of `gsr train` that a job file replaces.
pub(crate) const JOB_FLAGS: [&str; 44] = [
    "dataset",
    "format",
    "filter_key",
    "obs_keys",
    "policy_image_keys",
    "policy_encoder",
    "backbone",
    "crop",
    "keypoints",
    "image_features",
    "weights",
    "encoder",
    "image_keys",
    "seed",
    "policy",
    "steps",
    "batch_size",
    "lr",
    "weighting",
    "obs_horizon",
    "pred_horizon",
    "action_horizon",
    "layers",
    "hidden",
    "embed",
    "heads",
    "diffusion_steps",
    "ddim_steps",
    "stride",
    "tol_neighbors",
    "neighbors",
    "max_aug_degree",
    "knn",
    "failed",
    "hindsight",
    "auto_share",
    "edges",
    "still",
    "alpha",
    "beta1",
    "beta2",
    "iql_expectile",
    "iql_beta",
    "iql_steps",
];

impl TrainArgs {
    /// The job: read from --config, or made from the flags.
    pub fn job(&self) -> anyhow::Result<gsr_pipeline::TrainJob> {
        use gsr_pipeline::{DataSpec, FeatureSpec, TrainJob, WeightSource};
        if let Some(path) = &self.config {
            return Ok(TrainJob::from_file(path)?);
        }
        let Some(dataset) = &self.dataset else {
            anyhow::bail!("give a DATASET or --config");
        };
        let mut policy = self.train.policy();
        let cameras = self.policy_image_keys.clone().filter(|k| !k.is_empty());
        let frozen_encoder = self
            .policy_encoder
            .as_deref()
            .map(gsr_pipeline::embed::EncoderSpec::parse)
            .transpose()?;
        if frozen_encoder.is_some() && self.vision.given() {
            anyhow::bail!(
                "--backbone, --crop, --keypoints and --image-features set up encoders trained \
                 with the policy, not --policy-encoder"
            );
        }
        if cameras.is_some() && frozen_encoder.is_none() {
            policy.vision = Some(self.vision.config());
        } else if self.vision.given() {
            anyhow::bail!(
                "--backbone, --crop, --keypoints and --image-features need --policy-image-keys"
            );
        }
        let features = FeatureSpec {
            encoder: self.frames.encoder_spec()?,
            image_keys: self.frames.image_keys.clone(),
            ..FeatureSpec::default()
        };
        if features.encoder.is_some() && !matches!(self.weights, WeightsArg::Gsr | WeightsArg::Iql)
        {
            anyhow::bail!("--encoder makes the features of --weights gsr or iql");
        }
        let weights = match &self.weights {
            WeightsArg::None => WeightSource::None,
            WeightsArg::Gsr => WeightSource::Gsr {
                params: self.gsr.params(),
                features: features.clone(),
            },
            WeightsArg::Iql => WeightSource::Iql {
                params: self.iql.config(self.seed),
                features,
            },
            WeightsArg::File(path) => WeightSource::Sidecar { path: path.clone() },
            WeightsArg::Labels => WeightSource::Labels { waste: 0.0 },
        };
        Ok(TrainJob {
            data: DataSpec {
                path: dataset.clone(),
                format: self.format.map(Into::into),
                filter_key: self.filter_key.clone(),
                obs_keys: self.obs_keys.clone(),
                image_keys: cameras,
                frozen_encoder,
            },
            weights,
            train: self.train.config(&policy, self.seed),
            policy,
        })
    }
}

/// The image encoders of an image policy (defaults from
/// `gsr_learn::policies::images::VisionConfig`).
#[derive(Debug, Clone, Args)]
pub struct VisionArgs {
    /// Each camera's network before the spatial softmax: `patches` (4x4 patches to 32
    /// channels, then 2x2 to 64, with ReLU; sized for CPUs) or `resnet18` (ResNet-18 with
    /// group norm, the paper's) [default: patches].
    #[arg(long, value_enum)]
    pub backbone: Option<BackboneArg>,
    /// Crop window HxW (random in training, centred when acting) [default: each side
    /// round(side * 76 / 84) of the frames, 84 -> 76 as Diffusion Policy].
    #[arg(long, value_name = "HxW", value_parser = parse_crop)]
    pub crop: Option<[usize; 2]>,
    /// Spatial-softmax keypoints per camera [default: 32].
    #[arg(long)]
    pub keypoints: Option<usize>,
    /// Features per camera and step after the keypoints [default: 64].
    #[arg(long)]
    pub image_features: Option<usize>,
}

/// Image backbones, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BackboneArg {
    /// The small patch stack.
    Patches,
    /// ResNet-18 with group norm.
    Resnet18,
}

/// `H` or `HxW`.
fn parse_crop(s: &str) -> Result<[usize; 2], String> {
    let side = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("'{s}' is not a crop HxW (e.g. 76x76)"))
    };
    match s.split_once(['x', 'X']) {
        Some((h, w)) => Ok([side(h)?, side(w)?]),
        None => side(s).map(|v| [v, v]),
    }
}

impl VisionArgs {
    /// Whether any flag was given.
    pub fn given(&self) -> bool {
        self.backbone.is_some()
            || self.crop.is_some()
            || self.keypoints.is_some()
            || self.image_features.is_some()
    }

    /// The encoder settings: defaults, overridden by the flags given.
    pub fn config(&self) -> gsr_learn::policies::images::VisionConfig {
        use gsr_learn::policies::images::{Backbone, VisionConfig};
        let defaults = VisionConfig::default();
        VisionConfig {
            backbone: match self.backbone {
                Some(BackboneArg::Resnet18) => Backbone::resnet18(),
                Some(BackboneArg::Patches) | None => Backbone::small(),
            },
            crop: self.crop,
            keypoints: self.keypoints.unwrap_or(defaults.keypoints),
            feature_dim: self.image_features.unwrap_or(defaults.feature_dim),
            ..defaults
        }
    }
}

/// IQL baseline flags (defaults from `gsr_learn::iql::IqlConfig`).
#[derive(Debug, Clone, Args)]
pub struct IqlArgs {
    /// Expectile tau of IQL's V regression.
    #[arg(long, default_value_t = gsr_learn::iql::IqlConfig::default().expectile)]
    pub iql_expectile: f32,
    /// IQL weights exp(beta * A): beta (multiplied, as in the IQL paper).
    #[arg(long, default_value_t = gsr_learn::iql::IqlConfig::default().beta)]
    pub iql_beta: f32,
    /// Gradient steps of the IQL critics.
    #[arg(long, default_value_t = gsr_learn::iql::IqlConfig::default().steps)]
    pub iql_steps: usize,
}

impl IqlArgs {
    /// The IQL settings for `seed`.
    pub fn config(&self, seed: u64) -> gsr_learn::iql::IqlConfig {
        gsr_learn::iql::IqlConfig {
            expectile: self.iql_expectile,
            beta: self.iql_beta,
            steps: self.iql_steps,
            seed,
            ..gsr_learn::iql::IqlConfig::default()
        }
    }
}
