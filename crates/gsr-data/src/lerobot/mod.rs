//! LeRobot datasets, v2.1 and v3.0: `meta/info.json` describes the features,
//! `data/chunk-*/*.parquet` hold the frames (one file per episode in v2.1,
//! several episodes per file in v3.0) with `episode_index`, `frame_index`,
//! `index`, the observation columns, `action`, and `next.success` /
//! `next.done` where present. Both layouts are read the same way: every data
//! file, only the columns asked for, rows grouped by `episode_index` and
//! ordered by `frame_index`. Image features are PNG/JPEG bytes in the data
//! files; video features are mp4 files ([`video_files`] finds them, the
//! [`crate::video`] decoder reads them).

mod video_files;
mod write;

pub use write::{LeRobotInfo, write_lerobot};

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use ndarray::{Array2, Array4};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::cache::{Column, ColumnCache};
use crate::dataset::{
    DType, DatasetSource, EpisodeInfo, Format, KeyInfo, SourceMeta, check_frame_indices,
};
use crate::encoded::decode_frames;
use crate::error::DataError;
use crate::video::{LEROBOT_TOLERANCE_S, VideoError, frames_at};
use video_files::{VideoLayout, VideoSpan};

/// Columns that describe frames rather than observe the world (`weight`:
/// the column a `gsr weight --write-copy` adds, never an observation).
const BOOKKEEPING: &[&str] = &[
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
    "weight",
];

/// An open LeRobot dataset directory.
pub struct Lerobot {
    meta: SourceMeta,
    files: Vec<PathBuf>,
    /// `codebase_version` from `info.json`.
    pub version: String,
    /// `episode_index` of each episode in [`DatasetSource::episodes`] order.
    episode_index: Vec<i64>,
    /// Each episode's frames' own `index` values, in frame order.
    frame_index_values: Vec<Vec<i64>>,
    /// Row of every frame in the concatenated file order, grouped by episode
    /// then frame: `order[e]` lists `(file row offset)` for episode `e`.
    order: Vec<Vec<usize>>,
    cache: ColumnCache,
    /// Rows of each data file (from the footers), read once when frames are first read.
    file_rows: std::sync::OnceLock<Vec<usize>>,
    /// Where video features live (from `info.json`).
    video: VideoLayout,
    /// Each video feature's per-episode spans, found on its first read.
    spans: Mutex<BTreeMap<String, Arc<Vec<VideoSpan>>>>,
}

fn malformed(path: &Path, problem: String) -> DataError {
    DataError::Malformed {
        path: path.to_path_buf(),
        problem,
    }
}

/// Parquet files anywhere under `dir`, sorted by path.
fn parquet_files(dir: PathBuf) -> Result<Vec<PathBuf>, DataError> {
    let mut files = Vec::new();
    let mut stack = vec![dir];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|source| DataError::Io {
            path: dir.clone(),
            source,
        })?;
        for entry in entries {
            let p = entry
                .map_err(|source| DataError::Io {
                    path: dir.clone(),
                    source,
                })?
                .path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "parquet") {
                files.push(p);
            }
        }
    }
    files.sort();
    Ok(files)
}

/// Reads columns `names` of one parquet file as record batches (columns keep
/// the file's order: look them up with [`named`]).
fn read_columns(file: &Path, names: &[&str]) -> Result<Vec<RecordBatch>, DataError> {
    let corrupt = |reason: String| DataError::Corrupt {
        path: file.to_path_buf(),
        reason: format!("not a readable parquet file ({reason})"),
    };
    let f = File::open(file).map_err(|source| DataError::Io {
        path: file.to_path_buf(),
        source,
    })?;
    crate::contain::contained(|| {
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| corrupt(e.to_string()))?;
        let schema = builder.schema().clone();
        let mut roots = Vec::with_capacity(names.len());
        for name in names {
            let i = schema
                .index_of(name)
                .map_err(|_| malformed(file, format!("has no column '{name}'")))?;
            roots.push(i);
        }
        let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
        builder
            .with_projection(mask)
            .build()
            .map_err(|e| corrupt(e.to_string()))?
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| corrupt(e.to_string()))
    })
    .unwrap_or_else(|panic| Err(corrupt(format!("the parquet decoder failed: {panic}"))))
}

