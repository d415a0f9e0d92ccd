//! `gsr study` and `gsr rank` end to end on small maze datasets: a study
//! writes the shared results schema and its figures, continues without
//! redoing finished runs and refuses other settings in its directory; a
//! ranking puts the better operator's demos first and writes the mask of
//! the demos to keep without touching anything else.

mod common;
use common::{gsr, ok};

use std::path::Path;

use ndarray::Array1;
use ndarray_npy::ReadNpyExt;

use gsr_data::DatasetSource;
use gsr_data::robomimic::Robomimic;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn study_flags(out: &Path) -> Vec<String> {
    [
        "study",
        "--task",
        "maze",
        "--out",
        s(out),
        "--demos",
        "6",
        "--seeds",
        "1",
        "--rollouts",
        "2",
        "--steps",
        "30",
        "--beta1",
        "0.5,2",
        "--beta2",
        "1",
        "--alpha",
        "1,1.5",
        "--subsets",
        "worse_better20,4+1",
        // The paper's settings, independent of the defaults.
        "--at-alpha",
        "1",
        "--at-beta2",
        "1",
        "--failed",
        "reach",
        "--hindsight",
        "0",
    ]
    .map(String::from)
    .to_vec()
}

/// The flags of [`study_flags`] cut to beta1 2 and the given alphas on
/// `worse_better20` alone.
fn one_setting(out: &Path, alpha: &str) -> Vec<String> {
    let mut flags = study_flags(out);
    for (flag, value) in [
        ("--beta1", "2"),
        ("--alpha", alpha),
        ("--subsets", "worse_better20"),
    ] {
        let at = flags.iter().position(|f| f == flag).unwrap();
        flags[at + 1] = value.into();
    }
    flags
}

fn run(flags: &[String]) -> std::process::Output {
    ok(&flags.iter().map(String::as_str).collect::<Vec<_>>())
}

