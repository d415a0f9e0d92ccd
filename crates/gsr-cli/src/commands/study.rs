//! `gsr study`: the paper's policy-side studies on a built-in task. BC and
//! one GSR-weighted policy per setting (beta1 x beta2, alpha) and training
//! subset (filter keys or demo counts) over several seeds, scored on the
//! task; SR and NP against each parameter as in the paper's Figs 7-9, the
//! demo-count table of its Table IV. Every finished run is recorded, so a
//! killed study continues where it stopped.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use gsr_core::rank::{REJECTED_BELOW, rejected_share};
use gsr_core::{GsrParams, Setting};
use gsr_pipeline::builtin::{ImageSpec, generate_dataset, reference_tts};
use gsr_pipeline::protocol::SubsetRun;
use gsr_pipeline::study::{BC, SettingResult, Study, StudyRun, setting_name};
use gsr_pipeline::{Bars, DataSpec, Evaluation, FeatureSpec};
use gsr_report::Figure;
use gsr_report::figures::weight_cdf;
use gsr_report::html::{Page, markdown_table};
use gsr_report::study_figures::{StudySetting, study_figures};
use gsr_sim::{Skill, TaskKind};

use crate::args::StudyArgs;
use crate::output::say;

/// The generated dataset inside the study directory.
const DATASET: &str = "demos.hdf5";

/// A training subset as the flags name it.
enum SubsetArg {
    /// A filter key of the generated dataset.
    Key(String),
    /// The first `worse` worse and `better` better demos and the first
    /// `failed` failed attempts.
    Counts {
        worse: usize,
        better: usize,
        failed: usize,
    },
}

impl SubsetArg {
    fn parse(s: &str) -> Result<Self> {
        if !s.contains('+') {
            return Ok(Self::Key(s.to_string()));
        }
        let counts = s
            .split('+')
            .map(|v| {
                v.trim()
                    .parse::<usize>()
                    .with_context(|| format!("--subsets {s}: {v:?} is not a number of demos"))
            })
            .collect::<Result<Vec<usize>>>()?;
        match counts[..] {
            [worse, better] => Ok(Self::Counts {
                worse,
                better,
                failed: 0,
            }),
            [worse, better, failed] => Ok(Self::Counts {
                worse,
                better,
                failed,
            }),
            _ => bail!("--subsets {s}: expected WORSE+BETTER or WORSE+BETTER+FAILED"),
        }
    }

    fn name(&self) -> String {
        match self {
            Self::Key(k) => k.clone(),
            Self::Counts {
                worse,
                better,
                failed,
            } => gsr_env::count_subset_name(*worse, *better, *failed),
        }
    }

    /// Whether the subset needs failed attempts in the dataset.
    fn needs_failed(&self) -> bool {
        match self {
            Self::Key(k) => k == "failed",
            Self::Counts { failed, .. } => *failed > 0,
        }
    }
}

/// Runs `gsr study`.
pub fn run(args: &StudyArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    let subsets = args
        .subsets
        .iter()
        .map(|s| SubsetArg::parse(s))
        .collect::<Result<Vec<_>>>()?;
    if subsets.is_empty() || args.seeds == 0 || args.demos == 0 {
        bail!("--subsets, --seeds and --demos need at least one each");
    }
    let kind: TaskKind = args.task.into();
    let with_okay = subsets.iter().any(|s| s.name().contains("okay"));
    let keep_failed = subsets.iter().any(SubsetArg::needs_failed);
    let dataset = args.out.join(DATASET);
    let policy = args.train.policy();
    let images = args.render.spec();
    if args.frames.encoder.is_some() && images.is_none() {
        bail!("--encoder needs --images: without them the study's demos hold no camera frames");
    }
    let features = FeatureSpec {
        encoder: args.frames.encoder_spec()?,
        image_keys: args.frames.image_keys.clone(),
        ..Default::default()
    };
    let mut study = Study {
        data: DataSpec::new(&dataset),
        subsets: subsets.iter().map(SubsetArg::name).collect(),
        base: args
            .search
            .params(args.at_alpha, args.at_beta1, args.at_beta2),
        features,
        beta1: args.beta1.clone(),
        beta2: args.beta2.clone(),
        alpha: args.alpha.clone(),
        design: args.design.into(),
        bc: !args.no_bc,
        labels: args.labels,
        seeds: (0..args.seeds).collect(),
        train: args.train.config(&policy, 0),
        policy,
        evaluation: Evaluation {
            task: Some(kind),
            rollouts: args.rollouts,
            seed: 1_000 + args.seed,
            reference: None,
        },
        origin: serde_json::json!({
            "task": kind.name(), "demos": args.demos, "seed": args.seed, "okay": with_okay,
        }),
    };
    if keep_failed {
        study.origin["failed"] = serde_json::json!(true);
    }
    if let Some(spec) = &images {
        let cameras: Vec<&str> = spec.cameras.iter().map(|c| c.image_key()).collect();
        study.origin["images"] = serde_json::json!({"size": spec.size, "cameras": cameras});
    }
    study.validate()?;
    if !args.out.join("study.json").is_file() {
        study.check_dir(&args.out)?;
        make_dataset(
            args,
            kind,
            with_okay,
            keep_failed,
            images.as_ref(),
            &subsets,
        )?;
    }
    study.evaluation.reference = Some(reference_tts(&dataset)?);
    let run = study.run(&args.out, &Bars::new())?;
    write_outputs(&study, &run, &args.out, t0.elapsed().as_secs_f64())?;
    say!("wrote {}", args.out.display());
    Ok(())
}

