//! # perch-bridge: the pipeline's services across hosts, over Zenoh
//!
//! iceoryx2 is one host. The bridge is the process that carries chosen services to other
//! hosts (an operator's laptop, a second recorder) through Zenoh, off the 100 Hz path, and
//! takes remote operator requests in, with access control:
//! - **Out.** Each service of `[bridge] topics` (frame, setpoint, verdict, command, vehicles,
//!   supervisor status, every process's stats, log lines, the arena's truth) is read by a
//!   subscriber of its own (`buffer` samples, **no listener**: the pipeline's publishers send
//!   the bridge no notifications) every `poll_ms`, encoded in CBOR and queued; a thread of
//!   its own puts each sample on its Zenoh key, `perch/v1/<namespace>/<service>` (the
//!   iceoryx2 service name), encoding `application/cbor;perch.v1.<Type>` (see
//!   [`perch_remote`] for the format and why).
//! - **It never waits.** The queue between the two is bounded (`queue` samples) and drops
//!   its oldest when full, counted (`queue-dropped` in `bridge/stats`); the services overflow
//!   safely (a bridge that falls behind loses samples, counted on their sequence numbers as
//!   `gaps`, and costs the publishers nothing); Zenoh's publishers drop rather than block on
//!   a congested link (`CongestionControl::Drop`). The process runs at nice 10.
//! - **The newest of each.** A query on a bridged key is answered with its newest sample
//!   ([`latest`]), as an iceoryx2 subscriber that joins late gets the service's history:
//!   `perch status --remote` reads the current values at once.
//! - **Operator requests in.** A remote request is a Zenoh query on
//!   `perch/v1/<namespace>/operator` with a JSON payload (`{"op": "abort"}`, `{"op": "land",
//!   "law": "jerk-limited"}`); the reply is the acknowledgement, `{"taken": bool, "message":
//!   LINE}`, an error reply when it was not taken. With `operator = false` (the default)
//!   every request is refused, counted (`operator-refused`) and logged at most once a
//!   second. With `operator = true` (which needs `credentials`) a request goes through
//!   [`perch_operator`], the path of `perch abort|land|...`, on a thread of its own, and the
//!   answer is the line the command prints. A query on a wildcard key or with a payload
//!   that is not a request is rejected and counted (`operator-rejected`), never a panic.
//! - **Authentication.** `credentials` names a file of `user:password` lines: the bridge
//!   then accepts only Zenoh sessions that present one of them (Zenoh's user/password
//!   authentication, an HMAC challenge at the transport's handshake); any other session is
//!   refused before it can read or ask anything. Without it, anyone who reaches the
//!   endpoint reads the services, so the default listens on loopback only. The traffic is
//!   not encrypted (no TLS in this build): the password never crosses the network, the
//!   samples and requests do.
//!
//! Queries on a key as the request-response of operator requests rather than a request
//! topic and an acknowledgement topic: a reply goes back to the one who asked, and the
//! asker's timeout is Zenoh's, so two laptops never read each other's acknowledgements.
//!
//! ## The dependency
//! [`zenoh`] 1.10, `default-features = false`, features `transport_tcp` and `auth_usrpwd`
//! (TCP and user/password only: no QUIC, TLS, WebSocket, so no rustls/ring/quinn build).
//! iceoryx2's Zenoh tunnel would have been preferred, but its releases (`iceoryx2-tunnel`
//! and `iceoryx2-tunnel-zenoh` 0.8.1, `iceoryx2-services-tunnel` 0.9.3) are built against
//! iceoryx2 0.8 and 0.9, not the 0.10 of every perch process, and a tunnel mirrors
//! services as they are, with no place for refusing operator requests. Details in
//! [`perch_remote`].
//!
//! ```no_run
//! use perch_common::{PipelineFile, Shutdown};
//! let file = PipelineFile::load("pipeline.toml").unwrap();
//! let cfg = perch_bridge::BridgeConfig::load(&file).unwrap();
//! let totals = perch_bridge::run(&cfg, "default", &Shutdown::install()).unwrap();
//! println!("{} samples, {} published, {} dropped", totals.samples, totals.published, totals.dropped);
//! ```

mod config;
pub mod latest;
pub mod operator;
mod process;
pub mod queue;

pub use config::{BridgeConfig, InvalidValue, LoadError};
pub use operator::{OperatorTotals, ServeError};
pub use process::{run, BridgeTotals, RunError};
