//! The paper's Table I protocol on a built-in task: for every training
//! subset and method (BC, IQL-weighted, GSR-weighted, ...), train one policy
//! per seed with the same network and budget, score each on the same
//! evaluation seeds, and collect the runs in the shared results schema.
//! The weights of a subset and method are resolved once and reused by
//! every seed (they do not depend on the training seed), and the GSR
//! methods of a subset that differ only in alpha / beta share one
//! neighbour search. With a runs directory, every finished run is recorded
//! as it ends and a rerun reads it back instead of training again, so a
//! killed protocol continues where it stopped.

use std::path::{Path, PathBuf};

use gsr_env::provenance::{self, Build, Provenance};
use gsr_env::{Results, RunResult};
use gsr_learn::{PolicyConfig, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::demos::{TrainData, read_demos_observed};
use crate::error::{PipelineError, invalid};
use crate::evaluate::{BuiltIn, Evaluation, Scorer, proficiency};
use crate::fingerprint::fingerprint;
use crate::job::{DataSpec, TrainJob, WeightSource};
use crate::observer::Observer;
use crate::train::train_resolved;
use crate::weights::{SourceWeights, frame_weights_shared};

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
    /// Where each finished run is recorded (`<subset>-<method>-<seed>.json`
    /// below it); a run recorded there with the same job and evaluation is
    /// read back instead of trained again. None: nothing is recorded.
    #[serde(default)]
    pub runs: Option<PathBuf>,
    /// Subsets on which only the methods without weights (BC) train: the
    /// better-demos-only ceilings of a benchmark, where weighting has
    /// nothing to tell apart.
    #[serde(default)]
    pub baseline_only: Vec<String>,
}

/// A finished run as the runs directory keeps it: what made it and what it
/// scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunRecord {
    /// The training job (data, weights, policy, optimisation, seed).
    job: TrainJob,
    /// How it was scored.
    evaluation: Evaluation,
    /// Its scores.
    result: RunResult,
    /// Its loss curve.
    loss: Vec<(usize, f32)>,
    /// The build that trained and scored it (absent in records before 0.2).
    #[serde(default)]
    build: Option<Build>,
    /// The outside simulator that scored it ([`Scorer::outside`]); absent:
    /// the built-in tasks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scored_by: Option<String>,
}

impl RunRecord {
    /// The record at `path` if there is one; an error if it was made by
    /// other settings (a directory of one protocol is not reused by another).
    fn read(
        path: &Path,
        job: &TrainJob,
        evaluation: &Evaluation,
        scored_by: Option<&str>,
    ) -> Result<Option<Self>, PipelineError> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return invalid(format!("{}: {e}", path.display())),
        };
        let record: Self = serde_json::from_str(&text).map_err(|e| {
            PipelineError::Invalid(format!("{}: not a run record: {e}", path.display()))
        })?;
        if record.job != *job
            || record.evaluation != *evaluation
            || record.scored_by.as_deref() != scored_by
        {
            return invalid(format!(
                "{}: recorded with other settings than this run's; use a new directory",
                path.display()
            ));
        }
        Ok(Some(record))
    }
}

/// A file-name-safe form of a run's name: lower case, anything but
/// letters, digits, `.` and `-` becomes `_`.
pub fn run_slug(name: &str) -> String {
    name.chars()
        .map(|c| match c.to_ascii_lowercase() {
            c @ ('a'..='z' | '0'..='9' | '.' | '-') => c,
            _ => '_',
        })
        .collect()
}

/// The weights one method gave one subset.
#[derive(Debug, Clone)]
pub struct MethodWeights {
    /// The method's name.
    pub method: String,
    /// Its weights, and the automatic alpha's choice for a GSR method with
    /// `alpha: auto`.
    pub weighed: SourceWeights,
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

impl SubsetRun {
    /// Each training frame's operator (where the demos name one), in frame
    /// order: the order of every method's weights.
    pub fn frame_operators(&self) -> Vec<Option<&str>> {
        self.data
            .demos
            .episodes
            .iter()
            .zip(&self.data.operators)
            .flat_map(|(ep, op)| std::iter::repeat_n(op.as_deref(), ep.1.len()))
            .collect()
    }

