//! Scenario files (TOML): the model, parameter box, bounds, limits, horizon and weights of
//! a planning problem. The harness reads the same files.
//!
//! Every value is validated on load; a bad file gets a [`ScenarioError`] naming the file,
//! the key and the reason. Units are SI with angles in **radians**.

use serde::Deserialize;
use std::path::Path;

/// A scenario file's content.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// The problem: the file's one problem table.
    pub problem: Problem,
    /// How `harness run` flies the plan (sensor noise, seed, link faults); the planner
    /// ignores it.
    pub flight: Flight,
    /// The simulated truth of the host-in-the-loop runs (`harness hil`, `harness run`,
    /// `reproduce`); the planner ignores it.
    pub truth: Option<Truth>,
}

/// A scenario's problem: exactly one of the file's problem tables.
#[derive(Clone, Debug, PartialEq)]
pub enum Problem {
    /// `[wing_rock]`: wing-rock bandwidth optimisation (thesis Problems 7 and 10).
    WingRock(WingRockScenario),
    /// `[collision]`: collision-avoidance DTMPC for the drag double integrator (thesis
    /// Problems 6 and 9).
    Collision(CollisionScenario),
}

/// The file format: the problem tables as keys of their own (exactly one must be given;
/// [`Scenario::from_table`] checks it).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    description: String,
    wing_rock: Option<WingRockScenario>,
    collision: Option<CollisionScenario>,
    #[serde(default)]
    flight: Flight,
    truth: Option<Truth>,
}

/// The `[truth]` table: the true plant's parameters `θ*` of a simulated run (drag: `[C_d]`;
/// wing rock: `[a1, a2, a3, a4]`), inside the problem's box — the truth the identification
/// must never exclude.
#[derive(Clone, Debug, Deserialize, PartialEq, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// `θ*`, one value per parameter of the problem's model.
    pub theta: Vec<f64>,
    /// The true input gain `b` on every output (`B = b B̂`, so `B̃ = (b − 1) I`), within the
    /// problem's `input_gain_bound` of 1; absent: `b = 1`, the gain is as modelled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_gain: Option<f64>,
}

impl Truth {
    /// Checks the truth as the loader checks a `[truth]` table: one finite value per
    /// parameter, inside the problem's box `[lo, hi]` (a truth outside it is outside every
    /// guarantee); the error names the component.
    pub fn check(&self, lo: &[f64], hi: &[f64]) -> Result<(), crate::Error> {
        self.validate(lo, hi)
            .map_err(|(key, reason)| crate::Error::InvalidInput(format!("truth {key}: {reason}")))
    }

    /// Checks the true input gain against the problem's bound `Δ_B`: `|b − 1| ≤ Δ_B`.
    fn validate_gain(&self, delta_b: f64) -> Result<(), (String, String)> {
        let Some(b) = self.input_gain else {
            return Ok(());
        };
        finite("input_gain", b)?;
        if (b - 1.0).abs() > delta_b {
            return Err((
                "input_gain".into(),
                format!(
                    "the true gain {b} is outside the modelled 1 ± {delta_b} (input_gain_bound)"
                ),
            ));
        }
        Ok(())
    }

    fn validate(&self, lo: &[f64], hi: &[f64]) -> Result<(), (String, String)> {
        if self.theta.len() != lo.len() || lo.len() != hi.len() {
            return Err((
                "theta".into(),
                format!(
                    "{} values for a model with {} parameters",
                    self.theta.len(),
                    lo.len()
                ),
            ));
        }
        for (j, ((t, l), h)) in self.theta.iter().zip(lo).zip(hi).enumerate() {
            finite(&format!("theta[{j}]"), *t)?;
            if t < l || t > h {
                return Err((
                    format!("theta[{j}]"),
                    format!("the truth {t} is outside the box [{l}, {h}]"),
                ));
            }
        }
        Ok(())
    }
}

/// The `[flight]` table: the host-in-the-loop conditions of `harness run`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Flight {
    /// Accelerometer noise bound as a multiple of `D` (thesis Table 6.2's `N / D`).
    pub noise_over_d: f64,
    /// Seed of the disturbance phases, the sensor noise and the link faults.
    pub seed: u64,
    /// Host-link frame drop probability (both directions).
    pub drop: f64,
    /// Host-link frame corruption probability.
    pub corrupt: f64,
    /// Host-link frame duplication probability.
    pub duplicate: f64,
    /// Host-link frame delay probability.
    pub delay: f64,
}

