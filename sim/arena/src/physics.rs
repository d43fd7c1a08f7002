//! Rigid-body translational dynamics with tilt and motor lag, the proximity models and contact.
//! Pure functions of the state; no I/O, no randomness (the turbulence draws come in).

use crate::gravity::G;
use crate::preset::Preset;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// One vehicle's true state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Position of the rigid-body origin, NED, m.
    pub p: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub v: Vector3<f64>,
    /// Acceleration of the last step, NED, m/s².
    pub a: Vector3<f64>,
    /// Unit direction of the thrust (hover: [0, 0, -1]).
    pub n: Vector3<f64>,
    /// Heading, rad.
    pub yaw: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Collective thrust of the rotors, N (after the motor lag, before ground effect).
    pub thrust_n: f64,
}

impl Body {
    /// At rest at `p`, level, heading `yaw`, motors off.
    pub fn at_rest(p: Vector3<f64>, yaw: f64) -> Self {
        Self {
            p,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            n: -Vector3::z(),
            yaw,
            yaw_rate: 0.0,
            thrust_n: 0.0,
        }
    }
    /// Attitude (body FRD to NED) from the thrust direction and the heading.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        attitude_of(self.n, self.yaw)
    }
}

/// The attitude whose body z axis is `-n` (thrust along body -z) with heading `yaw`.
pub fn attitude_of(n: Vector3<f64>, yaw: f64) -> UnitQuaternion<f64> {
    let zb = -n.normalize();
    let xc = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let mut yb = zb.cross(&xc);
    if yb.norm() < 1e-9 {
        yb = Vector3::y();
    }
    let yb = yb.normalize();
    let xb = yb.cross(&zb);
    let m = Matrix3::from_columns(&[xb, yb, zb]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// What the autopilot asks of the airframe for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Thrust set-point vector, normalised (PX4's `thrust_sp`, NED; hover = [0, 0, -hover]).
    /// Zero when disarmed.
    pub thrust_sp: Vector3<f64>,
    /// Heading set-point, rad.
    pub yaw_sp: f64,
    /// Yaw rate limit, rad/s.
    pub yaw_rate_max: f64,
    /// Yaw P gain, 1/s.
    pub yaw_p: f64,
}

/// Advances the actuators (tilt, motors, yaw) by `dt`.
pub fn actuate(body: &mut Body, preset: &Preset, act: &Actuation, dt: f64) {
    let mag = act.thrust_sp.norm();
    let t_cmd = (mag * preset.thrust_max_n).clamp(0.0, preset.thrust_max_n);
    body.thrust_n += (t_cmd - body.thrust_n) * (dt / preset.motor_tau_s).min(1.0);
    if mag > 1e-6 {
        let n_des = act.thrust_sp / mag;
        body.n += (n_des - body.n) * (dt / preset.tilt_tau_s).min(1.0);
        body.n = body.n.normalize();
    }
    let mut e = act.yaw_sp - body.yaw;
    e = (e + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    body.yaw_rate = (act.yaw_p * e).clamp(-act.yaw_rate_max, act.yaw_rate_max);
    if mag < 1e-6 {
        body.yaw_rate = 0.0;
    }
    body.yaw += body.yaw_rate * dt;
}

/// Cheeseman-Bennett (1955) ground effect: the thrust ratio T_IGE / T_OGE of a rotor of radius
/// `r` at height `z` above a surface, `1 / (1 - (R / 4z)^2)`, capped at `max` (the model
/// diverges at z = R/4). 1 far from the surface.
pub fn cheeseman_bennett(z: f64, r: f64, max: f64) -> f64 {
    if z <= r / 4.0 {
        return max;
    }
    let k = r / (4.0 * z);
    (1.0 / (1.0 - k * k)).min(max)
}

/// The fraction of a round jet's momentum flux that a square plate of half-size `half`
/// intercepts, the jet (Gaussian momentum-flux profile) having spread over `d` metres from an
/// initial radius `b0` with half-angle `spread_rad`: `1 - exp(-a² / b²)`, with `a` the radius
/// of the disc of the plate's area and `b = b0 + d tan(spread)`.
pub fn wake_fraction(d: f64, b0: f64, half: f64, spread_rad: f64) -> f64 {
    let a2 = 4.0 * half * half / std::f64::consts::PI;
    let b = b0 + d.max(0.0) * spread_rad.tan();
    1.0 - (-a2 / (b * b)).exp()
}

/// How much of `x` (a horizontal offset from a square's centre) lies over a square of
/// half-size `half`, tapered linearly to 0 over `taper` beyond its edge.
pub fn overlap(dx: f64, dy: f64, half: f64, taper: f64) -> f64 {
    let e = dx.abs().max(dy.abs()) - half;
    if e <= 0.0 {
        1.0
    } else if e >= taper {
        0.0
    } else {
        1.0 - e / taper
    }
}

/// A penalty contact's normal force (N, >= 0) for a penetration `pen` (m, > 0 inside) closing
/// at `closing` (m/s, > 0 pressing in), stiffness `k`, damping `c`.
pub fn normal_force(pen: f64, closing: f64, k: f64, c: f64) -> f64 {
    if pen <= 0.0 {
        return 0.0;
    }
    (k * pen + c * closing).max(0.0)
}

/// Coulomb friction (capped by `mu * normal`) on a horizontal relative velocity `v_rel`,
/// regularised below a small speed by a viscous slope `c` (N/(m/s)).
pub fn friction(v_rel: Vector3<f64>, normal: f64, mu: f64, c: f64) -> Vector3<f64> {
    let vh = Vector3::new(v_rel.x, v_rel.y, 0.0);
    let s = vh.norm();
    if s < 1e-9 || normal <= 0.0 {
        return Vector3::zeros();
    }
    -vh / s * (c * s).min(mu * normal)
}

/// Integrates one body over `dt` (semi-implicit Euler) under its rotor thrust (times the ground
/// effect factor), gravity, linear drag against `wind` and the external force `f_ext` (N).
pub fn integrate(
    body: &mut Body,
    preset: &Preset,
    ge_factor: f64,
    wind: Vector3<f64>,
    f_ext: Vector3<f64>,
    dt: f64,
) {
    let m = preset.mass_kg;
    let f = body.n * body.thrust_n * ge_factor + Vector3::new(0.0, 0.0, m * G)
        - (body.v - wind) * (m * preset.drag_per_s)
        + f_ext;
    body.a = f / m;
    body.v += body.a * dt;
    body.p += body.v * dt;
}
