//! The host side of the pendulum (feature `host`): its true plant, the reference swings,
//! the planning spec, and the ADTMPC mission flown host in the loop.

use crate::{Pendulum, ALPHA, DISTURBANCE_BOUND, ETA, LAMBDA, THETA_HI, THETA_LO};
use firmware_core::model::OutputState;
use firmware_core::nalgebra::{SVector, Vector1};
use firmware_core::protocol::ModelKind;
use firmware_core::LibmMath;
use harness::hil::missions::{fly_mission, BandwidthMission, HilOptions, NodeSite};
use harness::hil::HilSummary;
use harness::sim::plant::Plant;
use host_planner::problems::bandwidth::BandwidthSpec;
use host_planner::scp::ScpSettings;
use host_planner::trajectory::{MinJerkMove, MinJerkSteps};

/// The true parameters `[a1, a2]` of the simulated pendulum (inside the prior box).
pub const TRUTH: [f64; 2] = [10.7, 0.22];

/// The true plant, written apart from [`Pendulum`] so that a slip in the model shows up as
/// a tube exit instead of being mirrored: `θ̈ = −a1 sin θ − a2 θ̇ + 2u + d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PendulumPlant {
    /// True `[a1, a2]`.
    pub a: [f64; 2],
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

/// The reference: three minimum-jerk swings over 10 s, 0 → 0.8 → −0.8 → 0 rad.
pub fn swings() -> MinJerkSteps<1> {
    let swing = |t0: f64, t1: f64, from: f64, to: f64| MinJerkMove {
        t0,
        t1,
        from: Vector1::new(from),
        to: Vector1::new(to),
    };
    let moves = vec![
        swing(1.0, 3.0, 0.0, 0.8),
        swing(4.0, 7.0, 0.8, -0.8),
        swing(8.0, 9.5, -0.8, 0.0),
    ];
    // Valid by construction (ordered, finite): the constructor only rejects bad input.
    MinJerkSteps::new(Vector1::new(0.0), moves).expect("the swings are ordered and finite")
}

/// Problem 7 for the pendulum along [`swings`] (guide step 5): `Ω ≤ 0.15 rad`, the box,
/// `D`, gains and bandwidth limits of the node ([`crate::node_config`]), `α0 = α_lo`,
/// `Φ0 = 0.3`, a 10 s horizon on a 50 ms grid, certified on the 1 ms control grid.
pub fn spec() -> BandwidthSpec<2> {
    let [alpha_lo, alpha_hi, alpha_rate_max] = ALPHA;
    BandwidthSpec {
        theta_lo: THETA_LO,
        theta_hi: THETA_HI,
        disturbance_bound: [DISTURBANCE_BOUND],
        eta: [ETA],
        lambda: [LAMBDA],
        alpha_lo,
        alpha_hi,
        alpha_rate_max,
        alpha0: [alpha_lo],
        phi0: [0.3],
        omega0: [0.0],
        omega_max: [0.15],
        t_final: 10.0,
        dt: 0.05,
        certify_dt: 1e-3,
        weight_alpha: 0.1,
        u_max: None,
        input_gain_bound: [[0.0]],
    }
}

/// The ADTMPC mission (guide step 6): plan `α(t)` with the prior box, re-plan with each box
/// the node's SMID reports, keeping the flown bandwidth up to the switch.
pub type PendulumMission = BandwidthMission<Pendulum, MinJerkSteps<1>, 2>;

/// A new [`PendulumMission`] with the default SCP settings.
pub fn mission() -> PendulumMission {
    BandwidthMission::with_model(
        (ModelKind::User, crate::MODEL_ID),
        Pendulum,
        &spec(),
        swings(),
        ScpSettings::default(),
    )
}

/// Flies `mission` host in the loop against [`PendulumPlant`] with [`TRUTH`] on the node of
/// `site` (built from [`crate::node_config`] in process): a 0.5 Hz sinusoidal disturbance
/// reaching `±D`, accelerometer noise `±opts.noise_over_d · D`, 1 kHz control.
pub fn fly(
    mission: &mut PendulumMission,
    site: NodeSite<'_>,
    opts: &HilOptions,
    log: impl FnMut(&str),
) -> Result<HilSummary, harness::Error> {
    let noise = opts.noise_over_d * DISTURBANCE_BOUND;
    fly_mission(
        mission,
        site,
        || {
            let cfg = crate::node_config::<f32>(noise)?;
            Ok(firmware_core::node::Node::new(cfg, Pendulum)?)
        },
        &PendulumPlant { a: TRUTH },
        (DISTURBANCE_BOUND, spec().t_final + 5.0, noise),
        &TRUTH,
        1e-3,
        opts,
        log,
    )
}
