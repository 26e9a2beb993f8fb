//! A user model planned by the trajectory-and-tube planner (issue 15, part 2): a free flyer
//! in zero gravity, `r̈ = −κ(r − c) − diag(θ) ṙ + u + d`, a known spring toward `c` (a
//! position-dependent known part) and linear drag with a coefficient of its own per axis,
//! `θ ∈ [0.2, 0.4]³` (three parameters). Its `TrajectoryModel` is one method, the drift's
//! variation over a tube; everything else is the trait's defaults (central differences).
//! It is planned through `collision-dtmpc`'s obstacle field, certified, and flown by the f32
//! firmware against true plants at corners of the box with an adversarial disturbance.

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, OutputState, ParamBox, Uncertainty};
use firmware_core::nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use firmware_core::tube::BandwidthLimits;
use firmware_core::Real;
use harness::sim::closed_loop::{run, Scenario as Flight};
use harness::sim::disturbance::{Disturbance, DisturbanceKind};
use harness::sim::plant::Plant;
use harness::sim::scenarios::drag_timing;
use harness::sim::sensor::{AccelSensor, NoiseMode};
use host_planner::problems::collision::CollisionProblem;
use host_planner::problems::trajectory_model::TrajectoryModel;
use host_planner::scenario::Scenario;
use host_planner::scp::ScpSettings;
use host_planner::trajectory::Trajectory;
use std::path::Path;

/// The spring constant `κ` (1/s²) and its centre.
const KAPPA: f64 = 0.05;
const CENTRE: [f64; 3] = [0.0, 12.5, 1.0];
const THETA_LO: f64 = 0.2;
const THETA_HI: f64 = 0.4;

#[derive(Clone, Copy, Debug)]
struct FreeFlyer;

impl<T: Real> Model<T, 3, 3> for FreeFlyer {
    fn known_part(&self, x: &OutputState<T, 3>) -> SVector<T, 3> {
        (x.y - Vector3::from(CENTRE).map(T::lit)) * T::lit(-KAPPA)
    }
    fn regressor(&self, x: &OutputState<T, 3>) -> SMatrix<T, 3, 3> {
        SMatrix::from_diagonal(&(-x.ydot))
    }
    fn regressor_magnitude_bound(&self, _: &SVector<T, 3>, v: &SVector<T, 3>) -> SMatrix<T, 3, 3> {
        SMatrix::from_diagonal(v)
    }
    fn known_part_magnitude_bound(&self, y: &SVector<T, 3>, _: &SVector<T, 3>) -> SVector<T, 3> {
        (y + Vector3::from(CENTRE).map(|c| T::lit(c.abs()))) * T::lit(KAPPA)
    }
    fn regressor_rate_bound(
        &self,
        _: &SVector<T, 3>,
        _: &SVector<T, 3>,
        a: &SVector<T, 3>,
    ) -> SMatrix<T, 3, 3> {
        SMatrix::from_diagonal(a)
    }
    fn known_part_rate_bound(
        &self,
        _: &SVector<T, 3>,
        v: &SVector<T, 3>,
        _: &SVector<T, 3>,
    ) -> SVector<T, 3> {
        v * T::lit(KAPPA)
    }
    fn input_matrix(&self, _: &OutputState<T, 3>) -> SMatrix<T, 3, 3> {
        SMatrix::identity()
    }
    fn solve_input(&self, _: &OutputState<T, 3>, v: &SVector<T, 3>) -> Option<SVector<T, 3>> {
        Some(*v)
    }
    fn input_inverse_bound(
        &self,
        _: &SVector<T, 3>,
        _: &SVector<T, 3>,
    ) -> Option<SMatrix<T, 3, 3>> {
        Some(SMatrix::identity())
    }
}

impl TrajectoryModel<3, 3> for FreeFlyer {
    /// `F̂_i = −κ(r_i − c_i) − θ̂_i v_i` varies by at most `κ Ω_i + |θ̂_i| e_i` over the tube,
    /// and `Δ_F,i = θ̃_i |v_i|` by at most `θ̃_i e_i`.
    fn drift_variation(
        &self,
        theta: &ParamBox<f64, 3>,
        _reference: (&Vector3<f64>, &Vector3<f64>),
        _m: &Vector3<f64>,
        omega: &Vector3<f64>,
        velocity_error: &Vector3<f64>,
    ) -> Vector3<f64> {
        let (hat, tilde) = (theta.estimate(), theta.half_width());
        Vector3::from_fn(|i, _| KAPPA * omega[i] + (hat[i].abs() + tilde[i]) * velocity_error[i])
    }
}