/// The reader of a parquet file's footer.
fn parquet_footer(file: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, DataError> {
    let f = File::open(file).map_err(|source| DataError::Io {
        path: file.to_path_buf(),
        source,
    })?;
    ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| DataError::Corrupt {
        path: file.to_path_buf(),
        reason: format!("not a readable parquet file ({e})"),
    })
}

/// Rows of a parquet file, from its footer.
fn parquet_rows(file: &Path) -> Result<usize, DataError> {
    Ok(parquet_footer(file)?
        .metadata()
        .file_metadata()
        .num_rows()
        .max(0) as usize)
}

/// Whether a parquet file has a column `name`, from its footer.
fn has_column(file: &Path, name: &str) -> Result<bool, DataError> {
    Ok(parquet_footer(file)?.schema().index_of(name).is_ok())
}

/// Appends the encoded image of each row of an image column: LeRobot's
/// struct `{bytes, path}` or a plain binary column.
fn image_bytes(
    file: &Path,
    key: &str,
    col: &dyn Array,
    out: &mut Vec<Option<Vec<u8>>>,
) -> Result<(), DataError> {
    let binary = match col.data_type() {
        DataType::Struct(_) => col
            .as_struct()
            .column_by_name("bytes")
            .cloned()
            .ok_or_else(|| malformed(file, format!("image column '{key}' has no 'bytes' field")))?,
        DataType::Binary | DataType::LargeBinary => arrow_array::make_array(col.to_data()),
        other => {
            return Err(malformed(
                file,
                format!("column '{key}' is {other}, not encoded images"),
            ));
        }
    };
    match binary.data_type() {
        DataType::Binary => out.extend(
            binary
                .as_binary::<i32>()
                .iter()
                .map(|b| b.map(<[u8]>::to_vec)),
        ),
        DataType::LargeBinary => out.extend(
            binary
                .as_binary::<i64>()
                .iter()
                .map(|b| b.map(<[u8]>::to_vec)),
        ),
        other => {
            return Err(malformed(
                file,
                format!("image column '{key}' holds {other} bytes, not binary"),
            ));
        }
    }
    Ok(())
}

/// Column `name` of a batch read by [`read_columns`].
fn named<'a>(batch: &'a RecordBatch, name: &str) -> &'a dyn Array {
    batch
        .column_by_name(name)
        .expect("read_columns selected it")
        .as_ref()
}

/// Lengths of the rows of a list column from its offsets.
fn row_lengths<O: Copy + Into<i64>>(offsets: &[O]) -> Vec<usize> {
    offsets
        .windows(2)
        .map(|o| (o[1].into() - o[0].into()) as usize)
        .collect()
}

/// Flattens a numeric column (scalars or fixed-width lists) into rows of `width`.
fn numeric_rows(
    file: &Path,
    key: &str,
    col: &dyn Array,
    out: &mut Vec<f64>,
) -> Result<usize, DataError> {
    fn scalars(col: &dyn Array, out: &mut Vec<f64>) -> Option<()> {
        match col.data_type() {
            DataType::Float32 => out.extend(
                col.as_primitive::<Float32Type>()
                    .values()
                    .iter()
                    .map(|&v| v as f64),
            ),
            DataType::Float64 => {
                out.extend(col.as_primitive::<Float64Type>().values().iter().copied())
            }
            DataType::Int64 => out.extend(
                col.as_primitive::<Int64Type>()
                    .values()
                    .iter()
                    .map(|&v| v as f64),
            ),
            DataType::Int32 => out.extend(
                col.as_primitive::<Int32Type>()
                    .values()
                    .iter()
                    .map(|&v| v as f64),
            ),
            DataType::Boolean => out.extend(
                col.as_boolean()
                    .iter()
                    .map(|v| f64::from(u8::from(v.unwrap_or(false)))),
            ),
            _ => return None,
        }
        Some(())
    }
    let bad = |what: String| malformed(file, format!("column '{key}' {what}"));
    if col.null_count() > 0 {
        return Err(bad("has missing values".into()));
    }
    // The list values, each row's count, and where the first row's values start.
    let (values, widths, first): (&dyn Array, Vec<usize>, usize) = match col.data_type() {
        DataType::FixedSizeList(_, n) => {
            let l = col.as_fixed_size_list();
            let first = l.value_offset_at(0);
            (l.values().as_ref(), vec![*n as usize; l.len()], first)
        }
        DataType::List(_) => {
            let l = col.as_list::<i32>();
            let first = l.offsets()[0] as usize;
            (l.values().as_ref(), row_lengths(l.offsets()), first)
        }
        DataType::LargeList(_) => {
            let l = col.as_list::<i64>();
            let first = l.offsets()[0] as usize;
            (l.values().as_ref(), row_lengths(l.offsets()), first)
        }
        _ => {
            scalars(col, out)
                .ok_or_else(|| bad(format!("has unsupported type {}", col.data_type())))?;
            return Ok(1);
        }
    };
    let width = widths.first().copied().unwrap_or(0);
    if let Some(row) = widths.iter().position(|&w| w != width) {
        return Err(bad(format!(
            "has {} values in row {row}, {width} in row 0",
            widths[row]
        )));
    }
    // A null inside a row's list would read as whatever its slot holds.
    let expected = width * widths.len();
    if values.null_count() > 0
        && let Some(i) = (first..first + expected).find(|&i| values.is_null(i))
    {
        return Err(bad(format!(
            "has a missing value in row {}, at position {} of its list",
            (i - first) / width,
            (i - first) % width
        )));
    }
    let start = out.len();
    scalars(values, out).ok_or_else(|| {
        bad(format!(
            "has unsupported element type {}",
            values.data_type()
        ))
    })?;
    // Sliced list arrays may carry values outside the rows; keep the rows' values.
    if out.len() - start != expected {
        return Err(bad("has list values that do not match its rows".into()));
    }
    Ok(width)
}

