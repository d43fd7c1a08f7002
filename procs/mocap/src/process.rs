//! One datagram in, at most one [`MocapFrame`] out: decode, check the frame sequence, map.
//! Pure (the receive time is an argument), so the live and replay paths, the tests and the
//! binary all share it.

use crate::convert::{FrameMapper, TimeSource};
use perch_ipc::MocapFrame;
use perch_natnet::{self as natnet, message_id, DecodeError, Message, NatNetVersion, Rejections};

/// A backwards jump in frame numbers of more than this is a restart of the stream (Motive
/// or the sender restarted, a take looped, a replay looped); smaller ones are late or repeated
/// datagrams. UDP reordering on a LAN stays within a frame or two; 10 frames (0.1 s at 100 Hz)
/// bounds what a restart right after a start can hold back.
pub const RESTART_JUMP: i64 = 10;

/// Forward jumps of more than this many frames (over 4 minutes at 360 Hz) are a renumbering
/// (a Motive restart, a hostile or broken number), counted as a restart and not as gaps: a
/// few such frames must not inflate `gaps` by billions.
pub const FORWARD_JUMP_MAX: i64 = 100_000;

/// What the processor counted since it started (the `mocap` stats counters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Datagrams handed in.
    pub datagrams: u64,
    /// Frames decoded and published.
    pub frames: u64,
    /// Datagrams that did not decode (logged, never fatal).
    pub malformed: u64,
    /// The same, by kind of [`DecodeError`] (in the exit log and the run summary).
    pub rejected: Rejections,
    /// Frames missing between consecutive frame numbers (a frame number step of k > 1 counts
    /// k - 1; Motive's stream decimation shows up here too).
    pub gaps: u64,
    /// Frames whose number equals the last one (repeated): not published.
    pub duplicates: u64,
    /// Frames older than the last one, within [`RESTART_JUMP`] (late, out of order): not
    /// published, so an older pose never overwrites a newer one on the latest-value topic.
    pub out_of_order: u64,
    /// Backwards jumps of more than [`RESTART_JUMP`] frames: the velocity history is reset.
    pub restarts: u64,
    /// Valid NatNet messages that are not frames (SERVERINFO, MODELDEF, ...): not published.
    pub other: u64,
    /// Frames dropped because no decoder version is known yet (`natnet_version = "auto"`
    /// before SERVERINFO, or Motive's version unsupported): never decoded by a guess.
    pub unversioned: u64,
    /// Frames whose capture time came from the echo clock offset.
    pub timed_echo: u64,
    /// Frames whose capture time came from the reported latency (receive - latency).
    pub timed_latency: u64,
}

impl Counters {
    /// The counters as the stats message carries them.
    pub fn as_stats(&self) -> [(&'static str, u64); 11] {
        [
            ("datagrams", self.datagrams),
            ("frames", self.frames),
            ("malformed", self.malformed),
            ("gaps", self.gaps),
            ("duplicates", self.duplicates),
            ("out-of-order", self.out_of_order),
            ("restarts", self.restarts),
            ("other", self.other),
            ("unversioned", self.unversioned),
            ("timed-echo", self.timed_echo),
            ("timed-latency", self.timed_latency),
        ]
    }
}

/// The outcome of one datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A frame to publish (`seq` and `publish_ns` still 0).
    Frame(MocapFrame),
    /// A frame not newer than the last one (repeated or out of order): counted, not published.
    Duplicate {
        /// Its frame number.
        frame_number: i32,
        /// The last frame number published.
        last: i32,
    },
    /// A valid message that is not a frame.
    Other {
        /// Its message id.
        id: u16,
        /// The server's clock, when the message was a 3.0+ SERVERINFO.
        clock_hz: Option<u64>,
    },
    /// The datagram did not decode.
    Malformed(DecodeError),
    /// A frame while no decoder version is known: counted, not decoded.
    Unversioned,
}

/// Decodes datagrams of one NatNet version and maps their frames.
#[derive(Debug, Clone)]
pub struct Processor {
    version: Option<NatNetVersion>,
    mapper: FrameMapper,
    last_frame: Option<i32>,
    counters: Counters,
    models_changed: bool,
}

