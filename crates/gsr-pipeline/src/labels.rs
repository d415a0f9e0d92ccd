//! Ground truth for the weights: the scripted operators' own record of what
//! each action was ([`StepLabel`], stored by `gsr gen` beside every demo),
//! and how well a weighting ranks the waste below the rest
//! ([`gsr_env::stats::waste_auc`]) and what it gives each kind of step
//! ([`label_means`]), measured without training a policy.

use gsr_data::DatasetSource;
use gsr_data::open::Opened;
use gsr_env::StepLabel;

use crate::error::PipelineError;

/// The step labels of `episodes` of `opened`, frame after frame in reading
/// order; `None` unless the dataset is a robomimic file whose every chosen
/// demo carries `step_labels`. An unknown label code is an error naming
/// the demo.
pub fn frame_labels(
    opened: &Opened,
    episodes: &[usize],
) -> Result<Option<Vec<StepLabel>>, PipelineError> {
    let Opened::Robomimic(file) = opened else {
        return Ok(None);
    };
    let mut out = Vec::new();
    for &e in episodes {
        let Some(codes) = file.step_labels(e)? else {
            return Ok(None);
        };
        for code in codes {
            out.push(StepLabel::from_code(code).ok_or_else(|| {
                PipelineError::Invalid(format!(
                    "{}: {} has the unknown step label code {code}",
                    file.path().display(),
                    file.demo_names()[e]
                ))
            })?);
        }
    }
    Ok(Some(out))
}

/// The mean weight of the frames of each label that `labels` holds, in
/// label order: where a weighting goes wrong (a kind of waste it weighs
/// like progress), which the waste AUC alone does not say.
pub fn label_means(weights: &[f64], labels: &[StepLabel]) -> Vec<(StepLabel, f64)> {
    let mut sums = [(0.0, 0usize); StepLabel::ALL.len()];
    for (w, &label) in weights.iter().zip(labels) {
        let (sum, n) = &mut sums[label as usize];
        *sum += w;
        *n += 1;
    }
    StepLabel::ALL
        .into_iter()
        .zip(sums)
        .filter(|(_, (_, n))| *n > 0)
        .map(|(label, (sum, n))| (label, sum / n as f64))
        .collect()
}

/// The waste AUC of `weights` against `labels` (same frames), `None`
/// without both wasted and useful frames.
pub fn waste_auc(weights: &[f32], labels: &[StepLabel]) -> Option<f64> {
    let waste: Vec<bool> = labels.iter().map(|l| l.is_waste()).collect();
    gsr_env::stats::waste_auc(weights, &waste)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_means_by_hand() {
        use StepLabel::*;
        let labels = [Progress, Pause, Progress, FailedAttempt, Pause, Progress];
        let weights = [1.0, 0.5, 2.0, 0.25, 0.0, 3.0];
        assert_eq!(
            label_means(&weights, &labels),
            vec![(Progress, 2.0), (Pause, 0.25), (FailedAttempt, 0.25)]
        );
        assert!(label_means(&[], &[]).is_empty());
    }
}
