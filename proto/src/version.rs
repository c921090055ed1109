//! `"MAJOR.MINOR"` format versions.

use std::fmt;
use std::path::Path;

use crate::ProtoError;

/// A format version. Readers accept every minor of the major they know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Version {
    pub major: u32,
    pub minor: u32,
}

impl Version {
    pub const fn new(major: u32, minor: u32) -> Self {
        Self { major, minor }
    }

    /// Parses `"1.0"`; `None` if it is not two dot-separated integers.
    pub fn parse(s: &str) -> Option<Self> {
        let (a, b) = s.trim().split_once('.')?;
        Some(Self {
            major: a.parse().ok()?,
            minor: b.parse().ok()?,
        })
    }

    /// Checks a file's `format` and `version` fields against what this build
    /// reads.
    pub(crate) fn check(
        path: &Path,
        expected_format: &str,
        format: &str,
        version: &str,
        supported: Version,
    ) -> Result<Version, ProtoError> {
        if format != expected_format {
            return Err(ProtoError::invalid(
                path,
                "format",
                format!("expected \"{expected_format}\", found \"{format}\""),
            ));
        }
        let found = Self::parse(version).ok_or_else(|| {
            ProtoError::invalid(
                path,
                "version",
                format!("expected \"MAJOR.MINOR\", found \"{version}\""),
            )
        })?;
        if found.major != supported.major {
            return Err(ProtoError::Version {
                path: path.to_path_buf(),
                format: format.to_string(),
                found: found.to_string(),
                supported: format!("{}.x", supported.major),
            });
        }
        Ok(found)
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(Version::parse("1.2"), Some(Version::new(1, 2)));
        assert_eq!(Version::parse(" 10.0 "), Some(Version::new(10, 0)));
        assert_eq!(Version::parse("1"), None);
        assert_eq!(Version::parse("a.b"), None);
    }

    #[test]
    fn other_major_is_a_version_error() {
        let p = Path::new("x.toml");
        let e = Version::check(p, "f", "f", "2.0", Version::new(1, 0)).unwrap_err();
        assert!(matches!(e, ProtoError::Version { .. }), "{e}");
        assert!(Version::check(p, "f", "f", "1.7", Version::new(1, 0)).is_ok());
        let e = Version::check(p, "f", "g", "1.0", Version::new(1, 0)).unwrap_err();
        assert_eq!(e.field(), Some("format"));
    }
}
