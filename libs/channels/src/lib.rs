//! # perch-channels: what a recording and the live view hold
//!
//! Two kinds of channels, the same in an MCAP recording (perch-recorder) and on the live
//! Foxglove WebSocket server (perch-view):
//!
//! - **The perch channels**: one per pipeline service (`/mocap/frame`, `/guidance/setpoint`,
//!   ...), JSON messages with a JSON schema inferred from the contract's types
//!   ([`recorded_channels`], [`json_schema`]), so they cannot drift from `perch-ipc`.
//! - **The well-known channels**: Foxglove's own schemas, derived from those samples by a
//!   [`Scene`]: `/tf` (`foxglove.FrameTransforms`: map -> world (NED) -> target, follower, and
//!   the arena's truth frames), `/scene` (`foxglove.SceneUpdate`: the two vehicles as boxes of
//!   their size, the platform, the cone of eqs. 27-29 at the current z_r, the reference point
//!   and the set-points), `/path/reference` and `/path/follower` (`foxglove.PosesInFrame`) and
//!   `/log` (`foxglove.Log`: phase and safety changes, operator requests, faults, processes
//!   that exit, and every process's warnings and errors from its `<process>/log` service). Their messages are JSON valid under the official JSON schemas, which this crate
//!   ships ([`WellKnown::schema`], copied from the `@foxglove/schemas` package), so Foxglove's
//!   3D panel shows a recording as it shows the live view.
//!
//! The cone is drawn as safety enforces it ([`Geometry::h_b`]: eq. 28 on the gap above
//! contact, with the platform's floor), from the launch file's `[safety]` keys.
//!
//! ```
//! use perch_channels::{Derived, Geometry, Recordable, Scene, SceneRates, WellKnown};
//! use perch_ipc::{BodyPose, MocapFrame};
//!
//! let mut scene = Scene::new(Geometry::default(), SceneRates::default());
//! let body = |d: f64| BodyPose {
//!     position: [0.0, 0.0, d],
//!     quat_wxyz: [1.0, 0.0, 0.0, 0.0],
//!     valid: 1,
//!     ..Default::default()
//! };
//! let frame = MocapFrame { seq: 1, capture_ns: 1_000, bodies: [body(-1.5), body(-3.0)], ..Default::default() };
//! let mut out: Vec<Derived> = Vec::new();
//! frame.observe(&mut scene, &mut out);
//! let topics: Vec<&str> = out.iter().map(|d| d.channel.topic()).collect();
//! assert_eq!(topics, ["/tf", "/relative", "/scene", "/path/reference", "/path/follower"]);
//! assert_eq!(WellKnown::Scene.schema_name(), "foxglove.SceneUpdate");
//! ```

mod gaps;
mod geometry;
mod perch;
mod scene;

pub use gaps::{SeqEvent, SeqTracker};
pub use geometry::{Geometry, GeometryError};
pub use perch::{channel_name, json_schema, recorded_channels, ChannelSpec, Recordable};
pub use scene::{Derived, Scene, SceneRates, WellKnown, WELL_KNOWN};
