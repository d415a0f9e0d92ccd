//! ResNet-18/34/50 in torchvision's layout (He et al. 2016; torchvision's
//! "v1.5", the stride on the 3x3 convolution), without the classifier: a
//! frame becomes the global average of the last stage (512 values for
//! ResNet-18/34, 2048 for ResNet-50), the embedding R3M and the paper use.
//!
//! Weights come from a file the user gives: `.safetensors`, or a PyTorch
//! `.pt` / `.pth` state dict read without Python (burn-store). torchvision
//! checkpoints and R3M's (`module.convnet.` prefix, maybe under the `r3m`
//! key) load alike; the layout (depth, width) is read from the file.

use std::path::Path;

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::store::{
    ApplyResult, ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore,
};
use burn::tensor::activation::relu;
use burn::tensor::module::max_pool2d;
use burn::tensor::ops::MaxPoolOptions;

use crate::error::LearnError;

mod cpu;
pub use cpu::CpuResNet;

/// Blocks per stage of each depth torchvision builds.
fn stages(depth: usize) -> Option<[usize; 4]> {
    match depth {
        18 => Some([2, 2, 2, 2]),
        34 | 50 => Some([3, 4, 6, 3]),
        _ => None,
    }
}

/// The shape of a ResNet: its depth and the width of its first stage (64 in
/// torchvision; smaller in tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ResNetLayout {
    /// 18, 34 or 50.
    pub depth: usize,
    /// Channels of the stem and the first stage.
    pub width: usize,
}

impl ResNetLayout {
    /// Whether the blocks are bottlenecks (ResNet-50) rather than basic blocks.
    pub fn bottleneck(&self) -> bool {
        self.depth >= 50
    }

    /// Values per embedding.
    pub fn embedding_dim(&self) -> usize {
        self.width * 8 * if self.bottleneck() { 4 } else { 1 }
    }

    /// A network of this layout with fresh (untrained) weights.
    pub fn init(&self, device: &Device) -> Result<ResNet, LearnError> {
        self.init_with(device).map_err(LearnError::Config)
    }

    /// A network of this layout whose normalisation layers are `N` (batch
    /// norm for pretrained weights, group norm for policies trained from
    /// scratch), with fresh weights.
    pub fn init_with<N: Norm2d>(&self, device: &Device) -> Result<ResNetWith<N>, String> {
        let blocks = stages(self.depth)
            .ok_or_else(|| format!("ResNet-{} is not 18, 34 or 50", self.depth))?;
        if self.width == 0 {
            return Err("a ResNet needs at least 1 channel".into());
        }
        let expansion = if self.bottleneck() { 4 } else { 1 };
        let mut inputs = self.width;
        let mut layers: Vec<Vec<Block<N>>> = Vec::new();
        for (stage, &count) in blocks.iter().enumerate() {
            let planes = self.width << stage;
            let mut layer = Vec::new();
            for b in 0..count {
                let stride = if stage > 0 && b == 0 { 2 } else { 1 };
                layer.push(Block::new(inputs, planes, expansion, stride, device));
                inputs = planes * expansion;
            }
            layers.push(layer);
        }
        let [layer1, layer2, layer3, layer4]: [Vec<Block<N>>; 4] =
            layers.try_into().expect("four stages");
        Ok(ResNetWith {
            conv1: conv(3, self.width, 7, 2, device),
            bn1: N::new(self.width, device),
            layer1,
            layer2,
            layer3,
            layer4,
        })
    }
}

fn conv(inputs: usize, outputs: usize, kernel: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([inputs, outputs], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(
            kernel / 2,
            kernel / 2,
            kernel / 2,
            kernel / 2,
        ))
        .with_bias(false)
        .init(device)
}

/// A normalisation layer of a ResNet: torchvision's batch norm, or group
/// norm (Diffusion Policy's choice for encoders trained with the policy,
/// whose small batches make batch statistics noisy).
pub trait Norm2d: Module + std::fmt::Debug {
    /// The layer for `channels` channels.
    fn new(channels: usize, device: &Device) -> Self;
    /// `[batch, channels, H, W]` normalised.
    fn apply(&self, x: Tensor<4>) -> Tensor<4>;
}

impl Norm2d for BatchNorm {
    fn new(channels: usize, device: &Device) -> Self {
        BatchNormConfig::new(channels).init(device)
    }
    fn apply(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward(x)
    }
}

