//! The paper's hyperparameter analysis (Figs 7-9) and demo-count table
//! (Table IV) as one [`Protocol`]: GSR settings x training subsets x seeds,
//! each setting a method beside plain BC, scored on a built-in task. The
//! settings of a subset share one neighbour search; every finished run is
//! recorded in the study's directory, so a killed study continues where it
//! stopped.

use std::path::{Path, PathBuf};

use gsr_core::{Alpha, Beta2, GsrParams};
use gsr_env::MethodSummary;
use gsr_learn::{PolicyConfig, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::error::{PipelineError, invalid};
use crate::evaluate::Evaluation;
use crate::job::{DataSpec, FeatureSpec, WeightSource};
use crate::observer::Observer;
use crate::protocol::{Method, Protocol, ProtocolRun};

/// Which GSR settings a study trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Design {
    /// The paper's figures: every beta1 x beta2 at the base alpha, and every
    /// alpha at the base beta1 and beta2.
    Axes,
    /// Every alpha x beta1 x beta2.
    Grid,
}

/// A study's settings (stored in its directory as `study.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Study {
    /// The dataset (its filter key is replaced by each subset).
    pub data: DataSpec,
    /// Training subsets (robomimic filter keys).
    pub subsets: Vec<String>,
    /// The GSR parameters the settings vary from (stride, `K` and `M` stay).
    pub base: GsrParams,
    /// The features of the graph.
    pub features: FeatureSpec,
    /// beta1 values.
    pub beta1: Vec<f64>,
    /// beta2 values (numbers, or `auto`: the beta2 whose weights have the
    /// target effective share on each subset).
    pub beta2: Vec<Beta2>,
    /// alpha values (numbers, or `auto`: the alpha GSR chooses from each
    /// subset's graph).
    pub alpha: Vec<Alpha>,
    /// How the values combine.
    pub design: Design,
    /// Train plain BC beside the GSR settings (the baseline of every figure).
    pub bc: bool,
    /// Also train BC weighted by the scripted operators' step labels
    /// ([`LABELS`], [`WeightSource::Labels`]): what a perfect ranking of the
    /// recorded waste reaches with the same trainer.
    #[serde(default)]
    pub labels: bool,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// The policy every run trains.
    pub policy: PolicyConfig,
    /// The optimisation every run uses (its seed is replaced per run).
    pub train: TrainConfig,
    /// How every policy is scored.
    pub evaluation: Evaluation,
    /// How the dataset was made (e.g. the generating task, demo counts and
    /// seed), compared like every other field when a study is continued.
    #[serde(default)]
    pub origin: serde_json::Value,
}

/// SR and NP of one method on one subset, with its GSR setting.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettingResult {
    /// The subset.
    pub subset: String,
    /// The GSR setting (`None`: BC).
    pub params: Option<GsrParams>,
    /// The alpha its weights were computed with: the setting's own, or what
    /// `alpha: auto` chose on this subset (`None`: BC).
    pub alpha_used: Option<f64>,
    /// The beta2 its weights were computed with, likewise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub beta2_used: Option<f64>,
    /// Mean and std over the seeds.
    pub summary: MethodSummary,
}

/// What a study produced.
pub struct StudyRun {
    /// The protocol's runs, data and weights.
    pub run: ProtocolRun,
    /// One row per subset and method, in protocol order.
    pub settings: Vec<SettingResult>,
}

/// The table name of a GSR setting: `GSR a=1 b1=2 b2=1`, with `share=0.3`
/// after `b2=auto` when it aims at another share than the default,
/// `h=0.5` when the values have hindsight, `failed=exclude` when failed
/// episodes are excluded and `still=0.25` when still frames weigh 0 (so no
/// two settings share a name).
pub fn setting_name(p: &GsrParams) -> String {
    let share = p
        .auto_share
        .map_or(String::new(), |share| format!(" share={share}"));
    let hindsight = if p.hindsight == 0.0 {
        String::new()
    } else {
        format!(" h={}", p.hindsight)
    };
    let failed = match p.failed {
        gsr_core::FailedEpisodes::Reach => String::new(),
        other => format!(" failed={other}"),
    };
    let still = p
        .still
        .map_or(String::new(), |still| format!(" still={still}"));
    format!(
        "GSR a={} b1={} b2={}{share}{hindsight}{failed}{still}",
        p.alpha, p.beta1, p.beta2
    )
}

/// An I/O error naming its path.
fn io(path: &Path, e: std::io::Error) -> PipelineError {
    PipelineError::Invalid(format!("{}: {e}", path.display()))
}

/// The name of the BC baseline in a study.
pub const BC: &str = "BC";

/// The name of the step-label reference in a study ([`Study::labels`]).
pub const LABELS: &str = "labels";

