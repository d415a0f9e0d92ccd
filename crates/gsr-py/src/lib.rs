//! The `gsr` Python module: GSR weights from a numpy array in one call,
//! datasets read as the command line reads them, weights written as
//! sidecars, and `gsr train` checkpoints acting inside any Python simulator.
//!
//! Every function raises `ValueError` with the message the command line
//! prints for the same problem; the weighting releases the GIL.
//!
//! [`policy`] holds the checkpoint's Python face, [`pipeline`] the training
//! jobs, evaluations, subsets and results shared with the command line.

mod distributed;
mod envs;
mod pipeline;
mod policy;
mod protocol;
mod sidecar;
mod weigh;

use std::path::PathBuf;

use gsr_core::{Episodes, Features, GsrParams, NeighbourSearch, Normalize, Setting};
use gsr_data::dataset::FrameIds;
use gsr_data::features::ColumnScaling;
use gsr_data::open::{LoadOptions, load};
use gsr_data::{FeatureArray, FeatureNorm, Format};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The GSR parameters' defaults (`GsrParams::default()`, the one place
/// they are written), as a dict.
#[pyfunction]
fn default_params(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let text = serde_json::to_string(&GsrParams::default()).map_err(value_error)?;
    json_to_py(py, &text)
}

/// The paper-exact parameters (`GsrParams::paper()`: alpha 1, beta2 1,
/// failed episodes valued by the graph, no hindsight, no still frames), as a
/// dict: the definition's weights, and the base the simulator suites name
/// settings by. `still` is there as `None`, so `compute_weights(**it)` does
/// not take the default threshold.
#[pyfunction]
fn paper_params(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let text = serde_json::to_string(&GsrParams::paper()).map_err(value_error)?;
    let params = json_to_py(py, &text)?;
    params.set_item("still", py.None())?;
    Ok(params)
}

/// Turns any displayable error into a Python `ValueError`.
pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(gsr_core::error::one_line(&e.to_string()))
}

/// Parses JSON text into Python objects (report dictionaries).
pub(crate) fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// The features as a zero-copy view: float32 or float64, any memory order.
pub(crate) enum FeatureInput<'py> {
    F32(PyReadonlyArray2<'py, f32>),
    F64(PyReadonlyArray2<'py, f64>),
}

impl<'py> FeatureInput<'py> {
    /// float32 and float64 arrays are used in place; a float16 one is
    /// widened to a float32 copy (exactly, as `gsr weight` reads float16).
    pub(crate) fn extract(obj: &Bound<'py, PyAny>) -> PyResult<Self> {
        if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, f32>>() {
            return Ok(Self::F32(a));
        }
        if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, f64>>() {
            return Ok(Self::F64(a));
        }
        if obj.extract::<PyReadonlyArray2<'py, half::f16>>().is_ok() {
            let widened = obj.call_method1("astype", ("float32",))?;
            return Ok(Self::F32(widened.extract()?));
        }
        Err(PyTypeError::new_err(
            "features must be a 2-D numpy array of float16, float32 or float64 (frames x D)",
        ))
    }

    pub(crate) fn view(&self) -> Features<'_> {
        match self {
            Self::F32(a) => Features::F32(a.as_array()),
            Self::F64(a) => Features::F64(a.as_array()),
        }
    }
}

/// Per-episode success flags as Python gives them: None (all succeeded),
/// or a list or 1-D array of booleans or of 0/1 integers, as `.npz` files
/// store them.
pub(crate) fn success_flags(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<bool>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    if let Ok(flags) = obj.extract::<Vec<bool>>() {
        return Ok(Some(flags));
    }
    let refused = || {
        PyTypeError::new_err(
            "success must be a list or 1-D array of booleans (or 0/1), one per episode",
        )
    };
    let values = int_vector(obj, "success").map_err(|_| refused())?;
    gsr_data::dataset::zero_one_flags(&values)
        .map(Some)
        .map_err(|e| value_error(format!("success {e}")))
}