/// Generates the study's dataset with the count subsets as filter keys.
fn make_dataset(
    args: &StudyArgs,
    kind: TaskKind,
    with_okay: bool,
    keep_failed: bool,
    images: Option<&ImageSpec>,
    subsets: &[SubsetArg],
) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    let mut operators = vec![(Skill::Better, args.demos), (Skill::Worse, args.demos)];
    if with_okay {
        operators.push((Skill::Okay, args.demos));
    }
    let dataset = args.out.join(DATASET);
    let demos = generate_dataset(kind, &operators, args.seed, keep_failed, images, &dataset)?;
    let episodes: Vec<(Skill, bool)> = demos.iter().map(|d| (d.skill, d.episode.success)).collect();
    let keys = subsets
        .iter()
        .filter_map(|s| match s {
            SubsetArg::Counts {
                worse,
                better,
                failed,
            } => Some((*worse, *better, *failed)),
            SubsetArg::Key(_) => None,
        })
        .map(|(w, b, f)| {
            let (name, members) = gsr_env::count_subset(&episodes, w, b, f)
                .map_err(|e| anyhow::anyhow!("--subsets {w}+{b}+{f}: {e} (raise --demos)"))?;
            Ok((name, members.iter().map(|i| format!("demo_{i}")).collect()))
        })
        .collect::<Result<Vec<(String, Vec<String>)>>>()?;
    if !keys.is_empty() {
        let mut staging = gsr_atomic::Staging::new();
        gsr_data::robomimic::add_filter_keys(&dataset, &keys, &mut staging)?;
        staging.commit()?;
    }
    Ok(())
}

/// Share of the total weight on the better operator's frames.
fn better_share(subset: &SubsetRun, weights: &[f32]) -> Option<f64> {
    let operators = subset.frame_operators();
    let total: f64 = weights.iter().map(|&w| w as f64).sum();
    let better: f64 = operators
        .iter()
        .zip(weights)
        .filter(|(op, _)| **op == Some(Skill::Better.name()))
        .map(|(_, &w)| w as f64)
        .sum();
    (total > 0.0 && operators.iter().any(|op| op.is_some())).then(|| better / total)
}

/// The table of one subset: one row per method.
fn subset_table(rows: &[&SettingResult], subset: &SubsetRun) -> (Vec<String>, Vec<Vec<String>>) {
    let rejected_column = format!("frames < {REJECTED_BELOW}");
    let header = [
        "method",
        "alpha",
        "beta1",
        "beta2",
        "SR",
        "NP",
        "weight share of better demos",
        rejected_column.as_str(),
    ]
    .map(String::from)
    .to_vec();
    let cells = rows
        .iter()
        .map(|r| {
            let w = subset
                .weights_of(&r.summary.method)
                .map(|w| w.weights.as_slice())
                .unwrap_or_default();
            let low = rejected_share(w.iter().map(|&x| f64::from(x)));
            let (sr, np) = (r.summary.success_rate, r.summary.normalised_proficiency);
            let params = r.params.as_ref();
            vec![
                r.summary.method.clone(),
                setting_cell(params.map(|p| p.alpha), r.alpha_used),
                params.map_or("-".into(), |p| p.beta1.to_string()),
                setting_cell(params.map(|p| p.beta2), r.beta2_used),
                format!("{:.2} ± {:.2}", sr.0, sr.1),
                format!("{:.2} ± {:.2}", np.0, np.1),
                better_share(subset, w).map_or("-".into(), |s| format!("{:.1}%", 100.0 * s)),
                format!("{:.1}%", 100.0 * low),
            ]
        })
        .collect();
    (header, cells)
}

/// The alpha or beta2 column of a setting (`None`: BC): its value, or
/// `auto (chosen)`.
fn setting_cell(setting: Option<Setting>, used: Option<f64>) -> String {
    match (setting, used) {
        (None, _) => "-".into(),
        (Some(Setting::Value(a)), _) => a.to_string(),
        (Some(Setting::Auto), Some(chosen)) => format!("auto ({chosen})"),
        (Some(Setting::Auto), None) => "auto".into(),
    }
}

