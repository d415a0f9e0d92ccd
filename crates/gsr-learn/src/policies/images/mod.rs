//! Camera frames as policy inputs, as Diffusion Policy and robomimic build
//! image policies: one encoder per camera, trained from scratch with the
//! policy. Each is a backbone (ResNet-18 with group norm in place of batch
//! norm, or a small stack of patch layers sized for CPUs), a [`SpatialSoftmax`]
//! in place of the average pool, and a linear map to `feature_dim` values.
//! At every step of the observation history the cameras' features are
//! appended to the low-dim keys, and the policy's network (MLP or
//! denoiser) sees the result as its observation.
//!
//! Frames are cropped before they reach the encoder ([`crop`]): a random
//! window in training, the centred one when acting; the crop and the pixel
//! scaling are part of [`VisionConfig`], so a checkpoint records them.

pub mod crop;
pub mod spatial_softmax;

use burn::nn::{GroupNorm, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use gsr_env::ImageKey;
use serde::{Deserialize, Serialize};

pub use self::spatial_softmax::SpatialSoftmax;
use crate::vision::resnet::{ResNetLayout, ResNetWith};

/// The network each camera's frames go through before the spatial softmax.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Backbone {
    /// torchvision's ResNet-18 with group norm (one group per 16 channels),
    /// the paper's and Diffusion Policy's encoder; `width` is its first
    /// stage's channels (64 in torchvision).
    ResNet18 {
        /// Channels of the stem and the first stage.
        width: usize,
    },
    /// Strided convolutions whose kernel is their stride (non-overlapping
    /// patches), each followed by ReLU: a `patch` x `patch` stem to
    /// `channels[0]`, then one 2 x 2 layer per further width; about 1.2
    /// million multiply-adds per 56 px frame where ResNet-18 at 76 px takes
    /// about 200 million, so it trains on a CPU. Each layer is one matrix
    /// product over its input's patches: burn's CPU convolution of 3-channel
    /// frames ran at under 1 GFLOP/s here, and its group norm took as long as
    /// the rest of the stack, so this backbone has neither. Rows and columns
    /// past a layer's last whole patch are left out.
    Patches {
        /// Side of the stem's patches.
        patch: usize,
        /// Output channels of the stem, then of each 2 x 2 layer.
        channels: Vec<usize>,
    },
}

impl Backbone {
    /// The CPU-sized patch stack: 4 x 4 patches to 32 channels, then 2 x 2 to 64.
    pub fn small() -> Self {
        Backbone::Patches {
            patch: 4,
            channels: vec![32, 64],
        }
    }

    /// The smallest frame side it takes (one patch of every layer).
    fn least_side(&self) -> usize {
        match self {
            Backbone::Patches { patch, channels } => patch << (channels.len() - 1),
            Backbone::ResNet18 { .. } => 1,
        }
    }

    /// The paper's ResNet-18.
    pub fn resnet18() -> Self {
        Backbone::ResNet18 { width: 64 }
    }
}

/// How a policy sees camera frames (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VisionConfig {
    /// The network before the spatial softmax.
    pub backbone: Backbone,
    /// Keypoints of the spatial softmax (robomimic and Diffusion Policy: 32).
    pub keypoints: usize,
    /// Values per camera and step after the linear map (robomimic: 64).
    pub feature_dim: usize,
    /// `[height, width]` of the crop windows; unset, each side is
    /// `round(side * 76 / 84)` of the smallest camera's frames (84 px to
    /// 76 px, as Diffusion Policy), fixed when training starts.
    pub crop: Option<[usize; 2]>,
    /// Pixels are scaled to [0, 1], then shifted by this mean...
    pub pixel_mean: f32,
    /// ...and divided by this standard deviation (defaults map [0, 1] to [-1, 1]).
    pub pixel_std: f32,
}

impl Default for VisionConfig {
    fn default() -> Self {
        Self {
            backbone: Backbone::small(),
            keypoints: 32,
            feature_dim: 64,
            crop: None,
            pixel_mean: 0.5,
            pixel_std: 0.5,
        }
    }
}

