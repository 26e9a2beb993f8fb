//! The actuator limit over the tube (SPEC §4, §9.5): the effort `e = a + c(x*)` (drag: the
//! net command `u + g`, [`crate::problems::trajectory_model::TrajectoryModel::effort_drift`])
//! and a sound bound `ū_fb = ‖b‖` of the feedback part of the command
//! ([`CollisionProblem::feedback_bound`], with `Δ_B`), on the plan grid as
//!
//! ```text
//! e_k = a_k + c(v̄_k) + J(v_k − v̄_k)                               (linearised drift)
//! b_k,i ≥ b_i(v_k, m_k, Φ_l, Ω_l, α_l) linearised,  l ∈ {k−1, k, k+1}
//! ‖e_k‖ ≤ s_e,  ‖b_k‖ ≤ s_b,  s_e + s_b ≤ u_max − (tightening)_k + σ_k.
//! ```
//!
//! The certificate pairs every point of an interval with that interval's largest `Φ`, `Ω`
//! and `α`; pairing each knot's velocity with the tube and bandwidth of its neighbours, as
//! the speed rows do, brings the plan grid close to that, and the local tightening covers
//! what remains.

use super::{neighbours, Rows};
use crate::problems::collision::{iterate::Iterate, CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::{Linear, Subproblem};

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The effort rows, the feedback rows, both norms and the limit, at every knot.
    pub(in crate::problems::collision) fn actuator(&self, sp: &mut Subproblem) {
        let c = self;
        let (p, it, lay, n1) = (c.p, c.it, c.lay, c.knots());
        for k in 0..n1 {
            let (jac, offset) =
                p.model
                    .effort_drift_linearisation(&p.unc.theta, &it.r[k], &it.v[k]);
            for i in 0..M {
                let mut form: Linear =
                    vec![(lay.effort(k, i), 1.0), (lay.acceleration(k, i), -1.0)];
                for j in 0..M {
                    form.push((lay.velocity(k, j), -jac[(i, j)]));
                }
                sp.equal(form, offset[i]);
            }
            for l in neighbours(k, n1) {
                let (t0, grad) = p.feedback_linearisation(
                    &it.r[k],
                    &it.v[k],
                    &c.phi[l],
                    &c.omega[l],
                    &it.alpha[l],
                );
                let (v, m) = (it.v[k], it.v[k].abs());
                let xbar = |j: usize| {
                    let (block, axis) = (j / M, j % M);
                    match block {
                        0 => v[axis],
                        1 => m[axis],
                        2 => c.phi[l][axis],
                        3 => c.omega[l][axis],
                        _ => it.alpha[l][axis],
                    }
                };
                let col = |j: usize| {
                    let (block, axis) = (j / M, j % M);
                    match block {
                        0 => lay.velocity(k, axis),
                        1 => lay.speed(k, axis),
                        2 => lay.phi(l, axis),
                        3 => lay.omega(l, axis),
                        _ => lay.alpha(l, axis),
                    }
                };
                for i in 0..M {
                    let mut form: Linear = vec![(lay.feedback(k, i), -1.0)];
                    let mut rhs = -t0[i];
                    // Every coefficient that can be non-zero, zeros included: the pattern must
                    // not depend on the iterate (the solver is reused across iterations).
                    for j in (0..5 * M).filter(|&j| p.feedback_dependence(i, j)) {
                        form.push((col(j), grad[(i, j)]));
                        rhs += grad[(i, j)] * xbar(j);
                    }
                    sp.at_most(form, rhs);
                }
            }
            let mut norm = |first: usize, of: &dyn Fn(usize) -> usize| {
                let mut entries = vec![(vec![(first, 1.0)], 0.0)];
                entries.extend((0..M).map(|i| (vec![(of(i), 1.0)], 0.0)));
                sp.second_order_cone(entries);
            };
            norm(lay.effort_norm(k), &|i| lay.effort(k, i));
            norm(lay.feedback_norm(k), &|i| lay.feedback(k, i));
            sp.at_most(
                vec![
                    (lay.effort_norm(k), 1.0),
                    (lay.feedback_norm(k), 1.0),
                    (lay.actuator_slack(k), -1.0),
                ],
                p.sc.u_max - p.tightening.actuator[k],
            );
        }
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// `ū_fb` at knot `k` as the rows bound it: per axis the largest feedback term of the knot's
    /// velocity paired with the tube and bandwidth of the knot and of each neighbour, then the
    /// norm.
    pub(in crate::problems::collision) fn paired_feedback(
        &self,
        it: &Iterate<M>,
        (phi, omega): (&[V<M>], &[V<M>]),
        k: usize,
    ) -> f64 {
        let p = self;
        let v = &it.v[k];
        neighbours(k, phi.len())
            .map(|l| p.feedback_terms(&it.r[k], v, &v.abs(), &phi[l], &omega[l], &it.alpha[l]))
            .fold(V::<M>::zeros(), |a, b| a.sup(&b))
            .norm()
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// Knot `k`'s violation of its actuator row (positive part).
    pub(in crate::problems::collision) fn actuator_violation(
        &self,
        it: &Iterate<M>,
        tube: (&[V<M>], &[V<M>]),
        k: usize,
    ) -> f64 {
        let p = self;
        let e = p.effort(&it.a[k], &it.r[k], &it.v[k]).norm();
        (e + p.paired_feedback(it, tube, k) - (p.sc.u_max - p.tightening.actuator[k])).max(0.0)
    }
}
