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
    /// The file is damaged or not of the format it claims.
    #[error("{path}: {reason}")]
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
    /// The path is none of the formats gsr reads.
    #[error(
        "{path}: cannot tell the dataset format (expected .hdf5, .npz, a .zarr directory or .zarr.zip, a LeRobot directory with meta/info.json or RLDS TFRecord shards); name it with --format"
    )]
    Unrecognised {
        /// The path.
        path: PathBuf,
    },
    /// An array of an episode has the wrong number of frames.
    #[error("{path}: key '{key}' of {episode} has {got} frames, expected {expected}")]
    FrameCount {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The episode's name.
        episode: String,
        /// Frames the episode has.
        expected: usize,
        /// Frames the array has.
        got: usize,
    },
    /// The dataset's structure is not what its format requires.
    #[error("{path}: {problem}")]
    Malformed {
        /// The file or directory (or the part of it at fault).
        path: PathBuf,
        /// What is wrong, naming the key or episode.
        problem: String,
    },
    /// A requested key, filter key or option does not fit the dataset.
    #[error("{path}: {problem}")]
    Selection {
        /// The dataset.
        path: PathBuf,
        /// What was asked for and what exists.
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

impl From<gsr_atomic::WriteError> for DataError {
    fn from(e: gsr_atomic::WriteError) -> Self {
        DataError::Write {
            path: e.path,
            reason: e.reason,
        }
    }
}
