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
    /// A policy, image-encoder or network setting is invalid (the message
    /// names it).
    #[error("{0}")]
    Config(String),
    /// An encoder's weights file cannot be read or written, or does not fit
    /// the network asked for (the message names the file).
    #[error("{0}")]
    Encoder(String),
    /// Camera frames do not fit what an encoder takes (the message names
    /// the camera or the size).
    #[error("{0}")]
    Frames(String),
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
