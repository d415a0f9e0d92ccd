//! Command-line flags. Defaults come from the library types (never restated).

mod results;
mod weigh;

use std::path::PathBuf;

pub use results::{BenchmarkArgs, DocsArgs, MergeArgs, ResultsCommand, TableArgs};
pub use weigh::{DatasetArgs, EmbedCacheArgs, FrameFeatureArgs, ReportArgs, WeightArgs};

use clap::{Args, Parser, Subcommand, ValueEnum};
use gsr_core::{Alpha, Beta2, DEFAULT_ALPHA, FailedEpisodes, GsrParams, KnnMethod, Normalize};
use gsr_data::{FeatureNorm, Format};

/// GSR (Graph Search and Retrieval): weight imperfect robot demonstrations for
/// weighted behaviour cloning.
#[derive(Debug, Parser)]
#[command(name = "gsr", version, about, long_about = None)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Compute GSR weights for a dataset and write them as a sidecar.
    Weight(WeightArgs),
    /// Record demonstrations of a built-in task by scripted operators of several
    /// skill levels, as a robomimic HDF5 file with filter keys.
    Gen(GenArgs),
    /// Train a policy by weighted behaviour cloning (BC, or BC with GSR weights).
    Train(TrainArgs),
    /// Score a scripted operator or a trained checkpoint on a built-in task: success
    /// rate, time to success and (given a `gsr gen` DATASET) normalised proficiency, over
    /// fixed evaluation seeds.
    Eval(EvalArgs),
    /// The main job: on a built-in task, generate mixed-quality demos, train BC and
    /// GSR-weighted policies over several seeds, evaluate them, print the table.
    Demo(DemoArgs),
    /// Compute GSR weights and write an HTML report with figures: weight strips per
    /// episode, the weight distribution, mean weight per operator or filter key, and
    /// graph views for choosing alpha.
    Report(ReportArgs),
    /// Compute GSR weights for every combination of alpha, beta1 and beta2, reusing one
    /// neighbour search, and write a table and the overlaid weight distributions.
    Sweep(SweepArgs),
    /// The paper's studies of the learned policy: train BC and GSR-weighted
    /// policies for a grid of beta1 / beta2 / alpha and for demo-count subsets over
    /// several seeds, score them on a built-in task, and draw SR and NP against
    /// each parameter (the paper's Figs 7-9, Table IV). Resumable.
    Study(StudyArgs),
    /// Rank the demos of a dataset by their GSR weights (mean weight, frames
    /// rejected, how far they lag the best route to the goal) and optionally write
    /// the demos worth keeping as a robomimic filter key or an episode list.
    Rank(RankArgs),
    /// Draw the success rate and normalised proficiency per method (mean ± std over
    /// seeds) of a `results.json` from `gsr demo` or the simulator benchmarks.
    PlotResults(PlotArgs),
    /// Tables of results files, with their uncertainty, and the check that the tables
    /// in the docs match the committed results files.
    #[command(subcommand)]
    Results(ResultsCommand),
    /// Embed the camera frames of a dataset with an image encoder and write the
    /// features as the .npz that `gsr weight` reads (weights from pixels).
    Embed(EmbedArgs),
    /// Benchmarks on synthetic data the command makes itself.
    #[command(subcommand)]
    Bench(BenchCommand),
}

/// The built-in tasks, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum TaskArg {
    /// A point in a 2-D maze with two routes and dead ends.
    Maze,
    /// A two-finger gripper that must grasp a box and put it on a target (rapier2d).
    PickPlace,
}

impl From<TaskArg> for gsr_sim::TaskKind {
    fn from(t: TaskArg) -> Self {
        match t {
            TaskArg::Maze => gsr_sim::TaskKind::Maze,
            TaskArg::PickPlace => gsr_sim::TaskKind::PickPlace,
        }
    }
}

/// The built-in tasks' cameras, as flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraArg {
    /// The fixed front view of the whole scene.
    Agentview,
    /// The close-up view that follows the gripper.
    #[value(name = "eye_in_hand")]
    EyeInHand,
}

impl From<CameraArg> for gsr_env::Camera {
    fn from(c: CameraArg) -> Self {
        match c {
            CameraArg::Agentview => gsr_env::Camera::Agentview,
            CameraArg::EyeInHand => gsr_env::Camera::EyeInHand,
        }
    }
}