impl Study {
    /// The GSR settings in the order they are trained, without repeats.
    pub fn settings(&self) -> Vec<GsrParams> {
        let with = |alpha: Alpha, beta1: f64, beta2: Beta2| self.base.at(alpha, beta1, beta2);
        let b = &self.base;
        let mut out: Vec<GsrParams> = Vec::new();
        let mut push = |p: GsrParams| {
            if !out.contains(&p) {
                out.push(p);
            }
        };
        match self.design {
            Design::Grid => {
                let grid = crate::weigh::Grid {
                    alpha: self.alpha.clone(),
                    beta1: self.beta1.clone(),
                    beta2: self.beta2.clone(),
                };
                grid.settings(&self.base).into_iter().for_each(&mut push);
            }
            Design::Axes => {
                for &b1 in &self.beta1 {
                    for &b2 in &self.beta2 {
                        push(with(b.alpha, b1, b2));
                    }
                }
                for &a in &self.alpha {
                    push(with(a, b.beta1, b.beta2));
                }
            }
        }
        out
    }

    /// Checks every setting before any work.
    pub fn validate(&self) -> Result<(), PipelineError> {
        if self.beta1.is_empty() && self.beta2.is_empty() && self.alpha.is_empty() {
            return invalid("the study lists no alpha, beta1 or beta2 values");
        }
        if self.design == Design::Grid
            && (self.beta1.is_empty() || self.beta2.is_empty() || self.alpha.is_empty())
        {
            return invalid("a grid study needs at least one alpha, beta1 and beta2 value");
        }
        let settings = self.settings();
        self.base.validate_grid(&settings)?;
        for p in settings {
            p.validate()?;
        }
        self.protocol(None).validate()
    }

    /// The protocol that runs the study: BC (when asked) and one method per
    /// setting; runs recorded under `dir/runs` when a directory is given.
    pub fn protocol(&self, dir: Option<&Path>) -> Protocol {
        let mut methods = Vec::new();
        if self.bc {
            methods.push(Method {
                name: BC.into(),
                weights: WeightSource::None,
            });
        }
        if self.labels {
            methods.push(Method {
                name: LABELS.into(),
                weights: WeightSource::Labels { waste: 0.0 },
            });
        }
        methods.extend(self.settings().into_iter().map(|params| Method {
            name: setting_name(&params),
            weights: WeightSource::Gsr {
                params,
                features: self.features.clone(),
            },
        }));
        Protocol {
            data: self.data.clone(),
            subsets: self.subsets.clone(),
            methods,
            seeds: self.seeds.clone(),
            policy: self.policy.clone(),
            train: self.train.clone(),
            evaluation: self.evaluation.clone(),
            checkpoints: None,
            runs: dir.map(|d| d.join("runs")),
            baseline_only: self
                .subsets
                .iter()
                .filter(|s| gsr_env::subsets::is_ceiling(s))
                .cloned()
                .collect(),
        }
    }

    /// Runs the study in `dir` (created if missing): a directory holding a
    /// `study.json` of the same settings continues where it stopped; one of
    /// other settings is refused.
    pub fn run(&self, dir: &Path, observer: &dyn Observer) -> Result<StudyRun, PipelineError> {
        self.validate()?;
        self.claim(dir)?;
        let protocol = self.protocol(Some(dir));
        let run = protocol.run(observer)?;
        let mut settings = Vec::new();
        for (subset, subset_run) in self.subsets.iter().zip(&run.subsets) {
            for summary in run.results.summary(Some(subset)) {
                let params = protocol
                    .methods
                    .iter()
                    .find(|m| m.name == summary.method)
                    .and_then(|m| match &m.weights {
                        WeightSource::Gsr { params, .. } => Some(params.clone()),
                        _ => None,
                    });
                let weights = subset_run.weights_of(&summary.method);
                let alpha_used = params.as_ref().and_then(|p| {
                    p.alpha
                        .value()
                        .or_else(|| weights?.alpha_choice.as_ref().map(|c| c.alpha))
                });
                let beta2_used = params.as_ref().and_then(|p| {
                    p.beta2
                        .value()
                        .or_else(|| weights?.beta2_choice.as_ref().map(|c| c.beta2))
                });
                settings.push(SettingResult {
                    subset: subset.clone(),
                    params,
                    alpha_used,
                    beta2_used,
                    summary,
                });
            }
        }
        Ok(StudyRun { run, settings })
    }

    /// Checks that `dir` can hold this study: it is missing, holds nothing
    /// but the study's own dataset, or holds a `study.json` of the same
    /// settings (the study is continued). Anything else is refused.
    pub fn check_dir(&self, dir: &Path) -> Result<(), PipelineError> {
        let file = dir.join("study.json");
        match std::fs::read_to_string(&file) {
            Ok(stored) => {
                let stored: Study = serde_json::from_str(&stored).map_err(|e| {
                    PipelineError::Invalid(format!("{}: not a study file: {e}", file.display()))
                })?;
                if stored != *self {
                    return invalid(format!(
                        "{}: holds a study with other settings; use a new directory (or the same flags to continue it)",
                        dir.display()
                    ));
                }
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if !dir.exists() {
                    return Ok(());
                }
                let own = (self.data.path.parent() == Some(dir))
                    .then(|| self.data.path.file_name())
                    .flatten();
                for entry in std::fs::read_dir(dir).map_err(|e| io(dir, e))? {
                    let name = entry.map_err(|e| io(dir, e))?.file_name();
                    if Some(name.as_os_str()) != own {
                        return invalid(format!(
                            "{}: exists and holds no study; choose a new directory",
                            dir.display()
                        ));
                    }
                }
                Ok(())
            }
            Err(e) => Err(io(&file, e)),
        }
    }

