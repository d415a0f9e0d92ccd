//! Running the `gsr` binary, shared by the CLI test files.

use std::process::{Command, Output};

/// A cache directory of this test process's own, so the tests never write
/// into the user's cache.
fn cache_dir() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().expect("a temp dir"))
        .path()
}

/// Runs `gsr` with `args`.
pub fn gsr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gsr"))
        .args(args)
        .env("GSR_CACHE_DIR", cache_dir())
        .output()
        .expect("run gsr")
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