/// The first ten of `values`, comma-separated, and how many more there are.
fn first_few(values: &[i64]) -> String {
    let shown: Vec<String> = values.iter().take(10).map(i64::to_string).collect();
    match values.len().saturating_sub(10) {
        0 => shown.join(", "),
        more => format!("{} and {more} more", shown.join(", ")),
    }
}

impl Lerobot {
    /// Opens a LeRobot dataset directory: reads `meta/info.json` and the
    /// bookkeeping columns, and checks them against each other.
    pub fn open(root: &Path) -> Result<Self, DataError> {
        let info_path = root.join("meta").join("info.json");
        let text = std::fs::read_to_string(&info_path).map_err(|source| DataError::Io {
            path: info_path.clone(),
            source,
        })?;
        let info: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| malformed(&info_path, format!("not valid JSON: {e}")))?;
        let version = info["codebase_version"]
            .as_str()
            .unwrap_or("unknown")
            .to_string();
        if !matches!(version.as_str(), "v2.0" | "v2.1" | "v3.0") {
            return Err(malformed(
                &info_path,
                format!("codebase_version '{version}' is not v2.1 or v3.0"),
            ));
        }
        let features = info["features"]
            .as_object()
            .ok_or_else(|| malformed(&info_path, "has no 'features' object".into()))?;
        let keys = observation_keys(features);
        let files = parquet_files(root.join("data"))?;
        if files.is_empty() {
            return Err(malformed(root, "no parquet files under data/".into()));
        }
        let rows = FrameRows::scan(&files, features.contains_key("next.success"))?;
        let frames = rows.rows.len();
        let grouped = rows.into_episodes(root)?;
        // Episodes 0..total_episodes that no data file holds (a partial
        // download or a deleted file), named on a mismatch of the totals so
        // the user can fetch them again.
        let absent = || {
            let held: std::collections::HashSet<i64> =
                grouped.episode_index.iter().copied().collect();
            let absent: Vec<i64> = (0..info["total_episodes"].as_u64().unwrap_or(0) as i64)
                .filter(|e| !held.contains(e))
                .collect();
            if absent.is_empty() {
                String::new()
            } else {
                format!(
                    "; no data file holds episode {} (a missing or partly downloaded file?)",
                    first_few(&absent)
                )
            }
        };
        let total = |key: &str, found: usize, what: &str| match info[key].as_u64() {
            Some(t) if t as usize != found => Err(malformed(
                &info_path,
                format!(
                    "says {key} = {t}, but the data files hold {found} {what}{}",
                    absent()
                ),
            )),
            _ => Ok(()),
        };
        total("total_frames", frames, "frames")?;
        total("total_episodes", grouped.episodes.len(), "episodes")?;
        let video = VideoLayout::from_info(&info, &version);
        Ok(Self {
            meta: SourceMeta {
                path: root.to_path_buf(),
                format: Format::Lerobot,
                episodes: grouped.episodes,
                keys,
            },
            files,
            version,
            episode_index: grouped.episode_index,
            frame_index_values: grouped.indices,
            order: grouped.order,
            cache: ColumnCache::default(),
            file_rows: std::sync::OnceLock::new(),
            video,
            spans: Mutex::new(BTreeMap::new()),
        })
    }

    /// The `episode_index` values, in episode order.
    pub fn episode_indices(&self) -> &[i64] {
        &self.episode_index
    }

    /// The parquet data files, sorted.
    pub fn data_files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Rows of each data file, read from the footers on first use.
    fn file_rows(&self) -> Result<&[usize], DataError> {
        if let Some(rows) = self.file_rows.get() {
            return Ok(rows);
        }
        let rows = self
            .files
            .iter()
            .map(|f| parquet_rows(f))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(self.file_rows.get_or_init(|| rows))
    }

    /// One column over all frames in file order.
    fn load_column(&self, key: &str) -> Result<Column, DataError> {
        let mut values = Vec::new();
        let mut width = None;
        for file in &self.files {
            for batch in read_columns(file, &[key])? {
                let w = numeric_rows(file, key, named(&batch, key), &mut values)?;
                let first = *width.get_or_insert(w);
                if first != w {
                    return Err(malformed(
                        file,
                        format!("column '{key}' has width {w}, earlier files {first}"),
                    ));
                }
            }
        }
        Ok(Column {
            values,
            width: width.unwrap_or(0),
        })
    }

    fn episode_rows(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        let column = self.cache.get(key, || self.load_column(key))?;
        let rows = &self.order[episode];
        let mut out = Array2::zeros((rows.len(), column.width));
        for (r, &src) in rows.iter().enumerate() {
            out.row_mut(r)
                .assign(&ndarray::ArrayView1::from(column.row(src)));
        }
        Ok(out)
    }
}

