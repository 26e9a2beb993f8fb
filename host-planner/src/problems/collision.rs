//! Collision-avoidance DTMPC for the drag double integrator (thesis Problem 6, SPEC §4–§5).
//!
//! Decision on `N + 1` knots, per axis: nominal position `r`, velocity `v`, acceleration
//! `a` (linear between knots, so the reference is a C² cubic spline and its jerk is known),
//! net command `e = u + g = a + Ĉ‖v‖v`, bandwidth `α`, and the tube `Φ`, `Ω`.
//!
//! ```text
//! min  Σ_k Δt (Q‖e_k‖² + R‖α_k − α_lo‖²) + R_f ‖α_N − α_lo‖²
//! s.t. r_{k+1} = r_k + Δt v_k + Δt²(2a_k + a_{k+1})/6,   v_{k+1} = v_k + Δt (a_k + a_{k+1})/2
//!      Φ_{k+1} ≥ f(Φ_k, α_j, w_l),  j, l ∈ {k, k+1}       (sound step, SPEC §3)
//!      w = θ̃ ‖v‖|v_i| + D + η  (state-dependent)  or  θ̃ √3 ṙ_max² + D + η  (constant)
//!      Ω_{k+1} ≥ e^{−λΔt} Ω_k + (1 − e^{−λΔt})/λ · Φ_j
//!      n̂_kᵀ H (r_k − p_c) − r_o ≥ ‖H Ω_k‖                  (Corollary 1, linearised: SOC)
//!      |v_k,i| ≤ ṙ_max − (Φ_k,i + λ Ω_k,i)                  (Corollary 2)
//!      ‖e_k‖ ≤ u_max − ū_fb,k                              (SPEC §4, §9.5; ū_fb sound)
//!      α ∈ [α_lo, α_hi], |α_{k+1} − α_k| ≤ v_max Δt, boundary states fixed
//! ```
//!
//! The drag term in `e`, the forcing `w`, the products `αΦ` (inside `f`) and the obstacle
//! normals are linearised about the last iterate; `ū_fb` is evaluated at it. `|v_i|` in `w`
//! and in `ū_fb` is a variable `m_i ≥ |v_i|` (both grow with it, so `m = |v|` at the optimum):
//! the kink at `v_i = 0` — the vertical axis, the turns of a slalom — is modelled exactly,
//! where a linearisation there let the SCP chatter on tiny steps. `w` is a variable too, so
//! the tube rows stay short. The SCP (SCvx, [`crate::scp`]) stops when the model promises
//! less than `cost_tol` of the merit, or — looking ahead — when a step inside the trust
//! region left the true merit within that of what the model predicted (the next model, exact
//! there, would promise no more). The result is certified on the fine grid against every
//! tightened constraint ([`CollisionProblem::certify`]).

// Knot arrays (r, v, a, α, Φ, Ω) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use crate::certify::certify_tube;
use crate::plan::{Certificate, OutputPlan, Plan, PlanModel, PlanStatus};
use crate::scenario::{CollisionScenario, Obstacle, UncertaintyKind};
use crate::scp::{exponential_step, ScpSettings};
use crate::subproblem::{Linear, SolveFailure, SolverCache, Subproblem};
use crate::trajectory::{CubicSpline, Trajectory};
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{ParamBox, Uncertainty};
use firmware_core::models::Drag3d;
use nalgebra::{Vector1, Vector3};

type V3 = Vector3<f64>;

/// Variables per knot before the obstacle slacks: Φ, Ω, α, w, m, v, r, a, e, b (3 each; w the
/// linearised forcing, m ≥ |v| componentwise), then s_e, s_b, and the slacks σ_v (velocity),
/// σ_u (actuator); then one σ per obstacle.
const KNOT_BASE: usize = 34;

/// Offsets in a knot's block: boundary layer, tube, bandwidth, forcing `w`, speed magnitudes
/// `m ≥ |v|`, velocity, position, acceleration, net command, feedback terms, `s_e ≥ ‖e‖`,
/// `s_b ≥ ‖b‖`, and the first slack (σ_v, then σ_u, then the obstacles' σ). The order only
/// matters to the fill of Clarabel's KKT factorisation (its AMD ordering breaks ties by it):
/// this one measured 1.2 ms per interior-point iteration, the order r, v, m, w, a, e, α, Φ, Ω,
/// b 1.5 ms.
const PHI: usize = 0;
const OMEGA: usize = 3;
const ALPHA: usize = 6;
const FORCING: usize = 9;
const SPEED: usize = 12;
const V: usize = 15;
const R: usize = 18;
const A: usize = 21;
const E: usize = 24;
const B: usize = 27;
const S_E: usize = 30;
const S_B: usize = 31;
const SLACKS: usize = 32;

/// Penalty weight on constraint slacks and on re-propagated violations (the merit).
const PENALTY: f64 = 100.0;

/// Smoothing of `‖v‖` in the linearised forcing (m/s): `‖v‖ ≤ √(‖v‖² + ε²)`, so that its
/// gradient exists at rest. (`|v_i|` needs none: it enters through `m_i ≥ |v_i|`, exactly.)
const NORM_SMOOTHING: f64 = 1e-3;

/// A nominal trajectory with its bandwidth on the knots.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate {
    /// Positions.
    pub r: Vec<V3>,
    /// Velocities.
    pub v: Vec<V3>,
    /// Accelerations.
    pub a: Vec<V3>,
    /// Bandwidths.
    pub alpha: Vec<V3>,
}

impl Iterate {
    /// `self + τ (other − self)`: on the segment between two iterates. The dynamics and
    /// boundary rows of the subproblem are linear, so a point between two of their
    /// solutions satisfies them too.
    fn towards(&self, other: &Iterate, tau: f64) -> Iterate {
        let mix = |a: &[V3], b: &[V3]| -> Vec<V3> {
            a.iter().zip(b).map(|(x, y)| x + (y - x) * tau).collect()
        };
        Iterate {
            r: mix(&self.r, &other.r),
            v: mix(&self.v, &other.v),
            a: mix(&self.a, &other.a),
            alpha: mix(&self.alpha, &other.alpha),
        }
    }
}

/// The problem built from a validated scenario.
pub struct CollisionProblem {
    sc: CollisionScenario,
    t: Vec<f64>,
    dt: f64,
    unc: Uncertainty<f64, 3, 1>,
    gains: SlidingGains<f64, 3>,
    model: Drag3d<f64>,
    c_hat: f64,
    c_tilde: f64,
    /// Extra clearance added to every obstacle radius after a failed certification.
    clearance: f64,
    /// Reductions of `ṙ_max` and `u_max` after failed certifications.
    speed_margin: f64,
    actuator_margin: f64,
    /// Bandwidth and acceleration fixed at the first knot (a re-plan continues the last plan).
    start: Option<(V3, V3)>,
}

/// Worst margins of the certified plan (negative = violated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    /// `min ‖H(r* − p_c)‖ − r_o − ‖HΩ‖` (`+∞` without obstacles).
    pub obstacle: f64,
    /// `min ṙ_max − |ṙ*_i| − (Φ_i + λΩ_i)`.
    pub velocity: f64,
    /// `min u_max − ‖u* + g‖ − ū_fb`.
    pub actuator: f64,
    /// `min` distance of `α` to its range and of `|α̇|` to `v_max`.
    pub bandwidth: f64,
}

/// Bandwidth and speed near obstacles versus in open space along a plan (thesis Figs. 4-1,
/// 4-4): knots whose distance to the nearest obstacle surface is below `within` are near.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Distance from the obstacle surfaces that counts as near (m).
    pub within: f64,
    /// Knots near obstacles / in open space.
    pub knots_near: usize,
    /// Knots in open space.
    pub knots_open: usize,
    /// Mean planar bandwidth `(α_x + α_y)/2` near obstacles.
    pub mean_alpha_near: f64,
    /// Mean planar bandwidth in open space.
    pub mean_alpha_open: f64,
    /// Mean speed `‖ṙ*‖` near obstacles.
    pub mean_speed_near: f64,
    /// Mean speed in open space.
    pub mean_speed_open: f64,
}

