//! The set-point ramps of positioning and abort, and the terminal phase's descent through the
//! deck: pure steps, no state of the guidance.

use crate::laws::curve_velocity;

/// The terminal phase of a landing (see [`crate::TerminalConfig`]): the follower's set-point
/// going on through the deck at the closing speed until contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Terminal {
    /// How far below the deck the set-point is, m (negative: above it, with a capture height).
    pub(super) depth: f64,
    /// Its downward speed, m/s.
    pub(super) speed: f64,
    /// Its downward acceleration of the last step, m/s².
    pub(super) acc: f64,
    /// The tick it started.
    pub(super) start_tick: u64,
    /// The tick its set-point reached the deck (the contact timeout counts from there).
    pub(super) deck_tick: Option<u64>,
}

/// A smooth set-point ramp: position, velocity and acceleration (the feed-forward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Ramp {
    pub(super) p: [f64; 3],
    pub(super) v: [f64; 3],
    pub(super) a: [f64; 3],
}

pub(super) fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

pub(super) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Ramp {
    pub(super) fn at(p: [f64; 3]) -> Self {
        Self {
            p,
            ..Default::default()
        }
    }

    /// One step towards `goal` along the straight line, with the speed limited to `vh`
    /// horizontally and `vv` vertically and the acceleration to `acc`; braking on the discrete
    /// braking curve of eqs. 17-18 ([`curve_velocity`]) so it arrives without overshoot. With
    /// `held` it brakes to rest where it is.
    pub(super) fn step(&mut self, goal: [f64; 3], vh: f64, vv: f64, acc: f64, dt: f64, held: bool) {
        let e = sub(goal, self.p);
        let d = norm(e);
        let mut want = [0.0; 3];
        if !held && d > 0.0 {
            let eh = (e[0] * e[0] + e[1] * e[1]).sqrt();
            let mut lim = -curve_velocity(d, acc, dt);
            if eh > 0.0 {
                lim = lim.min(vh * d / eh);
            }
            if e[2] != 0.0 {
                lim = lim.min(vv * d / e[2].abs());
            }
            want = [e[0] / d * lim, e[1] / d * lim, e[2] / d * lim];
        }
        let mut dv = sub(want, self.v);
        let n = norm(dv);
        if n > acc * dt {
            let k = acc * dt / n;
            dv = [dv[0] * k, dv[1] * k, dv[2] * k];
        }
        for i in 0..3 {
            self.v[i] += dv[i];
            self.p[i] += self.v[i] * dt;
            self.a[i] = dv[i] / dt;
        }
        if !held && norm(sub(goal, self.p)) < 1e-6 && norm(self.v) <= acc * dt {
            *self = Self::at(goal);
        }
        if held && norm(self.v) == 0.0 {
            self.a = [0.0; 3];
        }
    }
}

/// One step of a positioning ramp towards `goal` at positioning's limits ([`Ramp::step`]).
pub(super) fn step_at(
    r: &mut Ramp,
    goal: [f64; 3],
    p: &crate::PositioningConfig,
    dt: f64,
    held: bool,
) {
    r.step(goal, p.horizontal_speed, p.climb_speed, p.accel, dt, held);
}

/// Where the follower's positioning stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Leg {
    /// Climbing at its own N, E to the start height.
    Climb,
    /// Moving above the target at the start height.
    Across,
}

/// One step of the terminal phase: the set-point's downward speed goes to the closing speed
/// (to 0 when held) at the closing acceleration, and its depth below the deck follows, never
/// past `max_depth_m`.
pub(super) fn step_terminal(t: &mut Terminal, c: &crate::TerminalConfig, held: bool, dt: f64) {
    let want = if held { 0.0 } else { c.closing_speed_mps };
    let dv = (want - t.speed).clamp(-c.closing_accel_mps2 * dt, c.closing_accel_mps2 * dt);
    t.speed += dv;
    t.acc = dv / dt;
    t.depth += t.speed * dt;
    if t.depth >= c.max_depth_m {
        t.depth = c.max_depth_m;
        t.speed = 0.0;
        t.acc = 0.0;
    }
}
