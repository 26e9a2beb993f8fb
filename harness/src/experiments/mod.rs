//! The thesis's experiments, reproduced ([`table_4_2`]: more follow).
//!
//! **Table 4.2** (closed-loop control effort): the collision plan of Problem 6 flown with its
//! optimised bandwidth `α(t)` and, on the same reference, with the static `α = α_hi`, in
//! `runs` paired Monte Carlo runs (the same true `C_d`, uniform in the box, and the same
//! white-noise disturbance realisation for both), firmware in `f32`. The effort is
//! `∫ ‖u + g‖² dt`, the commanded acceleration beyond gravity compensation (SPEC §9.5; the
//! hover thrust would otherwise dominate both). The thesis reports a 21.4 % reduction.

use crate::sim::closed_loop::{run, LogRow, LoopConfig};
use crate::sim::disturbance::{Disturbance, DisturbanceKind};
use crate::sim::scenarios::{drag_timing, run_rng};
use crate::sim::sensor::{AccelSensor, NoiseMode};
use crate::Error;
use firmware_core::model::OutputState;
use host_planner::problems::collision::CollisionProblem;
use host_planner::scenario::CollisionScenario;
use host_planner::scp::ScpSettings;
use host_planner::trajectory::{AlphaProfile, BandwidthProfile, PiecewiseLinearAlpha};
use nalgebra::Vector3;
use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

pub mod flight;
pub mod mission_run;
pub mod montecarlo;
pub mod reproduce;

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

/// One flight of `reference` with bandwidth `alpha` from the reference's start offset by
/// `(ỹ0, dỹ0/dt)`, accelerometer noise uniform in `±noise` (seeded); returns the effort
/// `∫‖u + g‖²dt` and the run's summary.
#[allow(clippy::too_many_arguments)]
fn fly(
    sc: &CollisionScenario,
    reference: &host_planner::trajectory::CubicSpline<3>,
    alpha: Box<dyn BandwidthProfile<3>>,
    drag: f64,
    disturbance: Disturbance<3>,
    offset: (Vector3<f64>, Vector3<f64>),
    (noise, noise_seed): (f64, u64),
    cfg: &LoopConfig,
    log: &mut dyn FnMut(&LogRow<3, 1>),
) -> Result<(f64, crate::sim::closed_loop::RunSummary), Error> {
    // The plan's own uncertainty, gains, limits and tube.
    let problem = CollisionProblem::new(sc)?;
    let g = problem.model().gravity;
    let r0 = host_planner::trajectory::Trajectory::sample(reference, 0.0);
    let scenario = flight::drag_flight::<f32, 3>(
        &problem,
        (reference.clone(), alpha),
        (drag, 1.0),
        disturbance,
        AccelSensor::new(Vector3::repeat(noise), NoiseMode::Uniform, noise_seed),
        OutputState::new(r0.y + offset.0, r0.ydot + offset.1),
    )?;
    let mut effort = 0.0;
    let h = cfg.control_dt;
    let summary = run::<f32, 3, 1, _, _>(scenario, cfg, |row| {
        effort += (row.u + g).norm_squared() * h;
        log(&row);
    });
    if summary.firmware_errors > 0 {
        return Err(Error::Controller(summary.first_error.unwrap_or_default()));
    }
    Ok((effort, summary))
}

