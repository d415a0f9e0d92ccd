//! The weighted BC training loop.

use std::ops::ControlFlow;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::Samples;
use crate::ema::{ema_decay, soft_update};
use crate::error::LearnError;
use crate::policies::images::{Conditioned, FramePrep, ObsBatch, crop};
use crate::policies::{Fit, Objective, PolicyConfig, PolicyNet};

/// How sample weights enter training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Weighting {
    /// Uniform minibatches, loss `sum(w * l) / sum(w)` (paper Eq. 1).
    #[default]
    Loss,
    /// Minibatches drawn with probability proportional to `w`, plain mean loss.
    Sampling,
}

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Gradient steps.
    pub steps: usize,
    /// Samples per minibatch.
    pub batch_size: usize,
    /// Peak learning rate (AdamW), reached after `warmup` steps, then cosine decay to 0.
    pub lr: f64,
    /// Linear warm-up steps.
    pub warmup: usize,
    /// AdamW weight decay.
    pub weight_decay: f32,
    /// Seed of the initialisation and the minibatch order.
    pub seed: u64,
    /// How the weights are used.
    pub weighting: Weighting,
    /// Keep an exponential moving average of the weights (decay
    /// `1 - (1 + step)^-0.75`, as Diffusion Policy) and return it instead of
    /// the last iterate.
    pub ema: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 4000,
            batch_size: 256,
            lr: 1e-3,
            warmup: 100,
            weight_decay: 1e-4,
            seed: 0,
            weighting: Weighting::Loss,
            ema: false,
        }
    }
}

impl TrainConfig {
    /// The defaults for a policy: its folder's [`PolicyModel::train_defaults`]
    /// (the MLP's are [`TrainConfig::default`]).
    ///
    /// [`PolicyModel::train_defaults`]: crate::policies::PolicyModel::train_defaults
    pub fn for_policy(policy: &PolicyConfig) -> Self {
        policy.net.train_defaults()
    }

    /// Checks every setting up front (a NaN learning rate would otherwise
    /// train to NaN and write a checkpoint nothing can use).
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |what: &str, value: String, need: &str| {
            Err(LearnError::Data(format!(
                "{what} is {value}; it must be {need}"
            )))
        };
        if self.steps == 0 {
            return bad("the number of training steps", "0".into(), "at least 1");
        }
        if self.batch_size == 0 {
            return bad("the batch size", "0".into(), "at least 1");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("the learning rate", self.lr.to_string(), "finite and > 0");
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(
                "the weight decay",
                self.weight_decay.to_string(),
                "finite and >= 0",
            );
        }
        Ok(())
    }

    /// The learning rate at `step` (warm-up, then cosine decay).
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup {
            return self.lr * (step + 1) as f64 / self.warmup as f64;
        }
        let progress = (step - self.warmup) as f64 / (self.steps - self.warmup).max(1) as f64;
        self.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
    }
}

/// The training curve.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainLog {
    /// `(step, weighted minibatch loss)` every few steps.
    pub loss: Vec<(usize, f32)>,
    /// Seconds spent (reported, not stored: a checkpoint's bytes depend
    /// only on its job).
    #[serde(skip)]
    pub seconds: f64,
}

/// The weighted minibatch loss of paper Eq. (1): `sum_i w_i l_i / sum_i w_i`.
pub fn weighted_mean(per_sample: Tensor<1>, weight: Tensor<1>) -> Tensor<1> {
    (per_sample * weight.clone()).sum() / weight.sum()
}

/// Picks minibatch rows: uniform, or proportional to the weights (a
/// cumulative table and binary search).
struct Sampler {
    cumulative: Option<Vec<f64>>,
    n: usize,
}

