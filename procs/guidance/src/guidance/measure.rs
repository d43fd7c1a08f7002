//! The measured bodies: frames accepted or rejected, the velocities and the carrier's position
//! low-pass filtered, the gap `(z_r, dz_r)` and the reference N, E, D the follower is set to.

use super::ramp::norm;
use super::Guidance;
use crate::config::ReferenceTarget;
use perch_ipc::{MocapFrame, BODY_FOLLOWER, BODY_TARGET};

/// The least-squares rate, m/s, of the `(capture time s, gap m)` samples `w` (any order);
/// 0 when their times do not spread.
pub(super) fn window_rate(w: &[(f64, f64)]) -> f64 {
    let n = w.len() as f64;
    let tm = w.iter().map(|p| p.0).sum::<f64>() / n;
    let zm = w.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut num, mut den) = (0.0, 0.0);
    for &(t, z) in w {
        num += (t - tm) * (z - zm);
        den += (t - tm) * (t - tm);
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// A body's frame-to-frame speed above this is a jump, not a velocity, m/s (the vehicles fly
/// below 3 m/s in the arena; a hovering carrier far below).
pub(super) const PLAUSIBLE_SPEED_MPS: f64 = 5.0;

/// The damping's acceleration is bounded to this, m/s² (at 4 /s a 0.25 m/s error: far more
/// than the turbulence gives; safety's limit on a set-point's acceleration is 5).
pub(super) const DAMPING_MAX_MPS2: f64 = 1.0;

/// The chase's feed-forward of a hovering carrier's velocity is bounded to this, m/s: a
/// carrier that sways or is pushed by the downwash moves at centimetres a second, and a larger
/// estimate is a measurement error, not a motion to follow.
pub(super) const CHASE_MAX_MPS: f64 = 0.5;

impl Guidance {
    /// The measured gap `(z_r, dz_r)` of the last frame (gear to platform, see
    /// [`GuidanceConfig::contact_offset`]), when both bodies are tracked.
    pub fn measured(&self) -> Option<(f64, f64)> {
        let f = self.frame.as_ref()?;
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if !(t.is_valid() && fo.is_valid()) {
            return None;
        }
        Some((
            t.position[2] - fo.position[2] - self.cfg.contact_offset(),
            t.velocity[2] - fo.velocity[2],
        ))
    }

    /// The measured gap `(z_r, dz_r)` a landing starts from (eqs. 20-21): `z_r` between the
    /// follower's measured position and the carrier's estimate with `reference_target =
    /// "measured"` (so the set-point starts where the follower is), the measured gap with
    /// `"setpoint"`; `dz_r` from the filtered velocities (the raw ones without them), when both
    /// bodies are tracked.
    pub fn measured_filtered(&self) -> Option<(f64, f64)> {
        let (raw_z, raw_dz) = self.measured()?;
        let (fp, _) = self.measured_pos(BODY_FOLLOWER)?;
        let z_r = match self.cfg.reference_target {
            ReferenceTarget::Measured => self.ref_d() - self.cfg.contact_offset() - fp[2],
            ReferenceTarget::Setpoint => raw_z,
        };
        Some((z_r, self.filtered_dz_r().unwrap_or(raw_dz)))
    }

    /// `dz_r` from the filtered velocities of both bodies, when both are tracked.
    pub(super) fn filtered_dz_r(&self) -> Option<f64> {
        match self.vel_filtered {
            [Some(t), Some(f)] => Some(t[2] - f[2]),
            _ => None,
        }
    }

    pub(super) fn accept(&mut self, f: &MocapFrame) {
        if !f.bodies.iter().all(|b| b.is_finite()) {
            self.counters.frames_rejected += 1;
            if self.counters.frames_rejected.is_power_of_two() {
                tracing::warn!(
                    seq = f.seq,
                    "frame with NaN or infinite numbers rejected ({} so far)",
                    self.counters.frames_rejected
                );
            }
            return;
        }
        self.counters.frames += 1;
        self.frame = Some(*f);
        self.new_frame = true;
        let kv = self.dt / (self.cfg.target_filter_s + self.dt);
        let kd = self.dt / (self.cfg.damping.filter_s + self.dt);
        for (i, b) in f.bodies.iter().enumerate() {
            if b.is_valid() && norm(b.velocity) > PLAUSIBLE_SPEED_MPS {
                // a pose that jumped (a tracker that froze then caught up, a mislabelled body):
                // its finite difference is no velocity; the filter keeps what it had
                self.counters.velocities_rejected += 1;
                continue;
            }
            self.vz_damping[i] = match (b.is_valid(), self.vz_damping[i]) {
                (false, _) => None,
                (true, None) => Some(b.velocity[2]),
                (true, Some(v)) => Some(v + kd * (b.velocity[2] - v)),
            };
            self.vel_filtered[i] = if b.is_valid() {
                Some(match self.vel_filtered[i] {
                    None => b.velocity,
                    Some(v) => [
                        v[0] + kv * (b.velocity[0] - v[0]),
                        v[1] + kv * (b.velocity[1] - v[1]),
                        v[2] + kv * (b.velocity[2] - v[2]),
                    ],
                })
            } else {
                None
            };
        }
        let t = &f.bodies[BODY_TARGET];
        if t.is_valid() {
            self.target_ne = Some([t.position[0], t.position[1]]);
            let k = self.dt / (self.cfg.target_filter_s + self.dt);
            self.target_filtered = Some(match self.target_filtered {
                None => t.position,
                Some(p) => [
                    p[0] + k * (t.position[0] - p[0]),
                    p[1] + k * (t.position[1] - p[1]),
                    p[2] + k * (t.position[2] - p[2]),
                ],
            });
        }
    }

    pub(super) fn measured_pos(&self, i: usize) -> Option<([f64; 3], [f64; 3])> {
        let b = &self.frame.as_ref()?.bodies[i];
        b.is_valid().then_some((b.position, b.velocity))
    }

    /// The damping's acceleration feed-forward for body `i`, NED, m/s²
    /// ([`crate::DampingConfig`]): `-k (v_z - v_z^o)` against the set-point's vertical
    /// velocity `vz_sp`, with `k` the body's gain; 0 untracked.
    pub(super) fn damping_accel(&self, i: usize, vz_sp: f64) -> f64 {
        let d = &self.cfg.damping;
        let k = if i == BODY_TARGET {
            d.carrier_per_s
        } else {
            d.follower_per_s
        };
        // bounded: a velocity a fault made up (a pose that jumped less than a jump) must not
        // become a thrust command
        self.vz_damping[i].map_or(0.0, |vz| {
            (-k * (vz - vz_sp)).clamp(-DAMPING_MAX_MPS2, DAMPING_MAX_MPS2)
        })
    }

    /// The carrier's estimated position with `reference_target = "measured"`: the low-pass
    /// filtered measured position plus the filter's lag, `target_filter_s` times the filtered
    /// velocity (a first-order filter of a body moving at a steady speed lags it by exactly
    /// that), so the estimate follows a swaying carrier without the filter's delay.
    pub(super) fn target_estimate(&self) -> Option<[f64; 3]> {
        let p = self.target_filtered?;
        let v = self.target_velocity();
        let tau = self.cfg.target_filter_s;
        Some([p[0] + tau * v[0], p[1] + tau * v[1], p[2] + tau * v[2]])
    }

    /// The carrier's filtered velocity, the chase's feed-forward (zero with
    /// `reference_target = "setpoint"`, where the target is taken to hover as eqs. 22-24).
    pub(super) fn target_velocity(&self) -> [f64; 3] {
        // a carrier on its path: its path's horizontal velocity (known, not filtered), the
        // measured vertical one
        if let Some((vh, _)) = self.path_feed_forward() {
            let vz = self.vel_filtered[BODY_TARGET].map_or(0.0, |v| v[2]);
            return [vh[0], vh[1], vz.clamp(-CHASE_MAX_MPS, CHASE_MAX_MPS)];
        }
        match self.cfg.reference_target {
            ReferenceTarget::Measured => {
                let v = self.vel_filtered[BODY_TARGET].unwrap_or([0.0; 3]);
                let n = norm(v);
                if n > CHASE_MAX_MPS {
                    let k = CHASE_MAX_MPS / n;
                    [v[0] * k, v[1] * k, v[2] * k]
                } else {
                    v
                }
            }
            ReferenceTarget::Setpoint => [0.0; 3],
        }
    }

    /// The reference N, E of the follower (eqs. 25-26): the carrier's estimated N, E
    /// ([`Self::target_estimate`]) with `reference_target = "measured"`, its raw measured N, E
    /// with `"setpoint"`.
    pub(super) fn ref_ne(&self) -> [f64; 2] {
        let hover = self.cfg.target_hover_ned;
        match (
            self.cfg.reference_target,
            self.target_estimate(),
            self.target_ne,
        ) {
            (ReferenceTarget::Measured, Some(p), _) => match self.path_feed_forward() {
                // on its path: the measured (filtered) position carried forward by the path's
                // velocity and acceleration over the filter's lag, the frame's age and the
                // link (the filter's own estimate uses the lagging filtered velocity)
                Some((v, a)) => {
                    let f = self.target_filtered.unwrap_or(p);
                    let t = self.prediction_s();
                    let ta = self.ahead_s();
                    let s = self.sync_offset();
                    [
                        f[0] + v[0] * t + 0.5 * a[0] * ta * ta + s[0],
                        f[1] + v[1] * t + 0.5 * a[1] * ta * ta + s[1],
                    ]
                }
                None => [p[0], p[1]],
            },
            (ReferenceTarget::Setpoint, _, Some(ne)) => ne,
            _ => [hover[0], hover[1]],
        }
    }

    /// The reference D of eq. 19: the carrier's estimated D or its set-point `D_t^o`.
    pub(super) fn ref_d(&self) -> f64 {
        match (self.cfg.reference_target, self.target_estimate()) {
            (ReferenceTarget::Measured, Some(p)) => p[2],
            _ => self.cfg.target_hover_ned[2],
        }
    }
}
