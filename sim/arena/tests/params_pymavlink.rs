//! The arena's parameter protocol seen by pymavlink over real UDP: a user's ground station reads
//! by name, by index, the whole list, and sets an INT32 (bytewise, as PX4) and a REAL32.
#![allow(clippy::unwrap_used)]

mod common;
use common::peers::{ports, python, spawn_arena};
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

#[test]
fn pymavlink_reads_lists_and_sets_the_arena_px4_parameters() {
    let py = python();
    let base = ports();
    let text = format!(
        "[pipeline]\nnamespace = \"arenap{pid}x{base}\"\n[arena]\nnatnet_dest = \"127.0.0.1:{d}\"\nseed = 3\n\
         [arena.network.up]\nloss = 0.0\n[arena.network.down]\nloss = 0.0\n\
         [[arena.vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:{t}\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[arena.vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:{f}\"\nsystem_id = 2\nbody_id = 2\npreset = \"ANT-R\"\nstart_ned = [0.0, 2.0, 0.0]\nparams = {{ COM_RC_IN_MODE = 4, EKF2_EV_DELAY = 7.5 }}\n",
        pid = std::process::id(), d = base, t = base + 2, f = base + 3
    );
    let cfg = std::env::temp_dir().join(format!("arena-params-{}-{base}.toml", std::process::id()));
    std::fs::write(&cfg, text).unwrap();
    let _arena = spawn_arena(&cfg);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/py/param_peer.py");
    let out = Command::new(py)
        .arg(script)
        .args([(base + 3).to_string(), "2".into()])
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&cfg);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("{e}: {stdout}\n{}", String::from_utf8_lossy(&out.stderr)));
    println!("{v}");
    let one = |k: &str| v[k][0].clone();
    let n = perch_arena::PARAMS.len() as u64;
    assert_eq!(one("by_name")["name"], "EKF2_EV_CTRL");
    assert_eq!(one("by_name")["value"], 15, "INT32 decoded bytewise");
    assert_eq!(one("by_name")["type"], 6);
    assert_eq!(one("by_name")["sysid"], 2);
    assert_eq!(one("by_name")["count"], n);
    assert_eq!(one("by_name")["v2"], true, "MAVLink 2 frames");
    assert_eq!(one("by_index")["name"], "MPC_XY_P");
    assert_eq!(one("by_index")["index"], 0);
    let list = v["list"].as_array().unwrap();
    let mut idx: Vec<u64> = list.iter().map(|p| p["index"].as_u64().unwrap()).collect();
    idx.sort_unstable();
    idx.dedup();
    assert_eq!(idx.len() as u64, n, "every parameter listed once: {list:?}");
    let get = |name: &str| list.iter().find(|p| p["name"] == name).unwrap()["value"].clone();
    assert_eq!(get("MAV_SYS_ID"), 2);
    assert!(
        (get("EKF2_EV_DELAY").as_f64().unwrap() - 7.5).abs() < 1e-6,
        "the per-vehicle override"
    );
    assert_eq!(get("COM_RC_IN_MODE"), 4);
    assert_eq!(one("set_int")["value"], 11);
    assert!((one("set_real")["value"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    assert_eq!(one("read_back")["value"], 11, "the set value stays");
}
