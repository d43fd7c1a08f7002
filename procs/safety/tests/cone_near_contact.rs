//! The cone near contact: H_b never tighter than what the platform tolerates, and no cone hold
//! of a follower whose gear already rests on the deck.
mod common;
use common::*;
use perch_ipc::{reason, Phase, SafetyState};
use perch_safety::*;

/// CARRIER-1's platform and ANT-R's gear, with the arena's contact gap.
fn platform() -> SafetyConfig {
    SafetyConfig {
        contact_z_r_m: 0.17,
        platform_half_m: 0.25,
        gear_half_m: 0.08,
        ..Default::default()
    }
}

/// The follower `off` m off-centre and `gap` m above contact.
fn at(gap: f64, off: f64) -> ([f64; 3], [f64; 3]) {
    (TGT, [TGT[0] + off, TGT[1], TGT[2] - 0.17 - gap])
}

#[test]
fn h_b_near_contact_is_the_platform_tolerance_less_the_margin() {
    let c = platform();
    assert!((c.platform_h_b() - 0.14).abs() < 1e-12);
    let (t, f) = at(0.01, 0.0);
    let (_, h_b, _) = cone_figures(&frame(1, T0, t, f), &limits(&c)).expect("figures");
    assert!((h_b - 0.14).abs() < 1e-9, "H_b {h_b}");
    // higher up the cone of eq. 28 is wider than the floor and rules
    let (t, f) = at(0.5, 0.0);
    let (_, h_b, _) = cone_figures(&frame(1, T0, t, f), &limits(&c)).expect("figures");
    assert!((h_b - (0.5 * 0.5 + 0.1)).abs() < 1e-9, "H_b {h_b}");
    // without a platform: eq. 28 alone, q at contact
    let (t, f) = at(0.0, 0.0);
    let c0 = SafetyConfig {
        contact_z_r_m: 0.17,
        ..Default::default()
    };
    let (_, h_b, _) = cone_figures(&frame(1, T0, t, f), &limits(&c0)).expect("figures");
    assert!((h_b - 0.1).abs() < 1e-9);
}

#[test]
fn a_gear_that_does_not_fit_the_platform_is_refused() {
    let c = SafetyConfig {
        platform_half_m: 0.1,
        gear_half_m: 0.2,
        ..Default::default()
    };
    let e = c.validate().expect_err("refused");
    assert!(e.to_string().contains("gear_half_m"), "{e}");
}

/// Safe, or holding for the cone, with the follower `off` m off-centre `gap` above contact in
/// the landing.
fn verdict(c: &SafetyConfig, gap: f64, off: f64) -> (SafetyState, u32) {
    let mut s = Supervisor::new(c).expect("valid");
    s.on_vehicles(flying());
    let (t, f) = at(gap, off);
    let mut d = None;
    for k in 0..10u64 {
        let now = T0 + k * 20 * MS;
        s.on_frame(noisy(k + 1, now - MS, t, f), now);
        let mut sp = setpoint(k + 1, now, Phase::Landing, t, f);
        sp.reference.z_r = gap.max(0.0);
        s.on_setpoint(sp, now);
        d = Some(s.evaluate(now));
    }
    let d = d.expect("a decision");
    (state(&d), d.verdict.reasons)
}

#[test]
fn twelve_centimetres_off_centre_near_contact_is_inside_the_cone() {
    // eq. 28 alone would hold it (H_b = 0.1 + 0.5 * 0.03 = 0.115 m)
    let (s, r) = verdict(&platform(), 0.03, 0.12);
    assert_eq!(s, SafetyState::Safe, "reasons {r:#x}");
    let c0 = SafetyConfig {
        contact_z_r_m: 0.17,
        ..Default::default()
    };
    let (s, r) = verdict(&c0, 0.03, 0.12);
    assert_eq!(s, SafetyState::Hold);
    assert!(r & reason::CONE != 0);
}

#[test]
fn a_follower_resting_on_the_deck_is_never_held_by_the_cone() {
    // 0.16 m off-centre, gear on the deck: outside the floor (0.14 m), still on the platform
    let (s, r) = verdict(&platform(), 0.0, 0.16);
    assert_eq!(r & reason::CONE, 0, "state {s:?}, reasons {r:#x}");
    // the same offset 10 cm above the deck is held
    let (s, r) = verdict(&platform(), 0.10, 0.16 + 0.1);
    assert_eq!(s, SafetyState::Hold, "reasons {r:#x}");
    assert!(r & reason::CONE != 0);
    // beside the platform at deck height (the gear over nothing) the cone still holds
    let (_, r) = verdict(&platform(), 0.0, 0.40);
    assert!(r & reason::CONE != 0, "reasons {r:#x}");
}

#[test]
fn a_follower_reading_a_centimetre_and_a_half_above_the_deck_is_in_contact() {
    // a platform height taped 5 mm out, or the deck's cushion under the press: the gear reads
    // 15 mm up, 0.16 m off-centre, still over the platform: pressed down, not lifted 0.15 m
    let (s, r) = verdict(&platform(), 0.015, 0.16);
    assert_eq!(r & reason::CONE, 0, "state {s:?}, reasons {r:#x}");
    // beyond the band (3 cm up) the same offset is held
    let (s, r) = verdict(&platform(), 0.03, 0.16);
    assert_eq!(s, SafetyState::Hold, "reasons {r:#x}");
    assert!(r & reason::CONE != 0);
}
