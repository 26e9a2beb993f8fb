//! Bring your own system (issue 15, `docs/your-own-system.md`): a pendulum
//! `θ̈ = −a1 sin θ − a2 θ̇ + 2u + d`, `a1 ∈ [8, 12]`, `a2 ∈ [0.1, 0.5]`, written against the
//! public API only, flown closed loop with SMID in `f32` and `f64`: the tube holds on the
//! fine grid and the identified box keeps the truth and shrinks.

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, OutputState, ParamBox, Uncertainty};
use firmware_core::nalgebra::{SMatrix, SVector, Vector1, Vector2};
use firmware_core::tube::BandwidthLimits;
use firmware_core::{LibmMath, Real};
use harness::closed_loop::{run, LoopConfig, Scenario};
use harness::disturbance::{Disturbance, DisturbanceKind};
use harness::plant::Plant;
use harness::sensor::{AccelSensor, NoiseMode};
use host_planner::trajectory::{AlphaProfile, MinJerkMove, MinJerkSteps};

/// The controller's model: `F0 = 0`, `φ(x) = (−sin θ, −θ̇)`, `B̂ = 2`.
struct Pendulum;

impl<T: Real> Model<T, 1, 2> for Pendulum {
    fn known_part(&self, _: &OutputState<T, 1>) -> SVector<T, 1> {
        SVector::zeros()
    }
    fn regressor(&self, x: &OutputState<T, 1>) -> SMatrix<T, 1, 2> {
        // The guide's rule: transcendental functions through `LibmMath` (same bits on the
        // host and the microcontroller).
        SMatrix::<T, 1, 2>::new(-x.y.x.sin_libm(), -x.ydot.x)
    }
    fn regressor_magnitude_bound(
        &self,
        y: &SVector<T, 1>,
        ydot: &SVector<T, 1>,
    ) -> SMatrix<T, 1, 2> {
        // |sin θ| ≤ min(1, |θ|).
        SMatrix::<T, 1, 2>::new(y.x.min(T::one()), ydot.x)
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
        // d/dt(−sin θ) = −cos θ · θ̇, d/dt(−θ̇) = −θ̈.
        SMatrix::<T, 1, 2>::new(ydot.x, yddot.x)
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
}

/// The true plant (host side, `f64`).
struct PendulumPlant {
    a: [f64; 2],
}

impl Plant<1> for PendulumPlant {
    fn accel(
        &self,
        x: &OutputState<f64, 1>,
        u: &SVector<f64, 1>,
        d: &SVector<f64, 1>,
    ) -> SVector<f64, 1> {
        Vector1::new(-self.a[0] * x.y.x.sin_libm() - self.a[1] * x.ydot.x + 2.0 * u.x + d.x)
    }
}

fn swings() -> MinJerkSteps<1> {
    let swing = |t0: f64, t1: f64, from: f64, to: f64| MinJerkMove {
        t0,
        t1,
        from: Vector1::new(from),
        to: Vector1::new(to),
    };
    MinJerkSteps::new(
        Vector1::new(0.0),
        vec![
            swing(1.0, 3.0, 0.0, 0.8),
            swing(4.0, 7.0, 0.8, -0.8),
            swing(8.0, 9.5, -0.8, 0.0),
        ],
    )
    .unwrap()
}

fn scenario() -> (Scenario<1, 2, Pendulum, PendulumPlant>, LoopConfig) {
    let truth = [10.7, 0.22];
    let theta = ParamBox::new(Vector2::new(8.0, 0.1), Vector2::new(12.0, 0.5)).unwrap();
    let d = 0.5;
    let cfg = LoopConfig {
        control_dt: 1e-3,
        substeps: 4,
        duration: 10.0,
        smid_sample_every: 10,
        smid_update_every: 4,
        smid_budget: usize::from(firmware_core::presets::SMID_BUDGET),
        adapt_controller: true,
        log_every: 0,
    };
    let reference = swings();
    let sc = Scenario {
        model: Pendulum,
        plant: PendulumPlant { a: truth },
        true_theta: Vector2::from(truth),
        uncertainty: Uncertainty::new(theta, Vector1::new(d)).unwrap(),
        gains: SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap(),
        reference: Box::new(reference),
        alpha: Box::new(AlphaProfile::constant(Vector1::new(6.0))),
        alpha_limits: BandwidthLimits::new(2.0, 10.0, 5.0).unwrap(),
        disturbance: Disturbance::new(
            DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
            Vector1::new(d),
            cfg.duration,
            1,
        ),
        sensor: AccelSensor::new(Vector1::new(0.05), NoiseMode::Uniform, 2),
        x0: OutputState::new(Vector1::new(0.0), Vector1::new(0.0)),
        tube0: (Vector1::new(0.3), Vector1::new(0.0)),
    };
    (sc, cfg)
}

fn fly<T: Real>() -> harness::closed_loop::RunSummary {
    let (sc, cfg) = scenario();
    let s = run::<T, 1, 2, _, _>(sc, &cfg, |_| {});
    eprintln!("{s:?}");
    s
}

#[test]
fn a_user_pendulum_keeps_its_tube_and_identifies_its_box_in_f32_and_f64() {
    for s in [fly::<f32>(), fly::<f64>()] {
        assert_eq!(s.firmware_errors, 0, "{:?}", s.first_error);
        assert!(s.fine_points >= 40_000);
        assert_eq!(s.violations, 0, "first at {:?}", s.first_violation_t);
        assert!(s.max_s_over_phi <= 1.0 && s.max_err_over_omega <= 1.0);
        assert!(s.smid_updates > 100);
        assert_eq!(
            (s.smid_truth_excluded, s.smid_box_grew, s.smid_faults),
            (0, 0, 0)
        );
        assert!(s.inside());
        // The swings excite sin θ: the a1 width more than halves (fractions of the prior).
        let reduction = s.reduction();
        assert!(reduction[0] > 0.5, "{reduction:?}");
    }
}

/// Step 5 of the guide: the model-generic bandwidth planner (thesis Problem 7) plans `α(t)`
/// for the pendulum along its swings with `Ω ≤ 0.15 rad` (a constant `α` needs more than 6 for
/// that, the sound tube at `α = 10` reaches 0.11 rad), certifies the tube on the 1 kHz
/// grid, and the closed loop flown with that `α(t)` (and without SMID, so with the prior
/// box the plan assumed) stays inside it.
#[test]
fn a_user_pendulum_gets_a_certified_bandwidth_plan_and_flies_inside_its_tube() {
    use host_planner::plan::PlanStatus;
    use host_planner::problems::bandwidth::{BandwidthProblem, BandwidthSpec};
    use host_planner::scp::ScpSettings;
    let spec = BandwidthSpec {
        theta_lo: [8.0, 0.1],
        theta_hi: [12.0, 0.5],
        disturbance_bound: 0.5,
        eta: 0.1,
        lambda: 2.0,
        alpha_lo: 2.0,
        alpha_hi: 10.0,
        alpha_rate_max: 5.0,
        alpha0: 2.0,
        phi0: 0.3,
        omega0: 0.0,
        omega_max: 0.15,
        t_final: 10.0,
        dt: 0.05,
        certify_dt: 1e-3,
        weight_alpha: 0.1,
    };
    let problem = BandwidthProblem::with_model(Pendulum, &spec, swings()).unwrap();
    let plan = problem.solve(&ScpSettings::default());
    eprintln!(
        "{:?}, {} SCP iterations, {:.1} ms, cost {:.4}, max Omega {:.4}",
        plan.status,
        plan.scp_iterations,
        plan.solve_ms,
        plan.cost,
        plan.max_omega()
    );
    assert_eq!(plan.status, PlanStatus::Solved);
    assert!(plan.certificate.certified, "{:?}", plan.certificate);
    assert!(plan.max_omega() <= spec.omega_max);
    // The bandwidth is used where the swings need it: a constant α_lo would not meet Ω_max.
    let at_lo = problem
        .certified_tube(&vec![spec.alpha_lo; plan.t.len()])
        .unwrap();
    assert!(at_lo.omega_max.iter().any(|o| o.x > spec.omega_max));
    let (mut sc, mut cfg) = scenario();
    // The closed loop gets the values the plan used, from the spec and the plan.
    sc.uncertainty = spec.uncertainty().unwrap();
    sc.gains = spec.gains().unwrap();
    sc.tube0 = spec.tube0();
    sc.alpha_limits = spec.limits().unwrap();
    sc.alpha = Box::new(plan.bandwidth_profile::<1>().unwrap());
    cfg.smid_sample_every = 0;
    cfg.adapt_controller = false;
    let s = run::<f32, 1, 2, _, _>(sc, &cfg, |_| {});
    assert_eq!(s.violations, 0, "first at {:?}", s.first_violation_t);
    assert_eq!(s.firmware_errors, 0, "{:?}", s.first_error);
}
