//! Bandwidth optimisation for any one-output model (thesis Problem 7; Problem 10 is the same
//! with the box SMID returned): [`BandwidthProblem`] over a [`Model`] and a reference
//! [`Trajectory`]; wing rock ([`super::wing_rock`]) is one instance. The reference `y*(t)` is
//! given; the decision is `α` on the plan grid.
//!
//! ```text
//! min  Σ_k R (α_k − α_lo)² Δt
//! s.t. Φ_{k+1} ≥ f(Φ_k, α_k), Φ_{k+1} ≥ f(Φ_k, α_{k+1})       (sound step with α_min, SPEC §3)
//!      Ω_{k+1} ≥ e^{−λΔt} Ω_k + (1 − e^{−λΔt})/λ · Φ_j, j ∈ {k, k+1}
//!      Ω_k ≤ Ω_max (tightened after a failed certification),  α ∈ [α_lo, α_hi],
//!      |α_{k+1} − α_k| ≤ v_max Δt,  α_0, Φ_0, Ω_0 given
//! ```
//!
//! with `f(x, a) = e^{−aΔt}x + w̄_k (1 − e^{−aΔt})/a` and `w̄_k` the sound forcing bound of
//! the interval (`Σ|θ̃_i||φ_i(x*)| + D + η` over the reference box, SPEC §9.3). `f` is
//! linearised in `(Φ_k, α)` about the last iterate (SCP); the returned tube is certified on
//! the fine grid ([`crate::certify`]). The SCP starts from the least constant bandwidth level
//! that meets `Ω_max` ([`BandwidthProblem::solve`]); its trust region on `α` is the whole range
//! by default, and a step whose re-propagated `Ω` overshoots is cut back to the longest
//! fraction that does not (bisection) before the next solve. It stops when the step or the
//! cost change is within tolerance, or when the linearisation error left at an accepted step
//! (re-propagated minus modelled `Ω`), priced by the multipliers of the `Ω ≤ Ω_max` rows, is
//! within the cost tolerance: that price is a first-order estimate of what the next solve
//! would change, so the solve is saved.

use crate::actuator::command_bound;
use crate::certify::{certify_tube, forcing_over, CertifiedTube};
use crate::plan::{Certificate, OutputPlan, Plan, PlanModel, PlanStatus};
use crate::scp::{self, exponential_step, ScpProblem, ScpSettings};
use crate::subproblem::{SolveFailure, SolverCache, Subproblem};
use crate::trajectory::Trajectory;
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{nominal_drift, Model, ParamBox, Uncertainty};
use firmware_core::reference::ReferenceBounds;
use firmware_core::tube::BandwidthLimits;
use nalgebra::{SVector, Vector1};

/// The subproblem's index of `α_k`. Its variables are knot-major (`α_k, Φ_k, Ω_k` together:
/// less fill in the KKT factorisation than three blocks).
fn alpha_var(k: usize) -> usize {
    3 * k
}
/// The subproblem's index of `Φ_k` (see [`alpha_var`]).
fn phi_var(k: usize) -> usize {
    3 * k + 1
}
/// The subproblem's index of `Ω_k` (see [`alpha_var`]).
fn omega_var(k: usize) -> usize {
    3 * k + 2
}

/// What a bandwidth problem needs besides the model and the reference (thesis Problem 7;
/// for wing rock, the `[wing_rock]` table of a scenario file, Tables 4.3 and 4.4).
#[derive(Clone, Debug, PartialEq)]
pub struct BandwidthSpec<const P: usize> {
    /// Lower corner of the parameter box `Θ`.
    pub theta_lo: [f64; P],
    /// Upper corner of `Θ`.
    pub theta_hi: [f64; P],
    /// Disturbance bound `D` (output units / s²).
    pub disturbance_bound: f64,
    /// Attraction margin `η` (output units / s²).
    pub eta: f64,
    /// Sliding slope `λ` (1/s).
    pub lambda: f64,
    /// `α_lo`.
    pub alpha_lo: f64,
    /// `α_hi`.
    pub alpha_hi: f64,
    /// `v_max`, the largest `|dα/dt|` (1/s²).
    pub alpha_rate_max: f64,
    /// `α(t0)`.
    pub alpha0: f64,
    /// `Φ(t0)`.
    pub phi0: f64,
    /// `Ω(t0)`.
    pub omega0: f64,
    /// Tracking-error requirement `Ω_max` (`Ω_max` for wing rock).
    pub omega_max: f64,
    /// Horizon (s).
    pub t_final: f64,
    /// Plan grid step (s).
    pub dt: f64,
    /// Certification grid step (s): at least as fine as the control rate.
    pub certify_dt: f64,
    /// Bandwidth weight `R` in `Σ R (α − α_lo)² Δt`.
    pub weight_alpha: f64,
    /// Actuator limit: `|u| ≤ u_max` for the whole command over the tube
    /// ([`crate::actuator::command_bound`]; `None`: no limit). Needs the model's
    /// [`Model::input_inverse_bound`].
    pub u_max: Option<f64>,
}

