//! The `[mocap]` and `[natnet_sim]` sections of the launch file, checked: every error names
//! the file, the section and the key.

use crate::pace::Pace;
use perch_common::{ConfigError, PipelineFile, RtConfig};
use perch_natnet::{
    BodyRef, NatNetVersion, UnknownUpAxis, UnsupportedVersion, UpAxis, NATNET_COMMAND_PORT,
    NATNET_DATA_PORT,
};
use serde::Deserialize;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};

/// A section of the launch file is wrong.
#[derive(Debug, thiserror::Error)]
pub enum SectionError {
    /// The file or the section's shape (unknown or missing keys, wrong types).
    #[error(transparent)]
    File(#[from] ConfigError),
    /// A key has a value that is not allowed.
    #[error("{path}: in [{section}]: key `{key}`: {reason}")]
    Key {
        /// The file.
        path: PathBuf,
        /// The section.
        section: &'static str,
        /// The key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn key_err<'a>(
    file: &'a PipelineFile,
    section: &'static str,
    key: &'static str,
) -> impl Fn(String) -> SectionError + 'a {
    move |reason| SectionError::Key {
        path: file.path.clone(),
        section,
        key,
        reason,
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMocap {
    source: String,
    #[serde(default = "default_version")]
    natnet_version: String,
    #[serde(default = "default_up")]
    up_axis: String,
    #[serde(default = "default_listen")]
    listen: String,
    #[serde(default)]
    multicast_group: String,
    #[serde(default = "default_iface")]
    multicast_interface: String,
    #[serde(default)]
    clock_hz: u64,
    #[serde(default)]
    target_body_id: Option<i32>,
    #[serde(default)]
    follower_body_id: Option<i32>,
    #[serde(default)]
    target_body_name: String,
    #[serde(default)]
    follower_body_name: String,
    #[serde(default)]
    server: String,
    #[serde(default = "default_command_port")]
    command_port: u16,
    #[serde(default = "default_true")]
    command: bool,
    #[serde(default = "default_data_port")]
    server_data_port: u16,
    #[serde(default = "default_keepalive")]
    keepalive_ms: u64,
    #[serde(default = "default_echo")]
    echo_period_ms: u64,
    #[serde(default = "default_time_source")]
    time_source: String,
    #[serde(default)]
    replay_file: String,
    #[serde(default = "default_pace")]
    replay_pace: String,
    #[serde(default)]
    replay_loop: bool,
    #[serde(default = "default_linger")]
    replay_end_linger_ms: u64,
    #[serde(default)]
    rt: RtConfig,
}

fn default_version() -> String {
    "3.0".into()
}
fn default_up() -> String {
    "y".into()
}
fn default_listen() -> String {
    "0.0.0.0:1511".into()
}
fn default_iface() -> String {
    "0.0.0.0".into()
}
fn default_linger() -> u64 {
    1000
}
fn default_pace() -> String {
    "recorded".into()
}
fn default_command_port() -> u16 {
    NATNET_COMMAND_PORT
}
fn default_true() -> bool {
    true
}
fn default_data_port() -> u16 {
    NATNET_DATA_PORT
}
fn default_keepalive() -> u64 {
    1000
}
fn default_echo() -> u64 {
    1000
}
fn default_time_source() -> String {
    "echo".into()
}

/// How capture times are found when both ways are possible.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeChoice {
    /// Mid-exposure ticks + the echo clock offset once one is known; the latency method
    /// before that, without a command channel, or when the offset gives an implausible time.
    Echo,
    /// Always receive time - reported latency (no echo requests are sent).
    Latency,
}

/// The command channel to Motive (live source with `server` set).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommandConfig {
    /// Motive's command address (`server`:`command_port`).
    pub server: SocketAddr,
    /// KEEPALIVE period, ms.
    pub keepalive_ms: u64,
    /// ECHOREQUEST period, ms (0 = none).
    pub echo_period_ms: u64,
}

/// The only sender a live source believes: the Motive server (`server`). Frames are taken
/// only from `server`:`data_port` (Motive sends them from its data port, 1511, unicast and
/// multicast alike) and, on the command socket, from `server`:`command_port` too; every other
/// datagram is foreign (counted, logged rate-limited, dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerPin {
    /// Motive's address (`server`).
    pub ip: std::net::IpAddr,
    /// The port Motive's frames come from (`server_data_port`, default 1511).
    pub data_port: u16,
}

