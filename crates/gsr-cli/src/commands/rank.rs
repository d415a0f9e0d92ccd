//! `gsr rank DATASET --out ranking.csv`: the demos of a dataset ranked by
//! their GSR weights, with where each lost time; `--write-mask` records the
//! demos worth keeping. A weighting job that writes the ranking
//! ([`gsr_pipeline::WeighJob::run`]).

use anyhow::Result;
use gsr_data::ranking::RankedDemo;
use gsr_pipeline::Bars;

use super::workers;
use crate::args::RankArgs;
use crate::output::{say, say_raw};

/// Runs `gsr rank`.
pub fn run(args: &RankArgs) -> Result<()> {
    let job = args.job()?;
    job.validate()?;
    if args.print_config {
        say_raw!("{}", job.to_toml()?);
        return Ok(());
    }
    let cache = args.data.read.cache_for(job.features.encoder.is_some())?;
    let weighed = workers(&args.workers)?.install(|| job.run(cache.as_ref(), &Bars::new()))?;
    crate::output::input_warnings(&weighed.output.report);
    let ranking = weighed.ranking.expect("a ranking job writes its ranking");
    print_table(&ranking.demos);
    say!("wrote {}", args.out.display());
    if let Some(kept) = ranking.kept {
        say!("wrote {kept}");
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
