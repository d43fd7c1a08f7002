//! The message types. See the crate docs for units, frames and time conventions.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Index of the target (carrier) in every two-vehicle array.
pub const BODY_TARGET: usize = 0;
/// Index of the follower (lander) in every two-vehicle array.
pub const BODY_FOLLOWER: usize = 1;
/// The number of vehicles perch flies.
pub const VEHICLES: usize = 2;

/// A short fixed-size, NUL-padded UTF-8 name that can live in shared memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Name {
    bytes: [u8; 24],
}

impl Name {
    /// Builds a name; text beyond 24 bytes is cut at a character boundary.
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; 24];
        let mut n = s.len().min(24);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        bytes[..n].copy_from_slice(&s.as_bytes()[..n]);
        Self { bytes }
    }
    /// The name as text (invalid UTF-8 from a foreign writer reads as `"?"`).
    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|&b| b == 0).unwrap_or(24);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("?")
    }
    /// True when no name was set.
    pub fn is_empty(&self) -> bool {
        self.bytes[0] == 0
    }
}

impl Default for Name {
    fn default() -> Self {
        Self { bytes: [0; 24] }
    }
}

impl<'de> Deserialize<'de> for Name {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(Name::new(&s))
    }
}

/// JSON has no NaN: a recording stores it as null, which reads back as NaN.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl Serialize for Name {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr => $s:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            /// Every variant, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$v),+];
            /// The lower-case name used in config files, the CLI and JSON.
            pub fn as_str(self) -> &'static str { match self { $($name::$v => $s),+ } }
        }
        impl TryFrom<u8> for $name {
            type Error = BadWireValue;
            fn try_from(v: u8) -> Result<Self, BadWireValue> {
                match v { $($n => Ok($name::$v),)+ other => Err(BadWireValue { what: stringify!($name), value: other }) }
            }
        }
        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s { $($s => Ok($name::$v),)+ other => Err(format!(
                    "unknown {} `{}`: expected one of {}", stringify!($name), other,
                    [$($s),+].join(", "))) }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result { f.write_str(self.as_str()) }
        }
    };
}

/// A `u8` on the wire that is not a value of the enumeration it should be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadWireValue {
    /// The enumeration.
    pub what: &'static str,
    /// The value read.
    pub value: u8,
}

impl std::fmt::Display for BadWireValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} is not a valid {} (mismatched binaries?)",
            self.value, self.what
        )
    }
}
impl std::error::Error for BadWireValue {}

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

/// One rigid body's pose as mocap saw it, in NED.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct BodyPose {
    /// Position, NED, metres.
    pub position: [f64; 3],
    /// Velocity, NED, m/s, by finite difference of consecutive frames (0 when unknown).
    pub velocity: [f64; 3],
    /// Attitude quaternion `[w, x, y, z]`, body FRD to NED.
    pub quat_wxyz: [f64; 4],
    /// Motive's mean marker error, metres.
    pub mean_error_m: f32,
    /// The Motive rigid-body id.
    pub id: i32,
    /// 1 when Motive tracked the body in this frame, 0 otherwise.
    pub valid: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
}

impl BodyPose {
    /// True when the body was tracked in this frame.
    pub fn is_valid(&self) -> bool {
        self.valid != 0
    }
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(&self.velocity)
            .chain(&self.quat_wxyz)
            .all(|v| v.is_finite())
    }
}

/// `perch/v1/<ns>/mocap/frame`: both rigid bodies of one NatNet frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.MocapFrame")]
#[repr(C)]
pub struct MocapFrame {
    /// This publisher's sequence number (1, 2, ...).
    pub seq: u64,
    /// Motive's frame number (the input this frame was computed from).
    pub frame_number: u64,
    /// Estimated mid-exposure time of the cameras, CLOCK_MONOTONIC ns.
    pub capture_ns: u64,
    /// When the datagram was received by mocap, CLOCK_MONOTONIC ns.
    pub receive_ns: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `[target, follower]`, see [`BODY_TARGET`] and [`BODY_FOLLOWER`].
    pub bodies: [BodyPose; VEHICLES],
}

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

