//! The bridge across hosts: the pipeline under `perch up` in the simulated arena with
//! `perch-bridge` on, read from a second Zenoh session as a laptop would: live frames with
//! plausible content on `perch/v1/<ns>/mocap/frame`, `perch status --remote` printing the
//! station's status, remote operator requests refused and counted with `operator = false`
//! (the pipeline never sees them), and with credentials: an unauthenticated session refused
//! at the handshake, an authenticated start and land taken.

use perch_common::{now_ns, Inlet, PerchNode};
use perch_ipc::{MocapFrame, Phase, ProcessStats, SafetyState, Setpoint, Topic, Verdict};
use perch_remote::{Credentials, SessionSpec};
use perch_tests::{assert_jerk_limited_landing, bin, wait_until, Pipeline};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The launch file with the bridge's [[process]] entry and `bridge` keys set.
fn with_bridge(text: &mut String, keys: &[(&str, toml::Value)]) {
    let mut t: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}"));
    if let Some(toml::Value::Array(procs)) = t.get_mut("process") {
        let mut b = toml::Table::new();
        b.insert("name".into(), "bridge".into());
        b.insert(
            "cmd".into(),
            toml::Value::Array(vec![
                "perch-bridge".into(),
                "--config".into(),
                "{config}".into(),
            ]),
        );
        b.insert("restart".into(), "always".into());
        procs.push(toml::Value::Table(b));
    }
    if let Some(toml::Value::Table(b)) = t.get_mut("bridge") {
        b.insert(
            "topics".into(),
            toml::Value::Array(perch_remote::DEFAULT_TOPICS.map(toml::Value::from).to_vec()),
        );
        for (k, v) in keys {
            b.insert((*k).into(), v.clone());
        }
    }
    *text = toml::to_string(&t).unwrap_or_default();
}

/// `[bridge] topics` for a remote `land --wait`: the defaults with the commands and the
/// arena's truth.
fn landing_topics() -> toml::Value {
    toml::Value::Array(
        [
            "frame",
            "setpoint",
            "verdict",
            "command",
            "truth",
            "vehicles",
            "supervisor",
            "stats",
        ]
        .map(toml::Value::from)
        .to_vec(),
    )
}

/// A credentials file of this test process (`tag` apart), holding one operator.
fn users_file(tag: &str) -> std::path::PathBuf {
    let f = std::env::temp_dir().join(format!("perch-bridge-{tag}-{}", std::process::id()));
    std::fs::write(&f, "ops:correct-horse-battery\n").expect("users file");
    f
}

/// The bridge's endpoint in the isolated launch file (`write_isolated` gave it a free port).
fn endpoint(config: &Path) -> String {
    let t: toml::Table = std::fs::read_to_string(config)
        .unwrap_or_default()
        .parse()
        .unwrap_or_else(|e| panic!("{e}"));
    t["bridge"]["listen"][0]
        .as_str()
        .unwrap_or_else(|| panic!("no [bridge] listen in {}", config.display()))
        .to_string()
}

