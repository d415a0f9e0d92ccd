//! Camera frames to network input: scaling to [0, 1], torchvision's
//! antialiased `Resize` of the shorter side (bilinear as torchvision and R3M
//! prepare frames for a ResNet, or bicubic as DINOv2 does), `CenterCrop`, and
//! per-channel mean / std, in that order.

use ndarray::{Array4, ArrayView3, ArrayView4};
use serde::{Deserialize, Serialize};

/// ImageNet channel means (torchvision's pretrained weights and R3M).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The filter of an antialiased resize (PyTorch's `antialias=True`, PIL's filters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResizeFilter {
    /// The triangle filter (`InterpolationMode.BILINEAR`).
    #[default]
    Bilinear,
    /// The cubic filter with a = -0.5 (`InterpolationMode.BICUBIC`).
    Bicubic,
}

impl ResizeFilter {
    /// Half-width of the filter at unit scale.
    fn support(self) -> f64 {
        match self {
            ResizeFilter::Bilinear => 1.0,
            ResizeFilter::Bicubic => 2.0,
        }
    }

    /// The filter's weight at distance `x` (in input pixels at unit scale).
    fn weight(self, x: f64) -> f64 {
        let x = x.abs();
        match self {
            ResizeFilter::Bilinear => (1.0 - x).max(0.0),
            ResizeFilter::Bicubic => {
                const A: f64 = -0.5;
                if x < 1.0 {
                    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    (((x - 5.0) * x + 8.0) * x - 4.0) * A
                } else {
                    0.0
                }
            }
        }
    }
}

/// How frames become an encoder's input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocess {
    /// Resize so that the shorter side has this many pixels (antialiased,
    /// torchvision's `Resize(size)`); `None` keeps the size.
    pub resize: Option<usize>,
    /// The resize's filter (default bilinear).
    #[serde(default)]
    pub filter: ResizeFilter,
    /// Centre-crop to a square of this side (torchvision's `CenterCrop`); `None` keeps the frame.
    pub crop: Option<usize>,
    /// Per-channel mean subtracted after scaling to [0, 1] (one value for every channel if shorter).
    pub mean: Vec<f32>,
    /// Per-channel standard deviation divided by.
    pub std: Vec<f32>,
}

impl Preprocess {
    /// torchvision's ImageNet evaluation transform: `Resize(256)`, `CenterCrop(224)`, ImageNet mean / std.
    pub fn imagenet() -> Self {
        Self {
            resize: Some(256),
            filter: ResizeFilter::Bilinear,
            crop: Some(224),
            mean: IMAGENET_MEAN.to_vec(),
            std: IMAGENET_STD.to_vec(),
        }
    }

    /// DINOv2's evaluation transform: `Resize(256, BICUBIC)`,
    /// `CenterCrop(224)`, ImageNet mean / std.
    pub fn dinov2() -> Self {
        Self {
            filter: ResizeFilter::Bicubic,
            ..Self::imagenet()
        }
    }

    /// The frames' own size, centred on 0.5 (the self-trained encoder's input).
    pub fn centred(resize: Option<usize>) -> Self {
        Self {
            resize,
            filter: ResizeFilter::Bilinear,
            crop: None,
            mean: vec![0.5],
            std: vec![0.25],
        }
    }

    /// The input size `(height, width)` frames of `height x width` become.
    pub fn output_size(&self, height: usize, width: usize) -> (usize, usize) {
        let (h, w) = match self.resize {
            Some(side) => resized(height, width, side),
            None => (height, width),
        };
        match self.crop {
            Some(c) => (c, c),
            None => (h, w),
        }
    }

    /// Checks the settings and that frames of `height x width x channels` can be prepared.
    pub fn check(&self, height: usize, width: usize, channels: usize) -> Result<(), String> {
        if height == 0 || width == 0 || channels == 0 {
            return Err(format!(
                "frames of {height} x {width} x {channels} have no pixels"
            ));
        }
        if self.resize == Some(0) || self.crop == Some(0) {
            return Err("resize and crop sizes must be at least 1".into());
        }
        for (name, v) in [("mean", &self.mean), ("std", &self.std)] {
            if v.is_empty() || (v.len() != 1 && v.len() != channels) {
                return Err(format!(
                    "{name} has {} values for {channels} channels",
                    v.len()
                ));
            }
        }
        if let Some(s) = self.std.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(format!("std {s} must be finite and > 0"));
        }
        let (h, w) = match self.resize {
            Some(side) => resized(height, width, side),
            None => (height, width),
        };
        if let Some(c) = self.crop
            && (c > h || c > w)
        {
            return Err(format!(
                "a centre crop of {c} does not fit frames of {h} x {w}{}",
                if self.resize.is_some() {
                    " (after resizing)"
                } else {
                    ""
                }
            ));
        }
        Ok(())
    }

    /// Prepares `frames` (`N x H x W x C` uint8, RGB) as `N x C x H' x W'` f32.
    pub fn apply(&self, frames: ArrayView4<'_, u8>) -> Result<Array4<f32>, String> {
        let (n, height, width, channels) = frames.dim();
        self.check(height, width, channels)?;
        let (oh, ow) = self.output_size(height, width);
        let mut out = Array4::<f32>::zeros((n, channels, oh, ow));
        for (i, frame) in frames.outer_iter().enumerate() {
            let scaled = frame.mapv(|v| f32::from(v) / 255.0);
            let resized = match self.resize {
                Some(side) => {
                    let (h, w) = resized(height, width, side);
                    resize_antialiased(scaled.view(), h, w, self.filter)
                }
                None => scaled,
            };
            let (h, w, _) = resized.dim();
            let (top, left) = match self.crop {
                // torchvision rounds the offsets of a centre crop half to even (Python's round).
                Some(c) => (
                    ((h - c) as f64 / 2.0).round_ties_even() as usize,
                    ((w - c) as f64 / 2.0).round_ties_even() as usize,
                ),
                None => (0, 0),
            };
            for c in 0..channels {
                let mean = self.mean[c.min(self.mean.len() - 1)];
                let std = self.std[c.min(self.std.len() - 1)];
                for y in 0..oh {
                    for x in 0..ow {
                        out[(i, c, y, x)] = (resized[(top + y, left + x, c)] - mean) / std;
                    }
                }
            }
        }
        Ok(out)
    }
}

