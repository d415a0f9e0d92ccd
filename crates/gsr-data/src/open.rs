//! Opening a dataset of any format and turning it into GSR input: the one
//! entry point the command line and the Python module share.

use std::path::{Path, PathBuf};

use gsr_core::Episodes;

use crate::dataset::FrameIds;
use crate::error::DataError;
use crate::features::FeatureNorm;
use crate::lerobot::Lerobot;
use crate::npz::{read_npz, read_npz_blocks};
use crate::rlds::Rlds;
use crate::robomimic::Robomimic;
use crate::zarr::ZarrReplay;
use crate::{DatasetSource, FeatureArray, FeatureOptions, Format, build_features};

/// What to read and how to make features of it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoadOptions {
    /// The dataset: robomimic `.hdf5`, LeRobot directory, `.zarr` directory or `.npz`.
    pub dataset: PathBuf,
    /// Its format (default: detected from the path).
    pub format: Option<Format>,
    /// Observation keys to concatenate (default: every non-image key). Not for `.npz`.
    pub obs_keys: Option<Vec<String>>,
    /// Column normalisation (default z-score). Not for `.npz`.
    pub feature_norm: Option<FeatureNorm>,
    /// Keep quaternion signs as stored.
    pub keep_quat_sign: bool,
    /// Only the demos of robomimic's `mask/<key>`.
    pub filter_key: Option<String>,
    /// Normalise with these statistics instead of the dataset's own (an
    /// update of a saved search; see [`crate::features::ColumnScaling`]).
    pub feature_scaling: Option<crate::features::ColumnScaling>,
}

