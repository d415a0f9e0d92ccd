//! The figures: each function draws one kind and returns it as a [`Figure`].

use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::{Figure, ReportError, err, render, text};
use crate::colors::weight_color;

/// Series colours, in order; after the first twelve they repeat darker.
fn series_color(i: usize) -> RGBColor {
    const COLORS: [RGBColor; 12] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(0, 0, 128),
        RGBColor(128, 0, 64),
    ];
    let c = COLORS[i % COLORS.len()];
    let dim = 1.0 / (1 + i / COLORS.len()) as f64;
    let f = |x: u8| (x as f64 * dim) as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

/// The legend entry of a line of `color`.
fn legend_mark(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
}

/// Draws the legend box of `chart`'s labelled series at `position`.
fn draw_legend<'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(text(13))
        .draw()
        .map_err(err)
}

/// A chart with two linear f64 axes.
type LinearChart<'a> =
    ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws `points` as a line of series colour `i` with a legend entry.
fn labelled_line(
    chart: &mut LinearChart<'_>,
    points: Vec<(f64, f64)>,
    i: usize,
    label: &str,
) -> Result<(), String> {
    let color = series_color(i);
    chart
        .draw_series(LineSeries::new(points, color.stroke_width(2)))
        .map_err(err)?
        .label(label)
        .legend(legend_mark(color));
    Ok(())
}

/// One episode's row of weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Strip {
    /// Shown at the left when rows are tall enough (the episode's name).
    pub label: String,
    /// Frame weights in time order.
    pub weights: Vec<f64>,
}

/// Episodes drawn together under one heading (an operator or filter key).
#[derive(Debug, Clone, PartialEq)]
pub struct StripGroup {
    /// Heading.
    pub name: String,
    /// Rows, top to bottom.
    pub strips: Vec<Strip>,
}

/// The largest weight the strip colours resolve: the 99th percentile of all
/// weights, at least 2 (so a uniform set does not look saturated).
pub fn strip_scale_max(groups: &[StripGroup]) -> f64 {
    let mut all: Vec<f64> = groups
        .iter()
        .flat_map(|g| g.strips.iter().flat_map(|s| s.weights.iter().copied()))
        .filter(|w| w.is_finite())
        .collect();
    all.sort_by(f64::total_cmp);
    let p99 = all.get(all.len() * 99 / 100).copied().unwrap_or(1.0);
    p99.max(2.0)
}

/// Every episode as a horizontal bar over time (frame index), each frame
/// coloured blue (weakened) - white (1) - red (strengthened), grouped under
/// headings, with a colour bar (the paper's Fig. 5 for a whole dataset).
pub fn weight_strips(name: &str, groups: &[StripGroup]) -> Result<Figure, ReportError> {
    let rows: usize = groups.iter().map(|g| g.strips.len()).sum();
    if rows == 0 {
        return Err(ReportError::Input("no episodes to draw".into()));
    }
    let longest = groups
        .iter()
        .flat_map(|g| g.strips.iter().map(|s| s.weights.len()))
        .max()
        .unwrap_or(1)
        .max(1);
    let row_h: i32 = (900 / rows as i32).clamp(2, 14);
    let header_h = 22;
    let (left, right, top, bar_h) = (150i32, 20i32, 40i32, 70i32);
    let width = 1200u32;
    let height = (top + rows as i32 * row_h + groups.len() as i32 * header_h + bar_h) as u32;
    let max = strip_scale_max(groups);
    let caption = format!(
        "Frame weights of every episode over time (blue < 1 < red, colour scale up to {max:.1})"
    );
    render(name, &caption, (width, height), |root| {
        root.draw(&Text::new(
            "Frame weights per episode (time →)",
            (left, 12),
            text(18),
        ))
        .map_err(err)?;
        let plot_w = (width as i32 - left - right) as f64;
        let px = |t: usize| left + (t as f64 / longest as f64 * plot_w).round() as i32;
        let mut y = top;
        for group in groups {
            root.draw(&Text::new(
                format!("{} ({} episodes)", group.name, group.strips.len()),
                (8, y + 4),
                text(14),
            ))
            .map_err(err)?;
            y += header_h;
            for strip in &group.strips {
                for (t, &w) in strip.weights.iter().enumerate() {
                    let (x0, x1) = (px(t), px(t + 1).max(px(t) + 1));
                    let c = weight_color(w, max);
                    root.draw(&Rectangle::new([(x0, y), (x1, y + row_h - 1)], c.filled()))
                        .map_err(err)?;
                }
                if row_h >= 10 {
                    root.draw(&Text::new(strip.label.clone(), (16, y), text(10)))
                        .map_err(err)?;
                }
                y += row_h;
            }
        }
        colour_bar(root, (left, y + 20), (width as i32 - left - right) / 2, max)
    })
}

