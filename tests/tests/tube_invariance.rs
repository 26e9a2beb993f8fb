//! Theorem 1 in closed loop: `|s| ≤ Φ` and `|ỹ| ≤ Ω` on the fine grid (every RK4 sub-step)
//! for the whole run, both models, firmware in f32 and f64, under random true θ ∈ Θ,
//! disturbances (a share adversarial), references, bandwidth profiles, initial errors
//! inside the tube and uncertain input gains. No tolerance: the check is `≤`.

use dtmpc_tests::any_draw;
use harness::sim::closed_loop::{run, RunSummary};
use harness::sim::disturbance::{Disturbance, DisturbanceKind};
use harness::sim::scenarios::{drag3d_from_draw, wing_rock_from_draw, Draw};
use proptest::prelude::*;

fn assert_inside(s: &RunSummary) -> Result<(), TestCaseError> {
    prop_assert_eq!(s.firmware_errors, 0, "firmware error: {:?}", s.first_error);
    prop_assert_eq!(
        s.violations,
        0,
        "left the tube at t = {:?}: |s|/Φ = {}, |ỹ|/Ω = {}",
        s.first_violation_t,
        s.max_s_over_phi,
        s.max_err_over_omega
    );
    prop_assert!(
        s.max_rate_ratio <= 1.0,
        "|dỹ/dt| > Φ + λΩ: {}",
        s.max_rate_ratio
    );
    prop_assert_eq!(s.smid_truth_excluded, 0);
    prop_assert_eq!(s.smid_box_grew, 0);
    Ok(())
}

fn wing_rock<T: firmware_core::Real>(draw: &Draw) -> RunSummary {
    let (sc, mut cfg, _) = wing_rock_from_draw::<T>(draw);
    cfg.duration = 3.0;
    run::<T, 1, 4, _, _>(sc, &cfg, |_| {})
}

fn drag3d<T: firmware_core::Real>(draw: &Draw) -> RunSummary {
    let (sc, mut cfg, _) = drag3d_from_draw::<T>(draw);
    cfg.duration = 3.0;
    run::<T, 3, 1, _, _>(sc, &cfg, |_| {})
}

proptest! {
    #![proptest_config(dtmpc_tests::fixed_config(64, 0x7ab1))]
    #[test]
    fn wing_rock_stays_inside_tube_with_f32_firmware(draw in any_draw()) { assert_inside(&wing_rock::<f32>(&draw))?; }
    #[test]
    fn wing_rock_stays_inside_tube_with_f64_firmware(draw in any_draw()) { assert_inside(&wing_rock::<f64>(&draw))?; }
    #[test]
    fn drag3d_stays_inside_tube_with_f32_firmware(draw in any_draw()) { assert_inside(&drag3d::<f32>(&draw))?; }
    #[test]
    fn drag3d_stays_inside_tube_with_f64_firmware(draw in any_draw()) { assert_inside(&drag3d::<f64>(&draw))?; }
}

/// The corner of the initial tube, as a fraction of it: `1 − 10⁻⁹`, because the state is
/// built as `y = y* + ỹ0`, `ẏ = ẏ* + s0 − λỹ0` and recomputing `s` from it rounds by an ulp,
/// which would put an exact corner outside by 2e-16 at `t = 0` (the check itself has no slack).
const CORNER: f64 = 1.0 - 1e-9;

/// Adversarial cases: the initial state on a corner of the tube (`|ỹ0| = Ω0`, `|s0| = Φ0`),
/// the disturbance `D·sign(s)` or bang-bang, and in half the cases the true input gain at
/// the bound of its uncertainty (`b̃ = ±Δ_B`).
fn adversarial() -> impl Strategy<Value = Draw> {
    (
        any_draw(),
        prop::array::uniform3((prop::bool::ANY, prop::bool::ANY)),
        prop::bool::ANY,
        prop::option::of(prop::bool::ANY),
        0.0..=1.0f64,
    )
        .prop_map(|(mut d, corners, sign_of_s, gain, f)| {
            for (i, (a, b)) in corners.iter().enumerate() {
                d.initial[i] = (
                    if *a { CORNER } else { -CORNER },
                    if *b { CORNER } else { -CORNER },
                );
            }
            d.disturbance = (if sign_of_s { 6 } else { 5 }, f);
            d.input_gain = gain.map(|hi| (f, if hi { 1.0 } else { -1.0 }));
            d
        })
}

proptest! {
    #![proptest_config(dtmpc_tests::fixed_config(48, 0xadd5))]
    #[test]
    fn state_stays_inside_tube_under_adversarial_disturbance_from_a_tube_corner_wing_rock(draw in adversarial()) {
        assert_inside(&wing_rock::<f32>(&draw))?;
    }
    #[test]
    fn state_stays_inside_tube_under_adversarial_disturbance_from_a_tube_corner_drag3d(draw in adversarial()) {
        assert_inside(&drag3d::<f32>(&draw))?;
    }
}

/// The checker can fail: a plant whose true parameters lie outside the box the controller
/// was given (here `a1` far beyond Θ, with the adversarial disturbance) leaves the tube,
/// and the fine-grid monitor reports it.
#[test]
fn monitor_reports_violations_when_the_plant_leaves_the_model() {
    let mut draw = Draw::from_rng(&mut harness::sim::scenarios::run_rng(5, 0));
    draw.disturbance = (6, 0.0);
    draw.input_gain = None;
    let (mut sc, mut cfg, _) = wing_rock_from_draw::<f64>(&draw);
    cfg.duration = 3.0;
    sc.plant.coefficients[0] = -60.0; // Θ has a1 ∈ [−35.2, −30.2]
    sc.true_theta[0] = -60.0;
    sc.disturbance = Disturbance::new(
        DisturbanceKind::SignOfS,
        sc.uncertainty.disturbance,
        cfg.duration,
        0,
    );
    let s = run::<f64, 1, 4, _, _>(sc, &cfg, |_| {});
    assert!(
        s.violations > 0,
        "a plant outside its model stayed in the tube: {s:?}"
    );
}

/// The same with an input gain below its bound: `b̃ = −2Δ_B` breaks the tube that
/// `b̃ = −Δ_B` keeps (the corrected `(I − Δ_B)⁻¹` gain is tight, not loose by accident).
#[test]
fn input_gain_beyond_its_bound_breaks_the_tube_and_at_its_bound_does_not() {
    let mut draw = Draw::from_rng(&mut harness::sim::scenarios::run_rng(9, 0));
    draw.disturbance = (6, 0.0);
    draw.input_gain = Some((1.0, -1.0)); // Δ_B = 0.3, b̃ = −0.3
    draw.initial = [(CORNER, CORNER); 3];
    let at_bound = {
        let (sc, mut cfg, _) = wing_rock_from_draw::<f64>(&draw);
        cfg.duration = 3.0;
        run::<f64, 1, 4, _, _>(sc, &cfg, |_| {})
    };
    assert_eq!(at_bound.violations, 0, "{at_bound:?}");
    let beyond = {
        let (mut sc, mut cfg, _) = wing_rock_from_draw::<f64>(&draw);
        cfg.duration = 3.0;
        sc.plant.input_gain = 1.0 - 0.9; // b̃ = −0.9, far outside Δ_B = 0.3
        run::<f64, 1, 4, _, _>(sc, &cfg, |_| {})
    };
    assert!(beyond.violations > 0, "{beyond:?}");
}
