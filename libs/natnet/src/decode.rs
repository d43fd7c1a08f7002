//! The decoder: datagram bytes -> [`Message`]. Every read is bounds-checked; a malformed or
//! truncated datagram is a [`DecodeError`], never a panic.

use crate::reader::Reader;
use crate::*;

/// Size of the `sSender` block: 256-byte name, 4 version bytes, 4 NatNet version bytes.
pub const SENDER_BYTES: usize = 264;
/// Size of the 3.0+ SERVERINFO tail: u64 clock, u16 port, u8 multicast, 4 group bytes.
pub const SERVER_STREAM_BYTES: usize = 15;

/// Splits a datagram into its message id and payload, checking the header's size.
pub fn split_header(datagram: &[u8]) -> Result<(u16, &[u8]), DecodeError> {
    let mut r = Reader::new(datagram, 0);
    let id = r.u16("message id")?;
    let declared = r.u16("payload size")? as usize;
    let actual = r.remaining();
    if declared != actual {
        return Err(DecodeError::LengthMismatch { declared, actual });
    }
    Ok((id, &datagram[4..]))
}

/// The message id of a datagram, if it has a header (no other check).
pub fn peek_message_id(datagram: &[u8]) -> Option<u16> {
    datagram.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]]))
}

/// Decodes any NatNet datagram. `version` selects the layout of MODELDEF and FRAMEOFDATA.
pub fn decode(datagram: &[u8], version: NatNetVersion) -> Result<Message, DecodeError> {
    let (id, payload) = split_header(datagram)?;
    let mut r = Reader::new(payload, 4);
    let msg = match id {
        message_id::CONNECT => Message::Connect(sender(&mut r)?),
        message_id::DISCOVERY => Message::Discovery(sender(&mut r)?),
        message_id::SERVERINFO => Message::ServerInfo(server_info(&mut r)?),
        message_id::REQUEST_MODELDEF => Message::RequestModelDef,
        message_id::MODELDEF => Message::ModelDef(model_def(&mut r, version)?),
        message_id::FRAMEOFDATA => Message::FrameOfData(Box::new(frame(&mut r, version)?)),
        message_id::ECHOREQUEST => Message::EchoRequest {
            stamp: r.u64("echo request stamp")?,
        },
        message_id::ECHORESPONSE => Message::EchoResponse {
            request_stamp: r.u64("echo response request stamp")?,
            received_stamp: r.u64("echo response received stamp")?,
        },
        other => {
            return Ok(Message::Other {
                id: other,
                payload_len: payload.len(),
            })
        }
    };
    // CONNECT/DISCOVERY/SERVERINFO may carry extra bytes in later versions: tolerated.
    if matches!(
        id,
        message_id::FRAMEOFDATA
            | message_id::MODELDEF
            | message_id::ECHOREQUEST
            | message_id::ECHORESPONSE
            | message_id::REQUEST_MODELDEF
    ) {
        end(&r, message_name(id))?;
    }
    Ok(msg)
}

/// Decodes a FRAMEOFDATA datagram (any other message id is an error).
pub fn decode_frame(datagram: &[u8], version: NatNetVersion) -> Result<FrameOfData, DecodeError> {
    let (id, payload) = split_header(datagram)?;
    if id != message_id::FRAMEOFDATA {
        return Err(DecodeError::UnexpectedMessage {
            expected: "FRAMEOFDATA (7)",
            got: id,
        });
    }
    let mut r = Reader::new(payload, 4);
    let f = frame(&mut r, version)?;
    end(&r, "FRAMEOFDATA")?;
    Ok(f)
}

fn message_name(id: u16) -> &'static str {
    match id {
        message_id::FRAMEOFDATA => "FRAMEOFDATA",
        message_id::MODELDEF => "MODELDEF",
        message_id::ECHOREQUEST => "ECHOREQUEST",
        message_id::ECHORESPONSE => "ECHORESPONSE",
        message_id::REQUEST_MODELDEF => "REQUEST_MODELDEF",
        _ => "message",
    }
}

fn end(r: &Reader<'_>, what: &'static str) -> Result<(), DecodeError> {
    if r.remaining() != 0 {
        return Err(DecodeError::TrailingBytes {
            what,
            offset: r.offset(),
            extra: r.remaining(),
        });
    }
    Ok(())
}

