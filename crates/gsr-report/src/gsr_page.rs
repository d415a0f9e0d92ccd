//! The report of one GSR run: weight strips, the weight distribution, mean
//! weight per group, the graph views for choosing alpha, the most suspicious
//! augmented edges, and the run's numbers and parameters.

use gsr_core::{Episodes, Features, GsrOutput, GsrParams};

use crate::analysis::{GraphStats, GroupStat, graph_stats, group_stats};
use crate::canvas::{Figure, ReportError};
use crate::figures::{
    Bar, Strip, StripGroup, count_histogram, group_means, overlaid_histograms, weight_cdf,
    weight_strips,
};
use crate::html::Page;
use crate::pictures::{
    EdgePictures, EpisodeKeyframes, FrameImages, edge_pictures, keyframe_pictures, keyframes,
};

/// Suspicious edges listed on the page.
const SUSPICIOUS_SHOWN: usize = 20;
/// Suspicious edges shown in pictures (the first of the listed ones).
const EDGES_PICTURED: usize = 8;
/// Episodes with keyframes: per group the highest and the lowest mean weight.
const KEYFRAME_EPISODES: usize = 6;
/// Keyframes per episode.
const KEYFRAMES: usize = 6;

/// What the page is about.
pub struct GsrPageInput<'a> {
    /// Page title (e.g. the dataset's path).
    pub title: String,
    /// One paragraph on the data (format, episodes, feature keys).
    pub description: String,
    /// The parameters of the run.
    pub params: &'a GsrParams,
    /// The run.
    pub output: &'a GsrOutput,
    /// The features it was computed from.
    pub features: Features<'a>,
    /// Its episodes.
    pub episodes: &'a Episodes,
    /// A name per episode (e.g. `demo_7`).
    pub episode_names: &'a [String],
    /// A group per episode (operator or filter key), if the dataset has them.
    pub groups: Option<&'a [String]>,
    /// A camera of the dataset, to show the frames of suspicious edges and
    /// keyframes along the weight strips.
    pub frames: Option<&'a dyn FrameImages>,
}

/// The page and its figures.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// The figures, also embedded in `html`.
    pub figures: Vec<Figure>,
    /// The self-contained page.
    pub html: String,
    /// Mean weights per group (empty without groups).
    pub groups: Vec<GroupStat>,
}

fn fmt(x: f64) -> String {
    format!("{x:.3}")
}

/// The strips of every episode, grouped and sorted by mean weight (highest first).
fn strips(input: &GsrPageInput<'_>) -> Vec<StripGroup> {
    let w = &input.output.frame_weights;
    let eps = input.episodes;
    let all = vec![String::from("all episodes"); eps.len()];
    let groups = input.groups.unwrap_or(&all);
    let mut out: Vec<StripGroup> = Vec::new();
    for e in 0..eps.len() {
        let strip = Strip {
            label: input.episode_names[e].clone(),
            weights: w[eps.frame_range(e)].to_vec(),
        };
        match out.iter_mut().find(|g| g.name == groups[e]) {
            Some(g) => g.strips.push(strip),
            None => out.push(StripGroup {
                name: groups[e].clone(),
                strips: vec![strip],
            }),
        }
    }
    let mean = |s: &Strip| s.weights.iter().sum::<f64>() / s.weights.len().max(1) as f64;
    for g in &mut out {
        g.strips.sort_by(|a, b| mean(b).total_cmp(&mean(a)));
    }
    out
}

/// Renders the report of one run.
pub fn gsr_page(input: &GsrPageInput<'_>) -> Result<Rendered, ReportError> {
    let out = input.output;
    let eps = input.episodes;
    if input.episode_names.len() != eps.len() || input.groups.is_some_and(|g| g.len() != eps.len())
    {
        return Err(ReportError::Input(
            "one episode name (and group) per episode is needed".into(),
        ));
    }
    let graph = graph_stats(out, input.features, eps, SUSPICIOUS_SHOWN)?;
    let groups = input
        .groups
        .map(|g| group_stats(&out.frame_weights, eps, g))
        .unwrap_or_default();
    let mut figures = draw_figures(input, &graph, &groups)?;
    let pictures_failed = match input.frames {
        Some(frames) => match picture_figures(input, frames, &graph) {
            Ok(pictures) => {
                figures.extend(pictures);
                None
            }
            Err(reason) => Some(format!(
                "The frames of camera {} are not shown: {reason}",
                frames.camera()
            )),
        },
        None => None,
    };
    let by_name = |name: &str| figures.iter().find(|f| f.name == name);
    let mut page = Page::new(&format!("GSR report: {}", input.title));
    page.paragraph(&input.description);
    if let Some(note) = &pictures_failed {
        page.paragraph(note);
    }
    weights_section(&mut page, &by_name, &groups);
    graph_section(&mut page, input, &graph, &by_name);
    episodes_section(&mut page, input);
    run_section(&mut page, input);
    Ok(Rendered {
        html: page.finish(),
        figures,
        groups,
    })
}

