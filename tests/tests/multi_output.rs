//! A user model with two outputs, end to end (issue 15): two pendulum channels
//! `ÿ_i = −a_i sin y_i − c ẏ_i + u_i + d_i` (`θ = (a1, a2, c)`, the damping shared, so the
//! channels are coupled through the identification), planned by the multi-output bandwidth
//! planner and flown ADTMPC host in the loop on a `ModelKind::User` node through frames
//! only.

use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, OutputState, Uncertainty};
use firmware_core::nalgebra::{SMatrix, SVector, Vector2};
use firmware_core::node::{Node, NodeConfig};
use firmware_core::presets::outward_box;
use firmware_core::protocol::ModelKind;
use firmware_core::tube::BandwidthLimits;
use firmware_core::{InputError, LibmMath, Real};
use harness::hil::missions::{fly_mission, BandwidthMission, HilOptions, NodeSite};
use harness::hil::Clock;
use harness::sim::plant::Plant;
use host_planner::problems::bandwidth::{BandwidthProblem, BandwidthSpec};
use host_planner::scp::ScpSettings;
use host_planner::trajectory::{MinJerkMove, MinJerkSteps};

#[derive(Clone, Copy)]
struct TwoPendulums;

impl<T: Real> Model<T, 2, 3> for TwoPendulums {
    fn known_part(&self, _: &OutputState<T, 2>) -> SVector<T, 2> {
        SVector::zeros()
    }
    fn regressor(&self, x: &OutputState<T, 2>) -> SMatrix<T, 2, 3> {
        let z = T::zero();
        SMatrix::<T, 2, 3>::new(
            -x.y.x.sin_libm(),
            z,
            -x.ydot.x,
            z,
            -x.y.y.sin_libm(),
            -x.ydot.y,
        )
    }
    fn regressor_magnitude_bound(&self, y: &SVector<T, 2>, v: &SVector<T, 2>) -> SMatrix<T, 2, 3> {
        let (z, one) = (T::zero(), T::one());
        SMatrix::<T, 2, 3>::new(y.x.min(one), z, v.x, z, y.y.min(one), v.y)
    }
    fn known_part_magnitude_bound(&self, _: &SVector<T, 2>, _: &SVector<T, 2>) -> SVector<T, 2> {
        SVector::zeros()
    }
    fn regressor_rate_bound(
        &self,
        _: &SVector<T, 2>,
        v: &SVector<T, 2>,
        a: &SVector<T, 2>,
    ) -> SMatrix<T, 2, 3> {
        let z = T::zero();
        SMatrix::<T, 2, 3>::new(v.x, z, a.x, z, v.y, a.y)
    }
    fn known_part_rate_bound(
        &self,
        _: &SVector<T, 2>,
        _: &SVector<T, 2>,
        _: &SVector<T, 2>,
    ) -> SVector<T, 2> {
        SVector::zeros()
    }
    fn input_matrix(&self, _: &OutputState<T, 2>) -> SMatrix<T, 2, 2> {
        SMatrix::identity()
    }
    fn solve_input(&self, _: &OutputState<T, 2>, v: &SVector<T, 2>) -> Option<SVector<T, 2>> {
        Some(*v)
    }
    fn input_inverse_bound(
        &self,
        _: &SVector<T, 2>,
        _: &SVector<T, 2>,
    ) -> Option<SMatrix<T, 2, 2>> {
        Some(SMatrix::identity())
    }
}

/// The true plant, written apart from the model.
struct Truth([f64; 3]);

impl Plant<2> for Truth {
    fn accel(
        &self,
        x: &OutputState<f64, 2>,
        u: &SVector<f64, 2>,
        d: &SVector<f64, 2>,
    ) -> SVector<f64, 2> {
        let [a1, a2, c] = self.0;
        Vector2::new(
            -a1 * x.y.x.sin_libm() - c * x.ydot.x + u.x + d.x,
            -a2 * x.y.y.sin_libm() - c * x.ydot.y + u.y + d.y,
        )
    }
}

const TRUTH: [f64; 3] = [10.4, 5.6, 0.3];
const LO: [f64; 3] = [8.0, 4.0, 0.1];
const HI: [f64; 3] = [12.0, 7.0, 0.5];
const D: f64 = 0.4;
const MODEL_ID: u16 = 0x2202;

fn spec() -> BandwidthSpec<3, 2> {
    BandwidthSpec {
        theta_lo: LO,
        theta_hi: HI,
        disturbance_bound: [D; 2],
        eta: [0.1; 2],
        lambda: [2.0; 2],
        alpha_lo: 2.0,
        alpha_hi: 10.0,
        alpha_rate_max: 5.0,
        alpha0: [2.0; 2],
        phi0: [0.3; 2],
        omega0: [0.0; 2],
        omega_max: [0.15, 0.12],
        t_final: 10.0,
        dt: 0.05,
        certify_dt: 1e-3,
        weight_alpha: 0.1,
        u_max: None,
        input_gain_bound: [[0.0; 2]; 2],
    }
}

