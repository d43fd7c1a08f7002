//! The guidance state machine: frames and verdicts in, setpoints out. Pure and deterministic:
//! no clock, no I/O; the same frames, verdicts and ticks give bit-identical setpoints.

use crate::config::GuidanceConfig;
use crate::laws::{AnyLaw, Law, RefState};
use perch_common::Tick;
use perch_ipc::{
    BadWireValue, Law as WireLaw, MocapFrame, Phase, Reference, SafetyState, Setpoint,
    VehicleSetpoint, Verdict, BODY_FOLLOWER, BODY_TARGET,
};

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
}

/// Why a landing did not start.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LandRefused {
    /// No frame with both bodies tracked yet.
    #[error("no mocap frame with both bodies tracked yet")]
    NoFrame,
    /// A landing already runs or has touched down.
    #[error("a landing is already in phase {0}")]
    Busy(Phase),
    /// The follower is not above the target.
    #[error("the follower is {0:.3} m above the target: it must be above it (paper eq. 2)")]
    BelowTarget(f64),
    /// This build does not fly that law.
    #[error("the law {0} is not implemented by this guidance build")]
    LawUnavailable(WireLaw),
}

/// The guidance of one landing: see the crate docs for the phases.
#[derive(Debug, Clone)]
pub struct Guidance {
    cfg: GuidanceConfig,
    law: AnyLaw,
    dt: f64,
    phase: Phase,
    state: RefState,
    frame: Option<MocapFrame>,
    target_ne: Option<[f64; 2]>,
    safety: SafetyState,
    start_tick: Option<u64>,
    touchdown_tick: Option<u64>,
    counters: GuidanceCounters,
}

