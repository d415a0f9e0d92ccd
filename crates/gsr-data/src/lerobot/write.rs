//! Writes demos as a LeRobot v3.0 dataset directory, the layout
//! `LeRobotDataset` loads: `meta/info.json`, `meta/stats.json`,
//! `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet` and
//! `data/chunk-000/file-000.parquet` with every frame.
//!
//! Cameras become features `observation.images.<camera>` (the robomimic
//! key without its `_image` suffix), with LeRobot's per-channel statistics
//! (shape `3 x 1 x 1`, on `[0, 1]`, of the frames as recorded), stored one
//! of two ways:
//! * `image` features: each frame a PNG in the data file, as the struct
//!   `{bytes, path}` Hugging Face `datasets` stores images in; lossless.
//! * `video` features, as LeRobot's own recorder writes them: each camera's
//!   frames, every episode one after the other, in one mp4 file
//!   `videos/<feature>/chunk-000/file-000.mp4` ([`crate::video::encode`],
//!   LeRobot's codec settings; lossy), the episodes
//!   metadata giving each episode's `from_timestamp` / `to_timestamp` in it.
//!
//! The robot's own observation keys are concatenated into
//! `observation.state` and the rest (what a camera would show: objects,
//! targets) into `observation.environment_state`, the two vectors LeRobot's
//! policies take (Diffusion and ACT need the second, or a camera); their
//! `names` say which key each column came from. `next.reward`, `next.done`
//! and `next.success` are per frame, `next.success` true on the last frame
//! of a successful demo (how LeRobot's simulated datasets mark success, and
//! what [`super::Lerobot`] reads back as the episode's flag). LeRobot has no
//! filter keys: the subsets go to `meta/gsr_subsets.json` (subset name to
//! `episode_index` list, for `LeRobotDataset(..., episodes=...)`), and each
//! demo's operator to `meta/gsr_episodes.json`.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{FixedSizeListBuilder, Float32Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, BooleanArray, Float32Array, Float64Array, Int64Array, StringArray,
    StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use rayon::prelude::*;
use serde_json::{Value, json};

use super::video_files::{V30_VIDEO_PATH, v30_video_file};
use crate::error::DataError;
use crate::robomimic::DemoRecord;
use crate::video::encode::{PIXEL_FORMAT_NAME, VideoCodec, write_mp4};
use crate::weights::write_table_parquet;

/// What a LeRobot dataset says about itself beyond the demos.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotInfo {
    /// Frames per second (`timestamp = frame_index / fps`).
    pub fps: u32,
    /// The one task of every episode, in words (`meta/tasks.parquet`).
    pub task: String,
    /// `robot_type` of `info.json`.
    pub robot_type: Option<String>,
    /// The observation keys that are the robot's own state
    /// (`observation.state`); the others go to
    /// `observation.environment_state`. Empty: every key is state.
    pub proprio_keys: Vec<String>,
    /// The cameras as mp4 `video` features in this codec; `None`: as PNG
    /// `image` features.
    pub video: Option<VideoCodec>,
}

