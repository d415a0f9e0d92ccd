//! `gsr train`: weighted behaviour cloning from a dataset.

use std::path::Path;

use anyhow::{Context, Result, bail};
use gsr_core::{GsrParams, compute_weights};
use gsr_data::dataset::FrameIds;
use gsr_data::features::select_keys;
use gsr_learn::normalize::MinMax;
use gsr_learn::{Checkpoint, DemoSet, PolicyConfig, Provenance, TrainConfig, TrainLog};
use indicatif::{ProgressBar, ProgressStyle};

use gsr_data::open::Opened;

use super::load;
use crate::args::{DatasetArgs, TrainArgs, WeightsArg};
use crate::progress::CliProgress;

/// Demonstrations read for training, with the identities of their frames.
pub struct TrainData {
    /// Observations (selected keys, concatenated) and actions per episode.
    pub demos: DemoSet,
    /// Sidecar identities of every frame, in the same order.
    pub ids: FrameIds,
    /// The observation keys, in concatenation order.
    pub obs_keys: Vec<String>,
    /// The built-in task the demos come from (`gsr gen` files).
    pub task: Option<String>,
    /// How the dataset was opened (for GSR weights).
    pub args: DatasetArgs,
}

/// Reads the demos of `args` (raw values: the policy normalises them itself).
pub fn read_demos(args: &DatasetArgs) -> Result<TrainData> {
    let loaded = load(args)?;
    let Some(source) = loaded.opened.source() else {
        bail!(
            "{}: training needs observations and actions; an .npz holds features only",
            args.dataset.display()
        );
    };
    let keys = select_keys(source.path(), source.obs_keys(), args.obs_keys.as_deref())?;
    let mut demos = DemoSet::default();
    for &e in &loaded.episode_ids {
        let blocks: Vec<_> = keys
            .iter()
            .map(|k| source.read_obs(&k.name, e))
            .collect::<Result<_, _>>()?;
        let actions = source.read_actions(e)?;
        let frames = actions.nrows();
        let obs = (0..frames)
            .map(|t| {
                blocks
                    .iter()
                    .flat_map(|b| b.row(t).iter().map(|&v| v as f32).collect::<Vec<_>>())
                    .collect()
            })
            .collect();
        let act = (0..frames)
            .map(|t| actions.row(t).iter().map(|&v| v as f32).collect())
            .collect();
        demos.episodes.push((obs, act));
    }
    demos.validate()?;
    let task = match &loaded.opened {
        Opened::Robomimic(r) => r
            .env_args
            .as_deref()
            .and_then(|a| serde_json::from_str::<serde_json::Value>(a).ok())
            .filter(|v| v["type"] == "gsr-sim")
            .and_then(|v| v["env_name"].as_str().map(str::to_string)),
        _ => None,
    };
    Ok(TrainData {
        demos,
        ids: loaded.frame_ids,
        obs_keys: keys.into_iter().map(|k| k.name).collect(),
        task,
        args: args.clone(),
    })
}