/// The true plant, written out on its own.
struct FreeFlyerPlant {
    theta: [f64; 3],
}

impl Plant<3> for FreeFlyerPlant {
    fn accel(&self, x: &OutputState<f64, 3>, u: &Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            -KAPPA * (x.y[i] - CENTRE[i]) - self.theta[i] * x.ydot[i] + u[i] + d[i]
        })
    }
}

fn theta_box() -> ParamBox<f64, 3> {
    ParamBox::new(Vector3::repeat(THETA_LO), Vector3::repeat(THETA_HI)).unwrap()
}

fn scenario() -> host_planner::scenario::CollisionScenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-dtmpc.toml");
    Scenario::load(&path).unwrap().into_collision().unwrap()
}

#[test]
fn a_user_model_is_planned_through_the_obstacles_and_flown_inside_its_tube() {
    let sc = scenario();
    let mut problem = CollisionProblem::with_model(FreeFlyer, theta_box(), &sc).unwrap();
    let (plan, it) = problem.solve(&ScpSettings::default());
    println!(
        "free flyer: {:?}, {} SCP iterations, {:.0} ms, cost {:.3}, margins {:?}",
        plan.status, plan.scp_iterations, plan.solve_ms, plan.cost, plan.certificate.margins
    );
    assert!(plan.status.is_usable(), "{:?}", plan.status);
    assert!(plan.certificate.certified, "{:?}", plan.certificate);
    let hat = theta_box().estimate();
    assert_eq!(plan.model.theta_hat, hat.as_slice());
    let it = it.unwrap();
    // The plan's feedforward is the model's command: u* = ÿ* − F̂(x*).
    for k in 0..it.r.len() {
        let x = OutputState::new(it.r[k], it.v[k]);
        let f_hat = <FreeFlyer as Model<f64, 3, 3>>::known_part(&FreeFlyer, &x)
            + <FreeFlyer as Model<f64, 3, 3>>::regressor(&FreeFlyer, &x) * hat;
        let u = it.a[k] - f_hat;
        for i in 0..3 {
            assert!((plan.outputs[i].u[k] - u[i]).abs() <= 1e-9 * (1.0 + u[i].abs()));
        }
    }
    let reference = problem.spline(&it).unwrap();
    let alpha = plan.bandwidth_profile::<3>().unwrap();
    let duration = *plan.t.last().unwrap();
    let mut cfg = drag_timing(duration);
    cfg.control_dt = sc.certify_dt;
    let mut worst: f64 = 0.0;
    for (n, corner) in [0u32, 3, 5, 6, 7].into_iter().enumerate() {
        let truth: [f64; 3] = std::array::from_fn(|j| {
            if corner & (1 << j) != 0 {
                THETA_HI
            } else {
                THETA_LO
            }
        });
        let kind = if n % 2 == 0 {
            DisturbanceKind::SignOfS
        } else {
            DisturbanceKind::BangBang { mean_switch_s: 0.3 }
        };
        let r0 = reference.sample(0.0);
        // Start on the tube's edge: |ỹ| = Ω0/2, s = ±0.9 Φ0.
        let e0 = Vector3::from_column_slice(&sc.omega0) * 0.5;
        let s0 = Vector3::from_column_slice(&sc.phi0) * if n % 2 == 0 { 0.9 } else { -0.9 };
        let flight = Flight {
            model: FreeFlyer,
            plant: FreeFlyerPlant { theta: truth },
            true_theta: Vector3::from(truth),
            uncertainty: *problem.uncertainty(),
            gains: *problem.gains(),
            reference: Box::new(reference.clone()),
            alpha: Box::new(alpha.clone()),
            alpha_limits: problem.limits().unwrap(),
            disturbance: Disturbance::new(
                kind,
                Vector3::repeat(sc.disturbance_bound),
                duration,
                n as u64,
            ),
            sensor: AccelSensor::new(Vector3::zeros(), NoiseMode::Uniform, n as u64),
            x0: OutputState::new(r0.y + e0, r0.ydot + s0 - e0 * sc.lambda),
            tube0: problem.tube0(),
        };
        let mut u_max: f64 = 0.0;
        cfg.log_every = 1;
        let s = run::<f32, 3, 3, _, _>(flight, &cfg, |row| u_max = u_max.max(row.u.norm()));
        println!("truth {truth:?} {kind:?}: {s:?}, largest ‖u‖ {u_max:.3}");
        assert!(s.inside(), "truth {truth:?} {kind:?}: {s:?}");
        assert!(
            u_max <= sc.u_max,
            "the command {u_max} exceeded the limit the plan certified, {}",
            sc.u_max
        );
        assert!(s.smid_truth_excluded == 0, "{s:?}");
        worst = worst.max(s.max_err_over_omega);
    }
    println!("largest |ỹ|/Ω over the flights: {worst:.3}");
}

