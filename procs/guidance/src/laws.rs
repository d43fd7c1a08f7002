//! The guidance laws of the paper (sections 3-4), pure: no I/O, no clock, no allocation.
//! The derivations are in the docs of [`Law`].

use perch_ipc::Law as WireLaw;

/// A step that reaches `z_r^o <= TOUCHDOWN_EPS` (metres) is the touchdown.
pub const TOUCHDOWN_EPS: f64 = 1e-9;

/// The relative acceleration bounds of eq. 6: `u ∈ [-acc, -dec]`, in the paper's signs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// `\ddot D_f^{dec} < 0`: the follower's largest upward deceleration, m/s².
    pub dec: f64,
    /// `\ddot D_f^{acc} > 0`: the follower's largest downward acceleration, m/s².
    pub acc: f64,
}

impl Bounds {
    /// The braking relative acceleration `-dec > 0`.
    pub fn brake(&self) -> f64 {
        -self.dec
    }
    /// The closing relative acceleration `-acc < 0`.
    pub fn close(&self) -> f64 {
        -self.acc
    }
    /// Clamps a relative acceleration into `[-acc, -dec]`.
    pub fn clamp(&self, u: f64) -> f64 {
        u.clamp(self.close(), self.brake())
    }
}

/// The relative reference state of eqs. 17-18: `(z_r^o, dz_r^o, u)`, plus the touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefState {
    /// `z_r^o`, metres, never below 0.
    pub z_r: f64,
    /// `dz_r^o`, m/s, negative while closing.
    pub dz_r: f64,
    /// `u`, the relative acceleration of the last step, m/s².
    pub u: f64,
    /// The relative jerk of the last step (its mean over the tick), m/s³; 0 for the laws of the
    /// paper.
    pub jerk: f64,
    /// True once `z_r^o` reached 0: the state is then `(0, 0, 0)` for good.
    pub landed: bool,
    /// `dz_r^o` on the tick `z_r^o` reached 0, before it was set to 0 (0 until then).
    pub touchdown_dz_r: f64,
}

impl RefState {
    /// The initial conditions of eqs. 20-21 from the measured `z_r(t_0)` and `dz_r(t_0)`. A start
    /// at `z_r <= 0` is already landed.
    pub fn initial(z_r: f64, dz_r: f64) -> Self {
        let mut s = Self {
            z_r,
            dz_r,
            u: 0.0,
            jerk: 0.0,
            landed: false,
            touchdown_dz_r: 0.0,
        };
        if z_r <= TOUCHDOWN_EPS {
            s.touch_down(dz_r);
        }
        s
    }

    pub(crate) fn touch_down(&mut self, dz_r: f64) {
        self.z_r = 0.0;
        self.dz_r = 0.0;
        self.u = 0.0;
        self.jerk = 0.0;
        self.landed = true;
        self.touchdown_dz_r = dz_r;
    }

    /// One step of eqs. 17-18 towards the requested speed `dz_want` (m/s): the speed change is
    /// clamped to the bounds (`u ∈ [-acc, -dec]`), a request within reach is met exactly (so a
    /// coast is `u = 0` exactly and a hold ends at `dz = 0` exactly), and a step that reaches
    /// `z_r^o <= 0` is the touchdown. Returns `u`.
    pub fn step_towards(&mut self, dz_want: f64, bounds: &Bounds, dt: f64) -> f64 {
        if self.landed {
            return 0.0;
        }
        let lo = self.dz_r + bounds.close() * dt;
        let hi = self.dz_r + bounds.brake() * dt;
        let (u, dz) = if dz_want.is_nan() || dz_want >= hi {
            // also a NaN request: brake, the safe side
            (bounds.brake(), hi)
        } else if dz_want <= lo {
            (bounds.close(), lo)
        } else {
            (bounds.clamp((dz_want - self.dz_r) / dt), dz_want)
        };
        let z = self.z_r + dz * dt;
        if z <= TOUCHDOWN_EPS {
            self.touch_down(dz);
        } else {
            self.z_r = z;
            self.dz_r = dz;
            self.u = u;
        }
        self.u
    }

    /// One step that brings the reference to rest without a jump: the speed goes to 0 at the
    /// braking bound (`-dec` when closing, `-acc` when separating) and `z_r^o` is then held.
    pub fn step_hold(&mut self, bounds: &Bounds, dt: f64) -> f64 {
        self.step_towards(0.0, bounds, dt)
    }
}

