//! The PX4 offboard protocol of one vehicle: a pure state machine (time and telemetry are passed
//! in, the COMMAND_LONGs to send come out).
//!
//! ```text
//! Idle --Start--> Streaming --setpoints >= stream_before--> RequestingOffboard --ACK+HB--> Arming
//!   --ACK+HB armed--> Flying --(follower) Touchdown--> Disarming --ACK+HB disarmed--> Done
//!                     Flying --HB mode != OFFBOARD--> LeftOffboard (not taken back)
//!   any armed --Stop--> Disarming (NAV_LAND) --HB disarmed--> Done
//!   a command refused after every retry --> Refused
//! ```
//!
//! A command is complete when the vehicle's COMMAND_ACK said ACCEPTED (once is enough) *and* its
//! heartbeat shows the effect. Until then it is sent again every `retry_ns` with `confirmation`
//! counting the retransmissions (0 on the first send, as MAVLink's command protocol says), up to
//! `retries` retransmissions; when the window of the last one ends incomplete, the vehicle has
//! refused.

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, COMMAND_LONG_DATA};
use perch_ipc::FlightState;

/// PX4's custom main mode OFFBOARD in HEARTBEAT.custom_mode (6 << 16).
pub const PX4_CUSTOM_MODE_OFFBOARD: u32 = 6 << 16;
/// PX4's AUTO.LAND in HEARTBEAT.custom_mode (main mode AUTO = 4 << 16, sub mode LAND = 6 << 24).
pub const PX4_CUSTOM_MODE_AUTO_LAND: u32 = (4 << 16) | (6 << 24);
/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param1 of MAV_CMD_DO_SET_MODE.
const CUSTOM_MODE_ENABLED: f32 = 1.0;
/// PX4's main mode number of OFFBOARD, param2 of MAV_CMD_DO_SET_MODE.
const PX4_MAIN_MODE_OFFBOARD: f32 = 6.0;
/// A stream with a gap longer than this starts again (PX4 wants at least 2 Hz).
const STREAM_GAP_NS: u64 = 500_000_000;

/// True when a PX4 custom_mode is OFFBOARD (main mode 6; the sub mode byte is unused there).
pub fn is_offboard(custom_mode: u32) -> bool {
    (custom_mode >> 16) & 0xff == 6
}

/// A COMMAND_LONG the link sends to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// MAV_CMD_DO_SET_MODE (176), custom mode enabled, PX4 main mode OFFBOARD.
    SetOffboard,
    /// MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 1.
    Arm,
    /// MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 0 (not forced: PX4 refuses in the air).
    Disarm,
    /// MAV_CMD_NAV_LAND (21) where the vehicle is.
    Land,
    /// MAV_CMD_SET_MESSAGE_INTERVAL (511): message id, interval in µs.
    MessageInterval {
        /// The MAVLink message id.
        message_id: u32,
        /// The interval, µs.
        interval_us: f32,
    },
}

impl Request {
    /// The MAV_CMD.
    pub fn command(&self) -> MavCmd {
        match self {
            Request::SetOffboard => MavCmd::MAV_CMD_DO_SET_MODE,
            Request::Arm | Request::Disarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Request::Land => MavCmd::MAV_CMD_NAV_LAND,
            Request::MessageInterval { .. } => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        }
    }

    /// A short name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Request::SetOffboard => "OFFBOARD (DO_SET_MODE)",
            Request::Arm => "arm (COMPONENT_ARM_DISARM 1)",
            Request::Disarm => "disarm (COMPONENT_ARM_DISARM 0)",
            Request::Land => "land (NAV_LAND)",
            Request::MessageInterval { .. } => "SET_MESSAGE_INTERVAL",
        }
    }

    /// True when the vehicle's heartbeat shows the request's effect.
    pub fn shown(&self, hb: &HeartbeatView) -> bool {
        match self {
            Request::SetOffboard => is_offboard(hb.custom_mode),
            Request::Arm => hb.armed,
            Request::Disarm => !hb.armed,
            Request::Land => hb.custom_mode == PX4_CUSTOM_MODE_AUTO_LAND || !hb.armed,
            Request::MessageInterval { .. } => true,
        }
    }

    /// The COMMAND_LONG to `target`, with `confirmation` (0 on the first send).
    pub fn message(&self, system: u8, component: u8, confirmation: u8) -> MavMessage {
        let mut p = [0.0f32; 7];
        match self {
            Request::SetOffboard => {
                p[0] = CUSTOM_MODE_ENABLED;
                p[1] = PX4_MAIN_MODE_OFFBOARD;
            }
            Request::Arm => p[0] = 1.0,
            Request::Disarm => p[0] = 0.0,
            Request::Land => {
                // abort altitude, land mode, -, yaw (NaN: keep), lat, lon (NaN: here), altitude
                p[3] = f32::NAN;
                p[4] = f32::NAN;
                p[5] = f32::NAN;
                p[6] = f32::NAN;
            }
            Request::MessageInterval {
                message_id,
                interval_us,
            } => {
                p[0] = *message_id as f32;
                p[1] = *interval_us;
            }
        }
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: self.command(),
            target_system: system,
            target_component: component,
            confirmation,
        })
    }
}

