//! The supervisor: latest inputs in, a verdict and the command the link may send out.

use crate::checks::{
    age_ns, cone_figures, cone_outside, detail, frame_time_ns, geofence_details, geometry_details,
    measured_dz_r, mocap_reasons, setpoint_reasons, setpoint_time_ns, vehicle_details, yaw_of,
    Limits,
};
use crate::config::{InvalidValue, SafetyConfig};
use crate::track::MocapTrack;
use perch_ipc::{
    reason, BadWireValue, Command, CommandSource, MocapFrame, OperatorOp, OperatorRequest, Phase,
    Reference, SafetyState, Setpoint, VehicleSetpoint, VehicleStatus, Verdict, BODY_FOLLOWER,
    BODY_TARGET,
};

/// The most applied operator requests waiting for a verdict to acknowledge them (safety's
/// operator subscriber buffers as many).
const PENDING_ACKS: usize = 16;

/// MAVLink POSITION_TARGET_TYPEMASK of every command safety makes itself: position and yaw only.
pub const TYPE_MASK_POSITION: u16 = 2552;
/// POSITION_TARGET_TYPEMASK with position, velocity and acceleration.
const TYPE_MASK_FEED_FORWARD: u16 = 2048;

/// A change of state or of reasons, for the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Change {
    /// The state before.
    pub from: SafetyState,
    /// The reasons before.
    pub from_reasons: u32,
    /// The state now.
    pub to: SafetyState,
    /// The reasons now.
    pub reasons: u32,
    /// The finer reasons before (see [`crate::detail`]).
    pub from_details: u32,
    /// The finer reasons now.
    pub details: u32,
}

impl Change {
    /// True when the state itself changed (not only the reasons).
    pub fn state_changed(&self) -> bool {
        self.from != self.to
    }
}

/// What one evaluation concluded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The verdict (`seq` and `publish_ns` are the publisher's to fill).
    pub verdict: Verdict,
    /// The command the link may send (`seq`, `publish_ns` and `verdict_seq` are the publisher's
    /// to fill); `None` when nothing finite is known to command.
    pub command: Option<Command>,
    /// Set when the state, the reasons or the finer reasons changed in this evaluation.
    pub change: Option<Change>,
    /// The finer reasons behind `verdict.reasons` (see [`crate::detail`]).
    pub details: u32,
    /// The figures behind the new checks, for the log.
    pub measures: Measures,
}

/// The figures behind the checks beyond the verdict's own (for the log).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measures {
    /// dz_r measured (dD_t - dD_f from mocap's velocities, low-pass filtered with
    /// `closing_filter_s`), m/s (NaN when unknown).
    pub dz_r: f64,
    /// The longest time a tracked body's pose has been bit-identical, ns.
    pub frozen_ns: u64,
    /// The step of a body that jumped in the latest frame, metres (0 when none).
    pub jump_m: f64,
    /// How long the current Hold has counted towards escalation, ns (0 when not).
    pub held_ns: u64,
    /// The vehicles as the link last reported them (None before the first status).
    pub vehicles: Option<VehicleStatus>,
}

/// An operator request safety cannot apply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("operator request {id} rejected: {cause}")]
pub struct OperatorError {
    /// The request's id.
    pub id: u64,
    /// Why.
    pub cause: BadWireValue,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct GoodPose {
    position: [f64; 3],
    yaw: f64,
}

/// What a hold (and an abort) is anchored to, captured once per hold episode as soon as it is
/// known and kept until the state is Safe again.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Anchor {
    /// The target's held position and yaw.
    target: Option<([f64; 3], f64)>,
    /// z_r held by the follower above the measured target.
    z_r: Option<f64>,
    /// The follower's held yaw.
    follower_yaw: Option<f64>,
    /// The follower's held position when the target is not tracked.
    follower_fallback: Option<[f64; 3]>,
    /// The target's last approved acceleration feed-forward (type_mask 2048), kept by the hold
    /// and the abort: guidance feeds the carrier forward against the follower's wake
    /// (`[guidance.wake]`, up to a quarter of g near contact), and the push does not stop
    /// when the landing does; dropped, the carrier sank at 2.4 m/s² under a follower held over
    /// it. Bounded by `setpoint_accel_max` as every approved set-point. Vertical only: the
    /// horizontal part of a moving carrier's (its path's acceleration and drag) is replaced by
    /// the braking of `target_velocity`.
    target_accel: Option<[f64; 3]>,
    /// The target's last approved horizontal velocity feed-forward, when it was moving (over
    /// 5 cm/s, type_mask 2048), and when the hold began (ns): the hold brakes it to rest along
    /// it at `target_brake_mps2`.
    target_velocity: Option<([f64; 3], u64)>,
}

