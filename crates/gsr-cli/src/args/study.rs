//! Flags of `gsr study`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use gsr_core::{Alpha, Beta2, DEFAULT_ALPHA, GsrParams};

use super::{FrameFeatureArgs, RenderArgs, SearchArgs, TaskArg, TrainLoopArgs};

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
    /// Also train BC weighted by the scripted operators' step labels (method `labels`:
    /// every wasted step and failed episode weighs 0), what a perfect ranking of the
    /// recorded waste reaches with the same trainer [default: off].
    #[arg(long)]
    pub labels: bool,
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
