//! Where LeRobot keeps an episode's frames of a video feature: the mp4 file
//! and the time its first frame has in that file.
//!
//! * v2.1: one file per episode and camera, named by `info.json`'s
//!   `video_path` template from `{episode_chunk}` (`episode_index /
//!   chunks_size`), `{video_key}` and `{episode_index}`; the episode starts
//!   at time 0.
//! * v3.0: episodes concatenated into files named by `{video_key}`,
//!   `{chunk_index}` and `{file_index}`; the episodes metadata
//!   (`meta/episodes/**/*.parquet`) gives each episode's
//!   `videos/<key>/chunk_index`, `file_index`, `from_timestamp` and
//!   `to_timestamp`.
//!
//! A frame's time in its file is the episode's start plus the frame's
//! `timestamp` column, as LeRobot's dataset reader queries it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{has_column, malformed, named, numeric_rows, parquet_files, read_columns};
use crate::error::DataError;

/// LeRobot v3.0's `video_path` template, which `gsr gen` writes.
pub(super) const V30_VIDEO_PATH: &str =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// The file of video feature `key`'s chunk `chunk`, file `file`, under
/// [`V30_VIDEO_PATH`] (relative to the dataset root).
pub(super) fn v30_video_file(key: &str, chunk: i64, file: i64) -> String {
    fill_template(
        V30_VIDEO_PATH,
        &[
            ("video_key", Slot::Text(key)),
            ("chunk_index", Slot::Number(chunk)),
            ("file_index", Slot::Number(file)),
        ],
    )
    .expect("the template's fields are all given")
}

/// LeRobot's default `chunks_size` (episodes per chunk directory).
const DEFAULT_CHUNKS_SIZE: i64 = 1000;

/// What `info.json` says about video files.
pub(super) struct VideoLayout {
    /// The `video_path` template, if the dataset has one.
    template: Option<String>,
    chunks_size: i64,
    /// `fps`: consecutive frames' timestamps differ by `1 / fps`.
    pub(super) fps: Option<f64>,
    /// Whether episodes are concatenated (v3.0) rather than one per file.
    concatenated: bool,
}

/// One episode's frames of one video feature.
pub(super) struct VideoSpan {
    /// The video file.
    pub(super) file: PathBuf,
    /// Time of the episode's first frame in the file, in seconds.
    pub(super) from: f64,
    /// Time at which the episode ends in the file, where the metadata says.
    pub(super) to: Option<f64>,
}

impl VideoLayout {
    /// Reads the layout from `info.json` (already parsed).
    pub(super) fn from_info(info: &serde_json::Value, version: &str) -> Self {
        Self {
            template: info["video_path"].as_str().map(str::to_string),
            chunks_size: info["chunks_size"]
                .as_i64()
                .filter(|&c| c > 0)
                .unwrap_or(DEFAULT_CHUNKS_SIZE),
            fps: info["fps"].as_f64().filter(|f| *f > 0.0),
            concatenated: version == "v3.0",
        }
    }

    /// Each episode's span of video feature `key`, for the episodes with
    /// LeRobot indices `episode_index` (in that order).
    pub(super) fn spans(
        &self,
        root: &Path,
        key: &str,
        episode_index: &[i64],
    ) -> Result<Vec<VideoSpan>, DataError> {
        let info_path = root.join("meta").join("info.json");
        let template = self.template.as_deref().ok_or_else(|| {
            malformed(
                &info_path,
                format!("declares the video feature '{key}' but has no 'video_path'"),
            )
        })?;
        let path_of = |values: &[(&str, Slot)]| {
            fill_template(template, values)
                .map(|rel| root.join(rel))
                .map_err(|problem| malformed(&info_path, format!("'video_path': {problem}")))
        };
        if !self.concatenated {
            return episode_index
                .iter()
                .map(|&e| {
                    Ok(VideoSpan {
                        file: path_of(&[
                            ("episode_chunk", Slot::Number(e / self.chunks_size)),
                            ("video_key", Slot::Text(key)),
                            ("episode_index", Slot::Number(e)),
                        ])?,
                        from: 0.0,
                        to: None,
                    })
                })
                .collect();
        }
        let rows = episode_rows(root, key)?;
        episode_index
            .iter()
            .map(|e| {
                let row = rows.get(e).ok_or_else(|| {
                    malformed(
                        &root.join("meta").join("episodes"),
                        format!("has no row for episode {e} (video feature '{key}')"),
                    )
                })?;
                Ok(VideoSpan {
                    file: path_of(&[
                        ("video_key", Slot::Text(key)),
                        ("chunk_index", Slot::Number(row.chunk)),
                        ("file_index", Slot::Number(row.file)),
                    ])?,
                    from: row.from,
                    to: row.to,
                })
            })
            .collect()
    }
}

