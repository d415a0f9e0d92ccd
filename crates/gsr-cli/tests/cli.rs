//! End-to-end tests of the `gsr` binary on files the tests write themselves.

mod common;
use common::{gsr, ok};

use std::fs::File;
use std::path::{Path, PathBuf};

use gsr_core::{Episodes, Features, GsrParams, NoProgress, compute_weights};
use gsr_env::synthetic::mixed_skill_demos;
use ndarray::{Array1, Array2};
use ndarray_npy::{NpzWriter, ReadNpyExt};

/// Writes an npz with the given arrays (features f32 2-D unless overridden).
struct Npz {
    features: Option<Array2<f32>>,
    features_1d: Option<Array1<f32>>,
    ends: Option<Array1<i64>>,
    success: Option<Array1<bool>>,
}

impl Npz {
    fn demo() -> Self {
        let d = mixed_skill_demos(1200, 6, 7, &Default::default()).unwrap();
        Self {
            features: Some(d.features),
            features_1d: None,
            ends: Some(Array1::from(d.episode_ends)),
            success: None,
        }
    }

    fn write(&self, path: &Path) {
        let mut w = NpzWriter::new(File::create(path).unwrap());
        if let Some(f) = &self.features {
            w.add_array("features", f).unwrap();
        }
        if let Some(f) = &self.features_1d {
            w.add_array("features", f).unwrap();
        }
        if let Some(e) = &self.ends {
            w.add_array("episode_ends", e).unwrap();
        }
        if let Some(s) = &self.success {
            w.add_array("success", s).unwrap();
        }
        w.finish().unwrap();
    }
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn path(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A JSON file.
fn read(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn npy_output_matches_the_library() {
    let dir = tmp();
    let data = Npz::demo();
    let input = path(&dir, "d.npz");
    data.write(&input);
    let out = path(&dir, "w.npy");
    let report = path(&dir, "r.json");
    let res = ok(&[
        "weight",
        s(&input),
        "--out",
        s(&out),
        "--report",
        s(&report),
    ]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(stdout.contains("augmented edges"), "{stdout}");
    let got = Array1::<f32>::read_npy(File::open(&out).unwrap()).unwrap();
    let f = data.features.unwrap();
    let ends = data.ends.unwrap().to_vec();
    let ep = Episodes::new(&ends, f.nrows(), None).unwrap();
    let want = compute_weights(
        Features::F32(f.view()),
        &ep,
        &GsrParams::default(),
        &NoProgress,
    )
    .unwrap()
    .frame_weights_f32();
    assert_eq!(got.to_vec(), want);
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(json["frames"], 1200);
    assert!(json["seconds"]["total"].as_f64().unwrap() > 0.0);
}

/// The parameters a weights sidecar's footer records.
fn sidecar_params(sidecar: &Path) -> GsrParams {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let builder = ParquetRecordBatchReaderBuilder::try_new(File::open(sidecar).unwrap()).unwrap();
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap();
    let params = kv.iter().find(|k| k.key == "gsr.params").unwrap();
    serde_json::from_str(params.value.as_ref().unwrap()).unwrap()
}

#[test]
fn parquet_sidecar_has_columns_and_metadata() {
    use arrow_array::{Float32Array, Int64Array};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let out = path(&dir, "w.parquet");
    let npy = path(&dir, "w.npy");
    ok(&["weight", s(&input), "--out", s(&out), "--beta2", "0.5"]);
    assert!(
        gsr(&["weight", s(&input), "--out", s(&npy), "--beta2", "0.5"])
            .status
            .success()
    );
    let builder = ParquetRecordBatchReaderBuilder::try_new(File::open(&out).unwrap()).unwrap();
    assert_eq!(sidecar_params(&out).beta2, gsr_core::Beta2::Value(0.5));
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap();
    assert!(kv.iter().any(|k| k.key == "gsr.report"));
    let batch = builder
        .with_batch_size(1 << 20)
        .build()
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let col = |name: &str| batch.column_by_name(name).unwrap().clone();
    let index = col("index");
    let index = index.as_any().downcast_ref::<Int64Array>().unwrap();
    assert_eq!(index.len(), 1200);
    assert_eq!(index.value(1199), 1199);
    let ep = col("episode_index");
    let ep = ep.as_any().downcast_ref::<Int64Array>().unwrap();
    let fi = col("frame_index");
    let fi = fi.as_any().downcast_ref::<Int64Array>().unwrap();
    assert_eq!((ep.value(0), fi.value(0)), (0, 0));
    let first_of_ep1 = (0..1200).find(|&i| ep.value(i) == 1).unwrap();
    assert_eq!(fi.value(first_of_ep1), 0);
    assert_eq!(fi.value(first_of_ep1 - 1) as usize, first_of_ep1 - 1);
    let w = col("weight");
    let w = w.as_any().downcast_ref::<Float32Array>().unwrap();
    let from_npy = Array1::<f32>::read_npy(File::open(&npy).unwrap()).unwrap();
    assert_eq!(w.values().to_vec(), from_npy.to_vec());
}

#[test]
fn thread_count_and_normalisation() {
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let (a, b, m) = (
        path(&dir, "a.npy"),
        path(&dir, "b.npy"),
        path(&dir, "m.npy"),
    );
    assert!(
        gsr(&["weight", s(&input), "--out", s(&a), "--threads", "1"])
            .status
            .success()
    );
    assert!(
        gsr(&["weight", s(&input), "--out", s(&b), "--threads", "2"])
            .status
            .success()
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(
        gsr(&["weight", s(&input), "--out", s(&m), "--normalize", "mean1"])
            .status
            .success()
    );
    let w = Array1::<f32>::read_npy(File::open(&m).unwrap()).unwrap();
    let mean = w.iter().map(|&x| x as f64).sum::<f64>() / w.len() as f64;
    assert!((mean - 1.0).abs() < 1e-5, "{mean}");
}

#[test]
fn help_lists_every_option_with_defaults() {
    let res = gsr(&["weight", "--help"]);
    let help = String::from_utf8_lossy(&res.stdout);
    for flag in [
        "--stride",
        "--tol-neighbors",
        "--neighbors",
        "--alpha",
        "--beta1",
        "--beta2",
        "--report",
        "--threads",
        "--normalize",
        "--max-aug-degree",
        "--out",
    ] {
        assert!(help.contains(flag), "{flag} missing from help");
    }
    for default in [
        "[default: 5]",
        "[default: 10]",
        "[default: 16]",
        "[default: 2]",
        "[default: none]",
    ] {
        assert!(help.contains(default), "{default} missing from help");
    }
}

/// Runs `gsr weight` on a bad input: exit 1, one line naming `needle`, no output.
fn rejects(setup: impl FnOnce(&Path), needle: &str) {
    let dir = tmp();
    let input = path(&dir, "bad.npz");
    setup(&input);
    let out = path(&dir, "w.npy");
    let res = gsr(&["weight", s(&input), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "stderr: {err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "no output may be left behind");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(
        leftovers.len(),
        1 - usize::from(!input.exists()),
        "temp files left"
    );
}

#[test]
fn bad_inputs_are_named_and_leave_nothing() {
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.features.as_mut().unwrap()[[17, 3]] = f32::NAN;
            d.write(p)
        },
        "frame 17, column 3 is NaN",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.features.as_mut().unwrap()[[5, 0]] = f32::INFINITY;
            d.write(p)
        },
        "frame 5, column 0 is inf",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.ends = Some(Array1::from(vec![600, 500, 1200]));
            d.write(p)
        },
        "episode 1 ends at 500",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.ends = Some(Array1::from(vec![600, 1100]));
            d.write(p)
        },
        "ends at 1100, but there are 1200 frames",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.ends = Some(Array1::from(vec![600, 601, 1200]));
            d.write(p)
        },
        "episode 1 has 1 frame",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.success = Some(Array1::from(vec![true, false]));
            d.write(p)
        },
        "success has 2 entries",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.ends = None;
            d.write(p)
        },
        "missing array 'episode_ends'",
    );
    rejects(
        |p| {
            let mut d = Npz::demo();
            d.features = None;
            d.features_1d = Some(Array1::zeros(1200));
            d.write(p)
        },
        "array 'features' has shape [1200] (1-D); expected 2-D",
    );
    rejects(
        |p| std::fs::write(p, b"this is not a zip archive").unwrap(),
        "not a valid .npz",
    );
    rejects(|p| std::fs::write(p, b"").unwrap(), "not a valid .npz");
    rejects(|_| {}, "bad.npz");
}

#[test]
fn bad_parameters_and_outputs_are_refused() {
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let out = path(&dir, "w.npy");
    let res = gsr(&["weight", s(&input), "--out", s(&out), "--stride", "0"]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("stride"));
    let res = gsr(&["weight", s(&input), "--out", s(&path(&dir, "w.csv"))]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains(".npy or .parquet"));
    let res = gsr(&["weight", s(&input)]);
    assert_eq!(res.status.code(), Some(2), "usage errors exit 2");
    assert!(!out.exists());
}

