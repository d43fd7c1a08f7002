//! Reading a recording back: channels, schemas, JSON messages and the recorder's metadata.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Reading a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read the recording {path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// The file is not MCAP (or is damaged before its first message).
    #[error("{path} is not a readable MCAP file: {cause}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// mcap's reason.
        cause: String,
    },
}

/// One message as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// MCAP log time (= the message's publish time), CLOCK_MONOTONIC ns.
    pub log_ns: u64,
    /// The MCAP sequence field (the message's `seq`, truncated to 32 bits; 0 when none).
    pub sequence: u32,
    /// The message, as JSON (NaN and infinities read as null).
    pub value: serde_json::Value,
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedChannel {
    /// The MCAP topic, e.g. `/mocap/frame`.
    pub topic: String,
    /// The message encoding (`json`).
    pub message_encoding: String,
    /// The schema's name, e.g. `perch.v1.MocapFrame` (empty without a schema).
    pub schema_name: String,
    /// The schema's encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The schema itself.
    pub schema: String,
    /// Its messages, in file order.
    pub messages: Vec<RecordedMessage>,
}

/// A whole recording in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Where it was read from.
    pub path: PathBuf,
    /// The channels (sorted by topic).
    pub channels: Vec<RecordedChannel>,
    /// The metadata records, by name (the recorder writes `perch.recorder`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// `None` when the file is complete; else why reading stopped early (e.g. the recorder was
    /// killed before it could finish the file: the messages before that are kept).
    pub truncated: Option<String>,
}

impl Recording {
    /// The channel of an MCAP topic.
    pub fn channel(&self, topic: &str) -> Option<&RecordedChannel> {
        self.channels.iter().find(|c| c.topic == topic)
    }
    /// The messages of an MCAP topic (empty if absent).
    pub fn messages(&self, topic: &str) -> &[RecordedMessage] {
        self.channel(topic).map_or(&[], |c| &c.messages)
    }
    /// The recorder's metadata (`perch.recorder`), if present.
    pub fn recorder_metadata(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(crate::METADATA_NAME)
    }
}

/// Reads a recording (any MCAP file with JSON channels) into memory.
pub fn read_recording(path: impl AsRef<Path>) -> Result<Recording, ReadError> {
    let path = path.as_ref().to_path_buf();
    let buf = std::fs::read(&path).map_err(|cause| ReadError::Io {
        path: path.clone(),
        cause,
    })?;
    let merr = |e: mcap::McapError| ReadError::Mcap {
        path: path.clone(),
        cause: e.to_string(),
    };
    let mut channels: BTreeMap<u16, RecordedChannel> = BTreeMap::new();
    let new_channel = |c: &mcap::Channel<'_>| RecordedChannel {
        topic: c.topic.clone(),
        message_encoding: c.message_encoding.clone(),
        schema_name: c
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default(),
        schema_encoding: c
            .schema
            .as_ref()
            .map(|s| s.encoding.clone())
            .unwrap_or_default(),
        schema: c
            .schema
            .as_ref()
            .map(|s| String::from_utf8_lossy(&s.data).into_owned())
            .unwrap_or_default(),
        messages: Vec::new(),
    };
    let mut metadata = BTreeMap::new();
    // the summary (absent when the writer never finished): every channel, even empty ones
    if let Ok(Some(summary)) = mcap::Summary::read(&buf) {
        for (id, c) in &summary.channels {
            channels.insert(*id, new_channel(c));
        }
    }
    let mut truncated = None;
    // top-level records: metadata (the recorder writes it outside chunks)
    for rec in mcap::read::LinearReader::new(&buf).map_err(merr)? {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) => {
                metadata.insert(m.name, m.metadata);
            }
            Ok(_) => {}
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        }
    }
    for m in mcap::MessageStream::new(&buf).map_err(merr)? {
        match m {
            Ok(m) => {
                let ch = channels
                    .entry(m.channel.id)
                    .or_insert_with(|| new_channel(&m.channel));
                let value = serde_json::from_slice(&m.data)
                    .unwrap_or_else(|e| serde_json::json!({ "undecodable": e.to_string() }));
                ch.messages.push(RecordedMessage {
                    log_ns: m.log_time,
                    sequence: m.sequence,
                    value,
                });
            }
            Err(e) => {
                truncated.get_or_insert(e.to_string());
                break;
            }
        }
    }
    let mut channels: Vec<_> = channels.into_values().collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(Recording {
        path,
        channels,
        metadata,
        truncated,
    })
}
