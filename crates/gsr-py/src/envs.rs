//! The built-in tasks as Python environments (`gsr.TaskEnv`, wrapped as
//! Gymnasium environments by `gsr.envs`), the evaluation seeds of `gsr
//! eval`, and the scores of rollouts run in Python, computed by the same
//! code as `gsr eval` (SR, TTS, NP).

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

use gsr_env::{Camera, Env, Observation, clip_action};
use gsr_pipeline::builtin::reference_tts;
use gsr_pipeline::evaluate::Scores;
use gsr_sim::EvalSummary;
use gsr_sim::{Task, TaskKind};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::policy::flat_f32;
use crate::{json_to_py, value_error};

/// The built-in task `name`, or an error naming the choices.
fn task_kind(name: &str) -> PyResult<TaskKind> {
    TaskKind::from_name(name)
        .ok_or_else(|| value_error(format!("task '{name}' is not maze or pick-place")))
}

/// One built-in task: reset from a seed, step with an action, render its
/// cameras. Observations are dicts of float32 arrays under the dataset's
/// keys (`gsr gen`), with the camera frames (uint8, height x width x 3,
/// under `agentview_image` / `robot0_eye_in_hand_image`) when
/// `image_size` is given.
#[pyclass(module = "gsr._gsr", name = "TaskEnv")]
pub struct TaskEnv {
    kind: TaskKind,
    /// Behind a lock only because Python objects may be shared by threads.
    env: Mutex<Box<dyn Env>>,
    image_size: Option<usize>,
    cameras: Vec<Camera>,
}

impl TaskEnv {
    fn env(&self) -> MutexGuard<'_, Box<dyn Env>> {
        self.env
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn observation<'py>(&self, py: Python<'py>, obs: Observation) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for (key, values) in obs.keys {
            dict.set_item(key, values.into_pyarray(py))?;
        }
        if let Some(size) = self.image_size {
            for &camera in &self.cameras {
                dict.set_item(camera.image_key(), self.frame(py, camera, size)?)?;
            }
        }
        Ok(dict)
    }

    fn frame<'py>(
        &self,
        py: Python<'py>,
        camera: Camera,
        size: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let pixels = self.env().render(camera, size);
        Array3::from_shape_vec((size, size, 3), pixels)
            .map(|a| a.into_pyarray(py))
            .map_err(value_error)
    }
}

/// A camera named as `gsr gen --cameras` names it.
fn camera(name: &str) -> PyResult<Camera> {
    Camera::ALL
        .into_iter()
        .find(|c| c.name() == name || c.image_key() == name)
        .ok_or_else(|| value_error(format!("camera '{name}' is not agentview or eye_in_hand")))
}

#[pymethods]
impl TaskEnv {
    /// `task`: `"pick-place"` or `"maze"`; `image_size`: render the
    /// `cameras` (default `["agentview"]`) into every observation at this
    /// size (default: no frames).
    #[new]
    #[pyo3(signature = (task, *, image_size=None, cameras=None))]
    fn new(task: &str, image_size: Option<usize>, cameras: Option<Vec<String>>) -> PyResult<Self> {
        let kind = task_kind(task)?;
        if image_size == Some(0) {
            return Err(value_error("image_size must be at least 1"));
        }
        if cameras.is_some() && image_size.is_none() {
            return Err(value_error(
                "cameras are rendered at an image_size; give one",
            ));
        }
        let cameras = match cameras {
            Some(names) => names.iter().map(|n| camera(n)).collect::<PyResult<_>>()?,
            None => vec![Camera::Agentview],
        };
        Ok(Self {
            kind,
            env: Mutex::new(Task(kind).env()),
            image_size,
            cameras,
        })
    }

    /// Starts an episode from the initial state drawn from `seed` (as `gsr
    /// eval`'s rollouts do) and returns its first observation.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyDict>> {
        let obs = self.env().reset(seed);
        self.observation(py, obs)
    }

    /// Applies `action` (`action_dim` numbers, each clipped to [-1, 1], NaN
    /// as 0, as every rollout does) for one step; returns the observation
    /// and whether the task is solved.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyDict>, bool)> {
        let action = flat_f32(py, action, "action")?;
        let action_dim = self.action_dim();
        if action.len() != action_dim {
            return Err(value_error(format!(
                "the action has {} values; {} takes {}",
                action.len(),
                self.kind.name(),
                action_dim
            )));
        }
        let step = self.env().step(&clip_action(&action));
        Ok((self.observation(py, step.obs)?, step.success))
    }

    /// The current state seen by `camera` at `size` x `size` (uint8 RGB).
    #[pyo3(signature = (camera="agentview", size=84))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        camera: &str,
        size: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if size == 0 {
            return Err(value_error("size must be at least 1"));
        }
        self.frame(py, self::camera(camera)?, size)
    }

    /// The task's name.
    #[getter]
    fn task(&self) -> &'static str {
        self.kind.name()
    }

    /// Action components.
    #[getter]
    fn action_dim(&self) -> usize {
        self.env().action_dim()
    }

    /// Step limit of an episode.
    #[getter]
    fn horizon(&self) -> usize {
        self.env().horizon()
    }

    /// The image keys rendered into each observation (empty without
    /// `image_size`).
    #[getter]
    fn image_keys(&self) -> Vec<&'static str> {
        match self.image_size {
            Some(_) => self.cameras.iter().map(|c| c.image_key()).collect(),
            None => Vec::new(),
        }
    }

    /// The frame size of the rendered cameras, if any.
    #[getter]
    fn image_size(&self) -> Option<usize> {
        self.image_size
    }
}

/// The `n` evaluation seeds `gsr eval --seed base` rolls out on, in order.
#[pyfunction]
#[pyo3(signature = (n, base=0))]
fn eval_seeds(n: usize, base: u64) -> Vec<u64> {
    gsr_sim::generate::eval_seeds(base, n)
}

/// Scores rollouts run in Python as `gsr eval` scores its own: `success`
/// and `steps` (steps to success, or to the horizon) per rollout; NP against
/// the operators of `dataset` (a `gsr gen` file) when given. Returns the
/// dict `gsr.evaluate` returns.
#[pyfunction]
#[pyo3(signature = (task, success, steps, *, dataset=None))]
fn score_rollouts<'py>(
    py: Python<'py>,
    task: &str,
    success: Vec<bool>,
    steps: Vec<usize>,
    dataset: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let kind = task_kind(task)?;
    if success.len() != steps.len() || success.is_empty() {
        return Err(value_error(format!(
            "{} success flags and {} step counts: give one of each per rollout, at least one",
            success.len(),
            steps.len()
        )));
    }
    let reference = dataset
        .as_deref()
        .map(reference_tts)
        .transpose()
        .map_err(value_error)?;
    let summary = EvalSummary::of_outcomes(success.into_iter().zip(steps));
    let scores = Scores::summarised(kind, summary, reference);
    json_to_py(py, &serde_json::to_string(&scores).map_err(value_error)?)
}

/// Adds the environments and the scoring.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<TaskEnv>()?;
    m.add_function(wrap_pyfunction!(eval_seeds, m)?)?;
    m.add_function(wrap_pyfunction!(score_rollouts, m)?)
}
