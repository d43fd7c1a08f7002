//! The process: iceoryx2 in, MAVLink out, in one event-driven main thread.

use crate::config::{vehicle_name, LinkSettings, OdometryVelocity, VisionMessage};
use crate::conn::{OpenLinkError, RateLimit, RxEvent, Sent, VehicleLink};
use crate::encode::{
    gcs_heartbeat, odometry_message, setpoint_message, vision_message, EncodeError, Target,
    VisionNoise,
};
use crate::offboard::{Flight, FlightConfig, FlightOut, HeartbeatView, Request, RetryRule, Setup};
use crate::stream::{CommandOutcome, SetpointStream, Slot};
use iceoryx2::prelude::*;
use mavlink::dialects::common::{MavCmd, MavMessage, TIMESYNC_DATA};
use perch_common::{now_ns, waitset, Figures, Inlet, Outlet, PerchNode, Shutdown, StatsOutlet};
use perch_ipc::{
    BodyPose, Command, FlightState, MocapFrame, OperatorOp, OperatorRequest, Phase, Topic,
    VehicleSetpoint, VehicleState, VehicleStatus, BODY_FOLLOWER, VEHICLES,
};
use std::time::Duration;

/// The grid of the hold repetition, the heartbeat and the status (20 ms = the 50 Hz stream).
pub const TICK: Duration = Duration::from_millis(20);
const TICK_NS: u64 = 20_000_000;
const HEARTBEAT_NS: u64 = 1_000_000_000;
const STATUS_NS: u64 = 100_000_000;
/// EXTENDED_SYS_STATE's message id.
const MSG_EXTENDED_SYS_STATE: u32 = 245;
/// LOCAL_POSITION_NED's message id.
const MSG_LOCAL_POSITION_NED: u32 = 32;

