//! Logging through tracing: one line per event on stderr, and every warning and error also
//! published on the process's `<process>/log` service ([`LogLayer`], [`start_log_service`]),
//! so a recording and the live view show them.
//!
//! ## How a warning is published, and why so
//! The layer runs on the thread that logs (possibly the 100 Hz loop), so it only formats the
//! line into a fixed-size [`LogLine`] and hands it to a bounded channel with `try_send`; a
//! background thread owns its own iceoryx2 node and publisher and does the publishing (a loan,
//! a send and a notification, i.e. system calls, per line). iceoryx2's `ipc` ports are not
//! `Send`, so the process's own node could not be used from the layer anyway, and the loop
//! never waits on another thread's lock or a socket. Nothing blocks or panics: a full channel,
//! a missing service or a failed publish loses the line and counts it. At most
//! [`LOG_LINES_PER_S`] lines per second go out ([`LogRateLimit`]); the lines lost before one
//! that gets through are carried in its `dropped` count. The layer does not recurse: an event
//! logged while it is at work on the same thread (or by the publishing thread) goes to stderr
//! only.

use perch_ipc::{LogLevel, LogLine, Topic};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Mutex;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::EnvFilter;

/// The most log lines a process publishes per second.
pub const LOG_LINES_PER_S: u32 = 10;

/// Lines waiting for the publishing thread at most (more are lost and counted).
const LOG_QUEUE: usize = 64;

/// Starts logging. The level is `RUST_LOG` when set, else `level` (e.g. from `--log-level`),
/// else `info`. Warnings and errors also go to [`LogLayer`] (published once
/// [`start_log_service`] runs). Safe to call twice (the second call does nothing).
pub fn init_logging(level: Option<&str>) {
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.is_empty() => EnvFilter::new(v),
        _ => EnvFilter::new(level.unwrap_or("info")),
    };
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(true)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .compact()
        .with_filter(filter);
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(log_layer())
        .try_init();
}

/// The [`LogLayer`], filtered to warnings and errors (whatever stderr's level), for a process
/// that builds its own subscriber.
pub fn log_layer<S>() -> tracing_subscriber::filter::Filtered<LogLayer, LevelFilter, S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    LogLayer.with_filter(LevelFilter::WARN)
}

/// At most `per_s` lines in each second (a window opens at the first line after the previous
/// one closed); the lines refused are counted and handed to the next line admitted.
#[derive(Debug, Clone)]
pub struct LogRateLimit {
    per_s: u32,
    window_ns: u64,
    sent: u32,
    dropped: u32,
}

impl LogRateLimit {
    /// A limit of `per_s` lines per second.
    pub fn new(per_s: u32) -> Self {
        Self {
            per_s,
            window_ns: 0,
            sent: 0,
            dropped: 0,
        }
    }
    /// A line at `now_ns`: `Some(lines refused since the last admitted one)` when it may go
    /// out, `None` (and counted) when it may not.
    pub fn admit(&mut self, now_ns: u64) -> Option<u32> {
        if self.sent == 0 || now_ns >= self.window_ns.saturating_add(1_000_000_000) {
            self.window_ns = now_ns;
            self.sent = 0;
        }
        if self.sent < self.per_s {
            self.sent += 1;
            Some(std::mem::take(&mut self.dropped))
        } else {
            self.dropped = self.dropped.saturating_add(1);
            None
        }
    }
}

struct Sink {
    tx: SyncSender<LogLine>,
    process: &'static str,
    limit: LogRateLimit,
}

/// Where the layer sends lines: set by [`start_log_service`], cleared when its guard drops.
static SINK: Mutex<Option<Sink>> = Mutex::new(None);

/// Lines lost after the rate limit (queue full, publish failed), for the next line's count.
static LOST: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// True while this thread is inside the layer, and always on the publishing thread.
    static BUSY: Cell<bool> = const { Cell::new(false) };
}

fn lose(n: u64) {
    LOST.fetch_add(n, Ordering::Relaxed);
}

/// The `tracing` layer that hands WARN and ERROR events to the log service (see the module
/// docs). Without [`start_log_service`] it does nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogLayer;

struct Busy;

impl Busy {
    fn enter() -> Option<Busy> {
        BUSY.try_with(|b| (!b.replace(true)).then_some(Busy))
            .ok()
            .flatten()
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        let _ = BUSY.try_with(|b| b.set(false));
    }
}

impl<S: Subscriber> Layer<S> for LogLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let level = match *meta.level() {
            Level::ERROR => LogLevel::Error,
            Level::WARN => LogLevel::Warn,
            _ => return,
        };
        let Some(_busy) = Busy::enter() else {
            return;
        };
        let now = crate::now_ns();
        let (tx, process, dropped) = {
            let mut guard = match SINK.lock() {
                Ok(g) => g,
                Err(p) => p.into_inner(),
            };
            let Some(sink) = guard.as_mut() else {
                return;
            };
            let Some(dropped) = sink.limit.admit(now) else {
                return;
            };
            (sink.tx.clone(), sink.process, dropped)
        };
        let mut text = Capped::default();
        event.record(&mut text);
        let lost = LOST.swap(0, Ordering::Relaxed);
        let mut line = LogLine::new(level, process, meta.target(), &text.0)
            .with_location(meta.file().unwrap_or(""), meta.line().unwrap_or(0));
        line.event_ns = now;
        line.dropped = dropped.saturating_add(u32::try_from(lost).unwrap_or(u32::MAX));
        match tx.try_send(line) {
            Ok(()) => {}
            Err(TrySendError::Full(l) | TrySendError::Disconnected(l)) => {
                lose(1 + u64::from(l.dropped));
            }
        }
    }
}

