//! The tube (SPEC §3, Theorem 1): boundary-layer thickness `Φ`, tracking-error bound `Ω`,
//! their sound discrete propagation, and the tube monitor.
//!
//! ```text
//! dΦ/dt = −α Φ + w(x*)      (3.22),   w = Δ_F(x*) + Δ_B|−F̂(x*) + ÿ*| + D + η   (3.24)
//! dΩ/dt = −λ Ω + Φ          (3.25, relative degree 2)
//! dα/dt = v,  α ∈ [α_lo, α_hi],  |v| ≤ v_max   (3.38)
//! ```
//!
//! If `|s(t0)| ≤ Φ(t0)` and `|ỹ(t0)| ≤ Ω(t0)` then `|s| ≤ Φ`, `|ỹ| ≤ Ω` and
//! `|dỹ/dt| ≤ Φ + λΩ` for all later `t`.
//!
//! **Sound step.** Over `[t_k, t_k + h]` with `α` between `α_k` and `α_{k+1}` and
//! `w ≤ w̄_k` on the whole interval ([`forcing_bound`]), comparison with the linear ODE gives
//!
//! ```text
//! Φ(t_k + τ) ≤ e^{−α_min τ} Φ_k + w̄_k (1 − e^{−α_min τ}) / α_min,   α_min = min(α_k, α_{k+1})
//! Ω(t_k + τ) ≤ e^{−λ τ} Ω_k + max(Φ_k, Φ(t_k + τ)) (1 − e^{−λ τ}) / λ
//! ```
//!
//! (the `Φ` bound moves monotonically from `Φ_k` towards `w̄/α_min`, so its maximum over
//! `[0, τ]` is at an end). Each result is rounded up by `(1 + 8u)` (`u` the unit
//! round-off) so that floating-point evaluation never lands below the exact bound.
//!
//! **Held command (sampled data, SPEC §3).** The theorem is continuous-time; the controller
//! holds `u_k` over the period. [`hold_excess`] bounds how far that lets `ṡ` drift and returns
//! the excess `E ≥ 0` that the forcing bound must carry, `w̄ + E`, so that the step is sound
//! for *any* accepted plan: a gentle plan gets `E = 0` (the margin `η` absorbs the drift), an
//! aggressive one a growing tube instead of a broken one. Its derivation is on the function.

use crate::boundary_layer::{sliding_variable, ControlOutput, SlidingGains};
use crate::error::{check_finite, check_nonnegative, check_positive, InputError};
use crate::model::{Model, OutputState, Uncertainty};
use crate::reference::{Reference, ReferenceBounds};
use crate::Real;
use nalgebra::SVector;

/// The tube's geometry at one instant: `Φ > 0` and `Ω ≥ 0`, per output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeState<T: Real, const M: usize> {
    phi: SVector<T, M>,
    omega: SVector<T, M>,
}

/// Bandwidth limits `α ∈ [α_lo, α_hi]`, `|dα/dt| ≤ v_max` (3.38).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandwidthLimits<T: Real> {
    /// `α_lo > 0`.
    pub alpha_lo: T,
    /// `α_hi ≥ α_lo`.
    pub alpha_hi: T,
    /// `v_max ≥ 0`.
    pub rate_max: T,
}

