//! Errors of training and checkpoints.

use std::path::PathBuf;

use thiserror::Error;

/// What can go wrong in `gsr-learn`.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LearnError {
    /// The demonstrations cannot be trained on.
    #[error("{0}")]
    Data(String),
    /// The caller stopped the training (an interrupt).
    #[error("training cancelled")]
    Cancelled,
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint directory.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}
