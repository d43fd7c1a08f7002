//! The jerk-limited time-optimal law (beyond the paper): pure, no I/O, no allocation.
//!
//! # The problem
//! The reference `(z, v, a) = (z_r^o, dz_r^o, ddz_r^o)` is a triple integrator driven by the jerk
//! `j = dddz_r^o`, with `|j| <= J`, `-acc_down <= a <= acc_up` (closing is `a < 0`: the follower
//! speeds its descent; braking is `a > 0`), the closing speed `v >= -vmax`, and the end state
//! `(0, -touchdown_speed, 0)`: it reaches contact while still closing slowly, so the touchdown is
//! definite (a reference that ended at rest on `z = 0` would approach contact asymptotically in
//! the tracking vehicle). After `z_r^o` reaches 0 the reference stays at `(0, 0, 0)`.
//!
//! # The time-optimal profile (up to 7 phases), derived
//! 1. **Velocity change.** The fastest move from `(v0, a0)` to `(v1, 0)` ([`velocity_change`])
//!    ramps `a` at `±J` to a peak `a_p`, holds it (if it hits its bound), and ramps back to 0. If
//!    the acceleration were ramped to 0 at once, the velocity would end at
//!    `v_stop = v0 + a0 |a0| / (2J)`; `v1 >= v_stop` needs a positive peak, else a negative one.
//!    For a positive peak the two ramps change the speed by `(a_p + a0)/2 · |a_p - a0|/J` and
//!    `a_p^2/(2J)`, so without a plateau `a_p = sqrt(J (v1 - v0) + a0^2 / 2)`; when that exceeds
//!    `acc_up` the peak is `acc_up` and the plateau lasts for the rest of the change divided by
//!    `acc_up` (mirrored with `acc_down` for a negative peak). 3 phases.
//! 2. **Peak speed.** A time-optimal landing passes through its largest closing speed `v_p` with
//!    `a = 0` (a speed extremum): it is `A = velocity_change((v, a) -> (v_p, 0))`, an optional
//!    cruise at `v_p`, and `C = velocity_change((v_p, 0) -> (v_f, 0))`: 3 + 1 + 3 = 7 phases. The
//!    distance left after `A + C`, `z_end(v_p)`, falls as `v_p` becomes more negative, so:
//!    - `z_end(-vmax) >= 0`: `v_p = -vmax` and the cruise covers `z_end` at `vmax`;
//!    - otherwise `v_p` is the root of `z_end(v_p) = 0`, found by bisection (64 halvings: far below
//!      the f64 resolution of the state, so re-planning is stable to the last bits);
//!    - `z_end(v_f) < 0` (even the least-distance plan, straight to `v_f`, reaches the platform
//!      first: a start too close or too fast): that plan is flown and the touchdown happens where
//!      it crosses `z = 0`, as slowly as the bounds allow. The bounds are never exceeded.
//!
//!    For a state already braking (`a > 0`) with `v_stop < v_f`, `z_end` is not monotone between
//!    `v_stop` and `v_f` (a plan through `v_p` there dips its braking to 0 and back), so the root
//!    is searched on `[-vmax, v_stop]` when `z_end(v_stop) >= 0` and on `[v_stop, v_f]` otherwise.
//! 3. **Online, without chattering.** Every tick the profile is re-planned from the reference
//!    state and the state is advanced by *evaluating the profile exactly* at `t = dt` (the cubic
//!    integral of its piecewise-constant jerk, phase boundaries inside the tick included). The new
//!    state lies on the same optimal trajectory (the principle of optimality), so the re-plan
//!    gives the same profile: there is no switching curve that a sampled state can straddle, hence
//!    no chattering, and the bounds hold exactly (up to rounding, 1e-9 in the tests). The jerk
//!    reported for a tick is `(a(dt) - a(0)) / dt`, its mean over the tick.
//! 4. **Touchdown.** When the remaining profile lasts at most `dt`, or the tick crosses `z = 0`
//!    (bisection on the crossing time), the reference touches down with the speed it has there
//!    ([`RefState::touchdown_dz_r`], `-touchdown_speed` on a feasible plan) and becomes `(0, 0, 0)`.
//! 5. **Hold.** A safety hold runs `velocity_change((v, a) -> (0, 0))` (jerk-limited, no jump in the
//!    acceleration feed-forward) and then holds `z`; a resume re-plans from the held state.
//!
//! ## Why not rsruckig
//! Ruckig is the reference for this problem, and `rsruckig` a pure Rust port. It is not in this
//! build's crate mirror, it is a general multi-DoF library (position and velocity interfaces,
//! synchronisation) of which perch needs one DoF with a one-sided velocity bound and asymmetric
//! acceleration bounds, and its maintenance is a single author's. The 1-D problem above has a
//! short closed form, is allocation-free and deterministic by construction, and is tested against
//! a brute-force time-optimal search on a lattice (`tests/jerk.rs`).

