//! The checklist's items: their outcome, the constructor every check uses, and the text form.

use perch_ipc::VEHICLES;
use serde::Serialize;

/// The vehicles' names in the items, by index (`[target, follower]`).
pub(super) const NAMES: [&str; VEHICLES] = ["target", "follower"];

/// The outcome of one item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As perch needs it.
    Pass,
    /// Flies, but not as intended: read the advice.
    Warn,
    /// Do not fly.
    Fail,
    /// Not checked: the optional geometry step when the follower is not on the platform, or an
    /// item whose expected value a process did not publish (that process's `facts` item fails).
    Skip,
}

impl Status {
    fn label(self) -> &'static str {
        match self {
            Status::Pass => "PASS",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
            Status::Skip => "skip",
        }
    }
}

/// One line of the checklist.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Item {
    /// facts, motive, vehicle, params, vision, geometry.
    pub group: &'static str,
    /// What it is about: the server, `target`, `follower`, a process.
    pub subject: String,
    /// The check (a parameter's name for the params group).
    pub check: String,
    /// The outcome.
    pub status: Status,
    /// The figure behind it.
    pub figure: String,
    /// What to change (empty when it passes).
    pub advice: String,
}

/// An item; the advice is dropped when it passes.
pub(super) fn item(
    group: &'static str,
    subject: &str,
    check: &str,
    status: Status,
    figure: impl Into<String>,
    advice: impl Into<String>,
) -> Item {
    Item {
        group,
        subject: subject.into(),
        check: check.into(),
        status,
        figure: figure.into(),
        advice: if status == Status::Pass {
            String::new()
        } else {
            advice.into()
        },
    }
}

/// The checklist as text, one item a line and its advice below it.
pub fn render(items: &[Item]) -> String {
    let mut s = String::new();
    for it in items {
        s += &format!(
            "{:<4}  {:<8} {:<8} {:<20} {}\n",
            it.status.label(),
            it.group,
            it.subject,
            it.check,
            it.figure
        );
        if !it.advice.is_empty() && it.status != Status::Pass {
            s += &format!("{:<44}-> {}\n", "", it.advice);
        }
    }
    s
}
