//! Bytes on the wire: framing, signing and decoding, pure functions (no sockets).
//!
//! rust-mavlink's own reader drops a frame with a bad CRC, a bad signature or the wrong
//! version without telling anyone, so the link frames its UDP datagrams itself ([`scan`]) and
//! checks every frame itself ([`Wire::decode`]): every rejection has a [`Reject`] and is
//! counted. Outgoing frames are built (and signed) by [`Wire::encode`].

use mavlink::consts::{v2, CHECKSUM_SIZE, MAX_FRAME_SIZE, STX_SIZE};
use mavlink::dialects::common::MavMessage;
use mavlink::error::ParserError;
use mavlink::{
    calculate_crc, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig,
    SigningData,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU8, Ordering};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_HEADER: usize = 5;

/// What was wrong with the bytes between two good frames of a datagram (one per damaged
/// stretch: the first fault found in it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Damage {
    /// Bytes that start no frame at all.
    Garbage,
    /// A frame start whose declared length runs past the end of the datagram.
    Truncated,
    /// A whole frame whose checksum is wrong (or whose message id this dialect does not know:
    /// its CRC_EXTRA is then unknown, so the checksum cannot match).
    BadCrc,
    /// A MAVLink 2 frame with incompatibility flags this link does not understand.
    BadFlags,
}

/// One datagram, framed: the good frames (CRC-valid, in order) and the damaged stretches.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Scanned<'a> {
    /// CRC-valid frames, MAVLink 1 or 2, signature bytes included.
    pub frames: Vec<&'a [u8]>,
    /// One entry per damaged stretch.
    pub damage: Vec<Damage>,
}

/// The length of the frame starting at `d[0]` (an STX byte), or why there is none.
fn frame_len(d: &[u8]) -> Result<usize, Damage> {
    match d[0] {
        STX_V2 => {
            if d.len() < 3 {
                return Err(Damage::Truncated);
            }
            let flags = d[2];
            if flags & !v2::SUPPORTED_IFLAGS != 0 {
                return Err(Damage::BadFlags);
            }
            let header = if flags & v2::IFLAG_SYSID32 != 0 {
                v2::MIN_HEADER_SIZE + v2::SYSID32_EXTRA_HEADER_SIZE
            } else {
                v2::MIN_HEADER_SIZE
            };
            let sig = if flags & v2::IFLAG_SIGNED != 0 {
                v2::SIGNATURE_SIZE
            } else {
                0
            };
            Ok(STX_SIZE + header + usize::from(d[1]) + CHECKSUM_SIZE + sig)
        }
        _ => {
            if d.len() < 2 {
                return Err(Damage::Truncated);
            }
            Ok(STX_SIZE + V1_HEADER + usize::from(d[1]) + CHECKSUM_SIZE)
        }
    }
}

/// True when the frame's checksum matches (X.25 over header and payload with the message's
/// CRC_EXTRA).
fn crc_ok(f: &[u8]) -> bool {
    let (header, id) = if f[0] == STX_V2 {
        let h = if f[2] & v2::IFLAG_SYSID32 != 0 {
            v2::MIN_HEADER_SIZE + v2::SYSID32_EXTRA_HEADER_SIZE
        } else {
            v2::MIN_HEADER_SIZE
        };
        let at = h - 2; // the message id is the header's last 3 bytes
        (h, u32::from_le_bytes([f[at], f[at + 1], f[at + 2], 0]))
    } else {
        (V1_HEADER, u32::from(f[5]))
    };
    let end = STX_SIZE + header + usize::from(f[1]);
    if MavMessage::default_message_from_id(id).is_none() {
        return false;
    }
    let want = u16::from_le_bytes([f[end], f[end + 1]]);
    calculate_crc(&f[STX_SIZE..end], MavMessage::extra_crc(id)) == want
}

/// Frames one datagram. Never panics, whatever the bytes: a good frame is taken whole, a
/// candidate that fails (too short, bad flags, bad CRC) is skipped one byte at a time, as
/// MAVLink receivers resynchronise, and each damaged stretch is reported once.
pub fn scan(d: &[u8]) -> Scanned<'_> {
    let mut out = Scanned::default();
    let mut i = 0;
    // The fault of the current damaged stretch, reported when a good frame (or the end) closes it.
    let mut bad: Option<Damage> = None;
    while i < d.len() {
        let rest = &d[i..];
        if rest[0] != STX_V1 && rest[0] != STX_V2 {
            bad.get_or_insert(Damage::Garbage);
            i += 1;
            continue;
        }
        let fault = match frame_len(rest) {
            Ok(n) if n > rest.len() => Damage::Truncated,
            Ok(n) if crc_ok(&rest[..n]) => {
                if let Some(b) = bad.take() {
                    out.damage.push(b);
                }
                out.frames.push(&rest[..n]);
                i += n;
                continue;
            }
            Ok(_) => Damage::BadCrc,
            Err(e) => e,
        };
        // A candidate that fails names the stretch (over plain garbage before it).
        bad = match bad {
            None | Some(Damage::Garbage) => Some(fault),
            b => b,
        };
        i += 1;
    }
    if let Some(b) = bad {
        out.damage.push(b);
    }
    out
}