/// Running the link failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The iceoryx2 node.
    #[error(transparent)]
    Node(#[from] perch_common::NodeError),
    /// A topic's service.
    #[error(transparent)]
    Open(#[from] perch_ipc::OpenError),
    /// A vehicle's connection.
    #[error(transparent)]
    Link(#[from] OpenLinkError),
    /// The WaitSet.
    #[error("the WaitSet failed: {0}")]
    WaitSet(String),
}

/// The link's counters (published in its stats).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// SET_POSITION_TARGET_LOCAL_NED written (commands and holds).
    pub setpoints: u64,
    /// VISION_POSITION_ESTIMATE written.
    pub vision: u64,
    /// Autopilot HEARTBEATs received, all vehicles.
    pub heartbeats_in: u64,
    /// Messages from unexpected system ids, dropped.
    pub rejected: u64,
    /// Frames that did not decode, dropped.
    pub undecodable: u64,
    /// Damaged stretches of received bytes (garbage, truncated, bad CRC), dropped.
    pub damaged: u64,
    /// MAVLink 1 frames, refused.
    pub mavlink1: u64,
    /// Unsigned frames refused on links with `require_signed`.
    pub unsigned: u64,
    /// Signed frames whose signature did not verify, refused.
    pub bad_signature: u64,
    /// Datagrams from another address than a vehicle's (configured or pinned), dropped.
    pub foreign: u64,
    /// Times a learnt (udpin, udpbcast) vehicle address was pinned or moved.
    pub peer_changes: u64,
    /// Writes that failed (counted by each connection).
    pub send_errors: u64,
    /// Link-hold episodes (commands stopped).
    pub link_holds: u64,
    /// Inputs not forwarded: stale commands, refused setpoints, stale or unusable poses.
    pub dropped_inputs: u64,
}

/// The link's figures.
#[derive(Debug)]
pub struct LinkFigures {
    /// Datagram written minus the command's origin (the guidance tick deadline).
    pub setpoint_latency: Figures,
    /// Datagram written minus the setpoint's publish time in guidance: the setpoint's two
    /// hops (guidance to safety to the link) and the write, without the tick's own wake-up
    /// and integration (guidance setpoints only, not safety's holds).
    pub setpoint_hops: Figures,
    /// Datagram written minus the command's publish time in safety: the last hop and the
    /// write (every command, holds included).
    pub command_hop: Figures,
    /// Datagram written minus the frame's receive time.
    pub vision_latency: Figures,
    /// Between consecutive setpoint writes to the follower (period 20 ms; an interval over 30 ms
    /// misses `round(interval / 20 ms) - 1`).
    pub setpoint_interval: Figures,
    /// TIMESYNC round trips, both vehicles.
    pub timesync_rtt: Figures,
}

impl Default for LinkFigures {
    fn default() -> Self {
        Self {
            setpoint_latency: Figures::new("setpoint-latency", 0),
            setpoint_hops: Figures::new("setpoint-hops", 0),
            command_hop: Figures::new("command-hop", 0),
            vision_latency: Figures::new("vision-latency", 0),
            setpoint_interval: Figures::new("setpoint-interval", TICK_NS),
            timesync_rtt: Figures::new("timesync-rtt", 0),
        }
    }
}

/// Missed periods of one setpoint interval: 0 up to 30 ms, else `round(interval / 20 ms) - 1`.
pub fn missed_periods(interval_ns: u64) -> u64 {
    if interval_ns <= 30_000_000 {
        0
    } else {
        ((interval_ns + TICK_NS / 2) / TICK_NS).saturating_sub(1)
    }
}

struct Link {
    settings: LinkSettings,
    start_ns: u64,
    vehicles: Vec<VehicleLink>,
    stream: SetpointStream,
    counters: Counters,
    figures: LinkFigures,
    setpoints_sent: [u64; VEHICLES],
    vision_sent: [u64; VEHICLES],
    last_follower_write_ns: Option<u64>,
    /// The covariance model.
    noise: VisionNoise,
    drop_log: RateLimit,
    publish_log: RateLimit,
    status: Outlet<VehicleStatus>,
    stats: StatsOutlet,
    last_status: Option<[VehicleState; VEHICLES]>,
    last_status_ns: u64,
    next_heartbeat_ns: u64,
    /// Per vehicle (by position in `vehicles`): the offboard protocol.
    flights: Vec<Flight>,
    /// Per vehicle: the SET_MESSAGE_INTERVAL requests.
    setups: Vec<Setup>,
    /// Per vehicle: the heartbeat was fresh at the last tick.
    link_was_ok: Vec<bool>,
    /// Per vehicle: the last TIMESYNC offset (vehicle minus ours), ns, and how many were measured.
    offsets: Vec<(i64, u64)>,
    rule: RetryRule,
    next_timesync_ns: u64,
    last_operator_id: Option<u64>,
    /// COMMAND_LONGs sent (retries included), ACKs received, TIMESYNC requests answered.
    commands_sent: u64,
    acks: u64,
    /// COMMAND_ACK logs, at most 10 a second (a flood of ACKs is not a flood of lines).
    ack_log: RateLimit,
    timesync_answered: u64,
    /// `link/preflight`: per vehicle the parameter reads and the TIMESYNC round trips.
    preflight: Outlet<perch_ipc::LinkPreflight>,
    param_readers: Vec<crate::preflight::ParamReader>,
    round_trips: Vec<crate::preflight::RoundTrips>,
    next_preflight_ns: u64,
}

/// Runs the link until `shutdown` is requested.
pub fn run(settings: LinkSettings, shutdown: &Shutdown) -> Result<Counters, RunError> {
    let node = PerchNode::new("link", &settings.namespace)?;
    let commands: Inlet<Command> = node.inlet(Topic::Command)?;
    let frames: Inlet<MocapFrame> = node.inlet(Topic::Frame)?;
    let operator: Inlet<OperatorRequest> = node.inlet(Topic::Operator)?;
    let status = node.outlet::<VehicleStatus>(Topic::Vehicles)?;
    let preflight = node.outlet::<perch_ipc::LinkPreflight>(Topic::Preflight)?;
    let stats = StatsOutlet::new(&node, "link")?;
    let mut vehicles = Vec::new();
    for spec in &settings.vehicles {
        let v = VehicleLink::open(
            spec,
            settings.config.gcs_system_id,
            settings.config.gcs_component_id,
        )?;
        let signing = match spec.key {
            Some(_) => format!(
                "signed (link id {}{})",
                spec.config.signing_link_id,
                if spec.config.require_signed {
                    ", unsigned frames refused"
                } else {
                    ""
                }
            ),
            None => "unsigned".to_string(),
        };
        tracing::info!(
            vehicle = %spec.config.name,
            "{} (system {}, component {}), {signing}",
            spec.config.url,
            spec.config.system_id,
            spec.config.component_id
        );
        vehicles.push(v);
    }
    // After the receiver threads exist: only this (sending) thread gets the real-time settings.
    settings.config.rt.apply("link");
    let start_ns = now_ns();
    let c = &settings.config;
    let rule = RetryRule {
        retries: c.command_retries,
        retry_ns: c.command_retry_ms * 1_000_000,
    };
    let flight_config = FlightConfig {
        rule,
        stream_before_ns: c.stream_before_offboard_ms * 1_000_000,
    };
    let n = vehicles.len();
    let noise = VisionNoise {
        floor_m: c.vision_sigma_floor_m,
        floor_rad: c.vision_sigma_floor_rad,
        lever_m: c.vision_lever_m,
    };
    let mut link = Link {
        flights: vec![Flight::new(flight_config); n],
        setups: vec![Setup::default(); n],
        link_was_ok: vec![false; n],
        offsets: vec![(0, 0); n],
        rule,
        next_timesync_ns: start_ns,
        last_operator_id: None,
        commands_sent: 0,
        acks: 0,
        ack_log: RateLimit::new(std::time::Duration::from_millis(100)),
        timesync_answered: 0,
        stream: SetpointStream::new(settings.config.command_timeout_ms * 1_000_000),
        settings,
        start_ns,
        vehicles,
        counters: Counters::default(),
        figures: LinkFigures::default(),
        setpoints_sent: [0; VEHICLES],
        vision_sent: [0; VEHICLES],
        last_follower_write_ns: None,
        noise,
        drop_log: RateLimit::new(Duration::from_secs(1)),
        publish_log: RateLimit::new(Duration::from_secs(5)),
        status,
        stats,
        last_status: None,
        last_status_ns: 0,
        next_heartbeat_ns: start_ns,
        preflight,
        param_readers: vec![Default::default(); n],
        round_trips: vec![Default::default(); n],
        next_preflight_ns: start_ns,
    };

    let ws = waitset().map_err(RunError::WaitSet)?;
    let tick = ws
        .attach_interval(TICK)
        .map_err(|e| RunError::WaitSet(format!("cannot attach the 20 ms interval: {e:?}")))?;
    // attached once: reading an inlet takes `&self`, so the guards stay for the whole run
    // (no epoll_ctl on the way of a command)
    let gc = ws
        .attach_notification(&commands.listener)
        .map_err(|e| RunError::WaitSet(format!("cannot attach the command listener: {e:?}")))?;
    let gf = ws
        .attach_notification(&frames.listener)
        .map_err(|e| RunError::WaitSet(format!("cannot attach the frame listener: {e:?}")))?;
    let go = ws
        .attach_notification(&operator.listener)
        .map_err(|e| RunError::WaitSet(format!("cannot attach the operator listener: {e:?}")))?;
    link.on_tick(now_ns());
    // A sample arrived after its notification was consumed: serve it without waiting.
    let mut pending = false;
    while !shutdown.requested() {
        // which listeners fired: only theirs are drained (an empty drain is a system call)
        let (mut got_tick, mut got_cmd, mut got_frame, mut got_op) = (false, false, false, false);
        ws.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&tick) {
                    got_tick = true;
                } else if id.has_event_from(&gc) {
                    got_cmd = true;
                } else if id.has_event_from(&gf) {
                    got_frame = true;
                } else if id.has_event_from(&go) {
                    got_op = true;
                }
                CallbackProgression::Continue
            },
            if pending {
                Duration::ZERO
            } else {
                Duration::from_millis(100)
            },
        )
        .map_err(|e| RunError::WaitSet(format!("wait failed: {e:?}")))?;
        // Commands first, read from shared memory (no system call): the setpoint's way to
        // the socket; the notifications are consumed after.
        while let Some(cmd) = commands.next() {
            link.on_command(&cmd);
        }
        while let Some(req) = operator.next() {
            link.on_operator(&req);
        }
        while let Some(frame) = frames.next() {
            link.on_frame(&frame);
        }
        if got_cmd {
            commands.drain_events();
        }
        if got_frame {
            frames.drain_events();
        }
        if got_op {
            operator.drain_events();
        }
        pending = commands.has_samples() || operator.has_samples() || frames.has_samples();
        if got_tick {
            link.on_tick(now_ns());
        }
    }
    tracing::info!(
        "stopping: {:?}; COMMAND_LONGs sent {}, ACKs {}, TIMESYNC requests answered {}; flight states [{}]",
        link.counters,
        link.commands_sent,
        link.acks,
        link.timesync_answered,
        link.flight_summary()
    );
    link.publish_stats();
    for v in &mut link.vehicles {
        v.close();
    }
    Ok(link.counters)
}

