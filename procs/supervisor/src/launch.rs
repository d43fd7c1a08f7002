//! The launch file's `[[process]]` list and the whole file's validation.

use perch_common::{ConfigError, PipelineFile};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The top-level sections a launch file may have; anything else is an error.
pub const KNOWN_SECTIONS: &[&str] = &[
    "pipeline",
    "mocap",
    "natnet_sim",
    "guidance",
    "safety",
    "link",
    "arena",
    "recorder",
    "view",
    "bridge",
    "demo",
    "preflight",
    "process",
];

/// When a process that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never.
    Never,
    /// When it exited with a failure (non-zero status or a signal).
    OnFailure,
    /// Whenever it exited.
    #[default]
    Always,
}

/// One `[[process]]` entry.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// The process's name (`perch restart NAME`).
    pub name: String,
    /// The command line; `{config}` is replaced by the launch file's path. A bare program name is
    /// looked up beside the `perch` binary first, then on PATH.
    pub cmd: Vec<String>,
    /// The restart policy.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// The first restart back-off in ms (doubles after each quick failure, up to 5 s).
    #[serde(default = "default_backoff")]
    pub backoff_ms: u64,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Give up after this many failures in a row (a spawn that fails, or an exit within 10 s
    /// of the start); the process is then marked failed in `perch status` and left down until
    /// `perch restart` (0: never give up). Default 10.
    #[serde(default = "default_give_up")]
    pub give_up_after: u32,
}

fn default_backoff() -> u64 {
    200
}

fn default_give_up() -> u32 {
    10
}

/// A launch file, read and checked.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// The parsed file.
    pub file: PipelineFile,
    /// The namespace of this pipeline instance.
    pub namespace: String,
    /// The processes, in start order.
    pub processes: Vec<ProcessSpec>,
}

/// Reading a launch file failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The file could not be read or parsed.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Something in it is wrong.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
}

impl LaunchFile {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let file = PipelineFile::load(path)?;
        Self::from_file(file)
    }

    /// Checks a parsed file.
    pub fn from_file(file: PipelineFile) -> Result<Self, LaunchError> {
        let invalid = |what: String| LaunchError::Invalid {
            path: file.path.clone(),
            what,
        };
        for key in file.table.keys() {
            if !KNOWN_SECTIONS.contains(&key.as_str()) {
                return Err(invalid(format!(
                    "unknown section `{key}`: expected one of {}",
                    KNOWN_SECTIONS.join(", ")
                )));
            }
        }
        let namespace = file.namespace().map_err(invalid)?;
        #[derive(Deserialize)]
        struct Procs {
            #[serde(default)]
            process: Vec<ProcessSpec>,
        }
        let mut t = toml::Table::new();
        if let Some(p) = file.table.get("process") {
            t.insert("process".into(), p.clone());
        }
        let procs: Procs = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| {
                invalid(format!("in [[process]]: {}", e.message().trim()))
            })?;
        let mut seen = std::collections::BTreeSet::new();
        for p in &procs.process {
            if p.cmd.is_empty() {
                return Err(invalid(format!("process `{}` has an empty `cmd`", p.name)));
            }
            if p.name.is_empty() || p.name.len() > 24 {
                return Err(invalid(format!(
                    "process name `{}` must be 1-24 characters",
                    p.name
                )));
            }
            if !(1..=60_000).contains(&p.backoff_ms) {
                return Err(invalid(format!(
                    "process `{}`: backoff_ms {} is not in [1, 60000]",
                    p.name, p.backoff_ms
                )));
            }
            if !seen.insert(p.name.clone()) {
                return Err(invalid(format!("process `{}` is listed twice", p.name)));
            }
        }
        if procs.process.len() > perch_ipc::MAX_PROCESSES {
            return Err(invalid(format!(
                "at most {} processes",
                perch_ipc::MAX_PROCESSES
            )));
        }
        Ok(Self {
            file,
            namespace,
            processes: procs.process,
        })
    }

    /// A process by name.
    pub fn process(&self, name: &str) -> Option<&ProcessSpec> {
        self.processes.iter().find(|p| p.name == name)
    }
}

