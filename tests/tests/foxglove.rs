//! The landing in Foxglove: an independent client of the Foxglove WebSocket protocol
//! (`tests/py/foxglove_client.py`, on Python's `websockets`) watches a simulated landing live,
//! and the recording of a landing is checked against the official JSON schemas of
//! `@foxglove/schemas` by an independent validator (Python's `jsonschema`, files read with
//! the `mcap` library).

use perch_common::{Inlet, PerchNode};
use perch_ipc::{LogLevel, LogLine, Phase, ProcessStats, Setpoint, Topic};
use perch_mcap::read_recording;
use perch_tests::{python, root, wait_until, Pipeline};
use serde_json::Value;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Flies one jerk-limited landing from idle (start, ready, land) and returns its report.
fn fly_one_landing(up: &Pipeline) -> Value {
    let node = PerchNode::new("foxglove-test", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");
    let mut last = None;
    let mut phase = || {
        if let Some(s) = sp.latest() {
            last = Phase::try_from(s.phase).ok();
        }
        last
    };
    wait_until(Duration::from_secs(20), "phase idle", || {
        phase() == Some(Phase::Idle)
    });
    let (code, out) = up.perch(&["start"]);
    assert_eq!(code, 0, "start: {out}\n{}", up.log());
    wait_until(Duration::from_secs(90), "phase ready", || {
        phase() == Some(Phase::Ready)
    });
    let (code, out) = up.perch(&["land", "--law", "jerk-limited", "--wait", "--json"]);
    assert_eq!(code, 0, "land: {out}\n{}", up.log());
    let r: Value = serde_json::from_str(out.trim()).expect("the report as JSON");
    assert_eq!(r["landed"], true, "{r}");
    r
}

/// The isolated launch file's table.
fn config(up: &Pipeline) -> toml::Table {
    std::fs::read_to_string(&up.config)
        .expect("launch file")
        .parse()
        .expect("TOML")
}

fn num(t: &toml::Table, section: &str, key: &str) -> f64 {
    let v = &t[section][key];
    v.as_float()
        .or(v.as_integer().map(|i| i as f64))
        .unwrap_or_else(|| panic!("[{section}] {key}"))
}

struct Client(Child);

impl Client {
    fn spawn(url: &str, topics: &str, out: &Path) -> Client {
        let mut child = Command::new(python())
            .arg(root().join("tests/py/foxglove_client.py"))
            .args(["--url", url, "--topics", topics, "--until-stdin-closes"])
            .args(["--duration", "600", "--garbage", "--out"])
            .arg(out)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start the Foxglove client: {e}"));
        let mut line = String::new();
        if let Some(o) = child.stdout.as_mut() {
            let mut b = [0u8; 1];
            use std::io::Read;
            while matches!(o.read(&mut b), Ok(1)) && b[0] != b'\n' {
                line.push(b[0] as char);
            }
        }
        let v: Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("the client did not connect ({e}): {line}"));
        assert_eq!(v["connected"], true, "{v}");
        println!("client subscribed to {}", v["channels"]);
        Client(child)
    }
    fn finish(mut self) -> Value {
        drop(self.0.stdin.take());
        let mut s = String::new();
        if let Some(o) = self.0.stdout.take() {
            use std::io::Read;
            let _ = BufReader::new(o).read_to_string(&mut s);
        }
        let _ = self.0.wait();
        let last = s
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("null");
        serde_json::from_str(last).unwrap_or_else(|e| panic!("client summary ({e}): {last}"))
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn xyz(v: &Value) -> [f64; 3] {
    [
        v["x"].as_f64().unwrap_or(f64::NAN),
        v["y"].as_f64().unwrap_or(f64::NAN),
        v["z"].as_f64().unwrap_or(f64::NAN),
    ]
}

fn stamp_ns(v: &Value) -> u64 {
    v["sec"].as_u64().unwrap_or(0) * 1_000_000_000 + v["nsec"].as_u64().unwrap_or(0)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn a_foxglove_client_sees_the_follower_where_the_arena_has_it_and_the_cone_of_eq_28() {
    let up = Pipeline::up("fxlive");
    let url = format!("ws://127.0.0.1:{}", up.ports.view);
    let out = up.dir.join("client.jsonl");
    let client = Client::spawn(&url, "/tf,/scene,/log,/arena/truth", &out);
    let report = fly_one_landing(&up);
    println!("landed: t_land {} s", report["t_land_s"]);
    // the view counted the client's malformed messages and runs on
    let node = PerchNode::new("foxglove-test-stats", &up.ns).expect("node");
    let mut stats: Inlet<ProcessStats> = node.inlet(Topic::Stats("view")).expect("view stats");
    let s = perch_supervisor::wait_latest(&mut stats, Duration::from_secs(3)).expect("view stats");
    let summary = client.finish();
    let view_pid = up.pid("view");
    println!(
        "view stats: clients {:?} samples {:?} gaps {:?} sent {:?} client-rejected {:?}",
        s.counter("clients"),
        s.counter("samples"),
        s.counter("gaps"),
        s.counter("sent"),
        s.counter("client-rejected")
    );
    assert!(
        s.counter("client-rejected").unwrap_or(0) >= 3,
        "the malformed messages were counted: {:?}",
        s.counters()
    );
    assert!(
        view_pid.is_some(),
        "the view runs on after the malformed messages"
    );
    let errors = summary["status"]
        .as_array()
        .map_or(0, |a| a.iter().filter(|m| m["level"] == 2).count());
    assert!(
        errors >= 1,
        "the server answered the malformed messages: {summary}"
    );
    // the advertised well-known channels carry the official schema names, JSON + jsonschema
    let adv = summary["advertised"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/path/reference", "foxglove.PosesInFrame"),
        ("/log", "foxglove.Log"),
    ] {
        let c = adv
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {summary}"));
        assert_eq!(c["schemaName"], schema);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
    }
    assert!(
        adv.iter().any(|c| c["topic"] == "/mocap/frame"),
        "the perch channels beside"
    );

    let lines: Vec<Value> = std::fs::read_to_string(&out)
        .expect("the client's messages")
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    // the arena's truth: (publish time, follower position)
    let truth: Vec<(u64, [f64; 3])> = lines
        .iter()
        .filter(|l| l["topic"] == "/arena/truth")
        .filter_map(|l| {
            let p = &l["msg"]["bodies"][1]["position"];
            let p = [p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?];
            Some((l["msg"]["publish_ns"].as_u64()?, p))
        })
        .collect();
    // world -> target and world -> follower, by time stamp
    let mut tf: std::collections::BTreeMap<u64, ([f64; 3], [f64; 3])> = Default::default();
    let mut follower: Vec<(u64, [f64; 3])> = Vec::new();
    let mut truth_frames = 0;
    for l in lines.iter().filter(|l| l["topic"] == "/tf") {
        let ts = l["msg"]["transforms"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        let find = |c: &str| {
            ts.iter()
                .find(|t| t["child_frame_id"] == c && t["parent_frame_id"] == "world")
        };
        truth_frames += usize::from(find("truth/follower").is_some());
        if let (Some(t), Some(f)) = (find("target"), find("follower")) {
            let ns = stamp_ns(&f["timestamp"]);
            tf.insert(ns, (xyz(&t["translation"]), xyz(&f["translation"])));
            follower.push((ns, xyz(&f["translation"])));
        }
    }
    println!(
        "client: {} messages, {} truth samples, {} follower transforms, {truth_frames} truth frames",
        lines.len(),
        truth.len(),
        follower.len()
    );
    assert!(truth_frames > 100, "the arena's truth as its own frames");
    // each follower transform against the truth interpolated at its time stamp
    let mut err = Vec::new();
    for (ns, p) in &follower {
        let i = truth.partition_point(|(t, _)| t <= ns);
        if i == 0 || i >= truth.len() {
            continue;
        }
        let ((t0, a), (t1, b)) = (truth[i - 1], truth[i]);
        if t1 - t0 > 50_000_000 {
            continue;
        }
        let w = (*ns - t0) as f64 / (t1 - t0) as f64;
        let q = [0, 1, 2].map(|k| a[k] + w * (b[k] - a[k]));
        err.push(dist(*p, q));
    }
    assert!(
        err.len() > 500,
        "{} transforms matched to the truth",
        err.len()
    );
    let (p50, p99, max) = (
        quantile(&mut err, 0.5),
        quantile(&mut err, 0.99),
        quantile(&mut err, 1.0),
    );
    println!(
        "follower transform vs the arena's truth: p50 {:.4} m, p99 {:.4} m, max {:.4} m",
        p50, p99, max
    );
    // mocap noise is sub-millimetre; the capture-time estimate and the arena's latency model
    // move the comparison by millimetres at the vehicle's speed: a wrong frame or axis is metres
    assert!(p50 < 0.01 && p99 < 0.05, "p50 {p50} p99 {p99} m");

    // the cone of eq. 28 at the z_r of the frame the scene was drawn from
    let cfg = config(&up);
    let (m, q, c) = (
        num(&cfg, "safety", "cone_m"),
        num(&cfg, "safety", "cone_q"),
        num(&cfg, "safety", "contact_z_r_m"),
    );
    let floor = num(&cfg, "safety", "platform_half_m")
        - num(&cfg, "safety", "gear_half_m")
        - num(&cfg, "safety", "platform_margin_m");
    let mut checked = 0;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut worst: f64 = 0.0;
    let target_size = cfg["view"]["target_size_m"].clone();
    for l in lines.iter().filter(|l| l["topic"] == "/scene") {
        let es = l["msg"]["entities"].as_array().cloned().unwrap_or_default();
        let e = |id: &str| es.iter().find(|e| e["id"] == id).cloned();
        let now = e("cone/now").expect("the cone's disc at z_r");
        let ns = stamp_ns(&now["timestamp"]);
        let Some((t, f)) = tf.get(&ns) else { continue };
        let z_r = t[2] - f[2];
        let want = (m * (z_r - c) + q).max(floor);
        let got = now["cylinders"][0]["size"]["x"].as_f64().expect("size") / 2.0;
        worst = worst.max((got - want).abs());
        lo = lo.min(got);
        hi = hi.max(got);
        checked += 1;
        let cube = &e("target").expect("the carrier")["cubes"][0]["size"];
        assert_eq!(
            [cube["x"].clone(), cube["y"].clone(), cube["z"].clone()].map(|v| v.as_f64()),
            [0, 1, 2].map(|k| target_size[k].as_float()),
            "the carrier's box"
        );
    }
    println!("cone: {checked} scene updates checked, H_b {lo:.3} .. {hi:.3} m, worst |H_b - eq. 28| {worst:.2e} m");
    assert!(
        checked > 50,
        "{checked} scene updates matched to their frame"
    );
    assert!(worst < 1e-6, "H_b off eq. 28 by {worst} m");
    assert!(
        hi - lo > 0.4,
        "the cone closed during the landing: {lo} .. {hi} m"
    );
    let logs: Vec<String> = lines
        .iter()
        .filter(|l| l["topic"] == "/log")
        .filter_map(|l| l["msg"]["message"].as_str().map(str::to_string))
        .collect();
    assert!(
        logs.iter().any(|m| m.contains("-> landing")),
        "the landing's start in the log: {logs:?}"
    );
}

/// The recordings of a pipeline brought down, in order.
fn recordings_after_down(up: &mut Pipeline) -> Vec<PathBuf> {
    let (code, out) = up.perch(&["down"]);
    assert_eq!(code, 0, "down: {out}");
    assert_eq!(up.wait_exit(Duration::from_secs(20)), Some(0));
    let mut files: Vec<PathBuf> = std::fs::read_dir(up.dir.join("recordings"))
        .expect("recordings")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no recording");
    files
}

/// Runs the independent validator over `files`; its summary.
fn validate(up: &Pipeline, files: &[PathBuf]) -> Value {
    let schemas = official_schemas(&up.dir);
    let out = Command::new(python())
        .arg(root().join("tests/py/validate_recording.py"))
        .arg("--schemas")
        .arg(&schemas)
        .args(files)
        .output()
        .expect("the validator");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "validator failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap_or("null"))
        .unwrap_or_else(|e| panic!("validator summary ({e}): {stdout}"))
}

#[test]
fn a_process_warning_is_on_the_recordings_log_and_valid_under_the_official_schema() {
    let mut up = Pipeline::up("fxwarn");
    let node = PerchNode::new("foxglove-test-warn", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");
    let mut last = None;
    wait_until(Duration::from_secs(20), "phase idle", || {
        if let Some(s) = sp.latest() {
            last = Phase::try_from(s.phase).ok();
        }
        last == Some(Phase::Idle)
    });
    // connected before the warning (a publisher hands its history only when it next sends)
    let mut lines: Inlet<LogLine> = node
        .inlet(Topic::Log("guidance"))
        .expect("guidance log inlet");
    // nothing flies in idle: guidance refuses an abort, with a warning
    let (code, out) = up.perch(&["abort"]);
    assert_ne!(code, 0, "an abort in idle is refused by guidance: {out}");
    let line = perch_supervisor::wait_latest(&mut lines, Duration::from_secs(5))
        .expect("guidance published its warning");
    assert_eq!(line.level(), Ok(LogLevel::Warn), "{line:?}");
    assert!(line.message().contains("refused"), "{}", line.message());
    drop(lines);
    drop(sp);
    drop(node);
    let files = recordings_after_down(&mut up);
    let mut logs = Vec::new();
    let mut raw = Vec::new();
    for f in &files {
        let r = read_recording(f).unwrap_or_else(|e| panic!("{e}"));
        logs.extend(r.messages("/log").iter().map(|m| m.value.clone()));
        raw.extend(r.messages("/guidance/log").iter().map(|m| m.value.clone()));
    }
    let warning = logs
        .iter()
        .find(|l| l["name"] == "guidance" && l["level"] == 3)
        .unwrap_or_else(|| panic!("guidance's warning on /log: {logs:?}"));
    let message = warning["message"].as_str().unwrap_or("");
    assert!(
        message.contains("operator request refused: abort does nothing in phase idle"),
        "{warning}"
    );
    assert!(
        warning["file"].as_str().is_some_and(|f| f.ends_with(".rs"))
            && warning["line"].as_u64() > Some(0),
        "the warning's source location: {warning}"
    );
    assert!(
        raw.iter()
            .any(|l| l["process"] == "guidance" && l["level"] == 3),
        "the perch channel /guidance/log: {raw:?}"
    );
    let r = validate(&up, &files);
    println!("{r}");
    assert_eq!(
        r["self_check"], true,
        "the validator rejects a broken message"
    );
    let t = &r["topics"]["/log"];
    assert_eq!(t["schema"], "foxglove.Log", "{r}");
    assert!(t["messages"].as_u64().unwrap_or(0) > 0, "/log: no messages");
    assert_eq!(t["invalid"], 0, "/log: {}", t["first_error"]);
}

/// The official schemas of `@foxglove/schemas` (installed by `./perch test` in tests/js), as
/// one JSON file written by node.
fn official_schemas(dir: &Path) -> PathBuf {
    let js = root().join("tests/js");
    assert!(
        js.join("node_modules/@foxglove/schemas").is_dir(),
        "@foxglove/schemas is missing: run `./perch test` (or `npm ci --prefix tests/js`)"
    );
    let out = dir.join("foxglove-schemas.json");
    let st = Command::new("node")
        .current_dir(&js)
        .arg(js.join("dump-schemas.js"))
        .arg(&out)
        .status()
        .expect("node");
    assert!(st.success(), "dump-schemas.js failed");
    out
}

#[test]
fn every_well_known_message_of_a_recording_is_valid_under_the_official_schemas() {
    let mut up = Pipeline::up("fxrec");
    fly_one_landing(&up);
    let (code, out) = up.perch(&["stop"]);
    assert_eq!(code, 0, "stop: {out}");
    let files = recordings_after_down(&mut up);
    let r = validate(&up, &files);
    println!("{r}");
    assert_eq!(
        r["self_check"], true,
        "the validator rejects a broken message"
    );
    assert_eq!(
        r["schema_mismatch"],
        serde_json::json!([]),
        "embedded schemas are the official ones"
    );
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/path/reference", "foxglove.PosesInFrame"),
        ("/path/follower", "foxglove.PosesInFrame"),
        ("/log", "foxglove.Log"),
    ] {
        let t = &r["topics"][topic];
        assert_eq!(t["schema"], schema, "{topic}: {r}");
        assert_eq!(t["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(t["message_encoding"], "json", "{topic}");
        assert!(
            t["messages"].as_u64().unwrap_or(0) > 0,
            "{topic}: no messages"
        );
        assert_eq!(t["invalid"], 0, "{topic}: {}", t["first_error"]);
    }
    let perch = r["perch_channels"].as_array().cloned().unwrap_or_default();
    assert!(
        perch.iter().any(|c| c == "/mocap/frame"),
        "the perch channels beside: {perch:?}"
    );
}
