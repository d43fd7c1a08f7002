//! The view process: the pipeline's services polled into the Foxglove WebSocket server.

use crate::logging::RejectionReport;
use crate::operator::{self, OperatorCounts};
use crate::ViewConfig;
use foxglove::{PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use iceoryx2::prelude::*;
use perch_channels::{
    recorded_channels, Derived, Recordable, Scene, SeqEvent, SeqTracker, WELL_KNOWN,
};
use perch_common::{
    now_ns, waitset, Figures, IpcError, PerchNode, Reader, Shutdown, StatsOutlet, WaitSetError,
};
use perch_ipc::{
    ArenaFault, ArenaTruth, Command, LogLine, MocapFrame, OpenError, OperatorRequest, ProcessStats,
    Setpoint, SupervisorStatus, Topic, VehicleStatus, Verdict,
};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

/// Running the view failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Its node, a service or the WaitSet.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The WebSocket server could not start (the address is taken, or not this machine's).
    #[error("cannot serve the Foxglove WebSocket protocol on {addr}: {cause}")]
    Serve {
        /// The bind address.
        addr: String,
        /// Why.
        cause: String,
    },
    /// A channel of the server could not be created.
    #[error("cannot create the channel {topic}: {cause}")]
    Channel {
        /// Its topic.
        topic: String,
        /// Why.
        cause: String,
    },
}
perch_common::wraps_ipc_error!(RunError::Ipc);

/// What the view counted, published on `view/stats` every second.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ViewTotals {
    /// Samples read from the services.
    pub samples: u64,
    /// Samples a full subscriber buffer pushed out before the view read them.
    pub gaps: u64,
    /// Messages handed to the server (perch and well-known channels).
    pub sent: u64,
    /// Client messages the server rejected.
    pub rejected: u64,
}

/// One service: its subscriber (no listener: publishers send the view no notifications) and
/// its channel on the server.
trait Source {
    /// Moves every buffered sample to the server (when a client subscribed) and into the
    /// scene; returns how many.
    fn drain(
        &mut self,
        scene: &mut Scene,
        derived: &mut Vec<Derived>,
        totals: &mut ViewTotals,
        lag: &mut Figures,
    ) -> usize;
}

struct ReaderSource<T: Recordable> {
    reader: Reader<T>,
    channel: Arc<RawChannel>,
    seq: SeqTracker,
    name: String,
}

impl<T: Recordable> Source for ReaderSource<T> {
    fn drain(
        &mut self,
        scene: &mut Scene,
        derived: &mut Vec<Derived>,
        totals: &mut ViewTotals,
        lag: &mut Figures,
    ) -> usize {
        let mut n = 0;
        let now = now_ns();
        while let Some(msg) = self.reader.next() {
            n += 1;
            if let Some(s) = msg.seq() {
                if let SeqEvent::Gap { missing, .. } = self.seq.observe(s) {
                    totals.gaps += missing;
                    if totals.gaps.is_power_of_two() {
                        tracing::warn!(channel = %self.name, total = totals.gaps,
                            "samples pushed out of the view's buffer before it read them");
                    }
                }
            }
            let p = msg.publish_ns();
            if p != 0 {
                lag.record(now.saturating_sub(p));
            }
            if self.channel.has_sinks() {
                if let Ok(json) = serde_json::to_vec(&msg) {
                    let log_ns = if p != 0 { p } else { now };
                    self.channel
                        .log_with_meta(&json, PartialMetadata::with_log_time(log_ns));
                    totals.sent += 1;
                }
            }
            msg.observe(scene, derived);
        }
        totals.samples += n as u64;
        n
    }
}

fn source<T: Recordable>(
    node: &PerchNode,
    topic: Topic,
    buffer: usize,
    channel: Arc<RawChannel>,
) -> Result<Box<dyn Source>, OpenError> {
    Ok(Box::new(ReaderSource::<T> {
        reader: node.reader_buffered::<T>(topic, buffer)?,
        channel,
        seq: SeqTracker::default(),
        name: perch_channels::channel_name(topic),
    }))
}

fn raw_channel(
    ctx: &Arc<foxglove::Context>,
    topic: &str,
    schema_name: &str,
    schema: &str,
) -> Result<Arc<RawChannel>, RunError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(
            schema_name,
            "jsonschema",
            schema.as_bytes().to_vec(),
        ))
        .build_raw()
        .map_err(|e| RunError::Channel {
            topic: topic.to_string(),
            cause: e.to_string(),
        })
}

/// The running server and the runtime that drives it.
struct Server {
    handle: Option<WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_millis(500));
        }
    }
}

fn serve(
    cfg: &ViewConfig,
    ctx: &Arc<foxglove::Context>,
    services: Vec<foxglove::websocket::service::Service>,
) -> Result<Server, RunError> {
    let addr = cfg.bind.clone();
    let fail = |cause: String| RunError::Serve {
        addr: addr.clone(),
        cause,
    };
    let sock = cfg
        .addr()
        .ok_or_else(|| fail("not an IP:PORT".to_string()))?;
    // one worker thread: the server moves a few hundred kB/s at most
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("perch-view-ws")
        .enable_all()
        .build()
        .map_err(|e| fail(format!("cannot start its runtime: {e}")))?;
    let handle = WebSocketServer::new()
        .name("perch")
        .bind(sock.ip().to_string(), sock.port())
        .context(ctx)
        .message_backlog_size(cfg.backlog)
        .services(services)
        .tokio_runtime(runtime.handle())
        .start_blocking()
        .map_err(|e| fail(e.to_string()))?;
    Ok(Server {
        handle: Some(handle),
        runtime: Some(runtime),
    })
}

