//! A training job: everything that decides a checkpoint, as one serde
//! value. `gsr train` builds one from its flags or reads it from a file
//! (`--config job.toml`), `gsr.train` builds one from keyword arguments, the
//! protocol builds one per subset, method and seed; every checkpoint stores
//! the job that made it, so a run can be repeated exactly.

use std::path::{Path, PathBuf};

use gsr_core::GsrParams;
use gsr_data::{FeatureNorm, Format};
use gsr_learn::iql::IqlConfig;
use gsr_learn::{MlpConfig, PolicyConfig, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::embed::EncoderSpec;
use crate::error::{PipelineError, invalid};

/// The training demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// A robomimic `.hdf5`, LeRobot directory or diffusion_policy `.zarr`.
    pub path: PathBuf,
    /// Its format (default: detected from the path).
    #[serde(default)]
    pub format: Option<Format>,
    /// Only the demos of robomimic's `mask/<filter_key>`.
    #[serde(default)]
    pub filter_key: Option<String>,
    /// Observation keys the policy sees, in this order (default: every
    /// non-image key, sorted by name as the readers list them).
    #[serde(default)]
    pub obs_keys: Option<Vec<String>>,
    /// Cameras the policy sees, in this order (default: none, a low-dim
    /// policy); the policy's `vision` settings say how, or `frozen_encoder`.
    #[serde(default)]
    pub image_keys: Option<Vec<String>>,
    /// When set, the policy sees its cameras through this encoder, frozen:
    /// every frame is embedded once before training (`tcn` is trained on the
    /// demos' frames first, as for the weights) and the embeddings follow the
    /// low-dim keys; the checkpoint keeps the encoder and embeds each new
    /// frame with it. Training then costs what a low-dim policy costs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frozen_encoder: Option<EncoderSpec>,
}

impl DataSpec {
    /// All demos of `path`, every non-image key.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            format: None,
            filter_key: None,
            obs_keys: None,
            image_keys: None,
            frozen_encoder: None,
        }
    }

    /// The cameras the policy sees (none for a low-dim policy).
    pub fn cameras(&self) -> &[String] {
        self.image_keys.as_deref().unwrap_or_default()
    }

    /// The same data restricted to `mask/<key>`.
    pub fn with_filter_key(&self, key: &str) -> Self {
        Self {
            filter_key: Some(key.to_string()),
            ..self.clone()
        }
    }
}

/// The features GSR (or the IQL critics) see: may differ from the policy's
/// observation keys.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureSpec {
    /// Keys to concatenate (default: every non-image key).
    pub obs_keys: Option<Vec<String>>,
    /// Column normalisation (default: z-score); with an encoder, of the
    /// `obs_keys` appended (see [`crate::embed::EmbedJob::obs_norm`]).
    pub norm: Option<FeatureNorm>,
    /// Keep quaternion signs as stored.
    pub keep_quat_sign: bool,
    /// Features from camera frames, embedded as `gsr embed` does with this
    /// encoder (through the embedding cache in its default place), instead
    /// of low-dim keys; `obs_keys` are then appended, normalised by `norm`
    /// and scaled to the embeddings' spread.
    pub encoder: Option<EncoderSpec>,
    /// Cameras for `encoder`, concatenated in this order (default: every image key).
    pub image_keys: Option<Vec<String>>,
}

impl FeatureSpec {
    /// Refuses settings that do not go together, naming them.
    pub fn validate(&self) -> Result<(), PipelineError> {
        if self.encoder.is_some() && self.keep_quat_sign {
            return invalid(
                "keeping quaternion signs (--keep-quat-sign, keep_quat_sign) applies to low-dim \
                 keys, not to encoder features",
            );
        }
        let appended = self.obs_keys.as_ref().is_some_and(|k| !k.is_empty());
        if self.encoder.is_some() && self.norm.is_some() && !appended {
            return invalid(
                "with an encoder, the feature norm (--feature-norm, norm) applies to the obs keys \
                 appended to the embeddings (--obs-keys, obs_keys), and none are given",
            );
        }
        if self.encoder.is_none() && self.image_keys.is_some() {
            return invalid("camera keys (--image-keys, image_keys) need an encoder");
        }
        Ok(())
    }
}

