//! `perch preflight` end to end: the whole pipeline on the simulated arena, each set-up mistake
//! seeded in the arena's (or mocap's) configuration, and the check run as a user would run it.
//! A correct arena passes (exit 0); each mistake fails (or warns) the right item with the right
//! advice (exit 1); `--json` gives the same items as the checklist. Mistakes on the two vehicles
//! share a pipeline run, so three runs cover them all.

use perch_tests::Pipeline;
use serde_json::Value;
use std::collections::BTreeSet;

/// Sets `[arena] vehicle[i].params` and applies `more` to the parsed launch file.
fn edit(params: [&str; 2], more: impl FnOnce(&mut toml::Table)) -> impl FnOnce(&mut String) {
    let params = params.map(String::from);
    move |text: &mut String| {
        let mut t: toml::Table = text.parse().expect("launch file");
        if let Some(toml::Value::Array(vs)) = t.get_mut("arena").and_then(|a| a.get_mut("vehicle"))
        {
            for (v, p) in vs.iter_mut().zip(&params) {
                if p.is_empty() {
                    continue;
                }
                let table: toml::Table = format!("params = {{ {p} }}").parse().expect("params");
                if let toml::Value::Table(v) = v {
                    v.insert("params".into(), table["params"].clone());
                }
            }
        }
        more(&mut t);
        *text = toml::to_string(&t).expect("toml");
    }
}

struct Run {
    code: i32,
    items: Vec<Value>,
    text: String,
}

fn preflight(up: &Pipeline) -> Run {
    let (code, out) = up.perch(&["preflight", "--json"]);
    let v: Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| {
        panic!(
            "preflight --json printed no JSON ({e}): {out}\n{}",
            up.log()
        )
    });
    let items = v["items"].as_array().cloned().unwrap_or_default();
    assert_eq!(
        v["ok"],
        Value::Bool(code == 0),
        "ok and the exit status agree: {v}"
    );
    let (tcode, text) = up.perch(&["preflight"]);
    println!("{text}");
    assert_eq!(tcode, code, "the checklist and --json exit alike");
    Run { code, items, text }
}

fn find<'a>(r: &'a Run, group: &str, subject: &str, check: &str) -> &'a Value {
    r.items
        .iter()
        .find(|i| i["group"] == group && i["subject"] == subject && i["check"] == check)
        .unwrap_or_else(|| panic!("no item {group}/{subject}/{check} in {:#?}", r.items))
}

fn expect(r: &Run, group: &str, subject: &str, check: &str, status: &str, advice: &[&str]) {
    let i = find(r, group, subject, check);
    assert_eq!(i["status"], status, "{group}/{subject}/{check}: {i}");
    let a = i["advice"].as_str().unwrap_or_default();
    for word in advice {
        assert!(
            a.contains(word),
            "{group}/{subject}/{check}: advice `{a}` lacks `{word}`"
        );
    }
    // the checklist (another run: its figures may differ) shows the same item, status and advice
    let label = if status == "skip" {
        "skip".to_string()
    } else {
        status.to_uppercase()
    };
    let line = format!("{label:<4}  {group:<8} {subject:<8} {check}");
    assert!(
        r.text.lines().any(|l| l.starts_with(&line)),
        "the checklist lacks `{line}`:\n{}",
        r.text
    );
    if status != "pass" && !a.is_empty() {
        assert!(r.text.contains(a), "the checklist lacks the advice `{a}`");
    }
}

/// The items that are not `pass`, as (group, subject, check).
fn not_passed(r: &Run) -> BTreeSet<(String, String, String)> {
    r.items
        .iter()
        .filter(|i| i["status"] != "pass" && i["status"] != "skip")
        .map(|i| {
            let s = |k: &str| i[k].as_str().unwrap_or_default().to_string();
            (s("group"), s("subject"), s("check"))
        })
        .collect()
}

fn set(t: &mut toml::Table, section: &str, key: &str, v: impl Into<toml::Value>) {
    if let Some(toml::Value::Table(s)) = t.get_mut(section) {
        s.insert(key.into(), v.into());
    }
}

#[test]
fn a_correct_arena_passes_every_item_and_json_gives_the_same_items() {
    let up = Pipeline::up("pfok");
    let r = preflight(&up);
    assert_eq!(r.code, 0, "a correct arena passes: {:#?}", not_passed(&r));
    assert!(not_passed(&r).is_empty(), "{:#?}", not_passed(&r));
    // every group is there, every parameter of both vehicles was read and checked
    for g in ["motive", "vehicle", "params", "vision", "geometry"] {
        assert!(r.items.iter().any(|i| i["group"] == g), "no {g} item");
    }
    for v in ["target", "follower"] {
        for p in perch_ipc::PREFLIGHT_PARAMS {
            expect(&r, "params", v, p, "pass", &[]);
        }
        expect(&r, "vision", v, "fused", "pass", &[]);
        expect(&r, "motive", v, "up axis", "pass", &[]);
        expect(&r, "motive", v, "in model definitions", "pass", &[]);
    }
    expect(&r, "motive", "server", "answers", "pass", &[]);
    // the checklist has one line per JSON item, with the same status
    let lines = r
        .text
        .lines()
        .filter(|l| {
            ["PASS", "WARN", "FAIL", "skip"]
                .iter()
                .any(|s| l.starts_with(s))
        })
        .count();
    assert_eq!(lines, r.items.len(), "{}", r.text);
}

