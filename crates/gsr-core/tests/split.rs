//! Pass 1 split into cluster tasks ([`gsr_core::SplitSearch`]) and merged
//! on the driver gives exactly the single-machine weights, in any task order.

use gsr_core::{
    Alpha, Episodes, Features, GsrParams, NeighbourSearch, NoProgress, OverflowRows, OverflowScan,
    SplitSearch, overflow_pairs, tile_lists,
};

use crate::common::{Data, random_walks};

/// Runs every task of a split search locally, in `order` (a permutation
/// seed), and completes the run on the driver.
fn split_run(data: &Data, params: &GsrParams, blocks: usize, order: u64) -> gsr_core::GsrOutput {
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
    let mut split = SplitSearch::new(Features::F64(a.view()), &ep, params, blocks).unwrap();
    let mut tasks = split.tasks();
    // A fixed shuffle: tasks finish on a cluster in any order.
    let n = tasks.len();
    for k in 0..n {
        let r = ((k as u64 + 1) * 2654435761 + order) as usize % n;
        tasks.swap(k, r);
    }
    for (i, j) in tasks {
        let (bi, bj) = (split.block(i), split.block(j));
        let lists = tile_lists(&bi, (i != j).then_some(&bj), split.cap()).unwrap();
        split.add((i, j), lists).unwrap();
    }
    let saved = split.finish().unwrap();
    NeighbourSearch::update(Features::F64(a.view()), &ep, params, &saved, &NoProgress)
        .unwrap()
        .weights(params, &NoProgress)
        .unwrap()
}

#[test]
fn split_tasks_give_the_single_machine_weights() {
    let data = random_walks(50, 25, 60..140, 7, 0.0, 5);
    let params = GsrParams {
        edges: gsr_core::EdgeSearch::Listed,
        ..GsrParams::default()
    };
    let fresh = data.run(&params);
    for (block_rows, order) in [(37usize, 0u64), (256, 1), (300, 2), (100_000, 3)] {
        let out = split_run(&data, &params, block_rows, order);
        assert_eq!(
            out.frame_weights, fresh.frame_weights,
            "blocks of {block_rows}"
        );
        assert_eq!(out.knn.idx, fresh.knn.idx);
        assert_eq!(
            out.edges.as_ref().unwrap().pairs,
            fresh.edges.as_ref().unwrap().pairs
        );
        assert_eq!(out.tolerance, fresh.tolerance);
    }
    // Ties and duplicates, and wide balls.
    let ties = random_walks(51, 20, 30..70, 2, 8.0, 0);
    let params = GsrParams {
        stride: 1,
        alpha: Alpha::Value(2.0),
        ..GsrParams::default()
    };
    assert_eq!(
        split_run(&ties, &params, 7, 4).frame_weights,
        ties.run(&params).frame_weights
    );
}

#[test]
fn tasks_that_are_missing_repeated_or_foreign_are_refused() {
    let data = random_walks(52, 8, 40..80, 3, 0.0, 0);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let params = GsrParams::default();
    let mut split = SplitSearch::new(Features::F64(a.view()), &ep, &params, 3).unwrap();
    assert!(split.blocks().len() >= 2);
    let cap = split.cap();
    let run = |split: &SplitSearch, i: usize, j: usize| {
        tile_lists(&split.block(i), (i != j).then_some(&split.block(j)), cap).unwrap()
    };
    let lists = run(&split, 0, 1);
    split.add((0, 1), lists.clone()).unwrap();
    let msg = split.add((0, 1), lists.clone()).unwrap_err().to_string();
    assert!(msg.contains("added twice"), "{msg}");
    let msg = split.add((1, 0), lists.clone()).unwrap_err().to_string();
    assert!(msg.contains("no task (1, 0)"), "{msg}");
    // Lists of other blocks for a task.
    let other = run(&split, 0, 0);
    let msg = split.add((1, 1), other).unwrap_err().to_string();
    assert!(msg.contains("for block 1"), "{msg}");
    let mut damaged = run(&split, 0, 0);
    damaged.0.idx[0] = 1 << 30;
    let msg = split.add((0, 0), damaged).unwrap_err().to_string();
    assert!(msg.contains("damaged"), "{msg}");
    let msg = split.finish().unwrap_err().to_string();
    assert!(msg.contains("never added"), "{msg}");
    // Overlapping blocks are not a task.
    let split = SplitSearch::new(Features::F64(a.view()), &ep, &params, 3).unwrap();
    assert!(tile_lists(&split.block(0), Some(&split.block(0)), cap).is_err());
    assert!(SplitSearch::new(Features::F64(a.view()), &ep, &params, 0).is_err());
}

