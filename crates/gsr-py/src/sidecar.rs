//! `gsr.read_weights`: a weights sidecar read back by the same checked
//! reader `gsr train --weights` uses, for the lookups of `gsr.torch`.

use std::path::PathBuf;

use gsr_data::weights::{FEATURES_KEY, PARAMS_KEY, REPORT_KEY, read_sidecar};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{json_to_py, value_error};

/// Reads a `.parquet` weights sidecar (as `gsr weight` or `write_weights`
/// write it), checked: one finite, non-negative weight per frame. Returns a
/// dict of numpy arrays `episode_index`, `frame_index` (int64), `weight`
/// (float32) and `index` (int64, or None for a table without it), and what
/// the footer records: `params` and `report` (dicts) and `features` (str),
/// each None where the writer did not record it.
#[pyfunction]
fn read_weights(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let table = py.detach(|| read_sidecar(&path)).map_err(value_error)?;
    let footer = |key: &str| {
        table
            .footer
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    };
    let dict = PyDict::new(py);
    for key in [PARAMS_KEY, REPORT_KEY] {
        let value = footer(key)
            .map(|text| json_to_py(py, text))
            .transpose()
            .map_err(|e| value_error(format!("{}: footer {key}: {e}", path.display())))?;
        dict.set_item(key.trim_start_matches("gsr."), value)?;
    }
    dict.set_item("features", footer(FEATURES_KEY))?;
    dict.set_item("index", table.index.map(|i| i.into_pyarray(py)))?;
    dict.set_item("episode_index", table.episode_index.into_pyarray(py))?;
    dict.set_item("frame_index", table.frame_index.into_pyarray(py))?;
    dict.set_item("weight", table.weight.into_pyarray(py))?;
    Ok(dict)
}

/// Adds `read_weights`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_weights, m)?)
}
