//! The one constant of the world the arena flies in.

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;