impl Link {
    fn time_boot_ms(&self, now: u64) -> u32 {
        (now.saturating_sub(self.start_ns) / 1_000_000) as u32
    }

    fn target(v: &VehicleLink) -> Target {
        Target {
            system: v.spec.config.system_id,
            component: v.spec.config.component_id,
        }
    }

    fn dropped(&mut self, what: std::fmt::Arguments<'_>) {
        self.counters.dropped_inputs += 1;
        if let Some(n) = self.drop_log.hit(now_ns()) {
            tracing::warn!(
                "not forwarded: {what} ({n} since the last report, {} in all)",
                self.counters.dropped_inputs
            );
        }
    }

    /// Writes a setpoint to vehicle `k` (position in `self.vehicles`); returns the write time.
    fn write_setpoint(&mut self, k: usize, sp: &VehicleSetpoint) -> Option<u64> {
        let now = now_ns();
        let v = &self.vehicles[k];
        let (index, target) = (v.spec.index, Self::target(v));
        let msg = match setpoint_message(sp, target, self.time_boot_ms(now)) {
            Ok(m) => m,
            Err(e) => {
                // check_setpoint ran before: unreachable in practice, but never a panic.
                self.dropped(format_args!("{} setpoint: {e}", vehicle_name(index)));
                return None;
            }
        };
        if !self.write(k, &msg) {
            return None;
        }
        let written = now_ns();
        self.counters.setpoints += 1;
        self.setpoints_sent[index] += 1;
        self.flights[k].on_setpoint(written);
        if index == BODY_FOLLOWER {
            if let Some(last) = self.last_follower_write_ns {
                let interval = written.saturating_sub(last);
                self.figures.setpoint_interval.record(interval);
                self.figures
                    .setpoint_interval
                    .miss(missed_periods(interval));
            }
            self.last_follower_write_ns = Some(written);
        }
        Some(written)
    }

