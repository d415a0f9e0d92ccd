//! The Rust side of `gsr.distributed`: the driver's split search
//! ([`gsr_core::SplitSearch`]) and the workers' kernel
//! ([`gsr_core::tile_lists`]), with blocks and lists as numpy arrays so Ray
//! can move them through its object store.

use gsr_core::{
    GsrError, GsrParams, ListBlock, OverflowRows, OverflowScan, ScreenBlock, SplitSearch,
};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::{FeatureInput, gsr_run, int_vector, on_threads, value_error, weights_and_report};

/// A block of screening rows as a task receives it: `(first, rows, sq_norms)`.
type PyBlock<'py> = (
    usize,
    PyReadonlyArray2<'py, f32>,
    PyReadonlyArray1<'py, f32>,
);

/// A block of screening rows as the driver hands it out.
type PyBlockOut<'py> = (usize, Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>);

/// Candidate lists as numpy: `(first, lens, keys, idx)`, `keys`/`idx` `n x cap`.
type PyLists<'py> = (
    usize,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<u32>>,
);

/// The same lists as the driver reads them back.
type PyListsIn<'py> = (
    usize,
    PyReadonlyArray1<'py, u32>,
    PyReadonlyArray2<'py, f32>,
    PyReadonlyArray2<'py, u32>,
);

fn lists_to_py(py: Python<'_>, l: ListBlock) -> PyResult<PyLists<'_>> {
    let n = l.lens.len();
    let shape = |v: Vec<f32>| numpy::ndarray::Array2::from_shape_vec((n, l.cap), v);
    let keys = shape(l.keys).map_err(value_error)?;
    let idx = numpy::ndarray::Array2::from_shape_vec((n, l.cap), l.idx).map_err(value_error)?;
    Ok((
        l.first,
        l.lens.into_pyarray(py),
        keys.into_pyarray(py),
        idx.into_pyarray(py),
    ))
}

fn lists_from_py(l: &PyListsIn<'_>) -> PyResult<ListBlock> {
    let (first, lens, keys, idx) = l;
    let keys = keys.as_array();
    if keys.dim() != idx.as_array().dim() {
        return Err(value_error("lists: keys and idx have different shapes"));
    }
    Ok(ListBlock {
        first: *first,
        cap: keys.ncols(),
        lens: lens.as_array().to_vec(),
        keys: keys.iter().copied().collect(),
        idx: idx.as_array().iter().copied().collect(),
    })
}

fn block_view<'a>(b: &'a PyBlock<'_>) -> PyResult<ScreenBlock<'a>> {
    let (first, rows, sq) = b;
    Ok(ScreenBlock {
        first: *first,
        rows: rows
            .as_slice()
            .map_err(|_| value_error("a block's rows must be C-contiguous float32"))?,
        sq_norms: sq
            .as_slice()
            .map_err(|_| value_error("a block's norms must be contiguous float32"))?,
    })
}

/// A worker's task: the candidate lists of block `a` against block `b`
/// (both ways; `b=None`: the pairs within `a`), `cap` per vertex, on
/// `threads` threads (default 1, one task per Ray CPU). Returns the lists of
/// `a` and those of `b` (None when `b` is None).
#[pyfunction]
#[pyo3(signature = (a, b, cap, threads=1))]
fn tile_lists<'py>(
    py: Python<'py>,
    a: PyBlock<'py>,
    b: Option<PyBlock<'py>>,
    cap: usize,
    threads: usize,
) -> PyResult<(PyLists<'py>, Option<PyLists<'py>>)> {
    let va = block_view(&a)?;
    let vb = b.as_ref().map(block_view).transpose()?;
    let (la, lb) = py
        .detach(|| {
            on_threads(Some(threads), || {
                gsr_core::tile_lists(&va, vb.as_ref(), cap)
            })
        })?
        .map_err(value_error)?;
    Ok((
        lists_to_py(py, la)?,
        lb.map(|l| lists_to_py(py, l)).transpose()?,
    ))
}

/// A block of overflowing rows as an edge task receives it:
/// `(ids, rows, sq_norms, limits)`.
type PyOverflow<'py> = (
    PyReadonlyArray1<'py, u32>,
    PyReadonlyArray2<'py, f32>,
    PyReadonlyArray1<'py, f32>,
    PyReadonlyArray1<'py, f32>,
);

/// Candidate pairs as numpy: `(u, v, key)`.
type PyPairs<'py> = (
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<f32>>,
);

