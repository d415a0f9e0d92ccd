//! Scoring a checkpoint or a scripted operator on a built-in task: SR, TTS
//! and NP over fixed evaluation seeds (paper §V), with every mismatch
//! between checkpoint and task refused before the first step.

use std::path::Path;

use gsr_env::{ReferenceTts, Skill};
use gsr_learn::{Agent, Checkpoint};
use gsr_sim::generate::eval_seeds;
use gsr_sim::{
    Episode, EvalSummary, Policy, Task, TaskKind, evaluate, normalised_proficiency, render_into,
    renders,
};
use serde::{Deserialize, Serialize};

use crate::error::{PipelineError, invalid};

/// What acts.
#[derive(Debug, Clone)]
pub enum Actor {
    /// A trained policy.
    Checkpoint(Box<Checkpoint>),
    /// A task's scripted operator.
    Operator(Skill),
}

/// How to score: on which task, how many rollouts, from which seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// The task (default: the checkpoint's).
    pub task: Option<TaskKind>,
    /// Rollouts, one per evaluation seed.
    pub rollouts: usize,
    /// Base of the evaluation seeds (a stream apart from the demos' seeds).
    pub seed: u64,
    /// NP reference times (none: no NP).
    pub reference: Option<ReferenceTts>,
}

/// The scores of one actor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scores {
    /// The task.
    pub task: &'static str,
    /// SR, TTS and rollouts.
    #[serde(flatten)]
    pub summary: EvalSummary,
    /// NP, when there is a reference and a success.
    pub normalised_proficiency: Option<f64>,
    /// The reference it was computed with.
    pub reference_tts: Option<ReferenceTts>,
}

impl Evaluation {
    /// The task `actor` is scored on: the one asked for, else the
    /// checkpoint's. A checkpoint that names no built-in task needs one.
    pub fn task_for(&self, actor: &Actor) -> Result<TaskKind, PipelineError> {
        let recorded = match actor {
            Actor::Checkpoint(c) => c.config.task.as_deref(),
            Actor::Operator(_) => None,
        };
        match (self.task, recorded) {
            (Some(t), _) => Ok(t),
            (None, Some(name)) => TaskKind::from_name(name).ok_or_else(|| {
                PipelineError::Invalid(format!(
                    "the checkpoint's task '{name}' is not a built-in task; name one"
                ))
            }),
            (None, None) => match actor {
                Actor::Checkpoint(_) => invalid(
                    "the checkpoint records no built-in task (it was not trained on a `gsr gen` dataset); name the task",
                ),
                Actor::Operator(_) => invalid("name the task whose operator to score"),
            },
        }
    }

    /// Rolls `actor` out on the evaluation seeds (in parallel on the current
    /// rayon pool; the scores do not depend on the thread count).
    pub fn run(&self, actor: &Actor) -> Result<Scores, PipelineError> {
        if self.rollouts == 0 {
            return invalid("the number of rollouts must be at least 1");
        }
        let kind = self.task_for(actor)?;
        let seeds = eval_seeds(self.seed, self.rollouts);
        let make: Box<dyn Fn() -> Box<dyn Policy> + Sync + '_> = match actor {
            Actor::Checkpoint(c) => {
                check_fits(c, kind, seeds[0])?;
                Box::new(move || Box::new(Agent::new((**c).clone())) as Box<dyn Policy>)
            }
            Actor::Operator(skill) => Box::new(move || Task(kind).operator(*skill)),
        };
        let episodes = evaluate(&seeds, || Task(kind).env(), &make, false);
        Ok(Scores::of(kind, &episodes, self.reference))
    }
}

/// What scores the policies a [`crate::Protocol`] trains: the built-in
/// tasks ([`Evaluation`] itself), or an outside simulator
/// (`gsr.run_protocol(..., evaluate=...)`: a Python callable rolling a saved
/// checkpoint out in robosuite, Meta-World or the user's own). The protocol
/// computes NP from the rollouts' summary with the evaluation's reference,
/// so every scorer's runs read alike.
pub trait Scorer: Sync {
    /// The task the results name, for demos of `data_task` (the built-in
    /// task a `gsr gen` dataset records).
    fn task_name(&self, evaluation: &Evaluation, data_task: Option<&str>) -> String;

