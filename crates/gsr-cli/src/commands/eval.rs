//! `gsr eval`: score a scripted operator on a built-in task.

use anyhow::{Context, Result, bail};
use gsr_data::DatasetSource;
use gsr_data::robomimic::Robomimic;
use gsr_learn::{Agent, Checkpoint};
use gsr_sim::generate::eval_seeds;
use gsr_sim::{EvalSummary, Policy, Skill, Task, TaskKind, evaluate, normalised_proficiency};
use serde::Serialize;

use super::{thread_pool, write_report};
use crate::args::EvalArgs;

/// The scores `gsr eval` prints and writes.
#[derive(Debug, Serialize)]
struct Scores {
    task: &'static str,
    policy: String,
    #[serde(flatten)]
    summary: EvalSummary,
    normalised_proficiency: Option<f64>,
    reference_tts_worse: Option<f64>,
    reference_tts_better: Option<f64>,
}

/// Mean length of the successful demos of `skill` in a `gsr gen` dataset.
pub fn dataset_tts(data: &Robomimic, skill: Skill) -> Option<f64> {
    let lens: Vec<f64> = data
        .episodes()
        .iter()
        .filter(|e| e.operator.as_deref() == Some(skill.name()) && e.success != Some(false))
        .map(|e| e.frames as f64)
        .collect();
    (!lens.is_empty()).then(|| lens.iter().sum::<f64>() / lens.len() as f64)
}

/// Rolls the operator out on the evaluation seeds and prints its scores.
pub fn run(args: &EvalArgs) -> Result<()> {
    if args.rollouts == 0 {
        bail!("--rollouts must be at least 1");
    }
    let checkpoint = args
        .checkpoint
        .as_deref()
        .map(Checkpoint::load)
        .transpose()?;
    let kind: TaskKind = match (
        args.task,
        checkpoint.as_ref().and_then(|c| c.config.task.as_deref()),
    ) {
        (Some(t), _) => t.into(),
        (None, Some(name)) => TaskKind::from_name(name)
            .with_context(|| format!("the checkpoint's task '{name}' is not a built-in task"))?,
        (None, None) => TaskKind::PickPlace,
    };
    let pool = thread_pool(args.threads)?;
    let (worst, best) = match &args.dataset {
        Some(path) => {
            let data = Robomimic::open(path)?;
            let (w, b) = (
                dataset_tts(&data, Skill::Worse),
                dataset_tts(&data, Skill::Better),
            );
            if w.is_none() || b.is_none() {
                bail!(
                    "{}: needs demos of both the worse and the better operator for NP",
                    path.display()
                );
            }
            (w, b)
        }
        None => (None, None),
    };
    let seeds = eval_seeds(args.seed, args.rollouts);
    let t = std::time::Instant::now();
    let (label, make): (String, Box<dyn Fn() -> Box<dyn Policy> + Sync + '_>) =
        match (&checkpoint, args.operator) {
            (Some(c), _) => (
                format!(
                    "checkpoint {}",
                    args.checkpoint.as_ref().expect("given").display()
                ),
                Box::new(move || Box::new(Agent::new(c.clone())) as Box<dyn Policy>),
            ),
            (None, Some(op)) => {
                let skill: Skill = op.into();
                (
                    format!("{} operator", skill.name()),
                    Box::new(move || Task(kind).operator(skill)),
                )
            }
            (None, None) => bail!("give --operator or --checkpoint"),
        };
    let episodes = pool.install(|| evaluate(&seeds, || Task(kind).env(), &make, false));
    let secs = t.elapsed().as_secs_f64();
    let summary = EvalSummary::of(&episodes);
    let np = match (worst, best) {
        (Some(w), Some(b)) => normalised_proficiency(summary.time_to_success, w, b),
        _ => None,
    };
    let fmt = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
    println!(
        "{} / {label}: SR {:.3} ({} of {}), TTS {}, NP {} ({} rollouts in {secs:.2}s)",
        kind.name(),
        summary.success_rate,
        (summary.success_rate * summary.rollouts as f64).round() as usize,
        summary.rollouts,
        fmt(summary.time_to_success, 1),
        fmt(np, 3),
        summary.rollouts,
    );
    if let Some(path) = &args.report {
        write_report(
            path,
            &Scores {
                task: kind.name(),
                policy: label,
                summary,
                normalised_proficiency: np,
                reference_tts_worse: worst,
                reference_tts_better: best,
            },
        )?;
    }
    Ok(())
}
