//! A PX4-like autopilot: commander (modes, arming, failsafes, auto-disarm), EKF2-like
//! external-vision estimator, the multicopter position controller (P position loop, PID velocity
//! loop, acceleration to thrust, tilt limit) and the land detector. It speaks its own types
//! ([`Command`] and [`CommandResult`], [`PositionTarget`], [`HeartbeatFields`]), not MAVLink's:
//! the MAVLink adapter (`mav`) translates, and makes the same calls ([`Px4::command`],
//! [`Px4::set_target`], [`Px4::vision`], [`Px4::heartbeat`]) a library test makes, so the rules
//! are tested once, without sockets.

use crate::config::Px4Params;
use crate::gravity::G;
use crate::physics::{Actuation, Body};
use crate::preset::Preset;
use nalgebra::Vector3;
use std::collections::VecDeque;

/// Message ids of the telemetry streams whose interval [`Command::SetMessageInterval`] may set:
/// ATTITUDE (30), LOCAL_POSITION_NED (32), EXTENDED_SYS_STATE (245).
pub const STREAMS: [u32; 3] = [30, 32, 245];
/// Default intervals of the [`STREAMS`], µs: ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz,
/// EXTENDED_SYS_STATE 5 Hz (engineering choice, near PX4's onboard-link defaults).
pub const DEFAULT_INTERVAL_US: [i64; 3] = [20_000, 33_333, 200_000];

/// A command to the autopilot (what a ground station's COMMAND_LONG asks, decoded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Arm (`arm`) or disarm; `force` disarms in the air too (PX4's magic number 21196).
    ArmDisarm {
        /// Arm when true, disarm when false.
        arm: bool,
        /// Disarm even when not landed.
        force: bool,
    },
    /// Change the mode to PX4's `main` (and `sub`) mode ([`main_mode`], [`auto_mode`]);
    /// `custom` says the request is in PX4's custom modes, the only ones it takes.
    SetMode {
        /// The request names a custom mode.
        custom: bool,
        /// PX4 main mode.
        main: u8,
        /// PX4 sub-mode (AUTO's).
        sub: u8,
    },
    /// Land where it is (AUTO.LAND).
    Land,
    /// Set the interval of a telemetry stream, as sent (checked here): a message id of
    /// [`STREAMS`], µs (-1 disables, 0 restores the default).
    SetMessageInterval {
        /// The stream's message id.
        message_id: f32,
        /// The interval, µs.
        interval_us: f32,
    },
    /// A command this autopilot does not handle.
    Unsupported,
}

/// The autopilot's answer to a [`Command`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandResult {
    /// Done.
    Accepted,
    /// Refused now, may succeed later (arming without a position, OFFBOARD without a stream).
    TemporarilyRejected,
    /// Refused: the arguments are not acceptable.
    Denied,
    /// Not a command (or a mode) this autopilot handles.
    Unsupported,
}

/// The frame a [`PositionTarget`] is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetFrame {
    /// The local NED frame (the only one the autopilot takes offboard).
    LocalNed,
    /// Any other frame, by its number on the wire.
    Other(u32),
}

/// An offboard position target as it reaches the autopilot: its addressee, its frame and the
/// fields to use (a field is used when it is `Some`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionTarget {
    /// The system it is for (0: any).
    pub target_system: u8,
    /// The component it is for (0: any).
    pub target_component: u8,
    /// Its frame.
    pub frame: TargetFrame,
    /// The acceleration is meant as a force (not supported, as in PX4).
    pub force: bool,
    /// Position, velocity, acceleration and yaw, each used when given.
    pub setpoint: OffboardSetpoint,
}

/// PX4 main modes (custom_mode bits 16-23).
pub mod main_mode {
    /// MANUAL.
    pub const MANUAL: u8 = 1;
    /// ALTCTL.
    pub const ALTCTL: u8 = 2;
    /// POSCTL.
    pub const POSCTL: u8 = 3;
    /// AUTO (sub-mode in bits 24-31).
    pub const AUTO: u8 = 4;
    /// OFFBOARD.
    pub const OFFBOARD: u8 = 6;
}

/// PX4 AUTO sub-modes (custom_mode bits 24-31).
pub mod auto_mode {
    /// AUTO.LOITER (hold).
    pub const LOITER: u8 = 3;
    /// AUTO.LAND.
    pub const LAND: u8 = 6;
}

/// MAV_LANDED_STATE values.
pub mod landed_state {
    /// On the ground.
    pub const ON_GROUND: u8 = 1;
    /// In the air.
    pub const IN_AIR: u8 = 2;
    /// Landing.
    pub const LANDING: u8 = 4;
}