impl VisionConfig {
    /// Checks the sizes that do not depend on the frames.
    pub fn validate(&self) -> Result<(), String> {
        if self.keypoints == 0 || self.feature_dim == 0 {
            return Err("the image encoder needs keypoints >= 1 and feature_dim >= 1".into());
        }
        if !(self.pixel_std.is_finite() && self.pixel_std > 0.0 && self.pixel_mean.is_finite()) {
            return Err(format!(
                "pixel_std must be finite and > 0 and pixel_mean finite (got {} and {})",
                self.pixel_std, self.pixel_mean
            ));
        }
        match &self.backbone {
            Backbone::Patches { patch, channels }
                if *patch == 0
                    || channels.is_empty()
                    || channels.len() > 8
                    || channels.contains(&0) =>
            {
                Err(
                    "the patch backbone needs a patch >= 1 and 1 to 8 layers of at least 1 channel"
                        .into(),
                )
            }
            Backbone::ResNet18 { width: 0 } => Err("ResNet-18 needs a width of at least 1".into()),
            _ => Ok(()),
        }
    }

    /// The crop for frames of `images`: the one set, checked against every
    /// camera, or the default of the smallest camera.
    pub fn crop_for(&self, images: &[ImageKey]) -> Result<[usize; 2], String> {
        let smallest = |side: fn(&ImageKey) -> usize| images.iter().map(side).min().unwrap_or(0);
        let crop = self.crop.unwrap_or_else(|| {
            let shrink = |side: usize| ((side * 76 + 42) / 84).max(1);
            [
                shrink(smallest(|k| k.height)),
                shrink(smallest(|k| k.width)),
            ]
        });
        let least = self.backbone.least_side();
        if crop[0] < least || crop[1] < least {
            return Err(format!(
                "the crop {}x{} is smaller than the backbone's least frame of {least}x{least}",
                crop[0], crop[1]
            ));
        }
        for key in images {
            if crop[0] > key.height || crop[1] > key.width {
                return Err(format!(
                    "the crop {}x{} is larger than the {}x{} frames of '{}'",
                    crop[0], crop[1], key.height, key.width, key.name
                ));
            }
            if matches!(self.backbone, Backbone::ResNet18 { .. }) && key.channels != 3 {
                return Err(format!(
                    "ResNet-18 takes RGB frames; '{}' has {} channels",
                    key.name, key.channels
                ));
            }
        }
        Ok(crop)
    }

    /// The encoders of `images`, one per camera.
    pub fn init(&self, images: &[ImageKey], device: &Device) -> ImageEncoder {
        ImageEncoder {
            cameras: images
                .iter()
                .map(|key| CameraEncoder::new(self, key.channels, device))
                .collect(),
        }
    }
}

/// How frames become encoder inputs: the crop window and the pixel scaling
/// (see [`crop::write_window`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePrep {
    /// `[height, width]` of the window.
    pub crop: [usize; 2],
    /// Mean and standard deviation of the scaled pixels.
    pub scale: (f32, f32),
}

impl FramePrep {
    /// The preparation of `vision` for frames of `images`.
    pub fn of(vision: &VisionConfig, images: &[ImageKey]) -> Result<Self, String> {
        Ok(Self {
            crop: vision.crop_for(images)?,
            scale: (vision.pixel_mean, vision.pixel_std),
        })
    }

    /// Values of one prepared frame of `key`.
    pub fn len(&self, key: &ImageKey) -> usize {
        key.channels * self.crop[0] * self.crop[1]
    }

    /// Writes the window at `offset` of `frame` into `out`.
    pub fn write(&self, frame: &[u8], key: &ImageKey, offset: crop::Offset, out: &mut [f32]) {
        crop::write_window(frame, key, self.crop, offset, self.scale, out);
    }
}

/// A convolution of kernel and stride `patch` as one matrix product over
/// the frame's non-overlapping patches.
#[derive(Module, Debug)]
pub struct PatchStem {
    project: Linear,
    #[module(skip)]
    patch: usize,
}

impl PatchStem {
    fn new(channels: usize, patch: usize, outputs: usize, device: &Device) -> Self {
        Self {
            project: LinearConfig::new(channels * patch * patch, outputs).init(device),
            patch,
        }
    }

