//! End-to-end tests of the `gsr-bench` binary.

#[path = "../../gsr-cli/tests/common/provenance.rs"]
mod provenance;

use std::path::Path;
use std::process::Output;

use gsr_pipeline::weigh::{Outputs, WeighJob};
use gsr_pipeline::{DataSpec, Quiet};

/// Runs `gsr-bench` with `args`.
fn bench(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_gsr-bench"))
        .args(args)
        .output()
        .expect("run gsr-bench")
}

/// Runs `gsr-bench` and asserts that it succeeded; its standard output.
fn ok(args: &[&str]) -> String {
    let res = bench(args);
    assert!(
        res.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    String::from_utf8_lossy(&res.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn weights_prints_stages_and_gemm_ratio() {
    let out = ok(&["weights", "--frames", "3000", "--dim", "16"]);
    for needle in [
        "knn",
        "edges",
        "retrieval",
        "peak RSS",
        "raw f32 GEMM",
        "GSR total / GEMM",
    ] {
        assert!(out.contains(needle), "{needle} missing in: {out}");
    }
    // The dense mix: few placements and hesitant operators give far more
    // augmented edges per vertex from the same frame budget.
    let edges = |out: &str| -> f64 {
        let graph = out.lines().find(|l| l.starts_with("graph:")).unwrap();
        let words: Vec<&str> = graph.split_whitespace().collect();
        let at = |word: &str| words.iter().position(|w| w.starts_with(word)).unwrap();
        let vertices: f64 = words[at("vertices") - 1].parse().unwrap();
        let augmented: f64 = words[at("augmented") - 1].parse().unwrap();
        augmented / vertices
    };
    let dense = ok(&[
        "weights",
        "--frames",
        "3000",
        "--dim",
        "16",
        "--no-gemm",
        "--placements",
        "2",
        "--hesitation",
        "1",
    ]);
    assert!(dense.contains("hesitation 1, placements 2"), "{dense}");
    assert!(edges(&dense) > 2.0 * edges(&out), "{dense}\n{out}");
    let res = bench(&["weights", "--hesitation=-1", "--frames", "100"]);
    assert_eq!(res.status.code(), Some(1), "negative hesitation is refused");
    assert!(String::from_utf8_lossy(&res.stderr).contains("hesitation"));
}

#[test]
fn weights_out_of_core_keeps_its_file_and_weighs_the_graph_the_file_gives() {
    let dir = tempfile::tempdir().unwrap();
    let npz = dir.path().join("synthetic.npz");
    let report = dir.path().join("bench.json");
    let out = ok(&[
        "weights",
        "--frames",
        "4000",
        "--dim",
        "12",
        "--scenes",
        "3",
        "--out-of-core",
        s(&npz),
        "--report",
        s(&report),
    ]);
    assert!(
        out.contains("scenes 3") && out.contains("block by block") && out.contains("peak RSS"),
        "{out}"
    );
    let bench_report = read(&report);
    provenance::assert_provenance(&bench_report["provenance"], "weights", 0);
    // The file is kept, and a second run refuses to overwrite it.
    let again = bench(&["weights", "--frames", "100", "--out-of-core", s(&npz)]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
    // A weighting job on the file, out of core, weighs the same graph.
    let weight_report = dir.path().join("weight.json");
    let mut job = WeighJob::new(DataSpec::new(&npz));
    job.search.out_of_core = true;
    job.outputs = Outputs {
        report: Some(weight_report.clone()),
        ..Outputs::default()
    };
    job.run(None, &Quiet).unwrap();
    let weighed = read(&weight_report);
    for key in ["vertices", "augmented_edges", "frame_weight"] {
        assert_eq!(bench_report[key], weighed[key], "{key}");
    }
}

#[test]
fn weights_times_an_update_that_equals_the_fresh_run() {
    let out = ok(&[
        "weights",
        "--frames",
        "3000",
        "--no-gemm",
        "--update-added",
        "0.2",
    ]);
    assert!(
        out.contains("update: the weights equal the fresh run's"),
        "{out}"
    );
    let res = bench(&["weights", "--frames", "300", "--update-added", "1.5"]);
    assert_eq!(res.status.code(), Some(1));
}

#[test]
fn train_and_sim_print_rates() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("train.json");
    let out = ok(&[
        "train",
        "--steps",
        "3",
        "--calls",
        "3",
        "--report",
        s(&report),
    ]);
    assert!(
        out.contains("steps/s") && out.contains("ms per executed action"),
        "{out}"
    );
    assert!(out.contains("mlp:") && out.contains("diffusion:"), "{out}");
    // The timings for train_speed.py: each policy with its sizes and batch,
    // beside the run's provenance.
    let file = read(&report);
    provenance::assert_provenance(&file["provenance"], "train", 0);
    let timings = &file["results"];
    assert_eq!(timings[0]["policy"]["net"]["kind"], "mlp");
    assert_eq!(timings[1]["batch_size"], 64);
    assert!(timings[1]["ms_per_step"].as_f64().unwrap() > 0.0);
    let out = ok(&["sim", "--steps", "2000"]);
    assert!(out.contains("pick-place") && out.contains("maze"), "{out}");
}
