//! The absolute-deadline timer: `wait_then` runs its early work in the spin lead, before the
//! deadline, for the tick it then returns.

use perch_common::{now_ns, PeriodicTimer};
use std::time::Duration;

#[test]
fn early_work_runs_in_the_lead_before_the_deadline_of_the_same_tick() {
    let mut timer =
        PeriodicTimer::new(Duration::from_millis(10)).with_spin_lead(Duration::from_millis(2));
    let (mut before_deadline, n) = (0, 20);
    for k in 0..n {
        let mut early = None;
        let tick = timer.wait_then(|index| early = Some((index, now_ns())));
        let (index, at) = early.expect("early work ran");
        assert_eq!((index, tick.index), (k, k), "early work for another tick");
        assert!(at <= tick.deadline_ns + tick.lateness_ns);
        if at < tick.deadline_ns {
            before_deadline += 1;
        }
    }
    // the lead is 2 ms: a shared VM may stall through it now and then, not most of the time
    assert!(
        before_deadline * 2 > n,
        "early work ran before the deadline in only {before_deadline} of {n} ticks"
    );
}

#[test]
fn without_a_lead_early_work_runs_after_the_wake_up() {
    let mut timer = PeriodicTimer::new(Duration::from_millis(5));
    for k in 0..5 {
        let mut at = 0;
        let tick = timer.wait_then(|_| at = now_ns());
        assert_eq!(tick.index, k);
        assert!(
            at >= tick.deadline_ns,
            "ran {} ns early",
            tick.deadline_ns - at
        );
    }
}
