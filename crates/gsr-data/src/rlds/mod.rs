//! RLDS episodes as TFDS stores them (Open X-Embodiment, DROID, any
//! `tfds.features.Dataset` of steps), read without TensorFlow.
//!
//! A TFDS dataset directory (`<name>/<version>/`) holds `*.tfrecord-NNNNN-of-MMMMM`
//! shards; each record is one episode, a `tf.train.Example` whose features are
//! the episode's nested dict flattened with `/`: `steps/observation/<key>`,
//! `steps/action` (or `steps/action/<part>`), `steps/is_first`, ...,
//! `episode_metadata/<field>`. A per-step tensor of shape `S` is stored as one
//! flat list of `T x prod(S)` values, booleans as integers, and images as one
//! PNG or JPEG string per step.
//!
//! gsr reads every shard of the directory (or the one file given) in name
//! order, or those of one split (`--filter-key train`, [`Rlds::split`]); the episode's steps are counted by `steps/is_first`. Observation
//! keys are the numeric `steps/observation/...` features (width = values /
//! steps) and the encoded-image ones (camera keys); text features (language
//! instructions) are left out. Actions are `steps/action`, or its parts
//! concatenated in name order. Success is `episode_metadata/success` where a
//! dataset records it. Opening decodes every record once to index the
//! episodes; reads decode the one episode asked for.

mod example;
pub mod tfrecord;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ndarray::{Array2, Array4};
use prost::Message;

use crate::dataset::{
    DType, DatasetSource, EpisodeInfo, Format, KeyInfo, SourceMeta, check_frame_indices, listed,
};
use crate::encoded::{decode_frames, looks_like_image};
use crate::error::DataError;
pub use example::{BytesList, Example, Feature, Features, FloatList, Int64List, Kind};
use tfrecord::RecordAt;

/// Prefix of the observation features.
const OBSERVATION: &str = "steps/observation/";
/// The action feature, or the prefix of its parts.
const ACTION: &str = "steps/action";
/// The feature that counts the steps (RLDS requires it).
const STEP_COUNTER: &str = "steps/is_first";
/// The success flag, where a dataset records one.
const SUCCESS: &str = "episode_metadata/success";

/// Whether `path` is an RLDS / TFDS dataset: a TFRecord file, or a directory
/// holding TFRecord shards.
pub fn is_rlds(path: &Path) -> bool {
    if path.is_file() {
        return is_shard_name(path);
    }
    shards(path).is_ok_and(|s| !s.is_empty())
}

fn is_shard_name(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.ends_with(".tfrecord") || n.contains(".tfrecord-"))
}

/// The TFRecord shards of a directory, in name order.
fn shards(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let entries = std::fs::read_dir(dir).map_err(|source| DataError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_shard_name(p))
        .collect();
    files.sort();
    Ok(files)
}

/// The split a TFDS shard belongs to: `<name>-<split>.tfrecord-NNNNN-of-MMMMM`
/// (or `<name>-<split>.tfrecord`) gives `<split>`.
fn split_of(path: &Path) -> Option<String> {
    let name = path.file_name()?.to_str()?;
    let stem = &name[..name.find(".tfrecord")?];
    stem.rsplit_once('-').map(|(_, split)| split.to_string())
}

/// One episode's place: its shard and record.
#[derive(Debug, Clone, Copy)]
struct EpisodeAt {
    file: usize,
    record: RecordAt,
}

/// An RLDS / TFDS dataset opened for reading.
pub struct Rlds {
    meta: SourceMeta,
    files: Vec<PathBuf>,
    at: Vec<EpisodeAt>,
    /// The action features, in concatenation order.
    action_parts: Vec<String>,
}

fn malformed(path: &Path, problem: String) -> DataError {
    DataError::Malformed {
        path: path.to_path_buf(),
        problem,
    }
}

/// The decoded features of one episode record.
fn decode(path: &Path, at: RecordAt, data: &[u8]) -> Result<HashMap<String, Feature>, DataError> {
    let example = Example::decode(data).map_err(|e| DataError::Corrupt {
        path: path.to_path_buf(),
        reason: format!(
            "record at byte {}: not a tf.train.Example ({e})",
            at.offset - 12
        ),
    })?;
    Ok(example.features.map(|f| f.feature).unwrap_or_default())
}

/// Steps of an episode: the length of its `steps/is_first`.
fn step_count(
    path: &Path,
    name: &str,
    features: &HashMap<String, Feature>,
) -> Result<usize, DataError> {
    features.get(STEP_COUNTER).map(Feature::len).ok_or_else(|| {
        let mut found: Vec<&str> = features.keys().map(String::as_str).collect();
        found.sort_unstable();
        DataError::MissingKey {
            path: path.to_path_buf(),
            key: format!("{STEP_COUNTER} (of {name}; RLDS episodes count their steps by it)"),
            found: found.join(", "),
        }
    })
}

