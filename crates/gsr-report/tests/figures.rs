//! Every figure is produced, decodes as a PNG, and shows something; the page
//! embeds them all and needs no network.

use std::collections::HashSet;

use gsr_core::{Episodes, Features, GsrParams, NoProgress, compute_weights};
use gsr_report::figures::{Bar, LossCurve, loss_curves, method_results, weight_cdf};
use gsr_report::{Figure, FrameImage, FrameImages, GsrPageInput, gsr_page};

/// Decodes a PNG and returns (width, height, distinct colours, RGB pixels).
fn decode(f: &Figure) -> (u32, u32, usize, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(f.png.clone()));
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", f.name);
    let px: Vec<[u8; 3]> = buf[..info.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let distinct = px.iter().collect::<HashSet<_>>().len();
    (info.width, info.height, distinct, px)
}

fn assert_non_trivial(f: &Figure) {
    let (w, h, distinct, px) = decode(f);
    assert!(w >= 400 && h >= 200, "{}: {w}x{h}", f.name);
    assert!(distinct >= 8, "{}: only {distinct} colours", f.name);
    let ink = px.iter().filter(|p| **p != [255, 255, 255]).count();
    assert!(
        ink * 50 > px.len(),
        "{}: {ink} of {} pixels drawn",
        f.name,
        px.len()
    );
}

/// Two groups of 1-D-ish episodes: quick and slow walks to the same goal.
fn dataset() -> (ndarray::Array2<f64>, Episodes, Vec<String>, Vec<String>) {
    let mut rows = Vec::new();
    let mut ends = Vec::new();
    let mut groups = Vec::new();
    for e in 0..8 {
        let slow = e % 2 == 1;
        let len = if slow { 60 } else { 25 };
        for t in 0..len {
            let s = t as f64 / (len - 1) as f64;
            // The slow operator wanders off the line half way and comes back.
            let wobble = if slow {
                0.3 * (s * std::f64::consts::PI).sin()
            } else {
                0.0
            };
            rows.push([s, wobble + 0.01 * e as f64]);
        }
        ends.push(rows.len() as i64);
        groups.push(if slow { "worse" } else { "better" }.to_string());
    }
    let n = rows.len();
    let x = ndarray::Array2::from_shape_fn((n, 2), |(i, j)| rows[i][j]);
    let names = (0..8).map(|e| format!("demo_{e}")).collect();
    (x, Episodes::new(&ends, n, None).unwrap(), names, groups)
}

#[test]
fn the_gsr_page_has_every_figure_and_works_offline() {
    let (x, episodes, names, groups) = dataset();
    let params = GsrParams {
        stride: 1,
        edges: gsr_core::EdgeSearch::Listed,
        ..GsrParams::default()
    };
    let out = compute_weights(Features::F64(x.view()), &episodes, &params, &NoProgress).unwrap();
    let page = gsr_page(&GsrPageInput {
        title: "test <data>".into(),
        description: "eight walks".into(),
        params: &params,
        output: &out,
        features: Features::F64(x.view()),
        episodes: &episodes,
        episode_names: &names,
        groups: Some(&groups),
        frames: None,
    })
    .unwrap();
    let names: Vec<&str> = page.figures.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "weight_strips.png",
            "weight_cdf.png",
            "group_means.png",
            "edge_lengths.png",
            "degrees.png",
            "distance_to_goal.png"
        ]
    );
    for f in &page.figures {
        assert_non_trivial(f);
        assert!(page.html.contains(&format!("<code>{}</code>", f.name)));
    }
    assert_eq!(
        page.html.matches("src=\"data:image/png;base64,").count(),
        page.figures.len()
    );
    assert!(!page.html.contains("http"), "no external resources");
    assert!(page.html.contains("GSR report: test &lt;data&gt;"));
    // The strips show both ends of the scale: the quick demos gain weight.
    let (_, _, _, px) = decode(&page.figures[0]);
    let reddish = px.iter().filter(|p| p[0] > 150 && p[2] < 120).count();
    let bluish = px.iter().filter(|p| p[2] > 150 && p[0] < 120).count();
    assert!(
        reddish > 100 && bluish > 100,
        "red {reddish}, blue {bluish}"
    );
    let better = page.groups.iter().find(|g| g.name == "better").unwrap();
    let worse = page.groups.iter().find(|g| g.name == "worse").unwrap();
    assert!(better.mean > worse.mean, "{better:?} vs {worse:?}");
}

/// Frames of one solid colour that spells their episode and frame.
struct Coded {
    fail: bool,
}

fn code(episode: usize, frame: usize) -> [u8; 3] {
    [40 + 20 * episode as u8, (3 * frame) as u8, 201]
}

