//! The Zenoh link of a node or the aggregator, as their configs describe
//! it, turned into a Zenoh config (cargo feature `zenoh`).
//!
//! A Zenoh JSON5 config file (or Zenoh's defaults), then the mode, the
//! endpoints and multicast scouting, then free overrides (`key = JSON5
//! value`), so a deployment can start from a file with TLS and access
//! control and a test can pin loopback endpoints.

use std::collections::BTreeMap;
use std::path::PathBuf;

/// Where and how to join the Zenoh network: a config's `[zenoh]` section
/// (the aggregator's as is; the node's adds its publishing settings).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Link {
    /// A Zenoh JSON5 config file; Zenoh's defaults when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config: Option<PathBuf>,
    /// `peer`, `client` or `router`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    pub multicast_scouting: bool,
    pub overrides: BTreeMap<String, String>,
}

/// A value Zenoh refused, with the config key (`zenoh.…`) it came from.
#[derive(Debug, thiserror::Error)]
#[error("zenoh config: `{key}`: {message}")]
pub struct LinkError {
    pub key: String,
    pub message: String,
}

/// The Zenoh config of `link`.
pub fn zenoh_config(link: &Link) -> Result<zenoh::Config, LinkError> {
    let mut z = match &link.config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| LinkError {
            key: "zenoh.config".into(),
            message: format!("{}: {e}", p.display()),
        })?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String, from: &str| {
        z.insert_json5(key, &value).map_err(|e| LinkError {
            key: from.into(),
            message: format!("{key} = {value}: {e}"),
        })
    };
    if let Some(mode) = &link.mode {
        set("mode", format!("\"{mode}\""), "zenoh.mode")?;
    }
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    if !link.connect.is_empty() {
        set("connect/endpoints", list(&link.connect), "zenoh.connect")?;
    }
    if !link.listen.is_empty() {
        set("listen/endpoints", list(&link.listen), "zenoh.listen")?;
    }
    set(
        "scouting/multicast/enabled",
        link.multicast_scouting.to_string(),
        "zenoh.multicast_scouting",
    )?;
    for (k, v) in &link.overrides {
        set(k, v.clone(), &format!("zenoh.overrides.{k}"))?;
    }
    Ok(z)
}

/// Checks endpoints and mode the way Zenoh will need them; the error names
/// the key.
pub fn check_link(link: &Link) -> Result<(), LinkError> {
    if let Some(mode) = &link.mode {
        if !matches!(mode.as_str(), "peer" | "client" | "router") {
            return Err(LinkError {
                key: "zenoh.mode".into(),
                message: format!("\"{mode}\" is not peer, client or router"),
            });
        }
    }
    for (key, list) in [
        ("zenoh.connect", &link.connect),
        ("zenoh.listen", &link.listen),
    ] {
        if let Some(e) = list.iter().find(|e| !e.contains('/')) {
            return Err(LinkError {
                key: key.into(),
                message: format!("\"{e}\" is not a Zenoh endpoint like tcp/10.0.0.2:7447"),
            });
        }
    }
    Ok(())
}
