//! The certificate of a collision plan (SPEC §3, §4): the tube propagated **soundly** on
//! the fine grid ([`crate::certify::certify_tube`]) along the spline through the knots,
//! then every constraint, untightened, at every fine point against the worst `Φ`, `Ω` and
//! `α` of its knot interval; and the local tightening a failed certificate leaves behind.

use super::families::obstacles::Obstacle;
use super::iterate::Iterate;
use super::{CollisionProblem, V};
use crate::certify::{certify_tube, CertifiedTube};
use crate::problems::trajectory_model::TrajectoryModel;

/// Worst margins of the certified plan (negative = violated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    /// `min ‖H(r* − p_c)‖ − r_o − ‖HΩ‖` (`+∞` without obstacles).
    pub obstacle: f64,
    /// `min ṙ_max − |ṙ*_i| − (Φ_i + λΩ_i)`.
    pub velocity: f64,
    /// `min u_max − ‖u* + g‖ − ū_fb`.
    pub actuator: f64,
    /// `min` distance of `α` to its range (at every knot, the last included) and of `|α̇|`
    /// to `v_max` (on every interval).
    pub bandwidth: f64,
}

impl Margins {
    pub(super) fn unbounded() -> Self {
        Self {
            obstacle: f64::INFINITY,
            velocity: f64::INFINITY,
            actuator: f64::INFINITY,
            bandwidth: f64::INFINITY,
        }
    }

    /// The componentwise least of two.
    pub(super) fn min(self, o: Self) -> Self {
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
pub struct Certified<const M: usize> {
    /// The worst margins over the plan.
    pub margins: Margins,
    /// The worst margins over each knot interval `[t_k, t_{k+1}]`.
    pub intervals: Vec<Margins>,
    /// The sound tube on the fine grid.
    pub tube: CertifiedTube<M>,
    /// Fine-grid points checked.
    pub points: usize,
}

/// Local tightening after failed certifications: per knot, what the plan-grid rows of that
/// knot subtract from their limits. A certificate that fails on the interval
/// `[t_k, t_{k+1}]` tightens knots `k` and `k + 1` only, by 1.5× that interval's excess (a
/// knot between two failed intervals by the larger excess).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tightening {
    /// Added to every obstacle radius (m).
    pub clearance: Vec<f64>,
    /// Subtracted from `ṙ_max` (m/s).
    pub speed: Vec<f64>,
    /// Subtracted from `u_max` (m/s²).
    pub actuator: Vec<f64>,
}

impl Tightening {
    pub(super) fn zero(n1: usize) -> Self {
        Self {
            clearance: vec![0.0; n1],
            speed: vec![0.0; n1],
            actuator: vec![0.0; n1],
        }
    }

    /// Tightens the knots of every interval whose certificate failed, by 1.5× its excess
    /// plus 1 mm (or 1 mm/s, 1 mm/s²). Returns whether anything was tightened.
    pub(super) fn tighten(&mut self, intervals: &[Margins]) -> bool {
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

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// Certifies an iterate on the fine grid: sound tube, then every constraint (untightened)
    /// at every fine point against the worst `Φ`, `Ω` and `α` of its knot interval, and the
    /// bandwidth's range at every knot (the last included) and rate on every interval.
    /// `None` when the knots are not one spline (a dynamics defect) or the tube cannot be
    /// propagated.
    pub fn certify(&self, it: &Iterate<M>) -> Option<Certified<M>> {
        let sc = &self.sc;
        // Inconsistent knots are not one spline (it would jump at the knots): no certificate.
        let scale = 1.0 + it.r.iter().map(|r| r.abs().max()).fold(0.0, f64::max);
        if it.dynamics_defect() > 1e-9 * scale {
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
            self.phi0,
            self.omega0,
            sc.certify_dt,
        )?;
        let lam = self.gains.lambda();
        let in_range = |a: &V<M>| {
            a.iter()
                .map(|x| (x - sc.alpha_lo).min(sc.alpha_hi - x))
                .fold(f64::INFINITY, f64::min)
        };
        let mut intervals = Vec::with_capacity(t.len() - 1);
        let mut points = 0;
        for k in 0..t.len() - 1 {
            let mut m = Margins::unbounded();
            let (pm, om) = (tube.phi_max[k], tube.omega_max[k]);
            let amax = it.alpha[k].zip_map(&it.alpha[k + 1], f64::max);
            let steps = (dt / sc.certify_dt).ceil() as usize;
            for j in 0..=steps {
                let r = crate::trajectory::Trajectory::sample(
                    &spline,
                    t[k] + dt * j as f64 / steps as f64,
                );
                points += 1;
                m.obstacle = m.obstacle.min(obstacle_margin(&self.obstacles, &r.y, &om));
                let ev = pm + lam.component_mul(&om);
                for i in 0..M {
                    m.velocity = m.velocity.min(sc.speed_max - r.ydot[i].abs() - ev[i]);
                }
                m.actuator = m.actuator.min(
                    sc.u_max
                        - self.effort(&r.yddot, &r.y, &r.ydot).norm()
                        - self.feedback_bound(&r.y, &r.ydot, &pm, &om, &amax),
                );
            }
            let rate = (it.alpha[k + 1] - it.alpha[k]).abs().max() / dt;
            m.bandwidth = (sc.alpha_rate_max * (1.0 + 1e-9) - rate)
                .min(in_range(&it.alpha[k]))
                .min(in_range(&it.alpha[k + 1]));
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
}

/// `min_o ‖H(r − p_c)‖ − r_o − ‖HΩ‖` (`+∞` without obstacles).
fn obstacle_margin<const M: usize>(obstacles: &[Obstacle<M>], r: &V<M>, omega: &V<M>) -> f64 {
    obstacles
        .iter()
        .map(|o| o.surface_distance(r) - o.shape.component_mul(omega).norm())
        .fold(f64::INFINITY, f64::min)
}
