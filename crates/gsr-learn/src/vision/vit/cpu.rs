//! A DINOv2 ViT for embedding only: the same function as [`Vit::forward`],
//! computed on the CPU over one `[tokens, width]` matrix per batch instead
//! of burn's tensors, which allocate and traverse a fresh tensor for every
//! reshape, scale, softmax, norm and activation of the block.
//!
//! - Each linear layer is one matrix product over all tokens of the batch
//!   (faer's kernels), its bias added in the pass that follows.
//! - Attention reads each head's queries, keys and values in place from the
//!   fused projection (strided views, no copies), scores one frame and head
//!   at a time (`tokens x tokens`, in cache), takes the softmax in place and
//!   writes the weighted values straight into the head's columns.
//! - Layer norm, GELU (exact, `erf`, as the model was trained), the softmax
//!   and the layer-scaled residuals are single vectorised passes over rows
//!   ([`crate::vision::elementwise`]).
//!
//! The position embeddings are the network's own, resampled as it resamples
//! them, once per patch grid.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use burn::nn::conv::Conv2d;
use burn::nn::{LayerNorm, Linear};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use gsr_core::avx::clear_upper_halves;
use ndarray::{Array2, ArrayView4};

use super::{EPSILON, LearntPositions, Vit, VitBlock};
use crate::vision::elementwise::{
    add_scaled_rows, finish_rows, gelu_in_place, layer_norm_rows, softmax_rows,
};
use crate::vision::inference::{Buffers, Spares, product, values};

/// A linear layer: `[inputs, outputs]` row-major weights and a bias.
struct Dense {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    fn read(linear: &Linear) -> Result<Self, String> {
        let [inputs, outputs] = linear.weight.val().dims();
        let bias = match &linear.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; outputs],
        };
        Ok(Self {
            inputs,
            outputs,
            weight: values(linear.weight.val())?,
            bias,
        })
    }

    /// `x [rows, inputs]` through the layer into a buffer from `buffers`.
    fn apply(&self, x: &[f32], buffers: &mut Buffers) -> Vec<f32> {
        let mut out = buffers.take(x.len() / self.inputs * self.outputs);
        product(&mut out, x, &self.weight, self.inputs, self.outputs);
        finish_rows(&mut out, &self.bias, None, false);
        out
    }
}

/// A layer norm's scale and shift (DINOv2's epsilon).
struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Norm {
    fn read(norm: &LayerNorm) -> Result<Self, String> {
        let gamma = values(norm.gamma.val())?;
        let beta = match &norm.beta {
            Some(b) => values(b.val())?,
            None => vec![0.0; gamma.len()],
        };
        Ok(Self { gamma, beta })
    }

    /// Each row of `x` normalised into the same row of `out`.
    fn apply(&self, x: &[f32], out: &mut [f32]) {
        layer_norm_rows(x, out, &self.gamma, &self.beta, EPSILON as f32);
    }
}

/// One transformer block's parameters.
struct FrozenBlock {
    norm1: Norm,
    qkv: Dense,
    proj: Dense,
    ls1: Vec<f32>,
    norm2: Norm,
    fc1: Dense,
    fc2: Dense,
    ls2: Vec<f32>,
}

impl FrozenBlock {
    fn read(block: &VitBlock) -> Result<Self, String> {
        Ok(Self {
            norm1: Norm::read(&block.norm1)?,
            qkv: Dense::read(&block.attn.qkv)?,
            proj: Dense::read(&block.attn.proj)?,
            ls1: values(block.ls1.gamma.val())?,
            norm2: Norm::read(&block.norm2)?,
            fc1: Dense::read(&block.mlp.fc1)?,
            fc2: Dense::read(&block.mlp.fc2)?,
            ls2: values(block.ls2.gamma.val())?,
        })
    }

    /// `x` (`frames x tokens` rows of `width`) through the block, in place.
    fn forward(&self, x: &mut [f32], tokens: usize, heads: usize, buffers: &mut Buffers) {
        let d = self.ls1.len();
        let mut normed = buffers.take(x.len());
        self.norm1.apply(x, &mut normed);
        let qkv = self.qkv.apply(&normed, buffers);
        let mut mixed = normed;
        attend(&qkv, &mut mixed, tokens, heads, d, buffers);
        buffers.give(qkv);
        let attended = self.proj.apply(&mixed, buffers);
        add_scaled_rows(x, &attended, &self.ls1);
        buffers.give(attended);
        self.norm2.apply(x, &mut mixed);
        let mut hidden = self.fc1.apply(&mixed, buffers);
        buffers.give(mixed);
        gelu_in_place(&mut hidden);
        let out = self.fc2.apply(&hidden, buffers);
        buffers.give(hidden);
        add_scaled_rows(x, &out, &self.ls2);
        buffers.give(out);
    }
}

