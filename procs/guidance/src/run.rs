//! The 100 Hz loop of the process: the only part of the crate that does I/O.

use crate::config::GuidanceConfig;
use crate::frame_lock::{FrameLock, LockState};
use crate::guidance::{Guidance, TakeOver};
use crate::laws::Law;
use perch_common::{
    now_ns, sleep_until_ns, spin_until, Figures, PerchNode, PeriodicTimer, PublishError, Shutdown,
    StatsOutlet,
};
use perch_ipc::{
    FeedForward, Law as WireLaw, MocapFrame, OperatorOp, OperatorRequest, RequestOutcome, Setpoint,
    Topic, VehicleStatus, Verdict,
};
use std::time::Duration;

/// The process name (node, stats topic, logs).
pub const PROCESS: &str = "guidance";

/// Starting the loop failed: its node or a service (guidance has no failure of its own).
pub type RunError = perch_common::IpcError;

/// What the loop did, returned when it stops.
#[derive(Debug)]
pub struct RunSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Setpoints published.
    pub setpoints: u64,
    /// Setpoints that could not be published (counted and logged).
    pub publish_errors: u64,
    /// Wake-up lateness against the tick deadlines (missed: a period late or more, or skipped).
    pub wake: Figures,
    /// The work of one tick (read inputs, integrate, publish).
    pub compute: Figures,
    /// The age of the frame each tick used: the tick's start minus mocap's publish of it.
    pub frame_age: Figures,
}

