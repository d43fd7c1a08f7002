//! The operator's commands as an operator types them: `perch start|hold|resume|abort|stop`
//! against the whole pipeline under `perch up` in the simulated arena. Each must come back
//! only once guidance and safety have both acknowledged the request (the `operator_ack` of
//! their setpoints and verdicts), say what each made of it, and exit 0; a request guidance
//! refuses, or one nobody answers, must say so and exit 1. The link acknowledges too, in its
//! vehicle status, for a start and a stop (it starts and ends the flights).

use perch_common::{Inlet, PerchNode};
use perch_ipc::{Phase, Setpoint, Topic};
use perch_tests::{bin, unique_ns, wait_until, Pipeline};
use std::process::Command;
use std::time::{Duration, Instant};

/// The phase of guidance's newest setpoint.
fn phase(sp: &Inlet<Setpoint>, last: &mut Option<Phase>) -> Option<Phase> {
    if let Some(s) = sp.latest() {
        *last = Phase::try_from(s.phase).ok();
    }
    *last
}

/// Runs `perch --ns NS --config CFG ARGS...`: (exit code, stdout, stderr, seconds taken).
fn perch(up: &Pipeline, args: &[&str]) -> (i32, String, String, f64) {
    perch_in(&up.ns, &up.config, args)
}

fn perch_in(ns: &str, config: &std::path::Path, args: &[&str]) -> (i32, String, String, f64) {
    let t = Instant::now();
    let out = Command::new(bin("perch"))
        .args(["--ns", ns, "--config"])
        .arg(config)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run perch: {e}"));
    let r = (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
        t.elapsed().as_secs_f64(),
    );
    println!(
        "perch {:<7} -> {} in {:.2} s: {}{}",
        args.join(" "),
        r.0,
        r.3,
        r.1,
        r.2
    );
    r
}

#[test]
fn operator_commands_return_once_guidance_and_safety_acknowledge() {
    // waiting for the operator, as `perch demo` flies (no autostart)
    let up = Pipeline::up_with("opcli", |t| {
        *t = t.replace("autostart = true", "autostart = false");
    });
    let node = PerchNode::new("operator-cli-test", &up.ns).expect("node");
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint).expect("setpoint inlet");
    let mut last = None;

    // guidance refuses an abort with nothing flying: the command says so, exit 1
    let (code, _, err, _) = perch(&up, &["abort"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("refused by guidance in phase `idle`"), "{err}");

    // start: accepted by both (a start also clears safety's abort latch)
    let (code, out, err, _) = perch(&up, &["start"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("start: accepted by guidance (phase idle -> "),
        "{out}"
    );
    assert!(out.contains("; safety: "), "{out}");
    // and the link took it up at once: both flights leave idle (streaming, or asking for
    // OFFBOARD when approved setpoints have flowed long enough already)
    let link = out.split("; link: ").nth(1).unwrap_or_default().to_string();
    assert!(
        link.starts_with("target ") && !link.contains("idle") && !link.contains("done"),
        "{out}"
    );
    // the vehicles arm and take off (the link's offboard protocol), then guidance positions
    wait_until(
        Duration::from_secs(30),
        "phase positioning or ready",
        || {
            matches!(
                phase(&sp, &mut last),
                Some(Phase::Positioning | Phase::Ready)
            )
        },
    );

    // a second start while flying: refused, and said
    let (code, _, err, _) = perch(&up, &["start"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("start: refused by guidance in phase `"),
        "{err}"
    );
    assert!(!err.contains("phase `idle`"), "{err}");

    // hold, resume: safety's verdict shows each before the command returns
    let (code, out, err, _) = perch(&up, &["hold"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("hold: accepted by guidance")
            && out.ends_with("safety: hold, holding for the operator"),
        "{out}"
    );
    let (code, out, err, _) = perch(&up, &["resume"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("resume: accepted by guidance") && out.ends_with(", no operator hold"),
        "{out}"
    );

    // abort while flying: guidance climbs away, safety latches it
    let (code, out, err, _) = perch(&up, &["abort"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("-> abort); safety: abort, abort latched"),
        "{out}"
    );

    // stop: back to idle
    let (code, out, err, _) = perch(&up, &["stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("-> idle)"), "{out}");
    assert!(out.contains("; link: target "), "{out}");
    assert!(
        !out.contains("link: target flying"),
        "the link stops the flights: {out}"
    );

    // nobody there: no guidance in this namespace, said at once
    let (code, _, err, secs) = perch_in(&unique_ns("opnone"), &up.config, &["hold"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("no guidance is publishing setpoints"), "{err}");
    assert!(secs < 10.0, "{secs} s");
}
