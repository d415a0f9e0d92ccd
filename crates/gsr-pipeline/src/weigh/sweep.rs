//! A sweep (`gsr sweep`): the weights of a grid of alpha, beta1 and beta2
//! from one neighbour search, as a table (markdown, JSON, HTML) and the
//! overlaid weight distributions, in a new directory.

use std::fmt::Write as _;
use std::path::Path;

use gsr_core::{Alpha, Beta2, Episodes, GsrParams, Report, effective_share};
use gsr_report::analysis::group_stats;
use gsr_report::figures::weight_cdf;
use gsr_report::html::{Page, markdown_table};
use serde::Serialize;

use super::{WeighJob, episode_groups, write_page_dir};
use crate::embed_cache::EmbedCache;
use crate::error::{PipelineError, invalid};
use crate::observer::Observer;

/// The settings of a sweep: every combination of the listed values, with
/// the job's other parameters (the neighbour search's among them).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// alpha values (`auto` adds the alpha GSR chooses).
    pub alpha: Vec<Alpha>,
    /// beta1 values.
    pub beta1: Vec<f64>,
    /// beta2 values (`auto` adds the beta2 GSR chooses).
    pub beta2: Vec<Beta2>,
}

impl Grid {
    /// Every combination, alpha slowest and beta2 fastest, on `base`'s other
    /// parameters ([`GsrParams::at`]: its `auto_share` goes to the `auto`
    /// beta2 settings).
    pub fn settings(&self, base: &GsrParams) -> Vec<GsrParams> {
        self.alpha
            .iter()
            .flat_map(|&alpha| {
                self.beta1.iter().flat_map(move |&beta1| {
                    self.beta2
                        .iter()
                        .map(move |&beta2| base.at(alpha, beta1, beta2))
                })
            })
            .collect()
    }
}

/// What a sweep wrote.
pub struct Swept {
    /// The table as markdown (`sweep.md`).
    pub markdown: String,
}

/// One setting's outcome.
#[derive(Debug, Serialize)]
struct Row {
    /// The alpha the weights used (under `auto`, the one chosen).
    alpha: f64,
    /// Whether `alpha` was chosen by `--alpha auto`.
    alpha_auto: bool,
    beta1: f64,
    /// The beta2 the weights used (under `auto`, the one chosen).
    beta2: f64,
    /// Whether `beta2` was chosen by `--beta2 auto`.
    beta2_auto: bool,
    augmented_edges: usize,
    cross_episode_share: f64,
    reachable_share: f64,
    weight_min: Option<f64>,
    weight_median: Option<f64>,
    weight_max: Option<f64>,
    rejected_fraction: f64,
    /// Mean frame weight per group (operator or skill filter key), in group order.
    group_means: Vec<(String, f64)>,
    /// The waste AUC against the operators' step labels, when the dataset has them.
    waste_auc: Option<f64>,
    /// The mean frame weight of each step label the dataset holds
    /// (`progress`, `pause`, `failed attempt`, `detour`), in label order.
    label_means: Vec<(String, f64)>,
    /// The effective share of the frames, `(sum w)^2 / (frames * sum w^2)`:
    /// 1 for equal weights, small when a few frames hold the weight.
    effective_share: f64,
    seconds: f64,
}