/// The plan of a collision scenario (the minimum-time plan when the scenario asks for one)
/// as a flyable reference and bandwidth profile.
fn flyable(sc: &CollisionScenario) -> Result<Flyable, Error> {
    let (plan, reference) = if sc.minimum_time.is_some() {
        let m = host_planner::problems::collision::minimum_time(
            CollisionProblem::new(sc)?,
            &ScpSettings::default(),
        )?;
        let it = m
            .iterate
            .as_ref()
            .ok_or(Error::Invalid("no iterate".into()))?;
        let reference = m.problem.spline(it)?;
        (m.plan, reference)
    } else {
        let mut problem = CollisionProblem::new(sc)?;
        let (plan, iterate) = problem.solve(&ScpSettings::default());
        let it = iterate.ok_or(Error::Invalid("no iterate".into()))?;
        let reference = problem.spline(&it)?;
        (plan, reference)
    };
    if !(plan.status.is_usable() && plan.certificate.certified) {
        return Err(Error::no_certified_plan("plan", &plan.status));
    }
    let alpha_knots: Vec<Vector3<f64>> = (0..plan.t.len())
        .map(|k| Vector3::from_fn(|i, _| plan.outputs[i].alpha[k]))
        .collect();
    let alpha = PiecewiseLinearAlpha::new(plan.t.clone(), alpha_knots)?;
    Ok(Flyable {
        reference,
        alpha,
        mean_alpha: plan.mean_alpha(),
        duration: plan.t.last().copied().unwrap_or(0.0),
    })
}

/// A certified collision plan ready to fly.
struct Flyable {
    reference: host_planner::trajectory::CubicSpline<3>,
    alpha: PiecewiseLinearAlpha<3>,
    mean_alpha: f64,
    /// The plan's horizon (s).
    duration: f64,
}

