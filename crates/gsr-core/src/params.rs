//! The parameters of a GSR run. The defaults are gsr's (alpha 0.5, failed
//! episodes excluded, hindsight 0.5 with beta2 chosen for a 40% effective
//! share, still frames at 0.25, beta1 the paper's), chosen by the
//! many-dataset benchmark
//! (docs/studies.md); [`GsrParams::paper`] gives the paper's.

use serde::{Deserialize, Serialize};

use crate::alpha::Alpha;
use crate::beta2::{AUTO_SHARE_TARGET, Beta2};
use crate::error::GsrError;

/// The default alpha (docs/definition.md §4): 0.5, which the benchmark's
/// held-out half preferred to the paper's 1 (docs/studies.md).
pub const DEFAULT_ALPHA: f64 = 0.5;

/// The paper's alpha (its Can setting, Table III).
pub const PAPER_ALPHA: f64 = 1.0;

/// The paper's beta2 (docs/definition.md §7): 1. gsr's default is `auto`
/// ([`Beta2::Auto`]).
pub const PAPER_BETA2: f64 = 1.0;

/// The default hindsight of the values (docs/definition.md §6): 0.5, which
/// won the benchmark's held-out half (docs/studies.md); the paper's is 0.
pub const DEFAULT_HINDSIGHT: f64 = 0.5;

/// The default threshold of the still frames ([`GsrParams::still`]): 0.25,
/// fixed before any run and not tuned, which passed the benchmark's tuning
/// and held-out halves and its robosuite recordings under a rule written
/// before the runs (docs/studies.md); the paper has no still frames.
pub const DEFAULT_STILL: f64 = 0.25;

/// Floor on `|Tol(v)|` in the similarity normaliser (docs/definition.md §3).
pub const TOL_EPS: f64 = 1e-8;

/// How the neighbour search finds each vertex's neighbours and edge partners.
///
/// docs/definition.md defines the weights by exact neighbours; [`KnnMethod::Exact`]
/// (the default) computes exactly those. [`KnnMethod::Approx`] takes the
/// candidates from an approximate index ([`crate::ann`]) and re-checks every
/// decision they lead to with exact f64 distances: it may miss a neighbour
/// or an edge (and a missed neighbour shifts a tolerance), but every edge it
/// keeps holds for its own tolerances; reports say which ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KnnMethod {
    /// Exact neighbours and edges (blocked GEMM with exact re-checks).
    #[default]
    Exact,
    /// Candidates from an HNSW index, decisions re-checked exactly.
    Approx,
    /// Exact, unless the measured cost model ([`crate::ann::auto_method`])
    /// predicts the exact search to be long and several times slower and
    /// the approximate run's edge list, estimated from sampled balls, fits
    /// in memory (dense data runs exact).
    Auto,
}

impl KnnMethod {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            KnnMethod::Exact => "exact",
            KnnMethod::Approx => "approx",
            KnnMethod::Auto => "auto",
        }
    }

    /// The search a run that saves or updates a [`crate::SavedSearch`]
    /// runs: the exact one (`Auto` gives `Exact`; `Approx` is refused, as
    /// its candidate lists cannot be continued exactly).
    pub fn for_saved_search(self) -> Result<Self, crate::GsrError> {
        match self {
            KnnMethod::Approx => Err(crate::GsrError::SavedSearch(
                "saving or updating a search needs the exact neighbour search, not knn approx"
                    .into(),
            )),
            KnnMethod::Exact | KnnMethod::Auto => Ok(KnnMethod::Exact),
        }
    }
}

impl std::fmt::Display for KnnMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for KnnMethod {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "exact" => Ok(KnnMethod::Exact),
            "approx" => Ok(KnnMethod::Approx),
            "auto" => Ok(KnnMethod::Auto),
            other => Err(format!(
                "unknown neighbour search '{other}' (exact, approx or auto)"
            )),
        }
    }
}

