//! The proximity models and contact change the forces as documented.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use perch_arena::{
    cheeseman_bennett, wake_fraction, Arena, ArenaConfig, BODY_FOLLOWER, BODY_TARGET, G,
};

fn arena(ge: bool, dw: bool) -> Arena {
    let mut c = ArenaConfig::default().ideal();
    c.physics.ground_effect = ge;
    c.physics.downwash = dw;
    let mut a = Arena::new(c, 11).unwrap();
    a.set_vision_loopback(Some(5_000_000));
    a.run_for(0.3);
    a
}

#[test]
fn cheeseman_bennett_and_the_wake_model() {
    let r = 0.0635;
    assert!((cheeseman_bennett(r, r, 2.0) - 1.0 / (1.0 - 1.0 / 16.0)).abs() < 1e-12);
    assert!((cheeseman_bennett(5.0, r, 2.0) - 1.0).abs() < 1e-3);
    assert_eq!(cheeseman_bennett(0.01, r, 1.5), 1.5);
    // the wake's intercepted fraction grows as the separation shrinks
    let f: Vec<f64> = [3.0, 1.5, 0.8, 0.3]
        .iter()
        .map(|d| wake_fraction(*d, 0.09, 0.25, 12f64.to_radians()))
        .collect();
    assert!(f.windows(2).all(|w| w[0] < w[1]), "{f:?}");
    assert!(f[3] > 0.95 && f[0] < 0.3, "{f:?}");
}

fn mean_over(a: &mut Arena, secs: f64, above: f64, mut g: impl FnMut(&Arena) -> f64) -> f64 {
    let zc = a.contact_z_r();
    let (mut s, mut n) = (0.0, 0.0);
    stream2(
        a,
        secs,
        |i, _| {
            if i == 0 {
                pos_sp(1, [0.0, 0.0, -1.5])
            } else {
                pos_sp(2, [0.0, 0.0, -1.5 - zc - above])
            }
        },
        |a, _| {
            s += g(a);
            n += 1.0;
        },
    );
    s / n
}

#[test]
fn ground_effect_lowers_the_followers_thrust_over_the_platform() {
    let mut on = arena(true, false);
    stack(&mut on, 0.03, 6.0);
    let mut off = arena(false, false);
    stack(&mut off, 0.03, 6.0);
    let t_on = mean_over(&mut on, 2.0, 0.03, |a| a.bodies()[BODY_FOLLOWER].thrust_n);
    let t_off = mean_over(&mut off, 2.0, 0.03, |a| a.bodies()[BODY_FOLLOWER].thrust_n);
    let k = on.forces().ground_effect_follower;
    println!("follower 3 cm over the platform: thrust {t_on:.2} N with ground effect (factor {k:.3}), {t_off:.2} N without");
    assert!(k > 1.02, "{k}");
    // the rotors need 1/k of the thrust for the same lift
    assert!((t_on * k / t_off - 1.0).abs() < 0.03, "{t_on} {t_off} {k}");
}

#[test]
fn downwash_pushes_the_carrier_down_more_as_the_separation_shrinks() {
    let mut a = arena(false, true);
    stack(&mut a, 1.2, 6.0);
    let far = mean_over(&mut a, 2.0, 1.2, |a| a.forces().downwash_n);
    let t_far = mean_over(&mut a, 2.0, 1.2, |a| a.bodies()[BODY_TARGET].thrust_n);
    mean_over(&mut a, 6.0, 0.1, |_| 0.0);
    let near = mean_over(&mut a, 2.0, 0.1, |a| a.forces().downwash_n);
    let t_near = mean_over(&mut a, 2.0, 0.1, |a| a.bodies()[BODY_TARGET].thrust_n);
    let w = 0.73 * G;
    println!("downwash on the carrier: {far:.2} N at 1.2 m, {near:.2} N at 0.1 m (follower weight {w:.2} N); carrier thrust {t_far:.2} -> {t_near:.2} N");
    assert!(
        near > far && near > 0.8 * w && near < 1.2 * w,
        "{far} {near}"
    );
    assert!(
        (t_near - t_far - (near - far)).abs() < 0.15 * (near - far),
        "the carrier's thrust carries the downwash"
    );
}

