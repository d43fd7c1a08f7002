//! Frozen frames and impossible jumps: the mocap checks that need the frames before.

use crate::checks::{detail, Limits};
use perch_ipc::{BodyPose, MocapFrame, VEHICLES};

/// What one body's track remembers between frames.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BodyTrack {
    /// The bits of the last tracked pose (position and attitude) and when (frame time) those
    /// exact values first appeared.
    same: Option<([u64; 7], u64)>,
    /// The last plausible position and its frame time (jumps are measured from here, so a
    /// mis-identified body stays flagged until the allowance, growing with the time, covers it).
    plausible: Option<([f64; 3], u64)>,
    /// The outcome of the latest frame.
    frozen_ns: u64,
    jump_m: f64,
    frozen: bool,
    jumped: bool,
}

/// Per body: how long its pose has been bit-identical, and whether the latest frame jumped.
/// Pure: fed frames with the time their age counts from ([`crate::frame_time_ns`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MocapTrack {
    bodies: [BodyTrack; VEHICLES],
}

fn bits(b: &BodyPose) -> [u64; 7] {
    let p = b.position;
    let q = b.quat_wxyz;
    [p[0], p[1], p[2], q[0], q[1], q[2], q[3]].map(f64::to_bits)
}

impl MocapTrack {
    /// A track that has seen no frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// The next frame, stamped `t_ns`. Untracked or non-finite bodies leave their track as it
    /// was (they are reported by the other mocap checks). A frame time going backwards (a
    /// replay looping, mocap restarted) starts the tracks again.
    pub fn on_frame(&mut self, frame: &MocapFrame, t_ns: u64, limits: &Limits) {
        for (tr, b) in self.bodies.iter_mut().zip(&frame.bodies) {
            if !(b.is_valid() && b.is_finite()) {
                tr.frozen = false;
                tr.jumped = false;
                tr.frozen_ns = 0;
                tr.jump_m = 0.0;
                tr.same = None;
                continue;
            }
            if tr.plausible.is_some_and(|(_, t)| t_ns < t) {
                *tr = BodyTrack::default();
            }
            // frozen: bit-identical values for longer than the limit
            let now_bits = bits(b);
            let since = match tr.same {
                Some((v, since)) if v == now_bits => since,
                _ => t_ns,
            };
            tr.same = Some((now_bits, since));
            tr.frozen_ns = t_ns - since;
            tr.frozen = limits.frozen_ns > 0 && tr.frozen_ns > limits.frozen_ns;
            // jump: farther from the last plausible position than any vehicle can go
            tr.jumped = false;
            tr.jump_m = 0.0;
            match tr.plausible {
                None => tr.plausible = Some((b.position, t_ns)),
                Some((p, t)) => {
                    let dt = (t_ns - t) as f64 / 1e9;
                    let step = ((b.position[0] - p[0]).powi(2)
                        + (b.position[1] - p[1]).powi(2)
                        + (b.position[2] - p[2]).powi(2))
                    .sqrt();
                    let allowed = limits.jump_speed_mps * dt + limits.jump_margin_m;
                    if step > allowed {
                        tr.jumped = true;
                        tr.jump_m = step;
                    } else {
                        tr.plausible = Some((b.position, t_ns));
                    }
                }
            }
        }
    }

    /// The details of the latest frame ([`detail::MOCAP_FROZEN`], [`detail::MOCAP_JUMP`]).
    pub fn details(&self) -> u32 {
        self.bodies.iter().fold(0, |d, b| {
            d | if b.frozen { detail::MOCAP_FROZEN } else { 0 }
                | if b.jumped { detail::MOCAP_JUMP } else { 0 }
        })
    }

    /// True when body `i`'s latest pose is neither frozen nor a jump.
    pub fn plausible(&self, i: usize) -> bool {
        self.bodies.get(i).is_some_and(|b| !b.frozen && !b.jumped)
    }

    /// The longest time a body's pose has been bit-identical, ns (a figure for the log).
    pub fn frozen_ns(&self) -> u64 {
        self.bodies.iter().map(|b| b.frozen_ns).max().unwrap_or(0)
    }

    /// The largest step of a body that jumped in the latest frame, metres (0 when none).
    pub fn jump_m(&self) -> f64 {
        self.bodies.iter().map(|b| b.jump_m).fold(0.0, f64::max)
    }
}
