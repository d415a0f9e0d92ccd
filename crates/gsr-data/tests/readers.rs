//! Every reader on the committed fixtures (`tests/fixtures`, written once by
//! h5py, pyarrow and zarr with `make_fixtures.py`, and by the `tfrecord`
//! package with `make_rlds_fixture.py`): the features built from
//! each format equal the `.npz` the script computed with numpy, and broken
//! files are refused by name. No Python at test time.

use std::path::{Path, PathBuf};

use gsr_data::npz::read_npz;
use gsr_data::open::{LoadOptions, load};
use gsr_data::robomimic::{DemoRecord, FinalObs, write_robomimic};
use gsr_data::{FeatureArray, FeatureNorm};
use ndarray::Array2;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn features(options: LoadOptions) -> (Array2<f64>, Vec<usize>) {
    let loaded = load(&options).unwrap_or_else(|e| panic!("{}: {e}", options.dataset.display()));
    let FeatureArray::F64(x) = loaded.features else {
        panic!("observations are read as float64")
    };
    let ends = (0..loaded.episodes.len())
        .map(|e| loaded.episodes.frame_range(e).end)
        .collect();
    (x, ends)
}

fn npz(name: &str) -> (Array2<f64>, Vec<usize>) {
    let data = read_npz(&fixture(name)).unwrap();
    let FeatureArray::F64(x) = data.features else {
        panic!("{name}: float64 features")
    };
    (x, data.episode_ends.iter().map(|&e| e as usize).collect())
}

/// Options that read `path` with its features as stored (no normalisation).
fn raw_at(path: &Path) -> LoadOptions {
    LoadOptions {
        dataset: path.to_path_buf(),
        feature_norm: Some(FeatureNorm::None),
        ..LoadOptions::default()
    }
}

fn raw(dataset: &str) -> LoadOptions {
    raw_at(&fixture(dataset))
}

#[test]
fn every_format_builds_the_features_numpy_built() {
    for (dataset, want) in [
        ("robomimic.hdf5", "robomimic_raw.npz"),
        ("lerobot_v2.1", "lerobot_raw.npz"),
        ("lerobot_v3.0", "lerobot_raw.npz"),
        ("replay.zarr", "zarr_raw.npz"),
        ("replay.zarr.zip", "zarr_raw.npz"),
        ("replay_folder.zip", "zarr_raw.npz"),
        ("rlds", "rlds_raw.npz"),
        ("replay_f16.zarr", "f16_raw.npz"),
        ("robomimic_f16.hdf5", "f16_raw.npz"),
    ] {
        assert_eq!(features(raw(dataset)), npz(want), "{dataset}");
    }
    let odd = LoadOptions {
        filter_key: Some("odd".into()),
        ..raw("robomimic.hdf5")
    };
    assert_eq!(features(odd), npz("robomimic_odd_raw.npz"));
}

#[test]
fn zscore_matches_numpy_and_quaternion_signs_are_canonical() {
    let (x, _) = features(LoadOptions {
        dataset: fixture("robomimic.hdf5"),
        ..LoadOptions::default()
    });
    let (want, _) = npz("robomimic_zscore.npz");
    let worst = (&x - &want).iter().fold(0.0f64, |m, d| m.max(d.abs()));
    assert!(worst < 1e-9, "z-score differs from numpy's by {worst}");
    // Flipped quaternion signs (the same rotations) give the same features.
    let flipped = features(LoadOptions {
        dataset: fixture("robomimic_flipped.hdf5"),
        ..LoadOptions::default()
    });
    assert_eq!(flipped.0, x);
    let kept = features(LoadOptions {
        dataset: fixture("robomimic_flipped.hdf5"),
        keep_quat_sign: true,
        ..LoadOptions::default()
    });
    assert_ne!(kept.0, x);
}

#[test]
fn broken_files_are_named() {
    let err = |options: LoadOptions| match load(&options) {
        Ok(_) => panic!("{} loaded", options.dataset.display()),
        Err(e) => e.to_string(),
    };
    let msg = err(raw("bad_frames.hdf5"));
    assert!(
        msg.contains("key 'robot0_eef_pos' of demo_0 has 22 frames, expected 23"),
        "{msg}"
    );
    let msg = err(raw("lerobot_bad_info"));
    assert!(
        msg.contains("total_frames = 252, but the data files hold 249 frames"),
        "{msg}"
    );
    let msg = err(LoadOptions {
        obs_keys: Some(vec!["nope".into()]),
        ..raw("robomimic.hdf5")
    });
    assert!(msg.contains("no observation key 'nope'"), "{msg}");
}

fn record(obs: Vec<(&str, Array2<f32>)>) -> DemoRecord {
    let frames = obs[0].1.nrows();
    DemoRecord {
        obs: obs.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        images: Vec::new(),
        actions: Array2::zeros((frames, 2)),
        rewards: vec![0.0; frames],
        dones: vec![0; frames],
        success: true,
        operator: "worse".into(),
        seed: 0,
        step_labels: None,
        final_obs: None,
    }
}