#[test]
fn contact_stops_the_follower_and_loads_the_carrier() {
    let mut a = arena(true, true);
    stack(&mut a, 0.5, 6.0);
    let t_before = mean_over(&mut a, 1.0, 0.5, |a| a.bodies()[BODY_TARGET].thrust_n);
    let dw_before = a.forces().downwash_n;
    assert_eq!(a.truth().touchdown_sim_ns, 0);
    // descend through the platform: the setpoint goes 0.1 m below the contact
    let t0 = a.sim_ns();
    let zc = a.contact_z_r();
    stream2(
        &mut a,
        6.0,
        |i, t| {
            if i == 0 {
                pos_sp(1, [0.0, 0.0, -1.5])
            } else {
                let z = (-1.5 - zc - 0.5 + 0.3 * t).min(-1.5 - zc + 0.1);
                setpoint(2, [0.0, 0.0, z], [0.0, 0.0, 0.3], [0.0; 3], 2048)
            }
        },
        |_, _| {},
    );
    let truth = a.truth();
    assert!(truth.touchdown_sim_ns > t0, "touchdown recorded");
    assert!(
        truth.in_contact == 1 && truth.off_platform == 0,
        "{truth:?}"
    );
    println!(
        "touchdown after {:.2} s at dz_r = {:.3} m/s, offset {:.3} m",
        (truth.touchdown_sim_ns - t0) as f64 * 1e-9,
        truth.touchdown_dz_r,
        truth.touchdown_offset_m
    );
    assert!(truth.touchdown_dz_r < 0.0 && truth.touchdown_dz_r > -0.5);
    // the follower rests on the platform: same vertical speed as the carrier
    let (bt, bf) = (a.bodies()[0], a.bodies()[1]);
    assert!((bf.v.z - bt.v.z).abs() < 0.02);
    assert!((bt.p.z - bf.p.z - zc).abs() < 0.01, "z_r = contact z_r");
    // the follower lands (low thrust) and disarms; the carrier carries its whole weight
    stream2(
        &mut a,
        4.0,
        |i, _| {
            if i == 0 {
                pos_sp(1, [0.0, 0.0, -1.5])
            } else {
                pos_sp(2, [0.0, 0.0, -1.0])
            }
        },
        |_, _| {},
    );
    assert!(
        !a.px4(BODY_FOLLOWER).armed(),
        "the follower disarmed on the platform"
    );
    let t_after = mean_over(&mut a, 2.0, 0.0, |a| a.bodies()[BODY_TARGET].thrust_n);
    let load = a.forces().platform_normal_n;
    println!("carrier thrust {t_before:.2} N with the follower 0.5 m above (downwash {dw_before:.2} N), {t_after:.2} N with it resting (normal force {load:.2} N)");
    assert!((load - 0.73 * G).abs() < 0.3, "{load}");
    // the carrier now carries the follower's weight instead of its downwash
    assert!(
        (t_after - t_before - (0.73 * G - dw_before)).abs() < 1.0,
        "{t_before} {t_after}"
    );
    assert!(
        (a.bodies()[0].p.z + 1.5).abs() < 0.05,
        "the carrier holds its altitude"
    );
}

#[test]
fn landing_off_the_edge_is_detected() {
    let mut a = arena(false, false);
    stack(&mut a, 0.5, 6.0);
    let zc = a.contact_z_r();
    stream2(
        &mut a,
        8.0,
        |i, t| {
            if i == 0 {
                pos_sp(1, [0.0, 0.0, -1.5])
            } else {
                pos_sp(2, [0.0, 0.36, (-1.5 - zc - 0.5 + 0.3 * t).min(-1.5 + 0.3)])
            }
        },
        |_, _| {},
    );
    assert_eq!(a.truth().off_platform, 1, "{:?}", a.truth());
}
