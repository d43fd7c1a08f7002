//! What guidance publishes: the setpoints of both vehicles and the relative reference
//! (`guidance/setpoint`), with the law, the phase and how it took the operator's last request.

use super::{ack, VEHICLES};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

wire_enum!(
    /// The guidance law that produced a reference.
    Law {
        /// Paper eq. 11: bang-bang on the relative acceleration.
        BangBang = 0 => "bang-bang",
        /// Paper eqs. 13-16: bang-zero-bang with a relative velocity bound.
        BangZeroBang = 1 => "bang-zero-bang",
        /// Beyond the paper: jerk-limited time-optimal with feed-forward.
        JerkLimited = 2 => "jerk-limited",
    }
);

wire_enum!(
    /// The phase of the landing manoeuvre, published in every setpoint.
    Phase {
        /// Nothing commanded yet: both vehicles hold where they are.
        Idle = 0 => "idle",
        /// Target to its hover set-point, follower to z_r(t0) above it.
        Positioning = 1 => "positioning",
        /// Both settled: a landing may start.
        Ready = 2 => "ready",
        /// The law runs.
        Landing = 3 => "landing",
        /// Safety said hold: the reference is at rest, z_r^o held.
        Hold = 4 => "hold",
        /// Contact detected.
        Touchdown = 5 => "touchdown",
        /// Follower disarmed on the platform.
        Landed = 6 => "landed",
        /// Climbing to / holding a safe separation above the carrier.
        Abort = 7 => "abort",
    }
);

wire_enum!(
    /// What guidance made of an operator request ([`Setpoint::operator_outcome`]).
    RequestOutcome {
        /// No request handled since guidance started.
        None = 0 => "none",
        /// Accepted: the state machine took it.
        Accepted = 1 => "accepted",
        /// Refused (not now in this phase, or not a valid request): guidance logs why.
        Refused = 2 => "refused",
    }
);

/// One vehicle's position setpoint, as it will go into SET_POSITION_TARGET_LOCAL_NED.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct VehicleSetpoint {
    /// Position set-point, NED, metres.
    pub position: [f64; 3],
    /// Velocity feed-forward, NED, m/s (ignored when `type_mask` says so).
    pub velocity: [f64; 3],
    /// Acceleration feed-forward, NED, m/s² (ignored when `type_mask` says so).
    pub accel: [f64; 3],
    /// Heading set-point, radians from north.
    pub yaw: f64,
    /// MAVLink POSITION_TARGET_TYPEMASK: 2552 position only, 2048 with velocity and acceleration.
    pub type_mask: u16,
    /// 1 when this setpoint should be sent, 0 when the vehicle gets nothing.
    pub valid: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
}

impl VehicleSetpoint {
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(&self.velocity)
            .chain(&self.accel)
            .all(|v| v.is_finite())
            && self.yaw.is_finite()
    }
}

/// The relative vertical reference state of the paper (eqs. 7-9, 17-18).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Reference {
    /// z_r^o: relative position reference, metres, >= 0 (follower above target).
    pub z_r: f64,
    /// dz_r^o: relative velocity reference, m/s (negative when closing).
    pub dz_r: f64,
    /// u = ddz_r^o: relative acceleration command, m/s².
    pub u: f64,
    /// Relative jerk (jerk-limited law only), m/s³.
    pub jerk: f64,
}

/// `perch/v1/<ns>/guidance/setpoint`: the 50 Hz output of guidance.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.Setpoint")]
#[repr(C)]
pub struct Setpoint {
    /// This publisher's sequence number.
    pub seq: u64,
    /// The guidance tick (100 Hz) that produced it.
    pub tick: u64,
    /// The absolute deadline of that tick, CLOCK_MONOTONIC ns (latency is measured from here).
    pub tick_ns: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `seq` of the mocap frame it was computed from (0 if none yet).
    pub frame_seq: u64,
    /// Capture time of that frame, CLOCK_MONOTONIC ns.
    pub frame_capture_ns: u64,
    /// `[target, follower]`.
    pub vehicles: [VehicleSetpoint; VEHICLES],
    /// The relative reference state.
    pub reference: Reference,
    /// [`Phase`] as u8.
    pub phase: u8,
    /// [`Law`] as u8.
    pub law: u8,
    /// [`RequestOutcome`] as u8 of the operator request named by `operator_ack`.
    #[serde(default)]
    pub operator_outcome: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 1],
    /// The low 32 bits of the `id` of the last operator request guidance handled (0 when none
    /// since it started): the operator's acknowledgement. Fills what was padding, so the
    /// layout and the size are v1's.
    #[serde(default)]
    pub operator_ack: u32,
}

impl Setpoint {
    /// Whether this setpoint acknowledges the operator request `id`, and how guidance took it.
    pub fn acknowledges(&self, id: u64) -> Option<RequestOutcome> {
        (self.operator_ack == ack(id))
            .then(|| RequestOutcome::try_from(self.operator_outcome).ok())
            .flatten()
            .filter(|o| *o != RequestOutcome::None)
    }
}