impl<T: Real> BandwidthLimits<T> {
    /// Limits with `0 < α_lo ≤ α_hi` and `v_max ≥ 0`.
    pub fn new(alpha_lo: T, alpha_hi: T, rate_max: T) -> Result<Self, InputError> {
        check_positive("alpha_lo", core::iter::once(&alpha_lo))?;
        check_positive("alpha_hi", core::iter::once(&alpha_hi))?;
        check_nonnegative("alpha_rate_max", core::iter::once(&rate_max))?;
        if alpha_lo > alpha_hi {
            return Err(InputError::InvertedBox {
                name: "alpha",
                index: 0,
            });
        }
        Ok(Self {
            alpha_lo,
            alpha_hi,
            rate_max,
        })
    }
    /// One step of the bandwidth dynamics `α̇ = v` (3.38) with the rate clamped to
    /// `|v| ≤ v_max` and the result to `[α_lo, α_hi]`. Rejects non-finite input, `h < 0` and
    /// an `α` outside the limits.
    pub fn step<const M: usize>(
        &self,
        alpha: &SVector<T, M>,
        rate: &SVector<T, M>,
        h: T,
    ) -> Result<SVector<T, M>, InputError> {
        check_finite("alpha", alpha.iter())?;
        check_finite("alpha_rate", rate.iter())?;
        check_nonnegative("step", core::iter::once(&h))?;
        if !alpha
            .iter()
            .all(|a| *a >= self.alpha_lo && *a <= self.alpha_hi)
        {
            return Err(InputError::OutOfRange("alpha"));
        }
        Ok(alpha.zip_map(rate, |a, v| {
            let v = v.max(-self.rate_max).min(self.rate_max);
            (a + v * h).max(self.alpha_lo).min(self.alpha_hi)
        }))
    }
    /// Checks `α_k, α_{k+1} ∈ [α_lo, α_hi]` and `|α_{k+1} − α_k| ≤ v_max h`
    /// (the rate with a relative slack of `γ_4` for the rounding of the difference).
    pub fn check_step<const M: usize>(
        &self,
        alpha0: &SVector<T, M>,
        alpha1: &SVector<T, M>,
        h: T,
    ) -> Result<(), InputError> {
        let in_range = |a: &T| *a >= self.alpha_lo && *a <= self.alpha_hi;
        check_finite("alpha", alpha0.iter().chain(alpha1.iter()))?;
        if !alpha0.iter().chain(alpha1.iter()).all(in_range) {
            return Err(InputError::OutOfRange("alpha"));
        }
        let slack = T::gamma(4) * self.alpha_hi;
        if alpha0
            .iter()
            .zip(alpha1.iter())
            .any(|(a, b)| (*b - *a).abs() > self.rate_max * h + slack)
        {
            return Err(InputError::OutOfRange("alpha_rate"));
        }
        Ok(())
    }
}

/// `e^{−a τ} x0 + f (1 − e^{−a τ}) / a` for `a > 0`, rounded up by `(1 + 8u)`: the sound
/// exponential step of SPEC §3 (`(1 − e^{−aτ})/a` through `expm1` for accuracy at small `aτ`).
pub fn exponential_bound<T: Real>(x0: T, rate: T, forcing: T, tau: T) -> T {
    let decay = (-rate * tau).exp_libm();
    let gain = -(-rate * tau).exp_m1_libm() / rate;
    (decay * x0 + forcing * gain) * (T::one() + T::lit(8.0) * T::unit_roundoff())
}

/// A sound bound `w̄ ≥ w(x*(t))` over an interval whose reference magnitudes are bounded by
/// `bounds` (SPEC §3): `w̄ = |φ|_bound θ̃ + Δ_B (|F0|_bound + |φ|_bound |θ̂| + |ÿ*|_bound) + D + η`.
pub fn forcing_bound<T: Real, const M: usize, const P: usize>(
    model: &impl Model<T, M, P>,
    unc: &Uncertainty<T, M, P>,
    gains: &SlidingGains<T, M>,
    bounds: &ReferenceBounds<T, M>,
) -> SVector<T, M> {
    let phi_abs = model.regressor_magnitude_bound(&bounds.y_abs, &bounds.ydot_abs);
    let df = phi_abs * unc.theta.half_width();
    let f_hat_abs = model.known_part_magnitude_bound(&bounds.y_abs, &bounds.ydot_abs)
        + phi_abs * unc.theta.estimate().abs();
    df + unc.input_gain * (f_hat_abs + bounds.yddot_abs) + unc.disturbance + gains.eta()
}

