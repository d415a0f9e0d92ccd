//! Sizes declared by a file are checked before anything is allocated for
//! them: a damaged header that declares an enormous array becomes an error
//! naming the file and the array, never an out-of-memory abort.

use std::path::Path;

use crate::error::DataError;

/// `shape`'s element count times `bytes_per_value`, if it does not overflow.
pub fn declared_bytes(shape: &[usize], bytes_per_value: usize) -> Option<u64> {
    shape
        .iter()
        .try_fold(bytes_per_value as u64, |acc, &d| acc.checked_mul(d as u64))
}

/// Refuses to read `key` of `path`, declared with `shape`, when holding it
/// (as `bytes_per_value` per value) would not fit in the run's memory budget
/// ([`gsr_core::memory::Budget`]: `--memory`, else what is available).
pub fn check_fits(
    path: &Path,
    key: &str,
    shape: &[usize],
    bytes_per_value: usize,
) -> Result<(), DataError> {
    let budget = gsr_core::memory::Budget::current();
    match declared_bytes(shape, bytes_per_value) {
        Some(bytes) if bytes <= budget.bytes => Ok(()),
        bytes => Err(DataError::BadArray {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem: format!(
                "declares shape {shape:?} ({}), more than {}; {}",
                bytes.map_or(
                    "more bytes than can be counted".to_string(),
                    gsr_core::memory::format_bytes
                ),
                budget.describe(),
                if budget.set {
                    "raise the budget (--memory), or read the features in blocks (--out-of-core, .npz)"
                } else {
                    "the file is damaged or too large to read whole"
                }
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enormous_declarations_are_refused_by_name() {
        let path = Path::new("x.hdf5");
        assert!(check_fits(path, "obs", &[1000, 8], 8).is_ok());
        let err = check_fits(path, "data/demo_0/actions", &[1 << 40, 1 << 20], 8)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("data/demo_0/actions") && err.contains("x.hdf5"),
            "{err}"
        );
        assert_eq!(declared_bytes(&[usize::MAX, 4], 8), None);
        assert!(check_fits(path, "k", &[usize::MAX, 4], 8).is_err());
    }
}
