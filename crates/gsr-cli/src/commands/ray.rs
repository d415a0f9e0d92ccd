//! `gsr weight --ray`: pass 1 of the exact neighbour search on a Ray cluster.
//!
//! Ray's drivers are Python, so this process builds the features as any
//! `gsr weight` run does, writes them to a temporary `.npz` beside the
//! output, and runs `python -m gsr.distributed --search-only`, which spreads
//! pass 1 (the all-pairs screening, the cost that grows as `V^2`) over the
//! cluster's workers and writes the finished search. The run then continues
//! here from that search as an update with no episodes added
//! ([`gsr_core::NeighbourSearch::update`]), which checks that the search
//! belongs to these features and gives exactly the weights of a local run.

use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use gsr_core::{GsrParams, SavedSearch};
use gsr_data::npz::saved_search::read_saved_search;
use gsr_data::npz::{FeatureArray, write_npz};
use gsr_data::open::Loaded;

use crate::args::RayArgs;
use crate::output::say;

/// Runs pass 1 of the exact search for `data` and `params` on the cluster
/// at `address` and returns the search it found. The temporary files live
/// in a hidden directory beside `out` and are removed on return.
pub(crate) fn search_on_cluster(
    ray: &RayArgs,
    address: &str,
    data: &Loaded,
    params: &GsrParams,
    out: &Path,
) -> Result<SavedSearch> {
    if ray.ray_task_cpus == 0 || ray.ray_blocks == Some(0) {
        bail!("--ray-task-cpus and --ray-blocks must be at least 1");
    }
    let beside = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = tempfile::Builder::new()
        .prefix(".gsr-ray-")
        .tempdir_in(beside)
        .with_context(|| format!("cannot make a temporary directory in {}", beside.display()))?;
    let features = dir.path().join("features.npz");
    let search = dir.path().join("search.npz");
    write_features(&features, data)?;
    let mut command = Command::new(&ray.ray_python);
    command
        .args(["-m", "gsr.distributed"])
        .arg(&features)
        .arg("--search-only")
        .arg(&search)
        .args(["--address", address])
        .args(["--stride", &params.stride.to_string()])
        .args(["--tol-neighbors", &params.tol_neighbors.to_string()])
        .args(["--neighbors", &params.neighbors.to_string()])
        .args(["--task-cpus", &ray.ray_task_cpus.to_string()]);
    if let Some(blocks) = ray.ray_blocks {
        command.args(["--blocks", &blocks.to_string()]);
    }
    say!(
        "pass 1 of the neighbour search on the Ray cluster at {address} ({} -m gsr.distributed)",
        ray.ray_python.display()
    );
    let status = command.stdin(Stdio::null()).status().with_context(|| {
        format!(
            "cannot run {} (--ray-python names a Python with the gsr module and ray installed)",
            ray.ray_python.display()
        )
    })?;
    if !status.success() {
        bail!(
            "`{} -m gsr.distributed --search-only` failed ({status}) for the cluster at {address}; its messages are above",
            ray.ray_python.display()
        );
    }
    let saved = read_saved_search(&search)
        .with_context(|| format!("the search the cluster at {address} wrote"))?;
    Ok(saved.search)
}

/// The features, episode ends and success flags of `data`, as the driver reads them.
fn write_features(path: &Path, data: &Loaded) -> Result<()> {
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
    .with_context(|| format!("writing the features for the cluster to {}", path.display()))
}
