//! The `[view]` section of the launch file.

use perch_channels::{Geometry, GeometryError, SceneRates};
use perch_common::{ConfigError, PipelineFile};
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::PathBuf;

/// The `[view]` section of `pipeline.toml`. Every key has a default, so an absent section
/// serves the view on 127.0.0.1:8765.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewConfig {
    /// false: the process exits at once (status 0) and serves nothing.
    pub enabled: bool,
    /// Where the Foxglove WebSocket server listens, `IP:PORT` (127.0.0.1: this machine only).
    pub bind: String,
    /// Messages queued per client; when a client falls behind, its oldest are dropped.
    pub backlog: usize,
    /// Samples each service's subscriber buffers between two polls (1-256); a sample pushed
    /// out of a full buffer is counted (`gaps`), never waited for.
    pub buffer: usize,
    /// How often the services are polled, ms (1-100).
    pub poll_ms: u64,
    /// Scene updates per second at most.
    pub scene_hz: f64,
    /// Path updates per second at most.
    pub path_hz: f64,
    /// How much of the paths is shown, s.
    pub path_s: f64,
    /// The carrier's box (x, y, z), metres (the recorder's scene reads it too).
    pub target_size_m: [f64; 3],
    /// The follower's box (x, y, z), metres (the recorder's scene reads it too).
    pub follower_size_m: [f64; 3],
    /// The process's nice value (0-19): the view yields the CPU to every pipeline process.
    pub nice: i32,
    /// Serve the operator's actions as Foxglove services (`/perch/start`, `/perch/land`,
    /// `/perch/hold`, `/perch/resume`, `/perch/abort`, `/perch/stop`). Off by default: the
    /// view only reads, and no client can command the vehicles.
    pub operator: bool,
    /// With `operator`, allow a bind that is not loopback: whoever reaches the port can then
    /// start, land and abort the vehicles. Off by default, so that a bind to the network
    /// never serves the operator's actions unless both keys say so.
    pub operator_remote: bool,
    /// The scene's geometry: not a key, read from `[safety]`, `[guidance]` and the two sizes.
    #[serde(skip)]
    pub geometry: Geometry,
}

impl Default for ViewConfig {
    fn default() -> Self {
        let g = Geometry::default();
        Self {
            enabled: true,
            bind: "127.0.0.1:8765".into(),
            backlog: 256,
            buffer: 64,
            poll_ms: 10,
            scene_hz: 25.0,
            path_hz: 5.0,
            path_s: 20.0,
            target_size_m: g.target_size_m,
            follower_size_m: g.follower_size_m,
            nice: 10,
            operator: false,
            operator_remote: false,
            geometry: g,
        }
    }
}

/// A value of `[view]` is out of range.
#[derive(Debug, thiserror::Error)]
#[error("{path}: in [view]: `{key}` {why}")]
pub struct InvalidValue {
    /// The launch file.
    pub path: PathBuf,
    /// The key.
    pub key: &'static str,
    /// What was expected.
    pub why: &'static str,
}

/// Loading `[view]` failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file, or the section's keys and types.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A value is out of range.
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    /// A key of the scene's geometry is unusable.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

