//! Bandwidth optimisation for any model with `M` outputs (thesis Problem 7; Problem 10 is
//! the same with the box SMID returned): [`BandwidthProblem`] over a [`Model`] and a
//! reference [`Trajectory`]; wing rock ([`super::wing_rock`]) is the one-output instance.
//! The reference `y*(t)` is given; the decision is `α_i` of every output `i` on the plan
//! grid. Per output:
//!
//! ```text
//! min  Σ_k Σ_i R (α_k,i − α_lo)² Δt
//! s.t. Φ_{k+1} ≥ f(Φ_k, α_k), Φ_{k+1} ≥ f(Φ_k, α_{k+1})       (sound step with α_min, SPEC §3)
//!      Ω_{k+1} ≥ e^{−λΔt} Ω_k + (1 − e^{−λΔt})/λ · Φ_j, j ∈ {k, k+1}
//!      Ω_k ≤ Ω_max (tightened after a failed certification),  α ∈ [α_lo, α_hi],
//!      |α_{k+1} − α_k| ≤ v_max Δt,  α_0, Φ_0, Ω_0 given,
//!      |u| ≤ u_max (optional, every input: [`crate::actuator`], linearised)
//! ```
//!
//! with `f(x, a) = e^{−aΔt}x + w̄_k (1 − e^{−aΔt})/a` and `w̄_k` the sound forcing bound of
//! the interval (`Σ|θ̃_i||φ_i(x*)| + D + η` over the reference box, SPEC §9.3). The outputs'
//! tubes are independent given the reference (the forcing bound of output `i` depends on
//! the reference of every output, which is fixed); the actuator limit couples them through
//! `B̂⁻¹`. `α_lo`, `α_hi` and `v_max` are shared by all outputs, as the node's
//! [`BandwidthLimits`] are. `f` is
//! linearised in `(Φ_k, α)` about the last iterate (SCP); the returned tube is certified on
//! the fine grid ([`crate::certify`]). The SCP starts from the least constant bandwidth level
//! (per output) that meets `Ω_max` ([`BandwidthProblem::solve`]); its trust region on `α` is
//! the whole range by default, and a step whose re-propagated `Ω` overshoots is cut back to
//! the longest fraction that does not (bisection) before the next solve. It stops when the
//! step or the cost change is within tolerance, or when the linearisation error left at an
//! accepted step (re-propagated minus modelled `Ω`), priced by the multipliers of the
//! `Ω ≤ Ω_max` rows, is within the cost tolerance: that price is a first-order estimate of
//! what the next solve would change, so the solve is saved.
//!
//! An iterate is the bandwidth knot-major: `α[k·M + i]` is output `i` at knot `k`.

use crate::actuator::command_bound;
use crate::certify::{certify_tube, CertifiedTube};
use crate::plan::{
    Certificate, Constraint, Infeasibility, OutputPlan, Plan, PlanModel, PlanStatus, SolveCounts,
    SolverFailure,
};
use crate::scp::{self, exponential_step, ScpProblem, ScpSettings};
use crate::subproblem::{SolveFailure, SolverCache, Subproblem};
use crate::trajectory::Trajectory;
use crate::Error;
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{nominal_drift, Model, ParamBox, Uncertainty};
use firmware_core::reference::ReferenceBounds;
use firmware_core::tube::{forcing_bound, BandwidthLimits};
use firmware_core::InputError;
use nalgebra::SVector;

/// The subproblem's index of `α_k,i` (`j = k·M + i`, the iterate's index). Its variables
/// are knot-major and output-major within a knot (`α, Φ, Ω` of each output together: less
/// fill in the KKT factorisation than three blocks).
fn alpha_var(j: usize) -> usize {
    3 * j
}
/// The subproblem's index of `Φ_k,i` (see [`alpha_var`]).
fn phi_var(j: usize) -> usize {
    3 * j + 1
}
/// The subproblem's index of `Ω_k,i` (see [`alpha_var`]).
fn omega_var(j: usize) -> usize {
    3 * j + 2
}

/// What a bandwidth problem needs besides the model and the reference (thesis Problem 7;
/// for wing rock, the `[wing_rock]` table of a scenario file, Tables 4.3 and 4.4). Per-output
/// values are arrays of `M` (one entry for a one-output model).
#[derive(Clone, Debug, PartialEq)]
pub struct BandwidthSpec<const P: usize, const M: usize = 1> {
    /// Lower corner of the parameter box `Θ`.
    pub theta_lo: [f64; P],
    /// Upper corner of `Θ`.
    pub theta_hi: [f64; P],
    /// Disturbance bound `D` per output (output units / s²).
    pub disturbance_bound: [f64; M],
    /// Attraction margin `η` per output (output units / s²).
    pub eta: [f64; M],
    /// Sliding slope `λ` per output (1/s).
    pub lambda: [f64; M],
    /// `α_lo` (every output).
    pub alpha_lo: f64,
    /// `α_hi` (every output).
    pub alpha_hi: f64,
    /// `v_max`, the largest `|dα/dt|` (every output, 1/s²).
    pub alpha_rate_max: f64,
    /// `α(t0)` per output.
    pub alpha0: [f64; M],
    /// `Φ(t0)` per output.
    pub phi0: [f64; M],
    /// `Ω(t0)` per output.
    pub omega0: [f64; M],
    /// Tracking-error requirement `Ω_max` per output.
    pub omega_max: [f64; M],
    /// Horizon (s).
    pub t_final: f64,
    /// Plan grid step (s).
    pub dt: f64,
    /// Certification grid step (s): at least as fine as the control rate.
    pub certify_dt: f64,
    /// Bandwidth weight `R` in `Σ R (α − α_lo)² Δt`.
    pub weight_alpha: f64,
    /// Actuator limit per input: `|u_i| ≤ u_max_i` for the whole command over the tube
    /// ([`crate::actuator::command_bound`]; `None`: no limit). Needs the model's
    /// [`Model::input_inverse_bound`].
    pub u_max: Option<[f64; M]>,
    /// Input-gain uncertainty `Δ_B` (thesis Assumption 3, SPEC §1: `B = (I + B̃)B̂`,
    /// `|B̃| ≤ Δ_B` element-wise; row `i` is output `i`'s), non-negative with every row sum
    /// below 1; all zero for a known gain. It enters the tube's forcing
    /// ([`firmware_core::tube::forcing_bound`]) and the command bound as in the controller.
    pub input_gain_bound: [[f64; M]; M],
}

