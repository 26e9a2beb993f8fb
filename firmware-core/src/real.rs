//! The scalar type: `f32` on the microcontroller, `f64` on the host.
//!
//! [`Real`] is nalgebra's [`RealField`] (through simba, backed by `libm` in `no_std`) plus
//! `Copy`, with a few helpers used for documented rounding allowances.

use nalgebra::RealField;

/// A floating-point scalar usable by every algorithm in this crate (`f32` or `f64`).
pub trait Real: RealField + Copy {
    /// Converts an `f64` literal or host value into this type (rounding to nearest).
    fn lit(x: f64) -> Self {
        nalgebra::convert(x)
    }
    /// Converts into `f64` (exact for `f32` and `f64`).
    fn to_f64(self) -> f64 {
        self.to_subset_unchecked()
    }
    /// Unit round-off `u = ε/2` of the type, used in rounding-error allowances
    /// (`γ_n = n u / (1 − n u)`, Higham, *Accuracy and Stability of Numerical Algorithms*, §3.1).
    fn unit_roundoff() -> Self {
        Self::default_epsilon() * Self::lit(0.5)
    }
    /// Higham's `γ_n = n u / (1 − n u)`: a bound on the relative error of an `n`-term
    /// floating-point sum or product chain. Saturates at 1 for absurd `n`.
    fn gamma(n: usize) -> Self {
        let nu = Self::lit(n as f64) * Self::unit_roundoff();
        if nu >= Self::lit(0.5) {
            Self::one()
        } else {
            nu / (Self::one() - nu)
        }
    }
}

impl<T: RealField + Copy> Real for T {}

/// `true` when every element of the iterator is finite.
pub fn all_finite<'a, T: Real + 'a>(values: impl IntoIterator<Item = &'a T>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}
