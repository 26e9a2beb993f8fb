//! Why the planner refused its input: the one error type of `host-planner` (a plan that
//! cannot be certified is not an error but a [`crate::plan::PlanStatus`]).

use firmware_core::InputError;

use crate::scenario::ScenarioError;

/// What the planner could not accept. `Display` gives the sentence a command line prints.
#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// A scenario file or table was rejected (file, dotted key, reason).
    Scenario(ScenarioError),
    /// The firmware core refused a value the problem derives from its data (a box, a
    /// bound, a gain, the bandwidth limits).
    Core(InputError),
    /// Problem data out of their domain (a reference whose moves do not chain, knot times
    /// that do not increase, a bandwidth specification out of range): the sentence names
    /// the field.
    InvalidInput(String),
    /// The model does not fit the problem class (an input gain other than the identity,
    /// no bound a requested constraint needs).
    UnsupportedModel(String),
    /// The scenario lacks the table a driver needs (`"[collision.minimum_time]"`, …).
    MissingTable(&'static str),
    /// A re-plan cannot start where it was asked to (the flown plan has no certified
    /// tube, the knot is too late, the identified box is not inside the plan's).
    Replan(String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Scenario(e) => write!(f, "{e}"),
            Self::Core(e) => write!(f, "{e}"),
            Self::InvalidInput(why) | Self::UnsupportedModel(why) | Self::Replan(why) => {
                f.write_str(why)
            }
            Self::MissingTable(table) => write!(f, "the scenario has no {table} table"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Scenario(e) => Some(e),
            Self::Core(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ScenarioError> for Error {
    fn from(e: ScenarioError) -> Self {
        Self::Scenario(e)
    }
}

impl From<InputError> for Error {
    fn from(e: InputError) -> Self {
        Self::Core(e)
    }
}