impl Norm2d for GroupNorm {
    /// One group per 16 channels, as Diffusion Policy replaces batch norm.
    fn new(channels: usize, device: &Device) -> Self {
        GroupNormConfig::new((channels / 16).max(1), channels).init(device)
    }
    fn apply(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward(x)
    }
}

/// The 1x1 convolution and normalisation that match a block's shortcut to its output.
#[derive(Module, Debug)]
pub struct Downsample<N: Norm2d> {
    conv: Conv2d,
    bn: N,
}

/// A basic block (two 3x3 convolutions) or, with `conv3`, a bottleneck
/// (1x1, 3x3, 1x1), each convolution followed by normalisation, plus the shortcut.
#[derive(Module, Debug)]
pub struct Block<N: Norm2d> {
    conv1: Conv2d,
    bn1: N,
    conv2: Conv2d,
    bn2: N,
    conv3: Option<Conv2d>,
    bn3: Option<N>,
    downsample: Option<Downsample<N>>,
}

impl<N: Norm2d> Block<N> {
    fn new(inputs: usize, planes: usize, expansion: usize, stride: usize, device: &Device) -> Self {
        let outputs = planes * expansion;
        let downsample = (stride != 1 || inputs != outputs).then(|| Downsample {
            conv: conv(inputs, outputs, 1, stride, device),
            bn: N::new(outputs, device),
        });
        if expansion == 1 {
            Self {
                conv1: conv(inputs, planes, 3, stride, device),
                bn1: N::new(planes, device),
                conv2: conv(planes, planes, 3, 1, device),
                bn2: N::new(planes, device),
                conv3: None,
                bn3: None,
                downsample,
            }
        } else {
            Self {
                conv1: conv(inputs, planes, 1, 1, device),
                bn1: N::new(planes, device),
                conv2: conv(planes, planes, 3, stride, device),
                bn2: N::new(planes, device),
                conv3: Some(conv(planes, outputs, 1, 1, device)),
                bn3: Some(N::new(outputs, device)),
                downsample,
            }
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let shortcut = match &self.downsample {
            Some(d) => d.bn.apply(d.conv.forward(x.clone())),
            None => x.clone(),
        };
        let mut y = relu(self.bn1.apply(self.conv1.forward(x)));
        y = self.bn2.apply(self.conv2.forward(y));
        if let (Some(conv3), Some(bn3)) = (&self.conv3, &self.bn3) {
            y = bn3.apply(conv3.forward(relu(y)));
        }
        relu(y + shortcut)
    }
}

/// A ResNet without its classifier (see the module docs), its
/// normalisation layers of type `N`.
#[derive(Module, Debug)]
pub struct ResNetWith<N: Norm2d> {
    conv1: Conv2d,
    bn1: N,
    layer1: Vec<Block<N>>,
    layer2: Vec<Block<N>>,
    layer3: Vec<Block<N>>,
    layer4: Vec<Block<N>>,
}

/// torchvision's ResNet (batch norm), as pretrained weights come.
pub type ResNet = ResNetWith<BatchNorm>;

impl<N: Norm2d> ResNetWith<N> {
    /// `[batch, 3, H, W]` normalised frames to `[batch, embedding_dim]`:
    /// the global average of [`ResNetWith::feature_map`].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = self.feature_map(x);
        let [b, c, _, _] = x.dims();
        x.mean_dim(3).mean_dim(2).reshape([b, c])
    }

    /// `[batch, 3, H, W]` normalised frames to the last stage's feature map
    /// `[batch, embedding_dim, H / 32, W / 32]` (rounded up), before any pooling.
    pub fn feature_map(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(self.bn1.apply(self.conv1.forward(x)));
        let mut x = max_pool2d(
            x,
            MaxPoolOptions::new([3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1]),
        );
        for layer in [&self.layer1, &self.layer2, &self.layer3, &self.layer4] {
            for block in layer {
                x = block.forward(x);
            }
        }
        x
    }
}

/// A ResNet read from a weights file, with what was found in it.
#[derive(Debug)]
pub struct LoadedResNet {
    /// The network, in inference mode (batch norm uses its running statistics).
    pub net: ResNet,
    /// Depth and width read from the file.
    pub layout: ResNetLayout,
    /// The prefix stripped from the file's tensor names (`""` for
    /// torchvision, `module.convnet.` for R3M).
    pub prefix: String,
}

/// Opens `path` as a burn store of the right kind, its tensors under `top` (a
/// key of the pickled dict, for `.pt` files that wrap the state dict).
pub(super) enum Store {
    Safetensors(Box<SafetensorsStore>),
    Pytorch(Box<PytorchStore>),
}

