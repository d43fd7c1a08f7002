//! The setpoints built from the reference: the follower's landing set-point with its
//! feed-forward, the carrier's wake feed-forward, the led reference, the published setpoint.

use super::ramp::Ramp;
use super::{Guidance, MASK_FEED_FORWARD};
use crate::laws::{Law, RefState};
use perch_common::Tick;
use perch_ipc::{Phase, Reference, Setpoint, VehicleSetpoint, BODY_FOLLOWER, BODY_TARGET};

impl Guidance {
    /// The set-points being sent, as ramp states.
    pub(super) fn current_ramps(&self) -> Option<[Ramp; 2]> {
        match self.phase {
            Phase::Landing | Phase::Hold | Phase::Touchdown => {
                let (p, v, a) = self.follower_landing(true);
                let c = self.carrier_point();
                Some([
                    Ramp {
                        p: c.p,
                        v: c.v,
                        a: c.a,
                    },
                    Ramp { p, v, a },
                ])
            }
            _ => self.ramps,
        }
    }

    /// The follower's landing set-point (eq. 19): position, velocity and acceleration. The
    /// chase: N, E are the carrier's (eqs. 25-26) and the carrier's filtered velocity is added
    /// to the feed-forward (eq. 6 with a carrier that moves: `dD_f^o = dD_t - dz_r^o`), so with
    /// type_mask 2048 the follower keeps over a swaying carrier instead of lagging it.
    ///
    /// With `lead`, the set-point sent: with feed-forward its reference is
    /// [`Self::led_reference`]; without, the reference itself (the tracking error is measured
    /// against the reference).
    pub(super) fn follower_landing(&self, lead: bool) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let [n, e] = self.ref_ne();
        let vt = self.target_velocity();
        // the carrier's path's acceleration, N, E (0 at a hover)
        let ah = self.path_feed_forward().map_or([0.0; 2], |(_, a)| a);
        let s = &self.state;
        let d = self.ref_d() - self.cfg.contact_offset();
        // the ground-effect feed-forward near the deck (0 unless configured): as acceleration
        // with feed-forward; position only (with px4_z_vel_p_acc set), in the terminal phase
        // and the press, as the position offset below the set-point that PX4's cascade turns
        // into it
        let t = &self.cfg.terminal;
        let (ge, ge_depth) = match self.measured() {
            Some((gap, _)) if self.mask == MASK_FEED_FORWARD => (t.ground_effect_ff(gap), 0.0),
            Some((gap, _))
                if t.px4_z_vel_p_acc > 0.0
                    && (self.terminal.is_some() || self.phase == Phase::Touchdown) =>
            {
                (
                    0.0,
                    t.ground_effect_ff(gap) / (t.px4_z_vel_p_acc * t.px4_z_p),
                )
            }
            _ => (0.0, 0.0),
        };
        match (self.phase, self.terminal) {
            // the press, with the ground effect still fed forward: a contact detected a few
            // millimetres up (a platform-height error) must not float back up in the cushion
            // (on a moving carrier with its velocity: the follower rides the deck)
            (Phase::Touchdown, _) => {
                let v = self.path_feed_forward().map_or([0.0; 2], |(v, _)| v);
                (
                    [n, e, d + self.press_now + ge_depth],
                    [v[0], v[1], 0.0],
                    [ah[0], ah[1], ge],
                )
            }
            (_, Some(t)) => (
                [n, e, d + t.depth + ge_depth],
                [vt[0], vt[1], vt[2] + t.speed],
                [ah[0], ah[1], t.acc + ge],
            ),
            // (0.0 - x, not -x: a zero stays +0.0)
            _ => {
                let s = if lead { self.led_reference() } else { *s };
                (
                    [n, e, d - s.z_r],
                    [vt[0], vt[1], vt[2] - s.dz_r],
                    [ah[0], ah[1], 0.0 - s.u + ge],
                )
            }
        }
    }

    /// The wake's modelled push on the carrier's platform now, N, from the measured geometry
    /// and the follower's lift: its weight plus the law's relative acceleration while the law
    /// flies (the braking lifts harder), its weight otherwise (the terminal phase, the press;
    /// adding the ground-effect feed-forward's share as well did worse in `perch trials`). None
    /// without a tracked pair.
    pub(super) fn wake_push_n(&self) -> Option<f64> {
        let f = self.frame.as_ref()?;
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if !(t.is_valid() && fo.is_valid()) {
            return None;
        }
        let gap = t.position[2] - fo.position[2] - self.cfg.contact_offset();
        let offset = (t.position[0] - fo.position[0]).hypot(t.position[1] - fo.position[1]);
        let lift = match self.phase {
            Phase::Landing if self.terminal.is_none() => self.state.u,
            _ => 0.0,
        };
        Some(self.cfg.wake.push_n(gap, offset, lift))
    }

    /// The carrier's acceleration feed-forward, NED (upward is negative), against the wake's
    /// push ([`crate::WakeConfig`]; 0 when off, without a tracked pair, or unless both vehicles
    /// fly).
    pub(super) fn carrier_accel(&self) -> [f64; 3] {
        // only while the carrier flies with the follower over it, flying or landed on it (a
        // carrier on the floor, about to take off, gets none; a disarmed follower's weight is
        // on the platform as its wake was)
        let follower =
            self.flying(BODY_FOLLOWER) || matches!(self.phase, Phase::Touchdown | Phase::Landed);
        if !(self.flying(BODY_TARGET) && follower) {
            return [0.0; 3];
        }
        let a = self
            .wake_push_n()
            .map_or(0.0, |push| self.cfg.wake.carrier_accel(push));
        [0.0, 0.0, 0.0 - a]
    }

    /// The carrier's type_mask in a landing flown with `mask`: with the wake feed-forward on,
    /// 2048 (its velocity feed-forward is 0, so for a hovering carrier that is the position
    /// set-point of eqs. 22-24 plus the acceleration), `mask` otherwise.
    pub(super) fn carrier_mask(&self, mask: u16) -> u16 {
        // a carrier on its path flies its feed-forward
        if self.cfg.wake.gain > 0.0 || self.path_running() {
            MASK_FEED_FORWARD
        } else {
            mask
        }
    }

    /// The reference `setpoint_lead_ms` ahead (GuidanceConfig::setpoint_lead_ms): integrated on
    /// from the current state by the law (by its hold while held), never past its touchdown,
    /// with feed-forward only (position only, PX4 lags by a second: a lead of tens of ms is
    /// nothing there, and the paper's laws fly as derived).
    pub(super) fn led_reference(&self) -> RefState {
        let mut s = self.state;
        if self.mask != MASK_FEED_FORWARD {
            return s;
        }
        let held = self.held();
        for _ in 0..self.lead_steps {
            if s.landed {
                break;
            }
            if held {
                self.law.hold(&mut s, self.dt);
            } else {
                self.law.step(&mut s, self.dt);
            }
        }
        s
    }

    pub(super) fn setpoint(&self, tick: &Tick) -> Setpoint {
        let mut sp = Setpoint {
            tick: tick.index,
            tick_ns: tick.deadline_ns,
            phase: self.phase as u8,
            law: self.law.kind() as u8,
            ..Default::default()
        };
        if let Some(f) = &self.frame {
            sp.frame_seq = f.seq;
            sp.frame_capture_ns = f.capture_ns;
        }
        let common = VehicleSetpoint {
            yaw: self.cfg.yaw_rad,
            valid: 1,
            ..Default::default()
        };
        match self.phase {
            Phase::Landing | Phase::Hold | Phase::Touchdown => {
                if self.target_ne.is_none() {
                    return sp;
                }
                let mask = self.mask;
                // eqs. 22-24: the target holds its hover set-point (or flies its path)
                let c = self.carrier_point();
                let wake = self.carrier_accel();
                // the damping while the follower lands with feed-forward (DampingConfig)
                let damp = self.phase == Phase::Landing && mask == MASK_FEED_FORWARD;
                let damp_c = if damp && self.carrier_mask(mask) == MASK_FEED_FORWARD {
                    self.damping_accel(BODY_TARGET, c.v[2])
                } else {
                    0.0
                };
                sp.vehicles[BODY_TARGET] = VehicleSetpoint {
                    position: c.p,
                    velocity: c.v,
                    accel: [c.a[0], c.a[1], c.a[2] + wake[2] + damp_c],
                    type_mask: self.carrier_mask(mask),
                    ..common
                };
                // eqs. 25-26 and 19, feed-forward dD_f^o = -dz_r^o, ddD_f^o = -u (eq. 6)
                let (mut position, velocity, mut accel) = self.follower_landing(true);
                // the follower's over a hovering carrier only: over one on its path it
                // doubled the cone's holds in `perch trials` (DampingConfig)
                if damp && !self.path_running() {
                    accel[2] += self.damping_accel(BODY_FOLLOWER, velocity[2]);
                }
                // the chase's lead on the measured offset while landing
                // (GuidanceConfig::chase_gain)
                // (and on a moving carrier through the press too: a follower floating a few
                // millimetres over a deck that moves drifts off it in a second)
                let chase = self.phase == Phase::Landing
                    || (self.phase == Phase::Touchdown && self.path_running());
                if let (true, Some((fp, _))) = (chase, self.measured_pos(BODY_FOLLOWER)) {
                    // on a moving carrier against where the follower is when the set-point
                    // acts (the frame's age and predict_ms on at the path's velocity), or the
                    // lead would count the follower's own motion as an error
                    let (vh, _) = self.path_feed_forward().unwrap_or(([0.0; 2], [0.0; 2]));
                    let ahead = self.ahead_s();
                    let k = self.cfg.chase_gain;
                    position[0] += k * (position[0] - (fp[0] + vh[0] * ahead));
                    position[1] += k * (position[1] - (fp[1] + vh[1] * ahead));
                }
                sp.vehicles[BODY_FOLLOWER] = VehicleSetpoint {
                    position,
                    velocity,
                    accel,
                    type_mask: mask,
                    ..common
                };
                let s = &self.state;
                sp.reference = match (self.phase, self.terminal) {
                    // the terminal phase's set-point, as a gap (never below 0: z_r^o < 0 is
                    // eq. 2 violated; below the deck it is the press, as in touchdown)
                    (Phase::Landing | Phase::Hold, Some(t)) => Reference {
                        z_r: (0.0 - t.depth).max(0.0),
                        dz_r: 0.0 - t.speed,
                        u: 0.0 - t.acc,
                        jerk: 0.0,
                    },
                    _ => Reference {
                        z_r: s.z_r,
                        dz_r: s.dz_r,
                        u: s.u,
                        jerk: s.jerk,
                    },
                };
            }
            _ => {
                let Some(r) = self.ramps else {
                    return sp; // idle without a frame: nothing valid to send
                };
                for (i, ramp) in r.iter().enumerate() {
                    sp.vehicles[i] = VehicleSetpoint {
                        position: ramp.p,
                        velocity: ramp.v,
                        accel: ramp.a,
                        type_mask: MASK_FEED_FORWARD,
                        ..common
                    };
                }
                let wake = self.carrier_accel();
                let a = &mut sp.vehicles[BODY_TARGET].accel;
                a[2] += wake[2];
                // the follower set-point's gap above the platform (clamped at 0: safety reads
                // z_r^o < 0 as eq. 2 violated)
                let f = &r[BODY_FOLLOWER];
                sp.reference = Reference {
                    z_r: (self.ref_d() - self.cfg.contact_offset() - f.p[2]).max(0.0),
                    dz_r: 0.0 - f.v[2],
                    u: 0.0 - f.a[2],
                    jerk: 0.0,
                };
            }
        }
        sp
    }
}
