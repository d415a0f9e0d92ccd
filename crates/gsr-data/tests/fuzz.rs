//! In-process fuzzing of every reader: generated `.npy` headers, mutated
//! LeRobot `info.json` and zarr metadata (values replaced by huge, negative,
//! fractional, wrongly typed ones, keys removed), robomimic attributes of
//! every type, and damaged bytes (truncation, overwritten runs) of every
//! fixture file. Each case must load or fail with a `DataError`; a panic
//! fails the test, and an abort or a hang stops it.
//!
//! CI runs 256 cases per property from a fixed seed. The long run, one
//! million inputs per reader (20,000 cases took 1-2 minutes per property
//! on 2 cores, so about an hour each):
//!
//! ```text
//! PROPTEST_CASES=1000000 PROPTEST_RNG_SEED=$RANDOM \
//!     cargo test --release -p gsr-data --test fuzz -- --test-threads 2
//! ```
//!
//! `damaged_hdf5_files_never_panic` is the slowest property (each case
//! writes and reopens an HDF5 file), so it is its own target: a long run can
//! take it alone, or `--skip damaged_hdf5` leave it out. It is why gsr links
//! HDF5 2.x built from source: Debian 12's libhdf5 1.10 crashed inside its
//! own reads on about one in 6,000 of these files (a corrupted global heap
//! under a string attribute, `H5HG_read`), which no check in our code could
//! guard.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use gsr_data::npz::read_npz;
use gsr_data::open::{LoadOptions, load};
use gsr_data::robomimic::{DemoRecord, write_robomimic};
use ndarray::Array2;
use proptest::prelude::*;
use serde_json::Value;

mod common;
use common::{config, damage};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Loads `dataset` with the default options in process: a panic is the
/// failure; a loaded dataset must be consistent (one finite feature row per
/// frame, episodes covering the frames).
fn loads_or_refuses(dataset: &Path) -> Result<(), TestCaseError> {
    let options = LoadOptions {
        dataset: dataset.to_path_buf(),
        ..LoadOptions::default()
    };
    let outcome = catch_unwind(AssertUnwindSafe(|| load(&options)));
    match outcome {
        Err(panic) => {
            let text = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(TestCaseError::fail(format!(
                "{}: panicked: {text}",
                dataset.display()
            )))
        }
        Ok(Err(e)) => {
            let text = e.to_string();
            prop_assert!(!text.contains('\n'), "a multi-line error: {text}");
            Ok(())
        }
        Ok(Ok(loaded)) => {
            let view = loaded.features.view();
            prop_assert_eq!(view.frames(), loaded.episodes.frames());
            prop_assert!(
                view.check_finite().is_ok(),
                "{}: non-finite features loaded",
                dataset.display()
            );
            Ok(())
        }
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

/// Copies fixture `root` (a file or a directory) into `dir`; returns the
/// copy and the copy of `inner` inside it (the file to damage).
fn copy_fixture(dir: &Path, root: &str, inner: &str) -> (PathBuf, PathBuf) {
    let copy = dir.join(root);
    if fixture(root).is_dir() {
        copy_dir(&fixture(root), &copy);
    } else {
        std::fs::copy(fixture(root), &copy).unwrap();
    }
    let target = if inner.is_empty() {
        copy.clone()
    } else {
        copy.join(inner)
    };
    (copy, target)
}

/// A JSON value a careless or hostile writer might put anywhere.
fn odd_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        Just(serde_json::json!(-1)),
        Just(serde_json::json!(0)),
        Just(serde_json::json!(1u64 << 40)),
        Just(serde_json::json!(u64::MAX)),
        Just(serde_json::json!(i64::MIN)),
        Just(serde_json::json!(2.5)),
        Just(serde_json::json!(1e300)),
        Just(serde_json::json!("")),
        Just(serde_json::json!("<f8")),
        Just(serde_json::json!("video")),
        Just(serde_json::json!([])),
        Just(serde_json::json!([1u64 << 40, 3])),
        Just(serde_json::json!([0])),
        Just(serde_json::json!({})),
        (0i64..20).prop_map(Value::from),
        "[a-z{}0-9_]{0,12}".prop_map(Value::from),
    ]
}

