//! The operator's actions as Foxglove WebSocket services (`[view] operator = true`):
//! `/perch/start`, `/perch/land`, `/perch/hold`, `/perch/resume`, `/perch/abort` and
//! `/perch/stop`, each through [`perch_operator`], the CLI's own path.
//!
//! A call is answered on a thread of the server's blocking pool, never on the server's worker
//! nor the poll loop; at most [`MAX_CALLS`] are answered at once, and an abort beside them
//! (each opens its own node and subscribers for the few seconds it waits, as a `perch`
//! command does); a call beyond that is refused at once.

use foxglove::websocket::service::{Request, Service, ServiceSchema};
use foxglove::Schema;
use perch_common::PerchNode;
use perch_ipc::{FeedForward, Law, OperatorOp};
use perch_operator::OperatorError;
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

/// Calls answered at once at the most, an abort's place beside them not counted.
pub const MAX_CALLS: usize = 2;

/// The operations served, with their service names.
pub const SERVICES: [(OperatorOp, &str); 6] = [
    (OperatorOp::Start, "/perch/start"),
    (OperatorOp::Land, "/perch/land"),
    (OperatorOp::Hold, "/perch/hold"),
    (OperatorOp::Resume, "/perch/resume"),
    (OperatorOp::Abort, "/perch/abort"),
    (OperatorOp::Stop, "/perch/stop"),
];

/// What the operator services counted (published on `view/stats`).
#[derive(Debug, Default)]
pub struct OperatorCounts {
    /// Well-formed calls.
    pub calls: AtomicU64,
    /// Calls the pipeline took.
    pub taken: AtomicU64,
    /// Calls refused: not taken by the pipeline, or too many at once.
    pub refused: AtomicU64,
    in_flight: AtomicUsize,
}

impl OperatorCounts {
    /// A place among the calls answered at once, or None when [`MAX_CALLS`] are (for an
    /// abort, one more).
    fn place(&self, op: OperatorOp) -> Option<Place<'_>> {
        let limit = MAX_CALLS + usize::from(op == OperatorOp::Abort);
        let taken = self.in_flight.fetch_add(1, Ordering::AcqRel);
        let place = Place(&self.in_flight);
        (taken < limit).then_some(place)
    }
}

/// A call's place, given back when dropped.
struct Place<'a>(&'a AtomicUsize);

impl Drop for Place<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A `/perch/land` request.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LandRequest {
    law: String,
    #[serde(default)]
    feed_forward: Option<String>,
}

/// The request of every other service: an empty object.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoArguments {}

/// A call, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Call {
    /// The operation.
    pub op: OperatorOp,
    /// The law (a land's; the others ignore it).
    pub law: Law,
    /// The feed-forward (a land's).
    pub ff: FeedForward,
}

/// Parses the JSON request of the service of `op`: `{}`, or for a land `{"law": LAW}` with
/// an optional `"feed_forward": "default" | "off" | "on"`.
pub fn parse(op: OperatorOp, payload: &[u8]) -> Result<Call, String> {
    let mut call = Call {
        op,
        law: Law::BangZeroBang,
        ff: FeedForward::Default,
    };
    if op == OperatorOp::Land {
        let r: LandRequest = serde_json::from_slice(payload).map_err(|e| e.to_string())?;
        call.law = r.law.parse()?;
        call.ff = r.feed_forward.as_deref().unwrap_or("default").parse()?;
    } else {
        let _: NoArguments = serde_json::from_slice(payload).map_err(|e| e.to_string())?;
    }
    Ok(call)
}

fn names<T: Copy + std::fmt::Display>(all: &[T]) -> Vec<String> {
    all.iter().map(T::to_string).collect()
}

/// The JSON schema of the request of `op`'s service.
pub fn request_schema(op: OperatorOp) -> serde_json::Value {
    let mut s = serde_json::json!({
        "type": "object",
        "properties": {},
        "additionalProperties": false,
    });
    if op == OperatorOp::Land {
        s["properties"] = serde_json::json!({
            "law": {"type": "string", "enum": names(Law::ALL)},
            "feed_forward": {"type": "string", "enum": names(FeedForward::ALL), "default": "default"},
        });
        s["required"] = serde_json::json!(["law"]);
    }
    s
}

/// The JSON schema of every response: the line the CLI prints.
pub fn response_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": {"message": {"type": "string"}},
        "required": ["message"],
    })
}

fn json_schema(name: String, v: &serde_json::Value) -> Schema {
    Schema::new(name, "jsonschema", v.to_string().into_bytes())
}

/// Sends the call's request on the pipeline of `ns` and waits for its answer: the line the
/// CLI prints, or why it was not taken.
fn answer(ns: &str, n: u64, call: Call) -> Result<String, String> {
    let node = PerchNode::new(&format!("view-op-{n}"), ns).map_err(|e| e.to_string())?;
    let r = match call.op {
        OperatorOp::Land => perch_operator::land(&node, call.law, call.ff),
        op => perch_operator::request(&node, op),
    };
    r.map_err(|e| match e {
        OperatorError::NotTaken(why) => why,
        e => e.to_string(),
    })
}

