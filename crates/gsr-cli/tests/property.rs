//! A property test of `gsr weight` as a hostile user drives it: random small
//! datasets (`.npz` of random shapes, dtypes, episode layouts, NaNs, failed
//! episodes), random flags and values, and corrupted copies of the committed
//! fixtures (truncated, bytes flipped). Every run must either succeed with
//! one finite, non-negative weight per frame, or fail with exit 1 (bad
//! input) or 2 (bad usage) and a single line on stderr; never a panic, an
//! abort or a partial output.
//!
//! CI runs the default 256 cases of each property from a fixed seed;
//! `PROPTEST_CASES=10000 PROPTEST_RNG_SEED=$RANDOM cargo test --release -p
//! gsr-cli --test property` is the long run. Known limit: the system libhdf5
//! (1.10) can crash on some damaged files inside its own metadata reads (a
//! corrupted global heap under a string attribute); see the closing notes.

mod common;
use common::gsr;

use std::fs::File;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2};
use ndarray_npy::{NpzWriter, ReadNpyExt};
use proptest::prelude::*;

/// A random small dataset.
#[derive(Debug, Clone)]
struct Dataset {
    lengths: Vec<usize>,
    dim: usize,
    f64: bool,
    nan_at: Option<(usize, usize)>,
    failed: Option<Vec<bool>>,
    wrong_last_end: bool,
    seed: u64,
}

fn dataset() -> impl Strategy<Value = Dataset> {
    (
        prop::collection::vec(0usize..40, 1..6),
        0usize..5,
        any::<bool>(),
        prop::option::weighted(0.15, (0usize..400, 0usize..5)),
        prop::option::weighted(0.3, prop::collection::vec(any::<bool>(), 1..6)),
        prop::bool::weighted(0.1),
        any::<u64>(),
    )
        .prop_map(
            |(lengths, dim, f64, nan_at, failed, wrong_last_end, seed)| Dataset {
                lengths,
                dim,
                f64,
                nan_at,
                failed,
                wrong_last_end,
                seed,
            },
        )
}

impl Dataset {
    fn frames(&self) -> usize {
        self.lengths.iter().sum()
    }

    fn write(&self, path: &Path) {
        let frames = self.frames();
        let mut state = self.seed | 1;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut x = Array2::<f64>::from_shape_fn((frames, self.dim), |_| next());
        if let Some((r, c)) = self.nan_at
            && r < frames
            && c < self.dim
        {
            x[(r, c)] = f64::NAN;
        }
        let mut ends: Vec<i64> = self
            .lengths
            .iter()
            .scan(0i64, |acc, &n| {
                *acc += n as i64;
                Some(*acc)
            })
            .collect();
        if self.wrong_last_end
            && let Some(last) = ends.last_mut()
        {
            *last += 1;
        }
        let mut w = NpzWriter::new(File::create(path).unwrap());
        if self.f64 {
            w.add_array("features", &x).unwrap();
        } else {
            w.add_array("features", &x.mapv(|v| v as f32)).unwrap();
        }
        w.add_array("episode_ends", &Array1::from(ends)).unwrap();
        if let Some(s) = &self.failed {
            w.add_array("success", &Array1::from(s.clone())).unwrap();
        }
        w.finish().unwrap();
    }
}

