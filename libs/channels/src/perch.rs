//! The perch channels: one per pipeline service, JSON with a JSON schema inferred from the
//! contract's types.

use iceoryx2::prelude::ZeroCopySend;
use perch_ipc::{
    ArenaFault, ArenaTruth, Command, LogLine, MocapFrame, OperatorRequest, ProcessStats, Setpoint,
    SupervisorStatus, Topic, VehicleStatus, Verdict, LOG_PROCESSES, STATS_PROCESSES,
};
use serde::Serialize;
use serde_json::{json, Map, Value};

/// A message type the recorder writes: its schema name, its sequence number (for gap
/// counting) and its publish time (the MCAP log time).
pub trait Recordable:
    Serialize + std::fmt::Debug + ZeroCopySend + Copy + Default + 'static
{
    /// The schema name (the type's versioned iceoryx2 type name).
    const SCHEMA: &'static str;
    /// The publisher's sequence number, when the type has one (gaps are counted on it).
    fn seq(&self) -> Option<u64>;
    /// When the sample was published, CLOCK_MONOTONIC ns (0: unknown).
    fn publish_ns(&self) -> u64;
    /// The setpoint phase byte (setpoints only), for the per-landing rotation.
    fn phase(&self) -> Option<u8> {
        None
    }
    /// Feeds the sample to the well-known scene (transforms, scene, paths, log), which may
    /// derive messages from it into `out`.
    fn observe(&self, _scene: &mut crate::Scene, _out: &mut Vec<crate::Derived>) {}
}

macro_rules! recordable {
    ($t:ty, $schema:expr, seq) => {
        impl Recordable for $t {
            const SCHEMA: &'static str = $schema;
            fn seq(&self) -> Option<u64> {
                Some(self.seq)
            }
            fn publish_ns(&self) -> u64 {
                self.publish_ns
            }
        }
    };
    ($t:ty, $schema:expr, seq, $observe:ident) => {
        impl Recordable for $t {
            const SCHEMA: &'static str = $schema;
            fn seq(&self) -> Option<u64> {
                Some(self.seq)
            }
            fn publish_ns(&self) -> u64 {
                self.publish_ns
            }
            fn observe(&self, scene: &mut crate::Scene, out: &mut Vec<crate::Derived>) {
                scene.$observe(self, out)
            }
        }
    };
}

recordable!(MocapFrame, "perch.v1.MocapFrame", seq, frame);
recordable!(Verdict, "perch.v1.Verdict", seq, verdict);
recordable!(Command, "perch.v1.Command", seq);
recordable!(VehicleStatus, "perch.v1.VehicleStatus", seq);
recordable!(ArenaTruth, "perch.v1.ArenaTruth", seq, truth);
recordable!(
    SupervisorStatus,
    "perch.v1.SupervisorStatus",
    seq,
    supervisor
);
recordable!(ProcessStats, "perch.v1.ProcessStats", seq);
recordable!(LogLine, "perch.v1.LogLine", seq, log_line);

impl Recordable for Setpoint {
    const SCHEMA: &'static str = "perch.v1.Setpoint";
    fn seq(&self) -> Option<u64> {
        Some(self.seq)
    }
    fn publish_ns(&self) -> u64 {
        self.publish_ns
    }
    fn phase(&self) -> Option<u8> {
        Some(self.phase)
    }
    fn observe(&self, scene: &mut crate::Scene, out: &mut Vec<crate::Derived>) {
        scene.setpoint(self, out)
    }
}

/// Operator requests carry a request id, not a publisher sequence (several CLIs may publish):
/// they are recorded and counted, but not gap-checked.
impl Recordable for OperatorRequest {
    const SCHEMA: &'static str = "perch.v1.OperatorRequest";
    fn seq(&self) -> Option<u64> {
        None
    }
    fn publish_ns(&self) -> u64 {
        self.publish_ns
    }
    fn observe(&self, scene: &mut crate::Scene, out: &mut Vec<crate::Derived>) {
        scene.operator(self, out)
    }
}

/// Faults injected into the simulated arena (tests, `perch fault`): like operator requests,
/// identified by a request id, recorded but not gap-checked, so a recording shows when a
/// fault began beside what the pipeline did about it.
impl Recordable for ArenaFault {
    const SCHEMA: &'static str = "perch.v1.ArenaFault";
    fn seq(&self) -> Option<u64> {
        None
    }
    fn publish_ns(&self) -> u64 {
        self.publish_ns
    }
    fn observe(&self, scene: &mut crate::Scene, out: &mut Vec<crate::Derived>) {
        scene.fault(self, out)
    }
}

/// One recorded channel.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSpec {
    /// The pipeline topic.
    pub topic: Topic,
    /// The MCAP topic: the service name without `perch/v1/<ns>`, e.g. `/mocap/frame`.
    pub name: String,
    /// The schema name, e.g. `perch.v1.MocapFrame`.
    pub schema_name: &'static str,
    /// The JSON schema (encoding `jsonschema`) of the channel's JSON messages.
    pub schema: String,
    /// Whether gaps are counted on the messages' `seq`.
    pub has_seq: bool,
}

