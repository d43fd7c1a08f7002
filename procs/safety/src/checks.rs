//! The individual checks, as pure functions of their inputs and the time.

use crate::config::{parse_phases, InvalidValue, SafetyConfig};
use perch_ipc::{
    reason, FlightState, MocapFrame, Phase, Setpoint, VehicleStatus, BODY_FOLLOWER, BODY_TARGET,
};

/// Reason bit of a setpoint whose vehicles are not marked valid or whose phase byte is not a
/// [`Phase`] (the contract's [`reason::SETPOINT_INVALID`]; kept as a name of this crate's API).
pub const SETPOINT_INVALID: u32 = reason::SETPOINT_INVALID;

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
    /// A tracked body's pose bit-identical for longer than this is frozen, ns (0: off).
    pub frozen_ns: u64,
    /// Jump allowance: speed part, m/s.
    pub jump_speed_mps: f64,
    /// Jump allowance: constant part, metres.
    pub jump_margin_m: f64,
    /// The flight volume, lower corner (NED, metres), the margin already added.
    pub fence_lo: [f64; 3],
    /// The flight volume, upper corner (NED, metres), the margin already taken off.
    pub fence_hi: [f64; 3],
    /// Phase mask (`1 << phase`) in which the follower must be armed and in OFFBOARD.
    pub vehicle_mode_phase_mask: u32,
    /// Measured z_r at contact, metres.
    pub contact_z_r_m: f64,
    /// Below target when z_c < -this, metres.
    pub below_target_tolerance_m: f64,
    /// The geometry checks apply within this H_tf, metres.
    pub geometry_radius_m: f64,
    /// Phase mask of the geometry checks.
    pub geometry_phase_mask: u32,
    /// Near contact: z_c below this, metres.
    pub touchdown_zone_m: f64,
    /// Closing-speed limit near contact, m/s.
    pub touchdown_speed_mps: f64,
    /// Time constant of the closing speed's low-pass filter, seconds (0: none).
    pub closing_filter_s: f64,
    /// A cone hold keeps at least this gap above contact, metres.
    pub cone_hold_gap_m: f64,
    /// A moving carrier's braking in a hold, m/s² ([`SafetyConfig::target_brake_mps2`]).
    pub target_brake_mps2: f64,
    /// The cone's floor near contact (H_b never below it), metres: the platform's tolerance
    /// less the margin (0 without a platform); see [`SafetyConfig::platform_half_m`].
    pub platform_h_b_m: f64,
    /// The measured gap below which the follower is in contact and the cone not enforced, m.
    pub contact_band_m: f64,
    /// The largest H_tf at which the follower's gear still touches the platform
    /// (`platform_half_m + gear_half_m`, 0 without a platform), m.
    pub platform_reach_m: f64,
    /// Hold to Abort after this long, ns (0: never).
    pub hold_escalation_ns: u64,
    /// Phase mask in which a Hold escalates.
    pub escalation_phase_mask: u32,
    /// Reason bits that abort at once (in the escalation phases).
    pub abort_reasons: u32,
}

fn mask(phases: Vec<Phase>) -> u32 {
    phases.into_iter().fold(0u32, |m, p| m | (1u32 << p as u8))
}

fn in_mask(mask: u32, phase: Option<Phase>) -> bool {
    phase.is_some_and(|p| mask & (1u32 << p as u8) != 0)
}

