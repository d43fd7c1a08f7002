//! The guidance state machine: frames, verdicts, vehicle status and operator requests in,
//! setpoints out. Pure and deterministic: no clock, no I/O; the same inputs and ticks give
//! bit-identical setpoints.

use crate::any_law::AnyLaw;
use crate::config::{GuidanceConfig, ReferenceTarget, CONTACT_FRAMES_MAX};
use crate::laws::{curve_velocity, Law, RefState};
use perch_common::Tick;
use perch_ipc::{
    BadWireValue, FlightState, Law as WireLaw, MocapFrame, OperatorOp, Phase, Reference,
    SafetyState, Setpoint, VehicleSetpoint, VehicleStatus, Verdict, BODY_FOLLOWER, BODY_TARGET,
};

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

/// The terminal phase of a landing (see [`crate::TerminalConfig`]): the follower's set-point
/// going on through the deck at the closing speed until contact.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Terminal {
    /// How far below the deck the set-point is, m (negative: above it, with a capture height).
    depth: f64,
    /// Its downward speed, m/s.
    speed: f64,
    /// Its downward acceleration of the last step, m/s².
    acc: f64,
    /// The tick it started.
    start_tick: u64,
    /// The tick its set-point reached the deck (the contact timeout counts from there).
    deck_tick: Option<u64>,
}

/// A smooth set-point ramp: position, velocity and acceleration (the feed-forward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Ramp {
    p: [f64; 3],
    v: [f64; 3],
    a: [f64; 3],
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Ramp {
    fn at(p: [f64; 3]) -> Self {
        Self {
            p,
            ..Default::default()
        }
    }

    /// One step towards `goal` along the straight line, with the speed limited to `vh`
    /// horizontally and `vv` vertically and the acceleration to `acc`; braking on the discrete
    /// braking curve of eqs. 17-18 ([`curve_velocity`]) so it arrives without overshoot. With
    /// `held` it brakes to rest where it is.
    fn step(&mut self, goal: [f64; 3], vh: f64, vv: f64, acc: f64, dt: f64, held: bool) {
        let e = sub(goal, self.p);
        let d = norm(e);
        let mut want = [0.0; 3];
        if !held && d > 0.0 {
            let eh = (e[0] * e[0] + e[1] * e[1]).sqrt();
            let mut lim = -curve_velocity(d, acc, dt);
            if eh > 0.0 {
                lim = lim.min(vh * d / eh);
            }
            if e[2] != 0.0 {
                lim = lim.min(vv * d / e[2].abs());
            }
            want = [e[0] / d * lim, e[1] / d * lim, e[2] / d * lim];
        }
        let mut dv = sub(want, self.v);
        let n = norm(dv);
        if n > acc * dt {
            let k = acc * dt / n;
            dv = [dv[0] * k, dv[1] * k, dv[2] * k];
        }
        for i in 0..3 {
            self.v[i] += dv[i];
            self.p[i] += self.v[i] * dt;
            self.a[i] = dv[i] / dt;
        }
        if !held && norm(sub(goal, self.p)) < 1e-6 && norm(self.v) <= acc * dt {
            *self = Self::at(goal);
        }
        if held && norm(self.v) == 0.0 {
            self.a = [0.0; 3];
        }
    }
}

/// Where the follower's positioning stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Leg {
    /// Climbing at its own N, E to the start height.
    Climb,
    /// Moving above the target at the start height.
    Across,
}

/// What a guidance that starts while the vehicles may be flying does first
/// ([`Guidance::take_over`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TakeOver {
    /// The landing the previous guidance was flying resumes with `law`, the reference starting
    /// from the measured gap and its rate (eqs. 20-21).
    Landing {
        /// The law flown (the interrupted landing's, when this guidance has it).
        law: WireLaw,
        /// `z_r(t_0)` measured, m.
        z_r: f64,
        /// `dz_r(t_0)` measured, m/s.
        dz_r: f64,
    },
    /// The previous guidance was positioning (or ready): this one positions again, and waits
    /// in Ready for the operator's Land.
    Positioning,
    /// Nothing taken over: guidance starts idle.
    Idle(NoTakeOver),
}