/// torchvision's `Resize(side)` size: the shorter side becomes `side`, the
/// longer keeps the aspect ratio (truncated).
fn resized(height: usize, width: usize, side: usize) -> (usize, usize) {
    if height <= width {
        (side, (side * width / height).max(1))
    } else {
        ((side * height / width).max(1), side)
    }
}

/// The taps of each output coordinate of an antialiased resize (PyTorch's
/// `antialias=True`, PIL's filters): the first input index and the
/// normalised weights.
fn taps(input: usize, output: usize, filter: ResizeFilter) -> Vec<(usize, Vec<f32>)> {
    let scale = input as f64 / output as f64;
    let stretch = scale.max(1.0);
    let support = filter.support() * stretch;
    let inv = 1.0 / stretch;
    (0..output)
        .map(|i| {
            let center = scale * (i as f64 + 0.5);
            let lo = ((center - support + 0.5).floor().max(0.0)) as usize;
            let hi = ((center + support + 0.5).floor() as usize).min(input);
            let raw: Vec<f64> = (lo..hi)
                .map(|j| filter.weight((j as f64 - center + 0.5) * inv))
                .collect();
            let total: f64 = raw.iter().sum();
            (lo, raw.iter().map(|w| (w / total) as f32).collect())
        })
        .collect()
}

/// The antialiased resize from `input` samples to `output` (as [`taps`])
/// as a dense `output x input` row-major weight matrix, for resampling
/// learnt grids.
pub(super) fn antialiased_matrix(input: usize, output: usize, filter: ResizeFilter) -> Vec<f64> {
    let mut m = vec![0.0; output * input];
    for (o, (lo, weights)) in taps(input, output, filter).into_iter().enumerate() {
        for (k, w) in weights.into_iter().enumerate() {
            m[o * input + lo + k] = w as f64;
        }
    }
    m
}

/// Resizes an `H x W x C` image to `height x width` with an antialiased
/// filter, rows then columns (separable).
fn resize_antialiased(
    image: ArrayView3<'_, f32>,
    height: usize,
    width: usize,
    filter: ResizeFilter,
) -> ndarray::Array3<f32> {
    let (h, w, c) = image.dim();
    let across = taps(w, width, filter);
    let mut wide = ndarray::Array3::<f32>::zeros((h, width, c));
    for y in 0..h {
        for (x, (lo, weights)) in across.iter().enumerate() {
            for ch in 0..c {
                wide[(y, x, ch)] = weights
                    .iter()
                    .enumerate()
                    .map(|(k, wt)| wt * image[(y, lo + k, ch)])
                    .sum();
            }
        }
    }
    let down = taps(h, height, filter);
    let mut out = ndarray::Array3::<f32>::zeros((height, width, c));
    for (y, (lo, weights)) in down.iter().enumerate() {
        for x in 0..width {
            for ch in 0..c {
                out[(y, x, ch)] = weights
                    .iter()
                    .enumerate()
                    .map(|(k, wt)| wt * wide[(lo + k, x, ch)])
                    .sum();
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resizing_to_the_same_size_is_the_identity() {
        let img = ndarray::Array3::from_shape_fn((5, 7, 3), |(y, x, c)| (y * 7 + x + c) as f32);
        assert_eq!(
            resize_antialiased(img.view(), 5, 7, ResizeFilter::Bilinear),
            img
        );
    }

    #[test]
    fn halving_averages_pixel_pairs() {
        // A factor-2 antialiased reduction weights the 4 nearest inputs 1:3:3:1.
        let img = ndarray::Array3::from_shape_fn((1, 8, 1), |(_, x, _)| x as f32);
        let out = resize_antialiased(img.view(), 1, 4, ResizeFilter::Bilinear);
        let want = [
            (0.0 * 3.0 + 1.0 * 3.0 + 2.0) / 7.0,
            2.5,
            4.5,
            (5.0 + 6.0 * 3.0 + 7.0 * 3.0) / 7.0,
        ];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn sizes_follow_torchvision() {
        let p = Preprocess::imagenet();
        assert_eq!(resized(84, 84, 256), (256, 256));
        assert_eq!(resized(480, 640, 256), (256, 341));
        assert_eq!(p.output_size(480, 640), (224, 224));
        assert!(
            Preprocess {
                crop: Some(90),
                resize: None,
                ..p.clone()
            }
            .check(84, 84, 3)
            .is_err()
        );
        assert!(p.check(84, 84, 4).is_err(), "4 channels, 3 means");
    }
}
