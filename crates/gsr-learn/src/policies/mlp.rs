//! An MLP on the flattened observation history that regresses an action chunk
//! (MSE), the plain BC policy.

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Sizes and horizons of [`MlpPolicy`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpConfig {
    /// Width of each hidden layer.
    pub hidden: usize,
    /// Number of hidden layers.
    pub layers: usize,
    /// Observations the policy sees (the current one and the ones before it).
    pub obs_horizon: usize,
    /// Actions predicted per call.
    pub pred_horizon: usize,
    /// Actions executed from each prediction before predicting again.
    pub action_horizon: usize,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            hidden: 256,
            layers: 3,
            obs_horizon: 2,
            pred_horizon: 8,
            action_horizon: 4,
        }
    }
}

/// Serialises seeding and initialisation: burn's device seed may be global,
/// so two trainings in one process must not interleave them.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the initialisation lock (see [`MlpConfig::init_seeded`]).
pub(crate) fn init_lock() -> std::sync::MutexGuard<'static, ()> {
    INIT.lock().unwrap_or_else(|e| e.into_inner())
}

impl MlpConfig {
    /// Builds the network with initial weights determined by `seed`.
    pub fn init_seeded(
        &self,
        obs_dim: usize,
        action_dim: usize,
        device: &Device,
        seed: u64,
    ) -> MlpPolicy {
        let _guard = init_lock();
        device.seed(seed);
        let model = self.init(obs_dim, action_dim, device);
        // Parameters are created lazily: touch them all while the seed holds.
        let _ = model.forward(Tensor::zeros([1, obs_dim * self.obs_horizon], device));
        model
    }

    /// Builds the network for observations of `obs_dim` and actions of `action_dim`.
    pub fn init(&self, obs_dim: usize, action_dim: usize, device: &Device) -> MlpPolicy {
        Mlp::new(
            obs_dim * self.obs_horizon,
            self.hidden,
            self.layers,
            action_dim * self.pred_horizon,
            device,
        )
    }
}

/// The MLP policy network: `[batch, obs_horizon * obs_dim]` (normalised to
/// [-1, 1]) to `[batch, pred_horizon * action_dim]` normalised action chunks.
pub type MlpPolicy = Mlp;

/// A ReLU multilayer perceptron: `layers` hidden layers of width `hidden`, then
/// a linear output layer. Shared by the policy and the IQL critics.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Relu,
}

impl Mlp {
    /// A network from `input` to `output` values.
    pub fn new(input: usize, hidden: usize, layers: usize, output: usize, device: &Device) -> Self {
        let mut linear = Vec::with_capacity(layers + 1);
        let mut width = input;
        for _ in 0..layers {
            linear.push(LinearConfig::new(width, hidden).init(device));
            width = hidden;
        }
        linear.push(LinearConfig::new(width, output).init(device));
        Self {
            layers: linear,
            activation: Relu::new(),
        }
    }

    /// # Shapes
    /// `[batch, input] -> [batch, output]`
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut x = obs;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = self.activation.forward(x);
            }
        }
        x
    }
}
