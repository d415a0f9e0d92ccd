//! The one `results.json` schema: trained-and-evaluated policies of the
//! Table I protocol, written by `gsr demo`, the simulator suites (through
//! the Python module) and read by `gsr plot-results`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::provenance::Provenance;
use crate::stats::{PairedDifference, mean_sd, wilson_95};

/// The schema tag every results file carries.
pub const RESULTS_SCHEMA: &str = "gsr-results/1";

/// Mean time to success of the worst and best operators' demos, the NP
/// reference (paper §V).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceTts {
    /// The worse operator's mean demo length.
    pub worse: f64,
    /// The better operator's mean demo length.
    pub better: f64,
}

/// One trained and evaluated policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunResult {
    /// The training subset (filter key), when the dataset has several.
    #[serde(default)]
    pub subset: Option<String>,
    /// Method (`BC`, `IQL`, `GSR`, ...).
    pub method: String,
    /// Training seed.
    pub seed: u64,
    /// Success rate over the evaluation rollouts.
    pub success_rate: f64,
    /// Mean steps to success (`None`: no success).
    pub time_to_success: Option<f64>,
    /// Normalised proficiency (`None`: no success, or no reference).
    pub normalised_proficiency: Option<f64>,
    /// Evaluation rollouts.
    pub rollouts: usize,
    /// Training time, seconds.
    #[serde(default)]
    pub train_seconds: Option<f64>,
    /// Last logged training loss.
    #[serde(default)]
    pub final_loss: Option<f64>,
    /// The checkpoint directory, relative to the results file where possible.
    #[serde(default)]
    pub checkpoint: Option<String>,
}

/// A results file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Results {
    /// [`RESULTS_SCHEMA`].
    pub schema: String,
    /// The task (a built-in task or a simulator task name).
    pub task: String,
    /// The policy network (`mlp`, `diffusion`).
    pub policy: String,
    /// NP reference times.
    pub reference_tts: Option<ReferenceTts>,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// Anything else worth keeping (demo lengths, timings).
    #[serde(default)]
    pub notes: BTreeMap<String, serde_json::Value>,
    /// Where the results came from (absent in files written before 0.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// SR and NP of one method on one subset over its runs (training seeds):
/// means, sample standard deviations, and the Wilson interval of SR over
/// every rollout of every run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Runs (seeds).
    pub runs: usize,
    /// Success rate: (mean, sample std) over the runs.
    pub success_rate: (f64, f64),
    /// Normalised proficiency (mean, sample std); a run without success counts as 0.
    pub normalised_proficiency: (f64, f64),
    /// Rollouts of all runs together.
    pub rollouts: usize,
    /// Successful rollouts of all runs together.
    pub successes: usize,
    /// The 95% Wilson interval of the success rate over those rollouts (it
    /// treats rollouts as independent, so it does not hold the spread
    /// between training seeds; the paired differences do).
    pub success_interval: (f64, f64),
}

/// A method against a baseline on one subset, paired by training seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedComparison {
    /// The method.
    pub method: String,
    /// The baseline.
    pub baseline: String,
    /// SR of the method minus SR of the baseline, per seed.
    pub success_rate: PairedDifference,
    /// NP likewise (no success counts as 0).
    pub normalised_proficiency: PairedDifference,
}

/// Why a results file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ResultsError {
    /// Not the shared schema, or a run's numbers out of range (the message
    /// names the run and field).
    #[error("{0}")]
    Invalid(String),
    /// Files that cannot be merged (the message names the file at fault).
    #[error("{0}")]
    Unmergeable(String),
}

impl Results {
    /// An empty results file for `task` and `policy`.
    pub fn new(task: &str, policy: &str, reference_tts: Option<ReferenceTts>) -> Self {
        Self {
            schema: RESULTS_SCHEMA.into(),
            task: task.into(),
            policy: policy.into(),
            reference_tts,
            runs: Vec::new(),
            notes: BTreeMap::new(),
            provenance: None,
        }
    }

    /// Parses and checks a results file's text.
    pub fn from_json(text: &str) -> Result<Self, ResultsError> {
        let results: Self = serde_json::from_str(text).map_err(|e| {
            ResultsError::Invalid(format!("not a {RESULTS_SCHEMA} results file: {e}"))
        })?;
        results.check()?;
        Ok(results)
    }

