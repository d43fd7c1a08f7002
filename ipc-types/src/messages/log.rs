//! What every process says when something goes wrong: its `tracing` warnings and errors, one
//! message per line (`<process>/log`), so a recording and the live view show them beside the
//! data they are about.

use super::BadWireValue;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Bytes of [`LogLine::process`].
pub const LOG_PROCESS_BYTES: usize = 32;
/// Bytes of [`LogLine::target`].
pub const LOG_TARGET_BYTES: usize = 64;
/// Bytes of [`LogLine::file`].
pub const LOG_FILE_BYTES: usize = 64;
/// Bytes of [`LogLine::message`].
pub const LOG_MESSAGE_BYTES: usize = 256;

wire_enum! {
    /// The severity of a [`LogLine`] (the values are Foxglove's `LogLevel`s).
    LogLevel {
        /// A `tracing` WARN event: the process runs on, something needs a look.
        Warn = 3 => "warn",
        /// A `tracing` ERROR event.
        Error = 4 => "error",
    }
}

/// Copies `s` into `dst`, NUL-padded; text beyond `dst` is cut at a character boundary.
/// Returns whether it was cut.
pub fn put_text(dst: &mut [u8], s: &str) -> bool {
    let mut n = s.len().min(dst.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    dst[..n].copy_from_slice(&s.as_bytes()[..n]);
    dst[n..].fill(0);
    n < s.len()
}

/// The text of a NUL-padded field written by [`put_text`] (invalid UTF-8 from a foreign writer
/// reads up to its first bad byte).
pub fn text_of(src: &[u8]) -> &str {
    let end = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    let b = &src[..end];
    match std::str::from_utf8(b) {
        Ok(s) => s,
        // valid_up_to is a boundary, so this slice is valid UTF-8
        Err(e) => std::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
    }
}

/// `perch/v1/<ns>/<process>/log`: one warning or error of a process's `tracing` log.
///
/// Lines are rate-limited by the publisher (perch-common's log layer); `dropped` counts the
/// lines lost since the previous one that got through (over the rate, or a failed publish),
/// so a reader can say "(12 lines dropped)". Text fields are fixed-size, NUL-padded UTF-8,
/// cut at a character boundary: read them with the accessors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[serde(into = "LogLineJson", from = "LogLineJson")]
#[type_name("perch.v1.LogLine")]
#[repr(C)]
pub struct LogLine {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// When the event was logged, CLOCK_MONOTONIC ns.
    pub event_ns: u64,
    /// The line in `file` (0: not known).
    pub line: u32,
    /// Lines of this process lost since the previous line that was published.
    pub dropped: u32,
    /// [`LogLevel`] as `u8`.
    pub level: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
    /// The process, e.g. `mocap`.
    pub process: [u8; LOG_PROCESS_BYTES],
    /// The event's target (the Rust module path, e.g. `perch_mocap::run`).
    pub target: [u8; LOG_TARGET_BYTES],
    /// The source file of the event (empty: not known).
    pub file: [u8; LOG_FILE_BYTES],
    /// The message and its fields, as the process's stderr line shows them.
    pub message: [u8; LOG_MESSAGE_BYTES],
}

impl Default for LogLine {
    fn default() -> Self {
        Self {
            seq: 0,
            publish_ns: 0,
            event_ns: 0,
            line: 0,
            dropped: 0,
            level: LogLevel::Warn as u8,
            _pad: [0; 7],
            process: [0; LOG_PROCESS_BYTES],
            target: [0; LOG_TARGET_BYTES],
            file: [0; LOG_FILE_BYTES],
            message: [0; LOG_MESSAGE_BYTES],
        }
    }
}

impl LogLine {
    /// A line of `process` at `level` (sequence and publish time left 0 for the publisher).
    pub fn new(level: LogLevel, process: &str, target: &str, message: &str) -> Self {
        let mut l = Self {
            level: level as u8,
            ..Self::default()
        };
        put_text(&mut l.process, process);
        put_text(&mut l.target, target);
        put_text(&mut l.message, message);
        l
    }
    /// Sets the source location.
    pub fn with_location(mut self, file: &str, line: u32) -> Self {
        put_text(&mut self.file, file);
        self.line = line;
        self
    }
    /// The severity (an error for a byte that is no [`LogLevel`]).
    pub fn level(&self) -> Result<LogLevel, BadWireValue> {
        LogLevel::try_from(self.level)
    }
    /// The process.
    pub fn process(&self) -> &str {
        text_of(&self.process)
    }
    /// The target.
    pub fn target(&self) -> &str {
        text_of(&self.target)
    }
    /// The source file (empty: not known).
    pub fn file(&self) -> &str {
        text_of(&self.file)
    }
    /// The message.
    pub fn message(&self) -> &str {
        text_of(&self.message)
    }
}

/// The JSON form of a [`LogLine`]: its text fields as strings.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LogLineJson {
    seq: u64,
    publish_ns: u64,
    event_ns: u64,
    line: u32,
    dropped: u32,
    level: u8,
    process: String,
    target: String,
    file: String,
    message: String,
}

