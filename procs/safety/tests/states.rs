//! The states: Hold escalating to Abort after `hold_escalation_ms`, and the clearing
//! of the abort latch by a new landing's command (Start or Land), with boundary values.
#![allow(clippy::float_cmp)]

mod common;
use common::*;
use perch_ipc::{reason, CommandSource, OperatorOp, Phase, SafetyState, BODY_FOLLOWER};
use perch_safety::*;

/// A supervisor in `phase` with a good frame; guidance falls silent after `T0`.
fn silent_from_t0(phase: Phase) -> Supervisor {
    let mut s = Supervisor::new(&cfg()).expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    s.on_setpoint(setpoint(1, T0, phase, TGT, FOL), T0);
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe);
    s
}

/// Evaluates at `t` with a fresh (dithered) frame, so only guidance is silent.
fn at(s: &mut Supervisor, k: u64, t: u64) -> Decision {
    s.on_frame(noisy(k, t, TGT, FOL), t);
    s.evaluate(t)
}

#[test]
fn a_hold_escalates_after_the_limit() {
    let mut s = silent_from_t0(Phase::Landing);
    // silent from T0 + 25 ms + 1 ns: the hold begins at the first evaluation that sees it
    let h0 = T0 + 30 * MS;
    let d = at(&mut s, 2, h0);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::GUIDANCE_SILENT);
    let mut k = 3;
    let mut t = h0;
    while t + 500 * MS < h0 + 10_000 * MS {
        t += 500 * MS;
        k += 1;
        assert_eq!(state(&at(&mut s, k, t)), SafetyState::Hold);
    }
    // exactly 10 s in Hold: still Hold
    let d = at(&mut s, k + 1, h0 + 10_000 * MS);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.measures.held_ns, 10_000 * MS);
    // 1 ns more: Abort, with the hold's reasons and its own detail, logged as a change
    let d = at(&mut s, k + 2, h0 + 10_000 * MS + 1);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_eq!(
        d.verdict.reasons,
        reason::GUIDANCE_SILENT | reason::ESCALATED
    );
    assert_eq!(d.details, detail::ESCALATED);
    let ch = d.change.expect("a change");
    assert!(ch.state_changed() && ch.from == SafetyState::Hold && ch.to == SafetyState::Abort);
    let c = d.command.expect("the abort climb");
    assert_eq!(c.source, CommandSource::SafetyAbort as u8);
    // straight above the (dithered) measured target, abort_separation_m = 1.5 above it
    let f = c.vehicles[BODY_FOLLOWER].position;
    assert!(
        (f[0] - 1.0).abs() < 1e-3 && f[1] == 2.0 && f[2] == -3.0,
        "{f:?}"
    );
    assert!(s.aborted());

    // guidance comes back: still Abort (not recoverable in this landing), the reasons of the
    // escalation stay on the verdict
    let t = h0 + 10_100 * MS;
    s.on_setpoint(setpoint(9, t, Phase::Abort, TGT, FOL), t);
    let d = at(&mut s, 99, t);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_eq!(
        d.verdict.reasons,
        reason::GUIDANCE_SILENT | reason::ESCALATED
    );
    assert_eq!(d.details, detail::ESCALATED);
}

#[test]
fn a_safe_moment_resets_the_escalation() {
    let mut s = silent_from_t0(Phase::Landing);
    let h0 = T0 + 30 * MS;
    at(&mut s, 2, h0);
    at(&mut s, 3, h0 + 9_000 * MS);
    // guidance back for a moment
    let t = h0 + 9_500 * MS;
    s.on_setpoint(setpoint(2, t, Phase::Landing, TGT, FOL), t);
    assert_eq!(state(&at(&mut s, 4, t)), SafetyState::Safe);
    // silent again: the count starts over
    let t2 = t + 30 * MS;
    assert_eq!(state(&at(&mut s, 5, t2)), SafetyState::Hold);
    let d = at(&mut s, 6, t2 + 10_000 * MS);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.measures.held_ns, 10_000 * MS);
    assert_eq!(
        state(&at(&mut s, 7, t2 + 10_000 * MS + 1)),
        SafetyState::Abort
    );
}

