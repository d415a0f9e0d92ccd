//! A pretrained network ready to embed frames, run where it runs fastest:
//! on the CPU through its own inference path ([`CpuResNet`],
//! [`CpuVit`]), on a GPU device through burn. `gsr embed` and `gsr bench
//! embed` both embed through it.

use burn::prelude::*;
use ndarray::{Array2, ArrayView4};

use super::resnet::{CpuResNet, ResNet};
use super::vit::{CpuVit, Vit};
use crate::device::is_cpu;
use crate::error::LearnError;

/// A pretrained ResNet or DINOv2 ViT on the device it was made for.
pub enum PretrainedNet {
    /// A ResNet through burn (GPU devices).
    ResNet(Box<ResNet>),
    /// A ResNet folded for the CPU.
    CpuResNet(Box<CpuResNet>),
    /// A ViT through burn (GPU devices).
    Vit(Box<Vit>),
    /// A ViT read out for the CPU.
    CpuVit(Box<CpuVit>),
}

impl PretrainedNet {
    /// `net` for embedding on `device`.
    pub fn resnet(net: ResNet, device: &Device) -> Result<Self, LearnError> {
        Ok(if is_cpu(device) {
            Self::CpuResNet(Box::new(
                CpuResNet::fold(&net).map_err(LearnError::Encoder)?,
            ))
        } else {
            Self::ResNet(Box::new(net))
        })
    }

    /// `net` for embedding on `device`.
    pub fn vit(net: Vit, device: &Device) -> Result<Self, LearnError> {
        Ok(if is_cpu(device) {
            Self::CpuVit(Box::new(CpuVit::read(&net).map_err(LearnError::Encoder)?))
        } else {
            Self::Vit(Box::new(net))
        })
    }

    /// `[batch, 3, H, W]` prepared frames to `[batch, embedding]`.
    pub fn forward(
        &self,
        frames: ArrayView4<f32>,
        device: &Device,
    ) -> Result<Array2<f32>, LearnError> {
        let input = || {
            let (n, c, h, w) = frames.dim();
            let values: Vec<f32> = frames.iter().copied().collect();
            Tensor::<4>::from_data(TensorData::new(values, [n, c, h, w]), device)
        };
        match self {
            Self::CpuResNet(net) => Ok(net.forward(frames)),
            Self::CpuVit(net) => net.forward(frames).map_err(LearnError::Frames),
            Self::ResNet(net) => rows_of(net.forward(input())),
            Self::Vit(net) => rows_of(net.forward(input())),
        }
    }
}

/// A `[rows, columns]` tensor's values as an array.
pub fn rows_of(z: Tensor<2>) -> Result<Array2<f32>, LearnError> {
    let [b, d] = z.dims();
    let values = z
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Encoder(format!("{e:?}")))?;
    Ok(Array2::from_shape_vec((b, d), values).expect("b x d values"))
}
