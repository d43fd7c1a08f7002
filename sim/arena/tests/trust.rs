//! The arena's vehicles pin their ground station as a real vehicle's udpin link must: the
//! first address with a valid MAVLink frame, moved only by a valid frame of that system. A
//! stranger at 50 Hz (garbage, another system's HEARTBEAT) gets no datagram.
#![allow(clippy::unwrap_used)]

mod common;

use common::peers::{ports, spawn_arena as spawn};
use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};
use mavlink::MavHeader;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn heartbeat(system_id: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    mavlink::write_v2_msg(
        &mut out,
        MavHeader {
            system_id: system_id.into(),
            component_id: 190,
            sequence: 0,
        },
        &msg,
    )
    .unwrap();
    out
}

#[test]
fn a_stranger_cannot_take_the_arena_vehicles_output() {
    let base = ports();
    let text = format!(
        "[pipeline]\nnamespace = \"arenat{pid}x{base}\"\n[arena]\nnatnet_dest = \"\"\nseed = 3\n\
         [[arena.vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:{t}\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[arena.vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:{f}\"\nsystem_id = 2\nbody_id = 2\npreset = \"ANT-R\"\nstart_ned = [0.0, 2.0, 0.0]\n",
        pid = std::process::id(),
        t = base + 2,
        f = base + 3
    );
    let cfg = std::env::temp_dir().join(format!("arena-trust-{}-{base}.toml", std::process::id()));
    std::fs::write(&cfg, text).unwrap();
    let _arena = spawn(&cfg);
    let vehicle = format!("127.0.0.1:{}", base + 3);
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    for s in [&gcs, &stranger] {
        s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    }
    // the ground station speaks until the vehicle answers
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        gcs.send_to(&heartbeat(255), &vehicle).unwrap();
        if gcs.recv_from(&mut buf).is_ok() {
            break;
        }
        assert!(Instant::now() < deadline, "the arena never answered");
        std::thread::sleep(Duration::from_millis(50));
    }
    // 2 s of a stranger at 50 Hz
    let (mut to_gcs, mut to_stranger) = (0, 0);
    let start = Instant::now();
    for i in 0..100u32 {
        let d = if i % 2 == 0 { vec![0x42] } else { heartbeat(7) };
        stranger.send_to(&d, &vehicle).unwrap();
        if i % 25 == 0 {
            gcs.send_to(&heartbeat(255), &vehicle).unwrap();
        }
        let due = start + Duration::from_millis(20 * (u64::from(i) + 1));
        while Instant::now() < due {
            if gcs.recv_from(&mut buf).is_ok() {
                to_gcs += 1;
            }
            if stranger.recv_from(&mut buf).is_ok() {
                to_stranger += 1;
            }
        }
    }
    println!("arena hijack: 100 stranger datagrams, to the stranger {to_stranger}, to the ground station {to_gcs}");
    assert_eq!(to_stranger, 0);
    assert!(to_gcs > 20, "{to_gcs}");
    let _ = std::fs::remove_file(&cfg);
}

/// `[arena]` with `key = value` set (a dotted key goes into its sub-table; `vehicle.` keys into
/// the follower's entry), checked as the arena checks it at start.
fn arena_config_with(key: &str, value: &str) -> Result<(), String> {
    let mut top = String::new();
    let mut follower = String::new();
    let mut table = String::new();
    match key.rsplit_once('.') {
        Some(("vehicle", k)) => follower = format!("{k} = {value}\n"),
        Some((t, k)) => table = format!("[{t}]\n{k} = {value}\n"),
        None => top = format!("{key} = {value}\n"),
    }
    if !follower.starts_with("start_ned") {
        follower.push_str("start_ned = [0.0, 2.0, 0.0]\n");
    }
    let text = format!(
        "{top}[[vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:1\"\nsystem_id = 1\nbody_id = 1\n\
         preset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:2\"\nsystem_id = 2\nbody_id = 2\n\
         preset = \"ANT-R\"\n{follower}{table}"
    );
    let cfg: perch_arena::ArenaConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
    cfg.validate().map_err(|e| e.to_string())
}