fn sender(r: &mut Reader<'_>) -> Result<Sender, DecodeError> {
    let app_name = r.fixed_str("sender application name", 256)?;
    let mut app_version = [0u8; 4];
    for b in &mut app_version {
        *b = r.u8("sender application version")?;
    }
    let mut natnet_version = [0u8; 4];
    for b in &mut natnet_version {
        *b = r.u8("sender NatNet version")?;
    }
    Ok(Sender {
        app_name,
        app_version,
        natnet_version,
    })
}

fn server_info(r: &mut Reader<'_>) -> Result<ServerInfo, DecodeError> {
    let sender = sender(r)?;
    let stream = if r.remaining() == 0 {
        None
    } else {
        let clock_hz = r.u64("server clock frequency")?;
        let data_port = r.u16("server data port")?;
        let multicast = r.u8("server multicast flag")? != 0;
        let g = r.take("server multicast group", 4)?;
        Some(ServerStream {
            clock_hz,
            data_port,
            multicast,
            multicast_group: Ipv4Addr::new(g[0], g[1], g[2], g[3]),
        })
    };
    Ok(ServerInfo { sender, stream })
}

/// Runs `body` on the contents of a section: in 4.1 a byte size follows the count and the
/// contents must take exactly that many bytes; before 4.1 the contents follow directly.
fn section<'a, T>(
    r: &mut Reader<'a>,
    v: NatNetVersion,
    what: &'static str,
    body: impl FnOnce(&mut Reader<'a>) -> Result<T, DecodeError>,
) -> Result<T, DecodeError> {
    if !v.has_section_sizes() {
        return body(r);
    }
    let offset = r.offset();
    let declared = r.count(what, 1)?;
    let mut sub = r.sub(what, declared)?;
    let out = body(&mut sub)?;
    if sub.remaining() != 0 {
        return Err(DecodeError::SectionSize {
            what,
            offset,
            declared,
            used: declared - sub.remaining(),
        });
    }
    Ok(out)
}

fn frame(r: &mut Reader<'_>, v: NatNetVersion) -> Result<FrameOfData, DecodeError> {
    let mut f = FrameOfData::empty(r.i32("frame number")?);

    // marker sets: name, count, xyz each
    let n = r.count("marker set count", 5)?;
    f.marker_sets = section(r, v, "marker sets", |r| {
        let mut sets = Vec::with_capacity(n);
        for _ in 0..n {
            let name = r.cstr("marker set name")?;
            let m = r.count("marker set marker count", 12)?;
            let mut markers = Vec::with_capacity(m);
            for _ in 0..m {
                markers.push(r.vec3("marker set marker position")?);
            }
            sets.push(MarkerSet { name, markers });
        }
        Ok(sets)
    })?;

    // legacy other markers
    let n = r.count("other marker count", 12)?;
    f.other_markers = section(r, v, "other markers", |r| {
        let mut m = Vec::with_capacity(n);
        for _ in 0..n {
            m.push(r.vec3("other marker position")?);
        }
        Ok(m)
    })?;

    // rigid bodies
    let n = r.count("rigid body count", 32)?;
    f.rigid_bodies = section(r, v, "rigid bodies", |r| {
        let mut b = Vec::with_capacity(n);
        for _ in 0..n {
            b.push(rigid_body(r, v)?);
        }
        Ok(b)
    })?;

    // skeletons (2.1+)
    let n = r.count("skeleton count", 8)?;
    f.skeletons = section(r, v, "skeletons", |r| {
        let mut s = Vec::with_capacity(n);
        for _ in 0..n {
            let id = r.i32("skeleton id")?;
            let nb = r.count("skeleton bone count", 32)?;
            let mut bones = Vec::with_capacity(nb);
            for _ in 0..nb {
                bones.push(rigid_body(r, v)?);
            }
            s.push(Skeleton { id, bones });
        }
        Ok(s)
    })?;

    // assets (4.1+): skipped by size
    if v.at_least(4, 1) {
        let count = r.i32("asset count")?;
        let size = r.count("assets section size", 1)?;
        let bytes = r.take("assets section", size)?.to_vec();
        f.assets = Some(RawSection { count, bytes });
    }

    // labeled markers (2.3+)
    let marker_bytes =
        20 + if v.at_least(2, 6) { 2 } else { 0 } + if v.at_least(3, 0) { 4 } else { 0 };
    let n = r.count("labeled marker count", marker_bytes)?;
    f.labeled_markers = section(r, v, "labeled markers", |r| {
        let mut m = Vec::with_capacity(n);
        for _ in 0..n {
            let id = r.i32("labeled marker id")?;
            let position = r.vec3("labeled marker position")?;
            let size = r.f32("labeled marker size")?;
            let params = if v.at_least(2, 6) {
                Some(r.i16("labeled marker params")?)
            } else {
                None
            };
            let residual = if v.at_least(3, 0) {
                Some(r.f32("labeled marker residual")?)
            } else {
                None
            };
            m.push(LabeledMarker {
                id,
                position,
                size,
                params,
                residual,
            });
        }
        Ok(m)
    })?;

    // force plates (2.9+), devices (2.11+, i.e. 3.0+ here)
    if v.at_least(2, 9) {
        f.force_plates = analog(r, v, "force plate")?;
    }
    if v.at_least(2, 11) {
        f.devices = analog(r, v, "device")?;
    }

    // suffix
    if v.major < 3 {
        f.software_latency = Some(r.f32("software latency")?);
    }
    f.timecode = r.u32("timecode")?;
    f.timecode_subframe = r.u32("timecode subframe")?;
    if v.at_least(2, 7) {
        f.timestamp = Some(r.f64("timestamp")?);
    } else if v.at_least(2, 6) {
        f.timestamp = Some(r.f32("timestamp")? as f64);
    }
    if v.at_least(3, 0) {
        f.ticks = Some(CameraTicks {
            mid_exposure: r.u64("camera mid-exposure ticks")?,
            data_received: r.u64("camera data-received ticks")?,
            transmit: r.u64("transmit ticks")?,
        });
    }
    if v.at_least(4, 1) {
        f.precision_timestamp = Some(PrecisionTimestamp {
            secs: r.u32("precision timestamp seconds")?,
            fraction: r.u32("precision timestamp fraction")?,
        });
    }
    if v.at_least(2, 6) {
        f.params = Some(r.i16("frame params")?);
    }
    r.i32("end-of-data tag")?;
    Ok(f)
}

