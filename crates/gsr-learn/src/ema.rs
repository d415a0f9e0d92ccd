//! Moving averages of network parameters: IQL's Polyak-averaged target
//! critics and the exponential moving average (EMA) of the Diffusion Policy's
//! weights, both `target <- (1 - rate) target + rate online`.

use std::collections::HashMap;

use burn::module::{ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;

/// Collects the float parameters of a module by id.
struct Collect(HashMap<ParamId, TensorData>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.insert(param.id, param.val().into_data());
    }
}

/// Moves every float parameter towards the collected values.
struct Blend<'a> {
    towards: &'a HashMap<ParamId, TensorData>,
    rate: f32,
}

impl ModuleMapper for Blend<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(data) = self.towards.get(&param.id) else {
            return param;
        };
        let rate = self.rate;
        param.map(|p| {
            let q = Tensor::<D>::from_data(data.clone(), &p.device());
            // Detached: the average is a constant, and its graph must not grow.
            (p.mul_scalar(1.0 - rate) + q.mul_scalar(rate)).detach()
        })
    }
}

/// `target <- (1 - rate) target + rate online`, parameter by parameter
/// (matched by id, so `target` must be a clone of `online`'s lineage).
pub fn soft_update<M: Module>(target: M, online: &M, rate: f32) -> M {
    let mut collect = Collect(HashMap::new());
    online.visit(&mut collect);
    target.map(&mut Blend {
        towards: &collect.0,
        rate,
    })
}

/// The EMA decay Diffusion Policy uses after `step` optimiser steps:
/// `1 - (1 + step)^-0.75`, capped at 0.9999, so early weights are forgotten
/// quickly and late ones averaged over thousands of steps.
pub fn ema_decay(step: usize) -> f32 {
    const POWER: f64 = 0.75;
    const MAX_DECAY: f64 = 0.9999;
    (1.0 - (1.0 + step as f64).powf(-POWER)).clamp(0.0, MAX_DECAY) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    fn weights(l: &Linear) -> Vec<f32> {
        l.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn soft_update_blends_every_parameter() {
        let device = Device::flex();
        let online = LinearConfig::new(3, 2).init(&device);
        let target = soft_update(online.clone(), &online, 0.25);
        // Same parameters: blending with itself changes nothing.
        assert_eq!(weights(&target), weights(&online));
        let mut shifted = online.clone();
        shifted.weight = shifted.weight.map(|w| w.add_scalar(4.0));
        let moved = soft_update(online.clone(), &shifted, 0.25);
        for (m, o) in weights(&moved).iter().zip(weights(&online)) {
            assert!((m - (o + 1.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn ema_decay_grows_towards_its_cap() {
        assert_eq!(ema_decay(0), 0.0);
        assert!((ema_decay(999) - (1.0 - 1000f32.powf(-0.75))).abs() < 1e-6);
        assert!(ema_decay(10_000_000) <= 0.9999);
        assert!((1..100).all(|s| ema_decay(s) > ema_decay(s - 1)));
    }
}
