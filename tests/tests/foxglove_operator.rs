//! The operator's actions from Foxglove: an independent client of the Foxglove WebSocket
//! protocol (`tests/py/foxglove_call.py`, on Python's `websockets`) calls the live view's
//! services (`[view] operator = true`) and flies a jerk-limited landing with them, under
//! `perch up` in the simulated arena; with the default launch file the view advertises no
//! service and refuses every call.

use perch_common::{Inlet, PerchNode};
use perch_ipc::{Law, Phase, ProcessStats, Setpoint, Topic};
use perch_tests::{python, root, wait_until, Pipeline};
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

/// Makes `calls` (service, JSON payload) in order on one connection to the view of `up`: one
/// result per call, then the summary (capabilities, advertised services).
fn call(up: &Pipeline, calls: &[(&str, &str)]) -> (Vec<Value>, Value) {
    let url = format!("ws://127.0.0.1:{}", up.ports.view);
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/py/foxglove_call.py"))
        .args(["--url", &url]);
    for (name, payload) in calls {
        cmd.arg("--call").arg(format!("{name}={payload}"));
    }
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run the Foxglove client: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the Foxglove client failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut lines: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let summary = lines.pop().unwrap_or(Value::Null);
    for (r, (name, payload)) in lines.iter().zip(calls) {
        println!("{name} {payload} -> {r}");
    }
    assert_eq!(lines.len(), calls.len(), "one answer per call: {stdout}");
    (lines, summary)
}

/// The message of a successful call.
fn taken(r: &Value) -> String {
    assert_eq!(r["ok"], true, "the call was taken: {r}");
    assert_eq!(r["encoding"], "json", "{r}");
    r["response"]["message"]
        .as_str()
        .unwrap_or_else(|| panic!("a message in the response: {r}"))
        .to_string()
}

/// The message of a refused call.
fn refused(r: &Value) -> String {
    assert_eq!(r["ok"], false, "the call was refused: {r}");
    r["message"].as_str().unwrap_or_default().to_string()
}

/// The view's stats, published after this call.
fn view_stats(node: &PerchNode) -> ProcessStats {
    let stats: Inlet<ProcessStats> = node.inlet(Topic::Stats("view")).expect("view stats");
    let now = perch_common::now_ns();
    let mut last = None;
    wait_until(Duration::from_secs(5), "view stats after the calls", || {
        last = stats.latest().filter(|s| s.publish_ns > now);
        last.is_some()
    });
    last.expect("view stats")
}

