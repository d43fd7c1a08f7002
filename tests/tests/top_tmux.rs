//! `perch top` in a real terminal (tmux): it starts, shows the processes and the vehicles, and
//! quits on `q`, leaving the shell's terminal usable.

use perch_tests::{bin, wait_until, Pipeline};
use std::process::Command;
use std::time::Duration;

fn tmux(args: &[&str]) -> (bool, String) {
    let out = Command::new("tmux")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("tmux: {e}"));
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn top_shows_the_pipeline_and_quits_on_q() {
    if Command::new("tmux").arg("-V").output().is_err() {
        panic!("tmux is needed for this test: apt-get install tmux");
    }
    let up = Pipeline::up_natnet_sim("top");
    let session = format!("perchtop{}", std::process::id());
    let cmd = format!(
        "{} --ns {} top; echo TOP-EXITED $?; sleep 30",
        bin("perch").display(),
        up.ns
    );
    let (ok, _) = tmux(&[
        "new-session",
        "-d",
        "-s",
        &session,
        "-x",
        "160",
        "-y",
        "50",
        &cmd,
    ]);
    assert!(ok, "cannot start tmux");
    let screen = || tmux(&["capture-pane", "-p", "-t", &session]).1;
    wait_until(
        Duration::from_secs(10),
        "perch top shows the processes and the vehicles",
        || {
            let s = screen();
            ["guidance", "safety", "link", "follower", "phase"]
                .iter()
                .all(|w| s.contains(w))
        },
    );
    let _ = tmux(&["send-keys", "-t", &session, "q"]);
    wait_until(Duration::from_secs(5), "perch top quits on q", || {
        screen().contains("TOP-EXITED 0")
    });
    let _ = tmux(&["kill-session", "-t", &session]);
}