/// Table 4.2 on a collision scenario (module docs).
pub fn table_4_2(sc: &CollisionScenario, runs: usize, seed: u64) -> Result<EffortTable, Error> {
    let start = std::time::Instant::now();
    let Flyable {
        reference,
        alpha: optimised,
        mean_alpha: plan_mean_alpha,
        duration,
    } = flyable(sc)?;
    let mut cfg = drag_timing(duration);
    cfg.smid_sample_every = 0;
    cfg.log_every = 1;
    let per_run: Vec<Result<EffortRun, Error>> = (0..runs)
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
            // The same flight (drag, disturbance, no initial error, no noise) with `alpha`.
            let flight = |alpha: Box<dyn BandwidthProfile<3>>| {
                let none = (Vector3::zeros(), Vector3::zeros());
                let (d, cfg) = (disturbance(), &cfg);
                fly(
                    sc,
                    &reference,
                    alpha,
                    drag,
                    d,
                    none,
                    (0.0, 0),
                    cfg,
                    &mut |_| {},
                )
            };
            let (e_opt, r_opt) = flight(Box::new(optimised.clone()))?;
            let fixed = AlphaProfile::constant(Vector3::repeat(sc.alpha_hi));
            let (e_max, r_max) = flight(Box::new(fixed))?;
            Ok(EffortRun {
                run: i,
                drag,
                optimised: e_opt,
                static_alpha_max: e_max,
                violations: r_opt.violations + r_max.violations,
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
        plan_mean_alpha,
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

/// A campaign's disturbance: one third adversarial (`D·sign(s)` or bang-bang), else white
/// noise, sinusoid, constant or held uniform, with drawn parameters.
fn draw_disturbance_kind(rng: &mut impl Rng) -> DisturbanceKind {
    if rng.random_bool(1.0 / 3.0) {
        if rng.random_bool(0.5) {
            DisturbanceKind::SignOfS
        } else {
            DisturbanceKind::BangBang {
                mean_switch_s: rng.random_range(0.2..2.0),
            }
        }
    } else {
        match rng.random_range(0..4) {
            0 => DisturbanceKind::WhiteNoise {
                hold_s: rng.random_range(0.01..0.2),
                sigma: rng.random_range(0.2..1.0),
            },
            1 => DisturbanceKind::Sinusoid {
                frequency_hz: rng.random_range(0.05..2.0),
            },
            2 => DisturbanceKind::Constant,
            _ => DisturbanceKind::UniformRandom {
                hold_s: rng.random_range(0.01..0.5),
            },
        }
    }
}

/// The name of a disturbance kind without its parameters.
fn kind_name(kind: &DisturbanceKind) -> String {
    format!("{kind:?}")
        .split([' ', '{'])
        .next()
        .unwrap_or("")
        .to_string()
}

/// Run `i` of a scenario campaign: the true `C_d` (uniform in the box), the disturbance
/// (one third adversarial: `D·sign(s)` or bang-bang; else white noise, sinusoid, constant or
/// held uniform, parameters drawn), and the initial error `(ỹ0, dỹ0/dt)` with `ỹ0` within
/// `0.99 Ω0` and `s0` within `0.99 Φ0`.
fn campaign_draw(
    sc: &CollisionScenario,
    seed: u64,
    i: usize,
) -> (
    f64,
    DisturbanceKind,
    Disturbance<3>,
    Vector3<f64>,
    Vector3<f64>,
) {
    let mut rng = run_rng(seed, i as u64);
    let drag = rng.random_range(sc.cd_lo..=sc.cd_hi);
    let kind = draw_disturbance_kind(&mut rng);
    let d = Disturbance::new(
        kind,
        Vector3::repeat(sc.disturbance_bound),
        sc.t_final + 1.0,
        rng.random(),
    );
    let e0 = Vector3::from_fn(|i, _| 0.99 * sc.omega0[i] * rng.random_range(-1.0..=1.0));
    let s0 = Vector3::from_fn(|i, _| 0.99 * sc.phi0[i] * rng.random_range(-1.0..=1.0));
    let edot0 = s0 - e0 * sc.lambda;
    (drag, kind, d, e0, edot0)
}

/// The timing of a campaign flight: the plan's horizon at 500 Hz, no SMID, a log row every
/// `log_every` periods.
fn campaign_timing(duration: f64, log_every: usize) -> LoopConfig {
    let mut cfg = drag_timing(duration);
    cfg.smid_sample_every = 0;
    cfg.log_every = log_every.max(1);
    cfg
}

/// Flies run `i` of the scenario campaign ([`campaign_draw`]) on `plan`; returns the true
/// `C_d`, the disturbance kind, the effort and the run's summary.
fn fly_campaign_run(
    sc: &CollisionScenario,
    plan: &Flyable,
    seed: u64,
    i: usize,
    cfg: &LoopConfig,
    log: &mut dyn FnMut(&LogRow<3, 1>),
) -> Result<
    (
        f64,
        DisturbanceKind,
        f64,
        crate::sim::closed_loop::RunSummary,
    ),
    Error,
> {
    let (drag, kind, d, e0, edot0) = campaign_draw(sc, seed, i);
    let (effort, r) = fly(
        sc,
        &plan.reference,
        Box::new(plan.alpha.clone()),
        drag,
        d,
        (e0, edot0),
        (0.0, 0),
        cfg,
        log,
    )?;
    Ok((drag, kind, effort, r))
}

/// The tracking error of some runs against the tube they must stay in (thesis Fig. 4-2).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TubeTrace {
    /// Run index in the campaign (same draws as [`collision_campaign`]).
    pub run: usize,
    /// Disturbance kind.
    pub disturbance: String,
    /// Logged times (s).
    pub t: Vec<f64>,
    /// `ỹ = y − y*` per axis at those times.
    pub error: Vec<[f64; 3]>,
    /// The firmware's `Ω` per axis at those times.
    pub omega: Vec<[f64; 3]>,
    /// Fine-grid tube violations of the run.
    pub violations: usize,
}

/// Flies runs `0..runs` of the scenario campaign with logging every `every` control periods
/// (thesis Fig. 4-2: closed-loop trajectories inside the time-varying tube).
pub fn tube_traces(
    sc: &CollisionScenario,
    runs: usize,
    seed: u64,
    every: usize,
) -> Result<Vec<TubeTrace>, Error> {
    let plan = flyable(sc)?;
    let cfg = campaign_timing(plan.duration, every);
    (0..runs)
        .into_par_iter()
        .map(|i| {
            let (mut t, mut error, mut omega) = (Vec::new(), Vec::new(), Vec::new());
            let (_, kind, _, r) = fly_campaign_run(sc, &plan, seed, i, &cfg, &mut |row| {
                t.push(row.t);
                error.push(std::array::from_fn(|j| row.x.y[j] - row.r.y[j]));
                omega.push(std::array::from_fn(|j| row.omega[j]));
            })?;
            Ok(TubeTrace {
                run: i,
                disturbance: format!("{kind:?}"),
                t,
                error,
                omega,
                violations: r.violations,
            })
        })
        .collect()
}

/// Which runs a shard holds: run `i` belongs to shard `index` of `count` when
/// `i mod count = index` (any batch scheduler can run the shards independently; every run
/// draws from its own stream, so the union is the same as one campaign).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Shard {
    /// `0..count`.
    pub index: usize,
    /// Number of shards (≥ 1).
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = Error;
    /// `I/K` with `I < K`.
    fn from_str(s: &str) -> Result<Self, Error> {
        let (i, k) = s
            .split_once('/')
            .ok_or(Error::Invalid("a shard is I/K, e.g. 0/4".into()))?;
        let (index, count): (usize, usize) = (
            i.trim()
                .parse()
                .map_err(|_| Error::Invalid(format!("bad shard index {i:?}")))?,
            k.trim()
                .parse()
                .map_err(|_| Error::Invalid(format!("bad shard count {k:?}")))?,
        );
        if count == 0 || index >= count {
            return Err(Error::Invalid(format!(
                "shard {index}/{count}: need 0 ≤ I < K"
            )));
        }
        Ok(Self { index, count })
    }
}

/// One Monte Carlo flight of a scenario's plan.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct PlanRun {
    /// Run index.
    pub run: usize,
    /// The true parameter drawn for the run (collision: `C_d`; wing rock: `a1`).
    pub parameter: f64,
    /// Disturbance kind.
    pub disturbance: String,
    /// Fine-grid points outside the tube.
    pub violations: usize,
    /// `max |s|/Φ`.
    pub max_s_over_phi: f64,
    /// `max |ỹ|/Ω`.
    pub max_err_over_omega: f64,
    /// Effort: `∫‖u + g‖² dt` (collision), `∫u² dt` (wing rock).
    pub effort: f64,
}

