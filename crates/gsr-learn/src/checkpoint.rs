//! Checkpoints: a directory with `model.safetensors` (the network),
//! `config.json` (policy sizes, observation layout, normalisers, training
//! settings and the job that made it) and `train_log.json` (the loss curve),
//! enough to rebuild the policy for `gsr eval` and the Python module.
//!
//! The same training writes the same bytes: the safetensors header carries
//! one fixed metadata entry, JSON maps are ordered, and wall-clock times are
//! reported but not stored. Files get a plain file's permissions.

use std::path::Path;

use gsr_env::{ImageKey, ObsLayout};
use serde::{Deserialize, Serialize};

use crate::data::{DemoSet, Samples};
use crate::error::LearnError;
use crate::normalize::MinMax;
use crate::policies::{PolicyConfig, PolicyNet};
use crate::train::{TrainConfig, TrainLog, train};
use crate::vision::frozen::{FrozenCamera, FrozenCameras};

/// Format tag written into every `config.json`.
pub const FORMAT: &str = "gsr-checkpoint/4";

/// Everything needed to rebuild and run a trained policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// [`FORMAT`].
    pub format: String,
    /// The policy: horizons and network.
    pub policy: PolicyConfig,
    /// Observation keys and widths, in the order they are concatenated.
    pub obs_layout: ObsLayout,
    /// Width of the observation the network sees: the layout's width, then
    /// the embeddings of the `frozen` cameras.
    pub obs_dim: usize,
    /// The cameras the policy sees, with their frame sizes (none for a
    /// low-dim policy); the crop and scaling are in `policy.vision`, or
    /// `frozen` says which encoder embeds each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub image_keys: Vec<ImageKey>,
    /// Cameras seen through frozen encoders (all of `image_keys`, in order,
    /// or none): each frame's embedding follows the layout's values.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub frozen: Vec<FrozenCamera>,
    /// Action width.
    pub action_dim: usize,
    /// Observation scaling.
    pub obs_norm: MinMax,
    /// Action scaling; its range is also where actions are clipped when
    /// acting (the range seen in training, as robomimic clips).
    pub action_norm: MinMax,
    /// How it was trained.
    pub train: TrainConfig,
    /// Which weights it was trained with (`none`, `gsr`, `iql` or a file).
    pub weights: String,
    /// The alpha GSR's automatic choice settled on, when the weights asked
    /// for `alpha: auto` (the job keeps `auto`, so that it repeats the choice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha_used: Option<f64>,
    /// The beta2 GSR's automatic choice settled on, when the weights asked
    /// for `beta2: auto`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta2_used: Option<f64>,
    /// The built-in task it was trained for, if any.
    pub task: Option<String>,
    /// The job that made it (`gsr train --config` repeats it), when known.
    #[serde(default)]
    pub job: Option<serde_json::Value>,
}

impl CheckpointConfig {
    /// Checks that the sizes agree with each other, so that a hand-edited or
    /// damaged `config.json` is refused by name instead of failing later.
    pub fn check(&self) -> Result<(), String> {
        let embedded: usize = self.frozen.iter().map(|c| c.dim).sum();
        if self.obs_layout.width() + embedded != self.obs_dim {
            return Err(format!(
                "obs_dim {} is not the width {} of obs_layout ({}){}",
                self.obs_dim,
                self.obs_layout.width(),
                self.obs_layout.describe(),
                if embedded > 0 {
                    format!(" plus the {embedded} values of the frozen cameras")
                } else {
                    String::new()
                }
            ));
        }
        if self.action_dim == 0 {
            return Err("action_dim must be at least 1".into());
        }
        if !self.frozen.is_empty() {
            let frozen: Vec<&str> = self.frozen.iter().map(|c| c.key.as_str()).collect();
            let keys: Vec<&str> = self.image_keys.iter().map(|k| k.name.as_str()).collect();
            if frozen != keys {
                return Err(format!(
                    "the frozen cameras ({}) are not the image_keys ({})",
                    frozen.join(", "),
                    keys.join(", ")
                ));
            }
        }
        self.policy
            .check_inputs(self.obs_dim, self.network_cameras())?;
        for (what, norm, dim) in [
            ("obs_norm", &self.obs_norm, self.obs_dim),
            ("action_norm", &self.action_norm, self.action_dim),
        ] {
            norm.check(dim).map_err(|e| format!("{what}: {e}"))?;
        }
        Ok(())
    }

    /// The cameras the network itself encodes: none when frozen encoders
    /// embed them before it.
    pub fn network_cameras(&self) -> &[ImageKey] {
        if self.frozen.is_empty() {
            &self.image_keys
        } else {
            &[]
        }
    }
}

/// A trained policy and its configuration.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// Configuration.
    pub config: CheckpointConfig,
    /// The network (on the inference device).
    pub model: PolicyNet,
    /// The encoders of the frozen cameras, if any.
    pub frozen: Option<FrozenCameras>,
}

/// Where a policy's training data came from, recorded in its checkpoint.
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// Observation keys and widths, in the order they are concatenated.
    pub obs_layout: ObsLayout,
    /// Which weights (`none`, `gsr`, `iql` or a file).
    pub weights: String,
    /// The alpha that `alpha: auto` chose for GSR weights.
    pub alpha_used: Option<f64>,
    /// The beta2 that `beta2: auto` chose for GSR weights.
    pub beta2_used: Option<f64>,
    /// The built-in task, if any.
    pub task: Option<String>,
    /// The job that made it, as JSON.
    pub job: Option<serde_json::Value>,
    /// The frozen encoders whose embeddings end each observation row.
    pub frozen: Option<FrozenCameras>,
}

