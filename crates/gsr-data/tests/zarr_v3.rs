//! A zarr v3 replay buffer (written with zarrs; the Python writers in CI make
//! v2 stores) read back through the adapter and the feature builder.

use std::sync::Arc;

use gsr_data::zarr::ZarrReplay;
use gsr_data::{DatasetSource, FeatureNorm, FeatureOptions, build_features};
use ndarray::{Array2, Array4, ArrayD};
use zarrs::array::{ArrayBuilder, data_type};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

fn store_array<T: zarrs::array::Element + 'static>(
    store: &Arc<FilesystemStore>,
    path: &str,
    values: ArrayD<T>,
    dtype: zarrs::array::DataType,
    fill: impl Into<zarrs::array::FillValue>,
) {
    let shape: Vec<u64> = values.shape().iter().map(|&d| d as u64).collect();
    let mut chunks = shape.clone();
    chunks[0] = 7;
    let array = ArrayBuilder::new(shape, chunks, dtype, fill.into())
        .build(store.clone(), path)
        .unwrap();
    array.store_metadata().unwrap();
    array
        .store_array_subset(&array.subset_all(), values)
        .unwrap();
}

#[test]
fn v3_store_reads_like_v2() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("buffer.zarr");
    let store = Arc::new(FilesystemStore::new(&root).unwrap());
    for g in ["/", "/data", "/meta"] {
        GroupBuilder::new()
            .build(store.clone(), g)
            .unwrap()
            .store_metadata()
            .unwrap();
    }
    let frames = 30;
    let state = Array2::from_shape_fn((frames, 3), |(t, k)| (t * 3 + k) as f32 * 0.5);
    store_array(
        &store,
        "/data/state",
        state.clone().into_dyn(),
        data_type::float32(),
        0.0f32,
    );
    let action = Array2::<f32>::zeros((frames, 2));
    store_array(
        &store,
        "/data/action",
        action.into_dyn(),
        data_type::float32(),
        0.0f32,
    );
    let img = Array4::<u8>::zeros((frames, 4, 4, 3));
    store_array(&store, "/data/img", img.into_dyn(), data_type::uint8(), 0u8);
    let ends = ndarray::arr1(&[10i64, 18, 30]);
    store_array(
        &store,
        "/meta/episode_ends",
        ends.into_dyn(),
        data_type::int64(),
        0i64,
    );

    let replay = ZarrReplay::open(&root).unwrap();
    let frames_per_episode: Vec<usize> = replay.episodes().iter().map(|e| e.frames).collect();
    assert_eq!(frames_per_episode, vec![10, 8, 12]);
    let keys: Vec<&str> = replay.obs_keys().iter().map(|k| k.name.as_str()).collect();
    assert_eq!(keys, vec!["img", "state"]);
    assert!(replay.obs_keys()[0].is_image());
    assert_eq!(replay.read_actions(1).unwrap().dim(), (8, 2));
    let built = build_features(
        &replay,
        &[0, 1, 2],
        &FeatureOptions {
            norm: FeatureNorm::None,
            ..FeatureOptions::default()
        },
    )
    .unwrap();
    assert_eq!(built.features, state.mapv(f64::from));
    assert_eq!(built.episode_ends, vec![10, 18, 30]);
    assert_eq!(built.keys, vec![("state".to_string(), 3)]);
}