/// A session to the bridge at `ep` once it listens (polled, 10 s at most).
fn session_to(ep: &str, credentials: Option<&Path>) -> zenoh::Session {
    let t0 = Instant::now();
    loop {
        let c = credentials.map(|f| Credentials::load(f).unwrap_or_else(|e| panic!("{e}")));
        match SessionSpec::client(ep, c).open() {
            Ok(s) => return s,
            Err(e) => assert!(
                t0.elapsed() < Duration::from_secs(10),
                "the bridge does not take a session at {ep}: {e}"
            ),
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `perch --ns NS --config CFG ARGS...`: (exit code, stdout, stderr).
fn perch(up: &Pipeline, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin("perch"))
        .args(["--ns", &up.ns, "--config"])
        .arg(&up.config)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch: {e}"));
    let r = (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    println!("perch {} -> {}\n{}{}", args.join(" "), r.0, r.1, r.2);
    r
}

/// The bridge's newest value of a counter, polled until `cond` holds (panics after 10 s).
fn bridge_counter(stats: &Inlet<ProcessStats>, name: &str, cond: impl Fn(u64) -> bool) -> u64 {
    let mut last = None;
    wait_until(
        Duration::from_secs(10),
        &format!("bridge/stats {name}"),
        || {
            if let Some(s) = stats.latest() {
                last = s.counter(name);
            }
            last.is_some_and(&cond)
        },
    );
    last.unwrap_or(0)
}

#[test]
fn a_second_host_reads_live_frames_and_status_and_is_refused_the_operator() {
    let up = Pipeline::up_with("bridge", |t| with_bridge(t, &[]));
    let ep = endpoint(&up.config);
    let node = PerchNode::new("bridge-test", &up.ns).expect("node");
    let stats: Inlet<ProcessStats> = node.inlet(Topic::Stats("bridge")).expect("stats inlet");
    let verdicts: Inlet<Verdict> = node.inlet(Topic::Verdict).expect("verdict inlet");

    // the laptop: a Zenoh client of the bridge's endpoint
    let session = session_to(&ep, None);
    let key = perch_remote::key(&up.ns, Topic::Frame);
    let sub = session.declare_subscriber(&key).wait().expect("subscriber");
    let mut frames: Vec<MocapFrame> = Vec::new();
    let t0 = Instant::now();
    let mut first_at = None;
    let mut lag_us: Vec<u64> = Vec::new();
    while frames.len() < 200 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{} frames on {key} within 20 s\n{}",
            frames.len(),
            up.log()
        );
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(200)) {
            let f: MocapFrame =
                perch_remote::decode_sample(&s).unwrap_or_else(|e| panic!("{key}: {e}"));
            // one host, one CLOCK_MONOTONIC: mocap's publish to this client's receipt
            lag_us.push(now_ns().saturating_sub(f.publish_ns) / 1000);
            first_at.get_or_insert_with(Instant::now);
            frames.push(f);
        }
    }
    // a subscriber that is no longer read fills its channel, and then holds the Zenoh
    // client's receiving thread (Zenoh's default handler waits): undeclare it
    drop(sub);
    let secs = first_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let rate = (frames.len() - 1) as f64 / secs.max(1e-3);
    println!(
        "{} frames received in {secs:.2} s: {rate:.1} Hz",
        frames.len()
    );
    lag_us.sort_unstable();
    let q = |p: f64| lag_us[((lag_us.len() - 1) as f64 * p) as usize];
    println!(
        "mocap publish -> Zenoh session receipt: p50 {} us, p90 {} us, max {} us over {} frames",
        q(0.5),
        q(0.9),
        q(1.0),
        lag_us.len()
    );
    // the arena streams 100 Hz (on the station's clock), and the laptop receives them as they
    // come: over the same span give or take a stall of this shared host
    let n = frames.len();
    let station_s = (frames[n - 1].publish_ns - frames[0].publish_ns) as f64 / 1e9;
    let station_rate = (n - 1) as f64 / station_s.max(1e-3);
    assert!(
        (80.0..=120.0).contains(&station_rate),
        "mocap published at {station_rate:.1} Hz"
    );
    assert!(
        (0.5..=2.0).contains(&(secs / station_s)),
        "received over {secs:.2} s what was published over {station_s:.2} s"
    );
    for w in frames.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq {} then {}", w[0].seq, w[1].seq);
        assert!(w[1].frame_number > w[0].frame_number);
    }
    let gaps: u64 = frames.windows(2).map(|w| w[1].seq - w[0].seq - 1).sum();
    assert!(gaps <= 5, "{gaps} frames missing out of {}", frames.len());
    let last = frames[frames.len() - 1];
    for (i, b) in last.bodies.iter().enumerate() {
        assert!(b.is_valid() && b.is_finite(), "body {i}: {b:?}");
        // the arena's vehicles stand in it: inside a 10 m box, at most 5 m up
        assert!(
            b.position[0].abs() < 10.0 && b.position[1].abs() < 10.0,
            "body {i}: {b:?}"
        );
        assert!(
            (-5.0..=0.5).contains(&b.position[2]),
            "body {i} at D {}",
            b.position[2]
        );
        let q = b.quat_wxyz;
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-3, "body {i} quaternion norm {norm}");
    }
    // the two vehicles are where the arena put them: 2 m apart east
    let east = last.bodies[1].position[1] - last.bodies[0].position[1];
    assert!(
        (east - 2.0).abs() < 0.2,
        "follower {east} m east of the target"
    );

    // perch status --remote: the station's status, read through the bridge
    let t = Instant::now();
    let (code, out, _) = perch(&up, &["--remote", &ep, "status", "--json"]);
    let remote_s = t.elapsed().as_secs_f64();
    assert_eq!(code, 0, "perch status --remote exited {code}");
    let t = Instant::now();
    let (code, _, _) = perch(&up, &["status", "--json"]);
    println!(
        "perch status: {remote_s:.2} s with --remote, {:.2} s on the station",
        t.elapsed().as_secs_f64()
    );
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(v["remote"], ep.as_str());
    let procs = v["processes"].as_array().cloned().unwrap_or_default();
    for name in ["arena", "mocap", "guidance", "safety", "link", "bridge"] {
        assert!(
            procs
                .iter()
                .any(|p| p["name"] == name && p["running"] == true),
            "{name} not running in {v}"
        );
    }
    let with_stats: Vec<&str> = v["stats"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| s["process"].as_str())
        .collect();
    assert_eq!(with_stats, ["mocap", "guidance", "safety", "link"], "{v}");
    assert!(v["safety"]["state"].is_string(), "{v}");
    assert!(v["phase"].is_string(), "{v}");
    let (code, out, _) = perch(&up, &["--remote", &ep, "status"]);
    assert_eq!(code, 0);
    assert!(
        out.starts_with(&format!("remote {ep}\nnamespace {}", up.ns)) && out.contains("guidance"),
        "{out}"
    );
    let (code, out, _) = perch(
        &up,
        &["--remote", &ep, "echo", "verdict", "--count", "3", "--json"],
    );
    assert_eq!(code, 0);
    assert_eq!(out.lines().count(), 3, "{out}");
    for l in out.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
        assert!(v["reason_names"].is_array(), "{l}");
    }

    // without credentials any session may publish on the keys: a laptop's echo skips what
    // does not decode, says so, and goes on
    let echo = Command::new(bin("perch"))
        .args([
            "--ns", &up.ns, "--remote", &ep, "echo", "frame", "--count", "60", "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("perch echo --remote");
    let junk = session.declare_publisher(&key).wait().expect("publisher");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        junk.put(b"not cbor".to_vec()).wait().expect("put");
        let cbor_but_a_verdict = perch_remote::encode(&Verdict::default()).expect("encode");
        junk.put(cbor_but_a_verdict)
            .encoding(perch_remote::encoding_of::<MocapFrame>())
            .wait()
            .expect("put");
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(junk);
    let out = echo.wait_with_output().expect("perch echo --remote");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    println!("echo frame --remote with junk: {:?}\n{stderr}", out.status);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert_eq!(stdout.lines().count(), 60, "{stdout}");
    for l in stdout.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"));
        assert!(v["frame_number"].as_u64().is_some_and(|n| n > 0), "{l}");
    }
    assert!(
        stderr.contains("was skipped")
            && stderr.contains("application/cbor;perch.v1.MocapFrame")
            && stderr.contains("not a CBOR perch.v1.MocapFrame"),
        "{stderr}"
    );

    // an abort from the laptop: refused by the bridge, counted, never seen by safety
    let refused_before = bridge_counter(&stats, "operator-refused", |_| true);
    let (code, _, err) = perch(&up, &["--remote", &ep, "abort"]);
    assert_eq!(code, 1, "a refused abort exits 1");
    assert!(err.contains("operator = false"), "{err}");
    bridge_counter(&stats, "operator-refused", |n| n > refused_before);
    let v = verdicts.latest().or_else(|| {
        std::thread::sleep(Duration::from_millis(100));
        verdicts.latest()
    });
    assert!(
        v.is_some_and(|v| v.state != SafetyState::Abort as u8),
        "safety aborted on a refused request: {v:?}"
    );
    // `land --wait` records the landing from the bridged streams: this bridge carries no
    // commands, and the laptop is told so before anything is asked of the pipeline
    let (code, _, err) = perch(&up, &["--remote", &ep, "land", "--wait", "--json"]);
    assert_eq!(code, 2, "land --wait without the command stream: {err}");
    assert!(
        err.contains("does not bridge command") && err.contains("[bridge] topics"),
        "{err}"
    );
    // several stations are for status and top only
    let (code, _, err) = perch(&up, &["--remote", &ep, "--remote", &ep, "abort"]);
    assert_eq!(code, 2);
    assert!(err.contains("given 2 times"), "{err}");
    let (code, _, err) = perch(&up, &["--remote", &format!("{ep}#no such ns"), "status"]);
    assert_eq!(code, 2);
    assert!(err.contains("must be 1-32 letters"), "{err}");
    // another namespace: no bridge at the endpoint serves it, and the laptop is told so at once
    let out = Command::new(bin("perch"))
        .args(["--ns", "elsewhere", "--remote", &ep, "abort"])
        .output()
        .expect("perch abort --ns elsewhere");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0));
    assert!(
        err.contains("no bridge there serves this namespace"),
        "{err}"
    );
    // a wildcard request (every station at once) is rejected and counted, and so is junk
    let rejected_before = bridge_counter(&stats, "operator-rejected", |_| true);
    let replies = session
        .get("perch/v1/*/operator")
        .payload("{\"op\": \"abort\"}")
        .timeout(Duration::from_secs(5))
        .wait()
        .expect("query");
    let reply = replies.recv().expect("a reply to the wildcard request");
    let e = reply
        .result()
        .expect_err("a wildcard request must be refused");
    let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
    assert!(why.contains("no wildcards"), "{why}");
    bridge_counter(&stats, "operator-rejected", |n| n > rejected_before);
    // the bridge's own figures: every frame it read went out, nothing dropped
    let s = stats.latest().or_else(|| {
        wait_until(Duration::from_secs(3), "bridge stats", || {
            stats.has_samples()
        });
        stats.latest()
    });
    let s = s.expect("bridge stats");
    let named: Vec<String> = s
        .counters()
        .iter()
        .map(|c| format!("{}={}", c.name.as_str(), c.value))
        .collect();
    let life = s.publish_ns.saturating_sub(s.started_ns).max(1);
    println!(
        "bridge stats: {}; cpu {:.2} %",
        named.join(" "),
        100.0 * s.cpu_ns as f64 / life as f64
    );
    assert_eq!(s.counter("queue-dropped"), Some(0));
    assert_eq!(s.counter("encode-errors"), Some(0));
    assert!(s.counter("published").unwrap_or(0) >= 100);
    // and the station's own `perch echo stats:bridge` shows them
    let (code, out, _) = perch(&up, &["echo", "stats:bridge", "--count", "1", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value =
        serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(v["process"], "bridge");
    assert!(v["counters"]["queue-dropped"].is_u64(), "{v}");
    let put = s.find_loop("queue-to-put").expect("queue-to-put figures");
    println!(
        "read-to-put: p50 {} us, p99 {} us, max {} us over {} samples",
        put.p50_ns / 1000,
        put.p99_ns / 1000,
        put.max_ns / 1000,
        put.count
    );
}

#[test]
fn with_credentials_only_an_authenticated_laptop_gets_in_and_its_start_and_land_are_taken() {
    let users = users_file("users");
    let wrong = users.with_extension("wrong");
    std::fs::write(&wrong, "ops:tr0ub4dor\n").expect("wrong users file");
    let users_s = users.to_string_lossy().to_string();
    let up = Pipeline::up_with("bridgeauth", |t| {
        with_bridge(
            t,
            &[
                ("operator", true.into()),
                ("credentials", users_s.as_str().into()),
                ("topics", landing_topics()),
            ],
        )
    });
    let ep = endpoint(&up.config);
    let node = PerchNode::new("bridge-auth-test", &up.ns).expect("node");
    let verdicts: Inlet<Verdict> = node.inlet(Topic::Verdict).expect("verdict inlet");
    let setpoints: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");

    // the bridge takes the operator's session (so it listens), then: no credentials, or the
    // wrong password, refused at the handshake
    drop(session_to(&ep, Some(&users)));
    let e = SessionSpec::client(&ep, None)
        .open()
        .map(|_| ())
        .expect_err("a session without credentials must be refused");
    println!("without credentials: {e}");
    let bad = Credentials::load(&wrong).expect("wrong credentials file");
    let e = SessionSpec::client(&ep, Some(bad))
        .open()
        .map(|_| ())
        .expect_err("a session with a wrong password must be refused");
    println!("with a wrong password: {e}");
    let (code, _, err) = perch(&up, &["--remote", &ep, "status"]);
    assert_ne!(code, 0, "an unauthenticated status must fail");
    assert!(err.contains("cannot open the Zenoh session"), "{err}");
    let (code, _, _) = perch(&up, &["--remote", &ep, "abort"]);
    assert_ne!(code, 0, "an unauthenticated abort must fail");
    wait_until(Duration::from_secs(2), "a verdict", || {
        verdicts.has_samples()
    });
    assert!(
        verdicts
            .latest()
            .is_some_and(|v| v.state != SafetyState::Abort as u8),
        "an unauthenticated abort reached safety"
    );

    // the operator's credentials: status, and a start taken by guidance, safety and the link
    let (code, out, _) = perch(
        &up,
        &[
            "--remote",
            &ep,
            "--credentials",
            &users_s,
            "status",
            "--json",
        ],
    );
    assert_eq!(code, 0, "authenticated status");
    assert!(out.contains("\"guidance\""), "{out}");
    // a landing needs `ready`: from idle, `land --wait` is refused with the reason, as on the
    // station (the bridge carries every stream it needs)
    let (code, out, err) = perch(
        &up,
        &["--remote", &ep, "--credentials", &users_s, "land", "--wait"],
    );
    assert_eq!(code, 2, "land --wait from idle: {out}{err}");
    assert!(err.contains("not ready (phase `idle`)"), "{err}");
    let (code, out, err) = perch(&up, &["--remote", &ep, "--credentials", &users_s, "start"]);
    assert_eq!(code, 0, "authenticated start: {err}");
    // the line of the local `perch start`: guidance took it, and the link's flights left idle
    assert!(
        out.starts_with("start: accepted by guidance (phase idle -> "),
        "{out}"
    );
    let link = out.split("; link: ").nth(1).unwrap_or_default();
    assert!(
        link.starts_with("target ") && !link.contains("idle"),
        "{out}"
    );
    // the vehicles arm and take off (the link's offboard protocol), then guidance positions
    let mut phase = None;
    wait_until(
        Duration::from_secs(30),
        "phase positioning or ready",
        || {
            if let Some(s) = setpoints.latest() {
                phase = Phase::try_from(s.phase).ok();
            }
            matches!(phase, Some(Phase::Positioning | Phase::Ready))
        },
    );
    // once ready, a landing from the laptop, with its law
    wait_until(Duration::from_secs(60), "phase ready", || {
        if let Some(s) = setpoints.latest() {
            phase = Phase::try_from(s.phase).ok();
        }
        phase == Some(Phase::Ready)
    });
    let (code, out, err) = perch(
        &up,
        &[
            "--remote",
            &ep,
            "--credentials",
            &users_s,
            "land",
            "--law",
            "jerk-limited",
        ],
    );
    assert_eq!(code, 0, "authenticated land: {err}");
    assert_eq!(out.trim(), "land (jerk-limited): started");
    let mut law = None;
    wait_until(
        Duration::from_secs(5),
        "phase landing, jerk-limited",
        || {
            if let Some(s) = setpoints.latest() {
                phase = Phase::try_from(s.phase).ok();
                law = perch_ipc::Law::try_from(s.law).ok();
            }
            phase != Some(Phase::Ready) && law == Some(perch_ipc::Law::JerkLimited)
        },
    );
    let stats: Inlet<ProcessStats> = node.inlet(Topic::Stats("bridge")).expect("stats inlet");
    bridge_counter(&stats, "operator-taken", |n| n == 2);
    let _ = std::fs::remove_file(&users);
    let _ = std::fs::remove_file(&wrong);
}

/// A network namespace joined to this one by a veth pair: another host, as far as TCP goes.
struct OtherHost {
    netns: String,
    veth: String,
    /// This side's address (the station's), and the other side's.
    station: String,
    laptop: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl OtherHost {
    fn new() -> Result<Self, String> {
        let id = std::process::id();
        let net = 1 + id % 250;
        let h = OtherHost {
            netns: format!("perchb{id}"),
            veth: format!("pb{id}a"),
            station: format!("10.231.{net}.1"),
            laptop: format!("10.231.{net}.2"),
        };
        let peer = format!("pb{id}b");
        ip(&["netns", "add", &h.netns])?;
        ip(&[
            "link", "add", &h.veth, "type", "veth", "peer", "name", &peer,
        ])?;
        ip(&["link", "set", &peer, "netns", &h.netns])?;
        ip(&["addr", "add", &format!("{}/30", h.station), "dev", &h.veth])?;
        ip(&["link", "set", &h.veth, "up"])?;
        let ns = ["netns", "exec", h.netns.as_str(), "ip"];
        let inside = |rest: &[&str]| ip(&[&ns[..], rest].concat());
        inside(&["addr", "add", &format!("{}/30", h.laptop), "dev", &peer])?;
        inside(&["link", "set", &peer, "up"])?;
        inside(&["link", "set", "lo", "up"])?;
        Ok(h)
    }

    /// `perch ARGS...` run on the other host: (exit code, stdout, stderr).
    fn perch(&self, up: &Pipeline, args: &[&str]) -> (i32, String, String) {
        let out = Command::new("ip")
            .args(["netns", "exec", &self.netns])
            .arg(bin("perch"))
            .args(["--ns", &up.ns, "--config"])
            .arg(&up.config)
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("cannot run perch in {}: {e}", self.netns));
        let r = (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        );
        println!(
            "[{}] perch {} -> {}\n{}{}",
            self.laptop,
            args.join(" "),
            r.0,
            r.1,
            r.2
        );
        r
    }
}

impl Drop for OtherHost {
    fn drop(&mut self) {
        let _ = ip(&["link", "del", &self.veth]);
        let _ = ip(&["netns", "del", &self.netns]);
    }
}

#[test]
#[ignore = "needs root and iproute2 (a network namespace as the second host): cargo test --release -p perch-tests --test bridge -- --ignored"]
fn a_laptop_in_another_network_namespace_reads_the_station_through_the_bridge() {
    let host = OtherHost::new().unwrap_or_else(|e| panic!("cannot make the second host: {e}"));
    let port = perch_supervisor::free_tcp_port().expect("a free port");
    let listen = format!("tcp/{}:{port}", host.station);
    let users = users_file("ns");
    let users_s = users.to_string_lossy().to_string();
    let up = Pipeline::up_with("bridgens", |t| {
        with_bridge(
            t,
            &[
                ("listen", toml::Value::Array(vec![listen.as_str().into()])),
                ("operator", true.into()),
                ("credentials", users_s.as_str().into()),
                ("topics", landing_topics()),
            ],
        )
    });
    assert_eq!(endpoint(&up.config), listen);
    // the station's address: its status
    let auth = [
        "--remote",
        listen.as_str(),
        "--credentials",
        users_s.as_str(),
    ];
    let (code, out, _) = host.perch(&up, &[&auth[..], &["status", "--json"][..]].concat());
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(v["namespace"], up.ns.as_str());
    assert!(
        v["processes"].as_array().is_some_and(|p| p
            .iter()
            .any(|p| p["name"] == "bridge" && p["running"] == true)),
        "{v}"
    );
    // the laptop's own loopback is not the station
    let (code, _, err) = host.perch(
        &up,
        &[
            "--remote",
            &format!("tcp/127.0.0.1:{port}"),
            "--credentials",
            &users_s,
            "status",
        ],
    );
    assert_ne!(code, 0);
    assert!(err.contains("cannot open the Zenoh session"), "{err}");
    let t0 = Instant::now();
    let (code, out, _) = host.perch(
        &up,
        &[
            &auth[..],
            &["echo", "frame", "--count", "200", "--json"][..],
        ]
        .concat(),
    );
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(code, 0);
    let frames: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(frames.len(), 200);
    let seqs: Vec<u64> = frames.iter().filter_map(|f| f["seq"].as_u64()).collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    let missing = seqs[199] - seqs[0] + 1 - 200;
    println!(
        "200 frames across the veth in {secs:.2} s (with the Zenoh connection's set-up), {missing} missing"
    );
    assert!(missing <= 5, "{missing} frames missing");

    // the operator on the other host: a flight started, then a landing awaited to its end,
    // from the bridged streams alone, reported as `perch land --wait --json` on the station
    let node = PerchNode::new("bridge-ns-test", &up.ns).expect("node");
    let setpoints: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");
    let (code, out, err) = host.perch(&up, &[&auth[..], &["start"][..]].concat());
    assert_eq!(code, 0, "start from the other host: {out}{err}");
    let mut phase = None;
    wait_until(Duration::from_secs(90), "phase ready", || {
        if let Some(s) = setpoints.latest() {
            phase = Phase::try_from(s.phase).ok();
        }
        phase == Some(Phase::Ready)
    });
    let (code, out, err) = host.perch(
        &up,
        &[
            &auth[..],
            &["land", "--law", "jerk-limited", "--wait", "--json"][..],
        ]
        .concat(),
    );
    assert_eq!(code, 0, "land --wait from the other host: {out}{err}");
    let (t, v, r) = assert_jerk_limited_landing(&out);
    assert_eq!(r["law"], "jerk-limited", "{r}");
    println!("landed from the other host: t_l - t_0 = {t:.2} s, |dz_r(t_l)| = {v:.3} m/s");
    // the landing's commands came too: at 50 Hz, with no long gap
    let sent = r["setpoints_sent"].as_u64().unwrap_or(0) as f64;
    assert!(sent > 0.7 * 50.0 * t, "{sent} commands over {t:.2} s: {r}");
    assert!(
        r["max_setpoint_gap_ms"].as_f64().is_some_and(|g| g < 500.0),
        "{r}"
    );
    // and the station itself saw the follower land
    wait_until(
        Duration::from_secs(5),
        "phase landed on the station",
        || {
            if let Some(s) = setpoints.latest() {
                phase = Phase::try_from(s.phase).ok();
            }
            phase == Some(Phase::Landed)
        },
    );
    let _ = std::fs::remove_file(&users);
}

/// `perch top --remote A#NS --remote B#NS --frames N`: its last screen.
fn last_screen(out: &str) -> &str {
    out.rsplit("\x1b[H\x1b[2J").next().unwrap_or_default()
}

#[test]
fn one_laptop_sees_two_stations_in_top_and_status() {
    let a = Pipeline::up_with("bridgetwoa", |t| with_bridge(t, &[]));
    let b = Pipeline::up_with("bridgetwob", |t| with_bridge(t, &[]));
    let (ea, eb) = (endpoint(&a.config), endpoint(&b.config));
    assert_ne!(ea, eb);
    let sa = format!("{ea}#{}", a.ns);
    let sb = format!("{eb}#{}", b.ns);
    // both bridges take a Zenoh connection before the laptop's commands run
    drop(session_to(&ea, None));
    drop(session_to(&eb, None));
    let run = |args: &[&str]| {
        let out = Command::new(bin("perch"))
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("cannot run perch: {e}"));
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // status of both, one JSON object a line, each with its station's namespace
    let (code, out, err) = run(&["--remote", &sa, "--remote", &sb, "status", "--json"]);
    println!("status of two stations -> {code}\n{out}{err}");
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(lines.len(), 2, "{out}");
    for (v, (ns, ep)) in lines.iter().zip([(&a.ns, &ea), (&b.ns, &eb)]) {
        assert_eq!(v["namespace"], ns.as_str(), "{v}");
        assert_eq!(v["remote"], ep.as_str(), "{v}");
        assert!(
            v["processes"].as_array().is_some_and(|p| p
                .iter()
                .any(|p| p["name"] == "guidance" && p["running"] == true)),
            "{v}"
        );
    }
    // the live view of both, its refreshes counted: each station's block shows its
    // processes, its loops, its phase, its safety and its vehicles
    let t0 = Instant::now();
    loop {
        let (code, out, err) = run(&["--remote", &sa, "--remote", &sb, "top", "--frames", "8"]);
        assert_eq!(code, 0, "perch top --remote: {err}");
        let screen = last_screen(&out).to_string();
        let blocks: Vec<&str> = screen.split("station ").skip(1).collect();
        let shows = |block: &str| {
            ["guidance ", "safety ", "phase ", "follower ", "mocap "]
                .iter()
                .all(|w| block.contains(w))
                // its process row and its loops' rows
                && block.lines().filter(|l| l.starts_with("guidance ")).count() >= 2
        };
        let complete = screen.starts_with("perch top  2 stations")
            && blocks.len() == 2
            && blocks[0].starts_with(&format!("{} at {ea}", a.ns))
            && blocks[1].starts_with(&format!("{} at {eb}", b.ns))
            && blocks.iter().all(|b| shows(b));
        if complete {
            println!("perch top of two stations, its last screen:\n{screen}");
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "perch top --remote shows both stations within 30 s; its last screen:\n{screen}\n{err}"
        );
    }
}

/// The quantile `q` of sorted figures.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn a_remote_abort_reaches_safety_within_a_bounded_time() {
    const N: usize = 30;
    let users = users_file("abort");
    let users_s = users.to_string_lossy().to_string();
    let up = Pipeline::up_with("bridgeabort", |t| {
        with_bridge(
            t,
            &[
                ("operator", true.into()),
                ("credentials", users_s.as_str().into()),
            ],
        )
    });
    let ep = endpoint(&up.config);
    let node = PerchNode::new("bridge-abort-test", &up.ns).expect("node");
    let requests: Inlet<perch_ipc::OperatorRequest> = node
        .inlet_buffered(Topic::Operator, 64)
        .expect("operator inlet");
    let verdicts: Inlet<Verdict> = node
        .inlet_buffered(Topic::Verdict, 256)
        .expect("verdict inlet");
    wait_until(Duration::from_secs(5), "a verdict", || {
        verdicts.has_samples()
    });
    // the bridge publishes its stats once its operator queryable is declared
    let stats: Inlet<ProcessStats> = node.inlet(Topic::Stats("bridge")).expect("stats inlet");
    bridge_counter(&stats, "operator-received", |_| true);
    // the laptop: an authenticated Zenoh client, asking as `perch abort --remote` does
    let session = session_to(&ep, Some(&users));
    let key = perch_remote::operator_key(&up.ns);
    let payload = perch_remote::RemoteRequest::new(
        perch_ipc::OperatorOp::Abort,
        perch_ipc::Law::BangZeroBang,
        perch_ipc::FeedForward::Default,
    )
    .to_json();
    let ms = |a: u64, b: u64| b.saturating_sub(a) as f64 / 1e6;
    let (mut to_request, mut to_safety, mut to_answer) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..N {
        while requests.next().is_some() {}
        while verdicts.next().is_some() {}
        // one host, one CLOCK_MONOTONIC: the laptop's send, the bridge's request on the
        // station's operator service, and safety's verdict that applied it
        let sent = now_ns();
        let replies = session
            .get(&key)
            .payload(payload.clone())
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .timeout(Duration::from_secs(30))
            .wait()
            .expect("the abort query");
        // the bridge's request is read while the bridge waits for the acknowledgements: its
        // publisher is gone once the answer is sent
        let (mut req, mut seen) = (None, Vec::new());
        let mut take = |req: &mut Option<perch_ipc::OperatorRequest>| {
            while let Some(r) = requests.next() {
                if r.publish_ns >= sent && r.op == perch_ipc::OperatorOp::Abort as u8 {
                    req.get_or_insert(r);
                }
            }
            while let Some(v) = verdicts.next() {
                seen.push(v);
            }
        };
        let t0 = Instant::now();
        let reply = loop {
            take(&mut req);
            match replies.recv_timeout(Duration::from_millis(1)) {
                Ok(Some(r)) => break r,
                Ok(None) => assert!(
                    t0.elapsed() < Duration::from_secs(30),
                    "abort {i}: no answer within 30 s"
                ),
                Err(e) => panic!("abort {i}: the query ended unanswered: {e}"),
            }
        };
        let answered = now_ns();
        take(&mut req);
        let body = match reply.result() {
            Ok(s) => s.payload().to_bytes().into_owned(),
            Err(e) => e.payload().to_bytes().into_owned(),
        };
        let a: perch_remote::RemoteAnswer = serde_json::from_slice(&body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&body)));
        // every abort reaches safety (guidance in idle may take or refuse it)
        assert!(
            a.message.contains("safety: abort") || a.message.contains("abort latched"),
            "abort {i}: {}",
            a.message
        );
        let req = req.unwrap_or_else(|| panic!("abort {i}: the bridge's request was not seen"));
        // safety answers before the bridge does: its verdict is among those read
        let v = seen
            .iter()
            .find(|v| v.operator_ack == perch_ipc::ack(req.id))
            .copied()
            .unwrap_or_else(|| panic!("abort {i}: no verdict applied request {}", req.id));
        assert_eq!(v.state, SafetyState::Abort as u8, "abort {i}: {v:?}");
        to_request.push(ms(sent, req.publish_ns));
        to_safety.push(ms(sent, v.publish_ns));
        to_answer.push(ms(sent, answered));
    }
    for (what, f) in [
        (
            "laptop's query -> the request on the station",
            &mut to_request,
        ),
        (
            "laptop's query -> safety's verdict applying it",
            &mut to_safety,
        ),
        ("laptop's query -> the bridge's answer", &mut to_answer),
    ] {
        f.sort_by(f64::total_cmp);
        println!(
            "remote abort, {what}: p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms over {N}",
            quantile(f, 0.5),
            quantile(f, 0.95),
            quantile(f, 1.0)
        );
    }
    // a generous bound on a shared 2-core machine: the figures above say how fast it is
    let max = quantile(&to_safety, 1.0);
    assert!(
        max < 500.0,
        "a remote abort took {max:.1} ms to reach safety"
    );
    let _ = std::fs::remove_file(&users);
}