fn records(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn a_study_writes_results_and_figures_and_continues_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let flags = study_flags(&out);
    run(&flags);
    // BC and three settings (beta1 0.5 and 2 at alpha 1; alpha 1.5 at the
    // base betas; alpha 1 at the base betas is not repeated) on two subsets.
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let results = gsr_env::Results::from_json(&text).unwrap();
    assert_eq!(results.runs.len(), 2 * 4);
    // Where the runs came from: one fingerprint per subset.
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    common::assert_provenance(&json["provenance"], "study", 2);
    let methods: Vec<&str> = results.runs[..4]
        .iter()
        .map(|r| r.method.as_str())
        .collect();
    assert_eq!(
        methods,
        [
            "BC",
            "GSR a=1 b1=0.5 b2=1 still=0.25",
            "GSR a=1 b1=2 b2=1 still=0.25",
            "GSR a=1.5 b1=2 b2=1 still=0.25"
        ]
    );
    assert_eq!(results.runs[4].subset.as_deref(), Some("worse4_better1"));
    for f in [
        "study.md",
        "study.html",
        "settings.json",
        "beta-worse_better20.png",
        "alpha-worse4_better1.png",
        "weights-worse_better20.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The count subset is a filter key of the study's dataset: the first 4
    // worse and the first better demo.
    let data = Robomimic::open(&out.join("demos.hdf5")).unwrap();
    let picked = data.filter("worse4_better1").unwrap();
    let operators: Vec<_> = picked
        .iter()
        .map(|&e| data.episodes()[e].operator.clone().unwrap())
        .collect();
    assert_eq!(operators.iter().filter(|o| *o == "worse").count(), 4);
    assert_eq!(operators.iter().filter(|o| *o == "better").count(), 1);
    drop(data);
    // Run again with the same flags: every run is read back (a retrained
    // run would record a new training time), the outputs are written again.
    let before = records(&out);
    assert_eq!(before.len(), 8);
    std::fs::remove_file(out.join("study.md")).unwrap();
    run(&flags);
    assert_eq!(records(&out), before);
    assert!(out.join("study.md").is_file());
    // Other settings in the same directory, or a directory of other files,
    // are refused before any work.
    let mut other = flags.clone();
    let steps = other.iter().position(|f| f == "--steps").unwrap();
    other[steps + 1] = "31".into();
    let res = gsr(&other.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("other settings"));
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let res = gsr(&study_flags(dir.path())
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("holds no study"));
    // A count subset larger than the generated demos is named.
    let mut big = study_flags(&dir.path().join("big"));
    let subsets = big.iter().position(|f| f == "--subsets").unwrap();
    big[subsets + 1] = "9+1".into();
    let res = gsr(&big.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("9 successful worse demos"), "{err}");
}

#[test]
fn auto_settings_are_study_settings_recorded_at_the_value_they_chose() {
    for (name, auto_method) in [
        ("alpha", "GSR a=auto b1=2 b2=1 still=0.25"),
        ("beta2", "GSR a=1 b1=2 b2=auto still=0.25"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("study");
        let mut flags = one_setting(&out, if name == "alpha" { "1,auto" } else { "1" });
        if name == "beta2" {
            let at = flags.iter().position(|f| f == "--beta2").unwrap();
            flags[at + 1] = "1,auto".into();
        }
        run(&flags);
        let text = std::fs::read_to_string(out.join("results.json")).unwrap();
        let results = gsr_env::Results::from_json(&text).unwrap();
        let methods: Vec<&str> = results.runs.iter().map(|r| r.method.as_str()).collect();
        assert_eq!(methods, ["BC", "GSR a=1 b1=2 b2=1 still=0.25", auto_method]);
        // The setting's value is what `gsr weight --NAME auto` chooses on the
        // subset at the study's other settings.
        let report = dir.path().join("auto.json");
        let (alpha, beta2) = if name == "alpha" {
            ("auto", "1")
        } else {
            ("1", "auto")
        };
        ok(&[
            "weight",
            s(&out.join("demos.hdf5")),
            "--filter-key",
            "worse_better20",
            "--alpha",
            alpha,
            "--beta2",
            beta2,
            "--failed",
            "reach",
            "--hindsight",
            "0",
            "--out",
            s(&dir.path().join("auto.npy")),
            "--report",
            s(&report),
        ]);
        let weighed: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        let chosen = weighed[format!("{name}_choice")][name].as_f64().unwrap();
        let settings: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("settings.json")).unwrap()).unwrap();
        let used: Vec<Option<f64>> = settings
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r[format!("{name}_used")].as_f64())
            .collect();
        assert_eq!(used, [None, Some(1.0), Some(chosen)], "{name}");
        let md = std::fs::read_to_string(out.join("study.md")).unwrap();
        assert!(md.contains(&format!("| auto ({chosen}) |")), "{md}");
        if name == "alpha" {
            assert!(out.join("alpha-worse_better20.png").is_file());
        }
        // Continued with the same flags, the study reads every run back.
        let before = records(&out);
        run(&flags);
        assert_eq!(records(&out), before, "{name}");
    }
}

