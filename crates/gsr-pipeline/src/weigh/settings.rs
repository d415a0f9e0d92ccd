//! Several settings weighed from one read of a job's features and one
//! neighbour search: a sweep's grid (`gsr sweep`) and the GSR methods of a
//! training job or protocol (`gsr train`, `gsr demo`, `gsr study`), which
//! so weigh exactly as `gsr weight` does.

use std::time::Instant;

use gsr_core::{GsrOutput, GsrParams, NeighbourSearch};

use super::{WeighInput, WeighJob};
use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, WithContext, invalid};
use crate::job::{DataSpec, FeatureSpec};
use crate::observer::Observer;

/// What [`WeighJob::weigh_each`] made: the features it read and one result
/// per setting, in order.
pub struct Settled<T> {
    /// The features the search ran on (with their dataset, when read whole).
    pub input: WeighInput,
    /// What `each` made of every setting's weights.
    pub results: Vec<T>,
    /// Seconds the one neighbour search took.
    pub search_seconds: f64,
    /// The parameters the search was made with.
    pub search_params: GsrParams,
}

impl WeighJob {
    /// The job that weighs `data` for training with `features` and `params`:
    /// the policy's keys and cameras (`obs_keys`, `image_keys`,
    /// `frozen_encoder`) are the training's business; what GSR sees is
    /// `features` alone, as in a weighing job. It writes nothing.
    pub fn for_training(data: &DataSpec, features: &FeatureSpec, params: &GsrParams) -> Self {
        let data = DataSpec {
            obs_keys: None,
            image_keys: None,
            frozen_encoder: None,
            ..data.clone()
        };
        Self {
            features: features.clone(),
            params: params.clone(),
            ..Self::new(data)
        }
    }

    /// Reads the job's features once (through `cache` for an encoder's
    /// embeddings), makes one neighbour search with the first setting's
    /// parameters, and hands `each` every setting's weights in turn, with
    /// the seconds they took. Every setting must share the job's search
    /// ([`GsrParams::search_key`]: stride, `K`, `M` and the search method);
    /// they differ in alpha, the betas and what the weights make of the
    /// graph. Writes nothing: the job's outputs are for [`WeighJob::run`].
    pub fn weigh_each<T>(
        &self,
        settings: &[GsrParams],
        cache: Option<&EmbedCache>,
        observer: &dyn Observer,
        mut each: impl FnMut(&GsrParams, GsrOutput, f64) -> T,
    ) -> Result<Settled<T>, PipelineError> {
        self.validate_reading()?;
        let Some(first) = settings.first() else {
            return invalid("no setting to weigh");
        };
        for params in settings {
            params.validate()?;
            if params.search_key() != self.params.search_key() {
                return invalid(format!(
                    "the settings of one search share its stride, K, M and search method: {:?} is not {:?}",
                    params.search_key(),
                    self.params.search_key()
                ));
            }
        }
        let input = self.read_input(&self.params, cache, None, observer)?;
        let at = || self.data.path.display().to_string();
        let started = Instant::now();
        let search = NeighbourSearch::new(
            input.features(),
            input.episodes(),
            first,
            observer.weights_progress(),
        )
        .within(at)?;
        let search_seconds = started.elapsed().as_secs_f64();
        let mut results = Vec::with_capacity(settings.len());
        for params in settings {
            let started = Instant::now();
            let output = search
                .weights(params, observer.weights_progress())
                .within(at)?;
            results.push(each(params, output, started.elapsed().as_secs_f64()));
        }
        let search_params = search.params().clone();
        drop(search);
        Ok(Settled {
            input,
            results,
            search_seconds,
            search_params,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gsr_core::KnnMethod;

    #[test]
    fn settings_that_need_another_search_are_refused_before_any_reading() {
        let job = WeighJob::new(DataSpec::new("no-such-data.hdf5"));
        let weigh = |settings: &[GsrParams]| {
            job.weigh_each(settings, None, &crate::Quiet, |_, _, _| ())
                .err()
                .expect("refused")
                .to_string()
        };
        assert!(weigh(&[]).contains("no setting"));
        let approx = GsrParams {
            knn: KnnMethod::Approx,
            ..job.params.clone()
        };
        assert!(weigh(&[job.params.clone(), approx]).contains("share its stride"));
        let strided = GsrParams {
            stride: 2,
            ..job.params.clone()
        };
        assert!(weigh(&[strided]).contains("share its stride"));
        // Settings of the weights alone pass on to the reading, which names
        // the missing file.
        let betas = GsrParams {
            beta1: 8.0,
            ..job.params.clone()
        };
        assert!(weigh(&[betas]).contains("no-such-data.hdf5"));
    }

    #[test]
    fn a_training_jobs_weighing_sees_the_features_not_the_policys_keys() {
        let data = DataSpec {
            obs_keys: Some(vec!["robot0_eef_pos".into()]),
            image_keys: Some(vec!["agentview_image".into()]),
            ..DataSpec::new("d.hdf5").with_filter_key("worse")
        };
        let features = FeatureSpec {
            obs_keys: Some(vec!["object".into()]),
            ..FeatureSpec::default()
        };
        let job = WeighJob::for_training(&data, &features, &GsrParams::paper());
        assert_eq!(job.data.obs_keys, None);
        assert_eq!(job.data.image_keys, None);
        assert_eq!(job.data.filter_key.as_deref(), Some("worse"));
        assert_eq!(job.features, features);
        assert_eq!(job.params, GsrParams::paper());
        job.validate_reading().unwrap();
    }
}