impl Processor {
    /// A processor for `version` frames, mapped by `mapper`.
    pub fn new(version: NatNetVersion, mapper: FrameMapper) -> Self {
        Self {
            version: Some(version),
            mapper,
            last_frame: None,
            counters: Counters::default(),
            models_changed: false,
        }
    }
    /// A processor that decodes nothing until [`Processor::set_version`] (`"auto"`).
    pub fn unversioned(mapper: FrameMapper) -> Self {
        Self {
            version: None,
            ..Self::new(NatNetVersion::V3_0, mapper)
        }
    }
    /// The decoder version (`None`: frames are counted as unversioned).
    pub fn version(&self) -> Option<NatNetVersion> {
        self.version
    }
    /// Changes the decoder version (from SERVERINFO).
    pub fn set_version(&mut self, version: Option<NatNetVersion>) {
        self.version = version;
    }
    /// True once after a frame said Motive's tracked models changed (frame params bit 1):
    /// time to ask for MODELDEF again.
    pub fn take_models_changed(&mut self) -> bool {
        std::mem::take(&mut self.models_changed)
    }
    /// The counters so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// The mapper (to change its clock).
    pub fn mapper_mut(&mut self) -> &mut FrameMapper {
        &mut self.mapper
    }

    /// The frame-sequence checks of frame number `n`: `Some` (not newer: counted, not
    /// published) or `None` (new: gaps and restarts counted, `frames` counted).
    fn sequence(&mut self, n: i32) -> Option<Outcome> {
        if let Some(last) = self.last_frame {
            let step = n as i64 - last as i64;
            if step <= 0 && -step <= RESTART_JUMP {
                if step == 0 {
                    self.counters.duplicates += 1;
                } else {
                    self.counters.out_of_order += 1;
                }
                return Some(Outcome::Duplicate {
                    frame_number: n,
                    last,
                });
            }
            if !(0..=FORWARD_JUMP_MAX).contains(&step) {
                self.counters.restarts += 1;
                self.mapper.reset();
            } else if step > 1 {
                self.counters.gaps += (step - 1) as u64;
            }
        }
        self.last_frame = Some(n);
        self.counters.frames += 1;
        None
    }

    /// Handles a frame replayed from a perch recording (already decoded and mapped): counted
    /// as a datagram and put through the same frame-sequence checks as a live one.
    pub fn replayed(&mut self, frame: MocapFrame) -> Outcome {
        self.counters.datagrams += 1;
        match self.sequence(frame.frame_number as i32) {
            Some(d) => d,
            None => Outcome::Frame(frame),
        }
    }

    fn reject(&mut self, e: DecodeError) -> Outcome {
        self.counters.malformed += 1;
        self.counters.rejected.add(&e);
        Outcome::Malformed(e)
    }

