//! # perch-flight: whole landings in the simulated arena as a library
//!
//! [`Flight`] flies the pipeline's libraries against [`perch_arena::Arena`] far faster than real
//! time, with no processes and no sockets: the arena (physics at 1 kHz, PX4-like autopilots,
//! mocap at its rate) stands for the vehicles and Motive; [`perch_guidance::Guidance`] ticks
//! every 10 ms of simulated time with the newest frame; optionally
//! [`perch_safety::Supervisor`] gates every setpoint exactly as the safety process does (only
//! the command it approves reaches the vehicles, and it makes its own holds and aborts when
//! guidance is silent); this crate stands for the rest:
//! - **mocap**: each arena sample becomes a [`MocapFrame`] (NED as the arena's samples are;
//!   velocities by finite difference of consecutive tracked frames, as the mocap process
//!   does), after the [`MocapFault`] in force (dropout, a body untracked, NaN, frozen values);
//! - **the link**: the command goes out as SET_POSITION_TARGET_LOCAL_NED to each valid vehicle;
//!   every published frame is forwarded as vision [`VISION_LATENCY_NS`] later, for the bodies
//!   tracked and finite (the link's rule), so a mocap fault reaches PX4's estimator as it would
//!   in the lab; OFFBOARD and arming after 1 s of setpoints (retried every 0.5 s if refused);
//!   the follower's disarm at touchdown, retried every 0.5 s; the [`VehicleStatus`] it
//!   publishes (link_ok from the last heartbeat, [`HEARTBEAT_TIMEOUT_NS`]; FlightState
//!   LeftOffboard when an armed vehicle in flight is no longer in OFFBOARD). A cut link
//!   ([`Flight::link_cut`]) delivers no command and no vision and hears no heartbeat;
//! - **the operator**: [`Flight::op`] (to guidance, and to safety when gated, as both
//!   processes subscribe to the operator topic).
//!
//! [`trials`]: many seeded landings per law, measured as distributions (`perch trials`).
//!
//! Every command that reached the vehicles is recorded with the arena's truth at that instant
//! ([`Flight::take_sent`]), for checks independent of safety's own measurements.
//!
//! The tests that fly the arena live in this crate's `tests/`: `landing.rs` (touchdown and
//! the terminal phase), `arena_landing.rs` (each law ungated, a hold, an abort), `campaign.rs`
//! (the randomized campaign of faults, gated by safety; `PERCH_LONG=1` flies 120 landings) and
//! `trials.rs`.
//!
//! ## Decisions
//! - Launch-file values ([`guidance_config`]): contact geometry from the arena's presets
//!   (`contact_z_r` = 0.17 m), press 0.4 m at 0.15 m/s, contact tolerance 0.015 m; safety's
//!   `contact_z_r_m` the same ([`safety_config`]), the rest safety's defaults.
//! - Safety is evaluated on every 10 ms tick (the process evaluates on each setpoint, every
//!   20 ms while guidance is silent): the library's reaction times are quantised to 10 ms.
//! - The heartbeat timeout is pipeline.toml's `heartbeat_timeout_ms` (3 s).
//! - Nothing here asserts: every wait returns a [`FlightError`] saying what was awaited and the
//!   state at the budget, so the tests decide.

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavResult, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use perch_arena::{
    main_mode, Arena, ArenaConfig, ArenaConfigError, MocapBody, MocapSample, Px4Mavlink,
};
use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, LandRefused, ReferenceTarget, TakeOver};
use perch_ipc::{
    ArenaTruth, BodyPose, Command, FlightState, Law as WireLaw, MocapFrame, OperatorOp,
    OperatorRequest, Phase, Setpoint, VehicleSetpoint, VehicleStatus, Verdict, BODY_FOLLOWER,
    BODY_TARGET, VEHICLES,
};
use perch_safety::{Decision, InvalidValue, SafetyConfig, Supervisor};
use std::collections::VecDeque;

pub mod trials;