impl Sampler {
    fn new(weights: &[f32], mode: Weighting) -> Self {
        let cumulative = (mode == Weighting::Sampling).then(|| {
            let mut acc = 0.0;
            weights
                .iter()
                .map(|&w| {
                    acc += w.max(0.0) as f64;
                    acc
                })
                .collect()
        });
        Self {
            cumulative,
            n: weights.len(),
        }
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> usize {
        match &self.cumulative {
            None => rng.random_range(0..self.n),
            Some(c) => {
                let total = *c.last().expect("non-empty");
                let x = rng.random::<f64>() * total;
                c.partition_point(|&v| v <= x).min(self.n - 1)
            }
        }
    }
}

/// Trains a policy on `samples` with per-sample `weights` (one per sample;
/// all 1 for BC). Deterministic for a given seed. Returns the network ready
/// for inference (without autodiff) and the loss curve. `on_step` sees
/// each step's loss; returning `ControlFlow::Break` stops the training with
/// [`LearnError::Cancelled`].
pub fn train(
    policy: &PolicyConfig,
    samples: &Samples,
    weights: &[f32],
    obs_dim: usize,
    action_dim: usize,
    config: &TrainConfig,
    on_step: impl FnMut(usize, f32) -> ControlFlow<()>,
) -> Result<(PolicyNet, TrainLog), LearnError> {
    policy.validate()?;
    config.validate()?;
    check_weights(weights, samples.len())?;
    let device = crate::device::compute_device().autodiff();
    let images: Vec<_> = samples.cameras.iter().map(|c| c.key.clone()).collect();
    let net = policy
        .init_seeded(obs_dim, &images, action_dim, &device, config.seed)
        .map_err(LearnError::Data)?;
    let prep = match &policy.vision {
        Some(vision) if !images.is_empty() => {
            Some(FramePrep::of(vision, &images).map_err(LearnError::Data)?)
        }
        _ => None,
    };
    net.fit(&mut Loop {
        samples,
        weights,
        config,
        prep,
        on_step,
    })
}

/// The weighted BC loop's inputs, handed to [`PolicyNet::fit`].
struct Loop<'a, F> {
    samples: &'a Samples,
    weights: &'a [f32],
    config: &'a TrainConfig,
    /// How the cameras' frames are cropped and scaled, for an image policy.
    prep: Option<FramePrep>,
    on_step: F,
}

impl<F: FnMut(usize, f32) -> ControlFlow<()>> Fit for Loop<'_, F> {
    fn fit<M: Objective>(
        &mut self,
        model: Conditioned<M>,
    ) -> Result<(Conditioned<M>, TrainLog), LearnError> {
        fit(
            model,
            self.samples,
            self.weights,
            self.config,
            self.prep,
            &mut self.on_step,
        )
    }
}

fn check_weights(weights: &[f32], samples: usize) -> Result<(), LearnError> {
    if weights.len() != samples {
        return Err(LearnError::Data(format!(
            "{} weights for {samples} samples",
            weights.len()
        )));
    }
    if let Some(i) = weights.iter().position(|w| !w.is_finite() || *w < 0.0) {
        return Err(LearnError::Data(format!(
            "weight of frame {i} is {} (must be finite and >= 0)",
            weights[i]
        )));
    }
    if weights.iter().all(|&w| w == 0.0) {
        return Err(LearnError::Data(
            "every weight is 0: nothing to learn from".into(),
        ));
    }
    Ok(())
}

/// Fills `out` with the frames of the history of sample `i` of `samples`,
/// for row `r` of a minibatch: per camera, `obs_horizon` prepared frames,
/// each cropped at a window drawn from `rng`.
fn write_frames(
    samples: &Samples,
    prep: &FramePrep,
    i: usize,
    r: usize,
    rng: &mut ChaCha8Rng,
    out: &mut [Vec<f32>],
) {
    let t = samples.obs_horizon();
    for (camera, buffer) in samples.cameras.iter().zip(out.iter_mut()) {
        let len = prep.len(&camera.key);
        for h in 0..t {
            let frame = samples.history[i * t + h] as usize;
            let offset = crop::random(&camera.key, prep.crop, rng);
            let at = (r * t + h) * len;
            prep.write(
                camera.frame(frame),
                &camera.key,
                offset,
                &mut buffer[at..at + len],
            );
        }
    }
}