/// What the link knows of the vehicle from its heartbeats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HeartbeatView {
    /// A heartbeat arrived within the loss timeout.
    pub link_ok: bool,
    /// Armed.
    pub armed: bool,
    /// PX4 custom_mode.
    pub custom_mode: u32,
}

/// The retry rule of the command protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RetryRule {
    /// Retransmissions after the first send.
    pub retries: u32,
    /// Between sends, ns.
    pub retry_ns: u64,
}

/// One command in flight: sent, waiting for its ACK and its effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pending {
    /// What was asked.
    pub request: Request,
    /// Sends so far (the first included).
    pub sends: u32,
    /// When the next send (or the end of the last window) is due, ns.
    pub next_ns: u64,
    /// An ACK said ACCEPTED.
    pub accepted: bool,
    /// The last ACK's result.
    pub last_result: Option<MavResult>,
}

/// What a pending command wants now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Poll {
    /// Complete: ACK accepted and the heartbeat shows it.
    Complete,
    /// Send it (again) with this confirmation.
    Send(u8),
    /// Waiting for the ACK or the heartbeat.
    Wait,
    /// The last window ended incomplete: refused.
    Exhausted,
}

impl Pending {
    /// A new command, first send due now.
    pub fn new(request: Request, now_ns: u64) -> Self {
        Self {
            request,
            sends: 0,
            next_ns: now_ns,
            accepted: false,
            last_result: None,
        }
    }

    /// Nothing more to send: only waits (with no time limit) for the heartbeat to show
    /// `request`'s effect (after NAV_LAND, PX4's own disarm after landing).
    pub fn awaiting(request: Request) -> Self {
        Self {
            request,
            sends: 0,
            next_ns: u64::MAX,
            accepted: true,
            last_result: None,
        }
    }

    /// Takes a COMMAND_ACK of this command's MAV_CMD.
    pub fn on_ack(&mut self, result: MavResult) {
        self.last_result = Some(result);
        if result == MavResult::MAV_RESULT_ACCEPTED {
            self.accepted = true;
        }
    }

    /// What to do at `now_ns`.
    pub fn poll(&mut self, now_ns: u64, hb: &HeartbeatView, rule: RetryRule) -> Poll {
        if self.accepted && self.request.shown(hb) {
            return Poll::Complete;
        }
        if now_ns < self.next_ns {
            return Poll::Wait;
        }
        if self.sends > rule.retries {
            return Poll::Exhausted;
        }
        let confirmation = self.sends.min(255) as u8;
        self.sends += 1;
        self.next_ns = now_ns + rule.retry_ns;
        Poll::Send(confirmation)
    }

    /// How the refusal reads in a log.
    pub fn refusal(&self) -> String {
        let result = match self.last_result {
            Some(r) => format!("last COMMAND_ACK {r:?}"),
            None => "no COMMAND_ACK at all".to_string(),
        };
        let shown = if self.accepted {
            ", accepted but the heartbeat never showed it"
        } else {
            ""
        };
        format!(
            "{} refused after {} sends: {result}{shown}",
            self.request.name(),
            self.sends
        )
    }
}

/// A COMMAND_ACK for `command` with `result`, taken by the command in flight when it is of that
/// MAV_CMD. True when taken. (The flight protocol and the set-up share it.)
fn ack_pending(pending: &mut Option<Pending>, command: MavCmd, result: MavResult) -> bool {
    match pending {
        Some(p) if p.request.command() == command => {
            p.on_ack(result);
            true
        }
        _ => false,
    }
}

/// How a poll of the command in flight ended.
enum Polled {
    /// Nothing in flight, or waiting.
    Idle,
    /// Send it (again) with this confirmation.
    Send(Request, u8),
    /// Complete: it left the slot.
    Complete(Request),
    /// Refused after every retry (the reason): it left the slot.
    Refused(Request, String),
}

/// Polls the command in flight at `now_ns`; a complete or refused one leaves `pending`.
/// (The flight protocol and the set-up share it.)
fn poll_pending(
    pending: &mut Option<Pending>,
    now_ns: u64,
    hb: &HeartbeatView,
    rule: RetryRule,
) -> Polled {
    let Some(p) = pending else {
        return Polled::Idle;
    };
    match p.poll(now_ns, hb, rule) {
        Poll::Wait => Polled::Idle,
        Poll::Send(c) => Polled::Send(p.request, c),
        Poll::Complete => {
            let r = p.request;
            *pending = None;
            Polled::Complete(r)
        }
        Poll::Exhausted => {
            let why = p.refusal();
            let r = p.request;
            *pending = None;
            Polled::Refused(r, why)
        }
    }
}

