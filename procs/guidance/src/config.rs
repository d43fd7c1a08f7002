//! The `[guidance]` section of the launch file.

use crate::laws::{AnyLaw, BangBang, BangZeroBang, Bounds};
use perch_common::{ConfigError, PipelineFile, RtConfig};
use perch_ipc::Law as WireLaw;
use serde::{Deserialize, Deserializer};
use std::path::PathBuf;

/// The section name in the launch file.
pub const SECTION: &str = "guidance";

/// `[guidance]`: every key has a default (Table 1 of the paper for the limits).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceConfig {
    /// `"bang-bang"` (eq. 11) or `"bang-zero-bang"` (eqs. 13-16).
    #[serde(deserialize_with = "de_law")]
    pub law: WireLaw,
    /// Integration period (the paper's dt), ms. Default 10 (100 Hz).
    pub period_ms: u64,
    /// A setpoint every this many ticks. Default 2 (50 Hz).
    pub setpoint_every: u64,
    /// Start the landing from the first frame with both bodies valid. Default true.
    pub autostart: bool,
    /// The target's hover set-point `(N_t^o, E_t^o, D_t^o)`, NED metres (eqs. 22-24).
    pub target_hover_ned: [f64; 3],
    /// MAVLink POSITION_TARGET_TYPEMASK of both vehicles' setpoints (2552 position only, 2048
    /// with velocity and acceleration feed-forward).
    pub type_mask: u16,
    /// Heading set-point of both vehicles, radians from north.
    pub yaw_rad: f64,
    /// Real-time settings.
    pub rt: RtConfig,
    /// `[guidance.bang_bang]`.
    pub bang_bang: BangBangConfig,
    /// `[guidance.bang_zero_bang]`.
    pub bang_zero_bang: BangZeroBangConfig,
}

/// `[guidance.bang_bang]`: Table 1's bang-bang column by default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BangBangConfig {
    /// `\ddot D_f^{dec} < 0`, m/s². Default -2.5.
    pub dec: f64,
    /// `\ddot D_f^{acc} > 0`, m/s². Default 0.1.
    pub acc: f64,
}

/// `[guidance.bang_zero_bang]`: Table 1's bang-zero-bang column by default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BangZeroBangConfig {
    /// `\ddot D_f^{dec} < 0`, m/s². Default -0.1.
    pub dec: f64,
    /// `\ddot D_f^{acc} > 0`, m/s². Default 0.1.
    pub acc: f64,
    /// `\dot D^o_max > 0`, m/s. Default 0.3.
    pub vmax: f64,
}

impl Default for BangBangConfig {
    fn default() -> Self {
        Self {
            dec: -2.5,
            acc: 0.1,
        }
    }
}

impl Default for BangZeroBangConfig {
    fn default() -> Self {
        Self {
            dec: -0.1,
            acc: 0.1,
            vmax: 0.3,
        }
    }
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            law: WireLaw::BangZeroBang,
            period_ms: 10,
            setpoint_every: 2,
            autostart: true,
            target_hover_ned: [0.0, 0.0, -1.5],
            type_mask: 2552,
            yaw_rad: 0.0,
            rt: RtConfig::default(),
            bang_bang: BangBangConfig::default(),
            bang_zero_bang: BangZeroBangConfig::default(),
        }
    }
}

fn de_law<'de, D: Deserializer<'de>>(d: D) -> Result<WireLaw, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(serde::de::Error::custom)
}

/// A value of `[guidance]` that parses but cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("[guidance] {key} = {value}: {why}")]
pub struct InvalidConfig {
    /// The key, dotted below the section (e.g. `bang_bang.dec`).
    pub key: &'static str,
    /// The value found.
    pub value: String,
    /// What it must be.
    pub why: &'static str,
}

/// Loading `[guidance]` from a launch file failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadConfigError {
    /// The file or section could not be read or parsed (names the file and key).
    #[error(transparent)]
    File(#[from] ConfigError),
    /// A value is out of range.
    #[error("{path}: {invalid}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        invalid: InvalidConfig,
    },
}

impl GuidanceConfig {
    /// Reads and checks `[guidance]` of a launch file (an absent section gives the defaults).
    pub fn from_file(file: &PipelineFile) -> Result<Self, LoadConfigError> {
        let cfg: Self = file.section_or_default(SECTION)?;
        cfg.validate().map_err(|invalid| LoadConfigError::Invalid {
            path: file.path.clone(),
            invalid,
        })?;
        Ok(cfg)
    }