/// The acknowledgement of a request (an [`OperatorRequest`] or an [`ArenaFault`]) whose `id`
/// is `id`, as the `operator_ack` and `fault_ack` fields carry it: its low 32 bits (ids are
/// send times in ns, so two requests share one only 2^32 ns apart to the nanosecond).
pub const fn ack(id: u64) -> u32 {
    id as u32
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
    /// [`Phase`] as u8 of the last setpoint considered (meaningful when `setpoint_age_ns` is
    /// not `u64::MAX`): where the landing stood when guidance last spoke. A restarted guidance reads it to
    /// take over a landing its predecessor was flying (see perch-guidance's `take_over`).
    pub guidance_phase: u8,
    /// [`Law`] as u8 of the last setpoint considered (as `guidance_phase`).
    pub guidance_law: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 1],
    /// The low 32 bits of the `id` of the last operator request safety applied (0 when none
    /// since it started): its acknowledgement, as [`Setpoint::operator_ack`] is guidance's.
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
    /// [`Phase`] as u8 (of the setpoint approved, or `Hold`/`Abort`).
    pub phase: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
}

/// One vehicle as the link sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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
    /// since it started): its acknowledgement, as [`Setpoint::operator_ack`] is guidance's.
    /// The status that carries it already shows what a Start or a Stop did to the flights.
    pub operator_ack: u32,
    /// Explicit padding, always 0.
    pub _pad: [u8; 4],
}

/// Figures of one loop or latency path, from a histogram kept since the process started.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct LoopFigures {
    /// What is measured, e.g. `wake`, `setpoint-latency`.
    pub name: Name,
    /// Nominal period, ns (0 for event-driven paths).
    pub period_ns: u64,
    /// Samples recorded.
    pub count: u64,
    /// Deadlines missed (a whole period late or more, or a deadline passed without input).
    pub missed: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// A named counter (malformed datagrams, rejections, holds, ...).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct Counter {
    /// What is counted.
    pub name: Name,
    /// Its value since the process started.
    pub value: u64,
}

/// The number of [`LoopFigures`] a stats message can carry.
pub const STATS_LOOPS: usize = 6;
/// The number of [`Counter`]s a stats message can carry.
pub const STATS_COUNTERS: usize = 24;

/// `perch/v1/<ns>/<process>/stats`: a process's figures at 1 Hz.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.ProcessStats")]
#[repr(C)]
pub struct ProcessStats {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// When the process started, CLOCK_MONOTONIC ns.
    pub started_ns: u64,
    /// CPU time used (user + system) since the process started, ns.
    pub cpu_ns: u64,
    /// The process id.
    pub pid: u32,
    /// Loops in use in `loops`.
    pub n_loops: u32,
    /// Counters in use in `counters`.
    pub n_counters: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// The process's name.
    pub process: Name,
    /// Its loops and latency paths.
    pub loops: [LoopFigures; STATS_LOOPS],
    /// Its counters.
    pub counters: [Counter; STATS_COUNTERS],
}

impl ProcessStats {
    /// The loops in use.
    pub fn loops(&self) -> &[LoopFigures] {
        &self.loops[..(self.n_loops as usize).min(STATS_LOOPS)]
    }
    /// The counters in use.
    pub fn counters(&self) -> &[Counter] {
        &self.counters[..(self.n_counters as usize).min(STATS_COUNTERS)]
    }
    /// A loop by name.
    pub fn find_loop(&self, name: &str) -> Option<&LoopFigures> {
        self.loops().iter().find(|l| l.name.as_str() == name)
    }
    /// A counter by name.
    pub fn counter(&self, name: &str) -> Option<u64> {
        self.counters()
            .iter()
            .find(|c| c.name.as_str() == name)
            .map(|c| c.value)
    }
}

/// The number of processes the supervisor's status can carry.
pub const MAX_PROCESSES: usize = 12;