impl Lerobot {
    /// Every episode's span of video feature `key`, in episode order (found
    /// on the key's first read).
    fn video_spans(&self, key: &str) -> Result<Arc<Vec<VideoSpan>>, DataError> {
        let mut spans = self.spans.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(found) = spans.get(key) {
            return Ok(found.clone());
        }
        let found = Arc::new(
            self.video
                .spans(&self.meta.path, key, &self.episode_index)?,
        );
        spans.insert(key.to_string(), found.clone());
        Ok(found)
    }

    /// Decodes frames `frames` of episode `episode` of video feature `key`:
    /// each frame's time in its file is the episode's start plus its
    /// `timestamp`, and the decoded frame must lie within LeRobot's
    /// tolerance of it. The timestamps must step by `1 / fps` within that
    /// tolerance, as LeRobot checks them.
    fn read_video(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError> {
        let spans = self.video_spans(key)?;
        let span = &spans[episode];
        let name = &self.meta.episodes[episode].name;
        let stamps = self.episode_rows("timestamp", episode)?;
        if stamps.ncols() != 1 {
            return Err(malformed(
                &self.meta.path,
                format!("'timestamp' has {} values per frame, not 1", stamps.ncols()),
            ));
        }
        let stamps = stamps.column(0);
        let tolerance = LEROBOT_TOLERANCE_S;
        if let Some(fps) = self.video.fps
            && let Some(f) = (1..stamps.len())
                .find(|&f| ((stamps[f] - stamps[f - 1]) - 1.0 / fps).abs() > tolerance)
        {
            return Err(malformed(
                &self.meta.path,
                format!(
                    "{name}: 'timestamp' goes from {} to {} between frames {} and {f}, not by 1 / fps = {} (tolerance {tolerance} s)",
                    stamps[f - 1],
                    stamps[f],
                    f - 1,
                    1.0 / fps
                ),
            ));
        }
        let times: Vec<f64> = frames.iter().map(|&f| span.from + stamps[f]).collect();
        if let Some(to) = span.to
            && let Some(i) = times.iter().position(|&t| t > to + tolerance)
        {
            return Err(malformed(
                &span.file,
                format!(
                    "'{key}' of {name}: frame {} is at {:.4} s, after the episode's end at {to:.4} s in this file",
                    frames[i], times[i]
                ),
            ));
        }
        if !span.file.is_file() {
            return Err(malformed(
                &span.file,
                format!("the video file of '{key}' of {name} does not exist"),
            ));
        }
        frames_at(&span.file, &times, tolerance).map_err(|e| match e {
            VideoError::Unreadable(why) => DataError::Corrupt {
                path: span.file.clone(),
                reason: format!("'{key}' of {name}: not a readable video ({why})"),
            },
            VideoError::NoFrameAt { query, nearest } => malformed(
                &span.file,
                format!(
                    "'{key}' of {name}: no frame within {tolerance} s of frame {}'s time {:.4} s ({})",
                    frames[query],
                    times[query],
                    nearest.map_or("no frame decoded".into(), |t| format!(
                        "the nearest is at {t:.4} s"
                    ))
                ),
            ),
        })
    }
}

/// The observation keys that `info.json`'s `features` declare (everything
/// but LeRobot's bookkeeping columns, `action` and `next.*`).
fn observation_keys(features: &serde_json::Map<String, serde_json::Value>) -> Vec<KeyInfo> {
    let mut keys = Vec::new();
    for (name, f) in features {
        if BOOKKEEPING.contains(&name.as_str()) || name == "action" || name.starts_with("next.") {
            continue;
        }
        let shape: Vec<usize> = f["shape"]
            .as_array()
            .map(|s| {
                s.iter()
                    .filter_map(|d| d.as_u64())
                    .map(|d| d as usize)
                    .collect()
            })
            .unwrap_or_default();
        let dtype = match f["dtype"].as_str().unwrap_or("") {
            "float32" | "float64" => DType::Float,
            "int64" | "int32" => DType::Int,
            "bool" => DType::Bool,
            "uint8" => DType::U8,
            other => DType::Other(other.to_string()),
        };
        keys.push(KeyInfo {
            name: name.clone(),
            frame_shape: if shape == [1] { vec![1] } else { shape },
            dtype,
        });
    }
    keys
}

/// Every frame's `(episode_index, frame_index, row)` in file order, with its
/// global `index`, and each episode's success flag.
struct FrameRows {
    rows: Vec<(i64, i64, usize)>,
    global: Vec<i64>,
    success: BTreeMap<i64, bool>,
}

/// The frames grouped into episodes.
struct Grouped {
    order: Vec<Vec<usize>>,
    episode_index: Vec<i64>,
    indices: Vec<Vec<i64>>,
    episodes: Vec<EpisodeInfo>,
}

impl FrameRows {
    /// Reads the identity columns of every data file.
    fn scan(files: &[PathBuf], has_success: bool) -> Result<Self, DataError> {
        let mut rows: Vec<(i64, i64, usize)> = Vec::new();
        let mut global: Vec<i64> = Vec::new();
        let mut success: BTreeMap<i64, bool> = BTreeMap::new();
        for file in files {
            let mut cols = vec!["episode_index", "frame_index", "index"];
            if has_success {
                cols.push("next.success");
            }
            for batch in read_columns(file, &cols)? {
                let mut ep = Vec::new();
                let mut fr = Vec::new();
                numeric_rows(
                    file,
                    "episode_index",
                    named(&batch, "episode_index"),
                    &mut ep,
                )?;
                numeric_rows(file, "frame_index", named(&batch, "frame_index"), &mut fr)?;
                let mut idx = Vec::new();
                numeric_rows(file, "index", named(&batch, "index"), &mut idx)?;
                let mut ok = Vec::new();
                if has_success {
                    numeric_rows(file, "next.success", named(&batch, "next.success"), &mut ok)?;
                }
                for (key, values) in [
                    ("episode_index", &ep),
                    ("frame_index", &fr),
                    ("index", &idx),
                ] {
                    crate::dataset::whole_numbers(file, key, values)?;
                }
                for i in 0..ep.len() {
                    let e = ep[i] as i64;
                    rows.push((e, fr[i] as i64, rows.len()));
                    global.push(idx[i] as i64);
                    if has_success {
                        *success.entry(e).or_insert(false) |= ok[i] != 0.0;
                    }
                }
            }
        }
        Ok(Self {
            rows,
            global,
            success,
        })
    }

