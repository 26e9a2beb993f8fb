//! The closed-loop runner: plant (f64, RK4 with sub-steps) ↔ firmware-core in `T`
//! (`f32` or `f64`), at a fixed control rate with zero-order hold. The firmware side is the
//! node's own composition — [`Tracker`] for the control period and [`Identifier`] for SMID —
//! with the reference given by a [`Trajectory`] instead of streamed plan segments.
//!
//! Each control period `[t_k, t_k + h]`:
//! 1. the sensor reads the acceleration at `t_k` (state `x_k`, the input held since
//!    `t_{k−1}`, the disturbance at `t_k`), with bounded noise;
//! 2. the tracker computes `u_k` with the current `Φ_k`, `α_k` ([`Tracker::command`]);
//! 3. the tracker monitors and takes the sound tube step of SPEC §3 with `w̄` bounded over the
//!    whole period plus the held-command excess ([`Tracker::advance`]);
//! 4. SMID gets the sample `(x_k, u_{k−1}, a_k)` on its schedule and does its period's update
//!    work; with `adapt_controller` the controller and tube use a new box from the next period;
//! 5. the plant integrates `substeps` RK4 steps with `u_k` held; after **every** sub-step
//!    the monitor checks `|s| ≤ Φ(τ)`, `|ỹ| ≤ Ω(τ)`, `|dỹ/dt| ≤ Φ + λΩ` against the sound
//!    tube evaluated at that sub-step — the fine grid. No tolerance is applied.

use crate::sim::disturbance::Disturbance;
use crate::sim::plant::{hold_period, Plant};
use crate::sim::sensor::AccelSensor;
use firmware_core::boundary_layer::{sliding_variable, SlidingGains};
use firmware_core::control_period::{PeriodReference, Tracker};
use firmware_core::model::{Model, OutputState, ParamBox, Uncertainty};
use firmware_core::reference::{Reference, ReferenceBounds};
use firmware_core::smid::{Identifier, Sample, Schedule, Smid, SmidStatus};
use firmware_core::tube::{monitor, BandwidthLimits, TubeState};
use firmware_core::Real;
use host_planner::trajectory::{BandwidthProfile, Trajectory};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// SMID window capacity used by the runner (samples).
pub const SMID_WINDOW: usize = 32;

/// Timing of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LoopConfig {
    /// Control period `h` (s).
    pub control_dt: f64,
    /// RK4 sub-steps per control period (the fine grid).
    pub substeps: usize,
    /// Run length (s).
    pub duration: f64,
    /// SMID takes a sample every this many control periods (`0` disables SMID).
    pub smid_sample_every: usize,
    /// SMID updates every this many samples.
    pub smid_update_every: usize,
    /// Units of SMID update work per control period (the node's `smid_budget`).
    pub smid_budget: usize,
    /// Feed SMID's box to the controller and tube as it shrinks.
    pub adapt_controller: bool,
    /// Keep a log row every this many control periods (`0`: no log).
    pub log_every: usize,
}

/// Everything one run needs (all in `f64`; the runner casts to the firmware's `T`).
pub struct Scenario<const M: usize, const P: usize, Mo, Pl> {
    /// The controller's model structure (evaluated in `T` by the firmware).
    pub model: Mo,
    /// The true plant.
    pub plant: Pl,
    /// The true parameters (must lie in the initial box).
    pub true_theta: SVector<f64, P>,
    /// Initial uncertainty (box, `D`, `Δ_B`).
    pub uncertainty: Uncertainty<f64, M, P>,
    /// `λ`, `η`.
    pub gains: SlidingGains<f64, M>,
    /// The reference.
    pub reference: Box<dyn Trajectory<M>>,
    /// Bandwidth profile.
    pub alpha: Box<dyn BandwidthProfile<M>>,
    /// Bandwidth limits `[α_lo, α_hi]`, `v_max` the firmware enforces on the profile.
    pub alpha_limits: BandwidthLimits<f64>,
    /// Disturbance realisation.
    pub disturbance: Disturbance<M>,
    /// Acceleration sensor.
    pub sensor: AccelSensor<M>,
    /// Initial state.
    pub x0: OutputState<f64, M>,
    /// Initial tube `(Φ0, Ω0)`.
    pub tube0: (SVector<f64, M>, SVector<f64, M>),
}

