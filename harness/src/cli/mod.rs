//! The `harness` command line: one module per command, each with its arguments
//! (`Args`), a `run` that does the work and returns a report, and the report
//! ([`Report`]): whether it passed, how it prints itself, its JSON. `main.rs` only
//! dispatches.
//!
//! # Exit codes (the same for every command)
//!
//! | code | meaning |
//! |---|---|
//! | 0 | the command ran and every guarantee or target it checks held |
//! | 1 | the command ran and a guarantee or target failed (a tube violation, no certified plan, a missed firmware target, an excluded truth …) |
//! | 2 | the command could not run: bad input or usage (a scenario file with a bad key, an unknown id, conflicting options), or a file it could not read or write, or a build or measurement that could not be made |

pub mod demo;
pub mod fly;
pub mod hil;
pub mod measure_firmware;
pub mod merge;
pub mod montecarlo;
pub mod plan;
pub mod reproduce;
pub mod run;
pub mod smid_sweep;

use std::path::Path;
use std::process::ExitCode;

/// What a command found.
pub trait Report {
    /// Every guarantee or target the command checks held (exit 0, else 1).
    fn passed(&self) -> bool;
    /// The human-readable summary, on stdout.
    fn print(&self);
    /// The machine-readable summary (`--json` prints it as the last stdout line).
    fn json(&self) -> String;
}

/// Why a command could not run (exit 2): a message naming the file, key or option.
#[derive(Clone, Debug, PartialEq)]
pub struct Unusable(pub String);

impl From<String> for Unusable {
    fn from(s: String) -> Self {
        Self(s)
    }
}

impl From<crate::Error> for Unusable {
    fn from(e: crate::Error) -> Self {
        Self(e.to_string())
    }
}

impl From<&str> for Unusable {
    fn from(s: &str) -> Self {
        Self(s.into())
    }
}

/// A command's result.
pub type Outcome<R> = Result<R, Unusable>;

/// Ends a command by the exit-code policy (module docs): prints the report (and its JSON
/// with `json`), or the error on stderr.
pub fn conclude<R: Report>(outcome: Outcome<R>, json: bool) -> ExitCode {
    match outcome {
        Ok(report) => {
            report.print();
            if json {
                println!("{}", report.json());
            }
            if report.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(Unusable(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Loads and validates a scenario file (errors name the file and the key).
pub fn load_scenario(path: &Path) -> Outcome<host_planner::scenario::Scenario> {
    host_planner::scenario::Scenario::load(path).map_err(|e| Unusable(e.to_string()))
}

/// Writes `text` to `path`, creating its folder.
pub fn write_file(path: &Path, text: &str) -> Outcome<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    std::fs::write(path, text)
        .map_err(|e| Unusable(format!("cannot write {}: {e}", path.display())))
}

pub use crate::experiments::montecarlo::FloatKind;
