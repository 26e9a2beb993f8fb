//! What the trajectory-and-tube planner ([`super::collision`], thesis Problems 6 and 9, SPEC
//! §4–§5) needs from a model beyond the node's [`Model`]: its model error, its effort and a
//! bound of its drift's variation over a tube, each with the derivatives the SCP linearises.
//!
//! The planner's class of systems: `M` outputs `y = r ∈ ℝ^M` (positions in the space of
//! the obstacles; `M = 1, 2, 3`) with `ÿ = F0(x) + φ(x)ᵀθ + B u + d`, `x = (r, ṙ)`, `θ` in a
//! box, a **unit nominal input gain** `B̂ = I` (the planner's rows state `u* = ÿ* − F̂(x*)`)
//! that may be uncertain, `B = (I + B̃)`, `|B̃| ≤ Δ_B` (the problem's `Δ_B`, SPEC §1), and `P`
//! parameters. The drag double integrator ([`Drag`], in two or three outputs) is one
//! instance, with analytic forms; any other model implements
//! [`TrajectoryModel::drift_variation`] (the one bound the planner cannot derive from
//! [`Model`]) and takes the defaults for the rest.
//!
//! # Derivatives: central differences
//!
//! The defaults differentiate the model's own functions by central differences with the step
//! `h = 10⁻⁶ (1 + |x_j|)`: the truncation error is `h²/6 · |f'''|` and the rounding error
//! about `ε|f|/h` (`ε = 2.2·10⁻¹⁶`), so about `10⁻¹⁰` relative for a model whose third
//! derivatives are of the order of its values. That is far below what matters to an SCP
//! step: a linearisation only has to be good within the trust region, the step is accepted
//! on the *true* merit (evaluated with the model's exact functions), and the plan is
//! certified on the fine grid with the exact functions too ([`crate::certify`]). So a
//! derivative error can cost SCP iterations but never soundness. Central differences need
//! nothing from the user; forward-mode automatic differentiation would need every model
//! written generically over a dual-number type, which the node's [`Model`] (generic over
//! [`firmware_core::real::Real`], `f32`/`f64`) is not, and a new dependency for a benefit
//! (exact derivatives) that the SCP cannot use. The drag model keeps its analytic forms
//! (the shipped plans are bit for bit those before this trait).
//!
//! # Position dependence
//!
//! A model may depend on the position `r` (its functions take it); the planner evaluates
//! such terms at the iterate's positions and linearises them in the velocity only. Steps are
//! still accepted on the true merit and the plan is certified exactly, so this costs only SCP
//! iterations when the position dependence is strong.

use firmware_core::model::{model_error_bound, nominal_drift, Model, OutputState, ParamBox};
use firmware_core::models::Drag;
use nalgebra::{SMatrix, SVector};

type V<const M: usize> = SVector<f64, M>;

/// The central-difference step for a variable of value `x` (see the module docs).
fn step(x: f64) -> f64 {
    1e-6 * (1.0 + x.abs())
}