/// The message then ` key=value` per field, as the compact stderr line has them, kept to what
/// a [`LogLine`] holds.
#[derive(Default)]
struct Capped(String);

impl std::fmt::Write for Capped {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let room = perch_ipc::LOG_MESSAGE_BYTES.saturating_sub(self.0.len());
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.0.push_str(&s[..n]);
        Ok(())
    }
}

impl Visit for Capped {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        use std::fmt::Write;
        if self.0.len() >= perch_ipc::LOG_MESSAGE_BYTES {
            return;
        }
        let _ = if field.name() == "message" {
            if self.0.is_empty() {
                write!(self, "{value:?}")
            } else {
                // fields seen first: the message goes in front
                let rest = std::mem::take(&mut self.0);
                let _ = write!(self, "{value:?}");
                self.write_str(&rest)
            }
        } else {
            write!(self, " {}={value:?}", field.name())
        };
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.record_debug(field, &format_args!("{value}"));
        } else {
            // quoted, as on stderr
            self.record_debug(field, &value);
        }
    }
}

/// Publishing a process's log lines; stops (after publishing what is queued) when dropped.
#[derive(Debug)]
pub struct LogService {
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Starts publishing the warnings and errors of `process` (e.g. `mocap`) on
/// `perch/v1/<ns>/<process>/log`: a thread with its own node (`perch-<ns>-<process>-log`)
/// publishes what [`LogLayer`] queues. Without it (or after its guard is dropped) the layer
/// does nothing. A failure to open the service is logged on stderr and the lines are lost.
pub fn start_log_service(process: &'static str, ns: &str) -> LogService {
    let (tx, rx) = sync_channel::<LogLine>(LOG_QUEUE);
    let ns = ns.to_string();
    let thread = std::thread::Builder::new()
        .name("log".into())
        .spawn(move || publish_lines(process, &ns, rx));
    let thread = match thread {
        Ok(t) => t,
        Err(e) => {
            tracing::warn!("cannot start the thread that publishes the log: {e}");
            return LogService { thread: None };
        }
    };
    let mut guard = match SINK.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    };
    *guard = Some(Sink {
        tx,
        process,
        limit: LogRateLimit::new(LOG_LINES_PER_S),
    });
    LogService {
        thread: Some(thread),
    }
}

fn publish_lines(process: &'static str, ns: &str, rx: Receiver<LogLine>) {
    // this thread's own events go to stderr only
    let _ = BUSY.try_with(|b| b.set(true));
    let node = match crate::PerchNode::new(&format!("{process}-log"), ns) {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!("warnings are not published: {e}");
            return;
        }
    };
    let mut outlet = match node.outlet::<LogLine>(Topic::Log(process)) {
        Ok(o) => o,
        Err(e) => {
            tracing::warn!("warnings are not published: {e}");
            return;
        }
    };
    while let Ok(line) = rx.recv() {
        if outlet
            .publish(|seq, publish_ns| {
                let mut l = line;
                l.seq = seq;
                l.publish_ns = publish_ns;
                l
            })
            .is_err()
        {
            lose(1 + u64::from(line.dropped));
        }
    }
}

impl Drop for LogService {
    fn drop(&mut self) {
        // the sender goes, so the thread ends once it has published what is queued
        let sink = match SINK.lock() {
            Ok(mut g) => g.take(),
            Err(p) => p.into_inner().take(),
        };
        drop(sink);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_n_per_second_and_the_excess_is_counted_in_the_next_line() {
        let mut r = LogRateLimit::new(3);
        let s = 1_000_000_000;
        assert_eq!(r.admit(s), Some(0));
        assert_eq!(r.admit(s + 1), Some(0));
        assert_eq!(r.admit(s + 2), Some(0));
        for i in 0..12 {
            assert_eq!(r.admit(s + 10 + i), None);
        }
        // still in the first second
        assert_eq!(r.admit(s + s / 2), None);
        // a new second: the 13 refused are announced once
        assert_eq!(r.admit(2 * s), Some(13));
        assert_eq!(r.admit(2 * s + 1), Some(0));
        assert_eq!(r.admit(2 * s + 2), Some(0));
        assert_eq!(r.admit(2 * s + 3), None);
        // a quiet gap: a window opens at the next line
        assert_eq!(r.admit(10 * s), Some(1));
    }

    #[test]
    fn the_text_is_the_message_then_the_fields_and_is_capped() {
        use std::fmt::Write;
        let mut c = Capped::default();
        let long = "é".repeat(300);
        let _ = c.write_str(&long);
        assert!(c.0.len() <= perch_ipc::LOG_MESSAGE_BYTES);
        assert!(c.0.len() >= perch_ipc::LOG_MESSAGE_BYTES - 1);
        assert!(long.starts_with(&c.0));
    }
}