/// A record with its final observation gets robomimic's `next_obs`: every
/// key shifted by one frame, the final observation last; one whose final
/// observation lacks a key or has another width is refused by demo and key.
#[test]
fn next_obs_is_each_actions_outcome_and_a_bad_final_observation_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("next.hdf5");
    let pos = Array2::from_shape_fn((5, 2), |(t, j)| (t * 2 + j) as f32);
    let mut demo = record(vec![("pos", pos.clone())]);
    demo.final_obs = Some(FinalObs {
        obs: vec![("pos".into(), vec![10.0, 11.0])],
        images: Vec::new(),
    });
    write_robomimic(&path, &[demo.clone()], &[], "{}").unwrap();
    let file = hdf5::File::open(&path).unwrap();
    let next: Array2<f32> = file
        .dataset("data/demo_0/next_obs/pos")
        .unwrap()
        .read_2d()
        .unwrap();
    let mut want = Array2::zeros((5, 2));
    want.slice_mut(ndarray::s![..4, ..])
        .assign(&pos.slice(ndarray::s![1.., ..]));
    want.row_mut(4).assign(&ndarray::arr1(&[10.0, 11.0]));
    assert_eq!(next, want);
    drop(file);
    for (last, says) in [
        (
            vec![("other".to_string(), vec![1.0, 2.0])],
            "demo_0: the final observation has no 'pos'",
        ),
        (vec![("pos".to_string(), vec![1.0])], "demo_0: 'pos'"),
    ] {
        let mut bad = demo.clone();
        bad.final_obs = Some(FinalObs {
            obs: last,
            images: Vec::new(),
        });
        let err = write_robomimic(&dir.path().join("bad.hdf5"), &[bad], &[], "{}")
            .unwrap_err()
            .to_string();
        assert!(err.contains(says), "{err}");
        assert!(!dir.path().join("bad.hdf5").exists());
    }
}

#[test]
fn empty_demos_and_widths_that_change_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let quat = |n: usize| Array2::from_elem((n, 4), 0.5f32);
    // A zero-frame demo with a quaternion key.
    let empty = dir.path().join("empty.hdf5");
    write_robomimic(
        &empty,
        &[
            record(vec![("object_quat", quat(5))]),
            record(vec![("object_quat", quat(0))]),
        ],
        &[],
        "{}",
    )
    .unwrap();
    let options = |p: &Path| LoadOptions {
        dataset: p.to_path_buf(),
        ..LoadOptions::default()
    };
    let msg = load(&options(&empty)).err().expect("refused").to_string();
    assert!(msg.contains("demo_1") && msg.contains("no frames"), "{msg}");
    // A key whose width differs between demos.
    let wide = dir.path().join("wide.hdf5");
    write_robomimic(
        &wide,
        &[
            record(vec![("pos", Array2::zeros((6, 3)))]),
            record(vec![("pos", Array2::zeros((6, 2)))]),
        ],
        &[],
        "{}",
    )
    .unwrap();
    let msg = load(&options(&wide)).err().expect("refused").to_string();
    assert!(msg.contains("pos") && msg.contains("demo_1"), "{msg}");
}

#[test]
fn success_attributes_in_every_common_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flags.hdf5");
    let demos: Vec<DemoRecord> = (0..6)
        .map(|_| {
            record(vec![(
                "pos",
                Array2::from_shape_fn((8, 2), |(t, j)| (t * 2 + j) as f32),
            )])
        })
        .collect();
    write_robomimic(&path, &demos, &[], "{}").unwrap();
    {
        let file = hdf5::File::open_rw(&path).unwrap();
        let set_int = |demo: &str, v: i64| {
            let g = file.group(&format!("data/{demo}")).unwrap();
            g.delete_attr("success").unwrap();
            g.new_attr::<i64>()
                .create("success")
                .unwrap()
                .write_scalar(&v)
                .unwrap();
        };
        let set_text = |demo: &str, v: &str| {
            let g = file.group(&format!("data/{demo}")).unwrap();
            g.delete_attr("success").unwrap();
            let text: hdf5::types::VarLenUnicode = v.parse().unwrap();
            g.new_attr::<hdf5::types::VarLenUnicode>()
                .create("success")
                .unwrap()
                .write_scalar(&text)
                .unwrap();
        };
        set_int("demo_0", 0);
        set_int("demo_1", 1);
        set_text("demo_2", "False");
        set_text("demo_3", "true");
    }
    let loaded = load(&LoadOptions {
        dataset: path.clone(),
        ..LoadOptions::default()
    })
    .unwrap();
    let flags: Vec<bool> = (0..6).map(|e| loaded.episodes.success(e)).collect();
    assert_eq!(flags, [false, true, false, true, true, true]);
    drop(loaded);
    {
        let file = hdf5::File::open_rw(&path).unwrap();
        let g = file.group("data/demo_4").unwrap();
        g.delete_attr("success").unwrap();
        let text: hdf5::types::VarLenUnicode = "maybe".parse().unwrap();
        g.new_attr::<hdf5::types::VarLenUnicode>()
            .create("success")
            .unwrap()
            .write_scalar(&text)
            .unwrap();
    }
    let msg = load(&LoadOptions {
        dataset: path,
        ..LoadOptions::default()
    })
    .err()
    .expect("refused")
    .to_string();
    assert!(msg.contains("demo_4") && msg.contains("'maybe'"), "{msg}");
}

