//! `gsr demo`: the main job, end to end on a built-in task: generate worse
//! and better demos, run the Table I protocol (BC, IQL, GSR on
//! `worse_better20`), write the results, figures and the weights.

use std::fmt::Write as _;

use anyhow::{Context, Result, bail};
use gsr_pipeline::builtin::{ImageSpec, generate_dataset, reference_tts};
use gsr_pipeline::embed::EncoderSpec;
use gsr_pipeline::protocol::SubsetRun;
use gsr_pipeline::{Bars, DataSpec, Evaluation, FeatureSpec, Method, Protocol, WeightSource};
use gsr_report::analysis::method_bars;
use gsr_report::figures::{LossCurve, loss_curves, method_results};
use gsr_sim::{Skill, TaskKind};

use crate::args::DemoArgs;

use crate::output::say;

/// The training subset of the demo (the paper's hardest mix).
const SUBSET: &str = "worse_better20";

/// Runs the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    if args.out.exists() {
        bail!(
            "{}: already exists; choose a new output directory",
            args.out.display()
        );
    }
    let plan = DemoPlan::of(args)?;
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(args.out.join("checkpoints"))?;
    // 1. Demos: worse and better operators.
    let dataset = plan.protocol.data.path.clone();
    generate_dataset(
        plan.task,
        &[(Skill::Better, plan.demos), (Skill::Worse, plan.demos)],
        args.seed,
        false,
        plan.camera.as_ref(),
        &dataset,
    )?;
    // 2-3. Weights, training and evaluation of each method over the seeds.
    let mut protocol = plan.protocol;
    protocol.evaluation.reference = Some(reference_tts(&dataset)?);
    let mut run = protocol.run(&Bars::new())?;
    let subset = &run.subsets[0];
    let gsr = &subset
        .weights_of("GSR")
        .context("the demo's protocol has a GSR method")?
        .weights;
    gsr_data::weights::write_parquet(
        &args.out.join("gsr_weights.parquet"),
        gsr,
        &subset.data.ids,
        &gsr_data::weights::SidecarMeta {
            params: Some(plan.params),
            ..Default::default()
        },
    )?;
    // 4. The table, figures and results.
    run.results
        .notes
        .insert("seconds".into(), t0.elapsed().as_secs_f64().round().into());
    let md = markdown(&protocol, &run, plan.demos, t0.elapsed().as_secs_f64())?;
    write_results(&args.out, &protocol, &run, &md)?;
    say!("\n{md}");
    say!("wrote {}", args.out.display());
    Ok(())
}

/// What the demo's flags make: the task, the demos per operator, the
/// camera, the GSR parameters and the protocol (BC, IQL, GSR on
/// [`SUBSET`]; its evaluation's reference times are the dataset's, once
/// recorded).
struct DemoPlan {
    task: TaskKind,
    demos: usize,
    camera: Option<ImageSpec>,
    params: gsr_core::GsrParams,
    protocol: Protocol,
}

impl DemoPlan {
    /// The plan of the flags (`--quick` caps the sizes), checked.
    fn of(args: &DemoArgs) -> Result<Self> {
        let params = args.gsr.params();
        params.validate()?;
        let mut train = args.train.clone();
        let (demos, seeds, rollouts) = if args.quick {
            train.steps = train.steps.min(400);
            (args.demos.min(20), args.seeds.min(2), args.rollouts.min(20))
        } else {
            (args.demos, args.seeds, args.rollouts)
        };
        let mut iql = args.iql.config(args.seed);
        if args.quick {
            iql.steps = iql.steps.min(300);
        }
        let task: TaskKind = args.task.into();
        let (data, features, policy, camera) = inputs(args, task, &mut train)?;
        let protocol = Protocol {
            data,
            subsets: vec![SUBSET.into()],
            methods: vec![
                Method {
                    name: "BC".into(),
                    weights: WeightSource::None,
                },
                Method {
                    name: "IQL".into(),
                    weights: WeightSource::Iql {
                        params: iql,
                        features: features.clone(),
                    },
                },
                Method {
                    name: "GSR".into(),
                    weights: WeightSource::Gsr {
                        params: params.clone(),
                        features,
                    },
                },
            ],
            seeds: (0..seeds).collect(),
            train: train.config(&policy, 0),
            policy,
            evaluation: Evaluation {
                task: Some(task),
                rollouts,
                seed: 1_000 + args.seed,
                reference: None,
            },
            checkpoints: Some(args.out.join("checkpoints")),
            runs: None,
            baseline_only: Vec::new(),
        };
        Ok(Self {
            task,
            demos,
            camera,
            params,
            protocol,
        })
    }
}

