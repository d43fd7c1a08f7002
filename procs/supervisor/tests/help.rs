//! `--help` on every command says what it does and gives an example.

use std::process::Command;

const PERCH: &str = env!("CARGO_BIN_EXE_perch");

#[test]
fn every_command_has_help_with_an_example() {
    let commands = [
        "up", "status", "echo", "swap", "restart", "down", "bench", "start", "land", "abort",
        "hold", "resume", "stop", "demo", "top", "report", "plot",
    ];
    let top = Command::new(PERCH)
        .arg("--help")
        .output()
        .expect("perch --help");
    let top = String::from_utf8_lossy(&top.stdout).into_owned();
    for c in commands {
        assert!(top.contains(c), "perch --help does not list `{c}`");
        let out = Command::new(PERCH)
            .args([c, "--help"])
            .output()
            .expect("perch CMD --help");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "perch {c} --help failed");
        assert!(
            text.contains("Example") && text.contains(&format!("perch {c}")),
            "perch {c} --help has no example:\n{text}"
        );
    }
}
