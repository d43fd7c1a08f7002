//! Landing on a carrier that flies a path (`[guidance.carrier]`): a line and a circle, the
//! wait for a straight leg, a hold on the path and an abort along it. In a calm arena (no
//! turbulence: the figures under disturbances are `perch trials --carrier-path`'s).
#![allow(clippy::unwrap_used)]

use perch_flight::{guidance_config, safety_config, Flight};
use perch_guidance::PathKind;
use perch_ipc::{Law, OperatorOp, Phase, BODY_FOLLOWER, BODY_TARGET};

fn flight_gated(path: PathKind, speed: f64, gated: bool) -> Flight {
    let mut g = guidance_config(0.17);
    g.carrier.path = path;
    g.carrier.speed_mps = speed;
    let mut a = perch_arena::ArenaConfig::default();
    a.physics.turbulence = false;
    let s = safety_config(0.17);
    Flight::with_configs(a, g, 11, gated.then_some(&s)).unwrap()
}

fn flight(path: PathKind, speed: f64) -> Flight {
    flight_gated(path, speed, true)
}

fn carrier_speed(f: &Flight) -> f64 {
    let v = f.arena.truth().bodies[BODY_TARGET].velocity;
    v[0].hypot(v[1])
}

/// Ready, Land, and an operator Abort `secs` into the landing.
fn abort_after(f: &mut Flight, secs: f64) {
    f.to_ready(Law::JerkLimited).unwrap();
    f.op(OperatorOp::Land, Law::JerkLimited).unwrap();
    f.until("the landing starts", |f| f.g.phase() == Phase::Landing)
        .unwrap();
    f.for_s(secs, |_| {});
    f.op(OperatorOp::Abort, Law::JerkLimited).unwrap();
}

/// Lands and returns (H_tf at the first true contact, the truth's off-platform flag).
fn land(f: &mut Flight) -> (f64, bool) {
    f.until("touchdown or abort", |f| {
        f.arena.truth().touchdown_sim_ns > 0 || matches!(f.g.phase(), Phase::Abort)
    })
    .unwrap();
    let h = f.true_h_tf();
    f.until("touchdown", |f| {
        matches!(f.g.phase(), Phase::Touchdown | Phase::Landed | Phase::Abort)
    })
    .unwrap();
    assert_ne!(f.g.phase(), Phase::Abort);
    (h, f.arena.truth().off_platform != 0)
}

#[test]
fn a_landing_on_a_line_waits_for_a_straight_leg_and_lands_on_the_platform() {
    let mut f = flight(PathKind::Line, 1.0);
    f.to_ready(Law::JerkLimited).unwrap();
    // ready: the carrier sets off from rest at the hover point
    f.for_s(2.0, |_| {});
    assert!(
        carrier_speed(&f) > 0.8,
        "the carrier flies: {}",
        carrier_speed(&f)
    );
    // 2 s into the first leg (4 m at 1 m/s: braking from 4 s) the landing cannot fit: it waits
    f.op(OperatorOp::Land, Law::JerkLimited).unwrap();
    f.for_s(1.0, |_| {});
    assert_eq!(
        f.g.phase(),
        Phase::Ready,
        "the landing waits for the next leg"
    );
    f.until("the landing starts", |f| f.g.phase() == Phase::Landing)
        .unwrap();
    // it started at the reversal, the whole return leg ahead (the line runs 4 m either side
    // of the hover point)
    let p = f.arena.truth().bodies[BODY_TARGET].position;
    assert!(p[0] > 3.5, "at the north end: {p:?}");
    let (h, off) = land(&mut f);
    assert!(!off, "on the platform");
    assert!(h < 0.12, "H_tf at contact {h}");
    // the carrier flies on with the follower on its deck
    f.for_s(1.0, |_| {});
    assert!(carrier_speed(&f) > 0.5);
    let z = f.true_z_r();
    assert!(z.abs() < 0.02, "still on the deck: z_r {z}");
}

#[test]
fn a_landing_on_a_circle_lands_on_the_platform() {
    let mut f = flight(PathKind::Circle, 0.5);
    f.to_ready(Law::JerkLimited).unwrap();
    f.for_s(3.0, |_| {});
    f.op(OperatorOp::Land, Law::JerkLimited).unwrap();
    f.for_s(0.05, |_| {});
    assert_eq!(
        f.g.phase(),
        Phase::Landing,
        "a circle has no reversal to wait for"
    );
    let (h, off) = land(&mut f);
    assert!(!off && h < 0.12, "H_tf at contact {h}, off {off}");
}

