//! What a run reports (docs/definition.md, "What a run reports").

use serde::{Deserialize, Serialize};

/// Minimum, median and maximum of a set of values (`None` fields when empty).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// Smallest value.
    pub min: Option<f64>,
    /// Median (mean of the two middle values for an even count).
    pub median: Option<f64>,
    /// Largest value.
    pub max: Option<f64>,
}

impl Summary {
    /// `min / median / max` with 4 decimals (`-` for missing values).
    pub fn text(&self) -> String {
        let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
        format!("{} / {} / {}", f(self.min), f(self.median), f(self.max))
    }

    /// Summarises `values` (ignores NaN; sorts a copy).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return Self::default();
        }
        v.sort_unstable_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Self {
            min: Some(v[0]),
            median: Some(median),
            max: Some(v[n - 1]),
        }
    }
}

/// Wall-clock seconds of each stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct StageTimes {
    /// Input checks, vertex selection and gathering of vertex rows.
    pub vertices: f64,
    /// Exact k-nearest-neighbour search (screening GEMM, exact re-check, rescans).
    pub knn: f64,
    /// `Tol_raw` and `Tol`.
    pub tolerance: f64,
    /// Augmented edge search (0 for the layered search, which tests the
    /// edges inside the graph search).
    pub edges: f64,
    /// Breadth-first search to the goal (the layered search: with its edge tests).
    pub search: f64,
    /// `Q`, retrieval reweighting and per-frame weights.
    pub retrieval: f64,
    /// Sum of the above.
    pub total: f64,
}

impl StageTimes {
    /// `(stage name, seconds)` of each stage, in pipeline order (names as the
    /// [`crate::Progress::stage_done`] hook reports them).
    pub fn stages(&self) -> [(&'static str, f64); 6] {
        [
            ("vertices", self.vertices),
            ("knn", self.knn),
            ("tolerance", self.tolerance),
            ("edges", self.edges),
            ("search", self.search),
            ("retrieval", self.retrieval),
        ]
    }
}

/// Everything a run reports; serialises to JSON for `--report`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Frames in the dataset.
    pub frames: usize,
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Episodes flagged `success = false`.
    pub failed_episodes: usize,
    /// Feature dimension `D`.
    pub feature_dim: usize,
    /// Graph vertices (the goal vertex excluded).
    pub vertices: usize,
    /// Directed dataset edges, the edges into the goal included.
    pub dataset_edges: usize,
    /// Augmented edges, counted once per unordered pair (each is used both ways).
    pub augmented_edges: usize,
    /// Augmented edges joining two different episodes.
    pub augmented_edges_cross_episode: usize,
    /// Whether the `max_aug_degree` cap was on.
    pub augmented_degree_cap: Option<usize>,
    /// The alpha the edges were built with (the chosen one under `auto`).
    #[serde(default)]
    pub alpha: f64,
    /// What the automatic alpha chose, and the curve it chose from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha_choice: Option<crate::AlphaChoice>,
    /// The beta2 the retrieval used (the chosen one under `auto`; absent
    /// from reports written before 0.3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta2: Option<f64>,
    /// What the automatic beta2 chose, and the curve it chose from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta2_choice: Option<crate::Beta2Choice>,
    /// Vertices with a path to the goal.
    pub reachable_vertices: usize,
    /// Vertices whose retrieval set had `Q = -inf` everywhere (weight lost).
    pub dropped_units: usize,
    /// `Tol(v)` over vertices (all values are `<= 0`).
    pub tolerance: Summary,
    /// `d(v)` over the vertices that reach the goal.
    pub distance_to_goal: Summary,
    /// Per-frame weights as written (after any normalisation).
    pub frame_weight: Summary,
    /// Fraction of frames with weight below [`crate::rank::REJECTED_BELOW`] ("rejected").
    pub rejected_fraction: f64,
    /// Output normalisation applied to the frame weights.
    pub normalize: String,
    /// The neighbour search that ran: `exact`, or `approx` (an HNSW index
    /// with exact re-checks; `auto` resolves to one of them).
    #[serde(default)]
    pub knn: crate::KnnMethod,
    /// Vertices whose neighbour list needed the exact exhaustive rescan
    /// (approx: vertices the index returned too few candidates for, read
    /// exactly).
    pub knn_rescanned: usize,
    /// How pass 1 of the exact search screened the pairs (`whole` for an
    /// update and for `approx`).
    #[serde(default)]
    pub knn_screen: crate::knn::PairScreen,
    /// How the edges reached the graph search: `listed` (found and kept)
    /// or `layered` (tested as the search reached them, only counted).
    #[serde(default = "crate::EdgeSearch::before_layered")]
    pub edge_search: crate::EdgeSearch,
    /// Vertices whose edge ball overflowed the candidate list (exact: rescanned
    /// exactly; approx: found by a wider index query or an exact scan).
    pub edge_rescanned: usize,
    /// Share of the pairs among those vertices that the exact rescan
    /// computed: below 1 where groups of them were proven far apart by the
    /// triangle inequality (`None`: no local rescan, as with `approx`).
    #[serde(default)]
    pub edge_rescan_share: Option<f64>,
    /// Vertices whose pairs among themselves were not screened again because
    /// a saved search held them (an update, [`crate::SavedSearch`]; 0 fresh).
    #[serde(default)]
    pub reused_vertices: usize,
    /// Worker threads used.
    pub threads: usize,
    /// Time of each stage.
    pub seconds: StageTimes,
    /// The memory budget and the peak resident memory after each stage
    /// (absent from reports written before 0.3).
    #[serde(default)]
    pub memory: crate::MemoryUse,
    /// The still frames that weigh 0, when the run asked for them
    /// ([`crate::GsrParams::still`]; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub still: Option<crate::StillSummary>,
}