/// A 1-D int64 array or any sequence of ints (`what` names it in errors).
pub(crate) fn int_vector(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<i64>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray1<'_, i64>>() {
        return Ok(a.as_array().to_vec());
    }
    obj.extract::<Vec<i64>>().map_err(|_| {
        PyTypeError::new_err(format!("{what} must be a 1-D array or list of integers"))
    })
}

fn normalize_mode(name: &str) -> PyResult<Normalize> {
    match name {
        "none" => Ok(Normalize::None),
        "mean1" => Ok(Normalize::Mean1),
        other => Err(value_error(format!(
            "normalize '{other}' is not 'none' or 'mean1'"
        ))),
    }
}

/// A [`gsr_core::Progress`] that reports a cancellation request.
struct Interrupt(std::sync::atomic::AtomicBool);

impl gsr_core::Progress for Interrupt {
    fn cancelled(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Runs `work` with the GIL released on a thread of its own, while this
/// (the interpreter's) thread looks for signals every 50 ms: Ctrl-C cancels
/// the work between blocks and raises `KeyboardInterrupt` within a second.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(&dyn gsr_core::Progress) -> PyResult<T> + Send,
) -> PyResult<T> {
    let flag = Interrupt(std::sync::atomic::AtomicBool::new(false));
    let (result, signal) = py.detach(|| {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| work(&flag));
            let mut signal = None;
            while !worker.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(50));
                if signal.is_none()
                    && let Err(e) = Python::attach(|py| py.check_signals())
                {
                    flag.0.store(true, std::sync::atomic::Ordering::Relaxed);
                    signal = Some(e);
                }
            }
            (worker.join(), signal)
        })
    });
    if let Some(e) = signal {
        return Err(e);
    }
    result.unwrap_or_else(|_| Err(value_error("the worker thread failed")))
}

/// Runs `work` on `threads` worker threads (all cores when `None`).
pub(crate) fn on_threads<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    match threads {
        None => Ok(work()),
        Some(0) => Err(value_error("threads must be at least 1")),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(work))
            .map_err(value_error),
    }
}

/// `alpha` or `beta2` as Python gives it: a number, or the string `"auto"`;
/// `still`: a number, or `"off"` (the word a sidecar's parameters use).
#[derive(FromPyObject)]
enum SettingArg {
    Number(f64),
    Word(String),
}

impl SettingArg {
    /// The default of `alpha=`, `GsrParams::default()`'s.
    fn alpha() -> Self {
        Self::of(GsrParams::default().alpha)
    }

    /// The default of `beta2=`, `GsrParams::default()`'s.
    fn beta2() -> Self {
        Self::of(GsrParams::default().beta2)
    }

    fn of(setting: Setting) -> Self {
        match setting {
            Setting::Value(v) => Self::Number(v),
            Setting::Auto => Self::Word("auto".to_string()),
        }
    }

    /// The threshold of `still=`, `None` for `"off"`, or a `ValueError`.
    fn still(&self) -> PyResult<Option<f64>> {
        match self {
            SettingArg::Number(q) => Ok(Some(*q)),
            SettingArg::Word(w) => {
                gsr_core::parse_still(w).map_err(|e| PyValueError::new_err(format!("still: {e}")))
            }
        }
    }

    /// The setting, or a `ValueError` naming the keyword `name`.
    fn setting(&self, name: &str) -> PyResult<Setting> {
        match self {
            SettingArg::Number(a) => Ok(Setting::Value(*a)),
            SettingArg::Word(w) => w
                .parse()
                .map_err(|e: String| PyValueError::new_err(format!("{name}: {e}"))),
        }
    }
}