/// Writes `demos` as a LeRobot v3.0 dataset at `dir` (created atomically;
/// an existing `dir` is refused), their cameras as `info.video` says.
pub fn write_lerobot(
    dir: &Path,
    demos: &[DemoRecord],
    subsets: &[(String, Vec<usize>)],
    info: &LeRobotInfo,
) -> Result<(), DataError> {
    let fail = |reason: String| DataError::Write {
        path: dir.to_path_buf(),
        reason,
    };
    let Some(first) = demos.first() else {
        return Err(fail("no demos to write".into()));
    };
    let layout = |d: &DemoRecord| -> Vec<(String, Vec<usize>)> {
        d.obs
            .iter()
            .map(|(k, v)| (k.clone(), vec![v.ncols()]))
            .chain(
                d.images
                    .iter()
                    .map(|(k, v)| (k.clone(), v.shape()[1..].to_vec())),
            )
            .collect()
    };
    if let Some(i) = demos
        .iter()
        .position(|d| layout(d) != layout(first) || d.actions.ncols() != first.actions.ncols())
    {
        return Err(fail(format!(
            "demo {i} has other observation keys, camera sizes or action width than demo 0"
        )));
    }
    let frames = Frames::of(demos, info);
    let cameras = first
        .images
        .iter()
        .enumerate()
        .map(|(c, (key, _))| Camera::of(c, key, demos, info.video))
        .collect::<Result<Vec<_>, String>>()
        .map_err(fail)?;
    gsr_atomic::create_dir_atomically(dir, |tmp| {
        let text = |e: DataError| e.to_string();
        for sub in ["data/chunk-000", "meta/episodes/chunk-000"] {
            std::fs::create_dir_all(tmp.join(sub)).map_err(|e| format!("{sub}: {e}"))?;
        }
        frames
            .write_data(&tmp.join("data/chunk-000/file-000.parquet"), &cameras)
            .map_err(text)?;
        for camera in &cameras {
            camera.write_video(tmp, demos, info.fps)?;
        }
        write_episodes(
            &tmp.join("meta/episodes/chunk-000/file-000.parquet"),
            demos,
            info,
            &cameras,
        )
        .map_err(text)?;
        write_tasks(&tmp.join("meta/tasks.parquet"), &info.task).map_err(text)?;
        let json_file = |name: &str, value: &Value| {
            let bytes = serde_json::to_vec_pretty(value).map_err(|e| e.to_string())?;
            std::fs::write(tmp.join("meta").join(name), bytes)
                .map_err(|e| format!("meta/{name}: {e}"))
        };
        json_file("info.json", &frames.info_json(info, demos.len(), &cameras))?;
        json_file("stats.json", &frames.stats(&cameras))?;
        let subsets: serde_json::Map<String, Value> = subsets
            .iter()
            .map(|(name, members)| (name.clone(), json!(members)))
            .collect();
        json_file("gsr_subsets.json", &Value::Object(subsets))?;
        let episodes: Vec<Value> = demos
            .iter()
            .enumerate()
            .map(|(i, d)| {
                json!({"episode_index": i, "operator": d.operator, "seed": d.seed, "success": d.success})
            })
            .collect();
        json_file("gsr_episodes.json", &json!(episodes))
    })
    .map_err(DataError::from)
}

/// A camera as a feature: its name, the frame shape `H x W x C`, a
/// histogram of each channel's values for the statistics, and its frames
/// as PNG bytes (in frame order) or, for a video, the codec.
struct Camera {
    /// Its index in each demo's `images`.
    slot: usize,
    name: String,
    shape: [usize; 3],
    frames: usize,
    storage: Storage,
    histogram: Vec<[u64; 256]>,
}

/// How a camera's frames are kept.
enum Storage {
    Png(Vec<Vec<u8>>),
    Video(VideoCodec),
}

impl Camera {
    /// The camera `key` (number `slot` of each demo's `images`, each
    /// `frames x H x W x C`), stored as `video` says.
    fn of(
        slot: usize,
        key: &str,
        demos: &[DemoRecord],
        video: Option<VideoCodec>,
    ) -> Result<Self, String> {
        let frames: Vec<ndarray::ArrayView3<u8>> = demos
            .iter()
            .flat_map(|d| d.images[slot].1.outer_iter())
            .collect();
        let shape = demos[0].images[slot].1.shape();
        let (h, w, c) = (shape[1], shape[2], shape[3]);
        let storage = match video {
            Some(codec) => Storage::Video(codec),
            None => Storage::Png(png_frames(key, &frames, [h, w, c])?),
        };
        let mut histogram = vec![[0u64; 256]; c];
        for frame in &frames {
            for (i, &v) in frame.iter().enumerate() {
                histogram[i % c][v as usize] += 1;
            }
        }
        Ok(Self {
            slot,
            name: format!(
                "observation.images.{}",
                key.strip_suffix("_image").unwrap_or(key)
            ),
            shape: [h, w, c],
            frames: frames.len(),
            storage,
            histogram,
        })
    }

