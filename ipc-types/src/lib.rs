//! # perch-ipc: the contract between perch's processes
//!
//! Every message that crosses a process boundary in perch is defined here, with the name of the
//! iceoryx2 service that carries it and that service's quality of service. No process spells a
//! service name or a QoS value itself: it asks a [`Topic`] for them, so two binaries built from the
//! same contract always agree, and two built from different contracts fail loudly
//! (`IncompatibleTypes`) because every payload carries a versioned `#[type_name]`.
//! Where a message has rules of validity that its publisher and its receiver must share (an
//! [`ArenaFault`]'s: [`FaultSpec::validate`]), they are defined here too.
//!
//! ## Conventions (hold for every field of every message)
//! - Frames: positions, velocities and accelerations are in the arena's local **NED** frame
//!   (x north, y east, z down), in **metres**, **m/s** and **m/s²**. Angles in **radians**.
//!   Quaternions are `[w, x, y, z]`, rotating body (FRD) to NED.
//! - Time: every `*_ns` field is `CLOCK_MONOTONIC` in nanoseconds, the same clock in every process,
//!   so a cross-process latency is a subtraction. `0` means "not known".
//! - Every message has its own `seq` (the publisher's counter, starting at 1, +1 per message) and
//!   the `seq` of the input it was computed from, so a consumer can count gaps and follow a sample
//!   through the pipeline.
//! - Names follow the paper (Giuri et al., *Air-to-air automatic landing for multirotor UAVs*):
//!   `z_r = D_t - D_f` (relative vertical position, >= 0 when the follower is above the target),
//!   `dz_r` its derivative, `u` the commanded relative acceleration, `H_tf` the horizontal
//!   target-follower distance (eq. 27) and `H_b` the cone bound (eq. 28).
//! - Enumerations travel as `u8` and are decoded with `TryFrom`, so a bad value from a mismatched
//!   binary is an error, never undefined behaviour.
//!
//! ## Example
//! ```
//! use perch_ipc::{Topic, MocapFrame, BODY_TARGET};
//! let name = Topic::Frame.service_name("demo");
//! assert_eq!(name, "perch/v1/demo/mocap/frame");
//! let frame = MocapFrame::default();
//! assert!(!frame.bodies[BODY_TARGET].is_valid());
//! ```

mod fault;
mod messages;
mod preflight;
mod topics;

pub use fault::*;
pub use messages::*;
pub use preflight::*;
pub use topics::*;