/// One edit of a JSON document: the `at`-th node (in document order) is
/// replaced by `value`, or removed from its parent when `remove` is set.
#[derive(Debug, Clone)]
struct JsonEdit {
    at: f64,
    remove: bool,
    value: Value,
}

fn json_edits() -> impl Strategy<Value = Vec<JsonEdit>> {
    prop::collection::vec(
        (0.0f64..1.0, prop::bool::weighted(0.2), odd_value())
            .prop_map(|(at, remove, value)| JsonEdit { at, remove, value }),
        1..4,
    )
}

fn count_nodes(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count_nodes).sum(),
        Value::Object(o) => o.values().map(count_nodes).sum(),
        _ => 0,
    }
}

/// Applies `edit` to node number `*left` (counting down) below `v`; true once applied.
fn edit_node(v: &mut Value, left: &mut usize, edit: &JsonEdit) -> bool {
    let children: Vec<String> = match v {
        Value::Object(o) => o.keys().cloned().collect(),
        Value::Array(a) => (0..a.len()).map(|i| i.to_string()).collect(),
        _ => return false,
    };
    for key in children {
        let child = match v {
            Value::Object(o) => o.get_mut(&key),
            Value::Array(a) => a.get_mut(key.parse::<usize>().unwrap()),
            _ => None,
        }
        .unwrap();
        if *left == 0 {
            if edit.remove {
                match v {
                    Value::Object(o) => {
                        o.remove(&key);
                    }
                    Value::Array(a) => {
                        a.remove(key.parse::<usize>().unwrap());
                    }
                    _ => {}
                }
            } else {
                *child = edit.value.clone();
            }
            return true;
        }
        *left -= 1;
        if edit_node(child, left, edit) {
            return true;
        }
    }
    false
}

fn edit_json(path: &Path, edits: &[JsonEdit]) {
    let mut doc: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    for edit in edits {
        let nodes = count_nodes(&doc) - 1;
        if nodes == 0 {
            doc = edit.value.clone();
            continue;
        }
        let mut left = ((nodes - 1) as f64 * edit.at) as usize;
        edit_node(&mut doc, &mut left, edit);
    }
    std::fs::write(path, serde_json::to_vec(&doc).unwrap()).unwrap();
}

/// An `.npy` header as a writer might get it wrong.
#[derive(Debug, Clone)]
struct NpyHeader {
    descr: String,
    fortran: String,
    shape: Vec<String>,
    body: usize,
    pad: bool,
}

fn npy_header() -> impl Strategy<Value = NpyHeader> {
    let dim = prop_oneof![
        (0u64..6).prop_map(|d| d.to_string()),
        Just((1u64 << 40).to_string()),
        Just(u64::MAX.to_string()),
        Just("18446744073709551616".to_string()),
        Just("-1".to_string()),
        Just("2.5".to_string()),
        Just("'a'".to_string()),
    ];
    (
        prop::sample::select(vec![
            "<f4", "<f8", ">f8", "<f2", "|b1", "<i8", "<u2", "<U3", "|O", "<c16", "f4", "", "<f99",
        ]),
        prop::sample::select(vec!["False", "True", "0", "None"]),
        prop::collection::vec(dim, 0..4),
        0usize..200,
        any::<bool>(),
    )
        .prop_map(|(descr, fortran, shape, body, pad)| NpyHeader {
            descr: descr.to_string(),
            fortran: fortran.to_string(),
            shape,
            body,
            pad,
        })
}

impl NpyHeader {
    fn bytes(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!("({})", self.shape.join(", ")),
        };
        let mut dict = format!(
            "{{'descr': '{}', 'fortran_order': {}, 'shape': {shape}, }}",
            self.descr, self.fortran
        );
        if self.pad {
            while (10 + dict.len() + 1) % 64 != 0 {
                dict.push(' ');
            }
        }
        dict.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        out.extend_from_slice(dict.as_bytes());
        out.extend((0..self.body).map(|i| (i * 37) as u8));
        out
    }
}

