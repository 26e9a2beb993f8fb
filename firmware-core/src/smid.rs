//! Bounded-window set-membership identification (SPEC §6, thesis Algorithm 1 with the
//! intersection corrected, SPEC §9.2).
//!
//! Every sample `k` (state `x_k`, the input `u_k` **applied when the acceleration was
//! measured**, measured acceleration `a_k = ÿ(t_k) + n_k`, `|n_k| ≤ N`) and output `i`
//! gives a slab that contains the true `θ`:
//!
//! ```text
//! | a_{k,i} − F0_i(x_k) − (B̂ u_k)_i − φ_i(x_k)ᵀ θ | ≤ D_i + N_i + (Δ_B |B̂ u_k|)_i + ρ_{k,i}
//! ```
//!
//! (`Δ_B` enters because `B u = B̂u + B̃B̂u`; `ρ` is the rounding allowance below). Outputs
//! that share parameters all contribute slabs (the drag model's three axes all bound `C_d`).
//! The window keeps the last `W` samples (const generic). An update solves, for each
//! parameter `j`, `min θ_j` and `max θ_j` over the window's slabs and the previous box
//! (`2p` LPs, [`crate::lp`]), then intersects: `θ_lo ← max(new, old)`,
//! `θ_hi ← min(new, old)` — monotone by construction.
//!
//! **Coordinates of the box.** The LPs are solved in `z = diag(θ̃)⁻¹ (θ − θ̂)`, where the box
//! is `[−1, 1]ᵖ` whatever the parameters' sizes (wing rock: `a1 ≈ −33`, `a4 ≈ 0.1`), each slab
//! a unit row `l ≤ ĝᵀz ≤ u` with `ĝ = diag(θ̃)φ/ν`, `ν = ‖diag(θ̃)φ‖`. So no large coefficient
//! sets the tolerance of a small one. The rows are computed once per update (not at every
//! read), only for slabs that can still cut the box.
//!
//! **Work bounded per call, warm started.** An update is a job: [`Smid::begin_update`] snapshots
//! the box, [`Smid::step`] does at most a given amount of work (the row transformation in
//! one call, then LP pivots and solves) and can be called again until it returns the report.
//! Each bound's LP starts from that bound's basis of the previous update when it still
//! exists (a new sample only adds rows, so the basis stays dual feasible and typically needs
//! a pivot or none), else from the box corner (dual feasible for `±e_j`, so no phase 1). The
//! dual simplex keeps every iterate dual feasible, so an LP stopped by the budget still gives a
//! sound bound and resumes where it stopped. Samples that arrive while a job runs wait in a
//! queue of [`PENDING`] samples (the window must not shift under the LPs); when that queue is
//! full the oldest waiting sample is dropped and counted ([`Smid::samples_dropped`]).
//!
//! **Soundness against rounding, and the outward tolerance.** The new bounds are not the
//! LP's optimal values. Each is a *dual certificate* ([`crate::lp::certified_bound`]): the
//! LP's multipliers are carried back to the θ-space slabs as stored (`y_i = θ̃_j λ_i / ν_i`),
//! and weak duality over those slabs and the previous box, evaluated with a rigorous
//! floating-point allowance, gives the bound whatever the accuracy of the LP. The slab itself
//! is widened by `ρ = γ_{4(p+m)+16} (|a_i| + |F0_i| + Σ_j |B̂_ij u_j| + |φ_i|ᵀ max|θ|)`, which
//! covers the rounding of its evaluation and of the state and measurement to the working
//! precision, and by the rounding of its storage relative to the origin `θ₀` (the centre
//! `c − φᵀθ₀` is formed in f64, where the products are exact, and rounded to `T`; the
//! difference, plus the f64 sum's `γ_{p+2}` allowance, is added to the half width rounded up).
//! This is the whole "outward rounding": nothing is tuned.
//!
//! An empty feasible set means the bounds `D`, `N` or the model were violated: the update
//! reports [`SmidStatus::Inconsistent`], counts a fault and leaves the box unchanged. Faults
//! are certified too: an LP's infeasibility verdict counts only when its Farkas ray, checked
//! with the same rigorous bound (`c = 0`), proves the set empty within the box; certified
//! bounds that cross are proof as well. An unproven verdict is [`SmidStatus::SolverLimit`]:
//! box kept, no fault.

