//! DINOv2 vision transformers (Oquab et al. 2023; ViT-S/14, B/14, L/14, with
//! or without register tokens), without a head: a frame becomes the class
//! token after the final layer norm (384 values for ViT-S/14), the output of
//! the DINOv2 backbones' `forward`.
//!
//! Weights come from a file the user gives, in the layout of the official
//! checkpoints (`dinov2_vits14_pretrain.pth`, a PyTorch state dict) and of
//! timm's `vit_*_patch14_dinov2` `.safetensors` (the same tensor names):
//! `patch_embed.proj`, `cls_token`, `pos_embed`, `register_tokens`,
//! `blocks.N.{norm1, attn.qkv, attn.proj, ls1.gamma, norm2, mlp.fc1,
//! mlp.fc2, ls2.gamma}`, `norm`; or of Hugging Face `transformers`
//! (`Dinov2Model`, `Dinov2WithRegistersModel`: `embeddings.*`,
//! `encoder.layer.N.*` with separate query / key / value projections, which
//! are joined on loading, `layernorm`). Width, depth, patch size and
//! registers are read from the file; heads are width / 64, as in every
//! DINOv2 model.
//!
//! The position embeddings, learnt on a square grid, are resampled to the
//! input's grid as the file's own code does: bicubic (PyTorch's, A = -0.75,
//! no antialiasing) with the scale factor `(grid + 0.1) / learnt grid` in the
//! official code, `grid / learnt grid` in `transformers`' `Dinov2Model`, and
//! antialiased bicubic (A = -0.5) to the grid's size in its
//! `Dinov2WithRegistersModel`.

use std::path::Path;

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};

use super::preprocess::{ResizeFilter, antialiased_matrix};
use super::resnet::{Store, locate, regex_escape};
use crate::error::LearnError;

mod cpu;
pub use cpu::CpuVit;

/// DINOv2's attention heads are this wide.
const HEAD_DIM: usize = 64;
/// DINOv2's layer-norm epsilon.
const EPSILON: f64 = 1e-6;
/// The official code's offset on the resampled grid (`interpolate_offset`).
const INTERPOLATE_OFFSET: f64 = 0.1;

/// The shape of a DINOv2 ViT, as read from its weights file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct VitLayout {
    /// Token width (384 for ViT-S, 768 for B, 1024 for L).
    pub width: usize,
    /// Transformer blocks.
    pub depth: usize,
    /// Attention heads.
    pub heads: usize,
    /// Pixels per patch side (14).
    pub patch: usize,
    /// Side of the learnt position-embedding grid (37 for 518 px pretraining).
    pub grid: usize,
    /// Register tokens (0, or 4 for the `_reg` models).
    pub registers: usize,
}

impl VitLayout {
    /// Values per embedding (the class token).
    pub fn embedding_dim(&self) -> usize {
        self.width
    }

    /// A network of this layout with fresh (untrained) weights.
    pub fn init(&self, device: &Device) -> Result<Vit, LearnError> {
        if self.width == 0 || self.heads == 0 || !self.width.is_multiple_of(self.heads) {
            return Err(LearnError::Config(format!(
                "a width of {} does not split into {} heads",
                self.width, self.heads
            )));
        }
        if self.patch == 0 || self.grid == 0 {
            return Err(LearnError::Config(
                "patch and grid sizes must be at least 1".into(),
            ));
        }
        let d = self.width;
        let linear = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        let norm = || LayerNormConfig::new(d).with_epsilon(EPSILON).init(device);
        let scale = || LayerScale {
            gamma: Param::from_tensor(Tensor::ones([d], device)),
        };
        Ok(Vit {
            patch_embed: PatchEmbed {
                proj: Conv2dConfig::new([3, d], [self.patch, self.patch])
                    .with_stride([self.patch, self.patch])
                    .init(device),
            },
            cls_token: Param::from_tensor(Tensor::zeros([1, 1, d], device)),
            pos_embed: Param::from_tensor(Tensor::zeros([1, 1 + self.grid * self.grid, d], device)),
            register_tokens: (self.registers > 0)
                .then(|| Param::from_tensor(Tensor::zeros([1, self.registers, d], device))),
            blocks: (0..self.depth)
                .map(|_| VitBlock {
                    norm1: norm(),
                    attn: Attention {
                        qkv: linear(d, 3 * d),
                        proj: linear(d, d),
                    },
                    ls1: scale(),
                    norm2: norm(),
                    mlp: Mlp {
                        fc1: linear(d, 4 * d),
                        fc2: linear(4 * d, d),
                    },
                    ls2: scale(),
                })
                .collect(),
            norm: norm(),
            heads: self.heads,
            grid: self.grid,
            interpolate_offset: INTERPOLATE_OFFSET,
            antialias: false,
        })
    }
}

