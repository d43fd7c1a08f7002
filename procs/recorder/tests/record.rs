//! The recorder binary against publishers of this test: every sample is in the MCAP files, gaps
//! are counted, files rotate per landing and by size. With PERCH_LONG=1, a 60 s landing loop
//! under a CPU hog on both cores, losses measured.

#![allow(clippy::unwrap_used)]

use perch_common::{now_ns, Outlet, PerchNode, PeriodicTimer};
use perch_ipc::{
    ArenaTruth, Command, MocapFrame, OperatorRequest, Phase, ProcessStats, Setpoint,
    SupervisorStatus, Topic, VehicleStatus, Verdict,
};
use perch_mcap::{read_recording, recorded_channels, Recording, WELL_KNOWN};
use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Cmd, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

fn unique(tag: &str) -> (String, PathBuf) {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let ns = format!("r{}{tag}{n}", std::process::id());
    let dir = std::env::temp_dir().join(format!("perch-rec-{ns}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    (ns, dir)
}

struct Recorder {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Recorder {
    fn start(ns: &str, dir: &Path, recorder_section: &str) -> Self {
        let cfg = dir.join("pipeline.toml");
        std::fs::write(
            &cfg,
            format!("[pipeline]\nnamespace = \"unused\"\n\n[recorder]\noutput_dir = \"out\"\n{recorder_section}\n"),
        )
        .unwrap();
        let mut child = Cmd::new(env!("CARGO_BIN_EXE_perch-recorder"))
            .arg("--config")
            .arg(&cfg)
            .env("PERCH_NS", ns)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn perch-recorder");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let mut r = Self {
            child,
            lines: rx,
            seen: Vec::new(),
        };
        r.wait_for("recording ", Duration::from_secs(30));
        r
    }
    fn wait_for(&mut self, prefix: &str, timeout: Duration) -> String {
        let end = Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.starts_with(prefix) {
                        return l;
                    }
                }
                Err(_) => panic!("no `{prefix}` line within {timeout:?}; got {:?}", self.seen),
            }
        }
    }
    /// SIGTERM, then the summary line and every file announced.
    fn stop(mut self) -> (String, Vec<PathBuf>) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let summary = self.wait_for("summary ", Duration::from_secs(20));
        let status = self.child.wait().expect("wait");
        assert!(status.success(), "recorder exited with {status}");
        let files = self
            .seen
            .iter()
            .filter_map(|l| l.strip_prefix("recording "))
            .map(PathBuf::from)
            .collect();
        println!("{}", self.seen.join("\n"));
        (summary, files)
    }
}

fn field(summary: &str, key: &str) -> u64 {
    summary
        .split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key}= in `{summary}`"))
}

/// seq values per topic over all files, and the recordings.
fn collect(files: &[PathBuf]) -> (BTreeMap<String, Vec<u64>>, Vec<Recording>) {
    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut recs = Vec::new();
    for f in files {
        let r = read_recording(f).expect("readable");
        assert!(r.truncated.is_none(), "{}: {:?}", f.display(), r.truncated);
        assert_eq!(
            r.channels.len(),
            recorded_channels().len() + WELL_KNOWN.len(),
            "every channel in {}",
            f.display()
        );
        for w in WELL_KNOWN {
            let c = r.channel(w.topic()).expect("every well-known channel");
            assert_eq!(
                (c.schema_name.as_str(), c.schema_encoding.as_str()),
                (w.schema_name(), "jsonschema")
            );
            assert_eq!(c.schema, w.schema(), "the official schema of {}", w.topic());
        }
        for c in r
            .channels
            .iter()
            .filter(|c| !c.schema_name.starts_with("foxglove."))
        {
            assert_eq!(c.message_encoding, "json");
            assert_eq!(c.schema_encoding, "jsonschema");
            assert!(c.schema_name.starts_with("perch.v1."), "{}", c.schema_name);
            let s: serde_json::Value = serde_json::from_str(&c.schema).expect("schema JSON");
            assert_eq!(s["type"], "object");
            for m in &c.messages {
                let seq = m.value["seq"].as_u64().or(m.value["id"].as_u64()).unwrap();
                seqs.entry(c.topic.clone()).or_default().push(seq);
                assert!(m.log_ns > 0);
            }
        }
        recs.push(r);
    }
    (seqs, recs)
}