impl ServerPin {
    /// Where Motive's frames come from.
    pub fn data_addr(&self) -> SocketAddr {
        SocketAddr::new(self.ip, self.data_port)
    }
}

/// Where the frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceConfig {
    /// UDP on `listen`, joined to `multicast` = (group, interface) when set, and/or the
    /// command channel to `command.server` (unicast frames arrive on its socket); frames only
    /// from `server`.
    Live {
        /// The Motive server, the only sender believed.
        server: ServerPin,
        /// The address to bind (`None`: `listen = ""`, frames only on the command socket).
        listen: Option<SocketAddr>,
        /// Multicast group and interface address.
        multicast: Option<(Ipv4Addr, Ipv4Addr)>,
        /// The command channel (`server = ""`: none, just listen).
        command: Option<CommandConfig>,
    },
    /// The `mocap/frame` channel of a perch recording (MCAP from perch-recorder): frames
    /// already mapped, so the NatNet version and body keys do not apply.
    Recording {
        /// The file (resolved against the config file's directory).
        file: PathBuf,
        /// The pace.
        pace: Pace,
        /// Start again at the end.
        looping: bool,
    },
    /// A pcap/pcapng capture.
    Replay {
        /// The file (resolved against the config file's directory).
        file: PathBuf,
        /// The pace.
        pace: Pace,
        /// Start again at the end.
        looping: bool,
    },
}

/// The checked `[mocap]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapConfig {
    /// Live or replay.
    pub source: SourceConfig,
    /// The NatNet version of the frames; `None` = "auto" (SERVERINFO's).
    pub natnet_version: Option<NatNetVersion>,
    /// Motive's up axis.
    pub up_axis: UpAxis,
    /// Motive's clock, Hz (0: unknown); a 3.0+ SERVERINFO's wins.
    pub clock_hz: u64,
    /// The target's rigid body.
    pub target: BodyRef,
    /// The follower's rigid body.
    pub follower: BodyRef,
    /// How capture times are found.
    pub time_source: TimeChoice,
    /// How long a replay that has ended (not looping) keeps its ports open before mocap
    /// exits, ms (`replay_end_linger_ms`, default 1000). iceoryx2 hands a publisher's samples
    /// only to subscribers that connected while it lived: a fast replay is over in a few ms,
    /// and a subscriber that had not yet run its connection update (it does so on its next
    /// receive) would otherwise get none of it.
    pub end_linger_ms: u64,
    /// Real-time settings.
    pub rt: RtConfig,
}