/// Where the per-frame training weights come from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum WeightSource {
    /// Plain behaviour cloning: every weight 1.
    #[default]
    None,
    /// GSR weights of the training demos (docs/definition.md).
    Gsr {
        /// The GSR parameters: the defaults, but for the keys given (which
        /// include `failed` and `hindsight`, [`params_over_defaults`]).
        #[serde(default, deserialize_with = "params_over_defaults")]
        params: GsrParams,
        /// The features of the graph.
        #[serde(default)]
        features: FeatureSpec,
    },
    /// The IQL baseline's advantage weights `exp(beta A)`.
    Iql {
        /// The IQL settings.
        #[serde(default)]
        params: IqlConfig,
        /// The features of the critics.
        #[serde(default)]
        features: FeatureSpec,
    },
    /// A weights sidecar (`.parquet`) written by `gsr weight`, matched to
    /// the training frames by `(episode_index, frame_index)`.
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
    },
    /// The scripted operators' own step labels (`gsr gen` files and the
    /// simulator suites' recordings store them): a wasted step (a
    /// hesitation, pause, failed grasp, retry or detour) and every frame of
    /// a failed episode weigh `waste`, every other step 1. A reference, not
    /// a method (recorded human demos carry no labels): what a weighting
    /// that ranks the recorded waste perfectly reaches with the same
    /// trainer, beside the better-only ceiling, which drops whole demos.
    Labels {
        /// The weight of a wasted step or failed episode's frame, 0 to 1
        /// (default 0: left out).
        #[serde(default)]
        waste: f32,
    },
}

impl WeightSource {
    /// GSR weights with the default parameters and features.
    pub fn gsr() -> Self {
        Self::Gsr {
            params: GsrParams::default(),
            features: FeatureSpec::default(),
        }
    }

    /// IQL weights with `params` on the default features.
    pub fn iql(params: IqlConfig) -> Self {
        Self::Iql {
            params,
            features: FeatureSpec::default(),
        }
    }

    /// A short label: `none`, `gsr`, `iql`, `labels` or the sidecar's path.
    pub fn label(&self) -> String {
        match self {
            Self::None => "none".into(),
            Self::Gsr { .. } => "gsr".into(),
            Self::Iql { .. } => "iql".into(),
            Self::Labels { .. } => "labels".into(),
            Self::Sidecar { path } => path.display().to_string(),
        }
    }
}

fn default_policy() -> PolicyConfig {
    PolicyConfig::mlp(MlpConfig::default())
}

/// One training run: data, weights, policy and optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainJob {
    /// The demonstrations.
    pub data: DataSpec,
    /// The frame weights.
    #[serde(default)]
    pub weights: WeightSource,
    /// The policy (default: the MLP).
    #[serde(default = "default_policy")]
    pub policy: PolicyConfig,
    /// Optimisation, including the seed (default: the MLP's settings).
    #[serde(default)]
    pub train: TrainConfig,
}

impl TrainJob {
    /// A job with the policy's default training settings.
    pub fn new(data: DataSpec, weights: WeightSource, policy: PolicyConfig) -> Self {
        let train = TrainConfig::for_policy(&policy);
        Self {
            data,
            weights,
            policy,
            train,
        }
    }

