//! The main job as processes: `perch demo` flies the simulated landing end to end and reports
//! each law. The fast run flies the jerk-limited law; `./perch test --long` (CI) flies all three.

use perch_tests::{bin, long, root};
use serde_json::Value;
use std::process::Command;

#[test]
fn demo_lands_on_the_platform_with_every_law() {
    let law = if long() { "all" } else { "jerk-limited" };
    let out_dir = std::env::temp_dir().join(format!("perch-demo-test-{}", std::process::id()));
    let out = demo(&["--law", law], &out_dir);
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
    succeeded(&out, &out_dir);
    // all: bang-bang and bang-zero-bang without and with feed-forward, then jerk-limited
    let expect = if law == "all" { 5 } else { 1 };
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
        // generous: the target is 30 ms (printed above), a shared VM can stall
        let gap = r["max_setpoint_gap_ms"].as_f64().unwrap_or(f64::NAN);
        assert!(
            gap < 100.0,
            "a {gap} ms gap between approved setpoints during the landing: {r}"
        );
    }
    // the recordings, plots and reports it left: each plot a valid PNG of the expected size, and
    // the report computed from the recording alone equal to the demo's own
    for r in &reports {
        let rec = r["recording"]
            .as_str()
            .unwrap_or_else(|| panic!("no recording in {r}"));
        let plots = std::path::PathBuf::from(
            r["plots"]
                .as_str()
                .unwrap_or_else(|| panic!("no plots in {r}")),
        );
        for name in [
            "cone.png",
            "reference.png",
            "relative.png",
            "absolute.png",
            "track.png",
        ] {
            let png = std::fs::read(plots.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name} is not a PNG");
            let w = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
            let h = u32::from_be_bytes([png[20], png[21], png[22], png[23]]);
            assert!(
                w >= 800 && h >= 400 && png.len() > 20_000,
                "{name}: {w}x{h}, {} bytes",
                png.len()
            );
        }
        let out = Command::new(bin("perch"))
            .args(["report", rec, "--json"])
            .output()
            .expect("perch report");
        let from_file: Value =
            serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("perch report: {e}"));
        for k in [
            "law",
            "z0_m",
            "t_land_s",
            "touchdown_speed_mps",
            "touchdown_speed_mocap_mps",
            "max_h_tf_m",
            "holds",
            "aborts",
            "landed",
        ] {
            assert_eq!(
                from_file[k], r[k],
                "report from {rec} differs in {k}: {from_file} vs {r}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out_dir);
}

/// `perch demo ARGS --json --log-level warn --out OUT` on the repository's launch file.
fn demo(args: &[&str], out_dir: &std::path::Path) -> std::process::Output {
    Command::new(bin("perch"))
        .arg("demo")
        .args(args)
        .args(["--json", "--log-level", "warn", "--out"])
        .arg(out_dir)
        .arg("--config")
        .arg(root().join("pipeline.toml"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch demo: {e}"))
}

/// Panics with the demo's stderr and its pipeline log's tail unless it succeeded.
fn succeeded(out: &std::process::Output, out_dir: &std::path::Path) {
    let log = std::fs::read_to_string(out_dir.join("up.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "perch demo failed ({}):\n{}\nlog tail:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        tail(&log, 40)
    );
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The processes land the follower on a carrier flying its line at 1 m/s
/// (`perch demo --carrier-path line --carrier-speed 1.0`): landed, no abort, on the platform
/// (the gear within the platform's tolerance), and the recording shows the carrier moving
/// under the follower while it landed.
#[test]
fn demo_lands_on_a_carrier_flying_a_line() {
    let out_dir = std::env::temp_dir().join(format!("perch-demo-line-{}", std::process::id()));
    let out = demo(
        &[
            "--law",
            "jerk-limited",
            "--carrier-path",
            "line",
            "--carrier-speed",
            "1.0",
        ],
        &out_dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    succeeded(&out, &out_dir);
    let r: Value = String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or_else(|| panic!("no report:\n{stderr}"));
    println!("{r}");
    assert_eq!(r["landed"], true, "{r}");
    assert_eq!(r["aborts"], 0, "{r}");
    let h = r["max_h_tf_m"].as_f64().unwrap_or(f64::NAN);
    assert!(
        h < 0.17,
        "H_tf up to {h} m: off the platform's tolerance: {r}"
    );
    // the carrier moved: its north position over the landing's frames spans metres
    let rec = perch_mcap::read_recording(r["recording"].as_str().expect("a recording"))
        .expect("the recording reads");
    let north: Vec<f64> = rec
        .messages("/mocap/frame")
        .iter()
        .filter_map(|m| {
            m.value
                .pointer("/bodies/0/position/0")
                .and_then(Value::as_f64)
        })
        .collect();
    let span = north.iter().cloned().fold(f64::MIN, f64::max)
        - north.iter().cloned().fold(f64::MAX, f64::min);
    assert!(span > 2.0, "the carrier moved {span} m north-south");
    let _ = std::fs::remove_dir_all(&out_dir);
}
