//! The remote operator queryable of a bridge with `operator = false`, over a real Zenoh
//! session on loopback: every request refused and counted, a wildcard or junk request
//! rejected and counted, each answered with why (no pipeline needed: nothing is forwarded).

use perch_bridge::operator::{serve, OperatorCounts};
use perch_remote::{Mode, RemoteAnswer, SessionSpec};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Asks `key` with `payload`: (the reply was Ok, the answer).
fn ask(session: &zenoh::Session, key: &str, payload: &[u8]) -> (bool, RemoteAnswer) {
    let replies = session
        .get(key)
        .payload(payload.to_vec())
        .timeout(Duration::from_secs(5))
        .wait()
        .unwrap_or_else(|e| panic!("query {key}: {e}"));
    let reply = replies
        .recv()
        .unwrap_or_else(|e| panic!("no reply to {key}: {e}"));
    let (ok, bytes) = match reply.result() {
        Ok(s) => (true, s.payload().to_bytes().into_owned()),
        Err(e) => (false, e.payload().to_bytes().into_owned()),
    };
    let a: RemoteAnswer = serde_json::from_slice(&bytes).unwrap_or_else(|e| {
        panic!(
            "the answer to {key} is not a RemoteAnswer ({e}): {}",
            String::from_utf8_lossy(&bytes)
        )
    });
    (ok, a)
}

#[test]
fn requests_are_refused_and_junk_and_wildcards_rejected_each_counted() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let bridge = SessionSpec {
        mode: Mode::Peer,
        listen: vec![ep.clone()],
        connect: vec![],
        credentials: None,
    }
    .open()
    .unwrap_or_else(|e| panic!("{e}"));
    let counts = Arc::new(OperatorCounts::default());
    let _op = serve(&bridge, "bt", false, counts.clone()).unwrap_or_else(|e| panic!("{e}"));
    let laptop = SessionSpec::client(&ep, None)
        .open()
        .unwrap_or_else(|e| panic!("{e}"));
    let key = perch_remote::operator_key("bt");

    let (ok, a) = ask(&laptop, &key, br#"{"op": "abort"}"#);
    assert!(!ok && !a.taken, "{a:?}");
    assert!(a.message.contains("operator = false"), "{}", a.message);
    let (ok, a) = ask(&laptop, "perch/v1/*/operator", br#"{"op": "abort"}"#);
    assert!(!ok && !a.taken);
    assert!(a.message.contains("no wildcards"), "{}", a.message);

    // a request with operator = false but junk in it: refused first (nothing is read)
    let (ok, a) = ask(&laptop, &key, b"junk");
    assert!(!ok && a.message.contains("operator = false"));
    // another namespace's key: no queryable of this bridge matches, so it is never asked
    // (and counts nothing); the query ends with no reply, before its timeout
    let t0 = std::time::Instant::now();
    let replies = laptop
        .get("perch/v1/other/operator")
        .payload(br#"{"op": "abort"}"#.to_vec())
        .timeout(Duration::from_secs(3))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(replies.recv().is_err(), "a reply from another namespace");
    println!("a query nobody answers ends in {:?}", t0.elapsed());
    let t = counts.totals();
    assert_eq!(
        (t.received, t.refused, t.rejected, t.taken),
        (3, 2, 1, 0),
        "{t:?}"
    );
}
