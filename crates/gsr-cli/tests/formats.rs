//! `gsr weight` and `gsr train` on datasets written by the libraries users
//! have (h5py, pyarrow, zarr): the committed fixtures of
//! `crates/gsr-data/tests/fixtures` (made once by its `make_fixtures.py`),
//! against the same data as `.npz`. No Python runs at test time; the pytest
//! suite re-checks the readers against files its writers make fresh.

mod common;
use common::{gsr, ok};

use std::fs::File;
use std::path::{Path, PathBuf};

/// The committed fixtures.
fn datasets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../gsr-data/tests/fixtures")
}

fn ds(name: &str) -> String {
    datasets().join(name).to_str().unwrap().to_string()
}

/// Runs `gsr weight` with `extra` flags into a fresh `.npy` and returns its bytes.
fn weights(input: &str, extra: &[&str]) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npy");
    let mut args = vec!["weight", input, "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let res = gsr(&args);
    assert!(
        res.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    std::fs::read(out).unwrap()
}

fn read_f32_npy(bytes: &[u8]) -> Vec<f32> {
    use ndarray_npy::ReadNpyExt;
    ndarray::Array1::<f32>::read_npy(bytes).unwrap().to_vec()
}

fn fails(args: &[&str], needle: &str) {
    let res = gsr(args);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{args:?}: {err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn robomimic_matches_the_same_features_as_npz() {
    let raw = weights(&ds("robomimic.hdf5"), &["--feature-norm", "none"]);
    assert_eq!(
        raw,
        weights(&ds("robomimic_raw.npz"), &[]),
        "demo order, keys and values"
    );
    // z-scoring in Rust vs numpy differs in the last bits only.
    let z = read_f32_npy(&weights(&ds("robomimic.hdf5"), &[]));
    let zn = read_f32_npy(&weights(&ds("robomimic_zscore.npz"), &[]));
    for (a, b) in z.iter().zip(&zn) {
        assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn quaternion_sign_flips_are_undone() {
    let plain = weights(&ds("robomimic.hdf5"), &[]);
    assert_eq!(weights(&ds("robomimic_flipped.hdf5"), &[]), plain);
    assert_ne!(
        weights(&ds("robomimic_flipped.hdf5"), &["--keep-quat-sign"]),
        plain,
        "without canonicalisation the flips must change the graph"
    );
}

#[test]
fn filter_key_selects_demos_and_sidecar_keeps_their_identities() {
    use arrow_array::cast::AsArray;
    use arrow_array::types::Int64Type;
    let odd = weights(
        &ds("robomimic.hdf5"),
        &["--feature-norm", "none", "--filter-key", "odd"],
    );
    assert_eq!(odd, weights(&ds("robomimic_odd_raw.npz"), &[]));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.parquet");
    let res = gsr(&[
        "weight",
        &ds("robomimic.hdf5"),
        "--filter-key",
        "odd",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(res.status.success());
    let file = std::fs::File::open(&out).unwrap();
    let batch = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let col = |n: &str| {
        batch
            .column_by_name(n)
            .unwrap()
            .as_primitive::<Int64Type>()
            .values()
            .to_vec()
    };
    let mut eps = col("episode_index");
    eps.dedup();
    // The fixture's demos are demo_0, demo_5, ..., demo_35; the odd ones are
    // the 2nd, 4th, ... by number, and `episode_index` is the demo's number.
    assert_eq!(eps, vec![5, 15, 25, 35], "episode indices are demo numbers");
    // Frame 0 of demo_5 is global frame 23 (demo_0 has 23 frames).
    assert_eq!(col("index")[0], 23);
    fails(
        &[
            "weight",
            &ds("robomimic.hdf5"),
            "--filter-key",
            "best",
            "--out",
            "no-such-dir/never.npy",
        ],
        "no filter key 'best' under mask/ (available: first_half, odd)",
    );
}

#[test]
fn lerobot_v21_and_v30_match_npz() {
    let want = weights(&ds("lerobot_raw.npz"), &[]);
    assert_eq!(
        weights(&ds("lerobot_v2.1"), &["--feature-norm", "none"]),
        want
    );
    assert_eq!(
        weights(&ds("lerobot_v3.0"), &["--feature-norm", "none"]),
        want
    );
}

#[test]
fn zarr_replay_buffer_matches_npz() {
    assert_eq!(
        weights(&ds("replay.zarr"), &["--feature-norm", "none"]),
        weights(&ds("zarr_raw.npz"), &[])
    );
}

#[test]
fn image_keys_are_refused_by_name() {
    fails(
        &[
            "weight",
            &ds("robomimic.hdf5"),
            "--obs-keys",
            "agentview_image",
            "--out",
            "no-such-dir/never.npy",
        ],
        "key 'agentview_image' holds camera images",
    );
    fails(
        &[
            "weight",
            &ds("replay.zarr"),
            "--obs-keys",
            "img,state",
            "--out",
            "no-such-dir/never.npy",
        ],
        "key 'img' holds camera images",
    );
    fails(
        &[
            "weight",
            &ds("robomimic.hdf5"),
            "--obs-keys",
            "nope",
            "--out",
            "no-such-dir/never.npy",
        ],
        "no observation key 'nope' (available: agentview_image, object_quat",
    );
}

#[test]
fn robomimic_copy_carries_weights_and_input_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let input = ds("robomimic.hdf5");
    let before = std::fs::read(&input).unwrap();
    let copy = dir.path().join("copy.hdf5");
    let npy = dir.path().join("w.npy");
    ok(&[
        "weight",
        &input,
        "--out",
        npy.to_str().unwrap(),
        "--write-copy",
        copy.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(&input).unwrap(),
        before,
        "input must not change"
    );
    // The copy reads as the same dataset (the weights are no observation key).
    assert_eq!(
        weights(copy.to_str().unwrap(), &[]),
        std::fs::read(&npy).unwrap()
    );
    fails(
        &[
            "weight",
            &input,
            "--out",
            npy.to_str().unwrap(),
            "--write-copy",
            &input,
        ],
        "is an input of this command",
    );
}

/// The column names of every data file of the LeRobot directory `root`.
fn lerobot_columns(root: &Path) -> Vec<Vec<String>> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let mut files = Vec::new();
    let mut pending = vec![root.join("data")];
    while let Some(dir) = pending.pop() {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                pending.push(path);
            } else if path.extension().is_some_and(|e| e == "parquet") {
                files.push(path);
            }
        }
    }
    files
        .iter()
        .map(|f| {
            let reader = SerializedFileReader::new(File::open(f).unwrap()).unwrap();
            let schema = reader.metadata().file_metadata().schema_descr();
            schema
                .columns()
                .iter()
                .map(|c| c.name().to_string())
                .collect()
        })
        .collect()
}

#[test]
fn a_lerobot_copy_has_one_weight_column_that_never_feeds_back() {
    let dir = tempfile::tempdir().unwrap();
    let (copy, again) = (dir.path().join("copy"), dir.path().join("again"));
    let side = dir.path().join("w.parquet");
    let original = ds("lerobot_v3.0");
    ok(&[
        "weight",
        &original,
        "--out",
        side.to_str().unwrap(),
        "--write-copy",
        copy.to_str().unwrap(),
    ]);
    // The copy weighs as the original: its `weight` column is no feature.
    assert_eq!(
        weights(copy.to_str().unwrap(), &[]),
        weights(&original, &[])
    );
    fails(
        &[
            "weight",
            copy.to_str().unwrap(),
            "--obs-keys",
            "weight",
            "--out",
            dir.path().join("w2.npy").to_str().unwrap(),
        ],
        "weight",
    );
    // A copy of the copy replaces the column instead of adding a second one.
    ok(&[
        "weight",
        copy.to_str().unwrap(),
        "--out",
        dir.path().join("w3.parquet").to_str().unwrap(),
        "--write-copy",
        again.to_str().unwrap(),
    ]);
    for columns in lerobot_columns(&again) {
        assert_eq!(
            columns.iter().filter(|c| *c == "weight").count(),
            1,
            "{columns:?}"
        );
    }
}

#[test]
fn broken_datasets_are_named() {
    let out = "no-such-dir/gsr-never-written.npy";
    fails(
        &["weight", &ds("bad_frames.hdf5"), "--out", out],
        "key 'robot0_eef_pos' of demo_0 has 22 frames, expected 23",
    );
    fails(
        &["weight", &ds("no_actions.hdf5"), "--out", out],
        "data/demo_1 has no 'actions'",
    );
    fails(
        &["weight", &ds("lerobot_bad_info"), "--out", out],
        "says total_frames = 252, but the data files hold 249 frames",
    );
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.hdf5");
    let bytes = std::fs::read(ds("robomimic.hdf5")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let res = gsr(&["weight", cut.to_str().unwrap(), "--out", out]);
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("cut.hdf5: not a readable HDF5 file"), "{err}");
    assert!(!Path::new(out).exists());
}

#[test]
fn generated_demos_are_robomimic_files_and_score() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pp.hdf5");
    let f = file.to_str().unwrap();
    ok(&[
        "gen",
        "--task",
        "pick-place",
        "--operators",
        "better=10,okay=4,worse=10",
        "--seed",
        "3",
        "--keep-failed",
        "--out",
        f,
    ]);
    let w = dir.path().join("w.npy");
    ok(&[
        "weight",
        f,
        "--filter-key",
        "worse_better20",
        "--out",
        w.to_str().unwrap(),
    ]);
    let report = dir.path().join("scores.json");
    ok(&[
        "eval",
        "--task",
        "pick-place",
        "--operator",
        "better",
        "--rollouts",
        "10",
        f,
        "--report",
        report.to_str().unwrap(),
    ]);
    let scores = read_json(&report);
    assert_eq!(scores["success_rate"], 1.0, "{scores}");
    let np = scores["normalised_proficiency"].as_f64().unwrap();
    assert!(
        (0.85..1.15).contains(&np),
        "the better operator is as quick as its demos: {np}"
    );
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn train_eval_and_quick_demo_run_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("maze.hdf5");
    let d = data.to_str().unwrap();
    assert!(
        gsr(&[
            "gen",
            "--task",
            "maze",
            "--operators",
            "better=6,worse=6",
            "--out",
            d
        ])
        .status
        .success()
    );
    let side = dir.path().join("w.parquet");
    assert!(
        gsr(&[
            "weight",
            d,
            "--filter-key",
            "worse_better",
            "--out",
            side.to_str().unwrap()
        ])
        .status
        .success()
    );
    for (weights, name) in [
        ("none", "bc"),
        ("gsr", "gsr"),
        ("iql", "iql"),
        (side.to_str().unwrap(), "file"),
    ] {
        let ck = dir.path().join(name);
        let res = gsr(&[
            "train",
            d,
            "--filter-key",
            "worse_better",
            "--weights",
            weights,
            "--steps",
            "60",
            "--hidden",
            "32",
            "--layers",
            "1",
            "--iql-steps",
            "50",
            "--out",
            ck.to_str().unwrap(),
        ]);
        assert!(
            res.status.success(),
            "{weights}: {}",
            String::from_utf8_lossy(&res.stderr)
        );
        let cfg: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(ck.join("config.json")).unwrap())
                .unwrap();
        assert_eq!(cfg["task"], "maze");
        let keys: Vec<&str> = cfg["obs_layout"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k["name"].as_str().unwrap())
            .collect();
        assert_eq!(keys, ["pos", "vel"]);
        assert!(ck.join("model.safetensors").exists());
        let report = dir.path().join(format!("{name}.json"));
        ok(&[
            "eval",
            "--checkpoint",
            ck.to_str().unwrap(),
            "--rollouts",
            "4",
            d,
            "--report",
            report.to_str().unwrap(),
        ]);
        let scores = read_json(&report);
        assert_eq!(
            (scores["task"].as_str(), scores["rollouts"].as_u64()),
            (Some("maze"), Some(4))
        );
    }
    // A maze checkpoint in pick-place is refused with one line, not a panic.
    let bc = dir.path().join("bc");
    let res = gsr(&[
        "eval",
        "--checkpoint",
        bc.to_str().unwrap(),
        "--task",
        "pick-place",
        "--rollouts",
        "2",
    ]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot act in pick-place") && err.lines().count() == 1,
        "{err}"
    );
    // A checkpoint without a task is not silently scored on pick-place.
    let anonymous = dir.path().join("anonymous");
    std::fs::create_dir(&anonymous).unwrap();
    for f in ["model.safetensors", "train_log.json"] {
        std::fs::copy(bc.join(f), anonymous.join(f)).unwrap();
    }
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bc.join("config.json")).unwrap()).unwrap();
    cfg["task"] = serde_json::Value::Null;
    std::fs::write(anonymous.join("config.json"), cfg.to_string()).unwrap();
    let res = gsr(&["eval", "--checkpoint", anonymous.to_str().unwrap()]);
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("records no built-in task"),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    // --print-config writes the job; --config repeats it to the byte.
    let job = dir.path().join("job.toml");
    let job_flags = [
        "train",
        d,
        "--weights",
        "gsr",
        "--steps",
        "30",
        "--hidden",
        "32",
        "--layers",
        "1",
    ];
    let printed = ok(&[&job_flags[..], &["--print-config"]].concat());
    std::fs::write(&job, &printed.stdout).unwrap();
    let (from_flags, from_file) = (dir.path().join("flags"), dir.path().join("file-job"));
    ok(&[&job_flags[..], &["--out", from_flags.to_str().unwrap()]].concat());
    ok(&[
        "train",
        "--config",
        job.to_str().unwrap(),
        "--out",
        from_file.to_str().unwrap(),
    ]);
    for f in ["model.safetensors", "config.json"] {
        assert_eq!(
            std::fs::read(from_flags.join(f)).unwrap(),
            std::fs::read(from_file.join(f)).unwrap(),
            "{f}"
        );
    }
    let res = gsr(&[
        "train",
        "--config",
        job.to_str().unwrap(),
        "--steps",
        "5",
        "--out",
        "no-such-dir/never",
    ]);
    assert_eq!(
        res.status.code(),
        Some(2),
        "job flags do not combine with --config"
    );
    // Destinations and numbers are checked before training.
    for (extra, needle) in [
        (vec!["--out", bc.to_str().unwrap()], "already exists"),
        (
            vec!["--lr", "nan", "--out", "no-such-dir/never"],
            "learning rate",
        ),
    ] {
        let mut args = vec!["train", d];
        args.extend(extra);
        let res = gsr(&args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(1), "{err}");
        assert!(err.contains(needle), "{err}");
    }
    // A report of a generated file groups the episodes by operator.
    let pages = dir.path().join("report");
    ok(&["report", d, "--out", pages.to_str().unwrap()]);
    let html = std::fs::read_to_string(pages.join("report.html")).unwrap();
    assert!(pages.join("group_means.png").exists());
    for op in ["better", "worse"] {
        assert!(html.contains(&format!("<td>{op}</td>")), "{op}");
    }
    // The sidecar holds the weights `--weights gsr` computes: the same training run.
    let log =
        |name: &str| std::fs::read_to_string(dir.path().join(name).join("train_log.json")).unwrap();
    let loss =
        |name: &str| serde_json::from_str::<serde_json::Value>(&log(name)).unwrap()["loss"].clone();
    assert_eq!(loss("gsr"), loss("file"));
    assert_ne!(loss("gsr"), loss("bc"));
    // The Diffusion Policy trains, saves and acts through the same commands.
    let dp = dir.path().join("dp");
    let diffusion = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "train",
            d,
            "--policy",
            "diffusion",
            "--weights",
            "gsr",
            "--steps",
            "20",
            "--layers",
            "1",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        gsr(&args)
    };
    let res = diffusion(&["--embed", "16", "--heads", "2"], &dp);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dp.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["policy"]["net"]["kind"], "diffusion");
    assert_eq!(cfg["policy"]["horizons"]["pred"], 16);
    assert_eq!(cfg["policy"]["horizons"]["action"], 8);
    assert_eq!(cfg["train"]["ema"], true);
    assert_eq!(cfg["train"]["lr"], 1e-4);
    let report = dir.path().join("dp.json");
    ok(&[
        "eval",
        "--checkpoint",
        dp.to_str().unwrap(),
        "--rollouts",
        "2",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(read_json(&report)["task"], "maze");
    let bad = dir.path().join("bad");
    let res = diffusion(&["--embed", "30", "--heads", "4"], &bad);
    assert_eq!(res.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&res.stderr)
            .contains("embedding 30 must be a multiple of the 4 heads"),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert!(!bad.exists());
    let res = gsr(&[
        "train",
        d,
        "--weights",
        "bogus",
        "--out",
        "no-such-dir/never",
    ]);
    assert_eq!(res.status.code(), Some(2), "a usage error");
    assert!(
        String::from_utf8_lossy(&res.stderr)
            .contains("is not none, gsr, iql, labels or a .parquet file")
    );
    let demo = dir.path().join("demo");
    ok(&[
        "demo",
        "--quick",
        "--task",
        "maze",
        "--demos",
        "8",
        "--out",
        demo.to_str().unwrap(),
    ]);
    let table = std::fs::read_to_string(demo.join("results.md")).unwrap();
    assert!(
        table.contains("| BC |") && table.contains("| GSR |"),
        "{table}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demo.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["runs"].as_array().unwrap().len(), 6);
    common::assert_provenance(&json["provenance"], "demo", 1);
    let plots = dir.path().join("plots");
    std::fs::create_dir(&plots).unwrap();
    ok(&[
        "plot-results",
        demo.join("results.json").to_str().unwrap(),
        "--out",
        plots.to_str().unwrap(),
    ]);
    assert_eq!(
        &std::fs::read(plots.join("results-worse_better20.png")).unwrap()[1..4],
        b"PNG"
    );
    let bad = gsr(&["plot-results", demo.join("results.md").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a gsr-results/1 results file"));
    for figure in ["results.png", "loss.png"] {
        let png = std::fs::read(demo.join(figure)).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{figure}");
        assert!(
            table.contains(&format!("]({figure})")),
            "{figure} is linked"
        );
    }
    assert!(table.contains("| IQL |"), "{table}");
}

/// The low-dim keys of a robomimic file are listed, and so concatenated, by
/// name: HDF5's own listing order changes with how a group is stored (the
/// `obs` group of a file with a camera lists `object` after `target`), and
/// the same demos with and without a camera must give a policy the same
/// columns.
#[test]
fn robomimic_keys_are_listed_by_name_whatever_the_file_stores() {
    use gsr_data::DatasetSource;
    let dir = tempfile::tempdir().unwrap();
    let keys = |extra: &[&str]| {
        let out = dir.path().join(format!("d{}.hdf5", extra.len()));
        let mut args = vec![
            "gen",
            "--task",
            "pick-place",
            "--operators",
            "better=1",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        ok(&args);
        let file = gsr_data::robomimic::Robomimic::open(&out).unwrap();
        file.meta()
            .keys
            .iter()
            .map(|k| k.name.clone())
            .collect::<Vec<_>>()
    };
    let with_camera = keys(&["--images", "16"]);
    assert_eq!(
        with_camera,
        [
            "agentview_image",
            "gripper",
            "object",
            "object_vel",
            "target"
        ]
    );
    assert_eq!(keys(&[]), with_camera[1..]);
}
