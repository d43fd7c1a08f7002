//! What safety publishes: the verdict and its reasons (`safety/verdict`), and the command the
//! link may send (`safety/command`).

use super::guidance::{Reference, VehicleSetpoint};
use super::VEHICLES;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// JSON has no NaN: a recording stores it as null, which reads back as NaN.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

wire_enum!(
    /// The safety supervisor's verdict.
    SafetyState {
        /// Every check passes: guidance setpoints go out.
        Safe = 0 => "safe",
        /// Recoverable: the follower holds its relative position, guidance freezes.
        Hold = 1 => "hold",
        /// Not recoverable in this landing: climb to a safe separation and hold.
        Abort = 2 => "abort",
    }
);

wire_enum!(
    /// Where a command's setpoints came from.
    CommandSource {
        /// The guidance setpoint, approved unchanged.
        Guidance = 0 => "guidance",
        /// A hold computed by safety itself.
        SafetyHold = 1 => "safety-hold",
        /// An abort climb computed by safety itself.
        SafetyAbort = 2 => "safety-abort",
    }
);

/// Reasons behind a verdict, as bits of [`Verdict::reasons`].
pub mod reason {
    /// The follower is outside the cone of eqs. 27-29.
    pub const CONE: u32 = 1 << 0;
    /// No mocap frame within the stale limit.
    pub const MOCAP_STALE: u32 = 1 << 1;
    /// A body is not tracked.
    pub const MOCAP_INVALID: u32 = 1 << 2;
    /// A pose holds NaN or infinite values.
    pub const MOCAP_NONFINITE: u32 = 1 << 3;
    /// No guidance setpoint within the deadline.
    pub const GUIDANCE_SILENT: u32 = 1 << 4;
    /// A guidance setpoint holds NaN or infinite values.
    pub const SETPOINT_NONFINITE: u32 = 1 << 5;
    /// A setpoint beyond the velocity or acceleration limits.
    pub const SETPOINT_LIMITS: u32 = 1 << 6;
    /// The operator asked for a hold.
    pub const OPERATOR_HOLD: u32 = 1 << 7;
    /// The operator asked for an abort.
    pub const OPERATOR_ABORT: u32 = 1 << 8;
    /// z_r^o < 0 commanded, or the follower below the target (eq. 2).
    pub const BELOW_TARGET: u32 = 1 << 9;
    /// A vehicle in flight whose heartbeat is lost.
    pub const VEHICLE_LINK: u32 = 1 << 10;
    /// A setpoint outside the geofence.
    pub const GEOFENCE: u32 = 1 << 11;
    /// A tracked body's pose bit-identical for too long (a frozen stream).
    pub const MOCAP_FROZEN: u32 = 1 << 12;
    /// A tracked body moved farther between two frames than any vehicle can.
    pub const MOCAP_JUMP: u32 = 1 << 13;
    /// The follower not armed or not in OFFBOARD while landing.
    pub const VEHICLE_MODE: u32 = 1 << 14;
    /// A vehicle left OFFBOARD on its own (a failsafe, or the pilot).
    pub const VEHICLE_FAILSAFE: u32 = 1 << 15;
    /// The measured separation closing faster than the touchdown limit near contact.
    pub const CLOSING_SPEED: u32 = 1 << 16;
    /// A hold lasted past its escalation time and became an abort (with the hold's reasons).
    pub const ESCALATED: u32 = 1 << 17;
    /// A setpoint with a vehicle not marked valid or a phase byte that is not a phase.
    pub const SETPOINT_INVALID: u32 = 1 << 18;
    /// Names of the bits, in bit order.
    pub const NAMES: &[(u32, &str)] = &[
        (CONE, "cone"),
        (MOCAP_STALE, "mocap-stale"),
        (MOCAP_INVALID, "mocap-invalid"),
        (MOCAP_NONFINITE, "mocap-nonfinite"),
        (GUIDANCE_SILENT, "guidance-silent"),
        (SETPOINT_NONFINITE, "setpoint-nonfinite"),
        (SETPOINT_LIMITS, "setpoint-limits"),
        (OPERATOR_HOLD, "operator-hold"),
        (OPERATOR_ABORT, "operator-abort"),
        (BELOW_TARGET, "below-target"),
        (VEHICLE_LINK, "vehicle-link"),
        (GEOFENCE, "geofence"),
        (MOCAP_FROZEN, "mocap-frozen"),
        (MOCAP_JUMP, "mocap-jump"),
        (VEHICLE_MODE, "vehicle-mode"),
        (VEHICLE_FAILSAFE, "vehicle-failsafe"),
        (CLOSING_SPEED, "closing-speed"),
        (ESCALATED, "escalated"),
        (SETPOINT_INVALID, "setpoint-invalid"),
    ];
    /// The names of the bits set in `bits`.
    pub fn names(bits: u32) -> Vec<&'static str> {
        NAMES
            .iter()
            .filter(|(b, _)| bits & b != 0)
            .map(|(_, n)| *n)
            .collect()
    }
}