/// The patch embedding: a convolution with the patch as kernel and stride.
#[derive(Module, Debug)]
pub struct PatchEmbed {
    proj: Conv2d,
}

/// Multi-head self-attention with one fused query / key / value projection.
#[derive(Module, Debug)]
pub struct Attention {
    qkv: Linear,
    proj: Linear,
}

/// The block's two-layer perceptron (GELU).
#[derive(Module, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

/// A learnt per-channel scale on each residual branch.
#[derive(Module, Debug)]
pub struct LayerScale {
    gamma: Param<Tensor<1>>,
}

/// A pre-norm transformer block with layer scale.
#[derive(Module, Debug)]
pub struct VitBlock {
    norm1: LayerNorm,
    attn: Attention,
    ls1: LayerScale,
    norm2: LayerNorm,
    mlp: Mlp,
    ls2: LayerScale,
}

/// A DINOv2 ViT without its head (see the module docs).
#[derive(Module, Debug)]
pub struct Vit {
    patch_embed: PatchEmbed,
    cls_token: Param<Tensor<3>>,
    pos_embed: Param<Tensor<3>>,
    register_tokens: Option<Param<Tensor<3>>>,
    blocks: Vec<VitBlock>,
    norm: LayerNorm,
    heads: usize,
    grid: usize,
    /// Added to the input's grid side when resampling the position
    /// embeddings: 0.1 in the official code, 0 in Hugging Face's.
    interpolate_offset: f64,
    /// Whether the position embeddings are resampled with the antialiased
    /// bicubic filter (transformers' `Dinov2WithRegistersModel`).
    antialias: bool,
}

impl LayerScale {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let d = self.gamma.dims()[0];
        x * self.gamma.val().reshape([1, 1, d])
    }
}

impl Attention {
    fn forward(&self, x: Tensor<3>, heads: usize) -> Tensor<3> {
        let [b, n, d] = x.dims();
        let head = d / heads;
        // [b, n, 3, heads, head] -> [3, b, heads, n, head]
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, heads, head])
            .permute([2, 0, 3, 1, 4]);
        let part = |i: usize| qkv.clone().slice(s![i..i + 1]).reshape([b, heads, n, head]);
        let (q, k, v) = (part(0), part(1), part(2));
        let scores = q.matmul(k.swap_dims(2, 3)) * (head as f64).powf(-0.5);
        let out = softmax(scores, 3).matmul(v);
        self.proj.forward(out.swap_dims(1, 2).reshape([b, n, d]))
    }
}

impl VitBlock {
    fn forward(&self, x: Tensor<3>, heads: usize) -> Tensor<3> {
        let x = x.clone()
            + self
                .ls1
                .forward(self.attn.forward(self.norm1.forward(x), heads));
        let y = self
            .mlp
            .fc2
            .forward(gelu(self.mlp.fc1.forward(self.norm2.forward(x.clone()))));
        x + self.ls2.forward(y)
    }
}