/// Why a CRC-valid frame was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Reject {
    /// A MAVLink 1 frame: the link speaks MAVLink 2 only (signing needs it).
    #[error("MAVLink 1 frame (message id {0}): this link speaks MAVLink 2 only")]
    Mavlink1(u32),
    /// An unsigned frame on a link with `require_signed`.
    #[error("unsigned frame (message id {0}) on a link that requires signing")]
    Unsigned(u32),
    /// A signed frame whose signature does not verify with our key (a wrong key, a tampered
    /// frame, or a replayed or too old timestamp).
    #[error("signed frame (message id {0}) whose signature does not verify (wrong key, tampered, or replayed timestamp)")]
    BadSignature(u32),
    /// CRC-valid but does not decode (a bad enum value, a short payload of an unknown shape).
    #[error("message id {id} does not decode: {cause}")]
    Undecodable {
        /// The message id.
        id: u32,
        /// rust-mavlink's reason.
        cause: String,
    },
}

impl From<(u32, ParserError)> for Reject {
    fn from((id, e): (u32, ParserError)) -> Self {
        Reject::Undecodable {
            id,
            cause: e.to_string(),
        }
    }
}

/// How a signing key file is written (`signing_key_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum KeyFormat {
    /// 64 hexadecimal digits (surrounding white space ignored): the 32 key bytes.
    #[default]
    Hex,
    /// Exactly 32 bytes, the key itself.
    Raw,
    /// A passphrase (one line; the trailing newline is not part of it): the key is its
    /// SHA-256, as MAVProxy's `signing setup` and QGroundControl derive it.
    Passphrase,
}

/// A signing key file that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    /// The file cannot be read.
    #[error("signing key file {path}: cannot read it: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: String,
    },
    /// The content does not fit the format.
    #[error("signing key file {path}: {why} (signing_key_format = \"{format}\")")]
    Bad {
        /// The file.
        path: PathBuf,
        /// The format expected.
        format: &'static str,
        /// What is wrong.
        why: String,
    },
}

/// The 32-byte secret key of the file at `path`, written as `format`.
pub fn load_key(path: &Path, format: KeyFormat) -> Result<[u8; 32], KeyError> {
    if let Some(mode) = readable_by_others(path) {
        tracing::warn!(
            path = %path.display(),
            "the signing key file is readable by group or others (mode {mode:o}): anyone who              reads it can sign as this ground station; chmod 600 it"
        );
    }
    let bytes = std::fs::read(path).map_err(|e| KeyError::Read {
        path: path.to_path_buf(),
        cause: e.to_string(),
    })?;
    key_from_bytes(&bytes, format).map_err(|(format, why)| KeyError::Bad {
        path: path.to_path_buf(),
        format,
        why,
    })
}

/// The file's permission bits when group or others may read it (`None`: owner only, or
/// unknown).
pub fn readable_by_others(path: &Path) -> Option<u32> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(path).ok()?.permissions().mode() & 0o777;
    (mode & 0o044 != 0).then_some(mode)
}

/// The key of a key file's content (see [`KeyFormat`]).
pub fn key_from_bytes(bytes: &[u8], format: KeyFormat) -> Result<[u8; 32], (&'static str, String)> {
    let mut key = [0u8; 32];
    match format {
        KeyFormat::Raw => {
            if bytes.len() != 32 {
                return Err(("raw", format!("{} bytes, a key is exactly 32", bytes.len())));
            }
            key.copy_from_slice(bytes);
        }
        KeyFormat::Hex => {
            let text = std::str::from_utf8(bytes)
                .map_err(|_| ("hex", "not text".to_string()))?
                .trim();
            if text.len() != 64 {
                return Err((
                    "hex",
                    format!(
                        "{} characters, a key is 64 hex digits (32 bytes)",
                        text.len()
                    ),
                ));
            }
            for (k, pair) in text.as_bytes().chunks(2).enumerate() {
                let s = std::str::from_utf8(pair).unwrap_or("");
                key[k] = u8::from_str_radix(s, 16)
                    .map_err(|_| ("hex", format!("`{s}` at digit {} is not hex", 2 * k)))?;
            }
        }
        KeyFormat::Passphrase => {
            let text = std::str::from_utf8(bytes)
                .map_err(|_| ("passphrase", "not UTF-8 text".to_string()))?;
            let text = text.strip_suffix('\n').unwrap_or(text);
            let text = text.strip_suffix('\r').unwrap_or(text);
            if text.is_empty() {
                return Err(("passphrase", "empty".to_string()));
            }
            use sha2::Digest;
            key.copy_from_slice(&sha2::Sha256::digest(text.as_bytes()));
        }
    }
    if key == [0u8; 32] {
        return Err((
            match format {
                KeyFormat::Hex => "hex",
                KeyFormat::Raw => "raw",
                KeyFormat::Passphrase => "passphrase",
            },
            "the all-zero key is no secret".to_string(),
        ));
    }
    Ok(key)
}

