//! Low-dim feature matrices from a dataset: selected keys concatenated per
//! frame, quaternion signs made consistent, columns normalised.

use std::path::Path;

use ndarray::{Array2, Axis};

use crate::dataset::{DatasetSource, KeyInfo};
use crate::error::DataError;

/// Per-column normalisation of the concatenated features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureNorm {
    /// `(x - mean) / std` per column (the default). Low-dim keys mix units
    /// (metres, radians, gripper widths, object poses), and plain Euclidean
    /// distance would follow whichever key has the widest range; z-scoring
    /// gives every column the same say, like robomimic's observation
    /// normalisation.
    #[default]
    Zscore,
    /// `(x - min) / (max - min)` per column, into [0, 1].
    Minmax,
    /// Values as stored.
    None,
}

impl FeatureNorm {
    /// Every normalisation, in the order of their names.
    pub const ALL: [FeatureNorm; 3] = [FeatureNorm::Zscore, FeatureNorm::Minmax, FeatureNorm::None];

    /// The name used on the command line, in Python and in saved files.
    pub fn name(self) -> &'static str {
        match self {
            FeatureNorm::Zscore => "zscore",
            FeatureNorm::Minmax => "minmax",
            FeatureNorm::None => "none",
        }
    }
}

impl std::str::FromStr for FeatureNorm {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|n| n.name() == s)
            .ok_or_else(|| format!("'{s}' is not zscore, minmax or none"))
    }
}

/// How to build features from a dataset.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeatureOptions {
    /// Keys to concatenate, in this order (default: every non-image key).
    pub obs_keys: Option<Vec<String>>,
    /// Column normalisation.
    pub norm: FeatureNorm,
    /// Leave quaternion keys (names ending in `quat`) as stored instead of
    /// flipping them into one hemisphere.
    pub keep_quat_sign: bool,
    /// Normalise with these statistics instead of the selected episodes'
    /// own (`norm` is then theirs): an updated search keeps the units its
    /// saved episodes were weighted in.
    pub scaling: Option<ColumnScaling>,
}

/// The statistics of a column normalisation: column `j` became
/// `(x - shift[j]) / scale[j]`, and 0 where `scale[j]` is 0 (a constant
/// column). Kept so data added later can be put in the same units.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnScaling {
    /// The normalisation the statistics are of (never [`FeatureNorm::None`]).
    pub norm: FeatureNorm,
    /// Subtracted from each column.
    pub shift: Vec<f64>,
    /// Each column is divided by it.
    pub scale: Vec<f64>,
}

impl ColumnScaling {
    /// The statistics `norm` takes from the columns of `x` (`None` for
    /// [`FeatureNorm::None`] or no rows).
    pub fn of(x: &Array2<f64>, norm: FeatureNorm) -> Option<Self> {
        if norm == FeatureNorm::None || x.nrows() == 0 {
            return None;
        }
        let (shift, scale) = x
            .axis_iter(Axis(1))
            .map(|col| match norm {
                FeatureNorm::Zscore => {
                    let mean = col.mean().unwrap_or(0.0);
                    let std = col
                        .mapv(|v| (v - mean) * (v - mean))
                        .mean()
                        .unwrap_or(0.0)
                        .sqrt();
                    (mean, std)
                }
                FeatureNorm::Minmax => {
                    let lo = col.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    (lo, hi - lo)
                }
                FeatureNorm::None => unreachable!("returned above"),
            })
            .unzip();
        Some(Self { norm, shift, scale })
    }

    /// Normalises every column of `x` in place (as many columns as the
    /// statistics; the caller checks).
    pub fn apply(&self, x: &mut Array2<f64>) {
        for ((mut col, &shift), &scale) in
            x.axis_iter_mut(Axis(1)).zip(&self.shift).zip(&self.scale)
        {
            if scale > 0.0 {
                col.mapv_inplace(|v| (v - shift) / scale);
            } else {
                col.fill(0.0);
            }
        }
    }
}

