//! The guidance state machine: frames, verdicts, vehicle status and operator requests in,
//! setpoints out. This file holds the phases and their steps; `ramp` the set-point ramps of
//! positioning and abort and the terminal phase, `take_over` what a starting guidance takes
//! over, `measure` the filtering of the measured bodies, `setpoint` the setpoints built from
//! the reference. Pure and deterministic: no clock, no I/O; the same inputs and ticks give
//! bit-identical setpoints.

use crate::any_law::AnyLaw;
use crate::config::{GuidanceConfig, CONTACT_FRAMES_MAX};
use crate::laws::{Law, RefState};
use perch_common::Tick;
use perch_ipc::{
    BadWireValue, FlightState, Law as WireLaw, MocapFrame, OperatorOp, Phase, SafetyState,
    Setpoint, VehicleStatus, Verdict, BODY_FOLLOWER, BODY_TARGET,
};

mod measure;
mod path;
mod ramp;
mod setpoint;
mod take_over;

use measure::{window_rate, PLAUSIBLE_SPEED_MPS};
use ramp::{norm, step_at, step_terminal, sub, Leg, Ramp, Terminal};
pub use take_over::{NoTakeOver, TakeOver};

/// MAV_LANDED_STATE_ON_GROUND.
const LANDED_ON_GROUND: u8 = 1;

/// MAV_LANDED_STATE_IN_AIR.
const LANDED_IN_AIR: u8 = 2;

/// The type_mask of every phase but the landing (position with the ramps' feed-forward).
const MASK_FEED_FORWARD: u16 = 2048;

/// Counts of what the state machine rejected or refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GuidanceCounters {
    /// Frames accepted.
    pub frames: u64,
    /// Frames rejected (NaN or infinite numbers).
    pub frames_rejected: u64,
    /// Verdicts rejected (a state that is not a [`SafetyState`]).
    pub verdicts_rejected: u64,
    /// Starts refused because the follower was measured below the target (eq. 2).
    pub starts_refused: u64,
    /// Ticks spent in Hold.
    pub hold_ticks: u64,
    /// Operator requests refused.
    pub requests_refused: u64,
    /// Landings that touched down.
    pub landings: u64,
    /// Landings aborted because no contact came within `terminal.contact_timeout_s`.
    pub contact_timeouts: u64,
    /// Body velocities left out of the filter (a pose that jumped).
    pub velocities_rejected: u64,
}

/// Why an operator request was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LandRefused {
    /// No frame with both bodies tracked yet.
    #[error("no mocap frame with both bodies tracked yet")]
    NoFrame,
    /// A landing already runs or has touched down.
    #[error("a landing is already in phase {0}")]
    Busy(Phase),
    /// A landing starts only from Ready.
    #[error("the vehicles are not ready (phase {0}): a landing starts only from phase ready")]
    NotReady(Phase),
    /// Nothing to do in this phase.
    #[error("{0} does nothing in phase {1}")]
    NotNow(OperatorOp, Phase),
    /// The follower is not above the target.
    #[error("the follower is {0:.3} m above the target: it must be above it (paper eq. 2)")]
    BelowTarget(f64),
}

/// The figures of one landing (Table 2 of the paper and more), logged at the touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandingReport {
    /// The law flown.
    pub law: WireLaw,
    /// `z_r^o(t_0)`, the gap the reference started from, m.
    pub z0_m: f64,
    /// `t_l - t_0`: from the landing's start to the detected touchdown (holds included), s.
    pub t_land_s: f64,
    /// `dz_r` measured by mocap at the first contact frame, m/s (negative when closing).
    pub touchdown_dz_r_mocap: f64,
    /// `dz_r^o` of the reference when it reached 0 (0 if it had not), m/s.
    pub touchdown_dz_r_reference: f64,
    /// The largest distance between the follower's measured position and its set-point during
    /// the landing, m.
    pub max_tracking_error_m: f64,
    /// Holds during the landing.
    pub holds: u32,
    /// True when the touchdown came from the follower's landed state rather than mocap.
    pub from_landed_state: bool,
    /// The type_mask flown (2552 position only, 2048 with feed-forward).
    pub type_mask: u16,
    /// From the start of the terminal phase (the reference at the deck, or within the capture
    /// height) to the detected contact, s (None: contact came before the terminal phase).
    pub contact_wait_s: Option<f64>,
}

/// A follower this far above the deck when a resumed reference lands is flown there again by
/// the law, m (tracking lags by centimetres with feed-forward, by tens of them without).
const REFLY_GAP_M: f64 = 0.4;