/// One logged control period.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRow<const M: usize, const P: usize> {
    /// Time.
    pub t: f64,
    /// State.
    pub x: OutputState<f64, M>,
    /// Reference.
    pub r: Reference<f64, M>,
    /// Command.
    pub u: SVector<f64, M>,
    /// Sliding variable.
    pub s: SVector<f64, M>,
    /// `Φ`.
    pub phi: SVector<f64, M>,
    /// `Ω`.
    pub omega: SVector<f64, M>,
    /// `α`.
    pub alpha: SVector<f64, M>,
    /// Disturbance at `t`.
    pub d: SVector<f64, M>,
    /// True acceleration at `t` (with the previous command).
    pub accel_true: SVector<f64, M>,
    /// The accelerometer's reading of it (what SMID got).
    pub accel_measured: SVector<f64, M>,
    /// SMID box.
    pub theta_lo: SVector<f64, P>,
    /// SMID box.
    pub theta_hi: SVector<f64, P>,
}

/// What a run showed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    /// Fine-grid points checked.
    pub fine_points: usize,
    /// Fine-grid points where some output left the tube (`|s| > Φ` or `|ỹ| > Ω`).
    pub violations: usize,
    /// First time of a violation.
    pub first_violation_t: Option<f64>,
    /// `max |s|/Φ` over the fine grid and outputs.
    pub max_s_over_phi: f64,
    /// `max |ỹ|/Ω` over the fine grid and outputs (0/0 counts as 0).
    pub max_err_over_omega: f64,
    /// `max |dỹ/dt| / (Φ + λΩ)`.
    pub max_rate_ratio: f64,
    /// Controller or tube calls that returned an error (the run stops at the first).
    pub firmware_errors: usize,
    /// The first firmware error, if any.
    pub first_error: Option<String>,
    /// SMID updates.
    pub smid_updates: u32,
    /// SMID inconsistent updates (faults).
    pub smid_faults: u32,
    /// SMID updates where some LP stopped early (its sound, looser bound was used).
    pub smid_solver_limits: usize,
    /// Periods whose tube step needed the held-command excess.
    pub held_excess_periods: usize,
    /// Largest number of LP iterations in one SMID update.
    pub smid_max_lp_iterations: usize,
    /// Updates after which the true θ was outside the box (must be 0).
    pub smid_truth_excluded: usize,
    /// Updates after which the box was not inside the previous box (must be 0).
    pub smid_box_grew: usize,
    /// Initial box.
    pub theta_lo0: Vec<f64>,
    /// Initial box.
    pub theta_hi0: Vec<f64>,
    /// Final box.
    pub theta_lo: Vec<f64>,
    /// Final box.
    pub theta_hi: Vec<f64>,
    /// `∫ ‖u‖² dt`.
    pub effort: f64,
    /// RMS tracking error over all outputs.
    pub rms_error: f64,
}

impl RunSummary {
    /// Width reduction `1 − width/width0` per parameter.
    pub fn reduction(&self) -> Vec<f64> {
        (0..self.theta_lo.len())
            .map(|j| {
                let w0 = self.theta_hi0[j] - self.theta_lo0[j];
                if w0 > 0.0 {
                    1.0 - (self.theta_hi[j] - self.theta_lo[j]) / w0
                } else {
                    0.0
                }
            })
            .collect()
    }
    /// `true` when no fine-grid point left the tube and the firmware never erred.
    pub fn inside(&self) -> bool {
        self.violations == 0 && self.firmware_errors == 0
    }
}

fn cast<T: Real, const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<T, R, C> {
    m.map(T::lit)
}
fn uncast<T: Real, const R: usize, const C: usize>(m: &SMatrix<T, R, C>) -> SMatrix<f64, R, C> {
    m.map(T::to_f64)
}
fn cast_ref<T: Real, const M: usize>(r: &Reference<f64, M>) -> Reference<T, M> {
    Reference::new(cast(&r.y), cast(&r.ydot), cast(&r.yddot))
}
/// The box in `T`, rounded outward: it holds every value of the f64 box, a truth at a corner
/// included (rounded to nearest, an f32 box `[0.2, …]` starts at 0.2000000030 and excludes a
/// truth of 0.2 before the first sample).
fn cast_box<T: Real, const P: usize>(b: &ParamBox<f64, P>) -> Option<ParamBox<T, P>> {
    ParamBox::new(b.lo().map(T::lit_down), b.hi().map(T::lit_up)).ok()
}

/// A bound in `T`, rounded up (a disturbance, input-gain or noise bound must not shrink).
fn cast_up<T: Real, const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<T, R, C> {
    m.map(T::lit_up)
}

