//! The time-contrastive objective (paper appendix; R3M's sampling): frames
//! close in time within a demo embed close together, frames far apart or
//! of other demos far apart. It trains the paper's adapter on a frozen
//! encoder's features and the self-trained convolutional encoder on frames.
//!
//! Each batch element draws one demo and three of its frames `a < b < c`.
//! Both ends are anchors with the middle frame `b` as the positive; the
//! other end and the same end of another batch element's demo are the
//! negatives. With `S(x, y) = -||x - y||^2`, the loss of an anchor `z` is
//! `-log( exp(S(z, z_p)/tau) / (exp(S(z, z_p)/tau) + sum_i exp(S(z, z_n^i)/tau)) )`.

use std::ops::ControlFlow;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::LearnError;

/// A training's loss every 50 steps (and at the last): `(step, loss)`.
pub type LossPoints = Vec<(usize, f32)>;

/// Settings of a time-contrastive training (defaults: the paper's adapter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContrastiveConfig {
    /// Optimiser steps.
    pub steps: usize,
    /// Triplets per step.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// Temperature `tau` of the similarities.
    pub tau: f32,
    /// Seed of the initial weights and of the sampling.
    pub seed: u64,
}

impl Default for ContrastiveConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch_size: 128,
            lr: 3e-4,
            tau: 0.1,
            seed: 0,
        }
    }
}

impl ContrastiveConfig {
    /// Checks every number before any work.
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |what: String| Err(LearnError::Data(what));
        if self.steps == 0 || self.batch_size < 2 {
            return bad(format!(
                "contrastive training needs steps >= 1 and batch_size >= 2 (got {} and {})",
                self.steps, self.batch_size
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("contrastive lr {} must be finite and > 0", self.lr));
        }
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return bad(format!(
                "contrastive tau {} must be finite and > 0",
                self.tau
            ));
        }
        Ok(())
    }
}

/// A network the objective trains: a batch of `N`-dimensional inputs
/// (feature rows, or frames) to `[batch, dim]` embeddings.
pub trait Embed<const N: usize>: Module + Clone {
    /// The embeddings of a batch.
    fn embed(&self, input: Tensor<N>) -> Tensor<2>;
}

impl Embed<2> for crate::nn::Mlp {
    fn embed(&self, input: Tensor<2>) -> Tensor<2> {
        self.forward(input)
    }
}

/// The paper's adapter head: an MLP `[input, 512, 256, 128]`, seeded.
pub fn adapter_seeded(input: usize, device: &Device, seed: u64) -> crate::nn::Mlp {
    let _guard = crate::nn::init_lock();
    device.seed(seed);
    let net = crate::nn::Mlp::with_widths(&[input, 512, 256, 128], device);
    // Parameters are created lazily: touch them all while the seed holds.
    let _ = net.forward(Tensor::zeros([1, input], device));
    net
}

/// Draws the frames of triplets: demos are `ends` (cumulative exclusive
/// ends over the rows); only demos of at least 3 frames take part.
pub struct TripletSampler {
    ranges: Vec<(usize, usize)>,
}

impl TripletSampler {
    /// The demos of `ends` with at least 3 frames.
    pub fn new(ends: &[usize]) -> Result<Self, LearnError> {
        let mut start = 0;
        let mut ranges = Vec::new();
        for &end in ends {
            if end >= start + 3 {
                ranges.push((start, end));
            }
            start = end;
        }
        if ranges.len() < 2 {
            return Err(LearnError::Data(format!(
                "time-contrastive training needs at least 2 demos of 3 or more frames ({} here)",
                ranges.len()
            )));
        }
        Ok(Self { ranges })
    }

    /// `batch` triplets `(a, b, c)` of rows, `a < b < c` in one demo each.
    pub fn draw(&self, batch: usize, rng: &mut ChaCha8Rng) -> [Vec<usize>; 3] {
        let mut out = [
            Vec::with_capacity(batch),
            Vec::with_capacity(batch),
            Vec::with_capacity(batch),
        ];
        for _ in 0..batch {
            let (start, end) = self.ranges[rng.random_range(0..self.ranges.len())];
            let len = end - start;
            let a = rng.random_range(0..len - 2);
            let c = rng.random_range(a + 2..len);
            let b = rng.random_range(a + 1..c);
            for (slot, f) in out.iter_mut().zip([a, b, c]) {
                slot.push(start + f);
            }
        }
        out
    }
}

