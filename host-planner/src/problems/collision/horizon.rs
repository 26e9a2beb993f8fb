//! The horizon: minimum time (thesis Problem 9, SPEC §5) with the knot spacing a decision
//! of one SCP run, the ADTMPC re-plan from a flown plan (Algorithm 3, SPEC §7), and
//! receding-horizon DTMPC (thesis Fig. 4-3).
//!
//! With a free horizon every knot holds a copy `T_k` of the spacing, `T_{k+1} = T_k` (one
//! shared column would be dense — every dynamics and tube row — and fill Clarabel's
//! factorisation; the chain keeps it banded), `T ∈ [t_min/N, t_f/N]` within its own trust
//! region, and the cost is `N T` plus `1e-2` × the scenario's (the effort regularisation).

use super::families::cost::{self, EFFORT_REGULARISATION};
use super::families::Rows;
use super::iterate::Iterate;
use super::{CollisionProblem, PENALTY, V};
use crate::plan::{OutputPlan, Plan, PlanStatus};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::scenario::CollisionScenario;
use crate::scp::ScpSettings;
use crate::subproblem::Subproblem;
use crate::Error;
use firmware_core::model::ParamBox;
use firmware_core::models::Drag;

/// Free final time: the knot spacing `Δt` is a decision in `[dt_lo, dt_hi]` with its own
/// trust region, and the cost is the horizon `NΔt` plus [`EFFORT_REGULARISATION`] × the
/// scenario's cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct FreeTime {
    /// Least knot spacing (`t_min/N`).
    pub(super) dt_lo: f64,
    /// Largest knot spacing (`t_final/N`).
    pub(super) dt_hi: f64,
    /// The SCP stops when the convex model promises less than this gain in horizon (s).
    pub(super) tolerance: f64,
}

/// Trust-region radius on the knot spacing at the largest radius `ρ = 3`: a step may change
/// the horizon by `TIME_TRUST_REGION × ρ/3` of itself (15 %).
const TIME_TRUST_REGION: f64 = 0.15;

