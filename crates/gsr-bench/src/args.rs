//! Flags of `gsr-bench` (run as `gsr bench` too). The GSR parameter flags
//! and the policy names are `gsr`'s own ([`gsr_cli::args`]).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use gsr_cli::args::{GsrArgs, PolicyArg};

/// gsr's developer benchmarks, on data they make themselves (`gsr bench ...`
/// runs this binary): the weighting's stages, the simulators, the policies
/// and the encoders' networks.
#[derive(Debug, Parser)]
#[command(name = "gsr-bench", version, about, long_about = None)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Which benchmark.
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// The benchmarks.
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