impl Default for Flight {
    fn default() -> Self {
        Self {
            noise_over_d: 0.0,
            seed: 3,
            drop: 0.0,
            corrupt: 0.0,
            duplicate: 0.0,
            delay: 0.0,
        }
    }
}

impl Flight {
    /// Checks the conditions as the loader checks a `[flight]` table: `N/D` finite and
    /// `≥ 0`, every probability in `[0, 1]`; the error names the field.
    pub fn check(&self) -> Result<(), crate::Error> {
        self.validate()
            .map_err(|(key, reason)| crate::Error::InvalidInput(format!("{key}: {reason}")))
    }

    fn validate(&self) -> Result<(), (String, String)> {
        nonnegative("noise_over_d", self.noise_over_d)?;
        for (key, p) in [
            ("drop", self.drop),
            ("corrupt", self.corrupt),
            ("duplicate", self.duplicate),
            ("delay", self.delay),
        ] {
            nonnegative(key, p)?;
            if p > 1.0 {
                return Err((key.into(), format!("a probability must be <= 1, got {p}")));
            }
        }
        Ok(())
    }
}

/// An obstacle `‖H(r − c)‖ ≥ radius` with `H = diag(shape)`, in the space of the plan's `M`
/// position outputs: an interval (`M = 1`), a circle (`M = 2`), a sphere (`M = 3`,
/// `shape = [1, 1, 1]`) or a vertical cylinder (`M = 3`, `shape = [1, 1, 0]`, the default
/// there). A zero entry of `shape` makes the obstacle extend along that axis.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre `p_c` (m), one entry per position output.
    pub center: Vec<f64>,
    /// Radius `r_o` (m).
    pub radius: f64,
    /// Diagonal of `H`, one entry per position output (default: a vertical cylinder
    /// `[1, 1, 0]` in three outputs, all ones — an interval or a circle — in one or two).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<Vec<f64>>,
}

impl Obstacle {
    /// The diagonal of `H` ([`Obstacle::shape`] or its default for the obstacle's dimension).
    pub fn shape(&self) -> Vec<f64> {
        match &self.shape {
            Some(s) => s.clone(),
            None if self.center.len() == 3 => vec![1.0, 1.0, 0.0],
            None => vec![1.0; self.center.len()],
        }
    }