#[test]
fn non_finite_observations_are_named_whatever_the_normalisation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.hdf5");
    let mut bad = Array2::from_elem((9, 3), 0.5f32);
    bad[(4, 1)] = f32::NAN;
    write_robomimic(
        &path,
        &[
            record(vec![("pos", Array2::zeros((7, 3)))]),
            record(vec![("pos", bad)]),
        ],
        &[],
        "{}",
    )
    .unwrap();
    for norm in [FeatureNorm::Zscore, FeatureNorm::Minmax, FeatureNorm::None] {
        let msg = load(&LoadOptions {
            dataset: path.clone(),
            feature_norm: Some(norm),
            ..LoadOptions::default()
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(
            msg.contains("pos of demo_1") && msg.contains("frame 4"),
            "{norm:?}: {msg}"
        );
    }
}

#[test]
fn camera_frames_read_alike_from_hdf5_and_zarr() {
    // make_fixtures.py wrote the same uint8 frames into both files.
    use gsr_data::DatasetSource;
    let h5 = gsr_data::robomimic::Robomimic::open(&fixture("robomimic.hdf5")).unwrap();
    let zarr = gsr_data::zarr::ZarrReplay::open(&fixture("replay.zarr")).unwrap();
    assert_eq!(h5.episodes().len(), zarr.episodes().len());
    for e in 0..h5.episodes().len() {
        let n = h5.episodes()[e].frames;
        let wanted = [n - 1, 0, n / 2];
        let a = h5.read_images("agentview_image", e, &wanted).unwrap();
        let b = zarr.read_images("img", e, &wanted).unwrap();
        assert_eq!(a.dim(), (3, 8, 8, 3));
        assert_eq!(a, b, "episode {e}");
        let all = h5
            .read_images("agentview_image", e, &(0..n).collect::<Vec<_>>())
            .unwrap();
        assert_eq!(
            all.index_axis(ndarray::Axis(0), n - 1),
            a.index_axis(ndarray::Axis(0), 0)
        );
    }
    let err = h5
        .read_images("agentview_image", 0, &[10_000])
        .unwrap_err()
        .to_string();
    assert!(err.contains("no frame 10000"), "{err}");
    let err = h5
        .read_images("robot0_eef_pos", 0, &[0])
        .unwrap_err()
        .to_string();
    assert!(err.contains("not frames x H x W x C"), "{err}");
    let lerobot = gsr_data::lerobot::Lerobot::open(&fixture("lerobot_v2.1")).unwrap();
    let err = lerobot
        .read_images("observation.images.front", 0, &[0])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("video feature") && err.contains("observation.images.front"),
        "{err}"
    );
}

#[test]
fn zipped_replay_buffers_read_as_their_directory() {
    // make_fixtures.py zipped replay.zarr twice: with zarr.ZipStore (the
    // buffer at the zip's top) and with an archiver (inside a folder).
    use gsr_data::DatasetSource;
    use gsr_data::zarr::ZarrReplay;
    let dir = ZarrReplay::open(&fixture("replay.zarr")).unwrap();
    for zipped in ["replay.zarr.zip", "replay_folder.zip"] {
        let zip = ZarrReplay::open(&fixture(zipped)).unwrap();
        assert_eq!(zip.episodes(), dir.episodes(), "{zipped}");
        assert_eq!(zip.meta().keys, dir.meta().keys, "{zipped}");
        for e in 0..dir.episodes().len() {
            let all: Vec<usize> = (0..dir.episodes()[e].frames).collect();
            assert_eq!(
                zip.read_images("img", e, &all).unwrap(),
                dir.read_images("img", e, &all).unwrap(),
                "{zipped} episode {e}"
            );
            assert_eq!(
                zip.read_actions(e).unwrap(),
                dir.read_actions(e).unwrap(),
                "{zipped} episode {e}"
            );
        }
    }
}

#[test]
fn zip_files_without_one_replay_buffer_are_named() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let open_err = |path: &Path| match gsr_data::zarr::ZarrReplay::open(path) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e.to_string(),
    };
    let not_zip = dir.path().join("not.zarr.zip");
    std::fs::write(&not_zip, b"these bytes are no zip archive").unwrap();
    let err = open_err(&not_zip);
    assert!(
        err.contains("not.zarr.zip") && err.contains("cannot read it as a zip file"),
        "{err}"
    );
    // A zip of the buffer's arrays twice over, under two folders, and one
    // holding anything but a buffer.
    let source = std::fs::read(fixture("replay.zarr/meta/episode_ends/.zarray")).unwrap();
    let write_zip = |name: &str, entries: &[&str]| {
        let path = dir.path().join(name);
        let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
        for entry in entries {
            zip.start_file(*entry, zip::write::SimpleFileOptions::default())
                .unwrap();
            zip.write_all(&source).unwrap();
        }
        zip.finish().unwrap();
        path
    };
    let two = write_zip(
        "two.zip",
        &["a/meta/episode_ends/.zarray", "b/meta/episode_ends/.zarray"],
    );
    let err = open_err(&two);
    assert!(
        err.contains("2 replay buffers") && err.contains("'a/'") && err.contains("'b/'"),
        "{err}"
    );
    let none = write_zip("none.zip", &["data/state/.zarray"]);
    let err = open_err(&none);
    assert!(err.contains("holds no zarr replay buffer"), "{err}");
    let err = gsr_data::open::load(&raw_at(&dir.path().join("missing.zarr.zip")))
        .err()
        .expect("a missing file is refused")
        .to_string();
    assert!(err.contains("missing.zarr.zip"), "{err}");
}

