//! The link believes only its vehicles: the real `perch-link` binary on real UDP sockets, a
//! vehicle peer and a stranger on another port of the same host. udpout: a stranger's
//! HEARTBEAT and COMMAND_ACKs change nothing. udpin: a stranger cannot take the vehicle's
//! datagrams, before or after the vehicle spoke; a valid frame of the vehicle from a new
//! address moves the pin (logged). TIMESYNC answers with hostile `tc1`/`ts1` (the i64 limits,
//! clocks far in the past or future) are ignored without overflow: the first offset the link
//! believes is the genuine one.

#![allow(clippy::unwrap_used)]

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType, COMMAND_ACK_DATA,
    HEARTBEAT_DATA, TIMESYNC_DATA,
};
use perch_common::{Inlet, PerchNode};
use perch_ipc::{ProcessStats, Topic, VehicleStatus};
use perch_link::{Reject, Wire};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Command as Proc, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{unique, Reaped};

const OFFBOARD: u32 = 6 << 16;

fn heartbeat(armed: bool) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: OFFBOARD,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn ack() -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        result: MavResult::MAV_RESULT_ACCEPTED,
        target_system: 255,
        target_component: 190,
        ..Default::default()
    })
}

fn frame(system: u8, component: u8, msg: &MavMessage) -> Vec<u8> {
    Wire::unsigned()
        .encode(system, component, msg)
        .raw_bytes()
        .to_vec()
}

fn peer() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    s
}

fn port_of(s: &UdpSocket) -> u16 {
    s.local_addr().unwrap().port()
}

fn free_port() -> u16 {
    port_of(&peer())
}

struct Link {
    proc: Reaped,
    log: PathBuf,
    dir: PathBuf,
}

