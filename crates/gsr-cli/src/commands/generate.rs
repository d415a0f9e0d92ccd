//! `gsr gen`: demonstrations of a built-in task by scripted operators.

use anyhow::{Result, bail};
use gsr_data::robomimic::{DemoRecord, write_robomimic};
use gsr_sim::generate::{Demo, filter_keys, generate};
use gsr_sim::{Task, TaskKind};
use ndarray::Array2;

use super::thread_pool;
use crate::args::GenArgs;

/// Converts a recorded rollout into a robomimic demo (one frame per action).
pub(crate) fn record(demo: &Demo) -> DemoRecord {
    let ep = &demo.episode;
    let frames = ep.actions.len();
    let keys = &ep.observations[0].keys;
    let obs = keys
        .iter()
        .enumerate()
        .map(|(k, (name, first))| {
            let w = first.len();
            let values =
                Array2::from_shape_fn((frames, w), |(t, j)| ep.observations[t].keys[k].1[j]);
            (name.to_string(), values)
        })
        .collect();
    let dim = ep.actions[0].len();
    let mut rewards = vec![0.0; frames];
    let mut dones = vec![0; frames];
    if ep.success {
        rewards[frames - 1] = 1.0;
    }
    dones[frames - 1] = 1;
    DemoRecord {
        obs,
        actions: Array2::from_shape_fn((frames, dim), |(t, j)| ep.actions[t][j]),
        rewards,
        dones,
        success: ep.success,
        operator: demo.skill.name().to_string(),
        seed: demo.seed,
    }
}

/// The `env_args` attribute of a generated file: names the built-in task.
pub(crate) fn env_args(kind: TaskKind, seed: u64) -> String {
    serde_json::json!({
        "env_name": kind.name(),
        "type": "gsr-sim",
        "env_kwargs": {"seed": seed},
    })
    .to_string()
}

/// Generates the demos and writes the file.
pub fn run(args: &GenArgs) -> Result<()> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("hdf5") {
        bail!("{}: the output must be an .hdf5 file", args.out.display());
    }
    if args.operators.iter().all(|&(_, n)| n == 0) {
        bail!("--operators asks for no demonstrations");
    }
    let kind: TaskKind = args.task.into();
    let pool = thread_pool(args.threads)?;
    let t = std::time::Instant::now();
    let demos = pool
        .install(|| generate(Task(kind), &args.operators, args.seed, args.keep_failed))
        .map_err(anyhow::Error::msg)?;
    let gen_s = t.elapsed().as_secs_f64();
    let records: Vec<DemoRecord> = demos.iter().map(record).collect();
    let masks = filter_keys(&demos);
    write_robomimic(&args.out, &records, &masks, &env_args(kind, args.seed))?;
    println!(
        "{:<8} {:>6} {:>10} {:>10}",
        "operator", "demos", "mean len", "failed"
    );
    for skill in gsr_sim::Skill::ALL {
        let mine: Vec<&Demo> = demos.iter().filter(|d| d.skill == skill).collect();
        if mine.is_empty() {
            continue;
        }
        let ok: Vec<&&Demo> = mine.iter().filter(|d| d.episode.success).collect();
        let mean = ok.iter().map(|d| d.episode.steps as f64).sum::<f64>() / ok.len().max(1) as f64;
        println!(
            "{:<8} {:>6} {:>10.1} {:>10}",
            skill.name(),
            ok.len(),
            mean,
            mine.len() - ok.len()
        );
    }
    let frames: usize = records.iter().map(|r| r.actions.nrows()).sum();
    println!(
        "wrote {} ({} demos, {frames} frames, task {}) in {gen_s:.2}s; filter keys: {}",
        args.out.display(),
        records.len(),
        kind.name(),
        masks
            .iter()
            .map(|m| m.0.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
