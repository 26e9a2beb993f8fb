//! Collision-avoidance DTMPC, the trajectory-and-tube planner (thesis Problem 6, SPEC
//! §3–§5), for any [`TrajectoryModel`] with `M` position outputs (`M = 1, 2, 3`; unit
//! nominal input gain `B̂ = I`, optionally uncertain, `|B̃| ≤ Δ_B`); the drag model
//! ([`Drag`], [`CollisionProblem::new`]) is the shipped instance, in three outputs (the
//! thesis's vehicle) or two (a planar vehicle).
//!
//! Decision on `N + 1` knots, per output: nominal position `r`, velocity `v`, acceleration
//! `a` (linear between knots: a C² cubic spline, [`iterate`]), bandwidth `α` and the tube
//! `Φ`, `Ω`. Written for the drag model:
//!
//! ```text
//! min  Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f ‖α_N − α_lo‖²,     e = a + Ĉ‖v‖v (effort)
//! s.t. spline rows between knots, boundary states                         (dynamics)
//!      Φ_{k+1} ≥ f(Φ_k, α_j, w_l), j, l ∈ {k, k+1};  Ω_{k+1} ≥ e^{−λΔt}Ω_k + (1 − e^{−λΔt})Φ_j/λ
//!      w = θ̃‖v‖|v_i| + Δ_B|u*| + D + η  (state-dependent)  or its bound (constant)  (tube)
//!      α ∈ [α_lo, α_hi], |α_{k+1} − α_k| ≤ v_max Δt                             (bandwidth)
//!      |v_k,i| + β_k,i + Φ_l,i + λΩ_l,i ≤ ṙ_max, l ∈ {k−1, k, k+1}               (speed)
//!      ‖e_k‖ + ū_fb,k ≤ u_max, ū_fb sound over the tube, with Δ_B                (actuator)
//!      n̂_kᵀH(r_k − p_c) − r_o − s(chord) ≥ ‖HΩ_k‖                              (obstacles)
//! ```
//!
//! One module per part: `layout` names the subproblem's columns, `families` holds one
//! function per constraint family (its rows, and its true violation for the merit),
//! `descent` the SCvx descent, [`certify`] the fine-grid certificate and the local
//! tightening, [`horizon`] minimum time, the ADTMPC re-plan and receding horizon, and
//! `terms` what the rows need from the model (forcing, effort, `ū_fb`). The non-convex
//! parts — the drift in `e`, the forcing, the products `αΦ`, `ū_fb`, the obstacle normals —
//! are linearised about the last iterate; the SCP ([`crate::scp`]) accepts a step on the true
//! merit and the plan is certified on the fine grid against every constraint
//! ([`CollisionProblem::certify`]); a failure tightens the failed intervals' knots only.

// Knot arrays (r, v, a, α, Φ, Ω) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

pub mod certify;
mod descent;
pub(crate) mod families;
pub mod horizon;
pub mod iterate;
mod layout;
mod terms;
#[cfg(test)]
mod tests;

pub use certify::{Certified, Margins, Tightening};
pub use horizon::{
    adaptive_replan, minimum_time, receding_horizon, stitch, HorizonAttempt, MinimumTimePlan,
    Segment,
};
pub use iterate::Iterate;

use super::trajectory_model::TrajectoryModel;
use crate::plan::{Certificate, Constraint, OutputPlan, Plan, PlanModel, PlanStatus, SolveCounts};
use crate::scenario::{CollisionScenario, UncertaintyKind};
use crate::scp::{self, ScpSettings};
use crate::subproblem::SolverCache;
use crate::trajectory::CubicSpline;
use crate::Error;
use descent::{CollisionRun, Descent};
use families::obstacles::Obstacle;
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::Drag;
use firmware_core::tube::BandwidthLimits;
use firmware_core::InputError;
use horizon::FreeTime;
use nalgebra::{SMatrix, SVector, Vector1};

/// A vector of the plan's `M` outputs.
pub(crate) type V<const M: usize> = SVector<f64, M>;