impl Store {
    pub(super) fn open(path: &Path, top: Option<&str>) -> Result<Self, String> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("safetensors") => Ok(Store::Safetensors(Box::new(
                SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter),
            ))),
            Some("pt" | "pth" | "bin") => {
                let mut store = PytorchStore::from_file(path);
                if let Some(key) = top {
                    store = store.with_top_level_key(key);
                }
                Ok(Store::Pytorch(Box::new(store)))
            }
            _ => Err("an encoder's weights must be a .safetensors, .pt or .pth file".into()),
        }
    }

    /// Tensor names and shapes in the file.
    pub(super) fn shapes(&mut self) -> Result<Vec<(String, Vec<usize>)>, String> {
        fn collect<S: ModuleStore>(s: &mut S) -> Result<Vec<(String, Vec<usize>)>, String>
        where
            S::Error: std::fmt::Display,
        {
            Ok(s.get_all_tensors()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|(k, t)| (k.clone(), t.shape.to_vec()))
                .collect())
        }
        match self {
            Store::Safetensors(s) => collect(s.as_mut()),
            Store::Pytorch(s) => collect(s.as_mut()),
        }
    }

    /// The tensor `name` as stored (PyTorch's shape and values), if the
    /// file has it.
    pub(super) fn tensor(&mut self, name: &str) -> Result<Option<TensorData>, String> {
        fn read<S: ModuleStore>(s: &mut S, name: &str) -> Result<Option<TensorData>, String>
        where
            S::Error: std::fmt::Display,
        {
            match s.get_tensor(name).map_err(|e| e.to_string())? {
                Some(t) => burn::store::bridge::to_data(t)
                    .map(Some)
                    .map_err(|e| format!("tensor {name}: {e}")),
                None => Ok(None),
            }
        }
        match self {
            Store::Safetensors(s) => read(s.as_mut(), name),
            Store::Pytorch(s) => read(s.as_mut(), name),
        }
    }

    /// Loads the file's tensors into `module`, renaming them by the regex
    /// `remaps` (pattern, replacement) in order. Tensors the module lacks are
    /// ignored; what it needs but the file lacks is listed in the result. A
    /// tensor that cannot be applied (a wrong shape) is an error naming it.
    pub(super) fn load_into<M: ModuleSnapshot>(
        self,
        module: &mut M,
        remaps: &[(String, String)],
    ) -> Result<ApplyResult, String> {
        let result = match self {
            Store::Safetensors(s) => {
                let mut s = remaps
                    .iter()
                    .fold(*s, |s, (from, to)| s.with_key_remapping(from, to.clone()))
                    .allow_partial(true);
                module.load_from(&mut s).map_err(|e| e.to_string())
            }
            Store::Pytorch(s) => {
                let mut s = remaps
                    .iter()
                    .fold(*s, |s, (from, to)| s.with_key_remapping(from, to.clone()))
                    .allow_partial(true);
                module.load_from(&mut s).map_err(|e| e.to_string())
            }
        }?;
        match result.errors.first() {
            Some(e) => Err(format!("tensor {e}")),
            None => Ok(result),
        }
    }
}