use crate::error::{check_finite, check_nonnegative, InputError};
use crate::lp::{
    self, certified_bound, corner_basis, Active, Basis, DualTerm, LpRows, LpSettings, LpStatus, Row,
};
use crate::model::{Model, OutputState, ParamBox, Uncertainty};
use crate::Real;
use heapless::{Deque, Vec};
use nalgebra::SVector;

/// Samples that can wait while an update job runs (module docs).
pub const PENDING: usize = 4;

/// Pivots one bound's LP may take in one update before its (sound, looser) bound is used.
pub const PIVOTS_PER_BOUND: usize = 64;

/// `|center − φᵀ(θ − θ₀)| ≤ half_width`: one output's constraint from one sample, in
/// coordinates relative to the window's origin `θ₀` ([`Smid::origin`], the prior box's centre).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slab<T: Real, const P: usize> {
    /// Regressor `φ_i(x_k)`.
    pub regressor: SVector<T, P>,
    /// `a_{k,i} − F0_i(x_k) − (B̂u_k)_i − φ_i(x_k)ᵀθ₀`.
    pub center: T,
    /// `D_i + N_i + (Δ_B|B̂u_k|)_i + ρ_{k,i}`.
    pub half_width: T,
    /// `false` once the slab contains the whole current box (it can never cut again).
    pub useful: bool,
}

impl<T: Real, const P: usize> Slab<T, P> {
    /// Range `[min, max]` of `φᵀ(θ − θ₀)` over a box.
    fn range(&self, b: &ParamBox<T, P>, origin: &SVector<T, P>) -> (T, T) {
        let mid = self.regressor.dot(&(b.estimate() - origin));
        let rad = self.regressor.abs().dot(&b.half_width());
        (mid - rad, mid + rad)
    }
    /// `true` when the slab contains the whole box (a filter: an error here only costs work).
    fn contains_box(&self, b: &ParamBox<T, P>, origin: &SVector<T, P>) -> bool {
        let (lo, hi) = self.range(b, origin);
        lo >= self.center - self.half_width && hi <= self.center + self.half_width
    }
}

/// One identification sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<T: Real, const M: usize> {
    /// State `x_k` at the measurement instant.
    pub x: OutputState<T, M>,
    /// Input applied at that instant (under zero-order hold: the previous command).
    pub u: SVector<T, M>,
    /// Measured output acceleration `a_k`.
    pub accel: SVector<T, M>,
}

/// Result of one update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SmidStatus {
    /// All `2p` LPs solved; `shrunk` tells whether any bound moved.
    Updated {
        /// Some bound moved inward.
        shrunk: bool,
    },
    /// No sample in the window can cut the box; nothing to do.
    NothingToDo,
    /// Some LP stopped early (its pivot cap, or a numerically singular basis) and its sound
    /// but looser bound was used, or an infeasibility verdict could not be proven (box kept,
    /// no fault).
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
    /// LP pivots over all `2p` solves.
    pub lp_iterations: usize,
    /// Slabs that could still cut the box (entered the LPs).
    pub useful_slabs: usize,
    /// [`Smid::step`] calls the update took.
    pub steps: usize,
}

/// One slab as a unit row in the update's box coordinates (`nu = 0`: not in the LP).
#[derive(Clone, Copy, Debug, PartialEq)]
struct ZRow<T: Real, const P: usize> {
    normal: SVector<T, P>,
    lower: T,
    upper: T,
    nu: T,
}

impl<T: Real, const P: usize> ZRow<T, P> {
    fn absent() -> Self {
        Self {
            normal: SVector::zeros(),
            lower: T::zero(),
            upper: T::zero(),
            nu: T::zero(),
        }
    }
}

