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

#[allow(unused_imports)] // each test file compiles this module; not all use it
pub use provenance::assert_provenance;

mod provenance;
