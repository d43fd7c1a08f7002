//! `guidance/facts`: the speeds this guidance may command and the contact geometry, published
//! at 1 Hz so that `perch preflight` checks PX4's limits and the resting vehicles against what
//! guidance really flies, without reading guidance's configuration itself.

use crate::config::GuidanceConfig;
use crate::laws::bang_bang_peak_speed;
use perch_common::{Outlet, PerchNode};
use perch_ipc::{GuidanceFacts, OpenError, Topic};

/// How often the facts are published, ns.
pub const FACTS_PERIOD_NS: u64 = 1_000_000_000;

/// The facts of a configuration (`seq` and `publish_ns` 0: the outlet sets them). The descent
/// speed is the largest any law may command from the configured start (`positioning.z0_m`, at
/// rest): bang-bang's peak at its switching point ([`bang_bang_peak_speed`]), and the speed
/// bounds of bang-zero-bang and the jerk-limited law.
pub fn facts(cfg: &GuidanceConfig) -> GuidanceFacts {
    let z0 = cfg.positioning.z0_m;
    let bang_bang = bang_bang_peak_speed(z0, &cfg.bang_bang_law().bounds);
    let bang_zero_bang = cfg.bang_zero_bang.vmax;
    let jerk_limited = cfg.jerk_limited.vmax;
    GuidanceFacts {
        descent_mps: bang_bang.max(bang_zero_bang).max(jerk_limited),
        bang_bang_mps: bang_bang,
        bang_zero_bang_mps: bang_zero_bang,
        jerk_limited_mps: jerk_limited,
        start_z_r_m: z0,
        climb_mps: cfg.positioning.climb_speed,
        horizontal_mps: cfg.positioning.horizontal_speed,
        contact_z_r_m: cfg.contact_offset(),
        ..GuidanceFacts::default()
    }
}

/// Publishes [`facts`] every [`FACTS_PERIOD_NS`].
#[derive(Debug)]
pub struct FactsOutlet {
    outlet: Outlet<GuidanceFacts>,
    facts: GuidanceFacts,
    next_ns: u64,
    errors: u64,
}

impl FactsOutlet {
    /// Opens `guidance/facts` for the configuration `cfg`.
    pub fn new(node: &PerchNode, cfg: &GuidanceConfig) -> Result<Self, OpenError> {
        Ok(Self {
            outlet: node.outlet(Topic::GuidanceFacts)?,
            facts: facts(cfg),
            next_ns: 0,
            errors: 0,
        })
    }

    /// Publishes the facts when they are due at `now_ns`.
    pub fn maybe_publish(&mut self, now_ns: u64) {
        if now_ns < self.next_ns {
            return;
        }
        self.next_ns = now_ns + FACTS_PERIOD_NS;
        let mut out = self.facts;
        if let Err(e) = self.outlet.publish(|seq, publish_ns| {
            out.seq = seq;
            out.publish_ns = publish_ns;
            out
        }) {
            self.errors += 1;
            if self.errors.is_power_of_two() {
                tracing::warn!("{e} ({} times so far)", self.errors);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact values are the point
mod tests {
    use super::*;

    #[test]
    fn the_descent_speed_includes_bang_bangs_peak() {
        let mut cfg = GuidanceConfig::default();
        let f = facts(&cfg);
        // Table 1's bang-bang from 1.5 m peaks at 0.537 m/s, under the jerk-limited 0.8
        assert!(
            (f.bang_bang_mps - 0.5370).abs() < 1e-4,
            "{}",
            f.bang_bang_mps
        );
        assert_eq!(f.descent_mps, 0.8);
        assert_eq!((f.climb_mps, f.horizontal_mps), (0.5, 0.5));
        // with the other laws slower, bang-bang's peak is the largest descent
        cfg.jerk_limited.vmax = 0.4;
        assert_eq!(facts(&cfg).descent_mps, facts(&cfg).bang_bang_mps);
        // a higher start: a faster peak (sqrt(2 z0 a b / (a + b)))
        cfg.positioning.z0_m = 3.0;
        let f = facts(&cfg);
        assert!((f.bang_bang_mps - (2.0f64 * 3.0 * 0.1 * 2.5 / 2.6).sqrt()).abs() < 1e-12);
        assert_eq!(f.start_z_r_m, 3.0);
        // the contact geometry
        cfg.platform_height_m = 0.12;
        cfg.gear_offset_m = 0.05;
        assert!((facts(&cfg).contact_z_r_m - 0.17).abs() < 1e-12);
    }
}
