//! Fault injection through the arena library: each kind changes what it should (frames, the
//! tracking flag, the pose, the follower's motion, the vision link) for its duration only.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

mod common;
use common::*;
use perch_arena::{Arena, FaultError, FaultSpec, InjectError, BODY_FOLLOWER, BODY_TARGET};
use perch_ipc::{FaultKind, FAULT_ALL_BODIES};

fn spec(kind: FaultKind, body: usize, ms: u32) -> FaultSpec {
    FaultSpec {
        kind,
        body: body as u8,
        duration_ms: ms,
        force_n: [0.0; 3],
    }
}

/// Runs `secs` and returns the frames made.
fn frames(a: &mut Arena, secs: f64) -> Vec<perch_arena::MocapSample> {
    a.take_frames();
    a.run_for(secs);
    a.take_frames()
}

#[test]
fn mocap_faults_alter_the_frames_for_their_duration_only() {
    let mut a = ideal_arena(3);
    // dropout: 200 ms without a frame (100 Hz: 20 frames), then frames again
    a.inject_fault(spec(FaultKind::MocapDropout, BODY_TARGET, 200))
        .unwrap();
    let made = a.frames_made();
    assert!(frames(&mut a, 0.195).is_empty());
    assert!(a.frames_made() - made >= 19, "the cameras' clock runs on");
    let after = frames(&mut a, 0.1);
    assert!(after.len() >= 9, "{} frames after the dropout", after.len());
    assert_eq!(a.faults().counters.frames_dropped, 20);

    // tracking lost on the follower only
    a.inject_fault(spec(FaultKind::TrackingLost, BODY_FOLLOWER, 100))
        .unwrap();
    let f = frames(&mut a, 0.05);
    assert!(f
        .iter()
        .all(|s| s.bodies[BODY_TARGET].tracked && !s.bodies[BODY_FOLLOWER].tracked));
    a.run_for(0.06);
    assert!(frames(&mut a, 0.05)
        .iter()
        .all(|s| s.bodies[BODY_FOLLOWER].tracked));

    // NaN on the target
    a.inject_fault(spec(FaultKind::NanPose, BODY_TARGET, 100))
        .unwrap();
    let f = frames(&mut a, 0.05);
    assert!(f.iter().all(|s| s.bodies[BODY_TARGET].position[2].is_nan()
        && s.bodies[BODY_FOLLOWER].position[2].is_finite()));
    a.run_for(0.06);

    // frozen: both bodies repeat one pose bit for bit while frames still count
    let mut noisy = Arena::new(perch_arena::ArenaConfig::default(), 4).unwrap();
    noisy.run_for(0.2);
    noisy
        .inject_fault(spec(FaultKind::Frozen, FAULT_ALL_BODIES as usize, 300))
        .unwrap();
    let f = frames(&mut noisy, 0.25);
    assert!(f.len() >= 20);
    assert!(f
        .windows(2)
        .all(|w| w[0].bodies == w[1].bodies && w[1].frame_number > w[0].frame_number));
    noisy.run_for(0.1);
    let f = frames(&mut noisy, 0.05);
    assert!(
        f.windows(2).all(|w| w[0].bodies != w[1].bodies),
        "noise again after the fault"
    );
}

#[test]
fn a_gust_pushes_the_hovering_follower_and_stops() {
    let mut a = ideal_arena(5);
    let i = BODY_FOLLOWER;
    let sys = a.px4(i).system_id;
    offboard_and_arm(&mut a, i);
    let p0 = a.bodies()[i].p;
    let hover = [p0.x, p0.y, -1.5];
    stream(&mut a, i, 6.0, |_| pos_sp(sys, hover), |_, _| {});
    let y0 = a.bodies()[i].p.y;
    let mut g = spec(FaultKind::Gust, i, 500);
    g.force_n = [0.0, 3.0, 0.0]; // about 0.4 g on ANT-R
    a.inject_fault(g).unwrap();
    assert_eq!(a.external_force(i), [0.0, 3.0, 0.0]);
    let mut max_dy = 0.0f64;
    stream(
        &mut a,
        i,
        0.6,
        |_| pos_sp(sys, hover),
        |a, _| max_dy = max_dy.max(a.bodies()[i].p.y - y0),
    );
    assert_eq!(a.external_force(i), [0.0; 3], "the gust ended");
    stream(&mut a, i, 8.0, |_| pos_sp(sys, hover), |_, _| {});
    let back = (a.bodies()[i].p.y - y0).abs();
    println!("gust 3 N east for 0.5 s on a hovering ANT-R: pushed {max_dy:.3} m, {back:.3} m off 8 s later");
    assert!(max_dy > 0.1, "pushed only {max_dy} m");
    assert!(back < max_dy / 3.0, "PX4 brings it back: {back} m off");
    let mut bad = spec(FaultKind::Gust, i, 500);
    bad.force_n = [f64::INFINITY, 0.0, 0.0];
    assert!(matches!(
        a.inject_fault(bad),
        Err(InjectError::Invalid(FaultError::Force(_)))
    ));
    assert_eq!(a.faults().counters.rejected, 1);
}

#[test]
fn a_link_cut_stops_the_vision_of_its_vehicle() {
    let mut a = ideal_arena(6);
    assert!(a.px4(BODY_FOLLOWER).position_valid());
    a.inject_fault(spec(FaultKind::LinkCut, BODY_FOLLOWER, 1000))
        .unwrap();
    assert!(a.link_cut(BODY_FOLLOWER) && !a.link_cut(BODY_TARGET));
    a.run_for(0.5);
    // EKF2_EV_TIMEOUT (0.3 s) without vision: the local position is invalid
    assert!(!a.px4(BODY_FOLLOWER).position_valid());
    assert!(a.px4(BODY_TARGET).position_valid());
    a.run_for(0.6);
    assert!(!a.link_cut(BODY_FOLLOWER));
    a.run_for(0.2);
    assert!(a.px4(BODY_FOLLOWER).position_valid(), "vision again");
}

#[test]
fn a_link_cut_silences_the_mavlink_wire_both_ways() {
    use perch_arena::MavWire;
    let cfg = perch_arena::ArenaConfig::default().ideal();
    let mut a = Arena::new(cfg.clone(), 7).unwrap();
    let mut wire = MavWire::new(&cfg);
    let heard = |a: &mut Arena, wire: &mut MavWire, secs: f64| {
        let end = a.sim_ns() + (secs * 1e9) as u64;
        let mut n = 0;
        while a.sim_ns() < end {
            wire.step(a);
            while wire.recv(BODY_FOLLOWER, a.sim_ns()).is_some() {
                n += 1;
            }
        }
        n
    };
    assert!(
        heard(&mut a, &mut wire, 1.5) > 10,
        "telemetry before the cut"
    );
    a.inject_fault(spec(FaultKind::LinkCut, BODY_FOLLOWER, 1000))
        .unwrap();
    // what was already on the way still arrives (a few ms of network), then nothing
    heard(&mut a, &mut wire, 0.05);
    assert_eq!(heard(&mut a, &mut wire, 0.9), 0, "silence during the cut");
    assert!(a.faults().counters.datagrams_cut > 10);
    assert!(
        heard(&mut a, &mut wire, 1.5) > 10,
        "telemetry after the cut"
    );
}