/// Why the flight state changed (for the log).
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// From.
    pub from: FlightState,
    /// To.
    pub to: FlightState,
    /// Why, in words.
    pub why: String,
}

/// What one tick of the machine produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlightOut {
    /// A COMMAND_LONG to send: the request and its confirmation.
    pub send: Option<(Request, u8)>,
    /// A state change.
    pub transition: Option<Transition>,
}

/// The timing of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlightConfig {
    /// The command retry rule.
    pub rule: RetryRule,
    /// Approved setpoints must flow this long before OFFBOARD is requested, ns.
    pub stream_before_ns: u64,
}

/// One vehicle's offboard protocol.
#[derive(Debug, Clone)]
pub struct Flight {
    config: FlightConfig,
    state: FlightState,
    pending: Option<Pending>,
    stream_since_ns: Option<u64>,
    last_setpoint_ns: u64,
}

impl Flight {
    /// Idle.
    pub fn new(config: FlightConfig) -> Self {
        Self {
            config,
            state: FlightState::Idle,
            pending: None,
            stream_since_ns: None,
            last_setpoint_ns: 0,
        }
    }

    /// The state.
    pub fn state(&self) -> FlightState {
        self.state
    }

    /// The command in flight.
    pub fn pending(&self) -> Option<&Pending> {
        self.pending.as_ref()
    }

    /// True in the states where the vehicle is (or is being made) the link's to fly.
    pub fn engaged(&self) -> bool {
        matches!(
            self.state,
            FlightState::RequestingOffboard
                | FlightState::Arming
                | FlightState::Flying
                | FlightState::Disarming
        )
    }

    fn go(&mut self, to: FlightState, why: impl Into<String>) -> Option<Transition> {
        let from = self.state;
        self.state = to;
        Some(Transition {
            from,
            to,
            why: why.into(),
        })
    }

    /// An approved setpoint (or a link hold of one) was written at `now_ns`.
    pub fn on_setpoint(&mut self, now_ns: u64) {
        if self.stream_since_ns.is_none()
            || now_ns.saturating_sub(self.last_setpoint_ns) > STREAM_GAP_NS
        {
            self.stream_since_ns = Some(now_ns);
        }
        self.last_setpoint_ns = now_ns;
    }

    /// How long approved setpoints have flowed without a gap, at `now_ns`.
    pub fn streamed_ns(&self, now_ns: u64) -> u64 {
        match self.stream_since_ns {
            Some(since) if now_ns.saturating_sub(self.last_setpoint_ns) <= STREAM_GAP_NS => {
                now_ns.saturating_sub(since)
            }
            _ => 0,
        }
    }

    /// The operator's Start. Taken from Idle, Done, LeftOffboard and Refused (a new flight, or
    /// taking a vehicle back on purpose); ignored (returns `None`) while a flight is running.
    pub fn start(&mut self) -> Option<Transition> {
        match self.state {
            FlightState::Idle
            | FlightState::Done
            | FlightState::LeftOffboard
            | FlightState::Refused => {
                self.pending = None;
                self.go(
                    FlightState::Streaming,
                    "operator Start: streaming approved setpoints before OFFBOARD",
                )
            }
            _ => None,
        }
    }

    /// The operator's Stop at `now_ns`: an armed vehicle is sent NAV_LAND (Disarming until its
    /// heartbeat shows disarmed); one that is not armed is Done at once (nothing to land). A
    /// vehicle already disarming after touchdown goes on disarming.
    pub fn stop(&mut self, now_ns: u64, hb: &HeartbeatView) -> Option<Transition> {
        if self.state == FlightState::Idle && !hb.armed {
            return None;
        }
        if self.state == FlightState::Disarming {
            return None;
        }
        if hb.armed {
            self.pending = Some(Pending::new(Request::Land, now_ns));
            self.go(
                FlightState::Disarming,
                "operator Stop: landing where it is (NAV_LAND), PX4 disarms after landing",
            )
        } else {
            self.pending = None;
            if self.state == FlightState::Done {
                return None;
            }
            self.go(
                FlightState::Done,
                "operator Stop: not armed, nothing to land",
            )
        }
    }

    /// An approved command in phase Touchdown (the follower only): a flying vehicle is disarmed.
    pub fn touchdown(&mut self, now_ns: u64) -> Option<Transition> {
        if self.state != FlightState::Flying {
            return None;
        }
        self.pending = Some(Pending::new(Request::Disarm, now_ns));
        self.go(FlightState::Disarming, "touchdown: disarming")
    }