impl WeighJob {
    /// Runs a sweep of this job's data, features and parameters over
    /// `grid` into the new directory `dir`, on the current rayon pool: one
    /// neighbour search, then each setting's weights. The job writes
    /// nothing else (no `outputs`) and keeps no search (`search.save`,
    /// `update`, `ray`); `search.out_of_core` streams an `.npz`.
    pub fn sweep(
        &self,
        grid: &Grid,
        dir: &Path,
        cache: Option<&EmbedCache>,
        observer: &dyn Observer,
    ) -> Result<Swept, PipelineError> {
        self.validate_reading()?;
        if !self.outputs.paths().is_empty() || self.keeps_search() {
            return invalid(
                "a sweep writes its directory only: no outputs, saved, updated or cluster search",
            );
        }
        if grid.alpha.is_empty() || grid.beta1.is_empty() || grid.beta2.is_empty() {
            return invalid("--alpha, --beta1 and --beta2 need at least one value each");
        }
        let settings = grid.settings(&self.params);
        self.params.validate_grid(&settings)?;
        if dir.exists() {
            return invalid(format!(
                "{}: already exists; choose a new directory",
                dir.display()
            ));
        }
        gsr_atomic::refuse_clashes(&self.input_files(), &[dir])?;
        let settled = self.weigh_each(&settings, cache, observer, |params, out, seconds| {
            SettingRun {
                params: params.clone(),
                weights_f32: out.frame_weights_f32(),
                frame_weights: out.frame_weights,
                report: out.report,
                seconds,
            }
        })?;
        let input = &settled.input;
        let (groups, labels) = match input.loaded() {
            Some(data) => (
                episode_groups(data)?,
                crate::labels::frame_labels(&data.opened, &data.episode_ids)?,
            ),
            None => (None, None),
        };
        let mut rows = Vec::with_capacity(settings.len());
        let mut weights = Vec::with_capacity(settings.len());
        for run in settled.results {
            let mut row = Row::of(&run, input.episodes(), groups.as_deref());
            if let Some(labels) = &labels {
                row.waste_auc = crate::labels::waste_auc(&run.weights_f32, labels);
                row.label_means = crate::labels::label_means(&run.frame_weights, labels)
                    .into_iter()
                    .map(|(label, mean)| (label.name().to_string(), mean))
                    .collect();
            }
            rows.push(row);
            weights.push(run.frame_weights);
        }
        let about = SearchRun {
            description: input.description(),
            seconds: settled.search_seconds,
            params: &settled.search_params,
        };
        let markdown = self.write_sweep(dir, &about, &rows, weights)?;
        Ok(Swept { markdown })
    }

    /// Writes the sweep's directory: the table as markdown, JSON and HTML
    /// and the weight CDF of every setting; the markdown.
    fn write_sweep(
        &self,
        dir: &Path,
        about: &SearchRun<'_>,
        rows: &[Row],
        weights: Vec<Vec<f64>>,
    ) -> Result<String, PipelineError> {
        let at = || self.data.path.display().to_string();
        let search_s = about.seconds;
        let series: Vec<(String, Vec<f64>)> = rows.iter().map(Row::label).zip(weights).collect();
        let cdf = weight_cdf("weight_cdf.png", &series)?;

        let (header, cells) = table(rows);
        let p = &self.params;
        let mut markdown = format!(
            "# gsr sweep: {}\n\n{}\n\nOne neighbour search ({search_s:.2}s: stride {}, K {}, M {}) for {} settings.\n\n",
            at(),
            about.description,
            p.stride,
            p.neighbors,
            p.tol_neighbors,
            rows.len()
        );
        markdown.push_str(&markdown_table(&header, &cells));
        writeln!(markdown, "\n![weight CDF](weight_cdf.png)").expect("a String takes text");
        let mut page = Page::new(&format!("GSR sweep: {}", at()));
        page.paragraph(about.description)
            .paragraph(&format!(
                "One neighbour search ({search_s:.2}s) reused for {} settings.",
                rows.len()
            ))
            .figure(&cdf);
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        page.table(&header_refs, &cells, true);
        let json = serde_json::to_string_pretty(&serde_json::json!({
            "dataset": at(), "search_seconds": search_s, "search": about.params, "runs": rows,
        }))
        .expect("a sweep's rows serialise");
        let html = page.finish();
        write_page_dir(
            dir,
            &[cdf],
            &[
                ("sweep.md", markdown.as_bytes()),
                ("sweep.json", json.as_bytes()),
                ("sweep.html", html.as_bytes()),
            ],
        )?;
        Ok(markdown)
    }
}

/// What a sweep keeps of one setting's weights (not the graph).
struct SettingRun {
    /// The setting.
    params: GsrParams,
    /// The frame weights.
    frame_weights: Vec<f64>,
    /// The same as float32, which the waste AUC ranks (as a protocol does).
    weights_f32: Vec<f32>,
    /// The run's report.
    report: Report,
    /// Seconds the weights took.
    seconds: f64,
}