impl MocapConfig {
    /// Reads `[mocap]` from the launch file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SectionError> {
        Self::from_file(&PipelineFile::load(path)?)
    }

    /// Reads `[mocap]` from a parsed launch file.
    pub fn from_file(file: &PipelineFile) -> Result<Self, SectionError> {
        const S: &str = "mocap";
        let raw: RawMocap = file.section(S)?;
        let natnet_version = if raw.natnet_version.trim() == "auto" {
            None
        } else {
            Some(
                raw.natnet_version
                    .parse()
                    .map_err(|e: UnsupportedVersion| {
                        key_err(file, S, "natnet_version")(format!("{e}, or \"auto\""))
                    })?,
            )
        };
        let up_axis = raw
            .up_axis
            .parse()
            .map_err(|e: UnknownUpAxis| key_err(file, S, "up_axis")(e.to_string()))?;
        let body =
            |id: Option<i32>, name: &str, who: &str, id_key, name_key| match (id, name.trim()) {
                (Some(id), "") => Ok(BodyRef::Id(id)),
                (None, n) if !n.is_empty() => Ok(BodyRef::Name(n.to_string())),
                (Some(_), _) => Err(key_err(file, S, name_key)(format!(
                    "the {who} is given both by id and by name: give one"
                ))),
                (None, _) => Err(key_err(file, S, id_key)(format!(
                    "the {who}'s rigid body is missing: give `{id_key}` or `{name_key}`"
                ))),
            };
        let target = body(
            raw.target_body_id,
            &raw.target_body_name,
            "target",
            "target_body_id",
            "target_body_name",
        )?;
        let follower = body(
            raw.follower_body_id,
            &raw.follower_body_name,
            "follower",
            "follower_body_id",
            "follower_body_name",
        )?;
        if target == follower {
            return Err(key_err(file, S, "follower_body_id")(format!(
                "the target and the follower are both rigid body {target:?}"
            )));
        }
        let time_source = match raw.time_source.as_str() {
            "echo" => TimeChoice::Echo,
            "latency" => TimeChoice::Latency,
            other => {
                return Err(key_err(file, S, "time_source")(format!(
                    "unknown time source `{other}`: expected `echo` or `latency`"
                )))
            }
        };
        let by_name = matches!(target, BodyRef::Name(_)) || matches!(follower, BodyRef::Name(_));
        let source = match raw.source.as_str() {
            "live" => {
                if raw.server.trim().is_empty() {
                    return Err(key_err(file, S, "server")(
                        "empty: a live source takes frames only from the Motive server; give its IP address (and `server_data_port`, the port its frames come from, 1511 by default; `command = false` to only listen)".into(),
                    ));
                }
                let ip: std::net::IpAddr = raw.server.trim().parse().map_err(|e| {
                    key_err(file, S, "server")(format!(
                        "`{}` is not an IP address ({e}); the ports are `command_port` and `server_data_port`",
                        raw.server
                    ))
                })?;
                if raw.server_data_port == 0 {
                    return Err(key_err(file, S, "server_data_port")(
                        "must be > 0: the port Motive's frames come from (1511)".into(),
                    ));
                }
                let pin = ServerPin {
                    ip,
                    data_port: raw.server_data_port,
                };
                let command = if !raw.command {
                    None
                } else {
                    if raw.command_port == 0 {
                        return Err(key_err(file, S, "command_port")("must be > 0".into()));
                    }
                    if !(1..=60_000).contains(&raw.keepalive_ms) {
                        return Err(key_err(file, S, "keepalive_ms")(format!(
                            "{} is not in [1, 60000]",
                            raw.keepalive_ms
                        )));
                    }
                    if raw.echo_period_ms > 60_000 {
                        return Err(key_err(file, S, "echo_period_ms")(format!(
                            "{} is not in [0, 60000]",
                            raw.echo_period_ms
                        )));
                    }
                    Some(CommandConfig {
                        server: SocketAddr::new(ip, raw.command_port),
                        keepalive_ms: raw.keepalive_ms,
                        echo_period_ms: if time_source == TimeChoice::Echo {
                            raw.echo_period_ms
                        } else {
                            0
                        },
                    })
                };
                if command.is_none() {
                    if natnet_version.is_none() {
                        return Err(key_err(file, S, "natnet_version")(
                            "\"auto\" takes the version from SERVERINFO: it needs the command channel (`command = true`)".into(),
                        ));
                    }
                    if by_name {
                        return Err(key_err(file, S, "command")(
                            "rigid bodies given by name need MODELDEF: turn the command channel on (`command = true`) or give the ids".into(),
                        ));
                    }
                }
                let listen: Option<SocketAddr> = if raw.listen.trim().is_empty() {
                    if command.is_none() {
                        return Err(key_err(file, S, "listen")(
                            "empty: with no command channel (`command = false`) frames can only arrive on `listen`".into(),
                        ));
                    }
                    None
                } else {
                    Some(raw.listen.parse().map_err(|e| {
                        key_err(file, S, "listen")(format!(
                            "`{}` is not an address:port ({e})",
                            raw.listen
                        ))
                    })?)
                };
                let multicast = if raw.multicast_group.trim().is_empty() {
                    None
                } else {
                    let group: Ipv4Addr = raw.multicast_group.parse().map_err(|e| {
                        key_err(file, S, "multicast_group")(format!(
                            "`{}` is not an IPv4 address ({e})",
                            raw.multicast_group
                        ))
                    })?;
                    if !group.is_multicast() {
                        return Err(key_err(file, S, "multicast_group")(format!(
                            "{group} is not a multicast address (224.0.0.0/4)"
                        )));
                    }
                    let iface: Ipv4Addr = raw.multicast_interface.parse().map_err(|e| {
                        key_err(file, S, "multicast_interface")(format!(
                            "`{}` is not an IPv4 address ({e})",
                            raw.multicast_interface
                        ))
                    })?;
                    if !listen.is_some_and(|l| l.is_ipv4()) {
                        return Err(key_err(file, S, "listen")(
                            "an IPv4 address is needed to join an IPv4 multicast group".into(),
                        ));
                    }
                    Some((group, iface))
                };
                SourceConfig::Live {
                    server: pin,
                    listen,
                    multicast,
                    command,
                }
            }
            "replay" => {
                if natnet_version.is_none() || by_name {
                    return Err(key_err(
                        file,
                        S,
                        if by_name {
                            "target_body_name"
                        } else {
                            "natnet_version"
                        },
                    )(
                        "a replay has no command channel: give the NatNet version and the body ids"
                            .into(),
                    ));
                }
                if raw.replay_file.trim().is_empty() {
                    return Err(key_err(file, S, "replay_file")(
                        "source is \"replay\" but no capture file is given".into(),
                    ));
                }
                let pace = raw
                    .replay_pace
                    .parse()
                    .map_err(key_err(file, S, "replay_pace"))?;
                SourceConfig::Replay {
                    file: resolve(&file.path, &raw.replay_file),
                    pace,
                    looping: raw.replay_loop,
                }
            }
            "recording" => {
                if raw.replay_file.trim().is_empty() {
                    return Err(key_err(file, S, "replay_file")(
                        "source is \"recording\" but no recording (.mcap) is given".into(),
                    ));
                }
                SourceConfig::Recording {
                    file: resolve(&file.path, &raw.replay_file),
                    pace: raw
                        .replay_pace
                        .parse()
                        .map_err(key_err(file, S, "replay_pace"))?,
                    looping: raw.replay_loop,
                }
            }
            other => {
                return Err(key_err(file, S, "source")(format!(
                    "unknown source `{other}`: expected `live`, `replay` or `recording`"
                )))
            }
        };
        Ok(Self {
            source,
            natnet_version,
            up_axis,
            clock_hz: raw.clock_hz,
            target,
            follower,
            time_source,
            end_linger_ms: if raw.replay_end_linger_ms <= 60_000 {
                raw.replay_end_linger_ms
            } else {
                return Err(key_err(file, S, "replay_end_linger_ms")(format!(
                    "{} is not in [0, 60000]",
                    raw.replay_end_linger_ms
                )));
            },
            rt: raw.rt,
        })
    }
}

