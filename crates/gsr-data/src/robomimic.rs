//! robomimic HDF5: `data/demo_<i>/{obs/<key>, actions, rewards, dones}`, demo
//! attribute `num_samples`, `data` attribute `env_args` (JSON), and
//! `mask/<filter_key>` lists of demo names. Demos are ordered by number.

use std::path::Path;

use hdf5::types::{FixedAscii, TypeDescriptor, VarLenUnicode};
use ndarray::{Array2, Array3, Array4, ArrayD};

use crate::dataset::{
    DType, DatasetSource, EpisodeInfo, Format, KeyInfo, SourceMeta, check_frame_indices,
    check_frames, image_buffer, image_frames, listed,
};
use crate::error::DataError;

/// An open robomimic file, with its demo list and observation keys.
pub struct Robomimic {
    meta: SourceMeta,
    file: hdf5::File,
    demos: Vec<String>,
    /// Each demo's number `N` of `demo_N`, when every demo is named so.
    numbers: Option<Vec<i64>>,
    /// The file's length, which contiguous data must lie within.
    file_len: u64,
    /// `env_args` of the `data` group, if present (JSON text).
    pub env_args: Option<String>,
}

fn dtype_of(td: &TypeDescriptor) -> DType {
    match td {
        TypeDescriptor::Float(_) => DType::Float,
        TypeDescriptor::Integer(_) => DType::Int,
        TypeDescriptor::Unsigned(hdf5::types::IntSize::U1) => DType::U8,
        TypeDescriptor::Unsigned(_) => DType::Int,
        TypeDescriptor::Boolean => DType::Bool,
        other => DType::Other(format!("{other:?}")),
    }
}

/// Sort key of a demo name: its number, then the name.
fn demo_order(name: &str) -> (u64, String) {
    let n = name
        .rsplit('_')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(u64::MAX);
    (n, name.to_string())
}

/// The number `N` of a demo named `demo_N`.
fn demo_number(name: &str) -> Option<i64> {
    name.strip_prefix("demo_").and_then(|d| d.parse().ok())
}

/// The numbers `N` of demos named `demo_N`, if every demo is named so
/// (no two share a number: [`Robomimic::open`] refuses that).
fn demo_numbers(demos: &[String]) -> Option<Vec<i64>> {
    demos.iter().map(|n| demo_number(n)).collect()
}

/// The names in `group`, sorted by name. HDF5's own listing order
/// (`member_names`) depends on how the group is stored (it changed with the
/// number of members in files gsr wrote), and the observation keys are
/// concatenated in this order, so it must not.
fn sorted_members(group: &hdf5::Group) -> hdf5::Result<Vec<String>> {
    group.member_names_by(hdf5::IndexType::Name, hdf5::IterationOrder::Increasing)
}

/// Reads a string attribute written by h5py (variable-length or fixed).
fn string_attr(loc: &hdf5::Location, name: &str) -> Option<String> {
    let attr = loc.attr(name).ok()?;
    if let Ok(s) = attr.read_scalar::<VarLenUnicode>() {
        return Some(s.as_str().to_string());
    }
    attr.read_scalar::<FixedAscii<1024>>()
        .ok()
        .map(|s| s.as_str().to_string())
}

/// A demo's `success` attribute in the encodings writers use: a bool, an
/// integer 0 / 1, a float 0.0 / 1.0, or the strings `true` / `false` (any
/// case, also `0` / `1`); absent gives `None`; anything else is refused.
fn success_attr(demo: &hdf5::Group) -> Result<Option<bool>, String> {
    let Ok(attr) = demo.attr("success") else {
        return Ok(None);
    };
    let unknown = |v: String| {
        Err(format!(
            "attribute success = {v} is not a boolean (true/false, 1/0)"
        ))
    };
    // One flag: a scalar or a single value (never the first of several).
    let values = attr.shape().iter().product::<usize>();
    if values != 1 {
        return unknown(format!("an array of {values} values"));
    }
    if let Ok(b) = attr.read_raw::<bool>() {
        return Ok(b.first().copied());
    }
    // Read as f64, so that 0.5 is not truncated to 0 on the way.
    if let Ok(x) = attr.read_raw::<f64>() {
        let x = x.first().copied().unwrap_or(f64::NAN);
        return crate::dataset::success_number(x)
            .map_or_else(|| unknown(x.to_string()), |b| Ok(Some(b)));
    }
    match string_attr(demo, "success") {
        Some(text) => crate::dataset::success_text(&text)
            .map_or_else(|| unknown(format!("'{text}'")), |b| Ok(Some(b))),
        None => unknown("of an unreadable type".into()),
    }
}

