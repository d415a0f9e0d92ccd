//! Running the `gsr` binary, shared by the CLI test files.

use std::process::{Command, Output};

/// Runs `gsr` with `args`.
pub fn gsr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gsr"))
        .args(args)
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