/// `p` as given when absolute, else relative to the directory of the config file.
pub fn resolve(config_path: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        return p.to_path_buf();
    }
    match config_path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(p),
        _ => p.to_path_buf(),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSim {
    dest: String,
    #[serde(default = "default_rate")]
    rate_hz: f64,
    #[serde(default = "default_clock")]
    clock_hz: u64,
    #[serde(default = "default_target_id")]
    target_body_id: i32,
    #[serde(default = "default_follower_id")]
    follower_body_id: i32,
    #[serde(default = "default_target_ned")]
    target_ned: [f64; 3],
    #[serde(default)]
    sway_m: f64,
    #[serde(default = "default_period")]
    sway_period_s: f64,
    #[serde(default = "default_above")]
    follower_above_m: f64,
    #[serde(default)]
    follower_drift_m: f64,
    #[serde(default)]
    command_listen: String,
    #[serde(default)]
    data_port: u16,
    #[serde(default = "default_target_name")]
    target_body_name: String,
    #[serde(default = "default_follower_name")]
    follower_body_name: String,
    #[serde(default)]
    rt: RtConfig,
}

fn default_target_name() -> String {
    "target".into()
}
fn default_follower_name() -> String {
    "follower".into()
}

fn default_rate() -> f64 {
    100.0
}
fn default_clock() -> u64 {
    10_000_000
}
fn default_target_id() -> i32 {
    1
}
fn default_follower_id() -> i32 {
    2
}
fn default_target_ned() -> [f64; 3] {
    [0.0, 0.0, -1.5]
}
fn default_period() -> f64 {
    4.0
}
fn default_above() -> f64 {
    1.5
}