/// Both channels swing, out of phase and with different amplitudes.
fn swings() -> MinJerkSteps<2> {
    let mv = |t0: f64, t1: f64, from: [f64; 2], to: [f64; 2]| MinJerkMove {
        t0,
        t1,
        from: Vector2::from(from),
        to: Vector2::from(to),
    };
    MinJerkSteps::new(
        Vector2::zeros(),
        vec![
            mv(1.0, 3.0, [0.0, 0.0], [0.8, -0.5]),
            mv(4.0, 7.0, [0.8, -0.5], [-0.8, 0.5]),
            mv(8.0, 9.5, [-0.8, 0.5], [0.0, 0.0]),
        ],
    )
    .unwrap()
}

fn node_config(noise: f64) -> Result<NodeConfig<f32, 2, 3>, InputError> {
    let v = |x: f64| SVector::<f32, 2>::repeat(x as f32);
    Ok(NodeConfig {
        kind: ModelKind::User,
        model_id: MODEL_ID,
        gains: SlidingGains::new(v(2.0), v(0.1))?,
        prior: Uncertainty::new(outward_box(LO, HI)?, v(D))?,
        noise_bound: v(noise),
        limits: BandwidthLimits::new(2.0, 10.0, 5.0)?,
        control_period_us: 1000,
        smid_sample_every: 10,
        smid_update_every: 4,
        smid_budget: firmware_core::presets::SMID_BUDGET,
        report_fraction: 0.3,
        telemetry_every: 50,
        link_timeout_us: 2_000_000,
        y_max: v(10.0),
        ydot_max: v(50.0),
        accel_max: v(500.0),
    })
}

/// The two-output plan is certified, each output within its own `Ω_max`; flown ADTMPC host
/// in the loop on a `User` node, SMID shrinks the shared box, the host re-plans both
/// outputs' bandwidth with it, and the tube and the box hold throughout. A host announcing
/// another id is refused (`ModelMismatch`), so the run cannot start.
#[test]
fn a_two_output_user_model_flies_adtmpc_host_in_the_loop() {
    let plan = BandwidthProblem::with_model(TwoPendulums, &spec(), swings())
        .unwrap()
        .solve(&ScpSettings::default());
    assert!(plan.certificate.certified, "{:?}", plan.status);
    assert_eq!(plan.outputs.len(), 2);
    for (o, limit) in plan.outputs.iter().zip(spec().omega_max) {
        assert!(o.omega.iter().all(|w| *w <= limit));
    }
    let opts = HilOptions {
        noise_over_d: 0.1,
        seed: 9,
        faults: Default::default(),
        record_trace: false,
        clock: Clock::LockStep,
    };
    let noise = opts.noise_over_d * D;
    let fly = |id: u16| {
        let mut mission = BandwidthMission::with_model(
            (ModelKind::User, id),
            TwoPendulums,
            &spec(),
            swings(),
            ScpSettings::default(),
        );
        let s = fly_mission(
            &mut mission,
            NodeSite::InProcess,
            || Ok(Node::new(node_config(noise)?, TwoPendulums)?),
            &Truth(TRUTH),
            (D, spec().t_final + 5.0, noise),
            &TRUTH,
            1e-3,
            &opts,
            |l| eprintln!("{l}"),
        );
        (s, mission.flown_plans().len())
    };
    let (s, flown) = fly(MODEL_ID);
    let s = s.unwrap();
    eprintln!(
        "{} re-plans, reduction {:?} %, violations {}",
        s.replans, s.reduction_percent, s.violations
    );
    assert_eq!(s.violations, 0);
    assert!(s.truth_always_inside);
    assert_eq!(s.missing_commands, 0);
    assert!(s.replans >= 1 && flown == s.replans + 1, "{:?}", s.plans);
    assert!(s.reduction_percent.iter().all(|r| *r >= 0.0));
    assert!(s.reduction_percent[0] > 50.0, "{:?}", s.reduction_percent);
    let (wrong, _) = fly(MODEL_ID + 1);
    let e = wrong.expect_err("a node running another model ends the run");
    eprintln!("{e}");
    match &e {
        harness::Error::ModelMismatch { node, mission } => {
            assert!(
                node.contains("id 0x2202") && mission.contains("id 0x2203"),
                "{e}"
            )
        }
        other => panic!("expected a model mismatch, got {other}"),
    }
    assert!(e.to_string().contains("ModelMismatch"), "{e}");
}
