//! Many landing pairs on one station: `perch bench --pairs 2`, each pair its own pipeline
//! instance (namespace, UDP ports, NatNet sender, vehicle endpoints). Both pairs must report
//! their figures with samples; the table and the JSON are printed. No wall-clock bound beyond
//! generous sanity: the machine is shared.

use perch_tests::{assert_motion, long, perch_bench};
use serde_json::Value;

#[test]
fn two_pairs_report_each_their_own_figures() {
    let seconds = if long() { 10 } else { 5 };
    let r = perch_bench(seconds, &["--pairs", "2"]);
    assert_eq!(r["pairs"], 2, "{}", r["pairs"]);
    let pairs = r["pair_figures"].as_array().cloned().unwrap_or_default();
    assert_eq!(pairs.len(), 2);
    let mut namespaces: Vec<&str> = pairs
        .iter()
        .filter_map(|p| p["namespace"].as_str())
        .collect();
    namespaces.dedup();
    assert_eq!(namespaces.len(), 2, "each pair in its own namespace");
    for (k, p) in pairs.iter().enumerate() {
        assert_eq!(p["processes_died"], serde_json::json!([]), "pair {k}");
        for key in ["setpoint_latency", "frame_age_at_tick"] {
            assert!(
                p[key]["count"].as_u64().unwrap_or(0) > 0,
                "pair {k} has no {key}: {}",
                p[key]
            );
        }
        assert_motion(p, "motion_to_setpoint");
        assert_motion(p, "motion_to_vision");
        let vehicles = p["vehicles"].as_array().cloned().unwrap_or_default();
        assert_eq!(vehicles.len(), 2, "pair {k}");
        for v in &vehicles {
            assert!(v["setpoints"].as_u64().unwrap_or(0) > 0, "pair {k}: {v}");
            assert!(v["missed_setpoints"].as_u64().is_some());
        }
        assert!(
            p["cpu_percent_pair"].as_f64().unwrap_or(0.0) > 0.0,
            "pair {k}"
        );
    }
    let st = &r["station"];
    let cpu = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    assert!(cpu(&st["pipelines_cpu_percent"]) > 0.0, "{st}");
    assert!(cpu(&st["station_cpu_percent"]) >= 0.0, "{st}");
}
