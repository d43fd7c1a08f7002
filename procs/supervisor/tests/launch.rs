//! The launch file: parsing, validation, isolation.

use perch_common::PipelineFile;
use perch_supervisor::{isolate, resolve_command, LaunchFile, RestartPolicy};
use std::path::Path;

fn parse(text: &str) -> Result<LaunchFile, String> {
    let f = PipelineFile::parse("test.toml".into(), text).map_err(|e| e.to_string())?;
    LaunchFile::from_file(f).map_err(|e| e.to_string())
}

#[test]
fn the_shipped_launch_file_is_valid() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipeline.toml");
    let l = LaunchFile::load(&path).expect("pipeline.toml must load");
    let names: Vec<&str> = l.processes.iter().map(|p| p.name.as_str()).collect();
    for required in ["mocap", "guidance", "safety", "link"] {
        assert!(
            names.contains(&required),
            "pipeline.toml lacks {required}: {names:?}"
        );
    }
    assert_eq!(l.namespace, "default");
}

#[test]
fn policies_and_defaults() {
    let l = parse(
        r#"
[[process]]
name = "a"
cmd = ["x"]
[[process]]
name = "b"
cmd = ["y", "--config", "{config}"]
restart = "never"
backoff_ms = 50
env = { FOO = "1" }
"#,
    )
    .unwrap();
    assert_eq!(l.processes[0].restart, RestartPolicy::Always);
    assert_eq!(l.processes[0].backoff_ms, 200);
    assert_eq!(l.processes[1].restart, RestartPolicy::Never);
    assert_eq!(l.processes[1].env["FOO"], "1");
    let argv = resolve_command(&l.processes[1].cmd, Path::new("/etc/p.toml"));
    assert_eq!(argv[2], "/etc/p.toml");
}

#[test]
fn errors_name_the_file_and_the_key() {
    let e = parse("[nonsense]\nx = 1\n").unwrap_err();
    assert!(e.contains("test.toml") && e.contains("nonsense"), "{e}");
    let e =
        parse("[[process]]\nname = \"a\"\ncmd = [\"x\"]\nrestart = \"sometimes\"\n").unwrap_err();
    assert!(e.contains("sometimes") && e.contains("process"), "{e}");
    let e = parse("[[process]]\nname = \"a\"\ncmd = [\"x\"]\ncolour = 1\n").unwrap_err();
    assert!(e.contains("colour"), "{e}");
    let e = parse("[[process]]\nname = \"a\"\ncmd = []\n").unwrap_err();
    assert!(e.contains("empty"), "{e}");
    let e = parse(
        "[[process]]\nname = \"a\"\ncmd = [\"x\"]\n[[process]]\nname = \"a\"\ncmd = [\"y\"]\n",
    )
    .unwrap_err();
    assert!(e.contains("twice"), "{e}");
    let e = parse("[pipeline]\nnamespace = \"a/b\"\n").unwrap_err();
    assert!(e.contains("namespace"), "{e}");
    let e = parse("[pipeline\n").unwrap_err();
    assert!(e.contains("not valid TOML"), "{e}");
}

#[test]
fn isolation_gives_own_namespace_and_free_ports() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipeline.toml");
    let f = PipelineFile::load(&path).unwrap();
    let (a, pa) = isolate(&f.table, "iso-a").unwrap();
    let (b, pb) = isolate(&f.table, "iso-b").unwrap();
    assert_eq!(a["pipeline"]["namespace"].as_str(), Some("iso-a"));
    assert_ne!(pa.natnet, pb.natnet);
    assert_eq!(pa.vehicles.len(), 2);
    assert_ne!(pa.vehicles, pb.vehicles);
    assert_eq!(
        a["mocap"]["listen"].as_str().unwrap(),
        format!("127.0.0.1:{}", pa.natnet)
    );
    assert_eq!(
        a["natnet_sim"]["dest"].as_str().unwrap(),
        format!("127.0.0.1:{}", pa.natnet)
    );
    let url = a["link"]["vehicle"][1]["url"].as_str().unwrap();
    assert_eq!(url, format!("udpout:127.0.0.1:{}", pa.vehicles[1]));
    assert_eq!(b["pipeline"]["namespace"].as_str(), Some("iso-b"));
}

#[test]
fn mavlink2_frame_ids_are_read_from_datagrams() {
    // a HEARTBEAT (id 0, 9-byte payload) followed by a signed frame of id 84 with an empty payload
    let mut d = vec![0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0];
    d.extend([0u8; 9]);
    d.extend([0, 0]);
    d.extend([0xFD, 0, 1, 0, 0, 1, 1, 84, 0, 0, 0, 0]);
    d.extend([0u8; 13]);
    assert_eq!(perch_supervisor::mavlink2_ids(&d), vec![0, 84]);
    assert!(perch_supervisor::mavlink2_ids(&[0xFD, 200, 0]).is_empty());
    assert!(perch_supervisor::mavlink2_ids(&[0x55; 40]).is_empty());
}
