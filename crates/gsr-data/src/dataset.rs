//! The one dataset model every adapter produces: episodes of named per-frame
//! arrays, actions, optional success flags and metadata, read lazily key by key.

use std::path::Path;

use ndarray::{Array2, Array4, ArrayView4};

use crate::error::DataError;

/// Element type of a stored array, as far as gsr cares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DType {
    /// Floating point (any width).
    Float,
    /// Signed or unsigned integers wider than 8 bits.
    Int,
    /// 8-bit unsigned integers (camera images).
    U8,
    /// Booleans.
    Bool,
    /// Anything else, with the format's own name for it.
    Other(String),
}

/// One per-frame observation key.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyInfo {
    /// Name in the dataset (`robot0_eef_pos`, `observation.state`, ...).
    pub name: String,
    /// Shape of one frame's value (`[3]`, `[84, 84, 3]`, `[]` for scalars).
    pub frame_shape: Vec<usize>,
    /// Element type.
    pub dtype: DType,
}

impl KeyInfo {
    /// Whether the key holds camera images (uint8 `H x W x C` or `C x H x W`,
    /// or a video / image key of a LeRobot dataset).
    pub fn is_image(&self) -> bool {
        self.frame_shape.len() == 3
            || self.dtype == DType::U8 && self.frame_shape.len() >= 2
            || matches!(&self.dtype, DType::Other(t) if t == "video" || t == "image")
    }

    /// Values per frame (product of the frame shape; saturates, so a damaged
    /// declaration is refused by the size checks instead of wrapping round).
    pub fn width(&self) -> usize {
        self.frame_shape.iter().fold(1, |a, &d| a.saturating_mul(d))
    }
}

/// One episode (a robomimic demo, a LeRobot episode, a replay-buffer segment).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeInfo {
    /// Name in the dataset (`demo_12`, `episode 3`).
    pub name: String,
    /// Number of frames.
    pub frames: usize,
    /// Success flag where the dataset records one.
    pub success: Option<bool>,
    /// Free-form label, e.g. the operator of a generated demo.
    pub operator: Option<String>,
}

/// The dataset formats gsr reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// robomimic HDF5 (`data/demo_*/obs/<key>`, `mask/<filter_key>`).
    Robomimic,
    /// LeRobot v2.1 / v3.0 directory (`meta/info.json`, `data/chunk-*/*.parquet`).
    Lerobot,
    /// diffusion_policy zarr replay buffer (`data/<key>`, `meta/episode_ends`),
    /// a directory or a zip file of one (`.zarr.zip`).
    Zarr,
    /// `.npz` feature file (`features`, `episode_ends`, `success`).
    Npz,
    /// RLDS episodes in TFDS TFRecord shards (Open X-Embodiment, DROID).
    Rlds,
}

impl Format {
    /// Guesses the format from the path: `.hdf5`/`.h5` files, `.npz` files,
    /// `.zarr` directories (or any with `meta/episode_ends`), `.zip` files (a
    /// zipped replay buffer, as diffusion_policy's `.zarr.zip`), directories with
    /// `meta/info.json`, TFRecord files and directories of TFRecord shards (RLDS).
    pub fn detect(path: &Path) -> Result<Self, DataError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("hdf5" | "h5") => return Ok(Format::Robomimic),
            Some("npz") => return Ok(Format::Npz),
            Some("zarr" | "zip") => return Ok(Format::Zarr),
            _ => {}
        }
        if path.join("meta").join("info.json").is_file() {
            return Ok(Format::Lerobot);
        }
        if path.join("meta").join("episode_ends").exists() {
            return Ok(Format::Zarr);
        }
        if crate::rlds::is_rlds(path) {
            return Ok(Format::Rlds);
        }
        if !path.exists() {
            return Err(DataError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no such file or directory",
                ),
            });
        }
        Err(DataError::Unrecognised {
            path: path.to_path_buf(),
        })
    }
}

/// What an adapter learns when it opens a dataset, before reading any array.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceMeta {
    /// The file or directory read.
    pub path: std::path::PathBuf,
    /// Which format it is.
    pub format: Format,
    /// Episodes in dataset order (robomimic: by demo number).
    pub episodes: Vec<EpisodeInfo>,
    /// Per-frame observation keys, in dataset order.
    pub keys: Vec<KeyInfo>,
}

