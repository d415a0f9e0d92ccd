//! Camera frames on the page, so a person can check alpha and the weights
//! by eye: both ends of the most suspicious augmented edges (an edge that
//! joins clearly different scenes says alpha is too large, as the paper
//! tunes it), and keyframes along episodes' weight strips, at the frames
//! where the weight rises or falls most.

use plotters::prelude::*;

use crate::canvas::{Figure, ReportError, err, render, text};
use crate::colors::weight_color;

/// One camera frame: `height x width` pixels, row-major RGB bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameImage {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width * 3` bytes.
    pub rgb: Vec<u8>,
}

/// Where the page gets camera frames: one camera of the dataset the run
/// was computed from, addressed by the run's episode index and the frame
/// within the episode.
pub trait FrameImages {
    /// The camera's key (shown on the page).
    fn camera(&self) -> &str;
    /// Frames `frames` of episode `episode`, in that order; an error names
    /// what could not be read.
    fn read(&self, episode: usize, frames: &[usize]) -> Result<Vec<FrameImage>, String>;
}

/// Thumbnail side in pixels (frames are scaled to fit, nearest neighbour).
const THUMB: i32 = 96;

/// The `count` frames of an episode worth looking at along its weight
/// strip `weights`: the first and the last, and between them those where
/// the weight changes most from the frame before (ties: the earlier frame),
/// at least `len / (2 count)` frames apart. Sorted by time.
pub fn keyframes(weights: &[f64], count: usize) -> Vec<usize> {
    let n = weights.len();
    if n == 0 || count == 0 {
        return Vec::new();
    }
    let mut chosen = vec![0];
    if n > 1 && count > 1 {
        chosen.push(n - 1);
    }
    let gap = (n / (2 * count)).max(1);
    let mut changes: Vec<(f64, usize)> = (1..n)
        .map(|t| ((weights[t] - weights[t - 1]).abs(), t))
        .filter(|(d, _)| *d > 0.0)
        .collect();
    changes.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    for (_, t) in changes {
        if chosen.len() >= count.min(n) {
            break;
        }
        if chosen.iter().all(|&c| c.abs_diff(t) >= gap) {
            chosen.push(t);
        }
    }
    chosen.sort_unstable();
    chosen
}

/// Draws `image` scaled to fit a `THUMB` square with its top-left corner at
/// `(x, y)`, and a thin frame around it.
fn thumbnail(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    image: &FrameImage,
    (x, y): (i32, i32),
) -> Result<(), String> {
    let (w, h) = (image.width.max(1), image.height.max(1));
    if image.rgb.len() != w * h * 3 {
        return Err(format!(
            "a {}x{} frame with {} bytes",
            image.width,
            image.height,
            image.rgb.len()
        ));
    }
    let scale = THUMB as f64 / w.max(h) as f64;
    let (tw, th) = ((w as f64 * scale) as i32, (h as f64 * scale) as i32);
    for py in 0..th {
        let sy = ((py as f64 / scale) as usize).min(h - 1);
        for px in 0..tw {
            let sx = ((px as f64 / scale) as usize).min(w - 1);
            let i = (sy * w + sx) * 3;
            let c = RGBColor(image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]);
            root.draw_pixel((x + px, y + py), &c).map_err(err)?;
        }
    }
    root.draw(&Rectangle::new(
        [(x - 1, y - 1), (x + tw, y + th)],
        BLACK.mix(0.4),
    ))
    .map_err(err)
}

/// One suspicious augmented edge as the figure shows it.
#[derive(Debug, Clone)]
pub struct EdgePictures {
    /// Its two ends.
    pub ends: [FrameImage; 2],
    /// The ends' names (episode and frame).
    pub labels: [String; 2],
    /// Its numbers, one line.
    pub note: String,
}

/// Both ends of each edge side by side, one edge per row.
pub fn edge_pictures(
    name: &str,
    camera: &str,
    edges: &[EdgePictures],
) -> Result<Figure, ReportError> {
    if edges.is_empty() {
        return Err(ReportError::Input("no edges to show".into()));
    }
    let row_h = THUMB + 26;
    let (left, top) = (10, 34);
    let width = 2 * THUMB as u32 + 560;
    let height = (top + edges.len() as i32 * row_h + 6) as u32;
    let caption = format!(
        "Both ends of the most suspicious augmented edges, as camera {camera} saw them: an edge between clearly different scenes says alpha is too large"
    );
    render(name, &caption, (width, height), |root| {
        root.draw(&Text::new(
            format!("Most suspicious augmented edges ({camera})"),
            (left, 8),
            text(18),
        ))
        .map_err(err)?;
        for (k, edge) in edges.iter().enumerate() {
            let y = top + k as i32 * row_h;
            for (side, (image, label)) in edge.ends.iter().zip(&edge.labels).enumerate() {
                let x = left + side as i32 * (THUMB + 12);
                thumbnail(root, image, (x, y))?;
                root.draw(&Text::new(label.clone(), (x, y + THUMB + 4), text(11)))
                    .map_err(err)?;
            }
            root.draw(&Text::new(
                format!("{}.", k + 1),
                (left + 2 * (THUMB + 12) + 4, y + THUMB / 2 - 14),
                text(14),
            ))
            .map_err(err)?;
            root.draw(&Text::new(
                edge.note.clone(),
                (left + 2 * (THUMB + 12) + 30, y + THUMB / 2 - 14),
                text(13),
            ))
            .map_err(err)?;
        }
        Ok(())
    })
}

/// One episode of the keyframe figure.
#[derive(Debug, Clone)]
pub struct EpisodeKeyframes {
    /// Its name and what it is (group, mean weight).
    pub label: String,
    /// Its frame weights.
    pub weights: Vec<f64>,
    /// The frames shown ([`keyframes`]) and their pictures.
    pub frames: Vec<(usize, FrameImage)>,
}