/// The trust-region radius on the knot spacing `Δt` (free horizon):
/// [`TIME_TRUST_REGION`] `× ρ/3 × Δt`.
pub(super) fn time_radius(dt: f64, rho: f64) -> f64 {
    TIME_TRUST_REGION * rho / 3.0 * dt
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// With a free horizon: the horizon's cost `N T_0`, the spacing's range (an equality when
    /// pinned, the polish) and the chain `T_{k+1} = T_k`.
    pub(super) fn horizon(&self, sp: &mut Subproblem) {
        let c = self;
        let (Some(ft), Some(t0)) = (c.p.free_time, c.lay.time(0)) else {
            return;
        };
        let n1 = c.knots();
        sp.add_linear(t0, (n1 - 1) as f64);
        if ft.dt_lo == ft.dt_hi {
            sp.equal(vec![(t0, 1.0)], ft.dt_lo);
        } else {
            let radius = time_radius(c.it.dt, c.rho);
            sp.bounds(
                t0,
                ft.dt_lo.max(c.it.dt - radius),
                ft.dt_hi.min(c.it.dt + radius),
            );
        }
        for k in 0..n1 - 1 {
            if let (Some(a), Some(b)) = (c.lay.time(k + 1), c.lay.time(k)) {
                sp.equal(vec![(a, 1.0), (b, -1.0)], 0.0);
            }
        }
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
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

    /// Whether the polish after a free-horizon descent from a consistent `it` would stop at
    /// its first solve without a step, so that the solve can be skipped: `it` violates by at
    /// most `0.1 feasibility_tol` (the descent's "not violating"), and the most the polish
    /// could gain is below half its stop tolerance. With the spacing pinned the polish's
    /// model merit is at least the horizon `NΔt` (the effort and the slacks are
    /// non-negative), and the true merit is the horizon + [`EFFORT_REGULARISATION`] × the
    /// scenario's cost + [`PENALTY`] × the violation, so it can gain at most the last two
    /// terms; half the tolerance leaves room for the solver's accuracy in the effort.
    pub(super) fn polish_would_stop(
        &self,
        it: &Iterate<M>,
        ft: FreeTime,
        settings: &ScpSettings,
    ) -> bool {
        let ev = self.evaluate(it);
        ev.violation <= 0.1 * settings.feasibility_tol
            && EFFORT_REGULARISATION * cost::scenario_cost(self, it) + PENALTY * ev.violation
                <= 0.5 * ft.tolerance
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
pub struct MinimumTimePlan<
    Mo: TrajectoryModel<M, P> = Drag<f64, 3>,
    const M: usize = 3,
    const P: usize = 1,
> {
    /// The problem (with its free horizon and the tightening its certification needed).
    pub problem: CollisionProblem<Mo, M, P>,
    /// Its plan.
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate<M>>,
    /// The horizon of the certified plan (`None` when the run found none).
    pub t_min_feasible: Option<f64>,
    /// The horizon the run ended at without a certified plan, if it did.
    pub t_max_infeasible: Option<f64>,
    /// The runs, in order (one: the bisection that needed several is gone).
    pub attempts: Vec<HorizonAttempt>,
}

/// Minimum-time collision avoidance (thesis Problem 9, SPEC §5) in one SCP run, for a problem
/// of any model ([`CollisionProblem::new`] for the thesis's vehicle,
/// [`CollisionProblem::drag`] for the drag model in `M` outputs,
/// [`CollisionProblem::with_model`] for a model of your own): the horizon is a decision in
/// `[t_min, t_final]` ([`CollisionProblem::free_final_time`]) with its own trust region, each
/// round polished at the horizon found and certified there; a failed certificate tightens the
/// intervals that failed and the horizon stays free, so it can grow to make room. The SCP
/// stops when the model promises less than the scenario's `tolerance` seconds. Each horizon
/// keeps the scenario's number of intervals. Errors: no `minimum_time` table.
pub fn minimum_time<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    problem: CollisionProblem<Mo, M, P>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan<Mo, M, P>, Error> {
    continued_minimum_time(problem, None, None, settings)
}

/// [`minimum_time`] for a plan that continues another: with `start = (α, a)` the bandwidth
/// and acceleration at the first knot are fixed ([`CollisionProblem::continue_from`]); with
/// `warm` the SCP starts there (the rest of the flown plan, on the same number of intervals)
/// instead of from the straight line.
fn continued_minimum_time<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    mut problem: CollisionProblem<Mo, M, P>,
    start: Option<(V<M>, V<M>)>,
    warm: Option<Iterate<M>>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan<Mo, M, P>, Error> {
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
/// flown minimum-time plan, with the identified box `theta` (inside the plan's),
/// search the shortest remaining horizon again. The new plan starts at the knot's position,
/// velocity, acceleration and bandwidth with `Φ0`, `Ω0` the flown plan's certified tube
/// there, keeps the remaining number of intervals, and its search starts from the flown
/// plan's remaining time (feasible for the smaller box: recursive feasibility) down to the
/// scenario's `t_min` share of it. With the scenario's `replan_iterations` the SCP runs at
/// most that many iterations (the budget of a real-time re-plan): a certified plan that
/// converged within them is [`PlanStatus::Solved`], one the budget stopped
/// [`PlanStatus::IterationLimit`]; a failed certificate cannot be repaired without
/// iterations left and ends as [`PlanStatus::CertificationFailed`] (not usable: the plan in
/// flight stays). Any model.
pub fn adaptive_replan<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    flown: &MinimumTimePlan<Mo, M, P>,
    k: usize,
    theta: ParamBox<f64, P>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan<Mo, M, P>, Error> {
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
    let mut s = continued(base, it, p, k);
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
    let problem = CollisionProblem::with_model(flown.problem.model.clone(), theta, &s)?
        .with_input_gain(flown.problem.unc.input_gain)?;
    continued_minimum_time(
        problem,
        Some((it.alpha[k], it.a[k])),
        Some(it.from_knot(k)),
        &settings,
    )
}

/// The scenario of a plan that continues plan `p` (iterate `it`) from its knot `k`: the
/// knot's position and velocity, the certified tube there as `Φ0`, `Ω0`, the remaining
/// intervals and time.
fn continued<const M: usize>(
    base: &CollisionScenario,
    it: &Iterate<M>,
    p: &Plan,
    k: usize,
) -> CollisionScenario {
    let n1 = p.t.len();
    let mut s = base.clone();
    s.r0 = it.r[k].iter().copied().collect();
    s.v0 = it.v[k].iter().copied().collect();
    s.phi0 = p.outputs.iter().map(|o| o.phi[k]).collect();
    s.omega0 = p.outputs.iter().map(|o| o.omega[k]).collect();
    s.intervals = n1 - 1 - k;
    s.t_final = p.t[n1 - 1] - p.t[k];
    s
}

/// One plan of a receding-horizon run, flown from its start until `switch_knot`.
#[derive(Clone, Debug)]
pub struct Segment<const M: usize = 3> {
    /// Start time of the plan on the mission clock (s).
    pub t_start: f64,
    /// Indices (into the scenario's list) of the obstacles known to this plan.
    pub known: Vec<usize>,
    /// The plan (its own clock starts at 0).
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate<M>>,
    /// The knot at which the next plan took over (the last knot if none did).
    pub switch_knot: usize,
}

/// Receding-horizon DTMPC (thesis Fig. 4-3): plans with the obstacles sensed so far, flies
/// the plan knot by knot, and when the reference position at a knot senses a new obstacle
/// re-plans from that knot — its position, velocity, acceleration and bandwidth, and its
/// certified `Φ`, `Ω` as `Φ0`, `Ω0` (SPEC §7) — to the goal over the remaining time, on
/// the same grid step, each plan built like `first` (its model, box and input-gain bound) on
/// the scenario `sc` with the obstacles known by then. Stops at the goal or at the first
/// plan without a certificate. Any model; `first` may be the problem of `sc` itself.
pub fn receding_horizon<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    first: &CollisionProblem<Mo, M, P>,
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<Vec<Segment<M>>, Error> {
    let (model, theta, delta_b) = (&first.model, first.unc.theta, first.unc.input_gain);
    let range = sc
        .receding_horizon
        .ok_or(Error::MissingTable("[collision.receding_horizon]"))?
        .sensing_range;
    let sensed = |j: usize, r: &[f64]| sc.obstacles[j].surface_distance(r) <= range;
    let mut known: Vec<usize> = (0..sc.obstacles.len())
        .filter(|&j| sensed(j, &sc.r0))
        .collect();
    let mut s = sc.clone();
    s.receding_horizon = None;
    let mut start: Option<(V<M>, V<M>)> = None;
    let (mut t_start, mut segments) = (0.0, Vec::new());
    loop {
        s.obstacles = known.iter().map(|&j| sc.obstacles[j].clone()).collect();
        let mut problem =
            CollisionProblem::with_model(model.clone(), theta, &s)?.with_input_gain(delta_b)?;
        if let Some((a, acc)) = start {
            problem.continue_from(a, acc);
        }
        let (plan, iterate) = problem.solve(settings);
        let n1 = plan.t.len();
        let ok = plan.status.is_usable() && plan.certificate.certified;
        let newly = |k: usize, it: &Iterate<M>| -> Vec<usize> {
            (0..sc.obstacles.len())
                .filter(|j| !known.contains(j) && sensed(*j, it.r[k].as_slice()))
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
        s = continued(&s, &it, &seg.plan, k);
        start = Some((it.alpha[k], it.a[k]));
        t_start += seg.plan.t[k];
        segments.push(seg);
    }
}

/// The flown reference of a receding-horizon run as one plan on the mission clock: each
/// segment up to its switch knot. Certified when every segment was; margins are the least
/// over segments; iterations, solve time and cost are summed over the plans.
pub fn stitch<const M: usize>(segments: &[Segment<M>]) -> Option<Plan> {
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
