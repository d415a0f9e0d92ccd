//! How named observation arrays become one policy input row.
//!
//! A policy is trained on the observation keys it was given, concatenated in
//! one order; at inference the same keys must arrive with the same widths.
//! [`ObsLayout`] records that order and checks every observation it
//! assembles, in Rust rollouts and in the Python module alike, so a
//! checkpoint never sees inputs built differently from its training data.

use serde::{Deserialize, Serialize};

/// One observation key and its width (values per step, flattened).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyWidth {
    /// The key.
    pub name: String,
    /// Values per step.
    pub width: usize,
}

/// Observation keys with their widths, in concatenation order.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ObsLayout {
    /// The keys, in order.
    pub keys: Vec<KeyWidth>,
}

/// A camera a policy sees: its image key and the size of its frames.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageKey {
    /// The image key (`agentview_image`, `observation.images.top`).
    pub name: String,
    /// Rows of a frame.
    pub height: usize,
    /// Columns of a frame.
    pub width: usize,
    /// Values per pixel.
    pub channels: usize,
}

impl ImageKey {
    /// Checks a frame of this key: its size must be the training frames'.
    pub fn check(&self, image: &crate::Image) -> Result<(), LayoutError> {
        let expected = (self.height, self.width, self.channels);
        let got = (image.height, image.width, image.channels);
        if got != expected || image.pixels.len() != image.height * image.width * image.channels {
            return Err(LayoutError::ImageSize {
                key: self.name.clone(),
                expected: format!("{}x{}x{}", self.height, self.width, self.channels),
                got: if image.pixels.len() == image.height * image.width * image.channels {
                    format!("{}x{}x{}", image.height, image.width, image.channels)
                } else {
                    format!(
                        "{}x{}x{} with {} values",
                        image.height,
                        image.width,
                        image.channels,
                        image.pixels.len()
                    )
                },
            });
        }
        Ok(())
    }

    /// The frame of this key in `obs`, checked.
    pub fn frame<'a>(&self, obs: &'a crate::Observation) -> Result<&'a crate::Image, LayoutError> {
        let image = obs
            .try_image(&self.name)
            .ok_or_else(|| LayoutError::MissingImage {
                key: self.name.clone(),
                got: obs
                    .images
                    .iter()
                    .map(|(k, _)| k.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        self.check(image)?;
        Ok(image)
    }
}

/// An observation that does not fit a layout.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// A key the layout needs is absent.
    #[error(
        "observation has no key '{key}' (the policy needs {needed}; the observation has {got})"
    )]
    MissingKey {
        /// The absent key.
        key: String,
        /// Every key the layout needs.
        needed: String,
        /// The keys the observation has.
        got: String,
    },
    /// A key has the wrong number of values.
    #[error("observation '{key}' has {got} values, the policy was trained on {expected}")]
    Width {
        /// The key.
        key: String,
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A flat observation has the wrong total width.
    #[error("observation has {got} values, the policy takes {expected} ({keys})")]
    Total {
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
        /// The keys and widths, in order.
        keys: String,
    },
    /// A camera frame the policy sees is absent.
    #[error("observation has no image '{key}' (images given: {got})")]
    MissingImage {
        /// The absent image key.
        key: String,
        /// The image keys the observation has.
        got: String,
    },
    /// A camera frame has another size than the training frames.
    #[error(
        "image '{key}' is {got}, the policy was trained on {expected} (height x width x channels)"
    )]
    ImageSize {
        /// The image key.
        key: String,
        /// The training frames' size.
        expected: String,
        /// The given frame's size.
        got: String,
    },
    /// A value is NaN or infinite.
    #[error("observation '{key}' value {index} is not finite ({value})")]
    NotFinite {
        /// The key (or `flat` for a flat observation).
        key: String,
        /// Position within the key.
        index: usize,
        /// The value.
        value: f32,
    },
}

impl ObsLayout {
    /// A layout of `(name, width)` pairs.
    pub fn new(keys: impl IntoIterator<Item = (String, usize)>) -> Self {
        Self {
            keys: keys
                .into_iter()
                .map(|(name, width)| KeyWidth { name, width })
                .collect(),
        }
    }

    /// The layout of every key of `obs`, in its order.
    pub fn of(obs: &crate::Observation) -> Self {
        Self::new(obs.keys.iter().map(|(k, v)| (k.to_string(), v.len())))
    }

