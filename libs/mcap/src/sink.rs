//! The rotating MCAP files: channels, messages, gap counts and per-file metadata. No IPC here,
//! so tests (and tools) can write recordings from plain values.

use mcap::records::{MessageHeader, Metadata};
use mcap::write::{WriteOptions, Writer};
use perch_channels::{
    recorded_channels, ChannelSpec, Derived, Geometry, Recordable, Scene, SeqEvent, SeqTracker,
    WELL_KNOWN,
};
use perch_ipc::{Phase, Topic};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// How a [`Sink`] writes: where, when it starts a new file, compression, and the Foxglove
/// well-known channels. The recorder process builds it from its `[recorder]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct SinkConfig {
    /// Where the MCAP files go (created if missing).
    pub output_dir: PathBuf,
    /// Start a new file when the current one reaches this size, bytes (0: no size limit).
    pub rotate_bytes: u64,
    /// Start a new file each time the setpoint phase enters `landing` (from any phase other
    /// than `hold`: a resumed landing stays in its file).
    pub rotate_per_landing: bool,
    /// Chunks compressed with zstd (else uncompressed).
    pub zstd: bool,
    /// Write the Foxglove well-known channels (`/tf`, `/scene`, `/path/reference`,
    /// `/path/follower`, `/log`) beside the perch channels.
    pub well_known: bool,
    /// The scene's geometry (the cone, the vehicles) for the well-known channels.
    pub geometry: Geometry,
}

impl Default for SinkConfig {
    /// `recordings/`, one file per landing, no size limit, zstd, the well-known channels on.
    fn default() -> Self {
        Self {
            output_dir: PathBuf::from("recordings"),
            rotate_bytes: 0,
            rotate_per_landing: true,
            zstd: true,
            well_known: true,
            geometry: Geometry::default(),
        }
    }
}

/// The name of the metadata record written at the end of every file.
pub const METADATA_NAME: &str = "perch.recorder";

/// Writing a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The output directory could not be created.
    #[error("cannot create the recording directory {dir}: {cause}")]
    Dir {
        /// The directory.
        dir: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// A file could not be created.
    #[error("cannot create the recording {path}: {cause}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// The MCAP writer failed (disk full, I/O error).
    #[error("cannot write the recording {path}: {cause}")]
    Write {
        /// The file.
        path: PathBuf,
        /// mcap's reason.
        cause: String,
    },
    /// A topic the recorder does not record.
    #[error("the topic {0:?} is not recorded")]
    UnknownTopic(Topic),
}

/// Why a file was closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloseReason {
    /// It reached `rotate_mb`.
    Size,
    /// A landing began (`rotate_per_landing`).
    Landing,
    /// The recorder stopped.
    Stop,
    /// Writing failed.
    Error,
}

impl CloseReason {
    fn as_str(self) -> &'static str {
        match self {
            CloseReason::Size => "size",
            CloseReason::Landing => "landing",
            CloseReason::Stop => "stop",
            CloseReason::Error => "error",
        }
    }
}

/// Something the caller may want to print.
#[derive(Debug, Clone, PartialEq)]
pub enum FileEvent {
    /// A file was opened.
    Opened(PathBuf),
    /// A file was closed, with its figures.
    Closed {
        /// The file.
        path: PathBuf,
        /// Messages in it.
        messages: u64,
        /// Samples missing while it was open.
        missing: u64,
        /// Why it was closed.
        reason: CloseReason,
    },
}

/// Per-channel totals since the sink started.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelTotals {
    /// The MCAP topic.
    pub name: String,
    /// The sequence bookkeeping (received, missing, gaps, restarts, duplicates).
    pub seq: SeqTracker,
    /// Messages received without a sequence number (operator requests).
    pub unsequenced: u64,
}