/// `perch/v1/<ns>/safety/verdict`: what safety concluded, and why.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.Verdict")]
#[repr(C)]
pub struct Verdict {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `seq` of the last setpoint considered (0 if none).
    pub setpoint_seq: u64,
    /// `seq` of the last frame considered (0 if none).
    pub frame_seq: u64,
    /// Age of the last frame at the verdict (now - capture), ns; `u64::MAX` when none.
    pub frame_age_ns: u64,
    /// Age of the last setpoint at the verdict (now - publish), ns; `u64::MAX` when none.
    pub setpoint_age_ns: u64,
    /// H_tf (eq. 27): horizontal target-follower distance, metres (NaN when unknown).
    #[serde(deserialize_with = "f64_or_nan")]
    pub h_tf: f64,
    /// H_b(z_r) (eq. 28): the cone bound at the current z_r, metres (NaN when unknown).
    #[serde(deserialize_with = "f64_or_nan")]
    pub h_b: f64,
    /// z_r measured, metres (NaN when unknown).
    #[serde(deserialize_with = "f64_or_nan")]
    pub z_r: f64,
    /// Bits of [`reason`] behind a Hold or Abort (0 when Safe).
    pub reasons: u32,
    /// [`SafetyState`] as u8.
    pub state: u8,
    /// [`Phase`](crate::Phase) as u8 of the last setpoint considered (meaningful when `setpoint_age_ns` is
    /// not `u64::MAX`): where the landing stood when guidance last spoke. A restarted guidance reads it to
    /// take over a landing its predecessor was flying (see perch-guidance's `take_over`).
    pub guidance_phase: u8,
    /// [`Law`](crate::Law) as u8 of the last setpoint considered (as `guidance_phase`).
    pub guidance_law: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 1],
    /// The low 32 bits of the `id` of the last operator request safety applied (0 when none
    /// since it started): its acknowledgement, as [`Setpoint::operator_ack`](crate::Setpoint::operator_ack) is guidance's.
    /// The verdict that carries it already reflects the request (an operator hold, an abort).
    #[serde(default)]
    pub operator_ack: u32,
    /// Explicit padding, always 0.
    #[serde(default)]
    pub _pad2: [u8; 4],
}

/// `perch/v1/<ns>/safety/command`: what the link may send, and nothing else.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.Command")]
#[repr(C)]
pub struct Command {
    /// This publisher's sequence number.
    pub seq: u64,
    /// `seq` of the guidance setpoint it approves (0 for a hold made by safety).
    pub setpoint_seq: u64,
    /// The guidance tick deadline of that setpoint, or the time safety made the hold, ns.
    pub origin_ns: u64,
    /// When guidance published that setpoint, CLOCK_MONOTONIC ns (0 for a hold made by
    /// safety): the start of the setpoint's two hops (guidance to safety to the link).
    pub setpoint_publish_ns: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `seq` of the verdict this command was issued under.
    pub verdict_seq: u64,
    /// `[target, follower]`.
    pub vehicles: [VehicleSetpoint; VEHICLES],
    /// The reference the command carries (copied from guidance, or the held state).
    pub reference: Reference,
    /// [`SafetyState`] as u8.
    pub state: u8,
    /// [`CommandSource`] as u8.
    pub source: u8,
    /// [`Phase`](crate::Phase) as u8 (of the setpoint approved, or `Hold`/`Abort`).
    pub phase: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
}
