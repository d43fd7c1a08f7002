//! What a vehicle tells the link: pure state, fed by the receiver thread.

use crate::wire::{Damage, Reject};
use mavlink::dialects::common::{MavCmd, MavMessage, MavModeFlag, MavResult};
use mavlink::MavHeader;

/// What became of one incoming message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Incoming {
    /// A HEARTBEAT of the vehicle's autopilot; `changed` when armed, mode, base mode or system
    /// status differ from the previous one (or it is the first).
    Heartbeat {
        /// Something in it changed.
        changed: bool,
    },
    /// An EXTENDED_SYS_STATE of the autopilot; `changed` when the landed state differs.
    LandedState {
        /// The landed state changed.
        changed: bool,
    },
    /// A STATUSTEXT of the vehicle (to log).
    StatusText,
    /// A COMMAND_ACK of the autopilot addressed to us (or to everyone).
    Ack {
        /// The command acknowledged.
        command: MavCmd,
        /// Its result.
        result: MavResult,
    },
    /// A TIMESYNC request of the autopilot (`tc1 == 0`): answer it.
    TimeSyncRequest {
        /// The requester's time, to echo.
        ts1: i64,
    },
    /// A TIMESYNC answer to one of our requests: `ts1` is our request time, `tc1` the vehicle's.
    TimeSyncAnswer {
        /// The vehicle's time when it answered, ns.
        tc1: i64,
        /// Our time when we asked, ns (CLOCK_MONOTONIC).
        ts1: i64,
    },
    /// A LOCAL_POSITION_NED of the autopilot (kept in [`Telemetry::local_position`]).
    LocalPosition,
    /// A PARAM_VALUE of one of [`perch_ipc::PREFLIGHT_PARAMS`] (kept in [`Telemetry::params`]).
    Param,
    /// From a system id other than the vehicle's: dropped and counted.
    Rejected {
        /// The sender's system id.
        system_id: u32,
    },
    /// From the vehicle, but nothing the link uses (other messages, other components'
    /// heartbeats).
    Ignored,
}

/// The vehicle's own LOCAL_POSITION_NED (its EKF2 estimate), kept for the logs and checks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LocalPosition {
    /// When it arrived, CLOCK_MONOTONIC ns (0: never).
    pub received_ns: u64,
    /// The vehicle's time stamp, ms since its boot.
    pub time_boot_ms: u32,
    /// NED position, m.
    pub position: [f32; 3],
    /// NED velocity, m/s.
    pub velocity: [f32; 3],
}

/// One vehicle's state as its messages describe it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Telemetry {
    /// The configured system id: messages from any other are rejected.
    pub system_id: u8,
    /// The autopilot's component id: only its HEARTBEAT and EXTENDED_SYS_STATE count.
    pub component_id: u8,
    /// When the last autopilot HEARTBEAT arrived, CLOCK_MONOTONIC ns (0: never).
    pub last_heartbeat_ns: u64,
    /// Autopilot HEARTBEATs received.
    pub heartbeats: u64,
    /// HEARTBEAT custom_mode.
    pub custom_mode: u32,
    /// HEARTBEAT base_mode.
    pub base_mode: u8,
    /// HEARTBEAT system_status.
    pub system_status: u8,
    /// Armed (base_mode has MAV_MODE_FLAG_SAFETY_ARMED).
    pub armed: bool,
    /// EXTENDED_SYS_STATE landed_state (0 = undefined, never heard).
    pub landed_state: u8,
    /// Messages from other system ids, dropped.
    pub rejected: u64,
    /// Datagrams from another address than the vehicle's (the configured one for udpout, the
    /// pinned one for udpin), dropped unread.
    pub foreign: u64,
    /// Times a learnt (udpin, udpbcast) peer address was pinned or moved.
    pub peer_changes: u64,
    /// Frames that failed to decode (CRC-valid but with a bad enum value or an unknown shape).
    pub undecodable: u64,
    /// Damaged stretches of received bytes: garbage, truncated frames, bad CRCs (or unknown
    /// message ids), unknown incompatibility flags (UDP; one per stretch of a datagram).
    pub damaged: u64,
    /// MAVLink 1 frames, refused.
    pub mavlink1: u64,
    /// Unsigned frames refused (`require_signed`).
    pub unsigned: u64,
    /// Signed frames whose signature did not verify (wrong key, tampered, replayed).
    pub bad_signature: u64,
    /// The last LOCAL_POSITION_NED of the autopilot.
    pub local_position: LocalPosition,
    /// The ground station's system id: COMMAND_ACKs addressed to another system are ignored
    /// (0: accept any).
    pub gcs_system_id: u8,
    /// The autopilot's HEARTBEAT: MAV_AUTOPILOT and MAV_TYPE (0 until heard).
    pub autopilot: u8,
    /// MAV_TYPE of the autopilot's HEARTBEAT.
    pub mav_type: u8,
    /// HEARTBEATs from another system id (a vehicle with the wrong MAV_SYS_ID), and the last id.
    pub foreign_heartbeats: u64,
    /// The system id of the last foreign HEARTBEAT (0: none).
    pub foreign_system_id: u8,
    /// LOCAL_POSITION_NED messages received.
    pub local_positions: u64,
    /// The parameters of [`perch_ipc::PREFLIGHT_PARAMS`] the vehicle reported.
    pub params: [perch_ipc::ParamReading; perch_ipc::PREFLIGHT_PARAM_COUNT],
}

