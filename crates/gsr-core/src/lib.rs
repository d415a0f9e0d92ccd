//! # gsr-core: GSR demonstration weights
//!
//! GSR (Graph Search and Retrieval) weights every frame of a set of
//! demonstrations for weighted behaviour cloning, `E[w(o, a) log pi(a | o)]`
//! (paper Eq. 1). It picks every `n`-th frame as a graph vertex, joins vertices
//! of similar features with augmented edges, measures each vertex's graph
//! distance to the goal, and lets every vertex pass its unit of weight to the
//! nearest vertices that reach the goal faster. `docs/definition.md`
//! defines every step exactly; each module here implements one step:
//!
//! | step | module |
//! |---|---|
//! | input checks | [`input`] |
//! | §1 vertices, frame owners | [`vertices`] |
//! | exact distances, screening | [`distance`] |
//! | §3/§7 exact k-NN | [`knn`] (approximate, opt-in: [`ann`]) |
//! | §3 tolerance | [`tolerance`] |
//! | §4 augmented edges | [`edges`] (alpha, automatic alpha: [`alpha`]) |
//! | §5 graph search | [`search`] (on [`graph::Adjacency`]; without the edge list: `layered`) |
//! | §6-7 Q and retrieval | [`retrieval`] |
//! | report | [`report`] (two runs side by side: [`compare`]) |
//! | updates after adding episodes | [`saved`] |
//! | pass 1 as tasks for a cluster | [`split`] |
//!
//! The neighbour search is exact by default (an f32 GEMM screens pairs, f64
//! re-checks every decision), uses `O(V (K + M) + edges)` memory and gives
//! bit-identical results for any thread count; [`KnnMethod::Approx`] trades
//! exactness for `V log V` time on millions of vertices ([`ann`]).
//!
//! ```
//! use gsr_core::{compute_weights, Episodes, Features, GsrParams, NoProgress};
//! // Two episodes of a 1-D task moving from 0 to 1; the second one dawdles.
//! let mut x: Vec<f32> = (0..=10).map(|t| t as f32 / 10.0).collect();
//! x.extend((0..=20).map(|t| t as f32 / 20.0));
//! let features = ndarray::Array2::from_shape_vec((x.len(), 1), x).unwrap();
//! let episodes = Episodes::new(&[11, 32], 32, None).unwrap();
//! let params = GsrParams { stride: 2, ..GsrParams::default() };
//! let out = compute_weights(Features::F32(features.view()), &episodes, &params, &NoProgress).unwrap();
//! assert_eq!(out.frame_weights.len(), 32);
//! let mean = |r: std::ops::Range<usize>| out.frame_weights[r.clone()].iter().sum::<f64>() / r.len() as f64;
//! assert!(mean(0..11) > mean(11..32), "the quick demo gains weight");
//! ```

pub mod alpha;
pub mod ann;
pub mod avx;
pub mod beta2;
pub mod compare;
pub mod distance;
pub mod edges;
pub mod error;
pub mod graph;
mod groups;
pub mod input;
pub mod knn;
mod layered;
pub mod memory;
pub mod params;
pub mod progress;
mod project;
pub mod rank;
pub mod report;
pub mod retrieval;
pub mod saved;
pub mod search;
pub mod setting;
pub mod split;
pub mod stillness;
pub mod tolerance;
pub mod vertices;

use std::time::Instant;

pub use crate::alpha::{Alpha, AlphaChoice, AlphaPoint};
pub use crate::beta2::{Beta2, Beta2Choice, Beta2Point, effective_share};
pub use crate::compare::{RunComparison, compare_runs, spearman};
pub use crate::edges::{AugmentedEdges, OverflowRows, OverflowScan, overflow_pairs};
pub use crate::error::GsrError;
pub use crate::input::{Episodes, Features, FrameBlocks};
pub use crate::knn::Knn;
pub use crate::memory::MemoryUse;
pub use crate::params::{
    DEFAULT_ALPHA, DEFAULT_HINDSIGHT, DEFAULT_STILL, EdgeSearch, FailedEpisodes, GsrParams,
    KnnMethod, PAPER_ALPHA, PAPER_BETA2, SearchKey, TOL_EPS, parse_still,
};
pub use crate::progress::{NoProgress, Progress};
pub use crate::rank::{DemoRank, rank_demos};
pub use crate::report::{Report, StageTimes, Summary};
pub use crate::saved::SavedSearch;
pub use crate::setting::Setting;
pub use crate::split::{ListBlock, ScreenBlock, SplitSearch, tile_lists};
pub use crate::stillness::{FrameSteps, StillFrames, StillSummary};
pub use crate::vertices::Vertices;

