//! Logging, with the WebSocket server's complaints about clients counted and rate-limited.
//!
//! The SDK logs an error for every message a client sends that it cannot parse (and answers
//! that client with an error status): one line per message, so a broken or hostile client
//! could fill the log. Those events are taken out of the log, counted ([`client_rejections`])
//! and reported by the process at most once per [`REPORT_EVERY_NS`] with the latest reason;
//! so are the bad requests to the operator services ([`count_rejection`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Metadata, Subscriber};
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::EnvFilter;

/// Rejections are reported at most this often, ns.
pub const REPORT_EVERY_NS: u64 = 10_000_000_000;

static REJECTED: AtomicU64 = AtomicU64::new(0);
static LATEST: Mutex<String> = Mutex::new(String::new());

/// The client messages the WebSocket server rejected so far, and the latest reason.
pub fn client_rejections() -> (u64, String) {
    let latest = LATEST.lock().map(|s| s.clone()).unwrap_or_default();
    (REJECTED.load(Ordering::Relaxed), latest)
}

/// Counts one client message rejected here (a bad request to an operator service), as the
/// server's own complaints are: `reason` is reported with the next [`RejectionReport`].
pub fn count_rejection(reason: &str) {
    REJECTED.fetch_add(1, Ordering::Relaxed);
    if let Ok(mut l) = LATEST.lock() {
        // a client's bytes can be long: keep the start
        l.clear();
        l.extend(reason.chars().take(200));
    }
}

/// The SDK's per-message complaint about a client (an unparsable or unexpected message).
fn is_client_complaint(m: &Metadata<'_>) -> bool {
    *m.level() == Level::ERROR
        && m.target()
            .starts_with("foxglove::websocket::connected_client")
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

/// Counts the complaints.
struct Counter;

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        if is_client_complaint(event.metadata()) {
            let mut m = Message(String::new());
            event.record(&mut m);
            count_rejection(&m.0);
        }
    }
}

/// Starts logging as every perch process does (stderr, `RUST_LOG` or `level`, else info;
/// warnings and errors published on `view/log`), with the server's complaints about clients
/// counted instead of written or published.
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
        .with_filter(tracing_subscriber::filter::filter_fn(|m| {
            !is_client_complaint(m)
        }))
        .with_filter(filter);
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(
            perch_common::log_layer().with_filter(tracing_subscriber::filter::filter_fn(|m| {
                !is_client_complaint(m)
            })),
        )
        .with(Counter)
        .try_init();
}

/// Reports new rejections, at most once per [`REPORT_EVERY_NS`].
#[derive(Debug, Default)]
pub struct RejectionReport {
    reported: u64,
    last_ns: u64,
}

impl RejectionReport {
    /// Logs a warning when rejections came since the last report and the last one is old
    /// enough; returns the total so far.
    pub fn maybe_report(&mut self, now_ns: u64) -> u64 {
        let (n, latest) = client_rejections();
        if n > self.reported && (self.last_ns == 0 || now_ns >= self.last_ns + REPORT_EVERY_NS) {
            tracing::warn!(
                total = n,
                "rejected {} malformed or unexpected client message(s) (each answered with an \
                 error status; reported at most every {} s); the latest: {latest}",
                n - self.reported,
                REPORT_EVERY_NS / 1_000_000_000
            );
            self.reported = n;
            self.last_ns = now_ns;
        }
        n
    }
}
