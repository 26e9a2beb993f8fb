//! Built-in scenarios: the demo, the SPEC §8 parameter sets, and the random scenarios of
//! the Monte Carlo campaigns (random true θ in Θ, random admissible disturbances with a
//! share of adversarial ones, random initial errors inside the tube, random smooth
//! references and bandwidth profiles within `[α_lo, α_hi]`, `|α̇| ≤ v_max`, and in a share of
//! runs an uncertain input gain with the true gain anywhere in its bound).

use crate::closed_loop::{LoopConfig, Scenario};
use crate::disturbance::{Disturbance, DisturbanceKind};
use crate::plant::{Drag3dPlant, WingRockPlant};
use crate::reference::{AlphaProfile, MinJerkSteps, SumOfSines};
use crate::sensor::{AccelSensor, NoiseMode};
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::Real;
use nalgebra::{SMatrix, SVector, Vector1, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Degrees to radians.
pub const DEG: f64 = std::f64::consts::PI / 180.0;

/// Table 4.3 nominal wing-rock coefficients `a1..a4`.
pub const WING_ROCK_NOMINAL: [f64; 4] = [-32.7, 1.43, -5.48, 0.1];
/// Table 4.3 half widths.
pub const WING_ROCK_HALF_WIDTH: [f64; 4] = [2.5, 0.5, 1.2, 0.02];
/// Table 4.4: `α ∈ [4, 10]`, `v_max = 5`, `λ = 2`, `D = 1 rad/s²`, `η = 5.7°/s²`, `Φ0 = 15°/s`.
pub const WING_ROCK_ALPHA: (f64, f64, f64) = (4.0, 10.0, 5.0);
/// Table 4.4 `λ`.
pub const WING_ROCK_LAMBDA: f64 = 2.0;
/// Table 4.4 `D` (rad/s²).
pub const WING_ROCK_D: f64 = 1.0;
/// Table 4.4 `η` (rad/s²).
pub const WING_ROCK_ETA: f64 = 5.7 * DEG;
/// Table 4.4 `Φ(t0)` (rad/s).
pub const WING_ROCK_PHI0: f64 = 15.0 * DEG;

/// Table 4.1: `λ = 2`, `α ∈ [0.5, 4]`, `v_max = 2`, `D = 0.5`, `η = 0.1`.
pub const DRAG_ALPHA: (f64, f64, f64) = (0.5, 4.0, 2.0);
/// Table 4.1 `λ`.
pub const DRAG_LAMBDA: f64 = 2.0;
/// Table 4.1 `D` per axis.
pub const DRAG_D: f64 = 0.5;
/// Table 4.1 `η`.
pub const DRAG_ETA: f64 = 0.1;

/// Wing-rock timing: 1 kHz control, 4 RK4 sub-steps. The rate is set by the sampled-data
/// margin: over one period the drift of `ṡ` under zero-order hold is about
/// `h (|a1| |φ̇| + |d³φ*/dt³| + …) ≈ 1 ms × 40 rad/s³ = 0.04 rad/s² < η ≈ 0.1 rad/s²`.
pub fn wing_rock_timing(duration: f64) -> LoopConfig {
    LoopConfig { control_dt: 1e-3, substeps: 4, duration, smid_sample_every: 10, smid_update_every: 4, adapt_controller: true, log_every: 10 }
}

/// Drag timing: 500 Hz control, 4 sub-steps (drift `h · 2 C_d ‖v‖ ‖a‖ + jerk` ≪ `η = 0.1`).
pub fn drag_timing(duration: f64) -> LoopConfig {
    LoopConfig { control_dt: 2e-3, substeps: 4, duration, smid_sample_every: 5, smid_update_every: 4, adapt_controller: true, log_every: 5 }
}

/// The Table 4.3/4.4 wing-rock uncertainty (box, `D`, known input gain).
pub fn wing_rock_uncertainty() -> Uncertainty<f64, 1, 4> {
    let theta = ParamBox::from_center(Vector4::from(WING_ROCK_NOMINAL), Vector4::from(WING_ROCK_HALF_WIDTH)).expect("table box is valid");
    Uncertainty::new(theta, Vector1::new(WING_ROCK_D)).expect("table bounds are valid")
}

/// The demo: wing rock tracking SPEC §8's roll manoeuvre (12 s) at constant `α = α_hi`, a
/// true θ at a random-looking corner-free point of Θ, a sinusoidal disturbance reaching
/// `±D` at 0.5 Hz (exciting, as in thesis Fig. 6-9), accelerometer noise `N = 0.1 D`,
/// SMID running and feeding the controller.
pub fn demo() -> (Scenario<1, 4, WingRock, WingRockPlant>, LoopConfig) {
    let truth = [-31.2, 1.71, -6.1, 0.093];
    let unc = wing_rock_uncertainty();
    let gains = SlidingGains::new(Vector1::new(WING_ROCK_LAMBDA), Vector1::new(WING_ROCK_ETA)).expect("valid gains");
    let cfg = wing_rock_timing(12.0);
    let sc = Scenario {
        model: WingRock,
        plant: WingRockPlant { coefficients: truth, input_gain: 1.0 },
        true_theta: Vector4::from(truth),
        uncertainty: unc,
        gains,
        reference: Box::new(MinJerkSteps::<1>::wing_rock_roll()),
        alpha: AlphaProfile::constant(Vector1::new(WING_ROCK_ALPHA.1)),
        disturbance: Disturbance::new(DisturbanceKind::Sinusoid { frequency_hz: 0.5 }, Vector1::new(WING_ROCK_D), cfg.duration, 1),
        sensor: AccelSensor::new(Vector1::new(0.1 * WING_ROCK_D), NoiseMode::Uniform, 2),
        x0: OutputState::new(Vector1::new(0.0), Vector1::new(0.0)),
        tube0: (Vector1::new(WING_ROCK_PHI0), Vector1::new(0.0)),
    };
    (sc, cfg)
}

/// Facts about a random scenario (for reporting campaign coverage).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomTraits {
    /// The disturbance.
    pub disturbance: DisturbanceKind,
    /// Whether the input gain was uncertain.
    pub input_gain_uncertain: bool,
}

