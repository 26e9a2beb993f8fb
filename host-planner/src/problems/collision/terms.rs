//! What the rows need from the model (SPEC §1–§4), evaluated at a knot: the effort `e` and
//! the command `u*`, the tube's forcing `w` and the feedback bound `ū_fb`, with the
//! derivatives the subproblem linearises. The input-gain uncertainty `Δ_B` enters the
//! forcing and `ū_fb` exactly as it enters the controller of
//! [`firmware_core::boundary_layer`] (its `(I − Δ_B)⁻¹` gain).

use super::{CollisionProblem, V};
use crate::problems::trajectory_model::TrajectoryModel;
use nalgebra::DMatrix;

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionProblem<Mo, M, P> {
    /// The model-error part of the forcing on an axis at knot position `r`, velocity `v` and
    /// speed magnitude `m ≥ |v_i|`, with its gradients in `v` and in `m`
    /// ([`TrajectoryModel::model_error`]; with constant uncertainty the bound over the speed
    /// box, without gradient).
    pub(super) fn model_error(&self, r: &V<M>, v: &V<M>, m: f64, axis: usize) -> (f64, V<M>, f64) {
        match self.model_error_bound {
            Some(bound) => (bound[axis], V::zeros(), 0.0),
            None => self.model.model_error(&self.unc.theta, r, v, m, axis),
        }
    }

    /// The effort `e = a + c(x)` ([`TrajectoryModel::effort_drift`]; drag: the net command
    /// `u + g = a + Ĉ‖v‖v`).
    pub(super) fn effort(&self, a: &V<M>, r: &V<M>, v: &V<M>) -> V<M> {
        a + self.model.effort_drift(&self.unc.theta, r, v)
    }

    /// The feedforward command `u* = B̂⁻¹(ÿ* − F̂(x*)) = e − c₀`
    /// ([`TrajectoryModel::effort_offset`]).
    pub(super) fn command(&self, e: &V<M>) -> V<M> {
        e - self.model.effort_offset()
    }

    /// `|u*|` as the forcing sees it: at the knot's command, or with constant uncertainty
    /// its bound over the actuator limit, `u_max + |c₀|` on every axis.
    fn command_magnitude(&self, a: &V<M>, r: &V<M>, v: &V<M>) -> V<M> {
        match self.model_error_bound {
            Some(_) => V::repeat(self.sc.u_max) + self.model.effort_offset().abs(),
            None => self.command(&self.effort(a, r, v)).abs(),
        }
    }

    /// The forcing `w(x*) = Δ_F(x*) + Δ_B |u*| + D + η` (SPEC §2, (3.22)/(3.24); with
    /// `B̂ = I`, `−F̂(x*) + ÿ* = u*`) at a knot `(r, v, a)`.
    pub(super) fn forcing(&self, r: &V<M>, v: &V<M>, a: &V<M>) -> V<M> {
        let gain = self.unc.input_gain * self.command_magnitude(a, r, v);
        V::from_fn(|i, _| {
            self.model_error(r, v, v[i].abs(), i).0
                + gain[i]
                + self.unc.disturbance[i]
                + self.gains.eta()[i]
        })
    }

    /// Sound bound `ū_fb ≥ ‖u − u*‖` of the feedback part of the command over the tube (SPEC
    /// §4), at a reference state `x* = (r, v)` with bandwidth `α` and tube `Φ`, `Ω`:
    /// `‖b‖` with the per-axis terms of SPEC §4 (each axis's `|ΔF̂| + [ΔΔ_F]⁺` drift
    /// variation, the gain terms and, with `Δ_B`, the `(I − Δ_B)⁻¹` gain).
    pub fn feedback_bound(
        &self,
        r: &V<M>,
        v: &V<M>,
        phi: &V<M>,
        omega: &V<M>,
        alpha: &V<M>,
    ) -> f64 {
        self.feedback_terms(r, v, &v.abs(), phi, omega, alpha)
            .norm()
    }

    /// The per-axis terms `b` of [`Self::feedback_bound`], with `m ≥ |v*|` given separately
    /// (the subproblem's speed magnitudes).
    ///
    /// Derivation. With `B̂ = I` the controller's command
    /// ([`firmware_core::boundary_layer::BoundaryLayerController::command`]) differs from the
    /// feedforward `u* = ÿ* − F̂(x*)` by `u − u* = −(F̂(x) − F̂(x*)) − λė − K ∘ sat(s/Φ)`, with
    /// `K = (I − Δ_B)⁻¹ ρ⁺` and
    ///
    /// ```text
    /// ρ = Δ_F(x) − Δ_F(x*) + Δ_B (|ÿ_r − F̂(x)| − |ÿ* − F̂(x*)|) + αΦ       (Φ̇ of (3.24)).
    /// ```
    ///
    /// Inside the tube `|s_i| ≤ Φ_i`, `|ỹ_i| ≤ Ω_i`, so `|ė_i| ≤ ε_i := Φ_i + λΩ_i`
    /// (`ė = s − λỹ`) and the position error is within `Ω`. Let `V` bound the drift's
    /// variation ([`TrajectoryModel::drift_variation`]: `V ≥ |F̂(x) − F̂(x*)| +
    /// [Δ_F(x) − Δ_F(x*)]⁺`, so `V` bounds each part). The triangle inequality gives
    /// `|ÿ_r − F̂(x)| − |ÿ* − F̂(x*)| ≤ λε + V`, so `ρ⁺ ≤ V + Δ_B(V + λε) + αΦ`; with
    /// `G = (I − Δ_B)⁻¹ = Σ Δ_Bᵏ ≥ I` (element-wise non-negative),
    ///
    /// ```text
    /// |u − u*| ≤ V + λε + K ≤ b := λε + G (V + αΦ + Δ_B (V + λε)),
    /// ```
    ///
    /// because `V ≤ GV`. With `Δ_B = 0`, `b = V + λε + αΦ`.
    pub(super) fn feedback_terms(
        &self,
        r: &V<M>,
        v: &V<M>,
        m: &V<M>,
        phi: &V<M>,
        omega: &V<M>,
        alpha: &V<M>,
    ) -> V<M> {
        let lam = self.gains.lambda();
        let ev = phi + lam.component_mul(omega);
        let variation = self
            .model
            .drift_variation(&self.unc.theta, (r, v), m, omega, &ev);
        let gain = variation + alpha.component_mul(phi);
        let slope = lam.component_mul(&ev);
        if self.unc.has_input_gain_uncertainty() {
            slope + self.gain_inverse * (gain + self.unc.input_gain * (variation + slope))
        } else {
            slope + gain
        }
    }

    /// The columns of the feedback terms' arguments, `(v, m, Φ, Ω, α)` (`5M`), that axis
    /// `i`'s term depends on: every `v`, `Φ`, `Ω`; `m_j` and `α_j` of its own axis, and of
    /// the axes the input-gain coupling `G` reaches.
    pub(super) fn feedback_dependence(&self, i: usize, j: usize) -> bool {
        let axis = j % M;
        match j / M {
            1 | 4 => axis == i || self.gain_inverse[(i, axis)] != 0.0,
            _ => true,
        }
    }

    /// Values and central-difference gradients of the feedback terms w.r.t. the `5M` knot
    /// variables `(v, m, Φ, Ω, α)` (row `i`: axis `i`'s term), at `m = |v|` and the knot
    /// position `r` (not linearised, [`crate::problems::trajectory_model`]).
    pub(super) fn feedback_linearisation(
        &self,
        r: &V<M>,
        v: &V<M>,
        phi: &V<M>,
        omega: &V<M>,
        alpha: &V<M>,
    ) -> (V<M>, DMatrix<f64>) {
        let m = v.abs();
        let base = self.feedback_terms(r, v, &m, phi, omega, alpha);
        let x: Vec<f64> = [v, &m, phi, omega, alpha]
            .iter()
            .flat_map(|p| p.iter().copied())
            .collect();
        let mut grad = DMatrix::zeros(M, 5 * M);
        for j in 0..5 * M {
            let h = 1e-6 * (1.0 + x[j].abs());
            let eval = |d: f64| {
                let mut y = x.clone();
                y[j] += d;
                let f = |o: usize| V::<M>::from_fn(|i, _| y[o * M + i]);
                self.feedback_terms(r, &f(0), &f(1), &f(2), &f(3), &f(4))
            };
            let g = (eval(h) - eval(-h)) / (2.0 * h);
            grad.set_column(j, &g);
        }
        (base, grad)
    }
}
