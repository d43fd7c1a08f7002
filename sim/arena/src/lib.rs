//! # perch-arena: the virtual flying arena
//!
//! What PX4 and Motive would be, on loopback: two PX4-like vehicles (the carrier CARRIER-1 and
//! the lander ANT-R) with PX4's cascaded position controller and commander rules, fed by the
//! vision poses the link forwards; the physics of two drones in close proximity (ground effect,
//! downwash, turbulence, contact); a NatNet server streaming both rigid bodies; MAVLink 2 per
//! vehicle over UDP with Wi-Fi-like impairments. Seeded and deterministic. As a library it runs
//! far faster than real time, so guidance and safety tests fly whole landings in milliseconds.
//!
//! ```
//! use perch_arena::{Arena, ArenaConfig, main_mode};
//! use mavlink::dialects::common::{MavCmd, MavResult};
//! let mut arena = Arena::new(ArenaConfig::default().ideal(), 7).unwrap();
//! arena.set_vision_loopback(Some(5_000_000)); // the link's job, 5 ms late
//! arena.run_for(0.5);
//! let px4 = arena.px4(0);
//! assert_eq!(px4.command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
//!            MavResult::MAV_RESULT_ACCEPTED);
//! assert!(px4.armed());
//! // OFFBOARD without a setpoint stream is refused, as PX4 does
//! assert_eq!(px4.command_long(MavCmd::MAV_CMD_DO_SET_MODE,
//!            [1.0, main_mode::OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0]),
//!            MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
//! let truth = arena.truth();
//! assert!(truth.bodies[0].position[2] < 0.0); // the carrier's origin is above the floor
//! ```

mod arena;
mod config;
mod mav;
mod natnet;
mod net;
mod physics;
mod preset;
mod px4;
mod run;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

pub use arena::{Arena, MocapBody, MocapSample, ProximityForces};
pub use config::{
    ArenaConfig, ArenaConfigError, LinkImpairment, MocapNoiseConfig, NetworkConfig, PhysicsConfig,
    Px4Params, VehicleConfig,
};
pub use mav::{MavCounters, MavVehicle, DEFAULT_INTERVAL_US, STREAMS};
pub use natnet::{encode_sample, frame_of, model_def, server_info};
pub use net::DelayLine;
pub use perch_ipc::{ArenaTruth, BODY_FOLLOWER, BODY_TARGET};
pub use physics::{
    attitude_of, cheeseman_bennett, friction, normal_force, overlap, wake_fraction, Actuation, Body,
};
pub use preset::{contact_z_r, Preset, ANT_R, CARRIER_1};
pub use px4::{
    auto_mode, landed_state, main_mode, Failsafe, HeartbeatFields, Mode, OffboardSetpoint, Px4,
    SetpointRejected,
};
pub use run::{parse_datagram, run, RunError, RunSummary, PROCESS};
