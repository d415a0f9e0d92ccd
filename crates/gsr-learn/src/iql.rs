//! IQL advantage weights, the paper's "IQL-DP" baseline: twin Q and a V
//! network on the same features GSR uses, expectile regression for V, a
//! Polyak-averaged target Q, discount 0.99, sparse success reward. The BC
//! weights are `exp(beta * A)` clipped at `max_weight`, with
//! `A = min(Q1, Q2)(s, a) - V(s)`.
//!
//! Note: this is the multiplying form of the IQL paper (Kostrikov et al.);
//! robomimic's IQL divides by beta instead (`exp(A / beta)`).

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::ema::soft_update;
use crate::error::LearnError;
use crate::nn::Mlp;

/// IQL settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IqlConfig {
    /// Hidden width of each network.
    pub hidden: usize,
    /// Hidden layers of each network.
    pub layers: usize,
    /// Expectile `tau` of the V regression (0.7 default; 0.9 is also used).
    pub expectile: f32,
    /// Discount.
    pub discount: f32,
    /// Inverse temperature of the advantage weights, `exp(beta * A)`.
    pub beta: f32,
    /// Polyak rate of the target Q networks.
    pub polyak: f32,
    /// Gradient steps.
    pub steps: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// Upper clip of the weights.
    pub max_weight: f32,
    /// Seed.
    pub seed: u64,
}

impl Default for IqlConfig {
    fn default() -> Self {
        Self {
            hidden: 256,
            layers: 2,
            expectile: 0.7,
            discount: 0.99,
            beta: 3.0,
            polyak: 0.005,
            steps: 3000,
            batch_size: 256,
            lr: 3e-4,
            max_weight: 100.0,
            seed: 0,
        }
    }
}

impl IqlConfig {
    /// Checks every setting, naming the one at fault.
    pub fn validate(&self) -> Result<(), LearnError> {
        let checks: [(&str, f64, bool, &str); 8] = [
            (
                "IQL expectile",
                self.expectile as f64,
                self.expectile > 0.0 && self.expectile < 1.0,
                "in (0, 1)",
            ),
            (
                "IQL discount",
                self.discount as f64,
                (0.0..=1.0).contains(&self.discount),
                "in [0, 1]",
            ),
            (
                "IQL beta",
                self.beta as f64,
                self.beta.is_finite() && self.beta >= 0.0,
                "finite and >= 0",
            ),
            (
                "IQL polyak rate",
                self.polyak as f64,
                self.polyak > 0.0 && self.polyak <= 1.0,
                "in (0, 1]",
            ),
            (
                "IQL learning rate",
                self.lr,
                self.lr.is_finite() && self.lr > 0.0,
                "finite and > 0",
            ),
            (
                "IQL max weight",
                self.max_weight as f64,
                self.max_weight.is_finite() && self.max_weight > 0.0,
                "finite and > 0",
            ),
            ("IQL steps", self.steps as f64, self.steps > 0, "at least 1"),
            (
                "IQL batch size / width",
                self.batch_size.min(self.hidden) as f64,
                self.batch_size > 0 && self.hidden > 0,
                "at least 1",
            ),
        ];
        match checks.iter().find(|c| !c.2) {
            Some((what, value, _, need)) => Err(LearnError::Data(format!(
                "{what} is {value}; it must be {need}"
            ))),
            None => Ok(()),
        }
    }
}

/// A scalar-valued network (V or one Q).
fn critic(input: usize, cfg: &IqlConfig, device: &Device) -> Mlp {
    Mlp::new(input, cfg.hidden, cfg.layers, 1, device)
}

/// `[batch, input] -> [batch]` values of a critic.
fn value(net: &Mlp, x: Tensor<2>) -> Tensor<1> {
    net.forward(x).squeeze_dim::<1>(1)
}

/// Twin Q networks on `[obs, action]`.
#[derive(Module, Debug)]
pub struct TwinQ {
    q1: Mlp,
    q2: Mlp,
}

impl TwinQ {
    fn min(&self, x: Tensor<2>) -> Tensor<1> {
        value(&self.q1, x.clone()).min_pair(value(&self.q2, x))
    }
}

/// One episode for IQL: per-frame observations, per-frame actions, success.
pub type EpisodeOutcome = (Vec<Vec<f32>>, Vec<Vec<f32>>, bool);

/// Transitions of a dataset: `(s, a, r, s', done)` per frame, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transitions {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// `n x obs_dim`.
    pub obs: Vec<f32>,
    /// `n x action_dim`.
    pub actions: Vec<f32>,
    /// `n x obs_dim`; the last frame of an episode repeats its own observation.
    pub next_obs: Vec<f32>,
    /// 1 on the last frame of a successful episode, else 0 (sparse success reward).
    pub reward: Vec<f32>,
    /// 1 on the last frame of every episode.
    pub done: Vec<f32>,
}