/// The GSR parameters from the keywords `compute_weights` and `rank_demos` share.
#[allow(clippy::too_many_arguments)]
fn gsr_params(
    stride: usize,
    tol_neighbors: usize,
    neighbors: usize,
    alpha: &SettingArg,
    beta1: f64,
    beta2: &SettingArg,
    max_aug_degree: Option<usize>,
    knn: &str,
    failed: &str,
    hindsight: f64,
    auto_share: Option<f64>,
    still: Option<&SettingArg>,
) -> PyResult<GsrParams> {
    Ok(GsrParams {
        hindsight,
        auto_share,
        still: still.map(SettingArg::still).transpose()?.flatten(),
        failed: failed
            .parse()
            .map_err(|e: String| PyValueError::new_err(format!("failed: {e}")))?,
        stride,
        tol_neighbors,
        neighbors,
        alpha: alpha.setting("alpha")?,
        beta1,
        beta2: beta2.setting("beta2")?,
        max_aug_degree,
        knn: knn
            .parse()
            .map_err(|e: String| PyValueError::new_err(format!("knn: {e}")))?,
        ..GsrParams::default()
    })
}

/// One GSR run on Python input, interruptible, with its episodes: fresh, or
/// continuing the search `start` (`gsr weight --update-search`, or a
/// distributed pass 1); the search is saved to `save` when given, and the
/// rescan of overflowing edge balls runs through `scan` when given.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gsr_run(
    py: Python<'_>,
    features: &Bound<'_, PyAny>,
    episode_ends: &Bound<'_, PyAny>,
    success: Option<Vec<bool>>,
    params: &GsrParams,
    threads: Option<usize>,
    start: Option<&gsr_core::SavedSearch>,
    save: Option<&std::path::Path>,
    scan: Option<&dyn gsr_core::OverflowScan>,
) -> PyResult<(gsr_core::GsrOutput, Episodes)> {
    use gsr_data::npz::saved_search::write_saved_search;
    let input = FeatureInput::extract(features)?;
    let ends = int_vector(episode_ends, "episode_ends")?;
    let view = input.view();
    let episodes = Episodes::new(&ends, view.frames(), success.as_deref()).map_err(value_error)?;
    let out = interruptible(py, |progress| {
        on_threads(threads, || -> Result<_, String> {
            let (out, kept) = NeighbourSearch::weigh(
                view,
                &episodes,
                params,
                start,
                save.is_some(),
                scan,
                progress,
            )
            .map_err(|e| e.to_string())?;
            if let (Some(path), Some(kept)) = (save, kept) {
                write_saved_search(path, &kept, None).map_err(|e| e.to_string())?;
            }
            Ok(out)
        })
    })?
    .map_err(value_error)?;
    for warning in out.report.warnings() {
        let text = std::ffi::CString::new(warning).map_err(value_error)?;
        PyErr::warn(
            py,
            &py.get_type::<pyo3::exceptions::PyUserWarning>(),
            &text,
            1,
        )?;
    }
    Ok((out, episodes))
}

/// The run report as a dict, with the weights (after `normalize`) as f32.
pub(crate) fn weights_and_report<'py>(
    py: Python<'py>,
    mut out: gsr_core::GsrOutput,
    normalize: &str,
) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyAny>)> {
    out.normalize(normalize_mode(normalize)?);
    let report = serde_json::to_string(&out.report).map_err(value_error)?;
    Ok((
        out.frame_weights_f32().into_pyarray(py),
        json_to_py(py, &report)?,
    ))
}