/// Expands `{config}` and resolves the program of a command line.
pub fn resolve_command(cmd: &[String], config: &Path) -> Vec<String> {
    let cfg = config.to_string_lossy();
    let mut out: Vec<String> = cmd.iter().map(|a| a.replace("{config}", &cfg)).collect();
    if let Some(prog) = out.first_mut() {
        if !prog.contains('/') {
            if let Some(dir) = std::env::current_exe()
                .ok()
                .and_then(|p| p.parent().map(Path::to_path_buf))
            {
                let candidate = dir.join(&*prog);
                if candidate.is_file() {
                    *prog = candidate.to_string_lossy().into_owned();
                }
            }
        }
    }
    out
}

/// Free UDP ports on 127.0.0.1 (bound, then released), for isolated pipeline instances.
pub fn free_udp_ports(n: usize) -> std::io::Result<Vec<u16>> {
    let socks: Vec<std::net::UdpSocket> = (0..n)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0"))
        .collect::<Result<_, _>>()?;
    socks
        .iter()
        .map(|s| s.local_addr().map(|a| a.port()))
        .collect()
}

/// The ports an isolated copy of a launch file uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IsolatedPorts {
    /// Where mocap listens for NatNet frames (the sender's destination).
    pub natnet: u16,
    /// Where each vehicle's MAVLink is sent (index as `[[link.vehicle]]`).
    pub vehicles: Vec<u16>,
    /// The NatNet command port (the arena's `natnet_command`, `[mocap] server`'s and
    /// `[preflight] natnet_server`'s port when they are set).
    pub natnet_command: u16,
    /// The port the NatNet senders' frames leave from (`[arena] natnet_data_port`,
    /// `[natnet_sim] data_port`, `[mocap] server_data_port`).
    pub natnet_data_source: u16,
    /// The live view's TCP port on 127.0.0.1 (`[view] bind`).
    pub view: u16,
}

/// A free TCP port on 127.0.0.1 (bound, then released).
pub fn free_tcp_port() -> std::io::Result<u16> {
    std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()
        .map(|a| a.port())
}

/// Rewrites a launch file so that it runs beside any other instance: its own namespace and its
/// own UDP ports (fresh free ones). Returns the new table and the ports.
pub fn isolate(
    table: &toml::Table,
    namespace: &str,
) -> std::io::Result<(toml::Table, IsolatedPorts)> {
    let mut t = table.clone();
    let n_vehicles = t
        .get("link")
        .and_then(|l| l.get("vehicle"))
        .and_then(|v| v.as_array())
        .map_or(0, |a| a.len());
    let ports = free_udp_ports(3 + n_vehicles)?;
    let natnet = ports[0];
    let view = free_tcp_port()?;
    let command = ports[n_vehicles + 1];
    let data_source = ports[n_vehicles + 2];
    let set = |t: &mut toml::Table, sec: &str, key: &str, v: toml::Value| {
        if let Some(toml::Value::Table(s)) = t.get_mut(sec) {
            s.insert(key.into(), v);
        }
    };
    t.entry("pipeline")
        .or_insert_with(|| toml::Value::Table(Default::default()));
    set(&mut t, "pipeline", "namespace", namespace.into());
    t.entry("view")
        .or_insert_with(|| toml::Value::Table(Default::default()));
    set(&mut t, "view", "bind", format!("127.0.0.1:{view}").into());
    // the bridge's Zenoh endpoint, when it has a section
    if t.contains_key("bridge") {
        let bridge = free_tcp_port()?;
        set(
            &mut t,
            "bridge",
            "listen",
            toml::Value::Array(vec![format!("tcp/127.0.0.1:{bridge}").into()]),
        );
    }
    set(
        &mut t,
        "mocap",
        "listen",
        format!("127.0.0.1:{natnet}").into(),
    );
    set(&mut t, "mocap", "multicast_group", "".into());
    set(
        &mut t,
        "natnet_sim",
        "dest",
        format!("127.0.0.1:{natnet}").into(),
    );
    set(
        &mut t,
        "arena",
        "natnet_dest",
        format!("127.0.0.1:{natnet}").into(),
    );
    // the port the NatNet senders' frames leave from, the only one mocap believes
    if t.contains_key("arena") {
        set(
            &mut t,
            "arena",
            "natnet_data_port",
            i64::from(data_source).into(),
        );
    }
    set(
        &mut t,
        "natnet_sim",
        "data_port",
        i64::from(data_source).into(),
    );
    set(
        &mut t,
        "mocap",
        "server_data_port",
        i64::from(data_source).into(),
    );
    // the NatNet command port (the arena's server, mocap's and preflight's clients), when used
    let command_addr = format!("127.0.0.1:{command}");
    let has = |t: &toml::Table, sec: &str, key: &str| {
        t.get(sec)
            .and_then(|s| s.get(key))
            .and_then(|v| v.as_str())
            .is_some_and(|v| !v.trim().is_empty())
    };
    if has(&t, "arena", "natnet_command") {
        set(
            &mut t,
            "arena",
            "natnet_command",
            command_addr.clone().into(),
        );
    }
    if has(&t, "mocap", "server") {
        set(&mut t, "mocap", "server", "127.0.0.1".into());
        set(&mut t, "mocap", "command_port", i64::from(command).into());
    }
    if has(&t, "preflight", "natnet_server") {
        set(&mut t, "preflight", "natnet_server", command_addr.into());
    }
    // the link's vehicles and the arena's PX4s, matched by name
    let mut by_name = std::collections::BTreeMap::new();
    if let Some(toml::Value::Array(vs)) = t.get_mut("link").and_then(|l| l.get_mut("vehicle")) {
        for (v, port) in vs.iter_mut().zip(&ports[1..=n_vehicles]) {
            if let toml::Value::Table(v) = v {
                v.insert("url".into(), format!("udpout:127.0.0.1:{port}").into());
                if let Some(n) = v.get("name").and_then(|n| n.as_str()) {
                    by_name.insert(n.to_string(), *port);
                }
            }
        }
    }
    if let Some(toml::Value::Array(vs)) = t.get_mut("arena").and_then(|l| l.get_mut("vehicle")) {
        for v in vs.iter_mut() {
            if let toml::Value::Table(v) = v {
                let port = v
                    .get("name")
                    .and_then(|n| n.as_str())
                    .and_then(|n| by_name.get(n))
                    .copied();
                if let Some(port) = port {
                    v.insert("listen".into(), format!("127.0.0.1:{port}").into());
                }
            }
        }
    }
    Ok((
        t,
        IsolatedPorts {
            natnet,
            vehicles: ports[1..=n_vehicles].to_vec(),
            natnet_command: command,
            natnet_data_source: data_source,
            view,
        },
    ))
}

