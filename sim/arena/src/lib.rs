//! placeholder: the arena helper writes this crate
