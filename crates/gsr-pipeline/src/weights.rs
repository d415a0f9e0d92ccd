//! Per-frame training weights from a [`WeightSource`], in the frame order
//! of [`TrainData`].

use gsr_core::compute_weights;
use gsr_learn::iql::{Transitions, iql_weights};
use gsr_learn::normalize::MinMax;

use crate::demos::{TrainData, load_features};
use crate::error::{PipelineError, invalid};
use crate::job::{DataSpec, WeightSource};
use crate::observer::Observer;

/// One weight per training frame of `train` (read from `data`).
pub fn frame_weights(
    data: &DataSpec,
    train: &TrainData,
    source: &WeightSource,
    observer: &dyn Observer,
) -> Result<Vec<f32>, PipelineError> {
    let frames = train.demos.frames();
    let weights = match source {
        WeightSource::None => vec![1.0; frames],
        WeightSource::Gsr { params, features } => {
            let loaded = load_features(data, features)?;
            let out = compute_weights(
                loaded.features.view(),
                &loaded.episodes,
                params,
                observer.weights_progress(),
            )?;
            out.frame_weights_f32()
        }
        WeightSource::Iql { params, features } => {
            let loaded = load_features(data, features)?;
            let x = loaded.features.view();
            let act_norm = MinMax::fit(
                train
                    .demos
                    .episodes
                    .iter()
                    .flat_map(|e| e.1.iter().map(Vec::as_slice)),
                train.demos.action_dim(),
            );
            let episodes: Vec<_> = train
                .demos
                .episodes
                .iter()
                .enumerate()
                .map(|(e, (_, act))| {
                    let obs: Vec<Vec<f32>> = loaded
                        .episodes
                        .frame_range(e)
                        .map(|f| x.row_f32(f))
                        .collect();
                    let act = act
                        .iter()
                        .map(|a| {
                            let mut a = a.clone();
                            act_norm.apply(&mut a);
                            a
                        })
                        .collect();
                    (obs, act, loaded.episodes.success(e))
                })
                .collect();
            let (w, (v_loss, q_loss)) = iql_weights(&Transitions::new(&episodes), params)?;
            tracing::info!(v_loss, q_loss, "IQL critics trained");
            w
        }
        WeightSource::Sidecar { path } => {
            let table = gsr_data::weights::read_parquet(path)?;
            let ids = &train.ids;
            ids.episode_index
                .iter()
                .zip(&ids.frame_index)
                .map(|(&e, &f)| {
                    table.get(&(e, f)).copied().ok_or_else(|| {
                        PipelineError::Invalid(format!(
                            "{}: no weight for episode {e} frame {f} of {}",
                            path.display(),
                            data.path.display()
                        ))
                    })
                })
                .collect::<Result<_, _>>()?
        }
    };
    if weights.len() != frames {
        return invalid(format!(
            "{} weights for {frames} training frames",
            weights.len()
        ));
    }
    Ok(weights)
}
