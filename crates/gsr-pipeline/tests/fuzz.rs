//! In-process fuzzing of the files gsr reads besides a dataset: job files
//! (keys dropped, added, or given values of every type), training sidecars
//! (rows repeated, missing or of any value), embedding-cache entries
//! (damaged bytes, edited arrays) and saved searches (damaged bytes). Each
//! case must be used as it is, or refused with a one-line error naming the
//! file; a panic fails the test. A sidecar or a cache entry that is used
//! must hold exactly the dataset's frames, with finite weights or values.
//!
//! CI runs 64 cases per property from a fixed seed; the long run:
//!
//! ```text
//! PROPTEST_CASES=10000 PROPTEST_RNG_SEED=$RANDOM \
//!     cargo test --release -p gsr-pipeline --test fuzz -- --test-threads 2
//! ```

use std::path::{Path, PathBuf};

use gsr_core::{GsrParams, NeighbourSearch, NoProgress};
use gsr_env::Skill;
use gsr_pipeline::builtin::{ImageSpec, generate_dataset};
use gsr_pipeline::embed::{EmbedJob, EncoderSpec, load_embedded};
use gsr_pipeline::embed_cache::EmbedCache;
use gsr_pipeline::weights::frame_weights;
use gsr_pipeline::{DataSpec, Quiet, TrainJob, WeightSource, read_demos};
use gsr_sim::TaskKind;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use serde_json::Value;

/// Cases and seed from `PROPTEST_CASES` / `PROPTEST_RNG_SEED`, 64 cases
/// from a fixed seed otherwise; no failure files in the repository.
fn config() -> Config {
    let mut config = Config {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|c| c.parse().ok())
            .unwrap_or(64),
        failure_persistence: None,
        ..Config::default()
    };
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = RngSeed::Fixed(0x6a6f_6273);
    }
    config
}

/// A refusal as a user sees it: one line, no panic text.
fn one_line(e: &impl std::fmt::Display) -> Result<(), TestCaseError> {
    let text = gsr_core::error::one_line(&e.to_string());
    prop_assert!(!text.contains("panicked"), "{text}");
    prop_assert!(!text.is_empty());
    Ok(())
}

/// A small maze dataset (with 16 px frames when `images`), made once.
fn dataset(images: bool) -> &'static Path {
    static PLAIN: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    static FRAMES: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    let cell = if images { &FRAMES } else { &PLAIN };
    &cell
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("maze.hdf5");
            let spec = images.then(|| ImageSpec::agentview(16));
            generate_dataset(
                TaskKind::Maze,
                &[(Skill::Better, 2), (Skill::Worse, 2)],
                3,
                false,
                spec.as_ref(),
                &path,
            )
            .unwrap();
            (dir, path)
        })
        .1
}

/// A JSON value of any kind, small.
fn any_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        prop_oneof![
            Just(-1.0f64),
            Just(0.0),
            Just(1e300),
            Just(0.5),
            any::<f64>()
        ]
        .prop_map(|f| serde_json::Number::from_f64(f).map_or(Value::Null, Value::Number)),
        "[a-z_]{0,8}".prop_map(Value::from),
        Just(Value::from("none")),
        Just(Value::from("gsr")),
        Just(serde_json::json!({"kind": "none", "params": {}})),
        Just(serde_json::json!([1, 2])),
    ]
}

/// An edit of a job: a path of object keys, and what happens there.
#[derive(Debug, Clone)]
enum Edit {
    Remove(Vec<usize>),
    Set(Vec<usize>, Value),
    Add(Vec<usize>, String, Value),
}

fn edit() -> impl Strategy<Value = Edit> {
    let path = prop::collection::vec(0usize..8, 0..4);
    prop_oneof![
        path.clone().prop_map(Edit::Remove),
        (path.clone(), any_value()).prop_map(|(p, v)| Edit::Set(p, v)),
        (path, "[a-z_]{1,10}", any_value()).prop_map(|(p, k, v)| Edit::Add(p, k, v)),
    ]
}