impl Vit {
    /// `[batch, 3, H, W]` normalised frames (H and W multiples of the patch,
    /// or cut down to one) to `[batch, width]` class tokens.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let [b, _, _, _] = x.dims();
        let patches = self.patch_embed.proj.forward(x);
        let [_, d, gh, gw] = patches.dims();
        let tokens = patches.reshape([b, d, gh * gw]).swap_dims(1, 2);
        let cls = self.cls_token.val().expand([b, 1, d]);
        let mut x = Tensor::cat(vec![cls, tokens], 1) + self.positions(gh, gw);
        if let Some(registers) = &self.register_tokens {
            let r = registers.dims()[1];
            let rest = x.clone().slice(s![.., 1..]);
            x = Tensor::cat(
                vec![
                    x.slice(s![.., 0..1]),
                    registers.val().expand([b, r, d]),
                    rest,
                ],
                1,
            );
        }
        for block in &self.blocks {
            x = block.forward(x, self.heads);
        }
        self.norm.forward(x.slice(s![.., 0..1])).reshape([b, d])
    }

    /// The position embeddings for a `gh x gw` patch grid (module docs).
    fn positions(&self, gh: usize, gw: usize) -> Tensor<3> {
        self.learnt_positions().on_grid(gh, gw)
    }

    /// The learnt position embeddings and how this network resamples them.
    fn learnt_positions(&self) -> LearntPositions {
        LearntPositions {
            pos_embed: self.pos_embed.val(),
            grid: self.grid,
            interpolate_offset: self.interpolate_offset,
            antialias: self.antialias,
        }
    }
}

/// Position embeddings learnt on a square grid, with the resampling rule of
/// the network's own code (module docs).
struct LearntPositions {
    pos_embed: Tensor<3>,
    grid: usize,
    interpolate_offset: f64,
    antialias: bool,
}

impl LearntPositions {
    /// The embeddings for a `gh x gw` patch grid, the class token's first:
    /// the learnt ones when the grid is the learnt one, else resampled.
    fn on_grid(&self, gh: usize, gw: usize) -> Tensor<3> {
        let pos = self.pos_embed.clone();
        if gh == self.grid && gw == self.grid {
            return pos;
        }
        let [_, _, d] = pos.dims();
        let device = pos.device();
        let m = self.grid;
        let resample = |out: usize| {
            if self.antialias {
                antialiased_matrix(m, out, ResizeFilter::Bicubic)
            } else {
                bicubic_matrix(m, out, (out as f64 + self.interpolate_offset) / m as f64)
            }
        };
        let (rows, cols) = (resample(gh), resample(gw));
        // out[y, x] = sum_{i, j} rows[y, i] cols[x, j] grid[i, j]: one matrix
        // of (gh * gw) x (m * m) weights applied to the learnt grid.
        let mut weights = vec![0f32; gh * gw * m * m];
        for y in 0..gh {
            for x in 0..gw {
                for i in 0..m {
                    for j in 0..m {
                        weights[((y * gw + x) * m + i) * m + j] =
                            (rows[y * m + i] * cols[x * m + j]) as f32;
                    }
                }
            }
        }
        let w: Tensor<2> = Tensor::from_data(TensorData::new(weights, [gh * gw, m * m]), &device);
        let grid = pos.clone().slice(s![.., 1..]).reshape([m * m, d]);
        let resampled = w.matmul(grid).reshape([1, gh * gw, d]);
        Tensor::cat(vec![pos.slice(s![.., 0..1]), resampled], 1)
    }
}

/// PyTorch's bicubic interpolation (`mode="bicubic"`, `align_corners=False`,
/// no antialiasing, A = -0.75) from `input` samples to `output` with the
/// given scale factor, as an `output x input` row-major weight matrix
/// (borders clamped, as PyTorch reads outside samples from the edge).
fn bicubic_matrix(input: usize, output: usize, scale_factor: f64) -> Vec<f64> {
    const A: f64 = -0.75;
    let near = |t: f64| ((A + 2.0) * t - (A + 3.0)) * t * t + 1.0;
    let far = |t: f64| ((A * t - 5.0 * A) * t + 8.0 * A) * t - 4.0 * A;
    let mut m = vec![0.0; output * input];
    for o in 0..output {
        let real = (o as f64 + 0.5) / scale_factor - 0.5;
        let base = real.floor();
        let t = real - base;
        let taps = [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)];
        for (k, w) in taps.iter().enumerate() {
            let i = (base as i64 - 1 + k as i64).clamp(0, input as i64 - 1) as usize;
            m[o * input + i] += w;
        }
    }
    m
}

/// A DINOv2 ViT read from a weights file, with what was found in it.
#[derive(Debug)]
pub struct LoadedVit {
    /// The network.
    pub net: Vit,
    /// Its shape, read from the file.
    pub layout: VitLayout,
    /// The prefix stripped from the file's tensor names (`""`, or e.g.
    /// `backbone.` / `module.` for checkpoints that wrap the backbone).
    pub prefix: String,
    /// Whether the file had Hugging Face `transformers` names.
    pub hugging_face: bool,
}