impl Telemetry {
    /// The state of a vehicle not heard yet.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            ..Default::default()
        }
    }

    /// Takes one decoded message received at `now_ns`.
    pub fn on_message(&mut self, header: &MavHeader, msg: &MavMessage, now_ns: u64) -> Incoming {
        if header.system_id != u32::from(self.system_id) {
            self.rejected += 1;
            if matches!(msg, MavMessage::HEARTBEAT(_)) {
                self.foreign_heartbeats += 1;
                self.foreign_system_id = header.system_id as u8;
            }
            return Incoming::Rejected {
                system_id: header.system_id,
            };
        }
        let autopilot = header.component_id == self.component_id;
        match msg {
            MavMessage::HEARTBEAT(hb) if autopilot => {
                let base_mode = hb.base_mode.bits();
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let system_status = hb.system_status as u8;
                let changed = self.heartbeats == 0
                    || self.custom_mode != hb.custom_mode
                    || self.base_mode != base_mode
                    || self.system_status != system_status
                    || self.armed != armed;
                self.heartbeats += 1;
                self.last_heartbeat_ns = now_ns;
                self.custom_mode = hb.custom_mode;
                self.base_mode = base_mode;
                self.system_status = system_status;
                self.armed = armed;
                self.autopilot = hb.autopilot as u8;
                self.mav_type = hb.mavtype as u8;
                Incoming::Heartbeat { changed }
            }
            MavMessage::EXTENDED_SYS_STATE(s) if autopilot => {
                let landed = s.landed_state as u8;
                let changed = landed != self.landed_state;
                self.landed_state = landed;
                Incoming::LandedState { changed }
            }
            MavMessage::STATUSTEXT(_) => Incoming::StatusText,
            MavMessage::COMMAND_ACK(a)
                if autopilot
                    && (a.target_system == 0
                        || self.gcs_system_id == 0
                        || a.target_system == self.gcs_system_id) =>
            {
                Incoming::Ack {
                    command: a.command,
                    result: a.result,
                }
            }
            MavMessage::TIMESYNC(t) if autopilot => {
                if t.tc1 == 0 {
                    Incoming::TimeSyncRequest { ts1: t.ts1 }
                } else {
                    Incoming::TimeSyncAnswer {
                        tc1: t.tc1,
                        ts1: t.ts1,
                    }
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) if autopilot => {
                self.local_position = LocalPosition {
                    received_ns: now_ns,
                    time_boot_ms: p.time_boot_ms,
                    position: [p.x, p.y, p.z],
                    velocity: [p.vx, p.vy, p.vz],
                };
                self.local_positions += 1;
                Incoming::LocalPosition
            }
            MavMessage::PARAM_VALUE(v) if autopilot => {
                match crate::param::decode_param_value(v, crate::param::bytewise(self.autopilot)) {
                    Some((slot, value)) => {
                        self.params[slot] = perch_ipc::ParamReading {
                            value,
                            received_ns: now_ns,
                            param_type: v.param_type as u8,
                            _pad: [0; 7],
                        };
                        Incoming::Param
                    }
                    None => Incoming::Ignored,
                }
            }
            _ => Incoming::Ignored,
        }
    }

    /// Counts a frame that did not decode.
    pub fn on_undecodable(&mut self) {
        self.undecodable += 1;
    }

    /// Counts a damaged stretch of received bytes.
    pub fn on_damage(&mut self, _d: Damage) {
        self.damaged += 1;
    }

    /// Counts a CRC-valid frame the link refused.
    pub fn on_reject(&mut self, r: &Reject) {
        match r {
            Reject::Mavlink1(_) => self.mavlink1 += 1,
            Reject::Unsigned(_) => self.unsigned += 1,
            Reject::BadSignature(_) => self.bad_signature += 1,
            Reject::Undecodable { .. } => self.undecodable += 1,
        }
    }

    /// Everything received and not used: strangers (other systems, other addresses), damaged
    /// bytes and refused frames.
    pub fn refused(&self) -> u64 {
        self.rejected
            + self.foreign
            + self.undecodable
            + self.damaged
            + self.mavlink1
            + self.unsigned
            + self.bad_signature
    }

    /// True when an autopilot HEARTBEAT arrived within `timeout_ns` of `now_ns`.
    pub fn link_ok(&self, now_ns: u64, timeout_ns: u64) -> bool {
        self.last_heartbeat_ns != 0 && now_ns.saturating_sub(self.last_heartbeat_ns) <= timeout_ns
    }
}