fn write_npz(path: &Path, entries: &[(&str, Vec<u8>)]) {
    use std::io::Write;
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    for (name, bytes) in entries {
        zip.start_file(
            *name,
            zip::write::SimpleFileOptions::default()
                .compression_method(zip::CompressionMethod::Stored),
        )
        .unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
}

/// A valid `episode_ends.npy` for `frames` frames in two episodes.
fn episode_ends_npy(frames: i64) -> Vec<u8> {
    let mut out = Vec::new();
    ndarray_npy::WriteNpyExt::write_npy(&ndarray::arr1(&[frames / 2, frames]), &mut out).unwrap();
    out
}

/// One attribute value of any HDF5 type robomimic writers produce (and some they should not).
#[derive(Debug, Clone)]
enum Attr {
    Bool(bool),
    Int(i64),
    Float(f64),
    Text(String),
    Ints(Vec<i64>),
}

fn attr() -> impl Strategy<Value = Attr> {
    prop_oneof![
        any::<bool>().prop_map(Attr::Bool),
        prop_oneof![Just(0i64), Just(1), Just(-1), Just(i64::MAX), 2i64..50].prop_map(Attr::Int),
        prop_oneof![Just(0.0f64), Just(1.0), Just(f64::NAN), Just(0.5)].prop_map(Attr::Float),
        "(true|false|True|FALSE|0|1| 1 |yes|\\{\\}|\\{\"env_name\": 3\\}|[a-z ]{0,10})"
            .prop_map(Attr::Text),
        prop::collection::vec(-2i64..300, 0..4).prop_map(Attr::Ints),
    ]
}

impl Attr {
    fn write(&self, loc: &hdf5::Location, name: &str) {
        use hdf5::types::VarLenUnicode;
        if loc.attr(name).is_ok() {
            loc.delete_attr(name).unwrap();
        }
        let builder = loc.new_attr_builder();
        match self {
            Attr::Bool(v) => builder.with_data(&ndarray::arr0(*v)).create(name),
            Attr::Int(v) => builder.with_data(&ndarray::arr0(*v)).create(name),
            Attr::Float(v) => builder.with_data(&ndarray::arr0(*v)).create(name),
            Attr::Text(s) => builder
                .with_data(&ndarray::arr0(s.parse::<VarLenUnicode>().unwrap()))
                .create(name),
            Attr::Ints(v) => builder.with_data(&ndarray::arr1(v)).create(name),
        }
        .unwrap();
    }
}

/// A small valid robomimic file of three demos.
fn robomimic_file(path: &Path) {
    let demo = |frames: usize, success: bool| DemoRecord {
        obs: vec![(
            "robot0_eef_pos".into(),
            Array2::from_shape_fn((frames, 3), |(r, c)| (r * 3 + c) as f32 * 0.1),
        )],
        images: Vec::new(),
        actions: Array2::from_elem((frames, 2), 0.5),
        rewards: vec![0.0; frames],
        dones: vec![0; frames],
        success,
        operator: "worse".into(),
        seed: 1,
        step_labels: None,
        final_obs: None,
    };
    write_robomimic(
        path,
        &[demo(6, true), demo(4, false), demo(5, true)],
        &[("train".into(), vec![0, 2])],
        "{\"env_name\": \"Lift\"}",
    )
    .unwrap();
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn npy_headers_never_panic(header in npy_header(), frames in 0i64..8) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        write_npz(&path, &[("features.npy", header.bytes()), ("episode_ends.npy", episode_ends_npy(frames))]);
        let outcome = catch_unwind(|| read_npz(&path));
        prop_assert!(outcome.is_ok(), "{header:?}: panicked");
        loads_or_refuses(&path)?;
        // Out of core: opening, and weighting what opened, refuse or succeed.
        let streamed = catch_unwind(|| {
            let npz = gsr_data::npz::read_npz_blocks(&path).map_err(|e| e.to_string())?;
            let episodes = gsr_core::Episodes::new(
                &npz.episode_ends,
                gsr_core::FrameBlocks::frames(&npz.features),
                None,
            )
            .map_err(|e| e.to_string())?;
            let params = gsr_core::GsrParams::default();
            gsr_core::compute_weights(&npz.features, &episodes, &params, &gsr_core::NoProgress)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
        match streamed {
            Err(_) => prop_assert!(false, "{header:?}: out of core panicked"),
            Ok(Err(text)) => prop_assert!(!text.contains('\n'), "a multi-line error: {text}"),
            Ok(Ok(())) => {}
        }
    }

    #[test]
    fn damaged_saved_searches_never_panic(damage in damage()) {
        use gsr_data::npz::saved_search::{read_saved_search, write_saved_search};
        let npz = read_npz(&fixture("robomimic_raw.npz")).unwrap();
        let frames = npz.features.frames();
        let episodes = gsr_core::Episodes::new(&npz.episode_ends, frames, None).unwrap();
        let params = gsr_core::GsrParams { stride: 2, ..gsr_core::GsrParams::default() };
        let search = gsr_core::NeighbourSearch::new(
            npz.features.view(), &episodes, &params, &gsr_core::NoProgress,
        ).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("search.npz");
        write_saved_search(&path, &search.saved().unwrap(), None).unwrap();
        damage.apply(&path);
        // Reading refuses or gives a consistent search; updating with what was
        // read refuses or succeeds; nothing panics, every error is one line.
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let saved = read_saved_search(&path).map_err(|e| e.to_string())?.search;
            gsr_core::NeighbourSearch::update(
                npz.features.view(), &episodes, &params, &saved, &gsr_core::NoProgress,
            )
            .and_then(|s| s.weights(&params, &gsr_core::NoProgress))
            .map(|_| ())
            .map_err(|e| e.to_string())
        }));
        match outcome {
            Err(_) => prop_assert!(false, "{damage:?}: panicked"),
            Ok(Err(text)) => prop_assert!(!text.contains('\n'), "a multi-line error: {text}"),
            Ok(Ok(())) => {}
        }
    }

    #[test]
    fn lerobot_info_edits_never_panic(
        version in prop::sample::select(vec!["lerobot_v2.1", "lerobot_v3.0"]),
        edits in json_edits(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let (root, info) = copy_fixture(dir.path(), version, "meta/info.json");
        edit_json(&info, &edits);
        loads_or_refuses(&root)?;
    }

    #[test]
    fn zarr_metadata_edits_never_panic(
        array in prop::sample::select(vec![
            "meta/episode_ends/.zarray",
            "data/state/.zarray",
            "data/action/.zarray",
            "data/gripper/.zarray",
        ]),
        edits in json_edits(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let (root, meta) = copy_fixture(dir.path(), "replay.zarr", array);
        edit_json(&meta, &edits);
        loads_or_refuses(&root)?;
    }

    #[test]
    fn robomimic_attributes_never_panic(
        attrs in prop::collection::vec((0usize..5, attr()), 1..5),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("demos.hdf5");
        robomimic_file(&path);
        {
            let file = hdf5::File::open_rw(&path).unwrap();
            for (which, value) in &attrs {
                let (group, name) = match which {
                    0 => ("data/demo_1", "success"),
                    1 => ("data/demo_0", "num_samples"),
                    2 => ("data", "env_args"),
                    3 => ("data/demo_2", "operator"),
                    _ => ("data", "total"),
                };
                value.write(&file.group(group).unwrap(), name);
            }
        }
        loads_or_refuses(&path)?;
    }

    #[test]
    fn damaged_files_never_panic(
        which in prop::sample::select(vec![
            ("robomimic_zscore.npz", ""),
            ("lerobot_v2.1", "data/chunk-000/episode_000003.parquet"),
            ("lerobot_v2.1", "meta/episodes.jsonl"),
            ("lerobot_v3.0", "data/chunk-000/file-000.parquet"),
            ("lerobot_v3.0", "meta/info.json"),
            ("replay.zarr", "data/state/0.0"),
            ("replay.zarr", "meta/episode_ends/0"),
            ("replay.zarr", "data/state/.zarray"),
            ("rlds", "toy-train.tfrecord-00000-of-00002"),
        ]),
        damage in damage(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let (root, target) = copy_fixture(dir.path(), which.0, which.1);
        damage.apply(&target);
        loads_or_refuses(&root)?;
    }

    #[test]
    fn damaged_hdf5_files_never_panic(damage in damage()) {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = copy_fixture(dir.path(), "robomimic.hdf5", "");
        damage.apply(&path);
        loads_or_refuses(&path)?;
    }
}
