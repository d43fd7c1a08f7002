//! The Foxglove well-known channels derived from the pipeline's samples: what Foxglove's 3D
//! panel and log panel understand (`foxglove.FrameTransforms`, `foxglove.SceneUpdate`,
//! `foxglove.PosesInFrame`, `foxglove.Log`), as JSON messages valid under the official JSON
//! schemas (shipped with this crate, from the `@foxglove/schemas` package).
//!
//! Frames: `world` is NED (the pipeline's frame, metres); its parent `map` is the same origin
//! with z up (x north, y west: a half turn about north), so Foxglove's 3D panel, whose camera
//! has z up, shows the arena the right way up. `target` and `follower` are the rigid bodies
//! (FRD, from mocap); `truth/target` and `truth/follower` the arena's ground truth when it runs.
//! Time stamps are the pipeline's CLOCK_MONOTONIC ns (the recordings' log times), the frame's
//! capture time for what comes from a frame.

use crate::Geometry;
use perch_ipc::{
    reason, ArenaFault, ArenaTruth, FaultKind, Law, LogLevel, LogLine, MocapFrame, OperatorOp,
    OperatorRequest, Phase, SafetyState, Setpoint, SupervisorStatus, Verdict, BODY_FOLLOWER,
    BODY_TARGET,
};
use serde_json::{json, Value};
use std::collections::VecDeque;

/// A well-known channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WellKnown {
    /// `/tf`: `foxglove.FrameTransforms` (map, world, target, follower, truth/*).
    Tf,
    /// `/scene`: `foxglove.SceneUpdate` (vehicles, platform, cone, reference, set-point).
    Scene,
    /// `/path/reference`: `foxglove.PosesInFrame`, the follower's set-points.
    ReferencePath,
    /// `/path/follower`: `foxglove.PosesInFrame`, the follower as mocap saw it.
    FollowerPath,
    /// `/log`: `foxglove.Log`, phase and safety state changes, operator requests, faults,
    /// processes that exit or restart, and the processes' own warnings and errors.
    Log,
    /// `/relative`: `perch.v1.Relative`, the measured relative state beside its reference and
    /// the cone's figures, one per frame: what the layout's plots show.
    Relative,
}

/// Every well-known channel, in a fixed order (index = `as usize`).
pub const WELL_KNOWN: [WellKnown; 6] = [
    WellKnown::Tf,
    WellKnown::Scene,
    WellKnown::ReferencePath,
    WellKnown::FollowerPath,
    WellKnown::Log,
    WellKnown::Relative,
];

/// The JSON schema of `/relative` (perch's own; the others are Foxglove's).
const RELATIVE_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"perch.v1.Relative","description":"The measured relative state of a mocap frame beside guidance's reference: z_r is the gap gear to platform (D_t - D_f - contact_z_r_m), m; dz_r = vD_t - vD_f, m/s; *_ref from the last set-point; h_tf, h_b of eqs. 27-28, m; phase and safety by name","type":"object","properties":{"timestamp_ns":{"type":"integer"},"z_r":{"type":"number"},"dz_r":{"type":"number"},"z_r_ref":{"type":["number","null"]},"dz_r_ref":{"type":["number","null"]},"u_ref":{"type":["number","null"]},"h_tf":{"type":"number"},"h_b":{"type":"number"},"phase":{"type":"string"},"phase_id":{"type":"integer"},"law":{"type":"string"},"safety":{"type":"string"},"safety_id":{"type":"integer"},"reasons":{"type":"array","items":{"type":"string"}}},"required":["timestamp_ns","z_r","dz_r","z_r_ref","dz_r_ref","u_ref","h_tf","h_b","phase","phase_id","law","safety","safety_id","reasons"]}"#;

