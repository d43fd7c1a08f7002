//! Which services a bridge can carry, by the names of the launch file and `perch echo`.

use perch_ipc::*;
use serde::{de::DeserializeOwned, Serialize};

/// A message the bridge carries: its serde form, and its versioned type name (the schema in
/// the Zenoh encoding).
pub trait Bridged: Serialize + DeserializeOwned + std::fmt::Debug + Copy + 'static {
    /// The type name, e.g. `perch.v1.MocapFrame` (the iceoryx2 `#[type_name]`).
    const SCHEMA: &'static str;
    /// The publisher's sequence number (gaps are counted on it).
    fn seq(&self) -> u64;
}

macro_rules! bridged {
    ($($t:ty => $s:expr),+ $(,)?) => { $(impl Bridged for $t { const SCHEMA: &'static str = $s; fn seq(&self) -> u64 { self.seq } })+ };
}

bridged!(
    MocapFrame => "perch.v1.MocapFrame",
    Setpoint => "perch.v1.Setpoint",
    Verdict => "perch.v1.Verdict",
    Command => "perch.v1.Command",
    VehicleStatus => "perch.v1.VehicleStatus",
    SupervisorStatus => "perch.v1.SupervisorStatus",
    ProcessStats => "perch.v1.ProcessStats",
    LogLine => "perch.v1.LogLine",
    ArenaTruth => "perch.v1.ArenaTruth",
);

/// The names a bridge's `topics` may list, with the services each stands for.
pub const TOPIC_NAMES: &[&str] = &[
    "frame",
    "setpoint",
    "verdict",
    "command",
    "vehicles",
    "supervisor",
    "stats",
    "log",
    "truth",
];

/// The topics a bridge carries unless `[bridge] topics` says otherwise: the telemetry an
/// operator's `status`, `echo` and `top` read (not `command`, `log` or `truth`, to keep the
/// bridge's load low).
pub const DEFAULT_TOPICS: [&str; 6] = [
    "frame",
    "setpoint",
    "verdict",
    "vehicles",
    "supervisor",
    "stats",
];

/// The processes whose stats `stats` carries: the pipeline's four, the recorder, the view and
/// the bridge itself.
const STATS_OF: &[&str] = &[
    "mocap", "guidance", "safety", "link", "recorder", "view", "bridge",
];

/// The processes whose log lines `log` carries.
const LOG_OF: &[&str] = &[
    "arena", "mocap", "guidance", "safety", "link", "recorder", "view", "bridge",
];

/// A topic name that is not one of [`TOPIC_NAMES`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown topic `{0}`: expected one of frame, setpoint, verdict, command, vehicles, supervisor, stats, log, truth")]
pub struct TopicError(pub String);

/// The services one name stands for (`stats`: every process's stats; `log`: every
/// process's log lines).
pub fn bridged_topics(name: &str) -> Result<Vec<Topic>, TopicError> {
    Ok(match name {
        "frame" => vec![Topic::Frame],
        "setpoint" => vec![Topic::Setpoint],
        "verdict" => vec![Topic::Verdict],
        "command" => vec![Topic::Command],
        "vehicles" => vec![Topic::Vehicles],
        "supervisor" => vec![Topic::SupervisorStatus],
        "stats" => STATS_OF.iter().map(|p| Topic::Stats(p)).collect(),
        "log" => LOG_OF.iter().map(|p| Topic::Log(p)).collect(),
        "truth" => vec![Topic::Truth],
        other => return Err(TopicError(other.to_string())),
    })
}

/// The services of every name in `names`, each once, in the order given.
pub fn topic_names<S: AsRef<str>>(names: &[S]) -> Result<Vec<Topic>, TopicError> {
    let mut out: Vec<Topic> = Vec::new();
    for n in names {
        for t in bridged_topics(n.as_ref())? {
            if !out.contains(&t) {
                out.push(t);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn names_expand_to_services_once_each() {
        let t = topic_names(&["frame", "stats", "frame"]).unwrap();
        assert_eq!(t[0], Topic::Frame);
        assert_eq!(t.len(), 1 + STATS_OF.len());
        assert!(t.contains(&Topic::Stats("bridge")));
        for n in TOPIC_NAMES {
            assert!(!bridged_topics(n).unwrap().is_empty(), "{n}");
        }
        let e = topic_names(&["frames"]).unwrap_err().to_string();
        assert!(e.contains("`frames`") && e.contains("setpoint"), "{e}");
    }
}
