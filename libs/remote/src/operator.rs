//! A remote operator request (the payload of a query on `perch/v1/<ns>/operator`) and its
//! answer (the reply).

use perch_ipc::{FeedForward, Law, OperatorOp};
use serde::{Deserialize, Serialize};

/// A remote operator request, JSON: `{"op": "abort"}`; a land names its law and may name
/// the feed-forward: `{"op": "land", "law": "jerk-limited", "feed_forward": "on"}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteRequest {
    /// start, land, hold, resume, abort or stop.
    pub op: String,
    /// A land's law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// A land's feed-forward (default, off, on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feed_forward: Option<String>,
}

/// A request the bridge could not read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    /// Not the JSON of a [`RemoteRequest`].
    #[error("the request is not {{\"op\": OP[, \"law\": LAW, \"feed_forward\": FF]}}: {0}")]
    NotJson(String),
    /// An unknown operation, law or feed-forward, or a law on another operation.
    #[error("{0}")]
    Value(String),
}

impl RemoteRequest {
    /// A request of `op` (a land with `law` and `ff`).
    pub fn new(op: OperatorOp, law: Law, ff: FeedForward) -> Self {
        let land = op == OperatorOp::Land;
        Self {
            op: op.as_str().to_string(),
            law: land.then(|| law.as_str().to_string()),
            feed_forward: (land && ff != FeedForward::Default).then(|| ff.as_str().to_string()),
        }
    }

    /// The JSON payload.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Reads and checks a payload: the operation, and for a land its law (required) and
    /// feed-forward.
    pub fn parse(payload: &[u8]) -> Result<(OperatorOp, Law, FeedForward), RequestError> {
        let r: RemoteRequest =
            serde_json::from_slice(payload).map_err(|e| RequestError::NotJson(e.to_string()))?;
        let op: OperatorOp = r.op.parse().map_err(RequestError::Value)?;
        if op != OperatorOp::Land && (r.law.is_some() || r.feed_forward.is_some()) {
            return Err(RequestError::Value(format!(
                "`law` and `feed_forward` belong to a land, not to {op}"
            )));
        }
        let law = match (&r.law, op) {
            (Some(l), _) => l.parse().map_err(RequestError::Value)?,
            (None, OperatorOp::Land) => {
                return Err(RequestError::Value("a land needs its `law`".into()))
            }
            (None, _) => Law::BangZeroBang,
        };
        let ff = r
            .feed_forward
            .as_deref()
            .unwrap_or("default")
            .parse()
            .map_err(RequestError::Value)?;
        Ok((op, law, ff))
    }
}

/// The bridge's reply to a remote request: whether the pipeline took it, and the line the
/// `perch` command prints (or why it was refused).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RemoteAnswer {
    /// True when every process that acts on it took it.
    pub taken: bool,
    /// What each made of it, or why not.
    pub message: String,
}

impl RemoteAnswer {
    /// The JSON payload.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_bad_ones_say_why() {
        for op in OperatorOp::ALL {
            let r = RemoteRequest::new(*op, Law::JerkLimited, FeedForward::On);
            let (o, l, f) = RemoteRequest::parse(&r.to_json()).unwrap();
            assert_eq!(o, *op);
            if *op == OperatorOp::Land {
                assert_eq!((l, f), (Law::JerkLimited, FeedForward::On));
            }
        }
        let bad: [(&[u8], &str); 6] = [
            (b"abort", "not {"),
            (b"{\"op\": \"explode\"}", "explode"),
            (b"{\"op\": \"land\"}", "needs its `law`"),
            (b"{\"op\": \"land\", \"law\": \"fast\"}", "fast"),
            (
                b"{\"op\": \"abort\", \"law\": \"jerk-limited\"}",
                "belong to a land",
            ),
            (b"{\"op\": \"abort\", \"force\": true}", "force"),
        ];
        for (payload, why) in bad {
            let e = RemoteRequest::parse(payload).unwrap_err().to_string();
            assert!(e.contains(why), "{e}");
        }
    }
}
