//! One of each per namespace: a second `perch-guidance` is refused at start with the holder's
//! pid (the namespace lock), and a second publisher of a pipeline stream fails with an error
//! that says why (the contract's one-publisher QoS), so nothing can mix setpoints in.

use perch_common::PerchNode;
use perch_ipc::{ProcessStats, Setpoint, Topic};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_perch-guidance");

struct Killed(std::process::Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_second_guidance_and_a_second_setpoint_publisher_are_refused() {
    let ns = format!("og{}", std::process::id());
    let path = std::env::temp_dir().join(format!("perch-guidance-{ns}.toml"));
    std::fs::write(
        &path,
        format!("[pipeline]\nnamespace = \"{ns}\"\n\n[guidance]\nlaw = \"bang-bang\"\nrt = {{ timer_slack_ns = 1 }}\n"),
    )
    .unwrap();
    let node = PerchNode::new("one-of-each-test", &ns).unwrap();
    let stats_in = node
        .inlet::<ProcessStats>(Topic::Stats("guidance"))
        .unwrap();
    let mut first = Killed(
        Command::new(BIN)
            .arg("--config")
            .arg(&path)
            .env("PERCH_NS", &ns)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // running: its stats come
    let deadline = Instant::now() + Duration::from_secs(20);
    while stats_in.latest().is_none() {
        assert!(Instant::now() < deadline, "guidance published no stats");
        assert!(matches!(first.0.try_wait(), Ok(None)), "guidance exited");
        stats_in.wait_event(Duration::from_millis(100));
    }
    let out = Command::new(BIN)
        .arg("--config")
        .arg(&path)
        .env("PERCH_NS", &ns)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    println!("second guidance: exit {:?}: {err}", out.status.code());
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("another `guidance` already runs")
            && err.contains(&format!("pid {}", first.0.id())),
        "{err}"
    );
    // a same-namespace publisher of setpoints (not the guidance binary): refused by the QoS
    let e = node
        .outlet::<Setpoint>(Topic::Setpoint)
        .expect_err("a second setpoint publisher");
    println!("second setpoint publisher: {e}");
    assert!(
        e.to_string().contains("one publisher per pipeline stream"),
        "{e}"
    );
    assert!(
        matches!(first.0.try_wait(), Ok(None)),
        "the first guidance runs on"
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_nan_or_negative_press_rate_and_a_cpu_beyond_the_set_are_config_errors() {
    use perch_common::PipelineFile;
    use perch_guidance::GuidanceConfig;
    for (extra, key) in [
        (
            "[guidance.touchdown]\npress_rate_mps = nan\n",
            "press_rate_mps",
        ),
        (
            "[guidance.touchdown]\npress_rate_mps = -0.1\n",
            "press_rate_mps",
        ),
        ("rt = { cpu = 5000 }\n", "rt.cpu"),
    ] {
        let (head, tail) = if extra.starts_with('[') {
            ("", extra)
        } else {
            (extra, "")
        };
        let text = format!("[guidance]\nlaw = \"bang-bang\"\n{head}{tail}");
        let f = PipelineFile::parse("/x/p.toml".into(), &text).expect("toml");
        let e = GuidanceConfig::from_file(&f).expect_err(extra).to_string();
        println!("{extra:?}: {e}");
        assert!(e.contains(key), "{extra}: {e}");
    }
}
