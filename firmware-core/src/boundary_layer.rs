//! The boundary-layer sliding controller (SPEC §2; thesis (3.3), (3.17), (3.18), (3.22)–(3.24)).
//!
//! Per output, with tracking error `ỹ = y − y*` and `λ > 0`:
//!
//! ```text
//! s    = dỹ/dt + λ ỹ                                   (3.3)
//! ÿ_r  = ÿ* − λ dỹ/dt
//! u    = B̂⁻¹ [ −F̂(x) + ÿ_r − K ∘ sat(s/Φ) ]             (3.17, sign of ÿ_r corrected, SPEC §9.1)
//! Φ̇    = −α Φ + w(x*),  w = Δ_F(x*) + Δ_B |−F̂(x*) + ÿ*| + D + η      (3.22 / 3.24)
//! K    = (I − Δ_B)⁻¹ [ Δ_F(x) + Δ_B |−F̂(x) + ÿ_r| + D + η − Φ̇ ]⁺        (3.18 / 3.23, corrected)
//! ```
//!
//! With `Δ_B = 0`, `K = Δ_F(x) − Δ_F(x*) + α Φ` (3.18 with 3.22), clamped at 0.
//!
//! **Deviation from SPEC §2 and thesis (3.23): `(I − Δ_B)⁻¹`, not `(I + Δ_B)⁻¹`.**
//! With `B = (I + B̃) B̂` and `B̂ u = v`, `ṡ = F̃ + B̃(−F̂ + ÿ_r) − (I + B̃) K ∘ sat + d`.
//! Outside the layer of output `i` the worst case over `|B̃| ≤ Δ_B` is
//! `d|s_i|/dt ≤ Δ_F,i + (Δ_B|−F̂ + ÿ_r|)_i + D_i − K_i + Σ_j Δ_B,ij K_j`, so attractiveness
//! `d|s_i|/dt ≤ Φ̇_i − η_i` needs `(I − Δ_B) K ≥ rhs`. The thesis's `(I + Δ_B)⁻¹` gives a
//! gain *smaller* than the known-gain case and loses the tube when `B̃ = −Δ_B`
//! (test `thesis_input_gain_rule_loses_attractiveness` demonstrates it). We take
//! `K = (I − Δ_B)⁻¹ rhs⁺`, which is `≥ 0` and satisfies `(I − Δ_B)K = rhs⁺ ≥ rhs` because
//! `(I − Δ_B)⁻¹ = Σ Δ_Bᵏ ≥ 0` when every row sum of `Δ_B` is below 1
//! (checked by [`Uncertainty::with_input_gain`]).

use crate::error::{check_finite, check_positive, InputError};
use crate::model::{model_error_bound, nominal_drift, Model, OutputState, Uncertainty};
use crate::reference::Reference;
use crate::Real;
use nalgebra::{SMatrix, SVector};

/// Sliding-surface slope `λ > 0` and attraction margin `η > 0`, per output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlidingGains<T: Real, const M: usize> {
    lambda: SVector<T, M>,
    eta: SVector<T, M>,
}

impl<T: Real, const M: usize> SlidingGains<T, M> {
    /// Gains with `λ > 0` and `η > 0` (finite).
    pub fn new(lambda: SVector<T, M>, eta: SVector<T, M>) -> Result<Self, InputError> {
        check_positive("lambda", lambda.iter())?;
        check_positive("eta", eta.iter())?;
        Ok(Self { lambda, eta })
    }
    /// `λ`.
    pub fn lambda(&self) -> &SVector<T, M> {
        &self.lambda
    }
    /// `η`.
    pub fn eta(&self) -> &SVector<T, M> {
        &self.eta
    }
}

/// Sliding variable `s = dỹ/dt + λ ỹ` (3.3).
pub fn sliding_variable<T: Real, const M: usize>(
    x: &OutputState<T, M>,
    r: &Reference<T, M>,
    lambda: &SVector<T, M>,
) -> SVector<T, M> {
    (x.ydot - r.ydot) + lambda.component_mul(&(x.y - r.y))
}

