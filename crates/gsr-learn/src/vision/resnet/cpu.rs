//! A pretrained ResNet for embedding only: the same function as
//! [`ResNet::forward`] in eval mode, computed the way CPU inference engines
//! compute it, because burn's CPU convolution is built for training.
//!
//! - **Batch norm folded into the convolutions.** In eval mode a batch norm
//!   is an affine map per channel, `y = s (x - mean) + beta` with
//!   `s = gamma / sqrt(var + eps)`, so it becomes the convolution's weights
//!   scaled by `s` and a bias `beta - s mean`. burn applies it as four more
//!   passes over every feature map (subtract, divide, multiply, add).
//! - **Channels last, one matrix product per convolution.** Feature maps are
//!   kept `[batch, H, W, C]`, so a convolution is one product of the
//!   patches (im2col rows, each `kernel^2 C` values gathered as contiguous
//!   runs of `C`) with the `[kernel^2 C, C_out]` weights, written straight
//!   into the output's rows; a 1x1 convolution of stride 1 multiplies the
//!   input rows themselves. burn's flex backend transposes every input to
//!   channels-last and every output back, and multiplies 512 output pixels
//!   at a time.
//! - **The bias, the shortcut and the ReLU in one pass** over each block of
//!   output rows while it is in cache.
//!
//! The products run on faer's kernels on the calling thread
//! ([`crate::vision::inference`]); callers run one batch per thread, as
//! `gsr embed` does. Policies' encoders train through burn and do not use
//! this.

use burn::nn::BatchNorm;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use ndarray::{Array2, ArrayView4};

use super::{Block, ResNet};
use crate::vision::elementwise::finish_rows;
use crate::vision::inference::{Buffers, Spares, product, values};

/// At most this many patch values are gathered at a time (16 MiB of f32),
/// so memory stays bounded at any input size while each product is large
/// enough (at least 900 rows in ResNet-18) that packing the weights once per
/// product costs little.
const MAX_PATCH_VALUES: usize = 1 << 22;

/// Feature maps of a batch, channels last: `data[((b H + y) W + x) C + c]`.
struct Maps {
    batch: usize,
    height: usize,
    width: usize,
    channels: usize,
    data: Vec<f32>,
}

