//! The carrier's path (`[guidance.carrier]`): where a carrier that keeps flying its mission is
//! at each instant, with its velocity and acceleration, as pure functions of the time since the
//! path started. Guidance sends these as the carrier's set-points (with their feed-forward) and
//! synchronises the follower to them.
//!
//! - `hover`: the hover set-point of eqs. 22-24, at rest (the paper).
//! - `line`: back and forth along a straight line of `length_m` centred on the hover point,
//!   heading `heading_deg` from north first; from rest at the centre, each leg from rest to rest
//!   at `speed_mps`, accelerating and braking at `accel_mps2` (a trapezoid, or a triangle when
//!   the leg is too short to reach the speed). The turns are the reversals at the ends.
//! - `circle`: a circle of `radius_m` through the hover point, tangent to `heading_deg` there,
//!   clockwise seen from above; from rest, the speed grows at `accel_mps2` to `speed_mps` and
//!   stays there (no turn-around: the curvature is constant).
//!
//! The start height is the hover point's: the paths are horizontal.

use serde::Deserialize;

/// `path`: see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PathKind {
    /// At the hover set-point (the paper).
    #[default]
    Hover,
    /// Back and forth along a straight line.
    Line,
    /// Round a circle.
    Circle,
}

impl PathKind {
    /// The name in the launch file and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Hover => "hover",
            Self::Line => "line",
            Self::Circle => "circle",
        }
    }
}

impl std::str::FromStr for PathKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "hover" => Ok(Self::Hover),
            "line" => Ok(Self::Line),
            "circle" => Ok(Self::Circle),
            _ => Err(format!("`{s}`: expected hover, line or circle")),
        }
    }
}

impl std::fmt::Display for PathKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `[guidance.carrier]`: the carrier's path while the follower lands on it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarrierConfig {
    /// `"hover"` (default), `"line"` or `"circle"`.
    pub path: PathKind,
    /// The carrier's speed along its path, m/s (0 to 2; default 1.0; 0 is a hover).
    pub speed_mps: f64,
    /// Its acceleration along the path, starting, braking for a reversal and re-accelerating,
    /// m/s² (default 1.0; 0.1 to 3).
    pub accel_mps2: f64,
    /// The line's length, centred on the hover point, m (default 8: ±4 m, inside the arena's
    /// ±5 m geofence; 1 to 12).
    pub length_m: f64,
    /// The heading of the line's first leg, and of the circle's tangent at the hover point,
    /// degrees from north (default 0).
    pub heading_deg: f64,
    /// The circle's radius, m (default 1.5; 0.5 to 5).
    pub radius_m: f64,
    /// A landing starts only with at least this long of the path ahead before the next
    /// reversal, beyond the law's own predicted time, s (default 0.5: the terminal phase's
    /// usual 0.3-0.5 s; line only).
    pub straight_margin_s: f64,
    /// What the follower's horizontal set-point predicts the carrier over, besides the frame's
    /// measured age: the link to the vehicles and PX4's response, ms (default 20; at most 200).
    pub predict_ms: u64,
    /// An abort with the carrier moving climbs the follower `abort_separation_m` above the
    /// platform and this far behind the carrier along its path, m (default 1.0).
    pub abort_back_m: f64,
    /// The synchronisation's integral gain on the follower's measured offset from the moving
    /// carrier, 1/s (default 1.0; 0 to 5; 0: feed-forward alone).
    pub sync_gain: f64,
    /// The most the synchronisation adds to the follower's set-point, m (default 0.5).
    pub sync_max_m: f64,
    /// The follower's linear drag per unit mass, 1/s (default 0.30, ANT-R): its acceleration
    /// feed-forward on the path adds this times the path's velocity, the tilt that holds the
    /// speed against the air, which PX4 otherwise only finds through a position error (0.3 m
    /// behind at 2 m/s). 0 to 2.
    pub follower_drag_per_s: f64,
    /// The carrier's, 1/s (default 0.25, CARRIER-1), for its own set-points. 0 to 2.
    pub carrier_drag_per_s: f64,
}

impl Default for CarrierConfig {
    fn default() -> Self {
        Self {
            path: PathKind::Hover,
            speed_mps: 1.0,
            accel_mps2: 1.0,
            length_m: 8.0,
            heading_deg: 0.0,
            radius_m: 1.5,
            straight_margin_s: 0.5,
            predict_ms: 20,
            abort_back_m: 1.0,
            sync_gain: 1.0,
            sync_max_m: 0.5,
            follower_drag_per_s: 0.30,
            carrier_drag_per_s: 0.25,
        }
    }
}

/// The carrier's set-point on its path: position, velocity and acceleration, NED.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PathPoint {
    /// Position, m.
    pub p: [f64; 3],
    /// Velocity, m/s.
    pub v: [f64; 3],
    /// Acceleration, m/s².
    pub a: [f64; 3],
}

