//! `.npz` feature files: `features` (frames x D, f32 or f64), `episode_ends`
//! (cumulative exclusive ends, integers, as diffusion_policy's
//! `meta/episode_ends`) and optional `success` (one bool per episode).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2, ArrayD, Ix1, Ix2};
use ndarray_npy::npy::header::Header;
use ndarray_npy::{NpzReader, ReadNpyError, ReadNpzError, ReadableElement};

use crate::error::DataError;

pub mod blocks;
pub mod saved_search;

/// A feature matrix in the precision it was stored in.
#[derive(Debug, Clone, PartialEq)]
pub enum FeatureArray {
    /// float32 features.
    F32(Array2<f32>),
    /// float64 features.
    F64(Array2<f64>),
}

impl FeatureArray {
    /// A borrowed view for [`gsr_core::compute_weights`].
    pub fn view(&self) -> gsr_core::Features<'_> {
        match self {
            FeatureArray::F32(a) => gsr_core::Features::F32(a.view()),
            FeatureArray::F64(a) => gsr_core::Features::F64(a.view()),
        }
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.view().frames()
    }
}

/// A matrix in memory is one block.
impl gsr_core::FrameBlocks for FeatureArray {
    fn frames(&self) -> usize {
        self.view().frames()
    }

    fn dim(&self) -> usize {
        self.view().dim()
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, gsr_core::Features<'_>) -> Result<(), gsr_core::GsrError>,
    ) -> Result<(), gsr_core::GsrError> {
        visit(0, self.view())
    }
}

/// The arrays of a feature `.npz`: the features held in memory
/// ([`read_npz`]) or read block by block ([`read_npz_blocks`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NpzFeatures<F = FeatureArray> {
    /// `frames x D` features, used exactly as given (no normalisation).
    pub features: F,
    /// Cumulative episode ends.
    pub episode_ends: Vec<i64>,
    /// Success flag per episode, if the file has one.
    pub success: Option<Vec<bool>>,
    /// The dataset's own index of each episode (`gsr embed` records it, so a
    /// `.parquet` sidecar made from the features pairs with the dataset's
    /// frames); episodes count from 0 when absent.
    pub episode_index: Option<Vec<i64>>,
    /// How the features were made (`gsr embed`'s UTF-8 JSON), if recorded.
    pub provenance: Option<String>,
}

struct Archive {
    path: PathBuf,
    npz: NpzReader<BufReader<File>>,
    /// The same file as a plain zip, to size entries before reading them.
    zip: zip::ZipArchive<BufReader<File>>,
    names: Vec<String>,
}

/// Outcome of reading one array with one element type.
enum Typed<T> {
    Got(T),
    OtherType,
}

/// An error of array `key` of `path`.
fn self_bad(path: &Path, key: &str, problem: String) -> DataError {
    DataError::BadArray {
        path: path.to_path_buf(),
        key: key.to_string(),
        problem,
    }
}

