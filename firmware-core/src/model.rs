//! The system class (SPEC §1): `m` outputs of relative degree 2,
//!
//! ```text
//! ÿ = F(x) + B(x) u + d,   |d_i| ≤ D_i,
//! F(x) = F0(x) + φ(x)ᵀ θ,  θ ∈ Θ = [θ_lo, θ_hi],
//! B = (I + B̃) B̂,           |B̃| ≤ Δ_B (element-wise, optional).
//! ```
//!
//! The state of a relative-degree-2 system is its outputs and their rates
//! ([`OutputState`]); a [`Model`] supplies the known part `F0`, the regressor `φ`
//! (row `i` of [`Model::regressor`] is `φ_i(x)ᵀ`) and the nominal input matrix `B̂`.
//! The uncertain data — the parameter box, `D` and `Δ_B` — live in [`Uncertainty`],
//! because SMID changes them online while the model structure stays fixed.

use crate::error::{check_finite, check_nonnegative, InputError};
use crate::Real;
use nalgebra::{SMatrix, SVector};

/// Outputs `y` and their rates `ẏ`: the full state of a relative-degree-2 system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputState<T: Real, const M: usize> {
    /// Outputs `y`.
    pub y: SVector<T, M>,
    /// Output rates `ẏ`.
    pub ydot: SVector<T, M>,
}

impl<T: Real, const M: usize> OutputState<T, M> {
    /// A state from outputs and rates.
    pub fn new(y: SVector<T, M>, ydot: SVector<T, M>) -> Self {
        Self { y, ydot }
    }
    /// Rejects NaN/±∞ in either part.
    pub fn check(&self, name: &'static str) -> Result<(), InputError> {
        check_finite(name, self.y.iter().chain(self.ydot.iter()))
    }
}

/// A parameter box `Θ = [θ_lo, θ_hi]` (SPEC §1), always finite with `θ_lo ≤ θ_hi`.
///
/// The estimate is the midpoint and the error bound the **half** width (SPEC §9.4):
/// `θ̂ = (θ_lo + θ_hi)/2`, `θ̃ = (θ_hi − θ_lo)/2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamBox<T: Real, const P: usize> {
    lo: SVector<T, P>,
    hi: SVector<T, P>,
}

impl<T: Real, const P: usize> ParamBox<T, P> {
    /// A box from its corners; rejects non-finite values and `lo > hi`.
    pub fn new(lo: SVector<T, P>, hi: SVector<T, P>) -> Result<Self, InputError> {
        check_finite("theta_lo", lo.iter())?;
        check_finite("theta_hi", hi.iter())?;
        if let Some(index) = lo.iter().zip(hi.iter()).position(|(l, h)| l > h) {
            return Err(InputError::InvertedBox {
                name: "theta",
                index,
            });
        }
        Ok(Self { lo, hi })
    }
    /// A box from a centre and a non-negative half width.
    pub fn from_center(
        center: SVector<T, P>,
        half_width: SVector<T, P>,
    ) -> Result<Self, InputError> {
        check_nonnegative("theta_half_width", half_width.iter())?;
        Self::new(center - half_width, center + half_width)
    }
    /// Lower corner `θ_lo`.
    pub fn lo(&self) -> &SVector<T, P> {
        &self.lo
    }
    /// Upper corner `θ_hi`.
    pub fn hi(&self) -> &SVector<T, P> {
        &self.hi
    }
    /// Estimate `θ̂ = (θ_lo + θ_hi)/2`.
    pub fn estimate(&self) -> SVector<T, P> {
        (self.lo + self.hi) * T::lit(0.5)
    }
    /// Error bound `θ̃ = (θ_hi − θ_lo)/2` (half width, SPEC §9.4).
    pub fn half_width(&self) -> SVector<T, P> {
        (self.hi - self.lo) * T::lit(0.5)
    }
    /// Full widths `θ_hi − θ_lo`.
    pub fn width(&self) -> SVector<T, P> {
        self.hi - self.lo
    }
    /// `max(|θ_lo|, |θ_hi|)` per component: the largest magnitude any θ ∈ Θ can have.
    pub fn max_abs(&self) -> SVector<T, P> {
        self.lo.zip_map(&self.hi, |l, h| l.abs().max(h.abs()))
    }
    /// `true` when `θ ∈ Θ`.
    pub fn contains(&self, theta: &SVector<T, P>) -> bool {
        theta
            .iter()
            .zip(self.lo.iter().zip(self.hi.iter()))
            .all(|(t, (l, h))| l <= t && t <= h)
    }
    /// `true` when `self ⊆ other`.
    pub fn is_subset_of(&self, other: &Self) -> bool {
        other.contains(&self.lo) && other.contains(&self.hi)
    }
}

/// The uncertainty description a controller, tube and SMID share:
/// the parameter box `Θ`, the disturbance bound `D` and the input-gain bound `Δ_B`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Uncertainty<T: Real, const M: usize, const P: usize> {
    /// Parameter box `Θ`.
    pub theta: ParamBox<T, P>,
    /// Disturbance bound `D` (per output, `|d_i| ≤ D_i`).
    pub disturbance: SVector<T, M>,
    /// Input-gain uncertainty bound `Δ_B ≥ 0` (element-wise, `B = (I + B̃) B̂`, `|B̃| ≤ Δ_B`);
    /// zero when the input gain is known.
    pub input_gain: SMatrix<T, M, M>,
}

