//! The trust region (SCvx): the box about the iterate a step may move in, `±2ρ` m on
//! positions, `±ρ` m/s on velocities and `±ρα/α_hi` on a free bandwidth `α` (`Φ ∝ 1/α` near
//! `α_lo`, so the radius is relative to `α`; the bandwidth rows of [`super::bandwidth`]
//! intersect it with `[α_lo, α_hi]`), and with a free horizon `±15 % · ρ/3` of the knot
//! spacing ([`super::super::horizon`]).

use super::Rows;
use crate::problems::collision::{iterate::Iterate, CollisionProblem};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Subproblem;

/// `(position, velocity, bandwidth)` radii at bandwidth `alpha` and radius `rho`.
pub(in crate::problems::collision) fn radii(
    alpha: f64,
    alpha_hi: f64,
    rho: f64,
) -> (f64, f64, f64) {
    (2.0 * rho, rho, rho * alpha / alpha_hi)
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The position and velocity boxes of every knot.
    pub(in crate::problems::collision) fn trust_region(&self, sp: &mut Subproblem) {
        let c = self;
        let it = c.it;
        for k in 0..c.knots() {
            for i in 0..M {
                let (rr, rv, _) = radii(it.alpha[k][i], c.p.sc.alpha_hi, c.rho);
                sp.bounds(c.lay.position(k, i), it.r[k][i] - rr, it.r[k][i] + rr);
                sp.bounds(c.lay.velocity(k, i), it.v[k][i] - rv, it.v[k][i] + rv);
            }
        }
    }
}

/// How much of the trust region a step from `from` to `to` used: the largest change over
/// knots and axes relative to its radius (`α` only where free, the knot spacing only when
/// the horizon is free).
pub(in crate::problems::collision) fn fraction<
    Mo: TrajectoryModel<M, P>,
    const M: usize,
    const P: usize,
>(
    p: &CollisionProblem<Mo, M, P>,
    from: &Iterate<M>,
    to: &Iterate<M>,
    rho: f64,
) -> f64 {
    let mut used: f64 = 0.0;
    for k in 0..from.r.len() {
        for i in 0..M {
            let (rr, rv, ra) = radii(from.alpha[k][i], p.sc.alpha_hi, rho);
            used = used
                .max((to.r[k][i] - from.r[k][i]).abs() / rr)
                .max((to.v[k][i] - from.v[k][i]).abs() / rv);
            if p.bandwidth_is_free(k) {
                used = used.max((to.alpha[k][i] - from.alpha[k][i]).abs() / ra);
            }
        }
    }
    if p.free_time.is_some() {
        used = used.max(
            (to.dt - from.dt).abs()
                / crate::problems::collision::horizon::time_radius(from.dt, rho),
        );
    }
    used
}
