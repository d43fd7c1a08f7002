//! The whole pipeline as processes, seen from the vehicles by an independent MAVLink decoder
//! (pymavlink): GCS heartbeat at 1 Hz, setpoints at 50 Hz addressed to each vehicle, vision
//! for each vehicle's own body, and every setpoint one that safety approved.

use perch_common::{Inlet, PerchNode};
use perch_ipc::{Command, Topic, VehicleStatus, BODY_FOLLOWER, BODY_TARGET};
use perch_tests::{Peer, Pipeline};
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn key(p: [f64; 3]) -> [u32; 3] {
    [
        (p[0] as f32).to_bits(),
        (p[1] as f32).to_bits(),
        (p[2] as f32).to_bits(),
    ]
}

#[test]
fn vehicles_see_heartbeats_setpoints_and_vision_and_only_approved_setpoints() {
    let up = Pipeline::up_natnet_sim("mav");
    let seconds = 6.0;
    // the approved commands, collected from the safety/command service while the peers listen
    let stop = Arc::new(AtomicBool::new(false));
    let (ns, s2) = (up.ns.clone(), stop.clone());
    let collector = std::thread::spawn(move || {
        let node = PerchNode::new("test-commands", &ns).expect("node");
        let inlet: Inlet<Command> = node.inlet_buffered(Topic::Command, 256).expect("inlet");
        let vehicles: Inlet<VehicleStatus> = node.inlet(Topic::Vehicles).expect("inlet");
        let mut approved = [HashSet::new(), HashSet::new()];
        let mut last_status = None;
        while !s2.load(Ordering::SeqCst) {
            inlet.wait_event(Duration::from_millis(20));
            while let Some(c) = inlet.next() {
                for i in [BODY_TARGET, BODY_FOLLOWER] {
                    if c.vehicles[i].valid != 0 {
                        approved[i].insert(key(c.vehicles[i].position));
                    }
                }
            }
            last_status = vehicles.latest().or(last_status);
        }
        (approved, last_status)
    });
    std::thread::sleep(Duration::from_millis(300));
    let target = Peer::spawn(up.ports.vehicles[0], 1, seconds, &["--armed"]);
    let follower = Peer::spawn(
        up.ports.vehicles[1],
        2,
        seconds,
        &["--armed", "--wrong-sysid", "7"],
    );
    let (t, f) = (target.finish(), follower.finish());
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::SeqCst);
    let (approved, status) = collector.join().expect("collector");

    for (i, (peer, sysid)) in [(&t, 1u64), (&f, 2u64)].into_iter().enumerate() {
        let counts = &peer["counts"];
        println!(
            "vehicle {sysid}: {} heartbeats, {} setpoints, {} vision; setpoint interval p50 {:.4} s max {:.4} s; heartbeat interval p50 {:.3} s",
            counts["HEARTBEAT"], counts["SET_POSITION_TARGET_LOCAL_NED"], counts["VISION_POSITION_ESTIMATE"],
            peer["setpoint_intervals"]["p50"].as_f64().unwrap_or(f64::NAN),
            peer["setpoint_intervals"]["max"].as_f64().unwrap_or(f64::NAN),
            peer["heartbeat_intervals"]["p50"].as_f64().unwrap_or(f64::NAN),
        );
        assert_eq!(
            peer["bad_data"], 0,
            "pymavlink could not decode some frames: {counts}"
        );
        assert_eq!(peer["frames_v1"], 0, "MAVLink 1 frames seen");
        // GCS heartbeat at 1 Hz
        let hb = counts["HEARTBEAT"].as_u64().unwrap_or(0);
        assert!((4..=8).contains(&hb), "{hb} heartbeats in {seconds} s");
        let hb_p50 = peer["heartbeat_intervals"]["p50"].as_f64().unwrap_or(0.0);
        assert!(
            (0.8..1.2).contains(&hb_p50),
            "heartbeat interval p50 {hb_p50}"
        );
        for h in peer["heartbeats"].as_array().into_iter().flatten() {
            assert_eq!(h["src_system"], 255);
            assert_eq!(h["type"], 6, "not MAV_TYPE_GCS");
        }
        // setpoints at 50 Hz, addressed to this vehicle, LOCAL_NED, explicit type mask
        let sps = peer["setpoints"].as_array().cloned().unwrap_or_default();
        let span = sps.last().and_then(|s| s["t"].as_f64()).unwrap_or(0.0)
            - sps.first().and_then(|s| s["t"].as_f64()).unwrap_or(0.0);
        let rate = (sps.len() as f64 - 1.0) / span.max(1e-9);
        assert!(
            (45.0..55.0).contains(&rate),
            "setpoint rate {rate:.1} Hz ({} in {span:.2} s)",
            sps.len()
        );
        assert_eq!(peer["seen"]["target_system"], serde_json::json!([sysid]));
        assert_eq!(
            peer["seen"]["coordinate_frame"],
            serde_json::json!([1]),
            "not MAV_FRAME_LOCAL_NED"
        );
        // position only (safety's holds), or with the carrier's acceleration feed-forward
        // against the follower's wake that its holds keep ([guidance.wake])
        let masks = peer["seen"]["type_mask"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        assert!(
            !masks.is_empty() && masks.iter().all(|m| m == 2552 || m == 2048),
            "type masks {masks:?}"
        );
        let max_iv = peer["setpoint_intervals"]["max"].as_f64().unwrap_or(1.0);
        // a sanity bound on a shared machine, well inside PX4's offboard loss (COM_OF_LOSS_T
        // 1 s); the intervals themselves are measured by `perch bench` and printed in CI
        println!("largest setpoint interval at the vehicle: {max_iv:.3} s");
        assert!(max_iv < 0.5, "a setpoint gap of {max_iv} s");
        // every setpoint is one safety approved
        let unapproved: Vec<_> = sps
            .iter()
            .filter(|s| {
                let p = [
                    s["x"].as_f64().unwrap_or(f64::NAN),
                    s["y"].as_f64().unwrap_or(f64::NAN),
                    s["z"].as_f64().unwrap_or(f64::NAN),
                ];
                !approved[i].contains(&key(p))
            })
            .collect();
        assert!(
            unapproved.is_empty(),
            "{} of {} setpoints were never approved, e.g. {}",
            unapproved.len(),
            sps.len(),
            unapproved[0]
        );
        // vision of the vehicle's own body, at the mocap rate
        let vis = counts["VISION_POSITION_ESTIMATE"].as_u64().unwrap_or(0);
        assert!(
            vis as f64 > 0.8 * 100.0 * (seconds - 1.0),
            "{vis} vision messages"
        );
    }
    // the vehicles' heartbeats came back as vehicle status; the wrong system id was rejected
    let status = status.expect("no vehicle status published");
    for (i, v) in status.vehicles.iter().enumerate() {
        assert!(
            v.heartbeats >= 3,
            "vehicle {i}: {} heartbeats seen by the link",
            v.heartbeats
        );
        assert_eq!(v.armed, 1, "vehicle {i} armed flag");
        assert_eq!(v.custom_mode, 6 << 16);
    }
    assert!(
        status.vehicles[BODY_FOLLOWER].rejected >= 3,
        "wrong sysid not rejected: {:?}",
        status.vehicles[1]
    );

    // the operator's view of the same pipeline: status and echo
    let st = up.status();
    let stats: Vec<&str> = st["stats"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| s["process"].as_str())
        .collect();
    for p in ["mocap", "guidance", "safety", "link"] {
        assert!(stats.contains(&p), "status lacks the stats of {p}: {st}");
    }
    let wake = st["stats"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|s| s["process"] == "guidance")
        .and_then(|g| {
            g["loops"]
                .as_array()
                .and_then(|l| l.iter().find(|l| l["name"] == "wake").cloned())
        });
    let wake = wake.expect("guidance wake figures");
    assert!(wake["count"].as_u64().unwrap_or(0) > 300, "{wake}");
    for k in ["p50_us", "p99_us", "p999_us", "max_us", "missed"] {
        assert!(!wake[k].is_null(), "{k} missing: {wake}");
    }
    assert!(st["safety"]["state"].is_string(), "{st}");
    assert_eq!(st["vehicles"].as_array().map(|v| v.len()), Some(2), "{st}");
    for topic in [
        "frame",
        "setpoint",
        "verdict",
        "command",
        "vehicles",
        "stats:link",
    ] {
        let (code, out) = up.perch(&["echo", topic, "--count", "2", "--json"]);
        assert_eq!(code, 0, "echo {topic}: {out}");
        let lines: Vec<serde_json::Value> = out
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect();
        assert_eq!(lines.len(), 2, "echo {topic} printed: {out}");
        assert!(
            lines.iter().all(|l| l.get("seq").is_some()),
            "echo {topic}: {out}"
        );
    }
    let (code, _) = up.perch(&["echo", "nonsense", "--count", "1"]);
    assert_ne!(code, 0, "an unknown topic must be refused");
    // the live view draws the same pipeline and exits by itself after eight refreshes (2 s: stats come at 1 Hz)
    let (code, out) = up.perch(&["top", "--frames", "8"]);
    assert_eq!(code, 0, "{out}");
    for want in ["guidance", "wake", "phase", "safety", "follower", "H_tf"] {
        assert!(out.contains(want), "perch top lacks `{want}`: {out}");
    }
    assert!(
        out.ends_with("\x1b[?25h"),
        "perch top did not restore the cursor"
    );
}
