//! From a decoded NatNet frame to the [`MocapFrame`] the pipeline consumes (the axes through
//! perch-natnet's [`position_to_ned`] and [`quat_to_ned`]), and the frame's capture time.
//! Pure: no clock, no I/O.

use perch_ipc::{BodyPose, MocapFrame, BODY_FOLLOWER, BODY_TARGET, VEHICLES};
use perch_natnet::{position_to_ned, quat_to_ned, ticks_ns, FrameOfData, RigidBody, UpAxis};

/// The capture time of a frame: `receive_ns - (transmit - mid_exposure) / clock_hz`, when the
/// clock is known (`clock_hz > 0`), the frame carries camera ticks (NatNet 3.0+) and they are
/// ordered and younger than a second; otherwise `receive_ns` (the datagram's arrival is the
/// best estimate then). The second value says whether the ticks were used.
///
/// This takes the transmit-to-receive time (the network) as zero: on a switched LAN it is
/// tens of microseconds, and NatNet gives no way to measure it without a clock exchange.
pub fn capture_ns(frame: &FrameOfData, receive_ns: u64, clock_hz: u64) -> (u64, bool) {
    if clock_hz == 0 {
        return (receive_ns, false);
    }
    let Some(t) = frame.ticks else {
        return (receive_ns, false);
    };
    if t.transmit < t.mid_exposure {
        return (receive_ns, false);
    }
    let age_ns = ((t.transmit - t.mid_exposure) as u128 * 1_000_000_000 / clock_hz as u128) as u64;
    if age_ns >= 1_000_000_000 || age_ns > receive_ns {
        return (receive_ns, false);
    }
    (receive_ns - age_ns, true)
}

/// Longest interval over which a finite-difference velocity is still taken (ns).
pub const MAX_VELOCITY_GAP_NS: u64 = 500_000_000;

/// Turns decoded frames into [`MocapFrame`]s: picks the two configured bodies, converts them
/// to NED, and estimates their velocities.
///
/// - A body missing from the frame, untracked (params bit 0 clear), with non-finite numbers or
///   a degenerate quaternion has `valid = 0` and an all-zero pose: an old pose is never reused.
/// - The quaternion is normalised (Motive's are unit to float precision).
/// - Velocity: the finite difference of the positions of the last two consecutive frames in
///   which the body was valid, over their capture times. Zero (unknown) for the first valid
///   frame, after an invalid frame, when the capture times do not increase, or when they are
///   more than [`MAX_VELOCITY_GAP_NS`] apart. No filtering: Motive's sub-millimetre noise over
///   10 ms is a few cm/s.
#[derive(Debug, Clone)]
pub struct FrameMapper {
    ids: [i32; VEHICLES],
    up: UpAxis,
    clock_hz: u64,
    clock_offset_ns: Option<i64>,
    last_time: TimeSource,
    /// Per body: the time of its last valid pose (ns; camera clock when `true`, else the
    /// capture time) and the pose.
    last: [Option<(u64, bool, [f64; 3])>; VEHICLES],
}

/// How a frame's capture time was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeSource {
    /// Mid-exposure ticks + the echo clock offset ([`capture_ns_echo`]).
    Echo,
    /// Receive time - the reported latency ([`capture_ns`]).
    Latency,
    /// The receive time (no clock or no ticks).
    Receive,
}

/// The capture time from the clock offset: `mid_exposure / clock_hz + offset_ns`, Motive's
/// clock carried onto CLOCK_MONOTONIC (`local = motive + offset`, see `ClockSync`). `None`
/// when the frame has no ticks, the clock is unknown, or the result is not in
/// `[receive - 1 s, receive + ECHO_SLACK_NS]` (a wrong offset, e.g. Motive restarted its
/// clock); a result after the receive time within the slack is clamped to the receive time.
pub fn capture_ns_echo(
    frame: &FrameOfData,
    receive_ns: u64,
    clock_hz: u64,
    offset_ns: i64,
) -> Option<u64> {
    let t = frame.ticks?;
    let server = ticks_ns(t.mid_exposure, clock_hz)?;
    let local = server as i128 + offset_ns as i128;
    let r = receive_ns as i128;
    if local > r + ECHO_SLACK_NS as i128 || local < r - 1_000_000_000 || local < 0 {
        return None;
    }
    Some(local.min(r) as u64)
}

