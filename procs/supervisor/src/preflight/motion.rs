//! Figures of the watched poses that several checks share: whether a body rests, distances.

use perch_ipc::BodyPose;

/// A body slower than this is at rest, m/s.
pub(super) const REST_SPEED_MPS: f64 = 0.1;

/// The speed of the mean velocity of some poses (finite differences of single frames are
/// noisy: 0.3 mm of noise at 100 Hz is several cm/s), m/s.
pub(super) fn mean_speed<'a>(poses: impl Iterator<Item = &'a BodyPose>) -> f64 {
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for p in poses {
        for (s, v) in sum.iter_mut().zip(p.velocity) {
            *s += v;
        }
        n += 1;
    }
    if n == 0 {
        return 0.0;
    }
    (sum.iter().map(|v| (v / n as f64).powi(2)).sum::<f64>()).sqrt()
}

/// The distance of two points, m.
pub(super) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A resting body's tilt (angle of its z axis from the vertical), degrees.
pub(super) fn tilt_deg(q: [f64; 4]) -> f64 {
    let [_w, x, y, _z] = q;
    // body z axis in NED: third column of the rotation matrix; its down component
    let zz = 1.0 - 2.0 * (x * x + y * y);
    zz.clamp(-1.0, 1.0).acos().to_degrees()
}
