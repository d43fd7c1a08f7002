//! One request, acknowledged by every process that acts on it.

use crate::{wait_for, wait_latest, Operator, OperatorError, ACK_WAIT};
use perch_common::{Inlet, PerchNode};
use perch_ipc::*;
use std::time::Duration;

/// A test of a verdict, and what it shows when it holds.
type Shows = (fn(&Verdict) -> bool, &'static str);

/// What safety's verdict shows once it applied `op` (None: nothing to see).
fn safety_shows(op: OperatorOp) -> Option<Shows> {
    match op {
        OperatorOp::Hold => Some((
            |v| v.reasons & reason::OPERATOR_HOLD != 0,
            "holding for the operator",
        )),
        OperatorOp::Resume => Some((
            |v| v.reasons & reason::OPERATOR_HOLD == 0,
            "no operator hold",
        )),
        OperatorOp::Abort => Some((|v| v.state == SafetyState::Abort as u8, "abort latched")),
        _ => None,
    }
}

fn phase_of(s: &Setpoint) -> &'static str {
    Phase::try_from(s.phase).map_or("?", |p| p.as_str())
}

fn state_of(v: &Verdict) -> &'static str {
    SafetyState::try_from(v.state).map_or("?", |s| s.as_str())
}

/// Safety's verdict does not show a request that guidance took.
#[derive(Debug, thiserror::Error)]
#[error("{line}, but its verdict does not show it ({what}): reasons {reasons}")]
struct NotShown {
    /// What the request did so far.
    line: String,
    /// What the verdict should show.
    what: &'static str,
    /// The verdict's reasons.
    reasons: String,
}

/// `line` with what safety's verdict shows of `op` added, or why the verdict does not show it.
fn with_safety_shows(op: OperatorOp, verdict: &Verdict, line: String) -> Result<String, NotShown> {
    match safety_shows(op) {
        Some((shows, what)) if !shows(verdict) => Err(NotShown {
            line,
            what,
            reasons: reason::names(verdict.reasons).join(","),
        }),
        Some((_, what)) => Ok(format!("{line}, {what}")),
        None => Ok(line),
    }
}

fn not_taken<T>(msg: String) -> Result<T, OperatorError> {
    Err(OperatorError::NotTaken(msg))
}

/// Sends `op` (start, abort, hold, resume or stop) on the namespace of `node` and waits for
/// each process that acts on it to acknowledge it, up to [`ACK_WAIT`] each, keeping the
/// publisher the while; checks that safety's verdict shows a hold, resume or abort. Returns
/// the line that says what each made of it (`start: accepted by guidance (phase idle ->
/// positioning); safety: safe; link: ...`); [`OperatorError::NotTaken`] says which did not
/// take it (refused in phase X, or no answer, or no guidance at all). An abort or a hold
/// with no guidance publishing goes to safety alone, which latches it.
pub fn request(node: &PerchNode, op: OperatorOp) -> Result<String, OperatorError> {
    let ns = node.ns.as_str();
    let mut sp: Inlet<Setpoint> = node.inlet_buffered(Topic::Setpoint, 64)?;
    let mut verdicts: Inlet<Verdict> = node.inlet_buffered(Topic::Verdict, 64)?;
    let mut status: Inlet<VehicleStatus> = node.inlet_buffered(Topic::Vehicles, 16)?;
    let Some(before) = wait_latest(&mut sp, Duration::from_millis(1500)) else {
        if matches!(op, OperatorOp::Abort | OperatorOp::Hold) {
            // safety latches an abort or a hold alone: guidance being down is when it matters
            return safety_alone(node, &mut verdicts, op);
        }
        return not_taken(format!(
            "no guidance is publishing setpoints in namespace `{ns}`"
        ));
    };
    let mut operator = Operator::new(node)?;
    let id = operator.send(op, Law::BangZeroBang)?;
    let secs = ACK_WAIT.as_secs_f64();
    // guidance and safety acknowledge the requests they handle one per setpoint and verdict,
    // in order: with several requests at once, each sees its own
    let guidance = wait_for(&mut sp, ACK_WAIT, |s| s.acknowledges(id));
    let safety = wait_for(&mut verdicts, ACK_WAIT, |v| {
        (v.operator_ack == ack(id)).then_some(())
    });
    let Some((after, outcome)) = guidance else {
        return not_taken(format!(
            "{op}: guidance did not acknowledge the request within {secs} s (phase `{}`): is \
             it running, and of this build?",
            sp.latest().map_or(phase_of(&before), |s| phase_of(&s))
        ));
    };
    let Some((verdict, ())) = safety else {
        return not_taken(format!(
            "{op}: guidance {outcome} it (phase `{}`), but safety did not acknowledge it \
             within {secs} s: is safety running, and of this build?",
            phase_of(&after)
        ));
    };
    if outcome == RequestOutcome::Refused {
        return not_taken(format!(
            "{op}: refused by guidance in phase `{}` (its log says why); safety: {}",
            phase_of(&after),
            state_of(&verdict)
        ));
    }
    let mut line = format!(
        "{op}: accepted by guidance (phase {} -> {}); safety: {}",
        phase_of(&before),
        phase_of(&after),
        state_of(&verdict)
    );
    match with_safety_shows(op, &verdict, line) {
        Ok(l) => line = l,
        Err(msg) => {
            // a verdict shows every request applied before it: another request's, applied
            // after ours in the same turn (a resume after our hold), is acknowledged next
            let mine = ack(id);
            let Some((later, ())) = wait_for(&mut verdicts, ACK_WAIT, |v| {
                (v.operator_ack != mine).then_some(())
            }) else {
                return not_taken(msg.to_string());
            };
            line = format!(
                "{op}: accepted by guidance (phase {} -> {}); safety applied it, then a later \
                 request; safety: {}",
                phase_of(&before),
                phase_of(&after),
                state_of(&later)
            );
        }
    }
    if matches!(op, OperatorOp::Start | OperatorOp::Stop) {
        // the link starts (arm, OFFBOARD) and stops (land, disarm) the flights
        let acked = |v: &VehicleStatus| (v.operator_ack == ack(id)).then_some(());
        let Some((v, ())) = wait_for(&mut status, ACK_WAIT, acked) else {
            return not_taken(format!(
                "{line}; but the link did not acknowledge it within {secs} s: is it running, \
                 and of this build?"
            ));
        };
        let flight =
            |k: usize| FlightState::try_from(v.vehicles[k].flight).map_or("?", |f| f.as_str());
        line += &format!("; link: target {}, follower {}", flight(0), flight(1));
    }
    Ok(line)
}