/// The episodes ranked by their GSR weights, best first (`gsr rank`): one
/// dict per episode with `episode`, `frames`, `success`, `mean_weight`,
/// `rejected_share` (frames below 0.1), `own_steps`, `start_distance`
/// (fewest vertex steps to a successful demo's end from its start; None:
/// unreachable), `lag_share`, `stalled_share` and `stalls` (frame ranges
/// within the episode where it made no progress toward the goal).
#[pyfunction]
// The text signature spells alpha's and beta2's defaults (a number or
// "auto" takes an enum, whose default Python would show as `...`); a test
// checks it against `default_params()`.
#[pyo3(
    signature = (
        features, episode_ends, success=None, *, stride=5, tol_neighbors=10, neighbors=16,
        alpha=SettingArg::alpha(), beta1=2.0, beta2=SettingArg::beta2(), max_aug_degree=None, knn="exact",
        failed="exclude", hindsight=0.5, auto_share=None, still=Some(SettingArg::Number(gsr_core::DEFAULT_STILL)), threads=None
    ),
    text_signature = "(features, episode_ends, success=None, *, stride=5, tol_neighbors=10, \
        neighbors=16, alpha=0.5, beta1=2.0, beta2='auto', max_aug_degree=None, knn='exact', \
        failed='exclude', hindsight=0.5, auto_share=None, still=0.25, threads=None)"
)]
#[allow(clippy::too_many_arguments)]
fn rank_demos<'py>(
    py: Python<'py>,
    features: &Bound<'py, PyAny>,
    episode_ends: &Bound<'py, PyAny>,
    success: Option<&Bound<'py, PyAny>>,
    stride: usize,
    tol_neighbors: usize,
    neighbors: usize,
    alpha: SettingArg,
    beta1: f64,
    beta2: SettingArg,
    max_aug_degree: Option<usize>,
    knn: &str,
    failed: &str,
    hindsight: f64,
    auto_share: Option<f64>,
    still: Option<SettingArg>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let params = gsr_params(
        stride,
        tol_neighbors,
        neighbors,
        &alpha,
        beta1,
        &beta2,
        max_aug_degree,
        knn,
        failed,
        hindsight,
        auto_share,
        still.as_ref(),
    )?;
    let (out, episodes) = gsr_run(
        py,
        features,
        episode_ends,
        success_flags(success)?,
        &params,
        threads,
        None,
        None,
        None,
    )?;
    let ranks = gsr_core::rank_demos(&out, &episodes);
    json_to_py(py, &serde_json::to_string(&ranks).map_err(value_error)?)
}

/// GSR weights of every frame (docs/definition.md; paper Algorithm 1).
///
/// Returns `(weights, report)`: float32 weights in frame order and the run
/// report as a dict. `features` is `frames x D` (float32 or float64, C or
/// Fortran order, used without copying); `episode_ends` are cumulative
/// exclusive ends; `success` flags each episode (default: all succeeded).
/// `save_search` writes the neighbour search to a file that a later call with
/// more episodes continues from (`update_search`), as `gsr weight
/// --save-search` / `--update-search`. `edges` is `gsr weight --edges`
/// (`auto`, `listed`, `layered`: the same weights); `memory` a budget in GB
/// as `gsr weight --memory` (default: what is available), set for the
/// process while the call runs.
#[pyfunction(name = "compute_weights")]
#[pyo3(
    signature = (
        features, episode_ends, success=None, *, stride=5, tol_neighbors=10, neighbors=16,
        alpha=SettingArg::alpha(), beta1=2.0, beta2=SettingArg::beta2(), max_aug_degree=None, knn="exact",
        failed="exclude", hindsight=0.5, auto_share=None, still=Some(SettingArg::Number(gsr_core::DEFAULT_STILL)), normalize="none", threads=None, save_search=None,
        update_search=None,
        edges="auto", memory=None
    ),
    text_signature = "(features, episode_ends, success=None, *, stride=5, tol_neighbors=10, \
        neighbors=16, alpha=0.5, beta1=2.0, beta2='auto', max_aug_degree=None, knn='exact', \
        failed='exclude', hindsight=0.5, auto_share=None, still=0.25, normalize='none', threads=None, save_search=None, \
        update_search=None, \
        edges='auto', memory=None)"
)]
#[allow(clippy::too_many_arguments)]
fn compute_weights_py<'py>(
    py: Python<'py>,
    features: &Bound<'py, PyAny>,
    episode_ends: &Bound<'py, PyAny>,
    success: Option<&Bound<'py, PyAny>>,
    stride: usize,
    tol_neighbors: usize,
    neighbors: usize,
    alpha: SettingArg,
    beta1: f64,
    beta2: SettingArg,
    max_aug_degree: Option<usize>,
    knn: &str,
    failed: &str,
    hindsight: f64,
    auto_share: Option<f64>,
    still: Option<SettingArg>,
    normalize: &str,
    threads: Option<usize>,
    save_search: Option<PathBuf>,
    update_search: Option<PathBuf>,
    edges: &str,
    memory: Option<f64>,
) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyAny>)> {
    // A bad name fails before the run, not after it.
    normalize_mode(normalize)?;
    if memory.is_some_and(|gb| !(gb.is_finite() && gb > 0.0)) {
        return Err(value_error(format!(
            "memory: {} is not a number of GB above 0",
            memory.unwrap_or_default()
        )));
    }
    let mut params = gsr_params(
        stride,
        tol_neighbors,
        neighbors,
        &alpha,
        beta1,
        &beta2,
        max_aug_degree,
        knn,
        failed,
        hindsight,
        auto_share,
        still.as_ref(),
    )?;
    params.edges = edges
        .parse()
        .map_err(|e: String| PyValueError::new_err(format!("edges: {e}")))?;
    let start = update_search
        .as_deref()
        .map(|p| py.detach(|| gsr_data::npz::saved_search::read_saved_search(p)))
        .transpose()
        .map_err(value_error)?
        .map(|file| file.search);
    gsr_core::memory::set_budget(memory.map(|gb| (gb * 1e9) as u64));
    let run = gsr_run(
        py,
        features,
        episode_ends,
        success_flags(success)?,
        &params,
        threads,
        start.as_ref(),
        save_search.as_deref(),
        None,
    );
    gsr_core::memory::set_budget(None);
    weights_and_report(py, run?.0, normalize)
}