impl<const P: usize> BandwidthSpec<P> {
    /// The box and disturbance bound as the firmware's [`Uncertainty`] (for the closed
    /// loop and the node: the same values the plan used).
    pub fn uncertainty(&self) -> Result<Uncertainty<f64, 1, P>, String> {
        let theta = ParamBox::new(SVector::from(self.theta_lo), SVector::from(self.theta_hi))
            .map_err(|e| e.to_string())?;
        Uncertainty::new(theta, Vector1::new(self.disturbance_bound)).map_err(|e| e.to_string())
    }
    /// `λ`, `η` as the firmware's [`SlidingGains`].
    pub fn gains(&self) -> Result<SlidingGains<f64, 1>, String> {
        SlidingGains::new(Vector1::new(self.lambda), Vector1::new(self.eta))
            .map_err(|e| e.to_string())
    }
    /// The initial tube `(Φ0, Ω0)`.
    pub fn tube0(&self) -> (Vector1<f64>, Vector1<f64>) {
        (Vector1::new(self.phi0), Vector1::new(self.omega0))
    }
    /// The bandwidth limits `[α_lo, α_hi]`, `v_max` as the firmware's [`BandwidthLimits`].
    pub fn limits(&self) -> Result<BandwidthLimits<f64>, String> {
        BandwidthLimits::new(self.alpha_lo, self.alpha_hi, self.alpha_rate_max)
            .map_err(|e| e.to_string())
    }

    /// Checks every value is finite and in range (the scenario loader's rules for the
    /// wing-rock table); the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("lambda", self.lambda),
            ("eta", self.eta),
            ("alpha_lo", self.alpha_lo),
            ("alpha_rate_max", self.alpha_rate_max),
            ("phi0", self.phi0),
            ("omega_max", self.omega_max),
            ("t_final", self.t_final),
            ("dt", self.dt),
            ("certify_dt", self.certify_dt),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, not {v}"));
            }
        }
        let non_negative = [
            ("disturbance_bound", self.disturbance_bound),
            ("omega0", self.omega0),
            ("weight_alpha", self.weight_alpha),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a non-negative number, not {v}"));
            }
        }
        if !(self.alpha_hi.is_finite() && self.alpha_hi >= self.alpha_lo) {
            return Err(format!(
                "alpha_hi ({}) must be at least alpha_lo ({})",
                self.alpha_hi, self.alpha_lo
            ));
        }
        if !(self.alpha_lo..=self.alpha_hi).contains(&self.alpha0) {
            return Err(format!(
                "alpha0 ({}) must lie in [alpha_lo, alpha_hi]",
                self.alpha0
            ));
        }
        if let Some(u) = self.u_max {
            if !(u.is_finite() && u > 0.0) {
                return Err(format!("u_max must be a positive number, not {u}"));
            }
        }
        if self.certify_dt > self.dt || self.dt > self.t_final {
            return Err("the steps must satisfy certify_dt <= dt <= t_final".into());
        }
        Ok(())
    }
}

/// Problem 7/10 for a one-output model `Mo` with `P` parameters along the reference `R`.
pub struct BandwidthProblem<Mo, R, const P: usize> {
    model: Mo,
    sc: BandwidthSpec<P>,
    reference: R,
    unc: Uncertainty<f64, 1, P>,
    gains: SlidingGains<f64, 1>,
    t: Vec<f64>,
    w: Vec<f64>,
    /// The reference's bounds over each plan interval.
    interval_bounds: Vec<ReferenceBounds<f64, 1>>,
    prefix: Vec<f64>,
}

