//! Running a [`TrainJob`]: read the demos, resolve the weights, train, save.
//! The one code path behind `gsr train`, `gsr demo`, `gsr.train` and the
//! simulator suites.

use std::path::Path;

use gsr_learn::{Checkpoint, Provenance, TrainLog};

use crate::demos::{TrainData, read_demos_observed};
use crate::error::{PipelineError, invalid};
use crate::job::TrainJob;
use crate::observer::Observer;
use crate::weights::{SourceWeights, frame_weights_shared};

/// A trained policy and its loss curve.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The checkpoint (also written to disk when an output was given).
    pub checkpoint: Checkpoint,
    /// The loss curve and the time it took.
    pub log: TrainLog,
    /// Training frames.
    pub frames: usize,
    /// Training episodes.
    pub episodes: usize,
}

/// Refuses an output directory before any work: it must not exist, and its
/// parent must be an existing directory.
pub fn check_new_dir(out: &Path) -> Result<(), PipelineError> {
    if out.exists() {
        return invalid(format!(
            "{}: already exists; choose a new directory",
            out.display()
        ));
    }
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return invalid(format!(
            "{}: its parent {} is not an existing directory",
            out.display(),
            parent.display()
        ));
    }
    let probe = can_create_in(parent);
    if let Err(e) = probe {
        return invalid(format!(
            "{}: cannot write in {}: {e}",
            out.display(),
            parent.display()
        ));
    }
    Ok(())
}

/// Whether a file can be created in `dir` (created and removed at once).
fn can_create_in(dir: &Path) -> std::io::Result<()> {
    let path = dir.join(format!(".gsr-probe-{}", std::process::id()));
    std::fs::File::create(&path)?;
    std::fs::remove_file(&path)
}

/// Trains `job` on demos and weights already resolved from it (see
/// [`TrainJob::run`]); the protocol reuses one resolution across seeds. The
/// alpha and beta2 an automatic choice settled on are recorded in the
/// checkpoint.
pub fn train_resolved(
    job: &TrainJob,
    data: &TrainData,
    weights: &SourceWeights,
    observer: &dyn Observer,
) -> Result<Trained, PipelineError> {
    let about = Provenance {
        obs_layout: data.layout.clone(),
        weights: job.weights.label(),
        alpha_used: weights.alpha_choice.as_ref().map(|c| c.alpha),
        beta2_used: weights.beta2_choice.as_ref().map(|c| c.beta2),
        task: data.task.clone(),
        job: Some(job.to_json()),
        frozen: data.frozen.clone(),
    };
    observer.training(
        &format!("{} ({})", job.weights.label(), job.policy.kind()),
        job.train.steps,
    );
    let result = Checkpoint::train(
        &data.demos,
        &weights.weights,
        &job.policy,
        &job.train,
        about,
        observer.step_hook(),
    );
    observer.trained();
    let (checkpoint, log) = result?;
    Ok(Trained {
        checkpoint,
        log,
        frames: data.demos.frames(),
        episodes: data.demos.episodes.len(),
    })
}

impl TrainJob {
    /// Validates the job, checks `out` (when given) before any work, reads
    /// the demos, resolves the weights, trains and writes the checkpoint.
    pub fn run(
        &self,
        out: Option<&Path>,
        observer: &dyn Observer,
    ) -> Result<Trained, PipelineError> {
        self.validate()?;
        if let Some(out) = out {
            check_new_dir(out)?;
            let mut inputs = vec![self.data.path.as_path()];
            if let crate::job::WeightSource::Sidecar { path } = &self.weights {
                inputs.push(path);
            }
            gsr_atomic::refuse_clashes(&inputs, &[out])?;
        }
        let data = read_demos_observed(&self.data, observer)?;
        let weights = frame_weights_shared(&self.data, &data, &[&self.weights], observer)?;
        let trained = train_resolved(self, &data, &weights[0], observer)?;
        if let Some(out) = out {
            trained.checkpoint.save(out, &trained.log)?;
        }
        Ok(trained)
    }
}
