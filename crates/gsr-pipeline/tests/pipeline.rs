//! The pipeline end to end on a small maze dataset: jobs are reproducible to
//! the byte, repeatable from the job a checkpoint stores, refused early when
//! they cannot run; evaluations refuse a checkpoint that does not fit the
//! task; the protocol fills the shared results schema.

use std::path::Path;

use gsr_env::{Results, Skill};
use gsr_learn::{Checkpoint, MlpConfig, PolicyConfig};
use gsr_pipeline::builtin::{generate_dataset, reference_tts};
use gsr_pipeline::{Actor, DataSpec, Evaluation, Method, Protocol, Quiet, TrainJob, WeightSource};
use gsr_sim::TaskKind;

fn maze(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("maze.hdf5");
    generate_dataset(
        TaskKind::Maze,
        &[(Skill::Better, 6), (Skill::Worse, 6)],
        1,
        false,
        None,
        &path,
    )
    .unwrap();
    path
}

fn small_job(data: &Path, weights: WeightSource) -> TrainJob {
    let mut job = TrainJob::new(
        DataSpec::new(data).with_filter_key("worse_better20"),
        weights,
        PolicyConfig::mlp(MlpConfig {
            hidden: 32,
            layers: 1,
        }),
    );
    job.train.steps = 40;
    job.train.batch_size = 32;
    job
}

fn bytes(dir: &Path) -> Vec<Vec<u8>> {
    ["model.safetensors", "config.json", "train_log.json"]
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap())
        .collect()
}

#[test]
fn a_job_gives_the_same_bytes_again_and_from_its_stored_copy() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let job = small_job(&data, WeightSource::gsr());
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    job.run(Some(&a), &Quiet).unwrap();
    job.run(Some(&b), &Quiet).unwrap();
    assert_eq!(
        bytes(&a),
        bytes(&b),
        "the same job, the same checkpoint bytes"
    );
    // The checkpoint stores its job; running that job (as TOML) repeats it.
    let stored = Checkpoint::load(&a).unwrap().config.job.unwrap();
    let again: TrainJob = serde_json::from_value(stored).unwrap();
    assert_eq!(again, job);
    let file = dir.path().join("job.toml");
    std::fs::write(&file, job.to_toml().unwrap()).unwrap();
    TrainJob::from_file(&file)
        .unwrap()
        .run(Some(&c), &Quiet)
        .unwrap();
    assert_eq!(bytes(&a), bytes(&c));
    // A different seed trains a different policy.
    let mut other = job.clone();
    other.train.seed = 7;
    let d = dir.path().join("d");
    other.run(Some(&d), &Quiet).unwrap();
    assert_ne!(bytes(&a)[0], bytes(&d)[0]);
}

#[test]
fn jobs_that_cannot_run_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let job = small_job(&data, WeightSource::None);
    let taken = dir.path().join("taken");
    std::fs::create_dir(&taken).unwrap();
    let err = job.run(Some(&taken), &Quiet).unwrap_err().to_string();
    assert!(err.contains("already exists"), "{err}");
    let orphan = dir.path().join("no/such/parent/ckpt");
    let err = job.run(Some(&orphan), &Quiet).unwrap_err().to_string();
    assert!(err.contains("not an existing directory"), "{err}");
    let mut bad = job.clone();
    bad.train.lr = f64::NAN;
    let err = bad.run(None, &Quiet).unwrap_err().to_string();
    assert!(err.contains("learning rate"), "{err}");
    let sidecar = small_job(
        &data,
        WeightSource::Sidecar {
            path: dir.path().join("w.npy"),
        },
    );
    assert!(
        sidecar
            .run(None, &Quiet)
            .unwrap_err()
            .to_string()
            .contains(".parquet")
    );
}

#[test]
fn evaluations_refuse_checkpoints_that_do_not_fit_the_task() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let trained = small_job(&data, WeightSource::None)
        .run(None, &Quiet)
        .unwrap();
    assert_eq!(trained.checkpoint.config.task.as_deref(), Some("maze"));
    let mut evaluation = Evaluation {
        task: None,
        rollouts: 3,
        seed: 0,
        reference: Some(reference_tts(&data).unwrap()),
    };
    let actor = Actor::Checkpoint(Box::new(trained.checkpoint.clone()));
    let scores = evaluation.run(&actor).unwrap();
    assert_eq!((scores.task, scores.summary.rollouts), ("maze", 3));
    evaluation.task = Some(TaskKind::PickPlace);
    let err = evaluation.run(&actor).unwrap_err().to_string();
    assert!(
        err.contains("cannot act in pick-place") && err.contains("no key"),
        "{err}"
    );
    // A checkpoint that names no task needs one.
    let mut anonymous = trained.checkpoint;
    anonymous.config.task = None;
    evaluation.task = None;
    let err = evaluation
        .run(&Actor::Checkpoint(Box::new(anonymous)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("records no built-in task"), "{err}");
}