/// The observation keys of one episode's features (`steps` steps).
fn observation_keys(
    path: &Path,
    name: &str,
    features: &HashMap<String, Feature>,
    steps: usize,
) -> Result<Vec<KeyInfo>, DataError> {
    let mut keys = Vec::new();
    let mut names: Vec<&String> = features
        .keys()
        .filter(|k| k.starts_with(OBSERVATION))
        .collect();
    names.sort();
    for full in names {
        let feature = &features[full];
        let key = full[OBSERVATION.len()..].to_string();
        match &feature.kind {
            Some(Kind::Bytes(b)) => {
                let Some(first) = b.value.first().filter(|f| looks_like_image(f)) else {
                    continue; // text, e.g. a language instruction
                };
                let frame = decode_frames(path, &key, name, &[0], &[first.as_slice()])?;
                let (_, h, w, c) = frame.dim();
                keys.push(KeyInfo {
                    name: key,
                    frame_shape: vec![h, w, c],
                    dtype: DType::Other("image".into()),
                });
            }
            Some(Kind::Float(_) | Kind::Int64(_)) => {
                let width = per_step(path, full, name, feature.len(), steps)?;
                let dtype = if matches!(feature.kind, Some(Kind::Float(_))) {
                    DType::Float
                } else {
                    DType::Int
                };
                keys.push(KeyInfo {
                    name: key,
                    frame_shape: if width == 1 { Vec::new() } else { vec![width] },
                    dtype,
                });
            }
            None => {}
        }
    }
    Ok(keys)
}

/// Values per step of a flat list of `len` values over `steps` steps.
fn per_step(
    path: &Path,
    key: &str,
    episode: &str,
    len: usize,
    steps: usize,
) -> Result<usize, DataError> {
    if steps == 0 || len == 0 || !len.is_multiple_of(steps) {
        return Err(DataError::BadArray {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem: format!(
                "of {episode} holds {len} values, not a whole number per step of its {steps} steps"
            ),
        });
    }
    Ok(len / steps)
}

impl Rlds {
    /// Opens a TFRecord file or a directory of TFDS shards and indexes its episodes.
    pub fn open(path: &Path) -> Result<Self, DataError> {
        let files = if path.is_file() {
            vec![path.to_path_buf()]
        } else {
            shards(path)?
        };
        if files.is_empty() {
            return Err(malformed(
                path,
                "no TFRecord files (*.tfrecord, *.tfrecord-NNNNN-of-MMMMM) in the directory".into(),
            ));
        }
        let mut at = Vec::new();
        let mut episodes = Vec::new();
        let mut keys: Option<Vec<KeyInfo>> = None;
        let mut action_parts: Vec<String> = Vec::new();
        for (f, file) in files.iter().enumerate() {
            tfrecord::for_each_record(file, |record, data| {
                let features = decode(file, record, data)?;
                let name = format!("episode {}", episodes.len());
                let steps = step_count(file, &name, &features)?;
                if steps == 0 {
                    return Err(malformed(file, format!("{name} has no steps")));
                }
                if keys.is_none() {
                    keys = Some(observation_keys(file, &name, &features, steps)?);
                    action_parts = features
                        .keys()
                        .filter(|k| *k == ACTION || k.starts_with(&format!("{ACTION}/")))
                        .cloned()
                        .collect();
                    action_parts.sort();
                }
                let success = features
                    .get(SUCCESS)
                    .map(|f| {
                        success_flag(f)
                            .map_err(|e| malformed(file, format!("{name}: {SUCCESS} {e}")))
                    })
                    .transpose()?;
                episodes.push(EpisodeInfo {
                    name,
                    frames: steps,
                    success,
                    operator: None,
                });
                at.push(EpisodeAt { file: f, record });
                Ok(())
            })?;
        }
        if episodes.is_empty() {
            return Err(malformed(
                path,
                "the TFRecord files hold no episodes".into(),
            ));
        }
        Ok(Self {
            meta: SourceMeta {
                path: path.to_path_buf(),
                format: Format::Rlds,
                episodes,
                keys: keys.unwrap_or_default(),
            },
            files,
            at,
            action_parts,
        })
    }

    /// The episodes of TFDS split `split` (`train`, `val`, ...: the shards
    /// named `<name>-<split>.tfrecord-*`), in order; `gsr`'s `--filter-key`.
    pub fn split(&self, split: &str) -> Result<Vec<usize>, DataError> {
        let chosen: Vec<usize> = (0..self.at.len())
            .filter(|&e| split_of(&self.files[self.at[e].file]).as_deref() == Some(split))
            .collect();
        if chosen.is_empty() {
            let mut splits: Vec<String> = self.files.iter().filter_map(|f| split_of(f)).collect();
            splits.sort();
            splits.dedup();
            return Err(DataError::Selection {
                path: self.meta.path.clone(),
                problem: format!(
                    "no shards of split '{split}' (splits here: {})",
                    listed(&splits, "none named")
                ),
            });
        }
        Ok(chosen)
    }

