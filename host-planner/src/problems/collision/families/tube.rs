//! The tube (thesis (3.22), (3.24), (3.25); SPEC §3's sound discrete step), per output:
//!
//! ```text
//! w_k      = Δ_F(x*_k) + Δ_B q_k + D + η,   q_k ≥ |u*_k|          (forcing; q only with Δ_B ≠ 0)
//! Φ_{k+1} ≥ f(Φ_k, α_j, w_l),  j, l ∈ {k, k+1},  f(x, a, w) = e^{−aΔt}x + w(1 − e^{−aΔt})/a
//! Ω_{k+1} ≥ e^{−λΔt} Ω_k + (1 − e^{−λΔt})/λ · Φ_j,  j ∈ {k, k+1}
//! Φ_0, Ω_0 given.
//! ```
//!
//! `f` decreases in `a` and increases in `x` and `w`, so the four corners bound the sound
//! step with `α_min` and the larger forcing; it is linearised in `(Φ_k, α)` about the
//! iterate and exact in `w`. `Δ_F` is linearised in `(v, m)` with `m ≥ |v|`
//! ([`super::speed`]): exact at the kink `v_i = 0`. [`propagate`] is the same step on the
//! plan grid, exactly, for the SCP's merit.

use super::Rows;
use crate::problems::collision::{iterate::Iterate, CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use crate::scp::exponential_step;
use crate::subproblem::{Linear, Subproblem};

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> Rows<'_, Mo, M, P> {
    /// The forcing rows (and the command magnitudes with input-gain uncertainty), the steps of
    /// `Φ` and `Ω` over every interval, and the initial tube.
    pub(in crate::problems::collision) fn tube(&self, sp: &mut Subproblem) {
        let c = self;
        forcing(c, sp);
        steps(c, sp);
        let p = c.p;
        for i in 0..M {
            sp.equal(vec![(c.lay.phi(0, i), 1.0)], p.phi0[i]);
            sp.equal(vec![(c.lay.omega(0, i), 1.0)], p.omega0[i]);
        }
    }
}

/// `w = Δ_F(v, m) + Δ_B q + D + η` linearised in `(v, m)`; with input-gain uncertainty
/// `q ≥ ±u* = ±(e − c₀)` (exact at the optimum: `q` only raises the forcing).
fn forcing<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    c: &Rows<'_, Mo, M, P>,
    sp: &mut Subproblem,
) {
    let (p, it, lay) = (c.p, c.it, c.lay);
    let offset = p.model.effort_offset();
    for k in 0..c.knots() {
        for i in 0..M {
            let v = &it.v[k];
            let (g0, grad, grad_m) = p.model_error(&it.r[k], v, v[i].abs(), i);
            let mut form: Linear = vec![(lay.forcing(k, i), 1.0), (lay.speed(k, i), -grad_m)];
            let mut rhs = g0 + p.unc.disturbance[i] + p.gains.eta()[i] - grad_m * v[i].abs();
            for j in 0..M {
                form.push((lay.velocity(k, j), -grad[j]));
                rhs -= grad[j] * v[j];
            }
            if lay.has_command_magnitude() {
                for j in 0..M {
                    form.push((lay.command_magnitude(k, j), -p.unc.input_gain[(i, j)]));
                }
            } else if p.unc.has_input_gain_uncertainty() {
                // Constant uncertainty: Δ_B times the bound of |u*| (no variable).
                rhs += (p.unc.input_gain * (V::<M>::repeat(p.sc.u_max) + offset.abs()))[i];
            }
            sp.equal(form, rhs);
            if lay.has_command_magnitude() {
                for sign in [1.0, -1.0] {
                    sp.at_most(
                        vec![
                            (lay.effort(k, i), sign),
                            (lay.command_magnitude(k, i), -1.0),
                        ],
                        sign * offset[i],
                    );
                }
            }
        }
    }
}

/// The sound steps of `Φ` (four corners) and `Ω` (two) over every interval.
fn steps<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize>(
    c: &Rows<'_, Mo, M, P>,
    sp: &mut Subproblem,
) {
    let (it, lay, dt) = (c.it, c.lay, c.it.dt);
    let (phi, omega) = (c.phi, c.omega);
    for k in 0..c.knots() - 1 {
        for i in 0..M {
            let lam = c.p.gains.lambda()[i];
            let (el, gl) = ((-lam * dt).exp(), -(-lam * dt).exp_m1() / lam);
            for ka in [k, k + 1] {
                for kw in [k, k + 1] {
                    let wbar = c.forcing[kw][i];
                    let abar = it.alpha[ka][i];
                    let (f, fx, fa) = exponential_step(phi[k][i], abar, wbar, dt);
                    let fw = -(-abar * dt).exp_m1() / abar;
                    // ∂f/∂Δt = e^{−αΔt}(w − αΦ).
                    let ft = (-abar * dt).exp() * (wbar - abar * phi[k][i]);
                    let (form, rhs) = c.with_time(
                        k,
                        vec![
                            (lay.phi(k + 1, i), -1.0),
                            (lay.phi(k, i), fx),
                            (lay.alpha(ka, i), fa),
                            (lay.forcing(kw, i), fw),
                        ],
                        -f + fx * phi[k][i] + fa * abar + fw * wbar,
                        ft,
                    );
                    sp.at_most(form, rhs);
                }
            }
            for j in [k, k + 1] {
                // ∂/∂Δt of e^{−λΔt}Ω_k + (1 − e^{−λΔt})/λ Φ_j = e^{−λΔt}(Φ_j − λΩ_k).
                let (form, rhs) = c.with_time(
                    k,
                    vec![
                        (lay.omega(k + 1, i), -1.0),
                        (lay.omega(k, i), el),
                        (lay.phi(j, i), gl),
                    ],
                    0.0,
                    el * (phi[j][i] - lam * omega[k][i]),
                );
                sp.at_most(form, rhs);
            }
        }
    }
}

/// Plan-grid propagation of `(Φ, Ω)` along an iterate: the sound step with the least
/// bandwidth and the larger forcing of each interval's two knots.
pub(in crate::problems::collision) fn propagate<
    Mo: TrajectoryModel<M, P>,
    const M: usize,
    const P: usize,
>(
    p: &CollisionProblem<Mo, M, P>,
    it: &Iterate<M>,
) -> (Vec<V<M>>, Vec<V<M>>) {
    let (mut phi, mut omega) = (vec![p.phi0], vec![p.omega0]);
    let dt = it.dt;
    let lam = p.gains.lambda();
    let el = lam.map(|l| (-l * dt).exp());
    let gl = lam.map(|l| -(-l * dt).exp_m1() / l);
    let forcing: Vec<V<M>> = (0..it.r.len())
        .map(|k| p.forcing(&it.r[k], &it.v[k], &it.a[k]))
        .collect();
    for k in 0..it.r.len() - 1 {
        let w = forcing[k].zip_map(&forcing[k + 1], f64::max);
        let a = it.alpha[k].zip_map(&it.alpha[k + 1], f64::min);
        let next = V::<M>::from_fn(|i, _| exponential_step(phi[k][i], a[i], w[i], dt).0);
        omega
            .push(omega[k].component_mul(&el) + phi[k].zip_map(&next, f64::max).component_mul(&gl));
        phi.push(next);
    }
    (phi, omega)
}