/// The per-run generator: run `i` of a campaign with seed `seed` draws from ChaCha8 stream
/// `i` of that seed, so a run is reproducible on its own and independent of threading.
pub fn run_rng(seed: u64, run: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(run);
    rng
}

fn random_disturbance_kind(rng: &mut ChaCha8Rng, dt: f64) -> DisturbanceKind {
    if rng.random_bool(1.0 / 3.0) {
        if rng.random_bool(0.5) {
            DisturbanceKind::SignOfS
        } else {
            DisturbanceKind::BangBang { mean_switch_s: rng.random_range(0.02..0.5) }
        }
    } else {
        match rng.random_range(0..5) {
            0 => DisturbanceKind::Zero,
            1 => DisturbanceKind::Constant,
            2 => DisturbanceKind::Sinusoid { frequency_hz: rng.random_range(0.1..3.0) },
            3 => DisturbanceKind::UniformRandom { hold_s: rng.random_range(0.005..0.2) },
            _ => DisturbanceKind::WhiteNoise { hold_s: dt * rng.random_range(1..10) as f64, sigma: rng.random_range(0.3..1.0) },
        }
    }
}

fn random_alpha<const M: usize>(rng: &mut ChaCha8Rng, (lo, hi, vmax): (f64, f64, f64)) -> AlphaProfile<M> {
    let mut p = AlphaProfile::constant(SVector::zeros());
    for i in 0..M {
        let mean = rng.random_range(lo..=hi);
        let amp = rng.random_range(0.0..=1.0) * (mean - lo).min(hi - mean);
        let omega_max = if amp > 0.0 { vmax / amp } else { 1.0 };
        p.mean[i] = mean;
        p.amplitude[i] = amp;
        p.omega[i] = rng.random_range(0.0..=1.0) * omega_max.min(5.0);
        p.phase[i] = rng.random_range(0.0..std::f64::consts::TAU);
    }
    p
}

