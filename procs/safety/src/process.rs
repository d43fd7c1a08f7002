//! The process: the supervisor between guidance and the link, on iceoryx2.

use crate::checks::detail;
use crate::config::{InvalidValue, SafetyConfig};
use crate::supervisor::{Change, Decision, Measures, Supervisor};
use iceoryx2::prelude::CallbackProgression;
use perch_common::Inlet as Input;
use perch_common::{
    now_ns, sleep_until_ns, waitset, Figures, IpcError, Outlet, PerchNode, Shutdown, StatsOutlet,
    WaitSetError,
};
use perch_ipc::{
    reason, Command, CommandSource, FlightState, MocapFrame, OperatorRequest, SafetyState,
    Setpoint, Topic, VehicleStatus, Verdict, BODY_FOLLOWER, BODY_TARGET,
};
use std::time::Duration;

/// The longest the loop blocks, so a shutdown request and the 1 Hz stats are seen in time.
const POLL_NS: u64 = 100_000_000;

const MS: u64 = 1_000_000;

/// Operator requests buffered between two wake-ups (all of them are applied, in order).
const OPERATOR_BUFFER: usize = 16;

/// Running the process failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is out of range.
    #[error("invalid [safety] configuration: {0}")]
    Config(#[from] InvalidValue),
    /// Its node, a service or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

/// What the process did, returned when it stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Commands published (any source).
    pub commands: u64,
    /// Of which holds made by safety.
    pub holds: u64,
    /// Of which aborts made by safety.
    pub aborts: u64,
    /// Changes of the safety state.
    pub state_changes: u64,
    /// Evaluations that had no finite command to give (nothing published on the command topic).
    pub no_command: u64,
    /// Operator requests rejected (bad operation byte).
    pub operator_rejected: u64,
    /// Verdicts or commands that could not be published.
    pub publish_errors: u64,
}

struct Outputs {
    verdicts: Outlet<Verdict>,
    commands: Outlet<Command>,
    counters: Counters,
    last_had_command: bool,
    /// A command sample loaned before the poll window's spin, so the loan is off the
    /// setpoint -> command path; the next command is published into it.
    loan: Option<perch_common::Loan<Command>>,
}

impl Outputs {
    /// Logs a change, publishes the command (first, it is the latency path) and the verdict.
    /// Returns the command's publish time.
    fn emit(&mut self, d: &Decision) -> Option<u64> {
        if let Some(ch) = d.change {
            log_change(&ch, &d.verdict, &d.measures);
            if ch.state_changed() {
                self.counters.state_changes += 1;
            }
        }
        // Outlet::publish numbers every attempt, so this is the seq the verdict will carry.
        let verdict_seq = self.verdicts.seq() + 1;
        let mut published_ns = None;
        match d.command {
            Some(mut c) => {
                let mut at = 0;
                match self.commands.publish_loaned(self.loan.take(), |seq, now| {
                    at = now;
                    c.seq = seq;
                    c.publish_ns = now;
                    c.verdict_seq = verdict_seq;
                    c
                }) {
                    Ok(_) => {
                        published_ns = Some(at);
                        self.counters.commands += 1;
                        match CommandSource::try_from(c.source) {
                            Ok(CommandSource::SafetyHold) => self.counters.holds += 1,
                            Ok(CommandSource::SafetyAbort) => self.counters.aborts += 1,
                            _ => {}
                        }
                    }
                    Err(e) => self.publish_failed(&e),
                }
                self.last_had_command = true;
            }
            None => {
                self.counters.no_command += 1;
                if self.last_had_command || self.counters.no_command == 1 {
                    tracing::warn!(
                        state = state_name(d.verdict.state),
                        reasons = %reason::names(d.verdict.reasons).join(","),
                        "no command: nothing finite is known to hold the vehicles at \
                         (no approved setpoint and no tracked pose yet); the link gets nothing"
                    );
                }
                self.last_had_command = false;
            }
        }
        let v = d.verdict;
        if let Err(e) = self.verdicts.publish(|seq, now| Verdict {
            seq,
            publish_ns: now,
            ..v
        }) {
            self.publish_failed(&e);
        }
        published_ns
    }

    fn publish_failed(&mut self, e: &perch_common::PublishError) {
        self.counters.publish_errors += 1;
        if self.counters.publish_errors.is_power_of_two() {
            tracing::warn!(
                "{e} ({} publish errors so far)",
                self.counters.publish_errors
            );
        }
    }
}

fn state_name(s: u8) -> &'static str {
    SafetyState::try_from(s).map_or("?", |s| s.as_str())
}

