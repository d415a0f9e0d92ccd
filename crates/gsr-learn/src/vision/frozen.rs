//! Frozen frame encoders: networks that turn a camera's frames into
//! embeddings and are not changed by what they feed. The weights embed
//! frames through them (`gsr embed`), and a policy can see its cameras
//! through one ("frozen features", as R3M and VIP evaluate their
//! representations): every training frame is embedded once, the
//! embeddings are appended to the low-dim keys, and training costs what a
//! low-dim policy costs. Acting embeds each new frame with the same network
//! and the same preparation ([`FrozenNet::embed`]), and a checkpoint stores
//! the network beside the policy ([`FrozenCameras::save`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use gsr_env::ImageKey;
use ndarray::{Array2, Array4, ArrayView4, Axis, s};
use serde::{Deserialize, Serialize};

use super::contrastive::Embed;
use super::conv::{ConvEncoder, ConvEncoderConfig};
use super::preprocess::{Preprocess, ResizeFilter};
use super::pretrained::{PretrainedNet, rows_of};
use super::resnet::load_resnet;
use super::vit::load_vit;
use crate::error::LearnError;

/// Which pretrained network a weights file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PretrainedKind {
    /// A torchvision-layout ResNet (or R3M); `depth` is checked against the
    /// file when given.
    Resnet {
        /// 18, 34 or 50.
        depth: Option<usize>,
    },
    /// A DINOv2 ViT.
    Dinov2,
}

/// A pretrained network read from its weights file.
pub struct LoadedPretrained {
    /// The network, ready to embed on the device it was loaded for.
    pub net: PretrainedNet,
    /// What was read: kind, layout, naming and key prefix.
    pub about: serde_json::Value,
}

/// Reads the pretrained network `kind` from `weights` for `device`.
pub fn load_pretrained(
    kind: &PretrainedKind,
    weights: &Path,
    device: &Device,
) -> Result<LoadedPretrained, LearnError> {
    match kind {
        PretrainedKind::Resnet { depth } => {
            let loaded = load_resnet(weights, *depth, device).map_err(LearnError::Encoder)?;
            let about = serde_json::json!({
                "kind": "resnet",
                "depth": loaded.layout.depth,
                "width": loaded.layout.width,
                "layout": if loaded.prefix.is_empty() { "torchvision" } else { "r3m" },
                "prefix": loaded.prefix,
            });
            Ok(LoadedPretrained {
                net: PretrainedNet::resnet(loaded.net, device)?,
                about,
            })
        }
        PretrainedKind::Dinov2 => {
            let loaded = load_vit(weights, None, device).map_err(LearnError::Encoder)?;
            let about = serde_json::json!({
                "kind": "dinov2",
                "layout": loaded.layout,
                "naming": if loaded.hugging_face { "transformers" } else { "official" },
                "prefix": loaded.prefix,
            });
            Ok(LoadedPretrained {
                net: PretrainedNet::vit(loaded.net, device)?,
                about,
            })
        }
    }
}

/// Frames as the self-trained encoder keeps them: resized (bilinear,
/// antialiased) so that the shorter side has `size` pixels, channel-first,
/// rounded to uint8. `frames` are `N x H x W x C` uint8.
pub fn tcn_frames(size: usize, frames: ArrayView4<'_, u8>) -> Result<Array4<u8>, LearnError> {
    let store = Preprocess {
        resize: Some(size),
        filter: ResizeFilter::Bilinear,
        crop: None,
        mean: vec![0.0],
        std: vec![1.0 / 255.0],
    };
    Ok(store
        .apply(frames)
        .map_err(LearnError::Frames)?
        .mapv(|v| v.round().clamp(0.0, 255.0) as u8))
}

/// Rows `rows` of frames kept by [`tcn_frames`] as the self-trained
/// encoder's input (centred on 0.5, [`Preprocess::centred`]), for training
/// and embedding alike.
pub fn tcn_input(frames: &Array4<u8>, rows: &[usize], device: &Device) -> Tensor<4> {
    let prep = Preprocess::centred(None);
    let (mean, std) = (prep.mean[0], prep.std[0]);
    let (_, c, h, w) = frames.dim();
    let mut values = Vec::with_capacity(rows.len() * c * h * w);
    for &r in rows {
        values.extend(
            frames
                .slice(s![r, .., .., ..])
                .iter()
                .map(|&v| (f32::from(v) / 255.0 - mean) / std),
        );
    }
    Tensor::<4>::from_data(TensorData::new(values, [rows.len(), c, h, w]), device)
}

