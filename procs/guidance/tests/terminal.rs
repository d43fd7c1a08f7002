//! The end of a landing without I/O: the terminal phase that closes the last centimetres for
//! both type masks, the contact timeout, contact only when the gap is still, a hold in the
//! law's last braking; the carrier's feed-forward against the follower's wake and the
//! chase's lead.
#![allow(clippy::float_cmp)]

use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, ReferenceTarget};
use perch_ipc::{
    BodyPose, Law as WireLaw, MocapFrame, Phase, SafetyState, Setpoint, Verdict, BODY_FOLLOWER,
};

const T0: u64 = 1_000_000_000;
const PERIOD: u64 = 10_000_000;
/// The target's D (it hovers there).
const D_T: f64 = -1.5;
/// How far the follower lags the reference in these flights, m.
const LAG_M: f64 = 0.05;

fn tick(index: u64) -> Tick {
    Tick {
        index,
        deadline_ns: T0 + index * PERIOD,
        lateness_ns: 0,
        skipped: 0,
    }
}

fn body(p: [f64; 3], v: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        velocity: v,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

/// A frame at tick `k`: the target hovering at D_T, the follower `gap` above contact (no
/// contact offset in these configs), descending at `rate` m/s.
fn frame(k: u64, gap: f64, rate: f64) -> MocapFrame {
    MocapFrame {
        seq: k + 1,
        frame_number: k + 1000,
        capture_ns: T0 + k * PERIOD,
        receive_ns: T0 + k * PERIOD,
        publish_ns: T0 + k * PERIOD,
        bodies: [
            body([0.0, 0.0, D_T], [0.0; 3]),
            body([0.0, 0.0, D_T - gap], [0.0, 0.0, rate]),
        ],
    }
}

fn cfg(law: WireLaw) -> GuidanceConfig {
    let mut c = GuidanceConfig {
        law,
        autostart: true,
        reference_target: ReferenceTarget::Setpoint,
        target_hover_ned: [0.0, 0.0, D_T],
        ..Default::default()
    };
    c.touchdown.contact_frames = 10;
    c.touchdown.contact_tolerance_m = 0.01;
    c
}

struct Run {
    g: Guidance,
    k: u64,
    last: Option<Setpoint>,
}

impl Run {
    fn new(c: &GuidanceConfig) -> Self {
        Self {
            g: Guidance::new(c),
            k: 0,
            last: None,
        }
    }
    /// One tick with the follower `gap` above contact descending at `rate`.
    fn step(&mut self, gap: f64, rate: f64) {
        let f = frame(self.k, gap, rate);
        if let Some(sp) = self.g.tick(Some(&f), &tick(self.k)) {
            self.last = Some(sp);
        }
        self.k += 1;
    }
    fn follower(&self) -> perch_ipc::VehicleSetpoint {
        self.last.expect("a setpoint").vehicles[BODY_FOLLOWER]
    }
}

/// The follower follows the reference down 5 cm behind it (an autopilot's lag), until the
/// reference lands.
fn fly_to_reference_touchdown(r: &mut Run, z0: f64) {
    let mut gap = z0;
    r.step(gap, 0.0);
    assert_eq!(r.g.phase(), Phase::Landing, "autostart");
    while !r.g.reference().landed {
        r.step(gap, 0.0);
        gap = r.g.reference().z_r + LAG_M;
        assert!(r.k < 2000, "the reference never landed");
    }
}

#[test]
fn with_feed_forward_the_set_point_goes_on_through_the_deck_at_the_closing_speed() {
    let c = cfg(WireLaw::JerkLimited);
    let mut r = Run::new(&c);
    fly_to_reference_touchdown(&mut r, 0.5);
    // the terminal set-point starts at the follower, 5 cm above the deck, then descends
    for _ in 0..100 {
        r.step(LAG_M, 0.0);
    }
    assert_eq!(r.g.phase(), Phase::Landing);
    let f = r.follower();
    assert_eq!(f.type_mask, 2048);
    let v = c.terminal.closing_speed_mps;
    assert!((f.velocity[2] - v).abs() < 1e-9, "{:?}", f.velocity);
    // 1 s of terminal phase at 0.1 m/s (reached at 0.5 m/s²) from 5 cm above the deck
    let depth = f.position[2] - D_T;
    assert!(depth > 0.03 && depth < 0.05, "{depth} m below the deck");
    // the published reference is the gap, never below 0
    assert_eq!(r.last.expect("sp").reference.z_r, 0.0);
    assert!((r.last.expect("sp").reference.dz_r + v).abs() < 1e-9);
}

#[test]
fn position_only_aims_below_the_deck_so_the_p_loop_yields_the_closing_speed() {
    let mut c = cfg(WireLaw::BangZeroBang);
    c.type_mask = 2552;
    let mut r = Run::new(&c);
    fly_to_reference_touchdown(&mut r, 0.3);
    r.step(0.2, 0.0); // PX4 lags 20 cm
    r.step(0.2, 0.0);
    let f = r.follower();
    assert_eq!(f.type_mask, 2552);
    let lead = c.terminal.closing_speed_mps / c.terminal.px4_z_p;
    let depth = f.position[2] - D_T;
    assert!(
        depth >= lead && depth < lead + 0.01,
        "aimed {depth} m below the deck, want {lead}"
    );
}

#[test]
fn no_contact_within_the_timeout_aborts_and_is_counted() {
    let c = cfg(WireLaw::JerkLimited);
    let mut r = Run::new(&c);
    fly_to_reference_touchdown(&mut r, 0.4);
    // stuck 5 cm above the deck: the set-point reaches the deck ~0.6 s later, then the timeout
    let mut n = 0u64;
    while r.g.phase() != Phase::Abort && n < 1000 {
        r.step(LAG_M, 0.0);
        n += 1;
    }
    assert_eq!(r.g.phase(), Phase::Abort);
    let t = n as f64 * 0.01;
    let timeout = c.terminal.contact_timeout_s;
    assert!(
        t > timeout + 0.3 && t < timeout + 1.0,
        "aborted {t} s after the reference's touchdown (timeout {timeout} s from the deck)"
    );
    assert_eq!(r.g.counters().contact_timeouts, 1);
    assert!(r.g.last_report().is_none(), "no landing reported");
}

#[test]
fn a_follower_floating_within_the_tolerance_is_not_in_contact_a_still_one_is() {
    let c = cfg(WireLaw::JerkLimited);
    let mut r = Run::new(&c);
    fly_to_reference_touchdown(&mut r, 0.3);
    // creeping down through the tolerance band at 4.5 cm/s: 9 mm in 20 frames
    let mut gap = 0.0099;
    for _ in 0..20 {
        r.step(gap, 0.0);
        gap -= 0.00045;
    }
    assert_eq!(r.g.phase(), Phase::Landing, "a moving gap is no contact");
    // resting: the gap still (with 0.5 mm of alternating noise)
    for i in 0..12 {
        r.step(if i % 2 == 0 { 0.0005 } else { -0.0005 }, 0.0);
    }
    assert_eq!(r.g.phase(), Phase::Touchdown);
    let rep = r.g.last_report().expect("a report");
    let wait = rep
        .contact_wait_s
        .expect("contact came in the terminal phase");
    assert!(wait > 0.2 && wait < 0.4, "waited {wait} s");
    // the press starts where the terminal set-point was (no step up)
    let d_before = r.follower().position[2];
    r.step(0.0, 0.0);
    r.step(0.0, 0.0);
    assert!(r.follower().position[2] >= d_before - 1e-9);
}

#[test]
fn a_hold_in_the_last_braking_holds_above_the_deck_and_resume_restarts_the_touchdown() {
    let c = cfg(WireLaw::BangZeroBang);
    let mut r = Run::new(&c);
    // fly until the reference is in its last braking, 3 cm above the deck
    let mut gap = 0.5;
    r.step(gap, 0.0);
    while r.g.reference().z_r > 0.03 {
        r.step(gap, 0.0);
        gap = r.g.reference().z_r + LAG_M;
    }
    r.g.on_verdict(&Verdict {
        state: SafetyState::Hold as u8,
        ..Default::default()
    })
    .expect("verdict");
    for _ in 0..300 {
        r.step(gap, 0.0);
    }
    assert_eq!(r.g.phase(), Phase::Hold);
    assert!(
        !r.g.reference().landed,
        "a hold does not land the reference"
    );
    assert!(r.g.reference().z_r > 0.0);
    assert_eq!(r.g.landing_time_s(), None);
    // resume: the law lands from the measured gap, the touchdown is this one's
    r.g.on_verdict(&Verdict::default()).expect("verdict");
    let resumed = r.k;
    fly_to_reference_touchdown(&mut r, gap);
    let t = r.g.landing_time_s().expect("landed");
    assert!(
        t >= (resumed as f64) * 0.01 - 1e-9,
        "touchdown at {t} s, resumed at {} s",
        resumed as f64 * 0.01
    );
}

#[test]
fn a_jump_in_the_poses_is_no_velocity() {
    let mut c = cfg(WireLaw::JerkLimited);
    c.reference_target = ReferenceTarget::Measured;
    let mut r = Run::new(&c);
    for _ in 0..20 {
        r.step(0.8, 0.0);
    }
    // a tracker that froze then caught up: one frame's finite difference of 60 m/s
    r.step(0.2, 60.0);
    assert_eq!(r.g.counters().velocities_rejected, 1);
    let (_, dz) = r.g.measured_filtered().expect("tracked");
    assert!(dz.abs() < 0.5, "the filtered rate took the jump: {dz}");
    // the chase's feed-forward stays that of a hovering carrier
    let f = r.follower();
    assert!(f.velocity[0].abs() < 1e-9 && f.velocity[1].abs() < 1e-9);
}

/// A frame with the follower `gap` above contact and `off` metres north of the target.
fn frame_off(k: u64, gap: f64, off: f64) -> MocapFrame {
    let mut f = frame(k, gap, 0.0);
    f.bodies[BODY_FOLLOWER].position[0] = off;
    f
}

#[test]
fn the_wake_feed_forward_lifts_the_carrier_by_the_modelled_push_and_grows_near_the_deck() {
    let mut c = cfg(WireLaw::JerkLimited);
    c.autostart = false;
    c.wake.gain = 1.0;
    let w = c.wake;
    // the push: all of the follower's weight near the deck, less far above it, none off the
    // platform by a jet's width or below the deck
    let weight = w.follower_mass_kg * 9.80665;
    let near = w.push_n(0.01, 0.0, 0.0);
    let far = w.push_n(1.5, 0.0, 0.0);
    assert!(
        near > 0.95 * weight && near <= weight,
        "{near} N of {weight} N"
    );
    assert!(far > 0.2 * weight && far < 0.6 * weight, "{far} N at 1.5 m");
    assert_eq!(w.push_n(0.5, 2.0, 0.0), 0.0, "off the platform");
    assert_eq!(w.push_n(-0.2, 0.0, 0.0), 0.0, "below the deck");
    assert_eq!(w.push_n(f64::NAN, 0.0, 0.0), 0.0);
    // braking lifts harder and pushes harder
    assert!(w.push_n(0.3, 0.0, 1.0) > w.push_n(0.3, 0.0, 0.0));
    // in guidance: the carrier's set-point carries it, upward (NED negative), type_mask 2048,
    // while both fly (none for a carrier on the floor)
    let mut flying = perch_ipc::VehicleStatus::default();
    for v in &mut flying.vehicles {
        v.armed = 1;
        v.flight = perch_ipc::FlightState::Flying as u8;
    }
    let mut g = Guidance::new(&c);
    let carrier = |g: &mut Guidance, k: u64, gap: f64| {
        let mut out = None;
        for j in 0..2 {
            if let Some(sp) = g.tick(Some(&frame_off(2 * k + j, gap, 0.0)), &tick(2 * k + j)) {
                out = Some(sp.vehicles[perch_ipc::BODY_TARGET]);
            }
        }
        out.expect("a setpoint every other tick")
    };
    let grounded = carrier(&mut g, 0, 1.5);
    assert_eq!(grounded.accel, [0.0; 3], "not flying: no feed-forward");
    g.on_vehicles(&flying);
    let high = carrier(&mut g, 1, 1.5);
    let low = carrier(&mut g, 2, 0.02);
    assert_eq!(low.type_mask, 2048);
    assert!(
        high.accel[2] < 0.0 && low.accel[2] < high.accel[2],
        "{high:?} {low:?}"
    );
    let want = -w.push_n(0.02, 0.0, 0.0) / w.carrier_mass_kg;
    assert!(
        (low.accel[2] - want).abs() < 1e-9,
        "{} vs {want}",
        low.accel[2]
    );
    assert_eq!(low.velocity, [0.0; 3]);
    // off: nothing, and the landing's own type_mask
    c.wake.gain = 0.0;
    let mut g = Guidance::new(&c);
    g.on_vehicles(&flying);
    let off = carrier(&mut g, 0, 0.02);
    assert_eq!(off.accel, [0.0; 3]);
}

#[test]
fn the_config_refuses_a_wake_chase_or_damping_out_of_range() {
    for (what, set) in [
        (
            "wake.gain",
            (|c: &mut GuidanceConfig| c.wake.gain = 2.0) as fn(&mut GuidanceConfig),
        ),
        ("wake.gain", |c| c.wake.gain = f64::NAN),
        ("wake.carrier_mass_kg", |c| c.wake.carrier_mass_kg = 0.0),
        ("wake.spread_deg", |c| c.wake.spread_deg = 60.0),
        ("chase_gain", |c| c.chase_gain = -1.0),
        ("chase_gain", |c| c.chase_gain = 3.0),
        ("damping.follower_per_s", |c| c.damping.follower_per_s = 9.0),
        ("damping.carrier_per_s", |c| c.damping.carrier_per_s = -1.0),
        ("damping.filter_s", |c| c.damping.filter_s = f64::NAN),
        ("terminal.px4_z_vel_p_acc", |c| {
            c.terminal.px4_z_vel_p_acc = -1.0
        }),
    ] {
        let mut c = cfg(WireLaw::JerkLimited);
        set(&mut c);
        let e = c.validate().expect_err(what);
        assert!(e.to_string().contains(what), "{e}");
    }
}

#[test]
fn while_landing_the_chase_leads_the_carrier_by_the_measured_offset() {
    let mut c = cfg(WireLaw::JerkLimited);
    c.chase_gain = 1.0;
    let mut r = Run::new(&c);
    // the follower 0.1 m north of the carrier, 1 m above: the set-point 0.1 m south of it
    let mut last = None;
    for k in 0..4 {
        if let Some(sp) = r.g.tick(Some(&frame_off(k, 1.0, 0.1)), &tick(k)) {
            last = Some(sp);
        }
    }
    assert_eq!(r.g.phase(), Phase::Landing);
    let f = last.expect("a setpoint").vehicles[BODY_FOLLOWER];
    assert!((f.position[0] + 0.1).abs() < 1e-9, "{:?}", f.position);
    // without it, the carrier's own N, E (eqs. 25-26)
    c.chase_gain = 0.0;
    let mut r = Run::new(&c);
    let mut last = None;
    for k in 0..4 {
        if let Some(sp) = r.g.tick(Some(&frame_off(k, 1.0, 0.1)), &tick(k)) {
            last = Some(sp);
        }
    }
    assert_eq!(
        last.expect("a setpoint").vehicles[BODY_FOLLOWER].position[0],
        0.0
    );
}

/// The last set-points of two guidances, one with `[guidance.damping]` on and one without,
/// fed the same frames: the follower descending at `rate` (1 m above contact, then the
/// reference's landing) and the carrier rising at `carrier_up`.
fn damped_and_not(mask: u16, rate: f64, carrier_up: f64) -> [Setpoint; 2] {
    let mut flying = perch_ipc::VehicleStatus::default();
    for v in &mut flying.vehicles {
        v.armed = 1;
        v.flight = perch_ipc::FlightState::Flying as u8;
    }
    let out = [4.0, 0.0].map(|k| {
        let mut c = cfg(WireLaw::JerkLimited);
        c.type_mask = mask;
        c.jerk_limited.type_mask = mask;
        c.wake.gain = 1.0;
        c.damping.follower_per_s = k;
        c.damping.carrier_per_s = k;
        let mut g = Guidance::new(&c);
        g.on_vehicles(&flying);
        let mut last = None;
        for k in 0..60 {
            let mut f = frame(k, 1.0, rate);
            f.bodies[perch_ipc::BODY_TARGET].velocity[2] = -carrier_up;
            if let Some(sp) = g.tick(Some(&f), &tick(k)) {
                last = Some(sp);
            }
        }
        assert_eq!(g.phase(), Phase::Landing);
        last.expect("set-points")
    });
    out
}

#[test]
fn with_feed_forward_the_damping_opposes_each_vehicle_s_vertical_velocity_error() {
    // the follower descends at 1 m/s, faster than its set-point (the law's vmax is 0.8 m/s),
    // the carrier rises at 0.05 m/s
    let [on, off] = damped_and_not(2048, 1.0, 0.05);
    let (f_on, f_off) = (on.vehicles[BODY_FOLLOWER], off.vehicles[BODY_FOLLOWER]);
    assert_eq!(
        f_on.velocity, f_off.velocity,
        "the damping is acceleration only"
    );
    let want = -4.0 * (1.0 - f_on.velocity[2]);
    let got = f_on.accel[2] - f_off.accel[2];
    // the filter (20 ms) has converged over 0.6 s of steady frames
    assert!(
        (got - want).abs() < 1e-3,
        "follower {got} m/s², want {want}"
    );
    assert!(
        got < 0.0,
        "a follower descending too fast is lifted (NED up)"
    );
    let t = perch_ipc::BODY_TARGET;
    let carrier = on.vehicles[t].accel[2] - off.vehicles[t].accel[2];
    assert!(
        (carrier - 4.0 * 0.05).abs() < 1e-3,
        "a rising carrier is pushed down: {carrier} m/s²"
    );
    // position only: PX4 ignores the acceleration, and guidance sends none of it
    let [on, off] = damped_and_not(2552, 0.3, 0.05);
    assert_eq!(on.vehicles[BODY_FOLLOWER], off.vehicles[BODY_FOLLOWER]);
}

#[test]
fn position_only_flies_the_ground_effect_as_an_offset_below_the_terminal_set_point() {
    let depth = |radius: f64| {
        let mut c = cfg(WireLaw::BangZeroBang);
        c.type_mask = 2552;
        c.terminal.ground_effect_rotor_radius_m = radius;
        c.terminal.px4_z_vel_p_acc = 4.0;
        let mut r = Run::new(&c);
        fly_to_reference_touchdown(&mut r, 0.3);
        r.step(0.02, 0.0);
        r.step(0.02, 0.0);
        (r.follower().position[2] - D_T, c.terminal)
    };
    let (plain, _) = depth(0.0);
    let (with, t) = depth(0.0635);
    let want = t.ground_effect_ff(0.02) / (t.px4_z_vel_p_acc * t.px4_z_p);
    assert!(want > 0.05, "ANT-R's cushion 2 cm above the deck: {want} m");
    assert!(
        ((with - plain) - want).abs() < 1e-9,
        "offset {} m, want {want} m",
        with - plain
    );
}
