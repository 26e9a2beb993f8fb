//! Double integrator with quadratic drag and gravity (thesis (4.1), SPEC §8), in `M`
//! position outputs (`M = 3`: the thesis's vehicle, [`Drag3d`]; `M = 2`: a planar vehicle,
//! [`Drag2d`]):
//!
//! ```text
//! r̈ = g − C_d ‖ṙ‖ ṙ + u + d,   F0 = g,   φ = −‖ṙ‖ ṙ,   θ = C_d,   B̂ = I.
//! ```

use crate::model::{Model, OutputState};
use crate::Real;
use nalgebra::{SMatrix, SVector};

/// Unknown parameters of the drag model (`C_d`).
pub const PARAMS: usize = 1;

/// The drag model in `M` position outputs; `gravity` is the known part `F0` (the thesis's
/// `g`, e.g. `[0, 0, −9.8]`; zero for a planar vehicle on the ground).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drag<T: Real, const M: usize> {
    /// Gravity vector `g` (m/s²).
    pub gravity: SVector<T, M>,
}

/// The thesis's vehicle: position `r ∈ R³` (thesis (4.1)).
pub type Drag3d<T> = Drag<T, 3>;
/// A planar vehicle with the same drag law: position `r ∈ R²`.
pub type Drag2d<T> = Drag<T, 2>;

impl<T: Real, const M: usize> Drag<T, M> {
    /// A drag model with the given gravity vector.
    pub fn new(gravity: SVector<T, M>) -> Self {
        Self { gravity }
    }
}

impl<T: Real> Drag<T, 3> {
    /// The thesis's Table 6.1 gravity, `g = [0, 0, −9.8]`.
    pub fn with_earth_gravity() -> Self {
        Self::new(SVector::<T, 3>::new(T::zero(), T::zero(), T::lit(-9.8)))
    }
}

impl<T: Real, const M: usize> Model<T, M, PARAMS> for Drag<T, M> {
    fn known_part(&self, _x: &OutputState<T, M>) -> SVector<T, M> {
        self.gravity
    }
    fn regressor(&self, x: &OutputState<T, M>) -> SMatrix<T, M, 1> {
        -x.ydot * x.ydot.norm()
    }
    /// `|φ_i| = ‖ṙ‖ |ṙ_i|` is non-decreasing in every `|ṙ_j|`, so its value at the
    /// largest magnitudes bounds it over the box.
    fn regressor_magnitude_bound(
        &self,
        _y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
    ) -> SMatrix<T, M, 1> {
        let v = ydot_abs.abs();
        v * v.norm()
    }
    fn known_part_magnitude_bound(
        &self,
        _y_abs: &SVector<T, M>,
        _ydot_abs: &SVector<T, M>,
    ) -> SVector<T, M> {
        self.gravity.abs()
    }
    /// `d/dt (‖ṙ‖ ṙ_i) = (ṙ·r̈/‖ṙ‖) ṙ_i + ‖ṙ‖ r̈_i`, so `|·| ≤ ‖r̈‖ |ṙ_i| + ‖ṙ‖ |r̈_i|`
    /// (Cauchy–Schwarz), non-decreasing in every magnitude.
    fn regressor_rate_bound(
        &self,
        _y_abs: &SVector<T, M>,
        ydot_abs: &SVector<T, M>,
        yddot_abs: &SVector<T, M>,
    ) -> SMatrix<T, M, 1> {
        let (v, a) = (ydot_abs.abs(), yddot_abs.abs());
        v * a.norm() + a * v.norm()
    }
    /// Gravity is constant.
    fn known_part_rate_bound(
        &self,
        _y_abs: &SVector<T, M>,
        _ydot_abs: &SVector<T, M>,
        _yddot_abs: &SVector<T, M>,
    ) -> SVector<T, M> {
        SVector::zeros()
    }
    fn input_matrix(&self, _x: &OutputState<T, M>) -> SMatrix<T, M, M> {
        SMatrix::identity()
    }
    fn solve_input(&self, _x: &OutputState<T, M>, v: &SVector<T, M>) -> Option<SVector<T, M>> {
        Some(*v)
    }
    /// `B̂ = I`, so `|B̂⁻¹| = I` everywhere.
    fn input_inverse_bound(
        &self,
        _y_abs: &SVector<T, M>,
        _ydot_abs: &SVector<T, M>,
    ) -> Option<SMatrix<T, M, M>> {
        Some(SMatrix::identity())
    }
}
