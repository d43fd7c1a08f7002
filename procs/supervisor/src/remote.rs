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
    /// The bridge does not carry a service a command needs.
    #[error("the bridge at {endpoint} does not bridge {missing} for namespace `{ns}` (or nothing was published there yet): `perch land --wait --remote` records the landing from frame, setpoint, verdict and command (and truth in the simulated arena); add them to the station's [bridge] topics")]
    NotBridged {
        /// The namespace.
        ns: String,
        /// The endpoint.
        endpoint: String,
        /// The missing topics' names.
        missing: String,
    },
    /// The bridge or the pipeline did not take a request: their reason.
    #[error("{0}")]
    Refused(String),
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
    for s in newest_of(&session, ns, &keys) {
        absorb(&s, &mut seen);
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
    let answer = ask(remote, &session, ns, op, law, ff)?;
    if answer.taken {
        println!("{}", answer.message);
        Ok(0)
    } else {
        eprintln!("perch: {}", answer.message);
        Ok(1)
    }
}

/// One operator request as a query on the station's operator key; the bridge's answer
/// (`taken` false when it or the pipeline refused it).
fn ask(
    remote: &Remote,
    session: &zenoh::Session,
    ns: &str,
    op: OperatorOp,
    law: Law,
    ff: FeedForward,
) -> Result<RemoteAnswer, RemoteError> {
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
        });
    };
    let (ok, bytes) = match reply.result() {
        Ok(s) => (true, s.payload().to_bytes().into_owned()),
        Err(e) => (false, e.payload().to_bytes().into_owned()),
    };
    let mut answer: RemoteAnswer = serde_json::from_slice(&bytes).unwrap_or(RemoteAnswer {
        taken: false,
        message: format!(
            "the bridge's answer is not readable: {}",
            String::from_utf8_lossy(&bytes)
        ),
    });
    answer.taken &= ok;
    Ok(answer)
}

/// The services `perch land --wait` records a landing from, by their `[bridge] topics`
/// names; all but `truth` (the simulated arena's alone) are needed.
const LANDING_TOPICS: [(Topic, &str); 5] = [
    (Topic::Frame, "frame"),
    (Topic::Setpoint, "setpoint"),
    (Topic::Verdict, "verdict"),
    (Topic::Command, "command"),
    (Topic::Truth, "truth"),
];

/// A landing's samples as they come from the bridge, in the order received.
struct LandingFeed {
    rx: std::sync::mpsc::Receiver<zenoh::sample::Sample>,
    keys: Vec<String>,
    rec: crate::operator::Recording,
    phase: Option<Phase>,
    heard: Instant,
    bad: Undecodable,
}

impl LandingFeed {
    /// Takes one sample: the phase from a setpoint, recorded when `record`.
    fn absorb(&mut self, s: &zenoh::sample::Sample, record: bool) {
        self.heard = Instant::now();
        let key = s.key_expr().as_str();
        let Some(i) = self.keys.iter().position(|k| k == key) else {
            return;
        };
        let bad = &mut self.bad;
        let rec = &mut self.rec;
        match LANDING_TOPICS[i].0 {
            Topic::Frame => {
                if let Some(m) = take::<MocapFrame>(s, bad).filter(|_| record) {
                    rec.frames.push(m);
                }
            }
            Topic::Setpoint => {
                if let Some(m) = take::<Setpoint>(s, bad) {
                    self.phase = Phase::try_from(m.phase).ok();
                    if record {
                        rec.setpoints.push(m);
                    }
                }
            }
            Topic::Verdict => {
                if let Some(m) = take::<Verdict>(s, bad).filter(|_| record) {
                    rec.verdicts.push(m);
                }
            }
            Topic::Command => {
                if let Some(m) = take::<Command>(s, bad).filter(|_| record) {
                    rec.commands.push(m);
                }
            }
            _ => {
                if let Some(m) = take::<ArenaTruth>(s, bad).filter(|_| record) {
                    rec.truth.push(m);
                }
            }
        }
    }

