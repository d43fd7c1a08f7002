//! The geofence, the vehicle checks and the measured geometry, with boundary values.
#![allow(clippy::float_cmp)]

mod common;
use common::*;
use perch_ipc::{reason, FlightState, Phase, SafetyState, BODY_FOLLOWER, BODY_TARGET};
use perch_safety::*;

// ---- geofence ------------------------------------------------------------------------------

fn fence() -> SafetyConfig {
    SafetyConfig {
        geofence_min_ned: [-4.0, -4.0, -4.0],
        geofence_max_ned: [4.0, 4.0, 0.5],
        geofence_margin_m: 0.25,
        ..cfg()
    }
}

#[test]
fn geofence_boundary_each_axis_and_vehicle() {
    let l = limits(&fence());
    let (lo, hi) = ([-3.75, -3.75, -3.75], [3.75, 3.75, 0.25]);
    for v in [BODY_TARGET, BODY_FOLLOWER] {
        for k in 0..3 {
            let mut sp = setpoint(1, T0, Phase::Landing, TGT, FOL);
            sp.vehicles[v].position[k] = hi[k];
            assert_eq!(geofence_details(&sp, &l), 0, "on the upper bound, axis {k}");
            sp.vehicles[v].position[k] = f64::from_bits(hi[k].to_bits() + 1);
            assert_eq!(
                geofence_details(&sp, &l),
                detail::GEOFENCE,
                "over, axis {k}"
            );
            sp.vehicles[v].position[k] = lo[k];
            assert_eq!(geofence_details(&sp, &l), 0, "on the lower bound, axis {k}");
            sp.vehicles[v].position[k] = f64::from_bits(lo[k].to_bits() + 1); // more negative
            assert_eq!(
                geofence_details(&sp, &l),
                detail::GEOFENCE,
                "under, axis {k}"
            );
            // a vehicle not sent is not fenced; NaN is non-finite, not out of the fence
            sp.vehicles[v].valid = 0;
            assert_eq!(geofence_details(&sp, &l), 0);
            sp.vehicles[v].valid = 1;
            sp.vehicles[v].position[k] = f64::NAN;
            assert_eq!(geofence_details(&sp, &l), 0);
        }
    }
}

#[test]
fn geofence_holds_in_the_supervisor() {
    let mut s = Supervisor::new(&fence()).expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    let mut sp = setpoint(1, T0, Phase::Landing, TGT, FOL);
    sp.vehicles[BODY_FOLLOWER].position[2] = -3.875;
    sp.reference.z_r = 0.5;
    s.on_setpoint(sp, T0);
    let d = s.evaluate(T0);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::GEOFENCE);
    assert_eq!(d.details, detail::GEOFENCE);
    assert_eq!(
        d.command.expect("hold").source,
        perch_ipc::CommandSource::SafetyHold as u8
    );
}

#[test]
fn geofence_config_errors() {
    let bad = SafetyConfig {
        geofence_min_ned: [-1.0, -4.0, -4.0],
        geofence_max_ned: [-0.5, 4.0, 0.5],
        geofence_margin_m: 0.25,
        ..cfg()
    };
    assert_eq!(bad.validate().expect_err("empty").key, "geofence_max_ned");
    let nan = SafetyConfig {
        geofence_min_ned: [f64::NAN, -4.0, -4.0],
        ..cfg()
    };
    assert_eq!(nan.validate().expect_err("nan").key, "geofence_min_ned");
    // the shipped defaults hold the arena's vehicles on the floor and in flight
    let l = limits(&cfg());
    for p in [
        [0.0, 0.0, 0.0],
        [0.0, 2.0, 0.01],
        [0.0, 0.0, -3.0],
        [0.0, 0.0, -4.5],
    ] {
        let sp = setpoint(1, T0, Phase::Idle, p, p);
        assert_eq!(geofence_details(&sp, &l), 0, "{p:?}");
    }
}

// ---- vehicles ------------------------------------------------------------------------------

