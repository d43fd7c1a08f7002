//! Service names and QoS: the only place they are spelled.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// The contract version in every service name and type name.
pub const CONTRACT: &str = "v1";

/// The environment variable that sets a pipeline instance's namespace.
pub const NAMESPACE_ENV: &str = "PERCH_NS";

/// The namespace when none is configured.
pub const DEFAULT_NAMESPACE: &str = "default";

/// A publish-subscribe service of the pipeline (each is paired with an event service of the same
/// name, so a consumer can block on new data).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// [`crate::MocapFrame`] from mocap.
    Frame,
    /// [`crate::Setpoint`] from guidance.
    Setpoint,
    /// [`crate::Verdict`] from safety.
    Verdict,
    /// [`crate::Command`] from safety.
    Command,
    /// [`crate::VehicleStatus`] from link.
    Vehicles,
    /// [`crate::OperatorRequest`] from the CLI.
    Operator,
    /// [`crate::SupervisorStatus`] from `perch up`.
    SupervisorStatus,
    /// [`crate::SupervisorControl`] to `perch up`.
    SupervisorControl,
    /// [`crate::ProcessStats`] of the named process.
    Stats(&'static str),
    /// [`crate::BenchHop`] of `perch bench`'s bare baseline.
    BenchHop,
    /// [`crate::ArenaTruth`] from the simulated arena.
    Truth,
    /// [`crate::ArenaFault`] to the simulated arena (tests, `perch fault`).
    Fault,
    /// [`crate::LinkPreflight`] from link: parameters, autopilot, local position, TIMESYNC.
    Preflight,
    /// [`crate::MocapFacts`] from mocap: how it reads Motive.
    MocapFacts,
    /// [`crate::GuidanceFacts`] from guidance: its speeds and the contact geometry.
    GuidanceFacts,
    /// [`crate::LogLine`]s of the named process: its warnings and errors.
    ///
    /// One service per process rather than one shared `log` service: every service here
    /// allows [`QOS`]`.max_publishers` = 2 publishers (a swapped process overlapping its
    /// predecessor), and a shared service would need one per process plus the overlaps, and
    /// would let one process's burst overwrite another's lines in a subscriber's buffer.
    /// The process's name is in the message too, so a reader of several needs no lookup.
    Log(&'static str),
}

/// The stats topics of the pipeline's processes, in pipeline order.
pub const STATS_PROCESSES: &[&str] = &["mocap", "guidance", "safety", "link"];

/// The processes whose log lines ([`Topic::Log`]) are recorded and served: every process
/// that `perch up` starts.
pub const LOG_PROCESSES: &[&str] = &[
    "arena", "mocap", "guidance", "safety", "link", "recorder", "view",
];

/// Quality of service of a topic. Consumers that want the latest value subscribe with
/// `buffer = 1`; a consumer that must see every sample (the recorder) asks for up to
/// `max_buffer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late joiner gets.
    pub history: usize,
    /// The largest subscriber buffer the service allows.
    pub max_buffer: usize,
    /// The buffer of a latest-value subscriber.
    pub latest_buffer: usize,
    /// Publishers at once (2: a swapped process may overlap its predecessor).
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Nodes at once.
    pub max_nodes: usize,
}

/// Publishers at once of the request topics (operator, supervisor control, faults): more
/// CLI commands waiting for their acknowledgements than an operator can type.
pub const OPERATOR_PUBLISHERS: usize = 16;

/// The QoS every pipeline topic uses: latest value, history 1, safe overflow (a publisher
/// overwrites the oldest sample and never blocks, so no reader can stall a real-time loop).
pub const QOS: Qos = Qos {
    history: 1,
    max_buffer: 256,
    latest_buffer: 1,
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 32,
};

impl Topic {
    /// The service name, e.g. `perch/v1/<ns>/mocap/frame`.
    pub fn service_name(self, ns: &str) -> String {
        let tail = match self {
            Topic::Frame => "mocap/frame".to_string(),
            Topic::Setpoint => "guidance/setpoint".to_string(),
            Topic::Verdict => "safety/verdict".to_string(),
            Topic::Command => "safety/command".to_string(),
            Topic::Vehicles => "link/vehicles".to_string(),
            Topic::Operator => "operator/request".to_string(),
            Topic::SupervisorStatus => "supervisor/status".to_string(),
            Topic::SupervisorControl => "supervisor/control".to_string(),
            Topic::Stats(p) => format!("{p}/stats"),
            Topic::Log(p) => format!("{p}/log"),
            Topic::BenchHop => "bench/hop".to_string(),
            Topic::Truth => "arena/truth".to_string(),
            Topic::Fault => "arena/fault".to_string(),
            Topic::Preflight => "link/preflight".to_string(),
            Topic::MocapFacts => "mocap/facts".to_string(),
            Topic::GuidanceFacts => "guidance/facts".to_string(),
        };
        format!("perch/{CONTRACT}/{ns}/{tail}")
    }

