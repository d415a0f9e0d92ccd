//! # gsr-data: datasets in, weights out
//!
//! Reads the feature matrices GSR works on and writes the weights back in the
//! forms trainers load. Today: `.npz` feature files ([`npz`]) and the weights
//! sidecar as `.npy` or parquet ([`weights`]). Every writer is atomic: it
//! writes a temporary file beside the target and renames it, so a failed run
//! leaves no partial output and never touches the input.

pub mod atomic;
pub mod error;
pub mod npz;
pub mod weights;

pub use crate::error::DataError;
pub use crate::npz::{FeatureArray, NpzFeatures};
