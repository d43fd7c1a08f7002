//! The process: iceoryx2 in, MAVLink out, in one event-driven main thread.

use crate::config::{vehicle_name, LinkSettings};
use crate::conn::{OpenLinkError, RateLimit, Sent, VehicleLink};
use crate::encode::{gcs_heartbeat, setpoint_message, vision_message, Target};
use crate::stream::{CommandOutcome, SetpointStream, Slot};
use iceoryx2::prelude::*;
use mavlink::dialects::common::MavMessage;
use perch_common::{now_ns, waitset, Figures, Inlet, Outlet, PerchNode, Shutdown, StatsOutlet};
use perch_ipc::{
    Command, MocapFrame, Topic, VehicleSetpoint, VehicleState, VehicleStatus, BODY_FOLLOWER,
    VEHICLES,
};
use std::time::Duration;

/// The grid of the hold repetition, the heartbeat and the status (20 ms = the 50 Hz stream).
pub const TICK: Duration = Duration::from_millis(20);
const TICK_NS: u64 = 20_000_000;
const HEARTBEAT_NS: u64 = 1_000_000_000;
const STATUS_NS: u64 = 100_000_000;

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
    /// Datagram written minus the frame's receive time.
    pub vision_latency: Figures,
    /// Between consecutive setpoint writes to the follower (period 20 ms; an interval over 30 ms
    /// misses `round(interval / 20 ms) - 1`).
    pub setpoint_interval: Figures,
}