/// The colour bar under the strips, with ticks at 0, 0.5, 1, 2, max.
fn colour_bar(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    (x, y): (i32, i32),
    w: i32,
    max: f64,
) -> Result<(), String> {
    // Left half: 0..1 linear; right half: 1..max logarithmic (as the colours).
    let half = w / 2;
    let value = |i: i32| {
        if i <= half {
            i as f64 / half as f64
        } else {
            max.powf((i - half) as f64 / half as f64)
        }
    };
    for i in 0..w {
        root.draw(&Rectangle::new(
            [(x + i, y), (x + i + 1, y + 14)],
            weight_color(value(i), max).filled(),
        ))
        .map_err(err)?;
    }
    root.draw(&Rectangle::new([(x, y), (x + w, y + 14)], BLACK))
        .map_err(err)?;
    let position = |v: f64| {
        if v <= 1.0 {
            (v * half as f64) as i32
        } else {
            half + (v.ln() / max.ln() * half as f64) as i32
        }
    };
    for v in [0.0, 0.5, 1.0, 2.0, max] {
        let px = x + position(v);
        root.draw(&PathElement::new(vec![(px, y + 14), (px, y + 19)], BLACK))
            .map_err(err)?;
        root.draw(&Text::new(format!("{v:.1}"), (px - 8, y + 22), text(12)))
            .map_err(err)?;
    }
    root.draw(&Text::new("frame weight", (x + w + 12, y), text(13)))
        .map_err(err)
}

/// Cumulative distribution of frame weights, one line per setting (the
/// paper's Fig. 6 when the settings differ in beta).
pub fn weight_cdf(name: &str, series: &[(String, Vec<f64>)]) -> Result<Figure, ReportError> {
    let mut sorted: Vec<(String, Vec<f64>)> = series
        .iter()
        .map(|(l, v)| {
            let mut v: Vec<f64> = v.iter().copied().filter(|w| w.is_finite()).collect();
            v.sort_by(f64::total_cmp);
            (l.clone(), v)
        })
        .filter(|(_, v)| !v.is_empty())
        .collect();
    if sorted.is_empty() {
        return Err(ReportError::Input("no weights to draw".into()));
    }
    // The x range covers the 99.5th percentile of every series (and 0..2).
    let x_max = sorted
        .iter()
        .map(|(_, v)| v[(v.len() * 995 / 1000).min(v.len() - 1)])
        .fold(2.0f64, f64::max);
    let caption = "Cumulative distribution of frame weights".to_string();
    render(name, &caption, (900, 560), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("Cumulative distribution of frame weights", text(20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..x_max, 0.0..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("frame weight")
            .y_desc("fraction of frames ≤ weight")
            .label_style(text(13))
            .axis_desc_style(text(14))
            .draw()
            .map_err(err)?;
        for (i, (label, v)) in sorted.iter_mut().enumerate() {
            let n = v.len();
            let steps = 400.min(n);
            let points: Vec<(f64, f64)> = (0..=steps)
                .map(|k| {
                    let idx = (k * (n - 1)) / steps.max(1);
                    (v[idx].min(x_max), (idx + 1) as f64 / n as f64)
                })
                .collect();
            labelled_line(&mut chart, points, i, label)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)
    })
}

/// One bar with an error bar.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Category name under the bar.
    pub label: String,
    /// Bar height.
    pub value: f64,
    /// Half-length of the error bar (e.g. a standard deviation); 0 for none.
    pub error: f64,
}

