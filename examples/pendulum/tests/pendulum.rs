//! Every step of `docs/your-own-system.md` for the pendulum of this crate, through the
//! public API only: closed loop with SMID (`f32` and `f64`), a certified bandwidth plan
//! flown inside its tube, ADTMPC host in the loop, and the firmware image under QEMU
//! bit-identical to the in-process node (ignored without QEMU; CI runs it with
//! `cargo test -p dtmpc-example-pendulum -- --ignored`).

use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::nalgebra::{Vector1, Vector2};
use harness::hil::missions::{HilOptions, NodeSite};
use harness::hil::{Clock, HilSummary};
use harness::sim::closed_loop::{run, LoopConfig, RunSummary, Scenario};
use harness::sim::disturbance::{Disturbance, DisturbanceKind};
use harness::sim::sensor::{AccelSensor, NoiseMode};
use host_planner::plan::PlanStatus;
use host_planner::problems::bandwidth::BandwidthProblem;
use host_planner::scp::ScpSettings;
use host_planner::trajectory::AlphaProfile;
use pendulum::host::{mission, spec, swings, PendulumPlant, TRUTH};
use pendulum::{Pendulum, DISTURBANCE_BOUND};

/// Guide step 2: the closed loop of `harness::sim::closed_loop` with a constant `α = 6`.
fn scenario() -> (Scenario<1, 2, Pendulum, PendulumPlant>, LoopConfig) {
    let theta = ParamBox::new(
        Vector2::from(pendulum::THETA_LO),
        Vector2::from(pendulum::THETA_HI),
    )
    .unwrap();
    let d = DISTURBANCE_BOUND;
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
    let sc = Scenario {
        model: Pendulum,
        plant: PendulumPlant { a: TRUTH },
        true_theta: Vector2::from(TRUTH),
        uncertainty: Uncertainty::new(theta, Vector1::new(d)).unwrap(),
        gains: spec().gains().unwrap(),
        reference: Box::new(swings()),
        alpha: Box::new(AlphaProfile::constant(Vector1::new(6.0))),
        alpha_limits: spec().limits().unwrap(),
        disturbance: Disturbance::new(
            DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
            Vector1::new(d),
            cfg.duration,
            1,
        ),
        sensor: AccelSensor::new(Vector1::new(0.05), NoiseMode::Uniform, 2),
        x0: OutputState::new(Vector1::new(0.0), Vector1::new(0.0)),
        tube0: spec().tube0(),
    };
    (sc, cfg)
}

fn fly_closed_loop<T: firmware_core::Real>() -> RunSummary {
    let (sc, cfg) = scenario();
    let s = run::<T, 1, 2, _, _>(sc, &cfg, |_| {});
    eprintln!("{s:?}");
    s
}