/// A protocol on `worse_better20` of `data` with BC and one other method,
/// two seeds of [`small_job`]'s training, two maze rollouts each; keeps
/// neither checkpoints nor records.
fn bc_and(data: &Path, name: &str, weights: WeightSource) -> Protocol {
    let job = small_job(data, WeightSource::None);
    Protocol {
        data: DataSpec::new(data),
        subsets: vec!["worse_better20".into()],
        methods: vec![
            Method {
                name: "BC".into(),
                weights: WeightSource::None,
            },
            Method {
                name: name.into(),
                weights,
            },
        ],
        seeds: vec![0, 1],
        policy: job.policy,
        train: job.train,
        evaluation: Evaluation {
            task: Some(TaskKind::Maze),
            rollouts: 2,
            seed: 5,
            reference: Some(reference_tts(data).unwrap()),
        },
        checkpoints: None,
        runs: None,
        baseline_only: Vec::new(),
    }
}

#[test]
fn the_protocol_fills_the_results_schema() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let checkpoints = dir.path().join("checkpoints");
    std::fs::create_dir(&checkpoints).unwrap();
    let protocol = Protocol {
        subsets: vec!["worse_better20".into(), "worse".into()],
        checkpoints: Some(checkpoints.clone()),
        ..bc_and(&data, "GSR", WeightSource::gsr())
    };
    let run = protocol.run(&Quiet).unwrap();
    assert_eq!(run.results.runs.len(), 2 * 2 * 2);
    let text = run.results.to_json();
    assert_eq!(Results::from_json(&text).unwrap(), run.results);
    assert_eq!(run.results.summary(Some("worse")).len(), 2);
    // Each run's checkpoint is the job's own: the GSR seed-1 run on worse
    // equals a fresh run of that job.
    let stored = Checkpoint::load(&checkpoints.join("worse-gsr-1")).unwrap();
    let mut fresh_job = small_job(&data, WeightSource::gsr());
    fresh_job.data = fresh_job.data.with_filter_key("worse");
    fresh_job.train.seed = 1;
    let fresh = dir.path().join("fresh");
    fresh_job.run(Some(&fresh), &Quiet).unwrap();
    assert_eq!(
        stored.config.job,
        Checkpoint::load(&fresh).unwrap().config.job
    );
    assert_eq!(bytes(&checkpoints.join("worse-gsr-1")), bytes(&fresh));
}

fn gsr_with(alpha: f64, beta1: f64, beta2: f64) -> WeightSource {
    WeightSource::Gsr {
        params: gsr_core::GsrParams {
            alpha: gsr_core::Alpha::Value(alpha),
            beta1,
            beta2: beta2.into(),
            ..Default::default()
        },
        features: Default::default(),
    }
}

#[test]
fn shared_neighbour_searches_give_each_sources_own_weights() {
    use gsr_pipeline::weights::{frame_weights, frame_weights_shared};
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let spec = DataSpec::new(&data).with_filter_key("worse_better20");
    let train = gsr_pipeline::read_demos(&spec).unwrap();
    let mut other_stride = gsr_with(1.0, 2.0, 1.0);
    if let WeightSource::Gsr { params, .. } = &mut other_stride {
        params.stride = 3;
    }
    // Still frames need the frames' steps: sources without them have
    // their own search, and the thresholds share one.
    let with_still = |still| {
        let mut source = gsr_with(1.0, 2.0, 1.0);
        if let WeightSource::Gsr { params, .. } = &mut source {
            params.still = still;
        }
        source
    };
    let sources = [
        gsr_with(1.0, 2.0, 1.0),
        with_still(None),
        WeightSource::None,
        gsr_with(0.5, 0.5, 4.0),
        other_stride,
        with_still(Some(1.0)),
        gsr_with(1.5, 8.0, 0.25),
    ];
    let refs: Vec<&WeightSource> = sources.iter().collect();
    let shared = frame_weights_shared(&spec, &train, &refs, &Quiet).unwrap();
    for (source, w) in sources.iter().zip(&shared) {
        assert_eq!(
            w.weights,
            frame_weights(&spec, &train, source, &Quiet).unwrap()
        );
        assert_eq!(w.alpha_choice, None, "no source asked for alpha auto");
    }
    assert_ne!(
        shared[0].weights, shared[3].weights,
        "different settings, different weights"
    );
    assert_ne!(shared[0].weights, shared[1].weights, "still frames weigh 0");
}

