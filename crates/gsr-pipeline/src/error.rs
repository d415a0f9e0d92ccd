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
    /// A built-in task's operators could not record the demos asked for.
    #[error(transparent)]
    Generate(#[from] gsr_sim::generate::TooFewSuccesses),
    /// A report page could not be drawn.
    #[error(transparent)]
    Report(#[from] gsr_report::ReportError),
    /// A job, evaluation or protocol setting is invalid.
    #[error("{0}")]
    Invalid(String),
    /// An error with what it happened to (a dataset, a file) in front; the
    /// message holds both, so every door shows the whole story.
    #[error("{context}: {cause}")]
    Context {
        /// What was being read or computed.
        context: String,
        /// What went wrong.
        cause: Box<PipelineError>,
    },
}

/// Puts what an error happened to in front of it ([`PipelineError::Context`]).
pub(crate) trait WithContext<T> {
    /// The error of `self`, if any, under `context()`.
    fn within(self, context: impl FnOnce() -> String) -> Result<T, PipelineError>;
}

impl<T, E: Into<PipelineError>> WithContext<T> for Result<T, E> {
    fn within(self, context: impl FnOnce() -> String) -> Result<T, PipelineError> {
        self.map_err(|e| PipelineError::Context {
            context: context(),
            cause: Box::new(e.into()),
        })
    }
}

/// Shorthand for an [`PipelineError::Invalid`] result.
pub(crate) fn invalid<T>(message: impl Into<String>) -> Result<T, PipelineError> {
    Err(refused(message))
}

/// Shorthand for an [`PipelineError::Invalid`] error (for `map_err`).
pub(crate) fn refused(message: impl Into<String>) -> PipelineError {
    PipelineError::Invalid(message.into())
}
