//! The desired output trajectory: an instantaneous sample `(y*, ẏ*, ÿ*)` and a sound
//! magnitude box of the trajectory over a control interval (needed by the sound tube
//! step of SPEC §3, which bounds `Δ_F(x*)` over the whole interval, not at its ends).

use crate::error::{check_finite, check_nonnegative, InputError};
use crate::model::OutputState;
use crate::Real;
use nalgebra::SVector;

/// A reference sample: desired outputs, rates and accelerations at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference<T: Real, const M: usize> {
    /// `y*`.
    pub y: SVector<T, M>,
    /// `ẏ*`.
    pub ydot: SVector<T, M>,
    /// `ÿ*`.
    pub yddot: SVector<T, M>,
}

impl<T: Real, const M: usize> Reference<T, M> {
    /// A reference sample.
    pub fn new(y: SVector<T, M>, ydot: SVector<T, M>, yddot: SVector<T, M>) -> Self {
        Self { y, ydot, yddot }
    }
    /// A reference that holds `y` at rest.
    pub fn hold(y: SVector<T, M>) -> Self {
        Self::new(y, SVector::zeros(), SVector::zeros())
    }
    /// The nominal state `x* = (y*, ẏ*)`.
    pub fn state(&self) -> OutputState<T, M> {
        OutputState::new(self.y, self.ydot)
    }
    /// Rejects NaN/±∞.
    pub fn check(&self) -> Result<(), InputError> {
        check_finite(
            "reference",
            self.y
                .iter()
                .chain(self.ydot.iter())
                .chain(self.yddot.iter()),
        )
    }
}

/// Element-wise magnitude bounds of a reference over an interval `[t_a, t_b]`:
/// `|y*(t)| ≤ y_abs`, `|ẏ*(t)| ≤ ydot_abs`, `|ÿ*(t)| ≤ yddot_abs` and
/// `|ÿ*(t) − ÿ*(t_a)| ≤ yddot_change` for every `t` in it (the last is how far the reference
/// acceleration drifts from its value at the start of a held control period, SPEC §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceBounds<T: Real, const M: usize> {
    /// Bound of `|y*|`.
    pub y_abs: SVector<T, M>,
    /// Bound of `|ẏ*|`.
    pub ydot_abs: SVector<T, M>,
    /// Bound of `|ÿ*|`.
    pub yddot_abs: SVector<T, M>,
    /// Bound of `|ÿ*(t) − ÿ*(t_a)|`.
    pub yddot_change: SVector<T, M>,
}

impl<T: Real, const M: usize> ReferenceBounds<T, M> {
    /// Bounds over `[t_k, t_k + h]` from the two end samples and a bound `jerk_abs` of
    /// `|d³y*/dt³|` on the interval. Every `t` in the interval lies within `h/2` of an
    /// end, and a function whose derivative is bounded by `L` moves at most `L h/2`
    /// from its value there; applied from `ÿ*` up to `y*`:
    ///
    /// ```text
    /// |ÿ*| ≤ max(|ÿ*_k|, |ÿ*_k+1|) + J h/2,   |ẏ*| ≤ max(|ẏ*_k|, |ẏ*_k+1|) + (h/2) sup|ÿ*|,
    /// |y*| ≤ max(|y*_k|, |y*_k+1|) + (h/2) sup|ẏ*|,   |ÿ*(t) − ÿ*_k| ≤ J h.
    /// ```
    pub fn over_step(
        start: &Reference<T, M>,
        end: &Reference<T, M>,
        h: T,
        jerk_abs: &SVector<T, M>,
    ) -> Result<Self, InputError> {
        start.check()?;
        end.check()?;
        check_nonnegative("step", core::iter::once(&h))?;
        check_nonnegative("jerk_bound", jerk_abs.iter())?;
        let half = h * T::lit(0.5);
        let hull = |a: &SVector<T, M>, b: &SVector<T, M>| a.zip_map(b, |p, q| p.abs().max(q.abs()));
        let yddot_abs = hull(&start.yddot, &end.yddot) + jerk_abs * half;
        let ydot_abs = hull(&start.ydot, &end.ydot) + yddot_abs * half;
        let y_abs = hull(&start.y, &end.y) + ydot_abs * half;
        Ok(Self {
            y_abs,
            ydot_abs,
            yddot_abs,
            yddot_change: jerk_abs * h,
        })
    }
    /// The element-wise larger of two boxes: a bound over the union of their intervals (the
    /// changes must be measured from the same start).
    pub fn join(&self, other: &Self) -> Self {
        let max = |a: &SVector<T, M>, b: &SVector<T, M>| a.zip_map(b, |p, q| p.max(q));
        Self {
            y_abs: max(&self.y_abs, &other.y_abs),
            ydot_abs: max(&self.ydot_abs, &other.ydot_abs),
            yddot_abs: max(&self.yddot_abs, &other.yddot_abs),
            yddot_change: max(&self.yddot_change, &other.yddot_change),
        }
    }
    /// The degenerate bound of a single instant (used when `h = 0`).
    pub fn at(sample: &Reference<T, M>) -> Self {
        Self {
            y_abs: sample.y.abs(),
            ydot_abs: sample.ydot.abs(),
            yddot_abs: sample.yddot.abs(),
            yddot_change: SVector::zeros(),
        }
    }
}
