//! The bandwidth (thesis (3.38)): `α ∈ [α_lo, α_hi]` (intersected with the trust region,
//! [`super::trust_region`]), `|α_{k+1} − α_k| ≤ v_max Δt`; a fixed bandwidth
//! (`alpha_fixed`, thesis Fig. 4-4) or the first knot of a plan that continues another
//! is an equality.

use super::{trust_region, Rows};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Subproblem;

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The range (or the fixed value) at every knot, then the rate over every interval.
    pub(in crate::problems::collision) fn bandwidth(&self, sp: &mut Subproblem) {
        let c = self;
        let (p, it, lay) = (c.p, c.it, c.lay);
        let sc = &p.sc;
        for k in 0..c.knots() {
            for i in 0..M {
                let col = lay.alpha(k, i);
                match (sc.alpha_fixed, p.start.filter(|_| k == 0)) {
                    (Some(a), _) => sp.equal(vec![(col, 1.0)], a),
                    (None, Some((a0, _))) => sp.equal(vec![(col, 1.0)], a0[i]),
                    (None, None) => {
                        let (_, _, ra) = trust_region::radii(it.alpha[k][i], sc.alpha_hi, c.rho);
                        sp.bounds(
                            col,
                            sc.alpha_lo.max(it.alpha[k][i] - ra),
                            sc.alpha_hi.min(it.alpha[k][i] + ra),
                        );
                    }
                }
            }
        }
        if sc.alpha_fixed.is_some() {
            return;
        }
        let dv = sc.alpha_rate_max * it.dt;
        for k in 0..c.knots() - 1 {
            for i in 0..M {
                for sign in [1.0, -1.0] {
                    let (form, rhs) = c.with_time(
                        k,
                        vec![(lay.alpha(k + 1, i), sign), (lay.alpha(k, i), -sign)],
                        dv,
                        -sc.alpha_rate_max,
                    );
                    sp.at_most(form, rhs);
                }
            }
        }
    }
}