/// An update in progress (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Job<T: Real, const P: usize> {
    theta: ParamBox<T, P>,
    /// The box relative to the origin, outward.
    dlo: SVector<T, P>,
    dhi: SVector<T, P>,
    /// The box's centre relative to the origin.
    center: SVector<T, P>,
    scale: SVector<T, P>,
    zlo: SVector<T, P>,
    zhi: SVector<T, P>,
    transformed: bool,
    /// Next LP: `2j` is `min θ_j`, `2j + 1` is `max θ_j`.
    lp: usize,
    /// Where the current LP stopped (budget), with the pivots it has taken.
    resume: Option<(Basis<P>, usize)>,
    hint: Option<SVector<T, P>>,
    lo: SVector<T, P>,
    hi: SVector<T, P>,
    limited: bool,
    infeasible: bool,
    iterations: usize,
    useful: usize,
    steps: usize,
    /// Sequence number of the window's first sample when the job began.
    first_seq: u32,
}

/// Bounded-window SMID for `m` outputs and `p` parameters, window capacity `W` samples.
#[derive(Clone, Debug)]
pub struct Smid<T: Real, const M: usize, const P: usize, const W: usize> {
    theta: ParamBox<T, P>,
    origin: SVector<T, P>,
    noise_bound: SVector<T, M>,
    window: Deque<[Slab<T, P>; M], W>,
    pending: Deque<[Slab<T, P>; M], PENDING>,
    rows: Vec<[ZRow<T, P>; M], W>,
    job: Option<Job<T, P>>,
    /// Each bound's last basis, with the sequence number of the window's first sample its
    /// rows are numbered from.
    warm: [[Option<(Basis<P>, u32)>; 2]; P],
    /// Sequence number of the window's first sample.
    first_seq: u32,
    settings: LpSettings<T>,
    faults: u32,
    updates: u32,
    dropped: u32,
}

/// The update's rows in box coordinates (module docs), one slot per slab of the window.
struct BoxRows<'a, T: Real, const M: usize, const P: usize, const W: usize> {
    rows: &'a Vec<[ZRow<T, P>; M], W>,
}

impl<T: Real, const M: usize, const P: usize, const W: usize> LpRows<T, P>
    for BoxRows<'_, T, M, P, W>
{
    fn count(&self) -> usize {
        self.rows.len() * M
    }
    fn row(&self, i: usize) -> Option<Row<T, P>> {
        let z = self.rows.get(i / M)?.get(i % M)?;
        (z.nu > T::zero()).then_some(Row {
            normal: z.normal,
            lower: z.lower,
            upper: z.upper,
        })
    }
    fn for_each_row(&self, mut f: impl FnMut(usize, &Row<T, P>)) {
        let mut i = 0;
        for sample in self.rows.iter() {
            for z in sample.iter() {
                if z.nu > T::zero() {
                    f(
                        i,
                        &Row {
                            normal: z.normal,
                            lower: z.lower,
                            upper: z.upper,
                        },
                    );
                }
                i += 1;
            }
        }
    }
}

impl<T: Real, const M: usize, const P: usize, const W: usize> Smid<T, M, P, W> {
    /// SMID starting from `theta` with sensor-noise bound `N ≥ 0` per output.
    pub fn new(theta: ParamBox<T, P>, noise_bound: SVector<T, M>) -> Result<Self, InputError> {
        check_nonnegative("noise_bound", noise_bound.iter())?;
        Ok(Self {
            theta,
            origin: theta.estimate(),
            noise_bound,
            window: Deque::new(),
            pending: Deque::new(),
            rows: Vec::new(),
            job: None,
            warm: [[None; 2]; P],
            first_seq: 0,
            settings: LpSettings::for_type(),
            faults: 0,
            updates: 0,
            dropped: 0,
        })
    }
    /// The current box `Θ^j`.
    pub fn theta(&self) -> &ParamBox<T, P> {
        &self.theta
    }
    /// The origin `θ₀` the slabs are stored relative to: the prior box's centre.
    pub fn origin(&self) -> &SVector<T, P> {
        &self.origin
    }
    /// Samples in the window.
    pub fn window_len(&self) -> usize {
        self.window.len()
    }
    /// Inconsistent updates so far (each one a fault: `D`, `N` or the model was violated).
    pub fn faults(&self) -> u32 {
        self.faults
    }
    /// Updates completed so far.
    pub fn updates(&self) -> u32 {
        self.updates
    }
    /// `true` while an update job runs.
    pub fn busy(&self) -> bool {
        self.job.is_some()
    }
    /// Samples dropped because the queue of samples waiting for a running job was full.
    pub fn samples_dropped(&self) -> u32 {
        self.dropped
    }
    fn commit(&mut self, slabs: [Slab<T, P>; M]) {
        if self.window.is_full() {
            self.window.pop_front();
            self.first_seq = self.first_seq.wrapping_add(1);
        }
        // Cannot fail after the pop; a failure would only drop this sample (still sound).
        let _ = self.window.push_back(slabs);
    }

