//! `gsr plot-results`: the SR / NP figure of a `results.json` (the shared
//! schema of `gsr demo` and the simulator suites).

use anyhow::{Context, Result};
use gsr_env::Results;
use gsr_report::figures::results_figures;

use crate::args::PlotArgs;

use crate::output::say;

/// Runs `gsr plot-results`.
pub fn run(args: &PlotArgs) -> Result<()> {
    let at = || args.results.display().to_string();
    let text = std::fs::read_to_string(&args.results).with_context(at)?;
    let results = Results::from_json(&text).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
    let figures = results_figures(&results).with_context(at)?;
    let out = match &args.out {
        Some(d) => d.clone(),
        None => args
            .results
            .parent()
            .map(|p| p.to_path_buf())
            .unwrap_or_default(),
    };
    for figure in figures {
        let path = out.join(&figure.name);
        gsr_atomic::write_bytes(&path, &figure.png)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}
