//! Per-frame training weights from a [`WeightSource`], in the frame order
//! of [`TrainData`].

use gsr_core::{AlphaChoice, Beta2Choice, GsrParams};
use gsr_learn::iql::{Transitions, iql_weights};
use gsr_learn::normalize::MinMax;

use crate::demos::{TrainData, load_features};
use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, invalid};
use crate::job::{DataSpec, FeatureSpec, WeightSource};
use crate::observer::Observer;
use crate::weigh::WeighJob;

/// One weight per training frame of `train` (read from `data`).
pub fn frame_weights(
    data: &DataSpec,
    train: &TrainData,
    source: &WeightSource,
    observer: &dyn Observer,
) -> Result<Vec<f32>, PipelineError> {
    let mut all = frame_weights_shared(data, train, &[source], observer)?;
    Ok(all.remove(0).weights)
}

/// One source's weights, and what the automatic alpha and beta2 chose when
/// the source asked for them (`auto`).
#[derive(Debug, Clone, PartialEq)]
pub struct SourceWeights {
    /// One weight per training frame.
    pub weights: Vec<f32>,
    /// The automatic alpha's choice and the curve it chose from.
    pub alpha_choice: Option<AlphaChoice>,
    /// The automatic beta2's choice and the curve it chose from.
    pub beta2_choice: Option<Beta2Choice>,
}

/// The weights of every source, in `sources` order. GSR sources with the
/// same features and search ([`GsrParams::search_key`]) are weighed by one
/// [`WeighJob`] from one neighbour search (the expensive step;
/// [`WeighJob::weigh_each`], as `gsr sweep` does), so a grid of alpha / beta
/// settings costs one search; each result equals [`frame_weights`] of its
/// source alone, and `gsr weight`'s weights for the same job.
pub fn frame_weights_shared(
    data: &DataSpec,
    train: &TrainData,
    sources: &[&WeightSource],
    observer: &dyn Observer,
) -> Result<Vec<SourceWeights>, PipelineError> {
    let mut out: Vec<Option<SourceWeights>> = vec![None; sources.len()];
    let cache = EmbedCache::default_dir().map(EmbedCache::at);
    for (i, source) in sources.iter().enumerate() {
        if out[i].is_some() {
            continue;
        }
        let WeightSource::Gsr { params, features } = source else {
            out[i] = Some(SourceWeights {
                weights: single_source(data, train, source, observer)?,
                alpha_choice: None,
                beta2_choice: None,
            });
            continue;
        };
        let (sharing, settings): (Vec<usize>, Vec<GsrParams>) = sources
            .iter()
            .enumerate()
            .skip(i)
            .filter_map(|(j, other)| same_search(other, params, features).map(|p| (j, p.clone())))
            .unzip();
        let job = WeighJob::for_training(data, features, params);
        let settled = job.weigh_each(&settings, cache.as_ref(), observer, |_, weighed, _| {
            let weights = weighed.frame_weights_f32();
            let report = weighed.report;
            for line in [
                report.alpha_choice.as_ref().map(AlphaChoice::describe),
                report.beta2_choice.as_ref().map(Beta2Choice::describe),
            ]
            .into_iter()
            .flatten()
            {
                observer.line(&line);
            }
            SourceWeights {
                weights,
                alpha_choice: report.alpha_choice,
                beta2_choice: report.beta2_choice,
            }
        })?;
        for (j, weights) in sharing.into_iter().zip(settled.results) {
            out[j] = Some(weights);
        }
    }
    let frames = train.demos.frames();
    out.into_iter()
        .map(|w| {
            let w = w.expect("every source was resolved");
            if w.weights.len() != frames {
                return invalid(format!(
                    "{} weights for {frames} training frames",
                    w.weights.len()
                ));
            }
            Ok(w)
        })
        .collect()
}

/// `source`'s GSR parameters when it can reuse a neighbour search made for
/// `params` on `features`.
fn same_search<'a>(
    source: &'a WeightSource,
    params: &GsrParams,
    features: &FeatureSpec,
) -> Option<&'a GsrParams> {
    match source {
        WeightSource::Gsr {
            params: p,
            features: f,
        } if f == features && p.search_key() == params.search_key() => Some(p),
        _ => None,
    }
}

/// The weights of a source that needs no neighbour search.
fn single_source(
    data: &DataSpec,
    train: &TrainData,
    source: &WeightSource,
    observer: &dyn Observer,
) -> Result<Vec<f32>, PipelineError> {
    let frames = train.demos.frames();
    Ok(match source {
        WeightSource::None => vec![1.0; frames],
        WeightSource::Gsr { .. } => unreachable!("GSR sources share a neighbour search"),
        WeightSource::Iql { params, features } => {
            let loaded = load_features(data, features, None, observer)?;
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
            let (w, (v_loss, q_loss)) = iql_weights(&Transitions::new(&episodes), params, &|| {
                observer.cancelled()
            })?;
            tracing::info!(v_loss, q_loss, "IQL critics trained");
            w
        }
        WeightSource::Labels { waste } => label_weights(data, train, *waste)?,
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
    })
}

/// The weights of [`WeightSource::Labels`]: `waste` for a step the
/// operators recorded as waste and for every frame of a failed episode
/// (it never reaches the goal, whatever its steps were for), 1 for the rest.
fn label_weights(
    data: &DataSpec,
    train: &TrainData,
    waste: f32,
) -> Result<Vec<f32>, PipelineError> {
    let Some(labels) = &train.labels else {
        return invalid(format!(
            "{}: weights from labels need the scripted operators' step labels \
             (data/<demo>/step_labels, as `gsr gen` and the simulator suites record them), \
             and this dataset has none",
            data.path.display()
        ));
    };
    let failed = train
        .demos
        .episodes
        .iter()
        .zip(&train.success)
        .flat_map(|((obs, _), &success)| std::iter::repeat_n(!success, obs.len()));
    Ok(labels
        .iter()
        .zip(failed)
        .map(|(l, failed)| if failed || l.is_waste() { waste } else { 1.0 })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gsr_core::KnnMethod;

    #[test]
    fn sources_share_a_search_only_when_every_search_setting_matches() {
        let exact = GsrParams::default();
        let features = FeatureSpec::default();
        let source = |params: GsrParams| WeightSource::Gsr {
            params,
            features: FeatureSpec::default(),
        };
        // Settings of the weights alone share the search.
        let other_betas = source(GsrParams {
            beta1: 8.0,
            beta2: 4.0.into(),
            ..exact.clone()
        });
        assert!(same_search(&other_betas, &exact, &features).is_some());
        // The search method, stride, K or M each make a search of their own.
        for params in [
            GsrParams {
                knn: KnnMethod::Approx,
                ..exact.clone()
            },
            GsrParams {
                knn: KnnMethod::Auto,
                ..exact.clone()
            },
            GsrParams {
                stride: 3,
                ..exact.clone()
            },
            GsrParams {
                neighbors: 8,
                ..exact.clone()
            },
            GsrParams {
                tol_neighbors: 4,
                ..exact.clone()
            },
        ] {
            assert!(
                same_search(&source(params.clone()), &exact, &features).is_none(),
                "{params:?}"
            );
        }
    }
}