    /// Adds a sample (evicting the oldest when the window is full; while an update runs, it
    /// waits in the pending queue). The slab uses the uncertainty's `D` and `Δ_B`; its
    /// parameter box is ignored (SMID owns the box). Rejects non-finite samples without
    /// touching the window.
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
            // Relative to the origin: `c − φᵀθ₀` in f64 (the products of T values are exact
            // there), rounded to T; the half width takes that rounding (exact in f64) and the
            // f64 sum's, rounded up.
            let raw = get(&sample.accel) - get(&f0) - get(&bu);
            let (mut shifted, mut size) = (raw.to_f64(), raw.abs().to_f64());
            for (p, o) in regressor.iter().zip(self.origin.iter()) {
                let t = p.to_f64() * o.to_f64();
                shifted -= t;
                size += t.abs();
            }
            let center = T::lit(shifted);
            let centering = (center.to_f64() - shifted).abs() + <f64 as Real>::gamma(P + 2) * size;
            let half_width = (get(&unc.disturbance) + get(&self.noise_bound))
                * (T::one() + T::gamma(2))
                + gain_term
                + rho * magnitude
                + T::lit_up(centering);
            *slab = Slab {
                regressor,
                center,
                half_width,
                useful: true,
            };
            slab.useful = !slab.contains_box(&self.theta, &self.origin);
        }
        if !slabs.iter().all(|s| {
            s.regressor.iter().all(|v| v.is_finite())
                && s.center.is_finite()
                && s.half_width.is_finite()
        }) {
            return Err(InputError::NonFinite("sample"));
        }
        if self.job.is_some() {
            if self.pending.is_full() {
                self.pending.pop_front();
                self.dropped = self.dropped.saturating_add(1);
            }
            let _ = self.pending.push_back(slabs);
        } else {
            self.commit(slabs);
        }
        Ok(())
    }

    /// One whole update over the window (2p LPs), with no work limit. See the module docs.
    pub fn update(&mut self) -> SmidReport {
        if self.job.is_none() {
            if let Some(report) = self.begin_update() {
                return report;
            }
        }
        loop {
            if let Some(report) = self.step(usize::MAX) {
                return report;
            }
        }
    }

    /// Starts an update job on the current window and box; returns the report at once when
    /// the window is empty (a job without a slab that can cut the box ends as
    /// [`SmidStatus::NothingToDo`] at its first step). Does nothing (and returns `None`)
    /// while a job runs.
    pub fn begin_update(&mut self) -> Option<SmidReport> {
        if self.job.is_some() {
            return None;
        }
        let theta = self.theta;
        if self.window.is_empty() {
            self.updates = self.updates.saturating_add(1);
            return Some(SmidReport {
                status: SmidStatus::NothingToDo,
                lp_iterations: 0,
                useful_slabs: 0,
                steps: 0,
            });
        }
        // The box relative to the origin, rounded outward (one rounding each): the
        // certificates' box. The LPs' box coordinates need no care (any multipliers certify).
        let u2 = T::unit_roundoff() * T::lit(2.0);
        let dlo = (theta.lo() - self.origin).map(|v| v - u2 * v.abs());
        let dhi = (theta.hi() - self.origin).map(|v| v + u2 * v.abs());
        let center = theta.estimate() - self.origin;
        let half = theta.half_width();
        let scale = half.map(|h| if h > T::zero() { h } else { T::one() });
        let zlo = (theta.lo() - self.origin - center).component_div(&scale);
        let zhi = (theta.hi() - self.origin - center).component_div(&scale);
        self.job = Some(Job {
            theta,
            dlo,
            dhi,
            center,
            scale,
            zlo: zlo.zip_map(&zhi, |a, b| a.min(b)),
            zhi: zlo.zip_map(&zhi, |a, b| a.max(b)),
            transformed: false,
            lp: 0,
            resume: None,
            hint: None,
            lo: *theta.lo(),
            hi: *theta.hi(),
            limited: false,
            infeasible: false,
            iterations: 0,
            useful: 0,
            steps: 0,
            first_seq: self.first_seq,
        });
        None
    }

    /// The window's useful slabs as unit rows in the job's box coordinates (a slab that
    /// contains the whole box can never cut it again and is marked so); returns how many.
    fn transform(&mut self, job: &Job<T, P>) -> usize {
        self.rows.clear();
        let tiny = T::lit(1.0e-30);
        let mut useful = 0;
        let (theta, origin) = (job.theta, self.origin);
        for sample in self.window.iter_mut() {
            let mut out = [ZRow::absent(); M];
            for (z, slab) in out.iter_mut().zip(sample.iter_mut()) {
                slab.useful = slab.useful && !slab.contains_box(&theta, &origin);
                if !slab.useful {
                    continue;
                }
                useful += 1;
                let g = slab.regressor.component_mul(&job.scale);
                let nu = if P == 1 { g.amax() } else { g.norm() };
                if nu <= tiny || !nu.is_finite() {
                    continue;
                }
                let inv = T::one() / nu;
                let normal = g * inv;
                let shifted = slab.center - slab.regressor.dot(&job.center);
                *z = ZRow {
                    normal,
                    lower: (shifted - slab.half_width) * inv,
                    upper: (shifted + slab.half_width) * inv,
                    nu,
                };
            }
            // Cannot fail: `rows` has the window's capacity.
            let _ = self.rows.push(out);
        }
        useful
    }

    /// The warm-start basis of LP `lp` for this job, renumbered to its window.
    fn warm_basis(&self, job: &Job<T, P>) -> Option<Basis<P>> {
        let (saved, seq) = (*self.warm.get(job.lp / 2)?.get(job.lp % 2)?)?;
        let shift = usize::try_from(job.first_seq.wrapping_sub(seq))
            .ok()?
            .checked_mul(M)?;
        let mut out = saved;
        for a in out.iter_mut() {
            *a = match *a {
                Active::RowLower(i) => Active::RowLower(i.checked_sub(shift)?),
                Active::RowUpper(i) => Active::RowUpper(i.checked_sub(shift)?),
                other => other,
            };
        }
        Some(out)
    }

    /// Continues the update job with at most `budget` units of work (one unit per LP pivot and
    /// per LP started; the row transformation takes a call of its own). Returns the report when
    /// the update is complete, `None` while work remains (or when no job runs).
    pub fn step(&mut self, budget: usize) -> Option<SmidReport> {
        let mut job = self.job?;
        job.steps += 1;
        if !job.transformed {
            job.useful = self.transform(&job);
            job.transformed = true;
            if job.useful == 0 {
                return Some(self.finish(&job));
            }
            self.job = Some(job);
            return None;
        }
        let mut left = budget;
        while job.lp < 2 * P && !job.infeasible {
            if left == 0 {
                self.job = Some(job);
                return None;
            }
            left -= 1;
            let j = job.lp / 2;
            let sign = if job.lp % 2 == 0 { T::one() } else { -T::one() };
            let c = SVector::<T, P>::from_fn(|l, _| if l == j { sign } else { T::zero() });
            let (start, taken) = match job.resume {
                Some((b, n)) => (Some(b), n),
                None => (
                    self.warm_basis(&job)
                        .or_else(|| Some(corner_basis(&c, &job.zlo, &job.zhi, job.hint.as_ref()))),
                    0,
                ),
            };
            let cap = PIVOTS_PER_BOUND.saturating_sub(taken);
            // At least one pivot per call, so that any budget makes progress.
            let settings = LpSettings {
                max_iterations: left.max(1).min(cap),
                ..self.settings
            };
            let rows = BoxRows { rows: &self.rows };
            let solved = lp::solve(&c, &job.zlo, &job.zhi, &rows, start.as_ref(), &settings);
            let Ok(sol) = solved else {
                job.limited = true;
                job.lp += 1;
                job.resume = None;
                continue;
            };
            left = left.saturating_sub(sol.iterations);
            job.iterations += sol.iterations;
            let taken = taken + sol.iterations;
            if sol.status == LpStatus::IterationLimit && taken < PIVOTS_PER_BOUND && left == 0 {
                // The budget ran out: resume this LP at the next call.
                job.resume = Some((sol.basis, taken));
                self.job = Some(job);
                return None;
            }
            job.resume = None;
            match sol.status {
                LpStatus::Infeasible => {
                    let proven = sol.ray.is_some_and(|(q, wq, w)| {
                        let terms = sol
                            .basis
                            .iter()
                            .zip(w.iter())
                            .map(|(a, y)| (*a, *y))
                            .chain(core::iter::once((q, wq)))
                            .filter_map(|(a, y)| self.theta_term(a, y));
                        certified_bound(&SVector::zeros(), &job.dlo, &job.dhi, terms)
                            .is_some_and(|b| b > T::zero())
                    });
                    if proven {
                        job.infeasible = true;
                    } else {
                        job.limited = true;
                    }
                }
                status => {
                    if status != LpStatus::Optimal {
                        job.limited = true;
                    }
                    let bound = self.certificate(&job, j, &c, &sol);
                    match (bound, job.lp % 2 == 0) {
                        (Some(b), true) => {
                            if let Some(l) = job.lo.get_mut(j) {
                                *l = l.max(b);
                            }
                        }
                        (Some(b), false) => {
                            if let Some(h) = job.hi.get_mut(j) {
                                *h = h.min(-b);
                            }
                        }
                        (None, _) => job.limited = true,
                    }
                    if let Some(slot) = self.warm.get_mut(j).and_then(|w| w.get_mut(job.lp % 2)) {
                        *slot = Some((sol.basis, job.first_seq));
                    }
                    job.hint = Some(sol.x);
                }
            }
            job.lp += 1;
        }
        Some(self.finish(&job))
    }

    /// The sound bound of `cᵀθ` (`c = ±e_j`) from the final basis of an LP of the job (module
    /// docs): the multipliers are carried back to the θ-space slabs as stored
    /// (`y = θ̃_j λ / ν`) and certified with the true `c` over the job's box
    /// ([`certified_bound`]); the box bounds in the basis, and the solver's cost shifts, are
    /// what the certificate's residual charges.
    fn certificate(
        &self,
        job: &Job<T, P>,
        j: usize,
        c: &SVector<T, P>,
        sol: &lp::LpSolution<T, P>,
    ) -> Option<T> {
        let s_j = job.scale.get(j).copied()?;
        let terms = sol
            .basis
            .iter()
            .zip(sol.multipliers.iter())
            .filter_map(|(a, l)| self.theta_term(*a, s_j * *l));
        // A bound on `cᵀ(θ − θ₀)`, then `cᵀθ = ±θ₀_j + cᵀ(θ − θ₀)` rounded down.
        let d = certified_bound(c, &job.dlo, &job.dhi, terms)?;
        let sum = c.get(j).copied()? * self.origin.get(j).copied()? + d;
        let bound = sum - T::unit_roundoff() * T::lit(2.0) * sum.abs();
        bound.is_finite().then_some(bound)
    }

    /// A basis position's box-coordinate multiplier `λ` (times the objective's scale) as a
    /// certificate term on its θ-space slab: `y = λ / ν`. `None` for a box bound (the
    /// certificate's residual covers the box).
    fn theta_term(&self, a: Active, lambda: T) -> Option<DualTerm<T, P>> {
        let (i, lower) = match a {
            Active::RowLower(i) => (i, true),
            Active::RowUpper(i) => (i, false),
            _ => return None,
        };
        let nu = self.rows.get(i / M)?.get(i % M)?.nu;
        let slab = self.slab(i)?;
        Some(DualTerm {
            normal: slab.regressor,
            value: if lower {
                slab.center - slab.half_width
            } else {
                slab.center + slab.half_width
            },
            lower,
            multiplier: lambda / nu,
        })
    }

    /// The `k`-th oldest sample's slabs, in O(1) (the ring buffer's two slices).
    fn sample(&self, k: usize) -> Option<&[Slab<T, P>; M]> {
        let (front, back) = self.window.as_slices();
        front
            .get(k)
            .or_else(|| back.get(k.checked_sub(front.len())?))
    }

    /// Row `i` of the update's LP as its θ-space slab (sample `i / M`, output `i % M`).
    fn slab(&self, i: usize) -> Option<&Slab<T, P>> {
        self.sample(i / M)?.get(i % M)
    }

    /// Ends the job: intersect, count, let the waiting samples in.
    fn finish(&mut self, job: &Job<T, P>) -> SmidReport {
        self.job = None;
        self.updates = self.updates.saturating_add(1);
        let mut report = SmidReport {
            status: SmidStatus::SolverLimit,
            lp_iterations: job.iterations,
            useful_slabs: job.useful,
            steps: job.steps,
        };
        if job.useful == 0 {
            report.status = SmidStatus::NothingToDo;
        } else if job.infeasible {
            self.faults = self.faults.saturating_add(1);
            report.status = SmidStatus::Inconsistent;
        } else {
            match ParamBox::new(job.lo, job.hi) {
                Ok(new_box) => {
                    let shrunk = new_box != job.theta;
                    self.theta = new_box;
                    if !job.limited {
                        report.status = SmidStatus::Updated { shrunk };
                    }
                }
                Err(_) => {
                    // Certified bounds crossed: the feasible set is empty.
                    self.faults = self.faults.saturating_add(1);
                    report.status = SmidStatus::Inconsistent;
                }
            }
        }
        while let Some(s) = self.pending.pop_front() {
            self.commit(s);
        }
        report
    }
}

