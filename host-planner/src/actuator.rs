//! A sound bound of the boundary-layer controller's command over a tube, for any
//! [`Model`]: the actuator constraint `|u| ≤ u_max` of a plan (SPEC §4, Corollary 2) stated
//! for the whole command, feedforward and feedback together.
//!
//! Derivation. The controller ([`firmware_core::boundary_layer::BoundaryLayerController`])
//! commands `B̂(x) u = v` with
//!
//! ```text
//! v = −F̂(x) + ÿ* − λ ė − K ∘ sat(s/Φ),   K = max(0, Δ_F(x) + D + η − Φ̇),
//! Φ̇ = −α Φ + Δ_F(x*) + D + η   (no input-gain uncertainty),
//! ```
//!
//! so `0 ≤ K ≤ Δ_F(x) + α Φ` (as `Δ_F(x*) ≥ 0`); with an uncertain input gain `Δ_B`,
//! `K = (I − Δ_B)⁻¹[Δ_F(x) + Δ_B|ÿ_r − F̂(x)| + D + η − Φ̇]⁺` and `Φ̇ ≥ −αΦ + D + η`, so
//! `0 ≤ K ≤ (I − Δ_B)⁻¹(Δ_F(x) + Δ_B|ÿ_r − F̂(x)| + αΦ)` ((3.23) with the corrected gain of
//! [`firmware_core::boundary_layer`]). Inside the tube `|s| ≤ Φ`, `|ỹ| ≤ Ω`, hence
//! `|ė| = |s − λỹ| ≤ Φ + λΩ`, and the state lies in the box `|y| ≤ |y*| + Ω`,
//! `|ẏ| ≤ |ẏ*| + Φ + λΩ`. Over that box the model's magnitude bounds give `|φ(x)| ≤ φ̄`,
//! `|F0(x)| ≤ F̄0` and `|B̂(x)⁻¹| ≤ B̄` (element-wise), so `|F̂(x)| ≤ F̄0 + φ̄ |θ̂|`,
//! `Δ_F(x) ≤ φ̄ θ̃` and
//!
//! ```text
//! |u| ≤ B̄ ( F̄0 + φ̄ (|θ̂| + θ̃) + |ÿ*| + λ (Φ + λΩ) + α Φ )      (element-wise).
//! ```
//!
//! With `Δ_B`, `|ÿ_r − F̂(x)| ≤ c := F̄0 + φ̄|θ̂| + |ÿ*| + λ(Φ + λΩ)`, and
//!
//! ```text
//! |u| ≤ B̄ ( c + (I − Δ_B)⁻¹ (φ̄ θ̃ + Δ_B c + α Φ) ),
//! ```
//!
//! the bound above when `Δ_B = 0`. The bound holds for every `θ` in the box and every state
//! in the tube; it is an upper bound of `|u*| + ū_fb` of SPEC §4 (it bounds the
//! feedforward's drift with the same box).
//!
//! Its premise is that the controller's `Φ` is within the planned one. The node propagates
//! `Φ` itself; in a period whose held-command excess `E` is positive
//! ([`firmware_core::tube::hold_excess`], counted in `held_excess_periods`) its `Φ` grows by
//! `E` beyond the plan's, the `αΦ` term with it, and the node reports its tube uncertified
//! until the next plan (`TubeUncertified`). Choose the control period so that `E = 0`
//! (`docs/your-own-system.md`, section 0).

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, Uncertainty};
use firmware_core::reference::ReferenceBounds;
use nalgebra::SVector;

