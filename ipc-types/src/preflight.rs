//! `link/preflight`: what `perch preflight` needs from the vehicles that only the link can
//! read (the link owns the vehicles' MAVLink endpoints): the PX4 parameters that matter (read
//! with PARAM_REQUEST_READ), the heartbeat's autopilot, heartbeats from a system id other than
//! the configured one, the vehicle's own LOCAL_POSITION_NED and the TIMESYNC round trip.

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::VEHICLES;

/// The PX4 parameters the link reads from each vehicle, in the slot order of
/// [`VehicleReport::params`]. The values perch needs and why are `perch preflight`'s.
pub const PREFLIGHT_PARAMS: [&str; PREFLIGHT_PARAM_COUNT] = [
    "MAV_SYS_ID",
    "EKF2_EV_CTRL",
    "EKF2_HGT_REF",
    "EKF2_EV_DELAY",
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_RC_IN_MODE",
    "COM_DISARM_LAND",
    "COM_DISARM_PRFLT",
    "MPC_Z_VEL_MAX_DN",
    "MPC_Z_VEL_MAX_UP",
    "MPC_XY_VEL_MAX",
    "MPC_LAND_SPEED",
];
/// How many parameters [`PREFLIGHT_PARAMS`] names.
pub const PREFLIGHT_PARAM_COUNT: usize = 13;

/// One parameter as the vehicle reported it (PARAM_VALUE).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ParamReading {
    /// The value (an INT32 parameter decoded from PX4's bytewise encoding).
    pub value: f64,
    /// When its PARAM_VALUE arrived, CLOCK_MONOTONIC ns (0: not read yet).
    pub received_ns: u64,
    /// MAV_PARAM_TYPE of the PARAM_VALUE (0: not read yet).
    pub param_type: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
}

impl ParamReading {
    /// True once the vehicle answered.
    pub fn is_read(&self) -> bool {
        self.received_ns != 0
    }
}

/// One vehicle as the pre-flight check needs it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct VehicleReport {
    /// The vehicle's LOCAL_POSITION_NED (its EKF2 estimate), NED m.
    pub local_position: [f64; 3],
    /// When it arrived, CLOCK_MONOTONIC ns (0: never).
    pub local_position_ns: u64,
    /// LOCAL_POSITION_NED messages received.
    pub local_positions: u64,
    /// The last TIMESYNC round trip, ns (0: none yet).
    pub timesync_rtt_ns: u64,
    /// The smallest and the largest TIMESYNC round trip so far, ns.
    pub timesync_rtt_min_ns: u64,
    /// The largest TIMESYNC round trip so far, ns.
    pub timesync_rtt_max_ns: u64,
    /// TIMESYNC round trips measured.
    pub timesyncs: u64,
    /// HEARTBEATs on this link from a system id other than the configured one.
    pub foreign_heartbeats: u64,
    /// PARAM_REQUEST_READs sent.
    pub param_requests: u64,
    /// The system id of the last of those foreign heartbeats (0: none).
    pub foreign_system_id: u8,
    /// MAV_AUTOPILOT of the vehicle's heartbeat (12 = PX4; 0 until heard).
    pub autopilot: u8,
    /// MAV_TYPE of the vehicle's heartbeat.
    pub mav_type: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
    /// [`PREFLIGHT_PARAMS`] in order.
    pub params: [ParamReading; PREFLIGHT_PARAM_COUNT],
}

/// `perch/v1/<ns>/link/preflight`: both vehicles' reports, at 2 Hz.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.LinkPreflight")]
#[repr(C)]
pub struct LinkPreflight {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `[target, follower]`.
    pub vehicles: [VehicleReport; VEHICLES],
}