/// One held control period as [`hold_excess`] sees it: the state and reference at `t_k`, the
/// controller's evaluation there, the reference's bounds over `[t_k, t_k + h]` (with the
/// acceleration's change from `ÿ*(t_k)`), the least bandwidth on the step and `h`.
#[derive(Clone, Copy, Debug)]
pub struct HeldStep<'a, T: Real, const M: usize> {
    /// `x_k` (measured).
    pub x: &'a OutputState<T, M>,
    /// `(y*, ẏ*, ÿ*)` at `t_k`.
    pub reference: &'a Reference<T, M>,
    /// The controller at `x_k`: `s_k`, `K_k`, `sat(s_k/Φ_k)`, `v_k = B̂u_k`.
    pub command: &'a ControlOutput<T, M>,
    /// `|B̂(x_k)(u_applied − u_k)|`: how far the command the plant holds is from the
    /// controller's (its rounding to the wire's f32; zero when they are the same).
    pub applied_offset: &'a SVector<T, M>,
    /// The reference over the step.
    pub bounds: &'a ReferenceBounds<T, M>,
    /// `α_min` over the step.
    pub alpha_min: &'a SVector<T, M>,
    /// `h > 0`.
    pub h: T,
}

/// Fixed-point rounds of [`hold_excess`]'s drift bound before it must verify.
const DRIFT_ROUNDS: usize = 6;

