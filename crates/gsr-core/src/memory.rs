//! What a run needs in memory, checked against what the machine has before
//! anything is allocated: features that declare an impossible size (a
//! damaged header, a zero-stride view of a huge array) are an error naming
//! the size, never an out-of-memory abort.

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

/// A floor on the bytes a GSR run holds for `frames` frames of `dim`
/// columns with `vertices` vertices: the vertex rows (at least f32) and
/// their f32 screening rows, the pass-1
/// candidate lists (64 values and indices, twice while merging), and the
/// per-frame weights (f64 and the f32 copy). The stages' other structures
/// come on top; this only has to catch sizes that cannot fit.
pub fn run_bytes(frames: usize, dim: usize, vertices: usize) -> Option<u64> {
    let per_vertex = (dim as u64).checked_mul(8)?.checked_add(2 * 64 * 8)?;
    (vertices as u64)
        .checked_mul(per_vertex)?
        .checked_add((frames as u64).checked_mul(12)?)
}

/// Refuses a run whose [`run_bytes`] exceed the memory available.
pub fn check_run_fits(frames: usize, dim: usize, vertices: usize) -> Result<(), GsrError> {
    let available = available_bytes();
    match run_bytes(frames, dim, vertices) {
        Some(bytes) if bytes <= available => Ok(()),
        bytes => Err(GsrError::TooLarge {
            frames,
            dim,
            needed_gb: bytes.map_or(f64::INFINITY, |b| b as f64 / 1e9),
            available_gb: available as f64 / 1e9,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_sizes_are_refused_and_ordinary_ones_pass() {
        assert!(check_run_fits(1_000, 8, 200).is_ok());
        let err = check_run_fits(1 << 40, 3, (1 << 40) / 5).unwrap_err();
        assert!(err.to_string().contains("1099511627776 frames"), "{err}");
        assert_eq!(run_bytes(usize::MAX, 2, usize::MAX), None);
    }
}