fn handle(
    ns: &str,
    counts: &OperatorCounts,
    op: OperatorOp,
    req: &Request,
) -> Result<Vec<u8>, String> {
    let name = req.service_name();
    let call = parse(op, req.payload()).map_err(|why| {
        let msg = format!("bad request to {name}: {why}");
        crate::logging::count_rejection(&msg);
        msg
    })?;
    let n = counts.calls.fetch_add(1, Ordering::Relaxed) + 1;
    let Some(place) = counts.place(op) else {
        counts.refused.fetch_add(1, Ordering::Relaxed);
        return Err(format!(
            "{op}: {MAX_CALLS} operator requests are being answered already: try again"
        ));
    };
    let r = answer(ns, n, call);
    drop(place);
    let (count, said) = match &r {
        Ok(line) => (&counts.taken, line.clone()),
        Err(why) => (&counts.refused, format!("not taken: {why}")),
    };
    count.fetch_add(1, Ordering::Relaxed);
    let client = req.client_id();
    tracing::info!(
        service = name,
        ?client,
        "operator request from Foxglove: {said}"
    );
    r.map(|message| {
        serde_json::json!({ "message": message })
            .to_string()
            .into_bytes()
    })
}

/// The services, answering for the pipeline of namespace `ns`.
pub fn services(ns: &str, counts: &Arc<OperatorCounts>) -> Vec<Service> {
    SERVICES
        .iter()
        .map(|&(op, name)| {
            let schema = ServiceSchema::new(format!("perch.{op}"))
                .with_request(
                    "json",
                    json_schema(format!("perch.{op}.Request"), &request_schema(op)),
                )
                .with_response(
                    "json",
                    json_schema(format!("perch.{op}.Response"), &response_schema()),
                );
            let (ns, counts) = (ns.to_string(), Arc::clone(counts));
            Service::builder(name, schema)
                .blocking_handler_fn(move |req: Request| handle(&ns, &counts, op, &req))
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_land_carries_its_law_and_the_others_nothing() {
        let c = parse(OperatorOp::Land, br#"{"law": "jerk-limited"}"#).unwrap();
        assert_eq!((c.law, c.ff), (Law::JerkLimited, FeedForward::Default));
        let c = parse(
            OperatorOp::Land,
            br#"{"law": "bang-bang", "feed_forward": "on"}"#,
        )
        .unwrap();
        assert_eq!((c.law, c.ff), (Law::BangBang, FeedForward::On));
        assert_eq!(
            parse(OperatorOp::Abort, b"{}").unwrap().op,
            OperatorOp::Abort
        );
    }

    #[test]
    fn bad_requests_say_why() {
        let e = parse(OperatorOp::Land, br#"{"law": "fast"}"#).unwrap_err();
        assert!(
            e.contains("unknown Law `fast`") && e.contains("jerk-limited"),
            "{e}"
        );
        let e = parse(OperatorOp::Land, b"{}").unwrap_err();
        assert!(e.contains("missing field `law`"), "{e}");
        let e = parse(
            OperatorOp::Land,
            br#"{"law": "bang-bang", "feed_forward": "max"}"#,
        )
        .unwrap_err();
        assert!(e.contains("unknown FeedForward"), "{e}");
        let e = parse(OperatorOp::Start, b"{not json").unwrap_err();
        assert!(e.contains("key must be a string"), "{e}");
        let e = parse(OperatorOp::Hold, br#"{"law": "bang-bang"}"#).unwrap_err();
        assert!(e.contains("unknown field `law`"), "{e}");
        assert!(parse(OperatorOp::Resume, b"").is_err());
    }

    #[test]
    fn two_calls_at_once_and_an_abort_beside_them() {
        let c = OperatorCounts::default();
        let (a, b) = (c.place(OperatorOp::Start), c.place(OperatorOp::Land));
        assert!(a.is_some() && b.is_some());
        assert!(c.place(OperatorOp::Hold).is_none(), "a third is refused");
        let abort = c.place(OperatorOp::Abort);
        assert!(abort.is_some(), "an abort has its own place");
        assert!(c.place(OperatorOp::Abort).is_none());
        drop(a);
        assert!(
            c.place(OperatorOp::Hold).is_none(),
            "two in flight: b and the abort"
        );
        drop(abort);
        assert!(c.place(OperatorOp::Hold).is_some(), "a place given back");
        drop(b);
        assert_eq!(c.in_flight.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn the_land_schema_names_every_law() {
        let s = request_schema(OperatorOp::Land);
        assert_eq!(
            s["properties"]["law"]["enum"],
            serde_json::json!(["bang-bang", "bang-zero-bang", "jerk-limited"])
        );
        assert_eq!(
            request_schema(OperatorOp::Hold)["properties"],
            serde_json::json!({})
        );
    }
}