/// Reads the layout from tensor names and shapes (prefix already stripped).
fn layout_of(shapes: &[(String, Vec<usize>)], heads: Option<usize>) -> Result<VitLayout, String> {
    let shape = |name: &str| {
        shapes
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, s)| s.clone())
    };
    let proj = shape("patch_embed.proj.weight")
        .ok_or("no tensor patch_embed.proj.weight (not a DINOv2 ViT)")?;
    let pos = shape("pos_embed").ok_or("no tensor pos_embed")?;
    let &[width, _, patch, patch_w] = proj.as_slice() else {
        return Err(format!(
            "patch_embed.proj.weight is {proj:?}, not [width, 3, p, p]"
        ));
    };
    if patch != patch_w {
        return Err(format!(
            "patch_embed.proj.weight is {proj:?}: patches are not square"
        ));
    }
    let positions = match pos.as_slice() {
        &[1, n, w] if w == width && n >= 2 => n - 1,
        other => {
            return Err(format!(
                "pos_embed is {other:?}, not [1, 1 + grid^2, {width}]"
            ));
        }
    };
    let grid = positions.isqrt();
    if grid * grid != positions {
        return Err(format!(
            "pos_embed holds {positions} patch positions, not a square grid"
        ));
    }
    let depth = shapes
        .iter()
        .filter_map(|(k, _)| k.strip_prefix("blocks."))
        .filter_map(|rest| rest.split('.').next()?.parse::<usize>().ok())
        .map(|i| i + 1)
        .max()
        .unwrap_or(0);
    if depth == 0 {
        return Err("no tensors blocks.N.* (not a DINOv2 ViT)".into());
    }
    if shapes.iter().any(|(k, _)| k.contains(".mlp.w12.")) {
        return Err("SwiGLU blocks (ViT-g/14) are not supported".into());
    }
    let registers = match shape("register_tokens").as_deref() {
        None => 0,
        Some(&[1, r, w]) if w == width => r,
        Some(other) => return Err(format!("register_tokens is {other:?}, not [1, r, {width}]")),
    };
    let heads = match heads {
        Some(h) => h,
        None if width.is_multiple_of(HEAD_DIM) => width / HEAD_DIM,
        None => {
            return Err(format!(
                "a width of {width} is not a multiple of DINOv2's 64-wide heads"
            ));
        }
    };
    Ok(VitLayout {
        width,
        depth,
        heads,
        patch,
        grid,
        registers,
    })
}

/// The tensor names of Hugging Face `transformers` checkpoints
/// (`Dinov2Model`, `Dinov2WithRegistersModel`) beside the official ones,
/// `{i}` standing for a block's number. The query, key and value
/// projections ([`HF_QKV`]) have no official twin: they are joined into
/// `attn.qkv` on loading.
const HF_NAMES: [(&str, &str); 13] = [
    ("cls_token", "embeddings.cls_token"),
    ("pos_embed", "embeddings.position_embeddings"),
    ("register_tokens", "embeddings.register_tokens"),
    (
        "patch_embed.proj.",
        "embeddings.patch_embeddings.projection.",
    ),
    ("norm.", "layernorm."),
    ("blocks.{i}.norm1.", "encoder.layer.{i}.norm1."),
    // The hub's files (transformers 4), then transformers 5's own names.
    (
        "blocks.{i}.attn.proj.",
        "encoder.layer.{i}.attention.output.dense.",
    ),
    (
        "blocks.{i}.attn.proj.",
        "encoder.layer.{i}.attention.o_proj.",
    ),
    (
        "blocks.{i}.ls1.gamma",
        "encoder.layer.{i}.layer_scale1.lambda1",
    ),
    ("blocks.{i}.norm2.", "encoder.layer.{i}.norm2."),
    ("blocks.{i}.mlp.fc1.", "encoder.layer.{i}.mlp.fc1."),
    ("blocks.{i}.mlp.fc2.", "encoder.layer.{i}.mlp.fc2."),
    (
        "blocks.{i}.ls2.gamma",
        "encoder.layer.{i}.layer_scale2.lambda1",
    ),
];

