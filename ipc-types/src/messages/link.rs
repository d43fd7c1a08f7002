//! What the link publishes: each vehicle's heartbeat, mode, armed and landed state, link
//! health and offboard protocol state (`link/vehicles`).

use super::VEHICLES;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

wire_enum!(
    /// Where the link's offboard protocol stands with one vehicle.
    FlightState {
        /// Nothing requested: the link streams (if it has approved setpoints) and waits.
        Idle = 0 => "idle",
        /// Streaming setpoints before asking for OFFBOARD (PX4 wants proof of life first).
        Streaming = 1 => "streaming",
        /// OFFBOARD requested (MAV_CMD_DO_SET_MODE), waiting for the ACK and the heartbeat.
        RequestingOffboard = 2 => "requesting-offboard",
        /// Arming requested (MAV_CMD_COMPONENT_ARM_DISARM), waiting for the ACK and the heartbeat.
        Arming = 3 => "arming",
        /// Armed and in OFFBOARD: the vehicle flies the setpoints.
        Flying = 4 => "flying",
        /// Disarm (or land) requested after touchdown or a stop.
        Disarming = 5 => "disarming",
        /// Disarmed after a flight.
        Done = 6 => "done",
        /// The vehicle left OFFBOARD on its own (pilot, failsafe): reported, not taken back.
        LeftOffboard = 7 => "left-offboard",
        /// The vehicle refused (ACK denied) after every retry.
        Refused = 8 => "refused",
    }
);

/// One vehicle as the link sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct VehicleState {
    /// When the last HEARTBEAT arrived, CLOCK_MONOTONIC ns (0: never).
    pub last_heartbeat_ns: u64,
    /// Heartbeats received.
    pub heartbeats: u64,
    /// SET_POSITION_TARGET_LOCAL_NED sent.
    pub setpoints_sent: u64,
    /// Vision messages sent.
    pub vision_sent: u64,
    /// Frames received from unexpected system ids, or undecodable, dropped and counted.
    pub rejected: u64,
    /// HEARTBEAT custom_mode (PX4: main mode << 16 | sub mode << 24).
    pub custom_mode: u32,
    /// The MAVLink system id of the vehicle.
    pub system_id: u8,
    /// HEARTBEAT base_mode.
    pub base_mode: u8,
    /// HEARTBEAT system_status (MAV_STATE).
    pub system_status: u8,
    /// 1 when armed (base_mode has MAV_MODE_FLAG_SAFETY_ARMED).
    pub armed: u8,
    /// EXTENDED_SYS_STATE landed_state (MAV_LANDED_STATE, 0 undefined).
    pub landed_state: u8,
    /// 1 when a heartbeat arrived within the link's loss timeout.
    pub link_ok: u8,
    /// 1 when the link is repeating its last approved position because commands stopped.
    pub link_hold: u8,
    /// [`FlightState`] of the link's offboard protocol for this vehicle, as u8.
    pub flight: u8,
}

/// `perch/v1/<ns>/link/vehicles`: both vehicles' status.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.VehicleStatus")]
#[repr(C)]
pub struct VehicleStatus {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `[target, follower]`.
    pub vehicles: [VehicleState; VEHICLES],
    /// The low 32 bits of the `id` of the last operator request the link read (0 when none
    /// since it started): its acknowledgement, as [`Setpoint::operator_ack`](crate::Setpoint::operator_ack) is guidance's.
    /// The status that carries it already shows what a Start or a Stop did to the flights.
    pub operator_ack: u32,
    /// Explicit padding, always 0.
    pub _pad: [u8; 4],
}