/// A copy of the LeRobot v2.1 fixture under `dir`, to damage.
fn lerobot_v21_copy(dir: &Path) -> PathBuf {
    let root = dir.join("lerobot");
    for rel in ["meta", "data/chunk-000"] {
        std::fs::create_dir_all(root.join(rel)).unwrap();
    }
    for rel in ["meta/info.json", "meta/episodes.jsonl"] {
        std::fs::copy(fixture("lerobot_v2.1").join(rel), root.join(rel)).unwrap();
    }
    for entry in std::fs::read_dir(fixture("lerobot_v2.1/data/chunk-000")).unwrap() {
        let src = entry.unwrap().path();
        std::fs::copy(
            &src,
            root.join("data/chunk-000").join(src.file_name().unwrap()),
        )
        .unwrap();
    }
    root
}

#[test]
fn lerobot_episodes_without_a_data_file_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = lerobot_v21_copy(dir.path());
    std::fs::remove_file(root.join("data/chunk-000/episode_000002.parquet")).unwrap();
    let err = load(&raw_at(&root))
        .err()
        .expect("a partial dataset is refused")
        .to_string();
    assert!(
        err.contains("total_frames") && err.contains("no data file holds episode 2 "),
        "{err}"
    );
}

#[test]
fn lerobot_nulls_inside_lists_are_named() {
    // pyarrow writes `[None, 0.1, ...]` as a list with a null element, not a
    // null row; its slot holds an arbitrary number that must not be read.
    use arrow_array::cast::AsArray;
    use arrow_array::types::Float32Type;
    use arrow_array::{Array, ArrayRef, ListArray, RecordBatch};
    use std::sync::Arc;
    let dir = tempfile::tempdir().unwrap();
    let root = lerobot_v21_copy(dir.path());
    let file = root.join("data/chunk-000/episode_000002.parquet");
    let batches: Vec<RecordBatch> =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
            std::fs::File::open(&file).unwrap(),
        )
        .unwrap()
        .build()
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(batches.len(), 1, "the fixture's files are one batch each");
    let batch = &batches[0];
    let state = batch
        .column_by_name("observation.state")
        .unwrap()
        .as_list::<i32>();
    let rows: Vec<Option<Vec<Option<f32>>>> = (0..state.len())
        .map(|r| {
            let row = state.value(r);
            let values = row.as_primitive::<Float32Type>();
            Some(
                (0..values.len())
                    .map(|i| (r != 3 || i != 1).then(|| values.value(i)))
                    .collect(),
            )
        })
        .collect();
    let holed: ArrayRef = Arc::new(ListArray::from_iter_primitive::<Float32Type, _, _>(rows));
    let at = batch.schema().index_of("observation.state").unwrap();
    let mut fields: Vec<_> = batch.schema().fields().iter().cloned().collect();
    fields[at] = Arc::new(arrow_schema::Field::new(
        "observation.state",
        holed.data_type().clone(),
        true,
    ));
    let mut columns = batch.columns().to_vec();
    columns[at] = holed;
    let schema = Arc::new(arrow_schema::Schema::new(fields));
    let mut writer = parquet::arrow::ArrowWriter::try_new(
        std::fs::File::create(&file).unwrap(),
        schema.clone(),
        None,
    )
    .unwrap();
    writer
        .write(&RecordBatch::try_new(schema, columns).unwrap())
        .unwrap();
    writer.close().unwrap();
    let err = load(&raw_at(&root))
        .err()
        .expect("a null is refused")
        .to_string();
    assert!(
        err.contains("episode_000002.parquet")
            && err.contains("observation.state")
            && err.contains("missing value in row 3, at position 1"),
        "{err}"
    );
}