/// Operator skill levels, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SkillArg {
    /// Clean and quick.
    Better,
    /// Slower, small noise.
    Okay,
    /// Slow, noisy, hesitations, detours, failed attempts and retries.
    Worse,
}

impl From<SkillArg> for gsr_sim::Skill {
    fn from(s: SkillArg) -> Self {
        match s {
            SkillArg::Better => gsr_sim::Skill::Better,
            SkillArg::Okay => gsr_sim::Skill::Okay,
            SkillArg::Worse => gsr_sim::Skill::Worse,
        }
    }
}

/// Parses `better=50,okay=50,worse=50`.
fn parse_operators(s: &str) -> Result<Vec<(gsr_sim::Skill, usize)>, String> {
    s.split(',')
        .map(|part| {
            let (name, count) = part
                .split_once('=')
                .ok_or_else(|| format!("'{part}' is not NAME=COUNT"))?;
            let skill = gsr_sim::Skill::from_name(name.trim())
                .ok_or_else(|| format!("unknown operator '{name}' (better, okay, worse)"))?;
            let count = count
                .trim()
                .parse()
                .map_err(|_| format!("'{count}' is not a count"))?;
            Ok((skill, count))
        })
        .collect()
}

/// Camera frames recorded into generated demos.
#[derive(Debug, Clone, Args)]
pub struct RenderArgs {
    /// Also record camera frames: every frame rendered at SIZE x SIZE pixels
    /// (uint8 RGB, one HDF5 chunk per frame) by each of --cameras [default: no
    /// images; SIZE 84 when given without a value].
    #[arg(long, value_name = "SIZE", num_args = 0..=1, default_missing_value = "84")]
    pub images: Option<usize>,
    /// The cameras of --images, comma-separated: `agentview` (the whole scene,
    /// `obs/agentview_image`) and `eye_in_hand` (a close-up that follows the
    /// gripper, `obs/robot0_eye_in_hand_image`).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "agentview",
        requires = "images"
    )]
    pub cameras: Vec<CameraArg>,
}

impl RenderArgs {
    /// What to render, if --images was given.
    pub fn spec(&self) -> Option<gsr_pipeline::builtin::ImageSpec> {
        self.images.map(|size| gsr_pipeline::builtin::ImageSpec {
            size,
            cameras: self.cameras.iter().map(|&c| c.into()).collect(),
        })
    }
}

/// Flags of `gsr gen`.
#[derive(Debug, Args)]
pub struct GenArgs {
    /// The task.
    #[arg(long, value_enum, default_value = "pick-place")]
    pub task: TaskArg,
    /// Successful demonstrations per operator, NAME=COUNT,...
    #[arg(long, default_value = "better=50,okay=50,worse=50", value_parser = parse_operators)]
    pub operators: std::vec::Vec<(gsr_sim::Skill, usize)>,
    /// Seed of the demonstrations' initial states and operator quirks.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also keep failed attempts, flagged `success = false` (mask `failed`).
    #[arg(long)]
    pub keep_failed: bool,
    #[command(flatten)]
    pub render: RenderArgs,
    /// Output robomimic HDF5 file.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (default: all cores). The file does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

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
    #[command(flatten)]
    pub cache: EmbedCacheArgs,
    /// Worker threads: a pretrained encoder embeds one batch per thread at a
    /// time (default: all cores). The features do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Flags of `gsr eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The task [default: the checkpoint's task; required for an operator].
    #[arg(long, value_enum, required_unless_present = "checkpoint")]
    pub task: Option<TaskArg>,
    /// The scripted operator to score.
    #[arg(
        long,
        value_enum,
        required_unless_present = "checkpoint",
        conflicts_with = "checkpoint"
    )]
    pub operator: Option<SkillArg>,
    /// A checkpoint directory written by `gsr train` to score (its task is used
    /// unless --task is given).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Rollouts, one per fixed evaluation seed.
    #[arg(long, default_value_t = 50)]
    pub rollouts: usize,
    /// Base of the evaluation seeds (a stream separate from `gsr gen`'s).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A `gsr gen` dataset whose worse and better demos give the reference times for NP.
    pub dataset: Option<PathBuf>,
    /// Write the scores as JSON here.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Worker threads (default: all cores). Scores do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The GSR parameters besides alpha and the betas: those that fix the neighbour