use crate::distance::{ExactRows, Screening};
use crate::graph::Adjacency;
use crate::search::UNREACHABLE;
use serde::{Deserialize, Serialize};

/// Output normalisation of the per-frame weights (docs/definition.md §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalize {
    /// The raw weights (default).
    #[default]
    None,
    /// Rescale so the frame weights have mean 1.
    Mean1,
}

impl Normalize {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Normalize::None => "none",
            Normalize::Mean1 => "mean1",
        }
    }
}

/// Everything a GSR run computes, for inspection and plotting.
#[derive(Debug, Clone)]
pub struct GsrOutput {
    /// The weight of every frame, in frame order (§8).
    pub frame_weights: Vec<f64>,
    /// The weight `w[v]` of every vertex (§7).
    pub vertex_weights: Vec<f64>,
    /// The vertices and their frames (§1).
    pub vertices: Vertices,
    /// `Tol_raw(v)` (§3).
    pub raw_tolerance: Vec<f64>,
    /// `Tol(v)` (§3).
    pub tolerance: Vec<f64>,
    /// Exact neighbours of every vertex, self included (§3, §7).
    pub knn: Knn,
    /// The augmented edges (§4), when they were listed
    /// ([`EdgeSearch::Listed`]); `None` after the layered search, which only
    /// counts them (the report has the counts).
    pub edges: Option<AugmentedEdges>,
    /// `d(v)`, [`search::UNREACHABLE`] for `+inf` (§5).
    pub distance_to_goal: Vec<u32>,
    /// `Q(v)` (§6), `-inf` where the transition leads nowhere.
    pub q: Vec<f64>,
    /// What the run reports.
    pub report: Report,
}

impl GsrOutput {
    /// Applies an output normalisation to the frame weights and updates the report.
    pub fn normalize(&mut self, mode: Normalize) {
        if mode == Normalize::Mean1 {
            let mean = self.frame_weights.iter().sum::<f64>() / self.frame_weights.len() as f64;
            if mean > 0.0 {
                self.frame_weights.iter_mut().for_each(|w| *w /= mean);
            }
        }
        self.report.normalize = mode.name().to_string();
        summarise_frames(&mut self.report, &self.frame_weights);
    }

    /// The frame weights as f32, as written to `.npy` and parquet.
    pub fn frame_weights_f32(&self) -> Vec<f32> {
        self.frame_weights.iter().map(|&w| w as f32).collect()
    }
}

fn summarise_frames(report: &mut Report, w: &[f64]) {
    report.frame_weight = Summary::of(w.iter().copied());
    report.rejected_fraction = rank::rejected_share(w.iter().copied());
}

/// Computes GSR weights (Algorithm 1, lines 2-9) exactly as docs/definition.md defines them.
///
/// # Arguments
/// * `features`: `frames x D`, finite, f32 or f64, any layout: an in-memory
///   [`Features`] view, or any [`FrameBlocks`] source read block by block
///   (out of core; only the vertex rows are kept).
/// * `episodes`: episode boundaries and success flags for the same frames.
/// * `params`: the GSR parameters (defaults from the spec).
/// * `progress`: receives progress of the neighbour search.
///
/// Runs on the current rayon pool; results are identical for any pool size.
///
/// # Complexity
/// `O(V^2 D)` GEMM flops (each vertex pair once), `O(V (K + M) D)` exact work,
/// `O(V (K + M) + E)` memory beyond the input, plus `O(V D)` for the vertex
/// rows.
pub fn compute_weights(
    features: impl FrameBlocks,
    episodes: &Episodes,
    params: &GsrParams,
    progress: &dyn Progress,
) -> Result<GsrOutput, GsrError> {
    NeighbourSearch::new(features, episodes, params, progress)?.weights(params, progress)
}

/// The checks of a source's shape against its episodes that come before
/// any reading.
pub(crate) fn check_input(features: &dyn FrameBlocks, episodes: &Episodes) -> Result<(), GsrError> {
    if features.frames() == 0 {
        return Err(GsrError::NoFrames);
    }
    if features.dim() == 0 {
        return Err(GsrError::NoFeatureColumns);
    }
    if episodes.frames() != features.frames() {
        return Err(GsrError::EpisodeEndsMismatch {
            last: episodes.frames() as i64,
            frames: features.frames(),
        });
    }
    Ok(())
}