/// The sampled-data excess `E ≥ 0` of one step (SPEC §3, "η covers the drift only while the
/// drift is small"): with `w̄ + E` as the forcing, the exponential step stays sound although
/// the command is held over `[t_k, t_k + h]`.
///
/// **Derivation** (per output, element-wise; SPEC's notation). With `u ≡ u_k`,
/// `v_k = B̂u_k = −F̂(x_k) + ÿ*_k − λ ė_k − K_k σ_k`, `σ_k = sat(s_k/Φ_k)` and
/// `B = (I + B̃)B̂`:
///
/// ```text
/// ṡ(t) = F̃(x_k) + B̃ v_k − K_k σ_k + d(t) + δ(t),
/// δ(t) = [F(x(t)) − F(x_k)] − [ÿ*(t) − ÿ*(t_k)] + λ [ė(t) − ė_k]
/// ```
///
/// (`F̃ = F − F̂`, `|F̃(x_k)| ≤ Δ_F(x_k)`, `|B̃ v_k| ≤ Δ_B |v_k|`). Bounds over the step:
/// `V = sup|ÿ*(t) − ÿ*_k|` (the plan's, exact for its piecewise-linear `ÿ*`);
/// `S0 = Δ_F(x_k) + Δ_B|v_k| + K_k|σ_k| + D`, so `|ṡ| ≤ S0 + δ̄`; `ë = ṡ − λė` and
/// `|ė(t)| ≤ |ė_k| + h Ë` give `Ë = (S0 + δ̄ + λ|ė_k|) / (1 − λh)`; then
/// `|ÿ| ≤ Ÿ = sup|ÿ*| + Ë`, `|ẏ| ≤ Ẏ = |ẏ_k| + hŸ`, `|y| ≤ Y = |y_k| + hẎ`, and the model's rate
/// bounds give `Ḟ = |dF0/dt| + |dφ/dt| max|θ|` over that box, so
///
/// ```text
/// δ̄ = h Ḟ + V + λ h Ë.
/// ```
///
/// `δ̄` appears on both sides; it is found by iteration from `δ̄ = V` and accepted only when
/// the bound it implies is no larger (a super-solution: by continuity the true drift cannot
/// cross it first), else the step is refused (`OutOfRange("control_period")`: `h` too long
/// for these dynamics). **The excess.** The state can reach the upper boundary during the step
/// only if `s_k + h S̄ ≥ Φ_min` (`S̄ = S0 + δ̄`, `Φ_min = min(Φ_k, Φ⁰_{k+1})`, the no-excess
/// end). At a first touch `s(t') = Φ(t') ≤ min(s_k + hS̄, Φ⁰_max + hE)` (the excess adds at
/// most `Eτ` to `Φ`), and `ṡ(t') ≤ A = Δ_F(x_k) + Δ_B|v_k| − K_kσ_k + D + δ̄` must not exceed
/// `Φ̇ = −α_min Φ(t') + w̄ + E`. The least such `E` is
///
/// ```text
/// E↑ = min( [A + α_min (s_k + hS̄) − w̄]⁺ ,  [A + α_min Φ⁰_max − w̄]⁺ / (1 − α_min h) ),
/// ```
///
/// the lower boundary likewise with `σ_k, s_k` negated, and `E = max(E↑, E↓)`. On the boundary
/// (`σ_k = 1`) `A ≤ Φ̇_k − η + δ̄`, so `E ≈ (δ̄ − η)⁺`: SPEC's "add the excess `(δ̄_k − η)⁺`".
/// A command the plant holds that differs from the controller's by `Δ = B̂(u_applied − u_k)`
/// (the wire's f32 rounding of an f64 node) adds `|Δ| + Δ_B|Δ|` to `S0` and `A`.
/// `Ω` needs nothing more: `|ỹ| ≤ Ω` follows from `|s| ≤ Φ` as before. Rejects `h ≤ 0`,
/// `λh ≥ 1` and non-finite input.
pub fn hold_excess<T: Real, const M: usize, const P: usize>(
    model: &impl Model<T, M, P>,
    unc: &Uncertainty<T, M, P>,
    gains: &SlidingGains<T, M>,
    tube: &TubeState<T, M>,
    step: &HeldStep<'_, T, M>,
    forcing: &SVector<T, M>,
) -> Result<SVector<T, M>, InputError> {
    let h = step.h;
    check_positive("step", core::iter::once(&h))?;
    let lambda = gains.lambda();
    if lambda.iter().any(|l| *l * h >= T::one()) {
        return Err(InputError::OutOfRange("control_period"));
    }
    let (x, r, cmd) = (step.x, step.reference, step.command);
    let df = crate::model::model_error_bound(model, x, &unc.theta);
    let offset = step.applied_offset;
    let gain_term = unc.input_gain * (cmd.v.abs() + offset) + offset;
    let s0 = df + gain_term + cmd.gain.component_mul(&cmd.saturation.abs()) + unc.disturbance;
    let edot = (x.ydot - r.ydot).abs();
    let theta_abs = unc.theta.max_abs();
    let one = SVector::<T, M>::repeat(T::one());
    let lh = lambda * h;
    let drift = |d: &SVector<T, M>| {
        let e_acc = (s0 + d + lambda.component_mul(&edot)).component_div(&(one - lh));
        let ydd = step.bounds.yddot_abs + e_acc;
        let yd = x.ydot.abs() + ydd * h;
        let y = x.y.abs() + yd * h;
        let f_rate = model.known_part_rate_bound(&y, &yd, &ydd)
            + model.regressor_rate_bound(&y, &yd, &ydd) * theta_abs;
        f_rate * h + step.bounds.yddot_change + lambda.component_mul(&e_acc) * h
    };
    // Iterate from the reference's own drift, then accept a super-solution.
    let mut d = step.bounds.yddot_change;
    for _ in 0..DRIFT_ROUNDS {
        d = drift(&d) * T::lit(1.125);
    }
    let check = drift(&d);
    if !check.iter().chain(d.iter()).all(|v| v.is_finite())
        || check.iter().zip(d.iter()).any(|(c, g)| c > g)
    {
        return Err(InputError::OutOfRange("control_period"));
    }
    // The no-excess end of the Φ step, for the reach test and Φ⁰_max.
    let phi_end = tube.propagate(h, step.alpha_min, step.alpha_min, forcing, lambda)?;
    let phi_min = tube.phi().inf(phi_end.phi());
    let phi_max = tube.phi().sup(phi_end.phi());
    let s_bar = s0 + d;
    let base = df + gain_term + unc.disturbance + d - forcing;
    let ks = cmd.gain.component_mul(&cmd.saturation);
    let mut excess = SVector::<T, M>::zeros();
    for i in 0..M {
        let g = |v: &SVector<T, M>| v.get(i).copied().unwrap_or_else(T::zero);
        let (a, s, reach) = (g(step.alpha_min), g(&cmd.s), g(&s_bar) * h);
        let side = |sign: T| {
            let s_side = sign * s;
            if s_side + reach < g(&phi_min) {
                return T::zero();
            }
            let a_side = g(&base) - sign * g(&ks);
            let near = (a_side + a * (s_side + reach)).max(T::zero());
            let far = (a_side + a * g(&phi_max)).max(T::zero()) / (T::one() - a * h).max(T::zero());
            near.min(far)
        };
        if let Some(e) = excess.get_mut(i) {
            *e = side(T::one()).max(side(-T::one()));
        }
    }
    check_finite("hold_excess", excess.iter())?;
    Ok(excess)
}