#[test]
fn no_escalation_before_or_after_the_flight_nor_for_an_operator_hold() {
    for phase in [Phase::Idle, Phase::Landed] {
        let mut s = silent_from_t0(phase);
        for (k, sec) in (2..).zip([0u64, 5, 20, 60]) {
            let d = at(&mut s, k, T0 + 30 * MS + sec * 1_000 * MS);
            assert_eq!(state(&d), SafetyState::Hold, "{phase} after {sec} s");
        }
    }
    // an operator hold waits for the operator, however long
    let mut s = Supervisor::new(&cfg()).expect("valid");
    s.on_operator(&op(OperatorOp::Hold)).expect("hold");
    for k in 0..40u64 {
        let t = T0 + k * 1_000 * MS;
        s.on_setpoint(setpoint(k, t, Phase::Hold, TGT, FOL), t);
        let d = at(&mut s, k, t);
        assert_eq!(state(&d), SafetyState::Hold);
        assert_eq!(d.verdict.reasons, reason::OPERATOR_HOLD);
    }
    // off: never
    let mut s = Supervisor::new(&SafetyConfig {
        hold_escalation_ms: 0,
        ..cfg()
    })
    .expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    s.on_setpoint(setpoint(1, T0, Phase::Landing, TGT, FOL), T0);
    for (k, sec) in (2..).zip([1u64, 11, 100]) {
        assert_eq!(
            state(&at(&mut s, k, T0 + sec * 1_000 * MS)),
            SafetyState::Hold
        );
    }
}

#[test]
fn start_or_land_clears_the_abort_resume_does_not() {
    for clear in [OperatorOp::Start, OperatorOp::Land] {
        // an operator abort and an escalated one
        for escalated in [false, true] {
            let mut s = silent_from_t0(Phase::Landing);
            let mut t = T0 + 30 * MS;
            if escalated {
                at(&mut s, 2, t);
                t += 10_000 * MS + 1;
            } else {
                s.on_operator(&op(OperatorOp::Abort)).expect("abort");
            }
            assert_eq!(state(&at(&mut s, 3, t)), SafetyState::Abort);
            for other in [OperatorOp::Resume, OperatorOp::Hold, OperatorOp::Stop] {
                s.on_operator(&op(other)).expect("op");
                assert_eq!(state(&at(&mut s, 4, t)), SafetyState::Abort, "{other:?}");
            }
            s.on_operator(&op(OperatorOp::Resume)).expect("resume");
            s.on_operator(&op(clear)).expect("clear");
            assert!(!s.aborted());
            // guidance speaks again: Safe
            s.on_setpoint(setpoint(5, t, Phase::Positioning, TGT, FOL), t);
            let d = at(&mut s, 5, t);
            assert_eq!(
                state(&d),
                SafetyState::Safe,
                "{clear:?} escalated={escalated}"
            );
            assert_eq!(d.verdict.reasons, 0);
            assert_eq!(d.details, 0);
        }
    }
    // cleared while the hold's cause persists: Hold again, its escalation counted from the clear
    let mut s = silent_from_t0(Phase::Landing);
    at(&mut s, 2, T0 + 30 * MS);
    let t = T0 + 30 * MS + 10_000 * MS + 1;
    assert_eq!(state(&at(&mut s, 3, t)), SafetyState::Abort);
    s.on_operator(&op(OperatorOp::Land)).expect("land");
    let d = at(&mut s, 4, t);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.measures.held_ns, 0);
    assert_eq!(state(&at(&mut s, 5, t + 10_000 * MS)), SafetyState::Hold);
    assert_eq!(
        state(&at(&mut s, 6, t + 10_000 * MS + 1)),
        SafetyState::Abort
    );
}