/// A guidance law: the command of one tick of eqs. 17-18.
///
/// # Names and signs (as the paper)
/// - `z_r = D_t - D_f >= 0`: the follower's height above the target (NED, so `D` grows downwards).
/// - `dz_r`: its rate, negative while the follower closes in.
/// - `u = ddz_r^o`: the commanded relative acceleration (eq. 7).
/// - `dec = \ddot D_f^{dec} < 0` (the follower's largest upward deceleration) and
///   `acc = \ddot D_f^{acc} > 0` (its largest downward acceleration), eq. 5. With the target hovering,
///   eq. 6 gives `ddz_r = -ddD_f`, so the relative bounds are **`u ∈ [-acc, -dec]`**: closing
///   (speeding the descent) is `u = -acc < 0`, braking is `u = -dec > 0`.
/// - `vmax = \dot D^o_max > 0`: the relative speed bound of bang-zero-bang (eq. 13).
///
/// Below, `a = acc > 0` and `b = -dec > 0` are the two magnitudes.
///
/// # Bang-bang: the switching curve of eq. 11, derived
/// From a state `(z, dz)` with `dz < 0`, braking at the full `u = b` brings `dz` to 0 after
/// `dz^2 / (2b)` of travel (`v dv = b dz`). The time-optimal control to `(0, 0)` therefore
/// accelerates towards the target (`u = -a`) until the state reaches the braking parabola
/// `z = dz^2 / (2b), dz < 0`, and brakes (`u = b`) on and below it:
///
/// ```text
/// u* = -dec (= b)   if dz < 0 and z <= dz^2 / (2b)      <=>  dz^2 sign(dz) <= 2 dec z
/// u* = -acc (= -a)  otherwise
/// ```
/// The paper prints the condition as `dz^2 sign(dz) <= -2 z`, which is the above with the braking
/// magnitude `b` left out: it is right only for `|dec| = 1 m/s²`. With Table 1's `dec = -2.5` the
/// paper's curve would brake at 2.5 times the needed distance. [`bang_bang_continuous`] is the
/// corrected eq. 11.
///
/// # Bang-zero-bang: eqs. 14-16, derived
/// The stopping time under braking `b` from `dz < 0` is `Δt = -dz / b = dz / dec` (> 0). The paper's
/// eq. 15 prints `-dz / dec`, which is negative. The position at rest is then
/// `ẑ = z + dz Δt + b Δt²/2 = z - dz^2 / (2b) = z + dz^2 / (2 dec)` (eq. 16 is right once Δt is);
/// with eq. 15 as printed, eq. 16 gives `z + 3 dz^2 / (2b) >= 0` and the law would never brake.
/// For `dz >= 0` nothing needs braking: `ẑ = z`. The corrected eq. 14 ([`bang_zero_bang_continuous`]):
///
/// ```text
/// u* = b    if ẑ < 0            (brake: the rest point would be below the target)
/// u* = b    if dz < -vmax       (shed a start speed above the bound)
/// u* = 0    if dz = -vmax       (coast at the speed limit)
/// u* = -a   otherwise
/// ```
/// The paper's middle case, `|dz| >= vmax -> 0`, would also coast forever when the follower starts
/// *separating* faster than `vmax`; only the closing speed needs bounding, since `-a` itself brings
/// a separating speed down.
///
/// # Discrete time without chattering (eqs. 17-19)
/// The reference is integrated with the semi-implicit Euler of eqs. 17-18 at `dt = 10 ms`:
/// `dz(k) = u dt + dz(k-1)`, `z(k) = dz(k) dt + z(k-1)`. A continuous switching law sampled at
/// `dt` crosses its curve between two ticks and then toggles between the bounds around it
/// (chattering), and its last tick overshoots `z = 0`. Instead, this module brakes on the
/// integrator's *own* braking curve and picks, at the switching tick, the intermediate `u` that
/// lands the state exactly on it:
///
/// - **Discrete stopping distance.** Braking at `b` from `v < 0` in eqs. 17-18 takes the speeds
///   `v + kbh` (`h = dt`, `k = 1..m`, `m = floor(-v / (bh))`) and then one partial step to 0, so
///   `D(v) = -h Σ_{k=1..m} (v + kbh)` ([`discrete_stopping_distance`]). `D` is continuous and
///   piecewise linear; at the lattice speeds `v = -nbh` it is `Z_n = bh² n(n-1)/2`. It is invariant
///   under braking: `D(v + bh) = D(v) + h (v + bh)`, exactly the position step of eq. 18, so once a
///   state is on `z = D(dz)` a full brake keeps it there tick after tick.
/// - **Curve speed.** Each tick the law computes the speed `v*` that puts the state *after* the
///   tick on the curve: `z + v* h = D(v*)` ([`curve_velocity`]). `g(v) = z + vh - D(v)` is strictly
///   increasing, so the root is unique; on the segment `m` (where `Z_{m+1} <= z <= Z_{m+2}`) it is
///   `v* = -(z + bh² m(m+1)/2) / (h (m+1))`, in closed form (`m` from the quadratic for `Z_n = z`).
/// - **The command.** The law asks for `v* ` and the step clamps the request to what the bounds
///   allow this tick, `[dz - ah, dz + bh]`. Above the curve the request is out of reach and
///   `u = -a` (bang); on the curve it is `u = b` (bang); at the one switching tick it is the
///   intermediate value that lands on the curve. Bang-zero-bang also asks for no more than `vmax`:
///   it requests `max(v*, -vmax)`, so it reaches `-vmax` exactly, coasts with `u = 0` exactly, and
///   switches to braking on the same curve.
/// - **Touchdown.** The curve ends with one step from `z ∈ (0, bh²)` straight to `z = 0` with the
///   speed `-z/h`, smaller than `bh` (0.025 m/s for bang-bang, 0.001 m/s for bang-zero-bang with
///   Table 1): in eqs. 17-18 `z` and `dz` cannot reach 0 on the same tick, because the position step
///   uses the new speed. When a step reaches `z <= 0` (or below [`TOUCHDOWN_EPS`]) the reference
///   becomes `z = 0, dz = 0, u = 0` and is reported landed, with the speed it had in
///   [`RefState::touchdown_dz_r`]. `z_r^o < 0` is never commanded.
/// - **Infeasible starts.** When even a full brake cannot stop the follower above the target
///   (`z < dz^2/(2b)` at the start, eqs. 20-21 measured), the law brakes at `b` all the way and
///   touches down with the least speed the bounds allow; the bounds are never exceeded.
///
/// The result is the discrete-time optimum of the greedy kind (full acceleration for as long as a
/// full brake can still stop in time), within a tick of the continuous-time optimum (tested).
///
/// # Discrete against continuous time
/// Eq. 18 integrates the position with the *new* speed, `z_k = z_{k-1} + h v_k`, while the exact
/// integral of a piecewise-constant `u` is `h (v_{k-1} + v_k) / 2`. So `ζ = z - h v / 2` follows the
/// continuous double integrator exactly, and the reference from `(z_0, v_0)` is the continuous
/// trajectory from `(z_0 - h v_0 / 2, v_0)`: it leads the continuous one by `h (v - v_0) / 2` in
/// position (at most 5 mm for `|v| <= 1 m/s`). The landing time of a start at rest is within a tick
/// of `sqrt(2 z_0 (a + b) / (a b))` (bang-bang); a moving start compares with the continuous
/// optimum from the shifted start. From Table 1 and `z_0 = 1.5 m` at rest the reference lands
/// after 5.58 s (bang-bang, optimum 5.586 s, last step at 0.014 m/s) and 7.99 s (bang-zero-bang,
/// optimum 8.000 s, at 0.001 m/s); the paper flew 6.1 s and 7.5 s (Table 2) with the real vehicles
/// tracking its reference.
pub trait Law {
    /// Which law this is, as it travels in the setpoint.
    fn kind(&self) -> WireLaw;
    /// Its acceleration bounds.
    fn bounds(&self) -> Bounds;
    /// The relative speed `dz_r^o` the law wants after this tick (the step clamps it to the
    /// bounds).
    fn want(&self, s: &RefState, dt: f64) -> f64;
    /// One tick: computes `u`, integrates eqs. 17-18 and detects the touchdown. Returns `u`.
    fn step(&self, s: &mut RefState, dt: f64) -> f64 {
        let want = self.want(s, dt);
        s.step_towards(want, &self.bounds(), dt)
    }
    /// One tick of a hold: the reference comes to rest without a jump and `z_r^o` is held.
    fn hold(&self, s: &mut RefState, dt: f64) -> f64 {
        s.step_hold(&self.bounds(), dt)
    }
}