/// A shard of a scenario Monte Carlo campaign (or, merged, the whole campaign).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct PlanCampaign {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Runs in the campaign (all shards).
    pub runs: usize,
    /// The shards this record holds.
    pub shards: Vec<Shard>,
    /// Runs with a fine-grid tube violation.
    pub runs_with_violations: usize,
    /// Largest `|s|/Φ`.
    pub max_s_over_phi: f64,
    /// Largest `|ỹ|/Ω`.
    pub max_err_over_omega: f64,
    /// Runs with an adversarial disturbance.
    pub adversarial_runs: usize,
    /// Every run, by index.
    pub per_run: Vec<PlanRun>,
    /// Wall time (s; summed over shards when merged).
    pub wall_seconds: f64,
}

impl PlanCampaign {
    fn summarise(&mut self) {
        self.per_run.sort_by_key(|r| r.run);
        self.runs_with_violations = self.per_run.iter().filter(|r| r.violations > 0).count();
        self.max_s_over_phi = self
            .per_run
            .iter()
            .map(|r| r.max_s_over_phi)
            .fold(0.0, f64::max);
        self.max_err_over_omega = self
            .per_run
            .iter()
            .map(|r| r.max_err_over_omega)
            .fold(0.0, f64::max);
        self.adversarial_runs = self
            .per_run
            .iter()
            .filter(|r| r.disturbance.starts_with("BangBang") || r.disturbance == "SignOfS")
            .count();
    }
    /// Combines shards of one campaign: same scenario, seed and size, no run twice.
    pub fn merge(parts: Vec<PlanCampaign>) -> Result<PlanCampaign, Error> {
        let mut it = parts.into_iter();
        let mut out = it.next().ok_or(Error::Invalid("nothing to merge".into()))?;
        for p in it {
            if p.scenario != out.scenario || p.seed != out.seed || p.runs != out.runs {
                return Err(Error::Invalid(format!(
                    "shards of different campaigns: {}/{}/{} and {}/{}/{}",
                    out.scenario, out.seed, out.runs, p.scenario, p.seed, p.runs
                )));
            }
            out.shards.extend(p.shards);
            out.per_run.extend(p.per_run);
            out.wall_seconds += p.wall_seconds;
        }
        out.summarise();
        if out.per_run.windows(2).any(|w| w[0].run == w[1].run) {
            return Err(Error::Invalid("a run appears in two shards".into()));
        }
        Ok(out)
    }
    /// Whether every run of the campaign is present.
    pub fn complete(&self) -> bool {
        self.per_run.len() == self.runs
    }
}

