//! `gsr weight` on datasets written by the libraries users have (h5py,
//! pyarrow, zarr; see `data/make_datasets.py`), against the same data as `.npz`.
//!
//! Needs the Python writers that `scripts/setup` installs into
//! `/var/tmp/gsr-venv` (or the interpreter named by `GSR_PYTHON`).

mod common;
use common::{gsr, ok};

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn python() -> PathBuf {
    let p = std::env::var_os("GSR_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/var/tmp/gsr-venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/setup (it installs h5py, pyarrow and zarr for these tests)",
        p.display()
    );
    p
}

/// The datasets, made once per test run.
fn datasets() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap().keep();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/make_datasets.py");
        let out = Command::new(python())
            .arg(&script)
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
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
    assert_eq!(eps, vec![1, 3, 5, 7], "episode indices of the full dataset");
    // Frame 0 of demo 1 is global frame 23 (demo 0 has 23 frames).
    assert_eq!(col("index")[0], 23);
    fails(
        &[
            "weight",
            &ds("robomimic.hdf5"),
            "--filter-key",
            "best",
            "--out",
            "/tmp/never.npy",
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
            "/tmp/never.npy",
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
            "/tmp/never.npy",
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
            "/tmp/never.npy",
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
    let script = format!(
        "import h5py, numpy as np\n\
         f = h5py.File('{}', 'r'); w = np.load('{}')\n\
         names = sorted(f['data'].keys(), key=lambda n: int(n.split('_')[1]))\n\
         got = np.concatenate([f['data'][n]['weights'][()] for n in names])\n\
         assert got.dtype == np.float32 and np.array_equal(got, w), (got[:4], w[:4])\n\
         assert 'obs' in f['data/demo_0'] and f['mask/odd'].shape == (4,)\n\
         print('ok')",
        copy.display(),
        npy.display()
    );
    let out = Command::new(python())
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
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
        "this is the input dataset",
    );
}

#[test]
fn lerobot_copy_has_a_weight_column() {
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("copy");
    let side = dir.path().join("w.parquet");
    ok(&[
        "weight",
        &ds("lerobot_v3.0"),
        "--out",
        side.to_str().unwrap(),
        "--write-copy",
        copy.to_str().unwrap(),
    ]);
    let script = format!(
        "import pyarrow.parquet as pq, pyarrow as pa, json, glob\n\
         t = pa.concat_tables([pq.read_table(p) for p in sorted(glob.glob('{0}/data/*/*.parquet'))])\n\
         s = pq.read_table('{1}')\n\
         got = dict(zip(zip(t['episode_index'].to_pylist(), t['frame_index'].to_pylist()), t['weight'].to_pylist()))\n\
         want = dict(zip(zip(s['episode_index'].to_pylist(), s['frame_index'].to_pylist()), s['weight'].to_pylist()))\n\
         assert got == want and len(got) == 249\n\
         assert json.load(open('{0}/meta/info.json'))['features']['weight']['dtype'] == 'float32'\n\
         print('ok')",
        copy.display(),
        side.display()
    );
    let out = Command::new(python())
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn broken_datasets_are_named() {
    let out = "/tmp/gsr-never-written.npy";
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
    let script = format!(
        "import h5py, json\n\
         f = h5py.File('{f}', 'r')\n\
         masks = {{k: [n.decode() for n in f['mask'][k][()]] for k in f['mask']}}\n\
         assert len(masks['worse_better20']) == 12 and len(masks['better']) == 10, masks\n\
         ops = [f['data'][d].attrs['operator'] for d in masks['worse']]\n\
         assert set(ops) == {{'worse'}}, ops\n\
         assert all(not f['data'][d].attrs['success'] for d in masks['failed'])\n\
         d = f['data/demo_0']\n\
         assert d.attrs['num_samples'] == d['actions'].shape[0] == d['obs/gripper'].shape[0]\n\
         assert d['rewards'][-1] == 1.0 and d['dones'][-1] == 1\n\
         assert json.loads(f['data'].attrs['env_args'])['env_name'] == 'pick-place'\n\
         print('ok')"
    );
    let out = Command::new(python())
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w = dir.path().join("w.npy");
    ok(&[
        "weight",
        f,
        "--filter-key",
        "worse_better20",
        "--out",
        w.to_str().unwrap(),
    ]);
    let res = gsr(&[
        "eval",
        "--task",
        "pick-place",
        "--operator",
        "better",
        "--rollouts",
        "10",
        "--dataset",
        f,
    ]);
    let text = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success()
            && text.contains("SR 1.000")
            && (text.contains("NP 0.9") || text.contains("NP 1.0")),
        "{text}"
    );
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
            "--dataset",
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
        assert_eq!(cfg["obs_keys"], serde_json::json!(["pos", "vel"]));
        assert!(ck.join("model.safetensors").exists());
        let res = gsr(&[
            "eval",
            "--checkpoint",
            ck.to_str().unwrap(),
            "--rollouts",
            "4",
            "--dataset",
            d,
        ]);
        let out = String::from_utf8_lossy(&res.stdout);
        assert!(
            res.status.success() && out.contains("maze / checkpoint"),
            "{out}"
        );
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
            "--dataset",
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
    let res = ok(&[
        "eval",
        "--checkpoint",
        dp.to_str().unwrap(),
        "--rollouts",
        "2",
    ]);
    assert!(String::from_utf8_lossy(&res.stdout).contains("maze / checkpoint"));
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
        "--dataset",
        d,
        "--weights",
        "bogus",
        "--out",
        "/tmp/never",
    ]);
    assert_eq!(res.status.code(), Some(2), "a usage error");
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("is not none, gsr, iql or a .parquet file")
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
    let plots = dir.path().join("plots");
    std::fs::create_dir(&plots).unwrap();
    ok(&[
        "plot-results",
        demo.join("results.json").to_str().unwrap(),
        "--out",
        plots.to_str().unwrap(),
    ]);
    assert_eq!(
        &std::fs::read(plots.join("results.png")).unwrap()[1..4],
        b"PNG"
    );
    let bad = gsr(&["plot-results", demo.join("results.md").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a results file"));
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