impl Limits {
    /// The limits of a (validated) configuration.
    pub fn from_config(cfg: &SafetyConfig) -> Result<Self, InvalidValue> {
        cfg.validate()?;
        let g = cfg.geofence_margin_m;
        Ok(Self {
            cone_m: cfg.cone_m,
            cone_q: cfg.cone_q,
            cone_margin_m: cfg.cone_margin_m,
            cone_phase_mask: mask(cfg.phases()?),
            frame_stale_ns: cfg.frame_stale_ms.saturating_mul(1_000_000),
            setpoint_deadline_ns: cfg.setpoint_deadline_ms.saturating_mul(1_000_000),
            setpoint_period_ns: cfg.setpoint_period_ms.saturating_mul(1_000_000),
            max_velocity_mps: cfg.max_velocity_mps,
            max_accel_mps2: cfg.max_accel_mps2,
            abort_separation_m: cfg.abort_separation_m,
            frozen_ns: cfg.frozen_ms.saturating_mul(1_000_000),
            jump_speed_mps: cfg.jump_speed_mps,
            jump_margin_m: cfg.jump_margin_m,
            fence_lo: cfg.geofence_min_ned.map(|v| v + g),
            fence_hi: cfg.geofence_max_ned.map(|v| v - g),
            vehicle_mode_phase_mask: mask(parse_phases(
                "vehicle_mode_phases",
                &cfg.vehicle_mode_phases,
            )?),
            contact_z_r_m: cfg.contact_z_r_m,
            below_target_tolerance_m: cfg.below_target_tolerance_m,
            geometry_radius_m: cfg.geometry_radius_m,
            geometry_phase_mask: mask(parse_phases("geometry_phases", &cfg.geometry_phases)?),
            touchdown_zone_m: cfg.touchdown_zone_m,
            touchdown_speed_mps: cfg.touchdown_speed_mps,
            closing_filter_s: cfg.closing_filter_s,
            cone_hold_gap_m: cfg.cone_hold_gap_m,
            target_brake_mps2: cfg.target_brake_mps2,
            platform_h_b_m: cfg.platform_h_b(),
            contact_band_m: cfg.contact_band_m,
            platform_reach_m: if cfg.platform_half_m > 0.0 {
                cfg.platform_half_m + cfg.gear_half_m
            } else {
                0.0
            },
            hold_escalation_ns: cfg.hold_escalation_ms.saturating_mul(1_000_000),
            escalation_phase_mask: mask(parse_phases("escalation_phases", &cfg.escalation_phases)?),
            abort_reasons: cfg.abort_reason_bits()?,
        })
    }

    /// True when the cone is enforced in `phase`.
    pub fn cone_enforced_in(&self, phase: Phase) -> bool {
        self.cone_phase_mask & (1u32 << phase as u8) != 0
    }

    /// True when a Hold in `phase` escalates to Abort (never when escalation is off).
    pub fn escalates_in(&self, phase: Option<Phase>) -> bool {
        self.hold_escalation_ns > 0 && in_mask(self.escalation_phase_mask, phase)
    }

    /// True when `phase` is one of the escalation phases (where `abort_reasons` abort at once).
    pub fn in_flight(&self, phase: Option<Phase>) -> bool {
        in_mask(self.escalation_phase_mask, phase)
    }
}

/// The finer reasons behind the contract's [`reason`] bits, for the log and for tests. Most are
/// the contract's bits themselves; the contract merges "not armed" and "not in OFFBOARD" into
/// [`reason::VEHICLE_MODE`], and the measured follower below the target shares
/// [`reason::BELOW_TARGET`] with a commanded z_r^o < 0, so those three have bits of their own
/// above the contract's ([`detail::contract_bits`] is the map).
pub mod detail {
    use perch_ipc::reason;

    /// A tracked body's pose bit-identical for longer than `frozen_ms` (`mocap-frozen`).
    pub const MOCAP_FROZEN: u32 = reason::MOCAP_FROZEN;
    /// A tracked body moved farther than any vehicle can between two frames (`mocap-jump`).
    pub const MOCAP_JUMP: u32 = reason::MOCAP_JUMP;
    /// A setpoint outside the geofence (as `geofence`).
    pub const GEOFENCE: u32 = reason::GEOFENCE;
    /// A vehicle in flight whose heartbeat is lost (`link_ok = 0`; `vehicle-link`).
    pub const HEARTBEAT_LOST: u32 = reason::VEHICLE_LINK;
    /// A vehicle left OFFBOARD on its own, i.e. a failsafe or the pilot (FlightState
    /// LeftOffboard; `vehicle-failsafe`).
    pub const FAILSAFE: u32 = reason::VEHICLE_FAILSAFE;
    /// The measured separation closing faster than `touchdown_speed_mps` near contact
    /// (`closing-speed`).
    pub const CLOSING_FAST: u32 = reason::CLOSING_SPEED;
    /// A Hold escalated to Abort after `hold_escalation_ms` (the abort keeps the reasons of
    /// the hold that escalated, plus `escalated`).
    pub const ESCALATED: u32 = reason::ESCALATED;
    /// The follower not armed in a phase of `vehicle_mode_phases` (`vehicle-mode`).
    pub const FOLLOWER_NOT_ARMED: u32 = 1 << 29;
    /// The follower not in OFFBOARD in a phase of `vehicle_mode_phases` (`vehicle-mode`).
    pub const FOLLOWER_NOT_OFFBOARD: u32 = 1 << 30;
    /// The measured follower below the target, eq. 2 violated (as `below-target`).
    pub const FOLLOWER_BELOW: u32 = 1 << 31;