/// The MCAP topic of a pipeline topic: `/mocap/frame`, `/guidance/setpoint`, `/mocap/stats`...
pub fn channel_name(topic: Topic) -> String {
    let full = topic.service_name("x");
    full.trim_start_matches("perch/")
        .split_once('/')
        .and_then(|(_, rest)| rest.split_once('/'))
        .map(|(_, tail)| format!("/{tail}"))
        .unwrap_or(full)
}

fn spec<T: Recordable>(topic: Topic) -> ChannelSpec {
    ChannelSpec {
        topic,
        name: channel_name(topic),
        schema_name: T::SCHEMA,
        schema: json_schema::<T>(T::SCHEMA),
        has_seq: T::default().seq().is_some(),
    }
}

/// Every channel the recorder writes, in a fixed order (the channel index of the recorder).
pub fn recorded_channels() -> Vec<ChannelSpec> {
    let mut v = vec![
        spec::<MocapFrame>(Topic::Frame),
        spec::<Setpoint>(Topic::Setpoint),
        spec::<Verdict>(Topic::Verdict),
        spec::<Command>(Topic::Command),
        spec::<VehicleStatus>(Topic::Vehicles),
        spec::<OperatorRequest>(Topic::Operator),
        spec::<ArenaTruth>(Topic::Truth),
        spec::<SupervisorStatus>(Topic::SupervisorStatus),
        spec::<ArenaFault>(Topic::Fault),
    ];
    for p in STATS_PROCESSES {
        v.push(spec::<ProcessStats>(Topic::Stats(p)));
    }
    for p in LOG_PROCESSES {
        v.push(spec::<LogLine>(Topic::Log(p)));
    }
    v
}

/// The JSON schema of `T`'s JSON form, inferred from a default value: objects with every
/// field required, `u*`/`i*` as integers, floats as numbers or null (serde_json writes NaN and
/// infinities as null), fixed-size arrays with their length, names as strings.
pub fn json_schema<T: Serialize + Default>(title: &str) -> String {
    let v = serde_json::to_value(T::default()).unwrap_or(Value::Null);
    let mut s = infer(&v);
    if let Value::Object(m) = &mut s {
        m.insert(
            "$schema".into(),
            json!("https://json-schema.org/draft/2020-12/schema"),
        );
        m.insert("title".into(), json!(title));
        m.insert(
            "description".into(),
            json!("perch message (see the perch-ipc crate): NED metres, m/s, rad; *_ns are CLOCK_MONOTONIC ns; enums travel as u8"),
        );
    }
    s.to_string()
}

fn infer(v: &Value) -> Value {
    match v {
        Value::Null => json!({}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::Number(n) if n.is_f64() => json!({"type": ["number", "null"]}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Array(a) => {
            let items = a.first().map(infer).unwrap_or_else(|| json!({}));
            json!({"type": "array", "items": items, "minItems": a.len(), "maxItems": a.len()})
        }
        Value::Object(o) => {
            let mut props = Map::new();
            for (k, v) in o {
                props.insert(k.clone(), infer(v));
            }
            let required: Vec<&String> = o.keys().collect();
            json!({"type": "object", "properties": props, "required": required})
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn names_drop_the_namespace_prefix() {
        assert_eq!(channel_name(Topic::Frame), "/mocap/frame");
        assert_eq!(channel_name(Topic::Stats("link")), "/link/stats");
        assert_eq!(channel_name(Topic::Log("guidance")), "/guidance/log");
        assert_eq!(channel_name(Topic::SupervisorStatus), "/supervisor/status");
    }

    #[test]
    fn every_service_of_the_pipeline_has_a_channel_and_an_object_schema() {
        let ch = recorded_channels();
        assert_eq!(ch.len(), 13 + LOG_PROCESSES.len());
        assert!(ch.iter().any(|c| c.name == "/arena/fault" && !c.has_seq));
        let mut names: Vec<_> = ch.iter().map(|c| c.name.clone()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ch.len(), "channel names are unique");
        assert!(ch.iter().any(|c| c.name == "/mocap/log" && c.has_seq));
        for c in &ch {
            let s: Value = serde_json::from_str(&c.schema).expect("valid JSON");
            assert_eq!(s["type"], "object", "{}", c.name);
            assert!(s["properties"].as_object().is_some_and(|p| !p.is_empty()));
        }
        assert!(
            !ch.iter()
                .find(|c| c.topic == Topic::Operator)
                .unwrap()
                .has_seq
        );
    }

    #[test]
    fn schema_types_follow_the_fields() {
        let s: Value = serde_json::from_str(&json_schema::<Setpoint>("t")).unwrap();
        let p = &s["properties"];
        assert_eq!(p["seq"]["type"], "integer");
        assert_eq!(p["reference"]["properties"]["z_r"]["type"][0], "number");
        let veh = &p["vehicles"];
        assert_eq!(veh["maxItems"], 2);
        assert_eq!(veh["items"]["properties"]["position"]["maxItems"], 3);
        let s: Value = serde_json::from_str(&json_schema::<ProcessStats>("t")).unwrap();
        assert_eq!(s["properties"]["process"]["type"], "string");
        let s: Value = serde_json::from_str(&json_schema::<LogLine>("t")).unwrap();
        assert_eq!(s["properties"]["message"]["type"], "string");
        assert_eq!(s["properties"]["level"]["type"], "integer");
    }
}