/// The planner refuses what its rows cannot state: a model whose input gain is not the
/// identity.
#[test]
fn a_model_with_a_non_unit_input_gain_is_refused() {
    #[derive(Clone, Copy, Debug)]
    struct Doubled;
    impl Model<f64, 3, 3> for Doubled {
        fn known_part(&self, x: &OutputState<f64, 3>) -> Vector3<f64> {
            FreeFlyer.known_part(x)
        }
        fn regressor(&self, x: &OutputState<f64, 3>) -> Matrix3<f64> {
            FreeFlyer.regressor(x)
        }
        fn regressor_magnitude_bound(&self, y: &Vector3<f64>, v: &Vector3<f64>) -> Matrix3<f64> {
            FreeFlyer.regressor_magnitude_bound(y, v)
        }
        fn known_part_magnitude_bound(&self, y: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
            FreeFlyer.known_part_magnitude_bound(y, v)
        }
        fn regressor_rate_bound(
            &self,
            y: &Vector3<f64>,
            v: &Vector3<f64>,
            a: &Vector3<f64>,
        ) -> Matrix3<f64> {
            FreeFlyer.regressor_rate_bound(y, v, a)
        }
        fn known_part_rate_bound(
            &self,
            y: &Vector3<f64>,
            v: &Vector3<f64>,
            a: &Vector3<f64>,
        ) -> Vector3<f64> {
            FreeFlyer.known_part_rate_bound(y, v, a)
        }
        fn input_matrix(&self, _: &OutputState<f64, 3>) -> Matrix3<f64> {
            Matrix3::identity() * 2.0
        }
        fn solve_input(&self, _: &OutputState<f64, 3>, v: &Vector3<f64>) -> Option<Vector3<f64>> {
            Some(v / 2.0)
        }
    }
    impl TrajectoryModel<3, 3> for Doubled {
        fn drift_variation(
            &self,
            theta: &ParamBox<f64, 3>,
            reference: (&Vector3<f64>, &Vector3<f64>),
            m: &Vector3<f64>,
            omega: &Vector3<f64>,
            e: &Vector3<f64>,
        ) -> Vector3<f64> {
            FreeFlyer.drift_variation(theta, reference, m, omega, e)
        }
    }
    let err = CollisionProblem::with_model(Doubled, theta_box(), &scenario()).unwrap_err();
    assert!(
        matches!(&err, host_planner::Error::UnsupportedModel(why) if why.contains("unit nominal input gain")),
        "{err}"
    );
    // Constant uncertainty needs the model's bound over the speed box, which it lacks.
    let mut sc = scenario();
    sc.uncertainty = host_planner::scenario::UncertaintyKind::Constant;
    let err = CollisionProblem::with_model(FreeFlyer, theta_box(), &sc).unwrap_err();
    assert!(
        matches!(&err, host_planner::Error::UnsupportedModel(why) if why.contains("speed box")),
        "{err}"
    );
}

