//! The process: source -> [`Processor`] -> `mocap/frame`, with stats at 1 Hz.

use crate::config::{MocapConfig, SourceConfig, TimeChoice};
use crate::convert::FrameMapper;
use crate::pace::Event;
use crate::process::{Counters, Outcome, Processor};
use crate::recording::RecordingSource;
use crate::source::{LiveSource, ReplaySource, Source, SourceError};
use perch_common::{now_ns, Figures, IpcError, PerchNode, Shutdown, StatsOutlet};
use perch_ipc::{MocapFrame, Topic};
use perch_natnet::{BodyRef, NatNetVersion, Session, SessionConfig, SessionCounters};

/// The process name (node, stats topic).
pub const PROCESS: &str = "mocap";

/// The process could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The source could not be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// Its node or a service.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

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
    /// Datagrams dropped because they were not from the Motive server.
    pub foreign: u64,
    /// The command channel's counters (all 0 without one).
    pub session: SessionCounters,
}

/// The rigid-body id of a body that is given by name and not (yet) in MODELDEF: no frame
/// holds it, so the body is published invalid.
pub const UNRESOLVED_ID: i32 = -1;

/// What [`apply_session`] last applied, to log changes once.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Applied {
    revision: u64,
    ids: Option<[i32; 2]>,
    missing: Vec<String>,
}

/// Carries what the command session learnt into the processor: the decoder version, Motive's
/// clock, the echo clock offset (when `time` is [`TimeChoice::Echo`]) and the ids of bodies
/// given by name. Cheap when nothing changed (`applied` remembers the NatNet command
/// channel's revision it last applied).
pub fn apply_session(
    session: &Session,
    processor: &mut Processor,
    target: &BodyRef,
    follower: &BodyRef,
    time: TimeChoice,
    applied: &mut Applied,
) {
    if session.revision() == applied.revision && applied.ids.is_some() {
        return;
    }
    applied.revision = session.revision();
    processor.set_version(session.decoder_version());
    let m = processor.mapper_mut();
    m.set_clock_hz(session.clock_hz());
    m.set_clock_offset(match time {
        TimeChoice::Echo => session.clock().offset_ns(),
        TimeChoice::Latency => None,
    });
    let mut missing = Vec::new();
    let mut id = |b: &BodyRef| match b {
        BodyRef::Id(id) => *id,
        BodyRef::Name(n) => session.body_id(n).unwrap_or_else(|| {
            missing.push(n.clone());
            UNRESOLVED_ID
        }),
    };
    let ids = [id(target), id(follower)];
    if applied.ids != Some(ids) || (session.bodies().is_some() && applied.missing != missing) {
        if session.bodies().is_some() && !missing.is_empty() {
            tracing::warn!(
                ?missing,
                known = ?session.bodies(),
                "rigid bodies named in the config are not in Motive's MODELDEF: published invalid"
            );
        }
        if applied.ids.is_some() || session.bodies().is_some() {
            tracing::info!(target = ids[0], follower = ids[1], "rigid-body ids");
        }
    }
    applied.missing = missing;
    applied.ids = Some(ids);
    m.set_ids(ids[0], ids[1]);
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
    let shown = cfg
        .natnet_version
        .map_or_else(|| "(auto)".to_string(), |v| v.to_string());
    match &cfg.source {
        SourceConfig::Live {
            server,
            listen,
            multicast,
            command,
        } => {
            let session = command.as_ref().map(|c| {
                let mut s = SessionConfig::new(c.server, cfg.natnet_version, cfg.clock_hz);
                s.keepalive_ns = c.keepalive_ms * 1_000_000;
                s.echo_period_ns = c.echo_period_ms * 1_000_000;
                s
            });
            let s = match (listen, session) {
                (Some(l), None) => LiveSource::bind_pinned(*l, *multicast, *server)?,
                (Some(l), Some(c)) => {
                    LiveSource::bind_pinned(*l, *multicast, *server)?.with_command(c)?
                }
                (None, Some(c)) => LiveSource::command_only(c)?.pinned(*server),
                // the config refuses a live source with neither: nothing could arrive
                (None, None) => return Err(SourceError::NothingToListen),
            };
            tracing::info!(
                listen = ?s.local_addr(),
                multicast = ?multicast,
                server = %server.data_addr(),
                command = ?command.as_ref().map(|c| c.server),
                command_socket = ?s.command_addr(),
                "listening for NatNet {shown} frames",
            );
            Ok((Source::Live(s), cfg.clock_hz))
        }
        SourceConfig::Recording {
            file,
            pace,
            looping,
        } => {
            let s = RecordingSource::open(file, *pace, *looping)?;
            tracing::info!(
                file = %file.display(),
                frames = s.len(),
                span_s = s.span_ns() as f64 * 1e-9,
                pace = ?pace,
                looping,
                "replaying the mocap frames of a perch recording",
            );
            Ok((Source::Recording(s), cfg.clock_hz))
        }
        SourceConfig::Replay {
            file,
            pace,
            looping,
        } => {
            let version = cfg.natnet_version.unwrap_or(NatNetVersion::V3_0);
            let s = ReplaySource::open(file, *pace, *looping, version)?;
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
                "replaying NatNet {shown} frames",
            );
            Ok((Source::Replay(s), clock))
        }
    }
}