fn overflow_view<'a>(b: &'a PyOverflow<'_>) -> PyResult<OverflowRows<'a>> {
    let slice = |r: Result<&'a [f32], _>, what: &str| {
        r.map_err(|_| value_error(format!("an edge block's {what} must be contiguous")))
    };
    Ok(OverflowRows {
        ids: b
            .0
            .as_slice()
            .map_err(|_| value_error("an edge block's ids must be contiguous uint32"))?,
        rows: slice(b.1.as_slice(), "rows")?,
        sq_norms: slice(b.2.as_slice(), "norms")?,
        limits: slice(b.3.as_slice(), "limits")?,
    })
}

fn pairs_to_py(py: Python<'_>, pairs: Vec<(u32, u32, f32)>) -> PyPairs<'_> {
    let mut u = Vec::with_capacity(pairs.len());
    let mut v = Vec::with_capacity(pairs.len());
    let mut key = Vec::with_capacity(pairs.len());
    for (a, b, k) in pairs {
        u.push(a);
        v.push(b);
        key.push(k);
    }
    (u.into_pyarray(py), v.into_pyarray(py), key.into_pyarray(py))
}

/// An edge task: the candidate pairs `(u, v, key)` among the overflowing
/// rows of block `a` (`b=None`) or between blocks `a` and `b`, on `threads`
/// threads.
#[pyfunction]
#[pyo3(signature = (a, b, threads=1))]
fn overflow_pairs<'py>(
    py: Python<'py>,
    a: PyOverflow<'py>,
    b: Option<PyOverflow<'py>>,
    threads: usize,
) -> PyResult<PyPairs<'py>> {
    let va = overflow_view(&a)?;
    let vb = b.as_ref().map(overflow_view).transpose()?;
    let pairs = py
        .detach(|| on_threads(Some(threads), || gsr_core::overflow_pairs(&va, vb.as_ref())))?
        .map_err(value_error)?;
    Ok(pairs_to_py(py, pairs))
}

/// The rescan of overflowing edge balls through a Python callable
/// `scan(ids, rows, sq_norms, limits) -> (u, v, key)` (gsr.distributed's
/// Ray tasks).
struct PyScan(Py<PyAny>);

impl OverflowScan for PyScan {
    fn candidate_pairs(&self, rows: &OverflowRows<'_>) -> Result<Vec<(u32, u32, f32)>, GsrError> {
        let fail = |e: PyErr| GsrError::SavedSearch(format!("split edge scan: {e}"));
        Python::attach(|py| {
            let n = rows.ids.len();
            let matrix = numpy::ndarray::Array2::from_shape_vec(
                (n, rows.rows.len() / n.max(1)),
                rows.rows.to_vec(),
            )
            .map_err(|e| GsrError::SavedSearch(format!("split edge scan: {e}")))?;
            let args = (
                rows.ids.to_vec().into_pyarray(py),
                matrix.into_pyarray(py),
                rows.sq_norms.to_vec().into_pyarray(py),
                rows.limits.to_vec().into_pyarray(py),
            );
            let out = self.0.call1(py, args).map_err(fail)?;
            let (u, v, key): (
                PyReadonlyArray1<'_, u32>,
                PyReadonlyArray1<'_, u32>,
                PyReadonlyArray1<'_, f32>,
            ) = out.extract(py).map_err(fail)?;
            let (u, v, key) = (u.as_array(), v.as_array(), key.as_array());
            if u.len() != v.len() || u.len() != key.len() {
                return Err(GsrError::SavedSearch(
                    "split edge scan: u, v and key differ in length".into(),
                ));
            }
            Ok(u.iter()
                .zip(v.iter())
                .zip(key.iter())
                .map(|((&a, &b), &k)| (a, b, k))
                .collect())
        })
    }
}

/// The driver's side of a distributed exact search (`gsr.distributed`): the
/// vertices' screening rows in blocks, the tasks, the merged lists, and the
/// weights once every task is in.
#[pyclass(name = "SplitSearch", module = "gsr._gsr", unsendable)]
struct PySplitSearch {
    /// `None` once the weights were computed.
    inner: Option<SplitSearch>,
    params: GsrParams,
}

/// The error of a split search used after its weights were computed.
fn spent() -> PyErr {
    value_error("this split search has already given its weights")
}

impl PySplitSearch {
    fn split(&self) -> PyResult<&SplitSearch> {
        self.inner.as_ref().ok_or_else(spent)
    }
}

#[pymethods]
impl PySplitSearch {
    /// Reads `features` (frames x D, float32 or float64), picks the vertices
    /// for `params` (a JSON object of `default_params()` keys) and cuts them
    /// into `blocks` blocks.
    #[new]
    fn new(
        py: Python<'_>,
        features: &Bound<'_, PyAny>,
        episode_ends: &Bound<'_, PyAny>,
        params: &str,
        blocks: usize,
    ) -> PyResult<Self> {
        let params: GsrParams =
            serde_json::from_str(params).map_err(|e| value_error(format!("params: {e}")))?;
        let input = FeatureInput::extract(features)?;
        let ends = int_vector(episode_ends, "episode_ends")?;
        let view = input.view();
        let episodes = gsr_core::Episodes::new(&ends, view.frames(), None).map_err(value_error)?;
        let split = py
            .detach(|| SplitSearch::new(view, &episodes, &params, blocks))
            .map_err(value_error)?;
        Ok(Self {
            inner: Some(split),
            params,
        })
    }