use crate::laws::{Bounds, Law, RefState, TOUCHDOWN_EPS};
use perch_ipc::Law as WireLaw;

/// The limits of the jerk-limited law (`[guidance.jerk_limited]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JerkLimits {
    /// `J > 0`: the largest relative jerk, m/s³.
    pub jerk: f64,
    /// `> 0`: the largest closing acceleration (the follower speeding its descent), m/s².
    pub acc_down: f64,
    /// `> 0`: the largest braking acceleration (the follower slowing its descent), m/s².
    pub acc_up: f64,
    /// `> 0`: the largest closing speed, m/s.
    pub vmax: f64,
    /// `>= 0`, below `vmax`: the closing speed at contact, m/s.
    pub touchdown_speed: f64,
}

/// One phase of a profile: a constant jerk for a duration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Phase {
    /// Jerk, m/s³.
    pub jerk: f64,
    /// Duration, s (>= 0).
    pub duration: f64,
}

/// A jerk profile of up to 7 phases.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Profile {
    /// The phases (the first `len` are in use).
    pub phases: [Phase; 7],
    /// How many are in use.
    pub len: usize,
}

impl Profile {
    fn push(&mut self, p: Phase) {
        if p.duration > 0.0 && self.len < 7 {
            self.phases[self.len] = p;
            self.len += 1;
        }
    }
    /// Its phases.
    pub fn phases(&self) -> &[Phase] {
        &self.phases[..self.len]
    }
    /// Its total duration, s.
    pub fn duration(&self) -> f64 {
        self.phases().iter().map(|p| p.duration).sum()
    }
    /// The state `(z, v, a)` after `t` seconds from `s0` (held constant after the end, with `a`
    /// and the jerk 0).
    pub fn eval(&self, s0: (f64, f64, f64), t: f64) -> (f64, f64, f64) {
        let mut s = s0;
        let mut left = t;
        for p in self.phases() {
            if left <= 0.0 {
                break;
            }
            let d = p.duration.min(left);
            s = integrate(s, p.jerk, d);
            left -= d;
        }
        if left > 0.0 {
            s = integrate(s, 0.0, left);
        }
        s
    }
}

/// Exact integration of the triple integrator over `t` with constant jerk `j`.
pub fn integrate((z, v, a): (f64, f64, f64), j: f64, t: f64) -> (f64, f64, f64) {
    (
        z + v * t + a * t * t / 2.0 + j * t * t * t / 6.0,
        v + a * t + j * t * t / 2.0,
        a + j * t,
    )
}

/// The fastest jerk-limited move from `(v0, a0)` to `(v1, 0)` with `a ∈ [-a_neg, a_pos]` and
/// `|j| <= jerk` (see the module docs): up to 3 phases.
pub fn velocity_change(v0: f64, a0: f64, v1: f64, a_pos: f64, a_neg: f64, jerk: f64) -> [Phase; 3] {
    let v_stop = v0 + a0 * a0.abs() / (2.0 * jerk);
    if v1 >= v_stop {
        positive_change(v0, a0, v1, a_pos, jerk)
    } else {
        let p = positive_change(-v0, -a0, -v1, a_neg, jerk);
        p.map(|x| Phase {
            jerk: -x.jerk,
            duration: x.duration,
        })
    }
}

fn positive_change(v0: f64, a0: f64, v1: f64, a_max: f64, jerk: f64) -> [Phase; 3] {
    let dv = v1 - v0;
    let mut ap = (jerk * dv + a0 * a0 / 2.0).max(0.0).sqrt();
    if ap > a_max {
        ap = a_max;
    }
    let t1 = (ap - a0).abs() / jerk;
    let dv1 = (ap + a0) / 2.0 * t1;
    let t3 = ap / jerk;
    let dv3 = ap * t3 / 2.0;
    let tc = if ap > 0.0 {
        ((dv - dv1 - dv3) / ap).max(0.0)
    } else {
        0.0
    };
    let j1 = if ap >= a0 { jerk } else { -jerk };
    [
        Phase {
            jerk: j1,
            duration: t1,
        },
        Phase {
            jerk: 0.0,
            duration: tc,
        },
        Phase {
            jerk: -jerk,
            duration: t3,
        },
    ]
}

