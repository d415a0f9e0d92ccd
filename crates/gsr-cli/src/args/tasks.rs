//! Flags of the built-in tasks' commands: `gsr gen`, `gsr eval`, `gsr demo`, `gsr plot-results`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::{GsrArgs, IqlArgs, TrainLoopArgs, VisionArgs};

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
    /// Camera rendering.
    #[command(flatten)]
    pub render: RenderArgs,
    /// Output: a robomimic HDF5 file (.hdf5), or with `--format lerobot` a new LeRobot
    /// v3.0 directory.
    #[arg(long)]
    pub out: PathBuf,
    /// What to write: `robomimic` (one .hdf5 with the subsets as filter keys, the step
    /// labels, `next_obs` as robomimic's trainer loads it and, with --images, the
    /// cameras) or `lerobot` (a LeRobot v3.0 directory that `LeRobotDataset` loads: the
    /// robot's own keys as `observation.state`, the others as
    /// `observation.environment_state`, with --images the cameras as features
    /// `observation.images.<camera>` (PNG `image` features, or mp4 videos with --video),
    /// success as `next.success`, a nominal 10 fps, the subsets in
    /// `meta/gsr_subsets.json`).
    #[arg(long, value_enum, default_value = "robomimic")]
    pub format: GenFormatArg,
    /// With `--format lerobot --images`: the cameras as mp4 `video` features, as LeRobot's
    /// recorder writes them (`videos/<feature>/chunk-000/file-000.mp4`, every episode one
    /// after the other; yuv420p, a key frame every 2 frames, quality 30; lossy), in this
    /// codec: `av1` (SVT-AV1, LeRobot's default; frames of at
    /// least 64 x 64; it prints its settings to stderr, `SVT_LOG=2` quiets it) or `h264`
    /// (x264, any even size) [default: PNG frames; `av1` when given without a value].
    #[arg(long, value_enum, value_name = "CODEC", num_args = 0..=1, default_missing_value = "av1", requires = "images")]
    pub video: Option<VideoCodecArg>,
    /// Worker threads (default: all cores). The file does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The codec of `gsr gen --video`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VideoCodecArg {
    /// AV1 (SVT-AV1).
    Av1,
    /// H.264 (x264).
    H264,
}

impl From<VideoCodecArg> for gsr_data::video::encode::VideoCodec {
    fn from(codec: VideoCodecArg) -> Self {
        match codec {
            VideoCodecArg::Av1 => Self::Av1,
            VideoCodecArg::H264 => Self::H264,
        }
    }
}

/// What `gsr gen` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GenFormatArg {
    /// robomimic HDF5.
    Robomimic,
    /// LeRobot v3.0 directory.
    Lerobot,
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
