//! Sequential convex programming: the driver ([`solve`] over an [`ScpProblem`]), its
//! settings and the exponential-step linearisation shared by the problems.
//!
//! Each iteration linearises the non-convex parts about the last iterate, solves the convex
//! subproblem ([`crate::subproblem`]) inside a trust region and re-propagates the tube
//! exactly from the new decision. The wing-rock problem accepts a step only if the
//! re-propagated iterate meets `Ω ≤ φ̃_max` within `feasibility_tol`, else the longest
//! fraction of it that does (a bisection on the step); the collision problem
//! (SCvx) keeps every subproblem feasible with L1-penalised slacks and accepts a step when the
//! merit (cost + penalty × re-propagated violations) falls by at least a tenth of what the
//! convex model predicted, doubling the radius when it falls by three quarters. Both shrink
//! the radius on a rejected step and stop when the predicted improvement is below
//! `cost_tol` (relative) or the radius below `step_tol`. Both also look one iteration ahead,
//! which saves the solve that would only confirm convergence: after a step inside the trust
//! region, the next model (exact at the new iterate) cannot promise much more than the last
//! model's error there — collision: the true merit minus the predicted one; wing rock: the
//! re-propagated minus the modelled `Ω`, priced by the multipliers of `Ω ≤ φ̃_max`. Within
//! `cost_tol` of the cost, they stop. The returned plan is then
//! certified; a failed certification tightens the violated constraint where it failed (the
//! collision problem: at the two knots of each failed interval) by 1.5× the measured excess
//! and resumes. The collision problem can also make the horizon a decision (minimum time,
//! `CollisionProblem::free_final_time`).

use crate::plan::{Constraint, PlanStatus, SolverFailure};

/// SCP settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScpSettings {
    /// Iteration limit: subproblem solves over the whole run (every certification round
    /// and, with a free horizon, every polish).
    pub max_iterations: usize,
    /// Initial (and largest) trust-region radius of the collision problem: ±2ρ m on
    /// positions, ±ρ m/s on velocities, ±ρ α/α_hi on bandwidths.
    pub trust_region: f64,
    /// Initial (and largest) trust-region radius of the wing-rock problem on `α`, as a
    /// fraction of `α_hi − α_lo`. The default, the whole range, leaves the globalisation to
    /// the line search on the re-propagated `Ω`.
    pub bandwidth_trust_region: f64,
    /// Convergence: largest decision change below this …
    pub step_tol: f64,
    /// … or relative cost change below this.
    pub cost_tol: f64,
    /// A re-propagated iterate may exceed a tightened limit by this relative amount during
    /// the iterations (the linearisation error); the certified tube decides at the end.
    pub feasibility_tol: f64,
    /// Certification rounds: after a failed certification the constraint is tightened by
    /// the measured excess and the SCP resumes, at most this many times.
    pub certification_rounds: usize,
    /// Clarabel's gap (absolute and relative) and feasibility tolerance for each
    /// subproblem. The SCP's own tests are relative to `cost_tol` = `1e-2` (and
    /// `feasibility_tol`), so a subproblem solved a decade finer, `1e-3`, resolves every
    /// decision the SCP takes from it; every iterate is re-propagated, and the final plan
    /// certified, independently of the solver's accuracy. A cost change below this absolute
    /// gap is within the solver's accuracy and counts as none (wing rock, whose optimal cost
    /// may be `0`).
    pub solver_tolerance: f64,
    /// Collision planner: solve each subproblem after the first of a pattern from the last
    /// one's solution (the warm-started interior-point method of [`crate::ipm`],
    /// Clarabel when that does not converge); `false`: every subproblem by Clarabel from its
    /// own start (the reference path). The bandwidth planner always uses Clarabel alone (its
    /// two solves gain nothing warm).
    pub warm_start: bool,
}

impl Default for ScpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            trust_region: 3.0,
            bandwidth_trust_region: 1.0,
            step_tol: 1e-2,
            cost_tol: 1e-2,
            feasibility_tol: 2e-2,
            certification_rounds: 4,
            solver_tolerance: 1e-3,
            warm_start: true,
        }
    }
}

/// A problem the SCP driver ([`solve`]) can run: thesis Algorithm 1/2's loop of descents,
/// certifications and tightenings. The descent (linearise about the iterate, solve the
/// convex subproblem in a trust region, re-propagate the tube, accept or reject the step)
/// is the problem's, because the two problems globalise differently (module docs); the
/// rounds around it, the iteration budget and which iterate is returned are the driver's.
pub trait ScpProblem {
    /// A decision: the trajectory and bandwidth (collision) or the bandwidth (wing rock).
    type Iterate: Clone;
    /// What [`ScpProblem::certify`] returns: the fine-grid tube and its margins.
    type Certified;
    /// Descends from `it` until the model promises less than the tolerance, the trust
    /// region collapses or `iterations` reaches `settings.max_iterations` (the budget of
    /// the whole run, every round and polish included). `Ok(converged)`, or the status of
    /// a failed subproblem or of an iterate left violating its constraints. `it` is left
    /// ready to certify.
    fn descend(
        &mut self,
        it: &mut Self::Iterate,
        iterations: &mut usize,
        settings: &ScpSettings,
    ) -> Result<bool, PlanStatus>;
    /// The iterate's tube on the fine grid and its margins (`None`: the propagation failed).
    fn certify(&self, it: &Self::Iterate) -> Option<Self::Certified>;
    /// `Ok` when every margin holds, else the constraint with the worst margin and by how
    /// much it is exceeded.
    fn verdict(&self, cert: &Self::Certified) -> Result<(), (Constraint, f64)>;
    /// Tightens the constraints where `cert` failed, by 1.5× the excess; `false` when there
    /// is nothing to tighten (the run ends with the failed certificate).
    fn tighten(&mut self, cert: &Self::Certified) -> bool;
}