/// Reads a 1-D array of strings (robomimic `mask/<key>`: fixed-length bytes).
fn string_list(ds: &hdf5::Dataset) -> hdf5::Result<Vec<String>> {
    match ds.dtype()?.to_descriptor()? {
        TypeDescriptor::VarLenUnicode | TypeDescriptor::VarLenAscii => Ok(ds
            .read_raw::<VarLenUnicode>()?
            .iter()
            .map(|s| s.as_str().to_string())
            .collect()),
        _ => Ok(ds
            .read_raw::<FixedAscii<256>>()?
            .iter()
            .map(|s| s.as_str().to_string())
            .collect()),
    }
}

impl Robomimic {
    /// Opens `path` and lists its demos and keys (no array data is read).
    pub fn open(path: &Path) -> Result<Self, DataError> {
        let bad = |problem: String| DataError::Malformed {
            path: path.to_path_buf(),
            problem,
        };
        if !path.exists() {
            return Err(DataError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let file = hdf5::File::open(path).map_err(|e| DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("not a readable HDF5 file: {e}"),
        })?;
        let data = file
            .group("data")
            .map_err(|_| bad("no group 'data' (not a robomimic file)".into()))?;
        let mut demos = data
            .member_names()
            .map_err(|e| bad(format!("cannot list 'data': {e}")))?;
        demos.sort_by_key(|n| demo_order(n));
        if demos.is_empty() {
            return Err(bad("group 'data' has no demos".into()));
        }
        // The sidecar keys a demo by its number: two names of one number
        // (`demo_1`, `demo_01`) would make the keys ambiguous. Sorted by
        // number, such names are neighbours.
        if let Some(pair) = demos
            .windows(2)
            .find(|p| demo_number(&p[0]).is_some() && demo_number(&p[0]) == demo_number(&p[1]))
        {
            return Err(bad(format!(
                "data/{} and data/{} have the same demo number; the weights key demos by number, so rename one",
                pair[0], pair[1]
            )));
        }
        let mut episodes = Vec::with_capacity(demos.len());
        for name in &demos {
            let demo = data
                .group(name)
                .map_err(|_| bad(format!("data/{name} is not a group")))?;
            let actions = demo
                .dataset("actions")
                .map_err(|_| bad(format!("data/{name} has no 'actions'")))?;
            let frames = actions.shape().first().copied().unwrap_or(0);
            if let Ok(n) = demo
                .attr("num_samples")
                .and_then(|a| a.read_scalar::<i64>())
                && n as usize != frames
            {
                return Err(bad(format!(
                    "data/{name}: attribute num_samples = {n} but 'actions' has {frames} frames"
                )));
            }
            if !demo.link_exists("obs") {
                return Err(bad(format!("data/{name} has no 'obs' group")));
            }
            let success = success_attr(&demo).map_err(|e| bad(format!("data/{name}: {e}")))?;
            episodes.push(EpisodeInfo {
                name: name.clone(),
                frames,
                success,
                operator: string_attr(&demo, "operator"),
            });
        }
        let obs = data
            .group(&format!("{}/obs", demos[0]))
            .map_err(|e| bad(format!("data/{}/obs: {e}", demos[0])))?;
        let mut keys = Vec::new();
        for key in sorted_members(&obs).map_err(|e| bad(e.to_string()))? {
            let ds = obs
                .dataset(&key)
                .map_err(|_| bad(format!("data/{}/obs/{key} is not a dataset", demos[0])))?;
            let td = ds
                .dtype()
                .and_then(|t| t.to_descriptor())
                .map_err(|e| bad(format!("obs/{key}: {e}")))?;
            keys.push(KeyInfo {
                name: key,
                frame_shape: ds.shape().into_iter().skip(1).collect(),
                dtype: dtype_of(&td),
            });
        }
        Ok(Self {
            meta: SourceMeta {
                path: path.to_path_buf(),
                format: Format::Robomimic,
                episodes,
                keys,
            },
            env_args: string_attr(&data, "env_args"),
            numbers: demo_numbers(&demos),
            file_len: std::fs::metadata(path).map_or(u64::MAX, |m| m.len()),
            file,
            demos,
        })
    }

    /// Names of the filter keys under `mask/`.
    pub fn filter_keys(&self) -> Vec<String> {
        self.file
            .group("mask")
            .and_then(|m| sorted_members(&m))
            .unwrap_or_default()
    }

    /// Episode indices listed by `mask/<filter_key>`, in demo order.
    pub fn filter(&self, filter_key: &str) -> Result<Vec<usize>, DataError> {
        let available = self.filter_keys();
        if !available.iter().any(|k| k == filter_key) {
            return Err(DataError::Selection {
                path: self.meta.path.clone(),
                problem: format!(
                    "no filter key '{filter_key}' under mask/ (available: {})",
                    listed(&available, "none")
                ),
            });
        }
        let names = self
            .file
            .dataset(&format!("mask/{filter_key}"))
            .and_then(|ds| string_list(&ds))
            .map_err(|e| DataError::Malformed {
                path: self.meta.path.clone(),
                problem: format!("mask/{filter_key}: {e}"),
            })?;
        let mut picked = Vec::with_capacity(names.len());
        for name in &names {
            let e =
                self.demos
                    .iter()
                    .position(|d| d == name)
                    .ok_or_else(|| DataError::Malformed {
                        path: self.meta.path.clone(),
                        problem: format!("mask/{filter_key} lists '{name}', which is not a demo"),
                    })?;
            picked.push(e);
        }
        picked.sort_unstable();
        picked.dedup();
        Ok(picked)
    }

    fn read_2d(&self, episode: usize, rel: &str, label: &str) -> Result<Array2<f64>, DataError> {
        let info = &self.meta.episodes[episode];
        let full = format!("data/{}/{rel}", info.name);
        let ds = self.file.dataset(&full).map_err(|_| DataError::Malformed {
            path: self.meta.path.clone(),
            problem: format!("{} has no '{rel}'", info.name),
        })?;
        let shape = ds.shape();
        check_frames(
            &self.meta.path,
            label,
            info,
            shape.first().copied().unwrap_or(0),
        )?;
        crate::memory::check_fits(&self.meta.path, &full, &shape, 8)?;
        self.check_storage(&ds, &full, &shape)?;
        let a: ArrayD<f64> = ds.read_dyn::<f64>().map_err(|e| DataError::Malformed {
            path: self.meta.path.clone(),
            problem: format!("{full}: cannot read as numbers: {e}"),
        })?;
        let frames = info.frames;
        let width = a.len() / frames.max(1);
        Ok(a.into_shape_with_order((frames, width))
            .expect("row-major array reshapes"))
    }

    /// Refuses a dataset whose datatype is no number, or (contiguous) whose
    /// declared data does not lie inside the file: libhdf5 would read past
    /// its buffers on such a damaged file instead of reporting it.
    fn check_storage(
        &self,
        ds: &hdf5::Dataset,
        full: &str,
        shape: &[usize],
    ) -> Result<(), DataError> {
        let corrupt = |why: String| DataError::Corrupt {
            path: self.meta.path.clone(),
            reason: format!("{full}: {why} (the file is damaged)"),
        };
        // Numbers are 1 to 16 bytes; a larger element is a damaged datatype
        // (which libhdf5 1.10 reads past its buffers instead of refusing).
        let elem = ds
            .dtype()
            .map_err(|e| corrupt(format!("unreadable datatype: {e}")))?
            .size();
        if !(1..=16).contains(&elem) {
            return Err(corrupt(format!("its values are {elem} bytes each")));
        }
        let Some(offset) = ds.offset() else {
            return Ok(());
        };
        let declared = crate::memory::declared_bytes(shape, elem);
        let fits = declared.is_some_and(|d| {
            d <= ds.storage_size()
                && offset
                    .checked_add(d)
                    .is_some_and(|end| end <= self.file_len)
        });
        if fits {
            Ok(())
        } else {
            Err(corrupt(format!(
                "its shape {shape:?} does not match its stored data"
            )))
        }
    }

    /// Demo names in dataset order.
    pub fn demo_names(&self) -> &[String] {
        &self.demos
    }

    /// The per-frame `step_labels` of `episode` (`gsr gen`'s record of what
    /// each action was, as `gsr_env::StepLabel` codes), or `None` when the
    /// demo has none. A label array of the wrong length, or a value that is
    /// no byte, is an error naming the demo.
    pub fn step_labels(&self, episode: usize) -> Result<Option<Vec<u8>>, DataError> {
        let info = &self.meta.episodes[episode];
        if self
            .file
            .dataset(&format!("data/{}/step_labels", info.name))
            .is_err()
        {
            return Ok(None);
        }
        let codes = self.read_2d(episode, "step_labels", "step_labels")?;
        codes
            .iter()
            .map(|&c| {
                (c.fract() == 0.0 && (0.0..=255.0).contains(&c))
                    .then_some(c as u8)
                    .ok_or_else(|| DataError::Malformed {
                        path: self.meta.path.clone(),
                        problem: format!("{}/step_labels holds {c}, not a label code", info.name),
                    })
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}

impl DatasetSource for Robomimic {
    fn meta(&self) -> &SourceMeta {
        &self.meta
    }

    fn read_obs(&self, key: &str, episode: usize) -> Result<Array2<f64>, DataError> {
        self.read_2d(episode, &format!("obs/{key}"), key)
    }

    fn read_actions(&self, episode: usize) -> Result<Array2<f64>, DataError> {
        self.read_2d(episode, "actions", "actions")
    }

    /// Reads `obs/<key>` frame by frame (hyperslabs): only the wanted frames
    /// leave the file, whatever its chunking.
    fn read_images(
        &self,
        key: &str,
        episode: usize,
        frames: &[usize],
    ) -> Result<Array4<u8>, DataError> {
        let info = &self.meta.episodes[episode];
        let full = format!("data/{}/obs/{key}", info.name);
        let ds = self.file.dataset(&full).map_err(|_| DataError::Malformed {
            path: self.meta.path.clone(),
            problem: format!("{} has no 'obs/{key}'", info.name),
        })?;
        let shape = ds.shape();
        let mut out = image_buffer(&self.meta.path, &full, &shape, frames.len())?;
        check_frames(&self.meta.path, key, info, shape[0])?;
        self.check_storage(&ds, &full, &shape)?;
        check_frame_indices(&self.meta.path, &full, info, frames)?;
        for (i, &f) in frames.iter().enumerate() {
            let one: ndarray::Array3<f32> =
                ds.read_slice(ndarray::s![f, .., .., ..])
                    .map_err(|e| DataError::Malformed {
                        path: self.meta.path.clone(),
                        problem: format!("{full}: cannot read frame {f}: {e}"),
                    })?;
            out.slice_mut(ndarray::s![i, .., .., ..]).assign(&one);
        }
        image_frames(&self.meta.path, &full, out.view())
    }

    /// The sidecar's `episode_index` of a demo is its number `N` (`demo_N`),
    /// so a weight pairs with the demo robomimic names, whatever the mask's
    /// order; files whose demos are not all named `demo_<N>` number them by
    /// position instead.
    fn frame_origin(&self, episode: usize) -> (i64, i64) {
        let first: usize = self.episodes()[..episode].iter().map(|e| e.frames).sum();
        let index = self.numbers.as_ref().map_or(episode as i64, |n| n[episode]);
        (index, first as i64)
    }
}

/// Writes a scalar attribute `name` on `loc`.
fn write_attr<T: hdf5::H5Type>(loc: &hdf5::Location, name: &str, value: &T) -> Result<(), String> {
    loc.new_attr::<T>()
        .create(name)
        .and_then(|a| a.write_scalar(value))
        .map_err(|err| format!("attribute {name}: {err}"))
}

/// A string as HDF5 variable-length UTF-8 (what h5py writes for `str`).
fn text(s: &str) -> Result<VarLenUnicode, String> {
    s.parse()
        .map_err(|err| format!("{s:?} is not valid HDF5 text: {err:?}"))
}

/// One demo to write with [`write_robomimic`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DemoRecord {
    /// Observation keys, each `frames x width`.
    pub obs: Vec<(String, Array2<f32>)>,
    /// Camera frames, `obs/<key>`: `frames x H x W x 3` uint8, one frame per HDF5 chunk.
    pub images: Vec<(String, Array4<u8>)>,
    /// `frames x action_dim`.
    pub actions: Array2<f32>,
    /// Per-frame reward (robomimic's sparse success reward).
    pub rewards: Vec<f32>,
    /// Per-frame done flag.
    pub dones: Vec<i64>,
    /// Whether the demo ended in success (attribute `success`).
    pub success: bool,
    /// Who made it (attribute `operator`).
    pub operator: String,
    /// The seed of its initial state (attribute `seed`).
    pub seed: u64,
    /// What each action was (`step_labels`, `gsr_env::StepLabel` codes),
    /// when the operator recorded it.
    pub step_labels: Option<Vec<u8>>,
    /// The observation the last action led to. With it,
    /// [`write_robomimic`] also writes robomimic's `next_obs` (what each
    /// action led to: frame `t + 1`'s observation, this one after the
    /// last), which robomimic's trainer loads by default.
    pub final_obs: Option<FinalObs>,
}

/// One observation of every key and camera of a [`DemoRecord`], by name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FinalObs {
    /// Each observation key's values.
    pub obs: Vec<(String, Vec<f32>)>,
    /// Each camera's `H x W x 3` frame.
    pub images: Vec<(String, Array3<u8>)>,
}

/// Rows `1..` of `rows` (`frames x ...`) followed by `last` (`1 x ...`):
/// what each frame's action led to.
fn shifted<A: Clone, D: ndarray::RemoveAxis>(
    rows: &ndarray::Array<A, D>,
    last: ndarray::ArrayView<A, D>,
) -> Result<ndarray::Array<A, D>, String> {
    let tail = rows.slice_axis(ndarray::Axis(0), ndarray::Slice::from(1..));
    ndarray::concatenate(ndarray::Axis(0), &[tail, last])
        .map_err(|e| format!("the final observation's shape: {e}"))
}

/// Writes a robomimic HDF5 file atomically: `data/demo_<i>` for each record
/// (`obs/<key>`, `next_obs/<key>` where the record has its final
/// observation, `actions`, `rewards`, `dones`, `step_labels` when given,
/// attributes `num_samples`, `success`, `operator`, `seed`), `data`
/// attributes `total` and `env_args`,
/// and `mask/<name>` lists of demo names as fixed-length byte strings, as
/// robomimic's own scripts write them.
pub fn write_robomimic(
    path: &Path,
    demos: &[DemoRecord],
    masks: &[(String, Vec<usize>)],
    env_args: &str,
) -> Result<(), DataError> {
    gsr_atomic::write_atomically_at(path, |tmp| {
        let e = |err: hdf5::Error| err.to_string();
        let file = hdf5::File::create(tmp).map_err(e)?;
        let data = file.create_group("data").map_err(e)?;
        let total: i64 = demos.iter().map(|d| d.actions.nrows() as i64).sum();
        write_attr(&data, "total", &total)?;
        write_attr(&data, "env_args", &text(env_args)?)?;
        for (i, demo) in demos.iter().enumerate() {
            let g = data.create_group(&format!("demo_{i}")).map_err(e)?;
            let obs = g.create_group("obs").map_err(e)?;
            for (key, values) in &demo.obs {
                obs.new_dataset_builder()
                    .with_data(values)
                    .create(key.as_str())
                    .map_err(e)?;
            }
            for (key, frames) in &demo.images {
                let (_, h, w, c) = frames.dim();
                obs.new_dataset_builder()
                    .chunk((1, h.max(1), w.max(1), c.max(1)))
                    .with_data(frames)
                    .create(key.as_str())
                    .map_err(e)?;
            }
            if let Some(last) = &demo.final_obs {
                write_next_obs(&g, demo, last).map_err(|why| format!("demo_{i}: {why}"))?;
            }
            g.new_dataset_builder()
                .with_data(&demo.actions)
                .create("actions")
                .map_err(e)?;
            g.new_dataset_builder()
                .with_data(&demo.rewards)
                .create("rewards")
                .map_err(e)?;
            g.new_dataset_builder()
                .with_data(&demo.dones)
                .create("dones")
                .map_err(e)?;
            if let Some(labels) = &demo.step_labels {
                g.new_dataset_builder()
                    .with_data(labels)
                    .create("step_labels")
                    .map_err(e)?;
            }
            write_attr(&g, "num_samples", &(demo.actions.nrows() as i64))?;
            write_attr(&g, "success", &demo.success)?;
            write_attr(&g, "seed", &demo.seed)?;
            write_attr(&g, "operator", &text(&demo.operator)?)?;
        }
        let mask = file.create_group("mask").map_err(e)?;
        for (name, members) in masks {
            let names: Vec<String> = members.iter().map(|i| format!("demo_{i}")).collect();
            write_mask(&mask, name, &names)?;
        }
        file.close().map_err(e)
    })
    .map_err(DataError::from)
}

/// Writes demo group `g`'s `next_obs`: each key and camera of `demo`
/// shifted by one frame, ending with `last`'s.
fn write_next_obs(g: &hdf5::Group, demo: &DemoRecord, last: &FinalObs) -> Result<(), String> {
    let e = |err: hdf5::Error| err.to_string();
    fn named<'a, T>(items: &'a [(String, T)], key: &str) -> Result<&'a T, String> {
        items
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
            .ok_or_else(|| format!("the final observation has no '{key}'"))
    }
    let next = g.create_group("next_obs").map_err(e)?;
    for (key, values) in &demo.obs {
        let row = ndarray::ArrayView1::from(named(&last.obs, key)?);
        let rows = shifted(values, row.insert_axis(ndarray::Axis(0)))
            .map_err(|why| format!("'{key}': {why}"))?;
        next.new_dataset_builder()
            .with_data(&rows)
            .create(key.as_str())
            .map_err(e)?;
    }
    for (key, frames) in &demo.images {
        let frame = named(&last.images, key)?.view();
        let rows = shifted(frames, frame.insert_axis(ndarray::Axis(0)))
            .map_err(|why| format!("'{key}': {why}"))?;
        let (_, h, w, c) = frames.dim();
        next.new_dataset_builder()
            .chunk((1, h.max(1), w.max(1), c.max(1)))
            .with_data(&rows)
            .create(key.as_str())
            .map_err(e)?;
    }
    Ok(())
}

