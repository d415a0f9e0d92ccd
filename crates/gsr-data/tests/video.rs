//! LeRobot video features read through the ffmpeg libraries, against clips
//! the `ffmpeg` command encodes here (installed by `scripts/setup`) from
//! frames whose pixels spell their global `index` in binary: the frames
//! read back must be the exact frames asked for (by timestamp), within a
//! per-pixel error bound for the lossy codecs, in v2.1 (a file per episode)
//! and v3.0 (episodes concatenated, placed by the episodes metadata), for
//! H.264, HEVC and AV1 (SVT-AV1 with LeRobot's settings, decoded by dav1d).
//! Bad videos and metadata are refused by name, and damaged clips (cut
//! short, bytes overwritten; `PROPTEST_CASES` as in `fuzz.rs`) load or fail
//! with an error, never a panic or a crash.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch};
use arrow_schema::{Field, Schema};
use gsr_data::DatasetSource;
use gsr_data::lerobot::Lerobot;
use proptest::prelude::*;

mod common;

const KEY: &str = "observation.images.front";
const SIDE: usize = 64;
const FPS: f64 = 10.0;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The frame of global index `index`: eight columns, white where the
/// index has that bit set, dark elsewhere (grey, so chroma subsampling loses nothing).
fn frame(index: i64) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(SIDE * SIDE * 3);
    for _y in 0..SIDE {
        for x in 0..SIDE {
            let bit = (index >> (x / 8)) & 1;
            let v = if bit == 1 { 220 } else { 30 };
            rgb.extend_from_slice(&[v, v, v]);
        }
    }
    rgb
}

/// The index a decoded frame spells (each column's middle pixels, thresholded).
fn spelled(frames: &ndarray::Array4<u8>, i: usize) -> i64 {
    (0..8)
        .map(|b| {
            let mean: f64 = (2..6)
                .map(|dx| f64::from(frames[(i, SIDE / 2, b * 8 + dx, 1)]))
                .sum::<f64>()
                / 4.0;
            i64::from(mean > 128.0) << b
        })
        .sum()
}

/// Encoder arguments: LeRobot's AV1 settings (`libsvtav1`, `g=2`, `crf=30`),
/// and H.264 / HEVC with B-frames and longer groups of pictures.
fn codec_args(codec: &str) -> Vec<&'static str> {
    match codec {
        "libsvtav1" => vec!["-c:v", "libsvtav1", "-g", "2", "-crf", "30"],
        "libx264" => vec!["-c:v", "libx264", "-g", "12", "-bf", "2", "-crf", "12"],
        "libx265" => vec![
            "-c:v",
            "libx265",
            "-g",
            "12",
            "-crf",
            "12",
            "-x265-params",
            "log-level=error",
        ],
        other => panic!("no settings for {other}"),
    }
}

