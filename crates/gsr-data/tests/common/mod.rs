//! What the fuzz properties share: the proptest configuration and damaged
//! copies of files.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// Cases and seed from `PROPTEST_CASES` / `PROPTEST_RNG_SEED` (proptest
/// reads both), but a fixed seed when none is given, so CI is repeatable; no
/// failure files written into the repository.
pub fn config() -> Config {
    let mut config = Config {
        failure_persistence: None,
        ..Config::default()
    };
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = RngSeed::Fixed(0x6675_7a7a);
    }
    config
}

/// Damage done to a file's bytes: cut to a fraction of its length, then
/// runs of bytes overwritten at fractional positions.
#[derive(Debug, Clone)]
pub struct Damage {
    keep: Option<f64>,
    runs: Vec<(f64, Vec<u8>)>,
}

pub fn damage() -> impl Strategy<Value = Damage> {
    (
        prop::option::weighted(0.3, 0.0f64..1.0),
        prop::collection::vec(
            (0.0f64..1.0, prop::collection::vec(any::<u8>(), 1..9)),
            1..6,
        ),
    )
        .prop_map(|(keep, runs)| Damage { keep, runs })
}

impl Damage {
    pub fn apply(&self, path: &Path) {
        let mut bytes = std::fs::read(path).unwrap();
        if let Some(keep) = self.keep {
            bytes.truncate((bytes.len() as f64 * keep) as usize);
        }
        for (at, run) in &self.runs {
            if bytes.is_empty() {
                break;
            }
            let start = ((bytes.len() - 1) as f64 * at) as usize;
            for (i, b) in run.iter().enumerate() {
                if let Some(slot) = bytes.get_mut(start + i) {
                    *slot = *b;
                }
            }
        }
        std::fs::write(path, bytes).unwrap();
    }
}