#[test]
fn every_numeric_arena_key_refuses_nan_infinite_negative_and_absurd_values_naming_the_key() {
    arena_config_with("seed", "1").expect("the base loads");
    let nonfinite = ["nan", "inf", "-inf"];
    // (key, bad values beyond NaN and infinities)
    let floats: &[(&str, &[&str])] = &[
        ("rate_hz", &["0.0", "-100.0", "1e9"]),
        ("physics_dt_s", &["0.0", "-0.001", "1.0"]),
        ("tick_s", &["-0.005", "10.0"]),
        ("vehicle.start_yaw", &["1e300"]),
        ("vehicle.start_ned", &[]),
        ("mocap.position_sigma_m", &["-0.001", "1e300"]),
        ("mocap.attitude_sigma_rad", &["-0.001", "1e300"]),
        // made nanoseconds (latency_s * 1e9) and added to the clock
        ("mocap.latency_s", &["-0.003", "1e12"]),
        ("mocap.frame_drop_prob", &["-0.1", "1.5"]),
        // made nanoseconds (ms * 1e6) and added to the clock
        ("network.up.latency_ms", &["-3.0", "18446744073710.0"]),
        ("network.up.jitter_ms", &["-1.5", "1e300"]),
        ("network.down.latency_ms", &["-3.0", "18446744073710.0"]),
        ("network.down.jitter_ms", &["-1.5", "1e300"]),
        ("network.up.loss", &["-0.1", "2.0"]),
        ("network.down.loss", &["-0.1", "2.0"]),
        ("physics.turbulence_sigma", &["-0.03", "1e300"]),
        ("physics.turbulence_scale_m", &["0.0", "-0.5", "1e300"]),
        ("physics.turbulence_tau_s", &["0.0", "-0.2", "1e300"]),
        ("physics.wake_spread_deg", &["0.0", "-12.0", "90.0"]),
        ("physics.ground_effect_max", &["0.5", "1e300"]),
        ("physics.floor_d", &["1e300"]),
        ("physics.contact_stiffness", &["0.0", "-3000.0", "1e300"]),
        ("physics.friction", &["-0.6", "1e300"]),
        ("physics.wind_ned", &[]),
        ("mocap.tracking_lost", &[]),
    ];
    let mut refused = 0;
    for (key, extra) in floats {
        let arrays = ["[nan, 0.0, 0.0]", "[0.0, inf, 0.0]", "[0.0, 0.0, 1e300]"];
        let values: Vec<String> = match *key {
            "vehicle.start_ned" | "physics.wind_ned" => {
                arrays.iter().map(|s| s.to_string()).collect()
            }
            "mocap.tracking_lost" => vec![
                "[[2.0, nan, 1.0]]".into(),
                "[[2.0, 0.0, inf]]".into(),
                "[[2.0, 5.0, 1.0]]".into(),
            ],
            _ => nonfinite
                .iter()
                .chain(extra.iter())
                .map(|s| s.to_string())
                .collect(),
        };
        // the error names the key's last part (`latency_ms` of `network.up`: the whole path)
        let named = key.strip_prefix("vehicle.").unwrap_or(key);
        for value in values {
            let e =
                arena_config_with(key, &value).expect_err(&format!("{key} = {value} was accepted"));
            assert!(e.contains(named), "{key} = {value}: {e}");
            refused += 1;
        }
    }
    // integers: a clock of 0 Hz or one whose ticks would leave u64; a negative one is a type error
    for value in ["0", "-1", "18446744073710000"] {
        let e = arena_config_with("clock_hz", value).expect_err(value);
        assert!(e.contains("clock_hz"), "clock_hz = {value}: {e}");
        refused += 1;
    }
    println!("{refused} bad [arena] values refused, each naming its key");
    // the bounds themselves are accepted
    for (key, value) in [
        ("physics.wake_spread_deg", "80.0"),
        ("physics.ground_effect_max", "1.0"),
        ("network.up.latency_ms", "10000.0"),
        ("clock_hz", "10000000000"),
        ("mocap.tracking_lost", "[[2.0, 1.0, 2.0]]"),
    ] {
        arena_config_with(key, value).unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
    }
}
