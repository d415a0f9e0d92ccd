//! The Table I protocol from Python (`gsr.run_protocol`): gsr-pipeline's
//! `Protocol`, as `gsr demo` and `gsr study` run it (each subset's weights
//! resolved once, the GSR methods of a subset sharing one neighbour search,
//! every run recorded and read back when the protocol runs again), with its
//! policies scored on a built-in task or by a Python callable that rolls
//! each saved checkpoint out in any simulator.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use gsr_env::ReferenceTts;
use gsr_learn::Checkpoint;
use gsr_pipeline::builtin::reference_tts;
use gsr_pipeline::{
    DataSpec, Evaluation, Method, PipelineError, Protocol, Scorer, Stoppable, TrainJob,
    WeightSource,
};
use gsr_sim::{EvalSummary, TaskKind};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::pipeline::{job_of, observer};
use crate::{interruptible, json_to_py, on_threads, value_error};

/// A Python callable that scores a saved checkpoint:
/// `evaluate(checkpoint_dir) -> [(success, steps), ...]`, one pair per
/// rollout.
struct PythonScorer {
    evaluate: Py<PyAny>,
    task: String,
    /// What the callable raised, raised again as itself once the protocol
    /// has stopped.
    raised: Mutex<Option<PyErr>>,
}

impl Scorer for PythonScorer {
    fn task_name(&self, _evaluation: &Evaluation, _data_task: Option<&str>) -> String {
        self.task.clone()
    }

    fn outside(&self) -> Option<String> {
        Some(format!("evaluate= on {}", self.task))
    }

    fn summary(
        &self,
        _evaluation: &Evaluation,
        _checkpoint: Checkpoint,
        saved: Option<&Path>,
    ) -> Result<EvalSummary, PipelineError> {
        let dir = saved.ok_or_else(|| {
            PipelineError::Invalid("evaluate= rolls out saved checkpoints".into())
        })?;
        let outcomes = Python::attach(|py| -> PyResult<Vec<(bool, usize)>> {
            self.evaluate
                .call1(py, (dir.to_string_lossy().into_owned(),))?
                .extract(py)
                .map_err(|e| {
                    value_error(format!(
                        "evaluate({}) returned no list of (success, steps) pairs: {e}",
                        dir.display()
                    ))
                })
        });
        match outcomes {
            Ok(outcomes) => Ok(EvalSummary::of_outcomes(outcomes)),
            Err(e) => {
                let text = format!("evaluate({}): {e}", dir.display());
                *self.raised.lock().expect("the error slot is not poisoned") = Some(e);
                Err(PipelineError::Invalid(text))
            }
        }
    }
}

/// `seeds=` as Python gives it: a count (seeds `0..n`) or the seeds.
#[derive(FromPyObject)]
enum SeedsArg {
    Count(u64),
    Listed(Vec<u64>),
}

/// `reference=` as Python gives it: `"dataset"` (the NP reference of the
/// dataset's worse and better operators) or `{"worse": .., "better": ..}`.
#[derive(FromPyObject)]
enum ReferenceArg {
    Named(String),
    Given {
        #[pyo3(item)]
        worse: f64,
        #[pyo3(item)]
        better: f64,
    },
}

/// The methods of `methods` (name -> `TrainJob`, in order) and the job
/// they share: their data, policy and optimisation must agree (the seed and
/// filter key apart), since every method of a table trains the same policy
/// on the same demos. The shared job keeps the first job's filter key (the
/// default subset) and seed 0.
fn methods_of(methods: &Bound<'_, PyDict>) -> PyResult<(TrainJob, Vec<Method>)> {
    let mut jobs: Vec<(String, TrainJob)> = Vec::new();
    for (name, job) in methods.iter() {
        jobs.push((name.extract()?, job_of(&job)?));
    }
    let Some((first_name, first)) = jobs.first() else {
        return Err(value_error("methods: give at least one method"));
    };
    let shared = |j: &TrainJob| {
        let mut j = j.clone();
        j.data.filter_key = first.data.filter_key.clone();
        j.train.seed = 0;
        j.weights = WeightSource::None;
        j
    };
    let common = shared(first);
    if let Some((name, _)) = jobs[1..].iter().find(|(_, job)| shared(job) != common) {
        return Err(value_error(format!(
            "methods: '{name}' trains another policy or on other data than '{first_name}';              the methods of one protocol differ only in their weights"
        )));
    }
    let methods = jobs
        .into_iter()
        .map(|(name, job)| Method {
            name,
            weights: job.weights,
        })
        .collect();
    Ok((common, methods))
}

/// `reference=` resolved against the dataset at `data`.
fn reference_of(
    py: Python<'_>,
    reference: Option<ReferenceArg>,
    data: &Path,
) -> PyResult<Option<ReferenceTts>> {
    match reference {
        None => Ok(None),
        Some(ReferenceArg::Given { worse, better }) => Ok(Some(ReferenceTts { worse, better })),
        Some(ReferenceArg::Named(name)) if name == "dataset" => py
            .detach(|| reference_tts(data))
            .map(Some)
            .map_err(value_error),
        Some(ReferenceArg::Named(other)) => Err(value_error(format!(
            "reference '{other}' is not \"dataset\", a dict of worse and better or None"
        ))),
    }
}

