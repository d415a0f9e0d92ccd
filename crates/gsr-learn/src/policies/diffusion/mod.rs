//! The Diffusion Policy with a transformer denoiser (the paper's policy,
//! appendix): it learns to predict the noise added to a normalised action
//! chunk, conditioned on the diffusion timestep and the observation history,
//! and acts by denoising pure noise with DDIM.
//!
//! The denoiser follows Diffusion Policy's transformer with observation
//! conditioning: the timestep (sinusoidal embedding) and each observation of
//! the history are condition tokens, mixed by an MLP into the memory; the
//! noisy actions are tokens of a pre-norm transformer decoder with causal
//! self-attention and cross-attention to the memory; a layer norm and a linear
//! head give the noise per action. Our action chunk starts at the current
//! frame, so every action token may see every observation (no memory mask).
//!
//! Room for image encoders: observations enter through `obs_in`, a linear map
//! of the concatenated low-dimensional keys; a per-camera encoder would add
//! its features to that vector.

pub mod ddim;

use burn::module::Param;
use burn::nn::activation::Mish;
use burn::nn::attention::generate_autoregressive_mask;
use burn::nn::transformer::{
    TransformerDecoder, TransformerDecoderConfig, TransformerDecoderInput,
};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use self::ddim::NoiseSchedule;
use super::{Horizons, Objective, PolicyModel};
use crate::train::TrainConfig;

/// Sizes of the denoiser and of the diffusion process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffusionConfig {
    /// Token width (the paper: 256).
    pub embed: usize,
    /// Decoder layers (the paper: 8).
    pub layers: usize,
    /// Attention heads (the paper: 4); must divide `embed`.
    pub heads: usize,
    /// Dropout inside the transformer during training. It draws from burn's
    /// process-wide generator, so with dropout two trainings must not run at
    /// once in one process for results to stay reproducible.
    pub dropout: f64,
    /// Diffusion timesteps of training (the paper: 100).
    pub train_steps: usize,
    /// DDIM steps when acting (the paper: 10).
    pub inference_steps: usize,
}

impl Default for DiffusionConfig {
    /// Smaller than the paper's denoiser (256 wide, 8 layers) so that
    /// training fits a CPU: about 40 ms per step of 64 samples on one core.
    fn default() -> Self {
        Self {
            embed: 64,
            layers: 2,
            heads: 4,
            dropout: 0.0,
            train_steps: 100,
            inference_steps: 10,
        }
    }
}

/// Widths the forward pass reshapes by.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Dims {
    obs_horizon: usize,
    obs_dim: usize,
    pred_horizon: usize,
    action_dim: usize,
    embed: usize,
}

/// The denoiser network and its noise schedule.
#[derive(Module, Debug)]
pub struct DiffusionPolicy {
    action_in: Linear,
    obs_in: Linear,
    action_pos: Param<Tensor<3>>,
    cond_pos: Param<Tensor<3>>,
    cond_hidden: Linear,
    cond_out: Linear,
    mish: Mish,
    decoder: TransformerDecoder,
    norm: LayerNorm,
    head: Linear,
    #[module(skip)]
    schedule: NoiseSchedule,
    #[module(skip)]
    dims: Dims,
    #[module(skip)]
    inference_steps: usize,
}

impl PolicyModel for DiffusionConfig {
    const NAME: &'static str = "diffusion";
    type Net = DiffusionPolicy;

    /// The paper's horizons: sees 2 observations, predicts 16 actions, executes 8.
    fn default_horizons() -> Horizons {
        Horizons {
            obs: 2,
            pred: 16,
            action: 8,
        }
    }

    /// The paper's AdamW learning rate 1e-4, weight decay 1e-3 and EMA, with
    /// minibatches of 64 (the denoiser costs far more per sample than an MLP).
    fn train_defaults() -> TrainConfig {
        TrainConfig {
            lr: 1e-4,
            batch_size: 64,
            weight_decay: 1e-3,
            ema: true,
            ..TrainConfig::default()
        }
    }