    /// Every bit of the contract's reasons.
    const CONTRACT: u32 = {
        let mut all = 0;
        let mut i = 0;
        while i < reason::NAMES.len() {
            all |= reason::NAMES[i].0;
            i += 1;
        }
        all
    };
    /// The finer bits of safety's own, with the contract bit each travels as.
    const FINER: [(u32, u32); 3] = [
        (FOLLOWER_NOT_ARMED, reason::VEHICLE_MODE),
        (FOLLOWER_NOT_OFFBOARD, reason::VEHICLE_MODE),
        (FOLLOWER_BELOW, reason::BELOW_TARGET),
    ];
    const _: () = assert!(
        CONTRACT & (FOLLOWER_NOT_ARMED | FOLLOWER_NOT_OFFBOARD | FOLLOWER_BELOW) == 0,
        "the finer bits must lie above the contract's reasons"
    );

    /// Names of the bits, in the order the log lists them.
    pub const NAMES: &[(u32, &str)] = &[
        (MOCAP_FROZEN, "mocap-frozen"),
        (MOCAP_JUMP, "mocap-jump"),
        (GEOFENCE, "geofence"),
        (HEARTBEAT_LOST, "heartbeat-lost"),
        (FOLLOWER_NOT_ARMED, "follower-not-armed"),
        (FOLLOWER_NOT_OFFBOARD, "follower-not-offboard"),
        (FAILSAFE, "failsafe"),
        (FOLLOWER_BELOW, "follower-below-target"),
        (CLOSING_FAST, "closing-fast"),
        (ESCALATED, "escalated"),
    ];

    /// The names of the bits set in `bits`.
    pub fn names(bits: u32) -> Vec<&'static str> {
        NAMES
            .iter()
            .filter(|(b, _)| bits & b != 0)
            .map(|(_, n)| *n)
            .collect()
    }

    /// The contract bits the details travel as: the contract's own bits as they are, the
    /// finer ones as the contract bit they refine.
    pub fn contract_bits(bits: u32) -> u32 {
        FINER
            .iter()
            .filter(|(d, _)| bits & d != 0)
            .fold(bits & CONTRACT, |r, (_, b)| r | b)
    }
}

/// The geofence on a setpoint: every valid vehicle's position within
/// [min + margin, max - margin] on each axis ([`detail::GEOFENCE`]; a position exactly on the
/// shrunk bound passes; NaN is not reported here, it is non-finite).
pub fn geofence_details(sp: &Setpoint, limits: &Limits) -> u32 {
    let out = sp.vehicles.iter().filter(|v| v.valid != 0).any(|v| {
        (0..3).any(|k| v.position[k] < limits.fence_lo[k] || v.position[k] > limits.fence_hi[k])
    });
    if out {
        detail::GEOFENCE
    } else {
        0
    }
}

/// PX4's main mode OFFBOARD (6) in a HEARTBEAT custom_mode (bits 16-23).
pub fn is_offboard(custom_mode: u32) -> bool {
    (custom_mode >> 16) & 0xff == 6
}

