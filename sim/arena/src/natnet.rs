//! What Motive sends: frames of both rigid bodies in its Y-up frame, SERVERINFO and MODELDEF.
//! All three are encoded by perch-natnet's encoder (checked against the official NatNet SDK's
//! decoder by tests/natnetsdk.rs).

use crate::mocap::MocapSample;
use perch_natnet::{
    encode_echo_response, encode_frame, encode_model_def, encode_server_info, position_from_ned,
    quat_from_ned, CameraTicks, EncodeError, FrameOfData, NatNetVersion, RigidBody,
    RigidBodyDescription, Sender, ServerInfo, ServerStream, UpAxis,
};
use std::net::Ipv4Addr;

/// The FRAMEOFDATA of a sample: Y-up, tracking bit per body, camera ticks on the arena clock
/// (`clock_hz`): mid-exposure at the sample's time, transmit `latency_ns` later, data received
/// half-way.
pub fn frame_of(sample: &MocapSample, clock_hz: u64, latency_ns: u64) -> FrameOfData {
    let ticks = |ns: u64| (ns as u128 * clock_hz as u128 / 1_000_000_000) as u64;
    let mut f = FrameOfData::empty(sample.frame_number);
    for b in &sample.bodies {
        f.rigid_bodies.push(RigidBody {
            id: b.id,
            position: position_from_ned(b.position, UpAxis::Y).map(|v| v as f32),
            orientation: quat_from_ned(b.quat_wxyz, UpAxis::Y).map(|v| v as f32),
            markers: Vec::new(),
            mean_error: if b.tracked { 0.0002 } else { 0.0 },
            params: Some(b.tracked as i16),
        });
    }
    f.timestamp = Some(sample.sim_ns as f64 * 1e-9);
    f.ticks = Some(CameraTicks {
        mid_exposure: ticks(sample.sim_ns),
        data_received: ticks(sample.sim_ns + latency_ns / 2),
        transmit: ticks(sample.sim_ns + latency_ns),
    });
    f.params = Some(0);
    f
}

/// Encodes a frame in `version`.
pub fn encode_sample(
    sample: &MocapSample,
    version: NatNetVersion,
    clock_hz: u64,
    latency_ns: u64,
) -> Result<Vec<u8>, EncodeError> {
    encode_frame(&frame_of(sample, clock_hz, latency_ns), version)
}

/// SERVERINFO of the arena: application "Motive" 3.1 (NatNet `version`), clock and data port,
/// and, as Motive in its "multicast" transmission type, the multicast flag and group
/// (`multicast`: the group; `None` = unicast, the group field then holds Motive's default
/// 239.255.42.99 with the flag clear, as Motive sends it).
pub fn server_info(
    version: NatNetVersion,
    clock_hz: u64,
    data_port: u16,
    multicast: Option<Ipv4Addr>,
) -> Result<Vec<u8>, EncodeError> {
    encode_server_info(&ServerInfo {
        sender: Sender {
            app_name: "Motive".into(),
            app_version: [3, 1, 0, 0],
            natnet_version: [version.major, version.minor, 0, 0],
        },
        stream: Some(ServerStream {
            clock_hz,
            data_port,
            multicast: multicast.is_some(),
            multicast_group: multicast.unwrap_or(MOTIVE_MULTICAST_GROUP),
        }),
    })
}

/// Motive's default multicast group.
pub const MOTIVE_MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);

/// ECHORESPONSE (id 13) to an ECHOREQUEST (id 12): the request's stamp back and the arena
/// clock (`clock_hz` ticks of `now_ns`) at its arrival, as Motive answers; `None` when the
/// request is malformed (not 12 bytes: header + u64 stamp).
pub fn echo_response(request: &[u8], now_ns: u64, clock_hz: u64) -> Option<Vec<u8>> {
    let stamp = request.get(4..12)?;
    if request.len() != 12 {
        return None;
    }
    let mut s = [0u8; 8];
    s.copy_from_slice(stamp);
    let ticks = (now_ns as u128 * clock_hz as u128 / 1_000_000_000) as u64;
    Some(encode_echo_response(u64::from_le_bytes(s), ticks))
}

/// MODELDEF (id 5) with one rigid-body description per `(name, id)`, no markers, no parent,
/// no offset (a NUL in a name is dropped: it would end the name early on the wire).
pub fn model_def(version: NatNetVersion, bodies: &[(&str, i32)]) -> Result<Vec<u8>, EncodeError> {
    let descriptions: Vec<RigidBodyDescription> = bodies
        .iter()
        .map(|(name, id)| RigidBodyDescription {
            name: name.replace('\0', ""),
            id: *id,
            parent_id: -1,
            offset: [0.0; 3],
            markers: Vec::new(),
        })
        .collect();
    encode_model_def(&descriptions, version)
}
