//! The checks, the hysteresis, the states and the commands, with boundary values.
//!
//! The limits used here are exact in binary floating point (q = 0.25, margin = 0.0625, limits
//! of 5 m/s and 5 m/s² reached by 3-4-5 vectors), so "exactly at the bound" is exact.

// exact comparisons are the point here: boundary values and bit-identical passthrough
#![allow(clippy::float_cmp)]

use perch_common::PipelineFile;
use perch_ipc::{
    reason, BodyPose, CommandSource, MocapFrame, OperatorOp, OperatorRequest, Phase, SafetyState,
    Setpoint, BODY_FOLLOWER, BODY_TARGET,
};
use perch_safety::*;
use proptest::prelude::*;

const MS: u64 = 1_000_000;
const T0: u64 = 1_000_000_000_000;

fn cfg() -> SafetyConfig {
    SafetyConfig {
        cone_m: 0.5,
        cone_q: 0.25,
        cone_margin_m: 0.0625,
        frame_stale_ms: 100,
        setpoint_deadline_ms: 25,
        setpoint_period_ms: 20,
        max_velocity_mps: 5.0,
        max_accel_mps2: 5.0,
        abort_separation_m: 1.5,
        // these scenarios move bodies between frames stamped at the same instant (a teleport the
        // jump check rightly flags); the jump check has its own tests (tests/mocap_track.rs)
        jump_margin_m: 100.0,
        // and they repeat exact poses for longer than the frozen check allows (its own tests
        // are in tests/mocap_track.rs too)
        frozen_ms: 0,
        ..SafetyConfig::default()
    }
}

fn sup() -> Supervisor {
    Supervisor::new(&cfg()).expect("valid config")
}

fn limits() -> Limits {
    Limits::from_config(&cfg()).expect("valid config")
}

