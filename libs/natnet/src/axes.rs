//! Motive's axes and perch's NED: Motive streams in its own frame (Y up by default, +X
//! taken as north); perch works in NED (north, east, down). Both maps are proper rotations
//! (determinant +1), so orientations stay right-handed.

/// Motive's up axis (Motive's streaming setting "Up Axis").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpAxis {
    /// Y up (Motive's default): x, y up, z; with Motive's +X north, +Z is east.
    Y,
    /// Z up: x, y, z up; with Motive's +X north, +Y is west.
    Z,
}

/// An up axis that is neither `y` nor `z`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown up axis `{given}`: expected `y` or `z`")]
pub struct UnknownUpAxis {
    /// What was given (trimmed, lower case).
    pub given: String,
}

impl std::str::FromStr for UpAxis {
    type Err = UnknownUpAxis;
    fn from_str(s: &str) -> Result<Self, UnknownUpAxis> {
        match s.trim().to_ascii_lowercase().as_str() {
            "y" => Ok(UpAxis::Y),
            "z" => Ok(UpAxis::Z),
            other => Err(UnknownUpAxis {
                given: other.to_string(),
            }),
        }
    }
}

/// A Motive position to NED (metres), with Motive's +X pointing north.
/// Y-up: `NED = (x, z, -y)`. Z-up: `NED = (x, -y, -z)`.
pub fn position_to_ned(p: [f64; 3], up: UpAxis) -> [f64; 3] {
    let [x, y, z] = p;
    match up {
        UpAxis::Y => [x, z, -y],
        UpAxis::Z => [x, -y, -z],
    }
}

/// The inverse of [`position_to_ned`].
pub fn position_from_ned(n: [f64; 3], up: UpAxis) -> [f64; 3] {
    let [north, east, down] = n;
    match up {
        UpAxis::Y => [north, -down, east],
        UpAxis::Z => [north, -east, -down],
    }
}

/// A Motive quaternion in NatNet's order `[qx, qy, qz, qw]` to NED `[w, x, y, z]`. The axis
/// map is the same proper rotation as the positions' (determinant +1), so the vector part
/// maps like a position: Y-up `(w, qx, qz, -qy)`, Z-up `(w, qx, -qy, -qz)`.
pub fn quat_to_ned(q_xyzw: [f64; 4], up: UpAxis) -> [f64; 4] {
    let [x, y, z, w] = q_xyzw;
    let [vx, vy, vz] = position_to_ned([x, y, z], up);
    [w, vx, vy, vz]
}

/// The inverse of [`quat_to_ned`]: NED `[w, x, y, z]` to Motive `[qx, qy, qz, qw]`.
pub fn quat_from_ned(q_wxyz: [f64; 4], up: UpAxis) -> [f64; 4] {
    let [w, a, b, c] = q_wxyz;
    let [x, y, z] = position_from_ned([a, b, c], up);
    [x, y, z, w]
}

#[cfg(test)]
#[allow(clippy::float_cmp, clippy::needless_range_loop)] // exact: the maps only permute and negate
mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn y_up_positions_follow_the_formula() {
        // Motive Y-up: +X north, +Y up, +Z east
        assert_eq!(position_to_ned([1.0, 0.0, 0.0], UpAxis::Y), [1.0, 0.0, 0.0]);
        assert_eq!(
            position_to_ned([0.0, 1.0, 0.0], UpAxis::Y),
            [0.0, 0.0, -1.0]
        );
        assert_eq!(position_to_ned([0.0, 0.0, 1.0], UpAxis::Y), [0.0, 1.0, 0.0]);
        assert_eq!(
            position_to_ned([1.0, 2.0, 3.0], UpAxis::Y),
            [1.0, 3.0, -2.0]
        );
    }

    #[test]
    fn z_up_positions_follow_the_formula() {
        assert_eq!(
            position_to_ned([1.0, 2.0, 3.0], UpAxis::Z),
            [1.0, -2.0, -3.0]
        );
        assert_eq!(
            position_to_ned([0.0, 0.0, 1.0], UpAxis::Z),
            [0.0, 0.0, -1.0]
        );
    }

    #[test]
    fn quaternions_follow_the_formula() {
        // (qx, qy, qz, qw) -> (w, qx, qz, -qy) for Y-up, (w, qx, -qy, -qz) for Z-up
        assert_eq!(
            quat_to_ned([0.1, 0.2, 0.3, 0.9], UpAxis::Y),
            [0.9, 0.1, 0.3, -0.2]
        );
        assert_eq!(
            quat_to_ned([0.1, 0.2, 0.3, 0.9], UpAxis::Z),
            [0.9, 0.1, -0.2, -0.3]
        );
    }

    #[test]
    fn inverses_round_trip() {
        for up in [UpAxis::Y, UpAxis::Z] {
            let p = [0.3, -1.2, 2.5];
            assert!(close(
                &position_from_ned(position_to_ned(p, up), up),
                &p,
                0.0
            ));
            let q = [0.1, -0.5, 0.3, 0.8];
            assert!(close(&quat_from_ned(quat_to_ned(q, up), up), &q, 0.0));
        }
    }

    /// The quaternion map must agree with the position map: rotating a vector in Motive and
    /// mapping it to NED equals mapping the vector and rotating it by the mapped quaternion.
    #[test]
    fn quaternion_map_is_consistent_with_position_map() {
        let qs = [
            [-0.05459423, 0.5099482, 0.04370357, -0.8573577],
            [0.0, 0.6, 0.0, 0.8],
            [0.3, -0.2, 0.5, 0.7874008],
        ];
        let vs = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, -0.7, 1.3]];
        for up in [UpAxis::Y, UpAxis::Z] {
            for q in qs {
                let qm = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
                let n = quat_to_ned(q, up);
                let qn = UnitQuaternion::from_quaternion(Quaternion::new(n[0], n[1], n[2], n[3]));
                for v in vs {
                    let rotated = qm * Vector3::new(v[0], v[1], v[2]);
                    let a = position_to_ned([rotated.x, rotated.y, rotated.z], up);
                    let vn = position_to_ned(v, up);
                    let b = qn * Vector3::new(vn[0], vn[1], vn[2]);
                    assert!(close(&a, &[b.x, b.y, b.z], 1e-9), "{up:?} {q:?} {v:?}");
                }
            }
        }
    }

    #[test]
    fn yaw_in_motive_is_heading_in_ned() {
        // a +90 degree turn about Motive's up axis (Y) turns +X (north) to -Z (west)
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = quat_to_ned([0.0, h, 0.0, h], UpAxis::Y);
        let qn = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        let nose = qn * Vector3::new(1.0, 0.0, 0.0);
        assert!(close(&[nose.x, nose.y, nose.z], &[0.0, -1.0, 0.0], 1e-12));
        // west is yaw -90 degrees in NED (yaw is about +down)
        let (_, _, yaw) = qn.euler_angles();
        assert!((yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
