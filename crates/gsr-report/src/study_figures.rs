//! The figures of a policy-side study in the style of the paper's Figs 7-9,
//! drawn from its settings' summaries: success rate and normalised
//! proficiency against beta1, one line per beta2, at the base alpha; and
//! against alpha at the base betas. One code path for `gsr study` and for
//! the simulator suites' study driver (`gsr.plot_study` in Python).

use gsr_core::{Alpha, GsrParams};
use gsr_env::results::MethodSummary;

use crate::canvas::{Figure, ReportError};
use crate::figures::{Curve, XScale, study_curves};

/// One setting of a study on one training subset.
#[derive(Debug, Clone, Copy)]
pub struct StudySetting<'a> {
    /// Its GSR parameters (`None`: the BC baseline).
    pub params: Option<&'a GsrParams>,
    /// The alpha its weights were computed with (what `alpha: auto` chose),
    /// where known; a setting without one is left out of the alpha figure.
    pub alpha_used: Option<f64>,
    /// Mean and std over its seeds.
    pub summary: &'a MethodSummary,
}

/// `beta-{subset}.png` (SR and NP against beta1 at `base`'s alpha, one line
/// per beta2 with at least two beta1 values) and `alpha-{subset}.png`
/// (against the alpha used, at `base`'s betas; an `alpha auto` setting is a
/// point of its own), each only where the settings hold a line; BC's row,
/// if any, is the dashed baseline.
pub fn study_figures(
    subset: &str,
    rows: &[StudySetting<'_>],
    base: &GsrParams,
) -> Result<Vec<Figure>, ReportError> {
    let bc = rows
        .iter()
        .find(|r| r.params.is_none())
        .map(|r| [r.summary.success_rate.0, r.summary.normalised_proficiency.0]);
    let mut figures = Vec::new();
    let beta = curves(
        rows,
        |p| p.alpha == base.alpha,
        |r| r.params.map(|p| p.beta1),
        |p| format!("β2 = {}", p.beta2),
        |_| 2,
    );
    if !beta[0].is_empty() {
        figures.push(study_curves(
            &format!("beta-{subset}.png"),
            "β1",
            XScale::Log2,
            [&beta[0], &beta[1]],
            bc,
        )?);
    }
    let alpha = curves(
        rows,
        |p| p.beta1 == base.beta1 && p.beta2 == base.beta2,
        |r| r.alpha_used,
        |p| match p.alpha {
            Alpha::Value(_) => "GSR".into(),
            Alpha::Auto => "α auto (at the α it chose)".into(),
        },
        |p| if p.alpha == Alpha::Auto { 1 } else { 2 },
    );
    if !alpha[0].is_empty() {
        figures.push(study_curves(
            &format!("alpha-{subset}.png"),
            "α",
            XScale::Linear,
            [&alpha[0], &alpha[1]],
            bc,
        )?);
    }
    Ok(figures)
}

/// SR and NP curves of the settings that `keep` selects, one curve per
/// label that `label` gives a setting, against `x` (the alpha its weights
/// used, or one of its betas). A label's curve is drawn from `min_points`
/// settings up (a lone beta is no curve; a lone `alpha auto` is a point).
fn curves(
    rows: &[StudySetting<'_>],
    keep: impl Fn(&GsrParams) -> bool,
    x: impl Fn(&StudySetting<'_>) -> Option<f64>,
    label: impl Fn(&GsrParams) -> String,
    min_points: impl Fn(&GsrParams) -> usize,
) -> [Vec<Curve>; 2] {
    let mut groups: Vec<(String, usize, Vec<&StudySetting<'_>>)> = Vec::new();
    for r in rows {
        let Some(p) = r.params.filter(|p| keep(p)) else {
            continue;
        };
        let g = label(p);
        match groups.iter_mut().find(|(v, _, _)| *v == g) {
            Some((_, _, members)) => members.push(r),
            None => groups.push((g, min_points(p), vec![r])),
        }
    }
    let curve = |k: usize| -> Vec<Curve> {
        groups
            .iter()
            .filter(|(_, min, m)| m.len() >= *min)
            .map(|(g, _, members)| {
                let mut points: Vec<(f64, f64, f64)> = members
                    .iter()
                    .filter_map(|r| {
                        let (m, s) = [r.summary.success_rate, r.summary.normalised_proficiency][k];
                        Some((x(r)?, m, s))
                    })
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                Curve {
                    label: g.clone(),
                    points,
                }
            })
            .filter(|c| !c.points.is_empty())
            .collect()
    };
    [curve(0), curve(1)]
}
