//! Mocap believes only the Motive server: the real `perch-mocap` binary on real UDP sockets,
//! a sender on the pinned port (the server) and a stranger on another port of the same host
//! that spoofs frames numbered ahead with the follower moved 2 m (the attack of a lab network
//! with `listen = 0.0.0.0`). Unicast listen, multicast and the command socket.

use perch_common::{now_ns, PerchNode};
use perch_ipc::{MocapFrame, ProcessStats, Topic, BODY_FOLLOWER};
use perch_mocap::{scene, sim_frame, SimConfig};
use perch_natnet::{encode_frame, NatNetVersion};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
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

fn free_udp_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

fn scene_cfg(dest: SocketAddr) -> SimConfig {
    SimConfig {
        dest,
        rate_hz: 100.0,
        clock_hz: 10_000_000,
        target_body_id: 1,
        follower_body_id: 2,
        target_ned: [0.0, 0.0, -1.5],
        sway_m: 0.0,
        sway_period_s: 4.0,
        follower_above_m: 1.5,
        follower_drift_m: 0.0,
        command_listen: None,
        data_port: 0,
        body_names: ["target".into(), "follower".into()],
        rt: Default::default(),
    }
}

struct Mocap {
    child: Child,
    log: PathBuf,
    dir: PathBuf,
}

