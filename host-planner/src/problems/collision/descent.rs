//! The SCP descent of the collision problem (SCvx, [`crate::scp`]): the merit, one descent,
//! and the run the driver ([`crate::scp::solve`]) rounds with certifications.
//!
//! Slacks keep every subproblem feasible; a step is taken when the merit (cost +
//! [`PENALTY`] × the re-propagated iterate's violations, stated as the rows state them) falls
//! by at least a tenth of what the convex model predicted, doubling the radius when it
//! falls by three quarters. A rejected step is line-searched on the true merit before the
//! radius halves. The descent stops when the model promises less than the tolerance
//! (`cost_tol` of the merit; the horizon tolerance with a free horizon) and the iterate
//! meets its constraints — or, looking ahead, when a step inside the trust region left the
//! true merit within that tolerance of what the model predicted (the next model, exact
//! there, would promise no more).

use super::families::{cost, trust_region, Rows};
use super::horizon::FreeTime;
use super::iterate::Iterate;
use super::layout::Layout;
use super::{certify::Certified, CollisionProblem, PENALTY, V};
use crate::plan::{Constraint, Infeasibility, PlanStatus, SolverFailure};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::scp::{ScpProblem, ScpSettings};
use crate::subproblem::{SolveFailure, SolverCache, Subproblem};

/// An iterate's re-propagated tube and its merit (cost + penalty × violations).
pub(super) struct Evaluated<const M: usize> {
    pub(super) phi: Vec<V<M>>,
    pub(super) omega: Vec<V<M>>,
    pub(super) violation: f64,
    pub(super) merit: f64,
}

/// The state of an SCP run between descents: the trust-region radius and whether the
/// iterate meets the subproblem's linear rows.
pub(super) struct Descent {
    pub(super) rho: f64,
    pub(super) on_rows: bool,
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// The subproblem linearised about `it` (with its re-propagated tube) in the trust
    /// region of radius `rho`: the cost and the constraint families, in turn.
    pub(super) fn subproblem(
        &self,
        it: &Iterate<M>,
        tube: (&[V<M>], &[V<M>]),
        rho: f64,
    ) -> Subproblem {
        let lay = self.layout(it.r.len());
        let rows = Rows::new(self, &lay, it, tube, rho);
        let mut sp = Subproblem::new(lay.columns());
        rows.cost(&mut sp);
        rows.horizon(&mut sp);
        rows.bandwidth(&mut sp);
        rows.trust_region(&mut sp);
        rows.speed(&mut sp);
        rows.tube(&mut sp);
        rows.dynamics(&mut sp);
        rows.actuator(&mut sp);
        rows.obstacles(&mut sp);
        rows.slacks(&mut sp);
        sp
    }

    /// The subproblem's columns for `knots` knots.
    pub(super) fn layout(&self, knots: usize) -> Layout {
        Layout::new(
            M,
            knots,
            self.obstacles.len(),
            self.unc.has_input_gain_uncertainty() && self.model_error_bound.is_none(),
            self.free_time.is_some(),
        )
    }

    /// Violations of knot `k`'s tightened constraints by a (re-propagated) iterate, exactly
    /// as the subproblem states them: `[speed, actuator, Σ obstacles]` (positive parts).
    pub(super) fn knot_violations(
        &self,
        it: &Iterate<M>,
        tube: (&[V<M>], &[V<M>]),
        k: usize,
    ) -> [f64; 3] {
        [
            self.speed_violation(it, tube, k).max(0.0),
            self.actuator_violation(it, tube, k),
            self.obstacle_violation(it, tube.1, k),
        ]
    }

    /// Sum over knots of [`Self::knot_violations`], plus the dynamics defect (the merit's
    /// penalty).
    fn violation_sum(&self, it: &Iterate<M>, tube: (&[V<M>], &[V<M>])) -> f64 {
        (0..it.r.len())
            .map(|k| self.knot_violations(it, tube, k).iter().sum::<f64>())
            .sum::<f64>()
            + it.dynamics_defect()
    }

    /// The true merit of an iterate: its tube propagated, its violations summed, priced.
    pub(super) fn evaluate(&self, it: &Iterate<M>) -> Evaluated<M> {
        let (phi, omega) = super::families::tube::propagate(self, it);
        let violation = self.violation_sum(it, (&phi, &omega));
        let merit = cost::cost(self, it) + PENALTY * violation;
        Evaluated {
            phi,
            omega,
            violation,
            merit,
        }
    }