    /// The data file's column, for an `image` feature: `{bytes, path}` per
    /// frame, no path.
    fn column(&self) -> Option<ArrayRef> {
        let Storage::Png(png) = &self.storage else {
            return None;
        };
        let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(png.iter()));
        let path: ArrayRef = Arc::new(StringArray::new_null(png.len()));
        Some(Arc::new(StructArray::from(vec![
            (Arc::new(Field::new("bytes", DataType::Binary, true)), bytes),
            (Arc::new(Field::new("path", DataType::Utf8, true)), path),
        ])))
    }

    /// The codec, for a `video` feature.
    fn video(&self) -> Option<VideoCodec> {
        match self.storage {
            Storage::Video(codec) => Some(codec),
            Storage::Png(_) => None,
        }
    }

    /// Writes a `video` feature's mp4 file under the dataset root `root`.
    fn write_video(&self, root: &Path, demos: &[DemoRecord], fps: u32) -> Result<(), String> {
        let Some(codec) = self.video() else {
            return Ok(());
        };
        let file = root.join(v30_video_file(&self.name, 0, 0));
        let dir = file.parent().expect("a file in a directory");
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let frames = demos
            .iter()
            .flat_map(|d| d.images[self.slot].1.outer_iter());
        write_mp4(&file, codec, fps, frames)
            .map(|_| ())
            .map_err(|e| format!("camera {}: {e}", self.name))
    }

    /// `info.json`'s entry.
    fn feature(&self, fps: u32) -> Value {
        let [h, w, c] = self.shape;
        let names = ["height", "width", "channels"];
        match self.video() {
            None => json!({"dtype": "image", "shape": self.shape, "names": names}),
            Some(codec) => json!({
                "dtype": "video",
                "shape": self.shape,
                "names": names,
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": codec.name(),
                    "video.pix_fmt": PIXEL_FORMAT_NAME,
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": c,
                    "has_audio": false,
                },
            }),
        }
    }

    /// LeRobot's image statistics: per channel, on `[0, 1]`, each of shape
    /// `C x 1 x 1`; the quantiles (q01 ... q99) by linear interpolation
    /// between order statistics, read off the histogram; `count` the frames.
    fn stats(&self) -> Value {
        let per_channel = |f: &dyn Fn(&[u64; 256]) -> f64| -> Value {
            json!(
                self.histogram
                    .iter()
                    .map(|h| vec![vec![f(h)]])
                    .collect::<Vec<_>>()
            )
        };
        let values = |h: &[u64; 256]| h.iter().sum::<u64>();
        let mean = |h: &[u64; 256]| {
            h.iter()
                .enumerate()
                .map(|(v, &n)| v as f64 * n as f64)
                .sum::<f64>()
                / values(h) as f64
        };
        let mut out = serde_json::Map::new();
        out.insert(
            "min".into(),
            per_channel(&|h| h.iter().position(|&n| n > 0).unwrap_or(0) as f64 / 255.0),
        );
        out.insert(
            "max".into(),
            per_channel(&|h| h.iter().rposition(|&n| n > 0).unwrap_or(0) as f64 / 255.0),
        );
        out.insert("mean".into(), per_channel(&|h| mean(h) / 255.0));
        out.insert(
            "std".into(),
            per_channel(&|h| {
                let m = mean(h);
                let var = h
                    .iter()
                    .enumerate()
                    .map(|(v, &n)| (v as f64 - m).powi(2) * n as f64)
                    .sum::<f64>()
                    / values(h) as f64;
                var.sqrt() / 255.0
            }),
        );
        for q in QUANTILES {
            out.insert(
                quantile_key(q),
                per_channel(&|h| histogram_quantile(h, q) / 255.0),
            );
        }
        out.insert("count".into(), json!([self.frames]));
        Value::Object(out)
    }
}