/// Each episode's weight strip with its keyframes under it, marked on the
/// strip; every thumbnail says its frame and weight.
pub fn keyframe_pictures(
    name: &str,
    camera: &str,
    episodes: &[EpisodeKeyframes],
    max: f64,
) -> Result<Figure, ReportError> {
    if episodes.is_empty() {
        return Err(ReportError::Input("no episodes to show".into()));
    }
    let per_row = episodes
        .iter()
        .map(|e| e.frames.len())
        .max()
        .unwrap_or(1)
        .max(1) as i32;
    let (left, top, strip_h) = (10, 34, 14);
    let row_h = 18 + strip_h + 8 + THUMB + 20;
    let width = (left * 2 + per_row * (THUMB + 10)).max(700) as u32;
    let height = (top + episodes.len() as i32 * row_h) as u32;
    let caption = format!(
        "Keyframes along episodes' weight strips (camera {camera}): the first and last frame and those where the weight rises or falls most, marked on the strip"
    );
    render(name, &caption, (width, height), |root| {
        root.draw(&Text::new(
            format!("Keyframes where the weight changes ({camera})"),
            (left, 8),
            text(18),
        ))
        .map_err(err)?;
        let strip_w = width as i32 - 2 * left;
        for (k, ep) in episodes.iter().enumerate() {
            let y = top + k as i32 * row_h;
            root.draw(&Text::new(ep.label.clone(), (left, y), text(13)))
                .map_err(err)?;
            let n = ep.weights.len().max(1);
            let px = |t: usize| left + (t as f64 / n as f64 * strip_w as f64).round() as i32;
            let sy = y + 18;
            for (t, &w) in ep.weights.iter().enumerate() {
                let (x0, x1) = (px(t), px(t + 1).max(px(t) + 1));
                root.draw(&Rectangle::new(
                    [(x0, sy), (x1, sy + strip_h)],
                    weight_color(w, max).filled(),
                ))
                .map_err(err)?;
            }
            for (i, (t, image)) in ep.frames.iter().enumerate() {
                let mark = px(*t).min(left + strip_w - 1);
                root.draw(&Rectangle::new(
                    [(mark, sy - 3), (mark + 1, sy + strip_h + 3)],
                    BLACK.filled(),
                ))
                .map_err(err)?;
                let x = left + i as i32 * (THUMB + 10);
                let ty = sy + strip_h + 8;
                thumbnail(root, image, (x, ty))?;
                let w = ep.weights.get(*t).copied().unwrap_or(f64::NAN);
                root.draw(&Text::new(
                    format!("t {t}  w {w:.2}"),
                    (x, ty + THUMB + 3),
                    text(11),
                ))
                .map_err(err)?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframes_are_the_ends_and_the_largest_changes() {
        // Weight falls at frame 30 and rises at frame 70 (more).
        let mut w = vec![1.0; 100];
        w[30..70].iter_mut().for_each(|x| *x = 0.2);
        w[70..].iter_mut().for_each(|x| *x = 3.0);
        assert_eq!(keyframes(&w, 4), vec![0, 30, 70, 99]);
        assert_eq!(keyframes(&w, 3), vec![0, 70, 99], "the larger change first");
        assert_eq!(keyframes(&w, 2), vec![0, 99]);
        assert_eq!(keyframes(&w, 1), vec![0]);
        // No change: only the ends. Changes closer than the spacing count once.
        assert_eq!(keyframes(&[1.0; 10], 4), vec![0, 9]);
        let mut close = vec![1.0; 100];
        close[50] = 2.0;
        close[52] = 2.5;
        assert_eq!(keyframes(&close, 4), vec![0, 52, 99]);
        assert_eq!(keyframes(&[], 4), Vec::<usize>::new());
        assert_eq!(keyframes(&[0.5], 4), vec![0]);
    }

    fn solid(w: usize, h: usize, rgb: [u8; 3]) -> FrameImage {
        FrameImage {
            width: w,
            height: h,
            rgb: rgb.repeat(w * h),
        }
    }

    #[test]
    fn figures_show_the_pictures_and_refuse_bad_frames() {
        let edges = vec![EdgePictures {
            ends: [solid(8, 8, [255, 0, 0]), solid(12, 6, [0, 0, 255])],
            labels: ["demo_0 frame 3".into(), "demo_1 frame 9".into()],
            note: "dist / max |Tol_raw| 4.0".into(),
        }];
        let fig = edge_pictures("edge_frames.png", "agentview_image", &edges).unwrap();
        assert!(fig.png.starts_with(b"\x89PNG"));
        let broken = vec![EdgePictures {
            ends: [
                FrameImage {
                    width: 4,
                    height: 4,
                    rgb: vec![0; 5],
                },
                solid(4, 4, [0, 0, 0]),
            ],
            ..edges[0].clone()
        }];
        let e = edge_pictures("x.png", "cam", &broken)
            .unwrap_err()
            .to_string();
        assert!(e.contains("4x4 frame with 5 bytes"), "{e}");
        let eps = vec![EpisodeKeyframes {
            label: "demo_0".into(),
            weights: vec![1.0, 0.5, 2.0],
            frames: vec![(0, solid(8, 8, [0, 255, 0])), (2, solid(8, 8, [0, 0, 0]))],
        }];
        let fig = keyframe_pictures("keyframes.png", "cam", &eps, 2.0).unwrap();
        assert!(fig.png.starts_with(b"\x89PNG"));
        assert!(edge_pictures("x.png", "cam", &[]).is_err());
    }
}
