//! perch-mocap (its `run`, publishing on iceoryx2) against the `perch-arena` process's NatNet
//! server over real UDP, with the handshake: CONNECT -> SERVERINFO (version "auto") ->
//! REQUEST_MODELDEF -> bodies by NAME -> KEEPALIVE and echo clock sync; in unicast (the frames
//! come to mocap's command socket only because it CONNECTed: `natnet_dest = ""`) and in
//! multicast (a group joined on 127.0.0.1, SERVERINFO advertising it). The frames published
//! on `mocap/frame` must equal the arena's truth (`arena/truth`) within the mocap noise.
#![allow(clippy::unwrap_used)]

mod common;

use common::peers::{ports, spawn_arena};
use perch_common::{PerchNode, Shutdown};
use perch_ipc::{ArenaTruth, MocapFrame, Topic, BODY_FOLLOWER, BODY_TARGET};
use perch_mocap::MocapConfig;
use perch_natnet::{client_sender, decode, encode_connect, Message, NatNetVersion};
use std::net::{Ipv4Addr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The arena's mocap noise is 0.3 mm and 1 mrad per axis (its defaults): 3 mm and 10 mrad are
/// ten sigmas, far below any mapping error (the bodies are 2 m apart, the carrier's origin
/// 0.25 m above the floor).
const POS_TOL_M: f64 = 0.003;
const ANGLE_TOL_RAD: f64 = 0.010;

enum Mode {
    Unicast,
    Multicast(Ipv4Addr),
}

fn write_config(base: u16, mode: &Mode) -> (PathBuf, String) {
    let ns = format!("mlive{}x{base}", std::process::id());
    let (cmd, data, t, f, src) = (base, base + 1, base + 2, base + 3, base + 4);
    let (arena_mc, mocap_listen) = match mode {
        Mode::Unicast => (String::new(), "listen = \"\"".to_string()),
        Mode::Multicast(g) => (
            format!(
                "natnet_multicast_group = \"{g}\"\nnatnet_multicast_interface = \"127.0.0.1\"\nnatnet_multicast_port = {data}\n"
            ),
            format!(
                "listen = \"0.0.0.0:{data}\"\nmulticast_group = \"{g}\"\nmulticast_interface = \"127.0.0.1\""
            ),
        ),
    };
    let text = format!(
        r#"[pipeline]
namespace = "{ns}"

[mocap]
source = "live"
natnet_version = "auto"
{mocap_listen}
server = "127.0.0.1"
server_data_port = {src}
command_port = {cmd}
keepalive_ms = 500
echo_period_ms = 200
time_source = "echo"
clock_hz = 0
target_body_name = "target"
follower_body_name = "follower"

[arena]
natnet_dest = ""
natnet_version = "4.1"
natnet_command = "127.0.0.1:{cmd}"
natnet_data_port = {src}
{arena_mc}seed = 5

[[arena.vehicle]]
name = "target"
listen = "127.0.0.1:{t}"
system_id = 1
body_id = 11
preset = "CARRIER-1"
start_ned = [0.5, -0.25, 0.0]

[[arena.vehicle]]
name = "follower"
listen = "127.0.0.1:{f}"
system_id = 2
body_id = 12
preset = "ANT-R"
start_ned = [0.0, 2.0, 0.0]
"#
    );
    let p = std::env::temp_dir().join(format!("mocap-live-{}-{base}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    (p, ns)
}

fn quantile(v: &mut [u64], q: f64) -> u64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The angle between two unit quaternions (w, x, y, z), radians.
fn angle(a: [f64; 4], b: [f64; 4]) -> f64 {
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    2.0 * dot.abs().min(1.0).acos()
}

fn live(mode: Mode) {
    let base = ports();
    let (cfg_path, ns) = write_config(base, &mode);
    let cfg = MocapConfig::load(&cfg_path).unwrap();
    let node = PerchNode::new("mocap-live-test", &ns).unwrap();
    let frames_in = node.inlet::<MocapFrame>(Topic::Frame).unwrap();
    let truth_in = node.inlet::<ArenaTruth>(Topic::Truth).unwrap();
    let _arena = spawn_arena(&cfg_path);
    if let Mode::Multicast(group) = &mode {
        let group = *group;
        // SERVERINFO advertises the multicast group and data port, as Motive does
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let connect = encode_connect(&client_sender(None)).unwrap();
        let mut buf = vec![0u8; 2048];
        let deadline = Instant::now() + Duration::from_secs(10);
        let info = loop {
            assert!(Instant::now() < deadline, "no SERVERINFO from the arena");
            let _ = s.send_to(&connect, ("127.0.0.1", base));
            if let Ok(n) = s.recv(&mut buf) {
                if let Ok(Message::ServerInfo(i)) = decode(&buf[..n], NatNetVersion::V4_1) {
                    break i;
                }
            }
        };
        let st = info.stream.clone().unwrap();
        assert!(st.multicast, "{info:?}");
        assert_eq!(st.multicast_group, group);
        assert_eq!(st.data_port, base + 1);
        assert_eq!(info.sender.natnet_version, [4, 1, 0, 0]);
        let _ = s.send_to(&[9, 0, 0, 0], ("127.0.0.1", base)); // DISCONNECT
    }
    let shutdown = Shutdown::manual();
    let mocap = {
        let (cfg, ns, shutdown) = (cfg.clone(), ns.clone(), shutdown.clone());
        std::thread::spawn(move || perch_mocap::run(&cfg, &ns, &shutdown))
    };
    // frames for 3 s once both bodies are valid (the names resolved by MODELDEF), after 1 s of
    // settling (the carrier's gear springs)
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut first_valid: Option<Instant> = None;
    let mut frames: Vec<MocapFrame> = Vec::new();
    let mut truth: Option<ArenaTruth> = None;
    let mut invalid_before = 0u64;
    while Instant::now() < deadline {
        frames_in.wait_event(Duration::from_millis(50));
        while let Some(f) = frames_in.next() {
            let valid = f.bodies[BODY_TARGET].is_valid() && f.bodies[BODY_FOLLOWER].is_valid();
            match first_valid {
                None if valid => first_valid = Some(Instant::now()),
                None => invalid_before += 1,
                Some(t) if t.elapsed() > Duration::from_secs(1) => frames.push(f),
                Some(_) => {}
            }
        }
        if let Some(t) = truth_in.latest() {
            truth = Some(t);
        }
        if first_valid.is_some_and(|t| t.elapsed() > Duration::from_secs(4)) {
            break;
        }
        assert!(!mocap.is_finished(), "mocap stopped early");
    }
    shutdown.request();
    let summary = mocap.join().unwrap().unwrap();
    println!("mocap: {summary:?}");
    let truth = truth.expect("arena truth");
    assert!(
        frames.len() > 150,
        "{} frames in 3 s (100 Hz expected; {invalid_before} invalid before the names resolved)",
        frames.len()
    );
    let c = summary.counters;
    assert_eq!(c.malformed, 0, "{c:?}");
    match mode {
        // unicast frames only flow after CONNECT was answered
        Mode::Unicast => assert_eq!(c.unversioned, 0, "{c:?}"),
        // multicast frames arrive before SERVERINFO: "auto" counts them, never guesses
        Mode::Multicast(_) => assert_eq!(c.frames + c.unversioned, c.datagrams, "{c:?}"),
    }
    assert_eq!(
        c.duplicates + c.out_of_order,
        0,
        "one copy of each frame: {c:?}"
    );
    assert!(summary.session.server_infos >= 1 && summary.session.model_defs >= 1);
    assert!(c.timed_echo > 0, "the arena answers ECHOREQUEST: {c:?}");
    let (mut pos_err, mut ang_err) = (0.0f64, 0.0f64);
    for f in &frames {
        for b in [BODY_TARGET, BODY_FOLLOWER] {
            let (m, t) = (&f.bodies[b], &truth.bodies[b]);
            assert!(m.is_valid());
            assert_eq!(m.id, [11, 12][b], "mapped by name from MODELDEF");
            for k in 0..3 {
                pos_err = pos_err.max((m.position[k] - t.position[k]).abs());
            }
            ang_err = ang_err.max(angle(m.quat_wxyz, t.quat_wxyz));
        }
    }
    let mut age: Vec<u64> = frames
        .iter()
        .map(|f| f.receive_ns.saturating_sub(f.capture_ns))
        .collect();
    let mut hop: Vec<u64> = frames
        .iter()
        .map(|f| f.publish_ns.saturating_sub(f.receive_ns))
        .collect();
    println!(
        "{} frames: max |position - truth| {:.2} mm, max attitude error {:.2} mrad; \
         age at receive (echo-timed) p50 {:.2} ms p99 {:.2} ms; receive->publish p50 {:.1} us p99 {:.1} us",
        frames.len(),
        pos_err * 1e3,
        ang_err * 1e3,
        quantile(&mut age, 0.5) as f64 / 1e6,
        quantile(&mut age, 0.99) as f64 / 1e6,
        quantile(&mut hop, 0.5) as f64 / 1e3,
        quantile(&mut hop, 0.99) as f64 / 1e3,
    );
    assert!(pos_err < POS_TOL_M, "{pos_err} m from the truth");
    assert!(ang_err < ANGLE_TOL_RAD, "{ang_err} rad from the truth");
    // the follower 2 m east, the carrier's origin 0.25 m up (NED down negative)
    let last = frames.last().unwrap();
    assert!((last.bodies[BODY_FOLLOWER].position[1] - 2.0).abs() < 0.01);
    assert!((last.bodies[BODY_TARGET].position[2] + 0.25).abs() < 0.01);
    // the arena sends each frame 3 ms after mid-exposure, on a 5 ms tick: a sane age
    let p50 = age[age.len() / 2];
    assert!(
        (1_000_000..60_000_000).contains(&p50),
        "capture-to-receive age {p50} ns"
    );
}

#[test]
fn mocap_follows_the_arena_over_unicast_with_the_handshake() {
    live(Mode::Unicast);
}

#[test]
fn mocap_follows_the_arena_over_multicast_with_the_handshake() {
    let g = Ipv4Addr::new(239, 255, 42, (std::process::id() % 200) as u8 + 20);
    live(Mode::Multicast(g));
}
