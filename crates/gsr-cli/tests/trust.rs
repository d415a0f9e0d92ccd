//! Promises about inputs and outputs, each tried the way a careless or
//! hostile user would break it: outputs never destroy inputs, all outputs of
//! a command appear together or not at all, damaged size declarations are
//! refused instead of aborting, a closed pipe ends the command quietly.

mod common;
use common::gsr;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use gsr_env::synthetic::mixed_skill_demos;
use ndarray::Array1;
use ndarray_npy::NpzWriter;

fn npz(path: &Path) {
    let d = mixed_skill_demos(600, 4, 1, &Default::default()).unwrap();
    let mut w = NpzWriter::new(std::fs::File::create(path).unwrap());
    w.add_array("features", &d.features).unwrap();
    w.add_array("episode_ends", &Array1::from(d.episode_ends))
        .unwrap();
    w.finish().unwrap();
}

fn refused(args: &[&str], needle: &str) {
    let res = gsr(args);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{args:?}: {err}");
    assert!(
        err.contains(needle) && err.lines().count() == 1,
        "{args:?}: {err}"
    );
}

#[test]
fn outputs_never_destroy_inputs() {
    let dir = tempfile::tempdir().unwrap();
    // An .npz under an .npy name, as `--format npz` allows.
    let input = dir.path().join("in.npy");
    npz(&input);
    let before = std::fs::read(&input).unwrap();
    let i = input.to_str().unwrap();
    let link = dir.path().join("link.npy");
    std::os::unix::fs::symlink(&input, &link).unwrap();
    let dotted = dir.path().join("x/../in.npy");
    std::fs::create_dir(dir.path().join("x")).unwrap();
    let w = dir.path().join("w.npy");
    let w = w.to_str().unwrap();
    for args in [
        vec!["weight", i, "--format", "npz", "--out", i],
        vec![
            "weight",
            i,
            "--format",
            "npz",
            "--out",
            link.to_str().unwrap(),
        ],
        vec!["weight", i, "--format", "npz", "--out", w, "--report", i],
        vec![
            "weight",
            i,
            "--format",
            "npz",
            "--out",
            w,
            "--report",
            dotted.to_str().unwrap(),
        ],
    ] {
        refused(&args, "is an input of this command");
    }
    refused(
        &["weight", i, "--format", "npz", "--out", w, "--report", w],
        "is also the output",
    );
    assert_eq!(
        std::fs::read(&input).unwrap(),
        before,
        "the input is intact"
    );
    assert!(!Path::new(w).exists());
}

#[test]
fn a_failing_output_leaves_no_other_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.npz");
    npz(&input);
    let w = dir.path().join("w.npy");
    let report = dir.path().join("no/such/dir/report.json");
    let res = gsr(&[
        "weight",
        input.to_str().unwrap(),
        "--out",
        w.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(res.status.code(), Some(1));
    assert!(!w.exists(), "--out must not appear when --report fails");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "only the input is left: {left:?}");
}

/// An .npz whose `features` header declares `shape` over a few bytes of data.
fn lying_npz(path: &Path, shape: &str) {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let options = zip::write::SimpleFileOptions::default();
    for (name, descr, shape, data) in [
        ("features.npy", "<f4", shape, vec![0u8; 64]),
        (
            "episode_ends.npy",
            "<i8",
            "(1,)",
            16i64.to_le_bytes().to_vec(),
        ),
    ] {
        let mut header =
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        zip.start_file(name, options).unwrap();
        zip.write_all(b"\x93NUMPY\x01\x00").unwrap();
        zip.write_all(&(header.len() as u16).to_le_bytes()).unwrap();
        zip.write_all(header.as_bytes()).unwrap();
        zip.write_all(&data).unwrap();
    }
    zip.finish().unwrap();
}

#[test]
fn enormous_declared_sizes_are_refused_not_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.npy");
    for shape in ["(1000000000000, 1000000)", "(4000000000, 4)", "(17, 1)"] {
        let input = dir.path().join("lying.npz");
        lying_npz(&input, shape);
        let res = gsr(&[
            "weight",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(1), "{shape}: {err}");
        assert!(
            err.contains("features") && err.lines().count() == 1,
            "{shape}: {err}"
        );
    }
}

#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.npz");
    npz(&input);
    let out = dir.path().join("w.npy");
    let mut child = Command::new(env!("CARGO_BIN_EXE_gsr"))
        .args([
            "weight",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let res = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
    assert_eq!(res.status.code(), Some(0), "{err}");
}
