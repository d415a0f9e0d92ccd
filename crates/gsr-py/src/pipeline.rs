//! Training, evaluation, subsets and results from Python, through the same
//! `gsr-pipeline` code as the command line: `gsr.TrainJob`, `gsr.train`,
//! `gsr.evaluate`, `gsr.subsets`, `gsr.write_results`, `gsr.results_table`, `gsr.plot_results`, `gsr.plot_study`.

use std::path::PathBuf;

use gsr_core::GsrParams;
use gsr_env::{Results, Skill};
use gsr_learn::iql::IqlConfig;
use gsr_learn::{Checkpoint, MlpConfig, PolicyConfig, PolicyModel, TrainConfig};
use gsr_pipeline::builtin::reference_tts;
use gsr_pipeline::{
    Actor, Bars, DataSpec, Evaluation, FeatureSpec, Observer, Quiet, Stoppable, WeightSource,
};
use gsr_sim::TaskKind;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{interruptible, json_to_py, on_threads, value_error};

/// A Python value (dict, list, number, string) as JSON.
pub(crate) fn py_to_json(v: &Bound<'_, PyAny>) -> PyResult<serde_json::Value> {
    let text: String = v
        .py()
        .import("json")?
        .call_method1("dumps", (v,))?
        .extract()?;
    serde_json::from_str(&text).map_err(value_error)
}

/// The embedding cache of a call: `cache_dir`, else the default place
/// `gsr weight --encoder` uses; none when `cache` is false.
pub(crate) fn embed_cache(
    cache: bool,
    cache_dir: Option<PathBuf>,
) -> Option<gsr_pipeline::embed_cache::EmbedCache> {
    use gsr_pipeline::embed_cache::EmbedCache;
    cache
        .then(|| cache_dir.or_else(EmbedCache::default_dir))
        .flatten()
        .map(EmbedCache::at)
}

/// What a long call shows: indicatif bars when `progress`, else nothing.
pub(crate) fn observer(progress: bool) -> Box<dyn Observer> {
    if progress {
        Box::new(Bars::new())
    } else {
        Box::new(Quiet)
    }
}

/// Copies every field of `over` onto `base`, recursing into objects.
fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                merge(b.entry(k).or_insert(serde_json::Value::Null), v);
            }
        }
        (b, o) => *b = o,
    }
}

/// `base` with the fields of the dict `over` (if any) replaced; unknown
/// fields are refused by name (`what` names the argument).
fn overlay<T: Serialize + DeserializeOwned>(
    base: T,
    over: Option<&Bound<'_, PyAny>>,
    what: &str,
) -> PyResult<T> {
    let Some(over) = over else {
        return Ok(base);
    };
    let mut value = serde_json::to_value(base).map_err(value_error)?;
    merge(&mut value, py_to_json(over)?);
    serde_json::from_value(value).map_err(|e| value_error(format!("{what}: {e}")))
}

/// A training job: the dataset, the frame weights, the policy and the
/// optimisation, exactly as `gsr train` takes them (the same job gives the
/// same checkpoint bytes through either door).
#[pyclass(module = "gsr._gsr", name = "TrainJob")]
pub struct PyTrainJob {
    job: gsr_pipeline::TrainJob,
}