/// At the end of a replay: keeps the ports open for `linger_ms` (or until a stop is asked)
/// so that a subscriber still connecting receives what was published, running `tick` every
/// 10 ms meanwhile (the stats keep coming).
fn linger(linger_ms: u64, shutdown: &Shutdown, mut tick: impl FnMut()) {
    tracing::info!(
        linger_ms,
        "end of the source: the ports stay open {linger_ms} ms for late subscribers"
    );
    let until = now_ns() + linger_ms * 1_000_000;
    while !shutdown.requested() && now_ns() < until {
        tick();
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Runs the process until `shutdown` or the end of a replay (plus
/// `replay_end_linger_ms`): publishes one [`MocapFrame`] per
/// new frame on `mocap/frame` of namespace `ns`, its stats on `mocap/stats` and its
/// configuration's facts on `mocap/facts` (1 Hz each).
pub fn run(cfg: &MocapConfig, ns: &str, shutdown: &Shutdown) -> Result<RunSummary, RunError> {
    let (mut source, clock_hz) = open_source(cfg)?;
    let node = PerchNode::new(PROCESS, ns)?;
    let mut outlet = node.outlet::<MocapFrame>(Topic::Frame)?;
    let mut stats = StatsOutlet::new(&node, PROCESS)?;
    let mut facts = crate::facts::FactsOutlet::new(&node, cfg)?;
    let mut decode = Figures::new("decode", 0);
    let fixed = |b: &BodyRef| match b {
        BodyRef::Id(id) => *id,
        BodyRef::Name(_) => UNRESOLVED_ID,
    };
    let mapper = FrameMapper::new(
        fixed(&cfg.target),
        fixed(&cfg.follower),
        cfg.up_axis,
        clock_hz,
    );
    let mut processor = match cfg.natnet_version {
        Some(v) => Processor::new(v, mapper),
        None => Processor::unversioned(mapper),
    };
    let mut applied = Applied::default();
    let mut unversioned_log = RateLimit::default();
    let mut malformed_log = RateLimit::default();
    let mut publish_errors = 0u64;
    let mut first = true;
    while !shutdown.requested() {
        // the source returns at once after the session learnt something: apply it first
        if let Some(s) = source.session() {
            apply_session(
                s,
                &mut processor,
                &cfg.target,
                &cfg.follower,
                cfg.time_source,
                &mut applied,
            );
        }
        // (the outcome, its receive time, the datagram's length: 0 for a recorded frame)
        let step = match source.poll() {
            Event::Datagram { bytes, receive_ns } => Some((
                processor.process(bytes, receive_ns),
                receive_ns,
                bytes.len(),
            )),
            Event::Frame(f) => Some((processor.replayed(f), f.receive_ns, 0)),
            Event::Idle => None,
            Event::End => {
                linger(cfg.end_linger_ms, shutdown, || {
                    facts.maybe_publish(now_ns());
                    stats.maybe_publish(
                        &mut [&mut decode],
                        &stat_counters(&processor, source.session(), source.foreign()),
                    );
                });
                break;
            }
        };
        if let Some((outcome, receive_ns, len)) = step {
            match outcome {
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
                            len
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
                Outcome::Unversioned => {
                    if let Some(held) = unversioned_log.allow(now_ns()) {
                        tracing::warn!(
                            unversioned = processor.counters().unversioned,
                            held_back = held,
                            "frame dropped: natnet_version = \"auto\" and no SERVERINFO with a supported version yet"
                        );
                    }
                }
            }
        }
        if processor.take_models_changed() {
            if let Some(s) = source.session_mut() {
                tracing::info!("Motive's tracked models changed: asking for MODELDEF");
                s.request_model(now_ns());
            }
        }
        facts.maybe_publish(now_ns());
        stats.maybe_publish(
            &mut [&mut decode],
            &stat_counters(&processor, source.session(), source.foreign()),
        );
    }
    stats.publish(
        &[&decode],
        &stat_counters(&processor, source.session(), source.foreign()),
    );
    let session = source.session().map(|s| s.counters()).unwrap_or_default();
    let c = processor.counters();
    tracing::info!(
        datagrams = c.datagrams,
        frames = c.frames,
        malformed = c.malformed,
        rejected = %c.rejected.summary(),
        gaps = c.gaps,
        duplicates = c.duplicates,
        out_of_order = c.out_of_order,
        unversioned = c.unversioned,
        timed_echo = c.timed_echo,
        timed_latency = c.timed_latency,
        foreign = source.foreign(),
        session = ?session,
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
        foreign: source.foreign(),
        session,
    })
}

/// The stats counters (at most 24 fit a stats message): the processor's, `foreign` (datagrams
/// not from the Motive server, dropped), then the command
/// channel's (`connects`, `version-mismatch`, `model-defs`, `echoes`, `echo-bound-us`: half
/// the round trip of the echo sample in use, the bound of the clock offset's error). The
/// refused echoes are in [`RunSummary::session`] and the exit log.
pub fn stat_counters(
    processor: &Processor,
    session: Option<&Session>,
    foreign: u64,
) -> Vec<(&'static str, u64)> {
    let mut v = processor.counters().as_stats().to_vec();
    v.push(("foreign", foreign));
    if let Some(s) = session {
        let c = s.counters();
        v.extend([
            ("connects", c.connects),
            ("version-mismatch", c.version_mismatches),
            ("model-defs", c.model_defs),
            ("echoes", c.echoes),
            (
                "echo-bound-us",
                s.clock().bound_ns().map_or(0, |b| b / 1000),
            ),
        ]);
    }
    v
}
