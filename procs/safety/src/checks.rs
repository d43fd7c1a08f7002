//! The individual checks, as pure functions of their inputs and the time.

use crate::config::{InvalidValue, SafetyConfig};
use perch_ipc::{reason, MocapFrame, Phase, Setpoint, BODY_FOLLOWER, BODY_TARGET};

/// Reason bit used for a setpoint whose vehicles are not marked valid or whose phase byte is not
/// a [`Phase`]. `perch_ipc::reason` has no bit of its own for it yet, so it travels as
/// [`reason::SETPOINT_NONFINITE`] ("a setpoint not usable as it is"); one line to change when
/// the contract gets a dedicated bit.
pub const SETPOINT_INVALID: u32 = reason::SETPOINT_NONFINITE;

/// The check parameters, in the units the checks use (ns, m, m/s, m/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// `m` of H_b(z_r) = m z_r + q (eq. 28).
    pub cone_m: f64,
    /// `q` of eq. 28, metres.
    pub cone_q: f64,
    /// Hysteresis: once outside, inside again only when H_tf < H_b - margin, metres.
    pub cone_margin_m: f64,
    /// Bit `1 << phase` set for every [`Phase`] in which the cone is enforced.
    pub cone_phase_mask: u32,
    /// A frame older than this is stale, ns.
    pub frame_stale_ns: u64,
    /// A setpoint older than this means guidance is silent, ns.
    pub setpoint_deadline_ns: u64,
    /// The guidance setpoint period, ns.
    pub setpoint_period_ns: u64,
    /// Largest velocity feed-forward norm, m/s.
    pub max_velocity_mps: f64,
    /// Largest acceleration feed-forward norm, m/s².
    pub max_accel_mps2: f64,
    /// Height of the abort point above the target, metres.
    pub abort_separation_m: f64,
}

impl Limits {
    /// The limits of a (validated) configuration.
    pub fn from_config(cfg: &SafetyConfig) -> Result<Self, InvalidValue> {
        cfg.validate()?;
        let mask = cfg
            .phases()?
            .into_iter()
            .fold(0u32, |m, p| m | (1u32 << p as u8));
        Ok(Self {
            cone_m: cfg.cone_m,
            cone_q: cfg.cone_q,
            cone_margin_m: cfg.cone_margin_m,
            cone_phase_mask: mask,
            frame_stale_ns: cfg.frame_stale_ms * 1_000_000,
            setpoint_deadline_ns: cfg.setpoint_deadline_ms * 1_000_000,
            setpoint_period_ns: cfg.setpoint_period_ms * 1_000_000,
            max_velocity_mps: cfg.max_velocity_mps,
            max_accel_mps2: cfg.max_accel_mps2,
            abort_separation_m: cfg.abort_separation_m,
        })
    }

    /// True when the cone is enforced in `phase`.
    pub fn cone_enforced_in(&self, phase: Phase) -> bool {
        self.cone_phase_mask & (1u32 << phase as u8) != 0
    }
}

/// H_tf (paper eq. 27): the horizontal distance between target and follower, metres.
pub fn h_tf(target: &[f64; 3], follower: &[f64; 3]) -> f64 {
    (target[0] - follower[0]).hypot(target[1] - follower[1])
}

/// H_b(z_r) (paper eq. 28): the cone bound at relative height `z_r`, metres.
pub fn h_b(m: f64, q: f64, z_r: f64) -> f64 {
    m * z_r + q
}

/// z_r = D_t - D_f (paper eq. 1): the follower's height above the target, metres.
pub fn z_r(target: &[f64; 3], follower: &[f64; 3]) -> f64 {
    target[2] - follower[2]
}

/// The cone test of eq. 29 with hysteresis. `was_outside` is the previous outcome; returns
/// whether the follower is outside now. Entering "outside" is exactly eq. 29 (outside unless
/// H_tf < H_b); leaving it needs H_tf < H_b - margin, so noise around the bound cannot make
/// the verdict flicker. Non-finite figures count as outside.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // on purpose: NaN must read as outside
pub fn cone_outside(was_outside: bool, h_tf: f64, h_b: f64, margin: f64) -> bool {
    let bound = if was_outside { h_b - margin } else { h_b };
    // written so that NaN gives "outside"
    !(h_tf < bound)
}

/// The time a frame's age is counted from: its capture time, else (0 = unknown) its receive
/// time, else its publish time, else `fallback_ns` (when safety received it).
pub fn frame_time_ns(frame: &MocapFrame, fallback_ns: u64) -> u64 {
    [frame.capture_ns, frame.receive_ns, frame.publish_ns]
        .into_iter()
        .find(|&t| t != 0)
        .unwrap_or(fallback_ns)
}