    /// Groups the rows by episode, ordered by `frame_index`, refusing
    /// missing or repeated frames.
    fn into_episodes(self, root: &Path) -> Result<Grouped, DataError> {
        let Self {
            mut rows,
            global,
            success,
        } = self;
        rows.sort_unstable();
        let mut order: Vec<Vec<usize>> = Vec::new();
        let mut episode_index = Vec::new();
        let mut episodes = Vec::new();
        for &(e, f, row) in &rows {
            if episode_index.last() != Some(&e) {
                episode_index.push(e);
                order.push(Vec::new());
                episodes.push(EpisodeInfo {
                    name: format!("episode {e}"),
                    frames: 0,
                    success: success.get(&e).copied(),
                    operator: None,
                });
            }
            let k = order.len() - 1;
            if f != order[k].len() as i64 {
                return Err(malformed(
                    root,
                    format!(
                        "episode {e}: frame_index {f} where {} was expected (missing or repeated frames)",
                        order[k].len()
                    ),
                ));
            }
            order[k].push(row);
            episodes[k].frames += 1;
        }
        let indices: Vec<Vec<i64>> = order
            .iter()
            .map(|rows| rows.iter().map(|&r| global[r]).collect())
            .collect();
        // The sidecar's `index` keys a frame across the dataset, as LeRobot's.
        if let Some((at, first)) = crate::dataset::first_repeat(indices.iter().flatten().copied()) {
            let of = |k: usize| {
                let mut k = k;
                for (e, frames) in indices.iter().enumerate() {
                    if k < frames.len() {
                        return format!("episode {} frame {k}", episode_index[e]);
                    }
                    k -= frames.len();
                }
                String::new()
            };
            return Err(malformed(
                root,
                format!(
                    "'index' repeats {} ({} and {}); every frame needs its own index",
                    indices
                        .iter()
                        .flatten()
                        .nth(at)
                        .copied()
                        .unwrap_or_default(),
                    of(first),
                    of(at)
                ),
            ));
        }
        Ok(Grouped {
            order,
            episode_index,
            indices,
            episodes,
        })
    }
}

impl DatasetSource for Lerobot {
    fn meta(&self) -> &SourceMeta {
        &self.meta
    }