/// The element-wise bound of `|u|` above for a reference within `bounds`, a tube of at most
/// `phi`, `omega` and a bandwidth of at most `alpha` (all per output), with the slope `λ` of
/// `gains`; with an uncertain input gain `Δ_B` the robust gain's bound of the module docs.
/// `None` when the model gives no `|B̂⁻¹|` bound ([`Model::input_inverse_bound`]).
pub fn command_bound<const M: usize, const P: usize>(
    model: &impl Model<f64, M, P>,
    unc: &Uncertainty<f64, M, P>,
    gains: &SlidingGains<f64, M>,
    bounds: &ReferenceBounds<f64, M>,
    (phi, omega, alpha): (&SVector<f64, M>, &SVector<f64, M>, &SVector<f64, M>),
) -> Option<SVector<f64, M>> {
    let lambda = gains.lambda();
    let e_rate = phi + lambda.component_mul(omega);
    let y_abs = bounds.y_abs + omega;
    let ydot_abs = bounds.ydot_abs + e_rate;
    let b_inv = model.input_inverse_bound(&y_abs, &ydot_abs)?;
    let phi_abs = model.regressor_magnitude_bound(&y_abs, &ydot_abs);
    let theta = &unc.theta;
    // |F̂(x)| ≤ F̄ and |ÿ_r − F̂(x)| ≤ F̄ + |ÿ*| + λ(Φ + λΩ) =: c over the tube.
    let f_hat =
        model.known_part_magnitude_bound(&y_abs, &ydot_abs) + phi_abs * theta.estimate().abs();
    let c = f_hat + bounds.yddot_abs + lambda.component_mul(&e_rate);
    // K ≤ (I − Δ_B)⁻¹ (φ̄θ̃ + Δ_B c + αΦ).
    let forcing = phi_abs * theta.half_width() + alpha.component_mul(phi);
    let gain = if unc.has_input_gain_uncertainty() {
        (nalgebra::SMatrix::<f64, M, M>::identity() - unc.input_gain).try_inverse()?
            * (forcing + unc.input_gain * c)
    } else {
        forcing
    };
    Some(b_inv.abs() * (c + gain))
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_core::boundary_layer::BoundaryLayerController;
    use firmware_core::model::{OutputState, ParamBox};
    use firmware_core::models::WingRock;
    use firmware_core::reference::Reference;
    use nalgebra::{Vector1, Vector4};
    use rand::{Rng, SeedableRng};

    /// The bound holds for the controller's actual command: wing rock, random references,
    /// tubes, bandwidths, states inside the tube and parameter boxes (seeded), with `Φ̇`
    /// from the reference's own forcing as the node computes it; half the cases with an
    /// uncertain input gain `Δ_B ∈ [0, 0.5)`.
    #[test]
    fn the_command_bound_holds_for_commands_inside_the_tube() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
        let (mut worst, mut worst_gain) = (0.0f64, 0.0f64);
        for case in 0..20_000 {
            let lo = Vector4::new(-35.0, 1.0, -7.0, 0.05);
            let hi = lo + Vector4::from_fn(|_, _| rng.random_range(0.01..4.0));
            let delta_b = if case % 2 == 0 {
                0.0
            } else {
                rng.random_range(0.0..0.5)
            };
            let unc = Uncertainty::with_input_gain(
                ParamBox::new(lo, hi).unwrap(),
                Vector1::new(1.0),
                nalgebra::SMatrix::<f64, 1, 1>::new(delta_b),
            )
            .unwrap();
            let gains = SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap();
            let r = Reference {
                y: Vector1::new(rng.random_range(-1.0..1.0)),
                ydot: Vector1::new(rng.random_range(-3.0..3.0)),
                yddot: Vector1::new(rng.random_range(-10.0..10.0)),
            };
            let bounds = ReferenceBounds {
                y_abs: r.y.abs(),
                ydot_abs: r.ydot.abs(),
                yddot_abs: r.yddot.abs(),
                yddot_change: Vector1::zeros(),
            };
            let phi = Vector1::new(rng.random_range(0.01..1.0));
            let omega = Vector1::new(rng.random_range(0.0..0.5));
            let alpha = Vector1::new(rng.random_range(1.0..12.0));
            // A state inside the tube: |ỹ| ≤ Ω, |s| ≤ Φ.
            let e = rng.random_range(-1.0..=1.0) * omega.x;
            let s = rng.random_range(-1.0..=1.0) * phi.x;
            let x = OutputState::new(r.y + Vector1::new(e), r.ydot + Vector1::new(s - 2.0 * e));
            let ctl = BoundaryLayerController::new(gains);
            let u = ctl
                .command(&WingRock, &unc, &x, &r, &phi, &alpha)
                .unwrap()
                .u;
            let bound =
                command_bound(&WingRock, &unc, &gains, &bounds, (&phi, &omega, &alpha)).unwrap();
            assert!(u.x.abs() <= bound.x * (1.0 + 1e-12), "{u} > {bound}");
            if delta_b > 0.0 {
                worst_gain = worst_gain.max(u.x.abs() / bound.x);
            } else {
                worst = worst.max(u.x.abs() / bound.x);
            }
        }
        println!("largest |u| / bound = {worst:.3}, with an uncertain input gain {worst_gain:.3}");
        assert!(worst > 0.5, "the bound is needlessly loose: {worst}");
        assert!(
            worst_gain > 0.5,
            "the bound is needlessly loose with Δ_B: {worst_gain}"
        );
    }

    /// Without a `|B̂⁻¹|` bound from the model there is no bound; with an uncertain input
    /// gain there is one, larger than with the gain known.
    #[test]
    fn a_model_without_an_input_bound_gets_none() {
        struct NoBound;
        impl Model<f64, 1, 4> for NoBound {
            fn known_part(&self, x: &OutputState<f64, 1>) -> Vector1<f64> {
                WingRock.known_part(x)
            }
            fn regressor(&self, x: &OutputState<f64, 1>) -> nalgebra::SMatrix<f64, 1, 4> {
                WingRock.regressor(x)
            }
            fn regressor_magnitude_bound(
                &self,
                y: &Vector1<f64>,
                v: &Vector1<f64>,
            ) -> nalgebra::SMatrix<f64, 1, 4> {
                Model::<f64, 1, 4>::regressor_magnitude_bound(&WingRock, y, v)
            }
            fn known_part_magnitude_bound(
                &self,
                y: &Vector1<f64>,
                v: &Vector1<f64>,
            ) -> Vector1<f64> {
                Model::<f64, 1, 4>::known_part_magnitude_bound(&WingRock, y, v)
            }
            fn regressor_rate_bound(
                &self,
                y: &Vector1<f64>,
                v: &Vector1<f64>,
                a: &Vector1<f64>,
            ) -> nalgebra::SMatrix<f64, 1, 4> {
                Model::<f64, 1, 4>::regressor_rate_bound(&WingRock, y, v, a)
            }
            fn known_part_rate_bound(
                &self,
                y: &Vector1<f64>,
                v: &Vector1<f64>,
                a: &Vector1<f64>,
            ) -> Vector1<f64> {
                Model::<f64, 1, 4>::known_part_rate_bound(&WingRock, y, v, a)
            }
            fn input_matrix(&self, x: &OutputState<f64, 1>) -> nalgebra::SMatrix<f64, 1, 1> {
                Model::<f64, 1, 4>::input_matrix(&WingRock, x)
            }
            fn solve_input(
                &self,
                x: &OutputState<f64, 1>,
                v: &Vector1<f64>,
            ) -> Option<Vector1<f64>> {
                Model::<f64, 1, 4>::solve_input(&WingRock, x, v)
            }
        }
        let unc = Uncertainty::new(
            ParamBox::new(Vector4::repeat(0.0), Vector4::repeat(1.0)).unwrap(),
            Vector1::new(1.0),
        )
        .unwrap();
        let b = ReferenceBounds {
            y_abs: Vector1::new(0.1),
            ydot_abs: Vector1::new(0.1),
            yddot_abs: Vector1::new(0.1),
            yddot_change: Vector1::zeros(),
        };
        let one = Vector1::new(1.0);
        let gains = SlidingGains::new(one, one).unwrap();
        assert!(command_bound(&NoBound, &unc, &gains, &b, (&one, &one, &one)).is_none());
        assert!(command_bound(&WingRock, &unc, &gains, &b, (&one, &one, &one)).is_some());
        let gain = Uncertainty::with_input_gain(
            unc.theta,
            unc.disturbance,
            nalgebra::SMatrix::<f64, 1, 1>::new(0.1),
        )
        .unwrap();
        let known = command_bound(&WingRock, &unc, &gains, &b, (&one, &one, &one)).unwrap();
        let uncertain = command_bound(&WingRock, &gain, &gains, &b, (&one, &one, &one)).unwrap();
        assert!(uncertain.x > known.x, "{uncertain} vs {known}");
    }
}