impl<Mo: Model<f64, 1, P>, R: Trajectory<1>, const P: usize> BandwidthProblem<Mo, R, P> {
    /// The problem for `model` along `reference` with the box, bounds and grid of `spec`
    /// (validated, [`BandwidthSpec::validate`]); the forcing bound `w̄` of every plan
    /// interval is computed here, from the model's magnitude bounds over the reference's
    /// box on the interval (SPEC §3).
    pub fn with_model(model: Mo, spec: &BandwidthSpec<P>, reference: R) -> Result<Self, String> {
        spec.validate()?;
        let sc = spec;
        let (unc, gains) = (sc.uncertainty()?, sc.gains()?);
        let n = (sc.t_final / sc.dt).round().max(1.0) as usize;
        let t: Vec<f64> = (0..=n)
            .map(|k| (k as f64 * sc.dt).min(sc.t_final))
            .collect();
        let w = t
            .windows(2)
            .map(|p| {
                forcing_over(&model, &unc, &gains, &reference, p[0], p[1])
                    .map(|v| v.x)
                    .ok_or("forcing bound failed")
            })
            .collect::<Result<Vec<f64>, _>>()?;
        let interval_bounds = t
            .windows(2)
            .map(|p| {
                ReferenceBounds::over_step(
                    &reference.sample(p[0]),
                    &reference.sample(p[1]),
                    p[1] - p[0],
                    &reference.jerk_bound(),
                )
                .map_err(|e| e.to_string())
            })
            .collect::<Result<Vec<_>, _>>()?;
        let problem = Self {
            model,
            sc: sc.clone(),
            reference,
            unc,
            gains,
            t,
            w,
            interval_bounds,
            prefix: vec![sc.alpha0],
        };
        if sc.u_max.is_some() && problem.command_bound_at(0, 1.0, 0.0, 1.0).is_none() {
            return Err("u_max: the model gives no bound of |B̂(x)⁻¹| (Model::input_inverse_bound), which an actuator constraint needs".into());
        }
        Ok(problem)
    }

