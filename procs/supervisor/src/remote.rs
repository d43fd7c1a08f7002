//! The commands across hosts (`--remote tcp/HOST:PORT`): `perch status`, `perch echo` and the
//! operator's commands against a station's `perch-bridge`, over a Zenoh client session.
//! They read the bridged keys (see `perch-remote`) and print what the local commands print.

use crate::client::{
    message_json, print_status, stats_json, status_json, verdict_echo_json, ClientError,
    StatusSamples,
};
use perch_ipc::*;
use perch_remote::{Bridged, Credentials, RemoteAnswer, RemoteRequest, SessionSpec};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Where a remote command goes: the bridge's endpoint and the credentials to present.
#[derive(Debug, Clone)]
pub struct Remote {
    /// `tcp/HOST:PORT` of the station's bridge.
    pub endpoint: String,
    /// A file of `user:password` lines (the first is presented).
    pub credentials: Option<PathBuf>,
}

/// A remote command failed.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// The credentials file.
    #[error(transparent)]
    Credentials(#[from] perch_remote::CredentialsError),
    /// The session (the endpoint, Zenoh's refusal, the credentials refused).
    #[error(transparent)]
    Session(#[from] perch_remote::SessionError),
    /// A subscriber or query could not be made.
    #[error("cannot {what} `{key}` at {endpoint}: {cause}")]
    Zenoh {
        /// What was attempted.
        what: &'static str,
        /// The key.
        key: String,
        /// The endpoint.
        endpoint: String,
        /// Zenoh's reason.
        cause: String,
    },
    /// No bridge answered an operator request (none serves this namespace, or it timed out).
    #[error("no answer to the {op} request for namespace `{ns}` at {endpoint}: no bridge there serves this namespace (is --ns the station's?), or it did not answer within {secs} s")]
    NoAnswer {
        /// The request.
        op: OperatorOp,
        /// The namespace.
        ns: String,
        /// The endpoint.
        endpoint: String,
        /// The query's timeout.
        secs: f64,
    },
    /// Nothing came from the bridge.
    #[error("nothing from namespace `{ns}` at {endpoint} within {secs} s: is perch-bridge running there with this namespace, and does it bridge `{what}`?")]
    Silent {
        /// The namespace.
        ns: String,
        /// The endpoint.
        endpoint: String,
        /// The wait.
        secs: f64,
        /// What was awaited.
        what: String,
    },
}

impl Remote {
    fn open(&self) -> Result<zenoh::Session, RemoteError> {
        let credentials = match &self.credentials {
            Some(f) => Some(Credentials::load(f)?),
            None => None,
        };
        Ok(SessionSpec::client(&self.endpoint, credentials).open()?)
    }

    fn zenoh_err(&self, what: &'static str, key: &str, e: impl std::fmt::Display) -> RemoteError {
        RemoteError::Zenoh {
            what,
            key: key.to_string(),
            endpoint: self.endpoint.clone(),
            cause: e.to_string(),
        }
    }
}

/// Samples that could not be decoded: counted, the first few said on stderr.
#[derive(Debug, Default)]
struct Undecodable {
    count: u64,
}

impl Undecodable {
    fn note(&mut self, key: &str, e: &dyn std::fmt::Display) {
        self.count += 1;
        if self.count <= 3 || self.count.is_power_of_two() {
            eprintln!(
                "perch: a sample on `{key}` was skipped ({} so far): {e}",
                self.count
            );
        }
    }
}

/// Decodes a sample as `T`, or notes why not.
fn take<T: Bridged>(s: &zenoh::sample::Sample, bad: &mut Undecodable) -> Option<T> {
    match perch_remote::decode_sample::<T>(s) {
        Ok(m) => Some(m),
        Err(e) => {
            bad.note(s.key_expr().as_str(), &e);
            None
        }
    }
}

/// `perch status --remote`: the status the station's `perch status` prints, from the bridged
/// supervisor status, stats, verdict, vehicles and setpoint. Ages and uptimes are on the
/// station's clock (the newest `publish_ns` heard); whether a node is alive is not known
/// from here (`-`).
pub fn status(remote: &Remote, ns: &str, as_json: bool) -> Result<i32, ClientError> {
    let session = remote.open()?;
    let prefix = format!("perch/{CONTRACT}/{ns}/");
    let all = format!("{prefix}**");
    // a callback that never waits: Zenoh's own channel, unread while the queries below are
    // answered, would hold the Zenoh client's receiving thread once full (frames come at 100 Hz)
    let (tx, rx) = std::sync::mpsc::sync_channel::<zenoh::sample::Sample>(4096);
    let sub = session
        .declare_subscriber(all.clone())
        .callback(move |s| {
            let _ = tx.try_send(s);
        })
        .wait()
        .map_err(|e| remote.zenoh_err("subscribe to", &all, e))?;
    let mut seen = StatusSamples::default();
    let mut station_now = 0u64;
    let mut bad = Undecodable::default();
    let mut absorb = |s: &zenoh::sample::Sample, seen: &mut StatusSamples| {
        let Some(tail) = s.key_expr().as_str().strip_prefix(&prefix) else {
            return;
        };
        if tail == "supervisor/status" {
            if let Some(m) = take::<SupervisorStatus>(s, &mut bad) {
                station_now = station_now.max(m.publish_ns);
                seen.supervisor = Some(m);
            }
        } else if tail == "safety/verdict" {
            seen.verdict = take::<Verdict>(s, &mut bad).or(seen.verdict);
        } else if tail == "link/vehicles" {
            if let Some(m) = take::<VehicleStatus>(s, &mut bad) {
                station_now = station_now.max(m.publish_ns);
                seen.vehicles = Some(m);
            }
        } else if tail == "guidance/setpoint" {
            seen.setpoint = take::<Setpoint>(s, &mut bad).or(seen.setpoint);
        } else if tail.ends_with("/stats") {
            if let Some(m) = take::<ProcessStats>(s, &mut bad) {
                station_now = station_now.max(m.publish_ns);
                let p = m.process.as_str();
                if STATS_PROCESSES.contains(&p) {
                    seen.stats.retain(|o| o.process.as_str() != p);
                    seen.stats.push(m);
                }
            }
        }
    };
    let complete = |seen: &StatusSamples| {
        seen.supervisor.is_some_and(|sup| {
            sup.processes()
                .iter()
                .filter(|p| p.running != 0 && STATS_PROCESSES.contains(&p.name.as_str()))
                .all(|r| seen.stats.iter().any(|s| s.process == r.name))
        }) && seen.verdict.is_some()
            && seen.vehicles.is_some()
    };
    // the bridge answers each key with its newest sample: ask them all at once
    let mut keys: Vec<Topic> = vec![
        Topic::SupervisorStatus,
        Topic::Verdict,
        Topic::Vehicles,
        Topic::Setpoint,
    ];
    keys.extend(STATS_PROCESSES.iter().map(|p| Topic::Stats(p)));
    let asked: Vec<_> = keys
        .iter()
        .filter_map(|t| {
            session
                .get(perch_remote::key(ns, *t))
                .timeout(Duration::from_secs(1))
                .wait()
                .ok()
        })
        .collect();
    for replies in asked {
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                absorb(s, &mut seen);
            }
        }
    }
    // what is still missing comes live: the supervisor publishes at 1 Hz, stats too; after
    // the supervisor's status, one more period for the rest
    let t0 = Instant::now();
    let sup_wait = Duration::from_millis(2500);
    let mut until = if seen.supervisor.is_some() {
        t0 + Duration::from_millis(1100)
    } else {
        t0 + sup_wait
    };
    while !complete(&seen) {
        let now = Instant::now();
        if now >= until {
            break;
        }
        let Ok(s) = rx.recv_timeout(until - now) else {
            continue;
        };
        let had_sup = seen.supervisor.is_some();
        absorb(&s, &mut seen);
        if !had_sup && seen.supervisor.is_some() {
            until = Instant::now() + Duration::from_millis(1100);
        }
    }
    drop(sub);
    // in pipeline order, as the local status prints them
    seen.stats.sort_by_key(|s| {
        STATS_PROCESSES
            .iter()
            .position(|p| *p == s.process.as_str())
    });
    let mut out = status_json(ns, &seen, station_now, |_| None);
    out["remote"] = json!(remote.endpoint);
    if as_json {
        println!("{out}");
    } else {
        println!("remote {}", remote.endpoint);
        print_status(&out);
    }
    if seen.supervisor.is_none() {
        eprintln!(
            "perch: {}",
            RemoteError::Silent {
                ns: ns.into(),
                endpoint: remote.endpoint.clone(),
                secs: sup_wait.as_secs_f64(),
                what: "supervisor".into(),
            }
        );
        return Ok(3);
    }
    Ok(0)
}

