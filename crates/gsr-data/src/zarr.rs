//! diffusion_policy zarr replay buffers (zarr v2 or v3): `data/<key>`
//! arrays of shape `(frames, ...)`, `data/action`, and `meta/episode_ends`
//! (cumulative exclusive ends); in a directory store, or in a zip file of
//! one (diffusion_policy caches its replay buffers as `.zarr.zip`, written by
//! `zarr.ZipStore`; a zip of the directory made by an archiver works too).

use std::path::Path;
use std::sync::Arc;

use ndarray::{Array2, Array4, ArrayD};
use zarrs::array::{Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;
use zarrs::storage::{
    ListableStorageTraits, ReadableListableStorage, ReadableStorageTraits, StoreKey, StorePrefix,
};
use zarrs_zip::ZipStorageAdapter;

use crate::cache::{Column, ColumnCache};
use crate::dataset::{
    DType, DatasetSource, EpisodeInfo, Format, KeyInfo, SourceMeta, check_frame_indices,
    image_buffer, image_frames,
};
use crate::error::DataError;

/// An open replay buffer.
pub struct ZarrReplay {
    meta: SourceMeta,
    store: ReadableListableStorage,
    /// First frame of each episode.
    starts: Vec<usize>,
    action_key: Option<String>,
    cache: ColumnCache,
}

fn malformed(path: &Path, problem: String) -> DataError {
    DataError::Malformed {
        path: path.to_path_buf(),
        problem,
    }
}

/// Reads a whole array as f64, whatever numeric type it stores.
fn read_f64(array: &ZarrArray, path: &Path, name: &str) -> Result<ArrayD<f64>, DataError> {
    let shape: Vec<usize> = array.shape().iter().map(|&d| d as usize).collect();
    crate::memory::check_fits(path, name, &shape, 16)?;
    read_subset(array, &array.subset_all(), path, name)
}

/// Reads `subset` of an array as f64, whatever numeric type it stores.
fn read_subset(
    array: &ZarrArray,
    subset: &ArraySubset,
    path: &Path,
    name: &str,
) -> Result<ArrayD<f64>, DataError> {
    // zarrs decodes whole chunks: a damaged `chunks` entry declaring one of
    // more bytes than can be counted must be refused before it decodes.
    let origin = vec![0; array.shape().len()];
    if let Ok(chunk) = array.chunk_shape(&origin) {
        let chunk: Vec<usize> = chunk.iter().map(|d| d.get() as usize).collect();
        crate::memory::check_fits(path, &format!("{name} (one chunk)"), &chunk, 16)?;
    }
    let decoded = crate::contain::contained(|| {
        macro_rules! attempt {
            ($($t:ty),+) => {$(
                if let Ok(a) = array.retrieve_array_subset::<ArrayD<$t>>(subset) {
                    return Ok(a.mapv(|x| x as f64));
                }
            )+};
        }
        attempt!(f32, f64, i64, i32, i16, u32, u16, u8, i8);
        if let Ok(a) = array.retrieve_array_subset::<ArrayD<half::f16>>(subset) {
            return Ok(a.mapv(f64::from));
        }
        if let Ok(a) = array.retrieve_array_subset::<ArrayD<half::bf16>>(subset) {
            return Ok(a.mapv(f64::from));
        }
        if let Ok(a) = array.retrieve_array_subset::<ArrayD<bool>>(subset) {
            return Ok(a.mapv(|x| f64::from(u8::from(x))));
        }
        match array.retrieve_array_subset::<ArrayD<f64>>(subset) {
            Ok(_) => unreachable!("tried above"),
            Err(e) => Err(format!("cannot read as numbers: {e}")),
        }
    });
    decoded
        .unwrap_or_else(|panic| Err(format!("the zarr decoder failed: {panic}")))
        .map_err(|problem| malformed(path, format!("{name}: {problem}")))
}

type ZarrArray = Array<dyn zarrs::storage::ReadableListableStorageTraits>;

/// Whether the node at `prefix` (ending in `/`) is an array: a v2
/// `.zarray`, or a v3 `zarr.json` whose node type is array.
fn is_array(store: &ReadableListableStorage, prefix: &str) -> bool {
    let read = |name: &str| {
        StoreKey::new(format!("{prefix}{name}"))
            .ok()
            .and_then(|key| store.get(&key).ok().flatten())
    };
    read(".zarray").is_some()
        || read("zarr.json").is_some_and(|bytes| {
            serde_json::from_slice::<serde_json::Value>(&bytes)
                .is_ok_and(|v| v.get("node_type").and_then(|t| t.as_str()) == Some("array"))
        })
}

/// The store of a replay buffer: the directory, or the zip file at `root`.
fn open_store(root: &Path) -> Result<ReadableListableStorage, DataError> {
    if root.is_dir() {
        let store = FilesystemStore::new(root).map_err(|e| malformed(root, e.to_string()))?;
        return Ok(Arc::new(store));
    }
    if !root.is_file() {
        return Err(DataError::Io {
            path: root.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no such zarr directory or zip file",
            ),
        });
    }
    let not_zip = |e: String| malformed(root, format!("cannot read it as a zip file: {e}"));
    let dir = match root.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = root
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| not_zip("the file name is not UTF-8".into()))?;
    let parent = Arc::new(FilesystemStore::new(dir).map_err(|e| not_zip(e.to_string()))?);
    let key = StoreKey::new(name).map_err(|e| not_zip(e.to_string()))?;
    let whole =
        ZipStorageAdapter::new(parent.clone(), key.clone()).map_err(|e| not_zip(e.to_string()))?;
    // The buffer's root inside the zip: the top (zarr.ZipStore), or the one
    // folder holding `meta/episode_ends` (an archive of the directory).
    let mut roots: Vec<String> = whole
        .list()
        .map_err(|e| not_zip(e.to_string()))?
        .iter()
        .filter_map(|k| {
            let k = k.as_str();
            [".zarray", "zarr.json"]
                .iter()
                .find_map(|m| k.strip_suffix(&format!("meta/episode_ends/{m}")))
                .filter(|r| r.is_empty() || r.ends_with('/'))
                .map(str::to_string)
        })
        .collect();
    roots.sort();
    roots.dedup();
    match roots.as_slice() {
        [top] if top.is_empty() => Ok(Arc::new(whole)),
        [inner] => Ok(Arc::new(
            ZipStorageAdapter::new_with_path(parent, key, inner.as_str())
                .map_err(|e| not_zip(e.to_string()))?,
        )),
        [] => Err(malformed(
            root,
            "the zip file holds no zarr replay buffer (no meta/episode_ends array)".into(),
        )),
        several => Err(malformed(
            root,
            format!(
                "the zip file holds {} replay buffers (under {}); unpack the one to read",
                several.len(),
                several
                    .iter()
                    .map(|r| format!("'{}'", if r.is_empty() { "/" } else { r }))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

impl ZarrReplay {
    /// Opens a replay buffer (a directory or a zip file) and reads
    /// `meta/episode_ends`.
    pub fn open(root: &Path) -> Result<Self, DataError> {
        let store = open_store(root)?;
        let open = |p: &str| {
            Array::open(store.clone(), p)
                .map_err(|e| malformed(root, format!("cannot open array {p}: {e}")))
        };
        let ends_array = open("/meta/episode_ends")?;
        let ends = read_f64(&ends_array, root, "meta/episode_ends")?;
        if ends.ndim() != 1 {
            return Err(malformed(
                root,
                format!(
                    "meta/episode_ends has shape {:?}, expected 1-D",
                    ends.shape()
                ),
            ));
        }
        let data = StorePrefix::new("data/").expect("a valid prefix");
        let mut entries: Vec<String> = store
            .list_dir(&data)
            .map_err(|e| malformed(root, format!("cannot list data/: {e}")))?
            .prefixes()
            .iter()
            .filter(|p| is_array(&store, p.as_str()))
            .filter_map(|p| {
                let name = p.as_str().strip_prefix("data/")?.strip_suffix('/')?;
                Some(name.to_string())
            })
            .collect();
        if entries.is_empty() {
            return Err(malformed(root, "holds no arrays under data/".into()));
        }
        entries.sort();
        entries.dedup();
        let total = ends.iter().last().copied().unwrap_or(0.0) as usize;
        let mut keys = Vec::new();
        let mut action_key = None;
        for name in entries {
            let array = open(&format!("/data/{name}"))?;
            let shape: Vec<usize> = array.shape().iter().map(|&d| d as usize).collect();
            if shape.first() != Some(&total) {
                return Err(malformed(
                    root,
                    format!(
                        "data/{name} has {} frames, meta/episode_ends says {total}",
                        shape.first().copied().unwrap_or(0)
                    ),
                ));
            }
            if name == "action" || name == "actions" {
                action_key = Some(name);
                continue;
            }
            let dt = format!("{:?}", array.data_type()).to_ascii_lowercase();
            let dtype = if dt.contains("uint8") {
                DType::U8
            } else if dt.contains("float") {
                DType::Float
            } else if dt.contains("bool") {
                DType::Bool
            } else if dt.contains("int") {
                DType::Int
            } else {
                DType::Other(dt)
            };
            keys.push(KeyInfo {
                name,
                frame_shape: shape[1..].to_vec(),
                dtype,
            });
        }
        crate::dataset::whole_numbers(
            root,
            "meta/episode_ends",
            ends.as_slice()
                .unwrap_or(&ends.iter().copied().collect::<Vec<_>>()),
        )?;
        let mut starts = Vec::with_capacity(ends.len());
        let mut episodes = Vec::with_capacity(ends.len());
        let mut previous = 0usize;
        for (e, &end) in ends.iter().enumerate() {
            let end = end as usize;
            if end <= previous && e > 0 || end == 0 {
                return Err(malformed(
                    root,
                    format!(
                        "meta/episode_ends is not strictly increasing at episode {e} ({end} after {previous})"
                    ),
                ));
            }
            starts.push(previous);
            episodes.push(EpisodeInfo {
                name: format!("episode {e}"),
                frames: end - previous,
                success: None,
                operator: None,
            });
            previous = end;
        }
        Ok(Self {
            meta: SourceMeta {
                path: root.to_path_buf(),
                format: Format::Zarr,
                episodes,
                keys,
            },
            store,
            starts,
            action_key,
            cache: ColumnCache::default(),
        })
    }

    fn load_column(&self, key: &str) -> Result<Column, DataError> {
        let array = Array::open(self.store.clone(), &format!("/data/{key}"))
            .map_err(|_| malformed(&self.meta.path, format!("no array data/{key}")))?;
        let a = read_f64(&array, &self.meta.path, &format!("data/{key}"))?;
        let frames = a.shape().first().copied().unwrap_or(0);
        let total: usize = self.meta.episodes.iter().map(|e| e.frames).sum();
        if frames != total {
            return Err(malformed(
                &self.meta.path,
                format!("data/{key} has {frames} frames, but meta/episode_ends counts {total}"),
            ));
        }
        let width = a.len() / frames.max(1);
        let values = a.as_standard_layout().iter().copied().collect();
        Ok(Column { values, width })
    }

    fn episode_rows(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        let column = self.cache.get(key, || self.load_column(key))?;
        let (start, n) = (self.starts[episode], self.meta.episodes[episode].frames);
        let w = column.width;
        Ok(
            Array2::from_shape_vec((n, w), column.values[start * w..(start + n) * w].to_vec())
                .expect("slice has n * w values"),
        )
    }
}

impl DatasetSource for ZarrReplay {
    fn meta(&self) -> &SourceMeta {
        &self.meta
    }

    fn read_obs(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        self.episode_rows(key, episode)
    }

    fn read_actions(&self, episode: usize) -> Result<Array2<f64>, DataError> {
        let key = self
            .action_key
            .as_deref()
            .ok_or_else(|| malformed(&self.meta.path, "has no data/action array".into()))?;
        self.episode_rows(key, episode)
    }

    /// Reads only the chunks that hold the wanted frames of `data/<key>`.
    fn read_images(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError> {
        let name = format!("data/{key}");
        let info = &self.meta.episodes[episode];
        check_frame_indices(&self.meta.path, &name, info, frames)?;
        let array = Array::open(self.store.clone(), &format!("/{name}"))
            .map_err(|_| malformed(&self.meta.path, format!("no array {name}")))?;
        let shape: Vec<u64> = array.shape().to_vec();
        let dims: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
        let mut out = image_buffer(&self.meta.path, &name, &dims, frames.len())?;
        for (i, &f) in frames.iter().enumerate() {
            let row = (self.starts[episode] + f) as u64;
            let subset = ArraySubset::new_with_ranges(&[
                row..row + 1,
                0..shape[1],
                0..shape[2],
                0..shape[3],
            ]);
            let one = read_subset(&array, &subset, &self.meta.path, &name)?;
            out.slice_mut(ndarray::s![i, .., .., ..])
                .assign(&one.mapv(|v| v as f32).index_axis(ndarray::Axis(0), 0));
        }
        image_frames(&self.meta.path, &name, out.view())
    }
}