impl From<LogLine> for LogLineJson {
    fn from(l: LogLine) -> Self {
        Self {
            seq: l.seq,
            publish_ns: l.publish_ns,
            event_ns: l.event_ns,
            line: l.line,
            dropped: l.dropped,
            level: l.level,
            process: l.process().to_string(),
            target: l.target().to_string(),
            file: l.file().to_string(),
            message: l.message().to_string(),
        }
    }
}

impl From<LogLineJson> for LogLine {
    fn from(j: LogLineJson) -> Self {
        let mut l = Self {
            seq: j.seq,
            publish_ns: j.publish_ns,
            event_ns: j.event_ns,
            line: j.line,
            dropped: j.dropped,
            level: j.level,
            ..Self::default()
        };
        put_text(&mut l.process, &j.process);
        put_text(&mut l.target, &j.target);
        put_text(&mut l.file, &j.file);
        put_text(&mut l.message, &j.message);
        l
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn text_is_cut_on_a_character_boundary() {
        let mut b = [0u8; 4];
        assert!(!put_text(&mut b, "abcd"));
        assert_eq!(text_of(&b), "abcd");
        // "é" is two bytes: the third and fourth byte would split the second one
        assert!(put_text(&mut b, "aéé"));
        assert_eq!(text_of(&b), "aé");
        assert_eq!(b[3], 0);
        // a shorter text clears what a longer one left
        assert!(!put_text(&mut b, "x"));
        assert_eq!(text_of(&b), "x");
        let long = "ü".repeat(200);
        let l = LogLine::new(LogLevel::Error, "guidance", "t", &long);
        assert_eq!(l.message().len(), LOG_MESSAGE_BYTES);
        assert!(long.starts_with(l.message()));
        let l = LogLine::new(LogLevel::Warn, &"p".repeat(40), "t", "m");
        assert_eq!(l.process().len(), LOG_PROCESS_BYTES);
    }

    #[test]
    fn foreign_bytes_read_up_to_the_first_bad_one() {
        let mut b = [0u8; 8];
        b[..3].copy_from_slice(b"ok\xff");
        assert_eq!(text_of(&b), "ok");
    }

    #[test]
    fn json_round_trip_and_accessors() {
        let l = LogLine {
            seq: 3,
            dropped: 12,
            ..LogLine::new(LogLevel::Warn, "mocap", "perch_mocap::run", "no frames")
        }
        .with_location("procs/mocap/src/run.rs", 42);
        let v = serde_json::to_value(l).unwrap();
        assert_eq!(v["process"], "mocap");
        assert_eq!(v["message"], "no frames");
        assert_eq!(v["level"], 3);
        let back: LogLine = serde_json::from_value(v).unwrap();
        assert_eq!(back, l);
        assert_eq!(back.level().unwrap(), LogLevel::Warn);
        assert_eq!(back.file(), "procs/mocap/src/run.rs");
        assert_eq!(std::mem::size_of::<LogLine>() % 8, 0);
    }
}