#[test]
fn foxglove_service_calls_start_a_flight_and_land_it_with_the_jerk_limited_law() {
    let up = Pipeline::up_with("fxop", |text| {
        let mut t: toml::Table = text.parse().expect("TOML");
        if let Some(toml::Value::Table(v)) = t.get_mut("view") {
            v.insert("operator".into(), true.into());
        }
        *text = toml::to_string(&t).expect("TOML");
    });
    let node = PerchNode::new("foxglove-operator-test", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node
        .inlet_buffered(Topic::Setpoint, 256)
        .expect("setpoints");
    let mut last: Option<Setpoint> = None;
    let mut seen = Vec::new();
    let mut phase = || {
        while let Some(s) = sp.next() {
            last = Some(s);
            if let Ok(p) = Phase::try_from(s.phase) {
                if seen.last() != Some(&(p, s.law)) {
                    seen.push((p, s.law));
                }
            }
        }
        (
            last.and_then(|s| Phase::try_from(s.phase).ok()),
            seen.clone(),
        )
    };
    wait_until(Duration::from_secs(20), "phase idle", || {
        phase().0 == Some(Phase::Idle)
    });

    // the services, as advertised: JSON with JSON schemas, the land's naming every law
    let (r, summary) = call(&up, &[("/perch/land", r#"{"law": "jerk-limited"}"#)]);
    let caps = summary["capabilities"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert!(caps.iter().any(|c| c == "services"), "{summary}");
    let names: Vec<&str> = summary["services"]
        .as_array()
        .map(|a| a.iter().filter_map(|s| s["name"].as_str()).collect())
        .unwrap_or_default();
    for name in [
        "/perch/start",
        "/perch/land",
        "/perch/hold",
        "/perch/resume",
        "/perch/abort",
        "/perch/stop",
    ] {
        assert!(names.contains(&name), "{name} advertised: {summary}");
    }
    let land = summary["services"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s["name"] == "/perch/land"))
        .cloned()
        .unwrap_or_default();
    assert_eq!(land["request"]["encoding"], "json", "{land}");
    assert_eq!(land["request"]["schemaEncoding"], "jsonschema", "{land}");
    let schema: Value =
        serde_json::from_str(land["request"]["schema"].as_str().unwrap_or("null")).expect("schema");
    assert_eq!(
        schema["properties"]["law"]["enum"],
        serde_json::json!(["bang-bang", "bang-zero-bang", "jerk-limited"])
    );
    // a landing from idle is refused with the CLI's reason
    let why = refused(&r[0]);
    assert!(
        why.contains("the vehicles are not ready (phase `idle`)"),
        "{why}"
    );

    // start: the CLI's line, acknowledged by guidance, safety and the link
    let (r, _) = call(&up, &[("/perch/start", "{}")]);
    let line = taken(&r[0]);
    assert!(
        line.starts_with("start: accepted by guidance (phase idle -> "),
        "{line}"
    );
    assert!(
        line.contains("; safety: ") && line.contains("; link: target "),
        "{line}"
    );
    wait_until(Duration::from_secs(90), "phase ready", || {
        phase().0 == Some(Phase::Ready)
    });

    // land with the jerk-limited law, then the bad requests on the same connection
    let (r, _) = call(
        &up,
        &[
            ("/perch/land", r#"{"law": "jerk-limited"}"#),
            ("/perch/land", r#"{"law": "fast"}"#),
            ("/perch/hold", "{not json"),
            ("/perch/land", r#"{"law": "bang-bang", "speed": 2}"#),
        ],
    );
    assert_eq!(taken(&r[0]), "land (jerk-limited): started");
    let why = refused(&r[1]);
    assert!(
        why.starts_with("bad request to /perch/land: unknown Law `fast`"),
        "{why}"
    );
    assert!(why.contains("jerk-limited"), "the laws it takes: {why}");
    assert!(
        refused(&r[2]).starts_with("bad request to /perch/hold: "),
        "{}",
        r[2]
    );
    assert!(refused(&r[3]).contains("unknown field `speed`"), "{}", r[3]);
    wait_until(Duration::from_secs(60), "touchdown", || {
        matches!(phase().0, Some(Phase::Touchdown | Phase::Landed))
    });
    let (_, seen) = phase();
    println!("phases: {seen:?}");
    assert!(
        seen.iter()
            .any(|&(p, law)| p == Phase::Landing && law == Law::JerkLimited as u8),
        "landed with the jerk-limited law: {seen:?}"
    );
    assert!(
        !seen.iter().any(|&(p, _)| p == Phase::Abort),
        "no abort: {seen:?}"
    );

    // the bad requests were counted, the calls too, and the view runs on
    let s = view_stats(&node);
    let counters: Vec<(&str, u64)> = s
        .counters()
        .iter()
        .map(|c| (c.name.as_str(), c.value))
        .collect();
    println!("view stats: {counters:?}");
    assert!(
        s.counter("client-rejected").unwrap_or(0) >= 3,
        "{:?}",
        s.counters()
    );
    assert_eq!(s.counter("operator-taken"), Some(2), "{:?}", s.counters());
    assert_eq!(s.counter("operator-refused"), Some(1), "{:?}", s.counters());
    assert!(up.pid("view").is_some(), "the view runs on");
    assert!(
        up.log()
            .contains("operator request from Foxglove: land (jerk-limited): started"),
        "the view's log says who landed"
    );
}

#[test]
fn without_operator_the_view_advertises_no_service_and_refuses_every_call() {
    let up = Pipeline::up("fxnoop");
    let node = PerchNode::new("foxglove-no-operator-test", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoints");
    wait_until(Duration::from_secs(20), "guidance publishes", || {
        sp.latest().is_some()
    });
    let (r, summary) = call(&up, &[("/perch/start", "{}"), ("/perch/abort", "{}")]);
    assert_eq!(summary["services"], serde_json::json!([]), "{summary}");
    let caps = summary["capabilities"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert!(!caps.iter().any(|c| c == "services"), "{summary}");
    for x in &r {
        assert_eq!(x["advertised"], false, "{x}");
        assert_eq!(refused(x), "Server does not support services", "{x}");
    }
    // nothing reached the pipeline
    std::thread::sleep(Duration::from_millis(500));
    let s = sp.latest().expect("a setpoint");
    assert_eq!(Phase::try_from(s.phase), Ok(Phase::Idle), "still idle");
    assert_eq!(s.operator_ack, 0, "guidance saw no request");
    let st = view_stats(&node);
    assert_eq!(st.counter("operator-calls"), Some(0), "{:?}", st.counters());
}