#[test]
fn a_vehicle_failsafe_aborts_at_once_in_flight_only() {
    use perch_ipc::FlightState;
    let left = |s: &mut Supervisor, k: u64, t: u64, phase: Phase| {
        s.on_frame(noisy(k, t, TGT, FOL), t);
        s.on_setpoint(setpoint(k, t, phase, TGT, FOL), t);
        let mut st = flying();
        st.vehicles[BODY_FOLLOWER].flight = FlightState::LeftOffboard as u8;
        s.on_vehicles(st);
        s.evaluate(t)
    };
    // landing: the first evaluation that sees it aborts, no hold first
    let mut s = silent_from_t0(Phase::Landing);
    s.on_vehicles(flying());
    assert_eq!(state(&at(&mut s, 2, T0 + MS)), SafetyState::Safe);
    let d = left(&mut s, 3, T0 + 2 * MS, Phase::Landing);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_eq!(
        d.verdict.reasons & reason::VEHICLE_FAILSAFE,
        reason::VEHICLE_FAILSAFE
    );
    assert_eq!(
        d.verdict.reasons & reason::ESCALATED,
        0,
        "not an escalation"
    );
    let ch = d.change.expect("logged");
    assert_eq!((ch.from, ch.to), (SafetyState::Safe, SafetyState::Abort));
    assert_eq!(
        d.command.expect("climb").source,
        CommandSource::SafetyAbort as u8
    );
    // idle is not in escalation_phases: a hold (and no abort)
    let mut s = silent_from_t0(Phase::Idle);
    let d = left(&mut s, 3, T0 + 2 * MS, Phase::Idle);
    assert_eq!(state(&d), SafetyState::Hold);
    // configurable: with no abort reasons it holds
    let mut s = Supervisor::new(&SafetyConfig {
        abort_reasons: vec![],
        ..cfg()
    })
    .expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    let d = left(&mut s, 3, T0 + 2 * MS, Phase::Landing);
    assert_eq!(state(&d), SafetyState::Hold);
    // an unknown name is a configuration error naming the key
    let e = SafetyConfig {
        abort_reasons: vec!["vehicle-failsafe".into(), "gremlins".into()],
        ..cfg()
    }
    .validate()
    .expect_err("unknown reason");
    assert_eq!(e.key, "abort_reasons");
    assert!(e.why.contains("gremlins") && e.why.contains("cone"), "{e}");
    assert_eq!(
        SafetyConfig {
            abort_reasons: vec!["cone".into(), "escalated".into()],
            ..cfg()
        }
        .abort_reason_bits(),
        Ok(reason::CONE | reason::ESCALATED)
    );
}

#[test]
fn a_hold_never_holds_the_follower_below_contact() {
    // the follower measured 5 cm into the platform's contact height when the hold begins (the
    // touchdown press): the hold keeps it at contact, z_r = contact_z_r_m, not below
    let c = SafetyConfig {
        contact_z_r_m: 0.25,
        ..cfg()
    };
    let mut s = Supervisor::new(&c).expect("valid");
    let f = [TGT[0], TGT[1], TGT[2] - 0.2];
    s.on_frame(frame(1, T0, TGT, f), T0);
    s.on_setpoint(setpoint(1, T0, Phase::Touchdown, TGT, f), T0);
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe);
    let later = T0 + 30 * MS;
    s.on_frame(noisy(2, later, TGT, f), later);
    let d = s.evaluate(later);
    assert_eq!(d.verdict.reasons, reason::GUIDANCE_SILENT);
    let c = d.command.expect("a hold");
    assert_eq!(c.reference.z_r, 0.25);
    let held = c.vehicles[BODY_FOLLOWER].position[2];
    assert!((held - (TGT[2] - 0.25)).abs() < 1e-3, "held at D {held}");
}