impl Report {
    /// A short human-readable summary, a few lines.
    pub fn summary_text(&self) -> String {
        let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
        let s = &self.seconds;
        format!(
            "frames {} in {} episodes ({} failed), D = {}\n\
             graph: {} vertices, {} dataset edges, {} augmented edges ({} across episodes) at alpha {}{}{}\n\
             reach goal: {} of {} vertices; dropped units: {}{}{}\n\
             {} neighbour search{}: {} neighbour lists rescanned, {} edge balls beyond the candidate lists{}\n\
             Tol  min/median/max: {} / {} / {}\n\
             d    min/median/max: {} / {} / {}\n\
             weight min/median/max: {} / {} / {} ({}); rejected (< 0.1): {:.1}% of frames\n\
             time: total {:.3}s = {} ({} threads){}",
            self.frames,
            self.episodes,
            self.failed_episodes,
            self.feature_dim,
            self.vertices,
            self.dataset_edges,
            self.augmented_edges,
            self.augmented_edges_cross_episode,
            self.alpha,
            self.alpha_choice
                .as_ref()
                .map_or(String::new(), |c| format!(" ({})", c.describe())),
            self.augmented_degree_cap
                .map_or(String::new(), |c| format!(", degree cap {c}")),
            self.reachable_vertices,
            self.vertices,
            self.dropped_units,
            self.beta2_choice
                .as_ref()
                .map_or(String::new(), |c| format!("; {}", c.describe())),
            self.still
                .as_ref()
                .map_or(String::new(), |s| format!("; {}", s.describe())),
            self.knn,
            if self.reused_vertices > 0 {
                format!(
                    " (updated: pairs of {} saved vertices reused)",
                    self.reused_vertices
                )
            } else if self.knn_screen != crate::knn::PairScreen::Whole {
                format!(" ({})", self.knn_screen)
            } else {
                String::new()
            },
            self.knn_rescanned,
            self.edge_rescanned,
            self.edge_rescan_share
                .filter(|&s| s < 1.0)
                .map_or(String::new(), |s| format!(
                    " ({:.1}% of their pairs scanned)",
                    100.0 * s
                )),
            f(self.tolerance.min),
            f(self.tolerance.median),
            f(self.tolerance.max),
            f(self.distance_to_goal.min),
            f(self.distance_to_goal.median),
            f(self.distance_to_goal.max),
            f(self.frame_weight.min),
            f(self.frame_weight.median),
            f(self.frame_weight.max),
            self.normalize,
            100.0 * self.rejected_fraction,
            s.total,
            s.stages()
                .iter()
                .map(|(name, secs)| format!("{name} {secs:.3}"))
                .collect::<Vec<_>>()
                .join(" + "),
            self.threads,
            self.memory
                .describe()
                .map_or(String::new(), |m| format!("\nmemory: {m}")),
        )
    }

    /// What the run's numbers say is wrong with the input, one sentence each
    /// (empty for a sound run): the command line logs them as warnings and
    /// the Python module raises them as `UserWarning`s.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.vertices > 0 && self.failed_episodes == self.episodes {
            out.push(
                "every episode is marked failed, so no vertex reaches the goal and every \
                 frame's weight is 0; GSR needs successful demos (check the dataset's \
                 success flags)"
                    .to_string(),
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_even_and_odd_counts() {
        let s = Summary::of([3.0, 1.0, 2.0]);
        assert_eq!((s.min, s.median, s.max), (Some(1.0), Some(2.0), Some(3.0)));
        assert_eq!(Summary::of([4.0, 1.0]).median, Some(2.5));
        assert_eq!(Summary::of([]), Summary::default());
    }
}