/// One supervised process.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[repr(C)]
pub struct ProcessEntry {
    /// Its name in the launch file.
    pub name: Name,
    /// When it was last started, CLOCK_MONOTONIC ns.
    pub started_ns: u64,
    /// Its pid (0 when not running).
    pub pid: u32,
    /// How many times it was restarted (by policy, restart or swap).
    pub restarts: u32,
    /// Its last exit status (-1: none; 128+N: killed by signal N).
    pub last_exit: i32,
    /// 1 while running.
    pub running: u8,
    /// 1 once the supervisor gave up on it (`give_up_after` failures in a row).
    pub failed: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
}

/// `perch/v1/<ns>/supervisor/status`: what `perch up` runs, at 1 Hz and on every change.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.SupervisorStatus")]
#[repr(C)]
pub struct SupervisorStatus {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// The `id` of the last control request handled.
    pub last_control_id: u64,
    /// 0 when the last control request succeeded, else an error code (1: unknown process, 2: bad request).
    pub last_control_result: u32,
    /// Processes in use in `processes`.
    pub n_processes: u32,
    /// The supervisor's pid.
    pub pid: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// The supervised processes, in start order.
    pub processes: [ProcessEntry; MAX_PROCESSES],
}

impl SupervisorStatus {
    /// The processes in use.
    pub fn processes(&self) -> &[ProcessEntry] {
        &self.processes[..(self.n_processes as usize).min(MAX_PROCESSES)]
    }
}

wire_enum!(
    /// What a [`SupervisorControl`] asks of `perch up`.
    ControlOp {
        /// Stop and start one process again with its configured command.
        Restart = 0 => "restart",
        /// Stop one process and start another command in its place.
        Swap = 1 => "swap",
        /// Stop everything and exit.
        Down = 2 => "down",
    }
);

/// Bytes of the NUL-separated argument vector of a swap.
pub const CONTROL_ARGV_BYTES: usize = 1024;

/// `perch/v1/<ns>/supervisor/control`: a request to `perch up` from another shell.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("perch.v1.SupervisorControl")]
#[repr(C)]
pub struct SupervisorControl {
    /// A request id, echoed in [`SupervisorStatus::last_control_id`].
    pub id: u64,
    /// [`ControlOp`] as u8.
    pub op: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
    /// The process the request is about.
    pub process: Name,
    /// For a swap: the new command line, arguments separated by NUL bytes (empty: the configured one).
    pub argv: [u8; CONTROL_ARGV_BYTES],
}

impl SupervisorControl {
    /// A request; fails when the arguments do not fit in [`CONTROL_ARGV_BYTES`].
    pub fn new(id: u64, op: ControlOp, process: &str, argv: &[String]) -> Result<Self, String> {
        let mut buf = [0u8; CONTROL_ARGV_BYTES];
        let mut at = 0;
        for a in argv {
            if a.as_bytes().contains(&0) {
                return Err(format!("argument `{a}` contains a NUL byte"));
            }
            let end = at + a.len() + 1;
            if end > CONTROL_ARGV_BYTES {
                return Err(format!(
                    "the command line is longer than {CONTROL_ARGV_BYTES} bytes"
                ));
            }
            buf[at..at + a.len()].copy_from_slice(a.as_bytes());
            at = end;
        }
        Ok(Self {
            id,
            op: op as u8,
            _pad: [0; 7],
            process: Name::new(process),
            argv: buf,
        })
    }
    /// The swap's argument vector (empty when none was given).
    pub fn args(&self) -> Vec<String> {
        let used = self
            .argv
            .windows(2)
            .position(|w| w == [0, 0])
            .map_or(CONTROL_ARGV_BYTES, |p| p + 1);
        self.argv[..used]
            .split(|&b| b == 0)
            .filter(|s| !s.is_empty())
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    }
}

wire_enum!(
    /// What an [`OperatorRequest`] asks.
    OperatorOp {
        /// Start a landing with `law` (refused unless ready).
        Land = 0 => "land",
        /// Abort: climb to a safe separation and hold.
        Abort = 1 => "abort",
        /// Hold: freeze the reference.
        Hold = 2 => "hold",
        /// Resume after an operator hold.
        Resume = 3 => "resume",
        /// Start a flight: the link streams, requests OFFBOARD and arms both vehicles; guidance
        /// takes off and positions them (idle -> positioning -> ready).
        Start = 4 => "start",
        /// End a flight: both vehicles land where they are and are disarmed.
        Stop = 5 => "stop",
    }
);

