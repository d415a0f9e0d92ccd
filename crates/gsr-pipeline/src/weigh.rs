//! A weighting job: everything that decides a run of GSR weights on a
//! dataset, as one serde value, the weighting's counterpart of
//! [`crate::TrainJob`]. `gsr weight` builds one from its flags or reads it
//! from a file (`--config job.toml`, `--print-config` prints it), `gsr
//! report` builds one with only a report page to write, and `gsr.weigh`
//! takes one from Python; [`WeighJob::validate`] holds every rule once and
//! [`WeighJob::run`] does the rest, so the doors give the same bytes.

mod input;
mod page;
mod ranking;
mod ray;
mod settings;
mod sweep;

use std::path::{Path, PathBuf};
use std::time::Instant;

use gsr_core::{EdgeSearch, GsrOutput, GsrParams, KnnMethod, NeighbourSearch, Normalize};
use gsr_data::copy::{lerobot_copy, robomimic_copy};
use gsr_data::npz::saved_search::{read_saved_search, write_saved_search};
use gsr_data::open::Opened;
use gsr_data::weights::{self, SidecarMeta, WeightsFormat};
use serde::{Deserialize, Serialize};

pub use self::input::{Streamed, WeighInput};
pub use self::page::{episode_groups, report_camera, write_page_dir, write_report_dir};
pub use self::ranking::{KeepSpec, Kept, KeptInto, Ranking};
pub use self::ray::RaySpec;
pub use self::settings::Settled;
pub use self::sweep::{Grid, Swept};
use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, WithContext, invalid};
use crate::job::{DataSpec, FeatureSpec, job_toml, read_job_value};
use crate::observer::Observer;

/// Everything that decides a weighting run and what it writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeighJob {
    /// The dataset (its path, format and filter key; the keys GSR sees are
    /// the `features`' business, so `obs_keys`, `image_keys` and
    /// `frozen_encoder`, which are a policy's, are refused here).
    pub data: DataSpec,
    /// What GSR sees of each frame.
    #[serde(default)]
    pub features: FeatureSpec,
    /// The GSR parameters (docs/definition.md): [`GsrParams::default`], but
    /// for the keys given, which name `failed` and `hindsight`
    /// (`params_over_defaults` in the job module).
    #[serde(default, deserialize_with = "crate::job::params_over_defaults")]
    pub params: GsrParams,
    /// How the neighbour search is read, kept or spread.
    #[serde(default)]
    pub search: SearchSpec,
    /// What the run writes; at least one output.
    pub outputs: Outputs,
}

/// How the neighbour search of a [`WeighJob`] runs, beside its parameters
/// (which are [`GsrParams`]' `stride`, `tol_neighbors`, `neighbors`,
/// `max_aug_degree` and `knn`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchSpec {
    /// Read the `features` of an `.npz` in row blocks, keeping only the
    /// vertex rows in memory (the weights equal a whole read's).
    pub out_of_core: bool,
    /// Also save the neighbour search here (`.npz`), for a later
    /// `update` with episodes added. Exact search only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub save: Option<PathBuf>,
    /// Continue from a search saved on the first episodes of this dataset;
    /// may name the same file as `save`. Exact search only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub update: Option<PathBuf>,
    /// Pass 1 of the exact search on a Ray cluster.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ray: Option<RaySpec>,
}

/// What a [`WeighJob`] writes. Every output is staged and appears only when
/// all are written; an existing file is replaced, a report directory must
/// be new.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Outputs {
    /// The weights: `.parquet` (a sidecar keyed by the dataset's own frame
    /// identities, with the parameters and report in its footer) or `.npy`
    /// (bare float32 in gsr's frame order).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<PathBuf>,
    /// Output normalisation of the frame weights (docs/definition.md §8).
    pub normalize: Normalize,
    /// The run report as JSON.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<PathBuf>,
    /// A new directory for the HTML report and its figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_dir: Option<PathBuf>,
    /// The camera the report's pictures show (`none` for none; default: the
    /// first camera of the encoder, else the dataset's first image key).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_camera: Option<String>,
    /// A copy of the dataset carrying the weights (robomimic
    /// `data/<demo>/weights`, or a LeRobot `weight` column).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub copy: Option<PathBuf>,
    /// The demos ranked by their weights, best first (`.csv` or
    /// `.parquet`, one row per demo: `gsr rank`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranking: Option<PathBuf>,
    /// With a ranking: the best demos recorded as worth keeping.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub keep: Option<KeepSpec>,
}