/// `--auto-share` moves beta2 auto's target: the report and the sidecar say
/// so, the chosen beta2 given back gives the same weights, and the flag is
/// refused where nothing would use it.
#[test]
fn auto_share_sets_the_target_of_beta2_auto_and_is_refused_where_unused() {
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let (auto, report) = (path(&dir, "auto.parquet"), path(&dir, "auto.json"));
    let res = ok(&[
        "weight",
        s(&input),
        "--out",
        s(&auto),
        "--report",
        s(&report),
        "--auto-share",
        "0.3",
    ]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(stdout.contains("(target 30%)"), "{stdout}");
    let json = read(&report);
    assert_eq!(json["beta2_choice"]["target"].as_f64(), Some(0.3));
    let default_report = path(&dir, "default.json");
    ok(&[
        "weight",
        s(&input),
        "--out",
        s(&path(&dir, "d.npy")),
        "--report",
        s(&default_report),
    ]);
    assert!(
        json["beta2"].as_f64() > read(&default_report)["beta2"].as_f64(),
        "a lower share takes a larger beta2"
    );
    assert_eq!(sidecar_params(&auto).auto_share, Some(0.3));
    let chosen = json["beta2"].as_f64().unwrap().to_string();
    let (by_auto, fixed) = (path(&dir, "auto.npy"), path(&dir, "fixed.npy"));
    ok(&[
        "weight",
        s(&input),
        "--out",
        s(&by_auto),
        "--auto-share",
        "0.3",
    ]);
    ok(&["weight", s(&input), "--out", s(&fixed), "--beta2", &chosen]);
    assert_eq!(
        std::fs::read(&by_auto).unwrap(),
        std::fs::read(&fixed).unwrap()
    );
    let out = path(&dir, "refused.npy");
    for args in [
        vec![
            "weight",
            s(&input),
            "--out",
            s(&out),
            "--auto-share",
            "0.3",
            "--beta2",
            "1",
        ],
        vec!["weight", s(&input), "--out", s(&out), "--auto-share", "0"],
        vec![
            "sweep",
            s(&input),
            "--out",
            s(&path(&dir, "sweep")),
            "--beta2",
            "1,2",
            "--auto-share",
            "0.3",
        ],
    ] {
        let res = gsr(&args);
        assert_eq!(res.status.code(), Some(1), "{args:?}");
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert!(
            stderr.contains("auto_share") || stderr.contains("--auto-share"),
            "{stderr}"
        );
    }
    assert!(!out.exists() && !path(&dir, "sweep").exists());
}

/// `--still` weighs the still frames 0 and keeps every other weight of the
/// run without it; the report counts them, the sidecar records the
/// threshold, and a threshold out of range is refused with nothing written.
#[test]
fn still_frames_weigh_zero_and_the_files_say_so() {
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let (plain, still) = (path(&dir, "plain.npy"), path(&dir, "still.npy"));
    let (sidecar, report) = (path(&dir, "still.parquet"), path(&dir, "still.json"));
    ok(&["weight", s(&input), "--out", s(&plain)]);
    ok(&["weight", s(&input), "--still", "1", "--out", s(&still)]);
    let res = ok(&[
        "weight",
        s(&input),
        "--still",
        "1",
        "--out",
        s(&sidecar),
        "--report",
        s(&report),
    ]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(stdout.contains("still frames weigh 0"), "{stdout}");
    let read_npy = |p: &Path| Array1::<f32>::read_npy(File::open(p).unwrap()).unwrap();
    let (plain, still) = (read_npy(&plain), read_npy(&still));
    let zeroed = plain
        .iter()
        .zip(&still)
        .filter(|&(p, s)| p != s)
        .inspect(|&(_, &s)| assert_eq!(s, 0.0, "a changed weight is a still frame's"))
        .count();
    let json = read(&report);
    let counted = json["still"]["frames"].as_u64().unwrap() as usize;
    assert!(zeroed > 0 && zeroed <= counted, "{zeroed} of {counted}");
    assert_eq!(json["still"]["still"].as_f64(), Some(1.0));
    assert_eq!(sidecar_params(&sidecar).still, Some(1.0));
    let out = path(&dir, "refused.npy");
    for bad in ["0", "1.5", "NaN"] {
        let res = gsr(&["weight", s(&input), "--out", s(&out), "--still", bad]);
        assert_eq!(res.status.code(), Some(1), "{bad}");
        assert!(
            String::from_utf8_lossy(&res.stderr).contains("still"),
            "{bad}"
        );
    }
    assert!(!out.exists());
}

/// `--ray` itself runs on a local Ray cluster in the Python tests
/// (test_distributed.py); here, what is refused before any cluster is asked.
#[test]
fn ray_settings_are_checked_before_any_work() {
    let dir = tmp();
    let input = path(&dir, "d.npz");
    Npz::demo().write(&input);
    let out = path(&dir, "w.npy");
    let weight = |extra: &[&str]| {
        let mut args = vec!["weight", s(&input), "--out", s(&out)];
        args.extend_from_slice(extra);
        gsr(&args)
    };
    let res = weight(&["--ray-blocks", "3"]);
    assert_eq!(res.status.code(), Some(2), "--ray-blocks needs --ray");
    let res = weight(&["--ray", "127.0.0.1:1", "--out-of-core"]);
    assert_eq!(res.status.code(), Some(2), "--ray reads the features whole");
    let res = weight(&["--ray", "127.0.0.1:1", "--knn", "approx"]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("does not take --knn approx"));
    let missing = path(&dir, "no-python");
    let res = weight(&["--ray", "127.0.0.1:1", "--ray-python", s(&missing)]);
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("--ray-python names a Python"), "{err}");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("d.npz")],
        "nothing written, no temporary left"
    );
}

#[test]
fn alpha_and_beta2_auto_report_their_choice_and_equal_the_chosen_value() {
    let dir = tmp();
    let data = Npz::demo();
    let input = path(&dir, "d.npz");
    data.write(&input);
    for name in ["alpha", "beta2"] {
        let flag = format!("--{name}");
        let (auto, report) = (path(&dir, "auto.npy"), path(&dir, "auto.json"));
        let res = ok(&[
            "weight",
            s(&input),
            "--out",
            s(&auto),
            "--report",
            s(&report),
            &flag,
            "auto",
        ]);
        let stdout = String::from_utf8_lossy(&res.stdout);
        assert!(stdout.contains(&format!("{name} auto chose")), "{stdout}");
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        let chosen = json[name].as_f64().unwrap();
        let choice = &json[format!("{name}_choice")];
        assert_eq!(choice[name].as_f64(), Some(chosen), "{name}");
        let curve = choice["curve"].as_array().unwrap();
        assert!(curve.iter().any(|p| p[name].as_f64() == Some(chosen)));
        let fixed = path(&dir, "fixed.npy");
        ok(&[
            "weight",
            s(&input),
            "--out",
            s(&fixed),
            &flag,
            &chosen.to_string(),
        ]);
        assert_eq!(
            std::fs::read(&auto).unwrap(),
            std::fs::read(&fixed).unwrap(),
            "{name}"
        );
        let res = gsr(&["weight", s(&input), "--out", s(&fixed), &flag, "fast"]);
        assert_eq!(res.status.code(), Some(2), "a bad {name} is a usage error");
        assert!(String::from_utf8_lossy(&res.stderr).contains("neither a number nor \"auto\""));
    }
}

#[test]
fn weight_out_of_core_agrees_with_a_whole_read() {
    let dir = tempfile::tempdir().unwrap();
    let npz = dir.path().join("synthetic.npz");
    // Synthetic demos of three scenes, written block by block (as `gsr bench
    // weights --out-of-core` writes them).
    let mix = gsr_env::synthetic::DemoMix {
        scenes: 3,
        ..Default::default()
    };
    let plan = gsr_env::synthetic::SyntheticPlan::new(4000, 12, 0, &mix).unwrap();
    let success = vec![true; plan.episode_ends.len()];
    gsr_data::npz::blocks::write_npz_streamed(
        &npz,
        4000,
        12,
        false,
        &mut |start| plan.features(start..(start + 1500).min(4000)),
        &plan.episode_ends,
        &success,
    )
    .unwrap();
    // `gsr weight` on the file, whole and out of core: the same bytes.
    let (whole, streamed) = (dir.path().join("a.npy"), dir.path().join("b.npy"));
    ok(&["weight", s(&npz), "--out", s(&whole)]);
    let res = ok(&["weight", s(&npz), "--out", s(&streamed), "--out-of-core"]);
    let out = String::from_utf8_lossy(&res.stdout);
    assert!(
        out.contains("read out of core") && out.contains("peak resident memory"),
        "{out}"
    );
    assert_eq!(
        std::fs::read(&whole).unwrap(),
        std::fs::read(&streamed).unwrap()
    );
    // `gsr sweep --out-of-core` gives every setting's numbers of a whole read.
    let sweep = |dir_name: &str, extra: &[&str]| -> Vec<serde_json::Value> {
        let out = dir.path().join(dir_name);
        let mut args = vec!["sweep", s(&npz), "--out", s(&out), "--beta1", "1,2"];
        args.extend_from_slice(extra);
        ok(&args);
        let json = read(&out.join("sweep.json"));
        json["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                let mut r = r.clone();
                r.as_object_mut().unwrap().remove("seconds");
                r
            })
            .collect()
    };
    assert_eq!(
        sweep("sweep-whole", &[]),
        sweep("sweep-streamed", &["--out-of-core"])
    );
    // And `gsr rank --out-of-core` the same table.
    let rank = |name: &str, extra: &[&str]| -> Vec<u8> {
        let out = dir.path().join(name);
        let mut args = vec!["rank", s(&npz), "--out", s(&out)];
        args.extend_from_slice(extra);
        ok(&args);
        std::fs::read(&out).unwrap()
    };
    assert_eq!(
        rank("whole.csv", &[]),
        rank("streamed.csv", &["--out-of-core"])
    );
    // Out-of-core is for .npz feature files, and not with the dataset report.
    let res = gsr(&[
        "weight",
        s(&npz),
        "--out",
        s(&dir.path().join("e.npy")),
        "--out-of-core",
        "--format",
        "zarr",
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&res.stderr)
            .contains("--out-of-core reads the `features` of an .npz"),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let res = gsr(&[
        "weight",
        s(&npz),
        "--out",
        s(&dir.path().join("c.npy")),
        "--out-of-core",
        "--report-dir",
        s(&dir.path().join("r")),
    ]);
    assert_eq!(res.status.code(), Some(2), "a usage error");
}

