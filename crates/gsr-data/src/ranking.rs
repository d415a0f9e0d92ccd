//! The per-demo ranking table of `gsr rank` ([`gsr_core::rank`]) as CSV or
//! parquet: one row per demo, best first, with the dataset's own episode
//! index and name so a collector can find the demo.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray, UInt32Array,
};
use arrow_schema::{DataType, Field, Schema};
use gsr_core::DemoRank;

use crate::error::DataError;
use crate::weights::write_table_parquet;

/// One ranked demo with its identity in the dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct RankedDemo {
    /// Its index among the dataset's episodes.
    pub episode_index: usize,
    /// Its name in the dataset (`demo_12`, `episode 3`).
    pub name: String,
    /// Its operator, where the dataset records one.
    pub operator: Option<String>,
    /// Its scores.
    pub rank: DemoRank,
}

/// Stall ranges as text: `3-22;40-51`.
fn stalls_text(stalls: &[(usize, usize)]) -> String {
    stalls
        .iter()
        .map(|(a, b)| format!("{a}-{b}"))
        .collect::<Vec<_>>()
        .join(";")
}

/// Writes `demos` (already in rank order) to `path`: `.csv` or `.parquet`
/// (chosen by extension), atomically.
pub fn write_ranking(path: &Path, demos: &[RankedDemo]) -> Result<(), DataError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if !matches!(ext, "csv" | "parquet") {
        return Err(DataError::Write {
            path: path.to_path_buf(),
            reason: "a ranking is written as .csv or .parquet".into(),
        });
    }
    let f64s = |f: fn(&DemoRank) -> Option<f64>| -> ArrayRef {
        Arc::new(Float64Array::from_iter(demos.iter().map(|d| f(&d.rank))))
    };
    let i64s = |f: fn(&RankedDemo) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(demos.iter().map(f)))
    };
    let fields = [
        ("rank", DataType::Int64, false),
        ("episode_index", DataType::Int64, false),
        ("name", DataType::Utf8, false),
        ("operator", DataType::Utf8, true),
        ("success", DataType::Boolean, false),
        ("frames", DataType::Int64, false),
        ("mean_weight", DataType::Float64, false),
        ("rejected_share", DataType::Float64, false),
        ("own_steps", DataType::Int64, false),
        ("start_distance", DataType::UInt32, true),
        ("lag_share", DataType::Float64, true),
        ("stalled_share", DataType::Float64, false),
        ("stalls", DataType::Utf8, false),
    ];
    let schema = Arc::new(Schema::new(
        fields
            .iter()
            .map(|(n, t, null)| Field::new(*n, t.clone(), *null))
            .collect::<Vec<_>>(),
    ));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from_iter_values(1..=demos.len() as i64)),
        i64s(|d| d.episode_index as i64),
        Arc::new(StringArray::from_iter_values(demos.iter().map(|d| &d.name))),
        Arc::new(StringArray::from_iter(
            demos.iter().map(|d| d.operator.as_deref()),
        )),
        Arc::new(BooleanArray::from_iter(
            demos.iter().map(|d| Some(d.rank.success)),
        )),
        i64s(|d| d.rank.frames as i64),
        f64s(|r| Some(r.mean_weight)),
        f64s(|r| Some(r.rejected_share)),
        i64s(|d| d.rank.own_steps as i64),
        Arc::new(UInt32Array::from_iter(
            demos.iter().map(|d| d.rank.start_distance),
        )),
        f64s(|r| r.lag_share),
        f64s(|r| Some(r.stalled_share)),
        Arc::new(StringArray::from_iter_values(
            demos.iter().map(|d| stalls_text(&d.rank.stalls)),
        )),
    ];
    if ext == "parquet" {
        return write_table_parquet(path, schema, columns, Vec::new());
    }
    let batch = RecordBatch::try_new(schema, columns).map_err(|e| DataError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    gsr_atomic::write_atomically(path, |f| {
        let mut writer = arrow_csv::WriterBuilder::new().with_header(true).build(f);
        writer.write(&batch)
    })
    .map_err(DataError::from)
}
