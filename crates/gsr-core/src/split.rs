//! Pass 1 of the exact neighbour search as independent tasks, for a cluster
//! (`gsr.distributed` runs them on Ray through the Python module).
//!
//! The vertices are cut into blocks of rows. Task `(I, J)`, `I <= J`,
//! screens the pairs of block `I` with block `J` (on `I = J` every pair of
//! the block, self included) with the same GEMM and f32 screening values as
//! the local search, and returns each row's `L` smallest values against the
//! other block ([`tile_lists`], the worker's kernel: it needs only the two
//! blocks' screening rows). Every unordered pair falls in exactly one task.
//! The driver merges the returned lists row by row ([`SplitSearch::add`]);
//! the `L` smallest of the union of per-task `L` smallest lists are the `L`
//! smallest over all pairs, so the merged lists are what a local pass 1
//! keeps, and [`SplitSearch::finish`] turns them into a [`SavedSearch`] that
//! [`crate::NeighbourSearch::update`] completes on the driver (resolution,
//! tolerances, edges, graph search, retrieval), with exactly the weights of
//! a single-machine run.
//!
//! Cost: `B (B + 1) / 2` tasks for `B` blocks, `V^2 D / 2` multiply-adds in
//! all; each task returns `(|I| + |J|) L` candidates (8 bytes each), so the
//! driver receives about `B V L` of them: fewer, larger blocks send less.

use std::ops::Range;

use crate::distance::{ExactRows, Screening};
use crate::error::GsrError;
use crate::input::{Episodes, FrameBlocks};
use crate::knn::{BlockLists, Cand, RowView, Spans, candidate_cap, list_columns, screen_pairs};
use crate::params::GsrParams;
use crate::progress::NoProgress;
use crate::saved::{SavedSearch, episode_digests};
use crate::vertices::Vertices;

/// The screening rows of consecutive vertices `first..first + n`: `n x D`
/// f32 rows (centred and scaled) and their squared norms, as
/// [`SplitSearch::block`] hands them to a task.
#[derive(Debug, Clone, Copy)]
pub struct ScreenBlock<'a> {
    /// Index of the block's first vertex.
    pub first: usize,
    /// Row-major `n x D` screening rows.
    pub rows: &'a [f32],
    /// `|row|^2` of each row.
    pub sq_norms: &'a [f32],
}

impl ScreenBlock<'_> {
    fn len(&self) -> usize {
        self.sq_norms.len()
    }

    /// The dimension, checking that the rows and norms agree.
    fn dim(&self) -> Result<usize, GsrError> {
        let n = self.len();
        if n == 0 || self.rows.is_empty() || !self.rows.len().is_multiple_of(n) {
            return Err(split_error(format!(
                "a block of {} screening values with {n} norms",
                self.rows.len()
            )));
        }
        Ok(self.rows.len() / n)
    }
}

/// Candidate lists of consecutive vertices `first..first + n`, each sorted
/// by screening value then vertex, padded to `cap` with `(+inf, u32::MAX)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ListBlock {
    /// Index of the first vertex.
    pub first: usize,
    /// Entries per list.
    pub cap: usize,
    /// Candidates held by each list.
    pub lens: Vec<u32>,
    /// `n x cap` screening values.
    pub keys: Vec<f32>,
    /// `n x cap` vertex indices.
    pub idx: Vec<u32>,
}

impl ListBlock {
    fn from_flat(first: usize, cap: usize, flat: &[Cand], lens: &[usize]) -> Self {
        let (lens, keys, idx) = list_columns(flat, lens);
        Self {
            first,
            cap,
            lens,
            keys,
            idx,
        }
    }

    fn rows(&self) -> usize {
        self.lens.len()
    }
}

fn split_error(what: String) -> GsrError {
    GsrError::SavedSearch(format!("split search: {what}"))
}

