//! The firmware contract: any input — NaN, ±∞, zero or negative Φ and α, huge values —
//! gets an error or a status, never a panic and never a non-finite command.

use firmware_core::boundary_layer::{BoundaryLayerController, SlidingGains};
use firmware_core::lp::{DenseLp, LpSettings};
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::reference::{Reference, ReferenceBounds};
use firmware_core::smid::{Sample, Smid};
use firmware_core::tube::{forcing_bound, TubeState};
use firmware_core::Real;
use nalgebra::{SMatrix, SVector, Vector1, Vector3, Vector4};
use proptest::prelude::*;

/// Drag controller on arbitrary box, state, reference, Φ, α, D and Δ_B: either an error, or
/// a finite command with `Φ > 0`, `α > 0`.
fn controller_case<T: Real>(v: &[f64]) -> Result<(), TestCaseError> {
    let c = |i: usize| T::lit(v[i]);
    let (Ok(theta), Ok(gains)) = (
        ParamBox::new(Vector1::new(c(0)), Vector1::new(c(1))),
        SlidingGains::new(Vector3::repeat(c(2)), Vector3::repeat(T::lit(0.1))),
    ) else {
        return Ok(());
    };
    let Ok(unc) =
        Uncertainty::with_input_gain(theta, Vector3::repeat(c(3)), SMatrix::identity() * c(4))
    else {
        return Ok(());
    };
    let x = OutputState::new(
        Vector3::new(c(5), c(6), c(7)),
        Vector3::new(c(8), c(9), c(10)),
    );
    let r = Reference::new(
        Vector3::new(c(11), T::zero(), T::one()),
        Vector3::new(c(12), T::zero(), T::zero()),
        Vector3::new(c(13), T::zero(), T::zero()),
    );
    let (phi, alpha) = (Vector3::repeat(c(14)), Vector3::repeat(c(15)));
    let ctrl = BoundaryLayerController::new(gains);
    if let Ok(out) = ctrl.command(
        &Drag3d::<T>::with_earth_gravity(),
        &unc,
        &x,
        &r,
        &phi,
        &alpha,
    ) {
        prop_assert!(out.u.iter().all(|u| u.is_finite()));
        prop_assert!(phi.iter().all(|p| *p > T::zero()) && alpha.iter().all(|a| *a > T::zero()));
    }
    Ok(())
}

/// Any f64, weighted towards the troublesome ones.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => any::<f64>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(0xbad), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn controller_never_commands_non_finite_values(v in prop::collection::vec(wild(), 16)) {
        controller_case::<f64>(&v)?;
        controller_case::<f32>(&v)?;
    }

    #[test]
    fn tube_step_rejects_or_stays_finite(v in prop::collection::vec(wild(), 8)) {
        if let Ok(t) = TubeState::new(Vector1::new(v[0]), Vector1::new(v[1])) {
            if let Ok(n) = t.propagate(v[2], &Vector1::new(v[3]), &Vector1::new(v[4]), &Vector1::new(v[5]), &Vector1::new(v[6])) {
                prop_assert!(n.phi().x > 0.0 && n.phi().x.is_finite() && n.omega().x >= 0.0 && n.omega().x.is_finite());
            }
        }
        let r0 = Reference::new(Vector1::new(v[0]), Vector1::new(v[1]), Vector1::new(v[2]));
        let r1 = Reference::new(Vector1::new(v[3]), Vector1::new(v[4]), Vector1::new(v[5]));
        if let Ok(b) = ReferenceBounds::over_step(&r0, &r1, v[6], &Vector1::new(v[7])) {
            let th = ParamBox::from_center(Vector4::new(-32.7, 1.43, -5.48, 0.1), Vector4::new(2.5, 0.5, 1.2, 0.02)).unwrap();
            let unc = Uncertainty::new(th, Vector1::new(1.0)).unwrap();
            let g = SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap();
            let _ = forcing_bound(&WingRock, &unc, &g, &b);
        }
    }

    #[test]
    fn smid_and_lp_never_panic(v in prop::collection::vec(wild(), 40)) {
        let th = ParamBox::from_center(Vector4::new(-32.7, 1.43, -5.48, 0.1), Vector4::new(2.5, 0.5, 1.2, 0.02)).unwrap();
        let unc = Uncertainty::new(th, Vector1::new(1.0)).unwrap();
        if let Ok(mut smid) = Smid::<f64, 1, 4, 4>::new(th, Vector1::new(v[0])) {
            for k in 0..8 {
                let s = Sample { x: OutputState::new(Vector1::new(v[1 + k]), Vector1::new(v[9 + k])), u: Vector1::new(v[17 + k]), accel: Vector1::new(v[25 + k]) };
                let before = *smid.theta();
                let _ = smid.push(&WingRock, &unc, &s);
                let _ = smid.update();
                prop_assert!(smid.theta().is_subset_of(&before));
            }
        }
        let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
        for k in 0..6 {
            let _ = lp.push(SVector::<f64, 2>::new(v[k], v[k + 6]), v[k + 12]);
        }
        let _ = lp.solve(&SVector::<f64, 2>::new(v[30], v[31]), &LpSettings::for_type());
    }
}
