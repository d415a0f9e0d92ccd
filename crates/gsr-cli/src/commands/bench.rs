//! `gsr bench ...`: the developer benchmarks live in their own binary
//! (crates/gsr-bench), so the product carries none of their code or of
//! their dependencies; this runs that binary with the arguments as given.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};

/// The environment variable that names the benchmark binary to run.
pub const BENCH_BINARY_ENV: &str = "GSR_BENCH";

/// The benchmark binary's file name on this platform.
fn file_name() -> String {
    format!("gsr-bench{}", std::env::consts::EXE_SUFFIX)
}

/// Where `gsr-bench` is: the file GSR_BENCH names, else the one beside this
/// `gsr` (where cargo builds both), else the first on PATH.
fn locate() -> Result<PathBuf> {
    if let Some(named) = std::env::var_os(BENCH_BINARY_ENV).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(named);
        if !path.is_file() {
            bail!(
                "{BENCH_BINARY_ENV}={}: no such file (it names the gsr-bench binary)",
                path.display()
            );
        }
        return Ok(path);
    }
    let exe = std::env::current_exe().context("cannot find the gsr binary's own path")?;
    let beside = exe.with_file_name(file_name());
    if beside.is_file() {
        return Ok(beside);
    }
    let on_path = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|dir| dir.join(file_name()))
            .find(|p| p.is_file())
    });
    on_path.with_context(|| {
        format!(
            "`gsr bench` runs the developer benchmarks of the gsr-bench binary, which is \
             neither beside {} nor on PATH: build it with `cargo build --release -p gsr-bench` \
             (or name it with {BENCH_BINARY_ENV})",
            exe.display()
        )
    })
}

/// Runs `gsr-bench` with `args` and exits with its status (it prints its
/// own results and errors).
pub fn run(args: &[OsString]) -> Result<()> {
    let program = locate()?;
    let status = Command::new(&program)
        .args(args)
        .status()
        .with_context(|| format!("cannot run {}", program.display()))?;
    if !status.success() {
        std::process::exit(status.code().unwrap_or(1));
    }
    Ok(())
}