/// Applies `edit` to the object reached by following the `i`-th key at
/// each step of its path (as far as objects go).
fn apply(value: &mut Value, edit: &Edit) {
    let path = match edit {
        Edit::Remove(p) | Edit::Set(p, _) | Edit::Add(p, _, _) => p.as_slice(),
    };
    apply_at(value, path, edit);
}

fn apply_at(value: &mut Value, path: &[usize], edit: &Edit) {
    let Some(obj) = value.as_object_mut() else {
        return;
    };
    let nth = |obj: &serde_json::Map<String, Value>, i: usize| {
        obj.keys().nth(i % obj.len().max(1)).cloned()
    };
    match path {
        [first, rest @ ..] if !rest.is_empty() => {
            if let Some(key) = nth(obj, *first)
                && obj.get(&key).is_some_and(Value::is_object)
            {
                return apply_at(obj.get_mut(&key).unwrap(), rest, edit);
            }
            apply_at(value, &[], edit)
        }
        _ => {
            let key = path.first().and_then(|&i| nth(obj, i));
            match (edit, key) {
                (Edit::Remove(_), Some(k)) => {
                    obj.remove(&k);
                }
                (Edit::Set(_, v), Some(k)) => {
                    obj.insert(k, v.clone());
                }
                (Edit::Add(_, k, v), _) => {
                    obj.insert(k.clone(), v.clone());
                }
                _ => {}
            }
        }
    }
}