    /// The iterate of a subproblem solution linearised about `lin` (its knot spacing, unless
    /// the horizon is free; the bandwidth clamped to its range).
    pub(super) fn read(&self, x: &[f64], lin: &Iterate<M>) -> Iterate<M> {
        let n1 = lin.r.len();
        let lay = self.layout(n1);
        let get =
            |k: usize, col: &dyn Fn(usize, usize) -> usize| V::<M>::from_fn(|i, _| x[col(k, i)]);
        let sc = &self.sc;
        Iterate {
            r: (0..n1)
                .map(|k| get(k, &|k, i| lay.position(k, i)))
                .collect(),
            v: (0..n1)
                .map(|k| get(k, &|k, i| lay.velocity(k, i)))
                .collect(),
            a: (0..n1)
                .map(|k| get(k, &|k, i| lay.acceleration(k, i)))
                .collect(),
            alpha: (0..n1)
                .map(|k| get(k, &|k, i| lay.alpha(k, i)).map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi)))
                .collect(),
            dt: match (self.free_time, lay.time(0)) {
                (Some(ft), Some(t)) => x[t].clamp(ft.dt_lo, ft.dt_hi),
                _ => lin.dt,
            },
        }
    }

    /// With a free horizon, the spline through an iterate's positions at its own knot
    /// spacing ([`Iterate::consistent`]). The subproblem linearises the dynamics in `Δt`, so
    /// a step that shortens the horizon by a fraction `δ` keeps velocities a fraction `δ²`
    /// too slow for its path; summed along the path that defect is metres for a 15 % step
    /// (0.56 m on `adtmpc-min-time`), and the merit rejected every such step. Re-derived,
    /// the same path flies at the velocities its spacing needs. Unchanged at a fixed horizon.
    fn retimed(&self, it: Iterate<M>) -> Iterate<M> {
        if self.free_time.is_none() {
            return it;
        }
        it.consistent(self.start.is_some())
    }

    /// Whether `it` meets the subproblem's linear equality rows, so that a line search
    /// between it and a subproblem solution stays on them: the dynamics (defect ≤ `1e-9`),
    /// the boundary positions and velocities, a fixed bandwidth, and for a continued plan
    /// the fixed first acceleration and bandwidth (within `1e-6`: a subproblem solution
    /// meets its equality rows to the solver's accuracy, not exactly).
    pub(super) fn on_rows(&self, it: &Iterate<M>) -> bool {
        let last = it.r.len() - 1;
        let near = |x: &V<M>, y: &V<M>| (x - y).abs().max() <= 1e-6;
        let started = self
            .start
            .is_none_or(|(alpha, accel)| near(&it.a[0], &accel) && near(&it.alpha[0], &alpha));
        let fixed = self
            .sc
            .alpha_fixed
            .is_none_or(|a| it.alpha.iter().all(|x| near(x, &V::repeat(a))));
        started
            && fixed
            && near(&it.r[0], &self.r0)
            && near(&it.v[0], &self.v0)
            && near(&it.r[last], &self.rf)
            && near(&it.v[last], &self.vf)
            && it.dynamics_defect() <= 1e-9
    }

    /// One SCP descent (SCvx) from `iterate` until the model promises less than the
    /// tolerance, the trust region collapses or the run's iteration budget
    /// (`max_iterations`) is spent. `Ok(converged)`, or the status of a failed subproblem or
    /// of an iterate left violating its constraints. With `project` the first step is taken
    /// whatever it gains: it lands the iterate on the subproblem's linear rows (the polish
    /// after a free-horizon descent, whose iterate has a dynamics defect).
    pub(super) fn descend(
        &self,
        iterate: &mut Iterate<M>,
        iterations: &mut usize,
        st: &mut Descent,
        settings: &ScpSettings,
        cache: &mut SolverCache,
        mut project: bool,
    ) -> Result<bool, PlanStatus> {
        let mut cur = self.evaluate(iterate);
        let mut converged = false;
        // The stop tolerance on the merit: relative to the cost at a fixed horizon, the
        // scenario's horizon tolerance (s) with a free one.
        let tolerance = |merit: f64| match self.free_time {
            Some(ft) => ft.tolerance,
            None => settings.cost_tol * merit.abs().max(1.0),
        };
        let lay = self.layout(iterate.r.len());
        while *iterations < settings.max_iterations {
            *iterations += 1;
            let it = &*iterate;
            let sp = self.subproblem(it, (&cur.phi, &cur.omega), st.rho);
            let sol = match sp.solve_reusing(settings.solver_tolerance, cache) {
                Ok(s) => s,
                Err(SolveFailure::Infeasible) => {
                    return Err(PlanStatus::Infeasible {
                        binding: self.binding_guess(it, (&cur.phi, &cur.omega)),
                    })
                }
                Err(e) => {
                    return Err(PlanStatus::SolverError {
                        failure: SolverFailure::Subproblem(e),
                    })
                }
            };
            let predicted = cost::model_merit(self, &lay, &sol.x, it);
            let new = self.retimed(self.read(&sol.x, it));
            let next = self.evaluate(&new);
            let (merit, actual) = (cur.merit, next.merit);
            let expected = merit - predicted;
            if std::mem::take(&mut project) {
                st.on_rows = true;
                *iterate = new;
                cur = next;
                continue;
            }
            // Stop when the model promises little — unless the iterate still violates a
            // constraint the model can still reduce (the penalty part of a small merit gain
            // may be a real violation). A model that keeps most of the violation itself has
            // reached a stationary point of the penalised problem: stop there too (an
            // infeasible horizon ends instead of creeping to the iteration limit).
            let small = expected <= tolerance(merit);
            let violating = cur.violation > 0.1 * settings.feasibility_tol;
            let model_violation = cost::model_violation(&lay, &sol.x, it.r.len());
            let stuck = model_violation >= 0.5 * cur.violation;
            if expected <= 1e-9 * merit.abs().max(1.0) || (small && (!violating || stuck)) {
                converged = true;
                break;
            }
            let ratio = (merit - actual) / expected;
            if ratio < 0.1 {
                st.rho *= 0.5;
                // Before another solve, a line search on the step: the true merit at
                // fractions of it costs a propagation each, not a solve. Accept the first
                // that gains a tenth of its share of the predicted decrease.
                let taus: &[f64] = if st.on_rows {
                    &[0.75, 0.5, 0.25, 0.125]
                } else {
                    &[]
                };
                let searched = taus.iter().find_map(|&tau| {
                    let cand = self.retimed(iterate.towards(&new, tau));
                    let ev = self.evaluate(&cand);
                    ((merit - ev.merit) >= 0.1 * tau * expected).then_some((cand, ev))
                });
                let Some((cand, ev)) = searched else {
                    if st.rho < settings.step_tol {
                        converged = true;
                        break;
                    }
                    continue;
                };
                *iterate = cand;
                cur = ev;
                continue;
            }
            // Whether the step stayed inside the trust region (the model's own optimum).
            let inside = trust_region::fraction(self, iterate, &new, st.rho) < 0.99;
            if ratio > 0.75 {
                st.rho = (2.0 * st.rho).min(settings.trust_region);
            }
            st.on_rows = true;
            *iterate = new;
            cur = next;
            // Look ahead: the model linearised here is exact here, so when the last one, at
            // its own optimum inside the trust region, already matched the true merit here
            // within the tolerance, the next would promise no more than that — stop without
            // the solve that would show it (same test as `small` above, with the violation
            // gone).
            let matched = (actual - predicted).abs() <= tolerance(actual);
            if inside && matched && cur.violation <= 0.1 * settings.feasibility_tol {
                converged = true;
                break;
            }
        }
        if cur.violation > settings.feasibility_tol {
            return Err(PlanStatus::Infeasible {
                binding: self.binding_guess(iterate, (&cur.phi, &cur.omega)),
            });
        }
        Ok(converged)
    }

    /// Each constraint family's violation summed over the knots of an iterate (the
    /// largest is binding).
    pub(super) fn binding_guess(&self, it: &Iterate<M>, tube: (&[V<M>], &[V<M>])) -> Infeasibility {
        let mut total = [0.0; 3];
        for k in 0..it.r.len() {
            for (t, v) in total.iter_mut().zip(self.knot_violations(it, tube, k)) {
                *t += v;
            }
        }
        let families = [
            Constraint::Velocity,
            Constraint::Actuator,
            Constraint::Obstacle,
        ];
        Infeasibility::LastIterate {
            violations: families.into_iter().zip(total).collect(),
        }
    }
}

