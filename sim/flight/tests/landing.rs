//! Landings through the arena: the feed-forward chosen per landing, the terminal phase that
//! ends every law on the deck, and the live-flow defaults (no autostart).
#![allow(clippy::unwrap_used)]

use perch_flight::{safety_config, Flight};
use perch_ipc::{Law, OperatorOp, Phase, BODY_FOLLOWER};

fn fly(law: Law, mask: Option<u16>, seed: u64) -> (Flight, f64) {
    let mut f = Flight::new(seed, Some(&safety_config(0.17))).unwrap();
    f.to_ready(law).unwrap();
    let k = f.g.counters().frames; // any tick index: the request takes the next tick
    f.g.request_with(OperatorOp::Land, law, mask, k).unwrap();
    let t0 = f.t();
    f.until("touchdown or abort", |f| {
        matches!(f.g.phase(), Phase::Touchdown | Phase::Abort)
    })
    .unwrap();
    (f, t0)
}

#[test]
fn each_law_flies_the_feed_forward_asked_for_and_lands_on_the_deck() {
    for (law, mask, want) in [
        (Law::BangBang, Some(2048), 2048),
        (Law::BangBang, Some(2552), 2552),
        (Law::BangZeroBang, None, 2552),
        (Law::JerkLimited, None, 2048),
        (Law::JerkLimited, Some(2552), 2552),
    ] {
        let (mut f, t0) = fly(law, mask, 5);
        let sent = f.take_sent();
        let landing: Vec<_> = sent
            .iter()
            .filter(|s| s.command.phase == Phase::Landing as u8)
            .collect();
        assert!(!landing.is_empty());
        assert!(
            landing
                .iter()
                .all(|s| s.command.vehicles[BODY_FOLLOWER].type_mask == want),
            "{law} {mask:?}: not every landing command had type_mask {want}"
        );
        assert_eq!(f.g.phase(), Phase::Touchdown, "{law} {mask:?}: aborted");
        let rep = *f.g.last_report().unwrap();
        assert_eq!(rep.type_mask, want);
        // the detected contact is a real one: the arena's truth touched down, and within 0.3 s
        f.for_s(0.3, |_| {});
        let truth = f.arena.truth();
        assert!(
            truth.touchdown_sim_ns != 0,
            "{law} {mask:?}: no physical contact"
        );
        let t_truth = truth.touchdown_sim_ns as f64 * 1e-9 - t0;
        println!(
            "{law} {want}: t_l {:.2} s (truth {t_truth:.2} s), |dz_r| {:.3} m/s, contact wait {:?} s",
            rep.t_land_s,
            truth.touchdown_dz_r.abs(),
            rep.contact_wait_s
        );
        assert!(
            (rep.t_land_s - t_truth).abs() < 0.3,
            "{law} {mask:?}: contact detected at {:.2} s, the truth at {t_truth:.2} s",
            rep.t_land_s
        );
        assert!(truth.touchdown_dz_r.abs() < 0.5, "{law}: a hard touchdown");
        assert_eq!(truth.off_platform, 0);
    }
}

#[test]
fn the_launch_file_values_do_not_autostart() {
    let f = Flight::new(1, None).unwrap();
    assert!(!f.g.config().autostart);
    let shipped = perch_common::PipelineFile::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../pipeline.toml"
    ))
    .unwrap();
    let g = perch_guidance::GuidanceConfig::from_file(&shipped).unwrap();
    assert!(!g.autostart, "the shipped pipeline.toml must not autostart");
    // the trials fly what the shipped file flies
    let mine = f.g.config();
    assert_eq!(g.terminal, mine.terminal);
    assert_eq!(g.jerk_limited, mine.jerk_limited);
    assert_eq!(g.touchdown, mine.touchdown);
    assert_eq!(g.wake, mine.wake);
    assert_eq!(g.damping, mine.damping);
    assert_eq!(g.chase_gain, mine.chase_gain);
    assert_eq!(g.setpoint_lead_ms, mine.setpoint_lead_ms);
}

/// The carrier's largest sink below its hover point, m, and the touchdown speed, m/s, of a
/// jerk-limited landing in the arena with the wake feed-forward's gain `gain`.
fn carrier_sink(gain: f64) -> (f64, f64) {
    let arena = perch_arena::ArenaConfig::default();
    let cz = perch_arena::contact_z_r(&perch_arena::CARRIER_1, &perch_arena::ANT_R);
    let mut gc = perch_flight::guidance_config(cz);
    gc.wake.gain = gain;
    let hover = gc.target_hover_ned[2];
    let mut f = Flight::with_configs(arena, gc, 3, Some(&safety_config(cz))).unwrap();
    f.to_ready(Law::JerkLimited).unwrap();
    f.take_sent();
    f.land(Law::JerkLimited).unwrap();
    let mut sink: f64 = 0.0;
    f.until("touchdown or abort", |f| {
        matches!(f.g.phase(), Phase::Touchdown | Phase::Abort)
    })
    .unwrap();
    for s in f.take_sent() {
        sink = sink.max(s.truth.bodies[perch_ipc::BODY_TARGET].position[2] - hover);
    }
    assert_eq!(f.g.phase(), Phase::Touchdown);
    (sink, f.arena.truth().touchdown_dz_r.abs())
}

#[test]
fn the_wake_feed_forward_keeps_the_carrier_from_sinking_under_the_landing_follower() {
    let (with, v_with) = carrier_sink(1.0);
    let (without, v_without) = carrier_sink(0.0);
    println!(
        "carrier sink {with:.3} m with the wake feed-forward ({v_with:.3} m/s at contact), \
         {without:.3} m without ({v_without:.3} m/s)"
    );
    assert!(
        without > 0.15,
        "the arena's wake sinks the carrier: {without} m"
    );
    assert!(with < 0.06, "with the feed-forward: {with} m");
    // (touchdown speeds are judged as distributions, by perch trials, not by one landing)
}
