//! The latency and jitter test: `perch bench` in one run (the bare timer loop and the bare
//! iceoryx2 hop as the machine's baseline, then the pipeline), its table printed. Only generous
//! sanity bounds are asserted: this machine is shared, so tight wall-clock bounds would be noise.
//! `./perch test --long` (CI) runs it for 60 s instead of 10 s.

use perch_tests::{assert_motion, long, perch_bench};
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn bench_pipeline_against_the_bare_baseline() {
    let seconds = if long() { 60 } else { 10 };
    let r = perch_bench(seconds, &[]);

    assert_eq!(
        r["processes_died"],
        serde_json::json!([]),
        "a process died during the bench"
    );
    // the baseline was measured
    assert!(
        r["bare_timer_lateness"]["count"].as_u64().unwrap_or(0) as f64
            > 0.9 * 100.0 * seconds as f64
    );
    assert!(
        r["bare_hop_latency"]["count"].as_u64().unwrap_or(0) as f64 > 0.9 * 100.0 * seconds as f64
    );
    // and the baseline again after the pipeline, bracketing it
    assert!(
        r["bare_timer_lateness_after"]["count"]
            .as_u64()
            .unwrap_or(0) as f64
            > 0.9 * 100.0 * f(&r["bare_hop_after_seconds"]),
        "{}",
        r["bare_timer_lateness_after"]
    );
    assert!(f(&r["ratios"]["wake_p99_over_bare_after"]) >= 0.0);
    assert!(
        r["bare_hop_latency_after"]["count"].as_u64().unwrap_or(0) as f64
            > 0.9 * 100.0 * f(&r["bare_hop_after_seconds"]),
        "{}",
        r["bare_hop_latency_after"]
    );
    assert!(f(&r["ratios"]["hop_p50_after_over_before"]) > 0.0);
    // 50 Hz setpoints to both vehicles, no gap over 100 ms
    for v in r["vehicles"].as_array().into_iter().flatten() {
        let rate = f(&v["setpoint_rate_hz"]);
        assert!(
            (45.0..55.0).contains(&rate),
            "vehicle {}: {rate:.1} Hz",
            v["vehicle"]
        );
        let max_ms = f(&v["interval"]["max_us"]) / 1e3;
        assert!(
            max_ms < 100.0,
            "vehicle {}: a setpoint gap of {max_ms:.1} ms",
            v["vehicle"]
        );
        assert!(
            v["vision"].as_u64().unwrap_or(0) > 0,
            "no vision at vehicle {}",
            v["vehicle"]
        );
        assert!(v["heartbeats"].as_u64().unwrap_or(0) as f64 >= 0.8 * seconds as f64);
    }
    // the processes' figures cover the measured window, not the warm-up: each window lasts the
    // run plus at most the stats period, and guidance's 100 Hz wake-ups fit in it
    let windows = &r["figures_window_s"];
    for p in ["mocap", "guidance", "safety", "link"] {
        let w = f(&windows[p]);
        assert!(
            (seconds as f64 - 0.1..seconds as f64 + 2.6).contains(&w),
            "{p}'s figures cover {w} s of a {seconds} s run"
        );
    }
    let wakes = r["guidance_wake_lateness"]["count"].as_u64().unwrap_or(0) as f64;
    let w = f(&windows["guidance"]);
    assert!(
        (0.9 * 100.0 * w..=100.0 * w + 5.0).contains(&wakes),
        "{wakes} guidance wake-ups in a window of {w} s: the warm-up was counted, or ticks lost"
    );
    // generous sanity bounds relative to what a 2-core VM does (figures: see the table)
    let wake = &r["guidance_wake_lateness"];
    assert!(
        f(&wake["p50_us"]) < 2_000.0,
        "guidance wakes {} us late at p50",
        wake["p50_us"]
    );
    assert!(f(&wake["p50_us"]) < 20.0 * f(&r["bare_timer_lateness"]["p50_us"]).max(50.0));
    let sp = &r["setpoint_latency"];
    assert!(
        f(&sp["p50_us"]) < 5_000.0,
        "setpoint latency p50 {} us",
        sp["p50_us"]
    );
    assert!(f(&r["vision_latency"]["p50_us"]) < 5_000.0);
    // mocap's hop, datagram received -> frame published: one per frame, a sane p50
    let mh = &r["mocap_hop"];
    assert!(
        mh["count"].as_u64().unwrap_or(0) as f64 > 50.0 * seconds as f64,
        "{mh}"
    );
    assert!(
        f(&mh["p50_us"]) < 5_000.0,
        "mocap hop p50 {} us",
        mh["p50_us"]
    );
    // from the NatNet datagram at mocap to the MAVLink datagrams at the vehicles: every
    // set-point and vision datagram paired with its frame, the ratio to the bare hop printed
    assert_motion(&r, "motion_to_setpoint");
    assert_motion(&r, "motion_to_vision");
    let m = &r["motion_to_setpoint"];
    let matched = m["count"].as_u64().unwrap_or(0) + m["missed"].as_u64().unwrap_or(0);
    assert!(
        matched as f64 > 0.8 * 2.0 * 50.0 * seconds as f64,
        "{matched} set-points of both vehicles accounted for in {seconds} s: {m}"
    );
    println!(
        "motion_to_setpoint p50 / bare hop p50: {:.2}",
        f(&r["ratios"]["motion_to_setpoint_p50_over_hop"])
    );
    for c in r["cpu"].as_array().into_iter().flatten() {
        let pct = f(&c["cpu_percent"]);
        assert!(
            pct < 25.0,
            "{} uses {pct:.1}% of a core: spinning?",
            c["process"]
        );
    }
}
