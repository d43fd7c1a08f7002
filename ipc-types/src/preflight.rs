//! What `perch preflight` needs from the processes, published by each process about itself so
//! that the check never reads another process's configuration:
//! - `link/preflight` ([`LinkPreflight`]): what only the link can read from the vehicles (it owns
//!   their MAVLink endpoints): the configured system id, the PX4 parameters that matter (read
//!   with PARAM_REQUEST_READ), the heartbeat's autopilot, heartbeats from a system id other than
//!   the configured one, the vehicle's own LOCAL_POSITION_NED and the TIMESYNC round trip.
//! - `mocap/facts` ([`MocapFacts`]): how mocap reads Motive: the command address, the NatNet
//!   version, the up axis and the two rigid bodies.
//! - `guidance/facts` ([`GuidanceFacts`]): the speeds guidance may command and the contact
//!   geometry, which PX4's limits and the resting vehicles are checked against.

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
    /// The system id the link is configured with for this vehicle (0: no such vehicle
    /// configured; MAVLink system ids start at 1).
    pub system_id: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 4],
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

/// Bytes of a [`FactText`].
pub const FACT_TEXT_BYTES: usize = 64;

/// A fixed-size, NUL-padded UTF-8 text of a facts message (a rigid body's name in Motive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FactText {
    bytes: [u8; FACT_TEXT_BYTES],
}

impl FactText {
    /// The text, or `None` when it does not fit in [`FACT_TEXT_BYTES`] or holds a NUL byte.
    pub fn new(s: &str) -> Option<Self> {
        if s.len() > FACT_TEXT_BYTES || s.as_bytes().contains(&0) {
            return None;
        }
        let mut bytes = [0u8; FACT_TEXT_BYTES];
        bytes[..s.len()].copy_from_slice(s.as_bytes());
        Some(Self { bytes })
    }
    /// The text (`None`: invalid UTF-8 from a foreign writer).
    pub fn as_str(&self) -> Option<&str> {
        let end = self
            .bytes
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(FACT_TEXT_BYTES);
        std::str::from_utf8(&self.bytes[..end]).ok()
    }
    /// True when no text was set.
    pub fn is_empty(&self) -> bool {
        self.bytes[0] == 0
    }
}

impl Default for FactText {
    fn default() -> Self {
        Self {
            bytes: [0; FACT_TEXT_BYTES],
        }
    }
}

impl Serialize for FactText {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str().unwrap_or("?"))
    }
}

/// [`MocapFacts::up_axis`]: Motive streams Y up (its default).
pub const UP_AXIS_Y: u8 = b'y';
/// [`MocapFacts::up_axis`]: Motive streams Z up.
pub const UP_AXIS_Z: u8 = b'z';

/// One rigid body as mocap is configured to pick it from Motive's frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct BodyFact {
    /// Motive's streaming id (when [`BodyFact::by_name`] is 0).
    pub id: i32,
    /// 1: the body is given by its name in Motive ([`BodyFact::name`]), mapped to an id by
    /// MODELDEF; 0: by its id.
    pub by_name: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 3],
    /// The rigid body's name in Motive (empty when given by id).
    pub name: FactText,
}

/// `perch/v1/<ns>/mocap/facts`: how mocap reads Motive, at 1 Hz (history 1, so a late
/// subscriber has it at once).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.MocapFacts")]
#[repr(C)]
pub struct MocapFacts {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Motive's command address: the IP as 16 bytes (an IPv4 address mapped into IPv6,
    /// `::ffff:a.b.c.d`).
    pub command_ip: [u8; 16],
    /// Motive's command port (0: no command channel, mocap only listens, or not a live source).
    pub command_port: u16,
    /// The configured NatNet version `[major, minor]` (`[0, 0]`: "auto", SERVERINFO's).
    pub natnet_version: [u8; 2],
    /// The up axis mocap converts from: [`UP_AXIS_Y`] or [`UP_AXIS_Z`].
    pub up_axis: u8,
    /// 1: a live source (Motive over UDP); 0: a replay of a capture or a recording.
    pub live: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
    /// `[target, follower]`.
    pub bodies: [BodyFact; VEHICLES],
}

