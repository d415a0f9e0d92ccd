//! # gsr-build-info: what a gsr binary was built from
//!
//! Called from the build scripts of the `gsr` binary and the Python
//! module: it sets the compile-time variables `GSR_GIT_COMMIT` (the commit
//! of the checkout) and `GSR_GIT_DIRTY` (`true` when tracked files differ
//! from it), which the binaries hand to `gsr_env::provenance::set_build`,
//! so that `gsr --version` and every results file name the code that made
//! them. Outside a git checkout (a source archive) both are left unset.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs `git args` in `dir`; its trimmed output when it succeeds.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Prints the cargo directives: the two variables, and the files whose
/// change makes cargo run the build script again (the git index and HEAD,
/// and every crate's sources and manifest).
pub fn emit() {
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(PathBuf::new, PathBuf::from);
    let Some(root) = git(&manifest, &["rev-parse", "--show-toplevel"]).map(PathBuf::from) else {
        println!("cargo:rerun-if-changed=build.rs");
        return;
    };
    if let Some(git_dir) = git(&root, &["rev-parse", "--absolute-git-dir"]).map(PathBuf::from) {
        for file in ["HEAD", "index"] {
            println!("cargo:rerun-if-changed={}", git_dir.join(file).display());
        }
    }
    for file in ["Cargo.toml", "Cargo.lock"] {
        println!("cargo:rerun-if-changed={}", root.join(file).display());
    }
    if let Ok(crates) = std::fs::read_dir(root.join("crates")) {
        for krate in crates.flatten() {
            for part in ["src", "Cargo.toml"] {
                println!(
                    "cargo:rerun-if-changed={}",
                    krate.path().join(part).display()
                );
            }
        }
    }
    if let Some(commit) = git(&root, &["rev-parse", "HEAD"]) {
        println!("cargo:rustc-env=GSR_GIT_COMMIT={commit}");
        let dirty = git(&root, &["status", "--porcelain", "--untracked-files=no"])
            .is_none_or(|changes| !changes.is_empty());
        println!("cargo:rustc-env=GSR_GIT_DIRTY={dirty}");
    }
}