fn rigid_body(r: &mut Reader<'_>, v: NatNetVersion) -> Result<RigidBody, DecodeError> {
    let id = r.i32("rigid body id")?;
    let position = r.vec3("rigid body position")?;
    let orientation = r.vec4("rigid body orientation")?;
    let mut markers = Vec::new();
    if v.major < 3 {
        let n = r.count("rigid body marker count", 20)?;
        let mut pos = Vec::with_capacity(n);
        for _ in 0..n {
            pos.push(r.vec3("rigid body marker position")?);
        }
        let mut ids = Vec::with_capacity(n);
        for _ in 0..n {
            ids.push(r.i32("rigid body marker id")?);
        }
        for (position, id) in pos.into_iter().zip(ids) {
            markers.push(RigidBodyMarker {
                position,
                id,
                size: r.f32("rigid body marker size")?,
            });
        }
    }
    let mean_error = r.f32("rigid body mean error")?;
    let params = if v.at_least(2, 6) {
        Some(r.i16("rigid body params")?)
    } else {
        None
    };
    Ok(RigidBody {
        id,
        position,
        orientation,
        markers,
        mean_error,
        params,
    })
}

fn analog(
    r: &mut Reader<'_>,
    v: NatNetVersion,
    what: &'static str,
) -> Result<Vec<AnalogData>, DecodeError> {
    let (count_what, section_what) = match what {
        "force plate" => ("force plate count", "force plates"),
        _ => ("device count", "devices"),
    };
    let n = r.count(count_what, 8)?;
    section(r, v, section_what, |r| {
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let id = r.i32("analog id")?;
            let nc = r.count("analog channel count", 4)?;
            let mut channels = Vec::with_capacity(nc);
            for _ in 0..nc {
                let nf = r.count("analog frame count", 4)?;
                let mut samples = Vec::with_capacity(nf);
                for _ in 0..nf {
                    samples.push(r.f32("analog sample")?);
                }
                channels.push(samples);
            }
            out.push(AnalogData { id, channels });
        }
        Ok(out)
    })
}