/// The checked `[natnet_sim]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Where to send.
    pub dest: SocketAddr,
    /// Frames per second.
    pub rate_hz: f64,
    /// The simulated Motive clock, Hz.
    pub clock_hz: u64,
    /// The target's rigid-body id.
    pub target_body_id: i32,
    /// The follower's rigid-body id.
    pub follower_body_id: i32,
    /// The target's mean position, NED metres.
    pub target_ned: [f64; 3],
    /// The target's sway amplitude, metres.
    pub sway_m: f64,
    /// The sway period, seconds.
    pub sway_period_s: f64,
    /// The follower's height above the target, metres.
    pub follower_above_m: f64,
    /// The follower's horizontal drift amplitude, metres.
    pub follower_drift_m: f64,
    /// Where to answer NatNet commands (CONNECT, REQUEST_MODELDEF, ECHOREQUEST, KEEPALIVE);
    /// `None` (`command_listen = ""`): no command port, frames only to `dest`.
    pub command_listen: Option<SocketAddr>,
    /// The port the frames leave from (`data_port`; 0, the default: an ephemeral one). Set it
    /// to `[mocap] server_data_port`: mocap takes frames only from there.
    pub data_port: u16,
    /// The rigid-body names MODELDEF gives, `[target, follower]`.
    pub body_names: [String; 2],
    /// The sender's real-time settings (`rt = { ... }`): Motive streams from its own PC, so a
    /// stand-in sharing the station's cores under a CPU hog runs at SCHED_FIFO, or its
    /// datagrams leave late and the bench measures the hog, not the pipeline.
    pub rt: RtConfig,
}

