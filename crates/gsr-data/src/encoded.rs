//! Camera frames stored as encoded images (PNG or JPEG bytes), as LeRobot's
//! `image` features and RLDS / TFDS `Image` features keep them.

use std::path::Path;

use ndarray::Array4;

use crate::error::DataError;

/// Decodes the encoded frames `encoded` (frame `frames[i]` of `episode`, key
/// `key`) into `N x H x W x 3` uint8 RGB, refusing bytes that are no PNG or
/// JPEG image and frames of different sizes.
pub(crate) fn decode_frames(
    path: &Path,
    key: &str,
    episode: &str,
    frames: &[usize],
    encoded: &[&[u8]],
) -> Result<Array4<u8>, DataError> {
    let malformed = |problem: String| DataError::Malformed {
        path: path.to_path_buf(),
        problem,
    };
    let images = encoded
        .iter()
        .zip(frames)
        .map(|(bytes, f)| {
            image::load_from_memory(bytes)
                .map(|i| i.to_rgb8())
                .map_err(|e| {
                    malformed(format!(
                        "'{key}' of {episode}, frame {f}: not a PNG or JPEG image ({e})"
                    ))
                })
        })
        .collect::<Result<Vec<image::RgbImage>, _>>()?;
    let (w, h) = images.first().map_or((0, 0), |i| i.dimensions());
    if let Some((i, img)) = images
        .iter()
        .enumerate()
        .find(|(_, i)| i.dimensions() != (w, h))
    {
        return Err(malformed(format!(
            "'{key}' of {episode}: frame {} is {:?}, frame {} is {w} x {h}",
            frames[i],
            img.dimensions(),
            frames[0]
        )));
    }
    let mut out = Array4::<u8>::zeros((images.len(), h as usize, w as usize, 3));
    for (i, img) in images.iter().enumerate() {
        for (x, y, p) in img.enumerate_pixels() {
            for c in 0..3 {
                out[(i, y as usize, x as usize, c)] = p.0[c];
            }
        }
    }
    Ok(out)
}

/// Whether `bytes` start like a PNG or JPEG file.
pub(crate) fn looks_like_image(bytes: &[u8]) -> bool {
    bytes.starts_with(b"\x89PNG\r\n\x1a\n") || bytes.starts_with(&[0xff, 0xd8, 0xff])
}