/// How far after its receive time an echo-timed capture may fall and still be taken (the
/// offset's error, half a round trip, can put it there): 2 ms.
pub const ECHO_SLACK_NS: u64 = 2_000_000;

impl FrameMapper {
    /// A mapper for the target and follower rigid-body ids.
    pub fn new(target_id: i32, follower_id: i32, up: UpAxis, clock_hz: u64) -> Self {
        let mut ids = [0; VEHICLES];
        ids[BODY_TARGET] = target_id;
        ids[BODY_FOLLOWER] = follower_id;
        Self {
            ids,
            up,
            clock_hz,
            clock_offset_ns: None,
            last_time: TimeSource::Receive,
            last: [None; VEHICLES],
        }
    }
    /// The Motive clock used for capture times.
    pub fn clock_hz(&self) -> u64 {
        self.clock_hz
    }
    /// Changes the Motive clock (e.g. from a SERVERINFO).
    pub fn set_clock_hz(&mut self, clock_hz: u64) {
        self.clock_hz = clock_hz;
    }
    /// Sets the echo clock offset (`local = motive + offset`, ns); `None`: the latency method.
    pub fn set_clock_offset(&mut self, offset_ns: Option<i64>) {
        self.clock_offset_ns = offset_ns;
    }
    /// The echo clock offset in use.
    pub fn clock_offset(&self) -> Option<i64> {
        self.clock_offset_ns
    }
    /// The rigid-body ids `[target, follower]`.
    pub fn ids(&self) -> [i32; VEHICLES] {
        self.ids
    }
    /// Changes the rigid-body ids (a MODELDEF mapped the names); the velocity history of a
    /// body whose id changed is forgotten.
    pub fn set_ids(&mut self, target_id: i32, follower_id: i32) {
        for (i, id) in [(BODY_TARGET, target_id), (BODY_FOLLOWER, follower_id)] {
            if self.ids[i] != id {
                self.ids[i] = id;
                self.last[i] = None;
            }
        }
    }
    /// How the last mapped frame's capture time was found.
    pub fn last_time_source(&self) -> TimeSource {
        self.last_time
    }
    /// Forgets the velocity history (after the stream restarted).
    pub fn reset(&mut self) {
        self.last = [None; VEHICLES];
    }

    /// Maps one frame received at `receive_ns`. `seq` and `publish_ns` are left 0 for the
    /// publisher to fill.
    pub fn map(&mut self, frame: &FrameOfData, receive_ns: u64) -> MocapFrame {
        let echo = self
            .clock_offset_ns
            .and_then(|o| capture_ns_echo(frame, receive_ns, self.clock_hz, o));
        let capture = match echo {
            Some(c) => {
                self.last_time = TimeSource::Echo;
                c
            }
            None => {
                let (c, ticks) = capture_ns(frame, receive_ns, self.clock_hz);
                self.last_time = if ticks {
                    TimeSource::Latency
                } else {
                    TimeSource::Receive
                };
                c
            }
        };
        let mut out = MocapFrame {
            frame_number: frame.frame_number.max(0) as u64,
            capture_ns: capture,
            receive_ns,
            ..Default::default()
        };
        // velocity's time base: the cameras' mid-exposure ticks when the frame has them (exact
        // frame spacing, free of the receive-time jitter the capture estimate carries), else
        // the capture time
        let (vt, camera) = match frame.ticks {
            Some(t) if self.clock_hz > 0 && t.mid_exposure > 0 => (
                (t.mid_exposure as u128 * 1_000_000_000 / self.clock_hz as u128) as u64,
                true,
            ),
            _ => (capture, false),
        };
        for i in 0..VEHICLES {
            let id = self.ids[i];
            let pose = frame
                .rigid_body(id)
                .and_then(|b| self.pose(b))
                .map(|(position, quat)| {
                    let velocity = match self.last[i] {
                        Some((t0, c0, p0))
                            if c0 == camera && vt > t0 && vt - t0 <= MAX_VELOCITY_GAP_NS =>
                        {
                            let dt = (vt - t0) as f64 * 1e-9;
                            [
                                (position[0] - p0[0]) / dt,
                                (position[1] - p0[1]) / dt,
                                (position[2] - p0[2]) / dt,
                            ]
                        }
                        _ => [0.0; 3],
                    };
                    self.last[i] = Some((vt, camera, position));
                    BodyPose {
                        position,
                        velocity,
                        quat_wxyz: quat,
                        mean_error_m: frame.rigid_body(id).map_or(0.0, |b| b.mean_error),
                        id,
                        valid: 1,
                        _pad: [0; 7],
                    }
                });
            out.bodies[i] = match pose {
                Some(p) => p,
                None => {
                    self.last[i] = None;
                    BodyPose {
                        id,
                        ..Default::default()
                    }
                }
            };
        }
        out
    }

