//! The manoeuvre end to end, pure and fast: synthetic frames from vehicles that track their
//! set-points (a first-order lag), synthetic vehicle status, operator requests.
#![allow(clippy::float_cmp)]

use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, LandRefused, Law as _, NoTakeOver, TakeOver};
use perch_ipc::{
    BodyPose, FlightState, Law as WireLaw, MocapFrame, OperatorOp, Phase, SafetyState, Setpoint,
    VehicleStatus, Verdict, BODY_FOLLOWER, BODY_TARGET,
};

const DT: f64 = 0.01;

/// Two point vehicles tracking the last setpoint (position + feed-forward), first order with
/// time constant 0.3 s, resting on the ground (D = 0) or, for the follower, on the platform.
struct World {
    p: [[f64; 3]; 2],
    v: [[f64; 3]; 2],
    armed: [bool; 2],
    sp: Option<Setpoint>,
    seq: u64,
    contact: f64,
}

impl World {
    fn new() -> Self {
        Self {
            p: [[0.0, 0.0, 0.0], [2.0, 1.0, 0.0]],
            v: [[0.0; 3]; 2],
            armed: [true, true],
            sp: None,
            seq: 0,
            contact: 0.1,
        }
    }
    fn step(&mut self) -> MocapFrame {
        for i in 0..2 {
            let mut v = [0.0; 3];
            if let Some(sp) = self.sp.filter(|_| self.armed[i]) {
                let s = &sp.vehicles[i];
                if s.valid == 1 {
                    for k in 0..3 {
                        v[k] = (s.position[k] - self.p[i][k]) / 0.3 + s.velocity[k];
                    }
                }
            }
            for k in 0..3 {
                self.p[i][k] += v[k] * DT;
            }
            // the ground, and the follower's gear on the platform
            self.p[i][2] = self.p[i][2].min(0.0);
            let platform = self.p[0][2] - self.contact;
            let over = (self.p[1][0] - self.p[0][0]).hypot(self.p[1][1] - self.p[0][1]) < 0.3;
            if i == 1 && over && self.p[1][2] > platform && self.p[0][2] < -0.5 {
                self.p[1][2] = platform;
                v[2] = 0.0;
            }
            self.v[i] = v;
        }
        self.seq += 1;
        let body = |i: usize| BodyPose {
            position: self.p[i],
            velocity: self.v[i],
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            valid: 1,
            ..Default::default()
        };
        MocapFrame {
            seq: self.seq,
            bodies: [body(0), body(1)],
            ..Default::default()
        }
    }
    fn status(&self) -> VehicleStatus {
        let mut s = VehicleStatus::default();
        for i in 0..2 {
            s.vehicles[i].armed = self.armed[i] as u8;
            s.vehicles[i].flight = if self.armed[i] {
                FlightState::Flying as u8
            } else {
                FlightState::Done as u8
            };
        }
        s
    }
}

fn cfg() -> GuidanceConfig {
    GuidanceConfig {
        autostart: false,
        platform_height_m: 0.06,
        gear_offset_m: 0.04,
        ..Default::default()
    }
}

struct Run {
    g: Guidance,
    w: World,
    k: u64,
    log: Vec<String>,
}

impl Run {
    fn new() -> Self {
        Self {
            g: Guidance::new(&cfg()),
            w: World::new(),
            k: 0,
            log: Vec::new(),
        }
    }
    /// Steps the world and ticks guidance once; returns the setpoint (not yet flown).
    fn step(&mut self) -> Option<Setpoint> {
        let f = self.w.step();
        self.g.on_vehicles(&self.w.status());
        let t = Tick {
            index: self.k,
            deadline_ns: 1_000_000 + self.k * 10_000_000,
            lateness_ns: 0,
            skipped: 0,
        };
        self.k += 1;
        self.g.tick(Some(&f), &t)
    }
    fn tick(&mut self) {
        if let Some(sp) = self.step() {
            self.log.push(format!("{sp:?}"));
            self.w.sp = Some(sp);
        }
        // the link disarms the follower in touchdown
        if self.g.phase() == Phase::Touchdown {
            self.w.armed[1] = false;
        }
    }
    fn until(&mut self, phase: Phase, max_s: f64) {
        let end = self.k + (max_s / DT) as u64;
        while self.g.phase() != phase {
            assert!(
                self.k < end,
                "not {phase} within {max_s} s: {}",
                self.g.phase()
            );
            self.tick();
        }
    }
    fn op(&mut self, op: OperatorOp, law: WireLaw) -> Result<(), LandRefused> {
        self.g.request(op, law, self.k)
    }
}

