//! One module per subcommand.

mod bench;
mod demo;
mod embed;
mod eval;
mod generate;
mod plot;
mod rank;
mod ray;
mod report;
mod results;
mod study;
mod sweep;
mod train;
mod weight;

use anyhow::{Context, Result};

use crate::args::{BenchCommand, Command, ResultsCommand};

/// Runs a parsed command.
pub fn run(command: Command) -> Result<()> {
    // Only the commands that run burn read its device setting.
    if matches!(
        command,
        Command::Train(_)
            | Command::Eval(_)
            | Command::Demo(_)
            | Command::Study(_)
            | Command::Embed(_)
            | Command::Bench(BenchCommand::Train(_) | BenchCommand::Embed(_))
    ) {
        gsr_learn::device::check_device_env()?;
    }
    match command {
        Command::Weight(args) => weight::run(&args),
        Command::Gen(args) => generate::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Study(args) => study::run(&args),
        Command::Rank(args) => rank::run(&args),
        Command::PlotResults(args) => plot::run(&args),
        Command::Results(ResultsCommand::Table(args)) => results::table(&args),
        Command::Results(ResultsCommand::Benchmark(args)) => results::benchmark(&args),
        Command::Results(ResultsCommand::Docs(args)) => results::docs(&args),
        Command::Results(ResultsCommand::Merge(args)) => results::merge(&args),
        Command::Embed(args) => embed::run(&args),
        Command::Bench(BenchCommand::Weights(args)) => bench::weights(&args),
        Command::Bench(BenchCommand::Sim(args)) => bench::sim(&args),
        Command::Bench(BenchCommand::Train(args)) => bench::train(&args),
        Command::Bench(BenchCommand::Embed(args)) => bench::embed(&args),
    }
}

/// Opens the dataset the flags name through the library's one feature
/// builder ([`gsr_pipeline::demos::load_features_with`]): its low-dim keys,
/// or under `--encoder` the embeddings of its camera frames.
///
/// `vertex_stride` is the GSR stride the features are for: a pretrained
/// encoder then embeds the vertex frames only
/// ([`gsr_pipeline::embed::EmbedJob::vertex_stride`]). `scaling`: normalise
/// the feature columns with these statistics (an updated saved search's)
/// instead of the dataset's own.
pub(crate) fn load(
    args: &crate::args::DatasetArgs,
    vertex_stride: Option<usize>,
    scaling: Option<&gsr_data::features::ColumnScaling>,
) -> Result<gsr_data::open::Loaded> {
    let encoder = args.frames.encoder_spec()?;
    if encoder.is_none() && args.cache.given() {
        anyhow::bail!("--embed-cache and --no-embed-cache are for --encoder");
    }
    if encoder.is_some() {
        gsr_learn::device::check_device_env()?;
    }
    let data = gsr_pipeline::DataSpec {
        path: args.dataset.clone(),
        format: args.format.map(Into::into),
        filter_key: args.filter_key.clone(),
        obs_keys: None,
        image_keys: None,
        frozen_encoder: None,
    };
    let features = gsr_pipeline::FeatureSpec {
        obs_keys: args.obs_keys.clone(),
        norm: args.feature_norm.map(Into::into),
        keep_quat_sign: args.keep_quat_sign,
        encoder,
        image_keys: args.frames.image_keys.clone(),
    };
    Ok(gsr_pipeline::demos::load_features_with(
        &data,
        &features,
        vertex_stride,
        args.cache.cache().as_ref(),
        scaling,
        &gsr_pipeline::Bars::new(),
    )?)
}

/// The features a weighting command reads: the dataset loaded whole
/// ([`load`]), or, with `--out-of-core`, the `features` of an `.npz` streamed
/// in row blocks (only the vertex rows are ever held).
pub(crate) enum WeightInput {
    /// Read whole.
    Loaded(Box<gsr_data::open::Loaded>),
    /// Streamed.
    Streamed(Box<Streamed>),
}

/// An `.npz` whose features are read in row blocks, with its episodes.
pub(crate) struct Streamed {
    npz: gsr_data::NpzFeatures<gsr_data::npz::blocks::NpzRowBlocks>,
    episodes: gsr_core::Episodes,
    description: String,
}

