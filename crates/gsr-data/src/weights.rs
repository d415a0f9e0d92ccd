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
    write_atomically(path, |f| array.write_npy(std::io::BufWriter::new(f))).map_err(DataError::from)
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
        let mut writer = ArrowWriter::try_new(f, schema, Some(props))?;
        writer.write(&batch)?;
        writer.close().map(|_| ())
    })
    .map_err(DataError::from)
}

/// A weights sidecar as read back: one row per frame, and the footer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sidecar {
    /// Global frame index of each row (LeRobot's `index`); `None` for a
    /// table without the column (one made by hand for `gsr train --weights`).
    pub index: Option<Vec<i64>>,
    /// Episode of each row (robomimic: N of `demo_N`).
    pub episode_index: Vec<i64>,
    /// Frame of each row within its episode.
    pub frame_index: Vec<i64>,
    /// Weight of each row: finite, not negative.
    pub weight: Vec<f32>,
    /// The footer's key-value pairs ([`PARAMS_KEY`], [`REPORT_KEY`],
    /// [`FEATURES_KEY`] and any other but Arrow's own `ARROW:` keys).
    pub footer: Vec<(String, String)>,
}

/// Reads a weights sidecar written by [`write_parquet`]: `(episode_index,
/// frame_index) -> weight`.
pub fn read_parquet(path: &Path) -> Result<std::collections::HashMap<(i64, i64), f32>, DataError> {
    let table = read_sidecar(path)?;
    Ok(table
        .episode_index
        .iter()
        .zip(&table.frame_index)
        .map(|(&e, &f)| (e, f))
        .zip(table.weight)
        .collect())
}

/// Reads a weights sidecar written by [`write_parquet`] whole, checked:
/// the columns present (`index` may be missing) and typed, no missing
/// value, weights finite and not negative, one row per `(episode_index,
/// frame_index)` and per `index`.
pub fn read_sidecar(path: &Path) -> Result<Sidecar, DataError> {
    crate::contain::contained(|| read_sidecar_table(path)).unwrap_or_else(|panic| {
        Err(DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("the parquet decoder failed: {panic}"),
        })
    })
}

fn read_sidecar_table(path: &Path) -> Result<Sidecar, DataError> {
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
    let builder = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("not a readable parquet file ({e})"),
        })?;
    let footer = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|pairs| {
            pairs
                .iter()
                .filter(|kv| !kv.key.starts_with("ARROW:"))
                .filter_map(|kv| Some((kv.key.clone(), kv.value.clone()?)))
                .collect()
        })
        .unwrap_or_default();
    let reader = builder.build().map_err(|e| DataError::Corrupt {
        path: path.to_path_buf(),
        reason: format!("not a readable parquet file ({e})"),
    })?;
    let mut out = Sidecar {
        footer,
        ..Sidecar::default()
    };
    let mut frames = std::collections::HashSet::new();
    let mut indices = std::collections::HashSet::new();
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
        let ix = match batch.column_by_name("index") {
            Some(ix) => Some(
                ix.as_primitive_opt::<Int64Type>()
                    .ok_or_else(|| bad("index must be int64".into()))?,
            ),
            None => None,
        };
        if ix.is_some() && out.index.is_none() {
            out.index = Some(Vec::new());
        }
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
            if w.is_null(i) || ep.is_null(i) || fr.is_null(i) || ix.is_some_and(|ix| ix.is_null(i))
            {
                return Err(bad(format!("row {i} has a missing value")));
            }
            let key = (ep.value(i), fr.value(i));
            if !(w.value(i).is_finite() && w.value(i) >= 0.0) {
                return Err(bad(format!(
                    "episode {} frame {} has weight {}; weights are finite and not negative",
                    key.0,
                    key.1,
                    w.value(i)
                )));
            }
            if !frames.insert(key) {
                return Err(bad(format!(
                    "episode {} frame {} has more than one row; a sidecar holds one weight per frame",
                    key.0, key.1
                )));
            }
            if let (Some(ix), Some(index)) = (ix, out.index.as_mut()) {
                if !indices.insert(ix.value(i)) {
                    return Err(bad(format!(
                        "index {} has more than one row; a sidecar holds one weight per frame",
                        ix.value(i)
                    )));
                }
                index.push(ix.value(i));
            }
            out.episode_index.push(key.0);
            out.frame_index.push(key.1);
            out.weight.push(w.value(i));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sidecar_reads_back_whole_and_a_repeated_index_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.parquet");
        let ids = FrameIds::numbered(&[3, 5], Some(&[4, 9]));
        let meta = SidecarMeta {
            features: Some("keys a, b".into()),
            ..SidecarMeta::default()
        };
        write_parquet(&path, &[0.5, 1.0, 0.0, 2.0, 3.0], &ids, &meta).unwrap();
        let table = read_sidecar(&path).unwrap();
        assert_eq!(table.index, Some(vec![0, 1, 2, 3, 4]));
        assert_eq!(table.episode_index, vec![4, 4, 4, 9, 9]);
        assert_eq!(table.frame_index, vec![0, 1, 2, 0, 1]);
        assert_eq!(table.weight, vec![0.5, 1.0, 0.0, 2.0, 3.0]);
        assert_eq!(
            table.footer,
            vec![(FEATURES_KEY.to_string(), "keys a, b".to_string())]
        );
        assert_eq!(read_parquet(&path).unwrap()[&(9, 1)], 3.0);
        let repeated = FrameIds {
            index: vec![0, 0],
            episode_index: vec![0, 0],
            frame_index: vec![0, 1],
        };
        write_parquet(&path, &[1.0, 1.0], &repeated, &meta).unwrap();
        let err = read_sidecar(&path).unwrap_err().to_string();
        assert!(err.contains("index 0 has more than one row"), "{err}");
    }
}
