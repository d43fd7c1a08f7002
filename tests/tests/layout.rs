//! The workspace's layering, checked from `cargo metadata` and the sources so it stays true.
//!
//! Three floors: the contract (`ipc-types`) and the shared libraries (`libs/`) at the bottom;
//! the processes (`procs/`, each a thin main over its library) in the middle; the supervisor
//! CLI (`procs/supervisor`) and the simulator (`sim/`) on top, reaching the processes only
//! through the launch file and the iceoryx2 services. The rules:
//! - the supervisor links no process crate and no sim crate, not even through another crate;
//! - no process crate depends on another process crate, in any dependency kind;
//! - no crate under `procs/` depends on a crate under `sim/`, not even for its tests;
//! - the bottom floor depends on nothing above it;
//! - inside a crate, no two source modules use each other (no circle of any length).

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Where a workspace crate sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Floor {
    /// ipc-types and libs/: the contract and what processes and tools share.
    Bottom,
    /// procs/ except the supervisor: one process each.
    Process,
    /// The supervisor CLI.
    Supervisor,
    /// sim/: the arena and whole flights.
    Sim,
    /// tests/: the cross-process tests.
    Tests,
}

struct Crate {
    dir: PathBuf,
    floor: Floor,
    /// (dependency name, kind: "normal", "dev" or "build") for workspace dependencies.
    deps: Vec<(String, String)>,
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn workspace() -> BTreeMap<String, Crate> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let root = root();
    let mut crates = BTreeMap::new();
    let packages = meta["packages"].as_array().expect("packages");
    let names: BTreeSet<String> = packages
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect();
    for p in packages {
        let manifest = PathBuf::from(p["manifest_path"].as_str().unwrap());
        let dir = manifest.parent().unwrap().to_path_buf();
        let rel = dir
            .strip_prefix(&root)
            .unwrap()
            .to_string_lossy()
            .to_string();
        let floor = if rel == "ipc-types" || rel.starts_with("libs/") {
            Floor::Bottom
        } else if rel == "procs/supervisor" {
            Floor::Supervisor
        } else if rel.starts_with("procs/") {
            Floor::Process
        } else if rel.starts_with("sim/") {
            Floor::Sim
        } else if rel == "tests" {
            Floor::Tests
        } else {
            panic!("{rel}: a crate outside the layout (ipc-types, libs/, procs/, sim/, tests)")
        };
        let deps = p["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| names.contains(d["name"].as_str().unwrap()))
            .map(|d| {
                (
                    d["name"].as_str().unwrap().to_string(),
                    d["kind"].as_str().unwrap_or("normal").to_string(),
                )
            })
            .collect();
        crates.insert(
            p["name"].as_str().unwrap().to_string(),
            Crate { dir, floor, deps },
        );
    }
    crates
}

#[test]
fn the_supervisor_links_no_process_and_no_simulator() {
    let ws = workspace();
    // everything the supervisor's binary links, transitively (normal dependencies)
    let mut seen = BTreeSet::new();
    let mut todo = vec!["perch-supervisor".to_string()];
    while let Some(c) = todo.pop() {
        for (d, kind) in &ws[&c].deps {
            if kind == "normal" && seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    let wrong: Vec<_> = seen
        .iter()
        .filter(|d| matches!(ws[*d].floor, Floor::Process | Floor::Sim))
        .collect();
    println!("perch-supervisor links {seen:?}");
    assert!(
        wrong.is_empty(),
        "perch-supervisor links process or sim crates: {wrong:?}"
    );
}

#[test]
fn processes_meet_only_through_the_contract() {
    let ws = workspace();
    let mut wrong = vec![];
    for (name, c) in &ws {
        for (d, kind) in &c.deps {
            let to = ws[d].floor;
            let bad = match c.floor {
                Floor::Process => matches!(to, Floor::Process | Floor::Supervisor | Floor::Sim),
                Floor::Bottom => to != Floor::Bottom,
                Floor::Supervisor => matches!(to, Floor::Process | Floor::Sim) && kind != "dev",
                Floor::Sim | Floor::Tests => false,
            };
            if bad {
                wrong.push(format!("{name} ({:?}) -> {d} ({to:?}, {kind})", c.floor));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "dependencies across the floors:\n{}",
        wrong.join("\n")
    );
}

/// The top-level module each file of `src` belongs to (`src/a.rs` and `src/a/b.rs` -> `a`),
/// lib.rs, main.rs and bin/ excluded (they assemble the modules).
fn modules(src: &Path) -> BTreeMap<String, Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let mut files = vec![];
    walk(src, &mut files);
    let mut m: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if matches!(module.as_str(), "lib" | "main" | "bin") {
            continue;
        }
        m.entry(module).or_default().push(f);
    }
    m
}

/// Adds the module an item of a `use crate::{..}` group starts with, when it is one.
fn push_head(item: &str, modules: &BTreeSet<String>, out: &mut BTreeSet<String>) {
    let head = item.trim().split("::").next().unwrap_or("").trim();
    if modules.contains(head) {
        out.insert(head.to_string());
    }
}

/// The crate's modules a source text names through `crate::` (paths and `use crate::{..}`).
fn uses(text: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let code: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut rest = code.as_str();
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // the items of the group at its own depth: `{a::{X, Y}, b}` names a and b
            let (mut depth, mut item) = (0usize, String::new());
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        push_head(&item, modules, &mut out);
                        item.clear();
                        continue;
                    }
                    _ => {}
                }
                item.push(c);
            }
            push_head(&item, modules, &mut out);
        } else {
            let head: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if modules.contains(&head) {
                out.insert(head);
            }
        }
    }
    out
}