#[test]
fn vehicles_before_the_flight_block_nothing() {
    let l = limits(&cfg());
    let unarmed = vehicle(0, 0, 0, FlightState::Idle);
    let st = status(unarmed, unarmed);
    for phase in [None, Some(Phase::Idle)] {
        assert_eq!(vehicle_details(Some(&st), phase, &l), 0);
        // even a failsafe state left over from a previous flight
        let left = vehicle(1, 0, 0, FlightState::LeftOffboard);
        assert_eq!(vehicle_details(Some(&status(left, left)), phase, &l), 0);
    }
    assert_eq!(
        vehicle_details(None, Some(Phase::Landing), &l),
        0,
        "no link: nothing"
    );
    // never heard (heartbeats = 0): not checked, in any phase
    let mut silent = vehicle(0, 0, 0, FlightState::Idle);
    silent.heartbeats = 0;
    let st = status(silent, silent);
    assert_eq!(vehicle_details(Some(&st), Some(Phase::Landing), &l), 0);
}

#[test]
fn heartbeat_lost_while_flying() {
    let l = limits(&cfg());
    for (v, phase) in [
        (BODY_TARGET, Phase::Positioning),
        (BODY_FOLLOWER, Phase::Landing),
        (BODY_TARGET, Phase::Idle), // armed in idle: flying, so checked
    ] {
        let mut st = flying();
        st.vehicles[v].link_ok = 0;
        assert_eq!(
            vehicle_details(Some(&st), Some(phase), &l),
            detail::HEARTBEAT_LOST,
            "{v} in {phase}"
        );
        assert_eq!(
            detail::contract_bits(vehicle_details(Some(&st), Some(phase), &l)),
            reason::VEHICLE_LINK
        );
        // lost but disarmed and not flying (after a landing): not a flight hazard
        st.vehicles[v].armed = 0;
        st.vehicles[v].flight = FlightState::Done as u8;
        let d = vehicle_details(Some(&st), Some(phase), &l);
        if v == BODY_FOLLOWER && phase == Phase::Landing {
            assert_eq!(d, detail::FOLLOWER_NOT_ARMED, "but unarmed while landing");
            assert_eq!(detail::contract_bits(d), reason::VEHICLE_MODE);
        } else {
            assert_eq!(d, 0);
        }
        // lost with the link's state still Flying: lost (except in idle, when not armed: before
        // the flight nothing is checked)
        st.vehicles[v].flight = FlightState::Flying as u8;
        let lost = vehicle_details(Some(&st), Some(phase), &l) & detail::HEARTBEAT_LOST != 0;
        assert_eq!(lost, phase != Phase::Idle, "{v} in {phase}");
    }
}

#[test]
fn follower_armed_and_offboard_while_landing() {
    let l = limits(&cfg());
    let st = flying();
    for phase in Phase::ALL {
        assert_eq!(vehicle_details(Some(&st), Some(*phase), &l), 0, "{phase}");
    }
    let mode_phases = [Phase::Landing, Phase::Hold];
    for phase in Phase::ALL {
        let enforced = mode_phases.contains(phase);
        let mut st = flying();
        st.vehicles[BODY_FOLLOWER].armed = 0;
        let want = if enforced {
            detail::FOLLOWER_NOT_ARMED
        } else {
            0
        };
        // not armed but flight Flying and link up: only the mode check can see it
        assert_eq!(
            vehicle_details(Some(&st), Some(*phase), &l),
            want,
            "{phase}"
        );
        let mut st = flying();
        st.vehicles[BODY_FOLLOWER].custom_mode = 3 << 16; // POSCTL
        let want = if enforced {
            detail::FOLLOWER_NOT_OFFBOARD
        } else {
            0
        };
        assert_eq!(
            vehicle_details(Some(&st), Some(*phase), &l),
            want,
            "{phase}"
        );
        assert_eq!(
            detail::contract_bits(vehicle_details(Some(&st), Some(*phase), &l)),
            if enforced { reason::VEHICLE_MODE } else { 0 }
        );
        // the target's mode is not checked
        let mut st = flying();
        st.vehicles[BODY_TARGET].custom_mode = 3 << 16;
        assert_eq!(vehicle_details(Some(&st), Some(*phase), &l), 0);
    }
    // OFFBOARD is PX4's main mode 6 in bits 16-23, whatever the sub-mode byte
    assert!(is_offboard(6 << 16) && is_offboard((6 << 16) | (1 << 24)));
    assert!(!is_offboard(4 << 16) && !is_offboard(6));
}