impl WeightInput {
    /// Opens the dataset the flags name, streamed when `out_of_core` (an
    /// `.npz` feature file only, without the flags that build features).
    pub(crate) fn open(
        args: &crate::args::DatasetArgs,
        out_of_core: bool,
        vertex_stride: usize,
        scaling: Option<&gsr_data::features::ColumnScaling>,
    ) -> Result<Self> {
        if !out_of_core {
            return Ok(Self::Loaded(Box::new(load(
                args,
                Some(vertex_stride),
                scaling,
            )?)));
        }
        anyhow::ensure!(
            scaling.is_none(),
            "the saved search was made from normalised dataset keys, not from an .npz read out of core"
        );
        let path = &args.dataset;
        let format = match args.format {
            Some(f) => f.into(),
            None => gsr_data::Format::detect(path)?,
        };
        if format != gsr_data::Format::Npz
            || args.obs_keys.is_some()
            || args.feature_norm.is_some()
            || args.filter_key.is_some()
            || args.frames.encoder_spec()?.is_some()
        {
            anyhow::bail!(
                "{}: --out-of-core reads the `features` of an .npz feature file (as `gsr embed` \
                 or np.savez write them), with no --obs-keys, --feature-norm, --filter-key or --encoder",
                path.display()
            );
        }
        let npz = gsr_data::npz::read_npz_blocks(path)?;
        let frames = gsr_core::FrameBlocks::frames(&npz.features);
        let episodes = gsr_core::Episodes::new(&npz.episode_ends, frames, npz.success.as_deref())
            .with_context(|| path.display().to_string())?;
        let description = format!(
            "features: the npz array `features` ({frames} frames x {} columns, {}), as given, read out of core",
            gsr_core::FrameBlocks::dim(&npz.features),
            npz.features.dtype()
        );
        Ok(Self::Streamed(Box::new(Streamed {
            npz,
            episodes,
            description,
        })))
    }

    /// The features, in memory or streamed.
    pub(crate) fn features(&self) -> &(dyn gsr_core::FrameBlocks + Sync) {
        match self {
            Self::Loaded(data) => &data.features,
            Self::Streamed(s) => &s.npz.features,
        }
    }

    /// The episode layout.
    pub(crate) fn episodes(&self) -> &gsr_core::Episodes {
        match self {
            Self::Loaded(data) => &data.episodes,
            Self::Streamed(s) => &s.episodes,
        }
    }

    /// What the features are, for the output and the sidecar.
    pub(crate) fn description(&self) -> &str {
        match self {
            Self::Loaded(data) => &data.description,
            Self::Streamed(s) => &s.description,
        }
    }

    /// The sidecar identities of the frames.
    pub(crate) fn frame_ids(&self) -> gsr_data::dataset::FrameIds {
        match self {
            Self::Loaded(data) => data.frame_ids.clone(),
            Self::Streamed(s) => gsr_data::dataset::FrameIds::numbered(
                &s.npz.episode_ends,
                s.npz.episode_index.as_deref(),
            ),
        }
    }

    /// The name of every episode, in order.
    pub(crate) fn episode_names(&self) -> Vec<String> {
        match self {
            Self::Loaded(data) => data.episode_names(),
            Self::Streamed(s) => gsr_data::open::numbered_episode_names(s.episodes.len()),
        }
    }

    /// The column statistics the features were normalised with, if any.
    pub(crate) fn scaling(&self) -> Option<&gsr_data::features::ColumnScaling> {
        self.loaded().and_then(|d| d.scaling.as_ref())
    }

    /// The dataset read whole, where it was.
    pub(crate) fn loaded(&self) -> Option<&gsr_data::open::Loaded> {
        match self {
            Self::Loaded(data) => Some(data),
            Self::Streamed(_) => None,
        }
    }
}

/// A rayon pool of `threads` workers (all cores when `None`).
pub(crate) fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start worker threads")
}

/// Writes a report as JSON, atomically.
/// Writes a results file (`gsr eval --report`, `gsr bench ... --report`):
/// `value` with the `provenance` of the run beside it (a key of the object,
/// or `{"results": value, "provenance": ...}` for a list), naming the
/// `datasets` it read.
pub(crate) fn write_result(
    path: &std::path::Path,
    value: &impl serde::Serialize,
    datasets: Vec<gsr_env::DatasetFingerprint>,
) -> Result<()> {
    let provenance = serde_json::to_value(gsr_env::Provenance::now(
        gsr_env::Provenance::command_line(),
        datasets,
        rayon::current_num_threads(),
    ))?;
    let json = match serde_json::to_value(value).context("serialising the results")? {
        serde_json::Value::Object(mut map) => {
            map.insert("provenance".into(), provenance);
            serde_json::Value::Object(map)
        }
        other => serde_json::json!({"results": other, "provenance": provenance}),
    };
    write_report(path, &json)
}

pub(crate) fn write_report(path: &std::path::Path, report: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(report).context("serialising the report")?;
    gsr_atomic::write_bytes(path, json.as_bytes())?;
    Ok(())
}