/// One v3.0 episodes-metadata row, for one video feature.
struct EpisodeRow {
    chunk: i64,
    file: i64,
    from: f64,
    to: Option<f64>,
}

/// The v3.0 episodes metadata of video feature `key`, by `episode_index`.
fn episode_rows(root: &Path, key: &str) -> Result<BTreeMap<i64, EpisodeRow>, DataError> {
    let dir = root.join("meta").join("episodes");
    let files = parquet_files(dir.clone())?;
    if files.is_empty() {
        return Err(malformed(
            &dir,
            "has no parquet files (v3.0 video features need the episodes metadata)".into(),
        ));
    }
    let chunk = format!("videos/{key}/chunk_index");
    let file_index = format!("videos/{key}/file_index");
    let from = format!("videos/{key}/from_timestamp");
    let to = format!("videos/{key}/to_timestamp");
    let mut rows = BTreeMap::new();
    for file in &files {
        let has_to = has_column(file, &to)?;
        let mut names = vec!["episode_index", &chunk, &file_index, &from];
        if has_to {
            names.push(&to);
        }
        for batch in read_columns(file, &names)? {
            let column = |name: &str| -> Result<Vec<f64>, DataError> {
                let mut values = Vec::new();
                numeric_rows(file, name, named(&batch, name), &mut values)?;
                Ok(values)
            };
            let episodes = column("episode_index")?;
            let chunks = column(&chunk)?;
            let files_ = column(&file_index)?;
            let froms = column(&from)?;
            let tos = if has_to { Some(column(&to)?) } else { None };
            for (name, values) in [
                ("episode_index", &episodes),
                (chunk.as_str(), &chunks),
                (file_index.as_str(), &files_),
            ] {
                crate::dataset::whole_numbers(file, name, values)?;
            }
            for i in 0..episodes.len() {
                if !froms[i].is_finite() || tos.as_ref().is_some_and(|t| !t[i].is_finite()) {
                    return Err(malformed(
                        file,
                        format!(
                            "episode {}: '{from}' or '{to}' is not a number",
                            episodes[i]
                        ),
                    ));
                }
                rows.insert(
                    episodes[i] as i64,
                    EpisodeRow {
                        chunk: chunks[i] as i64,
                        file: files_[i] as i64,
                        from: froms[i],
                        to: tos.as_ref().map(|t| t[i]),
                    },
                );
            }
        }
    }
    Ok(rows)
}

/// A value for a template placeholder.
#[derive(Clone, Copy)]
enum Slot<'a> {
    Number(i64),
    Text(&'a str),
}

/// Fills a Python format-string path template (`{name}` and `{name:03d}`
/// placeholders, as LeRobot writes `video_path`) from `values`.
fn fill_template(template: &str, values: &[(&str, Slot)]) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .map(|c| open + c)
            .ok_or_else(|| format!("'{template}' has an unclosed '{{'"))?;
        let field = &rest[open + 1..close];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let value = values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .ok_or_else(|| format!("'{template}' has the unknown placeholder '{{{field}}}'"))?;
        match (value, spec) {
            (Slot::Text(t), "") => out.push_str(t),
            (Slot::Number(n), "") => out.push_str(&n.to_string()),
            (Slot::Number(n), spec) => {
                let width = spec
                    .strip_prefix('0')
                    .and_then(|s| s.strip_suffix('d'))
                    .and_then(|w| w.parse::<usize>().ok())
                    .ok_or_else(|| format!("'{template}': format '{spec}' is not 0Nd"))?;
                out.push_str(&format!("{n:0width$}"));
            }
            (Slot::Text(_), spec) => {
                return Err(format!(
                    "'{template}': '{name}' is text and takes no format '{spec}'"
                ));
            }
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_fill_as_python_formats_them() {
        let v21 = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4";
        let filled = fill_template(
            v21,
            &[
                ("episode_chunk", Slot::Number(1)),
                ("video_key", Slot::Text("observation.images.top")),
                ("episode_index", Slot::Number(1042)),
            ],
        );
        assert_eq!(
            filled.unwrap(),
            "videos/chunk-001/observation.images.top/episode_001042.mp4"
        );
        let bad = fill_template("v/{camera}.mp4", &[("video_key", Slot::Text("a"))]);
        assert!(bad.unwrap_err().contains("unknown placeholder '{camera}'"));
        assert!(fill_template("v/{video_key", &[]).is_err());
        let spec = fill_template("{episode_index:x}", &[("episode_index", Slot::Number(3))]);
        assert!(spec.unwrap_err().contains("not 0Nd"));
    }
}