    /// A COMMAND_ACK for `command` with `result`.
    pub fn on_ack(&mut self, command: MavCmd, result: MavResult) -> bool {
        ack_pending(&mut self.pending, command, result)
    }

    /// One tick at `now_ns` with the vehicle's heartbeat view.
    pub fn tick(&mut self, now_ns: u64, hb: &HeartbeatView) -> FlightOut {
        let mut out = FlightOut::default();
        match self.state {
            FlightState::Streaming
                if hb.link_ok && self.streamed_ns(now_ns) >= self.config.stream_before_ns =>
            {
                out.transition = self.go(
                    FlightState::RequestingOffboard,
                    format!(
                        "approved setpoints flowed for {:.1} s: requesting OFFBOARD",
                        self.streamed_ns(now_ns) as f64 / 1e9
                    ),
                );
                self.pending = Some(Pending::new(Request::SetOffboard, now_ns));
            }
            FlightState::Flying => {
                if hb.link_ok && !is_offboard(hb.custom_mode) {
                    out.transition = self.go(
                        FlightState::LeftOffboard,
                        format!(
                            "the vehicle left OFFBOARD on its own (custom_mode {:#x}): not taken back",
                            hb.custom_mode
                        ),
                    );
                } else if hb.link_ok && !hb.armed {
                    out.transition = self.go(FlightState::Done, "the vehicle disarmed on its own");
                }
                return out;
            }
            _ => {}
        }
        match poll_pending(&mut self.pending, now_ns, hb, self.config.rule) {
            Polled::Idle => {}
            Polled::Send(r, c) => out.send = Some((r, c)),
            Polled::Refused(_, why) => {
                out.transition = self.go(FlightState::Refused, why);
            }
            Polled::Complete(done) => {
                let t = match done {
                    Request::SetOffboard => {
                        let mut next = Pending::new(Request::Arm, now_ns);
                        if let Poll::Send(c) = next.poll(now_ns, hb, self.config.rule) {
                            out.send = Some((next.request, c));
                        }
                        self.pending = Some(next);
                        self.go(FlightState::Arming, "in OFFBOARD: arming")
                    }
                    Request::Arm => self.go(FlightState::Flying, "armed in OFFBOARD: flying"),
                    Request::Disarm => self.go(FlightState::Done, "disarmed"),
                    Request::Land => {
                        if hb.armed {
                            // Landing: Done when the heartbeat shows disarmed (see below).
                            self.pending = Some(Pending::awaiting(Request::Disarm));
                            None
                        } else {
                            self.go(FlightState::Done, "landed and disarmed")
                        }
                    }
                    Request::MessageInterval { .. } => None,
                };
                out.transition = t;
            }
        }
        out
    }
}

/// The set-up commands of a vehicle (SET_MESSAGE_INTERVAL), sent one at a time with the same
/// retry rule once its heartbeat is seen, and again whenever it comes back after a loss (a
/// rebooted autopilot forgets the rates). Complete on an ACCEPTED ACK; a refused one is
/// reported and skipped.
#[derive(Debug, Clone, Default)]
pub struct Setup {
    queue: Vec<Request>,
    pending: Option<Pending>,
}

/// What the set-up produced at a tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SetupOut {
    /// A COMMAND_LONG to send.
    pub send: Option<(Request, u8)>,
    /// A request accepted.
    pub accepted: Option<Request>,
    /// A request refused after every retry, with the reason.
    pub refused: Option<(Request, String)>,
}

impl Setup {
    /// Queues `requests` (replacing what was left).
    pub fn begin(&mut self, requests: &[Request]) {
        self.queue = requests.iter().rev().copied().collect();
        self.pending = None;
    }

    /// True when nothing is left to send.
    pub fn idle(&self) -> bool {
        self.queue.is_empty() && self.pending.is_none()
    }

    /// A COMMAND_ACK of SET_MESSAGE_INTERVAL.
    pub fn on_ack(&mut self, command: MavCmd, result: MavResult) -> bool {
        ack_pending(&mut self.pending, command, result)
    }

    /// One tick.
    pub fn tick(&mut self, now_ns: u64, hb: &HeartbeatView, rule: RetryRule) -> SetupOut {
        let mut out = SetupOut::default();
        if self.pending.is_none() {
            match self.queue.pop() {
                Some(r) => self.pending = Some(Pending::new(r, now_ns)),
                None => return out,
            }
        }
        match poll_pending(&mut self.pending, now_ns, hb, rule) {
            Polled::Idle => {}
            Polled::Send(r, c) => out.send = Some((r, c)),
            Polled::Complete(r) => out.accepted = Some(r),
            Polled::Refused(r, why) => out.refused = Some((r, why)),
        }
        out
    }
}
