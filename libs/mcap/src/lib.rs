//! # perch-mcap: perch's recordings, written, read back and plotted
//!
//! A recording is an MCAP file: one channel per perch service (`/mocap/frame`,
//! `/guidance/setpoint`, ...: [`channel_name`] drops the `perch/v1/<ns>` prefix, the full
//! service name is in each channel's metadata `service`), JSON messages under a JSON schema
//! inferred from each type ([`json_schema`]), log time = the message's `publish_ns` (the
//! receive time when it has none); beside them the Foxglove well-known channels derived from
//! the samples (`/tf`, `/scene`, `/path/reference`, `/path/follower`, `/log`: see
//! `perch-channels`), so a recording opens in Foxglove's 3D panel. Gaps are counted on each
//! channel's `seq` ([`SeqTracker`]) and written in each file's `perch.recorder` metadata
//! record ([`METADATA_NAME`]).
//!
//! The pieces: [`Sink`] writes (no IPC: the recorder process feeds it from iceoryx2, tests and
//! tools from plain values), [`read_recording`] reads back (the mocap process's replay of a
//! recording, the supervisor's `report`), [`plot`] draws the paper's figures (Giuri et al.,
//! Figs. 2, 5-10) from a recording.
//!
//! ```
//! use perch_ipc::{MocapFrame, Topic};
//! use perch_mcap::{read_recording, Sink, SinkConfig};
//!
//! let dir = std::env::temp_dir().join(format!("perch-rec-doc-{}", std::process::id()));
//! let cfg = SinkConfig { output_dir: dir.clone(), ..Default::default() };
//! let mut sink = Sink::create(&cfg, "doc").unwrap();
//! for seq in [1, 2, 4] {
//!     let f = MocapFrame { seq, publish_ns: seq * 10_000_000, ..Default::default() };
//!     sink.record(Topic::Frame, &f, 0).unwrap();
//! }
//! let totals = sink.finish();
//! assert_eq!((totals.messages, totals.missing), (3, 1)); // seq 3 never came
//! let rec = read_recording(&totals.files[0]).unwrap();
//! let frames = rec.messages("/mocap/frame");
//! assert_eq!(frames.len(), 3);
//! assert_eq!(frames[2].log_ns, 40_000_000);
//! assert_eq!(rec.channel("/mocap/frame").unwrap().schema_encoding, "jsonschema");
//! assert_eq!(rec.recorder_metadata().unwrap()["gaps:/mocap/frame"], "1");
//! # std::fs::remove_dir_all(dir).ok();
//! ```
//!
//! ## Decisions
//! - Channel names drop the `perch/v1/<ns>` prefix (the namespace is in the file metadata), so
//!   plots and tools find `/guidance/setpoint` in any namespace.
//! - JSON schemas are inferred from each type's JSON form (fields, integer/number, array
//!   lengths), so they cannot drift from the contract; floats are `number | null` because
//!   serde_json writes NaN as null.
//! - Gaps: a sequence that goes back is a publisher restart or swap (counted as a restart; the
//!   new publisher's samples before the first one seen count as missing); samples before the
//!   writer's first are not gaps. Operator requests carry a request id, not a publisher
//!   sequence: they are recorded and counted but not gap-checked.
//! - Rotation: by size ([`SinkConfig::rotate_bytes`], checked after each message, chunks
//!   capped at half the limit) and per landing (a setpoint whose phase enters `landing` from
//!   anything but `hold` starts a new file, so a resumed landing stays in its file). Files are
//!   named `perch-<ns>-<UTC start>-<NNN>.mcap`.
//! - A file cut short (a killed writer) is read up to its end and said to be truncated
//!   ([`Recording::truncated`]); the figures are drawn from what it holds.
//! - The file metadata `realtime_minus_monotonic_ns` maps log times (CLOCK_MONOTONIC) to the
//!   wall clock.

pub mod plot;
mod read;
mod sink;

pub use perch_channels::{
    channel_name, json_schema, recorded_channels, ChannelSpec, Geometry, Recordable, SeqEvent,
    SeqTracker, WellKnown, WELL_KNOWN,
};
pub use plot::{plot, plot_with, PlotError, PlotOptions, PlotSummary, PlottedFigure, Window};
pub use read::{read_recording, ReadError, RecordedChannel, RecordedMessage, Recording};
pub use sink::{
    ChannelTotals, CloseReason, FileEvent, Sink, SinkConfig, SinkError, SinkTotals, METADATA_NAME,
    RETRY_NS,
};