/// The query, key and value projections of block `{i}` in Hugging Face
/// files: the hub's names (transformers 4), or transformers 5's.
const HF_QKV: [[&str; 2]; 3] = [
    [
        "encoder.layer.{i}.attention.attention.query",
        "encoder.layer.{i}.attention.q_proj",
    ],
    [
        "encoder.layer.{i}.attention.attention.key",
        "encoder.layer.{i}.attention.k_proj",
    ],
    [
        "encoder.layer.{i}.attention.attention.value",
        "encoder.layer.{i}.attention.v_proj",
    ],
];

/// The tensor layout of a DINOv2 file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Naming {
    /// The official checkpoints' and timm's names.
    Official,
    /// Hugging Face `transformers` names ([`HF_NAMES`]).
    HuggingFace,
}

/// Regex renames between the two sides of [`HF_NAMES`], from the official
/// names to Hugging Face's or back. A name beginning (ending in `.`) keeps
/// what follows it; a whole name must match exactly.
fn hf_renames(official_to_hf: bool) -> Vec<(String, String)> {
    HF_NAMES
        .iter()
        .map(|&(official, hf)| {
            let (from, to) = if official_to_hf {
                (official, hf)
            } else {
                (hf, official)
            };
            let pattern = regex_escape(from).replace(r"\{i\}", r"(\d+)");
            let replacement = to.replace("{i}", "${1}");
            if from.ends_with('.') {
                let rest = if from.contains("{i}") { "${2}" } else { "${1}" };
                (format!("^{pattern}(.*)$"), format!("{replacement}{rest}"))
            } else {
                (format!("^{pattern}$"), replacement)
            }
        })
        .collect()
}

/// Applies the first matching rename of `renames` to `name`.
fn renamed(name: &str, renames: &[(regex::Regex, String)]) -> String {
    renames
        .iter()
        .find(|(re, _)| re.is_match(name))
        .map_or_else(
            || name.to_string(),
            |(re, to)| re.replace(name, to.as_str()).into_owned(),
        )
}

/// Compiles rename patterns.
fn compiled(renames: &[(String, String)]) -> Vec<(regex::Regex, String)> {
    renames
        .iter()
        .map(|(p, r)| {
            (
                regex::Regex::new(p).expect("the rename patterns are valid"),
                r.clone(),
            )
        })
        .collect()
}

/// Finds the network's tensors in `path` in either naming.
fn locate_vit(path: &Path) -> Result<(Naming, super::resnet::Located), String> {
    let wrappers = [Some("model"), Some("state_dict"), Some("teacher")];
    let official = locate(
        path,
        &wrappers,
        &["", "backbone.", "module.", "module.backbone."],
        "pos_embed",
        "not a DINOv2 ViT",
    );
    let official_error = match official {
        Ok(found) => return Ok((Naming::Official, found)),
        Err(e) => e,
    };
    match locate(
        path,
        &wrappers,
        &["", "dinov2.", "backbone.", "model."],
        "embeddings.position_embeddings",
        "not a DINOv2 ViT",
    ) {
        Ok((top, prefix, hf)) => {
            let to_official = compiled(&hf_renames(false));
            let names = hf
                .into_iter()
                .map(|(k, shape)| (renamed(&k, &to_official), shape))
                .collect();
            Ok((Naming::HuggingFace, (top, prefix, names)))
        }
        Err(_) => Err(official_error),
    }
}