#[test]
fn per_vehicle_px4_mistakes_fail_their_parameter_and_vision_items() {
    // target: vision off, RTL on offboard loss, joystick-only input; follower: a slow
    // offboard-loss timeout, no vision height (and baro as the height reference)
    let up = Pipeline::up_with(
        "pfpx4",
        edit(
            [
                "EKF2_EV_CTRL = 0, COM_OBL_RC_ACT = 3, COM_RC_IN_MODE = 1",
                "COM_OF_LOSS_T = 5.0, EKF2_EV_CTRL = 13, EKF2_HGT_REF = 0",
            ],
            |_| {},
        ),
    );
    let r = preflight(&up);
    assert_eq!(r.code, 1, "mistakes fail");
    expect(
        &r,
        "params",
        "target",
        "EKF2_EV_CTRL",
        "fail",
        &["horizontal (1) and vertical (2)", "EKF2_EV_CTRL = 15"],
    );
    expect(
        &r,
        "params",
        "target",
        "COM_OBL_RC_ACT",
        "fail",
        &["Return", "COM_OBL_RC_ACT = 5"],
    );
    expect(
        &r,
        "params",
        "target",
        "COM_RC_IN_MODE",
        "fail",
        &["MANUAL_CONTROL", "COM_RC_IN_MODE = 4"],
    );
    expect(
        &r,
        "vision",
        "target",
        "fused",
        "fail",
        &["no local position", "EKF2_EV_CTRL"],
    );
    expect(
        &r,
        "params",
        "follower",
        "COM_OF_LOSS_T",
        "fail",
        &["COM_OF_LOSS_T <= 1.0"],
    );
    expect(
        &r,
        "params",
        "follower",
        "EKF2_EV_CTRL",
        "fail",
        &["vertical position (2) is not fused"],
    );
    expect(
        &r,
        "params",
        "follower",
        "EKF2_HGT_REF",
        "warn",
        &["EKF2_HGT_REF = 3"],
    );
    expect(
        &r,
        "vision",
        "follower",
        "fused",
        "fail",
        &["height", "EKF2_EV_CTRL bit 2"],
    );
    let worst = find(&r, "vision", "follower", "fused")["figure"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        worst.contains("within 0.3"),
        "the baro's 0.3 m shows: {worst}"
    );
    // nothing else is wrong
    let expected: BTreeSet<(String, String, String)> = [
        ("params", "target", "EKF2_EV_CTRL"),
        ("params", "target", "COM_OBL_RC_ACT"),
        ("params", "target", "COM_RC_IN_MODE"),
        ("vision", "target", "fused"),
        ("params", "follower", "COM_OF_LOSS_T"),
        ("params", "follower", "EKF2_EV_CTRL"),
        ("params", "follower", "EKF2_HGT_REF"),
        ("vision", "follower", "fused"),
    ]
    .iter()
    .map(|(a, b, c)| (a.to_string(), b.to_string(), c.to_string()))
    .collect();
    assert_eq!(not_passed(&r), expected);
}

#[test]
fn motive_and_system_id_mistakes_fail_their_items() {
    // mocap reads Z-up while the arena (Motive) streams Y-up; the target's configured rigid
    // body (id 5) does not exist in Motive; the follower's MAV_SYS_ID is 7, not the link's 2
    let up = Pipeline::up_with(
        "pfmotive",
        edit(["", "MAV_SYS_ID = 7"], |t| {
            set(t, "mocap", "up_axis", "z");
            set(t, "mocap", "target_body_id", 5);
        }),
    );
    let r = preflight(&up);
    assert_eq!(r.code, 1);
    expect(
        &r,
        "motive",
        "target",
        "in model definitions",
        "fail",
        &["Streaming ID", "target_body_id"],
    );
    expect(&r, "motive", "target", "tracked", "fail", &["wrong id"]);
    expect(
        &r,
        "motive",
        "follower",
        "up axis",
        "fail",
        &["Up Axis to Z", "up_axis = \"y\""],
    );
    let f = find(&r, "motive", "follower", "up axis")["figure"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        f.contains("2.0") || f.contains("1.9"),
        "the follower appears 2 m up: {f}"
    );
    expect(
        &r,
        "vehicle",
        "follower",
        "heartbeat",
        "fail",
        &["MAV_SYS_ID is 7", "MAV_SYS_ID = 2"],
    );
    let hb = find(&r, "vehicle", "follower", "heartbeat")["figure"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(hb.contains("from system 7"), "{hb}");
    // the target's vehicle items are fine: its parameters pass
    expect(&r, "params", "target", "EKF2_EV_CTRL", "pass", &[]);
    expect(&r, "vehicle", "target", "heartbeat", "pass", &[]);
}