/// A convolution with its batch norm folded in (see the module docs).
struct FoldedConv {
    kernel: usize,
    stride: usize,
    pad: usize,
    inputs: usize,
    outputs: usize,
    /// `[kernel^2 inputs, outputs]`, row-major, rows ordered (ky, kx, c_in)
    /// as the patches are gathered.
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl FoldedConv {
    fn fold(conv: &Conv2d, bn: &BatchNorm) -> Result<Self, String> {
        let [outputs, inputs, kh, kw] = conv.weight.val().dims();
        let [sy, sx] = conv.stride;
        let pad = match conv.padding {
            PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => t,
            PaddingConfig2d::Valid => 0,
            _ => return Err("a ResNet convolution with uneven padding".into()),
        };
        if kh != kw || sy != sx || conv.groups != 1 || conv.dilation != [1, 1] {
            return Err(format!(
                "a {kh}x{kw} convolution of stride {sy}x{sx}, {} groups, dilation {:?} is not a ResNet's",
                conv.groups, conv.dilation
            ));
        }
        let w = values(conv.weight.val())?;
        let gamma = values(bn.gamma.val())?;
        let beta = values(bn.beta.val())?;
        let mean = values(bn.running_mean.value())?;
        let var = values(bn.running_var.value())?;
        let scale: Vec<f64> = gamma
            .iter()
            .zip(&var)
            .map(|(&g, &v)| g as f64 / (v as f64 + bn.epsilon).sqrt())
            .collect();
        let taps = kh * kw;
        let mut weight = vec![0.0f32; taps * inputs * outputs];
        for (o, &s) in scale.iter().enumerate() {
            for c in 0..inputs {
                for t in 0..taps {
                    weight[(t * inputs + c) * outputs + o] =
                        (w[(o * inputs + c) * taps + t] as f64 * s) as f32;
                }
            }
        }
        let bias = scale
            .iter()
            .zip(beta.iter().zip(&mean))
            .map(|(&s, (&b, &m))| (b as f64 - s * m as f64) as f32)
            .collect();
        Ok(Self {
            kernel: kh,
            stride: sy,
            pad,
            inputs,
            outputs,
            weight,
            bias,
        })
    }

    fn out_size(&self, size: usize) -> usize {
        (size + 2 * self.pad - self.kernel) / self.stride + 1
    }

    /// The convolution of `x`, plus `shortcut` (same shape as the output)
    /// where given, then a ReLU where `relu`.
    fn apply(&self, x: &Maps, shortcut: Option<&Maps>, relu: bool, buffers: &mut Buffers) -> Maps {
        debug_assert_eq!(x.channels, self.inputs);
        let (height, width) = (self.out_size(x.height), self.out_size(x.width));
        let pixels = x.batch * height * width;
        let depth = self.kernel * self.kernel * self.inputs;
        let n = self.outputs;
        let mut out = buffers.take(pixels * n);
        let direct = self.kernel == 1 && self.stride == 1 && self.pad == 0;
        let rows_per_block = (MAX_PATCH_VALUES / depth).clamp(1, pixels.max(1));
        let mut patches = buffers.take(if direct { 0 } else { rows_per_block * depth });
        for start in (0..pixels).step_by(rows_per_block) {
            let rows = rows_per_block.min(pixels - start);
            let lhs = if direct {
                &x.data[start * depth..(start + rows) * depth]
            } else {
                self.gather(x, height, width, start, &mut patches[..rows * depth]);
                &patches[..rows * depth]
            };
            let block = &mut out[start * n..(start + rows) * n];
            product(block, lhs, &self.weight, depth, n);
            let added = shortcut.map(|s| &s.data[start * n..(start + rows) * n]);
            finish_rows(block, &self.bias, added, relu);
        }
        buffers.give(patches);
        Maps {
            batch: x.batch,
            height,
            width,
            channels: n,
            data: out,
        }
    }

    /// The patches of output pixels `start..` (as many as `patches` holds
    /// rows of `kernel^2 C`), zeros where a tap falls in the padding.
    fn gather(&self, x: &Maps, height: usize, width: usize, start: usize, patches: &mut [f32]) {
        let c = self.inputs;
        let k = self.kernel;
        for (r, row) in patches.chunks_exact_mut(k * k * c).enumerate() {
            let pixel = start + r;
            let (b, rest) = (pixel / (height * width), pixel % (height * width));
            let (oy, ox) = (rest / width, rest % width);
            let left = (ox * self.stride) as isize - self.pad as isize;
            for ky in 0..k {
                let iy = (oy * self.stride + ky) as isize - self.pad as isize;
                let taps = &mut row[ky * k * c..(ky + 1) * k * c];
                if iy < 0 || iy as usize >= x.height {
                    taps.fill(0.0);
                    continue;
                }
                let line = (b * x.height + iy as usize) * x.width;
                if left >= 0 && left as usize + k <= x.width {
                    // The row's taps are adjacent pixels: one run of k C values.
                    let at = (line + left as usize) * c;
                    taps.copy_from_slice(&x.data[at..at + k * c]);
                    continue;
                }
                for (kx, tap) in taps.chunks_exact_mut(c).enumerate() {
                    let ix = left + kx as isize;
                    if ix < 0 || ix as usize >= x.width {
                        tap.fill(0.0);
                    } else {
                        let at = (line + ix as usize) * c;
                        tap.copy_from_slice(&x.data[at..at + c]);
                    }
                }
            }
        }
    }
}

/// A residual block with its batch norms folded in.
struct FrozenBlock {
    convs: Vec<FoldedConv>,
    downsample: Option<FoldedConv>,
}

impl FrozenBlock {
    fn fold(block: &Block<BatchNorm>) -> Result<Self, String> {
        let mut convs = vec![
            FoldedConv::fold(&block.conv1, &block.bn1)?,
            FoldedConv::fold(&block.conv2, &block.bn2)?,
        ];
        if let (Some(conv3), Some(bn3)) = (&block.conv3, &block.bn3) {
            convs.push(FoldedConv::fold(conv3, bn3)?);
        }
        let downsample = match &block.downsample {
            Some(d) => Some(FoldedConv::fold(&d.conv, &d.bn)?),
            None => None,
        };
        Ok(Self { convs, downsample })
    }