impl Mocap {
    fn logs(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Mocap {
    fn drop(&mut self) {
        // SAFETY: kill(2) with a pid we spawned and SIGTERM touches no memory.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                let _ = std::fs::remove_dir_all(&self.dir);
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_mocap(tag: &str, ns: &str, mocap_section: &str) -> Mocap {
    let dir = std::env::temp_dir().join(unique(&format!("perch-mocap-trust-{tag}-")));
    std::fs::create_dir_all(&dir).expect("dir");
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        format!(
            "[pipeline]\nnamespace = \"unused\"\n\n[mocap]\nsource = \"live\"\nnatnet_version = \"3.0\"\nup_axis = \"y\"\nclock_hz = 10000000\ntarget_body_id = 1\nfollower_body_id = 2\n{mocap_section}\n"
        ),
    )
    .expect("config");
    let log = dir.join("mocap.log");
    let child = Command::new(env!("CARGO_BIN_EXE_perch-mocap"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", ns)
        .env("NO_COLOR", "1")
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("perch-mocap starts");
    Mocap { child, log, dir }
}

/// Waits until mocap's stats say `datagrams + foreign >= n` (both counted, so mocap has
/// taken everything that was sent), then returns the stats.
fn stats_when(
    stats_in: &perch_common::Inlet<ProcessStats>,
    mocap: &mut Mocap,
    done: impl Fn(&ProcessStats) -> bool,
) -> ProcessStats {
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut last = None;
    while Instant::now() < deadline {
        stats_in.wait_event(Duration::from_millis(200));
        if let Some(s) = stats_in.latest() {
            if done(&s) {
                return s;
            }
            last = Some(s);
        }
        if let Ok(Some(status)) = mocap.child.try_wait() {
            panic!("perch-mocap exited with {status}\n{}", mocap.logs());
        }
    }
    panic!(
        "stats never met the condition: {:?}\n{}",
        last.map(|s| s.counters().to_vec()),
        mocap.logs()
    );
}

/// Waits until mocap is bound and receiving: the first stats sample.
fn wait_started(stats_in: &perch_common::Inlet<ProcessStats>, mocap: &mut Mocap) {
    stats_when(stats_in, mocap, |_| true);
}

/// 300 real frames at 100 Hz from `server` and after every 10th a spoofed one from
/// `stranger`, numbered 10 ahead with the follower 2 m off (30 in all), to `dest`. Returns the frames mocap published.
fn attack(
    server: &UdpSocket,
    stranger: &UdpSocket,
    dest: SocketAddr,
    frames_in: &perch_common::Inlet<MocapFrame>,
) -> Vec<MocapFrame> {
    let cfg = scene_cfg(dest);
    let mut got = Vec::new();
    let start = Instant::now();
    for n in 1..=300i32 {
        let real =
            encode_frame(&sim_frame(&cfg, n, 0.0, now_ns()), NatNetVersion::V3_0).expect("encodes");
        server.send_to(&real, dest).expect("send real");
        if n % 10 == 0 {
            let mut fake = sim_frame(&cfg, n + 10, 0.0, now_ns());
            fake.rigid_bodies[1].position[0] += 2.0;
            let b = encode_frame(&fake, NatNetVersion::V3_0).expect("encodes");
            stranger.send_to(&b, dest).expect("send fake");
        }
        // 100 Hz on absolute deadlines
        let due = start + Duration::from_millis(10 * n as u64);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        while let Some(f) = frames_in.next() {
            got.push(f);
        }
    }
    got
}

fn check(got: &[MocapFrame], want_real_x: f64) {
    let fake: Vec<&MocapFrame> = got
        .iter()
        .filter(|f| (f.bodies[BODY_FOLLOWER].position[0] - want_real_x).abs() > 1.0)
        .collect();
    println!(
        "published {} frames, {} of them spoofed",
        got.len(),
        fake.len()
    );
    assert!(fake.is_empty(), "spoofed frames published: {fake:?}");
    // every published frame is a real one, in order (a spoof's number ahead would have made
    // the next ten real frames look old and dropped)
    for w in got.windows(2) {
        assert!(w[1].frame_number > w[0].frame_number, "{:?}", w[1]);
    }
    assert!(
        got.iter().all(|f| f.frame_number <= 300),
        "a spoofed number was published"
    );
    assert!(got.len() >= 250, "only {} real frames published", got.len());
}

fn run_attack(tag: &str, listen_ip: &str, multicast: Option<&str>) {
    let ns = unique(tag);
    let node = PerchNode::new("mocap-trust-test", &ns).expect("node");
    let frames_in = node
        .inlet_buffered::<MocapFrame>(Topic::Frame, 256)
        .expect("frames");
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("mocap"))
        .expect("stats inlet");
    let server = UdpSocket::bind("127.0.0.1:0").expect("server socket");
    let stranger = UdpSocket::bind("127.0.0.1:0").expect("stranger socket");
    let server_port = server.local_addr().expect("addr").port();
    let port = free_udp_port();
    let (section, dest) = match multicast {
        None => (
            format!("server = \"127.0.0.1\"\nserver_data_port = {server_port}\ncommand = false\nlisten = \"{listen_ip}:{port}\""),
            SocketAddr::from(([127, 0, 0, 1], port)),
        ),
        Some(g) => {
            for s in [&server, &stranger] {
                let s2 = socket2::SockRef::from(s);
                s2.set_multicast_if_v4(&"127.0.0.1".parse().expect("ip"))
                    .expect("multicast if");
                s2.set_multicast_loop_v4(true).expect("loop");
            }
            (
                format!("server = \"127.0.0.1\"\nserver_data_port = {server_port}\ncommand = false\nlisten = \"0.0.0.0:{port}\"\nmulticast_group = \"{g}\"\nmulticast_interface = \"127.0.0.1\""),
                SocketAddr::new(g.parse().expect("group"), port),
            )
        }
    };
    let mut mocap = start_mocap(tag, &ns, &section);
    wait_started(&stats_in, &mut mocap);
    let got = attack(&server, &stranger, dest, &frames_in);
    let cfg = scene_cfg(dest);
    let s = stats_when(&stats_in, &mut mocap, |s| {
        s.counter("foreign").unwrap_or(0) >= 30 && s.counter("datagrams").unwrap_or(0) >= 300
    });
    let mut got = got;
    let deadline = Instant::now() + Duration::from_secs(2);
    while got.len() < 300 && Instant::now() < deadline {
        frames_in.wait_event(Duration::from_millis(50));
        while let Some(f) = frames_in.next() {
            got.push(f);
        }
    }
    let real_x = scene(&cfg, 0.0)[1].0[0];
    check(&got, real_x);
    println!(
        "{tag}: foreign = {:?}, datagrams = {:?}",
        s.counter("foreign"),
        s.counter("datagrams")
    );
    assert_eq!(
        s.counter("foreign"),
        Some(30),
        "{:?}\n{}",
        s.counters(),
        mocap.logs()
    );
    assert_eq!(
        s.counter("datagrams"),
        Some(300),
        "only the server's datagrams are decoded"
    );
    assert_eq!(s.counter("gaps"), Some(0));
    // the log names the stranger, rate-limited: 30 foreign datagrams, 5 lines (1, 2, 4, 8, 16)
    let logs = mocap.logs();
    let lines = logs.matches("foreign datagram").count();
    assert!((1..=5).contains(&lines), "{lines} log lines\n{logs}");
    assert!(
        logs.contains(&stranger.local_addr().expect("addr").to_string()),
        "{logs}"
    );
}

#[test]
fn spoofed_frames_on_the_unicast_port_are_foreign_and_never_published() {
    run_attack("tu", "127.0.0.1", None);
}

#[test]
fn spoofed_frames_on_a_wildcard_listen_are_foreign_and_never_published() {
    run_attack("tw", "0.0.0.0", None);
}

#[test]
fn spoofed_multicast_frames_are_foreign_and_never_published() {
    run_attack("tm", "0.0.0.0", Some("239.255.42.117"));
}

#[test]
fn a_live_source_without_a_server_is_refused_at_start_naming_the_key() {
    let dir = std::env::temp_dir().join(unique("perch-mocap-noserver-"));
    std::fs::create_dir_all(&dir).expect("dir");
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        "[mocap]\nsource = \"live\"\nlisten = \"127.0.0.1:0\"\ntarget_body_id = 1\nfollower_body_id = 2\n",
    )
    .expect("config");
    let out = Command::new(env!("CARGO_BIN_EXE_perch-mocap"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", unique("tn"))
        .env("NO_COLOR", "1")
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("`server`") && err.contains("[mocap]") && err.contains("Motive server"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_listener_cannot_share_the_unicast_port() {
    use perch_mocap::LiveSource;
    let first = LiveSource::bind("127.0.0.1:0".parse().expect("addr"), None).expect("binds");
    let addr = first.local_addr().expect("bound");
    let e = LiveSource::bind(addr, None).expect_err("a second bind of the unicast port");
    println!("second listener on {addr}: {e}");
    assert!(e.to_string().contains(&addr.to_string()), "{e}");
}