#[test]
fn failsafe_reported() {
    let l = limits(&cfg());
    for v in [BODY_TARGET, BODY_FOLLOWER] {
        let mut st = flying();
        st.vehicles[v].flight = FlightState::LeftOffboard as u8;
        st.vehicles[v].custom_mode = 4 << 16; // AUTO (RTL, land)
        let mut want = detail::FAILSAFE;
        if v == BODY_FOLLOWER {
            want |= detail::FOLLOWER_NOT_OFFBOARD;
        }
        assert_eq!(vehicle_details(Some(&st), Some(Phase::Landing), &l), want);
        assert_eq!(
            vehicle_details(Some(&st), Some(Phase::Positioning), &l),
            detail::FAILSAFE
        );
        assert_eq!(
            detail::contract_bits(vehicle_details(Some(&st), Some(Phase::Landing), &l)),
            reason::VEHICLE_FAILSAFE
                | if v == BODY_FOLLOWER {
                    reason::VEHICLE_MODE
                } else {
                    0
                }
        );
    }
}

#[test]
fn a_lost_vehicle_link_aborts_the_landing_by_default() {
    let mut s = Supervisor::new(&cfg()).expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    s.on_setpoint(setpoint(1, T0, Phase::Landing, TGT, FOL), T0);
    s.on_vehicles(flying());
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe);
    let mut st = flying();
    st.vehicles[BODY_FOLLOWER].link_ok = 0;
    s.on_vehicles(st);
    let d = s.evaluate(T0);
    assert_eq!(state(&d), SafetyState::Abort);
    assert_ne!(d.verdict.reasons & reason::VEHICLE_LINK, 0);
    // latched: the link coming back does not resume this landing
    s.on_vehicles(flying());
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Abort);
}

#[test]
fn vehicle_reasons_in_the_supervisor() {
    // without vehicle-link in abort_reasons, a lost link holds and recovers
    let mut c = cfg();
    c.abort_reasons = vec!["vehicle-failsafe".into()];
    let mut s = Supervisor::new(&c).expect("valid");
    s.on_frame(frame(1, T0, TGT, FOL), T0);
    s.on_setpoint(setpoint(1, T0, Phase::Landing, TGT, FOL), T0);
    s.on_vehicles(flying());
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe);
    let mut st = flying();
    st.vehicles[BODY_TARGET].link_ok = 0;
    s.on_vehicles(st);
    let d = s.evaluate(T0);
    assert_eq!(state(&d), SafetyState::Hold);
    assert_eq!(d.verdict.reasons, reason::VEHICLE_LINK);
    assert_eq!(d.details, detail::HEARTBEAT_LOST);
    assert!(d
        .change
        .is_some_and(|c| c.details == detail::HEARTBEAT_LOST));
    s.on_vehicles(flying());
    assert_eq!(state(&s.evaluate(T0)), SafetyState::Safe);
}

// ---- geometry ------------------------------------------------------------------------------

fn geo() -> Limits {
    limits(&SafetyConfig {
        below_target_tolerance_m: 0.125,
        geometry_radius_m: 1.0,
        touchdown_zone_m: 0.25,
        touchdown_speed_mps: 0.5,
        contact_z_r_m: 0.0,
        ..cfg()
    })
}

#[test]
fn below_target_boundary() {
    let l = geo();
    let p = Some(Phase::Landing);
    assert_eq!(
        geometry_details(0.0, -0.125, 0.0, p, &l),
        0,
        "exactly -tolerance passes"
    );
    let below = f64::from_bits((-0.125f64).to_bits() + 1);
    assert_eq!(
        geometry_details(0.0, below, 0.0, p, &l),
        detail::FOLLOWER_BELOW
    );
    assert_eq!(
        detail::contract_bits(geometry_details(0.0, below, 0.0, p, &l)),
        reason::BELOW_TARGET
    );
    // beside the target (H_tf at the radius or beyond): not over or under it
    assert_eq!(geometry_details(1.0, -1.0, 0.0, p, &l), 0);
    let inside = f64::from_bits(1.0f64.to_bits() - 1);
    assert_eq!(
        geometry_details(inside, -1.0, 0.0, p, &l),
        detail::FOLLOWER_BELOW
    );
    // phases: never at touchdown, landed, idle, abort
    for phase in Phase::ALL {
        let on = matches!(
            phase,
            Phase::Positioning | Phase::Ready | Phase::Landing | Phase::Hold
        );
        let d = geometry_details(0.0, -1.0, 0.0, Some(*phase), &l);
        assert_eq!(d != 0, on, "{phase}");
    }
    assert_eq!(geometry_details(0.0, -1.0, 0.0, None, &l), 0);
    // the contact offset: z_c = z_r - contact_z_r_m
    let off = limits(&SafetyConfig {
        below_target_tolerance_m: 0.125,
        contact_z_r_m: 0.5,
        ..cfg()
    });
    assert_eq!(geometry_details(0.0, 0.375, 0.0, p, &off), 0);
    assert_eq!(
        geometry_details(0.0, 0.37, 0.0, p, &off),
        detail::FOLLOWER_BELOW
    );
}