/// The time a setpoint's age is counted from: its publish time, else `fallback_ns`.
pub fn setpoint_time_ns(sp: &Setpoint, fallback_ns: u64) -> u64 {
    if sp.publish_ns != 0 {
        sp.publish_ns
    } else {
        fallback_ns
    }
}

/// Age of something stamped `t_ns` at `now_ns` (0 when stamped in the future).
pub fn age_ns(now_ns: u64, t_ns: u64) -> u64 {
    now_ns.saturating_sub(t_ns)
}

/// The mocap checks: no frame yet or a frame older than the stale limit
/// ([`reason::MOCAP_STALE`], strictly older: an age equal to the limit passes), a body not
/// tracked ([`reason::MOCAP_INVALID`]), a NaN or infinite number ([`reason::MOCAP_NONFINITE`]).
/// `frame` comes with the time its age counts from (see [`frame_time_ns`]).
pub fn mocap_reasons(frame: Option<(&MocapFrame, u64)>, now_ns: u64, limits: &Limits) -> u32 {
    let Some((f, t)) = frame else {
        return reason::MOCAP_STALE;
    };
    let mut r = 0;
    if age_ns(now_ns, t) > limits.frame_stale_ns {
        r |= reason::MOCAP_STALE;
    }
    if f.bodies.iter().any(|b| !b.is_valid()) {
        r |= reason::MOCAP_INVALID;
    }
    if f.bodies.iter().any(|b| !b.is_finite()) {
        r |= reason::MOCAP_NONFINITE;
    }
    r
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The guidance checks: no setpoint yet or one older than the deadline
/// ([`reason::GUIDANCE_SILENT`], strictly older), a NaN or infinite number in a vehicle or the
/// reference ([`reason::SETPOINT_NONFINITE`]), a vehicle not marked valid or a phase byte that is
/// not a [`Phase`] ([`SETPOINT_INVALID`]), a velocity or acceleration feed-forward whose norm is
/// over the limit ([`reason::SETPOINT_LIMITS`], strictly over; checked whatever the type_mask,
/// since a setpoint carrying such numbers is wrong even where PX4 would ignore them), and
/// z_r^o < 0 (eq. 2, [`reason::BELOW_TARGET`]; 0 itself is touchdown and passes).
pub fn setpoint_reasons(sp: Option<(&Setpoint, u64)>, now_ns: u64, limits: &Limits) -> u32 {
    let Some((s, t)) = sp else {
        return reason::GUIDANCE_SILENT;
    };
    let mut r = 0;
    if age_ns(now_ns, t) > limits.setpoint_deadline_ns {
        r |= reason::GUIDANCE_SILENT;
    }
    let rf = &s.reference;
    let reference_finite = [rf.z_r, rf.dz_r, rf.u, rf.jerk]
        .iter()
        .all(|v| v.is_finite());
    if !reference_finite || s.vehicles.iter().any(|v| !v.is_finite()) {
        r |= reason::SETPOINT_NONFINITE;
    }
    if s.vehicles.iter().any(|v| v.valid == 0) || Phase::try_from(s.phase).is_err() {
        r |= SETPOINT_INVALID;
    }
    let over = s.vehicles.iter().any(|v| {
        norm(&v.velocity) > limits.max_velocity_mps || norm(&v.accel) > limits.max_accel_mps2
    });
    if over {
        r |= reason::SETPOINT_LIMITS;
    }
    if rf.z_r < 0.0 {
        r |= reason::BELOW_TARGET;
    }
    r
}

/// Yaw (radians from north) of a `[w, x, y, z]` body-to-NED quaternion; scale-invariant, so an
/// unnormalised quaternion gives the same heading.
pub fn yaw_of(q: &[f64; 4]) -> f64 {
    let [w, x, y, z] = *q;
    (2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z)
}

/// The cone figures (H_tf, H_b, z_r) of a frame, when both bodies are tracked and finite.
pub fn cone_figures(frame: &MocapFrame, limits: &Limits) -> Option<(f64, f64, f64)> {
    let t = &frame.bodies[BODY_TARGET];
    let f = &frame.bodies[BODY_FOLLOWER];
    if !(t.is_valid() && f.is_valid() && t.is_finite() && f.is_finite()) {
        return None;
    }
    let zr = z_r(&t.position, &f.position);
    Some((
        h_tf(&t.position, &f.position),
        h_b(limits.cone_m, limits.cone_q, zr),
        zr,
    ))
}
