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

#[test]
fn the_protocol_fills_the_results_schema() {
    let dir = tempfile::tempdir().unwrap();
    let data = maze(dir.path());
    let job = small_job(&data, WeightSource::None);
    let checkpoints = dir.path().join("checkpoints");
    std::fs::create_dir(&checkpoints).unwrap();
    let protocol = Protocol {
        data: DataSpec::new(&data),
        subsets: vec!["worse_better20".into(), "worse".into()],
        methods: vec![
            Method {
                name: "BC".into(),
                weights: WeightSource::None,
            },
            Method {
                name: "GSR".into(),
                weights: WeightSource::gsr(),
            },
        ],
        seeds: vec![0, 1],
        policy: job.policy.clone(),
        train: job.train.clone(),
        evaluation: Evaluation {
            task: Some(TaskKind::Maze),
            rollouts: 2,
            seed: 5,
            reference: Some(reference_tts(&data).unwrap()),
        },
        checkpoints: Some(checkpoints.clone()),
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