/// How a sample of an echo topic prints (None: undecodable, noted).
type Print = Box<dyn Fn(&zenoh::sample::Sample, &mut Undecodable, bool) -> Option<String>>;

fn printer<T: Bridged>(
    to_json: fn(&T) -> Value,
) -> impl Fn(&zenoh::sample::Sample, &mut Undecodable, bool) -> Option<String> {
    move |s, bad, as_json| {
        let m = take::<T>(s, bad)?;
        Some(if as_json {
            to_json(&m).to_string()
        } else {
            format!("{m:?}")
        })
    }
}

/// `perch echo TOPIC --remote`: every bridged message of a topic, one a line, as the local
/// `perch echo` prints them.
pub fn echo(
    remote: &Remote,
    ns: &str,
    topic: &str,
    count: Option<u64>,
    as_json: bool,
    shutdown: &perch_common::Shutdown,
) -> Result<i32, ClientError> {
    let (t, print): (Topic, Print) = match topic {
        "frame" => (
            Topic::Frame,
            Box::new(printer::<MocapFrame>(message_json::<MocapFrame>)),
        ),
        "setpoint" => (
            Topic::Setpoint,
            Box::new(printer::<Setpoint>(message_json::<Setpoint>)),
        ),
        "verdict" => (
            Topic::Verdict,
            Box::new(printer::<Verdict>(verdict_echo_json)),
        ),
        "command" => (
            Topic::Command,
            Box::new(printer::<Command>(message_json::<Command>)),
        ),
        "vehicles" => (
            Topic::Vehicles,
            Box::new(printer::<VehicleStatus>(message_json::<VehicleStatus>)),
        ),
        "supervisor" => (
            Topic::SupervisorStatus,
            Box::new(printer::<SupervisorStatus>(
                message_json::<SupervisorStatus>,
            )),
        ),
        "truth" => (
            Topic::Truth,
            Box::new(printer::<ArenaTruth>(message_json::<ArenaTruth>)),
        ),
        t => {
            let of = |kind: &str, name: &str| {
                perch_remote::bridged_topics(kind)
                    .unwrap_or_default()
                    .into_iter()
                    .find(|x| matches!(x, Topic::Stats(p) | Topic::Log(p) if *p == name))
            };
            let found = t
                .split_once(':')
                .and_then(|(kind, name)| Some((kind, of(kind, name)?)));
            match found {
                Some(("stats", x)) => (x, Box::new(printer::<ProcessStats>(stats_json))),
                Some(("log", x)) => (x, Box::new(printer::<LogLine>(message_json::<LogLine>))),
                _ => {
                    return Err(ClientError::Usage(format!(
                        "unknown topic `{t}` for --remote: expected one of frame, setpoint, \
                         verdict, command, vehicles, supervisor, truth, stats:<process>, \
                         log:<process>"
                    )))
                }
            }
        }
    };
    let session = remote.open()?;
    let key = perch_remote::key(ns, t);
    let sub = session
        .declare_subscriber(key.clone())
        .wait()
        .map_err(|e| remote.zenoh_err("subscribe to", &key, e))?;
    let mut printed = 0u64;
    let mut bad = Undecodable::default();
    let mut last = Instant::now();
    let silent = Duration::from_secs(5);
    while !shutdown.requested() && count.is_none_or(|c| printed < c) {
        match sub.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(s)) => {
                last = Instant::now();
                if let Some(line) = print(&s, &mut bad, as_json) {
                    println!("{line}");
                    printed += 1;
                }
            }
            _ => {
                if printed == 0 && last.elapsed() > silent {
                    eprintln!(
                        "perch: {}",
                        RemoteError::Silent {
                            ns: ns.into(),
                            endpoint: remote.endpoint.clone(),
                            secs: silent.as_secs_f64(),
                            what: topic.into(),
                        }
                    );
                    return Ok(3);
                }
            }
        }
    }
    Ok(0)
}