/// The part of a GSR run that depends only on the vertices and the feature
/// space (stride, `K`, `M`): vertices (§1), exact neighbours (§3, §7) and
/// tolerances (§3). Several settings of `alpha`, `beta1`, `beta2` and the
/// degree cap then reuse it ([`NeighbourSearch::weights`]), which is what
/// `gsr sweep` does: the neighbour search is the expensive step.
pub struct NeighbourSearch<'a> {
    episodes: &'a Episodes,
    frames: usize,
    dim: usize,
    searched: GsrParams,
    vertices: Vertices,
    exact: ExactRows,
    screen: Screening,
    knn: Knn,
    candidates: knn::Candidates,
    /// Which search ran (`Auto` resolved).
    method: KnnMethod,
    raw_tolerance: Vec<f64>,
    tolerance: Vec<f64>,
    /// Every frame's step to the next, kept when the search's parameters
    /// ask for [`GsrParams::still`] ([`SearchKey::frame_steps`]).
    steps: Option<FrameSteps>,
    /// Vertices whose pass-1 lists came from a [`SavedSearch`].
    reused: usize,
    seconds: StageTimes,
    /// The memory budget and the peaks after the search's stages.
    usage: MemoryUse,
}

impl<'a> NeighbourSearch<'a> {
    /// Checks the input and runs the neighbour search for `params`'s stride,
    /// `K` and `M` (the other parameters are not used here).
    pub fn new(
        features: impl FrameBlocks,
        episodes: &'a Episodes,
        params: &GsrParams,
        progress: &dyn Progress,
    ) -> Result<Self, GsrError> {
        Self::from_blocks(&features, episodes, params, None, progress)
    }

    /// [`NeighbourSearch::new`] for a dataset whose first episodes are those
    /// of `saved` (same frame counts and vertex features; new episodes after
    /// them): only the screening pairs that touch a new vertex are computed,
    /// the rest comes from `saved` ([`saved`] module docs). The result, and
    /// every weight computed from it, is exactly that of
    /// [`NeighbourSearch::new`] on the whole dataset. An update is exact:
    /// `KnnMethod::Auto` runs exact, `Approx` is refused.
    ///
    /// Errors: [`GsrError::SavedSearch`] naming the first mismatch (stride,
    /// dimension, precision, an episode's length or features), besides the
    /// errors of [`NeighbourSearch::new`].
    pub fn update(
        features: impl FrameBlocks,
        episodes: &'a Episodes,
        params: &GsrParams,
        saved: &SavedSearch,
        progress: &dyn Progress,
    ) -> Result<Self, GsrError> {
        Self::from_blocks(&features, episodes, params, Some(saved), progress)
    }

    /// The weights of a run that may continue a saved search and may keep
    /// its own (`gsr weight --update-search / --save-search`,
    /// `gsr.compute_weights(update_search=, save_search=)`): the search is
    /// continued from `start` ([`NeighbourSearch::update`]) or made afresh
    /// ([`NeighbourSearch::new`]), weighed with `scan` for the overflow rows
    /// ([`NeighbourSearch::weights_with_scan`]), and returned for saving
    /// when `keep` ([`NeighbourSearch::saved`]). A search continued or kept
    /// is exact ([`KnnMethod::for_saved_search`]: `auto` runs exact,
    /// `approx` is refused).
    pub fn weigh(
        features: impl FrameBlocks,
        episodes: &'a Episodes,
        params: &GsrParams,
        start: Option<&SavedSearch>,
        keep: bool,
        scan: Option<&dyn OverflowScan>,
        progress: &dyn Progress,
    ) -> Result<(GsrOutput, Option<SavedSearch>), GsrError> {
        let exact;
        let params = if start.is_some() || keep {
            exact = GsrParams {
                knn: params.knn.for_saved_search()?,
                ..params.clone()
            };
            &exact
        } else {
            params
        };
        let search = Self::from_blocks(&features, episodes, params, start, progress)?;
        let out = search.weights_with_scan(params, scan, progress)?;
        let kept = keep.then(|| search.saved()).transpose()?;
        Ok((out, kept))
    }

