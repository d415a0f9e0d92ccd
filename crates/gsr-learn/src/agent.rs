//! A trained policy acting in a task: it keeps the last `obs_horizon`
//! observations, predicts `pred_horizon` actions and executes the first
//! `action_horizon` of them before predicting again (receding horizon).

use std::collections::VecDeque;

use burn::prelude::*;
use gsr_env::{LayoutError, Observation, Policy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::Checkpoint;

/// A [`Checkpoint`] as a [`gsr_env::Policy`].
#[derive(Debug, Clone)]
pub struct Agent {
    checkpoint: Checkpoint,
    device: Device,
    history: VecDeque<Vec<f32>>,
    queue: VecDeque<Vec<f32>>,
    /// Sampling noise (Diffusion Policy), reseeded by `reset`.
    rng: ChaCha8Rng,
}

impl Agent {
    /// An agent running `checkpoint` on the CPU.
    pub fn new(checkpoint: Checkpoint) -> Self {
        Self {
            checkpoint,
            device: crate::device::compute_device(),
            history: VecDeque::new(),
            queue: VecDeque::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// The checkpoint.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Checks that a task's observations carry every key of the checkpoint's
    /// layout with its width (call before a rollout: [`Policy::act`] cannot
    /// report an error).
    pub fn check(&self, obs: &Observation) -> Result<(), LayoutError> {
        self.checkpoint
            .config
            .obs_layout
            .assemble_obs(obs)
            .map(|_| ())
    }

    /// The next action for one observation given as the checkpoint's keys
    /// concatenated in its order (`obs_dim` raw values, checked): keeps the
    /// history (the first observation after a reset fills it), and predicts a
    /// new chunk whenever the executed part of the last one is used up.
    /// Actions are clipped to the range of the training actions.
    pub fn act_flat(&mut self, x: Vec<f32>) -> Result<Vec<f32>, LayoutError> {
        self.checkpoint.config.obs_layout.check_flat(&x)?;
        Ok(self.act_checked(x))
    }

    fn act_checked(&mut self, mut x: Vec<f32>) -> Vec<f32> {
        self.checkpoint.config.obs_norm.apply(&mut x);
        let horizon = self.checkpoint.config.policy.horizons.obs;
        if self.history.is_empty() {
            self.history.extend(std::iter::repeat_n(x, horizon));
        } else {
            self.history.pop_front();
            self.history.push_back(x);
        }
        if self.queue.is_empty() {
            let chunk = self.predict();
            let n = self
                .checkpoint
                .config
                .policy
                .horizons
                .action
                .clamp(1, chunk.len());
            self.queue.extend(chunk.into_iter().take(n));
        }
        self.queue.pop_front().expect("queue refilled")
    }

    /// Predicts the next action chunk (de-normalised) from the history.
    pub fn predict(&mut self) -> Vec<Vec<f32>> {
        let c = &self.checkpoint.config;
        let flat: Vec<f32> = self.history.iter().flatten().copied().collect();
        let x = Tensor::<2>::from_data(
            TensorData::new(flat, [1, c.obs_dim * c.policy.horizons.obs]),
            &self.device,
        );
        let out = self
            .checkpoint
            .model
            .predict(x, &mut self.rng)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 output");
        out.chunks(c.action_dim)
            .map(|a| {
                let mut a = a.to_vec();
                c.action_norm.invert(&mut a);
                a
            })
            .collect()
    }
}

impl Policy for Agent {
    fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.queue.clear();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// # Panics
    /// If `obs` does not fit the checkpoint's layout: check the task's
    /// observations with [`Agent::check`] before a rollout.
    fn act(&mut self, obs: &Observation) -> Vec<f32> {
        let x = self
            .checkpoint
            .config
            .obs_layout
            .assemble_obs(obs)
            .unwrap_or_else(|e| panic!("unchecked observation: {e}"));
        self.act_checked(x)
    }
}
