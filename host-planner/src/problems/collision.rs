//! Collision-avoidance DTMPC, the trajectory-and-tube planner (thesis Problem 6, SPEC
//! §4–§5), for any [`TrajectoryModel`] (three position outputs, unit input gain); the drag
//! double integrator ([`Drag3d`], [`CollisionProblem::new`]) is the shipped instance.
//!
//! Decision on `N + 1` knots, per axis: nominal position `r`, velocity `v`, acceleration
//! `a` (linear between knots, so the reference is a C² cubic spline and its jerk is known),
//! the effort `e = a + c(x)` ([`TrajectoryModel::effort_drift`]; drag: the net command
//! `u + g = a + Ĉ‖v‖v`), bandwidth `α`, and the tube `Φ`, `Ω`. The formulation below is
//! written for the drag model; for another model `Δ_F` and `ū_fb` are its own
//! ([`TrajectoryModel::model_error`], [`TrajectoryModel::drift_variation`]).
//!
//! ```text
//! min  Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f ‖α_N − α_lo‖²
//! s.t. r_{k+1} = r_k + Δt v_k + Δt²(2a_k + a_{k+1})/6,   v_{k+1} = v_k + Δt (a_k + a_{k+1})/2
//!      Φ_{k+1} ≥ f(Φ_k, α_j, w_l),  j, l ∈ {k, k+1}       (sound step, SPEC §3)
//!      w = θ̃ ‖v‖|v_i| + D + η  (state-dependent)  or  θ̃ √3 ṙ_max² + D + η  (constant)
//!      Ω_{k+1} ≥ e^{−λΔt} Ω_k + (1 − e^{−λΔt})/λ · Φ_j
//!      n̂_kᵀ H (r_k − p_c) − r_o ≥ ‖H Ω_k‖                  (Corollary 1, linearised: SOC)
//!      |v_k,i| ≤ ṙ_max − (Φ_k,i + λ Ω_k,i)                  (Corollary 2)
//!      ‖e_k‖ ≤ u_max − ū_fb,k                              (SPEC §4, §9.5; ū_fb sound)
//!      α ∈ [α_lo, α_hi], |α_{k+1} − α_k| ≤ v_max Δt, boundary states fixed
//! ```
//!
//! The drift in `e`, the forcing `w`, the products `αΦ` (inside `f`) and the obstacle
//! normals are linearised about the last iterate; `ū_fb` is evaluated at it. `|v_i|` in `w`
//! and in `ū_fb` is a variable `m_i ≥ |v_i|` (both grow with it, so `m = |v|` at the optimum):
//! the kink at `v_i = 0` — the vertical axis, the turns of a slalom — is modelled exactly,
//! where a linearisation there let the SCP chatter on tiny steps. `w` is a variable too, so
//! the tube rows stay short. The SCP (SCvx, [`crate::scp`]) stops when the model promises
//! less than `cost_tol` of the merit, or — looking ahead — when a step inside the trust
//! region left the true merit within that of what the model predicted (the next model, exact
//! there, would promise no more). The result is certified on the fine grid against every
//! tightened constraint ([`CollisionProblem::certify`]); a failure tightens the failed
//! intervals' knots only. Minimum time (Problem 9) is the same SCP with the knot spacing
//! `Δt = t_f/N` a decision ([`CollisionProblem::free_final_time`], [`minimum_time`]).

// Knot arrays (r, v, a, α, Φ, Ω) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use super::trajectory_model::TrajectoryModel;
use crate::certify::certify_tube;
use crate::plan::{
    Certificate, Constraint, Infeasibility, OutputPlan, Plan, PlanModel, PlanStatus, SolverFailure,
};
use crate::scenario::{CollisionScenario, Obstacle, UncertaintyKind};
use crate::scp::{self, exponential_step, ScpProblem, ScpSettings};
use crate::subproblem::{Linear, SolveFailure, SolverCache, Subproblem};
use crate::trajectory::{CubicSpline, Trajectory};
use crate::Error;
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::Drag3d;
use firmware_core::tube::BandwidthLimits;
use firmware_core::InputError;
use nalgebra::{Vector1, Vector3};

type V3 = Vector3<f64>;

/// Variables per knot before the obstacle slacks: Φ, Ω, α, w, m, v, r, a, e, b (3 each; w the
/// linearised forcing, m ≥ |v| componentwise), then s_e, s_b, and the slacks σ_v (velocity),
/// σ_u (actuator); then one σ per obstacle; then the velocity bump β ≥ the spline's rise
/// above its chord (3).
const KNOT_BASE: usize = 37;

/// Offsets in a knot's block: boundary layer, tube, bandwidth, forcing `w`, speed magnitudes
/// `m ≥ |v|`, velocity, position, acceleration, net command, feedback terms, `s_e ≥ ‖e‖`,
/// `s_b ≥ ‖b‖`, and the first slack (σ_v, then σ_u, then the obstacles' σ). The order only
/// matters to the fill of Clarabel's KKT factorisation (its AMD ordering breaks ties by it):
/// this one measured 1.2 ms per interior-point iteration, the order r, v, m, w, a, e, α, Φ, Ω,
/// b 1.5 ms.
const PHI: usize = 0;
const OMEGA: usize = 3;
const ALPHA: usize = 6;
const FORCING: usize = 9;
const SPEED: usize = 12;
const V: usize = 15;
const R: usize = 18;
const A: usize = 21;
const E: usize = 24;
const B: usize = 27;
const S_E: usize = 30;
const S_B: usize = 31;
const SLACKS: usize = 32;
/// After the obstacle slacks (an offset from `SLACKS + 2 + obstacles`): the velocity bump
/// `β` (3). Placed last: in the middle of the block it doubled Clarabel's time per
/// interior-point iteration (AMD breaks ties by the order).
const BUMP: usize = 0;

/// Penalty weight on constraint slacks and on re-propagated violations (the merit).
const PENALTY: f64 = 100.0;

/// A nominal trajectory with its bandwidth on the knots.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate {
    /// Positions.
    pub r: Vec<V3>,
    /// Velocities.
    pub v: Vec<V3>,
    /// Accelerations.
    pub a: Vec<V3>,
    /// Bandwidths.
    pub alpha: Vec<V3>,
    /// The knot spacing `Δt = t_f/N` (s): a decision of the minimum-time problem.
    pub dt: f64,
}

impl Iterate {
    /// The knot times `kΔt`.
    pub fn times(&self) -> Vec<f64> {
        (0..self.r.len()).map(|k| k as f64 * self.dt).collect()
    }

    /// The horizon `t_f = NΔt`.
    pub fn t_final(&self) -> f64 {
        (self.r.len().saturating_sub(1)) as f64 * self.dt
    }

    /// The knots from `k` on, as an iterate of their own (clock restarted at knot `k`): the
    /// warm start of a re-plan from knot `k` of a flown plan.
    pub fn from_knot(&self, k: usize) -> Iterate {
        Iterate {
            r: self.r[k..].to_vec(),
            v: self.v[k..].to_vec(),
            a: self.a[k..].to_vec(),
            alpha: self.alpha[k..].to_vec(),
            dt: self.dt,
        }
    }

    /// `self + τ (other − self)`: on the segment between two iterates. The dynamics and
    /// boundary rows of the subproblem are linear, so a point between two of their
    /// solutions satisfies them too.
    fn towards(&self, other: &Iterate, tau: f64) -> Iterate {
        let mix = |a: &[V3], b: &[V3]| -> Vec<V3> {
            a.iter().zip(b).map(|(x, y)| x + (y - x) * tau).collect()
        };
        Iterate {
            r: mix(&self.r, &other.r),
            v: mix(&self.v, &other.v),
            a: mix(&self.a, &other.a),
            alpha: mix(&self.alpha, &other.alpha),
            dt: self.dt + (other.dt - self.dt) * tau,
        }
    }
}

/// The state of an SCP run between descents: the trust-region radius and whether the
/// iterate meets the subproblem's linear rows.
struct Descent {
    rho: f64,
    on_rows: bool,
}

/// A collision SCP run for the driver ([`scp::solve`]): the problem, the descent's state and
/// one Clarabel solver per pattern (free horizon, pinned horizon) for the whole run,
/// updated in place.
struct CollisionRun<'a, Mo: TrajectoryModel<P>, const P: usize> {
    problem: &'a mut CollisionProblem<Mo, P>,
    st: Descent,
    caches: [SolverCache; 2],
}

impl<Mo: TrajectoryModel<P>, const P: usize> ScpProblem for CollisionRun<'_, Mo, P> {
    type Iterate = Iterate;
    type Certified = Certified;

    /// A round: one descent; with a free horizon ([`CollisionProblem::free_final_time`])
    /// then the polish at the horizon found — skipped after a converged descent when it
    /// could not step ([`CollisionProblem::polish_would_stop`]) or when the iteration budget
    /// is spent (it could not solve; the round counts as converged, the certificate
    /// decides); the knots made exactly consistent.
    fn descend(
        &mut self,
        it: &mut Iterate,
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
        let project = CollisionProblem::<Mo, P>::dynamics_defect(it) > 1e-9;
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
        *it = p.consistent(it.clone());
        Ok(converged)
    }

    fn certify(&self, it: &Iterate) -> Option<Certified> {
        self.problem.certify(it)
    }

    fn verdict(&self, cert: &Certified) -> Result<(), (Constraint, f64)> {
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

    /// What failed, where it failed ([`Tightening`]). A bandwidth failure is the plan's own
    /// bounds: nothing to tighten.
    fn tighten(&mut self, cert: &Certified) -> bool {
        cert.margins.bandwidth >= 0.0 && self.problem.tightening.tighten(&cert.intervals)
    }
}

/// An iterate's re-propagated tube and its merit (cost + penalty × violations).
struct Evaluated {
    phi: Vec<V3>,
    omega: Vec<V3>,
    violation: f64,
    merit: f64,
}

/// Free final time (thesis Problem 9 in one SCP run, SPEC §5): the knot spacing `Δt` is a
/// decision in `[dt_lo, dt_hi]` with its own trust region, and the cost is the horizon
/// `NΔt` plus [`EFFORT_REGULARISATION`] × the scenario's cost.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FreeTime {
    /// Least knot spacing (`t_min/N`).
    dt_lo: f64,
    /// Largest knot spacing (`t_final/N`).
    dt_hi: f64,
    /// The SCP stops when the convex model promises less than this gain in horizon (s).
    tolerance: f64,
}

/// Weight of the scenario's own cost (effort, bandwidth) beside the horizon in the free-time
/// phase: small, so the horizon decides, yet non-zero, so the effort-free directions are not
/// left to the solver. The plan at the horizon found is then optimised for the scenario's
/// cost alone (the fixed-time polish).
const EFFORT_REGULARISATION: f64 = 1e-2;

/// Trust-region radius on the knot spacing at the largest radius `ρ = 3`: a step may change
/// the horizon by `TIME_TRUST_REGION × ρ/3` of itself (15 %).
const TIME_TRUST_REGION: f64 = 0.15;

/// The problem built from a validated scenario, for a model `Mo` with `P` parameters (the
/// drag model by default, [`CollisionProblem::new`]; any [`TrajectoryModel`] by
/// [`CollisionProblem::with_model`]).
#[derive(Clone, Debug)]
pub struct CollisionProblem<Mo: TrajectoryModel<P> = Drag3d<f64>, const P: usize = 1> {
    sc: CollisionScenario,
    unc: Uncertainty<f64, 3, P>,
    gains: SlidingGains<f64, 3>,
    model: Mo,
    /// `Δ_F` over the speed box, with constant uncertainty
    /// ([`TrajectoryModel::model_error_over_speeds`]).
    model_error_bound: Option<V3>,
    /// Per knot: extra clearance added to every obstacle radius, and reductions of `ṙ_max`
    /// and `u_max`, after failed certifications of the intervals meeting at the knot.
    tightening: Tightening,
    /// Bandwidth and acceleration fixed at the first knot (a re-plan continues the last plan).
    start: Option<(V3, V3)>,
    /// Free final time (minimum time), or the scenario's fixed horizon.
    free_time: Option<FreeTime>,
}

/// How far outside a circle of radius `rho` both ends of a chord of length `chord` must lie
/// for the whole chord to stay outside it: `s = √(ρ² + L²/4) − ρ` (`≈ L²/8ρ`). If the foot
/// of the perpendicular from the centre lies on the chord, at distance `d`, one end is
/// within `L/2` of it, so `(ρ + s)² ≤ d² + L²/4`, i.e. `d ≥ ρ`; otherwise the nearest point
/// is an end, at `ρ + s` or more. A chord with both ends at exactly `ρ + s`, symmetric
/// about a diameter, touches the circle: the bound is the least.
fn chord_clearance(rho: f64, chord: f64) -> f64 {
    (rho * rho + chord * chord / 4.0).sqrt() - rho
}