impl Transitions {
    /// Builds the transitions of episodes `(observations, actions, success)`.
    pub fn new(episodes: &[EpisodeOutcome]) -> Self {
        let mut t = Self::default();
        for (obs, act, success) in episodes {
            t.obs_dim = obs[0].len();
            t.action_dim = act[0].len();
            let n = obs.len();
            for i in 0..n {
                let last = i + 1 == n;
                t.obs.extend(&obs[i]);
                t.actions.extend(&act[i]);
                t.next_obs.extend(&obs[if last { i } else { i + 1 }]);
                t.reward.push(if last && *success { 1.0 } else { 0.0 });
                t.done.push(if last { 1.0 } else { 0.0 });
            }
        }
        t
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
}

/// `mean(|tau - 1(u < 0)| u^2)`: the asymmetric squared loss of expectile regression.
pub fn expectile_loss(u: Tensor<1>, tau: f32) -> Tensor<1> {
    let below = u.clone().lower_elem(0.0).float();
    let weight = below.mul_scalar(1.0 - 2.0 * tau).add_scalar(tau);
    (weight * u.powi_scalar(2)).mean()
}

fn rows(data: &[f32], width: usize, idx: &[usize]) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| data[i * width..(i + 1) * width].iter().copied())
        .collect()
}

fn scalar(t: Tensor<1>) -> f32 {
    t.into_data().try_to_vec::<f32>().map_or(f32::NAN, |v| v[0])
}

/// Trains the IQL critics on `t` and returns one weight per transition,
/// `min(exp(beta * A), max_weight)`, and the final (V, Q) losses.
/// `cancelled` is asked before every step; `true` stops the training with
/// [`LearnError::Cancelled`].
pub fn iql_weights(
    t: &Transitions,
    cfg: &IqlConfig,
    cancelled: &dyn Fn() -> bool,
) -> Result<(Vec<f32>, (f32, f32)), LearnError> {
    cfg.validate()?;
    if t.is_empty() {
        return Err(LearnError::Data("no transitions for IQL".into()));
    }
    let device = crate::device::compute_device().autodiff();
    let (od, ad) = (t.obs_dim, t.action_dim);
    let (mut v, mut q) = {
        let _guard = crate::nn::init_lock();
        device.seed(cfg.seed);
        let v = critic(od, cfg, &device);
        let q = TwinQ {
            q1: critic(od + ad, cfg, &device),
            q2: critic(od + ad, cfg, &device),
        };
        // Parameters are created lazily: touch them while the seed holds.
        let _ = v.forward(Tensor::zeros([1, od], &device));
        let _ = q.min(Tensor::zeros([1, od + ad], &device));
        (v, q)
    };
    let mut target = q.clone().no_grad();
    let mut v_opt = AdamWConfig::new().init();
    let mut q_opt = AdamWConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x0069_716c);
    let b = cfg.batch_size.min(t.len()).max(1);
    let sa = |idx: &[usize], device: &Device| {
        let mut x: Vec<f32> = Vec::with_capacity(idx.len() * (od + ad));
        for &i in idx {
            x.extend(&t.obs[i * od..(i + 1) * od]);
            x.extend(&t.actions[i * ad..(i + 1) * ad]);
        }
        Tensor::<2>::from_data(TensorData::new(x, [idx.len(), od + ad]), device)
    };
    let mut losses = (f32::NAN, f32::NAN);
    for _ in 0..cfg.steps {
        if cancelled() {
            return Err(LearnError::Cancelled);
        }
        let idx: Vec<usize> = (0..b).map(|_| rng.random_range(0..t.len())).collect();
        let s = Tensor::<2>::from_data(TensorData::new(rows(&t.obs, od, &idx), [b, od]), &device);
        let s2 = Tensor::<2>::from_data(
            TensorData::new(rows(&t.next_obs, od, &idx), [b, od]),
            &device,
        );
        let r = Tensor::<1>::from_data(TensorData::new(rows(&t.reward, 1, &idx), [b]), &device);
        let d = Tensor::<1>::from_data(TensorData::new(rows(&t.done, 1, &idx), [b]), &device);
        let x = sa(&idx, &device);
        // V: expectile regression towards the target twin minimum.
        let q_target = target.min(x.clone()).detach();
        let v_loss = expectile_loss(q_target - value(&v, s), cfg.expectile);
        losses.0 = scalar(v_loss.clone());
        let grads = GradientsParams::from_grads(v_loss.backward(), &v);
        v = v_opt.step(cfg.lr, v, grads);
        // Q: one-step TD towards r + gamma (1 - done) V(s').
        let y = (r + d.neg().add_scalar(1.0) * value(&v, s2).detach().mul_scalar(cfg.discount))
            .detach();
        let q_loss = (value(&q.q1, x.clone()) - y.clone()).powi_scalar(2).mean()
            + (value(&q.q2, x) - y).powi_scalar(2).mean();
        losses.1 = scalar(q_loss.clone());
        let grads = GradientsParams::from_grads(q_loss.backward(), &q);
        q = q_opt.step(cfg.lr, q, grads);
        target = soft_update(target, &q, cfg.polyak);
    }
    let (q, v) = (q.valid(), v.valid());
    let plain = crate::device::compute_device();
    let mut weights = Vec::with_capacity(t.len());
    for start in (0..t.len()).step_by(4096) {
        let idx: Vec<usize> = (start..(start + 4096).min(t.len())).collect();
        let s = Tensor::<2>::from_data(
            TensorData::new(rows(&t.obs, od, &idx), [idx.len(), od]),
            &plain,
        );
        let adv = q.min(sa(&idx, &plain)) - value(&v, s);
        let adv = adv
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| LearnError::Data(format!("{e:?}")))?;
        weights.extend(adv.iter().map(|a| (cfg.beta * a).exp().min(cfg.max_weight)));
    }
    Ok((weights, losses))
}