/// Multi-head self-attention of each frame's `tokens` rows: `qkv` holds the
/// fused projections (`[queries | keys | values]`, each `heads x head`
/// wide), `out` gets each head's weighted values in its columns.
fn attend(
    qkv: &[f32],
    out: &mut [f32],
    tokens: usize,
    heads: usize,
    d: usize,
    buffers: &mut Buffers,
) {
    let head = d / heads;
    let scale = (head as f32).powf(-0.5);
    let mut scores = buffers.take(tokens * tokens);
    let span = |stride: usize| (tokens - 1) * stride + head;
    for frame in 0..out.len() / (tokens * d) {
        let rows = frame * tokens;
        for h in 0..heads {
            let view = |part: usize| {
                let at = rows * 3 * d + part * d + h * head;
                MatRef::from_row_major_slice_with_stride(
                    &qkv[at..at + span(3 * d)],
                    tokens,
                    head,
                    3 * d,
                )
            };
            matmul(
                MatMut::from_row_major_slice_mut(&mut scores, tokens, tokens),
                Accum::Replace,
                view(0),
                view(1).transpose(),
                scale,
                Par::Seq,
            );
            clear_upper_halves();
            softmax_rows(&mut scores, tokens);
            let at = rows * d + h * head;
            // The head's columns of `out`, row-major with row stride `d`,
            // built as the transpose of a column-major view: faer 0.24's
            // `from_row_major_slice_with_stride_mut` lays the slice out
            // column-major (faer-rs pull request #267, not yet merged).
            matmul(
                MatMut::from_column_major_slice_with_stride_mut(
                    &mut out[at..at + span(d)],
                    head,
                    tokens,
                    d,
                )
                .transpose_mut(),
                Accum::Replace,
                MatRef::from_row_major_slice(&scores, tokens, tokens),
                view(2),
                1.0f32,
                Par::Seq,
            );
            clear_upper_halves();
        }
    }
    buffers.give(scores);
}

/// A patch grid's rows and columns.
type Grid = (usize, usize);

/// A DINOv2 ViT read out for CPU inference (see the module docs).
pub struct CpuVit {
    /// The patch projection as `[3 patch^2, width]` (rows ordered channel,
    /// row, column, as a patch is gathered) and its bias.
    patch_embed: Dense,
    patch: usize,
    cls_token: Vec<f32>,
    registers: Vec<f32>,
    blocks: Vec<FrozenBlock>,
    norm: Norm,
    heads: usize,
    width: usize,
    /// The learnt position embeddings, resampled for new patch grids.
    learnt: LearntPositions,
    /// Position embeddings by patch grid, `(1 + grid) x width`.
    positions: Mutex<HashMap<Grid, Arc<Vec<f32>>>>,
    /// One set of buffers per batch in flight, kept for the next batch.
    spare: Spares,
}

/// The patch convolution as a dense layer over gathered patches.
fn patch_dense(conv: &Conv2d) -> Result<(Dense, usize), String> {
    let [width, channels, kh, kw] = conv.weight.val().dims();
    if kh != kw || conv.stride != [kh, kw] {
        return Err(format!(
            "a {kh}x{kw} patch projection of stride {:?} is not a ViT's",
            conv.stride
        ));
    }
    let w = values(conv.weight.val())?;
    let inputs = channels * kh * kw;
    let mut weight = vec![0.0f32; inputs * width];
    for o in 0..width {
        for i in 0..inputs {
            weight[i * width + o] = w[o * inputs + i];
        }
    }
    let bias = match &conv.bias {
        Some(b) => values(b.val())?,
        None => vec![0.0; width],
    };
    Ok((
        Dense {
            inputs,
            outputs: width,
            weight,
            bias,
        },
        kh,
    ))
}