/// How the augmented edges reach the graph search (docs/definition.md §4-5).
/// Both give the same distances, values and weights, bit for bit; they
/// differ in what they hold and what a run can show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EdgeSearch {
    /// `layered` where it applies (the exact neighbour search, a fixed
    /// alpha, no degree cap, no cluster rescan), `listed` otherwise.
    #[default]
    Auto,
    /// Every edge is found and kept (`GsrOutput::edges`): what the report
    /// page's edge figures, run comparisons, the degree cap and the
    /// automatic alpha need. Holds 8 bytes per edge, twice while the graph
    /// is built.
    Listed,
    /// Edges are tested as the breadth-first search reaches them and only
    /// counted ([`crate::layered`]): memory stays `O(V (K + M))` however
    /// dense the graph. Exact neighbour search, fixed alpha, no degree cap.
    Layered,
}

impl EdgeSearch {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            EdgeSearch::Auto => "auto",
            EdgeSearch::Listed => "listed",
            EdgeSearch::Layered => "layered",
        }
    }

    fn is_auto(&self) -> bool {
        *self == EdgeSearch::Auto
    }

    /// What a report written before the layered search ran: the listed one.
    pub(crate) fn before_layered() -> Self {
        EdgeSearch::Listed
    }
}

impl std::str::FromStr for EdgeSearch {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(EdgeSearch::Auto),
            "listed" => Ok(EdgeSearch::Listed),
            "layered" => Ok(EdgeSearch::Layered),
            other => Err(format!(
                "unknown edge search '{other}' (auto, listed or layered)"
            )),
        }
    }
}

impl std::fmt::Display for EdgeSearch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the transitions of a failed episode (`success = false`) are worth
/// (docs/definition.md, "Failed episodes").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FailedEpisodes {
    /// Valued by the graph like any other (§6): only the last vertex, which
    /// leads nowhere, has no value. Where the failed attempt passes through
    /// states of successful demos, augmented edges give its vertices short
    /// paths to the goal, so its frames keep most of their weight. The
    /// definition's treatment (and the one of parameters written before 0.2).
    Reach,
    /// No transition of a failed episode has a value: its vertices receive
    /// no weight and hand their unit to the successful neighbours in their
    /// retrieval sets (or drop it when there are none). The graph and the
    /// search are those of `reach`; only §6 changes. The default.
    #[default]
    Exclude,
}

impl FailedEpisodes {
    /// The name used on the command line and in job files.
    pub fn name(self) -> &'static str {
        match self {
            FailedEpisodes::Reach => "reach",
            FailedEpisodes::Exclude => "exclude",
        }
    }

    /// What parameters written before 0.2, which do not name it, meant.
    fn before_0_2() -> Self {
        Self::Reach
    }
}

impl std::fmt::Display for FailedEpisodes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for FailedEpisodes {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "reach" => Ok(FailedEpisodes::Reach),
            "exclude" => Ok(FailedEpisodes::Exclude),
            other => Err(format!(
                "unknown treatment of failed episodes '{other}' (reach or exclude)"
            )),
        }
    }
}