/// A feature matrix for GSR, with the episode layout of the selected episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct BuiltFeatures {
    /// `frames x D`, frames of the selected episodes in order.
    pub features: Array2<f64>,
    /// Cumulative episode ends.
    pub episode_ends: Vec<i64>,
    /// Success per selected episode where the dataset records it (`None` if
    /// no episode does; episodes without a flag count as successful).
    pub success: Option<Vec<bool>>,
    /// The keys used, with their column widths, in column order.
    pub keys: Vec<(String, usize)>,
    /// Quaternion keys whose signs were canonicalised.
    pub quat_keys: Vec<String>,
    /// The statistics the columns were normalised with (`None`: as stored).
    pub scaling: Option<ColumnScaling>,
}

/// Picks the keys to use: the requested ones (checked) or every non-image key.
pub fn select_keys(
    path: &Path,
    available: &[KeyInfo],
    requested: Option<&[String]>,
) -> Result<Vec<KeyInfo>, DataError> {
    let names = || {
        available
            .iter()
            .map(|k| k.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen: Vec<KeyInfo> = match requested {
        None => available
            .iter()
            .filter(|k| !k.is_image())
            .cloned()
            .collect(),
        Some(req) => req
            .iter()
            .map(|name| {
                available
                    .iter()
                    .find(|k| &k.name == name)
                    .cloned()
                    .ok_or_else(|| DataError::Selection {
                        path: path.to_path_buf(),
                        problem: format!("no observation key '{name}' (available: {})", names()),
                    })
            })
            .collect::<Result<_, _>>()?,
    };
    if let Some(img) = chosen.iter().find(|k| k.is_image()) {
        return Err(DataError::Selection {
            path: path.to_path_buf(),
            problem: format!(
                "key '{}' holds camera images (shape {:?} per frame); image encoders are not \
                 supported yet, choose low-dim keys with --obs-keys",
                img.name, img.frame_shape
            ),
        });
    }
    if chosen.is_empty() {
        return Err(DataError::Selection {
            path: path.to_path_buf(),
            problem: format!(
                "no low-dim observation keys to use (available: {})",
                names()
            ),
        });
    }
    Ok(chosen)
}

/// Whether `key` holds unit quaternions (name ends in `quat`, 4 values).
fn is_quat(key: &KeyInfo) -> bool {
    key.name.ends_with("quat") && key.width() == 4
}

/// Flips each row `q` of a quaternion block to `-q` where it points away from
/// `reference`, so that `q` and `-q` (the same rotation) get the same features.
fn canonicalise_quats(block: &mut ndarray::ArrayViewMut2<'_, f64>, reference: [f64; 4]) {
    for mut q in block.rows_mut() {
        let dot: f64 = q.iter().zip(reference).map(|(a, b)| a * b).sum();
        if dot < 0.0 {
            q.mapv_inplace(|x| -x);
        }
    }
}

/// Builds the feature matrix of the episodes `episodes` (indices into
/// `source.episodes()`), reading only the selected keys.
///
/// Quaternions: robosuite demos flip the sign of object quaternions between
/// episodes. Each quaternion key is flipped row by row into the hemisphere of
/// its first stored value (after making that value's largest component
/// positive), unless `keep_quat_sign` is set.
pub fn build_features(
    source: &dyn DatasetSource,
    episodes: &[usize],
    options: &FeatureOptions,
) -> Result<BuiltFeatures, DataError> {
    let path = source.path();
    let keys = select_keys(path, source.obs_keys(), options.obs_keys.as_deref())?;
    let width = keys.iter().fold(0usize, |a, k| a.saturating_add(k.width()));
    let infos = source.episodes();
    let frames: usize = episodes.iter().map(|&e| infos[e].frames).sum();
    crate::memory::check_fits(path, "features", &[frames, width], 8)?;
    let mut features = Array2::<f64>::zeros((frames, width));
    let mut row = 0;
    let mut episode_ends = Vec::with_capacity(episodes.len());
    let mut references: Vec<Option<[f64; 4]>> = vec![None; keys.len()];
    for &e in episodes {
        let n = infos[e].frames;
        if n == 0 {
            return Err(DataError::Malformed {
                path: path.to_path_buf(),
                problem: format!("episode {} has no frames", infos[e].name),
            });
        }
        let mut col = 0;
        for (k, key) in keys.iter().enumerate() {
            let block = source.read_obs(&key.name, e)?;
            let w = key.width();
            if block.dim() != (n, w) {
                return Err(DataError::BadArray {
                    path: path.to_path_buf(),
                    key: format!("{} of {}", key.name, infos[e].name),
                    problem: format!(
                        "has shape {:?}, expected {n} frames x {w} values (as the key's other episodes)",
                        block.dim()
                    ),
                });
            }
            if let Some((t, v)) = block
                .outer_iter()
                .enumerate()
                .find_map(|(t, r)| r.iter().find(|v| !v.is_finite()).map(|&v| (t, v)))
            {
                return Err(DataError::BadArray {
                    path: path.to_path_buf(),
                    key: format!("{} of {}", key.name, infos[e].name),
                    problem: format!("frame {t} holds {v} (every value must be finite)"),
                });
            }
            let mut dst = features.slice_mut(ndarray::s![row..row + n, col..col + w]);
            dst.assign(&block);
            if is_quat(key) && !options.keep_quat_sign {
                let reference = *references[k].get_or_insert_with(|| {
                    let first: Vec<f64> = block.row(0).to_vec();
                    let big = first
                        .iter()
                        .copied()
                        .fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
                    let s = if big < 0.0 { -1.0 } else { 1.0 };
                    [first[0] * s, first[1] * s, first[2] * s, first[3] * s]
                });
                canonicalise_quats(&mut dst, reference);
            }
            col += w;
        }
        row += n;
        episode_ends.push(row as i64);
    }
    let scaling = match &options.scaling {
        Some(given) if given.shift.len() != features.ncols() => {
            return Err(DataError::Selection {
                path: source.path().to_path_buf(),
                problem: format!(
                    "the saved feature statistics have {} columns, these features {}",
                    given.shift.len(),
                    features.ncols()
                ),
            });
        }
        Some(given) => Some(given.clone()),
        None => ColumnScaling::of(&features, options.norm),
    };
    if let Some(s) = &scaling {
        s.apply(&mut features);
    }
    let flags: Vec<Option<bool>> = episodes.iter().map(|&e| infos[e].success).collect();
    let success = flags
        .iter()
        .any(Option::is_some)
        .then(|| flags.iter().map(|s| s.unwrap_or(true)).collect());
    Ok(BuiltFeatures {
        features,
        episode_ends,
        success,
        quat_keys: if options.keep_quat_sign {
            Vec::new()
        } else {
            keys.iter()
                .filter(|k| is_quat(k))
                .map(|k| k.name.clone())
                .collect()
        },
        keys: keys.iter().map(|k| (k.name.clone(), k.width())).collect(),
        scaling,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zscore_and_minmax_columns() {
        let mut x = ndarray::arr2(&[[1.0, 5.0], [3.0, 5.0]]);
        ColumnScaling::of(&x, FeatureNorm::Zscore)
            .unwrap()
            .apply(&mut x);
        assert_eq!(x, ndarray::arr2(&[[-1.0, 0.0], [1.0, 0.0]]));
        let mut y = ndarray::arr2(&[[1.0], [3.0], [2.0]]);
        ColumnScaling::of(&y, FeatureNorm::Minmax)
            .unwrap()
            .apply(&mut y);
        assert_eq!(y, ndarray::arr2(&[[0.0], [1.0], [0.5]]));
    }

    #[test]
    fn quaternions_flip_into_one_hemisphere() {
        let mut q = ndarray::arr2(&[[0.0, 0.0, 0.6, 0.8], [0.0, 0.0, -0.6, -0.8]]);
        canonicalise_quats(&mut q.view_mut(), [0.0, 0.0, 0.6, 0.8]);
        assert_eq!(q.row(0), q.row(1));
    }
}
