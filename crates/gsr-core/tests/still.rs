//! Still frames (`GsrParams::still`): the frames whose step is below the
//! threshold, found by the brute-force transcription of the definition,
//! weigh 0 and every other weight is the run's without the option.

use gsr_core::{Episodes, Features, GsrParams, NeighbourSearch, NoProgress};

use crate::brute;
use crate::common::{Data, random_walks};

/// Walks in which every third episode stands still for four frames at a
/// third of its length (a pause: the same row repeated).
fn walks_with_pauses(seed: u64) -> Data {
    let walks = random_walks(seed, 9, 20..40, 3, 0.0, 4);
    let mut data = Data {
        x: Vec::new(),
        ends: Vec::new(),
        success: walks.success.clone(),
    };
    let mut start = 0;
    for (e, &end) in walks.ends.iter().enumerate() {
        let rows = &walks.x[start..end];
        for (t, row) in rows.iter().enumerate() {
            data.x.push(row.clone());
            if e % 3 == 0 && t == rows.len() / 3 {
                data.x.extend(std::iter::repeat_n(row.clone(), 4));
            }
        }
        data.ends.push(data.x.len());
        start = end;
    }
    data
}

/// The still frames by the brute-force transcription of the definition.
fn still_by_definition(data: &Data, params: &GsrParams, still: f64) -> Vec<bool> {
    brute::still_frames(&data.x, &data.ends, params.stride, params.neighbors, still)
}

#[test]
fn still_frames_weigh_zero_and_every_other_weight_is_kept() {
    for seed in 0..4 {
        let data = walks_with_pauses(seed);
        for params in [GsrParams::default(), GsrParams::paper()] {
            let plain = data.run(&GsrParams {
                still: None,
                ..params.clone()
            });
            for still in [0.25, 1.0] {
                let run = data.run(&GsrParams {
                    still: Some(still),
                    ..params.clone()
                });
                let expected = still_by_definition(&data, &params, still);
                let count = expected.iter().filter(|&&s| s).count();
                assert!(count > 0, "seed {seed}: the pauses are still");
                for (f, &is_still) in expected.iter().enumerate() {
                    let want = if is_still {
                        0.0
                    } else {
                        plain.frame_weights[f]
                    };
                    assert_eq!(
                        run.frame_weights[f], want,
                        "seed {seed}, still {still}, frame {f}"
                    );
                }
                assert_eq!(run.vertex_weights, plain.vertex_weights, "seed {seed}");
                assert_eq!(
                    run.report.beta2, plain.report.beta2,
                    "chosen before the still frames"
                );
                let summary = run.report.still.expect("the report says what was still");
                assert_eq!(summary.frames, count);
                assert_eq!(summary.still, still);
                assert_eq!(plain.report.still, None);
            }
        }
    }
}

#[test]
fn the_pauses_are_still_and_a_slow_stretch_that_every_demo_shares_is_not() {
    // Walks that all move at a tenth of their speed over their first fifth
    // (the task's pace there, as in an approach), then as before, and
    // pause as above (the pauses lie beyond the slow stretch).
    let mut data = walks_with_pauses(7);
    let mut start = 0;
    for &end in &data.ends.clone() {
        let slow = (end - start) / 5;
        let original: Vec<Vec<f64>> = data.x[start..end].to_vec();
        for t in 1..(end - start) {
            let scale = if t <= slow { 0.1 } else { 1.0 };
            let row: Vec<f64> = (0..original[t].len())
                .map(|k| data.x[start + t - 1][k] + scale * (original[t][k] - original[t - 1][k]))
                .collect();
            data.x[start + t] = row;
        }
        start = end;
    }
    let params = GsrParams {
        still: Some(0.25),
        ..GsrParams::default()
    };
    let run = data.run(&params);
    let still = still_by_definition(&data, &params, 0.25);
    assert_eq!(
        run.report.still.unwrap().frames,
        still.iter().filter(|&&s| s).count()
    );
    let mut start = 0;
    for (e, &end) in data.ends.iter().enumerate() {
        if e % 3 == 0 {
            let at = start + (end - start - 4) / 3;
            assert!(
                still[at..at + 4].iter().all(|&s| s),
                "episode {e}: the pause"
            );
        }
        start = end;
    }
    let share = still.iter().filter(|&&s| s).count() as f64 / still.len() as f64;
    assert!(share < 0.1, "the slow stretch is not still: {share}");
}

#[test]
fn a_search_keeps_the_steps_only_for_still_settings() {
    let data = walks_with_pauses(3);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
    let at = |still| GsrParams {
        still,
        ..GsrParams::default()
    };
    assert_ne!(at(None).search_key(), at(Some(0.25)).search_key());
    assert_eq!(at(Some(0.25)).search_key(), at(Some(1.0)).search_key());
    // A search made for one threshold serves another, exactly.
    let with_steps =
        NeighbourSearch::new(Features::F64(a.view()), &ep, &at(Some(0.25)), &NoProgress).unwrap();
    let other = with_steps.weights(&at(Some(1.0)), &NoProgress).unwrap();
    assert_eq!(other.frame_weights, data.run(&at(Some(1.0))).frame_weights);
    // One made without them refuses a still setting, and the reverse, by name.
    let without =
        NeighbourSearch::new(Features::F64(a.view()), &ep, &at(None), &NoProgress).unwrap();
    for (search, params) in [(&without, at(Some(0.25))), (&with_steps, at(None))] {
        let err = search
            .weights(&params, &NoProgress)
            .unwrap_err()
            .to_string();
        assert!(err.contains("still"), "{err}");
    }
}

#[test]
fn a_threshold_out_of_range_is_refused_by_name() {
    for bad in [0.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        let error = GsrParams {
            still: Some(bad),
            ..GsrParams::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(error.contains("still"), "{bad}: {error}");
    }
    let at_one = GsrParams {
        still: Some(1.0),
        ..GsrParams::default()
    };
    assert!(at_one.validate().is_ok());
}

#[test]
fn off_is_written_as_off_and_a_record_without_it_means_off() {
    let defaults = GsrParams::default();
    assert_eq!(defaults.still, Some(gsr_core::DEFAULT_STILL));
    assert_eq!(GsrParams::paper().still, None);
    let text = serde_json::to_string(&defaults).unwrap();
    assert!(text.contains("\"still\":0.25"), "{text}");
    assert_eq!(serde_json::from_str::<GsrParams>(&text).unwrap(), defaults);
    let off = GsrParams {
        still: None,
        ..defaults
    };
    let text = serde_json::to_string(&off).unwrap();
    assert!(text.contains("\"still\":\"off\""), "{text}");
    assert_eq!(serde_json::from_str::<GsrParams>(&text).unwrap(), off);
    let toml_text = toml::to_string(&off).unwrap();
    assert!(toml_text.contains("still = \"off\""), "{toml_text}");
    assert_eq!(toml::from_str::<GsrParams>(&toml_text).unwrap(), off);
    for (given, read) in [
        (r#"{"still": null}"#, None),
        (r#"{"still": "OFF"}"#, None),
        (r#"{"still": 1}"#, Some(1.0)),
        // A record written before still frames existed means none.
        (r#"{"beta1": 2.0}"#, None),
    ] {
        let params: GsrParams = serde_json::from_str(given).unwrap();
        assert_eq!(params.still, read, "{given}");
    }
    let err = serde_json::from_str::<GsrParams>(r#"{"still": "auto"}"#)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("still = \"auto\"") && err.contains("off"),
        "{err}"
    );
}
