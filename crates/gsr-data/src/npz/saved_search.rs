//! Saved neighbour searches ([`gsr_core::SavedSearch`]) as `.npz` files, so
//! `gsr weight --update-search` can continue a run after episodes are added.
//!
//! Arrays (all readable with `np.load`):
//!
//! | array | dtype, shape | holds |
//! |---|---|---|
//! | `format` | uint8 text | `gsr saved search v1` |
//! | `params` | int64 `[4]` | stride, dimension, candidates per list, 1 for float64 features |
//! | `episode_frames` | uint64 `[E]` | frames of each saved episode |
//! | `episode_digests` | uint8 `[E, 32]` | SHA-256 of each episode's vertex rows |
//! | `centre`, `scale` | float64 `[D]`, `[1]` | the screening transform |
//! | `lens` | uint32 `[V]` | candidates in each vertex's list |
//! | `keys`, `idx` | float32, uint32 `[V, L]` | the candidate lists |
//! | `feature_norm`, `feature_shift`, `feature_scale` | uint8 text, float64 `[D]` each | optional: the column normalisation the features were built with (`zscore` or `minmax`) and its statistics |

use std::path::Path;

use gsr_core::SavedSearch;

use crate::features::{ColumnScaling, FeatureNorm};
use ndarray::{Array1, Array2, Ix1, Ix2};

use super::{Archive, Typed};
use crate::error::DataError;

/// The text of the `format` array; a file without it is not a saved search.
const FORMAT: &str = "gsr saved search v1";

/// A saved search as its file holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedSearchFile {
    /// The search.
    pub search: SavedSearch,
    /// The column normalisation the features were built with, when they
    /// were built from a dataset's keys with one: an update normalises the
    /// grown dataset with these statistics, so its saved episodes keep
    /// their features.
    pub scaling: Option<ColumnScaling>,
}

/// Writes `saved` (and the feature statistics `scaling`, if any) to `path`
/// atomically (nothing is left behind on error).
pub fn write_saved_search(
    path: &Path,
    saved: &SavedSearch,
    scaling: Option<&ColumnScaling>,
) -> Result<(), DataError> {
    let v = saved.vertices();
    let lists = |what: &str| format!("{what} of {v} lists of {}", saved.cap);
    let keys = Array2::from_shape_vec((v, saved.cap), saved.keys.clone())
        .map_err(|_| write_error(path, lists("keys")))?;
    let idx = Array2::from_shape_vec((v, saved.cap), saved.idx.clone())
        .map_err(|_| write_error(path, lists("indices")))?;
    let digests = Array2::from_shape_vec(
        (saved.episode_digests.len(), 32),
        saved.episode_digests.concat(),
    )
    .expect("32 bytes per digest");
    gsr_atomic::write_atomically(path, |file| {
        let mut npz = ndarray_npy::NpzWriter::new(crate::npz::QuietAfterError::new(file));
        npz.add_array("format", &Array1::from(FORMAT.as_bytes().to_vec()))?;
        let params = [
            saved.stride as i64,
            saved.dim as i64,
            saved.cap as i64,
            i64::from(saved.f64_rows),
        ];
        npz.add_array("params", &Array1::from(params.to_vec()))?;
        npz.add_array(
            "episode_frames",
            &Array1::from(saved.episode_frames.clone()),
        )?;
        npz.add_array("episode_digests", &digests)?;
        npz.add_array("centre", &Array1::from(saved.centre.clone()))?;
        npz.add_array("scale", &Array1::from(vec![saved.scale]))?;
        npz.add_array("lens", &Array1::from(saved.lens.clone()))?;
        npz.add_array("keys", &keys)?;
        npz.add_array("idx", &idx)?;
        if let Some(sc) = scaling {
            npz.add_array(
                "feature_norm",
                &Array1::from(sc.norm.name().as_bytes().to_vec()),
            )?;
            npz.add_array("feature_shift", &Array1::from(sc.shift.clone()))?;
            npz.add_array("feature_scale", &Array1::from(sc.scale.clone()))?;
        }
        npz.finish().map(|_| ())
    })
    .map_err(DataError::from)
}

fn write_error(path: &Path, reason: String) -> DataError {
    DataError::Write {
        path: path.to_path_buf(),
        reason,
    }
}

