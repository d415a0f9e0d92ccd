//! `gsr eval`: score a checkpoint or a scripted operator on a built-in task.

use anyhow::Result;
use gsr_learn::Checkpoint;
use gsr_pipeline::builtin::reference_tts;
use gsr_pipeline::{Actor, Evaluation};

use super::{thread_pool, write_result};
use crate::args::EvalArgs;

use crate::output::say;

/// Rolls the actor out on the evaluation seeds and prints its scores.
pub fn run(args: &EvalArgs) -> Result<()> {
    if let Some(report) = &args.report {
        let inputs: Vec<&std::path::Path> = [args.dataset.as_ref(), args.checkpoint.as_ref()]
            .into_iter()
            .flatten()
            .map(|p| p.as_path())
            .collect();
        gsr_atomic::refuse_clashes(&inputs, &[report])?;
    }
    let evaluation = Evaluation {
        task: args.task.map(Into::into),
        rollouts: args.rollouts,
        seed: args.seed,
        reference: args.dataset.as_deref().map(reference_tts).transpose()?,
    };
    let (actor, label) = match (&args.checkpoint, args.operator) {
        (Some(path), _) => (
            Actor::Checkpoint(Box::new(Checkpoint::load(path)?)),
            format!("checkpoint {}", path.display()),
        ),
        (None, Some(op)) => {
            let skill: gsr_sim::Skill = op.into();
            (Actor::Operator(skill), format!("{} operator", skill.name()))
        }
        (None, None) => anyhow::bail!("give --operator or --checkpoint"),
    };
    let pool = thread_pool(args.threads)?;
    let t = std::time::Instant::now();
    let scores = pool.install(|| evaluation.run(&actor))?;
    let secs = t.elapsed().as_secs_f64();
    let s = &scores.summary;
    let fmt = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
    say!(
        "{} / {label}: SR {:.3} ({} of {}), TTS {}, NP {} ({} rollouts in {secs:.2}s)",
        scores.task,
        s.success_rate,
        (s.success_rate * s.rollouts as f64).round() as usize,
        s.rollouts,
        fmt(s.time_to_success, 1),
        fmt(scores.normalised_proficiency, 3),
        s.rollouts,
    );
    if let Some(path) = &args.report {
        #[derive(serde::Serialize)]
        struct Report<'a> {
            policy: &'a str,
            #[serde(flatten)]
            scores: &'a gsr_pipeline::Scores,
        }
        let datasets = args
            .dataset
            .iter()
            .map(|d| gsr_pipeline::fingerprint(&gsr_pipeline::DataSpec::new(d)))
            .collect::<Result<Vec<_>, _>>()?;
        write_result(
            path,
            &Report {
                policy: &label,
                scores: &scores,
            },
            datasets,
        )?;
    }
    Ok(())
}
