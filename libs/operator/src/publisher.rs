//! The operator's publisher.

use crate::OperatorError;
use perch_common::{now_ns, Outlet, PerchNode};
use perch_ipc::{FeedForward, Law, OperatorOp, OperatorRequest, Topic};

/// The operator's publisher. Keep it for as long as requests may still be read: a sample
/// whose publisher is gone may never reach a subscriber that had not read it yet.
#[derive(Debug)]
pub struct Operator {
    out: Outlet<OperatorRequest>,
}

impl Operator {
    /// Opens the operator service.
    pub fn new(node: &PerchNode) -> Result<Self, OperatorError> {
        Ok(Self {
            out: node.outlet::<OperatorRequest>(Topic::Operator)?,
        })
    }
    /// Publishes one request; returns its id.
    pub fn send(&mut self, op: OperatorOp, law: Law) -> Result<u64, OperatorError> {
        self.send_with(op, law, FeedForward::Default)
    }
    /// Publishes one request with the set-points' feed-forward of a Land; returns its id.
    pub fn send_with(
        &mut self,
        op: OperatorOp,
        law: Law,
        ff: FeedForward,
    ) -> Result<u64, OperatorError> {
        let id = now_ns();
        self.out.publish(|_, now| OperatorRequest {
            id,
            publish_ns: now,
            op: op as u8,
            law: law as u8,
            feed_forward: ff as u8,
            _pad: [0; 5],
        })?;
        Ok(id)
    }
}