impl Link {
    fn start(tag: &str, ns: &str, target_url: &str, follower_url: &str) -> Self {
        let dir = std::env::temp_dir().join(unique(&format!("perch-link-trust-{tag}-")));
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("pipeline.toml");
        std::fs::write(
            &config,
            format!(
                "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = 60\n\
                 heartbeat_timeout_ms = 3000\n\n[[link.vehicle]]\nname = \"target\"\nurl = \"{target_url}\"\n\
                 system_id = 1\ncomponent_id = 1\n\n[[link.vehicle]]\nname = \"follower\"\n\
                 url = \"{follower_url}\"\nsystem_id = 2\ncomponent_id = 1\n"
            ),
        )
        .unwrap();
        let log = dir.join("link.log");
        let child = Proc::new(env!("CARGO_BIN_EXE_perch-link"))
            .arg("--config")
            .arg(&config)
            .env("PERCH_NS", ns)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        Self {
            proc: Reaped(Some(child)),
            log,
            dir,
        }
    }
    fn logs(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
    fn alive(&mut self) {
        if let Ok(Some(s)) = self.proc.child().try_wait() {
            panic!("perch-link exited with {s}\n{}", self.logs());
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Receives on `s` until `deadline`; returns the datagrams' senders.
fn drain(s: &UdpSocket, until: Instant) -> Vec<SocketAddr> {
    let mut buf = [0u8; 2048];
    let mut from = Vec::new();
    while Instant::now() < until {
        if let Ok((_, f)) = s.recv_from(&mut buf) {
            from.push(f);
        }
    }
    from
}

/// Waits for the first datagram on `s` (the link's GCS heartbeat): the link's address.
fn first_from(s: &UdpSocket, link: &mut Link) -> SocketAddr {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 2048];
    while Instant::now() < deadline {
        if let Ok((_, f)) = s.recv_from(&mut buf) {
            return f;
        }
        link.alive();
    }
    panic!("the link sent nothing\n{}", link.logs());
}

fn stats_when(
    stats_in: &Inlet<ProcessStats>,
    link: &mut Link,
    done: impl Fn(&ProcessStats) -> bool,
) -> ProcessStats {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut last = None;
    while Instant::now() < deadline {
        stats_in.wait_event(Duration::from_millis(200));
        if let Some(s) = stats_in.latest() {
            if done(&s) {
                return s;
            }
            last = Some(s);
        }
        link.alive();
    }
    panic!(
        "link stats never met the condition: {:?}\n{}",
        last.map(|s| s.counters().to_vec()),
        link.logs()
    );
}

fn status_when(
    status_in: &Inlet<VehicleStatus>,
    link: &mut Link,
    done: impl Fn(&VehicleStatus) -> bool,
) -> VehicleStatus {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut last = None;
    while Instant::now() < deadline {
        status_in.wait_event(Duration::from_millis(100));
        while let Some(s) = status_in.next() {
            if done(&s) {
                return s;
            }
            last = Some(s);
        }
        link.alive();
    }
    panic!("status never met the condition: {last:?}\n{}", link.logs());
}

#[test]
fn a_strangers_heartbeat_and_acks_on_udpout_change_nothing() {
    let ns = unique("lt");
    let node = PerchNode::new("link-trust-test", &ns).unwrap();
    let stats_in = node.inlet::<ProcessStats>(Topic::Stats("link")).unwrap();
    let status_in = node.inlet::<VehicleStatus>(Topic::Vehicles).unwrap();
    let (target, follower, stranger) = (peer(), peer(), peer());
    let mut link = Link::start(
        "out",
        &ns,
        &format!("udpout:127.0.0.1:{}", port_of(&target)),
        &format!("udpout:127.0.0.1:{}", port_of(&follower)),
    );
    let link_addr = first_from(&target, &mut link);
    // the stranger speaks as the target's autopilot: armed, OFFBOARD, and 40 accepted ACKs
    stranger
        .send_to(&frame(1, 1, &heartbeat(true)), link_addr)
        .unwrap();
    for _ in 0..40 {
        stranger.send_to(&frame(1, 1, &ack()), link_addr).unwrap();
    }
    let s = stats_when(&stats_in, &mut link, |s| {
        s.counter("foreign").unwrap_or(0) >= 41
    });
    assert_eq!(s.counter("foreign"), Some(41), "{:?}", s.counters());
    assert_eq!(s.counter("heartbeats-in"), Some(0), "{:?}", s.counters());
    // a status published after the stats counted all 41: nothing changed
    let after = s.publish_ns;
    let st = status_when(&status_in, &mut link, |v| v.publish_ns > after);
    let t = st.vehicles[0];
    println!(
        "udpout stranger: foreign = 41, target heartbeats {} armed {} mode {} link_ok {}",
        t.heartbeats, t.armed, t.custom_mode, t.link_ok
    );
    assert_eq!(
        (t.heartbeats, t.armed, t.custom_mode, t.link_ok),
        (0, 0, 0, 0),
        "{t:?}"
    );
    let logs = link.logs();
    assert!(!logs.contains("COMMAND_ACK"), "an ACK was taken:\n{logs}");
    let lines = logs
        .matches("from another address than the vehicle")
        .count();
    assert!((1..=2).contains(&lines), "{lines} lines\n{logs}");
    // the vehicle itself, from the configured address, is believed
    target
        .send_to(&frame(1, 1, &heartbeat(true)), link_addr)
        .unwrap();
    let st = status_when(&status_in, &mut link, |v| v.vehicles[0].heartbeats == 1);
    assert_eq!(
        (st.vehicles[0].armed, st.vehicles[0].link_ok),
        (1, 1),
        "{st:?}"
    );
}

#[test]
fn a_udpin_hijack_by_a_stranger_gets_no_datagram() {
    let ns = unique("li");
    let node = PerchNode::new("link-trust-test", &ns).unwrap();
    let stats_in = node.inlet::<ProcessStats>(Topic::Stats("link")).unwrap();
    let (vehicle, follower, stranger) = (peer(), peer(), peer());
    let listen = SocketAddr::from(([127, 0, 0, 1], free_port()));
    let mut link = Link::start(
        "in",
        &ns,
        &format!("udpin:{listen}"),
        &format!("udpout:127.0.0.1:{}", port_of(&follower)),
    );
    // the link is up once it streams to the follower
    first_from(&follower, &mut link);
    // before the vehicle speaks: 1 byte of garbage and another system's HEARTBEAT pin nothing
    stranger.send_to(&[0x42], listen).unwrap();
    stranger
        .send_to(&frame(9, 1, &heartbeat(false)), listen)
        .unwrap();
    stats_when(&stats_in, &mut link, |s| s.counter("foreign") == Some(2));
    assert!(drain(&stranger, Instant::now() + Duration::from_millis(1500)).is_empty());
    // the vehicle speaks: pinned
    vehicle
        .send_to(&frame(1, 1, &heartbeat(false)), listen)
        .unwrap();
    stats_when(&stats_in, &mut link, |s| {
        s.counter("peer-changes") == Some(1)
    });
    // 3 s of a stranger at 50 Hz: garbage, another system, the right system's wrong component
    let start = Instant::now();
    let (mut sent, mut to_vehicle, mut to_stranger) = (0u64, 0usize, 0usize);
    let mut next_beat = start;
    let mut buf = [0u8; 2048];
    for i in 0..150u32 {
        let d = match i % 3 {
            0 => vec![0x42],
            1 => frame(9, 1, &heartbeat(true)),
            _ => frame(1, 2, &ack()),
        };
        stranger.send_to(&d, listen).unwrap();
        sent += 1;
        if Instant::now() >= next_beat {
            vehicle
                .send_to(&frame(1, 1, &heartbeat(false)), listen)
                .unwrap();
            next_beat += Duration::from_millis(500);
        }
        let due = start + Duration::from_millis(20 * (u64::from(i) + 1));
        while Instant::now() < due {
            if vehicle.recv_from(&mut buf).is_ok() {
                to_vehicle += 1;
            }
            if stranger.recv_from(&mut buf).is_ok() {
                to_stranger += 1;
            }
        }
    }
    to_stranger += drain(&stranger, Instant::now() + Duration::from_millis(500)).len();
    let s = stats_when(&stats_in, &mut link, |s| {
        s.counter("foreign").unwrap_or(0) >= 2 + sent
    });
    println!(
        "udpin hijack: {sent} stranger datagrams, foreign = {:?}, to the stranger {to_stranger}, to the vehicle {to_vehicle}",
        s.counter("foreign")
    );
    assert_eq!(
        to_stranger,
        0,
        "the stranger got datagrams\n{}",
        link.logs()
    );
    assert!(
        to_vehicle >= 2,
        "the vehicle got {to_vehicle}\n{}",
        link.logs()
    );
    assert_eq!(s.counter("foreign"), Some(2 + sent));
    assert_eq!(s.counter("peer-changes"), Some(1));
    // the vehicle from a new address (a router restarted): a valid frame of its system moves
    // the pin, logged
    let moved = peer();
    moved
        .send_to(&frame(1, 1, &heartbeat(false)), listen)
        .unwrap();
    stats_when(&stats_in, &mut link, |s| {
        s.counter("peer-changes") == Some(2)
    });
    assert!(!drain(&moved, Instant::now() + Duration::from_millis(1500)).is_empty());
    assert!(link.logs().contains("address changed"), "{}", link.logs());
}

/// Runs perch-link on a launch file whose `[link]` section has `extra`; returns the exit
/// code and stderr.
fn link_with(extra: &str) -> (Option<i32>, String) {
    let dir = std::env::temp_dir().join(unique("perch-link-badcfg-"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        format!(
            "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = 60\n\
             heartbeat_timeout_ms = 3000\n{extra}\n\n[[link.vehicle]]\nname = \"target\"\n\
             url = \"udpout:127.0.0.1:9\"\nsystem_id = 1\ncomponent_id = 1\n"
        )
        .replace(
            "heartbeat_timeout_ms = 3000\nheartbeat_timeout_ms",
            "heartbeat_timeout_ms",
        ),
    )
    .unwrap();
    let out = Proc::new(env!("CARGO_BIN_EXE_perch-link"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", unique("lc"))
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn config_that_would_break_the_link_is_a_config_error_naming_the_key() {
    // a CPU index beyond CPU_SETSIZE aborted the link in CPU_SET (exit 134)
    let (code, err) = link_with("rt = { cpu = 5000 }");
    println!("rt.cpu = 5000: exit {code:?}: {err}");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("rt.cpu") && err.contains("5000"), "{err}");
    let (code, err) = link_with("rt = { fifo_priority = 120 }");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("rt.fifo_priority"), "{err}");
    // milliseconds that would wrap when made nanoseconds
    let (code, err) = link_with("heartbeat_timeout_ms = 18446744073710");
    println!("heartbeat_timeout_ms = 18446744073710: exit {code:?}: {err}");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("heartbeat_timeout_ms"), "{err}");
    // NaN rates
    let (code, err) = link_with("message_interval_hz = { local_position_ned = nan }");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("local_position_ned"), "{err}");
}

#[test]
fn a_key_file_readable_by_others_is_named() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(unique("perch-link-keymode-"));
    std::fs::create_dir_all(&dir).unwrap();
    let key = dir.join("k.key");
    std::fs::write(&key, "5a".repeat(32)).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    assert_eq!(perch_link::readable_by_others(&key), Some(0o644));
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    assert_eq!(perch_link::readable_by_others(&key), None);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_signed_stream_replayed_after_a_link_restart_is_refused() {
    const KEY: [u8; 32] = [0x5a; 32];
    let vehicle_wire = Wire::signed(KEY, 1, false);
    let vehicle = peer();
    let link_socket = peer();
    let to_link = link_socket.local_addr().unwrap();
    let receive = |rx: &Wire, n: usize| -> (usize, usize) {
        let (mut ok, mut refused) = (0, 0);
        let mut buf = [0u8; 2048];
        for _ in 0..n {
            let (len, _) = link_socket.recv_from(&mut buf).expect("a datagram");
            match rx.decode(&buf[..len]) {
                Ok(_) => ok += 1,
                Err(Reject::BadSignature(_)) => refused += 1,
                Err(e) => panic!("unexpected rejection {e}"),
            }
        }
        (ok, refused)
    };
    // the first session: 20 signed HEARTBEATs from the vehicle, recorded by an eavesdropper
    let session1 = Wire::signed(KEY, 0, true);
    let recorded: Vec<Vec<u8>> = (0..20)
        .map(|_| frame_signed(&vehicle_wire, &heartbeat(true)))
        .collect();
    for f in &recorded {
        vehicle.send_to(f, to_link).unwrap();
    }
    assert_eq!(receive(&session1, 20), (20, 0), "the live stream verifies");
    // a replay in the same session: refused (timestamps do not go forward)
    for f in &recorded {
        vehicle.send_to(f, to_link).unwrap();
    }
    assert_eq!(receive(&session1, 20), (0, 20));
    // the link restarts (a new Wire: rust-mavlink's stream table is empty, and its one-minute
    // window for a new stream would take the recording), then the recording is replayed
    std::thread::sleep(Duration::from_millis(5));
    let session2 = Wire::signed(KEY, 0, true);
    let stranger = peer();
    for f in &recorded {
        stranger.send_to(f, to_link).unwrap();
    }
    let (ok, refused) = receive(&session2, 20);
    println!("replay of the previous session after a restart: {ok} taken, {refused} refused");
    assert_eq!((ok, refused), (0, 20));
    // the vehicle's live frames, stamped after the restart, verify
    for _ in 0..5 {
        vehicle
            .send_to(&frame_signed(&vehicle_wire, &heartbeat(true)), to_link)
            .unwrap();
    }
    assert_eq!(receive(&session2, 5), (5, 0));
}

fn frame_signed(w: &Wire, msg: &MavMessage) -> Vec<u8> {
    w.encode(1, 1, msg).raw_bytes().to_vec()
}

/// The next TIMESYNC request of the link (tc1 = 0) on `s`, heartbeats sent meanwhile: its ts1.
fn timesync_request(s: &UdpSocket, to: SocketAddr, link: &mut Link) -> i64 {
    let wire = Wire::unsigned();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 2048];
    let mut next_hb = Instant::now();
    while Instant::now() < deadline {
        if Instant::now() >= next_hb {
            s.send_to(&frame(1, 1, &heartbeat(false)), to).unwrap();
            next_hb += Duration::from_millis(200);
        }
        if let Ok((n, _)) = s.recv_from(&mut buf) {
            if let Ok((_, MavMessage::TIMESYNC(t))) = wire.decode(&buf[..n]) {
                if t.tc1 == 0 {
                    return t.ts1;
                }
            }
        }
        link.alive();
    }
    panic!("the link sent no TIMESYNC request\n{}", link.logs());
}

fn timesync(tc1: i64, ts1: i64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1,
        ts1,
        target_system: 255,
        target_component: 190,
    })
}