impl Default for LinkFigures {
    fn default() -> Self {
        Self {
            setpoint_latency: Figures::new("setpoint-latency", 0),
            vision_latency: Figures::new("vision-latency", 0),
            setpoint_interval: Figures::new("setpoint-interval", TICK_NS),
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
    drop_log: RateLimit,
    publish_log: RateLimit,
    status: Outlet<VehicleStatus>,
    stats: StatsOutlet,
    last_status: Option<[VehicleState; VEHICLES]>,
    last_status_ns: u64,
    next_heartbeat_ns: u64,
}

/// Runs the link until `shutdown` is requested.
pub fn run(settings: LinkSettings, shutdown: &Shutdown) -> Result<Counters, RunError> {
    let node = PerchNode::new("link", &settings.namespace)?;
    let commands: Inlet<Command> = node.inlet(Topic::Command)?;
    let frames: Inlet<MocapFrame> = node.inlet(Topic::Frame)?;
    let status = node.outlet::<VehicleStatus>(Topic::Vehicles)?;
    let stats = StatsOutlet::new(&node, "link")?;
    let mut vehicles = Vec::new();
    for spec in &settings.vehicles {
        let v = VehicleLink::open(
            spec,
            settings.config.gcs_system_id,
            settings.config.gcs_component_id,
        )?;
        tracing::info!(
            vehicle = %spec.config.name,
            "{} (system {}, component {})",
            spec.config.url,
            spec.config.system_id,
            spec.config.component_id
        );
        vehicles.push(v);
    }
    // After the receiver threads exist: only this (sending) thread gets the real-time settings.
    settings.config.rt.apply("link");
    let start_ns = now_ns();
    let mut link = Link {
        stream: SetpointStream::new(settings.config.command_timeout_ms * 1_000_000),
        settings,
        start_ns,
        vehicles,
        counters: Counters::default(),
        figures: LinkFigures::default(),
        setpoints_sent: [0; VEHICLES],
        vision_sent: [0; VEHICLES],
        last_follower_write_ns: None,
        drop_log: RateLimit::new(Duration::from_secs(1)),
        publish_log: RateLimit::new(Duration::from_secs(5)),
        status,
        stats,
        last_status: None,
        last_status_ns: 0,
        next_heartbeat_ns: start_ns,
    };

    let ws = waitset().map_err(RunError::WaitSet)?;
    let tick = ws
        .attach_interval(TICK)
        .map_err(|e| RunError::WaitSet(format!("cannot attach the 20 ms interval: {e:?}")))?;
    link.on_tick(now_ns());
    while !shutdown.requested() {
        let (mut got_tick, mut got_command, mut got_frame) = (false, false, false);
        {
            // The notification guards borrow the inlets' listeners, and reading an inlet needs it
            // mutably: they are attached for one wait at a time (the interval stays attached, so
            // its grid never shifts).
            let gc = ws.attach_notification(&commands.listener).map_err(|e| {
                RunError::WaitSet(format!("cannot attach the command listener: {e:?}"))
            })?;
            let gf = ws.attach_notification(&frames.listener).map_err(|e| {
                RunError::WaitSet(format!("cannot attach the frame listener: {e:?}"))
            })?;
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&tick) {
                        got_tick = true;
                    } else if id.has_event_from(&gc) {
                        got_command = true;
                    } else if id.has_event_from(&gf) {
                        got_frame = true;
                    }
                    CallbackProgression::Continue
                },
                Duration::from_millis(100),
            )
            .map_err(|e| RunError::WaitSet(format!("wait failed: {e:?}")))?;
        }
        if got_command {
            commands.drain_events();
        }
        if got_frame {
            frames.drain_events();
        }
        while let Some(cmd) = commands.next() {
            link.on_command(&cmd);
        }
        while let Some(frame) = frames.next() {
            link.on_frame(&frame);
        }
        if got_tick {
            link.on_tick(now_ns());
        }
    }
    tracing::info!("stopping: {:?}", link.counters);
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
        for k in 0..self.vehicles.len() {
            let index = self.vehicles[k].spec.index;
            let body = &frame.bodies[index];
            if !body.is_valid() {
                // Not tracked in this frame: nothing to forward (PX4 sees the gap as no vision).
                continue;
            }
            let msg = match vision_message(body, frame.capture_ns) {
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
        // Status at 10 Hz and on every change.
        let states = self.states(now);
        let changed = self.last_status.is_some_and(|last| {
            last.iter().zip(&states).any(|(a, b)| {
                (a.armed, a.custom_mode, a.base_mode, a.system_status)
                    != (b.armed, b.custom_mode, b.base_mode, b.system_status)
                    || (a.landed_state, a.link_ok, a.link_hold)
                        != (b.landed_state, b.link_ok, b.link_hold)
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
        for v in &self.vehicles {
            let t = v.telemetry();
            let i = v.spec.index;
            hb += t.heartbeats;
            rej += t.rejected;
            undec += t.undecodable;
            send_err += v.send_errors();
            out[i] = VehicleState {
                last_heartbeat_ns: t.last_heartbeat_ns,
                heartbeats: t.heartbeats,
                setpoints_sent: self.setpoints_sent[i],
                vision_sent: self.vision_sent[i],
                rejected: t.rejected + t.undecodable,
                custom_mode: t.custom_mode,
                system_id: t.system_id,
                base_mode: t.base_mode,
                system_status: t.system_status,
                armed: u8::from(t.armed),
                landed_state: t.landed_state,
                link_ok: u8::from(t.link_ok(now, timeout_ns)),
                link_hold: u8::from(self.stream.holding_vehicle(i)),
                flight: perch_ipc::FlightState::Idle as u8,
            };
        }
        self.counters.heartbeats_in = hb;
        self.counters.rejected = rej;
        self.counters.undecodable = undec;
        self.counters.send_errors = send_err;
        out
    }

    fn publish_status(&mut self, states: [VehicleState; VEHICLES], now: u64) {
        if let Err(e) = self.status.publish(|seq, publish_ns| VehicleStatus {
            seq,
            publish_ns,
            vehicles: states,
        }) {
            if let Some(n) = self.publish_log.hit(now) {
                tracing::warn!("{e} ({n} times since the last report)");
            }
        }
        self.last_status = Some(states);
        self.last_status_ns = now;
    }

    fn counter_list(&self) -> [(&'static str, u64); 8] {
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
        ]
    }

    fn publish_stats_maybe(&mut self) {
        let counters = self.counter_list();
        let f = &self.figures;
        self.stats.maybe_publish(
            &[&f.setpoint_latency, &f.vision_latency, &f.setpoint_interval],
            &counters,
        );
    }

    fn publish_stats(&mut self) {
        let counters = self.counter_list();
        let f = &self.figures;
        self.stats.publish(
            &[&f.setpoint_latency, &f.vision_latency, &f.setpoint_interval],
            &counters,
        );
    }
}