/// search (docs/definition.md §1, §3, §7), and the worth of failed episodes.
#[derive(Debug, Clone, Args)]
pub struct SearchArgs {
    /// Vertex stride n: every n-th frame of an episode (and its last) is a graph vertex.
    #[arg(long, default_value_t = GsrParams::default().stride)]
    pub stride: usize,
    /// M: nearest vertices (self included) whose raw tolerances average into Tol(v).
    #[arg(long, default_value_t = GsrParams::default().tol_neighbors)]
    pub tol_neighbors: usize,
    /// K: nearest other vertices that share each vertex's weight in the retrieval step.
    #[arg(long, default_value_t = GsrParams::default().neighbors)]
    pub neighbors: usize,
    /// Keep only each vertex's N nearest augmented edges (default: no cap, exact all pairs).
    #[arg(long, value_name = "N")]
    pub max_aug_degree: Option<usize>,
    /// Neighbour search: `exact` (the spec's weights), `approx` (candidates from
    /// an HNSW index, every decision re-checked with exact distances; may miss
    /// a neighbour or an edge, so the weights differ slightly) or `auto`
    /// (approx only where the measured cost model predicts exact to take over
    /// a minute and 3x longer: about a million vertices and more).
    #[arg(long, default_value_t = KnnMethod::Exact)]
    pub knn: KnnMethod,
    /// What failed episodes (success = false) are worth: `exclude` (none of their
    /// transitions has a value: they weigh 0 and hand their unit to successful
    /// neighbours) or `reach` (valued by the graph like any other, only their last
    /// vertex has no value: the definition's, with alpha 1 the paper's settings). The
    /// same on data without failed episodes.
    #[arg(long, default_value_t = GsrParams::default().failed)]
    pub failed: FailedEpisodes,
}

impl SearchArgs {
    /// The library parameters with these search settings and the given alpha and betas.
    pub fn params(&self, alpha: Alpha, beta1: f64, beta2: Beta2) -> GsrParams {
        GsrParams {
            stride: self.stride,
            tol_neighbors: self.tol_neighbors,
            neighbors: self.neighbors,
            alpha,
            beta1,
            beta2,
            max_aug_degree: self.max_aug_degree,
            knn: self.knn,
            failed: self.failed,
        }
    }
}

/// The GSR parameters (docs/definition.md), as flags.
#[derive(Debug, Clone, Args)]
pub struct GsrArgs {
    /// Neighbour-search settings.
    #[command(flatten)]
    pub search: SearchArgs,
    /// alpha: join u, v when dist(u, v) < alpha * min(|Tol(u)|, |Tol(v)|); the default 0.5
    /// is what the held-out benchmark preferred (docs/studies.md), the paper's is 1. Or `auto`: the
    /// largest alpha of 0.25, 0.375, ..., 2 before more than 10% of the augmented edges
    /// over-reach (are longer than the one-step motion of both their ends); the report
    /// records the choice and the curve.
    #[arg(long, default_value_t = GsrParams::default().alpha)]
    pub alpha: Alpha,
    /// beta1: similarity temperature; large values approach plain BC.
    #[arg(long, default_value_t = GsrParams::default().beta1)]
    pub beta1: f64,
    /// beta2: value temperature; larger values favour vertices closer to the goal. Or
    /// `auto`: the beta2 whose frame weights have an effective share, (sum w)^2 / (frames x
    /// sum w^2), of 40%, found by bisection over 0..64 on the retrieval step (rounded to
    /// three digits; the report records the choice and the curve).
    #[arg(long, default_value_t = GsrParams::default().beta2)]
    pub beta2: Beta2,
}

impl GsrArgs {
    /// The library parameters.
    pub fn params(&self) -> GsrParams {
        self.search.params(self.alpha, self.beta1, self.beta2)
    }
}

/// Output normalisation of the frame weights.
#[derive(Debug, Clone, Copy, ValueEnum, Default)]
pub enum NormalizeArg {
    /// The raw GSR weights.
    #[default]
    None,
    /// Rescaled to mean 1 over frames.
    Mean1,
}

impl From<NormalizeArg> for Normalize {
    fn from(n: NormalizeArg) -> Self {
        match n {
            NormalizeArg::None => Normalize::None,
            NormalizeArg::Mean1 => Normalize::Mean1,
        }
    }
}