impl Archive {
    fn open(path: &Path) -> Result<Self, DataError> {
        let file = File::open(path).map_err(|source| DataError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let corrupt = |e: ReadNpzError| DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("not a valid .npz file ({e})"),
        };
        let mut npz = NpzReader::new(BufReader::new(file)).map_err(corrupt)?;
        let names = npz.names().map_err(corrupt)?;
        let again = File::open(path).map_err(|source| DataError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let zip = zip::ZipArchive::new(BufReader::new(again)).map_err(|e| DataError::Corrupt {
            path: path.to_path_buf(),
            reason: format!("not a valid .npz file ({e})"),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            npz,
            zip,
            names,
        })
    }

    /// The zip entry of array `key` (numpy names it `key.npy`).
    fn entry_name(&self, key: &str) -> String {
        if self.zip.index_for_name(key).is_some() {
            key.to_string()
        } else {
            format!("{key}.npy")
        }
    }

    fn has(&self, key: &str) -> bool {
        self.names.iter().any(|n| n == key)
    }

    fn bad(&self, key: &str, problem: String) -> DataError {
        self_bad(&self.path, key, problem)
    }

    fn require(&self, key: &str) -> Result<(), DataError> {
        if self.has(key) {
            Ok(())
        } else {
            Err(DataError::MissingKey {
                path: self.path.clone(),
                key: key.to_string(),
                found: if self.names.is_empty() {
                    "no arrays".to_string()
                } else {
                    self.names.join(", ")
                },
            })
        }
    }

    /// The `.npy` header of array `key` and its item size, refusing a header
    /// that declares more data than the entry holds (a damaged header).
    fn header(&mut self, key: &str) -> Result<(Header, usize), DataError> {
        let name = self.entry_name(key);
        let mut entry = self
            .zip
            .by_name(&name)
            .map_err(|e| self_bad(&self.path, key, format!("cannot be read: {e}")))?;
        let stored = entry.size();
        let header = Header::from_reader(&mut entry).map_err(|e| {
            self_bad(
                &self.path,
                key,
                format!(
                    "has no valid .npy header: {}",
                    gsr_core::error::one_line(&e.to_string())
                ),
            )
        })?;
        drop(entry);
        // A simple dtype such as '<f8' ends in its item size; others count 1.
        let descr = header.type_descriptor.to_string();
        let itemsize = descr
            .trim_matches(|c: char| !c.is_ascii_digit())
            .parse::<usize>()
            .unwrap_or(1);
        let declared = crate::memory::declared_bytes(&header.shape, itemsize);
        if declared.is_none_or(|b| b > stored) {
            return Err(self.bad(
                key,
                format!(
                    "declares shape {:?} but its entry holds only {stored} bytes (a damaged header)",
                    header.shape
                ),
            ));
        }
        Ok((header, itemsize))
    }

    /// Refuses an entry whose header declares more data than the entry holds
    /// or than memory allows (numpy's `.npy` header: shape and dtype).
    fn check_declared(&mut self, key: &str) -> Result<(), DataError> {
        let (header, itemsize) = self.header(key)?;
        crate::memory::check_fits(&self.path, key, &header.shape, itemsize.max(8)).map_err(|e| {
            match e {
                DataError::BadArray { path, key, problem } if key == "features" => {
                    DataError::BadArray {
                        path,
                        key,
                        problem: format!(
                            "{problem}; `gsr weight --out-of-core` reads it in row blocks"
                        ),
                    }
                }
                other => other,
            }
        })
    }

    fn read<T: ReadableElement>(&mut self, key: &str) -> Result<Typed<ArrayD<T>>, DataError> {
        self.check_declared(key)?;
        match self
            .npz
            .by_name::<ndarray::OwnedRepr<T>, ndarray::IxDyn>(key)
        {
            Ok(a) => Ok(Typed::Got(a)),
            Err(ReadNpzError::Npy(ReadNpyError::WrongDescriptor(_))) => Ok(Typed::OtherType),
            Err(e) => Err(self.bad(key, format!("cannot be read: {e}"))),
        }
    }

    fn rank<T, D: ndarray::Dimension>(
        &self,
        key: &str,
        a: ArrayD<T>,
    ) -> Result<ndarray::Array<T, D>, DataError> {
        let shape = a.shape().to_vec();
        a.into_dimensionality::<D>().map_err(|_| {
            self.bad(
                key,
                format!(
                    "has shape {shape:?} ({}-D); expected {}-D",
                    shape.len(),
                    D::NDIM.unwrap_or(0)
                ),
            )
        })
    }
}

macro_rules! first_type {
    ($archive:expr, $key:expr, $expect:expr, $($t:ty => $conv:expr),+ $(,)?) => {{
        let mut found = None;
        $(
            if found.is_none() {
                if let Typed::Got(a) = $archive.read::<$t>($key)? {
                    found = Some(a.mapv($conv));
                }
            }
        )+
        found.ok_or_else(|| $archive.bad($key, format!("has an unsupported element type (expected {})", $expect)))
    }};
}

/// Reads a feature `.npz`.
///
/// Errors name the file and the array: missing `features` or `episode_ends`,
/// a feature array that is not 2-D or not float16/32/64 (float16 is widened
/// to float32 exactly), non-integer or
/// non-1-D `episode_ends`, a `success` that is not 1-D bool (or 0/1 integers),
/// or a file that is not an `.npz` at all. Values are checked later by
/// [`gsr_core::Episodes::new`] and [`gsr_core::Features::check_finite`].
pub fn read_npz(path: &Path) -> Result<NpzFeatures, DataError> {
    let mut ar = Archive::open(path)?;
    ar.require("features")?;
    let features = match ar.read::<f32>("features")? {
        Typed::Got(a) => FeatureArray::F32(ar.rank::<_, Ix2>("features", a)?),
        Typed::OtherType => match ar.read::<f64>("features")? {
            Typed::Got(a) => FeatureArray::F64(ar.rank::<_, Ix2>("features", a)?),
            Typed::OtherType => {
                // float16, which the `.npy` reader has no type for.
                let (header, _) = ar.header("features")?;
                blocks::NpzRowBlocks::new(path, &ar.entry_name("features"), &header)?
                    .read_whole()?
            }
        },
    };
    read_layout(&mut ar, features)
}

/// Opens a feature `.npz` for reading out of core: its small arrays are
/// read now, its `features` (float16, float32 or float64, C order, stored or
/// deflated) later, streamed in row blocks by [`blocks::NpzRowBlocks`], so
/// the matrix is never in memory whole.
///
/// Errors as [`read_npz`], plus a Fortran-order or non-float `features`.
pub fn read_npz_blocks(path: &Path) -> Result<NpzFeatures<blocks::NpzRowBlocks>, DataError> {
    let mut ar = Archive::open(path)?;
    ar.require("features")?;
    let (header, _) = ar.header("features")?;
    let features = blocks::NpzRowBlocks::new(path, &ar.entry_name("features"), &header)?;
    read_layout(&mut ar, features)
}

/// Array `key` of any integer type, as i64 (a u64 past `i64::MAX` saturates,
/// which the later range checks refuse).
fn read_integers(ar: &mut Archive, key: &str) -> Result<ArrayD<i64>, DataError> {
    first_type!(ar, key, "an integer type",
        i64 => |x| x, i32 => i64::from, u32 => i64::from,
        u64 => |x| i64::try_from(x).unwrap_or(i64::MAX),
        i16 => i64::from, u16 => i64::from, i8 => i64::from, u8 => i64::from)
}

/// Reads the arrays beside `features`: `episode_ends`, `success`,
/// `episode_index` and `provenance`.
fn read_layout<F>(ar: &mut Archive, features: F) -> Result<NpzFeatures<F>, DataError> {
    ar.require("episode_ends")?;
    let ends = read_integers(ar, "episode_ends")?;
    let ends: Array1<i64> = ar.rank::<_, Ix1>("episode_ends", ends)?;
    let success = if ar.has("success") {
        let s: ArrayD<i64> = first_type!(ar, "success", "bool or 0/1 integers",
            bool => i64::from, u8 => i64::from, i64 => |x| x, i32 => i64::from)?;
        let s: Array1<i64> = ar.rank::<_, Ix1>("success", s)?;
        Some(
            crate::dataset::zero_one_flags(&s.to_vec())
                .map_err(|e| ar.bad("success", e.to_string()))?,
        )
    } else {
        None
    };
    let episode_index = if ar.has("episode_index") {
        let i = read_integers(ar, "episode_index")?;
        let i: Array1<i64> = ar.rank::<_, Ix1>("episode_index", i)?;
        if i.len() != ends.len() {
            return Err(ar.bad(
                "episode_index",
                format!("has {} values for {} episodes", i.len(), ends.len()),
            ));
        }
        if let Some((e, v)) = i.iter().enumerate().find(|(_, v)| **v < 0) {
            return Err(ar.bad("episode_index", format!("has value {v} at episode {e}")));
        }
        // The sidecar keys frames by (episode_index, frame_index): a repeat
        // would give two episodes' frames one key.
        if let Some((e, first)) = crate::dataset::first_repeat(i.iter().copied()) {
            return Err(ar.bad(
                "episode_index",
                format!(
                    "repeats {} (episodes {first} and {e}); each episode needs its own index",
                    i[e]
                ),
            ));
        }
        Some(i.to_vec())
    } else {
        None
    };
    let provenance = if ar.has("provenance") {
        let bytes: ArrayD<u8> = first_type!(ar, "provenance", "uint8 (UTF-8 JSON)", u8 => |x| x)?;
        let text = String::from_utf8(bytes.iter().copied().collect())
            .map_err(|_| ar.bad("provenance", "is not UTF-8 text".into()))?;
        Some(text)
    } else {
        None
    };
    Ok(NpzFeatures {
        features,
        episode_ends: ends.to_vec(),
        success,
        episode_index,
        provenance,
    })
}

/// A file an archive is written to that, after its first write error,
/// takes every further write without complaint: the error has been
/// returned to the caller (whose temporary file is removed), and the zip
/// writer's drop, which finalises the archive once more, stays quiet
/// instead of printing its debug dump on stderr beside the one-line error.
pub(crate) struct QuietAfterError<W> {
    inner: W,
    failed: bool,
}

impl<W> QuietAfterError<W> {
    /// Wraps `inner`.
    pub(crate) fn new(inner: W) -> Self {
        Self {
            inner,
            failed: false,
        }
    }