/// The worker's kernel of task `(I, J)`: the `cap` smallest screening values
/// of every row of `a` against the rows of `b`, and of `b` against `a`
/// (`b = None`: the pairs within `a`, self included). Indices are global.
/// Runs on the current rayon pool; the result does not depend on its size.
pub fn tile_lists(
    a: &ScreenBlock<'_>,
    b: Option<&ScreenBlock<'_>>,
    cap: usize,
) -> Result<(ListBlock, Option<ListBlock>), GsrError> {
    let dim = a.dim()?;
    if cap == 0 {
        return Err(split_error("a list capacity of 0".into()));
    }
    let Some(b) = b else {
        let ids: Vec<u32> = (a.first..a.first + a.len()).map(|v| v as u32).collect();
        let view = RowView {
            ids: Some(&ids),
            rows: a.rows,
            sq: a.sq_norms,
        };
        let spans = Spans::new(a.len(), 0);
        let (flat, lens) = screen_pairs(&view, dim, cap, &spans, None, &NoProgress);
        return Ok((ListBlock::from_flat(a.first, cap, &flat, &lens), None));
    };
    if b.dim()? != dim {
        return Err(split_error(format!(
            "blocks of {dim} and {} columns",
            b.dim()?
        )));
    }
    let (ra, rb) = (a.first..a.first + a.len(), b.first..b.first + b.len());
    if ra.start < rb.end && rb.start < ra.end {
        return Err(split_error(format!(
            "blocks {ra:?} and {rb:?} overlap (a block with itself is `b = None`)"
        )));
    }
    let ids: Vec<u32> = ra.clone().chain(rb.clone()).map(|v| v as u32).collect();
    let rows = [a.rows, b.rows].concat();
    let sq = [a.sq_norms, b.sq_norms].concat();
    let view = RowView {
        ids: Some(&ids),
        rows: &rows,
        sq: &sq,
    };
    let spans = Spans::between(ids.len(), a.len());
    let (flat, lens) = screen_pairs(&view, dim, cap, &spans, None, &NoProgress);
    let na = a.len();
    Ok((
        ListBlock::from_flat(a.first, cap, &flat[..na * cap], &lens[..na]),
        Some(ListBlock::from_flat(
            b.first,
            cap,
            &flat[na * cap..],
            &lens[na..],
        )),
    ))
}

/// The driver's side of a split pass 1: the screening rows cut into blocks,
/// the tasks, and the merged lists (see the module docs).
pub struct SplitSearch {
    fingerprint: SavedSearch,
    screen: Screening,
    blocks: Vec<Range<usize>>,
    merged: BlockLists,
    /// Whether task `(i, j)` (row-major over `i <= j`) has been added.
    done: Vec<bool>,
}

impl SplitSearch {
    /// Checks the input, picks the vertices, computes their screening rows
    /// and cuts them into `blocks` blocks of equal size (`>= 1`; fewer when
    /// there are fewer vertices), so `blocks (blocks + 1) / 2` tasks. The
    /// features are read once (any [`FrameBlocks`] source); only the vertex
    /// rows are kept.
    pub fn new(
        features: impl FrameBlocks,
        episodes: &Episodes,
        params: &GsrParams,
        blocks: usize,
    ) -> Result<Self, GsrError> {
        params.validate()?;
        // A split search is exact: `approx` is refused.
        params.knn.for_saved_search()?;
        if blocks == 0 {
            return Err(GsrError::InvalidParameter {
                name: "blocks",
                value: "0".into(),
                reason: "the vertices need at least one block",
            });
        }
        crate::check_input(&features, episodes)?;
        let dim = features.dim();
        let vertices = Vertices::new(episodes, params.stride);
        let exact = ExactRows::gather(&features, &vertices.frame, &mut |_| {})?;
        let v = vertices.len();
        let screen = Screening::new(&exact, v, dim);
        let cap = candidate_cap(v, params.knn_size());
        let fingerprint = SavedSearch {
            stride: params.stride,
            dim,
            f64_rows: matches!(exact, ExactRows::F64(_)),
            episode_frames: (0..episodes.len())
                .map(|e| episodes.frame_range(e).len() as u64)
                .collect(),
            episode_digests: episode_digests(&exact, dim, &vertices.first),
            centre: screen.centre.clone(),
            scale: screen.scale,
            cap,
            lens: Vec::new(),
            keys: Vec::new(),
            idx: Vec::new(),
        };
        let block_rows = v.div_ceil(blocks);
        let blocks: Vec<Range<usize>> = (0..v)
            .step_by(block_rows)
            .map(|s| s..(s + block_rows).min(v))
            .collect();
        let tasks = blocks.len() * (blocks.len() + 1) / 2;
        Ok(Self {
            fingerprint,
            screen,
            merged: BlockLists::new(v, cap),
            blocks,
            done: vec![false; tasks],
        })
    }

    /// Number of vertices.
    pub fn vertices(&self) -> usize {
        self.screen.sq_norms.len()
    }

    /// Candidates each list keeps (`L`), the `cap` of [`tile_lists`].
    pub fn cap(&self) -> usize {
        self.fingerprint.cap
    }

