//! The process: iceoryx2 in, MAVLink out, in one event-driven main thread. This file holds the
//! loop and what it forwards (commands, vision); `counters` the figures and stats, `status`
//! what it publishes of the vehicles, `requests` the offboard protocol's commands.

use crate::config::{vehicle_name, LinkSettings, OdometryVelocity, VisionMessage};
use crate::conn::{OpenLinkError, RateLimit, RxEvent, Sent, VehicleLink};
use crate::encode::{
    gcs_heartbeat, odometry_message, setpoint_message, vision_message, EncodeError, Target,
    VisionNoise,
};
use crate::offboard::{Flight, FlightConfig, RetryRule, Setup};
use crate::stream::{CommandOutcome, SetpointStream, Slot};
use iceoryx2::prelude::*;
use mavlink::dialects::common::{MavCmd, MavMessage};
use perch_common::{
    now_ns, waitset, Inlet, Outlet, PerchNode, Shutdown, StatsOutlet, WaitSetError,
};
use perch_ipc::{
    BodyPose, Command, MocapFrame, OperatorRequest, Phase, Topic, VehicleSetpoint, VehicleState,
    VehicleStatus, BODY_FOLLOWER, VEHICLES,
};
use std::time::Duration;

mod counters;
mod requests;
mod status;

pub use counters::{missed_periods, Counters, LinkFigures};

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
    /// Its node, a topic's service or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] perch_common::IpcError),
    /// A vehicle's connection.
    #[error(transparent)]
    Link(#[from] OpenLinkError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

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

    let ws = waitset()?;
    let tick = ws
        .attach_interval(TICK)
        .map_err(|e| WaitSetError::new("cannot attach the 20 ms interval", e))?;
    // attached once: reading an inlet takes `&self`, so the guards stay for the whole run
    // (no epoll_ctl on the way of a command)
    let gc = ws
        .attach_notification(&commands.listener)
        .map_err(|e| WaitSetError::new("cannot attach the command listener", e))?;
    let gf = ws
        .attach_notification(&frames.listener)
        .map_err(|e| WaitSetError::new("cannot attach the frame listener", e))?;
    let go = ws
        .attach_notification(&operator.listener)
        .map_err(|e| WaitSetError::new("cannot attach the operator listener", e))?;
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
        .map_err(|e| WaitSetError::new("waiting", e))?;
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
    pub(super) fn time_boot_ms(&self, now: u64) -> u32 {
        (now.saturating_sub(self.start_ns) / 1_000_000) as u32
    }

    pub(super) fn target(v: &VehicleLink) -> Target {
        Target {
            system: v.spec.config.system_id,
            component: v.spec.config.component_id,
        }
    }

    pub(super) fn dropped(&mut self, what: std::fmt::Arguments<'_>) {
        self.counters.dropped_inputs += 1;
        if let Some(n) = self.drop_log.hit(now_ns()) {
            tracing::warn!(
                "not forwarded: {what} ({n} since the last report, {} in all)",
                self.counters.dropped_inputs
            );
        }
    }

    /// Writes a setpoint to vehicle `k` (position in `self.vehicles`); returns the write time.
    pub(super) fn write_setpoint(&mut self, k: usize, sp: &VehicleSetpoint) -> Option<u64> {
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

    pub(super) fn write(&mut self, k: usize, msg: &MavMessage) -> bool {
        match self.vehicles[k].send(msg) {
            Sent::Written(_) => true,
            Sent::NoPeer => false,
            Sent::Failed => false,
        }
    }

    pub(super) fn on_command(&mut self, cmd: &Command) {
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

    pub(super) fn vision_of(
        &self,
        body: &BodyPose,
        capture_ns: u64,
    ) -> Result<MavMessage, EncodeError> {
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

    pub(super) fn on_frame(&mut self, frame: &MocapFrame) {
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

    pub(super) fn on_tick(&mut self, now: u64) {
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

    pub(super) fn drain_events(&mut self, k: usize) {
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
