//! Wing-rock roll dynamics (thesis (4.5), SPEC §8):
//!
//! ```text
//! φ̈ = a1 φ + a2 φ̇ + a3 |φ| φ̇ + a4 |φ̇| φ̇ + u + d,
//! F0 = 0,   φ(x) = [φ, φ̇, |φ| φ̇, |φ̇| φ̇],   θ = [a1, a2, a3, a4],   B̂ = 1.
//! ```

use crate::model::{Model, OutputState};
use crate::Real;
use nalgebra::{SMatrix, SVector};

/// Outputs of the wing-rock model (roll angle).
pub const OUTPUTS: usize = 1;
/// Unknown parameters of the wing-rock model (`a1..a4`).
pub const PARAMS: usize = 4;

/// The wing-rock model (no known part: all four aerodynamic terms are uncertain).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WingRock;

impl<T: Real> Model<T, OUTPUTS, PARAMS> for WingRock {
    fn known_part(&self, _x: &OutputState<T, 1>) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn regressor(&self, x: &OutputState<T, 1>) -> SMatrix<T, 1, 4> {
        let (p, r) = (x.y.x, x.ydot.x);
        SMatrix::<T, 1, 4>::new(p, r, p.abs() * r, r.abs() * r)
    }
    /// Every `|φ_j|` is non-decreasing in `|φ|` and `|φ̇|`.
    fn regressor_magnitude_bound(
        &self,
        y_abs: &SVector<T, 1>,
        ydot_abs: &SVector<T, 1>,
    ) -> SMatrix<T, 1, 4> {
        let (p, r) = (y_abs.x.abs(), ydot_abs.x.abs());
        SMatrix::<T, 1, 4>::new(p, r, p * r, r * r)
    }
    fn known_part_magnitude_bound(
        &self,
        _y_abs: &SVector<T, 1>,
        _ydot_abs: &SVector<T, 1>,
    ) -> SVector<T, 1> {
        SVector::zeros()
    }
    /// `d/dt [φ, φ̇, |φ|φ̇, |φ̇|φ̇] = [φ̇, φ̈, sgn(φ) φ̇² + |φ| φ̈, 2|φ̇| φ̈]` (almost everywhere).
    fn regressor_rate_bound(
        &self,
        y_abs: &SVector<T, 1>,
        ydot_abs: &SVector<T, 1>,
        yddot_abs: &SVector<T, 1>,
    ) -> SMatrix<T, 1, 4> {
        let (p, r, a) = (y_abs.x.abs(), ydot_abs.x.abs(), yddot_abs.x.abs());
        SMatrix::<T, 1, 4>::new(r, a, r * r + p * a, T::lit(2.0) * r * a)
    }
    fn known_part_rate_bound(
        &self,
        _y_abs: &SVector<T, 1>,
        _ydot_abs: &SVector<T, 1>,
        _yddot_abs: &SVector<T, 1>,
    ) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn input_matrix(&self, _x: &OutputState<T, 1>) -> SMatrix<T, 1, 1> {
        SMatrix::identity()
    }
    fn solve_input(&self, _x: &OutputState<T, 1>, v: &SVector<T, 1>) -> Option<SVector<T, 1>> {
        Some(*v)
    }
    /// `B̂ = I`, so `|B̂⁻¹| = I` everywhere.
    fn input_inverse_bound(
        &self,
        _y_abs: &SVector<T, 1>,
        _ydot_abs: &SVector<T, 1>,
    ) -> Option<SMatrix<T, 1, 1>> {
        Some(SMatrix::identity())
    }
}
