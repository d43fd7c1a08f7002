//! The built `perch-link` against two pymavlink vehicle peers (an independent decoder):
//! commands and frames in over iceoryx2, MAVLink 2 out over UDP, telemetry back.
//!
//! Needs the Python venv with pymavlink: `PERCH_PYTHON`, else `<repo>/.venv/bin/python`.

#![allow(clippy::float_cmp, clippy::unwrap_used)] // tests: f32 values are compared exactly on purpose

use perch_common::{now_ns, Inlet, Outlet, PerchNode, PeriodicTimer};
use perch_ipc::{
    BodyPose, Command, MocapFrame, ProcessStats, Topic, VehicleSetpoint, VehicleStatus,
    BODY_FOLLOWER, BODY_TARGET,
};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Command as Proc, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{python, repo, unique, Reaped};

struct Peer {
    proc: Reaped,
    port: u16,
    stdout: BufReader<ChildStdout>,
}

fn spawn_peer(py: &Path, args: &[&str]) -> Peer {
    let mut child = Proc::new(py)
        .arg(repo().join("tests/py/mav_peer.py"))
        .args(args)
        .args(["--duration", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn mav_peer.py");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    stdout.read_line(&mut line).expect("peer's first line");
    let v: Value = serde_json::from_str(&line).expect("peer's port line is JSON");
    let port = v["port"].as_u64().expect("port") as u16;
    Peer {
        proc: Reaped(Some(child)),
        port,
        stdout,
    }
}

impl Peer {
    /// Stops the peer and returns its JSON summary.
    fn finish(mut self) -> Value {
        self.proc.signal(libc::SIGTERM);
        let mut rest = String::new();
        self.stdout.read_to_string(&mut rest).expect("peer output");
        let status = self.proc.wait_for(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "peer exited badly: {status:?}"
        );
        let last = rest.lines().last().expect("a summary line");
        serde_json::from_str(last).expect("summary is JSON")
    }
}

fn write_config(dir: &Path, vehicles: &[(&str, String, u8)], timeout_ms: u64) -> PathBuf {
    let vehicles: Vec<_> = vehicles
        .iter()
        .map(|(n, u, s)| (*n, u.clone(), *s, String::new()))
        .collect();
    write_config_with(dir, &vehicles, timeout_ms, "")
}

/// Target (system 1) and follower (system 2) over udpout to local ports.
fn two_vehicles(target_port: u16, follower_port: u16) -> [(&'static str, String, u8); 2] {
    [
        ("target", format!("udpout:127.0.0.1:{target_port}"), 1),
        ("follower", format!("udpout:127.0.0.1:{follower_port}"), 2),
    ]
}

/// A launch file with extra `[link]` lines and extra lines per vehicle.
fn write_config_with(
    dir: &Path,
    vehicles: &[(&str, String, u8, String)],
    timeout_ms: u64,
    link_extra: &str,
) -> PathBuf {
    let mut text = format!(
        "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = {timeout_ms}\n\
         heartbeat_timeout_ms = 3000\nrt = {{ timer_slack_ns = 1 }}\n{link_extra}"
    );
    for (name, url, sysid, extra) in vehicles {
        text.push_str(&format!(
            "\n[[link.vehicle]]\nname = \"{name}\"\nurl = \"{url}\"\nsystem_id = {sysid}\ncomponent_id = 1\n{extra}"
        ));
    }
    let path = dir.join(format!("{}.toml", unique("perch-link-test-")));
    std::fs::write(&path, text).expect("write config");
    path
}

fn spawn_link(config: &Path, ns: &str, log: &Path) -> Reaped {
    let log = std::fs::File::create(log).expect("log file");
    Reaped(Some(
        Proc::new(env!("CARGO_BIN_EXE_perch-link"))
            .arg("--config")
            .arg(config)
            .env("PERCH_NS", ns)
            .env("RUST_LOG", "info")
            .stderr(log)
            .spawn()
            .expect("spawn perch-link"),
    ))
}

/// ZYX quaternion `[w, x, y, z]` of roll, pitch, yaw.
fn quat(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

const TARGET_EULER: [f64; 3] = [0.0, 0.02, 0.5];
const FOLLOWER_EULER: [f64; 3] = [0.1, -0.05, -1.0];
/// The follower's mean marker error (the target's is 0: unknown).
const FOLLOWER_ERROR_M: f32 = 0.002;

fn target_setpoint(k: u64) -> VehicleSetpoint {
    VehicleSetpoint {
        position: [1.0 + 0.001 * k as f64, 0.5, -1.5],
        velocity: [0.0; 3],
        accel: [0.0; 3],
        yaw: 0.25,
        type_mask: 2552,
        valid: 1,
        _pad: [0; 5],
    }
}

fn follower_setpoint(k: u64) -> VehicleSetpoint {
    VehicleSetpoint {
        position: [1.0, 0.5 + 0.001 * k as f64, -3.0 + 0.0005 * k as f64],
        velocity: [0.0, 0.01, 0.2],
        accel: [0.0, 0.0, 0.05],
        yaw: -0.5,
        type_mask: 2048,
        valid: 1,
        _pad: [0; 5],
    }
}

fn frame_bodies(k: u64) -> [BodyPose; 2] {
    let t = BodyPose {
        position: [0.0, 0.1 + 0.0001 * k as f64, -1.5],
        quat_wxyz: quat(TARGET_EULER[0], TARGET_EULER[1], TARGET_EULER[2]),
        id: 1,
        valid: 1,
        ..Default::default()
    };
    let f = BodyPose {
        position: [0.2, 0.0, -3.0 + 0.0001 * k as f64],
        quat_wxyz: quat(FOLLOWER_EULER[0], FOLLOWER_EULER[1], FOLLOWER_EULER[2]),
        // 2 mm of mean marker error: position variance 4e-6 m², attitude (0.02 rad)²
        mean_error_m: FOLLOWER_ERROR_M,
        id: 2,
        valid: 1,
        ..Default::default()
    };
    [t, f]
}

/// As the wire carries it. (serde_json's default float parsing may be 1 ulp off in f64, so the
/// peer's numbers are compared as f32, which they are.)
fn f32s(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

fn num32(v: &Value, key: &str) -> f32 {
    num(v, key) as f32
}

fn pos(v: &Value) -> [f32; 3] {
    [num32(v, "x"), num32(v, "y"), num32(v, "z")]
}

fn vel(v: &Value) -> [f32; 3] {
    [num32(v, "vx"), num32(v, "vy"), num32(v, "vz")]
}

fn acc(v: &Value) -> [f32; 3] {
    [num32(v, "afx"), num32(v, "afy"), num32(v, "afz")]
}

struct Fed {
    commands: Vec<u64>,
    frames: Vec<(u64, [bool; 2])>,
}

/// Command `k` (setpoint `k + 1`, both vehicles) for its guidance tick at `origin_ns`, to
/// publish.
fn command(k: u64, origin_ns: u64) -> impl FnOnce(u64, u64) -> Command {
    move |seq, now| Command {
        seq,
        setpoint_seq: k + 1,
        origin_ns,
        publish_ns: now,
        vehicles: [target_setpoint(k), follower_setpoint(k)],
        ..Default::default()
    }
}

/// Publishes frames at 100 Hz for `ticks` (numbered on from earlier calls) and commands at
/// 50 Hz for the ticks below `command_ticks`, watching the vehicle status as it goes.
fn feed(
    cmd_out: &mut Outlet<Command>,
    frame_out: &mut Outlet<MocapFrame>,
    status_in: &mut Inlet<VehicleStatus>,
    ticks: std::ops::Range<u64>,
    command_ticks: u64,
    on_status: &mut dyn FnMut(u64, &VehicleStatus),
) -> Fed {
    let mut fed = Fed {
        commands: Vec::new(),
        frames: Vec::new(),
    };
    let mut timer = PeriodicTimer::new(Duration::from_millis(10));
    for tick in ticks {
        let deadline = timer.wait().deadline_ns;
        let mut bodies = frame_bodies(tick);
        // every 10th frame the follower is not tracked, every 25th the target's pose is NaN
        let follower_ok = tick % 10 != 3;
        let target_ok = tick % 25 != 7;
        if !follower_ok {
            bodies[BODY_FOLLOWER].valid = 0;
        }
        if !target_ok {
            bodies[BODY_TARGET].position[0] = f64::NAN;
        }
        let capture = deadline.saturating_sub(4_000_000);
        frame_out
            .publish(|seq, now| MocapFrame {
                seq,
                frame_number: tick,
                capture_ns: capture,
                receive_ns: now,
                publish_ns: now,
                bodies,
            })
            .expect("publish frame");
        fed.frames.push((capture, [target_ok, follower_ok]));
        if tick < command_ticks && tick % 2 == 0 {
            let k = tick / 2;
            cmd_out
                .publish(command(k, deadline))
                .expect("publish command");
            fed.commands.push(k);
        }
        if let Some(s) = status_in.latest() {
            on_status(tick, &s);
        }
    }
    fed
}

fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Prints the link's counters and returns a reader that panics on a missing one.
fn counters(stats: &ProcessStats) -> impl Fn(&str) -> u64 + '_ {
    println!(
        "counters: {:?}",
        stats
            .counters()
            .iter()
            .map(|c| (c.name.as_str(), c.value))
            .collect::<Vec<_>>()
    );
    move |n: &str| {
        stats
            .counter(n)
            .unwrap_or_else(|| panic!("counter {n} missing"))
    }
}

#[test]
fn link_against_two_pymavlink_vehicles() {
    let py = python();
    let dir = std::env::temp_dir();
    let target = spawn_peer(
        &py,
        &[
            "--sysid",
            "1",
            "--armed",
            "--landed-state",
            "2",
            "--bad-enum",
        ],
    );
    let follower = spawn_peer(&py, &["--sysid", "2", "--wrong-sysid", "9"]);
    let ns = unique("tl");
    // generous, so a stalled test thread on a loaded machine does not start a hold early
    let config = write_config(&dir, &two_vehicles(target.port, follower.port), 150);
    let log = dir.join(format!("{ns}.log"));
    let node = PerchNode::new("linktest", &ns).expect("node");
    let mut cmd_out = node.outlet::<Command>(Topic::Command).expect("command");
    let mut frame_out = node.outlet::<MocapFrame>(Topic::Frame).expect("frame");
    let mut status_in = node
        .inlet::<VehicleStatus>(Topic::Vehicles)
        .expect("vehicles");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("link"))
        .expect("stats");
    let mut link = spawn_link(&config, &ns, &log);
    let started = now_ns();

    // The link is up, and it has heard both vehicles' heartbeats.
    let first = wait_for("both vehicles' heartbeats", Duration::from_secs(10), || {
        status_in.latest().filter(|s| {
            s.vehicles[BODY_TARGET].heartbeats > 0 && s.vehicles[BODY_FOLLOWER].heartbeats > 0
        })
    });
    let t = first.vehicles[BODY_TARGET];
    let f = first.vehicles[BODY_FOLLOWER];
    assert_eq!((t.system_id, f.system_id), (1, 2));
    assert_eq!(t.armed, 1, "target peer says armed");
    assert_eq!(f.armed, 0, "follower peer says disarmed");
    assert_eq!(t.custom_mode, 6 << 16, "PX4 OFFBOARD");
    assert_eq!(f.base_mode, 1, "custom mode enabled, not armed");
    assert_eq!((t.link_ok, f.link_ok), (1, 1));
    assert_eq!((t.link_hold, f.link_hold), (0, 0));

    // Phase 1: 3 s of commands (50 Hz) and frames (100 Hz).
    let mut last_status = first;
    let mut hold_before_stop = false;
    let fed1 = feed(
        &mut cmd_out,
        &mut frame_out,
        &mut status_in,
        0..300,
        300,
        &mut |_, s| {
            hold_before_stop |= s.vehicles.iter().any(|v| v.link_hold != 0);
            last_status = *s;
        },
    );
    assert!(!hold_before_stop, "no link hold while commands flow");
    // Phase 2: commands stop, frames go on for 1 s: the link holds.
    let mut held = [false; 2];
    let mut phase2_status = last_status;
    let fed2 = feed(
        &mut cmd_out,
        &mut frame_out,
        &mut status_in,
        300..400,
        0,
        &mut |tick, s| {
            if tick > 330 {
                held[0] |= s.vehicles[BODY_TARGET].link_hold == 1;
                held[1] |= s.vehicles[BODY_FOLLOWER].link_hold == 1;
            }
            phase2_status = *s;
        },
    );
    assert_eq!(held, [true; 2], "VehicleStatus reports the link hold");
    // Stats come at 1 Hz and go with the publisher: take one published after the feed, while
    // the link still runs (and holds).
    let fed_until = now_ns();
    let stats = wait_for("stats after the feed", Duration::from_secs(3), || {
        stats_in.latest().filter(|s| s.publish_ns > fed_until)
    });
    let elapsed_ns = stats.publish_ns - started;

    link.signal(libc::SIGTERM);
    let status = link.wait_for(Duration::from_secs(5));
    let log_text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "perch-link stops cleanly on SIGTERM: {status:?}\n{log_text}"
    );
    let tj = target.finish();
    let fj = follower.finish();

    // ---- what the peers decoded ----
    let commands = fed1.commands.clone();
    let frames: Vec<_> = fed1.frames.iter().chain(&fed2.frames).copied().collect();
    let last_k = *commands.last().expect("commands were sent");
    for (peer, sysid, index) in [(&tj, 1u64, BODY_TARGET), (&fj, 2u64, BODY_FOLLOWER)] {
        let name = if index == BODY_TARGET {
            "target"
        } else {
            "follower"
        };
        assert_eq!(peer["frames_v1"], 0, "{name}: MAVLink 2 only");
        assert_eq!(peer["bad_data"], 0, "{name}: every frame decodes");
        assert_eq!(peer["senders"], serde_json::json!(["255/190"]), "{name}");

        // GCS heartbeat at ~1 Hz with explicit fields
        let hbs = peer["heartbeats"].as_array().expect("heartbeats");
        assert!(hbs.len() >= 3, "{name}: {} GCS heartbeats", hbs.len());
        for h in hbs {
            assert_eq!(
                (
                    &h["type"],
                    &h["autopilot"],
                    &h["base_mode"],
                    &h["system_status"]
                ),
                (
                    &Value::from(6),
                    &Value::from(8),
                    &Value::from(0),
                    &Value::from(4)
                ),
                "{name}: GCS, INVALID, no flags, ACTIVE"
            );
        }
        let hb_p50 = num(&peer["heartbeat_intervals"], "p50");
        assert!(
            (0.8..1.2).contains(&hb_p50),
            "{name}: heartbeat interval p50 {hb_p50} s"
        );

        // setpoints: addressed, framed, masked as sent
        let seen = &peer["seen"];
        assert_eq!(seen["target_system"], serde_json::json!([sysid]), "{name}");
        assert_eq!(seen["target_component"], serde_json::json!([1]), "{name}");
        assert_eq!(
            seen["coordinate_frame"],
            serde_json::json!([1]),
            "{name}: LOCAL_NED"
        );
        let sent_mask = if index == BODY_TARGET { 2552 } else { 2048 };
        let mut masks = vec![sent_mask, 2552];
        masks.sort();
        masks.dedup();
        assert_eq!(seen["type_mask"], serde_json::json!(masks), "{name}");

        let make = |k: u64| {
            if index == BODY_TARGET {
                target_setpoint(k)
            } else {
                follower_setpoint(k)
            }
        };
        let sps = peer["setpoints"].as_array().expect("setpoints");
        let mut got = std::collections::BTreeSet::new();
        let mut holds = Vec::new();
        let mut last_boot = 0;
        for s in sps {
            let p = pos(s);
            let k = commands
                .iter()
                .copied()
                .find(|&k| f32s(make(k).position) == p)
                .unwrap_or_else(|| panic!("{name}: setpoint {p:?} was never commanded"));
            let boot = s["time_boot_ms"].as_u64().expect("time_boot_ms");
            assert!(boot >= last_boot, "{name}: time_boot_ms goes forward");
            last_boot = boot;
            let expect = make(k);
            let is_hold = s["type_mask"] == 2552 && vel(s) == [0.0; 3] && got.contains(&k);
            if is_hold || (k == last_k && got.contains(&k)) {
                assert_eq!(k, last_k, "{name}: only the last position is held");
                assert_eq!(s["type_mask"], 2552, "{name}: a hold is position only");
                assert_eq!(
                    vel(s),
                    [0.0; 3],
                    "{name}: hold without velocity feed-forward"
                );
                assert_eq!(
                    acc(s),
                    [0.0; 3],
                    "{name}: hold without acceleration feed-forward"
                );
                holds.push(num(s, "t"));
            } else {
                assert_eq!(s["type_mask"], sent_mask, "{name}: mask as sent");
                assert_eq!(vel(s), f32s(expect.velocity), "{name}: velocity as sent");
                assert_eq!(acc(s), f32s(expect.accel), "{name}: accel as sent");
                got.insert(k);
            }
            assert_eq!(num32(s, "yaw"), expect.yaw as f32, "{name}: yaw");
        }
        println!(
            "{name}: {} of {} commands arrived, {} hold repeats, setpoint interval p50 {:.2} ms max {:.2} ms",
            got.len(),
            commands.len(),
            holds.len(),
            num(&peer["setpoint_intervals"], "p50") * 1e3,
            num(&peer["setpoint_intervals"], "max") * 1e3
        );
        assert!(
            got.len() * 10 >= commands.len() * 9,
            "{name}: {} of {} commands arrived",
            got.len(),
            commands.len()
        );
        assert!(got.contains(&last_k), "{name}: the last command arrived");
        let sp_p50 = num(&peer["setpoint_intervals"], "p50");
        assert!(
            (0.012..0.028).contains(&sp_p50),
            "{name}: setpoint interval p50 {sp_p50} s (50 Hz)"
        );
        // ~1 s of hold at 50 Hz (the hold starts 150-170 ms after the last command)
        assert!(
            holds.len() >= 30,
            "{name}: {} hold repeats in ~1 s",
            holds.len()
        );
        let mut gaps: Vec<f64> = holds.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        let hold_p50 = gaps[gaps.len() / 2];
        assert!(
            (0.012..0.028).contains(&hold_p50),
            "{name}: hold repeats every {hold_p50} s (50 Hz)"
        );

        // vision: the vehicle's own body, tracked and finite frames only
        let vis = peer["vision"].as_array().expect("vision");
        let expected: Vec<u64> = frames
            .iter()
            .filter(|(_, ok)| ok[index])
            .map(|(c, _)| c / 1000)
            .collect();
        let euler = if index == BODY_TARGET {
            TARGET_EULER
        } else {
            FOLLOWER_EULER
        };
        for v in vis {
            let usec = v["usec"].as_u64().expect("usec");
            let i = frames
                .iter()
                .position(|(c, _)| c / 1000 == usec)
                .unwrap_or_else(|| panic!("{name}: vision usec {usec} is no frame's capture time"));
            assert!(
                frames[i].1[index],
                "{name}: frame {i} should not be forwarded"
            );
            let body = frame_bodies(i as u64)[index];
            assert_eq!(pos(v), f32s(body.position), "{name}: its own body");
            for (got, want) in [num(v, "roll"), num(v, "pitch"), num(v, "yaw")]
                .iter()
                .zip(euler)
            {
                assert!((got - want).abs() < 1e-5, "{name}: euler {got} vs {want}");
            }
            if index == BODY_TARGET {
                assert_eq!(
                    v["covariance0_nan"], true,
                    "{name}: no error known: unknown"
                );
            } else {
                let cov = |i: usize| v["covariance"][i].as_f64().expect("covariance");
                assert!(
                    (cov(0) - 4e-6).abs() < 1e-10,
                    "{name}: (2 mm)² in x: {}",
                    cov(0)
                );
                assert!(
                    (cov(20) - 4e-4).abs() < 1e-8,
                    "{name}: (0.02 rad)² in yaw: {}",
                    cov(20)
                );
                assert_eq!(cov(1), 0.0, "{name}: no correlation");
            }
        }
        println!(
            "{name}: {} vision messages of {} forwardable frames",
            vis.len(),
            expected.len()
        );
        assert!(
            vis.len() * 10 >= expected.len() * 9,
            "{name}: {} vision messages of {} frames",
            vis.len(),
            expected.len()
        );
    }

    // ---- what the link reported ----
    let s = phase2_status;
    let (t, f) = (s.vehicles[BODY_TARGET], s.vehicles[BODY_FOLLOWER]);
    assert_eq!(
        t.landed_state, 2,
        "target peer's EXTENDED_SYS_STATE: in air"
    );
    assert_eq!(f.landed_state, 0, "the follower peer sends none");
    assert!(t.rejected > 0, "target's bad-enum frames are counted");
    assert!(
        f.rejected > 0,
        "follower's wrong-sysid heartbeats are counted"
    );
    assert_eq!(
        f.armed, 0,
        "the wrong-sysid peer's 'armed' heartbeats were dropped"
    );
    assert!(t.setpoints_sent > 100 && f.setpoints_sent > 100);
    assert!(t.vision_sent > 100 && f.vision_sent > 100);

    let c = counters(&stats);
    assert!(c("setpoints") >= 2 * 140, "setpoints {}", c("setpoints"));
    assert!(c("vision") >= 2 * 300, "vision {}", c("vision"));
    assert!(c("heartbeats-in") >= 4);
    assert!(c("rejected") >= 2, "wrong-sysid heartbeats");
    assert!(c("undecodable") >= 2, "bad-enum heartbeats");
    assert_eq!(c("link-holds"), 1, "one hold episode");
    assert_eq!(c("send-errors"), 0);
    // 16 of 400 frames had a NaN target pose
    assert!(c("dropped-inputs") >= 16, "dropped {}", c("dropped-inputs"));
    for l in stats.loops() {
        println!(
            "{:>18}: n {:>5} p50 {:>8.1} us p99 {:>8.1} us max {:>8.1} us missed {}",
            l.name.as_str(),
            l.count,
            l.p50_ns as f64 / 1e3,
            l.p99_ns as f64 / 1e3,
            l.max_ns as f64 / 1e3,
            l.missed
        );
    }
    let lat = stats
        .find_loop("setpoint-latency")
        .expect("setpoint-latency");
    assert!(lat.count >= 280, "setpoint latency samples {}", lat.count);
    assert!(
        lat.p50_ns < 20_000_000,
        "setpoint latency p50 {} ns",
        lat.p50_ns
    );
    let vis = stats.find_loop("vision-latency").expect("vision-latency");
    assert!(vis.count >= 600);
    let iv = stats
        .find_loop("setpoint-interval")
        .expect("setpoint-interval");
    assert!(iv.count >= 180 && (12_000_000..28_000_000).contains(&iv.p50_ns));
    let cpu = stats.cpu_ns as f64 / elapsed_ns as f64;
    println!("perch-link CPU: {:.2} % of one core", cpu * 100.0);
    assert!(cpu < 0.25, "perch-link must not spin: {:.1} %", cpu * 100.0);
    let _ = std::fs::remove_file(&config);
    let _ = std::fs::remove_file(&log);
}

#[test]
fn a_silent_vehicle_does_not_stop_the_other() {
    // The follower's port has nobody listening: writes may fail (ECONNREFUSED), the link must
    // count them and keep serving the target.
    let py = python();
    let dir = std::env::temp_dir();
    let target = spawn_peer(&py, &["--sysid", "1"]);
    let closed = {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        s.local_addr().expect("addr").port()
    };
    let ns = unique("tls");
    let config = write_config(&dir, &two_vehicles(target.port, closed), 60);
    let log = dir.join(format!("{ns}.log"));
    let node = PerchNode::new("linktest", &ns).expect("node");
    let mut cmd_out = node.outlet::<Command>(Topic::Command).expect("command");
    let mut frame_out = node.outlet::<MocapFrame>(Topic::Frame).expect("frame");
    let mut status_in = node
        .inlet::<VehicleStatus>(Topic::Vehicles)
        .expect("vehicles");
    let mut link = spawn_link(&config, &ns, &log);
    let first = wait_for("the target's heartbeat", Duration::from_secs(10), || {
        status_in
            .latest()
            .filter(|s| s.vehicles[BODY_TARGET].heartbeats > 0)
    });
    assert_eq!(first.vehicles[BODY_FOLLOWER].heartbeats, 0);
    let mut last = first;
    feed(
        &mut cmd_out,
        &mut frame_out,
        &mut status_in,
        0..150,
        150,
        &mut |_, s| last = *s,
    );
    assert!(
        link.child().try_wait().expect("try_wait").is_none(),
        "perch-link is still running"
    );
    assert_eq!(last.vehicles[BODY_FOLLOWER].link_ok, 0, "follower lost");
    assert_eq!(last.vehicles[BODY_TARGET].link_ok, 1);
    link.signal(libc::SIGTERM);
    let status = link.wait_for(Duration::from_secs(5));
    let log_text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "{status:?}\n{log_text}"
    );
    let tj = target.finish();
    let n = tj["counts"]["SET_POSITION_TARGET_LOCAL_NED"]
        .as_u64()
        .unwrap_or(0);
    println!(
        "target got {n} setpoints of 75 commands; link log mentions send failures: {}",
        log_text.contains("failed")
    );
    assert!(
        n >= 67,
        "the target was served while the follower was silent: {n}"
    );
    let _ = std::fs::remove_file(&config);
    let _ = std::fs::remove_file(&log);
}

#[test]
fn a_bad_config_exits_nonzero_naming_the_file_and_key() {
    let dir = std::env::temp_dir();
    let config = write_config(
        &dir,
        &[("carrier", "udpout:127.0.0.1:1".to_string(), 1)],
        60,
    );
    let out = Proc::new(env!("CARGO_BIN_EXE_perch-link"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", unique("tlc"))
        .output()
        .expect("run perch-link");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains(&config.display().to_string()) && err.contains("vehicle[0].name"),
        "{err}"
    );
    let _ = std::fs::remove_file(&config);
}

/// The peer's count of what it sent.
fn sent(peer: &Value, what: &str) -> u64 {
    peer["sent"][what].as_u64().unwrap_or(0)
}

#[test]
fn signed_links_odometry_and_decimation_against_pymavlink() {
    // Both links sign with the key of a passphrase file (SHA-256, as MAVProxy derives it; the
    // peers derive it themselves). The target's link requires signing: the target peer's
    // unsigned and wrong-key "armed" heartbeats, its garbage, truncated, bad-CRC and MAVLink 1
    // frames are all refused and counted. The follower's link takes unsigned frames but still
    // checks signatures: its wrong-key heartbeats are refused. Vision goes as ODOMETRY, every
    // 4th frame.
    let py = python();
    let dir = std::env::temp_dir();
    let pass = "perch signing test passphrase";
    let keyfile = dir.join(format!("{}.key", unique("perch-key-")));
    std::fs::write(&keyfile, format!("{pass}\n")).expect("key file");
    let target = spawn_peer(
        &py,
        &[
            "--sysid",
            "1",
            "--passphrase",
            pass,
            "--link-id",
            "3",
            "--unsigned",
            "--wrong-key",
            "--junk",
        ],
    );
    let follower = spawn_peer(
        &py,
        &[
            "--sysid",
            "2",
            "--passphrase",
            pass,
            "--link-id",
            "4",
            "--wrong-key",
        ],
    );
    let signing = |link_id: u8, require: bool| {
        format!(
            "signing_key_file = \"{}\"\nsigning_key_format = \"passphrase\"\nsigning_link_id = {link_id}\nrequire_signed = {require}\n",
            keyfile.display()
        )
    };
    let ns = unique("tsg");
    let config = write_config_with(
        &dir,
        &[
            (
                "target",
                format!("udpout:127.0.0.1:{}", target.port),
                1,
                signing(7, true),
            ),
            (
                "follower",
                format!("udpout:127.0.0.1:{}", follower.port),
                2,
                signing(8, false),
            ),
        ],
        150,
        "vision_message = \"odometry\"\nvision_every = 4\n",
    );
    let log = dir.join(format!("{ns}.log"));
    let node = PerchNode::new("linktest", &ns).expect("node");
    let mut cmd_out = node.outlet::<Command>(Topic::Command).expect("command");
    let mut frame_out = node.outlet::<MocapFrame>(Topic::Frame).expect("frame");
    let mut status_in = node
        .inlet::<VehicleStatus>(Topic::Vehicles)
        .expect("vehicles");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("link"))
        .expect("stats");
    let mut link = spawn_link(&config, &ns, &log);

    // perch takes pymavlink's signed heartbeats
    wait_for("both signed heartbeats", Duration::from_secs(10), || {
        status_in.latest().filter(|s| {
            s.vehicles[BODY_TARGET].heartbeats > 0 && s.vehicles[BODY_FOLLOWER].heartbeats > 0
        })
    });
    let mut armed_seen = [false; 2];
    let fed = feed(
        &mut cmd_out,
        &mut frame_out,
        &mut status_in,
        0..300,
        300,
        &mut |_, s| {
            armed_seen[0] |= s.vehicles[BODY_TARGET].armed != 0;
            armed_seen[1] |= s.vehicles[BODY_FOLLOWER].armed != 0;
        },
    );
    // the peers stop first, so what they sent is final when the link's counters are read
    let tj = target.finish();
    let fj = follower.finish();
    let peers_done = now_ns();
    let stats = wait_for(
        "stats after the peers stopped",
        Duration::from_secs(4),
        || {
            stats_in
                .latest()
                .filter(|s| s.publish_ns > peers_done + 300_000_000)
        },
    );
    let status = status_in.latest().expect("a status");
    link.signal(libc::SIGTERM);
    let exit = link.wait_for(Duration::from_secs(5));
    let log_text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(exit.is_some_and(|s| s.success()), "{exit:?}\n{log_text}");

    // pymavlink verified every frame perch sent, with perch's link ids
    for (name, peer, link_id) in [("target", &tj, 7), ("follower", &fj, 8)] {
        let sg = &peer["signing"];
        println!("{name} peer: signing {sg}, sent {}", peer["sent"]);
        let decoded: u64 = peer["counts"]
            .as_object()
            .expect("counts")
            .iter()
            .filter(|(k, _)| k.as_str() != "BAD_DATA")
            .map(|(_, v)| v.as_u64().unwrap_or(0))
            .sum();
        assert!(decoded > 100, "{name}: {decoded} messages");
        assert_eq!(
            peer["bad_data"], 0,
            "{name}: every frame verifies and decodes"
        );
        assert_eq!(sg["badsig"], 0, "{name}: no bad signature");
        assert_eq!(
            sg["signed_in"].as_u64(),
            Some(decoded),
            "{name}: all signed"
        );
        assert_eq!(
            sg["goodsig"].as_u64(),
            Some(decoded),
            "{name}: all verified"
        );
        assert_eq!(sg["link_ids"], serde_json::json!([link_id]), "{name}");
        let n = peer["counts"]["SET_POSITION_TARGET_LOCAL_NED"]
            .as_u64()
            .unwrap_or(0);
        assert!(n >= 135, "{name}: {n} signed setpoints of 150");
    }

    // the forged and unsigned "armed" heartbeats never made a vehicle armed
    assert_eq!(
        armed_seen,
        [false, false],
        "only signed, verified heartbeats count"
    );
    assert!(status.vehicles[BODY_TARGET].heartbeats >= 3);
    let c = counters(&stats);
    assert!(sent(&tj, "unsigned") >= 3);
    assert_eq!(
        c("unsigned"),
        sent(&tj, "unsigned"),
        "unsigned frames refused, each counted"
    );
    assert_eq!(
        c("bad-signature"),
        sent(&tj, "wrong_key") + sent(&fj, "wrong_key"),
        "wrong-key frames refused on both links"
    );
    assert_eq!(
        c("damaged"),
        sent(&tj, "garbage") + sent(&tj, "truncated") + sent(&tj, "bad_crc"),
        "each damaged datagram counted once"
    );
    assert_eq!(c("mavlink1"), sent(&tj, "mavlink1"));
    assert_eq!(c("undecodable"), 0);
    let t = status.vehicles[BODY_TARGET];
    assert!(
        t.rejected >= c("unsigned") + c("mavlink1"),
        "the target's status counts its refusals: {}",
        t.rejected
    );
    assert!(log_text.contains("refused"), "refusals are logged");
    assert!(log_text.contains("damaged"), "damage is logged");

    // ODOMETRY every 4th frame: frames 0, 4, 8, ... of those the body is usable in (the
    // follower's untracked frames are odd; the target's NaN frames 32, 132, 232 are 4ths)
    for (name, peer, index) in [
        ("target", &tj, BODY_TARGET),
        ("follower", &fj, BODY_FOLLOWER),
    ] {
        assert!(
            peer["counts"]["VISION_POSITION_ESTIMATE"].is_null(),
            "{name}: ODOMETRY only"
        );
        let odo = peer["odometry"].as_array().expect("odometry");
        let p50 = num(&peer["odometry_intervals"], "p50");
        println!(
            "{name}: {} ODOMETRY of 300 frames, interval p50 {:.1} ms",
            odo.len(),
            p50 * 1e3
        );
        let due = fed
            .frames
            .iter()
            .enumerate()
            .filter(|(i, (_, ok))| i % 4 == 0 && ok[index])
            .count();
        // (a frame the link gets more than 100 ms late is not forwarded: a stalled machine)
        assert!(
            odo.len() <= due && odo.len() * 10 >= due * 9,
            "{name}: {} ODOMETRY of {due} due",
            odo.len()
        );
        assert!(
            (0.03..0.05).contains(&p50),
            "{name}: every 4th 10 ms frame: {p50} s"
        );
        for o in odo {
            let usec = o["time_usec"].as_u64().expect("time_usec");
            let i = fed
                .frames
                .iter()
                .position(|(cap, _)| cap / 1000 == usec)
                .unwrap_or_else(|| panic!("{name}: {usec} is no frame's capture time"));
            assert_eq!(i % 4, 0, "{name}: frame {i} is not a 4th");
            let body = frame_bodies(i as u64)[index];
            assert_eq!(pos(o), f32s(body.position), "{name}: its own body");
            assert_eq!(
                (&o["frame_id"], &o["child_frame_id"]),
                (&Value::from(20), &Value::from(12))
            );
            assert_eq!(o["estimator_type"], 2, "{name}: MAV_ESTIMATOR_TYPE_VISION");
            assert!(o["vx"].is_null(), "{name}: velocity unknown (NaN)");
            let q: Vec<f64> = o["q"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            for (a, b) in q.iter().zip(body.quat_wxyz) {
                assert!(
                    (a - b).abs() < 1e-6,
                    "{name}: q {q:?} vs {:?}",
                    body.quat_wxyz
                );
            }
            let cov0 = o["pose_covariance"][0].as_f64();
            if index == BODY_TARGET {
                assert_eq!(cov0, None, "{name}: no error known: NaN");
            } else {
                let v = cov0.expect("known");
                assert!((v - 4e-6).abs() < 1e-10, "{name}: (2 mm)²: {v}");
            }
        }
    }
    let _ = std::fs::remove_file(&config);
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_file(&keyfile);
}

/// The service's history hands a (re)started link the last command when the next is sent;
/// the link's latest-value subscriber (buffer 1, safe overflow) keeps only the newer, so no
/// stale setpoint reaches a vehicle microseconds before its replacement.
#[test]
fn a_started_link_writes_the_newest_command_not_the_history() {
    let py = python();
    let dir = std::env::temp_dir();
    let target = spawn_peer(&py, &["--sysid", "1"]);
    let follower = spawn_peer(&py, &["--sysid", "2"]);
    let ns = unique("ts");
    // long enough that the older command is still fresh when the newer one comes
    let config = write_config(&dir, &two_vehicles(target.port, follower.port), 10_000);
    let log = dir.join(format!("{ns}.log"));
    let node = PerchNode::new("linktest", &ns).expect("node");
    let mut cmd_out = node.outlet::<Command>(Topic::Command).expect("command");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("link"))
        .expect("stats");
    // command 0 before the link starts: it stays in the service's history
    cmd_out.publish(command(0, now_ns())).expect("publish");
    let mut link = spawn_link(&config, &ns, &log);
    wait_for("the link's first stats", Duration::from_secs(10), || {
        stats_in.latest()
    });
    // command 1: the link receives 0 (history) and 1 together
    let sent_ns = now_ns();
    cmd_out.publish(command(1, sent_ns)).expect("publish");
    let stats = wait_for("stats after command 1", Duration::from_secs(3), || {
        stats_in.latest().filter(|s| s.publish_ns > sent_ns)
    });
    let c = counters(&stats);
    assert_eq!(c("setpoints"), 2, "one setpoint per vehicle");
    assert_eq!(c("dropped-inputs"), 0);
    link.signal(libc::SIGTERM);
    let status = link.wait_for(Duration::from_secs(5));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");

    for (peer, make) in [
        (
            target.finish(),
            target_setpoint as fn(u64) -> VehicleSetpoint,
        ),
        (follower.finish(), follower_setpoint),
    ] {
        let sps: Vec<[f32; 3]> = peer["setpoints"]
            .as_array()
            .expect("setpoints")
            .iter()
            .map(pos)
            .collect();
        assert_eq!(
            sps,
            vec![f32s(make(1).position)],
            "only command 1 reached the vehicle"
        );
    }
}
