//! The aggregator's configuration (TOML). Unknown keys are errors; every
//! value is checked by [`AggregatorConfig::load`], whose error names the
//! file and the key. Relative paths are relative to the config file.
//! `deploy/aggregator.toml` is the commented template.

use std::path::{Path, PathBuf};

use deckwatch_proto::transport::{check_link, Link};
use serde::{Deserialize, Serialize};

use crate::align::AlignParams;
use crate::merge::MergeParams;
use crate::smooth::SmoothParams;

pub use deckwatch_proto::config::ConfigError;

/// `[aggregator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregatorSection {
    /// Bridge id: subscribes to `deckwatch/<bridge>/cam/*/tires`.
    pub bridge: String,
    /// Cameras to wait for from the start (others join when they report).
    #[serde(default)]
    pub cameras: Vec<String>,
    /// Output directory: `tires.csv` (fused long table), `passages.csv`.
    pub out: PathBuf,
    /// Also write every camera message received, as it came, to
    /// `<out>/messages.jsonl`, for `deckwatch-aggregator merge`: the merge
    /// run again offline (after a change to it, or to look into a run).
    #[serde(default)]
    pub record_messages: bool,
}

/// `[align]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignSection {
    /// How late (GPS time behind its own newest) a camera's message may be.
    pub lateness_s: f64,
    /// A camera silent this long (arrival time) no longer holds time back.
    pub down_after_s: f64,
}

impl Default for AlignSection {
    fn default() -> Self {
        let a = AlignParams::default();
        Self {
            lateness_s: a.lateness_ns as f64 * 1e-9,
            down_after_s: a.down_after_ns as f64 * 1e-9,
        }
    }
}

/// `[merge]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MergeSection {
    pub gate_m: f64,
    pub slot_gate_m: f64,
    /// Output period (s); the thesis's cameras ran at 30 fps.
    pub period_s: f64,
    /// A vehicle unseen this long has left the bridge.
    pub idle_s: f64,
    pub min_slot_hits: usize,
    /// A vehicle seen for less than this (s) is dropped as a false
    /// detection ([`MergeParams::min_passage_ns`]).
    pub min_passage_s: f64,
    /// The contact points' systematic error (1σ, m), added to every
    /// written σ ([`MergeParams::systematic_sigma_m`]).
    pub systematic_sigma_m: f64,
}

impl Default for MergeSection {
    fn default() -> Self {
        let m = MergeParams::default();
        Self {
            gate_m: m.gate_m,
            slot_gate_m: m.slot_gate_m,
            period_s: m.period_ns as f64 * 1e-9,
            idle_s: m.idle_ns as f64 * 1e-9,
            min_slot_hits: m.min_slot_hits,
            min_passage_s: m.min_passage_ns as f64 * 1e-9,
            systematic_sigma_m: m.systematic_sigma_m,
        }
    }
}

/// `[smooth]`: the RTS smoothing of each completed passage
/// ([`crate::smooth`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmoothSection {
    /// Off: the fused points are written as they are.
    pub enabled: bool,
    /// The vehicle smoothed as one rigid body (its tires at fixed places
    /// on it); off: each tire on its own.
    pub rigid: bool,
    /// White-acceleration spectral density (m²/s³).
    pub accel_psd: f64,
    /// Longer gaps in a tire's points are not bridged (s).
    pub max_gap_s: f64,
    /// Outlier gate on the innovation's squared Mahalanobis distance.
    pub gate_chi2: f64,
    /// This many outliers in a row restart the filter.
    pub reset_after: usize,
    /// 1σ of the initial velocity about the vehicle's mean (m/s).
    pub velocity_sigma_m_s: f64,
}