/// Every parameter of the GSR weighting (docs/definition.md; paper §IV, Algorithm 1).
///
/// The defaults are gsr's: the paper's Can settings (Table III) but for
/// alpha 0.5, failed episodes excluded, `beta2 = auto`, hindsight 0.5 and
/// still frames at 0.25, chosen on the many-dataset benchmark
/// (docs/studies.md); [`GsrParams::paper`] gives the paper's own.
/// They are written once, here: the CLI, the weights sidecar and the report
/// all take them from [`GsrParams::default`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GsrParams {
    /// Vertex stride `n`: frames `0, n, 2n, ...` of each episode (and its final
    /// frame) become graph vertices (§1). Default 5.
    pub stride: usize,
    /// `M`: how many nearest vertices (the vertex itself included) average
    /// their raw tolerances into `Tol(v)` (§3). Default 10.
    pub tol_neighbors: usize,
    /// `K`: how many nearest other vertices take part in each vertex's
    /// retrieval reweighting (§7). Default 16.
    pub neighbors: usize,
    /// `alpha`: augmented edges join `u, v` iff
    /// `dist(u, v) < alpha * min(|Tol(u)|, |Tol(v)|)` (§4, paper Eq. 4); or
    /// [`Alpha::Auto`], chosen from the graph ([`crate::alpha`]). Default 0.5
    /// ([`DEFAULT_ALPHA`]; the paper's is 1).
    pub alpha: Alpha,
    /// `beta1`: temperature of the similarity term `S(u, v)` (§7, paper Eq. 5).
    /// Large values keep each vertex's weight on itself (the BC limit). Default 2.0.
    pub beta1: f64,
    /// `beta2`: temperature of the value term `Q(u)` (§7, paper Eq. 5); or
    /// [`Beta2::Auto`], the value whose weights have a target effective
    /// share ([`crate::beta2`]). Default `auto` (the paper's is 1).
    pub beta2: Beta2,
    /// The effective share `beta2 = auto` aims at, above 0 and at most 1;
    /// `None` (the default) is [`AUTO_SHARE_TARGET`], 40%. A lower share
    /// concentrates the weights on fewer frames: at the default hindsight a
    /// 30% share gained more than 40% on the built-in benchmark's three
    /// halves, and on robosuite it cost successes on Square and speed on Can
    /// (docs/studies.md), so 40% stays the default.
    /// Only with `beta2 = auto`; not written when unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auto_share: Option<f64>,
    /// Optional cap on augmented edges per vertex (§4): each vertex keeps only its
    /// `max_aug_degree` nearest qualifying partners, and an edge stays when either
    /// end keeps it. `None` (the default) keeps the exact all-pairs edge set.
    pub max_aug_degree: Option<usize>,
    /// How neighbours and edge partners are found: exact (the default, the
    /// spec's weights), approximate, or chosen by size ([`KnnMethod`]).
    pub knn: KnnMethod,
    /// What the transitions of failed episodes are worth ([`FailedEpisodes`];
    /// default `exclude`). Written in every file; a file written before 0.2
    /// does not name it and reads as `reach`, what it meant then.
    #[serde(default = "FailedEpisodes::before_0_2")]
    pub failed: FailedEpisodes,
    /// `h`, how much of the waste its own episode's continuation shows is
    /// charged to a transition (docs/definition.md §6, "Hindsight"): `Q(v) =
    /// -1 - d(next) - h * (R(next) - d(next))`, where `R` follows the episode
    /// to its end. 0 is the definition's value, the best continuation the
    /// graph finds; 1 is the episode's own. In `[0, 1]`; default
    /// [`DEFAULT_HINDSIGHT`].
    /// A file written before it existed does not name it and means 0.
    #[serde(default = "no_hindsight")]
    pub hindsight: f64,
    /// Whether the edges are listed or only tested as the search reaches
    /// them ([`EdgeSearch`]; default `auto`). Changes what a run holds and
    /// shows, never its weights; not written when `auto`.
    #[serde(skip_serializing_if = "EdgeSearch::is_auto")]
    pub edges: EdgeSearch,
    /// Still frames weigh 0 (an option beyond the paper; docs/definition.md,
    /// "Still frames"; [`crate::stillness`]): a frame whose step to the next
    /// frame of its episode, in the features, is below `still` times the
    /// median step of the frames of its vertex's retrieval neighbours (§7).
    /// Applied to the frame weights after the retrieval (and
    /// after `beta2 = auto` chose on them). Above 0 and at most 1; default
    /// [`DEFAULT_STILL`]; `None` weighs every frame as the graph does (the
    /// paper's weights). Written as the number, or `"off"` for `None` (also
    /// read from a JSON `null`); a record that does not name it (one written
    /// before it existed) means `None`.
    #[serde(default = "no_still", with = "still_field")]
    pub still: Option<f64>,
}