    /// `[N, C, H, W]` to `[N, outputs, H / patch, W / patch]` (rounded down).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let p = self.patch;
        let [n, c, h, w] = x.dims();
        let (rows, cols) = (h / p, w / p);
        let x = if rows * p != h || cols * p != w {
            x.slice([0..n, 0..c, 0..rows * p, 0..cols * p])
        } else {
            x
        };
        let patches = x
            .reshape([n, c, rows, p, cols, p])
            .permute([0, 2, 4, 1, 3, 5])
            .reshape([n * rows * cols, c * p * p]);
        let out = self.project.forward(patches);
        let d = out.dims()[1];
        out.reshape([n, rows, cols, d]).permute([0, 3, 1, 2])
    }
}

/// The layers of [`Backbone::Patches`].
#[derive(Module, Debug)]
pub struct PatchStack {
    layers: Vec<PatchStem>,
}

impl PatchStack {
    fn new(input: usize, patch: usize, channels: &[usize], device: &Device) -> Self {
        let mut layers = vec![PatchStem::new(input, patch, channels[0], device)];
        for pair in channels.windows(2) {
            layers.push(PatchStem::new(pair[0], 2, pair[1], device));
        }
        Self { layers }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.layers
            .iter()
            .fold(x, |x, layer| relu(layer.forward(x)))
    }
}

/// A backbone network (one per camera, made once: the size of the variants
/// does not matter, and burn's modules cannot be boxed).
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum BackboneNet {
    /// ResNet-18 with group norm.
    ResNet(ResNetWith<GroupNorm>),
    /// The small patch stack.
    Patches(PatchStack),
}

impl BackboneNet {
    /// `[batch, C, h, w]` to the feature map before pooling.
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            BackboneNet::ResNet(net) => net.feature_map(x),
            BackboneNet::Patches(net) => net.forward(x),
        }
    }
}

/// One camera's encoder: backbone, spatial softmax, linear map.
#[derive(Module, Debug)]
pub struct CameraEncoder {
    backbone: BackboneNet,
    pool: SpatialSoftmax,
    project: Linear,
}

impl CameraEncoder {
    fn new(config: &VisionConfig, channels: usize, device: &Device) -> Self {
        let (backbone, maps) = match &config.backbone {
            Backbone::ResNet18 { width } => {
                let layout = ResNetLayout {
                    depth: 18,
                    width: *width,
                };
                let net = layout
                    .init_with::<GroupNorm>(device)
                    .expect("ResNet-18 of a validated width");
                (BackboneNet::ResNet(net), layout.embedding_dim())
            }
            Backbone::Patches { patch, channels: c } => (
                BackboneNet::Patches(PatchStack::new(channels, *patch, c, device)),
                *c.last().expect("validated: at least one layer"),
            ),
        };
        Self {
            backbone,
            pool: SpatialSoftmax::new(maps, config.keypoints, device),
            project: LinearConfig::new(2 * config.keypoints, config.feature_dim).init(device),
        }
    }

    /// # Shapes
    /// `[frames, C, h, w]` cropped, scaled frames to `[frames, feature_dim]`.
    pub fn forward(&self, frames: Tensor<4>) -> Tensor<2> {
        self.project
            .forward(self.pool.forward(self.backbone.forward(frames)))
    }
}

/// The encoders of all cameras.
#[derive(Module, Debug)]
pub struct ImageEncoder {
    cameras: Vec<CameraEncoder>,
}

impl ImageEncoder {
    /// One tensor `[frames, C, h, w]` per camera (the same frames of each)
    /// to `[frames, cameras * feature_dim]`, the cameras in order.
    pub fn forward(&self, images: Vec<Tensor<4>>) -> Tensor<2> {
        let features = self
            .cameras
            .iter()
            .zip(images)
            .map(|(encoder, frames)| encoder.forward(frames))
            .collect();
        Tensor::cat(features, 1)
    }
}

/// A minibatch of observations: the normalised low-dim rows
/// `[batch, obs_horizon * obs_dim]` (none when the policy sees no low-dim
/// key) and, per camera, the cropped frames `[batch * obs_horizon, C, h,
/// w]`, sample by sample and oldest first within a sample.
#[derive(Debug, Clone)]
pub struct ObsBatch {
    /// Low-dim rows.
    pub low: Option<Tensor<2>>,
    /// Frames per camera.
    pub images: Vec<Tensor<4>>,
    /// Samples in the batch.
    pub batch: usize,
}

