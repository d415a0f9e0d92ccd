//! Copies of a dataset that carry the weights, for trainers that read weights
//! from the dataset itself. The input is never modified: the copy is built
//! beside the destination and renamed into place when complete.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::Int64Type;
use arrow_array::{Array, ArrayRef, Float32Array, RecordBatch, RecordBatchReader};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::dataset::{DatasetSource, FrameIds};
use crate::error::DataError;
use crate::lerobot::Lerobot;
use crate::robomimic::Robomimic;
use gsr_atomic::{create_dir_atomically, write_atomically_at};

/// Refuses a destination that is the input itself.
fn refuse_same(input: &Path, dest: &Path) -> Result<(), DataError> {
    let same = match (input.canonicalize(), dest.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(DataError::Write {
            path: dest.to_path_buf(),
            reason: "this is the input dataset; the copy must go elsewhere".into(),
        });
    }
    Ok(())
}

/// Writes a copy of a robomimic file with a float32 `weights` dataset (one
/// value per frame) in each weighted demo, `data/<demo>/weights`.
///
/// `weights` holds the frames of `episodes`, in order.
pub fn robomimic_copy(
    source: &Robomimic,
    episodes: &[usize],
    weights: &[f32],
    dest: &Path,
) -> Result<(), DataError> {
    refuse_same(source.path(), dest)?;
    write_atomically_at(dest, |tmp| {
        std::fs::copy(source.path(), tmp).map_err(|e| format!("copying the input: {e}"))?;
        let file = hdf5::File::open_rw(tmp).map_err(|e| e.to_string())?;
        let mut offset = 0;
        for &e in episodes {
            let info = &source.episodes()[e];
            let w = &weights[offset..offset + info.frames];
            offset += info.frames;
            let demo = file
                .group(&format!("data/{}", info.name))
                .map_err(|e| e.to_string())?;
            if demo.link_exists("weights") {
                demo.unlink("weights").map_err(|e| e.to_string())?;
            }
            demo.new_dataset_builder()
                .with_data(w)
                .create("weights")
                .map_err(|e| format!("data/{}/weights: {e}", info.name))?;
        }
        file.close().map_err(|e| e.to_string())
    })
    .map_err(DataError::from)
}

/// Writes a copy of a LeRobot dataset whose data files carry a float32
/// `weight` column (and `meta/info.json` lists it as a feature).
///
/// Every frame of the dataset must be weighted: `ids` and `weights` together
/// give each frame's weight by `(episode_index, frame_index)`.
pub fn lerobot_copy(
    source: &Lerobot,
    ids: &FrameIds,
    weights: &[f32],
    dest: &Path,
) -> Result<(), DataError> {
    refuse_same(source.path(), dest)?;
    let by_frame: HashMap<(i64, i64), f32> = ids
        .episode_index
        .iter()
        .zip(&ids.frame_index)
        .zip(weights)
        .map(|((&e, &f), &w)| ((e, f), w))
        .collect();
    let root = source.path();
    create_dir_atomically(dest, |tmp| {
        copy_tree(root, tmp, &|rel| {
            rel.starts_with("data") && rel.extension().is_some_and(|x| x == "parquet")
        })
        .map_err(|e| format!("copying the input: {e}"))?;
        for file in source.data_files() {
            let rel = file.strip_prefix(root).map_err(|e| e.to_string())?;
            add_weight_column(file, &tmp.join(rel), &by_frame)?;
        }
        let info_path = tmp.join("meta").join("info.json");
        let text = std::fs::read_to_string(&info_path).map_err(|e| e.to_string())?;
        let mut info: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
        info["features"]["weight"] =
            serde_json::json!({"dtype": "float32", "shape": [1], "names": null});
        std::fs::write(
            &info_path,
            serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())
    })
    .map_err(DataError::from)
}