/// A Monte Carlo campaign of a collision scenario's plan: `runs` flights (those of `shard`)
/// with the true `C_d` uniform in the box, a random admissible disturbance (a third
/// adversarial: bang-bang or `D·sign(s)`; otherwise white noise, sinusoid, constant or
/// uniform) and a random initial error inside `(Φ0, Ω0)`; the tube is checked on the
/// fine grid. `progress` is called after each run.
pub fn collision_campaign(
    name: &str,
    sc: &CollisionScenario,
    runs: usize,
    seed: u64,
    shard: Shard,
    progress: &(dyn Fn() + Sync),
) -> Result<PlanCampaign, Error> {
    let start = std::time::Instant::now();
    let plan = flyable(sc)?;
    let cfg = campaign_timing(plan.duration, 1);
    sharded(name, runs, seed, shard, start, |i| {
        let (drag, kind, effort, r) = fly_campaign_run(sc, &plan, seed, i, &cfg, &mut |_| {})?;
        progress();
        Ok(PlanRun {
            run: i,
            parameter: drag,
            disturbance: kind_name(&kind),
            violations: r.violations,
            max_s_over_phi: r.max_s_over_phi,
            max_err_over_omega: r.max_err_over_omega,
            effort,
        })
    })
}

/// The runs of `shard` (in parallel, `fly_run(i)` each) as a campaign.
fn sharded(
    name: &str,
    runs: usize,
    seed: u64,
    shard: Shard,
    start: std::time::Instant,
    fly_run: impl Fn(usize) -> Result<PlanRun, Error> + Sync,
) -> Result<PlanCampaign, Error> {
    let mine: Vec<usize> = (0..runs)
        .filter(|i| i % shard.count == shard.index)
        .collect();
    let per_run: Vec<Result<PlanRun, Error>> = mine.into_par_iter().map(&fly_run).collect();
    let mut c = PlanCampaign {
        scenario: name.to_string(),
        seed,
        runs,
        shards: vec![shard],
        runs_with_violations: 0,
        max_s_over_phi: 0.0,
        max_err_over_omega: 0.0,
        adversarial_runs: 0,
        per_run: per_run.into_iter().collect::<Result<Vec<_>, _>>()?,
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    c.summarise();
    Ok(c)
}

/// A wing-rock scenario's Monte Carlo campaign: its certified plan (Problem 7) flown by the
/// f32 firmware, run `i` drawing (from ChaCha8 stream `i` of `seed`) the true coefficients
/// (a corner of Θ in one run of three, else uniform in Θ), the disturbance (as
/// [`collision_campaign`]) and the initial sliding error `s0 ∈ ±0.99 Φ0`.
pub fn wing_rock_campaign(
    name: &str,
    sc: &host_planner::scenario::WingRockScenario,
    runs: usize,
    seed: u64,
    shard: Shard,
    progress: &(dyn Fn() + Sync),
) -> Result<PlanCampaign, Error> {
    let start = std::time::Instant::now();
    let problem = host_planner::problems::wing_rock::WingRockProblem::new(sc)?;
    let plan = problem.solve(&ScpSettings::default());
    if !(plan.status.is_usable() && plan.certificate.certified) {
        return Err(Error::no_certified_plan("plan", &plan.status));
    }
    sharded(name, runs, seed, shard, start, |i| {
        let mut rng = run_rng(seed, i as u64);
        let corner = rng.random_bool(1.0 / 3.0);
        let truth: [f64; 4] = std::array::from_fn(|j| {
            let (lo, hi) = (sc.theta_lo[j], sc.theta_hi[j]);
            if corner {
                if rng.random_bool(0.5) {
                    lo
                } else {
                    hi
                }
            } else {
                rng.random_range(lo..=hi)
            }
        });
        let kind = draw_disturbance_kind(&mut rng);
        let s0 = rng.random_range(-0.99..=0.99);
        let (scenario, mut cfg) = crate::sim::scenarios::wing_rock_plan_flight(
            &problem,
            &plan,
            truth,
            kind,
            s0,
            rng.random(),
        )?;
        cfg.smid_sample_every = 0;
        let r = run::<f32, 1, 4, _, _>(scenario, &cfg, |_| {});
        if r.firmware_errors > 0 {
            return Err(Error::Controller(r.first_error.unwrap_or_default()));
        }
        progress();
        Ok(PlanRun {
            run: i,
            parameter: truth[0],
            disturbance: kind_name(&kind),
            violations: r.violations,
            max_s_over_phi: r.max_s_over_phi,
            max_err_over_omega: r.max_err_over_omega,
            effort: r.effort,
        })
    })
}

/// One row of Table 6.2: the `C_d` box after a run at noise level `N`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NoiseRow {
    /// `N / D`.
    pub noise_over_d: f64,
    /// Final box.
    pub cd_lo: f64,
    /// Final box.
    pub cd_hi: f64,
    /// Estimate (the box's centre).
    pub estimate: f64,
    /// `|estimate − 0.15|`.
    pub error: f64,
    /// Half width of the box (the error bound).
    pub bound: f64,
    /// Width reduction (percent).
    pub reduction_percent: f64,
    /// The thesis's reduction (percent).
    pub thesis_percent: f64,
    /// Fine-grid tube violations.
    pub violations: usize,
    /// SMID faults.
    pub smid_faults: u32,
    /// Tube kept, truth never excluded, box never grew.
    pub sound: bool,
}

