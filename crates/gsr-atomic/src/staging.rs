//! The outputs of one command, committed all together or not at all, and a
//! file of the user's (a dataset given a filter key on request) replaced
//! last, under a lock that makes a concurrent replacement wait.

use std::path::{Path, PathBuf};

use crate::pending::{self, Pending};
use crate::{WriteError, parent_dir};

/// One staged output: the name it is written under, and its target.
#[derive(Debug)]
struct Staged {
    staged: PathBuf,
    target: PathBuf,
    _pending: Pending,
}

/// An exclusive lock on a directory (`flock`), released when dropped: the
/// commands that replace a file in that directory take turns.
#[derive(Debug)]
struct DirLock {
    _file: std::fs::File,
}

impl DirLock {
    /// Waits for, then takes, the lock of `dir`.
    fn take(dir: &Path) -> Result<Self, WriteError> {
        let fail = |e: std::io::Error| WriteError {
            path: dir.to_path_buf(),
            reason: format!("cannot lock the directory: {e}"),
        };
        let file = std::fs::File::open(dir).map_err(fail)?;
        file.lock().map_err(fail)?;
        Ok(Self { _file: file })
    }
}

/// Several outputs of one command that appear together or not at all: each
/// is written (by any atomic writer) to a staged name beside its target, and
/// [`Staging::commit`] renames them all into place once every one is
/// complete. Dropped without a commit, the staged files and directories are
/// removed, so a command that fails halfway leaves none of its outputs; a
/// commit that fails halfway puts back what it had replaced.
#[derive(Debug, Default)]
pub struct Staging {
    staged: Vec<Staged>,
    /// The replaced file of the user's (committed last) and its lock.
    replacement: Option<(Staged, DirLock)>,
}

impl Staging {
    /// Nothing staged yet.
    pub fn new() -> Self {
        Self::default()
    }

    fn stage(&self, target: &Path) -> Staged {
        let name = target
            .file_name()
            .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
        let count = self.staged.len() + usize::from(self.replacement.is_some());
        let staged =
            parent_dir(target).join(format!(".gsr-staged-{}-{count}-{name}", std::process::id()));
        Staged {
            _pending: Pending::track(&staged),
            staged,
            target: target.to_path_buf(),
        }
    }

    /// The name to write `target` under until the commit.
    pub fn path_for(&mut self, target: &Path) -> PathBuf {
        let staged = self.stage(target);
        let path = staged.staged.clone();
        self.staged.push(staged);
        path
    }

    /// The name to write a new version of the existing file `target` (an
    /// input the user asked to change, through symlinks to the file they
    /// name) under until the commit, which renames it over `target` after
    /// every other output. From now until the commit (or the drop), this
    /// holds an exclusive lock on `target`'s directory, waiting first for
    /// any other command that holds it: read `target` after this call, so
    /// that a concurrent change is not lost. One replacement per staging.
    pub fn replacement_for(&mut self, target: &Path) -> Result<PathBuf, WriteError> {
        let fail = |reason: String| WriteError {
            path: target.to_path_buf(),
            reason,
        };
        if self.replacement.is_some() {
            return Err(fail("a command replaces one file of yours at most".into()));
        }
        let target = std::fs::canonicalize(target).map_err(|e| fail(e.to_string()))?;
        let lock = DirLock::take(parent_dir(&target))?;
        let staged = self.stage(&target);
        let path = staged.staged.clone();
        self.replacement = Some((staged, lock));
        Ok(path)
    }

    /// Renames every staged output to its target, the replaced file last.
    /// Every target is checked first: a directory target must not exist
    /// (nothing of the user's is replaced by a directory, and no directory
    /// by a file), so a refused commit renames nothing. A file target is
    /// replaced; if a rename still fails, the outputs renamed before it are
    /// put back as they were (the replaced files from hard links kept until
    /// the end), and the error names the output.
    pub fn commit(mut self) -> Result<(), WriteError> {
        let mut order = std::mem::take(&mut self.staged);
        let lock = self.replacement.take().map(|(staged, lock)| {
            order.push(staged);
            lock
        });
        for s in &order {
            if let Ok(meta) = std::fs::symlink_metadata(&s.target)
                && (meta.is_dir() || s.staged.is_dir())
            {
                discard(&order);
                return Err(WriteError {
                    path: s.target.clone(),
                    reason: "it already exists; choose a new path".into(),
                });
            }
        }
        // The renames are one step for a signal's cleanup: it waits until
        // they are all done (or put back), so a commit is never cut in half.
        let renamed = pending::locked(|list| {
            let mut done: Vec<(&Path, Option<PathBuf>)> = Vec::new();
            for (i, s) in order.iter().enumerate() {
                let renamed = backup_of(&s.target, i, list).and_then(|backup| {
                    std::fs::rename(&s.staged, &s.target)
                        .map(|()| backup)
                        .map_err(|e| e.to_string())
                });
                match renamed {
                    Ok(backup) => done.push((&s.target, backup)),
                    Err(reason) => {
                        for (target, backup) in done.into_iter().rev() {
                            match backup {
                                Some(b) => {
                                    let _ = std::fs::rename(&b, target);
                                    unregister(list, &b);
                                }
                                None => remove_any(target),
                            }
                        }
                        return Err(WriteError {
                            path: s.target.clone(),
                            reason,
                        });
                    }
                }
            }
            for (_, backup) in done {
                if let Some(b) = backup {
                    let _ = std::fs::remove_file(&b);
                    unregister(list, &b);
                }
            }
            Ok(())
        });
        if let Err(e) = renamed {
            discard(&order);
            return Err(e);
        }
        drop(lock);
        Ok(())
    }
}

