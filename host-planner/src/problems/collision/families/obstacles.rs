//! Obstacle avoidance with the tube (thesis Corollary 1, SPEC §4):
//! `‖H(r* − p_c)‖ ≥ r_o + ‖HΩ‖`. Linearising the convex left side about the iterate gives
//! an inner (conservative) row, a second-order cone:
//!
//! ```text
//! n̂_kᵀ H (r_k − p_c) − r_o − (tightening)_k − s(L_k, ρ_k) + σ_k,o ≥ ‖H Ω_k‖,
//! ```
//!
//! `n̂_k` the unit normal at the iterate (`n̂ᵀd ≤ ‖d‖` for any unit `n̂`, so a knot on the
//! obstacle's axis gets a valid row along the first axis of `H`), and `s` the chord
//! clearance ([`chord_clearance`]): what keeps the chord between two knots outside the
//! tube's circle too. Every obstacle at every knot, far ones too (they cannot bind): the
//! pattern stays fixed and the solver is reused.

use super::Rows;
use crate::problems::collision::{iterate::Iterate, CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::scenario;
use crate::subproblem::{Linear, Subproblem};

/// An obstacle in the plan's `M` position outputs: `‖H(r − c)‖ ≥ radius`, `H = diag(shape)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(in crate::problems::collision) struct Obstacle<const M: usize> {
    pub(in crate::problems::collision) center: V<M>,
    pub(in crate::problems::collision) shape: V<M>,
    pub(in crate::problems::collision) radius: f64,
}

impl<const M: usize> Obstacle<M> {
    /// The scenario's obstacle (validated: `M` entries).
    pub(in crate::problems::collision) fn of(o: &scenario::Obstacle) -> Self {
        let shape = o.shape();
        Self {
            center: V::from_fn(|i, _| o.center[i]),
            shape: V::from_fn(|i, _| shape[i]),
            radius: o.radius,
        }
    }

    /// `‖H(p − c)‖ − r_o`.
    pub(in crate::problems::collision) fn surface_distance(&self, p: &V<M>) -> f64 {
        self.shape.component_mul(&(p - self.center)).norm() - self.radius
    }

    /// Whether the obstacle extends along all but at most one axis (an interval on a line, a
    /// slab): a chord with both ends outside on the same side stays outside, no clearance.
    fn is_flat(&self) -> bool {
        self.shape.iter().filter(|h| **h != 0.0).count() <= 1
    }

    /// The chord clearance near this obstacle at knot `k` of `it` with tube `Ω_k`: the row
    /// keeps the tube's circle clear, `‖H(r − p_c)‖ ≥ ρ = r_o + ‖HΩ_k‖` (plus any tightening);
    /// a chord of length `L` between two knots stays outside that circle when both knots are
    /// at least [`chord_clearance`]`(ρ, L)` further out. `L = ‖Hṙ_k‖Δt` and `Ω_k` are the
    /// iterate's (the spline is not its chord and `Ω` varies between knots: the certificate
    /// checks every control-rate point against the interval's largest `Ω`, and the local
    /// tightening covers what remains).
    pub(in crate::problems::collision) fn chord_sag(
        &self,
        it: &Iterate<M>,
        k: usize,
        omega_k: &V<M>,
    ) -> f64 {
        if self.is_flat() {
            return 0.0;
        }
        let rho = self.radius + self.shape.component_mul(omega_k).norm();
        chord_clearance(rho, self.shape.component_mul(&it.v[k]).norm() * it.dt)
    }
}

/// How far outside a circle of radius `rho` both ends of a chord of length `chord` must lie
/// for the whole chord to stay outside it: `s = √(ρ² + L²/4) − ρ` (`≈ L²/8ρ`). If the foot
/// of the perpendicular from the centre lies on the chord, at distance `d`, one end is
/// within `L/2` of it, so `(ρ + s)² ≤ d² + L²/4`, i.e. `d ≥ ρ`; otherwise the nearest point
/// is an end, at `ρ + s` or more. A chord with both ends at exactly `ρ + s`, symmetric
/// about a diameter, touches the circle: the bound is the least.
pub(in crate::problems::collision) fn chord_clearance(rho: f64, chord: f64) -> f64 {
    (rho * rho + chord * chord / 4.0).sqrt() - rho
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// One cone per obstacle and knot.
    pub(in crate::problems::collision) fn obstacles(&self, sp: &mut Subproblem) {
        let c = self;
        let (p, it, lay) = (c.p, c.it, c.lay);
        for k in 0..c.knots() {
            for (oi, o) in p.obstacles.iter().enumerate() {
                let d = o.shape.component_mul(&(it.r[k] - o.center));
                let nd = d.norm();
                let first = o.shape.iter().position(|h| *h != 0.0).unwrap_or(0);
                let nh = if nd < 1e-9 {
                    o.shape
                        .component_mul(&V::from_fn(|i, _| f64::from(u8::from(i == first))))
                } else {
                    o.shape.component_mul(&(d / nd))
                };
                let mut t_form: Linear = vec![(lay.obstacle_slack(k, oi), 1.0)];
                for j in 0..M {
                    t_form.push((lay.position(k, j), nh[j]));
                }
                let mut entries = vec![(
                    t_form,
                    -nh.dot(&o.center)
                        - o.radius
                        - p.tightening.clearance[k]
                        - o.chord_sag(it, k, &c.omega[k]),
                )];
                for j in 0..M {
                    if o.shape[j] != 0.0 {
                        entries.push((vec![(lay.omega(k, j), o.shape[j])], 0.0));
                    }
                }
                sp.second_order_cone(entries);
            }
        }
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// Knot `k`'s violation of its obstacle rows, summed over the obstacles (positive parts).
    pub(in crate::problems::collision) fn obstacle_violation(
        &self,
        it: &Iterate<M>,
        omega: &[V<M>],
        k: usize,
    ) -> f64 {
        let p = self;
        p.obstacles
            .iter()
            .map(|o| {
                (p.tightening.clearance[k]
                    + o.chord_sag(it, k, &omega[k])
                    + o.shape.component_mul(&omega[k]).norm()
                    - o.surface_distance(&it.r[k]))
                .max(0.0)
            })
            .sum()
    }
}
