//! What a long run tells the person waiting for it: the weighting's stages,
//! training steps with their loss, and one line per finished run. The CLI
//! and the Python module show it with [`crate::progress::Bars`]; tests use
//! [`Quiet`].

/// Receives a run's progress. Every method has an empty default.
pub trait Observer: Sync {
    /// Where the GSR weighting reports its stages.
    fn weights_progress(&self) -> &dyn gsr_core::Progress {
        &gsr_core::NoProgress
    }
    /// A training of `steps` steps starts; `label` names it.
    fn training(&self, _label: &str, _steps: usize) {}
    /// A training step finished with this minibatch loss.
    fn step(&self, _step: usize, _loss: f32) {}
    /// The training finished.
    fn trained(&self) {}
    /// A line worth printing (a finished run's scores).
    fn line(&self, _text: &str) {}
    /// Whether the caller wants the run stopped: the weighting and the
    /// training look between blocks of work and steps, and stop with a
    /// cancellation error.
    fn cancelled(&self) -> bool {
        self.weights_progress().cancelled()
    }
}

impl dyn Observer + '_ {
    /// The per-step callback of a training loop: reports the step and
    /// stops the loop when the observer is cancelled.
    pub fn step_hook(&self) -> impl FnMut(usize, f32) -> std::ops::ControlFlow<()> + '_ {
        move |step, loss| {
            self.step(step, loss);
            if self.cancelled() {
                std::ops::ControlFlow::Break(())
            } else {
                std::ops::ControlFlow::Continue(())
            }
        }
    }
}

/// An [`Observer`] that shows what `inner` shows and stops when `stop`
/// says so (the Python module's Ctrl-C flag), in the weighting's stages as
/// in the training steps.
pub struct Stoppable<'a> {
    /// Shows the progress.
    pub inner: &'a dyn Observer,
    /// Says when to stop (only its [`gsr_core::Progress::cancelled`] is asked).
    pub stop: &'a dyn gsr_core::Progress,
}

impl gsr_core::Progress for Stoppable<'_> {
    fn begin(&self, stage: &'static str, total: u64) {
        self.inner.weights_progress().begin(stage, total);
    }
    fn advance(&self, units: u64) {
        self.inner.weights_progress().advance(units);
    }
    fn end(&self) {
        self.inner.weights_progress().end();
    }
    fn stage_done(&self, stage: &'static str) {
        self.inner.weights_progress().stage_done(stage);
    }
    fn cancelled(&self) -> bool {
        self.stop.cancelled()
    }
}

impl Observer for Stoppable<'_> {
    fn weights_progress(&self) -> &dyn gsr_core::Progress {
        self
    }
    fn training(&self, label: &str, steps: usize) {
        self.inner.training(label, steps);
    }
    fn step(&self, step: usize, loss: f32) {
        self.inner.step(step, loss);
    }
    fn trained(&self) {
        self.inner.trained();
    }
    fn line(&self, text: &str) {
        self.inner.line(text);
    }
}

/// An [`Observer`] that shows nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct Quiet;

impl Observer for Quiet {}