/// What an SCP run ([`solve`]) ended with.
#[derive(Clone, Debug)]
pub struct ScpOutcome<I, C> {
    /// The last certified iterate (the last iterate when none was certified).
    pub iterate: I,
    /// Its certificate (held or not), when one was computed.
    pub certified: Option<C>,
    /// How the run ended.
    pub status: PlanStatus,
    /// Subproblem solves over the whole run.
    pub iterations: usize,
}

/// The SCP driver: descend, certify; on a failed certificate tighten and resume from the
/// iterate, at most `settings.certification_rounds` times and while the iteration budget
/// lasts. A round that fails (a
/// subproblem, or an iterate left violating) returns to the last certified iterate with its
/// certificate, so a plan never pairs one iterate's tube with another's trajectory.
pub fn solve<P: ScpProblem>(
    problem: &mut P,
    mut it: P::Iterate,
    settings: &ScpSettings,
) -> ScpOutcome<P::Iterate, P::Certified> {
    let mut iterations = 0;
    let mut status = PlanStatus::IterationLimit;
    let mut last: Option<(P::Iterate, P::Certified)> = None;
    for _round in 0..=settings.certification_rounds {
        let converged = match problem.descend(&mut it, &mut iterations, settings) {
            Ok(c) => c,
            Err(s) => {
                status = s;
                break;
            }
        };
        let Some(cert) = problem.certify(&it) else {
            status = PlanStatus::SolverError {
                failure: SolverFailure::CertificationPropagation,
            };
            break;
        };
        let verdict = problem.verdict(&cert);
        let tightened = verdict.is_err() && problem.tighten(&cert);
        last = Some((it.clone(), cert));
        match verdict {
            Ok(()) => {
                status = if converged {
                    PlanStatus::Solved
                } else {
                    PlanStatus::IterationLimit
                };
                break;
            }
            Err((constraint, by)) => {
                status = PlanStatus::CertificationFailed { constraint, by };
                // Nothing to tighten, or no iteration left to descend on the tightened
                // problem (another round would certify the same iterate again).
                if !tightened || iterations >= settings.max_iterations {
                    break;
                }
            }
        }
    }
    let (iterate, certified) = match last {
        Some((i, c)) => (i, Some(c)),
        None => (it, None),
    };
    ScpOutcome {
        iterate,
        certified,
        status,
        iterations,
    }
}

/// The exponential step `f(x, a) = e^{−aΔ} x + w (1 − e^{−aΔ})/a` (SPEC §3) and its partial
/// derivatives `(f, ∂f/∂x, ∂f/∂a)`, for `a > 0`. `f` decreases in `a` for `x, w ≥ 0`.
pub fn exponential_step(x: f64, a: f64, w: f64, dt: f64) -> (f64, f64, f64) {
    let e = (-a * dt).exp();
    let g = -(-a * dt).exp_m1() / a;
    let dg = (dt * e * a - (1.0 - e)) / (a * a);
    (e * x + w * g, e, -dt * e * x + w * dg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A problem whose certificate always fails and can always be tightened, each descent
    /// one iteration: the driver certifies once per round while the budget lasts, and not
    /// again once it is spent (a round without a descent would certify the same iterate).
    #[test]
    fn a_failed_certificate_is_not_re_certified_once_the_budget_is_spent() {
        struct Failing {
            certificates: usize,
        }
        impl ScpProblem for Failing {
            type Iterate = usize;
            type Certified = ();
            fn descend(
                &mut self,
                it: &mut usize,
                iterations: &mut usize,
                settings: &ScpSettings,
            ) -> Result<bool, PlanStatus> {
                if *iterations < settings.max_iterations {
                    *iterations += 1;
                    *it += 1;
                }
                Ok(true)
            }
            fn certify(&self, _: &usize) -> Option<()> {
                Some(())
            }
            fn verdict(&self, _: &()) -> Result<(), (Constraint, f64)> {
                Err((Constraint::Velocity, 0.1))
            }
            fn tighten(&mut self, _: &()) -> bool {
                self.certificates += 1;
                true
            }
        }
        for (budget, rounds) in [(1, 1), (3, 3), (20, 5)] {
            let mut p = Failing { certificates: 0 };
            let settings = ScpSettings {
                max_iterations: budget,
                ..ScpSettings::default()
            };
            let out = solve(&mut p, 0, &settings);
            assert_eq!(p.certificates, rounds, "budget {budget}");
            assert_eq!(out.iterate, rounds, "budget {budget}");
            assert!(matches!(out.status, PlanStatus::CertificationFailed { .. }));
        }
    }

    #[test]
    fn exponential_step_derivatives_match_finite_differences() {
        let (x, a, w, dt) = (0.3, 4.0, 1.2, 0.02);
        let (f, fx, fa) = exponential_step(x, a, w, dt);
        let h = 1e-6;
        assert!(((exponential_step(x + h, a, w, dt).0 - f) / h - fx).abs() < 1e-6);
        assert!(((exponential_step(x, a + h, w, dt).0 - f) / h - fa).abs() < 1e-6);
        assert!(fa < 0.0);
    }
}
