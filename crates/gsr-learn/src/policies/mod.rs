//! Policy networks, one folder each (`mlp/`, `diffusion/`). A folder
//! provides a config type implementing [`PolicyModel`] (its name, sizes,
//! defaults and network) and a burn module implementing [`Objective`] (the
//! per-sample loss the weighted BC loop minimises and the action chunks it
//! predicts). [`registry!`] lists the folders once; it generates
//! [`NetConfig`] (serialised into jobs and checkpoints, tagged by the
//! policy's name) and [`PolicyNet`], and every dispatch between them, so a
//! new policy is a new folder and one line there.
//!
//! Every network sits behind [`images::Conditioned`], which runs the
//! cameras' encoders of an image policy and hands the network rows of
//! low-dim values and image features alike.

pub mod diffusion;
pub mod images;
pub mod mlp;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use gsr_env::ImageKey;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::policies::images::{CondDims, Conditioned, ObsBatch, VisionConfig};
use crate::train::{TrainConfig, TrainLog};

/// What a policy folder provides.
pub trait PolicyModel:
    std::fmt::Debug + Clone + PartialEq + Default + Serialize + DeserializeOwned
{
    /// Its name in job files, checkpoints and on the command line.
    const NAME: &'static str;
    /// Its network.
    type Net: Objective + Clone + std::fmt::Debug;
    /// The horizons it uses unless told otherwise.
    fn default_horizons() -> Horizons;
    /// Its training defaults.
    fn train_defaults() -> TrainConfig {
        TrainConfig::default()
    }
    /// Checks sizes that would otherwise fail deep inside the network.
    fn validate(&self) -> Result<(), String>;
    /// Builds the network (random weights; burn creates parameters lazily).
    fn init(
        &self,
        horizons: &Horizons,
        obs_dim: usize,
        action_dim: usize,
        device: &Device,
    ) -> Self::Net;
}

/// Trains one network of any policy (the weighted BC loop, generic over
/// the network type, is handed in by [`PolicyNet::fit`]'s caller).
pub(crate) trait Fit {
    /// Trains `model` and returns it with its log.
    fn fit<M: Objective>(
        &mut self,
        model: Conditioned<M>,
    ) -> Result<(Conditioned<M>, TrainLog), LearnError>;
}

/// What a trainable policy network provides. Inputs are normalised to
/// [-1, 1]: observation rows `[batch, obs_horizon * obs_dim]` (oldest
/// first) and action chunks `[batch, pred_horizon * action_dim]`.
pub trait Objective: Module + burn::module::ModuleDisplay + Clone {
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

/// A policy: horizons, network, and how it sees camera frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Observation, prediction and execution horizons.
    pub horizons: Horizons,
    /// The network.
    pub net: NetConfig,
    /// The image encoders, for a policy that sees cameras (none: low-dim keys only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<VisionConfig>,
}

impl PolicyConfig {
    /// A policy with `net` and that network's default horizons.
    pub fn of(net: NetConfig) -> Self {
        Self {
            horizons: net.default_horizons(),
            net,
            vision: None,
        }
    }

    /// An MLP policy with its default horizons.
    pub fn mlp(net: mlp::MlpConfig) -> Self {
        Self::of(NetConfig::Mlp(net))
    }

    /// A Diffusion Policy with the paper's horizons.
    pub fn diffusion(net: diffusion::DiffusionConfig) -> Self {
        Self::of(NetConfig::Diffusion(net))
    }

    /// The default policy of the registered name `name`.
    pub fn named(name: &str) -> Result<Self, LearnError> {
        NetConfig::named(name).map(Self::of).ok_or_else(|| {
            LearnError::Config(format!(
                "'{name}' is not a policy (known: {})",
                NetConfig::NAMES.join(", ")
            ))
        })
    }