/// Takes a backup that is gone (put back or removed) off `list`.
fn unregister(list: &mut Vec<PathBuf>, backup: &Path) {
    if let Some(i) = list.iter().rposition(|p| p == backup) {
        list.swap_remove(i);
    }
}

/// A hard link to the file `target` a commit replaces (none when there is
/// no such file), kept until the commit ends so that a failed commit can
/// put the file back; registered in `list` (the registry, locked by the
/// commit) until then.
fn backup_of(target: &Path, i: usize, list: &mut Vec<PathBuf>) -> Result<Option<PathBuf>, String> {
    if std::fs::symlink_metadata(target).is_err() {
        return Ok(None);
    }
    let name = target
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    let path = parent_dir(target).join(format!(".gsr-backup-{}-{i}-{name}", std::process::id()));
    list.push(path.clone());
    std::fs::hard_link(target, &path).map_err(|e| {
        list.pop();
        format!("cannot keep the file it replaces: {e}")
    })?;
    Ok(Some(path))
}

/// Removes the staged files and directories of `order` that are still there.
fn discard(order: &[Staged]) {
    for s in order {
        remove_any(&s.staged);
    }
}

fn remove_any(path: &Path) {
    let _ = match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(path),
        Ok(_) => std::fs::remove_file(path),
        Err(_) => Ok(()),
    };
}

impl Drop for Staging {
    fn drop(&mut self) {
        discard(&self.staged);
        if let Some((s, _)) = &self.replacement {
            remove_any(&s.staged);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{create_dir_atomically, write_atomically, write_bytes};
    use std::io::Write;

    fn names(dir: &Path) -> Vec<String> {
        let mut out: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        out.sort();
        out
    }

    #[test]
    fn staged_outputs_appear_together_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.npy"), dir.path().join("report"));
        {
            let mut staging = Staging::new();
            write_atomically(&staging.path_for(&a), |f| f.write_all(b"a")).unwrap();
            // The second output fails: the first must not appear.
            let failed = create_dir_atomically(&staging.path_for(&b), |_| Err("boom"));
            assert!(failed.is_err());
        }
        assert!(names(dir.path()).is_empty(), "nothing left");
        let mut staging = Staging::new();
        write_bytes(&staging.path_for(&a), b"a").unwrap();
        create_dir_atomically(&staging.path_for(&b), |_| Ok::<_, String>(())).unwrap();
        assert!(!a.exists());
        staging.commit().unwrap();
        assert!(a.exists() && b.is_dir());
        assert_eq!(names(dir.path()), ["a.npy", "report"]);
    }

    #[test]
    fn a_refused_target_renames_nothing_and_leaves_no_staged_file() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (
            dir.path().join("a.npy"),
            dir.path().join("b.json"),
            dir.path().join("c.json"),
        );
        std::fs::write(&a, b"old").unwrap();
        // The second target is an existing directory: a file cannot replace it.
        std::fs::create_dir(&b).unwrap();
        let mut staging = Staging::new();
        for target in [&a, &b, &c] {
            write_bytes(&staging.path_for(target), b"new").unwrap();
        }
        let err = staging.commit().unwrap_err();
        assert_eq!(err.path, b);
        assert_eq!(std::fs::read(&a).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["a.npy", "b.json"]);
    }

    #[test]
    fn a_rename_that_fails_midway_puts_back_what_was_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (
            dir.path().join("a"),
            dir.path().join("b"),
            dir.path().join("c"),
        );
        std::fs::write(&a, b"old a").unwrap();
        let mut staging = Staging::new();
        write_bytes(&staging.path_for(&a), b"new a").unwrap();
        write_bytes(&staging.path_for(&b), b"new b").unwrap();
        // The third staged output vanished before the commit: its rename fails.
        let lost = staging.path_for(&c);
        let err = staging.commit().unwrap_err();
        assert_eq!(err.path, c, "{err} ({})", lost.display());
        assert_eq!(std::fs::read(&a).unwrap(), b"old a");
        assert_eq!(names(dir.path()), ["a"]);
    }

    #[test]
    fn the_replaced_file_goes_last_and_replacements_take_turns() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data.txt");
        std::fs::write(&data, b"0").unwrap();
        // Each writer appends its mark to what the file holds when it gets
        // the lock; without the lock one of the marks would be lost.
        let writers: Vec<_> = (1..=4)
            .map(|k| {
                let data = data.clone();
                std::thread::spawn(move || {
                    let mut staging = Staging::new();
                    let out = staging.replacement_for(&data).unwrap();
                    let mut text = std::fs::read_to_string(&data).unwrap();
                    std::thread::sleep(std::time::Duration::from_millis(20));
                    text.push_str(&k.to_string());
                    write_bytes(&out, text.as_bytes()).unwrap();
                    staging.commit().unwrap();
                })
            })
            .collect();
        for w in writers {
            w.join().unwrap();
        }
        let mut marks: Vec<char> = std::fs::read_to_string(&data).unwrap().chars().collect();
        marks.sort_unstable();
        assert_eq!(marks, ['0', '1', '2', '3', '4']);
        assert_eq!(names(dir.path()), ["data.txt"]);

        // A failing output before it: the user's file is not replaced.
        let mut staging = Staging::new();
        let out = staging.replacement_for(&data).unwrap();
        write_bytes(&out, b"changed").unwrap();
        let blocked = dir.path().join("blocked");
        std::fs::create_dir(&blocked).unwrap();
        write_bytes(&staging.path_for(&blocked), b"x").unwrap();
        assert!(staging.commit().is_err());
        assert_eq!(std::fs::read(&data).unwrap().len(), 5);
        assert_eq!(names(dir.path()), ["blocked", "data.txt"]);
    }
}