/// Encodes the frames of global indices `indices` into `out` at 10 fps.
fn encode(indices: &[i64], codec: &str, out: &Path) {
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let raw = out.with_extension("rgb");
    let bytes: Vec<u8> = indices.iter().flat_map(|&i| frame(i)).collect();
    std::fs::write(&raw, bytes).unwrap();
    let size = format!("{SIDE}x{SIDE}");
    let run = Command::new("ffmpeg")
        .args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args(["-s", &size, "-r", "10", "-i"])
        .arg(&raw)
        .args(codec_args(codec))
        .args(["-pix_fmt", "yuv420p"])
        .arg(out)
        .output()
        .expect("the ffmpeg command (installed by scripts/setup) encodes the test clips");
    assert!(
        run.status.success(),
        "ffmpeg {codec} failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::remove_file(raw).unwrap();
}

/// A copy of a LeRobot fixture with a 64 px video feature and `video_path`.
fn with_video_info(version: &str, dir: &Path, template: &str) -> PathBuf {
    let root = dir.join(version);
    let src = fixture(&format!("lerobot_{version}"));
    for entry in walk(&src) {
        let rel = entry.strip_prefix(&src).unwrap();
        std::fs::create_dir_all(root.join(rel).parent().unwrap()).unwrap();
        std::fs::copy(&entry, root.join(rel)).unwrap();
    }
    let info_path = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
    info["features"][KEY]["shape"] = serde_json::json!([SIDE, SIDE, 3]);
    info["video_path"] = template.into();
    std::fs::write(&info_path, info.to_string()).unwrap();
    root
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// v2.1: one clip per episode.
fn v21_dataset(dir: &Path, codec: &str) -> PathBuf {
    let root = with_video_info(
        "v2.1",
        dir,
        "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    );
    let data = Lerobot::open(&root).unwrap();
    for e in 0..data.episodes().len() {
        let file = root.join(format!(
            "videos/chunk-000/{KEY}/episode_{:06}.mp4",
            data.episode_indices()[e]
        ));
        encode(&data.frame_indices(e), codec, &file);
    }
    root
}

/// v3.0: episodes 0-3 in `file-000`, 4-7 in `file-001`, placed by the
/// episodes metadata (`from_timestamp` / `to_timestamp` in each file).
fn v30_dataset(dir: &Path, codec: &str) -> PathBuf {
    let root = with_video_info(
        "v3.0",
        dir,
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
    );
    let data = Lerobot::open(&root).unwrap();
    let (mut episode, mut file, mut from, mut to) = (vec![], vec![], vec![], vec![]);
    for (f, group) in [[0, 1, 2, 3], [4, 5, 6, 7]].iter().enumerate() {
        let mut indices = Vec::new();
        for &e in group {
            let start = indices.len() as f64 / FPS;
            indices.extend(data.frame_indices(e));
            episode.push(data.episode_indices()[e]);
            file.push(f as i64);
            from.push(start);
            to.push(indices.len() as f64 / FPS);
        }
        encode(
            &indices,
            codec,
            &root.join(format!("videos/{KEY}/chunk-000/file-{f:03}.mp4")),
        );
    }
    write_episodes_meta(&root, &episode, &file, &from, &to);
    root
}

fn write_episodes_meta(root: &Path, episode: &[i64], file: &[i64], from: &[f64], to: &[f64]) {
    let columns: Vec<(String, ArrayRef)> = vec![
        (
            "episode_index".into(),
            Arc::new(Int64Array::from(episode.to_vec())),
        ),
        (
            format!("videos/{KEY}/chunk_index"),
            Arc::new(Int64Array::from(vec![0; episode.len()])),
        ),
        (
            format!("videos/{KEY}/file_index"),
            Arc::new(Int64Array::from(file.to_vec())),
        ),
        (
            format!("videos/{KEY}/from_timestamp"),
            Arc::new(Float64Array::from(from.to_vec())),
        ),
        (
            format!("videos/{KEY}/to_timestamp"),
            Arc::new(Float64Array::from(to.to_vec())),
        ),
    ];
    let schema = Arc::new(Schema::new(
        columns
            .iter()
            .map(|(n, a)| Field::new(n, a.data_type().clone(), false))
            .collect::<Vec<_>>(),
    ));
    let batch = RecordBatch::try_new(
        schema.clone(),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .unwrap();
    let dir = root.join("meta/episodes/chunk-000");
    std::fs::create_dir_all(&dir).unwrap();
    let out = std::fs::File::create(dir.join("file-000.parquet")).unwrap();
    let mut writer = parquet::arrow::ArrowWriter::try_new(out, schema, None).unwrap();
    writer.write(&batch).unwrap();
    writer.close().unwrap();
}

/// Reads the first, a middle and the last frame of every episode (out of
/// order) and checks each is the frame of its index, within `max_error` per
/// pixel of the frame encoded.
fn check_frames(root: &Path, max_error: u8) {
    let data = Lerobot::open(root).unwrap();
    for e in 0..data.episodes().len() {
        let n = data.episodes()[e].frames;
        let wanted = [n - 1, 0, n / 2, n / 2 + 1];
        let frames = data.read_images(KEY, e, &wanted).unwrap();
        assert_eq!(frames.dim(), (4, SIDE, SIDE, 3));
        let index = data.frame_indices(e);
        for (i, &f) in wanted.iter().enumerate() {
            assert_eq!(spelled(&frames, i), index[f], "episode {e}, frame {f}");
            let want = frame(index[f]);
            let got = frames.index_axis(ndarray::Axis(0), i);
            let worst = got
                .iter()
                .zip(&want)
                .map(|(&a, &b)| a.abs_diff(b))
                .max()
                .unwrap();
            assert!(worst <= max_error, "episode {e}, frame {f}: error {worst}");
        }
    }
}

#[test]
fn v21_clips_give_the_frames_asked_for() {
    for (codec, max_error) in [("libx264", 40), ("libx265", 40), ("libsvtav1", 90)] {
        let dir = tempfile::tempdir().unwrap();
        let root = v21_dataset(dir.path(), codec);
        check_frames(&root, max_error);
    }
}

#[test]
fn v30_concatenated_clips_give_the_frames_asked_for() {
    for (codec, max_error) in [("libsvtav1", 90), ("libx264", 40)] {
        let dir = tempfile::tempdir().unwrap();
        let root = v30_dataset(dir.path(), codec);
        check_frames(&root, max_error);
    }
}

fn read_error(root: &Path, episode: usize, frames: &[usize]) -> String {
    Lerobot::open(root)
        .unwrap()
        .read_images(KEY, episode, frames)
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_videos_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let root = v21_dataset(dir.path(), "libx264");
    let clip = |e: usize| root.join(format!("videos/chunk-000/{KEY}/episode_{e:06}.mp4"));

    // A missing file.
    std::fs::remove_file(clip(1)).unwrap();
    let err = read_error(&root, 1, &[0]);
    assert!(
        err.contains("episode_000001.mp4") && err.contains("does not exist"),
        "{err}"
    );

    // A file that is not a video, and one cut short.
    std::fs::write(clip(1), b"not an mp4 at all").unwrap();
    let err = read_error(&root, 1, &[0]);
    assert!(err.contains("not a readable video"), "{err}");
    let whole = std::fs::read(clip(0)).unwrap();
    std::fs::write(clip(2), &whole[..whole.len() / 3]).unwrap();
    let n = Lerobot::open(&root).unwrap().episodes()[2].frames;
    let err = read_error(&root, 2, &[n - 1]);
    assert!(err.contains("episode_000002.mp4"), "{err}");

    // Frames past the end of the clip: episode 3's timestamps on episode 0's shorter clip.
    let data = Lerobot::open(&root).unwrap();
    let (n0, n3) = (data.episodes()[0].frames, data.episodes()[3].frames);
    assert!(n3 > n0, "the fixture's episode 3 is longer than episode 0");
    std::fs::copy(clip(0), clip(3)).unwrap();
    let err = read_error(&root, 3, &[n3 - 1]);
    assert!(
        err.contains("no frame within 0.0001 s") && err.contains("the nearest is at"),
        "{err}"
    );

    // Timestamps that do not step by 1 / fps.
    let info_path = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
    info["fps"] = 20.into();
    std::fs::write(&info_path, info.to_string()).unwrap();
    let err = read_error(&root, 0, &[0]);
    assert!(err.contains("not by 1 / fps = 0.05"), "{err}");

    // No video_path, or one with a placeholder LeRobot does not define.
    for (template, expected) in [
        (serde_json::Value::Null, "has no 'video_path'"),
        ("videos/{camera}/{episode_index}.mp4".into(), "{camera}"),
    ] {
        info["fps"] = 10.into();
        info["video_path"] = template;
        std::fs::write(&info_path, info.to_string()).unwrap();
        let err = read_error(&root, 0, &[0]);
        assert!(err.contains(expected) && err.contains("info.json"), "{err}");
    }
}

#[test]
fn v30_metadata_faults_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let root = v30_dataset(dir.path(), "libx264");
    let data = Lerobot::open(&root).unwrap();
    let n: Vec<usize> = (0..8).map(|e| data.episodes()[e].frames).collect();
    let ends = |group: std::ops::Range<usize>| {
        let mut t = 0.0;
        group
            .map(|e| {
                t += n[e] as f64 / FPS;
                t
            })
            .collect::<Vec<f64>>()
    };
    let to: Vec<f64> = [ends(0..4), ends(4..8)].concat();
    let from: Vec<f64> = (0..8)
        .map(|e| to[e] - n[e] as f64 / FPS)
        .collect::<Vec<_>>();
    let episodes: Vec<i64> = (0..8).map(|e| data.episode_indices()[e]).collect();
    let files = [0, 0, 0, 0, 1, 1, 1, 1];

    // An episode whose end comes before its last frame.
    let mut short = to.clone();
    short[5] -= 0.5;
    write_episodes_meta(&root, &episodes, &files, &from, &short);
    let err = read_error(&root, 5, &[n[5] - 1]);
    assert!(
        err.contains("after the episode's end") && err.contains("file-001.mp4"),
        "{err}"
    );

    // A start that is not on a frame: the nearest frame is named.
    let mut shifted = from.clone();
    shifted[2] += 0.04;
    let mut later = to.clone();
    later[2] += 0.04;
    write_episodes_meta(&root, &episodes, &files, &shifted, &later);
    let err = read_error(&root, 2, &[0]);
    assert!(err.contains("the nearest is at"), "{err}");

    // An episode the metadata does not list.
    write_episodes_meta(&root, &episodes[..7], &files[..7], &from[..7], &to[..7]);
    let err = read_error(&root, 7, &[0]);
    assert!(err.contains("has no row for episode 7"), "{err}");
}

/// One v2.1 dataset per codec, made once for all damage cases.
fn pristine(codec: &'static str) -> &'static Path {
    static MADE: std::sync::Mutex<Vec<(&str, &'static Path)>> = std::sync::Mutex::new(Vec::new());
    let mut made = MADE.lock().unwrap();
    if let Some((_, root)) = made.iter().find(|(c, _)| *c == codec) {
        return root;
    }
    let dir = Box::leak(Box::new(tempfile::tempdir().unwrap()));
    let root: &'static Path = Box::leak(v21_dataset(dir.path(), codec).into_boxed_path());
    made.push((codec, root));
    root
}

proptest! {
    #![proptest_config(common::config())]

    #[test]
    fn damaged_video_files_never_panic(
        codec in prop::sample::select(vec!["libx264", "libsvtav1"]),
        damage in common::damage(),
    ) {
        let root = pristine(codec);
        let dir = tempfile::tempdir().unwrap();
        let clip = dir.path().join("clip.mp4");
        std::fs::copy(root.join(format!("videos/chunk-000/{KEY}/episode_000000.mp4")), &clip).unwrap();
        damage.apply(&clip);
        let data = Lerobot::open(root).unwrap();
        let n = data.episodes()[0].frames;
        let outcome = std::panic::catch_unwind(|| gsr_data::video::frames_at(
            &clip,
            &[0.0, (n / 2) as f64 / FPS, (n - 1) as f64 / FPS],
            gsr_data::video::LEROBOT_TOLERANCE_S,
        ));
        prop_assert!(outcome.is_ok(), "{codec}: decoding a damaged clip panicked");
    }
}