/// Why a starting guidance took nothing over (it starts idle).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NoTakeOver {
    /// `autostart` lands from the measured state by itself.
    #[error("autostart: the landing starts from the measured state by itself")]
    Autostart,
    /// An operator request moved guidance out of Idle first.
    #[error("already in phase {0}")]
    NotIdle(Phase),
    /// No verdict came (safety is not running).
    #[error("no verdict from safety")]
    NoVerdict,
    /// Safety has seen no setpoint from any guidance.
    #[error("safety has seen no guidance setpoint")]
    NoSetpointSeen,
    /// The verdict's state or phase byte is not one of ours.
    #[error("the verdict is not understood: {0}")]
    BadVerdict(BadWireValue),
    /// Safety aborted: a new landing needs the operator.
    #[error("safety aborted the landing: a new one needs the operator")]
    Aborted,
    /// Safety was not missing guidance: another guidance may be publishing.
    #[error("safety is not missing guidance setpoints (another guidance publishing?)")]
    GuidanceNotSilent,
    /// The previous guidance was in a phase with nothing to take over.
    #[error("the previous guidance was in phase {0}")]
    NothingToTakeOver(Phase),
    /// The vehicles are not both armed and flying in OFFBOARD.
    #[error("the vehicles are not both flying in OFFBOARD")]
    NotFlying,
    /// No frame with both bodies tracked.
    #[error("no mocap frame with both bodies tracked")]
    NoFrame,
    /// The follower is measured below the platform (eq. 2).
    #[error("the follower is {0:.3} m above the platform (paper eq. 2: it must be above)")]
    BelowTarget(f64),
}