fn pose(p: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

fn frame(seq: u64, capture_ns: u64, t: [f64; 3], f: [f64; 3]) -> MocapFrame {
    MocapFrame {
        seq,
        frame_number: seq,
        capture_ns,
        receive_ns: capture_ns + MS,
        publish_ns: capture_ns + MS,
        bodies: [pose(t), pose(f)],
    }
}

/// A landing setpoint: target at `t`, follower at `f`, z_r^o = D_t - D_f, published at `pub_ns`.
fn setpoint(seq: u64, pub_ns: u64, t: [f64; 3], f: [f64; 3]) -> Setpoint {
    let mut s = Setpoint {
        seq,
        tick: seq * 2,
        tick_ns: pub_ns - MS / 2,
        publish_ns: pub_ns,
        frame_seq: seq,
        frame_capture_ns: pub_ns - 3 * MS,
        phase: Phase::Landing as u8,
        law: 1,
        ..Default::default()
    };
    s.vehicles[BODY_TARGET].position = t;
    s.vehicles[BODY_FOLLOWER].position = f;
    s.vehicles[BODY_TARGET].yaw = 0.25;
    s.vehicles[BODY_FOLLOWER].yaw = -0.5;
    for v in &mut s.vehicles {
        v.valid = 1;
        v.type_mask = 2048;
    }
    s.reference.z_r = t[2] - f[2];
    s.reference.dz_r = -0.25;
    s.reference.u = 0.125;
    s
}

const TGT: [f64; 3] = [1.0, 2.0, -1.5];
const FOL: [f64; 3] = [1.0, 2.0, -2.5]; // z_r = 1: H_b = 0.5 * 1 + 0.25 = 0.75

/// A supervisor fed a good frame and a good setpoint at `now`.
fn healthy(now: u64) -> Supervisor {
    let mut s = sup();
    s.on_frame(frame(1, now - 5 * MS, TGT, FOL), now);
    s.on_setpoint(setpoint(1, now - MS, TGT, FOL), now);
    s
}

fn state(d: &Decision) -> SafetyState {
    SafetyState::try_from(d.verdict.state).expect("state")
}

fn op(op: OperatorOp) -> OperatorRequest {
    OperatorRequest {
        id: 1,
        publish_ns: T0,
        op: op as u8,
        law: 0,
        feed_forward: 0,
        _pad: [0; 5],
    }
}

// ---- the cone: eqs. 27-29 ------------------------------------------------------------------

#[test]
fn cone_figures_follow_eqs_27_28() {
    assert_eq!(h_tf(&[0.0, 0.0, -1.0], &[3.0, 4.0, -9.0]), 5.0);
    assert_eq!(h_b(0.5, 0.25, 1.0), 0.75);
    assert_eq!(h_b(0.5, 0.25, 0.0), 0.25);
    assert_eq!(z_r(&[0.0, 0.0, -1.5], &[0.0, 0.0, -2.5]), 1.0);
    let f = frame(1, T0, [0.0, 0.0, -1.5], [0.0, 0.75, -2.5]);
    assert_eq!(cone_figures(&f, &limits()), Some((0.75, 0.75, 1.0)));
    let mut untracked = f;
    untracked.bodies[BODY_FOLLOWER].valid = 0;
    assert_eq!(cone_figures(&untracked, &limits()), None);
    // H_b on the gap above contact (the paper's z_r is 0 at contact): with the origins 0.25 m
    // apart at contact, H_b = q there and m * 0.75 + q one metre up; z_r is still the origins'
    let contact = Limits::from_config(&SafetyConfig {
        contact_z_r_m: 0.25,
        ..cfg()
    })
    .expect("valid");
    let at_contact = frame(1, T0, [0.0, 0.0, -1.5], [0.0, 0.125, -1.75]);
    let (h, hb, zr) = cone_figures(&at_contact, &contact).expect("tracked");
    assert_eq!((h, zr), (0.125, 0.25));
    assert_eq!(hb, cfg().cone_q, "H_b = q at touchdown");
    let (_, hb, _) = cone_figures(&f, &contact).expect("tracked");
    assert_eq!(hb, cfg().cone_m * 0.75 + cfg().cone_q);
}

#[test]
fn cone_test_is_strict_and_has_hysteresis() {
    let (hb, m) = (0.75f64, 0.0625f64);
    let below = f64::from_bits(hb.to_bits() - 1); // the largest double below H_b
    assert!(
        !cone_outside(false, below, hb, m),
        "H_tf < H_b is safe (eq. 29)"
    );
    assert!(cone_outside(false, hb, hb, m), "H_tf = H_b is not safe");
    // once outside: inside again only below H_b - margin (strictly)
    assert!(cone_outside(true, below, hb, m));
    assert!(cone_outside(true, hb - m, hb, m));
    let below_margin = f64::from_bits((hb - m).to_bits() - 1);
    assert!(!cone_outside(true, below_margin, hb, m));
    // NaN is outside, whatever the past
    assert!(cone_outside(false, f64::NAN, hb, m));
    assert!(cone_outside(false, 0.1, f64::NAN, m));
}

#[test]
fn cone_boundary_in_the_supervisor() {
    // the target at the origin of N, E so that H_tf is exactly the follower's offset
    let now = T0;
    let t = [0.0, 0.0, -1.5];
    let mut s = sup();
    s.on_setpoint(setpoint(1, now, t, [0.0, 0.0, -2.5]), now);
    let below = f64::from_bits(0.75f64.to_bits() - 1);
    s.on_frame(frame(2, now, t, [0.0, below, -2.5]), now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Safe, "{:?}", d.verdict);
    assert_eq!(d.verdict.h_tf, below);
    // exactly on the bound: outside
    s.on_frame(frame(3, now, t, [0.0, -0.75, -2.5]), now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::CONE);
    assert_eq!(d.verdict.h_tf, 0.75);
    assert_eq!(d.verdict.h_b, 0.75);
    assert_eq!(d.verdict.z_r, 1.0);
}

#[test]
fn cone_hysteresis_stops_flicker() {
    let now = T0;
    let mut s = healthy(now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
    let at = |s: &mut Supervisor, seq: u64, e: f64| {
        let t = now + seq * 10 * MS;
        s.on_frame(frame(seq, t, TGT, [1.0, 2.0 + e, -2.5]), t);
        s.on_setpoint(setpoint(seq, t, TGT, FOL), t);
        s.evaluate(t)
    };
    // out at 0.8, then noise straddling H_b = 0.75 and down to H_b - margin = 0.6875: held
    let mut changes = 0;
    for (i, e) in [0.8, 0.74, 0.76, 0.70, 0.749, 0.6875]
        .into_iter()
        .enumerate()
    {
        let d = at(&mut s, 2 + i as u64, e);
        assert_eq!(state(&d), SafetyState::Hold, "H_tf = {e}");
        assert_eq!(d.verdict.reasons, reason::CONE);
        changes += d.change.is_some_and(|c| c.state_changed()) as u32;
    }
    assert_eq!(changes, 1, "one change into Hold, no flicker");
    // below H_b - margin: safe again
    let d = at(&mut s, 10, 0.6874);
    assert_eq!(state(&d), SafetyState::Safe);
    assert!(d
        .change
        .is_some_and(|c| c.state_changed() && c.from == SafetyState::Hold));
}

#[test]
fn cone_only_in_the_descent_phases() {
    let now = T0;
    let mut s = sup();
    s.on_frame(frame(1, now, TGT, [3.0, 2.0, -2.5]), now); // 2 m off, H_b = 0.75
    let mut sp = setpoint(1, now, TGT, FOL);
    for (p, held) in [
        (Phase::Idle, false),
        (Phase::Positioning, false),
        (Phase::Ready, false),
        (Phase::Landing, true),
        (Phase::Hold, true),
        (Phase::Touchdown, true),
        (Phase::Landed, false),
    ] {
        sp.phase = p as u8;
        s.on_setpoint(sp, now);
        let d = s.evaluate(now);
        assert_eq!(d.verdict.reasons == reason::CONE, held, "{p}");
        assert_eq!(d.verdict.h_tf, 2.0, "figures reported in {p}");
    }
    // configurable
    let c = SafetyConfig {
        cone_phases: vec!["positioning".into()],
        ..cfg()
    };
    let l = Limits::from_config(&c).expect("valid");
    assert!(l.cone_enforced_in(Phase::Positioning));
    assert!(!l.cone_enforced_in(Phase::Landing));
}

#[test]
fn cone_keeps_its_outcome_while_mocap_is_unusable() {
    let now = T0;
    let mut s = healthy(now);
    s.on_frame(frame(2, now, TGT, [1.0, 3.0, -2.5]), now);
    assert_eq!(s.evaluate(now).verdict.reasons, reason::CONE);
    // the follower drops out of tracking while back over the target: cone stays latched
    let mut f = frame(3, now, TGT, FOL);
    f.bodies[BODY_FOLLOWER].valid = 0;
    s.on_frame(f, now);
    let d = s.evaluate(now);
    assert_eq!(d.verdict.reasons, reason::CONE | reason::MOCAP_INVALID);
    assert!(d.verdict.h_tf.is_nan() && d.verdict.h_b.is_nan() && d.verdict.z_r.is_nan());
    s.on_frame(frame(4, now, TGT, FOL), now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
}

// ---- mocap ---------------------------------------------------------------------------------

#[test]
fn mocap_no_frame_is_stale() {
    let l = limits();
    assert_eq!(mocap_reasons(None, T0, &l), reason::MOCAP_STALE);
    let mut s = sup();
    s.on_setpoint(setpoint(1, T0, TGT, FOL), T0);
    let d = s.evaluate(T0);
    assert_eq!(d.verdict.reasons, reason::MOCAP_STALE);
    assert_eq!(d.verdict.frame_age_ns, u64::MAX);
    assert_eq!(d.verdict.frame_seq, 0);
}

#[test]
fn mocap_age_boundary() {
    let l = limits();
    let f = frame(1, T0, TGT, FOL);
    assert_eq!(mocap_reasons(Some((&f, T0)), T0 + 100 * MS, &l), 0);
    assert_eq!(
        mocap_reasons(Some((&f, T0)), T0 + 100 * MS + 1, &l),
        reason::MOCAP_STALE
    );
    // a capture stamp in the future is age 0, not a wrap-around
    assert_eq!(mocap_reasons(Some((&f, T0)), T0 - MS, &l), 0);
    // through the supervisor, age counted from the capture time
    let mut s = healthy(T0);
    let now = T0 - 5 * MS + 100 * MS;
    s.on_setpoint(setpoint(2, now, TGT, FOL), now);
    let d = s.evaluate(now);
    assert_eq!(d.verdict.reasons, 0);
    assert_eq!(d.verdict.frame_age_ns, 100 * MS);
    let d = s.evaluate(now + 1);
    assert_eq!(d.verdict.reasons, reason::MOCAP_STALE);
}

#[test]
fn mocap_frame_time_falls_back() {
    let mut f = frame(1, T0, TGT, FOL);
    assert_eq!(frame_time_ns(&f, 7), T0);
    f.capture_ns = 0;
    assert_eq!(frame_time_ns(&f, 7), T0 + MS);
    f.receive_ns = 0;
    f.publish_ns = 5;
    assert_eq!(frame_time_ns(&f, 7), 5);
    f.publish_ns = 0;
    assert_eq!(frame_time_ns(&f, 7), 7);
}

#[test]
fn mocap_invalid_and_nonfinite_bodies() {
    let l = limits();
    for body in [BODY_TARGET, BODY_FOLLOWER] {
        let mut f = frame(1, T0, TGT, FOL);
        f.bodies[body].valid = 0;
        assert_eq!(mocap_reasons(Some((&f, T0)), T0, &l), reason::MOCAP_INVALID);
        for (what, bad) in [
            ("nan", f64::NAN),
            ("inf", f64::INFINITY),
            ("-inf", f64::NEG_INFINITY),
        ] {
            let mut f = frame(1, T0, TGT, FOL);
            f.bodies[body].position[2] = bad;
            assert_eq!(
                mocap_reasons(Some((&f, T0)), T0, &l),
                reason::MOCAP_NONFINITE,
                "{what} in position"
            );
            let mut f = frame(1, T0, TGT, FOL);
            f.bodies[body].quat_wxyz[3] = bad;
            assert_eq!(
                mocap_reasons(Some((&f, T0)), T0, &l),
                reason::MOCAP_NONFINITE
            );
            let mut f = frame(1, T0, TGT, FOL);
            f.bodies[body].velocity[0] = bad;
            assert_eq!(
                mocap_reasons(Some((&f, T0)), T0, &l),
                reason::MOCAP_NONFINITE
            );
        }
    }
    // all at once
    let mut f = frame(1, T0, TGT, FOL);
    f.bodies[0].valid = 0;
    f.bodies[1].position[0] = f64::NAN;
    assert_eq!(
        mocap_reasons(Some((&f, T0)), T0 + 101 * MS, &l),
        reason::MOCAP_STALE | reason::MOCAP_INVALID | reason::MOCAP_NONFINITE
    );
}

// ---- guidance ------------------------------------------------------------------------------

#[test]
fn guidance_silent_boundary() {
    let l = limits();
    assert_eq!(setpoint_reasons(None, T0, &l), reason::GUIDANCE_SILENT);
    let sp = setpoint(1, T0, TGT, FOL);
    assert_eq!(setpoint_reasons(Some((&sp, T0)), T0 + 25 * MS, &l), 0);
    assert_eq!(
        setpoint_reasons(Some((&sp, T0)), T0 + 25 * MS + 1, &l),
        reason::GUIDANCE_SILENT
    );
    let mut s = sup();
    assert!(s.guidance_silent(T0));
    assert_eq!(s.silent_at_ns(), None);
    s.on_setpoint(sp, T0 + 3 * MS); // received 3 ms after it was published
    assert!(!s.guidance_silent(T0 + 25 * MS));
    assert!(s.guidance_silent(T0 + 25 * MS + 1));
    assert_eq!(s.silent_at_ns(), Some(T0 + 25 * MS + 1));
    assert_eq!(s.next_setpoint_due_ns(), Some(T0 + 20 * MS));
}

#[test]
fn the_verdict_tells_a_restarted_guidance_where_the_landing_stood() {
    let mut s = sup();
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    let d = s.evaluate(T0);
    assert_eq!(d.verdict.setpoint_age_ns, u64::MAX);
    assert_eq!((d.verdict.setpoint_seq, d.verdict.guidance_phase), (0, 0));
    let mut sp = setpoint(7, T0, TGT, FOL);
    sp.law = perch_ipc::Law::JerkLimited as u8;
    s.on_setpoint(sp, T0);
    assert_eq!(s.evaluate(T0 + MS).verdict.state, SafetyState::Safe as u8);
    // guidance dies: the hold's verdict still names the phase and law it was flying
    s.on_frame(frame(2, T0 + 40 * MS, TGT, FOL), T0 + 40 * MS);
    let v = s.evaluate(T0 + 40 * MS).verdict;
    assert_eq!(v.state, SafetyState::Hold as u8);
    assert_eq!(v.reasons, reason::GUIDANCE_SILENT);
    assert_eq!(v.setpoint_seq, 7);
    assert_eq!(v.guidance_phase, Phase::Landing as u8);
    assert_eq!(v.guidance_law, perch_ipc::Law::JerkLimited as u8);
}

#[test]
fn a_stale_setpoint_on_arrival_is_silence() {
    // e.g. the history sample a restarted safety gets: published long ago
    let now = T0;
    let mut s = sup();
    s.on_frame(frame(1, now, TGT, FOL), now);
    s.on_setpoint(setpoint(1, now - 500 * MS, TGT, FOL), now);
    let d = s.evaluate(now);
    assert_eq!(d.verdict.reasons, reason::GUIDANCE_SILENT);
    assert_eq!(d.verdict.setpoint_age_ns, 500 * MS);
    assert_eq!(
        d.command.expect("a hold").source,
        CommandSource::SafetyHold as u8
    );
    // a setpoint without a publish stamp counts from its arrival
    let mut sp = setpoint(2, now, TGT, FOL);
    sp.publish_ns = 0;
    s.on_setpoint(sp, now);
    assert_eq!(
        s.evaluate(now + 25 * MS).verdict.reasons & reason::GUIDANCE_SILENT,
        0
    );
}

#[test]
fn guidance_nonfinite() {
    let l = limits();
    let check = |f: &dyn Fn(&mut Setpoint)| {
        let mut sp = setpoint(1, T0, TGT, FOL);
        f(&mut sp);
        setpoint_reasons(Some((&sp, T0)), T0, &l)
    };
    for v in [BODY_TARGET, BODY_FOLLOWER] {
        assert_eq!(
            check(&|s| s.vehicles[v].position[0] = f64::NAN),
            reason::SETPOINT_NONFINITE
        );
        assert_eq!(
            check(&|s| s.vehicles[v].yaw = f64::INFINITY),
            reason::SETPOINT_NONFINITE
        );
        // NaN is not "over the limit", it is non-finite
        assert_eq!(
            check(&|s| s.vehicles[v].velocity[1] = f64::NAN),
            reason::SETPOINT_NONFINITE
        );
        assert_eq!(
            check(&|s| s.vehicles[v].accel[2] = f64::NEG_INFINITY),
            reason::SETPOINT_NONFINITE | reason::SETPOINT_LIMITS
        );
    }
    assert_eq!(
        check(&|s| s.reference.u = f64::NAN),
        reason::SETPOINT_NONFINITE
    );
    assert_eq!(
        check(&|s| s.reference.jerk = f64::INFINITY),
        reason::SETPOINT_NONFINITE
    );
    // a NaN z_r^o is non-finite, not "below target"
    assert_eq!(
        check(&|s| s.reference.z_r = f64::NAN),
        reason::SETPOINT_NONFINITE
    );
}

#[test]
fn guidance_limits_boundary() {
    let l = limits();
    let check = |f: &dyn Fn(&mut Setpoint)| {
        let mut sp = setpoint(1, T0, TGT, FOL);
        f(&mut sp);
        setpoint_reasons(Some((&sp, T0)), T0, &l)
    };
    for v in [BODY_TARGET, BODY_FOLLOWER] {
        // norm exactly 5 (3-4-5) passes; a hair over fails
        assert_eq!(check(&|s| s.vehicles[v].velocity = [3.0, 0.0, 4.0]), 0);
        assert_eq!(check(&|s| s.vehicles[v].velocity = [-3.0, -4.0, 0.0]), 0);
        assert_eq!(
            check(&|s| s.vehicles[v].velocity = [3.0, 0.0, 4.000001]),
            reason::SETPOINT_LIMITS
        );
        assert_eq!(check(&|s| s.vehicles[v].accel = [0.0, 4.0, -3.0]), 0);
        assert_eq!(
            check(&|s| s.vehicles[v].accel = [0.0, 4.0, -3.000001]),
            reason::SETPOINT_LIMITS
        );
        // checked even when the type_mask says PX4 ignores them
        assert_eq!(
            check(&|s| {
                s.vehicles[v].type_mask = 2552;
                s.vehicles[v].velocity = [0.0, 0.0, 6.0];
            }),
            reason::SETPOINT_LIMITS
        );
    }
}

#[test]
fn guidance_below_target_and_invalid() {
    let l = limits();
    let check = |f: &dyn Fn(&mut Setpoint)| {
        let mut sp = setpoint(1, T0, TGT, FOL);
        f(&mut sp);
        setpoint_reasons(Some((&sp, T0)), T0, &l)
    };
    assert_eq!(check(&|s| s.reference.z_r = 0.0), 0, "touchdown: z_r^o = 0");
    assert_eq!(check(&|s| s.reference.z_r = -0.0), 0);
    assert_eq!(check(&|s| s.reference.z_r = -1e-12), reason::BELOW_TARGET);
    for v in [BODY_TARGET, BODY_FOLLOWER] {
        assert_eq!(
            check(&|s| s.vehicles[v].valid = 0),
            reason::SETPOINT_INVALID
        );
    }
    assert_eq!(check(&|s| s.phase = 8), reason::SETPOINT_INVALID);
    assert_ne!(
        reason::SETPOINT_INVALID,
        reason::SETPOINT_NONFINITE,
        "a bit of its own"
    );
    assert_eq!(check(&|s| s.phase = Phase::Abort as u8), 0);
}

#[test]
fn guidance_reasons_hold_the_vehicles() {
    let now = T0;
    let mut s = healthy(now);
    let mut sp = setpoint(2, now, TGT, FOL);
    sp.vehicles[BODY_FOLLOWER].velocity = [0.0, 0.0, 9.0];
    s.on_setpoint(sp, now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::SETPOINT_LIMITS);
    let c = d.command.expect("a hold");
    assert_eq!(c.source, CommandSource::SafetyHold as u8);
    assert_eq!(
        c.vehicles[BODY_FOLLOWER].velocity, [0.0; 3],
        "the bad setpoint is not sent"
    );
    assert_eq!(d.verdict.setpoint_seq, 2);
}

// ---- operator ------------------------------------------------------------------------------

#[test]
fn operator_hold_resume_abort() {
    let now = T0;
    let mut s = healthy(now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);

    assert_eq!(s.on_operator(&op(OperatorOp::Hold)), Ok(OperatorOp::Hold));
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::OPERATOR_HOLD);
    assert_eq!(
        s.on_operator(&op(OperatorOp::Resume)),
        Ok(OperatorOp::Resume)
    );
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);

    // Land is guidance's business
    assert_eq!(s.on_operator(&op(OperatorOp::Land)), Ok(OperatorOp::Land));
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);

    // Abort latches over good inputs, over a later Hold and Resume; a Land (or Start) clears it
    // (not recoverable in this landing, a new landing needs an operator command)
    s.on_operator(&op(OperatorOp::Abort)).expect("abort");
    for i in 0..5u64 {
        let t = now + i * 20 * MS;
        s.on_frame(frame(10 + i, t, TGT, FOL), t);
        s.on_setpoint(setpoint(10 + i, t, TGT, FOL), t);
        let d = s.evaluate(t);
        assert_eq!(state(&d), SafetyState::Abort);
        assert_eq!(d.verdict.reasons, reason::OPERATOR_ABORT);
        assert_eq!(
            d.command.expect("abort").source,
            CommandSource::SafetyAbort as u8
        );
    }
    s.on_operator(&op(OperatorOp::Hold)).expect("hold");
    let d = s.evaluate(now + 100 * MS);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_eq!(
        d.verdict.reasons,
        reason::OPERATOR_ABORT | reason::OPERATOR_HOLD
    );
    // Resume clears the operator hold only
    s.on_operator(&op(OperatorOp::Resume)).expect("resume");
    let d = s.evaluate(now + 80 * MS);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_eq!(d.verdict.reasons, reason::OPERATOR_ABORT);
    // Land clears the abort
    s.on_operator(&op(OperatorOp::Land)).expect("land");
    assert_eq!(state(&s.evaluate(now + 80 * MS)), SafetyState::Safe);
}