fn model_def(r: &mut Reader<'_>, v: NatNetVersion) -> Result<Vec<DataDescription>, DecodeError> {
    let n = r.count("data description count", 4)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let type_offset = r.offset();
        let kind = r.i32("data description type")?;
        if v.has_section_sizes() {
            let size_offset = r.offset();
            let size = r.count("data description size", 1)?;
            let mut sub = r.sub("data description", size)?;
            let d = match kind {
                0..=5 => description(&mut sub, v, kind, type_offset)?,
                _ => {
                    sub.take("data description", size)?;
                    DataDescription::Skipped { kind, bytes: size }
                }
            };
            if sub.remaining() != 0 {
                return Err(DecodeError::SectionSize {
                    what: "data description",
                    offset: size_offset,
                    declared: size,
                    used: size - sub.remaining(),
                });
            }
            out.push(d);
        } else {
            out.push(description(r, v, kind, type_offset)?);
        }
    }
    Ok(out)
}

fn description(
    r: &mut Reader<'_>,
    v: NatNetVersion,
    kind: i32,
    type_offset: usize,
) -> Result<DataDescription, DecodeError> {
    Ok(match kind {
        0 => {
            let name = r.cstr("marker set name")?;
            let n = r.count("marker set marker count", 1)?;
            let mut markers = Vec::with_capacity(n);
            for _ in 0..n {
                markers.push(r.cstr("marker name")?);
            }
            DataDescription::MarkerSet { name, markers }
        }
        1 => DataDescription::RigidBody(rigid_body_description(r, v)?),
        2 => {
            let name = r.cstr("skeleton name")?;
            let id = r.i32("skeleton id")?;
            let n = r.count("skeleton bone count", 21)?;
            let mut bones = Vec::with_capacity(n);
            for _ in 0..n {
                bones.push(rigid_body_description(r, v)?);
            }
            DataDescription::Skeleton { name, id, bones }
        }
        3 => {
            let id = r.i32("force plate id")?;
            let serial = r.cstr("force plate serial")?;
            r.f32("force plate width")?;
            r.f32("force plate length")?;
            r.vec3("force plate origin")?;
            r.take("force plate calibration matrix", 12 * 12 * 4)?;
            r.take("force plate corners", 4 * 3 * 4)?;
            r.i32("force plate type")?;
            r.i32("force plate channel data type")?;
            let n = r.count("force plate channel count", 1)?;
            let mut channels = Vec::with_capacity(n);
            for _ in 0..n {
                channels.push(r.cstr("force plate channel name")?);
            }
            DataDescription::ForcePlate {
                id,
                serial,
                channels,
            }
        }
        4 => {
            let id = r.i32("device id")?;
            let name = r.cstr("device name")?;
            let serial = r.cstr("device serial")?;
            r.i32("device type")?;
            r.i32("device channel data type")?;
            let n = r.count("device channel count", 1)?;
            let mut channels = Vec::with_capacity(n);
            for _ in 0..n {
                channels.push(r.cstr("device channel name")?);
            }
            DataDescription::Device {
                id,
                name,
                serial,
                channels,
            }
        }
        5 => DataDescription::Camera {
            name: r.cstr("camera name")?,
            position: r.vec3("camera position")?,
            orientation: r.vec4("camera orientation")?,
        },
        other => {
            return Err(DecodeError::UnknownDescription {
                kind: other,
                offset: type_offset,
            })
        }
    })
}

fn rigid_body_description(
    r: &mut Reader<'_>,
    v: NatNetVersion,
) -> Result<RigidBodyDescription, DecodeError> {
    let name = r.cstr("rigid body name")?;
    let id = r.i32("rigid body id")?;
    let parent_id = r.i32("rigid body parent id")?;
    let offset = r.vec3("rigid body offset")?;
    let mut markers = Vec::new();
    if v.at_least(3, 0) {
        let n = r.count("rigid body marker count", 16)?;
        let mut offsets = Vec::with_capacity(n);
        for _ in 0..n {
            offsets.push(r.vec3("rigid body marker offset")?);
        }
        let mut labels = Vec::with_capacity(n);
        for _ in 0..n {
            labels.push(r.i32("rigid body marker active label")?);
        }
        for (offset, active_label) in offsets.into_iter().zip(labels) {
            let name = if v.at_least(4, 0) {
                Some(r.cstr("rigid body marker name")?)
            } else {
                None
            };
            markers.push(MarkerDescription {
                offset,
                active_label,
                name,
            });
        }
    }
    Ok(RigidBodyDescription {
        name,
        id,
        parent_id,
        offset,
        markers,
    })
}