/// A copy of the LeRobot v2.1 fixture with an image feature
/// `observation.images.cam`: per frame a PNG (as LeRobot's `{bytes, path}`
/// struct) whose pixels encode the frame's global index.
fn lerobot_with_png_frames(dir: &Path) -> PathBuf {
    use arrow_array::{ArrayRef, BinaryArray, Int64Array, RecordBatch, StringArray, StructArray};
    use arrow_schema::{DataType, Field, Fields};
    use std::sync::Arc;
    let root = dir.join("lerobot");
    std::fs::create_dir_all(root.join("meta")).unwrap();
    std::fs::create_dir_all(root.join("data/chunk-000")).unwrap();
    std::fs::copy(
        fixture("lerobot_v2.1/meta/episodes.jsonl"),
        root.join("meta/episodes.jsonl"),
    )
    .unwrap();
    let mut info: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture("lerobot_v2.1/meta/info.json")).unwrap(),
    )
    .unwrap();
    info["features"]["observation.images.cam"] = serde_json::json!({"dtype": "image", "shape": [6, 5, 3], "names": ["height", "width", "channel"]});
    std::fs::write(root.join("meta/info.json"), info.to_string()).unwrap();
    for entry in std::fs::read_dir(fixture("lerobot_v2.1/data/chunk-000")).unwrap() {
        let src = entry.unwrap().path();
        let file = std::fs::File::open(&src).unwrap();
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
            .unwrap()
            .build()
            .unwrap();
        let batches: Vec<RecordBatch> = reader.map(Result::unwrap).collect();
        let schema = batches[0].schema();
        let fields = Fields::from(vec![
            Field::new("bytes", DataType::Binary, true),
            Field::new("path", DataType::Utf8, true),
        ]);
        let mut out_fields: Vec<Field> =
            schema.fields().iter().map(|f| f.as_ref().clone()).collect();
        out_fields.push(Field::new(
            "observation.images.cam",
            DataType::Struct(fields.clone()),
            true,
        ));
        let out_schema = Arc::new(arrow_schema::Schema::new(out_fields));
        let dst = std::fs::File::create(root.join("data/chunk-000").join(src.file_name().unwrap()))
            .unwrap();
        let mut writer =
            parquet::arrow::ArrowWriter::try_new(dst, out_schema.clone(), None).unwrap();
        for batch in batches {
            let index = batch
                .column_by_name("index")
                .unwrap()
                .as_any()
                .downcast_ref::<Int64Array>()
                .unwrap()
                .clone();
            let pngs: Vec<Vec<u8>> = index
                .iter()
                .map(|i| {
                    let i = i.unwrap() as u8;
                    let img = image::RgbImage::from_fn(5, 6, |x, y| {
                        image::Rgb([i, x as u8 * 40, y as u8 * 40])
                    });
                    let mut bytes = Vec::new();
                    img.write_to(
                        &mut std::io::Cursor::new(&mut bytes),
                        image::ImageFormat::Png,
                    )
                    .unwrap();
                    bytes
                })
                .collect();
            let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(pngs.iter()));
            let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; index.len()]));
            let images: ArrayRef =
                Arc::new(StructArray::new(fields.clone(), vec![bytes, paths], None));
            let mut columns = batch.columns().to_vec();
            columns.push(images);
            writer
                .write(&RecordBatch::try_new(out_schema.clone(), columns).unwrap())
                .unwrap();
        }
        writer.close().unwrap();
    }
    root
}

#[test]
fn lerobot_png_frames_decode_in_frame_order() {
    use gsr_data::DatasetSource;
    let dir = tempfile::tempdir().unwrap();
    let root = lerobot_with_png_frames(dir.path());
    let data = gsr_data::lerobot::Lerobot::open(&root).unwrap();
    for e in 0..data.episodes().len() {
        let n = data.episodes()[e].frames;
        let frames = data
            .read_images("observation.images.cam", e, &[n - 1, 0])
            .unwrap();
        assert_eq!(frames.dim(), (2, 6, 5, 3));
        let index = data.frame_indices(e);
        assert_eq!(frames[(0, 0, 0, 0)], index[n - 1] as u8, "episode {e}");
        assert_eq!(frames[(1, 0, 0, 0)], index[0] as u8);
        assert_eq!(frames[(1, 5, 4, 1)], 160);
        assert_eq!(frames[(1, 5, 4, 2)], 200);
    }
    // Low-dim features still skip the image column.
    let loaded = load(&raw(root.to_str().unwrap())).unwrap();
    assert!(
        loaded
            .keys
            .iter()
            .all(|(k, _)| k != "observation.images.cam")
    );
}

/// The arrays `make_rlds_fixture.py` wrote beside the RLDS shards.
fn rlds_truth() -> (Array2<f64>, ndarray::Array4<u8>, Vec<bool>) {
    let file = std::fs::File::open(fixture("rlds_raw.npz")).unwrap();
    let mut npz = ndarray_npy::NpzReader::new(file).unwrap();
    let actions: Array2<f64> = npz.by_name("actions").unwrap();
    let images: ndarray::Array4<u8> = npz.by_name("images").unwrap();
    let success: ndarray::Array1<bool> = npz.by_name("success").unwrap();
    (actions, images, success.to_vec())
}

