//! Where a result came from: the build (version, git commit, whether the
//! tree was dirty), when and on what machine it ran, the command, and a
//! fingerprint of every dataset it read. Every results file gsr writes
//! carries one, so "the same demos" and "the same code" are checked, not
//! asserted.

use std::path::Path;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use sha2::Digest;

/// What the running program was built from. The binaries (`gsr`, the
/// Python module) record it at compile time and hand it over once with
/// [`set_build`]; a library used on its own reports its version only.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Build {
    /// The gsr version (the workspace's `version`).
    pub version: String,
    /// The git commit the program was built from (`None`: not built from
    /// a git checkout).
    pub commit: Option<String>,
    /// Whether tracked files differed from that commit at build time.
    pub dirty: Option<bool>,
}

impl Build {
    /// The build as the compile-time variables of a binary give it:
    /// `GSR_GIT_COMMIT` and `GSR_GIT_DIRTY` (`"true"` / `"false"`), which
    /// the binaries' build scripts set.
    pub fn from_compile_time(version: &str, commit: Option<&str>, dirty: Option<&str>) -> Self {
        Self {
            version: version.to_string(),
            commit: commit.filter(|c| !c.is_empty()).map(str::to_string),
            dirty: dirty.and_then(|d| d.parse().ok()),
        }
    }

    /// `0.2.0 (commit 1a2b3c4d5e6f, dirty)`, as `gsr --version` shows it.
    pub fn describe(&self) -> String {
        match (&self.commit, self.dirty) {
            (Some(c), dirty) => format!(
                "{} (commit {}{})",
                self.version,
                &c[..c.len().min(12)],
                if dirty == Some(true) { ", dirty" } else { "" }
            ),
            (None, _) => format!("{} (not built from a git checkout)", self.version),
        }
    }
}

static BUILD: OnceLock<Build> = OnceLock::new();

/// Records the running program's build (first call wins).
pub fn set_build(build: Build) {
    let _ = BUILD.set(build);
}

/// The running program's build: what [`set_build`] recorded, else this
/// library's version with no commit.
pub fn build() -> Build {
    BUILD.get().cloned().unwrap_or_else(|| Build {
        version: env!("CARGO_PKG_VERSION").to_string(),
        commit: None,
        dirty: None,
    })
}

/// A dataset as a result saw it: enough to tell two recordings apart
/// without reading either again.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetFingerprint {
    /// The path as given.
    pub path: String,
    /// The subset read (a robomimic filter key or RLDS split), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_key: Option<String>,
    /// Its size in bytes (every file below a directory).
    pub bytes: u64,
    /// Episodes read.
    pub episodes: usize,
    /// Frames of those episodes.
    pub frames: usize,
    /// SHA-256 of the episodes' frame counts in reading order (each as a
    /// little-endian u64): equal for the same demos, different for almost
    /// any other recording.
    pub lengths_sha256: String,
}

impl DatasetFingerprint {
    /// The fingerprint of the dataset at `path` whose episodes, in reading
    /// order, have `lengths` frames.
    pub fn new(path: &Path, lengths: &[usize]) -> Self {
        let mut hash = sha2::Sha256::new();
        for &n in lengths {
            hash.update((n as u64).to_le_bytes());
        }
        Self {
            path: path.display().to_string(),
            filter_key: None,
            bytes: size_on_disk(path),
            episodes: lengths.len(),
            frames: lengths.iter().sum(),
            lengths_sha256: format!("{:x}", hash.finalize()),
        }
    }

    /// Whether two fingerprints are of the same demos (the path and the
    /// file size may differ: a copy, another compression).
    pub fn same_demos(&self, other: &Self) -> bool {
        self.lengths_sha256 == other.lengths_sha256
            && (self.episodes, self.frames) == (other.episodes, other.frames)
    }
}

/// Bytes of the file at `path`, or of every file below the directory.
fn size_on_disk(path: &Path) -> u64 {
    let Ok(meta) = std::fs::metadata(path) else {
        return 0;
    };
    if !meta.is_dir() {
        return meta.len();
    }
    std::fs::read_dir(path)
        .into_iter()
        .flatten()
        .flatten()
        .map(|entry| size_on_disk(&entry.path()))
        .sum()
}

/// Where a results file came from ([module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The build that produced the result.
    pub build: Build,
    /// When the file was written (UTC, RFC 3339).
    pub date: String,
    /// The CPU's model name, as the operating system reports it.
    pub cpu: String,
    /// The worker threads the run used.
    pub threads: usize,
    /// The command line (or the Python call) that produced it.
    pub command: Vec<String>,
    /// The datasets it read.
    pub datasets: Vec<DatasetFingerprint>,
}

impl Provenance {
    /// The provenance of a result produced now by `command` from
    /// `datasets`, on `threads` threads.
    pub fn now(command: Vec<String>, datasets: Vec<DatasetFingerprint>, threads: usize) -> Self {
        Self {
            build: build(),
            date: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
            cpu: cpu_model(),
            threads,
            command,
            datasets,
        }
    }

    /// The running process's command line.
    pub fn command_line() -> Vec<String> {
        std::env::args().collect()
    }
}

/// The CPU model (`model name` of /proc/cpuinfo), or the architecture where
/// the system does not say.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_tell_recordings_apart_and_copies_alike() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.hdf5"), dir.path().join("b.hdf5"));
        std::fs::write(&a, b"12345").unwrap();
        std::fs::write(&b, b"123").unwrap();
        let one = DatasetFingerprint::new(&a, &[414, 201, 388]);
        assert_eq!((one.bytes, one.episodes, one.frames), (5, 3, 1003));
        assert!(one.same_demos(&DatasetFingerprint::new(&b, &[414, 201, 388])));
        assert!(!one.same_demos(&DatasetFingerprint::new(&a, &[413, 201, 388])));
        assert!(!one.same_demos(&DatasetFingerprint::new(&a, &[201, 414, 388])));
        assert_eq!(DatasetFingerprint::new(dir.path(), &[]).bytes, 8);
    }

    #[test]
    fn the_build_is_described_with_its_commit() {
        let b = Build::from_compile_time("0.2.0", Some("0123456789abcdef"), Some("true"));
        assert_eq!(b.describe(), "0.2.0 (commit 0123456789ab, dirty)");
        let clean = Build::from_compile_time("0.2.0", Some("0123456789abcdef"), Some("false"));
        assert_eq!(clean.dirty, Some(false));
        assert!(!clean.describe().contains("dirty"));
        let none = Build::from_compile_time("0.2.0", Some(""), None);
        assert_eq!(none.commit, None);
        let p = Provenance::now(vec!["gsr".into(), "demo".into()], vec![], 2);
        assert!(p.date.ends_with('Z') && p.date.len() == 20, "{}", p.date);
        assert!(!p.cpu.is_empty());
    }
}
