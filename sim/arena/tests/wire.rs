//! The arena as a library with the network model in the loop ([`MavWire`]): a ground station
//! written with rust-mavlink talks real MAVLink 2 datagrams to the follower through the Wi-Fi
//! defaults of `[arena.network]` (3 ms, 1.5 ms jitter, 0.5 % loss each way), faster than real
//! time: vision from the arena's frames, a 50 Hz setpoint stream, OFFBOARD and arming retried
//! until acknowledged (as the link does), a 1 m climb. The delays and the losses seen at the
//! ground station are those of the model; the same seed gives the same run.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use mavlink::dialects::common::{
    MavCmd, MavMessage, MavResult, COMMAND_LONG_DATA, TIMESYNC_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use mavlink::MavHeader;
use perch_arena::{
    main_mode, parse_datagram, Arena, ArenaConfig, MavWire, BODY_FOLLOWER, BODY_TARGET,
};
use std::time::Instant;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn datagram(m: &MavMessage) -> Vec<u8> {
    let mut out = Vec::new();
    mavlink::write_v2_msg(&mut out, GCS, m).unwrap();
    out
}

fn command(target: u8, cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: cmd,
        target_system: target,
        target_component: 1,
        confirmation: 0,
    })
}

/// What the ground station saw of one flight.
#[derive(Debug, Default, PartialEq)]
struct Seen {
    /// TIMESYNC round trips, ns of simulated time.
    rtt_ns: Vec<u64>,
    /// TIMESYNC requests sent.
    timesync_sent: u64,
    /// COMMAND_LONGs sent before OFFBOARD and arming were both accepted.
    commands_sent: u64,
    accepted: Vec<MavCmd>,
    /// The follower's true altitude climb after the flight, m.
    climb_m: f64,
    /// Every datagram received, in order (to compare two runs).
    received: Vec<Vec<u8>>,
    lost: u64,
    carrier_heartbeats: u64,
}

/// Flies the follower up 1 m from the floor through the wire; returns what the GCS saw.
fn fly(cfg: ArenaConfig, seed: u64) -> Seen {
    let mut arena = Arena::new(cfg, seed).unwrap();
    let mut wire = MavWire::new(arena.config());
    let sys = arena.config().vehicle[BODY_FOLLOWER].system_id;
    let f = BODY_FOLLOWER;
    let start = arena.bodies()[f].p;
    let mut seen = Seen::default();
    let mut next_sp = 0u64;
    let mut next_cmd = 1_000_000_000u64; // after 1 s of setpoints, as the link does
    let mut next_ts = 0u64;
    let (mut offboard, mut armed) = (false, false);
    let end = 14_000_000_000u64;
    while arena.sim_ns() < end {
        let now = arena.sim_ns();
        // vision: every frame of the follower, as the link forwards it
        for s in arena.take_frames() {
            let b = s.bodies[f];
            let m = MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
                usec: s.sim_ns / 1000,
                x: b.position[0] as f32,
                y: b.position[1] as f32,
                z: b.position[2] as f32,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
                covariance: [f32::NAN; 21],
                reset_counter: 0,
            });
            wire.send(f, now, &datagram(&m));
        }
        if now >= next_sp {
            let z = if armed { start.z - 1.0 } else { start.z };
            let m = MavMessage::SET_POSITION_TARGET_LOCAL_NED(pos_sp(sys, [start.x, start.y, z]));
            wire.send(f, now, &datagram(&m));
            next_sp += 20_000_000;
        }
        if now >= next_ts {
            let m = MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: now as i64,
                ..Default::default()
            });
            wire.send(f, now, &datagram(&m));
            seen.timesync_sent += 1;
            next_ts += 100_000_000;
        }
        if now >= next_cmd && !(offboard && armed) {
            let m = if !offboard {
                command(sys, SET_MODE, 1.0, main_mode::OFFBOARD as f32)
            } else {
                command(sys, ARM, 1.0, 0.0)
            };
            wire.send(f, now, &datagram(&m));
            seen.commands_sent += 1;
            next_cmd = now + 50_000_000; // a retry if no ACK in 50 ms
        }
        wire.step(&mut arena);
        let now = arena.sim_ns();
        while let Some(d) = wire.recv(f, now) {
            parse_datagram(&d, |_, m| match m {
                MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED => {
                    seen.accepted.push(a.command);
                    match a.command {
                        MavCmd::MAV_CMD_DO_SET_MODE => offboard = true,
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => armed = true,
                        _ => {}
                    }
                    next_cmd = now;
                }
                MavMessage::TIMESYNC(t) if t.tc1 != 0 => {
                    seen.rtt_ns.push(now - t.ts1 as u64);
                }
                _ => {}
            });
            seen.received.push(d);
        }
        // the carrier, spoken to by nobody, still sends its telemetry from its own system id
        while let Some(d) = wire.recv(BODY_TARGET, now) {
            parse_datagram(&d, |h, m| {
                assert_eq!(h.system_id, 1);
                if matches!(m, MavMessage::HEARTBEAT(_)) {
                    seen.carrier_heartbeats += 1;
                }
            });
        }
    }
    seen.climb_m = start.z - arena.bodies()[f].p.z;
    seen.lost = wire.counters().lost;
    assert_eq!(wire.counters().undecodable, 0);
    assert!(wire.vehicle(f).counters.vision > 1000);
    assert!(seen.carrier_heartbeats >= 12, "{}", seen.carrier_heartbeats);
    seen
}

