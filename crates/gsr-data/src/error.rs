//! Errors of dataset reading and weight writing, naming the file and array.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong reading a dataset or writing weights.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DataError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a readable archive of arrays.
    #[error("{path}: not a valid .npz file ({reason})")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// A required array is absent.
    #[error("{path}: missing array '{key}' (found: {found})")]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: String,
        /// The arrays the file has.
        found: String,
    },
    /// An array has the wrong shape or element type.
    #[error("{path}: array '{key}' {problem}")]
    BadArray {
        /// The file.
        path: PathBuf,
        /// The array name.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Writing an output failed.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The output file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}
