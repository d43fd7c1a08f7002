//! Whole landings flown through the simulated arena as a library: no processes, no
//! sockets, far faster than real time, with [`perch_flight::Flight`] ungated (no safety): the
//! arena stands for the vehicles and Motive, perch-flight for the mocap process, the link
//! (vision 5 ms late, OFFBOARD and arming after 1 s of setpoints, the follower's disarm at
//! touchdown) and the operator. Guidance ticks every 10 ms of simulated time with the newest
//! frame. Launch-file values: [`perch_flight::guidance_config`].
#![allow(clippy::unwrap_used)]

use perch_arena::BODY_FOLLOWER;
use perch_arena::BODY_TARGET;
use perch_flight::Flight as Lib;
use perch_ipc::{Law as WireLaw, OperatorOp, Phase, SafetyState, Verdict};

/// The library flight, ungated (guidance's setpoints go out as they are), with this file's
/// assertions on its waits.
struct Flight(Lib);

impl std::ops::Deref for Flight {
    type Target = Lib;
    fn deref(&self) -> &Lib {
        &self.0
    }
}
impl std::ops::DerefMut for Flight {
    fn deref_mut(&mut self) -> &mut Lib {
        &mut self.0
    }
}

impl Flight {
    fn new(seed: u64) -> Self {
        let f = Lib::new(seed, None).unwrap();
        let cz = f.arena.contact_z_r();
        assert!((cz - 0.17).abs() < 1e-9, "the presets' contact z_r is {cz}");
        Self(f)
    }

    fn until(&mut self, what: &str, done: impl FnMut(&Lib) -> bool) {
        self.0.until(what, done).unwrap();
    }

    fn until_phase(&mut self, p: Phase) {
        self.0.until_phase(p).unwrap();
    }

    fn op(&mut self, op: OperatorOp, law: WireLaw) {
        self.0.op(op, law).unwrap();
    }

    /// Idle -> Start -> Ready, then Land(law): returns the sim time of t_0.
    fn start_landing(&mut self, law: WireLaw) -> f64 {
        self.0.to_ready(law).unwrap();
        let z0 = self.true_z_r();
        assert!((z0 - 1.5).abs() < 0.06, "z_r(t_0) = {z0:.3} m (truth)");
        let t0 = self.0.land(law).unwrap();
        assert_eq!(self.g.phase(), Phase::Landing);
        t0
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
        assert_eq!(self.refused, 0, "setpoints refused by the autopilots");
        assert_eq!(self.arm_refusals, 0, "OFFBOARD or arming refused");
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
        let t0 = f.start_landing(law);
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
    let t0 = f.start_landing(law);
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
    f.start_landing(law);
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