/// A rest-to-rest move over `d` metres at speed `v` and acceleration `a`: its duration, s.
fn leg_duration(d: f64, v: f64, a: f64) -> f64 {
    if d * a >= v * v {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// The same move at `t` s after its start: (distance, speed, acceleration).
fn leg_at(d: f64, v: f64, a: f64, t: f64) -> (f64, f64, f64) {
    let total = leg_duration(d, v, a);
    let t = t.clamp(0.0, total);
    // the peak speed: v, or lower on a triangle
    let vp = if d * a >= v * v { v } else { (d * a).sqrt() };
    let ta = vp / a;
    if t < ta {
        (0.5 * a * t * t, a * t, a)
    } else if t <= total - ta {
        (0.5 * a * ta * ta + vp * (t - ta), vp, 0.0)
    } else {
        let r = total - t;
        (d - 0.5 * a * r * r, a * r, -a)
    }
}

impl CarrierConfig {
    /// True when the carrier moves (a line or a circle at a speed above 0).
    pub fn moves(&self) -> bool {
        self.path != PathKind::Hover && self.speed_mps > 0.0
    }

    fn heading(&self) -> [f64; 2] {
        let h = self.heading_deg.to_radians();
        [h.cos(), h.sin()]
    }

    /// The line's legs: the first from the centre to one end (half the length), then whole
    /// lengths alternately back and forth: (duration of the first, of every other).
    fn legs(&self) -> (f64, f64) {
        let (v, a) = (self.speed_mps, self.accel_mps2);
        (
            leg_duration(self.length_m / 2.0, v, a),
            leg_duration(self.length_m, v, a),
        )
    }

    /// Where the carrier is `t` s after its path started from `hover` (at rest there at t = 0).
    pub fn at(&self, hover: [f64; 3], t: f64) -> PathPoint {
        let t = t.max(0.0);
        if !self.moves() {
            return PathPoint {
                p: hover,
                ..Default::default()
            };
        }
        let u = self.heading();
        let (v, a) = (self.speed_mps, self.accel_mps2);
        match self.path {
            PathKind::Hover => unreachable!("moves() is false for a hover"),
            PathKind::Line => {
                let (first, leg) = self.legs();
                let half = self.length_m / 2.0;
                // signed position along u, its rate and acceleration
                let (s, ds, dds) = if t < first {
                    leg_at(half, v, a, t)
                } else {
                    let k = ((t - first) / leg).floor();
                    let tau = t - first - k * leg;
                    let (x, dx, ddx) = leg_at(self.length_m, v, a, tau);
                    // even legs run from +half back to -half, odd ones forward again
                    if (k as u64).is_multiple_of(2) {
                        (half - x, -dx, -ddx)
                    } else {
                        (-half + x, dx, ddx)
                    }
                };
                PathPoint {
                    p: [hover[0] + s * u[0], hover[1] + s * u[1], hover[2]],
                    v: [ds * u[0], ds * u[1], 0.0],
                    a: [dds * u[0], dds * u[1], 0.0],
                }
            }
            PathKind::Circle => {
                let r = self.radius_m;
                // arc length: from rest at `a` up to `v`
                let ta = v / a;
                let (s, ds, dds) = if t < ta {
                    (0.5 * a * t * t, a * t, a)
                } else {
                    (0.5 * a * ta * ta + v * (t - ta), v, 0.0)
                };
                // clockwise seen from above (NED: north, east): the centre is to the right
                // of the heading, at hover + r (-u_e, u_n)
                let right = [-u[1], u[0]];
                let c = [hover[0] + r * right[0], hover[1] + r * right[1]];
                // the angle from the centre: at t = 0 the hover point, -right
                let phi = s / r;
                let (sn, cs) = phi.sin_cos();
                // radial unit vector from the centre, and the tangent (direction of motion)
                let radial = [-right[0] * cs + u[0] * sn, -right[1] * cs + u[1] * sn];
                let tangent = [right[0] * sn + u[0] * cs, right[1] * sn + u[1] * cs];
                let cen = ds * ds / r;
                PathPoint {
                    p: [c[0] + r * radial[0], c[1] + r * radial[1], hover[2]],
                    v: [ds * tangent[0], ds * tangent[1], 0.0],
                    a: [
                        dds * tangent[0] - cen * radial[0],
                        dds * tangent[1] - cen * radial[1],
                        0.0,
                    ],
                }
            }
        }
    }

    /// From `t` s after the path started: how long until the carrier next brakes for a
    /// reversal, s (infinite on a circle or a hover; 0 while it brakes).
    pub fn straight_left_s(&self, t: f64) -> f64 {
        if !(self.moves() && self.path == PathKind::Line) {
            return f64::INFINITY;
        }
        let (v, a) = (self.speed_mps, self.accel_mps2);
        let t = t.max(0.0);
        let (first, leg) = self.legs();
        let (d, tau, dur) = if t < first {
            (self.length_m / 2.0, t, first)
        } else {
            let k = ((t - first) / leg).floor();
            (self.length_m, t - first - k * leg, leg)
        };
        let vp = if d * a >= v * v { v } else { (d * a).sqrt() };
        let brake_at = dur - vp / a;
        (brake_at - tau).max(0.0)
    }

    /// The unit vector backward along the path at `t` (opposite to the motion; the first
    /// heading reversed when at rest).
    pub fn backward(&self, hover: [f64; 3], t: f64) -> [f64; 2] {
        let p = self.at(hover, t);
        let n = p.v[0].hypot(p.v[1]);
        if n > 1e-6 {
            [-p.v[0] / n, -p.v[1] / n]
        } else {
            let u = self.heading();
            [-u[0], -u[1]]
        }
    }

    /// The checks of [`crate::GuidanceConfig::validate`] for this section: (key, value, why).
    pub fn invalid(&self) -> Option<(&'static str, f64, &'static str)> {
        let within = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
        if !within(self.speed_mps, 0.0, 2.0) {
            return Some(("carrier.speed_mps", self.speed_mps, "must be 0 to 2 m/s"));
        }
        if !within(self.accel_mps2, 0.1, 3.0) {
            return Some((
                "carrier.accel_mps2",
                self.accel_mps2,
                "must be 0.1 to 3 m/s²",
            ));
        }
        if !within(self.length_m, 1.0, 12.0) {
            return Some(("carrier.length_m", self.length_m, "must be 1 to 12 m"));
        }
        if !self.heading_deg.is_finite() {
            return Some(("carrier.heading_deg", self.heading_deg, "must be finite"));
        }
        if !within(self.radius_m, 0.5, 5.0) {
            return Some(("carrier.radius_m", self.radius_m, "must be 0.5 to 5 m"));
        }
        if self.path == PathKind::Circle && self.speed_mps * self.speed_mps / self.radius_m > 3.0 {
            return Some((
                "carrier.speed_mps",
                self.speed_mps,
                "too fast for carrier.radius_m: the centripetal acceleration speed²/radius \
                 must be at most 3 m/s²",
            ));
        }
        if !within(self.straight_margin_s, 0.0, 10.0) {
            return Some((
                "carrier.straight_margin_s",
                self.straight_margin_s,
                "must be 0 to 10 s",
            ));
        }
        if self.predict_ms > 200 {
            return Some((
                "carrier.predict_ms",
                self.predict_ms as f64,
                "must be at most 200 ms",
            ));
        }
        if !within(self.abort_back_m, 0.0, 5.0) {
            return Some((
                "carrier.abort_back_m",
                self.abort_back_m,
                "must be 0 to 5 m",
            ));
        }
        if !within(self.sync_gain, 0.0, 5.0) {
            return Some(("carrier.sync_gain", self.sync_gain, "must be 0 to 5 1/s"));
        }
        if !within(self.sync_max_m, 0.0, 2.0) {
            return Some(("carrier.sync_max_m", self.sync_max_m, "must be 0 to 2 m"));
        }
        for (key, v) in [
            ("carrier.follower_drag_per_s", self.follower_drag_per_s),
            ("carrier.carrier_drag_per_s", self.carrier_drag_per_s),
        ] {
            if !within(v, 0.0, 2.0) {
                return Some((key, v, "must be 0 to 2 1/s"));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOVER: [f64; 3] = [0.0, 0.0, -1.5];

    fn line(v: f64) -> CarrierConfig {
        CarrierConfig {
            path: PathKind::Line,
            speed_mps: v,
            ..Default::default()
        }
    }

    /// Position, velocity and acceleration agree with each other (central differences).
    fn consistent(c: &CarrierConfig, t_end: f64) {
        let h = 1e-4;
        let mut t = 0.01;
        while t < t_end {
            let (a, m, b) = (c.at(HOVER, t - h), c.at(HOVER, t), c.at(HOVER, t + h));
            for k in 0..3 {
                let dv = (b.p[k] - a.p[k]) / (2.0 * h);
                assert!(
                    (dv - m.v[k]).abs() < 1e-3,
                    "t {t} axis {k}: {dv} vs {}",
                    m.v[k]
                );
            }
            t += 0.0137;
        }
    }

    #[test]
    fn a_hover_is_the_hover_point_at_rest() {
        let c = CarrierConfig::default();
        assert!(!c.moves());
        let p = c.at(HOVER, 12.0);
        assert_eq!(p.p, HOVER);
        assert_eq!((p.v, p.a), ([0.0; 3], [0.0; 3]));
        assert_eq!(c.straight_left_s(3.0), f64::INFINITY);
    }

    #[test]
    fn a_line_starts_at_rest_at_the_centre_and_stays_within_its_ends() {
        for v in [0.5, 1.0, 2.0] {
            let c = line(v);
            let p0 = c.at(HOVER, 0.0);
            assert_eq!(p0.p, HOVER);
            assert_eq!(p0.v, [0.0; 3]);
            let mut t = 0.0;
            let mut top: f64 = 0.0;
            while t < 60.0 {
                let p = c.at(HOVER, t);
                assert!(p.p[0].abs() <= 4.0 + 1e-9 && p.p[1].abs() < 1e-12, "{p:?}");
                assert!(p.v[0].abs() <= v + 1e-9 && p.a[0].abs() <= 1.0 + 1e-9);
                assert_eq!(p.p[2], HOVER[2]);
                top = top.max(p.v[0].abs());
                t += 0.01;
            }
            assert!((top - v).abs() < 1e-6, "cruises at {v}: {top}");
            consistent(&c, 30.0);
        }
    }

    #[test]
    fn a_line_reverses_at_its_ends_and_says_when_it_will_brake() {
        let c = line(1.0);
        // first leg: 4 m from the centre, 1 s up to speed, 3 m cruise, 1 s braking: 5 s
        let end = c.at(HOVER, 5.0);
        assert!((end.p[0] - 4.0).abs() < 1e-9 && end.v[0].abs() < 1e-9);
        assert!((c.straight_left_s(0.0) - 4.0).abs() < 1e-9);
        assert!((c.straight_left_s(3.5) - 0.5).abs() < 1e-9);
        assert_eq!(c.straight_left_s(4.5), 0.0);
        // then 8 m back: 9 s; braking from 5 + 8 = 13 s
        assert!(c.at(HOVER, 7.0).v[0] < -0.99);
        assert!((c.straight_left_s(5.0) - 8.0).abs() < 1e-9);
        let back = c.at(HOVER, 14.0);
        assert!((back.p[0] + 4.0).abs() < 1e-9);
        // backward is against the motion
        assert_eq!(c.backward(HOVER, 2.0), [-1.0, -0.0]);
        assert_eq!(c.backward(HOVER, 7.0), [1.0, -0.0]);
    }

    #[test]
    fn a_circle_passes_the_hover_point_at_its_heading_and_keeps_its_radius() {
        let c = CarrierConfig {
            path: PathKind::Circle,
            speed_mps: 1.0,
            heading_deg: 90.0,
            ..Default::default()
        };
        assert_eq!(c.straight_left_s(5.0), f64::INFINITY);
        let p0 = c.at(HOVER, 0.0);
        assert!((p0.p[0] - HOVER[0]).abs() < 1e-12 && (p0.p[1] - HOVER[1]).abs() < 1e-12);
        // heading east, clockwise from above: the centre is to the south
        let centre = [-1.5, 0.0];
        let early = c.at(HOVER, 0.5);
        assert!(early.v[1] > 0.0, "moves east first: {early:?}");
        let mut t = 0.0;
        while t < 30.0 {
            let p = c.at(HOVER, t);
            let r = (p.p[0] - centre[0]).hypot(p.p[1] - centre[1]);
            assert!((r - 1.5).abs() < 1e-9, "t {t}: r {r}");
            t += 0.05;
        }
        // at speed: centripetal v²/r towards the centre
        let p = c.at(HOVER, 10.0);
        let an = p.a[0].hypot(p.a[1]);
        assert!((an - 1.0 / 1.5).abs() < 1e-9, "{an}");
        assert!((p.v[0].hypot(p.v[1]) - 1.0).abs() < 1e-9);
        consistent(&c, 20.0);
    }

    #[test]
    fn out_of_range_values_are_named() {
        for (c, key) in [
            (line(2.5), "carrier.speed_mps"),
            (
                CarrierConfig {
                    accel_mps2: 0.0,
                    ..line(1.0)
                },
                "carrier.accel_mps2",
            ),
            (
                CarrierConfig {
                    length_m: 20.0,
                    ..line(1.0)
                },
                "carrier.length_m",
            ),
            (
                CarrierConfig {
                    path: PathKind::Circle,
                    speed_mps: 2.0,
                    radius_m: 1.0,
                    ..Default::default()
                },
                "carrier.speed_mps",
            ),
            (
                CarrierConfig {
                    heading_deg: f64::NAN,
                    ..line(1.0)
                },
                "carrier.heading_deg",
            ),
        ] {
            assert_eq!(c.invalid().map(|i| i.0), Some(key), "{c:?}");
        }
        assert_eq!(CarrierConfig::default().invalid(), None);
        assert!("square"
            .parse::<PathKind>()
            .unwrap_err()
            .contains("hover, line or circle"));
    }
}