    fn guard<T>(&mut self, result: std::io::Result<T>) -> std::io::Result<T> {
        self.failed |= result.is_err();
        result
    }
}

impl<W: std::io::Write> std::io::Write for QuietAfterError<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.failed {
            return Ok(buf.len());
        }
        let r = self.inner.write(buf);
        self.guard(r)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if self.failed {
            return Ok(());
        }
        let r = self.inner.flush();
        self.guard(r)
    }
}

/// Seeks go through after an error too (a full disk still seeks), so the
/// positions the zip writer reads stay those of the file.
impl<W: std::io::Seek> std::io::Seek for QuietAfterError<W> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(to)
    }
}

/// Writes a feature file `gsr weight` reads (atomically): `features`,
/// `episode_ends`, `success`, `episode_index` (the dataset's index of each
/// episode) and `provenance`, a uint8 array holding UTF-8 JSON that says
/// how the features were made (read it in numpy with
/// `bytes(np.load(path)["provenance"]).decode()`). The features keep their
/// element type (float32 from the encoders, float64 as the keys are read).
pub fn write_npz<A: ndarray_npy::WritableElement>(
    path: &Path,
    features: &Array2<A>,
    episode_ends: &[i64],
    success: &[bool],
    episode_index: &[i64],
    provenance: &str,
) -> Result<(), DataError> {
    gsr_atomic::write_atomically(path, |file| {
        let mut npz = ndarray_npy::NpzWriter::new(QuietAfterError::new(file));
        npz.add_array("features", features)?;
        npz.add_array("episode_ends", &Array1::from(episode_ends.to_vec()))?;
        npz.add_array("success", &Array1::from(success.to_vec()))?;
        npz.add_array("episode_index", &Array1::from(episode_index.to_vec()))?;
        npz.add_array("provenance", &Array1::from(provenance.as_bytes().to_vec()))?;
        npz.finish().map(|_| ())
    })
    .map_err(DataError::from)
}

#[cfg(test)]
mod quiet_tests {
    use super::*;
    use std::io::{Cursor, Write};

    /// A file that fills up after `room` bytes.
    struct Full {
        inner: Cursor<Vec<u8>>,
        room: usize,
    }

    impl Write for Full {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.inner.get_ref().len() + buf.len() > self.room {
                return Err(std::io::Error::other("no space left on device"));
            }
            self.inner.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl std::io::Seek for Full {
        fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(to)
        }
    }

    #[test]
    fn a_full_disk_is_one_error_and_a_quiet_drop() {
        let full = Full {
            inner: Cursor::new(Vec::new()),
            room: 100,
        };
        let mut npz = ndarray_npy::NpzWriter::new(QuietAfterError::new(full));
        let big = Array1::from(vec![0.0f64; 1000]);
        assert!(npz.add_array("features", &big).is_err());
        // What the zip writer's drop does next, finalising: no error to print.
        if let Err(e) = npz.finish() {
            panic!("{e:?}");
        }
    }
}
