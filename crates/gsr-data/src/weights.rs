//! The weights sidecar (DESIGN.md "Weights on disk"): per-frame weights as
//! `.npy` (float32, frame order) or as a parquet table with columns `index`
//! (global frame index, like LeRobot's `index`), `episode_index`,
//! `frame_index` and `weight` (float32), the run's parameters and report
//! stored as JSON in the file's key-value metadata ([`SidecarMeta`]:
//! `gsr.params`, `gsr.report`, `gsr.features`).

use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::dataset::FrameIds;
use crate::error::DataError;
use gsr_atomic::write_atomically;

/// Metadata key holding the GSR parameters as JSON.
pub const PARAMS_KEY: &str = "gsr.params";
/// Metadata key holding the run report as JSON.
pub const REPORT_KEY: &str = "gsr.report";
/// Metadata key describing the features the weights were computed from.
pub const FEATURES_KEY: &str = "gsr.features";

/// Output file kinds, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsFormat {
    /// `.npy`: float32 weights in frame order.
    Npy,
    /// `.parquet`: the sidecar table.
    Parquet,
}

impl WeightsFormat {
    /// The format for `path`, by its extension.
    pub fn from_path(path: &Path) -> Result<Self, DataError> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("npy") => Ok(Self::Npy),
            Some("parquet") => Ok(Self::Parquet),
            _ => Err(DataError::Write {
                path: path.to_path_buf(),
                reason: "the output must end in .npy or .parquet".into(),
            }),
        }
    }
}

/// Writes float32 `weights` to `path` as a 1-D `.npy`, atomically.
pub fn write_npy(path: &Path, weights: &[f32]) -> Result<(), DataError> {
    use ndarray_npy::WriteNpyExt;
    let array = ndarray::ArrayView1::from(weights);
    write_atomically(path, |f| {
        array
            .write_npy(std::io::BufWriter::new(f))
            .map_err(|e| e.to_string())
    })
    .map_err(DataError::from)
}

/// What a sidecar records of how its weights were made, as JSON in its
/// footer: one schema for every writer (`gsr weight`, `gsr demo`,
/// `gsr.write_weights`), each field where the writer knows it.
#[derive(Debug, Clone, Default)]
pub struct SidecarMeta {
    /// The GSR parameters, every one of them ([`PARAMS_KEY`]).
    pub params: Option<gsr_core::GsrParams>,
    /// The run's report ([`REPORT_KEY`]): a [`gsr_core::Report`] as JSON,
    /// with whatever its writer added (the Ray run's `distributed`).
    pub report: Option<serde_json::Value>,
    /// The features the weights were computed from: the dataset's keys and
    /// their normalisation, or an encoder ([`FEATURES_KEY`]).
    pub features: Option<String>,
}

impl SidecarMeta {
    /// The footer's key-value pairs.
    fn pairs(&self, path: &Path) -> Result<Vec<(String, String)>, DataError> {
        let json = |value: Result<String, serde_json::Error>| {
            value.map_err(|e| DataError::Write {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })
        };
        let mut pairs = Vec::new();
        if let Some(p) = &self.params {
            pairs.push((PARAMS_KEY.to_string(), json(serde_json::to_string(p))?));
        }
        if let Some(r) = &self.report {
            pairs.push((REPORT_KEY.to_string(), json(serde_json::to_string(r))?));
        }
        if let Some(f) = &self.features {
            pairs.push((FEATURES_KEY.to_string(), f.clone()));
        }
        Ok(pairs)
    }
}

/// Writes the sidecar parquet table, atomically: one row per weighted frame
/// with its identities `ids`, and `meta` in the file footer.
pub fn write_parquet(
    path: &Path,
    weights: &[f32],
    ids: &FrameIds,
    meta: &SidecarMeta,
) -> Result<(), DataError> {
    if ids.index.len() != weights.len() {
        return Err(DataError::Write {
            path: path.to_path_buf(),
            reason: format!(
                "{} weights for the {} frames of the dataset; the features were not made from this dataset",
                weights.len(),
                ids.index.len()
            ),
        });
    }
    let schema = Arc::new(Schema::new(vec![
        Field::new("index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("weight", DataType::Float32, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from(ids.index.clone())),
        Arc::new(Int64Array::from(ids.episode_index.clone())),
        Arc::new(Int64Array::from(ids.frame_index.clone())),
        Arc::new(Float32Array::from(weights.to_vec())),
    ];
    write_table_parquet(path, schema, columns, meta.pairs(path)?)
}

/// Writes one record batch of `columns` as a zstd-compressed parquet file,
/// atomically, with `metadata` as key-value pairs.
pub(crate) fn write_table_parquet(
    path: &Path,
    schema: Arc<Schema>,
    columns: Vec<ArrayRef>,
    metadata: Vec<(String, String)>,
) -> Result<(), DataError> {
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| DataError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_key_value_metadata(Some(
            metadata
                .into_iter()
                .map(|(k, v)| KeyValue::new(k, v))
                .collect(),
        ))
        .build();
    write_atomically(path, |f| {
        let mut writer = ArrowWriter::try_new(f, schema, Some(props)).map_err(|e| e.to_string())?;
        writer.write(&batch).map_err(|e| e.to_string())?;
        writer.close().map(|_| ()).map_err(|e| e.to_string())
    })
    .map_err(DataError::from)
}

/// Reads a weights sidecar written by [`write_parquet`]: `(episode_index,
/// frame_index) -> weight`.
pub fn read_parquet(path: &Path) -> Result<std::collections::HashMap<(i64, i64), f32>, DataError> {
    crate::contain::contained(|| read_sidecar(path)).unwrap_or_else(|panic| {
        Err(DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("the parquet decoder failed: {panic}"),
        })
    })
}

fn read_sidecar(path: &Path) -> Result<std::collections::HashMap<(i64, i64), f32>, DataError> {
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float32Type, Int64Type};
    let bad = |problem: String| DataError::Malformed {
        path: path.to_path_buf(),
        problem,
    };
    let file = std::fs::File::open(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("not a readable parquet file ({e})"),
        })?;
    let mut out = std::collections::HashMap::new();
    for batch in reader {
        let batch = batch.map_err(|e| bad(e.to_string()))?;
        let col = |name: &str| {
            batch.column_by_name(name).ok_or_else(|| {
                bad(format!(
                    "no column '{name}' (is this a gsr weights sidecar?)"
                ))
            })
        };
        let (ep, fr, w) = (col("episode_index")?, col("frame_index")?, col("weight")?);
        let (Some(ep), Some(fr), Some(w)) = (
            ep.as_primitive_opt::<Int64Type>(),
            fr.as_primitive_opt::<Int64Type>(),
            w.as_primitive_opt::<Float32Type>(),
        ) else {
            return Err(bad(
                "episode_index/frame_index must be int64 and weight float32".into(),
            ));
        };
        for i in 0..w.len() {
            let key = (ep.value(i), fr.value(i));
            if !(w.value(i).is_finite() && w.value(i) >= 0.0) {
                return Err(bad(format!(
                    "episode {} frame {} has weight {}; weights are finite and not negative",
                    key.0,
                    key.1,
                    w.value(i)
                )));
            }
            if w.is_null(i) || ep.is_null(i) || fr.is_null(i) {
                return Err(bad(format!("row {i} has a missing value")));
            }
            if out.insert(key, w.value(i)).is_some() {
                return Err(bad(format!(
                    "episode {} frame {} has more than one row; a sidecar holds one weight per frame",
                    key.0, key.1
                )));
            }
        }
    }
    Ok(out)
}
