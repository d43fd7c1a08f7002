//! Preflight's own NatNet command socket to Motive: CONNECT -> SERVERINFO, REQUEST_MODELDEF
//! -> MODELDEF, through the NatNet [`Session`]. Motive (and the arena) serve several command
//! clients, so this never disturbs mocap's own session; frames that Motive unicasts to this
//! socket meanwhile are ignored, and a DISCONNECT ends it.
//!
//! The only file of the supervisor that uses the NatNet client: the other checks take the
//! NatNet types ([`BodyRef`], [`NatNetVersion`], [`UpAxis`]) from here.

pub use perch_natnet::{BodyRef, NatNetVersion, UpAxis};
use perch_natnet::{Session, SessionConfig};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// What Motive's command channel said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServerSeen {
    /// SERVERINFO: application name, its version, its NatNet version.
    pub info: Option<(String, [u8; 4], [u8; 4])>,
    /// MODELDEF's rigid bodies (name, id).
    pub bodies: Option<Vec<(String, i32)>>,
}

/// The NatNet command socket could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// Binding the socket or setting its timeout.
    #[error("cannot open a UDP socket for the NatNet command channel: {0}")]
    Socket(#[from] std::io::Error),
}

/// Motive's answers on our own command socket, within `timeout`.
pub fn probe_server(
    server: SocketAddr,
    version: Option<NatNetVersion>,
    timeout: Duration,
) -> Result<ServerSeen, ProbeError> {
    let bind = if server.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    };
    let sock = UdpSocket::bind(bind)?;
    sock.set_read_timeout(Some(Duration::from_millis(50)))?;
    let mut session = Session::new(SessionConfig::new(server, version, 0));
    let t0 = Instant::now();
    let mut buf = vec![0u8; 65536];
    while t0.elapsed() < timeout {
        let now = perch_common::now_ns();
        for d in session.poll(now) {
            let _ = sock.send_to(&d, server);
        }
        if let Ok((n, src)) = sock.recv_from(&mut buf) {
            if src == server {
                match perch_natnet::peek_message_id(&buf[..n]) {
                    Some(perch_natnet::message_id::FRAMEOFDATA) => session.heard(now),
                    _ => {
                        session.handle(&buf[..n], perch_common::now_ns());
                    }
                }
            }
        }
        if session.server_info().is_some() && session.bodies().is_some() {
            break;
        }
    }
    if session.connected() {
        let _ = sock.send_to(
            &perch_natnet::encode_empty(perch_natnet::message_id::DISCONNECT),
            server,
        );
    }
    Ok(ServerSeen {
        info: session.server_info().map(|i| {
            (
                i.sender.app_name.clone(),
                i.sender.app_version,
                i.sender.natnet_version,
            )
        }),
        bodies: session.bodies().map(<[_]>::to_vec),
    })
}