/// Bang-bang (eq. 11, with its switching curve corrected; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BangBang {
    /// The bounds.
    pub bounds: Bounds,
}

impl Law for BangBang {
    fn kind(&self) -> WireLaw {
        WireLaw::BangBang
    }
    fn bounds(&self) -> Bounds {
        self.bounds
    }
    fn want(&self, s: &RefState, dt: f64) -> f64 {
        curve_velocity(s.z_r, self.bounds.brake(), dt)
    }
}

/// Bang-zero-bang (eqs. 13-16, with its signs corrected; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BangZeroBang {
    /// The bounds.
    pub bounds: Bounds,
    /// `\dot D^o_max > 0`, m/s: `|dz_r^o| <= vmax` (eq. 13).
    pub vmax: f64,
}

impl Law for BangZeroBang {
    fn kind(&self) -> WireLaw {
        WireLaw::BangZeroBang
    }
    fn bounds(&self) -> Bounds {
        self.bounds
    }
    fn want(&self, s: &RefState, dt: f64) -> f64 {
        curve_velocity(s.z_r, self.bounds.brake(), dt).max(-self.vmax)
    }
}

/// Continuous-time stopping distance under braking `b > 0` from `dz` (0 when not closing).
pub fn stopping_distance(dz: f64, b: f64) -> f64 {
    if dz < 0.0 {
        dz * dz / (2.0 * b)
    } else {
        0.0
    }
}