/// The offsets, ms, of the link's "TIMESYNC: vehicle clock - ours = X ms" lines.
fn logged_offsets_ms(logs: &str) -> Vec<f64> {
    logs.lines()
        .filter_map(|l| l.split("vehicle clock - ours = ").nth(1))
        .filter_map(|r| r.split(" ms").next()?.parse().ok())
        .collect()
}

#[test]
fn hostile_timesync_answers_do_not_move_the_clock_offset() {
    let ns = unique("lts");
    let (target, follower) = (peer(), peer());
    let mut link = Link::start(
        "timesync",
        &ns,
        &format!("udpout:127.0.0.1:{}", port_of(&target)),
        &format!("udpout:127.0.0.1:{}", port_of(&follower)),
    );
    let link_addr = first_from(&target, &mut link);
    let ts1 = timesync_request(&target, link_addr, &mut link);
    const FAR: i64 = 1_000_000_000_000_000; // 11.6 days, ns
                                            // (tc1, ts1): the i64 limits, 0, a vehicle clock before its epoch, our request time far
                                            // in the past or the future (a round trip of days, or negative)
    let hostile = [
        (i64::MIN, ts1),
        (i64::MIN, i64::MIN),
        (i64::MIN, i64::MAX),
        (i64::MAX, i64::MIN),
        (i64::MAX, i64::MAX),
        (i64::MAX, 0),
        (1, i64::MAX),
        (1, 0),
        (ts1, 0),
        (-FAR, ts1),
        (ts1, ts1 - FAR),
        (ts1, ts1 + FAR),
        (ts1, ts1.saturating_add(i64::MAX / 2)),
        (0, i64::MIN), // tc1 = 0: a request of the vehicle, answered
    ];
    for (tc1, ts1) in hostile {
        target
            .send_to(&frame(1, 1, &timesync(tc1, ts1)), link_addr)
            .unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    link.alive();
    assert!(
        logged_offsets_ms(&link.logs()).is_empty(),
        "a hostile answer was believed:\n{}",
        link.logs()
    );
    // a genuine answer: the vehicle's clock 250 ms ahead of ours
    let ts1 = timesync_request(&target, link_addr, &mut link);
    target
        .send_to(&frame(1, 1, &timesync(ts1 + 250_000_000, ts1)), link_addr)
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let offsets = loop {
        let o = logged_offsets_ms(&link.logs());
        if !o.is_empty() || Instant::now() > deadline {
            break o;
        }
        link.alive();
        std::thread::sleep(Duration::from_millis(50));
    };
    println!(
        "{} hostile TIMESYNC answers ignored; the first offset believed {offsets:?} ms",
        hostile.len()
    );
    assert_eq!(offsets.len(), 1, "{}", link.logs());
    // 250 ms less half a loopback round trip
    assert!((240.0..=250.0).contains(&offsets[0]), "{offsets:?}");
    // a vehicle clock at the end of i64 after that: clamped, no overflow, the link runs on
    let ts1 = timesync_request(&target, link_addr, &mut link);
    target
        .send_to(&frame(1, 1, &timesync(i64::MAX, ts1)), link_addr)
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    link.alive();
}
