//! `gsr plot-results`: the SR / NP figure of a `results.json` written by
//! `gsr demo` or the simulator benchmarks (`python/gsr_bench`).

use anyhow::{Context, Result, bail};
use gsr_report::analysis::{RunResult, method_bars};
use gsr_report::figures::method_results;

use crate::args::PlotArgs;

/// Runs `gsr plot-results`.
pub fn run(args: &PlotArgs) -> Result<()> {
    let at = || args.results.display().to_string();
    let text = std::fs::read_to_string(&args.results).with_context(at)?;
    #[derive(serde::Deserialize)]
    struct File {
        runs: Vec<RunResult>,
    }
    let file: File = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a results file with a `runs` list", at()))?;
    if file.runs.is_empty() {
        bail!("{}: `runs` is empty", at());
    }
    let out = match &args.out {
        Some(d) => d.clone(),
        None => args
            .results
            .parent()
            .map(|p| p.to_path_buf())
            .unwrap_or_default(),
    };
    let mut subsets: Vec<Option<&str>> = Vec::new();
    for r in &file.runs {
        if !subsets.contains(&r.filter_key.as_deref()) {
            subsets.push(r.filter_key.as_deref());
        }
    }
    for subset in subsets {
        let runs: Vec<&RunResult> = file
            .runs
            .iter()
            .filter(|r| r.filter_key.as_deref() == subset)
            .collect();
        let (sr, np) = method_bars(&runs);
        let name = subset.map_or("results.png".to_string(), |s| format!("results-{s}.png"));
        let figure = method_results(&name, subset, &sr, &np)?;
        let path = out.join(&name);
        gsr_data::atomic::write_atomically(&path, |f| {
            std::io::Write::write_all(f, &figure.png).map_err(|e| e.to_string())
        })?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
