//! Double integrator with quadratic drag and gravity (thesis (4.1), SPEC §8):
//!
//! ```text
//! r̈ = g − C_d ‖ṙ‖ ṙ + u + d,   F0 = g,   φ = −‖ṙ‖ ṙ,   θ = C_d,   B̂ = I.
//! ```

use crate::model::{Model, OutputState};
use crate::Real;
use nalgebra::{SMatrix, SVector};

/// Outputs of the drag model (position `r ∈ R³`).
pub const OUTPUTS: usize = 3;
/// Unknown parameters of the drag model (`C_d`).
pub const PARAMS: usize = 1;

/// The drag model; `gravity` is the known part `F0` (the thesis's `g`, e.g. `[0, 0, −9.8]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drag3d<T: Real> {
    /// Gravity vector `g` (m/s²).
    pub gravity: SVector<T, 3>,
}

impl<T: Real> Drag3d<T> {
    /// A drag model with the given gravity vector.
    pub fn new(gravity: SVector<T, 3>) -> Self {
        Self { gravity }
    }
    /// The thesis's Table 6.1 gravity, `g = [0, 0, −9.8]`.
    pub fn with_earth_gravity() -> Self {
        Self::new(SVector::<T, 3>::new(T::zero(), T::zero(), T::lit(-9.8)))
    }
}

impl<T: Real> Model<T, OUTPUTS, PARAMS> for Drag3d<T> {
    fn known_part(&self, _x: &OutputState<T, 3>) -> SVector<T, 3> {
        self.gravity
    }
    fn regressor(&self, x: &OutputState<T, 3>) -> SMatrix<T, 3, 1> {
        -x.ydot * x.ydot.norm()
    }
    /// `|φ_i| = ‖ṙ‖ |ṙ_i|` is non-decreasing in every `|ṙ_j|`, so its value at the
    /// largest magnitudes bounds it over the box.
    fn regressor_magnitude_bound(
        &self,
        _y_abs: &SVector<T, 3>,
        ydot_abs: &SVector<T, 3>,
    ) -> SMatrix<T, 3, 1> {
        let v = ydot_abs.abs();
        v * v.norm()
    }
    fn known_part_magnitude_bound(
        &self,
        _y_abs: &SVector<T, 3>,
        _ydot_abs: &SVector<T, 3>,
    ) -> SVector<T, 3> {
        self.gravity.abs()
    }
    /// `d/dt (‖ṙ‖ ṙ_i) = (ṙ·r̈/‖ṙ‖) ṙ_i + ‖ṙ‖ r̈_i`, so `|·| ≤ ‖r̈‖ |ṙ_i| + ‖ṙ‖ |r̈_i|`
    /// (Cauchy–Schwarz), non-decreasing in every magnitude.
    fn regressor_rate_bound(
        &self,
        _y_abs: &SVector<T, 3>,
        ydot_abs: &SVector<T, 3>,
        yddot_abs: &SVector<T, 3>,
    ) -> SMatrix<T, 3, 1> {
        let (v, a) = (ydot_abs.abs(), yddot_abs.abs());
        v * a.norm() + a * v.norm()
    }
    /// Gravity is constant.
    fn known_part_rate_bound(
        &self,
        _y_abs: &SVector<T, 3>,
        _ydot_abs: &SVector<T, 3>,
        _yddot_abs: &SVector<T, 3>,
    ) -> SVector<T, 3> {
        SVector::zeros()
    }
    fn input_matrix(&self, _x: &OutputState<T, 3>) -> SMatrix<T, 3, 3> {
        SMatrix::identity()
    }
    fn solve_input(&self, _x: &OutputState<T, 3>, v: &SVector<T, 3>) -> Option<SVector<T, 3>> {
        Some(*v)
    }
    /// `B̂ = I`, so `|B̂⁻¹| = I` everywhere.
    fn input_inverse_bound(
        &self,
        _y_abs: &SVector<T, 3>,
        _ydot_abs: &SVector<T, 3>,
    ) -> Option<SMatrix<T, 3, 3>> {
        Some(SMatrix::identity())
    }
}