    fn read_obs(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        self.episode_rows(key, episode)
    }

    fn read_actions(&self, episode: usize) -> Result<Array2<f64>, DataError> {
        self.episode_rows("action", episode)
    }

    /// Decodes the wanted frames of an `image` feature (PNG or JPEG bytes in
    /// the parquet column), reading the column only from the data files that
    /// hold them, or of a `video` feature (its mp4 file, from the key frame
    /// before the first wanted frame to the last).
    fn read_images(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError> {
        let info = &self.meta.episodes[episode];
        check_frame_indices(&self.meta.path, key, info, frames)?;
        let declared = self.meta.keys.iter().find(|k| k.name == key);
        if declared.is_some_and(|k| k.dtype == DType::Other("video".into())) {
            return self.read_video(key, episode, frames);
        }
        let rows: Vec<usize> = frames.iter().map(|&f| self.order[episode][f]).collect();
        let mut encoded: Vec<Option<Vec<u8>>> = vec![None; rows.len()];
        let mut offset = 0usize;
        for (file, &count) in self.files.iter().zip(self.file_rows()?) {
            let here: Vec<(usize, usize)> = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| (offset..offset + count).contains(*r))
                .map(|(i, &r)| (i, r - offset))
                .collect();
            if !here.is_empty() {
                let mut bytes: Vec<Option<Vec<u8>>> = Vec::with_capacity(count);
                for batch in read_columns(file, &[key])? {
                    image_bytes(file, key, named(&batch, key), &mut bytes)?;
                }
                for (i, r) in here {
                    let data = bytes.get_mut(r).and_then(Option::take).ok_or_else(|| {
                        malformed(file, format!("'{key}' has no image bytes in row {r}"))
                    })?;
                    encoded[i] = Some(data);
                }
            }
            offset += count;
        }
        let encoded: Vec<&[u8]> = encoded
            .iter()
            .map(|d| d.as_deref().expect("every row lies in one file"))
            .collect();
        decode_frames(&self.meta.path, key, &info.name, frames, &encoded)
    }

    /// LeRobot's own `episode_index` and the `index` of the episode's first frame.
    fn frame_origin(&self, episode: usize) -> (i64, i64) {
        (
            self.episode_index[episode],
            self.frame_index_values[episode][0],
        )
    }

    /// Each frame's own `index` (LeRobot's static weighter keys on it; it need
    /// not run consecutively within an episode).
    fn frame_indices(&self, episode: usize) -> Vec<i64> {
        self.frame_index_values[episode].clone()
    }
}