/// Joins the query, key and value projections of a Hugging Face file into
/// each block's `attn.qkv` (the official layout's one projection, rows
/// query then key then value).
fn join_qkv(net: &mut Vit, store: &mut Store, prefix: &str, width: usize) -> Result<(), String> {
    for (i, block) in net.blocks.iter_mut().enumerate() {
        let device = block.attn.qkv.weight.device();
        let mut part = |names: &[&str; 2], what: &str, shape: &[usize]| {
            let [hub, newer] =
                names.map(|n| format!("{prefix}{}.{what}", n.replace("{i}", &i.to_string())));
            let (name, data) = match store.tensor(&hub)? {
                Some(data) => (hub, data),
                None => match store.tensor(&newer)? {
                    Some(data) => (newer, data),
                    None => {
                        return Err(format!(
                            "has no tensor {hub} (or {newer}; a DINOv2 ViT of width {width} needs it)"
                        ));
                    }
                },
            };
            if data.shape().as_slice() != shape {
                return Err(format!(
                    "tensor {name} is {:?}, not {shape:?}",
                    data.shape().as_slice()
                ));
            }
            Ok(data.convert::<f32>())
        };
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for names in &HF_QKV {
            // PyTorch stores [out, in]; burn's Linear holds [in, out].
            let w = part(names, "weight", &[width, width])?;
            weights.push(Tensor::<2>::from_data(w, &device).transpose());
            biases.push(Tensor::<1>::from_data(
                part(names, "bias", &[width])?,
                &device,
            ));
        }
        block.attn.qkv.weight = Param::from_tensor(Tensor::cat(weights, 1));
        block.attn.qkv.bias = Some(Param::from_tensor(Tensor::cat(biases, 0)));
    }
    Ok(())
}

/// Loads a DINOv2 ViT from `path` (`.safetensors`, `.pt`, `.pth` or `.bin`)
/// in the official / timm layout or Hugging Face's. `heads` overrides
/// width / 64 (for small test networks). Every tensor the network needs
/// must be in the file with its shape; `mask_token`, heads and anything else
/// are ignored. Errors name the tensor as the file names it.
pub fn load_vit(path: &Path, heads: Option<usize>, device: &Device) -> Result<LoadedVit, String> {
    let at = |e: String| format!("{}: {e}", path.display());
    let (naming, (top, prefix, stripped)) = locate_vit(path).map_err(at)?;
    let layout = layout_of(&stripped, heads).map_err(at)?;
    let mut net = layout.init(device).map_err(|e| at(e.to_string()))?;
    let mut remaps = vec![(format!("^{}(.*)$", regex_escape(&prefix)), "$1".to_string())];
    if naming == Naming::HuggingFace {
        remaps.extend(hf_renames(false));
    }
    let result = Store::open(path, top)
        .map_err(at)?
        .load_into(&mut net, &remaps)
        .map_err(at)?;
    let missing = result.missing.iter().map(|(name, _)| name).find(|name| {
        naming == Naming::Official || !(name.contains(".attn.qkv.") && name.starts_with("blocks."))
    });
    if let Some(name) = missing {
        let official = name
            .replace(".gamma", ".weight")
            .replace(".beta", ".bias")
            .replace("ls1.weight", "ls1.gamma")
            .replace("ls2.weight", "ls2.gamma");
        let in_file = match naming {
            Naming::Official => official,
            Naming::HuggingFace => renamed(&official, &compiled(&hf_renames(true))),
        };
        return Err(at(format!(
            "has no tensor {prefix}{in_file} (a DINOv2 ViT of width {} and depth {} needs it)",
            layout.width, layout.depth
        )));
    }
    if naming == Naming::HuggingFace {
        let mut store = Store::open(path, top).map_err(at)?;
        join_qkv(&mut net, &mut store, &prefix, layout.width).map_err(at)?;
        // transformers resamples to the grid's size exactly (no offset),
        // antialiased in its model with registers.
        net.interpolate_offset = 0.0;
        net.antialias = layout.registers > 0;
    }
    Ok(LoadedVit {
        net,
        layout,
        prefix,
        hugging_face: naming == Naming::HuggingFace,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_weights_sum_to_one_and_keep_a_grid_of_the_same_size() {
        for (input, output, factor) in [(37, 16, 16.1 / 37.0), (4, 6, 6.1 / 4.0), (4, 3, 3.1 / 4.0)]
        {
            let m = bicubic_matrix(input, output, factor);
            for o in 0..output {
                let total: f64 = m[o * input..(o + 1) * input].iter().sum();
                assert!((total - 1.0).abs() < 1e-12, "row {o}: {total}");
            }
        }
        // Scale factor 1: each output sample is its input sample.
        let m = bicubic_matrix(5, 5, 1.0);
        for o in 0..5 {
            for i in 0..5 {
                assert!((m[o * 5 + i] - f64::from(u8::from(o == i))).abs() < 1e-12);
            }
        }
    }
}
