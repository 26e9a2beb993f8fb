//! # A pendulum, brought as a user's own system
//!
//! `θ̈ = −a1 sin θ − a2 θ̇ + 2u + d` with `a1 ∈ [8, 12]`, `a2 ∈ [0.1, 0.5]`, `|d| ≤ 0.5`: the
//! worked example of `docs/your-own-system.md`, written against the public API only.
//!
//! - [`Pendulum`]: the controller's model (`no_std`, any [`Real`]), step 1 of the guide.
//! - [`node_config`]: the node's configuration (`no_std`), step 4.
//! - [`host`] (feature `host`, the default): the true plant, the planning spec along the
//!   swings, the ADTMPC mission, steps 2, 5 and 6.
//!
//! The firmware image (step 7) is the crate in `firmware/`, nine lines around
//! `dtmpc_firmware::node_image!`; `tests/pendulum.rs` checks every step, the image under
//! QEMU included (ignored without QEMU; CI runs it).
#![cfg_attr(not(feature = "host"), no_std)]

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, OutputState, Uncertainty};
use firmware_core::nalgebra::{SMatrix, SVector};
use firmware_core::node::NodeConfig;
use firmware_core::presets::outward_box;
use firmware_core::protocol::ModelKind;
use firmware_core::tube::BandwidthLimits;
use firmware_core::{InputError, Real};

#[cfg(feature = "host")]
pub mod host;

/// The controller's model of the pendulum: `F0 = 0`, `φ(x) = (−sin θ, −θ̇)`, `B̂ = 2`
/// (SPEC §1's `ÿ = F0(x) + φ(x)ᵀθ + B(x)u + d`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pendulum;

impl<T: Real> Model<T, 1, 2> for Pendulum {
    fn known_part(&self, _: &OutputState<T, 1>) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn regressor(&self, x: &OutputState<T, 1>) -> SMatrix<T, 1, 2> {
        // The guide's rule: transcendental functions through `LibmMath` (the same bits on
        // the host and on the microcontroller).
        SMatrix::<T, 1, 2>::new(-x.y.x.sin_libm(), -x.ydot.x)
    }
    fn regressor_magnitude_bound(
        &self,
        y: &SVector<T, 1>,
        ydot: &SVector<T, 1>,
    ) -> SMatrix<T, 1, 2> {
        // |sin θ| ≤ min(1, |θ|).
        SMatrix::<T, 1, 2>::new(y.x.abs().min(T::one()), ydot.x.abs())
    }
    fn known_part_magnitude_bound(&self, _: &SVector<T, 1>, _: &SVector<T, 1>) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn regressor_rate_bound(
        &self,
        _: &SVector<T, 1>,
        ydot: &SVector<T, 1>,
        yddot: &SVector<T, 1>,
    ) -> SMatrix<T, 1, 2> {
        // |d/dt(−sin θ)| = |cos θ · θ̇| ≤ |θ̇|, |d/dt(−θ̇)| = |θ̈|.
        SMatrix::<T, 1, 2>::new(ydot.x.abs(), yddot.x.abs())
    }
    fn known_part_rate_bound(
        &self,
        _: &SVector<T, 1>,
        _: &SVector<T, 1>,
        _: &SVector<T, 1>,
    ) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn input_matrix(&self, _: &OutputState<T, 1>) -> SMatrix<T, 1, 1> {
        SMatrix::<T, 1, 1>::new(T::lit(2.0))
    }
    fn solve_input(&self, _: &OutputState<T, 1>, v: &SVector<T, 1>) -> Option<SVector<T, 1>> {
        Some(v / T::lit(2.0))
    }
    fn input_inverse_bound(
        &self,
        _: &SVector<T, 1>,
        _: &SVector<T, 1>,
    ) -> Option<SMatrix<T, 1, 1>> {
        // B̂ = 2 everywhere (needed only for an actuator constraint in the planner).
        Some(SMatrix::<T, 1, 1>::new(T::lit(0.5)))
    }
}

/// The prior parameter box `[a1, a2]`.
pub const THETA_LO: [f64; 2] = [8.0, 0.1];
/// See [`THETA_LO`].
pub const THETA_HI: [f64; 2] = [12.0, 0.5];
/// The disturbance bound `D` (rad/s²).
pub const DISTURBANCE_BOUND: f64 = 0.5;
/// The sliding gains `λ` (1/s) and `η` (rad/s²).
pub const LAMBDA: f64 = 2.0;
/// See [`LAMBDA`].
pub const ETA: f64 = 0.1;
/// The bandwidth range `[α_lo, α_hi]` and rate bound `v_max` (1/s, 1/s²).
pub const ALPHA: [f64; 3] = [2.0, 10.0, 5.0];

/// The id the pendulum announces on the wire with `ModelKind::User` (any `u16` the user
/// chooses; the host's Hello must carry the same).
pub const MODEL_ID: u16 = 0x0701;

/// The pendulum node's configuration (guide step 4): announced as `(User, MODEL_ID)`, the
/// prior box rounded outward to `T`, `D`, the gains and bandwidth limits above,
/// accelerometer noise bound `noise`; 1 kHz control, SMID sampling at 100 Hz and updating
/// at 25 Hz, bounds reported when a width has dropped by 30 %, telemetry at 20 Hz.
pub fn node_config<T: Real>(noise: f64) -> Result<NodeConfig<T, 1, 2>, InputError> {
    let v = |x: f64| SVector::<T, 1>::new(T::lit(x));
    let [alpha_lo, alpha_hi, rate] = ALPHA;
    Ok(NodeConfig {
        kind: ModelKind::User,
        model_id: MODEL_ID,
        gains: SlidingGains::new(v(LAMBDA), v(ETA))?,
        prior: Uncertainty::new(outward_box(THETA_LO, THETA_HI)?, v(DISTURBANCE_BOUND))?,
        noise_bound: v(noise),
        limits: BandwidthLimits::new(T::lit(alpha_lo), T::lit(alpha_hi), T::lit(rate))?,
        control_period_us: 1000,
        smid_sample_every: 10,
        smid_update_every: 4,
        smid_budget: firmware_core::presets::SMID_BUDGET,
        report_fraction: T::lit(0.3),
        telemetry_every: 50,
        link_timeout_us: 2_000_000,
        y_max: v(10.0),
        ydot_max: v(50.0),
        accel_max: v(500.0),
    })
}
