//! Replay of perch's own recordings: frames as live mocap makes them (the sender's frames
//! through the decoder and mapper, with a tracking loss and a gap) recorded through
//! perch-mcap's Sink (the recorder's writer) into MCAP, then replayed by mocap's `run` (`source = "recording"`)
//! onto iceoryx2, fast and at the recorded pace: every frame comes out as recorded (poses,
//! velocities, validity, ids, frame numbers, the age receive - capture), moved to now.
#![allow(clippy::float_cmp)] // the values must come back exactly

use perch_common::{now_ns, PerchNode, Shutdown};
use perch_ipc::{MocapFrame, Topic, BODY_FOLLOWER};
use perch_mcap::{Sink, SinkConfig};
use perch_mocap::{
    moved_to, sim_frame, Event, FrameMapper, MocapConfig, Outcome, Pace, Processor, RecordingError,
    RecordingSource, SimConfig, SourceError,
};
use perch_natnet::{encode_frame, NatNetVersion, UpAxis};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);
const FRAMES: usize = 200;

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "perch-mocap-rec-{tag}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// 200 frames at 100 Hz (receive times with jitter) as mocap publishes them, the follower
/// lost for frames 50-59 and frame 120 missing, written to an MCAP by perch-mcap's Sink.
fn record(dir: &Path) -> (PathBuf, Vec<MocapFrame>) {
    let sim = SimConfig {
        dest: "127.0.0.1:9".parse().expect("addr"),
        rate_hz: 100.0,
        clock_hz: 10_000_000,
        target_body_id: 1,
        follower_body_id: 2,
        target_ned: [0.3, -0.2, -1.5],
        sway_m: 0.05,
        sway_period_s: 2.0,
        follower_above_m: 1.0,
        follower_drift_m: 0.1,
        command_listen: None,
        data_port: 0,
        body_names: ["target".into(), "follower".into()],
        rt: Default::default(),
    };
    let mut p = Processor::new(
        NatNetVersion::V3_0,
        FrameMapper::new(1, 2, UpAxis::Y, sim.clock_hz),
    );
    let cfg = SinkConfig {
        output_dir: dir.to_path_buf(),
        rotate_per_landing: false,
        ..Default::default()
    };
    let mut sink = Sink::create(&cfg, "mocaprec").expect("sink");
    let t0: u64 = 5_000_000_000_000;
    let mut out = Vec::new();
    let mut n = 1;
    while out.len() < FRAMES {
        n += 1;
        if n == 120 {
            continue;
        }
        let receive = t0 + n as u64 * 10_000_000 + (n as u64 * 7919 % 900_000);
        let mut f = sim_frame(&sim, n, n as f64 * 0.01, receive);
        if (50..60).contains(&n) {
            f.rigid_bodies[1].params = Some(0); // untracked
        }
        let bytes = encode_frame(&f, NatNetVersion::V3_0).expect("encodes");
        let Outcome::Frame(mut m) = p.process(&bytes, receive) else {
            panic!("frame {n} did not map");
        };
        m.seq = out.len() as u64 + 1;
        m.publish_ns = receive + 12_000;
        sink.record(Topic::Frame, &m, m.publish_ns)
            .expect("records");
        out.push(m);
    }
    let files = sink.finish().files;
    assert_eq!(files.len(), 1, "{files:?}");
    (files[0].clone(), out)
}

