//! Kill each process in turn with SIGKILL under `perch up`: it is restarted, the others run on,
//! and the setpoint stream at the vehicle ports goes on (held by safety or the link while
//! guidance or safety is down). Then swap guidance for one running the other law.

use perch_common::{now_ns, Inlet, PerchNode};
use perch_ipc::{Law, Setpoint, Topic};
use perch_tests::{wait_until, Pipeline, SetpointTap};
use std::time::Duration;

#[test]
fn sigkill_each_process_then_swap_guidance() {
    let up = Pipeline::up_natnet_sim("kill");
    let taps: Vec<SetpointTap> = up
        .ports
        .vehicles
        .iter()
        .map(|p| SetpointTap::bind(*p))
        .collect();
    wait_until(Duration::from_secs(10), "setpoints at the follower", || {
        taps[1].times().len() > 20
    });
    println!(
        "{:<10} {:>12} {:>14} {:>14}",
        "killed", "restart_ms", "gap_target_ms", "gap_follower_ms"
    );
    let mut gaps = Vec::new();
    for name in ["mocap", "guidance", "safety", "link"] {
        let pid = up.pid(name).unwrap_or_else(|| panic!("{name} not running"));
        let t_kill = now_ns();
        // SAFETY: kill(2) on a pid perch up reported; it reaps it, so the pid is its child's
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        wait_until(
            Duration::from_secs(15),
            &format!("{name} restarted"),
            || up.pid(name).is_some_and(|p| p != pid),
        );
        let restarted = now_ns();
        // the stream must be flowing again at 50 Hz for a while after the restart
        wait_until(
            Duration::from_secs(10),
            &format!("stream resumed after killing {name}"),
            || {
                let now = now_ns();
                now > restarted + 1_500_000_000
                    && taps.iter().all(|t| t.count(now - 500_000_000, now) >= 20)
            },
        );
        let end = now_ns();
        let g: Vec<f64> = taps
            .iter()
            .map(|t| t.largest_gap(t_kill, end) as f64 / 1e6)
            .collect();
        println!(
            "{name:<10} {:>12.1} {:>14.1} {:>14.1}",
            (restarted - t_kill) as f64 / 1e6,
            g[0],
            g[1]
        );
        gaps.push((name, g));
    }
    for (name, g) in &gaps {
        // guidance, safety and mocap: safety or the link hold, so the stream barely stalls;
        // the link itself: nothing can send while it is down, so the gap is its restart time
        let bound = if *name == "link" { 5_000.0 } else { 100.0 };
        for (i, gap) in g.iter().enumerate() {
            assert!(
                *gap < bound,
                "killing {name}: a {gap:.1} ms setpoint gap at vehicle {i} (bound {bound} ms)"
            );
        }
    }

    // swap guidance for one running bang-bang: the stream goes on and the law changes
    let node = PerchNode::new("test-swap", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("inlet");
    let other = up.variant("bang-bang.toml", |t| {
        t.replace("law = \"bang-zero-bang\"", "law = \"bang-bang\"")
    });
    let t_swap = now_ns();
    let guidance = perch_tests::bin("perch-guidance");
    let (code, out) = up.perch(&[
        "swap",
        "guidance",
        "--",
        guidance.to_str().unwrap_or_default(),
        "--config",
        other.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code, 0, "swap failed: {out}");
    wait_until(
        Duration::from_secs(10),
        "setpoints from the bang-bang guidance",
        || sp.latest().is_some_and(|s| s.law == Law::BangBang as u8),
    );
    std::thread::sleep(Duration::from_millis(1000));
    let end = now_ns();
    let g: Vec<f64> = taps
        .iter()
        .map(|t| t.largest_gap(t_swap, end) as f64 / 1e6)
        .collect();
    println!(
        "swap guidance -> bang-bang: largest setpoint gap target {:.1} ms, follower {:.1} ms",
        g[0], g[1]
    );
    for gap in g {
        assert!(
            gap < 100.0,
            "swapping guidance stalled the stream for {gap:.1} ms"
        );
    }
    let status = up.status();
    let g = status["processes"]
        .as_array()
        .and_then(|a| a.iter().find(|p| p["name"] == "guidance"))
        .cloned()
        .unwrap_or_default();
    assert!(g["restarts"].as_u64().unwrap_or(0) >= 2, "{g}");
}