/// Writes results.json, settings.json, study.md, study.html and the figures.
fn write_outputs(study: &Study, run: &StudyRun, dir: &Path, seconds: f64) -> Result<()> {
    let mut results = run.run.results.clone();
    // Training time of every run (read back ones included) stays the same
    // when a study is continued; this invocation's time does not.
    let trained: f64 = results.runs.iter().filter_map(|r| r.train_seconds).sum();
    results
        .notes
        .insert("train_seconds_all_runs".into(), trained.round().into());
    results
        .notes
        .insert("seconds_this_invocation".into(), seconds.round().into());
    let b = &study.base;
    let mut md = format!(
        "# gsr study: {}, {} policy\n\n{} seeds x {} rollouts per setting; stride {}, K {}, M {}. Training time of all runs {trained:.0}s; this invocation {seconds:.0}s.\n",
        results.task,
        results.policy,
        study.seeds.len(),
        study.evaluation.rollouts,
        b.stride,
        b.neighbors,
        b.tol_neighbors
    );
    let mut page = Page::new(&format!("gsr study: {}", results.task));
    page.paragraph(&format!(
        "{} seeds × {} rollouts per setting; stride {}, K {}, M {}; training time of all runs {trained:.0}s.",
        study.seeds.len(),
        study.evaluation.rollouts,
        b.stride,
        b.neighbors,
        b.tol_neighbors
    ));
    let mut figures: Vec<Figure> = Vec::new();
    let mut count_rows = Vec::new();
    for subset in &run.run.subsets {
        let rows: Vec<&SettingResult> = run
            .settings
            .iter()
            .filter(|r| r.subset == subset.subset)
            .collect();
        let name = &subset.subset;
        let frames = subset.data.demos.frames();
        writeln!(
            md,
            "\n## {name} ({frames} frames, {} demos)\n",
            subset.data.demos.episodes.len()
        )?;
        page.heading(&format!("{name} ({frames} frames)"));
        let (header, cells) = subset_table(&rows, subset);
        md.push_str(&markdown_table(&header, &cells));
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        // The figures draw the settings against BC's dashed line; the
        // step-label reference is in the table only.
        let settings: Vec<StudySetting<'_>> = rows
            .iter()
            .filter(|r| r.params.is_some() || r.summary.method == BC)
            .map(|r| StudySetting {
                params: r.params.as_ref(),
                alpha_used: r.alpha_used,
                summary: &r.summary,
            })
            .collect();
        let mut subset_figures = study_figures(name, &settings, b)?;
        let series: Vec<(String, Vec<f64>)> = rows
            .iter()
            .filter(|r| {
                r.params
                    .as_ref()
                    .is_some_and(|p| p.alpha == b.alpha && p.beta2 == b.beta2)
            })
            .filter_map(|r| {
                let w = subset.weights_of(&r.summary.method)?;
                let p = r.params.as_ref()?;
                Some((
                    format!("β1 {}", p.beta1),
                    w.weights.iter().map(|&x| x as f64).collect(),
                ))
            })
            .collect();
        if !series.is_empty() {
            subset_figures.push(weight_cdf(&format!("weights-{name}.png"), &series)?);
        }
        for f in &subset_figures {
            page.figure(f);
            writeln!(md, "\n![{}]({})", f.caption, f.name)?;
        }
        page.table(&header_refs, &cells, true);
        count_rows.push(count_row(name, &rows, b));
        figures.extend(subset_figures);
    }
    if run.run.subsets.len() > 1 {
        let header = [
            "subset",
            "BC SR",
            "BC NP",
            "best GSR (by SR)",
            "SR",
            "NP",
            "base setting SR",
            "NP",
        ];
        write!(
            md,
            "\n## By subset\n\n{}",
            markdown_table(&header, &count_rows)
        )?;
        page.heading("By subset").table(&header, &count_rows, true);
    }
    for f in &figures {
        gsr_atomic::write_bytes(&dir.join(&f.name), &f.png)?;
    }
    let settings = serde_json::to_string_pretty(&run.settings)?;
    for (file, bytes) in [
        ("results.json", results.to_json().into_bytes()),
        ("settings.json", settings.into_bytes()),
        ("study.md", md.clone().into_bytes()),
        ("study.html", page.finish().into_bytes()),
    ] {
        gsr_atomic::write_bytes(&dir.join(file), &bytes)?;
    }
    say!("\n{md}");
    Ok(())
}

/// One line of the by-subset table: BC, the best setting by SR and the base
/// setting.
fn count_row(subset: &str, rows: &[&SettingResult], base: &GsrParams) -> Vec<String> {
    let sr_np = |r: Option<&&SettingResult>| match r {
        Some(r) => [
            format!("{:.2}", r.summary.success_rate.0),
            format!("{:.2}", r.summary.normalised_proficiency.0),
        ],
        None => ["-".into(), "-".into()],
    };
    let [bc_sr, bc_np] = sr_np(rows.iter().find(|r| r.summary.method == BC));
    let best = rows.iter().filter(|r| r.params.is_some()).max_by(|a, b| {
        a.summary
            .success_rate
            .0
            .total_cmp(&b.summary.success_rate.0)
    });
    let [best_sr, best_np] = sr_np(best);
    let base_name = setting_name(base);
    let [base_sr, base_np] = sr_np(rows.iter().find(|r| r.summary.method == base_name));
    vec![
        subset.to_string(),
        bc_sr,
        bc_np,
        best.map_or("-".into(), |r| r.summary.method.clone()),
        best_sr,
        best_np,
        base_sr,
        base_np,
    ]
}