impl WellKnown {
    /// The channel's topic.
    pub fn topic(self) -> &'static str {
        match self {
            WellKnown::Tf => "/tf",
            WellKnown::Scene => "/scene",
            WellKnown::ReferencePath => "/path/reference",
            WellKnown::FollowerPath => "/path/follower",
            WellKnown::Log => "/log",
            WellKnown::Relative => "/relative",
        }
    }
    /// The schema name, e.g. `foxglove.SceneUpdate`.
    pub fn schema_name(self) -> &'static str {
        match self {
            WellKnown::Tf => "foxglove.FrameTransforms",
            WellKnown::Scene => "foxglove.SceneUpdate",
            WellKnown::ReferencePath | WellKnown::FollowerPath => "foxglove.PosesInFrame",
            WellKnown::Log => "foxglove.Log",
            WellKnown::Relative => "perch.v1.Relative",
        }
    }
    /// The official JSON schema (encoding `jsonschema`), as `@foxglove/schemas` ships it.
    pub fn schema(self) -> &'static str {
        match self {
            WellKnown::Tf => include_str!("../schemas/foxglove.FrameTransforms.json"),
            WellKnown::Scene => include_str!("../schemas/foxglove.SceneUpdate.json"),
            WellKnown::ReferencePath | WellKnown::FollowerPath => {
                include_str!("../schemas/foxglove.PosesInFrame.json")
            }
            WellKnown::Log => include_str!("../schemas/foxglove.Log.json"),
            WellKnown::Relative => RELATIVE_SCHEMA,
        }
    }
}

/// One derived message: its channel, its log time (CLOCK_MONOTONIC ns) and its JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct Derived {
    /// The channel.
    pub channel: WellKnown,
    /// The log time, CLOCK_MONOTONIC ns.
    pub log_ns: u64,
    /// The JSON message.
    pub json: Vec<u8>,
}

/// How often the heavier channels are derived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneRates {
    /// Scene updates per second at most (one per mocap frame at most).
    pub scene_hz: f64,
    /// Path updates per second at most.
    pub path_hz: f64,
    /// How much of the paths is kept, seconds.
    pub path_s: f64,
}

impl Default for SceneRates {
    fn default() -> Self {
        Self {
            scene_hz: 25.0,
            path_hz: 5.0,
            path_s: 20.0,
        }
    }
}

/// Frame transforms of the truth at most this often (the arena publishes at its tick, 200 Hz).
const TRUTH_TF_PERIOD_NS: u64 = 10_000_000;
/// Path samples at most this often.
const PATH_SAMPLE_NS: u64 = 50_000_000;