#[test]
fn rlds_episodes_read_as_the_tfrecord_writer_wrote_them() {
    use gsr_data::DatasetSource;
    use gsr_data::rlds::Rlds;
    let path = fixture("rlds");
    assert_eq!(
        gsr_data::Format::detect(&path).unwrap(),
        gsr_data::Format::Rlds
    );
    let shard = path.join("toy-train.tfrecord-00001-of-00002");
    assert_eq!(
        gsr_data::Format::detect(&shard).unwrap(),
        gsr_data::Format::Rlds
    );
    let rlds = Rlds::open(&path).unwrap();
    let (actions, images, success) = rlds_truth();
    // Numeric and image observation keys; the language instruction is text.
    let keys: Vec<(&str, Vec<usize>)> = rlds
        .obs_keys()
        .iter()
        .map(|k| (k.name.as_str(), k.frame_shape.clone()))
        .collect();
    assert_eq!(
        keys,
        vec![
            ("gripper_closed", vec![]),
            ("image", vec![6, 5, 3]),
            ("state", vec![3])
        ]
    );
    let frames: Vec<usize> = rlds.episodes().iter().map(|e| e.frames).collect();
    assert_eq!(frames, vec![12, 30, 7, 21, 16]);
    let flags: Vec<bool> = rlds.episodes().iter().map(|e| e.success.unwrap()).collect();
    assert_eq!(flags, success);
    let mut start = 0;
    for (e, &n) in frames.iter().enumerate() {
        let got = rlds.read_actions(e).unwrap();
        assert_eq!(
            got,
            actions.slice(ndarray::s![start..start + n, ..]),
            "actions of {e}"
        );
        let wanted = [n - 1, 0, n / 2];
        let got = rlds.read_images("image", e, &wanted).unwrap();
        for (i, &f) in wanted.iter().enumerate() {
            assert_eq!(
                got.index_axis(ndarray::Axis(0), i),
                images.index_axis(ndarray::Axis(0), start + f),
                "frame {f} of episode {e}"
            );
        }
        start += n;
    }
    // A TFDS split through the filter key; a missing one names those there.
    let train = LoadOptions {
        filter_key: Some("train".into()),
        ..raw("rlds")
    };
    assert_eq!(features(train), npz("rlds_raw.npz"));
    let val = LoadOptions {
        filter_key: Some("val".into()),
        ..raw("rlds")
    };
    let m = load(&val).err().expect("no val split").to_string();
    assert!(
        m.contains("no shards of split 'val' (splits here: train)"),
        "{m}"
    );
    // The one-file form reads that shard's episodes only.
    let one = Rlds::open(&shard).unwrap();
    let frames: Vec<usize> = one.episodes().iter().map(|e| e.frames).collect();
    assert_eq!(frames, vec![21, 16]);
}

#[test]
fn damaged_rlds_shards_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rlds");
    std::fs::create_dir(&root).unwrap();
    for entry in std::fs::read_dir(fixture("rlds")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), root.join(entry.file_name())).unwrap();
    }
    let shard = root.join("toy-train.tfrecord-00001-of-00002");
    let bytes = std::fs::read(&shard).unwrap();
    let msg = |root: &Path| match load(&raw_at(root)) {
        Ok(_) => panic!("{} loaded", root.display()),
        Err(e) => e.to_string(),
    };
    let mut flipped = bytes.clone();
    flipped[40] ^= 0x10;
    std::fs::write(&shard, &flipped).unwrap();
    let m = msg(&root);
    assert!(
        m.contains("toy-train.tfrecord-00001-of-00002") && m.contains("checksum"),
        "{m}"
    );
    std::fs::write(&shard, &bytes[..bytes.len() / 2]).unwrap();
    let m = msg(&root);
    assert!(
        m.contains("toy-train.tfrecord-00001-of-00002") && m.contains("byte"),
        "{m}"
    );
    // A record that is no tf.train.Example, framed correctly.
    let mut framed = Vec::new();
    gsr_data::rlds::tfrecord::write_records(&mut framed, [&[0xffu8, 0xff, 0xff][..]]).unwrap();
    std::fs::write(&shard, &framed).unwrap();
    let m = msg(&root);
    assert!(m.contains("not a tf.train.Example"), "{m}");
    // An episode without steps.
    let no_steps = gsr_data::rlds::Example {
        features: Some(gsr_data::rlds::Features {
            feature: [(
                "steps/is_first".to_string(),
                gsr_data::rlds::Feature {
                    kind: Some(gsr_data::rlds::Kind::Int64(gsr_data::rlds::Int64List {
                        value: vec![],
                    })),
                },
            )]
            .into(),
        }),
    };
    let mut framed = Vec::new();
    let data = prost::Message::encode_to_vec(&no_steps);
    gsr_data::rlds::tfrecord::write_records(&mut framed, [data.as_slice()]).unwrap();
    std::fs::write(&shard, &framed).unwrap();
    let m = msg(&root);
    assert!(m.contains("episode 3 has no steps"), "{m}");
    // An empty directory is refused as no dataset.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(gsr_data::rlds::Rlds::open(&empty).is_err());
}

/// The weights of a feature `.npz` read whole and read out of core in
/// blocks of `rows` frames.
fn weights_whole_and_in_blocks(path: &Path, rows: usize) -> (Vec<f64>, Vec<f64>) {
    use gsr_core::{Episodes, GsrParams, NoProgress, compute_weights};
    let params = GsrParams {
        stride: 2,
        ..GsrParams::default()
    };
    let whole = read_npz(path).unwrap();
    let ep = Episodes::new(
        &whole.episode_ends,
        whole.features.frames(),
        whole.success.as_deref(),
    )
    .unwrap();
    let a = compute_weights(whole.features.view(), &ep, &params, &NoProgress).unwrap();
    let blocks = gsr_data::npz::read_npz_blocks(path).unwrap();
    assert_eq!(blocks.episode_ends, whole.episode_ends);
    let source = blocks.features.with_block_rows(rows);
    let b = compute_weights(&source, &ep, &params, &NoProgress).unwrap();
    (a.frame_weights, b.frame_weights)
}

