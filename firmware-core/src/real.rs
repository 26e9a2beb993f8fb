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

/// The transcendental functions of this crate and of user models, from the `libm` crate
/// for both float types (module docs: the same bits on the host and the target).
///
/// **The rule for a model** (`docs/your-own-system.md`): call these, never `RealField`'s
/// `sin`, `cos`, `exp`, … — on a `std` host those come from the C library and a
/// processor-in-the-loop run would no longer be bit-identical to the host run. `sqrt`,
/// `abs` and the arithmetic operators are correctly rounded everywhere and may be used
/// directly; `sqrt_libm` is here for symmetry.
pub trait LibmMath: Sized {
    /// `e^x`.
    fn exp_libm(self) -> Self;
    /// `e^x − 1`, accurate near 0.
    fn exp_m1_libm(self) -> Self;
    /// `x^y`.
    fn pow_libm(self, y: Self) -> Self;
    /// `ln x`.
    fn ln_libm(self) -> Self;
    /// `ln(1 + x)`, accurate near 0.
    fn ln_1p_libm(self) -> Self;
    /// `√x` (correctly rounded).
    fn sqrt_libm(self) -> Self;
    /// `∛x`.
    fn cbrt_libm(self) -> Self;
    /// `√(x² + y²)` without undue overflow.
    fn hypot_libm(self, y: Self) -> Self;
    /// `sin x`.
    fn sin_libm(self) -> Self;
    /// `cos x`.
    fn cos_libm(self) -> Self;
    /// `tan x`.
    fn tan_libm(self) -> Self;
    /// `arcsin x`.
    fn asin_libm(self) -> Self;
    /// `arccos x`.
    fn acos_libm(self) -> Self;
    /// `arctan x`.
    fn atan_libm(self) -> Self;
    /// The angle of `(x, y) = (other, self)`: `atan2(self, other)`, in `[−π, π]`.
    fn atan2_libm(self, other: Self) -> Self;
    /// `sinh x`.
    fn sinh_libm(self) -> Self;
    /// `cosh x`.
    fn cosh_libm(self) -> Self;
    /// `tanh x`.
    fn tanh_libm(self) -> Self;
    /// The next representable value below `self` (`−∞` stays, NaN stays NaN).
    fn next_down_libm(self) -> Self;
    /// The next representable value above `self`.
    fn next_up_libm(self) -> Self;
    /// The smallest positive normal number (`f32::MIN_POSITIVE`, `f64::MIN_POSITIVE`).
    fn smallest_normal() -> Self;
}

/// Implements [`LibmMath`] for a float type from the `libm` functions of its precision.
macro_rules! libm_math {
    ($t:ty, $exp:ident, $expm1:ident, $pow:ident, $ln:ident, $ln1p:ident, $sqrt:ident,
     $cbrt:ident, $hypot:ident, $sin:ident, $cos:ident, $tan:ident, $asin:ident,
     $acos:ident, $atan:ident, $atan2:ident, $sinh:ident, $cosh:ident, $tanh:ident,
     $nextafter:ident) => {
        impl LibmMath for $t {
            fn exp_libm(self) -> Self {
                libm::$exp(self)
            }
            fn exp_m1_libm(self) -> Self {
                libm::$expm1(self)
            }
            fn pow_libm(self, y: Self) -> Self {
                libm::$pow(self, y)
            }
            fn ln_libm(self) -> Self {
                libm::$ln(self)
            }
            fn ln_1p_libm(self) -> Self {
                libm::$ln1p(self)
            }
            fn sqrt_libm(self) -> Self {
                libm::$sqrt(self)
            }
            fn cbrt_libm(self) -> Self {
                libm::$cbrt(self)
            }
            fn hypot_libm(self, y: Self) -> Self {
                libm::$hypot(self, y)
            }
            fn sin_libm(self) -> Self {
                libm::$sin(self)
            }
            fn cos_libm(self) -> Self {
                libm::$cos(self)
            }
            fn tan_libm(self) -> Self {
                libm::$tan(self)
            }
            fn asin_libm(self) -> Self {
                libm::$asin(self)
            }
            fn acos_libm(self) -> Self {
                libm::$acos(self)
            }
            fn atan_libm(self) -> Self {
                libm::$atan(self)
            }
            fn atan2_libm(self, other: Self) -> Self {
                libm::$atan2(self, other)
            }
            fn sinh_libm(self) -> Self {
                libm::$sinh(self)
            }
            fn cosh_libm(self) -> Self {
                libm::$cosh(self)
            }
            fn tanh_libm(self) -> Self {
                libm::$tanh(self)
            }
            fn next_down_libm(self) -> Self {
                libm::$nextafter(self, <$t>::NEG_INFINITY)
            }
            fn next_up_libm(self) -> Self {
                libm::$nextafter(self, <$t>::INFINITY)
            }
            fn smallest_normal() -> Self {
                <$t>::MIN_POSITIVE
            }
        }
    };
}

