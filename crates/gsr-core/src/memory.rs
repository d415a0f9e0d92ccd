//! What a run may hold in memory, and what it held.
//!
//! A run is held to a **budget**: the bytes set with [`set_budget`] (`gsr
//! --memory GB`), else what the machine has available when asked. Before
//! anything large is allocated, the run's floor ([`run_bytes`]) and, where
//! the edges are listed, their estimated size are checked against it, so a
//! run that cannot fit says what it needs instead of being killed by the
//! kernel; files that declare impossible sizes (a damaged header) are
//! refused the same way. `--knn auto` chooses within the budget. After each
//! stage the run reads the process's peak resident memory, so the report
//! says where the memory went ([`MemoryUse`]).

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::error::GsrError;

/// Memory the process may still use: Linux's `MemAvailable`, or 1 TiB where
/// it is not known.
pub fn available_bytes() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kib.saturating_mul(1024))
        })
        .unwrap_or(1 << 40)
}

/// Bytes a listed edge stage holds per augmented edge (exact or
/// approximate): the pair list and the adjacency built from it, 8 bytes
/// each.
pub const LISTED_BYTES_PER_EDGE: f64 = 16.0;

/// The budget set for this process, in bytes (0: none set).
static BUDGET: AtomicU64 = AtomicU64::new(0);

/// Holds every later run of this process to `bytes` (`None`: back to what
/// the machine has available). The budget bounds what a run plans for and
/// refuses; it does not cap the allocator.
pub fn set_budget(bytes: Option<u64>) {
    BUDGET.store(bytes.unwrap_or(0), Ordering::Relaxed);
}

/// The bytes a run may hold: [`set_budget`]'s, else [`available_bytes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// The bound in bytes.
    pub bytes: u64,
    /// Whether it was set ([`set_budget`]) rather than measured.
    pub set: bool,
}

impl Budget {
    /// The budget in force now.
    pub fn current() -> Self {
        match BUDGET.load(Ordering::Relaxed) {
            0 => Self {
                bytes: available_bytes(),
                set: false,
            },
            bytes => Self { bytes, set: true },
        }
    }

    /// The budget in words, for errors: `the 4.0 GB memory budget` or `the
    /// 22.1 GB of memory available`.
    pub fn describe(&self) -> String {
        let size = format_bytes(self.bytes);
        if self.set {
            format!("the {size} memory budget")
        } else {
            format!("the {size} of memory available")
        }
    }
}

/// `bytes` for people: `1.2 GB`, `35.0 MB`, `512 kB` (decimal units).
pub fn format_bytes(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.1} MB", b / 1e6)
    } else {
        format!("{:.0} kB", (b / 1e3).ceil())
    }
}

/// The process's peak resident memory (`VmHWM`) in bytes, where Linux
/// reports it. Resident memory, not allocated bytes: the GEMM library
/// reserves large per-thread packing buffers that are never touched, and
/// counting them would overstate what a run uses.
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// Where a run's memory went: its budget and the process's peak resident
/// memory after each stage (the peak is cumulative, so the stage where it
/// jumps is the one that needed the memory; it counts the caller's copy of
/// the features too, and in a process that did other work before, what that
/// work held).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryUse {
    /// The budget the run was held to, GB.
    pub budget_gb: f64,
    /// Whether the budget was set (`--memory`) rather than measured.
    pub budget_set: bool,
    /// Peak resident memory after each stage, GB, in stage order (empty
    /// where the system does not report it).
    pub peak_after: Vec<(String, f64)>,
}

impl MemoryUse {
    /// A record for `budget` with no stage read yet.
    pub fn new(budget: Budget) -> Self {
        Self {
            budget_gb: budget.bytes as f64 / 1e9,
            budget_set: budget.set,
            peak_after: Vec::new(),
        }
    }

    /// The budget this record was made for.
    pub fn budget(&self) -> Budget {
        Budget {
            bytes: (self.budget_gb * 1e9).round() as u64,
            set: self.budget_set,
        }
    }

    /// Reads the peak after `stage`.
    pub fn stage_done(&mut self, stage: &str) {
        if let Some(bytes) = peak_resident_bytes() {
            self.peak_after
                .push((stage.to_string(), bytes as f64 / 1e9));
        }
    }

    /// The run's peak resident memory, GB, where it was measured.
    pub fn peak_gb(&self) -> Option<f64> {
        self.peak_after.iter().map(|p| p.1).reduce(f64::max)
    }

    /// One line for a run's summary: `peak 0.82 GB, reached in search
    /// (vertices 0.31, knn 0.55, ...) of the 23.5 GB of memory available`;
    /// `None` where no peak was read.
    pub fn describe(&self) -> Option<String> {
        let peak = self.peak_gb()?;
        let stages = self
            .peak_after
            .iter()
            .map(|(stage, gb)| format!("{stage} {gb:.2}"))
            .collect::<Vec<_>>()
            .join(", ");
        Some(format!(
            "peak {peak:.2} GB, reached in {} (peak after each stage: {stages}), of {}",
            self.peak_stage().unwrap_or("-"),
            self.budget().describe()
        ))
    }

    /// The stage where the peak was reached first.
    pub fn peak_stage(&self) -> Option<&str> {
        let peak = self.peak_gb()?;
        self.peak_after
            .iter()
            .find(|p| p.1 == peak)
            .map(|p| p.0.as_str())
    }
}

