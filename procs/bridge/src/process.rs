//! The bridge process: the services polled, encoded and queued on the main thread; Zenoh's
//! puts on the publisher thread; remote operator requests on the operator thread.

use crate::latest::{self, Latest};
use crate::operator::{self, OperatorCounts, OperatorTotals};
use crate::queue::{DropOldest, Outgoing};
use crate::BridgeConfig;
use iceoryx2::prelude::*;
use perch_common::{
    now_ns, waitset, Figures, IpcError, LogRateLimit, PerchNode, Reader, Shutdown, StatsOutlet,
    WaitSetError,
};
use perch_ipc::{
    ArenaTruth, Command, LogLine, MocapFrame, OpenError, ProcessStats, Setpoint, SupervisorStatus,
    Topic, VehicleStatus, Verdict,
};
use perch_remote::{Bridged, SessionError};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Running the bridge failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Its node, a service or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The Zenoh session could not be opened.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A Zenoh publisher or the queryable could not be declared.
    #[error("cannot declare the Zenoh {what} `{key}`: {cause}")]
    Declare {
        /// Publisher or queryable.
        what: &'static str,
        /// Its key.
        key: String,
        /// Zenoh's reason.
        cause: String,
    },
    /// The publisher thread could not be started.
    #[error("cannot start the publisher thread: {0}")]
    Thread(std::io::Error),
    /// A latest-sample queryable could not be declared.
    #[error(transparent)]
    Latest(#[from] latest::DeclareError),
    /// Remote operator requests could not be served.
    #[error(transparent)]
    Operator(#[from] operator::ServeError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

/// What the bridge counted, published on `bridge/stats` every second.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct BridgeTotals {
    /// Samples read from the services.
    pub samples: u64,
    /// Samples a full subscriber buffer pushed out before the bridge read them.
    pub gaps: u64,
    /// Samples that could not be encoded.
    pub encode_errors: u64,
    /// Samples dropped from the full queue (the oldest first).
    pub dropped: u64,
    /// Samples handed to Zenoh.
    pub published: u64,
    /// Puts Zenoh refused.
    pub publish_errors: u64,
    /// Remote operator requests received, taken, refused and rejected.
    pub operator: OperatorTotals,
}

/// What the publisher thread counts.
#[derive(Debug, Default)]
struct PublishCounts {
    published: AtomicU64,
    errors: AtomicU64,
}

/// One service: its subscriber (no listener: publishers send the bridge no notifications).
trait Source {
    /// Encodes and queues every buffered sample; returns how many.
    fn drain(&mut self, queue: &DropOldest, totals: &mut BridgeTotals) -> usize;
}

struct ReaderSource<T: Bridged + ZeroCopySend> {
    reader: Reader<T>,
    index: usize,
    last_seq: u64,
    key: String,
    limit: LogRateLimit,
}

impl<T: Bridged + ZeroCopySend> Source for ReaderSource<T> {
    fn drain(&mut self, queue: &DropOldest, totals: &mut BridgeTotals) -> usize {
        let mut n = 0;
        while let Some(msg) = self.reader.next() {
            n += 1;
            let now = now_ns();
            let seq = msg.seq();
            // a restarted publisher starts again at 1: no gap then
            if self.last_seq != 0 && seq > self.last_seq + 1 {
                totals.gaps += seq - self.last_seq - 1;
            }
            self.last_seq = seq;
            match perch_remote::encode(&msg) {
                Ok(bytes) => {
                    queue.push(Outgoing {
                        topic: self.index,
                        bytes,
                        read_ns: now,
                    });
                }
                Err(e) => {
                    totals.encode_errors += 1;
                    if let Some(more) = self.limit.admit(now) {
                        tracing::warn!(key = %self.key, total = totals.encode_errors,
                            "a sample was not sent ({more} more not logged): {e}");
                    }
                }
            }
        }
        totals.samples += n as u64;
        n
    }
}

fn source<T: Bridged + ZeroCopySend>(
    node: &PerchNode,
    topic: Topic,
    index: usize,
    buffer: usize,
) -> Result<Box<dyn Source>, OpenError> {
    Ok(Box::new(ReaderSource::<T> {
        reader: node.reader_buffered::<T>(topic, buffer)?,
        index,
        last_seq: 0,
        key: perch_remote::key(&node.ns, topic),
        limit: LogRateLimit::new(1),
    }))
}

/// The Zenoh encoding of a topic's samples.
fn encoding(topic: Topic) -> zenoh::bytes::Encoding {
    use perch_remote::encoding_of as e;
    match topic {
        Topic::Frame => e::<MocapFrame>(),
        Topic::Setpoint => e::<Setpoint>(),
        Topic::Verdict => e::<Verdict>(),
        Topic::Command => e::<Command>(),
        Topic::Vehicles => e::<VehicleStatus>(),
        Topic::SupervisorStatus => e::<SupervisorStatus>(),
        Topic::Truth => e::<ArenaTruth>(),
        Topic::Log(_) => e::<LogLine>(),
        _ => e::<ProcessStats>(),
    }
}

fn open_source(
    node: &PerchNode,
    topic: Topic,
    index: usize,
    buffer: usize,
) -> Result<Box<dyn Source>, OpenError> {
    match topic {
        Topic::Frame => source::<MocapFrame>(node, topic, index, buffer),
        Topic::Setpoint => source::<Setpoint>(node, topic, index, buffer),
        Topic::Verdict => source::<Verdict>(node, topic, index, buffer),
        Topic::Command => source::<Command>(node, topic, index, buffer),
        Topic::Vehicles => source::<VehicleStatus>(node, topic, index, buffer),
        Topic::SupervisorStatus => source::<SupervisorStatus>(node, topic, index, buffer),
        Topic::Truth => source::<ArenaTruth>(node, topic, index, buffer),
        Topic::Log(_) => source::<LogLine>(node, topic, index, buffer),
        // perch_remote::bridged_topics gives nothing else
        _ => source::<ProcessStats>(node, topic, index, buffer),
    }
}

/// The publisher thread: takes the oldest queued sample and puts it on its key (Zenoh
/// drops it rather than waiting when the network is congested), until the queue closes.
fn publish_loop(
    queue: Arc<DropOldest>,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    latest: Arc<Latest>,
    counts: Arc<PublishCounts>,
    latency: Arc<Mutex<Figures>>,
) {
    let mut limit = LogRateLimit::new(1);
    loop {
        let Some(item) = queue.pop(Duration::from_millis(200)) else {
            if queue.is_closed() {
                return;
            }
            continue;
        };
        let Some(p) = publishers.get(item.topic) else {
            continue;
        };
        let bytes = zenoh::bytes::ZBytes::from(item.bytes);
        latest.set(item.topic, bytes.clone());
        match p.put(bytes).wait() {
            Ok(()) => {
                counts.published.fetch_add(1, Ordering::Relaxed);
                let dt = now_ns().saturating_sub(item.read_ns);
                latency.lock().unwrap_or_else(|p| p.into_inner()).record(dt);
            }
            Err(e) => {
                let n = counts.errors.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(more) = limit.admit(now_ns()) {
                    tracing::warn!(key = %p.key_expr(), total = n,
                        "Zenoh refused a put ({more} more not logged): {e}");
                }
            }
        }
    }
}

/// Runs the bridge until `shutdown`; returns its totals.
pub fn run(cfg: &BridgeConfig, ns: &str, shutdown: &Shutdown) -> Result<BridgeTotals, RunError> {
    if cfg.nice > 0 {
        // SAFETY: setpriority(2) on this process (threads created later inherit it)
        let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, cfg.nice) };
        if r != 0 {
            tracing::warn!(
                nice = cfg.nice,
                "cannot lower the bridge's priority: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    // the session first: once the bridge's node is alive (what `perch up` waits for), its
    // endpoints listen
    let session = cfg.session.open()?;
    let node = PerchNode::new("bridge", ns)?;
    let mut sources = Vec::new();
    for (i, t) in cfg.topics.iter().enumerate() {
        sources.push(open_source(&node, *t, i, cfg.buffer)?);
    }
    let mut stats = StatsOutlet::new(&node, "bridge")?;
    let mut publishers = Vec::new();
    for t in &cfg.topics {
        let key = perch_remote::key(ns, *t);
        let p = session
            .declare_publisher(key.clone())
            .encoding(encoding(*t))
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| RunError::Declare {
                what: "publisher",
                key,
                cause: e.to_string(),
            })?;
        publishers.push(p);
    }
    let keys: Vec<(String, zenoh::bytes::Encoding)> = cfg
        .topics
        .iter()
        .map(|t| (perch_remote::key(ns, *t), encoding(*t)))
        .collect();
    let latest = Arc::new(Latest::new(keys.len()));
    let _latest_queryables = latest::serve(&session, &keys, &latest)?;
    let queue = Arc::new(DropOldest::new(cfg.queue));
    let counts = Arc::new(PublishCounts::default());
    let latency = Arc::new(Mutex::new(Figures::new("queue-to-put", 0)));
    let publisher = {
        let (q, c, l, n) = (
            queue.clone(),
            counts.clone(),
            latency.clone(),
            latest.clone(),
        );
        std::thread::Builder::new()
            .name("bridge-zenoh-put".into())
            .spawn(move || publish_loop(q, publishers, n, c, l))
            .map_err(RunError::Thread)?
    };
    let ops = Arc::new(OperatorCounts::default());
    let remote_ops = operator::serve(&session, ns, cfg.operator, ops.clone())?;
    tracing::info!(ns, session = %cfg.session.describe(), topics = cfg.topics.len(),
        operator = cfg.operator, authenticated = cfg.session.credentials.is_some(),
        "bridging the services over Zenoh");
    println!("bridge {}", cfg.session.describe());

    let ws = waitset()?;
    let _tick = ws
        .attach_interval(Duration::from_millis(cfg.poll_ms))
        .map_err(|e| WaitSetError::new("cannot attach the interval", e))?;
    let mut totals = BridgeTotals::default();
    let mut poll = Figures::new("poll", 0);
    let mut next_stats_ns = 0;
    while !shutdown.requested() {
        ws.wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| WaitSetError::new("waiting", e))?;
        let t0 = now_ns();
        let mut n = 0;
        for s in sources.iter_mut() {
            n += s.drain(&queue, &mut totals);
        }
        if n > 0 {
            poll.record(now_ns() - t0);
        }
        totals.dropped = queue.dropped();
        totals.published = counts.published.load(Ordering::Relaxed);
        totals.publish_errors = counts.errors.load(Ordering::Relaxed);
        totals.operator = ops.totals();
        let now = now_ns();
        if now >= next_stats_ns {
            next_stats_ns = now + 1_000_000_000;
            let put = latency.lock().unwrap_or_else(|p| p.into_inner()).clone();
            stats.publish(
                &[&poll, &put],
                &[
                    ("samples", totals.samples),
                    ("gaps", totals.gaps),
                    ("encode-errors", totals.encode_errors),
                    ("queue-dropped", totals.dropped),
                    ("published", totals.published),
                    ("publish-errors", totals.publish_errors),
                    ("operator-received", totals.operator.received),
                    ("operator-taken", totals.operator.taken),
                    ("operator-refused", totals.operator.refused),
                    ("operator-rejected", totals.operator.rejected),
                ],
            );
            tracing::debug!(?totals, queued = queue.len(), "bridge figures");
        }
    }
    queue.close();
    let _ = publisher.join();
    drop(remote_ops);
    let _ = session.close().wait();
    totals.operator = ops.totals();
    totals.published = counts.published.load(Ordering::Relaxed);
    tracing::info!(?totals, "bridge stopped");
    Ok(totals)
}
