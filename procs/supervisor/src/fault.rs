//! `perch fault KIND ...`: inject a fault into the running simulated arena (`arena/fault`).
//! The request is checked here with the contract's rules, the ones the arena applies (so a bad
//! one is refused with the reason before it is sent), stamped with the time, and published; the
//! arena applies it at its next tick, logs it and counts it in `arena/stats` (`faults`,
//! `faults-rejected`, ...).

use crate::client::ClientError;
use perch_common::{now_ns, PerchNode};
use perch_ipc::{
    default_body, ArenaFault, FaultKind, FaultSpec, Topic, BODY_FOLLOWER, BODY_TARGET,
    FAULT_ALL_BODIES,
};

/// Parses a body: `target`, `follower` or `all`.
pub fn parse_body(s: &str) -> Result<u8, String> {
    match s {
        "target" => Ok(BODY_TARGET as u8),
        "follower" => Ok(BODY_FOLLOWER as u8),
        "all" => Ok(FAULT_ALL_BODIES),
        other => Err(format!(
            "unknown body `{other}`: expected target, follower or all"
        )),
    }
}

/// Parses a force `N,E,D` in newtons.
pub fn parse_force(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("force `{s}`: {e} (expected N,E,D in newtons, e.g. 0,4,0)"))?;
    <[f64; 3]>::try_from(v).map_err(|_| format!("force `{s}`: expected three numbers N,E,D"))
}

/// The fault publisher. Keep it alive while the arena may still read (see [`crate::Operator`]).
#[derive(Debug)]
pub struct Injector {
    out: perch_common::Outlet<ArenaFault>,
}

impl Injector {
    /// Opens `arena/fault`.
    pub fn new(node: &PerchNode) -> Result<Self, ClientError> {
        Ok(Self {
            out: node.outlet::<ArenaFault>(Topic::Fault)?,
        })
    }
    /// Checks and publishes one fault; returns the request (its `publish_ns` is when it was
    /// sent, the origin of a detection time).
    pub fn send(&mut self, spec: FaultSpec) -> Result<ArenaFault, ClientError> {
        spec.validate()
            .map_err(|e| ClientError::Usage(format!("fault refused: {e}")))?;
        let id = now_ns();
        let mut sent = ArenaFault::default();
        self.out.publish(|_, now| {
            sent = ArenaFault {
                id,
                publish_ns: now,
                force_n: spec.force_n,
                duration_ms: spec.duration_ms,
                kind: spec.kind as u8,
                body: spec.body,
                _pad: [0; 2],
            };
            sent
        })?;
        Ok(sent)
    }
}

/// The spec of `perch fault KIND [--body B] [--ms N] [--force N,E,D]`: the body defaults to
/// the follower for a gust and every body otherwise.
pub fn spec_of(
    kind: FaultKind,
    body: Option<&str>,
    duration_ms: u32,
    force: Option<&str>,
) -> Result<FaultSpec, String> {
    let body = match body {
        Some(b) => parse_body(b)?,
        None => default_body(kind),
    };
    let force_n = match force {
        Some(f) => parse_force(f)?,
        None => [0.0; 3],
    };
    Ok(FaultSpec {
        kind,
        body,
        duration_ms,
        force_n,
    })
}

/// `perch fault`: publishes the fault once the arena listens, then prints what was sent.
pub fn run(ns: &str, spec: FaultSpec) -> Result<i32, ClientError> {
    spec.validate()
        .map_err(|e| ClientError::Usage(format!("fault refused: {e}")))?;
    let node = PerchNode::new(&format!("fault-{}", std::process::id()), ns)?;
    // the arena publishes its truth: no truth, no arena to hear the fault
    let mut truth = node.inlet::<perch_ipc::ArenaTruth>(Topic::Truth)?;
    if crate::client::wait_latest(&mut truth, std::time::Duration::from_millis(1500)).is_none() {
        return Err(ClientError::Usage(format!(
            "no simulated arena is running in namespace `{ns}` (no arena/truth within 1.5 s)"
        )));
    }
    let mut inj = Injector::new(&node)?;
    let f = inj.send(spec)?;
    // the publisher is kept until the arena's truth acknowledges the fault (it reads at its
    // next tick, 5 ms): a sample whose publisher is gone never reaches a subscriber that had
    // not yet connected
    let acked = |t: &perch_ipc::ArenaTruth| (t.fault_ack == perch_ipc::ack(f.id)).then_some(());
    if perch_operator::wait_for(&mut truth, perch_operator::ACK_WAIT, acked).is_none() {
        eprintln!(
            "perch: fault {}: the arena did not acknowledge it within {} s",
            spec.kind,
            perch_operator::ACK_WAIT.as_secs_f64()
        );
        return Ok(1);
    }
    println!(
        "fault {} on {} for {} ms{}: sent, acknowledged by the arena (id {})",
        spec.kind,
        match spec.body {
            0 => "target",
            1 => "follower",
            _ => "all",
        },
        spec.duration_ms,
        if spec.kind == FaultKind::Gust {
            format!(", force {:?} N", spec.force_n)
        } else {
            String::new()
        },
        f.id
    );
    Ok(0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_or_say_why() {
        assert_eq!(parse_body("follower"), Ok(1));
        assert_eq!(parse_body("all"), Ok(255));
        assert!(parse_body("lander")
            .unwrap_err()
            .contains("target, follower or all"));
        assert_eq!(parse_force("0, 4.5,-1"), Ok([0.0, 4.5, -1.0]));
        assert!(parse_force("1,2").unwrap_err().contains("three numbers"));
        assert!(parse_force("a,2,3").is_err());
        let g = spec_of(FaultKind::Gust, None, 800, Some("0,4,0")).unwrap();
        assert_eq!((g.body, g.force_n), (1, [0.0, 4.0, 0.0]));
        let d = spec_of(FaultKind::MocapDropout, None, 50, None).unwrap();
        assert_eq!(d.body, 255);
        assert!(d.validate().is_ok());
        assert!(spec_of(FaultKind::NanPose, None, 0, None)
            .unwrap()
            .validate()
            .is_err());
    }
}