/// One link's MAVLink 2 framing: the sequence counter and, when configured, the signing key.
pub struct Wire {
    sequence: AtomicU8,
    signing: Option<SigningData>,
    require_signed: bool,
    /// Signed frames stamped before this (MAVLink signing time: 10 µs since 2015-01-01) are
    /// refused: the link's start. rust-mavlink takes a stream it has not seen yet when it is at
    /// most a minute old, so without it a restarted link would take a replay of frames recorded
    /// before it started.
    not_before: u64,
}

/// The MAVLink signing clock now: 10 µs units since 2015-01-01 UTC (rust-mavlink's).
pub fn signing_timestamp_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros());
    (us.saturating_sub(1_420_070_400u128 * 1_000_000) / 10) as u64
}

impl std::fmt::Debug for Wire {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Wire")
            .field("signed", &self.signing.is_some())
            .field("require_signed", &self.require_signed)
            .finish_non_exhaustive()
    }
}

impl Wire {
    /// Unsigned framing: signed frames received are taken without a check (there is no key
    /// to check them with), as MAVLink's signing spec has a system without a key do.
    pub fn unsigned() -> Self {
        Self {
            sequence: AtomicU8::new(0),
            signing: None,
            require_signed: false,
            not_before: 0,
        }
    }

    /// Signed framing: every frame sent is signed with `key` and `link_id`; received signed
    /// frames are verified (and their timestamps must go forward per link, system and
    /// component); unsigned ones are taken only when `require_signed` is false.
    pub fn signed(key: [u8; 32], link_id: u8, require_signed: bool) -> Self {
        Self::signed_since(key, link_id, require_signed, signing_timestamp_now())
    }

    /// [`Self::signed`], refusing signed frames stamped before `not_before` (signing time,
    /// 10 µs since 2015) instead of before now.
    pub fn signed_since(key: [u8; 32], link_id: u8, require_signed: bool, not_before: u64) -> Self {
        Self {
            sequence: AtomicU8::new(0),
            signing: Some(SigningData::from_config(SigningConfig::new(
                key,
                link_id,
                true,
                !require_signed,
            ))),
            require_signed,
            not_before,
        }
    }

    /// True when outgoing frames are signed.
    pub fn signs(&self) -> bool {
        self.signing.is_some()
    }

    /// The MAVLink 2 frame of `msg` from `system`/`component`, numbered with this link's next
    /// sequence number, signed when a key is set.
    pub fn encode(&self, system: u8, component: u8, msg: &MavMessage) -> MAVLinkV2MessageRaw {
        let header = MavHeader {
            system_id: u32::from(system),
            component_id: component,
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(s) => {
                raw.serialize_message_for_signing(header, msg);
                s.sign_message(&mut raw);
            }
            None => raw.serialize_message(header, msg),
        }
        raw
    }

    /// Checks and decodes one CRC-valid frame (from [`scan`] or a stream transport).
    pub fn decode(&self, frame: &[u8]) -> Result<(MavHeader, MavMessage), Reject> {
        if frame.first() == Some(&STX_V1) {
            return Err(Reject::Mavlink1(frame.get(5).copied().map_or(0, u32::from)));
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        let n = frame.len().min(MAX_FRAME_SIZE);
        raw.as_mut_slice()[..n].copy_from_slice(&frame[..n]);
        let id = raw.message_id();
        let signed = raw.incompatibility_flags() & v2::IFLAG_SIGNED != 0;
        if let Some(s) = &self.signing {
            if signed {
                // a frame of the previous session (a replay after a restart) is refused before
                // rust-mavlink's window could take it as a new stream
                if raw.signature_timestamp() < self.not_before || !s.verify_signature(&raw) {
                    return Err(Reject::BadSignature(id));
                }
            } else if self.require_signed {
                return Err(Reject::Unsigned(id));
            }
        }
        let msg = MavMessage::parse(MavlinkVersion::V2, id, raw.payload()).map_err(|e| (id, e))?;
        Ok((
            MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            },
            msg,
        ))
    }
}
