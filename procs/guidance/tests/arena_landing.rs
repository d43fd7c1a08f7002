//! Whole landings flown through the simulated arena as a library (issue 4): no processes, no
//! sockets, far faster than real time. The arena (physics at 1 kHz, PX4-like autopilots, mocap
//! at its rate, vision looped back 5 ms late) stands for the vehicles and Motive; this file
//! stands for the mocap process (frames with finite-difference velocities, NED: the arena's
//! samples are NED already, Motive's Y-up exists only on its NatNet wire), the link (setpoints
//! to SET_POSITION_TARGET_LOCAL_NED, OFFBOARD and arming after 1 s of setpoints, the follower's
//! disarm at touchdown, retried every 0.5 s) and the operator. Guidance ticks every 10 ms of
//! simulated time with the newest frame. Launch-file values: contact geometry from the arena's
//! presets (`contact_z_r`), press 0.4 m at 0.15 m/s, contact tolerance 0.015 m.
#![allow(clippy::unwrap_used)]

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavResult, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use perch_arena::{main_mode, Arena, ArenaConfig, MocapSample, BODY_FOLLOWER, BODY_TARGET};
use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, ReferenceTarget};
use perch_ipc::{
    BodyPose, FlightState, Law as WireLaw, MocapFrame, OperatorOp, Phase, SafetyState, Setpoint,
    VehicleStatus, Verdict,
};

/// Guidance period, ns (10 ms).
const PERIOD_NS: u64 = 10_000_000;
/// Simulated-time budget of each wait, s.
const BUDGET_S: f64 = 120.0;

fn guidance_cfg(contact_z_r: f64) -> GuidanceConfig {
    let mut c = GuidanceConfig {
        autostart: false,
        platform_height_m: 0.12,
        gear_offset_m: contact_z_r - 0.12,
        reference_target: ReferenceTarget::Measured,
        ..Default::default()
    };
    c.touchdown.press_m = 0.4;
    c.touchdown.press_rate_mps = 0.15;
    c.touchdown.contact_tolerance_m = 0.015;
    c.validate().unwrap();
    c
}

struct Flight {
    arena: Arena,
    g: Guidance,
    k: u64,
    seq: u64,
    last: Option<MocapSample>,
    frame: Option<MocapFrame>,
    first_sp_ns: Option<u64>,
    flying: bool,
    next_disarm_ns: u64,
    disarmed: bool,
    sent: u64,
}

impl Flight {
    fn new(seed: u64) -> Self {
        let mut arena = Arena::new(ArenaConfig::default(), seed).unwrap();
        arena.set_vision_loopback(Some(5_000_000));
        let cz = arena.contact_z_r();
        assert!((cz - 0.17).abs() < 1e-9, "the presets' contact z_r is {cz}");
        let g = Guidance::new(&guidance_cfg(cz));
        Self {
            arena,
            g,
            k: 0,
            seq: 0,
            last: None,
            frame: None,
            first_sp_ns: None,
            flying: false,
            next_disarm_ns: 0,
            disarmed: false,
            sent: 0,
        }
    }

    fn t(&self) -> f64 {
        self.arena.sim_ns() as f64 * 1e-9
    }

