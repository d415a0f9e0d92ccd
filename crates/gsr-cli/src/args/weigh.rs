//! Flags of the weighting commands (`gsr weight`, `gsr report`, and the
//! dataset flags `gsr rank` and `gsr sweep` share), and the
//! [`WeighJob`] they make.

use std::path::{Path, PathBuf};

use clap::Args;
use gsr_pipeline::embed_cache::EmbedCache;
use gsr_pipeline::weigh::{Outputs, RaySpec, SearchSpec};
use gsr_pipeline::{DataSpec, FeatureSpec, WeighJob};

use super::{FeatureNormArg, FormatArg, GsrArgs, NormalizeArg};

/// Features from camera frames: the encoder and the cameras.
#[derive(Debug, Clone, Args)]
pub struct FrameFeatureArgs {
    /// Features from camera frames instead of low-dim keys, as `gsr embed`
    /// makes them: `tcn` (trained here on the frames), `resnet18=PATH`
    /// (`resnet34`, `resnet50`, `resnet`; torchvision or R3M checkpoints) or
    /// `dinov2=PATH` (a DINOv2 ViT checkpoint: official, timm or transformers layout)
    /// [default: low-dim keys].
    #[arg(long, value_name = "ENCODER")]
    pub encoder: Option<String>,
    /// Cameras for --encoder, concatenated in this order [default: every image key].
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "KEY,KEY",
        requires = "encoder"
    )]
    pub image_keys: Option<Vec<String>>,
}

impl FrameFeatureArgs {
    /// The encoder --encoder names, if any.
    pub fn encoder_spec(&self) -> anyhow::Result<Option<gsr_pipeline::embed::EncoderSpec>> {
        Ok(self
            .encoder
            .as_deref()
            .map(gsr_pipeline::embed::EncoderSpec::parse)
            .transpose()?)
    }
}

/// A dataset named by the command's first argument, and how it is read.
#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// The dataset: robomimic .hdf5, a LeRobot directory, a diffusion_policy .zarr
    /// directory (or its .zarr.zip), or an .npz with `features` (frames x D), `episode_ends` and optional `success`.
    pub dataset: PathBuf,
    /// How it is read and turned into features.
    #[command(flatten)]
    pub read: ReadArgs,
}

/// How to read a dataset and make features from it.
#[derive(Debug, Clone, Args)]
pub struct ReadArgs {
    /// Dataset format [default: detected from the path].
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Observation keys to concatenate into features, comma-separated
    /// [default: every non-image key]. Not for .npz (its features are used as given).
    /// With --encoder, appended after the embeddings [default: none].
    #[arg(long, value_delimiter = ',', value_name = "KEY,KEY")]
    pub obs_keys: Option<Vec<String>>,
    /// Per-column feature normalisation [default: zscore, so keys in different
    /// units weigh alike]. Not for .npz. With --encoder, of the --obs-keys
    /// appended, which are then scaled to the embeddings' mean column standard
    /// deviation (`none`: as stored).
    #[arg(long, value_enum)]
    pub feature_norm: Option<FeatureNormArg>,
    /// Keep quaternion keys (names ending in `quat`) as stored instead of flipping
    /// q and -q (the same rotation) into one hemisphere.
    #[arg(long, conflicts_with = "encoder")]
    pub keep_quat_sign: bool,
    /// Use only the demos listed in `mask/<KEY>` (robomimic), or the episodes
    /// of split KEY (RLDS: the shards named `<name>-<KEY>.tfrecord-*`).
    #[arg(long, value_name = "KEY")]
    pub filter_key: Option<String>,
    // --encoder, --image-keys: with them, --obs-keys are appended.
    #[command(flatten)]
    pub frames: FrameFeatureArgs,
    #[command(flatten)]
    pub cache: EmbedCacheArgs,
}

/// Where embeddings are kept between commands.
#[derive(Debug, Clone, Args)]
pub struct EmbedCacheArgs {
    /// Where --encoder keeps its embeddings, so a second command on the same dataset
    /// files and settings reads them back instead of embedding again [default:
    /// $GSR_CACHE_DIR/embeddings, else $XDG_CACHE_HOME/gsr/embeddings, else
    /// ~/.cache/gsr/embeddings].
    #[arg(long, value_name = "DIR")]
    pub embed_cache: Option<PathBuf>,
    /// Embed again and keep nothing (no embedding cache).
    #[arg(long, conflicts_with = "embed_cache")]
    pub no_embed_cache: bool,
}

