//! Operator commands that always reach safety: `perch abort` and `perch hold` while guidance
//! is down are latched by safety alone (and the CLI says so), and several commands waiting for
//! their acknowledgements at once do not make another fail (publisher limits). The whole
//! arena pipeline under `perch up`, guidance stopped with SIGTERM (restart = "never"). With
//! guidance up, a request stamped in the future or in the past by its publisher is refused by
//! the receivers' clocks, and six holds and resumes at once all get their acknowledgements.

use perch_common::{now_ns, Inlet, PerchNode};
use perch_ipc::{OperatorOp, OperatorRequest, ProcessStats, SafetyState, Setpoint, Topic, Verdict};
use perch_tests::{bin, wait_until, Pipeline};
use std::process::Command;
use std::time::Duration;

fn perch(up: &Pipeline, args: &[&str]) -> (i32, String, String) {
    perch_in(&up.ns, &up.config, args)
}

/// `perch --ns NS --config CONFIG ARGS...`: exit code, stdout and stderr (trimmed); callable from
/// a thread of its own (no `Pipeline` borrowed).
fn perch_in(ns: &str, config: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin("perch"))
        .args(["--ns", ns, "--config"])
        .arg(config)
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
            std::thread::spawn(move || perch_in(&ns, &config, &["hold"]))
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
    // the abort's way to safety's verdict: the request as published (its own stamp) and the
    // first verdict that shows the abort latched, both CLOCK_MONOTONIC
    let requests: Inlet<OperatorRequest> = node
        .inlet_buffered(Topic::Operator, 16)
        .unwrap_or_else(|e| panic!("{e}"));
    let verdicts: Inlet<Verdict> = node
        .inlet_buffered(Topic::Verdict, 256)
        .unwrap_or_else(|e| panic!("{e}"));
    while verdicts.next().is_some() {}
    // read while the command runs: a sample whose publisher is gone is not delivered
    let mut child = Command::new(bin("perch"))
        .args(["--ns", &up.ns, "--config"])
        .arg(&up.config)
        .arg("abort")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run perch: {e}"));
    let (mut seen_requests, mut seen_verdicts) = (Vec::new(), Vec::new());
    loop {
        seen_requests.extend(std::iter::from_fn(|| requests.next()));
        seen_verdicts.extend(std::iter::from_fn(|| verdicts.next()));
        if child.try_wait().ok().flatten().is_some() {
            break;
        }
        // read without sleeping: the command exits as soon as safety acknowledges, and its
        // request is gone with it
        std::thread::yield_now();
    }
    seen_verdicts.extend(std::iter::from_fn(|| verdicts.next()));
    let out = child.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
    let (code, out, err) = (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
    );
    println!("abort with guidance down: exit {code}: {out}{err}");
    assert_eq!(code, 0, "{out}\n{err}\n{}", up.log());
    assert!(
        out.contains("latched by safety") && out.contains("abort latched"),
        "{out}"
    );
    // the abort latched, acknowledged by safety's verdict (the ack carries the request's id)
    let latched = seen_verdicts
        .iter()
        .find(|v| v.state == SafetyState::Abort as u8 && v.operator_ack != 0)
        .copied()
        .unwrap_or_else(|| panic!("no verdict latched the abort\n{}", up.log()));
    // the figure, when the request's sample was read before the command exited with it (on a
    // loaded machine it may not be: then no figure this run, the latching above still holds)
    match seen_requests
        .into_iter()
        .rev()
        .find(|r| r.op == OperatorOp::Abort as u8)
    {
        Some(abort) => {
            assert_eq!(latched.operator_ack, perch_ipc::ack(abort.id));
            let latency_ns = latched.publish_ns.saturating_sub(abort.publish_ns);
            println!(
                "abort with guidance down: request published -> safety's verdict Abort: {:.2} ms",
                latency_ns as f64 / 1e6
            );
            // a sanity bound only (a shared 2-core machine): the figure is the one to read
            assert!(
                latched.publish_ns >= abort.publish_ns && latency_ns < 1_000_000_000,
                "abort latched {latency_ns} ns after its request"
            );
        }
        None => println!(
            "abort with guidance down: the request's sample was gone before it was read; no \
             latency figure this run"
        ),
    }
    // a land still needs guidance, and says so
    let (code, _, err) = perch(&up, &["start"]);
    assert_eq!(code, 1);
    assert!(err.contains("no guidance is publishing setpoints"), "{err}");
}

/// A process's stats as they come (1 Hz), the newest kept.
struct Stats {
    inlet: Inlet<ProcessStats>,
    last: Option<ProcessStats>,
}