fn ms(ns: u64) -> String {
    if ns == u64::MAX {
        "none".into()
    } else {
        format!("{:.1}", ns as f64 / 1e6)
    }
}

/// One vehicle as `link_ok/armed/custom_mode/flight`, for the log.
fn vehicle_line(m: &Measures, i: usize) -> String {
    m.vehicles.map_or_else(
        || "none".into(),
        |s| {
            let v = &s.vehicles[i];
            let flight = FlightState::try_from(v.flight).map_or("?", |f| f.as_str());
            format!(
                "link_ok={} armed={} mode={:#x} flight={} heartbeats={}",
                v.link_ok, v.armed, v.custom_mode, flight, v.heartbeats
            )
        },
    )
}

fn log_change(ch: &Change, v: &Verdict, m: &Measures) {
    let reasons = reason::names(ch.reasons).join(",");
    let before = reason::names(ch.from_reasons).join(",");
    let details = detail::names(ch.details).join(",");
    let (frame_age_ms, setpoint_age_ms) = (ms(v.frame_age_ns), ms(v.setpoint_age_ns));
    let (frozen_ms, held_ms) = (ms(m.frozen_ns), ms(m.held_ns));
    let (target, follower) = (vehicle_line(m, BODY_TARGET), vehicle_line(m, BODY_FOLLOWER));
    if ch.state_changed() {
        if ch.to == SafetyState::Safe {
            tracing::info!(
                from = ch.from.as_str(), to = ch.to.as_str(), was = %before,
                h_tf = v.h_tf, h_b = v.h_b, z_r = v.z_r, dz_r = m.dz_r, %frame_age_ms,
                %setpoint_age_ms, "safety state change"
            );
        } else {
            let escalated = ch.details & detail::ESCALATED != 0 && ch.to == SafetyState::Abort;
            tracing::warn!(
                from = ch.from.as_str(), to = ch.to.as_str(), %reasons, %details, was = %before,
                h_tf = v.h_tf, h_b = v.h_b, z_r = v.z_r, dz_r = m.dz_r, %frame_age_ms,
                %setpoint_age_ms, %frozen_ms, jump_m = m.jump_m, %held_ms, %target, %follower,
                "{}",
                if escalated {
                    "safety state change: the hold lasted past hold_escalation_ms, escalated to abort"
                } else {
                    "safety state change"
                }
            );
        }
    } else {
        tracing::info!(
            state = ch.to.as_str(), %reasons, %details, was = %before,
            h_tf = v.h_tf, h_b = v.h_b, z_r = v.z_r, dz_r = m.dz_r, %frame_age_ms,
            %setpoint_age_ms, %frozen_ms, jump_m = m.jump_m, %held_ms, %target, %follower,
            "safety reasons changed"
        );
    }
}

#[derive(Debug, Default)]
struct Events {
    setpoint: bool,
    deadline: bool,
    frame: bool,
    operator: bool,
    vehicles: bool,
}