/// The column statistics of a `load_dataset` dict's `feature_statistics`.
fn scaling_from_py(stats: &Bound<'_, PyDict>) -> PyResult<ColumnScaling> {
    let item = |key: &str| {
        stats.get_item(key)?.ok_or_else(|| {
            value_error(format!(
                "feature_statistics has no '{key}' (pass load_dataset's feature_statistics)"
            ))
        })
    };
    let norm = match item("norm")?.extract::<String>()?.parse::<FeatureNorm>() {
        Ok(norm) if norm != FeatureNorm::None => norm,
        _ => {
            return Err(value_error(
                "feature_statistics['norm'] is not zscore or minmax",
            ));
        }
    };
    let shift: Vec<f64> = item("shift")?.extract()?;
    let scale: Vec<f64> = item("scale")?.extract()?;
    if shift.len() != scale.len() {
        return Err(value_error(format!(
            "feature_statistics: {} shifts and {} scales",
            shift.len(),
            scale.len()
        )));
    }
    Ok(ColumnScaling { norm, shift, scale })
}

/// Reads a dataset as `gsr weight` does and returns a dict: `features`
/// (frames x D), `episode_ends`, `success`, the frame identities `index`,
/// `episode_index`, `frame_index` (for `write_weights`), `episode_names`,
/// `description` and `feature_statistics` (the column normalisation's
/// `norm`, `shift` and `scale`; None when the features are as stored).
/// `feature_statistics` given: normalise with them instead of the dataset's
/// own, so episodes added later keep the earlier episodes' features (for
/// `compute_weights(update_search=...)`).
#[pyfunction]
#[pyo3(signature = (path, obs_keys=None, filter_key=None, *, feature_norm=None, format=None, keep_quat_sign=false, feature_statistics=None))]
#[allow(clippy::too_many_arguments)]
fn load_dataset<'py>(
    py: Python<'py>,
    path: PathBuf,
    obs_keys: Option<Vec<String>>,
    filter_key: Option<String>,
    feature_norm: Option<&str>,
    format: Option<&str>,
    keep_quat_sign: bool,
    feature_statistics: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let feature_scaling = feature_statistics.map(scaling_from_py).transpose()?;
    let feature_norm = feature_norm
        .map(|n| n.parse::<FeatureNorm>())
        .transpose()
        .map_err(|e| value_error(format!("feature_norm {e}")))?;
    let format = format_arg(format)?;
    let options = LoadOptions {
        dataset: path,
        format,
        obs_keys,
        feature_norm,
        keep_quat_sign,
        filter_key,
        feature_scaling,
    };
    let data = py.detach(|| load(&options)).map_err(value_error)?;
    let names = data.episode_names();
    let eps = &data.episodes;
    let out = PyDict::new(py);
    match data.features {
        FeatureArray::F32(a) => out.set_item("features", a.into_pyarray(py))?,
        FeatureArray::F64(a) => out.set_item("features", a.into_pyarray(py))?,
    }
    let ends: Vec<i64> = (0..eps.len())
        .map(|e| eps.frame_range(e).end as i64)
        .collect();
    out.set_item("episode_ends", ends.into_pyarray(py))?;
    let success: Vec<bool> = (0..eps.len()).map(|e| eps.success(e)).collect();
    out.set_item("success", success.into_pyarray(py))?;
    set_frame_ids(&out, data.frame_ids)?;
    out.set_item("episode_names", PyList::new(py, names)?)?;
    out.set_item("description", data.description)?;
    let stats = match data.scaling {
        None => None,
        Some(sc) => {
            let d = PyDict::new(py);
            d.set_item("norm", sc.norm.name())?;
            d.set_item("shift", sc.shift.into_pyarray(py))?;
            d.set_item("scale", sc.scale.into_pyarray(py))?;
            Some(d)
        }
    };
    out.set_item("feature_statistics", stats)?;
    Ok(out)
}