fn fly(law: WireLaw) -> (Run, Vec<String>) {
    let mut r = Run::new();
    for _ in 0..20 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Idle);
    assert!(matches!(
        r.op(OperatorOp::Land, law),
        Err(LandRefused::NotReady(Phase::Idle))
    ));
    r.op(OperatorOp::Start, law).expect("start");
    r.tick();
    assert_eq!(r.g.phase(), Phase::Positioning);
    assert!(r.op(OperatorOp::Land, law).is_err(), "not ready yet");
    r.until(Phase::Ready, 30.0);
    let (t, f) = (r.w.p[0], r.w.p[1]);
    assert!((t[2] - -1.5).abs() < 0.05 && (f[0] - t[0]).hypot(f[1] - t[1]) < 0.05);
    assert!(
        (t[2] - f[2] - 0.1 - 1.5).abs() < 0.05,
        "z_r(t0) = 1.5 m gear to platform"
    );
    r.op(OperatorOp::Land, law).expect("land");
    r.tick();
    assert_eq!(r.g.phase(), Phase::Landing);
    let t0 = r.k;
    r.until(Phase::Touchdown, 20.0);
    let rep = *r.g.last_report().expect("report");
    println!("{law}: {rep:?} ({} ticks)", r.k - t0);
    // z_r^o(t_0) is the measured gap (filtered), eqs. 20-21, not the set-point's 1.5 m
    assert!((rep.z0_m - 1.5).abs() < 0.05, "z0 {}", rep.z0_m);
    assert!(rep.touchdown_dz_r_mocap.abs() < 0.15);
    r.until(Phase::Landed, 1.0);
    let log = r.log.clone();
    (r, log)
}

#[test]
fn start_position_ready_land_touchdown_landed_with_each_law() {
    for law in [
        WireLaw::JerkLimited,
        WireLaw::BangBang,
        WireLaw::BangZeroBang,
    ] {
        let (mut r, _) = fly(law);
        // re-positioning for the next law: Start after Landed (the link re-arms)
        r.w.armed[1] = true;
        r.op(OperatorOp::Start, law).expect("start again");
        r.until(Phase::Ready, 30.0);
    }
}

#[test]
fn replay_is_bit_identical() {
    let (_, a) = fly(WireLaw::JerkLimited);
    let (_, b) = fly(WireLaw::JerkLimited);
    assert_eq!(a, b);
}

#[test]
fn hold_in_the_middle_resumes_and_abort_climbs_away() {
    let mut r = Run::new();
    r.tick();
    r.op(OperatorOp::Start, WireLaw::JerkLimited)
        .expect("start");
    r.until(Phase::Ready, 30.0);
    r.op(OperatorOp::Land, WireLaw::JerkLimited).expect("land");
    for _ in 0..100 {
        r.tick();
    }
    r.g.on_verdict(&Verdict {
        state: SafetyState::Hold as u8,
        ..Default::default()
    })
    .expect("verdict");
    for _ in 0..300 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Hold);
    assert_eq!((r.g.reference().dz_r, r.g.reference().u), (0.0, 0.0));
    r.g.on_verdict(&Verdict::default()).expect("safe");
    r.until(Phase::Touchdown, 20.0);
    assert_eq!(r.g.last_report().expect("report").holds, 1);
    // abort from the platform (before the disarm): climb to 1.5 m above it and hold
    let mut r = Run::new();
    r.tick();
    r.op(OperatorOp::Start, WireLaw::BangBang).expect("start");
    r.until(Phase::Ready, 30.0);
    r.op(OperatorOp::Land, WireLaw::BangBang).expect("land");
    for _ in 0..200 {
        r.tick();
    }
    r.op(OperatorOp::Abort, WireLaw::BangBang).expect("abort");
    for _ in 0..1500 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Abort);
    let gap = r.w.p[0][2] - r.w.p[1][2] - 0.1;
    assert!((gap - 1.5).abs() < 0.05, "gap {gap}");
    // a new Land re-positions and lands once ready
    r.op(OperatorOp::Land, WireLaw::JerkLimited)
        .expect("land after abort");
    r.until(Phase::Landing, 30.0);
    r.until(Phase::Touchdown, 20.0);
    let _ = (BODY_TARGET, BODY_FOLLOWER);
}

