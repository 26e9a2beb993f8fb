//! SMID (SPEC §6): the true θ is never excluded, the box never grows, and with an exciting
//! disturbance it shrinks. Samples come straight from the true dynamics with `|d| ≤ D`,
//! `|n| ≤ N` — often exactly at the bounds, the hardest case for soundness.

use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::smid::{Sample, Smid, SmidStatus};
use firmware_core::Real;
use harness::sim::closed_loop::run;
use harness::sim::scenarios::smid_drag;
use nalgebra::{SVector, Vector1, Vector3, Vector4};
use proptest::prelude::*;

/// One wing-rock sample: state, input, disturbance and noise as fractions of their bounds
/// (`±1` are the bounds themselves).
#[derive(Clone, Debug)]
struct RawSample {
    phi: f64,
    rate: f64,
    u: f64,
    d: f64,
    n: f64,
}

fn raw_sample() -> impl Strategy<Value = RawSample> {
    let at_bound_or_inside = || prop_oneof![Just(1.0), Just(-1.0), -1.0..=1.0f64];
    (
        -1.0..=1.0f64,
        -2.0..=2.0f64,
        -20.0..=20.0f64,
        at_bound_or_inside(),
        at_bound_or_inside(),
    )
        .prop_map(|(phi, rate, u, d, n)| RawSample { phi, rate, u, d, n })
}