#[test]
fn the_pendulum_keeps_its_tube_and_identifies_its_box_in_f32_and_f64() {
    for s in [fly_closed_loop::<f32>(), fly_closed_loop::<f64>()] {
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

/// Guide step 5: the bandwidth plan along the swings with `Ω ≤ 0.15 rad` (a constant `α`
/// needs more than 6 for that) is certified on the 1 kHz grid, and the closed loop flown
/// with it (without SMID, so with the prior box the plan assumed) stays inside its tube.
#[test]
fn the_pendulum_gets_a_certified_bandwidth_plan_and_flies_inside_its_tube() {
    let spec = spec();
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
    assert!(plan.max_omega() <= spec.omega_max[0]);
    // The bandwidth is used where the swings need it: a constant α_lo would not meet Ω_max.
    let at_lo = problem
        .certified_tube(&vec![spec.alpha_lo; plan.t.len()])
        .unwrap();
    assert!(at_lo.omega_max.iter().any(|o| o.x > spec.omega_max[0]));
    let (mut sc, mut cfg) = scenario();
    sc.uncertainty = spec.uncertainty().unwrap();
    sc.alpha = Box::new(plan.bandwidth_profile::<1>().unwrap());
    cfg.smid_sample_every = 0;
    cfg.adapt_controller = false;
    let s = run::<f32, 1, 2, _, _>(sc, &cfg, |_| {});
    assert_eq!(s.violations, 0, "first at {:?}", s.first_violation_t);
    assert_eq!(s.firmware_errors, 0, "{:?}", s.first_error);
}

fn options() -> HilOptions {
    HilOptions {
        noise_over_d: 0.1,
        seed: 5,
        faults: Default::default(),
        record_trace: true,
        clock: Clock::LockStep,
    }
}

fn assert_adtmpc(s: &HilSummary) {
    assert_eq!(s.plans[0].outcome, "flown", "{:?}", s.plans);
    assert_eq!(s.violations, 0, "tube exits");
    assert!(s.truth_always_inside);
    assert_eq!((s.missing_commands, s.accepted_corrupt_frames), (0, 0));
    assert!(s.replans >= 1, "{:?}", s.plans);
    assert!(s.reduction_percent[0] > 50.0, "{:?}", s.reduction_percent);
}

/// Guide step 6: ADTMPC host in the loop, through frames only: the node identifies the box,
/// the host re-plans `α(t)` with it (Problem 10), the node flies the re-plans, and the tube
/// and the box hold throughout. A smaller box needs less bandwidth for the same `Ω_max`.
#[test]
fn the_pendulum_flies_adtmpc_host_in_the_loop_with_re_plans_on_the_identified_box() {
    let mut m = mission();
    let s = pendulum::host::fly(&mut m, NodeSite::InProcess, &options(), |l| {
        eprintln!("{l}")
    })
    .unwrap();
    eprintln!(
        "{} re-plans, reduction {:?} %, plans {:?}",
        s.replans, s.reduction_percent, s.plans
    );
    assert_adtmpc(&s);
    let flown = m.flown_plans();
    assert_eq!(flown.len(), s.replans + 1);
    // From the first re-plan's switch on, the re-plan flies less bandwidth than the first
    // plan would have there.
    let (first, second) = (&flown[0].plan, &flown[1].plan);
    let k = first.t.iter().position(|t| *t >= flown[1].from).unwrap();
    let mean = |a: &[f64]| a.iter().sum::<f64>() / a.len() as f64;
    let (was, now) = (
        mean(&first.outputs[0].alpha[k..]),
        mean(&second.outputs[0].alpha[k..]),
    );
    eprintln!("mean alpha from the first switch: {was:.3} -> {now:.3}");
    assert!(now < was, "mean alpha from the switch: {was} -> {now}");
}

/// Guide step 7: the image of `firmware/` (nine lines around `dtmpc_firmware::node_image!`)
/// under QEMU flies the same ADTMPC mission bit for bit as the in-process node: every
/// command and state, every period, the same plans.
#[test]
#[ignore = "needs qemu-system-arm, the thumbv7em target and flip-link"]
fn the_pendulum_image_under_qemu_is_bit_identical_to_the_in_process_node() {
    use harness::link::qemu::{build_image_in, QemuLink};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware");
    let opts = options();
    let elf = build_image_in(&dir, "node_pendulum", opts.noise_over_d * DISTURBANCE_BOUND).unwrap();
    let mut q = QemuLink::start(&elf, &[], std::time::Duration::from_secs(10)).unwrap();
    let qemu =
        pendulum::host::fly(&mut mission(), NodeSite::External(&mut q), &opts, |_| {}).unwrap();
    drop(q);
    let inproc = pendulum::host::fly(&mut mission(), NodeSite::InProcess, &opts, |_| {}).unwrap();
    assert_adtmpc(&qemu);
    let a = harness::hil::compare(&qemu, &inproc);
    assert!(a.periods >= 10_000, "{a:?}");
    assert!(a.bit_identical && a.same_plans, "{a:?}");
}

/// Guide step 5 with an actuator limit: `|u| ≤ u_max` on the whole command over the tube
/// (`BandwidthSpec::u_max`, the bound of `host_planner::actuator`). Below the unconstrained
/// plan's command bound the limit binds: the plan is certified with a non-negative
/// actuator margin and costs more, and the closed loop flown with it (prior box, no SMID)
/// never commands more than `u_max`. A limit far below is infeasible, and says so.
#[test]
fn an_actuator_limit_binds_and_the_flown_commands_respect_it() {
    let plan_with = |u_max: Option<f64>| {
        let mut spec = spec();
        spec.u_max = u_max.map(|u| [u]);
        BandwidthProblem::with_model(Pendulum, &spec, swings())
            .unwrap()
            .solve(&ScpSettings::default())
    };
    let actuator_margin = |p: &host_planner::plan::Plan| {
        p.certificate
            .margins
            .iter()
            .find(|(n, _)| *n == host_planner::plan::Constraint::Actuator)
            .map(|(_, m)| *m)
    };
    // The unconstrained plan's command bound, what a limit is checked against.
    let problem = BandwidthProblem::with_model(Pendulum, &spec(), swings()).unwrap();
    let free = problem.solve(&ScpSettings::default());
    let [unconstrained] = problem.command_bound(&free.outputs[0].alpha).unwrap();
    // A limit that cannot bind reports the same bound as its margin, and moves the cost
    // only within the SCP's stop tolerance (its rows change the subproblems'
    // interior-point path, not their solution).
    let loose = plan_with(Some(1e6));
    let tol = ScpSettings::default().cost_tol;
    assert!(
        (loose.cost - free.cost).abs() <= tol * free.cost,
        "{} vs {}",
        loose.cost,
        free.cost
    );
    let loose_bound = 1e6 - actuator_margin(&loose).unwrap();
    assert!(
        (loose_bound - unconstrained).abs() <= 0.05 * unconstrained,
        "{loose_bound}"
    );
    let u_max = 0.97 * unconstrained;
    let plan = plan_with(Some(u_max));
    eprintln!(
        "unconstrained command bound {unconstrained:.3} (cost {:.4}); u_max {u_max:.3}: {:?}, cost {:.4}, margins {:?}",
        free.cost, plan.status, plan.cost, plan.certificate.margins
    );
    assert_eq!(plan.status, PlanStatus::Solved);
    assert!(plan.certificate.certified, "{:?}", plan.certificate);
    assert!(actuator_margin(&plan).unwrap() >= 0.0);
    assert!(plan.cost > free.cost);
    let (mut sc, mut cfg) = scenario();
    sc.uncertainty = spec().uncertainty().unwrap();
    sc.alpha = Box::new(plan.bandwidth_profile::<1>().unwrap());
    cfg.smid_sample_every = 0;
    cfg.adapt_controller = false;
    cfg.log_every = 1;
    let mut largest = 0.0f64;
    let s = run::<f32, 1, 2, _, _>(sc, &cfg, |row| largest = largest.max(row.u.x.abs()));
    eprintln!("largest flown |u| {largest:.3} <= u_max {u_max:.3}");
    assert_eq!(s.violations, 0, "first at {:?}", s.first_violation_t);
    assert!(largest > 0.0 && largest <= u_max, "{largest} > {u_max}");
    let hopeless = plan_with(Some(0.5 * unconstrained));
    match &hopeless.status {
        PlanStatus::Infeasible { binding } => {
            assert_eq!(binding.binding(), host_planner::plan::Constraint::OmegaMax);
            assert!(binding.to_string().contains("u_max"), "{binding}")
        }
        other => panic!("{other:?}"),
    }
    assert!(!hopeless.certificate.certified);
}
