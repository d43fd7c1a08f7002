//! The carrier on its path (`[guidance.carrier]`): when the path runs, the set-points of both
//! vehicles relative to it, and when a landing may start on it.
//!
//! ## Decisions
//! - **The path starts when the pair is ready.** Positioning brings both vehicles over the
//!   hover point as for a hovering carrier; at Ready the carrier sets off from rest and the
//!   follower keeps station `z0_m` above its platform, its set-point the carrier's predicted
//!   position with the path's velocity and acceleration as feed-forward. A Land then lands on
//!   the moving carrier. Ready is judged on the pair (the follower over the carrier within the
//!   tolerances, at the carrier's velocity); a follower that loses station sends both back to
//!   positioning, the carrier to its hover point (its path stops: a mission that goes on
//!   without its follower is the operator's decision, `perch stop` or a new `start`).
//! - **A landing waits for a straight leg.** On a line the carrier brakes to a stop and turns
//!   back at each end: an acceleration reversal the follower tracks with its lag just when it is
//!   lowest. So a Land starts only when the carrier will not brake for `straight_margin_s` (0.5 s)
//!   more than the law's own predicted landing time; otherwise it is kept pending and starts as
//!   soon as that holds (the next leg, once the carrier has turned), logged once. A circle has no
//!   reversal: a landing starts at once.
//! - **The carrier flies on** after the touchdown with the follower on its deck, and through an
//!   abort: the follower then climbs to `abort_separation_m` above the platform and
//!   `abort_back_m` behind the carrier along its path, relative to it, so it never crosses the
//!   carrier's track.
//! - The vertical law runs in the carrier's frame unchanged (z_r is relative, and the paths
//!   are horizontal).

use super::ramp::{norm, sub, Ramp};
use super::Guidance;
use crate::any_law::AnyLaw;
use crate::laws::{Law, RefState};
use crate::PathPoint;
use perch_ipc::{Law as WireLaw, Phase, BODY_FOLLOWER, BODY_TARGET};

/// Station-keeping over the moving carrier: the tolerances of positioning times this (twice
/// those of Ready on a hover: the follower tracks a moving point through the carrier's own
/// tracking error and the mocap's age).
const STATION_SCALE: f64 = 4.0;

/// Station-keeping over the moving carrier is lost beyond this horizontal distance, m, or
/// this relative speed, m/s, for a second: through the carrier's turns the follower lags by
/// tens of centimetres, which is not a lost station (a landing never starts there).
const STATION_LOST_M: f64 = 0.5;
const STATION_LOST_MPS: f64 = 0.5;

/// The synchronisation integrates only while the path's tangential acceleration is below
/// this, m/s², and its speed above the next, m/s (its steady legs).
const SYNC_STEADY_MPS2: f64 = 0.05;
const SYNC_MIN_SPEED_MPS: f64 = 0.1;

/// The longest a predicted landing is integrated for, s.
const PREDICT_MAX_S: f64 = 60.0;

/// The path's clock: the path's own time `tau` runs at `rate` (0 to 1) of real time, so a
/// hold stops the carrier on its path and it sets off again from rest where it stopped.
///
/// A hold (safety's or the operator's) brings the rate down to 0 at `accel_mps2 / speed_mps`
/// per second: the carrier brakes along its path at its own acceleration, as safety's own
/// hold brakes it (`[safety] target_brake_mps2`, the same 1 m/s² by default), so the path waits
/// where the carrier stopped. Once safe, the rate grows back to 1 at the same rate: the carrier
/// sets off along its path (the velocity `rate v(tau)`, the acceleration
/// `rate² a(tau) + rate' v(tau)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PathClock {
    /// The path's time, s.
    pub(super) tau: f64,
    /// Its rate, 0 to 1.
    pub(super) rate: f64,
    /// The rate's rate of change of the last step, 1/s.
    pub(super) rate_dot: f64,
}

impl Guidance {
    /// True while the carrier flies its path.
    pub(crate) fn path_running(&self) -> bool {
        self.path.is_some() && self.cfg.carrier.moves()
    }

    /// The path's time now, s.
    pub(super) fn path_t(&self) -> f64 {
        self.path.map_or(0.0, |c| c.tau)
    }

