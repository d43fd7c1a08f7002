//! # perch-recorder: every sample of the pipeline into MCAP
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
//! counted on each channel's `seq`, logged, and written in each file's
//! `perch.recorder` metadata record and the `summary` line at exit.
//!
//! The recording format (the writer [`Sink`], the reader, the figures) is perch-mcap's; this
//! crate is the process around it: [`RecorderConfig`] (the `[recorder]` section, turned into
//! the sink's [`SinkConfig`] by [`RecorderConfig::sink_config`]), [`run`] (the iceoryx2
//! subscribers and the event loop), and `src/main.rs` only parses the command line.
//!
//! [`Sink`]: perch_mcap::Sink
//! [`SinkConfig`]: perch_mcap::SinkConfig
//!
//! ```
//! use perch_recorder::RecorderConfig;
//!
//! // an absent [recorder] section: recordings/, one file per landing, no size limit, zstd
//! let sink = RecorderConfig::default().sink_config();
//! assert_eq!(sink, perch_mcap::SinkConfig::default());
//! let half = RecorderConfig { rotate_mb: 0.5, compression: "none".into(), ..Default::default() };
//! let sink = half.sink_config();
//! assert_eq!((sink.rotate_bytes, sink.zstd), (512 * 1024, false));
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
//!   killed recorder loses at most a second; perch-mcap's `read_recording` reads such a file
//!   up to its end and says it is truncated) and the stats are published (`recorder/stats`).
//! - The channel names, the schemas, the gap counting, the rotation (by size: `rotate_mb`;
//!   per landing: `rotate_per_landing`) and the file metadata are perch-mcap's (see its
//!   decisions); samples published before the recorder joined are not gaps. Each new file is
//!   announced on stdout as `recording PATH`.

mod config;
mod process;

pub use config::{InvalidValue, LoadError, RecorderConfig};
pub use process::{run, RunError, RECORDER_BUFFER};