#[test]
fn a_training_jobs_gsr_weights_are_the_weighing_jobs() {
    use gsr_pipeline::weigh::{Outputs, WeighJob};
    use gsr_pipeline::weights::frame_weights;
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let spec = DataSpec::new(&data).with_filter_key("worse_better20");
    let train = gsr_pipeline::read_demos(&spec).unwrap();
    for source in [gsr_with(0.5, 2.0, 1.0), gsr_with(1.0, 4.0, 2.0)] {
        let WeightSource::Gsr { params, features } = &source else {
            unreachable!()
        };
        let out = dir.path().join("w.npy");
        let job = WeighJob {
            features: features.clone(),
            params: params.clone(),
            outputs: Outputs {
                weights: Some(out.clone()),
                ..Outputs::default()
            },
            ..WeighJob::new(spec.clone())
        };
        let weighed = job.run(None, &Quiet).unwrap();
        let written: ndarray::Array1<f32> =
            ndarray_npy::ReadNpyExt::read_npy(std::fs::File::open(&out).unwrap()).unwrap();
        let trained = frame_weights(&spec, &train, &source, &Quiet).unwrap();
        assert_eq!(written.to_vec(), trained, "{params:?}");
        assert_eq!(weighed.output.frame_weights_f32(), trained);
    }
}

#[test]
fn an_automatic_alpha_in_a_shared_search_reports_its_choice_and_weighs_as_that_value() {
    use gsr_pipeline::weights::frame_weights_shared;
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let spec = DataSpec::new(&data).with_filter_key("worse_better20");
    let train = gsr_pipeline::read_demos(&spec).unwrap();
    let mut auto = gsr_with(1.0, 2.0, 1.0);
    if let WeightSource::Gsr { params, .. } = &mut auto {
        params.alpha = gsr_core::Alpha::Auto;
    }
    let shared = frame_weights_shared(&spec, &train, &[&auto], &Quiet).unwrap();
    let choice = shared[0]
        .alpha_choice
        .clone()
        .expect("alpha auto reports its choice");
    assert!(choice.curve.iter().any(|p| p.alpha == choice.alpha));
    let fixed = gsr_with(choice.alpha, 2.0, 1.0);
    let again = frame_weights_shared(&spec, &train, &[&fixed, &auto], &Quiet).unwrap();
    assert_eq!(
        again[0].weights, shared[0].weights,
        "auto weighs as the alpha it chose"
    );
    assert_eq!(again[1], shared[0]);
    assert_eq!(again[0].alpha_choice, None);
    // A trained checkpoint records the alpha the choice settled on.
    let ckpt = dir.path().join("auto");
    let trained = small_job(&data, auto).run(Some(&ckpt), &Quiet).unwrap();
    assert_eq!(trained.checkpoint.config.alpha_used, Some(choice.alpha));
    let saved = Checkpoint::load(&ckpt).unwrap();
    assert_eq!(saved.config.alpha_used, Some(choice.alpha));
    let plain = small_job(&data, fixed).run(None, &Quiet).unwrap();
    assert_eq!(plain.checkpoint.config.alpha_used, None);
}

#[test]
fn a_protocol_with_a_runs_directory_continues_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let (runs, checkpoints) = (dir.path().join("runs"), dir.path().join("checkpoints"));
    std::fs::create_dir(&runs).unwrap();
    std::fs::create_dir(&checkpoints).unwrap();
    let protocol = Protocol {
        checkpoints: Some(checkpoints.clone()),
        runs: Some(runs.clone()),
        ..bc_and(&data, "GSR b1=0.5", gsr_with(1.0, 0.5, 1.0))
    };
    let first = protocol.run(&Quiet).unwrap();
    let record = runs.join("worse_better20-gsr_b1_0.5-1.json");
    assert!(record.is_file() && checkpoints.join("worse_better20-gsr_b1_0.5-1").is_dir());
    // A run recorded before is read back, not trained again: a marked
    // record comes back as it is.
    let marked = runs.join("worse_better20-bc-0.json");
    let text = std::fs::read_to_string(&marked).unwrap();
    let sr = first.results.runs[0].success_rate;
    let marked_text = text.replacen(
        &format!("\"success_rate\": {sr:?}"),
        "\"success_rate\": 0.125",
        1,
    );
    assert_ne!(marked_text, text);
    std::fs::write(&marked, marked_text).unwrap();
    // A run killed before its record was written is done again (its
    // checkpoint directory may be there already).
    std::fs::remove_file(&record).unwrap();
    let again = protocol.run(&Quiet).unwrap();
    assert_eq!(again.results.runs[0].success_rate, 0.125);
    // Everything but the training time of the redone run is the same.
    let untimed = |runs: &[gsr_env::RunResult]| -> Vec<gsr_env::RunResult> {
        runs.iter()
            .map(|r| gsr_env::RunResult {
                train_seconds: None,
                ..r.clone()
            })
            .collect()
    };
    assert_eq!(
        untimed(&again.results.runs[1..]),
        untimed(&first.results.runs[1..])
    );
    assert_eq!(again.results.runs[1..3], first.results.runs[1..3]);
    assert!(record.is_file());
    // Other settings on the same directory are refused, naming the record.
    let mut changed = protocol.clone();
    changed.train.steps += 1;
    let Err(err) = changed.run(&Quiet) else {
        panic!("a changed protocol reused the runs directory")
    };
    let err = err.to_string();
    assert!(
        err.contains("worse_better20-bc-0.json") && err.contains("other settings"),
        "{err}"
    );
}