/// `--images` with `--encoder` weighs every setting by the camera frames'
/// embeddings, exactly as `gsr weight --encoder` does on the study's demos,
/// while the policies keep the low-dim keys.
#[test]
fn a_study_can_weigh_by_camera_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let encoder = format!(
        "resnet18={}",
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../gsr-learn/tests/fixtures/resnet18_w4.safetensors")
            .display()
    );
    let mut flags = one_setting(&out, "1");
    flags.extend(["--images", "16", "--encoder", &encoder].map(String::from));
    run(&flags);
    // The GSR run's job weighs by the encoder; no policy sees a camera.
    for (name, record) in records(&out) {
        let record: serde_json::Value = serde_json::from_slice(&record).unwrap();
        let job = &record["job"];
        assert!(job["data"]["image_keys"].is_null(), "{name}: {job}");
        if name.contains("gsr") {
            let encoder = &job["weights"]["features"]["encoder"];
            assert!(encoder.is_object(), "{name}: {job}");
        }
    }
    // Its weights are those of `gsr weight --encoder` on the subset, not
    // those of the low-dim keys: the table's better share tells them apart.
    let data = out.join("demos.hdf5");
    let subset = gsr_pipeline::read_demos(
        &gsr_pipeline::DataSpec::new(&data).with_filter_key("worse_better20"),
    )
    .unwrap();
    let share = |extra: &[&str]| {
        let npy = dir.path().join("w.npy");
        let mut args = vec![
            "weight",
            s(&data),
            "--filter-key",
            "worse_better20",
            "--beta1",
            "2",
            "--alpha",
            "1",
            "--beta2",
            "1",
            "--failed",
            "reach",
            "--hindsight",
            "0",
            "--out",
            s(&npy),
        ];
        args.extend(extra);
        ok(&args);
        let w = Array1::<f32>::read_npy(std::fs::File::open(&npy).unwrap()).unwrap();
        let mut at = 0;
        let (mut better, mut total) = (0.0, 0.0);
        for (episode, operator) in subset.demos.episodes.iter().zip(&subset.operators) {
            let sum: f64 = w
                .slice(ndarray::s![at..at + episode.1.len()])
                .iter()
                .map(|&x| f64::from(x))
                .sum();
            at += episode.1.len();
            total += sum;
            if operator.as_deref() == Some("better") {
                better += sum;
            }
        }
        assert_eq!(at, w.len());
        format!("{:.1}%", 100.0 * better / total)
    };
    let (from_frames, from_state) = (share(&["--encoder", &encoder]), share(&[]));
    assert_ne!(
        from_frames, from_state,
        "the check must tell the features apart"
    );
    let md = std::fs::read_to_string(out.join("study.md")).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| GSR a=1 b1=2 b2=1 still=0.25 |"))
        .unwrap_or_else(|| panic!("{md}"));
    assert!(
        row.contains(&format!("| {from_frames} |")),
        "{row} vs {from_frames}"
    );
    // The encoder needs frames to embed.
    let res = gsr(&[
        "study",
        "--task",
        "maze",
        "--out",
        s(&dir.path().join("none")),
        "--encoder",
        "tcn",
    ]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{err}");
    assert!(err.contains("--encoder needs --images"), "{err}");
    assert!(!dir.path().join("none").exists());
}

#[test]
fn a_count_subset_can_mix_in_failed_attempts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let mut flags = study_flags(&out);
    for (flag, value) in [
        ("--task", "pick-place"),
        ("--beta1", "2"),
        ("--alpha", "1"),
        ("--steps", "20"),
        ("--subsets", "4+1+2"),
    ] {
        let at = flags.iter().position(|f| f == flag).unwrap();
        flags[at + 1] = value.into();
    }
    flags.extend(["--design".into(), "grid".into()]);
    run(&flags);
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let results = gsr_env::Results::from_json(&text).unwrap();
    assert_eq!(results.runs.len(), 2);
    assert_eq!(
        results.runs[0].subset.as_deref(),
        Some("worse4_better1_failed2")
    );
    // The subset is 4 successful worse demos, 1 better and 2 failed attempts.
    let data = Robomimic::open(&out.join("demos.hdf5")).unwrap();
    let picked = data.filter("worse4_better1_failed2").unwrap();
    let failed = picked
        .iter()
        .filter(|&&e| data.episodes()[e].success == Some(false))
        .count();
    assert_eq!((picked.len(), failed), (7, 2));
    drop(data);
    // More failed attempts than the operators made are named.
    let subsets = flags.iter().position(|f| f == "--subsets").unwrap() + 1;
    let mut many = flags.clone();
    many[4] = s(&dir.path().join("many")).to_string();
    many[subsets] = "4+1+500".into();
    let res = gsr(&many.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("500 failed attempts"), "{err}");
    let mut bad = flags;
    bad[4] = s(&dir.path().join("bad")).to_string();
    bad[subsets] = "4+1+2+3".into();
    let res = gsr(&bad.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("WORSE+BETTER+FAILED"));
}