/// `perch/v1/<ns>/operator/request`: land, abort, hold, resume from the operator.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.OperatorRequest")]
#[repr(C)]
pub struct OperatorRequest {
    /// A request id.
    pub id: u64,
    /// When the request was made, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// [`OperatorOp`] as u8.
    pub op: u8,
    /// [`Law`] as u8 (for `Land`).
    pub law: u8,
    /// [`FeedForward`] as u8 (for `Land`): the set-points' type_mask; 0 is the launch file's.
    pub feed_forward: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
}

wire_enum!(
    /// Which set-points a landing sends ([`OperatorRequest::feed_forward`]).
    FeedForward {
        /// The launch file's type_mask for the law (`[guidance] type_mask` for the paper's laws,
        /// `[guidance.jerk_limited] type_mask`).
        Default = 0 => "default",
        /// Position only, type_mask 2552, as the paper flew.
        Off = 1 => "off",
        /// Position with velocity and acceleration feed-forward, type_mask 2048.
        On = 2 => "on",
    }
);

impl FeedForward {
    /// The type_mask it asks for (None: the launch file's).
    pub fn type_mask(self) -> Option<u16> {
        match self {
            FeedForward::Default => None,
            FeedForward::Off => Some(2552),
            FeedForward::On => Some(2048),
        }
    }
}

/// The oldest an operator request may be on arrival (the CLI waits 2 s for its
/// acknowledgements; a request older than that is nobody's any more), ns.
pub const OPERATOR_MAX_AGE_NS: u64 = 2_000_000_000;

/// An operator request that must not be acted on because of its time stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestAgeError {
    /// Stamped after its arrival on the receiver's clock (one CLOCK_MONOTONIC per host):
    /// forged or broken, never "fresh".
    Future {
        /// How far ahead, ns.
        ahead_ns: u64,
    },
    /// Older than [`OPERATOR_MAX_AGE_NS`] on arrival (e.g. the history sample a late
    /// subscriber gets).
    Stale {
        /// Its age, ns.
        age_ns: u64,
    },
}

impl std::fmt::Display for RequestAgeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RequestAgeError::Future { ahead_ns } => write!(
                f,
                "stamped {:.3} s after its arrival (a publisher's clock cannot be ahead on one host): not acted on",
                *ahead_ns as f64 / 1e9
            ),
            RequestAgeError::Stale { age_ns } => write!(
                f,
                "{:.1} s old on arrival (at most {:.1} s): not acted on",
                *age_ns as f64 / 1e9,
                OPERATOR_MAX_AGE_NS as f64 / 1e9
            ),
        }
    }
}

impl std::error::Error for RequestAgeError {}

impl OperatorRequest {
    /// Its age at `arrival_ns`, the receiver's CLOCK_MONOTONIC when it read the request:
    /// refused when stamped in the future or older than [`OPERATOR_MAX_AGE_NS`].
    pub fn age_on_arrival(&self, arrival_ns: u64) -> Result<u64, RequestAgeError> {
        match arrival_ns.checked_sub(self.publish_ns) {
            None => Err(RequestAgeError::Future {
                ahead_ns: self.publish_ns - arrival_ns,
            }),
            Some(age_ns) if age_ns > OPERATOR_MAX_AGE_NS => Err(RequestAgeError::Stale { age_ns }),
            Some(age_ns) => Ok(age_ns),
        }
    }
}

/// `perch/v1/<ns>/bench/hop`: the payload of the bare one-hop baseline of `perch bench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("perch.v1.BenchHop")]
#[repr(C)]
pub struct BenchHop {
    /// Sequence number.
    pub seq: u64,
    /// When it was sent, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Padding to the size of a frame, so the hop moves as many bytes as the pipeline's first hop.
    pub payload: [u64; 32],
}

impl Default for SupervisorControl {
    fn default() -> Self {
        Self {
            id: 0,
            op: 0,
            _pad: [0; 7],
            process: Name::default(),
            argv: [0; CONTROL_ARGV_BYTES],
        }
    }
}