impl CollisionProblem {
    /// [`Proximity`] statistics of an iterate (NaN where a class has no knot).
    pub fn proximity(&self, it: &Iterate, within: f64) -> Proximity {
        let (mut near, mut open) = ((0usize, 0.0, 0.0), (0usize, 0.0, 0.0));
        for k in 0..it.r.len() {
            let d = self
                .sc
                .obstacles
                .iter()
                .map(|o| o.surface_distance(it.r[k].into()))
                .fold(f64::INFINITY, f64::min);
            let class = if d < within { &mut near } else { &mut open };
            class.0 += 1;
            class.1 += 0.5 * (it.alpha[k].x + it.alpha[k].y);
            class.2 += it.v[k].norm();
        }
        Proximity {
            within,
            knots_near: near.0,
            knots_open: open.0,
            mean_alpha_near: near.1 / near.0 as f64,
            mean_alpha_open: open.1 / open.0 as f64,
            mean_speed_near: near.2 / near.0 as f64,
            mean_speed_open: open.2 / open.0 as f64,
        }
    }

    /// Builds the problem.
    pub fn new(sc: &CollisionScenario) -> Result<Self, String> {
        let theta = ParamBox::new(Vector1::new(sc.cd_lo), Vector1::new(sc.cd_hi))
            .map_err(|e| e.to_string())?;
        let unc =
            Uncertainty::new(theta, V3::repeat(sc.disturbance_bound)).map_err(|e| e.to_string())?;
        let gains = SlidingGains::new(V3::repeat(sc.lambda), V3::repeat(sc.eta))
            .map_err(|e| e.to_string())?;
        let dt = sc.t_final / sc.intervals as f64;
        let t = (0..=sc.intervals).map(|k| k as f64 * dt).collect();
        Ok(Self {
            sc: sc.clone(),
            t,
            dt,
            unc,
            gains,
            model: Drag3d::new(V3::from(sc.gravity)),
            c_hat: 0.5 * (sc.cd_lo + sc.cd_hi),
            c_tilde: 0.5 * (sc.cd_hi - sc.cd_lo),
            clearance: 0.0,
            speed_margin: 0.0,
            actuator_margin: 0.0,
            start: None,
        })
    }

    /// Fixes the bandwidth and the acceleration at the first knot: a re-plan that starts
    /// from a flown plan's knot keeps `α` within its rate limit and the reference `C²`.
    pub fn continue_from(&mut self, alpha: V3, acceleration: V3) {
        self.start = Some((alpha, acceleration));
    }

    /// The scenario.
    pub fn scenario(&self) -> &CollisionScenario {
        &self.sc
    }

    /// Cubic-Hermite straight line from `(r0, v0)` to `(rf, vf)` (linear acceleration, so
    /// it is exactly a spline of this problem) at constant bandwidth.
    pub fn straight_line(&self, alpha: f64) -> Iterate {
        let (r0, rf, v0, vf) = (
            V3::from(self.sc.r0),
            V3::from(self.sc.rf),
            V3::from(self.sc.v0),
            V3::from(self.sc.vf),
        );
        let tf = self.sc.t_final;
        let mut it = Iterate {
            r: vec![],
            v: vec![],
            a: vec![],
            alpha: vec![],
        };
        for &t in &self.t {
            let s = t / tf;
            let (h00, h10, h01, h11) = (
                2.0 * s.powi(3) - 3.0 * s * s + 1.0,
                s.powi(3) - 2.0 * s * s + s,
                -2.0 * s.powi(3) + 3.0 * s * s,
                s.powi(3) - s * s,
            );
            let (d00, d10, d01, d11) = (
                6.0 * s * s - 6.0 * s,
                3.0 * s * s - 4.0 * s + 1.0,
                -6.0 * s * s + 6.0 * s,
                3.0 * s * s - 2.0 * s,
            );
            let (e00, e10, e01, e11) = (
                12.0 * s - 6.0,
                6.0 * s - 4.0,
                -12.0 * s + 6.0,
                6.0 * s - 2.0,
            );
            it.r.push(r0 * h00 + v0 * (h10 * tf) + rf * h01 + vf * (h11 * tf));
            it.v.push(r0 * (d00 / tf) + v0 * d10 + rf * (d01 / tf) + vf * d11);
            it.a.push(
                r0 * (e00 / (tf * tf)) + v0 * (e10 / tf) + rf * (e01 / (tf * tf)) + vf * (e11 / tf),
            );
            it.alpha
                .push(V3::repeat(self.sc.alpha_fixed.unwrap_or(alpha)));
        }
        // A continued plan ramps from its fixed first bandwidth at the rate limit.
        if let (Some((a0, _)), None) = (self.start, self.sc.alpha_fixed) {
            let step = self.sc.alpha_rate_max * self.dt;
            for (k, a) in it.alpha.iter_mut().enumerate() {
                *a = a.zip_map(&a0, |c, s| {
                    let reach = step * k as f64;
                    c.clamp(s - reach, s + reach)
                });
            }
        }
        it
    }

