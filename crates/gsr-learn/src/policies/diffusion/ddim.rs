//! The noise schedule and DDIM sampler of the Diffusion Policy (paper
//! appendix): 100 training steps on a squared-cosine schedule, epsilon
//! prediction, deterministic DDIM (eta = 0) with 10 inference steps, the
//! predicted clean sample clipped to [-1, 1] (actions are normalised to it).
//!
//! Conventions follow the DDIM scheduler Diffusion Policy uses: "leading"
//! timestep spacing (`T/n` apart, ending at 0) and `alpha_bar = 1` after the
//! last step, so the final output is the clipped clean prediction.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Offset `s` of the cosine schedule (Nichol & Dhariwal), keeping the first
/// noise level away from 0.
const COSINE_OFFSET: f64 = 0.008;
/// Largest per-step noise rate, avoiding a singular last step.
const MAX_BETA: f64 = 0.999;

/// Cumulative signal levels `alpha_bar_t` for `t = 0..steps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseSchedule {
    /// `alpha_bar_t = prod_{s <= t} (1 - beta_s)`.
    pub alpha_bar: Vec<f64>,
}

/// The coefficients of one deterministic DDIM update from level `t` to the
/// previous kept level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdimStep {
    /// The timestep the denoiser is queried at.
    pub t: usize,
    /// `sqrt(alpha_bar_t)` and `sqrt(1 - alpha_bar_t)`.
    pub signal: f64,
    /// See `signal`.
    pub noise: f64,
    /// The same two values at the previous level (1 and 0 after the last step).
    pub prev_signal: f64,
    /// See `prev_signal`.
    pub prev_noise: f64,
}

impl NoiseSchedule {
    /// The squared-cosine schedule ("squaredcos_cap_v2"):
    /// `beta_i = min(1 - f((i+1)/T) / f(i/T), 0.999)` with
    /// `f(u) = cos((u + s) / (1 + s) * pi / 2)^2`.
    pub fn squared_cosine(steps: usize) -> Self {
        let f = |u: f64| {
            ((u + COSINE_OFFSET) / (1.0 + COSINE_OFFSET) * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let mut acc = 1.0;
        let alpha_bar = (0..steps)
            .map(|i| {
                let beta = (1.0 - f((i + 1) as f64 / steps as f64) / f(i as f64 / steps as f64))
                    .min(MAX_BETA);
                acc *= 1.0 - beta;
                acc
            })
            .collect();
        Self { alpha_bar }
    }

    /// Training timesteps.
    pub fn steps(&self) -> usize {
        self.alpha_bar.len()
    }

    /// `(sqrt(alpha_bar_t), sqrt(1 - alpha_bar_t))`: the forward process is
    /// `x_t = signal * x_0 + noise * eps`.
    pub fn levels(&self, t: usize) -> (f64, f64) {
        let a = self.alpha_bar[t];
        (a.sqrt(), (1.0 - a).sqrt())
    }

    /// The `inference` DDIM updates, from the noisiest level to 0: timesteps
    /// `k * T / inference` for `k = inference - 1 .. 0`.
    pub fn ddim_steps(&self, inference: usize) -> Vec<DdimStep> {
        let ratio = (self.steps() / inference.max(1)).max(1);
        let kept: Vec<usize> = (0..inference.max(1))
            .map(|k| k * ratio)
            .filter(|&t| t < self.steps())
            .rev()
            .collect();
        kept.iter()
            .map(|&t| {
                let (signal, noise) = self.levels(t);
                let (prev_signal, prev_noise) = match t.checked_sub(ratio) {
                    Some(p) => self.levels(p),
                    None => (1.0, 0.0),
                };
                DdimStep {
                    t,
                    signal,
                    noise,
                    prev_signal,
                    prev_noise,
                }
            })
            .collect()
    }
}

impl DdimStep {
    /// One update of `x` given the predicted noise `eps`: the clean estimate
    /// `x0 = clip((x - noise * eps) / signal, -1, 1)`, then
    /// `x_prev = prev_signal * x0 + prev_noise * eps`.
    pub fn apply<const D: usize>(&self, x: Tensor<D>, eps: Tensor<D>) -> Tensor<D> {
        let x0 = (x - eps.clone().mul_scalar(self.noise))
            .div_scalar(self.signal)
            .clamp(-1.0, 1.0);
        x0.mul_scalar(self.prev_signal) + eps.mul_scalar(self.prev_noise)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_cosine_levels_decrease_from_one_to_nearly_zero() {
        let s = NoiseSchedule::squared_cosine(100);
        assert_eq!(s.steps(), 100);
        assert!(s.alpha_bar.windows(2).all(|w| w[1] < w[0]));
        assert!(s.alpha_bar[0] > 0.999 && s.alpha_bar[0] < 1.0);
        assert!(s.alpha_bar[99] < 1e-6, "{}", s.alpha_bar[99]);
        // alpha_bar_t = f((t+1)/T) / f(0) while no beta is capped.
        let f = |u: f64| {
            ((u + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        assert!((s.alpha_bar[49] - f(0.5) / f(0.0)).abs() < 1e-12);
    }

    #[test]
    fn ddim_visits_leading_timesteps_down_to_zero() {
        let s = NoiseSchedule::squared_cosine(100);
        let steps = s.ddim_steps(10);
        let ts: Vec<usize> = steps.iter().map(|d| d.t).collect();
        assert_eq!(ts, vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(steps[0].prev_signal, s.levels(80).0);
        assert_eq!((steps[9].prev_signal, steps[9].prev_noise), (1.0, 0.0));
    }

    #[test]
    fn ddim_with_the_true_noise_recovers_the_clean_sample() {
        // A denoiser that knows x0 returns the exact noise at every level, and
        // deterministic DDIM then lands on x0.
        let device = Device::flex();
        let s = NoiseSchedule::squared_cosine(100);
        let x0 = Tensor::<1>::from_data(TensorData::new(vec![0.3f32, -0.8, 0.95], [3]), &device);
        let eps = Tensor::<1>::from_data(TensorData::new(vec![1.2f32, -0.4, 0.1], [3]), &device);
        let steps = s.ddim_steps(10);
        let mut x = x0.clone().mul_scalar(steps[0].signal) + eps.clone().mul_scalar(steps[0].noise);
        for step in &steps {
            let oracle = (x.clone() - x0.clone().mul_scalar(step.signal)).div_scalar(step.noise);
            x = step.apply(x, oracle);
        }
        let got = x.into_data().try_to_vec::<f32>().unwrap();
        for (g, want) in got.iter().zip([0.3f32, -0.8, 0.95]) {
            assert!((g - want).abs() < 1e-4, "{got:?}");
        }
    }
}
