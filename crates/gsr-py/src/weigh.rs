//! `gsr.weigh`: a weighting job run from Python through the same
//! [`gsr_pipeline::WeighJob::run`] as `gsr weight`, so one job gives the
//! same output bytes through either door.

use std::path::PathBuf;

use gsr_pipeline::{Stoppable, WeighJob};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::pipeline::{embed_cache, observer, py_to_json};
use crate::{interruptible, json_to_py, on_threads, value_error};

/// A job given as a dict of its fields or as a job file's path.
fn job_of(job: &Bound<'_, PyAny>) -> PyResult<WeighJob> {
    if job.cast::<PyDict>().is_ok() {
        // `WeighJob::run` validates it before any work.
        return serde_json::from_value(py_to_json(job)?)
            .map_err(|e| value_error(format!("job: {e}")));
    }
    let path: PathBuf = job
        .extract()
        .map_err(|_| value_error("job must be a dict or a job file's path"))?;
    WeighJob::from_file(&path).map_err(value_error)
}

/// Runs a weighting job (a dict with `data`, `features`, `params`, `search`
/// and `outputs`, as `gsr weight --print-config` prints it, or a job file)
/// and writes its outputs, every one or none. A `params` table takes gsr's
/// default for each key it leaves out but must name `failed`, `hindsight`
/// and `still` (a job of gsr 0.2 that left them out meant other values).
/// Embeddings of an encoder are
/// kept in the cache `gsr weight --encoder` uses (`cache_dir`, else its
/// default place); `cache=False` embeds again and keeps nothing. Releases
/// the GIL; Ctrl-C stops it within a second (nothing written). Returns a
/// dict: `report` (the run report), `params` (as run) and `features`
/// (what they are).
#[pyfunction]
#[pyo3(signature = (job, *, cache=true, cache_dir=None, progress=true, threads=None))]
fn weigh<'py>(
    py: Python<'py>,
    job: &Bound<'py, PyAny>,
    cache: bool,
    cache_dir: Option<PathBuf>,
    progress: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let job = job_of(job)?;
    let cache = embed_cache(cache, cache_dir);
    let shown = observer(progress);
    let weighed = interruptible(py, |stop| {
        let observer = Stoppable {
            inner: shown.as_ref(),
            stop,
        };
        on_threads(threads, || job.run(cache.as_ref(), &observer))?.map_err(value_error)
    })?;
    let dict = PyDict::new(py);
    let report = serde_json::to_string(&weighed.output.report).map_err(value_error)?;
    let params = serde_json::to_string(&weighed.params).map_err(value_error)?;
    dict.set_item("report", json_to_py(py, &report)?)?;
    dict.set_item("params", json_to_py(py, &params)?)?;
    dict.set_item("features", weighed.description)?;
    Ok(dict)
}

/// Adds `weigh`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(weigh, m)?)
}
