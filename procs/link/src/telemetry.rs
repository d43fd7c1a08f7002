//! What a vehicle tells the link: pure state, fed by the receiver thread.

use mavlink::dialects::common::{MavMessage, MavModeFlag};
use mavlink::MavHeader;

/// What became of one incoming message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
    /// From a system id other than the vehicle's: dropped and counted.
    Rejected {
        /// The sender's system id.
        system_id: u32,
    },
    /// From the vehicle, but nothing the link uses (other messages, other components'
    /// heartbeats).
    Ignored,
}

/// One vehicle's state as its messages describe it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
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
    /// Frames that failed to decode (CRC-valid but with a bad enum value or an unknown id).
    pub undecodable: u64,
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
                Incoming::Heartbeat { changed }
            }
            MavMessage::EXTENDED_SYS_STATE(s) if autopilot => {
                let landed = s.landed_state as u8;
                let changed = landed != self.landed_state;
                self.landed_state = landed;
                Incoming::LandedState { changed }
            }
            MavMessage::STATUSTEXT(_) => Incoming::StatusText,
            _ => Incoming::Ignored,
        }
    }

    /// Counts a frame that did not decode.
    pub fn on_undecodable(&mut self) {
        self.undecodable += 1;
    }

    /// True when an autopilot HEARTBEAT arrived within `timeout_ns` of `now_ns`.
    pub fn link_ok(&self, now_ns: u64, timeout_ns: u64) -> bool {
        self.last_heartbeat_ns != 0 && now_ns.saturating_sub(self.last_heartbeat_ns) <= timeout_ns
    }
}