/// Dataset formats, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// robomimic HDF5 (.hdf5, .h5).
    Robomimic,
    /// LeRobot v2.1 / v3.0 directory (meta/info.json).
    Lerobot,
    /// diffusion_policy zarr replay buffer: a directory, or a zip of one (.zarr.zip).
    Zarr,
    /// .npz with a ready feature matrix.
    Npz,
    /// RLDS episodes in TFDS TFRecord shards (a .tfrecord file, or a directory of them).
    Rlds,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Robomimic => Format::Robomimic,
            FormatArg::Lerobot => Format::Lerobot,
            FormatArg::Zarr => Format::Zarr,
            FormatArg::Npz => Format::Npz,
            FormatArg::Rlds => Format::Rlds,
        }
    }
}

/// Feature normalisation, as flags.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FeatureNormArg {
    /// (x - mean) / std per column.
    Zscore,
    /// (x - min) / (max - min) per column.
    Minmax,
    /// As stored.
    None,
}

impl From<FeatureNormArg> for FeatureNorm {
    fn from(n: FeatureNormArg) -> Self {
        match n {
            FeatureNormArg::Zscore => FeatureNorm::Zscore,
            FeatureNormArg::Minmax => FeatureNorm::Minmax,
            FeatureNormArg::None => FeatureNorm::None,
        }
    }
}

/// Flags of `gsr plot-results`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A `results.json` with a `runs` list (method, success_rate, normalised_proficiency,
    /// optional filter_key).
    pub results: PathBuf,
    /// Directory for `results.png` (or `results-<filter key>.png` per training subset)
    /// [default: the directory of RESULTS].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Flags of `gsr sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Dataset and features.
    #[command(flatten)]
    pub data: DatasetArgs,
    /// Directory to create: `sweep.md`, `sweep.json`, `sweep.html` and `weight_cdf.png`.
    #[arg(long)]
    pub out: PathBuf,
    /// alpha values to try, comma-separated; `auto` adds the alpha GSR chooses from the
    /// graph (as `gsr weight --alpha auto`), listed as `auto (chosen)`.
    #[arg(long, value_delimiter = ',', default_values_t = [Alpha::Value(DEFAULT_ALPHA)])]
    pub alpha: Vec<Alpha>,
    /// beta1 values to try, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0, 4.0, 8.0])]
    pub beta1: Vec<f64>,
    /// beta2 values to try, comma-separated; `auto` adds the beta2 GSR chooses for a 40%
    /// effective share (as `gsr weight --beta2 auto`), listed as `auto (chosen)`.
    #[arg(long, value_delimiter = ',', default_values_t = [GsrParams::default().beta2])]
    pub beta2: Vec<Beta2>,
    /// Read the `features` of an .npz feature file in row blocks, keeping only the
    /// vertex rows in memory, as `gsr weight --out-of-core` [default: off].
    #[arg(long)]
    pub out_of_core: bool,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Neighbour-search settings, shared by every setting of the sweep.
    #[command(flatten)]
    pub search: SearchArgs,
}

/// Which GSR settings `gsr study` trains.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum DesignArg {
    /// Every beta1 x beta2 at --at-alpha, and every alpha at --at-beta1 / --at-beta2
    /// (the paper's figures).
    Axes,
    /// Every alpha x beta1 x beta2.
    Grid,
}

impl From<DesignArg> for gsr_pipeline::study::Design {
    fn from(d: DesignArg) -> Self {
        match d {
            DesignArg::Axes => Self::Axes,
            DesignArg::Grid => Self::Grid,
        }
    }
}