/// Reads a saved search and checks that its parts agree
/// ([`SavedSearch::validate`]). Errors name the file and the array: a file
/// that is not a saved search, a missing array, a wrong type or shape, or
/// parts that contradict each other.
pub fn read_saved_search(path: &Path) -> Result<SavedSearchFile, DataError> {
    let mut ar = Archive::open(path)?;
    if !ar.has("format") {
        return Err(DataError::Malformed {
            path: path.to_path_buf(),
            problem: format!(
                "not a saved search (no 'format' array; `gsr weight --save-search` writes one; found: {})",
                ar.names.join(", ")
            ),
        });
    }
    let format: Array1<u8> = one::<u8, Ix1>(&mut ar, "format", "uint8")?;
    if format.as_slice() != Some(FORMAT.as_bytes()) {
        return Err(ar.bad(
            "format",
            format!(
                "is {:?}; this version reads {FORMAT:?}",
                String::from_utf8_lossy(&format.to_vec())
            ),
        ));
    }
    let params: Array1<i64> = one::<i64, Ix1>(&mut ar, "params", "int64")?;
    let [stride, dim, cap, f64_rows] = params.as_slice().unwrap_or_default() else {
        return Err(ar.bad(
            "params",
            format!("has {} values (expected 4)", params.len()),
        ));
    };
    let size = |ar: &Archive, name: &str, x: i64| {
        usize::try_from(x).map_err(|_| ar.bad("params", format!("has {name} {x}")))
    };
    let (stride, dim, cap) = (
        size(&ar, "stride", *stride)?,
        size(&ar, "dimension", *dim)?,
        size(&ar, "list length", *cap)?,
    );
    if !matches!(f64_rows, 0 | 1) {
        return Err(ar.bad(
            "params",
            format!("has precision flag {f64_rows} (expected 0 or 1)"),
        ));
    }
    let episode_frames = one::<u64, Ix1>(&mut ar, "episode_frames", "uint64")?.to_vec();
    let digests: Array2<u8> = one::<u8, Ix2>(&mut ar, "episode_digests", "uint8")?;
    if digests.ncols() != 32 {
        return Err(ar.bad(
            "episode_digests",
            format!("has {} bytes per digest (expected 32)", digests.ncols()),
        ));
    }
    let episode_digests = digests
        .rows()
        .into_iter()
        .map(|r| r.to_vec().try_into().expect("32 columns"))
        .collect();
    let centre = one::<f64, Ix1>(&mut ar, "centre", "float64")?.to_vec();
    let scale = one::<f64, Ix1>(&mut ar, "scale", "float64")?;
    let &[scale] = scale.as_slice().unwrap_or_default() else {
        return Err(ar.bad("scale", format!("has {} values (expected 1)", scale.len())));
    };
    let lens = one::<u32, Ix1>(&mut ar, "lens", "uint32")?.to_vec();
    let keys: Array2<f32> = one::<f32, Ix2>(&mut ar, "keys", "float32")?;
    let idx: Array2<u32> = one::<u32, Ix2>(&mut ar, "idx", "uint32")?;
    for (name, shape) in [("keys", keys.dim()), ("idx", idx.dim())] {
        if shape != (lens.len(), cap) {
            return Err(ar.bad(
                name,
                format!(
                    "has shape {shape:?}; {} lists of {cap} expected",
                    lens.len()
                ),
            ));
        }
    }
    let saved = SavedSearch {
        stride,
        dim,
        f64_rows: *f64_rows == 1,
        episode_frames,
        episode_digests,
        centre,
        scale,
        cap,
        lens,
        keys: keys.iter().copied().collect(),
        idx: idx.iter().copied().collect(),
    };
    saved.validate().map_err(|problem| DataError::Malformed {
        path: path.to_path_buf(),
        problem: format!("saved search: {problem}"),
    })?;
    let scaling = read_scaling(&mut ar, dim)?;
    Ok(SavedSearchFile {
        search: saved,
        scaling,
    })
}

/// The optional feature statistics, `dim` columns.
fn read_scaling(ar: &mut Archive, dim: usize) -> Result<Option<ColumnScaling>, DataError> {
    if !ar.has("feature_norm") {
        return Ok(None);
    }
    let name = one::<u8, Ix1>(ar, "feature_norm", "uint8")?;
    let text = String::from_utf8_lossy(&name.to_vec()).into_owned();
    let norm = match text.parse::<FeatureNorm>() {
        Ok(norm) if norm != FeatureNorm::None => norm,
        _ => {
            return Err(ar.bad(
                "feature_norm",
                format!("is {text:?} (expected zscore or minmax)"),
            ));
        }
    };
    let shift = one::<f64, Ix1>(ar, "feature_shift", "float64")?.to_vec();
    let scale = one::<f64, Ix1>(ar, "feature_scale", "float64")?.to_vec();
    for (key, v) in [("feature_shift", &shift), ("feature_scale", &scale)] {
        if v.len() != dim {
            return Err(ar.bad(key, format!("has {} values for {dim} columns", v.len())));
        }
        if let Some(j) = v.iter().position(|x| !x.is_finite()) {
            return Err(ar.bad(key, format!("has {} at column {j}", v[j])));
        }
    }
    if let Some(j) = scale.iter().position(|&x| x < 0.0) {
        return Err(ar.bad("feature_scale", format!("is negative at column {j}")));
    }
    Ok(Some(ColumnScaling { norm, shift, scale }))
}

/// Array `key` of element type `T` (named `dtype` in errors) and rank `D`.
fn one<T: ndarray_npy::ReadableElement, D: ndarray::Dimension>(
    ar: &mut Archive,
    key: &str,
    dtype: &str,
) -> Result<ndarray::Array<T, D>, DataError> {
    ar.require(key)?;
    match ar.read::<T>(key)? {
        Typed::Got(a) => ar.rank::<T, D>(key, a),
        Typed::OtherType => Err(ar.bad(key, format!("is not {dtype}"))),
    }
}