/// Thesis Table 6.2's reductions at `N = 0, D/2, D, 2D, 5D`.
pub const TABLE_6_2_THESIS: [(f64, f64); 5] = [
    (0.0, 100.0),
    (0.5, 96.0),
    (1.0, 94.4),
    (2.0, 91.2),
    (5.0, 82.4),
];

impl NoiseRow {
    /// The column heads of [`Self::line`].
    pub const HEADER: &'static str =
        "  N/D   C_d box              estimate  error    bound    reduction (thesis)  tube violations  sound";

    /// The row as one line of a printed table under [`Self::HEADER`].
    pub fn line(&self) -> String {
        format!(
            "  {:<4}  [{:.5}, {:.5}]  {:.5}   {:.5}  {:.5}  {:5.1} % ({:5.1} %)   {:<15}  {}",
            self.noise_over_d,
            self.cd_lo,
            self.cd_hi,
            self.estimate,
            self.error,
            self.bound,
            self.reduction_percent,
            self.thesis_percent,
            self.violations,
            self.sound
        )
    }

    /// The row of a run at noise `N = noise_over_d · D` (true `C_d = 0.15`).
    pub fn of_run(
        noise_over_d: f64,
        thesis_percent: f64,
        s: &crate::sim::closed_loop::RunSummary,
    ) -> Self {
        let (lo, hi) = (s.theta_lo[0], s.theta_hi[0]);
        NoiseRow {
            noise_over_d,
            cd_lo: lo,
            cd_hi: hi,
            estimate: 0.5 * (lo + hi),
            error: (0.5 * (lo + hi) - 0.15).abs(),
            bound: 0.5 * (hi - lo),
            reduction_percent: 100.0 * s.reduction()[0],
            thesis_percent,
            violations: s.violations,
            smid_faults: s.smid_faults,
            sound: s.inside() && s.smid_truth_excluded == 0 && s.smid_box_grew == 0,
        }
    }
}