#[test]
fn the_self_trained_encoder_orders_frames_in_time() {
    use gsr_pipeline::embed::{EmbedJob, EncoderSpec, embed};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("maze.hdf5");
    generate_dataset(
        TaskKind::Maze,
        &[(Skill::Better, 4), (Skill::Worse, 4)],
        3,
        false,
        Some(&gsr_pipeline::builtin::ImageSpec::agentview(32)),
        &path,
    )
    .unwrap();
    let mut encoder = EncoderSpec::tcn();
    if let EncoderSpec::Tcn { train, .. } = &mut encoder {
        train.steps = 300;
    }
    let job = EmbedJob::new(&path, encoder);
    let a = embed(&job, None, &Quiet).unwrap();
    let b = embed(&job, None, &Quiet).unwrap();
    assert_eq!(a.features, b.features, "deterministic for a seed");
    assert_eq!(a.features.nrows() as i64, *a.episode_ends.last().unwrap());
    assert_eq!(a.provenance["encoder"]["kind"], "tcn");
    // Within each demo of the better operator (who heads straight for the
    // goal), embeddings of frames further apart in time lie further apart:
    // Spearman correlation of time separation and distance over frame pairs.
    let rho = |x: &ndarray::Array2<f32>, range: std::ops::Range<usize>| {
        let (mut gap, mut dist) = (Vec::new(), Vec::new());
        for i in range.clone().step_by(3) {
            for j in (i + 1..range.end).step_by(3) {
                gap.push((j - i) as f64 + 1e-9 * i as f64);
                let d: f32 = x
                    .row(i)
                    .iter()
                    .zip(x.row(j).iter())
                    .map(|(p, q)| (p - q).powi(2))
                    .sum();
                dist.push(d as f64);
            }
        }
        gsr_core::spearman(&gap, &dist)
    };
    let state = gsr_data::open::load(&gsr_data::open::LoadOptions {
        dataset: path.clone(),
        obs_keys: Some(vec!["pos".into()]),
        ..Default::default()
    })
    .unwrap();
    let gsr_data::FeatureArray::F64(pos) = state.features else {
        panic!("float64 features")
    };
    let pos = pos.mapv(|v| v as f32);
    let mut start = 0usize;
    let (mut pixels, mut states) = (Vec::new(), Vec::new());
    for &end in &a.episode_ends[..4] {
        let end = end as usize;
        pixels.push(rho(&a.features, start..end));
        states.push(rho(&pos, start..end));
        start = end;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&pixels) > 0.8,
        "Spearman of time gap and distance: pixels {pixels:?}, state {states:?}"
    );
    // The npz is what `gsr weight` reads.
    let npz = dir.path().join("f.npz");
    a.write(&npz).unwrap();
    let back = gsr_data::npz::read_npz(&npz).unwrap();
    assert_eq!(back.episode_ends, a.episode_ends);
    // Bad requests are refused by name.
    let err = embed(
        &EmbedJob {
            image_keys: Some(vec!["pos".into()]),
            ..job.clone()
        },
        None,
        &Quiet,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("'pos' is not an image key"), "{err}");
}