    /// Checks every setting before any work (numbers finite and in range,
    /// sizes consistent), naming the field at fault.
    pub fn validate(&self) -> Result<(), PipelineError> {
        self.policy.validate()?;
        self.train.validate()?;
        let frozen = self.data.frozen_encoder.is_some();
        match (self.data.cameras().is_empty(), &self.policy.vision) {
            (false, None) if !frozen => {
                return invalid(
                    "the policy sees cameras (data.image_keys) but has no policy.vision settings \
                     and no data.frozen_encoder",
                );
            }
            (true, Some(_)) => {
                return invalid("policy.vision needs the cameras to see (data.image_keys)");
            }
            (true, None) if frozen => {
                return invalid("data.frozen_encoder needs the cameras to embed (data.image_keys)");
            }
            (false, Some(_)) if frozen => {
                return invalid(
                    "the policy sees its cameras through data.frozen_encoder or through \
                     policy.vision, not both",
                );
            }
            _ => {}
        }
        if let Some(crate::embed::EncoderSpec::Tcn { net, train }) = &self.data.frozen_encoder {
            net.validate()?;
            train.validate()?;
        }
        match &self.weights {
            WeightSource::Gsr { params, features } => {
                params.validate()?;
                features.validate()?;
            }
            WeightSource::Iql { params, features } => {
                params.validate()?;
                features.validate()?;
            }
            WeightSource::Sidecar { path } => {
                if path.extension().and_then(|e| e.to_str()) != Some("parquet") {
                    return invalid(format!(
                        "{}: a weights sidecar must be a .parquet file from `gsr weight`",
                        path.display()
                    ));
                }
            }
            WeightSource::Labels { waste } => {
                if !(0.0..=1.0).contains(waste) {
                    return invalid(format!(
                        "weights.waste: {waste} is not a weight from 0 to 1 (the weight of a wasted step \
                         or a failed episode's frame)"
                    ));
                }
            }
            WeightSource::None => {}
        }
        Ok(())
    }

    /// Reads a job file: TOML (`.toml`) or JSON (`.json`), by its extension
    /// in any case; another extension is refused rather than guessed. Every
    /// setting in the file is used or refused: unknown keys, and settings
    /// beside `[weights] kind = "none"` (which has none), are errors.
    pub fn from_file(path: &Path) -> Result<Self, PipelineError> {
        let at = |e: String| PipelineError::Invalid(format!("{}: {e}", path.display()));
        let value = read_job_value(path)?;
        if let Some(weights) = value.get("weights").and_then(|w| w.as_object())
            && weights.get("kind").and_then(|k| k.as_str()) == Some("none")
            && let Some(extra) = weights.keys().find(|k| *k != "kind")
        {
            return Err(at(format!(
                "[weights] kind = \"none\" (plain BC) takes no '{extra}'; remove it, or choose kind = \"gsr\" or \"iql\""
            )));
        }
        let job: Self = serde_json::from_value(value).map_err(|e| at(e.to_string()))?;
        job.validate().map_err(|e| at(e.to_string()))?;
        Ok(job)
    }

    /// The job as TOML (what `--print-config` prints and `--config` reads).
    pub fn to_toml(&self) -> Result<String, PipelineError> {
        job_toml(self)
    }

    /// The job as JSON (what checkpoints store).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a job serialises")
    }
}

/// The parameters whose meaning when left out depends on the file: a record
/// written before they existed (a sidecar, a report, a study, a job file of
/// an earlier version) means the definition's `reach`, 0 and no still
/// frames, gsr's defaults are `exclude`, 0.5 and 0.25.
const NAMED_IN_A_JOB: [&str; 3] = ["failed", "hindsight", "still"];