/// A model the trajectory-and-tube planner can plan (module docs: `M` position outputs,
/// unit nominal input gain). `theta` is the plan's parameter box `Θ` (estimate `θ̂`, half
/// width `θ̃`).
pub trait TrajectoryModel<const M: usize, const P: usize>:
    Model<f64, M, P> + Clone + core::fmt::Debug
{
    /// The model error `Δ_F,i(x) = |φ_i(x)| θ̃` of output `axis` (SPEC §1) at position `r`,
    /// velocity `v`, given `m ≥ |v_axis|` (the planner's speed-magnitude variable, which the
    /// planner drives to `|v_axis|`), with its gradients in `v` and in `m`.
    ///
    /// A model whose error grows with `|v_axis|` may route that through `m` (exact at the
    /// kink `v_axis = 0`, as the drag model does); it must then be non-decreasing in `m`.
    /// Default: [`model_error_bound`] at `(r, v)`, `m` unused, the `v`-gradient by central
    /// differences.
    fn model_error(
        &self,
        theta: &ParamBox<f64, P>,
        r: &V<M>,
        v: &V<M>,
        m: f64,
        axis: usize,
    ) -> (f64, V<M>, f64) {
        let _ = m;
        let at = |v: &V<M>| model_error_bound(self, &OutputState::new(*r, *v), theta)[axis];
        let grad = V::<M>::from_fn(|j, _| {
            let h = step(v[j]);
            let mut hi = *v;
            let mut lo = *v;
            hi[j] += h;
            lo[j] -= h;
            (at(&hi) - at(&lo)) / (2.0 * h)
        });
        (at(v), grad, 0.0)
    }

    /// A bound of `Δ_F,i(x)` over every state with `|ṙ_j| ≤ speed_max` (every `j`, any
    /// position): the constant-uncertainty variant of the problem
    /// ([`crate::scenario::UncertaintyKind::Constant`], thesis Fig. 4-2). `None` (the
    /// default) says the model gives none, and the planner refuses that variant.
    fn model_error_over_speeds(&self, theta: &ParamBox<f64, P>, speed_max: f64) -> Option<V<M>> {
        let _ = (theta, speed_max);
        None
    }

    /// The effort's drift `c(x)`: the planner's effort is `e = ÿ* + c(x*)`, the quantity its
    /// cost weighs (`Q‖e‖²`) and its actuator limit bounds (`‖e‖ + ū_fb ≤ u_max`). Default:
    /// `−F̂(x)`, so that `e = u*` ([`nominal_drift`]).
    fn effort_drift(&self, theta: &ParamBox<f64, P>, r: &V<M>, v: &V<M>) -> V<M> {
        -nominal_drift(self, &OutputState::new(*r, *v), theta)
    }

    /// The affine model `c(r, v) ≈ J v + b` about `v̄` (the planner's effort rows
    /// `e − a − J v = b`): `(J, b)` with `J = ∂c/∂v(v̄)` and `b = c(v̄) − J v̄`. Default:
    /// `J` by central differences of [`Self::effort_drift`].
    fn effort_drift_linearisation(
        &self,
        theta: &ParamBox<f64, P>,
        r: &V<M>,
        v: &V<M>,
    ) -> (SMatrix<f64, M, M>, V<M>) {
        let mut jac = SMatrix::<f64, M, M>::zeros();
        for j in 0..M {
            let h = step(v[j]);
            let mut hi = *v;
            let mut lo = *v;
            hi[j] += h;
            lo[j] -= h;
            let d =
                (self.effort_drift(theta, r, &hi) - self.effort_drift(theta, r, &lo)) / (2.0 * h);
            jac.set_column(j, &d);
        }
        (jac, self.effort_drift(theta, r, v) - jac * v)
    }

    /// The offset `c₀` between the effort and the feedforward command: `u* = e − c₀`, where
    /// `u* = ÿ* − F̂(x*)` (`B̂ = I`). The effort's drift [`Self::effort_drift`] must therefore
    /// be `−F̂(x) + c₀` for a constant `c₀`. Default: `0` (the default effort is the
    /// command).
    fn effort_offset(&self) -> V<M> {
        V::zeros()
    }

    /// A sound bound, per output `i`, of the drift's variation over the tube:
    ///
    /// ```text
    /// |F̂_i(x) − F̂_i(x*)| + Δ_F,i(x) − Δ_F,i(x*)
    /// ```
    ///
    /// for every state `x` with `|r_j − r*_j| ≤ omega_j` and `|ṙ_j − v_j| ≤ velocity_error_j`
    /// (every `j`), where `x* = (r, v)` is the reference state and `m ≥ |v|` the planner's
    /// speed magnitudes (equal to `|v|` at its optimum); where the model error falls
    /// (`Δ_F,i(x) < Δ_F,i(x*)`) the bound must still cover `|F̂_i(x) − F̂_i(x*)|` alone, i.e.
    /// it bounds `|F̂_i(x) − F̂_i(x*)| + [Δ_F,i(x) − Δ_F,i(x*)]⁺`. The planner's bound of the feedback
    /// command is `b_i = (this)_i + λ e_i + α_i Φ_i` with `e = Φ + λΩ`
    /// ([`super::collision::CollisionProblem::feedback_bound`], SPEC §4); the certificate
    /// checks the actuator limit with it, so it must be a bound, not an estimate.
    ///
    /// Output `i`'s value may depend on `m_i` of its own output only, and must be
    /// non-decreasing in `m_i`, `omega` and `velocity_error`. The planner linearises it by
    /// central differences. For a drift Lipschitz in the velocity with constants `L_ij`, a
    /// bound is `Σ_j L_ij velocity_error_j` (plus the position terms); the drag model's
    /// derivation is in [`crate::firmware_core::models::Drag3d`]'s implementation.
    fn drift_variation(
        &self,
        theta: &ParamBox<f64, P>,
        reference: (&V<M>, &V<M>),
        m: &V<M>,
        omega: &V<M>,
        velocity_error: &V<M>,
    ) -> V<M>;
}

/// Smoothing of `‖v‖` in the drag model's error (m/s): `‖v‖ ≤ √(‖v‖² + ε²)`, so that its
/// gradient exists at rest. (`|v_i|` needs none: it enters through `m_i ≥ |v_i|`, exactly.)
pub const NORM_SMOOTHING: f64 = 1e-3;

