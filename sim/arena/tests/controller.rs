//! The simulated PX4 controller's step responses and hover band.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use perch_arena::{Arena, ArenaConfig, BODY_FOLLOWER, BODY_TARGET};

fn takeoff(a: &mut Arena, i: usize, hover: [f64; 3]) {
    let sys = a.px4(i).system_id;
    offboard_and_arm(a, i);
    stream(a, i, 8.0, |_| pos_sp(sys, hover), |_, _| {});
}

#[test]
fn altitude_step_of_one_metre() {
    let mut a = ideal_arena(1);
    let i = BODY_FOLLOWER;
    let sys = a.px4(i).system_id;
    let p0 = a.bodies()[i].p;
    takeoff(&mut a, i, [p0.x, p0.y, -1.5]);
    let z0 = a.bodies()[i].p.z;
    assert!((z0 + 1.5).abs() < 0.02, "hover at -1.5, got {z0}");
    let mut zs = Vec::new();
    stream(
        &mut a,
        i,
        10.0,
        |_| pos_sp(sys, [p0.x, p0.y, -2.5]),
        |a, _| zs.push(a.bodies()[i].p.z),
    );
    let f = step_figures(&zs, 0.001, -1.5, -2.5, 0.05);
    println!("altitude step 1 m (ANT-R): rise 10-90 % {:.2} s, overshoot {:.1} %, settling (5 %) {:.2} s", f.rise_s, f.overshoot_pct, f.settle_s);
    // PX4's cascade: MPC_Z_P = 1 1/s plus the velocity PI: first-order-like, rise ~ 1.6 s
    assert!((1.0..3.0).contains(&f.rise_s), "{f:?}");
    assert!(f.overshoot_pct < 10.0, "{f:?}");
    assert!(f.settle_s < 5.0, "{f:?}");
}

#[test]
fn horizontal_step_of_one_metre() {
    let mut a = ideal_arena(2);
    let i = BODY_TARGET;
    let sys = a.px4(i).system_id;
    let p0 = a.bodies()[i].p;
    takeoff(&mut a, i, [p0.x, p0.y, -1.5]);
    let x0 = a.bodies()[i].p.x;
    let mut xs = Vec::new();
    stream(
        &mut a,
        i,
        10.0,
        |_| pos_sp(sys, [x0 + 1.0, p0.y, -1.5]),
        |a, _| xs.push(a.bodies()[i].p.x),
    );
    let f = step_figures(&xs, 0.001, x0, x0 + 1.0, 0.05);
    println!("horizontal step 1 m (CARRIER-1): rise 10-90 % {:.2} s, overshoot {:.1} %, settling (5 %) {:.2} s", f.rise_s, f.overshoot_pct, f.settle_s);
    // MPC_XY_P = 0.95 1/s with the velocity PID (I and D): rise ~ 1.5 s, a little overshoot
    assert!((1.0..3.0).contains(&f.rise_s), "{f:?}");
    assert!(f.overshoot_pct < 15.0, "{f:?}");
    assert!(f.settle_s < 6.0, "{f:?}");
}

#[test]
fn hover_band_with_noise() {
    let mut a = Arena::new(ArenaConfig::default(), 3).unwrap();
    a.set_vision_loopback(Some(8_000_000));
    a.run_for(0.3);
    let i = BODY_TARGET;
    let sys = a.px4(i).system_id;
    let p0 = a.bodies()[i].p;
    takeoff(&mut a, i, [p0.x, p0.y, -1.5]);
    let mut worst: f64 = 0.0;
    stream(
        &mut a,
        i,
        20.0,
        |_| pos_sp(sys, [p0.x, p0.y, -1.5]),
        |a, _| {
            let p = a.bodies()[i].p;
            let e = ((p.x - p0.x).powi(2) + (p.y - p0.y).powi(2) + (p.z + 1.5).powi(2)).sqrt();
            worst = worst.max(e);
        },
    );
    println!(
        "hover with mocap noise: largest 3-D error over 20 s = {:.1} mm",
        worst * 1e3
    );
    assert!(worst < 0.02, "hover band 20 mm, got {worst}");
}

#[test]
fn real_time_factor_as_a_library() {
    let mut a = Arena::new(ArenaConfig::default(), 5).unwrap();
    a.set_vision_loopback(Some(5_000_000));
    a.run_for(0.3);
    offboard_and_arm(&mut a, BODY_TARGET);
    let t0 = std::time::Instant::now();
    let s0 = a.sim_ns();
    stream(
        &mut a,
        BODY_TARGET,
        60.0,
        |_| pos_sp(1, [0.0, 0.0, -1.5]),
        |_, _| {},
    );
    let rtf = (a.sim_ns() - s0) as f64 * 1e-9 / t0.elapsed().as_secs_f64();
    println!("real-time factor as a library (all models on, 1 kHz): {rtf:.0} sim s per wall s");
    assert!(rtf > 10.0, "{rtf}");
}

#[test]
#[allow(clippy::float_cmp)] // exact: the force set is the force read back
fn an_external_force_pushes_the_follower_and_the_controller_brings_it_back() {
    use perch_arena::ExternalForceError;
    let mut a = ideal_arena(4);
    let i = BODY_FOLLOWER;
    let sys = a.px4(i).system_id;
    let p0 = a.bodies()[i].p;
    let hover = [p0.x, p0.y, -1.5];
    takeoff(&mut a, i, hover);
    let nan = a.set_external_force(i, [0.0, f64::NAN, 0.0]);
    assert!(
        matches!(nan, Err(ExternalForceError::NotFinite(_))),
        "{nan:?}"
    );
    println!("refused: {}", nan.unwrap_err());
    assert!(matches!(
        a.set_external_force(2, [1.0, 0.0, 0.0]),
        Err(ExternalForceError::NoSuchBody(2))
    ));
    assert_eq!(a.external_force(i), [0.0; 3], "refusals change nothing");
    // a lateral gust of 40 % of the weight along +E for 0.5 s
    let push = 0.4 * a.presets()[i].mass_kg * perch_arena::G;
    a.set_external_force(i, [0.0, push, 0.0]).unwrap();
    assert_eq!(a.external_force(i), [0.0, push, 0.0]);
    let mut max_e: f64 = 0.0;
    stream(
        &mut a,
        i,
        0.5,
        |_| pos_sp(sys, hover),
        |a, _| max_e = max_e.max(a.bodies()[i].p.y - p0.y),
    );
    a.set_external_force(i, [0.0; 3]).unwrap();
    let mut end = 0.0;
    stream(
        &mut a,
        i,
        12.0,
        |_| pos_sp(sys, hover),
        |a, _| end = a.bodies()[i].p.y - p0.y,
    );
    println!(
        "gust of {push:.2} N for 0.5 s: pushed {:.3} m east, {:.3} m left 12 s after",
        max_e, end
    );
    assert!(
        max_e > 0.05,
        "the gust moved the follower east: {max_e:.3} m"
    );
    // the velocity integrator wound up against the push unwinds slowly: back within 5 cm
    assert!(end.abs() < 0.05, "back near its setpoint: {end:.3} m");
}