/// Each of `frames` (`H x W x C`, `shape`) as PNG bytes, in parallel.
fn png_frames(
    key: &str,
    frames: &[ndarray::ArrayView3<u8>],
    [h, w, c]: [usize; 3],
) -> Result<Vec<Vec<u8>>, String> {
    let color = match c {
        1 => image::ExtendedColorType::L8,
        3 => image::ExtendedColorType::Rgb8,
        4 => image::ExtendedColorType::Rgba8,
        other => {
            return Err(format!(
                "camera {key} has {other} channels (1, 3 or 4 can be PNG)"
            ));
        }
    };
    frames
        .par_iter()
        .map(|frame| {
            let pixels = frame.as_standard_layout();
            let mut bytes = Vec::new();
            image::ImageEncoder::write_image(
                image::codecs::png::PngEncoder::new(&mut bytes),
                pixels.as_slice().expect("standard layout"),
                w as u32,
                h as u32,
                color,
            )
            .map(|()| bytes)
            .map_err(|e| format!("camera {key}: {e}"))
        })
        .collect()
}

/// The quantiles LeRobot's statistics hold (`q01` ... `q99`).
const QUANTILES: [f64; 5] = [0.01, 0.10, 0.50, 0.90, 0.99];

/// The quantile `q` of `n` sorted values, `value(i)` the `i`-th: linear
/// interpolation between the order statistics at `q (n - 1)`, as NumPy's
/// default.
fn quantile_of(n: usize, q: f64, value: impl Fn(usize) -> f64) -> f64 {
    let at = q * n.saturating_sub(1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    let (a, b) = (value(lo), value(hi));
    a + (b - a) * (at - lo as f64)
}

/// The statistics key of quantile `q`: `q01` for 0.01.
fn quantile_key(q: f64) -> String {
    format!("q{:02}", (q * 100.0).round() as u32)
}

/// The quantile `q` of the byte values counted in `histogram`.
fn histogram_quantile(histogram: &[u64; 256], q: f64) -> f64 {
    let n: u64 = histogram.iter().sum();
    quantile_of(n as usize, q, |rank| {
        let mut seen = 0;
        for (v, &count) in histogram.iter().enumerate() {
            seen += count;
            if seen > rank as u64 {
                return v as f64;
            }
        }
        255.0
    })
}

/// A float32 vector feature: its name, column names and one row per frame.
struct Vectors {
    name: &'static str,
    names: Vec<String>,
    rows: Vec<Vec<f32>>,
}

impl Vectors {
    fn column(&self) -> ArrayRef {
        let mut b = FixedSizeListBuilder::new(Float32Builder::new(), self.names.len() as i32)
            .with_field(Arc::new(Field::new("element", DataType::Float32, true)));
        for row in &self.rows {
            b.values().append_slice(row);
            b.append(true);
        }
        Arc::new(b.finish())
    }

    fn rows_f64(&self) -> Vec<Vec<f64>> {
        self.rows
            .iter()
            .map(|r| r.iter().map(|&x| f64::from(x)).collect())
            .collect()
    }
}

/// Every frame of the demos: the vector features, then the per-frame
/// scalars.
struct Frames {
    vectors: Vec<Vectors>,
    reward: Vec<f32>,
    done: Vec<bool>,
    success: Vec<bool>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
}

impl Frames {
    fn of(demos: &[DemoRecord], info: &LeRobotInfo) -> Self {
        let first = &demos[0];
        let is_state =
            |key: &str| info.proprio_keys.is_empty() || info.proprio_keys.iter().any(|p| p == key);
        let (state, environment): (Vec<usize>, Vec<usize>) =
            (0..first.obs.len()).partition(|&i| is_state(&first.obs[i].0));
        let of_keys = |name: &'static str, keys: &[usize]| Vectors {
            name,
            names: keys
                .iter()
                .flat_map(|&i| {
                    let (key, values) = &first.obs[i];
                    (0..values.ncols()).map(move |j| format!("{key}_{j}"))
                })
                .collect(),
            rows: demos
                .iter()
                .flat_map(|d| {
                    (0..d.actions.nrows()).map(move |t| {
                        keys.iter()
                            .flat_map(|&i| d.obs[i].1.row(t).to_vec())
                            .collect()
                    })
                })
                .collect(),
        };
        let mut vectors = vec![of_keys("observation.state", &state)];
        if !environment.is_empty() {
            vectors.push(of_keys("observation.environment_state", &environment));
        }
        let action_dim = first.actions.ncols();
        vectors.push(Vectors {
            name: "action",
            names: (0..action_dim).map(|j| format!("action_{j}")).collect(),
            rows: demos
                .iter()
                .flat_map(|d| d.actions.rows().into_iter().map(|r| r.to_vec()))
                .collect(),
        });
        let mut f = Frames {
            vectors,
            reward: Vec::new(),
            done: Vec::new(),
            success: Vec::new(),
            timestamp: Vec::new(),
            frame_index: Vec::new(),
            episode_index: Vec::new(),
        };
        for (e, demo) in demos.iter().enumerate() {
            let n = demo.actions.nrows();
            for t in 0..n {
                f.reward.push(demo.rewards.get(t).copied().unwrap_or(0.0));
                f.done.push(t + 1 == n);
                f.success.push(demo.success && t + 1 == n);
                f.timestamp.push(t as f32 / info.fps as f32);
                f.frame_index.push(t as i64);
                f.episode_index.push(e as i64);
            }
        }
        f
    }

    fn len(&self) -> usize {
        self.frame_index.len()
    }

    fn index(&self) -> Vec<i64> {
        (0..self.len() as i64).collect()
    }

    /// The scalar columns with their LeRobot dtype, after the vectors.
    fn scalars(&self) -> Vec<(&'static str, &'static str, ArrayRef)> {
        let f32s = |v: &[f32]| -> ArrayRef { Arc::new(Float32Array::from(v.to_vec())) };
        let bools = |v: &[bool]| -> ArrayRef { Arc::new(BooleanArray::from(v.to_vec())) };
        let ints = |v: Vec<i64>| -> ArrayRef { Arc::new(Int64Array::from(v)) };
        vec![
            ("next.reward", "float32", f32s(&self.reward)),
            ("next.done", "bool", bools(&self.done)),
            ("next.success", "bool", bools(&self.success)),
            ("timestamp", "float32", f32s(&self.timestamp)),
            ("frame_index", "int64", ints(self.frame_index.clone())),
            ("episode_index", "int64", ints(self.episode_index.clone())),
            ("index", "int64", ints(self.index())),
            ("task_index", "int64", ints(vec![0; self.len()])),
        ]
    }

    fn write_data(&self, path: &Path, cameras: &[Camera]) -> Result<(), DataError> {
        let columns: Vec<(&str, ArrayRef)> = self
            .vectors
            .iter()
            .map(|v| (v.name, v.column()))
            .chain(
                cameras
                    .iter()
                    .filter_map(|c| Some((c.name.as_str(), c.column()?))),
            )
            .chain(self.scalars().into_iter().map(|(name, _, col)| (name, col)))
            .collect();
        write_table(path, columns, HashMap::new())
    }

    /// `meta/info.json`.
    fn info_json(&self, info: &LeRobotInfo, episodes: usize, cameras: &[Camera]) -> Value {
        let mut features = serde_json::Map::new();
        for v in &self.vectors {
            features.insert(
                v.name.into(),
                json!({"dtype": "float32", "shape": [v.names.len()], "names": v.names}),
            );
        }
        for c in cameras {
            features.insert(c.name.clone(), c.feature(info.fps));
        }
        for (name, dtype, _) in self.scalars() {
            features.insert(
                name.into(),
                json!({"dtype": dtype, "shape": [1], "names": null}),
            );
        }
        json!({
            "codebase_version": "v3.0",
            "robot_type": info.robot_type,
            "total_episodes": episodes,
            "total_frames": self.len(),
            "total_tasks": 1,
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": info.fps,
            "splits": {"train": format!("0:{episodes}")},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": cameras.iter().any(|c| c.video().is_some()).then_some(V30_VIDEO_PATH),
            "features": features,
        })
    }

    /// `meta/stats.json`: per feature and column, LeRobot's statistics.
    fn stats(&self, cameras: &[Camera]) -> Value {
        let mut out = serde_json::Map::new();
        for v in &self.vectors {
            out.insert(v.name.into(), column_stats(&v.rows_f64()));
        }
        for c in cameras {
            out.insert(c.name.clone(), c.stats());
        }
        for (name, _, col) in self.scalars() {
            let rows: Vec<Vec<f64>> = (0..col.len())
                .map(|i| vec![scalar_at(col.as_ref(), i)])
                .collect();
            out.insert(name.into(), column_stats(&rows));
        }
        Value::Object(out)
    }
}