    /// Takes every sample that came, then those that come, until `done` holds or `timeout`
    /// passes; true when `done` held. An error when nothing came for [`FEED_SILENT`].
    fn wait(
        &mut self,
        remote: &Remote,
        ns: &str,
        timeout: Duration,
        record: bool,
        done: impl Fn(Option<Phase>) -> bool,
    ) -> Result<bool, RemoteError> {
        let until = Instant::now() + timeout;
        loop {
            while let Ok(s) = self.rx.try_recv() {
                self.absorb(&s, record);
            }
            if done(self.phase) {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= until {
                return Ok(false);
            }
            if self.heard.elapsed() > FEED_SILENT {
                return Err(RemoteError::Silent {
                    ns: ns.into(),
                    endpoint: remote.endpoint.clone(),
                    secs: FEED_SILENT.as_secs_f64(),
                    what: "frame, setpoint, verdict, command (the landing's streams)".into(),
                });
            }
            if let Ok(s) = self
                .rx
                .recv_timeout((until - now).min(Duration::from_millis(100)))
            {
                self.absorb(&s, record);
            }
        }
    }
}

/// How long the landing's streams may be silent before `perch land --wait --remote` gives up.
const FEED_SILENT: Duration = Duration::from_secs(5);

/// `perch land --wait [--json] --remote`: the local `perch land --wait` across hosts. It
/// subscribes to the bridged frames, setpoints, verdicts, commands and (in the simulated
/// arena) truth, asks the station's bridge for the landing, records from the request on
/// until touchdown (or abort), the follower landed and a moment after, and prints the same
/// report with the same exit status (0 landed, 1 not; a refused landing is an error).
pub fn land_wait(
    remote: &Remote,
    ns: &str,
    law: Law,
    ff: FeedForward,
    as_json: bool,
) -> Result<i32, ClientError> {
    let session = remote.open()?;
    let (tx, rx) = std::sync::mpsc::channel::<zenoh::sample::Sample>();
    let mut subs = Vec::new();
    let mut keys = Vec::new();
    for (t, _) in LANDING_TOPICS {
        let key = perch_remote::key(ns, t);
        let tx = tx.clone();
        // an unbounded channel: the callback never holds the Zenoh client's receiving thread
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |s| {
                let _ = tx.send(s);
            })
            .wait()
            .map_err(|e| remote.zenoh_err("subscribe to", &key, e))?;
        subs.push(sub);
        keys.push(key);
    }
    // which of them the bridge carries: it answers a query on each with its newest sample
    let asked: Vec<_> = keys
        .iter()
        .map(|k| {
            session
                .get(k.clone())
                .timeout(Duration::from_secs(2))
                .wait()
                .map_err(|e| remote.zenoh_err("query", k, e))
        })
        .collect::<Result<_, _>>()?;
    let mut answered: Vec<bool> = asked
        .into_iter()
        .map(|r| {
            let mut any = false;
            while let Ok(reply) = r.recv() {
                any |= reply.result().is_ok();
            }
            any
        })
        .collect();
    // a bridge that has only just started has no newest sample yet: what comes live in the
    // next 2 s counts too (it is before the request, so not the landing's)
    let until = Instant::now() + Duration::from_secs(2);
    let needed = LANDING_TOPICS.len() - 1;
    while answered[..needed].iter().any(|a| !a) {
        let now = Instant::now();
        if now >= until {
            break;
        }
        if let Ok(s) = rx.recv_timeout(until - now) {
            if let Some(i) = keys.iter().position(|k| k == s.key_expr().as_str()) {
                answered[i] = true;
            }
        }
    }
    let missing: Vec<&str> = LANDING_TOPICS
        .iter()
        .zip(&answered)
        .filter(|((t, _), a)| !**a && *t != Topic::Truth)
        .map(|((_, n), _)| *n)
        .collect();
    if missing.len() == LANDING_TOPICS.len() - 1 {
        return Err(RemoteError::Silent {
            ns: ns.into(),
            endpoint: remote.endpoint.clone(),
            secs: 4.0,
            what: "frame, setpoint, verdict, command".into(),
        }
        .into());
    }
    if !missing.is_empty() {
        return Err(RemoteError::NotBridged {
            ns: ns.into(),
            endpoint: remote.endpoint.clone(),
            missing: missing.join(", "),
        }
        .into());
    }
    if !answered[LANDING_TOPICS.len() - 1] {
        eprintln!(
            "perch: the bridge at {} does not bridge `truth` (or no simulated arena runs there): \
             the report's true touchdown figures stay empty",
            remote.endpoint
        );
    }
    let mut feed = LandingFeed {
        rx,
        keys,
        rec: crate::operator::Recording::default(),
        phase: None,
        heard: Instant::now(),
        bad: Undecodable::default(),
    };
    // what came before the request is not the landing's (as the local command drops it)
    feed.wait(remote, ns, Duration::ZERO, false, |_| false)?;
    let answer = ask(remote, &session, ns, OperatorOp::Land, law, ff)?;
    if !answer.taken {
        return Err(RemoteError::Refused(answer.message).into());
    }
    // the waits of the local `perch land --wait` (land_once)
    let ended = |p| matches!(p, Some(Phase::Touchdown | Phase::Landed | Phase::Abort));
    feed.wait(remote, ns, Duration::from_secs(60), true, ended)?;
    let settled = |p| matches!(p, Some(Phase::Landed | Phase::Abort));
    feed.wait(remote, ns, Duration::from_secs(15), true, settled)?;
    feed.wait(remote, ns, Duration::from_millis(200), true, |_| false)?;
    drop(subs);
    let r = crate::operator::report(law, &feed.rec);
    if as_json {
        println!("{r}");
    } else {
        crate::operator::print_reports(std::slice::from_ref(&r));
    }
    Ok(if r["landed"] == true { 0 } else { 1 })
}