/// Per-frame weights for `data`: 1, GSR or IQL (both on the dataset's default
/// features), or a sidecar file matched by `(episode_index, frame_index)`.
pub fn frame_weights(
    data: &TrainData,
    weights: &WeightsArg,
    gsr: &GsrParams,
    iql: &gsr_learn::iql::IqlConfig,
) -> Result<Vec<f32>> {
    let features = || {
        load(&DatasetArgs {
            obs_keys: None,
            feature_norm: None,
            ..data.args.clone()
        })
    };
    Ok(match weights {
        WeightsArg::None => vec![1.0; data.demos.frames()],
        WeightsArg::Gsr => {
            let loaded = features()?;
            let out = compute_weights(
                loaded.features.view(),
                &loaded.episodes,
                gsr,
                &CliProgress::new(),
            )?;
            out.frame_weights_f32()
        }
        WeightsArg::Iql => {
            let loaded = features()?;
            let x = loaded.features.view();
            let cols = x.dim();
            let row = |f: usize| -> Vec<f32> {
                match &loaded.features {
                    gsr_data::FeatureArray::F32(a) => a.row(f).to_vec(),
                    gsr_data::FeatureArray::F64(a) => a.row(f).iter().map(|&v| v as f32).collect(),
                }
            };
            let rows = || data.demos.episodes.iter();
            let act_norm = MinMax::fit(
                rows().flat_map(|e| e.1.iter().map(Vec::as_slice)),
                data.demos.action_dim(),
            );
            let episodes: Vec<_> = rows()
                .enumerate()
                .map(|(e, (_, act))| {
                    let obs: Vec<Vec<f32>> = loaded.episodes.frame_range(e).map(row).collect();
                    let act = act
                        .iter()
                        .map(|a| {
                            let mut a = a.clone();
                            act_norm.apply(&mut a);
                            a
                        })
                        .collect();
                    (obs, act, loaded.episodes.success(e))
                })
                .collect();
            debug_assert!(episodes.iter().all(|e| e.0[0].len() == cols));
            let t = gsr_learn::iql::Transitions::new(&episodes);
            let (w, (v_loss, q_loss)) = gsr_learn::iql::iql_weights(&t, iql)?;
            tracing::info!(v_loss, q_loss, "IQL critics trained");
            w
        }
        WeightsArg::File(path) => {
            let table = gsr_data::weights::read_parquet(path)?;
            data.ids
                .episode_index
                .iter()
                .zip(&data.ids.frame_index)
                .map(|(&e, &f)| {
                    table.get(&(e, f)).copied().with_context(|| {
                        format!("{}: no weight for episode {e} frame {f}", path.display())
                    })
                })
                .collect::<Result<_>>()?
        }
    })
}

/// Trains one policy (with a progress bar) and writes its checkpoint to `out`.
pub fn train_one(
    data: &TrainData,
    weights: &[f32],
    label: &str,
    policy: &PolicyConfig,
    config: &TrainConfig,
    out: &Path,
) -> Result<(Checkpoint, TrainLog)> {
    let bar = ProgressBar::new(config.steps as u64)
        .with_message(format!("train {label} ({})", policy.kind()));
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>24} [{bar:40}] {pos}/{len} loss {prefix} {elapsed}/{duration}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let about = Provenance {
        obs_keys: data.obs_keys.clone(),
        weights: label.to_string(),
        task: data.task.clone(),
    };
    let (checkpoint, log) =
        Checkpoint::train(&data.demos, weights, policy, config, about, |_, loss| {
            bar.inc(1);
            bar.set_prefix(format!("{loss:.4}"));
        })?;
    bar.finish_and_clear();
    checkpoint.save(out, &log)?;
    Ok((checkpoint, log))
}

/// Runs `gsr train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    let params = args.gsr.params();
    params.validate()?;
    let policy = args.train.policy();
    policy.validate().map_err(anyhow::Error::msg)?;
    let data = read_demos(&DatasetArgs {
        dataset: args.dataset.clone(),
        format: None,
        obs_keys: args.obs_keys.clone(),
        feature_norm: None,
        keep_quat_sign: false,
        filter_key: args.filter_key.clone(),
    })?;
    let weights = frame_weights(&data, &args.weights, &params, &args.iql.config(args.seed))?;
    let label = match &args.weights {
        WeightsArg::None => "none".to_string(),
        WeightsArg::Gsr => "gsr".to_string(),
        WeightsArg::Iql => "iql".to_string(),
        WeightsArg::File(p) => p.display().to_string(),
    };
    let config = args.train.config(&policy, args.seed);
    let (_, log) = train_one(&data, &weights, &label, &policy, &config, &args.out)?;
    let last = log.loss.last().map_or(f32::NAN, |l| l.1);
    println!(
        "trained {} ({} frames, {} episodes, weights {label}) for {} steps in {:.1}s, final loss {last:.4}; wrote {}",
        policy.kind(),
        data.demos.frames(),
        data.demos.episodes.len(),
        config.steps,
        log.seconds,
        args.out.display()
    );
    Ok(())
}