/// Flags of `gsr study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The built-in task: demos are generated on it and every policy is scored on it.
    #[arg(long, value_enum, default_value = "pick-place")]
    pub task: TaskArg,
    /// Study directory: created, or continued when it holds a study made with the
    /// same flags (finished runs are read back, not redone). Holds demos.hdf5,
    /// study.json, runs/, results.json, study.md, study.html and the figures.
    #[arg(long, default_value = "gsr-study")]
    pub out: PathBuf,
    /// Demos generated per operator (worse and better; okay too when a subset uses it).
    #[arg(long, default_value_t = 50)]
    pub demos: usize,
    /// Seed of the generated demos.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training subsets, comma-separated: filter keys of the generated dataset
    /// (worse_better20, worse_okay, worse_better, failed, ...) or demo counts
    /// WORSE+BETTER (50+10: the first 50 worse and 10 better demos, the paper's
    /// Table IV) or WORSE+BETTER+FAILED (50+10+20: with the first 20 failed attempts
    /// mixed in, flagged as failures; the dataset then keeps failed attempts).
    #[arg(long, value_delimiter = ',', default_value = "worse_better20")]
    pub subsets: Vec<String>,
    /// beta1 values, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0, 4.0, 8.0])]
    pub beta1: Vec<f64>,
    /// beta2 values, comma-separated; `auto` adds a setting whose beta2 GSR chooses on each
    /// subset for a 40% effective share (as `gsr weight --beta2 auto`).
    #[arg(long, value_delimiter = ',', default_values_t = [Beta2::Value(0.25), Beta2::Value(1.0), Beta2::Value(4.0)])]
    pub beta2: Vec<Beta2>,
    /// alpha values, comma-separated; `auto` adds a setting whose alpha GSR chooses from
    /// each subset's graph (as `gsr weight --alpha auto`), drawn in the alpha figure at the
    /// value it chose.
    #[arg(long, value_delimiter = ',', default_values_t = [Alpha::Value(0.5), Alpha::Value(0.75), Alpha::Value(1.0), Alpha::Value(1.25), Alpha::Value(1.5)])]
    pub alpha: Vec<Alpha>,
    /// How the values combine.
    #[arg(long, value_enum, default_value = "axes")]
    pub design: DesignArg,
    /// alpha of the beta grid (axes design); a number or `auto`.
    #[arg(long, default_value_t = Alpha::Value(DEFAULT_ALPHA))]
    pub at_alpha: Alpha,
    /// beta1 of the alpha axis (axes design).
    #[arg(long, default_value_t = GsrParams::default().beta1)]
    pub at_beta1: f64,
    /// beta2 of the alpha axis (axes design); a number or `auto`.
    #[arg(long, default_value_t = GsrParams::default().beta2)]
    pub at_beta2: Beta2,
    /// Leave out the plain-BC baseline.
    #[arg(long)]
    pub no_bc: bool,
    /// Training seeds per setting.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Evaluation rollouts per trained policy.
    #[arg(long, default_value_t = 50)]
    pub rollouts: usize,
    /// Training loop.
    #[command(flatten)]
    pub train: TrainLoopArgs,
    /// Neighbour-search settings, shared by every setting.
    #[command(flatten)]
    pub search: SearchArgs,
    /// Camera frames recorded into the study's demos (the frames of --encoder).
    #[command(flatten)]
    pub render: RenderArgs,
    /// GSR features of every setting from those frames (--encoder tcn trains its
    /// encoder once per subset and caches the embeddings); the policies still see
    /// the low-dim keys.
    #[command(flatten)]
    pub frames: FrameFeatureArgs,
}

/// Flags of `gsr rank`.
#[derive(Debug, Args)]
pub struct RankArgs {
    /// Dataset and features.
    #[command(flatten)]
    pub data: DatasetArgs,
    /// The ranking to write: `.csv` or `.parquet`, one row per demo, best first.
    #[arg(long)]
    pub out: PathBuf,
    /// Write the demos to keep: into the robomimic file as filter key mask/NAME
    /// (the file is rewritten through a copy; an existing key is refused), or for
    /// other formats as NAME.json (episode indices) beside --out.
    #[arg(long, value_name = "NAME")]
    pub write_mask: Option<String>,
    /// Share of the ranked demos the mask keeps, best first (0 < share <= 1).
    #[arg(long, default_value_t = 0.8)]
    pub keep: f64,
    /// Read the `features` of an .npz feature file in row blocks, keeping only the
    /// vertex rows in memory, as `gsr weight --out-of-core` [default: off].
    #[arg(long)]
    pub out_of_core: bool,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// GSR parameters.
    #[command(flatten)]
    pub gsr: GsrArgs,
}