    /// Joins results files of one recording (`files`: each file's name and
    /// contents; at least one), so that studies of one dataset pair by seed:
    /// the task, policy and reference times must agree, every subset must
    /// hold the same demos (by provenance fingerprint), and no run (subset,
    /// method, seed) may be in two files. The merge keeps every file's runs,
    /// datasets and weights' waste AUC (`notes.waste_auc`), names its
    /// sources (`notes.merged_from`) and says when their builds differ
    /// (`notes.mixed_builds`). Errors name the file at fault.
    pub fn merge(files: &[(String, Results)]) -> Result<Results, ResultsError> {
        let ((first_name, first), rest) = files
            .split_first()
            .ok_or_else(|| ResultsError::Unmergeable("nothing to merge".into()))?;
        let unchecked = |name: &str| {
            ResultsError::Unmergeable(format!(
                "{name}: no provenance, so its demos cannot be checked"
            ))
        };
        let base = first
            .provenance
            .clone()
            .ok_or_else(|| unchecked(first_name))?;
        let mut merged = first.clone();
        let mut sources = vec![serde_json::json!({"file": first_name, "provenance": base})];
        for (name, other) in rest {
            if (&other.task, &other.policy, other.reference_tts)
                != (&first.task, &first.policy, first.reference_tts)
            {
                return Err(ResultsError::Unmergeable(format!(
                    "{name}: another task, policy or reference time than {first_name}"
                )));
            }
            let p = other.provenance.as_ref().ok_or_else(|| unchecked(name))?;
            let datasets = &mut merged
                .provenance
                .as_mut()
                .expect("the first file's")
                .datasets;
            for d in &p.datasets {
                match datasets.iter().find(|x| x.filter_key == d.filter_key) {
                    Some(mine) if !mine.same_demos(d) => {
                        return Err(ResultsError::Unmergeable(format!(
                            "{name}: subset {} holds other demos than in {first_name} (fingerprints differ)",
                            d.filter_key.as_deref().unwrap_or("-")
                        )));
                    }
                    Some(_) => {}
                    None => datasets.push(d.clone()),
                }
            }
            for r in &other.runs {
                let key = (&r.subset, &r.method, r.seed);
                if merged
                    .runs
                    .iter()
                    .any(|m| (&m.subset, &m.method, m.seed) == key)
                {
                    return Err(ResultsError::Unmergeable(format!(
                        "{name}: {} seed {} is in another file too",
                        r.method, r.seed
                    )));
                }
                merged.runs.push(r.clone());
            }
            if p.build != base.build {
                merged.notes.insert("mixed_builds".into(), true.into());
            }
            merged.merge_waste_auc(other);
            sources.push(serde_json::json!({"file": name, "provenance": p}));
        }
        merged.notes.insert("merged_from".into(), sources.into());
        Ok(merged)
    }

    /// Adds `other`'s waste AUC per subset and method to this file's.
    fn merge_waste_auc(&mut self, other: &Results) {
        let Some(theirs) = other.notes.get("waste_auc").and_then(|a| a.as_object()) else {
            return;
        };
        let mine = self
            .notes
            .entry("waste_auc".to_string())
            .or_insert_with(|| serde_json::json!({}));
        let Some(mine) = mine.as_object_mut() else {
            return;
        };
        for (subset, methods) in theirs {
            let into = mine
                .entry(subset.clone())
                .or_insert_with(|| serde_json::json!({}));
            if let (Some(into), Some(from)) = (into.as_object_mut(), methods.as_object()) {
                into.extend(from.clone());
            }
        }
    }