#[test]
fn operator_bad_op_is_rejected() {
    let mut s = healthy(T0);
    let mut r = op(OperatorOp::Abort);
    r.op = 9;
    r.id = 42;
    let e = s.on_operator(&r).expect_err("bad op");
    assert_eq!(e.id, 42);
    assert!(
        e.to_string().contains("42") && e.to_string().contains("OperatorOp"),
        "{e}"
    );
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe, "nothing applied");
}

// ---- the commands --------------------------------------------------------------------------

#[test]
fn safe_passes_the_setpoint_unchanged() {
    let now = T0;
    let mut s = healthy(now);
    let mut sp = setpoint(9, now, TGT, FOL);
    sp.vehicles[BODY_FOLLOWER].velocity = [0.0, 0.125, 0.25];
    sp.vehicles[BODY_FOLLOWER].accel = [0.5, 0.0, -0.125];
    sp.vehicles[BODY_TARGET].type_mask = 2552;
    s.on_setpoint(sp, now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Safe);
    assert_eq!(d.verdict.reasons, 0);
    let c = d.command.expect("passthrough");
    for (a, b) in c.vehicles.iter().zip(&sp.vehicles) {
        let bits = |v: &perch_ipc::VehicleSetpoint| {
            let f: Vec<u64> = v
                .position
                .iter()
                .chain(&v.velocity)
                .chain(&v.accel)
                .chain([&v.yaw])
                .map(|x| x.to_bits())
                .collect();
            (f, v.type_mask, v.valid, v._pad)
        };
        assert_eq!(bits(a), bits(b));
    }
    assert_eq!(c.reference, sp.reference);
    assert_eq!(c.setpoint_seq, 9);
    assert_eq!(c.origin_ns, sp.tick_ns);
    assert_eq!(c.source, CommandSource::Guidance as u8);
    assert_eq!(c.state, SafetyState::Safe as u8);
    assert_eq!(c.phase, Phase::Landing as u8);
    assert_eq!(d.verdict.setpoint_seq, 9);
    assert_eq!(d.verdict.setpoint_age_ns, 0);
    assert_eq!(d.verdict.frame_age_ns, 5 * MS);
}

