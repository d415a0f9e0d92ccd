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
    let mut child = common::command()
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

/// Every `.gsr-*` temporary, staged or backup file left in `dir`.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".gsr-"))
        .collect()
}

#[test]
fn a_search_read_by_update_search_is_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.npz");
    npz(&input);
    // A saved search under an .npy name, so that --out may name it.
    let (i, search) = (input.to_str().unwrap(), dir.path().join("search.npy"));
    let s = search.to_str().unwrap();
    let w = dir.path().join("w.npy");
    let w = w.to_str().unwrap();
    common::ok(&["weight", i, "--out", w, "--save-search", s]);
    let saved = std::fs::read(&search).unwrap();
    for args in [
        vec!["weight", i, "--update-search", s, "--out", s],
        vec!["weight", i, "--update-search", s, "--out", w, "--report", s],
    ] {
        refused(&args, "is an input of this command");
    }
    assert_eq!(
        std::fs::read(&search).unwrap(),
        saved,
        "the search is intact"
    );
    // Updating a search in place is what --save-search on its path asks for.
    common::ok(&[
        "weight",
        i,
        "--update-search",
        s,
        "--save-search",
        s,
        "--out",
        w,
    ]);
}

/// A small robomimic file of the built-in maze.
fn robomimic_demos(dir: &Path) -> std::path::PathBuf {
    let data = dir.join("demos.hdf5");
    common::ok(&[
        "gen",
        "--task",
        "maze",
        "--operators",
        "better=4,worse=4",
        "--out",
        data.to_str().unwrap(),
    ]);
    data
}

#[test]
fn a_dataset_gets_its_mask_last_and_only_when_every_output_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let data = robomimic_demos(dir.path());
    let d = data.to_str().unwrap();
    let before = std::fs::read(&data).unwrap();
    // The ranking cannot be written (no such directory, or a directory is
    // in its place): the command fails and the dataset has no new key.
    let occupied = dir.path().join("occupied.csv");
    std::fs::create_dir(&occupied).unwrap();
    for out in [dir.path().join("no/such/dir/rank.csv"), occupied.clone()] {
        let res = common::gsr(&[
            "rank",
            d,
            "--out",
            out.to_str().unwrap(),
            "--write-mask",
            "keep",
        ]);
        assert_eq!(
            res.status.code(),
            Some(1),
            "{}",
            String::from_utf8_lossy(&res.stderr)
        );
        assert_eq!(
            std::fs::read(&data).unwrap(),
            before,
            "the dataset is unchanged"
        );
        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
    }
}

#[test]
fn concurrent_masks_on_one_dataset_are_all_kept() {
    let dir = tempfile::tempdir().unwrap();
    let data = robomimic_demos(dir.path());
    let d = data.to_str().unwrap();
    let names = ["one", "two", "three"];
    let children: Vec<_> = names
        .iter()
        .map(|name| {
            let out = dir.path().join(format!("{name}.csv"));
            common::command()
                .args([
                    "rank",
                    d,
                    "--out",
                    out.to_str().unwrap(),
                    "--write-mask",
                    name,
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for child in children {
        let res = child.wait_with_output().unwrap();
        assert!(
            res.status.success(),
            "{}",
            String::from_utf8_lossy(&res.stderr)
        );
    }
    for name in names {
        let w = dir.path().join(format!("{name}.npy"));
        common::ok(&[
            "weight",
            d,
            "--filter-key",
            name,
            "--out",
            w.to_str().unwrap(),
        ]);
    }
    assert!(
        leftovers(dir.path()).is_empty(),
        "{:?}",
        leftovers(dir.path())
    );
}

#[test]
fn a_signal_removes_staged_and_temporary_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.npz");
    npz(&input);
    // The signal comes while the run has a staged or temporary file (the
    // weights staged while the report pages are drawn): the run ends with
    // status 130 and leaves nothing behind.
    for signal in ["-INT", "-TERM"] {
        let out = dir.path().join("w.npy");
        let pages = dir.path().join("report");
        let mut child = common::command()
            .args([
                "weight",
                input.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--report-dir",
                pages.to_str().unwrap(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        while leftovers(dir.path()).is_empty() {
            assert!(
                child.try_wait().unwrap().is_none(),
                "ended before staging anything"
            );
            assert!(
                t0.elapsed().as_secs() < 60,
                "nothing staged within a minute"
            );
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        let res = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(
            res.status.code(),
            Some(130),
            "{signal}: {:?} {err}",
            res.status
        );
        assert!(
            err.contains("interrupted") && !err.contains("panicked"),
            "{err}"
        );
        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
        assert!(!out.exists() && !pages.exists(), "no partial outputs");
    }
}
