//! The weight colour scale of the strips: blue for weakened frames (weight
//! below 1), white for 1, red for strengthened ones, like the paper's Fig. 5.

use plotters::style::RGBColor;

/// Colour of weight 0.
pub const WEAK: RGBColor = RGBColor(33, 102, 172);
/// Colour of weight 1.
pub const NEUTRAL: RGBColor = RGBColor(247, 247, 247);
/// Colour of the largest weight on the scale.
pub const STRONG: RGBColor = RGBColor(178, 24, 43);

fn mix(a: RGBColor, b: RGBColor, t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let c = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * t).round() as u8;
    RGBColor(c(a.0, b.0), c(a.1, b.1), c(a.2, b.2))
}

/// The colour of weight `w` on a scale up to `max` (> 1): linear from blue
/// at 0 to white at 1, then logarithmic from white at 1 to red at `max`
/// (weights grow multiplicatively, so a log scale shows 2x and 4x apart).
pub fn weight_color(w: f64, max: f64) -> RGBColor {
    if !w.is_finite() || w <= 1.0 {
        mix(WEAK, NEUTRAL, if w.is_finite() { w } else { 0.0 })
    } else {
        mix(NEUTRAL, STRONG, w.ln() / max.max(1.0 + 1e-9).ln())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_passes_through_white_at_one() {
        assert_eq!(weight_color(0.0, 4.0), WEAK);
        assert_eq!(weight_color(1.0, 4.0), NEUTRAL);
        assert_eq!(weight_color(4.0, 4.0), STRONG);
        assert_eq!(weight_color(9.0, 4.0), STRONG, "clipped");
        let mid = weight_color(2.0, 4.0);
        assert_eq!(
            mid,
            mix(NEUTRAL, STRONG, 0.5),
            "log scale: 2 is half way to 4"
        );
        assert!(
            weight_color(0.5, 4.0).2 > weight_color(0.5, 4.0).0,
            "bluish"
        );
    }
}