impl<T: Real, const M: usize> TubeState<T, M> {
    /// A tube with `Φ > 0` and `Ω ≥ 0` (finite).
    pub fn new(phi: SVector<T, M>, omega: SVector<T, M>) -> Result<Self, InputError> {
        check_positive("phi", phi.iter())?;
        check_nonnegative("omega", omega.iter())?;
        Ok(Self { phi, omega })
    }
    /// Boundary-layer thickness `Φ`.
    pub fn phi(&self) -> &SVector<T, M> {
        &self.phi
    }
    /// Tracking-error bound `Ω`.
    pub fn omega(&self) -> &SVector<T, M> {
        &self.omega
    }
    /// Rate bound `Φ + λΩ` of `|dỹ/dt|`.
    pub fn rate_bound(&self, lambda: &SVector<T, M>) -> SVector<T, M> {
        self.phi + lambda.component_mul(&self.omega)
    }

    /// The sound step of SPEC §3 over `τ ≥ 0` (the module docs): `α_min = min(α_k, α_{k+1})`,
    /// forcing bound `w̄ > 0`. Rejects `τ < 0`, non-positive `α` or `w̄`, non-finite input.
    pub fn propagate(
        &self,
        tau: T,
        alpha0: &SVector<T, M>,
        alpha1: &SVector<T, M>,
        forcing: &SVector<T, M>,
        lambda: &SVector<T, M>,
    ) -> Result<Self, InputError> {
        check_nonnegative("step", core::iter::once(&tau))?;
        check_positive("alpha", alpha0.iter().chain(alpha1.iter()))?;
        check_positive("forcing_bound", forcing.iter())?;
        check_positive("lambda", lambda.iter())?;
        let alpha_min = alpha0.zip_map(alpha1, |a, b| a.min(b));
        let mut phi = self.phi;
        for ((p, a), w) in phi.iter_mut().zip(alpha_min.iter()).zip(forcing.iter()) {
            *p = exponential_bound(*p, *a, *w, tau);
        }
        let phi_max = self.phi.zip_map(&phi, |a, b| a.max(b));
        let mut omega = self.omega;
        for ((o, l), p) in omega.iter_mut().zip(lambda.iter()).zip(phi_max.iter()) {
            *o = exponential_bound(*o, *l, *p, tau);
        }
        Self::new(phi, omega)
    }
}

/// What the tube monitor saw for one output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OutputInTube {
    /// `|s| ≤ Φ`.
    pub in_layer: bool,
    /// `|ỹ| ≤ Ω`.
    pub error_in_tube: bool,
    /// `|dỹ/dt| ≤ Φ + λΩ`.
    pub rate_in_tube: bool,
}

impl OutputInTube {
    /// All three conditions hold.
    pub fn all(&self) -> bool {
        self.in_layer && self.error_in_tube && self.rate_in_tube
    }
}

/// The tube monitor's report, per output, with the ratios `|s|/Φ` and `|ỹ|/Ω`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeReport<T: Real, const M: usize> {
    /// Per-output flags.
    pub outputs: [OutputInTube; M],
    /// `|s_i| / Φ_i`.
    pub s_over_phi: SVector<T, M>,
    /// `|ỹ_i| / Ω_i` (`0` when `ỹ_i = 0`, `+∞` when `Ω_i = 0 < |ỹ_i|`).
    pub error_over_omega: SVector<T, M>,
}

impl<T: Real, const M: usize> TubeReport<T, M> {
    /// Every output satisfies every condition.
    pub fn all_inside(&self) -> bool {
        self.outputs.iter().all(OutputInTube::all)
    }
}