/// The state the well-known channels are derived from: the latest sample of each service. Feed
/// it every sample ([`crate::Recordable::observe`] does); it appends what it derives.
#[derive(Debug)]
pub struct Scene {
    geo: Geometry,
    rates: SceneRates,
    /// Which channels are wanted (index as [`WELL_KNOWN`]): nothing is built for the others
    /// (the live view sets it from its clients' subscriptions).
    pub interest: [bool; WELL_KNOWN.len()],
    setpoint: Option<Setpoint>,
    verdict: Option<Verdict>,
    last_scene_ns: u64,
    last_path_ns: u64,
    last_truth_tf_ns: u64,
    last_path_sample_ns: u64,
    reference_path: VecDeque<(u64, [f64; 3])>,
    follower_path: VecDeque<(u64, [f64; 3])>,
    processes: Vec<(String, bool, u32, i32)>,
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn v3(p: [f64; 3]) -> Value {
    json!({"x": p[0], "y": p[1], "z": p[2]})
}

/// A `[w, x, y, z]` quaternion as Foxglove's `{x, y, z, w}`.
fn quat(q: [f64; 4]) -> Value {
    json!({"x": q[1], "y": q[2], "z": q[3], "w": q[0]})
}

const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

fn pose(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": v3(p), "orientation": quat(q)})
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

fn finite3(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

fn transform(ns: u64, parent: &str, child: &str, p: [f64; 3], q: [f64; 4]) -> Value {
    json!({
        "timestamp": stamp(ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": v3(p),
        "rotation": quat(q),
    })
}

/// A scene entity with every field the schema requires; primitives are added by the caller.
fn entity(
    ns: u64,
    frame: &str,
    id: &str,
    frame_locked: bool,
    metadata: &[(&str, String)],
) -> Value {
    json!({
        "timestamp": stamp(ns),
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": frame_locked,
        "metadata": metadata.iter().map(|(k, v)| json!({"key": k, "value": v})).collect::<Vec<_>>(),
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": [],
    })
}

fn cube(center: [f64; 3], size: [f64; 3], c: Value) -> Value {
    json!({"pose": pose(center, IDENTITY), "size": v3(size), "color": c})
}

fn sphere(center: [f64; 3], d: f64, c: Value) -> Value {
    json!({"pose": pose(center, IDENTITY), "size": v3([d, d, d]), "color": c})
}

fn cylinder(center: [f64; 3], d: f64, h: f64, bottom: f64, top: f64, c: Value) -> Value {
    json!({
        "pose": pose(center, IDENTITY), "size": v3([d, d, h]),
        "bottom_scale": bottom, "top_scale": top, "color": c,
    })
}

/// The well-known log levels.
#[derive(Debug, Clone, Copy)]
enum Level {
    Unknown = 0,
    Info = 2,
    Warning = 3,
    Error = 4,
}

fn name_of(v: u8, f: impl Fn(u8) -> Option<&'static str>) -> String {
    f(v).map_or_else(|| format!("#{v}"), str::to_string)
}

fn phase_name(v: u8) -> String {
    name_of(v, |v| Phase::try_from(v).ok().map(Phase::as_str))
}

fn law_name(v: u8) -> String {
    name_of(v, |v| Law::try_from(v).ok().map(Law::as_str))
}

fn state_name(v: u8) -> String {
    name_of(v, |v| {
        SafetyState::try_from(v).ok().map(SafetyState::as_str)
    })
}

impl Scene {
    /// A scene drawn with `geo`, deriving the heavier channels at `rates`; every channel wanted.
    pub fn new(geo: Geometry, rates: SceneRates) -> Self {
        Self {
            geo,
            rates,
            interest: [true; WELL_KNOWN.len()],
            setpoint: None,
            verdict: None,
            last_scene_ns: 0,
            last_path_ns: 0,
            last_truth_tf_ns: 0,
            last_path_sample_ns: 0,
            reference_path: VecDeque::new(),
            follower_path: VecDeque::new(),
            processes: Vec::new(),
        }
    }

    /// The geometry it draws with.
    pub fn geometry(&self) -> &Geometry {
        &self.geo
    }

    fn wants(&self, w: WellKnown) -> bool {
        self.interest[w as usize]
    }

    fn emit(&self, out: &mut Vec<Derived>, channel: WellKnown, log_ns: u64, v: &Value) {
        out.push(Derived {
            channel,
            log_ns,
            json: v.to_string().into_bytes(),
        });
    }

    fn log(&self, out: &mut Vec<Derived>, ns: u64, level: Level, name: &str, message: String) {
        if !self.wants(WellKnown::Log) {
            return;
        }
        let v = json!({
            "timestamp": stamp(ns), "level": level as u8, "message": message,
            "name": name, "file": "", "line": 0,
        });
        self.emit(out, WellKnown::Log, ns, &v);
    }

    /// A process's warning or error: logged at its level, with its source location and, when
    /// lines were lost before it (the publisher's rate limit), how many.
    pub fn log_line(&mut self, l: &LogLine, out: &mut Vec<Derived>) {
        if !self.wants(WellKnown::Log) {
            return;
        }
        let level = match l.level() {
            Ok(LogLevel::Error) => Level::Error,
            Ok(LogLevel::Warn) => Level::Warning,
            Err(_) => Level::Unknown,
        };
        let mut message = l.message().to_string();
        if l.dropped > 0 {
            message.push_str(&format!(" ({} lines dropped)", l.dropped));
        }
        let ns = if l.event_ns != 0 {
            l.event_ns
        } else {
            l.publish_ns
        };
        let v = json!({
            "timestamp": stamp(ns), "level": level as u8, "message": message,
            "name": l.process(), "file": l.file(), "line": l.line,
        });
        self.emit(out, WellKnown::Log, ns, &v);
    }

    /// A mocap frame: the body transforms, and at most `scene_hz` the scene and `path_hz` the
    /// paths.
    pub fn frame(&mut self, f: &MocapFrame, out: &mut Vec<Derived>) {
        let ns = if f.capture_ns != 0 {
            f.capture_ns
        } else {
            f.publish_ns
        };
        let usable = |i: usize| {
            let b = &f.bodies[i];
            b.is_valid() && b.is_finite()
        };
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        if self.wants(WellKnown::Tf) {
            let mut tfs = vec![transform(
                ns,
                "map",
                "world",
                [0.0; 3],
                [0.0, 1.0, 0.0, 0.0],
            )];
            for (i, name) in [(BODY_TARGET, "target"), (BODY_FOLLOWER, "follower")] {
                if usable(i) {
                    let b = &f.bodies[i];
                    tfs.push(transform(ns, "world", name, b.position, b.quat_wxyz));
                }
            }
            self.emit(out, WellKnown::Tf, ns, &json!({ "transforms": tfs }));
        }
        if usable(BODY_FOLLOWER) && ns >= self.last_path_sample_ns + PATH_SAMPLE_NS {
            self.last_path_sample_ns = ns;
            push_path(&mut self.follower_path, ns, fo.position, self.rates.path_s);
            if let Some(s) = &self.setpoint {
                let p = s.vehicles[BODY_FOLLOWER].position;
                if finite3(&p) && s.vehicles[BODY_FOLLOWER].valid != 0 {
                    push_path(&mut self.reference_path, ns, p, self.rates.path_s);
                }
            }
        }
        let both = usable(BODY_TARGET) && usable(BODY_FOLLOWER);
        if both && self.wants(WellKnown::Relative) {
            let v = self.relative(ns, f);
            self.emit(out, WellKnown::Relative, ns, &v);
        }
        if both && self.wants(WellKnown::Scene) && due(ns, self.last_scene_ns, self.rates.scene_hz)
        {
            self.last_scene_ns = ns;
            let v = self.scene_update(ns, t.position, fo.position);
            self.emit(out, WellKnown::Scene, ns, &v);
        }
        if due(ns, self.last_path_ns, self.rates.path_hz) {
            self.last_path_ns = ns;
            for (w, path) in [
                (WellKnown::ReferencePath, &self.reference_path),
                (WellKnown::FollowerPath, &self.follower_path),
            ] {
                if self.wants(w) {
                    let poses: Vec<Value> = path.iter().map(|(_, p)| pose(*p, IDENTITY)).collect();
                    let v = json!({"timestamp": stamp(ns), "frame_id": "world", "poses": poses});
                    self.emit(out, w, ns, &v);
                }
            }
        }
    }

    fn relative(&self, ns: u64, f: &MocapFrame) -> Value {
        let (t, fo) = (&f.bodies[BODY_TARGET], &f.bodies[BODY_FOLLOWER]);
        let z_r = t.position[2] - fo.position[2];
        let sp = self.setpoint.as_ref();
        let v = self.verdict.as_ref();
        json!({
            "timestamp_ns": ns,
            "z_r": z_r - self.geo.contact_z_r_m,
            "dz_r": t.velocity[2] - fo.velocity[2],
            "z_r_ref": sp.map(|s| s.reference.z_r),
            "dz_r_ref": sp.map(|s| s.reference.dz_r),
            "u_ref": sp.map(|s| s.reference.u),
            "h_tf": (t.position[0] - fo.position[0]).hypot(t.position[1] - fo.position[1]),
            "h_b": self.geo.h_b(z_r),
            "phase": sp.map_or("none".into(), |s| phase_name(s.phase)),
            "phase_id": sp.map_or(-1, |s| i32::from(s.phase)),
            "law": sp.map_or("none".into(), |s| law_name(s.law)),
            "safety": v.map_or("none".into(), |v| state_name(v.state)),
            "safety_id": v.map_or(-1, |v| i32::from(v.state)),
            "reasons": v.map_or(Vec::new(), |v| reason::names(v.reasons)),
        })
    }

    fn scene_update(&self, ns: u64, t: [f64; 3], f: [f64; 3]) -> Value {
        let g = &self.geo;
        let z_r = t[2] - f[2];
        let h_tf = (t[0] - f[0]).hypot(t[1] - f[1]);
        let h_b = g.h_b(z_r);
        let inside = h_tf < h_b;
        let mut entities = Vec::new();
        // the carrier: its box with the top at the platform's surface (FRD: z down)
        let tz = g.target_size_m[2];
        let mut e = entity(
            ns,
            "target",
            "target",
            true,
            &[("vehicle", "CARRIER-1 (target)".into())],
        );
        e["cubes"] = json!([cube(
            [0.0, 0.0, -g.platform_height_m + tz / 2.0 + 0.01],
            g.target_size_m,
            color(0.35, 0.45, 0.6, 0.8)
        )]);
        entities.push(e);
        let mut e = entity(ns, "target", "platform", true, &[]);
        let side = 2.0 * g.platform_half_m;
        e["cubes"] = json!([cube(
            [0.0, 0.0, -g.platform_height_m + 0.005],
            [side.max(0.01), side.max(0.01), 0.01],
            color(1.0, 0.6, 0.1, 0.9)
        )]);
        entities.push(e);
        // the follower: its box with the bottom at the gear
        let fz = g.follower_size_m[2];
        let mut e = entity(
            ns,
            "follower",
            "follower",
            true,
            &[("vehicle", "ANT-R (follower)".into())],
        );
        e["cubes"] = json!([cube(
            [0.0, 0.0, g.gear_offset_m - fz / 2.0],
            g.follower_size_m,
            color(0.2, 0.8, 0.3, 0.9)
        )]);
        entities.push(e);
        // the cone (eqs. 27-29): at the follower's gear height a disc of radius H_b(z_r), and
        // the cone itself from there down to the platform
        let cone_color = if inside {
            color(0.1, 0.8, 0.2, 0.35)
        } else {
            color(0.9, 0.1, 0.1, 0.45)
        };
        let meta = [
            ("z_r", format!("{z_r:.6}")),
            ("h_b", format!("{h_b:.6}")),
            ("h_tf", format!("{h_tf:.6}")),
            ("cone_m", g.cone_m.to_string()),
            ("cone_q", g.cone_q.to_string()),
            ("contact_z_r_m", g.contact_z_r_m.to_string()),
            ("inside", inside.to_string()),
        ];
        let gear_d = f[2] + g.gear_offset_m;
        let deck_d = t[2] - g.platform_height_m;
        let mut e = entity(ns, "world", "cone/now", false, &meta);
        e["cylinders"] = json!([cylinder(
            [t[0], t[1], gear_d],
            2.0 * h_b,
            0.005,
            1.0,
            1.0,
            cone_color.clone()
        )]);
        entities.push(e);
        let height = deck_d - gear_d;
        let mut e = entity(ns, "world", "cone", false, &meta);
        if height > 0.005 && h_b > 0.0 {
            // min z (NED: the top) is the follower's height, max z the platform
            let deck = g.h_b(g.contact_z_r_m);
            e["cylinders"] = json!([cylinder(
                [t[0], t[1], (gear_d + deck_d) / 2.0],
                2.0 * h_b,
                height,
                1.0,
                (deck / h_b).clamp(0.0, 1.0),
                color(0.3, 0.6, 1.0, 0.12)
            )]);
        }
        entities.push(e);
        // the reference point (z_r^o above the target) and the guidance set-points
        let mut e = entity(ns, "world", "reference", false, &[]);
        let mut sp = entity(ns, "world", "setpoint", false, &[]);
        let mut label = format!(
            "z_r {:.2} m  H_tf {h_tf:.2} / H_b {h_b:.2} m",
            z_r - g.contact_z_r_m
        );
        if let Some(s) = &self.setpoint {
            let d = t[2] - g.contact_z_r_m - s.reference.z_r;
            if d.is_finite() {
                e["spheres"] = json!([sphere([t[0], t[1], d], 0.06, color(1.0, 1.0, 0.0, 0.9))]);
                e["metadata"] =
                    json!([{"key": "z_r_ref", "value": format!("{:.6}", s.reference.z_r)}]);
            }
            let mut spheres = Vec::new();
            for (i, c) in [
                (BODY_FOLLOWER, color(1.0, 0.2, 1.0, 0.9)),
                (BODY_TARGET, color(0.4, 0.4, 1.0, 0.9)),
            ] {
                let v = &s.vehicles[i];
                if v.valid != 0 && finite3(&v.position) {
                    spheres.push(sphere(v.position, 0.05, c));
                }
            }
            sp["spheres"] = Value::Array(spheres);
            label = format!("{}  {label}", phase_name(s.phase));
        }
        if let Some(v) = &self.verdict {
            label = format!("{label}  safety {}", state_name(v.state));
        }
        entities.push(e);
        entities.push(sp);
        let mut e = entity(ns, "follower", "label", true, &[]);
        e["texts"] = json!([{
            "pose": pose([0.0, 0.0, -0.25], IDENTITY), "billboard": true, "font_size": 14.0,
            "scale_invariant": true, "color": color(1.0, 1.0, 1.0, 1.0), "text": label,
        }]);
        entities.push(e);
        json!({"deletions": [], "entities": entities})
    }

    /// A guidance set-point: the reference and the phase (a change is logged).
    pub fn setpoint(&mut self, s: &Setpoint, out: &mut Vec<Derived>) {
        let before = self.setpoint.map(|p| p.phase);
        if before != Some(s.phase) {
            let (from, to) = (
                before.map_or("none".into(), phase_name),
                phase_name(s.phase),
            );
            if s.phase == Phase::Landing as u8 && before != Some(Phase::Hold as u8) {
                // a new landing: the paths start again
                self.reference_path.clear();
                self.follower_path.clear();
            }
            let level = if s.phase == Phase::Abort as u8 {
                Level::Error
            } else {
                Level::Info
            };
            let msg = format!("phase {from} -> {to} (law {})", law_name(s.law));
            self.log(out, s.publish_ns, level, "guidance", msg);
        }
        self.setpoint = Some(*s);
    }

    /// A safety verdict: a change of state or reasons is logged.
    pub fn verdict(&mut self, v: &Verdict, out: &mut Vec<Derived>) {
        let changed = self
            .verdict
            .is_none_or(|p| p.state != v.state || p.reasons != v.reasons);
        if changed {
            let level = match SafetyState::try_from(v.state) {
                Ok(SafetyState::Safe) => Level::Info,
                Ok(SafetyState::Hold) => Level::Warning,
                _ => Level::Error,
            };
            let reasons = reason::names(v.reasons);
            let msg = if reasons.is_empty() {
                format!("safety {}", state_name(v.state))
            } else {
                format!(
                    "safety {}: {} (H_tf {:.3} m, H_b {:.3} m)",
                    state_name(v.state),
                    reasons.join(", "),
                    v.h_tf,
                    v.h_b
                )
            };
            self.log(out, v.publish_ns, level, "safety", msg);
        }
        self.verdict = Some(*v);
    }

    /// The arena's ground truth: its frames (`truth/target`, `truth/follower`).
    pub fn truth(&mut self, t: &ArenaTruth, out: &mut Vec<Derived>) {
        let ns = t.publish_ns;
        if !self.wants(WellKnown::Tf) || ns < self.last_truth_tf_ns + TRUTH_TF_PERIOD_NS {
            return;
        }
        self.last_truth_tf_ns = ns;
        let tfs: Vec<Value> = [
            (BODY_TARGET, "truth/target"),
            (BODY_FOLLOWER, "truth/follower"),
        ]
        .iter()
        .filter(|(i, _)| finite3(&t.bodies[*i].position))
        .map(|(i, name)| {
            let b = &t.bodies[*i];
            transform(ns, "world", name, b.position, b.quat_wxyz)
        })
        .collect();
        self.emit(out, WellKnown::Tf, ns, &json!({ "transforms": tfs }));
    }

    /// An operator request: logged.
    pub fn operator(&mut self, r: &OperatorRequest, out: &mut Vec<Derived>) {
        let op = OperatorOp::try_from(r.op).map_or_else(|e| e.to_string(), |o| o.to_string());
        let msg = if r.op == OperatorOp::Land as u8 {
            format!("operator request: {op} with {}", law_name(r.law))
        } else {
            format!("operator request: {op}")
        };
        self.log(out, r.publish_ns, Level::Info, "operator", msg);
    }

    /// A fault injected into the arena: logged.
    pub fn fault(&mut self, f: &ArenaFault, out: &mut Vec<Derived>) {
        let kind = FaultKind::try_from(f.kind).map_or_else(|e| e.to_string(), |k| k.to_string());
        let body = match f.body as usize {
            BODY_TARGET => "target",
            BODY_FOLLOWER => "follower",
            _ => "every body",
        };
        let msg = format!("arena fault: {kind} on {body} for {} ms", f.duration_ms);
        self.log(out, f.publish_ns, Level::Warning, "arena", msg);
    }

    /// The supervisor's status: a process that stops running or restarts is logged.
    pub fn supervisor(&mut self, s: &SupervisorStatus, out: &mut Vec<Derived>) {
        let now: Vec<(String, bool, u32, i32)> = s
            .processes()
            .iter()
            .map(|p| {
                (
                    p.name.as_str().to_string(),
                    p.running != 0,
                    p.restarts,
                    p.last_exit,
                )
            })
            .collect();
        for (name, running, restarts, exit) in &now {
            let Some((_, was, before, _)) = self.processes.iter().find(|p| &p.0 == name) else {
                continue;
            };
            if *was && !running {
                let msg = format!("process {name} exited (status {exit})");
                self.log(out, s.publish_ns, Level::Warning, "supervisor", msg);
            } else if restarts > before {
                let msg = format!("process {name} restarted ({restarts} restarts)");
                self.log(out, s.publish_ns, Level::Warning, "supervisor", msg);
            }
        }
        self.processes = now;
    }
}

fn due(ns: u64, last: u64, hz: f64) -> bool {
    hz > 0.0 && (last == 0 || ns.saturating_sub(last) as f64 >= 1e9 / hz)
}

fn push_path(path: &mut VecDeque<(u64, [f64; 3])>, ns: u64, p: [f64; 3], keep_s: f64) {
    path.push_back((ns, p));
    let keep = (keep_s * 1e9) as u64;
    while path
        .front()
        .is_some_and(|(t, _)| ns.saturating_sub(*t) > keep)
    {
        path.pop_front();
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use perch_ipc::BodyPose;

    fn frame(ns: u64, target_d: f64, follower: [f64; 3]) -> MocapFrame {
        let body = |p| BodyPose {
            position: p,
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            valid: 1,
            ..Default::default()
        };
        MocapFrame {
            seq: 1,
            capture_ns: ns,
            publish_ns: ns + 1000,
            bodies: [body([0.0, 0.0, target_d]), body(follower)],
            ..Default::default()
        }
    }

    fn parse(d: &Derived) -> Value {
        serde_json::from_slice(&d.json).unwrap()
    }

    #[test]
    fn a_frame_gives_the_transforms_and_the_cone_of_eq_28() {
        let mut s = Scene::new(Geometry::default(), SceneRates::default());
        let mut out = Vec::new();
        // the follower 1.2 m above the target's origin, 0.3 m off horizontally
        s.frame(&frame(5_000_000_123, -1.5, [0.3, 0.0, -2.7]), &mut out);
        let tf = parse(out.iter().find(|d| d.channel == WellKnown::Tf).unwrap());
        let f = tf["transforms"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["child_frame_id"] == "follower")
            .unwrap();
        assert_eq!(f["parent_frame_id"], "world");
        assert_eq!(f["translation"]["z"], -2.7);
        assert_eq!(f["timestamp"], json!({"sec": 5, "nsec": 123}));
        let scene = parse(out.iter().find(|d| d.channel == WellKnown::Scene).unwrap());
        let now = scene["entities"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"] == "cone/now")
            .unwrap();
        let d = now["cylinders"][0]["size"]["x"].as_f64().unwrap();
        // H_b = 0.5 * (1.2 - 0.17) + 0.1
        assert!((d / 2.0 - (0.5 * (1.2 - 0.17) + 0.1)).abs() < 1e-9, "{d}");
    }

    #[test]
    fn nothing_is_built_for_an_unwanted_channel_and_the_scene_is_rate_limited() {
        let mut s = Scene::new(Geometry::default(), SceneRates::default());
        s.interest = [false; WELL_KNOWN.len()];
        let mut out = Vec::new();
        s.frame(&frame(1_000_000_000, -1.5, [0.0, 0.0, -3.0]), &mut out);
        assert!(out.is_empty());
        s.interest = [true; WELL_KNOWN.len()];
        for i in 0..100 {
            s.frame(
                &frame(2_000_000_000 + i * 10_000_000, -1.5, [0.0, 0.0, -3.0]),
                &mut out,
            );
        }
        let n = |w| out.iter().filter(|d| d.channel == w).count();
        assert_eq!(n(WellKnown::Tf), 100);
        assert_eq!(
            n(WellKnown::Scene),
            25,
            "25 Hz over one second of 100 Hz frames"
        );
        assert_eq!(n(WellKnown::FollowerPath), 5);
        assert_eq!(n(WellKnown::Relative), 100);
    }

    #[test]
    fn state_changes_are_logged_once() {
        let mut s = Scene::new(Geometry::default(), SceneRates::default());
        let mut out = Vec::new();
        let sp = |phase: Phase| Setpoint {
            phase: phase as u8,
            law: Law::JerkLimited as u8,
            ..Default::default()
        };
        s.setpoint(&sp(Phase::Ready), &mut out);
        s.setpoint(&sp(Phase::Ready), &mut out);
        s.setpoint(&sp(Phase::Landing), &mut out);
        let v = Verdict {
            state: SafetyState::Hold as u8,
            reasons: reason::CONE,
            ..Default::default()
        };
        s.verdict(&v, &mut out);
        s.verdict(&v, &mut out);
        let logs: Vec<Value> = out.iter().map(parse).collect();
        assert_eq!(logs.len(), 3, "{logs:?}");
        assert_eq!(
            logs[1]["message"],
            "phase ready -> landing (law jerk-limited)"
        );
        assert_eq!(logs[2]["level"], 3);
        assert!(logs[2]["message"].as_str().unwrap().contains("cone"));
    }

    #[test]
    fn a_process_warning_is_logged_with_its_name_location_and_losses() {
        let mut s = Scene::new(Geometry::default(), SceneRates::default());
        let mut out = Vec::new();
        let mut l = LogLine::new(LogLevel::Error, "mocap", "perch_mocap::run", "no frames")
            .with_location("procs/mocap/src/run.rs", 42);
        l.event_ns = 2_500_000_000;
        l.dropped = 12;
        s.log_line(&l, &mut out);
        let v = parse(&out[0]);
        assert_eq!(out[0].channel, WellKnown::Log);
        assert_eq!(v["level"], 4);
        assert_eq!(v["name"], "mocap");
        assert_eq!(v["message"], "no frames (12 lines dropped)");
        assert_eq!(v["file"], "procs/mocap/src/run.rs");
        assert_eq!(v["line"], 42);
        assert_eq!(v["timestamp"]["sec"], 2);
    }
}