fn random_sines<const M: usize>(rng: &mut ChaCha8Rng, max_amp: f64, max_rate: f64, offset: SVector<f64, M>) -> SumOfSines<M> {
    let n = rng.random_range(1..=3);
    let components = (0..n)
        .map(|_| {
            let omega = rng.random_range(0.2..2.0);
            let amp = SVector::from_fn(|_, _| rng.random_range(0.0..1.0) * (max_amp / n as f64).min(max_rate / (omega * n as f64)));
            let phase = SVector::from_fn(|_, _| rng.random_range(0.0..std::f64::consts::TAU));
            (amp, omega, phase)
        })
        .collect();
    SumOfSines { offset, components }
}

/// Initial state inside the tube: `|ỹ0| ≤ Ω0`, `|s0| ≤ Φ0`.
fn random_initial_state<const M: usize>(rng: &mut ChaCha8Rng, r0: &firmware_core::reference::Reference<f64, M>, lambda: f64, phi0: &SVector<f64, M>, omega0: &SVector<f64, M>) -> OutputState<f64, M> {
    let e = omega0.map(|o| rng.random_range(-1.0..=1.0) * o);
    let s = phi0.map(|p| rng.random_range(-1.0..=1.0) * p);
    OutputState::new(r0.y + e, r0.ydot + s - e * lambda)
}

/// Rounds a tube bound to the firmware's precision (downward-safe: the state is drawn
/// inside the rounded value, so the initial condition holds exactly in `T`).
fn in_precision<T: Real, const M: usize>(v: SVector<f64, M>) -> SVector<f64, M> {
    v.map(|x| T::lit(x).to_f64())
}

/// A random wing-rock scenario (run `run` of campaign `seed`), 6 s long.
pub fn random_wing_rock<T: Real>(seed: u64, run: u64) -> (Scenario<1, 4, WingRock, WingRockPlant>, LoopConfig, RandomTraits) {
    let mut rng = run_rng(seed, run);
    let cfg = wing_rock_timing(6.0);
    let base = wing_rock_uncertainty();
    let truth = Vector4::from_fn(|j, _| rng.random_range(base.theta.lo()[j]..=base.theta.hi()[j]));
    let input_gain_uncertain = rng.random_bool(0.25);
    let (delta_b, b_true) = if input_gain_uncertain {
        let db: f64 = rng.random_range(0.05..0.3);
        let bt = if rng.random_bool(0.5) { if rng.random_bool(0.5) { db } else { -db } } else { rng.random_range(-db..=db) };
        (db, bt)
    } else {
        (0.0, 0.0)
    };
    let unc = Uncertainty::with_input_gain(base.theta, base.disturbance, SMatrix::from_element(delta_b)).expect("valid");
    let gains = SlidingGains::new(Vector1::new(WING_ROCK_LAMBDA), Vector1::new(WING_ROCK_ETA)).expect("valid gains");
    let kind = random_disturbance_kind(&mut rng, cfg.control_dt);
    let reference = random_sines::<1>(&mut rng, 35.0 * DEG, 60.0 * DEG, Vector1::zeros());
    let alpha = random_alpha::<1>(&mut rng, WING_ROCK_ALPHA);
    let phi0 = in_precision::<T, 1>(Vector1::new(rng.random_range(0.05..0.5)));
    let omega0 = in_precision::<T, 1>(Vector1::new(rng.random_range(0.0..0.1)));
    let x0 = random_initial_state(&mut rng, &crate::reference::Trajectory::sample(&reference, 0.0), WING_ROCK_LAMBDA, &phi0, &omega0);
    let noise = [0.0, 0.1, 0.5, 1.0][rng.random_range(0..4)] * WING_ROCK_D;
    let mode = if rng.random_bool(0.5) { NoiseMode::AtBound } else { NoiseMode::Uniform };
    let sc = Scenario {
        model: WingRock,
        plant: WingRockPlant { coefficients: truth.into(), input_gain: 1.0 + b_true },
        true_theta: truth,
        uncertainty: unc,
        gains,
        reference: Box::new(reference),
        alpha,
        disturbance: Disturbance::new(kind, unc.disturbance, cfg.duration, rng.random()),
        sensor: AccelSensor::new(Vector1::new(noise), mode, rng.random()),
        x0,
        tube0: (phi0, omega0),
    };
    (sc, cfg, RandomTraits { disturbance: kind, input_gain_uncertain })
}

