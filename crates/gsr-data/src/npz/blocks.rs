//! The `features` array of an `.npz` streamed in row blocks (out of core).
//!
//! The entry is read front to back through the zip reader, so stored
//! (`np.savez`) and deflated (`np.savez_compressed`) archives are read alike
//! and the archive's CRC is checked at the end. Memory is one block
//! ([`BLOCK_BYTES`] of file data and its decoded rows), whatever the matrix
//! size. Reading (not mapping) the file keeps the process's resident memory
//! to that block: mapped pages would count as resident while they stay cached.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use gsr_core::{Features, FrameBlocks, GsrError};
use ndarray::{Array2, ArrayView2};
use ndarray_npy::npy::header::Header;

use crate::error::DataError;
use crate::npz::FeatureArray;

/// File bytes read per block.
const BLOCK_BYTES: usize = 64 << 20;

/// Element type of the stored features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Float {
    F16,
    F32,
    F64,
}

impl Float {
    fn size(self) -> usize {
        match self {
            Float::F16 => 2,
            Float::F32 => 4,
            Float::F64 => 8,
        }
    }
}

/// The `features` entry of a feature `.npz`, read block by block; a
/// [`FrameBlocks`] source for [`gsr_core::compute_weights`]. float16 is
/// widened to float32 (exactly), float32 and float64 are used as stored.
#[derive(Debug, Clone)]
pub struct NpzRowBlocks {
    path: PathBuf,
    entry: String,
    frames: usize,
    dim: usize,
    float: Float,
    big_endian: bool,
    /// Rows per block.
    rows: usize,
}

/// `'<f4'` and the like: the element type and byte order of a numpy descr.
fn parse_descr(descr: &str) -> Option<(Float, bool)> {
    let d = descr.trim_matches(|c| c == '\'' || c == '"');
    let (order, kind) = d.split_at_checked(1)?;
    let big = match order {
        "<" | "=" => false,
        ">" => true,
        _ => return None,
    };
    let float = match kind {
        "f2" => Float::F16,
        "f4" => Float::F32,
        "f8" => Float::F64,
        _ => return None,
    };
    Some((float, big))
}

impl NpzRowBlocks {
    /// The features of entry `entry` of the archive at `path`, whose header
    /// (already checked against the entry's size) is `header`, if they can be
    /// streamed: 2-D, C order, float16/32/64.
    pub(super) fn new(path: &Path, entry: &str, header: &Header) -> Result<Self, DataError> {
        let bad = |problem: String| DataError::BadArray {
            path: path.to_path_buf(),
            key: "features".into(),
            problem,
        };
        let descr = header.type_descriptor.to_string();
        let (float, big_endian) = parse_descr(&descr).ok_or_else(|| {
            bad(format!(
                "has element type {descr} (expected float16, float32 or float64)"
            ))
        })?;
        let &[frames, dim] = header.shape.as_slice() else {
            return Err(bad(format!(
                "has shape {:?} ({}-D); expected 2-D",
                header.shape,
                header.shape.len()
            )));
        };
        if header.layout.is_fortran() {
            return Err(bad(
                "is stored in Fortran order; reading it in row blocks needs C order \
                 (save np.ascontiguousarray(features))"
                    .into(),
            ));
        }
        let row_bytes = (dim * float.size()).max(1);
        Ok(Self {
            path: path.to_path_buf(),
            entry: entry.to_string(),
            frames,
            dim,
            float,
            big_endian,
            rows: (BLOCK_BYTES / row_bytes).max(1),
        })
    }

    /// The stored element type, as numpy names it.
    pub fn dtype(&self) -> &'static str {
        match self.float {
            Float::F16 => "float16",
            Float::F32 => "float32",
            Float::F64 => "float64",
        }
    }

    /// The whole matrix in memory, read through the blocks: float16 widened
    /// to float32 exactly, float32 and float64 as stored.
    pub(super) fn read_whole(&self) -> Result<FeatureArray, DataError> {
        let (mut f32s, mut f64s) = (Vec::new(), Vec::new());
        self.for_each_block(&mut |_, block| {
            match block {
                Features::F32(rows) => f32s.extend(rows.iter()),
                Features::F64(rows) => f64s.extend(rows.iter()),
            }
            Ok(())
        })
        .map_err(|e| DataError::BadArray {
            path: self.path.clone(),
            key: "features".into(),
            problem: e.to_string(),
        })?;
        let shape = (self.frames, self.dim);
        let whole = "the blocks cover frames x dim values";
        Ok(match self.float {
            Float::F64 => FeatureArray::F64(Array2::from_shape_vec(shape, f64s).expect(whole)),
            Float::F16 | Float::F32 => {
                FeatureArray::F32(Array2::from_shape_vec(shape, f32s).expect(whole))
            }
        })
    }

    /// Reads with blocks of `rows` frames instead of the default size (tests).
    #[doc(hidden)]
    pub fn with_block_rows(mut self, rows: usize) -> Self {
        self.rows = rows.max(1);
        self
    }

    /// A reading error at frame `frame`, naming the file and the array.
    fn error(&self, frame: usize, what: impl std::fmt::Display) -> GsrError {
        GsrError::FeatureBlocks(format!(
            "{}: array 'features': {} (reading frame {frame} of {})",
            self.path.display(),
            gsr_core::error::one_line(&what.to_string()),
            self.frames
        ))
    }
}