/// Row `i` of a scalar column of [`Frames::scalars`] as f64.
fn scalar_at(col: &dyn arrow_array::Array, i: usize) -> f64 {
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float32Type, Int64Type};
    match col.data_type() {
        DataType::Float32 => f64::from(col.as_primitive::<Float32Type>().value(i)),
        DataType::Int64 => col.as_primitive::<Int64Type>().value(i) as f64,
        DataType::Boolean => f64::from(u8::from(col.as_boolean().value(i))),
        other => unreachable!("no scalar column is {other}"),
    }
}

/// Writes `columns` (name, array) as one parquet table, with `metadata` on
/// its Arrow schema.
fn write_table(
    path: &Path,
    columns: Vec<(&str, ArrayRef)>,
    metadata: HashMap<String, String>,
) -> Result<(), DataError> {
    let schema = Arc::new(Schema::new_with_metadata(
        columns
            .iter()
            .map(|(name, col)| Field::new(*name, col.data_type().clone(), false))
            .collect::<Vec<_>>(),
        metadata,
    ));
    write_table_parquet(
        path,
        schema,
        columns.into_iter().map(|c| c.1).collect(),
        Vec::new(),
    )
}

/// min, max, mean, std (population), count and the 1/10/50/90/99%
/// quantiles (linear interpolation) of every column of `rows`.
fn column_stats(rows: &[Vec<f64>]) -> Value {
    let width = rows.first().map_or(0, Vec::len);
    let n = rows.len();
    let columns: Vec<Vec<f64>> = (0..width)
        .map(|j| {
            let mut c: Vec<f64> = rows.iter().map(|r| r[j]).collect();
            c.sort_by(f64::total_cmp);
            c
        })
        .collect();
    let per = |f: &dyn Fn(&[f64]) -> f64| -> Vec<f64> { columns.iter().map(|c| f(c)).collect() };
    let mean = |c: &[f64]| c.iter().sum::<f64>() / c.len() as f64;
    let mut out = json!({
        "min": per(&|c| c[0]),
        "max": per(&|c| c[c.len() - 1]),
        "mean": per(&mean),
        "std": per(&|c| {
            let m = mean(c);
            (c.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / c.len() as f64).sqrt()
        }),
        "count": [n],
    });
    for q in QUANTILES {
        out[quantile_key(q)] = json!(per(&|c| quantile_of(c.len(), q, |i| c[i])));
    }
    out
}