#[pymethods]
impl PyTrainJob {
    /// `weights` is `"none"`, `"gsr"`, `"iql"`, a `.parquet` sidecar or
    /// `"labels"` (the scripted operators' step labels: wasted steps and failed
    /// episodes weigh 0, a reference for a perfect ranking of the recorded waste);
    /// `policy` is `"mlp"`, `"diffusion"` or a dict of policy settings
    /// (`{"net": {"kind": "mlp", "hidden": 128}}`); `gsr` and `iql` are dicts
    /// of GSR / IQL settings over their defaults; `steps`, `batch_size`, `lr`
    /// override the policy's default training settings; `train` is a dict of
    /// any further training settings. `image_keys` are the cameras the policy
    /// sees (with the default image encoders unless `policy` has `vision`);
    /// `policy_encoder` sees them through a frozen encoder instead, as
    /// `gsr train --policy-encoder` (`"tcn"`, `"resnet18=PATH"`, `"dinov2=PATH"`).
    #[new]
    #[pyo3(signature = (
        dataset, *, filter_key=None, obs_keys=None, image_keys=None, policy_encoder=None,
        format=None, weights="none", policy=None, seed=0, steps=None, batch_size=None, lr=None, gsr=None, iql=None, train=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dataset: PathBuf,
        filter_key: Option<String>,
        obs_keys: Option<Vec<String>>,
        image_keys: Option<Vec<String>>,
        policy_encoder: Option<&str>,
        format: Option<&Bound<'_, PyAny>>,
        weights: &str,
        policy: Option<&Bound<'_, PyAny>>,
        seed: u64,
        steps: Option<usize>,
        batch_size: Option<usize>,
        lr: Option<f64>,
        gsr: Option<&Bound<'_, PyAny>>,
        iql: Option<&Bound<'_, PyAny>>,
        train: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mut policy = match policy {
            None => PolicyConfig::named(MlpConfig::NAME).map_err(value_error)?,
            Some(p) => match p.extract::<String>() {
                Ok(name) => PolicyConfig::named(&name).map_err(value_error)?,
                Err(_) => {
                    let value = py_to_json(p)?;
                    let kind = value["net"]["kind"].as_str().unwrap_or(MlpConfig::NAME);
                    overlay(
                        PolicyConfig::named(kind).map_err(value_error)?,
                        Some(p),
                        "policy",
                    )?
                }
            },
        };
        let frozen_encoder = policy_encoder
            .map(gsr_pipeline::embed::EncoderSpec::parse)
            .transpose()
            .map_err(value_error)?;
        if image_keys.as_ref().is_some_and(|k| !k.is_empty())
            && policy.vision.is_none()
            && frozen_encoder.is_none()
        {
            policy.vision = Some(gsr_learn::policies::images::VisionConfig::default());
        }
        // A settings dict for another weight source would be dropped unread.
        for (given, name, used_by) in [(gsr, "gsr", "gsr"), (iql, "iql", "iql")] {
            let settings = given.is_some_and(|g| !g.is_none() && g.len().map_or(true, |n| n > 0));
            if settings && weights != used_by {
                return Err(value_error(format!(
                    "{name}= sets the {used_by} weights, but weights is '{weights}'; pass weights=\"{used_by}\" or leave {name}= out"
                )));
            }
        }
        let weights = match weights {
            "none" => WeightSource::None,
            "gsr" => WeightSource::Gsr {
                params: overlay(GsrParams::default(), gsr, "gsr")?,
                features: FeatureSpec::default(),
            },
            "iql" => WeightSource::iql(overlay(
                IqlConfig {
                    seed,
                    ..IqlConfig::default()
                },
                iql,
                "iql",
            )?),
            "labels" => WeightSource::Labels { waste: 0.0 },
            f if f.ends_with(".parquet") => WeightSource::Sidecar { path: f.into() },
            other => {
                return Err(value_error(format!(
                    "weights '{other}' is not none, gsr, iql, labels or a .parquet file"
                )));
            }
        };
        let defaults = TrainConfig::for_policy(&policy);
        let train_config = overlay(
            TrainConfig {
                steps: steps.unwrap_or(defaults.steps),
                batch_size: batch_size.unwrap_or(defaults.batch_size),
                lr: lr.unwrap_or(defaults.lr),
                seed,
                ..defaults
            },
            train,
            "train",
        )?;
        let job = gsr_pipeline::TrainJob {
            data: DataSpec {
                path: dataset,
                format: format
                    .map(|f| overlay(None, Some(f), "format"))
                    .transpose()?
                    .flatten(),
                filter_key,
                obs_keys,
                image_keys,
                frozen_encoder,
            },
            weights,
            policy,
            train: train_config,
        };
        job.validate().map_err(value_error)?;
        Ok(Self { job })
    }

    /// A job from a dict as `to_dict` returns it.
    #[staticmethod]
    fn from_dict(job: &Bound<'_, PyAny>) -> PyResult<Self> {
        let job: gsr_pipeline::TrainJob = serde_json::from_value(py_to_json(job)?)
            .map_err(|e| value_error(format!("job: {e}")))?;
        job.validate().map_err(value_error)?;
        Ok(Self { job })
    }

    /// A job file (`.toml` or `.json`) as `gsr train --print-config` writes it.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let job = gsr_pipeline::TrainJob::from_file(&path).map_err(value_error)?;
        Ok(Self { job })
    }

    /// The job as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.job.to_json().to_string())
    }

    /// The job as TOML (`gsr train --config` reads it).
    fn to_toml(&self) -> PyResult<String> {
        self.job.to_toml().map_err(value_error)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.job == other.job
    }

    fn __repr__(&self) -> String {
        format!(
            "TrainJob({}, weights {}, {} policy, {} steps, seed {})",
            self.job.data.path.display(),
            self.job.weights.label(),
            self.job.policy.kind(),
            self.job.train.steps,
            self.job.train.seed
        )
    }
}