    /// The network's name.
    pub fn kind(&self) -> &'static str {
        self.net.kind()
    }

    /// Checks sizes that would otherwise fail deep inside the network.
    pub fn validate(&self) -> Result<(), LearnError> {
        let h = &self.horizons;
        if h.obs == 0 || h.pred == 0 || h.action == 0 || h.action > h.pred {
            return Err(LearnError::Config(format!(
                "horizons must satisfy obs >= 1 and 1 <= action <= pred (got obs {}, pred {}, action {})",
                h.obs, h.pred, h.action
            )));
        }
        if let Some(vision) = &self.vision {
            vision.validate().map_err(LearnError::Config)?;
        }
        self.net.validate().map_err(LearnError::Config)
    }

    /// Checks that the policy can take observations of `obs_dim` low-dim
    /// values and the frames of `images`, and returns the crop of its frames
    /// (`None` without cameras).
    pub fn check_inputs(
        &self,
        obs_dim: usize,
        images: &[ImageKey],
    ) -> Result<Option<[usize; 2]>, String> {
        match (&self.vision, images.is_empty()) {
            (None, true) if obs_dim == 0 => Err("the policy sees no observation key".into()),
            (None, true) => Ok(None),
            (None, false) => Err(format!(
                "the policy sees cameras ({}) but has no image encoder settings",
                image_names(images)
            )),
            (Some(_), true) => {
                Err("the policy has image encoder settings but sees no camera".into())
            }
            (Some(vision), false) => vision.crop_for(images).map(Some),
        }
    }

    /// Builds the network for `obs_dim` low-dim values and the cameras of
    /// `images` (random weights, not yet created: burn makes parameters
    /// lazily). The inputs must have passed [`PolicyConfig::check_inputs`].
    pub fn init(
        &self,
        obs_dim: usize,
        images: &[ImageKey],
        action_dim: usize,
        device: &Device,
    ) -> PolicyNet {
        let encoder = match (&self.vision, images.is_empty()) {
            (Some(vision), false) => Some(vision.init(images, device)),
            _ => None,
        };
        let features = match (&encoder, &self.vision) {
            (Some(_), Some(v)) => images.len() * v.feature_dim,
            _ => 0,
        };
        let dims = CondDims {
            obs_horizon: self.horizons.obs,
            obs_dim,
        };
        self.net.init(
            &self.horizons,
            obs_dim + features,
            action_dim,
            device,
            encoder,
            dims,
        )
    }

    /// Builds the network with initial weights determined by `seed`, and
    /// seeds burn's generator (used by dropout) the same way.
    pub fn init_seeded(
        &self,
        obs_dim: usize,
        images: &[ImageKey],
        action_dim: usize,
        device: &Device,
        seed: u64,
    ) -> Result<PolicyNet, String> {
        let crop = self.check_inputs(obs_dim, images)?;
        let _guard = crate::nn::init_lock();
        device.seed(seed);
        let net = self.init(obs_dim, images, action_dim, device);
        // Parameters are created lazily: touch them all while the seed holds.
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        let zeros = ObsBatch {
            low: (obs_dim > 0).then(|| Tensor::zeros([1, self.horizons.obs * obs_dim], device)),
            images: images
                .iter()
                .map(|k| {
                    let [h, w] = crop.expect("cameras have a crop");
                    Tensor::zeros([self.horizons.obs, k.channels, h, w], device)
                })
                .collect(),
            batch: 1,
        };
        let _ = net.predict(zeros, &mut rng);
        Ok(net)
    }
}