/// Runs the guidance loop in namespace `ns` until `shutdown` is requested (or `max_ticks` ticks
/// ran). Applies `cfg.rt` to the calling thread first. Sleeps between ticks on absolute
/// deadlines ([`PeriodicTimer`]); never spins (unless `rt.poll_lead_us` asks it to wake that early and spin to each deadline).
pub fn run(
    cfg: &GuidanceConfig,
    ns: &str,
    shutdown: &Shutdown,
    max_ticks: Option<u64>,
) -> Result<RunSummary, RunError> {
    cfg.rt.apply(PROCESS);
    let node = PerchNode::new(PROCESS, ns)?;
    // Readers, not inlets: guidance runs on its timer and never waits for these inputs, so
    // it takes no notifications from them (no event-socket reads in a tick, none sent to
    // it). The frames are the exception: a locked tick blocks on their event for its frame.
    let frames = node.inlet::<MocapFrame>(Topic::Frame)?;
    let margin_ns = cfg.frame_lock.margin_us * 1000;
    let spin_ns = cfg.frame_lock.spin_us * 1000;
    let poll_lead_ns = cfg.rt.poll_lead_us * 1000;
    let verdicts = node.reader::<Verdict>(Topic::Verdict)?;
    let vehicles = node.reader::<VehicleStatus>(Topic::Vehicles)?;
    let operator = node.reader_buffered::<OperatorRequest>(Topic::Operator, 16)?;
    let mut setpoints = node.outlet::<Setpoint>(Topic::Setpoint)?;
    let mut stats = StatsOutlet::new(&node, PROCESS)?;
    let mut facts = crate::facts::FactsOutlet::new(&node, cfg)?;

    let period = Duration::from_millis(cfg.period_ms);
    let period_ns = period.as_nanos() as u64;
    let mut wake = Figures::new("wake", period_ns);
    let mut compute = Figures::new("compute", period_ns);
    // a frame older than a period at its tick is a missed frame
    let mut frame_age = Figures::new("frame-age", period_ns);
    let mut lock = FrameLock::new(&cfg.frame_lock, period_ns);
    let mut last_frame_seq = 0u64;
    // mocap's publish time of the frame the ticks use (0: none yet)
    let mut used_frame_publish_ns = 0u64;
    let mut g = Guidance::new(cfg);
    let started_ns = now_ns();
    let mut last_request = 0u64;
    let mut aged_out = 0u64;
    let (mut ticks, mut published, mut publish_errors, mut refused) = (0u64, 0u64, 0u64, 0u64);
    tracing::info!(
        ns,
        law = %cfg.law,
        "guidance: {} Hz integration, a setpoint every {} ticks, autostart {}",
        1000 / cfg.period_ms.max(1),
        cfg.setpoint_every,
        cfg.autostart
    );

    // A guidance that starts says nothing until it knows where the landing stands (safety's
    // verdict, the vehicles, a frame; at most `take_over_wait_ms`), then takes over what its
    // predecessor was flying (Guidance::take_over). Safety holds the vehicles meanwhile.
    let mut deciding = !cfg.autostart;
    let decide_by_ns = started_ns + cfg.take_over_wait_ms * 1_000_000;
    let mut last_verdict: Option<Verdict> = None;
    let mut ack = Ack {
        id: 0,
        outcome: RequestOutcome::None,
    };
    // requests handled in one tick are acknowledged one per setpoint, in order (a setpoint
    // names one): with several operator commands at once, each sees its own
    let mut acks: std::collections::VecDeque<Ack> = std::collections::VecDeque::new();

    // with the frame lock, the spin lead covers the frame's arrival window (twice the margin):
    // once locked, a tick starts when its frame arrives, at its deadline at the latest
    let lead_us = if cfg.frame_lock.enabled {
        cfg.rt.poll_lead_us.max(2 * cfg.frame_lock.margin_us)
    } else {
        cfg.rt.poll_lead_us
    };
    let mut timer = PeriodicTimer::new(period).with_spin_lead(Duration::from_micros(lead_us));
    while !shutdown.requested() && max_ticks.is_none_or(|m| ticks < m) {
        // The slow inputs (vehicles, verdicts, operator requests) are read and the setpoint's
        // sample is loaned when the timer wakes, `poll_lead_us` before the deadline, so that
        // only the frame read, the step and the send lie between the deadline and the
        // setpoint. All from shared memory (no system call). A verdict that lands in the lead
        // is read at the next tick, as one landing just after the deadline always was.
        let mut loan = None;
        let locked = lock.state() == LockState::Locked;
        // a frame that came before the tick's window is taken at the wake, so that only a
        // fresh one starts the tick early (a stale one would start every tick before its frame)
        let mut early_frame = None;
        let tick = timer.wait_then_blocking(
            |index| {
                // the notifications of the frames taken here must not end the wait
                frames.drain_events();
                early_frame = frames.latest();
                if index.is_multiple_of(cfg.setpoint_every) {
                    // the setpoint's sample too, so the loan's cost is off the path (a failed
                    // loan is tried again at the publish, where its error is counted)
                    loan = setpoints.loan().ok();
                }
                if let Some(v) = vehicles.latest() {
                    g.on_vehicles(&v);
                }
                if let Some(v) = verdicts.latest() {
                    if deciding {
                        last_verdict = Some(v);
                    }
                    let before = g.safety();
                    match g.on_verdict(&v) {
                        Ok(s) if s != before => tracing::info!("safety: {before} -> {s}"),
                        Ok(_) => {}
                        Err(e) => tracing::warn!(seq = v.seq, "verdict rejected: {e}"),
                    }
                }
                while let Some(req) = operator.next() {
                    // a late joiner gets the last request (history 1): only requests made after start
                    if req.publish_ns < started_ns || req.id == last_request {
                        continue;
                    }
                    // aged on arrival by this process's clock: a future stamp never passes
                    if let Err(e) = req.age_on_arrival(perch_common::now_ns()) {
                        refused += 1;
                        aged_out += 1;
                        last_request = req.id;
                        // a flood of them is logged at the 1st, 2nd, 4th, ...
                        if aged_out.is_power_of_two() {
                            tracing::warn!(id = req.id, "operator request {e} ({aged_out} so far)");
                        }
                        continue;
                    }
                    last_request = req.id;
                    let outcome = match handle_request(&mut g, &req, index) {
                        Ok(()) => RequestOutcome::Accepted,
                        Err(e) => {
                            refused += 1;
                            tracing::warn!(id = req.id, "operator request refused: {e}");
                            RequestOutcome::Refused
                        }
                    };
                    if acks.len() >= ACKS_PENDING {
                        acks.pop_front();
                    }
                    acks.push_back(Ack {
                        id: perch_ipc::ack(req.id),
                        outcome,
                    });
                }
            },
            |deadline| {
                if !locked {
                    // free-running or locking: the tick starts at its deadline, woken
                    // `poll_lead_us` before it to spin to it
                    sleep_until_ns(deadline.saturating_sub(poll_lead_ns));
                    spin_until(|| None::<()>, deadline);
                    return;
                }
                // locked: the event until the frame's window, the spin through it, the event
                // again up to the deadline
                let ready = || frames.has_samples();
                let expected = deadline.saturating_sub(margin_ns);
                if frames.wait_until(expected.saturating_sub(spin_ns), ready) {
                    return;
                }
                let spin_to = (expected + spin_ns).min(deadline);
                if spin_until(|| ready().then_some(()), spin_to).is_none() {
                    frames.wait_until(deadline, ready);
                }
            },
        );
        let t0 = now_ns();
        wake.record(tick.lateness_ns);
        if tick.lateness_ns >= period_ns {
            wake.miss(1);
        }
        if tick.skipped > 0 {
            wake.miss(tick.skipped);
            tracing::warn!("stalled: {} ticks skipped", tick.skipped);
        }

        let frame = frames.latest().or(early_frame);
        let mut new_frame = false;
        if let Some(f) = &frame {
            if f.seq != last_frame_seq {
                last_frame_seq = f.seq;
                new_frame = true;
                lock.on_frame(f.publish_ns);
            }
            used_frame_publish_ns = f.publish_ns;
        }
        // the age of the frame this tick uses: the new one, or the last one when none came (a
        // tick that ran before its frame uses the frame a period older, and counts as such)
        if used_frame_publish_ns != 0 {
            let age = t0.saturating_sub(used_frame_publish_ns);
            frame_age.record(age);
            if age >= period_ns {
                frame_age.miss(1);
            }
        }
        lock.on_tick(new_frame);
        let phase = g.phase();
        let mut sp = g.tick(frame.as_ref(), &tick);
        if deciding {
            // this tick's setpoint (computed before the decision) is not published
            sp = None;
            let informed =
                last_verdict.is_some() && g.vehicles().is_some() && g.measured().is_some();
            if informed || t0 >= decide_by_ns {
                deciding = false;
                take_over(&mut g, last_verdict.as_ref(), tick.index, t0 - started_ns);
            }
        }
        if g.phase() != phase {
            tracing::info!("phase: {phase} -> {}", g.phase());
        }
        if let Some(sp) = sp {
            if let Some(next) = acks.pop_front() {
                ack = next;
            }
            match publish(&mut setpoints, loan.take(), sp, ack) {
                Ok(_) => published += 1,
                Err(e) => {
                    publish_errors += 1;
                    if publish_errors.is_power_of_two() {
                        tracing::warn!("{e} ({publish_errors} so far)");
                    }
                }
            }
        }
        ticks += 1;
        let done = now_ns();
        compute.record(done.saturating_sub(t0));
        timer.shift(lock.correction(timer.next_deadline_ns(), done));
        facts.maybe_publish(done);
        let c = g.counters();
        stats.maybe_publish(
            &mut [&mut wake, &mut compute, &mut frame_age],
            &[
                ("ticks", ticks),
                ("setpoints", published),
                ("publish-errors", publish_errors),
                ("frames", c.frames),
                ("frames-rejected", c.frames_rejected),
                ("verdicts-rejected", c.verdicts_rejected),
                ("hold-ticks", c.hold_ticks),
                ("requests-refused", refused + c.starts_refused),
                ("frame-lock", lock.state() as u64),
                ("frame-lock-error-us", lock.error_ns().unsigned_abs() / 1000),
                ("frames-late", lock.late_frames()),
            ],
        );
    }
    tracing::info!(
        "guidance stops after {ticks} ticks, {published} setpoints; wake p50 {} us p99 {} us \
         max {} us, {} missed; compute p50 {} us p99 {} us",
        wake.quantile(0.5) / 1000,
        wake.quantile(0.99) / 1000,
        wake.quantile(1.0) / 1000,
        wake.missed(),
        compute.quantile(0.5) / 1000,
        compute.quantile(0.99) / 1000,
    );
    Ok(RunSummary {
        ticks,
        setpoints: published,
        publish_errors,
        wake,
        compute,
        frame_age,
    })
}

