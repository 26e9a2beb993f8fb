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

/// The box `[lo, hi]` of f64 values as a box of `T`, rounded outward (so that it holds every
/// value of the f64 box, a truth at a corner included).
pub fn outward_box<T: Real, const P: usize>(
    lo: [f64; P],
    hi: [f64; P],
) -> Result<ParamBox<T, P>, InputError> {
    ParamBox::new(
        SVector::from_fn(|j, _| T::lit_down(lo.get(j).copied().unwrap_or(f64::NAN))),
        SVector::from_fn(|j, _| T::lit_up(hi.get(j).copied().unwrap_or(f64::NAN))),
    )
}

/// The drag model of the shipped images and scenarios: `Drag3d` with Earth's gravity,
/// `g = (0, 0, −9.8)` m/s² (thesis 4.1).
pub fn drag3d_model<T: Real>() -> crate::models::Drag3d<T> {
    crate::models::Drag3d::new(SVector::from([T::zero(), T::zero(), T::lit(-9.8)]))
}

/// ADTMPC collision avoidance, Table 6.1 (with Table 4.1's `λ`, `η`, `α` range): `λ = 2`,
/// `η = 0.1`, `D = 0.5`, prior `C_d ∈ [0, 0.5]`, `α ∈ [0.5, 4]` with `v_max = 5`,
/// accelerometer noise bound `noise`; 500 Hz control, SMID sampling at 100 Hz and updating
/// at 25 Hz, bounds reported when a width has dropped by 30 %, telemetry at 20 Hz, link
/// timeout 2 s.
pub fn drag3d_adtmpc<T: Real>(noise: f64) -> Result<NodeConfig<T, 3, 1>, InputError> {
    drag_adtmpc(noise)
}

/// The user-model id a drag node with `M ≠ 3` outputs announces (as [`ModelKind::User`]:
/// the wire's shipped kind [`ModelKind::Drag3d`] is the three-output model only):
/// `0xD000 + M`, so the planar vehicle of `scenarios/planar-drag-*.toml` is `0xD002`.
pub const fn drag_model_id(outputs: usize) -> u16 {
    0xD000 + outputs as u16
}

/// [`drag3d_adtmpc`] for the drag model in `M` position outputs (the same values on every
/// output): announced as [`ModelKind::Drag3d`] with three outputs, else as a
/// [`ModelKind::User`] model with id [`drag_model_id`]`(M)`.
pub fn drag_adtmpc<T: Real, const M: usize>(noise: f64) -> Result<NodeConfig<T, M, 1>, InputError> {
    let (kind, model_id) = if M == 3 {
        (ModelKind::Drag3d, 0)
    } else {
        (ModelKind::User, drag_model_id(M))
    };
    Ok(NodeConfig {
        kind,
        model_id,
        gains: SlidingGains::new(v(2.0), v(0.1))?,
        prior: Uncertainty::new(outward_box([0.0], [0.5])?, v(0.5))?,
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
/// `a = [−32.7 ± 2.5, 1.43 ± 0.5, −5.48 ± 1.2, 0.1 ± 0.02]` (the corners rounded outward to
/// `T`), `α ∈ [4, 10]` with
/// `v_max = 5`, noise bound `noise`; 1 kHz control, SMID sampling at 100 Hz and updating at
/// 25 Hz, bounds reported when a width has dropped by 30 %, telemetry at 20 Hz.
pub fn wing_rock_adtmpc<T: Real>(noise: f64) -> Result<NodeConfig<T, 1, 4>, InputError> {
    let prior = outward_box(
        [-32.7 - 2.5, 1.43 - 0.5, -5.48 - 1.2, 0.1 - 0.02],
        [-32.7 + 2.5, 1.43 + 0.5, -5.48 + 1.2, 0.1 + 0.02],
    )?;
    Ok(NodeConfig {
        kind: ModelKind::WingRock,
        model_id: 0,
        gains: SlidingGains::new(v(2.0), v(5.7f64.to_radians()))?,
        prior: Uncertainty::new(prior, v(1.0))?,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_prior_box_holds_its_f64_table_values() {
        let wr = wing_rock_adtmpc::<f32>(0.0).unwrap().prior.theta;
        let center = [-32.7, 1.43, -5.48, 0.1];
        let half = [2.5, 0.5, 1.2, 0.02];
        for j in 0..4 {
            assert!(
                f64::from(wr.lo()[j]) <= center[j] - half[j],
                "a{} lo",
                j + 1
            );
            assert!(
                f64::from(wr.hi()[j]) >= center[j] + half[j],
                "a{} hi",
                j + 1
            );
        }
        let dr = drag3d_adtmpc::<f32>(0.0).unwrap().prior.theta;
        assert!(f64::from(dr.lo()[0]) <= 0.0 && f64::from(dr.hi()[0]) >= 0.5);
        // Outward, and by at most one ulp.
        let b = outward_box::<f32, 1>([0.93], [0.93]).unwrap();
        let (lo, hi) = (b.lo()[0], b.hi()[0]);
        assert!(f64::from(lo) <= 0.93 && f64::from(lo.next_up()) > 0.93);
        assert!(f64::from(hi) >= 0.93 && f64::from(hi.next_down()) < 0.93);
    }
}
