//! An MLP on the flattened observation history that regresses an action chunk
//! (MSE), the plain BC policy.

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Horizons, Objective, PolicyModel};

/// Sizes of [`MlpPolicy`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpConfig {
    /// Width of each hidden layer.
    pub hidden: usize,
    /// Number of hidden layers.
    pub layers: usize,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            hidden: 256,
            layers: 3,
        }
    }
}

impl PolicyModel for MlpConfig {
    const NAME: &'static str = "mlp";
    type Net = MlpPolicy;

    /// Sees 2 observations, predicts 8 actions, executes 4.
    fn default_horizons() -> Horizons {
        Horizons {
            obs: 2,
            pred: 8,
            action: 4,
        }
    }

    fn validate(&self) -> Result<(), String> {
        if self.hidden == 0 {
            return Err("MLP width must be at least 1".into());
        }
        Ok(())
    }

    /// Builds the network for observations of `obs_dim` and actions of `action_dim`.
    fn init(
        &self,
        horizons: &Horizons,
        obs_dim: usize,
        action_dim: usize,
        device: &Device,
    ) -> MlpPolicy {
        Mlp::new(
            obs_dim * horizons.obs,
            self.hidden,
            self.layers,
            action_dim * horizons.pred,
            device,
        )
    }
}

/// The MLP policy network: `[batch, obs_horizon * obs_dim]` (normalised to
/// [-1, 1]) to `[batch, pred_horizon * action_dim]` normalised action chunks.
pub type MlpPolicy = Mlp;

pub use crate::nn::Mlp;

impl Objective for Mlp {
    /// Mean squared error of the predicted chunk.
    fn sample_losses(&self, obs: Tensor<2>, actions: Tensor<2>, _: &mut ChaCha8Rng) -> Tensor<1> {
        (self.forward(obs) - actions)
            .powi_scalar(2)
            .mean_dim(1)
            .squeeze_dim::<1>(1)
    }

    fn predict(&self, obs: Tensor<2>, _: &mut ChaCha8Rng) -> Tensor<2> {
        self.forward(obs)
    }
}
