//! The disciplined loop without I/O: a simulated grid and simulated frame arrivals (rate
//! offsets, jitter, dropouts, a stream that stops, a stream at another rate), the lock's
//! corrections applied as the process applies them to its timer.

use perch_guidance::{FrameLock, FrameLockConfig, LockState};

const P: u64 = 10_000_000; // 100 Hz, ns

/// A run of `ticks` ticks of a grid starting at `grid0`, frames arriving at `first +
/// k * frame_period + jitter(k)` unless `drop(k)`; returns the lock, the frame age at each tick
/// (ns, None before the first frame), and the largest shift applied.
fn fly(
    cfg: &FrameLockConfig,
    ticks: u64,
    grid0: u64,
    first: u64,
    frame_period: f64,
    jitter: impl Fn(u64) -> i64,
    drop: impl Fn(u64) -> bool,
) -> (FrameLock, Vec<Option<u64>>, i64) {
    let mut lock = FrameLock::new(cfg, P);
    let mut deadline = grid0;
    let mut k = 0u64; // the next frame
    let mut ages = Vec::new();
    let mut last: Option<u64> = None;
    let mut largest = 0i64;
    for _ in 0..ticks {
        // every frame that arrived by the deadline (the tick reads the latest)
        let mut new = false;
        loop {
            let at = (first as f64 + k as f64 * frame_period) as i64 + jitter(k);
            let at = at as u64;
            if at > deadline {
                break;
            }
            if !drop(k) {
                lock.on_frame(at);
                last = Some(at);
                new = true;
            }
            k += 1;
        }
        ages.push(last.map(|a| deadline - a));
        lock.on_tick(new);
        let next = deadline + P;
        let shift = lock.correction(next, deadline + 50_000);
        largest = largest.max(shift.abs());
        deadline = next.saturating_add_signed(shift);
    }
    (lock, ages, largest)
}

fn pseudo_jitter(k: u64, amplitude_ns: i64) -> i64 {
    // deterministic, zero-mean, spread over [-amplitude, amplitude]
    let x = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
    (x as i64 % (2 * amplitude_ns + 1)) - amplitude_ns
}