/// Writes `mask/<name>`: demo names as fixed-length byte strings, as
/// robomimic's scripts write them.
fn write_mask(mask: &hdf5::Group, name: &str, demos: &[String]) -> Result<(), String> {
    let names = demos
        .iter()
        .map(|d| FixedAscii::<64>::from_ascii(d).map_err(|e| format!("demo name {d:?}: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    mask.new_dataset_builder()
        .with_data(&names)
        .create(name)
        .map(|_| ())
        .map_err(|e| format!("mask/{name}: {e}"))
}

/// Stages filter keys `mask/<name>` listing demos by name for the robomimic
/// file at `path` (the file a link names): the keys are written into a copy
/// under `staging`'s replacement of the file, which replaces it only when
/// the staging commits, after every other output of the command. The
/// staging's lock is taken before the file is read, so two commands adding
/// keys to one file take turns and neither key is lost. A key that exists
/// already, or a demo the file does not have, is refused before anything
/// is written.
pub fn add_filter_keys(
    path: &Path,
    keys: &[(String, Vec<String>)],
    staging: &mut gsr_atomic::Staging,
) -> Result<(), DataError> {
    let out = staging.replacement_for(path)?;
    let existing = Robomimic::open(path)?;
    let refuse = |problem: String| DataError::Selection {
        path: path.to_path_buf(),
        problem,
    };
    for (name, demos) in keys {
        if name.is_empty() || name.contains('/') || name == "." || name == ".." {
            return Err(refuse(format!("{name:?} is not a filter key name")));
        }
        if existing.filter_keys().contains(name) {
            return Err(refuse(format!(
                "filter key mask/{name} exists already; choose another name"
            )));
        }
        if let Some(d) = demos.iter().find(|d| !existing.demos.contains(d)) {
            return Err(refuse(format!(
                "mask/{name} would list {d}, which is not a demo"
            )));
        }
    }
    drop(existing);
    let written = (|| {
        std::fs::copy(path, &out).map_err(|e| format!("copying the file: {e}"))?;
        let file = hdf5::File::open_rw(&out).map_err(|e| e.to_string())?;
        let mask = match file.group("mask") {
            Ok(m) => m,
            Err(_) => file.create_group("mask").map_err(|e| e.to_string())?,
        };
        for (name, demos) in keys {
            write_mask(&mask, name, demos)?;
        }
        file.close().map_err(|e| e.to_string())
    })();
    written.map_err(|reason| {
        DataError::from(gsr_atomic::WriteError {
            path: path.to_path_buf(),
            reason,
        })
    })
}