/// What every adapter provides: episode list, keys, and lazy reads.
///
/// Reads return `frames x width` f64 matrices for one key of one episode, so a
/// caller that selects low-dim keys never touches the image arrays.
pub trait DatasetSource: Send + Sync {
    /// The dataset's description.
    fn meta(&self) -> &SourceMeta;
    /// The file or directory read.
    fn path(&self) -> &Path {
        &self.meta().path
    }
    /// Which format it is.
    fn format(&self) -> Format {
        self.meta().format
    }
    /// Episodes in dataset order (robomimic: by demo number).
    fn episodes(&self) -> &[EpisodeInfo] {
        &self.meta().episodes
    }
    /// Per-frame observation keys, in dataset order.
    fn obs_keys(&self) -> &[KeyInfo] {
        &self.meta().keys
    }
    /// Reads one observation key of one episode as `frames x width` f64.
    fn read_obs(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError>;
    /// Reads the actions of one episode as `frames x action_dim` f64.
    fn read_actions(&self, episode: usize) -> Result<Array2<f64>, DataError>;
    /// Reads camera frames `frames` (indices within the episode) of image
    /// key `key` as `frames.len() x H x W x C` uint8 RGB, decoding only those.
    fn read_images(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError>;

    /// The episode's index and the global index of its first frame, as the
    /// sidecar's `episode_index` and `index` columns record them. The default
    /// numbers episodes and frames consecutively in dataset order.
    fn frame_origin(&self, episode: usize) -> (i64, i64) {
        let first: usize = self.episodes()[..episode].iter().map(|e| e.frames).sum();
        (episode as i64, first as i64)
    }

    /// The global index of each of the episode's frames, in frame order (the
    /// sidecar's `index`). The default counts on from [`DatasetSource::frame_origin`];
    /// formats that store each frame's own index return it.
    fn frame_indices(&self, episode: usize) -> Vec<i64> {
        let first = self.frame_origin(episode).1;
        (0..self.episodes()[episode].frames as i64)
            .map(|f| first + f)
            .collect()
    }
}

/// Sidecar row identities of the frames of some episodes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameIds {
    /// Global frame index in the whole dataset.
    pub index: Vec<i64>,
    /// The dataset's episode index of each frame.
    pub episode_index: Vec<i64>,
    /// Frame number within its episode.
    pub frame_index: Vec<i64>,
}

/// The first value of `values` seen before, as `(its position, the
/// position where it first appeared)`; `None` when all differ.
pub fn first_repeat(values: impl IntoIterator<Item = i64>) -> Option<(usize, usize)> {
    let mut seen = std::collections::HashMap::new();
    for (i, v) in values.into_iter().enumerate() {
        if let Some(&first) = seen.get(&v) {
            return Some((i, first));
        }
        seen.insert(v, i);
    }
    None
}

impl FrameIds {
    /// The identities of every frame of `episodes` of `source`, in order.
    pub fn of(source: &dyn DatasetSource, episodes: &[usize]) -> Self {
        let mut ids = Self::default();
        for &e in episodes {
            let ep = source.frame_origin(e).0;
            for (f, index) in source.frame_indices(e).into_iter().enumerate() {
                ids.index.push(index);
                ids.episode_index.push(ep);
                ids.frame_index.push(f as i64);
            }
        }
        ids
    }

    /// Consecutive identities for a plain episode layout (`.npz` input).
    pub fn consecutive(episode_ends: &[i64]) -> Self {
        Self::numbered(episode_ends, None)
    }