impl Outputs {
    /// The files and directories the run writes (the saved search and a
    /// dataset's filter key apart).
    fn paths(&self) -> Vec<PathBuf> {
        let list = self
            .ranking
            .as_deref()
            .zip(self.keep.as_ref())
            .map(|(ranking, keep)| keep.episode_list(ranking));
        [
            &self.weights,
            &self.report,
            &self.report_dir,
            &self.copy,
            &self.ranking,
        ]
        .into_iter()
        .flatten()
        .cloned()
        .chain(list)
        .collect()
    }
}

/// What a [`WeighJob`] computed; its outputs are written.
pub struct Weighed {
    /// The weights, the graph and the report (normalised as asked).
    pub output: GsrOutput,
    /// The parameters the run used (an automatic `knn` resolved to exact
    /// where a search is kept or continued).
    pub params: GsrParams,
    /// What the features are.
    pub description: String,
    /// The figures of the report page, when one was written.
    pub figures: Option<usize>,
    /// The ranking of the demos, when one was written.
    pub ranking: Option<Ranking>,
    /// Seconds from the start of the run to its outputs written.
    pub seconds: f64,
}

impl WeighJob {
    /// A job on `data` with the default features and parameters, writing
    /// nothing yet.
    pub fn new(data: DataSpec) -> Self {
        Self {
            data,
            features: FeatureSpec::default(),
            params: GsrParams::default(),
            search: SearchSpec::default(),
            outputs: Outputs::default(),
        }
    }

    /// Refuses settings that are invalid or do not go together, naming them
    /// by their flag and their job-file key.
    pub fn validate(&self) -> Result<(), PipelineError> {
        self.validate_reading()?;
        let out = &self.outputs;
        if out.paths().is_empty() {
            return invalid(
                "the job writes nothing: give outputs.weights (--out), report, report_dir, copy or ranking",
            );
        }
        if let Some(keep) = &out.keep {
            keep.validate()?;
            if out.ranking.is_none() {
                return invalid(
                    "outputs.keep (--write-mask) keeps the best of a ranking: give outputs.ranking",
                );
            }
        }
        if let Some(path) = &out.ranking
            && !path
                .extension()
                .is_some_and(|e| e == "csv" || e == "parquet")
        {
            return invalid(format!(
                "{}: a ranking (outputs.ranking) is written as .csv or .parquet",
                path.display()
            ));
        }
        if let Some(path) = &out.weights {
            WeightsFormat::from_path(path)?;
        }
        if out.report_camera.is_some() && out.report_dir.is_none() {
            return invalid(
                "--report-camera (outputs.report_camera) is for a report page (--report-dir, outputs.report_dir)",
            );
        }
        if out.report_dir.is_some() && self.params.edges == EdgeSearch::Layered {
            return invalid(
                "--edges layered (params.edges) lists no edges, and the report page \
                 (--report-dir, outputs.report_dir) draws them; use auto or listed",
            );
        }
        if self.search.out_of_core && (out.report_dir.is_some() || out.copy.is_some()) {
            return invalid(
                "--out-of-core (search.out_of_core) writes no report page or dataset copy \
                 (--report-dir, --write-copy)",
            );
        }
        Ok(())
    }

