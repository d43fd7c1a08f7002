//! What the checks expect, from what the processes published about themselves: mocap's
//! `mocap/facts` (how it reads Motive), guidance's `guidance/facts` (its speeds and the contact
//! geometry) and the link's `link/preflight` (the vehicles' system ids). A process that
//! published nothing leaves its part unknown: its `facts` item fails saying so, and the items
//! that need it are skipped.

use super::checklist::{item, Item, Status};
use super::config::PreflightConfig;
use super::natnet::{BodyRef, NatNetVersion, UpAxis};
use super::watch::Observed;
use perch_ipc::{
    BodyFact, GuidanceFacts, MocapFacts, BODY_FOLLOWER, BODY_TARGET, UP_AXIS_Y, UP_AXIS_Z, VEHICLES,
};
use std::net::SocketAddr;

/// How mocap reads Motive (decoded `mocap/facts`).
#[derive(Debug, Clone, PartialEq)]
pub struct MocapExpected {
    /// `[mocap] natnet_version` (None: auto).
    pub natnet_version: Option<NatNetVersion>,
    /// `[mocap] up_axis`.
    pub up_axis: UpAxis,
    /// `[mocap]` target and follower bodies.
    pub bodies: [BodyRef; VEHICLES],
}

/// A process's facts are not known.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FactError {
    /// Nothing arrived in the watch window.
    #[error("{process} published nothing on `{topic}` in {seconds:.0} s")]
    NotPublished {
        /// The process.
        process: &'static str,
        /// The service, below the namespace.
        topic: &'static str,
        /// The window, s.
        seconds: f64,
    },
    /// An up axis that is neither Y nor Z.
    #[error("`mocap/facts` gives the up axis {0:#04x}, neither 'y' nor 'z' (a mocap built from another contract?)")]
    UpAxis(u8),
    /// A NatNet version this build does not decode.
    #[error("`mocap/facts` gives NatNet {major}.{minor}, which this perch does not decode")]
    NatNetVersion {
        /// Major version.
        major: u8,
        /// Minor version.
        minor: u8,
    },
    /// A rigid-body name that is not UTF-8.
    #[error("`mocap/facts` gives the {who}'s rigid-body name in invalid UTF-8")]
    BodyName {
        /// `target` or `follower`.
        who: &'static str,
    },
}

/// What the checks expect.
#[derive(Debug, Clone)]
pub struct Expected {
    /// `[preflight]`.
    pub cfg: PreflightConfig,
    /// Motive's command address: `[preflight] natnet_server`, else mocap's (None: neither).
    pub server: Option<SocketAddr>,
    /// How mocap reads Motive.
    pub mocap: Result<MocapExpected, FactError>,
    /// The system id the link is configured with, by vehicle (None: not configured, or the
    /// link published no report).
    pub system_ids: [Option<u8>; VEHICLES],
    /// Guidance's speeds and contact geometry.
    pub guidance: Result<GuidanceFacts, FactError>,
}

fn body(b: &BodyFact, who: &'static str) -> Result<BodyRef, FactError> {
    if b.by_name == 0 {
        return Ok(BodyRef::Id(b.id));
    }
    b.name
        .as_str()
        .map(|n| BodyRef::Name(n.to_string()))
        .ok_or(FactError::BodyName { who })
}

/// Decodes `mocap/facts`.
pub fn mocap_expected(f: &MocapFacts) -> Result<MocapExpected, FactError> {
    let [major, minor] = f.natnet_version;
    let natnet_version = if [major, minor] == [0, 0] {
        None
    } else {
        Some(
            NatNetVersion::from_bytes([major, minor, 0, 0])
                .ok_or(FactError::NatNetVersion { major, minor })?,
        )
    };
    let up_axis = match f.up_axis {
        UP_AXIS_Y => UpAxis::Y,
        UP_AXIS_Z => UpAxis::Z,
        other => return Err(FactError::UpAxis(other)),
    };
    Ok(MocapExpected {
        natnet_version,
        up_axis,
        bodies: [
            body(&f.bodies[BODY_TARGET], "target")?,
            body(&f.bodies[BODY_FOLLOWER], "follower")?,
        ],
    })
}

impl Expected {
    /// What the watched processes published, with the bounds of `cfg`.
    pub fn new(cfg: PreflightConfig, obs: &Observed) -> Self {
        let missing = |process, topic| FactError::NotPublished {
            process,
            topic,
            seconds: obs.seconds,
        };
        let mocap = obs
            .mocap
            .as_ref()
            .ok_or_else(|| missing("mocap", "mocap/facts"))
            .and_then(mocap_expected);
        let guidance = obs
            .guidance
            .ok_or_else(|| missing("guidance", "guidance/facts"));
        let system_ids = obs.reports.last().map_or([None; VEHICLES], |r| {
            r.vehicles.map(|v| Some(v.system_id).filter(|&id| id != 0))
        });
        Self {
            server: cfg.command_server(obs.mocap.as_ref()),
            cfg,
            mocap,
            system_ids,
            guidance,
        }
    }
}

/// How a body is shown in the items: `id 3` or `` `name` ``.
pub(super) fn body_text(b: &BodyRef) -> String {
    match b {
        BodyRef::Id(id) => format!("id {id}"),
        BodyRef::Name(n) => format!("`{n}`"),
    }
}

/// The `facts` items: what each process published (the figures the other checks take), or
/// that it published nothing.
pub(super) fn facts_items(exp: &Expected, out: &mut Vec<Item>) {
    const G: &str = "facts";
    const UP: &str = "is `perch up` running (with this --config / --ns), and the process up? \
                      Its log says why it publishes nothing";
    out.push(match &exp.mocap {
        Ok(m) => item(
            G,
            "mocap",
            "published",
            Status::Pass,
            format!(
                "NatNet {}, up axis {}, target {}, follower {}, command {}",
                m.natnet_version
                    .map_or_else(|| "auto".to_string(), |v| v.to_string()),
                match m.up_axis {
                    UpAxis::Y => "y",
                    UpAxis::Z => "z",
                },
                body_text(&m.bodies[BODY_TARGET]),
                body_text(&m.bodies[BODY_FOLLOWER]),
                exp.server
                    .map_or_else(|| "none".to_string(), |s| s.to_string()),
            ),
            "",
        ),
        Err(e) => item(
            G,
            "mocap",
            "published",
            Status::Fail,
            e.to_string(),
            format!("{UP}; Motive's version, up axis and bodies are not checked"),
        ),
    });
    out.push(match &exp.guidance {
        Ok(g) => item(
            G,
            "guidance",
            "published",
            Status::Pass,
            format!(
                "descent {:.2} m/s (bang-bang {:.2} from {:.2} m, bang-zero-bang {:.2}, jerk-limited {:.2}), climb {:.2}, horizontal {:.2}, contact z_r {:.3} m",
                g.descent_mps,
                g.bang_bang_mps,
                g.start_z_r_m,
                g.bang_zero_bang_mps,
                g.jerk_limited_mps,
                g.climb_mps,
                g.horizontal_mps,
                g.contact_z_r_m
            ),
            "",
        ),
        Err(e) => item(
            G,
            "guidance",
            "published",
            Status::Fail,
            e.to_string(),
            format!("{UP}; PX4's speed limits and the contact geometry are not checked"),
        ),
    });
}
