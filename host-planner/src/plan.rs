//! The planner's output: the nominal trajectory, feedforward, bandwidth and a **certified**
//! tube, with the model it was computed with.

use serde::Serialize;

use crate::subproblem::SolveFailure;

/// A family of constraints a certificate checks (its JSON name is the snake-case variant,
/// e.g. `"omega_max"`; those names are an interface: `summary.json`'s
/// `certificate_margins` and `binding_constraint`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// Corollary 1: the tube clears every obstacle, `‖H(r* − p_c)‖ ≥ r_o + ‖HΩ‖`.
    Obstacle,
    /// Corollary 2: `|ṙ*_i| + Φ_i + λΩ_i ≤ ṙ_max`.
    Velocity,
    /// The actuator limit on the whole command over the tube (SPEC §4).
    Actuator,
    /// The bandwidth's range and rate (collision problem).
    Bandwidth,
    /// The requirement `Ω(t) ≤ Ω_max` (bandwidth problem).
    OmegaMax,
    /// `|dα/dt| ≤ v_max` (bandwidth problem).
    AlphaRate,
    /// `α ∈ [α_lo, α_hi]` (bandwidth problem).
    AlphaRange,
}

impl Constraint {
    /// The name used in files and messages (`"omega_max"`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::Obstacle => "obstacle",
            Self::Velocity => "velocity",
            Self::Actuator => "actuator",
            Self::Bandwidth => "bandwidth",
            Self::OmegaMax => "omega_max",
            Self::AlphaRate => "alpha_rate",
            Self::AlphaRange => "alpha_range",
        }
    }
}

impl std::fmt::Display for Constraint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Outcome of a planning run.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlanStatus {
    /// Converged and certified.
    Solved,
    /// The SCP stopped at its iteration limit; the last iterate is certified.
    IterationLimit,
    /// A convex subproblem was infeasible, or the SCP ended outside the constraints;
    /// `binding` says which constraint family could not be met and by how much
    /// (serialised as its sentence, [`Infeasibility`]'s `Display`).
    Infeasible {
        /// What could not be met.
        #[serde(serialize_with = "as_sentence")]
        binding: Infeasibility,
    },
    /// The optimised plan failed certification: `constraint` exceeded its limit by `by`.
    CertificationFailed {
        /// The constraint.
        constraint: Constraint,
        /// By how much (in the constraint's units).
        by: f64,
    },
    /// The solver failed for another reason (serialised as `message`, the failure's
    /// sentence).
    SolverError {
        /// What failed, with the solver's own status where it gave one.
        #[serde(rename = "message", serialize_with = "as_sentence")]
        failure: SolverFailure,
    },
}

/// Why no plan satisfies the constraints (the payload of [`PlanStatus::Infeasible`]).
#[derive(Clone, Debug, PartialEq)]
pub enum Infeasibility {
    /// The SCP could not bring its iterate inside the tightened constraints (collision
    /// problem): each family's violation summed over the knots of the last iterate; the
    /// largest is binding.
    LastIterate {
        /// `(family, summed violation)`, in the order velocity, actuator, obstacle.
        violations: Vec<(Constraint, f64)>,
    },
    /// The bandwidth subproblem is infeasible at its widest trust region: `Ω ≤ cap` cannot
    /// be reached with `α ≤ α_hi` (SPEC §3, Problem 5), together with the command bound
    /// when the problem carries one (linearised about the iterate).
    OmegaUnreachable {
        /// `Ω_max` per output.
        omega_cap: Vec<f64>,
        /// `α_hi`.
        alpha_hi: f64,
        /// The command bound per output, when it was imposed as well.
        command_bound: Option<Vec<f64>>,
    },
}

impl Infeasibility {
    /// The constraint family that binds.
    pub fn binding(&self) -> Constraint {
        match self {
            Self::LastIterate { violations } => violations
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(Constraint::Velocity, |(c, _)| *c),
            Self::OmegaUnreachable { .. } => Constraint::OmegaMax,
        }
    }
}

impl std::fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        match self {
            Self::LastIterate { violations } => {
                let limit = |c: Constraint| match c {
                    Constraint::Velocity => "velocity (speed_max)",
                    Constraint::Actuator => "actuator (u_max)",
                    other => other.name(),
                };
                let short = |c: Constraint| match c {
                    Constraint::Velocity => "speed",
                    Constraint::Obstacle => "obstacles",
                    other => other.name(),
                };
                let binding = self.binding();
                let worst = violations
                    .iter()
                    .find(|(c, _)| *c == binding)
                    .map_or(0.0, |(_, v)| *v);
                let each = violations
                    .iter()
                    .map(|(c, v)| format!("{} {v:.3}", short(*c)))
                    .collect::<Vec<_>>()
                    .join(", ");
                write!(
                    f,
                    "{} (summed violation at the last iterate {worst:.3}; {each})",
                    limit(binding)
                )
            }
            Self::OmegaUnreachable {
                omega_cap,
                alpha_hi,
                command_bound: None,
            } => write!(
                f,
                "omega_max: Omega <= {} is unreachable within alpha <= {alpha_hi}",
                list(omega_cap)
            ),
            Self::OmegaUnreachable {
                omega_cap,
                alpha_hi,
                command_bound: Some(u),
            } => write!(
                f,
                "omega_max and u_max: Omega <= {} within alpha <= {alpha_hi} and the command bound <= {} do not hold together (linearised about the iterate)",
                list(omega_cap),
                list(u)
            ),
        }
    }
}

