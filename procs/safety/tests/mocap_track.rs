//! Frozen frames and impossible jumps, with boundary values.
#![allow(clippy::float_cmp)]

mod common;
use common::*;
use perch_ipc::{reason, Phase, SafetyState, BODY_FOLLOWER, BODY_TARGET};
use perch_safety::*;

fn lim(frozen_ms: u64) -> Limits {
    limits(&SafetyConfig {
        frozen_ms,
        jump_speed_mps: 4.0,
        jump_margin_m: 0.25,
        ..cfg()
    })
}

#[test]
fn frozen_boundary_per_body() {
    let l = lim(500);
    for body in [BODY_TARGET, BODY_FOLLOWER] {
        let mut tr = MocapTrack::new();
        // the other body moves a little every frame, this one never
        let at = |k: u64| {
            let mut f = noisy(k, T0 + k * 10 * MS, TGT, FOL);
            f.bodies[body] = pose(if body == BODY_TARGET { TGT } else { FOL });
            f
        };
        for k in 0..=50 {
            tr.on_frame(&at(k), T0 + k * 10 * MS, &l);
            assert_eq!(tr.details(), 0, "frame {k}: {} ms identical", k * 10);
        }
        assert_eq!(tr.frozen_ns(), 500 * MS, "exactly the limit passes");
        // 1 ns past the limit: frozen
        tr.on_frame(&at(51), T0 + 500 * MS + 1, &l);
        assert_eq!(tr.details(), detail::MOCAP_FROZEN);
        assert_eq!(detail::contract_bits(tr.details()), reason::MOCAP_FROZEN);
        assert!(!tr.plausible(body) && tr.plausible(1 - body));
        // a change of the attitude alone unfreezes it
        let mut f = at(52);
        f.bodies[body].quat_wxyz[3] = 1e-9;
        tr.on_frame(&f, T0 + 520 * MS, &l);
        assert_eq!(tr.details(), 0);
        assert_eq!(tr.frozen_ns(), 0);
    }
}

#[test]
fn frozen_check_off_and_untracked_bodies() {
    let mut tr = MocapTrack::new();
    let l = lim(0);
    for k in 0..200 {
        tr.on_frame(&frame(k, T0 + k * 10 * MS, TGT, FOL), T0 + k * 10 * MS, &l);
    }
    assert_eq!(tr.details(), 0, "frozen_ms = 0 is off");
    // an untracked body (Motive repeats its last pose, valid = 0) is not frozen: it is invalid
    let l = lim(500);
    let mut tr = MocapTrack::new();
    for k in 0..100 {
        let mut f = noisy(k, T0 + k * 10 * MS, TGT, FOL);
        f.bodies[BODY_FOLLOWER] = pose(FOL);
        f.bodies[BODY_FOLLOWER].valid = 0;
        tr.on_frame(&f, T0 + k * 10 * MS, &l);
    }
    assert_eq!(tr.details(), 0);
}

#[test]
fn frozen_in_the_supervisor_holds_as_mocap_frozen() {
    let c = SafetyConfig {
        frozen_ms: 500,
        ..cfg()
    };
    let mut s = Supervisor::new(&c).expect("valid");
    let mut last = None;
    for k in 0..=60u64 {
        let t = T0 + k * 10 * MS;
        s.on_frame(frame(k, t, TGT, FOL), t);
        s.on_setpoint(setpoint(k, t, Phase::Landing, TGT, FOL), t);
        last = Some((k, s.evaluate(t)));
        if k <= 50 {
            assert_eq!(
                state(&last.as_ref().expect("d").1),
                SafetyState::Safe,
                "{k}"
            );
        }
    }
    let d = last.expect("evaluated").1;
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::MOCAP_FROZEN);
    assert_eq!(d.details, detail::MOCAP_FROZEN);
    assert_eq!(d.measures.frozen_ns, 600 * MS);
}

#[test]
fn jump_boundary_and_recovery() {
    let l = lim(500);
    let mut tr = MocapTrack::new();
    let f0 = frame(1, T0, TGT, FOL);
    tr.on_frame(&f0, T0, &l);
    // 250 ms later: the allowance is 4 * 0.25 + 0.25 = 1.25 m (exact)
    let t1 = T0 + 250 * MS;
    let ok = [TGT[0] + 1.25, TGT[1], TGT[2]];
    tr.on_frame(&frame(2, t1, ok, FOL), t1, &l);
    assert_eq!(tr.details(), 0, "a step of exactly the allowance passes");
    assert_eq!(tr.jump_m(), 0.0);
    // from there, 250 ms later, a hair more than 1.25 m
    let t2 = t1 + 250 * MS;
    let hair = f64::from_bits(1.25f64.to_bits() + 1);
    let far = [ok[0], ok[1], ok[2] - hair];
    tr.on_frame(&frame(3, t2, ok, far), t2, &l);
    assert_eq!(tr.details(), detail::MOCAP_JUMP);
    assert_eq!(detail::contract_bits(tr.details()), reason::MOCAP_JUMP);
    assert!(tr.plausible(BODY_TARGET) && !tr.plausible(BODY_FOLLOWER));
    assert!(tr.jump_m() > 1.25);
    // the body stays over there: flagged while the allowance from the last plausible position
    // (FOL at T0) is below the distance, then accepted
    let dist =
        ((far[0] - FOL[0]).powi(2) + (far[1] - FOL[1]).powi(2) + (far[2] - FOL[2]).powi(2)).sqrt();
    let clears_after_s = (dist - 0.25) / 4.0; // from T0
    let mut k = 4;
    let mut t = t2;
    loop {
        t += 10 * MS;
        tr.on_frame(&noisy(k, t, ok, far), t, &l);
        let since = (t - T0) as f64 / 1e9;
        if tr.details() == 0 {
            assert!(
                since >= clears_after_s - 0.011,
                "cleared early at {since} s"
            );
            break;
        }
        assert!(
            since <= clears_after_s + 0.011,
            "still flagged at {since} s"
        );
        k += 1;
    }
}

#[test]
fn jump_track_restarts_when_time_goes_back() {
    let l = lim(500);
    let mut tr = MocapTrack::new();
    tr.on_frame(&frame(1, T0, TGT, FOL), T0, &l);
    // a replay looping: older stamp, far away; not a jump, a new track
    tr.on_frame(
        &frame(2, T0 - 1000 * MS, [9.0, 9.0, -1.0], FOL),
        T0 - 1000 * MS,
        &l,
    );
    assert_eq!(tr.details(), 0);
}

#[test]
fn a_jumped_target_is_not_held_to() {
    // the hold never anchors to, nor follows, a pose that jumped
    let c = SafetyConfig {
        jump_speed_mps: 4.0,
        jump_margin_m: 0.25,
        ..cfg()
    };
    let mut s = Supervisor::new(&c).expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    let t = T0 + 10 * MS;
    s.on_frame(frame(2, t, [3.0, 2.0, -1.5], FOL), t);
    let d = s.evaluate(t);
    assert_eq!(
        d.verdict.reasons,
        reason::MOCAP_JUMP | reason::GUIDANCE_SILENT
    );
    assert_eq!(d.details, detail::MOCAP_JUMP);
    let c = d.command.expect("a hold");
    assert_eq!(
        c.vehicles[BODY_TARGET].position, TGT,
        "the last plausible target"
    );
}
