//! The Zenoh session of a bridge or of a remote CLI: mode, endpoints, credentials.

use std::path::{Path, PathBuf};

/// The Zenoh mode of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// A peer: listens on its endpoints and connects to others (the bridge).
    Peer,
    /// A client: connects to one of its endpoints, listens on none (the CLI's `--remote`).
    Client,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            other => Err(format!("unknown mode `{other}`: expected peer or client")),
        }
    }
}

/// User/password credentials from a file of `user:password` lines (blank lines and lines
/// starting with `#` are skipped). A bridge accepts every user of its file and presents the
/// first when it connects out; a CLI presents the first.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    /// The file (Zenoh reads it again as its dictionary).
    pub file: PathBuf,
    /// The first user.
    pub user: String,
    password: String,
    /// How many users the file holds.
    pub users: usize,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("file", &self.file)
            .field("user", &self.user)
            .field("users", &self.users)
            .finish_non_exhaustive()
    }
}

/// A credentials file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("credentials file {}: {why}", file.display())]
pub struct CredentialsError {
    /// The file.
    pub file: PathBuf,
    /// Why.
    pub why: String,
}

impl Credentials {
    /// Reads and checks a credentials file.
    pub fn load(file: &Path) -> Result<Self, CredentialsError> {
        let fail = |why: String| CredentialsError {
            file: file.to_path_buf(),
            why,
        };
        let text =
            std::fs::read_to_string(file).map_err(|e| fail(format!("cannot read it: {e}")))?;
        let mut first = None;
        let mut users = 0;
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((u, p)) = line.split_once(':') else {
                return Err(fail(format!("line {} is not `user:password`", i + 1)));
            };
            let (u, p) = (u.trim(), p.trim());
            if u.is_empty() || p.is_empty() {
                return Err(fail(format!(
                    "line {} has an empty user or password",
                    i + 1
                )));
            }
            users += 1;
            first.get_or_insert((u.to_string(), p.to_string()));
        }
        let Some((user, password)) = first else {
            return Err(fail("it holds no `user:password` line".into()));
        };
        Ok(Self {
            file: file.to_path_buf(),
            user,
            password,
            users,
        })
    }
}

/// What a session needs: its mode, where it listens and connects, and its credentials.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionSpec {
    /// Peer (the bridge) or client (the CLI).
    pub mode: Mode,
    /// Endpoints to listen on, `tcp/IP:PORT`.
    pub listen: Vec<String>,
    /// Endpoints to connect to, `tcp/HOST:PORT`.
    pub connect: Vec<String>,
    /// User/password authentication (none: the session neither asks nor presents any).
    pub credentials: Option<Credentials>,
}

/// A session could not be configured or opened.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// An endpoint is not `tcp/HOST:PORT`.
    #[error(
        "endpoint `{0}` is not tcp/HOST:PORT (this build of perch speaks Zenoh over TCP only)"
    )]
    Endpoint(String),
    /// Zenoh refused the configuration.
    #[error("the Zenoh configuration was refused at `{key}`: {cause}")]
    Config {
        /// The key.
        key: &'static str,
        /// Zenoh's reason.
        cause: String,
    },
    /// The session could not be opened (nothing listens at the endpoint, the port is taken,
    /// the credentials were refused).
    #[error("cannot open the Zenoh session ({what}): {cause} (a client: does a bridge listen there, and take these credentials or none? a listener: is the port free?)")]
    Open {
        /// The endpoints.
        what: String,
        /// Zenoh's reason.
        cause: String,
    },
}

/// Checks an endpoint: `tcp/HOST:PORT` with a port.
pub fn check_endpoint(e: &str) -> Result<(), SessionError> {
    let bad = || SessionError::Endpoint(e.to_string());
    let rest = e.strip_prefix("tcp/").ok_or_else(bad)?;
    let (host, port) = rest.rsplit_once(':').ok_or_else(bad)?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad());
    }
    Ok(())
}