    /// The newest mocap sample as a `MocapFrame`, velocities by finite difference.
    fn update_frame(&mut self) {
        for s in self.arena.take_frames() {
            let prev = self.last.replace(s);
            self.seq += 1;
            let body = |i: usize| {
                let b = &s.bodies[i];
                let mut v = [0.0; 3];
                if let Some(p) = prev.filter(|p| p.bodies[i].tracked && b.tracked) {
                    let dt = (s.sim_ns - p.sim_ns) as f64 * 1e-9;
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
            self.frame = Some(MocapFrame {
                seq: self.seq,
                frame_number: s.frame_number as u64,
                capture_ns: s.sim_ns,
                receive_ns: s.sim_ns,
                publish_ns: s.sim_ns,
                bodies: [body(BODY_TARGET), body(BODY_FOLLOWER)],
            });
        }
    }

    fn status(&self) -> VehicleStatus {
        let mut st = VehicleStatus::default();
        for i in 0..2 {
            let px = &self.arena.px4s()[i];
            let v = &mut st.vehicles[i];
            v.system_id = px.system_id;
            v.armed = px.armed() as u8;
            v.landed_state = px.landed_state();
            v.link_ok = 1;
            v.flight = if px.armed() && self.flying {
                FlightState::Flying as u8
            } else if self.flying {
                FlightState::Done as u8
            } else {
                FlightState::Streaming as u8
            };
        }
        st
    }

    fn send(&mut self, sp: &Setpoint) {
        for i in 0..2 {
            let s = &sp.vehicles[i];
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
            px.set_position_target(&m)
                .unwrap_or_else(|e| panic!("vehicle {i} refused {m:?}: {e:?}"));
            self.sent += 1;
        }
    }

    /// 10 ms: the arena's 1 kHz steps, then one guidance tick, then the link's duties.
    fn tick(&mut self) {
        self.arena.run_until(self.arena.sim_ns() + PERIOD_NS);
        self.update_frame();
        let st = self.status();
        self.g.on_vehicles(&st);
        let now = self.arena.sim_ns();
        let t = Tick {
            index: self.k,
            deadline_ns: now,
            lateness_ns: 0,
            skipped: 0,
        };
        if let Some(sp) = self.g.tick(self.frame.as_ref(), &t) {
            self.send(&sp);
            self.first_sp_ns.get_or_insert(now);
        }
        self.k += 1;
        // the link: OFFBOARD and arm after 1 s of setpoints
        if !self.flying && self.first_sp_ns.is_some_and(|t0| now >= t0 + 1_000_000_000) {
            for i in 0..2 {
                let px = self.arena.px4(i);
                let r = px.command_long(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, main_mode::OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "OFFBOARD of vehicle {i}");
                let r = px.command_long(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "arming vehicle {i}");
            }
            self.flying = true;
        }
        // the link: disarm the follower at touchdown, retried every 0.5 s
        if self.g.phase() == Phase::Touchdown && !self.disarmed && now >= self.next_disarm_ns {
            let r = self
                .arena
                .px4(BODY_FOLLOWER)
                .command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
            self.disarmed = r == MavResult::MAV_RESULT_ACCEPTED;
            self.next_disarm_ns = now + 500_000_000;
        }
    }

    fn until(&mut self, what: &str, mut done: impl FnMut(&Self) -> bool) {
        let end = self.arena.sim_ns() + (BUDGET_S * 1e9) as u64;
        while !done(self) {
            assert!(
                self.arena.sim_ns() < end,
                "{what}: not within {BUDGET_S} s of simulated time (t = {:.2} s, phase {}, truth {:?})",
                self.t(),
                self.g.phase(),
                self.arena.truth()
            );
            self.tick();
        }
    }

    fn until_phase(&mut self, p: Phase) {
        self.until(&format!("phase {p}"), |f| f.g.phase() == p);
    }

    fn for_s(&mut self, secs: f64, mut each: impl FnMut(&Self)) {
        for _ in 0..(secs / 0.01).round() as u64 {
            self.tick();
            each(self);
        }
    }

    fn op(&mut self, op: OperatorOp, law: WireLaw) {
        self.g
            .request(op, law, self.k)
            .unwrap_or_else(|e| panic!("{op} {law} refused: {e}"));
    }

    /// z_r gear to platform, from the arena's truth.
    fn true_z_r(&self) -> f64 {
        let b = self.arena.truth().bodies;
        b[BODY_TARGET].position[2] - b[BODY_FOLLOWER].position[2] - self.arena.contact_z_r()
    }

    /// Idle -> Start -> Ready, then Land(law): returns the sim time of t_0.
    fn to_landing(&mut self, law: WireLaw) -> f64 {
        self.until("flying", |f| f.flying);
        self.for_s(0.5, |_| {});
        self.op(OperatorOp::Start, law);
        self.until_phase(Phase::Ready);
        let z0 = self.true_z_r();
        assert!((z0 - 1.5).abs() < 0.06, "z_r(t_0) = {z0:.3} m (truth)");
        self.op(OperatorOp::Land, law);
        self.tick();
        assert_eq!(self.g.phase(), Phase::Landing);
        self.t()
    }

    fn check_landed(&mut self, law: WireLaw, t0: f64) {
        self.until_phase(Phase::Landed);
        let truth = self.arena.truth();
        let rep = *self.g.last_report().expect("a landing report");
        assert!(
            truth.touchdown_sim_ns != 0,
            "{law}: no touchdown in the truth"
        );
        assert_eq!(truth.off_platform, 0, "{law}: off the platform {truth:?}");
        let t_l = truth.touchdown_sim_ns as f64 * 1e-9 - t0;
        println!(
            "{law}: t_l - t_0 = {t_l:.2} s (truth), {:.2} s (guidance), touchdown dz_r {:.3} m/s \
             (truth), {:.3} m/s (mocap), offset {:.3} m, max tracking error {:.3} m, holds {}",
            rep.t_land_s,
            truth.touchdown_dz_r,
            rep.touchdown_dz_r_mocap,
            truth.touchdown_offset_m,
            rep.max_tracking_error_m,
            rep.holds
        );
        // z_r^o(t_0) starts from the follower's set-point relative to the filtered target
        assert!(
            (rep.z0_m - 1.5).abs() < 0.06,
            "{law}: z_r^o(t_0) = {}",
            rep.z0_m
        );
        assert!(
            truth.touchdown_dz_r.abs() < 1.0,
            "{law}: touchdown at {} m/s",
            truth.touchdown_dz_r
        );
        assert!(!self.arena.px4s()[BODY_FOLLOWER].armed());
        assert!(
            self.arena.px4s()[BODY_TARGET].armed(),
            "the carrier still flies"
        );
    }
}

#[test]
fn each_law_lands_from_one_and_a_half_metres() {
    let wall = std::time::Instant::now();
    for (seed, law) in [
        (11, WireLaw::BangBang),
        (12, WireLaw::BangZeroBang),
        (13, WireLaw::JerkLimited),
    ] {
        let mut f = Flight::new(seed);
        let t0 = f.to_landing(law);
        f.check_landed(law, t0);
        assert_eq!(f.arena.px4s()[BODY_FOLLOWER].rejected_setpoints, 0);
        println!("{law}: {} setpoints, {:.1} s simulated", f.sent, f.t());
    }
    println!(
        "three landings in {:.2} s wall",
        wall.elapsed().as_secs_f64()
    );
}

#[test]
fn a_hold_in_the_middle_resumes_and_lands() {
    let law = WireLaw::BangZeroBang;
    let mut f = Flight::new(21);
    let t0 = f.to_landing(law);
    f.for_s(3.0, |_| {});
    assert_eq!(f.g.phase(), Phase::Landing);
    f.g.on_verdict(&Verdict {
        state: SafetyState::Hold as u8,
        ..Default::default()
    })
    .unwrap();
    // the law's own stop (bang-zero-bang brakes at 0.1 m/s² from <= 0.3 m/s), then held 2 s
    let t_hold = f.t();
    f.until("the reference at rest", |f| {
        f.g.phase() == Phase::Hold && f.g.reference().dz_r.abs() < 1e-9
    });
    let stop_s = f.t() - t_hold;
    assert!(stop_s < 3.5, "the stop took {stop_s:.2} s");
    let z_hold = f.g.reference().z_r;
    let mut max_dz: f64 = 0.0;
    f.for_s(2.0, |f| {
        max_dz = max_dz.max(f.g.reference().dz_r.abs());
        assert_eq!(f.g.phase(), Phase::Hold);
    });
    let z_end = f.g.reference().z_r;
    println!(
        "hold: stopped in {stop_s:.2} s, z_r^o {z_hold:.3} -> {z_end:.3} m over 2 s, max |dz_r^o| \
         {max_dz:.2e} m/s, true z_r {:.3} m",
        f.true_z_r()
    );
    assert!(max_dz < 1e-9, "dz_r^o while held: {max_dz}");
    assert!((z_end - z_hold).abs() < 1e-9, "z_r^o moved while held");
    assert!(z_end > 0.1, "held above the platform (z_r^o = {z_end})");
    assert!(f.true_z_r() > 0.05, "the follower holds above the platform");
    f.g.on_verdict(&Verdict::default()).unwrap();
    f.tick();
    assert_eq!(f.g.phase(), Phase::Landing);
    f.check_landed(law, t0);
    assert_eq!(f.g.last_report().unwrap().holds, 1);
}

#[test]
fn an_abort_climbs_away_and_holds() {
    let law = WireLaw::BangZeroBang;
    let mut f = Flight::new(31);
    f.to_landing(law);
    // abort in the middle: once the follower is below 0.7 m above the platform
    f.until("z_r below 0.7 m", |f| f.true_z_r() < 0.7);
    assert_eq!(f.g.phase(), Phase::Landing);
    let d_abort = f.arena.truth().bodies[BODY_FOLLOWER].position[2];
    let z_abort = f.true_z_r();
    f.op(OperatorOp::Abort, law);
    f.tick();
    assert_eq!(f.g.phase(), Phase::Abort);
    f.until("climb to 1 m above the platform", |f| f.true_z_r() >= 1.0);
    let d_climbed = f.arena.truth().bodies[BODY_FOLLOWER].position[2];
    assert!(
        d_climbed < d_abort,
        "the follower climbs (D {d_abort:.3} -> {d_climbed:.3})"
    );
    // and holds there
    let mut lo = f64::MAX;
    f.for_s(8.0, |f| lo = lo.min(f.true_z_r()));
    let z = f.true_z_r();
    println!("abort: z_r {z_abort:.3} m -> {z:.3} m (lowest after the climb {lo:.3} m)");
    assert_eq!(f.g.phase(), Phase::Abort);
    assert!(lo >= 1.0, "held >= 1 m above the platform (lowest {lo:.3})");
    assert!(
        (z - 1.5).abs() < 0.1,
        "holds at abort_separation_m (z_r {z:.3})"
    );
    assert_eq!(f.arena.truth().touchdown_sim_ns, 0, "no touchdown");
    assert!(f.arena.px4s()[BODY_FOLLOWER].armed());
}