    /// The rules of what a job reads and how it searches (its data,
    /// features, parameters and search), outputs apart: [`WeighJob::validate`]
    /// and a sweep's.
    fn validate_reading(&self) -> Result<(), PipelineError> {
        self.params.validate()?;
        self.features.validate()?;
        let data = &self.data;
        if data.obs_keys.is_some() || data.image_keys.is_some() || data.frozen_encoder.is_some() {
            return invalid(
                "a weighting job's keys are its features' (features.obs_keys, features.image_keys, \
                 features.encoder), not data.obs_keys, data.image_keys or data.frozen_encoder",
            );
        }
        let search = &self.search;
        if let Some(ray) = &search.ray {
            ray.validate()?;
            if search.out_of_core || search.update.is_some() {
                return invalid(
                    "--ray (search.ray) takes no --out-of-core or --update-search (search.out_of_core, search.update)",
                );
            }
            if self.params.knn == KnnMethod::Approx {
                return invalid(
                    "--ray runs the exact neighbour search; it does not take --knn approx",
                );
            }
        }
        if self.keeps_search() {
            self.params.knn.for_saved_search()?;
        }
        Ok(())
    }

    /// Whether the search is saved, continued or made on a cluster (and is
    /// then exact).
    fn keeps_search(&self) -> bool {
        let s = &self.search;
        s.save.is_some() || s.update.is_some() || s.ray.is_some()
    }

    /// The files the job reads besides a search to update: the dataset and
    /// an encoder's weights file (no output may be one of them; the search
    /// to update may be replaced by `search.save` alone, [`WeighJob::run`]).
    pub fn input_files(&self) -> Vec<PathBuf> {
        let mut files = vec![self.data.path.clone()];
        files.extend(
            self.features
                .encoder
                .as_ref()
                .and_then(|e| e.weights_file())
                .map(PathBuf::from),
        );
        files
    }

    /// Reads a job file (TOML or JSON, as [`WeighJob::to_toml`] writes it):
    /// every setting in it is used or refused.
    pub fn from_file(path: &Path) -> Result<Self, PipelineError> {
        let job: Self = serde_json::from_value(read_job_value(path)?)
            .map_err(|e| PipelineError::Invalid(e.to_string()))
            .within(|| path.display().to_string())?;
        job.validate().within(|| path.display().to_string())?;
        Ok(job)
    }

    /// The job as TOML (what `--print-config` prints and `--config` reads).
    pub fn to_toml(&self) -> Result<String, PipelineError> {
        job_toml(self)
    }

