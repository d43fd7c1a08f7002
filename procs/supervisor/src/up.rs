//! `perch up`: start the processes of the launch file, reap and restart them by policy, take
//! control requests from other shells, and stop everything in reverse order on Ctrl-C, SIGTERM
//! or `perch down`.

use crate::launch::{resolve_command, LaunchFile, ProcessSpec, RestartPolicy};
use perch_common::{now_ns, PerchNode, Shutdown};
use perch_ipc::{
    ControlOp, Name, ProcessEntry, SupervisorControl, SupervisorStatus, Topic, MAX_PROCESSES,
};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus};
use std::time::Duration;

/// How long a stopped process gets after SIGTERM before SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(3);
/// How long a process must run for its back-off to reset.
const BACKOFF_RESET: Duration = Duration::from_secs(10);
/// How long a perch binary may take to check its config section before `perch up` starts.
const CHECK_WAIT: Duration = Duration::from_secs(5);
/// The largest restart back-off.
const BACKOFF_MAX_MS: u64 = 5_000;

#[derive(Debug)]
struct Proc {
    spec: ProcessSpec,
    /// The command line in use (the configured one, or a swapped one).
    argv: Vec<String>,
    child: Option<Child>,
    started_ns: u64,
    restarts: u32,
    last_exit: i32,
    backoff_ms: u64,
    restart_at_ns: Option<u64>,
    /// Failures in a row (spawn failed, or exited within BACKOFF_RESET of its start).
    failures: u32,
    /// Given up on (`give_up_after` failures in a row).
    failed: bool,
}

/// Starting `perch up` failed.
#[derive(Debug, thiserror::Error)]
pub enum UpError {
    /// The iceoryx2 node could not be created.
    #[error("{0}")]
    Node(#[from] perch_common::NodeError),
    /// A service could not be opened.
    #[error("{0}")]
    Open(#[from] perch_ipc::OpenError),
    /// Another `perch up` runs this namespace.
    #[error(transparent)]
    Lock(#[from] perch_common::LockError),
    /// A process's section of the launch file is wrong (checked before anything starts).
    #[error("process `{process}`: its config does not load, nothing was started:\n{why}")]
    Config {
        /// The process.
        process: String,
        /// Its own error (its stderr), or why it could not be checked.
        why: String,
    },
}

/// Runs every perch binary of the launch file (`perch-*`) with [`perch_common::CHECK_CONFIG_ENV`]
/// so that it loads and checks its section and exits: the first that fails stops `perch up`
/// before anything starts. Other commands are not run.
fn check_sections(launch: &LaunchFile) -> Result<(), UpError> {
    for p in &launch.processes {
        let argv = resolve_command(&p.cmd, &launch.file.path);
        let is_perch = std::path::Path::new(&argv[0])
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with("perch-"));
        if !is_perch || !std::path::Path::new(&argv[0]).exists() {
            continue; // a missing binary is the back-off's and give-up's to report
        }
        let why = |e: String| UpError::Config {
            process: p.name.clone(),
            why: e,
        };
        let mut child = Command::new(&argv[0])
            .args(&argv[1..])
            .envs(&p.env)
            .env(perch_ipc::NAMESPACE_ENV, &launch.namespace)
            .env(perch_common::CHECK_CONFIG_ENV, "1")
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| why(format!("cannot run `{}` to check it: {e}", argv[0])))?;
        // a binary that does not know the check runs for real: it gets CHECK_WAIT, then it is
        // killed and named
        let until = now_ns() + CHECK_WAIT.as_nanos() as u64;
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if now_ns() < until => std::thread::sleep(Duration::from_millis(5)),
                Ok(None) | Err(_) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(why(format!(
                        "`{}` did not exit within {CHECK_WAIT:?} of a config check ({}=1): is it a perch binary of this build?",
                        argv[0],
                        perch_common::CHECK_CONFIG_ENV
                    )));
                }
            }
        };
        if !status.success() {
            let mut err = String::new();
            if let Some(mut e) = child.stderr.take() {
                use std::io::Read;
                let _ = e.read_to_string(&mut err);
            }
            return Err(why(err.trim().to_string()));
        }
    }
    Ok(())
}

fn exit_code(s: ExitStatus) -> i32 {
    s.code().unwrap_or_else(|| 128 + s.signal().unwrap_or(0))
}