fn selection(path: &Path, problem: impl Into<String>) -> DataError {
    DataError::Selection {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

fn episodes(
    path: &Path,
    ends: &[i64],
    frames: usize,
    success: Option<&[bool]>,
) -> Result<Episodes, DataError> {
    Episodes::new(ends, frames, success).map_err(|e| DataError::Malformed {
        path: path.to_path_buf(),
        problem: e.to_string(),
    })
}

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
    /// RLDS / TFDS TFRecord shards.
    Rlds(Rlds),
}

impl Opened {
    /// The observation-level dataset, for formats that have one.
    pub fn source(&self) -> Option<&dyn DatasetSource> {
        match self {
            Opened::Npz => None,
            Opened::Robomimic(s) => Some(s),
            Opened::Lerobot(s) => Some(s),
            Opened::Zarr(s) => Some(s),
            Opened::Rlds(s) => Some(s),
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
    /// The observation keys and their widths, in column order (empty for `.npz`).
    pub keys: Vec<(String, usize)>,
    /// One line on where the features came from.
    pub description: String,
    /// The statistics the feature columns were normalised with (`None`:
    /// as stored, and for `.npz`).
    pub scaling: Option<crate::features::ColumnScaling>,
}

impl Loaded {
    /// Names of the loaded episodes: the dataset's own, or `episode N` for `.npz`.
    pub fn episode_names(&self) -> Vec<String> {
        match self.opened.source() {
            Some(s) => self
                .episode_ids
                .iter()
                .map(|&e| s.episodes()[e].name.clone())
                .collect(),
            None => numbered_episode_names(self.episodes.len()),
        }
    }
}

/// The names of `n` episodes that have none of their own (feature files):
/// `episode 0`, `episode 1`, ...
pub fn numbered_episode_names(n: usize) -> Vec<String> {
    (0..n).map(|e| format!("episode {e}")).collect()
}

/// Opens an observation dataset (robomimic, LeRobot, zarr, RLDS) and picks
/// its episodes: those of robomimic's `mask/<filter_key>` or of the RLDS split
/// `<filter_key>`, or all.
pub fn select(
    path: &Path,
    format: Format,
    filter_key: Option<&str>,
) -> Result<(Opened, Vec<usize>), DataError> {
    let opened = match format {
        Format::Robomimic => Opened::Robomimic(Robomimic::open(path)?),
        Format::Lerobot => Opened::Lerobot(Lerobot::open(path)?),
        Format::Zarr => Opened::Zarr(ZarrReplay::open(path)?),
        Format::Rlds => Opened::Rlds(Rlds::open(path)?),
        Format::Npz => return Err(selection(path, "an .npz is read as features")),
    };
    let episode_ids = match (&opened, filter_key) {
        (Opened::Robomimic(r), Some(key)) => r.filter(key)?,
        (Opened::Rlds(r), Some(split)) => r.split(split)?,
        (_, Some(_)) => {
            return Err(selection(
                path,
                "filter keys apply to robomimic masks and RLDS splits only",
            ));
        }
        (o, None) => (0..o.source().map_or(0, |s| s.episodes().len())).collect(),
    };
    if episode_ids.is_empty() {
        return Err(selection(path, "the selection has no episodes"));
    }
    Ok((opened, episode_ids))
}

/// The identities of the frames [`load`] reads from `path` (robomimic's
/// `mask/<filter_key>` or an RLDS split when given), without reading any
/// feature: the episode layout only, for matching weights to a dataset.
pub fn frame_ids(
    path: &Path,
    format: Option<Format>,
    filter_key: Option<&str>,
) -> Result<FrameIds, DataError> {
    let format = match format {
        Some(f) => f,
        None => Format::detect(path)?,
    };
    if format == Format::Npz {
        if filter_key.is_some() {
            return Err(selection(path, "filter keys do not apply to .npz input"));
        }
        let npz = read_npz_blocks(path)?;
        return Ok(FrameIds::numbered(
            &npz.episode_ends,
            npz.episode_index.as_deref(),
        ));
    }
    let (opened, episode_ids) = select(path, format, filter_key)?;
    let source = opened
        .source()
        .ok_or_else(|| selection(path, "an .npz is read as features"))?;
    Ok(FrameIds::of(source, &episode_ids))
}

/// Reads the dataset named by `args` and builds its features.
pub fn load(args: &LoadOptions) -> Result<Loaded, DataError> {
    let path = &args.dataset;
    let format = match args.format {
        Some(f) => f,
        None => Format::detect(path)?,
    };
    if format == Format::Npz {
        if args.obs_keys.is_some()
            || args.feature_norm.is_some()
            || args.filter_key.is_some()
            || args.feature_scaling.is_some()
        {
            return Err(selection(
                path,
                "obs keys, feature normalisation and filter keys do not apply to .npz input \
                 (its `features` are used exactly as given)",
            ));
        }
        let data = read_npz(path)?;
        let episodes = episodes(
            path,
            &data.episode_ends,
            data.features.frames(),
            data.success.as_deref(),
        )?;
        return Ok(Loaded {
            opened: Opened::Npz,
            keys: Vec::new(),
            frame_ids: FrameIds::numbered(&data.episode_ends, data.episode_index.as_deref()),
            episode_ids: (0..episodes.len()).collect(),
            description: format!(
                "features: the npz array `features` ({} columns), as given",
                data.features.view().dim()
            ),
            features: data.features,
            episodes,
            scaling: None,
        });
    }
    let (opened, episode_ids) = select(path, format, args.filter_key.as_deref())?;
    let Some(source) = opened.source() else {
        return Err(selection(path, "an .npz is read as features"));
    };
    let options = FeatureOptions {
        obs_keys: args.obs_keys.clone(),
        norm: args
            .feature_scaling
            .as_ref()
            .map_or(args.feature_norm.unwrap_or_default(), |s| s.norm),
        keep_quat_sign: args.keep_quat_sign,
        scaling: args.feature_scaling.clone(),
    };
    let built = build_features(source, &episode_ids, &options)?;
    let episodes = episodes(
        path,
        &built.episode_ends,
        built.features.nrows(),
        built.success.as_deref(),
    )?;
    let keys: Vec<String> = built
        .keys
        .iter()
        .map(|(k, w)| format!("{k}[{w}]"))
        .collect();
    let description = format!(
        "features: {} ({} columns, {:?} normalised{}{}) from {} of {} episodes",
        keys.join(", "),
        built.features.ncols(),
        options.norm,
        if args.feature_scaling.is_some() {
            " with the saved search's statistics"
        } else {
            ""
        },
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
        scaling: built.scaling,
        keys: built.keys,
        frame_ids: FrameIds::of(source, &episode_ids),
        features: FeatureArray::F64(built.features),
        episodes,
        episode_ids,
        description,
        opened,
    })
}
