//! # gsr-learn: weighted behaviour cloning
//!
//! Trains policies by the weighted BC objective of the paper, Eq. (1):
//! `E[w(o, a) log pi(a | o)]`, here as the per-batch loss
//! `sum_i w_i l_i / sum_i w_i` (a frame of weight 0 never moves the gradient),
//! or by sampling frames in proportion to their weight. `w = 1` is plain BC;
//! GSR weights come from `gsr-core`.
//!
//! * [`data`]: demonstrations as training samples (observation history,
//!   action chunk), [`normalize`] scales both to [-1, 1].
//! * [`policies`]: the policy networks: an MLP on the observation history
//!   regressing an action chunk, and the Diffusion Policy (transformer
//!   denoiser, DDIM sampling).
//! * [`train`]: the training loop (AdamW, cosine decay, EMA, seeded);
//!   [`ema`] the parameter averages it and IQL use.
//! * [`checkpoint`]: weights (safetensors) + JSON config + normalisers.
//! * [`iql`]: the IQL baseline's advantage weights.
//! * [`nn`]: what the policies and the vision encoders both build on (the
//!   MLP, seeded initialisation, the loss check), so neither imports the other.
//! * [`device`]: the CPU backend, or a GPU one with `--features cuda|wgpu`.
//! * [`agent`]: a trained policy as a [`gsr_env::Policy`], keeping the
//!   observation history and executing action chunks.

pub mod agent;
pub mod checkpoint;
pub mod data;
pub mod device;
pub mod ema;
pub mod error;
pub mod iql;
pub mod nn;
pub mod normalize;
pub mod policies;
pub mod train;
pub mod vision;

pub use crate::agent::Agent;
pub use crate::checkpoint::{Checkpoint, Provenance};
pub use crate::data::{CameraFrames, DemoSet, Samples};
pub use crate::error::LearnError;
pub use crate::policies::diffusion::{DiffusionConfig, DiffusionPolicy};
pub use crate::policies::mlp::{MlpConfig, MlpPolicy};
pub use crate::policies::{Horizons, NetConfig, PolicyConfig, PolicyModel, PolicyNet};
pub use crate::train::{TrainConfig, TrainLog, Weighting, train};