/// Decodes little- or big-endian bytes of `N`-byte values with `from`.
fn decode<T, const N: usize>(
    bytes: &[u8],
    big: bool,
    from: impl Fn([u8; N]) -> T,
    out: &mut Vec<T>,
) {
    out.clear();
    out.extend(bytes.chunks_exact(N).map(|c| {
        let mut b: [u8; N] = c.try_into().expect("chunks of N bytes");
        if big {
            b.reverse();
        }
        from(b)
    }));
}

impl FrameBlocks for NpzRowBlocks {
    fn frames(&self) -> usize {
        self.frames
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError> {
        let file = File::open(&self.path).map_err(|e| self.error(0, e))?;
        let mut zip = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| self.error(0, e))?;
        let mut entry = zip.by_name(&self.entry).map_err(|e| self.error(0, e))?;
        Header::from_reader(&mut entry).map_err(|e| self.error(0, e))?;
        let mut bytes = Vec::new();
        let (mut f32s, mut f64s) = (Vec::new(), Vec::new());
        for first in (0..self.frames).step_by(self.rows) {
            let n = self.rows.min(self.frames - first);
            bytes.resize(n * self.dim * self.float.size(), 0);
            entry
                .read_exact(&mut bytes)
                .map_err(|e| self.error(first, e))?;
            let big = self.big_endian;
            let block = match self.float {
                Float::F16 => {
                    decode(
                        &bytes,
                        big,
                        |b| half::f16::from_le_bytes(b).to_f32(),
                        &mut f32s,
                    );
                    Features::F32(view(&f32s, n, self.dim))
                }
                Float::F32 => {
                    decode(&bytes, big, f32::from_le_bytes, &mut f32s);
                    Features::F32(view(&f32s, n, self.dim))
                }
                Float::F64 => {
                    decode(&bytes, big, f64::from_le_bytes, &mut f64s);
                    Features::F64(view(&f64s, n, self.dim))
                }
            };
            visit(first, block)?;
        }
        // Reading to the end makes the zip reader check the entry's CRC.
        std::io::copy(&mut entry, &mut std::io::sink()).map_err(|e| self.error(self.frames, e))?;
        Ok(())
    }
}

/// `array` as the bytes of an `.npy` file.
fn npy_bytes(array: &impl ndarray_npy::WriteNpyExt) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    array.write_npy(&mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// `values` as an `n x dim` C-order view.
fn view<T>(values: &[T], n: usize, dim: usize) -> ArrayView2<'_, T> {
    ArrayView2::from_shape((n, dim), values).expect("block holds n x dim values")
}

/// Writes a feature `.npz` whose `features` come from `rows` block by block
/// (each call returns the next rows, `dim` values each, C order), stored
/// uncompressed with ZIP64 as numpy's `np.savez` writes large arrays, so a
/// matrix larger than memory can be written; plus `episode_ends` and
/// `success`. Atomic (temporary file, then rename).
pub fn write_npz_streamed(
    path: &Path,
    frames: usize,
    dim: usize,
    half_precision: bool,
    rows: &mut dyn FnMut(usize) -> Array2<f32>,
    episode_ends: &[i64],
    success: &[bool],
) -> Result<(), DataError> {
    use ndarray_npy::npy::header::Layout;
    use py_literal::Value;
    use std::io::Write;
    gsr_atomic::write_atomically(path, |file| {
        let e = |err: &dyn std::fmt::Display| err.to_string();
        let mut zip = zip::ZipWriter::new(crate::npz::QuietAfterError::new(file));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(true);
        zip.start_file("features.npy", options).map_err(|x| e(&x))?;
        let header = Header {
            type_descriptor: Value::String(if half_precision { "<f2" } else { "<f4" }.into()),
            layout: Layout::Standard,
            shape: vec![frames, dim],
        };
        zip.write_all(&header.to_bytes().map_err(|x| e(&x))?)
            .map_err(|x| e(&x))?;
        let mut written = 0;
        let mut bytes = Vec::new();
        while written < frames {
            let block = rows(written);
            if block.ncols() != dim || block.nrows() == 0 || written + block.nrows() > frames {
                return Err(format!(
                    "a block of {} x {} rows at frame {written} does not fit {frames} x {dim}",
                    block.nrows(),
                    block.ncols()
                ));
            }
            bytes.clear();
            for &x in block.iter() {
                if half_precision {
                    bytes.extend_from_slice(&half::f16::from_f32(x).to_le_bytes());
                } else {
                    bytes.extend_from_slice(&x.to_le_bytes());
                }
            }
            zip.write_all(&bytes).map_err(|x| e(&x))?;
            written += block.nrows();
        }
        let small = zip::write::SimpleFileOptions::default();
        for (name, array) in [
            (
                "episode_ends.npy",
                npy_bytes(&ndarray::Array1::from(episode_ends.to_vec()))?,
            ),
            (
                "success.npy",
                npy_bytes(&ndarray::Array1::from(success.to_vec()))?,
            ),
        ] {
            zip.start_file(name, small).map_err(|x| e(&x))?;
            zip.write_all(&array).map_err(|x| e(&x))?;
        }
        zip.finish().map_err(|x| e(&x))?;
        Ok(())
    })
    .map_err(DataError::from)
}