    /// Identities for an episode layout whose episodes carry the dataset's
    /// own indices (`.npz` written by `gsr embed`), or count from 0.
    pub fn numbered(episode_ends: &[i64], episode_index: Option<&[i64]>) -> Self {
        let mut ids = Self::default();
        let mut start = 0;
        for (e, &end) in episode_ends.iter().enumerate() {
            let number = episode_index.map_or(e as i64, |i| i[e]);
            for f in start..end {
                ids.index.push(f);
                ids.episode_index.push(number);
                ids.frame_index.push(f - start);
            }
            start = end;
        }
        ids
    }
}

/// `names` joined for an error message, or `none` when there are none.
pub(crate) fn listed(names: &[String], none: &str) -> String {
    if names.is_empty() {
        none.to_string()
    } else {
        names.join(", ")
    }
}

/// Checks that a read array has the episode's frame count, naming the key and episode.
pub(crate) fn check_frames(
    path: &Path,
    key: &str,
    episode: &EpisodeInfo,
    got: usize,
) -> Result<(), DataError> {
    if got == episode.frames {
        Ok(())
    } else {
        Err(DataError::FrameCount {
            path: path.to_path_buf(),
            key: key.to_string(),
            episode: episode.name.clone(),
            expected: episode.frames,
            got,
        })
    }
}

/// Refuses identity values (episode ends, episode and frame indices) that are
/// not whole, non-negative, exactly representable numbers, instead of
/// truncating them silently.
pub(crate) fn whole_numbers(path: &Path, key: &str, values: &[f64]) -> Result<(), DataError> {
    match values
        .iter()
        .position(|&v| !(v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 9.0e15))
    {
        Some(i) => Err(DataError::BadArray {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem: format!(
                "value {i} is {}, not a whole number of frames or an index",
                values[i]
            ),
        }),
        None => Ok(()),
    }
}

/// A success flag written as a number: 1 (success) or 0 (failure); any
/// other value (0.5, 2, NaN) is no flag.
pub(crate) fn success_number(x: f64) -> Option<bool> {
    (x == 0.0 || x == 1.0).then_some(x == 1.0)
}

/// A success flag written as text: `true` / `false` or `1` / `0` (any
/// case, surrounding spaces ignored); anything else is no flag.
pub(crate) fn success_text(text: &str) -> Option<bool> {
    match text.trim().to_ascii_lowercase().as_str() {
        "true" | "1" => Some(true),
        "false" | "0" => Some(false),
        _ => None,
    }
}

/// Success flags stored as integers (`.npz` files, Python lists): each must
/// be 0 or 1; the error names the first that is not.
pub fn zero_one_flags(values: &[i64]) -> Result<Vec<bool>, NotAFlag> {
    match values.iter().enumerate().find(|(_, v)| !matches!(v, 0 | 1)) {
        Some((episode, &value)) => Err(NotAFlag { episode, value }),
        None => Ok(values.iter().map(|&v| v == 1).collect()),
    }
}

/// An integer success flag that is neither 0 nor 1 ([`zero_one_flags`]);
/// the message is written to follow the name of what holds the flags.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("has value {value} at episode {episode} (expected 0 or 1)")]
pub struct NotAFlag {
    /// The episode whose flag it is.
    pub episode: usize,
    /// The value found.
    pub value: i64,
}

/// Checks image frames as read (`N x A x B x C`) and returns them as
/// `N x H x W x C`: channel-last frames stay, channel-first ones (`C` of 1,
/// 3 or 4 first, not last) are transposed; float frames must hold whole or
/// fractional values in 0..=255 (diffusion_policy stores float 0-255), and
/// frames whose values are fractions no larger than 1 are refused as a 0..1
/// scale.
pub(crate) fn image_frames(
    path: &Path,
    key: &str,
    values: ArrayView4<'_, f32>,
) -> Result<Array4<u8>, DataError> {
    let bad = |problem: String| DataError::BadArray {
        path: path.to_path_buf(),
        key: key.to_string(),
        problem,
    };
    let (_, a, _, c) = values.dim();
    let channel_first = matches!(a, 1 | 3 | 4) && !matches!(c, 1 | 3 | 4);
    let hwc = if channel_first {
        values.permuted_axes([0, 2, 3, 1])
    } else {
        values
    };
    if !matches!(hwc.dim().3, 1 | 3) {
        return Err(bad(format!(
            "frames of shape {:?} have {} channels (gsr reads RGB or grey frames, channel first or last)",
            &values.shape()[1..],
            hwc.dim().3
        )));
    }
    if let Some(v) = hwc
        .iter()
        .find(|v| !(v.is_finite() && (0.0..=255.0).contains(*v)))
    {
        return Err(bad(format!(
            "holds pixel value {v} (frames must be uint8, or floats in 0..=255)"
        )));
    }
    // Fractions with nothing above 1: floats on the 0..1 scale, which read
    // as 0..255 would be black frames.
    if hwc.iter().all(|&v| v <= 1.0) && hwc.iter().any(|v| v.fract() != 0.0) {
        return Err(bad(
            "holds float frames whose values all lie in 0..=1 (a 0..1 scale?); gsr reads \
             float frames on the 0..255 scale, as diffusion_policy stores them: multiply \
             them by 255"
                .into(),
        ));
    }
    Ok(hwc.mapv(|v| v.round() as u8))
}

/// The buffer for `count` frames of an image array of `shape` (`N x A x B x
/// C`), refused when the array is not 4-D or the frames would not fit in
/// memory.
pub(crate) fn image_buffer(
    path: &Path,
    key: &str,
    shape: &[usize],
    count: usize,
) -> Result<ndarray::Array4<f32>, DataError> {
    let &[_, a, b, c] = shape else {
        return Err(DataError::BadArray {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem: format!("has shape {shape:?}, not frames x H x W x C"),
        });
    };
    crate::memory::check_fits(path, key, &[count, a, b, c], 12)?;
    Ok(ndarray::Array4::zeros((count, a, b, c)))
}

/// Refuses frame indices outside an episode of `frames` frames.
pub(crate) fn check_frame_indices(
    path: &Path,
    key: &str,
    episode: &EpisodeInfo,
    wanted: &[usize],
) -> Result<(), DataError> {
    match wanted.iter().find(|&&f| f >= episode.frames) {
        Some(f) => Err(DataError::BadArray {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem: format!(
                "has no frame {f} in {} ({} frames)",
                episode.name, episode.frames
            ),
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(values: &[f32]) -> ndarray::Array4<f32> {
        ndarray::Array4::from_shape_vec((1, 1, values.len(), 1), values.to_vec()).unwrap()
    }

    #[test]
    fn float_frames_on_a_0_to_1_scale_are_refused_and_0_to_255_ones_read() {
        let path = Path::new("buffer.zarr");
        let err = image_frames(path, "img", frames(&[0.0, 0.25, 1.0]).view())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("buffer.zarr") && err.contains("'img'") && err.contains("by 255"),
            "{err}"
        );
        let read = image_frames(path, "img", frames(&[0.0, 0.25, 254.6]).view()).unwrap();
        assert_eq!(read.iter().copied().collect::<Vec<u8>>(), vec![0, 0, 255]);
        // Whole values up to 1 are uint8 frames (nearly black), not a scale.
        let dark = image_frames(path, "img", frames(&[0.0, 1.0, 1.0]).view()).unwrap();
        assert_eq!(dark.iter().copied().collect::<Vec<u8>>(), vec![0, 1, 1]);
    }
}