/// Runs the paper's Table I protocol: for every subset, method and seed,
/// train the method's policy and score it, as `gsr demo` and `gsr study`
/// do; returns the results dict (the `gsr-results/1` schema, with
/// provenance: `write_results`, `results_table` and `plot_results` take it).
///
/// `methods` maps each method's name (in table order) to a `TrainJob` (or
/// its dict or file): they differ only in their weights. `subsets`: the
/// training subsets (robomimic filter keys; default: the jobs' filter
/// key); `baseline_only`: subsets on which only methods without weights
/// train (a better-only ceiling); `seeds`: a count (0..n) or a list. Each
/// subset's weights are computed once and GSR methods that differ only in
/// alpha / beta share one neighbour search.
///
/// Scoring: without `evaluate`, `rollouts` rollouts from `eval_seed` on the
/// built-in `task` (default: the one the dataset was made on), as `gsr
/// eval`. With `evaluate`, a callable `evaluate(checkpoint_dir)` that rolls
/// the saved checkpoint out in any simulator (e.g. through `gsr.Policy`)
/// and returns one `(success, steps)` pair per rollout, `rollouts` of them;
/// `task` is then the name the results carry. NP is computed from the mean
/// steps to success against `reference`: `"dataset"` (the worse and better
/// operators' mean demo lengths, attribute `operator`), a dict `{"worse":
/// .., "better": ..}`, or None (no NP).
///
/// `out` (needed with `evaluate`) keeps the checkpoints (`out/checkpoints`)
/// and a record of every finished run (`out/runs`): run again with the same
/// settings, the protocol reads finished runs back instead of training
/// them, so a stopped protocol continues. Releases the GIL while training;
/// Ctrl-C stops it (`KeyboardInterrupt`); an exception raised by
/// `evaluate` stops it and is raised again as itself.
#[pyfunction]
#[pyo3(signature = (
    methods, *, subsets=None, baseline_only=None, seeds=SeedsArg::Count(3), rollouts=50,
    eval_seed=0, task=None, evaluate=None, reference=None, out=None, progress=true, threads=None
))]
#[allow(clippy::too_many_arguments)]
fn run_protocol<'py>(
    py: Python<'py>,
    methods: &Bound<'py, PyDict>,
    subsets: Option<Vec<String>>,
    baseline_only: Option<Vec<String>>,
    seeds: SeedsArg,
    rollouts: usize,
    eval_seed: u64,
    task: Option<String>,
    evaluate: Option<Py<PyAny>>,
    reference: Option<ReferenceArg>,
    out: Option<PathBuf>,
    progress: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let (shared, methods) = methods_of(methods)?;
    let subsets = subsets.unwrap_or_else(|| shared.data.filter_key.iter().cloned().collect());
    if subsets.is_empty() {
        return Err(value_error(
            "subsets: give the training subsets (filter keys), or jobs with a filter key",
        ));
    }
    let builtin_task = match (&evaluate, &task) {
        (None, Some(name)) => Some(TaskKind::from_name(name).ok_or_else(|| {
            value_error(format!(
                "task '{name}' is not a built-in task (maze or pick-place); \
                 another simulator's policies are scored by evaluate="
            ))
        })?),
        _ => None,
    };
    let evaluation = Evaluation {
        task: builtin_task,
        rollouts,
        seed: eval_seed,
        reference: reference_of(py, reference, &shared.data.path)?,
    };
    let protocol = Protocol {
        data: DataSpec {
            filter_key: None,
            ..shared.data
        },
        subsets,
        methods,
        seeds: match seeds {
            SeedsArg::Count(n) => (0..n).collect(),
            SeedsArg::Listed(seeds) => seeds,
        },
        policy: shared.policy,
        train: shared.train,
        evaluation,
        checkpoints: out.as_ref().map(|dir| dir.join("checkpoints")),
        runs: out.as_ref().map(|dir| dir.join("runs")),
        baseline_only: baseline_only.unwrap_or_default(),
    };
    let scorer = match evaluate {
        Some(evaluate) => Some(PythonScorer {
            evaluate,
            task: task.ok_or_else(|| {
                value_error("task: name the task evaluate= scores (the results carry it)")
            })?,
            raised: Mutex::new(None),
        }),
        None => None,
    };
    if scorer.is_some() && out.is_none() {
        return Err(value_error(
            "evaluate= rolls out saved checkpoints: give out= (a directory)",
        ));
    }
    protocol.validate().map_err(value_error)?;
    if let Some(dir) = &out {
        for sub in ["checkpoints", "runs"] {
            std::fs::create_dir_all(dir.join(sub))
                .map_err(|e| value_error(format!("{}: {e}", dir.join(sub).display())))?;
        }
    }
    let shown = observer(progress);
    let run = interruptible(py, |stop| {
        let observer = Stoppable {
            inner: shown.as_ref(),
            stop,
        };
        on_threads(threads, || match &scorer {
            Some(s) => protocol.run_scored(s, &observer),
            None => protocol.run(&observer),
        })
    })?;
    let raised = scorer.and_then(|s| s.raised.into_inner().ok().flatten());
    let run = match (run, raised) {
        (Ok(run), _) => run,
        (Err(_), Some(e)) => return Err(e),
        (Err(e), None) => return Err(value_error(e)),
    };
    json_to_py(py, &run.results.to_json())
}

/// Adds `run_protocol`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_protocol, m)?)
}