/// A random drag scenario (run `run` of campaign `seed`), 6 s long: `C_d` box of Table 4.1
/// (`[0, 0.2]`) or Table 6.1 (`[0, 0.5]`), gravity included, 3-D smooth reference with
/// speeds up to about 2.5 m/s.
pub fn random_drag3d<T: Real>(seed: u64, run: u64) -> (Scenario<3, 1, Drag3d<T>, Drag3dPlant>, LoopConfig, RandomTraits) {
    let mut rng = run_rng(seed, run);
    let cfg = drag_timing(6.0);
    let cd_hi = if rng.random_bool(0.5) { 0.2 } else { 0.5 };
    let theta = ParamBox::new(Vector1::new(0.0), Vector1::new(cd_hi)).expect("valid box");
    let truth = Vector1::new(rng.random_range(0.0..=cd_hi));
    let input_gain_uncertain = rng.random_bool(0.25);
    let (delta_b, b_true) = if input_gain_uncertain {
        let db: f64 = rng.random_range(0.02..0.2);
        let bt = SMatrix::<f64, 3, 3>::from_diagonal(&Vector3::from_fn(|_, _| if rng.random_bool(0.5) { if rng.random_bool(0.5) { db } else { -db } } else { rng.random_range(-db..=db) }));
        (SMatrix::<f64, 3, 3>::identity() * db, bt)
    } else {
        (SMatrix::zeros(), SMatrix::zeros())
    };
    let unc = Uncertainty::with_input_gain(theta, Vector3::repeat(DRAG_D), delta_b).expect("valid");
    let gains = SlidingGains::new(Vector3::repeat(DRAG_LAMBDA), Vector3::repeat(DRAG_ETA)).expect("valid gains");
    let kind = random_disturbance_kind(&mut rng, cfg.control_dt);
    let reference = random_sines::<3>(&mut rng, 5.0, 1.4, Vector3::new(0.0, 0.0, 1.0));
    let alpha = random_alpha::<3>(&mut rng, DRAG_ALPHA);
    let phi0 = in_precision::<T, 3>(Vector3::from_fn(|_, _| rng.random_range(0.1..0.8)));
    let omega0 = in_precision::<T, 3>(Vector3::from_fn(|_, _| rng.random_range(0.0..0.3)));
    let x0 = random_initial_state(&mut rng, &crate::reference::Trajectory::sample(&reference, 0.0), DRAG_LAMBDA, &phi0, &omega0);
    let noise = [0.0, 0.5, 1.0, 2.0][rng.random_range(0..4)] * DRAG_D;
    let mode = if rng.random_bool(0.5) { NoiseMode::AtBound } else { NoiseMode::Uniform };
    let gravity = Vector3::new(0.0, 0.0, -9.8);
    let sc = Scenario {
        model: Drag3d::new(Vector3::new(T::zero(), T::zero(), T::lit(-9.8))),
        plant: Drag3dPlant { drag: truth.x, gravity, input_gain: SMatrix::identity() + b_true },
        true_theta: truth,
        uncertainty: unc,
        gains,
        reference: Box::new(reference),
        alpha,
        disturbance: Disturbance::new(kind, unc.disturbance, cfg.duration, rng.random()),
        sensor: AccelSensor::new(Vector3::repeat(noise), mode, rng.random()),
        x0,
        tube0: (phi0, omega0),
    };
    (sc, cfg, RandomTraits { disturbance: kind, input_gain_uncertain })
}