    /// The features of episode `episode`, read again from its shard.
    fn features(&self, episode: usize) -> Result<HashMap<String, Feature>, DataError> {
        let at = self.at[episode];
        let file = &self.files[at.file];
        decode(file, at.record, &tfrecord::read_record(file, at.record)?)
    }

    /// A numeric per-step feature of one episode as `steps x width`.
    fn numeric(
        &self,
        features: &HashMap<String, Feature>,
        full: &str,
        episode: usize,
    ) -> Result<Array2<f64>, DataError> {
        let info = &self.meta.episodes[episode];
        let file = &self.files[self.at[episode].file];
        let feature = features.get(full).ok_or_else(|| DataError::MissingKey {
            path: file.clone(),
            key: format!("{full} (of {})", info.name),
            found: {
                let mut k: Vec<&str> = features.keys().map(String::as_str).collect();
                k.sort_unstable();
                k.join(", ")
            },
        })?;
        let values = feature.numbers().ok_or_else(|| DataError::BadArray {
            path: file.clone(),
            key: full.to_string(),
            problem: format!("of {} holds bytes, not numbers", info.name),
        })?;
        let width = per_step(file, full, &info.name, values.len(), info.frames)?;
        Ok(Array2::from_shape_vec((info.frames, width), values).expect("checked length"))
    }
}

impl DatasetSource for Rlds {
    fn meta(&self) -> &SourceMeta {
        &self.meta
    }

    fn read_obs(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        let features = self.features(episode)?;
        let block = self.numeric(&features, &format!("{OBSERVATION}{key}"), episode)?;
        if let Some(declared) = self.meta.keys.iter().find(|k| k.name == key)
            && declared.width() != block.ncols()
        {
            return Err(DataError::BadArray {
                path: self.files[self.at[episode].file].clone(),
                key: format!("{OBSERVATION}{key}"),
                problem: format!(
                    "of {} has {} values per step, the first episode {}",
                    self.meta.episodes[episode].name,
                    block.ncols(),
                    declared.width()
                ),
            });
        }
        Ok(block)
    }

    fn read_actions(&self, episode: usize) -> Result<Array2<f64>, DataError> {
        if self.action_parts.is_empty() {
            return Err(DataError::MissingKey {
                path: self.meta.path.clone(),
                key: ACTION.into(),
                found: "no steps/action or steps/action/... feature in the first episode".into(),
            });
        }
        let features = self.features(episode)?;
        let blocks = self
            .action_parts
            .iter()
            .map(|part| self.numeric(&features, part, episode))
            .collect::<Result<Vec<_>, _>>()?;
        let views: Vec<_> = blocks.iter().map(|b| b.view()).collect();
        Ok(ndarray::concatenate(ndarray::Axis(1), &views).expect("same step count"))
    }

    fn read_images(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError> {
        let info = &self.meta.episodes[episode];
        let full = format!("{OBSERVATION}{key}");
        check_frame_indices(&self.meta.path, &full, info, frames)?;
        let features = self.features(episode)?;
        let file = &self.files[self.at[episode].file];
        let Some(Feature {
            kind: Some(Kind::Bytes(list)),
        }) = features.get(&full)
        else {
            return Err(DataError::BadArray {
                path: file.clone(),
                key: full,
                problem: format!("of {} holds no encoded images", info.name),
            });
        };
        if list.value.len() != info.frames {
            return Err(DataError::FrameCount {
                path: file.clone(),
                key: full,
                episode: info.name.clone(),
                expected: info.frames,
                got: list.value.len(),
            });
        }
        let encoded: Vec<&[u8]> = frames.iter().map(|&f| list.value[f].as_slice()).collect();
        decode_frames(file, key, &info.name, frames, &encoded)
    }
}

/// An episode's success feature: one value, 0 / 1 (or a boolean), or the
/// text `true` / `false`; anything else is an error (never read as success).
fn success_flag(feature: &Feature) -> Result<bool, String> {
    if feature.len() != 1 {
        return Err(format!("has {} values, not one flag", feature.len()));
    }
    let flag = match feature.numbers() {
        Some(n) => crate::dataset::success_number(n[0]),
        None => feature.bytes().and_then(|b| {
            std::str::from_utf8(&b[0])
                .ok()
                .and_then(crate::dataset::success_text)
        }),
    };
    flag.ok_or_else(|| "is not 0 / 1 or true / false".to_string())
}
