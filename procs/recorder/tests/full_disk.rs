//! The recorder on a full disk (a 1 MiB tmpfs; needs root to mount, skipped otherwise): it
//! stops opening files (at most one try per RETRY_NS), keeps what it wrote readable, reports
//! the failure once and leaves no empty file behind (it made 138 zero-byte files in 1.5 s).

use perch_common::PerchNode;
use perch_ipc::{MocapFrame, Topic};
use perch_mcap::read_recording;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

struct Mount(std::path::PathBuf);
impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_full_disk_stops_the_files_keeps_what_was_written_and_reports_once() {
    let pid = std::process::id();
    let mnt = std::env::temp_dir().join(format!("perch-fulldisk-{pid}"));
    std::fs::create_dir_all(&mnt).unwrap();
    let ok = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
        .arg(&mnt)
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!("skipped: cannot mount a tmpfs (not root?)");
        let _ = std::fs::remove_dir_all(&mnt);
        return;
    }
    let _mount = Mount(mnt.clone());
    let cfg_dir = std::env::temp_dir().join(format!("perch-fulldisk-cfg-{pid}"));
    std::fs::create_dir_all(&cfg_dir).unwrap();
    let cfg = cfg_dir.join("pipeline.toml");
    let out_dir = mnt.join("out");
    std::fs::write(
        &cfg,
        format!(
            "[pipeline]\nnamespace = \"unused\"\n\n[recorder]\noutput_dir = \"{}\"\ncompression = \"none\"\ninterval_ms = 50\n",
            out_dir.display()
        ),
    )
    .unwrap();
    let ns = format!("fd{pid}");
    let node = PerchNode::new("full-disk-test", &ns).unwrap();
    let mut frames = node.outlet::<MocapFrame>(Topic::Frame).unwrap();
    let log = cfg_dir.join("recorder.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_perch-recorder"))
        .arg("--config")
        .arg(&cfg)
        .env("PERCH_NS", &ns)
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    // the first file exists once the recorder runs
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::fs::read_dir(&out_dir).map_or(0, |d| d.count()) == 0 {
        assert!(Instant::now() < deadline, "no recording opened");
        std::thread::sleep(Duration::from_millis(20));
    }
    // 7 s of frames at ~1 kHz (~350 KB/s of JSON): the recorder's 1 s flushes finish two
    // chunks before the 1 MiB fill, and its 5 s retry comes once
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < Duration::from_secs(7) {
        frames
            .publish(|seq, publish_ns| MocapFrame {
                seq,
                publish_ns,
                frame_number: n,
                ..Default::default()
            })
            .unwrap();
        n += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let stderr = std::fs::read_to_string(&log).unwrap_or_default();
    let files: Vec<_> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let sizes: Vec<u64> = files
        .iter()
        .map(|f| std::fs::metadata(f).map_or(0, |m| m.len()))
        .collect();
    println!(
        "full disk: {n} frames sent, {} file(s) {sizes:?}, exit {status}",
        files.len()
    );
    assert!(
        (1..=2).contains(&files.len()),
        "{files:?} {sizes:?}\n{stderr}"
    );
    assert!(
        sizes.iter().all(|s| *s > 0),
        "an empty file: {files:?} {sizes:?}\n{stderr}"
    );
    let r = read_recording(&files[0]).unwrap_or_else(|e| panic!("unreadable: {e}\n{stderr}"));
    let msgs: usize = r.channels.iter().map(|c| c.messages.len()).sum();
    println!(
        "the first file: {msgs} messages readable, truncated: {:?}",
        r.truncated
    );
    assert!(msgs > 0, "nothing readable");
    assert_eq!(
        stderr.matches("recording stops").count(),
        1,
        "the failure must be reported once:\n{stderr}"
    );
    let _ = std::fs::remove_dir_all(&cfg_dir);
}