    /// Fixes `α` on the first `alpha.len()` knots (at least `α0`): the ADTMPC re-plan of a
    /// flown plan (Problem 10) keeps the bandwidth already flown up to the switch knot, so
    /// the new tube is propagated — and certified — from `t = 0` with the new box and is
    /// continuous with the flown one. Values are clamped to `[α_lo, α_hi]`; extra knots
    /// beyond the grid are ignored.
    pub fn fix_prefix(&mut self, alpha: &[f64]) {
        let sc = &self.sc;
        self.prefix = alpha
            .iter()
            .take(self.t.len())
            .map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi))
            .collect();
        if self.prefix.is_empty() {
            self.prefix.push(sc.alpha0);
        }
    }

    /// The plan grid.
    pub fn grid(&self) -> &[f64] {
        &self.t
    }

    /// The box, bounds and grid.
    pub fn spec(&self) -> &BandwidthSpec<P> {
        &self.sc
    }

    /// The reference.
    pub fn reference(&self) -> &R {
        &self.reference
    }

    /// The model.
    pub fn model(&self) -> &Mo {
        &self.model
    }

    /// The certified tube (SPEC §3 sound propagation on the `certify_dt` grid from `Φ0`,
    /// `Ω0`) for bandwidth knots `alpha` on [`Self::grid`] — the plan's own certificate,
    /// and the comparison of thesis Fig. 4-8 for a constant `α_lo` or `α_hi`. `None` on a
    /// length mismatch or an invalid bandwidth.
    pub fn certified_tube(&self, alpha: &[f64]) -> Option<crate::certify::CertifiedTube<1>> {
        let sc = &self.sc;
        certify_tube(
            &self.model,
            &self.unc,
            &self.gains,
            &self.reference,
            &self.t,
            &alpha.iter().map(|a| Vector1::new(*a)).collect::<Vec<_>>(),
            Vector1::new(sc.phi0),
            Vector1::new(sc.omega0),
            sc.certify_dt,
        )
    }

    /// The reference's bounds near knot `j`: over the plan intervals that meet there.
    fn knot_bounds(&self, j: usize) -> ReferenceBounds<f64, 1> {
        let n = self.interval_bounds.len();
        let a = &self.interval_bounds[j.min(n - 1)];
        let b = &self.interval_bounds[j.saturating_sub(1).min(n - 1)];
        ReferenceBounds {
            y_abs: a.y_abs.sup(&b.y_abs),
            ydot_abs: a.ydot_abs.sup(&b.ydot_abs),
            yddot_abs: a.yddot_abs.sup(&b.yddot_abs),
            yddot_change: a.yddot_change.sup(&b.yddot_change),
        }
    }

    /// [`command_bound`] near knot `j` for a tube `Φ`, `Ω` and bandwidth `α` there.
    fn command_bound_at(&self, j: usize, phi: f64, omega: f64, alpha: f64) -> Option<f64> {
        let v = |x: f64| Vector1::new(x);
        command_bound(
            &self.model,
            &self.unc,
            &self.gains,
            &self.knot_bounds(j),
            (&v(phi), &v(omega), &v(alpha)),
        )
        .map(|u| u.x)
    }

    /// Exact (plan-grid) propagation of `(Φ, Ω)` for bandwidth knots `alpha`.
    fn propagate(&self, alpha: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let dt = self.sc.dt;
        let (mut phi, mut omega) = (vec![self.sc.phi0], vec![self.sc.omega0]);
        let el = (-self.sc.lambda * dt).exp();
        let gl = -(-self.sc.lambda * dt).exp_m1() / self.sc.lambda;
        for k in 0..self.w.len() {
            let a = alpha[k].min(alpha[k + 1]);
            let p = exponential_step(phi[k], a, self.w[k], dt).0;
            omega.push(el * omega[k] + gl * phi[k].max(p));
            phi.push(p);
        }
        (phi, omega)
    }

    /// The longest step `τ ∈ (0, 1)` from `from` towards `to` (found by bisection on `τ`, one
    /// propagation each) whose re-propagated `Ω` stays within `limit`, with its iterate and
    /// `Φ`; `None` when not even `τ = 1/64` does.
    fn longest_feasible_step(
        &self,
        from: &[f64],
        to: &[f64],
        limit: f64,
    ) -> Option<(Vec<f64>, Vec<f64>)> {
        let at = |tau: f64| -> Vec<f64> {
            from.iter()
                .zip(to)
                .map(|(a, b)| a + tau * (b - a))
                .collect()
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut best = None;
        for _ in 0..6 {
            let tau = 0.5 * (lo + hi);
            let cand = at(tau);
            let (cp, co) = self.propagate(&cand);
            if co.iter().all(|o| *o <= limit) {
                lo = tau;
                best = Some((cand, cp));
            } else {
                hi = tau;
            }
        }
        best
    }

    fn cost(&self, alpha: &[f64]) -> f64 {
        alpha
            .iter()
            .map(|a| self.sc.weight_alpha * (a - self.sc.alpha_lo).powi(2) * self.sc.dt)
            .sum()
    }

    /// One convex subproblem about `(alpha, phi, omega)` with trust radius `rho`,
    /// `Ω ≤ omega_cap` and, with an actuator limit, the command bound at every knot
    /// linearised about the iterate `≤ u_cap`; with the row index
    /// ([`Subproblem::inequalities`]) of each knot's `Ω_k ≤ omega_cap`.
    fn subproblem(
        &self,
        (alpha, phi, omega): (&[f64], &[f64], &[f64]),
        rho: f64,
        omega_cap: f64,
        u_cap: Option<f64>,
    ) -> (Subproblem, Vec<usize>) {
        let n1 = alpha.len();
        let (ia, ip, io) = (alpha_var, phi_var, omega_var);
        let sc = &self.sc;
        let mut sp = Subproblem::new(3 * n1);
        let dt = sc.dt;
        let mut cap_rows = Vec::with_capacity(n1);
        for (k, a) in alpha.iter().enumerate() {
            sp.add_square(ia(k), 2.0 * sc.weight_alpha * dt);
            sp.add_linear(ia(k), -2.0 * sc.weight_alpha * dt * sc.alpha_lo);
            sp.bounds(ia(k), sc.alpha_lo.max(a - rho), sc.alpha_hi.min(a + rho));
            cap_rows.push(sp.inequalities());
            sp.bounds(io(k), f64::NEG_INFINITY, omega_cap);
        }
        for (k, a) in self.prefix.iter().enumerate() {
            sp.equal(vec![(ia(k), 1.0)], *a);
        }
        sp.equal(vec![(ip(0), 1.0)], sc.phi0);
        sp.equal(vec![(io(0), 1.0)], sc.omega0);
        let el = (-sc.lambda * dt).exp();
        let gl = -(-sc.lambda * dt).exp_m1() / sc.lambda;
        #[allow(clippy::needless_range_loop)] // k indexes α, Φ and w̄ together
        for k in 0..n1 - 1 {
            let dv = sc.alpha_rate_max * dt;
            sp.at_most(vec![(ia(k + 1), 1.0), (ia(k), -1.0)], dv);
            sp.at_most(vec![(ia(k + 1), -1.0), (ia(k), 1.0)], dv);
            for ka in [k, k + 1] {
                let (f, fx, fa) = exponential_step(phi[k], alpha[ka], self.w[k], dt);
                // Φ_{k+1} ≥ f + fx (Φ_k − Φ̄_k) + fa (α − ᾱ)
                sp.at_most(
                    vec![(ip(k + 1), -1.0), (ip(k), fx), (ia(ka), fa)],
                    -f + fx * phi[k] + fa * alpha[ka],
                );
            }
            for j in [k, k + 1] {
                sp.at_most(vec![(io(k + 1), -1.0), (io(k), el), (ip(j), gl)], 0.0);
            }
        }
        if let Some(cap) = u_cap {
            for j in 0..n1 {
                // g(Φ, Ω, α) ≤ cap, linearised about the iterate (forward differences; g
                // is bilinear in α and Φ, and monotone in every argument).
                let g = |p: f64, o: f64, a: f64| self.command_bound_at(j, p, o, a);
                let (p, o, a) = (phi[j], omega[j], alpha[j]);
                let Some(g0) = g(p, o, a) else { continue };
                let slope = |moved: Option<f64>, x: f64| {
                    moved.map_or(0.0, |m| (m - g0) / (1e-6 * (1.0 + x.abs())))
                };
                let h = |x: f64| 1e-6 * (1.0 + x.abs());
                let gp = slope(g(p + h(p), o, a), p);
                let go = slope(g(p, o + h(o), a), o);
                let ga = slope(g(p, o, a + h(a)), a);
                sp.at_most(
                    vec![(ip(j), gp), (io(j), go), (ia(j), ga)],
                    cap - g0 + gp * p + go * o + ga * a,
                );
            }
        }
        (sp, cap_rows)
    }

    /// The initial guess: after the fixed prefix, `α` ramps at the rate limit towards the
    /// least constant level `α_c` whose re-propagated `Ω` meets `Ω_max` (bisection, one
    /// propagation each), or towards `α_hi` when none does.
    fn initial_guess(&self) -> Vec<f64> {
        let sc = &self.sc;
        let np = self.prefix.len();
        let (a_last, t_last) = (self.prefix[np - 1], self.t[np - 1]);
        let towards = |level: f64| -> Vec<f64> {
            self.t
                .iter()
                .enumerate()
                .map(|(k, t)| match self.prefix.get(k) {
                    Some(a) => *a,
                    None => {
                        let reach = sc.alpha_rate_max * (t - t_last);
                        level.clamp(a_last - reach, a_last + reach)
                    }
                })
                .collect()
        };
        let meets = |alpha: &[f64]| {
            let (_, omega) = self.propagate(alpha);
            omega.iter().all(|o| *o <= sc.omega_max)
        };
        if !meets(&towards(sc.alpha_hi)) {
            return towards(sc.alpha_hi);
        }
        let (mut lo, mut hi) = (sc.alpha_lo, sc.alpha_hi);
        if meets(&towards(lo)) {
            return towards(lo);
        }
        while hi - lo > 1e-3 * (sc.alpha_hi - sc.alpha_lo) {
            let mid = 0.5 * (lo + hi);
            if meets(&towards(mid)) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        towards(hi)
    }

    /// Solves Problem 7 by SCP ([`scp::solve`]) from the least constant bandwidth level that
    /// meets `Ω_max` (ramped from the fixed prefix at the rate limit), then certifies; a
    /// failed certificate lowers the cap on `Ω` by 1.5× the excess and resumes.
    pub fn solve(&self, settings: &ScpSettings) -> Plan {
        let start = std::time::Instant::now();
        let mut run = BandwidthRun {
            problem: self,
            margin: 0.0,
            actuator_margin: 0.0,
            cache: SolverCache::default(),
        };
        let out = scp::solve(&mut run, self.initial_guess(), settings);
        let (tube, certificate) = match out.certified {
            Some((tube, certificate)) => (Some(tube), certificate),
            None => (None, Certificate::default()),
        };
        self.plan(
            &out.iterate,
            tube.as_ref(),
            out.status,
            out.iterations,
            start.elapsed().as_secs_f64() * 1e3,
            certificate,
        )
    }

    /// One descent from `alpha` with `Ω` capped at `cap`: a step is accepted when the
    /// re-propagated `Ω` meets the cap within `feasibility_tol`, else the longest fraction
    /// of it that does ([`crate::scp`]).
    fn descend(
        &self,
        alpha: &mut Vec<f64>,
        iterations: &mut usize,
        (cap, u_cap): (f64, Option<f64>),
        settings: &ScpSettings,
        cache: &mut SolverCache,
    ) -> Result<bool, PlanStatus> {
        let sc = &self.sc;
        let radius = settings.bandwidth_trust_region * (sc.alpha_hi - sc.alpha_lo);
        let mut rho = radius;
        let (mut phi, mut omega) = self.propagate(alpha);
        while *iterations < settings.max_iterations {
            *iterations += 1;
            let (sp, cap_rows) = self.subproblem((alpha, &phi, &omega), rho, cap, u_cap);
            let sol = match sp.solve_reusing(settings.solver_tolerance, cache) {
                Ok(s) => s,
                Err(SolveFailure::Infeasible) if rho < sc.alpha_hi - sc.alpha_lo => {
                    rho *= 2.0;
                    continue;
                }
                Err(SolveFailure::Infeasible) => {
                    let binding = match u_cap {
                        None => format!(
                            "omega_max: Omega <= {cap:.6} is unreachable within alpha <= {}",
                            sc.alpha_hi
                        ),
                        Some(u) => format!(
                            "omega_max and u_max: Omega <= {cap:.6} within alpha <= {} and the command bound <= {u:.6} do not hold together (linearised about the iterate)",
                            sc.alpha_hi
                        ),
                    };
                    return Err(PlanStatus::Infeasible { binding });
                }
                Err(e) => {
                    return Err(PlanStatus::SolverError {
                        message: format!("{e:?}"),
                    });
                }
            };
            // The interior-point solution meets equalities to ~1e-9: pin the prefix exactly.
            let mut new_alpha: Vec<f64> = (0..alpha.len())
                .map(|k| sol.x[alpha_var(k)].clamp(sc.alpha_lo, sc.alpha_hi))
                .collect();
            for (a, p) in new_alpha.iter_mut().zip(&self.prefix) {
                *a = *p;
            }
            let (new_phi, new_omega) = self.propagate(&new_alpha);
            let worst = new_omega.iter().fold(0.0f64, |a, b| a.max(*b));
            let step = new_alpha
                .iter()
                .zip(alpha.iter())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            if worst > cap * (1.0 + settings.feasibility_tol) {
                // The linearisation overshot: shrink the trust region, and before another
                // solve try fractions of the step (a propagation each). The cost is
                // convex, so a point on the segment costs no more than its ends.
                rho *= 0.5;
                let limit = cap * (1.0 + settings.feasibility_tol);
                let searched = self.longest_feasible_step(alpha, &new_alpha, limit);
                match searched {
                    Some((cand, cp)) => {
                        omega = self.propagate(&cand).1;
                        *alpha = cand;
                        phi = cp;
                    }
                    None if rho < settings.step_tol => break,
                    None => {}
                }
                continue;
            }
            let cost_change = (self.cost(&new_alpha) - self.cost(alpha)).abs();
            let bound_by_trust_region = step >= 0.99 * rho;
            if bound_by_trust_region {
                // The trust region bound the step and the model held: widen it.
                rho = (2.0 * rho).min(radius);
            }
            // What the next iteration would change, to first order: the model's Ω at the
            // solution differs from the re-propagated one by the linearisation error, and
            // each knot's cap multiplier prices that error in cost. When the step was
            // free (not at the trust region) and that price is within the tolerance, the
            // next subproblem — linearised here — would move the cost by no more.
            let model_error_price: f64 = cap_rows
                .iter()
                .enumerate()
                .map(|(k, &row)| {
                    let mu = sol.inequality_duals.get(row).copied().unwrap_or(0.0);
                    mu * (new_omega[k] - sol.x[omega_var(k)])
                })
                .sum();
            *alpha = new_alpha;
            phi = new_phi;
            omega = new_omega;
            let tolerance = (settings.cost_tol * self.cost(alpha)).max(settings.solver_tolerance);
            // A cost change within the solver's absolute gap is no change: it decides
            // when the optimal cost is 0 (α at α_lo throughout, e.g. a small box).
            if step < settings.step_tol
                || cost_change <= tolerance
                || (!bound_by_trust_region && model_error_price.abs() <= tolerance)
            {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// The certificate of `alpha`: the fine-grid tube, `Ω ≤ Ω_max`, the rate and range of
    /// `α`.
    fn certificate(&self, alpha: &[f64]) -> Option<(CertifiedTube<1>, Certificate)> {
        let sc = &self.sc;
        let tube = self.certified_tube(alpha)?;
        let worst = tube.omega_max.iter().fold(0.0f64, |a, b| a.max(b.x));
        let rate = alpha
            .windows(2)
            .fold(0.0f64, |m, p| m.max((p[1] - p[0]).abs() / sc.dt));
        let in_range = alpha.iter().fold(f64::INFINITY, |m, a| {
            m.min((a - sc.alpha_lo).min(sc.alpha_hi - a))
        });
        let mut certificate = Certificate {
            certified: false,
            fine_dt: tube.fine_dt,
            points: tube.points,
            margins: vec![
                ("omega_max".into(), sc.omega_max - worst),
                ("alpha_rate".into(), sc.alpha_rate_max * (1.0 + 1e-9) - rate),
                ("alpha_range".into(), in_range),
            ],
        };
        if let Some(u_max) = sc.u_max {
            // Over every plan interval: the reference's bounds there, the tube's largest
            // values on its fine points and the larger bandwidth knot (α is linear between).
            let mut worst_u = 0.0f64;
            for (k, bounds) in self.interval_bounds.iter().enumerate() {
                let (pm, om) = tube.row_maxima(k)?;
                let a = Vector1::new(alpha[k].max(alpha[k + 1]));
                let u = command_bound(&self.model, &self.unc, &self.gains, bounds, (&pm, &om, &a))?;
                worst_u = worst_u.max(u.x);
            }
            certificate
                .margins
                .push(("actuator".into(), u_max - worst_u));
        }
        certificate.certified = certificate.margins.iter().all(|(_, m)| *m >= 0.0);
        Some((tube, certificate))
    }

    fn plan(
        &self,
        alpha: &[f64],
        tube: Option<&CertifiedTube<1>>,
        status: PlanStatus,
        scp_iterations: usize,
        solve_ms: f64,
        certificate: Certificate,
    ) -> Plan {
        let sc = &self.sc;
        let mut out = OutputPlan::default();
        for (k, t) in self.t.iter().enumerate() {
            let r = self.reference.sample(*t);
            let f_hat = nominal_drift(&self.model, &r.state(), &self.unc.theta).x;
            out.y.push(r.y.x);
            out.ydot.push(r.ydot.x);
            out.yddot.push(r.yddot.x);
            out.u.push(
                self.model
                    .solve_input(&r.state(), &Vector1::new(r.yddot.x - f_hat))
                    .map_or(f64::NAN, |u| u.x),
            );
            out.alpha.push(alpha[k]);
            let v = if k + 1 < alpha.len() {
                (alpha[k + 1] - alpha[k]) / sc.dt
            } else {
                0.0
            };
            out.v.push(v);
            if let Some(tb) = tube {
                out.phi.push(tb.phi[k].x);
                out.omega.push(tb.omega[k].x);
                if let Some((pm, om)) = tb.row_maxima(k) {
                    out.phi_max.push(pm.x);
                    out.omega_max.push(om.x);
                }
            }
        }
        Plan {
            t: self.t.clone(),
            outputs: vec![out],
            model: PlanModel {
                theta_hat: self.unc.theta.estimate().iter().copied().collect(),
                theta_tilde: self.unc.theta.half_width().iter().copied().collect(),
                disturbance: vec![sc.disturbance_bound],
                eta: vec![sc.eta],
                lambda: vec![sc.lambda],
            },
            phi0: vec![sc.phi0],
            omega0: vec![sc.omega0],
            status,
            scp_iterations,
            solve_ms,
            cost: self.cost(alpha),
            certificate,
        }
    }
}

/// A bandwidth SCP run for the driver ([`scp::solve`]): the problem, the relative margin
/// taken off `Ω_max` by failed certifications, and one Clarabel solver for the whole run
/// (every subproblem has the same pattern).
struct BandwidthRun<'a, Mo, R, const P: usize> {
    problem: &'a BandwidthProblem<Mo, R, P>,
    margin: f64,
    /// The relative margin taken off `u_max` by failed certifications.
    actuator_margin: f64,
    cache: SolverCache,
}

impl<Mo: Model<f64, 1, P>, R: Trajectory<1>, const P: usize> ScpProblem
    for BandwidthRun<'_, Mo, R, P>
{
    type Iterate = Vec<f64>;
    type Certified = (CertifiedTube<1>, Certificate);

    fn descend(
        &mut self,
        alpha: &mut Vec<f64>,
        iterations: &mut usize,
        settings: &ScpSettings,
    ) -> Result<bool, PlanStatus> {
        let sc = &self.problem.sc;
        let cap = sc.omega_max * (1.0 - self.margin);
        let u_cap = sc.u_max.map(|u| u * (1.0 - self.actuator_margin));
        self.problem
            .descend(alpha, iterations, (cap, u_cap), settings, &mut self.cache)
    }

    fn certify(&self, alpha: &Vec<f64>) -> Option<Self::Certified> {
        self.problem.certificate(alpha)
    }

    fn verdict(&self, (_, certificate): &Self::Certified) -> Result<(), (String, f64)> {
        if certificate.certified {
            return Ok(());
        }
        let (name, by) = certificate.binding().cloned().unwrap_or_default();
        Err((name, -by))
    }

    /// Lowers the cap on `Ω`, and the one on the command, by 1.5× its excess (relative to
    /// `Ω_max`, `u_max`) where the certificate failed.
    fn tighten(&mut self, (_, certificate): &Self::Certified) -> bool {
        let excess = |name: &str| {
            certificate
                .margins
                .iter()
                .find(|(n, _)| n == name)
                .map_or(0.0, |(_, m)| (-m).max(0.0))
        };
        let sc = &self.problem.sc;
        let (omega, actuator) = (excess("omega_max"), excess("actuator"));
        match sc.u_max {
            Some(u_max) if actuator > 0.0 => {
                self.actuator_margin += 1.5 * actuator / u_max + 1e-4;
                if omega > 0.0 {
                    self.margin += 1.5 * omega / sc.omega_max + 1e-4;
                }
            }
            _ => {
                let by = certificate.binding().map_or(0.0, |(_, m)| *m);
                self.margin += 1.5 * (-by).max(0.0) / sc.omega_max + 1e-4;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::shipped;

    fn problem(name: &str) -> crate::problems::wing_rock::WingRockProblem {
        crate::problems::wing_rock::WingRockProblem::new(&shipped(name).wing_rock.unwrap()).unwrap()
    }

    /// The initial guess keeps the fixed prefix, respects the bandwidth range and rate, and
    /// its propagated tube meets `Ω_max`; a lower constant level would not.
    #[test]
    fn the_initial_guess_is_the_least_feasible_constant_level() {
        let mut p = problem("wing-rock-dtmpc.toml");
        p.fix_prefix(&[4.0, 4.1, 4.3]);
        let sc = p.spec().clone();
        let guess = p.initial_guess();
        assert_eq!(&guess[..3], &[4.0, 4.1, 4.3]);
        assert!(guess.iter().all(|a| *a >= sc.alpha_lo && *a <= sc.alpha_hi));
        let rate = sc.alpha_rate_max * sc.dt * (1.0 + 1e-12);
        assert!(guess.windows(2).all(|w| (w[1] - w[0]).abs() <= rate));
        let worst = |alpha: &[f64]| p.propagate(alpha).1.into_iter().fold(0.0, f64::max);
        assert!(worst(&guess) <= sc.omega_max);
        let level = guess.iter().fold(0.0f64, |m, a| m.max(*a));
        assert!(level > sc.alpha_lo && level < sc.alpha_hi, "{level}");
        let lower: Vec<f64> = guess.iter().map(|a| a.min(level - 0.01)).collect();
        assert!(worst(&lower) > sc.omega_max);
    }

    /// The stop on the priced model error keeps its promise: one more subproblem, linearised
    /// about the returned plan, moves the cost by no more than the tolerance (`cost_tol` of
    /// the cost), and the plan stopped early — the step test would not have stopped it.
    #[test]
    fn the_priced_model_error_predicts_the_next_cost_change() {
        let p = problem("wing-rock-dtmpc.toml");
        let settings = ScpSettings::default();
        let plan = p.solve(&settings);
        assert_eq!(plan.status, PlanStatus::Solved);
        let alpha = plan.outputs[0].alpha.clone();
        let (phi, _) = p.propagate(&alpha);
        let radius = settings.bandwidth_trust_region * (p.sc.alpha_hi - p.sc.alpha_lo);
        let omega = p.propagate(&alpha).1;
        let (sp, _) = p.subproblem((&alpha, &phi, &omega), radius, p.sc.omega_max, None);
        let sol = sp.solve_to(settings.solver_tolerance).unwrap();
        let next: Vec<f64> = (0..alpha.len())
            .map(|k| sol.x[alpha_var(k)].clamp(p.sc.alpha_lo, p.sc.alpha_hi))
            .collect();
        let change = (p.cost(&next) - plan.cost).abs();
        println!(
            "cost {} → {} after one more solve",
            plan.cost,
            p.cost(&next)
        );
        assert!(change <= settings.cost_tol * plan.cost, "change {change}");
        let step = next
            .iter()
            .zip(&alpha)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            step >= settings.step_tol,
            "the stop was not the step test ({step})"
        );
    }

    /// The line search returns the longest feasible fraction of an overshooting step: its
    /// iterate meets the limit, and a sixty-fourth more of the step would not.
    #[test]
    fn the_line_search_keeps_the_longest_feasible_fraction_of_a_step() {
        let p = problem("wing-rock-dtmpc.toml");
        let sc = p.spec().clone();
        let from = vec![sc.alpha_hi; p.grid().len()];
        let to = vec![sc.alpha_lo; p.grid().len()];
        let worst = |alpha: &[f64]| p.propagate(alpha).1.into_iter().fold(0.0, f64::max);
        assert!(worst(&to) > sc.omega_max);
        let (cand, phi) = p.longest_feasible_step(&from, &to, sc.omega_max).unwrap();
        assert!(worst(&cand) <= sc.omega_max);
        assert_eq!(phi, p.propagate(&cand).0);
        let tau = (sc.alpha_hi - cand[0]) / (sc.alpha_hi - sc.alpha_lo);
        let further: Vec<f64> = from
            .iter()
            .zip(&to)
            .map(|(a, b)| a + (tau + 1.0 / 64.0) * (b - a))
            .collect();
        assert!(worst(&further) > sc.omega_max, "tau {tau}");
    }
}
