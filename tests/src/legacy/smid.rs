//! The SMID that firmware-core shipped until the dual-simplex rework, kept verbatim as a
//! test oracle (see [`super::lp`]).
#![allow(missing_docs, clippy::all)]

use super::lp::{dual_bound, find_feasible, minimize, FeasiblePoint, LpRows, LpSettings, LpStatus};
use firmware_core::model::{Model, ParamBox, Uncertainty};
pub use firmware_core::smid::Sample;
use firmware_core::InputError;
use firmware_core::Real;

use heapless::Deque;
use nalgebra::SVector;

/// `|center − φᵀθ| ≤ half_width`: one output's constraint from one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slab<T: Real, const P: usize> {
    /// Regressor `φ_i(x_k)`.
    pub regressor: SVector<T, P>,
    /// `a_{k,i} − F0_i(x_k) − (B̂u_k)_i`.
    pub center: T,
    /// `D_i + N_i + (Δ_B|B̂u_k|)_i + ρ_{k,i}`.
    pub half_width: T,
    /// `false` once the slab contains the whole current box (it can never cut again).
    pub useful: bool,
}

impl<T: Real, const P: usize> Slab<T, P> {
    /// Range `[min, max]` of `φᵀθ` over a box.
    fn range(&self, b: &ParamBox<T, P>) -> (T, T) {
        let mid = self.regressor.dot(&b.estimate());
        let rad = self.regressor.abs().dot(&b.half_width());
        (mid - rad, mid + rad)
    }
    /// `true` when the slab contains the whole box.
    fn contains_box(&self, b: &ParamBox<T, P>) -> bool {
        let (lo, hi) = self.range(b);
        lo >= self.center - self.half_width && hi <= self.center + self.half_width
    }
}

/// Result of one [`Smid::update`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SmidStatus {
    /// All `2p` LPs solved; `shrunk` tells whether any bound moved.
    Updated {
        /// Some bound moved inward.
        shrunk: bool,
    },
    /// No sample in the window can cut the box; nothing to do.
    NothingToDo,
    /// Some LPs hit the iteration limit, or phase 1 found the window infeasible within its
    /// tolerance without a certificate that proves it; the affected bounds were kept (still
    /// sound) and no fault is counted.
    SolverLimit,
    /// The slabs and the box **provably** have no common point (a verified Farkas
    /// certificate, or certified bounds that cross): `D`, `N` or the model were violated.
    /// A fault; the box is unchanged.
    Inconsistent,
}

/// Work done by one update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SmidReport {
    /// Outcome.
    pub status: SmidStatus,
    /// LP iterations (phase 1 and all `2p` phase-2 solves).
    pub lp_iterations: usize,
    /// Slabs that could still cut the box (entered the LPs).
    pub useful_slabs: usize,
}

/// Bounded-window SMID for `m` outputs and `p` parameters, window capacity `W` samples.
#[derive(Clone, Debug)]
pub struct Smid<T: Real, const M: usize, const P: usize, const W: usize> {
    theta: ParamBox<T, P>,
    noise_bound: SVector<T, M>,
    window: Deque<[Slab<T, P>; M], W>,
    settings: LpSettings<T>,
    faults: u32,
    updates: u32,
}

/// The LP rows of an update: the box (`2p` rows) first, then two rows per slab
/// (`φᵀθ ≤ c + r`, `−φᵀθ ≤ r − c`); a slab that can no longer cut the box is a zero row.
pub struct WindowRows<'a, T: Real, const M: usize, const P: usize, const W: usize> {
    smid: &'a Smid<T, M, P, W>,
}

impl<T: Real, const M: usize, const P: usize, const W: usize> LpRows<T, P>
    for WindowRows<'_, T, M, P, W>
{
    fn count(&self) -> usize {
        2 * P + 2 * M * self.smid.window.len()
    }
    fn row(&self, i: usize) -> Option<(SVector<T, P>, T)> {
        if i < 2 * P {
            let j = i / 2;
            let e = SVector::<T, P>::from_fn(|l, _| if l == j { T::one() } else { T::zero() });
            return if i.is_multiple_of(2) {
                Some((-e, -self.smid.theta.lo().get(j).copied()?))
            } else {
                Some((e, self.smid.theta.hi().get(j).copied()?))
            };
        }
        let k = i - 2 * P;
        let slab = self.smid.sample(k / (2 * M))?.get((k / 2) % M)?;
        if !slab.useful {
            return Some((SVector::zeros(), T::one()));
        }
        if k.is_multiple_of(2) {
            Some((slab.regressor, slab.center + slab.half_width))
        } else {
            Some((-slab.regressor, slab.half_width - slab.center))
        }
    }
}