#[test]
fn sweep_reuses_one_search_and_matches_single_runs() {
    let dir = tmp();
    let npz = path(&dir, "d.npz");
    Npz::demo().write(&npz);
    let out = path(&dir, "sweep");
    let res = ok(&[
        "sweep",
        s(&npz),
        "--alpha",
        "0.5,1",
        "--beta1",
        "1,2,8",
        "--out",
        s(&out),
    ]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(stdout.contains("One neighbour search"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6);
    assert!(json["search_seconds"].as_f64().unwrap() >= 0.0, "{json}");
    assert_eq!(json["search"]["stride"], GsrParams::default().stride);
    // The default setting's row equals what `gsr weight` reports for it.
    let report = path(&dir, "r.json");
    let auto_out = path(&dir, "sweep-auto");
    ok(&[
        "sweep",
        s(&npz),
        "--alpha",
        "1,auto",
        "--beta1",
        "2",
        "--out",
        s(&auto_out),
    ]);
    ok(&[
        "weight",
        s(&npz),
        "--alpha",
        "1",
        "--out",
        s(&path(&dir, "w.npy")),
        "--report",
        s(&report),
    ]);
    let single: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let row = runs
        .iter()
        .find(|r| r["alpha"] == 1.0 && r["beta1"] == 2.0)
        .unwrap();
    assert_eq!(row["augmented_edges"], single["augmented_edges"]);
    assert_eq!(row["weight_median"], single["frame_weight"]["median"]);
    assert_ne!(
        runs[0]["augmented_edges"], row["augmented_edges"],
        "alpha matters"
    );
    // An `auto` row weighs as `gsr weight --alpha auto` does.
    let auto_report = path(&dir, "auto.json");
    ok(&[
        "weight",
        s(&npz),
        "--out",
        s(&path(&dir, "a.npy")),
        "--report",
        s(&auto_report),
        "--alpha",
        "auto",
    ]);
    let auto_single: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&auto_report).unwrap()).unwrap();
    let auto_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(auto_out.join("sweep.json")).unwrap())
            .unwrap();
    let auto_runs = auto_json["runs"].as_array().unwrap();
    assert_eq!(auto_runs.len(), 2);
    assert_eq!(auto_runs[0]["alpha_auto"], false);
    let auto_row = &auto_runs[1];
    assert_eq!(auto_row["alpha_auto"], true);
    assert_eq!(auto_row["alpha"], auto_single["alpha"]);
    assert_eq!(auto_row["augmented_edges"], auto_single["augmented_edges"]);
    assert_eq!(
        auto_row["weight_median"],
        auto_single["frame_weight"]["median"]
    );
    let auto_md = std::fs::read_to_string(auto_out.join("sweep.md")).unwrap();
    assert!(
        auto_md.contains(&format!("| auto ({}) |", auto_single["alpha"])),
        "{auto_md}"
    );
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| 0.5") || l.starts_with("| 1 "))
            .count(),
        6,
        "{md}"
    );
    let png = std::fs::read(out.join("weight_cdf.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let html = std::fs::read_to_string(out.join("sweep.html")).unwrap();
    assert!(html.contains("data:image/png;base64,") && !html.contains("http"));
    // An existing directory is refused before any work.
    let again = gsr(&["sweep", s(&npz), "--out", s(&out)]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn weight_report_dir_writes_the_page_and_figures() {
    let dir = tmp();
    let npz = path(&dir, "d.npz");
    Npz::demo().write(&npz);
    let pages = path(&dir, "pages");
    ok(&[
        "weight",
        s(&npz),
        "--out",
        s(&path(&dir, "w.npy")),
        "--report-dir",
        s(&pages),
    ]);
    for f in [
        "report.html",
        "weight_strips.png",
        "weight_cdf.png",
        "edge_lengths.png",
        "degrees.png",
        "distance_to_goal.png",
    ] {
        assert!(pages.join(f).exists(), "{f}");
    }
    assert!(
        !pages.join("group_means.png").exists(),
        "an npz has no groups"
    );
    let html = std::fs::read_to_string(pages.join("report.html")).unwrap();
    assert_eq!(html.matches("data:image/png;base64,").count(), 5);
    assert!(html.contains("episode 5"), "episodes are listed");
}
#[test]
fn a_memory_budget_bounds_the_run_and_says_what_it_needs() {
    // 30 episodes through the same states: wide balls, 2.6e5 edges (4.2 MB
    // listed) over 3,000 vertices (a floor of 3.2 MB).
    let (episodes, len) = (30usize, 100usize);
    let features = Array2::from_shape_fn((episodes * len, 2), |(i, c)| {
        let (e, t) = ((i / len) as f32, (i % len) as f32 / len as f32);
        if c == 0 {
            t + 0.01 * (7.0 * e + 40.0 * t).sin()
        } else {
            0.01 * (3.0 * e + 25.0 * t).cos()
        }
    });
    let ends: Vec<i64> = (1..=episodes as i64).map(|e| e * len as i64).collect();
    let dir = tmp();
    let npz = path(&dir, "dense.npz");
    Npz {
        features: Some(features),
        features_1d: None,
        ends: Some(Array1::from(ends)),
        success: None,
    }
    .write(&npz);
    let run = |extra: &[&str]| {
        let out = path(&dir, "w.npy");
        let report = path(&dir, "r.json");
        let mut args = vec!["weight", s(&npz), "--out", s(&out), "--report", s(&report)];
        args.extend(["--stride", "1"]);
        args.extend(extra);
        if !extra.contains(&"--alpha") {
            args.extend(["--alpha", "3"]);
        }
        (gsr(&args), out, report)
    };
    let (full, _, report) = run(&[]);
    assert!(
        full.status.success(),
        "{}",
        String::from_utf8_lossy(&full.stderr)
    );
    let stdout = String::from_utf8_lossy(&full.stdout);
    assert!(
        stdout.contains("memory: peak") && stdout.contains("of memory available"),
        "{stdout}"
    );
    let edges = read(&report)["augmented_edges"].as_u64().unwrap();
    assert!(edges > 200_000, "the set must be dense: {edges} edges");
    // 5 MB: the floor (3.2 MB) fits, with the listed edges (16 bytes each) it does not.
    let (layered, out, report) = run(&["--memory", "0.005"]);
    assert!(
        layered.status.success(),
        "{}",
        String::from_utf8_lossy(&layered.stderr)
    );
    assert!(out.exists());
    let memory = &read(&report)["memory"];
    assert_eq!(memory["budget_gb"], 0.005);
    assert_eq!(memory["budget_set"], true);
    let stages: Vec<&str> = memory["peak_after"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[0].as_str().unwrap())
        .collect();
    assert_eq!(
        stages,
        [
            "vertices",
            "knn",
            "tolerance",
            "edges",
            "search",
            "retrieval"
        ]
    );
    std::fs::remove_file(&out).unwrap();
    for (extra, says) in [
        (
            &["--edges", "listed"][..],
            "the layered search (`edges = layered`, `--edges layered`) needs no edge list",
        ),
        (
            &["--alpha", "auto"][..],
            "cannot run here: the automatic alpha measures the listed edges",
        ),
    ] {
        let mut args = vec!["--memory", "0.005"];
        args.extend(extra);
        let (refused, out, _) = run(&args);
        assert_eq!(refused.status.code(), Some(1));
        let err = String::from_utf8_lossy(&refused.stderr);
        assert!(
            err.contains("augmented edges listed at alpha")
                && err.contains("listed edges")
                && err.contains("vertex rows")
                && err.contains("the 5.0 MB memory budget")
                && err.contains(says),
            "{err}"
        );
        assert!(!out.exists(), "nothing is written");
    }
    // Below the floor: refused before the search, with its parts.
    let (refused, _, _) = run(&["--memory", "0.001"]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("3000 frames x 2 columns need at least")
            && err.contains("candidate lists")
            && err.contains("the 1.0 MB memory budget"),
        "{err}"
    );
    let (bad, _, _) = run(&["--memory", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("'0' is not a number of GB above 0"));
}

#[test]
fn edge_searches_give_the_same_bytes_and_the_page_needs_the_list() {
    let dir = tmp();
    let npz = path(&dir, "d.npz");
    Npz::demo().write(&npz);
    let weigh = |edges: &str| {
        let (w, r) = (
            path(&dir, &format!("w-{edges}.npy")),
            path(&dir, &format!("r-{edges}.json")),
        );
        ok(&[
            "weight",
            s(&npz),
            "--out",
            s(&w),
            "--report",
            s(&r),
            "--edges",
            edges,
        ]);
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&r).unwrap()).unwrap();
        (std::fs::read(&w).unwrap(), report)
    };
    let (auto, auto_report) = weigh("auto");
    let (listed, listed_report) = weigh("listed");
    let (layered, _) = weigh("layered");
    assert_eq!(auto, listed);
    assert_eq!(auto, layered);
    assert_eq!(auto_report["edge_search"], "layered");
    assert_eq!(listed_report["edge_search"], "listed");
    assert_eq!(
        auto_report["augmented_edges"],
        listed_report["augmented_edges"]
    );
    let refused = gsr(&[
        "weight",
        s(&npz),
        "--out",
        s(&path(&dir, "w.npy")),
        "--report-dir",
        s(&path(&dir, "pages")),
        "--edges",
        "layered",
    ]);
    assert_eq!(refused.status.code(), Some(1));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("--edges layered") && err.contains("report page"),
        "{err}"
    );
    assert!(!path(&dir, "w.npy").exists() && !path(&dir, "pages").exists());
}

/// `gsr train DATA --obs-keys vel` with each case's extra flags fails with
/// its message and writes nothing.
fn refuse_train(dir: &Path, data: &str, cases: &[(&[&str], &str)]) {
    let out = dir.join("refused");
    for (extra, needle) in cases {
        let mut args = vec![
            "train",
            data,
            "--obs-keys",
            "vel",
            "--steps",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let res = gsr(&args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(
            !res.status.success() && err.contains(needle),
            "{extra:?}: {err}"
        );
        assert!(!out.exists());
    }
}

/// `gsr gen --format lerobot` writes the demos `gsr gen` writes as robomimic
/// as a LeRobot v3.0 directory: read back, the same episodes, success flags,
/// observations and actions; weighed, the same bytes; its subsets listed by
/// `episode_index`. What it cannot write is refused before anything is.
#[test]
fn a_lerobot_recording_holds_the_robomimic_recordings_demos() {
    let dir = tmp();
    let (rm, lr) = (path(&dir, "rm.hdf5"), path(&dir, "lr"));
    let recording = [
        "gen",
        "--task",
        "pick-place",
        "--operators",
        "better=5,worse=5",
        "--seed",
        "3",
        "--keep-failed",
    ];
    ok(&[&recording[..], &["--out", s(&rm)]].concat());
    ok(&[&recording[..], &["--format", "lerobot", "--out", s(&lr)]].concat());
    let a = gsr_data::open_source(&rm, gsr_data::Format::Robomimic).unwrap();
    let b = gsr_data::open_source(&lr, gsr_data::Format::Lerobot).unwrap();
    let shape = |d: &dyn gsr_data::DatasetSource| -> Vec<(usize, Option<bool>)> {
        d.episodes().iter().map(|e| (e.frames, e.success)).collect()
    };
    assert_eq!(shape(a.as_ref()), shape(b.as_ref()));
    assert!(
        shape(b.as_ref()).iter().any(|e| e.1 == Some(false)),
        "a failed attempt"
    );
    for e in 0..a.episodes().len() {
        assert_eq!(
            a.read_actions(e).unwrap(),
            b.read_actions(e).unwrap(),
            "episode {e}"
        );
        // The gripper is the robot's state, the rest its environment.
        let (state, environment) = (
            b.read_obs("observation.state", e).unwrap(),
            b.read_obs("observation.environment_state", e).unwrap(),
        );
        assert_eq!(state, a.read_obs("gripper", e).unwrap());
        let state =
            ndarray::concatenate(ndarray::Axis(1), &[state.view(), environment.view()]).unwrap();
        let keys: Vec<ndarray::Array2<f64>> = a
            .obs_keys()
            .iter()
            .map(|k| a.read_obs(&k.name, e).unwrap())
            .collect();
        let views: Vec<_> = keys.iter().map(|k| k.view()).collect();
        assert_eq!(
            state,
            ndarray::concatenate(ndarray::Axis(1), &views).unwrap()
        );
    }
    let (wa, wb) = (path(&dir, "a.npy"), path(&dir, "b.npy"));
    ok(&["weight", s(&rm), "--out", s(&wa)]);
    ok(&["weight", s(&lr), "--out", s(&wb)]);
    assert_eq!(std::fs::read(&wa).unwrap(), std::fs::read(&wb).unwrap());
    let subsets: serde_json::Value =
        serde_json::from_slice(&std::fs::read(lr.join("meta/gsr_subsets.json")).unwrap()).unwrap();
    assert_eq!(
        subsets["failed"].as_array().map(Vec::len),
        Some(
            shape(b.as_ref())
                .iter()
                .filter(|e| e.1 == Some(false))
                .count()
        )
    );
    // An existing directory and an .hdf5 name are refused.
    for (out, says) in [(s(&lr), "already exists"), (s(&rm), "is a directory")] {
        let res = gsr(&[&recording[..], &["--format", "lerobot", "--out", out]].concat());
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(1), "{err}");
        assert!(err.contains(says), "{err}");
    }
}

/// With cameras, a LeRobot recording holds every frame of the robomimic
/// one as a PNG `image` feature, with LeRobot's per-channel statistics.
#[test]
fn a_lerobot_recording_keeps_the_cameras_as_png_frames() {
    let dir = tmp();
    let (rm, lr) = (path(&dir, "rm.hdf5"), path(&dir, "lr"));
    let recording = two_camera_gen("better=2,worse=2", "16");
    ok(&[&recording[..], &["--out", s(&rm)]].concat());
    ok(&[&recording[..], &["--format", "lerobot", "--out", s(&lr)]].concat());
    let a = gsr_data::open_source(&rm, gsr_data::Format::Robomimic).unwrap();
    let b = gsr_data::open_source(&lr, gsr_data::Format::Lerobot).unwrap();
    for (robomimic, lerobot) in TWO_CAMERAS {
        for e in 0..a.episodes().len() {
            let frames: Vec<usize> = (0..a.episodes()[e].frames).collect();
            assert_eq!(
                a.read_images(robomimic, e, &frames).unwrap(),
                b.read_images(lerobot, e, &frames).unwrap(),
                "{lerobot}, episode {e}"
            );
        }
    }
    let info = read(&lr.join("meta/info.json"));
    let camera = &info["features"]["observation.images.agentview"];
    assert_eq!(camera["dtype"], "image");
    assert_eq!(camera["shape"], serde_json::json!([16, 16, 3]));
    let stats = &read(&lr.join("meta/stats.json"))["observation.images.agentview"];
    let frames: usize = a.episodes().iter().map(|e| e.frames).sum();
    assert_eq!(stats["count"], serde_json::json!([frames]));
    // Per channel, on [0, 1], as C x 1 x 1; the mean by brute force.
    let pixels: Vec<ndarray::Array4<u8>> = (0..a.episodes().len())
        .map(|e| {
            let all: Vec<usize> = (0..a.episodes()[e].frames).collect();
            a.read_images("agentview_image", e, &all).unwrap()
        })
        .collect();
    for c in 0..3 {
        let values: Vec<f64> = pixels
            .iter()
            .flat_map(|p| {
                p.slice(ndarray::s![.., .., .., c])
                    .iter()
                    .map(|&v| v as f64 / 255.0)
                    .collect::<Vec<_>>()
            })
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let written = stats["mean"][c][0][0].as_f64().unwrap();
        assert!(
            (written - mean).abs() < 1e-9,
            "channel {c}: {written} against {mean}"
        );
        let (lo, hi) = (
            stats["min"][c][0][0].as_f64().unwrap(),
            stats["max"][c][0][0].as_f64().unwrap(),
        );
        assert!(
            lo <= stats["q50"][c][0][0].as_f64().unwrap()
                && stats["q50"][c][0][0].as_f64().unwrap() <= hi
        );
        assert!(hi <= 1.0);
    }
}

/// With `--video`, a LeRobot recording keeps each camera as one mp4 file in
/// LeRobot's v3.0 layout: read back by timestamp through the episodes
/// metadata, every frame is the robomimic recording's frame up to the
/// codec's loss (closer to it than to its neighbours), with the statistics
/// of the frames as recorded (those of the PNG recording, exactly); the
/// same command writes the same bytes; what cannot be a video is refused.
#[test]
fn a_lerobot_recording_keeps_the_cameras_as_mp4_videos() {
    let dir = tmp();
    let (rm, png) = (path(&dir, "rm.hdf5"), path(&dir, "png"));
    let recording = two_camera_gen("better=2,worse=2", "64");
    ok(&[&recording[..], &["--out", s(&rm)]].concat());
    ok(&[&recording[..], &["--format", "lerobot", "--out", s(&png)]].concat());
    let a = gsr_data::open_source(&rm, gsr_data::Format::Robomimic).unwrap();
    let mean_error = |x: &ndarray::Array4<u8>, y: ndarray::ArrayView3<u8>, i: usize| -> f64 {
        let x = x.index_axis(ndarray::Axis(0), i);
        x.iter()
            .zip(y.iter())
            .map(|(&p, &q)| (f64::from(p) - f64::from(q)).abs())
            .sum::<f64>()
            / x.len() as f64
    };
    for codec in ["av1", "h264"] {
        let lr = path(&dir, codec);
        let args = [&recording[..], &["--format", "lerobot", "--video", codec]].concat();
        ok(&[&args[..], &["--out", s(&lr)]].concat());
        let b = gsr_data::open_source(&lr, gsr_data::Format::Lerobot).unwrap();
        for (robomimic, lerobot) in TWO_CAMERAS {
            let file = lr.join(format!("videos/{lerobot}/chunk-000/file-000.mp4"));
            assert!(file.is_file(), "{}", file.display());
            for e in 0..a.episodes().len() {
                let frames: Vec<usize> = (0..a.episodes()[e].frames).collect();
                let (want, got) = (
                    a.read_images(robomimic, e, &frames).unwrap(),
                    b.read_images(lerobot, e, &frames).unwrap(),
                );
                assert_eq!(want.shape(), got.shape());
                for (i, frame) in want.outer_iter().enumerate() {
                    let own = mean_error(&got, frame, i);
                    // LeRobot's settings on 64 px renders: at most ~8 of 255.
                    assert!(own < 12.0, "{codec} {lerobot} episode {e} frame {i}: {own}");
                    // Where the frame differs from the next, the decoded
                    // frame is its own, not a neighbour.
                    if i + 1 < frames.len() {
                        let next = want.index_axis(ndarray::Axis(0), i + 1);
                        let apart = mean_error(&want, next, i);
                        if apart > 2.0 * own {
                            assert!(mean_error(&got, next, i) > own, "{codec} frame {i}");
                        }
                    }
                }
            }
            let info = read(&lr.join("meta/info.json"));
            let feature = &info["features"][lerobot];
            assert_eq!(feature["dtype"], "video");
            assert_eq!(feature["info"]["video.codec"], codec);
            assert_eq!(feature["info"]["video.fps"], 10);
            let png_stats = &read(&png.join("meta/stats.json"))[lerobot];
            assert_eq!(&read(&lr.join("meta/stats.json"))[lerobot], png_stats);
        }
        // The data file holds no camera column; the same command, the same bytes.
        let again = path(&dir, &format!("{codec}-again"));
        ok(&[&args[..], &["--out", s(&again)]].concat());
        for file in [
            "videos/observation.images.agentview/chunk-000/file-000.mp4",
            "data/chunk-000/file-000.parquet",
            "meta/episodes/chunk-000/file-000.parquet",
        ] {
            assert_eq!(
                std::fs::read(lr.join(file)).unwrap(),
                std::fs::read(again.join(file)).unwrap(),
                "{codec}: {file}"
            );
        }
    }
    // Sizes SVT-AV1 cannot take, a robomimic file, and no cameras are refused.
    let small = [
        "gen",
        "--task",
        "maze",
        "--operators",
        "better=1",
        "--images",
        "16",
        "--format",
        "lerobot",
        "--video",
    ];
    for (args, says) in [
        (
            [&small[..], &["--out", s(&path(&dir, "small"))]].concat(),
            "libsvtav1 refused 16 x 16",
        ),
        (
            [
                &recording[..],
                &["--video", "h264", "--out", s(&path(&dir, "v.hdf5"))],
            ]
            .concat(),
            "--video is for --format lerobot",
        ),
        (
            vec![
                "gen",
                "--format",
                "lerobot",
                "--video",
                "h264",
                "--out",
                s(&path(&dir, "n")),
            ],
            "--images",
        ),
    ] {
        let res = gsr(&args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert_ne!(res.status.code(), Some(0), "{err}");
        assert!(err.contains(says), "{err}");
    }
    assert!(!path(&dir, "small").exists());
}

/// `gsr gen` of maze demos of `operators` with both cameras at `size` px
/// (add `--out` and the format).
fn two_camera_gen<'a>(operators: &'a str, size: &'a str) -> [&'a str; 9] {
    [
        "gen",
        "--task",
        "maze",
        "--operators",
        operators,
        "--images",
        size,
        "--cameras",
        "agentview,eye_in_hand",
    ]
}

/// The two cameras' robomimic keys and LeRobot features.
const TWO_CAMERAS: [(&str, &str); 2] = [
    ("agentview_image", "observation.images.agentview"),
    (
        "robot0_eye_in_hand_image",
        "observation.images.robot0_eye_in_hand",
    ),
];

/// Maze demos of `operators` with both cameras at 16 px, in `dir/two.hdf5`.
fn two_camera_maze(dir: &Path, operators: &str) -> PathBuf {
    let data = dir.join("two.hdf5");
    ok(&[
        &two_camera_gen(operators, "16")[..],
        &["--out", data.to_str().unwrap()],
    ]
    .concat());
    data
}

/// `gsr train --policy-encoder tcn` sees both cameras through the
/// self-trained encoder, frozen: its job file says so, the checkpoint keeps
/// the encoder, and `gsr eval` embeds the rendered frames with it.
#[test]
fn frozen_encoder_policies_train_from_a_job_and_are_scored_from_rendered_frames() {
    let dir = tempfile::tempdir().unwrap();
    let data = two_camera_maze(dir.path(), "better=2,worse=2");
    let d = data.to_str().unwrap();
    let train = [
        "train",
        d,
        "--obs-keys",
        "vel",
        "--policy-image-keys",
        "agentview_image,robot0_eye_in_hand_image",
        "--policy-encoder",
        "tcn",
        "--hidden",
        "16",
        "--steps",
        "10",
    ];
    let job = ok(&[&train[..], &["--print-config"]].concat());
    let job = String::from_utf8_lossy(&job.stdout).to_string();
    assert!(
        job.contains("[data.frozen_encoder]") && !job.contains("[policy.vision]"),
        "{job}"
    );
    // A shorter encoder training, through the job file.
    assert_eq!(job.matches("steps = 1000").count(), 1, "{job}");
    let path = dir.path().join("job.toml");
    std::fs::write(&path, job.replace("steps = 1000", "steps = 20")).unwrap();
    let ckpt = dir.path().join("ckpt");
    let c = ckpt.to_str().unwrap();
    let train_into = |out: &Path| {
        ok(&[
            "train",
            "--config",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let first = train_into(&ckpt);
    let said = |out: &std::process::Output| {
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr)
    };
    assert!(
        said(&first).contains("embeddings cached"),
        "{}",
        said(&first)
    );
    // The same job again reads the encoders and their embeddings back from
    // the cache instead of training them, and writes the same checkpoint.
    let again = dir.path().join("again");
    let second = train_into(&again);
    assert!(
        said(&second).contains("embeddings read from the cache"),
        "{}",
        said(&second)
    );
    let same = |other: &Path| {
        for file in [
            "config.json",
            "model.safetensors",
            "frozen-encoder-0.safetensors",
            "frozen-encoder-1.safetensors",
        ] {
            assert_eq!(
                std::fs::read(ckpt.join(file)).unwrap(),
                std::fs::read(other.join(file)).unwrap(),
                "{file}"
            );
        }
    };
    same(&again);
    // An entry without its encoders (as the weights of an earlier version
    // cached it) is embedded again, to the same checkpoint.
    let text = said(&first);
    let entry = text
        .split("embeddings cached: ")
        .nth(1)
        .and_then(|rest| rest.split(".npz").next())
        .unwrap();
    for camera in 0..2 {
        std::fs::remove_file(format!("{entry}.encoder-{camera}.safetensors")).unwrap();
    }
    let third = dir.path().join("third");
    let res = train_into(&third);
    assert!(said(&res).contains("embeddings cached"), "{}", said(&res));
    same(&third);
    let config = std::fs::read_to_string(ckpt.join("config.json")).unwrap();
    let config: serde_json::Value = serde_json::from_str(&config).unwrap();
    let frozen = config["frozen"].as_array().unwrap();
    assert_eq!(frozen[1]["key"], "robot0_eye_in_hand_image");
    let dim = frozen[0]["dim"].as_u64().unwrap();
    assert_eq!(config["obs_dim"].as_u64().unwrap(), 2 + 2 * dim);
    assert_eq!(frozen[0]["encoder"]["kind"], "tcn");
    // Each camera's encoder is trained on its own frames and kept.
    for (i, camera) in frozen.iter().enumerate() {
        let file = format!("frozen-encoder-{i}.safetensors");
        assert_eq!(camera["encoder"]["file"], file.as_str());
        assert!(ckpt.join(file).is_file());
    }
    let out = ok(&["eval", "--checkpoint", c, "--rollouts", "2"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("maze / checkpoint"));
    let refused = [
        (
            &["--policy-encoder", "tcn"][..],
            "--policy-image-keys <KEY,KEY>",
        ),
        (
            &[
                "--policy-image-keys",
                "agentview_image",
                "--policy-encoder",
                "tcn",
                "--backbone",
                "resnet18",
            ][..],
            "not --policy-encoder",
        ),
        (
            &[
                "--policy-image-keys",
                "agentview_image",
                "--policy-encoder",
                "vgg",
            ][..],
            "encoder 'vgg' is not",
        ),
    ];
    refuse_train(dir.path(), d, &refused);
}

/// A dataset with cameras gets pictures in its report: the frames of the
/// suspicious edges and keyframes, from the camera asked for or the first.
#[test]
fn the_report_shows_camera_frames_of_the_chosen_camera() {
    let dir = tempfile::tempdir().unwrap();
    let data = two_camera_maze(dir.path(), "better=2,worse=2");
    let d = data.to_str().unwrap();
    let page = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["report", d, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let res = gsr(&args);
        (res, out)
    };
    let (res, out) = page("first", &[]);
    assert!(res.status.success());
    assert!(out.join("edge_frames.png").exists() && out.join("keyframes.png").exists());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("camera agentview_image"),
        "the first camera by default"
    );
    let (_, out) = page("eye", &["--report-camera", "robot0_eye_in_hand_image"]);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("camera robot0_eye_in_hand_image"));
    let (_, out) = page("none", &["--report-camera", "none"]);
    assert!(out.join("report.html").exists() && !out.join("keyframes.png").exists());
    let (res, out) = page("bad", &["--report-camera", "pos"]);
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        err.contains("not an image key") && err.contains("robot0_eye_in_hand_image"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}

/// Two maze demos with 16-pixel camera frames, in `dir/img.hdf5`.
fn image_demos(dir: &Path) -> PathBuf {
    let data = dir.join("img.hdf5");
    ok(&[
        "gen",
        "--task",
        "maze",
        "--operators",
        "better=1,worse=1",
        "--images",
        "16",
        "--out",
        data.to_str().unwrap(),
    ]);
    data
}

/// `--encoder` for the small ResNet-18 fixture.
fn small_resnet() -> String {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../gsr-learn/tests/fixtures/resnet18_w4.safetensors");
    format!("resnet18={}", weights.display())
}

/// `gsr train --weights gsr --encoder E` trains exactly what `gsr weight
/// --encoder E` and `gsr train --weights SIDECAR` train in two steps.
#[test]
fn train_weights_gsr_from_camera_frames_in_one_command() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_demos(dir.path());
    let d = data.to_str().unwrap();
    let encoder = small_resnet();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let (side, one, two) = (path("w.parquet"), path("one"), path("two"));
    ok(&["weight", d, "--encoder", &encoder, "--out", &side]);
    let steps = ["--steps", "5"];
    let mut args = vec![
        "train",
        d,
        "--weights",
        "gsr",
        "--encoder",
        &encoder,
        "--out",
        &one,
    ];
    args.extend(steps);
    ok(&args);
    let mut args = vec!["train", d, "--weights", &side, "--out", &two];
    args.extend(steps);
    ok(&args);
    let model = |dir: &str| std::fs::read(Path::new(dir).join("model.safetensors")).unwrap();
    assert_eq!(
        model(&one),
        model(&two),
        "the same weights train the same policy"
    );
    let printed = ok(&[
        "train",
        d,
        "--weights",
        "gsr",
        "--encoder",
        &encoder,
        "--print-config",
    ]);
    let job = String::from_utf8_lossy(&printed.stdout);
    assert!(
        job.contains("[weights.features.encoder]") && job.contains("kind = \"resnet\""),
        "{job}"
    );
    let res = gsr(&["train", d, "--encoder", "tcn", "--out", &path("three")]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{err}");
    assert!(err.contains("--weights gsr or iql"), "{err}");
}

/// Every weighting door builds features the same way (one builder, one
/// set of rules): `gsr weight` flags and a training job refuse the same
/// settings with the same words, and none is dropped without a word.
#[test]
fn weighting_doors_refuse_feature_settings_alike() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_demos(dir.path());
    let d = data.to_str().unwrap();
    let out = dir.path().join("w.npy");
    let refused = |args: &[&str], words: &str| {
        let res = gsr(args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(words), "{args:?}: {err}");
    };
    let no_keys = "appended to the embeddings (--obs-keys, obs_keys), and none are given";
    let w = out.to_str().unwrap();
    refused(
        &[
            "weight",
            d,
            "--encoder",
            "tcn",
            "--feature-norm",
            "zscore",
            "--out",
            w,
        ],
        no_keys,
    );
    // The same features in a job file, and with an empty key list.
    let printed = ok(&[
        "train",
        d,
        "--weights",
        "gsr",
        "--encoder",
        "tcn",
        "--print-config",
    ]);
    let job = String::from_utf8_lossy(&printed.stdout).into_owned();
    let features = "[weights.features]\n";
    assert!(job.contains(features), "{job}");
    for extra in ["norm = \"zscore\"\n", "norm = \"zscore\"\nobs_keys = []\n"] {
        let file = dir.path().join("job.toml");
        std::fs::write(&file, job.replace(features, &format!("{features}{extra}"))).unwrap();
        let trained = dir.path().join("trained");
        let (f, t) = (file.to_str().unwrap(), trained.to_str().unwrap());
        refused(&["train", "--config", f, "--out", t], no_keys);
        assert!(!trained.exists());
    }
    assert!(!out.exists());
}

/// How [`edit_cache_entry`] damages an entry.
enum EntryEdit {
    /// One frame fewer in the last episode (a consistent entry of another dataset).
    DropLastFrame,
    /// A NaN in frame 3.
    Nan,
}

/// Rewrites the embedding cache entry at `path` with `edit` applied.
fn edit_cache_entry(path: &Path, edit: EntryEdit) {
    use ndarray::s;
    let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    let mut features: Array2<f32> = npz.by_name("features").unwrap();
    let mut ends: Array1<i64> = npz.by_name("episode_ends").unwrap();
    let success: Array1<bool> = npz.by_name("success").unwrap();
    let index: Array1<i64> = npz.by_name("episode_index").unwrap();
    let provenance: Array1<u8> = npz.by_name("provenance").unwrap();
    match edit {
        EntryEdit::DropLastFrame => {
            let rows = features.nrows() - 1;
            features = features.slice(s![..rows, ..]).to_owned();
            *ends.last_mut().unwrap() -= 1;
        }
        EntryEdit::Nan => features[[3, 0]] = f32::NAN,
    }
    let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(path).unwrap());
    w.add_array("features", &features).unwrap();
    w.add_array("episode_ends", &ends).unwrap();
    w.add_array("success", &success).unwrap();
    w.add_array("episode_index", &index).unwrap();
    w.add_array("provenance", &provenance).unwrap();
    w.finish().unwrap();
}

#[test]
fn encoder_embeddings_are_cached_until_the_dataset_changes() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_demos(dir.path());
    let d = data.to_str().unwrap();
    let encoder = small_resnet();
    let cache = dir.path().join("cache");
    let c = cache.to_str().unwrap();
    let weigh = |out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        let mut args = vec![
            "weight",
            d,
            "--encoder",
            &encoder,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let res = gsr(&args);
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&res.stdout),
            String::from_utf8_lossy(&res.stderr)
        );
        (res.status.code(), text, std::fs::read(&out).ok())
    };
    let entries = || std::fs::read_dir(&cache).map_or(0, |d| d.count());
    let (code, text, first) = weigh("a.npy", &["--embed-cache", c]);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("embeddings cached"), "{text}");
    assert_eq!(entries(), 1);
    // An entry that does not fit the dataset, or holds a non-finite value,
    // is named as the cache's fault and never used.
    let entry = std::fs::read_dir(&cache)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let original = std::fs::read(&entry).unwrap();
    for (edit, needle) in [
        (EntryEdit::DropLastFrame, "other episodes or frame counts"),
        (
            EntryEdit::Nan,
            "damaged embedding cache entry (NaN at frame 3",
        ),
    ] {
        edit_cache_entry(&entry, edit);
        let (code, text, _) = weigh("bad.npy", &["--embed-cache", c]);
        assert_eq!(code, Some(1), "{text}");
        assert!(
            text.contains(needle) && !text.contains("panicked"),
            "{text}"
        );
        std::fs::write(&entry, &original).unwrap();
    }
    let (_, text, again) = weigh("b.npy", &["--embed-cache", c]);
    assert!(text.contains("embeddings read from the cache"), "{text}");
    assert_eq!(first, again, "the cached embeddings give the same weights");
    let (_, text, fresh) = weigh("c.npy", &["--no-embed-cache"]);
    assert!(!text.contains("cache"), "{text}");
    assert_eq!(first, fresh);
    // A changed dataset file is another key: embedded and cached again.
    let file = std::fs::OpenOptions::new().write(true).open(&data).unwrap();
    file.set_modified(std::time::SystemTime::now() + std::time::Duration::from_secs(5))
        .unwrap();
    drop(file);
    let (_, text, _) = weigh("d.npy", &["--embed-cache", c]);
    assert!(text.contains("embeddings cached"), "{text}");
    assert_eq!(entries(), 2);
    // A damaged entry is named, not silently used or replaced.
    for entry in std::fs::read_dir(&cache).unwrap() {
        std::fs::write(entry.unwrap().path(), b"not an npz").unwrap();
    }
    let (code, text, _) = weigh("e.npy", &["--embed-cache", c]);
    assert_eq!(code, Some(1));
    assert!(text.contains("damaged embedding cache entry"), "{text}");
    // The cache flags are for --encoder only.
    let out = dir.path().join("f.npy");
    let res = gsr(&[
        "weight",
        d,
        "--embed-cache",
        c,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("are for --encoder"));
}