    /// The path's clock by one tick (`steps` periods): frozen while held, back to full rate
    /// at the carrier's acceleration.
    pub(super) fn advance_path(&mut self, steps: u64) {
        let held = self.held();
        let c = self.cfg.carrier;
        let dt = self.dt * steps as f64;
        let Some(clock) = self.path.as_mut() else {
            return;
        };
        let up = c.accel_mps2 / c.speed_mps.max(1e-3);
        let before = clock.rate;
        clock.rate = if held {
            (clock.rate - up * dt).max(0.0)
        } else {
            (clock.rate + up * dt).min(1.0)
        };
        clock.rate_dot = (clock.rate - before) / dt;
        clock.tau += 0.5 * (before + clock.rate) * dt;
    }

    /// The path's point now with the clock's rate: position, velocity and acceleration.
    pub(super) fn path_sample(&self) -> PathPoint {
        let hover = self.cfg.target_hover_ned;
        let Some(clock) = self.path.filter(|_| self.cfg.carrier.moves()) else {
            return PathPoint {
                p: hover,
                ..Default::default()
            };
        };
        let mut p = self.cfg.carrier.at(hover, clock.tau);
        let (r, rd) = (clock.rate, clock.rate_dot);
        for k in 0..3 {
            p.a[k] = r * r * p.a[k] + rd * p.v[k];
            p.v[k] *= r;
        }
        p
    }

    /// The carrier's set-point now: its path's point, or the hover point at rest.
    pub(super) fn carrier_point(&self) -> PathPoint {
        // with the tilt that holds the speed against the drag
        let mut p = self.path_sample();
        for k in 0..2 {
            p.a[k] += self.cfg.carrier.carrier_drag_per_s * p.v[k];
        }
        p
    }

    /// Backward along the path now (unit, N, E).
    pub(super) fn path_backward(&self) -> [f64; 2] {
        self.cfg
            .carrier
            .backward(self.cfg.target_hover_ned, self.path_t())
    }

    pub(super) fn start_path(&mut self, tick: u64) {
        if self.cfg.carrier.moves() && self.path.is_none() {
            // from rest: the path's own start is at rest, the rate starts at 1
            self.path = Some(PathClock {
                tau: 0.0,
                rate: 1.0,
                rate_dot: 0.0,
            });
            tracing::debug!(tick, "path clock started");
            // from here on it counts the ticks out of station (step_ready_on_path)
            self.settle_ticks = 0;
            self.sync = [0.0; 2];
            let c = &self.cfg.carrier;
            tracing::info!(
                "the carrier sets off on its {} at {:.2} m/s (heading {:.0} deg)",
                c.path,
                c.speed_mps,
                c.heading_deg
            );
        }
    }

    pub(super) fn stop_path(&mut self) {
        if self.path.take().is_some() {
            tracing::info!("the carrier's path stops");
        }
        self.abort_rel = None;
        self.sync = [0.0; 2];
    }

    /// The unit tangent of the path now (its direction of motion; the first heading at rest)
    /// and the normal to its left, N, E.
    pub(super) fn path_frame(&self) -> ([f64; 2], [f64; 2]) {
        let b = self.path_backward();
        let t = [-b[0], -b[1]];
        (t, [-t[1], t[0]])
    }

    /// The synchronisation's offset of the follower's N, E set-point now, m (in the path's
    /// frame, [`Self::update_sync`], turned to N, E).
    pub(super) fn sync_offset(&self) -> [f64; 2] {
        if !self.path_running() {
            return [0.0; 2];
        }
        let (t, n) = self.path_frame();
        let [along, across] = self.sync;
        [along * t[0] + across * n[0], along * t[1] + across * n[1]]
    }