#[test]
fn out_of_core_npz_gives_the_in_memory_weights() {
    // Written by numpy's np.savez (stored entries, float64).
    for name in ["robomimic_raw.npz", "lerobot_raw.npz", "zarr_raw.npz"] {
        for rows in [1, 7, 1 << 20] {
            let (a, b) = weights_whole_and_in_blocks(&fixture(name), rows);
            assert_eq!(a, b, "{name}, blocks of {rows}");
        }
    }
    // Deflated entries (np.savez_compressed), float32.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("compressed.npz");
    let x = Array2::from_shape_fn((120, 3), |(i, j)| ((i * (j + 2)) as f32 * 0.37).sin());
    let file = std::fs::File::create(&path).unwrap();
    let mut npz = ndarray_npy::NpzWriter::new_compressed(file);
    npz.add_array("features", &x).unwrap();
    npz.add_array("episode_ends", &ndarray::arr1(&[40i64, 75, 120]))
        .unwrap();
    npz.finish().unwrap();
    let (a, b) = weights_whole_and_in_blocks(&path, 11);
    assert_eq!(a, b);
}

#[test]
fn float16_features_are_streamed_and_widened_exactly() {
    use gsr_core::{Episodes, Features, GsrParams, NoProgress, compute_weights};
    use gsr_data::npz::blocks::write_npz_streamed;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("half.npz");
    let x = Array2::from_shape_fn((90, 4), |(i, j)| ((i + 3 * j) as f32 * 0.11).cos());
    let ends = [30i64, 61, 90];
    let mut next = |start: usize| {
        x.slice(ndarray::s![start..(start + 25).min(90), ..])
            .to_owned()
    };
    write_npz_streamed(&path, 90, 4, true, &mut next, &ends, &[true, false, true]).unwrap();
    let rounded = x.mapv(|v| half::f16::from_f32(v).to_f32());
    // Read whole, float16 is widened to float32 as the blocks are.
    let whole = read_npz(&path).unwrap();
    let FeatureArray::F32(widened) = whole.features else {
        panic!("float16 is read as float32")
    };
    assert_eq!(widened, rounded);
    let blocks = gsr_data::npz::read_npz_blocks(&path).unwrap();
    assert_eq!(blocks.features.dtype(), "float16");
    assert_eq!(blocks.success, Some(vec![true, false, true]));
    let ep = Episodes::new(&ends, 90, blocks.success.as_deref()).unwrap();
    let p = GsrParams::default();
    let want = compute_weights(Features::F32(rounded.view()), &ep, &p, &NoProgress).unwrap();
    let got = compute_weights(blocks.features.with_block_rows(8), &ep, &p, &NoProgress).unwrap();
    assert_eq!(want.frame_weights, got.frame_weights);
}

/// An `.npz` of 20 frames x 2 features with `episode_ends` as given.
fn npz_with_ends<T: ndarray_npy::WritableElement>(dir: &Path, name: &str, ends: Vec<T>) -> PathBuf {
    let path = dir.join(name);
    let mut npz = ndarray_npy::NpzWriter::new(std::fs::File::create(&path).unwrap());
    let x = Array2::from_shape_fn((20, 2), |(i, j)| (i * 2 + j) as f32);
    npz.add_array("features", &x).unwrap();
    npz.add_array("episode_ends", &ndarray::Array1::from(ends))
        .unwrap();
    npz.finish().unwrap();
    path
}

#[test]
fn npz_episode_ends_of_every_integer_type_are_read() {
    let dir = tempfile::tempdir().unwrap();
    for path in [
        npz_with_ends(dir.path(), "u8.npz", vec![8u8, 20]),
        npz_with_ends(dir.path(), "i8.npz", vec![8i8, 20]),
        npz_with_ends(dir.path(), "u16.npz", vec![8u16, 20]),
        npz_with_ends(dir.path(), "i16.npz", vec![8i16, 20]),
    ] {
        let read = read_npz(&path).unwrap();
        assert_eq!(read.episode_ends, vec![8, 20], "{}", path.display());
    }
    let float = npz_with_ends(dir.path(), "float.npz", vec![8.0f64, 20.0]);
    let err = read_npz(&float).unwrap_err().to_string();
    assert!(
        err.contains("episode_ends") && err.contains("an integer type"),
        "{err}"
    );
}