    fn validate(&self) -> Result<(), String> {
        if self.heads == 0 || !self.embed.is_multiple_of(self.heads) || self.embed < 2 {
            return Err(format!(
                "diffusion embedding {} must be a multiple of the {} heads",
                self.embed, self.heads
            ));
        }
        if self.inference_steps == 0 || self.inference_steps > self.train_steps {
            return Err(format!(
                "DDIM steps ({}) must be between 1 and the training steps ({})",
                self.inference_steps, self.train_steps
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout {} must be in [0, 1)", self.dropout));
        }
        Ok(())
    }

    /// Builds the denoiser for observations of `obs_dim` and actions of `action_dim`.
    fn init(
        &self,
        horizons: &Horizons,
        obs_dim: usize,
        action_dim: usize,
        device: &Device,
    ) -> DiffusionPolicy {
        let d = self.embed;
        let position = |tokens: usize| {
            Initializer::Normal {
                mean: 0.0,
                std: 0.02,
            }
            .init([1, tokens, d], device)
        };
        DiffusionPolicy {
            action_in: LinearConfig::new(action_dim, d).init(device),
            obs_in: LinearConfig::new(obs_dim, d).init(device),
            action_pos: position(horizons.pred),
            cond_pos: position(1 + horizons.obs),
            cond_hidden: LinearConfig::new(d, 4 * d).init(device),
            cond_out: LinearConfig::new(4 * d, d).init(device),
            mish: Mish::new(),
            decoder: TransformerDecoderConfig::new(d, 4 * d, self.heads, self.layers)
                .with_dropout(self.dropout)
                .with_norm_first(true)
                .init(device),
            norm: LayerNormConfig::new(d).init(device),
            head: LinearConfig::new(d, action_dim).init(device),
            schedule: NoiseSchedule::squared_cosine(self.train_steps),
            dims: Dims {
                obs_horizon: horizons.obs,
                obs_dim,
                pred_horizon: horizons.pred,
                action_dim,
                embed: d,
            },
            inference_steps: self.inference_steps,
        }
    }
}

/// `[t.len() * dim]` sinusoidal embeddings of the timesteps `t` (sines of
/// geometrically spaced frequencies from 1 to 1/10000, then cosines).
fn timestep_embedding(t: &[usize], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let scale = (10_000f64).ln() / (half.max(2) - 1) as f64;
    let mut out = Vec::with_capacity(t.len() * dim);
    for &step in t {
        let freq = |k: usize| step as f64 * (-(k as f64) * scale).exp();
        out.extend((0..half).map(|k| freq(k).sin() as f32));
        out.extend((0..half).map(|k| freq(k).cos() as f32));
        out.extend(std::iter::repeat_n(0.0, dim - 2 * half));
    }
    out
}

/// `n` standard normal draws.
fn normal(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

impl DiffusionPolicy {
    /// The predicted noise `[batch, pred_horizon, action_dim]` of noisy
    /// action chunks at timesteps `t` given observation rows
    /// `[batch, obs_horizon * obs_dim]`.
    pub fn denoise(&self, noisy: Tensor<3>, t: &[usize], obs: Tensor<2>) -> Tensor<3> {
        let Dims {
            obs_horizon,
            obs_dim,
            pred_horizon,
            embed,
            ..
        } = self.dims;
        let batch = t.len();
        let device = noisy.device();
        let x = self.action_in.forward(noisy) + self.action_pos.val();
        let time = Tensor::<2>::from_data(
            TensorData::new(timestep_embedding(t, embed), [batch, embed]),
            &device,
        )
        .unsqueeze_dim::<3>(1);
        let history = self
            .obs_in
            .forward(obs.reshape([batch, obs_horizon, obs_dim]));
        let cond = Tensor::cat(vec![time, history], 1) + self.cond_pos.val();
        let memory = self
            .cond_out
            .forward(self.mish.forward(self.cond_hidden.forward(cond)));
        let causal = generate_autoregressive_mask(batch, pred_horizon, &device);
        let y = self
            .decoder
            .forward(TransformerDecoderInput::new(x, memory).target_mask_attn(causal));
        self.head.forward(self.norm.forward(y))
    }

    /// Action chunks `[batch, pred_horizon * action_dim]` (normalised) for
    /// observation rows, by DDIM from noise drawn from `rng`: the same `rng`
    /// state gives the same actions.
    pub fn sample(&self, obs: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<2> {
        let batch = obs.dims()[0];
        let Dims {
            pred_horizon,
            action_dim,
            ..
        } = self.dims;
        let shape = [batch, pred_horizon, action_dim];
        let mut x = Tensor::<3>::from_data(
            TensorData::new(normal(shape.iter().product(), rng), shape),
            &obs.device(),
        );
        for step in self.schedule.ddim_steps(self.inference_steps) {
            let eps = self.denoise(x.clone(), &vec![step.t; batch], obs.clone());
            x = step.apply(x, eps);
        }
        x.reshape([batch, pred_horizon * action_dim])
    }
}

impl Objective for DiffusionPolicy {
    /// Epsilon prediction: per sample, a random timestep and Gaussian noise
    /// make `x_t = sqrt(alpha_bar) x_0 + sqrt(1 - alpha_bar) eps`; the loss is
    /// the mean squared error of the predicted noise.
    fn sample_losses(&self, obs: Tensor<2>, actions: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<1> {
        let [batch, width] = actions.dims();
        let device = actions.device();
        let t: Vec<usize> = (0..batch)
            .map(|_| rng.random_range(0..self.schedule.steps()))
            .collect();
        let (signal, noise): (Vec<f32>, Vec<f32>) = t
            .iter()
            .map(|&s| {
                let (a, b) = self.schedule.levels(s);
                (a as f32, b as f32)
            })
            .unzip();
        let column = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [batch, 1]), &device);
        let eps = Tensor::<2>::from_data(
            TensorData::new(normal(batch * width, rng), [batch, width]),
            &device,
        );
        let noisy = actions * column(signal) + eps.clone() * column(noise);
        let shape = [batch, self.dims.pred_horizon, self.dims.action_dim];
        let predicted = self.denoise(noisy.reshape(shape), &t, obs);
        (predicted.reshape([batch, width]) - eps)
            .powi_scalar(2)
            .mean_dim(1)
            .squeeze_dim::<1>(1)
    }

    fn predict(&self, obs: Tensor<2>, rng: &mut ChaCha8Rng) -> Tensor<2> {
        self.sample(obs, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestep_embedding_is_sin_then_cos() {
        let e = timestep_embedding(&[0, 3], 8);
        assert_eq!(&e[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        assert!((e[8] - 3f32.sin()).abs() < 1e-6);
        assert!((e[12] - 3f32.cos()).abs() < 1e-6);
        // The lowest frequency is 1/10000.
        assert!((e[11] - (3e-4f32).sin()).abs() < 1e-6);
    }
}