fn fail(path: &Path, reason: impl ToString) -> LearnError {
    LearnError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

impl Checkpoint {
    /// Trains `policy` on `demos` with one weight per frame: fits the
    /// [-1, 1] normalisers of observations and actions, builds the samples,
    /// runs [`train`] and bundles the result with everything `load` needs.
    pub fn train(
        demos: &DemoSet,
        weights: &[f32],
        policy: &PolicyConfig,
        config: &TrainConfig,
        about: Provenance,
        on_step: impl FnMut(usize, f32) -> std::ops::ControlFlow<()>,
    ) -> Result<(Self, TrainLog), LearnError> {
        demos.validate()?;
        config.validate()?;
        let rows = || demos.episodes.iter();
        let (obs_dim, action_dim) = (demos.obs_dim(), demos.action_dim());
        let embedded = about.frozen.as_ref().map_or(0, FrozenCameras::width);
        if about.obs_layout.width() + embedded != obs_dim {
            return Err(LearnError::Data(format!(
                "observations have {obs_dim} values but the layout {} has {} and the frozen \
                 cameras {embedded}",
                about.obs_layout.describe(),
                about.obs_layout.width()
            )));
        }
        if about.frozen.is_some() && !demos.cameras.is_empty() {
            return Err(LearnError::Data(
                "cameras seen through frozen encoders are not also given as frames".into(),
            ));
        }
        // The ranges are those of the frames the policy learns from: a frame
        // weighted 0 (a failed attempt excluded, a frame that cannot reach
        // the goal) takes no part in training, so its values (a gripper a
        // glitch launched, say) do not stretch them. With every weight
        // positive these are the ranges of every frame.
        if weights.len() != demos.frames() {
            return Err(LearnError::Data(format!(
                "{} weights for {} frames",
                weights.len(),
                demos.frames()
            )));
        }
        let learned = || {
            rows()
                .flat_map(|e| e.0.iter().zip(&e.1))
                .zip(weights)
                .filter(|(_, w)| **w > 0.0)
                .map(|(frame, _)| frame)
        };
        let obs_norm = MinMax::fit(learned().map(|(o, _)| o.as_slice()), obs_dim);
        let action_norm = MinMax::fit(learned().map(|(_, a)| a.as_slice()), action_dim);
        let frozen = about.frozen;
        let image_keys = match &frozen {
            Some(f) => f.keys.clone(),
            None => demos.image_keys(),
        };
        // The crop is fixed now, so that the checkpoint acts as it was trained.
        let crop = policy
            .check_inputs(obs_dim, &demos.image_keys())
            .map_err(LearnError::Data)?;
        let mut policy = policy.clone();
        if let Some(vision) = &mut policy.vision {
            vision.crop = crop;
        }
        let samples = Samples::build(
            demos,
            policy.horizons.obs,
            policy.horizons.pred,
            &obs_norm,
            &action_norm,
        );
        let (model, log) = train(
            &policy, &samples, weights, obs_dim, action_dim, config, on_step,
        )?;
        let config = CheckpointConfig {
            format: FORMAT.into(),
            policy,
            obs_layout: about.obs_layout,
            obs_dim,
            image_keys,
            frozen: frozen
                .as_ref()
                .map(|f| f.cameras.clone())
                .unwrap_or_default(),
            action_dim,
            obs_norm,
            action_norm,
            train: config.clone(),
            weights: about.weights,
            alpha_used: about.alpha_used,
            beta2_used: about.beta2_used,
            task: about.task,
            job: about.job,
        };
        Ok((
            Self {
                config,
                model,
                frozen,
            },
            log,
        ))
    }

    /// Writes the checkpoint directory `dir` (atomically; `dir` must not exist).
    pub fn save(&self, dir: &Path, log: &TrainLog) -> Result<(), LearnError> {
        gsr_atomic::create_dir_atomically(dir, |tmp| {
            let write = |name: &str, bytes: &[u8]| {
                std::fs::write(tmp.join(name), bytes).map_err(|e| format!("{name}: {e}"))
            };
            write("model.safetensors", &self.model.to_safetensors()?)?;
            if let Some(frozen) = &self.frozen {
                frozen.save(tmp).map_err(|e| e.to_string())?;
            }
            let config = serde_json::to_string_pretty(&self.config).map_err(|e| e.to_string())?;
            write("config.json", config.as_bytes())?;
            let log = serde_json::to_string(log).map_err(|e| e.to_string())?;
            write("train_log.json", log.as_bytes())
        })
        .map_err(|e| fail(dir, e.reason))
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
        config
            .policy
            .validate()
            .map_err(|e| fail(dir, format!("config.json: {e}")))?;
        config
            .check()
            .map_err(|e| fail(dir, format!("config.json: {e}")))?;
        let device = crate::device::compute_device();
        let mut model = config.policy.init(
            config.obs_dim,
            config.network_cameras(),
            config.action_dim,
            &device,
        );
        model
            .load(&dir.join("model.safetensors"))
            .map_err(|e| fail(dir, format!("model.safetensors: {e}")))?;
        let frozen = (!config.frozen.is_empty())
            .then(|| FrozenCameras::load(dir, &config.frozen, &config.image_keys, &device))
            .transpose()
            .map_err(|e| fail(dir, e.to_string()))?;
        Ok(Self {
            config,
            model,
            frozen,
        })
    }
}