/// Guidance period, ns (10 ms).
pub const PERIOD_NS: u64 = 10_000_000;
/// The link's vision latency (mocap mid-exposure to PX4), ns.
pub const VISION_LATENCY_NS: u64 = 5_000_000;
/// The link's heartbeat timeout (pipeline.toml `heartbeat_timeout_ms`), ns.
pub const HEARTBEAT_TIMEOUT_NS: u64 = 3_000_000_000;
/// Simulated-time budget of each wait, s.
pub const BUDGET_S: f64 = 120.0;

/// Guidance's launch-file values for the arena's presets (`contact_z_r` from the arena).
pub fn guidance_config(contact_z_r: f64) -> GuidanceConfig {
    let mut c = GuidanceConfig {
        autostart: false,
        platform_height_m: 0.12,
        gear_offset_m: contact_z_r - 0.12,
        reference_target: ReferenceTarget::Measured,
        ..Default::default()
    };
    c.touchdown.press_m = 0.4;
    c.touchdown.press_rate_mps = 0.15;
    c.touchdown.contact_tolerance_m = 0.01;
    c.touchdown.contact_frames = 10;
    c.touchdown.contact_still_mps = 0.04;
    c.terminal.ground_effect_rotor_radius_m = perch_arena::ANT_R.rotor_radius_m;
    c.terminal.ground_effect_rotor_above_gear_m = perch_arena::ANT_R.gear_below_m;
    c.wake = perch_guidance::WakeConfig {
        gain: 1.0,
        follower_mass_kg: perch_arena::ANT_R.mass_kg,
        carrier_mass_kg: perch_arena::CARRIER_1.mass_kg,
        rotor_disc_radius_m: perch_arena::ANT_R.rotor_radius_m
            * f64::from(perch_arena::ANT_R.rotors).sqrt(),
        rotor_above_gear_m: perch_arena::ANT_R.gear_below_m,
        spread_deg: 12.0,
        platform_half_m: perch_arena::CARRIER_1.platform_half_m,
    };
    c.chase_gain = 1.0;
    c.setpoint_lead_ms = 50;
    c.damping.follower_per_s = 4.0;
    c.damping.carrier_per_s = 4.0;
    c.damping.filter_s = 0.02;
    c
}

/// Safety's defaults with the arena's contact geometry: the gap at contact, and the cone's
/// floor near contact from CARRIER-1's platform and ANT-R's gear (as pipeline.toml).
pub fn safety_config(contact_z_r: f64) -> SafetyConfig {
    SafetyConfig {
        contact_z_r_m: contact_z_r,
        platform_half_m: perch_arena::CARRIER_1.platform_half_m,
        gear_half_m: perch_arena::ANT_R.gear_half_m,
        ..Default::default()
    }
}

/// What went wrong in a flight.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The arena's configuration was refused.
    #[error("arena: {0}")]
    Arena(#[from] ArenaConfigError),
    /// Guidance's configuration was refused.
    #[error("guidance configuration: {0}")]
    Guidance(String),
    /// Safety's configuration was refused.
    #[error("safety configuration: {0}")]
    Safety(#[from] InvalidValue),
    /// Guidance refused an operator request.
    #[error("guidance refused {op} {law}: {cause}")]
    Refused {
        /// The request.
        op: OperatorOp,
        /// Its law.
        law: WireLaw,
        /// Why.
        cause: LandRefused,
    },
    /// A wait ran out of simulated time.
    #[error("{what}: not within {budget_s} s of simulated time ({state})")]
    Timeout {
        /// What was awaited.
        what: String,
        /// The budget, s.
        budget_s: f64,
        /// Time, phases, safety state and truth at the end.
        state: String,
    },
}

/// A fault on the mocap stream (Motive to the ground station), in force until changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum MocapFault {
    /// Frames as Motive made them.
    #[default]
    None,
    /// No frame at all reaches the ground station (nor the vehicles as vision).
    Dropout,
    /// Body `i` is not tracked (valid = 0, as Motive flags a lost rigid body).
    TrackingLost(usize),
    /// Body `i`'s position is NaN.
    NaN(usize),
    /// Every frame repeats the values of the last frame before the fault (new frame numbers and
    /// times, as a hung tracker would stream).
    Frozen,
}

