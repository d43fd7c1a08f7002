//! The mocap samples the arena's cameras make: what Motive would measure, before NatNet encodes
//! it and before any fault alters it.

use perch_ipc::VEHICLES;

/// One body of a mocap frame, as Motive measured it (NED; converted to Y-up on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapBody {
    /// Motive rigid-body id.
    pub id: i32,
    /// Position, NED, m (with noise).
    pub position: [f64; 3],
    /// Attitude `[w, x, y, z]`, body FRD to NED (with noise).
    pub quat_wxyz: [f64; 4],
    /// Tracking valid.
    pub tracked: bool,
}

/// One mocap frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapSample {
    /// Frame number (counts camera frames since the arena started).
    pub frame_number: i32,
    /// Simulated time of the cameras' mid-exposure, ns.
    pub sim_ns: u64,
    /// `[target, follower]`.
    pub bodies: [MocapBody; VEHICLES],
}
