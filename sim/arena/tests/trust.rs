//! The arena's vehicles pin their ground station as a real vehicle's udpin link must: the
//! first address with a valid MAVLink frame, moved only by a valid frame of that system. A
//! stranger at 50 Hz (garbage, another system's HEARTBEAT) gets no datagram. The NatNet
//! server streams to at most 8 CONNECTed clients; a hostile SET_MESSAGE_INTERVAL is bounded
//! or refused and the streams keep sane rates.
#![allow(clippy::unwrap_used)]

mod common;

use common::peers::{ports, spawn_arena as spawn, Reaped};
use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType, COMMAND_LONG_DATA,
    HEARTBEAT_DATA,
};
use mavlink::MavHeader;
use perch_natnet::{client_sender, encode_connect, peek_message_id};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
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

/// Two vehicles on `base + 2` (target) and `base + 3` (follower), NatNet unicast only to
/// CONNECTed clients, the command port on `base` when `natnet` is set.
fn arena_config(base: u16, natnet: bool) -> std::path::PathBuf {
    let natnet = if natnet {
        format!(
            "natnet_version = \"4.1\"\nnatnet_command = \"127.0.0.1:{base}\"\nnatnet_data_port = {}\n",
            base + 4
        )
    } else {
        String::new()
    };
    let text = format!(
        "[pipeline]\nnamespace = \"arenat{pid}x{base}\"\n[arena]\nnatnet_dest = \"\"\n{natnet}seed = 3\n\
         [[arena.vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:{t}\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[arena.vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:{f}\"\nsystem_id = 2\nbody_id = 2\npreset = \"ANT-R\"\nstart_ned = [0.0, 2.0, 0.0]\n",
        pid = std::process::id(),
        t = base + 2,
        f = base + 3
    );
    let cfg = std::env::temp_dir().join(format!("arena-trust-{}-{base}.toml", std::process::id()));
    std::fs::write(&cfg, text).unwrap();
    cfg
}

#[test]
fn a_stranger_cannot_take_the_arena_vehicles_output() {
    let base = ports();
    let cfg = arena_config(base, false);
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

/// The most NatNet clients the arena streams to (`MAX_NATNET_CLIENTS` of sim/arena/src/run.rs).
const MAX_NATNET_CLIENTS: usize = 8;

#[test]
fn natnet_streams_to_at_most_eight_connected_clients_and_the_arena_keeps_running() {
    let base = ports();
    let cfg = arena_config(base, true);
    let log = cfg.with_extension("log");
    let mut arena = Reaped(
        Command::new(env!("CARGO_BIN_EXE_perch-arena"))
            .args(["--config", &cfg.to_string_lossy(), "--log-level", "warn"])
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&log).unwrap())
            .stderr(std::fs::File::create(log.with_extension("err")).unwrap())
            .spawn()
            .unwrap(),
    );
    let server = format!("127.0.0.1:{base}");
    let connect = encode_connect(&client_sender(None)).unwrap();
    let clients: Vec<UdpSocket> = (0..12)
        .map(|_| {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
            s
        })
        .collect();
    // the first client CONNECTs until the server answers (the arena is up)
    let mut buf = [0u8; 65536];
    let deadline = Instant::now() + Duration::from_secs(20);
    'up: loop {
        clients[0].send_to(&connect, &server).unwrap();
        let wait = Instant::now() + Duration::from_millis(100);
        while Instant::now() < wait {
            if clients[0].recv_from(&mut buf).is_ok() {
                break 'up;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the arena never answered CONNECT"
        );
    }
    // then eleven more, one CONNECT each, in order
    for c in &clients[1..] {
        c.send_to(&connect, &server).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let frames_for_2_s = |clients: &[UdpSocket]| -> (Vec<u32>, Vec<u32>) {
        let (mut frames, mut any) = (vec![0u32; clients.len()], vec![0u32; clients.len()]);
        let mut buf = [0u8; 65536];
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until {
            for (k, c) in clients.iter().enumerate() {
                while let Ok((n, _)) = c.recv_from(&mut buf) {
                    any[k] += 1;
                    if peek_message_id(&buf[..n]) == Some(7) {
                        frames[k] += 1;
                    }
                }
            }
        }
        (frames, any)
    };
    let (frames, any) = frames_for_2_s(&clients);
    println!("NatNet frames per client over 2 s (12 CONNECTed): {frames:?}");
    let streamed = frames.iter().filter(|n| **n > 10).count();
    assert_eq!(streamed, MAX_NATNET_CLIENTS, "{frames:?}");
    // the first eight are served; the overflow gets nothing, not even SERVERINFO
    assert!(
        frames[..MAX_NATNET_CLIENTS].iter().all(|n| *n > 10),
        "{frames:?}"
    );
    assert!(any[MAX_NATNET_CLIENTS..].iter().all(|n| *n == 0), "{any:?}");
    // a client that disconnects frees its place for one that was refused
    clients[0].send_to(&[9, 0, 0, 0], &server).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    while clients[0].recv_from(&mut buf).is_ok() {}
    clients[MAX_NATNET_CLIENTS]
        .send_to(&connect, &server)
        .unwrap();
    let (frames, _) = frames_for_2_s(&clients);
    println!("after one DISCONNECT and one more CONNECT: {frames:?}");
    assert!(frames[0] <= 2, "{frames:?}");
    assert!(frames[MAX_NATNET_CLIENTS] > 10, "{frames:?}");
    assert_eq!(
        frames.iter().filter(|n| **n > 10).count(),
        MAX_NATNET_CLIENTS
    );
    assert!(
        arena.0.try_wait().unwrap().is_none(),
        "the arena exited under a CONNECT flood"
    );
    drop(arena);
    let logs = std::fs::read_to_string(&log).unwrap_or_default()
        + &std::fs::read_to_string(log.with_extension("err")).unwrap_or_default();
    // 4 refused: logged at the 1st, 2nd and 4th
    let refused = logs.matches("NatNet CONNECT refused").count();
    assert_eq!(refused, 3, "{logs}");
    assert!(logs.contains("(4 refused so far)"), "{logs}");
    for f in [cfg.clone(), log.clone(), log.with_extension("err")] {
        let _ = std::fs::remove_file(f);
    }
}

