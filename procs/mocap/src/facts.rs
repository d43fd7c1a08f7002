//! `mocap/facts`: how this mocap reads Motive (the command address, the NatNet version, the up
//! axis, the two rigid bodies), published at 1 Hz so that `perch preflight` checks Motive
//! against what mocap really uses without reading mocap's configuration itself.

use crate::config::{MocapConfig, SourceConfig};
use perch_common::{Outlet, PerchNode};
use perch_ipc::{BodyFact, FactText, MocapFacts, OpenError, Topic, UP_AXIS_Y, UP_AXIS_Z};
use perch_natnet::{BodyRef, UpAxis};

/// How often the facts are published, ns.
pub const FACTS_PERIOD_NS: u64 = 1_000_000_000;

/// A rigid body's name does not fit in the facts message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {who}'s rigid-body name `{name}` is longer than {} bytes (or holds a NUL): it cannot be published on mocap/facts",
    perch_ipc::FACT_TEXT_BYTES
)]
pub struct FactsError {
    /// `target` or `follower`.
    pub who: &'static str,
    /// The name.
    pub name: String,
}

/// The facts of a configuration (`seq` and `publish_ns` 0: the outlet sets them).
pub fn facts(cfg: &MocapConfig) -> Result<MocapFacts, FactsError> {
    let body = |b: &BodyRef, who: &'static str| -> Result<BodyFact, FactsError> {
        Ok(match b {
            BodyRef::Id(id) => BodyFact {
                id: *id,
                ..BodyFact::default()
            },
            BodyRef::Name(n) => BodyFact {
                by_name: 1,
                name: FactText::new(n).ok_or_else(|| FactsError {
                    who,
                    name: n.clone(),
                })?,
                ..BodyFact::default()
            },
        })
    };
    let mut f = MocapFacts {
        natnet_version: cfg.natnet_version.map_or([0, 0], |v| [v.major, v.minor]),
        up_axis: match cfg.up_axis {
            UpAxis::Y => UP_AXIS_Y,
            UpAxis::Z => UP_AXIS_Z,
        },
        bodies: [
            body(&cfg.target, "target")?,
            body(&cfg.follower, "follower")?,
        ],
        ..MocapFacts::default()
    };
    if let SourceConfig::Live { command, .. } = &cfg.source {
        f.live = 1;
        if let Some(c) = command {
            f.set_command_server(c.server);
        }
    }
    Ok(f)
}

/// Publishes [`facts`] every [`FACTS_PERIOD_NS`].
#[derive(Debug)]
pub struct FactsOutlet {
    outlet: Outlet<MocapFacts>,
    /// `None`: the configuration cannot be published (logged once at the start).
    facts: Option<MocapFacts>,
    next_ns: u64,
    errors: u64,
}

impl FactsOutlet {
    /// Opens `mocap/facts` for the configuration `cfg`.
    pub fn new(node: &PerchNode, cfg: &MocapConfig) -> Result<Self, OpenError> {
        let facts = match facts(cfg) {
            Ok(f) => Some(f),
            Err(e) => {
                tracing::warn!("{e}; `perch preflight` will say mocap published no facts");
                None
            }
        };
        Ok(Self {
            outlet: node.outlet(Topic::MocapFacts)?,
            facts,
            next_ns: 0,
            errors: 0,
        })
    }

    /// Publishes the facts when they are due at `now_ns`.
    pub fn maybe_publish(&mut self, now_ns: u64) {
        let Some(f) = self.facts else { return };
        if now_ns < self.next_ns {
            return;
        }
        self.next_ns = now_ns + FACTS_PERIOD_NS;
        // (a struct update `..f` here trips a rustc 1.95 ICE on the array of bodies)
        let mut out = f;
        let r = self.outlet.publish(|seq, publish_ns| {
            out.seq = seq;
            out.publish_ns = publish_ns;
            out
        });
        if let Err(e) = r {
            self.errors += 1;
            if self.errors.is_power_of_two() {
                tracing::warn!("{e} ({} times so far)", self.errors);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use perch_common::PipelineFile;

    fn config(mocap: &str) -> MocapConfig {
        let text = format!("[pipeline]\nnamespace = \"t\"\n[mocap]\n{mocap}\n");
        let file = PipelineFile::parse("pipeline.toml".into(), &text).unwrap();
        MocapConfig::from_file(&file).unwrap()
    }

    #[test]
    fn the_facts_are_the_launch_files_mocap_section() {
        let f = facts(&config(
            "source = \"live\"\nserver = \"10.0.0.5\"\ncommand_port = 1600\nnatnet_version = \"2.9\"\nup_axis = \"z\"\ntarget_body_id = 3\nfollower_body_name = \"ant-r\"",
        ))
        .unwrap();
        assert_eq!(f.live, 1);
        assert_eq!(
            f.command_server(),
            Some("10.0.0.5:1600".parse().unwrap()),
            "the command address round-trips through the 16 bytes"
        );
        assert_eq!(f.natnet_version, [2, 9]);
        assert_eq!(f.up_axis, UP_AXIS_Z);
        assert_eq!((f.bodies[0].by_name, f.bodies[0].id), (0, 3));
        assert_eq!(f.bodies[1].by_name, 1);
        assert_eq!(f.bodies[1].name.as_str(), Some("ant-r"));
        // "auto" and no command channel
        let f = facts(&config(
            "source = \"live\"\nserver = \"10.0.0.5\"\ncommand = false\nnatnet_version = \"3.0\"\ntarget_body_id = 1\nfollower_body_id = 2",
        ))
        .unwrap();
        assert_eq!(f.command_server(), None);
        assert_eq!(f.up_axis, UP_AXIS_Y, "Motive's default");
        let f = facts(&config(
            "source = \"live\"\nserver = \"::1\"\nnatnet_version = \"auto\"\ntarget_body_id = 1\nfollower_body_id = 2",
        ))
        .unwrap();
        assert_eq!(f.natnet_version, [0, 0], "auto");
        assert_eq!(f.command_server(), Some("[::1]:1510".parse().unwrap()));
    }

    #[test]
    fn a_name_too_long_to_publish_is_an_error_naming_the_body() {
        let long = "x".repeat(perch_ipc::FACT_TEXT_BYTES + 1);
        let e = facts(&config(&format!(
            "source = \"live\"\nserver = \"10.0.0.5\"\ntarget_body_name = \"{long}\"\nfollower_body_id = 2"
        )))
        .unwrap_err();
        assert_eq!(e.who, "target");
        assert!(e.to_string().contains("longer than 64 bytes"), "{e}");
    }
}