    fn pose(&self, b: &RigidBody) -> Option<([f64; 3], [f64; 4])> {
        if !b.tracking_valid() {
            return None;
        }
        let p = b.position.map(f64::from);
        let q = b.orientation.map(f64::from);
        if !p.iter().chain(&q).all(|v| v.is_finite()) {
            return None;
        }
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(0.5..=1.5).contains(&norm) {
            return None;
        }
        let q = q.map(|v| v / norm);
        Some((position_to_ned(p, self.up), quat_to_ned(q, self.up)))
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp, clippy::needless_range_loop)] // exact: the maps only permute and negate
mod tests {
    use super::*;
    use perch_natnet::CameraTicks;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    fn body(id: i32, p: [f32; 3], valid: bool) -> RigidBody {
        RigidBody {
            id,
            position: p,
            orientation: [0.0, 0.0, 0.0, 1.0],
            markers: vec![],
            mean_error: 0.001,
            params: Some(valid as i16),
        }
    }

    fn frame(n: i32, bodies: Vec<RigidBody>, transmit: u64) -> FrameOfData {
        let mut f = FrameOfData::empty(n);
        f.rigid_bodies = bodies;
        f.ticks = Some(CameraTicks {
            mid_exposure: transmit - 20_000,
            data_received: transmit - 5_000,
            transmit,
        });
        f
    }

    #[test]
    fn capture_time_from_ticks_or_receive_time() {
        let f = frame(1, vec![], 1_000_000);
        // 20000 ticks at 10 MHz = 2 ms
        assert_eq!(capture_ns(&f, 10_000_000, 10_000_000), (8_000_000, true));
        assert_eq!(capture_ns(&f, 10_000_000, 0), (10_000_000, false));
        let mut f2 = f.clone();
        f2.ticks = None;
        assert_eq!(capture_ns(&f2, 10_000_000, 10_000_000), (10_000_000, false));
        // the fixture's figures: 18204 ticks at 3312787 Hz
        let mut f3 = f.clone();
        f3.ticks = Some(CameraTicks {
            mid_exposure: 1416497730518,
            data_received: 1416497745808,
            transmit: 1416497748722,
        });
        let (c, used) = capture_ns(&f3, 1_000_000_000, 3312787);
        assert!(used);
        assert!((1_000_000_000 - c).abs_diff(5_495_000) < 1_000, "{c}");
    }

