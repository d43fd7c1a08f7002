//! Fault injection: what goes wrong in a real lab, on demand and for a stated time.
//!
//! A [`FaultSpec`] (from a [`perch_ipc::ArenaFault`] request or a library test) is validated by
//! the contract's rules ([`FaultSpec::from_request`], [`FaultSpec::validate`]) in
//! [`Faults::inject`] and becomes an active fault from the
//! arena's current simulated time for its duration. The arena asks [`Faults`] what to do:
//! [`Faults::apply_frame`] on every mocap frame (drop it, clear a body's tracking flag, NaN its
//! position, repeat a frozen pose), [`Faults::gust`] for the external force on a body, and
//! [`Faults::link_cut`] for a vehicle's MAVLink ([`crate::wire::MavWire`] drops every datagram both ways;
//! the library's vision loopback, which stands for the link, too). Pure: no I/O, no clock.

use crate::mocap::{MocapBody, MocapSample};
use perch_ipc::{FaultError, FaultKind, FaultSpec, VEHICLES};

/// Faults active at once (more are refused).
pub const MAX_ACTIVE: usize = 32;

/// Why [`Faults::inject`] refused a fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InjectError {
    /// The spec is not valid ([`FaultSpec::validate`]).
    #[error(transparent)]
    Invalid(#[from] FaultError),
    /// Too many faults at once.
    #[error("{MAX_ACTIVE} faults are already active")]
    TooMany,
}

/// One fault in force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveFault {
    /// What was asked.
    pub spec: FaultSpec,
    /// From (simulated ns, inclusive).
    pub start_ns: u64,
    /// To (simulated ns, exclusive).
    pub end_ns: u64,
    frozen: [Option<MocapBody>; VEHICLES],
}

/// What the faults did (the arena's stats).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounters {
    /// Faults injected.
    pub injected: u64,
    /// Requests refused (bad kind, body, duration or force, too many).
    pub rejected: u64,
    /// Faults that ran their course.
    pub ended: u64,
    /// Mocap frames not sent (dropouts).
    pub frames_dropped: u64,
    /// Mocap bodies altered (tracking lost, NaN, frozen), one per body and frame.
    pub bodies_altered: u64,
    /// MAVLink datagrams dropped by a link cut (both directions).
    pub datagrams_cut: u64,
}

/// The faults of an arena.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    active: Vec<ActiveFault>,
    /// What they did.
    pub counters: FaultCounters,
}

impl Faults {
    /// Starts `spec` at `now_ns` (simulated) for its duration; refused (and counted) when
    /// invalid or when [`MAX_ACTIVE`] are active.
    pub fn inject(&mut self, spec: FaultSpec, now_ns: u64) -> Result<ActiveFault, InjectError> {
        let full = self.active.len() >= MAX_ACTIVE;
        let r = spec.validate().map_err(InjectError::from).and(if full {
            Err(InjectError::TooMany)
        } else {
            Ok(())
        });
        if let Err(e) = r {
            self.counters.rejected += 1;
            return Err(e);
        }
        let f = ActiveFault {
            spec,
            start_ns: now_ns,
            end_ns: now_ns + spec.duration_ms as u64 * 1_000_000,
            frozen: [None; VEHICLES],
        };
        self.active.push(f);
        self.counters.injected += 1;
        Ok(f)
    }

    /// Counts a request refused before it became a spec (e.g. an unknown kind byte).
    pub fn count_rejected(&mut self) {
        self.counters.rejected += 1;
    }

    /// Removes the faults that ended by `now_ns` and returns them.
    pub fn expire(&mut self, now_ns: u64) -> Vec<ActiveFault> {
        let (done, keep): (Vec<_>, Vec<_>) = self.active.iter().partition(|f| f.end_ns <= now_ns);
        self.active = keep;
        self.counters.ended += done.len() as u64;
        done
    }

    /// The faults in force.
    pub fn active(&self) -> &[ActiveFault] {
        &self.active
    }

