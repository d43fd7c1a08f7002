//! The message types, one file per producer (mocap, guidance, safety, link, the operator's
//! tools, the supervisor, every process's stats and log lines, the simulated arena); this file holds what
//! they share: the vehicle indices, fixed-size names, the wire enumerations' macro and
//! error, and the acknowledgement of a request. See the crate docs for units, frames and time
//! conventions.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Index of the target (carrier) in every two-vehicle array.
pub const BODY_TARGET: usize = 0;

/// Index of the follower (lander) in every two-vehicle array.
pub const BODY_FOLLOWER: usize = 1;

/// The number of vehicles perch flies.
pub const VEHICLES: usize = 2;

/// A short fixed-size, NUL-padded UTF-8 name that can live in shared memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Name {
    bytes: [u8; 24],
}

impl Name {
    /// Builds a name; text beyond 24 bytes is cut at a character boundary.
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; 24];
        let mut n = s.len().min(24);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        bytes[..n].copy_from_slice(&s.as_bytes()[..n]);
        Self { bytes }
    }
    /// The name as text (invalid UTF-8 from a foreign writer reads as `"?"`).
    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|&b| b == 0).unwrap_or(24);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("?")
    }
    /// True when no name was set.
    pub fn is_empty(&self) -> bool {
        self.bytes[0] == 0
    }
}

impl Default for Name {
    fn default() -> Self {
        Self { bytes: [0; 24] }
    }
}

impl<'de> Deserialize<'de> for Name {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(Name::new(&s))
    }
}

impl Serialize for Name {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr => $s:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            /// Every variant, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$v),+];
            /// The lower-case name used in config files, the CLI and JSON.
            pub fn as_str(self) -> &'static str { match self { $($name::$v => $s),+ } }
        }
        impl TryFrom<u8> for $name {
            type Error = $crate::BadWireValue;
            fn try_from(v: u8) -> Result<Self, $crate::BadWireValue> {
                match v { $($n => Ok($name::$v),)+ other => Err($crate::BadWireValue { what: stringify!($name), value: other }) }
            }
        }
        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s { $($s => Ok($name::$v),)+ other => Err(format!(
                    "unknown {} `{}`: expected one of {}", stringify!($name), other,
                    [$($s),+].join(", "))) }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result { f.write_str(self.as_str()) }
        }
    };
}

mod arena;
mod guidance;
mod link;
mod log;
mod mocap;
mod operator;
mod safety;
mod stats;
mod supervisor;

pub use arena::*;
pub use guidance::*;
pub use link::*;
pub use log::*;
pub use mocap::*;
pub use operator::*;
pub use safety::*;
pub use stats::*;
pub use supervisor::*;

/// A `u8` on the wire that is not a value of the enumeration it should be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadWireValue {
    /// The enumeration.
    pub what: &'static str,
    /// The value read.
    pub value: u8,
}

impl std::fmt::Display for BadWireValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} is not a valid {} (mismatched binaries?)",
            self.value, self.what
        )
    }
}

impl std::error::Error for BadWireValue {}

/// The acknowledgement of a request (an [`OperatorRequest`] or an [`ArenaFault`]) whose `id`
/// is `id`, as the `operator_ack` and `fault_ack` fields carry it: its low 32 bits (ids are
/// send times in ns, so two requests share one only 2^32 ns apart to the nanosecond).
pub const fn ack(id: u64) -> u32 {
    id as u32
}