    /// True for the pipeline's streams (frame, setpoint, verdict, command, vehicles): one
    /// publisher each, so a second producer (a second guidance, a same-user process that
    /// would inject commands past safety) fails at start instead of mixing its samples in.
    pub fn single_publisher(self) -> bool {
        matches!(
            self,
            Topic::Frame | Topic::Setpoint | Topic::Verdict | Topic::Command | Topic::Vehicles
        )
    }

    /// The QoS of this topic: one publisher for the pipeline's streams; operator requests,
    /// supervisor control and arena faults may come from several tools at once (each CLI
    /// command keeps its publisher until it is acknowledged).
    pub fn qos(self) -> Qos {
        match self {
            t if t.single_publisher() => Qos {
                max_publishers: 1,
                ..QOS
            },
            Topic::Operator | Topic::SupervisorControl | Topic::Fault => Qos {
                max_publishers: OPERATOR_PUBLISHERS,
                ..QOS
            },
            _ => QOS,
        }
    }

    /// Opens (or creates) the publish-subscribe service of this topic with its QoS.
    pub fn pubsub<T, S>(
        self,
        node: &Node<S>,
        ns: &str,
    ) -> Result<publish_subscribe::PortFactory<S, T, ()>, OpenError>
    where
        T: std::fmt::Debug + ZeroCopySend + 'static,
        S: Service,
    {
        let name = self.name(ns)?;
        let q = self.qos();
        node.service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .history_size(q.history)
            .subscriber_max_buffer_size(q.max_buffer)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .open_or_create()
            .map_err(|e| OpenError {
                service: self.service_name(ns),
                what: "publish-subscribe",
                cause: format!("{e:?}"),
            })
    }

    /// Opens (or creates) the event service paired with this topic.
    pub fn event<S: Service>(
        self,
        node: &Node<S>,
        ns: &str,
    ) -> Result<event::PortFactory<S>, OpenError> {
        let name = self.name(ns)?;
        let q = self.qos();
        node.service_builder(&name)
            .event()
            .max_notifiers(q.max_publishers + 2)
            .max_listeners(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .open_or_create()
            .map_err(|e| OpenError {
                service: self.service_name(ns),
                what: "event",
                cause: format!("{e:?}"),
            })
    }

    fn name(self, ns: &str) -> Result<ServiceName, OpenError> {
        let s = self.service_name(ns);
        ServiceName::new(&s).map_err(|e| OpenError {
            service: s,
            what: "service name",
            cause: format!("{e:?}"),
        })
    }
}

/// Opening a topic's service failed.
#[derive(Debug, Clone)]
pub struct OpenError {
    /// The service name.
    pub service: String,
    /// Which part (publish-subscribe, event, service name).
    pub what: &'static str,
    /// iceoryx2's reason.
    pub cause: String,
}

impl std::fmt::Display for OpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cannot open the {} service `{}`: {}",
            self.what, self.service, self.cause
        )?;
        if self.cause.contains("ExceedsMaxSupportedPublishers") {
            write!(
                f,
                " (one publisher per pipeline stream: another process already publishes it; a second producer of this stream is running in this namespace)"
            )?;
        }
        if self.cause.contains("IncompatibleTypes") {
            write!(
                f,
                " (another binary built from a different perch contract holds this service)"
            )?;
        }
        Ok(())
    }
}
impl std::error::Error for OpenError {}

/// The namespace of this pipeline instance: `PERCH_NS` from the environment, else `default`.
/// Only letters, digits, `-` and `_` are allowed, so it is a valid service-name segment.
pub fn namespace_from_env() -> Result<String, String> {
    let ns = std::env::var(NAMESPACE_ENV).unwrap_or_else(|_| DEFAULT_NAMESPACE.to_string());
    validate_namespace(&ns)?;
    Ok(ns)
}

/// Checks a namespace: 1 to 32 of letters, digits, `-` and `_`.
pub fn validate_namespace(ns: &str) -> Result<(), String> {
    if ns.is_empty()
        || ns.len() > 32
        || !ns
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(format!(
            "namespace `{ns}` must be 1-32 letters, digits, `-` or `_`"
        ));
    }
    Ok(())
}