impl MocapFacts {
    /// Motive's command address, when mocap has a command channel.
    pub fn command_server(&self) -> Option<std::net::SocketAddr> {
        if self.command_port == 0 {
            return None;
        }
        let v6 = std::net::Ipv6Addr::from(self.command_ip);
        let ip = match v6.to_ipv4_mapped() {
            Some(v4) => std::net::IpAddr::V4(v4),
            None => std::net::IpAddr::V6(v6),
        };
        Some(std::net::SocketAddr::new(ip, self.command_port))
    }

    /// Sets [`MocapFacts::command_ip`] and [`MocapFacts::command_port`] from an address.
    pub fn set_command_server(&mut self, server: std::net::SocketAddr) {
        self.command_ip = match server.ip() {
            std::net::IpAddr::V4(v4) => v4.to_ipv6_mapped().octets(),
            std::net::IpAddr::V6(v6) => v6.octets(),
        };
        self.command_port = server.port();
    }
}

/// `perch/v1/<ns>/guidance/facts`: the speeds guidance may command and the contact geometry,
/// at 1 Hz (history 1). Speeds are magnitudes, m/s.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.GuidanceFacts")]
#[repr(C)]
pub struct GuidanceFacts {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// The highest relative descent speed any of the laws may command from the configured
    /// start, m/s: the largest of the three below.
    pub descent_mps: f64,
    /// Bang-bang's peak descent speed from the start height at rest (its switching point).
    pub bang_bang_mps: f64,
    /// Bang-zero-bang's speed bound (`vmax`).
    pub bang_zero_bang_mps: f64,
    /// The jerk-limited law's speed bound (`vmax`).
    pub jerk_limited_mps: f64,
    /// The start height `z_r(t_0)` above the platform the laws start from, m.
    pub start_z_r_m: f64,
    /// Positioning's climb speed (the take-off and the abort), m/s.
    pub climb_mps: f64,
    /// Positioning's horizontal speed, m/s.
    pub horizontal_mps: f64,
    /// `z_r` of the rigid-body origins at contact: `platform_height_m + gear_offset_m`, m.
    pub contact_z_r_m: f64,
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::Topic;
    use std::mem::size_of;

    #[test]
    fn the_facts_services_are_named_and_the_messages_fixed_without_hidden_padding() {
        assert_eq!(
            Topic::MocapFacts.service_name("x"),
            "perch/v1/x/mocap/facts"
        );
        assert_eq!(
            Topic::GuidanceFacts.service_name("x"),
            "perch/v1/x/guidance/facts"
        );
        assert_eq!(size_of::<BodyFact>(), 4 + 1 + 3 + FACT_TEXT_BYTES);
        assert_eq!(
            size_of::<MocapFacts>(),
            8 + 8 + 16 + 2 + 2 + 1 + 1 + 2 + 2 * size_of::<BodyFact>()
        );
        assert_eq!(size_of::<GuidanceFacts>(), 10 * 8);
        // the system id took a byte of the padding: the report's size is unchanged
        assert_eq!(size_of::<VehicleReport>(), 3 * 8 + 8 * 8 + 8 + 13 * 24);
    }

    #[test]
    fn the_command_address_and_names_survive_shared_memory_encoding() {
        let mut f = MocapFacts::default();
        assert_eq!(f.command_server(), None, "port 0: no command channel");
        for a in ["10.0.0.5:1510", "[fe80::1]:1600"] {
            f.set_command_server(a.parse().unwrap());
            assert_eq!(f.command_server(), Some(a.parse().unwrap()));
        }
        let n = FactText::new("CARRIER-1").unwrap();
        assert_eq!(n.as_str(), Some("CARRIER-1"));
        assert!(FactText::default().is_empty());
        assert!(FactText::new(&"x".repeat(FACT_TEXT_BYTES)).is_some());
        assert!(FactText::new(&"x".repeat(FACT_TEXT_BYTES + 1)).is_none());
        assert!(FactText::new("a\0b").is_none());
    }
}