/// A carrier slower than this (m/s) is held where it was approved, not braked.
const MOVING_MPS: f64 = 0.05;

/// Where a carrier moving at `v0` from `p0` is `t` s into a brake to rest at `b` m/s² along
/// its velocity: position, velocity and acceleration.
fn braked(p0: [f64; 3], v0: [f64; 3], b: f64, t: f64) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let speed = v0[0].hypot(v0[1]);
    if speed <= 0.0 || b <= 0.0 {
        return (p0, [0.0; 3], [0.0; 3]);
    }
    let u = [v0[0] / speed, v0[1] / speed];
    let stop = speed / b;
    let t = t.clamp(0.0, stop);
    let s = speed * t - 0.5 * b * t * t;
    let v = speed - b * t;
    let a = if t < stop { -b } else { 0.0 };
    (
        [p0[0] + u[0] * s, p0[1] + u[1] * s, p0[2]],
        [u[0] * v, u[1] * v, 0.0],
        [u[0] * a, u[1] * a, 0.0],
    )
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct AbortLatch {
    /// The follower's D when the abort began (the abort never descends below it).
    follower_d: Option<f64>,
    /// The reasons the abort carries: `operator-abort`, or those of the hold that escalated.
    reasons: u32,
    /// Its finer reasons (`escalated` and those of the hold).
    details: u32,
}

/// The safety supervisor: feed it the latest frame, setpoint and operator requests, then ask
/// for a [`Decision`] with [`evaluate`](Self::evaluate). Pure: no I/O, no clock (every call takes
/// `now_ns`), so every check is testable with exact times.
#[derive(Debug, Clone)]
pub struct Supervisor {
    limits: Limits,
    frame: Option<(MocapFrame, u64)>,
    setpoint: Option<(Setpoint, u64)>,
    approved: Option<Setpoint>,
    good: [Option<GoodPose>; 2],
    cone_out: bool,
    operator_hold: bool,
    /// The low 32 bits of the id of the last operator request a verdict acknowledged.
    operator_ack: u32,
    /// Applied requests not yet acknowledged, oldest first: a verdict names one, so requests
    /// applied between two verdicts are acknowledged one per verdict, in order.
    pending_acks: std::collections::VecDeque<u32>,
    abort: Option<AbortLatch>,
    state: SafetyState,
    reasons: u32,
    anchor: Anchor,
    evaluated: bool,
    track: MocapTrack,
    vehicles: Option<VehicleStatus>,
    details: u32,
    /// Since when the current Hold counts towards escalation.
    hold_since: Option<u64>,
    /// The closing speed near contact: mocap's dz_r low-pass filtered, with its frame time
    /// (`closing_filter_s`; reset by a frame without it or after a gap in the stream).
    closing: Option<(f64, u64)>,
}

impl Supervisor {
    /// A supervisor with the limits of `cfg`. It starts in Hold (nothing is known yet).
    pub fn new(cfg: &SafetyConfig) -> Result<Self, InvalidValue> {
        Ok(Self::with_limits(Limits::from_config(cfg)?))
    }

    /// A supervisor with explicit limits.
    pub fn with_limits(limits: Limits) -> Self {
        Self {
            limits,
            frame: None,
            setpoint: None,
            approved: None,
            good: [None, None],
            cone_out: false,
            operator_hold: false,
            operator_ack: 0,
            pending_acks: std::collections::VecDeque::new(),
            abort: None,
            state: SafetyState::Hold,
            reasons: reason::MOCAP_STALE | reason::GUIDANCE_SILENT,
            anchor: Anchor::default(),
            evaluated: false,
            track: MocapTrack::new(),
            vehicles: None,
            details: 0,
            hold_since: None,
            closing: None,
        }
    }

    /// The limits in use.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The newest mocap frame, received at `now_ns`.
    pub fn on_frame(&mut self, frame: MocapFrame, now_ns: u64) {
        let t = frame_time_ns(&frame, now_ns);
        self.track.on_frame(&frame, t, &self.limits);
        for (i, b) in frame.bodies.iter().enumerate() {
            // a frozen or jumping pose is not "good": holds are not anchored to it
            if b.is_valid() && b.is_finite() && self.track.plausible(i) {
                self.good[i] = Some(GoodPose {
                    position: b.position,
                    yaw: yaw_of(&b.quat_wxyz),
                });
            }
        }
        self.closing = self.filtered_dz_r(&frame, t);
        self.frame = Some((frame, t));
    }