/// About the width of one character of a 13 px axis label.
const LABEL_CHAR_PX: u32 = 7;

/// Bars with error bars on one panel; `reference` draws a dashed level (1
/// for mean weights).
fn bar_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    y_desc: &str,
    bars: &[Bar],
    reference: Option<f64>,
) -> Result<(), String> {
    // Data that are all >= 0 (weights, success rates) keep a floor of 0;
    // negative values (a proficiency below the worse operator's) extend the axis.
    let non_negative = bars.iter().all(|b| b.value >= 0.0);
    let low = |b: &Bar| {
        let l = b.value - b.error;
        if non_negative { l.max(0.0) } else { l }
    };
    let top = bars
        .iter()
        .map(|b| b.value + b.error)
        .chain(reference)
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.15;
    let bottom = bars.iter().map(low).fold(0.0f64, f64::min) * 1.15;
    let n = bars.len();
    // Labels wider than their bar's slot are turned upright, below the axis.
    let longest = bars
        .iter()
        .map(|b| b.label.chars().count())
        .max()
        .unwrap_or(0) as u32;
    let slot = area.dim_in_pixel().0.saturating_sub(80) / n as u32;
    let upright = longest * LABEL_CHAR_PX > slot;
    let mut chart = ChartBuilder::on(area)
        .caption(title, text(18))
        .margin(12)
        .x_label_area_size(if upright {
            16 + longest * LABEL_CHAR_PX
        } else {
            40
        })
        .y_label_area_size(56)
        .build_cartesian_2d((0..n - 1).into_segmented(), bottom..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc(y_desc)
        .y_label_formatter(&|y| short(*y))
        .x_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) if *i < n && !upright => bars[*i].label.clone(),
            _ => String::new(),
        })
        .label_style(text(13))
        .axis_desc_style(text(14))
        .draw()
        .map_err(err)?;
    if upright {
        // The mesh centres its labels on the tick; upright ones hang from it.
        let style = text(13)
            .transform(FontTransform::Rotate90)
            .pos(Pos::new(HPos::Left, VPos::Center));
        let (base_x, base_y) = area.get_base_pixel();
        for (i, b) in bars.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(SegmentValue::CenterOf(i), bottom));
            area.draw_text(&b.label, &style, (x - base_x, y - base_y + 6))
                .map_err(err)?;
        }
    }
    chart
        .draw_series(bars.iter().enumerate().map(|(i, b)| {
            let color = series_color(i);
            let mut rect = Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), b.value),
                ],
                color.mix(0.8).filled(),
            );
            rect.set_margin(0, 0, 18, 18);
            rect
        }))
        .map_err(err)?;
    chart
        .draw_series(
            bars.iter()
                .enumerate()
                .filter(|(_, b)| b.error > 0.0)
                .map(|(i, b)| {
                    ErrorBar::new_vertical(
                        SegmentValue::CenterOf(i),
                        low(b),
                        b.value,
                        b.value + b.error,
                        BLACK.stroke_width(2),
                        12,
                    )
                }),
        )
        .map_err(err)?;
    if let Some(r) = reference {
        chart
            .draw_series(DashedLineSeries::new(
                [(SegmentValue::Exact(0), r), (SegmentValue::Exact(n), r)],
                6,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(err)?;
    }
    Ok(())
}

/// Mean frame weight per group (operator skill or filter key), with the
/// standard deviation: did GSR find the good data?
pub fn group_means(name: &str, bars: &[Bar]) -> Result<Figure, ReportError> {
    if bars.is_empty() {
        return Err(ReportError::Input("no groups to draw".into()));
    }
    let caption = "Mean frame weight per group (± standard deviation; dashed: 1)";
    render(name, caption, (720, 460), |root| {
        bar_panel(
            root,
            "Mean frame weight per group",
            "mean weight",
            bars,
            Some(1.0),
        )
    })
}

/// Success rate and normalised proficiency per method, mean ± std over seeds.
/// `subset` (e.g. a filter key) prefixes the panel titles.
pub fn method_results(
    name: &str,
    subset: Option<&str>,
    success: &[Bar],
    proficiency: &[Bar],
) -> Result<Figure, ReportError> {
    if success.is_empty() {
        return Err(ReportError::Input("no methods to draw".into()));
    }
    let prefix = subset.map_or(String::new(), |s| format!("{s}: "));
    let caption = format!(
        "{prefix}success rate and normalised proficiency per method (mean ± std over seeds)"
    );
    render(name, &caption, (1000, 440), |root| {
        let panels = root.split_evenly((1, 2));
        bar_panel(
            &panels[0],
            &format!("{prefix}Success rate (SR)"),
            "SR",
            success,
            None,
        )?;
        bar_panel(
            &panels[1],
            &format!("{prefix}Normalised proficiency (NP)"),
            "NP",
            proficiency,
            None,
        )
    })
}

/// Density histograms of several samples on one axis (e.g. augmented-edge
/// lengths against temporal one-step distances), drawn as step lines.
pub fn overlaid_histograms(
    name: &str,
    title: &str,
    x_desc: &str,
    series: &[(String, Vec<f64>)],
) -> Result<Figure, ReportError> {
    const BINS: usize = 60;
    let finite = |v: &[f64]| -> Vec<f64> { v.iter().copied().filter(|x| x.is_finite()).collect() };
    let all: Vec<f64> = series.iter().flat_map(|(_, v)| finite(v)).collect();
    if all.is_empty() {
        return Err(ReportError::Input(format!("{title}: nothing to draw")));
    }
    let mut sorted = all.clone();
    sorted.sort_by(f64::total_cmp);
    let x_max = sorted[(sorted.len() * 995 / 1000).min(sorted.len() - 1)].max(1e-12);
    let width = x_max / BINS as f64;
    let densities: Vec<(String, Vec<f64>)> = series
        .iter()
        .map(|(label, v)| {
            let v = finite(v);
            let mut counts = vec![0.0; BINS];
            // Values beyond the axis (the top 0.5% of all) are left out, not piled up.
            for x in v.iter().filter(|&&x| x <= x_max) {
                counts[((x / width) as usize).min(BINS - 1)] += 1.0;
            }
            let total = (v.len().max(1) as f64) * width;
            (label.clone(), counts.iter().map(|c| c / total).collect())
        })
        .collect();
    let y_max = densities
        .iter()
        .flat_map(|(_, d)| d.iter().copied())
        .fold(0.0f64, f64::max)
        .max(1e-12)
        * 1.1;
    let caption = format!("{title} (density; the axis ends at the 99.5th percentile)");
    render(name, &caption, (900, 480), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text(18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("density")
            .label_style(text(13))
            .axis_desc_style(text(14))
            .draw()
            .map_err(err)?;
        for (i, (label, d)) in densities.iter().enumerate() {
            let points: Vec<(f64, f64)> = d
                .iter()
                .enumerate()
                .flat_map(|(b, &y)| [(b as f64 * width, y), ((b + 1) as f64 * width, y)])
                .collect();
            labelled_line(&mut chart, points, i, label)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// A histogram of counts (degrees, graph distances), integer bins merged
/// into at most 80 bars.
pub fn count_histogram(
    name: &str,
    title: &str,
    x_desc: &str,
    values: &[u64],
) -> Result<Figure, ReportError> {
    let Some(&max) = values.iter().max() else {
        return Err(ReportError::Input(format!("{title}: nothing to draw")));
    };
    let bin = (max / 80 + 1).max(1);
    let bins = (max / bin + 1) as usize;
    let mut counts = vec![0u64; bins];
    for &v in values {
        counts[(v / bin) as usize] += 1;
    }
    let y_max = (*counts.iter().max().unwrap_or(&1) as f64 * 1.1).max(1.0);
    render(name, title, (900, 440), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text(18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..(bins as f64 * bin as f64), 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("vertices")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style(text(13))
            .axis_desc_style(text(14))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let x0 = (i as u64 * bin) as f64;
                Rectangle::new(
                    [(x0, 0.0), (x0 + bin as f64 * 0.9, c as f64)],
                    series_color(0).mix(0.8).filled(),
                )
            }))
            .map_err(err)?;
        Ok(())
    })
}

/// A tick label with about three significant digits.
fn short(v: f64) -> String {
    if v.abs() < 1e-9 {
        "0".to_string()
    } else if (1e-2..1e4).contains(&v.abs()) {
        format!("{v:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// One training run's loss curve.
#[derive(Debug, Clone, PartialEq)]
pub struct LossCurve {
    /// The method (legend entry, once per method).
    pub method: String,
    /// Index of the method: runs of one method share a colour.
    pub method_index: usize,
    /// `(step, loss)` points.
    pub points: Vec<(usize, f32)>,
}

/// Training-loss curves (log scale), one line per run, coloured by method.
pub fn loss_curves(name: &str, runs: &[LossCurve]) -> Result<Figure, ReportError> {
    let points = || {
        runs.iter()
            .flat_map(|r| r.points.iter())
            .filter(|p| p.1.is_finite() && p.1 > 0.0)
    };
    let (Some(lo), Some(hi)) = (
        points().map(|p| p.1 as f64).reduce(f64::min),
        points().map(|p| p.1 as f64).reduce(f64::max),
    ) else {
        return Err(ReportError::Input("no losses to draw".into()));
    };
    let last = points().map(|p| p.0).max().unwrap_or(1).max(1) as f64;
    let caption = "Training loss (weighted minibatch loss, log scale) of every run";
    render(name, caption, (900, 500), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("Training loss", text(18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..last, (lo * 0.9..hi * 1.1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("loss")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| short(*y))
            .label_style(text(13))
            .axis_desc_style(text(14))
            .draw()
            .map_err(err)?;
        let mut labelled = std::collections::HashSet::new();
        for run in runs {
            let color = series_color(run.method_index);
            let line = chart
                .draw_series(LineSeries::new(
                    run.points
                        .iter()
                        .filter(|p| p.1.is_finite() && p.1 > 0.0)
                        .map(|&(s, l)| (s as f64, l as f64)),
                    color.mix(0.8).stroke_width(1),
                ))
                .map_err(err)?;
            if labelled.insert(run.method_index) {
                line.label(run.method.clone()).legend(legend_mark(color));
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// The SR / NP figure of every training subset of a results file:
/// `results.png` for runs without a subset, `results-<subset>.png` otherwise.
pub fn results_figures(results: &gsr_env::Results) -> Result<Vec<Figure>, ReportError> {
    if results.runs.is_empty() {
        return Err(ReportError::Input("the results have no runs".into()));
    }
    results
        .subsets()
        .iter()
        .map(|subset| {
            let (sr, np) = crate::analysis::method_bars(&results.summary(subset.as_deref()));
            let name = subset
                .as_deref()
                .map_or("results.png".to_string(), |s| format!("results-{s}.png"));
            method_results(&name, subset.as_deref(), &sr, &np)
        })
        .collect()
}

/// One line of a study figure: `(x, mean, std)` per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend entry.
    pub label: String,
    /// `(x, mean, std)`, in x order.
    pub points: Vec<(f64, f64, f64)>,
}

/// How a study figure's x axis is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum XScale {
    /// Linear (alpha).
    Linear,
    /// Base-2 logarithmic (beta: 0.5, 1, 2, 4, 8 evenly apart).
    Log2,
}

/// A policy-side study figure in the style of the paper's Figs 7-9: success
/// rate and normalised proficiency (mean ± std over seeds) against one GSR
/// parameter, one line per value of another, with the BC baseline dashed.
pub fn study_curves(
    name: &str,
    x_desc: &str,
    scale: XScale,
    panels: [&[Curve]; 2],
    baseline: Option<[f64; 2]>,
) -> Result<Figure, ReportError> {
    let to_x = |x: f64| match scale {
        XScale::Linear => x,
        XScale::Log2 => x.log2(),
    };
    let xs: Vec<f64> = panels
        .iter()
        .flat_map(|p| p.iter().flat_map(|c| c.points.iter().map(|q| to_x(q.0))))
        .filter(|x| x.is_finite())
        .collect();
    let (Some(lo), Some(hi)) = (
        xs.iter().copied().reduce(f64::min),
        xs.iter().copied().reduce(f64::max),
    ) else {
        return Err(ReportError::Input("no study points to draw".into()));
    };
    let pad = ((hi - lo) * 0.08).max(0.1);
    let caption = format!(
        "Success rate and normalised proficiency against {x_desc} (mean ± std over seeds; dashed: BC)"
    );
    render(name, &caption, (1200, 480), |root| {
        let halves = root.split_evenly((1, 2));
        for (k, (area, curves)) in halves.iter().zip(panels).enumerate() {
            let title = ["success rate", "normalised proficiency"][k];
            let level = baseline.map(|b| b[k]);
            let values = curves
                .iter()
                .flat_map(|c| c.points.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]))
                .chain(level);
            let (mut y_lo, mut y_hi) = (0.0f64, 1.0f64);
            for v in values.filter(|v| v.is_finite()) {
                y_lo = y_lo.min(v);
                y_hi = y_hi.max(v);
            }
            let mut chart = ChartBuilder::on(area)
                .caption(title, text(18))
                .margin(12)
                .x_label_area_size(44)
                .y_label_area_size(56)
                .build_cartesian_2d(lo - pad..hi + pad, y_lo..y_hi * 1.05)
                .map_err(err)?;
            // On a log2 axis the labels fall on powers of two.
            let x_labels = match scale {
                XScale::Linear => 10,
                XScale::Log2 => ((hi - lo).round() as usize + 1).max(2),
            };
            chart
                .configure_mesh()
                .x_desc(x_desc)
                .y_desc(title)
                .x_labels(x_labels)
                .x_label_formatter(&|x| match scale {
                    XScale::Linear => short(*x),
                    XScale::Log2 => short(2f64.powf(*x)),
                })
                .label_style(text(13))
                .axis_desc_style(text(14))
                .draw()
                .map_err(err)?;
            if let Some(level) = level {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(lo - pad, level), (hi + pad, level)],
                        8,
                        6,
                        BLACK.stroke_width(1),
                    ))
                    .map_err(err)?
                    .label("BC")
                    .legend(legend_mark(BLACK));
            }
            for (i, c) in curves.iter().enumerate() {
                let color = series_color(i);
                let pts: Vec<(f64, f64, f64)> =
                    c.points.iter().map(|&(x, m, s)| (to_x(x), m, s)).collect();
                chart
                    .draw_series(pts.iter().map(|&(x, m, s)| {
                        PathElement::new(vec![(x, m - s), (x, m + s)], color.stroke_width(1))
                    }))
                    .map_err(err)?;
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&(x, m, _)| Circle::new((x, m), 3, color.filled())),
                    )
                    .map_err(err)?;
                labelled_line(
                    &mut chart,
                    pts.iter().map(|p| (p.0, p.1)).collect(),
                    i,
                    &c.label,
                )?;
            }
            draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        Ok(())
    })
}
