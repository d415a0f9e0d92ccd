//! `gsr results table` and `gsr results docs`: the tables of results files,
//! and the check that every table the docs mark as generated is exactly
//! what its committed results file gives.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use gsr_env::{PairedDifference, Results};

use crate::args::{BenchmarkArgs, DocsArgs, MergeArgs, TableArgs};

/// What opens a generated table in a markdown file (then `table` or
/// `benchmark` and the command's flags).
const OPEN: &str = "<!-- gsr results ";
/// What closes it.
const CLOSE: &str = "<!-- end of generated table -->";

/// Runs `gsr results table`.
pub fn table(args: &TableArgs) -> Result<()> {
    print!("{}", render(args, Path::new(""))?);
    Ok(())
}

/// Runs `gsr results benchmark`.
pub fn benchmark(args: &BenchmarkArgs) -> Result<()> {
    print!("{}", render_benchmark(args, Path::new(""))?);
    Ok(())
}

/// Runs `gsr results merge` ([`Results::merge`]).
pub fn merge(args: &MergeArgs) -> Result<()> {
    let inputs: Vec<&Path> = args.results.iter().map(PathBuf::as_path).collect();
    gsr_atomic::refuse_clashes(&inputs, &[args.out.as_path()])?;
    let files = args
        .results
        .iter()
        .map(|path| Ok((path.display().to_string(), read(path)?)))
        .collect::<Result<Vec<_>>>()?;
    let merged = Results::merge(&files)?;
    gsr_atomic::write_bytes(&args.out, merged.to_json().as_bytes())?;
    crate::output::say!("wrote {} ({} runs)", args.out.display(), merged.runs.len());
    Ok(())
}

/// Reads a results file.
fn read(path: &Path) -> Result<Results> {
    let at = || path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(at)?;
    Results::from_json(&text).map_err(|e| anyhow::anyhow!("{}: {e}", at()))
}