impl Stats {
    fn open(node: &PerchNode, process: &'static str) -> Stats {
        Stats {
            inlet: node
                .inlet(Topic::Stats(process))
                .unwrap_or_else(|e| panic!("{e}")),
            last: None,
        }
    }
    fn newest(&mut self) -> Option<ProcessStats> {
        if let Some(s) = self.inlet.latest() {
            self.last = Some(s);
        }
        self.last
    }
    /// The counter `name`, waiting up to `timeout` for `until` to hold (`u64::MAX`: none).
    fn counter_until(&mut self, name: &str, timeout: Duration, until: impl Fn(u64) -> bool) -> u64 {
        let end = std::time::Instant::now() + timeout;
        loop {
            let v = self.newest().and_then(|s| s.counter(name));
            if let Some(v) = v.filter(|v| until(*v)) {
                return v;
            }
            if std::time::Instant::now() >= end {
                return v.unwrap_or(u64::MAX);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

#[test]
fn requests_stamped_in_the_future_or_the_past_are_refused_and_concurrent_commands_all_acknowledged()
{
    let up = Pipeline::up("ageop");
    let node = PerchNode::new("trust-age-test", &up.ns).unwrap_or_else(|e| panic!("{e}"));
    let sp: Inlet<Setpoint> = node
        .inlet(Topic::Setpoint)
        .unwrap_or_else(|e| panic!("{e}"));
    let verdicts: Inlet<Verdict> = node
        .inlet_buffered(Topic::Verdict, 256)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut safety_stats = Stats::open(&node, "safety");
    let mut guidance_stats = Stats::open(&node, "guidance");
    wait_until(Duration::from_secs(20), "setpoints and stats", || {
        sp.latest().is_some()
            && safety_stats.newest().is_some()
            && guidance_stats.newest().is_some()
    });
    let safety_before = safety_stats.counter_until("operator-rejected", Duration::ZERO, |_| true);
    let guidance_before =
        guidance_stats.counter_until("requests-refused", Duration::ZERO, |_| true);
    assert_ne!(safety_before, u64::MAX, "safety counts operator-rejected");
    assert_ne!(
        guidance_before,
        u64::MAX,
        "guidance counts requests-refused"
    );
    // guidance skips, uncounted, what was stamped before it started (a late joiner's history
    // sample): let it be up longer than the stale stamp is old
    wait_until(Duration::from_secs(20), "guidance up for 6 s", || {
        guidance_stats
            .newest()
            .is_some_and(|s| now_ns().saturating_sub(s.started_ns) > 6_000_000_000)
    });
    while verdicts.next().is_some() {}
    // a same-user publisher lies about the time: an abort and a hold stamped an hour ahead
    // (they would pass any "not older than 2 s" check made with their own stamps), and an
    // abort and a hold 5 s old. Guidance takes a hold in any phase, safety an abort and a
    // hold: had any been believed, a verdict would show it.
    let mut forger = node
        .outlet::<OperatorRequest>(Topic::Operator)
        .unwrap_or_else(|e| panic!("{e}"));
    let forged = [
        (3_600_000_000_000i64, OperatorOp::Abort),
        (3_600_000_000_000, OperatorOp::Hold),
        (-5_000_000_000, OperatorOp::Abort),
        (-5_000_000_000, OperatorOp::Hold),
    ];
    for (i, (offset_ns, op)) in forged.into_iter().enumerate() {
        let stamp = now_ns().saturating_add_signed(offset_ns);
        forger
            .publish(|_, _| OperatorRequest {
                id: stamp + i as u64,
                publish_ns: stamp,
                op: op as u8,
                ..OperatorRequest::default()
            })
            .unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_millis(100));
    }
    let n = forged.len() as u64;
    // all are counted as refused by safety's and guidance's clocks (stats at 1 Hz) ...
    let safety_after =
        safety_stats.counter_until("operator-rejected", Duration::from_secs(5), |v| {
            v >= safety_before + n
        });
    let guidance_after =
        guidance_stats.counter_until("requests-refused", Duration::from_secs(5), |v| {
            v >= guidance_before + n
        });
    println!(
        "forged stamps (+1 h, -5 s): safety operator-rejected {safety_before} -> {safety_after}, \
         guidance requests-refused {guidance_before} -> {guidance_after}"
    );
    assert_eq!(safety_after, safety_before + n, "{}", up.log());
    assert_eq!(guidance_after, guidance_before + n, "{}", up.log());
    // ... and nothing was applied: no abort, no operator hold, no acknowledgement
    let mut seen = 0;
    while let Some(v) = verdicts.next() {
        seen += 1;
        assert_ne!(
            v.state,
            SafetyState::Abort as u8,
            "a forged abort was latched"
        );
        assert_eq!(
            v.reasons & perch_ipc::reason::OPERATOR_HOLD,
            0,
            "a forged hold was applied"
        );
        assert_eq!(v.operator_ack, 0, "safety acknowledged a forged request");
    }
    assert!(seen > 0, "no verdicts seen");
    let mut last = None;
    wait_until(Duration::from_secs(2), "a setpoint", || {
        last = sp.latest();
        last.is_some()
    });
    let last = last.unwrap_or_else(|| panic!("no setpoint"));
    assert_ne!(
        last.phase,
        perch_ipc::Phase::Abort as u8,
        "guidance aborted"
    );
    assert_eq!(
        last.operator_ack, 0,
        "guidance acknowledged a forged request"
    );

    // six operator commands at once with guidance up, each waiting for guidance's and safety's
    // acknowledgements with its own publisher
    let handles: Vec<std::thread::JoinHandle<(i32, String, String)>> = (0..6)
        .map(|i| {
            let (ns, config) = (up.ns.clone(), up.config.clone());
            let op = if i % 2 == 0 { "hold" } else { "resume" };
            std::thread::spawn(move || perch_in(&ns, &config, &[op]))
        })
        .collect();
    for h in handles {
        let (code, out, err) = h
            .join()
            .unwrap_or_else(|_| panic!("a command thread panicked"));
        println!("concurrent command with guidance up: exit {code}: {out}{err}");
        assert!(!err.contains("ExceedsMaxSupportedPublishers"), "{err}");
        assert_eq!(code, 0, "{out}\n{err}\n{}", up.log());
        assert!(
            out.contains("accepted by guidance") || out.contains("with a later request"),
            "{out}"
        );
    }
    // the last word is the operator's: a resume clears what the holds left
    let (code, out, err) = perch(&up, &["resume"]);
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("no operator hold"), "{out}");
}