    /// Makes `dir` this study's ([`Study::check_dir`]): writes its
    /// `study.json` unless there is one, and creates `runs/`.
    fn claim(&self, dir: &Path) -> Result<(), PipelineError> {
        self.check_dir(dir)?;
        let file = dir.join("study.json");
        if !file.is_file() {
            let text = serde_json::to_string_pretty(self)
                .map_err(|e| PipelineError::Invalid(format!("study settings: {e}")))?;
            std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
            gsr_atomic::write_bytes(&file, text.as_bytes())?;
        }
        let runs: PathBuf = dir.join("runs");
        std::fs::create_dir_all(&runs).map_err(|e| io(&runs, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(design: Design) -> Study {
        Study {
            data: DataSpec::new("pp.hdf5"),
            subsets: vec!["worse_better20".into()],
            base: GsrParams::paper(),
            features: FeatureSpec::default(),
            beta1: vec![0.5, 2.0],
            beta2: vec![Beta2::Value(1.0), Beta2::Value(4.0)],
            alpha: vec![Alpha::Value(0.5), Alpha::Value(1.0)],
            design,
            bc: true,
            labels: false,
            seeds: vec![0],
            policy: PolicyConfig::mlp(Default::default()),
            train: TrainConfig::default(),
            evaluation: Evaluation {
                task: None,
                rollouts: 1,
                seed: 0,
                reference: None,
            },
            origin: serde_json::Value::Null,
        }
    }

    #[test]
    fn the_axes_design_crosses_the_betas_and_walks_alpha_without_repeats() {
        let names: Vec<String> = study(Design::Axes)
            .settings()
            .iter()
            .map(setting_name)
            .collect();
        assert_eq!(
            names,
            [
                "GSR a=1 b1=0.5 b2=1",
                "GSR a=1 b1=0.5 b2=4",
                "GSR a=1 b1=2 b2=1",
                "GSR a=1 b1=2 b2=4",
                "GSR a=0.5 b1=2 b2=1",
            ]
        );
        assert_eq!(study(Design::Grid).settings().len(), 8);
        let p = study(Design::Axes).protocol(None);
        assert_eq!(p.methods.len(), 6);
        assert_eq!(p.methods[0].weights, WeightSource::None);
    }

    #[test]
    fn excluded_failures_name_their_settings() {
        let p = GsrParams {
            failed: gsr_core::FailedEpisodes::Exclude,
            ..GsrParams::paper()
        };
        assert_eq!(setting_name(&p), "GSR a=1 b1=2 b2=1 failed=exclude");
        assert_eq!(setting_name(&GsrParams::paper()), "GSR a=1 b1=2 b2=1");
        assert_eq!(
            setting_name(&GsrParams::default()),
            "GSR a=0.5 b1=2 b2=auto h=0.5 failed=exclude still=0.25"
        );
        let off = GsrParams {
            still: None,
            ..GsrParams::default()
        };
        assert_eq!(
            setting_name(&off),
            "GSR a=0.5 b1=2 b2=auto h=0.5 failed=exclude"
        );
    }

    #[test]
    fn alpha_auto_is_a_setting_of_its_own_and_numbers_stay_numbers_in_study_json() {
        let mut s = study(Design::Axes);
        s.alpha.push(Alpha::Auto);
        let names: Vec<String> = s.settings().iter().map(setting_name).collect();
        assert_eq!(names.last().unwrap(), "GSR a=auto b1=2 b2=1");
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["alpha"], serde_json::json!([0.5, 1.0, "auto"]));
        let back: Study = serde_json::from_value(json).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn a_directory_of_other_settings_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let at = dir.path().join("s");
        let a = study(Design::Axes);
        a.claim(&at).unwrap();
        a.claim(&at).unwrap();
        let mut b = a.clone();
        b.beta1.push(8.0);
        let err = b.claim(&at).unwrap_err().to_string();
        assert!(err.contains("other settings"), "{err}");
        // A directory holding only the study's dataset is the study's.
        let own = dir.path().join("own");
        std::fs::create_dir(&own).unwrap();
        let mut c = a.clone();
        c.data = DataSpec::new(own.join("pp.hdf5"));
        std::fs::write(&c.data.path, "x").unwrap();
        c.claim(&own).unwrap();
        std::fs::write(dir.path().join("other"), "x").unwrap();
        let err = a.claim(dir.path()).unwrap_err().to_string();
        assert!(err.contains("holds no study"), "{err}");
    }
}
