//! Datasets of the built-in tasks: recording scripted operators into a
//! robomimic file (with the subsets of [`gsr_env::subsets`]), the
//! `env_args` that name the task inside the file, and the NP reference
//! times read back from it. `gsr gen`, `gsr demo` and `gsr eval` share it.

use std::path::Path;

use gsr_data::DatasetSource;
use gsr_data::lerobot::{LeRobotInfo, write_lerobot};
use gsr_data::open::Opened;
use gsr_data::robomimic::{DemoRecord, FinalObs, Robomimic, write_robomimic};
use gsr_data::video::encode::VideoCodec;
use gsr_env::{Camera, ReferenceTts, Skill};
use gsr_sim::generate::{Demo, filter_keys, generate};
use gsr_sim::{Task, TaskKind};
use ndarray::Array2;
use rayon::prelude::*;

use crate::error::{PipelineError, invalid};

/// The `type` in `env_args` that marks a file of a built-in task.
const ENV_TYPE: &str = "gsr-sim";

/// The `env_args` attribute of a generated file: names the built-in task.
pub fn env_args(kind: TaskKind, seed: u64) -> String {
    serde_json::json!({
        "env_name": kind.name(),
        "type": ENV_TYPE,
        "env_kwargs": {"seed": seed},
    })
    .to_string()
}

/// The built-in task a dataset was generated for (from its `env_args`), if any.
pub fn task_of(opened: &Opened) -> Option<String> {
    let Opened::Robomimic(r) = opened else {
        return None;
    };
    let args: serde_json::Value = serde_json::from_str(r.env_args.as_deref()?).ok()?;
    (args["type"] == ENV_TYPE)
        .then(|| args["env_name"].as_str().map(str::to_string))
        .flatten()
}

/// The camera frames `gsr gen --images` records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageSpec {
    /// Side of the square frames, in pixels.
    pub size: usize,
    /// The cameras, each stored under its [`Camera::image_key`].
    pub cameras: Vec<Camera>,
}

impl ImageSpec {
    /// The front view alone at `size` pixels (robomimic's `agentview_image`).
    pub fn agentview(size: usize) -> Self {
        Self {
            size,
            cameras: vec![Camera::Agentview],
        }
    }
}

/// Renders each state of a recorded demo by every camera of `images` (one
/// `frames + 1 x size x size x 3` array per camera: the state before each
/// action, then the one after the last) by replaying its actions from its
/// seed; the replay must reproduce the recorded observations exactly (the
/// tasks are deterministic), so the frames show the states the low-dim keys
/// describe.
pub fn render_demo(
    kind: TaskKind,
    demo: &Demo,
    images: &ImageSpec,
) -> Result<Vec<ndarray::Array4<u8>>, PipelineError> {
    let size = images.size;
    let mut env = Task(kind).env();
    let mut obs = env.reset(demo.seed);
    let ep = &demo.episode;
    let steps = ep.actions.len();
    let mut frames =
        vec![ndarray::Array4::<u8>::zeros((steps + 1, size, size, 3)); images.cameras.len()];
    for t in 0..=steps {
        if ep.observations.get(t) != Some(&obs) {
            return invalid(format!(
                "replaying the {} demo of seed {} left its recording at frame {t}",
                demo.skill.name(),
                demo.seed
            ));
        }
        for (camera, frames) in images.cameras.iter().zip(&mut frames) {
            let image = env.render(*camera, size);
            frames.slice_mut(ndarray::s![t, .., .., ..]).assign(
                &ndarray::ArrayView3::from_shape((size, size, 3), &image).expect("size x size x 3"),
            );
        }
        if let Some(action) = ep.actions.get(t) {
            obs = env.step(action).obs;
        }
    }
    Ok(frames)
}

/// Converts a recorded rollout into a robomimic demo (one frame per action).
pub fn record(demo: &Demo) -> DemoRecord {
    let ep = &demo.episode;
    let frames = ep.actions.len();
    let obs = ep.observations[0]
        .keys
        .iter()
        .enumerate()
        .map(|(k, (name, first))| {
            let values = Array2::from_shape_fn((frames, first.len()), |(t, j)| {
                ep.observations[t].keys[k].1[j]
            });
            (name.to_string(), values)
        })
        .collect();
    let final_obs = ep.observations.get(frames).map(|last| FinalObs {
        obs: last
            .keys
            .iter()
            .map(|(name, values)| (name.to_string(), values.clone()))
            .collect(),
        images: Vec::new(),
    });
    let dim = ep.actions[0].len();
    let mut rewards = vec![0.0; frames];
    let mut dones = vec![0; frames];
    if ep.success {
        rewards[frames - 1] = 1.0;
    }
    dones[frames - 1] = 1;
    DemoRecord {
        obs,
        images: Vec::new(),
        actions: Array2::from_shape_fn((frames, dim), |(t, j)| ep.actions[t][j]),
        rewards,
        dones,
        success: ep.success,
        operator: demo.skill.name().to_string(),
        seed: demo.seed,
        step_labels: ep
            .labels
            .as_ref()
            .map(|labels| labels.iter().map(|&l| l as u8).collect()),
        final_obs,
    }
}

