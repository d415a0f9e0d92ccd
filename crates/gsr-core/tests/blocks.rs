//! Features read block by block (out of core) give exactly the in-memory
//! results, and sources that break the block contract are refused by name.

use gsr_core::{Episodes, Features, FrameBlocks, GsrError, GsrParams, NoProgress, compute_weights};
use ndarray::{Array2, s};

use crate::common::random_walks;

/// An in-memory matrix handed out in blocks of `rows` frames (the last one
/// shorter), as a file reader would; `gap > 0` breaks the contract by
/// skipping that many frames after the first block.
struct Blocked<'a> {
    all: &'a Array2<f32>,
    rows: usize,
    gap: usize,
}

impl FrameBlocks for Blocked<'_> {
    fn frames(&self) -> usize {
        self.all.nrows()
    }

    fn dim(&self) -> usize {
        self.all.ncols()
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError> {
        let mut first = 0;
        while first < self.all.nrows() {
            let end = (first + self.rows).min(self.all.nrows());
            visit(first, Features::F32(self.all.slice(s![first..end, ..])))?;
            first = if first == 0 { end + self.gap } else { end };
        }
        Ok(())
    }
}

#[test]
fn any_block_size_gives_the_in_memory_weights() {
    let data = random_walks(21, 14, 20..70, 5, 0.0, 4);
    let x = data.array_f32();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
    for stride in [1, 3] {
        let p = GsrParams {
            stride,
            ..GsrParams::default()
        };
        let whole = compute_weights(Features::F32(x.view()), &ep, &p, &NoProgress).unwrap();
        // Blocks of one frame, of a size that cuts episodes and vertices, and
        // larger than the matrix.
        for rows in [1, 37, 10_000] {
            let blocked = Blocked {
                all: &x,
                rows,
                gap: 0,
            };
            let out = compute_weights(&blocked, &ep, &p, &NoProgress).unwrap();
            assert_eq!(
                out.frame_weights, whole.frame_weights,
                "stride {stride}, blocks of {rows}"
            );
            assert_eq!(out.tolerance, whole.tolerance);
            assert_eq!(out.edges, whole.edges);
        }
    }
}

#[test]
fn a_non_finite_value_is_named_by_its_global_frame() {
    let data = random_walks(22, 6, 20..30, 3, 0.0, 0);
    let mut x = data.array_f32();
    // Frame 50 is not a vertex at stride 4 (unless it ends an episode): it
    // is still checked.
    x[[50, 2]] = f32::INFINITY;
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let p = GsrParams {
        stride: 4,
        ..GsrParams::default()
    };
    let blocked = Blocked {
        all: &x,
        rows: 16,
        gap: 0,
    };
    let err = compute_weights(&blocked, &ep, &p, &NoProgress).unwrap_err();
    assert_eq!(
        err,
        GsrError::NonFiniteFeature {
            frame: 50,
            column: 2,
            value: "inf".into()
        }
    );
}

#[test]
fn blocks_that_skip_frames_are_refused() {
    let data = random_walks(23, 6, 20..30, 3, 0.0, 0);
    let x = data.array_f32();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let half = x.nrows() / 2;
    let gappy = Blocked {
        all: &x,
        rows: half,
        gap: 3,
    };
    let err = compute_weights(&gappy, &ep, &GsrParams::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("a block of frames {}..", half + 3))
            && err.contains(&format!("0..{half}")),
        "{err}"
    );
}

/// A source whose second block is in double precision.
struct Mixed<'a> {
    all: &'a Array2<f32>,
}

impl FrameBlocks for Mixed<'_> {
    fn frames(&self) -> usize {
        self.all.nrows()
    }

    fn dim(&self) -> usize {
        self.all.ncols()
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError> {
        let n = self.all.nrows();
        visit(0, Features::F32(self.all.slice(s![..n - 1, ..])))?;
        let last = self.all.slice(s![n - 1.., ..]).mapv(f64::from);
        visit(n - 1, Features::F64(last.view()))
    }
}

#[test]
fn a_block_in_another_precision_is_refused() {
    let data = random_walks(24, 5, 20..30, 3, 0.0, 0);
    let x = data.array_f32();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let err = compute_weights(&Mixed { all: &x }, &ep, &GsrParams::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(err.contains("changes precision"), "{err}");
}