impl FrameImages for Coded {
    fn camera(&self) -> &str {
        "agentview_image"
    }
    fn read(&self, episode: usize, frames: &[usize]) -> Result<Vec<FrameImage>, String> {
        if self.fail {
            return Err(format!("demo_{episode}: no such video"));
        }
        Ok(frames
            .iter()
            .map(|&f| FrameImage {
                width: 10,
                height: 8,
                rgb: code(episode, f).repeat(80),
            })
            .collect())
    }
}

#[test]
fn the_page_shows_the_frames_of_suspicious_edges_and_keyframes() {
    let (x, episodes, names, groups) = dataset();
    let params = GsrParams {
        stride: 1,
        alpha: gsr_core::Alpha::Value(2.0),
        edges: gsr_core::EdgeSearch::Listed,
        ..GsrParams::default()
    };
    let out = compute_weights(Features::F64(x.view()), &episodes, &params, &NoProgress).unwrap();
    let frames = Coded { fail: false };
    let input = GsrPageInput {
        title: "t".into(),
        description: "d".into(),
        params: &params,
        output: &out,
        features: Features::F64(x.view()),
        episodes: &episodes,
        episode_names: &names,
        groups: Some(&groups),
        frames: Some(&frames),
    };
    let page = gsr_page(&input).unwrap();
    let find = |name: &str| page.figures.iter().find(|f| f.name == name).unwrap();
    let colours = |f: &Figure| decode(f).3.into_iter().collect::<HashSet<_>>();
    // Both ends of the most suspicious edge, as their frames.
    let graph = gsr_report::analysis::graph_stats(&out, input.features, &episodes, 20).unwrap();
    let first = &graph.suspicious[0];
    let edges = colours(find("edge_frames.png"));
    assert!(edges.contains(&code(first.from.0, first.from.1)));
    assert!(edges.contains(&code(first.to.0, first.to.1)));
    // Keyframes: the first and last frame of the best and worst episode of
    // each group, and where the weight changes most.
    let keys = colours(find("keyframes.png"));
    let mean = |e: usize| {
        let w = &out.frame_weights[episodes.frame_range(e)];
        w.iter().sum::<f64>() / w.len() as f64
    };
    let best_better = (0..8)
        .step_by(2)
        .max_by(|&a, &b| mean(a).total_cmp(&mean(b)))
        .unwrap();
    let last = episodes.frame_range(best_better).len() - 1;
    assert!(keys.contains(&code(best_better, 0)) && keys.contains(&code(best_better, last)));
    let w = &out.frame_weights[episodes.frame_range(best_better)];
    let at = gsr_report::pictures::keyframes(w, 6);
    assert!(at.iter().all(|&t| keys.contains(&code(best_better, t))));
    assert!(page.html.contains("<code>keyframes.png</code>"));
    assert!(page.html.contains("<code>edge_frames.png</code>"));
    // Frames that cannot be read: the page says so and shows the rest.
    let broken = Coded { fail: true };
    let page = gsr_page(&GsrPageInput {
        frames: Some(&broken),
        ..input
    })
    .unwrap();
    assert!(
        page.html.contains("are not shown: demo_"),
        "the reason is given"
    );
    assert!(page.figures.iter().all(|f| f.name != "keyframes.png"));
    assert!(page.figures.iter().any(|f| f.name == "weight_strips.png"));
}

#[test]
fn sweep_demo_and_loss_figures_render() {
    let cdf = weight_cdf(
        "cdf.png",
        &[
            ("beta 1".into(), (0..100).map(|i| i as f64 / 50.0).collect()),
            (
                "beta 4".into(),
                (0..100).map(|i| (i as f64 / 60.0).powi(2)).collect(),
            ),
        ],
    )
    .unwrap();
    assert_non_trivial(&cdf);
    let bars = |v: [f64; 3]| -> Vec<Bar> {
        ["BC", "IQL", "GSR"]
            .iter()
            .zip(v)
            .map(|(l, value)| Bar {
                label: l.to_string(),
                value,
                error: 0.05,
            })
            .collect()
    };
    let results = method_results(
        "results.png",
        None,
        &bars([0.5, 0.55, 0.8]),
        &bars([0.2, 0.25, 0.3]),
    )
    .unwrap();
    assert_non_trivial(&results);
    let curve = |method: &str, method_index, k: f32| LossCurve {
        method: method.into(),
        method_index,
        points: (0..20).map(|s| (s * 50, k / (1.0 + s as f32))).collect(),
    };
    let losses = loss_curves("loss.png", &[curve("BC", 0, 1.0), curve("GSR", 2, 2.0)]).unwrap();
    assert_non_trivial(&losses);
    assert!(weight_cdf("empty.png", &[]).is_err());
    assert!(loss_curves("empty.png", &[]).is_err());
}
