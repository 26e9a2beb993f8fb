//! The nominal dynamics between knots (thesis (4.1) as a double integrator with the
//! acceleration linear between knots, so the reference is a C² cubic spline) and the
//! boundary states:
//!
//! ```text
//! r_{k+1} = r_k + Δt v_k + Δt²(2a_k + a_{k+1})/6,   v_{k+1} = v_k + Δt (a_k + a_{k+1})/2,
//! r_0, v_0, r_N, v_N given (and a_0, for a plan that continues another).
//! ```
//!
//! With a free horizon `Δt` is the variable `T`, and the rows are linearised in it about
//! the iterate ([`Rows::with_time`]).

use super::Rows;
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Subproblem;

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The knot rows of every interval, then the boundary states.
    pub(in crate::problems::collision) fn dynamics(&self, sp: &mut Subproblem) {
        let c = self;
        let (it, lay, dt) = (c.it, c.lay, c.it.dt);
        for k in 0..c.knots() - 1 {
            for i in 0..M {
                let (ak, ak1) = (it.a[k][i], it.a[k + 1][i]);
                let (form, rhs) = c.with_time(
                    k,
                    vec![
                        (lay.position(k + 1, i), 1.0),
                        (lay.position(k, i), -1.0),
                        (lay.velocity(k, i), -dt),
                        (lay.acceleration(k, i), -dt * dt / 3.0),
                        (lay.acceleration(k + 1, i), -dt * dt / 6.0),
                    ],
                    0.0,
                    -(it.v[k][i] + dt * (2.0 * ak + ak1) / 3.0),
                );
                sp.equal(form, rhs);
                let (form, rhs) = c.with_time(
                    k,
                    vec![
                        (lay.velocity(k + 1, i), 1.0),
                        (lay.velocity(k, i), -1.0),
                        (lay.acceleration(k, i), -dt / 2.0),
                        (lay.acceleration(k + 1, i), -dt / 2.0),
                    ],
                    0.0,
                    -(ak + ak1) / 2.0,
                );
                sp.equal(form, rhs);
            }
        }
        let p = c.p;
        let last = c.knots() - 1;
        for i in 0..M {
            sp.equal(vec![(lay.position(0, i), 1.0)], p.r0[i]);
            if let Some((_, a0)) = p.start {
                sp.equal(vec![(lay.acceleration(0, i), 1.0)], a0[i]);
            }
            sp.equal(vec![(lay.velocity(0, i), 1.0)], p.v0[i]);
            sp.equal(vec![(lay.position(last, i), 1.0)], p.rf[i]);
            sp.equal(vec![(lay.velocity(last, i), 1.0)], p.vf[i]);
        }
    }
}