impl CpuVit {
    /// Reads `net`'s parameters out for CPU inference.
    pub fn read(net: &Vit) -> Result<Self, String> {
        let (patch_embed, patch) = patch_dense(&net.patch_embed.proj)?;
        let registers = match &net.register_tokens {
            Some(r) => values(r.val())?,
            None => Vec::new(),
        };
        Ok(Self {
            patch_embed,
            patch,
            cls_token: values(net.cls_token.val())?,
            registers,
            blocks: net
                .blocks
                .iter()
                .map(FrozenBlock::read)
                .collect::<Result<_, _>>()?,
            norm: Norm::read(&net.norm)?,
            heads: net.heads,
            width: net.cls_token.dims()[2],
            learnt: net.learnt_positions(),
            positions: Mutex::default(),
            spare: Spares::default(),
        })
    }

    /// The position embeddings of a `gh x gw` grid (computed once per grid).
    fn positions(&self, gh: usize, gw: usize) -> Result<Arc<Vec<f32>>, String> {
        let mut cache = self
            .positions
            .lock()
            .map_err(|_| "position cache poisoned")?;
        if let Some(p) = cache.get(&(gh, gw)) {
            return Ok(p.clone());
        }
        let p = Arc::new(values(self.learnt.on_grid(gh, gw))?);
        cache.insert((gh, gw), p.clone());
        Ok(p)
    }

    /// `[batch, 3, H, W]` normalised frames to `[batch, width]` class tokens,
    /// as [`Vit::forward`] computes them (to rounding).
    pub fn forward(&self, frames: ArrayView4<f32>) -> Result<Array2<f32>, String> {
        let (batch, channels, height, width) = frames.dim();
        let p = self.patch;
        if channels * p * p != self.patch_embed.inputs || height < p || width < p {
            return Err(format!(
                "frames of {channels} x {height} x {width} do not fit {p} px patches of {} channels",
                self.patch_embed.inputs / (p * p)
            ));
        }
        let (gh, gw) = (height / p, width / p);
        let positions = self.positions(gh, gw)?;
        let d = self.width;
        let r = self.registers.len() / d;
        let tokens = 1 + r + gh * gw;
        let mut buffers = self.spare.lend();
        // Gather the patches, project them, and lay out each frame's tokens:
        // class token, registers, patches (positions on all but the registers).
        let frames = frames.as_standard_layout();
        let pixels = frames.as_slice().expect("standard layout");
        let mut patches = buffers.take(batch * gh * gw * self.patch_embed.inputs);
        for (t, row) in patches
            .chunks_exact_mut(self.patch_embed.inputs)
            .enumerate()
        {
            let (b, g) = (t / (gh * gw), t % (gh * gw));
            let (gy, gx) = (g / gw, g % gw);
            for c in 0..channels {
                for ky in 0..p {
                    let at = ((b * channels + c) * height + gy * p + ky) * width + gx * p;
                    row[(c * p + ky) * p..(c * p + ky + 1) * p]
                        .copy_from_slice(&pixels[at..at + p]);
                }
            }
        }
        let projected = self.patch_embed.apply(&patches, &mut buffers);
        buffers.give(patches);
        let mut x = buffers.take(batch * tokens * d);
        for b in 0..batch {
            let frame = &mut x[b * tokens * d..(b + 1) * tokens * d];
            for ((v, c), q) in frame[..d]
                .iter_mut()
                .zip(&self.cls_token)
                .zip(&positions[..d])
            {
                *v = c + q;
            }
            frame[d..(1 + r) * d].copy_from_slice(&self.registers);
            let from = &projected[b * gh * gw * d..(b + 1) * gh * gw * d];
            for ((v, a), q) in frame[(1 + r) * d..]
                .iter_mut()
                .zip(from)
                .zip(&positions[d..])
            {
                *v = a + q;
            }
        }
        buffers.give(projected);
        for block in &self.blocks {
            block.forward(&mut x, tokens, self.heads, &mut buffers);
        }
        let mut out = Array2::<f32>::zeros((batch, d));
        for (b, mut row) in out.outer_iter_mut().enumerate() {
            let cls = &x[b * tokens * d..b * tokens * d + d];
            self.norm
                .apply(cls, row.as_slice_mut().expect("a standard-layout row"));
        }
        buffers.give(x);
        self.spare.keep(buffers);
        Ok(out)
    }
}
