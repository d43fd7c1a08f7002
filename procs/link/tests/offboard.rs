//! The built `perch-link` against two fake PX4s (tests/py/fake_px4.py, on pymavlink) that enforce
//! PX4's offboard rules: the whole protocol, stream -> OFFBOARD -> arm -> flying, with retries
//! exercised by refusals and lost commands, the follower disarmed after touchdown, a vehicle
//! that leaves OFFBOARD reported and not taken back, a refusal after every retry, Stop landing,
//! TIMESYNC both ways and SET_MESSAGE_INTERVAL.
//!
//! Needs the Python venv with pymavlink: `PERCH_PYTHON`, else `<repo>/.venv/bin/python`.

#![allow(clippy::unwrap_used)]

use perch_common::{now_ns, Inlet, Outlet, PerchNode, PeriodicTimer};
use perch_ipc::{
    Command, FlightState, OperatorOp, OperatorRequest, Phase, ProcessStats, Topic, VehicleSetpoint,
    VehicleStatus, BODY_FOLLOWER, BODY_TARGET,
};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Command as Proc, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const OFFBOARD: u32 = 6 << 16;

mod common;
use common::{python, repo, unique, Reaped};

struct Px4 {
    proc: Reaped,
    port: u16,
    stdout: BufReader<ChildStdout>,
}

