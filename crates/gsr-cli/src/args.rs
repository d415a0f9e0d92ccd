//! Command-line flags. Defaults come from the library types (never restated).

mod embed;
mod rank;
mod results;
mod study;
mod sweep;
mod tasks;
mod train;
mod weigh;

pub use embed::EmbedArgs;
pub use rank::RankArgs;
pub use results::{BenchmarkArgs, DocsArgs, MergeArgs, ResultsCommand, TableArgs};
pub use study::StudyArgs;
pub use sweep::SweepArgs;
pub use tasks::{DemoArgs, EvalArgs, GenArgs, GenFormatArg, PlotArgs, RenderArgs, TaskArg};
pub use train::{IqlArgs, PolicyArg, TrainArgs, TrainLoopArgs, VisionArgs};
pub use weigh::{
    DatasetArgs, EmbedCacheArgs, FrameFeatureArgs, ReportArgs, WeightArgs, WorkerArgs,
};

use clap::{Args, Parser, Subcommand, ValueEnum};
use gsr_core::{Alpha, Beta2, EdgeSearch, FailedEpisodes, GsrParams, KnnMethod, Normalize};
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
    /// Developer benchmarks on data they make themselves: runs the `gsr-bench`
    /// binary (beside `gsr` once built with `cargo build --release -p gsr-bench`, or
    /// named by GSR_BENCH) with the arguments; `gsr bench --help` lists them.
    #[command(disable_help_flag = true)]
    Bench {
        /// The benchmark and its flags, handed to `gsr-bench` as they are.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
}

/// The GSR parameters besides alpha and the betas: those that fix the neighbour
/// search (docs/definition.md §1, §3, §7), the worth of failed episodes and
/// the hindsight of the values (§6).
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
    /// a minute and 3x longer, about a million vertices and more, and the
    /// approximate run's edge list, estimated from sampled balls, fits in half
    /// the memory; dense data runs exact).
    #[arg(long, default_value_t = KnnMethod::Exact)]
    pub knn: KnnMethod,
    /// What failed episodes (success = false) are worth: `exclude` (none of their
    /// transitions has a value: they weigh 0 and hand their unit to successful
    /// neighbours) or `reach` (valued by the graph like any other, only their last
    /// vertex has no value: the definition's, with alpha 1 the paper's settings). The
    /// same on data without failed episodes.
    #[arg(long, default_value_t = GsrParams::default().failed)]
    pub failed: FailedEpisodes,
    /// h, from 0 to 1: how much of the waste a demo's own continuation shows is
    /// charged to its transitions' values, Q = -1 - d(next) - h (R(next) - d(next)),
    /// with R the hops along the demo to its end (and on from there). 0 is the
    /// definition's and the paper's value, the best continuation the graph finds
    /// (docs/definition.md §6); the default 0.5, with `--beta2 auto`, is what the
    /// held-out benchmark preferred (docs/studies.md).
    #[arg(long, default_value_t = GsrParams::default().hindsight)]
    pub hindsight: f64,
    /// The effective share `--beta2 auto` aims at, above 0 and at most 1 [default:
    /// 0.4]. Lower shares put the weight on fewer frames: at the default hindsight 0.3
    /// gained more than 0.4 on all three halves of the built-in benchmark, and on
    /// robosuite it cost successes where the better demos alone do not cover the task
    /// (Square) and speed on Can (docs/studies.md). Only for `--beta2 auto` settings.
    #[arg(long, value_name = "SHARE")]
    pub auto_share: Option<f64>,
    /// How the augmented edges reach the graph search; the weights are the same
    /// bit for bit. `listed`: every edge is found and kept (8 bytes per edge,
    /// twice while the graph is built; what the report page, the degree cap and
    /// `--alpha auto` need). `layered`: the edges are tested as the
    /// breadth-first search reaches them and only counted, so a dense graph
    /// (thousands of edges per vertex) needs no memory for them; exact search,
    /// fixed alpha, no degree cap. `auto`: layered where it applies, listed
    /// otherwise and for a report page.
    #[arg(long, default_value_t = GsrParams::default().edges)]
    pub edges: EdgeSearch,
    /// Still frames weigh 0, beyond the paper: a frame whose step to the next frame of
    /// its demo, in the features, is below Q times the median step of the frames of its
    /// vertex's K retrieval neighbours, the pace of the states near it (Q above 0, at
    /// most 1). Pauses are such frames; retries and failed attempts move and keep their
    /// weight (docs/definition.md, "Still frames"). The default 0.25 passed the
    /// benchmark's held-out half and its robosuite recordings (docs/studies.md); `off`
    /// weighs every frame as the graph does (the paper's weights).
    #[arg(long, value_name = "Q|off", default_value_t = StillArg(GsrParams::default().still))]
    pub still: StillArg,
}

