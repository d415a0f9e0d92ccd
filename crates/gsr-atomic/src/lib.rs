//! # gsr-atomic: outputs that appear whole or not at all
//!
//! Every file or directory gsr writes is filled under a temporary name
//! beside its target and renamed into place only when complete, so a failed
//! or killed run leaves no partial output and never replaces anything of the
//! user's by accident. Outputs get the permissions a plainly created file or
//! directory would have (the umask applies), not the private 0600 / 0700 of
//! temporary files. A signal that ends the process removes every temporary
//! and staged path first ([`remove_on_termination`]).

mod pending;
mod staging;

use std::io::Write;
use std::path::{Path, PathBuf};

pub use pending::{Pending, SignalHandlerError, remove_on_termination, remove_pending};
pub use staging::Staging;

/// A write that failed, naming the output.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot write {}: {reason}", path.display())]
pub struct WriteError {
    /// The output file or directory.
    pub path: PathBuf,
    /// What failed.
    pub reason: String,
}

/// The error for a failed write of `path`.
fn write_error(path: &Path) -> impl Fn(String) -> WriteError + '_ {
    move |reason| WriteError {
        path: path.to_path_buf(),
        reason,
    }
}

/// Temporary names beside the target, recognisable if a crash leaves one.
fn temp_builder() -> tempfile::Builder<'static, 'static> {
    let mut b = tempfile::Builder::new();
    b.prefix(".gsr-tmp-");
    b
}

/// Writes `path` through `fill`, atomically: on any error nothing is left
/// behind and an existing file at `path` is untouched. `fill`'s error, of
/// whatever type the writer has, becomes the [`WriteError`]'s reason.
pub fn write_atomically<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> Result<(), E>,
) -> Result<(), WriteError> {
    write_atomically_at(path, |tmp| {
        let mut file = std::fs::File::create(tmp).map_err(|e| e.to_string())?;
        fill(&mut file).map_err(|e| e.to_string())?;
        file.flush()
            .and_then(|()| file.sync_all())
            .map_err(|e| e.to_string())
    })
}

/// Writes `bytes` to `path` atomically (see [`write_atomically`]).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_atomically(path, |f| f.write_all(bytes))
}

/// Like [`write_atomically`] for writers that need a path (HDF5): `fill` gets
/// a temporary path beside `path`, which becomes `path` only if `fill` succeeds.
pub fn write_atomically_at<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), WriteError> {
    let fail = write_error(path);
    let dir = parent_dir(path);
    let mut builder = temp_builder();
    // Temporary files are private (0600) by default; an output gets the
    // permissions a plainly created file would (0666 less the umask).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let (tmp, _pending) = Pending::create(
        || {
            builder
                .tempfile_in(dir)
                .map(tempfile::NamedTempFile::into_temp_path)
        },
        |t| t.to_path_buf(),
    )
    .map_err(|e| {
        fail(format!(
            "cannot create a temporary file in {}: {e}",
            dir.display()
        ))
    })?;
    fill(&tmp).map_err(|e| fail(e.to_string()))?;
    pending::locked(|_| tmp.persist(path)).map_err(|e| fail(e.error.to_string()))?;
    Ok(())
}

/// Creates the directory `path` atomically: `fill` populates a temporary
/// directory beside it, which is renamed to `path` only if `fill` succeeds.
/// Refuses an existing `path`, so nothing of the user's is replaced.
pub fn create_dir_atomically<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), WriteError> {
    let fail = write_error(path);
    if path.exists() {
        return Err(fail("it already exists; choose a new directory".into()));
    }
    let dir = parent_dir(path);
    let (tmp, _pending) = Pending::create(
        || temp_builder().tempdir_in(dir),
        |t| t.path().to_path_buf(),
    )
    .map_err(|e| {
        fail(format!(
            "cannot create a temporary directory in {}: {e}",
            dir.display()
        ))
    })?;
    fill(tmp.path()).map_err(|e| fail(e.to_string()))?;
    pending::locked(|_| std::fs::rename(tmp.path(), path)).map_err(|e| fail(e.to_string()))?;
    // The directory now lives at `path`; nothing is left for the guard to remove.
    let _ = tmp.keep();
    Ok(())
}

/// Where `path` leads: the canonical path if it exists, else its existing
/// parent's canonical path joined with its name (`None` if neither resolves).
fn resolved(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let name = path.file_name()?;
    parent_dir(path).canonicalize().ok().map(|p| p.join(name))
}

