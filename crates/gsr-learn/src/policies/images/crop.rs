//! Crops of camera frames, as Diffusion Policy and robomimic train image
//! policies: a random window of each frame in training (the augmentation
//! that keeps a small dataset from being memorised pixel by pixel), the
//! centred window when acting. The pixels of the window are scaled to
//! [0, 1], then shifted by the stored mean and divided by the stored
//! standard deviation, into the channel-first layout the encoders take.

use gsr_env::ImageKey;
use rand::Rng;

/// Where a crop window starts: `(top, left)`.
pub type Offset = (usize, usize);

/// The centred window of `crop` in a frame of `key`'s size.
pub fn centre(key: &ImageKey, crop: [usize; 2]) -> Offset {
    ((key.height - crop[0]) / 2, (key.width - crop[1]) / 2)
}

/// A window of `crop` drawn uniformly from every position within a frame of
/// `key`'s size.
pub fn random(key: &ImageKey, crop: [usize; 2], rng: &mut impl Rng) -> Offset {
    (
        rng.random_range(0..=key.height - crop[0]),
        rng.random_range(0..=key.width - crop[1]),
    )
}

/// Writes the window of `crop` at `offset` of one HWC uint8 frame of `key`'s
/// size into `out` (`channels x crop[0] x crop[1]`, channel-first), each
/// value `(pixel / 255 - mean) / std`.
pub fn write_window(
    frame: &[u8],
    key: &ImageKey,
    crop: [usize; 2],
    (top, left): Offset,
    (mean, std): (f32, f32),
    out: &mut [f32],
) {
    let (c, w) = (key.channels, key.width);
    let [ch, cw] = crop;
    debug_assert_eq!(out.len(), c * ch * cw);
    for y in 0..ch {
        let row = &frame[((top + y) * w + left) * c..((top + y) * w + left + cw) * c];
        for x in 0..cw {
            for k in 0..c {
                out[(k * ch + y) * cw + x] = (row[x * c + k] as f32 / 255.0 - mean) / std;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn key(h: usize, w: usize) -> ImageKey {
        ImageKey {
            name: "cam".into(),
            height: h,
            width: w,
            channels: 2,
        }
    }

    #[test]
    fn windows_are_channel_first_and_scaled() {
        let k = key(3, 4);
        // Pixel (y, x) channel c holds 10 y + x + 100 c.
        let frame: Vec<u8> = (0..3)
            .flat_map(|y| {
                (0..4).flat_map(move |x| (0..2).map(move |c| (10 * y + x + 100 * c) as u8))
            })
            .collect();
        let mut out = vec![0.0; 2 * 2 * 2];
        write_window(&frame, &k, [2, 2], (1, 2), (0.0, 1.0 / 255.0), &mut out);
        let want = [12.0, 13.0, 22.0, 23.0, 112.0, 113.0, 122.0, 123.0];
        assert!(
            out.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4),
            "{out:?}"
        );
        write_window(&frame, &k, [2, 2], (0, 0), (0.5, 0.5), &mut out);
        assert!((out[0] - (-1.0)).abs() < 1e-6);
        assert!((out[4] - (100.0 / 255.0 - 0.5) / 0.5).abs() < 1e-6);
    }

    #[test]
    fn random_windows_cover_the_frame_and_the_centre_is_fixed() {
        let k = key(84, 84);
        assert_eq!(centre(&k, [76, 76]), (4, 4));
        assert_eq!(centre(&key(9, 6), [4, 3]), (2, 1));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let offsets: Vec<Offset> = (0..2000).map(|_| random(&k, [76, 76], &mut rng)).collect();
        assert!(offsets.iter().all(|&(t, l)| t <= 8 && l <= 8));
        for edge in [0, 8] {
            assert!(offsets.iter().any(|&(t, _)| t == edge));
            assert!(offsets.iter().any(|&(_, l)| l == edge));
        }
        assert_eq!(random(&k, [84, 84], &mut rng), (0, 0));
    }
}
