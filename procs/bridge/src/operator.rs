//! Remote operator requests: queries on `perch/v1/<ns>/operator`, refused unless
//! `[bridge] operator = true`, else forwarded through [`perch_operator`] (the path of the
//! `perch` commands) on a thread of their own; the reply is the acknowledgement.
//!
//! The Zenoh callback only reads and checks the query and hands it on (a bounded channel of
//! [`PENDING`] requests; a request beyond them is refused at once): it never waits for the
//! pipeline, so Zenoh's own threads are never held. An abort has a lane and a thread of its
//! own: it never waits behind a start or a land that is waiting for its acknowledgements.

use perch_common::{now_ns, LogRateLimit, PerchNode};
use perch_ipc::{FeedForward, Law, OperatorOp};
use perch_remote::{RemoteAnswer, RemoteRequest};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use zenoh::query::Query;
use zenoh::Wait;

/// Requests waiting for the operator thread at most.
pub const PENDING: usize = 4;

/// What the remote operator path counted.
#[derive(Debug)]
pub struct OperatorCounts {
    received: AtomicU64,
    taken: AtomicU64,
    refused: AtomicU64,
    rejected: AtomicU64,
    limit: Mutex<LogRateLimit>,
}

impl Default for OperatorCounts {
    fn default() -> Self {
        Self {
            received: AtomicU64::new(0),
            taken: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            limit: Mutex::new(LogRateLimit::new(1)),
        }
    }
}

/// The remote operator requests counted so far.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct OperatorTotals {
    /// Queries received on the operator key.
    pub received: u64,
    /// Requests every process took.
    pub taken: u64,
    /// Requests refused: by `operator = false`, for too many waiting, or by the pipeline.
    pub refused: u64,
    /// Queries rejected unread: a wildcard key, or a payload that is not a request.
    pub rejected: u64,
}

/// Serving remote operator requests could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The queryable could not be declared.
    #[error("cannot declare the Zenoh queryable `{key}`: {cause}")]
    Declare {
        /// Its key.
        key: String,
        /// Zenoh's reason.
        cause: String,
    },
    /// The operator thread could not be started.
    #[error("cannot start the operator thread: {0}")]
    Thread(std::io::Error),
}

impl OperatorCounts {
    /// The counts so far.
    pub fn totals(&self) -> OperatorTotals {
        OperatorTotals {
            received: self.received.load(Ordering::Relaxed),
            taken: self.taken.load(Ordering::Relaxed),
            refused: self.refused.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
        }
    }

    /// Logs `what`, at most one line a second (the lines held back are counted in the next).
    fn log(&self, what: &str, why: &str) {
        let admitted = self
            .limit
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .admit(now_ns());
        if let Some(more) = admitted {
            tracing::warn!(
                received = self.received.load(Ordering::Relaxed),
                refused = self.refused.load(Ordering::Relaxed),
                rejected = self.rejected.load(Ordering::Relaxed),
                "remote operator request {what} ({more} more not logged): {why}"
            );
        }
    }
}

fn answer(query: &Query, taken: bool, message: String) {
    let a = RemoteAnswer { taken, message }.to_json();
    let r = if taken {
        query
            .reply(query.key_expr().clone(), a)
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .wait()
    } else {
        query
            .reply_err(a)
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .wait()
    };
    if let Err(e) = r {
        tracing::debug!("cannot answer a remote operator request: {e}");
    }
}

/// The two lanes to the operator threads: aborts, and every other request.
struct Lanes {
    abort: SyncSender<Pending>,
    other: SyncSender<Pending>,
}

/// A request that passed the checks, for the operator thread.
struct Pending {
    query: Query,
    op: OperatorOp,
    law: Law,
    ff: FeedForward,
}

