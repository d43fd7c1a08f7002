//! Replay of perch's own recordings: the `mocap/frame` channel of an MCAP file written by
//! perch-recorder (read with perch-mcap's [`perch_mcap::read_recording`]), frame by frame at the
//! recorded pace or as fast as possible, once or in a loop.
//!
//! A replayed frame is what mocap published then, moved to now: its receive time becomes the
//! time it is handed out and its capture time keeps its recorded age (receive - capture), so
//! guidance and safety see the same ages as live; `seq` and `publish_ns` are the outlet's, as
//! for any frame. Poses, velocities, validity, ids and frame numbers are as recorded.

use crate::pace::{Due, Event, Pace, Schedule};
use perch_common::now_ns;
use perch_ipc::{MocapFrame, Topic};
use std::path::{Path, PathBuf};

/// A perch recording could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file is not a readable recording.
    #[error(transparent)]
    Read(#[from] perch_mcap::ReadError),
    /// The recording has no mocap frame to replay (or is no MCAP at all).
    #[error("{path} holds no {topic} message to replay (channels: {channels}){why}")]
    NoFrames {
        /// The file.
        path: PathBuf,
        /// The MCAP topic looked for.
        topic: String,
        /// The channels it has, with their message counts.
        channels: String,
        /// Why reading stopped early, if it did ("" otherwise).
        why: String,
    },
    /// No message of the channel is a MocapFrame.
    #[error("{path}: none of the {count} {topic} messages is a MocapFrame (the first: {cause})")]
    NotFrames {
        /// The file.
        path: PathBuf,
        /// The MCAP topic.
        topic: String,
        /// Its messages.
        count: usize,
        /// Why the first one did not read.
        cause: String,
    },
}

/// Replays the `mocap/frame` channel of a perch recording.
#[derive(Debug)]
pub struct RecordingSource {
    path: PathBuf,
    frames: Vec<MocapFrame>,
    schedule: Schedule,
    skipped: usize,
    truncated: Option<String>,
}

impl RecordingSource {
    /// Loads the frames of `path` (messages that are not MocapFrames are skipped, counted and
    /// logged; a recording cut short by a killed recorder replays what it holds, logged).
    pub fn open(path: impl AsRef<Path>, pace: Pace, looping: bool) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_path_buf();
        let rec = perch_mcap::read_recording(&path)?;
        let topic = perch_mcap::channel_name(Topic::Frame);
        let messages = rec.messages(&topic);
        if messages.is_empty() {
            let channels: Vec<String> = rec
                .channels
                .iter()
                .map(|c| format!("{} ({})", c.topic, c.messages.len()))
                .collect();
            return Err(RecordingError::NoFrames {
                path,
                topic,
                channels: if channels.is_empty() {
                    "none".into()
                } else {
                    channels.join(", ")
                },
                why: rec
                    .truncated
                    .map(|t| format!("; reading stopped: {t}"))
                    .unwrap_or_default(),
            });
        }
        let mut frames = Vec::with_capacity(messages.len());
        let mut first_error = None;
        for m in messages {
            match serde_json::from_value::<MocapFrame>(m.value.clone()) {
                Ok(f) => frames.push(f),
                Err(e) => {
                    first_error.get_or_insert_with(|| e.to_string());
                }
            }
        }
        let skipped = messages.len() - frames.len();
        if frames.is_empty() {
            return Err(RecordingError::NotFrames {
                path,
                topic,
                count: messages.len(),
                cause: first_error.unwrap_or_default(),
            });
        }
        if let Some(e) = &first_error {
            tracing::warn!(
                skipped,
                "{}: {skipped} {topic} messages are not MocapFrames, skipped (the first: {e})",
                path.display()
            );
        }
        if let Some(t) = &rec.truncated {
            tracing::warn!(
                "{} ends early ({t}): replaying what it holds",
                path.display()
            );
        }
        let schedule = Schedule::new(frames.iter().map(|f| f.receive_ns), pace, looping);
        Ok(Self {
            path,
            frames,
            schedule,
            skipped,
            truncated: rec.truncated,
        })
    }

    /// The recording.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Frames to replay.
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    /// True when there is no frame (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// The recorded frames, as they were published.
    pub fn frames(&self) -> &[MocapFrame] {
        &self.frames
    }
    /// Messages of the channel that were not MocapFrames.
    pub fn skipped(&self) -> usize {
        self.skipped
    }
    /// Why the recording ended early, if it did.
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }
    /// From the first frame's receive time to the last's, ns.
    pub fn span_ns(&self) -> u64 {
        self.schedule.span_ns()
    }
    /// Completed passes.
    pub fn loops(&self) -> u64 {
        self.schedule.loops()
    }

    /// The next frame once its time has come, moved to now (at most [`crate::POLL`] of
    /// sleep per call).
    pub fn poll(&mut self) -> Event<'_> {
        match self.schedule.poll() {
            Due::End => Event::End,
            Due::Idle => Event::Idle,
            Due::Item(i) => Event::Frame(moved_to(&self.frames[i], now_ns())),
        }
    }
}

/// `f` as if received at `receive_ns`: the capture time keeps its recorded age, `seq` and
/// `publish_ns` are cleared for the outlet.
pub fn moved_to(f: &MocapFrame, receive_ns: u64) -> MocapFrame {
    // (a struct update `..*f` here could trip a rustc 1.95 ICE: fields one by one)
    let mut out = *f;
    out.seq = 0;
    out.publish_ns = 0;
    out.receive_ns = receive_ns;
    out.capture_ns = receive_ns.saturating_sub(f.receive_ns.saturating_sub(f.capture_ns));
    out
}
