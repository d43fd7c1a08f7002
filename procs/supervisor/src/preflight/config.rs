//! `[preflight]`: the bounds of the checks, read from the launch file and checked.

use perch_common::{ConfigError, PipelineFile};
use perch_ipc::MocapFacts;
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::PathBuf;

/// `[preflight]`: the bounds of the checks. Every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreflightConfig {
    /// Motive's command address `HOST:PORT`; "" = the one mocap publishes on `mocap/facts`
    /// (its `[mocap] server`:`command_port`).
    pub natnet_server: String,
    /// How long the check watches the pipeline, s.
    pub seconds: f64,
    /// Mocap frames per second below which the rate fails.
    pub min_rate_hz: f64,
    /// Mean marker error above which a body warns (fails above twice this), mm.
    pub marker_error_max_mm: f64,
    /// A resting vehicle's rigid-body origin is at most this far above the floor, m.
    pub rest_height_max_m: f64,
    /// The floor, NED D (m).
    pub floor_d: f64,
    /// A resting vehicle tilts less than this, degrees.
    pub tilt_max_deg: f64,
    /// LOCAL_POSITION_NED within this of mocap, m.
    pub vision_tolerance_m: f64,
    /// TIMESYNC round trip above which the link warns, ms.
    pub rtt_warn_ms: f64,
    /// EKF2_EV_DELAY within this of the measured vision delay, ms.
    pub ev_delay_tolerance_ms: f64,
    /// Geometry: z_r of the resting follower within this of the configured contact, m.
    pub geometry_tolerance_m: f64,
}

impl Default for PreflightConfig {
    fn default() -> Self {
        Self {
            natnet_server: String::new(),
            seconds: 4.0,
            min_rate_hz: 80.0,
            marker_error_max_mm: 1.0,
            rest_height_max_m: 0.6,
            floor_d: 0.0,
            tilt_max_deg: 10.0,
            vision_tolerance_m: 0.05,
            rtt_warn_ms: 30.0,
            ev_delay_tolerance_ms: 20.0,
            geometry_tolerance_m: 0.02,
        }
    }
}

/// `[preflight]` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PreflightConfigError {
    /// The file or the section's shape (unknown keys, wrong types).
    #[error(transparent)]
    File(#[from] ConfigError),
    /// A key has a value that is not allowed.
    #[error("{}: [preflight] {key}: {why}", path.display())]
    Key {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What it must be.
        why: &'static str,
    },
    /// `natnet_server` is not an address.
    #[error("{}: [preflight] natnet_server: `{value}`: {cause}", path.display())]
    Server {
        /// The file.
        path: PathBuf,
        /// The value found.
        value: String,
        /// Why it does not parse.
        cause: std::net::AddrParseError,
    },
}

impl PreflightConfig {
    /// Reads and checks `[preflight]` (an absent section gives the defaults).
    pub fn from_file(file: &PipelineFile) -> Result<Self, PreflightConfigError> {
        let cfg: PreflightConfig = file.section_or_default("preflight")?;
        let bad = |key: &'static str, why: &'static str| PreflightConfigError::Key {
            path: file.path.clone(),
            key,
            why,
        };
        if !(cfg.seconds >= 1.0 && cfg.seconds <= 60.0) {
            return Err(bad("seconds", "must be in [1, 60]"));
        }
        for (k, v) in [
            ("min_rate_hz", cfg.min_rate_hz),
            ("marker_error_max_mm", cfg.marker_error_max_mm),
            ("rest_height_max_m", cfg.rest_height_max_m),
            ("tilt_max_deg", cfg.tilt_max_deg),
            ("vision_tolerance_m", cfg.vision_tolerance_m),
            ("rtt_warn_ms", cfg.rtt_warn_ms),
            ("ev_delay_tolerance_ms", cfg.ev_delay_tolerance_ms),
            ("geometry_tolerance_m", cfg.geometry_tolerance_m),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(k, "must be finite and > 0"));
            }
        }
        cfg.configured_server()
            .map_err(|cause| PreflightConfigError::Server {
                path: file.path.clone(),
                value: cfg.natnet_server.clone(),
                cause,
            })?;
        Ok(cfg)
    }

    /// `natnet_server` parsed (`None`: not set).
    fn configured_server(&self) -> Result<Option<SocketAddr>, std::net::AddrParseError> {
        let s = self.natnet_server.trim();
        if s.is_empty() {
            Ok(None)
        } else {
            s.parse().map(Some)
        }
    }

    /// Motive's command address to probe: `natnet_server` when set, else the one mocap
    /// published (`None`: neither).
    pub fn command_server(&self, mocap: Option<&MocapFacts>) -> Option<SocketAddr> {
        match self.configured_server() {
            Ok(Some(a)) => Some(a),
            // (from_file refuses an address that does not parse)
            Ok(None) | Err(_) => mocap.and_then(MocapFacts::command_server),
        }
    }
}
