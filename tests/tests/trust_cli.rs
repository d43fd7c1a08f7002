//! Operator commands that always reach safety: `perch abort` and `perch hold` while guidance
//! is down are latched by safety alone (and the CLI says so), and several commands waiting for
//! their acknowledgements at once do not make another fail (publisher limits). The whole
//! arena pipeline under `perch up`, guidance stopped with SIGTERM (restart = "never").

use perch_common::{Inlet, PerchNode};
use perch_ipc::{Setpoint, Topic};
use perch_tests::{bin, wait_until, Pipeline};
use std::process::Command;
use std::time::Duration;

fn perch(up: &Pipeline, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin("perch"))
        .args(["--ns", &up.ns, "--config"])
        .arg(&up.config)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch: {e}"));
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
    )
}

#[test]
fn abort_and_hold_with_guidance_down_are_latched_by_safety() {
    let up = Pipeline::up_with("gdown", |text| {
        let Ok(mut t) = text.parse::<toml::Table>() else {
            return;
        };
        if let Some(toml::Value::Array(procs)) = t.get_mut("process") {
            for p in procs.iter_mut() {
                if let toml::Value::Table(p) = p {
                    if p.get("name").and_then(|n| n.as_str()) == Some("guidance") {
                        p.insert("restart".into(), "never".into());
                    }
                }
            }
        }
        *text = toml::to_string(&t).unwrap_or_default();
    });
    let node = PerchNode::new("trust-cli-test", &up.ns).unwrap_or_else(|e| panic!("{e}"));
    let sp: Inlet<Setpoint> = node
        .inlet(Topic::Setpoint)
        .unwrap_or_else(|e| panic!("{e}"));
    wait_until(Duration::from_secs(20), "setpoints", || {
        sp.latest().is_some()
    });
    let pid = up
        .pid("guidance")
        .unwrap_or_else(|| panic!("no guidance\n{}", up.log()));
    // SAFETY: kill(2) with the pid of guidance, a process of this test's pipeline.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) };
    wait_until(Duration::from_secs(10), "guidance down", || {
        up.pid("guidance").is_none()
    });
    // six holds at once, each keeping its publisher until safety acknowledges it
    let handles: Vec<std::thread::JoinHandle<(i32, String, String)>> = (0..6)
        .map(|_| {
            let (ns, config) = (up.ns.clone(), up.config.clone());
            std::thread::spawn(move || {
                let out = Command::new(bin("perch"))
                    .args(["--ns", &ns, "--config"])
                    .arg(&config)
                    .arg("hold")
                    .output()
                    .unwrap_or_else(|e| panic!("{e}"));
                (
                    out.status.code().unwrap_or(-1),
                    String::from_utf8_lossy(&out.stdout).trim().to_string(),
                    String::from_utf8_lossy(&out.stderr).trim().to_string(),
                )
            })
        })
        .collect();
    for h in handles {
        let (code, out, err) = h
            .join()
            .unwrap_or_else(|_| panic!("a hold thread panicked"));
        println!("concurrent hold: exit {code}: {out}{err}");
        assert_eq!(code, 0, "{out}\n{err}\n{}", up.log());
        assert!(
            out.contains("guidance is down") && out.contains("holding for the operator"),
            "{out}"
        );
    }
    let (code, out, err) = perch(&up, &["abort"]);
    println!("abort with guidance down: exit {code}: {out}{err}");
    assert_eq!(code, 0, "{out}\n{err}\n{}", up.log());
    assert!(
        out.contains("latched by safety") && out.contains("abort latched"),
        "{out}"
    );
    // a land still needs guidance, and says so
    let (code, _, err) = perch(&up, &["start"]);
    assert_eq!(code, 1);
    assert!(err.contains("no guidance is publishing setpoints"), "{err}");
}