    /// The new filtered closing speed with `frame` at time `t`: the first frame's own dz_r
    /// after a frame without one, or after more than `mocap_stale_ns` without a frame.
    fn filtered_dz_r(&self, frame: &MocapFrame, t: u64) -> Option<(f64, u64)> {
        let raw = measured_dz_r(frame)?;
        let tau = self.limits.closing_filter_s;
        Some(match self.closing {
            Some((f, at)) if t > at && t - at <= self.limits.frame_stale_ns && tau > 0.0 => {
                let dt = (t - at) as f64 * 1e-9;
                (f + dt / (tau + dt) * (raw - f), t)
            }
            Some((f, at)) if t <= at => (f, at),
            _ => (raw, t),
        })
    }

    /// The newest status of the vehicles from the link.
    pub fn on_vehicles(&mut self, status: VehicleStatus) {
        self.vehicles = Some(status);
    }

    /// The newest guidance setpoint, received at `now_ns`.
    pub fn on_setpoint(&mut self, sp: Setpoint, now_ns: u64) {
        self.setpoint = Some((sp, setpoint_time_ns(&sp, now_ns)));
    }

    /// An operator request. Hold holds until Resume; Resume clears the operator hold only; Abort
    /// latches (as does an escalated hold) until a Start or a Land, the commands of a new
    /// landing (or a restart of the process); Stop changes nothing here.
    pub fn on_operator(&mut self, req: &OperatorRequest) -> Result<OperatorOp, OperatorError> {
        let op =
            OperatorOp::try_from(req.op).map_err(|cause| OperatorError { id: req.id, cause })?;
        if self.pending_acks.len() >= PENDING_ACKS {
            self.pending_acks.pop_front();
        }
        self.pending_acks.push_back(perch_ipc::ack(req.id));
        match op {
            OperatorOp::Hold => self.operator_hold = true,
            OperatorOp::Resume => self.operator_hold = false,
            OperatorOp::Abort => {
                if self.abort.is_none() {
                    self.latch_abort(reason::OPERATOR_ABORT, 0);
                }
            }
            OperatorOp::Land | OperatorOp::Start => {
                self.abort = None;
                self.hold_since = None;
            }
            OperatorOp::Stop => {}
        }
        Ok(op)
    }

    fn latch_abort(&mut self, reasons: u32, details: u32) {
        self.abort = Some(AbortLatch {
            follower_d: self.good[BODY_FOLLOWER].map(|g| g.position[2]),
            reasons,
            details,
        });
    }

    /// True while an abort (operator or escalated) is latched.
    pub fn aborted(&self) -> bool {
        self.abort.is_some()
    }

    /// The finer reasons of the last evaluation (see [`crate::detail`]).
    pub fn details(&self) -> u32 {
        self.details
    }

    /// The state of the last evaluation.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The reasons of the last evaluation.
    pub fn reasons(&self) -> u32 {
        self.reasons
    }

    /// True when no setpoint is younger than the deadline at `now_ns`.
    pub fn guidance_silent(&self, now_ns: u64) -> bool {
        match self.setpoint {
            None => true,
            Some((_, t)) => age_ns(now_ns, t) > self.limits.setpoint_deadline_ns,
        }
    }

    /// When the latest setpoint turns stale (the first instant guidance counts as silent), or
    /// `None` before the first setpoint.
    pub fn silent_at_ns(&self) -> Option<u64> {
        self.setpoint
            .map(|(_, t)| t + self.limits.setpoint_deadline_ns + 1)
    }

    /// When the setpoint after the latest one was due (its time + the setpoint period), or `None`
    /// before the first setpoint. A hold's reaction time is measured from here.
    pub fn next_setpoint_due_ns(&self) -> Option<u64> {
        self.setpoint
            .map(|(_, t)| t + self.limits.setpoint_period_ns)
    }