    /// The straight line at the constant bandwidth (of 16 spread over `[α_lo, α_hi]`, or
    /// `alpha_fixed`) whose merit — cost plus penalised violations of the propagated tube —
    /// is least: the SCP then starts near the right bandwidth level.
    pub fn initial_guess(&self) -> Iterate {
        let (lo, hi) = (self.sc.alpha_lo, self.sc.alpha_hi);
        let merit = |it: &Iterate| {
            let (phi, omega) = self.propagate(it);
            self.cost(it) + PENALTY * self.violation_sum(it, &phi, &omega)
        };
        (0..16)
            .map(|j| self.straight_line(lo + (hi - lo) * j as f64 / 15.0))
            .map(|it| (merit(&it), it))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, it)| it)
            .unwrap_or_else(|| self.straight_line(hi))
    }

    /// The model-error part of the forcing on an axis, `θ̃‖v‖m` with `m = |v_i|` of that axis, and
    /// its gradients in `v` and in `m`. The subproblem keeps `m ≥ |v|` as its own variable: the
    /// forcing grows with `m`, so `m = |v|` at its optimum and the kink of `|v_i|` at 0 (the
    /// vertical axis, the turns of a slalom) is modelled exactly instead of linearised.
    fn drag_error(&self, v: &V3, m: f64) -> (f64, V3, f64) {
        match self.sc.uncertainty {
            UncertaintyKind::Constant => (
                self.c_tilde * 3f64.sqrt() * self.sc.speed_max.powi(2),
                V3::zeros(),
                0.0,
            ),
            UncertaintyKind::StateDependent => {
                let n = (v.norm_squared() + NORM_SMOOTHING * NORM_SMOOTHING).sqrt();
                (
                    self.c_tilde * n * m,
                    v * (self.c_tilde * m / n),
                    self.c_tilde * n,
                )
            }
        }
    }

    /// Forcing `w_i(v) = Δ_F,i + D + η` (value only).
    fn forcing(&self, v: &V3) -> V3 {
        V3::from_fn(|i, _| {
            self.drag_error(v, v[i].abs()).0 + self.sc.disturbance_bound + self.sc.eta
        })
    }

    /// Plan-grid propagation of `(Φ, Ω)` along an iterate (max forcing of the two knots).
    fn propagate(&self, it: &Iterate) -> (Vec<V3>, Vec<V3>) {
        let (mut phi, mut omega) = (vec![V3::from(self.sc.phi0)], vec![V3::from(self.sc.omega0)]);
        let lam = self.sc.lambda;
        let (el, gl) = ((-lam * self.dt).exp(), -(-lam * self.dt).exp_m1() / lam);
        for k in 0..self.t.len() - 1 {
            let w = self
                .forcing(&it.v[k])
                .zip_map(&self.forcing(&it.v[k + 1]), f64::max);
            let a = it.alpha[k].zip_map(&it.alpha[k + 1], f64::min);
            let p = V3::from_fn(|i, _| exponential_step(phi[k][i], a[i], w[i], self.dt).0);
            omega.push(omega[k] * el + phi[k].zip_map(&p, f64::max) * gl);
            phi.push(p);
        }
        (phi, omega)
    }

    /// Sound bound `ū_fb` of the feedback part of the command over the tube (SPEC §4): per
    /// axis `2Ĉ(‖v*‖ + ‖e_v‖)‖e_v‖ + λ e_v,i + max(0, θ̃[(‖v*‖+‖e_v‖)(|v*_i|+e_v,i) − ‖v*‖|v*_i|]) + α_iΦ_i`
    /// with `e_v = Φ + λΩ`, combined by the Euclidean norm.
    pub fn feedback_bound(&self, v: &V3, phi: &V3, omega: &V3, alpha: &V3) -> f64 {
        self.feedback_terms(v, &v.abs(), phi, omega, alpha).norm()
    }

    /// The per-axis terms of [`Self::feedback_bound`], with `m = |v|` given separately (the
    /// subproblem's speed magnitudes). With `e_v ≥ 0` the bracket of the extra gain is
    /// `‖e_v‖m_i + (‖v‖ + ‖e_v‖)e_v,i ≥ 0`, so no `max(0, ·)` is needed and the terms are smooth
    /// in `(v, m, Φ, Ω, α)` wherever `v ≠ 0`.
    fn feedback_terms(&self, v: &V3, m: &V3, phi: &V3, omega: &V3, alpha: &V3) -> V3 {
        let lam = self.sc.lambda;
        let ev = phi + omega * lam;
        let (nv, ne) = (v.norm(), ev.norm());
        V3::from_fn(|i, _| {
            let drift = 2.0 * self.c_hat * (nv + ne) * ne;
            let k_extra = (self.c_tilde * (ne * m[i] + (nv + ne) * ev[i])).max(0.0);
            drift + lam * ev[i] + k_extra + alpha[i] * phi[i]
        })
    }

    /// Values and central-difference gradients of the feedback terms w.r.t. the 15 knot
    /// variables `(v, m, Φ, Ω, α)` (for their linearisation in the subproblem), at `m = |v|`.
    fn feedback_linearisation(
        &self,
        v: &V3,
        phi: &V3,
        omega: &V3,
        alpha: &V3,
    ) -> (V3, [[f64; 15]; 3]) {
        let m = v.abs();
        let base = self.feedback_terms(v, &m, phi, omega, alpha);
        let mut grad = [[0.0; 15]; 3];
        let x: [f64; 15] = [
            v[0], v[1], v[2], m[0], m[1], m[2], phi[0], phi[1], phi[2], omega[0], omega[1],
            omega[2], alpha[0], alpha[1], alpha[2],
        ];
        for j in 0..15 {
            let h = 1e-6 * (1.0 + x[j].abs());
            let eval = |d: f64| {
                let mut y = x;
                y[j] += d;
                let f = |o: usize| V3::new(y[o], y[o + 1], y[o + 2]);
                self.feedback_terms(&f(0), &f(3), &f(6), &f(9), &f(12))
            };
            let g = (eval(h) - eval(-h)) / (2.0 * h);
            for i in 0..3 {
                grad[i][j] = g[i];
            }
        }
        (base, grad)
    }

    /// The trust region of radius `ρ` about an iterate (SCvx): `±2ρ` m on positions, `±ρ`
    /// m/s on velocities and `±ρα/α_hi` on a bandwidth `α` (Φ ∝ 1/α near α_lo, so the radius
    /// is relative to α): `(position, velocity, bandwidth)` radii.
    fn trust_radii(&self, alpha: f64, rho: f64) -> (f64, f64, f64) {
        (2.0 * rho, rho, rho * alpha / self.sc.alpha_hi)
    }

    /// Whether `α` at knot `k` is a decision (else fixed: `alpha_fixed`, or the first knot of
    /// a continued plan).
    fn bandwidth_is_free(&self, k: usize) -> bool {
        self.sc.alpha_fixed.is_none() && !(k == 0 && self.start.is_some())
    }

    /// How much of the trust region ([`Self::trust_radii`]) a step from `from` to `to` used:
    /// the largest change over knots and axes relative to its radius (`α` only where free).
    fn trust_fraction(&self, from: &Iterate, to: &Iterate, rho: f64) -> f64 {
        let mut used: f64 = 0.0;
        for k in 0..from.r.len() {
            for i in 0..3 {
                let (rr, rv, ra) = self.trust_radii(from.alpha[k][i], rho);
                used = used
                    .max((to.r[k][i] - from.r[k][i]).abs() / rr)
                    .max((to.v[k][i] - from.v[k][i]).abs() / rv);
                if self.bandwidth_is_free(k) {
                    used = used.max((to.alpha[k][i] - from.alpha[k][i]).abs() / ra);
                }
            }
        }
        used
    }

    /// Net command `u + g = a + Ĉ‖v‖v`.
    fn net_command(&self, a: &V3, v: &V3) -> V3 {
        a + v * (self.c_hat * v.norm())
    }

    fn cost(&self, it: &Iterate) -> f64 {
        let sc = &self.sc;
        let lo = V3::repeat(sc.alpha_lo);
        let mut c = 0.0;
        for k in 0..it.r.len() {
            c += self.dt
                * (sc.weight_effort * self.net_command(&it.a[k], &it.v[k]).norm_squared()
                    + sc.weight_alpha * (it.alpha[k] - lo).norm_squared());
        }
        c + sc.weight_alpha_final * (it.alpha[it.alpha.len() - 1] - lo).norm_squared()
    }

    /// Velocity bump on axis `i` at knot `k`: between knots the spline's velocity
    /// (quadratic) exceeds its chord by at most `|a_{j+1} − a_j|Δt/8`; the larger of the two
    /// intervals meeting at `k`.
    fn speed_bump(&self, it: &Iterate, k: usize, i: usize) -> f64 {
        let n1 = it.a.len();
        [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter(|&j| j + 1 < n1)
            .map(|j| (it.a[j + 1][i] - it.a[j][i]).abs() * self.dt / 8.0)
            .fold(0.0, f64::max)
    }

    /// Chord sag near obstacle `o` at knot `k`: a chord of length `L` in a circle of radius
    /// `R` dips into it by about `L²/8R`; `L = ‖Hṙ‖Δt` at the iterate.
    fn chord_sag(&self, it: &Iterate, k: usize, o: &Obstacle) -> f64 {
        (V3::from(o.shape).component_mul(&it.v[k]).norm() * self.dt).powi(2) / (8.0 * o.radius)
    }

    /// The knots whose tube is paired with knot `k`'s velocity: certification pairs every
    /// velocity of an interval with the interval's largest `Φ`, `Ω`.
    fn neighbours(k: usize, n1: usize) -> impl Iterator<Item = usize> {
        [k.checked_sub(1), Some(k), Some(k + 1)]
            .into_iter()
            .flatten()
            .filter(move |&l| l < n1)
    }

    /// Violations of knot `k`'s tightened constraints by a (re-propagated) iterate, exactly
    /// as the subproblem states them: `[speed, actuator, Σ obstacles]` (positive parts).
    fn node_violations(&self, it: &Iterate, phi: &[V3], omega: &[V3], k: usize) -> [f64; 3] {
        let sc = &self.sc;
        let n1 = it.r.len();
        let vmax = sc.speed_max - self.speed_margin;
        let mut speed: f64 = 0.0;
        for i in 0..3 {
            let v = it.v[k][i].abs() + self.speed_bump(it, k, i);
            for l in Self::neighbours(k, n1) {
                speed = speed.max(v + phi[l][i] + sc.lambda * omega[l][i] - vmax);
            }
        }
        let fb = self.feedback_bound(&it.v[k], &phi[k], &omega[k], &it.alpha[k]);
        let actuator = (self.net_command(&it.a[k], &it.v[k]).norm() + fb
            - (sc.u_max - self.actuator_margin))
            .max(0.0);
        let obstacle = sc
            .obstacles
            .iter()
            .map(|o| {
                (self.clearance
                    + self.chord_sag(it, k, o)
                    + V3::from(o.shape).component_mul(&omega[k]).norm()
                    - o.surface_distance(it.r[k].into()))
                .max(0.0)
            })
            .sum::<f64>();
        [speed, actuator, obstacle]
    }

    /// Sum over knots of [`Self::node_violations`] (the merit's penalty).
    fn violation_sum(&self, it: &Iterate, phi: &[V3], omega: &[V3]) -> f64 {
        (0..it.r.len())
            .map(|k| self.node_violations(it, phi, omega, k).iter().sum::<f64>())
            .sum()
    }

    fn subproblem(
        &self,
        it: &Iterate,
        phi: &[V3],
        omega: &[V3],
        rho: f64,
    ) -> Result<Subproblem, PlanStatus> {
        let w_knot = KNOT_BASE + self.sc.obstacles.len();
        let (sigma_v, sigma_u, sigma_o) = (SLACKS, SLACKS + 1, SLACKS + 2);
        let idx = |k: usize, off: usize, i: usize| w_knot * k + off + i;
        // The forcing at every knot, once: the tube rows of both intervals meeting at a knot use it.
        let forcing: Vec<V3> = it.v.iter().map(|v| self.forcing(v)).collect();
        let sc = &self.sc;
        let n1 = it.r.len();
        let dt = self.dt;
        let mut sp = Subproblem::new(w_knot * n1);
        let lam = sc.lambda;
        let (el, gl) = ((-lam * dt).exp(), -(-lam * dt).exp_m1() / lam);
        for k in 0..n1 {
            let wk = if k + 1 == n1 {
                dt + sc.weight_alpha_final / sc.weight_alpha.max(1e-12)
            } else {
                dt
            };
            for i in 0..3 {
                let (rr, rv, ra) = self.trust_radii(it.alpha[k][i], rho);
                sp.add_square(idx(k, E, i), 2.0 * sc.weight_effort * dt);
                sp.add_square(idx(k, ALPHA, i), 2.0 * sc.weight_alpha * wk);
                sp.add_linear(idx(k, ALPHA, i), -2.0 * sc.weight_alpha * wk * sc.alpha_lo);
                match (sc.alpha_fixed, self.start.filter(|_| k == 0)) {
                    (Some(a), _) => sp.equal(vec![(idx(k, ALPHA, i), 1.0)], a),
                    (None, Some((a0, _))) => sp.equal(vec![(idx(k, ALPHA, i), 1.0)], a0[i]),
                    (None, None) => sp.bounds(
                        idx(k, ALPHA, i),
                        sc.alpha_lo.max(it.alpha[k][i] - ra),
                        sc.alpha_hi.min(it.alpha[k][i] + ra),
                    ),
                }
                sp.bounds(idx(k, R, i), it.r[k][i] - rr, it.r[k][i] + rr);
                sp.bounds(idx(k, V, i), it.v[k][i] - rv, it.v[k][i] + rv);
                // m ≥ |v| (see `drag_error`), and the forcing w = θ̃‖v‖m + D + η linearised:
                // one variable per knot and axis keeps the tube rows below short (sparse).
                sp.at_most(vec![(idx(k, V, i), 1.0), (idx(k, SPEED, i), -1.0)], 0.0);
                sp.at_most(vec![(idx(k, V, i), -1.0), (idx(k, SPEED, i), -1.0)], 0.0);
                let (g0, grad, grad_m) = self.drag_error(&it.v[k], it.v[k][i].abs());
                let mut form: Linear = vec![(idx(k, FORCING, i), 1.0), (idx(k, SPEED, i), -grad_m)];
                let mut rhs = g0 + sc.disturbance_bound + sc.eta - grad_m * it.v[k][i].abs();
                for j in 0..3 {
                    form.push((idx(k, V, j), -grad[j]));
                    rhs -= grad[j] * it.v[k][j];
                }
                sp.equal(form, rhs);
                // Corollary 2: |v| + Φ + λΩ ≤ ṙ_max, tightened by the velocity bump between
                // knots and paired with the neighbours' tube (see `node_violations`).
                let vmax = sc.speed_max - self.speed_margin - self.speed_bump(it, k, i);
                for l in Self::neighbours(k, n1) {
                    for sign in [1.0, -1.0] {
                        sp.at_most(
                            vec![
                                (idx(k, V, i), sign),
                                (idx(l, PHI, i), 1.0),
                                (idx(l, OMEGA, i), lam),
                                (idx(k, sigma_v, 0), -1.0),
                            ],
                            vmax,
                        );
                    }
                }
            }
            // e = a + Ĉ(‖v̄‖v̄ + J(v − v̄)),  J = ‖v̄‖I + v̄v̄ᵀ/‖v̄‖.
            let vb = it.v[k];
            let nv = vb.norm().max(1e-9);
            let jac = nalgebra::Matrix3::identity() * nv + vb * vb.transpose() / nv;
            let drag = vb * nv;
            for i in 0..3 {
                let mut form: Linear = vec![(idx(k, E, i), 1.0), (idx(k, A, i), -1.0)];
                for j in 0..3 {
                    form.push((idx(k, V, j), -self.c_hat * jac[(i, j)]));
                }
                sp.equal(form, self.c_hat * (drag[i] - (jac.row(i) * vb).x));
            }
            // ‖e‖ + ū_fb ≤ u_max with ū_fb = ‖b‖, b ≥ the linearised feedback terms.
            let (t0, grad) =
                self.feedback_linearisation(&it.v[k], &phi[k], &omega[k], &it.alpha[k]);
            let xbar = [
                it.v[k][0],
                it.v[k][1],
                it.v[k][2],
                it.v[k][0].abs(),
                it.v[k][1].abs(),
                it.v[k][2].abs(),
                phi[k][0],
                phi[k][1],
                phi[k][2],
                omega[k][0],
                omega[k][1],
                omega[k][2],
                it.alpha[k][0],
                it.alpha[k][1],
                it.alpha[k][2],
            ];
            let cols = |j: usize| match j {
                0..=2 => idx(k, V, j),
                3..=5 => idx(k, SPEED, j - 3),
                6..=8 => idx(k, PHI, j - 6),
                9..=11 => idx(k, OMEGA, j - 9),
                _ => idx(k, ALPHA, j - 12),
            };
            for i in 0..3 {
                let mut form: Linear = vec![(idx(k, B, i), -1.0)];
                let mut rhs = -t0[i];
                // Every coefficient, zeros included: the pattern must not depend on the
                // iterate (the solver is reused across iterations).
                for j in 0..15 {
                    form.push((cols(j), grad[i][j]));
                    rhs += grad[i][j] * xbar[j];
                }
                sp.at_most(form, rhs);
            }
            sp.second_order_cone(vec![
                (vec![(idx(k, S_E, 0), 1.0)], 0.0),
                (vec![(idx(k, E, 0), 1.0)], 0.0),
                (vec![(idx(k, E, 1), 1.0)], 0.0),
                (vec![(idx(k, E, 2), 1.0)], 0.0),
            ]);
            sp.second_order_cone(vec![
                (vec![(idx(k, S_B, 0), 1.0)], 0.0),
                (vec![(idx(k, B, 0), 1.0)], 0.0),
                (vec![(idx(k, B, 1), 1.0)], 0.0),
                (vec![(idx(k, B, 2), 1.0)], 0.0),
            ]);
            sp.at_most(
                vec![
                    (idx(k, S_E, 0), 1.0),
                    (idx(k, S_B, 0), 1.0),
                    (idx(k, sigma_u, 0), -1.0),
                ],
                sc.u_max - self.actuator_margin,
            );
            // Slacks (virtual constraint relaxation, SCvx): non-negative, L1-penalised.
            for j in 0..2 + sc.obstacles.len() {
                sp.bounds(idx(k, sigma_v, j), 0.0, f64::INFINITY);
                sp.add_linear(idx(k, sigma_v, j), PENALTY);
            }
            // Obstacles: n̂ᵀH(r − c) − r_o ≥ ‖HΩ‖ about the iterate.
            for (oi, o) in sc.obstacles.iter().enumerate() {
                let h = V3::from(o.shape);
                let c = V3::from(o.center);
                let d = h.component_mul(&(it.r[k] - c));
                let nd = d.norm();
                // Every obstacle at every knot, far ones too (they cannot bind): the pattern
                // stays fixed and the solver is reused. n̂ᵀd ≤ ‖d‖ for any unit n̂, so a
                // knot on an obstacle's axis gets a valid (conservative) row along x.
                let nh = if nd < 1e-9 {
                    h.component_mul(&V3::x())
                } else {
                    h.component_mul(&(d / nd))
                };
                let mut t_form: Linear = vec![(idx(k, sigma_o, oi), 1.0)];
                for j in 0..3 {
                    t_form.push((idx(k, R, j), nh[j]));
                }
                // Tightened by the chord sag between knots (see `chord_sag`).
                let mut entries = vec![(
                    t_form,
                    -nh.dot(&c) - o.radius - self.clearance - self.chord_sag(it, k, o),
                )];
                for j in 0..3 {
                    if h[j] != 0.0 {
                        entries.push((vec![(idx(k, OMEGA, j), h[j])], 0.0));
                    }
                }
                sp.second_order_cone(entries);
            }
        }
        // Boundary conditions.
        let last = n1 - 1;
        for i in 0..3 {
            sp.equal(vec![(idx(0, R, i), 1.0)], sc.r0[i]);
            if let Some((_, a0)) = self.start {
                sp.equal(vec![(idx(0, A, i), 1.0)], a0[i]);
            }
            sp.equal(vec![(idx(0, V, i), 1.0)], sc.v0[i]);
            sp.equal(vec![(idx(last, R, i), 1.0)], sc.rf[i]);
            sp.equal(vec![(idx(last, V, i), 1.0)], sc.vf[i]);
            sp.equal(vec![(idx(0, PHI, i), 1.0)], sc.phi0[i]);
            sp.equal(vec![(idx(0, OMEGA, i), 1.0)], sc.omega0[i]);
        }
        for k in 0..n1 - 1 {
            for i in 0..3 {
                sp.equal(
                    vec![
                        (idx(k + 1, R, i), 1.0),
                        (idx(k, R, i), -1.0),
                        (idx(k, V, i), -dt),
                        (idx(k, A, i), -dt * dt / 3.0),
                        (idx(k + 1, A, i), -dt * dt / 6.0),
                    ],
                    0.0,
                );
                sp.equal(
                    vec![
                        (idx(k + 1, V, i), 1.0),
                        (idx(k, V, i), -1.0),
                        (idx(k, A, i), -dt / 2.0),
                        (idx(k + 1, A, i), -dt / 2.0),
                    ],
                    0.0,
                );
                if sc.alpha_fixed.is_none() {
                    let dv = sc.alpha_rate_max * dt;
                    sp.at_most(
                        vec![(idx(k + 1, ALPHA, i), 1.0), (idx(k, ALPHA, i), -1.0)],
                        dv,
                    );
                    sp.at_most(
                        vec![(idx(k + 1, ALPHA, i), -1.0), (idx(k, ALPHA, i), 1.0)],
                        dv,
                    );
                }
                // Tube: Φ_{k+1} ≥ f(Φ_k, α_j, w_l) linearised (exact in w), j, l ∈ {k, k+1}.
                for ka in [k, k + 1] {
                    for kw in [k, k + 1] {
                        let wbar = forcing[kw][i];
                        let (f, fx, fa) = exponential_step(phi[k][i], it.alpha[ka][i], wbar, dt);
                        let fw = -(-it.alpha[ka][i] * dt).exp_m1() / it.alpha[ka][i];
                        sp.at_most(
                            vec![
                                (idx(k + 1, PHI, i), -1.0),
                                (idx(k, PHI, i), fx),
                                (idx(ka, ALPHA, i), fa),
                                (idx(kw, FORCING, i), fw),
                            ],
                            -f + fx * phi[k][i] + fa * it.alpha[ka][i] + fw * wbar,
                        );
                    }
                }
                for j in [k, k + 1] {
                    sp.at_most(
                        vec![
                            (idx(k + 1, OMEGA, i), -1.0),
                            (idx(k, OMEGA, i), el),
                            (idx(j, PHI, i), gl),
                        ],
                        0.0,
                    );
                }
            }
        }
        Ok(sp)
    }

    fn read(&self, x: &[f64]) -> Iterate {
        let n1 = self.t.len();
        let w = KNOT_BASE + self.sc.obstacles.len();
        let get =
            |k: usize, off: usize| V3::new(x[w * k + off], x[w * k + off + 1], x[w * k + off + 2]);
        let sc = &self.sc;
        Iterate {
            r: (0..n1).map(|k| get(k, R)).collect(),
            v: (0..n1).map(|k| get(k, V)).collect(),
            a: (0..n1).map(|k| get(k, A)).collect(),
            alpha: (0..n1)
                .map(|k| get(k, ALPHA).map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi)))
                .collect(),
        }
    }

    /// The sum of a subproblem solution's slacks: the violation the convex model keeps.
    fn model_violation(&self, x: &[f64]) -> f64 {
        let w = KNOT_BASE + self.sc.obstacles.len();
        (0..self.t.len())
            .flat_map(|k| (0..2 + self.sc.obstacles.len()).map(move |j| w * k + SLACKS + j))
            .map(|i| x[i].max(0.0))
            .sum()
    }

    /// The convex model's merit at a subproblem solution: effort with the linearised net
    /// command `e`, the bandwidth cost, and the penalised slacks.
    fn model_merit(&self, x: &[f64]) -> f64 {
        let sc = &self.sc;
        let w = KNOT_BASE + sc.obstacles.len();
        let n1 = self.t.len();
        let lo = V3::repeat(sc.alpha_lo);
        let mut m = 0.0;
        for k in 0..n1 {
            let at = |off: usize| V3::new(x[w * k + off], x[w * k + off + 1], x[w * k + off + 2]);
            let alpha = at(ALPHA).map(|a| a.clamp(sc.alpha_lo, sc.alpha_hi));
            m += self.dt
                * (sc.weight_effort * at(E).norm_squared()
                    + sc.weight_alpha * (alpha - lo).norm_squared());
            if k + 1 == n1 {
                m += sc.weight_alpha_final * (alpha - lo).norm_squared();
            }
        }
        m + PENALTY * self.model_violation(x)
    }

    /// The spline through an iterate's knots.
    pub fn spline(&self, it: &Iterate) -> Result<CubicSpline<3>, String> {
        CubicSpline::new(self.t.clone(), it.r.clone(), it.v.clone(), it.a.clone())
    }

    /// Certifies an iterate on the fine grid: sound tube, then every tightened constraint
    /// at every fine point against the worst `Φ`, `Ω` of its knot interval.
    pub fn certify(
        &self,
        it: &Iterate,
    ) -> Option<(Margins, crate::certify::CertifiedTube<3>, usize)> {
        let sc = &self.sc;
        let spline = self.spline(it).ok()?;
        let tube = certify_tube(
            &self.model,
            &self.unc,
            &self.gains,
            &spline,
            &self.t,
            &it.alpha,
            V3::from(sc.phi0),
            V3::from(sc.omega0),
            sc.certify_dt,
        )?;
        let mut m = Margins {
            obstacle: f64::INFINITY,
            velocity: f64::INFINITY,
            actuator: f64::INFINITY,
            bandwidth: f64::INFINITY,
        };
        let mut points = 0;
        for k in 0..self.t.len() - 1 {
            let (pm, om) = (tube.phi_max[k], tube.omega_max[k]);
            let amax = it.alpha[k].zip_map(&it.alpha[k + 1], f64::max);
            let steps = (self.dt / sc.certify_dt).ceil() as usize;
            for j in 0..=steps {
                let t = self.t[k] + self.dt * j as f64 / steps as f64;
                let r = spline.sample(t);
                points += 1;
                for o in &sc.obstacles {
                    m.obstacle = m.obstacle.min(
                        o.surface_distance(r.y.into())
                            - V3::from(o.shape).component_mul(&om).norm(),
                    );
                }
                let ev = pm + om * sc.lambda;
                for i in 0..3 {
                    m.velocity = m.velocity.min(sc.speed_max - r.ydot[i].abs() - ev[i]);
                }
                m.actuator = m.actuator.min(
                    sc.u_max
                        - self.net_command(&r.yddot, &r.ydot).norm()
                        - self.feedback_bound(&r.ydot, &pm, &om, &amax),
                );
            }
            for i in 0..3 {
                let rate = (it.alpha[k + 1][i] - it.alpha[k][i]).abs() / self.dt;
                m.bandwidth = m
                    .bandwidth
                    .min(sc.alpha_rate_max * (1.0 + 1e-9) - rate)
                    .min(it.alpha[k][i] - sc.alpha_lo)
                    .min(sc.alpha_hi - it.alpha[k][i]);
            }
        }
        Some((m, tube, points))
    }

    /// Solves by SCP from the straight line, certifies, tightens and resumes on failure.
    pub fn solve(&mut self, settings: &ScpSettings) -> (Plan, Option<Iterate>) {
        let start = std::time::Instant::now();
        let mut it = self.initial_guess();
        let mut iterations = 0;
        let mut status = PlanStatus::IterationLimit;
        let mut certified: Option<(Margins, crate::certify::CertifiedTube<3>, usize)> = None;
        // The trust region carries over between certification rounds: the tightened problem
        // is close to the last one.
        let mut rho = settings.trust_region;
        // One Clarabel solver for the whole run: updated in place while the pattern holds.
        let mut cache = SolverCache::default();
        // Whether `it` meets the subproblem's linear rows (dynamics, boundary, fixed first
        // knot): the straight line of a continued plan does not fix its first acceleration, so
        // a line search from it would not either. After a full step it does.
        let mut on_rows = self.start.is_none();
        'rounds: for _round in 0..=settings.certification_rounds {
            let (mut phi, mut omega) = self.propagate(&it);
            let mut converged = false;
            // SCvx: slacks keep every subproblem feasible; a step is taken when the merit
            // (cost + penalty × re-propagated violations) falls by a fair share of what the
            // convex model predicted.
            let mut violation = self.violation_sum(&it, &phi, &omega);
            let mut merit = self.cost(&it) + PENALTY * violation;
            let budget = iterations + settings.max_iterations;
            while iterations < budget {
                iterations += 1;
                let sp = match self.subproblem(&it, &phi, &omega, rho) {
                    Ok(sp) => sp,
                    Err(s) => {
                        status = s;
                        break 'rounds;
                    }
                };
                let sol = match sp.solve_reusing(settings.solver_tolerance, &mut cache) {
                    Ok(s) => s,
                    Err(SolveFailure::Infeasible) => {
                        status = PlanStatus::Infeasible {
                            binding: self.binding_guess(&it, &phi, &omega),
                        };
                        break 'rounds;
                    }
                    Err(e) => {
                        status = PlanStatus::SolverError {
                            message: format!("{e:?}"),
                        };
                        break 'rounds;
                    }
                };
                let predicted = self.model_merit(&sol.x);
                let new = self.read(&sol.x);
                let (np, no) = self.propagate(&new);
                let new_violation = self.violation_sum(&new, &np, &no);
                let actual = self.cost(&new) + PENALTY * new_violation;
                let expected = merit - predicted;
                // Stop when the model promises little — unless the iterate still violates a
                // constraint the model can still reduce (the penalty part of a small merit
                // gain may be a real violation). A model that keeps most of the violation
                // itself has reached a stationary point of the penalised problem: stop there
                // too (an infeasible horizon ends instead of creeping to the iteration limit).
                let small = expected <= settings.cost_tol * merit.abs().max(1.0);
                let violating = violation > 0.1 * settings.feasibility_tol;
                let stuck = self.model_violation(&sol.x) >= 0.5 * violation;
                if expected <= 1e-9 * merit.abs().max(1.0) || (small && (!violating || stuck)) {
                    converged = true;
                    break;
                }
                let ratio = (merit - actual) / expected;
                if ratio < 0.1 {
                    rho *= 0.5;
                    // Before another solve, a line search on the step: the true merit at
                    // fractions of it costs a propagation each, not a solve. Accept the
                    // first that gains a tenth of its share of the predicted decrease.
                    let taus: &[f64] = if on_rows {
                        &[0.75, 0.5, 0.25, 0.125]
                    } else {
                        &[]
                    };
                    let searched = taus.iter().find_map(|&tau| {
                        let cand = it.towards(&new, tau);
                        let (cp, co) = self.propagate(&cand);
                        let cv = self.violation_sum(&cand, &cp, &co);
                        let ca = self.cost(&cand) + PENALTY * cv;
                        ((merit - ca) >= 0.1 * tau * expected).then_some((cand, cp, co, cv, ca))
                    });
                    let Some((cand, cp, co, cv, ca)) = searched else {
                        if rho < settings.step_tol {
                            converged = true;
                            break;
                        }
                        continue;
                    };
                    it = cand;
                    phi = cp;
                    omega = co;
                    violation = cv;
                    merit = ca;
                    continue;
                }
                // Whether the step stayed inside the trust region (the model's own optimum).
                let free = self.trust_fraction(&it, &new, rho) < 0.99;
                if ratio > 0.75 {
                    rho = (2.0 * rho).min(settings.trust_region);
                }
                on_rows = true;
                it = new;
                phi = np;
                omega = no;
                violation = new_violation;
                merit = actual;
                // Look ahead: the model linearised here is exact here, so when the last one,
                // at its own optimum inside the trust region, already matched the true merit
                // here within the tolerance, the next would promise no more than that — stop
                // without the solve that would show it (same test as `small` above, with the
                // violation gone).
                let matched =
                    (actual - predicted).abs() <= settings.cost_tol * merit.abs().max(1.0);
                if free && matched && violation <= 0.1 * settings.feasibility_tol {
                    converged = true;
                    break;
                }
            }
            if violation > settings.feasibility_tol {
                status = PlanStatus::Infeasible {
                    binding: self.binding_guess(&it, &phi, &omega),
                };
                break 'rounds;
            }
            let Some((m, tube, points)) = self.certify(&it) else {
                status = PlanStatus::SolverError {
                    message: "certification propagation failed".into(),
                };
                break;
            };
            let ok =
                m.obstacle >= 0.0 && m.velocity >= 0.0 && m.actuator >= 0.0 && m.bandwidth >= 0.0;
            certified = Some((m, tube, points));
            if ok {
                status = if converged {
                    PlanStatus::Solved
                } else {
                    PlanStatus::IterationLimit
                };
                break;
            }
            let worst = [
                ("obstacle", m.obstacle),
                ("velocity", m.velocity),
                ("actuator", m.actuator),
                ("bandwidth", m.bandwidth),
            ]
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or(("obstacle", 0.0));
            status = PlanStatus::CertificationFailed {
                constraint: worst.0.into(),
                by: -worst.1,
            };
            // Tighten what failed by 1.5× its excess and resume from this iterate.
            if m.obstacle < 0.0 {
                self.clearance += 1.5 * -m.obstacle + 1e-3;
            }
            if m.velocity < 0.0 {
                self.speed_margin += 1.5 * -m.velocity + 1e-3;
            }
            if m.actuator < 0.0 {
                self.actuator_margin += 1.5 * -m.actuator + 1e-3;
            }
            if m.bandwidth < 0.0 {
                break;
            }
        }
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        let plan = self.plan(&it, certified.as_ref(), status, iterations, elapsed);
        (plan, Some(it))
    }

    /// The constraint kind with the largest total violation at an iterate.
    fn binding_guess(&self, it: &Iterate, phi: &[V3], omega: &[V3]) -> String {
        let mut total = [0.0; 3];
        for k in 0..it.r.len() {
            for (t, v) in total
                .iter_mut()
                .zip(self.node_violations(it, phi, omega, k))
            {
                *t += v;
            }
        }
        let names = ["velocity (speed_max)", "actuator (u_max)", "obstacle"];
        let (j, v) = total
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or((0, 0.0), |(j, v)| (j, *v));
        format!(
            "{} (summed violation at the last iterate {v:.3}; speed {:.3}, actuator {:.3}, obstacles {:.3})",
            names[j], total[0], total[1], total[2]
        )
    }

    fn plan(
        &self,
        it: &Iterate,
        cert: Option<&(Margins, crate::certify::CertifiedTube<3>, usize)>,
        status: PlanStatus,
        scp_iterations: usize,
        solve_ms: f64,
    ) -> Plan {
        let sc = &self.sc;
        let mut outputs = vec![
            OutputPlan::default(),
            OutputPlan::default(),
            OutputPlan::default(),
        ];
        let g = V3::from(sc.gravity);
        for k in 0..self.t.len() {
            let u = self.net_command(&it.a[k], &it.v[k]) - g;
            for (i, o) in outputs.iter_mut().enumerate() {
                o.y.push(it.r[k][i]);
                o.ydot.push(it.v[k][i]);
                o.yddot.push(it.a[k][i]);
                o.u.push(u[i]);
                o.alpha.push(it.alpha[k][i]);
                o.v.push(if k + 1 < self.t.len() {
                    (it.alpha[k + 1][i] - it.alpha[k][i]) / self.dt
                } else {
                    0.0
                });
                if let Some((_, tube, _)) = cert {
                    o.phi.push(tube.phi[k][i]);
                    o.omega.push(tube.omega[k][i]);
                }
            }
        }
        let mut certificate = Certificate::default();
        if let Some((m, tube, points)) = cert {
            certificate.fine_dt = tube.fine_dt;
            certificate.points = *points;
            if !sc.obstacles.is_empty() {
                certificate.margins.push(("obstacle".into(), m.obstacle));
            }
            certificate.margins.push(("velocity".into(), m.velocity));
            certificate.margins.push(("actuator".into(), m.actuator));
            certificate.margins.push(("bandwidth".into(), m.bandwidth));
            certificate.certified = certificate.margins.iter().all(|(_, v)| *v >= 0.0);
        }
        Plan {
            t: self.t.clone(),
            outputs,
            model: PlanModel {
                theta_hat: vec![self.c_hat],
                theta_tilde: vec![self.c_tilde],
                disturbance: vec![sc.disturbance_bound; 3],
                eta: vec![sc.eta; 3],
                lambda: vec![sc.lambda; 3],
            },
            phi0: sc.phi0.to_vec(),
            omega0: sc.omega0.to_vec(),
            status,
            scp_iterations,
            solve_ms,
            cost: self.cost(it),
            certificate,
        }
    }
}