fn write_config(dir: &Path, file: &Path, pace: &str, looping: bool) -> PathBuf {
    let text = format!(
        "[pipeline]\nnamespace = \"unused\"\n\n[mocap]\nsource = \"recording\"\n\
         replay_file = \"{}\"\nreplay_pace = \"{pace}\"\nreplay_loop = {looping}\n\
         target_body_id = 1\nfollower_body_id = 2\n",
        file.display()
    );
    let p = dir.join("pipeline.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// Everything but the times and `seq` is as recorded; the age is kept.
fn assert_same(got: &MocapFrame, want: &MocapFrame) {
    assert_eq!(got.frame_number, want.frame_number);
    assert_eq!(got.bodies, want.bodies, "frame {}", want.frame_number);
    assert_eq!(
        got.receive_ns - got.capture_ns,
        want.receive_ns - want.capture_ns,
        "age of frame {}",
        want.frame_number
    );
}

/// Runs mocap on the recording and collects what it publishes (a buffered inlet sees all).
fn replay_through_run(config: &Path, want: usize) -> (Vec<MocapFrame>, perch_mocap::RunSummary) {
    replay_through_run_reading_after(config, want, Duration::ZERO)
}

/// As [`replay_through_run`], the test's subscriber first reading `late` after mocap starts.
fn replay_through_run_reading_after(
    config: &Path,
    want: usize,
    late: Duration,
) -> (Vec<MocapFrame>, perch_mocap::RunSummary) {
    let cfg = MocapConfig::load(config).expect("config");
    let ns = format!(
        "mrec{}x{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    );
    let node = PerchNode::new("mocap-recording-test", &ns).expect("node");
    let frames_in = node
        .inlet_buffered::<MocapFrame>(Topic::Frame, 256)
        .expect("inlet");
    let shutdown = Shutdown::manual();
    let run = {
        let (cfg, ns, shutdown) = (cfg.clone(), ns.clone(), shutdown.clone());
        std::thread::spawn(move || perch_mocap::run(&cfg, &ns, &shutdown))
    };
    std::thread::sleep(late);
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < want && Instant::now() < deadline {
        frames_in.wait_event(Duration::from_millis(50));
        while let Some(f) = frames_in.next() {
            got.push(f);
        }
    }
    shutdown.request();
    let summary = run.join().expect("joins").expect("runs");
    (got, summary)
}

#[test]
fn a_recording_replays_fast_through_mocap_frame_as_recorded() {
    let dir = temp_dir("fast");
    let (file, recorded) = record(&dir);
    let config = write_config(&dir, &file, "fast", false);
    let t0 = now_ns();
    let (got, summary) = replay_through_run(&config, FRAMES);
    let elapsed = (now_ns() - t0) as f64 * 1e-9;
    assert_eq!(got.len(), FRAMES, "{summary:?}");
    for (i, (g, w)) in got.iter().zip(&recorded).enumerate() {
        assert_same(g, w);
        assert_eq!(g.seq, i as u64 + 1, "the outlet's sequence");
        assert!(g.receive_ns >= t0 && g.publish_ns >= g.receive_ns);
    }
    let c = summary.counters;
    assert_eq!(
        (c.datagrams, c.frames, c.malformed),
        (FRAMES as u64, FRAMES as u64, 0)
    );
    assert_eq!(c.gaps, 1, "the missing frame 120 is a gap, as live: {c:?}");
    let lost = got
        .iter()
        .filter(|f| !f.bodies[BODY_FOLLOWER].is_valid())
        .count();
    assert_eq!(
        lost, 10,
        "the tracking loss replays as invalid, never as an old pose"
    );
    println!("{FRAMES} recorded frames replayed fast in {elapsed:.3} s (2 s recorded)");
}

/// A fast replay is over in a few ms. iceoryx2 hands a publisher's samples only to the
/// subscribers that connected (on their own next receive) while it lived: mocap keeps its
/// ports `replay_end_linger_ms` after the end, so a consumer that reads 300 ms late (a busy
/// recorder, a loaded machine: CI lost all 200 frames once) still gets every frame.
#[test]
fn a_subscriber_reading_late_still_gets_the_whole_fast_replay() {
    let dir = temp_dir("late");
    let (file, recorded) = record(&dir);
    let config = write_config(&dir, &file, "fast", false);
    let t0 = Instant::now();
    let (got, summary) =
        replay_through_run_reading_after(&config, FRAMES, Duration::from_millis(300));
    assert_eq!(got.len(), FRAMES, "{summary:?}");
    for (g, w) in got.iter().zip(&recorded) {
        assert_same(g, w);
    }
    println!(
        "a subscriber 300 ms late got all {FRAMES} frames ({:?} in all)",
        t0.elapsed()
    );
}

#[test]
fn a_recording_replays_at_the_recorded_pace() {
    let dir = temp_dir("paced");
    let (file, recorded) = record(&dir);
    let config = write_config(&dir, &file, "recorded", false);
    let (got, _) = replay_through_run(&config, FRAMES);
    assert_eq!(got.len(), FRAMES);
    let mut err: Vec<i64> = Vec::new();
    for (i, (g, w)) in got.iter().zip(&recorded).enumerate() {
        assert_same(g, w);
        if i > 0 {
            let live = (w.receive_ns - recorded[0].receive_ns) as i64;
            let replay = (g.receive_ns - got[0].receive_ns) as i64;
            err.push(replay - live);
        }
    }
    err.sort_unstable();
    let (p50, p99, max) = (
        err[err.len() / 2],
        err[err.len() * 99 / 100],
        *err.last().unwrap_or(&0),
    );
    println!(
        "recorded pace: replay time - recorded time p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        p50 as f64 / 1e3,
        p99 as f64 / 1e3,
        max as f64 / 1e3
    );
    // never early; late only by scheduling (a sanity bound on a shared machine)
    assert!(err[0] >= 0, "a frame came early: {} ns", err[0]);
    assert!(p50 < 20_000_000, "p50 {p50} ns late");
}

#[test]
fn a_looped_recording_starts_again_and_the_processor_sees_a_restart() {
    let dir = temp_dir("loop");
    let (file, recorded) = record(&dir);
    let mut src = RecordingSource::open(&file, Pace::Fast, true).expect("opens");
    assert_eq!(src.len(), FRAMES);
    assert_eq!(src.skipped(), 0);
    assert!(src.truncated().is_none());
    let mut p = Processor::new(NatNetVersion::V3_0, FrameMapper::new(1, 2, UpAxis::Y, 0));
    let mut out = Vec::new();
    while out.len() < FRAMES + 5 {
        match src.poll() {
            Event::Frame(f) => {
                if let Outcome::Frame(f) = p.replayed(f) {
                    out.push(f);
                }
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(src.loops(), 1);
    assert_same(&out[FRAMES], &recorded[0]);
    assert_eq!(p.counters().restarts, 1);
    // moved_to keeps the age and clears what the outlet sets
    let m = moved_to(&recorded[3], 42_000_000_000);
    assert_eq!((m.receive_ns, m.seq, m.publish_ns), (42_000_000_000, 0, 0));
    assert_same(&m, &recorded[3]);
}

#[test]
fn a_file_that_is_not_a_recording_of_frames_is_a_clear_error() {
    let dir = temp_dir("bad");
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").expect("write");
    let e = RecordingSource::open(&junk, Pace::Fast, false).expect_err("refused");
    // (perch-mcap's reader reads what it can: here nothing, and says why it stopped)
    assert!(
        matches!(e, RecordingError::Read(_) | RecordingError::NoFrames { .. }),
        "{e}"
    );
    let shown = e.to_string();
    assert!(
        shown.contains("junk.mcap") && shown.contains("no /mocap/frame"),
        "{shown}"
    );
    println!("{shown}");
    // a recording without mocap frames names the channels it has
    let cfg = SinkConfig {
        output_dir: dir.clone(),
        rotate_per_landing: false,
        ..Default::default()
    };
    let sink = Sink::create(&cfg, "empty").expect("sink");
    let file = sink.finish().files[0].clone();
    let e = RecordingSource::open(&file, Pace::Fast, false).expect_err("refused");
    let shown = e.to_string();
    assert!(
        shown.contains("/mocap/frame") && shown.contains("/guidance/setpoint"),
        "{shown}"
    );
    // and mocap's run says so
    let config = write_config(&dir, &file, "fast", false);
    let cfg = MocapConfig::load(&config).expect("config");
    let e = perch_mocap::run(&cfg, "unused", &Shutdown::manual()).expect_err("refused");
    assert!(
        matches!(e, perch_mocap::RunError::Source(SourceError::Recording(_))),
        "{e}"
    );
    // a recording source without a file is a config error naming the key
    let p = dir.join("nofile.toml");
    std::fs::write(
        &p,
        "[mocap]\nsource = \"recording\"\ntarget_body_id = 1\nfollower_body_id = 2\n",
    )
    .expect("write");
    let e = MocapConfig::load(&p).expect_err("refused").to_string();
    assert!(e.contains("replay_file"), "{e}");
}
