//! `perch up` as a process, supervising real child processes: restart policies, SIGKILL,
//! restart, swap, down, SIGTERM and the reverse stop order.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const PERCH: &str = env!("CARGO_BIN_EXE_perch");

struct Up {
    child: Child,
    ns: String,
    dir: PathBuf,
}

impl Up {
    fn start(tag: &str, procs: &str) -> Up {
        let ns = format!("t{}{tag}", std::process::id());
        let dir = std::env::temp_dir().join(format!("perch-up-{ns}"));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = dir.join("launch.toml");
        std::fs::write(&cfg, format!("[pipeline]\nnamespace = \"{ns}\"\n{procs}")).unwrap();
        let child = Command::new(PERCH)
            .args(["up", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        Up { child, ns, dir }
    }
    fn perch(&self, args: &[&str]) -> (i32, String) {
        let out = Command::new(PERCH)
            .args(["--ns", &self.ns])
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    }
    fn status(&self) -> Value {
        let (_, out) = self.perch(&["status", "--json"]);
        serde_json::from_str(&out).unwrap_or(Value::Null)
    }
    fn proc_(&self, name: &str) -> Value {
        let s = self.status();
        s["processes"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|p| p["name"] == name)
            .cloned()
            .unwrap_or(Value::Null)
    }
    /// Polls the status until `cond` holds for the process, or panics after `timeout`.
    fn wait_for(
        &self,
        name: &str,
        timeout: Duration,
        what: &str,
        cond: impl Fn(&Value) -> bool,
    ) -> Value {
        let t0 = Instant::now();
        loop {
            let p = self.proc_(name);
            if cond(&p) {
                return p;
            }
            assert!(
                t0.elapsed() < timeout,
                "{name}: {what} not reached within {timeout:?}; last: {p}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child; SIGTERM lets perch up stop its processes
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        while matches!(self.child.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn alive(pid: u64) -> bool {
    // a zombie still has /proc/<pid>; read its state
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "))
}

fn cmdline(pid: u64) -> String {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .unwrap_or_default()
}

const SLEEPER: &str = r#"
[[process]]
name = "sleeper"
cmd = ["/bin/sh", "-c", "exec sleep 1000"]
restart = "always"
backoff_ms = 50
[[process]]
name = "crasher"
cmd = ["/bin/sh", "-c", "exit 3"]
restart = "on-failure"
backoff_ms = 50
[[process]]
name = "oneshot"
cmd = ["/bin/true"]
restart = "on-failure"
"#;

#[test]
fn policies_kill_restart_swap_and_down() {
    let mut up = Up::start("pol", SLEEPER);
    let long = Duration::from_secs(10);
    let p = up.wait_for("sleeper", long, "running", |p| p["running"] == true);
    let pid1 = p["pid"].as_u64().unwrap();
    // on-failure restarts a crashing process, with back-off
    up.wait_for("crasher", long, "restarted twice", |p| {
        p["restarts"].as_u64().unwrap_or(0) >= 2
    });
    let p = up.wait_for("crasher", long, "exit 3 recorded", |p| p["last_exit"] == 3);
    assert!(
        p["restarts"].as_u64().unwrap() < 60,
        "back-off did not slow the restarts: {p}"
    );
    // a clean exit under on-failure is not restarted
    let p = up.wait_for("oneshot", long, "exited", |p| {
        p["running"] == false && p["last_exit"] == 0
    });
    assert_eq!(p["restarts"], 0);

    // SIGKILL: reaped and restarted with a new pid
    // SAFETY: kill(2) on a pid we just read; the supervisor has not reaped it yet
    unsafe { libc::kill(pid1 as i32, libc::SIGKILL) };
    let t0 = Instant::now();
    let p = up.wait_for("sleeper", long, "restarted after SIGKILL", |p| {
        p["running"] == true && p["pid"].as_u64() != Some(pid1)
    });
    println!("sleeper restarted {:?} after SIGKILL", t0.elapsed());
    assert_eq!(p["restarts"], 1);
    assert!(!alive(pid1), "the killed process was not reaped");
    let pid2 = p["pid"].as_u64().unwrap();

    // restart NAME
    let (code, out) = up.perch(&["restart", "sleeper"]);
    assert_eq!(code, 0, "{out}");
    let p = up.wait_for("sleeper", long, "restarted", |p| {
        p["pid"].as_u64() != Some(pid2) && p["running"] == true
    });
    assert!(!alive(pid2));
    let pid3 = p["pid"].as_u64().unwrap();

    // swap NAME -- CMD
    let (code, out) = up.perch(&["swap", "sleeper", "--", "/bin/sh", "-c", "exec sleep 999"]);
    assert_eq!(code, 0, "{out}");
    let p = up.wait_for("sleeper", long, "swapped", |p| {
        p["pid"].as_u64() != Some(pid3) && p["running"] == true
    });
    let pid4 = p["pid"].as_u64().unwrap();
    assert!(
        cmdline(pid4).contains("999"),
        "swapped command not running: {}",
        cmdline(pid4)
    );
    // unknown process: refused with a reason
    let (code, _) = up.perch(&["restart", "nosuch"]);
    assert_ne!(code, 0);

    // down: everything stops, up exits 0
    let (code, out) = up.perch(&["down"]);
    assert_eq!(code, 0, "{out}");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = up.child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < long, "perch up did not exit after down");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
    assert!(!alive(pid4), "a child outlived perch up");
}

#[test]
fn sigterm_stops_all_in_reverse_order() {
    let dir = std::env::temp_dir().join(format!("perch-order-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("order.log");
    let entry = |n: &str| {
        format!(
            "[[process]]\nname = \"{n}\"\ncmd = [\"/bin/sh\", \"-c\", \"trap 'echo {n} >> {log}; exit 0' TERM; while :; do sleep 0.02; done\"]\n",
            log = log.display()
        )
    };
    let procs = format!("{}{}{}", entry("first"), entry("second"), entry("third"));
    let mut up = Up::start("ord", &procs);
    for n in ["first", "second", "third"] {
        up.wait_for(n, Duration::from_secs(10), "running", |p| {
            p["running"] == true
        });
    }
    // SAFETY: kill(2) on our own child
    unsafe { libc::kill(up.child.id() as i32, libc::SIGTERM) };
    let status = up.child.wait().unwrap();
    assert!(
        status.success(),
        "perch up did not exit 0 on SIGTERM: {status}"
    );
    let order = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(
        order.split_whitespace().collect::<Vec<_>>(),
        ["third", "second", "first"]
    );
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}

#[test]
fn status_without_a_pipeline_says_so() {
    let out = Command::new(PERCH)
        .args(["status", "--ns", &format!("none{}", std::process::id())])
        .output()
        .unwrap();
    assert_ne!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no `perch up`"));
}

#[test]
fn a_second_perch_up_on_one_namespace_is_refused_naming_the_holder() {
    let up = Up::start(
        "dup",
        "[[process]]\nname = \"sleeper\"\ncmd = [\"/bin/sh\", \"-c\", \"exec sleep 1000\"]\nrestart = \"never\"\n",
    );
    let p = up.wait_for("sleeper", Duration::from_secs(10), "running", |p| {
        p["running"] == true
    });
    let first_sleeper = p["pid"].as_u64().unwrap();
    let out = Command::new(PERCH)
        .args(["up", "--config"])
        .arg(up.dir.join("launch.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    println!("second perch up: exit {:?}: {err}", out.status.code());
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("another `up` already runs")
            && err.contains(&up.ns)
            && err.contains(&format!("pid {}", up.child.id())),
        "{err}"
    );
    // it started nothing: the first pipeline's process is the only one
    let p = up.proc_("sleeper");
    assert_eq!(p["pid"].as_u64(), Some(first_sleeper), "{p}");
    assert_eq!(p["restarts"].as_u64(), Some(0), "{p}");
}

#[test]
fn a_missing_binary_backs_off_growing_then_is_given_up_and_marked_failed() {
    let up = Up::start(
        "gone",
        "[[process]]\nname = \"ghost\"\ncmd = [\"/nonexistent/perch-ghost\"]\nrestart = \"always\"\nbackoff_ms = 20\ngive_up_after = 5\n",
    );
    let t0 = Instant::now();
    let p = up.wait_for("ghost", Duration::from_secs(20), "failed", |p| {
        p["failed"] == true
    });
    let took = t0.elapsed();
    println!(
        "missing binary: given up after {} restarts in {took:?}: {p}",
        p["restarts"]
    );
    // 5 failures: the first spawn and 4 restarts, 20 + 40 + 80 + 160 ms of back-off
    assert_eq!(p["restarts"].as_u64(), Some(4), "{p}");
    assert_eq!(
        (p["running"].as_bool(), p["last_exit"].as_i64()),
        (Some(false), Some(127))
    );
    assert!(
        took >= Duration::from_millis(300),
        "the back-off did not grow: {took:?}"
    );
    // and it stays down
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(up.proc_("ghost")["restarts"].as_u64(), Some(4));
}

#[test]
fn a_bad_process_section_stops_perch_up_before_anything_starts() {
    let guidance = Path::new(PERCH).with_file_name("perch-guidance");
    assert!(
        guidance.exists(),
        "build perch-guidance first ({})",
        guidance.display()
    );
    let dir = std::env::temp_dir().join(format!("perch-up-badsec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let marker = dir.join("started");
    let cfg = dir.join("launch.toml");
    std::fs::write(
        &cfg,
        format!(
            "[pipeline]\nnamespace = \"t{}badsec\"\n\n[guidance]\nlaw = \"bang-bang\"\n\n\
             [guidance.touchdown]\npress_rate_mps = nan\n\n[[process]]\nname = \"first\"\n\
             cmd = [\"/bin/sh\", \"-c\", \"touch {}; exec sleep 1000\"]\n\n[[process]]\n\
             name = \"guidance\"\ncmd = [\"perch-guidance\", \"--config\", \"{{config}}\"]\n",
            std::process::id(),
            marker.display()
        ),
    )
    .unwrap();
    let out = Command::new(PERCH)
        .args(["up", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    println!(
        "perch up with a bad [guidance]: exit {:?}: {err}",
        out.status.code()
    );
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("process `guidance`") && err.contains("press_rate_mps"),
        "{err}"
    );
    assert!(!marker.exists(), "a process was started before the check");
    let _ = std::fs::remove_dir_all(&dir);
}
