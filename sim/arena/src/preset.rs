//! The two vehicles' parameters, each with its source.

use crate::gravity::G;

/// A vehicle's physical parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    /// Its name.
    pub name: &'static str,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Rotors.
    pub rotors: u32,
    /// Rotor radius, m.
    pub rotor_radius_m: f64,
    /// Largest collective thrust, N.
    pub thrust_max_n: f64,
    /// Time constant of the thrust direction (tilt) following its set-point, s.
    pub tilt_tau_s: f64,
    /// Time constant of the motors (collective thrust), s.
    pub motor_tau_s: f64,
    /// Linear drag per unit mass, 1/s (F = -m * drag * v_air).
    pub drag_per_s: f64,
    /// Distance of the gear's bottom below the rigid-body origin, m.
    pub gear_below_m: f64,
    /// Half-size of the gear's square footprint, m.
    pub gear_half_m: f64,
    /// Landing platform: height of its top above the rigid-body origin, m (0: none).
    pub platform_above_m: f64,
    /// Landing platform: half-size of its square top, m (0: none).
    pub platform_half_m: f64,
    /// MAV_TYPE of the heartbeat (13 hexarotor, 14 octorotor, 2 quadrotor).
    pub mav_type: u8,
}

/// CARRIER-1, the target: an octocopter with a landing platform.
///
/// | number | value | source |
/// |---|---|---|
/// | mass | 2.9 kg | the paper, section 6 |
/// | rotors | 8 | the paper ("octocopter") |
/// | thrust/weight | 2.5 (T_max = 71.1 N, hover thrust 0.40) | engineering estimate of "a high thrust-to-weight ratio" (paper) |
/// | rotor radius | 0.127 m (10-inch props) | engineering estimate for a 2.9 kg octocopter |
/// | tilt time constant | 0.12 s | engineering estimate (attitude loop of a mid-size multirotor at PX4 default MC_*_P gains) |
/// | motor time constant | 0.05 s | engineering estimate (10-inch props) |
/// | linear drag | 0.25 1/s | engineering estimate (rotor drag of multirotors, 0.1-0.5 1/s) |
/// | gear below origin | 0.25 m | engineering estimate |
/// | platform | 0.50 x 0.50 m, top 0.12 m above the origin | engineering estimate of the paper's "custom landing platform" (fig. 3) |
pub const CARRIER_1: Preset = Preset {
    name: "CARRIER-1",
    mass_kg: 2.9,
    rotors: 8,
    rotor_radius_m: 0.127,
    thrust_max_n: 2.5 * 2.9 * G,
    tilt_tau_s: 0.12,
    motor_tau_s: 0.05,
    drag_per_s: 0.25,
    gear_below_m: 0.25,
    gear_half_m: 0.25,
    platform_above_m: 0.12,
    platform_half_m: 0.25,
    mav_type: 14,
};

/// ANT-R, the follower: a racer quadrotor.
///
/// | number | value | source |
/// |---|---|---|
/// | mass | 0.73 kg | the paper, section 6 |
/// | rotors | 4 | the paper ("quadcopter") |
/// | thrust/weight | 4.0 (T_max = 28.6 N, hover thrust 0.25) | engineering estimate for a racer ("high thrust to weight") |
/// | rotor radius | 0.0635 m (5-inch props) | engineering estimate for a racer |
/// | tilt time constant | 0.06 s | engineering estimate (agile racer) |
/// | motor time constant | 0.02 s | engineering estimate (5-inch props) |
/// | linear drag | 0.30 1/s | engineering estimate |
/// | gear below origin | 0.05 m; footprint 0.16 x 0.16 m | engineering estimate |
pub const ANT_R: Preset = Preset {
    name: "ANT-R",
    mass_kg: 0.73,
    rotors: 4,
    rotor_radius_m: 0.0635,
    thrust_max_n: 4.0 * 0.73 * G,
    tilt_tau_s: 0.06,
    motor_tau_s: 0.02,
    drag_per_s: 0.30,
    gear_below_m: 0.05,
    gear_half_m: 0.08,
    platform_above_m: 0.0,
    platform_half_m: 0.0,
    mav_type: 2,
};

impl Preset {
    /// The preset of this name.
    pub fn by_name(name: &str) -> Option<Preset> {
        match name {
            "CARRIER-1" => Some(CARRIER_1),
            "ANT-R" => Some(ANT_R),
            _ => None,
        }
    }
    /// The normalised collective thrust that holds the vehicle's own weight.
    pub fn hover_thrust(&self) -> f64 {
        self.mass_kg * G / self.thrust_max_n
    }
    /// Total rotor disc area, m².
    pub fn disc_area_m2(&self) -> f64 {
        self.rotors as f64 * std::f64::consts::PI * self.rotor_radius_m.powi(2)
    }
}

/// z_r = D_t - D_f (rigid-body origins) when the follower's gear rests on the target's
/// platform: the platform's height above the target's origin plus the follower's gear below its
/// own origin. With the default presets 0.12 + 0.05 = 0.17 m.
pub fn contact_z_r(target: &Preset, follower: &Preset) -> f64 {
    target.platform_above_m + follower.gear_below_m
}