/// A collision SCP run for the driver ([`crate::scp::solve`]): the problem, the descent's
/// state and one Clarabel solver per pattern (free horizon, pinned horizon) for the whole
/// run, updated in place.
pub(super) struct CollisionRun<'a, Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> {
    pub(super) problem: &'a mut CollisionProblem<Mo, M, P>,
    pub(super) st: Descent,
    pub(super) caches: [SolverCache; 2],
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> ScpProblem
    for CollisionRun<'_, Mo, M, P>
{
    type Iterate = Iterate<M>;
    type Certified = Certified<M>;

    /// A round: one descent; with a free horizon ([`CollisionProblem::free_final_time`])
    /// then the polish at the horizon found — skipped after a converged descent when it
    /// could not step ([`CollisionProblem::polish_would_stop`]) or when the iteration budget
    /// is spent (it could not solve; the round counts as converged, the certificate
    /// decides); the knots made exactly consistent.
    fn descend(
        &mut self,
        it: &mut Iterate<M>,
        iterations: &mut usize,
        settings: &ScpSettings,
    ) -> Result<bool, PlanStatus> {
        let p = &mut *self.problem;
        let mut converged = p.descend(
            it,
            iterations,
            &mut self.st,
            settings,
            &mut self.caches[0],
            false,
        )?;
        let spent = *iterations >= settings.max_iterations;
        let project = it.dynamics_defect() > 1e-9;
        let polish = p.free_time.filter(|&ft| {
            !(converged && (spent || (!project && p.polish_would_stop(it, ft, settings))))
        });
        if let Some(ft) = polish {
            // The polish at the horizon found: the knot spacing pinned (an equality row),
            // so the dynamics rows are exact. Every free-horizon candidate is re-timed,
            // so the iterate normally has no defect; if it has one (a failed re-timing),
            // the first step is taken whatever it gains, to land on the rows. The cost
            // keeps its scale (horizon + 1 % of the scenario's): at the least horizon
            // there is no room to trade violation for effort, and the scenario's own
            // cost did (`collision-fixed-alpha` became infeasible). So the polish
            // cleans up violations; it does not optimise effort.
            let before = it.clone();
            p.free_time = Some(FreeTime {
                dt_lo: it.dt,
                dt_hi: it.dt,
                ..ft
            });
            let polished = p.descend(
                it,
                iterations,
                &mut self.st,
                settings,
                &mut self.caches[1],
                project,
            );
            p.free_time = Some(ft);
            converged = match polished {
                Ok(c) => c,
                // A polish that ends violating: keep the free-horizon iterate if it was
                // consistent (the certificate decides), else report the failure.
                Err(_) if !project => {
                    *it = before;
                    false
                }
                Err(s) => return Err(s),
            };
        }
        // The certificate is of the spline through the knots, which is only the plan if
        // the knots are consistent (the solver leaves its tolerance in the rows).
        *it = it.clone().consistent(p.start.is_some());
        Ok(converged)
    }

    fn certify(&self, it: &Iterate<M>) -> Option<Certified<M>> {
        self.problem.certify(it)
    }

    fn verdict(&self, cert: &Certified<M>) -> Result<(), (Constraint, f64)> {
        let m = cert.margins;
        if m.hold() {
            return Ok(());
        }
        let worst = [
            (Constraint::Obstacle, m.obstacle),
            (Constraint::Velocity, m.velocity),
            (Constraint::Actuator, m.actuator),
            (Constraint::Bandwidth, m.bandwidth),
        ]
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((Constraint::Obstacle, 0.0));
        Err((worst.0, -worst.1))
    }

    /// What failed, where it failed ([`super::certify::Tightening`]). A bandwidth failure is
    /// the plan's own bounds: nothing to tighten.
    fn tighten(&mut self, cert: &Certified<M>) -> bool {
        cert.margins.bandwidth >= 0.0 && self.problem.tightening.tighten(&cert.intervals)
    }
}
