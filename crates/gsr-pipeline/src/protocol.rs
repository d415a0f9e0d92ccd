//! The paper's Table I protocol on a built-in task: for every training
//! subset and method (BC, IQL-weighted, GSR-weighted, ...), train one policy
//! per seed with the same network and budget, score each on the same
//! evaluation seeds, and collect the runs in the shared results schema.
//! The weights of a subset and method are resolved once and reused by
//! every seed (they do not depend on the training seed).

use std::path::PathBuf;

use gsr_env::{Results, RunResult};
use gsr_learn::{PolicyConfig, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::demos::{TrainData, read_demos};
use crate::error::{PipelineError, invalid};
use crate::evaluate::{Actor, Evaluation};
use crate::job::{DataSpec, TrainJob, WeightSource};
use crate::observer::Observer;
use crate::train::train_resolved;
use crate::weights::frame_weights;

/// A named way of weighting the training frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Method {
    /// The name in tables (`BC`, `IQL`, `GSR`).
    pub name: String,
    /// Its weights.
    pub weights: WeightSource,
}

/// The protocol's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// The dataset (its filter key is replaced by each subset).
    pub data: DataSpec,
    /// Training subsets (robomimic filter keys).
    pub subsets: Vec<String>,
    /// Methods, in table order.
    pub methods: Vec<Method>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// The policy every method trains.
    pub policy: PolicyConfig,
    /// The optimisation every method uses (its seed is replaced per run).
    pub train: TrainConfig,
    /// How every policy is scored.
    pub evaluation: Evaluation,
    /// Where the checkpoints go (`<subset>-<method>-<seed>` below it); none: not kept.
    pub checkpoints: Option<PathBuf>,
}

/// The weights one method gave one subset.
#[derive(Debug, Clone)]
pub struct MethodWeights {
    /// The method's name.
    pub method: String,
    /// One weight per training frame.
    pub weights: Vec<f32>,
}

/// The training data of one subset and every method's weights on it.
pub struct SubsetRun {
    /// The subset.
    pub subset: String,
    /// Its training data.
    pub data: TrainData,
    /// Each method's weights, in method order.
    pub weights: Vec<MethodWeights>,
}

/// Everything the protocol produced.
pub struct ProtocolRun {
    /// The runs, in the shared schema.
    pub results: Results,
    /// Per subset: the data and weights.
    pub subsets: Vec<SubsetRun>,
    /// The loss curve of every run, in run order.
    pub curves: Vec<LossCurve>,
}

/// One run's training curve.
#[derive(Debug, Clone)]
pub struct LossCurve {
    /// The subset.
    pub subset: String,
    /// The method.
    pub method: String,
    /// `(step, loss)` points.
    pub points: Vec<(usize, f32)>,
}

impl Protocol {
    /// Checks the settings before any work.
    pub fn validate(&self) -> Result<(), PipelineError> {
        if self.subsets.is_empty() || self.methods.is_empty() || self.seeds.is_empty() {
            return invalid("the protocol needs at least one subset, method and seed");
        }
        for m in &self.methods {
            let job = TrainJob {
                data: self.data.clone(),
                weights: m.weights.clone(),
                policy: self.policy.clone(),
                train: self.train.clone(),
            };
            job.validate()
                .map_err(|e| PipelineError::Invalid(format!("method {}: {e}", m.name)))?;
        }
        if self.evaluation.rollouts == 0 {
            return invalid("the number of rollouts must be at least 1");
        }
        Ok(())
    }

    /// Runs every subset x method x seed.
    pub fn run(&self, observer: &dyn Observer) -> Result<ProtocolRun, PipelineError> {
        self.validate()?;
        let mut results = Results::new(
            self.evaluation.task.map_or("?", |t| t.name()),
            self.policy.kind(),
            self.evaluation.reference,
        );
        let (mut subsets, mut curves) = (Vec::new(), Vec::new());
        for subset in &self.subsets {
            let data_spec = self.data.with_filter_key(subset);
            let data = read_demos(&data_spec)?;
            let mut weights = Vec::new();
            for method in &self.methods {
                let w = frame_weights(&data_spec, &data, &method.weights, observer)?;
                for &seed in &self.seeds {
                    let job = TrainJob {
                        data: data_spec.clone(),
                        weights: method.weights.clone(),
                        policy: self.policy.clone(),
                        train: TrainConfig {
                            seed,
                            ..self.train.clone()
                        },
                    };
                    let trained = train_resolved(&job, &data, &w, observer)?;
                    let name = format!("{subset}-{}-{seed}", method.name.to_lowercase());
                    let checkpoint = match &self.checkpoints {
                        Some(dir) => {
                            trained.checkpoint.save(&dir.join(&name), &trained.log)?;
                            Some(format!("checkpoints/{name}"))
                        }
                        None => None,
                    };
                    let scores = self
                        .evaluation
                        .run(&Actor::Checkpoint(Box::new(trained.checkpoint)))?;
                    let s = &scores.summary;
                    observer.line(&format!(
                        "{subset} {} seed {seed}: SR {:.2}, TTS {}, NP {} (trained in {:.1}s)",
                        method.name,
                        s.success_rate,
                        s.time_to_success.map_or("-".into(), |t| format!("{t:.0}")),
                        scores
                            .normalised_proficiency
                            .map_or("-".into(), |v| format!("{v:.2}")),
                        trained.log.seconds
                    ));
                    results.runs.push(RunResult {
                        subset: Some(subset.clone()),
                        method: method.name.clone(),
                        seed,
                        success_rate: s.success_rate,
                        time_to_success: s.time_to_success,
                        normalised_proficiency: scores.normalised_proficiency,
                        rollouts: s.rollouts,
                        train_seconds: Some(trained.log.seconds),
                        final_loss: trained.log.loss.last().map(|l| l.1 as f64),
                        checkpoint,
                    });
                    curves.push(LossCurve {
                        subset: subset.clone(),
                        method: method.name.clone(),
                        points: trained.log.loss,
                    });
                }
                weights.push(MethodWeights {
                    method: method.name.clone(),
                    weights: w,
                });
            }
            subsets.push(SubsetRun {
                subset: subset.clone(),
                data,
                weights,
            });
        }
        Ok(ProtocolRun {
            results,
            subsets,
            curves,
        })
    }
}
