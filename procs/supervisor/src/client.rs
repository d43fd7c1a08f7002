//! The commands that talk to a running pipeline: status, echo, swap, restart, down.

use perch_common::{alive_nodes, now_ns, Inlet, PerchNode};
use perch_ipc::*;
pub use perch_operator::wait_latest;
use serde_json::{json, Value};
use std::fmt::Debug;
use std::time::Duration;

/// Talking to the pipeline failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The iceoryx2 node could not be created.
    #[error("{0}")]
    Node(#[from] perch_common::NodeError),
    /// A service could not be opened.
    #[error("{0}")]
    Open(#[from] OpenError),
    /// A request could not be published.
    #[error("{0}")]
    Publish(#[from] perch_common::PublishError),
    /// A recording could not be read.
    #[error("{0}")]
    Recording(#[from] perch_mcap::ReadError),
    /// No `perch up` answered.
    #[error(
        "no `perch up` is running in namespace `{0}` (nothing published its status within {1:?})"
    )]
    NoSupervisor(String, Duration),
    /// The supervisor refused a request.
    #[error("perch up refused the request: {0}")]
    Refused(String),
    /// A bad argument.
    #[error("{0}")]
    Usage(String),
    /// A command across hosts (`--remote`) failed.
    #[error("{0}")]
    Remote(String),
}

impl From<perch_operator::OperatorError> for ClientError {
    /// A request the pipeline did not take is refused, with why.
    fn from(e: perch_operator::OperatorError) -> Self {
        use perch_operator::OperatorError as E;
        match e {
            E::Node(e) => e.into(),
            E::Open(e) => e.into(),
            E::Publish(e) => e.into(),
            E::NotTaken(why) => ClientError::Refused(why),
        }
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn loop_json(l: &LoopFigures) -> Value {
    json!({
        "name": l.name.as_str(), "period_us": us(l.period_ns), "count": l.count, "missed": l.missed,
        "p50_us": us(l.p50_ns), "p99_us": us(l.p99_ns), "p999_us": us(l.p999_ns), "max_us": us(l.max_ns),
    })
}

/// The JSON of one process's stats, with its CPU use over its life.
pub fn stats_json(s: &ProcessStats) -> Value {
    let life = s.publish_ns.saturating_sub(s.started_ns).max(1);
    json!({
        "process": s.process.as_str(), "pid": s.pid, "seq": s.seq,
        "cpu_percent": 100.0 * s.cpu_ns as f64 / life as f64,
        "loops": s.loops().iter().map(loop_json).collect::<Vec<_>>(),
        "counters": s.counters().iter().map(|c| (c.name.as_str().to_string(), json!(c.value))).collect::<serde_json::Map<_, _>>(),
    })
}

/// The frame lock of guidance's stats (`[guidance.frame_lock]`: its `frame-lock`,
/// `frame-lock-error-us` and `frames-late` counters), `None` from a guidance without one.
fn frame_lock(s: &ProcessStats) -> Option<(&'static str, u64, u64)> {
    let state = match s.counter("frame-lock")? {
        2 => "locked",
        1 => "locking",
        _ => "free-running",
    };
    Some((
        state,
        s.counter("frame-lock-error-us").unwrap_or(0),
        s.counter("frames-late").unwrap_or(0),
    ))
}

/// [`frame_lock`] as JSON: `{state, phase_error_us, late_frames}` (nulls without one).
pub fn frame_lock_json(s: &ProcessStats) -> Value {
    let l = frame_lock(s);
    json!({"state": l.map(|l| l.0), "phase_error_us": l.map(|l| l.1), "late_frames": l.map(|l| l.2)})
}

/// A [`frame_lock_json`] as the line `perch top` and `perch status` print, `None` without one.
pub fn frame_lock_line(j: &Value) -> Option<String> {
    Some(format!(
        "frame lock {}  phase error {} us  late frames {}",
        j["state"].as_str()?,
        j["phase_error_us"],
        j["late_frames"]
    ))
}

fn verdict_json(v: &Verdict) -> Value {
    let state = SafetyState::try_from(v.state)
        .map(|s| s.as_str())
        .unwrap_or("?");
    json!({
        "seq": v.seq, "state": state, "reasons": reason::names(v.reasons),
        "h_tf_m": v.h_tf, "h_b_m": v.h_b, "z_r_m": v.z_r,
        "frame_age_ms": if v.frame_age_ns == u64::MAX { Value::Null } else { json!(v.frame_age_ns as f64 / 1e6) },
        "setpoint_age_ms": if v.setpoint_age_ns == u64::MAX { Value::Null } else { json!(v.setpoint_age_ns as f64 / 1e6) },
    })
}

fn vehicles_json(v: &VehicleStatus, now: u64) -> Value {
    let names = ["target", "follower"];
    Value::Array(
        v.vehicles
            .iter()
            .zip(names)
            .map(|(s, n)| {
                json!({
                    "vehicle": n, "system_id": s.system_id, "armed": s.armed != 0, "custom_mode": s.custom_mode,
                    "landed_state": s.landed_state, "link_ok": s.link_ok != 0, "link_hold": s.link_hold != 0,
                    "heartbeat_age_ms": if s.last_heartbeat_ns == 0 { Value::Null } else { json!(now.saturating_sub(s.last_heartbeat_ns) as f64 / 1e6) },
                    "heartbeats": s.heartbeats, "setpoints_sent": s.setpoints_sent, "vision_sent": s.vision_sent, "rejected": s.rejected,
                })
            })
            .collect(),
    )
}

/// What `perch status` read from the pipeline (its own services, or a bridge's keys).
#[derive(Debug, Clone, Default)]
pub struct StatusSamples {
    /// The supervisor's newest status.
    pub supervisor: Option<SupervisorStatus>,
    /// The newest stats of each process heard from.
    pub stats: Vec<ProcessStats>,
    /// Safety's newest verdict.
    pub verdict: Option<Verdict>,
    /// The link's newest vehicle status.
    pub vehicles: Option<VehicleStatus>,
    /// Guidance's newest setpoint.
    pub setpoint: Option<Setpoint>,
}

/// The JSON of `perch status` from what was read; `now` is the pipeline host's
/// CLOCK_MONOTONIC (ages and uptimes are differences on it), `node_alive` whether a process's
/// iceoryx2 node is alive (None: not known from here).
pub fn status_json(
    ns: &str,
    seen: &StatusSamples,
    now: u64,
    node_alive: impl Fn(&str) -> Option<bool>,
) -> Value {
    let procs: Vec<Value> = seen
        .supervisor
        .map(|s| {
            s.processes()
                .iter()
                .map(|p| {
                    json!({
                        "name": p.name.as_str(), "pid": p.pid, "running": p.running != 0, "failed": p.failed != 0, "restarts": p.restarts,
                        "last_exit": p.last_exit, "node_alive": node_alive(p.name.as_str()),
                        "uptime_s": if p.running != 0 { json!(now.saturating_sub(p.started_ns) as f64 / 1e9) } else { Value::Null },
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    let guidance = seen.stats.iter().find(|s| s.process.as_str() == "guidance");
    let phase = seen
        .setpoint
        .map(|s| Phase::try_from(s.phase).map(|p| p.as_str()).unwrap_or("?"));
    let law = seen
        .setpoint
        .map(|s| Law::try_from(s.law).map(|p| p.as_str()).unwrap_or("?"));
    json!({
        "namespace": ns,
        "supervisor": seen.supervisor.map(|s| json!({"pid": s.pid})),
        "processes": procs,
        "stats": seen.stats.iter().map(stats_json).collect::<Vec<_>>(),
        "phase": phase, "law": law,
        "frame_lock": guidance.map(frame_lock_json),
        "safety": seen.verdict.as_ref().map(verdict_json),
        "vehicles": seen.vehicles.as_ref().map(|v| vehicles_json(v, now)),
    })
}

/// `perch status`: every process, its loops, the safety state and the vehicles.
pub fn status(ns: &str, as_json: bool) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("status-{}", std::process::id()), ns)?;
    let mut sup: Inlet<SupervisorStatus> = node.inlet(Topic::SupervisorStatus)?;
    let timeout = Duration::from_millis(1500);
    let sup_status = wait_latest(&mut sup, timeout);
    // wait for the stats only of the pipeline processes that `perch up` says are running
    let running: Vec<String> = sup_status
        .map(|s| {
            s.processes()
                .iter()
                .filter(|p| p.running != 0)
                .map(|p| p.name.as_str().to_string())
                .collect()
        })
        .unwrap_or_default();
    let mut stats = Vec::new();
    for p in STATS_PROCESSES
        .iter()
        .filter(|p| running.iter().any(|r| r == *p))
    {
        let i: Inlet<ProcessStats> = node.inlet(Topic::Stats(p))?;
        let first = i.latest();
        stats.push((i, first));
    }
    let vi: Inlet<Verdict> = node.inlet(Topic::Verdict)?;
    let ve: Inlet<VehicleStatus> = node.inlet(Topic::Vehicles)?;
    let se: Inlet<Setpoint> = node.inlet(Topic::Setpoint)?;
    // stats come at 1 Hz: give the rest one more period to arrive
    let until = now_ns() + 1_100_000_000;
    let (mut verdict, mut vehicles, mut setpoint) = (vi.latest(), ve.latest(), se.latest());
    while now_ns() < until
        && (stats.iter().any(|s| s.1.is_none()) || verdict.is_none() || vehicles.is_none())
    {
        std::thread::sleep(Duration::from_millis(50));
        verdict = vi.latest().or(verdict);
        vehicles = ve.latest().or(vehicles);
        setpoint = se.latest().or(setpoint);
        for (i, s) in stats.iter_mut() {
            *s = i.latest().or(*s);
        }
    }
    let nodes = alive_nodes();
    let prefix = format!("perch-{ns}-");
    let node_alive = |name: &str| Some(nodes.iter().any(|(n, _)| n == &format!("{prefix}{name}")));
    let seen = StatusSamples {
        supervisor: sup_status,
        stats: stats.iter().filter_map(|(_, s)| *s).collect(),
        verdict,
        vehicles,
        setpoint,
    };
    let out = status_json(ns, &seen, now_ns(), node_alive);
    if as_json {
        println!("{out}");
    } else {
        print_status(&out);
    }
    if sup_status.is_none() {
        eprintln!("{}", ClientError::NoSupervisor(ns.into(), timeout));
        return Ok(3);
    }
    Ok(0)
}

/// Prints a [`status_json`] as the tables of `perch status`.
pub fn print_status(v: &Value) {
    println!("namespace {}", v["namespace"].as_str().unwrap_or("?"));
    println!(
        "{:<12} {:>8} {:>8} {:>8} {:>6} {:>9}",
        "process", "pid", "running", "restarts", "node", "uptime_s"
    );
    for p in v["processes"].as_array().into_iter().flatten() {
        println!(
            "{:<12} {:>8} {:>8} {:>8} {:>6} {:>9}",
            p["name"].as_str().unwrap_or("?"),
            p["pid"],
            p["running"],
            p["restarts"],
            if p["node_alive"].as_bool() == Some(true) {
                "alive"
            } else {
                "-"
            },
            p["uptime_s"]
                .as_f64()
                .map_or("-".into(), |u| format!("{u:.1}")),
        );
    }
    println!(
        "{:<10} {:<18} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9} {:>6}",
        "process", "loop", "count", "missed", "p50_us", "p99_us", "p99.9_us", "max_us", "cpu%"
    );
    for s in v["stats"].as_array().into_iter().flatten() {
        for l in s["loops"].as_array().into_iter().flatten() {
            println!(
                "{:<10} {:<18} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>6.2}",
                s["process"].as_str().unwrap_or("?"),
                l["name"].as_str().unwrap_or("?"),
                l["count"],
                l["missed"],
                l["p50_us"].as_f64().unwrap_or(0.0),
                l["p99_us"].as_f64().unwrap_or(0.0),
                l["p999_us"].as_f64().unwrap_or(0.0),
                l["max_us"].as_f64().unwrap_or(0.0),
                s["cpu_percent"].as_f64().unwrap_or(0.0),
            );
        }
    }
    if let Some(l) = frame_lock_line(&v["frame_lock"]) {
        println!("{l}");
    }
    println!("phase {} law {}", v["phase"], v["law"]);
    match v["safety"].as_object() {
        Some(s) => println!(
            "safety {} reasons {} H_tf {} H_b {}",
            s["state"], s["reasons"], s["h_tf_m"], s["h_b_m"]
        ),
        None => println!("safety: no verdict"),
    }
    for veh in v["vehicles"].as_array().into_iter().flatten() {
        println!(
            "vehicle {} sysid {} armed {} mode {} landed {} link_ok {} heartbeat_age_ms {}",
            veh["vehicle"],
            veh["system_id"],
            veh["armed"],
            veh["custom_mode"],
            veh["landed_state"],
            veh["link_ok"],
            veh["heartbeat_age_ms"]
        );
    }
}

/// The topics `perch echo` knows.
pub const ECHO_TOPICS: &[&str] = &[
    "frame",
    "setpoint",
    "verdict",
    "command",
    "vehicles",
    "operator",
    "supervisor",
    "stats:mocap",
    "stats:guidance",
    "stats:safety",
    "stats:link",
    "stats:recorder",
    "stats:view",
    "stats:bridge",
    "log:arena",
    "log:mocap",
    "log:guidance",
    "log:safety",
    "log:link",
    "log:recorder",
    "log:view",
];

/// Processes beside the pipeline's four that publish stats (`perch echo stats:NAME`).
const OTHER_STATS: &[&str] = &["recorder", "view", "bridge"];

/// A message as `perch echo --json` prints it (local or `--remote`).
pub(crate) fn message_json<T: serde::Serialize>(m: &T) -> Value {
    serde_json::to_value(m).unwrap_or(Value::Null)
}

/// A verdict as `perch echo verdict --json` prints it: with its reasons' names.
pub(crate) fn verdict_echo_json(m: &Verdict) -> Value {
    let mut v = message_json(m);
    v["reason_names"] = json!(reason::names(m.reasons));
    v
}

/// `perch echo TOPIC`: prints every message of a service, one a line.
pub fn echo(
    ns: &str,
    topic: &str,
    count: Option<u64>,
    as_json: bool,
    shutdown: &perch_common::Shutdown,
) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("echo-{}", std::process::id()), ns)?;
    let mut printed = 0u64;
    macro_rules! run {
        ($t:ty, $topic:expr, $to_json:expr) => {{
            let inlet: Inlet<$t> = node.inlet_buffered($topic, 64)?;
            while !shutdown.requested() && count.is_none_or(|c| printed < c) {
                inlet.wait_event(Duration::from_millis(100));
                while let Some(m) = inlet.next() {
                    if as_json {
                        let v: Value = $to_json(&m);
                        println!("{v}");
                    } else {
                        println!("{m:?}");
                    }
                    printed += 1;
                    if count.is_some_and(|c| printed >= c) {
                        break;
                    }
                }
            }
        }};
    }
    match topic {
        "frame" => run!(MocapFrame, Topic::Frame, message_json::<MocapFrame>),
        "setpoint" => run!(Setpoint, Topic::Setpoint, message_json::<Setpoint>),
        "verdict" => run!(Verdict, Topic::Verdict, verdict_echo_json),
        "command" => run!(Command, Topic::Command, message_json::<Command>),
        "vehicles" => run!(
            VehicleStatus,
            Topic::Vehicles,
            message_json::<VehicleStatus>
        ),
        "operator" => run!(
            OperatorRequest,
            Topic::Operator,
            message_json::<OperatorRequest>
        ),
        "supervisor" => run!(
            SupervisorStatus,
            Topic::SupervisorStatus,
            message_json::<SupervisorStatus>
        ),
        t if t.starts_with("stats:") => {
            let p = STATS_PROCESSES
                .iter()
                .chain(OTHER_STATS)
                .find(|p| **p == &t[6..])
                .ok_or_else(|| {
                    ClientError::Usage(format!(
                        "unknown process in `{t}`: expected one of {}, {}",
                        STATS_PROCESSES.join(", "),
                        OTHER_STATS.join(", ")
                    ))
                })?;
            run!(ProcessStats, Topic::Stats(p), stats_json)
        }
        t if t.starts_with("log:") => {
            let p = LOG_PROCESSES
                .iter()
                .find(|p| **p == &t[4..])
                .ok_or_else(|| {
                    ClientError::Usage(format!(
                        "unknown process in `{t}`: expected one of {}",
                        LOG_PROCESSES.join(", ")
                    ))
                })?;
            run!(LogLine, Topic::Log(p), message_json::<LogLine>)
        }
        other => {
            return Err(ClientError::Usage(format!(
                "unknown topic `{other}`: expected one of {}",
                ECHO_TOPICS.join(", ")
            )));
        }
    }
    Ok(0)
}

/// Sends a control request to `perch up` and waits for it to be handled.
pub fn control(
    ns: &str,
    op: ControlOp,
    process: &str,
    argv: &[String],
) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("ctl-{}", std::process::id()), ns)?;
    let mut sup: Inlet<SupervisorStatus> = node.inlet(Topic::SupervisorStatus)?;
    let timeout = Duration::from_millis(2500);
    let before = wait_latest(&mut sup, timeout)
        .ok_or_else(|| ClientError::NoSupervisor(ns.into(), timeout))?;
    if op != ControlOp::Down
        && !before
            .processes()
            .iter()
            .any(|p| p.name.as_str() == process)
    {
        let names: Vec<&str> = before.processes().iter().map(|p| p.name.as_str()).collect();
        return Err(ClientError::Usage(format!(
            "no process `{process}` in the pipeline: it runs {}",
            names.join(", ")
        )));
    }
    let id = now_ns();
    let req = SupervisorControl::new(id, op, process, argv).map_err(ClientError::Usage)?;
    let mut out = node.outlet::<SupervisorControl>(Topic::SupervisorControl)?;
    out.publish(|_, _| req)?;
    let until = now_ns() + 10_000_000_000;
    while now_ns() < until {
        sup.wait_event(Duration::from_millis(50));
        if let Some(s) = sup.latest() {
            if s.last_control_id == id {
                return match s.last_control_result {
                    0 => {
                        match op {
                            ControlOp::Down => println!("perch up (pid {}) is stopping", s.pid),
                            _ => {
                                let p = s.processes().iter().find(|p| p.name.as_str() == process);
                                println!("{op} {process}: pid {}", p.map_or(0, |p| p.pid));
                            }
                        }
                        Ok(0)
                    }
                    1 => Err(ClientError::Refused(format!("no process `{process}`"))),
                    c => Err(ClientError::Refused(format!("error code {c}"))),
                };
            }
        }
    }
    Err(ClientError::Refused("no answer within 10 s".into()))
}