    /// [`NeighbourSearch::new`] and [`NeighbourSearch::update`] on any block
    /// source (one code path for in-memory and out-of-core features, fresh
    /// and updated searches).
    fn from_blocks(
        features: &dyn FrameBlocks,
        episodes: &'a Episodes,
        params: &GsrParams,
        saved: Option<&SavedSearch>,
        progress: &dyn Progress,
    ) -> Result<Self, GsrError> {
        let t0 = Instant::now();
        params.validate()?;
        check_input(features, episodes)?;
        let dim = features.dim();
        let key = params.search_key();
        memory::check_run_fits(
            features.frames(),
            dim,
            Vertices::count(episodes, params.stride),
            key.frame_steps,
        )?;
        let budget = memory::Budget::current();
        let mut usage = MemoryUse::new(budget);
        let vertices = Vertices::new(episodes, params.stride);
        let mut steps = key.frame_steps.then(|| FrameSteps::new(features.frames()));
        let exact = ExactRows::gather(features, &vertices.frame, &mut |block| {
            if let Some(steps) = &mut steps {
                steps.observe(block);
            }
        })?;
        let screen = match saved {
            None => Screening::new(&exact, vertices.len(), dim),
            Some(saved) => {
                Self::screening_for_update(saved, episodes, params, &exact, dim, &vertices)?
            }
        };
        let mut seconds = StageTimes {
            vertices: t0.elapsed().as_secs_f64(),
            ..StageTimes::default()
        };

        progress.stage_done("vertices");
        usage.stage_done("vertices");
        let t = Instant::now();
        let raw_tolerance = tolerance::raw_tolerances(&vertices, &exact, dim);
        let method = match params.knn {
            KnnMethod::Auto if saved.is_some() => KnnMethod::Exact,
            KnnMethod::Auto => {
                // An automatic alpha may build edges up to the grid's last.
                let alpha = params
                    .alpha
                    .value()
                    .unwrap_or(alpha::AUTO_ALPHA_GRID[alpha::AUTO_ALPHA_GRID.len() - 1]);
                let edges = || {
                    ann::estimated_edges(&exact, dim, &raw_tolerance, params.tol_neighbors, alpha)
                };
                ann::auto_method(
                    vertices.len(),
                    dim,
                    rayon::current_num_threads(),
                    edges,
                    budget.bytes,
                )
            }
            chosen => chosen,
        };
        let (knn, candidates) = if method == KnnMethod::Approx {
            ann::approx_search(&exact, &screen, dim, params.knn_size(), progress)?
        } else {
            let saved_lists = saved.map(SavedSearch::candidates);
            knn::exact_knn(
                &exact,
                &screen,
                dim,
                params.knn_size(),
                saved_lists.as_ref(),
                progress,
            )
        };
        if progress.cancelled() {
            return Err(GsrError::Cancelled);
        }
        // The still frames' references come from the retrieval sets.
        if let Some(steps) = &mut steps {
            steps.finish(episodes, &vertices, &knn, params.neighbors);
        }
        seconds.knn = t.elapsed().as_secs_f64();

        progress.stage_done("knn");
        usage.stage_done("knn");
        let t = Instant::now();
        let tol = tolerance::tolerances(&raw_tolerance, &knn, params.tol_neighbors);
        seconds.tolerance = t.elapsed().as_secs_f64();
        progress.stage_done("tolerance");
        usage.stage_done("tolerance");
        Ok(Self {
            episodes,
            frames: features.frames(),
            dim,
            searched: params.clone(),
            vertices,
            exact,
            screen,
            knn,
            candidates,
            method,
            raw_tolerance,
            tolerance: tol,
            steps,
            reused: saved.map_or(0, SavedSearch::vertices),
            seconds,
            usage,
        })
    }

    /// Checks `saved` against this run ([`SavedSearch::check_prefix`]) and
    /// builds the screening rows in its units.
    fn screening_for_update(
        saved: &SavedSearch,
        episodes: &Episodes,
        params: &GsrParams,
        exact: &ExactRows,
        dim: usize,
        vertices: &Vertices,
    ) -> Result<Screening, GsrError> {
        saved.validate().map_err(GsrError::SavedSearch)?;
        params.knn.for_saved_search()?;
        saved.check_prefix(episodes, params.stride, exact, dim, vertices)?;
        let v = vertices.len();
        if !saved.serves_cap(knn::candidate_cap(v, params.knn_size())) {
            return Err(GsrError::SavedSearch(format!(
                "it keeps {} candidates per vertex, this search needs {} (K + 1 or M is larger than when it was saved)",
                saved.cap,
                knn::candidate_cap(v, params.knn_size())
            )));
        }
        let screen = Screening::with_transform(exact, v, dim, saved.centre.clone(), saved.scale);
        // Screening values are f32: rows far outside the saved range could overflow.
        let worst = 4.0 * screen.max_norm * screen.max_norm;
        if !worst.is_finite() || worst >= f32::MAX as f64 {
            return Err(GsrError::SavedSearch(
                "the new episodes' features are too far outside the saved ones' range to share its screening units; run a fresh search".into(),
            ));
        }
        Ok(screen)
    }

