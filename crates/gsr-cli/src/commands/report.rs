//! `gsr report` (and `gsr weight --report-dir`): the HTML report of a run.

use std::path::Path;

use anyhow::{Context, Result, bail};
use gsr_core::{GsrOutput, GsrParams, compute_weights};
use gsr_report::{Figure, GsrPageInput, gsr_page};

use gsr_data::open::{Loaded, Opened};

use super::load;
use super::thread_pool;
use crate::args::ReportArgs;
use gsr_pipeline::Bars;

use crate::output::say;

/// The skill-level filter keys of robomimic's multi-human datasets, used to
/// group episodes when they carry no operator attribute.
const SKILL_KEYS: [&str; 3] = ["better", "okay", "worse"];

/// A group per loaded episode: its operator when every episode names one,
/// else its robomimic skill filter key (`better` / `okay` / `worse`, others
/// `other`) when the file has those keys; `None` when neither exists.
pub fn episode_groups(data: &Loaded) -> Result<Option<Vec<String>>> {
    let Some(source) = data.opened.source() else {
        return Ok(None);
    };
    let operators: Option<Vec<String>> = data
        .episode_ids
        .iter()
        .map(|&e| source.episodes()[e].operator.clone())
        .collect();
    if operators.is_some() {
        return Ok(operators);
    }
    let Opened::Robomimic(r) = &data.opened else {
        return Ok(None);
    };
    let present: Vec<&str> = SKILL_KEYS
        .into_iter()
        .filter(|k| r.filter_keys().iter().any(|f| f == k))
        .collect();
    if present.is_empty() {
        return Ok(None);
    }
    let members: Vec<(&str, Vec<usize>)> = present
        .iter()
        .map(|&k| Ok((k, r.filter(k)?)))
        .collect::<Result<_>>()?;
    Ok(Some(
        data.episode_ids
            .iter()
            .map(|e| {
                members
                    .iter()
                    .find(|(_, m)| m.contains(e))
                    .map_or("other", |(k, _)| k)
                    .to_string()
            })
            .collect(),
    ))
}

/// Writes `figures` and the named `files` into the new directory `dir`, atomically.
pub fn write_page_dir(dir: &Path, figures: &[Figure], files: &[(&str, &[u8])]) -> Result<()> {
    let figures = figures.iter().map(|f| (f.name.as_str(), f.png.as_slice()));
    let all: Vec<(&str, &[u8])> = figures.chain(files.iter().copied()).collect();
    gsr_atomic::create_dir_atomically(dir, |tmp| {
        all.iter().try_for_each(|(name, bytes)| {
            std::fs::write(tmp.join(name), bytes).map_err(|e| format!("{name}: {e}"))
        })
    })?;
    Ok(())
}

/// Renders the report of `out` (computed from `data`, read from `dataset`,
/// with `params`) into `dir`.
pub fn write_report_dir(
    dir: &Path,
    dataset: &Path,
    data: &Loaded,
    params: &GsrParams,
    out: &GsrOutput,
) -> Result<()> {
    let names = data.episode_names();
    let groups = episode_groups(data)?;
    let page = gsr_page(&GsrPageInput {
        title: dataset.display().to_string(),
        description: data.description.clone(),
        params,
        output: out,
        features: data.features.view(),
        episodes: &data.episodes,
        episode_names: &names,
        groups: groups.as_deref(),
    })?;
    write_page_dir(dir, &page.figures, &[("report.html", page.html.as_bytes())])?;
    say!(
        "wrote {} ({} figures)",
        dir.join("report.html").display(),
        page.figures.len()
    );
    Ok(())
}

/// Runs `gsr report`.
pub fn run(args: &ReportArgs) -> Result<()> {
    if args.out.exists() {
        bail!(
            "{}: already exists; choose a new directory",
            args.out.display()
        );
    }
    gsr_atomic::refuse_clashes(&[&args.data.dataset], &[&args.out])?;
    let params = args.run.gsr.params();
    params.validate()?;
    let pool = thread_pool(args.run.threads)?;
    let data = load(&args.data)?;
    say!("{}", data.description);
    let mut out = pool
        .install(|| compute_weights(data.features.view(), &data.episodes, &params, &Bars::new()))
        .with_context(|| args.data.dataset.display().to_string())?;
    out.normalize(args.run.normalize.into());
    say!("{}", out.report.summary_text());
    write_report_dir(&args.out, &args.data.dataset, &data, &params, &out)
}