/// Records `operators` (skill, successful demos) on `kind` from `seed` and
/// writes the robomimic file `out` (atomically) with the subsets as filter
/// keys; with `images`, also the frames of its cameras
/// (`obs/agentview_image`, `obs/robot0_eye_in_hand_image`). Returns the
/// demos.
pub fn generate_dataset(
    kind: TaskKind,
    operators: &[(Skill, usize)],
    seed: u64,
    keep_failed: bool,
    images: Option<&ImageSpec>,
    out: &Path,
) -> Result<Vec<Demo>, PipelineError> {
    let (demos, records) = recorded(kind, operators, seed, keep_failed, images)?;
    write_robomimic(out, &records, &filter_keys(&demos), &env_args(kind, seed))?;
    Ok(demos)
}

/// The frame rate written for the built-in tasks, which have no clock of
/// their own: LeRobot's `timestamp` is `frame_index / BUILTIN_FPS`.
pub const BUILTIN_FPS: u32 = 10;

/// [`generate_dataset`] as a LeRobot v3.0 directory `out` (created
/// atomically): the task's proprioceptive keys as `observation.state`, the
/// others as `observation.environment_state`, the `images` cameras as
/// features `observation.images.<camera>` (mp4 `video` features in the
/// codec `video`, else PNG `image` features), the subsets in
/// `meta/gsr_subsets.json` ([`gsr_data::lerobot::write_lerobot`]).
pub fn generate_lerobot(
    kind: TaskKind,
    operators: &[(Skill, usize)],
    seed: u64,
    keep_failed: bool,
    images: Option<&ImageSpec>,
    video: Option<VideoCodec>,
    out: &Path,
) -> Result<Vec<Demo>, PipelineError> {
    let (demos, records) = recorded(kind, operators, seed, keep_failed, images)?;
    let info = LeRobotInfo {
        fps: BUILTIN_FPS,
        task: format!("gsr built-in task {}", kind.name()),
        robot_type: Some(format!("gsr-{}", kind.name())),
        proprio_keys: kind.proprio_keys().iter().map(|k| k.to_string()).collect(),
        video,
    };
    write_lerobot(out, &records, &filter_keys(&demos), &info)?;
    Ok(demos)
}

/// The demos of [`generate_dataset`] and their records, checked and rendered.
fn recorded(
    kind: TaskKind,
    operators: &[(Skill, usize)],
    seed: u64,
    keep_failed: bool,
    images: Option<&ImageSpec>,
) -> Result<(Vec<Demo>, Vec<DemoRecord>), PipelineError> {
    if operators.iter().all(|&(_, n)| n == 0) {
        return invalid("the operators are asked for no demonstrations");
    }
    if let Some(images) = images {
        if !(8..=512).contains(&images.size) {
            return invalid("image size must be 8..=512 pixels");
        }
        let distinct: std::collections::HashSet<_> = images.cameras.iter().collect();
        if images.cameras.is_empty() || distinct.len() < images.cameras.len() {
            return invalid("name each camera once, and at least one");
        }
    }
    let demos = generate(Task(kind), operators, seed, keep_failed)?;
    let records = demos
        .par_iter()
        .map(|demo| {
            let mut r = record(demo);
            if let Some(images) = images {
                let frames = render_demo(kind, demo, images)?;
                let steps = r.actions.nrows();
                for (camera, frames) in images.cameras.iter().zip(frames) {
                    let key = camera.image_key().to_string();
                    if let Some(last) = r.final_obs.as_mut() {
                        let after = frames.index_axis(ndarray::Axis(0), steps).to_owned();
                        last.images.push((key.clone(), after));
                    }
                    // The states before each action, in place (no copy).
                    r.images
                        .push((key, frames.slice_move(ndarray::s![..steps, .., .., ..])));
                }
            }
            Ok(r)
        })
        .collect::<Result<Vec<DemoRecord>, PipelineError>>()?;
    Ok((demos, records))
}

/// Mean length of the successful demos of `skill` in a robomimic file
/// whose demos carry an `operator` attribute.
pub fn dataset_tts(data: &Robomimic, skill: Skill) -> Option<f64> {
    let lens: Vec<f64> = data
        .episodes()
        .iter()
        .filter(|e| e.operator.as_deref() == Some(skill.name()) && e.success != Some(false))
        .map(|e| e.frames as f64)
        .collect();
    (!lens.is_empty()).then(|| lens.iter().sum::<f64>() / lens.len() as f64)
}

/// The NP reference times of a dataset with worse and better operators.
pub fn reference_tts(path: &Path) -> Result<ReferenceTts, PipelineError> {
    let data = Robomimic::open(path)?;
    match (
        dataset_tts(&data, Skill::Worse),
        dataset_tts(&data, Skill::Better),
    ) {
        (Some(worse), Some(better)) => Ok(ReferenceTts { worse, better }),
        _ => invalid(format!(
            "{}: needs successful demos of both the worse and the better operator (attribute `operator`) for NP",
            path.display()
        )),
    }
}