impl Default for SmoothSection {
    fn default() -> Self {
        let p = SmoothParams::default();
        Self {
            enabled: true,
            rigid: p.rigid,
            accel_psd: p.accel_psd,
            max_gap_s: p.max_gap_ns as f64 * 1e-9,
            gate_chi2: p.gate_chi2,
            reset_after: p.reset_after,
            velocity_sigma_m_s: p.velocity_sigma,
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSection {
    /// `auto`, `pretty` or `json`.
    pub format: String,
    pub level: String,
}

impl Default for LogSection {
    fn default() -> Self {
        Self {
            format: "auto".into(),
            level: "info".into(),
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregatorConfig {
    pub aggregator: AggregatorSection,
    #[serde(default)]
    pub align: AlignSection,
    #[serde(default)]
    pub merge: MergeSection,
    #[serde(default)]
    pub smooth: SmoothSection,
    #[serde(default)]
    pub zenoh: Link,
    #[serde(default)]
    pub log: LogSection,
    #[serde(skip)]
    pub source: PathBuf,
}

impl AggregatorConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = deckwatch_proto::config::read(path)?;
        Self::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut c: Self = deckwatch_proto::config::parse_toml(text, path)?;
        c.source = path.to_path_buf();
        let base = path.parent().unwrap_or(Path::new("."));
        if c.aggregator.out.is_relative() {
            c.aggregator.out = base.join(&c.aggregator.out);
        }
        if let Some(p) = c.zenoh.config.as_mut() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        c.validate()?;
        Ok(c)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| {
            Err(ConfigError {
                path: self.source.clone(),
                key: Some(key.into()),
                message,
            })
        };
        let path = &self.source;
        deckwatch_proto::config::check_id(path, "aggregator.bridge", &self.aggregator.bridge)?;
        for c in &self.aggregator.cameras {
            deckwatch_proto::config::check_id(path, "aggregator.cameras", c)?;
        }
        for (key, v) in [
            ("align.lateness_s", self.align.lateness_s),
            ("align.down_after_s", self.align.down_after_s),
            ("merge.gate_m", self.merge.gate_m),
            ("merge.slot_gate_m", self.merge.slot_gate_m),
            ("merge.period_s", self.merge.period_s),
            ("merge.idle_s", self.merge.idle_s),
            ("merge.min_passage_s", self.merge.min_passage_s),
            ("merge.systematic_sigma_m", self.merge.systematic_sigma_m),
            ("smooth.accel_psd", self.smooth.accel_psd),
            ("smooth.max_gap_s", self.smooth.max_gap_s),
            ("smooth.gate_chi2", self.smooth.gate_chi2),
            ("smooth.velocity_sigma_m_s", self.smooth.velocity_sigma_m_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("{v} is not a non-negative number"));
            }
        }
        if self.merge.period_s < 1e-3 {
            return bad(
                "merge.period_s",
                format!("{} s is too short", self.merge.period_s),
            );
        }
        if let Some(p) = &self.zenoh.config {
            if !p.is_file() {
                return bad("zenoh.config", format!("{} does not exist", p.display()));
            }
        }
        check_link(&self.zenoh).map_err(|e| ConfigError {
            path: self.source.clone(),
            key: Some(e.key),
            message: e.message,
        })
    }

    pub fn align_params(&self) -> AlignParams {
        AlignParams {
            expected: self.aggregator.cameras.clone(),
            lateness_ns: (self.align.lateness_s * 1e9) as i64,
            down_after_ns: (self.align.down_after_s * 1e9) as i64,
        }
    }

    pub fn merge_params(&self) -> MergeParams {
        MergeParams {
            gate_m: self.merge.gate_m,
            slot_gate_m: self.merge.slot_gate_m,
            period_ns: (self.merge.period_s * 1e9).round() as i64,
            idle_ns: (self.merge.idle_s * 1e9) as i64,
            min_slot_hits: self.merge.min_slot_hits,
            min_passage_ns: (self.merge.min_passage_s * 1e9) as i64,
            systematic_sigma_m: self.merge.systematic_sigma_m,
        }
    }

    /// The smoothing's settings; `None` with `smooth.enabled` off.
    pub fn smooth_params(&self) -> Option<SmoothParams> {
        self.smooth.enabled.then(|| SmoothParams {
            accel_psd: self.smooth.accel_psd,
            max_gap_ns: (self.smooth.max_gap_s * 1e9) as i64,
            gate_chi2: self.smooth.gate_chi2,
            reset_after: self.smooth.reset_after.max(1),
            velocity_sigma: self.smooth.velocity_sigma_m_s,
            rigid: self.smooth.rigid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deploy_template_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/aggregator.toml");
        let text = std::fs::read_to_string(&path).expect("template");
        let c = AggregatorConfig::from_toml(&text, &path).expect("valid");
        assert_eq!(c.merge_params(), MergeParams::default());
        assert_eq!(c.aggregator.cameras.len(), 4);
    }

    #[test]
    fn defaults_paths_and_errors() {
        let p = Path::new("/etc/deckwatch/aggregator.toml");
        let c = AggregatorConfig::from_toml("[aggregator]\nbridge = \"b1\"\nout = \"out\"\n", p)
            .expect("valid");
        assert_eq!(c.aggregator.out, Path::new("/etc/deckwatch/out"));
        assert_eq!(c.merge_params(), MergeParams::default());
        let e = AggregatorConfig::from_toml(
            "[aggregator]\nbridge = \"b1\"\nout = \"o\"\n[merge]\ngate_m = nan\n",
            p,
        )
        .expect_err("nan");
        assert_eq!(e.key.as_deref(), Some("merge.gate_m"));
        let e =
            AggregatorConfig::from_toml("[aggregator]\nbridge = \"b1\"\nout = \"o\"\nfoo = 1\n", p)
                .expect_err("unknown key");
        assert!(e.to_string().contains("foo"), "{e}");
    }
}