/// The jerk-limited time-optimal law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JerkLimited {
    /// The limits.
    pub limits: JerkLimits,
}

impl JerkLimited {
    /// The acceleration bounds in the paper's signs (`dec = -acc_up`, `acc = acc_down`).
    pub fn bounds(&self) -> Bounds {
        Bounds {
            dec: -self.limits.acc_up,
            acc: self.limits.acc_down,
        }
    }

    fn change(&self, v0: f64, a0: f64, v1: f64) -> [Phase; 3] {
        let l = &self.limits;
        velocity_change(v0, a0, v1, l.acc_up, l.acc_down, l.jerk)
    }

    fn through(&self, (z, v, a): (f64, f64, f64), vp: f64) -> (Profile, f64) {
        let vf = -self.limits.touchdown_speed;
        let mut p = Profile::default();
        let ac = self.change(v, a, vp);
        let cc = self.change(vp, 0.0, vf);
        let mut s = (z, v, a);
        for ph in ac {
            s = integrate(s, ph.jerk, ph.duration);
        }
        let mut s2 = (s.0, vp, 0.0);
        for ph in cc {
            s2 = integrate(s2, ph.jerk, ph.duration);
        }
        for ph in ac {
            p.push(ph);
        }
        // (the cruise is inserted by the caller)
        for ph in cc {
            p.push(ph);
        }
        (p, s2.0)
    }

    /// The time-optimal profile from the reference state `(z, v, a)` to `(0, -touchdown_speed,
    /// 0)` (module docs, step 2).
    pub fn plan(&self, s: (f64, f64, f64)) -> Profile {
        let l = &self.limits;
        let vf = -l.touchdown_speed;
        let lo = -l.vmax;
        let (_, z_lo) = self.through(s, lo);
        if z_lo >= 0.0 {
            // cruise at vmax: A, cruise, C
            let ac = self.change(s.1, s.2, lo);
            let cc = self.change(lo, 0.0, vf);
            let mut p = Profile::default();
            for ph in ac {
                p.push(ph);
            }
            p.push(Phase {
                jerk: 0.0,
                duration: z_lo / l.vmax,
            });
            for ph in cc {
                p.push(ph);
            }
            return p;
        }
        let (p_f, z_f) = self.through(s, vf);
        if z_f <= 0.0 {
            return p_f; // straight to v_f: crosses z = 0 on the way (or ends there)
        }
        let v_stop = (s.1 + s.2 * s.2.abs() / (2.0 * l.jerk)).clamp(lo, vf);
        let stop_ok = self.through(s, v_stop).1 >= 0.0;
        if !stop_ok && s.1 < lo {
            return self.soft_brake(s);
        }
        if !stop_ok && s.2 > 0.0 {
            return self.delayed_brake(s);
        }
        let (mut a, mut b) = if stop_ok { (lo, v_stop) } else { (v_stop, vf) };
        // invariant: z_end(a) < 0 <= z_end(b) on a monotone stretch (module docs)
        for _ in 0..64 {
            let m = 0.5 * (a + b);
            if m <= a || m >= b {
                break;
            }
            if self.through(s, m).1 >= 0.0 {
                b = m;
            } else {
                a = m;
            }
        }
        self.through(s, b).0
    }

    /// Closing faster than `vmax` with room to spare but none to stop at `vmax` first: brake
    /// straight to `v_f` with the braking acceleration capped at the `a_c ∈ (0, acc_up]` that
    /// uses the room exactly (bisection; the plateau at `a_c` is re-found on every tick).
    fn soft_brake(&self, s: (f64, f64, f64)) -> Profile {
        let l = &self.limits;
        let vf = -l.touchdown_speed;
        let end = |cap: f64| {
            let ph = velocity_change(s.1, s.2, vf, cap, l.acc_down, l.jerk);
            let mut e = s;
            for p in ph {
                e = integrate(e, p.jerk, p.duration);
            }
            (ph, e.0)
        };
        let (mut a, mut b) = (1e-6 * l.acc_up, l.acc_up);
        for _ in 0..64 {
            let m = 0.5 * (a + b);
            if m <= a || m >= b {
                break;
            }
            if end(m).1 >= 0.0 {
                b = m;
            } else {
                a = m;
            }
        }
        let mut p = Profile::default();
        for ph in end(b).0 {
            p.push(ph);
        }
        p
    }