/// Four maze demos (2 better, 2 worse) with 16 px frames from `seed` in
/// `dir/maze.hdf5`, and the small ResNet-18 fixture as encoder at 32 px.
fn maze_frames_and_small_resnet(
    dir: &Path,
    seed: u64,
) -> (std::path::PathBuf, gsr_pipeline::embed::EncoderSpec) {
    use gsr_pipeline::embed::EncoderSpec;
    let path = dir.join("maze.hdf5");
    generate_dataset(
        TaskKind::Maze,
        &[(Skill::Better, 2), (Skill::Worse, 2)],
        seed,
        false,
        Some(&gsr_pipeline::builtin::ImageSpec::agentview(16)),
        &path,
    )
    .unwrap();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../gsr-learn/tests/fixtures/resnet18_w4.safetensors");
    let mut encoder = EncoderSpec::parse(&format!("resnet18={}", weights.display())).unwrap();
    if let EncoderSpec::Resnet { preprocess, .. } = &mut encoder {
        preprocess.resize = Some(32);
        preprocess.crop = Some(32);
    }
    (path, encoder)
}

#[test]
fn a_pretrained_encoder_and_the_adapter_embed_from_a_weights_file() {
    use gsr_learn::vision::contrastive::ContrastiveConfig;
    use gsr_pipeline::embed::{EmbedJob, EncoderSpec, embed};
    let dir = tempfile::tempdir().unwrap();
    let (path, encoder) = maze_frames_and_small_resnet(dir.path(), 4);
    let job = EmbedJob {
        adapter: Some(ContrastiveConfig {
            steps: 20,
            ..ContrastiveConfig::default()
        }),
        obs_keys: vec!["pos".into()],
        ..EmbedJob::new(&path, encoder)
    };
    let out = embed(&job, None, &Quiet).unwrap();
    assert_eq!(out.features.ncols(), 128 + 2, "adapter output, then pos");
    // The appended key is z-scored, then spread like an average embedding
    // column; with no normalisation it is as stored.
    let column_std = |c: usize| out.features.column(c).std(0.0);
    let spread = (0..128).map(column_std).sum::<f32>() / 128.0;
    for c in 128..130 {
        assert!(out.features.column(c).mean().unwrap().abs() < 1e-4);
        assert!((column_std(c) - spread).abs() < 1e-3 * spread, "{c}");
    }
    assert!((out.provenance["obs_scale"].as_f64().unwrap() as f32 - spread).abs() < 1e-5);
    let stored = embed(
        &EmbedJob {
            obs_norm: gsr_data::FeatureNorm::None,
            ..job.clone()
        },
        None,
        &Quiet,
    )
    .unwrap();
    assert_eq!(
        stored.features.slice(ndarray::s![.., ..128]),
        out.features.slice(ndarray::s![.., ..128])
    );
    let pos = gsr_data::open::load(&gsr_data::open::LoadOptions {
        dataset: path.clone(),
        obs_keys: Some(vec!["pos".into()]),
        feature_norm: Some(gsr_data::FeatureNorm::None),
        ..Default::default()
    })
    .unwrap();
    let gsr_data::FeatureArray::F64(pos) = pos.features else {
        panic!("float64 features")
    };
    assert_eq!(
        stored.features.slice(ndarray::s![.., 128..]),
        pos.mapv(|v| v as f32)
    );
    assert!(stored.provenance["obs_scale"].is_null());
    assert_eq!(out.provenance["encoder"]["layout"], "torchvision");
    assert_eq!(
        out.provenance["encoder"]["sha256"].as_str().unwrap().len(),
        64
    );
    let err = EncoderSpec::parse("resnet18").unwrap_err().to_string();
    assert!(err.contains("resnet18=PATH"), "{err}");
    let missing = EmbedJob::new(&path, EncoderSpec::parse("resnet=/no/such.pt").unwrap());
    assert!(embed(&missing, None, &Quiet).is_err());
}

/// With `vertex_stride`, a pretrained encoder embeds the GSR vertices only:
/// the vertex rows are the full embedding's, every other frame copies the
/// vertex that owns it, and the GSR weights at that stride are the same. The
/// parallel batches give the same features on 1 and 2 threads.
#[test]
fn vertex_only_embedding_gives_the_same_weights_on_any_thread_count() {
    use gsr_core::{Episodes, Features, GsrParams, NoProgress, Vertices, compute_weights};
    use gsr_pipeline::embed::{EmbedJob, embed};
    let dir = tempfile::tempdir().unwrap();
    let (path, encoder) = maze_frames_and_small_resnet(dir.path(), 5);
    let on = |threads: usize, job: &EmbedJob| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| embed(job, None, &Quiet).unwrap())
    };
    let every = EmbedJob {
        batch_size: 7,
        ..EmbedJob::new(&path, encoder)
    };
    let stride = 3;
    let vertices_only = EmbedJob {
        vertex_stride: Some(stride),
        ..every.clone()
    };
    let full = on(2, &every);
    assert_eq!(
        full.features,
        on(1, &every).features,
        "threads change nothing"
    );
    let sparse = on(2, &vertices_only);
    assert_eq!(sparse.features, on(1, &vertices_only).features);
    let frames = full.features.nrows();
    let episodes = Episodes::new(&full.episode_ends, frames, Some(&full.success)).unwrap();
    let vertices = Vertices::new(&episodes, stride);
    assert_eq!(
        sparse.provenance["frames_embedded"].as_u64(),
        Some(vertices.len() as u64)
    );
    assert!(vertices.len() * 2 < frames);
    for (v, &f) in vertices.frame.iter().enumerate() {
        assert_eq!(sparse.features.row(f), full.features.row(f), "vertex {v}");
        let owned_until = vertices
            .frame
            .get(v + 1)
            .copied()
            .filter(|_| !vertices.is_last(v));
        for t in f + 1..owned_until.unwrap_or(f + 1) {
            assert_eq!(sparse.features.row(t), full.features.row(f), "frame {t}");
        }
    }
    assert_ne!(sparse.features, full.features);
    let params = GsrParams {
        stride,
        ..GsrParams::default()
    };
    let weigh = |x: &ndarray::Array2<f32>| {
        compute_weights(Features::F32(x.view()), &episodes, &params, &NoProgress)
            .unwrap()
            .frame_weights
    };
    assert_eq!(weigh(&sparse.features), weigh(&full.features));
}