impl From<RemoteError> for ClientError {
    fn from(e: RemoteError) -> Self {
        ClientError::Remote(e.to_string())
    }
}

/// What a [`TopFeed`] heard so far.
#[derive(Debug)]
struct TopState {
    samples: crate::top::TopSamples,
    /// The newest `publish_ns` heard (the station's clock), and when it was heard (ours).
    station_ns: u64,
    heard_ns: u64,
    skipped: u64,
}

impl TopState {
    /// Takes one sample of the station's keys (`tail`: the key after `perch/v1/<ns>/`).
    fn absorb(&mut self, tail: &str, s: &zenoh::sample::Sample) {
        fn de<T: Bridged>(s: &zenoh::sample::Sample, skipped: &mut u64) -> Option<T> {
            let m = perch_remote::decode_sample::<T>(s).ok();
            *skipped += u64::from(m.is_none());
            m
        }
        let sk = &mut self.skipped;
        let x = &mut self.samples;
        let publish_ns = match tail {
            "supervisor/status" => de::<SupervisorStatus>(s, sk).map(|m| {
                x.supervisor = Some(m);
                m.publish_ns
            }),
            "guidance/setpoint" => de::<Setpoint>(s, sk).map(|m| {
                x.setpoint = Some(m);
                m.publish_ns
            }),
            "mocap/frame" => de::<MocapFrame>(s, sk).map(|m| {
                x.frame = Some(m);
                m.publish_ns
            }),
            "safety/verdict" => de::<Verdict>(s, sk).map(|m| {
                x.verdict = Some(m);
                m.publish_ns
            }),
            "link/vehicles" => de::<VehicleStatus>(s, sk).map(|m| {
                x.vehicles = Some(m);
                m.publish_ns
            }),
            t => {
                let Some(i) = t
                    .strip_suffix("/stats")
                    .and_then(|p| STATS_PROCESSES.iter().position(|q| *q == p))
                else {
                    return;
                };
                de::<ProcessStats>(s, sk).map(|m| {
                    x.stats[i] = Some(m);
                    m.publish_ns
                })
            }
        };
        if let Some(p) = publish_ns.filter(|p| *p > self.station_ns) {
            self.station_ns = p;
            self.heard_ns = perch_common::now_ns();
        }
    }
}

