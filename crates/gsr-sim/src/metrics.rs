//! Success rate, time to success and normalised proficiency (paper §V).

use serde::{Deserialize, Serialize};

use crate::rollout::Episode;

/// SR and TTS over a set of rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Rollouts scored.
    pub rollouts: usize,
    /// Successful rollouts / rollouts.
    pub success_rate: f64,
    /// Mean steps to success over the successful rollouts (`None` if none succeeded).
    pub time_to_success: Option<f64>,
}

impl EvalSummary {
    /// Scores `episodes`.
    pub fn of(episodes: &[Episode]) -> Self {
        Self::of_outcomes(episodes.iter().map(|e| (e.success, e.steps)))
    }

    /// Scores rollouts given as `(success, steps)`, steps to success or to
    /// the horizon (rollouts run elsewhere: Python, another simulator).
    pub fn of_outcomes(outcomes: impl IntoIterator<Item = (bool, usize)>) -> Self {
        let mut rollouts = 0;
        let mut wins: Vec<f64> = Vec::new();
        for (success, steps) in outcomes {
            rollouts += 1;
            if success {
                wins.push(steps as f64);
            }
        }
        Self {
            rollouts,
            success_rate: if rollouts == 0 {
                0.0
            } else {
                wins.len() as f64 / rollouts as f64
            },
            time_to_success: (!wins.is_empty())
                .then(|| wins.iter().sum::<f64>() / wins.len() as f64),
        }
    }
}

/// NP = `(TTS_worst - TTS) / (TTS_worst - TTS_best)`, with the worst and best
/// operators' mean TTS measured on the dataset; 1 means as quick as the best
/// operator, 0 as slow as the worst, and it can exceed 1.
///
/// `None` when `tts` is `None` (no success) or the two operators are equally fast.
pub fn normalised_proficiency(tts: Option<f64>, tts_worst: f64, tts_best: f64) -> Option<f64> {
    let tts = tts?;
    let span = tts_worst - tts_best;
    (span.abs() > f64::EPSILON).then(|| (tts_worst - tts) / span)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(success: bool, steps: usize) -> Episode {
        Episode {
            success,
            steps,
            ..Episode::default()
        }
    }

    #[test]
    fn metrics_on_hand_made_rollouts() {
        let s = EvalSummary::of(&[ep(true, 10), ep(false, 50), ep(true, 30), ep(false, 50)]);
        assert_eq!(s.success_rate, 0.5);
        assert_eq!(s.time_to_success, Some(20.0));
        assert_eq!(
            normalised_proficiency(Some(20.0), 40.0, 10.0),
            Some(2.0 / 3.0)
        );
        assert_eq!(
            normalised_proficiency(Some(5.0), 40.0, 10.0),
            Some(35.0 / 30.0)
        );
        assert_eq!(normalised_proficiency(None, 40.0, 10.0), None);
        assert_eq!(EvalSummary::of(&[ep(false, 9)]).time_to_success, None);
    }
}