/// An abort or a hold with no guidance publishing: the request goes to safety alone, which
/// latches it (its verdict acknowledges it and shows the abort or the operator hold).
fn safety_alone(
    node: &PerchNode,
    verdicts: &mut Inlet<Verdict>,
    op: OperatorOp,
) -> Result<String, OperatorError> {
    let ns = node.ns.as_str();
    let mut operator = Operator::new(node)?;
    let id = operator.send(op, Law::BangZeroBang)?;
    let secs = ACK_WAIT.as_secs_f64();
    // safety acknowledges the requests it applies one per verdict, in order
    let mine = ack(id);
    let Some((verdict, ())) = wait_for(verdicts, ACK_WAIT, |v| {
        (v.operator_ack == mine).then_some(())
    }) else {
        return not_taken(format!(
            "{op}: no guidance is publishing setpoints in namespace `{ns}`, and safety did not \
             acknowledge the request within {secs} s: is safety running?"
        ));
    };
    let line = format!(
        "{op}: guidance is down (no setpoints in namespace `{ns}`); latched by safety: {}",
        state_of(&verdict)
    );
    with_safety_shows(op, &verdict, line).map_err(|msg| OperatorError::NotTaken(msg.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn verdict(state: SafetyState, reasons: u32) -> Verdict {
        Verdict {
            state: state as u8,
            reasons,
            ..Default::default()
        }
    }

    #[test]
    fn safety_shows_a_hold_a_resume_and_an_abort() {
        let held = verdict(SafetyState::Hold, reason::OPERATOR_HOLD);
        let safe = verdict(SafetyState::Safe, 0);
        let line = || "hold: accepted".to_string();
        assert_eq!(
            with_safety_shows(OperatorOp::Hold, &held, line()).ok(),
            Some("hold: accepted, holding for the operator".into())
        );
        let e = with_safety_shows(OperatorOp::Hold, &safe, line()).err();
        assert!(e.is_some_and(|e| e.to_string().contains("does not show it")));
        assert_eq!(
            with_safety_shows(OperatorOp::Resume, &safe, line()).ok(),
            Some("hold: accepted, no operator hold".into())
        );
        assert!(with_safety_shows(OperatorOp::Abort, &safe, line()).is_err());
        assert_eq!(
            with_safety_shows(OperatorOp::Start, &safe, line()).ok(),
            Some(line())
        );
    }
}