fn assert_all(seqs: &BTreeMap<String, Vec<u64>>, topic: &str, n: u64) {
    let got = seqs.get(topic).cloned().unwrap_or_default();
    let want: Vec<u64> = (1..=n).collect();
    assert_eq!(got.len(), want.len(), "{topic}: {} of {n}", got.len());
    assert_eq!(got, want, "{topic}: every sample once, in order");
}

struct Pubs {
    frame: Outlet<MocapFrame>,
    setpoint: Outlet<Setpoint>,
    verdict: Outlet<Verdict>,
    command: Outlet<Command>,
    vehicles: Outlet<VehicleStatus>,
    operator: Outlet<OperatorRequest>,
    truth: Outlet<ArenaTruth>,
    supervisor: Outlet<SupervisorStatus>,
    stats: Outlet<ProcessStats>,
    _node: PerchNode,
}

impl Pubs {
    fn new(ns: &str) -> Self {
        let node = PerchNode::new("test-pub", ns).unwrap();
        Self {
            frame: node.outlet(Topic::Frame).unwrap(),
            setpoint: node.outlet(Topic::Setpoint).unwrap(),
            verdict: node.outlet(Topic::Verdict).unwrap(),
            command: node.outlet(Topic::Command).unwrap(),
            vehicles: node.outlet(Topic::Vehicles).unwrap(),
            operator: node.outlet(Topic::Operator).unwrap(),
            truth: node.outlet(Topic::Truth).unwrap(),
            supervisor: node.outlet(Topic::SupervisorStatus).unwrap(),
            stats: node.outlet(Topic::Stats("mocap")).unwrap(),
            _node: node,
        }
    }
    fn frame(&mut self) {
        self.frame
            .publish(|seq, now| MocapFrame {
                seq,
                publish_ns: now,
                ..Default::default()
            })
            .unwrap();
    }
    fn setpoint(&mut self, phase: Phase) {
        self.setpoint
            .publish(|seq, now| Setpoint {
                seq,
                publish_ns: now,
                phase: phase as u8,
                ..Default::default()
            })
            .unwrap();
    }
}

/// A landing loop at the pipeline's rates for `ticks` of 10 ms, with a burst of `burst`
/// commands in the middle; returns the count published per topic.
fn landing_loop(p: &mut Pubs, ticks: u64, burst: u64) -> BTreeMap<&'static str, u64> {
    let mut timer = PeriodicTimer::new(Duration::from_millis(10));
    for k in 0..ticks {
        timer.wait();
        p.frame();
        p.truth
            .publish(|seq, now| ArenaTruth {
                seq,
                publish_ns: now,
                ..Default::default()
            })
            .unwrap();
        if k % 2 == 0 {
            p.setpoint(Phase::Landing);
            p.verdict
                .publish(|seq, now| Verdict {
                    seq,
                    publish_ns: now,
                    h_tf: f64::NAN, // travels as null
                    ..Default::default()
                })
                .unwrap();
            p.command
                .publish(|seq, now| Command {
                    seq,
                    publish_ns: now,
                    ..Default::default()
                })
                .unwrap();
        }
        if k % 10 == 0 {
            p.vehicles
                .publish(|seq, now| VehicleStatus {
                    seq,
                    publish_ns: now,
                    ..Default::default()
                })
                .unwrap();
        }
        if k % 100 == 0 {
            p.supervisor
                .publish(|seq, now| SupervisorStatus {
                    seq,
                    publish_ns: now,
                    ..Default::default()
                })
                .unwrap();
            p.stats
                .publish(|seq, now| ProcessStats {
                    seq,
                    publish_ns: now,
                    ..Default::default()
                })
                .unwrap();
        }
        if k == ticks / 2 {
            for _ in 0..burst {
                p.command
                    .publish(|seq, now| Command {
                        seq,
                        publish_ns: now,
                        ..Default::default()
                    })
                    .unwrap();
            }
            for i in 0..3 {
                p.operator
                    .publish(|_, now| OperatorRequest {
                        id: i + 1,
                        publish_ns: now,
                        ..Default::default()
                    })
                    .unwrap();
            }
        }
    }
    BTreeMap::from([
        ("/mocap/frame", p.frame.seq()),
        ("/arena/truth", p.truth.seq()),
        ("/guidance/setpoint", p.setpoint.seq()),
        ("/safety/verdict", p.verdict.seq()),
        ("/safety/command", p.command.seq()),
        ("/link/vehicles", p.vehicles.seq()),
        ("/supervisor/status", p.supervisor.seq()),
        ("/mocap/stats", p.stats.seq()),
        ("/operator/request", 3),
    ])
}