/// Whether two existing paths are the same file (also through hard links).
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    false
}

/// Refuses, before any work, outputs that would destroy an input or each
/// other: an output that is an input (through symlinks, `..` or hard
/// links), lies inside an input directory, or holds an input; and two
/// outputs on one path.
pub fn refuse_clashes(
    inputs: &[impl AsRef<Path>],
    outputs: &[impl AsRef<Path>],
) -> Result<(), WriteError> {
    let ins: Vec<(&Path, Option<PathBuf>)> = inputs
        .iter()
        .map(|p| (p.as_ref(), resolved(p.as_ref())))
        .collect();
    let mut seen: Vec<(PathBuf, &Path)> = Vec::new();
    for out in outputs.iter().map(AsRef::as_ref) {
        let Some(target) = resolved(out) else {
            continue;
        };
        for (input, resolved_in) in &ins {
            let clash = match resolved_in {
                Some(i) => {
                    if &target == i || same_file(out, input) {
                        Some("it is an input of this command")
                    } else if target.starts_with(i) {
                        Some("it lies inside an input of this command")
                    } else if i.starts_with(&target) {
                        Some("an input of this command lies inside it")
                    } else {
                        None
                    }
                }
                None => None,
            };
            if let Some(why) = clash {
                return Err(WriteError {
                    path: out.to_path_buf(),
                    reason: format!("{why} ({}); choose another output", input.display()),
                });
            }
        }
        if let Some((_, first)) = seen.iter().find(|(t, _)| *t == target) {
            return Err(WriteError {
                path: out.to_path_buf(),
                reason: format!(
                    "it is also the output {}; give each output its own path",
                    first.display()
                ),
            });
        }
        seen.push((target, out));
    }
    Ok(())
}

pub(crate) fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_that_would_destroy_inputs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.npz");
        std::fs::write(&input, b"data").unwrap();
        let data_dir = dir.path().join("lerobot");
        std::fs::create_dir(&data_dir).unwrap();
        let out = dir.path().join("w.npy");
        let ok = refuse_clashes(&[&input, &data_dir], &[&out, &dir.path().join("r.json")]);
        assert!(ok.is_ok());
        let via_dots = dir.path().join("lerobot/../in.npz");
        let err = refuse_clashes(&[&input], &[&via_dots]).unwrap_err();
        assert!(err.reason.contains("is an input"), "{err}");
        let inside = data_dir.join("meta.json");
        assert!(
            refuse_clashes(&[&data_dir], &[&inside])
                .unwrap_err()
                .reason
                .contains("inside an input")
        );
        assert!(
            refuse_clashes(&[&input], &[&out, &out])
                .unwrap_err()
                .reason
                .contains("also the output")
        );
        #[cfg(unix)]
        {
            let link = dir.path().join("link.npz");
            std::os::unix::fs::symlink(&input, &link).unwrap();
            assert!(refuse_clashes(&[&input], &[&link]).is_err(), "symlink");
            let hard = dir.path().join("hard.npz");
            std::fs::hard_link(&input, &hard).unwrap();
            assert!(refuse_clashes(&[&input], &[&hard]).is_err(), "hard link");
        }
    }

    #[test]
    fn failed_write_leaves_nothing_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        std::fs::write(&path, b"old").unwrap();
        let err = write_atomically(&path, |f| {
            f.write_all(b"partial").unwrap();
            Err("boom")
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomically(&path, |f| f.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        #[cfg(unix)]
        {
            // Outputs get the permissions of a plainly created file, not 0600.
            use std::os::unix::fs::PermissionsExt;
            let plain = dir.path().join("plain");
            std::fs::File::create(&plain).unwrap();
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            let fresh = dir.path().join("fresh.bin");
            write_atomically(&fresh, |f| f.write_all(b"x")).unwrap();
            assert_eq!(mode(&fresh), mode(&plain));
            let plain_dir = dir.path().join("plain-dir");
            std::fs::create_dir(&plain_dir).unwrap();
            let fresh_dir = dir.path().join("fresh-dir");
            create_dir_atomically(&fresh_dir, |_| Ok::<_, String>(())).unwrap();
            assert_eq!(mode(&fresh_dir), mode(&plain_dir));
        }
    }
}