    /// Checks the values: signs of the limits as the paper, a period, a setpoint divider,
    /// finite set-points and an implemented law.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        let bad = |key, value: String, why| Err(InvalidConfig { key, value, why });
        if self.law == WireLaw::JerkLimited {
            return bad(
                "law",
                format!("\"{}\"", self.law),
                "not implemented by this guidance build: use \"bang-bang\" or \"bang-zero-bang\"",
            );
        }
        if self.period_ms == 0 || self.period_ms > 1000 {
            return bad("period_ms", self.period_ms.to_string(), "must be 1 to 1000");
        }
        if self.setpoint_every == 0 {
            return bad("setpoint_every", "0".into(), "must be at least 1");
        }
        if !self.target_hover_ned.iter().all(|v| v.is_finite()) {
            return bad(
                "target_hover_ned",
                format!("{:?}", self.target_hover_ned),
                "must be finite",
            );
        }
        if !self.yaw_rad.is_finite() {
            return bad("yaw_rad", self.yaw_rad.to_string(), "must be finite");
        }
        let dec_why = "must be < 0 and finite (the follower's largest upward deceleration, \
                       paper eq. 5 and Table 1)";
        let acc_why = "must be > 0 and finite (the follower's largest downward acceleration, \
                       paper eq. 5 and Table 1)";
        let neg = |v: f64| v.is_finite() && v < 0.0;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !neg(self.bang_bang.dec) {
            return bad("bang_bang.dec", self.bang_bang.dec.to_string(), dec_why);
        }
        if !pos(self.bang_bang.acc) {
            return bad("bang_bang.acc", self.bang_bang.acc.to_string(), acc_why);
        }
        let z = &self.bang_zero_bang;
        if !neg(z.dec) {
            return bad("bang_zero_bang.dec", z.dec.to_string(), dec_why);
        }
        if !pos(z.acc) {
            return bad("bang_zero_bang.acc", z.acc.to_string(), acc_why);
        }
        if !pos(z.vmax) {
            return bad(
                "bang_zero_bang.vmax",
                z.vmax.to_string(),
                "must be > 0 and finite (the relative speed bound, paper eq. 13)",
            );
        }
        Ok(())
    }

    /// The integration step dt, seconds.
    pub fn dt(&self) -> f64 {
        self.period_ms as f64 / 1000.0
    }

    /// Bang-bang with `[guidance.bang_bang]`'s limits.
    pub fn bang_bang_law(&self) -> BangBang {
        BangBang {
            bounds: Bounds {
                dec: self.bang_bang.dec,
                acc: self.bang_bang.acc,
            },
        }
    }

    /// Bang-zero-bang with `[guidance.bang_zero_bang]`'s limits.
    pub fn bang_zero_bang_law(&self) -> BangZeroBang {
        BangZeroBang {
            bounds: Bounds {
                dec: self.bang_zero_bang.dec,
                acc: self.bang_zero_bang.acc,
            },
            vmax: self.bang_zero_bang.vmax,
        }
    }

    /// The law `law` with this section's limits (`None` for a law this build does not fly).
    pub fn law_for(&self, law: WireLaw) -> Option<AnyLaw> {
        match law {
            WireLaw::BangBang => Some(AnyLaw::BangBang(self.bang_bang_law())),
            WireLaw::BangZeroBang => Some(AnyLaw::BangZeroBang(self.bang_zero_bang_law())),
            WireLaw::JerkLimited => None,
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact values are the point
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<GuidanceConfig, LoadConfigError> {
        let f = PipelineFile::parse("test.toml".into(), text)?;
        GuidanceConfig::from_file(&f)
    }

    #[test]
    fn defaults_are_table_1() {
        let c = parse("[guidance]\n").expect("defaults");
        assert_eq!(c, GuidanceConfig::default());
        assert_eq!(c.bang_bang.dec, -2.5);
        assert_eq!(c.bang_zero_bang.vmax, 0.3);
        assert_eq!(c.dt(), 0.01);
    }

    #[test]
    fn the_repository_launch_file_parses() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline.toml");
        let f = PipelineFile::load(path).expect("pipeline.toml");
        let c = GuidanceConfig::from_file(&f).expect("[guidance]");
        assert_eq!(c.period_ms, 10);
        assert_eq!(c.setpoint_every, 2);
    }

    #[test]
    fn errors_name_the_file_and_key() {
        let e = parse("[guidance]\nlaw = \"bang\"\n").expect_err("bad law");
        let s = e.to_string();
        assert!(
            s.contains("test.toml") && s.contains("bang-zero-bang"),
            "{s}"
        );
        let e = parse("[guidance]\nspeed = 3\n").expect_err("unknown key");
        assert!(e.to_string().contains("speed"), "{e}");
        let e = parse("[guidance.bang_bang]\ndec = 2.5\n").expect_err("sign");
        let s = e.to_string();
        assert!(
            s.contains("test.toml") && s.contains("bang_bang.dec = 2.5"),
            "{s}"
        );
        let e = parse("[guidance]\nlaw = \"jerk-limited\"\n").expect_err("jerk");
        assert!(e.to_string().contains("not implemented"), "{e}");
        let e = parse("[guidance]\nsetpoint_every = 0\n").expect_err("divider");
        assert!(e.to_string().contains("setpoint_every"), "{e}");
    }
}