impl Default for GsrParams {
    fn default() -> Self {
        Self {
            stride: 5,
            tol_neighbors: 10,
            neighbors: 16,
            alpha: Alpha::Value(DEFAULT_ALPHA),
            beta1: 2.0,
            beta2: Beta2::Auto,
            auto_share: None,
            max_aug_degree: None,
            knn: KnnMethod::Exact,
            failed: FailedEpisodes::Exclude,
            hindsight: DEFAULT_HINDSIGHT,
            edges: EdgeSearch::Auto,
            still: Some(DEFAULT_STILL),
        }
    }
}

/// What a file that does not name `hindsight` means: the definition's value.
fn no_hindsight() -> f64 {
    0.0
}

/// What a file that does not name `still` means: no still frames, the
/// definition's weights.
fn no_still() -> Option<f64> {
    None
}

/// `still` as a word (`--still`, a file's `"off"`, Python's `still="off"`):
/// a threshold (checked in range by [`GsrParams::validate`]), or `off` in
/// any case for none. The one reading of the word for every door.
pub fn parse_still(word: &str) -> Result<Option<f64>, String> {
    if word.trim().eq_ignore_ascii_case("off") {
        return Ok(None);
    }
    word.trim()
        .parse::<f64>()
        .map(Some)
        .map_err(|_| format!("{word:?} is neither a number nor \"off\""))
}

/// `still` in a file: the threshold, or `"off"` for none, the words of
/// `--still` (TOML has no null; JSON's `null`, Python's `None`, is read as
/// `"off"` too).
mod still_field {
    use serde::{Deserialize, Deserializer, Serializer};

    /// The number, or `"off"`.
    pub fn serialize<S: Serializer>(still: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match still {
            Some(q) => s.serialize_f64(*q),
            None => s.serialize_str("off"),
        }
    }

    /// A number, `"off"` (any case) or `null`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Still {
            Threshold(f64),
            Word(String),
        }
        match Option::<Still>::deserialize(d)? {
            None => Ok(None),
            Some(Still::Threshold(q)) => Ok(Some(q)),
            Some(Still::Word(w)) => {
                super::parse_still(&w).map_err(|e| serde::de::Error::custom(format!("still = {e}")))
            }
        }
    }
}

impl GsrParams {
    /// The paper's settings (its Can task, Table III), the definition's
    /// exact weights: alpha 1, beta1 2, beta2 1, failed episodes valued by
    /// the graph (`reach`), no hindsight, no still frames; the rest as
    /// [`GsrParams::default`].
    pub fn paper() -> Self {
        Self {
            alpha: Alpha::Value(PAPER_ALPHA),
            beta2: Beta2::Value(PAPER_BETA2),
            failed: FailedEpisodes::Reach,
            hindsight: 0.0,
            still: None,
            ..Self::default()
        }
    }
}

/// The parameters that decide a neighbour search: stride, `K`, `M`, the
/// search method, and whether it keeps every frame's step for the still
/// frames. Two settings share a search only when their keys are equal
/// ([`GsrParams::search_key`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SearchKey {
    /// Vertex stride `n`.
    pub stride: usize,
    /// Retrieval neighbours `K`.
    pub neighbors: usize,
    /// Tolerance neighbours `M`.
    pub tol_neighbors: usize,
    /// Exact, approximate or automatic.
    pub knn: KnnMethod,
    /// Whether the search keeps every frame's step to the next
    /// ([`crate::FrameSteps`]): settings with [`GsrParams::still`] need it,
    /// the others do not pay for it.
    pub frame_steps: bool,
}

