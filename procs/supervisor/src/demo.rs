//! `perch demo`: the main job. A complete simulated air-to-air landing, with each chosen law in
//! turn, reported beside the paper's Table 2.
//!
//! It runs an isolated copy of the launch file (its own namespace and UDP ports, so it never
//! meets a pipeline already running), with guidance's `autostart` off, under a `perch up` child;
//! asks for a flight (`start`: the link arms both vehicles in OFFBOARD, guidance takes off and
//! positions them), lands with each law from `ready`, re-positions in between, then stops
//! everything. Exit status 0 only if every landing touched down on the platform with no abort.

use crate::client::ClientError;
use crate::launch::{write_isolated, IsolateError};
use crate::operator::{land_once, print_reports, Operator, Watch};
use perch_common::{now_ns, PerchNode, Shutdown};
use perch_ipc::{FeedForward, FlightState, Law, OperatorOp, Phase};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

/// What `perch demo` should do.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// The launch file to copy.
    pub config: PathBuf,
    /// The landings, in order: each law with its set-points' feed-forward.
    pub laws: Vec<(Law, FeedForward)>,
    /// Where the launch file copy, the logs and the reports go (a temporary directory if none).
    pub out: Option<PathBuf>,
    /// One JSON object per law on stdout instead of the table.
    pub json: bool,
    /// The carrier's path (`[guidance.carrier] path`: hover, line, circle) for the demo's
    /// copy of the launch file (None: the launch file's).
    pub carrier_path: Option<String>,
    /// Its speed, m/s (`[guidance.carrier] speed_mps`; None: the launch file's).
    pub carrier_speed: Option<f64>,
}

