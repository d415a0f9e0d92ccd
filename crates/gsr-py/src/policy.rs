//! `gsr.Policy`: a checkpoint acting inside any Python simulator, with its
//! observations assembled and checked by the checkpoint's layout.

use std::path::PathBuf;

use gsr_env::{Image, ImageKey};
use gsr_learn::{Agent, Checkpoint};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{json_to_py, value_error};

/// A policy trained by `gsr train` / `gsr.train`, acting as `gsr eval` runs
/// it: it keeps the observation history and executes action chunks, with
/// actions clipped to the range of its training actions.
#[pyclass(module = "gsr._gsr")]
pub struct Policy {
    agent: Agent,
}

/// A numpy-convertible value as flat float32 values.
pub(crate) fn flat_f32<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<Vec<f32>> {
    let arr = py
        .import("numpy")?
        .call_method1("asarray", (v, "float32"))
        .map_err(|_| value_error(format!("{what} is not numeric")))?
        .call_method0("ravel")?;
    arr.extract::<PyReadonlyArray1<'py, f32>>()
        .map(|a| a.as_array().to_vec())
        .map_err(|_| value_error(format!("{what} is not numeric")))
}

/// A camera frame given for `key`: a uint8 array `height x width x channels`.
fn frame<'py>(v: &Bound<'py, PyAny>, key: &ImageKey) -> PyResult<Image> {
    let what = format!("image '{}'", key.name);
    let arr = v.extract::<PyReadonlyArray3<'py, u8>>().map_err(|_| {
        value_error(format!(
            "{what} must be a uint8 array of height x width x channels ({}x{}x{})",
            key.height, key.width, key.channels
        ))
    })?;
    let [height, width, channels]: [usize; 3] = arr.shape().try_into().expect("3-d");
    Ok(Image {
        height,
        width,
        channels,
        pixels: arr.as_array().iter().copied().collect(),
    })
}

#[pymethods]
impl Policy {
    /// Loads a checkpoint directory.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let checkpoint = py.detach(|| Checkpoint::load(&path)).map_err(value_error)?;
        Ok(Self {
            agent: Agent::new(checkpoint),
        })
    }

    /// Starts an episode: clears the history and the queued actions and
    /// reseeds the sampling noise (Diffusion Policy).
    #[pyo3(signature = (seed=0))]
    fn reset(&mut self, seed: u64) {
        gsr_env::Policy::reset(&mut self.agent, seed);
    }

    /// The next action (float32, `action_dim`) for one observation: a dict
    /// with every key of `obs_keys` (arrays of the training widths, flattened
    /// and concatenated in that order) and of `image_keys` (uint8 frames,
    /// height x width x channels, as robomimic stores them), or, for a policy
    /// that sees no camera, one flat array of `obs_dim` values.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let config = &self.agent.checkpoint().config;
        let layout = &config.obs_layout;
        let mut images = Vec::with_capacity(config.image_keys.len());
        let x = if let Ok(dict) = obs.cast::<PyDict>() {
            for key in &config.image_keys {
                match dict.get_item(&key.name)? {
                    Some(v) => images.push(frame(&v, key)?),
                    None => {
                        return Err(value_error(format!(
                            "observation has no image '{}' (the policy sees {})",
                            key.name,
                            self.image_keys().join(", ")
                        )));
                    }
                }
            }
            let mut values = Vec::with_capacity(layout.keys.len());
            for key in &layout.keys {
                values.push(match dict.get_item(&key.name)? {
                    Some(v) => Some(flat_f32(py, &v, &format!("observation '{}'", key.name))?),
                    None => None,
                });
            }
            let mut by_key = values.iter();
            let available = || {
                dict.keys()
                    .iter()
                    .map(|k| k.str().map(|s| s.to_string()).unwrap_or_default())
                    .collect()
            };
            layout
                .assemble(|_| by_key.next().and_then(|v| v.as_ref()), available)
                .map_err(value_error)?
        } else if !config.image_keys.is_empty() {
            return Err(value_error(format!(
                "the policy sees cameras ({}): give the observation as a dict",
                self.image_keys().join(", ")
            )));
        } else {
            flat_f32(py, obs, "observation")?
        };
        let agent = &mut self.agent;
        let frames: Vec<&Image> = images.iter().collect();
        let action = py
            .detach(|| agent.act_flat(x, &frames))
            .map_err(value_error)?;
        Ok(action.into_pyarray(py))
    }

    /// Image keys the policy sees, in order (empty for a low-dim policy).
    #[getter]
    fn image_keys(&self) -> Vec<String> {
        self.agent
            .checkpoint()
            .config
            .image_keys
            .iter()
            .map(|k| k.name.clone())
            .collect()
    }

    /// Observation keys, in the order they are concatenated.
    #[getter]
    fn obs_keys(&self) -> Vec<String> {
        self.agent.checkpoint().config.obs_layout.names()
    }

    /// Width of the concatenated observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.agent.checkpoint().config.obs_dim
    }

    /// Action width.
    #[getter]
    fn action_dim(&self) -> usize {
        self.agent.checkpoint().config.action_dim
    }

    /// The checkpoint's `config.json` as a dict (its `job` repeats the run).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.agent.checkpoint().config).map_err(value_error)?;
        json_to_py(py, &text)
    }

    fn __repr__(&self) -> String {
        let c = &self.agent.checkpoint().config;
        format!(
            "Policy({}, obs {} -> action {}, weights {})",
            c.policy.kind(),
            c.obs_dim,
            c.action_dim,
            c.weights
        )
    }
}
