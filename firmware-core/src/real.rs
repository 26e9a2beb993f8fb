//! The scalar type: `f32` on the microcontroller, `f64` on the host.
//!
//! [`Real`] is nalgebra's [`RealField`] (through simba, backed by `libm` in `no_std`) plus
//! `Copy`, with a few helpers used for documented rounding allowances.
//!
//! Transcendental functions go through [`LibmMath`], i.e. the `libm` crate, on every
//! platform: on a `std` host simba would call the platform's C library instead, whose
//! `expf` differs from `libm`'s in the last bit for about one argument in eight — enough to
//! make a host run and the same run on the microcontroller drift apart. With one
//! implementation the host reproduces the firmware bit for bit.

use nalgebra::RealField;

/// The transcendental functions this crate uses, from the `libm` crate for both float
/// types (module docs: the same bits on the host and the target).
pub trait LibmMath: Sized {
    /// `e^x`.
    fn exp_libm(self) -> Self;
    /// `e^x − 1`, accurate near 0.
    fn exp_m1_libm(self) -> Self;
    /// `x^y`.
    fn pow_libm(self, y: Self) -> Self;
    /// The next representable value below `self` (`−∞` stays, NaN stays NaN).
    fn next_down_libm(self) -> Self;
    /// The next representable value above `self`.
    fn next_up_libm(self) -> Self;
    /// The smallest positive normal number (`f32::MIN_POSITIVE`, `f64::MIN_POSITIVE`).
    fn smallest_normal() -> Self;
}

impl LibmMath for f32 {
    fn exp_libm(self) -> Self {
        libm::expf(self)
    }
    fn exp_m1_libm(self) -> Self {
        libm::expm1f(self)
    }
    fn pow_libm(self, y: Self) -> Self {
        libm::powf(self, y)
    }
    fn next_down_libm(self) -> Self {
        libm::nextafterf(self, f32::NEG_INFINITY)
    }
    fn next_up_libm(self) -> Self {
        libm::nextafterf(self, f32::INFINITY)
    }
    fn smallest_normal() -> Self {
        f32::MIN_POSITIVE
    }
}

impl LibmMath for f64 {
    fn exp_libm(self) -> Self {
        libm::exp(self)
    }
    fn exp_m1_libm(self) -> Self {
        libm::expm1(self)
    }
    fn pow_libm(self, y: Self) -> Self {
        libm::pow(self, y)
    }
    fn next_down_libm(self) -> Self {
        libm::nextafter(self, f64::NEG_INFINITY)
    }
    fn next_up_libm(self) -> Self {
        libm::nextafter(self, f64::INFINITY)
    }
    fn smallest_normal() -> Self {
        f64::MIN_POSITIVE
    }
}

/// A floating-point scalar usable by every algorithm in this crate (`f32` or `f64`).
pub trait Real: RealField + Copy + LibmMath {
    /// Converts an `f64` literal or host value into this type (rounding to nearest).
    fn lit(x: f64) -> Self {
        nalgebra::convert(x)
    }
    /// The largest value of this type not above `x` (directed rounding, for bounds that must
    /// stay outward when a host `f64` value becomes the firmware's `T`).
    fn lit_down(x: f64) -> Self {
        let v = Self::lit(x);
        if v.to_f64() > x {
            v.next_down_libm()
        } else {
            v
        }
    }
    /// The smallest value of this type not below `x`.
    fn lit_up(x: f64) -> Self {
        let v = Self::lit(x);
        if v.to_f64() < x {
            v.next_up_libm()
        } else {
            v
        }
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

impl<T: RealField + Copy + LibmMath> Real for T {}

/// `true` when every element of the iterator is finite.
pub fn all_finite<'a, T: Real + 'a>(values: impl IntoIterator<Item = &'a T>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}
