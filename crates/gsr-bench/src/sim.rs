//! `gsr bench sim`: the built-in tasks' stepping, generating and evaluating rates.

use std::time::Instant;

use anyhow::Result;
use gsr_cli::output::say;

use crate::args::BenchSimArgs;

/// Times the built-in tasks: raw stepping on one thread, then generating 150
/// demos and evaluating 50 rollouts per operator on all threads.
pub fn run(args: &BenchSimArgs) -> Result<()> {
    use gsr_sim::generate::{eval_seeds, generate};
    use gsr_sim::{Env, Skill, Task, TaskKind, evaluate};
    anyhow::ensure!(args.steps > 0, "--steps must be at least 1");
    say!(
        "{:<11} {:>14} {:>18} {:>22}",
        "task",
        "steps/s (1 thr)",
        "gen 150 demos (s)",
        "eval 3x50 rollouts (s)"
    );
    for kind in TaskKind::ALL {
        let mut env = Task(kind).env();
        env.reset(0);
        let dim = env.action_dim();
        let t = Instant::now();
        for i in 0..args.steps {
            let a: Vec<f32> = (0..dim)
                .map(|k| ((i + 7 * k) as f32 * 0.01).sin())
                .collect();
            if env.step(&a).success || i % env.horizon() == 0 {
                env.reset(i as u64);
            }
        }
        let rate = args.steps as f64 / t.elapsed().as_secs_f64();
        let ops = [(Skill::Better, 50), (Skill::Okay, 50), (Skill::Worse, 50)];
        let t = Instant::now();
        generate(Task(kind), &ops, 0, false)?;
        let gen_s = t.elapsed().as_secs_f64();
        let seeds = eval_seeds(0, 50);
        let t = Instant::now();
        for skill in Skill::ALL {
            evaluate(
                &seeds,
                || Task(kind).env(),
                || Task(kind).operator(skill),
                false,
            );
        }
        say!(
            "{:<11} {:>14.0} {:>18.2} {:>22.2}",
            kind.name(),
            rate,
            gen_s,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