fn check_wing_rock<T: Real>(
    truth_frac: [f64; 4],
    noise: f64,
    samples: &[RawSample],
    update_every: usize,
) -> Result<(), TestCaseError> {
    let center = Vector4::new(-32.7, 1.43, -5.48, 0.1);
    let half = Vector4::new(2.5, 0.5, 1.2, 0.02);
    let d_bound = 1.0;
    let theta0 = ParamBox::<T, 4>::from_center(center.map(T::lit), half.map(T::lit)).unwrap();
    // The truth is placed in the firmware's own box (its corners are exact in T and f64).
    let (lo0, hi0) = (theta0.lo().map(T::to_f64), theta0.hi().map(T::to_f64));
    let truth = Vector4::from_fn(|j, _| {
        if truth_frac[j] >= 1.0 {
            hi0[j]
        } else {
            lo0[j] + (hi0[j] - lo0[j]) * truth_frac[j]
        }
    });
    let unc = Uncertainty::new(theta0, Vector1::new(T::lit(d_bound))).unwrap();
    let mut smid: Smid<T, 1, 4, 32> = Smid::new(theta0, Vector1::new(T::lit(noise))).unwrap();
    for (k, s) in samples.iter().enumerate() {
        // The truth in f64; the firmware sees the state, input and reading rounded to T.
        let (p, r) = (s.phi, s.rate);
        let accel = truth[0] * p
            + truth[1] * r
            + truth[2] * p.abs() * r
            + truth[3] * r.abs() * r
            + s.u
            + s.d * d_bound
            + s.n * noise;
        let x = OutputState::new(Vector1::new(T::lit(p)), Vector1::new(T::lit(r)));
        smid.push(
            &WingRock,
            &unc,
            &Sample {
                x,
                u: Vector1::new(T::lit(s.u)),
                accel: Vector1::new(T::lit(accel)),
            },
        )
        .unwrap();
        if (k + 1) % update_every == 0 {
            let before = *smid.theta();
            let report = smid.update();
            prop_assert_ne!(
                report.status,
                SmidStatus::Inconsistent,
                "a consistent window was declared empty"
            );
            prop_assert!(smid.theta().is_subset_of(&before), "the box grew");
            let b = smid.theta();
            let lo: SVector<f64, 4> = b.lo().map(T::to_f64);
            let hi: SVector<f64, 4> = b.hi().map(T::to_f64);
            prop_assert!(
                ParamBox::new(lo, hi).unwrap().contains(&truth),
                "truth {truth:?} excluded: [{lo:?}, {hi:?}]"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(dtmpc_tests::fixed_config(256, 0x5e1d))]
    #[test]
    fn true_theta_is_never_excluded_and_the_box_never_grows_f64(truth in prop::array::uniform4(0.0..=1.0f64), noise in prop_oneof![Just(0.0), 0.0..=2.0f64], samples in prop::collection::vec(raw_sample(), 1..80), every in 1usize..6) {
        check_wing_rock::<f64>(truth, noise, &samples, every)?;
    }
    #[test]
    fn true_theta_is_never_excluded_and_the_box_never_grows_f32(truth in prop::array::uniform4(0.0..=1.0f64), noise in prop_oneof![Just(0.0), 0.0..=2.0f64], samples in prop::collection::vec(raw_sample(), 1..80), every in 1usize..6) {
        check_wing_rock::<f32>(truth, noise, &samples, every)?;
    }
    /// The box corners themselves as the truth (the case where a sloppy outward rounding
    /// loses the truth first).
    #[test]
    fn truth_on_a_box_corner_is_kept(corner in prop::array::uniform4(prop_oneof![Just(0.0), Just(1.0)]), samples in prop::collection::vec(raw_sample(), 8..64)) {
        check_wing_rock::<f32>(corner, 0.0, &samples, 1)?;
        check_wing_rock::<f64>(corner, 0.0, &samples, 1)?;
    }
}

/// Drag: the three axes' slabs all bound the one shared `C_d`. With a disturbance at its
/// bound on one axis only, that axis alone already pins `C_d`; the other axes add slabs and
/// never make the set inconsistent.
#[test]
fn drag_axes_share_the_drag_coefficient() {
    let truth = 0.15;
    let theta0 = ParamBox::new(Vector1::new(0.0), Vector1::new(0.5)).unwrap();
    let unc = Uncertainty::new(theta0, Vector3::repeat(0.5)).unwrap();
    let model = Drag3d::<f64>::with_earth_gravity();
    let mut smid: Smid<f64, 3, 1, 8> = Smid::new(theta0, Vector3::zeros()).unwrap();
    for (k, v) in [
        Vector3::new(2.0, 0.0, 0.0),
        Vector3::new(0.0, -1.5, 0.5),
        Vector3::new(1.0, 1.0, 1.0),
    ]
    .iter()
    .enumerate()
    {
        let d = Vector3::new(0.5, if k == 0 { 0.5 } else { -0.5 }, 0.0);
        let accel = Vector3::new(0.0, 0.0, -9.8) - v * (truth * v.norm()) + d;
        smid.push(
            &model,
            &unc,
            &Sample {
                x: OutputState::new(Vector3::zeros(), *v),
                u: Vector3::zeros(),
                accel,
            },
        )
        .unwrap();
    }
    let report = smid.update();
    assert!(
        matches!(report.status, SmidStatus::Updated { shrunk: true }),
        "{report:?}"
    );
    let b = smid.theta();
    assert!(b.contains(&Vector1::new(truth)));
    assert!(b.width().x < 0.5 * 0.1, "C_d box {:?}", b);
}

/// Thesis Table 6.2: the C_d box over a 20 s run (SPEC §8 scenario: true 0.15 in [0, 0.5],
/// sinusoidal disturbance reaching ±D, noise N uniform in ±N). Prints the measured
/// reductions; asserts soundness at every noise level, a strong reduction without noise,
/// and that more noise never identifies better.
#[test]
fn drag_coefficient_box_shrinks_with_an_exciting_disturbance() {
    let thesis = [100.0, 96.0, 94.4, 91.2, 82.4];
    let mut reductions = Vec::new();
    for (k, factor) in [0.0, 0.5, 1.0, 2.0, 5.0].into_iter().enumerate() {
        let (sc, cfg) = smid_drag::<f32>(factor, 20.0);
        let s = run::<f32, 3, 1, _, _>(sc, &cfg, |_| {});
        assert!(s.inside(), "tube violated at N = {factor} D: {s:?}");
        assert_eq!(s.smid_truth_excluded, 0);
        assert_eq!(s.smid_box_grew, 0);
        assert_eq!(s.smid_faults, 0);
        let red = 100.0 * s.reduction()[0];
        println!(
            "N = {factor} D: C_d in [{:.5}, {:.5}], reduction {red:.2} % (thesis {} %)",
            s.theta_lo[0], s.theta_hi[0], thesis[k]
        );
        reductions.push(red);
    }
    assert!(reductions[0] > 95.0, "{reductions:?}");
    assert!(
        reductions.windows(2).all(|w| w[0] >= w[1]),
        "more noise identified better: {reductions:?}"
    );
    assert!(reductions[4] > 0.0);
}
