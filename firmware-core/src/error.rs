//! The crate's input error: every rejected input names the quantity that was wrong.

/// Why an input was rejected. The `&'static str` names the offending quantity
/// (for example `"phi"`, `"alpha"`, `"theta_lo"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputError {
    /// A value was NaN or ±∞.
    NonFinite(&'static str),
    /// A value that must be strictly positive was zero or negative.
    NotPositive(&'static str),
    /// A value that must be non-negative was negative.
    Negative(&'static str),
    /// A box had `lo > hi` in the given component.
    InvertedBox {
        /// Which box.
        name: &'static str,
        /// The offending component.
        index: usize,
    },
    /// A value was outside its admissible range (e.g. `α` outside `[α_lo, α_hi]`,
    /// `Δ_B` with `(I − Δ_B)` not invertible with a non-negative inverse).
    OutOfRange(&'static str),
    /// The nominal input matrix `B̂(x)` could not be inverted at this state.
    SingularInputMatrix,
}

impl core::fmt::Display for InputError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            InputError::NonFinite(n) => write!(f, "{n} is not finite"),
            InputError::NotPositive(n) => write!(f, "{n} must be > 0"),
            InputError::Negative(n) => write!(f, "{n} must be >= 0"),
            InputError::InvertedBox { name, index } => {
                write!(
                    f,
                    "{name}: lower bound above upper bound in component {index}"
                )
            }
            InputError::OutOfRange(n) => write!(f, "{n} is out of its admissible range"),
            InputError::SingularInputMatrix => write!(f, "nominal input matrix is singular"),
        }
    }
}

/// A standard error (`core::error::Error`, so `?` converts it into `Box<dyn Error>` on the
/// host, and it composes with other error types).
impl core::error::Error for InputError {}

/// Checks that every element is finite.
pub(crate) fn check_finite<'a, T: crate::Real + 'a>(
    name: &'static str,
    values: impl IntoIterator<Item = &'a T>,
) -> Result<(), InputError> {
    if crate::real::all_finite(values) {
        Ok(())
    } else {
        Err(InputError::NonFinite(name))
    }
}

/// Checks that every element is finite and non-negative.
pub(crate) fn check_nonnegative<'a, T: crate::Real + 'a>(
    name: &'static str,
    values: impl IntoIterator<Item = &'a T> + Clone,
) -> Result<(), InputError> {
    check_finite(name, values.clone())?;
    if values.into_iter().all(|v| *v >= T::zero()) {
        Ok(())
    } else {
        Err(InputError::Negative(name))
    }
}

/// Checks that every element is finite and strictly positive.
pub(crate) fn check_positive<'a, T: crate::Real + 'a>(
    name: &'static str,
    values: impl IntoIterator<Item = &'a T> + Clone,
) -> Result<(), InputError> {
    check_finite(name, values.clone())?;
    if values.into_iter().all(|v| *v > T::zero()) {
        Ok(())
    } else {
        Err(InputError::NotPositive(name))
    }
}