/// A `TrainJob`, a dict of one, or a job file's path.
pub(crate) fn job_of(job: &Bound<'_, PyAny>) -> PyResult<gsr_pipeline::TrainJob> {
    if let Ok(j) = job.cast::<PyTrainJob>() {
        return Ok(j.borrow().job.clone());
    }
    if job.cast::<PyDict>().is_ok() {
        return PyTrainJob::from_dict(job).map(|j| j.job);
    }
    let path: PathBuf = job
        .extract()
        .map_err(|_| value_error("job must be a TrainJob, a dict or a job file's path"))?;
    PyTrainJob::load(path).map(|j| j.job)
}

/// Trains `job` (a `TrainJob`, its dict, or a job file) and writes the
/// checkpoint directory `out` (which must not exist; checked before any
/// work). Shows a progress bar on a terminal, else a line every quarter of the
/// steps, unless `progress=False`. Releases the GIL; Ctrl-C stops the
/// weighting or the training within a second (`KeyboardInterrupt`, nothing
/// written). Returns `out`.
#[pyfunction]
#[pyo3(signature = (job, out, *, progress=true, threads=None))]
fn train(
    py: Python<'_>,
    job: &Bound<'_, PyAny>,
    out: PathBuf,
    progress: bool,
    threads: Option<usize>,
) -> PyResult<PathBuf> {
    let job = job_of(job)?;
    let shown = observer(progress);
    interruptible(py, |stop| {
        let observer = Stoppable {
            inner: shown.as_ref(),
            stop,
        };
        on_threads(threads, || job.run(Some(&out), &observer))?.map_err(value_error)
    })?;
    Ok(out)
}

/// Scores a checkpoint directory or a scripted operator (`"better"`,
/// `"okay"`, `"worse"`) on a built-in task, as `gsr eval`: `rollouts` fixed
/// evaluation seeds from `seed`; `dataset` (a `gsr gen` file) gives the NP
/// reference. Returns the scores as a dict. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (checkpoint=None, *, operator=None, task=None, rollouts=50, seed=0, dataset=None, threads=None))]
#[allow(clippy::too_many_arguments)]
fn evaluate<'py>(
    py: Python<'py>,
    checkpoint: Option<PathBuf>,
    operator: Option<&str>,
    task: Option<&str>,
    rollouts: usize,
    seed: u64,
    dataset: Option<PathBuf>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let task = task
        .map(|t| {
            TaskKind::from_name(t)
                .ok_or_else(|| value_error(format!("task '{t}' is not maze or pick-place")))
        })
        .transpose()?;
    let actor = match (checkpoint, operator) {
        (Some(path), None) => Actor::Checkpoint(Box::new(
            py.detach(|| Checkpoint::load(&path)).map_err(value_error)?,
        )),
        (None, Some(name)) => Actor::Operator(Skill::from_name(name).ok_or_else(|| {
            value_error(format!("operator '{name}' is not better, okay or worse"))
        })?),
        _ => return Err(value_error("give a checkpoint or an operator (not both)")),
    };
    let scores = py
        .detach(|| {
            let reference = dataset.as_deref().map(reference_tts).transpose()?;
            let evaluation = Evaluation {
                task,
                rollouts,
                seed,
                reference,
            };
            on_threads(threads, || evaluation.run(&actor))
                .map_err(|e| gsr_pipeline::PipelineError::Invalid(e.to_string()))?
        })
        .map_err(value_error)?;
    json_to_py(py, &serde_json::to_string(&scores).map_err(value_error)?)
}