/// Squared distances of matching rows, `[batch, 1]`.
fn sq_dist(x: Tensor<2>, y: Tensor<2>) -> Tensor<2> {
    (x - y).powi_scalar(2).sum_dim(1)
}

/// The batch shifted by one row (each row's negative from another demo).
fn roll(x: Tensor<2>) -> Tensor<2> {
    let [b, _] = x.dims();
    Tensor::cat(vec![x.clone().slice(1..b), x.slice(0..1)], 0)
}

/// The mean loss of both anchors of every triplet (module docs).
pub fn triplet_loss(a: Tensor<2>, b: Tensor<2>, c: Tensor<2>, tau: f32) -> Tensor<1> {
    let term = |anchor: Tensor<2>, far: Tensor<2>| {
        let logits = Tensor::cat(
            vec![
                sq_dist(anchor.clone(), b.clone()),
                sq_dist(anchor.clone(), far),
                sq_dist(anchor.clone(), roll(anchor)),
            ],
            1,
        )
        .mul_scalar(-1.0 / tau);
        -log_softmax(logits, 1).slice(s![.., 0..1]).mean()
    };
    (term(a.clone(), c.clone()) + term(c, a)).div_scalar(2.0)
}

/// Trains `model` (created on an autodiff device) with the objective on rows
/// grouped into demos by `ends`; `input` makes the batch tensor of given
/// rows. `on_step` sees each step's loss and may stop the training.
/// Returns the trained network for inference and the loss every 50 steps.
pub fn train_contrastive<M: Embed<N>, const N: usize>(
    mut model: M,
    ends: &[usize],
    input: impl Fn(&[usize], &Device) -> Tensor<N>,
    config: &ContrastiveConfig,
    mut on_step: impl FnMut(usize, f32) -> ControlFlow<()>,
) -> Result<(M, LossPoints), LearnError> {
    config.validate()?;
    let sampler = TripletSampler::new(ends)?;
    let device = crate::device::compute_device().autodiff();
    let mut optim = AdamWConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0074_636e);
    let mut curve = Vec::new();
    for step in 0..config.steps {
        let [a, b, c] = sampler.draw(config.batch_size, &mut rng);
        let rows: Vec<usize> = a.iter().chain(&b).chain(&c).copied().collect();
        let z = model.embed(input(&rows, &device));
        let n = config.batch_size;
        let loss = triplet_loss(
            z.clone().slice(0..n),
            z.clone().slice(n..2 * n),
            z.slice(2 * n..3 * n),
            config.tau,
        );
        let value = crate::nn::finite_loss(&loss, step)?;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(config.lr, model, grads);
        if step % 50 == 0 || step + 1 == config.steps {
            curve.push((step, value));
        }
        if on_step(step, value).is_break() {
            return Err(LearnError::Cancelled);
        }
    }
    Ok((model.valid(), curve))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplets_are_ordered_within_one_demo() {
        let sampler = TripletSampler::new(&[3, 4, 10]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let [a, b, c] = sampler.draw(500, &mut rng);
        for i in 0..500 {
            assert!(a[i] < b[i] && b[i] < c[i], "{} {} {}", a[i], b[i], c[i]);
            let demo = |r: usize| {
                if r < 3 {
                    0
                } else if r < 4 {
                    1
                } else {
                    2
                }
            };
            assert_eq!(demo(a[i]), demo(c[i]));
            assert_ne!(demo(a[i]), 1, "the 1-frame demo takes no part");
        }
        assert!(TripletSampler::new(&[3, 5]).is_err(), "one usable demo");
    }

    #[test]
    fn the_loss_is_log3_when_everything_is_equidistant_and_small_when_ordered() {
        let device = Device::flex();
        let t = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [2, 1]), &device);
        let same = triplet_loss(t(vec![0.0, 0.0]), t(vec![0.0, 0.0]), t(vec![0.0, 0.0]), 0.1);
        let v = same.into_data().try_to_vec::<f32>().unwrap()[0];
        assert!((v - 3f32.ln()).abs() < 1e-5, "{v}");
        // Positives at distance 1, negatives at 3 and 10 away.
        let good = triplet_loss(
            t(vec![0.0, 10.0]),
            t(vec![1.0, 11.0]),
            t(vec![2.0, 12.0]),
            1.0,
        );
        let v = good.into_data().try_to_vec::<f32>().unwrap()[0];
        let want = (1.0 + (-3.0f32).exp() + (-100.0f32).exp()).ln();
        assert!((v - want).abs() < 1e-4, "{v} vs {want}");
    }
}
