//! The constraint families of the convex subproblem (thesis Problem 6, SPEC §3–§5), one
//! module each, named after what they state. Each adds its rows to a [`Subproblem`] from a
//! [`Rows`] (the problem, its [`Layout`], the iterate it is linearised about and that
//! iterate's re-propagated tube); the families with slacks also give their **true**
//! violation at a knot, stated exactly as their rows state it at the linearisation point,
//! so that the SCP's merit and the convex model agree there
//! ([`super::descent`]).
//!
//! | family | rows | thesis / SPEC |
//! |---|---|---|
//! | [`cost`] | `Σ Δt (Q‖e‖² + R‖α − α_lo‖²) + R_f‖α_N − α_lo‖²` (the horizon, when it is free) | Problem 6, 9 |
//! | [`dynamics`] | the spline's knot rows, boundary states | (4.1) |
//! | [`tube`] | forcing `w`, sound steps of `Φ` and `Ω`, `Φ0`, `Ω0` | (3.22), (3.24), (3.25), SPEC §3 |
//! | [`bandwidth`] | `α ∈ [α_lo, α_hi]`, `|α̇| ≤ v_max` | (3.38) |
//! | [`speed`] | `|ṙ*| + Φ + λΩ ≤ ṙ_max`, between knots too | Corollary 2 |
//! | [`actuator`] | `‖e‖ + ū_fb ≤ u_max` | SPEC §4, §9.5 |
//! | [`obstacles`] | `n̂ᵀH(r − p_c) ≥ r_o + ‖HΩ‖` + the chord clearance | Corollary 1 |
//! | [`trust_region`] | the step's box about the iterate | SCvx |
//!
//! [`Subproblem`]: crate::subproblem::Subproblem
//! [`Layout`]: super::layout::Layout

pub(super) mod actuator;
pub(super) mod bandwidth;
pub(super) mod cost;
pub(super) mod dynamics;
pub(super) mod obstacles;
pub(super) mod speed;
pub(super) mod trust_region;
pub(super) mod tube;

use super::iterate::Iterate;
use super::layout::Layout;
use super::{CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::subproblem::Linear;

/// What every family reads: the problem, the columns, the iterate the rows are linearised
/// about, its re-propagated tube (plan grid) and forcing, and the trust-region radius.
pub(super) struct Rows<'a, Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> {
    pub(super) p: &'a CollisionProblem<Mo, M, P>,
    pub(super) lay: &'a Layout,
    pub(super) it: &'a Iterate<M>,
    pub(super) phi: &'a [V<M>],
    pub(super) omega: &'a [V<M>],
    /// The forcing `w` at every knot (the tube rows of both intervals meeting at a knot
    /// use it).
    pub(super) forcing: Vec<V<M>>,
    pub(super) rho: f64,
}

impl<'a, Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'a, Mo, M, P> {
    pub(super) fn new(
        p: &'a CollisionProblem<Mo, M, P>,
        lay: &'a Layout,
        it: &'a Iterate<M>,
        (phi, omega): (&'a [V<M>], &'a [V<M>]),
        rho: f64,
    ) -> Self {
        let forcing = (0..it.r.len())
            .map(|k| p.forcing(&it.r[k], &it.v[k], &it.a[k]))
            .collect();
        Self {
            p,
            lay,
            it,
            phi,
            omega,
            forcing,
            rho,
        }
    }

    /// The number of knots `N + 1`.
    pub(super) fn knots(&self) -> usize {
        self.it.r.len()
    }

    /// A row `Σ c_j x_j ≤ b` (or `= b`) of interval `k` whose data depend on the knot
    /// spacing: with a free horizon it gains `∂/∂Δt` at the iterate, `g (T − Δt̄)`, so
    /// `(T, g)` and `b += g Δt̄`.
    pub(super) fn with_time(&self, k: usize, mut form: Linear, rhs: f64, g: f64) -> (Linear, f64) {
        match self.lay.time(k) {
            Some(t) => {
                form.push((t, g));
                (form, rhs + g * self.it.dt)
            }
            None => (form, rhs),
        }
    }
}

/// The knots whose tube is paired with knot `k`'s velocity: the certificate pairs every
/// velocity of an interval with the interval's largest `Φ`, `Ω`, and knot `k` belongs to
/// the intervals on either side.
pub(super) fn neighbours(k: usize, knots: usize) -> impl Iterator<Item = usize> {
    [k.checked_sub(1), Some(k), Some(k + 1)]
        .into_iter()
        .flatten()
        .filter(move |&l| l < knots)
}