/// The one neighbour search of a sweep, as its outputs describe it.
struct SearchRun<'a> {
    /// What the features are.
    description: &'a str,
    /// Seconds it took.
    seconds: f64,
    /// Its parameters.
    params: &'a GsrParams,
}

impl Row {
    /// The row of one setting's weights.
    fn of(run: &SettingRun, episodes: &Episodes, groups: Option<&[String]>) -> Self {
        let (params, r, frame_weights) = (&run.params, &run.report, &run.frame_weights);
        Row {
            alpha: r.alpha,
            alpha_auto: params.alpha == Alpha::Auto,
            beta1: params.beta1,
            beta2: r.beta2.unwrap_or_default(),
            beta2_auto: params.beta2 == Beta2::Auto,
            augmented_edges: r.augmented_edges,
            cross_episode_share: r.augmented_edges_cross_episode as f64
                / r.augmented_edges.max(1) as f64,
            reachable_share: r.reachable_vertices as f64 / r.vertices as f64,
            weight_min: r.frame_weight.min,
            weight_median: r.frame_weight.median,
            weight_max: r.frame_weight.max,
            rejected_fraction: r.rejected_fraction,
            group_means: groups
                .map(|g| {
                    group_stats(frame_weights, episodes, g)
                        .into_iter()
                        .map(|s| (s.name, s.mean))
                        .collect()
                })
                .unwrap_or_default(),
            waste_auc: None,
            label_means: Vec::new(),
            effective_share: effective_share(frame_weights),
            seconds: run.seconds,
        }
    }

    /// The setting as the figure's legend names it.
    fn label(&self) -> String {
        format!(
            "α {} β1 {} β2 {}",
            chosen_text(self.alpha, self.alpha_auto),
            self.beta1,
            chosen_text(self.beta2, self.beta2_auto)
        )
    }
}

/// A parameter of a row as the table shows it: `1`, or `auto (1.125)`
/// when it was chosen.
fn chosen_text(value: f64, auto: bool) -> String {
    if auto {
        format!("auto ({value})")
    } else {
        value.to_string()
    }
}

/// The table's header and cells.
fn table(rows: &[Row]) -> (Vec<String>, Vec<Vec<String>>) {
    let group_names: Vec<String> = rows[0].group_means.iter().map(|g| g.0.clone()).collect();
    let mut header: Vec<String> = [
        "alpha",
        "beta1",
        "beta2",
        "aug. edges",
        "cross-episode",
        "reach goal",
        "weight min / median / max",
        "frames < 0.1",
        "effective share",
    ]
    .map(String::from)
    .to_vec();
    header.extend(group_names.iter().map(|g| format!("mean {g}")));
    let labelled = rows.iter().any(|r| r.waste_auc.is_some());
    if labelled {
        header.push("waste AUC".into());
    }
    header.extend(rows[0].label_means.iter().map(|l| format!("mean {}", l.0)));
    header.push("seconds".into());
    let f = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v:.3}"));
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let mut c = vec![
                chosen_text(r.alpha, r.alpha_auto),
                r.beta1.to_string(),
                chosen_text(r.beta2, r.beta2_auto),
                r.augmented_edges.to_string(),
                format!("{:.1}%", 100.0 * r.cross_episode_share),
                format!("{:.1}%", 100.0 * r.reachable_share),
                format!(
                    "{} / {} / {}",
                    f(r.weight_min),
                    f(r.weight_median),
                    f(r.weight_max)
                ),
                format!("{:.1}%", 100.0 * r.rejected_fraction),
                format!("{:.1}%", 100.0 * r.effective_share),
            ];
            c.extend(r.group_means.iter().map(|g| format!("{:.3}", g.1)));
            if labelled {
                c.push(f(r.waste_auc));
            }
            c.extend(r.label_means.iter().map(|l| format!("{:.3}", l.1)));
            c.push(format!("{:.3}", r.seconds));
            c
        })
        .collect();
    (header, cells)
}