    /// The file's text (pretty JSON).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("results serialise")
    }

    /// Checks the schema tag and every run's numbers.
    pub fn check(&self) -> Result<(), ResultsError> {
        let bad = |text: String| Err(ResultsError::Invalid(text));
        if self.schema != RESULTS_SCHEMA {
            return bad(format!("schema '{}' is not {RESULTS_SCHEMA}", self.schema));
        }
        for (i, r) in self.runs.iter().enumerate() {
            let at = || format!("run {i} ({} seed {})", r.method, r.seed);
            if !(0.0..=1.0).contains(&r.success_rate) {
                return bad(format!(
                    "{}: success_rate {} is not in [0, 1]",
                    at(),
                    r.success_rate
                ));
            }
            for (what, v) in [
                ("time_to_success", r.time_to_success),
                ("normalised_proficiency", r.normalised_proficiency),
                ("train_seconds", r.train_seconds),
            ] {
                if v.is_some_and(|v| !v.is_finite()) {
                    return bad(format!("{}: {what} is not finite", at()));
                }
            }
        }
        Ok(())
    }

    /// The training subsets, in order of first appearance.
    pub fn subsets(&self) -> Vec<Option<String>> {
        let mut out: Vec<Option<String>> = Vec::new();
        for r in &self.runs {
            if !out.contains(&r.subset) {
                out.push(r.subset.clone());
            }
        }
        out
    }

    /// Per method (in order of first appearance) on `subset`: SR and NP over seeds.
    pub fn summary(&self, subset: Option<&str>) -> Vec<MethodSummary> {
        let runs: Vec<&RunResult> = self
            .runs
            .iter()
            .filter(|r| r.subset.as_deref() == subset)
            .collect();
        let mut methods: Vec<&str> = Vec::new();
        for r in &runs {
            if !methods.contains(&r.method.as_str()) {
                methods.push(&r.method);
            }
        }
        methods
            .into_iter()
            .map(|m| {
                let mine: Vec<&&RunResult> = runs.iter().filter(|r| r.method == m).collect();
                let sr: Vec<f64> = mine.iter().map(|r| r.success_rate).collect();
                let np: Vec<f64> = mine
                    .iter()
                    .map(|r| r.normalised_proficiency.unwrap_or(0.0))
                    .collect();
                let rollouts = mine.iter().map(|r| r.rollouts).sum();
                let successes = mine.iter().map(|r| r.successes()).sum();
                MethodSummary {
                    method: m.to_string(),
                    runs: mine.len(),
                    success_rate: mean_sd(&sr),
                    normalised_proficiency: mean_sd(&np),
                    rollouts,
                    successes,
                    success_interval: wilson_95(successes, rollouts),
                }
            })
            .collect()
    }

    /// `method` against `baseline` on `subset`, paired on the seeds both
    /// ran (`None` when they share none).
    pub fn paired(
        &self,
        subset: Option<&str>,
        method: &str,
        baseline: &str,
    ) -> Option<PairedComparison> {
        let runs = |m: &str| -> Vec<&RunResult> {
            self.runs
                .iter()
                .filter(|r| r.subset.as_deref() == subset && r.method == m)
                .collect()
        };
        let base = runs(baseline);
        let pairs: Vec<(&RunResult, &RunResult)> = runs(method)
            .into_iter()
            .filter_map(|r| base.iter().find(|b| b.seed == r.seed).map(|b| (r, *b)))
            .collect();
        let of = |f: fn(&RunResult) -> f64| {
            PairedDifference::of(&pairs.iter().map(|(a, b)| (f(a), f(b))).collect::<Vec<_>>())
        };
        Some(PairedComparison {
            method: method.to_string(),
            baseline: baseline.to_string(),
            success_rate: of(|r| r.success_rate)?,
            normalised_proficiency: of(|r| r.normalised_proficiency.unwrap_or(0.0))?,
        })
    }

    /// The baseline the tables compare against: `BC` when a run has that
    /// method, else the first method on `subset`.
    pub fn baseline(&self, subset: Option<&str>) -> Option<String> {
        let methods: Vec<String> = self.summary(subset).into_iter().map(|s| s.method).collect();
        methods
            .iter()
            .find(|m| *m == "BC")
            .or(methods.first())
            .cloned()
    }

    /// The markdown table of `subset`: per method the runs `n`, SR and NP as
    /// mean ± sample std over the runs, the Wilson 95% interval of SR over
    /// all rollouts, and the paired difference from the baseline
    /// ([`Results::baseline`]) with its 95% t interval over the seeds.
    pub fn table(&self, subset: Option<&str>) -> String {
        let methods: Vec<String> = self.summary(subset).into_iter().map(|s| s.method).collect();
        let baseline = self.baseline(subset).unwrap_or_default();
        self.table_of(subset, &methods, &baseline)
    }

    /// [`Results::table`] of the rows `methods` (in that order) against
    /// `baseline`.
    pub fn table_of(&self, subset: Option<&str>, methods: &[String], baseline: &str) -> String {
        let base = baseline;
        let mut md = format!(
            "| method | n | SR | SR 95% CI | NP | SR - {base} | NP - {base} |\n|---|---|---|---|---|---|---|\n"
        );
        let summary = self.summary(subset);
        for s in methods
            .iter()
            .filter_map(|m| summary.iter().find(|s| &s.method == m))
        {
            let ((sm, ss), (nm, ns), (lo, hi)) =
                (s.success_rate, s.normalised_proficiency, s.success_interval);
            let (dsr, dnp) = match self.paired(subset, &s.method, base) {
                Some(p) if s.method != base => (
                    p.success_rate.describe(),
                    p.normalised_proficiency.describe(),
                ),
                _ => ("".into(), "".into()),
            };
            md.push_str(&format!(
                "| {} | {} | {sm:.2} ± {ss:.2} | [{lo:.2}, {hi:.2}] | {nm:.2} ± {ns:.2} | {dsr} | {dnp} |\n",
                s.method, s.runs
            ));
        }
        md
    }
}

