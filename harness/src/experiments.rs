//! The thesis's experiments, reproduced ([`table_4_2`]: more follow).
//!
//! **Table 4.2** (closed-loop control effort): the collision plan of Problem 6 flown with its
//! optimised bandwidth `α(t)` and, on the same reference, with the static `α = α_hi`, in
//! `runs` paired Monte Carlo runs (the same true `C_d`, uniform in the box, and the same
//! white-noise disturbance realisation for both), firmware in `f32`. The effort is
//! `∫ ‖u + g‖² dt`, the commanded acceleration beyond gravity compensation (SPEC §9.5; the
//! hover thrust would otherwise dominate both). The thesis reports a 21.4 % reduction.

use crate::closed_loop::{run, LoopConfig, Scenario};
use crate::disturbance::{Disturbance, DisturbanceKind};
use crate::plant::Drag3dPlant;
use crate::reference::{AlphaProfile, BandwidthProfile, PiecewiseLinearAlpha};
use crate::scenarios::{drag_timing, run_rng};
use crate::sensor::{AccelSensor, NoiseMode};
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::Drag3d;
use firmware_core::tube::BandwidthLimits;
use host_planner::problems::collision::CollisionProblem;
use host_planner::scenario::CollisionScenario;
use host_planner::scp::ScpSettings;
use nalgebra::{Matrix3, Vector1, Vector3};
use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

/// Mean, spread and range of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stats {
    /// Statistics of `v` (zeros when empty).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Self {
            mean,
            std: var.sqrt(),
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// One paired run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EffortRun {
    /// Run index.
    pub run: usize,
    /// True `C_d`.
    pub drag: f64,
    /// Effort with the optimised `α(t)`.
    pub optimised: f64,
    /// Effort with `α = α_hi`.
    pub static_alpha_max: f64,
    /// Fine-grid tube violations (both flights).
    pub violations: usize,
}

/// Table 4.2, measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EffortTable {
    /// Runs.
    pub runs: usize,
    /// Seed.
    pub seed: u64,
    /// Mean `α` of the plan.
    pub plan_mean_alpha: f64,
    /// `α_hi`.
    pub alpha_max: f64,
    /// Effort statistics, optimised `α`.
    pub optimised: Stats,
    /// Effort statistics, static `α_hi`.
    pub static_alpha_max: Stats,
    /// `1 − mean(optimised)/mean(static)` (percent).
    pub reduction_percent: f64,
    /// Runs in which the optimised flight used less effort.
    pub runs_optimised_lower: usize,
    /// Runs with any tube violation.
    pub runs_with_violations: usize,
    /// The thesis's reduction (percent).
    pub thesis_reduction_percent: f64,
    /// Every run.
    pub per_run: Vec<EffortRun>,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// One flight of `reference` with bandwidth `alpha`; returns (effort, violations).
#[allow(clippy::too_many_arguments)]
fn fly(
    sc: &CollisionScenario,
    reference: &host_planner::trajectory::CubicSpline<3>,
    alpha: Box<dyn BandwidthProfile<3>>,
    drag: f64,
    disturbance: Disturbance<3>,
    cfg: &LoopConfig,
) -> Result<(f64, usize), String> {
    let theta =
        ParamBox::new(Vector1::new(sc.cd_lo), Vector1::new(sc.cd_hi)).map_err(|e| e.to_string())?;
    let unc = Uncertainty::new(theta, Vector3::repeat(sc.disturbance_bound))
        .map_err(|e| e.to_string())?;
    let gains = SlidingGains::new(Vector3::repeat(sc.lambda), Vector3::repeat(sc.eta))
        .map_err(|e| e.to_string())?;
    let g = Vector3::from(sc.gravity);
    let r0 = crate::reference::Trajectory::sample(reference, 0.0);
    let scenario = Scenario {
        model: Drag3d::<f32>::new(g.map(|v| v as f32)),
        plant: Drag3dPlant {
            drag,
            gravity: g,
            input_gain: Matrix3::identity(),
        },
        true_theta: Vector1::new(drag),
        uncertainty: unc,
        gains,
        reference: Box::new(reference.clone()),
        alpha,
        alpha_limits: BandwidthLimits::new(sc.alpha_lo, sc.alpha_hi, sc.alpha_rate_max)
            .map_err(|e| e.to_string())?,
        disturbance,
        sensor: AccelSensor::new(Vector3::zeros(), NoiseMode::Uniform, 0),
        x0: OutputState::new(r0.y, r0.ydot),
        tube0: (Vector3::from(sc.phi0), Vector3::from(sc.omega0)),
    };
    let mut effort = 0.0;
    let h = cfg.control_dt;
    let summary = run::<f32, 3, 1, _, _>(scenario, cfg, |row| {
        effort += (row.u + g).norm_squared() * h;
    });
    if summary.firmware_errors > 0 {
        return Err(summary.first_error.unwrap_or_default());
    }
    Ok((effort, summary.violations))
}