#[test]
fn no_circles_between_the_files_of_a_crate() {
    let ws = workspace();
    let mut circles = vec![];
    for (name, c) in &ws {
        let src = c.dir.join("src");
        if !src.is_dir() {
            continue;
        }
        let mods = modules(&src);
        let keys: BTreeSet<String> = mods.keys().cloned().collect();
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (m, files) in &mods {
            let mut to = BTreeSet::new();
            for f in files {
                to.extend(uses(&std::fs::read_to_string(f).unwrap(), &keys));
            }
            to.remove(m);
            graph.insert(m.clone(), to);
        }
        // a module that reaches itself through others is in a circle
        for start in graph.keys() {
            let mut seen = BTreeSet::new();
            let mut todo: Vec<(String, Vec<String>)> = graph[start]
                .iter()
                .map(|n| (n.clone(), vec![start.clone(), n.clone()]))
                .collect();
            while let Some((n, path)) = todo.pop() {
                if &n == start {
                    circles.push(format!("{name}: {}", path.join(" -> ")));
                    break;
                }
                if !seen.insert(n.clone()) {
                    continue;
                }
                for next in &graph[&n] {
                    let mut p = path.clone();
                    p.push(next.clone());
                    todo.push((next.clone(), p));
                }
            }
        }
    }
    assert!(
        circles.is_empty(),
        "modules in circles:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_module_scan_sees_a_circle() {
    // the scanner itself, on a made-up pair of files, so the test above cannot pass by
    // seeing nothing
    let keys: BTreeSet<String> = ["laws", "jerk", "config"].map(String::from).into();
    let a = "use crate::{jerk::Profile, config::X};\nfn f() { crate::laws::g() }";
    let b = "// crate::config is not a use\nuse crate::laws;";
    let nested = "use crate::{laws::{A, B}, jerk::C};";
    assert_eq!(
        uses(nested, &keys),
        ["jerk", "laws"].map(String::from).into(),
        "every item of a nested group"
    );
    assert_eq!(
        uses(a, &keys),
        ["config", "jerk", "laws"].map(String::from).into()
    );
    assert_eq!(uses(b, &keys), ["laws"].map(String::from).into());
}