/// Every figure of the page.
fn draw_figures(
    input: &GsrPageInput<'_>,
    graph: &GraphStats,
    groups: &[GroupStat],
) -> Result<Vec<Figure>, ReportError> {
    let out = input.output;
    let mut figures = vec![
        weight_strips("weight_strips.png", &strips(input))?,
        weight_cdf(
            "weight_cdf.png",
            &[(
                format!(
                    "beta1 {} beta2 {}",
                    input.params.beta1,
                    out.report
                        .beta2
                        .map_or(input.params.beta2.to_string(), |b| b.to_string())
                ),
                out.frame_weights.clone(),
            )],
        )?,
    ];
    if !groups.is_empty() {
        let bars: Vec<Bar> = groups
            .iter()
            .map(|g| Bar {
                label: g.name.clone(),
                value: g.mean,
                error: g.std,
            })
            .collect();
        figures.push(group_means("group_means.png", &bars)?);
    }
    let graph_figures = [
        (!graph.edge_lengths.is_empty() || !graph.step_lengths.is_empty()).then(|| {
            overlaid_histograms(
                "edge_lengths.png",
                "Lengths of augmented edges and of the demos' own steps",
                "feature distance",
                &[
                    ("augmented edges".into(), graph.edge_lengths.clone()),
                    ("temporal one-step".into(), graph.step_lengths.clone()),
                ],
            )
        }),
        Some(count_histogram(
            "degrees.png",
            "Augmented edges per vertex",
            "degree",
            &graph.degrees,
        )),
        (!graph.distances_to_goal.is_empty()).then(|| {
            count_histogram(
                "distance_to_goal.png",
                "Graph distance to the goal d(v) (reachable vertices)",
                "d(v) in vertex steps",
                &graph.distances_to_goal,
            )
        }),
    ];
    for f in graph_figures.into_iter().flatten() {
        figures.push(f?);
    }
    Ok(figures)
}

/// The episodes whose keyframes are shown: in each group (or among all
/// episodes) the highest and the lowest mean weight, up to
/// [`KEYFRAME_EPISODES`].
fn keyframe_episodes(input: &GsrPageInput<'_>) -> Vec<usize> {
    let eps = input.episodes;
    let w = &input.output.frame_weights;
    let mean = |e: usize| {
        let r = eps.frame_range(e);
        w[r.clone()].iter().sum::<f64>() / r.len().max(1) as f64
    };
    let mut order: Vec<usize> = (0..eps.len()).collect();
    order.sort_by(|&a, &b| mean(b).total_cmp(&mean(a)).then(a.cmp(&b)));
    let group = |e: usize| input.groups.map_or("", |g| g[e].as_str());
    let mut names: Vec<&str> = Vec::new();
    for &e in &order {
        if !names.contains(&group(e)) {
            names.push(group(e));
        }
    }
    // The extremes of each group; without groups, a few of each end.
    let per_group = if input.groups.is_some() {
        1
    } else {
        KEYFRAME_EPISODES / 2
    };
    let mut chosen = Vec::new();
    for name in names {
        let mine: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&e| group(e) == name)
            .collect();
        for &e in mine
            .iter()
            .take(per_group)
            .chain(mine.iter().rev().take(per_group))
        {
            if !chosen.contains(&e) && chosen.len() < KEYFRAME_EPISODES {
                chosen.push(e);
            }
        }
    }
    chosen
}