    fn write(&mut self, k: usize, msg: &MavMessage) -> bool {
        match self.vehicles[k].send(msg) {
            Sent::Written(_) => true,
            Sent::NoPeer => false,
            Sent::Failed => false,
        }
    }

    fn on_command(&mut self, cmd: &Command) {
        let now = now_ns();
        match self.stream.on_command(cmd, now) {
            CommandOutcome::Stale { age_ns } => {
                let timeout = self.settings.config.command_timeout_ms;
                self.dropped(format_args!(
                    "command {} is {:.1} ms old (timeout {timeout} ms)",
                    cmd.seq,
                    age_ns as f64 / 1e6,
                ));
            }
            CommandOutcome::Fresh { slots, resumed } => {
                if cmd.phase == Phase::Touchdown as u8 {
                    self.on_touchdown(now);
                }
                if resumed {
                    tracing::info!(
                        "approved commands are back (command {}): hold ended",
                        cmd.seq
                    );
                }
                for k in 0..self.vehicles.len() {
                    let index = self.vehicles[k].spec.index;
                    match slots[index] {
                        Slot::Send(sp) => {
                            if let Some(written) = self.write_setpoint(k, &sp) {
                                self.figures
                                    .setpoint_latency
                                    .record(written.saturating_sub(cmd.origin_ns));
                                self.figures
                                    .command_hop
                                    .record(written.saturating_sub(cmd.publish_ns));
                                if cmd.setpoint_publish_ns != 0 {
                                    self.figures
                                        .setpoint_hops
                                        .record(written.saturating_sub(cmd.setpoint_publish_ns));
                                }
                            }
                        }
                        Slot::Nothing => {
                            if index == BODY_FOLLOWER {
                                // Safety stopped the follower's stream on purpose: the next
                                // write starts a new run of intervals.
                                self.last_follower_write_ns = None;
                            }
                        }
                        Slot::Refused(e) => self.dropped(format_args!(
                            "{} setpoint of command {}: {e}",
                            vehicle_name(index),
                            cmd.seq
                        )),
                    }
                }
            }
        }
    }

