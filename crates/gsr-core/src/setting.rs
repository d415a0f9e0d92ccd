//! A parameter given as a number or left to gsr to choose from the data
//! (`auto`): alpha ([`crate::alpha`]) and beta2 ([`crate::beta2`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A parameter's setting: a value, or chosen from the data by the rule its
/// module documents. Written as the number or the word `auto` on the
/// command line, in job files and in results files.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    /// This value (finite, `>= 0`).
    Value(f64),
    /// Chosen from the data.
    Auto,
}

impl Setting {
    /// The value, when one was given.
    pub fn value(self) -> Option<f64> {
        match self {
            Setting::Value(a) => Some(a),
            Setting::Auto => None,
        }
    }
}

impl From<f64> for Setting {
    fn from(a: f64) -> Self {
        Setting::Value(a)
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Setting::Value(a) => write!(f, "{a}"),
            Setting::Auto => f.write_str("auto"),
        }
    }
}

impl FromStr for Setting {
    type Err = String;

    /// `auto`, or a number.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("auto") {
            return Ok(Setting::Auto);
        }
        s.trim()
            .parse::<f64>()
            .map(Setting::Value)
            .map_err(|_| format!("{s:?} is neither a number nor \"auto\""))
    }
}

impl Serialize for Setting {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Setting::Value(a) => serializer.serialize_f64(*a),
            Setting::Auto => serializer.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for Setting {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Stored {
            Number(f64),
            Word(String),
        }
        match Stored::deserialize(deserializer)? {
            Stored::Number(a) => Ok(Setting::Value(a)),
            Stored::Word(w) => w.parse().map_err(serde::de::Error::custom),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_reads_and_writes_numbers_and_auto() {
        assert_eq!("auto".parse::<Setting>(), Ok(Setting::Auto));
        assert_eq!(" AUTO ".parse::<Setting>(), Ok(Setting::Auto));
        assert_eq!("0.75".parse::<Setting>(), Ok(Setting::Value(0.75)));
        assert!("fast".parse::<Setting>().unwrap_err().contains("\"fast\""));
        assert_eq!(serde_json::to_string(&Setting::Auto).unwrap(), "\"auto\"");
        assert_eq!(serde_json::to_string(&Setting::Value(1.5)).unwrap(), "1.5");
        assert_eq!(
            serde_json::from_str::<Setting>("1").unwrap(),
            Setting::Value(1.0)
        );
        assert_eq!(
            serde_json::from_str::<Setting>("\"auto\"").unwrap(),
            Setting::Auto
        );
        assert!(serde_json::from_str::<Setting>("\"x\"").is_err());
        assert_eq!(Setting::Auto.to_string(), "auto");
        assert_eq!(Setting::Value(0.5).to_string(), "0.5");
    }
}
