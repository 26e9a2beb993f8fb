//! The tube under a held command (SPEC §3, sampled data; issue 13): the exponential step
//! plus the held-command excess stays sound for aggressive plans. The reproduction of the
//! issue: wing rock at 1 kHz, `y* = A sin(ω t)` with its jerk `J = Aω³` set so that
//! `J·h/η` runs from 0.1 to 40, `a1..a4` at corners of Θ, `d = D·sign(s)` re-evaluated at
//! every RK4 sub-step, `α = 4`, the state started on the tube's corner. Before the excess,
//! `J·h ≳ 2η` left the tube within a millisecond.

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::OutputState;
use firmware_core::models::WingRock;
use harness::sim::closed_loop::{run, LoopConfig, RunSummary, Scenario};
use harness::sim::disturbance::{Disturbance, DisturbanceKind};
use harness::sim::plant::WingRockPlant;
use harness::sim::scenarios::{limits, wing_rock_uncertainty, WING_ROCK_LAMBDA};
use harness::sim::sensor::{AccelSensor, NoiseMode};
use host_planner::trajectory::{AlphaProfile, SumOfSines, Trajectory};
use nalgebra::{Vector1, Vector4};

const H: f64 = 1e-3;
const ETA: f64 = 0.099_483_767_363_676_78; // 5.7°/s² in rad/s²
const AMPLITUDE: f64 = 0.017_453_292_519_943_295; // 1°

/// The state on the tube's corner (a hair inside: rebuilding `s` from the state rounds).
const CORNER: f64 = 1.0 - 1e-9;

fn fly(jh_over_eta: f64, corner: [bool; 4], sign: f64) -> RunSummary {
    let jerk = jh_over_eta * ETA / H;
    let omega = (jerk / AMPLITUDE).cbrt();
    let unc = wing_rock_uncertainty();
    let truth = Vector4::from_fn(|j, _| {
        if corner[j] {
            unc.theta.hi()[j]
        } else {
            unc.theta.lo()[j]
        }
    });
    let reference = SumOfSines {
        offset: Vector1::new(0.0),
        components: vec![(Vector1::new(AMPLITUDE), omega, Vector1::new(0.0))],
    };
    let r0 = reference.sample(0.0);
    // Exact in f32, so the f32 tube starts where the f64 state is.
    let (phi0, omega0) = (0.25, 0.0625);
    let (e0, s0) = (sign * omega0 * CORNER, sign * phi0 * CORNER);
    let lambda = WING_ROCK_LAMBDA;
    let x0 = OutputState::new(
        Vector1::new(r0.y.x + e0),
        Vector1::new(r0.ydot.x + s0 - lambda * e0),
    );
    let sc = Scenario {
        model: WingRock,
        plant: WingRockPlant {
            coefficients: [truth[0], truth[1], truth[2], truth[3]],
            input_gain: 1.0,
        },
        true_theta: truth,
        uncertainty: unc,
        gains: SlidingGains::new(Vector1::new(lambda), Vector1::new(ETA)).unwrap(),
        reference: Box::new(reference),
        alpha: Box::new(AlphaProfile::constant(Vector1::new(4.0))),
        alpha_limits: limits((4.0, 10.0, 5.0)),
        disturbance: Disturbance::new(DisturbanceKind::SignOfS, Vector1::new(1.0), 1.0, 0),
        sensor: AccelSensor::new(Vector1::new(0.0), NoiseMode::Uniform, 0),
        x0,
        tube0: (Vector1::new(phi0), Vector1::new(omega0)),
    };
    let cfg = LoopConfig {
        control_dt: H,
        substeps: 8,
        duration: 0.5,
        smid_sample_every: 0,
        smid_update_every: 1,
        smid_budget: 1,
        adapt_controller: false,
        log_every: 0,
    };
    run::<f32, 1, 4, _, _>(sc, &cfg, |_| {})
}

#[test]
fn aggressive_plans_grow_the_tube_instead_of_leaving_it() {
    let corners = [
        [false, false, false, false],
        [true, true, true, true],
        [true, false, true, false],
        [false, true, false, true],
    ];
    for ratio in [0.1, 0.5, 1.0, 2.0, 2.7, 5.0, 10.0, 20.0, 40.0] {
        for corner in corners {
            for sign in [1.0, -1.0] {
                let s = fly(ratio, corner, sign);
                assert_eq!(s.firmware_errors, 0, "{ratio}: {:?}", s.first_error);
                assert_eq!(
                    s.violations, 0,
                    "J·h/η = {ratio}, corner {corner:?}, side {sign}: left the tube at t = {:?} (|s|/Φ {}, |ỹ|/Ω {})",
                    s.first_violation_t, s.max_s_over_phi, s.max_err_over_omega
                );
                assert!(s.max_rate_ratio <= 1.0);
                // Gentle references need no excess: the margin η absorbs the drift, and the
                // tube is the planner's. Aggressive ones do: that is what keeps them inside.
                if ratio <= 0.1 {
                    assert_eq!(s.held_excess_periods, 0, "J·h/η = {ratio}");
                }
                if ratio >= 2.0 {
                    assert!(
                        s.held_excess_periods > 0,
                        "J·h/η = {ratio}: no excess was needed?"
                    );
                }
            }
        }
    }
}