    fn vision_of(&self, body: &BodyPose, capture_ns: u64) -> Result<MavMessage, EncodeError> {
        let c = &self.settings.config;
        match c.vision_message {
            VisionMessage::VisionPositionEstimate => vision_message(body, capture_ns, &self.noise),
            VisionMessage::Odometry => odometry_message(
                body,
                capture_ns,
                &self.noise,
                c.odometry_velocity == OdometryVelocity::Mocap,
            ),
        }
    }

    fn on_frame(&mut self, frame: &MocapFrame) {
        let now = now_ns();
        let age = now.saturating_sub(frame.receive_ns);
        let limit = self.settings.config.vision_max_age_ms;
        if age > limit * 1_000_000 {
            self.dropped(format_args!(
                "mocap frame {} is {:.1} ms old (limit {limit} ms)",
                frame.seq,
                age as f64 / 1e6,
            ));
            return;
        }
        // Decimation: the frames 1, N+1, 2N+1, ... of the mocap's sequence (a stale or lost
        // frame does not shift the choice).
        let every = u64::from(self.settings.config.vision_every.max(1));
        if !frame.seq.saturating_sub(1).is_multiple_of(every) {
            return;
        }
        for k in 0..self.vehicles.len() {
            let index = self.vehicles[k].spec.index;
            let body = &frame.bodies[index];
            if !body.is_valid() {
                // Not tracked in this frame: nothing to forward (PX4 sees the gap as no vision).
                continue;
            }
            let msg = match self.vision_of(body, frame.capture_ns) {
                Ok(m) => m,
                Err(e) => {
                    self.dropped(format_args!(
                        "{} pose of frame {}: {e}",
                        vehicle_name(index),
                        frame.seq
                    ));
                    continue;
                }
            };
            if self.write(k, &msg) {
                let written = now_ns();
                self.counters.vision += 1;
                self.vision_sent[index] += 1;
                self.figures
                    .vision_latency
                    .record(written.saturating_sub(frame.receive_ns));
            }
        }
    }

    fn on_tick(&mut self, now: u64) {
        // The hold: repeat the last approved positions with zero feed-forward.
        let t = self.stream.on_tick(now);
        if t.entered_hold {
            self.counters.link_holds += 1;
            let held: Vec<&str> = (0..VEHICLES)
                .filter(|&i| t.send[i].is_some())
                .map(vehicle_name)
                .collect();
            tracing::warn!(
                "no approved command for {} ms: link hold, repeating the last approved position of [{}] with zero feed-forward at 50 Hz",
                self.settings.config.command_timeout_ms,
                held.join(", ")
            );
        }
        for k in 0..self.vehicles.len() {
            if let Some(sp) = t.send[self.vehicles[k].spec.index] {
                self.write_setpoint(k, &sp);
            }
        }
        // The GCS heartbeat at 1 Hz.
        if now >= self.next_heartbeat_ns {
            let hb = gcs_heartbeat();
            for k in 0..self.vehicles.len() {
                self.write(k, &hb);
            }
            self.next_heartbeat_ns += HEARTBEAT_NS;
            if self.next_heartbeat_ns <= now {
                self.next_heartbeat_ns = now + HEARTBEAT_NS;
            }
        }
        // The offboard protocol, the set-up commands and TIMESYNC.
        self.protocol_tick(now);
        self.preflight_tick(now);
        // Status at 10 Hz and on every change.
        let states = self.states(now);
        let changed = self.last_status.is_some_and(|last| {
            last.iter().zip(&states).any(|(a, b)| {
                (a.armed, a.custom_mode, a.base_mode, a.system_status)
                    != (b.armed, b.custom_mode, b.base_mode, b.system_status)
                    || (a.landed_state, a.link_ok, a.link_hold, a.flight)
                        != (b.landed_state, b.link_ok, b.link_hold, b.flight)
            })
        });
        if changed
            || self.last_status.is_none()
            || now.saturating_sub(self.last_status_ns) + TICK_NS / 2 >= STATUS_NS
        {
            self.publish_status(states, now);
        }
        self.publish_stats_maybe();
    }