/// The dataset, the features the weights see, the policy and the camera:
/// low-dim keys, or with --images the camera through the self-trained
/// encoder for the weights and the policy's vision (or --policy-encoder)
/// for the policy, whose default batch is then 64.
fn inputs(
    args: &DemoArgs,
    task: TaskKind,
    train: &mut crate::args::TrainLoopArgs,
) -> Result<(
    DataSpec,
    FeatureSpec,
    gsr_learn::PolicyConfig,
    Option<ImageSpec>,
)> {
    if args.vision.given() && args.images.is_none() {
        bail!("--backbone, --crop, --keypoints and --image-features need --images");
    }
    let frozen_encoder = args
        .policy_encoder
        .as_deref()
        .map(EncoderSpec::parse)
        .transpose()?;
    if frozen_encoder.is_some() && args.vision.given() {
        bail!(
            "--backbone, --crop, --keypoints and --image-features do not apply to --policy-encoder"
        );
    }
    let camera = args.images.map(ImageSpec::agentview);
    let mut policy = train.policy();
    let mut data = DataSpec::new(args.out.join("demos.hdf5"));
    let mut features = FeatureSpec::default();
    if let Some(spec) = &camera {
        let key = spec.cameras[0].image_key().to_string();
        data.obs_keys = Some(task.proprio_keys().iter().map(|k| k.to_string()).collect());
        data.image_keys = Some(vec![key.clone()]);
        features.encoder = Some(EncoderSpec::tcn());
        features.image_keys = Some(vec![key]);
        if frozen_encoder.is_none() {
            policy.vision = Some(args.vision.config());
            if train.batch_size.is_none() {
                train.batch_size = Some(64);
            }
        }
        data.frozen_encoder = frozen_encoder;
    }
    Ok((data, features, policy, camera))
}

/// Writes the figures (SR / NP per method, the loss curves), `results.md`
/// and `results.json` into `out`.
fn write_results(
    out: &std::path::Path,
    protocol: &Protocol,
    run: &gsr_pipeline::protocol::ProtocolRun,
    md: &str,
) -> Result<()> {
    let summary = run.results.summary(Some(SUBSET));
    let (sr_bars, np_bars) = method_bars(&summary);
    let curves: Vec<LossCurve> = run
        .curves
        .iter()
        .map(|c| LossCurve {
            method: c.method.clone(),
            method_index: protocol
                .methods
                .iter()
                .position(|m| m.name == c.method)
                .unwrap_or(0),
            points: c.points.clone(),
        })
        .collect();
    for f in [
        method_results("results.png", None, &sr_bars, &np_bars)?,
        loss_curves("loss.png", &curves)?,
    ] {
        gsr_atomic::write_bytes(&out.join(&f.name), &f.png)?;
    }
    gsr_atomic::write_bytes(&out.join("results.md"), md.as_bytes())?;
    gsr_atomic::write_bytes(&out.join("results.json"), run.results.to_json().as_bytes())?;
    Ok(())
}

/// Mean weight and share of frames below 0.1 of each operator's frames.
fn weight_by_operator(subset: &SubsetRun, weights: &[f32]) -> Vec<(String, f64, f64)> {
    let operators = subset.frame_operators();
    let mut rows = Vec::new();
    for skill in Skill::ALL {
        let ws: Vec<f64> = operators
            .iter()
            .zip(weights)
            .filter(|(op, _)| **op == Some(skill.name()))
            .map(|(_, &w)| w as f64)
            .collect();
        if !ws.is_empty() {
            let low = ws.iter().filter(|&&w| w < 0.1).count() as f64 / ws.len() as f64;
            rows.push((skill.name().to_string(), gsr_env::mean_sd(&ws).0, low));
        }
    }
    rows
}

/// The results page.
fn markdown(
    protocol: &Protocol,
    run: &gsr_pipeline::ProtocolRun,
    demos: usize,
    seconds: f64,
) -> Result<String> {
    let subset = &run.subsets[0];
    let e = &protocol.evaluation;
    let reference = e.reference.expect("the demo has a reference");
    let mut md = String::new();
    writeln!(
        md,
        "# gsr demo: {}, {} policy ({} rollouts per policy, {} seeds)\n",
        run.results.task,
        run.results.policy,
        e.rollouts,
        protocol.seeds.len()
    )?;
    if let Some(cameras) = &protocol.data.image_keys {
        let seen = match (&protocol.data.frozen_encoder, &protocol.policy.vision) {
            (Some(encoder), _) => format!("a frozen {} encoder", encoder.name()),
            (None, Some(vision)) => format!(
                "a {:?} backbone trained with the policy, crop {}",
                vision.backbone,
                vision
                    .crop
                    .map_or("side * 76 / 84".to_string(), |[h, w]| format!("{h}x{w}"))
            ),
            (None, None) => "no encoder".to_string(),
        };
        writeln!(
            md,
            "From pixels: the policies see {} (through {seen}) and {}; GSR and IQL weigh by the frames' self-trained (tcn) embeddings.\n",
            cameras.join(", "),
            protocol
                .data
                .obs_keys
                .as_deref()
                .unwrap_or_default()
                .join(", ")
        )?;
    }
    writeln!(
        md,
        "Training data: `{SUBSET}` ({} frames: all {demos} worse demos and {} better).",
        subset.data.demos.frames(),
        (demos as f64 * 0.2).round()
    )?;
    writeln!(
        md,
        "Reference TTS (dataset means): worse {:.0}, better {:.0} steps.\n",
        reference.worse, reference.better
    )?;
    md.push_str(&run.results.table(Some(SUBSET)));
    writeln!(
        md,
        "\n![SR and NP per method](results.png)\n\n![training loss](loss.png)"
    )?;
    for (title, method) in [("GSR", "GSR"), ("IQL (exp(beta A), clipped at 100)", "IQL")] {
        let Some(w) = subset.weights_of(method) else {
            continue;
        };
        writeln!(
            md,
            "\n{title} mean frame weight by operator:\n\n| operator | mean weight | frames < 0.1 |\n|---|---|---|"
        )?;
        for (op, mean, low) in weight_by_operator(subset, &w.weights) {
            writeln!(md, "| {op} | {mean:.2} | {:.1}% |", 100.0 * low)?;
        }
    }
    writeln!(md, "\nTotal time {seconds:.0}s.")?;
    Ok(md)
}