/// `sat(z) = clamp(z, −1, 1)`.
pub fn sat<T: Real>(z: T) -> T {
    z.max(-T::one()).min(T::one())
}

/// Tube forcing `w(x*) = Δ_F(x*) + Δ_B |−F̂(x*) + ÿ*| + D + η` at a reference sample
/// ((3.22) and (3.24)), so that `Φ̇ = −α Φ + w`.
pub fn tube_forcing<T: Real, const M: usize, const P: usize>(
    model: &impl Model<T, M, P>,
    unc: &Uncertainty<T, M, P>,
    gains: &SlidingGains<T, M>,
    r: &Reference<T, M>,
) -> SVector<T, M> {
    let xs = r.state();
    let df = model_error_bound(model, &xs, &unc.theta);
    let gain_term = unc.input_gain * (r.yddot - nominal_drift(model, &xs, &unc.theta)).abs();
    df + gain_term + unc.disturbance + gains.eta
}

/// One evaluation of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput<T: Real, const M: usize> {
    /// Command `u`.
    pub u: SVector<T, M>,
    /// Sliding variable `s`.
    pub s: SVector<T, M>,
    /// Robust gain `K ≥ 0`.
    pub gain: SVector<T, M>,
    /// Boundary-layer rate `Φ̇ = −αΦ + w(x*)` used in `K`.
    pub phi_rate: SVector<T, M>,
    /// The commanded acceleration `v = B̂ u = −F̂ + ÿ_r − K ∘ sat(s/Φ)`.
    pub v: SVector<T, M>,
    /// `sat(s/Φ)`.
    pub saturation: SVector<T, M>,
}

/// The boundary-layer controller of SPEC §2 (MIMO, `m` outputs, `p` parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryLayerController<T: Real, const M: usize> {
    gains: SlidingGains<T, M>,
}

impl<T: Real, const M: usize> BoundaryLayerController<T, M> {
    /// A controller with the given gains.
    pub fn new(gains: SlidingGains<T, M>) -> Self {
        Self { gains }
    }
    /// The gains.
    pub fn gains(&self) -> &SlidingGains<T, M> {
        &self.gains
    }

    /// The command (3.17) with gain (3.18)/(3.23) for state `x`, reference `r`, layer
    /// thickness `Φ > 0` and bandwidth `α > 0`. Rejects non-finite inputs, `Φ ≤ 0`,
    /// `α ≤ 0` and a singular `B̂(x)`; never returns a non-finite command.
    pub fn command<const P: usize>(
        &self,
        model: &impl Model<T, M, P>,
        unc: &Uncertainty<T, M, P>,
        x: &OutputState<T, M>,
        r: &Reference<T, M>,
        phi: &SVector<T, M>,
        alpha: &SVector<T, M>,
    ) -> Result<ControlOutput<T, M>, InputError> {
        x.check("state")?;
        r.check()?;
        check_positive("phi", phi.iter())?;
        check_positive("alpha", alpha.iter())?;
        let lambda = &self.gains.lambda;
        let edot = x.ydot - r.ydot;
        let s = sliding_variable(x, r, lambda);
        let yddot_r = r.yddot - lambda.component_mul(&edot);

        let f_hat = nominal_drift(model, x, &unc.theta);
        let phi_rate = -alpha.component_mul(phi) + tube_forcing(model, unc, &self.gains, r);
        let rhs = model_error_bound(model, x, &unc.theta)
            + unc.input_gain * (yddot_r - f_hat).abs()
            + unc.disturbance
            + self.gains.eta
            - phi_rate;
        let gain = robust_gain(&unc.input_gain, &rhs.map(|v| v.max(T::zero())));

        let saturated = s.zip_map(phi, |si, p| sat(si / p));
        let v = -f_hat + yddot_r - gain.component_mul(&saturated);
        let u = model
            .solve_input(x, &v)
            .ok_or(InputError::SingularInputMatrix)?;
        check_finite("command", u.iter())?;
        Ok(ControlOutput {
            u,
            s,
            gain,
            phi_rate,
            v,
            saturation: saturated,
        })
    }
}