    /// The vertex ranges of the blocks.
    pub fn blocks(&self) -> &[Range<usize>] {
        &self.blocks
    }

    /// The screening rows of block `b`, for a task.
    pub fn block(&self, b: usize) -> ScreenBlock<'_> {
        let r = self.blocks[b].clone();
        let dim = self.fingerprint.dim;
        ScreenBlock {
            first: r.start,
            rows: &self.screen.rows[r.start * dim..r.end * dim],
            sq_norms: &self.screen.sq_norms[r],
        }
    }

    /// The tasks `(i, j)`, `i <= j`: block `i` with block `j`.
    pub fn tasks(&self) -> Vec<(usize, usize)> {
        let b = self.blocks.len();
        (0..b).flat_map(|i| (i..b).map(move |j| (i, j))).collect()
    }

    fn task_index(&self, (i, j): (usize, usize)) -> Option<usize> {
        let b = self.blocks.len();
        (i <= j && j < b).then(|| i * b - i * (i + 1) / 2 + j)
    }

    /// Merges the result of task `(i, j)`: the lists of block `i` and, for
    /// `i != j`, of block `j`. Refuses an unknown or repeated task and lists
    /// that are not the blocks' (rows, capacity, indices, order).
    pub fn add(
        &mut self,
        task: (usize, usize),
        lists: (ListBlock, Option<ListBlock>),
    ) -> Result<(), GsrError> {
        let t = self
            .task_index(task)
            .ok_or_else(|| split_error(format!("no task {task:?}")))?;
        if self.done[t] {
            return Err(split_error(format!("task {task:?} was added twice")));
        }
        let (i, j) = task;
        let parts = match (i == j, lists) {
            (true, (a, None)) => vec![(i, a)],
            (false, (a, Some(b))) => vec![(i, a), (j, b)],
            _ => {
                return Err(split_error(format!(
                    "task {task:?} needs lists for {} block(s)",
                    if i == j { 1 } else { 2 }
                )));
            }
        };
        for (b, part) in &parts {
            self.check_part(*b, part)?;
        }
        for (_, part) in parts {
            for (r, &len) in part.lens.iter().enumerate() {
                let row = part.first + r;
                let at = r * part.cap;
                for k in at..at + len as usize {
                    let c = Cand {
                        key: part.keys[k],
                        idx: part.idx[k],
                    };
                    if c.key < self.merged.thr[row] {
                        self.merged.push(row, c);
                    }
                }
            }
        }
        self.done[t] = true;
        Ok(())
    }

    fn check_part(&self, b: usize, part: &ListBlock) -> Result<(), GsrError> {
        let r = &self.blocks[b];
        let v = self.vertices();
        if part.first != r.start || part.rows() != r.len() || part.cap != self.cap() {
            return Err(split_error(format!(
                "lists of vertices {}..{} with capacity {} for block {b} ({r:?}, capacity {})",
                part.first,
                part.first + part.rows(),
                part.cap,
                self.cap()
            )));
        }
        if part.keys.len() != part.rows() * part.cap || part.idx.len() != part.keys.len() {
            return Err(split_error(format!(
                "block {b}: {} values and {} indices for {} lists of {}",
                part.keys.len(),
                part.idx.len(),
                part.rows(),
                part.cap
            )));
        }
        for (row, &len) in part.lens.iter().enumerate() {
            let list = row * part.cap..row * part.cap + len as usize;
            if len as usize > part.cap
                || part.idx[list.clone()].iter().any(|&x| x as usize >= v)
                || part.keys[list].iter().any(|k| k.is_nan())
            {
                return Err(split_error(format!(
                    "block {b}: the list of vertex {} is damaged",
                    part.first + row
                )));
            }
        }
        Ok(())
    }

    /// The merged lists as a [`SavedSearch`] of every episode, once every
    /// task is added; [`crate::NeighbourSearch::update`] on the same
    /// features completes the run.
    pub fn finish(self) -> Result<SavedSearch, GsrError> {
        if let Some(t) = self.done.iter().position(|d| !d) {
            let task = self.tasks()[t];
            return Err(split_error(format!("task {task:?} was never added")));
        }
        let (mut flat, mut lens) = (Vec::new(), Vec::new());
        self.merged.append_sorted(&mut flat, &mut lens);
        let (lens, keys, idx) = list_columns(&flat, &lens);
        Ok(SavedSearch {
            lens,
            keys,
            idx,
            ..self.fingerprint
        })
    }
}
