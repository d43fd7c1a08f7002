//! The vehicles' stand-in: the bench's UDP endpoints for the link's MAVLink, every datagram
//! timed by the kernel's receive stamp, and what each carried (the set-point's position, the
//! vision's frame time) for the bench's matching against what the pipeline published
//! ([`super::motion`]).

use perch_common::{enable_receive_stamps, now_ns, recv_stamped, Figures, PeriodicTimer};
use std::net::UdpSocket;
use std::time::Duration;

/// SET_POSITION_TARGET_LOCAL_NED.
pub const MSG_SET_POSITION_TARGET_LOCAL_NED: u32 = 84;
/// VISION_POSITION_ESTIMATE.
pub const MSG_VISION_POSITION_ESTIMATE: u32 = 102;
/// ODOMETRY.
pub const MSG_ODOMETRY: u32 = 331;
/// HEARTBEAT.
pub const MSG_HEARTBEAT: u32 = 0;

/// What a datagram's MAVLink frame carried that the bench matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Carried {
    /// A SET_POSITION_TARGET_LOCAL_NED with this position (x, y, z as sent, f32).
    Setpoint([f32; 3]),
    /// A VISION_POSITION_ESTIMATE or ODOMETRY stamped with this time (the frame's capture time
    /// in microseconds, as the link stamps it).
    Vision(u64),
}

/// One frame that reached a vehicle, at its kernel receive time (CLOCK_MONOTONIC ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tapped {
    /// Kernel receive time, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// What it carried.
    pub carried: Carried,
}

/// The MAVLink 2 frames in a datagram: each frame's message id and its payload (as sent: MAVLink
/// 2 drops the payload's trailing zero bytes, see [`field`]).
pub fn mavlink2_frames(mut b: &[u8]) -> Vec<(u32, &[u8])> {
    let mut out = Vec::new();
    while b.len() >= 12 && b[0] == 0xFD {
        let len = b[1] as usize;
        let signed = b[2] & 1 != 0;
        let total = 10 + len + 2 + if signed { 13 } else { 0 };
        if b.len() < total {
            break;
        }
        let id = b[7] as u32 | (b[8] as u32) << 8 | (b[9] as u32) << 16;
        out.push((id, &b[10..10 + len]));
        b = &b[total..];
    }
    out
}

/// The message ids of the MAVLink 2 frames in a datagram.
pub fn mavlink2_ids(b: &[u8]) -> Vec<u32> {
    mavlink2_frames(b).into_iter().map(|(id, _)| id).collect()
}

/// `N` bytes of a payload at `offset`, the truncated trailing zeros put back.
fn field<const N: usize>(payload: &[u8], offset: usize) -> [u8; N] {
    let mut out = [0u8; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = payload.get(offset + i).copied().unwrap_or(0);
    }
    out
}

fn f32_at(payload: &[u8], offset: usize) -> f32 {
    f32::from_le_bytes(field(payload, offset))
}

/// What a frame carries that the bench matches, `None` for other messages. The offsets are
/// the wire order of the fields (by size, largest first): SET_POSITION_TARGET_LOCAL_NED
/// `time_boot_ms` u32 then x, y, z f32 at 4, 8, 12; VISION_POSITION_ESTIMATE and ODOMETRY a u64
/// time first.
pub fn carried(id: u32, payload: &[u8]) -> Option<Carried> {
    match id {
        MSG_SET_POSITION_TARGET_LOCAL_NED => Some(Carried::Setpoint([
            f32_at(payload, 4),
            f32_at(payload, 8),
            f32_at(payload, 12),
        ])),
        MSG_VISION_POSITION_ESTIMATE | MSG_ODOMETRY => {
            Some(Carried::Vision(u64::from_le_bytes(field(payload, 0))))
        }
        _ => None,
    }
}

/// What one vehicle endpoint saw.
#[derive(Debug)]
pub struct VehicleTap {
    /// SET_POSITION_TARGET_LOCAL_NED frames.
    pub setpoints: u64,
    /// VISION_POSITION_ESTIMATE or ODOMETRY frames.
    pub vision: u64,
    /// HEARTBEAT frames.
    pub heartbeats: u64,
    /// The intervals between consecutive set-points (kernel stamps).
    pub intervals: Figures,
    /// Kernel receive time of the last setpoint.
    last_setpoint_ns: u64,
    /// Every set-point and vision frame, in arrival order.
    pub tapped: Vec<Tapped>,
}

impl VehicleTap {
    fn new() -> Self {
        Self {
            setpoints: 0,
            vision: 0,
            heartbeats: 0,
            intervals: Figures::new("setpoint-interval", 20_000_000),
            last_setpoint_ns: 0,
            tapped: Vec::new(),
        }
    }

    fn on_datagram(&mut self, datagram: &[u8], stamp_ns: u64) {
        for (id, payload) in mavlink2_frames(datagram) {
            match id {
                MSG_SET_POSITION_TARGET_LOCAL_NED => {
                    self.setpoints += 1;
                    if self.last_setpoint_ns != 0 {
                        let iv = stamp_ns.saturating_sub(self.last_setpoint_ns);
                        self.intervals.record(iv);
                        if iv > 30_000_000 {
                            self.intervals
                                .miss(((iv as f64 / 20e6).round() as u64).saturating_sub(1));
                        }
                    }
                    self.last_setpoint_ns = stamp_ns;
                }
                MSG_VISION_POSITION_ESTIMATE | MSG_ODOMETRY => self.vision += 1,
                MSG_HEARTBEAT => self.heartbeats += 1,
                _ => {}
            }
            if let Some(carried) = carried(id, payload) {
                self.tapped.push(Tapped { stamp_ns, carried });
            }
        }
    }
}