impl Proc {
    fn spawn(&mut self, launch: &LaunchFile) {
        let argv = resolve_command(&self.argv, &launch.file.path);
        let mut cmd = Command::new(&argv[0]);
        cmd.args(&argv[1..])
            .envs(&self.spec.env)
            .env(perch_ipc::NAMESPACE_ENV, &launch.namespace)
            // its own process group: a terminal's Ctrl-C reaches the supervisor only, which then
            // stops the processes in reverse order
            .process_group(0);
        // if the supervisor dies (even by SIGKILL) its processes get SIGTERM: no orphaned
        // pipeline keeps running unsupervised (PX4's offboard-loss failsafe then takes over)
        // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        match cmd.spawn() {
            Ok(child) => {
                tracing::info!(process = %self.spec.name, pid = child.id(), "started: {}", argv.join(" "));
                self.child = Some(child);
                self.started_ns = now_ns();
                self.restart_at_ns = None;
            }
            Err(e) => {
                tracing::error!(process = %self.spec.name, "cannot start `{}`: {e}", argv[0]);
                self.last_exit = 127;
                // a spawn that fails never ran: its back-off grows as a quick exit's does
                self.started_ns = now_ns();
                self.schedule_restart(false);
            }
        }
    }

    fn schedule_restart(&mut self, success: bool) {
        let wanted = match self.spec.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !success,
            RestartPolicy::Always => true,
        };
        if !wanted {
            self.restart_at_ns = None;
            return;
        }
        let ran = now_ns().saturating_sub(self.started_ns);
        if ran > BACKOFF_RESET.as_nanos() as u64 {
            self.backoff_ms = self.spec.backoff_ms;
            self.failures = 0;
        }
        if !success || ran <= BACKOFF_RESET.as_nanos() as u64 {
            self.failures = self.failures.saturating_add(1);
        }
        let limit = self.spec.give_up_after;
        if limit > 0 && self.failures >= limit {
            self.restart_at_ns = None;
            self.failed = true;
            tracing::error!(
                process = %self.spec.name,
                "{} failures in a row (give_up_after = {limit}): given up, marked failed; `perch restart {}` tries again",
                self.failures,
                self.spec.name
            );
            return;
        }
        self.restart_at_ns = Some(now_ns() + self.backoff_ms.saturating_mul(1_000_000));
        tracing::warn!(process = %self.spec.name, "restarting in {} ms", self.backoff_ms);
        self.backoff_ms = (self.backoff_ms * 2).min(BACKOFF_MAX_MS);
    }

    /// Reaps the child if it exited; returns true when something changed.
    fn reap(&mut self) -> bool {
        let Some(child) = self.child.as_mut() else {
            return false;
        };
        match child.try_wait() {
            Ok(Some(status)) => {
                self.last_exit = exit_code(status);
                tracing::warn!(process = %self.spec.name, pid = child.id(), "exited: {status}");
                self.child = None;
                self.schedule_restart(status.success());
                true
            }
            Ok(None) => false,
            Err(e) => {
                tracing::error!(process = %self.spec.name, "cannot wait for the process: {e}");
                false
            }
        }
    }

    /// SIGTERM, then SIGKILL after the grace period; always reaps.
    fn stop(&mut self) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        let pid = child.id() as libc::pid_t;
        // SAFETY: kill(2) with a pid we own (our child, not yet reaped, so the pid is not reused).
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let until = now_ns() + STOP_GRACE.as_nanos() as u64;
        loop {
            match child.try_wait() {
                Ok(Some(s)) => {
                    self.last_exit = exit_code(s);
                    tracing::info!(process = %self.spec.name, pid, "stopped: {s}");
                    return;
                }
                Ok(None) if now_ns() < until => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    tracing::warn!(process = %self.spec.name, pid, "did not stop within {STOP_GRACE:?}: SIGKILL");
                    let _ = child.kill();
                    if let Ok(s) = child.wait() {
                        self.last_exit = exit_code(s);
                    }
                    return;
                }
            }
        }
    }

    fn entry(&self) -> ProcessEntry {
        ProcessEntry {
            name: Name::new(&self.spec.name),
            started_ns: self.started_ns,
            pid: self.child.as_ref().map_or(0, |c| c.id()),
            restarts: self.restarts,
            last_exit: self.last_exit,
            running: self.child.is_some() as u8,
            failed: u8::from(self.failed),
            _pad: [0; 2],
        }
    }
}