/// The guidance of the manoeuvre: see the crate docs for the phases.
#[derive(Debug, Clone)]
pub struct Guidance {
    cfg: GuidanceConfig,
    law: AnyLaw,
    dt: f64,
    phase: Phase,
    state: RefState,
    frame: Option<MocapFrame>,
    new_frame: bool,
    target_ne: Option<[f64; 2]>,
    target_filtered: Option<[f64; 3]>,
    /// Each body's measured velocity, low-pass filtered like the target's position (mocap's
    /// finite-difference velocity carries the marker noise / dt: ~0.07 m/s at 0.5 mm and 100 Hz,
    /// more than the settle tolerance), for the "settled" checks of positioning.
    vel_filtered: [Option<[f64; 3]>; 2],
    /// Each body's measured vertical velocity filtered with `damping.filter_s`, for
    /// [`crate::DampingConfig`].
    vz_damping: [Option<f64>; 2],
    safety: SafetyState,
    operator_hold: bool,
    vehicles: Option<VehicleStatus>,
    start_requested: bool,
    pending_land: Option<(WireLaw, Option<u16>)>,
    /// The type_mask of the landing being flown.
    mask: u16,
    terminal: Option<Terminal>,
    /// Ticks of [`Self::led_reference`] (`setpoint_lead_ms` / `period_ms`, rounded).
    lead_steps: u64,
    /// Times this landing's law flew again from the measured state ([`REFLY_GAP_M`]).
    reflights: u32,
    /// The measured gaps of the current contact streak (a ring of the last contact_frames).
    streak: [(f64, f64); CONTACT_FRAMES_MAX],
    ramps: Option<[Ramp; 2]>,
    leg: Leg,
    climb_goal: [f64; 3],
    settle_ticks: u64,
    contact_streak: u32,
    contact_dz: f64,
    seen_in_air: bool,
    was_held: bool,
    start_tick: Option<u64>,
    touchdown_tick: Option<u64>,
    /// The press below the platform reached so far in Touchdown (ramped to `press_m`), m.
    press_now: f64,
    z0: f64,
    max_err: f64,
    holds: u32,
    report: Option<LandingReport>,
    counters: GuidanceCounters,
    /// The carrier's path clock (`[guidance.carrier]`; None: at its hover point).
    path: Option<path::PathClock>,
    /// The newest frame's age at the tick (its capture to the tick's deadline), s.
    frame_age_s: f64,
    /// An abort with the carrier moving: the follower's set-point relative to the carrier's.
    abort_rel: Option<Ramp>,
    /// The synchronisation's integral: what the follower's N, E set-point adds to cancel its
    /// steady lag behind the moving carrier, m.
    sync: [f64; 2],
}

impl Guidance {
    /// A guidance in phase Idle. The config must have passed [`GuidanceConfig::validate`].
    pub fn new(cfg: &GuidanceConfig) -> Self {
        let law = cfg.law_for(cfg.law);
        Self {
            cfg: cfg.clone(),
            law,
            dt: cfg.dt(),
            phase: Phase::Idle,
            state: RefState::initial(0.0, 0.0),
            frame: None,
            new_frame: false,
            target_ne: None,
            target_filtered: None,
            vel_filtered: [None, None],
            vz_damping: [None, None],
            safety: SafetyState::Safe,
            operator_hold: false,
            vehicles: None,
            start_requested: false,
            pending_land: None,
            mask: cfg.landing_type_mask(cfg.law),
            terminal: None,
            lead_steps: (cfg.setpoint_lead_ms.min(200) as f64 / cfg.period_ms.max(1) as f64).round()
                as u64,
            reflights: 0,
            streak: [(0.0, 0.0); CONTACT_FRAMES_MAX],
            ramps: None,
            leg: Leg::Climb,
            climb_goal: [0.0; 3],
            settle_ticks: 0,
            contact_streak: 0,
            contact_dz: 0.0,
            seen_in_air: false,
            was_held: false,
            start_tick: None,
            touchdown_tick: None,
            press_now: 0.0,
            z0: 0.0,
            max_err: 0.0,
            holds: 0,
            report: None,
            counters: GuidanceCounters::default(),
            path: None,
            frame_age_s: 0.0,
            abort_rel: None,
            sync: [0.0; 2],
        }
    }