/// Runs the view until `shutdown`; returns its totals.
pub fn run(cfg: &ViewConfig, ns: &str, shutdown: &Shutdown) -> Result<ViewTotals, RunError> {
    if !cfg.enabled {
        tracing::info!("[view] enabled = false: not serving");
        return Ok(ViewTotals::default());
    }
    if cfg.nice > 0 {
        // SAFETY: setpriority(2) on this process (threads created later inherit it)
        let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, cfg.nice) };
        if r != 0 {
            tracing::warn!(
                nice = cfg.nice,
                "cannot lower the view's priority: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    let node = PerchNode::new("view", ns)?;
    let ctx = foxglove::Context::new();
    let mut sources = Vec::new();
    for c in recorded_channels() {
        let ch = raw_channel(&ctx, &c.name, c.schema_name, &c.schema)?;
        let b = cfg.buffer;
        sources.push(match c.topic {
            Topic::Frame => source::<MocapFrame>(&node, c.topic, b, ch),
            Topic::Setpoint => source::<Setpoint>(&node, c.topic, b, ch),
            Topic::Verdict => source::<Verdict>(&node, c.topic, b, ch),
            Topic::Command => source::<Command>(&node, c.topic, b, ch),
            Topic::Vehicles => source::<VehicleStatus>(&node, c.topic, b, ch),
            Topic::Operator => source::<OperatorRequest>(&node, c.topic, b, ch),
            Topic::Truth => source::<ArenaTruth>(&node, c.topic, b, ch),
            Topic::SupervisorStatus => source::<SupervisorStatus>(&node, c.topic, b, ch),
            Topic::Fault => source::<ArenaFault>(&node, c.topic, b, ch),
            Topic::Log(_) => source::<LogLine>(&node, c.topic, b, ch),
            // the channel list holds nothing else (see perch_channels::recorded_channels)
            _ => source::<ProcessStats>(&node, c.topic, b, ch),
        }?);
    }
    let well_known: Vec<Arc<RawChannel>> = WELL_KNOWN
        .iter()
        .map(|w| raw_channel(&ctx, w.topic(), w.schema_name(), w.schema()))
        .collect::<Result<_, _>>()?;
    let mut stats = StatsOutlet::new(&node, "view")?;
    let counts = Arc::new(OperatorCounts::default());
    let services = if cfg.operator {
        operator::services(ns, &counts)
    } else {
        Vec::new()
    };
    let n_services = services.len();
    let server = serve(cfg, &ctx, services)?;
    let url = format!("ws://{}", cfg.bind);
    tracing::info!(ns, %url, channels = sources.len() + well_known.len(), services = n_services,
        "serving the Foxglove WebSocket protocol (Foxglove: Open connection, Foxglove WebSocket, {url})");
    if cfg.operator {
        tracing::info!(
            remote = cfg.operator_remote,
            "[view] operator = true: the operator's actions are Foxglove services ({})",
            operator::SERVICES.map(|(_, name)| name).join(", ")
        );
    }
    println!("view {url}");

    let ws = waitset()?;
    let _tick = ws
        .attach_interval(Duration::from_millis(cfg.poll_ms))
        .map_err(|e| WaitSetError::new("cannot attach the interval", e))?;
    let mut scene = Scene::new(cfg.geometry.clone(), cfg.rates());
    let mut derived = Vec::new();
    let mut totals = ViewTotals::default();
    let mut lag = Figures::new("lag", 0);
    let mut poll = Figures::new("poll", 0);
    let mut report = RejectionReport::default();
    while !shutdown.requested() {
        ws.wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| WaitSetError::new("waiting", e))?;
        let t0 = now_ns();
        // nothing is built for a channel no client subscribed to
        for (i, ch) in well_known.iter().enumerate() {
            scene.interest[i] = ch.has_sinks();
        }
        let mut n = 0;
        for s in sources.iter_mut() {
            n += s.drain(&mut scene, &mut derived, &mut totals, &mut lag);
            for d in derived.drain(..) {
                well_known[d.channel as usize]
                    .log_with_meta(&d.json, PartialMetadata::with_log_time(d.log_ns));
                totals.sent += 1;
            }
        }
        let now = now_ns();
        if n > 0 {
            poll.record(now - t0);
        }
        totals.rejected = report.maybe_report(now);
        let clients = server.handle.as_ref().map_or(0, |h| h.client_count()) as u64;
        stats.maybe_publish(
            &mut [&mut lag, &mut poll],
            &[
                ("clients", clients),
                ("samples", totals.samples),
                ("gaps", totals.gaps),
                ("sent", totals.sent),
                ("client-rejected", totals.rejected),
                ("operator-calls", counts.calls.load(Ordering::Relaxed)),
                ("operator-taken", counts.taken.load(Ordering::Relaxed)),
                ("operator-refused", counts.refused.load(Ordering::Relaxed)),
            ],
        );
    }
    drop(server);
    tracing::info!(
        samples = totals.samples,
        gaps = totals.gaps,
        sent = totals.sent,
        rejected = totals.rejected,
        "view stopped"
    );
    Ok(totals)
}