impl RunResult {
    /// Successful rollouts (the success rate times the rollouts, rounded).
    pub fn successes(&self) -> usize {
        (self.success_rate * self.rollouts as f64).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(method: &str, seed: u64, sr: f64, np: Option<f64>) -> RunResult {
        RunResult {
            subset: Some("worse_better20".into()),
            method: method.into(),
            seed,
            success_rate: sr,
            time_to_success: np.map(|_| 100.0),
            normalised_proficiency: np,
            rollouts: 50,
            train_seconds: None,
            final_loss: None,
            checkpoint: None,
        }
    }

    #[test]
    fn summary_by_hand_and_round_trip() {
        let mut r = Results::new(
            "pick-place",
            "mlp",
            Some(ReferenceTts {
                worse: 300.0,
                better: 100.0,
            }),
        );
        r.runs = vec![
            run("BC", 0, 0.4, Some(0.2)),
            run("GSR", 0, 0.8, None),
            run("BC", 1, 0.6, Some(0.4)),
        ];
        let s = r.summary(Some("worse_better20"));
        assert_eq!(s[0].method, "BC");
        // Sample std: sqrt(((0.4 - 0.5)^2 + (0.6 - 0.5)^2) / 1).
        let sd = 0.02f64.sqrt();
        assert!(
            (s[0].success_rate.0 - 0.5).abs() < 1e-12 && (s[0].success_rate.1 - sd).abs() < 1e-12
        );
        assert!((s[0].normalised_proficiency.0 - 0.3).abs() < 1e-12);
        assert_eq!((s[0].rollouts, s[0].successes), (100, 50));
        // No success counts as NP 0.
        assert_eq!(s[1].normalised_proficiency, (0.0, 0.0));
        let table = r.table(Some("worse_better20"));
        assert!(
            table.contains("| BC | 2 | 0.50 ± 0.14 | [0.40, 0.60] | 0.30 ± 0.14 |  |  |"),
            "{table}"
        );
        // GSR ran seed 0 only: one pair, no interval.
        assert!(
            table
                .contains("| GSR | 1 | 0.80 ± 0.00 | [0.67, 0.89] | 0.00 ± 0.00 | +0.40 | -0.20 |"),
            "{table}"
        );
        assert_eq!(Results::from_json(&r.to_json()).unwrap(), r);
        assert_eq!(r.subsets(), vec![Some("worse_better20".to_string())]);
    }

    #[test]
    fn bad_files_are_refused_by_name() {
        let mut r = Results::new("maze", "mlp", None);
        r.runs = vec![run("BC", 0, 1.5, None)];
        assert!(
            Results::from_json(&r.to_json())
                .unwrap_err()
                .to_string()
                .contains("success_rate")
        );
        let old = r#"{"task": "can", "runs": []}"#;
        assert!(
            Results::from_json(old)
                .unwrap_err()
                .to_string()
                .contains(RESULTS_SCHEMA)
        );
    }
}
