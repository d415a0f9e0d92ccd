//! The one `results.json` schema: trained-and-evaluated policies of the
//! Table I protocol, written by `gsr demo`, the simulator suites (through
//! the Python module) and read by `gsr plot-results`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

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
    /// Anything else worth keeping (commit, date, demo lengths, timings).
    #[serde(default)]
    pub notes: BTreeMap<String, serde_json::Value>,
}

/// SR and NP of one method on one subset: mean and standard deviation over
/// its runs (training seeds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Runs (seeds).
    pub runs: usize,
    /// Success rate: (mean, std).
    pub success_rate: (f64, f64),
    /// Normalised proficiency (mean, std); a run without success counts as 0.
    pub normalised_proficiency: (f64, f64),
}

/// Mean and (population) standard deviation; `(0, 0)` for no values.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, v.sqrt())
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
        }
    }

    /// Parses and checks a results file's text.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let results: Self = serde_json::from_str(text)
            .map_err(|e| format!("not a {RESULTS_SCHEMA} results file: {e}"))?;
        results.check()?;
        Ok(results)
    }

    /// The file's text (pretty JSON).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("results serialise")
    }

    /// Checks the schema tag and every run's numbers.
    pub fn check(&self) -> Result<(), String> {
        if self.schema != RESULTS_SCHEMA {
            return Err(format!("schema '{}' is not {RESULTS_SCHEMA}", self.schema));
        }
        for (i, r) in self.runs.iter().enumerate() {
            let at = || format!("run {i} ({} seed {})", r.method, r.seed);
            if !(0.0..=1.0).contains(&r.success_rate) {
                return Err(format!(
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
                    return Err(format!("{}: {what} is not finite", at()));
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
                MethodSummary {
                    method: m.to_string(),
                    runs: mine.len(),
                    success_rate: mean_std(&sr),
                    normalised_proficiency: mean_std(&np),
                }
            })
            .collect()
    }

    /// The markdown table of [`Results::summary`] for `subset`.
    pub fn table(&self, subset: Option<&str>) -> String {
        let mut md = String::from("| method | SR | NP |\n|---|---|---|\n");
        for s in self.summary(subset) {
            let ((sm, ss), (nm, ns)) = (s.success_rate, s.normalised_proficiency);
            md.push_str(&format!(
                "| {} | {sm:.2} ± {ss:.2} | {nm:.2} ± {ns:.2} |\n",
                s.method
            ));
        }
        md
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
        assert!(
            (s[0].success_rate.0 - 0.5).abs() < 1e-12 && (s[0].success_rate.1 - 0.1).abs() < 1e-12
        );
        assert!((s[0].normalised_proficiency.0 - 0.3).abs() < 1e-12);
        // No success counts as NP 0.
        assert_eq!(s[1].normalised_proficiency, (0.0, 0.0));
        assert!(
            r.table(Some("worse_better20"))
                .contains("| BC | 0.50 ± 0.10 | 0.30 ± 0.10 |")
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
                .contains("success_rate")
        );
        let old = r#"{"task": "can", "runs": []}"#;
        assert!(
            Results::from_json(old)
                .unwrap_err()
                .contains(RESULTS_SCHEMA)
        );
    }
}