/// Copies the tree `from` into `to`, skipping files for which `skip(relative path)` holds.
fn copy_tree(from: &Path, to: &Path, skip: &dyn Fn(&Path) -> bool) -> std::io::Result<()> {
    let mut stack = vec![std::path::PathBuf::new()];
    while let Some(rel) = stack.pop() {
        std::fs::create_dir_all(to.join(&rel))?;
        for entry in std::fs::read_dir(from.join(&rel))? {
            let entry = entry?;
            let child = rel.join(entry.file_name());
            if entry.file_type()?.is_dir() {
                stack.push(child);
            } else if !skip(&child) {
                std::fs::copy(from.join(&child), to.join(&child))?;
            }
        }
    }
    Ok(())
}

/// Rewrites one parquet data file with a `weight` column appended.
fn add_weight_column(
    src: &Path,
    dst: &Path,
    by_frame: &HashMap<(i64, i64), f32>,
) -> Result<(), String> {
    crate::contain::contained(|| rewrite_with_weights(src, dst, by_frame)).unwrap_or_else(|panic| {
        Err(format!(
            "{}: the parquet decoder failed: {panic}",
            src.display()
        ))
    })
}

fn rewrite_with_weights(
    src: &Path,
    dst: &Path,
    by_frame: &HashMap<(i64, i64), f32>,
) -> Result<(), String> {
    let f = File::open(src).map_err(|e| format!("{}: {e}", src.display()))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(f)
        .map_err(|e| format!("{}: {e}", src.display()))?
        .build()
        .map_err(|e| format!("{}: {e}", src.display()))?;
    let in_schema = reader.schema();
    let mut fields: Vec<Arc<Field>> = in_schema.fields().iter().cloned().collect();
    // A copy of a copy replaces the weights it carries instead of adding a
    // second `weight` column.
    let weight_field = Arc::new(Field::new("weight", DataType::Float32, false));
    let existing = fields.iter().position(|f| f.name() == "weight");
    match existing {
        Some(i) => fields[i] = weight_field,
        None => fields.push(weight_field),
    }
    let schema = Arc::new(Schema::new_with_metadata(
        fields,
        in_schema.metadata().clone(),
    ));
    let out = File::create(dst).map_err(|e| format!("{}: {e}", dst.display()))?;
    let mut writer = ArrowWriter::try_new(out, schema.clone(), None).map_err(|e| e.to_string())?;
    for batch in reader {
        let batch = batch.map_err(|e| format!("{}: {e}", src.display()))?;
        let column = |name: &str| -> Result<Vec<i64>, String> {
            let c = batch
                .column_by_name(name)
                .ok_or_else(|| format!("{}: no column '{name}'", src.display()))?;
            let c = arrow_cast_i64(c.as_ref())
                .ok_or_else(|| format!("{}: column '{name}' is not integer", src.display()))?;
            Ok(c)
        };
        let (ep, fr) = (column("episode_index")?, column("frame_index")?);
        let w: Vec<f32> = ep
            .iter()
            .zip(&fr)
            .map(|(&e, &f)| {
                by_frame.get(&(e, f)).copied().ok_or_else(|| {
                    format!("{}: episode {e} frame {f} has no weight", src.display())
                })
            })
            .collect::<Result<_, _>>()?;
        let mut columns: Vec<ArrayRef> = batch.columns().to_vec();
        let w: ArrayRef = Arc::new(Float32Array::from(w));
        match existing {
            Some(i) => columns[i] = w,
            None => columns.push(w),
        }
        let out = RecordBatch::try_new(schema.clone(), columns).map_err(|e| e.to_string())?;
        writer.write(&out).map_err(|e| e.to_string())?;
    }
    writer.close().map(|_| ()).map_err(|e| e.to_string())
}

/// Integer column values as i64 (int64 or int32 columns).
fn arrow_cast_i64(col: &dyn Array) -> Option<Vec<i64>> {
    match col.data_type() {
        DataType::Int64 => Some(col.as_primitive::<Int64Type>().values().to_vec()),
        DataType::Int32 => Some(
            col.as_primitive::<arrow_array::types::Int32Type>()
                .values()
                .iter()
                .map(|&v| v as i64)
                .collect(),
        ),
        _ => None,
    }
}