    /// Handles one datagram received at `receive_ns`.
    pub fn process(&mut self, datagram: &[u8], receive_ns: u64) -> Outcome {
        self.counters.datagrams += 1;
        let is_frame = natnet::peek_message_id(datagram) == Some(message_id::FRAMEOFDATA);
        let Some(version) = self.version else {
            if is_frame {
                self.counters.unversioned += 1;
                return Outcome::Unversioned;
            }
            // any other message decodes the same in every version but MODELDEF
            return match natnet::decode(datagram, NatNetVersion::V3_0) {
                Ok(_) => {
                    self.counters.other += 1;
                    Outcome::Other {
                        id: natnet::peek_message_id(datagram).unwrap_or(u16::MAX),
                        clock_hz: None,
                    }
                }
                Err(e) => self.reject(e),
            };
        };
        let frame = if is_frame {
            natnet::decode_frame(datagram, version)
        } else {
            match natnet::decode(datagram, version) {
                Ok(Message::FrameOfData(f)) => Ok(*f),
                Ok(m) => {
                    self.counters.other += 1;
                    let (id, clock_hz) = match &m {
                        Message::ServerInfo(s) => (
                            message_id::SERVERINFO,
                            s.stream.as_ref().map(|s| s.clock_hz),
                        ),
                        Message::Other { id, .. } => (*id, None),
                        Message::Connect(_) => (message_id::CONNECT, None),
                        Message::RequestModelDef => (message_id::REQUEST_MODELDEF, None),
                        Message::ModelDef(_) => (message_id::MODELDEF, None),
                        Message::EchoRequest { .. } => (message_id::ECHOREQUEST, None),
                        Message::EchoResponse { .. } => (message_id::ECHORESPONSE, None),
                        Message::Discovery(_) => (message_id::DISCOVERY, None),
                        Message::FrameOfData(_) => (message_id::FRAMEOFDATA, None),
                    };
                    return Outcome::Other { id, clock_hz };
                }
                Err(e) => Err(e),
            }
        };
        let frame = match frame {
            Ok(f) => f,
            Err(e) => return self.reject(e),
        };
        if let Some(d) = self.sequence(frame.frame_number) {
            return d;
        }
        if frame.params.is_some_and(|p| p & 0x02 != 0) {
            self.models_changed = true;
        }
        let out = self.mapper.map(&frame, receive_ns);
        match self.mapper.last_time_source() {
            TimeSource::Echo => self.counters.timed_echo += 1,
            TimeSource::Latency => self.counters.timed_latency += 1,
            TimeSource::Receive => {}
        }
        Outcome::Frame(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_natnet::{encode_frame, FrameOfData, UpAxis};

    fn dgram(n: i32) -> Vec<u8> {
        encode_frame(&FrameOfData::empty(n), NatNetVersion::V3_0).expect("encodes")
    }

    #[test]
    fn a_forward_jump_beyond_the_limit_is_a_restart_not_billions_of_gaps() {
        let mut p = Processor::new(NatNetVersion::V3_0, FrameMapper::new(1, 2, UpAxis::Y, 0));
        assert!(matches!(p.process(&dgram(1), 1), Outcome::Frame(_)));
        assert!(matches!(
            p.process(&dgram(i32::MAX - 5), 2),
            Outcome::Frame(_)
        ));
        assert!(matches!(p.process(&dgram(3), 3), Outcome::Frame(_)));
        assert!(matches!(p.process(&dgram(103), 4), Outcome::Frame(_)));
        let c = p.counters();
        assert_eq!((c.gaps, c.restarts), (99, 2), "{c:?}");
    }

    #[test]
    fn counts_gaps_duplicates_restarts_and_malformed() {
        let mut p = Processor::new(NatNetVersion::V3_0, FrameMapper::new(1, 2, UpAxis::Y, 0));
        assert!(matches!(p.process(&dgram(100), 1), Outcome::Frame(_)));
        assert!(matches!(p.process(&dgram(101), 2), Outcome::Frame(_)));
        assert!(matches!(p.process(&dgram(104), 3), Outcome::Frame(_))); // 2 missing
        assert!(matches!(
            p.process(&dgram(104), 4),
            Outcome::Duplicate { .. }
        ));
        assert!(matches!(
            p.process(&dgram(103), 5),
            Outcome::Duplicate { .. }
        ));
        assert!(matches!(p.process(&[7, 0, 9], 6), Outcome::Malformed(_)));
        assert!(matches!(
            p.process(&dgram(94), 7),
            Outcome::Duplicate { .. }
        )); // 10 back
        assert!(matches!(p.process(&dgram(1), 8), Outcome::Frame(_))); // restart
        let c = p.counters();
        assert_eq!(c.rejected.get("truncated"), 1, "{c:?}"); // 3 bytes: no header
        assert_eq!(c.rejected.total(), 1);
        assert_eq!(
            c,
            Counters {
                datagrams: 8,
                frames: 4,
                malformed: 1,
                rejected: c.rejected,
                gaps: 2,
                duplicates: 1,
                out_of_order: 2,
                restarts: 1,
                other: 0,
                ..Default::default()
            }
        );
    }

    #[test]
    fn other_messages_are_counted_not_published() {
        let mut p = Processor::new(NatNetVersion::V3_0, FrameMapper::new(1, 2, UpAxis::Y, 0));
        let echo = natnet::encode_echo_request(5);
        assert_eq!(
            p.process(&echo, 1),
            Outcome::Other {
                id: message_id::ECHOREQUEST,
                clock_hz: None
            }
        );
        assert_eq!(p.counters().other, 1);
        assert_eq!(p.counters().frames, 0);
    }
}