/// Runs one scenario with the firmware in `T`; `log` receives a row every `log_every` periods.
pub fn run<T: Real, const M: usize, const P: usize, Mo: Model<T, M, P>, Pl: Plant<M>>(
    mut sc: Scenario<M, P, Mo, Pl>,
    cfg: &LoopConfig,
    mut log: impl FnMut(LogRow<M, P>),
) -> RunSummary {
    let h = cfg.control_dt;
    let steps = (cfg.duration / h).round() as usize;
    let substeps = cfg.substeps.max(1);
    let lambda = *sc.gains.lambda();
    let box0 = sc.uncertainty.theta;
    let mut summary = RunSummary {
        fine_points: 0,
        violations: 0,
        first_violation_t: None,
        max_s_over_phi: 0.0,
        max_err_over_omega: 0.0,
        max_rate_ratio: 0.0,
        firmware_errors: 0,
        first_error: None,
        smid_updates: 0,
        smid_faults: 0,
        smid_solver_limits: 0,
        held_excess_periods: 0,
        smid_max_lp_iterations: 0,
        smid_truth_excluded: 0,
        smid_box_grew: 0,
        theta_lo0: box0.lo().iter().copied().collect(),
        theta_hi0: box0.hi().iter().copied().collect(),
        theta_lo: box0.lo().iter().copied().collect(),
        theta_hi: box0.hi().iter().copied().collect(),
        effort: 0.0,
        rms_error: 0.0,
    };
    let fail = |summary: &mut RunSummary, e: String| {
        summary.firmware_errors += 1;
        summary.first_error.get_or_insert(e);
    };

    // Firmware-side objects in T.
    let Some(theta_t) = cast_box::<T, P>(&box0) else {
        fail(&mut summary, "initial box not representable".into());
        return summary;
    };
    let unc_t = Uncertainty::with_input_gain(
        theta_t,
        cast_up(&sc.uncertainty.disturbance),
        cast_up(&sc.uncertainty.input_gain),
    );
    let gains_t = SlidingGains::new(cast(&lambda), cast(sc.gains.eta()));
    let tube_t = TubeState::new(cast(&sc.tube0.0), cast(&sc.tube0.1));
    let smid_t = Smid::<T, M, P, SMID_WINDOW>::new(theta_t, cast_up(sc.sensor.bound()));
    let (mut unc_t, gains_t, tube0, smid) = match (unc_t, gains_t, tube_t, smid_t) {
        (Ok(a), Ok(b), Ok(c), Ok(d)) => (a, b, c, d),
        _ => {
            fail(&mut summary, "invalid scenario parameters".into());
            return summary;
        }
    };
    let schedule = Schedule {
        sample_every: u16::try_from(cfg.smid_sample_every).unwrap_or(u16::MAX),
        update_every: u16::try_from(cfg.smid_update_every).unwrap_or(u16::MAX),
        budget: u16::try_from(cfg.smid_budget.max(1)).unwrap_or(u16::MAX),
    };
    let mut identifier = Identifier::new(smid, schedule);
    let mut tracker = Tracker::new(gains_t, tube0);
    let l = sc.alpha_limits;
    let Ok(limits_t) =
        BandwidthLimits::new(T::lit(l.alpha_lo), T::lit(l.alpha_hi), T::lit(l.rate_max))
    else {
        fail(&mut summary, "invalid bandwidth limits".into());
        return summary;
    };
    let lambda_t: SVector<T, M> = cast(&lambda);
    let jerk_t: SVector<T, M> = cast(&sc.reference.jerk_bound());

    let mut x = sc.x0;
    let mut u_prev = SVector::<f64, M>::zeros();
    let mut err_sq = 0.0;
    let check =
        |summary: &mut RunSummary, t: f64, x: &OutputState<f64, M>, tube: &TubeState<T, M>| {
            let r = sc.reference.sample(t);
            let Ok(tube64) = TubeState::new(uncast(tube.phi()), uncast(tube.omega())) else {
                return;
            };
            let rep = monitor(x, &r, &tube64, &lambda);
            summary.fine_points += 1;
            let edot = x.ydot - r.ydot;
            let rate = tube64.rate_bound(&lambda);
            for i in 0..M {
                summary.max_s_over_phi = summary.max_s_over_phi.max(rep.s_over_phi[i]);
                summary.max_err_over_omega =
                    summary.max_err_over_omega.max(rep.error_over_omega[i]);
                summary.max_rate_ratio = summary.max_rate_ratio.max(edot[i].abs() / rate[i]);
            }
            if !rep.outputs.iter().all(|o| o.in_layer && o.error_in_tube) {
                summary.violations += 1;
                summary.first_violation_t.get_or_insert(t);
            }
        };
    check(&mut summary, 0.0, &x, tracker.tube());

    for k in 0..steps {
        let t = k as f64 * h;
        let r = sc.reference.sample(t);
        let r_next = sc.reference.sample(t + h);
        let (alpha, alpha_next) = (sc.alpha.at(t), sc.alpha.at(t + h));
        let s_true = sliding_variable(&x, &r, &lambda);
        let d_now = sc.disturbance.value(t, &s_true);
        let accel_true = sc.plant.accel(&x, &u_prev, &d_now);
        let accel = sc.sensor.measure(&accel_true);

        let x_t = OutputState::new(cast(&x.y), cast(&x.ydot));
        let r_t = cast_ref::<T, M>(&r);
        let (alpha_t, alpha_next_t): (SVector<T, M>, SVector<T, M>) =
            (cast(&alpha), cast(&alpha_next));
        if let Err(e) = limits_t.check_step(&alpha_t, &alpha_next_t, T::lit(h)) {
            fail(&mut summary, format!("bandwidth at t = {t}: {e}"));
            break;
        }
        let bounds = match ReferenceBounds::over_step(
            &r_t,
            &cast_ref::<T, M>(&r_next),
            T::lit(h),
            &jerk_t,
        ) {
            Ok(b) => b,
            Err(e) => {
                fail(&mut summary, format!("reference at t = {t}: {e}"));
                break;
            }
        };
        let period = PeriodReference {
            reference: r_t,
            alpha: alpha_t,
            bounds,
            alpha_min: alpha_t.zip_map(&alpha_next_t, |a, b| a.min(b)),
        };
        let out = match tracker.command(&sc.model, &unc_t, &x_t, &period) {
            Ok(o) => o,
            Err(e) => {
                fail(&mut summary, format!("controller at t = {t}: {e}"));
                break;
            }
        };
        let u: SVector<f64, M> = uncast(&out.u);
        let tube = *tracker.tube();
        let step = match tracker.advance(&sc.model, &unc_t, &x_t, &period, &out, &out.u, T::lit(h))
        {
            Ok(s) => s,
            Err(e) => {
                fail(&mut summary, format!("tube at t = {t}: {e}"));
                break;
            }
        };
        summary.held_excess_periods += usize::from(step.excess.iter().any(|e| *e > T::zero()));
        // SMID: the period's sample (the input applied when it was measured) and work.
        let before = *identifier.smid().theta();
        let sample = Sample {
            x: x_t,
            u: cast(&u_prev),
            accel: cast(&accel),
        };
        let _ = identifier.sample(&sc.model, &unc_t, &sample);
        if let Some(rep) = identifier.work() {
            summary.smid_max_lp_iterations = summary.smid_max_lp_iterations.max(rep.lp_iterations);
            summary.smid_solver_limits += usize::from(rep.status == SmidStatus::SolverLimit);
            let after = *identifier.smid().theta();
            let after64 = ParamBox::new(uncast(after.lo()), uncast(after.hi()));
            if !after64.as_ref().is_ok_and(|b| b.contains(&sc.true_theta)) {
                summary.smid_truth_excluded += 1;
            }
            if !after.is_subset_of(&before) {
                summary.smid_box_grew += 1;
            }
            if cfg.adapt_controller && after != before {
                unc_t.theta = after;
            }
        }
        if cfg.log_every > 0 && k % cfg.log_every == 0 {
            log(LogRow {
                t,
                x,
                r,
                u,
                s: s_true,
                phi: uncast(tube.phi()),
                omega: uncast(tube.omega()),
                alpha,
                d: d_now,
                accel_true,
                accel_measured: accel,
                theta_lo: uncast(identifier.smid().theta().lo()),
                theta_hi: uncast(identifier.smid().theta().hi()),
            });
        }
        summary.effort += u.norm_squared() * h;
        err_sq += (x.y - r.y).norm_squared() * h;

        let hs = h / substeps as f64;
        let (reference, disturbance) = (sc.reference.as_ref(), &sc.disturbance);
        x = hold_period(
            &sc.plant,
            t,
            &x,
            &u,
            h,
            substeps,
            &mut |tt, xs| {
                let rs = reference.sample(tt);
                disturbance.value(tt, &sliding_variable(xs, &rs, &lambda))
            },
            &mut |j, x| {
                let tau = (j + 1) as f64 * hs;
                let fine = if j + 1 == substeps {
                    Ok(step.next)
                } else {
                    tube.propagate(
                        T::lit(tau),
                        &period.alpha_min,
                        &period.alpha_min,
                        &step.forcing,
                        &lambda_t,
                    )
                };
                match fine {
                    Ok(ft) => check(&mut summary, t + tau, x, &ft),
                    Err(e) => fail(&mut summary, format!("fine tube at t = {}: {e}", t + tau)),
                }
            },
        );
        u_prev = u;
    }
    let smid = identifier.smid();
    summary.smid_updates = smid.updates();
    summary.smid_faults = smid.faults();
    summary.theta_lo = smid.theta().lo().iter().map(|v| v.to_f64()).collect();
    summary.theta_hi = smid.theta().hi().iter().map(|v| v.to_f64()).collect();
    summary.rms_error = (err_sq / cfg.duration.max(1e-12) / M as f64).sqrt();
    summary
}