impl Guidance {
    /// A guidance in phase Idle. The config must have passed [`GuidanceConfig::validate`]; a law
    /// this build does not fly falls back to bang-zero-bang (validation refuses it first).
    pub fn new(cfg: &GuidanceConfig) -> Self {
        let law = cfg
            .law_for(cfg.law)
            .unwrap_or(AnyLaw::BangZeroBang(cfg.bang_zero_bang_law()));
        Self {
            cfg: cfg.clone(),
            law,
            dt: cfg.dt(),
            phase: Phase::Idle,
            state: RefState::initial(0.0, 0.0),
            frame: None,
            target_ne: None,
            safety: SafetyState::Safe,
            start_tick: None,
            touchdown_tick: None,
            counters: GuidanceCounters::default(),
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }
    /// The reference state `(z_r^o, dz_r^o, u)`.
    pub fn reference(&self) -> &RefState {
        &self.state
    }
    /// The law flown (or to be flown).
    pub fn law(&self) -> &AnyLaw {
        &self.law
    }
    /// The last safety state seen (Safe until a verdict arrives).
    pub fn safety(&self) -> SafetyState {
        self.safety
    }
    /// The counters.
    pub fn counters(&self) -> GuidanceCounters {
        self.counters
    }
    /// `t_l - t_0` of the reference (Table 2), seconds, once it touched down (hold time included).
    pub fn landing_time_s(&self) -> Option<f64> {
        match (self.start_tick, self.touchdown_tick) {
            (Some(s), Some(t)) => Some((t - s) as f64 * self.dt),
            _ => None,
        }
    }

    /// Takes safety's verdict into account from the next tick on. A Hold brings the reference to
    /// rest and holds it; Safe resumes the law from there; Abort does the same as Hold but is
    /// latched (phase Abort until a new landing is requested).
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

    /// Starts a landing with `law` from the last frame (eqs. 20-21), as an operator's Land.
    /// Allowed from Idle and after an Abort.
    pub fn request_land(&mut self, law: WireLaw, tick: u64) -> Result<(), LandRefused> {
        if !matches!(self.phase, Phase::Idle | Phase::Abort) {
            return Err(LandRefused::Busy(self.phase));
        }
        let l = self
            .cfg
            .law_for(law)
            .ok_or(LandRefused::LawUnavailable(law))?;
        let (z_r, dz_r) = self.measured().ok_or(LandRefused::NoFrame)?;
        if z_r.is_nan() || z_r < 0.0 {
            self.counters.starts_refused += 1;
            return Err(LandRefused::BelowTarget(z_r));
        }
        self.law = l;
        self.state = RefState::initial(z_r, dz_r);
        self.start_tick = Some(tick);
        self.touchdown_tick = None;
        self.phase = Phase::Landing;
        if self.state.landed {
            self.touch_down(tick);
        }
        Ok(())
    }

    /// The measured `(z_r, dz_r)` of the last frame, when both bodies are tracked.
    pub fn measured(&self) -> Option<(f64, f64)> {
        let f = self.frame.as_ref()?;
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if !(t.is_valid() && fo.is_valid()) {
            return None;
        }
        Some((
            t.position[2] - fo.position[2],
            t.velocity[2] - fo.velocity[2],
        ))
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
        let t = &f.bodies[BODY_TARGET];
        if t.is_valid() {
            self.target_ne = Some([t.position[0], t.position[1]]);
        }
    }

    fn touch_down(&mut self, tick: u64) {
        self.phase = Phase::Touchdown;
        self.touchdown_tick = Some(tick);
        tracing::info!(
            law = %self.law.kind(),
            "touchdown of the reference: t_l - t_0 = {:.2} s, dz_r^o(t_l) = {:.4} m/s",
            self.landing_time_s().unwrap_or(0.0),
            self.state.touchdown_dz_r
        );
    }

    /// One tick of the 100 Hz loop: `frame` is the frame newly received since the last tick
    /// (`None`: keep the last one). Integrates the reference with the fixed dt (one step per
    /// period, skipped ticks included) and returns the setpoint on every `setpoint_every`-th tick
    /// of the grid (`seq` and `publish_ns` are left 0 for the publisher).
    pub fn tick(&mut self, frame: Option<&MocapFrame>, tick: &Tick) -> Option<Setpoint> {
        if let Some(f) = frame {
            self.accept(f);
        }
        let bounds = self.law.bounds();
        let steps = 1 + tick.skipped;
        match self.phase {
            Phase::Idle if self.cfg.autostart && self.measured().is_some() => {
                if let Err(e) = self.request_land(self.cfg.law, tick.index) {
                    if self.counters.starts_refused.is_power_of_two() {
                        tracing::warn!("landing not started: {e}");
                    }
                }
            }
            Phase::Landing | Phase::Hold | Phase::Abort => {
                self.phase = match (self.phase, self.safety) {
                    (Phase::Abort, _) | (_, SafetyState::Abort) => Phase::Abort,
                    (_, SafetyState::Hold) => Phase::Hold,
                    (_, SafetyState::Safe) => Phase::Landing,
                };
                for _ in 0..steps {
                    if self.phase == Phase::Landing {
                        self.law.step(&mut self.state, self.dt);
                    } else {
                        self.counters.hold_ticks += 1;
                        self.state.step_hold(&bounds, self.dt);
                    }
                    if self.state.landed {
                        self.touch_down(tick.index);
                        break;
                    }
                }
            }
            _ => {}
        }
        if !tick.index.is_multiple_of(self.cfg.setpoint_every) {
            return None;
        }
        Some(self.setpoint(tick))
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
        let ne = match (self.phase, self.target_ne) {
            (Phase::Idle, _) | (_, None) => return sp,
            (_, Some(ne)) => ne,
        };
        let s = &self.state;
        let [n_t, e_t, d_t] = self.cfg.target_hover_ned;
        let common = VehicleSetpoint {
            yaw: self.cfg.yaw_rad,
            type_mask: self.cfg.type_mask,
            valid: 1,
            ..Default::default()
        };
        // eqs. 22-24: the target holds its hover set-point
        sp.vehicles[BODY_TARGET] = VehicleSetpoint {
            position: [n_t, e_t, d_t],
            ..common
        };
        // eqs. 25-26: the follower's horizontal set-point is the target's measured N, E;
        // eq. 19: D_f^o = D_t^o - z_r^o; feed-forward dD_f^o = -dz_r^o, ddD_f^o = -u (eq. 6)
        sp.vehicles[BODY_FOLLOWER] = VehicleSetpoint {
            position: [ne[0], ne[1], d_t - s.z_r],
            // (0.0 - x, not -x: a zero stays +0.0)
            velocity: [0.0, 0.0, 0.0 - s.dz_r],
            accel: [0.0, 0.0, 0.0 - s.u],
            ..common
        };
        sp.reference = Reference {
            z_r: s.z_r,
            dz_r: s.dz_r,
            u: s.u,
            jerk: 0.0,
        };
        sp
    }
}