    /// Runs every check at `now_ns` and decides what the link may send.
    pub fn evaluate(&mut self, now_ns: u64) -> Decision {
        let l = self.limits;
        let frame = self.frame.as_ref().map(|(f, t)| (f, *t));
        let track = if self.frame.is_some() {
            self.track.details()
        } else {
            0
        };
        let mut details = track;
        let mocap = mocap_reasons(frame, now_ns, &l) | detail::contract_bits(track);
        let figures = self.frame.as_ref().and_then(|(f, _)| cone_figures(f, &l));
        let dz_r = self.closing.map_or(f64::NAN, |(v, _)| v);
        let setpoint = self.setpoint.as_ref().map(|(s, t)| (s, *t));
        let guidance = setpoint_reasons(setpoint, now_ns, &l);

        // The cone, in the phases where it is enforced; without usable mocap the last outcome
        // stands (mocap's own reasons hold the vehicles anyway).
        let phase = self
            .setpoint
            .and_then(|(s, _)| Phase::try_from(s.phase).ok());
        let enforced = phase.is_some_and(|p| l.cone_enforced_in(p));
        if let Some((s, _)) = &self.setpoint {
            details |= geofence_details(s, &l);
        }
        details |= vehicle_details(self.vehicles.as_ref(), phase, &l);
        if let (0, Some((h_tf, _, z_r))) = (mocap, figures) {
            details |= geometry_details(h_tf, z_r, dz_r, phase, &l);
        }
        if mocap == 0 {
            self.cone_out = match figures {
                // in contact (the gap within contact_band_m, the gear over the platform):
                // never lift it off the deck
                Some((h_tf, _, z_r))
                    if z_r - l.contact_z_r_m < l.contact_band_m && h_tf < l.platform_reach_m =>
                {
                    false
                }
                Some((h_tf, h_b, _)) if enforced => {
                    cone_outside(self.cone_out, h_tf, h_b, l.cone_margin_m)
                }
                _ => false,
            };
        }

        let mut reasons = mocap | guidance | detail::contract_bits(details);
        if enforced && self.cone_out {
            reasons |= reason::CONE;
        }
        if self.operator_hold {
            reasons |= reason::OPERATOR_HOLD;
        }

        // Escalation: a Hold for a reason other than the operator's, in a phase where it
        // escalates, for longer than the limit, latches an Abort carrying its reasons.
        let mut held_ns = 0;
        // Reasons that abort at once (a vehicle in PX4's failsafe): no hold first.
        if self.abort.is_none() && reasons & l.abort_reasons != 0 && l.in_flight(phase) {
            self.latch_abort(reasons, details);
        }
        if self.abort.is_none() {
            if reasons & !reason::OPERATOR_HOLD != 0 && l.escalates_in(phase) {
                let since = *self.hold_since.get_or_insert(now_ns);
                held_ns = now_ns.saturating_sub(since);
                if held_ns > l.hold_escalation_ns {
                    self.latch_abort(reasons | reason::ESCALATED, details | detail::ESCALATED);
                }
            } else {
                self.hold_since = None;
            }
        }

        let state = if let Some(a) = self.abort {
            reasons |= a.reasons;
            details |= a.details;
            SafetyState::Abort
        } else if reasons != 0 {
            SafetyState::Hold
        } else {
            SafetyState::Safe
        };

        let command = match (state, self.setpoint) {
            (SafetyState::Safe, Some((sp, _))) => {
                self.approved = Some(sp);
                self.anchor = Anchor::default();
                Some(passthrough(&sp))
            }
            (SafetyState::Abort, _) => self.abort_command(now_ns),
            _ => self.hold_command(now_ns, reasons),
        }
        .filter(command_is_finite);

        let (h_tf, h_b, z_r) = figures.unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        if let Some(next) = self.pending_acks.pop_front() {
            self.operator_ack = next;
        }
        let verdict = Verdict {
            setpoint_seq: self.setpoint.map_or(0, |(s, _)| s.seq),
            frame_seq: self.frame.map_or(0, |(f, _)| f.seq),
            frame_age_ns: self.frame.map_or(u64::MAX, |(_, t)| age_ns(now_ns, t)),
            setpoint_age_ns: self.setpoint.map_or(u64::MAX, |(_, t)| age_ns(now_ns, t)),
            h_tf,
            h_b,
            z_r,
            reasons,
            state: state as u8,
            guidance_phase: self.setpoint.map_or(0, |(s, _)| s.phase),
            guidance_law: self.setpoint.map_or(0, |(s, _)| s.law),
            operator_ack: self.operator_ack,
            ..Default::default()
        };
        let changed = state != self.state || reasons != self.reasons || details != self.details;
        let change = (!self.evaluated || changed).then_some(Change {
            from: self.state,
            from_reasons: self.reasons,
            to: state,
            reasons,
            from_details: self.details,
            details,
        });
        self.evaluated = true;
        self.state = state;
        self.reasons = reasons;
        self.details = details;
        Decision {
            verdict,
            command,
            change,
            details,
            measures: Measures {
                dz_r,
                frozen_ns: self.track.frozen_ns(),
                jump_m: self.track.jump_m(),
                held_ns,
                vehicles: self.vehicles,
            },
        }
    }

