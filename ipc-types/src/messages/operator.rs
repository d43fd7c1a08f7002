//! What the operator's tools send: land, abort, hold, resume, start and stop
//! (`operator/request`), aged by the receiver's clock.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

wire_enum!(
    /// What an [`OperatorRequest`] asks.
    OperatorOp {
        /// Start a landing with `law` (refused unless ready).
        Land = 0 => "land",
        /// Abort: climb to a safe separation and hold.
        Abort = 1 => "abort",
        /// Hold: freeze the reference.
        Hold = 2 => "hold",
        /// Resume after an operator hold.
        Resume = 3 => "resume",
        /// Start a flight: the link streams, requests OFFBOARD and arms both vehicles; guidance
        /// takes off and positions them (idle -> positioning -> ready).
        Start = 4 => "start",
        /// End a flight: both vehicles land where they are and are disarmed.
        Stop = 5 => "stop",
    }
);

/// `perch/v1/<ns>/operator/request`: land, abort, hold, resume from the operator.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.OperatorRequest")]
#[repr(C)]
pub struct OperatorRequest {
    /// A request id.
    pub id: u64,
    /// When the request was made, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// [`OperatorOp`] as u8.
    pub op: u8,
    /// [`Law`](crate::Law) as u8 (for `Land`).
    pub law: u8,
    /// [`FeedForward`] as u8 (for `Land`): the set-points' type_mask; 0 is the launch file's.
    pub feed_forward: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 5],
}

wire_enum!(
    /// Which set-points a landing sends ([`OperatorRequest::feed_forward`]).
    FeedForward {
        /// The launch file's type_mask for the law (`[guidance] type_mask` for the paper's laws,
        /// `[guidance.jerk_limited] type_mask`).
        Default = 0 => "default",
        /// Position only, type_mask 2552, as the paper flew.
        Off = 1 => "off",
        /// Position with velocity and acceleration feed-forward, type_mask 2048.
        On = 2 => "on",
    }
);

impl FeedForward {
    /// The type_mask it asks for (None: the launch file's).
    pub fn type_mask(self) -> Option<u16> {
        match self {
            FeedForward::Default => None,
            FeedForward::Off => Some(2552),
            FeedForward::On => Some(2048),
        }
    }
}

/// The oldest an operator request may be on arrival (the CLI waits 2 s for its
/// acknowledgements; a request older than that is nobody's any more), ns.
pub const OPERATOR_MAX_AGE_NS: u64 = 2_000_000_000;

/// An operator request that must not be acted on because of its time stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestAgeError {
    /// Stamped after its arrival on the receiver's clock (one CLOCK_MONOTONIC per host):
    /// forged or broken, never "fresh".
    Future {
        /// How far ahead, ns.
        ahead_ns: u64,
    },
    /// Older than [`OPERATOR_MAX_AGE_NS`] on arrival (e.g. the history sample a late
    /// subscriber gets).
    Stale {
        /// Its age, ns.
        age_ns: u64,
    },
}

impl std::fmt::Display for RequestAgeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RequestAgeError::Future { ahead_ns } => write!(
                f,
                "stamped {:.3} s after its arrival (a publisher's clock cannot be ahead on one host): not acted on",
                *ahead_ns as f64 / 1e9
            ),
            RequestAgeError::Stale { age_ns } => write!(
                f,
                "{:.1} s old on arrival (at most {:.1} s): not acted on",
                *age_ns as f64 / 1e9,
                OPERATOR_MAX_AGE_NS as f64 / 1e9
            ),
        }
    }
}

impl std::error::Error for RequestAgeError {}

impl OperatorRequest {
    /// Its age at `arrival_ns`, the receiver's CLOCK_MONOTONIC when it read the request:
    /// refused when stamped in the future or older than [`OPERATOR_MAX_AGE_NS`].
    pub fn age_on_arrival(&self, arrival_ns: u64) -> Result<u64, RequestAgeError> {
        match arrival_ns.checked_sub(self.publish_ns) {
            None => Err(RequestAgeError::Future {
                ahead_ns: self.publish_ns - arrival_ns,
            }),
            Some(age_ns) if age_ns > OPERATOR_MAX_AGE_NS => Err(RequestAgeError::Stale { age_ns }),
            Some(age_ns) => Ok(age_ns),
        }
    }
}