    /// Braking (`a > 0`) with room to spare but not enough to speed up again: ease the braking
    /// at `-J` for `τ`, then brake straight to `v_f`; `τ ∈ [0, a/J]` by bisection (at `τ = 0`
    /// the plan has slack, at `τ = a/J` it is the plan through `v_stop`, which has none). The
    /// family is closed under following it (`τ` shrinks by `dt`), so re-planning is stable.
    fn delayed_brake(&self, s: (f64, f64, f64)) -> Profile {
        let l = &self.limits;
        let vf = -l.touchdown_speed;
        let end = |tau: f64| {
            let st = integrate(s, -l.jerk, tau);
            let mut e = st;
            let ph = self.change(st.1, st.2, vf);
            for p in ph {
                e = integrate(e, p.jerk, p.duration);
            }
            (ph, e.0)
        };
        let (mut a, mut b) = (0.0, s.2 / l.jerk);
        for _ in 0..64 {
            let m = 0.5 * (a + b);
            if m <= a || m >= b {
                break;
            }
            if end(m).1 >= 0.0 {
                a = m;
            } else {
                b = m;
            }
        }
        let mut p = Profile::default();
        p.push(Phase {
            jerk: -l.jerk,
            duration: a,
        });
        for ph in end(a).0 {
            p.push(ph);
        }
        p
    }

    /// One tick: re-plans and advances the reference exactly along the profile. Returns `u`.
    pub fn step(&self, s: &mut RefState, dt: f64) -> f64 {
        if s.landed {
            return 0.0;
        }
        let s0 = (s.z_r, s.dz_r, s.u);
        let p = self.plan(s0);
        self.advance(s, &p, dt)
    }

    /// One tick of a hold: a jerk-limited stop (`(v, a) -> (0, 0)`), then `z` held.
    pub fn hold(&self, s: &mut RefState, dt: f64) -> f64 {
        if s.landed {
            return 0.0;
        }
        let mut p = Profile::default();
        for ph in self.change(s.dz_r, s.u, 0.0) {
            p.push(ph);
        }
        self.advance(s, &p, dt)
    }

    fn advance(&self, s: &mut RefState, p: &Profile, dt: f64) -> f64 {
        let s0 = (s.z_r, s.dz_r, s.u);
        let total = p.duration();
        let ends = total <= dt;
        let (z, v, a) = p.eval(s0, dt.min(total));
        let on_platform = ends && z.abs() <= 1e-9 && s0.0 > 0.0;
        if z <= TOUCHDOWN_EPS || on_platform {
            // the tick reaches z = 0: find where (the crossing of a landing plan, or its end)
            let (mut lo, mut hi) = (0.0, dt.min(total));
            for _ in 0..60 {
                let m = 0.5 * (lo + hi);
                if p.eval(s0, m).0 > TOUCHDOWN_EPS {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            let v_td = if on_platform && z > TOUCHDOWN_EPS {
                v
            } else {
                p.eval(s0, hi).1
            };
            s.jerk = 0.0;
            s.touch_down(v_td);
            return 0.0;
        }
        s.jerk = (a - s.u) / dt;
        s.z_r = z;
        s.dz_r = v;
        s.u = a;
        if ends {
            // a hold that came to rest: exact zeros
            s.jerk = (0.0 - s0.2) / dt;
            s.dz_r = 0.0;
            s.u = 0.0;
        }
        s.u
    }
}

impl Law for JerkLimited {
    fn kind(&self) -> WireLaw {
        WireLaw::JerkLimited
    }
    fn bounds(&self) -> Bounds {
        JerkLimited::bounds(self)
    }
    fn want(&self, s: &RefState, dt: f64) -> f64 {
        let s0 = (s.z_r, s.dz_r, s.u);
        self.plan(s0).eval(s0, dt).1
    }
    fn step(&self, s: &mut RefState, dt: f64) -> f64 {
        JerkLimited::step(self, s, dt)
    }
    fn hold(&self, s: &mut RefState, dt: f64) -> f64 {
        JerkLimited::hold(self, s, dt)
    }
}
