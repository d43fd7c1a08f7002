//! The iceoryx2 ports every process uses: an [`Outlet`] reaches a listener-less [`Reader`]
//! (guidance's inputs) and an [`Inlet`] (which is also woken), over real shared memory.

use perch_common::{Inlet, Outlet, PerchNode};
use perch_ipc::{BenchHop, Topic};
use std::time::Duration;

/// A node of its own in namespace `<tag><pid>`, with a buffered inlet and an outlet on the
/// bench's hop topic.
fn hop_ports(tag: &str) -> (PerchNode, Inlet<BenchHop>, Outlet<BenchHop>) {
    let ns = format!("{tag}{}", std::process::id());
    let node = PerchNode::new(&format!("{tag}-test"), &ns).expect("node");
    let inlet = node
        .inlet_buffered::<BenchHop>(Topic::BenchHop, 8)
        .expect("inlet");
    let outlet = node.outlet::<BenchHop>(Topic::BenchHop).expect("outlet");
    (node, inlet, outlet)
}

fn hop(seq: u64, publish_ns: u64) -> BenchHop {
    BenchHop {
        seq,
        publish_ns,
        ..BenchHop::default()
    }
}

#[test]
fn a_reader_takes_samples_without_a_listener_and_an_inlet_is_woken() {
    let (node, inlet, mut outlet) = hop_ports("ports");
    let reader = node
        .reader_buffered::<BenchHop>(Topic::BenchHop, 8)
        .expect("reader");

    assert!(!reader.has_samples());
    assert_eq!(reader.latest(), None);
    for _ in 0..3 {
        outlet.publish(hop).expect("publish");
    }
    assert_eq!(outlet.seq(), 3);

    // the reader sees them in order, from shared memory
    assert!(reader.has_samples());
    let first = reader.next().expect("first sample");
    let newest = reader.latest().expect("the newest sample");
    assert_eq!((first.seq, newest.seq), (1, 3));
    assert!(newest.publish_ns >= first.publish_ns && first.publish_ns > 0);
    assert!(!reader.has_samples());
    assert_eq!(reader.errors(), 0);

    // the inlet was notified and holds its own copy of the three
    assert!(inlet.wait_event(Duration::from_secs(1)), "no notification");
    let seqs: Vec<u64> = std::iter::from_fn(|| inlet.next()).map(|h| h.seq).collect();
    assert_eq!(seqs, [1, 2, 3]);
    inlet.drain_events();
    assert!(!inlet.wait_event(Duration::from_millis(1)));
}

#[test]
fn a_sample_loaned_ahead_is_published_in_order_and_an_unpublished_loan_goes_back() {
    let (_node, inlet, mut outlet) = hop_ports("loans");

    // loaned ahead, then published: numbered and stamped at the publish, not at the loan
    let loan = outlet.loan().expect("loan");
    let loaned_at = perch_common::now_ns();
    let seq = outlet.publish_loaned(Some(loan), hop).expect("publish");
    assert_eq!(seq, 1);
    // a loan dropped unpublished (guidance's tick without a setpoint) returns to the pool:
    // far more of them than the pool holds, and publishing still works
    for _ in 0..1000 {
        drop(outlet.loan().expect("loan after dropped loans"));
    }
    assert_eq!(outlet.publish_loaned(None, hop).expect("publish"), 2);
    assert_eq!(outlet.publish(hop).expect("publish"), 3);

    assert!(inlet.wait_event(Duration::from_secs(1)), "no notification");
    let got: Vec<BenchHop> = std::iter::from_fn(|| inlet.next()).collect();
    assert_eq!(got.iter().map(|h| h.seq).collect::<Vec<_>>(), [1, 2, 3]);
    assert!(got[0].publish_ns >= loaned_at, "stamped at the loan");
    assert_eq!(outlet.seq(), 3);
}
