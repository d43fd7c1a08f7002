//! # perch-remote: the pipeline's services across hosts, over Zenoh
//!
//! What `perch-bridge` (on the ground station) and the CLI's `--remote` (on a laptop) share,
//! so that the two cannot disagree:
//! - **Keys.** A bridged service keeps its iceoryx2 name as its Zenoh key:
//!   `perch/v1/<namespace>/mocap/frame`, `.../guidance/setpoint`, `.../safety/verdict`,
//!   `.../supervisor/status`, `.../<process>/stats`, ... ([`key`]). Remote operator requests
//!   are Zenoh queries on `perch/v1/<namespace>/operator` ([`operator_key`]); the bridge's
//!   reply is the acknowledgement.
//! - **Encoding.** Each sample is the message's serde form in CBOR (RFC 8949), with the Zenoh
//!   encoding `application/cbor;<type name>`, the type name carrying the contract version
//!   (`perch.v1.MocapFrame`) ([`encode`], [`decode`]). CBOR rather than the raw `repr(C)`
//!   bytes: the bytes of a struct are only meaningful to a binary of the same contract,
//!   layout and endianness, and reading them back needs `unsafe`; CBOR is decoded with
//!   checks (a foreign or truncated payload is an error, never undefined behaviour), is read
//!   by any Zenoh client (Python `cbor2`, ...), and, unlike JSON, carries NaN and the
//!   infinities, which the messages use for "unknown" (an invalid body's pose). A frame is
//!   about 0.6 kB.
//! - **The session.** [`SessionSpec`] turns the mode, endpoints and credentials into a Zenoh
//!   configuration: multicast scouting off (a bridge is reached at the endpoints it is
//!   given, never found by whoever listens on the lab's network), TCP endpoints only, and
//!   user/password authentication from a file of `user:password` lines.
//! - **Remote operator requests.** [`RemoteRequest`] (JSON: `{"op": "abort"}`,
//!   `{"op": "land", "law": "jerk-limited"}`) and [`RemoteAnswer`] (`{"taken": bool,
//!   "message": LINE}`, the line the `perch` command prints).
//!
//! ## The dependency
//! [`zenoh`] 1.10 (Eclipse Zenoh, the engine the design names for crossing hosts) with
//! `default-features = false` and the features `transport_tcp` and `auth_usrpwd` only: no
//! QUIC, TLS or WebSocket transports, so no rustls/ring/quinn build on the station. iceoryx2's
//! own Zenoh tunnel was the first choice, since it would carry the services without a
//! second encoding; its releases (`iceoryx2-tunnel` and `iceoryx2-tunnel-zenoh` 0.8.1,
//! `iceoryx2-services-tunnel` 0.9.3) are built against iceoryx2 0.8 and 0.9, not the 0.10
//! every perch process uses, and a tunnel of another iceoryx2 cannot open our services.
//! The tunnel also mirrors services as they are, so it has no place for access control on
//! operator requests, which the bridge must have.
//!
//! ```
//! use perch_ipc::{MocapFrame, Topic};
//! let frame = MocapFrame { seq: 7, ..Default::default() };
//! let bytes = perch_remote::encode(&frame).unwrap();
//! let back: MocapFrame = perch_remote::decode(perch_remote::schema_of::<MocapFrame>(), &bytes).unwrap();
//! assert_eq!(back.seq, 7);
//! assert_eq!(perch_remote::key("lab", Topic::Frame), "perch/v1/lab/mocap/frame");
//! ```

mod operator;
mod session;
mod topics;

pub use operator::{RemoteAnswer, RemoteRequest, RequestError};
pub use session::{Credentials, CredentialsError, Mode, SessionError, SessionSpec};
pub use topics::{bridged_topics, topic_names, Bridged, TopicError, DEFAULT_TOPICS, TOPIC_NAMES};

use perch_ipc::{Topic, CONTRACT};
use serde::{de::DeserializeOwned, Serialize};

/// The Zenoh key of a topic: its iceoryx2 service name, `perch/v1/<ns>/<topic>`.
pub fn key(ns: &str, topic: Topic) -> String {
    topic.service_name(ns)
}

/// The key of the remote operator requests: `perch/v1/<ns>/operator` (a Zenoh queryable of
/// the bridge; the reply is the acknowledgement).
pub fn operator_key(ns: &str) -> String {
    format!("perch/{CONTRACT}/{ns}/operator")
}

/// The schema (the versioned type name, e.g. `perch.v1.MocapFrame`) of a bridged type.
pub fn schema_of<T: Bridged>() -> &'static str {
    T::SCHEMA
}