/// `meta/episodes/chunk-000/file-000.parquet`: where each episode's rows
/// lie, and for each video feature where its frames lie in the mp4 file
/// (episode after episode, frame `k` of the file at `k / fps`).
fn write_episodes(
    path: &Path,
    demos: &[DemoRecord],
    info: &LeRobotInfo,
    cameras: &[Camera],
) -> Result<(), DataError> {
    let lengths: Vec<i64> = demos.iter().map(|d| d.actions.nrows() as i64).collect();
    let ends: Vec<i64> = lengths
        .iter()
        .scan(0, |sum, &n| {
            *sum += n;
            Some(*sum)
        })
        .collect();
    let starts: Vec<i64> = ends.iter().zip(&lengths).map(|(e, n)| e - n).collect();
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for _ in demos {
        tasks.values().append_value(&info.task);
        tasks.append(true);
    }
    let zeros = || -> ArrayRef { Arc::new(Int64Array::from(vec![0i64; demos.len()])) };
    let seconds = |frames: &[i64]| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(
            frames.iter().map(|&f| f as f64 / f64::from(info.fps)),
        ))
    };
    let mut columns: Vec<(String, ArrayRef)> = vec![
        (
            "episode_index".into(),
            Arc::new(Int64Array::from(
                (0..demos.len() as i64).collect::<Vec<_>>(),
            )),
        ),
        ("tasks".into(), Arc::new(tasks.finish())),
        ("length".into(), Arc::new(Int64Array::from(lengths))),
        ("data/chunk_index".into(), zeros()),
        ("data/file_index".into(), zeros()),
        (
            "dataset_from_index".into(),
            Arc::new(Int64Array::from(starts.clone())),
        ),
        (
            "dataset_to_index".into(),
            Arc::new(Int64Array::from(ends.clone())),
        ),
        ("meta/episodes/chunk_index".into(), zeros()),
        ("meta/episodes/file_index".into(), zeros()),
    ];
    for camera in cameras.iter().filter(|c| c.video().is_some()) {
        let key = |field: &str| format!("videos/{}/{field}", camera.name);
        columns.push((key("chunk_index"), zeros()));
        columns.push((key("file_index"), zeros()));
        columns.push((key("from_timestamp"), seconds(&starts)));
        columns.push((key("to_timestamp"), seconds(&ends)));
    }
    write_table(
        path,
        columns
            .iter()
            .map(|(n, c)| (n.as_str(), c.clone()))
            .collect(),
        HashMap::new(),
    )
}