/// Runs the safety process in namespace `ns` until `shutdown` is requested.
///
/// Event-driven: a WaitSet with the setpoint listener attached with a deadline of
/// `setpoint_deadline_ms` and the frame and operator listeners as notifications. Every setpoint
/// is evaluated and answered at once (command, then verdict). A missed deadline (guidance
/// silent) is answered by a hold at once, then by one hold every `setpoint_period_ms` on an
/// absolute grid for as long as guidance stays silent. Frames only update the supervisor.
/// Operator requests are applied and answered at once.
pub fn run(cfg: &SafetyConfig, ns: &str, shutdown: &Shutdown) -> Result<Counters, RunError> {
    let mut sup = Supervisor::new(cfg)?;
    let period_ns = sup.limits().setpoint_period_ns;
    let deadline = Duration::from_nanos(sup.limits().setpoint_deadline_ns);

    let node = PerchNode::new("safety", ns)?;
    let setpoints = Input::<Setpoint>::open(&node, Topic::Setpoint, 1)?;
    let frames = Input::<MocapFrame>::open(&node, Topic::Frame, 1)?;
    let operator = Input::<OperatorRequest>::open(&node, Topic::Operator, OPERATOR_BUFFER)?;
    let vehicles = Input::<VehicleStatus>::open(&node, Topic::Vehicles, 1)?;
    let mut out = Outputs {
        verdicts: node.outlet(Topic::Verdict)?,
        commands: node.outlet(Topic::Command)?,
        counters: Counters::default(),
        last_had_command: true,
        loan: None,
    };
    let mut stats = StatsOutlet::new(&node, "safety")?;
    let mut gate = Figures::new("gate", 0);
    let mut hold_reaction = Figures::new("hold-reaction", 0);
    let mut hold_wake = Figures::new("hold-wake", period_ns);

    let ws = waitset()?;
    let attach_err = |what: &str, e: &dyn std::fmt::Debug| WaitSetError::new(what, e);
    let sp_guard = ws
        .attach_deadline(&setpoints.listener, deadline)
        .map_err(|e| attach_err("cannot attach the setpoint listener", &e))?;
    let frame_guard = ws
        .attach_notification(&frames.listener)
        .map_err(|e| attach_err("cannot attach the frame listener", &e))?;
    let op_guard = ws
        .attach_notification(&operator.listener)
        .map_err(|e| attach_err("cannot attach the operator listener", &e))?;
    let vehicles_guard = ws
        .attach_notification(&vehicles.listener)
        .map_err(|e| attach_err("cannot attach the vehicles listener", &e))?;

    cfg.rt.apply("safety");
    tracing::info!(
        ns,
        cone_m = cfg.cone_m,
        cone_q = cfg.cone_q,
        cone_margin_m = cfg.cone_margin_m,
        cone_phases = %cfg.cone_phases.join(","),
        frame_stale_ms = cfg.frame_stale_ms,
        setpoint_deadline_ms = cfg.setpoint_deadline_ms,
        setpoint_period_ms = cfg.setpoint_period_ms,
        "safety running"
    );

    // The next hold due while guidance is silent (an absolute grid, one setpoint period apart).
    let mut next_hold: Option<u64> = None;
    // Whether the last evaluation found guidance silent, and whether the first hold command of
    // the current silence is still to go out (its reaction time is then recorded).
    let mut was_silent = false;
    let mut reaction_pending = false;
    // phase-locked polling (rt.poll_lead_us): the next setpoint is due one period after the
    // last; from `lead` before that, spin-poll for it instead of waiting for the event
    let lead_ns = cfg.rt.poll_lead_us * 1000;
    let mut poll_at: Option<u64> = None;
    // A sample arrived after its notification was consumed: serve it without waiting.
    let mut pending = false;
    while !shutdown.requested() {
        let now = now_ns();
        let wait_ns = match next_hold {
            _ if pending => 0,
            None => POLL_NS,
            Some(t) if t <= now => 0,
            // epoll (behind the WaitSet) rounds timeouts up to whole milliseconds, which would
            // serve every slot up to 1 ms late: sleep the sub-millisecond rest on the absolute
            // clock instead, then only poll the inputs
            Some(t) if t - now < MS => {
                sleep_until_ns(t);
                0
            }
            // whole milliseconds, so epoll wakes at the slot or just before it, never after
            Some(t) => ((t - now) / MS * MS).min(POLL_NS),
        };
        // wake in time for the poll window (whole ms before it, see above)
        let wait_ns = match poll_at {
            Some(p) if p > now => wait_ns.min((p - now) / MS * MS),
            Some(_) => 0,
            None => wait_ns,
        };
        let mut ev = Events::default();
        ws.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&sp_guard) {
                    ev.setpoint = true;
                } else if id.has_missed_deadline(&sp_guard) {
                    ev.deadline = true;
                } else if id.has_event_from(&frame_guard) {
                    ev.frame = true;
                } else if id.has_event_from(&op_guard) {
                    ev.operator = true;
                } else if id.has_event_from(&vehicles_guard) {
                    ev.vehicles = true;
                }
                CallbackProgression::Continue
            },
            Duration::from_nanos(wait_ns),
        )
        .map_err(|e| WaitSetError::new("waiting", e))?;
        let mut now = now_ns();

        // Inputs are read from shared memory first (no system call) and their notifications
        // consumed only after the command is out (see the end of the loop), so a setpoint's
        // way through safety carries no event-socket reads.
        let mut applied = false;
        while let Some(req) = operator.next() {
            // aged on arrival by this process's clock: a future stamp or a stale request (the
            // history sample of a restart) is refused
            if let Err(e) = req.age_on_arrival(now_ns()) {
                out.counters.operator_rejected += 1;
                if out.counters.operator_rejected.is_power_of_two() {
                    tracing::warn!(
                        id = req.id,
                        "operator request {e} ({} refused so far)",
                        out.counters.operator_rejected
                    );
                }
                continue;
            }
            match sup.on_operator(&req) {
                Ok(op) => {
                    applied = true;
                    tracing::info!(id = req.id, op = op.as_str(), "operator request");
                }
                Err(e) => {
                    out.counters.operator_rejected += 1;
                    tracing::warn!("{e}");
                }
            }
        }
        // vehicles and frames only update the supervisor: the next setpoint (or hold slot) is
        // judged with them
        if let Some(v) = vehicles.latest() {
            sup.on_vehicles(v);
        }
        if let Some(f) = frames.latest() {
            sup.on_frame(f, now);
        }
        let mut fresh = None;
        if let Some(s) = setpoints.latest() {
            sup.on_setpoint(s, now);
            fresh = Some(s);
        }
        if let Some(p) = poll_at.filter(|p| fresh.is_none() && now + MS >= *p) {
            // the window opens within the millisecond: sleep to it, loan the command's sample,
            // then spin for the setpoint
            sleep_until_ns(p);
            if out.loan.is_none() {
                out.loan = out.commands.loan().ok(); // a failed loan is retried at the publish
            }
            if let Some(s) =
                perch_common::spin_until(|| setpoints.latest(), p + 2 * lead_ns + 200_000)
            {
                now = now_ns();
                sup.on_setpoint(s, now);
                fresh = Some(s);
            }
            poll_at = None;
        }
        if let (Some(s), true) = (fresh, lead_ns > 0) {
            poll_at = Some(s.publish_ns + period_ns - lead_ns);
        }

        let hold_due = next_hold.is_some_and(|t| now >= t);
        let mut first_silent = false;
        if ev.deadline && next_hold.is_none() {
            if sup.guidance_silent(now) {
                first_silent = true;
            } else {
                // the WaitSet's clock ran a hair ahead of the setpoint's stamp: come back then
                next_hold = sup.silent_at_ns();
            }
        }
        if fresh.is_some() || applied || hold_due || first_silent {
            let d = sup.evaluate(now);
            let cmd_ns = out.emit(&d);
            if let (Some(sp), Some(t)) = (fresh, cmd_ns) {
                gate.record(t.saturating_sub(sp.publish_ns));
            }
            let silent = d.verdict.reasons & reason::GUIDANCE_SILENT != 0;
            if silent && !was_silent {
                reaction_pending = true;
            }
            was_silent = silent;
            if silent {
                if reaction_pending {
                    if let (Some(t), Some(due)) = (cmd_ns, sup.next_setpoint_due_ns()) {
                        hold_reaction.record(t.saturating_sub(due));
                        reaction_pending = false;
                    }
                }
                next_hold = Some(match next_hold {
                    Some(t) if hold_due => {
                        hold_wake.record(now - t);
                        let behind = (now - t) / period_ns;
                        hold_wake.miss(behind);
                        t + (behind + 1) * period_ns
                    }
                    // an extra output between two slots (operator, stale setpoint): grid stands
                    Some(t) => t,
                    // the first hold of a silence: the grid starts here
                    None => now + period_ns,
                });
            } else {
                next_hold = None;
                reaction_pending = false;
            }
        }

        // now the notifications (after the command, off the latency path); a sample that
        // came in meanwhile is served at once by the next turn instead of waiting
        // (only the listeners that fired: an empty drain is a system call)
        if ev.setpoint {
            setpoints.drain_events();
        }
        if ev.frame {
            frames.drain_events();
        }
        if ev.operator {
            operator.drain_events();
        }
        if ev.vehicles {
            vehicles.drain_events();
        }
        pending = setpoints.has_samples()
            || operator.has_samples()
            || frames.has_samples()
            || vehicles.has_samples();

        let c = out.counters;
        stats.maybe_publish(
            &mut [&mut gate, &mut hold_reaction, &mut hold_wake],
            &[
                ("commands", c.commands),
                ("holds", c.holds),
                ("aborts", c.aborts),
                ("state-changes", c.state_changes),
                ("no-command", c.no_command),
                ("operator-rejected", c.operator_rejected),
                ("publish-errors", c.publish_errors),
                (
                    "receive-errors",
                    setpoints.errors() + frames.errors() + operator.errors() + vehicles.errors(),
                ),
            ],
        );
    }
    tracing::info!(
        commands = out.counters.commands,
        holds = out.counters.holds,
        aborts = out.counters.aborts,
        state_changes = out.counters.state_changes,
        no_command = out.counters.no_command,
        gate_p50_us = gate.quantile(0.5) / 1000,
        gate_p99_us = gate.quantile(0.99) / 1000,
        "safety stopped"
    );
    Ok(out.counters)
}
