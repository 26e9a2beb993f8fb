//! Why the harness could not do what it was asked: its one error type, used by every layer
//! (a failed guarantee is not an error but a finding in a report). The command line turns
//! it into its sentence and exit code 2 (`cli`).

use std::path::{Path, PathBuf};

use firmware_core::InputError;
use host_planner::plan::PlanStatus;
use host_planner::scenario::ScenarioError;

/// What went wrong. `Display` gives the sentence the command line prints.
#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// The planner refused a scenario, a model or a re-plan ([`host_planner::Error`]).
    Planner(host_planner::Error),
    /// The firmware core refused a value (a box, a bound, a gain, a configuration).
    Core(InputError),
    /// An experiment needed a certified plan and the planner gave none: what was planned
    /// and the planner's status.
    NoCertifiedPlan {
        /// What was planned (`"plan"`, `"first plan"`, `"wing-rock plan"`).
        what: String,
        /// The planner's status.
        status: PlanStatus,
    },
    /// A file could not be read, written or parsed.
    File {
        /// The file or folder.
        path: PathBuf,
        /// Why (the operating system's or the parser's words).
        reason: String,
    },
    /// The node image could not be built, started or measured (cargo, QEMU, the ELF).
    Firmware(String),
    /// The link to the node broke, or the node answered outside the protocol.
    Link(String),
    /// The controller (the firmware core in the closed loop, or the node) refused a step
    /// or a command: its words.
    Controller(String),
    /// The node runs another model than the mission's (it answered the mission's Hello
    /// with `Nack ModelMismatch`): each side's announcement (kind, id, outputs, parameters).
    ModelMismatch {
        /// What the node announced (`"?"` when it announced nothing).
        node: String,
        /// What the mission announced.
        mission: String,
    },
    /// A figure could not be drawn.
    Plot(String),
    /// An argument, id or combination the harness cannot take (the sentence names it).
    Invalid(String),
}

impl Error {
    /// A file error: the path and the reason.
    pub fn file(path: &Path, reason: impl std::fmt::Display) -> Self {
        Self::File {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }

    /// No certified `what` (`"plan"`, `"first plan"`), with the planner's status.
    pub fn no_certified_plan(what: &str, status: &PlanStatus) -> Self {
        Self::NoCertifiedPlan {
            what: what.into(),
            status: status.clone(),
        }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Planner(e) => write!(f, "{e}"),
            Self::Core(e) => write!(f, "{e}"),
            Self::NoCertifiedPlan { what, status } => {
                write!(f, "no certified {what}: {status}")
            }
            Self::ModelMismatch { node, mission } => write!(
                f,
                "the node runs another model: it announced {node}, this mission {mission} (Nack ModelMismatch)"
            ),
            Self::File { path, reason } => write!(f, "{}: {reason}", path.display()),
            Self::Firmware(why)
            | Self::Controller(why)
            | Self::Link(why)
            | Self::Plot(why)
            | Self::Invalid(why) => f.write_str(why),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Planner(e) => Some(e),
            Self::Core(e) => Some(e),
            _ => None,
        }
    }
}

impl From<host_planner::Error> for Error {
    fn from(e: host_planner::Error) -> Self {
        Self::Planner(e)
    }
}

impl From<ScenarioError> for Error {
    fn from(e: ScenarioError) -> Self {
        Self::Planner(host_planner::Error::Scenario(e))
    }
}

impl From<InputError> for Error {
    fn from(e: InputError) -> Self {
        Self::Core(e)
    }
}