impl<T: Real, const M: usize, const P: usize, const W: usize> Smid<T, M, P, W> {
    /// SMID starting from `theta` with sensor-noise bound `N ≥ 0` per output.
    pub fn new(theta: ParamBox<T, P>, noise_bound: SVector<T, M>) -> Result<Self, InputError> {
        check_nonnegative("noise_bound", noise_bound.iter())?;
        Ok(Self {
            theta,
            noise_bound,
            window: Deque::new(),
            settings: LpSettings::for_type(),
            faults: 0,
            updates: 0,
        })
    }
    /// The current box `Θ^j`.
    pub fn theta(&self) -> &ParamBox<T, P> {
        &self.theta
    }
    /// Samples in the window.
    pub fn window_len(&self) -> usize {
        self.window.len()
    }
    /// Inconsistent updates so far (each one a fault: `D`, `N` or the model was violated).
    pub fn faults(&self) -> u32 {
        self.faults
    }
    /// Updates so far.
    pub fn updates(&self) -> u32 {
        self.updates
    }
    /// The `k`-th oldest sample's slabs, in O(1) (the ring buffer's two slices).
    fn sample(&self, k: usize) -> Option<&[Slab<T, P>; M]> {
        let (front, back) = self.window.as_slices();
        front
            .get(k)
            .or_else(|| back.get(k.checked_sub(front.len())?))
    }
    /// The LP rows an update would solve over (for diagnostics and tests).
    pub fn lp_rows(&self) -> WindowRows<'_, T, M, P, W> {
        WindowRows { smid: self }
    }

    /// Adds a sample (evicting the oldest when the window is full). The slab uses the
    /// uncertainty's `D` and `Δ_B`; its parameter box is ignored (SMID owns the box).
    /// Rejects non-finite samples without touching the window.
    pub fn push(
        &mut self,
        model: &impl Model<T, M, P>,
        unc: &Uncertainty<T, M, P>,
        sample: &Sample<T, M>,
    ) -> Result<(), InputError> {
        sample.x.check("sample_state")?;
        check_finite("sample_input", sample.u.iter())?;
        check_finite("sample_accel", sample.accel.iter())?;
        let f0 = model.known_part(&sample.x);
        let b_hat = model.input_matrix(&sample.x);
        let phi = model.regressor(&sample.x);
        let bu = b_hat * sample.u;
        let bu_abs = b_hat.abs() * sample.u.abs();
        let theta_abs = self.theta.max_abs();
        let rho = T::gamma(4 * (P + M) + 16);
        let mut slabs = [Slab {
            regressor: SVector::zeros(),
            center: T::zero(),
            half_width: T::zero(),
            useful: false,
        }; M];
        for (i, slab) in slabs.iter_mut().enumerate() {
            let get = |v: &SVector<T, M>| v.get(i).copied().unwrap_or_else(T::zero);
            let regressor: SVector<T, P> = phi.row(i).transpose();
            let gain_term = unc.input_gain.row(i).dot(&bu.abs().transpose());
            let magnitude = get(&sample.accel).abs()
                + get(&f0).abs()
                + get(&bu_abs)
                + regressor.abs().dot(&theta_abs);
            let half_width = (get(&unc.disturbance) + get(&self.noise_bound))
                * (T::one() + T::gamma(2))
                + gain_term
                + rho * magnitude;
            *slab = Slab {
                regressor,
                center: get(&sample.accel) - get(&f0) - get(&bu),
                half_width,
                useful: true,
            };
            slab.useful = !slab.contains_box(&self.theta);
        }
        if !slabs.iter().all(|s| {
            s.regressor.iter().all(|v| v.is_finite())
                && s.center.is_finite()
                && s.half_width.is_finite()
        }) {
            return Err(InputError::NonFinite("sample"));
        }
        if self.window.is_full() {
            self.window.pop_front();
        }
        // Cannot fail after the pop; a failure would only drop this sample (still sound).
        let _ = self.window.push_back(slabs);
        Ok(())
    }

    /// One SMID update over the window (2p LPs). See the module docs for soundness.
    pub fn update(&mut self) -> SmidReport {
        self.updates = self.updates.saturating_add(1);
        let theta = self.theta;
        let mut useful = 0;
        for sample in self.window.iter_mut() {
            for slab in sample.iter_mut() {
                slab.useful = slab.useful && !slab.contains_box(&theta);
                useful += usize::from(slab.useful);
            }
        }
        let mut report = SmidReport {
            status: SmidStatus::NothingToDo,
            lp_iterations: 0,
            useful_slabs: useful,
        };
        if useful == 0 {
            return report;
        }
        let rows = WindowRows { smid: self };
        let mut iterations = 0;
        let theta_abs = theta.max_abs();
        let start = match find_feasible(&rows, &theta.estimate(), &self.settings, &mut iterations) {
            Ok(Ok(start)) => start,
            Ok(Err(sol)) if sol.status == LpStatus::Infeasible => {
                report.lp_iterations = iterations;
                // A fault only when proven: the Farkas certificate's bound of 0 over the
                // rows and the box must be positive. Otherwise the window is merely hard.
                let weights = sol
                    .active
                    .iter()
                    .copied()
                    .zip(sol.multipliers.iter().copied())
                    .chain(sol.infeasible_row);
                let proven = dual_bound(&rows, &SVector::zeros(), weights, &theta_abs)
                    .is_some_and(|b| b > T::zero());
                if proven {
                    report.status = SmidStatus::Inconsistent;
                    self.faults = self.faults.saturating_add(1);
                } else {
                    report.status = SmidStatus::SolverLimit;
                }
                return report;
            }
            _ => {
                report.lp_iterations = iterations;
                report.status = SmidStatus::SolverLimit;
                return report;
            }
        };
        let (mut lo, mut hi) = (*theta.lo(), *theta.hi());
        let mut limited = false;
        let mut warm: FeasiblePoint<T, P> = start;
        for j in 0..P {
            for sign in [T::one(), -T::one()] {
                let c = SVector::<T, P>::from_fn(|l, _| if l == j { sign } else { T::zero() });
                let bound = match minimize(&c, &rows, &warm, &self.settings) {
                    Ok(sol) => {
                        iterations += sol.iterations;
                        let weights = sol
                            .active
                            .iter()
                            .copied()
                            .zip(sol.multipliers.iter().copied());
                        let cert = if sol.status == LpStatus::Optimal {
                            dual_bound(&rows, &c, weights, &theta_abs)
                        } else {
                            None
                        };
                        if sol.status == LpStatus::Optimal || sol.status == LpStatus::IterationLimit
                        {
                            warm = FeasiblePoint {
                                x: sol.x,
                                active: sol.active,
                            };
                        }
                        cert
                    }
                    Err(_) => None,
                };
                match (bound, sign > T::zero()) {
                    (Some(b), true) => {
                        if let Some(l) = lo.get_mut(j) {
                            *l = l.max(b);
                        }
                    }
                    (Some(b), false) => {
                        if let Some(h) = hi.get_mut(j) {
                            *h = h.min(-b);
                        }
                    }
                    (None, _) => limited = true,
                }
            }
        }
        report.lp_iterations = iterations;
        match ParamBox::new(lo, hi) {
            Ok(new_box) => {
                let shrunk = new_box != theta;
                self.theta = new_box;
                report.status = if limited {
                    SmidStatus::SolverLimit
                } else {
                    SmidStatus::Updated { shrunk }
                };
            }
            Err(_) => {
                // Certified bounds crossed: the feasible set is empty.
                self.faults = self.faults.saturating_add(1);
                report.status = SmidStatus::Inconsistent;
            }
        }
        report
    }
}

fn check_finite<'a, T: Real + 'a>(
    name: &'static str,
    v: impl IntoIterator<Item = &'a T>,
) -> Result<(), InputError> {
    if v.into_iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(InputError::NonFinite(name))
    }
}
fn check_nonnegative<'a, T: Real + 'a>(
    name: &'static str,
    v: impl IntoIterator<Item = &'a T> + Clone,
) -> Result<(), InputError> {
    check_finite(name, v.clone())?;
    if v.into_iter().all(|x| *x >= T::zero()) {
        Ok(())
    } else {
        Err(InputError::Negative(name))
    }
}
