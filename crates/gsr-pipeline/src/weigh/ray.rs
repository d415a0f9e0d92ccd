//! Pass 1 of the exact neighbour search on a Ray cluster (`gsr weight
//! --ray`, a job's `[search.ray]`).
//!
//! Ray's drivers are Python, so this process builds the features as any
//! weighting run does, writes them to a temporary `.npz` beside the weights
//! output, and runs `python -m gsr.distributed --search-only`, which spreads
//! pass 1 (the all-pairs screening, the cost that grows as `V^2`) over the
//! cluster's workers and writes the finished search. The run then continues
//! here from that search as an update with no episodes added
//! ([`gsr_core::NeighbourSearch::update`]), which checks that the search
//! belongs to these features and gives exactly the weights of a local run.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use gsr_core::{GsrParams, SavedSearch};
use gsr_data::npz::saved_search::read_saved_search;
use gsr_data::npz::{FeatureArray, write_npz};
use gsr_data::open::Loaded;
use serde::{Deserialize, Serialize};

use crate::error::{PipelineError, WithContext, invalid};
use crate::observer::Observer;

/// Where and how pass 1 runs on a Ray cluster.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RaySpec {
    /// `HOST:PORT` of the cluster's head, or `auto` for the cluster this
    /// machine belongs to.
    pub address: String,
    /// The Python that runs the driver: it needs the `gsr` module (this
    /// version) and `ray` (default `python3`).
    #[serde(default = "default_python")]
    pub python: PathBuf,
    /// Blocks of vertices; each pair of blocks is one task (default:
    /// ceil(sqrt(8 x task slots)), about four tasks per slot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blocks: Option<usize>,
    /// Ray CPUs (and threads) of each task (default 1).
    #[serde(default = "one")]
    pub task_cpus: usize,
}

fn default_python() -> PathBuf {
    PathBuf::from("python3")
}

fn one() -> usize {
    1
}

impl RaySpec {
    /// Refuses task and block counts of 0.
    pub fn validate(&self) -> Result<(), PipelineError> {
        if self.task_cpus == 0 || self.blocks == Some(0) {
            return invalid(
                "--ray-task-cpus and --ray-blocks (search.ray.task_cpus, blocks) must be at least 1",
            );
        }
        Ok(())
    }

    /// Runs pass 1 of the exact search for `data` and `params` on the
    /// cluster and returns the search it found. The temporary files live in
    /// a hidden directory beside `out` and are removed on return.
    pub fn search(
        &self,
        data: &Loaded,
        params: &GsrParams,
        out: &Path,
        observer: &dyn Observer,
    ) -> Result<SavedSearch, PipelineError> {
        self.validate()?;
        let address = &self.address;
        let beside = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let dir = tempfile::Builder::new()
            .prefix(".gsr-ray-")
            .tempdir_in(beside)
            .map_err(|e| {
                PipelineError::Invalid(format!(
                    "cannot make a temporary directory in {}: {e}",
                    beside.display()
                ))
            })?;
        let features = dir.path().join("features.npz");
        let search = dir.path().join("search.npz");
        write_features(&features, data).within(|| {
            format!(
                "writing the features for the cluster to {}",
                features.display()
            )
        })?;
        let mut command = Command::new(&self.python);
        command
            .args(["-m", "gsr.distributed"])
            .arg(&features)
            .arg("--search-only")
            .arg(&search)
            .args(["--address", address])
            .args(["--stride", &params.stride.to_string()])
            .args(["--tol-neighbors", &params.tol_neighbors.to_string()])
            .args(["--neighbors", &params.neighbors.to_string()])
            .args(["--task-cpus", &self.task_cpus.to_string()]);
        if let Some(blocks) = self.blocks {
            command.args(["--blocks", &blocks.to_string()]);
        }
        observer.line(&format!(
            "pass 1 of the neighbour search on the Ray cluster at {address} ({} -m gsr.distributed)",
            self.python.display()
        ));
        let python = self.python.display();
        let status = command.stdin(Stdio::null()).status().map_err(|e| {
            PipelineError::Invalid(format!(
                "cannot run {python} (--ray-python names a Python with the gsr module and ray installed): {e}"
            ))
        })?;
        if !status.success() {
            return invalid(format!(
                "`{python} -m gsr.distributed --search-only` failed ({status}) for the cluster at {address}; its messages are above"
            ));
        }
        let saved = read_saved_search(&search)
            .within(|| format!("the search the cluster at {address} wrote"))?;
        Ok(saved.search)
    }
}

/// The features, episode ends and success flags of `data`, as the driver reads them.
fn write_features(path: &Path, data: &Loaded) -> Result<(), gsr_data::DataError> {
    let episodes = &data.episodes;
    let ends: Vec<i64> = (0..episodes.len())
        .map(|e| episodes.frame_range(e).end as i64)
        .collect();
    let success: Vec<bool> = (0..episodes.len()).map(|e| episodes.success(e)).collect();
    let index: Vec<i64> = data.episode_ids.iter().map(|&e| e as i64).collect();
    let provenance =
        serde_json::json!({ "written_by": "gsr weight --ray", "features": data.description });
    let provenance = provenance.to_string();
    match &data.features {
        FeatureArray::F32(a) => write_npz(path, a, &ends, &success, &index, &provenance),
        FeatureArray::F64(a) => write_npz(path, a, &ends, &success, &index, &provenance),
    }
}
