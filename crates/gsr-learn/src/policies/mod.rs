//! Policy networks. Each has a config (sizes; serialised into checkpoints)
//! and a burn module implementing [`Objective`]: the per-sample loss the
//! weighted BC loop minimises and the action chunks it predicts.

pub mod ddim;
pub mod diffusion;
pub mod mlp;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use self::diffusion::{DiffusionConfig, DiffusionPolicy};
use self::mlp::{MlpConfig, MlpPolicy};

/// What a trainable policy network provides. Inputs are normalised to
/// [-1, 1]: observation rows `[batch, obs_horizon * obs_dim]` (oldest
/// first) and action chunks `[batch, pred_horizon * action_dim]`.
pub trait Objective: Module {
    /// The loss of each sample of a minibatch, `[batch]` (weighted and
    /// averaged by the training loop, paper Eq. 1). `rng` supplies any
    /// randomness the loss needs (diffusion timesteps and noise).
    fn sample_losses(&self, obs: Tensor<2>, actions: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<1>;

    /// Predicted action chunks for observation rows; `rng` supplies any
    /// sampling noise, so a given `rng` state gives the same actions.
    fn predict(&self, obs: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<2>;
}

/// How many observations a policy sees and how many actions it predicts and executes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Horizons {
    /// Observations seen (the current one and the ones before it).
    pub obs: usize,
    /// Actions predicted per call.
    pub pred: usize,
    /// Actions executed from each prediction before predicting again.
    pub action: usize,
}

/// Which network, with its sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum NetConfig {
    /// MLP regressing the action chunk.
    Mlp(MlpConfig),
    /// Diffusion Policy with a transformer denoiser.
    Diffusion(DiffusionConfig),
}

/// A policy: horizons and network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Observation, prediction and execution horizons.
    pub horizons: Horizons,
    /// The network.
    pub net: NetConfig,
}

impl PolicyConfig {
    /// An MLP policy: sees 2 observations, predicts 8 actions, executes 4.
    pub fn mlp(net: MlpConfig) -> Self {
        Self {
            horizons: Horizons {
                obs: 2,
                pred: 8,
                action: 4,
            },
            net: NetConfig::Mlp(net),
        }
    }

    /// A Diffusion Policy with the paper's horizons: sees 2 observations,
    /// predicts 16 actions, executes 8.
    pub fn diffusion(net: DiffusionConfig) -> Self {
        Self {
            horizons: Horizons {
                obs: 2,
                pred: 16,
                action: 8,
            },
            net: NetConfig::Diffusion(net),
        }
    }

    /// The network's name (`mlp` or `diffusion`).
    pub fn kind(&self) -> &'static str {
        match self.net {
            NetConfig::Mlp(_) => "mlp",
            NetConfig::Diffusion(_) => "diffusion",
        }
    }

    /// Checks sizes that would otherwise fail deep inside the network.
    pub fn validate(&self) -> Result<(), String> {
        let h = &self.horizons;
        if h.obs == 0 || h.pred == 0 || h.action == 0 || h.action > h.pred {
            return Err(format!(
                "horizons must satisfy obs >= 1 and 1 <= action <= pred (got obs {}, pred {}, action {})",
                h.obs, h.pred, h.action
            ));
        }
        match &self.net {
            NetConfig::Mlp(m) if m.hidden == 0 => Err("MLP width must be at least 1".into()),
            NetConfig::Diffusion(d) if d.heads == 0 || d.embed % d.heads != 0 || d.embed < 2 => {
                Err(format!(
                    "diffusion embedding {} must be a multiple of the {} heads",
                    d.embed, d.heads
                ))
            }
            NetConfig::Diffusion(d)
                if d.inference_steps == 0 || d.inference_steps > d.train_steps =>
            {
                Err(format!(
                    "DDIM steps ({}) must be between 1 and the training steps ({})",
                    d.inference_steps, d.train_steps
                ))
            }
            _ => Ok(()),
        }
    }

    /// Builds the network (random weights, not yet created: burn makes
    /// parameters lazily).
    pub fn init(&self, obs_dim: usize, action_dim: usize, device: &Device) -> PolicyNet {
        match &self.net {
            NetConfig::Mlp(m) => {
                PolicyNet::Mlp(m.init(&self.horizons, obs_dim, action_dim, device))
            }
            NetConfig::Diffusion(d) => PolicyNet::Diffusion(Box::new(d.init(
                &self.horizons,
                obs_dim,
                action_dim,
                device,
            ))),
        }
    }

    /// Builds the network with initial weights determined by `seed`, and
    /// seeds burn's generator (used by dropout) the same way.
    pub fn init_seeded(
        &self,
        obs_dim: usize,
        action_dim: usize,
        device: &Device,
        seed: u64,
    ) -> PolicyNet {
        let _guard = init_lock();
        device.seed(seed);
        let net = self.init(obs_dim, action_dim, device);
        // Parameters are created lazily: touch them all while the seed holds.
        net.touch(self.horizons.obs * obs_dim, device);
        net
    }
}

/// Serialises seeding and initialisation: burn's generator is process-wide,
/// so two initialisations must not interleave.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the initialisation lock (see [`PolicyConfig::init_seeded`]).
pub(crate) fn init_lock() -> std::sync::MutexGuard<'static, ()> {
    INIT.lock().unwrap_or_else(|e| e.into_inner())
}

/// A policy network of either kind.
#[derive(Debug, Clone)]
pub enum PolicyNet {
    /// See [`MlpPolicy`].
    Mlp(MlpPolicy),
    /// See [`DiffusionPolicy`] (boxed: it is much larger than an MLP handle).
    Diffusion(Box<DiffusionPolicy>),
}

impl PolicyNet {
    /// Action chunks for observation rows (see [`Objective::predict`]).
    pub fn predict(&self, obs: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<2> {
        match self {
            Self::Mlp(m) => m.predict(obs, rng),
            Self::Diffusion(d) => d.predict(obs, rng),
        }
    }

    /// Runs one prediction so that every lazily created parameter exists.
    fn touch(&self, obs_width: usize, device: &Device) {
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        let _ = self.predict(Tensor::zeros([1, obs_width], device), &mut rng);
    }

    /// The parameters as safetensors bytes, with one fixed metadata entry
    /// (burn's default metadata is a hash map written in random order), so
    /// equal parameters give equal bytes.
    pub fn to_safetensors(&self) -> Result<Vec<u8>, String> {
        let mut store = SafetensorsStore::from_bytes(None)
            .clear_metadata()
            .metadata("format", "safetensors");
        match self {
            Self::Mlp(m) => m.save_into(&mut store),
            Self::Diffusion(d) => d.save_into(&mut store),
        }
        .map_err(|e| format!("{e:?}"))?;
        store.get_bytes().map_err(|e| format!("{e:?}"))
    }

    /// Reads the parameters from safetensors written by [`PolicyNet::to_safetensors`].
    pub fn load(&mut self, path: &std::path::Path) -> Result<(), String> {
        let mut store = SafetensorsStore::from_file(path);
        match self {
            Self::Mlp(m) => m.load_from(&mut store).map(|_| ()),
            Self::Diffusion(d) => d.load_from(&mut store).map(|_| ()),
        }
        .map_err(|e| format!("{e:?}"))
    }
}