#[test]
fn an_image_policy_trains_from_a_dataset_and_acts_from_rendered_frames() {
    use gsr_learn::Agent;
    use gsr_learn::policies::images::{Backbone, VisionConfig};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("maze16.hdf5");
    generate_dataset(
        TaskKind::Maze,
        &[(Skill::Better, 3), (Skill::Worse, 3)],
        1,
        false,
        Some(&gsr_pipeline::builtin::ImageSpec::agentview(16)),
        &data,
    )
    .unwrap();
    let mut job = small_job(&data, WeightSource::None);
    job.data.obs_keys = Some(vec!["vel".into()]);
    job.data.image_keys = Some(vec!["agentview_image".into()]);
    // The cameras need encoder settings, and encoder settings need cameras.
    assert!(
        job.validate()
            .unwrap_err()
            .to_string()
            .contains("no policy.vision")
    );
    job.policy.vision = Some(VisionConfig {
        backbone: Backbone::Patches {
            patch: 2,
            channels: vec![8, 8],
        },
        keypoints: 4,
        feature_dim: 8,
        ..VisionConfig::default()
    });
    let trained = job.run(None, &Quiet).unwrap();
    let config = &trained.checkpoint.config;
    assert_eq!(config.image_keys.len(), 1);
    assert_eq!(config.image_keys[0].height, 16);
    assert_eq!(config.policy.vision.as_ref().unwrap().crop, Some([14, 14]));
    // Scored on the task, which renders the frames the policy sees.
    let evaluation = Evaluation {
        task: None,
        rollouts: 2,
        seed: 0,
        reference: None,
    };
    let actor = Actor::Checkpoint(Box::new(trained.checkpoint.clone()));
    assert_eq!(evaluation.run(&actor).unwrap().summary.rollouts, 2);
    // A rollout's recorded observations, frames included, replayed through
    // the flat entry point (the one the Python module uses) give the same actions.
    let mut env = gsr_sim::Task(TaskKind::Maze).env();
    let mut agent = Agent::new(trained.checkpoint.clone());
    let episode = gsr_sim::rollout(&mut env, &mut agent, 5, true);
    assert!(
        episode.observations[0]
            .try_image("agentview_image")
            .is_some()
    );
    let mut replay = Agent::new(trained.checkpoint);
    gsr_env::Policy::reset(&mut replay, 5);
    for (obs, action) in episode.observations.iter().zip(&episode.actions) {
        let x = obs.get("vel").to_vec();
        let frame = obs.try_image("agentview_image").unwrap();
        let act = replay.act_flat(x, &[frame]).unwrap();
        assert_eq!(&gsr_env::clip_action(&act), action);
    }
    // Cameras the dataset does not have are refused by name.
    job.data.image_keys = Some(vec!["wrist_image".into()]);
    let err = job.run(None, &Quiet).unwrap_err().to_string();
    assert!(err.contains("'wrist_image' is not an image key"), "{err}");
}

/// A successful six-frame demo of one low-dim key (`robot0_eef_pos`, frame
/// `t` at `t + shift + column`) with `actions` and no step labels.
fn six_frame_demo(actions: ndarray::Array2<f32>, shift: usize) -> gsr_data::robomimic::DemoRecord {
    gsr_data::robomimic::DemoRecord {
        obs: vec![(
            "robot0_eef_pos".into(),
            ndarray::Array2::from_shape_fn((6, 3), |(t, j)| (t + shift + j) as f32),
        )],
        images: vec![],
        rewards: vec![0.0; 6],
        dones: vec![0; 6],
        actions,
        success: true,
        operator: "better".into(),
        seed: 0,
        step_labels: None,
        final_obs: None,
    }
}