/// An encoder whose embeddings a policy sees.
pub enum FrozenNet {
    /// The small encoder trained on the dataset's frames (`tcn`).
    Tcn {
        /// The network.
        net: ConvEncoder,
        /// Its sizes (the side frames are resized to among them).
        config: ConvEncoderConfig,
    },
    /// A pretrained ResNet or DINOv2 ViT.
    Pretrained {
        /// The network.
        net: PretrainedNet,
        /// Which network the file holds.
        kind: PretrainedKind,
        /// How frames are prepared for it.
        preprocess: Preprocess,
        /// The weights file it was read from (copied into checkpoints).
        weights: PathBuf,
        /// SHA-256 of that file, hex ([`sha256`]), taken once when it was
        /// read and recorded in checkpoints.
        sha256: String,
    },
}

impl std::fmt::Debug for FrozenNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Tcn { config, .. } => write!(f, "FrozenNet::Tcn({config:?})"),
            Self::Pretrained { kind, weights, .. } => {
                write!(f, "FrozenNet::Pretrained({kind:?}, {})", weights.display())
            }
        }
    }
}

/// Frames per forward pass when embedding many.
const EMBED_BATCH: usize = 64;

impl FrozenNet {
    /// The embeddings of `frames` (`N x H x W x C` uint8), one row each.
    pub fn embed(
        &self,
        frames: ArrayView4<'_, u8>,
        device: &Device,
    ) -> Result<Array2<f32>, LearnError> {
        match self {
            Self::Tcn { net, config } => {
                let small = tcn_frames(config.image_size, frames)?;
                let rows: Vec<usize> = (0..small.dim().0).collect();
                let parts = rows
                    .chunks(EMBED_BATCH)
                    .map(|chunk| rows_of(net.embed(tcn_input(&small, chunk, device))))
                    .collect::<Result<Vec<_>, _>>()?;
                let views: Vec<_> = parts.iter().map(|p| p.view()).collect();
                Ok(ndarray::concatenate(Axis(0), &views).expect("rows of one width"))
            }
            Self::Pretrained {
                net, preprocess, ..
            } => {
                let mut prepared = preprocess.apply(frames).map_err(LearnError::Frames)?;
                if prepared.dim().1 == 1 {
                    // Grey frames feed all three input channels of a pretrained network.
                    prepared = ndarray::concatenate(
                        Axis(1),
                        &[prepared.view(), prepared.view(), prepared.view()],
                    )
                    .expect("same shapes");
                }
                net.forward(prepared.view(), device)
            }
        }
    }

    /// The bytes of its network's file: the self-trained encoder's
    /// parameters as safetensors, or the pretrained weights file as it is.
    pub fn network_bytes(&self) -> Result<Vec<u8>, LearnError> {
        let failed = |e: String| LearnError::Encoder(e);
        match self {
            Self::Tcn { net, .. } => {
                let mut store = SafetensorsStore::from_bytes(None)
                    .clear_metadata()
                    .metadata("format", "safetensors");
                net.save_into(&mut store)
                    .map_err(|e| failed(format!("{e:?}")))?;
                store.get_bytes().map_err(|e| failed(format!("{e:?}")))
            }
            Self::Pretrained { weights, .. } => {
                std::fs::read(weights).map_err(|e| failed(format!("{}: {e}", weights.display())))
            }
        }
    }

    /// The self-trained encoder `config` for frames of `key`'s size, its
    /// parameters read from the safetensors file `path` (as
    /// [`FrozenNet::network_bytes`] writes them), on `device`.
    pub fn load_tcn(
        config: &ConvEncoderConfig,
        key: &ImageKey,
        path: &Path,
        device: &Device,
    ) -> Result<Self, LearnError> {
        config.validate()?;
        let (h, w) =
            Preprocess::centred(Some(config.image_size)).output_size(key.height, key.width);
        let mut net = config.init_seeded((key.channels, h, w), device, 0);
        let mut store = SafetensorsStore::from_file(path);
        net.load_from(&mut store)
            .map_err(|e| LearnError::Encoder(e.to_string()))?;
        Ok(Self::Tcn {
            net,
            config: config.clone(),
        })
    }