/// When an [`Identifier`] samples and updates (all counts in control periods or samples).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// A sample every this many control periods (0: no identification).
    pub sample_every: u16,
    /// An update job begins every this many samples.
    pub update_every: u16,
    /// Units of update work per control period ([`Smid::step`]; at least 1).
    pub budget: u16,
}

/// SMID on a control loop's schedule: the node's identification, and the harness closed
/// loop's, so both run the same composition. Once per period, after the command:
/// [`Identifier::sample`] then [`Identifier::work`].
#[derive(Clone, Debug)]
pub struct Identifier<T: Real, const M: usize, const P: usize, const W: usize> {
    smid: Smid<T, M, P, W>,
    schedule: Schedule,
    periods: u32,
    samples: u32,
    due: bool,
}

impl<T: Real, const M: usize, const P: usize, const W: usize> Identifier<T, M, P, W> {
    /// Identification from `smid` on `schedule`.
    pub fn new(smid: Smid<T, M, P, W>, schedule: Schedule) -> Self {
        Self {
            smid,
            schedule,
            periods: 0,
            samples: 0,
            due: false,
        }
    }
    /// The SMID state (box, window, counters).
    pub fn smid(&self) -> &Smid<T, M, P, W> {
        &self.smid
    }
    /// The schedule.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }
    /// This period's sample `(x_k, u_{k−1}, a_k)`, taken when the schedule says so (the input
    /// is the one applied when `a_k` was measured: under zero-order hold, the previous
    /// command). A non-finite sample is refused with the error and changes nothing.
    pub fn sample(
        &mut self,
        model: &impl Model<T, M, P>,
        unc: &Uncertainty<T, M, P>,
        sample: &Sample<T, M>,
    ) -> Result<(), InputError> {
        let every = u32::from(self.schedule.sample_every);
        let period = self.periods;
        self.periods = self.periods.wrapping_add(1);
        if every == 0 || !period.is_multiple_of(every) {
            return Ok(());
        }
        self.smid.push(model, unc, sample)?;
        self.samples = self.samples.wrapping_add(1);
        if self
            .samples
            .is_multiple_of(u32::from(self.schedule.update_every.max(1)))
        {
            self.due = true;
        }
        Ok(())
    }
    /// This period's update work: begins a due update (when none runs) and continues a running
    /// one by the schedule's budget; the report when an update completes.
    pub fn work(&mut self) -> Option<SmidReport> {
        if !self.smid.busy() && self.due {
            self.due = false;
            if let Some(report) = self.smid.begin_update() {
                return Some(report);
            }
        }
        if !self.smid.busy() {
            return None;
        }
        self.smid.step(usize::from(self.schedule.budget.max(1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::WingRock;
    use nalgebra::{Vector1, Vector4};

    fn wing_rock_box() -> ParamBox<f64, 4> {
        ParamBox::from_center(
            Vector4::new(-32.7, 1.43, -5.48, 0.1),
            Vector4::new(2.5, 0.5, 1.2, 0.02),
        )
        .unwrap()
    }

    fn fresh() -> (ParamBox<f64, 4>, Uncertainty<f64, 1, 4>, Smid<f64, 1, 4, 8>) {
        let b = wing_rock_box();
        (
            b,
            Uncertainty::new(b, Vector1::new(0.1)).unwrap(),
            Smid::new(b, Vector1::new(0.0)).unwrap(),
        )
    }

    fn sample(u: f64, accel: f64) -> Sample<f64, 1> {
        Sample {
            x: OutputState::new(Vector1::new(0.5), Vector1::new(0.2)),
            u: Vector1::new(u),
            accel: Vector1::new(accel),
        }
    }

    #[test]
    fn inconsistent_samples_are_a_fault_and_leave_the_box_unchanged() {
        let (b, unc, mut smid) = fresh();
        // Two measurements of the same state whose slabs cannot both hold.
        smid.push(&WingRock, &unc, &sample(0.0, -16.0)).unwrap();
        smid.push(&WingRock, &unc, &sample(0.0, -17.0)).unwrap();
        let report = smid.update();
        assert_eq!(report.status, SmidStatus::Inconsistent);
        assert_eq!(*smid.theta(), b);
        assert_eq!(smid.faults(), 1);
    }

    #[test]
    fn non_finite_samples_are_rejected_and_nothing_is_lost() {
        let (b, unc, mut smid) = fresh();
        smid.push(&WingRock, &unc, &sample(0.0, -16.0)).unwrap();
        assert!(smid
            .push(&WingRock, &unc, &sample(f64::NAN, -16.0))
            .is_err());
        assert!(smid
            .push(&WingRock, &unc, &sample(0.0, f64::INFINITY))
            .is_err());
        assert_eq!(smid.window_len(), 1);
        assert!(Smid::<f64, 1, 4, 8>::new(b, Vector1::new(-1.0)).is_err());
    }

    #[test]
    fn samples_wait_while_a_job_runs_and_the_overflow_is_counted() {
        let (_, unc, mut smid) = fresh();
        for k in 0..3 {
            smid.push(&WingRock, &unc, &sample(f64::from(k), -16.0 + f64::from(k)))
                .unwrap();
        }
        assert!(smid.begin_update().is_none());
        assert!(smid.busy());
        for k in 0..(PENDING + 2) {
            smid.push(&WingRock, &unc, &sample(0.3 * k as f64, -16.5))
                .unwrap();
        }
        assert_eq!(smid.window_len(), 3, "the window does not move under a job");
        assert_eq!(smid.samples_dropped(), 2);
        let report = loop {
            if let Some(r) = smid.step(1) {
                break r;
            }
        };
        assert!(
            report.steps > 2,
            "a budget of one unit spreads the job: {report:?}"
        );
        assert_eq!(smid.window_len(), 3 + PENDING);
        assert!(!smid.busy());
    }
}