    #[test]
    fn maps_bodies_and_differentiates_velocity() {
        let mut m = FrameMapper::new(1, 2, UpAxis::Y, 10_000_000);
        // 10 ms apart in receive time, same 2 ms age
        let a = m.map(
            &frame(
                10,
                vec![
                    body(1, [0.0, 1.0, 0.0], true),
                    body(2, [0.0, 2.0, 0.0], true),
                ],
                5_000_000,
            ),
            100_000_000,
        );
        assert_eq!(a.frame_number, 10);
        assert_eq!(a.capture_ns, 98_000_000);
        assert!(a.bodies[BODY_TARGET].is_valid() && a.bodies[BODY_FOLLOWER].is_valid());
        assert_eq!(a.bodies[BODY_TARGET].position, [0.0, 0.0, -1.0]);
        assert_eq!(a.bodies[BODY_FOLLOWER].position, [0.0, 0.0, -2.0]);
        assert_eq!(a.bodies[BODY_TARGET].velocity, [0.0; 3]);
        assert_eq!(a.bodies[BODY_TARGET].quat_wxyz, [1.0, 0.0, 0.0, 0.0]);
        // the follower descends by 1 cm in 10 ms: +1 m/s down; the target moves 1 cm east
        let b = m.map(
            &frame(
                11,
                vec![
                    body(1, [0.0, 1.0, 0.01], true),
                    body(2, [0.0, 1.99, 0.0], true),
                ],
                5_100_000,
            ),
            110_000_000,
        );
        assert!(close(
            &b.bodies[BODY_FOLLOWER].velocity,
            &[0.0, 0.0, 1.0],
            1e-4
        ));
        assert!(close(
            &b.bodies[BODY_TARGET].velocity,
            &[0.0, 1.0, 0.0],
            1e-4
        ));
        assert_eq!(b.bodies[BODY_TARGET].id, 1);
        assert_eq!(b.bodies[BODY_FOLLOWER].id, 2);
    }

    #[test]
    fn missing_or_untracked_bodies_are_invalid_and_zero() {
        let mut m = FrameMapper::new(1, 2, UpAxis::Y, 10_000_000);
        m.map(
            &frame(
                1,
                vec![
                    body(1, [1.0, 1.0, 1.0], true),
                    body(2, [2.0, 2.0, 2.0], true),
                ],
                5_000_000,
            ),
            100_000_000,
        );
        let f = m.map(
            &frame(2, vec![body(1, [1.0, 1.0, 1.0], false)], 5_100_000),
            110_000_000,
        );
        for i in [BODY_TARGET, BODY_FOLLOWER] {
            assert!(!f.bodies[i].is_valid());
            assert_eq!(
                f.bodies[i].position, [0.0; 3],
                "an old pose must not be reused"
            );
        }
        assert_eq!(f.bodies[BODY_TARGET].id, 1);
        assert_eq!(f.bodies[BODY_FOLLOWER].id, 2);
        // after an invalid frame the velocity is unknown again
        let g = m.map(
            &frame(3, vec![body(1, [1.5, 1.0, 1.0], true)], 5_200_000),
            120_000_000,
        );
        assert!(g.bodies[BODY_TARGET].is_valid());
        assert_eq!(g.bodies[BODY_TARGET].velocity, [0.0; 3]);
    }

    #[test]
    fn non_finite_or_degenerate_poses_are_invalid() {
        let mut m = FrameMapper::new(1, 2, UpAxis::Y, 0);
        let mut b = body(1, [f32::NAN, 0.0, 0.0], true);
        let f = m.map(&frame(1, vec![b.clone()], 5_000_000), 1);
        assert!(!f.bodies[BODY_TARGET].is_valid());
        b.position = [0.0; 3];
        b.orientation = [0.0; 4];
        let f = m.map(&frame(2, vec![b], 5_000_000), 2);
        assert!(!f.bodies[BODY_TARGET].is_valid());
    }

    #[test]
    fn velocity_is_zero_across_long_gaps() {
        let mut m = FrameMapper::new(1, 2, UpAxis::Y, 0);
        m.map(
            &frame(1, vec![body(1, [0.0, 0.0, 0.0], true)], 5_000_000),
            1_000_000_000,
        );
        let f = m.map(
            &frame(2, vec![body(1, [1.0, 0.0, 0.0], true)], 5_000_000),
            2_000_000_000,
        );
        assert_eq!(f.bodies[BODY_TARGET].velocity, [0.0; 3]);
    }
}
