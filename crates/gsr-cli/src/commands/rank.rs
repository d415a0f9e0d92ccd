//! `gsr rank DATASET --out ranking.csv`: the demos of a dataset ranked by
//! their GSR weights, with where each lost time; `--write-mask` records the
//! demos worth keeping.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use gsr_core::{compute_weights, rank_demos};
use gsr_data::open::Opened;
use gsr_data::ranking::{RankedDemo, write_ranking};

use super::{open_input, workers};
use crate::args::RankArgs;
use crate::output::say;
use gsr_pipeline::Bars;

/// Where the episode list of a non-robomimic dataset goes: `NAME.json`
/// beside the ranking.
fn episode_list_path(out: &Path, name: &str) -> PathBuf {
    out.with_file_name(format!("{name}.json"))
}

/// Runs `gsr rank`.
pub fn run(args: &RankArgs) -> Result<()> {
    if !(args.keep > 0.0 && args.keep <= 1.0) {
        bail!("--keep {} is not a share in (0, 1]", args.keep);
    }
    if let Some(name) = &args.write_mask
        && (name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.'))
    {
        bail!("--write-mask {name:?} is not a usable name");
    }
    let list = args
        .write_mask
        .as_ref()
        .map(|name| episode_list_path(&args.out, name));
    let outputs: Vec<&Path> = std::iter::once(args.out.as_path())
        .chain(list.as_deref())
        .collect();
    gsr_atomic::refuse_clashes(&args.data.input_files()?, &outputs)?;
    let params = args.gsr.params();
    params.validate()?;
    let pool = workers(&args.workers)?;
    let input = pool.install(|| open_input(&args.data, args.out_of_core, params.stride))?;
    say!("{}", input.description());
    let out = pool
        .install(|| compute_weights(input.features(), input.episodes(), &params, &Bars::new()))
        .with_context(|| args.data.dataset.display().to_string())?;
    crate::output::input_warnings(&out.report);
    let names = input.episode_names();
    let data = input.loaded();
    let operator = |e: usize| {
        data.and_then(|d| {
            d.opened
                .source()
                .and_then(|s| s.episodes()[d.episode_ids[e]].operator.clone())
        })
    };
    let ranked: Vec<RankedDemo> = rank_demos(&out, input.episodes())
        .into_iter()
        .map(|rank| RankedDemo {
            episode_index: data
                .and_then(|d| d.episode_ids.get(rank.episode).copied())
                .unwrap_or(rank.episode),
            name: names[rank.episode].clone(),
            operator: operator(rank.episode),
            rank,
        })
        .collect();
    print_table(&ranked);
    let robomimic = matches!(data.map(|d| &d.opened), Some(Opened::Robomimic(_)));
    drop(input);
    let mut staging = gsr_atomic::Staging::new();
    let mut written = Vec::new();
    write_ranking(&staging.path_for(&args.out), &ranked)?;
    if let Some((name, path)) = args.write_mask.as_ref().zip(list.as_ref()) {
        let keep = ((args.keep * ranked.len() as f64).ceil() as usize).clamp(1, ranked.len());
        let kept = &ranked[..keep];
        if robomimic {
            let demos = kept.iter().map(|d| d.name.clone()).collect();
            gsr_data::robomimic::add_filter_keys(
                &args.data.dataset,
                &[(name.clone(), demos)],
                &mut staging,
            )?;
            written.push(format!(
                "filter key mask/{name} ({keep} of {} demos) into {}",
                ranked.len(),
                args.data.dataset.display()
            ));
        } else {
            let mut episodes: Vec<usize> = kept.iter().map(|d| d.episode_index).collect();
            episodes.sort_unstable();
            let json = serde_json::json!({
                "dataset": args.data.dataset.display().to_string(),
                "name": name,
                "keep": args.keep,
                "params": params,
                "episodes": episodes,
            });
            gsr_atomic::write_bytes(
                &staging.path_for(path),
                serde_json::to_string_pretty(&json)?.as_bytes(),
            )?;
            written.push(format!(
                "episode list {name} ({keep} of {} demos): {}",
                ranked.len(),
                path.display()
            ));
        }
    }
    // The dataset, when it gets a filter key, is replaced last.
    staging.commit()?;
    say!("wrote {}", args.out.display());
    for line in written {
        say!("wrote {line}");
    }
    Ok(())
}

/// The best and worst few demos on stdout.
fn print_table(ranked: &[RankedDemo]) {
    say!("rank  demo              operator  mean w  rejected  lag    stalled");
    let shown: Vec<usize> = if ranked.len() <= 12 {
        (0..ranked.len()).collect()
    } else {
        (0..6).chain(ranked.len() - 6..ranked.len()).collect()
    };
    for (k, &i) in shown.iter().enumerate() {
        if k > 0 && i != shown[k - 1] + 1 {
            say!("  ...");
        }
        let d = &ranked[i];
        let r = &d.rank;
        say!(
            "{:>4}  {:<16}  {:<8}  {:>6.3}  {:>7.1}%  {:>5}  {:>6.1}%",
            i + 1,
            d.name,
            d.operator.as_deref().unwrap_or("-"),
            r.mean_weight,
            100.0 * r.rejected_share,
            r.lag_share
                .map_or("-".into(), |l| format!("{:.0}%", 100.0 * l)),
            100.0 * r.stalled_share
        );
    }
}