fn spawn_px4(py: &Path, args: &[&str]) -> Px4 {
    let mut child = Proc::new(py)
        .arg(repo().join("tests/py/fake_px4.py"))
        .args(args)
        .args(["--heartbeat-hz", "4", "--duration", "90"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn fake_px4.py");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    stdout.read_line(&mut line).expect("fake PX4's first line");
    let v: Value = serde_json::from_str(&line).expect("port line is JSON");
    Px4 {
        proc: Reaped(Some(child)),
        port: v["port"].as_u64().expect("port") as u16,
        stdout,
    }
}

impl Px4 {
    /// Stops the fake PX4 (its heartbeats stop) and returns its JSON summary.
    fn finish(mut self) -> Value {
        self.proc.signal(libc::SIGTERM);
        let mut rest = String::new();
        self.stdout.read_to_string(&mut rest).expect("output");
        let status = self.proc.wait_for(Duration::from_secs(10));
        assert!(status.is_some_and(|s| s.success()), "fake PX4: {status:?}");
        serde_json::from_str(rest.lines().last().expect("summary")).expect("summary JSON")
    }
}

fn write_config(dir: &Path, ports: [u16; 2], extra: &str) -> PathBuf {
    let mut text = format!(
        "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = 150\n\
         heartbeat_timeout_ms = 1000\n{extra}\n"
    );
    for (name, port, sysid) in [("target", ports[0], 1), ("follower", ports[1], 2)] {
        text.push_str(&format!(
            "\n[[link.vehicle]]\nname = \"{name}\"\nurl = \"udpout:127.0.0.1:{port}\"\nsystem_id = {sysid}\ncomponent_id = 1\n"
        ));
    }
    let path = dir.join(format!("{}.toml", unique("perch-offboard-")));
    std::fs::write(&path, text).expect("write config");
    path
}

fn spawn_link(config: &Path, ns: &str, log: &Path) -> Reaped {
    let log = std::fs::File::create(log).expect("log file");
    Reaped(Some(
        Proc::new(env!("CARGO_BIN_EXE_perch-link"))
            .arg("--config")
            .arg(config)
            .env("PERCH_NS", ns)
            .env("RUST_LOG", "info,perch_link=debug")
            .stderr(log)
            .spawn()
            .expect("spawn perch-link"),
    ))
}

/// Publishes approved commands at 50 Hz (both vehicles valid) from its own thread and node,
/// with the phase set from outside, until stopped.
struct Feeder {
    stop: Arc<AtomicBool>,
    phase: Arc<AtomicU8>,
    thread: Option<std::thread::JoinHandle<u64>>,
}

fn setpoint(z: f64) -> VehicleSetpoint {
    VehicleSetpoint {
        position: [0.0, 0.0, z],
        type_mask: 2552,
        valid: 1,
        ..Default::default()
    }
}

impl Feeder {
    fn start(ns: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let phase = Arc::new(AtomicU8::new(Phase::Positioning as u8));
        let (s, p, ns) = (stop.clone(), phase.clone(), ns.to_string());
        let thread = std::thread::spawn(move || {
            let node = PerchNode::new("offboardfeed", &ns).expect("node");
            let mut out: Outlet<Command> = node.outlet(Topic::Command).expect("command");
            let mut timer = PeriodicTimer::new(Duration::from_millis(20));
            let mut n = 0;
            while !s.load(Ordering::SeqCst) {
                let deadline = timer.wait().deadline_ns;
                let phase = p.load(Ordering::SeqCst);
                out.publish(|seq, now| Command {
                    seq,
                    setpoint_seq: seq,
                    origin_ns: deadline,
                    publish_ns: now,
                    vehicles: [setpoint(-1.5), setpoint(-3.0)],
                    phase,
                    ..Default::default()
                })
                .expect("publish command");
                n += 1;
            }
            n
        });
        Self {
            stop,
            phase,
            thread: Some(thread),
        }
    }
    fn set_phase(&self, p: Phase) {
        self.phase.store(p as u8, Ordering::SeqCst);
    }
    fn finish(mut self) -> u64 {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().unwrap().join().expect("feeder")
    }
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

struct Operator {
    out: Outlet<OperatorRequest>,
    id: u64,
}

impl Operator {
    fn request(&mut self, op: OperatorOp) {
        self.id += 1;
        let id = self.id;
        self.out
            .publish(|_, now| OperatorRequest {
                id,
                publish_ns: now,
                op: op as u8,
                ..Default::default()
            })
            .expect("publish operator request");
    }
}

fn flight(s: &VehicleStatus, i: usize) -> FlightState {
    FlightState::try_from(s.vehicles[i].flight).expect("a FlightState")
}

/// Watches the vehicle status, remembering every flight state each vehicle went through.
struct Watch {
    inlet: Inlet<VehicleStatus>,
    seen: [Vec<FlightState>; 2],
    last: Option<VehicleStatus>,
}

impl Watch {
    fn poll(&mut self) {
        while let Some(s) = self.inlet.next() {
            for i in [BODY_TARGET, BODY_FOLLOWER] {
                let f = flight(&s, i);
                if self.seen[i].last() != Some(&f) {
                    self.seen[i].push(f);
                }
            }
            self.last = Some(s);
        }
    }
    fn until(
        &mut self,
        what: &str,
        timeout: Duration,
        mut f: impl FnMut(&VehicleStatus) -> bool,
    ) -> VehicleStatus {
        let end = Instant::now() + timeout;
        loop {
            self.poll();
            if let Some(s) = self.last.filter(|s| f(s)) {
                return s;
            }
            assert!(
                Instant::now() < end,
                "timed out waiting for {what}; states seen: target {:?}, follower {:?}",
                self.seen[0],
                self.seen[1]
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

fn commands(px4: &Value, command: u64) -> Vec<Value> {
    px4["commands"]
        .as_array()
        .expect("commands")
        .iter()
        .filter(|c| c["command"] == command)
        .cloned()
        .collect()
}

fn t_ns(v: &Value) -> u64 {
    v["t"].as_u64().expect("t")
}

fn results(cmds: &[Value]) -> Vec<String> {
    cmds.iter()
        .map(|c| match &c["result"] {
            Value::String(s) => s.clone(),
            Value::Number(n) => match n.as_u64() {
                Some(0) => "accepted".into(),
                Some(1) => "temporarily-rejected".into(),
                Some(2) => "denied".into(),
                other => format!("{other:?}"),
            },
            other => format!("{other}"),
        })
        .collect()
}

fn confirmations(cmds: &[Value]) -> Vec<u64> {
    cmds.iter()
        .map(|c| c["confirmation"].as_u64().expect("confirmation"))
        .collect()
}

fn gaps_ms(cmds: &[Value]) -> Vec<f64> {
    cmds.windows(2)
        .map(|w| (t_ns(&w[1]) - t_ns(&w[0])) as f64 / 1e6)
        .collect()
}

struct Rig {
    target: Option<Px4>,
    follower: Option<Px4>,
    link: Reaped,
    log: PathBuf,
    config: PathBuf,
    node: PerchNode,
    ns: String,
}

fn rig(target_args: &[&str], follower_args: &[&str], extra: &str) -> Rig {
    let py = python();
    let dir = std::env::temp_dir();
    let target = spawn_px4(&py, &[&["--sysid", "1"], target_args].concat());
    let follower = spawn_px4(&py, &[&["--sysid", "2"], follower_args].concat());
    let ns = unique("to");
    let config = write_config(&dir, [target.port, follower.port], extra);
    let log = dir.join(format!("{ns}.log"));
    let node = PerchNode::new("offboardtest", &ns).expect("node");
    let link = spawn_link(&config, &ns, &log);
    Rig {
        target: Some(target),
        follower: Some(follower),
        link,
        log,
        config,
        node,
        ns,
    }
}

impl Rig {
    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
    fn stop_link(&mut self) -> String {
        self.link.signal(libc::SIGTERM);
        let status = self.link.wait_for(Duration::from_secs(5));
        let text = self.log_text();
        assert!(
            status.is_some_and(|s| s.success()),
            "perch-link stops cleanly: {status:?}\n{text}"
        );
        text
    }
    fn cleanup(&self) {
        let _ = std::fs::remove_file(&self.config);
        let _ = std::fs::remove_file(&self.log);
    }
}

#[test]
fn stream_offboard_arm_fly_touchdown_disarm_stop_lands() {
    // The target loses its first command; the follower loses two and refuses two OFFBOARDs.
    let mut r = rig(
        &["--drop-commands", "1", "--land-disarm-s", "1.0"],
        &["--drop-commands", "2", "--refuse-mode", "2"],
        "",
    );
    let mut watch = Watch {
        inlet: r.node.inlet(Topic::Vehicles).expect("vehicles"),
        seen: [Vec::new(), Vec::new()],
        last: None,
    };
    let stats_in: Inlet<ProcessStats> = r.node.inlet(Topic::Stats("link")).expect("stats");
    let mut op = Operator {
        out: r.node.outlet(Topic::Operator).expect("operator"),
        id: 0,
    };
    watch.until("both heartbeats", Duration::from_secs(10), |s| {
        s.vehicles.iter().all(|v| v.link_ok == 1)
    });
    // Start before any command: the link streams only what safety approved, so it waits.
    op.request(OperatorOp::Start);
    watch.until("Streaming", Duration::from_secs(3), |s| {
        flight(s, BODY_TARGET) == FlightState::Streaming
            && flight(s, BODY_FOLLOWER) == FlightState::Streaming
    });
    std::thread::sleep(Duration::from_millis(1500));
    watch.poll();
    let s = watch.last.unwrap();
    assert_eq!(
        (flight(&s, BODY_TARGET), flight(&s, BODY_FOLLOWER)),
        (FlightState::Streaming, FlightState::Streaming),
        "no commands, no stream: no OFFBOARD request"
    );
    let feeder = Feeder::start(&r.ns);
    let t_feed = now_ns();
    let flying = watch.until("both Flying", Duration::from_secs(20), |s| {
        flight(s, BODY_TARGET) == FlightState::Flying
            && flight(s, BODY_FOLLOWER) == FlightState::Flying
    });
    let t_flying = now_ns();
    println!(
        "both flying {:.2} s after the stream started; states seen: target {:?}, follower {:?}",
        (t_flying - t_feed) as f64 / 1e9,
        watch.seen[0],
        watch.seen[1]
    );
    for i in [BODY_TARGET, BODY_FOLLOWER] {
        let v = flying.vehicles[i];
        assert_eq!((v.armed, v.custom_mode), (1, OFFBOARD), "vehicle {i}");
        let want = [
            FlightState::Idle,
            FlightState::Streaming,
            FlightState::RequestingOffboard,
            FlightState::Arming,
            FlightState::Flying,
        ];
        // Arming can pass within one status period; every other state is seen, in order.
        let seen: Vec<_> = watch.seen[i]
            .iter()
            .copied()
            .filter(|f| *f != FlightState::Arming)
            .collect();
        let want: Vec<_> = want
            .iter()
            .copied()
            .filter(|f| *f != FlightState::Arming)
            .collect();
        assert_eq!(seen, want, "vehicle {i}: {:?}", watch.seen[i]);
    }
    // Touchdown: the follower is disarmed, the target flies on.
    feeder.set_phase(Phase::Touchdown);
    let done = watch.until("follower Done", Duration::from_secs(10), |s| {
        flight(s, BODY_FOLLOWER) == FlightState::Done
    });
    assert_eq!(done.vehicles[BODY_FOLLOWER].armed, 0);
    assert_eq!(flight(&done, BODY_TARGET), FlightState::Flying);
    assert!(watch.seen[BODY_FOLLOWER].contains(&FlightState::Disarming));
    // Stop: the target lands and PX4 disarms it.
    feeder.set_phase(Phase::Landed);
    op.request(OperatorOp::Stop);
    let landed = watch.until("target Done", Duration::from_secs(10), |s| {
        flight(s, BODY_TARGET) == FlightState::Done
    });
    assert_eq!(landed.vehicles[BODY_TARGET].armed, 0);
    assert_eq!(flight(&landed, BODY_FOLLOWER), FlightState::Done);
    let after = now_ns();
    let stats = {
        let end = Instant::now() + Duration::from_secs(3);
        loop {
            if let Some(s) = stats_in.latest().filter(|s| s.publish_ns > after) {
                break s;
            }
            assert!(Instant::now() < end, "stats");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let fed = feeder.finish();
    let log = r.stop_link();
    let tj = r.target.take().unwrap().finish();
    let fj = r.follower.take().unwrap().finish();

    // ---- what the fake PX4s saw ----
    for (name, px4, dropped, refused) in [("target", &tj, 1usize, 0usize), ("follower", &fj, 2, 2)]
    {
        let first_sp = px4["first_setpoint_ns"]
            .as_u64()
            .expect("setpoints arrived");
        let modes = commands(px4, 176);
        let arms: Vec<_> = commands(px4, 400)
            .into_iter()
            .filter(|c| c["param1"] == 1.0)
            .collect();
        println!(
            "{name}: OFFBOARD requests {:?} conf {:?} gaps {:?} ms; arm {:?} conf {:?}",
            results(&modes),
            confirmations(&modes),
            gaps_ms(&modes),
            results(&arms),
            confirmations(&arms)
        );
        // Streaming first: the first OFFBOARD request comes >= 1 s after the first setpoint.
        let lead = t_ns(&modes[0]) as i64 - first_sp as i64;
        assert!(
            lead >= 950_000_000,
            "{name}: OFFBOARD asked {:.3} s after the stream began",
            lead as f64 / 1e9
        );
        for c in &modes {
            assert_eq!(
                (c["param1"].as_f64(), c["param2"].as_f64()),
                (Some(1.0), Some(6.0))
            );
        }
        let mut want: Vec<String> = vec!["dropped".into(); dropped];
        want.extend(vec!["denied".to_string(); refused]);
        want.push("accepted".into());
        // the lost commands are the first flight commands, all OFFBOARD requests here
        assert_eq!(results(&modes)[..want.len()], want[..], "{name}");
        let conf = confirmations(&modes);
        assert_eq!(
            conf[..want.len()],
            (0..want.len() as u64).collect::<Vec<_>>()[..],
            "{name}: confirmation counts the retransmissions"
        );
        for g in gaps_ms(&modes[..want.len()]) {
            assert!((400.0..1500.0).contains(&g), "{name}: retry gap {g} ms");
        }
        assert_eq!(
            results(&arms).last().map(String::as_str),
            Some("accepted"),
            "{name}"
        );
        assert_eq!(confirmations(&arms)[0], 0);
        let intervals = &px4["intervals_us"];
        assert_eq!(
            intervals["245"], 200_000.0,
            "{name}: EXTENDED_SYS_STATE at 5 Hz"
        );
        let lp = intervals["32"]
            .as_f64()
            .expect("LOCAL_POSITION_NED interval");
        assert!(
            (lp - 33_333.0).abs() < 1.0,
            "{name}: LOCAL_POSITION_NED at 30 Hz: {lp}"
        );
        assert!(
            px4["timesync_rtts_ns"]["n"].as_u64().unwrap() >= 3,
            "{name}: the link answers TIMESYNC"
        );
        assert!(
            px4["timesync_answers_sent"].as_u64().unwrap() >= 3,
            "{name}: the link asks TIMESYNC"
        );
    }
    let f_disarm: Vec<_> = commands(&fj, 400)
        .into_iter()
        .filter(|c| c["param1"] == 0.0)
        .collect();
    assert_eq!(
        results(&f_disarm).last().map(String::as_str),
        Some("accepted")
    );
    assert!(
        commands(&fj, 21).is_empty(),
        "the disarmed follower is not landed"
    );
    assert!(
        commands(&tj, 400).iter().all(|c| c["param1"] == 1.0),
        "the target is landed, not disarmed"
    );
    let lands = commands(&tj, 21);
    assert_eq!(results(&lands).last().map(String::as_str), Some("accepted"));
    assert_eq!(tj["final"]["armed"], false);
    assert_eq!(fj["final"]["armed"], false);

    // ---- what the link reported ----
    let rtt = stats.find_loop("timesync-rtt").expect("timesync-rtt");
    println!(
        "timesync-rtt: n {} p50 {:.1} us p99 {:.1} us max {:.1} us; {fed} commands fed",
        rtt.count,
        rtt.p50_ns as f64 / 1e3,
        rtt.p99_ns as f64 / 1e3,
        rtt.max_ns as f64 / 1e3
    );
    assert!(rtt.count >= 6, "1 Hz per vehicle");
    assert!(
        rtt.p50_ns < 100_000_000,
        "loopback round trip {} ns",
        rtt.p50_ns
    );
    // The offset the link measured is the fake's clock start (its clock = ours - start).
    let offsets: Vec<f64> = log
        .lines()
        .filter(|l| l.contains("vehicle clock - ours = "))
        .filter_map(|l| {
            let rest = l.split("vehicle clock - ours = ").nth(1)?;
            rest.split(" ms").next()?.trim().parse().ok()
        })
        .collect();
    assert!(!offsets.is_empty(), "the offset is logged");
    let start_ms = |v: &Value| v["clock_start_ns"].as_u64().unwrap() as f64 / 1e6;
    let nearest = offsets
        .iter()
        .map(|o| (o + start_ms(&tj)).abs().min((o + start_ms(&fj)).abs()))
        .fold(f64::INFINITY, f64::min);
    println!("offsets logged {offsets:?} ms; off by {nearest:.3} ms from the fakes' clocks");
    assert!(
        nearest < 20.0,
        "offset within 20 ms of the truth: {nearest}"
    );
    assert!(
        log.contains("LOCAL_POSITION_NED"),
        "the vehicle's position is kept and logged"
    );
    assert!(log.contains("retry 1"), "retries are logged");
    r.cleanup();
}

#[test]
fn left_offboard_is_not_retaken_refusal_after_retries_and_loss_logged_once() {
    // The target refuses every OFFBOARD request; the follower's pilot switches to POSCTL 1.5 s
    // after OFFBOARD.
    let mut r = rig(
        &["--refuse-mode", "1000"],
        &["--leave-offboard-after", "1.5"],
        "command_retries = 3\ncommand_retry_ms = 300\nstream_before_offboard_ms = 600",
    );
    let mut watch = Watch {
        inlet: r.node.inlet(Topic::Vehicles).expect("vehicles"),
        seen: [Vec::new(), Vec::new()],
        last: None,
    };
    let mut op = Operator {
        out: r.node.outlet(Topic::Operator).expect("operator"),
        id: 0,
    };
    watch.until("both heartbeats", Duration::from_secs(10), |s| {
        s.vehicles.iter().all(|v| v.link_ok == 1)
    });
    let feeder = Feeder::start(&r.ns);
    op.request(OperatorOp::Start);
    watch.until("follower Flying", Duration::from_secs(15), |s| {
        flight(s, BODY_FOLLOWER) == FlightState::Flying
    });
    watch.until("target Refused", Duration::from_secs(15), |s| {
        flight(s, BODY_TARGET) == FlightState::Refused
    });
    watch.until("follower LeftOffboard", Duration::from_secs(10), |s| {
        flight(s, BODY_FOLLOWER) == FlightState::LeftOffboard
    });
    let left_at = now_ns();
    // Not taken back: it stays LeftOffboard for 2 s.
    std::thread::sleep(Duration::from_secs(2));
    watch.poll();
    let s = watch.last.unwrap();
    assert_eq!(flight(&s, BODY_FOLLOWER), FlightState::LeftOffboard);
    assert_eq!(s.vehicles[BODY_FOLLOWER].custom_mode, 3 << 16, "POSCTL");
    let second_start = now_ns();
    // A new Start may take it back (the stream has been flowing: OFFBOARD at once).
    op.request(OperatorOp::Start);
    watch.until("follower Flying again", Duration::from_secs(10), |s| {
        flight(s, BODY_FOLLOWER) == FlightState::Flying
    });
    // Heartbeat loss while flying: one error.
    let fj = r.follower.take().unwrap().finish();
    watch.until("follower lost", Duration::from_secs(5), |s| {
        s.vehicles[BODY_FOLLOWER].link_ok == 0
    });
    std::thread::sleep(Duration::from_millis(1500));
    feeder.finish();
    let log = r.stop_link();
    let tj = r.target.take().unwrap().finish();

    let t_modes = commands(&tj, 176);
    println!(
        "target OFFBOARD requests {:?} conf {:?}",
        results(&t_modes),
        confirmations(&t_modes)
    );
    // 1 + 3 retries per Start, two Starts.
    assert_eq!(t_modes.len(), 8, "{:?}", results(&t_modes));
    assert!(results(&t_modes).iter().all(|r| r == "denied"));
    assert_eq!(confirmations(&t_modes)[..4], [0, 1, 2, 3]);
    assert!(
        commands(&tj, 400).is_empty(),
        "a refused vehicle is not armed"
    );
    assert!(
        log.contains("refused after 4 sends: last COMMAND_ACK MAV_RESULT_DENIED"),
        "the refusal is logged with the result"
    );

    let f_modes = commands(&fj, 176);
    let left_event = fj["events"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["what"] == "pilot switched to POSCTL")
        .map(t_ns)
        .expect("the fake left OFFBOARD");
    let retaken: Vec<_> = f_modes
        .iter()
        .filter(|c| t_ns(c) > left_event && t_ns(c) < second_start)
        .collect();
    assert!(
        retaken.is_empty(),
        "no OFFBOARD request between the pilot's switch and the new Start: {retaken:?}"
    );
    assert!(
        f_modes.iter().any(|c| t_ns(c) > second_start),
        "the new Start asked OFFBOARD again"
    );
    assert!(left_at > left_event);
    let lost: Vec<_> = log
        .lines()
        .filter(|l| l.contains("vehicle LOST while"))
        .collect();
    println!("{lost:?}");
    assert_eq!(lost.len(), 1, "the loss is logged once");
    assert!(lost[0].contains("ERROR") && lost[0].contains("flying"));
    assert!(log.contains("left OFFBOARD on its own"));
    r.cleanup();
}
