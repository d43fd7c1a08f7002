//! The law a landing flies: one of the three, chosen by configuration or by the operator.

use crate::jerk::JerkLimited;
use crate::laws::{BangBang, BangZeroBang, Bounds, Law, RefState};
use perch_ipc::Law as WireLaw;

/// One of the laws, chosen by configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyLaw {
    /// Bang-bang.
    BangBang(BangBang),
    /// Bang-zero-bang.
    BangZeroBang(BangZeroBang),
    /// Jerk-limited time-optimal (beyond the paper).
    JerkLimited(JerkLimited),
}

impl Law for AnyLaw {
    fn kind(&self) -> WireLaw {
        match self {
            AnyLaw::BangBang(l) => l.kind(),
            AnyLaw::BangZeroBang(l) => l.kind(),
            AnyLaw::JerkLimited(l) => l.kind(),
        }
    }
    fn bounds(&self) -> Bounds {
        match self {
            AnyLaw::BangBang(l) => l.bounds(),
            AnyLaw::BangZeroBang(l) => Law::bounds(l),
            AnyLaw::JerkLimited(l) => Law::bounds(l),
        }
    }
    fn want(&self, s: &RefState, dt: f64) -> f64 {
        match self {
            AnyLaw::BangBang(l) => l.want(s, dt),
            AnyLaw::BangZeroBang(l) => l.want(s, dt),
            AnyLaw::JerkLimited(l) => l.want(s, dt),
        }
    }
    fn step(&self, s: &mut RefState, dt: f64) -> f64 {
        match self {
            AnyLaw::BangBang(l) => l.step(s, dt),
            AnyLaw::BangZeroBang(l) => l.step(s, dt),
            AnyLaw::JerkLimited(l) => Law::step(l, s, dt),
        }
    }
    fn hold(&self, s: &mut RefState, dt: f64) -> f64 {
        match self {
            AnyLaw::BangBang(l) => l.hold(s, dt),
            AnyLaw::BangZeroBang(l) => l.hold(s, dt),
            AnyLaw::JerkLimited(l) => Law::hold(l, s, dt),
        }
    }
}