impl SimConfig {
    /// Reads `[natnet_sim]` from the launch file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, SectionError> {
        Self::from_file(&PipelineFile::load(path)?)
    }

    /// Reads `[natnet_sim]` from a parsed launch file.
    pub fn from_file(file: &PipelineFile) -> Result<Self, SectionError> {
        const S: &str = "natnet_sim";
        let raw: RawSim = file.section(S)?;
        let dest: SocketAddr = raw.dest.parse().map_err(|e| {
            key_err(file, S, "dest")(format!("`{}` is not an address:port ({e})", raw.dest))
        })?;
        if !(raw.rate_hz.is_finite() && raw.rate_hz > 0.0 && raw.rate_hz <= 10_000.0) {
            return Err(key_err(file, S, "rate_hz")(format!(
                "{} is not in (0, 10000]",
                raw.rate_hz
            )));
        }
        if raw.clock_hz == 0 {
            return Err(key_err(file, S, "clock_hz")("must be > 0".into()));
        }
        if raw.target_body_id == raw.follower_body_id {
            return Err(key_err(file, S, "follower_body_id")(format!(
                "the target and the follower are both rigid body {}",
                raw.target_body_id
            )));
        }
        if !raw.target_ned.iter().all(|v| v.is_finite()) {
            return Err(key_err(file, S, "target_ned")("must be finite".into()));
        }
        for (key, v) in [
            ("sway_m", raw.sway_m),
            ("follower_above_m", raw.follower_above_m),
            ("follower_drift_m", raw.follower_drift_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(key_err(file, S, key)(format!(
                    "{v} must be finite and >= 0"
                )));
            }
        }
        if !(raw.sway_period_s.is_finite() && raw.sway_period_s > 0.0) {
            return Err(key_err(file, S, "sway_period_s")(format!(
                "{} must be > 0",
                raw.sway_period_s
            )));
        }
        let command_listen = if raw.command_listen.trim().is_empty() {
            None
        } else {
            Some(raw.command_listen.parse().map_err(|e| {
                key_err(file, S, "command_listen")(format!(
                    "`{}` is not an address:port ({e})",
                    raw.command_listen
                ))
            })?)
        };
        for (key, n) in [
            ("target_body_name", &raw.target_body_name),
            ("follower_body_name", &raw.follower_body_name),
        ] {
            if n.is_empty() || n.contains('\0') {
                return Err(key_err(file, S, key)(
                    "must be a non-empty name without NUL".into(),
                ));
            }
        }
        if raw.target_body_name == raw.follower_body_name {
            return Err(key_err(file, S, "follower_body_name")(
                "the target and the follower have the same name".into(),
            ));
        }
        Ok(Self {
            command_listen,
            data_port: raw.data_port,
            body_names: [raw.target_body_name, raw.follower_body_name],
            rt: raw.rt,
            dest,
            rate_hz: raw.rate_hz,
            clock_hz: raw.clock_hz,
            target_body_id: raw.target_body_id,
            follower_body_id: raw.follower_body_id,
            target_ned: raw.target_ned,
            sway_m: raw.sway_m,
            sway_period_s: raw.sway_period_s,
            follower_above_m: raw.follower_above_m,
            follower_drift_m: raw.follower_drift_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(text: &str) -> PipelineFile {
        PipelineFile::parse(PathBuf::from("/etc/perch/pipeline.toml"), text).expect("toml")
    }

    #[test]
    fn the_shipped_pipeline_file_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipeline.toml");
        let f = PipelineFile::load(&path).expect("pipeline.toml");
        let m = MocapConfig::from_file(&f).expect("[mocap]");
        assert_eq!(m.natnet_version, Some(NatNetVersion::V3_0));
        assert_eq!(m.up_axis, UpAxis::Y);
        assert!(matches!(m.source, SourceConfig::Live { .. }));
        SimConfig::from_file(&f).expect("[natnet_sim]");
    }

    #[test]
    fn replay_file_is_relative_to_the_config() {
        let m = MocapConfig::from_file(&file(
            "[mocap]\nsource = \"replay\"\ntarget_body_id = 1\nfollower_body_id = 2\nreplay_file = \"caps/a.pcapng\"\nreplay_pace = \"fast\"\n",
        ))
        .expect("valid");
        assert_eq!(
            m.source,
            SourceConfig::Replay {
                file: PathBuf::from("/etc/perch/caps/a.pcapng"),
                pace: Pace::Fast,
                looping: false
            }
        );
        assert_eq!(m.end_linger_ms, 1000, "the default linger");
        let m = MocapConfig::from_file(&file(
            "[mocap]\nsource = \"recording\"\nreplay_file = \"r.mcap\"\nreplay_end_linger_ms = 0\ntarget_body_id = 1\nfollower_body_id = 2\n",
        ))
        .expect("valid");
        assert_eq!(m.end_linger_ms, 0);
    }

    #[test]
    fn errors_name_file_section_and_key() {
        let cases = [
            ("source = \"tcp\"", "`source`"),
            (
                "source = \"live\"\nnatnet_version = \"5.2\"",
                "`natnet_version`",
            ),
            ("source = \"live\"\nup_axis = \"x\"", "`up_axis`"),
            (
                "source = \"live\"\nserver = \"10.0.0.5\"\nlisten = \"nowhere\"",
                "`listen`",
            ),
            (
                "source = \"live\"\nserver = \"10.0.0.5\"\nmulticast_group = \"10.0.0.1\"",
                "`multicast_group`",
            ),
            ("source = \"replay\"", "`replay_file`"),
            (
                "source = \"replay\"\nreplay_file = \"a\"\nreplay_pace = \"slow\"",
                "`replay_pace`",
            ),
            ("source = \"live\"\ncolour = 3", "colour"),
        ];
        for (body, key) in cases {
            let text = format!("[mocap]\ntarget_body_id = 1\nfollower_body_id = 2\n{body}\n");
            let e = MocapConfig::from_file(&file(&text))
                .expect_err(body)
                .to_string();
            assert!(e.contains("/etc/perch/pipeline.toml"), "{e}");
            assert!(e.contains("[mocap]"), "{e}");
            assert!(e.contains(key), "{body}: {e}");
        }
        let e = MocapConfig::from_file(&file(
            "[mocap]\nsource = \"live\"\ntarget_body_id = 3\nfollower_body_id = 3\n",
        ))
        .expect_err("same ids")
        .to_string();
        assert!(e.contains("follower_body_id"), "{e}");
    }

    #[test]
    fn command_channel_keys() {
        let m = MocapConfig::from_file(&file(
            "[mocap]\nsource = \"live\"\nnatnet_version = \"auto\"\nlisten = \"\"\nserver = \"10.0.0.5\"\ntarget_body_name = \"carrier\"\nfollower_body_id = 4\nkeepalive_ms = 250\n",
        ))
        .expect("valid");
        assert_eq!(m.natnet_version, None);
        assert_eq!(m.target, BodyRef::Name("carrier".into()));
        assert_eq!(m.follower, BodyRef::Id(4));
        assert_eq!(m.time_source, TimeChoice::Echo);
        assert_eq!(
            m.source,
            SourceConfig::Live {
                server: ServerPin {
                    ip: "10.0.0.5".parse().expect("ip"),
                    data_port: 1511
                },
                listen: None,
                multicast: None,
                command: Some(CommandConfig {
                    server: "10.0.0.5:1510".parse().expect("addr"),
                    keepalive_ms: 250,
                    echo_period_ms: 1000
                })
            }
        );
        // "latency" sends no echo
        let m = MocapConfig::from_file(&file(
            "[mocap]\nsource = \"live\"\nserver = \"10.0.0.5\"\ncommand_port = 1600\ntime_source = \"latency\"\ntarget_body_id = 1\nfollower_body_id = 2\n",
        ))
        .expect("valid");
        let SourceConfig::Live {
            command: Some(c),
            listen,
            ..
        } = m.source
        else {
            panic!("live with a command channel");
        };
        assert_eq!((c.server.port(), c.echo_period_ms), (1600, 0));
        assert!(listen.is_some());
        for (body, key) in [
            (
                "server = \"10.0.0.5\"\ncommand = false\nnatnet_version = \"auto\"\ntarget_body_id = 1\nfollower_body_id = 2",
                "`natnet_version`",
            ),
            ("target_body_name = \"a\"\nfollower_body_id = 2", "`server`"),
            (
                "server = \"10.0.0.5\"\ncommand = false\ntarget_body_name = \"a\"\nfollower_body_id = 2",
                "`command`",
            ),
            (
                "server = \"10.0.0.5\"\nserver_data_port = 0\ntarget_body_id = 1\nfollower_body_id = 2",
                "`server_data_port`",
            ),
            (
                "server = \"10.0.0.5\"\nkeepalive_ms = 3600000\ntarget_body_id = 1\nfollower_body_id = 2",
                "`keepalive_ms`",
            ),
            (
                "server = \"x\"\ntarget_body_id = 1\nfollower_body_id = 2",
                "`server`",
            ),
            (
                "server = \"10.0.0.5\"\ncommand = false\nlisten = \"\"\ntarget_body_id = 1\nfollower_body_id = 2",
                "`listen`",
            ),
            // a live source believes only its server: none given is a start-up error
            ("target_body_id = 1\nfollower_body_id = 2", "`server`"),
            (
                "target_body_id = 1\ntarget_body_name = \"a\"\nfollower_body_id = 2",
                "`target_body_name`",
            ),
            ("follower_body_id = 2", "`target_body_id`"),
            (
                "time_source = \"ntp\"\ntarget_body_id = 1\nfollower_body_id = 2",
                "`time_source`",
            ),
            (
                "server = \"::1\"\nkeepalive_ms = 0\ntarget_body_id = 1\nfollower_body_id = 2",
                "`keepalive_ms`",
            ),
        ] {
            let e = MocapConfig::from_file(&file(&format!("[mocap]\nsource = \"live\"\n{body}\n")))
                .expect_err(body)
                .to_string();
            assert!(e.contains(key) && e.contains("[mocap]"), "{body}: {e}");
        }
    }

    #[test]
    fn sim_errors_name_the_key() {
        for (body, key) in [
            ("dest = \"x\"", "`dest`"),
            ("dest = \"127.0.0.1:1\"\nrate_hz = 0", "`rate_hz`"),
            (
                "dest = \"127.0.0.1:1\"\nsway_period_s = -1",
                "`sway_period_s`",
            ),
            ("dest = \"127.0.0.1:1\"\nclock_hz = 0", "`clock_hz`"),
        ] {
            let e = SimConfig::from_file(&file(&format!("[natnet_sim]\n{body}\n")))
                .expect_err(body)
                .to_string();
            assert!(e.contains("[natnet_sim]") && e.contains(key), "{e}");
        }
    }
}
