//! Features read block by block (out of core) give exactly the in-memory
//! results, and sources that break the block contract are refused by name.

use gsr_core::{Episodes, Features, FrameBlocks, GsrError, GsrParams, NoProgress, compute_weights};
use ndarray::{Array2, s};

use crate::common::random_walks;

/// How a test source breaks the block contract.
#[derive(Clone, Copy)]
enum Fault {
    None,
    /// Skips this many frames after the first block.
    Gap(usize),
    /// Hands the last block over in double precision.
    LastInF64,
}

/// An in-memory matrix handed out in blocks of `rows` frames (the last one
/// shorter), as a file reader would, with an optional `fault`.
struct Blocked<'a> {
    all: &'a Array2<f32>,
    rows: usize,
    fault: Fault,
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
        let n = self.all.nrows();
        let mut first = 0;
        while first < n {
            let end = (first + self.rows).min(n);
            let block = self.all.slice(s![first..end, ..]);
            if end == n && matches!(self.fault, Fault::LastInF64) {
                visit(first, Features::F64(block.mapv(f64::from).view()))?;
            } else {
                visit(first, Features::F32(block))?;
            }
            first = match self.fault {
                Fault::Gap(gap) if first == 0 => end + gap,
                _ => end,
            };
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
                fault: Fault::None,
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
        fault: Fault::None,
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
        fault: Fault::Gap(3),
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

#[test]
fn a_block_in_another_precision_is_refused() {
    let data = random_walks(24, 5, 20..30, 3, 0.0, 0);
    let x = data.array_f32();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let mixed = Blocked {
        all: &x,
        rows: x.nrows() - 1,
        fault: Fault::LastInF64,
    };
    let err = compute_weights(&mixed, &ep, &GsrParams::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(err.contains("changes precision"), "{err}");
}
