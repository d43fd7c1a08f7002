//! The `[safety]` section of the launch file.

use perch_common::{PipelineFile, RtConfig};
use perch_ipc::Phase;
use serde::Deserialize;
use std::path::PathBuf;

/// The `[safety]` section of `pipeline.toml`. The first seven keys are required; the others have
/// the defaults given in their docs (and in the launch file's comments).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// `m` of the cone bound H_b(z_r) = m z_r + q (paper eq. 28), dimensionless, >= 0.
    pub cone_m: f64,
    /// `q` of the cone bound (eq. 28), metres, > 0: the allowed horizontal offset at touchdown.
    pub cone_q: f64,
    /// A frame older than this (now - capture time) is stale, ms.
    pub frame_stale_ms: u64,
    /// No setpoint younger than this (now - its publish time) is "guidance silent", ms.
    pub setpoint_deadline_ms: u64,
    /// The largest velocity feed-forward a setpoint may carry (norm of the NED vector), m/s.
    pub max_velocity_mps: f64,
    /// The largest acceleration feed-forward a setpoint may carry (norm), m/s².
    pub max_accel_mps2: f64,
    /// Real-time settings (see [`RtConfig`]).
    #[serde(default)]
    pub rt: RtConfig,
    /// Hysteresis of the cone, metres (default 0.02): once outside the cone (H_tf >= H_b), the
    /// follower counts as inside again only when H_tf < H_b - cone_margin_m. Must be < `cone_q`.
    #[serde(default = "default_cone_margin")]
    pub cone_margin_m: f64,
    /// The setpoint phases in which the cone is enforced (default `["landing", "hold",
    /// "touchdown"]`: the descent, as in the paper). In the other phases H_tf and H_b are
    /// reported but do not hold the vehicles.
    #[serde(default = "default_cone_phases")]
    pub cone_phases: Vec<String>,
    /// The guidance setpoint period, ms (default 20): the cadence of the holds safety sends while
    /// guidance is silent, and the "due time" of a missed setpoint (last publish + this).
    #[serde(default = "default_setpoint_period")]
    pub setpoint_period_ms: u64,
    /// In an abort the follower climbs to this height above the target's last good position,
    /// metres (default 1.5); it never descends to reach it.
    #[serde(default = "default_abort_separation")]
    pub abort_separation_m: f64,
}

fn default_cone_margin() -> f64 {
    0.02
}
fn default_cone_phases() -> Vec<String> {
    vec!["landing".into(), "hold".into(), "touchdown".into()]
}
fn default_setpoint_period() -> u64 {
    20
}
fn default_abort_separation() -> f64 {
    1.5
}

impl Default for SafetyConfig {
    /// The values of the shipped `pipeline.toml`.
    fn default() -> Self {
        Self {
            cone_m: 0.5,
            cone_q: 0.1,
            frame_stale_ms: 100,
            setpoint_deadline_ms: 25,
            max_velocity_mps: 3.0,
            max_accel_mps2: 5.0,
            rt: RtConfig::default(),
            cone_margin_m: default_cone_margin(),
            cone_phases: default_cone_phases(),
            setpoint_period_ms: default_setpoint_period(),
            abort_separation_m: default_abort_separation(),
        }
    }
}

/// Loading the `[safety]` section failed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file or the section could not be read (names the file and the key).
    #[error(transparent)]
    File(#[from] perch_common::ConfigError),
    /// A value is out of its range.
    #[error("{path}: in [safety]: `{key}` {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What is wrong with its value.
        why: String,
    },
}

/// A value of the section is out of range (without the file, see [`ConfigError::Invalid`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{key}` {why}")]
pub struct InvalidValue {
    /// The key.
    pub key: &'static str,
    /// What is wrong with its value.
    pub why: String,
}

impl SafetyConfig {
    /// Reads and checks `[safety]` of `file`.
    pub fn load(file: &PipelineFile) -> Result<Self, ConfigError> {
        let cfg: SafetyConfig = file.section("safety")?;
        cfg.validate().map_err(|e| ConfigError::Invalid {
            path: file.path.clone(),
            key: e.key,
            why: e.why,
        })?;
        Ok(cfg)
    }

    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let bad = |key: &'static str, why: String| Err(InvalidValue { key, why });
        let finite_min = |key: &'static str, v: f64, min: f64, strict: bool| {
            let ok = v.is_finite() && if strict { v > min } else { v >= min };
            if ok {
                Ok(())
            } else {
                let rel = if strict { ">" } else { ">=" };
                bad(key, format!("is {v}, must be finite and {rel} {min}"))
            }
        };
        finite_min("cone_m", self.cone_m, 0.0, false)?;
        finite_min("cone_q", self.cone_q, 0.0, true)?;
        finite_min("cone_margin_m", self.cone_margin_m, 0.0, false)?;
        if self.cone_margin_m >= self.cone_q {
            return bad(
                "cone_margin_m",
                format!(
                    "is {}, must be below cone_q = {} (else the follower could never re-enter \
                     the cone at touchdown)",
                    self.cone_margin_m, self.cone_q
                ),
            );
        }
        finite_min("max_velocity_mps", self.max_velocity_mps, 0.0, true)?;
        finite_min("max_accel_mps2", self.max_accel_mps2, 0.0, true)?;
        finite_min("abort_separation_m", self.abort_separation_m, 0.0, true)?;
        if self.frame_stale_ms == 0 {
            return bad("frame_stale_ms", "is 0, must be at least 1".into());
        }
        if self.setpoint_period_ms == 0 {
            return bad("setpoint_period_ms", "is 0, must be at least 1".into());
        }
        if self.setpoint_deadline_ms <= self.setpoint_period_ms {
            return bad(
                "setpoint_deadline_ms",
                format!(
                    "is {}, must be longer than setpoint_period_ms = {} (else every setpoint \
                     would count as late)",
                    self.setpoint_deadline_ms, self.setpoint_period_ms
                ),
            );
        }
        self.phases()?;
        Ok(())
    }

    /// `cone_phases` decoded.
    pub fn phases(&self) -> Result<Vec<Phase>, InvalidValue> {
        self.cone_phases
            .iter()
            .map(|p| {
                p.parse::<Phase>().map_err(|why| InvalidValue {
                    key: "cone_phases",
                    why,
                })
            })
            .collect()
    }
}