#[test]
fn out_of_core_npz_faults_are_named() {
    use gsr_core::{Episodes, GsrParams, NoProgress, compute_weights};
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, add: &dyn Fn(&mut ndarray_npy::NpzWriter<std::fs::File>)| {
        let path = dir.path().join(name);
        let mut npz = ndarray_npy::NpzWriter::new(std::fs::File::create(&path).unwrap());
        add(&mut npz);
        npz.add_array("episode_ends", &ndarray::arr1(&[5i64, 10]))
            .unwrap();
        npz.finish().unwrap();
        path
    };
    let x = Array2::from_shape_fn((10, 2), |(i, j)| (i * 2 + j) as f32);
    let fortran = write("fortran.npz", &|npz| {
        let mut f = Array2::<f32>::zeros(ndarray::ShapeBuilder::f((10, 2)));
        f.assign(&x);
        npz.add_array("features", &f).unwrap();
    });
    let ints = write("ints.npz", &|npz| {
        npz.add_array("features", &x.mapv(|v| v as i32)).unwrap();
    });
    let flat = write("flat.npz", &|npz| {
        npz.add_array("features", &ndarray::Array1::<f32>::zeros(10))
            .unwrap();
    });
    for (path, want) in [
        (&fortran, "Fortran order"),
        (&ints, "element type"),
        (&flat, "expected 2-D"),
    ] {
        let err = gsr_data::npz::read_npz_blocks(path)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&*path.to_string_lossy())
                && err.contains("'features'")
                && err.contains(want),
            "{err}"
        );
    }
    // A damaged byte inside the stored features: the archive's CRC check at
    // the end of the entry names the file and the array.
    let good = write("good.npz", &|npz| npz.add_array("features", &x).unwrap());
    let mut bytes = std::fs::read(&good).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == 7.0f32.to_le_bytes())
        .unwrap();
    bytes[at + 1] ^= 0x10;
    let damaged = dir.path().join("damaged.npz");
    std::fs::write(&damaged, bytes).unwrap();
    let blocks = gsr_data::npz::read_npz_blocks(&damaged).unwrap();
    let ep = Episodes::new(&blocks.episode_ends, 10, None).unwrap();
    let err = compute_weights(&blocks.features, &ep, &GsrParams::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("damaged.npz") && err.contains("'features'"),
        "{err}"
    );
}

/// A search saved on the first episodes of a fixture, written and read back,
/// updates to the weights of a fresh run on all of them; damaged files are
/// named by array.
#[test]
fn saved_searches_round_trip_and_damaged_ones_are_named() {
    use gsr_core::{Episodes, GsrParams, NeighbourSearch, NoProgress, compute_weights};
    use gsr_data::npz::saved_search::{read_saved_search, write_saved_search};
    let npz = read_npz(&fixture("robomimic_raw.npz")).unwrap();
    let FeatureArray::F64(x) = &npz.features else {
        panic!("the fixture is float64")
    };
    let ends = &npz.episode_ends;
    let params = GsrParams {
        stride: 2,
        ..GsrParams::default()
    };
    let saved_eps = ends.len() - 1;
    let cut = ends[saved_eps - 1] as usize;
    let old = Episodes::new(&ends[..saved_eps], cut, None).unwrap();
    let head = x.slice(ndarray::s![..cut, ..]);
    let saved = NeighbourSearch::new(gsr_core::Features::F64(head), &old, &params, &NoProgress)
        .unwrap()
        .saved()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("search.npz");
    write_saved_search(&path, &saved, None).unwrap();
    let back = read_saved_search(&path).unwrap().search;
    assert_eq!(back, saved);
    let all = Episodes::new(ends, x.nrows(), None).unwrap();
    let updated = NeighbourSearch::update(npz.features.view(), &all, &params, &back, &NoProgress)
        .unwrap()
        .weights(&params, &NoProgress)
        .unwrap();
    let fresh = compute_weights(npz.features.view(), &all, &params, &NoProgress).unwrap();
    assert_eq!(updated.frame_weights, fresh.frame_weights);

    let msg = |p: &Path| read_saved_search(p).unwrap_err().to_string();
    // A feature file is not a saved search.
    let m = msg(&fixture("robomimic_raw.npz"));
    assert!(m.contains("not a saved search"), "{m}");
    // Parts that contradict each other, written as they are.
    let mut broken = saved.clone();
    broken.idx[1] = 9_999;
    write_saved_search(&path, &broken, None).unwrap();
    let m = msg(&path);
    assert!(
        m.contains("search.npz") && m.contains("names vertex 9999"),
        "{m}"
    );
    // A missing or mistyped array.
    let rewrite = |drop: &str, retype: Option<&str>| {
        let mut reader =
            ndarray_npy::NpzReader::new(std::fs::File::open(dir.path().join("good.npz")).unwrap())
                .unwrap();
        let names = reader.names().unwrap();
        let out = dir.path().join("edited.npz");
        let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&out).unwrap());
        for name in names {
            let key = name.trim_end_matches(".npy").to_string();
            if key == drop {
                continue;
            }
            macro_rules! copy {
                ($($t:ty),+) => {{
                    let mut done = false;
                    $(
                        if !done {
                            if let Ok(a) = reader.by_name::<ndarray::OwnedRepr<$t>, ndarray::IxDyn>(&name) {
                                if retype == Some(key.as_str()) {
                                    w.add_array(key.as_str(), &a.mapv(|v| v as f64)).unwrap();
                                } else {
                                    w.add_array(key.as_str(), &a).unwrap();
                                }
                                done = true;
                            }
                        }
                    )+
                    assert!(done, "{key}");
                }};
            }
            copy!(u8, i64, u64, f64, u32, f32);
        }
        w.finish().unwrap();
        out
    };
    write_saved_search(&dir.path().join("good.npz"), &saved, None).unwrap();
    let m = msg(&rewrite("keys", None));
    assert!(m.contains("missing array 'keys'"), "{m}");
    let m = msg(&rewrite("", Some("lens")));
    assert!(m.contains("'lens' is not uint32"), "{m}");
    let m = msg(&rewrite("", Some("keys")));
    assert!(m.contains("'keys' is not float32"), "{m}");
}