fn p50(v: &mut [u64]) -> u64 {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn from_the_worst_phase_it_locks_the_ticks_the_margin_after_their_frames() {
    let cfg = FrameLockConfig::default();
    // the frames arrive 5 ms after the free-running grid's deadlines: the worst phase
    let (lock, ages, largest) = fly(
        &cfg,
        1000,
        1_000_000_000,
        1_000_000_000 + P / 2,
        P as f64,
        |k| pseudo_jitter(k, 60_000),
        |_| false,
    );
    assert_eq!(lock.state(), LockState::Locked);
    assert!(
        largest <= (cfg.max_slew_us * 1000) as i64,
        "a slew of {largest} ns"
    );
    // the last 5 s: every tick used a frame the margin old, give or take the jitter
    let margin = cfg.margin_us * 1000;
    let mut tail: Vec<u64> = ages[500..].iter().map(|a| a.expect("frames")).collect();
    let med = p50(&mut tail);
    let worst = *tail.iter().max().unwrap_or(&0);
    println!(
        "frame age at tick, locked: p50 {} us, max {} us",
        med / 1000,
        worst / 1000
    );
    assert!(
        med.abs_diff(margin) < 100_000,
        "p50 {med} ns, margin {margin} ns"
    );
    assert!(worst < margin + 700_000, "max {worst} ns");
    // free-running the same frames are 5 ms old
    let off = FrameLockConfig {
        enabled: false,
        ..cfg
    };
    let (lock, ages, largest) = fly(
        &off,
        1000,
        1_000_000_000,
        1_000_000_000 + P / 2,
        P as f64,
        |k| pseudo_jitter(k, 60_000),
        |_| false,
    );
    assert_eq!(lock.state(), LockState::FreeRunning);
    assert_eq!(largest, 0);
    let mut tail: Vec<u64> = ages[500..].iter().map(|a| a.expect("frames")).collect();
    assert!(p50(&mut tail) > 4_000_000);
}

#[test]
fn a_clock_rate_offset_is_taken_up_and_the_lock_holds() {
    // Motive's 100 Hz 100 ppm slow against this host's clock
    let cfg = FrameLockConfig::default();
    let (lock, ages, _) = fly(
        &cfg,
        3000,
        0,
        3_000_000,
        P as f64 * 1.0001,
        |k| pseudo_jitter(k, 30_000),
        |_| false,
    );
    assert_eq!(lock.state(), LockState::Locked);
    let mut tail: Vec<u64> = ages[1500..].iter().map(|a| a.expect("frames")).collect();
    let med = p50(&mut tail);
    let margin = cfg.margin_us * 1000;
    assert!(
        med.abs_diff(margin) < 150_000,
        "p50 {med} ns, margin {margin} ns"
    );
}

#[test]
fn dropped_frames_are_counted_and_never_hold_a_tick() {
    let cfg = FrameLockConfig::default();
    // one frame in 50 never arrives
    let (lock, ages, _) = fly(
        &cfg,
        2000,
        0,
        4_000_000,
        P as f64,
        |_| 0,
        |k| k % 50 == 49 && k > 600,
    );
    assert_eq!(lock.state(), LockState::Locked);
    assert!(lock.late_frames() >= 25, "{} late", lock.late_frames());
    // every tick ran (the simulation ticks on its grid): a dropped frame's tick used the one
    // before it, a period older
    let oldest = ages[1000..]
        .iter()
        .map(|a| a.expect("frames"))
        .max()
        .unwrap_or(0);
    let margin = cfg.margin_us * 1000;
    assert!(oldest > P && oldest < P + margin + 700_000, "{oldest} ns");
}

#[test]
fn a_stream_that_stops_or_runs_at_another_rate_leaves_the_loop_free_running() {
    let cfg = FrameLockConfig::default();
    // frames for 5 s, then none: free-running again, no more corrections
    let (lock, _, _) = fly(&cfg, 1000, 0, 2_000_000, P as f64, |_| 0, |k| k > 500);
    assert_eq!(lock.state(), LockState::FreeRunning);
    // frames at 120 Hz: never locked to a 100 Hz grid
    let (lock, _, largest) = fly(&cfg, 1000, 0, 2_000_000, P as f64 / 1.2, |_| 0, |_| false);
    assert_eq!(lock.state(), LockState::FreeRunning);
    assert_eq!(largest, 0);
    // no frames at all
    let (lock, ages, largest) = fly(&cfg, 100, 0, u64::MAX / 2, P as f64, |_| 0, |_| false);
    assert_eq!(lock.state(), LockState::FreeRunning);
    assert_eq!(largest, 0);
    assert!(ages.iter().all(Option::is_none));
}

#[test]
fn the_config_bounds_the_lock() {
    use perch_guidance::GuidanceConfig;
    for (key, set) in [
        (
            "frame_lock.margin_us",
            (|c: &mut GuidanceConfig| c.frame_lock.margin_us = 6000) as fn(&mut GuidanceConfig),
        ),
        ("frame_lock.max_slew_us", |c| {
            c.frame_lock.max_slew_us = 5000
        }),
        ("frame_lock.spin_us", |c| c.frame_lock.spin_us = 2001),
        ("frame_lock.gain", |c| c.frame_lock.gain = f64::NAN),
        ("frame_lock.gain", |c| c.frame_lock.gain = 0.0),
        ("frame_lock.lock_after_frames", |c| {
            c.frame_lock.lock_after_frames = 0
        }),
        ("frame_lock.lost_after_ms", |c| {
            c.frame_lock.lost_after_ms = u64::MAX
        }),
    ] {
        let mut c = GuidanceConfig::default();
        set(&mut c);
        let e = c.validate().expect_err(key);
        assert!(e.to_string().contains(key), "{e}");
    }
}