/// Safety's verdict while it holds for a silent guidance that was in `phase` flying `law`.
fn silent_verdict(phase: Phase, law: WireLaw) -> Verdict {
    Verdict {
        seq: 40,
        setpoint_seq: 812,
        setpoint_age_ns: 400_000_000,
        state: SafetyState::Hold as u8,
        reasons: perch_ipc::reason::GUIDANCE_SILENT,
        guidance_phase: phase as u8,
        guidance_law: law as u8,
        ..Default::default()
    }
}

/// Flies to mid-landing with `law`, then "kills" guidance: a new one replaces it (the world
/// keeps flying the last setpoint, as the vehicles fly safety's hold), and ticks it once.
fn restarted_mid_landing(law: WireLaw, landing_ticks: u32) -> Run {
    let mut r = Run::new();
    r.tick();
    r.op(OperatorOp::Start, law).expect("start");
    r.until(Phase::Ready, 30.0);
    r.op(OperatorOp::Land, law).expect("land");
    for _ in 0..landing_ticks {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Landing);
    kill_and_restart(&mut r);
    r
}

/// Guidance dies: for 1 s the vehicles fly safety's hold (the follower where it was, at rest),
/// then a new guidance starts and ticks once without publishing (as the process while it
/// decides).
fn kill_and_restart(r: &mut Run) {
    let mut hold = r.w.sp.expect("setpoints");
    let f = &mut hold.vehicles[BODY_FOLLOWER];
    (f.position, f.velocity, f.accel) = (r.w.p[BODY_FOLLOWER], [0.0; 3], [0.0; 3]);
    r.w.sp = Some(hold);
    for _ in 0..100 {
        r.w.step();
    }
    r.g = Guidance::new(&cfg());
    let _ = r.step();
    assert_eq!(r.g.phase(), Phase::Idle);
}

