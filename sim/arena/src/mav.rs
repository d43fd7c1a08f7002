//! The MAVLink 2 adapter of one simulated PX4: decoded messages in, replies and telemetry out.
//! Thin on purpose: every rule lives in [`crate::Px4`], which speaks its own types; this file is
//! the only place that translates MAVLink to them and back ([`command_of`], [`mav_result`],
//! [`position_target_of`], and [`Px4Mavlink`] for a library user holding MAVLink messages).
//! No sockets here (see `run`).

use crate::physics::Body;
use crate::px4::{
    Command, CommandResult, OffboardSetpoint, PositionTarget, Px4, SetpointRejected, TargetFrame,
    DEFAULT_INTERVAL_US, STREAMS,
};
use mavlink::dialects::common::{
    MavAutopilot, MavLandedState, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
    MavVtolState, ATTITUDE_DATA, COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, STATUSTEXT_DATA, TIMESYNC_DATA,
};
use mavlink::dialects::common::{
    MavCmd, MavEstimatorType, MavFrame, MavParamType, MavResult, PARAM_VALUE_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::MavHeader;
use rand_distr::num_traits::FromPrimitive;

/// COMMAND_LONG's command and parameters as the autopilot's [`Command`]: arm/disarm (400,
/// param2 21196 forces a disarm), set mode (176: param1 the base mode, its bit 0 custom, param2
/// and param3 PX4's main and sub mode), land (21), message interval (511: param1 the id,
/// param2 µs); any other command is [`Command::Unsupported`].
pub fn command_of(cmd: MavCmd, params: [f32; 7]) -> Command {
    match cmd {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => Command::ArmDisarm {
            arm: params[0] > 0.5,
            force: (params[1] - 21196.0).abs() < 0.5,
        },
        MavCmd::MAV_CMD_DO_SET_MODE => Command::SetMode {
            custom: (params[0] as u32) & 1 != 0,
            main: params[1].round() as u8,
            sub: params[2].round() as u8,
        },
        MavCmd::MAV_CMD_NAV_LAND => Command::Land,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => Command::SetMessageInterval {
            message_id: params[0],
            interval_us: params[1],
        },
        _ => Command::Unsupported,
    }
}

/// The autopilot's [`CommandResult`] as COMMAND_ACK's result.
pub fn mav_result(r: CommandResult) -> MavResult {
    match r {
        CommandResult::Accepted => MavResult::MAV_RESULT_ACCEPTED,
        CommandResult::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        CommandResult::Denied => MavResult::MAV_RESULT_DENIED,
        CommandResult::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
    }
}

/// SET_POSITION_TARGET_LOCAL_NED as the autopilot's [`PositionTarget`]: its type_mask bits say
/// which fields are ignored (1, 2, 4 position; 8, 16, 32 velocity; 64, 128, 256
/// acceleration; 512 FORCE_SET; 1024 yaw; the yaw rate is not used), so 2552 is position and
/// yaw, 2048 position, velocity, acceleration and yaw.
pub fn position_target_of(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> PositionTarget {
    let mask = m.type_mask.bits();
    let f = |bit: u16, v: f32| (mask & bit == 0).then_some(v as f64);
    PositionTarget {
        target_system: m.target_system,
        target_component: m.target_component,
        frame: if m.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED {
            TargetFrame::LocalNed
        } else {
            TargetFrame::Other(m.coordinate_frame as u32)
        },
        force: mask & 512 != 0,
        setpoint: OffboardSetpoint {
            position: [f(1, m.x), f(2, m.y), f(4, m.z)],
            velocity: [f(8, m.vx), f(16, m.vy), f(32, m.vz)],
            accel: [f(64, m.afx), f(128, m.afy), f(256, m.afz)],
            yaw: f(1024, m.yaw),
        },
    }
}

/// The simulated PX4 spoken to in MAVLink's terms, for a library user who holds MAVLink
/// messages but no socket (the translation of [`command_of`], [`mav_result`] and
/// [`position_target_of`] around [`Px4::command`] and [`Px4::set_target`]).
pub trait Px4Mavlink {
    /// COMMAND_LONG's command and parameters, answered with COMMAND_ACK's result.
    fn command_long(&mut self, cmd: MavCmd, params: [f32; 7]) -> MavResult;
    /// SET_POSITION_TARGET_LOCAL_NED.
    fn set_position_target(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) -> Result<(), SetpointRejected>;
}

impl Px4Mavlink for Px4 {
    fn command_long(&mut self, cmd: MavCmd, params: [f32; 7]) -> MavResult {
        mav_result(self.command(command_of(cmd, params)))
    }
    fn set_position_target(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) -> Result<(), SetpointRejected> {
        self.set_target(&position_target_of(m))
    }
}

/// What the adapter counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MavCounters {
    /// Messages handled.
    pub received: u64,
    /// Setpoints refused by the autopilot (wrong target, frame, mask, NaN).
    pub setpoints_rejected: u64,
    /// Commands addressed to another system.
    pub not_for_me: u64,
    /// Vision messages used.
    pub vision: u64,
    /// ODOMETRY refused (not VISION/VIO, or a frame other than LOCAL_NED/LOCAL_FRD).
    pub odometry_rejected: u64,
    /// PARAM_VALUEs sent (reads, lists, sets).
    pub params_sent: u64,
    /// Parameter requests refused: an unknown name or index, a PARAM_SET of the wrong type or
    /// value.
    pub params_rejected: u64,
}

/// The MAVLink side of one vehicle.
#[derive(Debug, Clone)]
pub struct MavVehicle {
    next_hb_ns: u64,
    next_stream_ns: [u64; 3],
    /// Counters.
    pub counters: MavCounters,
}

impl Default for MavVehicle {
    fn default() -> Self {
        Self::new()
    }
}

impl MavVehicle {
    /// A fresh adapter.
    pub fn new() -> Self {
        Self {
            next_hb_ns: 0,
            next_stream_ns: [0; 3],
            counters: MavCounters::default(),
        }
    }

    /// Handles one message from the ground station; returns the replies (COMMAND_ACK,
    /// TIMESYNC).
    pub fn handle(
        &mut self,
        px4: &mut Px4,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Vec<MavMessage> {
        self.counters.received += 1;
        let mut out = Vec::new();
        let for_me = |sys: u8, comp: u8| {
            (sys == px4.system_id || sys == 0) && (comp == px4.component_id || comp == 0)
        };
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                if !for_me(c.target_system, c.target_component) {
                    self.counters.not_for_me += 1;
                    return out;
                }
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                let result = px4.command_long(c.command, p);
                // a new interval takes effect at once: a stream set to 100 s and back to its
                // default would otherwise stay silent until the old due time
                if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                    && result == MavResult::MAV_RESULT_ACCEPTED
                {
                    if let Some(k) = STREAMS.iter().position(|id| *id as f32 == p[0].round()) {
                        self.next_stream_ns[k] = 0;
                    }
                }
                out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: c.command,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                }));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                if px4.set_position_target(m).is_err() {
                    self.counters.setpoints_rejected += 1;
                }
            }
            MavMessage::VISION_POSITION_ESTIMATE(v) => {
                if px4.vision([v.x as f64, v.y as f64, v.z as f64], v.yaw as f64) {
                    self.counters.vision += 1;
                }
            }
            MavMessage::ODOMETRY(o) => {
                let est_ok = matches!(
                    o.estimator_type,
                    MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION
                        | MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO
                );
                let frame_ok = matches!(
                    o.frame_id,
                    MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_FRD
                );
                if !(est_ok && frame_ok) {
                    self.counters.odometry_rejected += 1;
                    return out;
                }
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    o.q[0] as f64,
                    o.q[1] as f64,
                    o.q[2] as f64,
                    o.q[3] as f64,
                ));
                if px4.vision([o.x as f64, o.y as f64, o.z as f64], q.euler_angles().2) {
                    self.counters.vision += 1;
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) if for_me(r.target_system, r.target_component) => {
                let name = param_name(&r.param_id);
                let found = if r.param_index >= 0 {
                    crate::params::PARAMS
                        .get(r.param_index as usize)
                        .map(|(n, _)| *n)
                } else {
                    crate::params::PARAMS
                        .iter()
                        .map(|(n, _)| *n)
                        .find(|n| *n == name)
                };
                match found {
                    Some(n) => out.extend(self.param_value(px4, n)),
                    None => self.counters.params_rejected += 1,
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r) if for_me(r.target_system, r.target_component) => {
                for (n, _) in crate::params::PARAMS {
                    out.extend(self.param_value(px4, n));
                }
            }
            MavMessage::PARAM_SET(m) if for_me(m.target_system, m.target_component) => {
                let name = param_name(&m.param_id);
                let Some(ty) = crate::params::param_type(&name) else {
                    self.counters.params_rejected += 1;
                    return out;
                };
                let value = crate::params::decode_value(ty, m.param_value);
                if m.param_type as u8 != ty.mav() || px4.set_param(&name, value).is_err() {
                    self.counters.params_rejected += 1;
                }
                out.extend(self.param_value(px4, &name));
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                out.push(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: px4.now_ns() as i64,
                    ts1: t.ts1,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                }));
            }
            _ => {}
        }
        out
    }

    /// PARAM_VALUE of one parameter of the table (bytewise for INT32, as PX4).
    fn param_value(&mut self, px4: &Px4, name: &str) -> Option<MavMessage> {
        let i = crate::params::param_index(name)?;
        let (_, ty) = crate::params::PARAMS[i];
        let v = px4.params().get(name)?;
        self.counters.params_sent += 1;
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: crate::params::encode_value(ty, v),
            param_count: crate::params::PARAMS.len() as u16,
            param_index: i as u16,
            param_id: name.into(),
            param_type: MavParamType::from_u8(ty.mav())
                .unwrap_or(MavParamType::MAV_PARAM_TYPE_REAL32),
        }))
    }

    /// The telemetry due at the autopilot's current time: HEARTBEAT at 1 Hz, the streams at
    /// their intervals, and pending STATUSTEXTs.
    pub fn poll(&mut self, px4: &mut Px4, body: &Body) -> Vec<MavMessage> {
        let now = px4.now_ns();
        let mut out = Vec::new();
        if now >= self.next_hb_ns {
            self.next_hb_ns = now + 1_000_000_000;
            let hb = px4.heartbeat();
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: hb.custom_mode,
                mavtype: MavType::from_u8(hb.mav_type).unwrap_or(MavType::MAV_TYPE_QUADROTOR),
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: MavModeFlag::from_bits_truncate(hb.base_mode),
                system_status: MavState::from_u8(hb.system_status)
                    .unwrap_or(MavState::MAV_STATE_STANDBY),
                mavlink_version: 3,
            }));
        }
        let ms = (now / 1_000_000) as u32;
        for (k, id) in STREAMS.iter().enumerate() {
            let interval = px4
                .message_interval_us(*id)
                .unwrap_or(DEFAULT_INTERVAL_US[k]);
            if interval < 0 || now < self.next_stream_ns[k] {
                continue;
            }
            self.next_stream_ns[k] =
                now.saturating_add((interval.max(1000) as u64).saturating_mul(1000));
            match id {
                30 => {
                    let (r, p, y) = body.attitude().euler_angles();
                    out.push(MavMessage::ATTITUDE(ATTITUDE_DATA {
                        time_boot_ms: ms,
                        roll: r as f32,
                        pitch: p as f32,
                        yaw: y as f32,
                        rollspeed: 0.0,
                        pitchspeed: 0.0,
                        yawspeed: body.yaw_rate as f32,
                    }));
                }
                32 if px4.position_valid() => {
                    let (p, v, _) = px4.estimate();
                    out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                        time_boot_ms: ms,
                        x: p.x as f32,
                        y: p.y as f32,
                        z: p.z as f32,
                        vx: v.x as f32,
                        vy: v.y as f32,
                        vz: v.z as f32,
                    }));
                }
                245 => {
                    out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                        landed_state: MavLandedState::from_u8(px4.landed_state())
                            .unwrap_or(MavLandedState::MAV_LANDED_STATE_UNDEFINED),
                    }));
                }
                _ => {}
            }
        }
        for (sev, text) in px4.take_texts() {
            let mut bytes = [0u8; 50];
            let n = text.len().min(50);
            bytes[..n].copy_from_slice(&text.as_bytes()[..n]);
            out.push(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity: MavSeverity::from_u8(sev).unwrap_or(MavSeverity::MAV_SEVERITY_INFO),
                text: bytes.into(),
                id: 0,
                chunk_seq: 0,
            }));
        }
        out
    }
}

/// A PARAM_* message's 16-byte id as text (NUL-padded; all 16 bytes used when 16 long).
fn param_name(id: &[u8; 16]) -> String {
    let end = id.iter().position(|&b| b == 0).unwrap_or(16);
    String::from_utf8_lossy(&id[..end]).into_owned()
}
