//! A small convolutional encoder trained on the dataset's own frames with
//! the time-contrastive objective ([`super::contrastive`]): features for
//! image datasets on a machine with no pretrained weights at all.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use super::contrastive::Embed;
use crate::error::LearnError;

/// Sizes of [`ConvEncoder`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConvEncoderConfig {
    /// Output channels of each 3x3 stride-2 convolution.
    pub channels: Vec<usize>,
    /// Values per embedding.
    pub embedding_dim: usize,
    /// Frames are resized so that their shorter side has this many pixels.
    pub image_size: usize,
}

impl Default for ConvEncoderConfig {
    fn default() -> Self {
        Self {
            channels: vec![16, 32, 64, 64],
            embedding_dim: 32,
            image_size: 32,
        }
    }
}

impl ConvEncoderConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |text: &str| Err(LearnError::Config(text.into()));
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad("the convolutional encoder needs layers of at least 1 channel");
        }
        if self.embedding_dim == 0 || self.image_size < 8 {
            return bad("embedding_dim must be >= 1 and image_size >= 8");
        }
        Ok(())
    }

    /// A fresh network for prepared frames of `input_channels x height x
    /// width`, seeded.
    pub fn init_seeded(
        &self,
        (input_channels, height, width): (usize, usize, usize),
        device: &Device,
        seed: u64,
    ) -> ConvEncoder {
        let _guard = crate::nn::init_lock();
        device.seed(seed);
        let mut inputs = input_channels;
        let (mut h, mut w) = (height, width);
        let mut convs = Vec::new();
        for &c in &self.channels {
            // A 3x3 stride-2 convolution with padding 1 halves a side, rounding up.
            (h, w) = (h.div_ceil(2), w.div_ceil(2));
            convs.push(
                Conv2dConfig::new([inputs, c], [3, 3])
                    .with_stride([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
            );
            inputs = c;
        }
        let net = ConvEncoder {
            convs,
            head: LinearConfig::new(inputs * h * w, self.embedding_dim).init(device),
        };
        // Parameters are created lazily: touch them all while the seed holds.
        let _ = net.embed(Tensor::zeros([1, input_channels, height, width], device));
        net
    }
}

/// 3x3 stride-2 convolutions with ReLU, then a linear head on the whole
/// last feature map (flattened, so the embedding keeps where things are in
/// the frame; a global average would not).
#[derive(Module, Debug)]
pub struct ConvEncoder {
    convs: Vec<Conv2d>,
    head: Linear,
}

impl Embed<4> for ConvEncoder {
    /// `[batch, C, H, W]` prepared frames to `[batch, embedding_dim]`.
    fn embed(&self, input: Tensor<4>) -> Tensor<2> {
        let mut x = input;
        for conv in &self.convs {
            x = relu(conv.forward(x));
        }
        let [b, c, h, w] = x.dims();
        self.head.forward(x.reshape([b, c * h * w]))
    }
}
