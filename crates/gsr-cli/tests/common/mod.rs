//! Running the `gsr` binary, shared by the CLI test files.

use std::process::{Command, Output};

/// A cache directory of this test process's own, so the tests never write
/// into the user's cache.
fn cache_dir() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().expect("a temp dir"))
        .path()
}

/// The `gsr` binary, with the test process's own cache directory and
/// HDF5's file locks off. The tests write HDF5 files in this process while
/// other test threads start `gsr` children; a child forked while a file is
/// open for writing inherits its descriptor (HDF5 opens without
/// close-on-exec) and with it the file's lock, for as long as it runs, so a
/// later `gsr` reading that file would find it locked. Nothing in the tests
/// writes one file from two processes.
pub fn command() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_gsr"));
    command
        .env("GSR_CACHE_DIR", cache_dir())
        .env("HDF5_USE_FILE_LOCKING", "FALSE");
    command
}

/// Runs `gsr` with `args`.
pub fn gsr(args: &[&str]) -> Output {
    command().args(args).output().expect("run gsr")
}

/// Runs `gsr` and asserts that it succeeded, showing its stderr otherwise.
#[allow(dead_code)] // each test file compiles this module; not all use it
pub fn ok(args: &[&str]) -> Output {
    let res = gsr(args);
    assert!(
        res.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    res
}

/// Checks the provenance a results file carries: this build (version,
/// commit when built from git), a UTC date, the CPU, the threads, the
/// command (holding `subcommand`) and `datasets` dataset fingerprints.
#[allow(dead_code)] // each test file compiles this module; not all use it
pub fn assert_provenance(p: &serde_json::Value, subcommand: &str, datasets: usize) {
    assert_eq!(p["build"]["version"], env!("CARGO_PKG_VERSION"), "{p}");
    if let Some(commit) = p["build"]["commit"].as_str() {
        assert_eq!(commit.len(), 40, "{p}");
    }
    let date = p["date"].as_str().unwrap();
    assert!(date.len() == 20 && date.ends_with('Z'), "{p}");
    assert!(!p["cpu"].as_str().unwrap().is_empty(), "{p}");
    assert!(p["threads"].as_u64().unwrap() >= 1, "{p}");
    let command: Vec<&str> = p["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert!(command.contains(&subcommand), "{p}");
    let prints = p["datasets"].as_array().unwrap();
    assert_eq!(prints.len(), datasets, "{p}");
    for d in prints {
        assert_eq!(d["lengths_sha256"].as_str().unwrap().len(), 64, "{p}");
        assert!(
            d["frames"].as_u64().unwrap() > 0 && d["bytes"].as_u64().unwrap() > 0,
            "{p}"
        );
    }
}
