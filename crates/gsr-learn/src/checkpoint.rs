//! Checkpoints: a directory with `model.safetensors` (the network),
//! `config.json` (policy sizes, observation keys, normalisers, training
//! settings) and `train_log.json`, enough to rebuild the policy for
//! `gsr eval` and the Python module.

use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::normalize::MinMax;
use crate::policies::mlp::{MlpConfig, MlpPolicy};
use crate::train::{TrainConfig, TrainLog};

/// Format tag written into every `config.json`.
pub const FORMAT: &str = "gsr-checkpoint/1";

/// Everything needed to rebuild and run a trained policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// [`FORMAT`].
    pub format: String,
    /// The policy network.
    pub policy: MlpConfig,
    /// Observation keys, in the order they are concatenated.
    pub obs_keys: Vec<String>,
    /// Width of the concatenated observation.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Observation scaling.
    pub obs_norm: MinMax,
    /// Action scaling.
    pub action_norm: MinMax,
    /// How it was trained.
    pub train: TrainConfig,
    /// Which weights it was trained with (`none`, `gsr`, `iql` or a file).
    pub weights: String,
    /// The built-in task it was trained for, if any.
    pub task: Option<String>,
}

/// A trained policy and its configuration.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// Configuration.
    pub config: CheckpointConfig,
    /// The network (on the inference device).
    pub model: MlpPolicy,
}

fn fail(path: &Path, reason: impl ToString) -> LearnError {
    LearnError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

impl Checkpoint {
    /// Writes the checkpoint directory `dir` (atomically; `dir` must not exist).
    pub fn save(&self, dir: &Path, log: &TrainLog) -> Result<(), LearnError> {
        gsr_data::atomic::create_dir_atomically(dir, |tmp| {
            let mut store = SafetensorsStore::from_file(tmp.join("model.safetensors"));
            self.model
                .save_into(&mut store)
                .map_err(|e| format!("{e:?}"))?;
            let config = serde_json::to_string_pretty(&self.config).map_err(|e| e.to_string())?;
            std::fs::write(tmp.join("config.json"), config).map_err(|e| e.to_string())?;
            let log = serde_json::to_string(log).map_err(|e| e.to_string())?;
            std::fs::write(tmp.join("train_log.json"), log).map_err(|e| e.to_string())
        })
        .map_err(|e| fail(dir, e))
    }

    /// Reads a checkpoint directory.
    pub fn load(dir: &Path) -> Result<Self, LearnError> {
        let text = std::fs::read_to_string(dir.join("config.json"))
            .map_err(|e| fail(dir, format!("config.json: {e}")))?;
        let config: CheckpointConfig =
            serde_json::from_str(&text).map_err(|e| fail(dir, format!("config.json: {e}")))?;
        if config.format != FORMAT {
            return Err(fail(
                dir,
                format!("format '{}' is not {FORMAT}", config.format),
            ));
        }
        let device = Device::flex();
        let mut model = config
            .policy
            .init(config.obs_dim, config.action_dim, &device);
        let mut store = SafetensorsStore::from_file(dir.join("model.safetensors"));
        model
            .load_from(&mut store)
            .map_err(|e| fail(dir, format!("model.safetensors: {e:?}")))?;
        Ok(Self { config, model })
    }
}
