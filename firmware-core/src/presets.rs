//! Node configurations of the thesis's two experiments (SPEC §8), for firmware images,
//! benchmarks and tests. Hosts that plan from a scenario file override the fields the file
//! sets (struct update syntax).

use crate::boundary_layer::SlidingGains;
use crate::model::{ParamBox, Uncertainty};
use crate::node::NodeConfig;
use crate::protocol::ModelKind;
use crate::tube::BandwidthLimits;
use crate::{InputError, Real};
use nalgebra::SVector;

/// Units of SMID update work per control period in both presets (one LP pivot or LP start
/// each; `harness measure-firmware` measures what the worst period then costs).
pub const SMID_BUDGET: u16 = 12;

fn v<T: Real, const N: usize>(x: f64) -> SVector<T, N> {
    SVector::repeat(T::lit(x))
}

/// ADTMPC collision avoidance, Table 6.1 (with Table 4.1's `λ`, `η`, `α` range): `λ = 2`,
/// `η = 0.1`, `D = 0.5`, prior `C_d ∈ [0, 0.5]`, `α ∈ [0.5, 4]` with `v_max = 5`,
/// accelerometer noise bound `noise`; 500 Hz control, SMID sampling at 100 Hz and updating
/// at 25 Hz, bounds reported when a width has dropped by 30 %, telemetry at 20 Hz, link
/// timeout 2 s.
pub fn drag3d_adtmpc<T: Real>(noise: f64) -> Result<NodeConfig<T, 3, 1>, InputError> {
    Ok(NodeConfig {
        kind: ModelKind::Drag3d,
        gains: SlidingGains::new(v(2.0), v(0.1))?,
        prior: Uncertainty::new(ParamBox::new(v(0.0), v(0.5))?, v(0.5))?,
        noise_bound: v(noise),
        limits: BandwidthLimits::new(T::lit(0.5), T::lit(4.0), T::lit(5.0))?,
        control_period_us: 2000,
        smid_sample_every: 5,
        smid_update_every: 4,
        smid_budget: SMID_BUDGET,
        report_fraction: T::lit(0.3),
        telemetry_every: 25,
        link_timeout_us: 2_000_000,
        y_max: v(1e3),
        ydot_max: v(50.0),
        accel_max: v(500.0),
    })
}

/// ADTMPC wing rock, Tables 4.3 and 4.4: `λ = 2`, `η = 5.7°/s²`, `D = 1 rad/s²`, prior
/// `a = [−32.7 ± 2.5, 1.43 ± 0.5, −5.48 ± 1.2, 0.1 ± 0.02]` (the corners, each rounded to
/// the nearest `T`), `α ∈ [4, 10]` with
/// `v_max = 5`, noise bound `noise`; 1 kHz control, SMID sampling at 100 Hz and updating at
/// 25 Hz, bounds reported when a width has dropped by 30 %, telemetry at 20 Hz.
pub fn wing_rock_adtmpc<T: Real>(noise: f64) -> Result<NodeConfig<T, 1, 4>, InputError> {
    let lo = SVector::<T, 4>::new(T::lit(-35.2), T::lit(0.93), T::lit(-6.68), T::lit(0.08));
    let hi = SVector::<T, 4>::new(T::lit(-30.2), T::lit(1.93), T::lit(-4.28), T::lit(0.12));
    Ok(NodeConfig {
        kind: ModelKind::WingRock,
        gains: SlidingGains::new(v(2.0), v(5.7f64.to_radians()))?,
        prior: Uncertainty::new(ParamBox::new(lo, hi)?, v(1.0))?,
        noise_bound: v(noise),
        limits: BandwidthLimits::new(T::lit(4.0), T::lit(10.0), T::lit(5.0))?,
        control_period_us: 1000,
        smid_sample_every: 10,
        smid_update_every: 4,
        smid_budget: SMID_BUDGET,
        report_fraction: T::lit(0.3),
        telemetry_every: 50,
        link_timeout_us: 2_000_000,
        y_max: v(10.0),
        ydot_max: v(50.0),
        accel_max: v(2000.0),
    })
}