#[test]
fn a_hold_stops_the_carrier_on_its_path_and_it_sets_off_again() {
    let mut f = flight(PathKind::Line, 1.0);
    f.to_ready(Law::JerkLimited).unwrap();
    f.for_s(2.0, |_| {});
    f.op(OperatorOp::Hold, Law::JerkLimited).unwrap();
    f.for_s(5.0, |_| {});
    assert!(carrier_speed(&f) < 0.1, "held: {}", carrier_speed(&f));
    let held_at = f.arena.truth().bodies[BODY_TARGET].position;
    f.op(OperatorOp::Resume, Law::JerkLimited).unwrap();
    f.for_s(1.5, |_| {});
    let p = f.arena.truth().bodies[BODY_TARGET].position;
    assert!(carrier_speed(&f) > 0.5, "off again: {}", carrier_speed(&f));
    // from where it stopped, no jump ahead to where the path would have been
    assert!((p[0] - held_at[0]).abs() < 1.5, "{held_at:?} -> {p:?}");
}

/// Guidance's own abort (no contact in time, or here the operator's with no safety gate):
/// the carrier flies on, the follower climbs up and back along its path.
#[test]
fn an_abort_on_the_moving_carrier_climbs_up_and_back_along_its_path() {
    let mut f = flight_gated(PathKind::Line, 1.0, false);
    abort_after(&mut f, 1.5);
    let mut max_across: f64 = 0.0;
    let mut min_z_r = f64::INFINITY;
    // the most behind the carrier along its direction of motion
    let mut behind: f64 = 0.0;
    let mut fastest: f64 = 0.0;
    f.for_s(3.5, |f| {
        fastest = fastest.max(carrier_speed(f));
        let b = f.arena.truth().bodies;
        let (c, fo) = (b[BODY_TARGET], b[BODY_FOLLOWER]);
        // the line runs north-south: across it is east
        max_across = max_across.max((fo.position[1] - c.position[1]).abs());
        min_z_r = min_z_r.min(f.true_z_r());
        if c.velocity[0].abs() > 0.5 {
            behind = behind.min((fo.position[0] - c.position[0]) * c.velocity[0].signum());
        }
    });
    assert_eq!(f.g.phase(), Phase::Abort);
    assert!(fastest > 0.8, "the carrier flies on: {fastest} m/s at most");
    assert!(
        max_across < 0.15,
        "never across the path: {max_across} m east-west"
    );
    // (guidance's abort brakes the descent at the ramps' 0.5 m/s², as over a hovering carrier)
    assert!(min_z_r > 0.05, "never down to the deck: z_r {min_z_r}");
    assert!(
        behind < -0.5,
        "behind the carrier along its path: {behind} m"
    );
    f.for_s(1.5, |_| {});
    assert!(f.true_z_r() > 1.0, "up: z_r {}", f.true_z_r());
}

/// Safety's abort (the operator's, through the gate) trusts no path: the carrier holds where
/// it was last approved and the follower climbs straight above it, never across the track.
#[test]
fn safetys_abort_stops_the_carrier_and_climbs_the_follower_straight_up() {
    let mut f = flight(PathKind::Line, 1.0);
    abort_after(&mut f, 1.5);
    let mut max_across: f64 = 0.0;
    let mut min_z_r = f64::INFINITY;
    f.for_s(5.0, |f| {
        let b = f.arena.truth().bodies;
        max_across =
            max_across.max((b[BODY_FOLLOWER].position[1] - b[BODY_TARGET].position[1]).abs());
        min_z_r = min_z_r.min(f.true_z_r());
    });
    assert!(max_across < 0.15, "never across the path: {max_across} m");
    assert!(min_z_r > 0.3, "never down to the deck: z_r {min_z_r}");
    assert!(
        carrier_speed(&f) < 0.15,
        "the carrier stopped: {}",
        carrier_speed(&f)
    );
    assert!(f.true_z_r() > 1.0, "up: z_r {}", f.true_z_r());
}