/// A dataset format by its name (`None`: detected from the path).
fn format_arg(format: Option<&str>) -> PyResult<Option<Format>> {
    format
        .map(|f| match f {
            "robomimic" => Ok(Format::Robomimic),
            "lerobot" => Ok(Format::Lerobot),
            "zarr" => Ok(Format::Zarr),
            "npz" => Ok(Format::Npz),
            "rlds" => Ok(Format::Rlds),
            other => Err(value_error(format!(
                "format '{other}' is not robomimic, lerobot, zarr, npz or rlds"
            ))),
        })
        .transpose()
}

/// The frame identities `load_dataset` gives (`index`, `episode_index`,
/// `frame_index`, int64 arrays), from the episode layout alone: no feature
/// is read, so it is quick on datasets of any size and works for
/// camera-only ones.
#[pyfunction]
#[pyo3(signature = (path, filter_key=None, *, format=None))]
fn frame_ids<'py>(
    py: Python<'py>,
    path: PathBuf,
    filter_key: Option<String>,
    format: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let format = format_arg(format)?;
    let ids = py
        .detach(|| gsr_data::open::frame_ids(&path, format, filter_key.as_deref()))
        .map_err(value_error)?;
    let out = PyDict::new(py);
    set_frame_ids(&out, ids)?;
    Ok(out)
}

/// `index`, `episode_index` and `frame_index` of `ids` into `out`.
fn set_frame_ids(out: &Bound<'_, PyDict>, ids: gsr_data::dataset::FrameIds) -> PyResult<()> {
    let py = out.py();
    out.set_item("index", ids.index.into_pyarray(py))?;
    out.set_item("episode_index", ids.episode_index.into_pyarray(py))?;
    out.set_item("frame_index", ids.frame_index.into_pyarray(py))
}