/// Writing an isolated copy of a launch file failed.
#[derive(Debug, thiserror::Error)]
pub enum IsolateError {
    /// The launch file could not be read or parsed.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Free ports for the copy could not be found.
    #[error("cannot find free ports for an isolated pipeline: {0}")]
    Ports(std::io::Error),
    /// The directory of the copy.
    #[error("cannot create {}: {cause}", dir.display())]
    Dir {
        /// The directory.
        dir: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// The copy's text.
    #[error("{}: cannot write the isolated copy as TOML: {cause}", path.display())]
    Serialize {
        /// The launch file copied.
        path: PathBuf,
        /// toml's reason.
        cause: toml::ser::Error,
    },
    /// Writing the copy.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        /// The copy.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
}

/// Writes an isolated copy of the launch file at `src` into `dir` and returns its path and ports.
/// Relative paths in the file (e.g. `replay_file`) keep working because `dir`'s copy gets
/// them made absolute against `src`'s directory.
pub fn write_isolated(
    src: &Path,
    dir: &Path,
    namespace: &str,
) -> Result<(PathBuf, IsolatedPorts), IsolateError> {
    let file = PipelineFile::load(src)?;
    let (mut t, ports) = isolate(&file.table, namespace).map_err(IsolateError::Ports)?;
    let base = src.parent().map(Path::to_path_buf).unwrap_or_default();
    let base = std::fs::canonicalize(&base).unwrap_or(base);
    if let Some(toml::Value::Table(m)) = t.get_mut("mocap") {
        if let Some(toml::Value::String(f)) = m.get_mut("replay_file") {
            if Path::new(f.as_str()).is_relative() {
                *f = base.join(&*f).to_string_lossy().into_owned();
            }
        }
    }
    std::fs::create_dir_all(dir).map_err(|cause| IsolateError::Dir {
        dir: dir.to_path_buf(),
        cause,
    })?;
    let path = dir.join(format!("pipeline-{namespace}.toml"));
    let text = toml::to_string(&t).map_err(|cause| IsolateError::Serialize {
        path: src.to_path_buf(),
        cause,
    })?;
    std::fs::write(&path, text).map_err(|cause| IsolateError::Write {
        path: path.clone(),
        cause,
    })?;
    Ok((path, ports))
}