#[test]
fn embed_writes_features_gsr_weight_reads_and_refuses_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let data = image_demos(dir.path());
    let d = data.to_str().unwrap();
    let npz = dir.path().join("f.npz");
    ok(&[
        "embed",
        d,
        "--tcn-steps",
        "10",
        "--out",
        npz.to_str().unwrap(),
    ]);
    let w = dir.path().join("w.parquet");
    ok(&[
        "weight",
        npz.to_str().unwrap(),
        "--out",
        w.to_str().unwrap(),
    ]);
    // One command (`--encoder` on weight) gives the weights of the two-step path.
    let encoder = small_resnet();
    let (rnpz, one, two) = (
        dir.path().join("r.npz"),
        dir.path().join("one.npy"),
        dir.path().join("two.npy"),
    );
    ok(&[
        "embed",
        d,
        "--encoder",
        &encoder,
        "--out",
        rnpz.to_str().unwrap(),
    ]);
    ok(&[
        "weight",
        rnpz.to_str().unwrap(),
        "--out",
        two.to_str().unwrap(),
    ]);
    ok(&[
        "weight",
        d,
        "--encoder",
        &encoder,
        "--out",
        one.to_str().unwrap(),
    ]);
    let read = |p: &Path| Array1::<f32>::read_npy(File::open(p).unwrap()).unwrap();
    assert_eq!(read(&one), read(&two));
    // The reduced ViT fixture's 32-wide tokens cannot split into DINOv2's heads.
    let small_vit = format!(
        "dinov2={}",
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../gsr-learn/tests/fixtures/dinov2_w32_reg.safetensors")
            .display()
    );
    for (args, needle) in [
        (vec!["embed", d, "--out", "f.txt"], "must be an .npz"),
        (vec!["embed", d, "--out", d], "must be an .npz"),
        (
            vec!["embed", d, "--image-keys", "pos", "--out", "x.npz"],
            "'pos' is not an image key",
        ),
        (
            vec!["embed", d, "--encoder", "vit", "--out", "x.npz"],
            "dinov2=PATH",
        ),
        (
            vec![
                "embed",
                d,
                "--encoder",
                "resnet18=/no/such.pt",
                "--out",
                "x.npz",
            ],
            "/no/such.pt",
        ),
        (
            vec!["embed", d, "--out", "/no/such/dir/x.npz"],
            "no such directory",
        ),
        (
            vec!["embed", d, "--encoder", &small_vit, "--out", "x.npz"],
            "not a multiple of DINOv2's 64-wide heads",
        ),
        (
            vec![
                "weight",
                d,
                "--encoder",
                "tcn",
                "--image-keys",
                "pos",
                "--out",
                "x.npy",
            ],
            "'pos' is not an image key",
        ),
    ] {
        let res = gsr(&args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.lines().count() == 1,
            "{args:?}: {err}"
        );
    }
    assert!(!Path::new("x.npz").exists());
}