/// A 1-D int64 entry of a `load_dataset` dict.
fn id_column(dataset: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<i64>> {
    let item = dataset
        .get_item(key)?
        .ok_or_else(|| value_error(format!("dataset has no '{key}' (pass load_dataset's dict)")))?;
    int_vector(&item, &format!("dataset['{key}']"))
}

/// Writes weights atomically: `.npy` (float32, frame order) or the
/// `.parquet` sidecar (`index, episode_index, frame_index, weight`). The
/// parquet form needs the frames' identities: `dataset` (the dict from
/// `load_dataset`) or `episode_ends` (consecutive frames). The footer
/// holds what `gsr weight` writes there: `params` (a dict of GSR
/// parameters, completed with the defaults and checked), `report` (the
/// report `compute_weights` returned) and the dataset's feature
/// description.
#[pyfunction]
#[pyo3(signature = (path, weights, dataset=None, *, episode_ends=None, report=None, params=None))]
fn write_weights(
    py: Python<'_>,
    path: PathBuf,
    weights: Vec<f32>,
    dataset: Option<&Bound<'_, PyDict>>,
    episode_ends: Option<&Bound<'_, PyAny>>,
    report: Option<&Bound<'_, PyAny>>,
    params: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    use gsr_data::weights::{self, WeightsFormat};
    let format = WeightsFormat::from_path(&path).map_err(value_error)?;
    if format == WeightsFormat::Npy {
        return py
            .detach(|| weights::write_npy(&path, &weights))
            .map_err(value_error);
    }
    let ids = match (dataset, episode_ends) {
        (Some(d), _) => FrameIds {
            index: id_column(d, "index")?,
            episode_index: id_column(d, "episode_index")?,
            frame_index: id_column(d, "frame_index")?,
        },
        (None, Some(ends)) => FrameIds::consecutive(&int_vector(ends, "episode_ends")?),
        (None, None) => {
            return Err(value_error(
                "a .parquet sidecar needs the frames' identities: pass dataset= (from load_dataset) or episode_ends=",
            ));
        }
    };
    if ids.index.len() != weights.len() {
        return Err(value_error(format!(
            "{} weights for {} frames",
            weights.len(),
            ids.index.len()
        )));
    }
    let json = py.import("json")?;
    let text =
        |v: &Bound<'_, PyAny>| -> PyResult<String> { json.call_method1("dumps", (v,))?.extract() };
    let meta = weights::SidecarMeta {
        params: params
            .map(|p| -> PyResult<GsrParams> {
                let mut full = serde_json::to_value(GsrParams::default()).map_err(value_error)?;
                let given: serde_json::Value =
                    serde_json::from_str(&text(p)?).map_err(value_error)?;
                let serde_json::Value::Object(given) = given else {
                    return Err(value_error("params: a dict of GSR parameters"));
                };
                full.as_object_mut()
                    .expect("parameters serialise to an object")
                    .extend(given);
                let p: GsrParams = serde_json::from_value(full)
                    .map_err(|e| value_error(format!("params: {e}")))?;
                p.validate()
                    .map_err(|e| value_error(format!("params: {e}")))?;
                Ok(p)
            })
            .transpose()?,
        report: report
            .map(|r| -> PyResult<serde_json::Value> {
                let value: serde_json::Value =
                    serde_json::from_str(&text(r)?).map_err(value_error)?;
                serde_json::from_value::<gsr_core::Report>(value.clone())
                    .map_err(|e| value_error(format!("report: not a GSR report ({e})")))?;
                Ok(value)
            })
            .transpose()?,
        features: dataset
            .and_then(|d| d.get_item("description").ok().flatten())
            .map(|d| d.extract::<String>())
            .transpose()?,
    };
    py.detach(|| weights::write_parquet(&path, &weights, &ids, &meta))
        .map_err(value_error)
}

/// The compiled part of the `gsr` package.
#[pymodule]
fn _gsr(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(compute_weights_py, m)?)?;
    m.add_function(wrap_pyfunction!(rank_demos, m)?)?;
    m.add_function(wrap_pyfunction!(load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(frame_ids, m)?)?;
    m.add_function(wrap_pyfunction!(write_weights, m)?)?;
    m.add_function(wrap_pyfunction!(default_params, m)?)?;
    m.add_function(wrap_pyfunction!(paper_params, m)?)?;
    m.add_class::<policy::Policy>()?;
    pipeline::register(m)?;
    protocol::register(m)?;
    distributed::register(m)?;
    weigh::register(m)?;
    envs::register(m)?;
    sidecar::register(m)?;
    let build = gsr_env::provenance::Build::from_compile_time(
        env!("CARGO_PKG_VERSION"),
        option_env!("GSR_GIT_COMMIT"),
        option_env!("GSR_GIT_DIRTY"),
    );
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The build as `gsr --version` describes it, and as a dict.
    m.add("build_info", build.describe())?;
    gsr_env::provenance::set_build(build);
    Ok(())
}
