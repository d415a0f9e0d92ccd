//! # gsr-data: datasets in, weights out
//!
//! Reads demonstration datasets as users have them and writes the weights back
//! in the forms their trainers load.
//!
//! * One dataset model ([`dataset::DatasetSource`]: episodes of named
//!   per-frame arrays, actions, success flags) with adapters for robomimic
//!   HDF5 ([`robomimic`]), LeRobot v2.1/v3.0 ([`lerobot`]) and
//!   diffusion_policy zarr replay buffers ([`zarr`]); each reads only the keys
//!   asked for, so image arrays are never loaded for low-dim features.
//!   Camera frames are read on demand: arrays of the file, PNG/JPEG bytes in
//!   parquet, or LeRobot's mp4 videos through [`video`] (ffmpeg libraries).
//! * [`features`] turns selected keys into the feature matrix GSR needs
//!   (quaternion signs made consistent, columns normalised). `.npz` files
//!   ([`npz`]) carry a ready feature matrix used exactly as given.
//! * [`open`] opens any of them by path and options and returns the GSR
//!   input (features, episodes, frame identities): one entry point for the
//!   command line and the Python module.
//! * [`weights`] writes the sidecar (`.npy` or parquet) and [`copy`] writes a
//!   copy of a robomimic file or LeRobot dataset carrying the weights.
//!
//! Every writer is atomic (temporary file or directory beside the target, then
//! a rename): a failed run leaves no partial output and never touches the input.

mod cache;
mod contain;
pub mod copy;
pub mod dataset;
mod encoded;
pub mod error;
pub mod features;
pub mod lerobot;
pub mod memory;
pub mod npz;
pub mod open;
pub mod ranking;
pub mod rlds;
pub mod robomimic;
pub mod video;
pub mod weights;
pub mod zarr;

pub use crate::dataset::{DatasetSource, EpisodeInfo, Format, KeyInfo};
pub use crate::error::DataError;
pub use crate::features::{BuiltFeatures, FeatureNorm, FeatureOptions, build_features};
pub use crate::npz::{FeatureArray, NpzFeatures};

/// Opens a robomimic, LeRobot, zarr or RLDS dataset (`.npz` feature files are read
/// with [`npz::read_npz`] instead: they hold features, not observations).
pub fn open_source(
    path: &std::path::Path,
    format: Format,
) -> Result<Box<dyn DatasetSource>, DataError> {
    Ok(match format {
        Format::Robomimic => Box::new(robomimic::Robomimic::open(path)?),
        Format::Lerobot => Box::new(lerobot::Lerobot::open(path)?),
        Format::Zarr => Box::new(zarr::ZarrReplay::open(path)?),
        Format::Rlds => Box::new(rlds::Rlds::open(path)?),
        Format::Npz => {
            return Err(DataError::Selection {
                path: path.to_path_buf(),
                problem: "an .npz holds a feature matrix, not observations; read it with read_npz"
                    .into(),
            });
        }
    })
}