/// What the callback makes of a query: refused, rejected, or handed on.
fn on_query(query: Query, key: &str, enabled: bool, counts: &OperatorCounts, lanes: &Lanes) {
    counts.received.fetch_add(1, Ordering::Relaxed);
    if query.key_expr().as_str() != key {
        // a wildcard (`perch/v1/*/operator`) would reach every station at once
        counts.rejected.fetch_add(1, Ordering::Relaxed);
        let why = format!(
            "the query's key `{}` is not `{key}`: requests name one station's namespace, no wildcards",
            query.key_expr()
        );
        counts.log("rejected", &why);
        return answer(&query, false, why);
    }
    if !enabled {
        counts.refused.fetch_add(1, Ordering::Relaxed);
        let why = "this bridge takes no operator requests ([bridge] operator = false)".to_string();
        counts.log("refused", &why);
        return answer(&query, false, why);
    }
    let payload = query.payload().map(|p| p.to_bytes().into_owned());
    let parsed = match payload {
        Some(p) => RemoteRequest::parse(&p).map_err(|e| e.to_string()),
        None => Err("the query has no payload (expected {\"op\": OP})".to_string()),
    };
    let (op, law, ff) = match parsed {
        Ok(r) => r,
        Err(why) => {
            counts.rejected.fetch_add(1, Ordering::Relaxed);
            counts.log("rejected", &why);
            return answer(&query, false, why);
        }
    };
    let lane = if op == OperatorOp::Abort {
        &lanes.abort
    } else {
        &lanes.other
    };
    match lane.try_send(Pending { query, op, law, ff }) {
        Ok(()) => {}
        Err(TrySendError::Full(p) | TrySendError::Disconnected(p)) => {
            counts.refused.fetch_add(1, Ordering::Relaxed);
            let why = format!("{PENDING} requests are waiting already: try again");
            counts.log("refused", &why);
            answer(&p.query, false, why);
        }
    }
}

/// An operator thread (its node named `name`): each request through the CLI's path,
/// answered with its line.
fn work(ns: String, name: &str, rx: Receiver<Pending>, counts: Arc<OperatorCounts>) {
    let node = match PerchNode::new(name, &ns) {
        Ok(n) => n,
        Err(e) => {
            tracing::error!("remote operator requests cannot be forwarded: {e}");
            for p in rx {
                counts.refused.fetch_add(1, Ordering::Relaxed);
                answer(
                    &p.query,
                    false,
                    format!("the bridge has no iceoryx2 node: {e}"),
                );
            }
            return;
        }
    };
    for p in rx {
        let r = match p.op {
            OperatorOp::Land => perch_operator::land(&node, p.law, p.ff),
            op => perch_operator::request(&node, op),
        };
        match r {
            Ok(line) => {
                counts.taken.fetch_add(1, Ordering::Relaxed);
                tracing::info!(op = %p.op, "remote operator request: {line}");
                answer(&p.query, true, line);
            }
            Err(e) => {
                counts.refused.fetch_add(1, Ordering::Relaxed);
                let why = e.to_string();
                counts.log("not taken by the pipeline", &why);
                answer(&p.query, false, why);
            }
        }
    }
}

/// The queryable and the operator threads; dropping it undeclares the one and ends the others.
#[derive(Debug)]
pub struct RemoteOperator {
    queryable: Option<zenoh::query::Queryable<()>>,
    workers: Vec<std::thread::JoinHandle<()>>,
}

impl Drop for RemoteOperator {
    fn drop(&mut self) {
        // the callback holds the channel's sender: undeclaring drops it, which ends the thread
        if let Some(q) = self.queryable.take() {
            let _ = q.undeclare().wait();
        }
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

/// Declares the queryable `perch/v1/<ns>/operator` (refusing every request unless
/// `enabled`) and starts the operator threads (aborts, the rest).
pub fn serve(
    session: &zenoh::Session,
    ns: &str,
    enabled: bool,
    counts: Arc<OperatorCounts>,
) -> Result<RemoteOperator, ServeError> {
    let key = perch_remote::operator_key(ns);
    let (abort_tx, abort_rx) = sync_channel::<Pending>(PENDING);
    let (other_tx, other_rx) = sync_channel::<Pending>(PENDING);
    let mut workers = Vec::new();
    if enabled {
        for (name, rx) in [("bridge-abort", abort_rx), ("bridge-operator", other_rx)] {
            let (ns, c) = (ns.to_string(), counts.clone());
            workers.push(
                std::thread::Builder::new()
                    .name(name.into())
                    .spawn(move || work(ns, name, rx, c))
                    .map_err(ServeError::Thread)?,
            );
        }
    }
    let lanes = Lanes {
        abort: abort_tx,
        other: other_tx,
    };
    let k = key.clone();
    let queryable = session
        .declare_queryable(key.clone())
        .callback(move |q| on_query(q, &k, enabled, &counts, &lanes))
        .wait()
        .map_err(|e| ServeError::Declare {
            key,
            cause: e.to_string(),
        })?;
    Ok(RemoteOperator {
        queryable: Some(queryable),
        workers,
    })
}