/// The table `args` asks for (its file read relative to `base`), and the
/// line saying where it came from (the path as written, the provenance).
fn render(args: &TableArgs, base: &Path) -> Result<String> {
    let path = &base.join(&args.results);
    let results = read(path)?;
    let at = || path.display().to_string();
    let subsets = results.subsets();
    let subset = match (&args.subset, subsets.as_slice()) {
        (Some(s), _) if subsets.contains(&Some(s.clone())) => Some(s.clone()),
        (Some(s), _) => bail!("{}: no runs on subset {s:?}", at()),
        (None, [only]) => only.clone(),
        (None, _) => bail!(
            "{}: runs on several subsets ({}); choose one with --subset",
            at(),
            subsets
                .iter()
                .map(|s| s.as_deref().unwrap_or("-"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let subset = subset.as_deref();
    let present: Vec<String> = results
        .summary(subset)
        .into_iter()
        .map(|s| s.method)
        .collect();
    let methods = args.methods.clone().unwrap_or_else(|| present.clone());
    let baseline = match &args.baseline {
        Some(b) => b.clone(),
        None => results.baseline(subset).unwrap_or_default(),
    };
    for m in methods.iter().chain([&baseline]) {
        if !present.contains(m) {
            bail!(
                "{}: no method {m:?} on this subset (there are: {})",
                at(),
                present.join(", ")
            );
        }
    }
    let mut out = results.table_of(subset, &methods, &baseline);
    out.push_str(&format!(
        "\n_From `{}`: {}._\n",
        args.results.display(),
        origin(&results)
    ));
    Ok(out)
}

/// One line on where a results file's runs came from.
fn origin(results: &Results) -> String {
    let rollouts: Vec<usize> = results.runs.iter().map(|r| r.rollouts).collect();
    let per_run = match (rollouts.iter().min(), rollouts.iter().max()) {
        (Some(a), Some(b)) if a == b => format!("{a} rollouts per run"),
        (Some(a), Some(b)) => format!("{a}-{b} rollouts per run"),
        _ => "no runs".into(),
    };
    let mut mixed = String::new();
    if let Some(files) = results.notes.get("merged_from").and_then(|m| m.as_array()) {
        mixed.push_str(&format!(
            "; merged from {} files of the same demos",
            files.len()
        ));
    }
    if results.notes.contains_key("mixed_builds") {
        mixed.push_str("; runs of several builds (see the file's notes)");
    }
    match &results.provenance {
        Some(p) => format!(
            "{per_run}; gsr {}, {}, {} on {} threads of {}{mixed}",
            p.build.describe(),
            p.date.get(..10).unwrap_or(&p.date),
            results.task,
            p.threads,
            p.cpu
        ),
        None => format!(
            "{per_run}; {}; written before gsr 0.2, no provenance recorded",
            results.task
        ),
    }
}

/// Runs `gsr results docs`.
pub fn docs(args: &DocsArgs) -> Result<()> {
    let mut stale = Vec::new();
    let mut tables = 0;
    for file in &args.files {
        let (text, found, wrong) = refresh(file)?;
        tables += found;
        if wrong.is_empty() {
            continue;
        }
        if args.write {
            gsr_atomic::write_bytes(file, text.as_bytes())?;
            crate::output::say!("rewrote {} table(s) in {}", wrong.len(), file.display());
        } else {
            stale.extend(wrong);
        }
    }
    if !stale.is_empty() {
        bail!(
            "{} generated table(s) differ from their results files: {} (run gsr results docs --write to regenerate them)",
            stale.len(),
            stale.join(", ")
        );
    }
    crate::output::say!(
        "{tables} generated table(s) in {} file(s)",
        args.files.len()
    );
    Ok(())
}

/// The markdown file `file` with every generated table rendered afresh,
/// the number of generated tables, and `file:line` of each that differed.
fn refresh(file: &Path) -> Result<(String, usize, Vec<String>)> {
    let text = std::fs::read_to_string(file).with_context(|| file.display().to_string())?;
    let lines: Vec<&str> = text.lines().collect();
    let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut out = String::with_capacity(text.len());
    let (mut found, mut wrong) = (0, Vec::new());
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        out.push_str(line);
        out.push('\n');
        let Some(marker) = line
            .trim()
            .strip_prefix(OPEN)
            .and_then(|m| m.strip_suffix("-->"))
        else {
            i += 1;
            continue;
        };
        let at = format!("{}:{}", file.display(), i + 1);
        let end = lines[i + 1..]
            .iter()
            .position(|l| l.trim() == CLOSE)
            .map(|k| i + 1 + k)
            .with_context(|| format!("{at}: a generated table without `{CLOSE}`"))?;
        let fresh = render_marker(marker, &base).with_context(|| at.clone())?;
        let current: String = lines[i + 1..end].iter().map(|l| format!("{l}\n")).collect();
        if current != fresh {
            wrong.push(at);
        }
        out.push_str(&fresh);
        out.push_str(lines[end]);
        out.push('\n');
        found += 1;
        i = end + 1;
    }
    if !text.ends_with('\n') {
        out.pop();
    }
    Ok((out, found, wrong))
}

/// The table a marker's words (`table ...` or `benchmark ...`) ask for,
/// paths relative to `base`.
fn render_marker(marker: &str, base: &Path) -> Result<String> {
    let words = shlex::split(marker).context("unbalanced quotes")?;
    let usage =
        |e: clap::Error| anyhow::anyhow!("{}", e.render().to_string().lines().next().unwrap_or(""));
    match words.split_first() {
        Some((kind, rest)) if kind == "table" => {
            render(&TableArgs::try_parse_from(rest).map_err(usage)?, base)
        }
        Some((kind, rest)) if kind == "benchmark" => {
            render_benchmark(&BenchmarkArgs::try_parse_from(rest).map_err(usage)?, base)
        }
        _ => bail!("a marker names `table` or `benchmark` after `gsr results`"),
    }
}

/// One dataset of a benchmark: a training subset of one results file.
struct BenchRow {
    label: String,
    sr: PairedDifference,
    np: PairedDifference,
    baseline: (f64, f64),
    method: (f64, f64),
    ceiling: Option<(f64, f64)>,
    auc: Option<f64>,
}

/// The benchmark table `args` asks for (files read relative to `base`).
fn render_benchmark(args: &BenchmarkArgs, base: &Path) -> Result<String> {
    let mut rows = Vec::new();
    for written in &args.results {
        let path = base.join(written);
        let results = read(&path)?;
        let label = written.parent().and_then(|d| d.file_name()).map_or_else(
            || written.display().to_string(),
            |d| d.to_string_lossy().into_owned(),
        );
        let subsets: Vec<String> = results
            .subsets()
            .into_iter()
            .flatten()
            .filter(|s| match &args.subsets {
                Some(wanted) => wanted.contains(s),
                None => !s.starts_with("worse0_"),
            })
            .collect();
        for subset in subsets {
            let at = || format!("{}, subset {subset}", path.display());
            let summary = results.summary(Some(&subset));
            let method = args
                .method
                .iter()
                .find(|m| summary.iter().any(|s| &s.method == *m))
                .with_context(|| format!("{}: no runs of {}", at(), args.method.join(" or ")))?;
            let paired = results
                .paired(Some(&subset), method, &args.baseline)
                .with_context(|| {
                    format!("{}: no runs of both {method} and {}", at(), args.baseline)
                })?;
            let mean = |m: &str| {
                summary
                    .iter()
                    .find(|s| s.method == m)
                    .map(|s| (s.success_rate.0, s.normalised_proficiency.0))
                    .unwrap_or_default()
            };
            let ceiling = better_count(&subset).and_then(|b| {
                let name = gsr_env::count_subset_name(0, b, 0);
                results
                    .summary(Some(&name))
                    .into_iter()
                    .find(|s| s.method == args.baseline)
                    .map(|s| (s.success_rate.0, s.normalised_proficiency.0))
            });
            let auc = results
                .notes
                .get("waste_auc")
                .and_then(|a| a[subset.as_str()][method.as_str()].as_f64());
            let named = if *method == args.method[0] {
                String::new()
            } else {
                format!(" ({method})")
            };
            rows.push(BenchRow {
                label: format!("{label} {subset}{named}"),
                sr: paired.success_rate,
                np: paired.normalised_proficiency,
                baseline: mean(&args.baseline),
                method: mean(method),
                ceiling,
                auc,
            });
        }
    }
    if rows.is_empty() {
        bail!("no datasets to tabulate");
    }
    let b = &args.baseline;
    let mut md = format!(
        "| dataset | {b} SR | SR | SR - {b} | {b} NP | NP | NP - {b} | better only SR / NP | waste AUC |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {:.2} | {:.2} | {} | {:.2} | {:.2} | {} | {} | {} |\n",
            r.label,
            r.baseline.0,
            r.method.0,
            marked(&r.sr),
            r.baseline.1,
            r.method.1,
            marked(&r.np),
            r.ceiling
                .map_or("-".into(), |(s, n)| format!("{s:.2} / {n:.2}")),
            r.auc.map_or("-".into(), |a| format!("{a:.2}")),
        ));
    }
    let over = |f: fn(&BenchRow) -> &PairedDifference| {
        let pairs: Vec<(f64, f64)> = rows.iter().map(|r| (f(r).mean, 0.0)).collect();
        let verdicts: Vec<Option<bool>> = rows.iter().map(|r| f(r).finding()).collect();
        let count = |v: Option<bool>| verdicts.iter().filter(|x| **x == v).count();
        (
            PairedDifference::of(&pairs).expect("rows"),
            count(Some(true)),
            count(None),
            count(Some(false)),
        )
    };
    let (sr, sw, st, sl) = over(|r| &r.sr);
    let (np, nw, nt, nl) = over(|r| &r.np);
    md.push_str(&format!(
        "\n_{} over {b} on {} datasets ({}): SR {} (above / within / below its interval: {sw} / {st} / {sl}), NP {} ({nw} / {nt} / {nl}); per-dataset differences are paired by training seed, the means' intervals are over the datasets._\n",
        args.method.join(" / "),
        rows.len(),
        args.results.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "),
        sr.describe(),
        np.describe(),
    ));
    Ok(md)
}

/// A paired difference, in bold when its interval excludes 0.
fn marked(d: &PairedDifference) -> String {
    match d.finding() {
        Some(_) => format!("**{}**", d.describe()),
        None => d.describe(),
    }
}

/// The better-demo count of a count subset (`worse50_better10` -> 10).
fn better_count(subset: &str) -> Option<usize> {
    let rest = subset.split("_better").nth(1)?;
    rest.split('_').next()?.parse().ok()
}
