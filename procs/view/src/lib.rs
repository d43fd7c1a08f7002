//! # perch-view: the landing, live, in Foxglove
//!
//! A process of the pipeline that serves its services over the Foxglove WebSocket protocol
//! (WebSocket subprotocol `foxglove.sdk.v1`, the name the SDK negotiates; a client that offers
//! only the older `foxglove.websocket.v1` is refused at the handshake), so that Foxglove (the
//! desktop or web app, or any client of the protocol) connects to `ws://127.0.0.1:8765` and
//! shows the flight: the two vehicles, the
//! platform, the cone of eqs. 27-29 at the current z_r, the reference point, the set-points
//! and the paths in the 3D panel; phases, safety states and operator requests in the log
//! panel; every perch channel (`/mocap/frame`, `/guidance/setpoint`, `/safety/verdict`, ...)
//! for the plots. `docs/foxglove-layout.json` is a layout for it. The channels are those of a
//! recording (see `perch-channels`): a recording opens in the same layout.
//!
//! ## It never slows the pipeline
//! - It only reads: one subscriber per service with its own buffer (`[view] buffer`, 64), and
//!   **no listener**, so the pipeline's publishers send it no notifications; it polls the
//!   buffers every `poll_ms` (10 ms). The services overflow safely (a full buffer loses its
//!   oldest sample, the publisher never waits): a view that falls behind loses samples, counted
//!   on each channel's sequence (`gaps` in `view/stats`), and costs the publishers nothing.
//! - Nothing is serialised for a channel no client subscribed to (the well-known ones are not
//!   even derived): with no client the view reads the buffers and keeps the latest state.
//! - Each client has a queue of `backlog` messages in the server; a client that falls behind
//!   loses the oldest (the SDK drops them and says so in its log, at most every 30 s).
//! - The process runs at nice 10 (`[view] nice`), its server on one worker thread.
//!
//! ## Operator actions (`[view] operator = true`)
//! Off by default: the view only reads. With `operator = true` the server also advertises
//! Foxglove services ([`operator::SERVICES`]): `/perch/start`, `/perch/land`, `/perch/hold`,
//! `/perch/resume`, `/perch/abort` and `/perch/stop`, JSON requests with JSON schemas (`{}`;
//! a land's `{"law": "jerk-limited"}`, with an optional `"feed_forward"`). Each call goes
//! through [`perch_operator`], the code of `perch start|land|...`: the response is
//! `{"message": LINE}` with the line the command prints, and a request the pipeline does not
//! take is an error response with the command's reason. The calls are answered on the
//! server's blocking pool, at most [`operator::MAX_CALLS`] at once and an abort beside them (each holds its own node,
//! subscribers and listeners for the seconds it waits, as a `perch` command does), never on
//! the poll loop, which goes on reading its buffers while a call waits. A bind that is not loopback also needs
//! `operator_remote = true`, or the configuration is refused: the protocol has no
//! authentication, and whoever reaches the port could land and abort the vehicles. In
//! Foxglove, the *Service Call* panel calls them (`docs/foxglove-layout.json` has Land and
//! Abort).
//!
//! ## Bad input
//! A client message the server cannot parse is answered with an error status by the SDK, and
//! counted here (`client-rejected` in `view/stats`); the log gets one line per 10 s with the
//! count and the latest reason ([`logging`]), never one per message, and never a panic. A
//! bad request to an operator service (not JSON, an unknown law or key) is answered with an
//! error response saying why and counted the same way.
//!
//! ## The SDK
//! [`foxglove`] 0.30 is the official Foxglove SDK for Rust, maintained by Foxglove
//! Technologies in `foxglove/foxglove-sdk` (the same repository as their C++ and Python SDKs,
//! MIT licensed, released every few weeks), and the reference implementation of the WebSocket
//! protocol the Foxglove app speaks. It fits because it does what the view needs and nothing
//! has to be written again here: the protocol's handshake, advertisements, subscriptions and
//! per-client queues with drop-oldest ([`foxglove::WebSocketServer`]), raw channels for
//! JSON with a JSON schema ([`foxglove::RawChannel`]), and `has_sinks()` to know whether a
//! client listens. Its weight: tokio and tungstenite (pure Rust); its default features add
//! aws-lc-rs (TLS, a long C build), lz4 and zstd, all left out (`default-features = false,
//! features = ["websocket"]`): the server binds loopback by default, and a remote operator
//! reaches it through an authenticated tunnel, not TLS in this process. Its MSRV is 1.88
//! (iceoryx2 0.10 needs 1.89 already). Its well-known message types encode as protobuf;
//! the view sends the JSON forms instead, built once in `perch-channels` for the recorder
//! and the view alike, so the live view and a recording cannot differ.
//!
//! ```no_run
//! use perch_common::{PipelineFile, Shutdown};
//! let file = PipelineFile::load("pipeline.toml").unwrap();
//! let cfg = perch_view::ViewConfig::load(&file).unwrap();
//! let totals = perch_view::run(&cfg, "default", &Shutdown::install()).unwrap();
//! println!("{} samples, {} messages to clients", totals.samples, totals.sent);
//! ```

mod config;
pub mod logging;
pub mod operator;
mod process;

pub use config::{InvalidValue, LoadError, ViewConfig};
pub use logging::init_logging;
pub use process::{run, RunError, ViewTotals};
