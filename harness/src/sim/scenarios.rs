//! Built-in scenarios: the demo, the SPEC §8 parameter sets, and the random scenarios of
//! the Monte Carlo campaigns (random true θ in Θ, random admissible disturbances with a
//! share of adversarial ones, random initial errors inside the tube, random smooth
//! references and bandwidth profiles within `[α_lo, α_hi]`, `|α̇| ≤ v_max`, and in a share of
//! runs an uncertain input gain with the true gain anywhere in its bound).

use crate::sim::closed_loop::{LoopConfig, Scenario};
use crate::sim::disturbance::{Disturbance, DisturbanceKind};
use crate::sim::plant::{Drag3dPlant, WingRockPlant};
use crate::sim::sensor::{AccelSensor, NoiseMode};
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::reference::Reference;
use firmware_core::tube::BandwidthLimits;
use firmware_core::Real;
use host_planner::trajectory::{AlphaProfile, MinJerkSteps, SumOfSines};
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

/// Bandwidth limits from a `(α_lo, α_hi, v_max)` table entry.
pub fn limits((lo, hi, vmax): (f64, f64, f64)) -> BandwidthLimits<f64> {
    BandwidthLimits::new(lo, hi, vmax).expect("table limits are valid")
}

/// Wing-rock timing: 1 kHz control, 4 RK4 sub-steps. The rate is set by the sampled-data
/// margin: over one period the drift of `ṡ` under zero-order hold is about
/// `h (|a1| |φ̇| + |d³φ*/dt³| + …) ≈ 1 ms × 40 rad/s³ = 0.04 rad/s² < η ≈ 0.1 rad/s²`.
pub fn wing_rock_timing(duration: f64) -> LoopConfig {
    LoopConfig {
        control_dt: 1e-3,
        substeps: 4,
        duration,
        smid_sample_every: 10,
        smid_update_every: 4,
        smid_budget: usize::from(firmware_core::presets::SMID_BUDGET),
        adapt_controller: true,
        log_every: 10,
    }
}

/// Drag timing: 500 Hz control, 4 sub-steps (drift `h · 2 C_d ‖v‖ ‖a‖ + jerk` ≪ `η = 0.1`).
pub fn drag_timing(duration: f64) -> LoopConfig {
    LoopConfig {
        control_dt: 2e-3,
        substeps: 4,
        duration,
        smid_sample_every: 5,
        smid_update_every: 4,
        smid_budget: usize::from(firmware_core::presets::SMID_BUDGET),
        adapt_controller: true,
        log_every: 5,
    }
}

/// The Table 4.3/4.4 wing-rock uncertainty (box, `D`, known input gain).
pub fn wing_rock_uncertainty() -> Uncertainty<f64, 1, 4> {
    let theta = ParamBox::from_center(
        Vector4::from(WING_ROCK_NOMINAL),
        Vector4::from(WING_ROCK_HALF_WIDTH),
    )
    .expect("table box is valid");
    Uncertainty::new(theta, Vector1::new(WING_ROCK_D)).expect("table bounds are valid")
}

