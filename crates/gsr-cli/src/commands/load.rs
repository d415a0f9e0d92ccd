//! Opening a dataset as the flags describe and turning it into GSR input.

use anyhow::{Context, Result, bail};
use gsr_core::Episodes;
use gsr_data::dataset::FrameIds;
use gsr_data::lerobot::Lerobot;
use gsr_data::npz::read_npz;
use gsr_data::robomimic::Robomimic;
use gsr_data::zarr::ZarrReplay;
use gsr_data::{DatasetSource, FeatureArray, FeatureOptions, Format, build_features};

use crate::args::DatasetArgs;

/// An opened dataset of any format.
pub enum Opened {
    /// `.npz` features.
    Npz,
    /// robomimic HDF5.
    Robomimic(Robomimic),
    /// LeRobot directory.
    Lerobot(Lerobot),
    /// zarr replay buffer.
    Zarr(ZarrReplay),
}

impl Opened {
    /// The observation-level dataset, for formats that have one.
    pub fn source(&self) -> Option<&dyn DatasetSource> {
        match self {
            Opened::Npz => None,
            Opened::Robomimic(s) => Some(s),
            Opened::Lerobot(s) => Some(s),
            Opened::Zarr(s) => Some(s),
        }
    }
}

/// GSR input made from a dataset.
pub struct Loaded {
    /// The dataset as opened.
    pub opened: Opened,
    /// Feature matrix.
    pub features: FeatureArray,
    /// Episode layout of the weighted frames.
    pub episodes: Episodes,
    /// Indices (into the dataset's episodes) of the weighted episodes.
    pub episode_ids: Vec<usize>,
    /// Sidecar identities of the weighted frames.
    pub frame_ids: FrameIds,
    /// One line on where the features came from.
    pub description: String,
}

/// Reads the dataset named by `args` and builds its features.
pub fn load(args: &DatasetArgs) -> Result<Loaded> {
    let path = &args.dataset;
    let format = match args.format {
        Some(f) => f.into(),
        None => Format::detect(path)?,
    };
    let at = || path.display().to_string();
    if format == Format::Npz {
        if args.obs_keys.is_some() || args.feature_norm.is_some() || args.filter_key.is_some() {
            bail!(
                "{}: --obs-keys, --feature-norm and --filter-key do not apply to .npz input \
                 (its `features` are used exactly as given)",
                at()
            );
        }
        let data = read_npz(path)?;
        let episodes = Episodes::new(
            &data.episode_ends,
            data.features.frames(),
            data.success.as_deref(),
        )
        .with_context(at)?;
        return Ok(Loaded {
            opened: Opened::Npz,
            frame_ids: FrameIds::consecutive(&data.episode_ends),
            episode_ids: (0..episodes.len()).collect(),
            description: format!(
                "features: the npz array `features` ({} columns), as given",
                data.features.view().dim()
            ),
            features: data.features,
            episodes,
        });
    }
    let opened = match format {
        Format::Robomimic => Opened::Robomimic(Robomimic::open(path)?),
        Format::Lerobot => Opened::Lerobot(Lerobot::open(path)?),
        Format::Zarr => Opened::Zarr(ZarrReplay::open(path)?),
        Format::Npz => unreachable!("handled above"),
    };
    let episode_ids = match (&opened, &args.filter_key) {
        (Opened::Robomimic(r), Some(key)) => r.filter(key)?,
        (_, Some(_)) => bail!("{}: --filter-key applies to robomimic files only", at()),
        (o, None) => (0..o.source().expect("not npz").episodes().len()).collect(),
    };
    if episode_ids.is_empty() {
        bail!("{}: the selection has no episodes", at());
    }
    let source = opened.source().expect("not npz");
    let options = FeatureOptions {
        obs_keys: args.obs_keys.clone(),
        norm: args.feature_norm.map(Into::into).unwrap_or_default(),
        keep_quat_sign: args.keep_quat_sign,
    };
    let built = build_features(source, &episode_ids, &options)?;
    let episodes = Episodes::new(
        &built.episode_ends,
        built.features.nrows(),
        built.success.as_deref(),
    )
    .with_context(at)?;
    let keys: Vec<String> = built
        .keys
        .iter()
        .map(|(k, w)| format!("{k}[{w}]"))
        .collect();
    let description = format!(
        "features: {} ({} columns, {:?} normalised{}) from {} of {} episodes",
        keys.join(", "),
        built.features.ncols(),
        options.norm,
        if built.quat_keys.is_empty() {
            String::new()
        } else {
            format!(
                ", quaternion signs canonicalised: {}",
                built.quat_keys.join(", ")
            )
        },
        episode_ids.len(),
        source.episodes().len(),
    );
    Ok(Loaded {
        frame_ids: FrameIds::of(source, &episode_ids),
        features: FeatureArray::F64(built.features),
        episodes,
        episode_ids,
        description,
        opened,
    })
}