/// The drag double integrator `r̈ = g − C_d‖ṙ‖ṙ + u + d` (thesis §4.1) in `M` outputs, with
/// analytic forms. Its effort is the net command `e = u + g = a + Ĉ‖v‖v` (the thrust the
/// actuator limit bounds, SPEC §9.5).
impl<const M: usize> TrajectoryModel<M, 1> for Drag<f64, M> {
    /// `Δ_F,i = θ̃‖v‖m` with the smoothed norm `n = √(‖v‖² + ε²)` (`ε = 10⁻³` m/s): the
    /// forcing grows with `m`, so `m = |v_i|` at the planner's optimum and the kink of
    /// `|v_i|` at 0 (the vertical axis, the turns of a slalom) is modelled exactly instead of
    /// linearised.
    fn model_error(
        &self,
        theta: &ParamBox<f64, 1>,
        _r: &V<M>,
        v: &V<M>,
        m: f64,
        _axis: usize,
    ) -> (f64, V<M>, f64) {
        let c_tilde = theta.half_width()[0];
        let n = (v.norm_squared() + NORM_SMOOTHING * NORM_SMOOTHING).sqrt();
        (c_tilde * n * m, v * (c_tilde * m / n), c_tilde * n)
    }

    /// `θ̃‖v‖|v_i| ≤ θ̃ √M ṙ_max²` over the speed box.
    fn model_error_over_speeds(&self, theta: &ParamBox<f64, 1>, speed_max: f64) -> Option<V<M>> {
        Some(V::<M>::repeat(
            theta.half_width()[0] * (M as f64).sqrt() * speed_max.powi(2),
        ))
    }

    /// `c(v) = Ĉ‖v‖v` (the net command `u + g`).
    fn effort_drift(&self, theta: &ParamBox<f64, 1>, _r: &V<M>, v: &V<M>) -> V<M> {
        v * (theta.estimate()[0] * v.norm())
    }

    /// `J = Ĉ(‖v̄‖I + v̄v̄ᵀ/‖v̄‖)`, `b = Ĉ(‖v̄‖v̄ − J v̄/Ĉ)` (`‖v̄‖` floored at `10⁻⁹`).
    fn effort_drift_linearisation(
        &self,
        theta: &ParamBox<f64, 1>,
        _r: &V<M>,
        vb: &V<M>,
    ) -> (SMatrix<f64, M, M>, V<M>) {
        let c_hat = theta.estimate()[0];
        let nv = vb.norm().max(1e-9);
        let jac = SMatrix::<f64, M, M>::identity() * nv + vb * vb.transpose() / nv;
        let drag = vb * nv;
        (
            SMatrix::<f64, M, M>::from_fn(|i, j| c_hat * jac[(i, j)]),
            V::<M>::from_fn(|i, _| c_hat * (drag[i] - (jac.row(i) * vb).x)),
        )
    }

    /// `u = e − g`: the offset is gravity.
    fn effort_offset(&self) -> V<M> {
        self.gravity
    }

