//! Writes demos as a LeRobot v3.0 dataset directory (low-dim observations),
//! the layout `LeRobotDataset` loads: `meta/info.json`, `meta/stats.json`,
//! `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet` and
//! `data/chunk-000/file-000.parquet` with every frame.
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
use arrow_array::{ArrayRef, BooleanArray, Float32Array, Int64Array, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde_json::{Value, json};

use crate::error::DataError;
use crate::robomimic::DemoRecord;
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
}

/// Writes `demos` as a LeRobot v3.0 dataset at `dir` (created atomically;
/// an existing `dir` is refused). Demos with camera frames are refused:
/// LeRobot keeps cameras as video files, which this writer does not encode.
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
    if demos.iter().any(|d| !d.images.is_empty()) {
        return Err(fail(
            "camera frames in LeRobot output need video encoding, which gsr does not do; write robomimic (.hdf5) for cameras".into(),
        ));
    }
    let Some(first) = demos.first() else {
        return Err(fail("no demos to write".into()));
    };
    let layout = |d: &DemoRecord| -> Vec<(String, usize)> {
        d.obs.iter().map(|(k, v)| (k.clone(), v.ncols())).collect()
    };
    if let Some(i) = demos
        .iter()
        .position(|d| layout(d) != layout(first) || d.actions.ncols() != first.actions.ncols())
    {
        return Err(fail(format!(
            "demo {i} has other observation keys or action width than demo 0"
        )));
    }
    let frames = Frames::of(demos, info);
    gsr_atomic::create_dir_atomically(dir, |tmp| {
        let text = |e: DataError| e.to_string();
        for sub in ["data/chunk-000", "meta/episodes/chunk-000"] {
            std::fs::create_dir_all(tmp.join(sub)).map_err(|e| format!("{sub}: {e}"))?;
        }
        frames
            .write_data(&tmp.join("data/chunk-000/file-000.parquet"))
            .map_err(text)?;
        write_episodes(
            &tmp.join("meta/episodes/chunk-000/file-000.parquet"),
            demos,
            &info.task,
        )
        .map_err(text)?;
        write_tasks(&tmp.join("meta/tasks.parquet"), &info.task).map_err(text)?;
        let json_file = |name: &str, value: &Value| {
            let bytes = serde_json::to_vec_pretty(value).map_err(|e| e.to_string())?;
            std::fs::write(tmp.join("meta").join(name), bytes)
                .map_err(|e| format!("meta/{name}: {e}"))
        };
        json_file("info.json", &frames.info_json(info, demos.len()))?;
        json_file("stats.json", &frames.stats())?;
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

    fn write_data(&self, path: &Path) -> Result<(), DataError> {
        let columns: Vec<(&str, ArrayRef)> = self
            .vectors
            .iter()
            .map(|v| (v.name, v.column()))
            .chain(self.scalars().into_iter().map(|(name, _, col)| (name, col)))
            .collect();
        write_table(path, columns, HashMap::new())
    }

    /// `meta/info.json`.
    fn info_json(&self, info: &LeRobotInfo, episodes: usize) -> Value {
        let mut features = serde_json::Map::new();
        for v in &self.vectors {
            features.insert(
                v.name.into(),
                json!({"dtype": "float32", "shape": [v.names.len()], "names": v.names}),
            );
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
            "video_path": null,
            "features": features,
        })
    }

    /// `meta/stats.json`: per feature and column, LeRobot's statistics.
    fn stats(&self) -> Value {
        let mut out = serde_json::Map::new();
        for v in &self.vectors {
            out.insert(v.name.into(), column_stats(&v.rows_f64()));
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
    let quantile = |q: f64| {
        move |c: &[f64]| {
            let at = q * (c.len() - 1) as f64;
            let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
            c[lo] + (c[hi] - c[lo]) * (at - lo as f64)
        }
    };
    json!({
        "min": per(&|c| c[0]),
        "max": per(&|c| c[c.len() - 1]),
        "mean": per(&mean),
        "std": per(&|c| {
            let m = mean(c);
            (c.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / c.len() as f64).sqrt()
        }),
        "count": [n],
        "q01": per(&quantile(0.01)),
        "q10": per(&quantile(0.10)),
        "q50": per(&quantile(0.50)),
        "q90": per(&quantile(0.90)),
        "q99": per(&quantile(0.99)),
    })
}

/// `meta/episodes/chunk-000/file-000.parquet`: where each episode's rows lie.
fn write_episodes(path: &Path, demos: &[DemoRecord], task: &str) -> Result<(), DataError> {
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
        tasks.values().append_value(task);
        tasks.append(true);
    }
    let zeros = || -> ArrayRef { Arc::new(Int64Array::from(vec![0i64; demos.len()])) };
    let columns: Vec<(&str, ArrayRef)> = vec![
        (
            "episode_index",
            Arc::new(Int64Array::from(
                (0..demos.len() as i64).collect::<Vec<_>>(),
            )),
        ),
        ("tasks", Arc::new(tasks.finish())),
        ("length", Arc::new(Int64Array::from(lengths))),
        ("data/chunk_index", zeros()),
        ("data/file_index", zeros()),
        ("dataset_from_index", Arc::new(Int64Array::from(starts))),
        ("dataset_to_index", Arc::new(Int64Array::from(ends))),
        ("meta/episodes/chunk_index", zeros()),
        ("meta/episodes/file_index", zeros()),
    ];
    write_table(path, columns, HashMap::new())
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
}