    /// `‖H(p − p_c)‖`: the distance of `p` from the obstacle's centre (or axis) in the metric
    /// of `H` (the left side of Corollary 1's `‖H(r* − p_c)‖ ≥ r_o + ‖HΩ‖`).
    pub fn distance_from_center(&self, p: &[f64]) -> f64 {
        let h = self.shape();
        (0..self.center.len())
            .map(|j| (h[j] * (p.get(j).copied().unwrap_or(0.0) - self.center[j])).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// `‖H(p − p_c)‖ − r_o`: the distance of `p` from the obstacle's surface.
    pub fn surface_distance(&self, p: &[f64]) -> f64 {
        self.distance_from_center(p) - self.radius
    }
}

/// How the planner bounds the drag model error along the nominal trajectory.
#[derive(Clone, Copy, Debug, Deserialize, serde::Serialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum UncertaintyKind {
    /// `Δ_F(x*) = θ̃ ‖ṙ*‖ |ṙ*_i|` (the thesis's state-dependent bound).
    #[default]
    StateDependent,
    /// The constant worst case over the speed range, `θ̃ ṙ_max²` (thesis Fig. 4-4's comparison).
    Constant,
}

/// Collision avoidance with the drag model (thesis Problem 6, Table 4.1; SPEC §8), for a
/// vehicle with `M` position outputs (`M = 1, 2, 3`): every per-output array has `M`
/// entries, and the number of entries of `r0` sets `M`.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CollisionScenario {
    /// Start position.
    pub r0: Vec<f64>,
    /// Final position.
    pub rf: Vec<f64>,
    /// Start velocity.
    pub v0: Vec<f64>,
    /// Final velocity.
    pub vf: Vec<f64>,
    /// Gravity (m/s²).
    pub gravity: Vec<f64>,
    /// `C_d` box lower bound.
    pub cd_lo: f64,
    /// `C_d` box upper bound.
    pub cd_hi: f64,
    /// How the model error is bounded along the trajectory.
    #[serde(default)]
    pub uncertainty: UncertaintyKind,
    /// Disturbance bound `D` per axis (m/s²).
    pub disturbance_bound: f64,
    /// Input-gain uncertainty `Δ_B` on every axis (thesis Assumption 3, SPEC §1:
    /// `B = (I + B̃)B̂`, `|B̃| ≤ Δ_B I`), in `[0, 1)`; `0` (the default) for a known gain.
    /// A fixed box: SMID widens its slabs by it and does not identify it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub input_gain_bound: f64,
    /// `η`.
    pub eta: f64,
    /// `λ`.
    pub lambda: f64,
    /// `α_lo`.
    pub alpha_lo: f64,
    /// `α_hi`.
    pub alpha_hi: f64,
    /// `v_max` of `α̇`.
    pub alpha_rate_max: f64,
    /// Fix `α` to this constant instead of optimising it (thesis Fig. 4-4).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alpha_fixed: Option<f64>,
    /// Actuator limit `u_max` on `‖u + g‖` (SPEC §9.5).
    pub u_max: f64,
    /// Speed limit `ṙ_max` per axis.
    pub speed_max: f64,
    /// `Φ(t0)` per axis.
    pub phi0: Vec<f64>,
    /// `Ω(t0)` per axis.
    pub omega0: Vec<f64>,
    /// Horizon (s).
    pub t_final: f64,
    /// Plan grid intervals.
    pub intervals: usize,
    /// Certification step (s): at least as fine as the control rate.
    pub certify_dt: f64,
    /// Effort weight `Q`.
    pub weight_effort: f64,
    /// Bandwidth weight `R`.
    pub weight_alpha: f64,
    /// Terminal bandwidth weight `R_f`.
    pub weight_alpha_final: f64,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Minimum time (thesis Problem 9): the horizon is a decision in `[t_min, t_final]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub minimum_time: Option<MinimumTime>,
    /// Receding horizon (thesis Fig. 4-3): obstacles are revealed within a sensing range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub receding_horizon: Option<RecedingHorizon>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl CollisionScenario {
    /// The number of position outputs `M` (the length of `r0`).
    pub fn outputs(&self) -> usize {
        self.r0.len()
    }
}

/// Receding-horizon settings (thesis Fig. 4-3).
#[derive(Clone, Copy, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RecedingHorizon {
    /// An obstacle becomes known when its surface is within this distance of the reference
    /// position at a plan knot (m); the planner then re-plans from that knot's state.
    pub sensing_range: f64,
}

/// Minimum-time settings (thesis Problem 9). The thesis searched downwards (§6.2.4: "solved
/// for a relaxed final time t_f which was then iteratively reduced until a solution no longer
/// existed"); here the horizon is a decision of one SCP run in `[t_min, t_final]` (SPEC §5,
/// [`crate::problems::collision::minimum_time`]).
#[derive(Clone, Copy, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MinimumTime {
    /// Least horizon considered (s).
    pub t_min: f64,
    /// The SCP stops when its convex model promises a horizon shorter by less than this (s).
    pub tolerance: f64,
    /// The SCP iteration budget of an ADTMPC re-plan
    /// ([`crate::problems::collision::adaptive_replan`]): at most this many subproblem
    /// solves, so that a re-plan's latency is bounded by about that many solves (a
    /// real-time iteration: the re-plan starts from the plan in flight, which is feasible
    /// for the smaller box, and a host in the loop refines a plan stopped by the budget with
    /// further re-plans). Absent: a re-plan runs to convergence like a first plan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replan_iterations: Option<usize>,
}

/// One minimum-jerk roll move.
#[derive(Clone, Copy, Debug, Deserialize, serde::Serialize, PartialEq)]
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
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WingRockScenario {
    /// Lower corner of the `a1..a4` box.
    pub theta_lo: [f64; 4],
    /// Upper corner of the `a1..a4` box.
    pub theta_hi: [f64; 4],
    /// Disturbance bound `D` (rad/s²).
    pub disturbance_bound: f64,
    /// Input-gain uncertainty `Δ_B` (thesis Assumption 3, SPEC §1: `B = (1 + b̃)B̂`,
    /// `|b̃| ≤ Δ_B`), in `[0, 1)`; `0` (the default) for a known gain. A fixed bound: SMID
    /// widens its slabs by it and does not identify it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub input_gain_bound: f64,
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
    /// Actuator limit `|u| ≤ u_max` on the whole command over the tube (rad/s²; absent:
    /// none), [`crate::actuator`].
    #[serde(default)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_max: Option<f64>,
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
    /// The collision problem, if that is the file's.
    pub fn collision(&self) -> Option<&CollisionScenario> {
        match &self.problem {
            Problem::Collision(c) => Some(c),
            Problem::WingRock(_) => None,
        }
    }

    /// The wing-rock problem, if that is the file's.
    pub fn wing_rock(&self) -> Option<&WingRockScenario> {
        match &self.problem {
            Problem::WingRock(w) => Some(w),
            Problem::Collision(_) => None,
        }
    }

    /// The collision problem, taken out of the scenario.
    pub fn into_collision(self) -> Option<CollisionScenario> {
        match self.problem {
            Problem::Collision(c) => Some(c),
            Problem::WingRock(_) => None,
        }
    }

    /// The wing-rock problem, taken out of the scenario.
    pub fn into_wing_rock(self) -> Option<WingRockScenario> {
        match self.problem {
            Problem::WingRock(w) => Some(w),
            Problem::Collision(_) => None,
        }
    }

    /// The scenario as the tables of its file (`name`, `description`, the problem table,
    /// `flight`, `truth`), `extends` resolved: what [`Scenario::parse`] reads back into the
    /// same scenario (a value the file left out is given its default).
    pub fn tables(&self) -> Result<toml::Table, ScenarioError> {
        let err = |e: toml::ser::Error| ScenarioError {
            file: self.name.clone(),
            key: String::new(),
            reason: format!("not representable as TOML: {e}"),
        };
        let mut t = toml::Table::new();
        t.insert("name".into(), self.name.clone().into());
        t.insert("description".into(), self.description.clone().into());
        let (key, problem) = match &self.problem {
            Problem::Collision(c) => ("collision", toml::Value::try_from(c)),
            Problem::WingRock(w) => ("wing_rock", toml::Value::try_from(w)),
        };
        t.insert(key.into(), problem.map_err(err)?);
        t.insert(
            "flight".into(),
            toml::Value::try_from(self.flight).map_err(err)?,
        );
        if let Some(truth) = &self.truth {
            t.insert("truth".into(), toml::Value::try_from(truth).map_err(err)?);
        }
        Ok(t)
    }

    /// The simulated plant's input gain `b` (`[truth].input_gain`; `1` when absent).
    pub fn input_gain_truth(&self) -> f64 {
        self.truth
            .as_ref()
            .and_then(|t| t.input_gain)
            .unwrap_or(1.0)
    }

    /// The simulated truth `θ*` (`[truth].theta`), or an error naming the missing table.
    pub fn truth(&self) -> Result<&[f64], ScenarioError> {
        self.truth_table().map(|t| t.theta.as_slice())
    }

    /// The `[truth]` table (`θ*` and the true input gain), or an error naming it.
    pub fn truth_table(&self) -> Result<&Truth, ScenarioError> {
        self.truth.as_ref().ok_or_else(|| ScenarioError {
            file: self.name.clone(),
            key: String::new(),
            reason: "no [truth] table (the simulated plant's parameters, e.g. `theta = [0.15]`)"
                .into(),
        })
    }

    /// Reads and validates a scenario file. A file may start from another one with
    /// `extends = "other.toml"` (a path relative to its own folder): its tables are merged
    /// key by key over the other file's (arrays such as obstacles are replaced whole), so a
    /// variant states only what differs.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let table = Self::merged_table(path, 0)?;
        Self::from_table(table, &file)
    }

    /// Parses and validates scenario text (`file` names it in errors; `extends` is resolved
    /// against the current folder).
    pub fn parse(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let table = Self::table_of(text, file)?;
        let table = Self::resolve_extends(table, Path::new("."), file, 0)?;
        Self::from_table(table, file)
    }

    fn table_of(text: &str, file: &str) -> Result<toml::Table, ScenarioError> {
        text.parse::<toml::Table>().map_err(|e| ScenarioError {
            file: file.into(),
            key: String::new(),
            reason: e.to_string(),
        })
    }

    fn merged_table(path: &Path, depth: usize) -> Result<toml::Table, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            key: String::new(),
            reason: format!("cannot read: {e}"),
        })?;
        let table = Self::table_of(&text, &file)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::resolve_extends(table, dir, &file, depth)
    }

    fn resolve_extends(
        mut table: toml::Table,
        dir: &Path,
        file: &str,
        depth: usize,
    ) -> Result<toml::Table, ScenarioError> {
        let Some(base) = table.remove("extends") else {
            return Ok(table);
        };
        let err = |reason: String| ScenarioError {
            file: file.into(),
            key: "extends".into(),
            reason,
        };
        let base = base
            .as_str()
            .ok_or_else(|| err("must be a file name (a string)".into()))?;
        if depth >= 8 {
            return Err(err("more than 8 levels of `extends` (a cycle?)".into()));
        }
        let mut merged = Self::merged_table(&dir.join(base), depth + 1)?;
        merge_into(&mut merged, table);
        Ok(merged)
    }

    fn from_table(table: toml::Table, file: &str) -> Result<Self, ScenarioError> {
        let err = |key: &str, reason: String| ScenarioError {
            file: file.into(),
            key: key.into(),
            reason,
        };
        let f: ScenarioFile =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let (key, reason) = keyed(&e.to_string());
                    err(&key, reason)
                })?;
        let problem = match (f.wing_rock, f.collision) {
            (Some(w), None) => Problem::WingRock(w),
            (None, Some(c)) => Problem::Collision(c),
            (Some(_), Some(_)) => {
                return Err(err(
                    "collision",
                    "one problem table per file: both [wing_rock] and [collision] given".into(),
                ))
            }
            (None, None) => {
                return Err(err(
                    "wing_rock",
                    "no problem table: expected [wing_rock] or [collision]".into(),
                ))
            }
        };
        let sc = Scenario {
            name: f.name,
            description: f.description,
            problem,
            flight: f.flight,
            truth: f.truth,
        };
        sc.validate().map_err(|(key, reason)| err(&key, reason))?;
        Ok(sc)
    }

    fn validate(&self) -> Result<(), (String, String)> {
        self.flight
            .validate()
            .map_err(|(k, r)| (format!("flight.{k}"), r))?;
        let (lo, hi, delta_b) = match &self.problem {
            Problem::WingRock(w) => {
                w.validate()
                    .map_err(|(k, r)| (format!("wing_rock.{k}"), r))?;
                (w.theta_lo.to_vec(), w.theta_hi.to_vec(), w.input_gain_bound)
            }
            Problem::Collision(c) => {
                c.validate()
                    .map_err(|(k, r)| (format!("collision.{k}"), r))?;
                (vec![c.cd_lo], vec![c.cd_hi], c.input_gain_bound)
            }
        };
        if let Some(t) = &self.truth {
            t.validate(&lo, &hi)
                .and_then(|()| t.validate_gain(delta_b))
                .map_err(|(k, r)| (format!("truth.{k}"), r))?;
        }
        Ok(())
    }
}

/// Merges `over` into `base`: tables key by key, anything else replaced.
fn merge_into(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_into(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A deserialisation message as `(dotted key, reason)`: the toml crate ends it with the
/// table's path, `in `collision.minimum_time``, which becomes the key (empty when absent).
fn keyed(message: &str) -> (String, String) {
    let message = message.trim_end();
    message
        .rsplit_once("\nin `")
        .and_then(|(reason, tail)| Some((tail.strip_suffix('`')?, reason)))
        .map_or((String::new(), message.to_string()), |(key, reason)| {
            (key.to_string(), reason.trim_end().to_string())
        })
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

/// The tube parameters both problems share, validated once: `D ≥ 0`, `η > 0`, `λ > 0`
/// (SPEC §2), and the bandwidth limits `0 < α_lo ≤ α_hi`, `v_max ≥ 0` (SPEC §3).
fn tube_parameters(
    (disturbance_bound, eta, lambda): (f64, f64, f64),
    (alpha_lo, alpha_hi, alpha_rate_max): (f64, f64, f64),
) -> Result<(), (String, String)> {
    nonnegative("disturbance_bound", disturbance_bound)?;
    positive("eta", eta)?;
    positive("lambda", lambda)?;
    positive("alpha_lo", alpha_lo)?;
    positive("alpha_hi", alpha_hi)?;
    if alpha_lo > alpha_hi {
        return Err((
            "alpha_lo".into(),
            format!("alpha_lo = {alpha_lo} is above alpha_hi = {alpha_hi}"),
        ));
    }
    nonnegative("alpha_rate_max", alpha_rate_max)
}

/// `Δ_B ∈ [0, 1)`: below 1, so the gain's sign is known and `(I − Δ_B)⁻¹` exists (SPEC §2).
fn input_gain_bound(v: f64) -> Result<(), (String, String)> {
    nonnegative("input_gain_bound", v)?;
    if v >= 1.0 {
        return Err((
            "input_gain_bound".into(),
            format!("must be below 1 (the gain's sign must be known), got {v}"),
        ));
    }
    Ok(())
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
        tube_parameters(
            (self.disturbance_bound, self.eta, self.lambda),
            (self.alpha_lo, self.alpha_hi, self.alpha_rate_max),
        )?;
        input_gain_bound(self.input_gain_bound)?;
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
        if let Some(u) = self.u_max {
            positive("u_max", u)?;
        }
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

impl CollisionScenario {
    fn validate(&self) -> Result<(), (String, String)> {
        let m = self.r0.len();
        if !(1..=3).contains(&m) {
            return Err((
                "r0".into(),
                format!("1, 2 or 3 position outputs are planned, got {m} entries"),
            ));
        }
        for (name, v) in [
            ("r0", &self.r0),
            ("rf", &self.rf),
            ("v0", &self.v0),
            ("vf", &self.vf),
            ("gravity", &self.gravity),
            ("phi0", &self.phi0),
            ("omega0", &self.omega0),
        ] {
            if v.len() != m {
                return Err((
                    name.into(),
                    format!(
                        "{} entries, but r0 has {m} (one per position output)",
                        v.len()
                    ),
                ));
            }
            for (j, x) in v.iter().enumerate() {
                finite(&format!("{name}[{j}]"), *x)?;
            }
        }
        for (j, x) in self.phi0.iter().enumerate() {
            positive(&format!("phi0[{j}]"), *x)?;
        }
        for (j, x) in self.omega0.iter().enumerate() {
            nonnegative(&format!("omega0[{j}]"), *x)?;
        }
        nonnegative("cd_lo", self.cd_lo)?;
        finite("cd_hi", self.cd_hi)?;
        if self.cd_lo > self.cd_hi {
            return Err((
                "cd_lo".into(),
                format!("cd_lo = {} is above cd_hi = {}", self.cd_lo, self.cd_hi),
            ));
        }
        input_gain_bound(self.input_gain_bound)?;
        tube_parameters(
            (self.disturbance_bound, self.eta, self.lambda),
            (self.alpha_lo, self.alpha_hi, self.alpha_rate_max),
        )?;
        if let Some(a) = self.alpha_fixed {
            positive("alpha_fixed", a)?;
            if a < self.alpha_lo || a > self.alpha_hi {
                return Err((
                    "alpha_fixed".into(),
                    format!("alpha_fixed = {a} is outside [alpha_lo, alpha_hi]"),
                ));
            }
        }
        positive("u_max", self.u_max)?;
        positive("speed_max", self.speed_max)?;
        positive("t_final", self.t_final)?;
        if self.intervals < 2 || self.intervals > 2000 {
            return Err((
                "intervals".into(),
                format!("must be in 2..=2000, got {}", self.intervals),
            ));
        }
        positive("certify_dt", self.certify_dt)?;
        if self.certify_dt > self.t_final / self.intervals as f64 {
            return Err((
                "certify_dt".into(),
                "must not be coarser than the plan grid".into(),
            ));
        }
        nonnegative("weight_effort", self.weight_effort)?;
        nonnegative("weight_alpha", self.weight_alpha)?;
        nonnegative("weight_alpha_final", self.weight_alpha_final)?;
        if let Some(mt) = self.minimum_time {
            positive("minimum_time.t_min", mt.t_min)?;
            positive("minimum_time.tolerance", mt.tolerance)?;
            if mt.replan_iterations == Some(0) {
                return Err((
                    "minimum_time.replan_iterations".into(),
                    "a re-plan needs at least one iteration".into(),
                ));
            }
            if mt.t_min >= self.t_final {
                return Err((
                    "minimum_time.t_min".into(),
                    format!(
                        "t_min = {} must be below t_final = {}",
                        mt.t_min, self.t_final
                    ),
                ));
            }
            if self.certify_dt > mt.t_min / self.intervals as f64 {
                return Err((
                    "minimum_time.t_min".into(),
                    "the plan grid at t_min would be coarser than certify_dt".into(),
                ));
            }
        }
        if let Some(r) = self.receding_horizon {
            positive("receding_horizon.sensing_range", r.sensing_range)?;
            if self.minimum_time.is_some() {
                return Err((
                    "receding_horizon".into(),
                    "cannot be combined with minimum_time".into(),
                ));
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if o.center.len() != m {
                return Err((
                    format!("obstacles[{i}].center"),
                    format!("{} entries, but r0 has {m}", o.center.len()),
                ));
            }
            let shape = o.shape();
            if shape.len() != m {
                return Err((
                    format!("obstacles[{i}].shape"),
                    format!("{} entries, but r0 has {m}", shape.len()),
                ));
            }
            for (j, (c, h)) in o.center.iter().zip(&shape).enumerate() {
                finite(&format!("obstacles[{i}].center[{j}]"), *c)?;
                nonnegative(&format!("obstacles[{i}].shape[{j}]"), *h)?;
            }
            if shape.iter().all(|h| *h == 0.0) {
                return Err((
                    format!("obstacles[{i}].shape"),
                    "all zero: the obstacle would fill the whole space".into(),
                ));
            }
            positive(&format!("obstacles[{i}].radius"), o.radius)?;
            for (name, p) in [("r0", &self.r0), ("rf", &self.rf)] {
                let d = o.distance_from_center(p);
                if d <= o.radius {
                    return Err((
                        format!("obstacles[{i}]"),
                        format!(
                            "{name} lies inside this obstacle (distance {d:.3} <= radius {})",
                            o.radius
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A scenario shipped in the repository's `scenarios/` folder, for unit tests.
#[cfg(test)]
pub(crate) fn shipped(name: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_reads_back_from_its_tables_unchanged() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut files = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|x| x != "toml") {
                continue;
            }
            let sc = Scenario::load(&path).unwrap();
            let text = toml::to_string(&sc.tables().unwrap()).unwrap();
            assert_eq!(Scenario::parse(&text, &sc.name).unwrap(), sc, "{text}");
            files += 1;
        }
        assert!(files >= 13, "{files}");
    }

    fn with_truth(file: &str, truth: &str) -> Result<Scenario, ScenarioError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios")
            .join(file);
        let text = std::fs::read_to_string(path).unwrap();
        let base = text.split("\n[truth]").next().unwrap_or_default();
        Scenario::parse(&format!("{base}\n[truth]\n{truth}\n"), file)
    }

    /// Every shipped scenario names its simulated truth, inside its box (its own or the one
    /// it extends).
    #[test]
    fn every_shipped_scenario_has_a_truth_inside_its_box() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            if path.extension().is_some_and(|x| x == "toml") {
                let sc = Scenario::load(&path).unwrap();
                assert!(sc.truth().is_ok(), "{}", path.display());
                n += 1;
            }
        }
        assert!(n >= 13);
    }

    /// A truth outside the box, of the wrong length or missing is refused with its key.
    #[test]
    fn a_truth_outside_the_box_or_of_the_wrong_length_is_refused() {
        let e = with_truth("collision-dtmpc.toml", "theta = [0.3]").unwrap_err();
        assert_eq!(e.key, "truth.theta[0]");
        assert!(e.reason.contains("outside the box [0, 0.2]"), "{e}");
        let e = with_truth("wing-rock-dtmpc.toml", "theta = [-31.2, 1.71]").unwrap_err();
        assert_eq!(e.key, "truth.theta");
        let e = with_truth("collision-dtmpc.toml", "C_d = 0.15").unwrap_err();
        assert!(e.reason.starts_with("unknown field `C_d`"), "{e}");
        assert_eq!(e.key, "truth", "the table is the key");
        let ok = with_truth("collision-dtmpc.toml", "theta = [0.2]").unwrap();
        assert_eq!(ok.truth().unwrap(), &[0.2]);
        let mut none = ok;
        none.truth = None;
        assert!(none
            .truth()
            .unwrap_err()
            .reason
            .contains("no [truth] table"));
    }
}
