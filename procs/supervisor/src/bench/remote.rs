//! `perch bench --bridge`: perch-bridge runs beside the first pair, and a Zenoh client of it
//! in this process stands for the remote host. Its figures: from guidance's publish of each
//! set-point (and mocap's of each frame) to its receipt here, through the bridge and the
//! loopback (one host, one CLOCK_MONOTONIC), and the set-points that never came.

use super::BenchError;
use crate::bench::figures_json;
use perch_common::{now_ns, Figures};
use perch_ipc::{MocapFrame, ProcessStats, Setpoint, Topic};
use perch_remote::{Bridged, SessionSpec};
use serde_json::{json, Value};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Sets the isolated launch file's `[bridge]` for the bench: the default topics, on the
/// loopback port the isolation gave it, with no credentials and no operator requests.
/// Returns its endpoint.
pub(super) fn configure(path: &Path) -> Result<String, BenchError> {
    let fail = |why: String| BenchError::Bridge(format!("{}: {why}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
    let mut t: toml::Table = text.parse().map_err(|e| fail(format!("{e}")))?;
    let Some(toml::Value::Table(b)) = t.get_mut("bridge") else {
        return Err(fail(
            "no [bridge] section (the bench's bridge takes its port from it)".into(),
        ));
    };
    let endpoint = b
        .get("listen")
        .and_then(|l| l.as_array())
        .and_then(|l| l.first())
        .and_then(|e| e.as_str())
        .map(str::to_string)
        .ok_or_else(|| fail("[bridge] listen is empty".into()))?;
    b.insert(
        "topics".into(),
        toml::Value::Array(perch_remote::DEFAULT_TOPICS.map(toml::Value::from).to_vec()),
    );
    b.insert("credentials".into(), "".into());
    b.insert("operator".into(), false.into());
    b.insert("mode".into(), "peer".into());
    b.insert("connect".into(), toml::Value::Array(Vec::new()));
    let text = toml::to_string(&t).map_err(|e| fail(e.to_string()))?;
    std::fs::write(path, text).map_err(|e| fail(e.to_string()))?;
    Ok(endpoint)
}

/// What the remote host received in the measured window.
#[derive(Debug)]
struct Received {
    setpoint: Figures,
    frame: Figures,
    /// The first and last set-point sequence numbers received, and how many came.
    first_seq: u64,
    last_seq: u64,
    setpoints: u64,
    undecodable: u64,
}

/// The remote host: a Zenoh client of the bridge, subscribed to the set-points and frames.
pub(super) struct RemoteHost {
    endpoint: String,
    received: Arc<Mutex<Received>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _session: zenoh::Session,
}

impl std::fmt::Debug for RemoteHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteHost")
            .field("endpoint", &self.endpoint)
            .finish_non_exhaustive()
    }
}

fn on_sample<T: Bridged>(
    s: &zenoh::sample::Sample,
    received: &Mutex<Received>,
    window: (u64, u64),
    publish_ns: fn(&T) -> u64,
    keep: fn(&mut Received, &T, u64),
) {
    let now = now_ns();
    let mut r = received.lock().unwrap_or_else(|e| e.into_inner());
    match perch_remote::decode_sample::<T>(s) {
        Ok(m) => {
            let p = publish_ns(&m);
            if (window.0..window.1).contains(&p) {
                keep(&mut r, &m, now.saturating_sub(p));
            }
        }
        Err(_) => r.undecodable += 1,
    }
}

impl RemoteHost {
    /// Connects to the bridge at `endpoint` (retried while it starts, 10 s at most) and
    /// subscribes to namespace `ns`'s set-points and frames published in `window`.
    pub(super) fn connect(
        endpoint: &str,
        ns: &str,
        window: (u64, u64),
    ) -> Result<Self, BenchError> {
        let t0 = Instant::now();
        let session = loop {
            match SessionSpec::client(endpoint, None).open() {
                Ok(s) => break s,
                Err(e) if t0.elapsed() > Duration::from_secs(10) => {
                    return Err(BenchError::Bridge(format!(
                        "the bench's bridge did not take a Zenoh connection within 10 s: {e}"
                    )))
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        };
        let received = Arc::new(Mutex::new(Received {
            setpoint: Figures::new("setpoint-to-remote", 0),
            frame: Figures::new("frame-to-remote", 0),
            first_seq: 0,
            last_seq: 0,
            setpoints: 0,
            undecodable: 0,
        }));
        let mut subs = Vec::new();
        let key = perch_remote::key(ns, Topic::Setpoint);
        let r = received.clone();
        subs.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    on_sample::<Setpoint>(
                        &s,
                        &r,
                        window,
                        |m| m.publish_ns,
                        |r, m, dt| {
                            r.setpoint.record(dt);
                            if r.setpoints == 0 {
                                r.first_seq = m.seq;
                            }
                            r.last_seq = r.last_seq.max(m.seq);
                            r.setpoints += 1;
                        },
                    )
                })
                .wait()
                .map_err(|e| BenchError::Bridge(format!("cannot subscribe to `{key}`: {e}")))?,
        );
        let key = perch_remote::key(ns, Topic::Frame);
        let r = received.clone();
        subs.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    on_sample::<MocapFrame>(
                        &s,
                        &r,
                        window,
                        |m| m.publish_ns,
                        |r, _, dt| r.frame.record(dt),
                    )
                })
                .wait()
                .map_err(|e| BenchError::Bridge(format!("cannot subscribe to `{key}`: {e}")))?,
        );
        Ok(Self {
            endpoint: endpoint.to_string(),
            received,
            _subs: subs,
            _session: session,
        })
    }

    /// The report's `bridge`: publish-to-remote figures of the set-points and frames, the
    /// set-points missed (sequence numbers between the first and the last received that never
    /// came) and the bridge's own counters.
    pub(super) fn report(&self, stats: Option<ProcessStats>) -> Value {
        let r = self.received.lock().unwrap_or_else(|e| e.into_inner());
        let span = if r.setpoints == 0 {
            0
        } else {
            r.last_seq - r.first_seq + 1
        };
        let c = |name: &str| stats.and_then(|s| s.counter(name));
        json!({
            "endpoint": self.endpoint,
            "setpoint_to_remote": figures_json(&r.setpoint),
            "frame_to_remote": figures_json(&r.frame),
            "setpoints_received": r.setpoints,
            "setpoints_missed": span.saturating_sub(r.setpoints),
            "undecodable": r.undecodable,
            "bridge_queue_dropped": c("queue-dropped"),
            "bridge_gaps": c("gaps"),
            "bridge_cpu_percent": stats.map(|s| {
                100.0 * s.cpu_ns as f64 / s.publish_ns.saturating_sub(s.started_ns).max(1) as f64
            }),
        })
    }
}