/// The navigation state of the simulated commander.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// POSCTL (the boot mode; with no RC it holds the position where it was entered).
    Posctl,
    /// OFFBOARD: flies the setpoint stream.
    Offboard,
    /// AUTO.LOITER: holds the position where it was entered.
    Loiter,
    /// AUTO.LAND: descends at MPC_LAND_SPEED over the position where it was entered.
    Land,
    /// Descend (no position estimate): level, descends at MPC_LAND_SPEED on the height aid
    /// (PX4 reports it as AUTO.LAND).
    Descend,
}

impl Mode {
    /// PX4's custom_mode of this mode.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = match self {
            Mode::Posctl => (main_mode::POSCTL, 0),
            Mode::Offboard => (main_mode::OFFBOARD, 0),
            Mode::Loiter => (main_mode::AUTO, auto_mode::LOITER),
            Mode::Land | Mode::Descend => (main_mode::AUTO, auto_mode::LAND),
        };
        (main as u32) << 16 | (sub as u32) << 24
    }
    fn needs_position(self) -> bool {
        !matches!(self, Mode::Descend)
    }
}

/// Why the commander is in a failsafe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failsafe {
    /// The offboard setpoint stream stopped for COM_OF_LOSS_T.
    OffboardLoss,
    /// The local position estimate went invalid (vision lost).
    PositionLoss,
}

/// What the heartbeat says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatFields {
    /// PX4 custom_mode.
    pub custom_mode: u32,
    /// MAV_MODE_FLAG bits.
    pub base_mode: u8,
    /// MAV_STATE.
    pub system_status: u8,
    /// MAV_TYPE.
    pub mav_type: u8,
    /// Armed.
    pub armed: bool,
}

/// A setpoint PX4 refused to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SetpointRejected {
    /// Addressed to another system or component.
    #[error("setpoint addressed to system {system} component {component}, not this vehicle")]
    NotForMe {
        /// target_system.
        system: u8,
        /// target_component.
        component: u8,
    },
    /// A frame other than the local NED frame (its number on the wire).
    #[error("setpoint in frame {0}: only the local NED frame (MAV_FRAME_LOCAL_NED) is supported")]
    Frame(u32),
    /// The acceleration given as a force (FORCE_SET).
    #[error("setpoint with the acceleration as a force (FORCE_SET) is not supported")]
    Force,
    /// An axis (0 north, 1 east, 2 down) with neither a position nor a velocity.
    #[error("setpoint axis {0} has neither a position nor a velocity")]
    NoAxis(usize),
    /// A used field is not finite.
    #[error("setpoint has non-finite values")]
    NonFinite,
}

/// One accepted offboard setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardSetpoint {
    /// Position per axis (None: ignored).
    pub position: [Option<f64>; 3],
    /// Velocity (feed-forward, or the set-point of an axis without position).
    pub velocity: [Option<f64>; 3],
    /// Acceleration feed-forward.
    pub accel: [Option<f64>; 3],
    /// Yaw, rad.
    pub yaw: Option<f64>,
}

/// EKF2-like external-vision estimator.
#[derive(Debug, Clone)]
struct Estimator {
    p: Vector3<f64>,
    v: Vector3<f64>,
    yaw: f64,
    valid: bool,
    last_vision_ns: Option<u64>,
    /// (time, predicted position) at each update, to compare delayed measurements against.
    history: VecDeque<(u64, Vector3<f64>)>,
}

/// Position-control state (PX4 PositionControl).
#[derive(Debug, Clone, Copy)]
struct Control {
    vel_int: Vector3<f64>,
    vel_prev: Vector3<f64>,
    vel_dot: Vector3<f64>,
    thr_sp: Vector3<f64>,
    /// The velocity set-point of the last update (for the land detector).
    vel_sp: Vector3<f64>,
    flying: bool,
}

/// Complementary-filter gains of the vision fusion per measurement (position, velocity per
/// metre of innovation): about 12 rad/s of bandwidth, critically damped at 100 Hz vision.
const EV_GAIN_P: f64 = 0.25;
const EV_GAIN_V: f64 = 1.5;
/// Take-off: the setpoint must be this far above the estimate (m) or climb this fast (m/s).
const TAKEOFF_ALT_M: f64 = 0.2;
const TAKEOFF_VEL: f64 = 0.3;