impl GsrParams {
    /// What decides the neighbour search of these parameters: settings with
    /// equal keys give the same search, others must not share one.
    pub fn search_key(&self) -> SearchKey {
        SearchKey {
            stride: self.stride,
            neighbors: self.neighbors,
            tol_neighbors: self.tol_neighbors,
            knn: self.knn,
            frame_steps: self.still.is_some(),
        }
    }

    /// These parameters at another alpha and betas (a setting of a grid):
    /// `auto_share` is kept where `beta2` is `auto` and dropped where it is a
    /// number, which does not use it.
    pub fn at(&self, alpha: Alpha, beta1: f64, beta2: Beta2) -> Self {
        Self {
            alpha,
            beta1,
            beta2,
            auto_share: self.auto_share.filter(|_| beta2 == Beta2::Auto),
            ..self.clone()
        }
    }

    /// Refuses these parameters as the base of a grid whose `settings`
    /// ([`GsrParams::at`] of each) none takes `auto_share` (none has beta2
    /// `auto`), so a share target is never silently unused.
    pub fn validate_grid(&self, settings: &[GsrParams]) -> Result<(), GsrError> {
        match self.auto_share {
            Some(share) if settings.iter().all(|p| p.auto_share.is_none()) => {
                Err(GsrError::InvalidParameter {
                    name: "auto_share",
                    value: share.to_string(),
                    reason: "is the target of beta2 auto, and no setting's beta2 is auto",
                })
            }
            _ => Ok(()),
        }
    }

    /// The effective share `beta2 = auto` aims at: `auto_share`, else
    /// [`AUTO_SHARE_TARGET`].
    pub fn share_target(&self) -> f64 {
        self.auto_share.unwrap_or(AUTO_SHARE_TARGET)
    }

    /// Checks every parameter, naming the first one out of range.
    pub fn validate(&self) -> Result<(), GsrError> {
        let bad = |name: &'static str, value: String, reason: &'static str| {
            Err(GsrError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if self.stride == 0 {
            return bad("stride", self.stride.to_string(), "must be at least 1");
        }
        if self.tol_neighbors == 0 {
            return bad(
                "tol_neighbors",
                self.tol_neighbors.to_string(),
                "must be at least 1 (the vertex itself)",
            );
        }
        for (name, value) in [
            ("alpha", self.alpha.value().unwrap_or(0.0)),
            ("beta1", self.beta1),
            ("beta2", self.beta2.value().unwrap_or(0.0)),
        ] {
            if !value.is_finite() || value < 0.0 {
                return bad(name, value.to_string(), "must be a finite number >= 0");
            }
        }
        if !(0.0..=1.0).contains(&self.hindsight) {
            return bad(
                "hindsight",
                self.hindsight.to_string(),
                "must be a number from 0 (the graph's best continuation) to 1 (the episode's own)",
            );
        }
        if let Some(share) = self.auto_share {
            if !(share > 0.0 && share <= 1.0) {
                return bad(
                    "auto_share",
                    share.to_string(),
                    "must be a share of the frames above 0 and at most 1",
                );
            }
            if self.beta2 != Beta2::Auto {
                return bad(
                    "auto_share",
                    share.to_string(),
                    "is the target of beta2 auto; a fixed beta2 does not use it",
                );
            }
        }
        if let Some(still) = self.still
            && !(still > 0.0 && still <= 1.0)
        {
            return bad(
                "still",
                still.to_string(),
                "must be a multiple of the median step above 0 and at most 1",
            );
        }
        if self.max_aug_degree == Some(0) {
            return bad(
                "max_aug_degree",
                "0".to_string(),
                "must be at least 1 when set (leave it unset for no cap)",
            );
        }
        Ok(())
    }

    /// How many nearest vertices (self included) the neighbour search must find
    /// per vertex: enough for both `N_M` (self included) and `N_K` (self excluded).
    pub(crate) fn knn_size(&self) -> usize {
        self.tol_neighbors.max(self.neighbors + 1)
    }
}