/// How often the vehicle tap drains its sockets.
const TAP_DRAIN: Duration = Duration::from_millis(2);

/// The vehicles' stand-in. A real vehicle is across a network, so the link's write never wakes
/// it; a local receiver blocked in `recv` would be woken inside the link's `send_to` on
/// loopback (about 4 us a datagram on this VM), charging the bench's stand-in to the pipeline.
/// So nobody waits on these sockets: one thread drains them (every vehicle of every pair)
/// without blocking every [`TAP_DRAIN`] and times each datagram with the kernel's receive
/// stamp (`SO_TIMESTAMPNS`, taken in the link's write on loopback), so the setpoint intervals
/// are those at the link's output, not the tap's wake-ups.
pub fn tap_vehicles(
    socks: Vec<UdpSocket>,
    stop_at_ns: u64,
    measure_from_ns: u64,
) -> Vec<VehicleTap> {
    let mut taps: Vec<VehicleTap> = socks.iter().map(|_| VehicleTap::new()).collect();
    for s in &socks {
        if let Err(e) = s
            .set_nonblocking(true)
            .and_then(|()| enable_receive_stamps(s))
        {
            eprintln!("bench: vehicle tap socket set-up failed: {e}");
        }
    }
    let mut timer = PeriodicTimer::new(TAP_DRAIN);
    let mut buf = [0u8; 2048];
    while now_ns() < stop_at_ns {
        timer.wait();
        for (s, tap) in socks.iter().zip(taps.iter_mut()) {
            while let Ok(d) = recv_stamped(s, &mut buf, libc::MSG_DONTWAIT) {
                let stamp = d.receive_ns();
                if stamp >= measure_from_ns {
                    tap.on_datagram(&buf[..d.len], stamp);
                }
            }
        }
    }
    taps
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A MAVLink 2 frame of `id` with `payload` (trailing zeros dropped, as senders do).
    fn frame(id: u32, payload: &[u8]) -> Vec<u8> {
        let end = payload.iter().rposition(|b| *b != 0).map_or(1, |i| i + 1);
        let p = &payload[..end];
        let mut d = vec![0xFD, p.len() as u8, 0, 0, 7, 1, 1];
        d.extend(&id.to_le_bytes()[..3]);
        d.extend(p);
        d.extend([0, 0]);
        d
    }

    #[test]
    fn set_points_and_vision_are_read_from_their_payloads() {
        let mut sp = vec![0u8; 53];
        sp[0..4].copy_from_slice(&1234u32.to_le_bytes());
        sp[4..8].copy_from_slice(&1.5f32.to_le_bytes());
        sp[8..12].copy_from_slice(&(-2.25f32).to_le_bytes());
        // z = 0: its bytes are trailing zeros of the payload once the rest is zero too
        let mut vi = vec![0u8; 32];
        vi[0..8].copy_from_slice(&987_654_321u64.to_le_bytes());
        let mut d = frame(MSG_SET_POSITION_TARGET_LOCAL_NED, &sp);
        d.extend(frame(MSG_HEARTBEAT, &[1; 9]));
        d.extend(frame(MSG_VISION_POSITION_ESTIMATE, &vi));
        let frames = mavlink2_frames(&d);
        assert_eq!(mavlink2_ids(&d), vec![84, 0, 102]);
        assert_eq!(frames[0].1.len(), 12, "trailing zeros dropped on the wire");
        let got: Vec<_> = frames
            .iter()
            .filter_map(|(id, p)| carried(*id, p))
            .collect();
        assert_eq!(
            got,
            vec![
                Carried::Setpoint([1.5, -2.25, 0.0]),
                Carried::Vision(987_654_321)
            ]
        );
        let mut od = vec![0u8; 230];
        od[0..8].copy_from_slice(&5u64.to_le_bytes());
        od[100] = 1;
        let f = frame(MSG_ODOMETRY, &od);
        let (id, p) = mavlink2_frames(&f)[0];
        assert_eq!(carried(id, p), Some(Carried::Vision(5)));
        assert_eq!(carried(MSG_HEARTBEAT, &[0; 9]), None);
    }

    #[test]
    fn the_tap_counts_and_keeps_what_it_saw() {
        let mut tap = VehicleTap::new();
        let mut sp = vec![0u8; 53];
        sp[4..8].copy_from_slice(&3.0f32.to_le_bytes());
        let d = frame(MSG_SET_POSITION_TARGET_LOCAL_NED, &sp);
        tap.on_datagram(&d, 1_000_000_000);
        tap.on_datagram(&d, 1_020_000_000);
        // 60 ms later: two set-points missed
        tap.on_datagram(&d, 1_080_000_000);
        assert_eq!(tap.setpoints, 3);
        assert_eq!(tap.intervals.missed(), 2);
        assert_eq!(tap.tapped.len(), 3);
        assert_eq!(tap.tapped[2].stamp_ns, 1_080_000_000);
        assert_eq!(tap.tapped[2].carried, Carried::Setpoint([3.0, 0.0, 0.0]));
    }
}