#[test]
fn actions_training_cannot_use_are_named_by_file_episode_frame_and_value() {
    use gsr_data::robomimic::write_robomimic;
    use ndarray::Array2;
    let dir = tempfile::tempdir().unwrap();
    let demo = |actions: Array2<f32>| six_frame_demo(actions, 0);
    let fine = || Array2::from_elem((6, 2), 0.5f32);
    let mut nan = fine();
    nan[[3, 1]] = f32::NAN;
    for (name, second, needle) in [
        ("nan.hdf5", nan, "demo_1 frame 3: action value 1 is NaN"),
        (
            "narrow.hdf5",
            Array2::from_elem((6, 1), 0.5f32),
            "demo_1 has actions of 1 values, episode demo_0 of 2",
        ),
    ] {
        let path = dir.path().join(name);
        write_robomimic(&path, &[demo(fine()), demo(second)], &[], "{}").unwrap();
        let err = match gsr_pipeline::read_demos(&DataSpec::new(&path)) {
            Ok(_) => panic!("{name} was read"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains(name) && err.contains(needle), "{err}");
    }
}

/// Weights from the operators' step labels: 0 (or the `waste` weight) on
/// exactly the steps the operators recorded as waste and on every frame of a
/// failed episode, 1 on every other, in training-frame order; a waste weight
/// outside 0..=1 and a dataset without labels are refused by name.
#[test]
fn label_weights_take_out_exactly_the_recorded_waste() {
    use gsr_data::robomimic::write_robomimic;
    use gsr_pipeline::weights::frame_weights;
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let spec = DataSpec::new(&data).with_filter_key("worse_better20");
    let train = gsr_pipeline::read_demos(&spec).unwrap();
    let labels = train.labels.clone().expect("gsr gen records step labels");
    let wasted = labels.iter().filter(|l| l.is_waste()).count();
    assert!(
        wasted > 0 && wasted < labels.len(),
        "{wasted} of {}",
        labels.len()
    );
    for waste in [0.0f32, 0.25] {
        let w = frame_weights(&spec, &train, &WeightSource::Labels { waste }, &Quiet).unwrap();
        assert_eq!(w.len(), train.demos.frames());
        for (i, (w, l)) in w.iter().zip(&labels).enumerate() {
            assert_eq!(
                *w,
                if l.is_waste() { waste } else { 1.0 },
                "frame {i}: {l:?}"
            );
        }
    }
    // The worse operator's demos hold the waste: their mean weight is lower.
    let w = frame_weights(&spec, &train, &WeightSource::Labels { waste: 0.0 }, &Quiet).unwrap();
    let mean_of = |skill: &str| {
        let (mut sum, mut n, mut at) = (0.0f64, 0usize, 0usize);
        for (e, (obs, _)) in train.demos.episodes.iter().enumerate() {
            if train.operators[e].as_deref() == Some(skill) {
                sum += w[at..at + obs.len()]
                    .iter()
                    .map(|&x| f64::from(x))
                    .sum::<f64>();
                n += obs.len();
            }
            at += obs.len();
        }
        sum / n as f64
    };
    assert!(mean_of("worse") < mean_of("better"));
    // A failed episode never reaches the goal: every frame of it is waste.
    let failing = dir.path().join("pp.hdf5");
    generate_dataset(
        TaskKind::PickPlace,
        &[(Skill::Better, 3), (Skill::Worse, 8)],
        2,
        true,
        None,
        &failing,
    )
    .unwrap();
    let spec = DataSpec::new(&failing);
    let train = gsr_pipeline::read_demos(&spec).unwrap();
    assert!(
        train.success.contains(&false),
        "the worse operator failed once"
    );
    let labels = train.labels.clone().unwrap();
    let w = frame_weights(&spec, &train, &WeightSource::Labels { waste: 0.0 }, &Quiet).unwrap();
    let mut at = 0;
    for ((obs, _), &success) in train.demos.episodes.iter().zip(&train.success) {
        for f in at..at + obs.len() {
            let expected = if success && !labels[f].is_waste() {
                1.0
            } else {
                0.0
            };
            assert_eq!(w[f], expected, "frame {f}, success {success}");
        }
        at += obs.len();
    }
    let err = small_job(&data, WeightSource::Labels { waste: 1.5 })
        .run(None, &Quiet)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("weights.waste") && err.contains("1.5"),
        "{err}"
    );
    let unlabelled = dir.path().join("unlabelled.hdf5");
    let demo = |shift| six_frame_demo(ndarray::Array2::from_elem((6, 2), 0.5f32), shift);
    write_robomimic(&unlabelled, &[demo(0), demo(3)], &[], "{}").unwrap();
    let mut job = small_job(&unlabelled, WeightSource::Labels { waste: 0.0 });
    job.data.filter_key = None;
    let err = job.run(None, &Quiet).unwrap_err().to_string();
    assert!(
        err.contains("unlabelled.hdf5") && err.contains("step labels"),
        "{err}"
    );
}

