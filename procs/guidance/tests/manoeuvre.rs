//! The manoeuvre end to end, pure and fast: synthetic frames from vehicles that track their
//! set-points (a first-order lag), synthetic vehicle status, operator requests.
#![allow(clippy::float_cmp)]

use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, LandRefused};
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
    fn tick(&mut self) {
        let f = self.w.step();
        self.g.on_vehicles(&self.w.status());
        let t = Tick {
            index: self.k,
            deadline_ns: 1_000_000 + self.k * 10_000_000,
            lateness_ns: 0,
            skipped: 0,
        };
        if let Some(sp) = self.g.tick(Some(&f), &t) {
            self.log.push(format!("{sp:?}"));
            self.w.sp = Some(sp);
        }
        // the link disarms the follower in touchdown
        if self.g.phase() == Phase::Touchdown {
            self.w.armed[1] = false;
        }
        self.k += 1;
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
    assert!((rep.z0_m - 1.5).abs() < 1e-6);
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