impl ViewConfig {
    /// Reads `[view]` (defaults when absent) and checks it.
    pub fn load(file: &PipelineFile) -> Result<Self, LoadError> {
        let mut cfg: Self = file.section_or_default("view")?;
        let bad = |key, why| InvalidValue {
            path: file.path.clone(),
            key,
            why,
        };
        let Some(addr) = cfg.addr() else {
            return Err(bad(
                "bind",
                "must be IP:PORT (e.g. \"127.0.0.1:8765\"; 0.0.0.0 for every interface)",
            )
            .into());
        };
        if cfg.operator && !addr.ip().is_loopback() && !cfg.operator_remote {
            return Err(bad(
                "operator",
                "= true on a bind that is not loopback also needs `operator_remote = true`: \
                 whoever reaches the port could start, land and abort the vehicles (keep the \
                 loopback bind and forward the port over SSH instead)",
            )
            .into());
        }
        if !(1..=65_536).contains(&cfg.backlog) {
            return Err(bad("backlog", "must be 1 to 65536 messages").into());
        }
        if !(1..=perch_ipc::QOS.max_buffer).contains(&cfg.buffer) {
            return Err(bad("buffer", "must be 1 to 256 samples").into());
        }
        if !(1..=100).contains(&cfg.poll_ms) {
            return Err(bad("poll_ms", "must be 1 to 100 (ms)").into());
        }
        let rate = |x: f64, hi: f64| x.is_finite() && x > 0.0 && x <= hi;
        if !rate(cfg.scene_hz, 100.0) {
            return Err(bad("scene_hz", "must be above 0 and at most 100 (Hz)").into());
        }
        if !rate(cfg.path_hz, 50.0) {
            return Err(bad("path_hz", "must be above 0 and at most 50 (Hz)").into());
        }
        if !rate(cfg.path_s, 600.0) {
            return Err(bad("path_s", "must be above 0 and at most 600 (s)").into());
        }
        if !(0..=19).contains(&cfg.nice) {
            return Err(bad("nice", "must be 0 to 19").into());
        }
        cfg.geometry = Geometry::load(file)?;
        Ok(cfg)
    }

    /// The bind address, when it is one.
    pub fn addr(&self) -> Option<SocketAddr> {
        self.bind.parse().ok()
    }

    /// The scene's rates.
    pub fn rates(&self) -> SceneRates {
        SceneRates {
            scene_hz: self.scene_hz,
            path_hz: self.path_hz,
            path_s: self.path_s,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<ViewConfig, LoadError> {
        ViewConfig::load(
            &PipelineFile::parse(PathBuf::from("/etc/perch/pipeline.toml"), text).unwrap(),
        )
    }

    #[test]
    fn absent_section_serves_on_loopback() {
        let c = load("").unwrap();
        assert_eq!(c.addr().unwrap().to_string(), "127.0.0.1:8765");
        assert!(c.enabled);
        assert!(
            !c.operator && !c.operator_remote,
            "no operator actions by default"
        );
    }

    #[test]
    fn operator_actions_on_the_network_need_both_keys() {
        let c = load("[view]\noperator = true\n").unwrap();
        assert!(c.operator);
        let c = load("[view]\nbind = \"[::1]:8765\"\noperator = true\n").unwrap();
        assert!(c.operator, "IPv6 loopback is loopback");
        for bind in ["0.0.0.0:8765", "192.168.1.20:8765", "[::]:8765"] {
            let e = load(&format!("[view]\nbind = \"{bind}\"\noperator = true\n"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("pipeline.toml")
                    && e.contains("`operator`")
                    && e.contains("`operator_remote = true`")
                    && e.contains("not loopback"),
                "{e}"
            );
            let text =
                format!("[view]\nbind = \"{bind}\"\noperator = true\noperator_remote = true\n");
            assert!(load(&text).unwrap().operator_remote);
            // the network alone serves nothing but the view
            assert!(
                !load(&format!("[view]\nbind = \"{bind}\"\n"))
                    .unwrap()
                    .operator
            );
        }
        let e = load("[view]\noperator = \"yes\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("operator"), "{e}");
        let e = load("[view]\noperators = true\n").unwrap_err().to_string();
        assert!(e.contains("operators"), "{e}");
    }

    #[test]
    fn bad_values_name_the_file_the_key_and_why() {
        let e = load("[view]\nbind = \"localhost\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("pipeline.toml") && e.contains("`bind`") && e.contains("IP:PORT"),
            "{e}"
        );
        let e = load("[view]\nbuffer = 0\n").unwrap_err().to_string();
        assert!(e.contains("`buffer`"), "{e}");
        let e = load("[view]\nscene_hz = 0.0\n").unwrap_err().to_string();
        assert!(e.contains("`scene_hz`"), "{e}");
        let e = load("[view]\nport = 1\n").unwrap_err().to_string();
        assert!(e.contains("port"), "{e}");
        let e = load("[view]\ntarget_size_m = [1, 0, 1]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("target_size_m"), "{e}");
    }
}