/// Why the solver gave no plan, other than infeasibility (the payload of
/// [`PlanStatus::SolverError`]).
#[derive(Clone, Debug, PartialEq)]
pub enum SolverFailure {
    /// A convex subproblem failed: Clarabel's own status, or data it could not take.
    Subproblem(SolveFailure),
    /// Propagating the tube of a plan for its certificate gave no finite tube.
    CertificationPropagation,
}

impl std::fmt::Display for SolverFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Subproblem(e) => write!(f, "{e}"),
            Self::CertificationPropagation => f.write_str("certification propagation failed"),
        }
    }
}

/// Serialises a value as its `Display` sentence (the JSON form of the typed payloads).
fn as_sentence<T: std::fmt::Display, S: serde::Serializer>(
    value: &T,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.collect_str(value)
}

impl std::fmt::Display for PlanStatus {
    /// The status as a sentence (`infeasible: velocity (speed_max) (summed violation …)`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Solved => f.write_str("solved"),
            Self::IterationLimit => f.write_str("iteration limit"),
            Self::Infeasible { binding } => write!(f, "infeasible: {binding}"),
            Self::CertificationFailed { constraint, by } => {
                write!(f, "certification failed: {constraint} exceeded by {by}")
            }
            Self::SolverError { failure } => write!(f, "solver error: {failure}"),
        }
    }
}

impl PlanStatus {
    /// `true` for a plan that can be flown (solved or iteration-limited, and certified).
    pub fn is_usable(&self) -> bool {
        matches!(self, PlanStatus::Solved | PlanStatus::IterationLimit)
    }
}

/// One output's trajectory on the plan grid.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct OutputPlan {
    /// `y*`.
    pub y: Vec<f64>,
    /// `ẏ*`.
    pub ydot: Vec<f64>,
    /// `ÿ*`.
    pub yddot: Vec<f64>,
    /// Feedforward `u*` (nominal model).
    pub u: Vec<f64>,
    /// Bandwidth `α`.
    pub alpha: Vec<f64>,
    /// Bandwidth rate `v = dα/dt` (per interval; last entry repeats).
    pub v: Vec<f64>,
    /// Certified boundary-layer thickness `Φ` at the grid points.
    pub phi: Vec<f64>,
    /// Certified tracking-error bound `Ω` at the grid points.
    pub omega: Vec<f64>,
    /// Largest certified `Φ` on the fine grid from each grid point to the next (the last
    /// entry is `Φ` at the last point). Between knots the certified tube can rise above
    /// both neighbouring knot values; these are what the certificate checks.
    pub phi_max: Vec<f64>,
    /// Largest certified `Ω` from each grid point to the next (last entry: the last `Ω`).
    pub omega_max: Vec<f64>,
}

/// The model a plan was computed with (SPEC §7: plan and model switch together).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlanModel {
    /// `θ̂`.
    pub theta_hat: Vec<f64>,
    /// `θ̃` (half widths).
    pub theta_tilde: Vec<f64>,
    /// `D` per output.
    pub disturbance: Vec<f64>,
    /// `η` per output.
    pub eta: Vec<f64>,
    /// `λ` per output.
    pub lambda: Vec<f64>,
    /// `Δ_B`, the input-gain uncertainty bound (row `i` is output `i`'s; all zero for a
    /// known gain): what the tube's forcing and `ū_fb` were computed with (SPEC §2).
    pub input_gain: Vec<Vec<f64>>,
}

impl PlanModel {
    /// The model of a plan made with `unc` and `gains`.
    pub fn of<const M: usize, const P: usize>(
        unc: &firmware_core::model::Uncertainty<f64, M, P>,
        gains: &firmware_core::boundary_layer::SlidingGains<f64, M>,
    ) -> Self {
        let list = |v: &nalgebra::SVector<f64, M>| v.iter().copied().collect();
        Self {
            theta_hat: unc.theta.estimate().iter().copied().collect(),
            theta_tilde: unc.theta.half_width().iter().copied().collect(),
            disturbance: list(&unc.disturbance),
            eta: list(gains.eta()),
            lambda: list(gains.lambda()),
            input_gain: unc
                .input_gain
                .row_iter()
                .map(|r| r.iter().copied().collect())
                .collect(),
        }
    }
}

/// What certification checked, on a grid at least as fine as the control rate.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Certificate {
    /// `true` when every tightened constraint holds on the certified tube.
    pub certified: bool,
    /// Fine-grid step used (s).
    pub fine_dt: f64,
    /// Fine-grid points checked.
    pub points: usize,
    /// Per checked constraint: its family, worst margin (limit − value; `≥ 0` holds).
    pub margins: Vec<(Constraint, f64)>,
}

