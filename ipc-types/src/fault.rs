//! What makes an [`ArenaFault`] valid: the rules the simulated arena applies and a tool checks
//! before it sends one (`perch fault`), in one place.

use crate::{ArenaFault, FaultKind, BODY_FOLLOWER, FAULT_ALL_BODIES, VEHICLES};

/// The longest fault accepted, ms (a minute: longer is a different test).
pub const MAX_FAULT_MS: u32 = 60_000;
/// The largest gust accepted, N per axis (about 7 times ANT-R's weight).
pub const MAX_GUST_N: f64 = 50.0;

/// A fault to inject: an [`ArenaFault`] request decoded (its kind a [`FaultKind`]), without the
/// request's id and time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// What.
    pub kind: FaultKind,
    /// On which body / vehicle ([`crate::BODY_TARGET`], [`BODY_FOLLOWER`] or
    /// [`FAULT_ALL_BODIES`]; a dropout takes every body whatever this says).
    pub body: u8,
    /// For how long, ms.
    pub duration_ms: u32,
    /// A gust's force, NED, N.
    pub force_n: [f64; 3],
}

/// Why a fault is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// The kind byte is not a [`FaultKind`].
    #[error("fault kind {0} is unknown (mismatched binaries?)")]
    Kind(u8),
    /// The body is not 0, 1 or 255.
    #[error("fault body {0} is not 0 (target), 1 (follower) or 255 (all)")]
    Body(u8),
    /// A gust on every body at once is not a gust.
    #[error("a gust acts on one body (0 or 1), not on all")]
    GustOnAll,
    /// Zero or longer than [`MAX_FAULT_MS`].
    #[error("fault duration {0} ms is not within 1..={MAX_FAULT_MS} ms")]
    Duration(u32),
    /// A gust force not finite or beyond [`MAX_GUST_N`] on an axis, or a force on another kind.
    #[error("gust force {0:?} N is not finite or beyond {MAX_GUST_N} N on an axis")]
    Force([f64; 3]),
}

impl FaultSpec {
    /// The spec of a request, validated.
    pub fn from_request(r: &ArenaFault) -> Result<Self, FaultError> {
        let kind = FaultKind::try_from(r.kind).map_err(|_| FaultError::Kind(r.kind))?;
        let spec = FaultSpec {
            kind,
            body: r.body,
            duration_ms: r.duration_ms,
            force_n: r.force_n,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks the body, the duration and the force.
    pub fn validate(&self) -> Result<(), FaultError> {
        if self.body as usize >= VEHICLES && self.body != FAULT_ALL_BODIES {
            return Err(FaultError::Body(self.body));
        }
        if self.kind == FaultKind::Gust && self.body == FAULT_ALL_BODIES {
            return Err(FaultError::GustOnAll);
        }
        if self.duration_ms == 0 || self.duration_ms > MAX_FAULT_MS {
            return Err(FaultError::Duration(self.duration_ms));
        }
        let bad = self
            .force_n
            .iter()
            .any(|f| !f.is_finite() || f.abs() > MAX_GUST_N);
        // exactly zero: a force on another kind is a mistake of the caller's
        #[allow(clippy::float_cmp)]
        let stray = self.kind != FaultKind::Gust && self.force_n.iter().any(|f| *f != 0.0);
        if bad || stray {
            return Err(FaultError::Force(self.force_n));
        }
        Ok(())
    }

    /// True when this fault acts on body / vehicle `i` (a dropout acts on every body).
    pub fn acts_on(&self, i: usize) -> bool {
        self.kind == FaultKind::MocapDropout
            || self.body == FAULT_ALL_BODIES
            || self.body as usize == i
    }
}

/// The default body of a kind: the follower for a gust, every body otherwise.
pub fn default_body(kind: FaultKind) -> u8 {
    if kind == FaultKind::Gust {
        BODY_FOLLOWER as u8
    } else {
        FAULT_ALL_BODIES
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kind: FaultKind, body: u8, ms: u32) -> FaultSpec {
        FaultSpec {
            kind,
            body,
            duration_ms: ms,
            force_n: [0.0; 3],
        }
    }

    #[test]
    fn bad_specs_say_why() {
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
            assert_eq!(s.validate(), Err(e));
        }
        let mut g = spec(FaultKind::Gust, 1, 10);
        g.force_n = [f64::NAN, 0.0, 0.0];
        assert!(matches!(g.validate(), Err(FaultError::Force(_))));
        g.force_n = [MAX_GUST_N + 0.1, 0.0, 0.0];
        assert!(matches!(g.validate(), Err(FaultError::Force(_))));
        g.force_n = [MAX_GUST_N, 0.0, 0.0]; // the boundary passes
        assert_eq!(g.validate(), Ok(()));
        let mut n = spec(FaultKind::NanPose, 1, 10);
        n.force_n = [1.0, 0.0, 0.0];
        assert!(matches!(n.validate(), Err(FaultError::Force(_))));
    }

    #[test]
    fn a_gust_defaults_to_the_follower_and_a_dropout_takes_every_body() {
        assert_eq!(default_body(FaultKind::Gust), BODY_FOLLOWER as u8);
        assert_eq!(default_body(FaultKind::LinkCut), FAULT_ALL_BODIES);
        let d = spec(FaultKind::MocapDropout, 0, 10);
        assert!(d.acts_on(0) && d.acts_on(1));
        let t = spec(FaultKind::TrackingLost, 0, 10);
        assert!(t.acts_on(0) && !t.acts_on(1));
        let all = spec(FaultKind::Frozen, FAULT_ALL_BODIES, 10);
        assert!(all.acts_on(0) && all.acts_on(1));
    }
}