/// The delays of the stand-ins for Motive and the vehicles' link ([`Flight::latency`]); all 0
/// by default (frames reach guidance as they are captured, commands the vehicles at their tick,
/// vision [`VISION_LATENCY_NS`] after capture).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Latency {
    /// Capture to the frame in guidance's and safety's hands (Motive's processing and the LAN),
    /// ns; vision leaves the ground station that much later too.
    pub mocap_ns: u64,
    /// The ground station to the vehicles (the radio or Wi-Fi link), each command and vision
    /// message, ns.
    pub link_ns: u64,
    /// A further delay drawn per message, uniform in 0..link_jitter_ns (messages stay in order,
    /// as PX4 keeps only the newest), ns.
    pub link_jitter_ns: u64,
    /// The seed of the jitter's draws.
    pub seed: u64,
}

impl Latency {
    /// The link's delay of message `n`, ns.
    fn link_delay_ns(&self, n: u64) -> u64 {
        if self.link_jitter_ns == 0 {
            return self.link_ns;
        }
        self.link_ns + crate::trials::run_seed(self.seed, n) % self.link_jitter_ns
    }
}

/// One command that reached the vehicles, with the arena's truth when it did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    /// Simulated time, ns.
    pub t_ns: u64,
    /// The command (for an ungated flight: the guidance setpoint as a Guidance command).
    pub command: Command,
    /// The truth at that instant.
    pub truth: ArenaTruth,
}

/// A landing flown through the arena (see the crate docs).
#[derive(Debug)]
pub struct Flight {
    /// The arena.
    pub arena: Arena,
    /// Guidance.
    pub g: Guidance,
    /// The safety gate (None: guidance's setpoints go out as they are).
    pub safety: Option<Supervisor>,
    /// The fault on the mocap stream in force.
    pub mocap_fault: MocapFault,
    /// The link is cut: no command and no vision delivered, no heartbeat heard.
    pub link_cut: bool,
    /// Guidance is stopped: no tick, no setpoint.
    pub guidance_stopped: bool,
    /// The delays of mocap and the link (none by default).
    pub latency: Latency,
    /// What the last restarted guidance took over ([`Flight::restart_guidance`]).
    pub take_over: Option<TakeOver>,
    /// A restarted guidance decides at its first tick (it publishes nothing then).
    deciding: bool,
    /// Commands delivered to the vehicles (setpoint messages, one per vehicle).
    pub sent: u64,
    /// Setpoint messages the arena's autopilots refused.
    pub refused: u64,
    /// OFFBOARD or arming refused (retried every 0.5 s).
    pub arm_refusals: u64,
    /// The follower's disarm at touchdown refused (PX4 refuses until its land detector says
    /// landed; retried every 0.5 s).
    pub disarm_refusals: u64,
    k: u64,
    seq: u64,
    last_raw: Option<MocapSample>,
    last_pub: Option<MocapSample>,
    frame: Option<MocapFrame>,
    vision: VecDeque<(u64, MocapSample)>,
    /// Captured samples on their way to guidance ([`Latency::mocap_ns`]).
    frames_due: VecDeque<(u64, MocapSample)>,
    /// Commands on their way to the vehicles ([`Latency::link_ns`]).
    commands_due: VecDeque<(u64, Command)>,
    /// Messages the link has carried (the jitter's draw index).
    link_messages: u64,
    first_sp_ns: Option<u64>,
    next_arm_ns: u64,
    flying: bool,
    next_disarm_ns: u64,
    disarmed: bool,
    last_heartbeat_ns: u64,
    status: VehicleStatus,
    decision: Option<Decision>,
    log: Vec<Sent>,
    op_id: u64,
}

fn yaw_of(q: &[f64; 4]) -> f64 {
    perch_safety::yaw_of(q)
}

impl Flight {
    /// A flight in the default arena with seed `seed`, gated by safety when `safety` is given.
    pub fn new(seed: u64, safety: Option<&SafetyConfig>) -> Result<Self, FlightError> {
        Self::with_arena(ArenaConfig::default(), seed, safety)
    }

    /// A flight in an arena of configuration `cfg`.
    pub fn with_arena(
        cfg: ArenaConfig,
        seed: u64,
        safety: Option<&SafetyConfig>,
    ) -> Result<Self, FlightError> {
        let arena = Arena::new(cfg, seed)?;
        let gc = guidance_config(arena.contact_z_r());
        Self::from_parts(arena, &gc, safety)
    }

