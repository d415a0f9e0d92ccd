//! The features a weighting run reads: the dataset through the one feature
//! builder ([`crate::demos::load_features_with`]), or the `features` of an
//! `.npz` streamed in row blocks when it is larger than memory.

use gsr_core::{Episodes, FrameBlocks};
use gsr_data::dataset::FrameIds;
use gsr_data::features::ColumnScaling;
use gsr_data::npz::blocks::NpzRowBlocks;
use gsr_data::open::Loaded;
use gsr_data::{Format, NpzFeatures};

use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, WithContext, invalid};
use crate::job::{DataSpec, FeatureSpec};
use crate::observer::Observer;

/// The features of a weighting run, read whole or streamed.
pub enum WeighInput {
    /// Read whole, with the dataset it came from.
    Loaded(Box<Loaded>),
    /// Streamed from an `.npz` (only the vertex rows are ever held).
    Streamed(Box<Streamed>),
}

/// An `.npz` whose features are read in row blocks, with its episodes.
pub struct Streamed {
    npz: NpzFeatures<NpzRowBlocks>,
    episodes: Episodes,
    description: String,
}

impl WeighInput {
    /// Opens `data` with `features`, streamed when `out_of_core` (an `.npz`
    /// feature file only, with no settings that build features).
    /// `vertex_stride`: the GSR stride (a pretrained encoder embeds the
    /// vertex frames alone); `scaling`: an updated saved search's column
    /// statistics, used instead of the dataset's own.
    pub fn open(
        data: &DataSpec,
        features: &FeatureSpec,
        out_of_core: bool,
        vertex_stride: usize,
        cache: Option<&EmbedCache>,
        scaling: Option<&ColumnScaling>,
        observer: &dyn Observer,
    ) -> Result<Self, PipelineError> {
        if features.encoder.is_some() {
            gsr_learn::device::check_device_env()?;
        }
        if !out_of_core {
            return Ok(Self::Loaded(Box::new(crate::demos::load_features_with(
                data,
                features,
                Some(vertex_stride),
                cache,
                scaling,
                observer,
            )?)));
        }
        if scaling.is_some() {
            return invalid(
                "the saved search was made from normalised dataset keys, not from an .npz read out of core",
            );
        }
        let path = &data.path;
        let format = match data.format {
            Some(f) => f,
            None => Format::detect(path)?,
        };
        if format != Format::Npz
            || features.obs_keys.is_some()
            || features.norm.is_some()
            || data.filter_key.is_some()
            || features.encoder.is_some()
        {
            return invalid(format!(
                "{}: --out-of-core reads the `features` of an .npz feature file (as `gsr embed` \
                 or np.savez write them), with no --obs-keys, --feature-norm, --filter-key or \
                 --encoder (in a job file: search.out_of_core, without features and data.filter_key)",
                path.display()
            ));
        }
        let npz = gsr_data::npz::read_npz_blocks(path)?;
        let frames = npz.features.frames();
        let episodes = Episodes::new(&npz.episode_ends, frames, npz.success.as_deref())
            .within(|| path.display().to_string())?;
        let description = format!(
            "features: the npz array `features` ({frames} frames x {} columns, {}), as given, read out of core",
            npz.features.dim(),
            npz.features.dtype()
        );
        Ok(Self::Streamed(Box::new(Streamed {
            npz,
            episodes,
            description,
        })))
    }

    /// The features, in memory or streamed.
    pub fn features(&self) -> &(dyn FrameBlocks + Sync) {
        match self {
            Self::Loaded(data) => &data.features,
            Self::Streamed(s) => &s.npz.features,
        }
    }

    /// The episode layout.
    pub fn episodes(&self) -> &Episodes {
        match self {
            Self::Loaded(data) => &data.episodes,
            Self::Streamed(s) => &s.episodes,
        }
    }

    /// What the features are, for the output and the sidecar.
    pub fn description(&self) -> &str {
        match self {
            Self::Loaded(data) => &data.description,
            Self::Streamed(s) => &s.description,
        }
    }

    /// The sidecar identities of the frames.
    pub fn frame_ids(&self) -> FrameIds {
        match self {
            Self::Loaded(data) => data.frame_ids.clone(),
            Self::Streamed(s) => {
                FrameIds::numbered(&s.npz.episode_ends, s.npz.episode_index.as_deref())
            }
        }
    }

    /// The name of every episode, in order.
    pub fn episode_names(&self) -> Vec<String> {
        match self {
            Self::Loaded(data) => data.episode_names(),
            Self::Streamed(s) => gsr_data::open::numbered_episode_names(s.episodes.len()),
        }
    }

    /// The column statistics the features were normalised with, if any.
    pub fn scaling(&self) -> Option<&ColumnScaling> {
        self.loaded().and_then(|d| d.scaling.as_ref())
    }

    /// The dataset read whole, where it was.
    pub fn loaded(&self) -> Option<&Loaded> {
        match self {
            Self::Loaded(data) => Some(data),
            Self::Streamed(_) => None,
        }
    }
}
