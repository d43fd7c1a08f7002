//! # perch-tests: the harness of the cross-process tests
//!
//! The tests in `tests/tests/` run the real binaries of `target/release` (built by
//! `./perch test`, or `cargo build --release --workspace --bins`): `perch up` on an isolated copy
//! of `pipeline.toml` (its own namespace and UDP ports, so tests run in parallel and beside a
//! user's pipeline), independent MAVLink peers written on pymavlink, and UDP taps on the vehicle
//! ports. Nothing here is mocked: processes are real, sockets are real, kills are SIGKILL.
//!
//! In the simulated arena ([`up_arena`]) the independent [`Checker`] (`tests/py/checker.py`,
//! pymavlink) receives the arena's MAVLink tap and, with the truth a [`TruthLog`] wrote, judges
//! every setpoint that left the ground station: cone (commanded, and no descent while truly
//! outside it), geofence, velocity and acceleration limits, touchdowns on the platform and not
//! too fast. Faults go in through [`perch_supervisor::Injector`] (`perch fault`).
//!
//! ```no_run
//! let up = perch_tests::Pipeline::up("doc");
//! let status = up.status();
//! assert!(status["processes"].is_array());
//! ```

use perch_supervisor::IsolatedPorts;
use serde_json::Value;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// A release binary of the workspace; panics with what to do when it was not built.
pub fn bin(name: &str) -> PathBuf {
    let p = root().join("target/release").join(name);
    assert!(
        p.is_file(),
        "{} is missing: run `./perch test` (or `cargo build --release --workspace --bins`) first",
        p.display()
    );
    p
}

/// The Python with pymavlink: `PERCH_PYTHON`, else `.venv/bin/python`.
pub fn python() -> PathBuf {
    let p = std::env::var_os("PERCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.is_file(),
        "no Python with pymavlink at {}: run `./perch test`, or `python3 -m venv .venv && .venv/bin/pip install -r tests/requirements.txt`",
        p.display()
    );
    p
}

