//! The whole bridge in this process (`run`), as a Zenoh client of a router-like peer that a
//! laptop also reaches: its own stats (`bridge/stats`, published every second) travel through
//! the iceoryx2 service, its subscriber, the queue and the publisher thread to the peer, and
//! decode there; a query on the key gets the newest; a stop request ends it with its totals.

use perch_common::{PipelineFile, Shutdown};
use perch_ipc::ProcessStats;
use perch_remote::{Mode, SessionSpec};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_client_bridge_publishes_through_the_peer_it_connects_to() {
    let ns = format!("bc{}", std::process::id());
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    // the peer (a router's place), which the bridge connects to
    let peer = SessionSpec {
        mode: Mode::Peer,
        listen: vec![ep.clone()],
        connect: vec![],
        credentials: None,
    }
    .open()
    .unwrap_or_else(|e| panic!("{e}"));
    let key = format!("perch/v1/{ns}/bridge/stats");
    let sub = peer.declare_subscriber(&key).wait().expect("subscriber");

    let text = format!(
        "[bridge]\nmode = \"client\"\nlisten = []\nconnect = [\"{ep}\"]\ntopics = [\"stats\"]\nnice = 0\n"
    );
    let file = PipelineFile::parse(PathBuf::from("/tmp/bridge-client.toml"), &text)
        .unwrap_or_else(|e| panic!("{e}"));
    let cfg = perch_bridge::BridgeConfig::load(&file).unwrap_or_else(|e| panic!("{e}"));
    let stop = Shutdown::manual();
    let s2 = stop.clone();
    let ns2 = ns.clone();
    let bridge = std::thread::spawn(move || perch_bridge::run(&cfg, &ns2, &s2));

    let t0 = Instant::now();
    let mut got: Vec<ProcessStats> = Vec::new();
    while got.len() < 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "{} stats on {key} within 10 s",
            got.len()
        );
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(200)) {
            got.push(perch_remote::decode_sample(&s).unwrap_or_else(|e| panic!("{e}")));
        }
    }
    assert!(got.iter().all(|s| s.process.as_str() == "bridge"));
    assert_eq!(got[0].pid, std::process::id());
    assert!(got[1].seq > got[0].seq);
    // the second second's stats count what the first second's were
    assert!(
        got[1].counter("published").unwrap_or(0) >= 1,
        "{:?}",
        got[1].counters()
    );
    // a query on the key is answered with the newest sample (a late joiner's history)
    let replies = peer
        .get(&key)
        .timeout(Duration::from_secs(3))
        .wait()
        .expect("query");
    let reply = replies.recv().expect("a reply with the newest stats");
    let sample = reply.result().expect("a sample, not an error");
    let newest: ProcessStats =
        perch_remote::decode_sample(sample).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        newest.seq >= got[1].seq,
        "{} after {}",
        newest.seq,
        got[1].seq
    );
    stop.request();
    let totals = bridge
        .join()
        .expect("the bridge thread")
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(totals.published >= 2 && totals.dropped == 0, "{totals:?}");
}