    /// The weights `method` gave this subset, if it is one of the methods.
    pub fn weights_of(&self, method: &str) -> Option<&SourceWeights> {
        self.weights
            .iter()
            .find(|w| w.method == method)
            .map(|w| &w.weighed)
    }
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
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i]
                .iter()
                .any(|o| run_slug(&o.name) == run_slug(&m.name))
            {
                return invalid(format!("two methods are named {:?}", m.name));
            }
        }
        if self.evaluation.rollouts == 0 {
            return invalid("the number of rollouts must be at least 1");
        }
        Ok(())
    }

    /// Runs every subset x method x seed, scoring on the built-in tasks.
    pub fn run(&self, observer: &dyn Observer) -> Result<ProtocolRun, PipelineError> {
        self.run_scored(&BuiltIn, observer)
    }

    /// Runs every subset x method x seed, each trained policy scored by
    /// `scorer` (an outside simulator's needs the checkpoints directory).
    pub fn run_scored(
        &self,
        scorer: &dyn Scorer,
        observer: &dyn Observer,
    ) -> Result<ProtocolRun, PipelineError> {
        self.validate()?;
        if scorer.outside().is_some() && self.checkpoints.is_none() {
            return invalid(
                "this evaluator rolls out saved checkpoints: give the protocol a checkpoints directory",
            );
        }
        let mut results = Results::new("?", self.policy.kind(), self.evaluation.reference);
        let (mut subsets, mut curves) = (Vec::new(), Vec::new());
        let (mut datasets, mut builds) = (Vec::new(), vec![provenance::build()]);
        let mut waste_auc = serde_json::Map::new();
        for subset in &self.subsets {
            let data_spec = self.data.with_filter_key(subset);
            datasets.push(fingerprint(&data_spec)?);
            let data = read_demos_observed(&data_spec, observer)?;
            if subsets.is_empty() {
                results.task = scorer.task_name(&self.evaluation, data.task.as_deref());
            }
            let methods: Vec<&Method> = self
                .methods
                .iter()
                .filter(|m| !self.baseline_only.contains(subset) || m.weights == WeightSource::None)
                .collect();
            let sources: Vec<&WeightSource> = methods.iter().map(|m| &m.weights).collect();
            let resolved = frame_weights_shared(&data_spec, &data, &sources, observer)?;
            // How well each weighting ranks the operators' recorded waste.
            if let Some(labels) = &data.labels {
                let mut per_method = serde_json::Map::new();
                for (method, w) in methods.iter().zip(&resolved) {
                    if method.weights != WeightSource::None
                        && let Some(auc) = crate::labels::waste_auc(&w.weights, labels)
                    {
                        per_method.insert(method.name.clone(), auc.into());
                    }
                }
                waste_auc.insert(subset.clone(), per_method.into());
            }
            let mut weights = Vec::new();
            for (method, w) in methods.into_iter().zip(resolved) {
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
                    let name = run_slug(&format!("{subset}-{}-{seed}", method.name));
                    let record =
                        self.run_one(&job, &method.name, &name, &data, &w, scorer, observer)?;
                    let r = &record.result;
                    observer.line(&format!(
                        "{subset} {} seed {seed}: SR {:.2}, TTS {}, NP {} (trained in {:.1}s)",
                        method.name,
                        r.success_rate,
                        r.time_to_success.map_or("-".into(), |t| format!("{t:.0}")),
                        r.normalised_proficiency
                            .map_or("-".into(), |v| format!("{v:.2}")),
                        r.train_seconds.unwrap_or(0.0)
                    ));
                    let build = record.build.unwrap_or_else(|| Build {
                        version: "before 0.2".into(),
                        commit: None,
                        dirty: None,
                    });
                    if !builds.contains(&build) {
                        observer.line(&format!(
                            "{subset} {} seed {seed} was recorded by gsr {}, not by this build",
                            method.name,
                            build.describe()
                        ));
                        builds.push(build);
                    }
                    results.runs.push(record.result);
                    curves.push(LossCurve {
                        subset: subset.clone(),
                        method: method.name.clone(),
                        points: record.loss,
                    });
                }
                weights.push(MethodWeights {
                    method: method.name.clone(),
                    weighed: w,
                });
            }
            subsets.push(SubsetRun {
                subset: subset.clone(),
                data,
                weights,
            });
        }
        if !waste_auc.is_empty() {
            results.notes.insert("waste_auc".into(), waste_auc.into());
        }
        if builds.len() > 1 {
            // A continued run whose records come from other code states: the
            // file says so instead of passing them off as one code state's.
            results.notes.insert(
                "mixed_builds".into(),
                serde_json::to_value(&builds).unwrap_or_default(),
            );
        }
        results.provenance = Some(Provenance::now(
            Provenance::command_line(),
            datasets,
            rayon::current_num_threads(),
        ));
        Ok(ProtocolRun {
            results,
            subsets,
            curves,
        })
    }

    /// Trains and scores one run, or reads it back from the runs directory
    /// when it was recorded there before.
    #[allow(clippy::too_many_arguments)]
    fn run_one(
        &self,
        job: &TrainJob,
        method: &str,
        name: &str,
        data: &TrainData,
        weights: &SourceWeights,
        scorer: &dyn Scorer,
        observer: &dyn Observer,
    ) -> Result<RunRecord, PipelineError> {
        let record_path = self.runs.as_ref().map(|d| d.join(format!("{name}.json")));
        if let Some(path) = &record_path
            && let Some(mut record) =
                RunRecord::read(path, job, &self.evaluation, scorer.outside().as_deref())?
        {
            // Records of earlier versions carry the weight source's label.
            record.result.method = method.to_string();
            return Ok(record);
        }
        let trained = train_resolved(job, data, weights, observer)?;
        let saved = self.checkpoints.as_ref().map(|dir| dir.join(name));
        let checkpoint = match &saved {
            Some(at) => {
                if record_path.is_some() && at.is_dir() {
                    // Left by a run killed before its record was written:
                    // the same job writes the same bytes again.
                    std::fs::remove_dir_all(at)
                        .map_err(|e| PipelineError::Invalid(format!("{}: {e}", at.display())))?;
                }
                trained.checkpoint.save(at, &trained.log)?;
                Some(format!("checkpoints/{name}"))
            }
            None => None,
        };
        let s = &scorer.summary(&self.evaluation, trained.checkpoint, saved.as_deref())?;
        if s.rollouts != self.evaluation.rollouts {
            return invalid(format!(
                "{name}: the evaluator scored {} rollouts; the protocol asks for {}",
                s.rollouts, self.evaluation.rollouts
            ));
        }
        let record = RunRecord {
            job: job.clone(),
            evaluation: self.evaluation.clone(),
            result: RunResult {
                subset: job.data.filter_key.clone(),
                method: method.to_string(),
                seed: job.train.seed,
                success_rate: s.success_rate,
                time_to_success: s.time_to_success,
                normalised_proficiency: proficiency(s, self.evaluation.reference),
                rollouts: s.rollouts,
                train_seconds: Some(trained.log.seconds),
                final_loss: trained.log.loss.last().map(|l| l.1 as f64),
                checkpoint,
            },
            loss: trained.log.loss,
            build: Some(provenance::build()),
            scored_by: scorer.outside(),
        };
        if let Some(path) = &record_path {
            let text = serde_json::to_string_pretty(&record)
                .map_err(|e| PipelineError::Invalid(format!("run record: {e}")))?;
            gsr_atomic::write_bytes(path, text.as_bytes())?;
        }
        Ok(record)
    }
}