/// A policy behind a frozen encoder: every frame is embedded once, exactly
/// as `gsr embed` embeds it, after the low-dim keys; the checkpoint acts
/// from rendered frames; settings that do not go together are refused.
#[test]
fn a_frozen_encoder_policy_sees_what_gsr_embed_sees_and_acts_from_renders() {
    use gsr_pipeline::embed::{EmbedJob, embed};
    let dir = tempfile::tempdir().unwrap();
    let (path, encoder) = maze_frames_and_small_resnet(dir.path(), 6);
    let mut spec = DataSpec::new(&path);
    spec.obs_keys = Some(vec!["vel".into()]);
    spec.image_keys = Some(vec!["agentview_image".into()]);
    spec.frozen_encoder = Some(encoder.clone());
    let data = gsr_pipeline::read_demos(&spec).unwrap();
    assert!(data.demos.cameras.is_empty(), "no frames are kept");
    let embedded = embed(
        &EmbedJob {
            image_keys: spec.image_keys.clone(),
            ..EmbedJob::new(&path, encoder.clone())
        },
        None,
        &Quiet,
    )
    .unwrap();
    let dim = embedded.features.ncols();
    let rows: Vec<&Vec<f32>> = data.demos.episodes.iter().flat_map(|e| &e.0).collect();
    assert_eq!(rows.len(), embedded.features.nrows());
    for (row, want) in rows.iter().zip(embedded.features.rows()) {
        assert_eq!(row.len(), 2 + dim);
        assert_eq!(row[2..], want.to_vec()[..]);
    }
    let mut job = TrainJob::new(
        spec.clone(),
        WeightSource::None,
        PolicyConfig::mlp(MlpConfig {
            hidden: 16,
            layers: 1,
        }),
    );
    job.train.steps = 20;
    job.train.batch_size = 16;
    let out = dir.path().join("ckpt");
    job.run(Some(&out), &Quiet).unwrap();
    let checkpoint = Checkpoint::load(&out).unwrap();
    assert_eq!(checkpoint.config.obs_dim, 2 + dim);
    assert_eq!(checkpoint.config.frozen[0].key, "agentview_image");
    let scores = Evaluation {
        task: None,
        rollouts: 2,
        seed: 0,
        reference: None,
    }
    .run(&Actor::Checkpoint(Box::new(checkpoint)))
    .unwrap();
    assert_eq!((scores.task, scores.summary.rollouts), ("maze", 2));
    // A self-trained encoder, trained on the frames first, embeds a frame
    // alone as it embedded it among the training batches.
    spec.frozen_encoder = Some(gsr_pipeline::embed::EncoderSpec::Tcn {
        net: Default::default(),
        train: gsr_learn::vision::contrastive::ContrastiveConfig {
            steps: 10,
            batch_size: 8,
            ..Default::default()
        },
    });
    let tcn = gsr_pipeline::read_demos(&spec).unwrap();
    let frozen = tcn.frozen.as_ref().unwrap();
    let source = gsr_data::robomimic::Robomimic::open(&path).unwrap();
    let frames =
        gsr_data::DatasetSource::read_images(&source, "agentview_image", 1, &[0, 5, 9]).unwrap();
    let device = gsr_learn::device::compute_device();
    for (i, f) in [0, 5, 9].into_iter().enumerate() {
        let frame = frames.slice(ndarray::s![i, .., .., ..]);
        let one = frozen
            .embed_one(&[frame.as_slice().unwrap()], &device)
            .unwrap();
        assert_eq!(one[..], tcn.demos.episodes[1].0[f][2..]);
    }
    // The encoder needs cameras, and the policy sees them one way.
    let mut blind = job.clone();
    blind.data.image_keys = None;
    let err = blind.validate().unwrap_err().to_string();
    assert!(err.contains("needs the cameras to embed"), "{err}");
    let mut both = job.clone();
    both.policy.vision = Some(Default::default());
    let err = both.validate().unwrap_err().to_string();
    assert!(err.contains("not both"), "{err}");
}