/// Random flags, valid or not.
fn flags() -> impl Strategy<Value = Vec<String>> {
    let value = prop_oneof![
        Just("0".to_string()),
        Just("1".to_string()),
        Just("-1".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("1e308".to_string()),
        Just("abc".to_string()),
        (1u32..40).prop_map(|v| v.to_string()),
        (-3.0f64..10.0).prop_map(|v| format!("{v:.3}")),
    ];
    let flag = prop_oneof![
        Just("--stride"),
        Just("--tol-neighbors"),
        Just("--neighbors"),
        Just("--alpha"),
        Just("--beta1"),
        Just("--beta2"),
        Just("--max-aug-degree"),
        Just("--threads"),
        Just("--normalize"),
        Just("--feature-norm"),
        Just("--filter-key"),
        Just("--obs-keys"),
        Just("--bogus"),
    ];
    prop::collection::vec((flag, value), 0..4).prop_map(|pairs| {
        pairs
            .into_iter()
            .flat_map(|(f, v)| [f.to_string(), v])
            .collect()
    })
}

/// Checks one run's outcome; `out` is the weights file asked for.
fn check(args: &[String], out: &Path, frames: Option<usize>) -> Result<(), TestCaseError> {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let res = gsr(&refs);
    let err = String::from_utf8_lossy(&res.stderr);
    prop_assert!(!err.contains("panicked"), "{args:?}: {err}");
    match res.status.code() {
        Some(0) => {
            let w = Array1::<f32>::read_npy(File::open(out).unwrap()).unwrap();
            if let Some(n) = frames {
                prop_assert_eq!(w.len(), n);
            }
            prop_assert!(w.iter().all(|v| v.is_finite() && *v >= 0.0), "{args:?}");
        }
        Some(1) | Some(2) => {
            prop_assert!(
                !out.exists(),
                "{args:?}: failed but wrote {}",
                out.display()
            );
            let lines = err.lines().filter(|l| !l.trim().is_empty()).count();
            // clap's usage errors add a usage line and a hint: exit 2 may be longer.
            if res.status.code() == Some(1) {
                prop_assert_eq!(lines, 1, "{:?}: {}", args, err);
            }
        }
        other => prop_assert!(
            false,
            "{args:?}: exit {other:?} (killed by a signal?): {err}"
        ),
    }
    Ok(())
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../gsr-data/tests/fixtures")
        .join(name)
}

/// A fixed seed unless `PROPTEST_RNG_SEED` names one, so CI runs the same
/// cases every time (a random seed is for the long runs).
fn config() -> ProptestConfig {
    let defaults = ProptestConfig::default();
    let rng_seed = if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
        defaults.rng_seed
    } else {
        proptest::test_runner::RngSeed::Fixed(0x0067_7372)
    };
    ProptestConfig {
        failure_persistence: None,
        rng_seed,
        ..defaults
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_datasets_and_flags_never_panic(data in dataset(), extra in flags()) {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("d.npz");
        data.write(&input);
        let out = dir.path().join("w.npy");
        let mut args = vec!["weight".to_string(), input.display().to_string(), "--out".into(), out.display().to_string()];
        args.extend(extra);
        check(&args, &out, Some(data.frames()))?;
    }

    #[test]
    fn corrupted_fixtures_never_panic(
        which in prop::sample::select(vec![
            "robomimic.hdf5",
            "robomimic_raw.npz",
            "lerobot_v3.0/meta/info.json",
            "replay.zarr/data/state/.zarray",
            "replay.zarr/meta/episode_ends/.zarray",
        ]),
        cut in 0.0f64..1.0,
        flips in prop::collection::vec((0.0f64..1.0, any::<u8>()), 0..8),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let (input, target) = if let Some((root, inner)) = which.split_once('/') {
            let copy = dir.path().join(root);
            copy_dir(&fixture(root), &copy);
            (copy.clone(), copy.join(inner))
        } else {
            let p = dir.path().join(which);
            std::fs::copy(fixture(which), &p).unwrap();
            (p.clone(), p)
        };
        let mut bytes = std::fs::read(&target).unwrap();
        let keep = ((bytes.len() as f64) * (0.5 + cut / 2.0)) as usize;
        if cut < 0.5 {
            bytes.truncate(keep);
        }
        for (at, b) in flips {
            if !bytes.is_empty() {
                let i = ((bytes.len() - 1) as f64 * at) as usize;
                bytes[i] = b;
            }
        }
        std::fs::write(&target, &bytes).unwrap();
        let out = dir.path().join("w.npy");
        let args = vec!["weight".to_string(), input.display().to_string(), "--out".into(), out.display().to_string()];
        check(&args, &out, None)?;
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}
