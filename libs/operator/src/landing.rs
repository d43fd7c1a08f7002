//! Starting a landing from `ready`.

use crate::{Operator, OperatorError, Watch};
use perch_common::PerchNode;
use perch_ipc::{FeedForward, Law, OperatorOp, Phase};
use std::time::Duration;

/// Waits up to 1.5 s for guidance's setpoints; refused unless the phase is `ready`.
pub fn await_ready(watch: &mut Watch, ns: &str) -> Result<(), OperatorError> {
    watch.wait(Duration::from_millis(1500), false, |w| {
        w.last_setpoint.is_some()
    });
    let phase = watch.phase().ok_or_else(|| {
        OperatorError::NotTaken(format!(
            "no guidance is publishing setpoints in namespace `{ns}`"
        ))
    })?;
    if phase != Phase::Ready {
        return Err(OperatorError::NotTaken(format!(
            "the vehicles are not ready (phase `{phase}`): start a flight with `perch start` and wait for `ready`"
        )));
    }
    Ok(())
}

/// Sends Land and waits up to 2 s for guidance's phase `landing`, recording from the request
/// on (what was recorded before is dropped).
pub fn start_landing(
    operator: &mut Operator,
    watch: &mut Watch,
    law: Law,
    ff: FeedForward,
) -> Result<(), OperatorError> {
    watch.poll(false);
    let _ = watch.take();
    operator.send_with(OperatorOp::Land, law, ff)?;
    if !watch.wait(Duration::from_secs(2), true, |w| {
        w.phase() == Some(Phase::Landing)
    }) {
        return Err(OperatorError::NotTaken(format!(
            "guidance did not start the landing (phase `{}`)",
            watch.phase().map_or("?", |p| p.as_str())
        )));
    }
    Ok(())
}

/// Starts a landing with `law` from `ready` ([`await_ready`], [`start_landing`]); returns the
/// line the operator reads, `land (LAW): started`.
pub fn land(node: &PerchNode, law: Law, ff: FeedForward) -> Result<String, OperatorError> {
    let mut watch = Watch::new(node)?;
    await_ready(&mut watch, &node.ns)?;
    let mut operator = Operator::new(node)?;
    start_landing(&mut operator, &mut watch, law, ff)?;
    Ok(format!("land ({law}): started"))
}