    /// Runs the job on the current rayon pool: reads the features (through
    /// `cache` for an encoder's embeddings), runs the neighbour search
    /// (continued, saved or spread as [`SearchSpec`] says), computes the
    /// weights, and writes every output ([`Outputs`]) or none.
    pub fn run(
        &self,
        cache: Option<&EmbedCache>,
        observer: &dyn Observer,
    ) -> Result<Weighed, PipelineError> {
        self.validate()?;
        self.refuse_clashing_outputs()?;
        let out = &self.outputs;
        let params = self.run_params()?;
        let saved = self
            .search
            .update
            .as_deref()
            .map(read_saved_search)
            .transpose()?;
        let started = Instant::now();
        let scaling = saved.as_ref().and_then(|f| f.scaling.as_ref());
        let input = self.read_input(&params, cache, scaling, observer)?;
        let data = input.loaded();
        let camera = match (&out.report_dir, data) {
            (Some(_), Some(data)) => report_camera(data, out.report_camera.as_deref())?,
            _ => None,
        };
        if out.copy.is_some()
            && !matches!(
                data.map(|d| &d.opened),
                Some(Opened::Robomimic(_) | Opened::Lerobot(_))
            )
        {
            return invalid(
                "--write-copy (outputs.copy) writes robomimic and LeRobot datasets; for this input use the sidecar (--out)",
            );
        }
        let from_cluster = match (&self.search.ray, data) {
            (Some(ray), Some(data)) => {
                let outputs = out.paths();
                let beside = outputs.first().map_or(Path::new("."), PathBuf::as_path);
                Some(ray.search(data, &params, beside, observer)?)
            }
            _ => None,
        };
        let continued = saved.as_ref().map(|f| &f.search).or(from_cluster.as_ref());
        let (mut output, search) = NeighbourSearch::weigh(
            input.features(),
            input.episodes(),
            &params,
            continued,
            self.search.save.is_some(),
            None,
            observer.weights_progress(),
        )
        .within(|| match &self.search.update {
            Some(state) => format!(
                "{} updated from {}",
                self.data.path.display(),
                state.display()
            ),
            None => self.data.path.display().to_string(),
        })?;
        output.normalize(out.normalize);
        let mut staging = gsr_atomic::Staging::new();
        let figures = self.stage_outputs(
            &mut staging,
            &input,
            &params,
            &output,
            search.as_ref(),
            camera.as_deref(),
        )?;
        let ranked = out
            .ranking
            .as_ref()
            .map(|path| (path, ranking::ranked_demos(&output, &input)));
        let filter_key = ranking::takes_filter_key(&input);
        let description = input.description().to_string();
        // A dataset given a filter key is replaced when the staging commits:
        // the run lets go of it first.
        drop(input);
        let ranking = ranked
            .map(|(path, demos)| {
                ranking::stage(
                    &mut staging,
                    path,
                    out.keep.as_ref(),
                    demos,
                    &self.data.path,
                    filter_key,
                    &params,
                )
            })
            .transpose()?;
        staging.commit()?;
        Ok(Weighed {
            output,
            params,
            description,
            figures,
            ranking,
            seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// Refuses a report directory that exists and an output that is one of
    /// the job's inputs (the search `update` reads is an input too, which
    /// only `save` may replace: a search updated in place).
    fn refuse_clashing_outputs(&self) -> Result<(), PipelineError> {
        let out = &self.outputs;
        if let Some(dir) = out.report_dir.as_ref().filter(|d| d.exists()) {
            return invalid(format!(
                "{}: already exists; choose a new directory",
                dir.display()
            ));
        }
        let output_paths = out.paths();
        let outputs: Vec<&Path> = output_paths.iter().map(PathBuf::as_path).collect();
        let every_output: Vec<&Path> = outputs
            .iter()
            .copied()
            .chain(self.search.save.as_deref())
            .collect();
        let mut inputs = self.input_files();
        gsr_atomic::refuse_clashes(&inputs, &every_output)?;
        inputs.extend(self.search.update.clone());
        Ok(gsr_atomic::refuse_clashes(&inputs, &outputs)?)
    }

    /// The parameters the run uses: an automatic `knn` resolved to exact
    /// where the search is kept or continued, the edges listed for a
    /// report page (which draws them).
    fn run_params(&self) -> Result<GsrParams, PipelineError> {
        let mut params = self.params.clone();
        if self.keeps_search() {
            params.knn = params.knn.for_saved_search()?;
        }
        if self.outputs.report_dir.is_some() {
            params.edges = EdgeSearch::Listed;
        }
        Ok(params)
    }

    /// Stages the weights (`.npy`, or a sidecar with the parameters and
    /// report in its footer), the dataset copy, the report JSON, the saved
    /// `search` and the report page; the number of the page's figures.
    fn stage_outputs(
        &self,
        staging: &mut gsr_atomic::Staging,
        input: &WeighInput,
        params: &GsrParams,
        output: &GsrOutput,
        search: Option<&gsr_core::SavedSearch>,
        camera: Option<&str>,
    ) -> Result<Option<usize>, PipelineError> {
        let out = &self.outputs;
        let data = input.loaded();
        let w = output.frame_weights_f32();
        if let Some(path) = &out.weights {
            let staged = staging.path_for(path);
            match WeightsFormat::from_path(path)? {
                WeightsFormat::Npy => weights::write_npy(&staged, &w)?,
                WeightsFormat::Parquet => {
                    let meta = SidecarMeta {
                        params: Some(params.clone()),
                        report: Some(
                            serde_json::to_value(&output.report).expect("a report serialises"),
                        ),
                        features: Some(input.description().to_string()),
                    };
                    weights::write_parquet(&staged, &w, &input.frame_ids(), &meta)?
                }
            }
        }
        if let (Some(dest), Some(data)) = (&out.copy, data) {
            let staged = staging.path_for(dest);
            match &data.opened {
                Opened::Robomimic(r) => robomimic_copy(r, &data.episode_ids, &w, &staged)?,
                Opened::Lerobot(l) => lerobot_copy(l, &data.frame_ids, &w, &staged)?,
                _ => unreachable!("the copy's format was checked above"),
            }
        }
        if let Some(path) = &out.report {
            write_json(&staging.path_for(path), &output.report)?;
        }
        if let (Some(path), Some(search)) = (&self.search.save, search) {
            write_saved_search(&staging.path_for(path), search, input.scaling())?;
        }
        Ok(match (&out.report_dir, data) {
            (Some(dir), Some(data)) => Some(write_report_dir(
                &staging.path_for(dir),
                &self.data.path,
                data,
                params,
                output,
                camera,
            )?),
            _ => None,
        })
    }

    /// Reads the job's features for `params`' stride (through `cache` for an
    /// encoder's embeddings; with `scaling`, a saved search's column
    /// statistics) and says what they are.
    fn read_input(
        &self,
        params: &GsrParams,
        cache: Option<&EmbedCache>,
        scaling: Option<&gsr_data::features::ColumnScaling>,
        observer: &dyn Observer,
    ) -> Result<WeighInput, PipelineError> {
        let started = Instant::now();
        let input = WeighInput::open(
            &self.data,
            &self.features,
            self.search.out_of_core,
            params.stride,
            cache,
            scaling,
            observer,
        )?;
        observer.line(&format!(
            "{} (read in {:.3}s)",
            input.description(),
            started.elapsed().as_secs_f64()
        ));
        Ok(input)
    }
}

/// Writes `value` as pretty-printed JSON to `path`, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), PipelineError> {
    let json = serde_json::to_string_pretty(value)
        .map_err(|e| PipelineError::Invalid(format!("{}: {e}", path.display())))?;
    Ok(gsr_atomic::write_bytes(path, json.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job() -> WeighJob {
        WeighJob {
            outputs: Outputs {
                weights: Some("w.parquet".into()),
                ..Outputs::default()
            },
            ..WeighJob::new(DataSpec::new("d.hdf5"))
        }
    }

    fn keep(name: &str, share: f64) -> KeepSpec {
        KeepSpec {
            name: name.into(),
            share,
        }
    }

    #[test]
    fn a_job_file_s_params_table_keeps_the_defaults_of_the_keys_it_leaves_out() {
        let text = "[data]\npath = \"d.hdf5\"\n[params]\nbeta1 = 2.0\nfailed = \"exclude\"\n\
                    hindsight = 0.5\nstill = 0.25\n[outputs]\nweights = \"w.parquet\"\n";
        let from_file: WeighJob = toml::from_str(text).unwrap();
        assert_eq!(from_file, job());
        let without: WeighJob =
            toml::from_str("[data]\npath = \"d.hdf5\"\n[outputs]\nweights = \"w.parquet\"\n")
                .unwrap();
        assert_eq!(without, job());
        let partial = "[data]\npath = \"d.hdf5\"\n[params]\nbeta1 = 2.0\n[outputs]\nweights = \"w.parquet\"\n";
        let err = toml::from_str::<WeighJob>(partial).unwrap_err().to_string();
        assert!(err.contains("leave out failed, hindsight, still:"), "{err}");
    }

    /// A change that makes a valid job invalid.
    type Spoil = Box<dyn Fn(&mut WeighJob)>;

    #[test]
    fn settings_that_do_not_go_together_are_refused_by_name() {
        job().validate().unwrap();
        let cases: Vec<(Spoil, &str)> = vec![
            (
                Box::new(|j| j.data.obs_keys = Some(vec!["a".into()])),
                "data.obs_keys",
            ),
            (Box::new(|j| j.outputs.weights = None), "writes nothing"),
            (
                Box::new(|j| j.outputs.weights = Some("w.csv".into())),
                ".npy or .parquet",
            ),
            (
                Box::new(|j| j.outputs.report_camera = Some("agentview_image".into())),
                "outputs.report_dir",
            ),
            (
                Box::new(|j| {
                    j.search.out_of_core = true;
                    j.outputs.copy = Some("c.hdf5".into());
                }),
                "search.out_of_core",
            ),
            (
                Box::new(|j| {
                    j.search.ray = Some(RaySpec {
                        address: "auto".into(),
                        python: "python3".into(),
                        blocks: None,
                        task_cpus: 1,
                    });
                    j.params.knn = KnnMethod::Approx;
                }),
                "--knn approx",
            ),
            (
                Box::new(|j| {
                    j.search.save = Some("s.npz".into());
                    j.params.knn = KnnMethod::Approx;
                }),
                "exact",
            ),
            (Box::new(|j| j.params.beta2 = f64::NAN.into()), "beta2"),
            (
                Box::new(|j| j.outputs.keep = Some(keep("best", 0.5))),
                "give outputs.ranking",
            ),
            (
                Box::new(|j| {
                    j.outputs.ranking = Some("r.csv".into());
                    j.outputs.keep = Some(keep("best", 0.0));
                }),
                "outputs.keep.share",
            ),
            (
                Box::new(|j| {
                    j.outputs.ranking = Some("r.csv".into());
                    j.outputs.keep = Some(keep("../best", 0.5));
                }),
                "outputs.keep.name",
            ),
            (
                Box::new(|j| j.outputs.ranking = Some("r.txt".into())),
                ".csv or .parquet",
            ),
        ];
        for (change, needle) in cases {
            let mut bad = job();
            change(&mut bad);
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }

    #[test]
    fn a_sweep_writes_its_directory_only_and_weighs_every_combination() {
        use gsr_core::{Alpha, Beta2};
        let grid = Grid {
            alpha: vec![Alpha::Value(0.5), Alpha::Auto],
            beta1: vec![1.0, 4.0],
            beta2: vec![Beta2::Value(1.0)],
        };
        let sweep = |j: &WeighJob, g: &Grid| {
            j.sweep(g, Path::new("no-such-sweep"), None, &crate::Quiet)
                .err()
                .expect("refused")
                .to_string()
        };
        assert!(sweep(&job(), &grid).contains("directory only"));
        let mut kept = WeighJob::new(DataSpec::new("d.hdf5"));
        kept.search.save = Some("s.npz".into());
        assert!(sweep(&kept, &grid).contains("directory only"));
        let bare = WeighJob::new(DataSpec::new("d.hdf5"));
        let empty = Grid {
            beta1: Vec::new(),
            ..grid.clone()
        };
        assert!(sweep(&bare, &empty).contains("at least one value"));
        let settings: Vec<(Alpha, f64)> = grid
            .settings(&bare.params)
            .iter()
            .map(|p| (p.alpha, p.beta1))
            .collect();
        assert_eq!(
            settings,
            [
                (Alpha::Value(0.5), 1.0),
                (Alpha::Value(0.5), 4.0),
                (Alpha::Auto, 1.0),
                (Alpha::Auto, 4.0)
            ]
        );
    }

    #[test]
    fn a_job_round_trips_through_toml_and_unknown_keys_are_refused() {
        let mut j = job();
        j.params.beta1 = 4.0;
        j.search.save = Some("s.npz".into());
        j.outputs.ranking = Some("r.parquet".into());
        j.outputs.keep = Some(keep("best", 0.5));
        let text = j.to_toml().unwrap();
        let back: WeighJob = toml::from_str(&text).unwrap();
        assert_eq!(back, j);
        assert!(
            toml::from_str::<WeighJob>(&text.replace("[search]", "[search]\nsaev = 1")).is_err()
        );
    }
}