/// A stand-in for a cluster: cuts the overflowing rows into `blocks` and
/// runs [`overflow_pairs`] on every block pair, in reverse order.
struct Blocked(usize);

impl OverflowScan for Blocked {
    fn candidate_pairs(
        &self,
        rows: &OverflowRows<'_>,
    ) -> Result<Vec<(u32, u32, f32)>, gsr_core::GsrError> {
        let n = rows.ids.len();
        let dim = rows.rows.len() / n;
        let size = n.div_ceil(self.0);
        let block = |b: usize| {
            let r = b * size..((b + 1) * size).min(n);
            OverflowRows {
                ids: &rows.ids[r.clone()],
                rows: &rows.rows[r.start * dim..r.end * dim],
                sq_norms: &rows.sq_norms[r.clone()],
                limits: &rows.limits[r],
            }
        };
        let count = n.div_ceil(size);
        let mut out = Vec::new();
        for i in (0..count).rev() {
            for j in (i..count).rev() {
                let (a, b) = (block(i), block(j));
                out.extend(overflow_pairs(&a, (i != j).then_some(&b))?);
            }
        }
        Ok(out)
    }
}

#[test]
fn the_edge_rescan_split_into_tasks_gives_the_same_edges() {
    // Wide balls in 2-D overflow the candidate lists.
    let data = random_walks(53, 30, 80..120, 2, 0.0, 0);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    for params in [
        GsrParams {
            stride: 2,
            alpha: Alpha::Value(3.0),
            edges: gsr_core::EdgeSearch::Listed,
            ..GsrParams::default()
        },
        GsrParams {
            stride: 2,
            alpha: Alpha::Auto,
            ..GsrParams::default()
        },
    ] {
        let search =
            NeighbourSearch::new(Features::F64(a.view()), &ep, &params, &NoProgress).unwrap();
        let here = search.weights(&params, &NoProgress).unwrap();
        assert!(
            here.report.edge_rescanned > 0,
            "the overflow path must be exercised"
        );
        for blocks in [1, 2, 5] {
            let split = search
                .weights_with_scan(&params, Some(&Blocked(blocks)), &NoProgress)
                .unwrap();
            assert_eq!(
                split.edges.as_ref().unwrap().pairs,
                here.edges.as_ref().unwrap().pairs,
                "{blocks} blocks"
            );
            assert_eq!(split.frame_weights, here.frame_weights);
        }
    }
    // A scan that fails, or reports a pair that is not one, stops the run.
    struct Broken;
    impl OverflowScan for Broken {
        fn candidate_pairs(
            &self,
            _: &OverflowRows<'_>,
        ) -> Result<Vec<(u32, u32, f32)>, gsr_core::GsrError> {
            Ok(vec![(5, 5, 0.0)])
        }
    }
    let params = GsrParams {
        stride: 2,
        alpha: Alpha::Value(3.0),
        ..GsrParams::default()
    };
    let search = NeighbourSearch::new(Features::F64(a.view()), &ep, &params, &NoProgress).unwrap();
    let err = search
        .weights_with_scan(&params, Some(&Broken), &NoProgress)
        .unwrap_err();
    assert!(err.to_string().contains("not of two vertices"), "{err}");
}