    /// A flight in an arena of configuration `arena` flown by a guidance of configuration
    /// `guidance` (e.g. [`guidance_config`] with other limits, type masks or geometry).
    pub fn with_configs(
        arena: ArenaConfig,
        guidance: GuidanceConfig,
        seed: u64,
        safety: Option<&SafetyConfig>,
    ) -> Result<Self, FlightError> {
        Self::from_parts(Arena::new(arena, seed)?, &guidance, safety)
    }

    fn from_parts(
        arena: Arena,
        gc: &GuidanceConfig,
        safety: Option<&SafetyConfig>,
    ) -> Result<Self, FlightError> {
        gc.validate()
            .map_err(|e| FlightError::Guidance(e.to_string()))?;
        let g = Guidance::new(gc);
        let safety = safety.map(Supervisor::new).transpose()?;
        Ok(Self {
            arena,
            g,
            safety,
            mocap_fault: MocapFault::None,
            link_cut: false,
            guidance_stopped: false,
            latency: Latency::default(),
            take_over: None,
            deciding: false,
            sent: 0,
            refused: 0,
            arm_refusals: 0,
            disarm_refusals: 0,
            k: 0,
            seq: 0,
            last_raw: None,
            last_pub: None,
            frame: None,
            vision: VecDeque::new(),
            frames_due: VecDeque::new(),
            commands_due: VecDeque::new(),
            link_messages: 0,
            first_sp_ns: None,
            next_arm_ns: 0,
            flying: false,
            next_disarm_ns: 0,
            disarmed: false,
            last_heartbeat_ns: 0,
            status: VehicleStatus::default(),
            decision: None,
            log: Vec::new(),
            op_id: 0,
        })
    }

    /// Guidance crashed and comes back: a new [`Guidance`] (same configuration, nothing of the
    /// old one's state) starts ticking, and at its first tick takes over what the previous one
    /// was flying from safety's latest verdict ([`Guidance::take_over`], what the process does
    /// when `perch up` restarts it); [`Flight::take_over`] tells what it did.
    pub fn restart_guidance(&mut self) {
        self.g = Guidance::new(self.g.config());
        self.guidance_stopped = false;
        self.deciding = true;
    }

    /// Simulated time, s.
    pub fn t(&self) -> f64 {
        self.arena.sim_ns() as f64 * 1e-9
    }

    /// Simulated time, ns.
    pub fn now_ns(&self) -> u64 {
        self.arena.sim_ns()
    }

    /// True once the link has switched both vehicles to OFFBOARD and armed them.
    pub fn flying(&self) -> bool {
        self.flying
    }

    /// True once the link's disarm of the follower at touchdown was accepted.
    pub fn disarmed(&self) -> bool {
        self.disarmed
    }

    /// Safety's last decision (None when ungated or before the first tick).
    pub fn decision(&self) -> Option<&Decision> {
        self.decision.as_ref()
    }

    /// Safety's last verdict (None when ungated or before the first tick).
    pub fn verdict(&self) -> Option<&Verdict> {
        self.decision.as_ref().map(|d| &d.verdict)
    }

    /// The newest frame the mocap stand-in published.
    pub fn frame(&self) -> Option<&MocapFrame> {
        self.frame.as_ref()
    }

    /// The vehicle status the link stand-in publishes.
    pub fn status(&self) -> &VehicleStatus {
        &self.status
    }

    /// The commands delivered since the last call, with the truth at each.
    pub fn take_sent(&mut self) -> Vec<Sent> {
        std::mem::take(&mut self.log)
    }

    /// z_r gear to platform, from the arena's truth (0 at contact).
    pub fn true_z_r(&self) -> f64 {
        let b = self.arena.truth().bodies;
        b[BODY_TARGET].position[2] - b[BODY_FOLLOWER].position[2] - self.arena.contact_z_r()
    }

    /// H_tf (eq. 27) from the arena's truth.
    pub fn true_h_tf(&self) -> f64 {
        let b = self.arena.truth().bodies;
        let (t, f) = (b[BODY_TARGET].position, b[BODY_FOLLOWER].position);
        (t[0] - f[0]).hypot(t[1] - f[1])
    }

