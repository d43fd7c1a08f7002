//! The delays of the mocap and link stand-ins: frames reach guidance and commands the vehicles
//! exactly as late as asked, in order, and a landing still lands through them.
#![allow(clippy::unwrap_used)]

use perch_flight::{safety_config, Flight, Latency};
use perch_ipc::{Law, Phase};

const MS: u64 = 1_000_000;

fn flight(latency: Latency) -> Flight {
    let mut f = Flight::new(3, Some(&safety_config(0.17))).unwrap();
    f.latency = latency;
    f
}

#[test]
fn frames_arrive_as_late_as_motive_and_the_lan_make_them() {
    let mut f = flight(Latency {
        mocap_ns: 6 * MS,
        ..Default::default()
    });
    f.for_s(0.5, |_| {});
    let fr = f.frame().copied().unwrap();
    assert_eq!(fr.receive_ns - fr.capture_ns, 6 * MS, "{fr:?}");
    // guidance's newest frame is at least 6 ms old at its tick
    assert!(f.now_ns() - fr.capture_ns >= 6 * MS);
}

#[test]
fn commands_reach_the_vehicles_after_the_link_delay_and_in_order() {
    let mut f = flight(Latency {
        link_ns: 20 * MS,
        link_jitter_ns: 8 * MS,
        seed: 9,
        ..Default::default()
    });
    f.for_s(2.0, |_| {});
    let sent = f.take_sent();
    assert!(sent.len() > 50, "{} commands", sent.len());
    let mut delays = Vec::new();
    for w in sent.windows(2) {
        assert!(
            w[0].t_ns <= w[1].t_ns,
            "a command overtook the one before it"
        );
    }
    // origin: the guidance tick of the setpoint (safety repeats a 50 Hz setpoint on the tick
    // after it, so the first command of each origin left at that tick)
    let mut last_origin = None;
    for s in &sent {
        if last_origin == Some(s.command.origin_ns) {
            continue;
        }
        last_origin = Some(s.command.origin_ns);
        let d = s.t_ns - s.command.origin_ns;
        assert!((20 * MS..=29 * MS).contains(&d), "delay {d} ns");
        delays.push(d);
    }
    delays.sort_unstable();
    assert!(
        delays[delays.len() - 1] - delays[0] >= 4 * MS,
        "the jitter spreads the delays: {:?}..{:?}",
        delays.first(),
        delays.last()
    );
}

#[test]
fn a_landing_lands_through_the_delays() {
    let mut f = flight(Latency {
        mocap_ns: 8 * MS,
        link_ns: 10 * MS,
        link_jitter_ns: 5 * MS,
        seed: 1,
    });
    f.to_ready(Law::JerkLimited).unwrap();
    f.land(Law::JerkLimited).unwrap();
    f.until("touchdown or abort", |f| {
        matches!(f.g.phase(), Phase::Touchdown | Phase::Abort)
    })
    .unwrap();
    assert_eq!(f.g.phase(), Phase::Touchdown);
}