#[test]
fn closing_speed_near_contact_boundary() {
    let l = geo();
    let p = Some(Phase::Landing);
    let zone_in = f64::from_bits(0.25f64.to_bits() - 1);
    assert_eq!(
        geometry_details(0.0, zone_in, -0.5, p, &l),
        0,
        "exactly the limit passes"
    );
    let faster = f64::from_bits((-0.5f64).to_bits() + 1);
    assert_eq!(
        geometry_details(0.0, zone_in, faster, p, &l),
        detail::CLOSING_FAST
    );
    assert_eq!(
        detail::contract_bits(geometry_details(0.0, zone_in, faster, p, &l)),
        reason::CLOSING_SPEED
    );
    // at the edge of the zone (z_c = zone): outside it
    assert_eq!(geometry_details(0.0, 0.25, -3.0, p, &l), 0);
    // opening fast is fine; NaN (unknown) is not a reason
    assert_eq!(geometry_details(0.0, 0.0, 3.0, p, &l), 0);
    assert_eq!(geometry_details(0.0, 0.0, f64::NAN, p, &l), 0);
    // not after touchdown
    assert_eq!(
        geometry_details(0.0, 0.0, -3.0, Some(Phase::Touchdown), &l),
        0
    );
}

#[test]
fn geometry_in_the_supervisor_from_measured_velocities() {
    let mut s = Supervisor::new(&SafetyConfig {
        touchdown_speed_mps: 0.5,
        ..cfg()
    })
    .expect("valid");
    let f = [TGT[0], TGT[1], TGT[2] - 0.125]; // z_r = 0.125, in the zone
    let mut fr = frame(1, T0, TGT, f);
    fr.bodies[BODY_TARGET].velocity = [0.0, 0.0, -0.25];
    fr.bodies[BODY_FOLLOWER].velocity = [0.0, 0.0, 0.375]; // dz_r = -0.625
    s.on_frame(fr, T0);
    let mut sp = setpoint(1, T0, Phase::Landing, TGT, f);
    sp.reference.z_r = 0.125;
    s.on_setpoint(sp, T0);
    let d = s.evaluate(T0);
    assert_eq!(d.verdict.reasons, reason::CLOSING_SPEED);
    assert_eq!(d.details, detail::CLOSING_FAST);
    assert_eq!(d.measures.dz_r, -0.625);
    assert_eq!(state(&d), SafetyState::Hold);
}