    /// The record a checkpoint keeps of it, with the file its network is in.
    fn record(&self, file: String) -> FrozenRecord {
        match self {
            Self::Tcn { config, .. } => FrozenRecord::Tcn {
                net: config.clone(),
                file,
            },
            Self::Pretrained {
                kind,
                preprocess,
                sha256,
                ..
            } => FrozenRecord::Pretrained {
                network: kind.clone(),
                preprocess: preprocess.clone(),
                file,
                sha256: sha256.clone(),
            },
        }
    }
}

/// SHA-256 of a file, hex.
pub fn sha256(path: &Path) -> Result<String, LearnError> {
    use sha2::Digest;
    let failed = |e: std::io::Error| LearnError::Encoder(format!("{}: {e}", path.display()));
    let mut file = std::fs::File::open(path).map_err(failed)?;
    let mut hasher = sha2::Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(failed)?;
    Ok(format!("{:x}", hasher.finalize()))
}

/// What a checkpoint's `config.json` records of one camera's frozen
/// encoder; its network is the file `file` of the checkpoint directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum FrozenRecord {
    /// The self-trained encoder, its parameters in `file` (safetensors).
    Tcn {
        /// Its sizes.
        net: ConvEncoderConfig,
        /// The file in the checkpoint.
        file: String,
    },
    /// A pretrained network, a copy of its weights file in `file`.
    Pretrained {
        /// Which network.
        network: PretrainedKind,
        /// How frames are prepared for it.
        preprocess: Preprocess,
        /// The file in the checkpoint.
        file: String,
        /// SHA-256 of that file, checked when the checkpoint is read.
        sha256: String,
    },
}

impl FrozenRecord {
    fn file(&self) -> &str {
        match self {
            Self::Tcn { file, .. } | Self::Pretrained { file, .. } => file,
        }
    }
}

/// One camera seen through a frozen encoder, as a checkpoint records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrozenCamera {
    /// The image key (its frame size is in the checkpoint's `image_keys`).
    pub key: String,
    /// Values of its embedding.
    pub dim: usize,
    /// The encoder.
    pub encoder: FrozenRecord,
}

/// The frozen encoders of a policy's cameras, in the order of its
/// `image_keys`: each camera's embedding follows the low-dim keys in that
/// order. Cameras may share one network (a pretrained file).
#[derive(Debug, Clone)]
pub struct FrozenCameras {
    /// Per camera, what the checkpoint records.
    pub cameras: Vec<FrozenCamera>,
    /// Per camera, its image key with the frame size.
    pub keys: Vec<ImageKey>,
    nets: Vec<Arc<FrozenNet>>,
}

impl FrozenCameras {
    /// Cameras `keys` with their networks `nets` (one each, possibly shared)
    /// and embedding widths `dims`.
    pub fn new(
        keys: &[ImageKey],
        nets: Vec<Arc<FrozenNet>>,
        dims: &[usize],
    ) -> Result<Self, LearnError> {
        if keys.len() != nets.len() || keys.len() != dims.len() {
            return Err(LearnError::Config(format!(
                "{} cameras, {} encoders and {} widths",
                keys.len(),
                nets.len(),
                dims.len()
            )));
        }
        let mut cameras = Vec::with_capacity(keys.len());
        for (i, ((key, net), &dim)) in keys.iter().zip(&nets).zip(dims).enumerate() {
            cameras.push(FrozenCamera {
                key: key.name.clone(),
                dim,
                encoder: net.record(file_name(&nets, i, net)),
            });
        }
        Ok(Self {
            cameras,
            keys: keys.to_vec(),
            nets,
        })
    }

    /// Values all cameras' embeddings add to an observation.
    pub fn width(&self) -> usize {
        self.cameras.iter().map(|c| c.dim).sum()
    }