/// Totals of a sink.
#[derive(Debug, Clone, PartialEq)]
pub struct SinkTotals {
    /// Messages written.
    pub messages: u64,
    /// Samples missing (sum over channels).
    pub missing: u64,
    /// Sequence restarts.
    pub restarts: u64,
    /// Messages that could not be written (no file open after an error), counted and logged.
    pub dropped: u64,
    /// The files written, in order.
    pub files: Vec<PathBuf>,
    /// Per channel.
    pub channels: Vec<ChannelTotals>,
}

impl std::fmt::Display for SinkTotals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "messages={} gaps={} restarts={} dropped={} files={}",
            self.messages,
            self.missing,
            self.restarts,
            self.dropped,
            self.files.len()
        )?;
        for c in &self.channels {
            let n = c.seq.received + c.unsequenced;
            if n > 0 {
                write!(f, " {}={}/{}", c.name, n, c.seq.missing)?;
            }
        }
        Ok(())
    }
}

/// A `Write + Seek` that knows how many bytes the file has.
struct Counted {
    inner: BufWriter<File>,
    pos: u64,
    len: Rc<Cell<u64>>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.set(self.len.get().max(self.pos));
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

struct OpenFile {
    path: PathBuf,
    writer: Writer<Counted>,
    len: Rc<Cell<u64>>,
    channel_ids: Vec<u16>,
    /// The well-known channels' ids and message counts (index as `WELL_KNOWN`).
    well_known_ids: Vec<u16>,
    well_known_counts: Vec<u64>,
    messages: u64,
    per_channel: Vec<(u64, u64)>, // (messages, missing) in this file
    opened_ns: u64,
    realtime_offset_ns: i128,
}

/// The recording files of one recorder run.
pub struct Sink {
    dir: PathBuf,
    ns: String,
    stem: String,
    rotate_bytes: u64,
    rotate_per_landing: bool,
    compression: bool,
    specs: Vec<ChannelSpec>,
    trackers: Vec<SeqTracker>,
    unsequenced: Vec<u64>,
    file: Option<OpenFile>,
    next_index: u32,
    last_phase: Option<u8>,
    messages: u64,
    dropped: u64,
    files: Vec<PathBuf>,
    events: Vec<FileEvent>,
    /// Since when writing fails (disk full, I/O error): no file is opened before
    /// `retry_at_ns`, messages meanwhile are dropped and counted, the failure is reported once.
    failing_since_ns: Option<u64>,
    retry_at_ns: u64,
    /// Whether the Foxglove well-known channels are written beside the perch channels.
    well_known: bool,
    /// Derives them from the samples.
    scene: Scene,
    derived: Vec<Derived>,
    derived_messages: u64,
}

/// After a failed write or open, the next file is tried this much later (a full disk is not
/// hammered with a file per message), ns.
pub const RETRY_NS: u64 = 5_000_000_000;

impl std::fmt::Debug for Sink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sink")
            .field("dir", &self.dir)
            .field("file", &self.file.as_ref().map(|f| &f.path))
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl Sink {
    /// Creates the output directory and opens the first file,
    /// `<dir>/perch-<ns>-<UTC date>-<time>-001.mcap`.
    pub fn create(cfg: &SinkConfig, ns: &str) -> Result<Self, SinkError> {
        std::fs::create_dir_all(&cfg.output_dir).map_err(|cause| SinkError::Dir {
            dir: cfg.output_dir.clone(),
            cause,
        })?;
        let specs = recorded_channels();
        // absolute, so the printed paths are usable from anywhere
        let dir = std::fs::canonicalize(&cfg.output_dir).unwrap_or_else(|_| cfg.output_dir.clone());
        let mut s = Self {
            dir,
            ns: ns.to_string(),
            stem: format!("perch-{ns}-{}", utc_stamp(std::time::SystemTime::now())),
            rotate_bytes: cfg.rotate_bytes,
            rotate_per_landing: cfg.rotate_per_landing,
            compression: cfg.zstd,
            trackers: vec![SeqTracker::default(); specs.len()],
            unsequenced: vec![0; specs.len()],
            specs,
            file: None,
            next_index: 1,
            last_phase: None,
            messages: 0,
            dropped: 0,
            files: Vec::new(),
            events: Vec::new(),
            failing_since_ns: None,
            retry_at_ns: 0,
            well_known: cfg.well_known,
            scene: Scene::new(cfg.geometry.clone(), Default::default()),
            derived: Vec::new(),
            derived_messages: 0,
        };
        s.open_next()?;
        Ok(s)
    }

    /// The channels, in index order.
    pub fn channels(&self) -> &[ChannelSpec] {
        &self.specs
    }

    /// The channel index of `topic`.
    pub fn channel_of(&self, topic: Topic) -> Option<usize> {
        self.specs.iter().position(|c| c.topic == topic)
    }

    /// The path of the open file.
    pub fn current_path(&self) -> Option<&Path> {
        self.file.as_ref().map(|f| f.path.as_path())
    }

    /// The file events since the last call (opened, closed), to print.
    pub fn take_events(&mut self) -> Vec<FileEvent> {
        std::mem::take(&mut self.events)
    }

    /// Records one message received at `receive_ns`: log time = its publish time (the receive
    /// time when it has none). Rotates before a setpoint that enters `landing` and after a
    /// message that takes the file to `rotate_mb`. A failed write closes the file, is logged
    /// and returned; the next call opens a new file (messages that find no file are dropped and
    /// counted).
    pub fn record<T: Recordable>(
        &mut self,
        topic: Topic,
        msg: &T,
        receive_ns: u64,
    ) -> Result<(), SinkError> {
        let ch = self
            .channel_of(topic)
            .ok_or(SinkError::UnknownTopic(topic))?;
        let mut missing = 0;
        match msg.seq() {
            Some(seq) => match self.trackers[ch].observe(seq) {
                SeqEvent::Gap { after, missing: m } => {
                    missing = m;
                    tracing::warn!(
                        channel = %self.specs[ch].name, after, seq, missing = m,
                        "sequence gap: samples were lost"
                    );
                }
                SeqEvent::Restart { from, to } => {
                    missing = to.saturating_sub(1);
                    tracing::info!(channel = %self.specs[ch].name, from, to,
                                   "sequence restarted (publisher restarted or swapped)");
                }
                SeqEvent::Duplicate => {
                    tracing::warn!(channel = %self.specs[ch].name, seq, "duplicate sequence number")
                }
                _ => {}
            },
            None => self.unsequenced[ch] += 1,
        }
        if let Some(p) = msg.phase() {
            let entering = p == Phase::Landing as u8
                && !matches!(self.last_phase, Some(l) if l == Phase::Landing as u8 || l == Phase::Hold as u8);
            let first = self.last_phase.is_none();
            self.last_phase = Some(p);
            if entering && self.rotate_per_landing && !first && self.file_has_messages() {
                self.rotate(CloseReason::Landing)?;
            }
        }
        if self.file.is_none() {
            if !self.may_open() {
                self.dropped += 1;
                return Ok(());
            }
            if let Err(e) = self.open_next() {
                self.dropped += 1;
                self.failed(&e);
                return Err(e);
            }
        }
        let json = serde_json::to_vec(msg).unwrap_or_else(|e| {
            // serde_json cannot fail on these plain structs; say so if it ever does
            format!("{{\"error\":\"{e}\"}}").into_bytes()
        });
        let publish = msg.publish_ns();
        let log_time = if publish != 0 { publish } else { receive_ns };
        let Some(f) = self.file.as_mut() else {
            return Ok(());
        };
        let header = MessageHeader {
            channel_id: f.channel_ids[ch],
            sequence: msg.seq().unwrap_or(0) as u32,
            log_time,
            publish_time: log_time,
        };
        if let Err(e) = f.writer.write_to_known_channel(&header, &json) {
            let path = f.path.clone();
            return Err(self.write_failed(path, e));
        }
        if let Some(since) = self.failing_since_ns.take() {
            tracing::warn!(
                dropped = self.dropped,
                "recording again after {:.1} s of write failures",
                perch_common::now_ns().saturating_sub(since) as f64 / 1e9
            );
        }
        f.messages += 1;
        f.per_channel[ch].0 += 1;
        f.per_channel[ch].1 += missing;
        self.messages += 1;
        if self.well_known {
            msg.observe(&mut self.scene, &mut self.derived);
            self.write_derived()?;
        }
        if self
            .file
            .as_ref()
            .is_some_and(|f| self.rotate_bytes > 0 && f.writer_len() >= self.rotate_bytes)
        {
            self.rotate(CloseReason::Size)?;
        }
        Ok(())
    }

    /// Writes the well-known messages the last sample gave (transforms, scene, paths, log).
    fn write_derived(&mut self) -> Result<(), SinkError> {
        let derived = std::mem::take(&mut self.derived);
        let Some(f) = self.file.as_mut() else {
            self.dropped += derived.len() as u64;
            return Ok(());
        };
        for d in &derived {
            let k = d.channel as usize;
            let header = MessageHeader {
                channel_id: f.well_known_ids[k],
                sequence: 0,
                log_time: d.log_ns,
                publish_time: d.log_ns,
            };
            if let Err(e) = f.writer.write_to_known_channel(&header, &d.json) {
                let path = f.path.clone();
                return Err(self.write_failed(path, e));
            }
            f.well_known_counts[k] += 1;
            self.derived_messages += 1;
        }
        // the buffer is kept for the next sample (no allocation per message)
        self.derived = derived;
        self.derived.clear();
        Ok(())
    }

    /// Finishes the current chunk and flushes it to the file (so a crash loses at most what
    /// came since).
    pub fn flush(&mut self) -> Result<(), SinkError> {
        if let Some(f) = self.file.as_mut() {
            if let Err(e) = f.writer.flush() {
                let err = SinkError::Write {
                    path: f.path.clone(),
                    cause: e.to_string(),
                };
                self.failed(&err);
                self.close(CloseReason::Error);
                return Err(err);
            }
        } else if self.may_open() {
            if let Err(e) = self.open_next() {
                self.failed(&e);
                return Err(e);
            }
        }
        Ok(())
    }

    /// A message that could not be written to `path`: counted as dropped, the failure noted
    /// (reported once, retried later) and the file closed; returns the error.
    fn write_failed(&mut self, path: PathBuf, e: mcap::McapError) -> SinkError {
        let err = SinkError::Write {
            path,
            cause: e.to_string(),
        };
        self.dropped += 1;
        self.failed(&err);
        self.close(CloseReason::Error);
        err
    }

    /// True when no write failure holds the next file back.
    fn may_open(&self) -> bool {
        self.failing_since_ns.is_none() || perch_common::now_ns() >= self.retry_at_ns
    }

    /// Notes a failed write or open: reported once per episode (not per message or retry),
    /// the next file not before [`RETRY_NS`].
    fn failed(&mut self, e: &SinkError) {
        let now = perch_common::now_ns();
        if self.failing_since_ns.is_none() {
            tracing::error!(
                "{e}; recording stops, what was written stays readable; retrying every {} s",
                RETRY_NS / 1_000_000_000
            );
            self.failing_since_ns = Some(now);
        }
        self.retry_at_ns = now.saturating_add(RETRY_NS);
    }

    /// Well-known messages written (transforms, scene, paths, log) since the start.
    pub fn derived_messages(&self) -> u64 {
        self.derived_messages
    }

    /// True while writes fail (a full disk): for the status.
    pub fn failing(&self) -> bool {
        self.failing_since_ns.is_some()
    }

    /// Closes the current file (with its metadata and summary) and returns the totals.
    pub fn finish(mut self) -> SinkTotals {
        self.close(CloseReason::Stop);
        self.totals()
    }

    /// Closes the current file (a later `record` opens the next one).
    pub fn close_current(&mut self) {
        self.close(CloseReason::Stop);
    }

    /// Totals so far.
    pub fn totals(&self) -> SinkTotals {
        SinkTotals {
            messages: self.messages,
            missing: self.trackers.iter().map(|t| t.missing).sum(),
            restarts: self.trackers.iter().map(|t| t.restarts).sum(),
            dropped: self.dropped,
            files: self.files.clone(),
            channels: self
                .specs
                .iter()
                .zip(&self.trackers)
                .zip(&self.unsequenced)
                .map(|((s, t), u)| ChannelTotals {
                    name: s.name.clone(),
                    seq: t.clone(),
                    unsequenced: *u,
                })
                .collect(),
        }
    }

    fn file_has_messages(&self) -> bool {
        self.file.as_ref().is_some_and(|f| f.messages > 0)
    }

    fn rotate(&mut self, reason: CloseReason) -> Result<(), SinkError> {
        self.close(reason);
        self.open_next()
    }

    fn open_next(&mut self) -> Result<(), SinkError> {
        let path = self
            .dir
            .join(format!("{}-{:03}.mcap", self.stem, self.next_index));
        self.next_index += 1;
        let file = File::create(&path).map_err(|cause| SinkError::Create {
            path: path.clone(),
            cause,
        })?;
        let opened = self.start_file(path.clone(), file);
        if opened.is_err() {
            // nothing of it is a recording (a full disk takes even the header): not left behind
            let _ = std::fs::remove_file(&path);
        }
        opened
    }

    /// Writes a new file's header, schemas and channels and makes it the current file.
    fn start_file(&mut self, path: PathBuf, file: File) -> Result<(), SinkError> {
        let werr = |e: mcap::McapError| SinkError::Write {
            path: path.clone(),
            cause: e.to_string(),
        };
        let len = Rc::new(Cell::new(0));
        let counted = Counted {
            inner: BufWriter::with_capacity(256 * 1024, file),
            pos: 0,
            len: len.clone(),
        };
        // with a size limit, chunks (uncompressed) of at most half of it, so a file overshoots
        // its limit by at most one compressed chunk
        let chunk = match self.rotate_bytes {
            0 => WriteOptions::DEFAULT_CHUNK_SIZE,
            b => (b / 2).clamp(16 * 1024, WriteOptions::DEFAULT_CHUNK_SIZE),
        };
        let opts = WriteOptions::new()
            .profile("")
            .library(concat!("perch-recorder/", env!("CARGO_PKG_VERSION")))
            .compression(if self.compression {
                Some(mcap::Compression::Zstd)
            } else {
                None
            })
            .compression_threads(0)
            .chunk_size(Some(chunk));
        let mut writer = opts.create(counted).map_err(werr)?;
        let mut channel_ids = Vec::with_capacity(self.specs.len());
        for s in &self.specs {
            let schema = writer
                .add_schema(s.schema_name, "jsonschema", s.schema.as_bytes())
                .map_err(werr)?;
            let mut meta = BTreeMap::new();
            meta.insert(
                "service".to_string(),
                s.topic.service_name(&self.ns).to_string(),
            );
            let id = writer
                .add_channel(schema, &s.name, "json", &meta)
                .map_err(werr)?;
            channel_ids.push(id);
        }
        let mut well_known_ids = Vec::new();
        if self.well_known {
            for w in WELL_KNOWN {
                let schema = writer
                    .add_schema(w.schema_name(), "jsonschema", w.schema().as_bytes())
                    .map_err(werr)?;
                let mut meta = BTreeMap::new();
                meta.insert(
                    "derived_from".to_string(),
                    "the perch channels (perch-channels' Scene)".to_string(),
                );
                let id = writer
                    .add_channel(schema, w.topic(), "json", &meta)
                    .map_err(werr)?;
                well_known_ids.push(id);
            }
        }
        tracing::info!(path = %path.display(), "recording");
        self.events.push(FileEvent::Opened(path.clone()));
        self.files.push(path.clone());
        self.file = Some(OpenFile {
            path,
            writer,
            len,
            per_channel: vec![(0, 0); channel_ids.len()],
            channel_ids,
            well_known_counts: vec![0; well_known_ids.len()],
            well_known_ids,
            messages: 0,
            opened_ns: perch_common::now_ns(),
            realtime_offset_ns: realtime_offset_ns(),
        });
        Ok(())
    }

    fn close(&mut self, reason: CloseReason) {
        let Some(mut f) = self.file.take() else {
            return;
        };
        let missing: u64 = f.per_channel.iter().map(|c| c.1).sum();
        let mut m = BTreeMap::new();
        m.insert("namespace".to_string(), self.ns.clone());
        m.insert("opened_ns".into(), f.opened_ns.to_string());
        m.insert("closed_ns".into(), perch_common::now_ns().to_string());
        m.insert(
            "realtime_minus_monotonic_ns".into(),
            f.realtime_offset_ns.to_string(),
        );
        m.insert("close_reason".into(), reason.as_str().into());
        m.insert("messages".into(), f.messages.to_string());
        m.insert("gaps".into(), missing.to_string());
        m.insert(
            "gaps_since_start".into(),
            self.trackers
                .iter()
                .map(|t| t.missing)
                .sum::<u64>()
                .to_string(),
        );
        m.insert("dropped_since_start".into(), self.dropped.to_string());
        for (w, n) in WELL_KNOWN.iter().zip(&f.well_known_counts) {
            m.insert(format!("messages:{}", w.topic()), n.to_string());
        }
        for (s, (n, g)) in self.specs.iter().zip(&f.per_channel) {
            m.insert(format!("messages:{}", s.name), n.to_string());
            if s.has_seq {
                m.insert(format!("gaps:{}", s.name), g.to_string());
            }
        }
        let result = f
            .writer
            .write_metadata(&Metadata {
                name: METADATA_NAME.into(),
                metadata: m,
            })
            .and_then(|_| f.writer.finish().map(|_| ()));
        let result = result.map_err(|e| e.to_string()).and_then(|_| {
            let mut inner = f.writer.into_inner();
            inner.flush().map_err(|e| e.to_string())
        });
        let finished = result.is_ok();
        if let Err(e) = result {
            if self.failing_since_ns.is_none() {
                tracing::error!(path = %f.path.display(), "cannot finish the recording: {e}");
            }
        }
        let empty_on_disk = std::fs::metadata(&f.path).is_ok_and(|m| m.len() == 0);
        if (reason == CloseReason::Error && f.messages == 0) || (!finished && empty_on_disk) {
            // a file that never held a message, or of which nothing reached the disk (a full
            // disk takes even the header and the schemas), is not a recording: removed, not
            // announced
            let _ = std::fs::remove_file(&f.path);
            self.files.retain(|p| p != &f.path);
            self.events
                .retain(|e| !matches!(e, FileEvent::Opened(p) if p == &f.path));
            return;
        }
        tracing::info!(path = %f.path.display(), messages = f.messages, gaps = missing,
                       reason = reason.as_str(), "recording closed");
        self.events.push(FileEvent::Closed {
            path: f.path,
            messages: f.messages,
            missing,
            reason,
        });
    }
}

impl OpenFile {
    /// Bytes written to the file so far (the open chunk counts once it is finished; see the
    /// chunk size above, and each second's flush finishes one).
    fn writer_len(&self) -> u64 {
        self.len.get()
    }
}

/// CLOCK_REALTIME - CLOCK_MONOTONIC now, ns: add it to a log time for the wall clock.
fn realtime_offset_ns() -> i128 {
    let real = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i128)
        .unwrap_or(0);
    real - perch_common::now_ns() as i128
}

/// `YYYYMMDD-HHMMSS` in UTC.
pub(crate) fn utc_stamp(t: std::time::SystemTime) -> String {
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (H. Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        // 2024-02-29 12:34:56 UTC
        let t = UNIX_EPOCH + Duration::from_secs(1_709_210_096);
        assert_eq!(utc_stamp(t), "20240229-123456");
    }
}