/// `gsr bench ...`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time each stage of the weighting, with peak resident memory, on synthetic
    /// mixed-skill demonstrations, next to one raw f32 GEMM of the vertex matrix.
    Weights(BenchWeightsArgs),
    /// Single-threaded steps per second of each built-in task, and the time to
    /// generate and evaluate with the scripted operators.
    Sim(BenchSimArgs),
    /// Training steps per second and inference latency of the default policy on
    /// pick-place demos.
    Train(BenchTrainArgs),
    /// Frames per second of the pretrained encoders' networks (full size,
    /// random weights) on 1 and 2 threads (`python -m gsr_bench.embed_speed` runs it
    /// beside PyTorch).
    Embed(BenchEmbedArgs),
}

/// Flags of `gsr bench embed`.
#[derive(Debug, Args)]
pub struct BenchEmbedArgs {
    /// Networks to time, comma-separated: `resnet18` (torchvision's ResNet-18,
    /// 512 values), `vit-s14` (DINOv2 ViT-S/14, 384 values).
    #[arg(long, value_delimiter = ',', default_value = "resnet18,vit-s14")]
    pub models: Vec<EmbedModelArg>,
    /// Sides of the network's input in pixels, comma-separated (84: robomimic
    /// frames as they are; 224: R3M's and DINOv2's preparation).
    #[arg(long, value_delimiter = ',', default_value = "84,224")]
    pub sizes: Vec<usize>,
    /// Thread counts to time, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Frames per batch (`gsr embed`'s default).
    #[arg(long, default_value_t = gsr_pipeline::embed::DEFAULT_BATCH)]
    pub batch: usize,
    /// Batches timed per setting, one per thread at a time, after one untimed
    /// warm-up batch.
    #[arg(long, default_value_t = 4)]
    pub batches: usize,
    /// Write the results as JSON here.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
}

/// A network of `gsr bench embed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
pub enum EmbedModelArg {
    /// torchvision's ResNet-18.
    #[value(name = "resnet18")]
    #[serde(rename = "resnet18")]
    Resnet18,
    /// DINOv2 ViT-S/14.
    #[value(name = "vit-s14")]
    #[serde(rename = "vit-s14")]
    VitS14,
}

impl std::fmt::Display for EmbedModelArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EmbedModelArg::Resnet18 => "resnet18",
            EmbedModelArg::VitS14 => "vit-s14",
        })
    }
}

/// Flags of `gsr bench train`.
#[derive(Debug, Args)]
pub struct BenchTrainArgs {
    /// Training steps to time per policy.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Inference calls to time per policy.
    #[arg(long, default_value_t = 200)]
    pub calls: usize,
    /// Time only this policy [default: both].
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// Also time the Diffusion Policy at the paper's size (256 wide, 8 layers, 4 heads).
    #[arg(long)]
    pub paper_size: bool,
    /// Write the timings as JSON here (`python/gsr_bench/train_speed.py` reads them).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
}

/// Flags of `gsr bench sim`.
#[derive(Debug, Args)]
pub struct BenchSimArgs {
    /// Steps to time per task.
    #[arg(long, default_value_t = 200_000)]
    pub steps: usize,
}

/// Flags of `gsr bench weights`.
#[derive(Debug, Args)]
pub struct BenchWeightsArgs {
    /// Frames of synthetic data.
    #[arg(long, default_value_t = 200_000)]
    pub frames: usize,
    /// Feature dimension D.
    #[arg(long, default_value_t = 512)]
    pub dim: usize,
    /// Seed of the synthetic data.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How hesitant the synthetic operators are (>= 0): each step pauses with a
    /// further probability of 0.03 x this, pauses last up to 12 x (1 + this)
    /// frames, and the hand barely moves while paused (near-duplicate
    /// vertices). 0 is the plain mix.
    #[arg(long, default_value_t = 0.0)]
    pub hesitation: f64,
    /// Distinct object placements the episodes share (0: a fresh placement
    /// per episode). Few placements make dense data: many episodes pass
    /// through the same states, every goal state is repeated, and each vertex
    /// gets hundreds of augmented edges (2 at 200k frames: about 390 each).
    #[arg(long, default_value_t = 0)]
    pub placements: usize,
    /// Separate scenes the episodes rotate through (0 and 1: one scene), as data
    /// pooled from many labs or tasks: scenes share no states, so each scene is as
    /// dense as a dataset of frames / scenes frames. One scene of millions of frames
    /// puts ever more episodes through the same states, and its augmented edges grow
    /// with the square of the vertex count.
    #[arg(long, default_value_t = 0)]
    pub scenes: usize,
    /// Write the synthetic features to this new .npz block by block (never whole in
    /// memory) and compute the weights from it out of core, as `gsr weight
    /// --out-of-core` does; the stage table's peak memory is then the engine's own.
    /// The file is kept for further runs. Implies --no-gemm [default: in memory].
    #[arg(long, value_name = "FILE.npz")]
    pub out_of_core: Option<PathBuf>,
    /// With --out-of-core: store the features as float16 (half the file; the
    /// engine widens them to float32 exactly) [default: float32].
    #[arg(long, requires = "out_of_core")]
    pub half: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the raw GEMM comparison.
    #[arg(long)]
    pub no_gemm: bool,
    /// With `--knn approx` (or an `auto` that chose it): run the exact search
    /// on the same data too and print how close the approximate run came
    /// (neighbour recall, edge precision and recall, weight differences,
    /// Spearman correlation, time ratio).
    #[arg(long)]
    pub versus_exact: bool,
    /// Also time an incremental update (as `gsr weight --save-search` then
    /// `--update-search`): save the exact search of the episodes without the last
    /// FRACTION of them, update it with those, check that the weights equal the fresh
    /// run's and print both stage tables [default: off].
    #[arg(long, value_name = "FRACTION", conflicts_with = "out_of_core")]
    pub update_added: Option<f64>,
    /// Write the report as JSON here.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// GSR parameters.
    #[command(flatten)]
    pub gsr: GsrArgs,
}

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
}