    /// Width of an assembled row.
    pub fn width(&self) -> usize {
        self.keys.iter().map(|k| k.width).sum()
    }

    /// The key names, in order.
    pub fn names(&self) -> Vec<String> {
        self.keys.iter().map(|k| k.name.clone()).collect()
    }

    /// `name[width], ...`, for messages.
    pub fn describe(&self) -> String {
        self.keys
            .iter()
            .map(|k| format!("{}[{}]", k.name, k.width))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// One input row from named values: `get` returns a key's flattened
    /// values (or `None` if absent); each is checked for width and finiteness.
    pub fn assemble<'a, I>(
        &self,
        mut get: impl FnMut(&str) -> Option<I>,
        available: impl Fn() -> Vec<String>,
    ) -> Result<Vec<f32>, LayoutError>
    where
        I: IntoIterator<Item = &'a f32>,
    {
        let mut row = Vec::with_capacity(self.width());
        for key in &self.keys {
            let values = get(&key.name).ok_or_else(|| LayoutError::MissingKey {
                key: key.name.clone(),
                needed: self.describe(),
                got: available().join(", "),
            })?;
            let start = row.len();
            row.extend(values);
            let got = row.len() - start;
            if got != key.width {
                return Err(LayoutError::Width {
                    key: key.name.clone(),
                    expected: key.width,
                    got,
                });
            }
            check_finite(&key.name, &row[start..])?;
        }
        Ok(row)
    }

    /// One input row from a task's observation (see [`ObsLayout::assemble`]).
    pub fn assemble_obs(&self, obs: &crate::Observation) -> Result<Vec<f32>, LayoutError> {
        self.assemble(
            |k| obs.try_get(k),
            || obs.keys.iter().map(|(k, _)| k.to_string()).collect(),
        )
    }

    /// Checks an already concatenated row.
    pub fn check_flat(&self, row: &[f32]) -> Result<(), LayoutError> {
        if row.len() != self.width() {
            return Err(LayoutError::Total {
                expected: self.width(),
                got: row.len(),
                keys: self.describe(),
            });
        }
        check_finite("flat", row)
    }
}

fn check_finite(key: &str, values: &[f32]) -> Result<(), LayoutError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(LayoutError::NotFinite {
            key: key.to_string(),
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Observation;

    fn obs() -> Observation {
        Observation {
            images: Vec::new(),
            keys: vec![("pos", vec![1.0, 2.0]), ("grip", vec![3.0])],
        }
    }

    #[test]
    fn assembles_in_layout_order_and_names_what_is_wrong() {
        let layout = ObsLayout::new([("grip".to_string(), 1), ("pos".to_string(), 2)]);
        assert_eq!(layout.assemble_obs(&obs()).unwrap(), vec![3.0, 1.0, 2.0]);
        assert_eq!(layout.width(), 3);
        let missing = ObsLayout::new([("vel".to_string(), 2)]);
        let err = missing.assemble_obs(&obs()).unwrap_err().to_string();
        assert!(err.contains("'vel'") && err.contains("pos, grip"), "{err}");
        let wide = ObsLayout::new([("pos".to_string(), 3)]);
        assert_eq!(
            wide.assemble_obs(&obs()),
            Err(LayoutError::Width {
                key: "pos".into(),
                expected: 3,
                got: 2
            })
        );
        let mut bad = obs();
        bad.keys[1].1[0] = f32::NAN;
        assert!(matches!(
            layout.assemble_obs(&bad),
            Err(LayoutError::NotFinite { index: 0, .. })
        ));
        assert!(layout.check_flat(&[1.0, 2.0]).is_err());
        assert!(layout.check_flat(&[1.0, 2.0, 3.0]).is_ok());
        assert_eq!(ObsLayout::of(&obs()).describe(), "pos[2], grip[1]");
    }

    #[test]
    fn serialises_as_a_list() {
        let layout = ObsLayout::new([("pos".to_string(), 2)]);
        let text = serde_json::to_string(&layout).unwrap();
        assert_eq!(text, r#"[{"name":"pos","width":2}]"#);
        assert_eq!(serde_json::from_str::<ObsLayout>(&text).unwrap(), layout);
    }
}
