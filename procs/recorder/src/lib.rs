//! # perch-recorder: every sample of the pipeline into MCAP, and the paper's figures from it
//!
//! The recorder subscribes to every service of a pipeline instance (mocap frames, guidance
//! setpoints, safety verdicts and commands, vehicle status, operator requests, the arena's truth,
//! the supervisor's status and the processes' stats) with its own 256-sample buffers, drains them
//! on every event and on an interval, and writes each sample to an MCAP file: one channel per
//! service (`/mocap/frame`, `/guidance/setpoint`, ...), JSON messages with a JSON schema per
//! channel (Foxglove opens the files), log time = the message's `publish_ns` (the receive time
//! when it has none). Beside them, the Foxglove well-known channels derived from the samples
//! (`/tf`, `/scene`, `/path/reference`, `/path/follower`, `/log`: see `perch-channels`), JSON
//! under the official JSON schemas, so a recording opens in Foxglove's 3D panel. Gaps are
//! counted on each channel's `seq` ([`SeqTracker`]), logged, and written in each file's
//! `perch.recorder` metadata record and the `summary` line at exit.
//!
//! [`plot`] draws the paper's figures (Giuri et al., Figs. 2, 5-10) from a recording: the
//! horizontal distance H_tf against the cone H_b(z_r); the relative set-points u, dz_r^o,
//! z_r^o; the measured relative state (z_r = D_t - D_f, dz_r = vD_t - vD_f) against them; the
//! follower's absolute set-points; phases and safety holds marked.
//!
//! The pieces: [`Sink`] writes (no IPC; tests and tools can write recordings from plain
//! values), [`read_recording`] reads back, [`run`] is the process, and `src/main.rs` only parses
//! the command line.
//!
//! ```
//! use perch_ipc::{MocapFrame, Topic};
//! use perch_recorder::{read_recording, RecorderConfig, Sink};
//!
//! let dir = std::env::temp_dir().join(format!("perch-rec-doc-{}", std::process::id()));
//! let cfg = RecorderConfig { output_dir: dir.clone(), ..Default::default() };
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
//! - One thread: drain, serialise (serde_json) and write (zstd chunks, single-threaded
//!   compression) in the event loop. A 256-sample buffer is 2.56 s of frames at 100 Hz, far
//!   more than a chunk's compression or a file rotation takes; the `lag` figures in the
//!   recorder's stats (receive - publish) show how close it ever came.
//! - Every inlet is drained on every wake-up (a receive on an empty buffer is a few tens of
//!   ns); only the listeners that fired are read. The interval (`interval_ms`, 100 ms) is the
//!   backstop and the shutdown check; once a second the open chunk is flushed to disk (a
//!   killed recorder loses at most a second; [`read_recording`] reads such a file up to its
//!   end and says it is truncated) and the stats are published (`recorder/stats`).
//! - Channel names drop the `perch/v1/<ns>` prefix (the full service name is in each channel's
//!   metadata `service`, the namespace in the file metadata), so plots and tools find
//!   `/guidance/setpoint` in any namespace.
//! - JSON schemas are inferred from each type's JSON form (fields, integer/number, array
//!   lengths), so they cannot drift from the contract; floats are `number | null` because
//!   serde_json writes NaN as null.
//! - Gaps: a sequence that goes back is a publisher restart or swap (counted as a restart; the
//!   new publisher's samples before the first one seen count as missing); samples before the
//!   recorder joined are not gaps. Operator requests carry a request id, not a publisher
//!   sequence: they are recorded and counted but not gap-checked.
//! - Rotation: by size (`rotate_mb`, checked after each message, chunks capped at half the
//!   limit) and per landing (a setpoint whose phase enters `landing` from anything but `hold`
//!   starts a new file, so a resumed landing stays in its file). Files are named
//!   `perch-<ns>-<UTC start>-<NNN>.mcap`; each is announced on stdout as `recording PATH`.
//! - The file metadata `realtime_minus_monotonic_ns` maps log times (CLOCK_MONOTONIC) to the
//!   wall clock.

mod config;
pub mod plot;
mod process;
mod read;
mod sink;

pub use config::{InvalidValue, LoadError, RecorderConfig};
pub use perch_channels::{
    channel_name, json_schema, recorded_channels, ChannelSpec, Geometry, Recordable, SeqEvent,
    SeqTracker, WellKnown, WELL_KNOWN,
};
pub use plot::{plot, plot_with, PlotError, PlotOptions, PlotSummary, PlottedFigure, Window};
pub use process::{run, RunError, RECORDER_BUFFER};
pub use read::{read_recording, ReadError, RecordedChannel, RecordedMessage, Recording};
pub use sink::{ChannelTotals, CloseReason, FileEvent, Sink, SinkError, SinkTotals, METADATA_NAME};