    /// The configuration it was made with.
    pub fn config(&self) -> &GuidanceConfig {
        &self.cfg
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The reference state `(z_r^o, dz_r^o, u)` of the landing.
    pub fn reference(&self) -> &RefState {
        &self.state
    }

    /// The law flown (or to be flown).
    pub fn law(&self) -> &AnyLaw {
        &self.law
    }

    /// The vehicles' last status from the link (None before the first).
    pub fn vehicles(&self) -> Option<&VehicleStatus> {
        self.vehicles.as_ref()
    }

    /// The last safety state seen (Safe until a verdict arrives).
    pub fn safety(&self) -> SafetyState {
        self.safety
    }

    /// The counters.
    pub fn counters(&self) -> GuidanceCounters {
        self.counters
    }

    /// The report of the last landing that touched down.
    pub fn last_report(&self) -> Option<&LandingReport> {
        self.report.as_ref()
    }

    /// `t_l - t_0` of the reference (Table 2), seconds, once it reached `z_r^o = 0` (hold time
    /// included).
    pub fn landing_time_s(&self) -> Option<f64> {
        match (self.start_tick, self.touchdown_tick) {
            (Some(s), Some(t)) => Some((t - s) as f64 * self.dt),
            _ => None,
        }
    }

    /// Takes safety's verdict into account from the next tick on. A Hold brings the reference to
    /// rest and holds it; Safe resumes the law from there; Abort climbs the follower away
    /// (latched until a new Start or Land).
    pub fn on_verdict(&mut self, v: &Verdict) -> Result<SafetyState, BadWireValue> {
        match SafetyState::try_from(v.state) {
            Ok(s) => {
                self.safety = s;
                Ok(s)
            }
            Err(e) => {
                self.counters.verdicts_rejected += 1;
                Err(e)
            }
        }
    }

    /// The link's vehicle status (armed, landed state, its offboard protocol).
    pub fn on_vehicles(&mut self, v: &VehicleStatus) {
        if v.vehicles[BODY_FOLLOWER].landed_state == LANDED_IN_AIR {
            self.seen_in_air = true;
        }
        self.vehicles = Some(*v);
    }

    pub(super) fn flying(&self, i: usize) -> bool {
        self.vehicles.as_ref().is_some_and(|v| {
            v.vehicles[i].armed != 0 && v.vehicles[i].flight == FlightState::Flying as u8
        })
    }

    pub(super) fn follower_disarmed(&self) -> bool {
        self.vehicles.as_ref().is_some_and(|v| {
            let f = &v.vehicles[BODY_FOLLOWER];
            f.armed == 0 || f.flight == FlightState::Done as u8
        })
    }

    /// An operator request (`law` for Land). Start: take off and position once both vehicles
    /// fly (from Idle, Landed or Abort). Land: only from Ready (after an Abort it re-positions and
    /// lands when ready). Hold / Resume: freeze and resume the landing. Abort: climb away. Stop:
    /// back to Idle (the link lands and disarms).
    pub fn request(&mut self, op: OperatorOp, law: WireLaw, tick: u64) -> Result<(), LandRefused> {
        self.request_with(op, law, None, tick)
    }

    /// [`Self::request`], with the type_mask of a Land's set-points (`Some(2552)` position
    /// only, `Some(2048)` with feed-forward; `None`: the configuration's for that law).
    pub fn request_with(
        &mut self,
        op: OperatorOp,
        law: WireLaw,
        mask: Option<u16>,
        tick: u64,
    ) -> Result<(), LandRefused> {
        let r = self.request_inner(op, law, mask, tick);
        if r.is_err() {
            self.counters.requests_refused += 1;
        }
        r
    }

    pub(super) fn request_inner(
        &mut self,
        op: OperatorOp,
        law: WireLaw,
        mask: Option<u16>,
        tick: u64,
    ) -> Result<(), LandRefused> {
        match op {
            OperatorOp::Land => self.request_land_with(law, mask, tick),
            OperatorOp::Start => match self.phase {
                Phase::Idle | Phase::Landed | Phase::Abort => {
                    self.start_requested = true;
                    self.pending_land = None;
                    Ok(())
                }
                p => Err(LandRefused::NotNow(op, p)),
            },
            OperatorOp::Hold => {
                self.operator_hold = true;
                Ok(())
            }
            OperatorOp::Resume => {
                self.operator_hold = false;
                Ok(())
            }
            OperatorOp::Abort => match self.phase {
                Phase::Idle | Phase::Landed => Err(LandRefused::NotNow(op, self.phase)),
                _ => {
                    self.enter_abort("the operator");
                    Ok(())
                }
            },
            OperatorOp::Stop => {
                self.enter_idle();
                Ok(())
            }
        }
    }

    /// Starts a landing with `law`, from Ready, or with `autostart` from Idle, with the
    /// configuration's type_mask for that law. After an Abort or a landing it re-positions
    /// first.
    pub fn request_land(&mut self, law: WireLaw, tick: u64) -> Result<(), LandRefused> {
        self.request_land_with(law, None, tick)
    }

    /// Starts a landing with `law` and the set-points' type_mask `mask` (None: the
    /// configuration's for `law`). Every landing, whatever starts it (Ready and the operator,
    /// autostart, a take-over), starts from the filtered measured state, eqs. 20-21: `z_r(t_0)`
    /// from the follower's measured position under the filtered platform, `dz_r(t_0)` from the
    /// filtered velocities (mocap's finite-difference velocity alone carries ~0.07 m/s of marker
    /// noise, a third of bang-zero-bang's speed bound). After an Abort or a landing it
    /// re-positions first.
    pub fn request_land_with(
        &mut self,
        law: WireLaw,
        mask: Option<u16>,
        tick: u64,
    ) -> Result<(), LandRefused> {
        let l = self.cfg.law_for(law);
        let mask = mask.unwrap_or(self.cfg.landing_type_mask(law));
        match self.phase {
            Phase::Ready => {
                let (z_r, dz_r) = self.measured_filtered().ok_or(LandRefused::NoFrame)?;
                if !self.straight_enough(&l, z_r, dz_r, law, mask) {
                    return Ok(()); // pending until the next leg of the carrier's line
                }
                self.begin_landing(l, mask, z_r, dz_r, tick);
                Ok(())
            }
            Phase::Idle if self.cfg.autostart => {
                let (z_r, dz_r) = self.measured_filtered().ok_or(LandRefused::NoFrame)?;
                if z_r.is_nan() || z_r < 0.0 {
                    self.counters.starts_refused += 1;
                    return Err(LandRefused::BelowTarget(z_r));
                }
                self.begin_landing(l, mask, z_r, dz_r, tick);
                Ok(())
            }
            Phase::Abort | Phase::Landed => {
                self.start_requested = true;
                self.pending_land = Some((law, Some(mask)));
                Ok(())
            }
            Phase::Landing | Phase::Hold | Phase::Touchdown => Err(LandRefused::Busy(self.phase)),
            p => Err(LandRefused::NotReady(p)),
        }
    }

    pub(super) fn begin_landing(&mut self, l: AnyLaw, mask: u16, z_r: f64, dz_r: f64, tick: u64) {
        self.law = l;
        self.mask = mask;
        self.terminal = None;
        self.reflights = 0;
        self.state = RefState::initial(z_r.max(0.0), dz_r);
        self.start_tick = Some(tick);
        self.touchdown_tick = None;
        self.z0 = z_r;
        self.max_err = 0.0;
        self.holds = 0;
        self.contact_streak = 0;
        self.was_held = false;
        self.phase = Phase::Landing;
        tracing::info!(
            law = %l.kind(),
            type_mask = mask,
            "landing starts: z_r^o(t_0) = {z_r:.3} m, dz_r^o(t_0) = {dz_r:.3} m/s"
        );
        if self.state.landed {
            self.touchdown_tick = Some(tick);
        }
    }

    pub(super) fn follower_start_goal(&self) -> [f64; 3] {
        let [n, e] = self.ref_ne();
        let d = self.ref_d() - self.cfg.contact_offset() - self.cfg.positioning.z0_m;
        [n, e, d]
    }

    pub(super) fn enter_idle(&mut self) {
        self.stop_path();
        self.phase = Phase::Idle;
        self.start_requested = false;
        self.pending_land = None;
        self.operator_hold = false;
        self.ramps = None;
    }

    pub(super) fn enter_abort(&mut self, by: &str) {
        if self.phase == Phase::Abort {
            return;
        }
        tracing::warn!("abort by {by} in phase {}: climbing away", self.phase);
        // the ramps start from the set-points being sent (continuity)
        let ramps = self.current_ramps();
        self.ramps = ramps;
        // with the carrier moving, the follower's abort runs relative to it
        self.abort_rel = match (self.path_running(), ramps) {
            (true, Some(r)) => {
                // relative to the base of Self::on_path
                let c = self.carrier_point();
                let (vh, ah) = self.path_feed_forward().unwrap_or(([0.0; 2], [0.0; 2]));
                let f = r[BODY_FOLLOWER];
                Some(Ramp {
                    p: sub(f.p, c.p),
                    v: sub(f.v, [vh[0], vh[1], 0.0]),
                    a: sub(f.a, [ah[0], ah[1], 0.0]),
                })
            }
            _ => None,
        };
        self.phase = Phase::Abort;
        self.start_requested = false;
        self.pending_land = None;
        self.operator_hold = false;
    }

    pub(super) fn held(&self) -> bool {
        self.operator_hold || self.safety == SafetyState::Hold
    }

    /// One tick of the 100 Hz loop: `frame` is the frame newly received since the last tick
    /// (`None`: keep the last one). Integrates the reference with the fixed dt (one step per
    /// period, skipped ticks included) and returns the setpoint on every `setpoint_every`-th tick
    /// of the grid (`seq` and `publish_ns` are left 0 for the publisher).
    pub fn tick(&mut self, frame: Option<&MocapFrame>, tick: &Tick) -> Option<Setpoint> {
        self.new_frame = false;
        if let Some(f) = frame {
            self.accept(f);
        }
        self.frame_age_s = self.frame.as_ref().map_or(0.0, |f| {
            (tick.deadline_ns.saturating_sub(f.capture_ns) as f64 * 1e-9).min(0.2)
        });
        let steps = 1 + tick.skipped;
        self.advance_path(steps);
        self.update_sync(steps);
        if self.safety == SafetyState::Abort
            && !matches!(self.phase, Phase::Idle | Phase::Landed | Phase::Abort)
        {
            self.enter_abort("safety");
        }
        match self.phase {
            Phase::Idle => {
                if self.ramps.is_none() {
                    // hold each vehicle where it is at idle entry
                    if let (Some((t, _)), Some((f, _))) = (
                        self.measured_pos(BODY_TARGET),
                        self.measured_pos(BODY_FOLLOWER),
                    ) {
                        self.ramps = Some([Ramp::at(t), Ramp::at(f)]);
                    }
                }
                if self.cfg.autostart && self.measured().is_some() {
                    if let Err(e) = self.request_land(self.cfg.law, tick.index) {
                        if self.counters.starts_refused.is_power_of_two() {
                            tracing::warn!("landing not started: {e}");
                        }
                    }
                } else {
                    self.maybe_position();
                }
            }
            Phase::Landed | Phase::Abort => {
                if self.phase == Phase::Abort {
                    self.step_abort(steps);
                } else if self.path_running() {
                    // the carrier flies on with the follower on its deck
                    self.ride_path();
                }
                self.maybe_position();
            }
            Phase::Positioning | Phase::Ready => self.step_positioning(steps, tick.index),
            Phase::Landing | Phase::Hold => self.step_landing(steps, tick.index),
            Phase::Touchdown => {
                let td = self.cfg.touchdown;
                let held = self.held();
                if held {
                    // a hold lifts the follower off (safety holds no follower in contact): the
                    // press stops, and starts again from the deck after it, not from 0.4 m
                    // under it (which slammed the follower down at 0.4 m/s)
                    self.press_now = 0.0;
                } else {
                    self.press_now = (self.press_now + td.press_rate_mps * self.dt * steps as f64)
                        .min(td.press_m);
                }
                self.was_held = held;
                if self.follower_disarmed() {
                    tracing::info!("the follower is disarmed on the platform: landed");
                    let (mut p, _, _) = self.follower_landing(true);
                    p[2] -= self.cfg.touchdown.press_m;
                    self.ramps = Some([Ramp::at(self.carrier_point().p), Ramp::at(p)]);
                    self.phase = Phase::Landed;
                }
            }
        }
        if !tick.index.is_multiple_of(self.cfg.setpoint_every) {
            return None;
        }
        Some(self.setpoint(tick))
    }

    /// Positioning starts once a Start was requested and both vehicles fly.
    pub(super) fn maybe_position(&mut self) {
        if !(self.start_requested && self.flying(BODY_TARGET) && self.flying(BODY_FOLLOWER)) {
            return;
        }
        let Some(r) = self.current_ramps() else {
            return; // no frame yet to start from
        };
        self.ramps = Some(r);
        // positioning flies the carrier back to its hover point: its path starts again at Ready
        self.stop_path();
        self.start_requested = false;
        self.leg = Leg::Climb;
        let f = r[BODY_FOLLOWER].p;
        self.climb_goal = [f[0], f[1], self.follower_start_goal()[2]];
        self.settle_ticks = 0;
        self.phase = Phase::Positioning;
        tracing::info!(
            "positioning: target to {:?}, follower up to D = {:.2} m then above the target",
            self.cfg.target_hover_ned,
            self.climb_goal[2]
        );
    }

    pub(super) fn step_abort(&mut self, steps: u64) {
        let p = self.cfg.positioning;
        if let (true, Some(mut rel)) = (self.path_running(), self.abort_rel) {
            // up abort_separation_m and abort_back_m behind the carrier along its path, the
            // carrier flying on: straight back and up relative to it, never across its path
            let c = self.carrier_point();
            let b = self.path_backward();
            let back = self.cfg.carrier.abort_back_m;
            let goal = [
                back * b[0],
                back * b[1],
                self.ref_d() - c.p[2] - self.cfg.contact_offset() - self.cfg.abort_separation_m,
            ];
            for _ in 0..steps {
                step_at(&mut rel, goal, &p, self.dt, false);
            }
            self.abort_rel = Some(rel);
            self.ramps = Some(self.on_path(rel));
            return;
        }
        let [n, e] = self.ref_ne();
        let goal = [
            n,
            e,
            self.ref_d() - self.cfg.contact_offset() - self.cfg.abort_separation_m,
        ];
        let hover = self.cfg.target_hover_ned;
        if let Some(r) = self.ramps.as_mut() {
            for _ in 0..steps {
                step_at(&mut r[BODY_TARGET], hover, &p, self.dt, false);
                step_at(&mut r[BODY_FOLLOWER], goal, &p, self.dt, false);
            }
        }
    }

    pub(super) fn step_positioning(&mut self, steps: u64, tick: u64) {
        if self.phase == Phase::Ready && self.path_running() {
            self.step_ready_on_path(tick);
            return;
        }
        let p = self.cfg.positioning;
        let held = self.held();
        let hover = self.cfg.target_hover_ned;
        let across = self.follower_start_goal();
        let Some(mut r) = self.ramps else {
            return;
        };
        for _ in 0..steps {
            let goal = match self.leg {
                Leg::Climb => self.climb_goal,
                Leg::Across => across,
            };
            step_at(&mut r[BODY_TARGET], hover, &p, self.dt, held);
            step_at(&mut r[BODY_FOLLOWER], goal, &p, self.dt, held);
        }
        self.ramps = Some(r);
        let f_meas = self.measured_pos(BODY_FOLLOWER);
        if self.leg == Leg::Climb
            && r[BODY_FOLLOWER].p == self.climb_goal
            && f_meas.is_some_and(|(fp, _)| (fp[2] - self.climb_goal[2]).abs() < p.leg_tolerance_m)
        {
            tracing::info!("the follower is at its start height: moving above the target");
            self.leg = Leg::Across;
        }
        // ready: both within tolerance of their goals, slow, for settle_s
        let (Some((tp, _)), Some((fp, _)), Some(tv), Some(fv)) = (
            self.measured_pos(BODY_TARGET),
            f_meas,
            self.vel_filtered[BODY_TARGET],
            self.vel_filtered[BODY_FOLLOWER],
        ) else {
            self.settle_ticks = 0;
            return;
        };
        let scale = if self.phase == Phase::Ready { 2.0 } else { 1.0 };
        let tol = p.position_tolerance_m * scale;
        let vtol = p.speed_tolerance_mps * scale;
        let ok = self.leg == Leg::Across
            && norm(sub(r[BODY_FOLLOWER].p, across)) < tol
            && norm(sub(tp, hover)) < tol
            && norm(sub(fp, across)) < tol
            && norm(tv) < vtol
            && norm(fv) < vtol;
        match (self.phase, ok) {
            (Phase::Positioning, true) => {
                self.settle_ticks += steps;
                if self.settle_ticks as f64 * self.dt >= p.settle_s {
                    self.phase = Phase::Ready;
                    tracing::info!("ready: both vehicles settled for {} s", p.settle_s);
                    self.start_path(tick);
                    if let Some((law, mask)) = self.pending_land.take() {
                        if let Err(e) = self.request_land_with(law, mask, tick) {
                            tracing::warn!("pending landing refused: {e}");
                        }
                    }
                }
            }
            (Phase::Positioning, false) => self.settle_ticks = 0,
            (Phase::Ready, false) => {
                tracing::warn!("no longer settled: positioning again");
                self.phase = Phase::Positioning;
                self.settle_ticks = 0;
            }
            _ => {}
        }
    }

    pub(super) fn step_landing(&mut self, steps: u64, tick: u64) {
        let held = self.held();
        if held && !self.was_held {
            self.holds += 1;
        }
        if !held && self.was_held {
            self.resume_from_measured();
        }
        self.was_held = held;
        self.phase = if held { Phase::Hold } else { Phase::Landing };
        for _ in 0..steps {
            if held {
                self.counters.hold_ticks += 1;
            }
            if let Some(t) = self.terminal.as_mut() {
                step_terminal(t, &self.cfg.terminal, held, self.dt);
                continue;
            }
            if held {
                // a hold brings the reference to rest above the deck: a stop that would reach
                // it (a hold in the law's last braking) ends where the reference is
                let before = self.state;
                self.law.hold(&mut self.state, self.dt);
                if self.state.landed {
                    self.state = RefState::initial(before.z_r, 0.0);
                }
                continue;
            }
            self.law.step(&mut self.state, self.dt);
            if self.state.landed && self.touchdown_tick.is_none() {
                self.touchdown_tick = Some(tick);
                tracing::info!(
                    law = %self.law.kind(),
                    "touchdown of the reference (z_r^o = 0): t = {:.2} s, dz_r^o = {:.4} m/s",
                    self.landing_time_s().unwrap_or(0.0),
                    self.state.touchdown_dz_r
                );
            }
            self.maybe_enter_terminal(tick);
        }
        if let Some(t) = self.terminal.as_mut() {
            if t.deck_tick.is_none() && t.depth >= 0.0 {
                t.deck_tick = Some(tick);
            }
        }
        if let Some(t) = self.terminal {
            let waited = t
                .deck_tick
                .map_or(0.0, |d| tick.saturating_sub(d) as f64 * self.dt);
            if !held && waited > self.cfg.terminal.contact_timeout_s {
                self.counters.contact_timeouts += 1;
                tracing::warn!(
                    law = %self.law.kind(),
                    "no contact within {:.1} s of the set-point reaching the deck (now {:.3} m \
                     below it, measured gap {}): aborting",
                    self.cfg.terminal.contact_timeout_s,
                    t.depth,
                    self.measured()
                        .map_or("unknown".to_string(), |(z, _)| format!("{z:.3} m"))
                );
                self.enter_abort("guidance (no contact)");
                return;
            }
        }
        // tracking error and contact, on new frames
        if !self.new_frame {
            return;
        }
        let (sp, _, _) = self.follower_landing(false);
        if let Some((fp, _)) = self.measured_pos(BODY_FOLLOWER) {
            self.max_err = self.max_err.max(norm(sub(fp, sp)));
        }
        let td = &self.cfg.touchdown;
        match self.measured() {
            Some((z, dz))
                if z.abs() <= td.contact_tolerance_m
                    && self.filtered_dz_r().unwrap_or(dz).abs() <= td.contact_speed_mps =>
            {
                if self.contact_streak == 0 {
                    self.contact_dz = dz;
                }
                let n = td.contact_frames as usize;
                let t = self
                    .frame
                    .as_ref()
                    .map_or(0.0, |f| f.capture_ns as f64 * 1e-9);
                self.streak[self.contact_streak as usize % n] = (t, z);
                self.contact_streak += 1;
                // a full window whose gap still moves (a float in the cushion): not yet
                if self.contact_streak as usize >= n {
                    if window_rate(&self.streak[..n]).abs() > td.contact_still_mps {
                        self.contact_streak = n as u32 - 1;
                    }
                }
            }
            _ => self.contact_streak = 0,
        }
        let landed_state = self.seen_in_air
            && self
                .vehicles
                .as_ref()
                .is_some_and(|v| v.vehicles[BODY_FOLLOWER].landed_state == LANDED_ON_GROUND);
        if self.contact_streak >= td.contact_frames || landed_state {
            if self.contact_streak == 0 {
                self.contact_dz = self.measured().map_or(0.0, |m| m.1);
            }
            self.touch_down(tick, self.contact_streak < td.contact_frames);
        }
    }

    /// After a hold the reference restarts from the measured gap and its (filtered) rate, eqs.
    /// 20-21: during a hold the vehicles fly safety's hold, not this reference, which came to
    /// rest wherever the law's own stop took it (the safety campaign,
    /// sim/flight/tests/campaign.rs: a jerk-limited stop from 0.8 m/s runs 0.27 m on, so resuming from it stepped the follower's set-point 0.37 m down
    /// toward the platform while it was still off-centre). Without a tracked pair it resumes
    /// from the reference.
    pub(super) fn resume_from_measured(&mut self) {
        let Some((z_r, dz_r)) = self.measured_filtered() else {
            return;
        };
        if !(z_r.is_finite() && dz_r.is_finite()) {
            return;
        }
        // the reference's touchdown and the terminal phase start again from here
        self.touchdown_tick = None;
        self.terminal = None;
        tracing::info!(
            "resuming from the measured z_r = {z_r:.3} m, dz_r = {dz_r:.3} m/s (the reference was \
             at {:.3} m)",
            self.state.z_r
        );
        self.state = RefState::initial(z_r.max(0.0), dz_r);
    }

    /// Enters the terminal phase when the reference reached the deck, or is within the
    /// capture height and no faster than the closing speed ([`crate::TerminalConfig`]).
    pub(super) fn maybe_enter_terminal(&mut self, tick: u64) {
        if self.terminal.is_some() {
            return;
        }
        let t = &self.cfg.terminal;
        let s = &self.state;
        let captured = t.capture_height_m > 0.0
            && s.z_r <= t.capture_height_m
            && -s.dz_r <= t.closing_speed_mps;
        if !(s.landed || captured) {
            return;
        }
        // from the follower's measured gap and descent rate (the reference's without a
        // tracked pair)
        let (gap, rate) = self.measured_filtered().unwrap_or(if s.landed {
            (0.0, s.touchdown_dz_r)
        } else {
            (s.z_r, s.dz_r)
        });
        // after a hold the law restarted from a measured state that the fault may have made
        // up (a pose that jumped): if its reference now reaches the deck with the follower
        // still far above it, the law flies again from the measured state (twice at most; then
        // the terminal phase and its timeout decide)
        if s.landed && self.holds > 0 && gap > REFLY_GAP_M && self.reflights < 2 {
            self.reflights += 1;
            tracing::warn!(
                "the reference reached the deck with the follower {gap:.3} m above it: the law \
                 starts again from the measured state"
            );
            let rate = rate.clamp(-PLAUSIBLE_SPEED_MPS, PLAUSIBLE_SPEED_MPS);
            self.state = RefState::initial(gap, rate);
            self.touchdown_tick = None;
            return;
        }
        // with feed-forward, from the follower's measured height; position only, from
        // closing_speed / MPC_Z_P below the deck, whatever PX4's lag (a restart from the
        // measured height would fly the whole lag at the closing speed)
        let depth = if self.mask == MASK_FEED_FORWARD {
            0.0 - gap
        } else {
            t.closing_speed_mps / t.px4_z_p
        }
        .min(t.max_depth_m);
        let speed = (0.0 - rate).clamp(0.0, t.closing_speed_mps.max(-s.touchdown_dz_r));
        self.terminal = Some(Terminal {
            depth,
            speed,
            acc: 0.0,
            start_tick: tick,
            // set by the step that finds the set-point at or below the deck
            deck_tick: None,
        });
        tracing::info!(
            "terminal phase: the set-point goes on through the deck at {:.2} m/s until contact \
             (from {:.3} m above it at {:.3} m/s)",
            t.closing_speed_mps,
            -depth,
            speed
        );
    }

    pub(super) fn touch_down(&mut self, tick: u64, from_landed_state: bool) {
        let t0 = self.start_tick.unwrap_or(tick);
        let r = LandingReport {
            law: self.law.kind(),
            z0_m: self.z0,
            t_land_s: (tick - t0) as f64 * self.dt,
            touchdown_dz_r_mocap: self.contact_dz,
            touchdown_dz_r_reference: self.state.touchdown_dz_r,
            max_tracking_error_m: self.max_err,
            holds: self.holds,
            from_landed_state,
            type_mask: self.mask,
            contact_wait_s: self
                .terminal
                .map(|t| tick.saturating_sub(t.start_tick) as f64 * self.dt),
        };
        tracing::info!(
            law = %r.law,
            "touchdown ({}): z_r(t_0) = {:.2} m, t_l - t_0 = {:.2} s, dz_r(t_l) = {:.3} m/s \
             (mocap), reference {:.3} m/s, max tracking error {:.3} m, {} holds",
            if from_landed_state { "landed state" } else { "mocap" },
            r.z0_m,
            r.t_land_s,
            r.touchdown_dz_r_mocap,
            r.touchdown_dz_r_reference,
            r.max_tracking_error_m,
            r.holds
        );
        self.report = Some(r);
        self.counters.landings += 1;
        self.phase = Phase::Touchdown;
        // the press goes on from where the terminal phase's set-point is (no step up)
        self.press_now = self.terminal.map_or(0.0, |t| t.depth.max(0.0));
        self.state = RefState::initial(0.0, self.state.touchdown_dz_r);
    }
}