/// The simulated PX4 of one vehicle.
#[derive(Debug, Clone)]
pub struct Px4 {
    /// MAV_SYS_ID.
    pub system_id: u8,
    /// MAV_COMP_ID of the autopilot (1).
    pub component_id: u8,
    params: Px4Params,
    preset: Preset,
    now_ns: u64,
    armed: bool,
    armed_ns: u64,
    mode: Mode,
    failsafe: Option<(Failsafe, u64)>,
    hold: Vector3<f64>,
    hold_yaw: f64,
    setpoint: Option<OffboardSetpoint>,
    last_setpoint_ns: Option<u64>,
    est: Estimator,
    ctl: Control,
    landed: bool,
    land_candidate_ns: Option<u64>,
    landed_ns: u64,
    took_off: bool,
    intervals_us: Vec<(u32, i64)>,
    texts: VecDeque<(u8, String)>,
    /// Setpoints refused (wrong target, frame, mask, non-finite).
    pub rejected_setpoints: u64,
    /// Vision messages refused (non-finite).
    pub rejected_vision: u64,
    /// Vision messages not fused because EKF2_EV_CTRL has no horizontal position bit.
    pub unfused_vision: u64,
}

impl Px4 {
    /// A disarmed PX4 in POSCTL with no position estimate yet.
    pub fn new(system_id: u8, params: Px4Params, preset: Preset) -> Self {
        Self {
            system_id,
            component_id: 1,
            params,
            preset,
            now_ns: 0,
            armed: false,
            armed_ns: 0,
            mode: Mode::Posctl,
            failsafe: None,
            hold: Vector3::zeros(),
            hold_yaw: 0.0,
            setpoint: None,
            last_setpoint_ns: None,
            est: Estimator {
                p: Vector3::zeros(),
                v: Vector3::zeros(),
                yaw: 0.0,
                valid: false,
                last_vision_ns: None,
                history: VecDeque::with_capacity(1100),
            },
            ctl: Control {
                vel_int: Vector3::zeros(),
                vel_prev: Vector3::zeros(),
                vel_dot: Vector3::zeros(),
                thr_sp: Vector3::zeros(),
                vel_sp: Vector3::zeros(),
                flying: false,
            },
            landed: true,
            land_candidate_ns: None,
            landed_ns: 0,
            took_off: false,
            intervals_us: Vec::new(),
            texts: VecDeque::new(),
            rejected_setpoints: 0,
            rejected_vision: 0,
            unfused_vision: 0,
        }
    }

    // ---------------------------------------------------------------- what the GCS sees