/// One vehicle's true state in the simulated arena.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct TrueBody {
    /// True position of the rigid-body origin, NED, metres.
    pub position: [f64; 3],
    /// True velocity, NED, m/s.
    pub velocity: [f64; 3],
    /// True acceleration, NED, m/s².
    pub accel: [f64; 3],
    /// True attitude `[w, x, y, z]`, body FRD to NED.
    pub quat_wxyz: [f64; 4],
    /// Collective thrust, newtons.
    pub thrust_n: f64,
    /// Armed (1) or not (0).
    pub armed: u8,
    /// PX4 main mode of the simulated autopilot (custom_mode >> 16 & 0xff).
    pub main_mode: u8,
    /// 1 while a failsafe (offboard loss, vision loss) is active.
    pub failsafe: u8,
    /// MAV_LANDED_STATE of the simulated land detector.
    pub landed_state: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 4],
}

/// `perch/v1/<ns>/arena/truth`: the simulated arena's ground truth (for tests and recording;
/// the pipeline itself never reads it).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.ArenaTruth")]
#[repr(C)]
pub struct ArenaTruth {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Simulated time since the arena started, ns.
    pub sim_ns: u64,
    /// `[target, follower]`.
    pub bodies: [TrueBody; VEHICLES],
    /// Simulated time of the latest touchdown of the follower on the platform, ns (0: none yet;
    /// a new one is recorded at each contact after the follower was 5 cm or more above it).
    pub touchdown_sim_ns: u64,
    /// Relative vertical speed at that touchdown, dz_r = dD_t - dD_f, m/s (negative when closing).
    pub touchdown_dz_r: f64,
    /// Horizontal offset of the follower from the platform centre at touchdown, metres.
    pub touchdown_offset_m: f64,
    /// 1 while the follower's gear rests on the platform.
    pub in_contact: u8,
    /// 1 if the follower touched the platform's edge or missed it (fell past it).
    pub off_platform: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
    /// The low 32 bits of the `id` of the last [`ArenaFault`] the arena read (0 when none
    /// since it started): its acknowledgement. Fills what was padding (v1's layout).
    #[serde(default)]
    pub fault_ack: u32,
}

wire_enum!(
    /// What an [`ArenaFault`] injects into the simulated arena.
    FaultKind {
        /// No mocap frames at all (every body) for the duration.
        MocapDropout = 0 => "dropout",
        /// One body's tracking-valid flag off (NatNet's `tracking_valid`), its pose still sent.
        TrackingLost = 1 => "tracking-lost",
        /// One body's position NaN in every frame.
        NanPose = 2 => "nan",
        /// One body's pose frozen: the values of the fault's first frame repeated bit for bit.
        Frozen = 3 => "frozen",
        /// An external force `force_n` (NED, N) on one body (the follower by default).
        Gust = 4 => "gust",
        /// Every MAVLink datagram to and from one vehicle dropped (both directions).
        LinkCut = 5 => "link-cut",
    }
);

/// [`ArenaFault::body`] for "every body / both vehicles".
pub const FAULT_ALL_BODIES: u8 = 255;

/// `perch/v1/<ns>/arena/fault`: a fault for the simulated arena to inject now, for
/// `duration_ms` (tests and `perch fault`). The arena applies it at its next tick, ignores
/// requests published before it started (the service's history) and repeats of an `id`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.ArenaFault")]
#[repr(C)]
pub struct ArenaFault {
    /// A request id (unique per request; the publisher's clock is fine).
    pub id: u64,
    /// When it was requested, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// The force of a gust, NED, newtons (other kinds: 0).
    pub force_n: [f64; 3],
    /// How long it lasts from when the arena applies it, ms (> 0).
    pub duration_ms: u32,
    /// [`FaultKind`] as u8.
    pub kind: u8,
    /// The body or vehicle: [`BODY_TARGET`], [`BODY_FOLLOWER`] or [`FAULT_ALL_BODIES`]
    /// (ignored by a dropout, which takes every body).
    pub body: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
}
