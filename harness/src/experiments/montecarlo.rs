//! Monte Carlo campaigns: many random scenarios ([`crate::sim::scenarios`]), run in parallel
//! (rayon), each from its own deterministic stream, summarised into one record.

use crate::sim::closed_loop::{run, RunSummary};
use crate::sim::scenarios::{random_drag3d, random_wing_rock, RandomTraits};
use firmware_core::Real;
use rayon::prelude::*;
use serde::Serialize;

use crate::Error;

/// The model a campaign flies: the protocol's own [`ModelKind`], one enum for the whole
/// project. A campaign draws random scenarios of a shipped model (`Drag3d`, `WingRock`);
/// `User` has none ([`campaign`] refuses it). In files it is named as on the command line
/// ([`model_name`]).
pub use firmware_core::protocol::ModelKind;

/// The name of a shipped model in campaign files and on the command line (`"drag3d"`,
/// `"wing-rock"`; `"user"` for a model of the user's own).
pub fn model_name(model: ModelKind) -> &'static str {
    match model {
        ModelKind::Drag3d => "drag3d",
        ModelKind::WingRock => "wing-rock",
        ModelKind::User => "user",
    }
}

/// The shipped model named `name` ([`model_name`]'s inverse; the command line's parser).
pub fn shipped_model(name: &str) -> Result<ModelKind, Error> {
    [ModelKind::Drag3d, ModelKind::WingRock]
        .into_iter()
        .find(|m| model_name(*m) == name)
        .ok_or_else(|| {
            Error::Invalid(format!(
                "no random scenarios of model {name:?}: the shipped models are drag3d, wing-rock"
            ))
        })
}

fn serialize_model<S: serde::Serializer>(model: &ModelKind, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(model_name(*model))
}

/// Firmware float type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FloatKind {
    /// Single precision (the microcontroller's).
    F32,
    /// Double precision.
    F64,
}

/// A campaign's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignSummary {
    /// Model.
    #[serde(serialize_with = "serialize_model")]
    pub model: ModelKind,
    /// Float type of the firmware.
    pub float: FloatKind,
    /// Seed.
    pub seed: u64,
    /// Runs.
    pub runs: usize,
    /// Runs where `|s| > Φ` or `|ỹ| > Ω` anywhere on the fine grid.
    pub violations: usize,
    /// Largest `|s|/Φ` over all runs.
    pub max_s_over_phi: f64,
    /// Largest `|ỹ|/Ω` over all runs.
    pub max_err_over_omega: f64,
    /// Largest `|dỹ/dt| / (Φ + λΩ)` over all runs.
    pub max_rate_ratio: f64,
    /// Runs whose firmware returned an error.
    pub firmware_error_runs: usize,
    /// SMID updates after which the truth was outside the box (all runs).
    pub smid_truth_excluded: usize,
    /// SMID updates after which the box grew (all runs).
    pub smid_box_grew: usize,
    /// SMID faults (inconsistent windows) over all runs.
    pub smid_faults: u64,
    /// SMID updates where an LP hit its iteration limit (all runs).
    pub smid_solver_limits: usize,
    /// Largest LP iteration count of one SMID update (all runs).
    pub smid_max_lp_iterations: usize,
    /// Runs with an adversarial disturbance (`D·sign(s)` or bang-bang).
    pub adversarial_runs: usize,
    /// Runs with an uncertain input gain.
    pub input_gain_runs: usize,
    /// Fine-grid points checked over all runs.
    pub fine_points: usize,
    /// Run index of the largest `|s|/Φ`.
    pub worst_run: usize,
    /// Wall-clock time (s).
    pub wall_seconds: f64,
}

fn run_one<T: Real>(model: ModelKind, seed: u64, i: u64) -> (RunSummary, RandomTraits) {
    match model {
        // `campaign` refuses `User` before any run; a wing-rock run stands in, never reached.
        ModelKind::WingRock | ModelKind::User => {
            let (sc, mut cfg, traits) = random_wing_rock::<T>(seed, i);
            cfg.log_every = 0;
            (run::<T, 1, 4, _, _>(sc, &cfg, |_| {}), traits)
        }
        ModelKind::Drag3d => {
            let (sc, mut cfg, traits) = random_drag3d::<T>(seed, i);
            cfg.log_every = 0;
            (run::<T, 3, 1, _, _>(sc, &cfg, |_| {}), traits)
        }
    }
}

/// Runs `runs` random scenarios of `model` from `seed`; `progress` is called after each run.
/// A user's model has no random scenarios: `Err` for [`ModelKind::User`].
pub fn campaign(
    model: ModelKind,
    float: FloatKind,
    runs: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<CampaignSummary, Error> {
    let never = std::sync::atomic::AtomicBool::new(false);
    campaign_until(model, float, runs, seed, progress, &never)
}

/// [`campaign`], stopping early once `stop` is set: runs not yet started are skipped, and
/// the result is then `Err` (a cancelled campaign has no summary).
pub fn campaign_until(
    model: ModelKind,
    float: FloatKind,
    runs: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
    stop: &std::sync::atomic::AtomicBool,
) -> Result<CampaignSummary, Error> {
    use std::sync::atomic::Ordering;
    shipped_model(model_name(model))?;
    let start = std::time::Instant::now();
    let results: Vec<(RunSummary, RandomTraits)> = (0..runs as u64)
        .into_par_iter()
        .filter(|_| !stop.load(Ordering::Relaxed))
        .map(|i| {
            let r = match float {
                FloatKind::F32 => run_one::<f32>(model, seed, i),
                FloatKind::F64 => run_one::<f64>(model, seed, i),
            };
            progress();
            r
        })
        .collect();
    if stop.load(Ordering::Relaxed) {
        return Err(Error::Invalid(format!(
            "the campaign was stopped after {} of {runs} runs",
            results.len()
        )));
    }
    let mut s = CampaignSummary {
        model,
        float,
        seed,
        runs,
        violations: 0,
        max_s_over_phi: 0.0,
        max_err_over_omega: 0.0,
        max_rate_ratio: 0.0,
        firmware_error_runs: 0,
        smid_truth_excluded: 0,
        smid_box_grew: 0,
        smid_faults: 0,
        smid_solver_limits: 0,
        smid_max_lp_iterations: 0,
        adversarial_runs: 0,
        input_gain_runs: 0,
        fine_points: 0,
        worst_run: 0,
        wall_seconds: 0.0,
    };
    for (i, (r, traits)) in results.iter().enumerate() {
        s.violations += usize::from(r.violations > 0);
        if r.max_s_over_phi > s.max_s_over_phi {
            s.max_s_over_phi = r.max_s_over_phi;
            s.worst_run = i;
        }
        s.max_err_over_omega = s.max_err_over_omega.max(r.max_err_over_omega);
        s.max_rate_ratio = s.max_rate_ratio.max(r.max_rate_ratio);
        s.firmware_error_runs += usize::from(r.firmware_errors > 0);
        s.smid_truth_excluded += r.smid_truth_excluded;
        s.smid_box_grew += r.smid_box_grew;
        s.smid_faults += u64::from(r.smid_faults);
        s.smid_solver_limits += r.smid_solver_limits;
        s.smid_max_lp_iterations = s.smid_max_lp_iterations.max(r.smid_max_lp_iterations);
        s.adversarial_runs += usize::from(traits.disturbance.is_adversarial());
        s.input_gain_runs += usize::from(traits.input_gain_uncertain);
        s.fine_points += r.fine_points;
    }
    s.wall_seconds = start.elapsed().as_secs_f64();
    Ok(s)
}