/// The loop: minibatches from [`Sampler`] (frames randomly cropped),
/// [`weighted_mean`] of the model's per-sample losses, AdamW with
/// [`TrainConfig::lr_at`], optional EMA.
fn fit<M: Objective>(
    mut model: Conditioned<M>,
    samples: &Samples,
    weights: &[f32],
    config: &TrainConfig,
    prep: Option<FramePrep>,
    mut on_step: impl FnMut(usize, f32) -> ControlFlow<()>,
) -> Result<(Conditioned<M>, TrainLog), LearnError> {
    let t0 = std::time::Instant::now();
    let device = crate::device::compute_device().autodiff();
    let mut optim = AdamWConfig::new()
        .with_weight_decay(config.weight_decay)
        .init();
    let mut average = config.ema.then(|| model.clone().no_grad());
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0062_6174_6368);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x006e_6f69_7365);
    let mut crop_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0000_6372_6f70);
    let sampler = Sampler::new(weights, config.weighting);
    let (ow, aw) = (samples.obs_width, samples.action_width);
    let b = config.batch_size.min(samples.len()).max(1);
    let mut log = TrainLog::default();
    let mut obs = vec![0.0f32; b * ow];
    let mut act = vec![0.0f32; b * aw];
    let mut w = vec![0.0f32; b];
    let t = samples.obs_horizon();
    let frame_shape = |key: &gsr_env::ImageKey, p: &FramePrep| [key.channels, p.crop[0], p.crop[1]];
    let mut frames: Vec<Vec<f32>> = match &prep {
        Some(p) => samples
            .cameras
            .iter()
            .map(|c| vec![0.0; b * t * p.len(&c.key)])
            .collect(),
        None => Vec::new(),
    };
    for step in 0..config.steps {
        for r in 0..b {
            let i = sampler.draw(&mut rng);
            if let Some(p) = &prep {
                write_frames(samples, p, i, r, &mut crop_rng, &mut frames);
            }
            obs[r * ow..(r + 1) * ow].copy_from_slice(&samples.obs[i * ow..(i + 1) * ow]);
            act[r * aw..(r + 1) * aw].copy_from_slice(&samples.actions[i * aw..(i + 1) * aw]);
            w[r] = if config.weighting == Weighting::Loss {
                weights[i]
            } else {
                1.0
            };
        }
        if w.iter().all(|&x| x == 0.0) {
            // A minibatch of zero-weight frames carries no gradient.
            continue;
        }
        let batch = ObsBatch {
            low: (ow > 0)
                .then(|| Tensor::<2>::from_data(TensorData::new(obs.clone(), [b, ow]), &device)),
            images: match &prep {
                Some(p) => samples
                    .cameras
                    .iter()
                    .zip(&frames)
                    .map(|(c, f)| {
                        let [ch, h, w] = frame_shape(&c.key, p);
                        Tensor::<4>::from_data(
                            TensorData::new(f.clone(), [b * t, ch, h, w]),
                            &device,
                        )
                    })
                    .collect(),
                None => Vec::new(),
            },
            batch: b,
        };
        let y = Tensor::<2>::from_data(TensorData::new(act.clone(), [b, aw]), &device);
        let wt = Tensor::<1>::from_data(TensorData::new(w.clone(), [b]), &device);
        let rows = model.condition(batch);
        let loss = weighted_mean(model.head.sample_losses(rows, y, &mut noise_rng), wt);
        let value = crate::nn::finite_loss(&loss, step)?;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(config.lr_at(step), model, grads);
        if let Some(avg) = average.take() {
            average = Some(soft_update(avg, &model, 1.0 - ema_decay(step)));
        }
        if step % 50 == 0 || step + 1 == config.steps {
            log.loss.push((step, value));
        }
        if on_step(step, value).is_break() {
            return Err(LearnError::Cancelled);
        }
    }
    log.seconds = t0.elapsed().as_secs_f64();
    Ok((average.unwrap_or(model).valid(), log))
}