/// `a, b, c` of the image keys' names.
fn image_names(images: &[ImageKey]) -> String {
    images
        .iter()
        .map(|k| k.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Lists the policy folders: `Variant => config type`. Generates
/// [`NetConfig`], [`PolicyNet`] and their dispatch.
macro_rules! registry {
    ($($variant:ident => $config:ty),+ $(,)?) => {
        /// Which network, with its sizes: one variant per policy folder,
        /// tagged `kind` with the policy's name.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "kind", rename_all = "lowercase")]
        pub enum NetConfig {
            $(
                #[doc = concat!("Sizes of the `", stringify!($variant), "` policy.")]
                $variant($config),
            )+
        }

        /// A policy network of any registered kind, behind its image encoders.
        #[derive(Debug, Clone)]
        pub enum PolicyNet {
            $(
                #[doc = concat!("The `", stringify!($variant), "` network.")]
                $variant(Box<Conditioned<<$config as PolicyModel>::Net>>),
            )+
        }

        impl NetConfig {
            /// Every registered policy's name.
            pub const NAMES: &'static [&'static str] = &[$(<$config as PolicyModel>::NAME),+];

            /// The default sizes of the policy called `name`.
            pub fn named(name: &str) -> Option<Self> {
                $(
                    if name == <$config as PolicyModel>::NAME {
                        return Some(Self::$variant(<$config>::default()));
                    }
                )+
                None
            }

            /// The policy's name.
            pub fn kind(&self) -> &'static str {
                match self {
                    $(Self::$variant(_) => <$config as PolicyModel>::NAME,)+
                }
            }

            /// The network's default horizons.
            pub fn default_horizons(&self) -> Horizons {
                match self {
                    $(Self::$variant(_) => <$config as PolicyModel>::default_horizons(),)+
                }
            }

            /// The network's training defaults.
            pub fn train_defaults(&self) -> TrainConfig {
                match self {
                    $(Self::$variant(_) => <$config as PolicyModel>::train_defaults(),)+
                }
            }

            fn validate(&self) -> Result<(), String> {
                match self {
                    $(Self::$variant(c) => c.validate(),)+
                }
            }

            /// The network for head rows of `obs_dim` values, behind `encoder`.
            fn init(
                &self,
                h: &Horizons,
                obs_dim: usize,
                action_dim: usize,
                device: &Device,
                encoder: Option<images::ImageEncoder>,
                dims: CondDims,
            ) -> PolicyNet {
                match self {
                    $(Self::$variant(c) => PolicyNet::$variant(Box::new(Conditioned::new(
                        encoder,
                        c.init(h, obs_dim, action_dim, device),
                        dims,
                    ))),)+
                }
            }
        }

        impl PolicyNet {
            /// Action chunks for a batch of observations (see [`Objective::predict`]).
            pub fn predict(&self, obs: ObsBatch, rng: &mut ChaCha8Rng) -> Tensor<2> {
                match self {
                    $(Self::$variant(m) => m.head.predict(m.condition(obs), rng),)+
                }
            }

            /// Trains the network with `fit` (the weighted BC loop).
            pub(crate) fn fit(self, fit: &mut impl Fit) -> Result<(Self, TrainLog), LearnError> {
                Ok(match self {
                    $(Self::$variant(m) => {
                        let (m, log) = fit.fit(*m)?;
                        (Self::$variant(Box::new(m)), log)
                    })+
                })
            }

            /// The parameters as safetensors bytes, with one fixed metadata
            /// entry (burn's default metadata is a hash map written in random
            /// order), so equal parameters give equal bytes.
            pub fn to_safetensors(&self) -> Result<Vec<u8>, String> {
                let mut store = SafetensorsStore::from_bytes(None)
                    .clear_metadata()
                    .metadata("format", "safetensors");
                match self {
                    $(Self::$variant(m) => m.save_into(&mut store),)+
                }
                .map_err(|e| format!("{e:?}"))?;
                store.get_bytes().map_err(|e| format!("{e:?}"))
            }

            /// Reads the parameters from safetensors written by [`PolicyNet::to_safetensors`].
            pub fn load(&mut self, path: &std::path::Path) -> Result<(), String> {
                let mut store = SafetensorsStore::from_file(path);
                match self {
                    $(Self::$variant(m) => m.load_from(&mut store).map(|_| ()),)+
                }
                .map_err(|e| e.to_string())
            }
        }
    };
}

registry! {
    Mlp => mlp::MlpConfig,
    Diffusion => diffusion::DiffusionConfig,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_policy_is_named_as_its_serde_tag() {
        for &name in NetConfig::NAMES {
            let policy = PolicyConfig::named(name).unwrap();
            assert_eq!(policy.kind(), name);
            let json = serde_json::to_value(&policy.net).unwrap();
            assert_eq!(json["kind"], name);
            assert!(policy.validate().is_ok(), "{name} defaults are valid");
        }
        assert!(
            PolicyConfig::named("transformer")
                .unwrap_err()
                .to_string()
                .contains("mlp, diffusion")
        );
    }
}