/// `meta/tasks.parquet`: the task strings as the pandas index of a frame
/// with `task_index`, as `pandas.read_parquet` gives LeRobot back.
fn write_tasks(path: &Path, task: &str) -> Result<(), DataError> {
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "gsr", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.0.0"
    });
    // On the Arrow schema, where pyarrow looks for it.
    write_table(
        path,
        vec![
            ("task_index", Arc::new(Int64Array::from(vec![0i64]))),
            ("__index_level_0__", Arc::new(StringArray::from(vec![task]))),
        ],
        HashMap::from([("pandas".to_string(), pandas.to_string())]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_stats_by_hand() {
        // Two columns over five rows: 0..4 and 10, 10, 10, 10, 20.
        let rows: Vec<Vec<f64>> = (0..5)
            .map(|i| vec![i as f64, if i == 4 { 20.0 } else { 10.0 }])
            .collect();
        let s = column_stats(&rows);
        assert_eq!(s["min"], json!([0.0, 10.0]));
        assert_eq!(s["max"], json!([4.0, 20.0]));
        assert_eq!(s["mean"], json!([2.0, 12.0]));
        assert_eq!(s["std"], json!([2f64.sqrt(), 4.0]));
        assert_eq!(s["count"], json!([5]));
        assert_eq!(s["q50"], json!([2.0, 10.0]));
        // q10 at position 0.4 between the two smallest; q99 at 3.96.
        assert_eq!(s["q10"][0], json!(0.4));
        assert!((s["q99"][1].as_f64().unwrap() - 19.6).abs() < 1e-12);
    }

    #[test]
    fn image_quantiles_from_the_histogram_equal_the_sorted_values() {
        let values: Vec<u8> = (0..1000u32).map(|i| ((i * 7919) % 251) as u8).collect();
        let mut histogram = [0u64; 256];
        for &v in &values {
            histogram[v as usize] += 1;
        }
        let mut sorted: Vec<f64> = values.iter().map(|&v| v as f64).collect();
        sorted.sort_by(f64::total_cmp);
        for q in QUANTILES.into_iter().chain([0.0, 0.333, 1.0]) {
            assert_eq!(
                histogram_quantile(&histogram, q),
                quantile_of(sorted.len(), q, |i| sorted[i]),
                "q {q}"
            );
        }
    }
}
