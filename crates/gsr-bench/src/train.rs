//! `gsr bench train`: training steps per second and inference latency of the
//! default policies.

use std::ops::ControlFlow;
use std::time::Instant;

use anyhow::Result;
use gsr_cli::commands::write_result;
use gsr_cli::output::say;

use crate::args::BenchTrainArgs;

/// Times training and inference of the default MLP and Diffusion policies
/// on pick-place demos (20 better and 20 worse, recorded in memory).
pub fn run(args: &BenchTrainArgs) -> Result<()> {
    use gsr_learn::{Agent, Checkpoint, DemoSet, NetConfig, PolicyConfig, Provenance, TrainConfig};
    use gsr_sim::generate::generate;
    use gsr_sim::{Policy, Skill, Task, TaskKind};
    anyhow::ensure!(
        args.steps > 0 && args.calls > 0,
        "--steps and --calls must be at least 1"
    );
    let demos = generate(
        Task(TaskKind::PickPlace),
        &[(Skill::Better, 20), (Skill::Worse, 20)],
        0,
        false,
    )?;
    let set = DemoSet {
        episodes: demos
            .iter()
            .map(|d| {
                let n = d.episode.actions.len();
                (
                    d.episode.observations[..n]
                        .iter()
                        .map(|o| o.flat())
                        .collect(),
                    d.episode.actions.clone(),
                )
            })
            .collect(),
        cameras: Vec::new(),
    };
    let first = demos[0].episode.observations[0].clone();
    let about = Provenance {
        obs_layout: gsr_env::ObsLayout::of(&first),
        weights: "none".into(),
        alpha_used: None,
        beta2_used: None,
        task: None,
        job: None,
        frozen: None,
    };
    let weights = vec![1.0; set.frames()];
    say!("{} frames of pick-place demos, one process:", set.frames());
    let mut policies: Vec<PolicyConfig> = NetConfig::NAMES
        .iter()
        .filter(|&&kind| args.policy.is_none_or(|p| p.to_string() == kind))
        .map(|kind| Ok(PolicyConfig::named(kind)?))
        .collect::<Result<_>>()?;
    if args.paper_size && args.policy.is_none_or(|p| p.to_string() == "diffusion") {
        policies.push(PolicyConfig::diffusion(gsr_learn::DiffusionConfig {
            embed: 256,
            layers: 8,
            heads: 4,
            ..gsr_learn::DiffusionConfig::default()
        }));
    }
    let mut timings = Vec::new();
    for policy in policies {
        let kind = policy.kind();
        let config = TrainConfig {
            steps: args.steps,
            ..TrainConfig::for_policy(&policy)
        };
        let (ckpt, log) =
            Checkpoint::train(&set, &weights, &policy, &config, about.clone(), |_, _| {
                ControlFlow::Continue(())
            })?;
        let mut agent = Agent::new(ckpt);
        agent.act(&first);
        let t = Instant::now();
        for _ in 0..args.calls {
            std::hint::black_box(agent.predict());
        }
        let per_call = t.elapsed().as_secs_f64() / args.calls as f64;
        let h = policy.horizons;
        say!(
            "{kind}: {:?} (sees {} observations, predicts {} actions, executes {}), batch {}",
            policy.net,
            h.obs,
            h.pred,
            h.action,
            config.batch_size
        );
        say!(
            "  training: {:.1} steps/s ({:.1} ms/step)",
            args.steps as f64 / log.seconds,
            1e3 * log.seconds / args.steps as f64
        );
        say!(
            "  inference: {:.2} ms per prediction, {:.3} ms per executed action",
            1e3 * per_call,
            1e3 * per_call / h.action as f64
        );
        timings.push(serde_json::json!({
            "policy": policy,
            "batch_size": config.batch_size,
            "obs_dim": set.obs_dim(),
            "action_dim": set.action_dim(),
            "ms_per_step": 1e3 * log.seconds / args.steps as f64,
            "ms_per_prediction": 1e3 * per_call,
        }));
    }
    if let Some(path) = &args.report {
        write_result(path, &timings, Vec::new())?;
    }
    Ok(())
}
