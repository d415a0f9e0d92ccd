//! `gsr demo`: the main job, end to end on a built-in task.

use std::fmt::Write as _;

use anyhow::{Result, bail};
use gsr_data::dataset::DatasetSource;
use gsr_data::robomimic::{Robomimic, write_robomimic};
use gsr_learn::Agent;
use gsr_report::analysis::mean_std;
use gsr_report::figures::{Bar, LossCurve, loss_curves, method_results};
use gsr_sim::generate::{eval_seeds, filter_keys, generate};
use gsr_sim::{EvalSummary, Policy, Skill, Task, TaskKind, evaluate, normalised_proficiency};
use serde::Serialize;

use super::eval::dataset_tts;
use super::generate::{env_args, record};
use super::train::{TrainData, frame_weights, read_demos, train_one};
use crate::args::{DatasetArgs, DemoArgs, WeightsArg};

/// One trained and evaluated policy.
#[derive(Debug, Serialize)]
struct Run {
    method: String,
    seed: u64,
    success_rate: f64,
    time_to_success: Option<f64>,
    normalised_proficiency: Option<f64>,
    train_seconds: f64,
    final_loss: f32,
}

/// Mean weight of the frames of each operator's demos.
fn weight_by_operator(
    data: &TrainData,
    weights: &[f32],
    source: &Robomimic,
) -> Vec<(String, f64, f64)> {
    let mut rows = Vec::new();
    for skill in Skill::ALL {
        let ws: Vec<f64> = data
            .ids
            .episode_index
            .iter()
            .zip(weights)
            .filter(|(e, _)| {
                source.episodes()[**e as usize].operator.as_deref() == Some(skill.name())
            })
            .map(|(_, &w)| w as f64)
            .collect();
        if !ws.is_empty() {
            let low = ws.iter().filter(|&&w| w < 0.1).count() as f64 / ws.len() as f64;
            rows.push((skill.name().to_string(), mean_std(&ws).0, low));
        }
    }
    rows
}

