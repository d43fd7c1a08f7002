//! `perch bench --bridge`: the bench with perch-bridge beside the pipeline and a Zenoh client
//! in the bench as the remote host; its report says how late the set-points and frames reach
//! that host and how many never do.

use perch_tests::perch_bench;

#[test]
fn bench_with_the_bridge_reports_the_remote_hosts_latency_and_missed_setpoints() {
    let r = perch_bench(5, &["--bridge"]);
    let b = &r["bridge"];
    println!("bridge: {b}");
    assert!(b.is_object(), "no bridge in the report: {r}");
    let sp = &b["setpoint_to_remote"];
    let n = sp["count"].as_u64().unwrap_or(0);
    // guidance publishes 50 set-points a second: most of 5 s of them reached the remote host
    assert!(n > 150, "{n} set-points reached the remote host: {b}");
    let received = b["setpoints_received"].as_u64().unwrap_or(0);
    assert_eq!(received, n, "{b}");
    let missed = b["setpoints_missed"].as_u64().expect("setpoints_missed");
    assert!(missed * 20 < received, "{missed} set-points missed: {b}");
    let us = |k: &str| sp[k].as_f64().unwrap_or(f64::NAN);
    // generous: the machine is shared; the figures are printed above
    assert!(us("p50_us") > 0.0 && us("p50_us") < 100_000.0, "{sp}");
    assert!(
        us("p50_us") <= us("p99_us") && us("p99_us") <= us("max_us"),
        "{sp}"
    );
    assert!(
        b["frame_to_remote"]["count"].as_u64().unwrap_or(0) > 300,
        "{b}"
    );
    assert!(
        b["bridge_queue_dropped"].is_u64(),
        "the bridge's own stats: {b}"
    );
}
