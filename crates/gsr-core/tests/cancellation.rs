//! A run stops with `Cancelled` when the caller asks, in each long pass.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use gsr_core::{
    Alpha, EdgeSearch, Episodes, Features, GsrError, GsrParams, Progress, compute_weights,
};

use crate::common::random_walks;

/// Asks to stop as soon as the named pass begins, and records the passes
/// begun.
struct StopAt {
    stage: &'static str,
    stop: AtomicBool,
    begun: Mutex<Vec<&'static str>>,
}

impl Progress for StopAt {
    fn begin(&self, stage: &'static str, _total: u64) {
        self.begun.lock().unwrap().push(stage);
        if stage == self.stage {
            self.stop.store(true, Ordering::SeqCst);
        }
    }

    fn cancelled(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

#[test]
fn the_neighbour_search_and_the_edge_rescan_stop_when_asked() {
    // Wide balls in 2-D: every ball overflows its candidate list, so the
    // edges need the exact rescan pass (as `dense_balls_overflow_candidate_lists`).
    let data = random_walks(20, 30, 80..120, 2, 0.0, 0);
    let x = data.array_f64();
    let episodes = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let cases = [
        (Alpha::Value(3.0), EdgeSearch::Auto, "neighbour search"),
        (Alpha::Value(3.0), EdgeSearch::Listed, "edge rescan"),
        (Alpha::Value(3.0), EdgeSearch::Layered, "edge search"),
        (Alpha::Auto, EdgeSearch::Auto, "neighbour search"),
    ];
    for (alpha, edges, stage) in cases {
        let params = GsrParams {
            stride: 2,
            alpha,
            edges,
            ..GsrParams::default()
        };
        let progress = StopAt {
            stage,
            stop: AtomicBool::new(false),
            begun: Mutex::new(Vec::new()),
        };
        let out = compute_weights(Features::F64(x.view()), &episodes, &params, &progress);
        assert!(
            matches!(out, Err(GsrError::Cancelled)),
            "{alpha} stopped at {stage}: {out:?}",
            out = out.map(|o| o.report.augmented_edges)
        );
        let begun = progress.begun.lock().unwrap();
        assert_eq!(
            begun.last(),
            Some(&stage),
            "{alpha}: nothing starts after the stop"
        );
    }
}