impl<const P: usize, const M: usize> BandwidthSpec<P, M> {
    /// The box and disturbance bound as the firmware's [`Uncertainty`] (for the closed
    /// loop and the node: the same values the plan used).
    pub fn uncertainty(&self) -> Result<Uncertainty<f64, M, P>, InputError> {
        let theta = ParamBox::new(SVector::from(self.theta_lo), SVector::from(self.theta_hi))?;
        Uncertainty::with_input_gain(
            theta,
            SVector::from(self.disturbance_bound),
            nalgebra::SMatrix::from_fn(|i, j| self.input_gain_bound[i][j]),
        )
    }
    /// `λ`, `η` as the firmware's [`SlidingGains`].
    pub fn gains(&self) -> Result<SlidingGains<f64, M>, InputError> {
        SlidingGains::new(SVector::from(self.lambda), SVector::from(self.eta))
    }
    /// The initial tube `(Φ0, Ω0)`.
    pub fn tube0(&self) -> (SVector<f64, M>, SVector<f64, M>) {
        (SVector::from(self.phi0), SVector::from(self.omega0))
    }
    /// The bandwidth limits `[α_lo, α_hi]`, `v_max` as the firmware's [`BandwidthLimits`].
    pub fn limits(&self) -> Result<BandwidthLimits<f64>, InputError> {
        BandwidthLimits::new(self.alpha_lo, self.alpha_hi, self.alpha_rate_max)
    }

    /// Checks every value is finite and in range (the scenario loader's rules for the
    /// wing-rock table); the error names the field.
    pub fn validate(&self) -> Result<(), Error> {
        if M == 0 {
            return Err(Error::InvalidInput(
                "a bandwidth problem needs at least one output".into(),
            ));
        }
        let per_output = |v: &[f64; M]| v.iter().fold(f64::INFINITY, |m, x| m.min(*x));
        let positive = [
            ("lambda", per_output(&self.lambda)),
            ("eta", per_output(&self.eta)),
            ("alpha_lo", self.alpha_lo),
            ("alpha_rate_max", self.alpha_rate_max),
            ("phi0", per_output(&self.phi0)),
            ("omega_max", per_output(&self.omega_max)),
            ("t_final", self.t_final),
            ("dt", self.dt),
            ("certify_dt", self.certify_dt),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidInput(format!(
                    "{name} must be a positive number, not {v}"
                )));
            }
        }
        let non_negative = [
            ("disturbance_bound", per_output(&self.disturbance_bound)),
            ("omega0", per_output(&self.omega0)),
            ("weight_alpha", self.weight_alpha),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidInput(format!(
                    "{name} must be a non-negative number, not {v}"
                )));
            }
        }
        let finite = [
            &self.lambda,
            &self.eta,
            &self.phi0,
            &self.omega_max,
            &self.disturbance_bound,
            &self.omega0,
            &self.alpha0,
        ];
        if let Some(v) = finite
            .iter()
            .flat_map(|a| a.iter())
            .find(|v| !v.is_finite())
        {
            return Err(Error::InvalidInput(format!(
                "every per-output value must be finite, not {v}"
            )));
        }
        if !(self.alpha_hi.is_finite() && self.alpha_hi >= self.alpha_lo) {
            return Err(Error::InvalidInput(format!(
                "alpha_hi ({}) must be at least alpha_lo ({})",
                self.alpha_hi, self.alpha_lo
            )));
        }
        if let Some(a) = self
            .alpha0
            .iter()
            .find(|a| !(self.alpha_lo..=self.alpha_hi).contains(*a))
        {
            return Err(Error::InvalidInput(format!(
                "alpha0 ({a}) must lie in [alpha_lo, alpha_hi]"
            )));
        }
        if let Some(u) = self.u_max {
            if let Some(u) = u.iter().find(|u| !(u.is_finite() && **u > 0.0)) {
                return Err(Error::InvalidInput(format!(
                    "u_max must be a positive number, not {u}"
                )));
            }
        }
        let gain = &self.input_gain_bound;
        if gain.iter().any(|row| {
            row.iter().any(|d| !(d.is_finite() && *d >= 0.0)) || row.iter().sum::<f64>() >= 1.0
        }) {
            return Err(Error::InvalidInput(format!(
                "input_gain_bound must be non-negative with every row sum below 1, not {gain:?}"
            )));
        }
        if self.certify_dt > self.dt || self.dt > self.t_final {
            return Err(Error::InvalidInput(
                "the steps must satisfy certify_dt <= dt <= t_final".into(),
            ));
        }
        Ok(())
    }
}

/// Problem 7/10 for a model `Mo` with `M` outputs and `P` parameters along the reference
/// `R` (`M = 1` by default).
pub struct BandwidthProblem<Mo, R, const P: usize, const M: usize = 1> {
    model: Mo,
    sc: BandwidthSpec<P, M>,
    reference: R,
    unc: Uncertainty<f64, M, P>,
    gains: SlidingGains<f64, M>,
    t: Vec<f64>,
    w: Vec<SVector<f64, M>>,
    /// The reference's bounds over each plan interval.
    interval_bounds: Vec<ReferenceBounds<f64, M>>,
    /// Fixed knots, knot-major (a whole number of knots).
    prefix: Vec<f64>,
}