/// A floor on the bytes a GSR run holds for `frames` frames of `dim`
/// columns with `vertices` vertices, by part: the vertex rows (at least f32)
/// and their f32 screening rows, the pass-1 candidate lists (64 values and
/// indices, twice while merging), and the per-frame weights (f64 and the f32
/// copy), with `frame_steps` also every frame's step to the next and whether
/// it has one ([`crate::FrameSteps`], for [`crate::GsrParams::still`]). The
/// stages' other structures come on top; this only has to catch sizes that
/// cannot fit. `None` when the count overflows.
pub fn run_parts(
    frames: usize,
    dim: usize,
    vertices: usize,
    frame_steps: bool,
) -> Option<[(&'static str, u64); 3]> {
    let v = vertices as u64;
    let (per_frame, name) = if frame_steps {
        (12 + 9, "frame weights and steps")
    } else {
        (12, "frame weights")
    };
    Some([
        ("vertex rows", v.checked_mul((dim as u64).checked_mul(8)?)?),
        ("candidate lists", v.checked_mul(2 * 64 * 8)?),
        (name, (frames as u64).checked_mul(per_frame)?),
    ])
}

/// The sum of [`run_parts`].
pub fn run_bytes(frames: usize, dim: usize, vertices: usize, frame_steps: bool) -> Option<u64> {
    run_parts(frames, dim, vertices, frame_steps)?
        .iter()
        .try_fold(0u64, |acc, p| acc.checked_add(p.1))
}

/// `parts` as `vertex rows 1.2 GB, candidate lists 300.0 MB`.
pub fn describe_parts(parts: &[(&str, u64)]) -> String {
    parts
        .iter()
        .map(|(name, bytes)| format!("{name} {}", format_bytes(*bytes)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Refuses a run whose [`run_bytes`] exceed the [`Budget::current`].
pub fn check_run_fits(
    frames: usize,
    dim: usize,
    vertices: usize,
    frame_steps: bool,
) -> Result<(), GsrError> {
    check_run_fits_in(Budget::current(), frames, dim, vertices, frame_steps)
}

/// [`check_run_fits`] against `budget`.
fn check_run_fits_in(
    budget: Budget,
    frames: usize,
    dim: usize,
    vertices: usize,
    frame_steps: bool,
) -> Result<(), GsrError> {
    let parts = run_parts(frames, dim, vertices, frame_steps);
    let bytes = run_bytes(frames, dim, vertices, frame_steps);
    match bytes {
        Some(b) if b <= budget.bytes => Ok(()),
        _ => Err(GsrError::TooLarge {
            what: format!("{frames} frames x {dim} columns"),
            needed: bytes,
            parts: parts.map_or_else(
                || "more bytes than can be counted".into(),
                |p| describe_parts(&p),
            ),
            limit: budget.describe(),
            hint: String::new(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_sizes_are_refused_and_ordinary_ones_pass() {
        assert!(check_run_fits(1_000, 8, 200, true).is_ok());
        let err = check_run_fits(1 << 40, 3, (1 << 40) / 5, false).unwrap_err();
        assert!(err.to_string().contains("1099511627776 frames"), "{err}");
        assert_eq!(run_bytes(usize::MAX, 2, usize::MAX, false), None);
    }

    #[test]
    fn a_budget_bounds_the_run_and_the_error_says_what_it_needs() {
        // 100k vertices of 64 columns: 51.2 MB of rows, 102.4 MB of lists.
        let (frames, dim, vertices) = (1_000_000, 64, 100_000);
        assert_eq!(run_bytes(frames, dim, vertices, false), Some(165_600_000));
        // The still frames' steps: 9 more bytes a frame.
        assert_eq!(run_bytes(frames, dim, vertices, true), Some(174_600_000));
        let budget = Budget {
            bytes: 100_000_000,
            set: true,
        };
        let err = check_run_fits_in(budget, frames, dim, vertices, false)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("need at least 165.6 MB")
                && err.contains(
                    "vertex rows 51.2 MB, candidate lists 102.4 MB, frame weights 12.0 MB"
                )
                && err.contains("the 100.0 MB memory budget"),
            "{err}"
        );
        assert_eq!(format_bytes(1_500_000_000), "1.5 GB");
        assert_eq!(format_bytes(1_001), "2 kB");
        let roomy = Budget {
            bytes: 200_000_000,
            ..budget
        };
        assert!(check_run_fits_in(roomy, frames, dim, vertices, true).is_ok());
    }

    #[test]
    fn the_peak_is_read_after_each_stage() {
        let mut use_ = MemoryUse::new(Budget {
            bytes: 2_000_000_000,
            set: true,
        });
        use_.stage_done("knn");
        use_.stage_done("search");
        assert_eq!(use_.budget_gb, 2.0);
        if cfg!(target_os = "linux") {
            assert_eq!(use_.peak_after.len(), 2);
            assert!(use_.peak_gb().unwrap() > 0.0);
            assert_eq!(
                use_.peak_stage(),
                Some(if use_.peak_after[0].1 == use_.peak_after[1].1 {
                    "knn"
                } else {
                    "search"
                })
            );
        }
    }
}