    /// ReLU after each convolution; the last one adds the shortcut first.
    /// `x`'s buffer and the block's intermediate ones go back to `buffers`.
    fn forward(&self, x: Maps, buffers: &mut Buffers) -> Maps {
        let shortcut = self
            .downsample
            .as_ref()
            .map(|d| d.apply(&x, None, false, buffers));
        let (last, inner) = self.convs.split_last().expect("two or three convolutions");
        let mut y: Option<Maps> = None;
        for conv in inner {
            let next = conv.apply(y.as_ref().unwrap_or(&x), None, true, buffers);
            if let Some(done) = y.replace(next) {
                buffers.give(done.data);
            }
        }
        let y = y.expect("at least one inner convolution");
        let out = last.apply(&y, Some(shortcut.as_ref().unwrap_or(&x)), true, buffers);
        buffers.give(y.data);
        buffers.give(x.data);
        if let Some(s) = shortcut {
            buffers.give(s.data);
        }
        out
    }
}

/// A pretrained ResNet folded for inference (see the module docs).
pub struct CpuResNet {
    stem: FoldedConv,
    blocks: Vec<FrozenBlock>,
    /// One set of buffers per batch in flight, kept for the next batch.
    spare: Spares,
}

impl CpuResNet {
    /// Folds `net`'s batch norms (with their running statistics) into its
    /// convolutions.
    pub fn fold(net: &ResNet) -> Result<Self, String> {
        let blocks = [&net.layer1, &net.layer2, &net.layer3, &net.layer4]
            .into_iter()
            .flatten()
            .map(FrozenBlock::fold)
            .collect::<Result<_, _>>()?;
        Ok(Self {
            stem: FoldedConv::fold(&net.conv1, &net.bn1)?,
            blocks,
            spare: Default::default(),
        })
    }

    /// `[batch, 3, H, W]` normalised frames to `[batch, embedding_dim]`, as
    /// [`ResNet::forward`] computes them (to rounding).
    pub fn forward(&self, frames: ArrayView4<f32>) -> Array2<f32> {
        let (batch, channels, height, width) = frames.dim();
        let mut buffers = self.spare.lend();
        let mut data = buffers.take(frames.len());
        for (d, &v) in data
            .iter_mut()
            .zip(frames.permuted_axes([0, 2, 3, 1]).iter())
        {
            *d = v;
        }
        let input = Maps {
            batch,
            height,
            width,
            channels,
            data,
        };
        let stem = self.stem.apply(&input, None, true, &mut buffers);
        let mut x = max_pool_3x3_s2(&stem, &mut buffers);
        buffers.give(stem.data);
        for block in &self.blocks {
            x = block.forward(x, &mut buffers);
        }
        let embeddings = global_mean(&x);
        buffers.give(x.data);
        buffers.give(input.data);
        self.spare.keep(buffers);
        embeddings
    }
}

/// torchvision's max pool after the stem: 3x3 windows, stride 2, padding 1
/// (padded taps never win).
fn max_pool_3x3_s2(x: &Maps, buffers: &mut Buffers) -> Maps {
    let (height, width) = ((x.height - 1) / 2 + 1, (x.width - 1) / 2 + 1);
    let c = x.channels;
    let mut data = buffers.take(x.batch * height * width * c);
    data.fill(f32::NEG_INFINITY);
    for (p, out) in data.chunks_exact_mut(c).enumerate() {
        let (b, rest) = (p / (height * width), p % (height * width));
        let (oy, ox) = (rest / width, rest % width);
        for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(x.height) {
            for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(x.width) {
                let at = ((b * x.height + iy) * x.width + ix) * c;
                for (o, &v) in out.iter_mut().zip(&x.data[at..at + c]) {
                    *o = o.max(v);
                }
            }
        }
    }
    Maps {
        batch: x.batch,
        height,
        width,
        channels: c,
        data,
    }
}

/// The average of each channel over each frame's pixels: `[batch, C]`.
fn global_mean(x: &Maps) -> Array2<f32> {
    let per_frame = x.height * x.width;
    let mut out = Array2::<f32>::zeros((x.batch, x.channels));
    for (b, mut row) in out.outer_iter_mut().enumerate() {
        let frame = &x.data[b * per_frame * x.channels..(b + 1) * per_frame * x.channels];
        for pixel in frame.chunks_exact(x.channels) {
            for (o, &v) in row.iter_mut().zip(pixel) {
                *o += v;
            }
        }
        row.mapv_inplace(|v| v / per_frame as f32);
    }
    out
}