impl<Mo: Model<f64, M, P>, R: Trajectory<M>, const P: usize, const M: usize>
    BandwidthProblem<Mo, R, P, M>
{
    /// The problem for `model` along `reference` with the box, bounds and grid of `spec`
    /// (validated, [`BandwidthSpec::validate`]); the forcing bound `w̄` of every plan
    /// interval is computed here, from the model's magnitude bounds over the reference's
    /// box on the interval (SPEC §3).
    pub fn with_model(model: Mo, spec: &BandwidthSpec<P, M>, reference: R) -> Result<Self, Error> {
        spec.validate()?;
        let sc = spec;
        let (unc, gains) = (sc.uncertainty()?, sc.gains()?);
        let n = (sc.t_final / sc.dt).round().max(1.0) as usize;
        let t: Vec<f64> = (0..=n)
            .map(|k| (k as f64 * sc.dt).min(sc.t_final))
            .collect();
        let interval_bounds = t
            .windows(2)
            .map(|p| {
                ReferenceBounds::over_step(
                    &reference.sample(p[0]),
                    &reference.sample(p[1]),
                    p[1] - p[0],
                    &reference.jerk_bound(),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        // The forcing bound of each interval over the reference's bounds there
        // (`certify::forcing_over`, with the bounds computed once).
        let w = interval_bounds
            .iter()
            .map(|b| forcing_bound(&model, &unc, &gains, b))
            .collect();
        let problem = Self {
            model,
            sc: sc.clone(),
            reference,
            unc,
            gains,
            t,
            w,
            interval_bounds,
            prefix: sc.alpha0.to_vec(),
        };
        let one = [1.0; M];
        if sc.u_max.is_some()
            && problem
                .command_bound_with(&problem.knot_bounds(0), &one, &[0.0; M], &one)
                .is_none()
        {
            return Err(Error::UnsupportedModel("u_max: the model gives no bound of |B̂(x)⁻¹| (Model::input_inverse_bound), which an actuator constraint needs".into()));
        }
        Ok(problem)
    }

    /// Fixes `α` on the first knots (at least `α0`): the ADTMPC re-plan of a flown plan
    /// (Problem 10) keeps the bandwidth already flown up to the switch knot, so the new tube
    /// is propagated — and certified — from `t = 0` with the new box and is continuous with
    /// the flown one. `alpha` is knot-major (`alpha[k·M + i]`); a trailing partial knot and
    /// knots beyond the grid are ignored; values are clamped to `[α_lo, α_hi]`.
    pub fn fix_prefix(&mut self, alpha: &[f64]) {
        let sc = &self.sc;
        let knots = (alpha.len() / M).min(self.t.len());
        self.prefix = alpha[..knots * M]
            .iter()
            .map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi))
            .collect();
        if self.prefix.is_empty() {
            self.prefix = sc.alpha0.to_vec();
        }
    }

    /// The plan grid.
    pub fn grid(&self) -> &[f64] {
        &self.t
    }

    /// The box, bounds and grid.
    pub fn spec(&self) -> &BandwidthSpec<P, M> {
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
    /// `Ω0`) for bandwidth knots `alpha` on [`Self::grid`] (knot-major, `M` per knot) — the
    /// plan's own certificate, and the comparison of thesis Fig. 4-8 for a constant `α_lo`
    /// or `α_hi`. `None` on a length mismatch or an invalid bandwidth.
    pub fn certified_tube(&self, alpha: &[f64]) -> Option<crate::certify::CertifiedTube<M>> {
        let sc = &self.sc;
        if alpha.len() != self.t.len() * M {
            return None;
        }
        let (phi0, omega0) = sc.tube0();
        certify_tube(
            &self.model,
            &self.unc,
            &self.gains,
            &self.reference,
            &self.t,
            &alpha
                .chunks_exact(M)
                .map(SVector::from_column_slice)
                .collect::<Vec<_>>(),
            phi0,
            omega0,
            sc.certify_dt,
        )
    }

    /// The largest command bound of every input over the plan ([`command_bound`]) for
    /// bandwidth knots `alpha` (knot-major): what an actuator limit `u_max` is checked
    /// against, with or without one in the spec (so `u_max` can be chosen from the
    /// unconstrained plan's value). `None` when the tube cannot be certified or the model
    /// gives no `|B̂⁻¹|` bound.
    pub fn command_bound(&self, alpha: &[f64]) -> Option<[f64; M]> {
        self.worst_command(alpha, &self.certified_tube(alpha)?)
    }

    /// [`Self::command_bound`] with the certified tube at hand: over every plan interval,
    /// the reference's bounds there, the tube's largest values on its fine points and the
    /// larger bandwidth knot (α is linear between).
    fn worst_command(&self, alpha: &[f64], tube: &CertifiedTube<M>) -> Option<[f64; M]> {
        let mut worst = [0.0f64; M];
        for (k, bounds) in self.interval_bounds.iter().enumerate() {
            let (pm, om) = tube.row_maxima(k)?;
            let a = SVector::<f64, M>::from_fn(|i, _| alpha[k * M + i].max(alpha[(k + 1) * M + i]));
            let u = command_bound(&self.model, &self.unc, &self.gains, bounds, (&pm, &om, &a))?;
            for (w, u) in worst.iter_mut().zip(u.iter()) {
                *w = w.max(*u);
            }
        }
        Some(worst)
    }

    /// The reference's bounds near knot `j`: over the plan intervals that meet there.
    fn knot_bounds(&self, j: usize) -> ReferenceBounds<f64, M> {
        let n = self.interval_bounds.len();
        let a = &self.interval_bounds[j.min(n - 1)];
        a.join(&self.interval_bounds[j.saturating_sub(1).min(n - 1)])
    }

    /// [`command_bound`] with the reference's bounds `bounds` for a tube `Φ`, `Ω` and
    /// bandwidth `α` (one value per output each).
    fn command_bound_with(
        &self,
        bounds: &ReferenceBounds<f64, M>,
        phi: &[f64],
        omega: &[f64],
        alpha: &[f64],
    ) -> Option<SVector<f64, M>> {
        let v = SVector::<f64, M>::from_column_slice;
        command_bound(
            &self.model,
            &self.unc,
            &self.gains,
            bounds,
            (&v(phi), &v(omega), &v(alpha)),
        )
    }

    /// Exact (plan-grid) propagation of `(Φ, Ω)` for bandwidth knots `alpha` (knot-major,
    /// as the results).
    fn propagate(&self, alpha: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let dt = self.sc.dt;
        let (mut phi, mut omega) = (self.sc.phi0.to_vec(), self.sc.omega0.to_vec());
        let el = self.sc.lambda.map(|l| (-l * dt).exp());
        let gl = self.sc.lambda.map(|l| -(-l * dt).exp_m1() / l);
        for k in 0..self.w.len() {
            for i in 0..M {
                let j = k * M + i;
                let a = alpha[j].min(alpha[j + M]);
                let p = exponential_step(phi[j], a, self.w[k][i], dt).0;
                omega.push(el[i] * omega[j] + gl[i] * phi[j].max(p));
                phi.push(p);
            }
        }
        (phi, omega)
    }

    /// Whether every knot's `Ω` of every output is within `limit` of that output.
    fn within(omega: &[f64], limit: &[f64; M]) -> bool {
        omega.iter().enumerate().all(|(j, o)| *o <= limit[j % M])
    }

    /// The longest step `τ ∈ (0, 1)` from `from` towards `to` (found by bisection on `τ`, one
    /// propagation each) whose re-propagated `Ω` stays within `limit`, with its iterate and
    /// `Φ`; `None` when not even `τ = 1/64` does.
    fn longest_feasible_step(
        &self,
        from: &[f64],
        to: &[f64],
        limit: &[f64; M],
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
            if Self::within(&co, limit) {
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
    /// ([`Subproblem::inequalities`]) of each knot's `Ω_k,i ≤ omega_cap_i`.
    fn subproblem(
        &self,
        (alpha, phi, omega): (&[f64], &[f64], &[f64]),
        rho: f64,
        omega_cap: &[f64; M],
        u_cap: Option<[f64; M]>,
    ) -> (Subproblem, Vec<usize>) {
        let n = alpha.len();
        let knots = n / M;
        let (ia, ip, io) = (alpha_var, phi_var, omega_var);
        let sc = &self.sc;
        let mut sp = Subproblem::new(3 * n);
        let dt = sc.dt;
        let mut cap_rows = Vec::with_capacity(n);
        for (j, a) in alpha.iter().enumerate() {
            sp.add_square(ia(j), 2.0 * sc.weight_alpha * dt);
            sp.add_linear(ia(j), -2.0 * sc.weight_alpha * dt * sc.alpha_lo);
            sp.bounds(ia(j), sc.alpha_lo.max(a - rho), sc.alpha_hi.min(a + rho));
            cap_rows.push(sp.inequalities());
            sp.bounds(io(j), f64::NEG_INFINITY, omega_cap[j % M]);
        }
        for (j, a) in self.prefix.iter().enumerate() {
            sp.equal(vec![(ia(j), 1.0)], *a);
        }
        for i in 0..M {
            sp.equal(vec![(ip(i), 1.0)], sc.phi0[i]);
            sp.equal(vec![(io(i), 1.0)], sc.omega0[i]);
        }
        let el = sc.lambda.map(|l| (-l * dt).exp());
        let gl = sc.lambda.map(|l| -(-l * dt).exp_m1() / l);
        let dv = sc.alpha_rate_max * dt;
        for k in 0..knots - 1 {
            for i in 0..M {
                let (j, next) = (k * M + i, (k + 1) * M + i);
                sp.at_most(vec![(ia(next), 1.0), (ia(j), -1.0)], dv);
                sp.at_most(vec![(ia(next), -1.0), (ia(j), 1.0)], dv);
                for ja in [j, next] {
                    let (f, fx, fa) = exponential_step(phi[j], alpha[ja], self.w[k][i], dt);
                    // Φ_{k+1} ≥ f + fx (Φ_k − Φ̄_k) + fa (α − ᾱ)
                    sp.at_most(
                        vec![(ip(next), -1.0), (ip(j), fx), (ia(ja), fa)],
                        -f + fx * phi[j] + fa * alpha[ja],
                    );
                }
                for jp in [j, next] {
                    sp.at_most(vec![(io(next), -1.0), (io(j), el[i]), (ip(jp), gl[i])], 0.0);
                }
            }
        }
        if let Some(cap) = u_cap {
            let it = (alpha, phi, omega);
            for k in 0..knots {
                let knot = self.knot_bounds(k);
                self.add_actuator_rows(&mut sp, (k, k, &knot), it, &cap);
            }
            // The certificate takes each interval's larger bandwidth knot with its tube:
            // the crossed pairs, with the interval's own reference bounds.
            for (k, bounds) in self.interval_bounds.iter().enumerate() {
                self.add_actuator_rows(&mut sp, (k, k + 1, bounds), it, &cap);
                self.add_actuator_rows(&mut sp, (k + 1, k, bounds), it, &cap);
            }
        }
        (sp, cap_rows)
    }

    /// The rows `g_r(Φ_k, Ω_k, α_ka) ≤ cap_r` for every input `r`, with the reference's
    /// bounds `bounds`, linearised about the iterate in the `3M` variables of the tube knot
    /// `k` and the bandwidth knot `ka` (forward differences; `g` is bilinear in `α` and `Φ`
    /// and monotone in every argument).
    fn add_actuator_rows(
        &self,
        sp: &mut Subproblem,
        (k, ka, bounds): (usize, usize, &ReferenceBounds<f64, M>),
        (alpha, phi, omega): (&[f64], &[f64], &[f64]),
        cap: &[f64; M],
    ) {
        let (knot, aknot) = (k * M..(k + 1) * M, ka * M..(ka + 1) * M);
        let (a0, p0, o0) = (&alpha[aknot], &phi[knot.clone()], &omega[knot]);
        let g = |p: &[f64], o: &[f64], a: &[f64]| self.command_bound_with(bounds, p, o, a);
        let Some(g0) = g(p0, o0, a0) else {
            return;
        };
        let h = |x: f64| 1e-6 * (1.0 + x.abs());
        // slopes[r·M + i][c]: ∂g_r / ∂(α, Φ, Ω)_i, c = 0, 1, 2.
        let mut slopes = vec![[0.0; 3]; M * M];
        for i in 0..M {
            #[allow(clippy::needless_range_loop)] // c picks the variable and the slot
            for c in 0..3 {
                let (mut a, mut p, mut o) = (a0.to_vec(), p0.to_vec(), o0.to_vec());
                let x = match c {
                    0 => &mut a[i],
                    1 => &mut p[i],
                    _ => &mut o[i],
                };
                let step = h(*x);
                *x += step;
                if let Some(g) = g(&p, &o, &a) {
                    for r in 0..M {
                        slopes[r * M + i][c] = (g[r] - g0[r]) / step;
                    }
                }
            }
        }
        for r in 0..M {
            let mut row = Vec::with_capacity(3 * M);
            let mut rhs = cap[r] - g0[r];
            for i in 0..M {
                let (j, ja) = (k * M + i, ka * M + i);
                let [ga, gp, go] = slopes[r * M + i];
                row.extend([(phi_var(j), gp), (omega_var(j), go), (alpha_var(ja), ga)]);
                rhs += gp * phi[j] + go * omega[j] + ga * alpha[ja];
            }
            sp.at_most(row, rhs);
        }
    }

    /// The initial guess: after the fixed prefix, `α_i` ramps at the rate limit towards the
    /// least constant level `α_c,i` whose re-propagated `Ω_i` meets `Ω_max,i` (bisection, one
    /// propagation each, per output: the outputs' tubes are independent), or towards `α_hi`
    /// when none does.
    fn initial_guess(&self) -> Vec<f64> {
        let sc = &self.sc;
        let np = self.prefix.len() / M;
        let t_last = self.t[np - 1];
        let towards = |level: &[f64; M]| -> Vec<f64> {
            let mut out = Vec::with_capacity(self.t.len() * M);
            for (k, t) in self.t.iter().enumerate() {
                for (i, level) in level.iter().enumerate() {
                    out.push(match self.prefix.get(k * M + i) {
                        Some(a) => *a,
                        None => {
                            let a_last = self.prefix[(np - 1) * M + i];
                            let reach = sc.alpha_rate_max * (t - t_last);
                            level.clamp(a_last - reach, a_last + reach)
                        }
                    });
                }
            }
            out
        };
        let meets = |i: usize, alpha: &[f64]| {
            let (_, omega) = self.propagate(alpha);
            omega
                .iter()
                .skip(i)
                .step_by(M)
                .all(|o| *o <= sc.omega_max[i])
        };
        let mut level = [sc.alpha_hi; M];
        for i in 0..M {
            if !meets(i, &towards(&level)) {
                continue;
            }
            level[i] = sc.alpha_lo;
            if meets(i, &towards(&level)) {
                continue;
            }
            let (mut lo, mut hi) = (sc.alpha_lo, sc.alpha_hi);
            while hi - lo > 1e-3 * (sc.alpha_hi - sc.alpha_lo) {
                let mid = 0.5 * (lo + hi);
                level[i] = mid;
                if meets(i, &towards(&level)) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            level[i] = hi;
        }
        towards(&level)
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
            // Clarabel alone: this problem's second solve is no faster warm (12 iterations of
            // 0.12 ms each against Clarabel's ≈ 1 ms, measured on wing rock), and the warm
            // method's own KKT setup would come on top.
            cache: SolverCache::default(),
        };
        let out = scp::solve(&mut run, self.initial_guess(), settings);
        let (tube, certificate) = match out.certified {
            Some((tube, certificate, _)) => (Some(tube), certificate),
            None => (None, Certificate::default()),
        };
        let mut plan = self.plan(
            &out.iterate,
            tube.as_ref(),
            out.status,
            out.iterations,
            start.elapsed().as_secs_f64() * 1e3,
            certificate,
        );
        plan.solves = run.cache.counts;
        plan
    }

    /// One descent from `alpha` with `Ω` capped at `cap`: a step is accepted when the
    /// re-propagated `Ω` meets the cap within `feasibility_tol`, else the longest fraction
    /// of it that does ([`crate::scp`]).
    fn descend(
        &self,
        alpha: &mut Vec<f64>,
        iterations: &mut usize,
        (cap, u_cap): ([f64; M], Option<[f64; M]>),
        settings: &ScpSettings,
        cache: &mut SolverCache,
    ) -> Result<bool, PlanStatus> {
        let sc = &self.sc;
        let radius = settings.bandwidth_trust_region * (sc.alpha_hi - sc.alpha_lo);
        let mut rho = radius;
        let (mut phi, mut omega) = self.propagate(alpha);
        while *iterations < settings.max_iterations {
            *iterations += 1;
            let (sp, cap_rows) = self.subproblem((alpha, &phi, &omega), rho, &cap, u_cap);
            let sol = match sp.solve_reusing(settings.solver_tolerance, cache) {
                Ok(s) => s,
                Err(SolveFailure::Infeasible) if rho < sc.alpha_hi - sc.alpha_lo => {
                    rho *= 2.0;
                    continue;
                }
                Err(SolveFailure::Infeasible) => {
                    return Err(PlanStatus::Infeasible {
                        binding: Infeasibility::OmegaUnreachable {
                            omega_cap: cap.to_vec(),
                            alpha_hi: sc.alpha_hi,
                            command_bound: u_cap.map(|u| u.to_vec()),
                        },
                    });
                }
                Err(e) => {
                    return Err(PlanStatus::SolverError {
                        failure: SolverFailure::Subproblem(e),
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
            let limit = cap.map(|c| c * (1.0 + settings.feasibility_tol));
            let step = new_alpha
                .iter()
                .zip(alpha.iter())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            if !Self::within(&new_omega, &limit) {
                // The linearisation overshot: shrink the trust region, and before another
                // solve try fractions of the step (a propagation each). The cost is
                // convex, so a point on the segment costs no more than its ends.
                rho *= 0.5;
                let searched = self.longest_feasible_step(alpha, &new_alpha, &limit);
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
    fn certificate(&self, alpha: &[f64]) -> Option<Certified<M>> {
        let sc = &self.sc;
        let tube = self.certified_tube(alpha)?;
        let mut omega_margin = f64::INFINITY;
        let mut excess = Excess::default();
        for i in 0..M {
            let worst = tube.omega_max.iter().fold(0.0f64, |a, b| a.max(b[i]));
            omega_margin = omega_margin.min(sc.omega_max[i] - worst);
            Excess::keep(&mut excess.omega, worst - sc.omega_max[i], sc.omega_max[i]);
        }
        let rate = alpha
            .iter()
            .zip(&alpha[M..])
            .fold(0.0f64, |m, (a, b)| m.max((b - a).abs() / sc.dt));
        let in_range = alpha.iter().fold(f64::INFINITY, |m, a| {
            m.min((a - sc.alpha_lo).min(sc.alpha_hi - a))
        });
        let mut certificate = Certificate {
            certified: false,
            fine_dt: tube.fine_dt,
            points: tube.points,
            margins: vec![
                (Constraint::OmegaMax, omega_margin),
                (
                    Constraint::AlphaRate,
                    sc.alpha_rate_max * (1.0 + 1e-9) - rate,
                ),
                (Constraint::AlphaRange, in_range),
            ],
        };
        if let Some(u_max) = sc.u_max {
            let worst = self.worst_command(alpha, &tube)?;
            let mut margin = f64::INFINITY;
            for (limit, u) in u_max.iter().zip(worst.iter()) {
                margin = margin.min(limit - u);
                Excess::keep(&mut excess.actuator, u - limit, *limit);
            }
            certificate.margins.push((Constraint::Actuator, margin));
        }
        certificate.certified = certificate.margins.iter().all(|(_, m)| *m >= 0.0);
        Some((tube, certificate, excess))
    }

    fn plan(
        &self,
        alpha: &[f64],
        tube: Option<&CertifiedTube<M>>,
        status: PlanStatus,
        scp_iterations: usize,
        solve_ms: f64,
        certificate: Certificate,
    ) -> Plan {
        let sc = &self.sc;
        let mut outs = vec![OutputPlan::default(); M];
        let knots = self.t.len();
        for (k, t) in self.t.iter().enumerate() {
            let r = self.reference.sample(*t);
            let f_hat = nominal_drift(&self.model, &r.state(), &self.unc.theta);
            let u = self.model.solve_input(&r.state(), &(r.yddot - f_hat));
            let maxima = tube.and_then(|tb| tb.row_maxima(k));
            for (i, out) in outs.iter_mut().enumerate() {
                out.y.push(r.y[i]);
                out.ydot.push(r.ydot[i]);
                out.yddot.push(r.yddot[i]);
                out.u.push(u.map_or(f64::NAN, |u| u[i]));
                out.alpha.push(alpha[k * M + i]);
                let v = if k + 1 < knots {
                    (alpha[(k + 1) * M + i] - alpha[k * M + i]) / sc.dt
                } else {
                    0.0
                };
                out.v.push(v);
                if let Some(tb) = tube {
                    out.phi.push(tb.phi[k][i]);
                    out.omega.push(tb.omega[k][i]);
                    if let Some((pm, om)) = &maxima {
                        out.phi_max.push(pm[i]);
                        out.omega_max.push(om[i]);
                    }
                }
            }
        }
        Plan {
            t: self.t.clone(),
            outputs: outs,
            model: PlanModel::of(&self.unc, &self.gains),
            phi0: sc.phi0.to_vec(),
            omega0: sc.omega0.to_vec(),
            status,
            scp_iterations,
            solves: SolveCounts::default(),
            solve_ms,
            cost: self.cost(alpha),
            certificate,
        }
    }
}

/// The largest relative excess of a failed certificate over all outputs, `(Ω − Ω_max)⁺/Ω_max`,
/// and over all inputs, `(u − u_max)⁺/u_max` (what [`BandwidthRun::tighten`] cuts by; the
/// certificate's margins are absolute, in each output's and input's own units).
#[derive(Clone, Copy, Debug, Default)]
struct Excess {
    /// `(Ω − Ω_max, Ω_max)` of the output with the largest relative excess.
    omega: (f64, f64),
    /// `(u − u_max, u_max)` of the input with the largest relative excess.
    actuator: (f64, f64),
}

impl Excess {
    /// Keeps `(by, of)` in `slot` when its relative excess `by/of` is the larger.
    fn keep(slot: &mut (f64, f64), by: f64, of: f64) {
        if by > 0.0 && (slot.0 <= 0.0 || by / of > slot.0 / slot.1) {
            *slot = (by, of);
        }
    }
    /// `1.5 × by / of + 10⁻⁴`: the cut of a failed excess.
    fn cut((by, of): (f64, f64)) -> f64 {
        1.5 * by / of + 1e-4
    }
}

/// A certified iterate: the fine-grid tube, the certificate and the relative excesses.
type Certified<const M: usize> = (CertifiedTube<M>, Certificate, Excess);

/// A bandwidth SCP run for the driver ([`scp::solve`]): the problem, the relative margin
/// taken off `Ω_max` by failed certifications, and one Clarabel solver for the whole run
/// (every subproblem has the same pattern).
struct BandwidthRun<'a, Mo, R, const P: usize, const M: usize> {
    problem: &'a BandwidthProblem<Mo, R, P, M>,
    margin: f64,
    /// The relative margin taken off `u_max` by failed certifications.
    actuator_margin: f64,
    cache: SolverCache,
}

impl<Mo: Model<f64, M, P>, R: Trajectory<M>, const P: usize, const M: usize> ScpProblem
    for BandwidthRun<'_, Mo, R, P, M>
{
    type Iterate = Vec<f64>;
    type Certified = Certified<M>;

    fn descend(
        &mut self,
        alpha: &mut Vec<f64>,
        iterations: &mut usize,
        settings: &ScpSettings,
    ) -> Result<bool, PlanStatus> {
        let sc = &self.problem.sc;
        let cap = sc.omega_max.map(|o| o * (1.0 - self.margin));
        let u_cap = sc
            .u_max
            .map(|u| u.map(|u| u * (1.0 - self.actuator_margin)));
        self.problem
            .descend(alpha, iterations, (cap, u_cap), settings, &mut self.cache)
    }

    fn certify(&self, alpha: &Vec<f64>) -> Option<Self::Certified> {
        self.problem.certificate(alpha)
    }

    fn verdict(&self, (_, certificate, _): &Self::Certified) -> Result<(), (Constraint, f64)> {
        if certificate.certified {
            return Ok(());
        }
        let (name, by) = certificate
            .binding()
            .copied()
            .unwrap_or((Constraint::OmegaMax, 0.0));
        Err((name, -by))
    }

    /// Lowers the cap on `Ω`, and the one on the command, by 1.5× the largest relative
    /// excess over the outputs (inputs) where the certificate failed. (When only a margin of
    /// another kind failed — the rate or the range of `α` — the `Ω` cap is lowered by that
    /// margin relative to `Ω_max`, as before the actuator limit existed.)
    fn tighten(&mut self, (_, certificate, excess): &Self::Certified) -> bool {
        let sc = &self.problem.sc;
        if sc.u_max.is_some() && excess.actuator.0 > 0.0 {
            self.actuator_margin += Excess::cut(excess.actuator);
            if excess.omega.0 > 0.0 {
                self.margin += Excess::cut(excess.omega);
            }
        } else if excess.omega.0 > 0.0 {
            self.margin += Excess::cut(excess.omega);
        } else {
            let least = sc.omega_max.iter().fold(f64::INFINITY, |m, x| m.min(*x));
            let by = certificate.binding().map_or(0.0, |(_, m)| *m);
            self.margin += 1.5 * (-by).max(0.0) / least + 1e-4;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::shipped;

    fn problem(name: &str) -> crate::problems::wing_rock::WingRockProblem {
        crate::problems::wing_rock::WingRockProblem::new(&shipped(name).into_wing_rock().unwrap())
            .unwrap()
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
        assert!(worst(&guess) <= sc.omega_max[0]);
        let level = guess.iter().fold(0.0f64, |m, a| m.max(*a));
        assert!(level > sc.alpha_lo && level < sc.alpha_hi, "{level}");
        let lower: Vec<f64> = guess.iter().map(|a| a.min(level - 0.01)).collect();
        assert!(worst(&lower) > sc.omega_max[0]);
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
        let (sp, _) = p.subproblem((&alpha, &phi, &omega), radius, &p.sc.omega_max, None);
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
        assert!(worst(&to) > sc.omega_max[0]);
        let (cand, phi) = p.longest_feasible_step(&from, &to, &sc.omega_max).unwrap();
        assert!(worst(&cand) <= sc.omega_max[0]);
        assert_eq!(phi, p.propagate(&cand).0);
        let tau = (sc.alpha_hi - cand[0]) / (sc.alpha_hi - sc.alpha_lo);
        let further: Vec<f64> = from
            .iter()
            .zip(&to)
            .map(|(a, b)| a + (tau + 1.0 / 64.0) * (b - a))
            .collect();
        assert!(worst(&further) > sc.omega_max[0], "tau {tau}");
    }

    /// `ÿ_i = −a_i sin y_i + u_i + d_i`: `channels` independent pendulums, one parameter
    /// each (`P = M`), so an `M`-output plan must be the one-output plans side by side.
    #[derive(Clone, Copy)]
    struct Pendulums;

    impl<const M: usize> Model<f64, M, M> for Pendulums {
        fn known_part(&self, _: &firmware_core::model::OutputState<f64, M>) -> SVector<f64, M> {
            SVector::zeros()
        }
        fn regressor(
            &self,
            x: &firmware_core::model::OutputState<f64, M>,
        ) -> nalgebra::SMatrix<f64, M, M> {
            nalgebra::SMatrix::from_diagonal(&x.y.map(|y| -y.sin()))
        }
        fn regressor_magnitude_bound(
            &self,
            y: &SVector<f64, M>,
            _: &SVector<f64, M>,
        ) -> nalgebra::SMatrix<f64, M, M> {
            nalgebra::SMatrix::from_diagonal(&y.map(|y| y.min(1.0)))
        }
        fn known_part_magnitude_bound(
            &self,
            _: &SVector<f64, M>,
            _: &SVector<f64, M>,
        ) -> SVector<f64, M> {
            SVector::zeros()
        }
        fn regressor_rate_bound(
            &self,
            _: &SVector<f64, M>,
            ydot: &SVector<f64, M>,
            _: &SVector<f64, M>,
        ) -> nalgebra::SMatrix<f64, M, M> {
            nalgebra::SMatrix::from_diagonal(ydot)
        }
        fn known_part_rate_bound(
            &self,
            _: &SVector<f64, M>,
            _: &SVector<f64, M>,
            _: &SVector<f64, M>,
        ) -> SVector<f64, M> {
            SVector::zeros()
        }
        fn input_matrix(
            &self,
            _: &firmware_core::model::OutputState<f64, M>,
        ) -> nalgebra::SMatrix<f64, M, M> {
            nalgebra::SMatrix::identity()
        }
        fn solve_input(
            &self,
            _: &firmware_core::model::OutputState<f64, M>,
            v: &SVector<f64, M>,
        ) -> Option<SVector<f64, M>> {
            Some(*v)
        }
        fn input_inverse_bound(
            &self,
            _: &SVector<f64, M>,
            _: &SVector<f64, M>,
        ) -> Option<nalgebra::SMatrix<f64, M, M>> {
            Some(nalgebra::SMatrix::identity())
        }
    }

    fn pendulum_spec<const M: usize>(
        lo: [f64; M],
        hi: [f64; M],
        omega_max: [f64; M],
    ) -> BandwidthSpec<M, M> {
        BandwidthSpec {
            theta_lo: lo,
            theta_hi: hi,
            disturbance_bound: [0.5; M],
            eta: [0.1; M],
            lambda: [2.0; M],
            alpha_lo: 2.0,
            alpha_hi: 10.0,
            alpha_rate_max: 5.0,
            alpha0: [2.0; M],
            phi0: [0.3; M],
            omega0: [0.0; M],
            omega_max,
            t_final: 8.0,
            dt: 0.05,
            certify_dt: 1e-3,
            weight_alpha: 0.1,
            u_max: None,
            input_gain_bound: [[0.0; M]; M],
        }
    }

    fn swings<const M: usize>(amplitude: [f64; M]) -> crate::trajectory::MinJerkSteps<M> {
        use crate::trajectory::{MinJerkMove, MinJerkSteps};
        let a = SVector::from(amplitude);
        let mv = |t0: f64, t1: f64, from: f64, to: f64| MinJerkMove {
            t0,
            t1,
            from: a * from,
            to: a * to,
        };
        MinJerkSteps::new(
            SVector::zeros(),
            vec![
                mv(1.0, 3.0, 0.0, 1.0),
                mv(4.0, 6.5, 1.0, -1.0),
                mv(7.0, 7.8, -1.0, 0.0),
            ],
        )
        .unwrap()
    }

    /// The multi-output planner on two independent channels (different boxes, swings and
    /// requirements) is the two one-output planners side by side: certified, each output's
    /// `Ω` within its own `Ω_max`, each channel needing more bandwidth than `α_lo`, and the
    /// cost the sum of the channels' costs within the SCP's cost tolerance. A fixed prefix
    /// is kept knot-major.
    #[test]
    fn two_independent_outputs_plan_as_two_one_output_problems() {
        let settings = ScpSettings::default();
        let (lo, hi, omega_max, amp) = ([8.0, 3.0], [12.0, 6.0], [0.15, 0.1], [0.8, 0.5]);
        let two =
            BandwidthProblem::with_model(Pendulums, &pendulum_spec(lo, hi, omega_max), swings(amp))
                .unwrap();
        let plan = two.solve(&settings);
        assert_eq!(plan.status, PlanStatus::Solved);
        assert!(plan.certificate.certified, "{:?}", plan.certificate);
        assert_eq!(plan.outputs.len(), 2);
        let mut separate = 0.0;
        for i in 0..2 {
            let one = BandwidthProblem::with_model(
                Pendulums,
                &pendulum_spec([lo[i]], [hi[i]], [omega_max[i]]),
                swings([amp[i]]),
            )
            .unwrap()
            .solve(&settings);
            assert!(one.certificate.certified);
            let worst = plan.outputs[i].omega.iter().fold(0.0f64, |m, o| m.max(*o));
            assert!(worst <= omega_max[i], "output {i}: {worst}");
            let peak = plan.outputs[i].alpha.iter().fold(0.0f64, |m, a| m.max(*a));
            assert!(peak > 2.5, "output {i} uses its bandwidth: {peak}");
            println!(
                "output {i}: cost alone {:.4}, peak alpha {peak:.3}",
                one.cost
            );
            separate += one.cost;
        }
        println!(
            "two outputs: cost {:.4}, separately {separate:.4}",
            plan.cost
        );
        assert!((plan.cost - separate).abs() <= settings.cost_tol * separate);
        // Re-plan with the flown prefix of both outputs (knot-major).
        let mut again = two;
        let prefix: Vec<f64> = (0..=20)
            .flat_map(|k| plan.outputs.iter().map(move |o| o.alpha[k]))
            .collect();
        again.fix_prefix(&prefix);
        let replan = again.solve(&settings);
        assert!(replan.certificate.certified);
        for (i, o) in replan.outputs.iter().enumerate() {
            assert_eq!(&o.alpha[..=20], &plan.outputs[i].alpha[..=20]);
        }
    }

    /// The actuator limit with two outputs: each input's limit below its unconstrained
    /// command bound binds (certified, margin ≥ 0, dearer: 23.30 → 35.54), and the bound of
    /// the result is within each limit.
    #[test]
    fn an_actuator_limit_binds_on_every_input_of_a_two_output_plan() {
        let settings = ScpSettings::default();
        let mut spec = pendulum_spec([8.0, 3.0], [12.0, 6.0], [0.15, 0.1]);
        let problem = BandwidthProblem::with_model(Pendulums, &spec, swings([0.8, 0.5])).unwrap();
        let free = problem.solve(&settings);
        let alpha = |p: &Plan| -> Vec<f64> {
            (0..p.t.len())
                .flat_map(|k| p.outputs.iter().map(move |o| o.alpha[k]))
                .collect()
        };
        let unconstrained = problem.command_bound(&alpha(&free)).unwrap();
        let u_max = unconstrained.map(|u| 0.97 * u);
        spec.u_max = Some(u_max);
        let problem = BandwidthProblem::with_model(Pendulums, &spec, swings([0.8, 0.5])).unwrap();
        let plan = problem.solve(&settings);
        println!(
            "unconstrained {unconstrained:?} (cost {:.4}); limited {u_max:?}: {:?}, cost {:.4}, {:?}",
            free.cost, plan.status, plan.cost, plan.certificate.margins
        );
        assert!(plan.certificate.certified, "{:?}", plan.status);
        let bound = problem.command_bound(&alpha(&plan)).unwrap();
        for r in 0..2 {
            assert!(
                bound[r] <= u_max[r],
                "input {r}: {} > {}",
                bound[r],
                u_max[r]
            );
        }
        assert!(plan.cost > free.cost);
    }

    /// A failed certificate is cut by the largest *relative* excess over the outputs, in
    /// each output's own scale: 5 % over `Ω_max = 0.1` outweighs 1 % over `Ω_max = 10`
    /// (in absolute terms 0.005 against 0.1), and the cut is 1.5 × 5 % (not 1.5 × 0.1/0.1).
    #[test]
    fn a_failed_certificate_is_cut_by_its_largest_relative_excess() {
        let mut slot = (0.0, 1.0);
        Excess::keep(&mut slot, 0.005, 0.1);
        Excess::keep(&mut slot, 0.1, 10.0);
        Excess::keep(&mut slot, -1.0, 1.0);
        assert_eq!(slot, (0.005, 0.1));
        assert!((Excess::cut(slot) - (1.5 * 0.05 + 1e-4)).abs() < 1e-15);
        let mut none = (0.0, 1.0);
        Excess::keep(&mut none, -0.2, 0.1);
        assert_eq!(none.0, 0.0);
    }
}