/// Normalised proficiency (paper §V), as `gsr eval` and `gsr demo` score it:
/// `(worse - tts) / (worse - better)` from the mean time to success `tts`
/// of a policy's successful rollouts and the worse and better operators'
/// mean demo lengths; 1 is as quick as the better operator, 0 as slow as the
/// worse. `None` when nothing succeeded (`tts` None) or the two operators
/// are equally quick.
#[pyfunction]
fn normalised_proficiency(tts: Option<f64>, worse: f64, better: f64) -> Option<f64> {
    gsr_sim::metrics::normalised_proficiency(tts, worse, better)
}

/// The waste AUC of frame `weights` against `waste` (one flag per frame:
/// a pause, a failed attempt or a detour, from the operators' step labels),
/// as `gsr sweep` and `gsr study` report it: the chance that a wasted frame
/// weighs less than a useful one, ties half (0.5 is chance). `None` without
/// frames of both kinds.
#[pyfunction]
fn waste_auc(weights: Vec<f32>, waste: Vec<bool>) -> PyResult<Option<f64>> {
    if weights.len() != waste.len() {
        return Err(value_error(format!(
            "{} weights for {} waste flags",
            weights.len(),
            waste.len()
        )));
    }
    Ok(gsr_env::stats::waste_auc(&weights, &waste))
}

