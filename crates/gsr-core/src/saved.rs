//! A neighbour search kept for later updates.
//!
//! The exact neighbour search's expensive part is pass 1, the screening GEMM
//! over every pair of vertices ([`crate::knn`]). When episodes are added to a
//! dataset, the pairs among the old vertices do not change: their pass-1
//! candidate lists can be kept and only the pairs that touch a new vertex
//! screened. [`SavedSearch`] holds what that needs: the candidate lists, the
//! screening transform they were computed in (centre and scale, so new values
//! are in the same units), and a fingerprint of the old episodes (their frame
//! counts and a SHA-256 of their vertex rows), so an update refuses a dataset
//! whose first episodes are not the saved ones.
//!
//! Everything after pass 1 (resolution, tolerances, edges, search, retrieval)
//! is recomputed over all vertices: adding episodes changes tolerances, edges
//! and distances to the goal anywhere in the graph. Every decision is still
//! proven with exact f64 distances, so the updated run gives exactly the
//! weights, tolerances, neighbours and edges of a fresh run on the grown
//! dataset.
//!
//! Cost: pass 1 of an update is `O((V0 V1 + V1^2 / 2) D)` for `V0` saved and
//! `V1` new vertices, against `O((V0 + V1)^2 D / 2)` fresh. The saved lists
//! take `8 L` bytes per vertex (`L` = 64 candidates).

use sha2::{Digest, Sha256};

use crate::distance::ExactRows;
use crate::error::GsrError;
use crate::input::Episodes;
use crate::knn::{Cand, Candidates};
use crate::vertices::Vertices;

/// A saved pass-1 neighbour search of an exact run (see the module docs);
/// [`crate::NeighbourSearch::saved`] makes one and
/// [`crate::NeighbourSearch::update`] continues from it.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedSearch {
    /// Vertex stride `n` of the search (§1).
    pub stride: usize,
    /// Feature dimension `D`.
    pub dim: usize,
    /// Whether the features were f64 (else f32); an update must match.
    pub f64_rows: bool,
    /// Frames of each saved episode.
    pub episode_frames: Vec<u64>,
    /// SHA-256 of each saved episode's vertex rows ([`episode_digests`]).
    pub episode_digests: Vec<[u8; 32]>,
    /// Centre subtracted from the rows before screening.
    pub centre: Vec<f64>,
    /// Power-of-two scale of the centred rows.
    pub scale: f64,
    /// Candidates kept per vertex (`L`).
    pub cap: usize,
    /// Candidates held by each vertex's list (`<= cap`).
    pub lens: Vec<u32>,
    /// `V x cap` screening values, each row ascending (by value, then index),
    /// padded with `+inf` past its length.
    pub keys: Vec<f32>,
    /// `V x cap` vertex indices matching `keys`, padded with `u32::MAX`.
    pub idx: Vec<u32>,
}

/// SHA-256 of the vertex rows of every episode: the precision, the dimension
/// and the rows' little-endian bytes, so any change of a vertex feature, of
/// the precision or of the stride (other rows) gives another digest.
/// `first[e]..first[e + 1]` are the vertices of episode `e` (as
/// [`Vertices::first`]).
pub(crate) fn episode_digests(exact: &ExactRows, dim: usize, first: &[usize]) -> Vec<[u8; 32]> {
    use rayon::prelude::*;
    (0..first.len() - 1)
        .into_par_iter()
        .map(|e| {
            let mut hash = Sha256::new();
            let (tag, width) = match exact {
                ExactRows::F32(_) => (b"f32", 4),
                ExactRows::F64(_) => (b"f64", 8),
            };
            hash.update(tag);
            hash.update((dim as u64).to_le_bytes());
            let mut bytes = Vec::with_capacity(dim * width);
            for v in first[e]..first[e + 1] {
                bytes.clear();
                match exact {
                    ExactRows::F32(x) => x[v * dim..(v + 1) * dim]
                        .iter()
                        .for_each(|x| bytes.extend_from_slice(&x.to_le_bytes())),
                    ExactRows::F64(x) => x[v * dim..(v + 1) * dim]
                        .iter()
                        .for_each(|x| bytes.extend_from_slice(&x.to_le_bytes())),
                }
                hash.update(&bytes);
            }
            hash.finalize().into()
        })
        .collect()
}

/// Vertices of an episode of `frames` frames at stride `n` (§1).
fn vertices_of_episode(frames: u64, n: u64) -> u64 {
    frames.div_ceil(n) + u64::from(!(frames - 1).is_multiple_of(n))
}

impl SavedSearch {
    /// Number of saved vertices.
    pub fn vertices(&self) -> usize {
        self.lens.len()
    }