impl SessionSpec {
    /// A client of `endpoint` (the CLI's `--remote`).
    pub fn client(endpoint: &str, credentials: Option<Credentials>) -> Self {
        Self {
            mode: Mode::Client,
            listen: Vec::new(),
            connect: vec![endpoint.to_string()],
            credentials,
        }
    }

    /// Checks every endpoint.
    pub fn check(&self) -> Result<(), SessionError> {
        self.listen
            .iter()
            .chain(&self.connect)
            .try_for_each(|e| check_endpoint(e))
    }

    /// The Zenoh configuration.
    pub fn config(&self) -> Result<zenoh::Config, SessionError> {
        self.check()?;
        let mut c = zenoh::Config::default();
        let mut set = |key: &'static str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| SessionError::Config {
                    key,
                    cause: e.to_string(),
                })
        };
        set("mode", json(self.mode.as_str()))?;
        // reached at its endpoints only, never found by a scout on the lab's network
        set("scouting/multicast/enabled", "false".into())?;
        set("listen/endpoints", json(&self.listen))?;
        set("connect/endpoints", json(&self.connect))?;
        if let Some(k) = &self.credentials {
            set("transport/auth/usrpwd/user", json(&k.user))?;
            set("transport/auth/usrpwd/password", json(&k.password))?;
            if self.mode == Mode::Peer {
                // the users it accepts: with a dictionary, a session without credentials
                // (or with others) is refused at the handshake
                let f = k.file.to_string_lossy().to_string();
                set("transport/auth/usrpwd/dictionary_file", json(&f))?;
            }
        }
        Ok(c)
    }

    /// Opens the session.
    pub fn open(&self) -> Result<zenoh::Session, SessionError> {
        use zenoh::Wait;
        let config = self.config()?;
        zenoh::open(config).wait().map_err(|e| SessionError::Open {
            what: self.describe(),
            cause: e.to_string(),
        })
    }

    /// `listen [...] connect [...]`, for messages.
    pub fn describe(&self) -> String {
        let mut s = Vec::new();
        if !self.listen.is_empty() {
            s.push(format!("listen {}", self.listen.join(", ")));
        }
        if !self.connect.is_empty() {
            s.push(format!("connect {}", self.connect.join(", ")));
        }
        if s.is_empty() {
            s.push("no endpoints".into());
        }
        s.join("; ")
    }
}

/// A value as JSON text, for `insert_json5`.
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_must_be_tcp_host_port() {
        for ok in [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tcp/station.local:7447",
        ] {
            check_endpoint(ok).unwrap();
        }
        for bad in [
            "127.0.0.1:7447",
            "udp/127.0.0.1:7447",
            "tcp/127.0.0.1",
            "tcp/:1",
            "tcp/h:99999",
        ] {
            let e = check_endpoint(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("tcp/HOST:PORT"), "{e}");
        }
    }

    #[test]
    fn credentials_files_are_checked_and_the_password_is_not_printed() {
        let dir = std::env::temp_dir().join(format!("perch-remote-cred-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("users");
        std::fs::write(&f, "# the operators\nalice:s3cret\n\nbob:hunter2\n").unwrap();
        let c = Credentials::load(&f).unwrap();
        assert_eq!((c.user.as_str(), c.users), ("alice", 2));
        assert!(!format!("{c:?}").contains("s3cret"));
        for (text, why) in [
            ("alice\n", "line 1"),
            (":x\n", "empty user"),
            ("# none\n", "no `user"),
        ] {
            std::fs::write(&f, text).unwrap();
            let e = Credentials::load(&f).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("users"), "{e}");
        }
        let e = Credentials::load(&dir.join("missing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_config_zenoh_accepts() {
        let s = SessionSpec {
            mode: Mode::Peer,
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec![],
            credentials: None,
        };
        s.config().unwrap();
        let e = SessionSpec::client("udp/1.2.3.4:5", None)
            .config()
            .unwrap_err();
        assert!(e.to_string().contains("udp/1.2.3.4:5"));
    }
}