fn pct(v: &[u64], p: f64) -> u64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    s[((s.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn a_ground_station_flies_the_follower_through_the_wifi_model() {
    let cfg = ArenaConfig::default();
    let (up, down) = (cfg.network.up, cfg.network.down);
    let t0 = Instant::now();
    let seen = fly(cfg.clone(), 5);
    let wall = t0.elapsed().as_secs_f64();
    let p50 = pct(&seen.rtt_ns, 0.5) as f64 * 1e-6;
    let p99 = pct(&seen.rtt_ns, 0.99) as f64 * 1e-6;
    let min = pct(&seen.rtt_ns, 0.0) as f64 * 1e-6;
    let answered = seen.rtt_ns.len() as f64 / seen.timesync_sent as f64;
    println!(
        "library flight through the network model: 14 s simulated in {wall:.2} s wall; TIMESYNC \
         round trip min {min:.2} / p50 {p50:.2} / p99 {p99:.2} ms, {:.1} % answered; {} \
         datagrams lost; {} commands sent for OFFBOARD + arm; climbed {:.3} m",
        answered * 100.0,
        seen.lost,
        seen.commands_sent,
        seen.climb_m
    );
    // latency: never under the two fixed latencies; the median adds the jitter's mean
    // (|N(0, s)| has mean 0.8 s, two legs)
    let fixed = up.latency_ms + down.latency_ms;
    assert!(min >= fixed - 1.01, "round trip {min} ms under {fixed} ms"); // 1 ms physics step
    let expect = fixed + 0.8 * (up.jitter_ms + down.jitter_ms);
    assert!(
        (p50 - expect).abs() < 2.0,
        "median round trip {p50} ms, the model gives about {expect} ms"
    );
    // loss: some datagrams are lost (0.5 % of several thousand each way), and it is not more
    // than a few times the model's
    assert!(seen.lost > 0, "no datagram lost in 14 s at 0.5 %");
    assert!(answered > 0.95 && answered < 1.0 + 1e-9, "{answered}");
    // the protocol still works: OFFBOARD then arm accepted, the follower climbed 1 m
    assert!(seen.accepted.contains(&MavCmd::MAV_CMD_DO_SET_MODE));
    assert!(seen
        .accepted
        .contains(&MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    assert!(
        (seen.climb_m - 1.0).abs() < 0.1,
        "the follower climbed {} m, not 1 m",
        seen.climb_m
    );
    // faster than real time
    assert!(wall < 14.0, "14 simulated seconds took {wall} s");
}

#[test]
fn the_same_seed_gives_the_same_datagrams_and_another_seed_other_losses() {
    let a = fly(ArenaConfig::default(), 11);
    let b = fly(ArenaConfig::default(), 11);
    assert_eq!(a, b, "two runs with seed 11 differ");
    let c = fly(ArenaConfig::default(), 12);
    assert_ne!(a.received, c.received);
}

#[test]
fn an_ideal_network_delivers_everything_within_a_physics_step() {
    let seen = fly(ArenaConfig::default().ideal(), 5);
    assert_eq!(seen.lost, 0);
    // every request answered (the last one may still be on its way when the flight ends)
    assert!(seen.rtt_ns.len() as u64 + 1 >= seen.timesync_sent);
    assert!(
        pct(&seen.rtt_ns, 1.0) <= 1_000_000,
        "{:?}",
        pct(&seen.rtt_ns, 1.0)
    );
    // with no loss, one command each: OFFBOARD, then arm
    assert_eq!(seen.commands_sent, 2);
}