/// Widths the conditioning reshapes by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CondDims {
    /// Observations per sample.
    pub obs_horizon: usize,
    /// Low-dim values per observation.
    pub obs_dim: usize,
}

/// A policy network `head` behind the image encoders: at every step of the
/// history, the cameras' features follow the low-dim keys, and `head` sees
/// rows of `obs_horizon * (obs_dim + cameras * feature_dim)` values.
#[derive(Module, Debug)]
pub struct Conditioned<M: Module> {
    /// The cameras' encoders (none for a low-dim policy).
    pub images: Option<ImageEncoder>,
    /// The policy's network.
    pub head: M,
    #[module(skip)]
    dims: CondDims,
}

impl<M: Module> Conditioned<M> {
    /// `head` behind `images`.
    pub fn new(images: Option<ImageEncoder>, head: M, dims: CondDims) -> Self {
        Self { images, head, dims }
    }

    /// The head's observation rows for `obs`.
    pub fn condition(&self, obs: ObsBatch) -> Tensor<2> {
        let CondDims {
            obs_horizon,
            obs_dim,
        } = self.dims;
        let batch = obs.batch;
        let Some(encoder) = &self.images else {
            return obs.low.expect("a low-dim policy gets low-dim rows");
        };
        let features = encoder.forward(obs.images);
        let width = features.dims()[1];
        let features = features.reshape([batch, obs_horizon, width]);
        let rows = match obs.low {
            Some(low) if obs_dim > 0 => Tensor::cat(
                vec![low.reshape([batch, obs_horizon, obs_dim]), features],
                2,
            ),
            _ => features,
        };
        rows.reshape([batch, obs_horizon * (obs_dim + width)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;

    #[test]
    fn the_patch_stem_is_the_convolution_it_stands_for() {
        let device = Device::default();
        let stem = PatchStem::new(2, 2, 3, &device);
        // The same weights as a 2x2 convolution of stride 2: the linear map's
        // input index (channel, row, column) is the kernel's.
        let weight = stem.project.weight.val().transpose().reshape([3, 2, 2, 2]);
        let mut conv = Conv2dConfig::new([2, 3], [2, 2])
            .with_stride([2, 2])
            .init(&device);
        conv.weight = Param::from_tensor(weight);
        conv.bias = stem
            .project
            .bias
            .as_ref()
            .map(|b| Param::from_tensor(b.val()));
        // 5 columns: the last one is past the last whole patch and left out.
        let x = Tensor::<4>::random([2, 2, 4, 5], burn::tensor::Distribution::Default, &device);
        let got = stem.forward(x.clone());
        assert_eq!(got.dims(), [2, 3, 2, 2]);
        let want = conv.forward(x.slice([0..2, 0..2, 0..4, 0..4]));
        let diff: f32 = (got - want).abs().max().into_scalar();
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn crops_default_to_76_of_84_and_must_fit_every_camera() {
        let key = |name: &str, h: usize, w: usize| ImageKey {
            name: name.into(),
            height: h,
            width: w,
            channels: 3,
        };
        let vision = VisionConfig::default();
        assert_eq!(vision.crop_for(&[key("a", 84, 84)]), Ok([76, 76]));
        assert_eq!(
            vision.crop_for(&[key("a", 64, 64), key("b", 96, 80)]),
            Ok([58, 58])
        );
        let fixed = VisionConfig {
            crop: Some([60, 60]),
            ..VisionConfig::default()
        };
        let err = fixed
            .crop_for(&[key("a", 64, 64), key("b", 48, 64)])
            .unwrap_err();
        assert!(err.contains("larger than the 48x64 frames of 'b'"), "{err}");
        let tiny = VisionConfig {
            crop: Some([3, 3]),
            ..VisionConfig::default()
        };
        let err = tiny.crop_for(&[key("a", 8, 8)]).unwrap_err();
        assert!(err.contains("backbone's least frame of 8x8"), "{err}");
    }
}