    /// The sum of the gusts on body `i` now (NED, N).
    pub fn gust(&self, i: usize) -> [f64; 3] {
        let mut f = [0.0; 3];
        for a in self
            .active
            .iter()
            .filter(|a| a.spec.kind == FaultKind::Gust)
        {
            if a.spec.acts_on(i) {
                for (k, x) in f.iter_mut().enumerate() {
                    *x += a.spec.force_n[k];
                }
            }
        }
        f
    }

    /// True while vehicle `i`'s MAVLink is cut.
    pub fn link_cut(&self, i: usize) -> bool {
        self.active
            .iter()
            .any(|a| a.spec.kind == FaultKind::LinkCut && a.spec.acts_on(i))
    }

    /// Counts one datagram dropped by a link cut.
    pub fn count_cut(&mut self) {
        self.counters.datagrams_cut += 1;
    }

    /// Applies the mocap faults in force to a frame; false when the frame is not sent at all.
    pub fn apply_frame(&mut self, sample: &mut MocapSample) -> bool {
        let mut send = true;
        let mut altered = 0;
        for a in self.active.iter_mut() {
            match a.spec.kind {
                FaultKind::MocapDropout => send = false,
                FaultKind::TrackingLost | FaultKind::NanPose | FaultKind::Frozen => {
                    for i in 0..VEHICLES {
                        if !a.spec.acts_on(i) {
                            continue;
                        }
                        let b = &mut sample.bodies[i];
                        match a.spec.kind {
                            FaultKind::TrackingLost => b.tracked = false,
                            FaultKind::NanPose => b.position = [f64::NAN; 3],
                            _ => *b = *a.frozen[i].get_or_insert(*b),
                        }
                        altered += 1;
                    }
                }
                FaultKind::Gust | FaultKind::LinkCut => {}
            }
        }
        if send {
            self.counters.bodies_altered += altered;
        } else {
            self.counters.frames_dropped += 1;
        }
        send
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::float_cmp)]
mod tests {
    use super::*;
    use perch_ipc::{
        ArenaFault, BODY_FOLLOWER, BODY_TARGET, FAULT_ALL_BODIES, MAX_FAULT_MS, MAX_GUST_N,
    };

    fn spec(kind: FaultKind, body: u8, ms: u32) -> FaultSpec {
        FaultSpec {
            kind,
            body,
            duration_ms: ms,
            force_n: [0.0; 3],
        }
    }
    fn sample() -> MocapSample {
        let b = |id, d| MocapBody {
            id,
            position: [0.0, 0.0, d],
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            tracked: true,
        };
        MocapSample {
            frame_number: 1,
            sim_ns: 0,
            bodies: [b(1, -1.5), b(2, -3.0)],
        }
    }

    #[test]
    fn bad_requests_are_refused_and_counted() {
        let mut f = Faults::default();
        let mut req = ArenaFault {
            kind: 9,
            duration_ms: 100,
            ..Default::default()
        };
        assert_eq!(FaultSpec::from_request(&req), Err(FaultError::Kind(9)));
        req.kind = FaultKind::NanPose as u8;
        req.body = 3;
        assert_eq!(FaultSpec::from_request(&req), Err(FaultError::Body(3)));
        for (s, e) in [
            (spec(FaultKind::NanPose, 1, 0), FaultError::Duration(0)),
            (
                spec(FaultKind::NanPose, 1, MAX_FAULT_MS + 1),
                FaultError::Duration(MAX_FAULT_MS + 1),
            ),
            (spec(FaultKind::Gust, 255, 10), FaultError::GustOnAll),
        ] {
            assert_eq!(f.inject(s, 0), Err(InjectError::Invalid(e)));
        }
        let mut g = spec(FaultKind::Gust, 1, 10);
        g.force_n = [f64::NAN, 0.0, 0.0];
        assert!(matches!(
            f.inject(g, 0),
            Err(InjectError::Invalid(FaultError::Force(_)))
        ));
        g.force_n = [MAX_GUST_N + 0.1, 0.0, 0.0];
        assert!(matches!(
            f.inject(g, 0),
            Err(InjectError::Invalid(FaultError::Force(_)))
        ));
        g.force_n = [MAX_GUST_N, 0.0, 0.0]; // the boundary passes
        assert!(f.inject(g, 0).is_ok());
        let mut n = spec(FaultKind::NanPose, 1, 10);
        n.force_n = [1.0, 0.0, 0.0];
        assert!(matches!(
            f.inject(n, 0),
            Err(InjectError::Invalid(FaultError::Force(_)))
        ));
        assert_eq!(f.counters.rejected, 6);
        assert_eq!(f.counters.injected, 1);
        for _ in 1..MAX_ACTIVE {
            assert!(f.inject(spec(FaultKind::TrackingLost, 0, 10), 0).is_ok());
        }
        assert_eq!(
            f.inject(spec(FaultKind::TrackingLost, 0, 10), 0),
            Err(InjectError::TooMany)
        );
    }