/// Reads the GSR parameters of a job (a file, or Python's dict): a key left
/// out takes [`GsrParams::default`]'s value and an unknown key is refused,
/// but a table that is given must name `failed`, `hindsight` and `still`
/// ([`NAMED_IN_A_JOB`]), which a job of an earlier version left out meaning
/// the definition's values: the two readings of a table without them
/// differ, so it is refused with both instead of read either way. A job
/// without a `params` table has every default.
pub(crate) fn params_over_defaults<'de, D>(deserializer: D) -> Result<GsrParams, D::Error>
where
    D: serde::Deserializer<'de>,
{
    use serde::de::Error;
    let given = serde_json::Value::deserialize(deserializer)?;
    let serde_json::Value::Object(given) = given else {
        return Err(D::Error::custom(format!(
            "the GSR parameters are a table of keys, not {given}"
        )));
    };
    let missing: Vec<&str> = NAMED_IN_A_JOB
        .into_iter()
        .filter(|key| !given.contains_key(*key))
        .collect();
    if !missing.is_empty() {
        let defaults = GsrParams::default();
        let still = defaults
            .still
            .map_or_else(|| "\"off\"".to_string(), |q| q.to_string());
        return Err(D::Error::custom(format!(
            "the GSR parameters leave out {}: name failed, hindsight and still in a job's \
             parameters (gsr's defaults: failed = \"{}\", hindsight = {}, still = {still}; a job \
             file of gsr 0.2 or earlier that leaves them out meant failed = \"reach\", \
             hindsight = 0, still = \"off\", the definition's), or leave out the whole table \
             for every default",
            missing.join(", "),
            defaults.failed,
            defaults.hindsight
        )));
    }
    let mut params = serde_json::to_value(GsrParams::default()).map_err(D::Error::custom)?;
    let defaults = params
        .as_object_mut()
        .expect("the parameters serialise as a table");
    defaults.extend(given);
    serde_json::from_value(params).map_err(D::Error::custom)
}