    /// What [`NeighbourSearch::update`] needs to continue this search after
    /// episodes are added ([`saved`] module docs). Exact searches only
    /// ([`GsrError::SavedSearch`] for an approximate one).
    pub fn saved(&self) -> Result<SavedSearch, GsrError> {
        if self.method != KnnMethod::Exact {
            return Err(GsrError::SavedSearch(
                "only an exact neighbour search can be saved for updates; this one was approx"
                    .into(),
            ));
        }
        let c = &self.candidates;
        let (lens, keys, idx) = knn::list_columns(&c.lists, &c.lens);
        Ok(SavedSearch {
            stride: self.searched.stride,
            dim: self.dim,
            f64_rows: matches!(self.exact, ExactRows::F64(_)),
            episode_frames: (0..self.episodes.len())
                .map(|e| self.episodes.frame_range(e).len() as u64)
                .collect(),
            episode_digests: saved::episode_digests(&self.exact, self.dim, &self.vertices.first),
            centre: self.screen.centre.clone(),
            scale: self.screen.scale,
            cap: c.cap,
            lens,
            keys,
            idx,
        })
    }

    /// The parameters the search was run for.
    pub fn params(&self) -> &GsrParams {
        &self.searched
    }

    /// The augmented edges (§4) at `alpha`, with the optional degree cap;
    /// [`GsrError::Cancelled`] when `progress` asks to stop.
    fn edges_at(
        &self,
        alpha: f64,
        cap: Option<usize>,
        scan: Option<&dyn OverflowScan>,
        progress: &dyn Progress,
    ) -> Result<AugmentedEdges, GsrError> {
        let edges = match self.method {
            KnnMethod::Approx => ann::approx_edges(
                &self.exact,
                &self.screen,
                self.dim,
                &self.candidates,
                &self.tolerance,
                alpha,
                progress,
            )?,
            _ => edges::augmented_edges(&self.edge_test(alpha), scan, progress)?,
        };
        if progress.cancelled() {
            return Err(GsrError::Cancelled);
        }
        Ok(match cap {
            Some(cap) => edges.capped(&self.exact, self.dim, self.vertices.len(), cap),
            None => edges,
        })
    }

    /// An estimate of the augmented edges at `alpha` (§4) before any is
    /// found: exact where every ball fits its candidate list (sparse data),
    /// sampled among the vertices whose balls overflow
    /// ([`edges::EdgeTest::estimated_edges`]). What listing them would
    /// hold is [`memory::LISTED_BYTES_PER_EDGE`] bytes per edge.
    pub fn estimated_edges(&self, alpha: f64) -> f64 {
        self.edge_test(alpha).estimated_edges()
    }

    /// Refuses to list the edges at `alpha` when, with the run's floor,
    /// their pairs and adjacency ([`memory::LISTED_BYTES_PER_EDGE`] per edge,
    /// [`edges::EdgeTest::estimated_edges`] of them) would pass the budget
    /// of the run; the error says that the layered search needs no list,
    /// or why it cannot run here (`unfit`).
    fn check_listed_edges_fit(
        &self,
        alpha: f64,
        unfit: Option<&'static str>,
    ) -> Result<(), GsrError> {
        let budget = self.usage.budget();
        let floor = memory::run_parts(
            self.frames,
            self.dim,
            self.vertices.len(),
            self.steps.is_some(),
        )
        .expect("counted when the search began");
        let floor_bytes: u64 = floor.iter().map(|p| p.1).sum();
        // Every pair listed would still fit: nothing to estimate.
        let v = self.vertices.len() as f64;
        let most = v * (v - 1.0) / 2.0 * memory::LISTED_BYTES_PER_EDGE;
        if floor_bytes as f64 + most <= budget.bytes as f64 {
            return Ok(());
        }
        let edges = self.estimated_edges(alpha);
        let edge_bytes = (edges * memory::LISTED_BYTES_PER_EDGE) as u64;
        if floor_bytes.saturating_add(edge_bytes) <= budget.bytes {
            return Ok(());
        }
        let mut parts = vec![("listed edges", edge_bytes)];
        parts.extend(floor);
        let hint = match unfit {
            None => {
                "; the layered search (`edges = layered`, `--edges layered`) needs no edge list"
                    .to_string()
            }
            Some(reason) => {
                format!("; the layered search, which needs no edge list, cannot run here: {reason}")
            }
        };
        Err(GsrError::TooLarge {
            what: format!("about {edges:.0} augmented edges listed at alpha {alpha}"),
            needed: floor_bytes.checked_add(edge_bytes),
            parts: memory::describe_parts(&parts),
            limit: budget.describe(),
            hint,
        })
    }

