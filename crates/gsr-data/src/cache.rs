//! Per-key cache of whole low-dim columns, for formats where reading one
//! episode at a time would decode the same file chunks again and again.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::DataError;

/// A column over all frames: row-major values and the row width.
#[derive(Debug, Clone)]
pub struct Column {
    /// `frames x width` values, row-major.
    pub values: Vec<f64>,
    /// Values per frame.
    pub width: usize,
}

impl Column {
    /// The values of frame `row`.
    pub fn row(&self, row: usize) -> &[f64] {
        &self.values[row * self.width..(row + 1) * self.width]
    }
}

/// Columns loaded on first use and kept for the next episode.
#[derive(Debug, Default)]
pub struct ColumnCache {
    columns: Mutex<HashMap<String, Arc<Column>>>,
}

impl ColumnCache {
    /// The column `key`, loading it with `load` the first time.
    pub fn get(
        &self,
        key: &str,
        load: impl FnOnce() -> Result<Column, DataError>,
    ) -> Result<Arc<Column>, DataError> {
        if let Some(hit) = self.columns.lock().expect("not poisoned").get(key) {
            return Ok(hit.clone());
        }
        let column = Arc::new(load()?);
        self.columns
            .lock()
            .expect("not poisoned")
            .insert(key.to_string(), column.clone());
        Ok(column)
    }
}