fn parse_weights(s: &str) -> Result<WeightsArg, String> {
    match s {
        "none" => Ok(WeightsArg::None),
        "gsr" => Ok(WeightsArg::Gsr),
        "iql" => Ok(WeightsArg::Iql),
        f if f.ends_with(".parquet") => Ok(WeightsArg::File(PathBuf::from(f))),
        other => Err(format!(
            "'{other}' is not none, gsr, iql or a .parquet file"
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
    /// Frame weights: `none` (BC), `gsr`, `iql`, or a `.parquet` sidecar from `gsr weight`.
    /// With --encoder, `gsr` and `iql` weigh by camera-frame embeddings (through the
    /// embedding cache); the policy still sees --obs-keys.
    #[arg(long, default_value = "none", value_parser = parse_weights)]
    pub weights: WeightsArg,
    // --encoder, --image-keys: the features of --weights gsr or iql.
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
const JOB_FLAGS: [&str; 39] = [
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

/// Flags of `gsr demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// The built-in task.
    #[arg(long, value_enum, default_value = "pick-place")]
    pub task: TaskArg,
    /// Output directory to create (dataset, weights, checkpoints, results).
    #[arg(long, default_value = "gsr-demo")]
    pub out: PathBuf,
    /// Worse and better demos generated; training uses all worse and 20% of better
    /// (`worse_better20`), as in the paper.
    #[arg(long, default_value_t = 50)]
    pub demos: usize,
    /// Training seeds per method.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Evaluation rollouts per trained policy.
    #[arg(long, default_value_t = 50)]
    pub rollouts: usize,
    /// A small, fast run for smoke tests (fewer steps, demos and rollouts).
    #[arg(long)]
    pub quick: bool,
    /// Seed of the generated demos.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// From pixels: render the demos' front camera (agentview_image) at PX x PX; the
    /// policies see it and the task's proprioception only (pick-place: gripper; maze:
    /// vel), and GSR and IQL weigh by embeddings of its frames from the self-trained
    /// encoder (tcn). The minibatch defaults to 64 (256 with --policy-encoder).
    #[arg(long, value_name = "PX")]
    pub images: Option<usize>,
    /// With --images, the policies see the camera through this frozen encoder, as
    /// `gsr train --policy-encoder` (`tcn`, `resnet18=PATH`, `dinov2=PATH`) [default:
    /// none, encoders trained with the policy].
    #[arg(long, value_name = "ENCODER", requires = "images")]
    pub policy_encoder: Option<String>,
    /// Image encoders of the policies (with --images).
    #[command(flatten)]
    pub vision: VisionArgs,
    /// Training loop.
    #[command(flatten)]
    pub train: TrainLoopArgs,
    /// GSR parameters.
    #[command(flatten)]
    pub gsr: GsrArgs,
    /// IQL baseline parameters.
    #[command(flatten)]
    pub iql: IqlArgs,
}
