//! # perch-operator: the operator's requests and what the pipeline made of them
//!
//! One path from an operator's action to its answer, for every tool that acts: the `perch`
//! CLI (`perch start|land|hold|resume|abort|stop`) and the live view's Foxglove services
//! (`perch-view`, `[view] operator = true`). A request ([`perch_ipc::OperatorRequest`] on
//! `operator/request`) is published by an [`Operator`]; then the tool waits for each process
//! that acts on it to acknowledge it, up to [`ACK_WAIT`] each:
//! - guidance names in every setpoint the last request it handled and whether it took it
//!   (`Setpoint::operator_ack`, `operator_outcome`);
//! - safety names in every verdict the last request it applied (`Verdict::operator_ack`), and
//!   its verdict must show a hold, a resume or an abort;
//! - the link, for a start or a stop (which start and end the flights), names it in its
//!   vehicle status.
//!
//! [`request`] returns the line the operator reads when every one took it, or
//! [`OperatorError::NotTaken`] with why not (refused by guidance in phase X, no answer, no
//! guidance at all); [`land`] starts a landing from `ready` and returns once guidance shows
//! phase `landing`. The tool keeps its publisher until the answer: a request whose publisher
//! is gone may never reach a subscriber that had not read it yet.
//!
//! ```no_run
//! use perch_common::PerchNode;
//! use perch_ipc::{Law, FeedForward, OperatorOp};
//! let node = PerchNode::new("op-doc", "default").unwrap();
//! match perch_operator::request(&node, OperatorOp::Start) {
//!     Ok(line) => println!("{line}"),
//!     Err(e) => eprintln!("perch: {e}"),
//! }
//! let line = perch_operator::land(&node, Law::JerkLimited, FeedForward::Default).unwrap();
//! assert_eq!(line, "land (jerk-limited): started");
//! ```

mod landing;
mod publisher;
mod request;
mod wait;
mod watch;

pub use landing::{await_ready, land, start_landing};
pub use publisher::Operator;
pub use request::request;
pub use wait::{wait_for, wait_latest, ACK_WAIT};
pub use watch::{Recording, Watch};

/// An operator request that was not made, or not taken.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// The iceoryx2 node could not be created.
    #[error("{0}")]
    Node(#[from] perch_common::NodeError),
    /// A service could not be opened.
    #[error("{0}")]
    Open(#[from] perch_ipc::OpenError),
    /// The request could not be published.
    #[error("{0}")]
    Publish(#[from] perch_common::PublishError),
    /// The pipeline did not take the request: why, as the operator reads it.
    #[error("{0}")]
    NotTaken(String),
}