/// One noise level of [`identification`]: the Table 6.2 row and the traces of thesis
/// Figs. 6-3 to 6-7.
#[derive(Clone, Debug, PartialEq)]
pub struct Identification {
    /// The table row.
    pub row: NoiseRow,
    /// Logged times (s).
    pub t: Vec<f64>,
    /// True acceleration (per axis).
    pub accel_true: Vec<[f64; 3]>,
    /// Its noisy reading.
    pub accel_measured: Vec<[f64; 3]>,
    /// The `C_d` box over time.
    pub cd_lo: Vec<f64>,
    /// See `cd_lo`.
    pub cd_hi: Vec<f64>,
}

/// Thesis Table 6.2 and Figs. 6-3 to 6-7 as the thesis ran them: the *initial* ADTMPC plan
/// (minimum time with the prior box; Fig. 6-2a) tracked for its entirety with SMID running
/// (100 Hz samples, 25 Hz updates, box fed to the controller), true `C_d = 0.15`, a 0.5 Hz
/// sinusoidal disturbance reaching `±D` on every axis (phases from `seed`), accelerometer
/// noise uniform in `±N` for `N = 0, D/2, D, 2D, 5D`; firmware in `f32`.
pub fn identification(sc: &CollisionScenario, seed: u64) -> Result<Vec<Identification>, Error> {
    let Flyable {
        reference,
        alpha,
        duration,
        ..
    } = flyable(sc)?;
    let cfg = drag_timing(duration);
    TABLE_6_2_THESIS
        .par_iter()
        .map(|&(factor, thesis_percent)| {
            let d = Disturbance::new(
                DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
                Vector3::repeat(sc.disturbance_bound),
                duration + 1.0,
                seed,
            );
            let (mut t, mut accel_true, mut accel_measured, mut cd_lo, mut cd_hi) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let none = (Vector3::zeros(), Vector3::zeros());
            let (_, r) = fly(
                sc,
                &reference,
                Box::new(alpha.clone()),
                0.15,
                d,
                none,
                (factor * sc.disturbance_bound, seed + 1),
                &cfg,
                &mut |row| {
                    t.push(row.t);
                    accel_true.push(row.accel_true.into());
                    accel_measured.push(row.accel_measured.into());
                    cd_lo.push(row.theta_lo[0]);
                    cd_hi.push(row.theta_hi[0]);
                },
            )?;
            Ok(Identification {
                row: NoiseRow::of_run(factor, thesis_percent, &r),
                t,
                accel_true,
                accel_measured,
                cd_lo,
                cd_hi,
            })
        })
        .collect()
}

/// Table 6.2: `C_d` identification at `N = 0, D/2, D, 2D, 5D` over `duration` seconds
/// ([`crate::sim::scenarios::smid_drag`]), firmware in `float`.
pub fn table_6_2(duration: f64, float: montecarlo::FloatKind) -> Vec<NoiseRow> {
    use crate::sim::scenarios::smid_drag;
    TABLE_6_2_THESIS
        .into_iter()
        .map(|(factor, thesis_percent)| {
            let s = match float {
                montecarlo::FloatKind::F64 => {
                    let (sc, cfg) = smid_drag::<f64>(factor, duration);
                    run::<f64, 3, 1, _, _>(sc, &cfg, |_| {})
                }
                montecarlo::FloatKind::F32 => {
                    let (sc, cfg) = smid_drag::<f32>(factor, duration);
                    run::<f32, 3, 1, _, _>(sc, &cfg, |_| {})
                }
            };
            NoiseRow::of_run(factor, thesis_percent, &s)
        })
        .collect()
}
