//! Network pieces the policies, the IQL critics and the vision encoders
//! build on alike, so that neither side imports the other: the ReLU MLP,
//! the lock that serialises seeded initialisation, and the check of a
//! training step's loss.

use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;

use crate::error::LearnError;

/// A ReLU multilayer perceptron: `layers` hidden layers of width `hidden`, then
/// a linear output layer. Shared by the MLP policy, the IQL critics and the paper's adapter.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Relu,
}

impl Mlp {
    /// A network from `input` to `output` values.
    pub fn new(input: usize, hidden: usize, layers: usize, output: usize, device: &Device) -> Self {
        let mut widths = vec![input];
        widths.extend(std::iter::repeat_n(hidden, layers));
        widths.push(output);
        Self::with_widths(&widths, device)
    }

    /// A network through layers of `widths` (input first, output last; the
    /// paper's adapter is `[D, 512, 256, 128]`).
    pub fn with_widths(widths: &[usize], device: &Device) -> Self {
        Self {
            layers: widths
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
            activation: Relu::new(),
        }
    }

    /// # Shapes
    /// `[batch, input] -> [batch, output]`
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut x = obs;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = self.activation.forward(x);
            }
        }
        x
    }
}

/// Serialises seeding and initialisation: burn's generator is process-wide,
/// so two initialisations must not interleave.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the initialisation lock (see
/// [`crate::PolicyConfig::init_seeded`]): a seeded initialisation, of a
/// policy, a critic or an encoder, holds it from seeding to its last
/// parameter.
pub(crate) fn init_lock() -> std::sync::MutexGuard<'static, ()> {
    INIT.lock().unwrap_or_else(|e| e.into_inner())
}

/// The value of a step's loss; a non-finite one stops the training with an
/// error instead of writing a network nothing can use.
pub(crate) fn finite_loss(loss: &Tensor<1>, step: usize) -> Result<f32, LearnError> {
    let value = loss
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Data(format!("{e:?}")))?[0];
    if value.is_finite() {
        Ok(value)
    } else {
        Err(LearnError::Data(format!(
            "training diverged: the loss is {value} at step {step} (try a lower learning rate)"
        )))
    }
}
