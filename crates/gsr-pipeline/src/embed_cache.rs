//! A cache of embedded features, so that a second `gsr weight`, `report` or
//! `sweep` with `--encoder` on the same dataset and settings reads the
//! embeddings back instead of computing them (and training the `tcn`
//! encoder or the adapter) again.
//!
//! An entry is the `.npz` that `gsr embed` writes, named by the SHA-256 of:
//! the whole [`EmbedJob`] (encoder and its settings, cameras, low-dim keys,
//! adapter, filter key, batch size) with the dataset's canonical path, and
//! a fingerprint of the dataset and of the encoder's weights file: the
//! relative path, size and modification time of each of their files (every
//! file below a directory dataset). A dataset or a weights file written
//! again gives another key, so a stale entry is never read; nothing is
//! hashed whole, so a hit costs no pass over the data.
//! Entries are written atomically; an entry that cannot be read is an error
//! naming it (delete it to embed again). Beside an entry of the self-trained
//! (`tcn`) encoder lie its networks, one file per camera, so that a policy
//! seeing the cameras through that encoder (`--policy-encoder`) reads them
//! back with the embeddings instead of training them again.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::UNIX_EPOCH;

use gsr_data::FeatureArray;
use gsr_learn::vision::frozen::FrozenNet;
use serde_json::json;

use crate::embed::{EmbedJob, Embedded};
use crate::error::{PipelineError, refused};

/// Bumped when the entries' meaning changes, so old entries are not read.
const CACHE_VERSION: u32 = 2;

/// A directory of cached embeddings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmbedCache {
    dir: PathBuf,
}

impl EmbedCache {
    /// A cache in `dir` (created when the first entry is written).
    pub fn at(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The default place: `$GSR_CACHE_DIR/embeddings`, else
    /// `$XDG_CACHE_HOME/gsr/embeddings`, else `~/.cache/gsr/embeddings`;
    /// none when no such variable is set.
    pub fn default_dir() -> Option<PathBuf> {
        let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
        let root = var("GSR_CACHE_DIR")
            .map(PathBuf::from)
            .or_else(|| var("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("gsr")))
            .or_else(|| var("HOME").map(|h| PathBuf::from(h).join(".cache").join("gsr")))?;
        Some(root.join("embeddings"))
    }

    /// Where the entry for `key` lives.
    pub fn entry(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.npz"))
    }

    /// Where the self-trained encoder of camera `camera` (in the entry's
    /// order) of the entry for `key` lives.
    pub fn encoder_file(&self, key: &str, camera: usize) -> PathBuf {
        self.dir.join(format!("{key}.encoder-{camera}.safetensors"))
    }

    /// The key of `job`'s embeddings (module docs).
    pub fn key(job: &EmbedJob) -> Result<String, PipelineError> {
        use sha2::Digest;
        let dataset = std::fs::canonicalize(&job.dataset)
            .map_err(|e| refused(format!("{}: {e}", job.dataset.display())))?;
        let weights = job.encoder.weights_file().map(fingerprint).transpose()?;
        let material = json!({
            "version": CACHE_VERSION,
            "job": EmbedJob {
                dataset: dataset.clone(),
                vertex_stride: job.vertex_stride_in_use(),
                ..job.clone()
            },
            "weights_files": weights,
            "files": fingerprint(&dataset)?,
        });
        let text = serde_json::to_string(&material).map_err(|e| refused(e.to_string()))?;
        Ok(format!("{:x}", sha2::Sha256::digest(text.as_bytes())))
    }

    /// The entry for `key`, if there is one.
    pub fn read(&self, key: &str) -> Result<Option<Embedded>, PipelineError> {
        let path = self.entry(key);
        if !path.is_file() {
            return Ok(None);
        }
        let damaged = |what: &str| {
            refused(format!(
                "{}: a damaged embedding cache entry ({what}); delete it to embed again",
                path.display()
            ))
        };
        let npz = gsr_data::npz::read_npz(&path).map_err(|e| damaged(&e.to_string()))?;
        let FeatureArray::F32(features) = npz.features else {
            return Err(damaged("features are not float32"));
        };
        let provenance = npz
            .provenance
            .as_deref()
            .and_then(|p| serde_json::from_str(p).ok())
            .ok_or_else(|| damaged("no provenance"))?;
        let episodes = npz.episode_ends.len();
        let success = npz.success.unwrap_or_else(|| vec![true; episodes]);
        // The entry is checked as any input is, and its faults are its own,
        // not the dataset's.
        gsr_core::Episodes::new(&npz.episode_ends, features.nrows(), Some(&success))
            .map_err(|e| damaged(&e.to_string()))?;
        if let Some(i) = features.iter().position(|v| !v.is_finite()) {
            let (row, column) = (i / features.ncols().max(1), i % features.ncols().max(1));
            return Err(damaged(&format!(
                "{} at frame {row}, column {column}",
                features[[row, column]]
            )));
        }
        let episode_index = npz
            .episode_index
            .ok_or_else(|| damaged("no episode_index"))?;
        if episode_index.len() != episodes {
            return Err(damaged(&format!(
                "{} episode_index values for {episodes} episodes",
                episode_index.len()
            )));
        }
        Ok(Some(Embedded {
            features,
            success,
            episode_index,
            episode_ends: npz.episode_ends,
            provenance,
        }))
    }

    /// Stores `embedded` as the entry for `key`, with the networks of the
    /// self-trained encoders among `nets` (each file atomically; the
    /// embeddings last, so an entry is never without its networks).
    pub fn write(
        &self,
        key: &str,
        embedded: &Embedded,
        nets: &[Arc<FrozenNet>],
    ) -> Result<PathBuf, PipelineError> {
        std::fs::create_dir_all(&self.dir)
            .map_err(|e| refused(format!("{}: {e}", self.dir.display())))?;
        for (camera, net) in nets.iter().enumerate() {
            if matches!(**net, FrozenNet::Tcn { .. }) {
                let bytes = net.network_bytes()?;
                gsr_atomic::write_bytes(&self.encoder_file(key, camera), &bytes)?;
            }
        }
        let path = self.entry(key);
        embedded.write(&path)?;
        Ok(path)
    }
}

/// `(relative path, size, modification time in ns)` of `path` (a file) or of
/// every file below it (a directory), sorted.
fn fingerprint(path: &Path) -> Result<Vec<(String, u64, u128)>, PipelineError> {
    let mut out = Vec::new();
    let mut pending = vec![path.to_path_buf()];
    while let Some(p) = pending.pop() {
        let io = |e: std::io::Error| refused(format!("{}: {e}", p.display()));
        let meta = std::fs::metadata(&p).map_err(io)?;
        if meta.is_dir() {
            for entry in std::fs::read_dir(&p).map_err(io)? {
                pending.push(entry.map_err(io)?.path());
            }
            continue;
        }
        let modified = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let relative = p.strip_prefix(path).unwrap_or(&p).display().to_string();
        out.push((relative, meta.len(), modified));
    }
    out.sort();
    Ok(out)
}
