//! The speed limit with the tube (thesis Corollary 2): `|ṙ*_i| + Φ_i + λΩ_i ≤ ṙ_max`, on
//! the plan grid as
//!
//! ```text
//! m_k,i + β_k,i + Φ_l,i + λΩ_l,i ≤ ṙ_max − (tightening)_k + σ_k,   l ∈ {k−1, k, k+1},
//! m_k,i ≥ |v_k,i|,   β_k,i ≥ |a_{j+1,i} − a_j,i| Δt/8,   j ∈ {k−1, k},
//! ```
//!
//! where `β` is the spline's velocity bump between knots (the velocity is quadratic on an
//! interval and exceeds its chord by at most `|Δa|Δt/8`; a variable, so the SCP can trade
//! smoothness for speed), and each knot's velocity is paired with the tube of its
//! neighbours (the certificate pairs every velocity of an interval with the interval's
//! largest `Φ`, `Ω`). `m ≥ |v|` is the speed magnitude the forcing and `ū_fb` use too:
//! every row it enters pushes it down, so `m = |v|` where any binds, and one row per
//! neighbour states the limit for both signs of `v`.

use super::{neighbours, Rows};
use crate::problems::collision::{iterate::Iterate, CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Subproblem;

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// `m ≥ |v|`, the bumps and the paired speed rows of every knot.
    pub(in crate::problems::collision) fn speed(&self, sp: &mut Subproblem) {
        let c = self;
        let (p, lay, n1, dt) = (c.p, c.lay, c.knots(), c.it.dt);
        for k in 0..n1 {
            let vmax = p.sc.speed_max - p.tightening.speed[k];
            for i in 0..M {
                let lam = p.gains.lambda()[i];
                for sign in [1.0, -1.0] {
                    sp.at_most(
                        vec![(lay.velocity(k, i), sign), (lay.speed(k, i), -1.0)],
                        0.0,
                    );
                }
                for j in [k.checked_sub(1), Some(k)].into_iter().flatten() {
                    if j + 1 < n1 {
                        for sign in [1.0, -1.0] {
                            sp.at_most(
                                vec![
                                    (lay.acceleration(j + 1, i), sign * dt / 8.0),
                                    (lay.acceleration(j, i), -sign * dt / 8.0),
                                    (lay.bump(k, i), -1.0),
                                ],
                                0.0,
                            );
                        }
                    }
                }
                for l in neighbours(k, n1) {
                    sp.at_most(
                        vec![
                            (lay.speed(k, i), 1.0),
                            (lay.bump(k, i), 1.0),
                            (lay.phi(l, i), 1.0),
                            (lay.omega(l, i), lam),
                            (lay.speed_slack(k), -1.0),
                        ],
                        vmax,
                    );
                }
            }
        }
    }
}

/// The velocity bump on axis `i` at knot `k`: the larger of the two intervals meeting there,
/// `|a_{j+1} − a_j|Δt/8`.
pub(in crate::problems::collision) fn bump<const M: usize>(
    it: &Iterate<M>,
    k: usize,
    i: usize,
) -> f64 {
    let n1 = it.a.len();
    [k.checked_sub(1), Some(k)]
        .into_iter()
        .flatten()
        .filter(|&j| j + 1 < n1)
        .map(|j| (it.a[j + 1][i] - it.a[j][i]).abs() * it.dt / 8.0)
        .fold(0.0, f64::max)
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// Knot `k`'s violation of its speed rows (the positive part of the worst), by an iterate
    /// with the (re-propagated) tube `phi`, `omega`.
    pub(in crate::problems::collision) fn speed_violation(
        &self,
        it: &Iterate<M>,
        (phi, omega): (&[V<M>], &[V<M>]),
        k: usize,
    ) -> f64 {
        let p = self;
        let vmax = p.sc.speed_max - p.tightening.speed[k];
        let mut worst: f64 = 0.0;
        for i in 0..M {
            let lam = p.gains.lambda()[i];
            let v = it.v[k][i].abs() + bump(it, k, i);
            for l in neighbours(k, it.r.len()) {
                worst = worst.max(v + phi[l][i] + lam * omega[l][i] - vmax);
            }
        }
        worst
    }
}