impl EmbedCacheArgs {
    /// Whether either flag was given.
    pub fn given(&self) -> bool {
        self.embed_cache.is_some() || self.no_embed_cache
    }

    /// The cache the flags choose (none with --no-embed-cache, or when no
    /// default place is known).
    pub fn cache(&self) -> Option<gsr_pipeline::embed_cache::EmbedCache> {
        if self.no_embed_cache {
            return None;
        }
        self.embed_cache
            .clone()
            .or_else(gsr_pipeline::embed_cache::EmbedCache::default_dir)
            .map(gsr_pipeline::embed_cache::EmbedCache::at)
    }
}

impl DatasetArgs {
    /// Every file the flags read: the dataset and an --encoder's weights
    /// file (no output may be one of them).
    pub fn input_files(&self) -> anyhow::Result<Vec<PathBuf>> {
        let (data, features) = self.read.specs(&self.dataset)?;
        Ok(WeighJob {
            features,
            ..WeighJob::new(data)
        }
        .input_files())
    }
}

impl ReadArgs {
    /// The dataset and features the flags name, for the library's one
    /// feature builder.
    pub fn specs(&self, dataset: &Path) -> anyhow::Result<(DataSpec, FeatureSpec)> {
        let data = DataSpec {
            format: self.format.map(Into::into),
            filter_key: self.filter_key.clone(),
            ..DataSpec::new(dataset)
        };
        let features = FeatureSpec {
            obs_keys: self.obs_keys.clone(),
            norm: self.feature_norm.map(Into::into),
            keep_quat_sign: self.keep_quat_sign,
            encoder: self.frames.encoder_spec()?,
            image_keys: self.frames.image_keys.clone(),
        };
        Ok((data, features))
    }

    /// The embedding cache for features made with an encoder or not
    /// (`encoder`); the cache flags without an encoder are refused.
    pub fn cache_for(&self, encoder: bool) -> anyhow::Result<Option<EmbedCache>> {
        if !encoder && self.cache.given() {
            anyhow::bail!("--embed-cache and --no-embed-cache are for --encoder");
        }
        Ok(self.cache.cache())
    }
}