    /// Derivation. `F̂(x) = g − Ĉ‖v‖v`, so the drift varies by `Ĉ(‖v‖v_i − ‖v*‖v*_i)` and
    /// the model error by `θ̃(‖v‖|v_i| − ‖v*‖|v*_i|)`. With `δ = v − v*`, `|δ_i| ≤ e_i` (the
    /// velocity error), every component of `‖v‖v − ‖v*‖v*` splits as
    /// `‖v‖δ_i + (‖v‖ − ‖v*‖)v*_i`, and `‖v‖ ≤ ‖v*‖ + ‖e‖`, `|‖v‖ − ‖v*‖| ≤ ‖δ‖ ≤ ‖e‖`, so
    ///
    /// ```text
    /// |‖v‖v_i − ‖v*‖v*_i| ≤ β_i := (‖v*‖ + ‖e‖) e_i + ‖e‖ |v*_i|,
    /// ```
    ///
    /// and likewise `|‖v‖|v_i| − ‖v*‖|v*_i|| ≤ β_i` (the same split with
    /// `||v_i| − |v*_i|| ≤ |δ_i|`): the variation is at most `(Ĉ + θ̃) β_i` (also where the
    /// model error falls), with `m_i` for `|v*_i|`. No position dependence (`omega` unused). The drift enters once per axis,
    /// through its own component: `‖β‖ ≤ 2(‖v*‖ + ‖e‖)‖e‖`, never looser than the
    /// whole-vector Lipschitz bound `2Ĉ(‖v*‖ + ‖e‖)‖e‖` added once — and tighter than adding
    /// that to every axis, which counted it up to `√M` times.
    fn drift_variation(
        &self,
        theta: &ParamBox<f64, 1>,
        (_r, v): (&V<M>, &V<M>),
        m: &V<M>,
        _omega: &V<M>,
        ev: &V<M>,
    ) -> V<M> {
        let (nv, ne) = (v.norm(), ev.norm());
        let c = theta.estimate()[0] + theta.half_width()[0];
        V::<M>::from_fn(|i, _| c * ((nv + ne) * ev[i] + ne * m[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_core::models::Drag3d;
    use nalgebra::{SMatrix, SVector, Vector1, Vector3 as V3};

    /// The drag model with none of its analytic forms: every method but the drift variation
    /// is the trait's default.
    #[derive(Clone, Debug)]
    struct Defaults(Drag3d<f64>);

    impl Model<f64, 3, 1> for Defaults {
        fn known_part(&self, x: &OutputState<f64, 3>) -> V<3> {
            self.0.known_part(x)
        }
        fn regressor(&self, x: &OutputState<f64, 3>) -> SMatrix<f64, 3, 1> {
            self.0.regressor(x)
        }
        fn regressor_magnitude_bound(&self, y: &V<3>, v: &V<3>) -> SMatrix<f64, 3, 1> {
            self.0.regressor_magnitude_bound(y, v)
        }
        fn known_part_magnitude_bound(&self, y: &V<3>, v: &V<3>) -> V<3> {
            self.0.known_part_magnitude_bound(y, v)
        }
        fn regressor_rate_bound(&self, y: &V<3>, v: &V<3>, a: &V<3>) -> SMatrix<f64, 3, 1> {
            self.0.regressor_rate_bound(y, v, a)
        }
        fn known_part_rate_bound(&self, y: &V<3>, v: &V<3>, a: &V<3>) -> V<3> {
            self.0.known_part_rate_bound(y, v, a)
        }
        fn input_matrix(&self, x: &OutputState<f64, 3>) -> SMatrix<f64, 3, 3> {
            self.0.input_matrix(x)
        }
        fn solve_input(&self, x: &OutputState<f64, 3>, v: &V<3>) -> Option<V<3>> {
            self.0.solve_input(x, v)
        }
    }

    impl TrajectoryModel<3, 1> for Defaults {
        fn drift_variation(
            &self,
            theta: &ParamBox<f64, 1>,
            reference: (&V<3>, &V<3>),
            m: &V<3>,
            omega: &V<3>,
            e: &V<3>,
        ) -> V<3> {
            self.0.drift_variation(theta, reference, m, omega, e)
        }
    }

    /// The central-difference defaults agree with the drag model's analytic forms (the
    /// stated error of the module docs, ~1e-10 relative, with room for the drag model's
    /// norm smoothing of 1e-3 m/s): the model error and its velocity gradient at
    /// `m = |v_i|`, and the effort's Jacobian; the default effort is the command `u*`, the
    /// drag model's the net command `u + g`, so their offsets differ by exactly `g`.
    #[test]
    fn the_central_difference_defaults_agree_with_the_drag_models_analytic_forms() {
        let g = V3::new(0.0, 0.0, -9.8);
        let (drag, plain) = (Drag3d::new(g), Defaults(Drag3d::new(g)));
        let theta = ParamBox::new(Vector1::new(0.05), Vector1::new(0.25)).unwrap();
        let r = V3::new(1.0, 2.0, 3.0);
        let mut worst: f64 = 0.0;
        for v in [
            V3::new(1.0, 0.5, -0.3),
            V3::new(-2.0, 1.5, 0.7),
            V3::new(0.2, -2.4, 1.1),
        ] {
            for i in 0..3 {
                let (a, ga, _) = drag.model_error(&theta, &r, &v, v[i].abs(), i);
                let (b, gb, gm) = plain.model_error(&theta, &r, &v, v[i].abs(), i);
                assert_eq!(gm, 0.0);
                // The smoothing: √(‖v‖² + ε²) − ‖v‖ ≤ ε²/(2‖v‖) ≤ 1e-6 here.
                assert!((a - b).abs() <= 1e-6 * (1.0 + b.abs()), "{a} vs {b}");
                // The drag gradient leaves out ∂m/∂v_i (the planner's m carries it).
                let mut ga = ga;
                ga[i] += drag.model_error(&theta, &r, &v, v[i].abs(), i).2 * v[i].signum();
                worst = worst.max((ga - gb).amax() / (1.0 + gb.amax()));
            }
            let (ja, ba) = drag.effort_drift_linearisation(&theta, &r, &v);
            let (jb, bb) = plain.effort_drift_linearisation(&theta, &r, &v);
            worst = worst.max((ja - jb).amax() / (1.0 + jb.amax()));
            assert!((ba - (bb + g)).amax() <= 1e-8, "{ba} vs {bb}");
            let e: SVector<f64, 3> = V3::new(0.3, -0.2, 9.9);
            assert_eq!(e - drag.effort_offset(), e - g);
            assert_eq!(plain.effort_offset(), V3::zeros());
        }
        println!("largest relative gradient difference {worst:.1e}");
        assert!(worst <= 1e-6, "{worst}");
    }
}
