//! The encoder: [`FrameOfData`] (and a few small messages) -> datagram bytes, in the layout of
//! any supported version (the mirror of the decoder). Used by `perch-natnet-sim` (3.0) and by
//! the round-trip tests. Fields a version does not carry are not written; an absent optional
//! field that the version does carry is written as 0.

use crate::*;

struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    fn header(id: u16) -> Self {
        let mut buf = Vec::with_capacity(512);
        buf.extend_from_slice(&id.to_le_bytes());
        buf.extend_from_slice(&[0, 0]);
        Self { buf }
    }
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn i16(&mut self, v: i16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn vec3(&mut self, v: &[f32; 3]) {
        v.iter().for_each(|x| self.f32(*x));
    }
    fn vec4(&mut self, v: &[f32; 4]) {
        v.iter().for_each(|x| self.f32(*x));
    }
    fn count(&mut self, n: usize) {
        self.i32(n.min(i32::MAX as usize) as i32);
    }
    fn cstr(&mut self, what: &'static str, s: &str) -> Result<(), EncodeError> {
        if s.as_bytes().contains(&0) {
            return Err(EncodeError::NulInString {
                what,
                text: s.into(),
            });
        }
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        Ok(())
    }
    fn fixed_str(&mut self, what: &'static str, s: &str, n: usize) -> Result<(), EncodeError> {
        if s.as_bytes().contains(&0) {
            return Err(EncodeError::NulInString {
                what,
                text: s.into(),
            });
        }
        // keep one NUL at the end, cut at a character boundary
        let mut len = s.len().min(n - 1);
        while !s.is_char_boundary(len) {
            len -= 1;
        }
        self.buf.extend_from_slice(&s.as_bytes()[..len]);
        self.buf.resize(self.buf.len() + n - len, 0);
        Ok(())
    }
    /// In 4.1 writes a size placeholder, runs `body`, and patches the size; else just `body`.
    fn section(
        &mut self,
        v: NatNetVersion,
        body: impl FnOnce(&mut Self) -> Result<(), EncodeError>,
    ) -> Result<(), EncodeError> {
        if !v.has_section_sizes() {
            return body(self);
        }
        let at = self.buf.len();
        self.i32(0);
        body(self)?;
        let size = (self.buf.len() - at - 4) as i32;
        self.buf[at..at + 4].copy_from_slice(&size.to_le_bytes());
        Ok(())
    }
    fn finish(mut self, what: &'static str) -> Result<Vec<u8>, EncodeError> {
        let len = self.buf.len() - 4;
        if len > u16::MAX as usize {
            return Err(EncodeError::TooLarge { what, len });
        }
        self.buf[2..4].copy_from_slice(&(len as u16).to_le_bytes());
        Ok(self.buf)
    }
}

/// Encodes a FRAMEOFDATA datagram in the layout of `version`.
pub fn encode_frame(frame: &FrameOfData, version: NatNetVersion) -> Result<Vec<u8>, EncodeError> {
    let v = version;
    let f = frame;
    let mut w = Writer::header(message_id::FRAMEOFDATA);
    w.i32(f.frame_number);

    w.count(f.marker_sets.len());
    w.section(v, |w| {
        for s in &f.marker_sets {
            w.cstr("marker set name", &s.name)?;
            w.count(s.markers.len());
            s.markers.iter().for_each(|m| w.vec3(m));
        }
        Ok(())
    })?;

    w.count(f.other_markers.len());
    w.section(v, |w| {
        f.other_markers.iter().for_each(|m| w.vec3(m));
        Ok(())
    })?;

    w.count(f.rigid_bodies.len());
    w.section(v, |w| {
        f.rigid_bodies.iter().for_each(|b| rigid_body(w, v, b));
        Ok(())
    })?;

    w.count(f.skeletons.len());
    w.section(v, |w| {
        for s in &f.skeletons {
            w.i32(s.id);
            w.count(s.bones.len());
            s.bones.iter().for_each(|b| rigid_body(w, v, b));
        }
        Ok(())
    })?;

    if v.at_least(4, 1) {
        let empty = RawSection::default();
        let a = f.assets.as_ref().unwrap_or(&empty);
        w.i32(a.count);
        w.count(a.bytes.len());
        w.buf.extend_from_slice(&a.bytes);
    }

    w.count(f.labeled_markers.len());
    w.section(v, |w| {
        for m in &f.labeled_markers {
            w.i32(m.id);
            w.vec3(&m.position);
            w.f32(m.size);
            if v.at_least(2, 6) {
                w.i16(m.params.unwrap_or(0));
            }
            if v.at_least(3, 0) {
                w.f32(m.residual.unwrap_or(0.0));
            }
        }
        Ok(())
    })?;

    if v.at_least(2, 9) {
        analog(&mut w, v, &f.force_plates)?;
    }
    if v.at_least(2, 11) {
        analog(&mut w, v, &f.devices)?;
    }

    if v.major < 3 {
        w.f32(f.software_latency.unwrap_or(0.0));
    }
    w.u32(f.timecode);
    w.u32(f.timecode_subframe);
    if v.at_least(2, 7) {
        w.f64(f.timestamp.unwrap_or(0.0));
    } else if v.at_least(2, 6) {
        w.f32(f.timestamp.unwrap_or(0.0) as f32);
    }
    if v.at_least(3, 0) {
        let t = f.ticks.unwrap_or(CameraTicks {
            mid_exposure: 0,
            data_received: 0,
            transmit: 0,
        });
        w.u64(t.mid_exposure);
        w.u64(t.data_received);
        w.u64(t.transmit);
    }
    if v.at_least(4, 1) {
        let p = f.precision_timestamp.unwrap_or(PrecisionTimestamp {
            secs: 0,
            fraction: 0,
        });
        w.u32(p.secs);
        w.u32(p.fraction);
    }
    if v.at_least(2, 6) {
        w.i16(f.params.unwrap_or(0));
    }
    w.i32(0); // end-of-data tag
    w.finish("FRAMEOFDATA")
}

