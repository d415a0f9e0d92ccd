//! TensorFlow's `tf.train.Example` messages (`example.proto`, `feature.proto`),
//! declared for prost: a map from feature name to a list of bytes, floats or
//! 64-bit integers.

use std::collections::HashMap;

/// `tf.train.Example`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    /// The named features.
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `tf.train.Features`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    /// Feature name to value list.
    #[prost(map = "string, message", tag = "1")]
    pub feature: HashMap<String, Feature>,
}

/// `tf.train.Feature`: one of three list kinds.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    /// The list.
    #[prost(oneof = "Kind", tags = "1, 2, 3")]
    pub kind: Option<Kind>,
}

/// The list kinds of a [`Feature`].
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Kind {
    /// `BytesList`: strings and encoded images.
    #[prost(message, tag = "1")]
    Bytes(BytesList),
    /// `FloatList`: float32 values.
    #[prost(message, tag = "2")]
    Float(FloatList),
    /// `Int64List`: integers and booleans.
    #[prost(message, tag = "3")]
    Int64(Int64List),
}

/// `tf.train.BytesList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    /// The values.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `tf.train.FloatList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    /// The values.
    #[prost(float, repeated, tag = "1")]
    pub value: Vec<f32>,
}

/// `tf.train.Int64List`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    /// The values.
    #[prost(int64, repeated, tag = "1")]
    pub value: Vec<i64>,
}

impl Feature {
    /// Number of values in the list.
    pub fn len(&self) -> usize {
        match &self.kind {
            Some(Kind::Bytes(b)) => b.value.len(),
            Some(Kind::Float(f)) => f.value.len(),
            Some(Kind::Int64(i)) => i.value.len(),
            None => 0,
        }
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values, for byte lists.
    pub fn bytes(&self) -> Option<&[Vec<u8>]> {
        match &self.kind {
            Some(Kind::Bytes(b)) => Some(&b.value),
            _ => None,
        }
    }

    /// The values as f64, for numeric lists.
    pub fn numbers(&self) -> Option<Vec<f64>> {
        match &self.kind {
            Some(Kind::Float(f)) => Some(f.value.iter().map(|&v| f64::from(v)).collect()),
            Some(Kind::Int64(i)) => Some(i.value.iter().map(|&v| v as f64).collect()),
            _ => None,
        }
    }
}