/// Flags of `gsr weight`.
#[derive(Debug, Args)]
pub struct WeightArgs {
    /// The dataset: robomimic .hdf5, a LeRobot directory, a diffusion_policy .zarr
    /// directory (or its .zarr.zip), or an .npz with `features` (frames x D), `episode_ends`
    /// and optional `success` (not with --config).
    #[arg(required_unless_present = "config")]
    pub dataset: Option<PathBuf>,
    /// A weighting job file (.toml, or .json) as `--print-config` writes it: every setting
    /// of the run, outputs included, comes from it, so no other job flag may be given with
    /// it (--threads and the embedding cache flags may) [default: the job of the flags].
    #[arg(long, value_name = "JOB.toml", conflicts_with_all = WEIGH_JOB_FLAGS)]
    pub config: Option<PathBuf>,
    /// Print the job (TOML) that these flags make and exit without weighing.
    #[arg(long)]
    pub print_config: bool,
    /// How the dataset is read and turned into features.
    #[command(flatten)]
    pub read: ReadArgs,
    /// Output weights. `.parquet` (recommended): one row per frame keyed by the dataset's
    /// own identities, `index, episode_index, frame_index, weight` (robomimic: episode_index
    /// is N of demo_N). `.npy`: bare float32 weights in gsr's frame order: robomimic demos
    /// sorted by number (not a mask's order), LeRobot by episode_index then frame_index,
    /// zarr and .npz in storage order.
    #[arg(long, required_unless_present = "config")]
    pub out: Option<PathBuf>,
    /// Also write the run report as JSON here.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Also write the HTML report with its figures into this new directory (as `gsr report`).
    #[arg(long, value_name = "DIR")]
    pub report_dir: Option<PathBuf>,
    /// The camera of the report's pictures.
    #[command(flatten)]
    pub pictures: ReportCameraArgs,
    /// Also write a copy of the dataset carrying the weights: a robomimic file with
    /// `data/<demo>/weights`, or a LeRobot directory with a `weight` column. The input
    /// is never modified.
    #[arg(long, value_name = "PATH")]
    pub write_copy: Option<PathBuf>,
    /// Read the `features` of an .npz feature file in row blocks instead of whole
    /// (float16, float32 or float64, C order; np.savez or np.savez_compressed), keeping
    /// only the vertex rows (every --stride-th frame) in memory: for feature matrices
    /// larger than memory. The weights are identical to a run that reads it whole.
    /// Prints the peak resident memory. Not with --report-dir or --write-copy
    /// [default: off].
    #[arg(long, conflicts_with_all = ["report_dir", "write_copy"])]
    pub out_of_core: bool,
    /// Also save the neighbour search here (an .npz, about 512 bytes per vertex, with the
    /// column statistics of --feature-norm), so a later run on this dataset with episodes
    /// added can continue from it with --update-search. Needs the exact search (`--knn
    /// exact` or `auto`, which then runs exact) [default: not saved].
    #[arg(long, value_name = "FILE.npz")]
    pub save_search: Option<PathBuf>,
    /// Continue from a search saved with --save-search on the first episodes of this
    /// dataset (same frame counts and vertex features; the new episodes come after them):
    /// only the vertex pairs that touch a new episode are screened, everything else of
    /// the run is recomputed, and the weights equal a fresh run's. The features are
    /// normalised with the saved column statistics (so the saved episodes keep theirs).
    /// May name the same file as --save-search, which is then replaced by the grown
    /// search. Exact search only [default: a fresh search].
    #[arg(long, value_name = "FILE.npz")]
    pub update_search: Option<PathBuf>,
    /// Pass 1 of the neighbour search on a Ray cluster.
    #[command(flatten)]
    pub ray: RayArgs,
    /// How the weights are computed.
    #[command(flatten)]
    pub run: RunArgs,
}

/// `gsr weight --ray`: pass 1 of the exact neighbour search (the all-pairs
/// screening) on a Ray cluster through the Python module `gsr.distributed`.
#[derive(Debug, Args)]
pub struct RayArgs {
    /// Run pass 1 of the exact neighbour search, the all-pairs screening, as tasks on the
    /// Ray cluster at this address (`HOST:PORT` of its head, or `auto` for the cluster this
    /// machine belongs to), through `python -m gsr.distributed --search-only`; the features
    /// are built here and handed over in a temporary .npz beside --out, and everything
    /// after pass 1 (edges, search, retrieval, the outputs) runs here. The weights equal a
    /// run without --ray. Exact search only; not with --out-of-core or --update-search
    /// [default: everything here].
    #[arg(long, value_name = "ADDRESS", conflicts_with_all = ["out_of_core", "update_search"])]
    pub ray: Option<String>,
    /// The Python that runs the Ray driver for --ray: it needs the `gsr` module (this
    /// version) and `ray` installed, as every node of the cluster does [default: python3].
    #[arg(
        long,
        value_name = "PYTHON",
        default_value = "python3",
        requires = "ray"
    )]
    pub ray_python: PathBuf,
    /// Blocks of vertices for --ray; each pair of blocks is one task [default:
    /// ceil(sqrt(8 x task slots)), about four tasks per slot].
    #[arg(long, value_name = "N", requires = "ray")]
    pub ray_blocks: Option<usize>,
    /// Ray CPUs (and threads) of each task, for --ray [default: 1].
    #[arg(long, value_name = "N", default_value_t = 1, requires = "ray")]
    pub ray_task_cpus: usize,
}

/// How a run computes weights: workers, output normalisation, GSR parameters.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Worker threads and the memory budget.
    #[command(flatten)]
    pub workers: WorkerArgs,
    /// Output normalisation of the frame weights.
    #[arg(long, value_enum, default_value_t = NormalizeArg::default())]
    pub normalize: NormalizeArg,
    /// GSR parameters.
    #[command(flatten)]
    pub gsr: GsrArgs,
}