/// `gsr gen --cameras agentview,eye_in_hand` records both views; `gsr embed`
/// concatenates one embedding per camera in --image-keys order (paper).
#[test]
fn two_cameras_are_recorded_and_embedded_one_after_the_other() {
    let dir = tempfile::tempdir().unwrap();
    let data = two_camera_maze(dir.path(), "better=1,worse=1");
    let d = data.to_str().unwrap();
    let encoder = small_resnet();
    let embed = |name: &str, keys: &str| {
        let out = dir.path().join(name);
        ok(&[
            "embed",
            d,
            "--encoder",
            &encoder,
            "--image-keys",
            keys,
            "--no-embed-cache",
            "--out",
            out.to_str().unwrap(),
        ]);
        gsr_data::npz::read_npz(&out).unwrap()
    };
    let both = embed("both.npz", "robot0_eye_in_hand_image,agentview_image");
    let front = embed("front.npz", "agentview_image");
    let (gsr_data::FeatureArray::F32(both), gsr_data::FeatureArray::F32(front)) =
        (both.features, front.features)
    else {
        panic!("float32 features")
    };
    let dim = front.ncols();
    assert_eq!(both.ncols(), 2 * dim);
    assert_eq!(both.slice(ndarray::s![.., dim..]), front);
    assert_ne!(
        both.slice(ndarray::s![.., ..dim]),
        front,
        "the two cameras see different pictures"
    );
    // The cameras need --images, and each is named once.
    let res = gsr(&["gen", "--cameras", "eye_in_hand", "--out", d]);
    assert_eq!(res.status.code(), Some(2));
    let res = gsr(&[
        "gen",
        "--images",
        "16",
        "--cameras",
        "agentview,agentview",
        "--out",
        dir.path().join("x.hdf5").to_str().unwrap(),
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("each camera once"));
}

/// `gsr train --policy-image-keys` trains an image policy from both cameras
/// of a dataset, its job file repeats it, and `gsr eval` renders its frames.
#[test]
fn image_policies_train_and_are_scored_from_rendered_frames() {
    let dir = tempfile::tempdir().unwrap();
    let data = two_camera_maze(dir.path(), "better=2,worse=2");
    let d = data.to_str().unwrap();
    let ckpt = dir.path().join("ckpt");
    let c = ckpt.to_str().unwrap();
    let train = [
        "train",
        d,
        "--obs-keys",
        "vel",
        "--policy-image-keys",
        "agentview_image,robot0_eye_in_hand_image",
        "--crop",
        "12",
        "--keypoints",
        "4",
        "--image-features",
        "8",
        "--hidden",
        "16",
        "--steps",
        "10",
        "--batch-size",
        "8",
    ];
    let job = ok(&[&train[..], &["--print-config"]].concat());
    let job = String::from_utf8_lossy(&job.stdout).to_string();
    assert!(
        job.contains("image_keys") && job.contains("[policy.vision]"),
        "{job}"
    );
    ok(&[&train[..], &["--out", c]].concat());
    let config = std::fs::read_to_string(ckpt.join("config.json")).unwrap();
    let config: serde_json::Value = serde_json::from_str(&config).unwrap();
    assert_eq!(config["image_keys"][1]["name"], "robot0_eye_in_hand_image");
    assert_eq!(
        config["policy"]["vision"]["crop"],
        serde_json::json!([12, 12])
    );
    let out = ok(&["eval", "--checkpoint", c, "--rollouts", "2"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("maze / checkpoint"));
    // Settings that do not go together are refused by name.
    let refused = [
        (&["--backbone", "resnet18"][..], "need --policy-image-keys"),
        (
            &["--policy-image-keys", "vel"][..],
            "'vel' is not an image key",
        ),
        (
            &["--policy-image-keys", "agentview_image", "--crop", "20x8"][..],
            "larger than the 16x16 frames",
        ),
        (
            &["--policy-image-keys", "agentview_image", "--crop", "1x"][..],
            "is not a crop",
        ),
    ];
    refuse_train(dir.path(), d, &refused);
}

#[test]
fn weight_updates_a_saved_search_to_the_weights_of_a_fresh_run() {
    let dir = tmp();
    let full = Npz::demo();
    let ends = full.ends.clone().unwrap();
    let episodes = ends.len();
    assert!(episodes >= 4, "the demo has {episodes} episodes");
    let head = episodes - 2;
    let cut = ends[head - 1] as usize;
    let prefix = Npz {
        features: Some(
            full.features
                .as_ref()
                .unwrap()
                .slice(ndarray::s![..cut, ..])
                .to_owned(),
        ),
        features_1d: None,
        ends: Some(ends.slice(ndarray::s![..head]).to_owned()),
        success: None,
    };
    let (full_npz, prefix_npz) = (path(&dir, "full.npz"), path(&dir, "prefix.npz"));
    full.write(&full_npz);
    prefix.write(&prefix_npz);
    let state = path(&dir, "search.npz");
    let res = ok(&[
        "weight",
        s(&prefix_npz),
        "--out",
        s(&path(&dir, "prefix.npy")),
        "--save-search",
        s(&state),
    ]);
    assert!(String::from_utf8_lossy(&res.stdout).contains("saved the neighbour search"));
    // Fresh on all episodes, and updated from the prefix's search (saving the
    // grown search over the old one): the same bytes.
    let fresh = path(&dir, "fresh.npy");
    ok(&["weight", s(&full_npz), "--out", s(&fresh)]);
    let updated = path(&dir, "updated.npy");
    let report = path(&dir, "updated.json");
    let res = ok(&[
        "weight",
        s(&full_npz),
        "--out",
        s(&updated),
        "--update-search",
        s(&state),
        "--save-search",
        s(&state),
        "--report",
        s(&report),
    ]);
    assert!(
        String::from_utf8_lossy(&res.stdout).contains("saved vertices reused"),
        "{}",
        String::from_utf8_lossy(&res.stdout)
    );
    assert_eq!(
        std::fs::read(&fresh).unwrap(),
        std::fs::read(&updated).unwrap()
    );
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert!(json["reused_vertices"].as_u64().unwrap() > 0);
    // The grown search serves the same dataset again, out of core too.
    let again = path(&dir, "again.npy");
    ok(&[
        "weight",
        s(&full_npz),
        "--out",
        s(&again),
        "--update-search",
        s(&state),
        "--out-of-core",
    ]);
    assert_eq!(
        std::fs::read(&fresh).unwrap(),
        std::fs::read(&again).unwrap()
    );
    // ... but not the shorter dataset it grew from.
    let res = gsr(&[
        "weight",
        s(&prefix_npz),
        "--out",
        s(&path(&dir, "x.npy")),
        "--update-search",
        s(&state),
    ]);
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        err.contains("updated from") && err.contains(&format!("holds {episodes} episodes")),
        "{err}"
    );
    assert!(!path(&dir, "x.npy").exists(), "nothing is written on error");
    // The approximate search cannot be saved; a feature file is no search.
    for (extra, expect) in [
        (
            vec!["--knn", "approx", "--save-search", s(&state)],
            "needs the exact",
        ),
        (vec!["--update-search", s(&full_npz)], "not a saved search"),
    ] {
        let y = path(&dir, "y.npy");
        let mut args = vec!["weight", s(&full_npz), "--out", s(&y)];
        args.extend(extra);
        let res = gsr(&args);
        assert_eq!(res.status.code(), Some(1));
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(err.contains(expect), "{err}");
    }
}

#[test]
fn an_update_of_a_normalised_dataset_keeps_the_saved_statistics() {
    use gsr_data::open::{LoadOptions, load};
    use gsr_data::robomimic::{DemoRecord, write_robomimic};
    let dir = tmp();
    let d = mixed_skill_demos(1500, 6, 11, &Default::default()).unwrap();
    // Columns in different units, so the z-scoring matters.
    let x =
        &d.features * &Array1::from_iter((0..d.features.ncols()).map(|j| 10f32.powi(j as i32 % 3)));
    let mut start = 0usize;
    let records: Vec<DemoRecord> = d
        .episode_ends
        .iter()
        .map(|&end| {
            let rows = x.slice(ndarray::s![start..end as usize, ..]).to_owned();
            let n = rows.nrows();
            start = end as usize;
            DemoRecord {
                obs: vec![("state".to_string(), rows)],
                images: Vec::new(),
                actions: Array2::zeros((n, 2)),
                rewards: vec![0.0; n],
                dones: vec![0; n],
                success: true,
                operator: "okay".into(),
                seed: 0,
                step_labels: None,
                final_obs: None,
            }
        })
        .collect();
    let head_eps = records.len() - 2;
    let (full, head) = (path(&dir, "full.hdf5"), path(&dir, "head.hdf5"));
    write_robomimic(&full, &records, &[], "{}").unwrap();
    write_robomimic(&head, &records[..head_eps], &[], "{}").unwrap();
    let state = path(&dir, "search.npz");
    ok(&[
        "weight",
        s(&head),
        "--out",
        s(&path(&dir, "h.npy")),
        "--save-search",
        s(&state),
    ]);
    let updated = path(&dir, "u.npy");
    let res = ok(&[
        "weight",
        s(&full),
        "--out",
        s(&updated),
        "--update-search",
        s(&state),
    ]);
    let out = String::from_utf8_lossy(&res.stdout);
    assert!(out.contains("with the saved search's statistics"), "{out}");
    // The weights of a fresh run on all demos in the saved statistics' units.
    let options = |p: &Path| LoadOptions {
        dataset: p.to_path_buf(),
        ..LoadOptions::default()
    };
    let saved_scaling = load(&options(&head)).unwrap().scaling.unwrap();
    let loaded = load(&LoadOptions {
        feature_scaling: Some(saved_scaling),
        ..options(&full)
    })
    .unwrap();
    let fresh = compute_weights(
        loaded.features.view(),
        &loaded.episodes,
        &GsrParams::default(),
        &NoProgress,
    )
    .unwrap();
    let got = Array1::<f32>::read_npy(File::open(&updated).unwrap()).unwrap();
    assert_eq!(got.to_vec(), fresh.frame_weights_f32());
    // The normalisation is the saved one's.
    let res = gsr(&[
        "weight",
        s(&full),
        "--out",
        s(&path(&dir, "m.npy")),
        "--update-search",
        s(&state),
        "--feature-norm",
        "minmax",
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("keeps its normalisation"));
}

/// A run report with its timings and memory peaks (which differ run to
/// run) taken out.
fn report_without_times(path: &Path) -> serde_json::Value {
    let mut report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    report.as_object_mut().unwrap().remove("seconds");
    report.as_object_mut().unwrap().remove("memory");
    report
}

#[test]
fn a_weighing_job_gives_the_same_outputs_from_its_flags_and_from_its_file() {
    let dir = tmp();
    let d = path(&dir, "demos.hdf5");
    ok(&[
        "gen",
        "--operators",
        "better=2,worse=3",
        "--seed",
        "4",
        "--out",
        s(&d),
    ]);
    for run in ["flags", "file"] {
        std::fs::create_dir(path(&dir, run)).unwrap();
    }
    let out = |run: &str, name: &str| path(&dir, &format!("{run}/{name}"));
    let flags = |run: &str| -> Vec<String> {
        [
            "weight",
            s(&d),
            "--filter-key",
            "worse_better",
            "--alpha",
            "0.75",
            "--beta2",
            "2",
            "--still",
            "off",
            "--normalize",
            "mean1",
            "--out",
            s(&out(run, "w.npy")),
            "--report",
            s(&out(run, "report.json")),
            "--save-search",
            s(&out(run, "search.npz")),
        ]
        .map(String::from)
        .to_vec()
    };
    let args = flags("flags");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let printed = ok(&[&args[..], &["--print-config"]].concat());
    assert!(
        !out("flags", "w.npy").exists(),
        "--print-config writes nothing"
    );
    // The job names its outputs; the file's run writes beside the flags'.
    let job = String::from_utf8(printed.stdout)
        .unwrap()
        .replace(s(&path(&dir, "flags")), s(&path(&dir, "file")));
    for needle in [
        "alpha = 0.75",
        "beta2 = 2.0",
        "still = \"off\"",
        "filter_key = \"worse_better\"",
        "normalize = \"mean1\"",
    ] {
        assert!(job.contains(needle), "{needle}: {job}");
    }
    let job_file = path(&dir, "job.toml");
    std::fs::write(&job_file, &job).unwrap();
    ok(&args);
    ok(&["weight", "--config", s(&job_file)]);
    assert_eq!(
        std::fs::read(out("flags", "w.npy")).unwrap(),
        std::fs::read(out("file", "w.npy")).unwrap()
    );
    assert_eq!(
        report_without_times(&out("flags", "report.json")),
        report_without_times(&out("file", "report.json"))
    );
    let search = |run: &str| {
        gsr_data::npz::saved_search::read_saved_search(&out(run, "search.npz")).unwrap()
    };
    assert_eq!(search("flags").search, search("file").search);
    // A job flag beside --config is refused by clap; an unknown key in the
    // file, or a job that writes nothing, names the file.
    let res = gsr(&["weight", "--config", s(&job_file), "--beta1", "3"]);
    assert_eq!(res.status.code(), Some(2));
    for (text, needle) in [
        (
            job.replace("[outputs]", "[outputs]\nweigths = \"x.npy\""),
            "weigths",
        ),
        (
            job.split("[outputs]").next().unwrap().to_string() + "[outputs]\n",
            "writes nothing",
        ),
    ] {
        let bad = path(&dir, "bad.toml");
        std::fs::write(&bad, text).unwrap();
        let res = gsr(&["weight", "--config", s(&bad)]);
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert!(
            !res.status.success() && stderr.contains("bad.toml") && stderr.contains(needle),
            "{stderr}"
        );
    }
}

#[test]
fn bench_runs_the_benchmark_binary_with_its_arguments() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tmp();
    // A stand-in for gsr-bench that shows what it was given.
    let fake = path(&dir, "fake-bench");
    std::fs::write(&fake, "#!/bin/sh\necho \"args: $*\"\nexit 3\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let res = common::command()
        .env("GSR_BENCH", &fake)
        .args(["bench", "weights", "--frames", "5", "--help", "-v"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&res.stdout),
        "args: weights --frames 5 --help -v\n"
    );
    assert_eq!(res.status.code(), Some(3), "its exit status is gsr's");
    // A GSR_BENCH naming nothing is refused by name.
    let missing = path(&dir, "nowhere");
    let res = common::command()
        .env("GSR_BENCH", &missing)
        .args(["bench", "sim"])
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&res.stderr).contains(&format!("GSR_BENCH={}", missing.display())),
        "{res:?}"
    );
    // A gsr with no gsr-bench beside it or on PATH says how to build one.
    let alone = path(&dir, "gsr");
    std::fs::copy(env!("CARGO_BIN_EXE_gsr"), &alone).unwrap();
    let res = std::process::Command::new(&alone)
        .env_remove("GSR_BENCH")
        .env("PATH", "")
        .args(["bench", "sim"])
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("cargo build --release -p gsr-bench"),
        "{res:?}"
    );
}