fn set_interval(msg_id: f32, interval_us: f32) -> Vec<u8> {
    let mut out = Vec::new();
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: msg_id,
        param2: interval_us,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 2,
        target_component: 1,
        confirmation: 0,
    });
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut out, header, &msg).unwrap();
    out
}

#[test]
fn a_hostile_message_interval_over_udp_is_bounded_or_refused_and_the_streams_stay_sane() {
    let base = ports();
    let cfg = arena_config(base, false);
    let mut arena = spawn(&cfg);
    let vehicle = format!("127.0.0.1:{}", base + 3);
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    gcs.set_read_timeout(Some(Duration::from_millis(5)))
        .unwrap();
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
    // receives for `d`: the ACKs of SET_MESSAGE_INTERVAL and the ATTITUDEs (id 30)
    let mut listen = |d: Duration| -> (Vec<MavResult>, u32) {
        let (mut acks, mut attitudes) = (Vec::new(), 0);
        let until = Instant::now() + d;
        while Instant::now() < until {
            if let Ok((n, _)) = gcs.recv_from(&mut buf) {
                perch_arena::parse_datagram(&buf[..n], |_, m| match m {
                    MavMessage::COMMAND_ACK(a)
                        if a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
                    {
                        acks.push(a.result)
                    }
                    MavMessage::ATTITUDE(_) => attitudes += 1,
                    _ => {}
                });
            }
        }
        (acks, attitudes)
    };
    // (interval asked, µs; the acknowledgement; ATTITUDEs in the next second)
    let accepted = MavResult::MAV_RESULT_ACCEPTED;
    let steps: [(f32, MavResult, std::ops::RangeInclusive<u32>); 10] = [
        (0.0, accepted, 30..=70),                        // the default, 50 Hz
        (f32::MAX, accepted, 0..=1),                     // bounded to 100 s
        (0.0, accepted, 30..=70),                        // and back at once
        (-2.0, accepted, 0..=0),                         // below -1: disabled, as -1
        (f32::NAN, MavResult::MAV_RESULT_DENIED, 0..=0), // refused, still disabled
        (0.0, accepted, 30..=70),
        (1e30, accepted, 0..=1),
        (-1e30, accepted, 0..=0),
        (f32::NAN, MavResult::MAV_RESULT_DENIED, 0..=0),
        (10_000.0, accepted, 60..=140), // 100 Hz: the stream clock still works
    ];
    for (us, result, rate) in steps {
        // asked until acknowledged (the arena's network model loses 0.5 %)
        let mut acks = Vec::new();
        for _ in 0..20 {
            gcs.send_to(&set_interval(30.0, us), &vehicle).unwrap();
            acks = listen(Duration::from_millis(200)).0;
            if !acks.is_empty() {
                break;
            }
        }
        assert_eq!(acks.first(), Some(&result), "interval {us} µs: {acks:?}");
        let (_, attitudes) = listen(Duration::from_secs(1));
        println!("SET_MESSAGE_INTERVAL ATTITUDE {us} µs: {result:?}, {attitudes} ATTITUDE/s");
        assert!(
            rate.contains(&attitudes),
            "interval {us} µs: {attitudes} ATTITUDE/s"
        );
        assert!(arena.0.try_wait().unwrap().is_none(), "the arena exited");
    }
    let _ = std::fs::remove_file(&cfg);
}