/// Penalty weight on constraint slacks and on re-propagated violations (the merit).
pub(crate) const PENALTY: f64 = 100.0;

/// The problem built from a validated scenario, for a model `Mo` with `M` position outputs
/// and `P` parameters (the drag model by default, [`CollisionProblem::new`]; any
/// [`TrajectoryModel`] by [`CollisionProblem::with_model`]).
#[derive(Clone, Debug)]
pub struct CollisionProblem<
    Mo: TrajectoryModel<M, P> = Drag<f64, 3>,
    const M: usize = 3,
    const P: usize = 1,
> {
    sc: CollisionScenario,
    unc: Uncertainty<f64, M, P>,
    /// `(I − Δ_B)⁻¹` (the identity with a known input gain).
    gain_inverse: SMatrix<f64, M, M>,
    gains: SlidingGains<f64, M>,
    model: Mo,
    /// `Δ_F` over the speed box, with constant uncertainty
    /// ([`TrajectoryModel::model_error_over_speeds`]).
    model_error_bound: Option<V<M>>,
    /// Per knot: extra clearance added to every obstacle radius, and reductions of `ṙ_max`
    /// and `u_max`, after failed certifications of the intervals meeting at the knot.
    tightening: Tightening,
    /// Bandwidth and acceleration fixed at the first knot (a re-plan continues the last plan).
    start: Option<(V<M>, V<M>)>,
    /// Free final time (minimum time), or the scenario's fixed horizon.
    free_time: Option<FreeTime>,
    /// The scenario's boundary states and initial tube, as vectors.
    r0: V<M>,
    rf: V<M>,
    v0: V<M>,
    vf: V<M>,
    phi0: V<M>,
    omega0: V<M>,
    obstacles: Vec<Obstacle<M>>,
}

/// Bandwidth and speed near obstacles versus in open space along a plan (thesis Figs. 4-1,
/// 4-4): knots whose distance to the nearest obstacle surface is below `within` are near.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Distance from the obstacle surfaces that counts as near (m).
    pub within: f64,
    /// Knots near obstacles.
    pub knots_near: usize,
    /// Knots in open space.
    pub knots_open: usize,
    /// Mean bandwidth over the obstacles' axes (those `H` weighs) near obstacles.
    pub mean_alpha_near: f64,
    /// Mean bandwidth over the obstacles' axes in open space.
    pub mean_alpha_open: f64,
    /// Mean speed `‖ṙ*‖` near obstacles.
    pub mean_speed_near: f64,
    /// Mean speed in open space.
    pub mean_speed_open: f64,
}

impl CollisionProblem {
    /// Builds the problem of the thesis's vehicle: the drag model ([`Drag`]) in three
    /// position outputs with the scenario's gravity and `C_d` box ([`Self::drag`] for any
    /// number of outputs).
    pub fn new(sc: &CollisionScenario) -> Result<Self, Error> {
        Self::drag(sc)
    }
}

