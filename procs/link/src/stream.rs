//! The offboard setpoint stream: what goes to each vehicle for each approved command, and the
//! link hold when approved commands stop. Pure: time is passed in.

use crate::encode::{check_setpoint, hold_of, EncodeError};
use perch_ipc::{Command, VehicleSetpoint, VEHICLES};

/// What a command means for one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slot {
    /// Send this setpoint.
    Send(VehicleSetpoint),
    /// Safety approved nothing for this vehicle (`valid = 0`): send nothing.
    Nothing,
    /// The setpoint cannot be sent (non-finite, bad type mask): nothing is sent, the error is
    /// counted, and the vehicle's hold position stays the last good one.
    Refused(EncodeError),
}

/// What became of one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// A fresh command: one slot per vehicle. `resumed` when it ends a link hold.
    Fresh {
        /// Per vehicle, by index.
        slots: [Slot; VEHICLES],
        /// It ended a link hold.
        resumed: bool,
    },
    /// Older than the command timeout on arrival (a stale sample, e.g. the history of a dead
    /// safety process): not sent, not a hold position, counted.
    Stale {
        /// Its age, ns.
        age_ns: u64,
    },
}

/// What the stream wants at a tick of the 20 ms grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The hold started at this tick (log it once, count it).
    pub entered_hold: bool,
    /// Hold setpoints to send now, per vehicle.
    pub send: [Option<VehicleSetpoint>; VEHICLES],
}

/// The stream's state. A link hold starts when no fresh command has arrived for the timeout;
/// while it lasts every tick (50 Hz) repeats, for each vehicle, the position and yaw of the last
/// approved setpoint with zero feed-forward. A vehicle whose last command said `valid = 0`, or
/// that never had an approved setpoint, gets nothing: the link never invents a setpoint.
#[derive(Debug, Clone)]
pub struct SetpointStream {
    timeout_ns: u64,
    last_command_ns: Option<u64>,
    approved: [Option<VehicleSetpoint>; VEHICLES],
    holding: bool,
    holds: u64,
}

impl SetpointStream {
    /// A stream with the command timeout `timeout_ns`.
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            last_command_ns: None,
            approved: [None; VEHICLES],
            holding: false,
            holds: 0,
        }
    }

    /// Takes one command received at `now_ns`. Its age is taken from its publish time (its origin
    /// when that is 0).
    pub fn on_command(&mut self, cmd: &Command, now_ns: u64) -> CommandOutcome {
        let stamp = if cmd.publish_ns != 0 {
            cmd.publish_ns
        } else {
            cmd.origin_ns
        };
        let age_ns = now_ns.saturating_sub(stamp);
        if age_ns > self.timeout_ns {
            return CommandOutcome::Stale { age_ns };
        }
        let mut slots = [Slot::Nothing; VEHICLES];
        for (i, sp) in cmd.vehicles.iter().enumerate() {
            slots[i] = if sp.valid == 0 {
                self.approved[i] = None;
                Slot::Nothing
            } else {
                match check_setpoint(sp) {
                    Ok(_) => {
                        self.approved[i] = Some(*sp);
                        Slot::Send(*sp)
                    }
                    Err(e) => Slot::Refused(e),
                }
            };
        }
        self.last_command_ns = Some(now_ns);
        let resumed = self.holding;
        self.holding = false;
        CommandOutcome::Fresh { slots, resumed }
    }

    /// A tick of the 20 ms grid at `now_ns`.
    pub fn on_tick(&mut self, now_ns: u64) -> TickOutcome {
        let mut out = TickOutcome {
            entered_hold: false,
            send: [None; VEHICLES],
        };
        let Some(last) = self.last_command_ns else {
            return out;
        };
        if now_ns.saturating_sub(last) < self.timeout_ns {
            return out;
        }
        if !self.holding {
            self.holding = true;
            self.holds += 1;
            out.entered_hold = true;
        }
        for (slot, approved) in out.send.iter_mut().zip(&self.approved) {
            *slot = approved.as_ref().map(hold_of);
        }
        out
    }

    /// True while commands have stopped (a hold is running).
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// True while vehicle `index` is being held (a hold runs and it has a position to hold).
    pub fn holding_vehicle(&self, index: usize) -> bool {
        self.holding && self.approved.get(index).is_some_and(|a| a.is_some())
    }

    /// Hold episodes so far.
    pub fn holds(&self) -> u64 {
        self.holds
    }

    /// The last approved setpoint of vehicle `index` (what a hold repeats).
    pub fn approved(&self, index: usize) -> Option<VehicleSetpoint> {
        self.approved.get(index).copied().flatten()
    }
}