    /// The embeddings of one frame per camera (in order, each of its
    /// key's size, `height x width x channels` uint8), concatenated.
    pub fn embed_one(&self, frames: &[&[u8]], device: &Device) -> Result<Vec<f32>, LearnError> {
        let mut out = Vec::with_capacity(self.width());
        let cameras = self.cameras.iter().zip(&self.keys).zip(&self.nets);
        for (((camera, key), net), pixels) in cameras.zip(frames) {
            let frame = ArrayView4::from_shape((1, key.height, key.width, key.channels), pixels)
                .map_err(|e| LearnError::Frames(format!("{}: {e}", camera.key)))?;
            let z = net.embed(frame, device)?;
            if z.ncols() != camera.dim {
                return Err(LearnError::Encoder(format!(
                    "the encoder of '{}' gave {} values, not {}",
                    camera.key,
                    z.ncols(),
                    camera.dim
                )));
            }
            out.extend(z.iter().copied());
        }
        Ok(out)
    }

    /// Writes the networks into the checkpoint directory `dir` (each file once).
    pub fn save(&self, dir: &Path) -> Result<(), LearnError> {
        for (camera, net) in self.cameras.iter().zip(&self.nets) {
            let path = dir.join(camera.encoder.file());
            if path.exists() {
                continue;
            }
            std::fs::write(&path, net.network_bytes()?)
                .map_err(|e| LearnError::Encoder(format!("{}: {e}", camera.encoder.file())))?;
        }
        Ok(())
    }

    /// Reads the networks of `cameras` from the checkpoint directory `dir`;
    /// `keys` are the cameras' frame sizes.
    pub fn load(
        dir: &Path,
        cameras: &[FrozenCamera],
        keys: &[ImageKey],
        device: &Device,
    ) -> Result<Self, LearnError> {
        let failed = |e: String| LearnError::Encoder(e);
        let mut nets: Vec<Arc<FrozenNet>> = Vec::with_capacity(cameras.len());
        let mut frames = Vec::with_capacity(cameras.len());
        for (i, camera) in cameras.iter().enumerate() {
            let key = keys.iter().find(|k| k.name == camera.key).ok_or_else(|| {
                LearnError::Config(format!(
                    "frozen camera '{}' is not among image_keys",
                    camera.key
                ))
            })?;
            frames.push(key.clone());
            let file = camera.encoder.file();
            if let Some(j) = cameras[..i].iter().position(|c| c.encoder.file() == file) {
                nets.push(nets[j].clone());
                continue;
            }
            let path = dir.join(file);
            let net = match &camera.encoder {
                FrozenRecord::Tcn { net, .. } => FrozenNet::load_tcn(net, key, &path, device)
                    .map_err(|e| failed(format!("{file}: {e}")))?,
                FrozenRecord::Pretrained {
                    network,
                    preprocess,
                    sha256: want,
                    ..
                } => {
                    let got = sha256(&path)?;
                    if &got != want {
                        return Err(failed(format!(
                            "{file}: SHA-256 {got} is not the recorded {want}; the file was changed"
                        )));
                    }
                    FrozenNet::Pretrained {
                        net: load_pretrained(network, &path, device)
                            .map_err(|e| failed(format!("{file}: {e}")))?
                            .net,
                        kind: network.clone(),
                        preprocess: preprocess.clone(),
                        weights: path,
                        sha256: got,
                    }
                }
            };
            nets.push(Arc::new(net));
        }
        Ok(Self {
            cameras: cameras.to_vec(),
            keys: frames,
            nets,
        })
    }
}

/// The checkpoint file of camera `i`'s network: a network shared with an
/// earlier camera keeps that camera's file.
fn file_name(nets: &[Arc<FrozenNet>], i: usize, net: &Arc<FrozenNet>) -> String {
    let first = nets[..i]
        .iter()
        .position(|n| Arc::ptr_eq(n, net))
        .unwrap_or(i);
    match &**net {
        FrozenNet::Tcn { .. } => format!("frozen-encoder-{first}.safetensors"),
        FrozenNet::Pretrained { weights, .. } => {
            let ext = weights
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("safetensors");
            format!("frozen-encoder-{first}.{ext}")
        }
    }
}