    /// The edge test at `alpha` over this search's lists and tolerances.
    fn edge_test(&self, alpha: f64) -> edges::EdgeTest<'_> {
        edges::EdgeTest::new(
            &self.exact,
            &self.screen,
            self.dim,
            &self.candidates,
            &self.tolerance,
            alpha,
        )
    }

    /// Whether `params` run the layered search ([`EdgeSearch`]): `auto`
    /// does where it applies, `layered` is refused where it does not; with
    /// the reason it does not apply, if any.
    fn layered(
        &self,
        params: &GsrParams,
        scan: Option<&dyn OverflowScan>,
    ) -> Result<(bool, Option<&'static str>), GsrError> {
        let unfit = if self.method != KnnMethod::Exact {
            Some("it needs the exact neighbour search")
        } else if params.alpha == Alpha::Auto {
            Some("the automatic alpha measures the listed edges")
        } else if params.max_aug_degree.is_some() {
            Some("the degree cap needs the listed edges")
        } else if scan.is_some() {
            Some("a cluster rescan lists the edges")
        } else {
            None
        };
        match (params.edges, unfit) {
            (EdgeSearch::Listed, _) => Ok((false, unfit)),
            (EdgeSearch::Auto, unfit) => Ok((unfit.is_none(), unfit)),
            (EdgeSearch::Layered, None) => Ok((true, None)),
            (EdgeSearch::Layered, Some(reason)) => Err(GsrError::InvalidParameter {
                name: "edges",
                value: "layered".into(),
                reason,
            }),
        }
    }

    /// The over-reach curve of the edges along [`alpha::AUTO_ALPHA_GRID`]
    /// and the automatic alpha it gives ([`alpha`] module docs), for the
    /// edge set with the degree cap `cap`.
    pub fn auto_alpha(
        &self,
        cap: Option<usize>,
        progress: &dyn Progress,
    ) -> Result<AlphaChoice, GsrError> {
        Ok(self.auto_alpha_edges(cap, None, progress)?.0)
    }

    /// [`NeighbourSearch::auto_alpha`] and the edge set at the chosen alpha.
    fn auto_alpha_edges(
        &self,
        cap: Option<usize>,
        scan: Option<&dyn OverflowScan>,
        progress: &dyn Progress,
    ) -> Result<(AlphaChoice, AugmentedEdges), GsrError> {
        let (choice, edges) = alpha::choose(alpha::OVER_REACH_LIMIT, |a| {
            let edges = self.edges_at(a, cap, scan, progress)?;
            let point = alpha::over_reach(&edges, &self.exact, self.dim, &self.raw_tolerance, a);
            Ok((point, edges))
        })?;
        tracing::info!(
            alpha = choice.alpha,
            within_limit = choice.within_limit,
            "automatic alpha chosen"
        );
        Ok((choice, edges))
    }

    /// Edges (§4), graph search (§5), Q and retrieval (§6-7) for `params`,
    /// which must share the search's stride, `K` and `M`. Gives exactly what
    /// [`compute_weights`] gives for `params`.
    pub fn weights(
        &self,
        params: &GsrParams,
        progress: &dyn Progress,
    ) -> Result<GsrOutput, GsrError> {
        self.weights_with_scan(params, None, progress)
    }

    /// [`NeighbourSearch::weights`] with the rescan of overflowing edge balls
    /// run through `scan` (a cluster, see [`edges::OverflowScan`]) when
    /// given; the exact search only (an approximate one ignores it). Gives
    /// exactly what [`NeighbourSearch::weights`] gives when `scan` finds
    /// every candidate pair.
    pub fn weights_with_scan(
        &self,
        params: &GsrParams,
        scan: Option<&dyn OverflowScan>,
        progress: &dyn Progress,
    ) -> Result<GsrOutput, GsrError> {
        self.check_reusable_for(params)?;
        if progress.cancelled() {
            return Err(GsrError::Cancelled);
        }
        let (vertices, episodes) = (&self.vertices, self.episodes);
        let mut seconds = self.seconds;
        let t0 = Instant::now();
        let (layered, unfit) = self.layered(params, scan)?;
        let mut usage = self.usage.clone();
        if !layered && self.method == KnnMethod::Exact {
            let alphas = match params.alpha {
                Alpha::Value(a) => a,
                // The automatic alpha lists the edges up to the grid's last.
                Alpha::Auto => alpha::AUTO_ALPHA_GRID[alpha::AUTO_ALPHA_GRID.len() - 1],
            };
            self.check_listed_edges_fit(alphas, unfit)?;
        }
        let t = Instant::now();
        let (alpha, alpha_choice, edges) = match params.alpha {
            Alpha::Value(a) if layered => (a, None, None),
            Alpha::Value(a) => (
                a,
                None,
                Some(self.edges_at(a, params.max_aug_degree, scan, progress)?),
            ),
            Alpha::Auto => {
                let (choice, edges) =
                    self.auto_alpha_edges(params.max_aug_degree, scan, progress)?;
                (choice.alpha, Some(choice), Some(edges))
            }
        };
        seconds.edges = t.elapsed().as_secs_f64();

        progress.stage_done("edges");
        usage.stage_done("edges");
        let t = Instant::now();
        let (distance_to_goal, counts) = match &edges {
            Some(edges) => {
                let adjacency = Adjacency::from_pairs(vertices.len(), &edges.pairs);
                let d = search::distances_to_goal(vertices, episodes, &adjacency);
                (d, edges.counts(vertices))
            }
            None => {
                layered::distances_to_goal(&self.edge_test(alpha), vertices, episodes, progress)?
            }
        };
        seconds.search = t.elapsed().as_secs_f64();

        progress.stage_done("search");
        usage.stage_done("search");
        let t = Instant::now();
        let q = retrieval::transition_values(
            vertices,
            episodes,
            &distance_to_goal,
            params.failed,
            params.hindsight,
        );
        let mut retrieved = self.retrieve(params, &q);
        let still = params.still.map(|still| {
            self.steps
                .as_ref()
                .expect("the search key asks for the steps of a still setting")
                .still_frames(vertices, still)
        });
        if let Some(still) = &still {
            still.zero(&mut retrieved.frame_weights);
        }
        seconds.retrieval = t.elapsed().as_secs_f64();
        seconds.total =
            seconds.vertices + seconds.knn + seconds.tolerance + t0.elapsed().as_secs_f64();
        progress.stage_done("retrieval");
        usage.stage_done("retrieval");
        if let Some(peak) = usage.peak_gb()
            && peak > usage.budget_gb
        {
            tracing::warn!(
                peak_gb = peak,
                budget_gb = usage.budget_gb,
                stage = usage.peak_stage(),
                "the run's peak resident memory passed its budget"
            );
        }
        let stages = Stages {
            alpha,
            alpha_choice,
            layered,
            counts,
            seconds,
            usage,
        };
        let mut report = self.report(params, &stages, &distance_to_goal, &retrieved);
        report.still = still.map(|s| s.summary);
        tracing::info!(
            vertices = report.vertices,
            augmented_edges = report.augmented_edges,
            seconds = seconds.total,
            "GSR weights computed"
        );
        Ok(GsrOutput {
            frame_weights: retrieved.frame_weights,
            vertex_weights: retrieved.vertex.weights,
            vertices: vertices.clone(),
            raw_tolerance: self.raw_tolerance.clone(),
            tolerance: self.tolerance.clone(),
            knn: self.knn.clone(),
            edges,
            distance_to_goal,
            q,
            report,
        })
    }

    /// Refuses `params` that are invalid or ask for another neighbour
    /// search than the one made (stride, `K`, `M`, exact or approximate,
    /// with or without the frames' steps: [`GsrParams::search_key`]).
    fn check_reusable_for(&self, params: &GsrParams) -> Result<(), GsrError> {
        params.validate()?;
        if params.search_key() != self.searched.search_key() {
            return Err(GsrError::InvalidParameter {
                name: "stride/neighbors/tol_neighbors/knn/still",
                value: format!(
                    "{}/{}/{}/{}/{}",
                    params.stride,
                    params.neighbors,
                    params.tol_neighbors,
                    params.knn,
                    params.still.map_or("off".into(), |q| q.to_string())
                ),
                reason: "a reused neighbour search fixes them (still: on or off, whether it kept the frames' steps)",
            });
        }
        Ok(())
    }

    /// The retrieval weights (Eq. 4) of the transition values `q`, at
    /// `params.beta2` or the one chosen for the target share of
    /// `--beta2 auto` (`params.share_target()`), spread to the frames their vertices own.
    fn retrieve(&self, params: &GsrParams, q: &[f64]) -> Retrieved {
        let owners = self.vertices.owner_of_frames(self.frames);
        let weigh = |beta2: f64| {
            let vw = retrieval::retrieval_weights(&self.knn, &self.tolerance, q, params, beta2);
            let frames: Vec<f64> = owners.iter().map(|&v| vw.weights[v as usize]).collect();
            (frames, vw)
        };
        let (beta2, beta2_choice, (frame_weights, vertex)) = match params.beta2 {
            Beta2::Value(b) => (b, None, weigh(b)),
            Beta2::Auto => {
                let (choice, built) =
                    beta2::choose(params.share_target(), weigh, |(frames, _)| frames);
                tracing::info!(
                    beta2 = choice.beta2,
                    share = choice.share,
                    reached = choice.reached,
                    "automatic beta2 chosen"
                );
                (choice.beta2, Some(choice), built)
            }
        };
        Retrieved {
            beta2,
            beta2_choice,
            frame_weights,
            vertex,
        }
    }

    /// The run's report from what its stages found.
    fn report(
        &self,
        params: &GsrParams,
        stages: &Stages,
        distance_to_goal: &[u32],
        retrieved: &Retrieved,
    ) -> Report {
        let (vertices, episodes) = (&self.vertices, self.episodes);
        let failed = (0..episodes.len())
            .filter(|&e| !episodes.success(e))
            .count();
        let mut report = Report {
            frames: self.frames,
            episodes: episodes.len(),
            failed_episodes: failed,
            feature_dim: self.dim,
            vertices: vertices.len(),
            dataset_edges: vertices.len() - episodes.len() + (episodes.len() - failed),
            augmented_edges: stages.counts.edges,
            augmented_edges_cross_episode: stages.counts.cross_episode,
            augmented_degree_cap: params.max_aug_degree,
            alpha: stages.alpha,
            alpha_choice: stages.alpha_choice.clone(),
            beta2: Some(retrieved.beta2),
            beta2_choice: retrieved.beta2_choice.clone(),
            reachable_vertices: distance_to_goal
                .iter()
                .filter(|&&d| d != UNREACHABLE)
                .count(),
            dropped_units: retrieved.vertex.dropped,
            tolerance: Summary::of(self.tolerance.iter().copied()),
            distance_to_goal: Summary::of(
                distance_to_goal
                    .iter()
                    .filter(|&&d| d != UNREACHABLE)
                    .map(|&d| d as f64),
            ),
            frame_weight: Summary::default(),
            rejected_fraction: 0.0,
            normalize: Normalize::None.name().to_string(),
            knn: self.method,
            knn_rescanned: self.knn.rescanned,
            knn_screen: self.knn.screen,
            edge_search: if stages.layered {
                EdgeSearch::Layered
            } else {
                EdgeSearch::Listed
            },
            edge_rescanned: stages.counts.rescanned,
            edge_rescan_share: stages.counts.rescan_share,
            reused_vertices: self.reused,
            threads: rayon::current_num_threads(),
            seconds: stages.seconds,
            memory: stages.usage.clone(),
            still: None,
        };
        summarise_frames(&mut report, &retrieved.frame_weights);
        report
    }
}

/// What a weighting run's graph stages found, for its report.
struct Stages {
    alpha: f64,
    alpha_choice: Option<AlphaChoice>,
    /// Whether the edges were tested layer by layer instead of listed.
    layered: bool,
    counts: edges::EdgeCounts,
    seconds: StageTimes,
    usage: MemoryUse,
}

/// The retrieval stage's weights and the `beta2` they were made with.
struct Retrieved {
    beta2: f64,
    beta2_choice: Option<Beta2Choice>,
    frame_weights: Vec<f64>,
    vertex: retrieval::VertexWeights,
}