    /// The mocap stand-in: one arena sample through the fault in force; returns the sample
    /// published (None: dropped).
    fn publish(&mut self, raw: MocapSample) -> Option<MocapSample> {
        let mut s = raw;
        match self.mocap_fault {
            MocapFault::None => {}
            MocapFault::Dropout => return None,
            MocapFault::TrackingLost(i) => {
                if let Some(b) = s.bodies.get_mut(i) {
                    b.tracked = false;
                }
            }
            MocapFault::NaN(i) => {
                if let Some(b) = s.bodies.get_mut(i) {
                    b.position = [f64::NAN; 3];
                }
            }
            MocapFault::Frozen => {
                if let Some(p) = self.last_pub {
                    s.bodies = p.bodies;
                }
            }
        }
        let prev = self.last_pub.replace(s);
        self.seq += 1;
        let body = |i: usize| {
            let b: &MocapBody = &s.bodies[i];
            let mut v = [0.0; 3];
            if let Some(p) = prev.filter(|p| p.bodies[i].tracked && b.tracked) {
                let dt = s.sim_ns.saturating_sub(p.sim_ns) as f64 * 1e-9;
                if dt > 0.0 {
                    for (k, vk) in v.iter_mut().enumerate() {
                        *vk = (b.position[k] - p.bodies[i].position[k]) / dt;
                    }
                }
            }
            BodyPose {
                position: b.position,
                velocity: v,
                quat_wxyz: b.quat_wxyz,
                id: b.id,
                valid: b.tracked as u8,
                ..Default::default()
            }
        };
        let received = s.sim_ns + self.latency.mocap_ns;
        let frame = MocapFrame {
            seq: self.seq,
            frame_number: s.frame_number as u64,
            capture_ns: s.sim_ns,
            receive_ns: received,
            publish_ns: received,
            bodies: [body(BODY_TARGET), body(BODY_FOLLOWER)],
        };
        if let Some(sup) = self.safety.as_mut() {
            sup.on_frame(frame, self.arena.sim_ns());
        }
        self.frame = Some(frame);
        Some(s)
    }

    /// The link's vision: the bodies tracked and finite, `VISION_LATENCY_NS` after capture.
    fn deliver_vision(&mut self) {
        let now = self.arena.sim_ns();
        while let Some((due, _)) = self.vision.front() {
            if *due > now {
                break;
            }
            let Some((_, f)) = self.vision.pop_front() else {
                break;
            };
            if self.link_cut {
                continue;
            }
            for i in 0..VEHICLES {
                let b = f.bodies[i];
                let finite = b.position.iter().chain(&b.quat_wxyz).all(|v| v.is_finite());
                if b.tracked && finite {
                    self.arena.px4(i).vision(b.position, yaw_of(&b.quat_wxyz));
                }
            }
        }
    }

    /// The arena's 1 kHz steps of one period, with the mocap stand-in and the link's vision.
    fn run_period(&mut self) {
        let end = self.arena.sim_ns() + PERIOD_NS;
        while self.arena.sim_ns() + self.arena.dt_ns() <= end {
            self.arena.step();
            let now = self.arena.sim_ns();
            for raw in self.arena.take_frames() {
                self.last_raw = Some(raw);
                self.frames_due
                    .push_back((raw.sim_ns + self.latency.mocap_ns, raw));
            }
            while let Some(&(due, raw)) = self.frames_due.front() {
                if due > now {
                    break;
                }
                self.frames_due.pop_front();
                if let Some(s) = self.publish(raw) {
                    self.link_messages += 1;
                    let link = self.latency.link_delay_ns(self.link_messages);
                    let at =
                        (due + VISION_LATENCY_NS + link).max(self.vision.back().map_or(0, |v| v.0));
                    self.vision.push_back((at, s));
                }
            }
            self.deliver_vision();
            while let Some(&(due, c)) = self.commands_due.front() {
                if due > now {
                    break;
                }
                self.commands_due.pop_front();
                self.deliver(&c);
            }
        }
    }