/// The training subsets (`better`, `okay`, `worse`, `worse_okay`,
/// `worse_better`, `worse_better20`, `failed`) of episodes recorded by
/// `operators` (skill names) that succeeded where `success` says so
/// (default: all), as `gsr gen` writes them.
#[pyfunction]
#[pyo3(signature = (operators, success=None))]
fn subsets(
    operators: Vec<String>,
    success: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<(String, Vec<usize>)>> {
    Ok(gsr_env::subsets(&episodes_of(&operators, success)?))
}

/// The demo-count subset `worse<W>_better<B>[_failed<F>]` (the paper's
/// Table IV, and `worse0_better<B>`, the better-only ceiling of a
/// benchmark) of episodes as in [`subsets`]: the first `worse` successful
/// worse demos, the first `better` better ones and the first `failed`
/// unsuccessful attempts, as `gsr study --subsets` writes them; a
/// `ValueError` naming what is short when there are fewer.
#[pyfunction]
#[pyo3(signature = (operators, worse, better, failed=0, success=None))]
fn count_subset(
    operators: Vec<String>,
    worse: usize,
    better: usize,
    failed: usize,
    success: Option<&Bound<'_, PyAny>>,
) -> PyResult<(String, Vec<usize>)> {
    gsr_env::count_subset(&episodes_of(&operators, success)?, worse, better, failed)
        .map_err(value_error)
}

/// Episodes (operator, success) from skill names and optional success flags
/// (default: all successful).
fn episodes_of(
    operators: &[String],
    success: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<(Skill, bool)>> {
    let success = crate::success_flags(success)?.unwrap_or_else(|| vec![true; operators.len()]);
    if success.len() != operators.len() {
        return Err(value_error(format!(
            "{} success flags for {} operators",
            success.len(),
            operators.len()
        )));
    }
    operators
        .iter()
        .zip(success)
        .map(|(name, ok)| {
            Skill::from_name(name).map(|s| (s, ok)).ok_or_else(|| {
                value_error(format!("operator '{name}' is not better, okay or worse"))
            })
        })
        .collect()
}

/// A results dict checked against the shared schema.
fn results_of(results: &Bound<'_, PyAny>) -> PyResult<Results> {
    Results::from_json(&py_to_json(results)?.to_string()).map_err(value_error)
}

/// Writes a results dict (the `gsr-results/1` schema of `gsr demo`, which
/// `gsr plot-results` reads) atomically after checking it. A dict without
/// `provenance` gets one: this build, the date, the CPU, the Python
/// command line, and the fingerprint of each of `datasets` (paths, or
/// `(path, filter_key)` pairs) the results were trained on.
#[pyfunction]
#[pyo3(signature = (path, results, datasets=None))]
fn write_results(
    path: PathBuf,
    results: &Bound<'_, PyAny>,
    datasets: Option<Vec<DatasetArg>>,
) -> PyResult<()> {
    let mut results = results_of(results)?;
    if results.provenance.is_none() {
        let prints = datasets
            .unwrap_or_default()
            .into_iter()
            .map(|d| {
                let (path, filter_key) = match d {
                    DatasetArg::Path(p) => (p, None),
                    DatasetArg::Keyed(p, k) => (p, Some(k)),
                };
                gsr_pipeline::fingerprint(&DataSpec {
                    filter_key,
                    ..DataSpec::new(path)
                })
                .map_err(value_error)
            })
            .collect::<PyResult<Vec<_>>>()?;
        results.provenance = Some(gsr_env::Provenance::now(
            gsr_env::Provenance::command_line(),
            prints,
            rayon::current_num_threads(),
        ));
    }
    gsr_atomic::write_bytes(&path, results.to_json().as_bytes()).map_err(value_error)
}

/// A dataset as `write_results` takes it: a path, or a path and filter key.
#[derive(FromPyObject)]
enum DatasetArg {
    Keyed(PathBuf, String),
    Path(PathBuf),
}

/// The markdown table (SR and NP, mean ± std over seeds, per method) of a
/// results dict's runs on `subset`.
#[pyfunction]
#[pyo3(signature = (results, subset=None))]
fn results_table(results: &Bound<'_, PyAny>, subset: Option<&str>) -> PyResult<String> {
    Ok(results_of(results)?.table(subset))
}

/// Draws the SR / NP figure of each training subset of the results file
/// `path` into `out` (default: beside it), as `gsr plot-results`; returns
/// the files written.
#[pyfunction]
#[pyo3(signature = (path, out=None))]
fn plot_results(path: PathBuf, out: Option<PathBuf>) -> PyResult<Vec<PathBuf>> {
    let text = std::fs::read_to_string(&path)
        .map_err(|e| value_error(format!("{}: {e}", path.display())))?;
    let results =
        Results::from_json(&text).map_err(|e| value_error(format!("{}: {e}", path.display())))?;
    let figures = gsr_report::figures::results_figures(&results).map_err(value_error)?;
    let dir = out.unwrap_or_else(|| path.parent().map(PathBuf::from).unwrap_or_default());
    figures
        .into_iter()
        .map(|figure| {
            let file = dir.join(&figure.name);
            gsr_atomic::write_bytes(&file, &figure.png).map_err(value_error)?;
            Ok(file)
        })
        .collect()
}

/// Draws the study figures of each training subset of the results file
/// `path` into `out` (default: beside it), as `gsr study` draws its own
/// (the paper's Figs 7-9): SR and NP against beta1, one line per beta2 at
/// the alpha of `base`, as `beta-<subset>.png`, and against alpha at the
/// betas of `base`, as `alpha-<subset>.png`; the method `BC` is the dashed
/// baseline. `settings` maps each GSR method of the file to its
/// parameters (a dict of `default_params()` keys, missing ones at their
/// defaults, plus `alpha_used`: the alpha an `alpha="auto"` setting chose,
/// where known); methods it does not name are left out. `base` (same
/// keys; default: `default_params()`) is the setting the study's axes run
/// through. Returns the files written.
#[pyfunction]
#[pyo3(signature = (path, settings, out=None, base=None))]
fn plot_study(
    path: PathBuf,
    settings: &Bound<'_, PyDict>,
    out: Option<PathBuf>,
    base: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PathBuf>> {
    use gsr_report::study_figures::{StudySetting, study_figures};
    let text = std::fs::read_to_string(&path)
        .map_err(|e| value_error(format!("{}: {e}", path.display())))?;
    let results =
        Results::from_json(&text).map_err(|e| value_error(format!("{}: {e}", path.display())))?;
    let study_params = |what: &str, mut value: serde_json::Value| -> PyResult<_> {
        let alpha_used = value
            .as_object_mut()
            .and_then(|o| o.remove("alpha_used"))
            .and_then(|a| a.as_f64());
        let p: GsrParams =
            serde_json::from_value(value).map_err(|e| value_error(format!("{what}: {e}")))?;
        p.validate()
            .map_err(|e| value_error(format!("{what}: {e}")))?;
        Ok((p, alpha_used))
    };
    let mut params = std::collections::HashMap::new();
    for (method, value) in settings.iter() {
        let method: String = method.extract()?;
        let (p, alpha_used) = study_params(&format!("settings of {method}"), py_to_json(&value)?)?;
        let alpha_used = alpha_used.or(match p.alpha {
            gsr_core::Alpha::Value(a) => Some(a),
            gsr_core::Alpha::Auto => None,
        });
        params.insert(method, (p, alpha_used));
    }
    let dir = out.unwrap_or_else(|| path.parent().map(PathBuf::from).unwrap_or_default());
    let base = match base {
        Some(b) => study_params("base", py_to_json(b.as_any())?)?.0,
        None => GsrParams::default(),
    };
    let mut written = Vec::new();
    for subset in results.subsets() {
        let summaries = results.summary(subset.as_deref());
        let rows: Vec<StudySetting<'_>> = summaries
            .iter()
            .filter_map(|s| match params.get(&s.method) {
                Some((p, alpha_used)) => Some(StudySetting {
                    params: Some(p),
                    alpha_used: *alpha_used,
                    summary: s,
                }),
                None => (s.method == "BC").then_some(StudySetting {
                    params: None,
                    alpha_used: None,
                    summary: s,
                }),
            })
            .collect();
        let name = subset.as_deref().unwrap_or("all");
        for figure in study_figures(name, &rows, &base).map_err(value_error)? {
            let file = dir.join(&figure.name);
            gsr_atomic::write_bytes(&file, &figure.png).map_err(value_error)?;
            written.push(file);
        }
    }
    Ok(written)
}

/// Embeds the camera frames of `dataset` with `encoder` (`"tcn"`, trained
/// here on the frames; `"resnet18=PATH"`, `"resnet34=PATH"`,
/// `"resnet50=PATH"`, `"resnet=PATH"` for a torchvision or R3M checkpoint;
/// or `"dinov2=PATH"` for a DINOv2 ViT checkpoint),
/// as `gsr embed`. `obs_keys` are appended after the embeddings,
/// normalised by `feature_norm` and scaled to the embeddings' mean column
/// standard deviation (`"none"`: as stored). Returns a dict of numpy arrays (`features` float32,
/// `episode_ends`, `success`, `episode_index`) and `provenance` (a dict);
/// with `out`, also writes the `.npz` that `gsr weight` reads. Embeddings
/// are kept in the cache `gsr weight --encoder` uses (`cache_dir`, else its
/// default place), so a second call with the same dataset files and
/// settings reads them back; `cache=False` embeds again and keeps nothing.
/// Releases the GIL; Ctrl-C stops it within a second.
#[pyfunction]
#[pyo3(signature = (
    dataset, encoder="tcn", *, image_keys=None, obs_keys=None, feature_norm="zscore", filter_key=None,
    adapter=false, adapter_steps=2000, tcn_steps=1000, seed=0, batch_size=gsr_pipeline::embed::DEFAULT_BATCH,
    out=None, cache=true, cache_dir=None, progress=true, threads=None
))]
#[allow(clippy::too_many_arguments)]
fn embed<'py>(
    py: Python<'py>,
    dataset: PathBuf,
    encoder: &str,
    image_keys: Option<Vec<String>>,
    obs_keys: Option<Vec<String>>,
    feature_norm: &str,
    filter_key: Option<String>,
    adapter: bool,
    adapter_steps: usize,
    tcn_steps: usize,
    seed: u64,
    batch_size: usize,
    out: Option<PathBuf>,
    cache: bool,
    cache_dir: Option<PathBuf>,
    progress: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    use gsr_learn::vision::contrastive::ContrastiveConfig;
    use gsr_pipeline::embed::{EmbedJob, EncoderSpec};
    use numpy::IntoPyArray;
    let mut encoder = EncoderSpec::parse(encoder).map_err(value_error)?;
    if let EncoderSpec::Tcn { train, .. } = &mut encoder {
        train.steps = tcn_steps;
        train.seed = seed;
    }
    let obs_norm = feature_norm
        .parse::<gsr_data::FeatureNorm>()
        .map_err(|e| value_error(format!("feature_norm {e}")))?;
    let job = EmbedJob {
        image_keys,
        obs_keys: obs_keys.unwrap_or_default(),
        obs_norm,
        filter_key,
        adapter: adapter.then(|| ContrastiveConfig {
            steps: adapter_steps,
            seed,
            ..ContrastiveConfig::default()
        }),
        batch_size,
        ..EmbedJob::new(dataset, encoder)
    };
    if let Some(path) = &out {
        gsr_atomic::refuse_clashes(&[job.dataset.as_path()], &[path.as_path()])
            .map_err(value_error)?;
    }
    let cache = embed_cache(cache, cache_dir);
    let shown = observer(progress);
    let embedded = interruptible(py, |stop| {
        let observer = Stoppable {
            inner: shown.as_ref(),
            stop,
        };
        let embedded = on_threads(threads, || {
            gsr_pipeline::embed::embed(&job, cache.as_ref(), &observer)
        })?
        .map_err(value_error)?;
        if let Some(path) = &out {
            embedded.write(path).map_err(value_error)?;
        }
        Ok(embedded)
    })?;
    let dict = PyDict::new(py);
    dict.set_item("features", embedded.features.into_pyarray(py))?;
    dict.set_item("episode_ends", embedded.episode_ends.into_pyarray(py))?;
    dict.set_item("success", embedded.success.into_pyarray(py))?;
    dict.set_item("episode_index", embedded.episode_index.into_pyarray(py))?;
    let text = serde_json::to_string(&embedded.provenance).map_err(value_error)?;
    dict.set_item("provenance", json_to_py(py, &text)?)?;
    Ok(dict)
}

/// Adds this module's functions and classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTrainJob>()?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(subsets, m)?)?;
    m.add_function(wrap_pyfunction!(count_subset, m)?)?;
    m.add_function(wrap_pyfunction!(normalised_proficiency, m)?)?;
    m.add_function(wrap_pyfunction!(waste_auc, m)?)?;
    m.add_function(wrap_pyfunction!(write_results, m)?)?;
    m.add_function(wrap_pyfunction!(results_table, m)?)?;
    m.add_function(wrap_pyfunction!(plot_results, m)?)?;
    m.add_function(wrap_pyfunction!(plot_study, m)?)?;
    m.add_function(wrap_pyfunction!(embed, m)?)?;
    m.add("RESULTS_SCHEMA", gsr_env::results::RESULTS_SCHEMA)?;
    Ok(())
}
