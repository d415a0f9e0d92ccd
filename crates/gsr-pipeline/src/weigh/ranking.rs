//! The demos of a weighting run ranked by their weights (`gsr rank`,
//! [`gsr_core::rank_demos`]), and the best of them recorded as worth
//! keeping: a robomimic filter key, or an episode list for other formats.

use std::path::{Path, PathBuf};

use gsr_core::{GsrOutput, GsrParams, rank_demos};
use gsr_data::open::Opened;
use gsr_data::ranking::{RankedDemo, write_ranking};
use serde::{Deserialize, Serialize};

use super::WeighInput;
use crate::error::{PipelineError, invalid};

/// The demos worth keeping, as `gsr rank --write-mask NAME --keep SHARE`
/// records them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeepSpec {
    /// The name: of the filter key `mask/NAME` written into a robomimic
    /// dataset (through a copy that replaces it last; an existing key is
    /// refused), or of the episode list `NAME.json` beside the ranking for
    /// other formats.
    pub name: String,
    /// The share of the ranked demos kept, best first, in (0, 1]; default
    /// [`KeepSpec::DEFAULT_SHARE`].
    #[serde(default = "default_share")]
    pub share: f64,
}

fn default_share() -> f64 {
    KeepSpec::DEFAULT_SHARE
}

impl KeepSpec {
    /// The share kept when none is given.
    pub const DEFAULT_SHARE: f64 = 0.8;

    /// Refuses a share outside (0, 1] and a name that is no plain file or key
    /// name.
    pub(super) fn validate(&self) -> Result<(), PipelineError> {
        if !(self.share > 0.0 && self.share <= 1.0) {
            return invalid(format!(
                "--keep {} (outputs.keep.share) is not a share in (0, 1]",
                self.share
            ));
        }
        let name = &self.name;
        if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
            return invalid(format!(
                "--write-mask {name:?} (outputs.keep.name) is not a usable name"
            ));
        }
        Ok(())
    }

    /// Where the episode list of a dataset that takes no filter key goes:
    /// `NAME.json` beside the `ranking`.
    pub fn episode_list(&self, ranking: &Path) -> PathBuf {
        ranking.with_file_name(format!("{}.json", self.name))
    }
}

/// The ranking a run wrote, and what it kept.
pub struct Ranking {
    /// Every demo, best first.
    pub demos: Vec<RankedDemo>,
    /// The demos recorded as worth keeping, when asked.
    pub kept: Option<Kept>,
}

/// The demos recorded as worth keeping.
pub struct Kept {
    /// The filter key's or list's name.
    pub name: String,
    /// Demos kept, and of how many.
    pub count: usize,
    /// Demos ranked.
    pub of: usize,
    /// Where they were recorded.
    pub into: KeptInto,
}

/// Where the kept demos were recorded.
pub enum KeptInto {
    /// The filter key `mask/NAME` of this robomimic dataset.
    FilterKey(PathBuf),
    /// This episode list (JSON).
    EpisodeList(PathBuf),
}

impl std::fmt::Display for Kept {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (name, count, of) = (&self.name, self.count, self.of);
        match &self.into {
            KeptInto::FilterKey(dataset) => write!(
                f,
                "filter key mask/{name} ({count} of {of} demos) into {}",
                dataset.display()
            ),
            KeptInto::EpisodeList(path) => write!(
                f,
                "episode list {name} ({count} of {of} demos): {}",
                path.display()
            ),
        }
    }
}

/// Every demo of `input` ranked by `output`'s weights, with its index, name
/// and operator in the dataset.
pub(super) fn ranked_demos(output: &GsrOutput, input: &WeighInput) -> Vec<RankedDemo> {
    let names = input.episode_names();
    let data = input.loaded();
    let operator = |e: usize| {
        data.and_then(|d| {
            d.opened
                .source()
                .and_then(|s| s.episodes()[d.episode_ids[e]].operator.clone())
        })
    };
    rank_demos(output, input.episodes())
        .into_iter()
        .map(|rank| RankedDemo {
            episode_index: data
                .and_then(|d| d.episode_ids.get(rank.episode).copied())
                .unwrap_or(rank.episode),
            name: names[rank.episode].clone(),
            operator: operator(rank.episode),
            rank,
        })
        .collect()
}

/// Whether `input` is a robomimic file (whose kept demos become a filter key).
pub(super) fn takes_filter_key(input: &WeighInput) -> bool {
    matches!(
        input.loaded().map(|d| &d.opened),
        Some(Opened::Robomimic(_))
    )
}

/// Stages the ranking at `path` and, with `keep`, the kept demos: a filter
/// key of the robomimic `dataset` (which then replaces the dataset when the
/// staging commits, after every other output) or an episode list naming the
/// dataset, the share and the `params`.
pub(super) fn stage(
    staging: &mut gsr_atomic::Staging,
    path: &Path,
    keep: Option<&KeepSpec>,
    demos: Vec<RankedDemo>,
    dataset: &Path,
    filter_key: bool,
    params: &GsrParams,
) -> Result<Ranking, PipelineError> {
    write_ranking(&staging.path_for(path), &demos)?;
    let Some(keep) = keep else {
        return Ok(Ranking { demos, kept: None });
    };
    let count = ((keep.share * demos.len() as f64).ceil() as usize).clamp(1, demos.len());
    let best = &demos[..count];
    let into = if filter_key {
        let names = best.iter().map(|d| d.name.clone()).collect();
        gsr_data::robomimic::add_filter_keys(dataset, &[(keep.name.clone(), names)], staging)?;
        KeptInto::FilterKey(dataset.to_path_buf())
    } else {
        let list = keep.episode_list(path);
        let mut episodes: Vec<usize> = best.iter().map(|d| d.episode_index).collect();
        episodes.sort_unstable();
        let json = serde_json::json!({
            "dataset": dataset.display().to_string(),
            "name": keep.name,
            "keep": keep.share,
            "params": params,
            "episodes": episodes,
        });
        super::write_json(&staging.path_for(&list), &json)?;
        KeptInto::EpisodeList(list)
    };
    let kept = Kept {
        name: keep.name.clone(),
        count,
        of: demos.len(),
        into,
    };
    Ok(Ranking {
        demos,
        kept: Some(kept),
    })
}
