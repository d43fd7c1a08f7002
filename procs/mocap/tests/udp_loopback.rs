//! Real sockets on 127.0.0.1: the sender's frames through the live source, and the two built
//! binaries end to end over UDP and iceoryx2.

#![allow(clippy::float_cmp, clippy::needless_range_loop)] // exact comparisons are intended

use perch_common::{now_ns, PerchNode, Shutdown};
use perch_ipc::{MocapFrame, ProcessStats, Topic, BODY_FOLLOWER, BODY_TARGET};
use perch_mocap::{
    run_sim, scene, sim_frame, Event, FrameMapper, LiveSource, Outcome, Processor, SimConfig,
    SIM_AGE_NS,
};
use perch_natnet::{encode_echo_request, encode_frame, NatNetVersion, UpAxis};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

fn unique(prefix: &str) -> String {
    format!(
        "{prefix}{}x{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

fn sim_config(dest: SocketAddr) -> SimConfig {
    SimConfig {
        dest,
        rate_hz: 200.0,
        clock_hz: 10_000_000,
        target_body_id: 1,
        follower_body_id: 2,
        target_ned: [0.3, -0.2, -1.5],
        sway_m: 0.02,
        sway_period_s: 4.0,
        follower_above_m: 1.5,
        follower_drift_m: 0.05,
        command_listen: None,
        data_port: 0,
        body_names: ["target".into(), "follower".into()],
        rt: Default::default(),
    }
}

fn live() -> (LiveSource, SocketAddr) {
    let src = LiveSource::bind("127.0.0.1:0".parse().expect("addr"), None).expect("binds");
    let addr = src.local_addr().expect("bound");
    (src, addr)
}

/// Receives until `want` frames came out of the processor or `timeout` passed.
fn receive(
    src: &mut LiveSource,
    p: &mut Processor,
    want: usize,
    timeout: Duration,
) -> Vec<MocapFrame> {
    let deadline = Instant::now() + timeout;
    let mut frames = Vec::new();
    while frames.len() < want && Instant::now() < deadline {
        if let Event::Datagram { bytes, receive_ns } = src.poll() {
            if let Outcome::Frame(f) = p.process(bytes, receive_ns) {
                frames.push(f);
            }
        }
    }
    frames
}

#[test]
fn sent_frames_arrive_as_the_poses_sent_in_ned_and_garbage_is_counted() {
    let (mut src, addr) = live();
    let cfg = sim_config(addr);
    let tx = UdpSocket::bind("127.0.0.1:0").expect("sender");
    let frame_bytes = |n: i32| {
        encode_frame(
            &sim_frame(&cfg, n, n as f64 * 0.01, now_ns()),
            NatNetVersion::V3_0,
        )
        .expect("encodes")
    };
    let mut malformed_sent = 0;
    let n_frames = 60;
    for n in 1..=n_frames {
        tx.send_to(&frame_bytes(n), addr).expect("send");
        // interleave garbage: random-ish bytes, a truncated frame, a lying header
        match n % 4 {
            0 => {
                tx.send_to(&[0xde, 0xad, 0xbe, 0xef, 1, 2, 3], addr)
                    .expect("send");
                malformed_sent += 1;
            }
            1 => {
                let mut b = frame_bytes(n);
                b.truncate(b.len() / 2);
                tx.send_to(&b, addr).expect("send");
                malformed_sent += 1;
            }
            2 => {
                let mut b = frame_bytes(n);
                b[10] = 0xff; // the marker-set count becomes huge
                b[11] = 0x7f;
                tx.send_to(&b, addr).expect("send");
                malformed_sent += 1;
            }
            _ => {}
        }
    }
    // a valid non-frame message is neither a frame nor malformed
    tx.send_to(&encode_echo_request(1), addr).expect("send");
    let mut p = Processor::new(
        NatNetVersion::V3_0,
        FrameMapper::new(1, 2, UpAxis::Y, cfg.clock_hz),
    );
    let frames = receive(&mut src, &mut p, n_frames as usize, Duration::from_secs(10));
    // drain what is left (the garbage after the last frame, the echo)
    let deadline = Instant::now() + Duration::from_secs(5);
    while p.counters().datagrams < (n_frames + malformed_sent + 1) as u64
        && Instant::now() < deadline
    {
        if let Event::Datagram { bytes, receive_ns } = src.poll() {
            p.process(bytes, receive_ns);
        }
    }
    assert_eq!(frames.len(), n_frames as usize, "frames lost on loopback");
    let c = p.counters();
    assert_eq!(c.malformed, malformed_sent as u64, "{c:?}");
    assert_eq!(c.other, 1, "{c:?}");
    assert_eq!(c.gaps, 0);
    assert_eq!(c.duplicates, 0);
    for (i, f) in frames.iter().enumerate() {
        let n = i as i32 + 1;
        assert_eq!(f.frame_number, n as u64);
        let expect = scene(&cfg, n as f64 * 0.01);
        for (b, (pos, q)) in [BODY_TARGET, BODY_FOLLOWER].into_iter().zip(expect) {
            let body = f.bodies[b];
            assert!(body.is_valid(), "frame {n} body {b}");
            for k in 0..3 {
                assert!(
                    (body.position[k] - pos[k]).abs() < 1e-5,
                    "frame {n} body {b} axis {k}"
                );
            }
            for k in 0..4 {
                assert!(
                    (body.quat_wxyz[k] - q[k]).abs() < 1e-5,
                    "frame {n} body {b}"
                );
            }
        }
        // z_r = D_t - D_f: the follower 1.5 m above the target
        let z_r = f.bodies[BODY_TARGET].position[2] - f.bodies[BODY_FOLLOWER].position[2];
        assert!((z_r - 1.5).abs() < 1e-5);
        // the capture time is 2 ms before the receive time (the sender's ticks)
        assert!(
            (f.receive_ns - f.capture_ns).abs_diff(SIM_AGE_NS) < 1_000,
            "{f:?}"
        );
    }
}

#[test]
fn the_sender_streams_at_its_rate_on_an_absolute_timer() {
    let (mut src, addr) = live();
    let cfg = sim_config(addr);
    let shutdown = Shutdown::manual();
    let sender = {
        let cfg = cfg.clone();
        let shutdown = shutdown.clone();
        std::thread::spawn(move || run_sim(&cfg, &shutdown, Some(200)))
    };
    let mut p = Processor::new(
        NatNetVersion::V3_0,
        FrameMapper::new(1, 2, UpAxis::Y, cfg.clock_hz),
    );
    let frames = receive(&mut src, &mut p, 200, Duration::from_secs(20));
    shutdown.request();
    let summary = sender.join().expect("sender thread").expect("sender ran");
    assert_eq!(summary.sent, 200);
    assert_eq!(frames.len(), 200);
    let span_s = (frames[199].receive_ns - frames[0].receive_ns) as f64 * 1e-9;
    let rate = 199.0 / span_s;
    // capture-to-receive: the sender stamps mid-exposure 2 ms before it sends
    let mut ages: Vec<u64> = frames.iter().map(|f| f.receive_ns - f.capture_ns).collect();
    ages.sort_unstable();
    println!(
        "sender: {rate:.1} Hz measured for 200 Hz configured; capture age p50 {} us, max {} us; skipped ticks {}",
        ages[100] / 1000,
        ages[199] / 1000,
        summary.skipped
    );
    // generous: a loaded 2-core VM may stall, but the grid does not drift
    assert!(rate > 150.0 && rate < 250.0, "{rate}");
    let numbers: Vec<u64> = frames.iter().map(|f| f.frame_number).collect();
    assert!(numbers.windows(2).all(|w| w[1] > w[0]));
    // velocity: the target sways at most 2 pi * 0.02 / 4 * ~1.2 m/s; finite differences stay near
    for f in &frames[1..] {
        let v = f.bodies[BODY_TARGET].velocity;
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!(speed < 0.2, "{speed} m/s");
    }
}

// ------------------------------------------------------------------ the binaries, end to end

struct Children(Vec<(&'static str, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The log without its colour escapes.
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

fn free_udp_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

fn write_config(dir: &Path, port: u16, extra_mocap: &str) -> PathBuf {
    // the sender's frames leave from this port, the only one mocap believes
    let src = free_udp_port();
    let text = format!(
        r#"[pipeline]
namespace = "unused"

[mocap]
source = "live"
natnet_version = "3.0"
up_axis = "y"
server = "127.0.0.1"
server_data_port = {src}
command = false
listen = "127.0.0.1:{port}"
multicast_group = ""
multicast_interface = "127.0.0.1"
clock_hz = 10000000
target_body_id = 1
follower_body_id = 2
replay_file = "../capture.pcapng"
replay_pace = "recorded"
replay_loop = false
{extra_mocap}
rt = {{ timer_slack_ns = 1 }}

[natnet_sim]
dest = "127.0.0.1:{port}"
data_port = {src}
rate_hz = 100
clock_hz = 10000000
target_body_id = 1
follower_body_id = 2
target_ned = [0.0, 0.0, -1.5]
sway_m = 0.02
sway_period_s = 4.0
follower_above_m = 1.5
follower_drift_m = 0.05
"#
    );
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(unique(&format!("perch-mocap-{tag}-")));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn spawn(bin: &str, config: &Path, ns: &str, log: &Path) -> Child {
    Command::new(bin)
        .arg("--config")
        .arg(config)
        .env("PERCH_NS", ns)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).expect("log file"))
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {bin}: {e}"))
}

#[test]
fn the_binaries_stream_frames_to_iceoryx_end_to_end() {
    let dir = temp_dir("e2e");
    let port = free_udp_port();
    let config = write_config(&dir, port, "");
    let ns = unique("tm");
    let node = PerchNode::new("mocap-e2e-test", &ns).expect("node");
    let frames_in = node.inlet::<MocapFrame>(Topic::Frame).expect("frame inlet");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("mocap"))
        .expect("stats inlet");
    let mocap_log = dir.join("mocap.log");
    let sim_log = dir.join("sim.log");
    let mut children = Children(vec![(
        "perch-mocap",
        spawn(env!("CARGO_BIN_EXE_perch-mocap"), &config, &ns, &mocap_log),
    )]);
    children.0.push((
        "perch-natnet-sim",
        spawn(
            env!("CARGO_BIN_EXE_perch-natnet-sim"),
            &config,
            &ns,
            &sim_log,
        ),
    ));
    let logs = || {
        format!(
            "mocap log:\n{}\nsim log:\n{}",
            std::fs::read_to_string(&mocap_log).unwrap_or_default(),
            std::fs::read_to_string(&sim_log).unwrap_or_default()
        )
    };

    // frames arrive: poll with a deadline
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut got: Vec<MocapFrame> = Vec::new();
    while got.len() < 100 && Instant::now() < deadline {
        frames_in.wait_event(Duration::from_millis(100));
        while let Some(f) = frames_in.next() {
            got.push(f);
        }
        for (name, c) in &mut children.0 {
            if let Ok(Some(status)) = c.try_wait() {
                panic!("{name} exited early with {status}\n{}", logs());
            }
        }
    }
    assert!(
        got.len() >= 100,
        "only {} frames in 30 s\n{}",
        got.len(),
        logs()
    );
    for w in got.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq must increase");
        assert!(w[1].frame_number > w[0].frame_number);
    }
    let latency: Vec<u64> = got.iter().map(|f| f.publish_ns - f.receive_ns).collect();
    for f in &got {
        assert!(
            f.capture_ns < f.receive_ns && f.receive_ns <= f.publish_ns,
            "{f:?}"
        );
        let t = f.bodies[BODY_TARGET];
        let fo = f.bodies[BODY_FOLLOWER];
        assert!(t.is_valid() && fo.is_valid(), "{f:?}");
        assert_eq!((t.id, fo.id), (1, 2));
        // target hovers at (0, 0, -1.5) within the 2 cm sway; the follower 1.5 m above
        assert!(
            t.position[0].abs() <= 0.0201 && t.position[1].abs() <= 0.0201,
            "{t:?}"
        );
        assert!((t.position[2] + 1.5).abs() <= 0.006, "{t:?}");
        assert!(
            (t.position[2] - fo.position[2] - 1.5).abs() < 1e-5,
            "{t:?} {fo:?}"
        );
    }

    // garbage on the port from another sender than the server is foreign: counted, dropped
    let tx = UdpSocket::bind("127.0.0.1:0").expect("socket");
    for _ in 0..3 {
        tx.send_to(b"not natnet at all", ("127.0.0.1", port))
            .expect("send");
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut stats: Option<ProcessStats> = None;
    while Instant::now() < deadline {
        stats_in.wait_event(Duration::from_millis(200));
        if let Some(s) = stats_in.latest() {
            let done = s.counter("foreign").unwrap_or(0) >= 3;
            stats = Some(s);
            if done {
                break;
            }
        }
    }
    let s = stats.unwrap_or_else(|| panic!("no mocap stats\n{}", logs()));
    assert_eq!(
        (s.counter("foreign"), s.counter("malformed")),
        (Some(3), Some(0)),
        "{:?}\n{}",
        s.counters(),
        logs()
    );
    assert!(s.counter("frames").unwrap_or(0) >= 100);
    let decode = s.find_loop("decode").expect("decode figures");
    assert!(decode.count >= 100);
    let up_s = (s.publish_ns - s.started_ns) as f64 * 1e-9;
    let cpu = s.cpu_ns as f64 * 1e-9 / up_s;
    let mut sorted = latency.clone();
    sorted.sort_unstable();
    println!(
        "e2e: {} frames; receive->publish p50 {} us, max {} us (stats: p50 {} us, p99 {} us); mocap cpu {:.2}% over {:.1} s",
        got.len(),
        sorted[sorted.len() / 2] / 1000,
        sorted[sorted.len() - 1] / 1000,
        decode.p50_ns / 1000,
        decode.p99_ns / 1000,
        cpu * 100.0,
        up_s
    );
    // light: far below a core (generous for a loaded VM)
    assert!(cpu < 0.25, "mocap used {:.1}% cpu", cpu * 100.0);

    // a clean stop on SIGTERM, within the 100 ms receive timeout plus slack
    for (name, c) in &mut children.0 {
        // SAFETY: kill(2) with a pid we spawned and SIGTERM touches no memory.
        let r = unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
        assert_eq!(r, 0, "cannot signal {name}");
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for (name, c) in &mut children.0 {
        loop {
            match c.try_wait().expect("wait") {
                Some(status) => {
                    assert!(status.success(), "{name} exited with {status}\n{}", logs());
                    break;
                }
                None if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
                None => panic!("{name} did not stop on SIGTERM\n{}", logs()),
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_config_exits_non_zero_naming_the_key() {
    let dir = temp_dir("badcfg");
    let config = write_config(&dir, free_udp_port(), "");
    let text = std::fs::read_to_string(&config)
        .expect("read")
        .replace("up_axis = \"y\"", "up_axis = \"sideways\"");
    std::fs::write(&config, text).expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_perch-mocap"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", unique("tb"))
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("up_axis") && err.contains("pipeline.toml"),
        "{err}"
    );

    let missing = Command::new(env!("CARGO_BIN_EXE_perch-natnet-sim"))
        .arg("--config")
        .arg(dir.join("nope.toml"))
        .output()
        .expect("runs");
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_binary_replays_the_real_capture_fast_and_exits() {
    let dir = temp_dir("replay");
    let capture = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/natnet/natnet-3.0-motive-2.1/raw/traffic.pcapng");
    std::fs::copy(&capture, dir.join("capture.pcapng")).expect("copy capture");
    let sub = dir.join("cfg");
    std::fs::create_dir_all(&sub).expect("dir");
    // replay_file = "../capture.pcapng" is relative to the config's directory
    let config = write_config(&sub, free_udp_port(), "");
    let text = std::fs::read_to_string(&config)
        .expect("read")
        .replace("source = \"live\"", "source = \"replay\"")
        .replace("replay_pace = \"recorded\"", "replay_pace = \"fast\"");
    std::fs::write(&config, text).expect("write");
    let ns = unique("tr");
    let node = PerchNode::new("mocap-replay-test", &ns).expect("node");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("mocap"))
        .expect("stats inlet");
    let out = Command::new(env!("CARGO_BIN_EXE_perch-mocap"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", &ns)
        .output()
        .expect("runs");
    let err = strip_ansi(&String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{err}");
    // the summary: every frame published, no gap, nothing malformed, the capture's own clock
    assert!(
        err.contains("datagrams=518") && err.contains("frames=518"),
        "{err}"
    );
    assert!(
        err.contains("gaps=0") && err.contains("malformed=0"),
        "{err}"
    );
    assert!(
        err.contains("3312787"),
        "the capture's clock should be used: {err}"
    );
    // and the stats topic said so too, if its last sample outlived the publisher
    if let Some(s) = stats_in.latest() {
        assert!(s.counter("frames").unwrap_or(0) <= 518);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_binaries_handshake_on_the_command_port_map_names_and_time_by_echo() {
    let dir = temp_dir("handshake");
    let (cport, nowhere) = (free_udp_port(), free_udp_port());
    let text = format!(
        r#"[pipeline]
namespace = "unused"

[mocap]
source = "live"
natnet_version = "auto"
listen = ""
server = "127.0.0.1"
command_port = {cport}
keepalive_ms = 300
echo_period_ms = 200
time_source = "echo"
clock_hz = 0
target_body_name = "carrier"
follower_body_name = "lander"

[natnet_sim]
dest = "127.0.0.1:{nowhere}"
command_listen = "127.0.0.1:{cport}"
target_body_name = "carrier"
follower_body_name = "lander"
target_body_id = 11
follower_body_id = 12
"#
    );
    let config = dir.join("pipeline.toml");
    std::fs::write(&config, text).expect("write config");
    let ns = unique("th");
    let node = PerchNode::new("mocap-handshake-test", &ns).expect("node");
    let frames_in = node.inlet::<MocapFrame>(Topic::Frame).expect("frame inlet");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("mocap"))
        .expect("stats inlet");
    let (mocap_log, sim_log) = (dir.join("mocap.log"), dir.join("sim.log"));
    let mut children = Children(vec![(
        "perch-natnet-sim",
        spawn(
            env!("CARGO_BIN_EXE_perch-natnet-sim"),
            &config,
            &ns,
            &sim_log,
        ),
    )]);
    children.0.push((
        "perch-mocap",
        spawn(env!("CARGO_BIN_EXE_perch-mocap"), &config, &ns, &mocap_log),
    ));
    let logs = || {
        format!(
            "mocap log:\n{}\nsim log:\n{}",
            strip_ansi(&std::fs::read_to_string(&mocap_log).unwrap_or_default()),
            strip_ansi(&std::fs::read_to_string(&sim_log).unwrap_or_default())
        )
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut stats: Option<ProcessStats> = None;
    let mut last: Option<MocapFrame> = None;
    while Instant::now() < deadline {
        frames_in.wait_event(Duration::from_millis(100));
        while let Some(f) = frames_in.next() {
            last = Some(f);
        }
        if let Some(s) = stats_in.latest() {
            let done = s.counter("timed-echo").unwrap_or(0) >= 100;
            stats = Some(s);
            if done && last.is_some_and(|f| f.bodies[BODY_TARGET].is_valid()) {
                break;
            }
        }
        for (name, c) in &mut children.0 {
            if let Ok(Some(status)) = c.try_wait() {
                panic!("{name} exited early with {status}\n{}", logs());
            }
        }
    }
    let s = stats.unwrap_or_else(|| panic!("no mocap stats\n{}", logs()));
    let f = last.unwrap_or_else(|| panic!("no frame\n{}", logs()));
    println!(
        "handshake e2e: timed-echo {:?}, timed-latency {:?}, echoes {:?}, echo-bound-us {:?}",
        s.counter("timed-echo"),
        s.counter("timed-latency"),
        s.counter("echoes"),
        s.counter("echo-bound-us")
    );
    assert!(
        s.counter("timed-echo").unwrap_or(0) >= 100,
        "{:?}\n{}",
        s.counters(),
        logs()
    );
    assert!(s.counter("model-defs").unwrap_or(0) >= 1);
    assert!(s.counter("echoes").unwrap_or(0) >= 1);
    assert_eq!(s.counter("version-mismatch"), Some(0));
    assert_eq!(
        s.counter("unversioned"),
        Some(0),
        "SERVERINFO comes before frames"
    );
    let (t, fo) = (f.bodies[BODY_TARGET], f.bodies[BODY_FOLLOWER]);
    assert!(t.is_valid() && fo.is_valid(), "{f:?}\n{}", logs());
    assert_eq!((t.id, fo.id), (11, 12), "mapped by name from MODELDEF");
    // the sender's mid-exposure is 2 ms before its send, on this machine's clock
    let age = f.receive_ns - f.capture_ns;
    let bound_ns = s.counter("echo-bound-us").unwrap_or(0) * 1000;
    println!("receive - capture: {age} ns (sender's true age {SIM_AGE_NS} ns + transit; bound {bound_ns} ns)");
    assert!(age.abs_diff(SIM_AGE_NS) <= bound_ns + 1_000_000, "{age} ns");
    let up_s = (s.publish_ns - s.started_ns) as f64 * 1e-9;
    let cpu = s.cpu_ns as f64 * 1e-9 / up_s;
    println!(
        "mocap with the command channel: cpu {:.2}% over {up_s:.1} s",
        cpu * 100.0
    );
    assert!(cpu < 0.25, "mocap used {:.1}% cpu", cpu * 100.0);
    for (name, c) in &mut children.0 {
        // SAFETY: kill(2) with a pid we spawned and SIGTERM touches no memory.
        unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
        let _ = name;
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    for (name, c) in &mut children.0 {
        loop {
            match c.try_wait().expect("wait") {
                Some(status) => {
                    assert!(status.success(), "{name} exited with {status}\n{}", logs());
                    break;
                }
                None if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
                None => panic!("{name} did not stop on SIGTERM\n{}", logs()),
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