fn assert_held(v: &perch_ipc::VehicleSetpoint, pos: [f64; 3], yaw: f64) {
    assert_eq!(v.position, pos);
    assert_eq!(v.yaw, yaw);
    assert_eq!(v.velocity, [0.0; 3]);
    assert_eq!(v.accel, [0.0; 3]);
    assert_eq!(v.type_mask, 2552);
    assert_eq!(v.valid, 1);
}

/// The operator's Hold, at `now`.
fn operator_hold(s: &mut Supervisor, now: u64) {
    s.on_operator(&OperatorRequest {
        id: 1,
        publish_ns: now,
        op: OperatorOp::Hold as u8,
        ..Default::default()
    })
    .expect("a valid request");
}

#[test]
fn a_hold_keeps_the_carriers_acceleration_feed_forward() {
    // guidance feeds the carrier forward against the follower's wake (2.4 m/s² up near
    // contact); a hold (and an abort) keeps it: the push does not stop when the landing does
    let now = T0;
    let mut s = healthy(now);
    let mut approved = setpoint(2, now, TGT, [1.0, 2.0, -2.25]);
    approved.vehicles[BODY_TARGET].accel = [0.0, 0.0, -2.4];
    s.on_setpoint(approved, now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
    operator_hold(&mut s, now);
    let d = s.evaluate(now + MS);
    assert_eq!(state(&d), SafetyState::Hold);
    let c = d.command.expect("hold");
    let t = c.vehicles[BODY_TARGET];
    assert_eq!(t.accel, [0.0, 0.0, -2.4]);
    assert_eq!(t.type_mask, 2048);
    assert_eq!(t.velocity, [0.0; 3]);
    assert_eq!(t.position, TGT);
    // the follower's hold is position only, as every hold
    assert_eq!(c.vehicles[BODY_FOLLOWER].type_mask, 2552);
    assert_eq!(c.vehicles[BODY_FOLLOWER].accel, [0.0; 3]);
}

#[test]
fn a_hold_brakes_a_moving_carrier_along_its_velocity() {
    // a carrier on its path ([guidance.carrier]) at 1 m/s north: the hold brakes it to rest
    // at target_brake_mps2 (1 m/s²) along its velocity, with the feed-forward of that brake,
    // and keeps only the vertical part of its acceleration (the wake's), not the path's
    let now = T0;
    let mut s = healthy(now);
    let mut approved = setpoint(2, now, TGT, [1.0, 2.0, -2.25]);
    let t = &mut approved.vehicles[BODY_TARGET];
    t.velocity = [1.0, 0.0, 0.0];
    t.accel = [0.25, 0.0, -0.5];
    t.type_mask = 2048;
    s.on_setpoint(approved, now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
    operator_hold(&mut s, now);
    let h0 = now + MS;
    let at = |s: &mut Supervisor, secs: f64| {
        let t = h0 + (secs * 1e9) as u64;
        // (dithered by a micrometre: identical poses would read as a frozen tracker)
        let k = 3 + (secs * 100.0) as u64;
        let dither = [1.0 + k as f64 * 1e-6, 2.0, -2.25];
        s.on_frame(frame(k, t - 5 * MS, TGT, dither), t);
        let d = s.evaluate(t);
        assert_eq!(state(&d), SafetyState::Hold);
        d.command.expect("hold").vehicles[BODY_TARGET]
    };
    let c = at(&mut s, 0.0);
    assert_eq!(c.position, TGT);
    assert_eq!(c.velocity, [1.0, 0.0, 0.0]);
    assert_eq!(c.accel, [-1.0, 0.0, -0.5]);
    assert_eq!(c.type_mask, 2048);
    let c = at(&mut s, 0.5);
    assert!(
        (c.position[0] - (TGT[0] + 0.375)).abs() < 1e-9,
        "{:?}",
        c.position
    );
    assert!((c.velocity[0] - 0.5).abs() < 1e-9);
    // at rest after v / b = 1 s, v² / 2b = 0.5 m on, the wake's part still fed forward
    let c = at(&mut s, 2.0);
    assert!(
        (c.position[0] - (TGT[0] + 0.5)).abs() < 1e-9,
        "{:?}",
        c.position
    );
    assert_eq!((c.position[1], c.position[2]), (TGT[1], TGT[2]));
    assert_eq!(c.velocity, [0.0; 3]);
    assert_eq!(c.accel, [0.0, 0.0, -0.5]);
    // a carrier that hovered (no velocity) is held where it was approved, as before
    let mut s = healthy(now);
    s.on_setpoint(setpoint(2, now, TGT, [1.0, 2.0, -2.25]), now);
    s.evaluate(now);
    operator_hold(&mut s, now);
    let c = at(&mut s, 1.0);
    assert_eq!((c.position, c.velocity), (TGT, [0.0; 3]));
}

#[test]
fn hold_without_guidance_is_computed_from_mocap() {
    // guidance never spoke: the hold comes from the frames alone
    let now = T0;
    let mut s = sup();
    let t = [0.5, -0.25, -1.5];
    let f = [0.75, -0.25, -2.75]; // z_r = 1.25, H_tf = 0.25
    let mut fr = frame(1, now, t, f);
    fr.bodies[BODY_TARGET].quat_wxyz = [0.0, 0.0, 0.0, 1.0]; // yaw pi
    s.on_frame(fr, now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::GUIDANCE_SILENT);
    let c = d.command.expect("a hold from mocap");
    assert_held(&c.vehicles[BODY_TARGET], t, std::f64::consts::PI);
    assert_held(&c.vehicles[BODY_FOLLOWER], [0.5, -0.25, -2.75], 0.0);
    assert_eq!(c.source, CommandSource::SafetyHold as u8);
    assert_eq!(c.state, SafetyState::Hold as u8);
    assert_eq!(c.phase, Phase::Hold as u8);
    assert_eq!(c.origin_ns, now);
    assert_eq!(c.setpoint_seq, 0);
    assert_eq!(c.reference.z_r, 1.25);
    assert_eq!((c.reference.dz_r, c.reference.u), (0.0, 0.0));

    // the target moves: its hold stays where it was anchored, the follower follows it at the
    // held z_r, straight above it
    let t2 = [0.625, -0.125, -1.625];
    let now2 = now + 20 * MS;
    s.on_frame(frame(2, now2, t2, [2.0, 2.0, -1.0]), now2);
    let c = s.evaluate(now2).command.expect("hold");
    assert_eq!(c.vehicles[BODY_TARGET].position, t);
    assert_eq!(c.vehicles[BODY_FOLLOWER].position, [0.625, -0.125, -2.875]);
    assert_eq!(c.origin_ns, now2);
}

#[test]
fn hold_after_guidance_uses_the_last_approved_setpoint() {
    let now = T0;
    let mut s = healthy(now);
    let approved = setpoint(2, now, TGT, [1.0, 2.0, -2.25]); // z_r^o = 0.75
    s.on_setpoint(approved, now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);

    // guidance goes silent; the target is measured a little off its set-point (sagging 12.5 cm
    // under the downwash): the follower holds its measured relative position, z_r = 0.875 m,
    // straight above the measured target, not the setpoints' D_t^o - D_f^o = 0.75 m
    let later = now + 26 * MS;
    s.on_frame(frame(2, later, [1.125, 2.25, -1.625], FOL), later);
    let d = s.evaluate(later);
    assert_eq!(d.verdict.reasons, reason::GUIDANCE_SILENT);
    let c = d.command.expect("hold");
    assert_held(&c.vehicles[BODY_TARGET], TGT, 0.25);
    assert_held(&c.vehicles[BODY_FOLLOWER], [1.125, 2.25, -2.5], -0.5);
    assert_eq!(c.reference.z_r, 0.875);

    // mocap goes stale as well: the target repeats its last approved position, the follower
    // holds where it was last measured (not its approved set-point 0.25 m below: a follower
    // flying blind toward a set-point could hit the carrier)
    let stale = later + 101 * MS;
    let d = s.evaluate(stale);
    assert_eq!(
        d.verdict.reasons,
        reason::GUIDANCE_SILENT | reason::MOCAP_STALE
    );
    let c = d.command.expect("hold");
    assert_held(&c.vehicles[BODY_TARGET], TGT, 0.25);
    assert_held(&c.vehicles[BODY_FOLLOWER], FOL, -0.5);

    // guidance and mocap return: safe, the new setpoint goes out
    let back = stale + MS;
    s.on_frame(frame(3, back, TGT, FOL), back);
    let sp = setpoint(3, back, TGT, FOL);
    s.on_setpoint(sp, back);
    let d = s.evaluate(back);
    assert_eq!(state(&d), SafetyState::Safe);
    assert_eq!(d.command.expect("passthrough").vehicles, sp.vehicles);
}

#[test]
fn hold_with_the_target_untracked_holds_the_follower_where_it_was_measured() {
    let now = T0;
    let mut s = healthy(now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
    let mut f = frame(2, now, [9.0, 9.0, -9.0], [7.0, 7.0, -7.0]);
    f.bodies[BODY_TARGET].valid = 0;
    s.on_frame(f, now);
    let d = s.evaluate(now);
    assert_eq!(d.verdict.reasons, reason::MOCAP_INVALID);
    let c = d.command.expect("hold");
    assert_held(&c.vehicles[BODY_TARGET], TGT, 0.25);
    // (the jump check is off here: the follower's pose of this frame is plausible)
    assert_held(&c.vehicles[BODY_FOLLOWER], [7.0, 7.0, -7.0], -0.5);
}

#[test]
fn no_command_when_nothing_is_known() {
    let mut s = sup();
    let d = s.evaluate(T0);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(
        d.verdict.reasons,
        reason::GUIDANCE_SILENT | reason::MOCAP_STALE
    );
    assert!(d.command.is_none());
    assert!(d.verdict.h_tf.is_nan());
    // untracked bodies teach nothing
    let mut f = frame(1, T0, TGT, FOL);
    f.bodies[0].valid = 0;
    f.bodies[1].valid = 0;
    s.on_frame(f, T0);
    assert!(s.evaluate(T0).command.is_none());
    // only the target known: still nothing (the follower's hold needs its yaw)
    let mut f = frame(2, T0, TGT, FOL);
    f.bodies[BODY_FOLLOWER].valid = 0;
    s.on_frame(f, T0);
    assert!(s.evaluate(T0).command.is_none());
    // both known: a hold
    s.on_frame(frame(3, T0, TGT, FOL), T0);
    assert!(s.evaluate(T0).command.is_some());
}

#[test]
fn a_hold_that_would_be_nonfinite_is_not_sent() {
    // finite poses whose difference overflows: the held z_r = D_t - D_f = inf
    let now = T0;
    let mut s = sup();
    s.on_frame(frame(1, now, [0.0, 0.0, 1e308], [0.0, 0.0, -1e308]), now);
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Hold);
    assert!(d.command.is_none(), "{:?}", d.command);
    assert_eq!(s.evaluate(now + 20 * MS).command, None);
}

#[test]
fn abort_climbs_above_the_target() {
    let now = T0;
    let mut s = healthy(now);
    assert_eq!(state(&s.evaluate(now)), SafetyState::Safe);
    // follower low over the target, 0.25 m above it
    s.on_frame(frame(2, now, TGT, [1.0, 2.0, -1.75]), now);
    s.on_operator(&op(OperatorOp::Abort)).expect("abort");
    let d = s.evaluate(now);
    assert_eq!(state(&d), SafetyState::Abort);
    let c = d.command.expect("abort");
    assert_eq!(c.source, CommandSource::SafetyAbort as u8);
    assert_eq!(c.state, SafetyState::Abort as u8);
    assert_eq!(c.phase, Phase::Abort as u8);
    assert_eq!(c.origin_ns, now);
    assert_held(&c.vehicles[BODY_TARGET], TGT, 0.25);
    assert_held(&c.vehicles[BODY_FOLLOWER], [1.0, 2.0, -3.0], -0.5);
    assert_eq!(c.reference.z_r, 1.5);

    // the target drifts and then mocap is lost: the climb point follows the last good target
    let t2 = [1.25, 2.5, -1.75];
    s.on_frame(frame(3, now + 10 * MS, t2, [1.0, 2.0, -2.5]), now + 10 * MS);
    let mut lost = frame(4, now + 20 * MS, TGT, FOL);
    lost.bodies[BODY_TARGET].position = [f64::NAN; 3];
    s.on_frame(lost, now + 20 * MS);
    let c = s.evaluate(now + 20 * MS).command.expect("abort");
    assert_held(&c.vehicles[BODY_FOLLOWER], [1.25, 2.5, -3.25], -0.5);
    assert_held(&c.vehicles[BODY_TARGET], TGT, 0.25);
}

#[test]
fn abort_never_descends() {
    let now = T0;
    let mut s = healthy(now);
    s.evaluate(now);
    // follower already 3 m above the target: it stays at its height
    s.on_frame(frame(2, now, TGT, [1.0, 2.0, -4.5]), now);
    s.on_operator(&op(OperatorOp::Abort)).expect("abort");
    let c = s.evaluate(now).command.expect("abort");
    assert_eq!(c.vehicles[BODY_FOLLOWER].position, [1.0, 2.0, -4.5]);
    assert_eq!(c.reference.z_r, 3.0);
}

#[test]
fn changes_are_reported_once() {
    let now = T0;
    let mut s = healthy(now);
    let d = s.evaluate(now);
    let c = d
        .change
        .expect("the first evaluation reports the initial state");
    assert_eq!((c.to, c.reasons), (SafetyState::Safe, 0));
    assert!(c.state_changed());
    assert_eq!(s.evaluate(now).change, None);
    // a reason change within Hold is reported but is not a state change
    let d = s.evaluate(now + 26 * MS);
    assert!(d.change.is_some_and(|c| c.state_changed()));
    let d = s.evaluate(now + 200 * MS);
    let c = d.change.expect("mocap went stale too");
    assert!(!c.state_changed());
    assert_eq!(c.from_reasons, reason::GUIDANCE_SILENT);
    assert_eq!(c.reasons, reason::GUIDANCE_SILENT | reason::MOCAP_STALE);
    assert_eq!(s.state(), SafetyState::Hold);
}

#[test]
fn yaw_of_quaternions() {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert_eq!(yaw_of(&[1.0, 0.0, 0.0, 0.0]), 0.0);
    assert!((yaw_of(&[h, 0.0, 0.0, h]) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // unnormalised: same heading
    assert!((yaw_of(&[2.0 * h, 0.0, 0.0, 2.0 * h]) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
}

// ---- config --------------------------------------------------------------------------------

#[test]
fn the_shipped_section_loads() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline.toml");
    let file = PipelineFile::load(path).expect("pipeline.toml");
    let c = SafetyConfig::load(&file).expect("[safety]");
    assert_eq!(c.cone_m, 0.5);
    assert_eq!(c.setpoint_deadline_ms, 25);
    assert!(c.cone_margin_m > 0.0 && c.cone_margin_m < c.cone_q);
    Supervisor::new(&c).expect("valid");
}

#[test]
fn config_errors_name_the_file_and_key() {
    let base = "cone_m = 0.5\ncone_q = 0.1\nframe_stale_ms = 100\nsetpoint_deadline_ms = 25\n\
                max_velocity_mps = 3.0\nmax_accel_mps2 = 5.0\n";
    let load = |extra: &str| {
        let text = format!("[safety]\n{base}{extra}");
        let f = PipelineFile::parse("/x/p.toml".into(), &text).expect("toml");
        SafetyConfig::load(&f)
    };
    let c = load("").expect("defaults for the added keys");
    assert_eq!(c.cone_margin_m, 0.02);
    assert_eq!(c.abort_separation_m, 1.5);
    assert_eq!(c.setpoint_period_ms, 20);
    for (extra, key) in [
        ("cone_margin_m = 0.1\n", "cone_margin_m"),
        ("cone_margin_m = -0.01\n", "cone_margin_m"),
        ("setpoint_period_ms = 25\n", "setpoint_deadline_ms"),
        ("setpoint_period_ms = 0\n", "setpoint_period_ms"),
        ("cone_phases = [\"landing\", \"diving\"]\n", "cone_phases"),
        ("abort_separation_m = 0.0\n", "abort_separation_m"),
        ("bogus = 1\n", "bogus"),
    ] {
        let e = load(extra).expect_err(extra).to_string();
        assert!(e.contains("/x/p.toml") && e.contains(key), "{extra}: {e}");
    }
    let text = "[safety]\ncone_m = 0.5\n";
    let f = PipelineFile::parse("/x/p.toml".into(), text).expect("toml");
    let e = SafetyConfig::load(&f)
        .expect_err("missing keys")
        .to_string();
    assert!(e.contains("/x/p.toml") && e.contains("cone_q"), "{e}");
    let bad = SafetyConfig {
        cone_m: f64::NAN,
        ..cfg()
    };
    assert_eq!(bad.validate().expect_err("nan").key, "cone_m");
}

#[test]
fn every_numeric_key_refuses_nan_infinite_negative_and_absurd_values_naming_the_key() {
    let base = "cone_m = 0.5\ncone_q = 0.1\nframe_stale_ms = 100\nsetpoint_deadline_ms = 25\n\
                max_velocity_mps = 3.0\nmax_accel_mps2 = 5.0\n";
    let load = |key: &str, value: &str| {
        // a key of the base is replaced, any other added
        let kept: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{key} =")))
            .map(|l| format!("{l}\n"))
            .collect();
        let text = format!("[safety]\n{kept}{key} = {value}\n");
        let f = PipelineFile::parse("/x/p.toml".into(), &text).expect("toml");
        SafetyConfig::load(&f)
    };
    // lengths, speeds, slopes: NaN, infinite, negative and absurdly large
    let floats = [
        "cone_m",
        "cone_q",
        "cone_margin_m",
        "max_velocity_mps",
        "max_accel_mps2",
        "abort_separation_m",
        "jump_speed_mps",
        "jump_margin_m",
        "geofence_margin_m",
        "below_target_tolerance_m",
        "geometry_radius_m",
        "touchdown_zone_m",
        "touchdown_speed_mps",
        "closing_filter_s",
        "cone_hold_gap_m",
        "platform_half_m",
        "gear_half_m",
        "platform_margin_m",
        "contact_band_m",
    ];
    let mut refused = 0;
    for key in floats {
        for value in ["nan", "inf", "-inf", "-0.5", "1e300"] {
            let e = load(key, value)
                .expect_err(&format!("{key} = {value}"))
                .to_string();
            assert!(
                e.contains("/x/p.toml") && e.contains(key),
                "{key} = {value}: {e}"
            );
            refused += 1;
        }
    }
    // a signed one: only NaN, infinite and absurd
    for value in ["nan", "inf", "-1e300", "1e300"] {
        let e = load("contact_z_r_m", value).expect_err(value).to_string();
        assert!(e.contains("contact_z_r_m"), "{value}: {e}");
        refused += 1;
    }
    for key in ["geofence_min_ned", "geofence_max_ned"] {
        for value in ["[nan, 0.0, 0.0]", "[0.0, inf, 0.0]", "[0.0, 0.0, -1e300]"] {
            let e = load(key, value).expect_err(value).to_string();
            assert!(e.contains(key), "{key} = {value}: {e}");
            refused += 1;
        }
    }
    // durations: negative, and values that overflow (or nearly) when made nanoseconds
    // (18446744073710 ms wraps to 0.45 ms in u64 ns)
    for key in [
        "frame_stale_ms",
        "setpoint_period_ms",
        "setpoint_deadline_ms",
        "frozen_ms",
        "hold_escalation_ms",
    ] {
        for value in ["-1", "18446744073710", "3600001"] {
            let e = load(key, value)
                .expect_err(&format!("{key} = {value}"))
                .to_string();
            assert!(e.contains(key), "{key} = {value}: {e}");
            refused += 1;
        }
    }
    println!("{refused} bad values refused, each naming its key");
    // the bounds themselves are accepted
    for (key, value) in [
        ("cone_m", "100.0"),
        ("frozen_ms", "0"),
        ("hold_escalation_ms", "3600000"),
        ("max_velocity_mps", "100.0"),
        ("closing_filter_s", "1.0"),
        ("contact_z_r_m", "-0.3"),
    ] {
        load(key, value).unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
    }
}

// ---- properties ----------------------------------------------------------------------------

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -5.0f64..5.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(1e308),
    ]
}

proptest! {
    /// Whatever comes in, a command is finite or absent; Safe passes the setpoint unchanged.
    #[test]
    fn commands_are_finite_or_absent(
        tp in prop::array::uniform3(any_f64()),
        fp in prop::array::uniform3(any_f64()),
        sp_t in prop::array::uniform3(any_f64()),
        sp_f in prop::array::uniform3(any_f64()),
        vel in prop::array::uniform3(any_f64()),
        valid in prop::array::uniform2(0u8..=1),
        frame_age_ms in 0u64..150,
        sp_age_ms in 0u64..40,
        abort in any::<bool>(),
    ) {
        let now = T0;
        let mut s = sup();
        let mut f = frame(1, now - frame_age_ms * MS, tp, fp);
        f.bodies[0].valid = valid[0];
        f.bodies[1].valid = valid[1];
        s.on_frame(f, now);
        let mut sp = setpoint(1, now - sp_age_ms * MS, sp_t, sp_f);
        sp.vehicles[BODY_FOLLOWER].velocity = vel;
        s.on_setpoint(sp, now);
        if abort {
            s.on_operator(&op(OperatorOp::Abort)).expect("abort");
        }
        for k in 0..3u64 {
            let d = s.evaluate(now + k * 15 * MS);
            if let Some(c) = d.command {
                prop_assert!(c.vehicles.iter().all(|v| v.is_finite()), "{c:?}");
                prop_assert!(c.reference.z_r.is_finite());
                if d.verdict.state == SafetyState::Safe as u8 {
                    prop_assert_eq!(c.vehicles, sp.vehicles);
                    prop_assert_eq!(d.verdict.reasons, 0);
                } else {
                    prop_assert!(d.verdict.reasons != 0);
                    prop_assert!(c.vehicles.iter().all(|v| v.type_mask == 2552
                        && v.velocity == [0.0; 3] && v.accel == [0.0; 3]));
                }
            }
        }
    }
}