/// Tube monitor: checks `|s| ≤ Φ`, `|ỹ| ≤ Ω`, `|dỹ/dt| ≤ Φ + λΩ` per output (Theorem 1).
/// A non-finite state reports every condition as violated.
pub fn monitor<T: Real, const M: usize>(
    x: &OutputState<T, M>,
    r: &Reference<T, M>,
    tube: &TubeState<T, M>,
    lambda: &SVector<T, M>,
) -> TubeReport<T, M> {
    let s = sliding_variable(x, r, lambda);
    let e = x.y - r.y;
    let edot = x.ydot - r.ydot;
    let rate = tube.rate_bound(lambda);
    let mut outputs = [OutputInTube::default(); M];
    for (i, o) in outputs.iter_mut().enumerate() {
        let get = |v: &SVector<T, M>| v.get(i).copied().unwrap_or_else(T::zero);
        // `<=` is false for NaN, so a non-finite state is reported as outside.
        o.in_layer = get(&s).abs() <= get(&tube.phi);
        o.error_in_tube = get(&e).abs() <= get(&tube.omega);
        o.rate_in_tube = get(&edot).abs() <= get(&rate);
    }
    let ratio = |num: T, den: T| {
        if num == T::zero() {
            T::zero()
        } else if den > T::zero() {
            num / den
        } else {
            T::max_value().unwrap_or_else(T::one)
        }
    };
    TubeReport {
        outputs,
        s_over_phi: s.abs().zip_map(&tube.phi, ratio),
        error_over_omega: e.abs().zip_map(&tube.omega, ratio),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    #[test]
    fn exponential_step_matches_the_closed_form_of_the_linear_ode() {
        // Φ̇ = −aΦ + w with constant a, w has Φ(τ) = e^{−aτ}Φ0 + w(1 − e^{−aτ})/a exactly.
        let (a, w, p0, tau) = (2.0_f64, 0.6, 0.1, 0.37);
        let exact = (-a * tau).exp() * p0 + w * (1.0 - (-a * tau).exp()) / a;
        let got = exponential_bound(p0, a, w, tau);
        assert!(got >= exact && got - exact < 1e-14);
    }

    #[test]
    fn step_uses_the_smaller_bandwidth_and_the_larger_phi() {
        let tube = TubeState::new(Vector1::new(0.5_f64), Vector1::new(0.0)).unwrap();
        let lam = Vector1::new(2.0);
        let w = Vector1::new(0.6);
        let a = tube
            .propagate(0.1, &Vector1::new(1.0), &Vector1::new(3.0), &w, &lam)
            .unwrap();
        let b = tube
            .propagate(0.1, &Vector1::new(1.0), &Vector1::new(1.0), &w, &lam)
            .unwrap();
        assert_eq!(a, b);
        assert!(a.omega().x > 0.0);
    }

    #[test]
    fn invalid_tube_inputs_are_rejected() {
        assert!(TubeState::new(Vector1::new(0.0_f64), Vector1::new(0.0)).is_err());
        assert!(TubeState::new(Vector1::new(1.0_f64), Vector1::new(-1.0)).is_err());
        let tube = TubeState::new(Vector1::new(1.0_f64), Vector1::new(0.0)).unwrap();
        let one = Vector1::new(1.0);
        assert!(tube.propagate(-0.1, &one, &one, &one, &one).is_err());
        assert!(tube
            .propagate(0.1, &Vector1::new(0.0), &one, &one, &one)
            .is_err());
        assert!(tube
            .propagate(0.1, &one, &one, &Vector1::new(f64::NAN), &one)
            .is_err());
        let lim = BandwidthLimits::new(0.5_f64, 4.0, 2.0).unwrap();
        assert!(lim
            .check_step(&Vector1::new(4.5), &Vector1::new(4.0), 0.01)
            .is_err());
        assert!(lim
            .check_step(&Vector1::new(1.0), &Vector1::new(1.1), 0.01)
            .is_err());
        assert!(lim
            .check_step(&Vector1::new(1.0), &Vector1::new(1.01), 0.01)
            .is_ok());
        assert!(BandwidthLimits::new(4.0, 0.5, 2.0).is_err());
        // α̇ = v with |v| ≤ v_max and α within its range.
        let next = lim
            .step(&Vector1::new(3.99), &Vector1::new(100.0), 0.01)
            .unwrap();
        assert_eq!(next.x, 4.0);
        let next = lim
            .step(&Vector1::new(1.0), &Vector1::new(-100.0), 0.01)
            .unwrap();
        assert!((next.x - 0.98).abs() < 1e-12);
        assert!(lim
            .step(&Vector1::new(5.0), &Vector1::new(0.0), 0.01)
            .is_err());
        assert!(lim
            .step(&Vector1::new(1.0), &Vector1::new(f64::NAN), 0.01)
            .is_err());
    }
}