/// The Zenoh encoding of a bridged sample of type `T`: `application/cbor;perch.v1.<Type>`.
pub fn encoding_of<T: Bridged>() -> zenoh::bytes::Encoding {
    zenoh::bytes::Encoding::APPLICATION_CBOR.with_schema(T::SCHEMA)
}

/// Encoding or decoding a sample failed.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The message could not be written as CBOR.
    #[error("cannot encode the sample as CBOR: {0}")]
    Encode(String),
    /// The payload is not a CBOR form of the expected message.
    #[error("the payload ({bytes} bytes) is not a CBOR {schema}: {cause}")]
    Decode {
        /// The expected type.
        schema: &'static str,
        /// The payload's size.
        bytes: usize,
        /// Why.
        cause: String,
    },
    /// The sample says it is another type (or another contract version).
    #[error("the sample's encoding is `{got}`, expected `application/cbor;{expected}` (another message on this key, or a bridge of another contract)")]
    WrongSchema {
        /// The expected schema.
        expected: &'static str,
        /// The encoding received.
        got: String,
    },
}

/// The CBOR form of a message.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CodecError> {
    let mut out = Vec::with_capacity(1024);
    ciborium::into_writer(msg, &mut out).map_err(|e| CodecError::Encode(e.to_string()))?;
    Ok(out)
}

/// A message from its CBOR form (`schema` names it in the error).
pub fn decode<T: DeserializeOwned>(schema: &'static str, bytes: &[u8]) -> Result<T, CodecError> {
    ciborium::from_reader(bytes).map_err(|e| CodecError::Decode {
        schema,
        bytes: bytes.len(),
        cause: e.to_string(),
    })
}

/// A bridged Zenoh sample as a `T`: checks its encoding names `T`'s schema, then decodes it.
pub fn decode_sample<T: Bridged>(sample: &zenoh::sample::Sample) -> Result<T, CodecError> {
    let expected = encoding_of::<T>();
    if sample.encoding() != &expected {
        return Err(CodecError::WrongSchema {
            expected: T::SCHEMA,
            got: sample.encoding().to_string(),
        });
    }
    decode(T::SCHEMA, &sample.payload().to_bytes())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use perch_ipc::*;

    #[test]
    fn every_bridged_type_round_trips_nan_included() {
        let mut f = MocapFrame {
            seq: 42,
            ..Default::default()
        };
        f.bodies[0].position = [f64::NAN, 1.0, f64::INFINITY];
        let b = encode(&f).unwrap();
        let g: MocapFrame = decode(MocapFrame::SCHEMA, &b).unwrap();
        assert_eq!(g.seq, 42);
        assert!(g.bodies[0].position[0].is_nan());
        assert!(g.bodies[0].position[2].is_infinite() && g.bodies[0].position[2] > 0.0);
        assert!(b.len() < 1500, "a frame is {} bytes", b.len());

        let mut s = ProcessStats {
            n_counters: 1,
            ..Default::default()
        };
        s.counters[0] = Counter {
            name: Name::new("rejected"),
            value: 3,
        };
        let t: ProcessStats = decode(ProcessStats::SCHEMA, &encode(&s).unwrap()).unwrap();
        assert_eq!(t, s);
        let st = SupervisorStatus::default();
        let u: SupervisorStatus = decode(SupervisorStatus::SCHEMA, &encode(&st).unwrap()).unwrap();
        assert_eq!(u, st);
        let v = VehicleStatus::default();
        let w: VehicleStatus = decode(VehicleStatus::SCHEMA, &encode(&v).unwrap()).unwrap();
        assert_eq!(w, v);
    }

    #[test]
    fn a_foreign_or_truncated_payload_is_an_error_naming_the_type() {
        let f = MocapFrame::default();
        let b = encode(&f).unwrap();
        let e = decode::<MocapFrame>(MocapFrame::SCHEMA, &b[..b.len() / 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("perch.v1.MocapFrame"), "{e}");
        let e = decode::<MocapFrame>(MocapFrame::SCHEMA, b"{\"seq\": 1}")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a CBOR"), "{e}");
        // a verdict is not a frame
        let v = encode(&Verdict::default()).unwrap();
        assert!(decode::<MocapFrame>(MocapFrame::SCHEMA, &v).is_err());
    }

    #[test]
    fn keys_are_the_service_names() {
        assert_eq!(key("x", Topic::Verdict), "perch/v1/x/safety/verdict");
        assert_eq!(
            key("x", Topic::Stats("guidance")),
            "perch/v1/x/guidance/stats"
        );
        assert_eq!(operator_key("x"), "perch/v1/x/operator");
        assert_eq!(
            encoding_of::<Setpoint>().to_string(),
            "application/cbor;perch.v1.Setpoint"
        );
    }
}