    /// Candidates kept per vertex (the `cap` of `tile_lists`).
    #[getter]
    fn cap(&self) -> PyResult<usize> {
        Ok(self.split()?.cap())
    }

    /// Number of vertices.
    #[getter]
    fn vertices(&self) -> PyResult<usize> {
        Ok(self.split()?.vertices())
    }

    /// The `(start, end)` vertex range of every block.
    #[getter]
    fn blocks(&self) -> PyResult<Vec<(usize, usize)>> {
        Ok(self
            .split()?
            .blocks()
            .iter()
            .map(|r| (r.start, r.end))
            .collect())
    }

    /// The tasks `(i, j)`, `i <= j`.
    #[getter]
    fn tasks(&self) -> PyResult<Vec<(usize, usize)>> {
        Ok(self.split()?.tasks())
    }

    /// Block `b` for a task: `(first, rows, sq_norms)`.
    fn block<'py>(&self, py: Python<'py>, b: usize) -> PyResult<PyBlockOut<'py>> {
        let split = self.split()?;
        if b >= split.blocks().len() {
            return Err(value_error(format!(
                "block {b} of {}",
                split.blocks().len()
            )));
        }
        let block = split.block(b);
        let n = block.sq_norms.len();
        let rows =
            numpy::ndarray::Array2::from_shape_vec((n, block.rows.len() / n), block.rows.to_vec())
                .map_err(value_error)?;
        Ok((
            block.first,
            rows.into_pyarray(py),
            block.sq_norms.to_vec().into_pyarray(py),
        ))
    }

    /// Merges the result of task `(i, j)` as `tile_lists` returned it.
    fn add(
        &mut self,
        task: (usize, usize),
        result: (PyListsIn<'_>, Option<PyListsIn<'_>>),
    ) -> PyResult<()> {
        let a = lists_from_py(&result.0)?;
        let b = result.1.as_ref().map(lists_from_py).transpose()?;
        self.inner
            .as_mut()
            .ok_or_else(spent)?
            .add(task, (a, b))
            .map_err(value_error)
    }

    /// Once every task is in, writes the finished search to `path` (an
    /// `.npz` as `gsr weight --save-search` writes it, without column
    /// statistics), for a run elsewhere to continue (`gsr weight --ray`
    /// reads it and computes everything after pass 1 itself).
    fn save(&mut self, py: Python<'_>, path: std::path::PathBuf) -> PyResult<()> {
        let split = self.inner.take().ok_or_else(spent)?;
        py.detach(|| {
            let saved = split.finish().map_err(|e| e.to_string())?;
            gsr_data::npz::saved_search::write_saved_search(&path, &saved, None)
                .map_err(|e| e.to_string())
        })
        .map_err(value_error)
    }

    /// Completes the run on these `features` (the ones the search was made
    /// from; checked) once every task is in: `(weights, report)` as
    /// `compute_weights` returns them; `save_search` as there; `scan`: a
    /// callable `(ids, rows, sq_norms, limits) -> (u, v, key)` that finds the
    /// candidate pairs of the overflowing edge balls (default: here).
    #[pyo3(signature = (features, episode_ends, success=None, *, normalize="none", threads=None, save_search=None, scan=None))]
    #[allow(clippy::too_many_arguments)]
    fn weights<'py>(
        &mut self,
        py: Python<'py>,
        features: &Bound<'py, PyAny>,
        episode_ends: &Bound<'py, PyAny>,
        success: Option<&Bound<'py, PyAny>>,
        normalize: &str,
        threads: Option<usize>,
        save_search: Option<std::path::PathBuf>,
        scan: Option<Py<PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyAny>)> {
        let success = crate::success_flags(success)?;
        let split = self.inner.take().ok_or_else(spent)?;
        let saved = split.finish().map_err(value_error)?;
        let (out, _) = gsr_run(
            py,
            features,
            episode_ends,
            success,
            &self.params,
            threads,
            Some(&saved),
            save_search.as_deref(),
            scan.map(PyScan).as_ref().map(|s| s as &dyn OverflowScan),
        )?;
        weights_and_report(py, out, normalize)
    }
}

/// Adds the distributed search's class and kernel to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(tile_lists, m)?)?;
    m.add_function(wrap_pyfunction!(overflow_pairs, m)?)?;
    m.add_class::<PySplitSearch>()?;
    Ok(())
}