    fn states(&mut self, now: u64) -> [VehicleState; VEHICLES] {
        let timeout_ns = self.settings.config.heartbeat_timeout_ms * 1_000_000;
        let mut out = [VehicleState::default(); VEHICLES];
        let (mut hb, mut rej, mut undec, mut send_err) = (0, 0, 0, 0);
        let (mut damaged, mut v1, mut unsigned, mut badsig) = (0, 0, 0, 0);
        let (mut foreign, mut peer_changes) = (0, 0);
        for v in &self.vehicles {
            let t = v.telemetry();
            let i = v.spec.index;
            hb += t.heartbeats;
            rej += t.rejected;
            undec += t.undecodable;
            damaged += t.damaged;
            v1 += t.mavlink1;
            unsigned += t.unsigned;
            badsig += t.bad_signature;
            foreign += t.foreign;
            peer_changes += t.peer_changes;
            send_err += v.send_errors();
            out[i] = VehicleState {
                last_heartbeat_ns: t.last_heartbeat_ns,
                heartbeats: t.heartbeats,
                setpoints_sent: self.setpoints_sent[i],
                vision_sent: self.vision_sent[i],
                rejected: t.refused(),
                custom_mode: t.custom_mode,
                system_id: t.system_id,
                base_mode: t.base_mode,
                system_status: t.system_status,
                armed: u8::from(t.armed),
                landed_state: t.landed_state,
                link_ok: u8::from(t.link_ok(now, timeout_ns)),
                link_hold: u8::from(self.stream.holding_vehicle(i)),
                flight: FlightState::Idle as u8,
            };
        }
        for (k, v) in self.vehicles.iter().enumerate() {
            out[v.spec.index].flight = self.flights[k].state() as u8;
        }
        self.counters.heartbeats_in = hb;
        self.counters.rejected = rej;
        self.counters.undecodable = undec;
        self.counters.damaged = damaged;
        self.counters.mavlink1 = v1;
        self.counters.unsigned = unsigned;
        self.counters.bad_signature = badsig;
        self.counters.foreign = foreign;
        self.counters.peer_changes = peer_changes;
        self.counters.send_errors = send_err;
        out
    }

    /// The pre-flight parameter reads due, and the `link/preflight` report every REPORT_NS.
    fn preflight_tick(&mut self, now: u64) {
        for k in 0..self.vehicles.len() {
            let t = self.vehicles[k].telemetry();
            for m in self.param_readers[k].due(now, &t) {
                self.write(k, &m);
            }
        }
        if now < self.next_preflight_ns {
            return;
        }
        self.next_preflight_ns = now + crate::preflight::REPORT_NS;
        let mut vehicles = [perch_ipc::VehicleReport::default(); VEHICLES];
        for (k, v) in self.vehicles.iter().enumerate() {
            let t = v.telemetry();
            vehicles[v.spec.index] = crate::preflight::report(
                &t,
                &self.param_readers[k],
                &self.round_trips[k],
                v.spec.config.system_id,
            );
        }
        if let Err(e) = self
            .preflight
            .publish(|seq, publish_ns| perch_ipc::LinkPreflight {
                seq,
                publish_ns,
                vehicles,
            })
        {
            if let Some(n) = self.publish_log.hit(now) {
                tracing::warn!("{e} ({n} times since the last report)");
            }
        }
    }

    fn publish_status(&mut self, states: [VehicleState; VEHICLES], now: u64) {
        let operator_ack = self.last_operator_id.map_or(0, perch_ipc::ack);
        if let Err(e) = self.status.publish(|seq, publish_ns| VehicleStatus {
            seq,
            publish_ns,
            vehicles: states,
            operator_ack,
            _pad: [0; 4],
        }) {
            if let Some(n) = self.publish_log.hit(now) {
                tracing::warn!("{e} ({n} times since the last report)");
            }
        }
        self.last_status = Some(states);
        self.last_status_ns = now;
    }