proptest! {
    #![proptest_config(config())]

    /// Job files with keys removed, replaced or added, as TOML or JSON,
    /// under any extension: read as written, or refused by name.
    #[test]
    fn job_files_are_used_or_refused(
        edits in prop::collection::vec(edit(), 1..4),
        gsr in any::<bool>(),
        name in prop_oneof![Just("job.toml"), Just("job.json"), Just("job.TOML"), Just("job.yaml"), Just("job")],
    ) {
        let weights = if gsr { WeightSource::gsr() } else { WeightSource::None };
        let job = TrainJob::new(DataSpec::new(dataset(false)), weights, gsr_learn::PolicyConfig::mlp(Default::default()));
        let mut value = job.to_json();
        for e in &edits {
            apply(&mut value, e);
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        let text = if name.to_ascii_lowercase().ends_with(".toml") {
            match toml::to_string(&value) {
                Ok(t) => t,
                Err(_) => return Ok(()),
            }
        } else {
            value.to_string()
        };
        std::fs::write(&path, text).unwrap();
        match TrainJob::from_file(&path) {
            Ok(read) => {
                // What was read is what the file says: it writes back the same.
                let again: Value = read.to_json();
                let stored: TrainJob = serde_json::from_value(again).unwrap();
                prop_assert_eq!(stored, read);
                // A plain-BC job carries no weight settings.
                if value["weights"]["kind"] == "none" {
                    prop_assert!(value["weights"].as_object().is_some_and(|w| w.len() == 1));
                }
            }
            Err(e) => {
                one_line(&e)?;
                prop_assert!(e.to_string().contains(name), "{e}");
            }
        }
    }

    /// Training sidecars of any rows: the weights used are one finite,
    /// non-negative weight per training frame, or the sidecar is refused.
    #[test]
    fn training_sidecars_are_used_or_refused(
        rows in prop::collection::vec(
            (0i64..5, -1i64..60, prop_oneof![Just(1.0f32), Just(0.0), Just(-1.0), Just(f32::NAN), Just(f32::INFINITY), 0.0f32..5.0]),
            0..200,
        ),
        complete in any::<bool>(),
    ) {
        let data = DataSpec::new(dataset(false));
        let train = read_demos(&data).unwrap();
        let ids = &train.ids;
        let mut table: Vec<(i64, i64, f32)> = if complete {
            ids.episode_index.iter().zip(&ids.frame_index).map(|(&e, &f)| (e, f, 1.0)).collect()
        } else {
            Vec::new()
        };
        table.extend(rows);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.parquet");
        write_sidecar(&path, &table);
        let source = WeightSource::Sidecar { path: path.clone() };
        match frame_weights(&data, &train, &source, &Quiet) {
            Ok(w) => {
                prop_assert_eq!(w.len(), train.demos.frames());
                prop_assert!(w.iter().all(|x| x.is_finite() && *x >= 0.0));
            }
            Err(e) => {
                one_line(&e)?;
                prop_assert!(e.to_string().contains("w.parquet"), "{e}");
            }
        }
    }

    /// Embedding-cache entries damaged on disk, or edited (rows dropped,
    /// values made non-finite, other episode ends or indices): a hit holds
    /// exactly the dataset's frames; anything else is refused as the cache's.
    #[test]
    fn cache_entries_are_used_or_refused(
        damage in prop::option::of(prop::collection::vec((0.0f64..1.0, any::<u8>()), 1..8)),
        drop_rows in 0usize..3,
        nan_at in prop::option::of(0usize..50),
        shift_index in any::<bool>(),
    ) {
        let (_, job, _, original) = cache_entry();
        let frames = original.0.nrows();
        let (mut x, mut ends, index) = original.clone();
        if drop_rows > 0 {
            x = x.slice(ndarray::s![..frames - drop_rows, ..]).to_owned();
            *ends.last_mut().unwrap() -= drop_rows as i64;
        }
        if let Some(at) = nan_at {
            let n = x.len();
            if let Some(v) = x.iter_mut().nth(at % n) {
                *v = f32::NAN;
            }
        }
        let index: Vec<i64> = index.iter().map(|i| i + i64::from(shift_index)).collect();
        let dir = tempfile::tempdir().unwrap();
        let own = EmbedCache::at(dir.path());
        gsr_data::npz::write_npz(&own.entry(&EmbedCache::key(job).unwrap()), &x, &ends, &vec![true; ends.len()], &index, "{}").unwrap();
        let path = own.entry(&EmbedCache::key(job).unwrap());
        if let Some(damage) = &damage {
            let mut bytes = std::fs::read(&path).unwrap();
            for (at, b) in damage {
                let i = ((bytes.len() - 1) as f64 * at) as usize;
                bytes[i] = *b;
            }
            std::fs::write(&path, bytes).unwrap();
        }
        match load_embedded(job, Some(&own), &Quiet) {
            Ok(loaded) => {
                prop_assert_eq!(loaded.frame_ids.index.len(), frames);
                match &loaded.features {
                    gsr_data::FeatureArray::F32(f) => {
                        prop_assert_eq!(f.nrows(), frames);
                        prop_assert!(f.iter().all(|v| v.is_finite()));
                    }
                    gsr_data::FeatureArray::F64(_) => prop_assert!(false, "embeddings are f32"),
                }
            }
            Err(e) => {
                one_line(&e)?;
                let text = e.to_string();
                prop_assert!(text.contains(".npz") && text.contains("delete it"), "{text}");
            }
        }
    }

    /// Saved searches damaged on disk: the update runs on a search that
    /// reads back whole, or the file is refused.
    #[test]
    fn damaged_saved_searches_are_refused(
        damage in prop::collection::vec((0.0f64..1.0, any::<u8>()), 1..8),
        keep in prop::option::weighted(0.3, 0.0f64..1.0),
    ) {
        let (features, ends, saved) = saved_search();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("search.npz");
        let mut bytes = saved.clone();
        if let Some(keep) = keep {
            bytes.truncate((bytes.len() as f64 * keep) as usize);
        }
        for (at, b) in &damage {
            if bytes.is_empty() {
                break;
            }
            let i = ((bytes.len() - 1) as f64 * at) as usize;
            bytes[i] = *b;
        }
        std::fs::write(&path, bytes).unwrap();
        let episodes = gsr_core::Episodes::new(ends, features.nrows(), None).unwrap();
        let params = GsrParams::default();
        match gsr_data::npz::saved_search::read_saved_search(&path) {
            Ok(file) => {
                if let Err(e) = NeighbourSearch::update(gsr_core::Features::F32(features.view()), &episodes, &params, &file.search, &NoProgress) {
                    one_line(&e)?;
                }
            }
            Err(e) => one_line(&e)?,
        }
    }
}

/// Writes a sidecar of `(episode_index, frame_index, weight)` rows, as
/// `gsr weight` writes one (`index` counts the rows).
fn write_sidecar(path: &Path, rows: &[(i64, i64, f32)]) {
    let ids = gsr_data::dataset::FrameIds {
        index: (0..rows.len() as i64).collect(),
        episode_index: rows.iter().map(|r| r.0).collect(),
        frame_index: rows.iter().map(|r| r.1).collect(),
    };
    let weights: Vec<f32> = rows.iter().map(|r| r.2).collect();
    gsr_data::weights::write_parquet(path, &weights, &ids, &Default::default()).unwrap();
}

/// The cache, job and entry of the small ResNet's embeddings of the frame
/// dataset, and the entry's features, episode ends and indices (made once).
#[allow(clippy::type_complexity)]
fn cache_entry() -> &'static (
    EmbedCache,
    EmbedJob,
    PathBuf,
    (ndarray::Array2<f32>, Vec<i64>, Vec<i64>),
) {
    static ENTRY: std::sync::OnceLock<(
        tempfile::TempDir,
        (
            EmbedCache,
            EmbedJob,
            PathBuf,
            (ndarray::Array2<f32>, Vec<i64>, Vec<i64>),
        ),
    )> = std::sync::OnceLock::new();
    &ENTRY
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let weights = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../gsr-learn/tests/fixtures/resnet18_w4.safetensors");
            let mut encoder =
                EncoderSpec::parse(&format!("resnet18={}", weights.display())).unwrap();
            if let EncoderSpec::Resnet { preprocess, .. } = &mut encoder {
                preprocess.resize = Some(16);
                preprocess.crop = Some(16);
            }
            let job = EmbedJob::new(dataset(true), encoder);
            let cache = EmbedCache::at(dir.path());
            load_embedded(&job, Some(&cache), &Quiet).unwrap();
            let entry = cache.entry(&EmbedCache::key(&job).unwrap());
            let npz = gsr_data::npz::read_npz(&entry).unwrap();
            let gsr_data::FeatureArray::F32(x) = npz.features else {
                panic!("f32 embeddings")
            };
            let parts = (x, npz.episode_ends, npz.episode_index.unwrap());
            (dir, (cache, job, entry, parts))
        })
        .1
}

/// Features of a small synthetic set, its episode ends, and the bytes of
/// its saved search (made once).
fn saved_search() -> &'static (ndarray::Array2<f32>, Vec<i64>, Vec<u8>) {
    static SAVED: std::sync::OnceLock<(ndarray::Array2<f32>, Vec<i64>, Vec<u8>)> =
        std::sync::OnceLock::new();
    SAVED.get_or_init(|| {
        let d = gsr_env::synthetic::mixed_skill_demos(400, 3, 1, &Default::default()).unwrap();
        let x = d.features.clone();
        let episodes = gsr_core::Episodes::new(&d.episode_ends, x.nrows(), None).unwrap();
        let search = NeighbourSearch::new(
            gsr_core::Features::F32(x.view()),
            &episodes,
            &GsrParams::default(),
            &NoProgress,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("search.npz");
        gsr_data::npz::saved_search::write_saved_search(&path, &search.saved().unwrap(), None)
            .unwrap();
        (x, d.episode_ends.clone(), std::fs::read(&path).unwrap())
    })
}
