//! The `perch-arena` binary against real peers: pymavlink as a user's ground station (with the
//! official NatNet SDK Python client decoding the stream), the NatNet 4.1 handshake and stream
//! over a real socket (read with perch-natnet's decoder: the encoder's bytes themselves are
//! checked against the SDK's decoder by tests/natnetsdk.rs), and the process's CPU use at
//! 100 Hz.
//!
//! Needs the venv with pymavlink and natnetsdk: `PERCH_PYTHON`, else `<repo>/.venv/bin/python`.
#![allow(clippy::unwrap_used)]

mod common;

use common::peers::{ports, python, spawn_arena as spawn};
use perch_natnet::{decode, decode_frame, Message, NatNetVersion};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn config(base: u16, version: &str, network: bool) -> PathBuf {
    let net = if network {
        ""
    } else {
        "[arena.network.up]\nlatency_ms = 0.0\njitter_ms = 0.0\nloss = 0.0\n[arena.network.down]\nlatency_ms = 0.0\njitter_ms = 0.0\nloss = 0.0\n"
    };
    let text = format!(
        "[pipeline]\nnamespace = \"arena{pid}x{base}\"\n[arena]\nnatnet_dest = \"127.0.0.1:{d}\"\nnatnet_version = \"{version}\"\nnatnet_command = \"127.0.0.1:{c}\"\nseed = 3\n\
         [[arena.vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:{t}\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[arena.vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:{f}\"\nsystem_id = 2\nbody_id = 2\npreset = \"ANT-R\"\nstart_ned = [0.0, 2.0, 0.0]\n{net}",
        pid = std::process::id(), d = base, c = base + 1, t = base + 2, f = base + 3
    );
    let p = std::env::temp_dir().join(format!("arena-{}-{base}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn pymavlink_gcs_arms_takes_off_one_metre_and_lands() {
    let py = python();
    let base = ports();
    let cfg = config(base, "3.0", true);
    let _arena = spawn(&cfg);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/py/arena_gcs.py");
    let out = Command::new(py)
        .arg(script)
        .args([base + 3, base, 2, 2, 3, 0].map(|v| v.to_string()))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    println!("{stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or("{}")).unwrap();
    assert!(
        v["frames"].as_u64().unwrap() > 100,
        "natnetsdk decoded the stream"
    );
    let first = &v["first_pose"];
    assert!(
        (first[1].as_f64().unwrap() - 2.0).abs() < 0.01,
        "the follower starts 2 m east: {first}"
    );
    assert_eq!(
        v["refused_offboard_first"], 1,
        "OFFBOARD without a stream: TEMPORARILY_REJECTED"
    );
    assert_eq!(v["offboard_seen"], true);
    assert_eq!(v["armed_seen"], true);
    let climb = v["max_climb_m"].as_f64().unwrap();
    assert!((0.9..1.15).contains(&climb), "climbed {climb} m");
    assert_eq!(v["disarmed_after_land"], true, "{v}");
    let seen: Vec<u64> = v["landed_state_seen"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert!(
        seen.contains(&2) && seen.contains(&4) && seen.last() == Some(&1),
        "landed states {seen:?}"
    );
}

#[test]
fn natnet_4_1_frames_and_modeldef_over_the_socket_and_cpu_is_low() {
    let base = ports();
    let cfg = config(base, "4.1", false);
    let rx = UdpSocket::bind(("127.0.0.1", base)).unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut arena = spawn(&cfg);
    // MODELDEF and SERVERINFO on the command port
    let cmd = UdpSocket::bind("127.0.0.1:0").unwrap();
    cmd.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut buf = vec![0u8; 65536];
    let mut got_info = false;
    let mut names = Vec::new();
    for _ in 0..20 {
        let _ = cmd.send_to(&[0, 0, 0, 0], ("127.0.0.1", base + 1));
        let _ = cmd.send_to(&[4, 0, 0, 0], ("127.0.0.1", base + 1));
        while let Ok(n) = cmd.recv(&mut buf) {
            match decode(&buf[..n], NatNetVersion::V4_1) {
                Ok(Message::ServerInfo(i)) => {
                    got_info = i.stream.is_some_and(|s| s.clock_hz == 10_000_000)
                }
                Ok(Message::ModelDef(d)) => {
                    names = d
                        .iter()
                        .filter_map(|x| match x {
                            perch_natnet::DataDescription::RigidBody(r) => {
                                Some((r.name.clone(), r.id))
                            }
                            _ => None,
                        })
                        .collect()
                }
                _ => {}
            }
            if got_info && !names.is_empty() {
                break;
            }
        }
        if got_info && !names.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(got_info, "SERVERINFO");
    assert_eq!(
        names,
        vec![("target".to_string(), 1), ("follower".to_string(), 2)]
    );
    // frames at 100 Hz, both bodies on the floor: target origin 0.25 m up, follower 2 m east
    let t0 = Instant::now();
    let mut frames = 0;
    let mut last = -1;
    while t0.elapsed() < Duration::from_secs(3) {
        let Ok(n) = rx.recv(&mut buf) else { continue };
        let f = decode_frame(&buf[..n], NatNetVersion::V4_1).unwrap();
        assert!(f.frame_number > last);
        last = f.frame_number;
        let t = f.rigid_body(1).unwrap();
        let fo = f.rigid_body(2).unwrap();
        assert!(t.tracking_valid() && fo.tracking_valid());
        // the gear springs settle by weight / stiffness = 3.3 mm
        assert!(
            (t.position[1] - 0.2485).abs() < 0.004,
            "Y-up height {:?}",
            t.position
        );
        assert!(
            (fo.position[2] - 2.0).abs() < 0.003,
            "Motive z = east {:?}",
            fo.position
        );
        let ticks = f.ticks.unwrap();
        assert_eq!(
            ticks.latency_s(10_000_000).map(|s| (s * 1e3).round()),
            Some(3.0)
        );
        frames += 1;
    }
    let rate = frames as f64 / t0.elapsed().as_secs_f64();
    println!("NatNet 4.1: {frames} frames in 3 s ({rate:.1} Hz)");
    // a sanity bound (100 Hz configured): frames queued in the socket before t0 add a few
    assert!((70.0..150.0).contains(&rate), "{rate}");
    // CPU over 5 s of steady state, from /proc (utime + stime)
    let pid = arena.0.id();
    let cpu = || {
        let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let f: Vec<&str> = s.rsplit(')').next().unwrap().split_whitespace().collect();
        (f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap()) as f64 / 100.0
    };
    let (c0, w0) = (cpu(), Instant::now());
    std::thread::sleep(Duration::from_secs(5));
    let pct = (cpu() - c0) / w0.elapsed().as_secs_f64() * 100.0;
    println!("perch-arena CPU at 100 Hz frames, 1 kHz physics, 200 Hz wake-ups: {pct:.1} %");
    assert!(pct < 15.0, "must not spin a core: {pct} %");
    let _ = arena.0.kill();
}