    /// The target's measured position when the latest frame is fresh and tracks it.
    fn fresh_target(&self, now_ns: u64) -> Option<[f64; 3]> {
        let (f, t) = self.frame.as_ref()?;
        let b = &f.bodies[BODY_TARGET];
        (age_ns(now_ns, *t) <= self.limits.frame_stale_ns
            && b.is_valid()
            && b.is_finite()
            && self.track.plausible(BODY_TARGET))
        .then_some(b.position)
    }

    /// Fills what the hold is anchored to: the target from the last approved setpoint (else
    /// mocap), z_r from the last plausible poses (else the approved setpoint).
    fn fill_anchor(&mut self, now_ns: u64) {
        let a = self.approved;
        if self.anchor.target.is_none() {
            self.anchor.target_velocity = a
                .map(|s| s.vehicles[BODY_TARGET])
                .filter(|v| {
                    v.type_mask == TYPE_MASK_FEED_FORWARD
                        && v.is_finite()
                        && v.velocity[0].hypot(v.velocity[1]) > MOVING_MPS
                })
                .map(|v| ([v.velocity[0], v.velocity[1], 0.0], now_ns));
        }
        let good = self.good;
        if self.anchor.target.is_none() {
            self.anchor.target = a
                .map(|s| {
                    (
                        s.vehicles[BODY_TARGET].position,
                        s.vehicles[BODY_TARGET].yaw,
                    )
                })
                .or(good[BODY_TARGET].map(|g| (g.position, g.yaw)));
        }
        if self.anchor.target_accel.is_none() {
            self.anchor.target_accel = a
                .map(|s| s.vehicles[BODY_TARGET])
                .filter(|v| {
                    v.type_mask == TYPE_MASK_FEED_FORWARD && v.is_finite() && v.accel[2] != 0.0
                })
                .map(|v| [0.0, 0.0, v.accel[2]]);
        }
        if self.anchor.follower_yaw.is_none() {
            self.anchor.follower_yaw = a
                .map(|s| s.vehicles[BODY_FOLLOWER].yaw)
                .or(good[BODY_FOLLOWER].map(|g| g.yaw));
        }
        if self.anchor.z_r.is_none() {
            // Where the follower is relative to the target: the last plausible tracked poses
            // (the randomized campaign, sim/flight/tests/campaign.rs: D_t^o - D_f^o of the approved setpoint is not z_r when the
            // carrier sags under the downwash below its hover setpoint, or when the law flies
            // on velocity feed-forward: it put holds 7-10 cm into the platform). Else the
            // approved setpoint's D_t^o - D_f^o. Never below contact: a hold never presses.
            let measured = match (good[BODY_TARGET], good[BODY_FOLLOWER]) {
                (Some(t), Some(f)) => Some(t.position[2] - f.position[2]),
                _ => None,
            };
            let commanded = a.map(|s| {
                s.vehicles[BODY_TARGET].position[2] - s.vehicles[BODY_FOLLOWER].position[2]
            });
            self.anchor.z_r = measured
                .or(commanded)
                .map(|z| z.max(self.limits.contact_z_r_m));
        }
    }

    /// The hold: the target holds its anchored position; the follower holds z_r above the
    /// measured target, straight above it (eqs. 25-26); without a tracked target the follower
    /// holds where it was last plausibly measured (else its last approved position).
    fn hold_command(&mut self, now_ns: u64, reasons: u32) -> Option<Command> {
        self.fill_anchor(now_ns);
        if reasons & reason::CONE != 0 {
            // out of the cone: never hold lower than cone_hold_gap_m above contact
            let floor = self.limits.contact_z_r_m + self.limits.cone_hold_gap_m;
            if let Some(z) = self.anchor.z_r.as_mut() {
                *z = z.max(floor);
            }
        }
        let (tpos, tyaw) = self.anchor.target?;
        let fyaw = self.anchor.follower_yaw?;
        let (fpos, z_r) = match (self.fresh_target(now_ns), self.anchor.z_r) {
            (Some(t), Some(z)) => ([t[0], t[1], t[2] - z], z),
            _ => {
                if self.anchor.follower_fallback.is_none() {
                    // where the follower was last measured (plausibly), else its last approved
                    // set-point. Not the set-point first (the randomized campaign, sim/flight/tests/campaign.rs: a position-only
                    // bang-bang landing lags its reference by up to 0.45 m; with every pose
                    // frozen, PX4's estimate froze too and the follower flew blind to the
                    // set-point below it, into the carrier at 1.3 m/s). Holding where it is
                    // moves it least, whatever its estimate does.
                    self.anchor.follower_fallback = self.good[BODY_FOLLOWER]
                        .map(|g| g.position)
                        .or(self.approved.map(|s| s.vehicles[BODY_FOLLOWER].position));
                }
                let f = self.anchor.follower_fallback?;
                (f, self.anchor.z_r.unwrap_or(tpos[2] - f[2]))
            }
        };
        let mut c = made_command(
            now_ns,
            [(tpos, tyaw), (fpos, fyaw)],
            z_r,
            SafetyState::Hold,
            CommandSource::SafetyHold,
            Phase::Hold,
        );
        self.keep_target_accel(&mut c);
        Some(c)
    }