/// The machine a weighting run may use: its threads and its memory.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Memory budget in GB (1 GB = 1e9 bytes). Before allocating, the run checks against
    /// it what it must hold: its floor (vertex rows, candidate lists, weights), the arrays a
    /// file declares when read whole, and the augmented edges where they are listed (an
    /// estimate; the layered search holds no list), and refuses with what it needs, by part,
    /// instead of running out of memory; `--knn auto` chooses within it. It bounds what the
    /// run plans for, not the allocator: the report's `memory` gives the peak resident memory
    /// after each stage, and a run whose peak passed the budget warns [default: the memory
    /// available when the run starts].
    #[arg(long, value_name = "GB", value_parser = positive_gb)]
    pub memory: Option<f64>,
}

/// A `--memory` value: a finite number of GB above 0.
fn positive_gb(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(gb) if gb.is_finite() && gb > 0.0 => Ok(gb),
        _ => Err(format!("'{text}' is not a number of GB above 0")),
    }
}

/// Flags of `gsr report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Dataset and features.
    #[command(flatten)]
    pub data: DatasetArgs,
    /// Directory to create: `report.html` (self-contained) and the figures as PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// The camera of the report's pictures.
    #[command(flatten)]
    pub pictures: ReportCameraArgs,
    /// How the weights are computed.
    #[command(flatten)]
    pub run: RunArgs,
}

/// Which camera the report's pictures show.
#[derive(Debug, Clone, Args)]
pub struct ReportCameraArgs {
    /// The camera whose frames the report shows: both ends of the most suspicious
    /// augmented edges and keyframes along the weight strips. `none` for no
    /// pictures [default: the first camera of --encoder, else the dataset's first
    /// image key; none for a dataset without images].
    #[arg(long, value_name = "KEY")]
    pub report_camera: Option<String>,
}

/// The flags of `gsr weight` that make its job: none may be given with
/// `--config` (the job file holds them all).
pub(crate) const WEIGH_JOB_FLAGS: [&str; 34] = [
    "dataset",
    "format",
    "obs_keys",
    "feature_norm",
    "keep_quat_sign",
    "filter_key",
    "encoder",
    "image_keys",
    "out",
    "report",
    "report_dir",
    "report_camera",
    "write_copy",
    "out_of_core",
    "save_search",
    "update_search",
    "ray",
    "ray_python",
    "ray_blocks",
    "ray_task_cpus",
    "normalize",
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
];

impl WeightArgs {
    /// The job of the flags, or of the `--config` file.
    pub fn job(&self) -> anyhow::Result<WeighJob> {
        if let Some(path) = &self.config {
            return Ok(WeighJob::from_file(path)?);
        }
        let Some(dataset) = &self.dataset else {
            anyhow::bail!("give a DATASET or --config");
        };
        let (data, features) = self.read.specs(dataset)?;
        Ok(WeighJob {
            data,
            features,
            params: self.run.gsr.params(),
            search: SearchSpec {
                out_of_core: self.out_of_core,
                save: self.save_search.clone(),
                update: self.update_search.clone(),
                ray: self.ray.spec(),
            },
            outputs: Outputs {
                weights: self.out.clone(),
                normalize: self.run.normalize.into(),
                report: self.report.clone(),
                report_dir: self.report_dir.clone(),
                report_camera: self.pictures.report_camera.clone(),
                copy: self.write_copy.clone(),
                ..Outputs::default()
            },
        })
    }
}

impl RayArgs {
    /// The cluster settings, when --ray is given.
    fn spec(&self) -> Option<RaySpec> {
        self.ray.as_ref().map(|address| RaySpec {
            address: address.clone(),
            python: self.ray_python.clone(),
            blocks: self.ray_blocks,
            task_cpus: self.ray_task_cpus,
        })
    }
}

impl ReportArgs {
    /// The job of `gsr report`: a weighting run that writes its page only.
    pub fn job(&self) -> anyhow::Result<WeighJob> {
        let (data, features) = self.data.read.specs(&self.data.dataset)?;
        Ok(WeighJob {
            features,
            params: self.run.gsr.params(),
            outputs: Outputs {
                normalize: self.run.normalize.into(),
                report_dir: Some(self.out.clone()),
                report_camera: self.pictures.report_camera.clone(),
                ..Outputs::default()
            },
            ..WeighJob::new(data)
        })
    }
}