    /// The link's status of the vehicles (heard last when the link was up).
    fn update_status(&mut self) {
        let now = self.arena.sim_ns();
        if !self.link_cut {
            self.last_heartbeat_ns = now;
            for i in 0..VEHICLES {
                let px = &self.arena.px4s()[i];
                let v = &mut self.status.vehicles[i];
                v.system_id = px.system_id;
                v.armed = px.armed() as u8;
                v.landed_state = px.landed_state();
                v.custom_mode = px.mode().custom_mode();
                v.heartbeats += 1;
                v.last_heartbeat_ns = now;
                let offboard = (v.custom_mode >> 16) & 0xff == main_mode::OFFBOARD as u32;
                v.flight = if !self.flying {
                    FlightState::Streaming as u8
                } else if i == BODY_FOLLOWER && self.disarmed {
                    FlightState::Done as u8
                } else if px.armed() && !offboard {
                    FlightState::LeftOffboard as u8
                } else if px.armed() {
                    FlightState::Flying as u8
                } else {
                    FlightState::Done as u8
                };
            }
        }
        let ok = now.saturating_sub(self.last_heartbeat_ns) <= HEARTBEAT_TIMEOUT_NS;
        for v in &mut self.status.vehicles {
            v.link_ok = ok as u8;
        }
        self.status.publish_ns = now;
        self.status.seq += 1;
    }