/// How long a remote operator request may take: the CLI's own waits for every
/// acknowledgement, and a land's wait for `ready`, with the network's margin.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);

/// `perch abort|hold|resume|start|stop|land --remote`: the request as a query to the
/// station's bridge; prints its answer (the line the local command prints) and exits 0 when
/// the pipeline took it, 1 when it was refused (by the bridge's `operator = false`, or by
/// the pipeline).
pub fn operator(
    remote: &Remote,
    ns: &str,
    op: OperatorOp,
    law: Law,
    ff: FeedForward,
) -> Result<i32, ClientError> {
    let session = remote.open()?;
    let key = perch_remote::operator_key(ns);
    let replies = session
        .get(key.clone())
        .payload(RemoteRequest::new(op, law, ff).to_json())
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .timeout(REQUEST_TIMEOUT)
        .wait()
        .map_err(|e| remote.zenoh_err("query", &key, e))?;
    let Ok(reply) = replies.recv() else {
        return Err(RemoteError::NoAnswer {
            op,
            ns: ns.into(),
            endpoint: remote.endpoint.clone(),
            secs: REQUEST_TIMEOUT.as_secs_f64(),
        }
        .into());
    };
    let (ok, bytes) = match reply.result() {
        Ok(s) => (true, s.payload().to_bytes().into_owned()),
        Err(e) => (false, e.payload().to_bytes().into_owned()),
    };
    let answer: RemoteAnswer = serde_json::from_slice(&bytes).unwrap_or(RemoteAnswer {
        taken: false,
        message: format!(
            "the bridge's answer is not readable: {}",
            String::from_utf8_lossy(&bytes)
        ),
    });
    if ok && answer.taken {
        println!("{}", answer.message);
        Ok(0)
    } else {
        eprintln!("perch: {}", answer.message);
        Ok(1)
    }
}

impl From<RemoteError> for ClientError {
    fn from(e: RemoteError) -> Self {
        ClientError::Remote(e.to_string())
    }
}
