//! The process: source -> [`Processor`] -> `mocap/frame`, with stats at 1 Hz.

use crate::config::{MocapConfig, SourceConfig};
use crate::convert::FrameMapper;
use crate::process::{Counters, Outcome, Processor};
use crate::source::{Event, LiveSource, ReplaySource, Source, SourceError};
use perch_common::{now_ns, Figures, NodeError, PerchNode, Shutdown, StatsOutlet};
use perch_ipc::{MocapFrame, OpenError, Topic};

/// The process name (node, stats topic).
pub const PROCESS: &str = "mocap";

/// The process could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The source could not be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The iceoryx2 node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A service could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSummary {
    /// The counters.
    pub counters: Counters,
    /// Receive-to-publish latency, median, ns.
    pub decode_p50_ns: u64,
    /// Receive-to-publish latency, 99th percentile, ns.
    pub decode_p99_ns: u64,
    /// Receive-to-publish latency, maximum, ns.
    pub decode_max_ns: u64,
    /// Publications that failed (logged).
    pub publish_errors: u64,
}

/// Logs at most once a second, counting what it held back.
#[derive(Debug, Default)]
pub struct RateLimit {
    next_ns: u64,
    held: u64,
}

impl RateLimit {
    /// True when a message may be logged now; the count of messages held back since the last
    /// one is returned with it.
    pub fn allow(&mut self, now_ns: u64) -> Option<u64> {
        if now_ns >= self.next_ns {
            self.next_ns = now_ns + 1_000_000_000;
            let held = self.held;
            self.held = 0;
            Some(held)
        } else {
            self.held += 1;
            None
        }
    }
}

/// Opens the configured source. For a replay, the capture's own SERVERINFO clock wins over
/// `clock_hz` when they differ (the capture is the authority on the server that recorded it).
pub fn open_source(cfg: &MocapConfig) -> Result<(Source, u64), SourceError> {
    match &cfg.source {
        SourceConfig::Live { listen, multicast } => {
            let s = LiveSource::bind(*listen, *multicast)?;
            tracing::info!(
                listen = %s.local_addr().map_or_else(|| listen.to_string(), |a| a.to_string()),
                multicast = ?multicast,
                "listening for NatNet {} frames",
                cfg.natnet_version
            );
            Ok((Source::Live(s), cfg.clock_hz))
        }
        SourceConfig::Replay {
            file,
            pace,
            looping,
        } => {
            let s = ReplaySource::open(file, *pace, *looping, cfg.natnet_version)?;
            let mut clock = cfg.clock_hz;
            if let Some(c) = s
                .server_info()
                .and_then(|i| i.stream.as_ref())
                .map(|s| s.clock_hz)
            {
                if c != clock {
                    tracing::warn!(
                        "the capture's SERVERINFO gives a {c} Hz clock, the config {clock} Hz: using the capture's"
                    );
                    clock = c;
                }
            }
            tracing::info!(
                file = %file.display(),
                frames = s.len(),
                span_s = s.span_ns() as f64 * 1e-9,
                pace = ?pace,
                looping,
                "replaying NatNet {} frames",
                cfg.natnet_version
            );
            Ok((Source::Replay(s), clock))
        }
    }
}

/// Runs the process until `shutdown` or the end of a replay: publishes one [`MocapFrame`] per
/// new frame on `mocap/frame` of namespace `ns` and its stats on `mocap/stats`.
pub fn run(cfg: &MocapConfig, ns: &str, shutdown: &Shutdown) -> Result<RunSummary, RunError> {
    let (mut source, clock_hz) = open_source(cfg)?;
    let node = PerchNode::new(PROCESS, ns)?;
    let mut outlet = node.outlet::<MocapFrame>(Topic::Frame)?;
    let mut stats = StatsOutlet::new(&node, PROCESS)?;
    let mut decode = Figures::new("decode", 0);
    let mut processor = Processor::new(
        cfg.natnet_version,
        FrameMapper::new(
            cfg.target_body_id,
            cfg.follower_body_id,
            cfg.up_axis,
            clock_hz,
        ),
    );
    let mut malformed_log = RateLimit::default();
    let mut publish_errors = 0u64;
    let mut first = true;
    while !shutdown.requested() {
        match source.poll() {
            Event::Datagram { bytes, receive_ns } => match processor.process(bytes, receive_ns) {
                Outcome::Frame(frame) => {
                    let mut publish_ns = 0;
                    // (a struct update `..frame` here trips a rustc 1.95 ICE)
                    let mut out = frame;
                    let r = outlet.publish(|seq, now| {
                        publish_ns = now;
                        out.seq = seq;
                        out.publish_ns = now;
                        out
                    });
                    match r {
                        Ok(_) => decode.record(publish_ns.saturating_sub(receive_ns)),
                        Err(e) => {
                            publish_errors += 1;
                            if publish_errors.is_power_of_two() {
                                tracing::warn!("{e} ({publish_errors} times so far)");
                            }
                        }
                    }
                    if first {
                        first = false;
                        tracing::info!(frame = frame.frame_number, "first frame published");
                    }
                }
                Outcome::Malformed(e) => {
                    if let Some(held) = malformed_log.allow(now_ns()) {
                        tracing::warn!(
                            malformed = processor.counters().malformed,
                            held_back = held,
                            "malformed datagram ({} bytes) dropped: {e}",
                            bytes.len()
                        );
                    }
                }
                Outcome::Duplicate { frame_number, last } => {
                    tracing::debug!(
                        frame_number,
                        last,
                        "frame not newer than the last: not published"
                    );
                }
                Outcome::Other { id, clock_hz } => {
                    tracing::debug!(id, ?clock_hz, "non-frame NatNet message on the data port");
                }
            },
            Event::Idle => {}
            Event::End => {
                tracing::info!("end of the capture");
                break;
            }
        }
        stats.maybe_publish(&[&decode], &processor.counters().as_stats());
    }
    stats.publish(&[&decode], &processor.counters().as_stats());
    let c = processor.counters();
    tracing::info!(
        datagrams = c.datagrams,
        frames = c.frames,
        malformed = c.malformed,
        gaps = c.gaps,
        duplicates = c.duplicates,
        decode_p50_us = decode.quantile(0.5) as f64 / 1e3,
        decode_p99_us = decode.quantile(0.99) as f64 / 1e3,
        "mocap stopped"
    );
    Ok(RunSummary {
        counters: c,
        decode_p50_ns: decode.quantile(0.5),
        decode_p99_ns: decode.quantile(0.99),
        decode_max_ns: decode.quantile(1.0),
        publish_errors,
    })
}