/// `ẑ_r(t + Δt)` of eq. 16, corrected: the position at rest after a full brake `b > 0`.
pub fn predicted_rest_position(z: f64, dz: f64, b: f64) -> f64 {
    z - stopping_distance(dz, b)
}

/// The corrected eq. 11 in continuous time (for reference and comparison; the process uses
/// [`BangBang`]).
pub fn bang_bang_continuous(z: f64, dz: f64, bounds: &Bounds) -> f64 {
    if dz < 0.0 && z <= stopping_distance(dz, bounds.brake()) {
        bounds.brake()
    } else {
        bounds.close()
    }
}

/// The corrected eq. 14 in continuous time (for reference and comparison; the process uses
/// [`BangZeroBang`]).
pub fn bang_zero_bang_continuous(z: f64, dz: f64, bounds: &Bounds, vmax: f64) -> f64 {
    if predicted_rest_position(z, dz, bounds.brake()) < 0.0 || dz < -vmax {
        bounds.brake()
    } else if dz <= -vmax {
        0.0
    } else {
        bounds.close()
    }
}

/// Bang-bang's peak closing speed `|dz_r^o|` from a start at rest at `z0` (m), m/s: the speed at
/// its switching point. Closing at `a` from rest, the state meets the braking parabola
/// `z = dz^2 / (2b)` (eq. 11, corrected) where `z0 - dz^2 / (2a) = dz^2 / (2b)`, so
/// `|dz| = sqrt(2 z0 a b / (a + b))`: 0.537 m/s from Table 1's limits and `z0 = 1.5` m. The
/// discrete law of [`BangBang`] peaks within one tick's speed change `a dt` of it (tested).
/// 0 for `z0 <= 0` (already landed).
pub fn bang_bang_peak_speed(z0: f64, bounds: &Bounds) -> f64 {
    let (a, b) = (bounds.acc, bounds.brake());
    if !(z0 > 0.0) || !(a > 0.0) || !(b > 0.0) {
        return 0.0;
    }
    (2.0 * z0 * a * b / (a + b)).sqrt()
}

/// The stopping distance of the discrete integrator of eqs. 17-18 under braking `b > 0` from
/// `dz` with step `h`: `D(v) = -h Σ_{k=1..m} (v + kbh)`, `m = floor(-v/(bh))` (0 when not closing).
pub fn discrete_stopping_distance(dz: f64, b: f64, h: f64) -> f64 {
    if dz >= 0.0 {
        return 0.0;
    }
    let q = b * h;
    let m = (-dz / q).floor();
    -h * (m * dz + q * m * (m + 1.0) / 2.0)
}

