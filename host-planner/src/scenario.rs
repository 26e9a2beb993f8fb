//! Scenario files (TOML): the model, parameter box, bounds, limits, horizon and weights of
//! a planning problem. The harness reads the same files.
//!
//! Every value is validated on load; a bad file gets a [`ScenarioError`] naming the file,
//! the key and the reason. Units are SI with angles in **radians**.

use serde::Deserialize;
use std::path::Path;

/// A scenario file's content. Exactly one problem table must be present.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Wing-rock bandwidth optimisation (thesis Problems 7 and 10).
    pub wing_rock: Option<WingRockScenario>,
}

/// One minimum-jerk roll move.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RollMove {
    /// Start time (s).
    pub t0: f64,
    /// End time (s).
    pub t1: f64,
    /// Start roll (rad).
    pub from: f64,
    /// End roll (rad).
    pub to: f64,
}

/// Wing rock, Problem 7 (DTMPC) / Problem 10 (ADTMPC with a shrunk box): optimise `α(t)`
/// for a given roll reference subject to `Ω(t) ≤ omega_max`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WingRockScenario {
    /// Lower corner of the `a1..a4` box.
    pub theta_lo: [f64; 4],
    /// Upper corner of the `a1..a4` box.
    pub theta_hi: [f64; 4],
    /// Disturbance bound `D` (rad/s²).
    pub disturbance_bound: f64,
    /// Attraction margin `η` (rad/s²).
    pub eta: f64,
    /// Sliding slope `λ` (1/s).
    pub lambda: f64,
    /// `α_lo`.
    pub alpha_lo: f64,
    /// `α_hi`.
    pub alpha_hi: f64,
    /// `v_max` (1/s²).
    pub alpha_rate_max: f64,
    /// `α(t0)`.
    pub alpha0: f64,
    /// `Φ(t0)` (rad/s).
    pub phi0: f64,
    /// `Ω(t0)` (rad).
    pub omega0: f64,
    /// Tracking-error requirement `φ̃_max` (rad).
    pub omega_max: f64,
    /// Horizon (s).
    pub t_final: f64,
    /// Plan grid step (s).
    pub dt: f64,
    /// Certification grid step (s): at least as fine as the control rate.
    pub certify_dt: f64,
    /// Bandwidth weight `R` in `Σ R (α − α_lo)² Δt`.
    pub weight_alpha: f64,
    /// The roll reference: minimum-jerk moves (rest before, hold after).
    pub reference: Vec<RollMove>,
}

/// A rejected scenario: which file, which key, why.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    /// The file (or `<string>`).
    pub file: String,
    /// The offending key (dotted path), or empty for a parse error.
    pub key: String,
    /// Why.
    pub reason: String,
}

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file, self.reason)
        } else {
            write!(f, "{}: `{}`: {}", self.file, self.key, self.reason)
        }
    }
}

impl std::error::Error for ScenarioError {}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            key: String::new(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &file)
    }
    /// Parses and validates scenario text (`file` names it in errors).
    pub fn parse(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let sc: Scenario = toml::from_str(text).map_err(|e| ScenarioError {
            file: file.into(),
            key: String::new(),
            reason: e.to_string(),
        })?;
        sc.validate().map_err(|(key, reason)| ScenarioError {
            file: file.into(),
            key,
            reason,
        })?;
        Ok(sc)
    }

    fn validate(&self) -> Result<(), (String, String)> {
        match &self.wing_rock {
            Some(w) => w.validate().map_err(|(k, r)| (format!("wing_rock.{k}"), r)),
            None => Err((
                "wing_rock".into(),
                "no problem table: expected [wing_rock]".into(),
            )),
        }
    }
}

fn finite(key: &str, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() {
        Ok(())
    } else {
        Err((key.into(), format!("must be a finite number, got {v}")))
    }
}

fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err((key.into(), format!("must be > 0, got {v}")))
    }
}

fn nonnegative(key: &str, v: f64) -> Result<(), (String, String)> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err((key.into(), format!("must be >= 0, got {v}")))
    }
}

impl WingRockScenario {
    fn validate(&self) -> Result<(), (String, String)> {
        for j in 0..4 {
            finite(&format!("theta_lo[{j}]"), self.theta_lo[j])?;
            finite(&format!("theta_hi[{j}]"), self.theta_hi[j])?;
            if self.theta_lo[j] > self.theta_hi[j] {
                return Err((
                    format!("theta_lo[{j}]"),
                    format!(
                        "lower bound {} above upper bound {}",
                        self.theta_lo[j], self.theta_hi[j]
                    ),
                ));
            }
        }
        nonnegative("disturbance_bound", self.disturbance_bound)?;
        positive("eta", self.eta)?;
        positive("lambda", self.lambda)?;
        positive("alpha_lo", self.alpha_lo)?;
        positive("alpha_hi", self.alpha_hi)?;
        if self.alpha_lo > self.alpha_hi {
            return Err((
                "alpha_lo".into(),
                format!(
                    "alpha_lo = {} is above alpha_hi = {}",
                    self.alpha_lo, self.alpha_hi
                ),
            ));
        }
        nonnegative("alpha_rate_max", self.alpha_rate_max)?;
        finite("alpha0", self.alpha0)?;
        if self.alpha0 < self.alpha_lo || self.alpha0 > self.alpha_hi {
            return Err((
                "alpha0".into(),
                format!("alpha0 = {} is outside [alpha_lo, alpha_hi]", self.alpha0),
            ));
        }
        positive("phi0", self.phi0)?;
        nonnegative("omega0", self.omega0)?;
        positive("omega_max", self.omega_max)?;
        if self.omega0 > self.omega_max {
            return Err((
                "omega0".into(),
                "the initial tube already exceeds omega_max".into(),
            ));
        }
        positive("t_final", self.t_final)?;
        positive("dt", self.dt)?;
        positive("certify_dt", self.certify_dt)?;
        if self.dt > self.t_final {
            return Err(("dt".into(), "longer than the horizon".into()));
        }
        if self.certify_dt > self.dt {
            return Err((
                "certify_dt".into(),
                "must not be coarser than the plan grid dt".into(),
            ));
        }
        if (self.t_final / self.dt) > 20_000.0 {
            return Err(("dt".into(), "more than 20000 grid points".into()));
        }
        nonnegative("weight_alpha", self.weight_alpha)?;
        let mut last = f64::NEG_INFINITY;
        let mut at = 0.0;
        for (i, m) in self.reference.iter().enumerate() {
            for (k, v) in [("t0", m.t0), ("t1", m.t1), ("from", m.from), ("to", m.to)] {
                finite(&format!("reference[{i}].{k}"), v)?;
            }
            if m.t1 <= m.t0 || m.t0 < last {
                return Err((
                    format!("reference[{i}].t0"),
                    "moves must satisfy t0 < t1 and not overlap".into(),
                ));
            }
            if (m.from - at).abs() > 1e-12 {
                return Err((
                    format!("reference[{i}].from"),
                    format!("starts at {} but the previous move ended at {at}", m.from),
                ));
            }
            last = m.t1;
            at = m.to;
        }
        Ok(())
    }
}