/// `--still`: a threshold, or `off` for none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillArg(pub Option<f64>);

impl std::fmt::Display for StillArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(q) => write!(f, "{q}"),
            None => f.write_str("off"),
        }
    }
}

impl std::str::FromStr for StillArg {
    type Err = String;

    /// `off`, or a number ([`gsr_core::parse_still`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        gsr_core::parse_still(s).map(StillArg)
    }
}

impl SearchArgs {
    /// The library parameters with these search settings and the given alpha and
    /// betas. `--auto-share` is kept whatever beta2 is: a grid's settings take it
    /// where their beta2 is `auto` ([`GsrParams::at`]; [`GsrParams::validate_grid`]
    /// refuses a grid where none is), and a single run with a fixed beta2 is
    /// refused by [`GsrParams::validate`].
    pub fn params(&self, alpha: Alpha, beta1: f64, beta2: Beta2) -> GsrParams {
        GsrParams {
            auto_share: self.auto_share,
            stride: self.stride,
            tol_neighbors: self.tol_neighbors,
            neighbors: self.neighbors,
            alpha,
            beta1,
            beta2,
            max_aug_degree: self.max_aug_degree,
            knn: self.knn,
            failed: self.failed,
            hindsight: self.hindsight,
            edges: self.edges,
            still: self.still.0,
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
    /// beta2: value temperature; larger values favour vertices closer to the goal (the
    /// paper's is 1). Or `auto`, the default: the beta2 whose frame weights have an
    /// effective share, (sum w)^2 / (frames x sum w^2), of 40%, found by bisection over
    /// 0..64 on the retrieval step (rounded to three digits; the report records the
    /// choice and the curve; `--auto-share` sets another share).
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

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every flag of `command` that changes its job conflicts with
    /// `--config` (else a flag beside a job file would be ignored); the
    /// others, `runs_the_job`, say how the job runs or what the command does.
    fn every_job_flag_conflicts_with_a_job_file(
        command: &str,
        job_flags: &[&str],
        runs_the_job: &[&str],
    ) {
        let cli = super::Cli::command();
        let sub = cli.find_subcommand(command).expect(command);
        for arg in sub.get_arguments() {
            let id = arg.get_id().as_str();
            assert!(
                job_flags.contains(&id) || runs_the_job.contains(&id),
                "gsr {command} --{id} is neither a job flag nor a run flag"
            );
        }
    }

    #[test]
    fn every_job_flag_of_weight_conflicts_with_a_job_file() {
        every_job_flag_conflicts_with_a_job_file(
            "weight",
            &super::weigh::WEIGH_JOB_FLAGS,
            &[
                "config",
                "print_config",
                "threads",
                "memory",
                "embed_cache",
                "no_embed_cache",
                "verbose",
                "help",
            ],
        );
    }

    #[test]
    fn every_job_flag_of_train_conflicts_with_a_job_file() {
        every_job_flag_conflicts_with_a_job_file(
            "train",
            &super::train::JOB_FLAGS,
            &[
                "config",
                "print_config",
                "out",
                "threads",
                "verbose",
                "help",
            ],
        );
    }
}
