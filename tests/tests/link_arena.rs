//! The link and the arena as processes over UDP, through `perch demo`: the whole PX4 offboard
//! sequence (stream, OFFBOARD, arm, fly, land, disarm) with vision as ODOMETRY (every 2nd
//! frame), signed frames, and a lossy network (15 % up, 25 % down): the COMMAND_LONGs whose
//! ACKs are lost, and the disarm PX4 refuses until its land detector has seen the touchdown,
//! are retried until the heartbeat shows them.

use perch_tests::{bin, root};
use serde_json::Value;
use std::process::Command;

fn set(t: &mut toml::Table, path: &[&str], v: toml::Value) {
    let mut cur = t;
    for k in &path[..path.len() - 1] {
        cur = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .unwrap_or_else(|| panic!("{k} is not a table"));
    }
    cur.insert(path[path.len() - 1].to_string(), v);
}

/// The number in `text` right after `key` (e.g. `lost: 12`).
fn number_after(text: &str, key: &str) -> Option<u64> {
    let at = text.rfind(key)? + key.len();
    let digits: String = text[at..]
        .chars()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

#[test]
fn demo_flies_the_offboard_sequence_with_odometry_signing_and_loss() {
    let dir = std::env::temp_dir().join(format!("perch-link-arena-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let key = dir.join("link.key");
    std::fs::write(&key, format!("{}\n", "5a".repeat(32))).expect("key");
    let text = std::fs::read_to_string(root().join("pipeline.toml")).expect("pipeline.toml");
    let mut t: toml::Table = text.parse().expect("toml");
    set(&mut t, &["link", "vision_message"], "odometry".into());
    set(&mut t, &["link", "vision_every"], 2.into());
    // a 25 % loss of heartbeats must not look like a lost vehicle to safety. PX4 beats at
    // 1 Hz, so a timeout of N s is hit by N lost in a row: at 5 s (0.25^5 = 1e-3 a beat, ~100
    // beats a run) CI lost a vehicle in one run of ten; at 10 s (PX4's own COM_DL_LOSS_T)
    // 0.25^10 = 1e-6 a beat
    set(&mut t, &["link", "heartbeat_timeout_ms"], 10_000.into());
    // the follower's disarm is refused until PX4's land detector sees the touchdown (about
    // 3 s, 6 of the default 8 retries): at 36 % round-trip loss the rest is not enough for an
    // ACCEPTED ACK to come back, so this lossy link gets the budget it needs (10 s)
    set(&mut t, &["link", "command_retries"], 20.into());
    set(&mut t, &["arena", "network", "up", "loss"], 0.15.into());
    set(&mut t, &["arena", "network", "down", "loss"], 0.25.into());
    if let Some(toml::Value::Array(vs)) = t
        .get_mut("link")
        .and_then(|l| l.as_table_mut())
        .and_then(|l| l.get_mut("vehicle"))
    {
        for (i, v) in vs.iter_mut().enumerate() {
            let v = v.as_table_mut().expect("vehicle table");
            v.insert("signing_key_file".into(), key.display().to_string().into());
            v.insert("signing_link_id".into(), (i as i64 + 1).into());
        }
    }
    let config = dir.join("pipeline.toml");
    std::fs::write(&config, toml::to_string(&t).expect("toml")).expect("write");

    let out = Command::new(bin("perch"))
        .args([
            "demo",
            "--law",
            "jerk-limited",
            "--json",
            "--log-level",
            "info",
            "--out",
        ])
        .arg(&dir)
        .arg("--config")
        .arg(&config)
        .output()
        .expect("perch demo");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let log = std::fs::read_to_string(dir.join("up.log")).unwrap_or_default();
    let link: Vec<&str> = log.lines().filter(|l| l.contains("perch_link")).collect();
    let reports: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(
        out.status.success() && reports.len() == 1,
        "perch demo failed ({}):\n{stderr}\nlink log:\n{}",
        out.status,
        link.join("\n")
    );
    let r = &reports[0];
    println!("{r}");
    assert_eq!(r["landed"], true, "{r}");
    assert_eq!(r["aborts"], 0, "{r}");

    // the sequence, for both vehicles, in the link's words
    let has = |what: &str, vehicle: &str| {
        link.iter()
            .any(|l| l.contains(what) && l.contains(&format!("vehicle={vehicle}")))
    };
    for (v, id) in [("target", 1), ("follower", 2)] {
        assert!(
            has(&format!("signed (link id {id})"), v),
            "{v}: the link signs"
        );
        for step in [
            "idle -> streaming",
            "streaming -> requesting-offboard",
            "requesting-offboard -> arming",
            "arming -> flying",
        ] {
            assert!(has(step, v), "{v}: no `{step}` in the link log");
        }
    }
    assert!(has("flying -> disarming: touchdown", "follower"));
    assert!(
        has("disarming -> done", "follower"),
        "the follower disarmed"
    );
    // a refusal retried: PX4 denies the disarm until its land detector sees the touchdown
    let refused = link
        .iter()
        .filter(|l| l.contains("TEMPORARILY_REJECTED"))
        .count();
    let retries = link.iter().filter(|l| l.contains(": retry ")).count();
    // lost packets: the arena's network dropped some, and not every COMMAND_LONG got its ACK
    let arena = log
        .lines()
        .rfind(|l| l.contains("arena stopped"))
        .unwrap_or_default();
    let lost = number_after(arena, "lost:").expect("the arena's summary");
    let undecodable = number_after(arena, "undecodable:").expect("the arena's summary");
    let stopping = link
        .iter()
        .rfind(|l| l.contains("stopping:"))
        .copied()
        .unwrap_or_default();
    let sent = number_after(stopping, "COMMAND_LONGs sent").expect("the link's summary");
    let acks = number_after(stopping, "ACKs").expect("the link's summary");
    println!(
        "refusals {refused}, retries {retries}, COMMAND_LONGs {sent}, ACKs {acks}, datagrams lost by the arena {lost}, undecodable at the arena {undecodable}"
    );
    assert!(refused >= 1, "the disarm refusal");
    assert!(
        retries > refused,
        "retries beyond the refusals (lost ACKs, the heartbeat's wait)"
    );
    assert!(lost > 100, "a lossy network: {lost} lost");
    assert!(acks < sent, "some ACKs were lost: {acks} of {sent}");
    assert_eq!(
        undecodable, 0,
        "the arena decodes signed frames and ODOMETRY"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