/// The demo: wing rock tracking SPEC §8's roll manoeuvre (12 s) at constant `α = α_hi`, a
/// true θ at a random-looking corner-free point of Θ, a sinusoidal disturbance reaching
/// `±D` at 0.5 Hz (exciting, as in thesis Fig. 6-9), accelerometer noise `N = 0.1 D`,
/// SMID running and feeding the controller.
pub fn demo() -> (Scenario<1, 4, WingRock, WingRockPlant>, LoopConfig) {
    let truth = [-31.2, 1.71, -6.1, 0.093];
    let unc = wing_rock_uncertainty();
    let gains = SlidingGains::new(Vector1::new(WING_ROCK_LAMBDA), Vector1::new(WING_ROCK_ETA))
        .expect("valid gains");
    let cfg = wing_rock_timing(12.0);
    let sc = Scenario {
        model: WingRock,
        plant: WingRockPlant {
            coefficients: truth,
            input_gain: 1.0,
        },
        true_theta: Vector4::from(truth),
        uncertainty: unc,
        gains,
        reference: Box::new(MinJerkSteps::<1>::wing_rock_roll()),
        alpha: Box::new(AlphaProfile::constant(Vector1::new(WING_ROCK_ALPHA.1))),
        alpha_limits: limits(WING_ROCK_ALPHA),
        disturbance: Disturbance::new(
            DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
            Vector1::new(WING_ROCK_D),
            cfg.duration,
            1,
        ),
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

/// Every random choice of a scenario, as plain numbers (fractions in `[0, 1]` unless said
/// otherwise), so that a property-test strategy can generate and shrink them and a
/// campaign can draw them from a seeded stream ([`Draw::from_rng`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    /// True θ as fractions of the box (per parameter, up to 4).
    pub theta: [f64; 4],
    /// Use the wider parameter box (drag: Table 6.1's `[0, 0.5]` instead of Table 4.1's `[0, 0.2]`).
    pub wide_box: bool,
    /// Input-gain uncertainty: `(Δ_B as a fraction of its range, true b̃ in [−1, 1] of Δ_B)`.
    pub input_gain: Option<(f64, f64)>,
    /// Disturbance kind index `0..7` (zero, constant, sinusoid, uniform, white noise,
    /// bang-bang, `D·sign(s)`) and its parameter fraction.
    pub disturbance: (usize, f64),
    /// Reference components: amplitude fractions per output, frequency fraction, phases (rad).
    pub reference: Vec<([f64; 3], f64, [f64; 3])>,
    /// Bandwidth profile per output: mean, amplitude, frequency fractions and phase (rad).
    pub alpha: [(f64, f64, f64, f64); 3],
    /// `Φ0` and `Ω0` fractions of their ranges, per output.
    pub tube0: [(f64, f64); 3],
    /// Initial errors as fractions in `[−1, 1]` of the tube: `(ỹ0/Ω0, s0/Φ0)` per output.
    pub initial: [(f64, f64); 3],
    /// Sensor noise level index `0..4` and whether the noise sits at its bound.
    pub noise: (usize, bool),
    /// Seeds of the disturbance and sensor realisations.
    pub seeds: (u64, u64),
}

/// The per-run generator: run `i` of a campaign with seed `seed` draws from ChaCha8 stream
/// `i` of that seed, so a run is reproducible on its own and independent of threading.
pub fn run_rng(seed: u64, run: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(run);
    rng
}

impl Draw {
    /// What a scenario from this draw with disturbance `kind` is like (campaign coverage).
    fn traits(&self, kind: DisturbanceKind) -> RandomTraits {
        RandomTraits {
            disturbance: kind,
            input_gain_uncertain: self.input_gain.is_some(),
        }
    }

    /// Draws every choice; a third of the disturbances are adversarial, a quarter of the
    /// runs have an uncertain input gain (half of those with the true gain at a bound).
    pub fn from_rng(rng: &mut impl Rng) -> Self {
        let mut u = || rng.random_range(0.0..=1.0);
        let theta = [u(), u(), u(), u()];
        let wide_box = u() < 0.5;
        let input_gain = (u() < 0.25).then(|| {
            (
                u(),
                if u() < 0.5 {
                    if u() < 0.5 {
                        1.0
                    } else {
                        -1.0
                    }
                } else {
                    2.0 * u() - 1.0
                },
            )
        });
        let disturbance = if u() < 1.0 / 3.0 {
            (if u() < 0.5 { 5 } else { 6 }, u())
        } else {
            (((u() * 5.0) as usize).min(4), u())
        };
        let n = 1 + ((u() * 3.0) as usize).min(2);
        let reference = (0..n)
            .map(|_| ([u(), u(), u()], u(), [u() * 6.3, u() * 6.3, u() * 6.3]))
            .collect();
        let alpha = [
            (u(), u(), u(), u() * 6.3),
            (u(), u(), u(), u() * 6.3),
            (u(), u(), u(), u() * 6.3),
        ];
        let tube0 = [(u(), u()), (u(), u()), (u(), u())];
        let initial = [
            (2.0 * u() - 1.0, 2.0 * u() - 1.0),
            (2.0 * u() - 1.0, 2.0 * u() - 1.0),
            (2.0 * u() - 1.0, 2.0 * u() - 1.0),
        ];
        let noise = (((u() * 4.0) as usize).min(3), u() < 0.5);
        let seeds = (rng.random(), rng.random());
        Self {
            theta,
            wide_box,
            input_gain,
            disturbance,
            reference,
            alpha,
            tube0,
            initial,
            noise,
            seeds,
        }
    }

    fn disturbance_kind(&self, dt: f64) -> DisturbanceKind {
        let f = self.disturbance.1.clamp(0.0, 1.0);
        match self.disturbance.0 {
            0 => DisturbanceKind::Zero,
            1 => DisturbanceKind::Constant,
            2 => DisturbanceKind::Sinusoid {
                frequency_hz: 0.1 + 2.9 * f,
            },
            3 => DisturbanceKind::UniformRandom {
                hold_s: 0.005 + 0.195 * f,
            },
            4 => DisturbanceKind::WhiteNoise {
                hold_s: dt * (1.0 + (9.0 * f).floor()),
                sigma: 0.3 + 0.7 * f,
            },
            5 => DisturbanceKind::BangBang {
                mean_switch_s: 0.02 + 0.48 * f,
            },
            _ => DisturbanceKind::SignOfS,
        }
    }

    fn alpha<const M: usize>(&self, (lo, hi, vmax): (f64, f64, f64)) -> AlphaProfile<M> {
        let mut p = AlphaProfile::constant(SVector::zeros());
        for (i, (m, a, w, ph)) in self.alpha.iter().take(M).enumerate() {
            let mean = lo + m.clamp(0.0, 1.0) * (hi - lo);
            let amp = a.clamp(0.0, 1.0) * (mean - lo).min(hi - mean);
            let omega_max = if amp > 0.0 {
                (vmax / amp).min(5.0)
            } else {
                1.0
            };
            p.mean[i] = mean;
            p.amplitude[i] = amp;
            p.omega[i] = w.clamp(0.0, 1.0) * omega_max;
            p.phase[i] = *ph;
        }
        p
    }

    /// Sum of sines with `|y* − offset| ≤ max_amp` and `|ẏ*| ≤ max_rate` per output.
    fn reference<const M: usize>(
        &self,
        max_amp: f64,
        max_rate: f64,
        offset: SVector<f64, M>,
    ) -> SumOfSines<M> {
        let n = self.reference.len().max(1) as f64;
        let components = self
            .reference
            .iter()
            .map(|(amp, w, phase)| {
                let omega = 0.2 + 1.8 * w.clamp(0.0, 1.0);
                let a = SVector::from_fn(|i, _| {
                    amp[i].clamp(0.0, 1.0) * (max_amp / n).min(max_rate / (omega * n))
                });
                (a, omega, SVector::from_fn(|i, _| phase[i]))
            })
            .collect();
        SumOfSines { offset, components }
    }

    /// `(Φ0, Ω0)` in the firmware's precision (so the initial condition holds exactly in `T`).
    fn tube0<T: Real, const M: usize>(
        &self,
        phi: (f64, f64),
        omega: (f64, f64),
    ) -> (SVector<f64, M>, SVector<f64, M>) {
        let pick =
            |f: f64, (lo, hi): (f64, f64)| T::lit(lo + f.clamp(0.0, 1.0) * (hi - lo)).to_f64();
        (
            SVector::from_fn(|i, _| pick(self.tube0[i].0, phi)),
            SVector::from_fn(|i, _| pick(self.tube0[i].1, omega)),
        )
    }

    /// Initial state inside the tube: `|ỹ0| ≤ Ω0`, `|s0| ≤ Φ0`.
    fn initial_state<const M: usize>(
        &self,
        r0: &Reference<f64, M>,
        lambda: f64,
        tube0: &(SVector<f64, M>, SVector<f64, M>),
    ) -> OutputState<f64, M> {
        let e = SVector::from_fn(|i, _| self.initial[i].0.clamp(-1.0, 1.0) * tube0.1[i]);
        let s = SVector::from_fn(|i, _| self.initial[i].1.clamp(-1.0, 1.0) * tube0.0[i]);
        OutputState::new(r0.y + e, r0.ydot + s - e * lambda)
    }

    fn sensor<const M: usize>(&self, d: f64, levels: [f64; 4]) -> AccelSensor<M> {
        let mode = if self.noise.1 {
            NoiseMode::AtBound
        } else {
            NoiseMode::Uniform
        };
        AccelSensor::new(
            SVector::repeat(levels[self.noise.0.min(3)] * d),
            mode,
            self.seeds.1,
        )
    }

    /// The true input-gain error `b̃` and its bound `Δ_B` for bound range `(lo, hi)`.
    fn input_gain(&self, (lo, hi): (f64, f64)) -> (f64, f64) {
        match self.input_gain {
            Some((db, bt)) => {
                let db = lo + db.clamp(0.0, 1.0) * (hi - lo);
                (db, bt.clamp(-1.0, 1.0) * db)
            }
            None => (0.0, 0.0),
        }
    }
}

/// A wing-rock scenario from a draw, 6 s long: Table 4.3/4.4 values, references with
/// `|φ*| ≤ 35°`, `|φ̇*| ≤ 60°/s`, `Φ0 ∈ [0.05, 0.5] rad/s`, `Ω0 ∈ [0, 0.1] rad`,
/// `Δ_B ∈ [0.05, 0.3]` when uncertain, noise `N ∈ {0, 0.1, 0.5, 1} D`.
pub fn wing_rock_from_draw<T: Real>(
    draw: &Draw,
) -> (
    Scenario<1, 4, WingRock, WingRockPlant>,
    LoopConfig,
    RandomTraits,
) {
    let cfg = wing_rock_timing(6.0);
    let base = wing_rock_uncertainty();
    let truth = Vector4::from_fn(|j, _| {
        base.theta.lo()[j] + draw.theta[j].clamp(0.0, 1.0) * base.theta.width()[j]
    });
    let (delta_b, b_true) = draw.input_gain((0.05, 0.3));
    let unc =
        Uncertainty::with_input_gain(base.theta, base.disturbance, SMatrix::from_element(delta_b))
            .expect("valid");
    let gains = SlidingGains::new(Vector1::new(WING_ROCK_LAMBDA), Vector1::new(WING_ROCK_ETA))
        .expect("valid gains");
    let kind = draw.disturbance_kind(cfg.control_dt);
    let reference = draw.reference::<1>(35.0 * DEG, 60.0 * DEG, Vector1::zeros());
    let tube0 = draw.tube0::<T, 1>((0.05, 0.5), (0.0, 0.1));
    let x0 = draw.initial_state(
        &host_planner::trajectory::Trajectory::sample(&reference, 0.0),
        WING_ROCK_LAMBDA,
        &tube0,
    );
    let sc = Scenario {
        model: WingRock,
        plant: WingRockPlant {
            coefficients: truth.into(),
            input_gain: 1.0 + b_true,
        },
        true_theta: truth,
        uncertainty: unc,
        gains,
        reference: Box::new(reference),
        alpha: Box::new(draw.alpha::<1>(WING_ROCK_ALPHA)),
        alpha_limits: limits(WING_ROCK_ALPHA),
        disturbance: Disturbance::new(kind, unc.disturbance, cfg.duration, draw.seeds.0),
        sensor: draw.sensor(WING_ROCK_D, [0.0, 0.1, 0.5, 1.0]),
        x0,
        tube0,
    };
    (sc, cfg, draw.traits(kind))
}

/// A drag scenario from a draw, 6 s long: `C_d` box of Table 4.1 (`[0, 0.2]`) or Table 6.1
/// (`[0, 0.5]`), gravity included, 3-D references with speeds up to about 2.4 m/s,
/// `Φ0 ∈ [0.1, 0.8]`, `Ω0 ∈ [0, 0.3]`, diagonal `Δ_B ∈ [0.02, 0.2]` when uncertain,
/// noise `N ∈ {0, 0.5, 1, 2} D`.
pub fn drag3d_from_draw<T: Real>(
    draw: &Draw,
) -> (
    Scenario<3, 1, Drag3d<T>, Drag3dPlant>,
    LoopConfig,
    RandomTraits,
) {
    let cfg = drag_timing(6.0);
    let cd_hi = if draw.wide_box { 0.5 } else { 0.2 };
    let theta = ParamBox::new(Vector1::new(0.0), Vector1::new(cd_hi)).expect("valid box");
    let truth = Vector1::new(draw.theta[0].clamp(0.0, 1.0) * cd_hi);
    let (delta_b, b_true) = draw.input_gain((0.02, 0.2));
    // The true gain error differs per axis: b̃_i takes the drawn fraction with alternating sign.
    let b_tilde = SMatrix::<f64, 3, 3>::from_diagonal(&Vector3::new(b_true, -b_true, b_true));
    let unc = Uncertainty::with_input_gain(
        theta,
        Vector3::repeat(DRAG_D),
        SMatrix::<f64, 3, 3>::identity() * delta_b,
    )
    .expect("valid");
    let gains = SlidingGains::new(Vector3::repeat(DRAG_LAMBDA), Vector3::repeat(DRAG_ETA))
        .expect("valid gains");
    let kind = draw.disturbance_kind(cfg.control_dt);
    let reference = draw.reference::<3>(5.0, 1.4, Vector3::new(0.0, 0.0, 1.0));
    let tube0 = draw.tube0::<T, 3>((0.1, 0.8), (0.0, 0.3));
    let x0 = draw.initial_state(
        &host_planner::trajectory::Trajectory::sample(&reference, 0.0),
        DRAG_LAMBDA,
        &tube0,
    );
    let sc = Scenario {
        model: Drag3d::new(Vector3::new(T::zero(), T::zero(), T::lit(-9.8))),
        plant: Drag3dPlant {
            drag: truth.x,
            gravity: Vector3::new(0.0, 0.0, -9.8),
            input_gain: SMatrix::identity() + b_tilde,
        },
        true_theta: truth,
        uncertainty: unc,
        gains,
        reference: Box::new(reference),
        alpha: Box::new(draw.alpha::<3>(DRAG_ALPHA)),
        alpha_limits: limits(DRAG_ALPHA),
        disturbance: Disturbance::new(kind, unc.disturbance, cfg.duration, draw.seeds.0),
        sensor: draw.sensor(DRAG_D, [0.0, 0.5, 1.0, 2.0]),
        x0,
        tube0,
    };
    (sc, cfg, draw.traits(kind))
}

/// Run `run` of a wing-rock campaign with seed `seed`.
pub fn random_wing_rock<T: Real>(
    seed: u64,
    run: u64,
) -> (
    Scenario<1, 4, WingRock, WingRockPlant>,
    LoopConfig,
    RandomTraits,
) {
    wing_rock_from_draw::<T>(&Draw::from_rng(&mut run_rng(seed, run)))
}

/// Run `run` of a drag campaign with seed `seed`.
pub fn random_drag3d<T: Real>(
    seed: u64,
    run: u64,
) -> (
    Scenario<3, 1, Drag3d<T>, Drag3dPlant>,
    LoopConfig,
    RandomTraits,
) {
    drag3d_from_draw::<T>(&Draw::from_rng(&mut run_rng(seed, run)))
}

/// The Table 6.1/6.2 identification scenario: drag with `C_d ∈ [0, 0.5]`, true `C_d = 0.15`,
/// `α = 2` fixed, gravity, a sinusoidal disturbance reaching `±D` on every axis (0.5 Hz —
/// the thesis gives no frequency), accelerometer noise uniform in `±noise_factor · D`, and
/// a reference sweeping `y* = 6 sin(t/3)` m (speed up to 2 m/s = Table 6.1's `ṙ_max`) at
/// 1 m altitude. SMID samples at 100 Hz and updates at 25 Hz.
pub fn smid_drag<T: Real>(
    noise_factor: f64,
    duration: f64,
) -> (Scenario<3, 1, Drag3d<T>, Drag3dPlant>, LoopConfig) {
    let cfg = drag_timing(duration);
    let theta = ParamBox::new(Vector1::new(0.0), Vector1::new(0.5)).expect("valid box");
    let unc = Uncertainty::new(theta, Vector3::repeat(DRAG_D)).expect("valid");
    let gains = SlidingGains::new(Vector3::repeat(DRAG_LAMBDA), Vector3::repeat(DRAG_ETA))
        .expect("valid gains");
    let reference = SumOfSines {
        offset: Vector3::new(0.0, 0.0, 1.0),
        components: vec![(Vector3::new(0.0, 6.0, 0.0), 1.0 / 3.0, Vector3::zeros())],
    };
    let sc = Scenario {
        model: Drag3d::new(Vector3::new(T::zero(), T::zero(), T::lit(-9.8))),
        plant: Drag3dPlant {
            drag: 0.15,
            gravity: Vector3::new(0.0, 0.0, -9.8),
            input_gain: SMatrix::identity(),
        },
        true_theta: Vector1::new(0.15),
        uncertainty: unc,
        gains,
        x0: OutputState::new(reference.offset, Vector3::new(0.0, 2.0, 0.0)),
        reference: Box::new(reference),
        alpha: Box::new(AlphaProfile::constant(Vector3::repeat(2.0))),
        alpha_limits: limits(DRAG_ALPHA),
        disturbance: Disturbance::new(
            DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
            Vector3::repeat(DRAG_D),
            duration,
            11,
        ),
        sensor: AccelSensor::new(
            Vector3::repeat(noise_factor * DRAG_D),
            NoiseMode::Uniform,
            12,
        ),
        tube0: (Vector3::repeat(0.3), Vector3::repeat(0.0)),
    };
    (sc, cfg)
}

/// Flies a wing-rock plan: the plan's reference and bandwidth `α(t)`, its `Φ0`, `Ω0` and
/// model box, against a true plant `truth ∈ Θ`, disturbance `kind` (bound `D` of the
/// scenario) and an initial sliding error `s0_frac · Φ0` (`ỹ0 = 0`, since `Ω0` may be 0).
pub fn wing_rock_plan_flight(
    problem: &host_planner::problems::wing_rock::WingRockProblem,
    plan: &host_planner::plan::Plan,
    truth: [f64; 4],
    kind: DisturbanceKind,
    s0_frac: f64,
    seed: u64,
) -> Result<(Scenario<1, 4, WingRock, WingRockPlant>, LoopConfig), crate::Error> {
    let sc = problem.spec();
    let alpha = plan.bandwidth_profile::<1>()?;
    let (unc, gains) = (sc.uncertainty()?, sc.gains()?);
    let mut cfg = wing_rock_timing(sc.t_final);
    cfg.control_dt = sc.certify_dt;
    let reference = problem.reference().clone();
    let r0 = host_planner::trajectory::Trajectory::sample(&reference, 0.0);
    let x0 = OutputState::new(
        r0.y,
        r0.ydot + Vector1::new(s0_frac.clamp(-1.0, 1.0) * sc.phi0[0]),
    );
    let scenario = Scenario {
        model: WingRock,
        plant: WingRockPlant {
            coefficients: truth,
            input_gain: 1.0,
        },
        true_theta: Vector4::from(truth),
        uncertainty: unc,
        gains,
        reference: Box::new(reference),
        alpha: Box::new(alpha),
        alpha_limits: sc.limits()?,
        disturbance: Disturbance::new(
            kind,
            Vector1::new(sc.disturbance_bound[0]),
            sc.t_final,
            seed,
        ),
        sensor: AccelSensor::new(Vector1::new(0.0), NoiseMode::Uniform, seed),
        x0,
        tube0: sc.tube0(),
    };
    Ok((scenario, cfg))
}