/// ADTMPC for the user model, host in the loop (thesis Algorithm 3 with Problem 9): the
/// free flyer flies `adtmpc-min-time`'s obstacles on a `ModelKind::User` node from a wide
/// prior `θ ∈ [0.05, 0.6]³`; the node's SMID shrinks the box, the host re-plans the
/// remaining minimum-time trajectory with it (`CollisionMission::with_model`), and the tube,
/// the obstacles and the truth hold throughout.
#[test]
fn the_user_model_flies_adtmpc_minimum_time_host_in_the_loop() {
    use firmware_core::node::{Node, NodeConfig};
    use firmware_core::presets::outward_box;
    use firmware_core::protocol::ModelKind;
    use harness::hil::missions::{fly_mission, CollisionMission, HilOptions, NodeSite};
    use harness::hil::Clock;
    const ID: u16 = 0x3303;
    const PRIOR: ([f64; 3], [f64; 3]) = ([0.05; 3], [0.6; 3]);
    const TRUTH: [f64; 3] = [0.45, 0.3, 0.2];
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/adtmpc-min-time.toml");
    let sc = Scenario::load(&path).unwrap().into_collision().unwrap();
    let prior = ParamBox::new(Vector3::from(PRIOR.0), Vector3::from(PRIOR.1)).unwrap();
    let mut mission = CollisionMission::with_model(
        (ModelKind::User, ID),
        FreeFlyer,
        prior,
        &sc,
        ScpSettings::default(),
    )
    .unwrap();
    let opts = HilOptions {
        noise_over_d: 0.1,
        seed: 4,
        faults: Default::default(),
        record_trace: false,
        clock: Clock::LockStep,
    };
    let noise = opts.noise_over_d * sc.disturbance_bound;
    let v = |x: f64| Vector3::<f32>::repeat(x as f32);
    let config = || -> Result<NodeConfig<f32, 3, 3>, firmware_core::InputError> {
        Ok(NodeConfig {
            kind: ModelKind::User,
            model_id: ID,
            gains: SlidingGains::new(v(sc.lambda), v(sc.eta))?,
            prior: Uncertainty::new(outward_box(PRIOR.0, PRIOR.1)?, v(sc.disturbance_bound))?,
            noise_bound: v(noise),
            limits: BandwidthLimits::new(
                sc.alpha_lo as f32,
                sc.alpha_hi as f32,
                sc.alpha_rate_max as f32,
            )?,
            control_period_us: 2000,
            smid_sample_every: 5,
            smid_update_every: 4,
            smid_budget: firmware_core::presets::SMID_BUDGET,
            report_fraction: 0.3,
            telemetry_every: 25,
            link_timeout_us: 2_000_000,
            y_max: v(1e3),
            ydot_max: v(50.0),
            accel_max: v(500.0),
        })
    };
    let s = fly_mission(
        &mut mission,
        NodeSite::InProcess,
        || Ok(Node::new(config()?, FreeFlyer)?),
        &FreeFlyerPlant { theta: TRUTH },
        (sc.disturbance_bound, sc.t_final + 5.0, noise),
        &TRUTH,
        sc.certify_dt,
        &opts,
        |l| eprintln!("{l}"),
    )
    .unwrap();
    let arrivals: Vec<f64> = mission.flown_plans().iter().map(|p| p.arrival()).collect();
    eprintln!(
        "{} re-plans, arrivals {arrivals:.2?}, box [{:.3?}, {:.3?}], reduction {:.1?} %, \
         violations {}, collisions {}",
        s.replans,
        s.final_theta_lo,
        s.final_theta_hi,
        s.reduction_percent,
        s.violations,
        s.collisions
    );
    assert_eq!(s.violations, 0);
    assert_eq!(s.collisions, 0);
    assert!(s.truth_always_inside);
    assert_eq!(s.missing_commands, 0);
    assert!(s.replans >= 1, "{:?}", s.plans);
    assert_eq!(arrivals.len(), s.replans + 1);
    // A smaller box, a shorter remaining horizon: every re-plan arrives no later.
    for w in arrivals.windows(2) {
        assert!(w[1] <= w[0] + 1e-9, "{arrivals:?}");
    }
    assert!(s.reduction_percent[0] > 30.0, "{:?}", s.reduction_percent);
}

/// Receding horizon (thesis Fig. 4-3) for the user model: obstacles revealed within the
/// sensing range of `collision-receding`, each re-plan continuing the last from its switch
/// knot; every segment is certified and the last reaches the goal.
#[test]
fn the_user_model_re_plans_as_obstacles_are_sensed() {
    use host_planner::problems::collision::receding_horizon;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-receding.toml");
    let sc = Scenario::load(&path).unwrap().into_collision().unwrap();
    let segments = receding_horizon(
        &CollisionProblem::with_model(FreeFlyer, theta_box(), &sc).unwrap(),
        &sc,
        &ScpSettings::default(),
    )
    .unwrap();
    for s in &segments {
        println!(
            "from {:.2} s knowing {:?}: {:?}, certified {}, switch at knot {}",
            s.t_start, s.known, s.plan.status, s.plan.certificate.certified, s.switch_knot
        );
        assert!(s.plan.status.is_usable() && s.plan.certificate.certified);
    }
    assert!(segments.len() >= 2, "no obstacle was ever sensed");
    let last = segments.last().unwrap();
    let goal = last.iterate.as_ref().unwrap().r.last().copied().unwrap();
    assert!((goal - Vector3::from_column_slice(&sc.rf)).norm() < 1e-6);
    // Each segment starts where the previous one switched.
    for w in segments.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let at = a.iterate.as_ref().unwrap().r[a.switch_knot];
        assert!((b.iterate.as_ref().unwrap().r[0] - at).norm() < 1e-9);
    }
}