#[test]
fn a_restarted_guidance_takes_over_the_landing_and_lands() {
    // the interrupted landing flew jerk-limited; this guidance's configured law is another
    let mut r = restarted_mid_landing(WireLaw::JerkLimited, 80);
    assert_ne!(cfg().law, WireLaw::JerkLimited);
    let gap = r.w.p[0][2] - r.w.p[1][2] - 0.1;
    let k = r.k;
    let t = r.g.take_over(
        Some(&silent_verdict(Phase::Landing, WireLaw::JerkLimited)),
        k,
    );
    let TakeOver::Landing { law, z_r, .. } = t else {
        panic!("not taken over: {t:?}")
    };
    assert_eq!(law, WireLaw::JerkLimited);
    assert!((z_r - gap).abs() < 1e-9, "z_r(t0) {z_r} measured {gap}");
    assert!(gap > 0.3 && gap < 1.45, "mid-landing: gap {gap}");
    assert_eq!(r.g.phase(), Phase::Landing);
    assert_eq!(r.g.law().kind(), WireLaw::JerkLimited);
    // held while safety still says Hold: the follower's set-point is where it is (no jump)
    let before = r.w.p[1];
    for _ in 0..50 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Hold);
    let sp = r.w.sp.expect("setpoints");
    let f = sp.vehicles[BODY_FOLLOWER].position;
    let jump = (0..3)
        .map(|i| (f[i] - before[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(jump < 0.05, "set-point {f:?} vs follower at {before:?}");
    // safety sees setpoints again: Safe, and the landing goes on to touchdown and landed
    r.g.on_verdict(&Verdict::default()).expect("safe");
    r.until(Phase::Touchdown, 20.0);
    let rep = *r.g.last_report().expect("report");
    assert!((rep.z0_m - gap).abs() < 0.05, "{rep:?}");
    assert!(rep.touchdown_dz_r_mocap.abs() < 0.15, "{rep:?}");
    r.until(Phase::Landed, 1.0);
}

#[test]
fn a_restarted_guidance_positions_again_when_its_predecessor_was_positioning() {
    let mut r = Run::new();
    r.tick();
    r.op(OperatorOp::Start, WireLaw::BangBang).expect("start");
    for _ in 0..150 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Positioning);
    kill_and_restart(&mut r);
    let k = r.k;
    let v = silent_verdict(Phase::Positioning, WireLaw::BangBang);
    assert_eq!(r.g.take_over(Some(&v), k), TakeOver::Positioning);
    r.g.on_verdict(&Verdict::default()).expect("safe");
    r.until(Phase::Ready, 30.0);
    // and waits there for the operator
    for _ in 0..300 {
        r.tick();
    }
    assert_eq!(r.g.phase(), Phase::Ready);
}

#[test]
fn a_restarted_guidance_takes_nothing_over_without_the_evidence() {
    let landing = silent_verdict(Phase::Landing, WireLaw::BangZeroBang);
    let cases: Vec<(&str, Option<Verdict>, NoTakeOver)> = vec![
        ("no safety", None, NoTakeOver::NoVerdict),
        (
            "no setpoint seen",
            Some(Verdict {
                setpoint_age_ns: u64::MAX,
                ..landing
            }),
            NoTakeOver::NoSetpointSeen,
        ),
        (
            "aborted",
            Some(Verdict {
                state: SafetyState::Abort as u8,
                ..landing
            }),
            NoTakeOver::Aborted,
        ),
        (
            "another guidance publishing",
            Some(Verdict {
                state: SafetyState::Safe as u8,
                reasons: 0,
                ..landing
            }),
            NoTakeOver::GuidanceNotSilent,
        ),
        (
            "held for the cone only",
            Some(Verdict {
                reasons: perch_ipc::reason::CONE,
                ..landing
            }),
            NoTakeOver::GuidanceNotSilent,
        ),
        (
            "was idle",
            Some(silent_verdict(Phase::Idle, WireLaw::BangZeroBang)),
            NoTakeOver::NothingToTakeOver(Phase::Idle),
        ),
        (
            "was landed",
            Some(silent_verdict(Phase::Landed, WireLaw::BangZeroBang)),
            NoTakeOver::NothingToTakeOver(Phase::Landed),
        ),
        (
            "was aborting",
            Some(silent_verdict(Phase::Abort, WireLaw::BangZeroBang)),
            NoTakeOver::NothingToTakeOver(Phase::Abort),
        ),
    ];
    for (name, v, want) in cases {
        let mut r = restarted_mid_landing(WireLaw::BangZeroBang, 60);
        let k = r.k;
        assert_eq!(r.g.take_over(v.as_ref(), k), TakeOver::Idle(want), "{name}");
        assert_eq!(r.g.phase(), Phase::Idle, "{name}");
        // and it stays idle, holding
        for _ in 0..100 {
            r.tick();
        }
        assert_eq!(r.g.phase(), Phase::Idle, "{name}");
    }
    // a phase byte that is not a phase
    let mut r = restarted_mid_landing(WireLaw::BangZeroBang, 60);
    let k = r.k;
    let bad = Verdict {
        guidance_phase: 99,
        ..landing
    };
    assert!(matches!(
        r.g.take_over(Some(&bad), k),
        TakeOver::Idle(NoTakeOver::BadVerdict(_))
    ));
    // the follower not flying (disarmed: PX4 took over, or the link stopped it)
    let mut r = restarted_mid_landing(WireLaw::BangZeroBang, 60);
    r.w.armed[1] = false;
    r.g.on_vehicles(&r.w.status());
    let k = r.k;
    assert_eq!(
        r.g.take_over(Some(&landing), k),
        TakeOver::Idle(NoTakeOver::NotFlying)
    );
    // the follower measured below the platform (eq. 2)
    let mut r = restarted_mid_landing(WireLaw::BangZeroBang, 60);
    // (beside the platform: the world puts a follower over it on top of it)
    r.w.p[1] = [r.w.p[0][0] + 1.0, r.w.p[0][1], r.w.p[0][2] + 0.2];
    r.tick(); // (the frame of the next step shows it)
    let k = r.k;
    assert!(matches!(
        r.g.take_over(Some(&landing), k),
        TakeOver::Idle(NoTakeOver::BelowTarget(z)) if z < -0.1
    ));
    // an operator request came first
    let mut r = restarted_mid_landing(WireLaw::BangZeroBang, 60);
    r.op(OperatorOp::Start, WireLaw::BangZeroBang)
        .expect("start");
    r.tick();
    let k = r.k;
    assert_eq!(
        r.g.take_over(Some(&landing), k),
        TakeOver::Idle(NoTakeOver::NotIdle(Phase::Positioning))
    );
    // autostart lands by itself from the measured state
    let mut g = Guidance::new(&GuidanceConfig {
        autostart: true,
        ..cfg()
    });
    assert_eq!(
        g.take_over(Some(&landing), 0),
        TakeOver::Idle(NoTakeOver::Autostart)
    );
}