/// `perch bench --seconds SECONDS --json --log-level warn EXTRA... --config pipeline.toml`: its
/// jitter table printed (bench writes it on stderr with --json, warnings left out), its success
/// asserted, its JSON report printed and returned.
pub fn perch_bench(seconds: u32, extra: &[&str]) -> Value {
    let out = Command::new(bin("perch"))
        .args(["bench", "--seconds", &seconds.to_string(), "--json"])
        .args(["--log-level", "warn"])
        .args(extra)
        .arg("--config")
        .arg(root().join("pipeline.toml"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch bench: {e}"));
    eprintln!(
        "{}",
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| !l.contains("WARN"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(
        out.status.success(),
        "perch bench {} failed: {}",
        extra.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("bad bench JSON: {e}"));
    println!("{}", serde_json::to_string(&r).unwrap_or_default());
    r
}

/// The bench's end-to-end figure `key` (`motion_to_setpoint`, `motion_to_vision`) of one pair's
/// report `r`: printed, present with samples, and sane (p50 under 20 ms, quantiles ordered):
/// generous bounds only, the machine is shared.
pub fn assert_motion(r: &Value, key: &str) {
    let m = &r[key];
    println!("{key}: {m}");
    let us = |k: &str| m[k].as_f64().unwrap_or(f64::NAN);
    assert!(m["count"].as_u64().unwrap_or(0) > 0, "no {key}: {m}");
    assert!(m["missed"].as_u64().is_some(), "{key} without missed: {m}");
    assert!(
        us("p50_us") > 0.0 && us("p50_us") < 20_000.0,
        "{key} p50: {m}"
    );
    assert!(
        us("p50_us") <= us("p99_us") && us("p99_us") <= us("max_us"),
        "{m}"
    );
}

/// True when the long campaigns should run (`./perch test --long`, as CI does).
pub fn long() -> bool {
    std::env::var("PERCH_LONG").is_ok_and(|v| v == "1")
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A namespace no other test or pipeline uses.
pub fn unique_ns(tag: &str) -> String {
    format!(
        "t{}{}{}",
        std::process::id(),
        tag,
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

/// A `perch up` of an isolated copy of `pipeline.toml`.
#[derive(Debug)]
pub struct Pipeline {
    child: Child,
    /// Its namespace.
    pub ns: String,
    /// Its launch file.
    pub config: PathBuf,
    /// Its UDP ports.
    pub ports: IsolatedPorts,
    /// Its scratch directory (the log of `perch up` is `up.log` there).
    pub dir: PathBuf,
}

impl Pipeline {
    /// Starts the pipeline and waits until every process is running and the link publishes.
    pub fn up(tag: &str) -> Pipeline {
        Self::up_with(tag, |_| {})
    }

    /// The launch file's pipeline fed by the two-body NatNet sender instead of the
    /// simulated arena, with nothing on the vehicle ports, so a test can be the vehicles there
    /// (pymavlink peers, UDP taps).
    pub fn up_natnet_sim(tag: &str) -> Pipeline {
        Self::up_with(tag, |text| {
            let Ok(mut t) = text.parse::<toml::Table>() else {
                return;
            };
            if let Some(toml::Value::Array(procs)) = t.get_mut("process") {
                procs.retain(|p| p.get("name").and_then(|n| n.as_str()) != Some("arena"));
                if !procs
                    .iter()
                    .any(|p| p.get("name").and_then(|n| n.as_str()) == Some("natnet-sim"))
                {
                    let mut sim = toml::Table::new();
                    sim.insert("name".into(), "natnet-sim".into());
                    sim.insert(
                        "cmd".into(),
                        toml::Value::Array(vec![
                            "perch-natnet-sim".into(),
                            "--config".into(),
                            "{config}".into(),
                        ]),
                    );
                    sim.insert("restart".into(), "always".into());
                    procs.insert(0, toml::Value::Table(sim));
                }
            }
            // these tests land the reference from the first frames (no operator)
            if let Some(toml::Value::Table(g)) = t.get_mut("guidance") {
                g.insert("autostart".into(), true.into());
            }
            *text = toml::to_string(&t).unwrap_or_default();
        })
    }

    /// Like [`up`](Self::up), with the launch file edited by `edit` first.
    pub fn up_with(tag: &str, edit: impl FnOnce(&mut String)) -> Pipeline {
        let ns = unique_ns(tag);
        let dir = std::env::temp_dir().join(format!("perch-test-{ns}"));
        let (config, ports) =
            perch_supervisor::write_isolated(&root().join("pipeline.toml"), &dir, &ns)
                .unwrap_or_else(|e| panic!("cannot write the isolated launch file: {e}"));
        let mut text = std::fs::read_to_string(&config).unwrap_or_default();
        edit(&mut text);
        std::fs::write(&config, text).unwrap_or_else(|e| panic!("{e}"));
        let log = std::fs::File::create(dir.join("up.log")).unwrap_or_else(|e| panic!("{e}"));
        let child = Command::new(bin("perch"))
            .args(["up", "--config"])
            .arg(&config)
            .stdout(log.try_clone().unwrap_or_else(|e| panic!("{e}")))
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start perch up: {e}"));
        let p = Pipeline {
            child,
            ns,
            config,
            ports,
            dir,
        };
        p.wait_all_running(Duration::from_secs(20));
        p
    }

    /// Runs `perch --ns NS ARGS...` and returns its exit code and stdout.
    pub fn perch(&self, args: &[&str]) -> (i32, String) {
        let out = Command::new(bin("perch"))
            .args(["--ns", &self.ns, "--config"])
            .arg(&self.config)
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    }

    /// Waits up to `timeout` for `perch up` to exit (after `perch down`); its exit code.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s.code().unwrap_or(-1));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// `perch status --json`.
    pub fn status(&self) -> Value {
        let (_, out) = self.perch(&["status", "--json"]);
        serde_json::from_str(&out).unwrap_or(Value::Null)
    }

    /// The pid of a running process (None while it is down).
    pub fn pid(&self, name: &str) -> Option<u64> {
        let s = self.status();
        let p = s["processes"]
            .as_array()?
            .iter()
            .find(|p| p["name"] == name)?
            .clone();
        (p["running"] == true).then(|| p["pid"].as_u64()).flatten()
    }

    /// Waits until every process of the launch file runs and has its iceoryx2 node.
    pub fn wait_all_running(&self, timeout: Duration) {
        let t0 = Instant::now();
        loop {
            let s = self.status();
            let procs = s["processes"].as_array().cloned().unwrap_or_default();
            let ok = !procs.is_empty()
                && procs.iter().all(|p| p["running"] == true)
                && procs
                    .iter()
                    .filter(|p| p["name"] != "natnet-sim")
                    .all(|p| p["node_alive"] == true);
            if ok {
                return;
            }
            assert!(
                t0.elapsed() < timeout,
                "the pipeline did not come up within {timeout:?}: {s}\nlog:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The log of `perch up` and its processes so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("up.log")).unwrap_or_default()
    }

    /// The pipeline's launch file with `f` applied, written beside it as `name`.
    pub fn variant(&self, name: &str, f: impl FnOnce(&str) -> String) -> PathBuf {
        let text = std::fs::read_to_string(&self.config).unwrap_or_default();
        let p = self.dir.join(name);
        std::fs::write(&p, f(&text)).unwrap_or_else(|e| panic!("{e}"));
        p
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child: perch up then stops its processes in reverse order
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        while matches!(self.child.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(15) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        } else {
            eprintln!("kept {} for inspection", self.dir.display());
        }
    }
}

/// The first line a helper process writes on its piped stdout, read a byte at a time so that
/// nothing after it is taken from the pipe (its final summary is read later from the same pipe).
fn first_line(child: &mut Child) -> String {
    use std::io::Read;
    let mut line = Vec::new();
    if let Some(out) = child.stdout.as_mut() {
        let mut b = [0u8; 1];
        while matches!(out.read(&mut b), Ok(1)) && b[0] != b'\n' {
            line.push(b[0]);
        }
    }
    String::from_utf8_lossy(&line).into_owned()
}

/// A pymavlink vehicle peer (`tests/py/mav_peer.py`) on a UDP port.
#[derive(Debug)]
pub struct Peer {
    child: Child,
}

impl Peer {
    /// Starts a peer on `port` as system `sysid`, for `seconds`, with extra arguments.
    pub fn spawn(port: u16, sysid: u8, seconds: f64, extra: &[&str]) -> Peer {
        let mut child = Command::new(python())
            .arg(root().join("tests/py/mav_peer.py"))
            .args([
                "--port",
                &port.to_string(),
                "--sysid",
                &sysid.to_string(),
                "--duration",
                &seconds.to_string(),
            ])
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start the pymavlink peer: {e}"));
        // the first line says the port is bound
        let line = first_line(&mut child);
        assert!(line.contains("port"), "the peer did not start: {line}");
        Peer { child }
    }

    /// Waits for the peer to finish and returns its JSON summary.
    pub fn finish(mut self) -> Value {
        last_json_line(&mut self.child, "peer")
    }
}

/// Arrival times (CLOCK_MONOTONIC ns) of the MAVLink setpoints at a vehicle port, taken by a
/// thread until dropped.
#[derive(Debug)]
pub struct SetpointTap {
    times: Arc<Mutex<Vec<u64>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl SetpointTap {
    /// Binds `127.0.0.1:port` and starts recording.
    pub fn bind(port: u16) -> SetpointTap {
        let sock = UdpSocket::bind(("127.0.0.1", port))
            .unwrap_or_else(|e| panic!("cannot bind the tap on {port}: {e}"));
        let _ = sock.set_read_timeout(Some(Duration::from_millis(50)));
        let times = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (t, s) = (times.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !s.load(Ordering::SeqCst) {
                let Ok(n) = sock.recv(&mut buf) else { continue };
                let now = perch_common::now_ns();
                let k = perch_supervisor::mavlink2_ids(&buf[..n])
                    .iter()
                    .filter(|id| **id == 84)
                    .count();
                if let Ok(mut v) = t.lock() {
                    v.extend(std::iter::repeat_n(now, k));
                }
            }
        });
        SetpointTap {
            times,
            stop,
            thread: Some(thread),
        }
    }
    /// The arrival times so far.
    pub fn times(&self) -> Vec<u64> {
        self.times.lock().map(|v| v.clone()).unwrap_or_default()
    }
    /// The largest gap between setpoints arriving within `[from_ns, to_ns]`, ns (including the
    /// gap from the last one before `from_ns`).
    pub fn largest_gap(&self, from_ns: u64, to_ns: u64) -> u64 {
        let t = self.times();
        let mut prev = t
            .iter()
            .rev()
            .find(|x| **x < from_ns)
            .copied()
            .unwrap_or(from_ns);
        let mut gap = 0;
        for x in t.iter().filter(|x| **x >= from_ns && **x <= to_ns) {
            gap = gap.max(x - prev);
            prev = *x;
        }
        gap.max(to_ns.saturating_sub(prev))
    }
    /// Setpoints that arrived within `[from_ns, to_ns]`.
    pub fn count(&self, from_ns: u64, to_ns: u64) -> usize {
        self.times()
            .iter()
            .filter(|x| **x >= from_ns && **x <= to_ns)
            .count()
    }
}

impl Drop for SetpointTap {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Waits until `cond` holds, polling every 50 ms; panics with `what` after `timeout`.
pub fn wait_until(timeout: Duration, what: &str, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < timeout, "{what}: not within {timeout:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The pipeline of the launch file flying in the simulated arena, waiting for the operator
/// (guidance's `autostart` off, as `perch demo`), with the arena's MAVLink tap sent to
/// `tap_port` (the [`Checker`]'s) and `edit` applied last.
pub fn up_arena(tag: &str, tap_port: u16, edit: impl FnOnce(&mut toml::Table)) -> Pipeline {
    Pipeline::up_with(tag, |text| {
        let Ok(mut t) = text.parse::<toml::Table>() else {
            return;
        };
        if let Some(toml::Value::Table(g)) = t.get_mut("guidance") {
            g.insert("autostart".into(), false.into());
        }
        if let Some(toml::Value::Table(a)) = t.get_mut("arena") {
            a.insert("mavlink_tap".into(), format!("127.0.0.1:{tap_port}").into());
        }
        edit(&mut t);
        *text = toml::to_string(&t).unwrap_or_default();
    })
}

/// The arena's ground truth (`arena/truth`), every sample written as a JSON line to a file by a
/// thread, until dropped (the [`Checker`] reads the file at the end).
#[derive(Debug)]
pub struct TruthLog {
    /// The file.
    pub path: PathBuf,
    stop: Arc<AtomicBool>,
    count: Arc<AtomicUsize>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TruthLog {
    /// Subscribes in namespace `ns` and writes to `path`.
    pub fn start(ns: &str, path: PathBuf) -> TruthLog {
        let stop = Arc::new(AtomicBool::new(false));
        let count = Arc::new(AtomicUsize::new(0));
        let (s, c, ns, p) = (stop.clone(), count.clone(), ns.to_string(), path.clone());
        let thread = std::thread::spawn(move || {
            use std::io::Write;
            let node = perch_common::PerchNode::new("test-truth", &ns)
                .unwrap_or_else(|e| panic!("truth node: {e}"));
            let inlet: perch_common::Inlet<perch_ipc::ArenaTruth> = node
                .inlet_buffered(perch_ipc::Topic::Truth, 256)
                .unwrap_or_else(|e| panic!("truth inlet: {e}"));
            let f = std::fs::File::create(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let mut w = std::io::BufWriter::new(f);
            while !s.load(Ordering::SeqCst) {
                while let Some(t) = inlet.next() {
                    if let Ok(line) = serde_json::to_string(&t) {
                        let _ = writeln!(w, "{line}");
                        c.fetch_add(1, Ordering::SeqCst);
                    }
                }
                let _ = w.flush();
                inlet.wait_event(Duration::from_millis(20));
            }
            let _ = w.flush();
        });
        TruthLog {
            path,
            stop,
            count,
            thread: Some(thread),
        }
    }
    /// Samples written so far.
    pub fn count(&self) -> usize {
        self.count.load(Ordering::SeqCst)
    }
    /// Stops the thread (the file is complete afterwards).
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for TruthLog {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The independent checker (`tests/py/checker.py`, pymavlink): receives the arena's MAVLink
/// tap; at [`finish`](Self::finish) judges every setpoint against the truth and the launch
/// file's limits and returns its JSON summary.
#[derive(Debug)]
pub struct Checker {
    child: Child,
    /// The UDP port of the tap.
    pub port: u16,
}

impl Checker {
    /// Starts the checker; `config` and `truth` are read when it finishes.
    pub fn spawn(config: &Path, truth: &Path) -> Checker {
        let mut child = Command::new(python())
            .arg(root().join("tests/py/checker.py"))
            .arg("--config")
            .arg(config)
            .arg("--truth")
            .arg(truth)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start the checker: {e}"));
        let line = first_line(&mut child);
        let port = serde_json::from_str::<Value>(&line)
            .ok()
            .and_then(|v| v["port"].as_u64());
        let port = port.unwrap_or_else(|| panic!("the checker did not start: {line}")) as u16;
        Checker { child, port }
    }
    /// A window (CLOCK_MONOTONIC ns) in which the cone is checked.
    pub fn window(&mut self, from_ns: u64, to_ns: u64) {
        use std::io::Write;
        if let Some(i) = self.child.stdin.as_mut() {
            let _ = writeln!(i, "window {from_ns} {to_ns}");
            let _ = i.flush();
        }
    }
    /// Closes its input, waits for the judgement and returns the summary.
    pub fn finish(mut self) -> Value {
        drop(self.child.stdin.take());
        last_json_line(&mut self.child, "checker")
    }
}

impl Drop for Checker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The windows `[first, last]` (publish ns) of consecutive setpoints whose phase is in `phases`.
pub fn phase_windows(
    setpoints: &[perch_ipc::Setpoint],
    phases: &[perch_ipc::Phase],
) -> Vec<(u64, u64)> {
    let mut out: Vec<(u64, u64)> = Vec::new();
    let mut open: Option<(u64, u64)> = None;
    for s in setpoints {
        let inside = phases.iter().any(|p| *p as u8 == s.phase);
        match (inside, open.as_mut()) {
            (true, Some(w)) => w.1 = s.publish_ns,
            (true, None) => open = Some((s.publish_ns, s.publish_ns)),
            (false, Some(_)) => out.extend(open.take()),
            (false, None) => {}
        }
    }
    out.extend(open);
    out
}

/// Reads a Python helper's stdout to its end, reaps it, and parses its last non-empty line
/// (the JSON summary every helper prints last).
fn last_json_line(child: &mut Child, what: &str) -> Value {
    use std::io::Read;
    let mut s = String::new();
    if let Some(mut out) = child.stdout.take() {
        let _ = out.read_to_string(&mut s);
    }
    let _ = child.wait();
    let last = s
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("null");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("bad {what} summary ({e}): {last}"))
}

/// The JSON report of a jerk-limited `perch land --wait --json`, checked as a user would:
/// landed on the platform with feed-forward (2048), no abort, in the trials' bands with room
/// for a real-time run on a busy machine. Returns `(t_l - t_0, |dz_r(t_l)|, the report)`.
pub fn assert_jerk_limited_landing(out: &str) -> (f64, f64, serde_json::Value) {
    let r: serde_json::Value = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("the report as JSON: {e}: {out}"));
    assert_eq!(r["landed"], true, "{r}");
    assert_eq!(r["aborts"], 0, "{r}");
    assert_eq!(r["off_platform"], false, "{r}");
    assert_eq!(r["type_mask"], 2048, "{r}");
    let t = r["t_land_s"].as_f64().expect("t_land_s");
    let v = r["touchdown_speed_mps"]
        .as_f64()
        .expect("the true touchdown speed")
        .abs();
    assert!(t > 2.5 && t < 6.0, "t_l {t}");
    assert!(v < 0.5, "touchdown at {v} m/s");
    (t, v, r)
}