/// The least-squares rate, m/s, of the `(capture time s, gap m)` samples `w` (any order);
/// 0 when their times do not spread.
fn window_rate(w: &[(f64, f64)]) -> f64 {
    let n = w.len() as f64;
    let tm = w.iter().map(|p| p.0).sum::<f64>() / n;
    let zm = w.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut num, mut den) = (0.0, 0.0);
    for &(t, z) in w {
        num += (t - tm) * (z - zm);
        den += (t - tm) * (t - tm);
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// One step of the terminal phase: the set-point's downward speed goes to the closing speed
/// (to 0 when held) at the closing acceleration, and its depth below the deck follows, never
/// past `max_depth_m`.
fn step_terminal(t: &mut Terminal, c: &crate::TerminalConfig, held: bool, dt: f64) {
    let want = if held { 0.0 } else { c.closing_speed_mps };
    let dv = (want - t.speed).clamp(-c.closing_accel_mps2 * dt, c.closing_accel_mps2 * dt);
    t.speed += dv;
    t.acc = dv / dt;
    t.depth += t.speed * dt;
    if t.depth >= c.max_depth_m {
        t.depth = c.max_depth_m;
        t.speed = 0.0;
        t.acc = 0.0;
    }
}

/// A follower this far above the deck when a resumed reference lands is flown there again by
/// the law, m (tracking lags by centimetres with feed-forward, by tens of them without).
const REFLY_GAP_M: f64 = 0.4;
/// A body's frame-to-frame speed above this is a jump, not a velocity, m/s (the vehicles fly
/// below 3 m/s in the arena; a hovering carrier far below).
const PLAUSIBLE_SPEED_MPS: f64 = 5.0;
/// The chase's feed-forward of a hovering carrier's velocity is bounded to this, m/s: a
/// carrier that sways or is pushed by the downwash moves at centimetres a second, and a larger
/// estimate is a measurement error, not a motion to follow.
const CHASE_MAX_MPS: f64 = 0.5;

/// The measured gap a take-over may start from: marker noise around contact, m.
const TAKE_OVER_Z_R_MIN: f64 = -0.02;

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

    fn flying(&self, i: usize) -> bool {
        self.vehicles.as_ref().is_some_and(|v| {
            v.vehicles[i].armed != 0 && v.vehicles[i].flight == FlightState::Flying as u8
        })
    }

    fn follower_disarmed(&self) -> bool {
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

    fn request_inner(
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

    /// Takes over what a previous guidance process was flying, once, when this one starts (a
    /// restart after a crash or a swap): `verdict` is safety's latest (it carries the phase and
    /// law of the last setpoint it saw). From Idle, without `autostart`, when safety holds
    /// because guidance went silent (not an abort, not with another guidance publishing) and
    /// both vehicles fly in OFFBOARD:
    /// - the previous guidance was in Landing, Hold or Touchdown: the landing resumes with its
    ///   law (this guidance's `law` if it has not that one) from the measured `z_r`, `dz_r`
    ///   (eqs. 20-21, as an autostart), held until safety's verdict is Safe again (it is once
    ///   this guidance's setpoints flow and nothing else is wrong);
    /// - it was in Positioning or Ready: positioning starts again (a Land then comes from the
    ///   operator, as before the crash);
    /// - anything else: Idle, and why ([`NoTakeOver`]).
    ///
    /// Call it after at least one tick has fed a frame and the vehicles' status, before the first
    /// setpoint is published (safety's verdict still describes the previous guidance then).
    pub fn take_over(&mut self, verdict: Option<&Verdict>, tick: u64) -> TakeOver {
        match self.take_over_inner(verdict, tick) {
            Ok(t) => t,
            Err(e) => TakeOver::Idle(e),
        }
    }

    fn take_over_inner(
        &mut self,
        verdict: Option<&Verdict>,
        tick: u64,
    ) -> Result<TakeOver, NoTakeOver> {
        if self.cfg.autostart {
            return Err(NoTakeOver::Autostart);
        }
        if self.phase != Phase::Idle {
            return Err(NoTakeOver::NotIdle(self.phase));
        }
        let v = verdict.ok_or(NoTakeOver::NoVerdict)?;
        if v.setpoint_age_ns == u64::MAX {
            return Err(NoTakeOver::NoSetpointSeen);
        }
        let state = SafetyState::try_from(v.state).map_err(NoTakeOver::BadVerdict)?;
        let was = Phase::try_from(v.guidance_phase).map_err(NoTakeOver::BadVerdict)?;
        if state == SafetyState::Abort {
            return Err(NoTakeOver::Aborted);
        }
        if v.reasons & perch_ipc::reason::GUIDANCE_SILENT == 0 {
            return Err(NoTakeOver::GuidanceNotSilent);
        }
        if !matches!(
            was,
            Phase::Positioning | Phase::Ready | Phase::Landing | Phase::Hold | Phase::Touchdown
        ) {
            return Err(NoTakeOver::NothingToTakeOver(was));
        }
        if !(self.flying(BODY_TARGET) && self.flying(BODY_FOLLOWER)) {
            return Err(NoTakeOver::NotFlying);
        }
        let (z_r, dz_r) = self.measured_filtered().ok_or(NoTakeOver::NoFrame)?;
        self.safety = state;
        if matches!(was, Phase::Positioning | Phase::Ready) {
            // (positioning climbs beside the target: the follower may be below it)
            self.start_requested = true;
            return Ok(TakeOver::Positioning);
        }
        if !(z_r >= TAKE_OVER_Z_R_MIN) {
            return Err(NoTakeOver::BelowTarget(z_r));
        }
        let (law, l) = match WireLaw::try_from(v.guidance_law)
            .ok()
            .map(|w| (w, self.cfg.law_for(w)))
        {
            Some(x) => x,
            None => (self.law.kind(), self.law),
        };
        self.begin_landing(l, self.cfg.landing_type_mask(law), z_r, dz_r, tick);
        Ok(TakeOver::Landing { law, z_r, dz_r })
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

    fn begin_landing(&mut self, l: AnyLaw, mask: u16, z_r: f64, dz_r: f64, tick: u64) {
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

    /// The measured gap `(z_r, dz_r)` of the last frame (gear to platform, see
    /// [`GuidanceConfig::contact_offset`]), when both bodies are tracked.
    pub fn measured(&self) -> Option<(f64, f64)> {
        let f = self.frame.as_ref()?;
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if !(t.is_valid() && fo.is_valid()) {
            return None;
        }
        Some((
            t.position[2] - fo.position[2] - self.cfg.contact_offset(),
            t.velocity[2] - fo.velocity[2],
        ))
    }

    /// The measured gap `(z_r, dz_r)` a landing starts from (eqs. 20-21): `z_r` between the
    /// follower's measured position and the carrier's estimate with `reference_target =
    /// "measured"` (so the set-point starts where the follower is), the measured gap with
    /// `"setpoint"`; `dz_r` from the filtered velocities (the raw ones without them), when both
    /// bodies are tracked.
    pub fn measured_filtered(&self) -> Option<(f64, f64)> {
        let (raw_z, raw_dz) = self.measured()?;
        let (fp, _) = self.measured_pos(BODY_FOLLOWER)?;
        let z_r = match self.cfg.reference_target {
            ReferenceTarget::Measured => self.ref_d() - self.cfg.contact_offset() - fp[2],
            ReferenceTarget::Setpoint => raw_z,
        };
        Some((z_r, self.filtered_dz_r().unwrap_or(raw_dz)))
    }

    /// `dz_r` from the filtered velocities of both bodies, when both are tracked.
    fn filtered_dz_r(&self) -> Option<f64> {
        match self.vel_filtered {
            [Some(t), Some(f)] => Some(t[2] - f[2]),
            _ => None,
        }
    }

    fn accept(&mut self, f: &MocapFrame) {
        if !f.bodies.iter().all(|b| b.is_finite()) {
            self.counters.frames_rejected += 1;
            if self.counters.frames_rejected.is_power_of_two() {
                tracing::warn!(
                    seq = f.seq,
                    "frame with NaN or infinite numbers rejected ({} so far)",
                    self.counters.frames_rejected
                );
            }
            return;
        }
        self.counters.frames += 1;
        self.frame = Some(*f);
        self.new_frame = true;
        let kv = self.dt / (self.cfg.target_filter_s + self.dt);
        for (i, b) in f.bodies.iter().enumerate() {
            if b.is_valid() && norm(b.velocity) > PLAUSIBLE_SPEED_MPS {
                // a pose that jumped (a tracker that froze then caught up, a mislabelled body):
                // its finite difference is no velocity; the filter keeps what it had
                self.counters.velocities_rejected += 1;
                continue;
            }
            self.vel_filtered[i] = if b.is_valid() {
                Some(match self.vel_filtered[i] {
                    None => b.velocity,
                    Some(v) => [
                        v[0] + kv * (b.velocity[0] - v[0]),
                        v[1] + kv * (b.velocity[1] - v[1]),
                        v[2] + kv * (b.velocity[2] - v[2]),
                    ],
                })
            } else {
                None
            };
        }
        let t = &f.bodies[BODY_TARGET];
        if t.is_valid() {
            self.target_ne = Some([t.position[0], t.position[1]]);
            let k = self.dt / (self.cfg.target_filter_s + self.dt);
            self.target_filtered = Some(match self.target_filtered {
                None => t.position,
                Some(p) => [
                    p[0] + k * (t.position[0] - p[0]),
                    p[1] + k * (t.position[1] - p[1]),
                    p[2] + k * (t.position[2] - p[2]),
                ],
            });
        }
    }

    fn measured_pos(&self, i: usize) -> Option<([f64; 3], [f64; 3])> {
        let b = &self.frame.as_ref()?.bodies[i];
        b.is_valid().then_some((b.position, b.velocity))
    }

    /// The carrier's estimated position with `reference_target = "measured"`: the low-pass
    /// filtered measured position plus the filter's lag, `target_filter_s` times the filtered
    /// velocity (a first-order filter of a body moving at a steady speed lags it by exactly
    /// that), so the estimate follows a swaying carrier without the filter's delay.
    fn target_estimate(&self) -> Option<[f64; 3]> {
        let p = self.target_filtered?;
        let v = self.target_velocity();
        let tau = self.cfg.target_filter_s;
        Some([p[0] + tau * v[0], p[1] + tau * v[1], p[2] + tau * v[2]])
    }

    /// The carrier's filtered velocity, the chase's feed-forward (zero with
    /// `reference_target = "setpoint"`, where the target is taken to hover as eqs. 22-24).
    fn target_velocity(&self) -> [f64; 3] {
        match self.cfg.reference_target {
            ReferenceTarget::Measured => {
                let v = self.vel_filtered[BODY_TARGET].unwrap_or([0.0; 3]);
                let n = norm(v);
                if n > CHASE_MAX_MPS {
                    let k = CHASE_MAX_MPS / n;
                    [v[0] * k, v[1] * k, v[2] * k]
                } else {
                    v
                }
            }
            ReferenceTarget::Setpoint => [0.0; 3],
        }
    }

    /// The reference N, E of the follower (eqs. 25-26): the carrier's estimated N, E
    /// ([`Self::target_estimate`]) with `reference_target = "measured"`, its raw measured N, E
    /// with `"setpoint"`.
    fn ref_ne(&self) -> [f64; 2] {
        let hover = self.cfg.target_hover_ned;
        match (
            self.cfg.reference_target,
            self.target_estimate(),
            self.target_ne,
        ) {
            (ReferenceTarget::Measured, Some(p), _) => [p[0], p[1]],
            (ReferenceTarget::Setpoint, _, Some(ne)) => ne,
            _ => [hover[0], hover[1]],
        }
    }

    /// The reference D of eq. 19: the carrier's estimated D or its set-point `D_t^o`.
    fn ref_d(&self) -> f64 {
        match (self.cfg.reference_target, self.target_estimate()) {
            (ReferenceTarget::Measured, Some(p)) => p[2],
            _ => self.cfg.target_hover_ned[2],
        }
    }

    fn follower_start_goal(&self) -> [f64; 3] {
        let [n, e] = self.ref_ne();
        let d = self.ref_d() - self.cfg.contact_offset() - self.cfg.positioning.z0_m;
        [n, e, d]
    }

    fn enter_idle(&mut self) {
        self.phase = Phase::Idle;
        self.start_requested = false;
        self.pending_land = None;
        self.operator_hold = false;
        self.ramps = None;
    }

    fn enter_abort(&mut self, by: &str) {
        if self.phase == Phase::Abort {
            return;
        }
        tracing::warn!("abort by {by} in phase {}: climbing away", self.phase);
        // the ramps start from the set-points being sent (continuity)
        let ramps = self.current_ramps();
        self.ramps = ramps;
        self.phase = Phase::Abort;
        self.start_requested = false;
        self.pending_land = None;
        self.operator_hold = false;
    }

    /// The set-points being sent, as ramp states.
    fn current_ramps(&self) -> Option<[Ramp; 2]> {
        match self.phase {
            Phase::Landing | Phase::Hold | Phase::Touchdown => {
                let (p, v, a) = self.follower_landing(true);
                Some([Ramp::at(self.cfg.target_hover_ned), Ramp { p, v, a }])
            }
            _ => self.ramps,
        }
    }

    /// The follower's landing set-point (eq. 19): position, velocity and acceleration. The
    /// chase: N, E are the carrier's (eqs. 25-26) and the carrier's filtered velocity is added
    /// to the feed-forward (eq. 6 with a carrier that moves: `dD_f^o = dD_t - dz_r^o`), so with
    /// type_mask 2048 the follower keeps over a swaying carrier instead of lagging it.
    ///
    /// With `lead`, the set-point sent: with feed-forward its reference is
    /// [`Self::led_reference`]; without, the reference itself (the tracking error is measured
    /// against the reference).
    fn follower_landing(&self, lead: bool) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let [n, e] = self.ref_ne();
        let vt = self.target_velocity();
        let s = &self.state;
        let d = self.ref_d() - self.cfg.contact_offset();
        // the ground-effect feed-forward near the deck (0 unless configured)
        let ge = match self.measured() {
            Some((gap, _)) if self.mask == MASK_FEED_FORWARD => {
                self.cfg.terminal.ground_effect_ff(gap)
            }
            _ => 0.0,
        };
        match (self.phase, self.terminal) {
            // the press, with the ground effect still fed forward: a contact detected a few
            // millimetres up (a platform-height error) must not float back up in the cushion
            (Phase::Touchdown, _) => ([n, e, d + self.press_now], [0.0; 3], [0.0, 0.0, ge]),
            (_, Some(t)) => (
                [n, e, d + t.depth],
                [vt[0], vt[1], vt[2] + t.speed],
                [0.0, 0.0, t.acc + ge],
            ),
            // (0.0 - x, not -x: a zero stays +0.0)
            _ => {
                let s = if lead { self.led_reference() } else { *s };
                (
                    [n, e, d - s.z_r],
                    [vt[0], vt[1], vt[2] - s.dz_r],
                    [0.0, 0.0, 0.0 - s.u + ge],
                )
            }
        }
    }

    /// The wake's modelled push on the carrier's platform now, N, from the measured geometry
    /// and the follower's lift: its weight plus the law's relative acceleration while the law
    /// flies (the braking lifts harder), its weight otherwise (the terminal phase, the press;
    /// adding the ground-effect feed-forward's share as well did worse in `perch trials`). None
    /// without a tracked pair.
    fn wake_push_n(&self) -> Option<f64> {
        let f = self.frame.as_ref()?;
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if !(t.is_valid() && fo.is_valid()) {
            return None;
        }
        let gap = t.position[2] - fo.position[2] - self.cfg.contact_offset();
        let offset = (t.position[0] - fo.position[0]).hypot(t.position[1] - fo.position[1]);
        let lift = match self.phase {
            Phase::Landing if self.terminal.is_none() => self.state.u,
            _ => 0.0,
        };
        Some(self.cfg.wake.push_n(gap, offset, lift))
    }

    /// The carrier's acceleration feed-forward, NED (upward is negative), against the wake's
    /// push ([`crate::WakeConfig`]; 0 when off, without a tracked pair, or unless both vehicles
    /// fly).
    fn carrier_accel(&self) -> [f64; 3] {
        // only while the carrier flies with the follower over it, flying or landed on it (a
        // carrier on the floor, about to take off, gets none; a disarmed follower's weight is
        // on the platform as its wake was)
        let follower =
            self.flying(BODY_FOLLOWER) || matches!(self.phase, Phase::Touchdown | Phase::Landed);
        if !(self.flying(BODY_TARGET) && follower) {
            return [0.0; 3];
        }
        let a = self
            .wake_push_n()
            .map_or(0.0, |push| self.cfg.wake.carrier_accel(push));
        [0.0, 0.0, 0.0 - a]
    }

    /// The carrier's type_mask in a landing flown with `mask`: with the wake feed-forward on,
    /// 2048 (its velocity feed-forward is 0, so for a hovering carrier that is the position
    /// set-point of eqs. 22-24 plus the acceleration), `mask` otherwise.
    fn carrier_mask(&self, mask: u16) -> u16 {
        if self.cfg.wake.gain > 0.0 {
            MASK_FEED_FORWARD
        } else {
            mask
        }
    }

    /// The reference `setpoint_lead_ms` ahead (GuidanceConfig::setpoint_lead_ms): integrated on
    /// from the current state by the law (by its hold while held), never past its touchdown,
    /// with feed-forward only (position only, PX4 lags by a second: a lead of tens of ms is
    /// nothing there, and the paper's laws fly as derived).
    fn led_reference(&self) -> RefState {
        let mut s = self.state;
        if self.mask != MASK_FEED_FORWARD {
            return s;
        }
        let held = self.held();
        for _ in 0..self.lead_steps {
            if s.landed {
                break;
            }
            if held {
                self.law.hold(&mut s, self.dt);
            } else {
                self.law.step(&mut s, self.dt);
            }
        }
        s
    }

    fn held(&self) -> bool {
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
        let steps = 1 + tick.skipped;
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
                    self.ramps = Some([Ramp::at(self.cfg.target_hover_ned), Ramp::at(p)]);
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
    fn maybe_position(&mut self) {
        if !(self.start_requested && self.flying(BODY_TARGET) && self.flying(BODY_FOLLOWER)) {
            return;
        }
        let Some(r) = self.current_ramps() else {
            return; // no frame yet to start from
        };
        self.ramps = Some(r);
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

    fn step_abort(&mut self, steps: u64) {
        let p = self.cfg.positioning;
        let [n, e] = self.ref_ne();
        let goal = [
            n,
            e,
            self.ref_d() - self.cfg.contact_offset() - self.cfg.abort_separation_m,
        ];
        let hover = self.cfg.target_hover_ned;
        if let Some(r) = self.ramps.as_mut() {
            for _ in 0..steps {
                r[BODY_TARGET].step(
                    hover,
                    p.horizontal_speed,
                    p.climb_speed,
                    p.accel,
                    self.dt,
                    false,
                );
                r[BODY_FOLLOWER].step(
                    goal,
                    p.horizontal_speed,
                    p.climb_speed,
                    p.accel,
                    self.dt,
                    false,
                );
            }
        }
    }

    fn step_positioning(&mut self, steps: u64, tick: u64) {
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
            r[BODY_TARGET].step(
                hover,
                p.horizontal_speed,
                p.climb_speed,
                p.accel,
                self.dt,
                held,
            );
            r[BODY_FOLLOWER].step(
                goal,
                p.horizontal_speed,
                p.climb_speed,
                p.accel,
                self.dt,
                held,
            );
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

    fn step_landing(&mut self, steps: u64, tick: u64) {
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
    /// procs/safety/tests/campaign.rs: a jerk-limited stop from 0.8 m/s runs 0.27 m on, so resuming from it stepped the follower's set-point 0.37 m down
    /// toward the platform while it was still off-centre). Without a tracked pair it resumes
    /// from the reference.
    fn resume_from_measured(&mut self) {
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
    fn maybe_enter_terminal(&mut self, tick: u64) {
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

    fn touch_down(&mut self, tick: u64, from_landed_state: bool) {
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

    fn setpoint(&self, tick: &Tick) -> Setpoint {
        let mut sp = Setpoint {
            tick: tick.index,
            tick_ns: tick.deadline_ns,
            phase: self.phase as u8,
            law: self.law.kind() as u8,
            ..Default::default()
        };
        if let Some(f) = &self.frame {
            sp.frame_seq = f.seq;
            sp.frame_capture_ns = f.capture_ns;
        }
        let common = VehicleSetpoint {
            yaw: self.cfg.yaw_rad,
            valid: 1,
            ..Default::default()
        };
        match self.phase {
            Phase::Landing | Phase::Hold | Phase::Touchdown => {
                if self.target_ne.is_none() {
                    return sp;
                }
                let mask = self.mask;
                // eqs. 22-24: the target holds its hover set-point
                sp.vehicles[BODY_TARGET] = VehicleSetpoint {
                    position: self.cfg.target_hover_ned,
                    accel: self.carrier_accel(),
                    type_mask: self.carrier_mask(mask),
                    ..common
                };
                // eqs. 25-26 and 19, feed-forward dD_f^o = -dz_r^o, ddD_f^o = -u (eq. 6)
                let (mut position, velocity, accel) = self.follower_landing(true);
                // the chase's lead on the measured offset while landing
                // (GuidanceConfig::chase_gain)
                if let (Phase::Landing, Some((fp, _))) =
                    (self.phase, self.measured_pos(BODY_FOLLOWER))
                {
                    let k = self.cfg.chase_gain;
                    position[0] += k * (position[0] - fp[0]);
                    position[1] += k * (position[1] - fp[1]);
                }
                sp.vehicles[BODY_FOLLOWER] = VehicleSetpoint {
                    position,
                    velocity,
                    accel,
                    type_mask: mask,
                    ..common
                };
                let s = &self.state;
                sp.reference = match (self.phase, self.terminal) {
                    // the terminal phase's set-point, as a gap (never below 0: z_r^o < 0 is
                    // eq. 2 violated; below the deck it is the press, as in touchdown)
                    (Phase::Landing | Phase::Hold, Some(t)) => Reference {
                        z_r: (0.0 - t.depth).max(0.0),
                        dz_r: 0.0 - t.speed,
                        u: 0.0 - t.acc,
                        jerk: 0.0,
                    },
                    _ => Reference {
                        z_r: s.z_r,
                        dz_r: s.dz_r,
                        u: s.u,
                        jerk: s.jerk,
                    },
                };
            }
            _ => {
                let Some(r) = self.ramps else {
                    return sp; // idle without a frame: nothing valid to send
                };
                for (i, ramp) in r.iter().enumerate() {
                    sp.vehicles[i] = VehicleSetpoint {
                        position: ramp.p,
                        velocity: ramp.v,
                        accel: ramp.a,
                        type_mask: MASK_FEED_FORWARD,
                        ..common
                    };
                }
                let wake = self.carrier_accel();
                let a = &mut sp.vehicles[BODY_TARGET].accel;
                a[2] += wake[2];
                // the follower set-point's gap above the platform (clamped at 0: safety reads
                // z_r^o < 0 as eq. 2 violated)
                let f = &r[BODY_FOLLOWER];
                sp.reference = Reference {
                    z_r: (self.ref_d() - self.cfg.contact_offset() - f.p[2]).max(0.0),
                    dz_r: 0.0 - f.v[2],
                    u: 0.0 - f.a[2],
                    jerk: 0.0,
                };
            }
        }
        sp
    }
}