#[test]
fn rank_puts_better_demos_first_and_writes_the_mask_to_keep() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("maze.hdf5");
    ok(&[
        "gen",
        "--task",
        "maze",
        "--operators",
        "better=6,worse=6",
        "--out",
        s(&data),
    ]);
    let csv = dir.path().join("rank.csv");
    ok(&[
        "rank",
        s(&data),
        "--out",
        s(&csv),
        "--write-mask",
        "keep",
        "--keep",
        "0.5",
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&header[..4], ["rank", "episode_index", "name", "operator"]);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 12);
    // Best first by mean weight; the better operator fills the top half
    // more than the bottom one.
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let means: Vec<f64> = rows
        .iter()
        .map(|r| r[col("mean_weight")].parse().unwrap())
        .collect();
    assert!(means.windows(2).all(|w| w[0] >= w[1]), "{means:?}");
    let better_top = rows[..6]
        .iter()
        .filter(|r| r[col("operator")] == "better")
        .count();
    assert!(better_top >= 4, "{better_top} better demos in the top half");
    // The mask lists the top half by name.
    let file = Robomimic::open(&data).unwrap();
    let kept = file.filter("keep").unwrap();
    let mut top: Vec<usize> = rows[..6]
        .iter()
        .map(|r| r[col("episode_index")].parse().unwrap())
        .collect();
    top.sort_unstable();
    assert_eq!(kept, top);
    drop(file);
    // The same name again is refused and changes nothing.
    let before = std::fs::read(&data).unwrap();
    let res = gsr(&[
        "rank",
        s(&data),
        "--out",
        s(&dir.path().join("again.csv")),
        "--write-mask",
        "keep",
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&res.stderr).contains("mask/keep exists"));
    assert_eq!(std::fs::read(&data).unwrap(), before);
    assert!(!dir.path().join("again.csv").exists());
    // Other formats get an episode list beside the ranking; parquet works.
    let npz = dir.path().join("f.npz");
    let demos = gsr_env::synthetic::mixed_skill_demos(1200, 12, 7, &Default::default()).unwrap();
    let episodes = demos.episode_ends.len();
    let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&npz).unwrap());
    w.add_array("features", &demos.features).unwrap();
    w.add_array("episode_ends", &ndarray::Array1::from(demos.episode_ends))
        .unwrap();
    w.finish().unwrap();
    let pq = dir.path().join("rank.parquet");
    ok(&[
        "rank",
        s(&npz),
        "--out",
        s(&pq),
        "--write-mask",
        "best",
        "--keep",
        "0.25",
    ]);
    let list: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("best.json")).unwrap())
            .unwrap();
    let expected = (episodes as f64 * 0.25).ceil() as usize;
    assert_eq!(list["episodes"].as_array().unwrap().len(), expected);
    assert!(pq.is_file());
}

#[test]
fn study_and_rank_help_name_every_option_with_its_default() {
    let help = String::from_utf8_lossy(&ok(&["study", "--help"]).stdout).into_owned();
    for text in [
        "--subsets",
        "[default: worse_better20]",
        "[default: 0.5 1 2 4 8]",
        "[default: 0.25 1 4]",
        "[default: 0.5 0.75 1 1.25 1.5]",
        "[default: axes]",
        "--no-bc",
        "[default: gsr-study]",
        "--images",
        "--encoder",
        "[default: agentview]",
    ] {
        assert!(help.contains(text), "{text} missing from gsr study --help");
    }
    let help = String::from_utf8_lossy(&ok(&["rank", "--help"]).stdout).into_owned();
    for text in ["--write-mask", "--keep", "[default: 0.8]", "--beta1"] {
        assert!(help.contains(text), "{text} missing from gsr rank --help");
    }
}