    /// The synchronisation with the moving carrier: the follower's measured horizontal offset
    /// from the carrier, along and across the path, integrated at `sync_gain` into its N, E
    /// set-point (at most `sync_max_m`), so that the lag PX4 keeps behind a moving set-point
    /// (the drag its velocity loop works against; the centripetal acceleration on a circle)
    /// goes to zero: the feed-forward makes the follower move with the carrier, this puts it
    /// over the platform. In the path's frame because the lag is: behind along the track
    /// (reversing with the carrier on a line), inside across it on a circle. It integrates
    /// while the path runs with the pair over each other (Ready, Landing, Hold, Touchdown) and
    /// the carrier at a steady speed (through a line's reversal both vehicles lag by their own
    /// responses, and an integral of that would be released late, after the turn).
    pub(super) fn update_sync(&mut self, steps: u64) {
        let c = &self.cfg.carrier;
        let active = self.path_running()
            && matches!(
                self.phase,
                Phase::Ready | Phase::Landing | Phase::Hold | Phase::Touchdown
            );
        if !(active && self.new_frame && c.sync_gain > 0.0) {
            return;
        }
        let (Some((tp, _)), Some((fp, _))) = (
            self.measured_pos(BODY_TARGET),
            self.measured_pos(BODY_FOLLOWER),
        ) else {
            return;
        };
        let (t, n) = self.path_frame();
        let pt = self.path_sample();
        let speed = pt.v[0].hypot(pt.v[1]);
        let tangential = pt.a[0] * t[0] + pt.a[1] * t[1];
        if speed < SYNC_MIN_SPEED_MPS || tangential.abs() > SYNC_STEADY_MPS2 {
            return;
        }
        let e = [tp[0] - fp[0], tp[1] - fp[1]];
        let k = c.sync_gain * self.dt * steps as f64;
        let mut s = [
            self.sync[0] + k * (e[0] * t[0] + e[1] * t[1]),
            self.sync[1] + k * (e[0] * n[0] + e[1] * n[1]),
        ];
        let m = s[0].hypot(s[1]);
        if m > c.sync_max_m {
            s = [s[0] * c.sync_max_m / m, s[1] * c.sync_max_m / m];
        }
        self.sync = s;
    }

    /// Both vehicles' set-points with the follower at `rel` from the carrier's path point
    /// (the follower with its own feed-forward, [`Self::path_feed_forward`]).
    pub(super) fn on_path(&self, rel: Ramp) -> [Ramp; 2] {
        let c = self.carrier_point();
        let (vh, ah) = self.path_feed_forward().unwrap_or(([0.0; 2], [0.0; 2]));
        [
            Ramp {
                p: c.p,
                v: c.v,
                a: c.a,
            },
            Ramp {
                p: [c.p[0] + rel.p[0], c.p[1] + rel.p[1], c.p[2] + rel.p[2]],
                v: [vh[0] + rel.v[0], vh[1] + rel.v[1], rel.v[2]],
                a: [ah[0] + rel.a[0], ah[1] + rel.a[1], rel.a[2]],
            },
        ]
    }

    /// The follower's horizontal feed-forward: the path's velocity and acceleration while it
    /// runs (None otherwise).
    pub(super) fn path_feed_forward(&self) -> Option<([f64; 2], [f64; 2])> {
        self.path_running().then(|| {
            let p = self.path_sample();
            let k = self.cfg.carrier.follower_drag_per_s;
            ([p.v[0], p.v[1]], [p.a[0] + k * p.v[0], p.a[1] + k * p.v[1]])
        })
    }

    /// How far ahead the carrier's measured position is predicted, s: the filter's lag, the
    /// frame's age at the tick and `predict_ms`.
    pub(super) fn prediction_s(&self) -> f64 {
        self.cfg.target_filter_s + self.ahead_s()
    }

    /// How far ahead of the frame a set-point acts, s: the frame's age at the tick and
    /// `predict_ms` (the link and PX4).
    pub(super) fn ahead_s(&self) -> f64 {
        self.frame_age_s + self.cfg.carrier.predict_ms as f64 * 1e-3
    }

    /// Landed on the moving carrier: the carrier on its path, the follower's set-point on its
    /// deck where it was pressed.
    pub(super) fn ride_path(&mut self) {
        let Some(r) = self.ramps else {
            return;
        };
        let c = self.carrier_point();
        let rel = Ramp {
            p: [0.0, 0.0, r[BODY_FOLLOWER].p[2] - c.p[2]],
            ..Default::default()
        };
        self.ramps = Some(self.on_path(rel));
    }

