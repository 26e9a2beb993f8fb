//! The cost (thesis Problem 6; Problem 9 with a free horizon): effort and bandwidth,
//!
//! ```text
//! J = Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f ‖α_N − α_lo‖²,
//! ```
//!
//! and with a free horizon `N T + ε J` ([`super::super::horizon`]: the horizon decides,
//! `ε` = [`EFFORT_REGULARISATION`] keeps the effort-free directions determined). The
//! convex model states it with the effort variables `e` (linearised drift) and the
//! iterate's spacing; [`model_merit`] is that value at a subproblem solution, plus the
//! penalised slacks.

use super::Rows;
use crate::problems::collision::layout::Layout;
use crate::problems::collision::{iterate::Iterate, CollisionProblem, PENALTY, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Subproblem;

/// Weight of the scenario's own cost (effort, bandwidth) beside the horizon in the free-time
/// phase: small, so the horizon decides, yet non-zero, so the effort-free directions are not
/// left to the solver.
pub(in crate::problems::collision) const EFFORT_REGULARISATION: f64 = 1e-2;

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The cost's rows: `½ x ᵀ P x + qᵀx` entries of the effort and the bandwidth at every knot
    /// (and the horizon's, when it is free: [`super::super::horizon::rows`]).
    pub(in crate::problems::collision) fn cost(&self, sp: &mut Subproblem) {
        let c = self;
        let sc = &c.p.sc;
        let weight = scenario_weight(c.p);
        let (n1, dt) = (c.knots(), c.it.dt);
        for k in 0..n1 {
            // R Δt at every knot, and the terminal R_f at the last.
            let wk = sc.weight_alpha * dt
                + if k + 1 == n1 {
                    sc.weight_alpha_final
                } else {
                    0.0
                };
            for i in 0..M {
                sp.add_square(c.lay.effort(k, i), 2.0 * weight * sc.weight_effort * dt);
                sp.add_square(c.lay.alpha(k, i), 2.0 * weight * wk);
                sp.add_linear(c.lay.alpha(k, i), -2.0 * weight * wk * sc.alpha_lo);
            }
        }
    }
}

/// The weight of the scenario's cost: 1, or [`EFFORT_REGULARISATION`] beside a free horizon.
fn scenario_weight<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    p: &CollisionProblem<Mo, M, P>,
) -> f64 {
    if p.free_time.is_some() {
        EFFORT_REGULARISATION
    } else {
        1.0
    }
}

/// `Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f‖α_N − α_lo‖²` at an iterate (the true effort).
pub(in crate::problems::collision) fn scenario_cost<
    Mo: TrajectoryModel<M, P>,
    const M: usize,
    const P: usize,
>(
    p: &CollisionProblem<Mo, M, P>,
    it: &Iterate<M>,
) -> f64 {
    let efforts: Vec<V<M>> = (0..it.r.len())
        .map(|k| p.effort(&it.a[k], &it.r[k], &it.v[k]))
        .collect();
    weighed(p, it.dt, &efforts, &it.alpha)
}

/// `J` of efforts and bandwidths on a grid of spacing `dt`.
fn weighed<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    p: &CollisionProblem<Mo, M, P>,
    dt: f64,
    efforts: &[V<M>],
    alpha: &[V<M>],
) -> f64 {
    let sc = &p.sc;
    let lo = V::<M>::repeat(sc.alpha_lo);
    let mut c = 0.0;
    for (e, a) in efforts.iter().zip(alpha) {
        c += dt * (sc.weight_effort * e.norm_squared() + sc.weight_alpha * (a - lo).norm_squared());
    }
    c + alpha
        .last()
        .map_or(0.0, |a| sc.weight_alpha_final * (a - lo).norm_squared())
}

/// The cost the SCP minimises at an iterate: the scenario's, or with a free horizon the
/// horizon plus [`EFFORT_REGULARISATION`] × the scenario's.
pub(in crate::problems::collision) fn cost<
    Mo: TrajectoryModel<M, P>,
    const M: usize,
    const P: usize,
>(
    p: &CollisionProblem<Mo, M, P>,
    it: &Iterate<M>,
) -> f64 {
    match p.free_time {
        Some(_) => it.t_final() + EFFORT_REGULARISATION * scenario_cost(p, it),
        None => scenario_cost(p, it),
    }
}

/// The convex model's merit at a subproblem solution `x` linearised about `lin`: the cost
/// with the effort variables `e`, the bandwidth clamped to its range (as
/// [`super::super::descent`] reads it) and the spacing of `lin` (with a free horizon, `N T`
/// plus the regularised scenario cost), plus [`PENALTY`] × the slacks.
pub(in crate::problems::collision) fn model_merit<
    Mo: TrajectoryModel<M, P>,
    const M: usize,
    const P: usize,
>(
    p: &CollisionProblem<Mo, M, P>,
    lay: &Layout,
    x: &[f64],
    lin: &Iterate<M>,
) -> f64 {
    let sc = &p.sc;
    let n1 = lin.r.len();
    let efforts: Vec<V<M>> = (0..n1)
        .map(|k| V::from_fn(|i, _| x[lay.effort(k, i)]))
        .collect();
    let alpha: Vec<V<M>> = (0..n1)
        .map(|k| V::from_fn(|i, _| x[lay.alpha(k, i)].clamp(sc.alpha_lo, sc.alpha_hi)))
        .collect();
    let j = weighed(p, lin.dt, &efforts, &alpha);
    let cost = match (p.free_time, lay.time(0)) {
        (Some(ft), Some(t)) => {
            (n1 - 1) as f64 * x[t].clamp(ft.dt_lo, ft.dt_hi) + EFFORT_REGULARISATION * j
        }
        _ => j,
    };
    cost + PENALTY * model_violation(lay, x, n1)
}

/// The sum of a subproblem solution's slacks: the violation the convex model keeps.
pub(in crate::problems::collision) fn model_violation(
    lay: &Layout,
    x: &[f64],
    knots: usize,
) -> f64 {
    (0..knots)
        .flat_map(|k| lay.slacks(k))
        .map(|j| x[j].max(0.0))
        .sum()
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// Every slack of every knot: non-negative, priced at [`PENALTY`] (SCvx's virtual
    /// constraint relaxation, L1-penalised).
    pub(in crate::problems::collision) fn slacks(&self, sp: &mut Subproblem) {
        let c = self;
        for k in 0..c.knots() {
            for j in c.lay.slacks(k) {
                sp.bounds(j, 0.0, f64::INFINITY);
                sp.add_linear(j, PENALTY);
            }
        }
    }
}