#[test]
fn every_sample_of_every_topic_is_recorded_with_no_gap() {
    let (ns, dir) = unique("all");
    let rec = Recorder::start(&ns, &dir, "rotate_per_landing = true");
    let mut p = Pubs::new(&ns);
    let sent = landing_loop(&mut p, 300, 200);
    std::thread::sleep(Duration::from_millis(300));
    let (summary, files) = rec.stop();
    assert_eq!(files.len(), 1, "one landing: one file");
    let (seqs, recs) = collect(&files);
    for (topic, n) in &sent {
        assert_all(&seqs, topic, *n);
    }
    let total: u64 = sent.values().sum();
    assert_eq!(field(&summary, "messages"), total);
    assert_eq!(field(&summary, "gaps"), 0);
    let meta = recs[0].recorder_metadata().expect("metadata");
    assert_eq!(meta["gaps"], "0");
    assert_eq!(meta["namespace"], ns);
    assert_eq!(meta["messages:/mocap/frame"], "300");
    // log time = publish time; NaN travels as null
    let v = &recs[0].messages("/safety/verdict")[0];
    assert_eq!(v.log_ns, v.value["publish_ns"].as_u64().unwrap());
    assert!(v.value["h_tf"].is_null());
    println!("sent {sent:?}");
}

#[test]
fn gaps_are_counted_and_written_in_the_metadata() {
    let (ns, dir) = unique("gap");
    let rec = Recorder::start(&ns, &dir, "");
    let mut p = Pubs::new(&ns);
    // seq 1, 2, 3, then 7 (3 missing), then 8, then 20 (11 missing)
    for s in [1, 2, 3, 7, 8, 20] {
        p.frame
            .publish(|_, now| MocapFrame {
                seq: s,
                publish_ns: now,
                ..Default::default()
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    let (summary, files) = rec.stop();
    assert_eq!(field(&summary, "gaps"), 14);
    let r = read_recording(&files[0]).unwrap();
    assert_eq!(r.recorder_metadata().unwrap()["gaps:/mocap/frame"], "14");
    assert_eq!(r.messages("/mocap/frame").len(), 6);
}

#[test]
fn files_rotate_per_landing_and_no_sample_is_lost_or_doubled() {
    let (ns, dir) = unique("land");
    let rec = Recorder::start(&ns, &dir, "rotate_per_landing = true");
    let mut p = Pubs::new(&ns);
    let plan = [
        (Phase::Positioning, 20),
        (Phase::Landing, 20),
        (Phase::Hold, 5),
        (Phase::Landing, 10), // resumed: same file
        (Phase::Touchdown, 3),
        (Phase::Landed, 10),
        (Phase::Positioning, 10),
        (Phase::Landing, 20), // a second landing: a third file
    ];
    for (phase, n) in plan {
        for _ in 0..n {
            p.setpoint(phase);
            p.frame();
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    let (summary, files) = rec.stop();
    assert_eq!(files.len(), 3, "{files:?}");
    let (seqs, recs) = collect(&files);
    assert_all(&seqs, "/guidance/setpoint", 98);
    assert_all(&seqs, "/mocap/frame", 98);
    for r in &recs[1..] {
        let first = &r.messages("/guidance/setpoint")[0];
        assert_eq!(
            first.value["phase"],
            Phase::Landing as u8,
            "{}",
            r.path.display()
        );
    }
    assert_eq!(
        recs[1].messages("/guidance/setpoint").len(),
        20 + 5 + 10 + 3 + 10 + 10
    );
    assert_eq!(field(&summary, "files"), 3);
}

#[test]
fn files_rotate_by_size_in_bursts() {
    let (ns, dir) = unique("size");
    let rec = Recorder::start(
        &ns,
        &dir,
        "rotate_per_landing = false\nrotate_mb = 0.1\ncompression = \"none\"",
    );
    let mut p = Pubs::new(&ns);
    // 2000 frames in bursts of 100 every 50 ms (~0.5 kB of JSON each: ~1 MB)
    for _ in 0..20 {
        for _ in 0..100 {
            p.frame();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    let (summary, files) = rec.stop();
    assert_eq!(field(&summary, "gaps"), 0);
    assert!(files.len() >= 5, "{} files", files.len());
    let limit = (0.1 * 1024.0 * 1024.0) as u64;
    for (i, f) in files.iter().enumerate() {
        let len = std::fs::metadata(f).unwrap().len();
        // one chunk (at most half the limit) plus the summary may overshoot
        assert!(len < limit * 2, "{}: {len} bytes", f.display());
        // a file closes only once it reached the limit (the last one at the stop)
        assert!(
            i + 1 == files.len() || len >= limit,
            "{}: {len} bytes",
            f.display()
        );
    }
    let (seqs, _) = collect(&files);
    assert_all(&seqs, "/mocap/frame", 2000);
}

/// Busy loops on every core, ended on drop.
struct Hog(Vec<Child>);

impl Hog {
    fn start() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        if let Ok(c) = Cmd::new("stress-ng")
            .args(["--cpu", &cores.to_string(), "--quiet"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
        {
            println!("CPU hog: stress-ng --cpu {cores}");
            return Self(vec![c]);
        }
        println!("CPU hog: {cores} shell busy loops (stress-ng not installed)");
        Self(
            (0..cores)
                .map(|_| {
                    Cmd::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .expect("sh")
                })
                .collect(),
        )
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        for c in &mut self.0 {
            // SAFETY: kill(2) on our own child (stress-ng forwards SIGTERM to its workers).
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            let _ = c.wait();
        }
    }
}

#[test]
fn long_landing_loop_under_cpu_hog_loses_nothing() {
    if std::env::var("PERCH_LONG").as_deref() != Ok("1") {
        println!("skipped: set PERCH_LONG=1 for the 60 s run under a CPU hog");
        return;
    }
    let (ns, dir) = unique("hog");
    let rec = Recorder::start(&ns, &dir, "rotate_per_landing = true");
    let node = PerchNode::new("test-stats", &ns).unwrap();
    let stats = node
        .inlet::<ProcessStats>(Topic::Stats("recorder"))
        .unwrap();
    let hog = Hog::start();
    let mut p = Pubs::new(&ns);
    let t0 = now_ns();
    let sent = landing_loop(&mut p, 6000, 200);
    let took = (now_ns() - t0) as f64 / 1e9;
    std::thread::sleep(Duration::from_millis(1500));
    let last_stats = stats.latest();
    drop(hog);
    let (summary, files) = rec.stop();
    let (seqs, _) = collect(&files);
    let mut lost = 0;
    for (topic, n) in &sent {
        let got = seqs.get(*topic).map_or(0, |v| v.len() as u64);
        println!("{topic}: sent {n}, recorded {got}");
        lost += n.saturating_sub(got);
    }
    if let Some(s) = last_stats {
        for l in s.loops() {
            println!(
                "recorder {}: n={} p50 {:.3} ms p99 {:.3} ms max {:.3} ms",
                l.name.as_str(),
                l.count,
                l.p50_ns as f64 / 1e6,
                l.p99_ns as f64 / 1e6,
                l.max_ns as f64 / 1e6
            );
        }
        println!("recorder cpu {:.2} s over the run", s.cpu_ns as f64 / 1e9);
    }
    println!("landing loop of {took:.1} s under the hog: lost {lost}, {summary}");
    assert_eq!(lost, 0);
    assert_eq!(field(&summary, "gaps"), 0);
}