/// Local tightening after failed certifications (issue 14): per knot, what the plan-grid
/// rows of that knot subtract from their limits. A certificate that fails on the interval
/// `[t_k, t_{k+1}]` tightens knots `k` and `k + 1` only, by 1.5× that interval's excess (a
/// knot between two failed intervals by the larger excess).
#[derive(Clone, Debug, Default, PartialEq)]
struct Tightening {
    /// Added to every obstacle radius.
    clearance: Vec<f64>,
    /// Subtracted from `ṙ_max`.
    speed: Vec<f64>,
    /// Subtracted from `u_max`.
    actuator: Vec<f64>,
}

impl Tightening {
    fn zero(n1: usize) -> Self {
        Self {
            clearance: vec![0.0; n1],
            speed: vec![0.0; n1],
            actuator: vec![0.0; n1],
        }
    }

    /// Tightens the knots of every interval whose certificate failed, by 1.5× its excess
    /// plus 1 mm (or 1 mm/s, 1 mm/s²). Returns whether anything was tightened.
    fn tighten(&mut self, intervals: &[Margins]) -> bool {
        let mut any = false;
        for (limit, margin) in [
            (
                &mut self.clearance,
                (|m: &Margins| m.obstacle) as fn(&Margins) -> f64,
            ),
            (&mut self.speed, |m: &Margins| m.velocity),
            (&mut self.actuator, |m: &Margins| m.actuator),
        ] {
            // A knot shared by two failed intervals takes the larger excess, once.
            for (l, x) in limit.iter_mut().enumerate() {
                let excess = [l.checked_sub(1), Some(l)]
                    .into_iter()
                    .flatten()
                    .filter_map(|k| intervals.get(k))
                    .map(|m| -margin(m))
                    .fold(0.0, f64::max);
                if excess > 0.0 {
                    *x += 1.5 * excess + 1e-3;
                    any = true;
                }
            }
        }
        any
    }
}

/// Worst margins of the certified plan (negative = violated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    /// `min ‖H(r* − p_c)‖ − r_o − ‖HΩ‖` (`+∞` without obstacles).
    pub obstacle: f64,
    /// `min ṙ_max − |ṙ*_i| − (Φ_i + λΩ_i)`.
    pub velocity: f64,
    /// `min u_max − ‖u* + g‖ − ū_fb`.
    pub actuator: f64,
    /// `min` distance of `α` to its range and of `|α̇|` to `v_max`.
    pub bandwidth: f64,
}

impl Margins {
    fn unbounded() -> Self {
        Self {
            obstacle: f64::INFINITY,
            velocity: f64::INFINITY,
            actuator: f64::INFINITY,
            bandwidth: f64::INFINITY,
        }
    }

    /// The componentwise least of two.
    fn min(self, o: Self) -> Self {
        Self {
            obstacle: self.obstacle.min(o.obstacle),
            velocity: self.velocity.min(o.velocity),
            actuator: self.actuator.min(o.actuator),
            bandwidth: self.bandwidth.min(o.bandwidth),
        }
    }

    /// Whether every margin holds (`≥ 0`).
    pub fn hold(&self) -> bool {
        self.obstacle >= 0.0
            && self.velocity >= 0.0
            && self.actuator >= 0.0
            && self.bandwidth >= 0.0
    }
}

/// A certified iterate ([`CollisionProblem::certify`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Certified {
    /// The worst margins over the plan.
    pub margins: Margins,
    /// The worst margins over each knot interval `[t_k, t_{k+1}]`.
    pub intervals: Vec<Margins>,
    /// The sound tube on the fine grid.
    pub tube: crate::certify::CertifiedTube<3>,
    /// Fine-grid points checked.
    pub points: usize,
}

/// Bandwidth and speed near obstacles versus in open space along a plan (thesis Figs. 4-1,
/// 4-4): knots whose distance to the nearest obstacle surface is below `within` are near.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Distance from the obstacle surfaces that counts as near (m).
    pub within: f64,
    /// Knots near obstacles / in open space.
    pub knots_near: usize,
    /// Knots in open space.
    pub knots_open: usize,
    /// Mean planar bandwidth `(α_x + α_y)/2` near obstacles.
    pub mean_alpha_near: f64,
    /// Mean planar bandwidth in open space.
    pub mean_alpha_open: f64,
    /// Mean speed `‖ṙ*‖` near obstacles.
    pub mean_speed_near: f64,
    /// Mean speed in open space.
    pub mean_speed_open: f64,
}

impl CollisionProblem {
    /// Builds the problem of the drag model ([`Drag3d`] with the scenario's gravity and `C_d`
    /// box).
    pub fn new(sc: &CollisionScenario) -> Result<Self, Error> {
        let theta = ParamBox::new(Vector1::new(sc.cd_lo), Vector1::new(sc.cd_hi))?;
        Self::with_model(Drag3d::new(V3::from(sc.gravity)), theta, sc)
    }
}

