//! The README's live flow, exactly as a user types it, against the shipped pipeline.toml (only
//! its namespace and ports isolated): `perch up`, `perch start`, wait for phase `ready`,
//! `perch land --law jerk-limited --wait`, `perch stop`, `perch down`. The landing must land,
//! and `perch status` shows guidance's loop locked to the frames.

use perch_common::{Inlet, PerchNode};
use perch_ipc::{Phase, Setpoint, Topic};
use perch_tests::{assert_jerk_limited_landing, wait_until, Pipeline};
use std::time::Duration;

#[test]
fn the_readme_live_flow_lands_with_the_shipped_launch_file() {
    let mut up = Pipeline::up("live");
    let node = PerchNode::new("live-flow-test", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");
    let mut last = None;
    let mut phase = || {
        if let Some(s) = sp.latest() {
            last = Phase::try_from(s.phase).ok();
        }
        last
    };
    // with the shipped file guidance waits for the operator: idle, nothing armed
    wait_until(Duration::from_secs(10), "phase idle", || {
        phase() == Some(Phase::Idle)
    });
    let (code, out) = up.perch(&["start"]);
    println!("perch start -> {code}: {out}");
    assert_eq!(code, 0, "start: {out}\n{}", up.log());
    wait_until(Duration::from_secs(90), "phase ready", || {
        phase() == Some(Phase::Ready)
    });
    // guidance's loop locked to the arena's frames, as `perch status` says (text and JSON);
    // on a host that stalls the lock comes and goes, so the wait is long
    let mut status = String::new();
    wait_until(
        Duration::from_secs(60),
        "perch status: frame lock locked",
        || {
            let (code, out) = up.perch(&["status", "--json"]);
            let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap_or_default();
            status = out;
            code == 0 && v["frame_lock"]["state"] == "locked"
        },
    );
    println!("perch status --json: {status}");
    let (code, out) = up.perch(&["status"]);
    assert_eq!(code, 0, "status: {out}");
    let line = out
        .lines()
        .find(|l| l.contains("frame lock"))
        .unwrap_or_else(|| panic!("no frame-lock line in perch status:\n{out}"));
    println!("perch status: {line}");
    assert!(
        ["locked", "locking", "free-running"]
            .iter()
            .any(|s| line.contains(&format!("frame lock {s} "))),
        "{line}"
    );
    let (code, out) = up.perch(&["land", "--law", "jerk-limited", "--wait", "--json"]);
    println!("perch land -> {code}: {out}");
    assert_eq!(code, 0, "land: {out}\n{}", up.log());
    let (t, v, _) = assert_jerk_limited_landing(&out);
    println!("live flow: t_l - t_0 = {t:.2} s, |dz_r(t_l)| = {v:.3} m/s");
    let (code, out) = up.perch(&["stop"]);
    assert_eq!(code, 0, "stop: {out}");
    let (code, out) = up.perch(&["down"]);
    assert_eq!(code, 0, "down: {out}");
    assert_eq!(
        up.wait_exit(Duration::from_secs(20)),
        Some(0),
        "perch up exits 0"
    );
}