impl Certificate {
    /// The constraint with the smallest margin.
    pub fn binding(&self) -> Option<&(Constraint, f64)> {
        self.margins.iter().min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// How a plan's subproblems were solved ([`crate::subproblem::Subproblem::solve_reusing`]):
/// by Clarabel from its own start, or warm by [`crate::ipm`] from the last subproblem's
/// solution (the collision planner with [`crate::scp::ScpSettings::warm_start`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SolveCounts {
    /// Subproblems solved by Clarabel (from its own start).
    pub clarabel: usize,
    /// Subproblems solved warm.
    pub warm: usize,
    /// Warm attempts given up (each subproblem then solved by Clarabel, counted above).
    pub warm_abandoned: usize,
    /// Interior-point iterations over every solve, the abandoned attempts' included.
    pub interior_point_iterations: usize,
}

impl std::ops::Add for SolveCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            clarabel: self.clarabel + o.clarabel,
            warm: self.warm + o.warm,
            warm_abandoned: self.warm_abandoned + o.warm_abandoned,
            interior_point_iterations: self.interior_point_iterations + o.interior_point_iterations,
        }
    }
}

/// A plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plan {
    /// Grid times.
    pub t: Vec<f64>,
    /// Per output.
    pub outputs: Vec<OutputPlan>,
    /// The model.
    pub model: PlanModel,
    /// `Φ(t0)` per output.
    pub phi0: Vec<f64>,
    /// `Ω(t0)` per output.
    pub omega0: Vec<f64>,
    /// Outcome.
    pub status: PlanStatus,
    /// SCP iterations.
    pub scp_iterations: usize,
    /// How its subproblems were solved.
    pub solves: SolveCounts,
    /// Wall time of the solve (ms).
    pub solve_ms: f64,
    /// Final cost.
    pub cost: f64,
    /// Certification.
    pub certificate: Certificate,
}

impl Plan {
    /// Mean `α` over all outputs and grid points.
    pub fn mean_alpha(&self) -> f64 {
        let (sum, n) = self
            .outputs
            .iter()
            .flat_map(|o| o.alpha.iter())
            .fold((0.0, 0usize), |(s, n), a| (s + a, n + 1));
        if n == 0 {
            0.0
        } else {
            sum / n as f64
        }
    }
    /// Largest certified `Ω` over all outputs and the whole horizon, between knots included
    /// (the interval maxima; the knot values for a plan without them).
    pub fn max_omega(&self) -> f64 {
        self.outputs
            .iter()
            .flat_map(|o| o.omega.iter().chain(&o.omega_max))
            .fold(0.0, |a, b| a.max(*b))
    }
    /// The plan's `α(t)` as a profile to fly (linear between knots, as the node
    /// interpolates a streamed plan): for the closed-loop runner, with `M` the plan's
    /// output count.
    pub fn bandwidth_profile<const M: usize>(
        &self,
    ) -> Result<crate::trajectory::PiecewiseLinearAlpha<M>, crate::Error> {
        if self.outputs.len() != M || self.outputs.iter().any(|o| o.alpha.len() != self.t.len()) {
            return Err(crate::Error::InvalidInput(format!(
                "the plan has {} outputs with {} knots; asked for {M}",
                self.outputs.len(),
                self.t.len()
            )));
        }
        let alpha = (0..self.t.len())
            .map(|k| nalgebra::SVector::from_fn(|i, _| self.outputs[i].alpha[k]))
            .collect();
        crate::trajectory::PiecewiseLinearAlpha::new(self.t.clone(), alpha)
    }
}

#[cfg(test)]
mod status_json {
    use super::*;

    /// `summary.json` shows typed statuses by their sentences; these pin them.
    #[test]
    fn statuses_serialise_as_their_sentences() {
        let infeasible = PlanStatus::Infeasible {
            binding: Infeasibility::LastIterate {
                violations: vec![
                    (Constraint::Velocity, 0.25),
                    (Constraint::Actuator, 1.5),
                    (Constraint::Obstacle, 0.0),
                ],
            },
        };
        assert_eq!(
            serde_json::to_string(&infeasible).unwrap(),
            r#"{"kind":"infeasible","binding":"actuator (u_max) (summed violation at the last iterate 1.500; speed 0.250, actuator 1.500, obstacles 0.000)"}"#
        );
        let unreachable = PlanStatus::Infeasible {
            binding: Infeasibility::OmegaUnreachable {
                omega_cap: vec![0.02],
                alpha_hi: 10.0,
                command_bound: None,
            },
        };
        assert_eq!(
            serde_json::to_value(&unreachable).unwrap()["binding"],
            "omega_max: Omega <= 0.020000 is unreachable within alpha <= 10"
        );
        let solver = PlanStatus::SolverError {
            failure: SolverFailure::Subproblem(SolveFailure::Solver(
                clarabel::solver::SolverStatus::MaxIterations,
            )),
        };
        assert_eq!(
            serde_json::to_string(&solver).unwrap(),
            r#"{"kind":"solver_error","message":"Clarabel stopped with status MaxIterations"}"#
        );
        assert_eq!(
            solver.to_string(),
            "solver error: Clarabel stopped with status MaxIterations"
        );
    }
}
