//! Errors of the pipeline: each names the dataset, file, job field or
//! checkpoint at fault.

use thiserror::Error;

/// What can go wrong running a job, an evaluation or the protocol.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// Reading a dataset or writing weights failed.
    #[error(transparent)]
    Data(#[from] gsr_data::DataError),
    /// The GSR weighting refused its input.
    #[error(transparent)]
    Gsr(#[from] gsr_core::GsrError),
    /// Training or a checkpoint failed.
    #[error(transparent)]
    Learn(#[from] gsr_learn::LearnError),
    /// An output could not be written.
    #[error(transparent)]
    Write(#[from] gsr_atomic::WriteError),
    /// A job, evaluation or protocol setting is invalid.
    #[error("{0}")]
    Invalid(String),
}

/// Shorthand for an [`PipelineError::Invalid`] result.
pub(crate) fn invalid<T>(message: impl Into<String>) -> Result<T, PipelineError> {
    Err(PipelineError::Invalid(message.into()))
}