    /// Ready with the carrier on its path: station-keeping `z0_m` above its platform, and the
    /// pair judged relative to each other.
    pub(super) fn step_ready_on_path(&mut self, tick: u64) {
        let goal = self.follower_start_goal();
        let c = self.carrier_point();
        let (vh, ah) = self.path_feed_forward().unwrap_or(([0.0; 2], [0.0; 2]));
        self.ramps = Some([
            Ramp {
                p: c.p,
                v: c.v,
                a: c.a,
            },
            Ramp {
                p: goal,
                v: [vh[0], vh[1], 0.0],
                a: [ah[0], ah[1], 0.0],
            },
        ]);
        let p = self.cfg.positioning;
        let settled = match (
            self.measured_pos(BODY_TARGET),
            self.measured_pos(BODY_FOLLOWER),
            self.vel_filtered[BODY_TARGET],
            self.vel_filtered[BODY_FOLLOWER],
        ) {
            (Some((tp, _)), Some((fp, _)), Some(tv), Some(fv)) => {
                // the follower over the carrier at its start height, at its velocity (twice
                // the tolerances, as Ready on a hover)
                let h = (fp[0] - tp[0]).hypot(fp[1] - tp[1]);
                let dz = fp[2] - (self.ref_d() - self.cfg.contact_offset() - p.z0_m);
                h < STATION_LOST_M
                    && dz.abs() < STATION_SCALE * p.position_tolerance_m
                    && norm(sub(fv, tv)) < STATION_LOST_MPS
            }
            _ => false,
        };
        // through a reversal (the carrier braking and re-accelerating) the follower lags by its
        // own response: judged on the straight only
        let pt = self.path_sample();
        let turning = pt.a[0].hypot(pt.a[1]) > SYNC_STEADY_MPS2
            && self.cfg.carrier.path == crate::PathKind::Line;
        if !settled && !turning {
            self.settle_ticks += 1;
            // a moment's excursion (a gust) is not a lost station: 1 s of it is
            if self.settle_ticks as f64 * self.dt < 1.0 {
                return;
            }
            tracing::warn!(
                "the follower lost station over the moving carrier: positioning again over the \
                 hover point"
            );
            self.stop_path();
            self.phase = Phase::Positioning;
            self.settle_ticks = 0;
            return;
        }
        if settled {
            self.settle_ticks = 0;
        }
        if let Some((law, mask)) = self.pending_land.take() {
            if let Err(e) = self.request_land_with(law, mask, tick) {
                tracing::warn!("pending landing refused: {e}");
            }
        }
    }

    /// The law's predicted time from `(z_r, dz_r)` to the reference's touchdown, s.
    pub(super) fn predicted_landing_s(law: &AnyLaw, z_r: f64, dz_r: f64, dt: f64) -> f64 {
        let mut s = RefState::initial(z_r.max(0.0), dz_r);
        let mut n = 0u64;
        while !s.landed && (n as f64) * dt < PREDICT_MAX_S {
            law.step(&mut s, dt);
            n += 1;
        }
        n as f64 * dt
    }

    /// On a line: true when the carrier will not brake for a reversal before the landing is
    /// over (its predicted time and `straight_margin_s`); otherwise the Land is kept pending
    /// (logged when it starts waiting). Always true off a line.
    pub(super) fn straight_enough(
        &mut self,
        law: &AnyLaw,
        z_r: f64,
        dz_r: f64,
        wire: WireLaw,
        mask: u16,
    ) -> bool {
        if !self.path_running() {
            return true;
        }
        let left = self.cfg.carrier.straight_left_s(self.path_t());
        if left.is_infinite() {
            return true;
        }
        let need =
            Self::predicted_landing_s(law, z_r, dz_r, self.dt) + self.cfg.carrier.straight_margin_s;
        if left >= need {
            self.pending_land = None;
            return true;
        }
        if self.pending_land.is_none() {
            tracing::info!(
                law = %wire,
                "landing waits for the carrier's next straight leg: {left:.1} s before it brakes \
                 to turn, the landing needs {need:.1} s"
            );
        }
        self.pending_land = Some((wire, Some(mask)));
        false
    }
}