    #[test]
    fn each_mocap_fault_alters_only_its_body_and_ends_on_time() {
        let mut f = Faults::default();
        f.inject(spec(FaultKind::TrackingLost, BODY_TARGET as u8, 50), 1_000)
            .unwrap();
        f.inject(spec(FaultKind::NanPose, BODY_FOLLOWER as u8, 100), 1_000)
            .unwrap();
        let mut s = sample();
        assert!(f.apply_frame(&mut s));
        assert!(!s.bodies[0].tracked && s.bodies[0].position[2] == -1.5);
        assert!(s.bodies[1].tracked && s.bodies[1].position.iter().all(|x| x.is_nan()));
        // 50 ms later the tracking fault ends (end exclusive), the NaN one runs on
        assert!(f.expire(1_000 + 50_000_000 - 1).is_empty());
        assert_eq!(f.expire(1_000 + 50_000_000).len(), 1);
        let mut s = sample();
        f.apply_frame(&mut s);
        assert!(s.bodies[0].tracked);
        assert!(s.bodies[1].position[0].is_nan());
        assert_eq!(f.expire(1_000 + 100_000_000).len(), 1);
        let mut s = sample();
        f.apply_frame(&mut s);
        assert_eq!(s, sample());
        assert_eq!(f.counters.bodies_altered, 3);
        assert_eq!(f.counters.ended, 2);
    }

    #[test]
    fn frozen_repeats_the_first_pose_and_dropout_drops_frames() {
        let mut f = Faults::default();
        f.inject(spec(FaultKind::Frozen, FAULT_ALL_BODIES, 100), 0)
            .unwrap();
        let first = sample();
        let mut s = first;
        f.apply_frame(&mut s);
        assert_eq!(s, first);
        let mut later = sample();
        later.frame_number = 2;
        later.bodies[1].position = [0.3, 0.0, -2.9];
        f.apply_frame(&mut later);
        assert_eq!(later.bodies, first.bodies, "frozen: the same values again");
        assert_eq!(later.frame_number, 2, "frames still count");
        f.inject(spec(FaultKind::MocapDropout, BODY_TARGET as u8, 10), 0)
            .unwrap();
        let mut s = sample();
        assert!(!f.apply_frame(&mut s), "a dropout takes every body");
        assert_eq!(f.counters.frames_dropped, 1);
    }

    #[test]
    fn gusts_add_up_on_their_body_and_link_cuts_take_their_vehicle() {
        let mut f = Faults::default();
        let mut g = spec(FaultKind::Gust, BODY_FOLLOWER as u8, 100);
        g.force_n = [0.0, 3.0, 0.0];
        f.inject(g, 0).unwrap();
        f.inject(g, 0).unwrap();
        assert_eq!(f.gust(BODY_FOLLOWER), [0.0, 6.0, 0.0]);
        assert_eq!(f.gust(BODY_TARGET), [0.0; 3]);
        f.inject(spec(FaultKind::LinkCut, BODY_FOLLOWER as u8, 100), 0)
            .unwrap();
        assert!(f.link_cut(BODY_FOLLOWER) && !f.link_cut(BODY_TARGET));
        f.expire(100_000_000);
        assert_eq!(f.gust(BODY_FOLLOWER), [0.0; 3]);
        assert!(!f.link_cut(BODY_FOLLOWER));
    }
}