    fn deliver(&mut self, c: &Command) {
        if self.link_cut {
            return;
        }
        for i in 0..VEHICLES {
            let s: &VehicleSetpoint = &c.vehicles[i];
            if s.valid != 1 {
                continue;
            }
            let px = self.arena.px4(i);
            let m = SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: s.position[0] as f32,
                y: s.position[1] as f32,
                z: s.position[2] as f32,
                vx: s.velocity[0] as f32,
                vy: s.velocity[1] as f32,
                vz: s.velocity[2] as f32,
                afx: s.accel[0] as f32,
                afy: s.accel[1] as f32,
                afz: s.accel[2] as f32,
                yaw: s.yaw as f32,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(s.type_mask),
                target_system: px.system_id,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            };
            if px.set_position_target(&m).is_ok() {
                self.sent += 1;
            } else {
                self.refused += 1;
            }
        }
        self.log.push(Sent {
            t_ns: self.arena.sim_ns(),
            command: *c,
            truth: self.arena.truth(),
        });
    }

    /// 10 ms: the arena's steps, the status, one guidance tick, safety's decision, the command
    /// out, then the link's duties.
    pub fn tick(&mut self) {
        self.run_period();
        self.update_status();
        let st = self.status;
        self.g.on_vehicles(&st);
        let now = self.arena.sim_ns();
        let t = Tick {
            index: self.k,
            deadline_ns: now,
            lateness_ns: 0,
            skipped: 0,
        };
        let sp: Option<Setpoint> = if self.guidance_stopped {
            None
        } else {
            self.k += 1;
            let sp = self.g.tick(self.frame.as_ref(), &t);
            if self.deciding {
                // as the process: nothing published until it took over (safety's verdict
                // still describes the previous guidance)
                self.deciding = false;
                let v = self.decision.map(|d| d.verdict);
                self.take_over = Some(self.g.take_over(v.as_ref(), t.index));
                None
            } else {
                sp
            }
        };
        let command = match self.safety.as_mut() {
            Some(sup) => {
                sup.on_vehicles(st);
                if let Some(sp) = sp {
                    sup.on_setpoint(sp, now);
                }
                let d = sup.evaluate(now);
                if !self.guidance_stopped {
                    // the verdict counts for guidance from its next tick on (its rejection of
                    // a bad state byte is its own counter)
                    let _ = self.g.on_verdict(&d.verdict);
                }
                self.decision = Some(d);
                d.command
            }
            None => sp.as_ref().map(perch_safety::passthrough),
        };
        if let Some(c) = command {
            if self.latency == Latency::default() {
                self.deliver(&c);
            } else {
                // in order: a message never overtakes the one before it
                self.link_messages += 1;
                let due = (now + self.latency.link_delay_ns(self.link_messages))
                    .max(self.commands_due.back().map_or(0, |d| d.0));
                self.commands_due.push_back((due, c));
            }
            self.first_sp_ns.get_or_insert(now);
        }
        self.link_duties(now);
    }

    fn link_duties(&mut self, now: u64) {
        if self.link_cut {
            return;
        }
        // OFFBOARD and arm after 1 s of setpoints, retried every 0.5 s
        let due = self
            .first_sp_ns
            .is_some_and(|t0| now >= t0 + 1_000_000_000 && now >= self.next_arm_ns);
        if !self.flying && due {
            let mut ok = true;
            for i in 0..VEHICLES {
                let px = self.arena.px4(i);
                let r = px.command_long(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, main_mode::OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                let a = px.command_long(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                ok &= r == MavResult::MAV_RESULT_ACCEPTED && a == MavResult::MAV_RESULT_ACCEPTED;
            }
            if ok {
                self.flying = true;
            } else {
                self.arm_refusals += 1;
                self.next_arm_ns = now + 500_000_000;
            }
        }
        // disarm the follower at touchdown, retried every 0.5 s
        if self.g.phase() == Phase::Touchdown && !self.disarmed && now >= self.next_disarm_ns {
            let r = self
                .arena
                .px4(BODY_FOLLOWER)
                .command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
            self.disarmed = r == MavResult::MAV_RESULT_ACCEPTED;
            if !self.disarmed {
                self.disarm_refusals += 1;
            }
            self.next_disarm_ns = now + 500_000_000;
        }
    }

    fn describe(&self) -> String {
        format!(
            "t = {:.2} s, phase {}, safety {}, link {}, truth {:?}",
            self.t(),
            self.g.phase(),
            self.verdict()
                .map_or("ungated".to_string(), |v| format!("{v:?}")),
            if self.link_cut { "cut" } else { "up" },
            self.arena.truth()
        )
    }

    /// Ticks until `done`, within [`BUDGET_S`] of simulated time.
    pub fn until(
        &mut self,
        what: &str,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<(), FlightError> {
        let end = self.arena.sim_ns() + (BUDGET_S * 1e9) as u64;
        while !done(self) {
            if self.arena.sim_ns() >= end {
                return Err(FlightError::Timeout {
                    what: what.to_string(),
                    budget_s: BUDGET_S,
                    state: self.describe(),
                });
            }
            self.tick();
        }
        Ok(())
    }

    /// Ticks until guidance is in phase `p`.
    pub fn until_phase(&mut self, p: Phase) -> Result<(), FlightError> {
        self.until(&format!("phase {p}"), |f| f.g.phase() == p)
    }

    /// Ticks for `secs`, calling `each` after every tick.
    pub fn for_s(&mut self, secs: f64, mut each: impl FnMut(&Self)) {
        for _ in 0..(secs / 0.01).round() as u64 {
            self.tick();
            each(self);
        }
    }

    /// An operator request: to guidance, and to safety when gated.
    pub fn op(&mut self, op: OperatorOp, law: WireLaw) -> Result<(), FlightError> {
        self.op_id += 1;
        if let Some(sup) = self.safety.as_mut() {
            let req = OperatorRequest {
                id: self.op_id,
                publish_ns: self.arena.sim_ns(),
                op: op as u8,
                law: law as u8,
                ..Default::default()
            };
            // a valid op byte: cannot be refused
            let _ = sup.on_operator(&req);
        }
        self.g
            .request(op, law, self.k)
            .map_err(|cause| FlightError::Refused { op, law, cause })
    }

    /// Until flying, 0.5 s more, then Start(law) and until Ready.
    pub fn to_ready(&mut self, law: WireLaw) -> Result<(), FlightError> {
        self.until("flying", |f| f.flying)?;
        self.for_s(0.5, |_| {});
        self.op(OperatorOp::Start, law)?;
        self.until_phase(Phase::Ready)
    }

    /// Land(law) and one tick: returns the simulated time of t_0, s.
    pub fn land(&mut self, law: WireLaw) -> Result<f64, FlightError> {
        self.op(OperatorOp::Land, law)?;
        self.tick();
        Ok(self.t())
    }

    /// [`Self::to_ready`] then [`Self::land`].
    pub fn to_landing(&mut self, law: WireLaw) -> Result<f64, FlightError> {
        self.to_ready(law)?;
        self.land(law)
    }
}