impl<const M: usize> CollisionProblem<Drag<f64, M>, M, 1> {
    /// Builds the problem of the drag model ([`Drag`] with the scenario's gravity and `C_d`
    /// box) for a scenario with `M` position outputs, e.g.
    /// `CollisionProblem::<_, 2, 1>::drag(&sc)` for a planar vehicle.
    pub fn drag(sc: &CollisionScenario) -> Result<Self, Error> {
        if sc.outputs() != M {
            return Err(Error::InvalidInput(format!(
                "the scenario has {} position outputs, the problem {M}",
                sc.outputs()
            )));
        }
        let theta = ParamBox::new(Vector1::new(sc.cd_lo), Vector1::new(sc.cd_hi))?;
        Self::with_model(Drag::new(V::from_fn(|i, _| sc.gravity[i])), theta, sc)
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// Builds the problem for `model` with the parameter box `theta` from a validated scenario
    /// with `M` position outputs (the scenario's `cd_lo`, `cd_hi` and `gravity` are the drag
    /// model's, and unused here; its `input_gain_bound` is `Δ_B` on every axis, see
    /// [`Self::with_input_gain`] for a full matrix). Errors: a scenario of another output
    /// count, a model with a nominal input gain other than the identity at the start state
    /// (the planner's class, [`TrajectoryModel`]), constant uncertainty without
    /// [`TrajectoryModel::model_error_over_speeds`], or invalid tube parameters.
    pub fn with_model(
        model: Mo,
        theta: ParamBox<f64, P>,
        sc: &CollisionScenario,
    ) -> Result<Self, Error> {
        if sc.outputs() != M || sc.phi0.len() != M || sc.omega0.len() != M {
            return Err(Error::InvalidInput(format!(
                "the scenario has {} position outputs, the problem {M}",
                sc.outputs()
            )));
        }
        let vec = |v: &[f64]| V::<M>::from_fn(|i, _| v.get(i).copied().unwrap_or(0.0));
        let start = OutputState::new(vec(&sc.r0), vec(&sc.v0));
        if model.input_matrix(&start) != SMatrix::<f64, M, M>::identity() {
            return Err(Error::UnsupportedModel(
                "the trajectory planner needs a unit nominal input gain (B̂ = I)".into(),
            ));
        }
        let unc = Uncertainty::with_input_gain(
            theta,
            V::repeat(sc.disturbance_bound),
            SMatrix::identity() * sc.input_gain_bound,
        )?;
        let gains = SlidingGains::new(V::repeat(sc.lambda), V::repeat(sc.eta))?;
        let model_error_bound = match sc.uncertainty {
            UncertaintyKind::Constant => Some(
                model
                    .model_error_over_speeds(&unc.theta, sc.speed_max)
                    .ok_or(Error::UnsupportedModel("the model gives no model-error bound over the speed box (constant uncertainty)".into()))?,
            ),
            UncertaintyKind::StateDependent => None,
        };
        let mut p = Self {
            sc: sc.clone(),
            unc,
            gain_inverse: SMatrix::identity(),
            gains,
            model,
            model_error_bound,
            tightening: Tightening::zero(sc.intervals + 1),
            start: None,
            free_time: None,
            r0: vec(&sc.r0),
            rf: vec(&sc.rf),
            v0: vec(&sc.v0),
            vf: vec(&sc.vf),
            phi0: vec(&sc.phi0),
            omega0: vec(&sc.omega0),
            obstacles: sc.obstacles.iter().map(Obstacle::of).collect(),
        };
        p.gain_inverse = p.inverse_gain()?;
        Ok(p)
    }

    /// The problem with the input-gain bound `Δ_B` (element-wise non-negative, every row
    /// sum below 1: [`Uncertainty::with_input_gain`]) in place of the scenario's diagonal one.
    pub fn with_input_gain(mut self, delta_b: SMatrix<f64, M, M>) -> Result<Self, Error> {
        self.unc = Uncertainty::with_input_gain(self.unc.theta, self.unc.disturbance, delta_b)?;
        self.gain_inverse = self.inverse_gain()?;
        Ok(self)
    }

    /// `(I − Δ_B)⁻¹` of the problem's uncertainty.
    fn inverse_gain(&self) -> Result<SMatrix<f64, M, M>, Error> {
        (SMatrix::<f64, M, M>::identity() - self.unc.input_gain)
            .try_inverse()
            .ok_or_else(|| Error::InvalidInput("I − Δ_B is singular".into()))
    }

    /// The model.
    pub fn model(&self) -> &Mo {
        &self.model
    }

    /// The uncertainty the plan is made for (the box `Θ`, `D` on every axis, `Δ_B`): what the
    /// closed loop and the node fly it with. The box is this one, not the scenario's
    /// `cd_lo`, `cd_hi` (those built the drag problem's first box in [`Self::new`]; a
    /// re-plan on an identified box keeps the scenario as it was).
    pub fn uncertainty(&self) -> &Uncertainty<f64, M, P> {
        &self.unc
    }

    /// The sliding gains (`λ`, `η` on every axis).
    pub fn gains(&self) -> &SlidingGains<f64, M> {
        &self.gains
    }

    /// The bandwidth limits `[α_lo, α_hi]` and `v_max` the node enforces on a plan's `α`
    /// (the same with `alpha_fixed`: a constant `α` inside them).
    pub fn limits(&self) -> Result<BandwidthLimits<f64>, InputError> {
        let sc = &self.sc;
        BandwidthLimits::new(sc.alpha_lo, sc.alpha_hi, sc.alpha_rate_max)
    }

    /// The tube at `t = 0`, `(Φ0, Ω0)`.
    pub fn tube0(&self) -> (V<M>, V<M>) {
        (self.phi0, self.omega0)
    }

    /// The local tightening the certification rounds have left (zero before a solve).
    pub fn tightening(&self) -> &Tightening {
        &self.tightening
    }

    /// Fixes the bandwidth and the acceleration at the first knot: a re-plan that starts
    /// from a flown plan's knot keeps `α` within its rate limit and the reference `C²`.
    pub fn continue_from(&mut self, alpha: V<M>, acceleration: V<M>) {
        self.start = Some((alpha, acceleration));
    }

    /// The scenario.
    pub fn scenario(&self) -> &CollisionScenario {
        &self.sc
    }

    /// Whether `α` at knot `k` is a decision (else fixed: `alpha_fixed`, or the first knot of
    /// a continued plan).
    pub(crate) fn bandwidth_is_free(&self, k: usize) -> bool {
        self.sc.alpha_fixed.is_none() && !(k == 0 && self.start.is_some())
    }

    /// `Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f‖α_N − α_lo‖²`.
    pub fn scenario_cost(&self, it: &Iterate<M>) -> f64 {
        families::cost::scenario_cost(self, it)
    }

    /// [`Proximity`] statistics of an iterate (NaN where a class has no knot); the
    /// bandwidth is averaged over the axes the obstacles' `H` weighs (all axes without
    /// obstacles).
    pub fn proximity(&self, it: &Iterate<M>, within: f64) -> Proximity {
        let axes: Vec<usize> = (0..M)
            .filter(|&i| {
                self.obstacles.is_empty() || self.obstacles.iter().any(|o| o.shape[i] != 0.0)
            })
            .collect();
        let (mut near, mut open) = ((0usize, 0.0, 0.0), (0usize, 0.0, 0.0));
        for k in 0..it.r.len() {
            let d = self
                .obstacles
                .iter()
                .map(|o| o.surface_distance(&it.r[k]))
                .fold(f64::INFINITY, f64::min);
            let class = if d < within { &mut near } else { &mut open };
            class.0 += 1;
            class.1 += axes.iter().map(|&i| it.alpha[k][i]).sum::<f64>() / axes.len() as f64;
            class.2 += it.v[k].norm();
        }
        Proximity {
            within,
            knots_near: near.0,
            knots_open: open.0,
            mean_alpha_near: near.1 / near.0 as f64,
            mean_alpha_open: open.1 / open.0 as f64,
            mean_speed_near: near.2 / near.0 as f64,
            mean_speed_open: open.2 / open.0 as f64,
        }
    }

    /// Cubic-Hermite straight line from `(r0, v0)` to `(rf, vf)` (linear acceleration, so
    /// it is exactly a spline of this problem) at constant bandwidth.
    pub fn straight_line(&self, alpha: f64) -> Iterate<M> {
        self.straight_line_over(self.sc.t_final, alpha)
    }

    /// [`Self::straight_line`] over the horizon `tf` (the scenario's number of intervals).
    pub fn straight_line_over(&self, tf: f64, alpha: f64) -> Iterate<M> {
        let (r0, rf, v0, vf) = (self.r0, self.rf, self.v0, self.vf);
        let n = self.sc.intervals;
        let mut it = Iterate {
            r: vec![],
            v: vec![],
            a: vec![],
            alpha: vec![],
            dt: tf / n as f64,
        };
        for t in (0..=n).map(|k| k as f64 * tf / n as f64) {
            let s = t / tf;
            let (h00, h10, h01, h11) = (
                2.0 * s.powi(3) - 3.0 * s * s + 1.0,
                s.powi(3) - 2.0 * s * s + s,
                -2.0 * s.powi(3) + 3.0 * s * s,
                s.powi(3) - s * s,
            );
            let (d00, d10, d01, d11) = (
                6.0 * s * s - 6.0 * s,
                3.0 * s * s - 4.0 * s + 1.0,
                -6.0 * s * s + 6.0 * s,
                3.0 * s * s - 2.0 * s,
            );
            let (e00, e10, e01, e11) = (
                12.0 * s - 6.0,
                6.0 * s - 4.0,
                -12.0 * s + 6.0,
                6.0 * s - 2.0,
            );
            it.r.push(r0 * h00 + v0 * (h10 * tf) + rf * h01 + vf * (h11 * tf));
            it.v.push(r0 * (d00 / tf) + v0 * d10 + rf * (d01 / tf) + vf * d11);
            it.a.push(
                r0 * (e00 / (tf * tf)) + v0 * (e10 / tf) + rf * (e01 / (tf * tf)) + vf * (e11 / tf),
            );
            it.alpha
                .push(V::repeat(self.sc.alpha_fixed.unwrap_or(alpha)));
        }
        // A continued plan ramps from its fixed first bandwidth at the rate limit.
        if let (Some((a0, _)), None) = (self.start, self.sc.alpha_fixed) {
            let step = self.sc.alpha_rate_max * it.dt;
            for (k, a) in it.alpha.iter_mut().enumerate() {
                *a = a.zip_map(&a0, |c, s| {
                    let reach = step * k as f64;
                    c.clamp(s - reach, s + reach)
                });
            }
        }
        it
    }

    /// The straight line at the constant bandwidth (of 16 spread over `[α_lo, α_hi]`, or
    /// `alpha_fixed`) whose merit — cost plus penalised violations of the propagated tube —
    /// is least: the SCP then starts near the right bandwidth level. With a free horizon, the
    /// shortest such line (of 16 horizons spread over `[t_min, t_final]`) that meets the
    /// speed and actuator rows with its tube — the obstacles are left to the SCP — or the
    /// longest if none does. (Measured on `adtmpc-min-time`: from the line at 30 s the SCP
    /// ends in a local optimum at 23.72 s; from lines at 17–25 s at 23.06 s; this rule picks
    /// 20 s.)
    pub fn initial_guess(&self) -> Iterate<M> {
        let (lo, hi) = (self.sc.alpha_lo, self.sc.alpha_hi);
        let best_line = |tf: f64| {
            (0..16)
                .map(|j| self.straight_line_over(tf, lo + (hi - lo) * j as f64 / 15.0))
                .map(|it| {
                    let ev = self.evaluate(&it);
                    let limits: f64 = (0..it.r.len())
                        .map(|k| {
                            let [speed, actuator, _] =
                                self.knot_violations(&it, (&ev.phi, &ev.omega), k);
                            speed + actuator
                        })
                        .sum();
                    (ev.merit, limits, it)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
        };
        let Some(ft) = self.free_time else {
            return best_line(self.sc.t_final)
                .map(|(_, _, it)| it)
                .unwrap_or_else(|| self.straight_line(hi));
        };
        let n = self.sc.intervals as f64;
        let horizons = (0..16).map(|j| n * (ft.dt_lo + (ft.dt_hi - ft.dt_lo) * j as f64 / 15.0));
        let mut longest = None;
        for tf in horizons {
            let Some((_, limits, it)) = best_line(tf) else {
                continue;
            };
            if limits <= 0.0 {
                return it;
            }
            longest = Some(it);
        }
        longest.unwrap_or_else(|| self.straight_line(hi))
    }

    /// The spline through an iterate's knots.
    pub fn spline(&self, it: &Iterate<M>) -> Result<CubicSpline<M>, Error> {
        CubicSpline::new(it.times(), it.r.clone(), it.v.clone(), it.a.clone())
    }

    /// Solves by SCP from the initial guess ([`Self::initial_guess`]), certifies, tightens
    /// and resumes on failure.
    pub fn solve(&mut self, settings: &ScpSettings) -> (Plan, Option<Iterate<M>>) {
        let it = self.initial_guess();
        self.solve_from(it, settings)
    }

    /// Solves by SCP from `it` (a straight line, or a warm start such as the rest of a
    /// flown plan, [`Iterate::from_knot`]), certifies, tightens where the certificate failed
    /// and resumes. With a free horizon ([`Self::free_final_time`]) each round first
    /// descends with the knot spacing free, then polishes at the horizon found with it fixed
    /// (the dynamics exact again, the scenario's own cost), and certifies that.
    pub fn solve_from(
        &mut self,
        it: Iterate<M>,
        settings: &ScpSettings,
    ) -> (Plan, Option<Iterate<M>>) {
        let start = std::time::Instant::now();
        let st = Descent {
            // Whether a line search from `it` stays on the subproblem's linear rows (after
            // a full step it does).
            on_rows: self.on_rows(&it),
            // The trust region carries over between certification rounds: the tightened
            // problem is close to the last one.
            rho: settings.trust_region,
        };
        let mut run = CollisionRun {
            problem: self,
            st,
            caches: [
                SolverCache::new(settings.warm_start),
                SolverCache::new(settings.warm_start),
            ],
        };
        let out = scp::solve(&mut run, it, settings);
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        let solves = run.caches[0].counts + run.caches[1].counts;
        let mut plan = self.plan(
            &out.iterate,
            out.certified.as_ref(),
            out.status,
            out.iterations,
            elapsed,
        );
        plan.solves = solves;
        (plan, Some(out.iterate))
    }

    /// The plan of an iterate with its certificate (when one was computed).
    fn plan(
        &self,
        it: &Iterate<M>,
        cert: Option<&Certified<M>>,
        status: PlanStatus,
        scp_iterations: usize,
        solve_ms: f64,
    ) -> Plan {
        let sc = &self.sc;
        let mut outputs = vec![OutputPlan::default(); M];
        let t = it.times();
        for k in 0..t.len() {
            let u = self.command(&self.effort(&it.a[k], &it.r[k], &it.v[k]));
            for (i, o) in outputs.iter_mut().enumerate() {
                o.y.push(it.r[k][i]);
                o.ydot.push(it.v[k][i]);
                o.yddot.push(it.a[k][i]);
                o.u.push(u[i]);
                o.alpha.push(it.alpha[k][i]);
                o.v.push(if k + 1 < t.len() {
                    (it.alpha[k + 1][i] - it.alpha[k][i]) / it.dt
                } else {
                    0.0
                });
                if let Some(Certified { tube, .. }) = cert {
                    o.phi.push(tube.phi[k][i]);
                    o.omega.push(tube.omega[k][i]);
                    if let Some((pm, om)) = tube.row_maxima(k) {
                        o.phi_max.push(pm[i]);
                        o.omega_max.push(om[i]);
                    }
                }
            }
        }
        let mut certificate = Certificate::default();
        if let Some(Certified {
            margins: m,
            tube,
            points,
            ..
        }) = cert
        {
            certificate.fine_dt = tube.fine_dt;
            certificate.points = *points;
            if !sc.obstacles.is_empty() {
                certificate.margins.push((Constraint::Obstacle, m.obstacle));
            }
            certificate.margins.push((Constraint::Velocity, m.velocity));
            certificate.margins.push((Constraint::Actuator, m.actuator));
            certificate
                .margins
                .push((Constraint::Bandwidth, m.bandwidth));
            certificate.certified = certificate.margins.iter().all(|(_, v)| *v >= 0.0);
        }
        Plan {
            t,
            outputs,
            model: PlanModel::of(&self.unc, &self.gains),
            phi0: self.phi0.iter().copied().collect(),
            omega0: self.omega0.iter().copied().collect(),
            status,
            scp_iterations,
            solves: SolveCounts::default(),
            solve_ms,
            cost: self.scenario_cost(it),
            certificate,
        }
    }
}
