//! Loop figures and their stats message: a figures reset at a set time (how `perch bench`
//! leaves the warm-up out), over a real stats service.

use perch_common::{now_ns, parse_figures_from, Figures, PerchNode, StatsOutlet};
use perch_ipc::{ProcessStats, Topic};

fn published(reader: &perch_common::Reader<ProcessStats>) -> ProcessStats {
    reader.latest().expect("a stats sample")
}

#[test]
fn the_figures_drop_what_they_hold_once_the_set_time_passes() {
    let ns = format!("stats{}", std::process::id());
    let node = PerchNode::new("stats-test", &ns).expect("node");
    let reader = node
        .reader_buffered::<ProcessStats>(Topic::Stats("guidance"), 4)
        .expect("reader");
    let mut stats = StatsOutlet::new(&node, "guidance").expect("stats outlet");
    let mut wake = Figures::new("wake", 10_000_000);
    let mut compute = Figures::new("compute", 10_000_000);
    for k in 1..=50 {
        wake.record(k * 1000);
        compute.record(500);
    }
    wake.miss(2);
    let from = now_ns() + 30_000_000;
    stats.figures_from(Some(from));

    // before the set time: published as they are
    assert!(stats.maybe_publish(&mut [&mut wake, &mut compute], &[("ticks", 50)]));
    let s = published(&reader);
    let w = s.find_loop("wake").expect("wake figures");
    assert_eq!((w.count, w.missed), (50, 2));
    assert_eq!(s.counter("ticks"), Some(50));

    // the first call after it resets them (publishing or not)
    while now_ns() < from {
        std::hint::spin_loop();
    }
    assert!(!stats.maybe_publish(&mut [&mut wake, &mut compute], &[("ticks", 51)]));
    assert_eq!((wake.count(), wake.missed(), compute.count()), (0, 0, 0));
    for _ in 0..3 {
        wake.record(7000);
    }
    // once: later calls keep what was recorded since
    stats.maybe_publish(&mut [&mut wake, &mut compute], &[("ticks", 54)]);
    assert_eq!(wake.count(), 3);
    stats.publish(&[&wake, &compute], &[("ticks", 54)]);
    let s = published(&reader);
    let w = s.find_loop("wake").expect("wake figures");
    assert_eq!((w.count, w.missed, w.p50_ns / 1000), (3, 0, 7));
    // counters are the process's own and are not reset
    assert_eq!(s.counter("ticks"), Some(54));
}

#[test]
fn a_figures_start_time_that_is_not_a_number_is_a_clear_error() {
    assert_eq!(parse_figures_from(" 123456789 "), Ok(123_456_789));
    let e = parse_figures_from("soon").expect_err("not a number");
    assert!(
        e.contains("PERCH_FIGURES_FROM_NS") && e.contains("soon"),
        "{e}"
    );
    assert!(parse_figures_from("-5").is_err());
}