libm_math!(
    f32, expf, expm1f, powf, logf, log1pf, sqrtf, cbrtf, hypotf, sinf, cosf, tanf, asinf, acosf,
    atanf, atan2f, sinhf, coshf, tanhf, nextafterf
);
libm_math!(
    f64, exp, expm1, pow, log, log1p, sqrt, cbrt, hypot, sin, cos, tan, asin, acos, atan, atan2,
    sinh, cosh, tanh, nextafter
);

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

#[cfg(test)]
mod tests {
    use super::LibmMath;

    /// Each function of both precisions is the one its name says: the `f32` and `f64`
    /// versions agree with each other and with an identity they must satisfy.
    #[test]
    fn libm_functions_are_the_named_functions_in_both_precisions() {
        type Pair = (&'static str, fn(f32) -> f32, fn(f64) -> f64);
        let unary: [Pair; 15] = [
            ("exp", f32::exp_libm, f64::exp_libm),
            ("exp_m1", f32::exp_m1_libm, f64::exp_m1_libm),
            ("ln", f32::ln_libm, f64::ln_libm),
            ("ln_1p", f32::ln_1p_libm, f64::ln_1p_libm),
            ("sqrt", f32::sqrt_libm, f64::sqrt_libm),
            ("cbrt", f32::cbrt_libm, f64::cbrt_libm),
            ("sin", f32::sin_libm, f64::sin_libm),
            ("cos", f32::cos_libm, f64::cos_libm),
            ("tan", f32::tan_libm, f64::tan_libm),
            ("asin", f32::asin_libm, f64::asin_libm),
            ("acos", f32::acos_libm, f64::acos_libm),
            ("atan", f32::atan_libm, f64::atan_libm),
            ("sinh", f32::sinh_libm, f64::sinh_libm),
            ("cosh", f32::cosh_libm, f64::cosh_libm),
            ("tanh", f32::tanh_libm, f64::tanh_libm),
        ];
        for x in [0.1f64, 0.37, 0.5, 0.9] {
            for (name, f, g) in unary {
                let (a, b) = (f64::from(f(x as f32)), g(x));
                assert!(
                    (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                    "{name}({x}): {a} vs {b}"
                );
            }
            let (s, c) = (x.sin_libm(), x.cos_libm());
            assert!((s * s + c * c - 1.0).abs() < 1e-15);
            assert!((x.tan_libm() - s / c).abs() < 1e-15);
            assert!((x.sin_libm().asin_libm() - x).abs() < 1e-15);
            assert!((x.cos_libm().acos_libm() - x).abs() < 1e-15);
            assert!((x.tan_libm().atan_libm() - x).abs() < 1e-15);
            assert!((x.tanh_libm() - x.sinh_libm() / x.cosh_libm()).abs() < 1e-15);
            assert!((x.exp_libm().ln_libm() - x).abs() < 1e-15);
            assert!((x.exp_m1_libm().ln_1p_libm() - x).abs() < 1e-15);
            assert!((x.cbrt_libm().pow_libm(3.0) - x).abs() < 1e-15);
            assert!((x.sqrt_libm() * x.sqrt_libm() - x).abs() < 1e-15);
            // atan2(y, x) is the angle of (x, y).
            assert!((x.sin_libm().atan2_libm(x.cos_libm()) - x).abs() < 1e-15);
            assert!(
                ((x as f32).sin_libm().atan2_libm((x as f32).cos_libm()) - x as f32).abs() < 1e-6
            );
            assert!((3.0f64.hypot_libm(4.0) - 5.0).abs() < 1e-15);
            assert!((3.0f32.hypot_libm(4.0) - 5.0).abs() < 1e-6);
        }
    }
}
