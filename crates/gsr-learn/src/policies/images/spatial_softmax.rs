//! Spatial softmax (Levine et al. 2016; robomimic's `SpatialSoftmax`, which
//! Diffusion Policy puts in place of the ResNet's average pool): a 1x1
//! convolution makes `keypoints` maps from the backbone's features, each map
//! becomes a probability over its pixels, and its expected pixel position
//! (x and y in [-1, 1]) is the keypoint. Positions survive where an average
//! pool would blur them away, which a policy that must reach for an object
//! needs.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

/// The 1x1 convolution to keypoint maps, then [`keypoint_coordinates`].
#[derive(Module, Debug)]
pub struct SpatialSoftmax {
    keypoints: Conv2d,
}

impl SpatialSoftmax {
    /// Keypoints from a feature map of `channels` channels.
    pub fn new(channels: usize, keypoints: usize, device: &Device) -> Self {
        Self {
            keypoints: Conv2dConfig::new([channels, keypoints], [1, 1]).init(device),
        }
    }

    /// # Shapes
    /// `[batch, channels, H, W] -> [batch, 2 * keypoints]`
    pub fn forward(&self, features: Tensor<4>) -> Tensor<2> {
        keypoint_coordinates(self.keypoints.forward(features))
    }
}

/// The expected position of each map under the softmax of its values
/// (temperature 1, robomimic's default): `[batch, K, H, W]` to
/// `[batch, 2 K]`, ordered `x0, y0, x1, y1, ...`; x runs from -1 at the
/// left column to 1 at the right, y from -1 at the top row to 1 at the
/// bottom (robomimic's `linspace(-1, 1)` grid).
pub fn keypoint_coordinates(maps: Tensor<4>) -> Tensor<2> {
    let [batch, k, h, w] = maps.dims();
    let device = maps.device();
    let attention = softmax(maps.reshape([batch, k, h * w]), 2);
    let grid = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|i| {
                if n > 1 {
                    -1.0 + 2.0 * i as f32 / (n - 1) as f32
                } else {
                    0.0
                }
            })
            .collect()
    };
    let (gx, gy) = (grid(w), grid(h));
    let (xs, ys): (Vec<f32>, Vec<f32>) = (0..h * w).map(|p| (gx[p % w], gy[p / w])).unzip();
    let position = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 1, h * w]), &device);
    let x = (attention.clone() * position(xs)).sum_dim(2);
    let y = (attention * position(ys)).sum_dim(2);
    Tensor::cat(vec![x, y], 2).reshape([batch, 2 * k])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_one_hot_map_gives_its_pixels_coordinates() {
        let device = Device::default();
        let (h, w) = (5, 4);
        // Two maps: one peaked at row 1, column 3; one at row 4, column 0.
        let mut values = vec![0.0f32; 2 * h * w];
        values[w + 3] = 50.0;
        values[h * w + 4 * w] = 50.0;
        let maps = Tensor::<4>::from_data(TensorData::new(values, [1, 2, h, w]), &device);
        let out = keypoint_coordinates(maps)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let expected = [1.0, -1.0 + 2.0 / 4.0, -1.0, 1.0];
        for (got, want) in out.iter().zip(expected) {
            assert!((got - want).abs() < 1e-5, "{out:?} vs {expected:?}");
        }
        // A flat map's keypoint is the centre of the frame.
        let flat = Tensor::<4>::zeros([1, 1, h, w], &device);
        let centre = keypoint_coordinates(flat)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(centre.iter().all(|v| v.abs() < 1e-6), "{centre:?}");
    }
}