/// One horizon tried by [`minimum_time`].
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

/// The outcome of the minimum-time search.
pub struct MinimumTimePlan {
    /// The problem at the shortest feasible horizon (or at the relaxed one if none was).
    pub problem: CollisionProblem,
    /// Its plan.
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate>,
    /// The shortest horizon with a certified plan (`None` if even `t_final` had none).
    pub t_min_feasible: Option<f64>,
    /// The longest horizon tried without one (the bracket's lower end), if any.
    pub t_max_infeasible: Option<f64>,
    /// Every horizon tried, in order.
    pub attempts: Vec<HorizonAttempt>,
}

/// Minimum-time collision avoidance (thesis Problem 9): solves at the relaxed horizon
/// `t_final`, then bisects `[t_min, t_final]` — a horizon with a certified plan becomes the
/// upper end, one without the lower — until the bracket is narrower than `tolerance`.
/// Each horizon keeps the scenario's number of intervals. Errors are the scenario's
/// (no `minimum_time` table, or a problem that cannot be built).
pub fn minimum_time(
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, String> {
    minimum_time_from(sc, None, settings)
}

/// [`minimum_time`] for a plan that continues another: with `start = (α, a)` the bandwidth
/// and acceleration at the first knot are fixed ([`CollisionProblem::continue_from`]).
pub fn minimum_time_from(
    sc: &CollisionScenario,
    start: Option<(V3, V3)>,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, String> {
    let mt = sc
        .minimum_time
        .ok_or_else(|| "the scenario has no [collision.minimum_time] table".to_string())?;
    let attempt = |tf: f64| -> Result<(CollisionProblem, Plan, Option<Iterate>), String> {
        let mut s = sc.clone();
        s.t_final = tf;
        s.minimum_time = None;
        let mut p = CollisionProblem::new(&s)?;
        if let Some((alpha, accel)) = start {
            p.continue_from(alpha, accel);
        }
        let (plan, it) = p.solve(settings);
        Ok((p, plan, it))
    };
    let feasible = |p: &Plan| p.status.is_usable() && p.certificate.certified;
    let mut attempts = Vec::new();
    let mut record = |tf: f64, p: &Plan| {
        attempts.push(HorizonAttempt {
            t_final: tf,
            status: p.status.clone(),
            feasible: feasible(p),
            scp_iterations: p.scp_iterations,
            solve_ms: p.solve_ms,
        })
    };
    let (mut hi, mut lo) = (sc.t_final, mt.t_min);
    let mut best = attempt(hi)?;
    record(hi, &best.1);
    if !feasible(&best.1) {
        return Ok(MinimumTimePlan {
            problem: best.0,
            plan: best.1,
            iterate: best.2,
            t_min_feasible: None,
            t_max_infeasible: Some(hi),
            attempts,
        });
    }
    let mut lo_infeasible = None;
    while hi - lo > mt.tolerance {
        let mid = 0.5 * (lo + hi);
        let trial = attempt(mid)?;
        record(mid, &trial.1);
        if feasible(&trial.1) {
            hi = mid;
            best = trial;
        } else {
            lo = mid;
            lo_infeasible = Some(mid);
        }
    }
    Ok(MinimumTimePlan {
        problem: best.0,
        plan: best.1,
        iterate: best.2,
        t_min_feasible: Some(hi),
        t_max_infeasible: lo_infeasible,
        attempts,
    })
}

/// The ADTMPC re-plan (thesis Problem 9 inside Algorithm 3, SPEC §7): from knot `k` of a
/// flown minimum-time plan, with the identified box `[cd_lo, cd_hi]` (inside the plan's),
/// search the shortest remaining horizon again. The new plan starts at the knot's position,
/// velocity, acceleration and bandwidth with `Φ0`, `Ω0` the flown plan's certified tube
/// there, keeps the remaining number of intervals, and its search starts from the flown
/// plan's remaining time (feasible for the smaller box: recursive feasibility) down to the
/// scenario's `t_min` share of it.
pub fn adaptive_replan(
    flown: &MinimumTimePlan,
    k: usize,
    cd_lo: f64,
    cd_hi: f64,
    settings: &ScpSettings,
) -> Result<MinimumTimePlan, String> {
    let it = flown
        .iterate
        .as_ref()
        .ok_or_else(|| "the flown plan has no iterate".to_string())?;
    let p = &flown.plan;
    let n1 = p.t.len();
    if k + 2 >= n1 || it.r.len() != n1 {
        return Err(format!(
            "knot {k} leaves fewer than two intervals of {}",
            n1 - 1
        ));
    }
    let base = flown.problem.scenario();
    if cd_lo < base.cd_lo || cd_hi > base.cd_hi || cd_lo > cd_hi {
        return Err(format!(
            "identified box [{cd_lo}, {cd_hi}] is not inside the plan's [{}, {}]",
            base.cd_lo, base.cd_hi
        ));
    }
    let mut s = base.clone();
    s.cd_lo = cd_lo;
    s.cd_hi = cd_hi;
    s.r0 = it.r[k].into();
    s.v0 = it.v[k].into();
    s.phi0 = std::array::from_fn(|i| p.outputs[i].phi[k]);
    s.omega0 = std::array::from_fn(|i| p.outputs[i].omega[k]);
    s.intervals = n1 - 1 - k;
    let remaining = p.t[n1 - 1] - p.t[k];
    let share = base
        .minimum_time
        .map_or(0.5, |m| (m.t_min / base.t_final).clamp(0.05, 1.0));
    let tolerance = base.minimum_time.map_or(0.25, |m| m.tolerance);
    s.t_final = remaining;
    s.minimum_time = Some(crate::scenario::MinimumTime {
        t_min: share * remaining,
        tolerance,
    });
    minimum_time_from(&s, Some((it.alpha[k], it.a[k])), settings)
}

/// One plan of a receding-horizon run, flown from its start until `switch_knot`.
#[derive(Clone, Debug)]
pub struct Segment {
    /// Start time of the plan on the mission clock (s).
    pub t_start: f64,
    /// Indices (into the scenario's list) of the obstacles known to this plan.
    pub known: Vec<usize>,
    /// The plan (its own clock starts at 0).
    pub plan: Plan,
    /// Its last iterate.
    pub iterate: Option<Iterate>,
    /// The knot at which the next plan took over (the last knot if none did).
    pub switch_knot: usize,
}

/// Whether obstacle `o`'s surface is within `range` of `r`.
fn sensed(o: &Obstacle, r: &V3, range: f64) -> bool {
    o.surface_distance((*r).into()) <= range
}

/// Receding-horizon DTMPC (thesis Fig. 4-3): plans with the obstacles sensed so far, flies
/// the plan knot by knot, and when the reference position at a knot senses a new obstacle
/// re-plans from that knot — its position, velocity, acceleration and bandwidth, and its
/// certified `Φ`, `Ω` as `Φ0`, `Ω0` (SPEC §7) — to the goal over the remaining time, on
/// the same grid step. Stops at the goal or at the first plan without a certificate.
pub fn receding_horizon(
    sc: &CollisionScenario,
    settings: &ScpSettings,
) -> Result<Vec<Segment>, String> {
    let range = sc
        .receding_horizon
        .ok_or_else(|| "the scenario has no [collision.receding_horizon] table".to_string())?
        .sensing_range;
    let mut known: Vec<usize> = (0..sc.obstacles.len())
        .filter(|&j| sensed(&sc.obstacles[j], &V3::from(sc.r0), range))
        .collect();
    let mut s = sc.clone();
    s.receding_horizon = None;
    let mut start: Option<(V3, V3)> = None;
    let (mut t_start, mut segments) = (0.0, Vec::new());
    loop {
        s.obstacles = known.iter().map(|&j| sc.obstacles[j]).collect();
        let mut problem = CollisionProblem::new(&s)?;
        if let Some((a, acc)) = start {
            problem.continue_from(a, acc);
        }
        let (plan, iterate) = problem.solve(settings);
        let n1 = plan.t.len();
        let ok = plan.status.is_usable() && plan.certificate.certified;
        let newly = |k: usize, it: &Iterate| -> Vec<usize> {
            (0..sc.obstacles.len())
                .filter(|j| !known.contains(j) && sensed(&sc.obstacles[*j], &it.r[k], range))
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
        let p = &seg.plan;
        s.r0 = it.r[k].into();
        s.v0 = it.v[k].into();
        s.phi0 = std::array::from_fn(|i| p.outputs[i].phi[k]);
        s.omega0 = std::array::from_fn(|i| p.outputs[i].omega[k]);
        s.intervals = n1 - 1 - k;
        s.t_final = p.t[n1 - 1] - p.t[k];
        start = Some((it.alpha[k], it.a[k]));
        t_start += p.t[k];
        segments.push(seg);
    }
}

/// The flown reference of a receding-horizon run as one plan on the mission clock: each
/// segment up to its switch knot. Certified when every segment was; margins are the least
/// over segments; iterations, solve time and cost are summed over the plans.
pub fn stitch(segments: &[Segment]) -> Option<Plan> {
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
                None => out.certificate.margins.push((name.clone(), *m)),
            }
        }
        if !(s.plan.status.is_usable() && s.plan.certificate.certified) {
            out.status = s.plan.status.clone();
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::shipped;

    fn problem(name: &str) -> CollisionProblem {
        CollisionProblem::new(&shipped(name).collision.unwrap()).unwrap()
    }

    /// The look-ahead stop keeps its promise: the subproblem linearised about the returned
    /// plan — even with the largest trust region — predicts a merit gain within the cost
    /// tolerance, so the solve it skipped would have stopped the SCP too.
    #[test]
    fn the_look_ahead_stop_leaves_no_more_than_the_tolerance_to_gain() {
        let mut p = problem("collision-dtmpc.toml");
        let settings = ScpSettings::default();
        let (plan, solved) = p.solve(&settings);
        assert_eq!(plan.status, PlanStatus::Solved);
        let it = solved.unwrap();
        let p = problem("collision-dtmpc.toml");
        let (phi, omega) = p.propagate(&it);
        let merit = p.cost(&it) + PENALTY * p.violation_sum(&it, &phi, &omega);
        // The next subproblem, even with the largest trust region.
        let sp = p
            .subproblem(&it, &phi, &omega, settings.trust_region)
            .unwrap();
        let x = sp.solve_to(settings.solver_tolerance).unwrap().x;
        let gain = merit - p.model_merit(&x);
        println!("merit {merit}, the next model promises {gain}");
        assert!(gain <= settings.cost_tol * merit, "gain {gain} of {merit}");
    }

    /// Within a vanishing trust region the convex model can gain no more than first order
    /// in the radius: its predicted merit must match the true merit (cost + penalised
    /// violations of the re-propagated tube) at its own linearisation point, for an
    /// iterate with violations (the straight line) and for the solution. The tolerance is
    /// Clarabel's accuracy: its interior-point solution meets actuator slacks of ~1e-4 only
    /// to ~1e-5 each (2.4e-4 of the merit in all, measured); a row stated differently from
    /// `node_violations` shows up at the percent level.
    #[test]
    fn the_convex_model_matches_the_true_merit_at_its_linearisation_point() {
        let mut p = problem("collision-dtmpc.toml");
        let guess = p.initial_guess();
        let (_, solved) = p.solve(&ScpSettings::default());
        let p = problem("collision-dtmpc.toml");
        for (name, it) in [("initial guess", guess), ("solution", solved.unwrap())] {
            let (phi, omega) = p.propagate(&it);
            let truth = p.cost(&it) + PENALTY * p.violation_sum(&it, &phi, &omega);
            let sp = p.subproblem(&it, &phi, &omega, 1e-7).unwrap();
            let x = sp.solve_to(1e-9).unwrap().x;
            let model = p.model_merit(&x);
            assert!(
                (model - truth).abs() <= 1e-3 * truth,
                "{name}: model {model} against true merit {truth}"
            );
        }
    }
}