/// Runs the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    if args.out.exists() {
        bail!(
            "{}: already exists; choose a new output directory",
            args.out.display()
        );
    }
    let params = args.gsr.params();
    params.validate()?;
    let mut train = args.train.clone();
    let (demos, seeds, rollouts) = if args.quick {
        train.steps = train.steps.min(400);
        (args.demos.min(20), args.seeds.min(2), args.rollouts.min(20))
    } else {
        (args.demos, args.seeds, args.rollouts)
    };
    let kind: TaskKind = args.task.into();
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&args.out)?;
    // 1. Demos: worse and better operators; training uses worse_better20.
    let generated = generate(
        Task(kind),
        &[(Skill::Better, demos), (Skill::Worse, demos)],
        args.seed,
        false,
    )
    .map_err(anyhow::Error::msg)?;
    let dataset = args.out.join("demos.hdf5");
    let records: Vec<_> = generated.iter().map(record).collect();
    write_robomimic(
        &dataset,
        &records,
        &filter_keys(&generated),
        &env_args(kind, args.seed),
    )?;
    let data = read_demos(&DatasetArgs {
        dataset: dataset.clone(),
        format: None,
        obs_keys: None,
        feature_norm: None,
        keep_quat_sign: false,
        filter_key: Some("worse_better20".into()),
    })?;
    let source = Robomimic::open(&dataset)?;
    let (tts_worse, tts_better) = (
        dataset_tts(&source, Skill::Worse).unwrap_or(f64::NAN),
        dataset_tts(&source, Skill::Better).unwrap_or(f64::NAN),
    );
    // 2. GSR weights.
    let mut iql_config = args.iql.config(args.seed);
    if args.quick {
        iql_config.steps = iql_config.steps.min(300);
    }
    let gsr = frame_weights(&data, &WeightsArg::Gsr, &params, &iql_config)?;
    let iql = frame_weights(&data, &WeightsArg::Iql, &params, &iql_config)?;
    gsr_data::weights::write_parquet(
        &args.out.join("gsr_weights.parquet"),
        &gsr,
        &data.ids,
        vec![(
            gsr_data::weights::PARAMS_KEY.into(),
            serde_json::to_string(&params)?,
        )],
    )?;
    let by_operator = weight_by_operator(&data, &gsr, &source);
    let iql_by_operator = weight_by_operator(&data, &iql, &source);
    // 3. Train and evaluate each method over the seeds.
    let eval = eval_seeds(1_000 + args.seed, rollouts);
    std::fs::create_dir_all(args.out.join("checkpoints"))?;
    let policy = train.policy();
    policy.validate().map_err(anyhow::Error::msg)?;
    let mut runs = Vec::new();
    let mut curves = Vec::new();
    let ones = vec![1.0; data.demos.frames()];
    for (index, (method, weights)) in [("BC", &ones), ("IQL", &iql), ("GSR", &gsr)]
        .into_iter()
        .enumerate()
    {
        for seed in 0..seeds {
            let dir = args
                .out
                .join("checkpoints")
                .join(format!("{}-{seed}", method.to_lowercase()));
            let (ckpt, log) = train_one(
                &data,
                weights,
                &method.to_lowercase(),
                &policy,
                &train.config(&policy, seed),
                &dir,
            )?;
            let episodes = evaluate(
                &eval,
                || Task(kind).env(),
                || Box::new(Agent::new(ckpt.clone())) as Box<dyn Policy>,
                false,
            );
            let s = EvalSummary::of(&episodes);
            let np = normalised_proficiency(s.time_to_success, tts_worse, tts_better);
            println!(
                "{method} seed {seed}: SR {:.2}, TTS {}, NP {} (trained in {:.1}s)",
                s.success_rate,
                s.time_to_success.map_or("-".into(), |t| format!("{t:.0}")),
                np.map_or("-".into(), |v| format!("{v:.2}")),
                log.seconds
            );
            curves.push(LossCurve {
                method: method.into(),
                method_index: index,
                points: log.loss.clone(),
            });
            runs.push(Run {
                method: method.into(),
                seed,
                success_rate: s.success_rate,
                time_to_success: s.time_to_success,
                normalised_proficiency: np,
                train_seconds: log.seconds,
                final_loss: log.loss.last().map_or(f32::NAN, |l| l.1),
            });
        }
    }
    // 4. The table.
    let mut md = String::new();
    writeln!(
        md,
        "# gsr demo: {}, {} policy ({} rollouts per policy, {} seeds)\n",
        kind.name(),
        policy.kind(),
        rollouts,
        seeds
    )?;
    writeln!(
        md,
        "Training data: `worse_better20` ({} frames: all {demos} worse demos and {} better).",
        data.demos.frames(),
        (demos as f64 * 0.2).round()
    )?;
    writeln!(
        md,
        "Reference TTS (dataset means): worse {tts_worse:.0}, better {tts_better:.0} steps.\n"
    )?;
    writeln!(md, "| method | SR | NP |\n|---|---|---|")?;
    let (mut sr_bars, mut np_bars) = (Vec::new(), Vec::new());
    for method in ["BC", "IQL", "GSR"] {
        let mine: Vec<&Run> = runs.iter().filter(|r| r.method == method).collect();
        let sr: Vec<f64> = mine.iter().map(|r| r.success_rate).collect();
        // A seed without any success counts as NP 0 (no proficiency shown).
        let np: Vec<f64> = mine
            .iter()
            .map(|r| r.normalised_proficiency.unwrap_or(0.0))
            .collect();
        let ((sm, ss), (nm, ns)) = (mean_std(&sr), mean_std(&np));
        writeln!(md, "| {method} | {sm:.2} ± {ss:.2} | {nm:.2} ± {ns:.2} |")?;
        let bar = |value, error| Bar {
            label: method.into(),
            value,
            error,
        };
        sr_bars.push(bar(sm, ss));
        np_bars.push(bar(nm, ns));
    }
    let figures = [
        method_results("results.png", None, &sr_bars, &np_bars)?,
        loss_curves("loss.png", &curves)?,
    ];
    writeln!(
        md,
        "\n![SR and NP per method](results.png)\n\n![training loss](loss.png)"
    )?;
    for (title, rows) in [
        ("GSR", &by_operator),
        ("IQL (exp(beta A), clipped at 100)", &iql_by_operator),
    ] {
        writeln!(
            md,
            "\n{title} mean frame weight by operator:\n\n| operator | mean weight | frames < 0.1 |\n|---|---|---|"
        )?;
        for (op, mean, low) in rows {
            writeln!(md, "| {op} | {mean:.2} | {:.1}% |", 100.0 * low)?;
        }
    }
    writeln!(md, "\nTotal time {:.0}s.", t0.elapsed().as_secs_f64())?;
    for f in &figures {
        std::fs::write(args.out.join(&f.name), &f.png)?;
    }
    std::fs::write(args.out.join("results.md"), &md)?;
    std::fs::write(
        args.out.join("results.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "task": kind.name(), "runs": runs, "reference_tts": {"worse": tts_worse, "better": tts_better},
        }))?,
    )?;
    println!("\n{md}");
    println!("wrote {}", args.out.display());
    Ok(())
}