/// The pictures of camera `frames`: both ends of the first suspicious
/// edges, and keyframes along the strips of [`keyframe_episodes`].
fn picture_figures(
    input: &GsrPageInput<'_>,
    frames: &dyn FrameImages,
    graph: &GraphStats,
) -> Result<Vec<Figure>, String> {
    let one = |(e, f): (usize, usize)| {
        frames
            .read(e, &[f])?
            .pop()
            .ok_or_else(|| format!("no frame {f} of {}", input.episode_names[e]))
    };
    let name = |(e, f): (usize, usize)| format!("{} frame {f}", input.episode_names[e]);
    let mut figures = Vec::new();
    let edges = graph
        .suspicious
        .iter()
        .take(EDGES_PICTURED)
        .map(|s| {
            Ok(EdgePictures {
                ends: [one(s.from)?, one(s.to)?],
                labels: [name(s.from), name(s.to)],
                note: format!(
                    "dist / max |Tol_raw| {}, dist / min |Tol| {}, shortcut {} steps",
                    fmt(s.step_ratio),
                    fmt(s.tolerance_ratio),
                    s.shortcut.map_or("-".into(), |d| d.to_string())
                ),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    if !edges.is_empty() {
        figures.push(
            edge_pictures("edge_frames.png", frames.camera(), &edges).map_err(|e| e.to_string())?,
        );
    }
    let w = &input.output.frame_weights;
    let episodes = keyframe_episodes(input)
        .into_iter()
        .map(|e| {
            let weights = w[input.episodes.frame_range(e)].to_vec();
            let at = keyframes(&weights, KEYFRAMES);
            let pictures = frames.read(e, &at)?;
            if pictures.len() != at.len() {
                return Err(format!("{} frames read for {}", pictures.len(), at.len()));
            }
            let mean = weights.iter().sum::<f64>() / weights.len().max(1) as f64;
            Ok(EpisodeKeyframes {
                label: format!(
                    "{}{} (mean weight {})",
                    input.episode_names[e],
                    input
                        .groups
                        .map_or(String::new(), |g| format!(", {}", g[e])),
                    fmt(mean)
                ),
                weights,
                frames: at.into_iter().zip(pictures).collect(),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    if !episodes.is_empty() {
        let max = crate::figures::strip_scale_max(&strips(input));
        figures.push(
            keyframe_pictures("keyframes.png", frames.camera(), &episodes, max)
                .map_err(|e| e.to_string())?,
        );
    }
    Ok(figures)
}

/// The weight strips, distribution and per-group means.
fn weights_section<'f>(
    page: &mut Page,
    by_name: &impl Fn(&str) -> Option<&'f Figure>,
    groups: &[GroupStat],
) {
    page.heading("Weights");
    for name in [
        "weight_strips.png",
        "keyframes.png",
        "weight_cdf.png",
        "group_means.png",
    ] {
        if let Some(f) = by_name(name) {
            page.figure(f);
        }
    }
    if !groups.is_empty() {
        let rows: Vec<Vec<String>> = groups
            .iter()
            .map(|g| {
                vec![
                    g.name.clone(),
                    g.episodes.to_string(),
                    g.frames.to_string(),
                    fmt(g.mean),
                    fmt(g.std),
                    format!("{:.1}%", 100.0 * g.rejected),
                ]
            })
            .collect();
        page.table(
            &[
                "group",
                "episodes",
                "frames",
                "mean weight",
                "std",
                "frames < 0.1",
            ],
            &rows,
            false,
        );
    }
}

/// The graph views for choosing alpha and the most suspicious edges.
fn graph_section<'f>(
    page: &mut Page,
    input: &GsrPageInput<'_>,
    graph: &GraphStats,
    by_name: &impl Fn(&str) -> Option<&'f Figure>,
) {
    let r = &input.output.report;
    page.heading("Graph (choosing alpha)");
    page.paragraph(&format!(
        "{} vertices, {} augmented edges ({:.1}% join different episodes), {} of {} vertices reach the goal. An augmented edge joins u and v when dist(u, v) < alpha · min(|Tol(u)|, |Tol(v)|) (alpha = {}); edges much longer than the demos' own steps, or many with a ratio near alpha, suggest a smaller alpha.",
        r.vertices,
        r.augmented_edges,
        100.0 * graph.cross_episode_share,
        r.reachable_vertices,
        r.vertices,
        r.alpha
    ));
    if let Some(choice) = &r.alpha_choice {
        page.paragraph(&format!(
            "alpha was chosen automatically (--alpha auto): the largest alpha tried before more than {:.0}% of the augmented edges over-reach, i.e. are longer than the one-step motion of both their ends (dist / max |Tol_raw| > 1, the ranking of the table below){}. The alphas tried:",
            100.0 * choice.limit,
            if choice.within_limit {
                ""
            } else {
                "; even the smallest alpha tried exceeded the limit, so it was used"
            }
        ));
        let rows: Vec<Vec<String>> = choice
            .curve
            .iter()
            .map(|p| {
                vec![
                    format!(
                        "{}{}",
                        p.alpha,
                        if p.alpha == r.alpha { " (chosen)" } else { "" }
                    ),
                    p.edges.to_string(),
                    p.over_reaching.to_string(),
                    format!("{:.1}%", 100.0 * p.over_reach_share),
                ]
            })
            .collect();
        page.table(
            &["alpha", "augmented edges", "over-reaching", "share"],
            &rows,
            false,
        );
    }
    if let Some(choice) = &r.beta2_choice {
        page.paragraph(&format!(
            "{}. beta2 was chosen automatically (--beta2 auto): the value whose frame weights have an effective share, (Σw)² / (frames · Σw²), of {:.0}%, found by bisection on the retrieval step ({} weighings).",
            choice.describe(),
            100.0 * choice.target,
            choice.curve.len()
        ));
    }
    for name in ["edge_lengths.png", "degrees.png", "distance_to_goal.png"] {
        if let Some(f) = by_name(name) {
            page.figure(f);
        }
    }
    if !graph.suspicious.is_empty() {
        page.paragraph(&format!(
            "The {} augmented edges longest compared with their ends' own steps (dist / max |Tol_raw|, infinite for two stationary frames; such an edge exists only because the neighbourhood's tolerance is larger), with their ratio to the threshold (an edge exists while dist / min |Tol| < alpha) and how many steps each shortens the path to the goal:",
            graph.suspicious.len()
        ));
        let name = |(e, f): (usize, usize)| format!("{} frame {f}", input.episode_names[e]);
        let rows: Vec<Vec<String>> = graph
            .suspicious
            .iter()
            .map(|s| {
                vec![
                    name(s.from),
                    name(s.to),
                    format!("{:.4}", s.distance),
                    fmt(s.step_ratio),
                    fmt(s.tolerance_ratio),
                    s.shortcut.map_or("-".into(), |d| d.to_string()),
                ]
            })
            .collect();
        page.table(
            &[
                "from",
                "to",
                "distance",
                "dist / max |Tol_raw|",
                "dist / min |Tol|",
                "shortcut (steps)",
            ],
            &rows,
            true,
        );
    }
    if let Some(f) = by_name("edge_frames.png") {
        page.figure(f);
    }
}

/// The sortable table of episodes, ranked by mean weight (`gsr rank`'s
/// ranking): what each demo keeps and where it lost time against the best
/// route to the goal.
fn episodes_section(page: &mut Page, input: &GsrPageInput<'_>) {
    let (out, eps) = (input.output, input.episodes);
    page.heading("Episodes, ranked");
    let rows: Vec<Vec<String>> = gsr_core::rank_demos(out, eps)
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let e = r.episode;
            let w = &out.frame_weights[eps.frame_range(e)];
            let stalls: Vec<String> = r.stalls.iter().map(|(a, b)| format!("{a}-{b}")).collect();
            vec![
                (k + 1).to_string(),
                input.episode_names[e].clone(),
                input.groups.map_or(String::new(), |g| g[e].clone()),
                r.frames.to_string(),
                fmt(r.mean_weight),
                fmt(w.iter().copied().fold(f64::INFINITY, f64::min)),
                fmt(w.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
                format!("{:.1}%", 100.0 * r.rejected_share),
                r.lag_share
                    .map_or("-".into(), |l| format!("{:.0}%", 100.0 * l)),
                format!("{:.0}%", 100.0 * r.stalled_share),
                stalls.join(" "),
                if r.success { "yes" } else { "no" }.to_string(),
            ]
        })
        .collect();
    page.paragraph(
        "Lag: the share of a demo's vertex steps that the best route from its start does without. \
         Stalled: the share of its steps that bring it no closer to the goal along the best route, \
         and the frames where that happened (others overtook it there). Click a column header to sort.",
    );
    page.table(
        &[
            "rank",
            "episode",
            "group",
            "frames",
            "mean weight",
            "min",
            "max",
            "frames < 0.1",
            "lag",
            "stalled",
            "stalled frames",
            "success",
        ],
        &rows,
        true,
    );
}

/// The run's numbers and parameters.
fn run_section(page: &mut Page, input: &GsrPageInput<'_>) {
    let r = &input.output.report;
    page.heading("Run");
    let mut numbers = vec![
        vec!["frames".into(), r.frames.to_string()],
        vec![
            "episodes (failed)".into(),
            format!("{} ({})", r.episodes, r.failed_episodes),
        ],
        vec!["feature dimension".into(), r.feature_dim.to_string()],
        vec!["vertices".into(), r.vertices.to_string()],
        vec!["dataset edges".into(), r.dataset_edges.to_string()],
        vec![
            "augmented edges (cross-episode)".into(),
            format!(
                "{} ({})",
                r.augmented_edges, r.augmented_edges_cross_episode
            ),
        ],
        vec![
            "reachable vertices".into(),
            r.reachable_vertices.to_string(),
        ],
        vec![
            "dropped retrieval units".into(),
            r.dropped_units.to_string(),
        ],
        vec!["Tol min / median / max".into(), r.tolerance.text()],
        vec![
            "frame weight min / median / max".into(),
            r.frame_weight.text(),
        ],
        vec![
            "frames with weight < 0.1".into(),
            format!("{:.1}%", 100.0 * r.rejected_fraction),
        ],
        vec!["threads".into(), r.threads.to_string()],
    ];
    numbers.extend(
        r.seconds
            .stages()
            .iter()
            .map(|(stage, s)| vec![format!("seconds: {stage}"), format!("{s:.3}")]),
    );
    page.table(&["quantity", "value"], &numbers, false);
    let params = serde_json::to_value(input.params).unwrap_or_default();
    let rows: Vec<Vec<String>> = params
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| vec![k.clone(), v.to_string()])
        .collect();
    page.heading("Parameters");
    page.table(&["parameter", "value"], &rows, false);
}