/// Runs the pipeline in the foreground until Ctrl-C, SIGTERM or `perch down`; returns the exit
/// status for the shell (0 on an orderly stop).
pub fn run(launch: LaunchFile, shutdown: &Shutdown) -> Result<i32, UpError> {
    // one pipeline per namespace: a second `perch up` is refused before it starts anything
    let _lock = perch_common::RoleLock::acquire(&launch.namespace, "up")?;
    check_sections(&launch)?;
    let node = PerchNode::new("supervisor", &launch.namespace)?;
    let mut status_out = node.outlet::<SupervisorStatus>(Topic::SupervisorStatus)?;
    let control_in = node.inlet_buffered::<SupervisorControl>(Topic::SupervisorControl, 16)?;
    let mut procs: Vec<Proc> = launch
        .processes
        .iter()
        .map(|s| Proc {
            spec: s.clone(),
            argv: s.cmd.clone(),
            child: None,
            started_ns: 0,
            restarts: 0,
            last_exit: -1,
            backoff_ms: s.backoff_ms,
            restart_at_ns: None,
            failures: 0,
            failed: false,
        })
        .collect();
    println!(
        "perch up: {} processes from {} in namespace `{}` (Ctrl-C to stop)",
        procs.len(),
        launch.file.path.display(),
        launch.namespace
    );
    for p in procs.iter_mut() {
        p.spawn(&launch);
    }
    let mut last_control = (0u64, 0u32);
    let mut next_status = 0u64;
    let mut next_line = now_ns() + 1_000_000_000;
    let mut stop_requested = false;
    while !shutdown.requested() && !stop_requested {
        let mut changed = false;
        for p in procs.iter_mut() {
            changed |= p.reap();
            if let Some(at) = p.restart_at_ns {
                if now_ns() >= at {
                    p.restarts += 1;
                    p.spawn(&launch);
                    changed = true;
                }
            }
        }
        while let Some(req) = control_in.next() {
            let result = handle_control(&req, &mut procs, &launch, &mut stop_requested);
            last_control = (req.id, result);
            changed = true;
        }
        let now = now_ns();
        if changed || now >= next_status {
            publish_status(&mut status_out, &procs, last_control);
            next_status = now + 1_000_000_000;
        }
        if now >= next_line {
            next_line += 1_000_000_000;
            let line: Vec<String> = procs
                .iter()
                .map(|p| match &p.child {
                    Some(c) => format!("{}:{}{}", p.spec.name, c.id(), restarts_suffix(p.restarts)),
                    None => format!("{}:down{}", p.spec.name, restarts_suffix(p.restarts)),
                })
                .collect();
            println!("[perch up] {}", line.join(" "));
        }
        control_in.wait_event(Duration::from_millis(20));
    }
    println!(
        "perch up: stopping {} processes in reverse order",
        procs.len()
    );
    for p in procs.iter_mut().rev() {
        p.restart_at_ns = None;
        p.stop();
    }
    publish_status(&mut status_out, &procs, last_control);
    println!("perch up: stopped");
    Ok(0)
}

fn restarts_suffix(n: u32) -> String {
    if n > 0 {
        format!("(r{n})")
    } else {
        String::new()
    }
}

fn handle_control(
    req: &SupervisorControl,
    procs: &mut [Proc],
    launch: &LaunchFile,
    stop: &mut bool,
) -> u32 {
    let Ok(op) = ControlOp::try_from(req.op) else {
        tracing::warn!("control request {} has a bad op {}", req.id, req.op);
        return 2;
    };
    if op == ControlOp::Down {
        tracing::info!("control: down");
        *stop = true;
        return 0;
    }
    let name = req.process.as_str();
    let Some(p) = procs.iter_mut().find(|p| p.spec.name == name) else {
        tracing::warn!("control: {op} of unknown process `{name}`");
        return 1;
    };
    let args = req.args();
    if op == ControlOp::Swap && !args.is_empty() {
        p.argv = args;
    } else if op == ControlOp::Swap {
        p.argv = p.spec.cmd.clone();
    }
    tracing::info!(process = name, "control: {op} -> {}", p.argv.join(" "));
    p.stop();
    p.restarts += 1;
    p.backoff_ms = p.spec.backoff_ms;
    p.failures = 0;
    p.failed = false;
    p.spawn(launch);
    0
}

fn publish_status(
    out: &mut perch_common::Outlet<SupervisorStatus>,
    procs: &[Proc],
    last: (u64, u32),
) {
    let mut s = SupervisorStatus {
        last_control_id: last.0,
        last_control_result: last.1,
        n_processes: procs.len().min(MAX_PROCESSES) as u32,
        pid: std::process::id(),
        ..Default::default()
    };
    for (slot, p) in s.processes.iter_mut().zip(procs) {
        *slot = p.entry();
    }
    if let Err(e) = out.publish(|seq, now| {
        let mut m = s;
        m.seq = seq;
        m.publish_ns = now;
        m
    }) {
        tracing::warn!("{e}");
    }
}