impl<Mo: TrajectoryModel<P>, const P: usize> CollisionProblem<Mo, P> {
    /// [`Proximity`] statistics of an iterate (NaN where a class has no knot).
    pub fn proximity(&self, it: &Iterate, within: f64) -> Proximity {
        let (mut near, mut open) = ((0usize, 0.0, 0.0), (0usize, 0.0, 0.0));
        for k in 0..it.r.len() {
            let d = self
                .sc
                .obstacles
                .iter()
                .map(|o| o.surface_distance(it.r[k].into()))
                .fold(f64::INFINITY, f64::min);
            let class = if d < within { &mut near } else { &mut open };
            class.0 += 1;
            class.1 += 0.5 * (it.alpha[k].x + it.alpha[k].y);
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

    /// Builds the problem for `model` with the parameter box `theta` from a validated scenario
    /// (the scenario's `cd_lo`, `cd_hi` and `gravity` are the drag model's, and unused here).
    /// Errors: a model with an input gain other than the identity at the start state (the
    /// planner's class, [`TrajectoryModel`]), constant uncertainty without
    /// [`TrajectoryModel::model_error_over_speeds`], or invalid tube parameters.
    pub fn with_model(
        model: Mo,
        theta: ParamBox<f64, P>,
        sc: &CollisionScenario,
    ) -> Result<Self, Error> {
        let start = OutputState::new(V3::from(sc.r0), V3::from(sc.v0));
        if model.input_matrix(&start) != nalgebra::Matrix3::identity() {
            return Err(Error::UnsupportedModel(
                "the trajectory planner needs a unit input gain (B = I)".into(),
            ));
        }
        let unc = Uncertainty::new(theta, V3::repeat(sc.disturbance_bound))?;
        let gains = SlidingGains::new(V3::repeat(sc.lambda), V3::repeat(sc.eta))?;
        let model_error_bound = match sc.uncertainty {
            UncertaintyKind::Constant => Some(
                model
                    .model_error_over_speeds(&unc.theta, sc.speed_max)
                    .ok_or(Error::UnsupportedModel("the model gives no model-error bound over the speed box (constant uncertainty)".into()))?,
            ),
            UncertaintyKind::StateDependent => None,
        };
        Ok(Self {
            sc: sc.clone(),
            unc,
            gains,
            model,
            model_error_bound,
            tightening: Tightening::zero(sc.intervals + 1),
            start: None,
            free_time: None,
        })
    }

    /// The model.
    pub fn model(&self) -> &Mo {
        &self.model
    }

    /// The uncertainty the plan is made for (the box `Θ`, `D` on every axis): what the
    /// closed loop and the node fly it with. The box is this one, not the scenario's
    /// `cd_lo`, `cd_hi` (those built the drag problem's first box in [`Self::new`]; a
    /// re-plan on an identified box keeps the scenario as it was).
    pub fn uncertainty(&self) -> &Uncertainty<f64, 3, P> {
        &self.unc
    }

    /// The sliding gains (`λ`, `η` on every axis).
    pub fn gains(&self) -> &SlidingGains<f64, 3> {
        &self.gains
    }

    /// The bandwidth limits `[α_lo, α_hi]` and `v_max` the node enforces on a plan's `α`
    /// (the same with `alpha_fixed`: a constant `α` inside them).
    pub fn limits(&self) -> Result<BandwidthLimits<f64>, InputError> {
        let sc = &self.sc;
        BandwidthLimits::new(sc.alpha_lo, sc.alpha_hi, sc.alpha_rate_max)
    }

    /// The tube at `t = 0`, `(Φ0, Ω0)`.
    pub fn tube0(&self) -> (V3, V3) {
        (V3::from(self.sc.phi0), V3::from(self.sc.omega0))
    }

    /// Fixes the bandwidth and the acceleration at the first knot: a re-plan that starts
    /// from a flown plan's knot keeps `α` within its rate limit and the reference `C²`.
    pub fn continue_from(&mut self, alpha: V3, acceleration: V3) {
        self.start = Some((alpha, acceleration));
    }

    /// Frees the horizon: the SCP then minimises `t_f ∈ [t_lo, t_hi]` (thesis Problem 9,
    /// SPEC §5) with the knot spacing as a decision, and stops when the model promises less
    /// than `tolerance` seconds.
    pub fn free_final_time(&mut self, t_lo: f64, t_hi: f64, tolerance: f64) {
        let n = self.sc.intervals as f64;
        self.free_time = Some(FreeTime {
            dt_lo: t_lo / n,
            dt_hi: t_hi / n,
            tolerance,
        });
    }

    /// The scenario.
    pub fn scenario(&self) -> &CollisionScenario {
        &self.sc
    }

    /// Cubic-Hermite straight line from `(r0, v0)` to `(rf, vf)` (linear acceleration, so
    /// it is exactly a spline of this problem) at constant bandwidth.
    pub fn straight_line(&self, alpha: f64) -> Iterate {
        self.straight_line_over(self.sc.t_final, alpha)
    }

    /// [`Self::straight_line`] over the horizon `tf` (the scenario's number of intervals).
    pub fn straight_line_over(&self, tf: f64, alpha: f64) -> Iterate {
        let (r0, rf, v0, vf) = (
            V3::from(self.sc.r0),
            V3::from(self.sc.rf),
            V3::from(self.sc.v0),
            V3::from(self.sc.vf),
        );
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
                .push(V3::repeat(self.sc.alpha_fixed.unwrap_or(alpha)));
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
    pub fn initial_guess(&self) -> Iterate {
        let (lo, hi) = (self.sc.alpha_lo, self.sc.alpha_hi);
        let best_line = |tf: f64| {
            (0..16)
                .map(|j| self.straight_line_over(tf, lo + (hi - lo) * j as f64 / 15.0))
                .map(|it| {
                    let ev = self.evaluate(&it);
                    let limits: f64 = (0..it.r.len())
                        .map(|k| {
                            let [speed, actuator, _] =
                                self.node_violations(&it, &ev.phi, &ev.omega, k);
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

    /// The model-error part of the forcing on an axis at knot position `r`, velocity `v` and
    /// speed magnitude `m ≥ |v_i|`, with its gradients in `v` and in `m`
    /// ([`TrajectoryModel::model_error`]; with constant uncertainty the bound over the speed
    /// box, without gradient). The subproblem keeps `m ≥ |v|` as its own variable.
    fn model_error(&self, r: &V3, v: &V3, m: f64, axis: usize) -> (f64, V3, f64) {
        match self.model_error_bound {
            Some(bound) => (bound[axis], V3::zeros(), 0.0),
            None => self.model.model_error(&self.unc.theta, r, v, m, axis),
        }
    }

    /// Forcing `w_i(x) = Δ_F,i + D + η` (value only).
    fn forcing(&self, r: &V3, v: &V3) -> V3 {
        V3::from_fn(|i, _| {
            self.model_error(r, v, v[i].abs(), i).0 + self.sc.disturbance_bound + self.sc.eta
        })
    }

    /// Plan-grid propagation of `(Φ, Ω)` along an iterate (max forcing of the two knots).
    fn propagate(&self, it: &Iterate) -> (Vec<V3>, Vec<V3>) {
        let (mut phi, mut omega) = (vec![V3::from(self.sc.phi0)], vec![V3::from(self.sc.omega0)]);
        let lam = self.sc.lambda;
        let dt = it.dt;
        let (el, gl) = ((-lam * dt).exp(), -(-lam * dt).exp_m1() / lam);
        for k in 0..it.r.len() - 1 {
            let w = self
                .forcing(&it.r[k], &it.v[k])
                .zip_map(&self.forcing(&it.r[k + 1], &it.v[k + 1]), f64::max);
            let a = it.alpha[k].zip_map(&it.alpha[k + 1], f64::min);
            let p = V3::from_fn(|i, _| exponential_step(phi[k][i], a[i], w[i], dt).0);
            omega.push(omega[k] * el + phi[k].zip_map(&p, f64::max) * gl);
            phi.push(p);
        }
        (phi, omega)
    }

    /// Sound bound `ū_fb ≥ ‖u − u*‖` of the feedback part of the command over the tube (SPEC
    /// §4), at a reference state `x* = (r, v)` with bandwidth `α` and tube `Φ`, `Ω`.
    ///
    /// Derivation. With `B̂ = I` the controller's command
    /// ([`firmware_core::boundary_layer::BoundaryLayerController::command`]) differs from the
    /// feedforward `u* = ÿ* − F̂(x*)` by
    /// `u − u* = −(F̂(x) − F̂(x*)) − λ ė − K ∘ sat(s/Φ)`, with
    /// `K = max(0, Δ_F(x) + D + η − Φ̇) = max(0, Δ_F(x) − Δ_F(x*) + αΦ)` because
    /// `Φ̇ = −αΦ + Δ_F(x*) + D + η`. Inside the tube `|s_i| ≤ Φ_i`, `|ỹ_i| ≤ Ω_i`, so the
    /// velocity error `δ = v − v*` has `|δ_i| ≤ e_i` with `e = Φ + λΩ` (`ė = s − λỹ`), and
    /// the position error is within `Ω`. Hence `|u_i − u*_i| ≤ b_i := V_i + λ e_i + α_i Φ_i`,
    /// where `V` bounds the drift's variation and the extra gain over that box
    /// ([`TrajectoryModel::drift_variation`]; the drag model's derivation is there), and
    /// `ū_fb = ‖b‖`.
    pub fn feedback_bound(&self, r: &V3, v: &V3, phi: &V3, omega: &V3, alpha: &V3) -> f64 {
        self.feedback_terms(r, v, &v.abs(), phi, omega, alpha)
            .norm()
    }

    /// The per-axis terms `b_i` of [`Self::feedback_bound`], with `m = |v*|` given separately
    /// (the subproblem's speed magnitudes).
    fn feedback_terms(&self, r: &V3, v: &V3, m: &V3, phi: &V3, omega: &V3, alpha: &V3) -> V3 {
        let lam = self.sc.lambda;
        let ev = phi + omega * lam;
        let variation = self
            .model
            .drift_variation(&self.unc.theta, (r, v), m, omega, &ev);
        V3::from_fn(|i, _| variation[i] + lam * ev[i] + alpha[i] * phi[i])
    }

    /// Values and central-difference gradients of the feedback terms w.r.t. the 15 knot
    /// variables `(v, m, Φ, Ω, α)` (for their linearisation in the subproblem), at `m = |v|`
    /// and the knot position `r` (not linearised, [`super::trajectory_model`]).
    fn feedback_linearisation(
        &self,
        r: &V3,
        v: &V3,
        phi: &V3,
        omega: &V3,
        alpha: &V3,
    ) -> (V3, [[f64; 15]; 3]) {
        let m = v.abs();
        let base = self.feedback_terms(r, v, &m, phi, omega, alpha);
        let mut grad = [[0.0; 15]; 3];
        let x: [f64; 15] = [
            v[0], v[1], v[2], m[0], m[1], m[2], phi[0], phi[1], phi[2], omega[0], omega[1],
            omega[2], alpha[0], alpha[1], alpha[2],
        ];
        for j in 0..15 {
            let h = 1e-6 * (1.0 + x[j].abs());
            let eval = |d: f64| {
                let mut y = x;
                y[j] += d;
                let f = |o: usize| V3::new(y[o], y[o + 1], y[o + 2]);
                self.feedback_terms(r, &f(0), &f(3), &f(6), &f(9), &f(12))
            };
            let g = (eval(h) - eval(-h)) / (2.0 * h);
            for i in 0..3 {
                grad[i][j] = g[i];
            }
        }
        (base, grad)
    }

    /// The trust region of radius `ρ` about an iterate (SCvx): `±2ρ` m on positions, `±ρ`
    /// m/s on velocities and `±ρα/α_hi` on a bandwidth `α` (Φ ∝ 1/α near α_lo, so the radius
    /// is relative to α): `(position, velocity, bandwidth)` radii.
    fn trust_radii(&self, alpha: f64, rho: f64) -> (f64, f64, f64) {
        (2.0 * rho, rho, rho * alpha / self.sc.alpha_hi)
    }

    /// Whether `α` at knot `k` is a decision (else fixed: `alpha_fixed`, or the first knot of
    /// a continued plan).
    fn bandwidth_is_free(&self, k: usize) -> bool {
        self.sc.alpha_fixed.is_none() && !(k == 0 && self.start.is_some())
    }

    /// How much of the trust region ([`Self::trust_radii`]) a step from `from` to `to` used:
    /// the largest change over knots and axes relative to its radius (`α` only where free).
    fn trust_fraction(&self, from: &Iterate, to: &Iterate, rho: f64) -> f64 {
        let mut used: f64 = 0.0;
        for k in 0..from.r.len() {
            for i in 0..3 {
                let (rr, rv, ra) = self.trust_radii(from.alpha[k][i], rho);
                used = used
                    .max((to.r[k][i] - from.r[k][i]).abs() / rr)
                    .max((to.v[k][i] - from.v[k][i]).abs() / rv);
                if self.bandwidth_is_free(k) {
                    used = used.max((to.alpha[k][i] - from.alpha[k][i]).abs() / ra);
                }
            }
        }
        if self.free_time.is_some() {
            used = used.max((to.dt - from.dt).abs() / Self::time_radius(from.dt, rho));
        }
        used
    }

    /// Variables per knot in the subproblem: [`KNOT_BASE`], one slack per obstacle, and the
    /// knot spacing when the horizon is free.
    fn knot_width(&self) -> usize {
        KNOT_BASE + self.sc.obstacles.len() + usize::from(self.free_time.is_some())
    }

    /// The column of knot `k`'s copy of the knot spacing `T` (free horizon), after its bump.
    fn time_column(&self, k: usize) -> usize {
        self.knot_width() * k + SLACKS + 2 + self.sc.obstacles.len() + BUMP + 3
    }

    /// The trust-region radius on the knot spacing `Δt` (free horizon):
    /// [`TIME_TRUST_REGION`] `× ρ/3 × Δt`.
    fn time_radius(dt: f64, rho: f64) -> f64 {
        TIME_TRUST_REGION * rho / 3.0 * dt
    }

    /// The effort `e = a + c(x)` ([`TrajectoryModel::effort_drift`]; drag: the net command
    /// `u + g = a + Ĉ‖v‖v`).
    fn effort(&self, a: &V3, r: &V3, v: &V3) -> V3 {
        a + self.model.effort_drift(&self.unc.theta, r, v)
    }

    /// The cost: the scenario's ([`Self::scenario_cost`]), or with a free final time the
    /// horizon plus [`EFFORT_REGULARISATION`] × the scenario's.
    fn cost(&self, it: &Iterate) -> f64 {
        match self.free_time {
            Some(_) => it.t_final() + EFFORT_REGULARISATION * self.scenario_cost(it),
            None => self.scenario_cost(it),
        }
    }

    /// `Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f‖α_N − α_lo‖²`.
    pub fn scenario_cost(&self, it: &Iterate) -> f64 {
        let sc = &self.sc;
        let lo = V3::repeat(sc.alpha_lo);
        let mut c = 0.0;
        for k in 0..it.r.len() {
            c += it.dt
                * (sc.weight_effort * self.effort(&it.a[k], &it.r[k], &it.v[k]).norm_squared()
                    + sc.weight_alpha * (it.alpha[k] - lo).norm_squared());
        }
        c + sc.weight_alpha_final * (it.alpha[it.alpha.len() - 1] - lo).norm_squared()
    }

    /// Velocity bump on axis `i` at knot `k`: between knots the spline's velocity
    /// (quadratic) exceeds its chord by at most `|a_{j+1} − a_j|Δt/8`; the larger of the two
    /// intervals meeting at `k`.
    fn speed_bump(&self, it: &Iterate, k: usize, i: usize) -> f64 {
        let n1 = it.a.len();
        [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter(|&j| j + 1 < n1)
            .map(|j| (it.a[j + 1][i] - it.a[j][i]).abs() * it.dt / 8.0)
            .fold(0.0, f64::max)
    }

    /// Chord sag near obstacle `o` at knot `k`, what the knot's obstacle row adds to the
    /// clearance so that the path between knots keeps it too. The row keeps the tube's
    /// circle clear, `‖H(r − p_c)‖ ≥ ρ = r_o + ‖HΩ_k‖` (plus any tightening); a chord of
    /// length `L` between two knots stays outside that circle when both knots are at least
    /// [`chord_clearance`]`(ρ, L) = √(ρ² + L²/4) − ρ ≈ L²/8ρ` further out. `L = ‖Hṙ_k‖Δt`
    /// and `Ω_k` are the iterate's (the spline is not its chord and `Ω` varies between
    /// knots: the certificate checks every control-rate point against the interval's
    /// largest `Ω`, and the local tightening covers what remains). Before stop 25 the sag
    /// was `L²/8r_o`, the obstacle's circle instead of the tube's: `ρ/r_o ≈ 1.4` times too
    /// large on `collision-dtmpc`, whose plans cost 3.7 % more at 40 intervals and 0.8 %
    /// more at 80.
    fn chord_sag(&self, it: &Iterate, k: usize, o: &Obstacle, omega_k: &V3) -> f64 {
        let h = V3::from(o.shape);
        let rho = o.radius + h.component_mul(omega_k).norm();
        chord_clearance(rho, h.component_mul(&it.v[k]).norm() * it.dt)
    }

    /// The knots whose tube is paired with knot `k`'s velocity: certification pairs every
    /// velocity of an interval with the interval's largest `Φ`, `Ω`.
    fn neighbours(k: usize, n1: usize) -> impl Iterator<Item = usize> {
        [k.checked_sub(1), Some(k), Some(k + 1)]
            .into_iter()
            .flatten()
            .filter(move |&l| l < n1)
    }

    /// `ū_fb` at knot `k` as the plan-grid rows bound it: per axis the largest feedback term
    /// of the knot's velocity paired with the tube and bandwidth of the knot and of each
    /// neighbour, then the norm. The certificate pairs every point of an interval with that
    /// interval's largest `Φ`, `Ω` and `α`, not with the values at the nearest knot; pairing
    /// the knot with its neighbours as the speed rows do brings the plan grid close to that,
    /// and the local tightening covers what remains.
    fn paired_feedback(&self, k: usize, it: &Iterate, phi: &[V3], omega: &[V3]) -> f64 {
        let v = &it.v[k];
        Self::neighbours(k, phi.len())
            .map(|l| self.feedback_terms(&it.r[k], v, &v.abs(), &phi[l], &omega[l], &it.alpha[l]))
            .fold(V3::zeros(), |a, b| a.sup(&b))
            .norm()
    }

    /// Violations of knot `k`'s tightened constraints by a (re-propagated) iterate, exactly
    /// as the subproblem states them: `[speed, actuator, Σ obstacles]` (positive parts).
    fn node_violations(&self, it: &Iterate, phi: &[V3], omega: &[V3], k: usize) -> [f64; 3] {
        let sc = &self.sc;
        let n1 = it.r.len();
        let vmax = sc.speed_max - self.tightening.speed[k];
        let mut speed: f64 = 0.0;
        for i in 0..3 {
            let v = it.v[k][i].abs() + self.speed_bump(it, k, i);
            for l in Self::neighbours(k, n1) {
                speed = speed.max(v + phi[l][i] + sc.lambda * omega[l][i] - vmax);
            }
        }
        let fb = self.paired_feedback(k, it, phi, omega);
        let actuator = (self.effort(&it.a[k], &it.r[k], &it.v[k]).norm() + fb
            - (sc.u_max - self.tightening.actuator[k]))
            .max(0.0);
        let obstacle = sc
            .obstacles
            .iter()
            .map(|o| {
                (self.tightening.clearance[k]
                    + self.chord_sag(it, k, o, &omega[k])
                    + V3::from(o.shape).component_mul(&omega[k]).norm()
                    - o.surface_distance(it.r[k].into()))
                .max(0.0)
            })
            .sum::<f64>();
        [speed, actuator, obstacle]
    }

    /// Sum over knots of [`Self::node_violations`], plus the dynamics defect (the merit's
    /// penalty).
    fn violation_sum(&self, it: &Iterate, phi: &[V3], omega: &[V3]) -> f64 {
        (0..it.r.len())
            .map(|k| self.node_violations(it, phi, omega, k).iter().sum::<f64>())
            .sum::<f64>()
            + Self::dynamics_defect(it)
    }

    /// With a free horizon, the spline through an iterate's positions at its own knot
    /// spacing: velocities and accelerations re-derived from the exact dynamics rows and the
    /// boundary data (`r_0`, `v_0`, `r_N`, `v_N`; with a fixed first acceleration `a_0` the
    /// position of knot 1 is re-derived too), per axis a `2N × 2N` linear solve. The
    /// subproblem linearises the dynamics in `Δt`, so a step that shortens the horizon by a
    /// fraction `δ` keeps velocities a fraction `δ²` too slow for its path; summed along the
    /// path that defect is metres for a 15 % step (0.56 m on `adtmpc-min-time`), and the
    /// merit rejected every such step. Re-derived, the same path flies at the velocities its
    /// spacing needs, the defect is zero, and what remains of the linearisation error shows
    /// where it matters (the speed rows). Unchanged at a fixed horizon, or if the solve fails.
    fn retimed(&self, it: Iterate) -> Iterate {
        if self.free_time.is_none() {
            return it;
        }
        self.consistent(it)
    }

    /// The spline through an iterate's positions at its spacing ([`Self::retimed`]'s
    /// solve, at any horizon): the iterate itself when it is consistent already (defect
    /// ≤ 1e-12) or when the solve fails.
    fn consistent(&self, it: Iterate) -> Iterate {
        if Self::dynamics_defect(&it) <= 1e-12 {
            return it;
        }
        let n = it.r.len() - 1;
        if n < 2 && self.start.is_some() {
            return it;
        }
        let t = it.dt;
        let fixed_a0 = self.start.is_some();
        let mut out = it.clone();
        for i in 0..3 {
            // Unknowns: v_1..v_{N-1} (N−1), a_0..a_N (N+1), or with a_0 fixed a_1..a_N and r_1.
            let nv = n - 1;
            let col_v = |k: usize| k - 1;
            let col_a = |k: usize| if fixed_a0 { nv + k - 1 } else { nv + k };
            let col_r1 = nv + n;
            let mut m = nalgebra::DMatrix::<f64>::zeros(2 * n, 2 * n);
            let mut b = nalgebra::DVector::<f64>::zeros(2 * n);
            for k in 0..n {
                let (e1, e2) = (2 * k, 2 * k + 1);
                // r_{k+1} − r_k − T v_k − T²(2a_k + a_{k+1})/6 = 0
                let mut rhs1 = 0.0;
                for (kk, sign) in [(k + 1, 1.0), (k, -1.0)] {
                    if fixed_a0 && kk == 1 {
                        m[(e1, col_r1)] += sign;
                    } else {
                        rhs1 -= sign * it.r[kk][i];
                    }
                }
                // v_{k+1} − v_k − T(a_k + a_{k+1})/2 = 0
                let mut rhs2 = 0.0;
                for (kk, cv1, cv2) in [(k, -t, -1.0), (k + 1, 0.0, 1.0)] {
                    if kk == 0 || kk == n {
                        let v = if kk == 0 { it.v[0][i] } else { it.v[n][i] };
                        rhs1 -= cv1 * v;
                        rhs2 -= cv2 * v;
                    } else {
                        m[(e1, col_v(kk))] += cv1;
                        m[(e2, col_v(kk))] += cv2;
                    }
                }
                for (kk, ca1, ca2) in [(k, -t * t / 3.0, -t / 2.0), (k + 1, -t * t / 6.0, -t / 2.0)]
                {
                    if fixed_a0 && kk == 0 {
                        rhs1 -= ca1 * it.a[0][i];
                        rhs2 -= ca2 * it.a[0][i];
                    } else {
                        m[(e1, col_a(kk))] += ca1;
                        m[(e2, col_a(kk))] += ca2;
                    }
                }
                b[e1] = rhs1;
                b[e2] = rhs2;
            }
            let Some(x) = m.lu().solve(&b) else {
                return it;
            };
            if x.iter().any(|v| !v.is_finite()) {
                return it;
            }
            for k in 1..n {
                out.v[k][i] = x[col_v(k)];
            }
            for k in usize::from(fixed_a0)..=n {
                out.a[k][i] = x[col_a(k)];
            }
            if fixed_a0 {
                out.r[1][i] = x[col_r1];
            }
        }
        out
    }

    /// Whether the polish after a free-horizon descent ([`CollisionRun`]'s `descend`) from a
    /// consistent `it` (no projection step; the caller checks) would stop at its first solve
    /// without a step, so that the solve can be skipped: `it` violates by at most
    /// `0.1 feasibility_tol` (the
    /// descent's "not violating"), and the most the polish could gain is below half its
    /// stop tolerance. With the spacing pinned the polish's model merit is at least the
    /// horizon `NΔt` (the effort and the slacks are non-negative), and the true merit is the
    /// horizon + [`EFFORT_REGULARISATION`] × the scenario's cost + [`PENALTY`] × the
    /// violation, so it can gain at most the last two terms (the model's spacing is clamped
    /// to the pinned one, as [`Self::read`] does); half the tolerance leaves room for the
    /// solver's accuracy in the effort. The plan is then the same as with the polish; the
    /// iteration count is one lower, which changes a plan only when a later certification
    /// round would have hit the budget.
    fn polish_would_stop(&self, it: &Iterate, ft: FreeTime, settings: &ScpSettings) -> bool {
        let ev = self.evaluate(it);
        ev.violation <= 0.1 * settings.feasibility_tol
            && EFFORT_REGULARISATION * self.scenario_cost(it) + PENALTY * ev.violation
                <= 0.5 * ft.tolerance
    }

    /// Whether `it` meets the subproblem's linear equality rows, so that a line search
    /// between it and a subproblem solution stays on them: the dynamics (defect ≤ `1e-9`),
    /// the boundary positions and velocities, a fixed bandwidth, and for a continued plan
    /// the fixed first acceleration and bandwidth (within `1e-6`: a subproblem solution
    /// meets its equality rows to the solver's accuracy, not exactly). The straight line of a
    /// continued plan does not meet the last; the rest of the flown plan
    /// ([`Iterate::from_knot`]) does.
    fn on_rows(&self, it: &Iterate) -> bool {
        let (sc, last) = (&self.sc, it.r.len() - 1);
        let near = |x: &V3, y: &V3| (x - y).abs().max() <= 1e-6;
        let started = self
            .start
            .is_none_or(|(alpha, accel)| near(&it.a[0], &accel) && near(&it.alpha[0], &alpha));
        let fixed = sc
            .alpha_fixed
            .is_none_or(|a| it.alpha.iter().all(|x| near(x, &V3::repeat(a))));
        started
            && fixed
            && near(&it.r[0], &V3::from(sc.r0))
            && near(&it.v[0], &V3::from(sc.v0))
            && near(&it.r[last], &V3::from(sc.rf))
            && near(&it.v[last], &V3::from(sc.vf))
            && Self::dynamics_defect(it) <= 1e-9
    }

    /// `Σ |r_{k+1} − r_k − Δt v_k − Δt²(2a_k + a_{k+1})/6| + |v_{k+1} − v_k − Δt(a_k + a_{k+1})/2|`
    /// (componentwise): zero for a subproblem solution at a fixed horizon (the rows are
    /// linear); with a free horizon the rows are linearised in `Δt`, and what the step leaves
    /// of them is a violation like any other (SCvx's virtual control, priced by the merit).
    fn dynamics_defect(it: &Iterate) -> f64 {
        let dt = it.dt;
        (0..it.r.len() - 1)
            .map(|k| {
                let dr = it.r[k + 1]
                    - it.r[k]
                    - it.v[k] * dt
                    - (it.a[k] * 2.0 + it.a[k + 1]) * (dt * dt / 6.0);
                let dv = it.v[k + 1] - it.v[k] - (it.a[k] + it.a[k + 1]) * (dt / 2.0);
                dr.abs().sum() + dv.abs().sum()
            })
            .sum()
    }

    fn subproblem(
        &self,
        it: &Iterate,
        phi: &[V3],
        omega: &[V3],
        rho: f64,
    ) -> Result<Subproblem, PlanStatus> {
        let w_knot = self.knot_width();
        let (sigma_v, sigma_u, sigma_o) = (SLACKS, SLACKS + 1, SLACKS + 2);
        let bump = SLACKS + 2 + self.sc.obstacles.len() + BUMP;
        let idx = |k: usize, off: usize, i: usize| w_knot * k + off + i;
        // The forcing at every knot, once: the tube rows of both intervals meeting at a knot use it.
        let forcing: Vec<V3> =
            it.r.iter()
                .zip(&it.v)
                .map(|(r, v)| self.forcing(r, v))
                .collect();
        let sc = &self.sc;
        let n1 = it.r.len();
        let dt = it.dt;
        // With a free horizon the knot spacing T is a variable of every knot, T_{k+1} = T_k:
        // one shared column would be dense (every dynamics and tube row) and fill Clarabel's
        // factorisation; the chain keeps it banded.
        let time = self.time_column(0);
        let mut sp = Subproblem::new(w_knot * n1);
        // The scenario's cost, scaled down beside the horizon when that is free.
        let mut weight = 1.0;
        if let Some(ft) = self.free_time {
            weight = EFFORT_REGULARISATION;
            sp.add_linear(time, (n1 - 1) as f64);
            if ft.dt_lo == ft.dt_hi {
                // Pinned (the polish): an equality, not a box without interior.
                sp.equal(vec![(time, 1.0)], ft.dt_lo);
            } else {
                let radius = Self::time_radius(dt, rho);
                sp.bounds(time, ft.dt_lo.max(dt - radius), ft.dt_hi.min(dt + radius));
            }
        }
        let lam = sc.lambda;
        let (el, gl) = ((-lam * dt).exp(), -(-lam * dt).exp_m1() / lam);
        for k in 0..n1 {
            let wk = if k + 1 == n1 {
                dt + sc.weight_alpha_final / sc.weight_alpha.max(1e-12)
            } else {
                dt
            };
            for i in 0..3 {
                let (rr, rv, ra) = self.trust_radii(it.alpha[k][i], rho);
                sp.add_square(idx(k, E, i), 2.0 * weight * sc.weight_effort * dt);
                sp.add_square(idx(k, ALPHA, i), 2.0 * weight * sc.weight_alpha * wk);
                sp.add_linear(
                    idx(k, ALPHA, i),
                    -2.0 * weight * sc.weight_alpha * wk * sc.alpha_lo,
                );
                match (sc.alpha_fixed, self.start.filter(|_| k == 0)) {
                    (Some(a), _) => sp.equal(vec![(idx(k, ALPHA, i), 1.0)], a),
                    (None, Some((a0, _))) => sp.equal(vec![(idx(k, ALPHA, i), 1.0)], a0[i]),
                    (None, None) => sp.bounds(
                        idx(k, ALPHA, i),
                        sc.alpha_lo.max(it.alpha[k][i] - ra),
                        sc.alpha_hi.min(it.alpha[k][i] + ra),
                    ),
                }
                sp.bounds(idx(k, R, i), it.r[k][i] - rr, it.r[k][i] + rr);
                sp.bounds(idx(k, V, i), it.v[k][i] - rv, it.v[k][i] + rv);
                // m ≥ |v| (see `model_error`), and the forcing w = Δ_F(v, m) + D + η linearised:
                // one variable per knot and axis keeps the tube rows below short (sparse).
                sp.at_most(vec![(idx(k, V, i), 1.0), (idx(k, SPEED, i), -1.0)], 0.0);
                sp.at_most(vec![(idx(k, V, i), -1.0), (idx(k, SPEED, i), -1.0)], 0.0);
                let (g0, grad, grad_m) = self.model_error(&it.r[k], &it.v[k], it.v[k][i].abs(), i);
                let mut form: Linear = vec![(idx(k, FORCING, i), 1.0), (idx(k, SPEED, i), -grad_m)];
                let mut rhs = g0 + sc.disturbance_bound + sc.eta - grad_m * it.v[k][i].abs();
                for j in 0..3 {
                    form.push((idx(k, V, j), -grad[j]));
                    rhs -= grad[j] * it.v[k][j];
                }
                sp.equal(form, rhs);
                // Corollary 2: |v| + Φ + λΩ ≤ ṙ_max, tightened by the velocity bump between
                // knots, β ≥ |a_{j+1} − a_j|Δt/8 over both intervals meeting at the knot (a
                // variable, so the SCP can trade smoothness for speed), and paired with the
                // neighbours' tube (see `node_violations`).
                for j in [k.checked_sub(1), Some(k)].into_iter().flatten() {
                    if j + 1 < n1 {
                        for sign in [1.0, -1.0] {
                            sp.at_most(
                                vec![
                                    (idx(j + 1, A, i), sign * dt / 8.0),
                                    (idx(j, A, i), -sign * dt / 8.0),
                                    (idx(k, bump, i), -1.0),
                                ],
                                0.0,
                            );
                        }
                    }
                }
                let vmax = sc.speed_max - self.tightening.speed[k];
                for l in Self::neighbours(k, n1) {
                    for sign in [1.0, -1.0] {
                        sp.at_most(
                            vec![
                                (idx(k, V, i), sign),
                                (idx(k, bump, i), 1.0),
                                (idx(l, PHI, i), 1.0),
                                (idx(l, OMEGA, i), lam),
                                (idx(k, sigma_v, 0), -1.0),
                            ],
                            vmax,
                        );
                    }
                }
            }
            // e = a + c(v̄) + J(v − v̄)  ([`TrajectoryModel::effort_drift_linearisation`]).
            let (jac, offset) =
                self.model
                    .effort_drift_linearisation(&self.unc.theta, &it.r[k], &it.v[k]);
            for i in 0..3 {
                let mut form: Linear = vec![(idx(k, E, i), 1.0), (idx(k, A, i), -1.0)];
                for j in 0..3 {
                    form.push((idx(k, V, j), -jac[(i, j)]));
                }
                sp.equal(form, offset[i]);
            }
            // ‖e‖ + ū_fb ≤ u_max with ū_fb = ‖b‖, b ≥ the feedback terms linearised at the
            // knot's velocity paired with the tube and bandwidth of the knot and of each
            // neighbour (see `paired_feedback_terms`).
            for l in Self::neighbours(k, n1) {
                let (t0, grad) = self.feedback_linearisation(
                    &it.r[k],
                    &it.v[k],
                    &phi[l],
                    &omega[l],
                    &it.alpha[l],
                );
                let xbar = [
                    it.v[k][0],
                    it.v[k][1],
                    it.v[k][2],
                    it.v[k][0].abs(),
                    it.v[k][1].abs(),
                    it.v[k][2].abs(),
                    phi[l][0],
                    phi[l][1],
                    phi[l][2],
                    omega[l][0],
                    omega[l][1],
                    omega[l][2],
                    it.alpha[l][0],
                    it.alpha[l][1],
                    it.alpha[l][2],
                ];
                let cols = |j: usize| match j {
                    0..=2 => idx(k, V, j),
                    3..=5 => idx(k, SPEED, j - 3),
                    6..=8 => idx(l, PHI, j - 6),
                    9..=11 => idx(l, OMEGA, j - 9),
                    _ => idx(l, ALPHA, j - 12),
                };
                for i in 0..3 {
                    let mut form: Linear = vec![(idx(k, B, i), -1.0)];
                    let mut rhs = -t0[i];
                    // Every coefficient that can be non-zero, zeros included: the pattern
                    // must not depend on the iterate (the solver is reused across
                    // iterations). Axis i's term depends on v, Φ, Ω of every axis but on m
                    // and α of its own only (`feedback_terms`).
                    for j in (0..15).filter(|&j| !matches!(j, 3..=5 | 12..=14) || j % 3 == i) {
                        form.push((cols(j), grad[i][j]));
                        rhs += grad[i][j] * xbar[j];
                    }
                    sp.at_most(form, rhs);
                }
            }
            sp.second_order_cone(vec![
                (vec![(idx(k, S_E, 0), 1.0)], 0.0),
                (vec![(idx(k, E, 0), 1.0)], 0.0),
                (vec![(idx(k, E, 1), 1.0)], 0.0),
                (vec![(idx(k, E, 2), 1.0)], 0.0),
            ]);
            sp.second_order_cone(vec![
                (vec![(idx(k, S_B, 0), 1.0)], 0.0),
                (vec![(idx(k, B, 0), 1.0)], 0.0),
                (vec![(idx(k, B, 1), 1.0)], 0.0),
                (vec![(idx(k, B, 2), 1.0)], 0.0),
            ]);
            sp.at_most(
                vec![
                    (idx(k, S_E, 0), 1.0),
                    (idx(k, S_B, 0), 1.0),
                    (idx(k, sigma_u, 0), -1.0),
                ],
                sc.u_max - self.tightening.actuator[k],
            );
            // Slacks (virtual constraint relaxation, SCvx): non-negative, L1-penalised.
            for j in 0..2 + sc.obstacles.len() {
                sp.bounds(idx(k, sigma_v, j), 0.0, f64::INFINITY);
                sp.add_linear(idx(k, sigma_v, j), PENALTY);
            }
            // Obstacles: n̂ᵀH(r − c) − r_o ≥ ‖HΩ‖ about the iterate.
            for (oi, o) in sc.obstacles.iter().enumerate() {
                let h = V3::from(o.shape);
                let c = V3::from(o.center);
                let d = h.component_mul(&(it.r[k] - c));
                let nd = d.norm();
                // Every obstacle at every knot, far ones too (they cannot bind): the pattern
                // stays fixed and the solver is reused. n̂ᵀd ≤ ‖d‖ for any unit n̂, so a
                // knot on an obstacle's axis gets a valid (conservative) row along x.
                let nh = if nd < 1e-9 {
                    h.component_mul(&V3::x())
                } else {
                    h.component_mul(&(d / nd))
                };
                let mut t_form: Linear = vec![(idx(k, sigma_o, oi), 1.0)];
                for j in 0..3 {
                    t_form.push((idx(k, R, j), nh[j]));
                }
                // Tightened by the chord sag between knots (see `chord_sag`).
                let mut entries = vec![(
                    t_form,
                    -nh.dot(&c)
                        - o.radius
                        - self.tightening.clearance[k]
                        - self.chord_sag(it, k, o, &omega[k]),
                )];
                for j in 0..3 {
                    if h[j] != 0.0 {
                        entries.push((vec![(idx(k, OMEGA, j), h[j])], 0.0));
                    }
                }
                sp.second_order_cone(entries);
            }
        }
        // Boundary conditions.
        let last = n1 - 1;
        for i in 0..3 {
            sp.equal(vec![(idx(0, R, i), 1.0)], sc.r0[i]);
            if let Some((_, a0)) = self.start {
                sp.equal(vec![(idx(0, A, i), 1.0)], a0[i]);
            }
            sp.equal(vec![(idx(0, V, i), 1.0)], sc.v0[i]);
            sp.equal(vec![(idx(last, R, i), 1.0)], sc.rf[i]);
            sp.equal(vec![(idx(last, V, i), 1.0)], sc.vf[i]);
            sp.equal(vec![(idx(0, PHI, i), 1.0)], sc.phi0[i]);
            sp.equal(vec![(idx(0, OMEGA, i), 1.0)], sc.omega0[i]);
        }
        // A row `Σ c_j x_j ≤ b` (or `= b`) whose data depend on the knot spacing: with a free
        // horizon it gains `∂/∂Δt` at the iterate, `g (T − Δt̄)`, so `(T, g)` and `b += g Δt̄`.
        let with_time = |k: usize, mut form: Linear, rhs: f64, g: f64| -> (Linear, f64) {
            if self.free_time.is_some() {
                form.push((self.time_column(k), g));
                (form, rhs + g * dt)
            } else {
                (form, rhs)
            }
        };
        for k in 0..n1 - 1 {
            if self.free_time.is_some() {
                sp.equal(
                    vec![(self.time_column(k + 1), 1.0), (self.time_column(k), -1.0)],
                    0.0,
                );
            }
            for i in 0..3 {
                // Dynamics; with a free horizon, linearised in Δt about the iterate.
                let (ak, ak1) = (it.a[k][i], it.a[k + 1][i]);
                let (form, rhs) = with_time(
                    k,
                    vec![
                        (idx(k + 1, R, i), 1.0),
                        (idx(k, R, i), -1.0),
                        (idx(k, V, i), -dt),
                        (idx(k, A, i), -dt * dt / 3.0),
                        (idx(k + 1, A, i), -dt * dt / 6.0),
                    ],
                    0.0,
                    -(it.v[k][i] + dt * (2.0 * ak + ak1) / 3.0),
                );
                sp.equal(form, rhs);
                let (form, rhs) = with_time(
                    k,
                    vec![
                        (idx(k + 1, V, i), 1.0),
                        (idx(k, V, i), -1.0),
                        (idx(k, A, i), -dt / 2.0),
                        (idx(k + 1, A, i), -dt / 2.0),
                    ],
                    0.0,
                    -(ak + ak1) / 2.0,
                );
                sp.equal(form, rhs);
                if sc.alpha_fixed.is_none() {
                    let dv = sc.alpha_rate_max * dt;
                    for sign in [1.0, -1.0] {
                        let (form, rhs) = with_time(
                            k,
                            vec![(idx(k + 1, ALPHA, i), sign), (idx(k, ALPHA, i), -sign)],
                            dv,
                            -sc.alpha_rate_max,
                        );
                        sp.at_most(form, rhs);
                    }
                }
                // Tube: Φ_{k+1} ≥ f(Φ_k, α_j, w_l) linearised (exact in w), j, l ∈ {k, k+1}.
                for ka in [k, k + 1] {
                    for kw in [k, k + 1] {
                        let wbar = forcing[kw][i];
                        let abar = it.alpha[ka][i];
                        let (f, fx, fa) = exponential_step(phi[k][i], abar, wbar, dt);
                        let fw = -(-abar * dt).exp_m1() / abar;
                        // ∂f/∂Δt = e^{−αΔt}(w − αΦ).
                        let ft = (-abar * dt).exp() * (wbar - abar * phi[k][i]);
                        let (form, rhs) = with_time(
                            k,
                            vec![
                                (idx(k + 1, PHI, i), -1.0),
                                (idx(k, PHI, i), fx),
                                (idx(ka, ALPHA, i), fa),
                                (idx(kw, FORCING, i), fw),
                            ],
                            -f + fx * phi[k][i] + fa * abar + fw * wbar,
                            ft,
                        );
                        sp.at_most(form, rhs);
                    }
                }
                for j in [k, k + 1] {
                    // ∂/∂Δt of e^{−λΔt}Ω_k + (1 − e^{−λΔt})/λ Φ_j = e^{−λΔt}(Φ_j − λΩ_k).
                    let (form, rhs) = with_time(
                        k,
                        vec![
                            (idx(k + 1, OMEGA, i), -1.0),
                            (idx(k, OMEGA, i), el),
                            (idx(j, PHI, i), gl),
                        ],
                        0.0,
                        el * (phi[j][i] - lam * omega[k][i]),
                    );
                    sp.at_most(form, rhs);
                }
            }
        }
        Ok(sp)
    }

    /// The iterate of a subproblem solution linearised about `lin` (its knot spacing, unless
    /// the horizon is free).
    fn read(&self, x: &[f64], lin: &Iterate) -> Iterate {
        let n1 = lin.r.len();
        let w = self.knot_width();
        let get =
            |k: usize, off: usize| V3::new(x[w * k + off], x[w * k + off + 1], x[w * k + off + 2]);
        let sc = &self.sc;
        Iterate {
            r: (0..n1).map(|k| get(k, R)).collect(),
            v: (0..n1).map(|k| get(k, V)).collect(),
            a: (0..n1).map(|k| get(k, A)).collect(),
            alpha: (0..n1)
                .map(|k| get(k, ALPHA).map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi)))
                .collect(),
            dt: match self.free_time {
                Some(ft) => x[self.time_column(0)].clamp(ft.dt_lo, ft.dt_hi),
                None => lin.dt,
            },
        }
    }

    /// The sum of a subproblem solution's slacks: the violation the convex model keeps.
    fn model_violation(&self, x: &[f64]) -> f64 {
        let w = self.knot_width();
        (0..self.sc.intervals + 1)
            .flat_map(|k| (0..2 + self.sc.obstacles.len()).map(move |j| w * k + SLACKS + j))
            .map(|i| x[i].max(0.0))
            .sum()
    }

    /// The convex model's merit at a subproblem solution: effort with the linearised net
    /// command `e`, the bandwidth cost, and the penalised slacks.
    /// (The scenario's cost at the linearisation point's spacing `lin.dt`, as the subproblem
    /// states it; with a free horizon, `N T` plus the regularised scenario cost.)
    fn model_merit(&self, x: &[f64], lin: &Iterate) -> f64 {
        let sc = &self.sc;
        let w = self.knot_width();
        let n1 = lin.r.len();
        let lo = V3::repeat(sc.alpha_lo);
        let mut m = 0.0;
        for k in 0..n1 {
            let at = |off: usize| V3::new(x[w * k + off], x[w * k + off + 1], x[w * k + off + 2]);
            let alpha = at(ALPHA).map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi));
            m += lin.dt
                * (sc.weight_effort * at(E).norm_squared()
                    + sc.weight_alpha * (alpha - lo).norm_squared());
            if k + 1 == n1 {
                m += sc.weight_alpha_final * (alpha - lo).norm_squared();
            }
        }
        let cost = match self.free_time {
            Some(ft) => {
                (n1 - 1) as f64 * x[self.time_column(0)].clamp(ft.dt_lo, ft.dt_hi)
                    + EFFORT_REGULARISATION * m
            }
            None => m,
        };
        cost + PENALTY * self.model_violation(x)
    }

    /// The spline through an iterate's knots.
    pub fn spline(&self, it: &Iterate) -> Result<CubicSpline<3>, Error> {
        CubicSpline::new(it.times(), it.r.clone(), it.v.clone(), it.a.clone())
    }

    /// Certifies an iterate on the fine grid: sound tube, then every constraint (untightened)
    /// at every fine point against the worst `Φ`, `Ω` and `α` of its knot interval.
    pub fn certify(&self, it: &Iterate) -> Option<Certified> {
        let sc = &self.sc;
        // Inconsistent knots are not one spline (it would jump at the knots): no certificate.
        let scale = 1.0 + it.r.iter().map(|r| r.abs().max()).fold(0.0, f64::max);
        if Self::dynamics_defect(it) > 1e-9 * scale {
            return None;
        }
        let spline = self.spline(it).ok()?;
        let (t, dt) = (it.times(), it.dt);
        let tube = certify_tube(
            &self.model,
            &self.unc,
            &self.gains,
            &spline,
            &t,
            &it.alpha,
            V3::from(sc.phi0),
            V3::from(sc.omega0),
            sc.certify_dt,
        )?;
        let mut intervals = Vec::with_capacity(t.len() - 1);
        let mut points = 0;
        for k in 0..t.len() - 1 {
            let mut m = Margins::unbounded();
            let (pm, om) = (tube.phi_max[k], tube.omega_max[k]);
            let amax = it.alpha[k].zip_map(&it.alpha[k + 1], f64::max);
            let steps = (dt / sc.certify_dt).ceil() as usize;
            for j in 0..=steps {
                let r = spline.sample(t[k] + dt * j as f64 / steps as f64);
                points += 1;
                for o in &sc.obstacles {
                    m.obstacle = m.obstacle.min(
                        o.surface_distance(r.y.into())
                            - V3::from(o.shape).component_mul(&om).norm(),
                    );
                }
                let ev = pm + om * sc.lambda;
                for i in 0..3 {
                    m.velocity = m.velocity.min(sc.speed_max - r.ydot[i].abs() - ev[i]);
                }
                m.actuator = m.actuator.min(
                    sc.u_max
                        - self.effort(&r.yddot, &r.y, &r.ydot).norm()
                        - self.feedback_bound(&r.y, &r.ydot, &pm, &om, &amax),
                );
            }
            for i in 0..3 {
                let rate = (it.alpha[k + 1][i] - it.alpha[k][i]).abs() / dt;
                m.bandwidth = m
                    .bandwidth
                    .min(sc.alpha_rate_max * (1.0 + 1e-9) - rate)
                    .min(it.alpha[k][i] - sc.alpha_lo)
                    .min(sc.alpha_hi - it.alpha[k][i]);
            }
            intervals.push(m);
        }
        Some(Certified {
            margins: intervals
                .iter()
                .fold(Margins::unbounded(), |a, b| a.min(*b)),
            intervals,
            tube,
            points,
        })
    }

    /// Solves by SCP from the straight line, certifies, tightens and resumes on failure.
    pub fn solve(&mut self, settings: &ScpSettings) -> (Plan, Option<Iterate>) {
        let it = self.initial_guess();
        self.solve_from(it, settings)
    }

    /// Solves by SCP from `it` (a straight line, or a warm start such as the rest of a
    /// flown plan, [`Iterate::from_knot`]), certifies, tightens where the certificate failed
    /// and resumes. With a free horizon ([`Self::free_final_time`]) each round first
    /// descends with the knot spacing free, then polishes at the horizon found with it fixed
    /// (the dynamics exact again, the scenario's own cost), and certifies that.
    pub fn solve_from(&mut self, it: Iterate, settings: &ScpSettings) -> (Plan, Option<Iterate>) {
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
            caches: Default::default(),
        };
        let out = scp::solve(&mut run, it, settings);
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        let plan = self.plan(
            &out.iterate,
            out.certified.as_ref(),
            out.status,
            out.iterations,
            elapsed,
        );
        (plan, Some(out.iterate))
    }

    /// The true merit of an iterate: its tube propagated, its violations summed, priced.
    fn evaluate(&self, it: &Iterate) -> Evaluated {
        let (phi, omega) = self.propagate(it);
        let violation = self.violation_sum(it, &phi, &omega);
        let merit = self.cost(it) + PENALTY * violation;
        Evaluated {
            phi,
            omega,
            violation,
            merit,
        }
    }

    /// One SCP descent (SCvx, [`crate::scp`]) from `st.it` until the model promises less than
    /// the tolerance, the trust region collapses or the round's iteration budget
    /// (`max_iterations`) is spent. `Ok(converged)`, or the status of a failed subproblem or
    /// of an iterate left violating its constraints. With `project` the first step is taken
    /// whatever it gains: it lands the iterate on the subproblem's linear rows (the polish
    /// after a free-horizon descent, whose iterate has a dynamics defect).
    fn descend(
        &self,
        iterate: &mut Iterate,
        iterations: &mut usize,
        st: &mut Descent,
        settings: &ScpSettings,
        cache: &mut SolverCache,
        mut project: bool,
    ) -> Result<bool, PlanStatus> {
        // SCvx: slacks keep every subproblem feasible; a step is taken when the merit
        // (cost + penalty × re-propagated violations) falls by a fair share of what the
        // convex model predicted.
        let mut cur = self.evaluate(iterate);
        let mut converged = false;
        // The stop tolerance on the merit: relative to the cost at a fixed horizon, the
        // scenario's horizon tolerance (s) with a free one.
        let tolerance = |merit: f64| match self.free_time {
            Some(ft) => ft.tolerance,
            None => settings.cost_tol * merit.abs().max(1.0),
        };
        while *iterations < settings.max_iterations {
            *iterations += 1;
            let it = &*iterate;
            let sp = self.subproblem(it, &cur.phi, &cur.omega, st.rho)?;
            let sol = match sp.solve_reusing(settings.solver_tolerance, cache) {
                Ok(s) => s,
                Err(SolveFailure::Infeasible) => {
                    return Err(PlanStatus::Infeasible {
                        binding: self.binding_guess(it, &cur.phi, &cur.omega),
                    })
                }
                Err(e) => {
                    return Err(PlanStatus::SolverError {
                        failure: SolverFailure::Subproblem(e),
                    })
                }
            };
            let predicted = self.model_merit(&sol.x, it);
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
            let stuck = self.model_violation(&sol.x) >= 0.5 * cur.violation;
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
            let inside = self.trust_fraction(iterate, &new, st.rho) < 0.99;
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
                binding: self.binding_guess(iterate, &cur.phi, &cur.omega),
            });
        }
        Ok(converged)
    }

    /// Each constraint family's violation summed over the knots of an iterate (the
    /// largest is binding).
    fn binding_guess(&self, it: &Iterate, phi: &[V3], omega: &[V3]) -> Infeasibility {
        let mut total = [0.0; 3];
        for k in 0..it.r.len() {
            for (t, v) in total
                .iter_mut()
                .zip(self.node_violations(it, phi, omega, k))
            {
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

    fn plan(
        &self,
        it: &Iterate,
        cert: Option<&Certified>,
        status: PlanStatus,
        scp_iterations: usize,
        solve_ms: f64,
    ) -> Plan {
        let sc = &self.sc;
        let mut outputs = vec![
            OutputPlan::default(),
            OutputPlan::default(),
            OutputPlan::default(),
        ];
        let t = it.times();
        for k in 0..t.len() {
            let u = self
                .model
                .command_of_effort(&self.effort(&it.a[k], &it.r[k], &it.v[k]));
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
            model: PlanModel {
                theta_hat: self.unc.theta.estimate().iter().copied().collect(),
                theta_tilde: self.unc.theta.half_width().iter().copied().collect(),
                disturbance: vec![sc.disturbance_bound; 3],
                eta: vec![sc.eta; 3],
                lambda: vec![sc.lambda; 3],
            },
            phi0: sc.phi0.to_vec(),
            omega0: sc.omega0.to_vec(),
            status,
            scp_iterations,
            solve_ms,
            cost: self.scenario_cost(it),
            certificate,
        }
    }
}

/// One minimum-time run ([`minimum_time`]): the horizon it ended at and how.
#[derive(Clone, Debug, PartialEq)]
pub struct HorizonAttempt {
    /// The horizon `t_f` (s).
    pub t_final: f64,
    /// The plan's status there.
    pub status: PlanStatus,
    /// Whether the plan there was usable and certified.
    pub feasible: bool,
    /// SCP iterations spent.
    pub scp_iterations: usize,
    /// Wall time (ms).
    pub solve_ms: f64,
}

/// The outcome of the minimum-time run.
#[derive(Clone, Debug)]
pub struct MinimumTimePlan<Mo: TrajectoryModel<P> = Drag3d<f64>, const P: usize = 1> {
    /// The problem (with its free horizon and the tightening its certification needed).
    pub problem: CollisionProblem<Mo, P>,
    /// Its plan.
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate>,
    /// The horizon of the certified plan (`None` when the run found none).
    pub t_min_feasible: Option<f64>,
    /// The horizon the run ended at without a certified plan, if it did.
    pub t_max_infeasible: Option<f64>,
    /// The runs, in order (one: the bisection that needed several is gone).
    pub attempts: Vec<HorizonAttempt>,
}

/// Minimum-time collision avoidance (thesis Problem 9, SPEC §5) in one SCP run: the horizon
/// is a decision in `[t_min, t_final]` ([`CollisionProblem::free_final_time`]) with its own
/// trust region, each round polished at the horizon found and certified there; a failed
/// certificate tightens the intervals that failed and the horizon stays free, so it can
/// grow to make room. The SCP stops when the model promises less than `tolerance` seconds.
/// Each horizon keeps the scenario's number of intervals. Errors are the scenario's (no
/// `minimum_time` table, or a problem that cannot be built). The drag model; any model by
/// [`minimum_time_of`].
pub fn minimum_time(
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, Error> {
    minimum_time_from(sc, None, None, settings)
}

/// [`minimum_time`] for a plan that continues another: with `start = (α, a)` the bandwidth
/// and acceleration at the first knot are fixed ([`CollisionProblem::continue_from`]); with
/// `warm` the SCP starts there (the rest of the flown plan, on the same number of
/// intervals) instead of from the straight line.
pub fn minimum_time_from(
    sc: &CollisionScenario,
    start: Option<(V3, V3)>,
    warm: Option<Iterate>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, Error> {
    minimum_time_of(CollisionProblem::new(sc)?, start, warm, settings)
}

/// [`minimum_time_from`] for a problem of any model ([`CollisionProblem::with_model`]; its
/// scenario's `minimum_time` table sets `t_min` and the tolerance).
pub fn minimum_time_of<Mo: TrajectoryModel<P>, const P: usize>(
    mut problem: CollisionProblem<Mo, P>,
    start: Option<(V3, V3)>,
    warm: Option<Iterate>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan<Mo, P>, Error> {
    let sc = problem.scenario().clone();
    let mt = sc
        .minimum_time
        .ok_or(Error::MissingTable("[collision.minimum_time]"))?;
    if let Some((alpha, accel)) = start {
        problem.continue_from(alpha, accel);
    }
    if let Some(w) = &warm {
        if w.r.len() != sc.intervals + 1 {
            return Err(Error::InvalidInput(format!(
                "the warm start has {} knots, the problem {}",
                w.r.len(),
                sc.intervals + 1
            )));
        }
    }
    problem.free_final_time(mt.t_min, sc.t_final, mt.tolerance);
    let first = warm.unwrap_or_else(|| problem.initial_guess());
    let (plan, iterate) = problem.solve_from(first, settings);
    let feasible = plan.status.is_usable() && plan.certificate.certified;
    let t_final = plan.t.last().copied().unwrap_or(sc.t_final);
    let attempts = vec![HorizonAttempt {
        t_final,
        status: plan.status.clone(),
        feasible,
        scp_iterations: plan.scp_iterations,
        solve_ms: plan.solve_ms,
    }];
    Ok(MinimumTimePlan {
        problem,
        plan,
        iterate,
        t_min_feasible: feasible.then_some(t_final),
        t_max_infeasible: (!feasible).then_some(t_final),
        attempts,
    })
}

/// The ADTMPC re-plan (thesis Problem 9 inside Algorithm 3, SPEC §7): from knot `k` of a
/// flown minimum-time plan, with the identified box `[cd_lo, cd_hi]` (inside the plan's),
/// search the shortest remaining horizon again. The new plan starts at the knot's position,
/// velocity, acceleration and bandwidth with `Φ0`, `Ω0` the flown plan's certified tube
/// there, keeps the remaining number of intervals, and its search starts from the flown
/// plan's remaining time (feasible for the smaller box: recursive feasibility) down to the
/// scenario's `t_min` share of it. With the scenario's `replan_iterations` the SCP runs at
/// most that many iterations (the budget of a real-time re-plan): a certified plan that
/// converged within them is [`PlanStatus::Solved`], one the budget stopped
/// [`PlanStatus::IterationLimit`]; a failed certificate cannot be repaired without
/// iterations left and ends as [`PlanStatus::CertificationFailed`] (not usable: the plan in
/// flight stays). The drag model; any model by [`adaptive_replan_of`].
pub fn adaptive_replan(
    flown: &MinimumTimePlan,
    k: usize,
    cd_lo: f64,
    cd_hi: f64,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, Error> {
    let theta = ParamBox::new(Vector1::new(cd_lo), Vector1::new(cd_hi))?;
    adaptive_replan_of(flown, k, theta, settings)
}

/// [`adaptive_replan`] for a plan of any model, with the identified box `theta` (inside the
/// plan's).
pub fn adaptive_replan_of<Mo: TrajectoryModel<P>, const P: usize>(
    flown: &MinimumTimePlan<Mo, P>,
    k: usize,
    theta: ParamBox<f64, P>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan<Mo, P>, Error> {
    let it = flown
        .iterate
        .as_ref()
        .ok_or_else(|| Error::Replan("the flown plan has no iterate".into()))?;
    let p = &flown.plan;
    let n1 = p.t.len();
    if k + 2 >= n1 || it.r.len() != n1 {
        return Err(Error::Replan(format!(
            "knot {k} leaves fewer than two intervals of {}",
            n1 - 1
        )));
    }
    if p.outputs
        .iter()
        .any(|o| o.phi.len() != n1 || o.omega.len() != n1)
    {
        return Err(Error::Replan(
            "the flown plan has no certified tube to start from".into(),
        ));
    }
    if !theta.is_subset_of(&flown.problem.unc.theta) {
        return Err(Error::Replan(format!(
            "identified box [{:?}, {:?}] is not inside the plan's",
            theta.lo().as_slice(),
            theta.hi().as_slice()
        )));
    }
    let base = flown.problem.scenario();
    let mut s = base.clone();
    s.r0 = it.r[k].into();
    s.v0 = it.v[k].into();
    s.phi0 = std::array::from_fn(|i| p.outputs[i].phi[k]);
    s.omega0 = std::array::from_fn(|i| p.outputs[i].omega[k]);
    s.intervals = n1 - 1 - k;
    let remaining = p.t[n1 - 1] - p.t[k];
    let share = base
        .minimum_time
        .map_or(0.5, |m| (m.t_min / base.t_final).clamp(0.05, 1.0));
    let tolerance = base.minimum_time.map_or(0.25, |m| m.tolerance);
    let budget = base.minimum_time.and_then(|m| m.replan_iterations);
    s.t_final = remaining;
    s.minimum_time = Some(crate::scenario::MinimumTime {
        t_min: share * remaining,
        tolerance,
        replan_iterations: budget,
    });
    let settings = ScpSettings {
        max_iterations: budget.map_or(settings.max_iterations, |b| b.min(settings.max_iterations)),
        ..*settings
    };
    minimum_time_of(
        CollisionProblem::with_model(flown.problem.model.clone(), theta, &s)?,
        Some((it.alpha[k], it.a[k])),
        Some(it.from_knot(k)),
        &settings,
    )
}

/// One plan of a receding-horizon run, flown from its start until `switch_knot`.
#[derive(Clone, Debug)]
pub struct Segment {
    /// Start time of the plan on the mission clock (s).
    pub t_start: f64,
    /// Indices (into the scenario's list) of the obstacles known to this plan.
    pub known: Vec<usize>,
    /// The plan (its own clock starts at 0).
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate>,
    /// The knot at which the next plan took over (the last knot if none did).
    pub switch_knot: usize,
}

/// Whether obstacle `o`'s surface is within `range` of `r`.
fn sensed(o: &Obstacle, r: &V3, range: f64) -> bool {
    o.surface_distance((*r).into()) <= range
}

/// Receding-horizon DTMPC (thesis Fig. 4-3): plans with the obstacles sensed so far, flies
/// the plan knot by knot, and when the reference position at a knot senses a new obstacle
/// re-plans from that knot — its position, velocity, acceleration and bandwidth, and its
/// certified `Φ`, `Ω` as `Φ0`, `Ω0` (SPEC §7) — to the goal over the remaining time, on
/// the same grid step. Stops at the goal or at the first plan without a certificate. The
/// drag model; any model by [`receding_horizon_of`].
pub fn receding_horizon(
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<Vec<Segment>, Error> {
    let theta = ParamBox::new(Vector1::new(sc.cd_lo), Vector1::new(sc.cd_hi))?;
    receding_horizon_of(&Drag3d::new(V3::from(sc.gravity)), theta, sc, settings)
}

/// [`receding_horizon`] for any model with the parameter box `theta`
/// ([`CollisionProblem::with_model`]).
pub fn receding_horizon_of<Mo: TrajectoryModel<P>, const P: usize>(
    model: &Mo,
    theta: ParamBox<f64, P>,
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<Vec<Segment>, Error> {
    let range = sc
        .receding_horizon
        .ok_or(Error::MissingTable("[collision.receding_horizon]"))?
        .sensing_range;
    let mut known: Vec<usize> = (0..sc.obstacles.len())
        .filter(|&j| sensed(&sc.obstacles[j], &V3::from(sc.r0), range))
        .collect();
    let mut s = sc.clone();
    s.receding_horizon = None;
    let mut start: Option<(V3, V3)> = None;
    let (mut t_start, mut segments) = (0.0, Vec::new());
    loop {
        s.obstacles = known.iter().map(|&j| sc.obstacles[j]).collect();
        let mut problem = CollisionProblem::with_model(model.clone(), theta, &s)?;
        if let Some((a, acc)) = start {
            problem.continue_from(a, acc);
        }
        let (plan, iterate) = problem.solve(settings);
        let n1 = plan.t.len();
        let ok = plan.status.is_usable() && plan.certificate.certified;
        let newly = |k: usize, it: &Iterate| -> Vec<usize> {
            (0..sc.obstacles.len())
                .filter(|j| !known.contains(j) && sensed(&sc.obstacles[*j], &it.r[k], range))
                .collect()
        };
        let switch = match (&iterate, ok) {
            (Some(it), true) => (1..n1.saturating_sub(2)).find(|&k| !newly(k, it).is_empty()),
            _ => None,
        };
        let switch_knot = switch.unwrap_or(n1 - 1);
        let seg = Segment {
            t_start,
            known: known.clone(),
            plan,
            iterate,
            switch_knot,
        };
        let (Some(k), Some(it)) = (switch, seg.iterate.clone()) else {
            segments.push(seg);
            return Ok(segments);
        };
        known.extend(newly(k, &it));
        known.sort_unstable();
        let p = &seg.plan;
        s.r0 = it.r[k].into();
        s.v0 = it.v[k].into();
        s.phi0 = std::array::from_fn(|i| p.outputs[i].phi[k]);
        s.omega0 = std::array::from_fn(|i| p.outputs[i].omega[k]);
        s.intervals = n1 - 1 - k;
        s.t_final = p.t[n1 - 1] - p.t[k];
        start = Some((it.alpha[k], it.a[k]));
        t_start += p.t[k];
        segments.push(seg);
    }
}

/// The flown reference of a receding-horizon run as one plan on the mission clock: each
/// segment up to its switch knot. Certified when every segment was; margins are the least
/// over segments; iterations, solve time and cost are summed over the plans.
pub fn stitch(segments: &[Segment]) -> Option<Plan> {
    let first = segments.first()?;
    let last = segments.last()?;
    let mut out = first.plan.clone();
    out.t.clear();
    for o in &mut out.outputs {
        *o = OutputPlan::default();
    }
    out.scp_iterations = 0;
    out.solve_ms = 0.0;
    out.cost = 0.0;
    out.status = last.plan.status.clone();
    out.certificate.points = 0;
    for (n, s) in segments.iter().enumerate() {
        let end = if n + 1 == segments.len() {
            s.plan.t.len()
        } else {
            s.switch_knot
        };
        out.t
            .extend(s.plan.t.iter().take(end).map(|t| t + s.t_start));
        for (o, p) in out.outputs.iter_mut().zip(&s.plan.outputs) {
            for (dst, src) in [
                (&mut o.y, &p.y),
                (&mut o.ydot, &p.ydot),
                (&mut o.yddot, &p.yddot),
                (&mut o.u, &p.u),
                (&mut o.alpha, &p.alpha),
                (&mut o.v, &p.v),
                (&mut o.phi, &p.phi),
                (&mut o.omega, &p.omega),
                (&mut o.phi_max, &p.phi_max),
                (&mut o.omega_max, &p.omega_max),
            ] {
                dst.extend(src.iter().take(end));
            }
        }
        out.scp_iterations += s.plan.scp_iterations;
        out.solve_ms += s.plan.solve_ms;
        out.cost += s.plan.cost;
        out.certificate.points += s.plan.certificate.points;
        out.certificate.certified &= s.plan.certificate.certified;
        for (name, m) in &s.plan.certificate.margins {
            match out.certificate.margins.iter_mut().find(|(n, _)| n == name) {
                Some(e) => e.1 = e.1.min(*m),
                None => out.certificate.margins.push((*name, *m)),
            }
        }
        if !(s.plan.status.is_usable() && s.plan.certificate.certified) {
            out.status = s.plan.status.clone();
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::shipped;

    fn problem(name: &str) -> CollisionProblem {
        CollisionProblem::new(&shipped(name).into_collision().unwrap()).unwrap()
    }

    /// The chord lemma behind the obstacle rows' sag ([`chord_clearance`]): sampled chords
    /// (fixed seed) whose ends are both at least `chord_clearance(ρ, L)` outside a circle
    /// never come inside it, and chords with both ends at exactly that distance, symmetric
    /// about a diameter, touch it (the bound is the least).
    #[test]
    fn a_chord_with_ends_outside_by_the_chord_clearance_stays_outside_the_circle() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(25);
        let nearest = |a: V3, b: V3| {
            // Least distance of the segment [a, b] to the origin.
            let d = b - a;
            let s = (-a.dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            (a + d * s).norm()
        };
        let mut checked = 0;
        while checked < 20_000 {
            let rho = rng.random_range(0.5..2.0);
            let mut end = || {
                let ang: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let r: f64 = rng.random_range(0.0..0.6);
                V3::new(ang.cos(), ang.sin(), 0.0) * (rho + r * r)
            };
            let (a, b) = (end(), end());
            let l = (b - a).norm();
            let out = rho + chord_clearance(rho, l);
            if a.norm() < out || b.norm() < out {
                continue;
            }
            checked += 1;
            assert!(
                nearest(a, b) >= rho - 1e-12,
                "ρ {rho}, L {l}: {}",
                nearest(a, b)
            );
        }
        for (rho, l) in [(1.2_f64, 0.65_f64), (0.8, 0.3), (1.0, 3.0)] {
            let r = rho + chord_clearance(rho, l);
            let y = (r * r - l * l / 4.0).sqrt();
            let (a, b) = (V3::new(-l / 2.0, y, 0.0), V3::new(l / 2.0, y, 0.0));
            assert!((nearest(a, b) - rho).abs() < 1e-12);
        }
    }

    /// `ū_fb` bounds the controller's feedback: at sampled references (speeds 0–2.5 m/s,
    /// axis-aligned and oblique, bandwidths and tubes over the scenario ranges) and states
    /// inside the tube (`|ỹ| ≤ Ω`, `|s| ≤ Φ`, corners and interior), the boundary-layer
    /// controller's command stays within `ū_fb` of the feedforward; and the per-axis bound is
    /// never looser than the whole-vector drift bound added once (SPEC §4).
    #[test]
    fn the_feedback_bound_holds_for_commands_inside_the_tube() {
        use firmware_core::boundary_layer::BoundaryLayerController;
        use firmware_core::model::OutputState;
        use firmware_core::reference::Reference;
        let p = problem("collision-dtmpc.toml");
        let ctrl = BoundaryLayerController::new(p.gains);
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut worst, mut checked) = (0.0f64, 0usize);
        for case in 0..400 {
            let mut v = V3::from_fn(|_, _| 2.0 * uniform() - 1.0);
            if case % 4 == 0 {
                v = V3::new(0.0, v.y, 0.0);
            }
            if case % 7 == 0 {
                v = V3::zeros();
            }
            let v = v * (2.5 * uniform() / v.norm().max(1.0));
            let a = V3::from_fn(|_, _| 4.0 * uniform() - 2.0);
            let phi = V3::from_fn(|_, _| 0.02 + 0.5 * uniform());
            let omega = V3::from_fn(|_, _| 0.01 + 0.3 * uniform());
            let alpha = V3::from_fn(|_, _| 0.5 + 3.5 * uniform());
            let y = V3::new(0.0, 5.0, 1.0);
            let r = Reference::new(y, v, a);
            let u_ff = p.effort(&a, &y, &v) - V3::from(p.sc.gravity);
            let bound = p.feedback_bound(&y, &v, &phi, &omega, &alpha);
            let (c_hat, c_tilde) = (p.unc.theta.estimate()[0], p.unc.theta.half_width()[0]);
            let lam = p.sc.lambda;
            let ev = phi + omega * lam;
            let (nv, ne) = (v.norm(), ev.norm());
            let rest = V3::from_fn(|i, _| {
                c_tilde * ((nv + ne) * ev[i] + ne * v[i].abs()) + lam * ev[i] + alpha[i] * phi[i]
            });
            assert!(
                bound <= 2.0 * c_hat * (nv + ne) * ne + rest.norm() + 1e-12,
                "looser than the whole-vector bound"
            );
            for j in 0..40 {
                // Tube coordinates: corners for the first 8 samples, then the interior.
                let pick = |b: usize, w: f64, u: f64| {
                    if j < 8 {
                        if (j >> b) & 1 == 1 {
                            w
                        } else {
                            -w
                        }
                    } else {
                        w * (2.0 * u - 1.0)
                    }
                };
                let e = V3::from_fn(|i, _| pick(i, omega[i], uniform()));
                let s = V3::from_fn(|i, _| pick((i + 1) % 3, phi[i], uniform()));
                // s = ė + λ e  ⇒  ė = s − λ e.
                let x = OutputState::new(y + e, v + s - e * lam);
                let out = ctrl
                    .command(&p.model, &p.unc, &x, &r, &phi, &alpha)
                    .unwrap();
                let dev = (out.u - u_ff).norm();
                assert!(
                    dev <= bound * (1.0 + 1e-12),
                    "case {case}: feedback {dev} above the bound {bound}"
                );
                worst = worst.max(dev / bound);
                checked += 1;
            }
        }
        println!("{checked} commands, largest feedback / ū_fb = {worst:.3}");
    }

    /// A failed interval tightens its own two knots only, by 1.5× its excess plus 1 mm (a
    /// knot between two failed intervals by the larger excess), and a second failure there
    /// adds to the first.
    #[test]
    fn a_failed_certificate_tightens_only_the_knots_of_its_interval() {
        let ok = Margins {
            obstacle: 0.1,
            velocity: 0.1,
            actuator: 0.1,
            bandwidth: 0.1,
        };
        let mut intervals = vec![ok; 10];
        intervals[6].actuator = -0.02;
        intervals[9].velocity = -0.01;
        intervals[2].obstacle = -0.01;
        intervals[3].obstacle = -0.03;
        let mut t = Tightening::zero(11);
        assert!(t.tighten(&intervals));
        for k in 0..11 {
            let a = if k == 6 || k == 7 { 0.031 } else { 0.0 };
            let v = if k >= 9 { 0.016 } else { 0.0 };
            // Knot 3 sits between two failed intervals: the larger excess, once.
            let c = match k {
                2 => 0.016,
                3 | 4 => 0.046,
                _ => 0.0,
            };
            assert!(
                (t.actuator[k] - a).abs() < 1e-12,
                "knot {k}: {}",
                t.actuator[k]
            );
            assert!((t.speed[k] - v).abs() < 1e-12, "knot {k}: {}", t.speed[k]);
            assert!(
                (t.clearance[k] - c).abs() < 1e-12,
                "knot {k}: {}",
                t.clearance[k]
            );
        }
        assert!(t.tighten(&intervals));
        assert!((t.actuator[7] - 0.062).abs() < 1e-12);
        assert!(!t.tighten(&vec![ok; 10]));
    }

    /// The plan exports the certificate's interval maxima: each at least both neighbouring
    /// knot values, the last row the last knot's, and `max_omega` is their largest.
    #[test]
    fn the_plan_exports_the_certified_interval_maxima() {
        let mut p = problem("collision-dtmpc.toml");
        let (plan, _) = p.solve(&ScpSettings::default());
        assert!(plan.certificate.certified);
        let mut rises = 0;
        for o in &plan.outputs {
            let n = o.phi.len();
            assert_eq!((o.phi_max.len(), o.omega_max.len()), (n, n));
            for k in 0..n - 1 {
                assert!(o.phi_max[k] >= o.phi[k].max(o.phi[k + 1]));
                assert!(o.omega_max[k] >= o.omega[k].max(o.omega[k + 1]));
                rises += usize::from(o.omega_max[k] > o.omega[k].max(o.omega[k + 1]));
            }
            assert_eq!(
                (o.phi_max[n - 1], o.omega_max[n - 1]),
                (o.phi[n - 1], o.omega[n - 1])
            );
        }
        let knot_max = plan
            .outputs
            .iter()
            .flat_map(|o| o.omega.iter())
            .fold(0.0, |a: f64, b| a.max(*b));
        let interval_max = plan
            .outputs
            .iter()
            .flat_map(|o| o.omega_max.iter())
            .fold(0.0, |a: f64, b| a.max(*b));
        assert_eq!(plan.max_omega(), interval_max.max(knot_max));
        println!("Ω rises between knots above both knot values on {rises} intervals; max {interval_max} vs knots {knot_max}");
    }

    /// The look-ahead stop keeps its promise: the subproblem linearised about the returned
    /// plan — even with the largest trust region — predicts a merit gain within the cost
    /// tolerance, so the solve it skipped would have stopped the SCP too.
    #[test]
    fn the_look_ahead_stop_leaves_no_more_than_the_tolerance_to_gain() {
        let mut p = problem("collision-dtmpc.toml");
        let settings = ScpSettings::default();
        let (plan, solved) = p.solve(&settings);
        assert_eq!(plan.status, PlanStatus::Solved);
        let it = solved.unwrap();
        let p = problem("collision-dtmpc.toml");
        let (phi, omega) = p.propagate(&it);
        let merit = p.cost(&it) + PENALTY * p.violation_sum(&it, &phi, &omega);
        // The next subproblem, even with the largest trust region.
        let sp = p
            .subproblem(&it, &phi, &omega, settings.trust_region)
            .unwrap();
        let x = sp.solve_to(settings.solver_tolerance).unwrap().x;
        let gain = merit - p.model_merit(&x, &it);
        println!("merit {merit}, the next model promises {gain}");
        assert!(gain <= settings.cost_tol * merit, "gain {gain} of {merit}");
    }

    /// Within a vanishing trust region the convex model can gain no more than first order
    /// in the radius: its predicted merit must match the true merit (cost + penalised
    /// violations of the re-propagated tube) at its own linearisation point, for an
    /// iterate with violations (the straight line) and for the solution. The tolerance is
    /// Clarabel's accuracy: its interior-point solution meets actuator slacks of ~1e-4 only
    /// to ~1e-5 each (2.4e-4 of the merit in all, measured); a row stated differently from
    /// `node_violations` shows up at the percent level.
    #[test]
    fn the_convex_model_matches_the_true_merit_at_its_linearisation_point() {
        let mut p = problem("collision-dtmpc.toml");
        let guess = p.initial_guess();
        let (_, solved) = p.solve(&ScpSettings::default());
        let p = problem("collision-dtmpc.toml");
        for (name, it) in [("initial guess", guess), ("solution", solved.unwrap())] {
            let (phi, omega) = p.propagate(&it);
            let truth = p.cost(&it) + PENALTY * p.violation_sum(&it, &phi, &omega);
            let sp = p.subproblem(&it, &phi, &omega, 1e-7).unwrap();
            let x = sp.solve_to(1e-9).unwrap().x;
            let model = p.model_merit(&x, &it);
            assert!(
                (model - truth).abs() <= 1e-3 * truth,
                "{name}: model {model} against true merit {truth}"
            );
        }
    }

    /// The polish is skipped only when it would not have stepped: for the minimum-time plans
    /// of both shipped boxes and a warm re-plan, `polish_would_stop` holds at the descent's
    /// result, and the polish run anyway (a fresh solver, the horizon pinned) stops at its
    /// first solve with the iterate unchanged, bit for bit.
    #[test]
    fn a_skipped_polish_would_have_stopped_without_a_step() {
        let settings = ScpSettings::default();
        let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
        let flown = minimum_time(&sc, &settings).unwrap();
        let shrunk = shipped("adtmpc-min-time-shrunk.toml")
            .into_collision()
            .unwrap();
        let replan = adaptive_replan(&flown, 4, 0.1, 0.2, &settings).unwrap();
        for m in [minimum_time(&shrunk, &settings).unwrap(), flown, replan] {
            let it = m.iterate.clone().unwrap();
            let mut p = m.problem;
            let ft = p.free_time.unwrap();
            assert!(p.polish_would_stop(&it, ft, &settings));
            p.free_time = Some(FreeTime {
                dt_lo: it.dt,
                dt_hi: it.dt,
                ..ft
            });
            let mut polished = it.clone();
            let mut st = Descent {
                rho: settings.trust_region,
                on_rows: true,
            };
            let mut iterations = 0;
            let converged = p.descend(
                &mut polished,
                &mut iterations,
                &mut st,
                &settings,
                &mut SolverCache::default(),
                false,
            );
            assert_eq!(converged, Ok(true));
            assert_eq!(iterations, 1);
            assert_eq!((polished.r, polished.v, polished.a), (it.r, it.v, it.a));
            assert_eq!(polished.dt.to_bits(), it.dt.to_bits());
        }
    }

    /// A warm re-plan starts on its subproblem's rows (the rest of the flown plan meets the
    /// dynamics and the fixed first acceleration and bandwidth), so its first rejected step
    /// is line-searched; the straight line of the same continued plan is not on them.
    #[test]
    fn the_rest_of_a_flown_plan_is_on_the_rows_of_its_replan() {
        let settings = ScpSettings::default();
        let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
        let flown = minimum_time(&sc, &settings).unwrap();
        let it = flown.iterate.as_ref().unwrap();
        let replan = adaptive_replan(&flown, 4, 0.1, 0.2, &settings).unwrap();
        let mut p = replan.problem;
        assert!(p.on_rows(&it.from_knot(4)));
        assert!(!p.on_rows(&p.initial_guess()));
        // A first acceleration other than the fixed one is off the rows.
        let mut off = it.from_knot(4);
        off.a[0].x += 1e-3;
        assert!(!p.on_rows(&off));
        p.start = None;
        assert!(p.on_rows(&it.from_knot(4)));
    }

    /// A re-plan with a budget (`replan_iterations = 1`, the shipped ADTMPC scenario) takes
    /// exactly one SCP iteration, reports the budget as its status, and is certified and no
    /// longer than the rest of the flown plan (which is feasible for the smaller box); run to
    /// convergence the same re-plan is at least as short, within the horizon tolerance.
    #[test]
    fn a_budgeted_replan_is_one_certified_iteration_no_longer_than_the_flown_rest() {
        let settings = ScpSettings::default();
        let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
        assert_eq!(sc.minimum_time.unwrap().replan_iterations, Some(1));
        let flown = minimum_time(&sc, &settings).unwrap();
        let rest = flown.plan.t.last().unwrap() - flown.plan.t[4];
        let budgeted = adaptive_replan(&flown, 4, 0.1, 0.2, &settings).unwrap();
        assert_eq!(budgeted.plan.scp_iterations, 1);
        assert_eq!(budgeted.plan.status, PlanStatus::IterationLimit);
        assert!(budgeted.plan.certificate.certified);
        let t_budgeted = budgeted.t_min_feasible.unwrap();
        assert!(t_budgeted <= rest, "{t_budgeted} > {rest}");
        let mut free = sc.clone();
        free.minimum_time.as_mut().unwrap().replan_iterations = None;
        let converging = minimum_time(&free, &settings).unwrap();
        let full = adaptive_replan(&converging, 4, 0.1, 0.2, &settings).unwrap();
        assert_eq!(full.plan.status, PlanStatus::Solved);
        assert!(full.plan.scp_iterations > 1);
        let t_full = full.t_min_feasible.unwrap();
        let tolerance = sc.minimum_time.unwrap().tolerance;
        assert!(
            t_full <= t_budgeted + tolerance,
            "{t_full} against {t_budgeted}"
        );
        println!("rest {rest}, budgeted {t_budgeted}, converged {t_full}");
        // Refined on the same box from its next knot, again and again, the budgeted plans
        // arrive no later each time, and the SCP converges within its one iteration before
        // long: Solved (a descent that converged as the budget ran out is not left to a
        // polish that could not solve), so a host in the loop stops refining.
        let (mut plan, mut arrival) = (budgeted, flown.plan.t[4] + t_budgeted);
        let mut statuses = vec![];
        for _ in 0..8 {
            let start = arrival - plan.plan.t.last().unwrap() + plan.plan.t[1];
            plan = adaptive_replan(&plan, 1, 0.1, 0.2, &settings).unwrap();
            assert!(plan.plan.certificate.certified && plan.plan.scp_iterations == 1);
            let next = start + plan.t_min_feasible.unwrap();
            assert!(next <= arrival + 1e-9, "{next} after {arrival}");
            arrival = next;
            statuses.push(plan.plan.status.clone());
            if plan.plan.status == PlanStatus::Solved {
                break;
            }
        }
        println!("refinements: {statuses:?}, arrival {arrival}");
        assert_eq!(statuses.last(), Some(&PlanStatus::Solved), "{statuses:?}");
    }
}