/// Tensors found in a weights file: the wrapping key of the `.pt` dict they
/// are under (if any), the prefix of their names, and their names (prefix
/// stripped) and shapes.
pub(super) type Located = (Option<&'static str>, String, Vec<(String, Vec<usize>)>);

/// Finds a network's tensors in `path`: at the top of the file or, for a
/// `.pt` / `.pth`, under one of the keys `wrappers`, named with the first
/// of `prefixes` under which the tensor `anchor` exists. `what` says what
/// the file is not when none is found.
pub(super) fn locate(
    path: &Path,
    wrappers: &[Option<&'static str>],
    prefixes: &[&str],
    anchor: &str,
    what: &str,
) -> Result<Located, String> {
    let mut tops = vec![None];
    if path.extension().is_none_or(|e| e != "safetensors") {
        tops.extend_from_slice(wrappers);
    }
    let mut unreadable = None;
    for top in tops {
        let shapes = match Store::open(path, top)?.shapes() {
            Ok(shapes) => shapes,
            Err(e) => {
                unreadable.get_or_insert(e);
                continue;
            }
        };
        let prefix = prefixes
            .iter()
            .find(|p| shapes.iter().any(|(k, _)| *k == format!("{p}{anchor}")));
        if let Some(prefix) = prefix {
            let stripped = shapes
                .iter()
                .filter_map(|(k, s)| k.strip_prefix(prefix).map(|k| (k.to_string(), s.clone())))
                .collect();
            return Ok((top, prefix.to_string(), stripped));
        }
    }
    Err(unreadable.unwrap_or_else(|| format!("no tensor {anchor} ({what})")))
}

/// Reads the layout from tensor names (prefix already stripped): stem width
/// from `conv1.weight`, blocks per stage from `layerK.I.` and bottlenecks
/// from `conv3`.
fn layout_of(shapes: &[(String, Vec<usize>)]) -> Result<ResNetLayout, String> {
    let width = shapes
        .iter()
        .find(|(k, _)| k == "conv1.weight")
        .map(|(_, s)| s.first().copied().unwrap_or(0))
        .ok_or("no tensor conv1.weight (not a torchvision or R3M ResNet)")?;
    let mut counts = [0usize; 4];
    for (k, _) in shapes {
        for (stage, count) in counts.iter_mut().enumerate() {
            if let Some(rest) = k.strip_prefix(&format!("layer{}.", stage + 1))
                && let Some(i) = rest.split('.').next().and_then(|i| i.parse::<usize>().ok())
            {
                *count = (*count).max(i + 1);
            }
        }
    }
    let bottleneck = shapes.iter().any(|(k, _)| k.starts_with("layer1.0.conv3."));
    let depth = match (counts, bottleneck) {
        ([2, 2, 2, 2], false) => 18,
        ([3, 4, 6, 3], false) => 34,
        ([3, 4, 6, 3], true) => 50,
        _ => {
            return Err(format!(
                "blocks per stage {counts:?}{} are not ResNet-18, 34 or 50",
                if bottleneck { " (bottleneck)" } else { "" }
            ));
        }
    };
    Ok(ResNetLayout { depth, width })
}

/// Loads a ResNet from `path`. `depth`, when given, must match the file.
/// Every tensor the network needs must be in the file with its shape; the
/// classifier (`fc.*`) and anything else are ignored. Errors name the tensor.
pub fn load_resnet(
    path: &Path,
    depth: Option<usize>,
    device: &Device,
) -> Result<LoadedResNet, String> {
    let at = |e: String| format!("{}: {e}", path.display());
    // A `.pt` may wrap the state dict in a dict (R3M: under `r3m`).
    let (top, prefix, stripped) = locate(
        path,
        &[Some("r3m"), Some("state_dict"), Some("model")],
        &["module.convnet.", "convnet.", "module.", ""],
        "conv1.weight",
        "not a torchvision or R3M ResNet",
    )
    .map_err(at)?;
    let layout = layout_of(&stripped).map_err(at)?;
    if let Some(d) = depth
        && d != layout.depth
    {
        return Err(at(format!(
            "holds a ResNet-{}, not a ResNet-{d}",
            layout.depth
        )));
    }
    let mut net = layout.init(device).map_err(|e| at(e.to_string()))?;
    let escaped = regex_escape(&prefix);
    let remaps = [
        (
            format!("^{escaped}(.*)\\.downsample\\.0\\.(.*)$"),
            "$1.downsample.conv.$2".to_string(),
        ),
        (
            format!("^{escaped}(.*)\\.downsample\\.1\\.(.*)$"),
            "$1.downsample.bn.$2".to_string(),
        ),
        (format!("^{escaped}(.*)$"), "$1".to_string()),
    ];
    let result = Store::open(path, top)
        .map_err(at)?
        .load_into(&mut net, &remaps)
        .map_err(at)?;
    if let Some((name, _)) = result
        .missing
        .iter()
        .find(|(name, _)| !name.ends_with("num_batches_tracked"))
    {
        return Err(at(format!(
            "has no tensor {prefix}{} (a ResNet-{} of width {} needs it)",
            torchvision_name(name),
            layout.depth,
            layout.width
        )));
    }
    Ok(LoadedResNet {
        net,
        layout,
        prefix,
    })
}

/// The name torchvision gives a parameter of this module (for error messages).
fn torchvision_name(burn_name: &str) -> String {
    burn_name
        .replace("downsample.conv.", "downsample.0.")
        .replace("downsample.bn.", "downsample.1.")
        .replace(".gamma", ".weight")
        .replace(".beta", ".bias")
}

/// `text` with every character but letters, digits and `_` escaped for a regex.
pub(super) fn regex_escape(text: &str) -> String {
    text.chars()
        .flat_map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                vec![c]
            } else {
                vec!['\\', c]
            }
        })
        .collect()
}