/// The most acknowledgements waiting for a setpoint (the operator subscriber's buffer).
const ACKS_PENDING: usize = 16;

/// The operator request a setpoint acknowledges: the oldest handled one not yet acknowledged,
/// else the last one acknowledged.
#[derive(Debug, Clone, Copy)]
struct Ack {
    /// The low 32 bits of its id.
    id: u32,
    outcome: RequestOutcome,
}

fn publish(
    out: &mut perch_common::Outlet<Setpoint>,
    loan: Option<perch_common::Loan<Setpoint>>,
    sp: Setpoint,
    ack: Ack,
) -> Result<u64, PublishError> {
    out.publish_loaned(loan, move |seq, publish_ns| {
        let mut sp = sp;
        sp.seq = seq;
        sp.publish_ns = publish_ns;
        sp.operator_ack = ack.id;
        sp.operator_outcome = ack.outcome as u8;
        sp
    })
}

/// Takes over what the previous guidance was flying (logged either way).
fn take_over(g: &mut Guidance, verdict: Option<&Verdict>, tick: u64, waited_ns: u64) {
    let waited_ms = waited_ns as f64 / 1e6;
    match g.take_over(verdict, tick) {
        TakeOver::Landing { law, z_r, dz_r } => tracing::warn!(
            %law,
            "taking over the landing the previous guidance was flying (safety holding it): \
             resuming from z_r = {z_r:.3} m, dz_r = {dz_r:.3} m/s after {waited_ms:.0} ms"
        ),
        TakeOver::Positioning => tracing::warn!(
            "taking over the positioning the previous guidance was flying: positioning again \
             (after {waited_ms:.0} ms); the operator's Land is needed once ready"
        ),
        TakeOver::Idle(why) => {
            tracing::info!("starting idle, nothing taken over: {why} (after {waited_ms:.0} ms)")
        }
    }
}

/// Every operator request goes to the state machine (hold, resume and abort also reach it
/// through safety's verdict).
fn handle_request(g: &mut Guidance, req: &OperatorRequest, tick: u64) -> Result<(), String> {
    let op = OperatorOp::try_from(req.op).map_err(|e| e.to_string())?;
    let law = if op == OperatorOp::Land {
        WireLaw::try_from(req.law).map_err(|e| e.to_string())?
    } else {
        g.law().kind()
    };
    let ff = FeedForward::try_from(req.feed_forward).map_err(|e| e.to_string())?;
    let before = g.phase();
    g.request_with(op, law, ff.type_mask(), tick)
        .map_err(|e| e.to_string())?;
    tracing::info!(id = req.id, %op, %law, feed_forward = %ff, "operator request accepted in phase {before}");
    Ok(())
}