/// The settings of a job file (a [`TrainJob`] or a [`crate::WeighJob`]):
/// TOML (`.toml`) or JSON (`.json`), by its extension in any case; another
/// extension is refused rather than guessed. Errors name the file.
pub(crate) fn read_job_value(path: &Path) -> Result<serde_json::Value, PipelineError> {
    let at = |e: String| PipelineError::Invalid(format!("{}: {e}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| at(e.to_string()))?;
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("toml") => {
            toml::from_str(&text).map_err(|e| at(gsr_core::error::one_line(&e.to_string())))
        }
        Some("json") => serde_json::from_str(&text).map_err(|e| at(e.to_string())),
        _ => Err(at(
            "a job file is TOML (.toml) or JSON (.json); name it so".into()
        )),
    }
}

/// A job as TOML (what `--print-config` prints and `--config` reads).
pub(crate) fn job_toml(job: &impl Serialize) -> Result<String, PipelineError> {
    toml::to_string(job).map_err(|e| PipelineError::Invalid(format!("job as TOML: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_file_gets_the_defaults_and_round_trips() {
        let text = "[data]\npath = \"pp.hdf5\"\nfilter_key = \"worse_better20\"\n\n[weights]\nkind = \"gsr\"\n";
        let job: TrainJob = toml::from_str(text).unwrap();
        assert_eq!(job.weights, WeightSource::gsr());
        assert_eq!(job.policy, default_policy());
        assert_eq!(job.train, TrainConfig::default());
        let back: TrainJob = toml::from_str(&job.to_toml().unwrap()).unwrap();
        assert_eq!(back, job);
        let json: TrainJob = serde_json::from_value(job.to_json()).unwrap();
        assert_eq!(json, job);
    }

    #[test]
    fn a_params_table_names_failed_and_hindsight_and_keeps_the_other_defaults() {
        let table = |params: &str| {
            format!(
                "[data]\npath = \"pp.hdf5\"\n[weights]\nkind = \"gsr\"\nparams = {{ {params} }}\n"
            )
        };
        let text = table("beta1 = 4.0, failed = \"exclude\", hindsight = 0.5, still = 0.25");
        let job: TrainJob = toml::from_str(&text).unwrap();
        let WeightSource::Gsr { params, .. } = &job.weights else {
            panic!("{:?}", job.weights)
        };
        let expected = GsrParams {
            beta1: 4.0,
            ..GsrParams::default()
        };
        assert_eq!(params, &expected);
        let json: TrainJob = serde_json::from_value(serde_json::json!({
            "data": {"path": "pp.hdf5"},
            "weights": {"kind": "gsr", "params": {"beta1": 4.0, "failed": "exclude", "hindsight": 0.5, "still": 0.25}},
        }))
        .unwrap();
        assert_eq!(json.weights, job.weights);
        // A table without them is refused with both readings; a bare record
        // (a sidecar's parameters) still reads them as files before them meant.
        for (params, missing) in [
            ("beta1 = 4.0", "leave out failed, hindsight, still:"),
            (
                "beta1 = 4.0, hindsight = 0.5, still = 0.25",
                "leave out failed:",
            ),
            (
                "failed = \"reach\", still = \"off\"",
                "leave out hindsight:",
            ),
            ("failed = \"reach\", hindsight = 0", "leave out still:"),
        ] {
            let err = toml::from_str::<TrainJob>(&table(params))
                .unwrap_err()
                .to_string();
            assert!(err.contains(missing), "{err}");
            assert!(
                err.contains("hindsight = 0.5") && err.contains("hindsight = 0,"),
                "{err}"
            );
            assert!(
                err.contains("still = 0.25") && err.contains("still = \"off\""),
                "{err}"
            );
        }
        let bare: GsrParams = toml::from_str("beta1 = 4.0").unwrap();
        assert_eq!(bare.failed, gsr_core::FailedEpisodes::Reach);
        assert_eq!(bare.hindsight, 0.0);
        assert_eq!(bare.still, None);
        // Off is a word in a job, and a job printed with it reads back off.
        let off = table("failed = \"exclude\", hindsight = 0.5, still = \"off\"");
        let job: TrainJob = toml::from_str(&off).unwrap();
        let WeightSource::Gsr { params, .. } = &job.weights else {
            panic!("{:?}", job.weights)
        };
        assert_eq!(params.still, None);
        assert_eq!(
            toml::from_str::<TrainJob>(&job.to_toml().unwrap()).unwrap(),
            job
        );
        let typo = table("beta_1 = 4.0, failed = \"exclude\", hindsight = 0.5, still = 0.25");
        let err = toml::from_str::<TrainJob>(&typo).unwrap_err().to_string();
        assert!(err.contains("beta_1"), "{err}");
        let not_a_table = "[data]\npath = \"pp.hdf5\"\n[weights]\nkind = \"gsr\"\nparams = 4\n";
        let err = toml::from_str::<TrainJob>(not_a_table)
            .unwrap_err()
            .to_string();
        assert!(err.contains("table of keys"), "{err}");
    }

    #[test]
    fn unknown_fields_and_bad_numbers_are_refused() {
        let typo =
            "[data]\npath = \"pp.hdf5\"\n[weights]\nkind = \"gsr\"\nparams = { beta3 = 1.0 }\n";
        assert!(toml::from_str::<TrainJob>(typo).is_err());
        let mut job = TrainJob::new(
            DataSpec::new("pp.hdf5"),
            WeightSource::None,
            default_policy(),
        );
        job.train.lr = f64::NAN;
        assert!(
            job.validate()
                .unwrap_err()
                .to_string()
                .contains("learning rate")
        );
        job.train.lr = 1e-3;
        job.weights = WeightSource::Gsr {
            params: GsrParams {
                beta1: -1.0,
                ..GsrParams::default()
            },
            features: FeatureSpec::default(),
        };
        assert!(job.validate().unwrap_err().to_string().contains("beta1"));
    }

    #[test]
    fn with_an_encoder_norm_is_for_the_appended_keys() {
        let features = |obs_keys: Option<Vec<String>>, keep_quat_sign| FeatureSpec {
            obs_keys,
            norm: Some(FeatureNorm::Minmax),
            keep_quat_sign,
            encoder: Some(crate::embed::EncoderSpec::tcn()),
            image_keys: None,
        };
        assert!(
            features(Some(vec!["gripper".into()]), false)
                .validate()
                .is_ok()
        );
        let none = features(None, false).validate().unwrap_err().to_string();
        assert!(none.contains("appended to the embeddings"), "{none}");
        assert!(features(Some(Vec::new()), false).validate().is_err());
        let quat = features(Some(vec!["q".into()]), true)
            .validate()
            .unwrap_err()
            .to_string();
        assert!(quat.contains("keep_quat_sign"), "{quat}");
    }
}