fn rigid_body(w: &mut Writer, v: NatNetVersion, b: &RigidBody) {
    w.i32(b.id);
    w.vec3(&b.position);
    w.vec4(&b.orientation);
    if v.major < 3 {
        w.count(b.markers.len());
        b.markers.iter().for_each(|m| w.vec3(&m.position));
        b.markers.iter().for_each(|m| w.i32(m.id));
        b.markers.iter().for_each(|m| w.f32(m.size));
    }
    w.f32(b.mean_error);
    if v.at_least(2, 6) {
        w.i16(b.params.unwrap_or(0));
    }
}

fn analog(w: &mut Writer, v: NatNetVersion, items: &[AnalogData]) -> Result<(), EncodeError> {
    w.count(items.len());
    w.section(v, |w| {
        for d in items {
            w.i32(d.id);
            w.count(d.channels.len());
            for c in &d.channels {
                w.count(c.len());
                c.iter().for_each(|s| w.f32(*s));
            }
        }
        Ok(())
    })
}

fn sender(w: &mut Writer, s: &Sender) -> Result<(), EncodeError> {
    w.fixed_str("application name", &s.app_name, 256)?;
    s.app_version.iter().for_each(|b| w.u8(*b));
    s.natnet_version.iter().for_each(|b| w.u8(*b));
    Ok(())
}

/// Encodes a SERVERINFO datagram (with the 3.0+ stream part when `info.stream` is set).
pub fn encode_server_info(info: &ServerInfo) -> Result<Vec<u8>, EncodeError> {
    let mut w = Writer::header(message_id::SERVERINFO);
    sender(&mut w, &info.sender)?;
    if let Some(s) = &info.stream {
        w.u64(s.clock_hz);
        w.u16(s.data_port);
        w.u8(s.multicast as u8);
        s.multicast_group.octets().iter().for_each(|b| w.u8(*b));
    }
    w.finish("SERVERINFO")
}

/// Encodes an ECHOREQUEST datagram.
pub fn encode_echo_request(stamp: u64) -> Vec<u8> {
    let mut w = Writer::header(message_id::ECHOREQUEST);
    w.u64(stamp);
    w.buf[2..4].copy_from_slice(&8u16.to_le_bytes());
    w.buf
}

/// Encodes an ECHORESPONSE datagram.
pub fn encode_echo_response(request_stamp: u64, received_stamp: u64) -> Vec<u8> {
    let mut w = Writer::header(message_id::ECHORESPONSE);
    w.u64(request_stamp);
    w.u64(received_stamp);
    w.buf[2..4].copy_from_slice(&16u16.to_le_bytes());
    w.buf
}

/// Encodes a CONNECT datagram: the client's `sSender` (application, its version, the NatNet
/// version it speaks), as the SDK's `NatNetClient` sends to the command port.
pub fn encode_connect(client: &Sender) -> Result<Vec<u8>, EncodeError> {
    let mut w = Writer::header(message_id::CONNECT);
    sender(&mut w, client)?;
    w.finish("CONNECT")
}

/// Encodes a message that is a header only: REQUEST_MODELDEF, KEEPALIVE, DISCONNECT, ...
pub fn encode_empty(id: u16) -> Vec<u8> {
    let mut b = id.to_le_bytes().to_vec();
    b.extend_from_slice(&[0, 0]);
    b
}

/// Encodes a MODELDEF datagram of rigid-body descriptions (with their markers from 3.0, the
/// markers' names from 4.0, a byte size per description from 4.1): the mirror of the decoder.
pub fn encode_model_def(
    bodies: &[RigidBodyDescription],
    version: NatNetVersion,
) -> Result<Vec<u8>, EncodeError> {
    let v = version;
    let mut w = Writer::header(message_id::MODELDEF);
    w.count(bodies.len());
    for b in bodies {
        w.i32(1); // type: rigid body
        w.section(v, |w| {
            w.cstr("rigid body name", &b.name)?;
            w.i32(b.id);
            w.i32(b.parent_id);
            w.vec3(&b.offset);
            if v.at_least(3, 0) {
                w.count(b.markers.len());
                b.markers.iter().for_each(|m| w.vec3(&m.offset));
                b.markers.iter().for_each(|m| w.i32(m.active_label));
                if v.at_least(4, 0) {
                    for m in &b.markers {
                        w.cstr("marker name", m.name.as_deref().unwrap_or(""))?;
                    }
                }
            }
            Ok(())
        })?;
    }
    w.finish("MODELDEF")
}