/// One station of `perch top --remote`: a Zenoh client of its bridge, subscribed to every
/// key of its namespace, keeping the newest sample of each service the view shows.
pub(crate) struct TopFeed {
    endpoint: String,
    ns: String,
    state: std::sync::Arc<std::sync::Mutex<TopState>>,
    _sub: zenoh::pubsub::Subscriber<()>,
    _session: zenoh::Session,
}

impl TopFeed {
    /// Connects to the station's bridge, asks it for the newest of each service and
    /// subscribes to what comes.
    pub(crate) fn open(remote: &Remote, ns: &str) -> Result<Self, RemoteError> {
        let session = remote.open()?;
        let prefix = format!("perch/{CONTRACT}/{ns}/");
        let state = std::sync::Arc::new(std::sync::Mutex::new(TopState {
            samples: crate::top::TopSamples::new(),
            station_ns: 0,
            heard_ns: 0,
            skipped: 0,
        }));
        let all = format!("{prefix}**");
        let (st, p) = (state.clone(), prefix.clone());
        // the callback decodes and keeps the newest: it never waits
        let sub = session
            .declare_subscriber(all.clone())
            .callback(move |s| {
                if let Some(tail) = s.key_expr().as_str().strip_prefix(&p) {
                    st.lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .absorb(tail, &s);
                }
            })
            .wait()
            .map_err(|e| remote.zenoh_err("subscribe to", &all, e))?;
        let mut keys = vec![
            Topic::SupervisorStatus,
            Topic::Setpoint,
            Topic::Frame,
            Topic::Verdict,
            Topic::Vehicles,
        ];
        keys.extend(STATS_PROCESSES.iter().map(|p| Topic::Stats(p)));
        for s in newest_of(&session, ns, &keys) {
            if let Some(tail) = s.key_expr().as_str().strip_prefix(&prefix) {
                state
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .absorb(tail, &s);
            }
        }
        Ok(Self {
            endpoint: remote.endpoint.clone(),
            ns: ns.to_string(),
            state,
            _sub: sub,
            _session: session,
        })
    }

    /// Appends the station's view: its title line, then what the local `perch top` shows,
    /// the ages on the station's clock.
    pub(crate) fn render(&self, o: &mut String) {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let mut title = format!("station {} at {}", self.ns, self.endpoint);
        if st.station_ns == 0 {
            title += "  (nothing heard yet: does its bridge serve this namespace?)";
        }
        if st.skipped > 0 {
            title += &format!("  ({} undecodable samples skipped)", st.skipped);
        }
        let now = st.station_ns + perch_common::now_ns().saturating_sub(st.heard_ns);
        crate::top::render(o, &title, &st.samples, now);
    }
}

impl std::fmt::Debug for TopFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopFeed")
            .field("endpoint", &self.endpoint)
            .field("ns", &self.ns)
            .finish_non_exhaustive()
    }
}

/// The newest sample of each of `keys` in namespace `ns`, as the bridge answers a query on a
/// key: all asked at once, each within a second (a key the bridge does not carry gives none).
fn newest_of(session: &zenoh::Session, ns: &str, keys: &[Topic]) -> Vec<zenoh::sample::Sample> {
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
    let mut out = Vec::new();
    for replies in asked {
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                out.push(s.clone());
            }
        }
    }
    out
}

/// `perch top --remote EP[#NS] ...`: the live view of one station or several, each read
/// through its bridge, one under the other.
pub fn run_remote(
    stations: &[(crate::Remote, String)],
    shutdown: &perch_common::Shutdown,
    frames: u64,
) -> Result<i32, ClientError> {
    let feeds: Vec<TopFeed> = stations
        .iter()
        .map(|(r, ns)| TopFeed::open(r, ns))
        .collect::<Result<_, _>>()?;
    let head = match stations.len() {
        1 => "perch top  (q to quit)".to_string(),
        n => format!("perch top  {n} stations  (q to quit)"),
    };
    crate::top::refresh(shutdown, frames, || {
        let mut o = format!("{head}\n\n");
        for f in &feeds {
            f.render(&mut o);
            o.push('\n');
        }
        o
    });
    Ok(0)
}
