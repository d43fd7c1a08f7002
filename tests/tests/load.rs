//! The pipeline under load: `perch bench --load cpu` (stress-ng's CPU hog on every core) and
//! `--load net` (a UDP flood on the loopback to an unrelated port), each in one run with the
//! bare baselines measured under the same load. The figures are printed (the jitter table
//! under load); only what must hold on any machine is asserted: the load really ran, nothing
//! died, both vehicles got their 50 Hz set-points and vision. `./perch test --long` (CI) runs
//! 20 s each instead of 5 s.

use perch_tests::{long, perch_bench};
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn the_pipeline_keeps_its_set_points_under_cpu_and_network_load() {
    let seconds = if long() { 20 } else { 5 };
    for load in ["cpu", "net"] {
        let r = perch_bench(seconds, &["--load", load]);
        let l = &r["load"];
        assert_eq!(l["kind"], load, "{l}");
        // the load ran and got its share: a hog on every core takes most of the machine, the
        // flood a good part of it in the kernel
        assert!(f(&l["cpu_percent"]) > 20.0, "the {load} load got {l}");
        assert!(
            f(&l["ops_per_s"]) > 100.0,
            "the {load} load did nothing: {l}"
        );
        assert_eq!(
            r["processes_died"],
            serde_json::json!([]),
            "a process died under {load} load"
        );
        // the baselines were measured under the same load
        assert!(r["bare_timer_lateness"]["count"].as_u64().unwrap_or(0) > 0);
        assert!(r["bare_hop_latency"]["count"].as_u64().unwrap_or(0) > 0);
        for v in r["vehicles"].as_array().into_iter().flatten() {
            let rate = f(&v["setpoint_rate_hz"]);
            assert!(
                (40.0..60.0).contains(&rate),
                "{load} load: vehicle {}: {rate:.1} Hz",
                v["vehicle"]
            );
            assert!(v["vision"].as_u64().unwrap_or(0) > 0);
        }
        assert!(r["frame_age_at_tick"]["count"].as_u64().unwrap_or(0) > 0);
    }
}
