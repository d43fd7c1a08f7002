//! The `[bridge]` section of the launch file.

use perch_common::{ConfigError, PipelineFile};
use perch_ipc::Topic;
use perch_remote::{Credentials, CredentialsError, Mode, SessionSpec};
use serde::Deserialize;
use std::path::PathBuf;

/// The `[bridge]` section as written in `pipeline.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Section {
    mode: String,
    listen: Vec<String>,
    connect: Vec<String>,
    topics: Vec<String>,
    credentials: String,
    operator: bool,
    queue: usize,
    buffer: usize,
    poll_ms: u64,
    nice: i32,
}

impl Default for Section {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: Vec::new(),
            topics: perch_remote::DEFAULT_TOPICS.map(String::from).to_vec(),
            credentials: String::new(),
            operator: false,
            queue: 1024,
            buffer: 64,
            poll_ms: 10,
            nice: 10,
        }
    }
}

/// The bridge's configuration, checked.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The Zenoh session: mode, endpoints, credentials.
    pub session: SessionSpec,
    /// The services published, in the order of `topics`.
    pub topics: Vec<Topic>,
    /// Take remote operator requests (only with credentials).
    pub operator: bool,
    /// Encoded samples waiting for Zenoh at most; when full the oldest is dropped (counted).
    pub queue: usize,
    /// Samples each subscriber buffers between two polls.
    pub buffer: usize,
    /// The poll period, ms.
    pub poll_ms: u64,
    /// The process's nice value.
    pub nice: i32,
}

/// A value of `[bridge]` is unusable.
#[derive(Debug, thiserror::Error)]
#[error("{}: in [bridge]: `{key}` {why}", path.display())]
pub struct InvalidValue {
    /// The launch file.
    pub path: PathBuf,
    /// The key.
    pub key: &'static str,
    /// What is wrong.
    pub why: String,
}

/// Loading `[bridge]` failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file, or the section's keys and types.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A value is unusable.
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    /// The credentials file.
    #[error("{}: in [bridge]: `credentials`: {cause}", path.display())]
    Credentials {
        /// Why.
        cause: CredentialsError,
        /// The launch file.
        path: PathBuf,
    },
}

impl BridgeConfig {
    /// Reads `[bridge]` (defaults when absent) and checks it.
    pub fn load(file: &PipelineFile) -> Result<Self, LoadError> {
        let s: Section = file.section_or_default("bridge")?;
        let bad = |key, why: String| InvalidValue {
            path: file.path.clone(),
            key,
            why,
        };
        let mode: Mode = s.mode.parse().map_err(|e| bad("mode", e))?;
        if mode == Mode::Peer && s.listen.is_empty() && s.connect.is_empty() {
            return Err(bad(
                "listen",
                "and `connect` are both empty: nobody could reach the bridge".into(),
            )
            .into());
        }
        if mode == Mode::Client && s.connect.is_empty() {
            return Err(bad(
                "connect",
                "is empty: a client must connect to a router or peer".into(),
            )
            .into());
        }
        for (key, list) in [("listen", &s.listen), ("connect", &s.connect)] {
            for e in list {
                perch_remote::SessionSpec::client(e, None)
                    .check()
                    .map_err(|err| bad(key, err.to_string()))?;
            }
        }
        let topics =
            perch_remote::topic_names(&s.topics).map_err(|e| bad("topics", e.to_string()))?;
        let credentials = if s.credentials.is_empty() {
            None
        } else {
            // relative to the launch file's directory
            let dir = file.path.parent().map(PathBuf::from).unwrap_or_default();
            let p = dir.join(&s.credentials);
            Some(
                Credentials::load(&p).map_err(|cause| LoadError::Credentials {
                    cause,
                    path: file.path.clone(),
                })?,
            )
        };
        if s.operator && credentials.is_none() {
            return Err(bad(
                "operator",
                "= true needs `credentials` (a file of user:password lines): a remote operator \
                 request must come from an authenticated session"
                    .into(),
            )
            .into());
        }
        if !(1..=65_536).contains(&s.queue) {
            return Err(bad("queue", "must be 1 to 65536 samples".into()).into());
        }
        if !(1..=perch_ipc::QOS.max_buffer).contains(&s.buffer) {
            return Err(bad("buffer", "must be 1 to 256 samples".into()).into());
        }
        if !(1..=100).contains(&s.poll_ms) {
            return Err(bad("poll_ms", "must be 1 to 100 (ms)".into()).into());
        }
        if !(0..=19).contains(&s.nice) {
            return Err(bad("nice", "must be 0 to 19".into()).into());
        }
        Ok(Self {
            session: SessionSpec {
                mode,
                listen: s.listen,
                connect: s.connect,
                credentials,
            },
            topics,
            operator: s.operator,
            queue: s.queue,
            buffer: s.buffer,
            poll_ms: s.poll_ms,
            nice: s.nice,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("perch-bridge-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn load(text: &str) -> Result<BridgeConfig, LoadError> {
        BridgeConfig::load(&PipelineFile::parse(dir().join("pipeline.toml"), text).unwrap())
    }

    #[test]
    fn absent_section_listens_on_loopback_and_takes_no_operator_requests() {
        let c = load("").unwrap();
        assert_eq!(c.session.listen, ["tcp/127.0.0.1:7447"]);
        assert_eq!(c.session.mode, Mode::Peer);
        assert!(!c.operator && c.session.credentials.is_none());
        for t in [
            Topic::Frame,
            Topic::Setpoint,
            Topic::Verdict,
            Topic::SupervisorStatus,
        ] {
            assert!(c.topics.contains(&t), "{t:?}");
        }
    }

    #[test]
    fn the_operator_needs_credentials() {
        let e = load("[bridge]\noperator = true\n").unwrap_err().to_string();
        assert!(
            e.contains("pipeline.toml") && e.contains("`operator`") && e.contains("credentials"),
            "{e}"
        );
        std::fs::write(dir().join("bridge.users"), "ops:correct-horse\n").unwrap();
        let c = load("[bridge]\noperator = true\ncredentials = \"bridge.users\"\n").unwrap();
        assert!(c.operator);
        assert_eq!(c.session.credentials.unwrap().user, "ops");
        let e = load("[bridge]\ncredentials = \"nope.users\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`credentials`") && e.contains("nope.users"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_name_the_key_and_why() {
        for (text, key) in [
            ("[bridge]\nlisten = [\"127.0.0.1:7447\"]\n", "`listen`"),
            ("[bridge]\nconnect = [\"udp/1.2.3.4:7447\"]\n", "`connect`"),
            ("[bridge]\ntopics = [\"frames\"]\n", "`topics`"),
            ("[bridge]\nmode = \"router\"\n", "`mode`"),
            ("[bridge]\nmode = \"client\"\n", "`connect`"),
            ("[bridge]\nlisten = []\n", "`listen`"),
            ("[bridge]\nqueue = 0\n", "`queue`"),
            ("[bridge]\npoll_ms = 0\n", "`poll_ms`"),
            ("[bridge]\nport = 7447\n", "port"),
        ] {
            let e = load(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }
}