/// `K = (I − Δ_B)⁻¹ r` for `r ≥ 0` and a non-negative `Δ_B` with row sums `ρ_i ≤ ρ < 1`,
/// computed so that `(I − Δ_B) K ≥ r` holds for the returned `K` (the property the
/// controller needs). The iteration `K ← r + Δ_B K` is started from the upper bound
/// `K₀ = max(r)/(1 − ρ) · 1 ≥ (I − Δ_B)⁻¹ r`; it decreases monotonically, and a
/// decreasing iterate satisfies `(I − Δ_B)K_{n+1} = r + Δ_B(K_n − K_{n+1}) ≥ r`.
fn robust_gain<T: Real, const M: usize>(
    delta_b: &SMatrix<T, M, M>,
    r: &SVector<T, M>,
) -> SVector<T, M> {
    let rho = delta_b
        .row_iter()
        .map(|row| row.sum())
        .fold(T::zero(), |a, b| a.max(b));
    if rho <= T::zero() {
        return *r;
    }
    let mut k = SVector::<T, M>::repeat(r.max() / (T::one() - rho));
    for _ in 0..(4 * M + 8) {
        k = r + delta_b * k;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ParamBox;
    use crate::models::WingRock;
    use nalgebra::{SMatrix, SVector, Vector1, Vector4};

    fn wing_rock_uncertainty(delta_b: f64) -> Uncertainty<f64, 1, 4> {
        let theta = ParamBox::from_center(
            Vector4::new(-32.7, 1.43, -5.48, 0.1),
            Vector4::new(2.5, 0.5, 1.2, 0.02),
        )
        .unwrap();
        Uncertainty::with_input_gain(theta, Vector1::new(1.0), SMatrix::from_element(delta_b))
            .unwrap()
    }

    /// Worst case of `ṡ` over `b̃ ∈ {−Δ_B, +Δ_B}` and `d = ±D`, `θ` at the box corners,
    /// for a state on the upper layer boundary (`s = Φ`) with the given gain.
    fn worst_sdot(
        unc: &Uncertainty<f64, 1, 4>,
        x: &OutputState<f64, 1>,
        r: &Reference<f64, 1>,
        lambda: f64,
        gain: f64,
    ) -> f64 {
        let model = WingRock;
        let f_hat = nominal_drift(&model, x, &unc.theta).x;
        let yddot_r = r.yddot.x - lambda * (x.ydot.x - r.ydot.x);
        let v = -f_hat + yddot_r - gain; // sat = 1 on the boundary
        let phi_row = model.regressor(x);
        let mut worst = f64::NEG_INFINITY;
        for corner in 0..16u32 {
            let theta = Vector4::from_fn(|j, _| {
                if corner & (1 << j) != 0 {
                    unc.theta.hi()[j]
                } else {
                    unc.theta.lo()[j]
                }
            });
            let f = (phi_row * theta).x;
            for bt in [-unc.input_gain[0], unc.input_gain[0]] {
                for d in [-1.0, 1.0] {
                    let yddot = f + (1.0 + bt) * v + d * unc.disturbance.x;
                    worst = worst.max(yddot - yddot_r);
                }
            }
        }
        worst
    }

    /// A state on the upper layer boundary (`s = Φ`) with `Δ_B = 0.3`, and the controller's
    /// output there.
    fn boundary_case() -> (
        Uncertainty<f64, 1, 4>,
        OutputState<f64, 1>,
        Reference<f64, 1>,
        ControlOutput<f64, 1>,
    ) {
        let unc = wing_rock_uncertainty(0.3);
        let gains = SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap();
        let ctrl = BoundaryLayerController::new(gains);
        let r = Reference::new(Vector1::new(0.3), Vector1::new(0.4), Vector1::new(-1.0));
        let (phi, alpha) = (Vector1::new(0.5), Vector1::new(4.0));
        let x = OutputState::new(Vector1::new(0.35), Vector1::new(0.4 + 0.5 - 2.0 * 0.05));
        let out = ctrl.command(&WingRock, &unc, &x, &r, &phi, &alpha).unwrap();
        assert!((out.s.x - phi.x).abs() < 1e-12);
        (unc, x, r, out)
    }

    #[test]
    fn corrected_input_gain_rule_keeps_attractiveness_on_the_layer_boundary() {
        let (unc, x, r, out) = boundary_case();
        let sdot = worst_sdot(&unc, &x, &r, 2.0, out.gain.x);
        assert!(
            sdot <= out.phi_rate.x - 0.1 + 1e-9,
            "ṡ = {sdot}, Φ̇ − η = {}",
            out.phi_rate.x - 0.1
        );
    }

    #[test]
    fn thesis_input_gain_rule_loses_attractiveness() {
        let (unc, x, r, out) = boundary_case();
        // Thesis (3.23): K = (1 + Δ_B)⁻¹ [...]; ours is (1 − Δ_B)⁻¹ [...] on the same bracket.
        let bracket = out.gain.x * (1.0 - 0.3);
        let thesis_gain = bracket / (1.0 + 0.3);
        let sdot = worst_sdot(&unc, &x, &r, 2.0, thesis_gain);
        assert!(
            sdot > out.phi_rate.x - 0.1,
            "the thesis rule unexpectedly suffices"
        );
    }

    #[test]
    fn known_gain_reduces_to_alpha_phi_on_the_reference() {
        let unc = wing_rock_uncertainty(0.0);
        let gains = SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap();
        let ctrl = BoundaryLayerController::new(gains);
        let r = Reference::new(Vector1::new(0.3), Vector1::new(0.4), Vector1::new(-1.0));
        let out = ctrl
            .command(
                &WingRock,
                &unc,
                &r.state(),
                &r,
                &Vector1::new(0.5),
                &Vector1::new(4.0),
            )
            .unwrap();
        assert!((out.gain.x - 4.0 * 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors_not_nan_commands() {
        let unc = wing_rock_uncertainty(0.0);
        let ctrl = BoundaryLayerController::new(
            SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap(),
        );
        let r = Reference::hold(Vector1::new(0.0));
        let x = r.state();
        let ok = SVector::<f64, 1>::new(1.0);
        for (phi, alpha, name) in [
            (0.0, 1.0, "phi"),
            (-1.0, 1.0, "phi"),
            (1.0, 0.0, "alpha"),
            (f64::NAN, 1.0, "phi"),
            (1.0, f64::INFINITY, "alpha"),
        ] {
            let e = ctrl
                .command(
                    &WingRock,
                    &unc,
                    &x,
                    &r,
                    &Vector1::new(phi),
                    &Vector1::new(alpha),
                )
                .unwrap_err();
            assert!(
                matches!(e, InputError::NotPositive(n) | InputError::NonFinite(n) if n == name),
                "{e:?}"
            );
        }
        let bad_x = OutputState::new(Vector1::new(f64::NAN), Vector1::new(0.0));
        assert_eq!(
            ctrl.command(&WingRock, &unc, &bad_x, &r, &ok, &ok),
            Err(InputError::NonFinite("state"))
        );
        // A finite but huge state overflows to ±∞ in the regressor: an error, not an ∞ command.
        let huge = OutputState::new(Vector1::new(1e200), Vector1::new(1e200));
        assert!(ctrl.command(&WingRock, &unc, &huge, &r, &ok, &ok).is_err());
    }
}