/// The vehicle checks on the link's status, in the setpoint phase `phase`.
///
/// A vehicle the link never heard (`heartbeats = 0`: a pipeline without vehicles, e.g. the
/// plumbing tests) is not checked, and neither is one before the flight (phase idle or none
/// and not armed). Otherwise: a vehicle in flight (armed, or the link's FlightState Flying)
/// whose heartbeat is lost ([`detail::HEARTBEAT_LOST`]); a failsafe, i.e. the vehicle left
/// OFFBOARD on its own ([`detail::FAILSAFE`]); in the phases of `vehicle_mode_phases` the
/// follower not armed ([`detail::FOLLOWER_NOT_ARMED`]) or not in OFFBOARD
/// ([`detail::FOLLOWER_NOT_OFFBOARD`]) (armed and mode as last heard).
pub fn vehicle_details(
    status: Option<&VehicleStatus>,
    phase: Option<Phase>,
    limits: &Limits,
) -> u32 {
    let Some(st) = status else {
        return 0;
    };
    let pre_flight = matches!(phase, None | Some(Phase::Idle));
    let mut d = 0;
    for (i, v) in st.vehicles.iter().enumerate() {
        if v.heartbeats == 0 || (pre_flight && v.armed == 0) {
            continue;
        }
        let flying = v.armed != 0 || v.flight == FlightState::Flying as u8;
        if v.link_ok == 0 && flying {
            d |= detail::HEARTBEAT_LOST;
        }
        if v.flight == FlightState::LeftOffboard as u8 {
            d |= detail::FAILSAFE;
        }
        if i == BODY_FOLLOWER && in_mask(limits.vehicle_mode_phase_mask, phase) {
            if v.armed == 0 {
                d |= detail::FOLLOWER_NOT_ARMED;
            }
            if !is_offboard(v.custom_mode) {
                d |= detail::FOLLOWER_NOT_OFFBOARD;
            }
        }
    }
    d
}

/// The measured geometry (H_tf, z_r, dz_r of a usable frame) in the setpoint phase `phase`.
/// Only in the phases of `geometry_phases` and with the follower within `geometry_radius_m`
/// of the target horizontally (H_tf < radius): with z_c = z_r - contact_z_r_m the gap, the
/// follower below the target (z_c < -tolerance, eq. 2, [`detail::FOLLOWER_BELOW`]) and, near
/// contact (z_c < touchdown_zone_m), the separation closing faster than the limit
/// (dz_r < -touchdown_speed_mps, [`detail::CLOSING_FAST`]). Limits strict as everywhere.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // on purpose: a NaN H_tf is not "near"
pub fn geometry_details(
    h_tf: f64,
    z_r: f64,
    dz_r: f64,
    phase: Option<Phase>,
    limits: &Limits,
) -> u32 {
    if !in_mask(limits.geometry_phase_mask, phase) || !(h_tf < limits.geometry_radius_m) {
        return 0;
    }
    let z_c = z_r - limits.contact_z_r_m;
    let mut d = 0;
    if z_c < -limits.below_target_tolerance_m {
        d |= detail::FOLLOWER_BELOW;
    }
    if z_c < limits.touchdown_zone_m && dz_r < -limits.touchdown_speed_mps {
        d |= detail::CLOSING_FAST;
    }
    d
}

/// dz_r measured (dD_t - dD_f, m/s) from a frame's body velocities (mocap's finite
/// differences), when both bodies are tracked and finite.
pub fn measured_dz_r(frame: &MocapFrame) -> Option<f64> {
    let t = &frame.bodies[BODY_TARGET];
    let f = &frame.bodies[BODY_FOLLOWER];
    (t.is_valid() && f.is_valid() && t.is_finite() && f.is_finite())
        .then(|| t.velocity[2] - f.velocity[2])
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

/// The cone figures (H_tf, H_b, z_r) of a frame, when both bodies are tracked and finite. z_r
/// is D_t - D_f of the rigid-body origins; H_b is evaluated on the gap z_r - `contact_z_r_m`,
/// the paper's z_r (eq. 1 has origins that coincide at contact), so that H_b = q at touchdown,
/// and never below the platform's tolerance ([`Limits::platform_h_b_m`]).
pub fn cone_figures(frame: &MocapFrame, limits: &Limits) -> Option<(f64, f64, f64)> {
    let t = &frame.bodies[BODY_TARGET];
    let f = &frame.bodies[BODY_FOLLOWER];
    if !(t.is_valid() && f.is_valid() && t.is_finite() && f.is_finite()) {
        return None;
    }
    let zr = z_r(&t.position, &f.position);
    Some((
        h_tf(&t.position, &f.position),
        h_b(limits.cone_m, limits.cone_q, zr - limits.contact_z_r_m).max(limits.platform_h_b_m),
        zr,
    ))
}