/// `perch demo` could not run.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The isolated copy of the launch file.
    #[error(transparent)]
    Isolate(#[from] IsolateError),
    /// Reading or writing a file of the demo's directory.
    #[error("cannot {what} {}: {cause}", path.display())]
    File {
        /// What was being done: `read`, `write`, `create`.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// Where this executable is (to run `perch up`).
    #[error("cannot find this executable to run perch up: {0}")]
    Exe(std::io::Error),
    /// `perch up` could not be started.
    #[error("cannot start perch up: {0}")]
    Start(std::io::Error),
    /// Talking to the pipeline.
    #[error(transparent)]
    Client(#[from] ClientError),
}

impl From<perch_operator::OperatorError> for DemoError {
    fn from(e: perch_operator::OperatorError) -> Self {
        DemoError::Client(e.into())
    }
}

/// The demo's landings for `--law L|all` and `--feed-forward`: with `all` and no
/// feed-forward given, bang-bang and bang-zero-bang each position-only (2552, as the paper
/// flew) then with feed-forward (2048), and jerk-limited with the launch file's (2048).
pub fn demo_landings(
    law: &str,
    ff: Option<FeedForward>,
) -> Result<Vec<(Law, FeedForward)>, String> {
    let laws = if law == "all" {
        Law::ALL.to_vec()
    } else {
        vec![law.parse::<Law>()?]
    };
    Ok(match ff {
        Some(ff) => laws.into_iter().map(|l| (l, ff)).collect(),
        None if law == "all" => laws
            .into_iter()
            .flat_map(|l| match l {
                Law::JerkLimited => vec![(l, FeedForward::Default)],
                _ => vec![(l, FeedForward::Off), (l, FeedForward::On)],
            })
            .collect(),
        None => laws
            .into_iter()
            .map(|l| (l, FeedForward::Default))
            .collect(),
    })
}

struct UpChild(Child);

impl Drop for UpChild {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child: perch up stops its processes in reverse order
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let until = now_ns() + 15_000_000_000;
        while matches!(self.0.try_wait(), Ok(None)) && now_ns() < until {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn say(msg: &str) {
    eprintln!("[demo] {msg}");
}

fn wait_phase(
    watch: &mut Watch,
    want: Phase,
    timeout: Duration,
    shutdown: &Shutdown,
) -> Result<(), ClientError> {
    let mut last = None;
    let ok = watch.wait(timeout, false, |w| {
        let p = w.phase();
        if p != last {
            if let Some(p) = p {
                say(&format!("phase {p}"));
            }
            last = p;
        }
        p == Some(want) || shutdown.requested()
    });
    if shutdown.requested() {
        return Err(ClientError::Refused("interrupted".into()));
    }
    if !ok {
        return Err(ClientError::Refused(format!(
            "phase `{want}` not reached within {timeout:?} (phase `{}`)",
            watch.phase().map_or("none", |p| p.as_str())
        )));
    }
    Ok(())
}

/// Runs the demo; returns the exit status (0: every landing landed).
pub fn run(opts: &DemoOptions, shutdown: &Shutdown) -> Result<i32, DemoError> {
    let tmp;
    let dir: &Path = match &opts.out {
        Some(d) => d,
        None => {
            tmp = std::env::temp_dir().join(format!("perch-demo-{}", std::process::id()));
            &tmp
        }
    };
    let ns = format!("demo{}", std::process::id());
    let (path, _ports) = write_isolated(&opts.config, dir, &ns)?;
    let file = |what: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |cause| DemoError::File { what, path, cause }
    };
    // guidance waits for the operator (this demo) instead of landing from the first frames
    let mut text = std::fs::read_to_string(&path).map_err(file("read", &path))?;
    // (the shipped launch file has autostart = false already; a user's may not)
    text = text.replace("autostart = true", "autostart = false");
    // the recorder (when the launch file has one) writes into the demo's directory; the live
    // view keeps the launch file's address when it is free (a Foxglove already pointed at it
    // connects), else it has the isolated copy's
    let mut view_url = None;
    if let Ok(mut t) = text.parse::<toml::Table>() {
        let has_view = t
            .get("process")
            .and_then(|p| p.as_array())
            .is_some_and(|ps| {
                ps.iter()
                    .any(|p| p.get("name").and_then(|n| n.as_str()) == Some("view"))
            });
        if let (true, Some(toml::Value::Table(v))) = (has_view, t.get_mut("view")) {
            let configured = perch_common::PipelineFile::load(&opts.config)
                .ok()
                .and_then(|f| {
                    f.table
                        .get("view")
                        .and_then(|v| v.get("bind"))
                        .and_then(|b| b.as_str())
                        .map(str::to_string)
                })
                .unwrap_or_else(|| "127.0.0.1:8765".into());
            if std::net::TcpListener::bind(configured.as_str()).is_ok() {
                v.insert("bind".into(), configured.clone().into());
            }
            let enabled = v.get("enabled").and_then(|e| e.as_bool()) != Some(false);
            if enabled {
                view_url = v
                    .get("bind")
                    .and_then(|b| b.as_str())
                    .map(|b| format!("ws://{b}"));
            }
        }
        // the carrier's path (guidance checks the values when it starts)
        if opts.carrier_path.is_some() || opts.carrier_speed.is_some() {
            if let Some(toml::Value::Table(g)) = t.get_mut("guidance") {
                let c = g
                    .entry("carrier")
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                if let toml::Value::Table(c) = c {
                    if let Some(p) = &opts.carrier_path {
                        c.insert("path".into(), p.clone().into());
                    }
                    if let Some(v) = opts.carrier_speed {
                        c.insert("speed_mps".into(), v.into());
                    }
                }
            }
        }
        if let Some(toml::Value::Table(r)) = t.get_mut("recorder") {
            r.insert(
                "output_dir".into(),
                dir.join("recordings").to_string_lossy().into_owned().into(),
            );
        }
        text = toml::to_string(&t).unwrap_or(text);
    }
    std::fs::write(&path, &text).map_err(file("write", &path))?;
    let log_path = dir.join("up.log");
    let log = std::fs::File::create(&log_path).map_err(file("create", &log_path))?;
    let exe = std::env::current_exe().map_err(DemoError::Exe)?;
    say(&format!(
        "starting the pipeline with the simulated arena ({}; log {})",
        path.display(),
        dir.join("up.log").display()
    ));
    let child = Command::new(exe)
        .args(["up", "--config"])
        .arg(&path)
        .stdout(
            log.try_clone()
                .map_err(file("duplicate the handle of", &log_path))?,
        )
        .stderr(log)
        .spawn()
        .map_err(DemoError::Start)?;
    let _up = UpChild(child);
    if let Some(url) = &view_url {
        say(&format!(
            "live view: {url} (Foxglove: Open connection, Foxglove WebSocket; layout docs/foxglove-layout.json)"
        ));
    }
    let node = PerchNode::new("demo", &ns).map_err(ClientError::from)?;
    let mut watch = Watch::new(&node)?;
    let mut operator = Operator::new(&node)?;
    if !watch.wait(Duration::from_secs(20), false, |w| {
        w.last_setpoint.is_some()
    }) {
        return Err(ClientError::Refused(format!(
            "no setpoints within 20 s: see {}",
            dir.join("up.log").display()
        ))
        .into());
    }
    // the link must hear both vehicles before a flight can start
    let both_ok = |w: &Watch| {
        w.vehicles
            .is_some_and(|v| v.vehicles.iter().all(|s| s.link_ok != 0))
    };
    if !watch.wait(Duration::from_secs(20), false, both_ok) {
        return Err(ClientError::Refused(format!(
            "the link did not hear both vehicles within 20 s: see {}",
            dir.join("up.log").display()
        ))
        .into());
    }
    let mut reports: Vec<Value> = Vec::new();
    for (i, (law, ff)) in opts.laws.iter().enumerate() {
        say(&format!(
            "flight {}: arm, take off and position (law {law}, feed-forward {ff} next)",
            i + 1
        ));
        // a request reaches only the subscribers present when it is sent: repeat it until the
        // link has taken it up (Start is ignored by a flight already under way)
        let taken = |w: &Watch| {
            w.phase()
                .is_some_and(|p| p != Phase::Idle && p != Phase::Landed)
                && w.vehicles.is_some_and(|v| {
                    v.vehicles.iter().all(|s| {
                        s.flight != FlightState::Idle as u8 && s.flight != FlightState::Done as u8
                    })
                })
        };
        for attempt in 0..5 {
            operator.send(OperatorOp::Start, *law)?;
            if watch.wait(Duration::from_secs(3), false, taken) {
                break;
            }
            say(&format!(
                "start not taken up yet (attempt {}), sending again",
                attempt + 1
            ));
        }
        wait_phase(&mut watch, Phase::Ready, Duration::from_secs(90), shutdown)?;
        say(&format!("landing with {law} (feed-forward {ff})"));
        let r = land_once(&mut operator, &mut watch, *law, *ff, true)?.unwrap_or(Value::Null);
        say(&format!(
            "{law}: landed {} in {} s, touchdown {} m/s",
            r["landed"],
            r["t_land_s"]
                .as_f64()
                .map_or("-".into(), |t| format!("{t:.2}")),
            r["touchdown_speed_mps"]
                .as_f64()
                .or(r["touchdown_speed_mocap_mps"].as_f64())
                .map_or("-".into(), |t| format!("{t:.3}"))
        ));
        let landed = r["landed"] == true;
        reports.push(r);
        if !landed {
            break;
        }
        // the follower is disarmed on the platform before the next flight (land_once waited)
    }
    say("stopping: both vehicles land and disarm");
    let _ = operator.send(OperatorOp::Stop, Law::BangZeroBang);
    watch.wait(Duration::from_secs(2), false, |_| false);
    // the link's own figure of the datagrams it wrote to the follower, over the whole run (an
    // upper bound of every landing's largest gap)
    if let Ok(mut i) = node.inlet::<perch_ipc::ProcessStats>(perch_ipc::Topic::Stats("link")) {
        if let Some(f) = crate::client::wait_latest(&mut i, Duration::from_millis(1500))
            .and_then(|s| s.find_loop("setpoint-interval").copied())
        {
            let max_ms = f.max_ns as f64 / 1e6;
            say(&format!(
                "link output: {} setpoints to the follower, interval max {max_ms:.1} ms over the whole run, {} missed",
                f.count, f.missed
            ));
            for r in reports.iter_mut() {
                r["link_setpoint_interval_max_ms_run"] = serde_json::json!(max_ms);
            }
        }
    }
    // stop the pipeline (the recorder closes its files), then plot each recorded landing
    drop(_up);
    if opts.out.is_some() {
        plot_recordings(dir, &crate::operator::plot_options(&path), &mut reports);
    }
    let _ = std::fs::write(
        dir.join("reports.json"),
        reports
            .iter()
            .map(|r| r.to_string())
            .collect::<Vec<_>>()
            .join("\n")
            + "\n",
    );
    if opts.json {
        for r in &reports {
            println!("{r}");
        }
    } else {
        print_reports(&reports);
    }
    let all = reports.len() == opts.laws.len() && reports.iter().all(|r| r["landed"] == true);
    if opts.out.is_none() {
        let _ = std::fs::remove_dir_all(dir);
    } else {
        say(&format!(
            "reports, launch file and logs in {}",
            dir.display()
        ));
    }
    Ok(if all { 0 } else { 1 })
}

/// Plots every recorded landing of the demo into `DIR/plots/<recording>/` and notes the files
/// in the reports (in landing order).
fn plot_recordings(dir: &Path, opts: &perch_mcap::PlotOptions, reports: &mut [Value]) {
    let Ok(entries) = std::fs::read_dir(dir.join("recordings")) else {
        return;
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let mut landing = 0;
    for f in files {
        let Ok((rec, _)) = crate::operator::recording_from_mcap(&f) else {
            continue;
        };
        if !rec
            .setpoints
            .iter()
            .any(|s| s.phase == Phase::Landing as u8)
        {
            continue;
        }
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let out = dir.join("plots").join(&stem);
        match perch_mcap::plot_with(&f, &out, opts) {
            Ok(s) => {
                say(&format!(
                    "{}: {} figures in {}",
                    f.display(),
                    s.figures.len(),
                    out.display()
                ));
                if let Some(r) = reports.get_mut(landing) {
                    r["recording"] = Value::String(f.display().to_string());
                    r["plots"] = Value::String(out.display().to_string());
                }
            }
            Err(e) => say(&format!("cannot plot {}: {e}", f.display())),
        }
        landing += 1;
    }
}
