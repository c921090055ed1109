//! What the programs' own config files (node, aggregator) share: the error
//! that names the file and the key, TOML parsing whose error is one line
//! with its position, and the id rule of Zenoh key parts.

use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration problem, naming the file and the key.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub path: PathBuf,
    /// The key (`section.field`), when the problem is one value.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.key {
            Some(k) => write!(f, "{}: `{k}`: {}", self.path.display(), self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for ConfigError {}

impl ConfigError {
    pub fn key(path: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            key: Some(key.into()),
            message: message.into(),
        }
    }
}

/// Reads a config file's text.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError {
        path: path.to_path_buf(),
        key: None,
        message: format!("cannot read: {e}"),
    })
}

/// Parses TOML text read from `path`; the error is one line: "line L,
/// column C: what" (the parser's own text spans several).
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let at = e.span().map(|s| {
            let before = &text[..s.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {col}: ")
        });
        ConfigError {
            path: path.to_path_buf(),
            key: None,
            message: format!("{}{}", at.unwrap_or_default(), e.message().trim_end()),
        }
    })
}

/// Whether `id` may be part of a Zenoh key: 1–64 of A–Z, a–z, 0–9, `_`, `-`.
pub fn is_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// [`is_id`] as a config check of `key`.
pub fn check_id(path: &Path, key: &str, id: &str) -> Result<(), ConfigError> {
    if is_id(id) {
        Ok(())
    } else {
        Err(ConfigError::key(
            path,
            key,
            format!("\"{id}\" must be 1–64 characters of A–Z, a–z, 0–9, '_' or '-' (it is part of Zenoh key expressions)"),
        ))
    }
}

/// Serde adapter for a duration kept in nanoseconds (`i64`) and written in
/// a config file in seconds (a non-negative number), rounded to the
/// nearest nanosecond: `#[serde(rename = "idle_s", with =
/// "deckwatch_proto::config::seconds")] idle_ns: i64`.
pub mod seconds {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(ns: &i64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(*ns as f64 * 1e-9)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<i64, D::Error> {
        let s = f64::deserialize(d)?;
        // 9.2e9 s is where i64 nanoseconds end (292 years).
        if !(s.is_finite() && (0.0..9.2e9).contains(&s)) {
            return Err(serde::de::Error::custom(format!(
                "{s} is not a duration in seconds (a non-negative number)"
            )));
        }
        Ok((s * 1e9).round() as i64)
    }
}