    fn counter_list(&self) -> [(&'static str, u64); 14] {
        let c = &self.counters;
        [
            ("setpoints", c.setpoints),
            ("vision", c.vision),
            ("heartbeats-in", c.heartbeats_in),
            ("rejected", c.rejected),
            ("send-errors", c.send_errors),
            ("link-holds", c.link_holds),
            ("undecodable", c.undecodable),
            ("dropped-inputs", c.dropped_inputs),
            ("damaged", c.damaged),
            ("mavlink1", c.mavlink1),
            ("unsigned", c.unsigned),
            ("bad-signature", c.bad_signature),
            ("foreign", c.foreign),
            ("peer-changes", c.peer_changes),
        ]
    }

    fn publish_stats_maybe(&mut self) {
        let counters = self.counter_list();
        let f = &mut self.figures;
        self.stats.maybe_publish(
            &mut [
                &mut f.setpoint_latency,
                &mut f.setpoint_hops,
                &mut f.command_hop,
                &mut f.vision_latency,
                &mut f.setpoint_interval,
                &mut f.timesync_rtt,
            ],
            &counters,
        );
    }

    fn publish_stats(&mut self) {
        let counters = self.counter_list();
        let f = &self.figures;
        self.stats.publish(
            &[
                &f.setpoint_latency,
                &f.setpoint_hops,
                &f.command_hop,
                &f.vision_latency,
                &f.setpoint_interval,
                &f.timesync_rtt,
            ],
            &counters,
        );
    }

    fn flight_summary(&self) -> String {
        self.vehicles
            .iter()
            .zip(&self.flights)
            .map(|(v, f)| format!("{}: {}", v.spec.config.name, f.state()))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn heartbeat_view(&self, k: usize, now: u64) -> HeartbeatView {
        let t = self.vehicles[k].telemetry();
        HeartbeatView {
            link_ok: t.link_ok(now, self.settings.config.heartbeat_timeout_ms * 1_000_000),
            armed: t.armed,
            custom_mode: t.custom_mode,
        }
    }

    fn log_transition(&self, k: usize, out: &FlightOut) {
        let Some(t) = &out.transition else {
            return;
        };
        let name = &self.vehicles[k].spec.config.name;
        match t.to {
            FlightState::Refused => {
                tracing::error!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why)
            }
            FlightState::LeftOffboard => {
                tracing::warn!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why)
            }
            _ => tracing::info!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why),
        }
    }

    fn on_operator(&mut self, req: &OperatorRequest) {
        let now = now_ns();
        if self.last_operator_id == Some(req.id) {
            return;
        }
        self.last_operator_id = Some(req.id);
        let op = match OperatorOp::try_from(req.op) {
            Ok(op) => op,
            Err(e) => {
                self.dropped(format_args!("operator request {}: {e}", req.id));
                return;
            }
        };
        if !matches!(op, OperatorOp::Start | OperatorOp::Stop) {
            return; // land, abort, hold, resume are guidance's and safety's
        }
        // aged on arrival by this process's clock: a future stamp never passes
        if let Err(e) = req.age_on_arrival(now) {
            self.dropped(format_args!("operator {op} request {} {e}", req.id));
            return;
        }
        tracing::info!("operator request {}: {op}", req.id);
        for k in 0..self.vehicles.len() {
            let hb = self.heartbeat_view(k, now);
            let t = match op {
                OperatorOp::Start => {
                    let t = self.flights[k].start();
                    if t.is_none() {
                        tracing::warn!(
                            vehicle = %self.vehicles[k].spec.config.name,
                            "operator Start ignored: the flight is {}",
                            self.flights[k].state()
                        );
                    }
                    t
                }
                _ => self.flights[k].stop(now, &hb),
            };
            let out = FlightOut {
                send: None,
                transition: t,
            };
            self.log_transition(k, &out);
        }
    }

    fn on_touchdown(&mut self, now: u64) {
        for k in 0..self.vehicles.len() {
            if self.vehicles[k].spec.index == BODY_FOLLOWER {
                let out = FlightOut {
                    send: None,
                    transition: self.flights[k].touchdown(now),
                };
                self.log_transition(k, &out);
            }
        }
    }

    fn send_request(&mut self, k: usize, request: Request, confirmation: u8) {
        let v = &self.vehicles[k];
        let msg = request.message(
            v.spec.config.system_id,
            v.spec.config.component_id,
            confirmation,
        );
        let level_retry = confirmation > 0;
        if level_retry {
            tracing::info!(
                vehicle = %v.spec.config.name,
                "{}: retry {confirmation}",
                request.name()
            );
        } else {
            tracing::info!(vehicle = %v.spec.config.name, "{}: sent", request.name());
        }
        self.commands_sent += 1;
        self.write(k, &msg);
    }

    fn protocol_tick(&mut self, now: u64) {
        let timesync_due = now >= self.next_timesync_ns;
        if timesync_due {
            self.next_timesync_ns += self.settings.config.timesync_period_ms * 1_000_000;
            if self.next_timesync_ns <= now {
                self.next_timesync_ns = now + self.settings.config.timesync_period_ms * 1_000_000;
            }
        }
        for k in 0..self.vehicles.len() {
            self.drain_events(k);
            let hb = self.heartbeat_view(k, now);
            let name = self.vehicles[k].spec.config.name.clone();
            // Heartbeat loss and recovery.
            if hb.link_ok != self.link_was_ok[k] {
                self.link_was_ok[k] = hb.link_ok;
                if hb.link_ok {
                    tracing::info!(vehicle = %name, "heartbeat seen: asking for the message rates");
                    let requests = self.message_requests();
                    self.setups[k].begin(&requests);
                } else if self.flights[k].engaged() {
                    tracing::error!(
                        vehicle = %name,
                        "vehicle LOST while {}: no heartbeat for {} ms",
                        self.flights[k].state(),
                        self.settings.config.heartbeat_timeout_ms
                    );
                } else if self.vehicles[k].telemetry().heartbeats > 0 {
                    tracing::warn!(
                        vehicle = %name,
                        "vehicle lost: no heartbeat for {} ms",
                        self.settings.config.heartbeat_timeout_ms
                    );
                }
            }
            // The offboard protocol.
            let out = self.flights[k].tick(now, &hb);
            self.log_transition(k, &out);
            if let Some((r, c)) = out.send {
                self.send_request(k, r, c);
            }
            // The message rates.
            if hb.link_ok {
                let s = self.setups[k].tick(now, &hb, self.rule);
                if let Some((r, c)) = s.send {
                    self.send_request(k, r, c);
                }
                if let Some(r) = s.accepted {
                    tracing::info!(vehicle = %name, "{r:?} accepted");
                }
                if let Some((_, why)) = s.refused {
                    tracing::warn!(vehicle = %name, "{why}: the vehicle keeps its own rate");
                }
            }
            // Our TIMESYNC request (tc1 = 0, ts1 = our time).
            if timesync_due && hb.link_ok {
                let v = &self.vehicles[k];
                let msg = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: 0,
                    ts1: now_ns() as i64,
                    target_system: v.spec.config.system_id,
                    target_component: v.spec.config.component_id,
                });
                self.write(k, &msg);
            }
        }
    }

    fn message_requests(&self) -> Vec<Request> {
        let r = self.settings.config.message_interval_hz;
        [
            (MSG_EXTENDED_SYS_STATE, r.extended_sys_state),
            (MSG_LOCAL_POSITION_NED, r.local_position_ned),
        ]
        .into_iter()
        .filter(|(_, hz)| *hz > 0.0)
        .map(|(message_id, hz)| Request::MessageInterval {
            message_id,
            interval_us: (1e6 / hz) as f32,
        })
        .collect()
    }

    fn drain_events(&mut self, k: usize) {
        while let Some(e) = self.vehicles[k].next_event() {
            match e {
                RxEvent::Ack { command, result } => {
                    self.acks += 1;
                    let name = &self.vehicles[k].spec.config.name;
                    if let Some(n) = self.ack_log.hit(now_ns()) {
                        tracing::info!(
                            vehicle = %name,
                            acks = n,
                            "COMMAND_ACK {command:?}: {result:?}"
                        );
                    }
                    let used = if command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
                        self.setups[k].on_ack(command, result)
                    } else {
                        self.flights[k].on_ack(command, result)
                    };
                    if !used {
                        tracing::debug!(vehicle = %name, "COMMAND_ACK {command:?} for nothing pending");
                    }
                }
                RxEvent::TimeSync { rtt_ns, offset_ns } => {
                    self.figures.timesync_rtt.record(rtt_ns);
                    self.round_trips[k].add(rtt_ns);
                    let (last, n) = &mut self.offsets[k];
                    *last = offset_ns;
                    *n += 1;
                    let name = &self.vehicles[k].spec.config.name;
                    if *n == 1 || *n % 30 == 0 {
                        tracing::info!(
                            vehicle = %name,
                            "TIMESYNC: vehicle clock - ours = {:.3} ms, round trip {:.3} ms",
                            offset_ns as f64 / 1e6,
                            rtt_ns as f64 / 1e6
                        );
                    } else {
                        tracing::debug!(
                            vehicle = %name,
                            "TIMESYNC: offset {:.3} ms, round trip {:.3} ms",
                            offset_ns as f64 / 1e6,
                            rtt_ns as f64 / 1e6
                        );
                    }
                }
                RxEvent::TimeSyncAnswered => self.timesync_answered += 1,
            }
        }
    }
}