    /// The simulated clock (time since boot), ns.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }
    /// Armed.
    pub fn armed(&self) -> bool {
        self.armed
    }
    /// The navigation mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// The active failsafe, if any.
    pub fn failsafe(&self) -> Option<Failsafe> {
        self.failsafe.map(|f| f.0)
    }
    /// True when the local position estimate is valid.
    pub fn position_valid(&self) -> bool {
        self.est.valid
    }
    /// The estimate: position, velocity (NED), yaw.
    pub fn estimate(&self) -> (Vector3<f64>, Vector3<f64>, f64) {
        (self.est.p, self.est.v, self.est.yaw)
    }
    /// The land detector's verdict.
    pub fn landed(&self) -> bool {
        self.landed
    }
    /// MAV_LANDED_STATE.
    pub fn landed_state(&self) -> u8 {
        if self.landed {
            landed_state::ON_GROUND
        } else if matches!(self.mode, Mode::Land | Mode::Descend) {
            landed_state::LANDING
        } else {
            landed_state::IN_AIR
        }
    }
    /// The normalised collective thrust set-point.
    pub fn thrust_sp(&self) -> Vector3<f64> {
        self.ctl.thr_sp
    }
    /// The last accepted offboard setpoint.
    pub fn offboard_setpoint(&self) -> Option<OffboardSetpoint> {
        self.setpoint
    }
    /// The interval the GCS set for a message id (µs; -1 disabled), if it set one.
    pub fn message_interval_us(&self, msg_id: u32) -> Option<i64> {
        self.intervals_us
            .iter()
            .find(|(id, _)| *id == msg_id)
            .map(|(_, us)| *us)
    }
    /// The parameters.
    pub fn params(&self) -> &Px4Params {
        &self.params
    }
    /// Sets a parameter (PARAM_SET): checked against the table; effective at once, except
    /// MAV_SYS_ID, which PX4 applies at the next boot.
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), crate::params::ParamError> {
        crate::params::check_value(name, value)?;
        self.params.set(name, value);
        self.text(6, format!("param {name} = {value}"));
        Ok(())
    }
    fn ev_ctrl(&self) -> i64 {
        self.params.EKF2_EV_CTRL as i64
    }
    /// STATUSTEXTs to send (severity, text), oldest first.
    pub fn take_texts(&mut self) -> Vec<(u8, String)> {
        self.texts.drain(..).collect()
    }

    /// HEARTBEAT fields: PX4's custom_mode, base_mode with CUSTOM_MODE_ENABLED, the armed flag,
    /// STABILIZE + GUIDED (+ AUTO in auto modes), MAV_STATE standby / active / critical.
    pub fn heartbeat(&self) -> HeartbeatFields {
        let mut base: u8 = 1 | 16 | 8; // CUSTOM_MODE_ENABLED | STABILIZE | GUIDED
        if matches!(self.mode, Mode::Loiter | Mode::Land | Mode::Descend) {
            base |= 4;
        }
        if self.armed {
            base |= 128;
        }
        let system_status = if self.failsafe.is_some() {
            5 // CRITICAL
        } else if self.armed {
            4 // ACTIVE
        } else {
            3 // STANDBY
        };
        HeartbeatFields {
            custom_mode: self.mode.custom_mode(),
            base_mode: base,
            system_status,
            mav_type: self.preset.mav_type,
            armed: self.armed,
        }
    }

    fn text(&mut self, severity: u8, s: impl Into<String>) {
        let s = s.into();
        tracing::debug!(system = self.system_id, "{s}");
        if self.texts.len() < 32 {
            self.texts.push_back((severity, s));
        }
    }

    fn offboard_stream_alive(&self) -> bool {
        self.last_setpoint_ns.is_some_and(|t| {
            self.now_ns.saturating_sub(t) < (self.params.COM_OF_LOSS_T * 1e9) as u64
        })
    }

    // ---------------------------------------------------------------- inputs

    /// A command: arm/disarm, set mode, land, message interval. Answers as PX4 would
    /// (`TemporarilyRejected` for a refused arming or mode change).
    pub fn command(&mut self, cmd: Command) -> CommandResult {
        match cmd {
            Command::ArmDisarm { arm: true, .. } => self.arm(),
            Command::ArmDisarm { arm: false, force } => self.disarm(force),
            Command::SetMode { custom: false, .. } => CommandResult::Unsupported,
            Command::SetMode { main, sub, .. } => self.set_mode(main, sub),
            Command::Land => self.set_mode(main_mode::AUTO, auto_mode::LAND),
            Command::SetMessageInterval {
                message_id,
                interval_us,
            } => {
                let id = message_id.round();
                if !(0.0..=u32::MAX as f32).contains(&id) {
                    return CommandResult::Denied;
                }
                let id = id as u32;
                if !STREAMS.contains(&id) {
                    return CommandResult::Unsupported;
                }
                // a hostile interval (NaN, 1e30) must not overflow the stream clock: refused
                // unless finite, then bounded to 100 s
                if !interval_us.is_finite() {
                    return CommandResult::Denied;
                }
                let us = (interval_us.round() as i64).min(100_000_000);
                self.intervals_us.retain(|(i, _)| *i != id);
                if us != 0 {
                    self.intervals_us.push((id, us.max(-1)));
                }
                CommandResult::Accepted
            }
            Command::Unsupported => CommandResult::Unsupported,
        }
    }

    fn arm(&mut self) -> CommandResult {
        if self.armed {
            return CommandResult::Accepted;
        }
        if (0.0..=3.0).contains(&self.params.COM_RC_IN_MODE) {
            // the arena has no RC transmitter: PX4's "no manual control input" arming check
            self.text(3, "Arming denied: no manual control input (COM_RC_IN_MODE)");
            return CommandResult::TemporarilyRejected;
        }
        if self.mode.needs_position() && !self.est.valid {
            self.text(3, "Arming denied: no valid local position (vision)");
            return CommandResult::TemporarilyRejected;
        }
        if self.mode == Mode::Offboard && !self.offboard_stream_alive() {
            self.text(3, "Arming denied: no offboard setpoint stream");
            return CommandResult::TemporarilyRejected;
        }
        if !self.landed {
            return CommandResult::TemporarilyRejected;
        }
        self.armed = true;
        self.armed_ns = self.now_ns;
        self.took_off = false;
        self.ctl.vel_int = Vector3::zeros();
        self.ctl.flying = false;
        if self.mode != Mode::Offboard {
            self.hold = self.est.p;
            self.hold_yaw = self.est.yaw;
        }
        self.text(6, "Armed");
        CommandResult::Accepted
    }

    fn disarm(&mut self, force: bool) -> CommandResult {
        if !self.armed {
            return CommandResult::Accepted;
        }
        if !self.landed && !force {
            self.text(3, "Disarming denied: not landed");
            return CommandResult::TemporarilyRejected;
        }
        self.do_disarm("Disarmed by command");
        CommandResult::Accepted
    }

    fn do_disarm(&mut self, why: &str) {
        self.armed = false;
        self.ctl.vel_int = Vector3::zeros();
        self.ctl.flying = false;
        self.failsafe = None;
        if matches!(self.mode, Mode::Land | Mode::Descend | Mode::Loiter) {
            self.mode = Mode::Posctl;
        }
        self.text(6, why.to_string());
    }

    fn enter(&mut self, mode: Mode) {
        if matches!(mode, Mode::Posctl | Mode::Loiter | Mode::Land) {
            self.hold = self.est.p;
            self.hold_yaw = self.est.yaw;
        }
        self.mode = mode;
    }

    fn set_mode(&mut self, main: u8, sub: u8) -> CommandResult {
        let want = match (main, sub) {
            (main_mode::OFFBOARD, _) => Mode::Offboard,
            (main_mode::POSCTL, _) => Mode::Posctl,
            (main_mode::AUTO, auto_mode::LOITER) => Mode::Loiter,
            (main_mode::AUTO, auto_mode::LAND) => Mode::Land,
            _ => return CommandResult::Unsupported,
        };
        if want == self.mode && self.failsafe.is_none() {
            return CommandResult::Accepted;
        }
        if want == Mode::Offboard && !self.offboard_stream_alive() {
            self.text(
                3,
                "Switching to Offboard is currently not possible: no setpoint stream",
            );
            return CommandResult::TemporarilyRejected;
        }
        if !self.est.valid {
            if want == Mode::Land && self.armed {
                self.mode = Mode::Descend;
                return CommandResult::Accepted;
            }
            self.text(3, "Mode change denied: no valid local position");
            return CommandResult::TemporarilyRejected;
        }
        self.failsafe = None;
        self.enter(want);
        CommandResult::Accepted
    }

    /// An offboard position target, honoured as PX4's mavlink receiver does: only for this
    /// system (or 0) and component (or 0), only in the local NED frame, not as a force, each
    /// axis with a position or a velocity, every used field finite. Refusals are counted.
    pub fn set_target(&mut self, t: &PositionTarget) -> Result<(), SetpointRejected> {
        match self.check_target(t) {
            Ok(()) => {
                self.setpoint = Some(t.setpoint);
                self.last_setpoint_ns = Some(self.now_ns);
                Ok(())
            }
            Err(e) => {
                self.rejected_setpoints += 1;
                Err(e)
            }
        }
    }

    fn check_target(&self, t: &PositionTarget) -> Result<(), SetpointRejected> {
        if !(t.target_system == self.system_id || t.target_system == 0)
            || !(t.target_component == self.component_id || t.target_component == 0)
        {
            return Err(SetpointRejected::NotForMe {
                system: t.target_system,
                component: t.target_component,
            });
        }
        if let TargetFrame::Other(frame) = t.frame {
            return Err(SetpointRejected::Frame(frame));
        }
        if t.force {
            return Err(SetpointRejected::Force);
        }
        let sp = &t.setpoint;
        for axis in 0..3 {
            if sp.position[axis].is_none() && sp.velocity[axis].is_none() {
                return Err(SetpointRejected::NoAxis(axis));
            }
        }
        let all = sp
            .position
            .iter()
            .chain(sp.velocity.iter())
            .chain(sp.accel.iter())
            .chain(std::iter::once(&sp.yaw))
            .flatten();
        if all.into_iter().any(|v| !v.is_finite()) {
            return Err(SetpointRejected::NonFinite);
        }
        Ok(())
    }

    /// A vision pose (VISION_POSITION_ESTIMATE or ODOMETRY with estimator type VISION), NED
    /// position and yaw. PX4 without TIMESYNC stamps it on arrival (`now`) and fuses it as taken
    /// EKF2_EV_DELAY earlier; the message's own stamp is not used.
    pub fn vision(&mut self, position: [f64; 3], yaw: f64) -> bool {
        if position.iter().any(|v| !v.is_finite()) || !yaw.is_finite() {
            self.rejected_vision += 1;
            return false;
        }
        if self.ev_ctrl() & 1 == 0 {
            if self.unfused_vision == 0 {
                self.text(
                    4,
                    "EKF2: vision not fused (EKF2_EV_CTRL has no horizontal position)",
                );
            }
            self.unfused_vision += 1;
            return false;
        }
        let z = Vector3::from(position);
        self.est.yaw = yaw;
        if !self.est.valid {
            self.est.p = z;
            self.est.v = Vector3::zeros();
            self.est.history.clear();
            self.est.valid = true;
            self.text(6, "EKF2: vision position fusion started");
        } else {
            let t_meas = self
                .now_ns
                .saturating_sub((self.params.EKF2_EV_DELAY * 1e6) as u64);
            let past = self
                .est
                .history
                .iter()
                .rev()
                .find(|(t, _)| *t <= t_meas)
                .or(self.est.history.front())
                .map(|(_, p)| *p)
                .unwrap_or(self.est.p);
            let mut e = z - past;
            if self.ev_ctrl() & 2 == 0 {
                e.z = 0.0; // the height is the barometer's (see propagate)
            }
            let dp = e * EV_GAIN_P;
            self.est.p += dp;
            self.est.v += e * EV_GAIN_V;
            for h in self.est.history.iter_mut() {
                h.1 += dp;
            }
        }
        self.est.last_vision_ns = Some(self.now_ns);
        true
    }

    // ---------------------------------------------------------------- the loop

    /// Runs the estimator, the commander and the controller for one step of `dt` at simulated
    /// time `now_ns`, with the IMU seeing `truth`'s acceleration (the height aid, for Descend,
    /// its vertical velocity), and returns what the motors should do.
    pub fn update(&mut self, now_ns: u64, dt: f64, truth: &Body) -> Actuation {
        self.now_ns = now_ns;
        self.propagate(dt, truth);
        self.commander();
        let thr = self.control(dt, truth);
        self.land_detector(truth);
        Actuation {
            thrust_sp: thr,
            yaw_sp: match (self.mode, self.setpoint) {
                (Mode::Offboard, Some(OffboardSetpoint { yaw: Some(y), .. })) => y,
                (Mode::Offboard, _) => truth.yaw,
                _ => self.hold_yaw,
            },
            yaw_rate_max: self.params.MC_YAWRATE_MAX.to_radians(),
            yaw_p: self.params.MC_YAW_P,
        }
    }

    fn propagate(&mut self, dt: f64, truth: &Body) {
        if self.est.valid {
            self.est.p += self.est.v * dt + truth.a * (0.5 * dt * dt);
            self.est.v += truth.a * dt;
            if self.ev_ctrl() & 2 == 0 {
                // no vision height: the barometer's, BARO_OFFSET_M off the vision origin
                self.est.p.z = truth.p.z + crate::params::BARO_OFFSET_M;
                self.est.v.z = truth.v.z;
            }
            let age = self
                .est
                .last_vision_ns
                .map_or(u64::MAX, |t| self.now_ns.saturating_sub(t));
            if age as f64 > self.params.EKF2_EV_TIMEOUT * 1e9 {
                self.est.valid = false;
                self.text(2, "EKF2: vision fusion timed out, local position invalid");
            }
        }
        if self.est.history.len() >= 1000 {
            self.est.history.pop_front();
        }
        self.est.history.push_back((self.now_ns, self.est.p));
    }

    fn commander(&mut self) {
        if !self.armed {
            return;
        }
        // position loss -> Descend (any mode that needs a position)
        if !self.est.valid && self.mode.needs_position() {
            self.failsafe = Some((Failsafe::PositionLoss, self.now_ns));
            self.mode = Mode::Descend;
            self.text(2, "Failsafe: no local position, descending");
        }
        // offboard loss -> hold, then land after COM_FAIL_ACT_T
        if self.mode == Mode::Offboard && !self.offboard_stream_alive() {
            self.failsafe = Some((Failsafe::OffboardLoss, self.now_ns));
            self.enter(Mode::Loiter);
            self.text(2, "Failsafe: offboard control lost, holding");
        }
        if let Some((Failsafe::OffboardLoss, since)) = self.failsafe {
            if self.mode == Mode::Loiter
                && self.now_ns.saturating_sub(since) as f64 >= self.params.COM_FAIL_ACT_T * 1e9
            {
                self.enter(Mode::Land);
                self.text(2, "Failsafe: landing");
            }
        }
        // auto-disarm
        let secs = |since: u64| self.now_ns.saturating_sub(since) as f64 * 1e-9;
        if self.landed && self.took_off && secs(self.landed_ns) >= self.params.COM_DISARM_LAND {
            self.do_disarm("Disarmed after landing (COM_DISARM_LAND)");
        } else if self.landed
            && !self.took_off
            && self.params.COM_DISARM_PRFLT > 0.0
            && secs(self.armed_ns) >= self.params.COM_DISARM_PRFLT
        {
            self.do_disarm("Disarmed: no take-off (COM_DISARM_PRFLT)");
        }
    }

    /// PX4's PositionControl: position P, velocity PID with anti-windup, acceleration to thrust
    /// with the tilt limit and the vertical priority, then the take-off / landed logic of
    /// mc_pos_control (idle thrust on the ground until the setpoint asks to go up).
    fn control(&mut self, dt: f64, truth: &Body) -> Vector3<f64> {
        let p = &self.params;
        let hover = self.preset.hover_thrust();
        if !self.armed {
            self.ctl.thr_sp = Vector3::zeros();
            self.ctl.vel_sp = Vector3::zeros();
            return self.ctl.thr_sp;
        }
        let (pos, vel) = (self.est.p, self.est.v);
        // the set-point of the mode
        let mut pos_sp: [Option<f64>; 3] = [None; 3];
        let mut vel_ff = [0.0f64; 3];
        let mut vel_only: [Option<f64>; 3] = [None; 3];
        let mut acc_ff = [0.0f64; 3];
        match self.mode {
            Mode::Offboard => {
                if let Some(sp) = self.setpoint {
                    for i in 0..3 {
                        pos_sp[i] = sp.position[i];
                        match (sp.position[i], sp.velocity[i]) {
                            (Some(_), Some(v)) => vel_ff[i] = v,
                            (None, Some(v)) => vel_only[i] = Some(v),
                            _ => {}
                        }
                        acc_ff[i] = sp.accel[i].unwrap_or(0.0);
                    }
                }
            }
            Mode::Posctl | Mode::Loiter => {
                pos_sp = [Some(self.hold.x), Some(self.hold.y), Some(self.hold.z)];
            }
            Mode::Land => {
                pos_sp = [Some(self.hold.x), Some(self.hold.y), None];
                vel_only[2] = Some(p.MPC_LAND_SPEED);
            }
            Mode::Descend => {}
        }
        if self.mode == Mode::Descend {
            // level, vertical speed on the height aid (baro + IMU), no horizontal control
            let vz_err = p.MPC_LAND_SPEED - truth.v.z;
            self.ctl.vel_int.z += vz_err * p.MPC_Z_VEL_I_ACC * dt;
            self.ctl.vel_int.z = self.ctl.vel_int.z.clamp(-G, G);
            let acc_z = vz_err * p.MPC_Z_VEL_P_ACC + self.ctl.vel_int.z;
            let thr = (-(acc_z * hover / G - hover)).clamp(p.MPC_THR_MIN, p.MPC_THR_MAX);
            self.ctl.vel_sp = Vector3::new(0.0, 0.0, p.MPC_LAND_SPEED);
            self.ctl.thr_sp = Vector3::new(0.0, 0.0, -thr);
            if self.landed {
                self.ctl.thr_sp = Vector3::new(0.0, 0.0, -p.MPC_THR_MIN);
            }
            return self.ctl.thr_sp;
        }
        // position loop
        let mut vel_sp = Vector3::zeros();
        for i in 0..3 {
            let kp = if i < 2 { p.MPC_XY_P } else { p.MPC_Z_P };
            vel_sp[i] = match (pos_sp[i], vel_only[i]) {
                (Some(ps), _) => kp * (ps - pos[i]) + vel_ff[i],
                (None, Some(v)) => v,
                (None, None) => 0.0,
            };
        }
        // velocity limits (horizontal norm, vertical up/down)
        let vxy = (vel_sp.x.powi(2) + vel_sp.y.powi(2)).sqrt();
        if vxy > p.MPC_XY_VEL_MAX {
            vel_sp.x *= p.MPC_XY_VEL_MAX / vxy;
            vel_sp.y *= p.MPC_XY_VEL_MAX / vxy;
        }
        vel_sp.z = vel_sp.z.clamp(-p.MPC_Z_VEL_MAX_UP, p.MPC_Z_VEL_MAX_DN);
        self.ctl.vel_sp = vel_sp;
        // take-off / landed handling (mc_pos_control's takeoff state)
        if !self.ctl.flying {
            let wants_up =
                pos_sp[2].is_some_and(|z| z < pos.z - TAKEOFF_ALT_M) || vel_sp.z < -TAKEOFF_VEL;
            if wants_up && self.mode != Mode::Land {
                self.ctl.flying = true;
                self.ctl.vel_int = Vector3::zeros();
            } else {
                self.ctl.vel_int = Vector3::zeros();
                self.ctl.vel_prev = vel;
                self.ctl.thr_sp = Vector3::new(0.0, 0.0, -p.MPC_THR_MIN);
                return self.ctl.thr_sp;
            }
        }
        // velocity derivative (filtered, as PX4's vel_dot)
        let raw_dot = (vel - self.ctl.vel_prev) / dt;
        self.ctl.vel_prev = vel;
        let alpha = (dt / 0.02).min(1.0);
        self.ctl.vel_dot += (raw_dot - self.ctl.vel_dot) * alpha;
        // velocity PID
        let gp = Vector3::new(p.MPC_XY_VEL_P_ACC, p.MPC_XY_VEL_P_ACC, p.MPC_Z_VEL_P_ACC);
        let gi = Vector3::new(p.MPC_XY_VEL_I_ACC, p.MPC_XY_VEL_I_ACC, p.MPC_Z_VEL_I_ACC);
        let gd = Vector3::new(p.MPC_XY_VEL_D_ACC, p.MPC_XY_VEL_D_ACC, p.MPC_Z_VEL_D_ACC);
        let mut vel_err = vel_sp - vel;
        let acc_sp = Vector3::from(acc_ff) + vel_err.component_mul(&gp) + self.ctl.vel_int
            - self.ctl.vel_dot.component_mul(&gd);
        // acceleration -> thrust (PositionControl::_accelerationControl)
        let mut body_z = Vector3::new(-acc_sp.x, -acc_sp.y, G).normalize();
        let tilt_max = p.MPC_TILTMAX_AIR.to_radians();
        let tilt = body_z.z.clamp(-1.0, 1.0).acos();
        if tilt > tilt_max {
            let h = Vector3::new(body_z.x, body_z.y, 0.0);
            let hn = h.norm().max(1e-9);
            body_z = h / hn * tilt_max.sin() + Vector3::z() * tilt_max.cos();
        }
        let thrust_ned_z = acc_sp.z * (hover / G) - hover;
        let mut collective = thrust_ned_z / body_z.z.max(1e-3);
        collective = collective.min(-p.MPC_THR_MIN);
        let mut thr = body_z * collective;
        // vertical priority: saturate the vertical, then give the horizontal what is left
        if thr.z < -p.MPC_THR_MAX {
            thr.z = -p.MPC_THR_MAX;
        }
        let xy_max = (p.MPC_THR_MAX.powi(2) - thr.z.powi(2)).max(0.0).sqrt();
        let xy = (thr.x.powi(2) + thr.y.powi(2)).sqrt();
        if xy > xy_max {
            thr.x *= xy_max / xy;
            thr.y *= xy_max / xy;
        }
        // vertical anti-windup
        if (thr.z >= -p.MPC_THR_MIN && vel_err.z >= 0.0)
            || (thr.z <= -p.MPC_THR_MAX && vel_err.z <= 0.0)
        {
            vel_err.z = 0.0;
        }
        // horizontal tracking anti-windup
        let acc_xy_produced = Vector3::new(thr.x, thr.y, 0.0) * (G / hover);
        let arw = 2.0 / p.MPC_XY_VEL_P_ACC.max(1e-6);
        vel_err.x -= arw * (acc_sp.x - acc_xy_produced.x);
        vel_err.y -= arw * (acc_sp.y - acc_xy_produced.y);
        self.ctl.vel_int += vel_err.component_mul(&gi) * dt;
        // PX4 keeps the vertical integral within one g
        self.ctl.vel_int.z = self.ctl.vel_int.z.clamp(-G, G);
        self.ctl.thr_sp = thr;
        thr
    }

    /// The multicopter land detector: landed when the vertical speed is small and either the
    /// thrust is low or a descent is commanded that does not happen, for LNDMC_TRIG_TIME;
    /// in the air as soon as that no longer holds. Disarmed = landed. Without a position
    /// estimate (Descend) the vertical speed is the height aid's (baro + IMU, taken as the
    /// true one, as the Descend controller uses) and the horizontal speed is not known: the
    /// frozen estimate would read "still" and cut the thrust in the air.
    fn land_detector(&mut self, truth: &Body) {
        let p = self.params;
        if !self.armed {
            self.landed = true;
            self.land_candidate_ns = None;
            return;
        }
        let hover = self.preset.hover_thrust();
        let thr = self.ctl.thr_sp.norm();
        let low_thrust = thr <= p.MPC_THR_MIN + 0.3 * (hover - p.MPC_THR_MIN);
        let (vz, vxy) = if self.position_valid() {
            (
                self.est.v.z,
                (self.est.v.x.powi(2) + self.est.v.y.powi(2)).sqrt(),
            )
        } else {
            (truth.v.z, 0.0)
        };
        let still = vz.abs() < p.LNDMC_Z_VEL_MAX && vxy < 1.5;
        let hit_ground = self.ctl.vel_sp.z > 0.3 && still;
        let candidate = still && (low_thrust || hit_ground);
        if candidate {
            let since = *self.land_candidate_ns.get_or_insert(self.now_ns);
            if !self.landed && self.now_ns.saturating_sub(since) as f64 >= p.LNDMC_TRIG_TIME * 1e9 {
                self.landed = true;
                self.landed_ns = self.now_ns;
                self.ctl.flying = false;
                self.text(6, "Landing detected");
            }
        } else {
            self.land_candidate_ns = None;
            if self.landed && self.ctl.flying {
                self.landed = false;
                self.took_off = true;
                self.text(6, "Takeoff detected");
            }
        }
    }
}