#[test]
fn a_ranking_job_file_writes_what_rank_writes() {
    let dir = tmp();
    let npz = path(&dir, "d.npz");
    Npz::demo().write(&npz);
    let by_flags = path(&dir, "flags.csv");
    let res = ok(&[
        "rank",
        s(&npz),
        "--out",
        s(&by_flags),
        "--beta1",
        "4",
        "--write-mask",
        "best",
        "--keep",
        "0.5",
    ]);
    assert!(
        String::from_utf8_lossy(&res.stdout).contains("episode list best ("),
        "{res:?}"
    );
    // The same run as a job file (`gsr rank --print-config`), run by `gsr weight`.
    let by_job = path(&dir, "job.csv");
    let toml = ok(&[
        "rank",
        s(&npz),
        "--out",
        s(&by_job),
        "--beta1",
        "4",
        "--write-mask",
        "kept",
        "--keep",
        "0.5",
        "--print-config",
    ]);
    let toml = String::from_utf8_lossy(&toml.stdout).into_owned();
    assert!(
        toml.contains("ranking = ") && toml.contains("[outputs.keep]"),
        "{toml}"
    );
    assert!(!by_job.exists(), "printing the job runs nothing");
    let job = path(&dir, "rank.toml");
    std::fs::write(&job, toml).unwrap();
    ok(&["weight", "--config", s(&job)]);
    assert_eq!(
        std::fs::read(&by_flags).unwrap(),
        std::fs::read(&by_job).unwrap()
    );
    let list = |name: &str| read(&path(&dir, &format!("{name}.json")))["episodes"].clone();
    assert_eq!(list("best"), list("kept"));
    // A flag beside a job file would be ignored, so it is refused.
    let res = gsr(&["weight", "--config", s(&job), "--hindsight", "0.3"]);
    assert_eq!(res.status.code(), Some(2), "{res:?}");
}