/// Table 4.2 on a collision scenario (module docs).
pub fn table_4_2(sc: &CollisionScenario, runs: usize, seed: u64) -> Result<EffortTable, String> {
    let start = std::time::Instant::now();
    let mut problem = CollisionProblem::new(sc)?;
    let (plan, iterate) = problem.solve(&ScpSettings::default());
    if !(plan.status.is_usable() && plan.certificate.certified) {
        return Err(format!("no certified plan: {:?}", plan.status));
    }
    let it = iterate.ok_or("no iterate")?;
    let reference = problem.spline(&it)?;
    let alpha_knots: Vec<Vector3<f64>> = (0..plan.t.len())
        .map(|k| Vector3::from_fn(|i, _| plan.outputs[i].alpha[k]))
        .collect();
    let optimised = PiecewiseLinearAlpha::new(plan.t.clone(), alpha_knots)?;
    let mut cfg = drag_timing(sc.t_final);
    cfg.smid_sample_every = 0;
    cfg.log_every = 1;
    let per_run: Vec<Result<EffortRun, String>> = (0..runs)
        .into_par_iter()
        .map(|i| {
            let mut rng = run_rng(seed, i as u64);
            let drag = rng.random_range(sc.cd_lo..=sc.cd_hi);
            let noise_seed: u64 = rng.random();
            let disturbance = || {
                Disturbance::new(
                    DisturbanceKind::WhiteNoise {
                        hold_s: 0.05,
                        sigma: 0.5,
                    },
                    Vector3::repeat(sc.disturbance_bound),
                    sc.t_final + 1.0,
                    noise_seed,
                )
            };
            let (e_opt, v_opt) = fly(
                sc,
                &reference,
                Box::new(optimised.clone()),
                drag,
                disturbance(),
                &cfg,
            )?;
            let fixed = AlphaProfile::constant(Vector3::repeat(sc.alpha_hi));
            let (e_max, v_max) = fly(sc, &reference, Box::new(fixed), drag, disturbance(), &cfg)?;
            Ok(EffortRun {
                run: i,
                drag,
                optimised: e_opt,
                static_alpha_max: e_max,
                violations: v_opt + v_max,
            })
        })
        .collect();
    let per_run = per_run.into_iter().collect::<Result<Vec<_>, _>>()?;
    let opt: Vec<f64> = per_run.iter().map(|r| r.optimised).collect();
    let max: Vec<f64> = per_run.iter().map(|r| r.static_alpha_max).collect();
    let (so, sm) = (Stats::of(&opt), Stats::of(&max));
    Ok(EffortTable {
        runs,
        seed,
        plan_mean_alpha: plan.mean_alpha(),
        alpha_max: sc.alpha_hi,
        optimised: so,
        static_alpha_max: sm,
        reduction_percent: 100.0 * (1.0 - so.mean / sm.mean.max(1e-300)),
        runs_optimised_lower: per_run
            .iter()
            .filter(|r| r.optimised < r.static_alpha_max)
            .count(),
        runs_with_violations: per_run.iter().filter(|r| r.violations > 0).count(),
        thesis_reduction_percent: 21.4,
        per_run,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}