    /// The outside simulator that scores, by name (none: the built-in
    /// tasks). An outside scorer rolls out the checkpoint saved on disk, so
    /// the protocol needs a checkpoints directory; each run records who
    /// scored it, and a run another scorer recorded is not read back.
    fn outside(&self) -> Option<String>;

    /// SR and TTS of `checkpoint` (saved at `saved` when the protocol keeps
    /// checkpoints) over `evaluation`'s rollouts.
    fn summary(
        &self,
        evaluation: &Evaluation,
        checkpoint: Checkpoint,
        saved: Option<&Path>,
    ) -> Result<EvalSummary, PipelineError>;
}

/// The built-in tasks' scorer: [`Evaluation::run`] on the evaluation's task
/// (else the checkpoint's, which is the demos').
pub struct BuiltIn;

impl Scorer for BuiltIn {
    fn task_name(&self, evaluation: &Evaluation, data_task: Option<&str>) -> String {
        evaluation
            .task
            .map(|t| t.name())
            .or(data_task)
            .unwrap_or("?")
            .to_string()
    }

    fn outside(&self) -> Option<String> {
        None
    }

    fn summary(
        &self,
        evaluation: &Evaluation,
        checkpoint: Checkpoint,
        _saved: Option<&Path>,
    ) -> Result<EvalSummary, PipelineError> {
        Ok(evaluation
            .run(&Actor::Checkpoint(Box::new(checkpoint)))?
            .summary)
    }
}

impl Scores {
    /// The scores of `episodes` on `kind`: SR and TTS, and NP against
    /// `reference` when there is one (paper §V). Every scorer of rollouts
    /// (`gsr eval`, `gsr.score_rollouts`) comes here.
    pub fn of(kind: TaskKind, episodes: &[Episode], reference: Option<ReferenceTts>) -> Self {
        Self::summarised(kind, EvalSummary::of(episodes), reference)
    }

    /// The scores of rollouts summarised as `summary` on `kind`, NP against
    /// `reference` when there is one.
    pub fn summarised(
        kind: TaskKind,
        summary: EvalSummary,
        reference: Option<ReferenceTts>,
    ) -> Self {
        Self {
            task: kind.name(),
            normalised_proficiency: proficiency(&summary, reference),
            summary,
            reference_tts: reference,
        }
    }
}

/// NP of rollouts summarised as `summary` against `reference` (paper §V;
/// none without a reference or a success): the one place scores and
/// protocol runs take it from.
pub fn proficiency(summary: &EvalSummary, reference: Option<ReferenceTts>) -> Option<f64> {
    reference.and_then(|r| normalised_proficiency(summary.time_to_success, r.worse, r.better))
}

/// Refuses a checkpoint whose observations or actions do not fit `kind`.
fn check_fits(c: &Checkpoint, kind: TaskKind, seed: u64) -> Result<(), PipelineError> {
    let mut env = Task(kind).env();
    let mut obs = env.reset(seed);
    let trained_on = c
        .config
        .task
        .as_deref()
        .unwrap_or("a dataset of no built-in task");
    let agent = Agent::new(c.clone());
    for key in agent.image_keys() {
        if renders(key).is_none() {
            return invalid(format!(
                "the checkpoint sees '{}' ({}x{}x{}); {} renders square RGB frames of {}",
                key.name,
                key.height,
                key.width,
                key.channels,
                kind.name(),
                gsr_env::Camera::ALL.map(|c| c.image_key()).join(" and ")
            ));
        }
    }
    render_into(&env, agent.image_keys(), &mut obs);
    agent.check(&obs).map_err(|e| {
        PipelineError::Invalid(format!(
            "the checkpoint (trained on {trained_on}) cannot act in {}: {e}",
            kind.name()
        ))
    })?;
    if env.action_dim() != c.config.action_dim {
        return invalid(format!(
            "the checkpoint (trained on {trained_on}) outputs {} action values; {} takes {}",
            c.config.action_dim,
            kind.name(),
            env.action_dim()
        ));
    }
    Ok(())
}
