//! The main job as processes: `perch demo` flies the simulated landing end to end and reports
//! each law. The fast run flies the jerk-limited law; `./perch test --long` (CI) flies all three.

use perch_tests::{bin, long, root};
use serde_json::Value;
use std::process::Command;

#[test]
fn demo_lands_on_the_platform_with_every_law() {
    let law = if long() { "all" } else { "jerk-limited" };
    let out_dir = std::env::temp_dir().join(format!("perch-demo-test-{}", std::process::id()));
    let out = Command::new(bin("perch"))
        .args([
            "demo",
            "--law",
            law,
            "--json",
            "--log-level",
            "warn",
            "--out",
        ])
        .arg(&out_dir)
        .arg("--config")
        .arg(root().join("pipeline.toml"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch demo: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!(
        "{}",
        stderr
            .lines()
            .filter(|l| l.starts_with("[demo]"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let reports: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    for r in &reports {
        println!("{r}");
    }
    let log = std::fs::read_to_string(out_dir.join("up.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "perch demo failed ({}):\n{stderr}\nlog tail:\n{}",
        out.status,
        tail(&log, 40)
    );
    let expect = if law == "all" { 3 } else { 1 };
    assert_eq!(reports.len(), expect, "one report per law");
    for r in &reports {
        assert_eq!(r["landed"], true, "{r}");
        assert_eq!(r["aborts"], 0, "{r}");
        let t = r["t_land_s"].as_f64().unwrap_or(f64::NAN);
        assert!(t > 0.5 && t < 30.0, "landing time {t} s: {r}");
        let z0 = r["z0_m"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (z0 - 1.5).abs() < 0.3,
            "z_r(t0) = {z0} m, the paper's start is 1.5 m: {r}"
        );
        let v = r["touchdown_speed_mps"].as_f64().unwrap_or(f64::NAN);
        assert!(
            v.is_finite() && v < 0.05 && v > -1.5,
            "touchdown speed {v} m/s: {r}"
        );
        assert!(r["setpoints_sent"].as_u64().unwrap_or(0) > 10, "{r}");
        // generous: the figure is 30 ms (printed above), a shared VM can stall
        let gap = r["max_setpoint_gap_ms"].as_f64().unwrap_or(f64::NAN);
        assert!(
            gap < 100.0,
            "a {gap} ms gap between approved setpoints during the landing: {r}"
        );
    }
    let _ = std::fs::remove_dir_all(&out_dir);
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}