#[test]
fn one_noisy_frame_is_not_a_fall_a_sustained_one_is_held_within_frames() {
    // 100 Hz frames in the zone (z_c = 0.125 m), closing at 0.75 m/s, limit 1 m/s
    let mut s = Supervisor::new(&cfg()).expect("valid");
    let f = [TGT[0], TGT[1], TGT[2] - 0.125];
    let mut k = 0u64;
    let mut feed = |s: &mut Supervisor, dz_r: f64| {
        k += 1;
        let now = T0 + k * 10 * MS;
        // a tenth of a millimetre of marker jitter: a live pose, not a frozen one
        let j = if k % 2 == 0 { 1e-4 } else { -1e-4 };
        let mut fr = frame(k, now, [TGT[0] + j, TGT[1], TGT[2]], [f[0] - j, f[1], f[2]]);
        fr.bodies[BODY_FOLLOWER].velocity = [0.0, 0.0, -dz_r];
        s.on_frame(fr, now);
        let mut sp = setpoint(k, now, Phase::Landing, TGT, f);
        sp.reference.z_r = 0.125;
        s.on_setpoint(sp, now);
        s.evaluate(now).verdict.reasons & reason::CLOSING_SPEED != 0
    };
    for _ in 0..20 {
        assert!(!feed(&mut s, -0.75));
    }
    // one frame reads 1.2 m/s (marker noise): filtered, 0.86 m/s, not held
    assert!(!feed(&mut s, -1.2));
    for _ in 0..5 {
        feed(&mut s, -0.75);
    }
    // a real fall at 1.5 m/s is held within 4 frames (30 ms filter at 100 Hz)
    let held = (1..=10).find(|_| feed(&mut s, -1.5));
    assert!(held.is_some_and(|n| n <= 4), "held after {held:?} frames");
    // closing_filter_s = 0: each frame's own, as before
    let mut s = Supervisor::new(&SafetyConfig {
        closing_filter_s: 0.0,
        ..cfg()
    })
    .expect("valid");
    for _ in 0..5 {
        feed(&mut s, -0.75);
    }
    assert!(feed(&mut s, -1.2));
}

#[test]
fn the_closing_filter_out_of_range_is_refused() {
    for v in [-0.1, f64::NAN, 2.0] {
        let e = Supervisor::new(&SafetyConfig {
            closing_filter_s: v,
            ..cfg()
        })
        .expect_err("out of range");
        assert!(e.to_string().contains("closing_filter_s"), "{e}");
    }
}

// ---- a normal flight is not held -----------------------------------------------------------

#[test]
fn a_normal_flight_is_not_held() {
    // the arena's layout: the carrier's origin stands 0.25 m higher than the lander's, 2 m apart
    let mut s = Supervisor::new(&cfg()).expect("valid");
    let mut k = 0u64;
    let mut step = |s: &mut Supervisor, phase: Phase, t: [f64; 3], f: [f64; 3], st| {
        k += 1;
        let now = T0 + k * 5000 * MS; // seconds apart: the moves between steps are plausible
        s.on_frame(noisy(k, now - 3 * MS, t, f), now);
        let mut sp = setpoint(k, now - MS, phase, t, f);
        sp.reference.z_r = (t[2] - f[2]).max(0.0);
        s.on_setpoint(sp, now);
        s.on_vehicles(st);
        let d = s.evaluate(now);
        assert_eq!(
            state(&d),
            SafetyState::Safe,
            "{phase}: {:?} {:?}",
            reason::names(d.verdict.reasons),
            detail::names(d.details)
        );
    };
    let unarmed = vehicle(1, 0, 0, FlightState::Idle);
    let (t_floor, f_floor) = ([0.0, 0.0, -0.25], [0.0, 2.0, 0.0]);
    // before the flight: on the floor, disarmed, not in OFFBOARD
    step(
        &mut s,
        Phase::Idle,
        t_floor,
        f_floor,
        status(unarmed, unarmed),
    );
    // positioning: the target up first, the follower still low and 2 m to the side
    step(
        &mut s,
        Phase::Positioning,
        [0.0, 0.0, -1.5],
        [0.0, 2.0, -0.5],
        flying(),
    );
    step(
        &mut s,
        Phase::Positioning,
        [0.0, 0.0, -1.5],
        [0.0, 0.5, -3.0],
        flying(),
    );
    step(
        &mut s,
        Phase::Ready,
        [0.0, 0.0, -1.5],
        [0.0, 0.0, -3.0],
        flying(),
    );
    step(
        &mut s,
        Phase::Landing,
        [0.0, 0.0, -1.5],
        [0.0, 0.01, -2.0],
        flying(),
    );
    // touchdown: resting on the platform, pressed 3 mm in, being disarmed
    let mut st = flying();
    st.vehicles[BODY_FOLLOWER] = vehicle(1, 0, 0, FlightState::Disarming);
    step(
        &mut s,
        Phase::Touchdown,
        [0.0, 0.0, -1.5],
        [0.0, 0.01, -1.497],
        st,
    );
    st.vehicles[BODY_FOLLOWER] = vehicle(1, 0, 0, FlightState::Done);
    step(
        &mut s,
        Phase::Landed,
        [0.0, 0.0, -1.5],
        [0.0, 0.01, -1.497],
        st,
    );
}
