//! The automatic beta2: every curve point's effective share against the
//! brute-force weights at that beta2, the choice against the rule, and the
//! chosen value read back as a number.

use gsr_core::beta2::{AUTO_BETA2_MAX, AUTO_SHARE_TARGET};
use gsr_core::{Beta2, FailedEpisodes, GsrParams, effective_share};

use crate::brute::{BruteParams, brute};
use crate::common::random_walks;

#[test]
fn every_curve_point_matches_brute_force_and_the_choice_meets_the_target() {
    for (seed, dim, failed) in [
        (40u64, 2usize, FailedEpisodes::Exclude),
        (41, 4, FailedEpisodes::Reach),
        (42, 3, FailedEpisodes::Exclude),
    ] {
        let data = random_walks(seed, 14, 20..70, dim, 0.0, 5);
        let params = GsrParams {
            stride: 2,
            alpha: 1.5.into(),
            beta2: Beta2::Auto,
            failed,
            // The curve is of the weights before still frames are zeroed.
            still: None,
            ..GsrParams::default()
        };
        let out = data.run(&params);
        let choice = out
            .report
            .beta2_choice
            .clone()
            .expect("auto reports its choice");
        let label = format!("seed {seed}");
        assert_eq!(out.report.beta2, Some(choice.beta2), "{label}");
        assert_eq!(choice.target, AUTO_SHARE_TARGET);
        assert_eq!(
            choice.curve[0].beta2, 0.0,
            "{label}: the search starts at 0"
        );
        for p in &choice.curve {
            let at = GsrParams {
                beta2: Beta2::Value(p.beta2),
                ..params.clone()
            };
            let b = brute(
                &data.x,
                &data.ends,
                &data.success,
                &BruteParams::of(&at, 1.5, p.beta2),
            );
            let share = effective_share(&b.frame_weights);
            assert!(
                (share - p.share).abs() < 1e-9,
                "{label}, beta2 {}: share {} against brute force {share}",
                p.beta2,
                p.share
            );
        }
        // The same walks reach the target from a share above it at 0.
        assert!(choice.curve[0].share > AUTO_SHARE_TARGET, "{label}");
        assert!(choice.reached && choice.beta2 > 0.0 && choice.beta2 < AUTO_BETA2_MAX);
        assert!(
            (choice.share - AUTO_SHARE_TARGET).abs() < 0.01,
            "{label}: share {} at the chosen {}",
            choice.share,
            choice.beta2
        );
        let three_digits: f64 = format!("{:.2e}", choice.beta2).parse().unwrap();
        assert_eq!(
            choice.beta2, three_digits,
            "{label}: three significant digits"
        );
        // The choice is a number like any other: given back, the same weights.
        let fixed = data.run(&GsrParams {
            beta2: Beta2::Value(choice.beta2),
            ..params.clone()
        });
        assert_eq!(out.frame_weights, fixed.frame_weights, "{label}");
        assert!(fixed.report.beta2_choice.is_none());
        assert!(out.report.summary_text().contains("beta2 auto chose"));
    }
}

#[test]
fn equal_weights_at_every_beta2_use_the_largest_and_say_so() {
    // One episode: every vertex's neighbours are its own, and with beta1
    // huge each unit stays on its vertex whatever beta2 is, so the share
    // stays 1, above the target, up to the largest beta2.
    let data = random_walks(43, 1, 30..31, 2, 0.0, 0);
    let out = data.run(&GsrParams {
        stride: 1,
        beta1: 1e9,
        beta2: Beta2::Auto,
        ..GsrParams::default()
    });
    let choice = out.report.beta2_choice.unwrap();
    assert_eq!((choice.beta2, choice.reached), (AUTO_BETA2_MAX, false));
    assert!(choice.describe().contains("largest beta2"));
}

#[test]
fn another_share_target_is_met_and_the_default_is_forty_percent() {
    let data = random_walks(44, 14, 20..70, 3, 0.0, 5);
    // The share is that of the weights before still frames are zeroed.
    let base = GsrParams {
        stride: 2,
        alpha: 1.5.into(),
        beta2: Beta2::Auto,
        still: None,
        ..GsrParams::default()
    };
    let default = data.run(&base);
    let forty = data.run(&GsrParams {
        auto_share: Some(AUTO_SHARE_TARGET),
        ..base.clone()
    });
    assert_eq!(default.frame_weights, forty.frame_weights);
    let mut last = None;
    for target in [0.3, 0.5] {
        let out = data.run(&GsrParams {
            auto_share: Some(target),
            ..base.clone()
        });
        let choice = out.report.beta2_choice.clone().unwrap();
        assert_eq!(choice.target, target);
        assert!(choice.reached, "target {target}");
        assert!(
            (effective_share(&out.frame_weights) - target).abs() < 0.01,
            "target {target}: share {}",
            choice.share
        );
        assert!(
            choice
                .describe()
                .contains(&format!("(target {}%)", 100.0 * target))
        );
        // A lower share needs a larger beta2.
        if let Some(lower_target_beta2) = last {
            assert!(choice.beta2 < lower_target_beta2, "target {target}");
        }
        last = Some(choice.beta2);
    }
}

#[test]
fn a_share_target_out_of_range_or_beside_a_fixed_beta2_is_refused_by_name() {
    for (share, beta2) in [
        (0.0, Beta2::Auto),
        (1.5, Beta2::Auto),
        (f64::NAN, Beta2::Auto),
        (0.3, Beta2::Value(1.0)),
    ] {
        let params = GsrParams {
            auto_share: Some(share),
            beta2,
            ..GsrParams::default()
        };
        let error = params.validate().unwrap_err().to_string();
        assert!(error.contains("auto_share"), "{share}, {beta2}: {error}");
    }
    let at_a_number = GsrParams {
        auto_share: Some(0.3),
        ..GsrParams::default()
    }
    .at(0.5.into(), 2.0, Beta2::Value(1.0));
    assert_eq!(at_a_number.auto_share, None);
    assert!(at_a_number.validate().is_ok());
}

#[test]
fn a_grid_where_no_setting_takes_the_share_target_is_refused() {
    let base = GsrParams {
        auto_share: Some(0.3),
        ..GsrParams::default()
    };
    let fixed: Vec<GsrParams> = [1.0, 2.0]
        .map(|b| base.at(0.5.into(), 2.0, Beta2::Value(b)))
        .to_vec();
    let error = base.validate_grid(&fixed).unwrap_err().to_string();
    assert!(error.contains("auto_share"), "{error}");
    let mut with_auto = fixed.clone();
    with_auto.push(base.at(0.5.into(), 2.0, Beta2::Auto));
    assert!(base.validate_grid(&with_auto).is_ok());
    assert!(GsrParams::default().validate_grid(&fixed).is_ok());
}