    /// The anchored acceleration feed-forward of the target, on a made command; a carrier that
    /// was moving brakes to rest along its velocity from where it was approved.
    fn keep_target_accel(&self, c: &mut Command) {
        let now_ns = c.origin_ns;
        let t = &mut c.vehicles[BODY_TARGET];
        if let Some(a) = self.anchor.target_accel {
            t.accel = a;
            t.type_mask = TYPE_MASK_FEED_FORWARD;
        }
        if let Some((v0, since)) = self.anchor.target_velocity {
            let secs = now_ns.saturating_sub(since) as f64 * 1e-9;
            let (p, v, a) = braked(t.position, v0, self.limits.target_brake_mps2, secs);
            t.position = p;
            t.velocity = v;
            t.accel = [a[0], a[1], t.accel[2]];
            t.type_mask = TYPE_MASK_FEED_FORWARD;
        }
    }

    /// The abort: the target holds its anchored position; the follower climbs straight above the
    /// target's last good position to `abort_separation_m` above it, never descending below
    /// where it was when the abort began.
    fn abort_command(&mut self, now_ns: u64) -> Option<Command> {
        self.fill_anchor(now_ns);
        let (tpos, tyaw) = self.anchor.target?;
        let fyaw = self.anchor.follower_yaw?;
        let t = self.good[BODY_TARGET].map_or(tpos, |g| g.position);
        let mut d = t[2] - self.limits.abort_separation_m;
        if let Some(d0) = self.abort.and_then(|a| a.follower_d) {
            d = d.min(d0);
        }
        let mut c = made_command(
            now_ns,
            [(tpos, tyaw), ([t[0], t[1], d], fyaw)],
            t[2] - d,
            SafetyState::Abort,
            CommandSource::SafetyAbort,
            Phase::Abort,
        );
        self.keep_target_accel(&mut c);
        Some(c)
    }
}

/// The command that approves a guidance setpoint unchanged (what a Safe verdict sends; also
/// what a harness without the gate delivers, so both carry the same fields).
pub fn passthrough(sp: &Setpoint) -> Command {
    Command {
        setpoint_seq: sp.seq,
        origin_ns: sp.tick_ns,
        setpoint_publish_ns: sp.publish_ns,
        vehicles: sp.vehicles,
        reference: sp.reference,
        state: SafetyState::Safe as u8,
        source: CommandSource::Guidance as u8,
        phase: sp.phase,
        ..Default::default()
    }
}

fn held(position: [f64; 3], yaw: f64) -> VehicleSetpoint {
    VehicleSetpoint {
        position,
        velocity: [0.0; 3],
        accel: [0.0; 3],
        yaw,
        type_mask: TYPE_MASK_POSITION,
        valid: 1,
        _pad: [0; 5],
    }
}

fn made_command(
    now_ns: u64,
    vehicles: [([f64; 3], f64); 2],
    z_r: f64,
    state: SafetyState,
    source: CommandSource,
    phase: Phase,
) -> Command {
    Command {
        setpoint_seq: 0,
        origin_ns: now_ns,
        vehicles: vehicles.map(|(p, y)| held(p, y)),
        reference: Reference {
            z_r,
            ..Default::default()
        },
        state: state as u8,
        source: source as u8,
        phase: phase as u8,
        ..Default::default()
    }
}

fn command_is_finite(c: &Command) -> bool {
    let r = &c.reference;
    c.vehicles.iter().all(|v| v.is_finite())
        && [r.z_r, r.dz_r, r.u, r.jerk].iter().all(|v| v.is_finite())
}