/// The speed `v*` that puts the state on the discrete braking curve after one step from
/// position `z`: the root of `z + v* h = D(v*)` (see the module docs). 0 at `z <= 0`.
pub fn curve_velocity(z: f64, b: f64, h: f64) -> f64 {
    if z.is_nan() || z <= 0.0 {
        return 0.0;
    }
    let q = b * h * h;
    // Z_n = q n (n-1) / 2 = z  =>  n = (1 + sqrt(1 + 8 z / q)) / 2; the segment is m = floor(n) - 1
    let n = (1.0 + (1.0 + 8.0 * z / q).sqrt()) / 2.0;
    let m = (n.floor() - 1.0).max(0.0);
    -(z + q * m * (m + 1.0) / 2.0) / (h * (m + 1.0))
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact values are the point
mod tests {
    use super::*;

    const H: f64 = 0.01;

    #[test]
    fn curve_velocity_solves_its_equation() {
        for &b in &[0.1, 2.5, 0.037] {
            for i in 0..2000 {
                let z = i as f64 * 0.0013;
                let v = curve_velocity(z, b, H);
                let d = discrete_stopping_distance(v, b, H);
                assert!((z + v * H - d).abs() < 1e-12, "z {z} b {b}: v {v}, D {d}");
            }
        }
    }

    #[test]
    fn discrete_curve_is_invariant_under_braking() {
        let b = 2.5;
        for i in 1..500 {
            let v = -(i as f64) * 0.0071;
            let d0 = discrete_stopping_distance(v, b, H);
            let v1 = v + b * H;
            let d1 = discrete_stopping_distance(v1, b, H);
            assert!((d0 + v1.min(0.0) * H - d1).abs() < 1e-12 || v1 >= 0.0);
            // and the discrete distance is within |v| h / 2 + b h^2 of the continuous one
            let c = stopping_distance(v, b);
            assert!(d0 <= c + 1e-12 && c - d0 <= -v * H / 2.0 + b * H * H);
        }
    }

    #[test]
    fn bang_bang_peaks_at_its_switching_point() {
        let bounds = Bounds {
            dec: -2.5,
            acc: 0.1,
        };
        let peak = bang_bang_peak_speed(1.5, &bounds);
        assert!((peak - 0.5370).abs() < 1e-4, "Table 1 from 1.5 m: {peak}");
        // the discrete law from rest at 1.5 m reaches it within one tick's speed change
        let law = BangBang { bounds };
        let mut s = RefState::initial(1.5, 0.0);
        let mut fastest = 0.0f64;
        for _ in 0..2000 {
            law.step(&mut s, H);
            fastest = fastest.max(-s.dz_r);
            if s.landed {
                break;
            }
        }
        assert!(s.landed);
        assert!(
            (fastest - peak).abs() <= bounds.acc * H + 1e-9,
            "discrete peak {fastest}, continuous {peak}"
        );
        assert_eq!(bang_bang_peak_speed(0.0, &bounds), 0.0);
    }

    #[test]
    fn corrected_switching_curves() {
        let b = Bounds {
            dec: -2.5,
            acc: 0.1,
        };
        // on the parabola z = dz^2 / (2 * 2.5): brake; the paper's z = dz^2 / 2 would brake at
        // five times the height
        assert_eq!(bang_bang_continuous(0.2, -1.0, &b), 2.5);
        assert_eq!(bang_bang_continuous(0.21, -1.0, &b), -0.1);
        assert_eq!(bang_bang_continuous(0.4, -1.0, &b), -0.1);
        assert_eq!(bang_bang_continuous(0.0, 0.3, &b), -0.1);
        let s = Bounds {
            dec: -0.1,
            acc: 0.1,
        };
        assert_eq!(predicted_rest_position(1.0, -0.3, 0.1), 1.0 - 0.45);
        assert_eq!(bang_zero_bang_continuous(1.0, -0.3, &s, 0.3), 0.0);
        assert_eq!(bang_zero_bang_continuous(1.0, -0.2, &s, 0.3), -0.1);
        assert_eq!(bang_zero_bang_continuous(1.0, -0.4, &s, 0.3), 0.1);
        assert_eq!(bang_zero_bang_continuous(0.4, -0.3, &s, 0.3), 0.1);
        // separating faster than vmax: close in, never coast away
        assert_eq!(bang_zero_bang_continuous(1.0, 0.5, &s, 0.3), -0.1);
    }

    #[test]
    fn hold_brakes_to_rest_then_holds() {
        let b = Bounds {
            dec: -0.1,
            acc: 0.1,
        };
        let mut s = RefState::initial(1.0, -0.3);
        let mut ticks = 0;
        while s.dz_r != 0.0 {
            let u = s.step_hold(&b, H);
            assert_eq!(u, if s.dz_r == 0.0 { u } else { 0.1 });
            ticks += 1;
            assert!(ticks < 1000);
        }
        assert!((ticks as f64 - 300.0).abs() <= 1.0, "{ticks}");
        let z = s.z_r;
        for _ in 0..10 {
            assert_eq!(s.step_hold(&b, H), 0.0);
            assert_eq!(s.z_r, z);
        }
        assert!(z > 0.5 && z < 0.56, "{z}");
    }

    #[test]
    fn nan_request_brakes() {
        let b = Bounds {
            dec: -1.0,
            acc: 1.0,
        };
        let mut s = RefState::initial(1.0, -0.5);
        assert_eq!(s.step_towards(f64::NAN, &b, H), 1.0);
    }
}