    /// Checks that the parts agree with each other: one row of `cap` per
    /// vertex, as many vertices as the episodes have at the stride, lists
    /// sorted with indices of saved vertices, a finite power-of-two scale.
    /// Errors name the part at fault.
    pub fn validate(&self) -> Result<(), String> {
        let v = self.lens.len();
        if self.stride == 0 || self.dim == 0 {
            return Err(format!(
                "stride {} and dimension {} must be at least 1",
                self.stride, self.dim
            ));
        }
        if self.episode_frames.is_empty() || self.episode_digests.len() != self.episode_frames.len()
        {
            return Err(format!(
                "{} episode digests for {} episodes (need one per episode, at least one episode)",
                self.episode_digests.len(),
                self.episode_frames.len()
            ));
        }
        if let Some(e) = self.episode_frames.iter().position(|&f| f < 2) {
            return Err(format!(
                "episode {e} has {} frame(s); every episode needs at least 2",
                self.episode_frames[e]
            ));
        }
        let expected: u64 = self
            .episode_frames
            .iter()
            .map(|&f| vertices_of_episode(f, self.stride as u64))
            .sum();
        if expected != v as u64 {
            return Err(format!(
                "{v} candidate lists, but the episodes have {expected} vertices at stride {}",
                self.stride
            ));
        }
        if self.centre.len() != self.dim {
            return Err(format!(
                "the centre has {} values for dimension {}",
                self.centre.len(),
                self.dim
            ));
        }
        if let Some(c) = self.centre.iter().position(|c| !c.is_finite()) {
            return Err(format!("centre value {c} is {}", self.centre[c]));
        }
        let mantissa_bits = self.scale.to_bits() & ((1 << 52) - 1);
        if !(self.scale.is_finite() && self.scale > 0.0 && mantissa_bits == 0) {
            return Err(format!(
                "scale {} is not a positive power of two",
                self.scale
            ));
        }
        if self.cap == 0 || self.cap > v {
            return Err(format!(
                "{} candidates per list for {v} vertices (need 1..={v})",
                self.cap
            ));
        }
        if self.keys.len() != v * self.cap || self.idx.len() != v * self.cap {
            return Err(format!(
                "{} keys and {} indices for {v} lists of {}",
                self.keys.len(),
                self.idx.len(),
                self.cap
            ));
        }
        for (u, &len) in self.lens.iter().enumerate() {
            let len = len as usize;
            if len == 0 || len > self.cap {
                return Err(format!(
                    "the list of vertex {u} holds {len} candidates (need 1..={})",
                    self.cap
                ));
            }
            let row = u * self.cap..u * self.cap + len;
            let (keys, idx) = (&self.keys[row.clone()], &self.idx[row]);
            if let Some(j) = idx.iter().position(|&i| i as usize >= v) {
                return Err(format!(
                    "the list of vertex {u} names vertex {} of {v}",
                    idx[j]
                ));
            }
            if let Some(j) = keys.iter().position(|k| k.is_nan()) {
                return Err(format!("the list of vertex {u} has a NaN value at {j}"));
            }
            let ordered = keys
                .windows(2)
                .zip(idx.windows(2))
                .all(|(k, i)| k[0].total_cmp(&k[1]).then(i[0].cmp(&i[1])).is_lt());
            if !ordered {
                return Err(format!(
                    "the list of vertex {u} is not in ascending order of value and index"
                ));
            }
        }
        Ok(())
    }

    /// Whether lists of this length serve a search that keeps `cap` per
    /// vertex: they must hold at least as many, or every saved vertex.
    pub(crate) fn serves_cap(&self, cap: usize) -> bool {
        self.cap >= cap || self.cap == self.vertices()
    }

    /// The saved lists as pass-1 candidates.
    pub(crate) fn candidates(&self) -> Candidates {
        let v = self.vertices();
        Candidates {
            cap: self.cap,
            lists: self
                .keys
                .iter()
                .zip(&self.idx)
                .map(|(&key, &idx)| Cand { key, idx })
                .collect(),
            lens: self.lens.iter().map(|&l| l as usize).collect(),
            complete: self.cap == v,
        }
    }

    /// Checks that the first episodes of `episodes` are the saved ones, with
    /// the same vertex rows, and that the search runs at the saved stride,
    /// dimension and precision; names the first difference.
    pub(crate) fn check_prefix(
        &self,
        episodes: &Episodes,
        stride: usize,
        exact: &ExactRows,
        dim: usize,
        vertices: &Vertices,
    ) -> Result<(), GsrError> {
        let bad = |what: String| Err(GsrError::SavedSearch(what));
        if stride != self.stride {
            return bad(format!(
                "it was made at stride {}, this run has stride {stride}",
                self.stride
            ));
        }
        if dim != self.dim {
            return bad(format!(
                "it was made on {} feature columns, these features have {dim}",
                self.dim
            ));
        }
        let here_f64 = matches!(exact, ExactRows::F64(_));
        if here_f64 != self.f64_rows {
            let name = |f64_rows: bool| if f64_rows { "float64" } else { "float32" };
            return bad(format!(
                "it was made on {} features, these are {}",
                name(self.f64_rows),
                name(here_f64)
            ));
        }
        let saved = self.episode_frames.len();
        if episodes.len() < saved {
            return bad(format!(
                "it holds {saved} episodes, this dataset only {} (an update can only add episodes)",
                episodes.len()
            ));
        }
        for (e, &frames) in self.episode_frames.iter().enumerate() {
            let here = episodes.frame_range(e).len() as u64;
            if here != frames {
                return bad(format!(
                    "episode {e} has {here} frames here and {frames} in the saved search \
                     (an update keeps the saved episodes and adds new ones after them)"
                ));
            }
        }
        let digests = episode_digests(exact, dim, &vertices.first[..=saved]);
        if let Some(e) = (0..saved).find(|&e| digests[e] != self.episode_digests[e]) {
            return bad(format!(
                "the features of episode {e} differ from the saved ones \
                 (an update keeps the saved episodes' feature rows as they were, so features \
                 normalised over the whole dataset need the saved statistics, and adds new \
                 episodes after them)"
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertex_count_follows_the_stride_rule() {
        // frames 0, n, 2n, ... <= T-1, plus T-1 when it is not a multiple of n.
        for frames in 2..40u64 {
            for n in 1..9u64 {
                let mut count = (0..frames).step_by(n as usize).count() as u64;
                if (frames - 1) % n != 0 {
                    count += 1;
                }
                assert_eq!(vertices_of_episode(frames, n), count, "T {frames} n {n}");
            }
        }
    }
}