impl<T: Real, const M: usize, const P: usize> Uncertainty<T, M, P> {
    /// An uncertainty with a known input gain (`Δ_B = 0`).
    pub fn new(theta: ParamBox<T, P>, disturbance: SVector<T, M>) -> Result<Self, InputError> {
        Self::with_input_gain(theta, disturbance, SMatrix::zeros())
    }
    /// An uncertainty with input-gain bound `Δ_B`. Requires `D ≥ 0`, `Δ_B ≥ 0` and every
    /// row sum of `Δ_B` below 1 (so `(I − Δ_B)⁻¹ = Σ Δ_Bᵏ` exists and is non-negative,
    /// see [`crate::boundary_layer`]).
    pub fn with_input_gain(
        theta: ParamBox<T, P>,
        disturbance: SVector<T, M>,
        input_gain: SMatrix<T, M, M>,
    ) -> Result<Self, InputError> {
        check_nonnegative("disturbance_bound", disturbance.iter())?;
        check_nonnegative("input_gain_bound", input_gain.iter())?;
        if input_gain.row_iter().any(|r| r.sum() >= T::one()) {
            return Err(InputError::OutOfRange("input_gain_bound"));
        }
        Ok(Self {
            theta,
            disturbance,
            input_gain,
        })
    }
    /// `true` when the input gain is uncertain (`Δ_B ≠ 0`).
    pub fn has_input_gain_uncertainty(&self) -> bool {
        self.input_gain.iter().any(|v| *v > T::zero())
    }
}

/// The structure of a relative-degree-2 system `ÿ = F0(x) + φ(x)ᵀθ + B̂(x) u` (SPEC §1).
///
/// Implementations must be total: for a finite state they return finite values
/// (callers check states for finiteness first).
pub trait Model<T: Real, const M: usize, const P: usize> {
    /// Known part `F0(x)`.
    fn known_part(&self, x: &OutputState<T, M>) -> SVector<T, M>;
    /// Regressor `φ(x)`: row `i` is `φ_i(x)ᵀ`, so `F(x) = F0(x) + regressor(x) θ`.
    fn regressor(&self, x: &OutputState<T, M>) -> SMatrix<T, M, P>;
    /// A sound element-wise bound of `|φ(x)|` over every state with `|y| ≤ y_abs` and
    /// `|ẏ| ≤ ydot_abs` (element-wise). Used by the sound tube step (SPEC §3) to bound
    /// `Δ_F(x*)` over a control interval.
    fn regressor_magnitude_bound(
        &self,
        y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
    ) -> SMatrix<T, M, P>;
    /// A sound element-wise bound of `|F0(x)|` over the same state box as
    /// [`Model::regressor_magnitude_bound`] (used with input-gain uncertainty, (3.24)).
    fn known_part_magnitude_bound(
        &self,
        y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
    ) -> SVector<T, M>;
    /// A sound element-wise bound of `|d/dt φ(x(t))|` along every trajectory with `|y| ≤ y_abs`,
    /// `|ẏ| ≤ ydot_abs` and `|ÿ| ≤ yddot_abs` (element-wise; for almost every `t`, so a
    /// Lipschitz `φ` such as `|y| ẏ` qualifies). Used by the sampled-data term of the tube step
    /// ([`crate::tube::hold_excess`]): how fast the model's drift can move under a held command.
    fn regressor_rate_bound(
        &self,
        y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
        yddot_abs: &SVector<T, M>,
    ) -> SMatrix<T, M, P>;
    /// A sound element-wise bound of `|d/dt F0(x(t))|` over the same trajectories as
    /// [`Model::regressor_rate_bound`].
    fn known_part_rate_bound(
        &self,
        y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
        yddot_abs: &SVector<T, M>,
    ) -> SVector<T, M>;
    /// Nominal input matrix `B̂(x)`.
    fn input_matrix(&self, x: &OutputState<T, M>) -> SMatrix<T, M, M>;
    /// Solves `B̂(x) u = v`; `None` when `B̂(x)` is singular.
    fn solve_input(&self, x: &OutputState<T, M>, v: &SVector<T, M>) -> Option<SVector<T, M>>;
    /// A sound element-wise bound of `|B̂(x)⁻¹|` over the same state box as
    /// [`Model::regressor_magnitude_bound`], so that `|u| ≤ bound · |v|` for `B̂(x) u = v`.
    /// Used only by planners with an actuator constraint (the command bound of
    /// `host_planner::actuator`, SPEC §4); the default, `None`, says the model gives none,
    /// and such a planner then refuses the constraint. Never called on the node.
    fn input_inverse_bound(
        &self,
        _y_abs: &SVector<T, M>,
        _ydot_abs: &SVector<T, M>,
    ) -> Option<SMatrix<T, M, M>> {
        None
    }
}

/// Model-error bound `Δ_F(x) = |φ(x)| θ̃` (SPEC §1; the corrected form of §9.3, §9.4):
/// valid for every `θ ∈ Θ` because `|φ_iᵀ(θ − θ̂)| ≤ Σ_j |φ_ij| θ̃_j`.
pub fn model_error_bound<T: Real, const M: usize, const P: usize>(
    model: &impl Model<T, M, P>,
    x: &OutputState<T, M>,
    theta: &ParamBox<T, P>,
) -> SVector<T, M> {
    model.regressor(x).abs() * theta.half_width()
}

/// Nominal drift `F̂(x) = F0(x) + φ(x)ᵀ θ̂` (SPEC §2).
pub fn nominal_drift<T: Real, const M: usize, const P: usize>(
    model: &impl Model<T, M, P>,
    x: &OutputState<T, M>,
    theta: &ParamBox<T, P>,
) -> SVector<T, M> {
    model.known_part(x) + model.regressor(x) * theta.estimate()
}
