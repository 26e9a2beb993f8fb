//! The wing-rock planner (thesis Problems 7 and 10): shipped scenarios plan and certify,
//! bandwidth drops with a tighter box (Fig. 6-11), bad files are rejected by key,
//! infeasible requirements end in a status, and SCP finds a known optimum.

use host_planner::plan::{Plan, PlanStatus};
use host_planner::problems::wing_rock::WingRockProblem;
use host_planner::scenario::{Scenario, WingRockScenario};
use host_planner::scp::ScpSettings;
use std::path::{Path, PathBuf};

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

fn load(name: &str) -> WingRockScenario {
    Scenario::load(&scenarios_dir().join(name))
        .unwrap()
        .into_wing_rock()
        .unwrap()
}

fn plan(sc: &WingRockScenario) -> Plan {
    WingRockProblem::new(sc)
        .unwrap()
        .solve(&ScpSettings::default())
}

fn assert_certified(sc: &WingRockScenario, p: &Plan) {
    assert!(p.status.is_usable(), "{:?}", p.status);
    assert!(p.certificate.certified, "{:?}", p.certificate);
    assert!(p.certificate.fine_dt <= sc.certify_dt);
    assert!(
        p.max_omega() <= sc.omega_max,
        "Ω = {} > {}",
        p.max_omega(),
        sc.omega_max
    );
    let a = &p.outputs[0].alpha;
    assert!(a.iter().all(|x| *x >= sc.alpha_lo && *x <= sc.alpha_hi));
    assert!(a
        .windows(2)
        .all(|w| (w[1] - w[0]).abs() <= sc.alpha_rate_max * sc.dt * (1.0 + 1e-9)));
    assert_eq!(a[0], sc.alpha0);
}

#[test]
fn every_shipped_wing_rock_scenario_plans_and_certifies() {
    let mut n = 0;
    for entry in std::fs::read_dir(scenarios_dir()).unwrap() {
        let path = entry.unwrap().path();
        let sc = Scenario::load(&path).unwrap();
        if let Some(w) = sc.wing_rock() {
            let p = plan(w);
            println!(
                "{}: {:?}, {} SCP iterations, {:.1} ms, mean α {:.3}, max Ω {:.3}°",
                sc.name,
                p.status,
                p.scp_iterations,
                p.solve_ms,
                p.mean_alpha(),
                p.max_omega().to_degrees()
            );
            assert_certified(w, &p);
            n += 1;
        }
    }
    assert!(n >= 2);
}

#[test]
fn bandwidth_rises_during_large_roll_and_the_requirement_binds() {
    let sc = load("wing-rock-dtmpc.toml");
    let p = plan(&sc);
    assert_certified(&sc, &p);
    let o = &p.outputs[0];
    // At rest before the first move α stays near α_lo; during the ±30° roll it must rise.
    let before = o
        .alpha
        .iter()
        .zip(&p.t)
        .filter(|(_, t)| **t < 0.5)
        .map(|(a, _)| *a)
        .fold(0.0, f64::max);
    let during = o
        .alpha
        .iter()
        .zip(&p.t)
        .filter(|(_, t)| **t > 5.5 && **t < 7.5)
        .map(|(a, _)| *a)
        .fold(0.0, f64::max);
    assert!(during > before + 1.0, "α before {before}, during {during}");
    // The requirement is what drives it: the certified Ω comes within 2 % of φ̃_max.
    assert!(p.max_omega() > 0.98 * sc.omega_max);
}

#[test]
fn a_tighter_parameter_box_lowers_the_optimal_bandwidth() {
    let wide = plan(&load("wing-rock-dtmpc.toml"));
    let tight = plan(&load("wing-rock-adtmpc.toml"));
    println!(
        "mean α: box of Table 4.3 {:.3}, after SMID {:.3}, factor {:.2} (thesis Fig. 6-11: 2.12)",
        wide.mean_alpha(),
        tight.mean_alpha(),
        wide.mean_alpha() / tight.mean_alpha()
    );
    assert!(tight.mean_alpha() < wide.mean_alpha());
    assert!(tight.cost < wide.cost);
}

#[test]
fn scp_finds_the_known_optimum_when_the_requirement_cannot_bind() {
    // No uncertainty and no disturbance: the cheapest bandwidth α ≡ α_lo is optimal.
    let mut sc = load("wing-rock-dtmpc.toml");
    sc.theta_lo = [-32.7, 1.43, -5.48, 0.1];
    sc.theta_hi = sc.theta_lo;
    sc.disturbance_bound = 0.0;
    sc.alpha0 = sc.alpha_lo;
    let settings = ScpSettings {
        solver_tolerance: 1e-8,
        ..ScpSettings::default()
    };
    let p = WingRockProblem::new(&sc).unwrap().solve(&settings);
    assert_eq!(p.status, PlanStatus::Solved);
    // Clarabel stops at an absolute gap of 1e-8; with the cost Σ R Δt (α − α_lo)² over 241
    // knots (R Δt = 0.005) that allows |α − α_lo| up to √(1e-8 / (0.005 · 241)) ≈ 2.9e-3.
    assert!(
        p.outputs[0]
            .alpha
            .iter()
            .all(|a| (a - sc.alpha_lo).abs() < 2.9e-3),
        "{:?}",
        p.outputs[0].alpha
    );
    // The cost of that bound, Σ R Δt (α − α_lo)² ≤ 241 · 0.005 · (2.9e-3)² ≈ 1e-8; allow
    // 1e-6 ≪ the 7.4 of the real scenario.
    assert!(p.cost < 1e-6, "cost {}", p.cost);
    // The initial guess is already the least constant level, α_lo: one solve to confirm it.
    assert_eq!(p.scp_iterations, 1, "{} iterations", p.scp_iterations);
}

#[test]
fn an_unreachable_requirement_is_a_status_naming_it() {
    let mut sc = load("wing-rock-dtmpc.toml");
    sc.omega_max = 0.02; // ~1.1°: impossible with α ≤ 10
    let p = plan(&sc);
    match &p.status {
        PlanStatus::Infeasible { binding } => {
            assert_eq!(binding.binding(), host_planner::plan::Constraint::OmegaMax);
            assert!(binding.to_string().contains("omega_max"), "{binding}")
        }
        PlanStatus::CertificationFailed { constraint, .. } => {
            assert_eq!(*constraint, host_planner::plan::Constraint::OmegaMax)
        }
        other => panic!("expected infeasible, got {other:?}"),
    }
    assert!(!p.status.is_usable() || !p.certificate.certified);
}

fn bad(edit: &str, find: &str, key: &str) {
    let text = std::fs::read_to_string(scenarios_dir().join("wing-rock-dtmpc.toml")).unwrap();
    assert!(text.contains(find), "fixture lacks {find}");
    let text = text.replacen(find, edit, 1);
    let err = Scenario::parse(&text, "bad.toml").unwrap_err();
    assert_eq!(err.file, "bad.toml");
    assert!(err.key.contains(key) || err.reason.contains(key), "{err}");
    assert!(!err.to_string().is_empty());
}

#[test]
fn bad_scenarios_are_rejected_with_the_file_and_key() {
    bad("alpha_lo = 12.0", "alpha_lo = 4.0", "wing_rock.alpha_lo");
    bad("eta = nan", "eta = 0.09948376736367678", "wing_rock.eta");
    bad("lambda = -2.0", "lambda = 2.0", "wing_rock.lambda");
    bad("phi0 = 0.0", "phi0 = 0.261799", "wing_rock.phi0");
    bad(
        "theta_lo = [-35.2, 2.5, -6.68, 0.08]",
        "theta_lo = [-35.2, 0.93, -6.68, 0.08]",
        "wing_rock.theta_lo[1]",
    );
    bad(
        "certify_dt = 0.5",
        "certify_dt = 0.001",
        "wing_rock.certify_dt",
    );
    bad("alpha0 = 20.0", "alpha0 = 4.0", "wing_rock.alpha0");
    bad("t1 = 0.5", "t1 = 3.0", "wing_rock.reference[0]");
    bad("speed = 3.0\nlambda = 2.0", "lambda = 2.0", "speed");
    bad(
        "u_max = -1.0\nlambda = 2.0",
        "lambda = 2.0",
        "wing_rock.u_max",
    );
    bad(
        "omega_max = inf",
        "omega_max = 0.174533",
        "wing_rock.omega_max",
    );
    let err = Scenario::parse("name = \"x\"\n", "empty.toml").unwrap_err();
    assert_eq!(err.key, "wing_rock");
}

/// The certified plan flown by the f32 firmware against true plants at the corners of Θ
/// with the adversarial disturbance: the state never leaves the tube, and the roll error
/// stays within the requirement φ̃_max.
#[test]
fn planned_bandwidth_keeps_the_closed_loop_inside_the_requirement() {
    use harness::sim::closed_loop::run;
    use harness::sim::disturbance::DisturbanceKind;
    use harness::sim::scenarios::wing_rock_plan_flight;
    let sc = load("wing-rock-dtmpc.toml");
    let problem = WingRockProblem::new(&sc).unwrap();
    let p = problem.solve(&ScpSettings::default());
    assert_certified(&sc, &p);
    for (i, corner) in [0u32, 5, 10, 15].into_iter().enumerate() {
        let truth: [f64; 4] = std::array::from_fn(|j| {
            if corner & (1 << j) != 0 {
                sc.theta_hi[j]
            } else {
                sc.theta_lo[j]
            }
        });
        for kind in [
            DisturbanceKind::SignOfS,
            DisturbanceKind::BangBang { mean_switch_s: 0.3 },
        ] {
            let (flight, mut cfg) = wing_rock_plan_flight(
                &problem,
                &p,
                truth,
                kind,
                if i % 2 == 0 { 0.99 } else { -0.99 },
                i as u64,
            )
            .unwrap();
            cfg.log_every = 1;
            let mut max_err: f64 = 0.0;
            let s = run::<f32, 1, 4, _, _>(flight, &cfg, |row| {
                max_err = max_err.max((row.x.y.x - row.r.y.x).abs())
            });
            assert!(s.inside(), "corner {corner} {kind:?}: {s:?}");
            assert!(
                max_err <= sc.omega_max,
                "roll error {max_err} > {}",
                sc.omega_max
            );
        }
    }
}

mod collision {
    use super::*;
    use host_planner::problems::collision::CollisionProblem;
    use host_planner::scenario::CollisionScenario;

    fn scenario() -> CollisionScenario {
        Scenario::load(&scenarios_dir().join("collision-dtmpc.toml"))
            .unwrap()
            .into_collision()
            .unwrap()
    }

    #[test]
    fn collision_plan_is_certified_and_clears_every_obstacle_with_its_tube() {
        let sc = scenario();
        let mut problem = CollisionProblem::new(&sc).unwrap();
        let (p, it) = problem.solve(&ScpSettings::default());
        println!(
            "collision: {:?}, {} SCP iterations, {:.0} ms, margins {:?}",
            p.status, p.scp_iterations, p.solve_ms, p.certificate.margins
        );
        assert!(p.status.is_usable(), "{:?}", p.status);
        assert!(p.certificate.certified);
        assert!(p.certificate.fine_dt <= sc.certify_dt);
        let obstacle = p
            .certificate
            .margins
            .iter()
            .find(|(n, _)| *n == host_planner::plan::Constraint::Obstacle)
            .unwrap()
            .1;
        assert!(obstacle >= 0.0);
        // Independent re-check of the obstacle margin on the knots with the certified Ω.
        let it = it.unwrap();
        for (k, r) in it.r.iter().enumerate() {
            for o in &sc.obstacles {
                let d = ((r.x - o.center[0]).powi(2) + (r.y - o.center[1]).powi(2)).sqrt();
                let om = (p.outputs[0].omega[k].powi(2) + p.outputs[1].omega[k].powi(2)).sqrt();
                assert!(
                    d - o.radius - om >= obstacle - 1e-9,
                    "knot {k}: {d} − {} − {om}",
                    o.radius
                );
            }
        }
        // Boundary conditions.
        let last = it.r.len() - 1;
        assert!((it.r[0] - nalgebra::Vector3::from_column_slice(&sc.r0)).norm() < 1e-6);
        assert!((it.r[last] - nalgebra::Vector3::from_column_slice(&sc.rf)).norm() < 1e-6);
    }

    /// Thesis Fig. 4-1: the optimised bandwidth is higher near obstacles than in open space.
    #[test]
    fn bandwidth_is_higher_near_obstacles_than_in_open_space() {
        let sc = scenario();
        let (p, it) = CollisionProblem::new(&sc)
            .unwrap()
            .solve(&ScpSettings::default());
        assert!(p.status.is_usable());
        let it = it.unwrap();
        let (mut near, mut far) = (vec![], vec![]);
        for (k, r) in it.r.iter().enumerate() {
            let d = sc
                .obstacles
                .iter()
                .map(|o| {
                    ((r.x - o.center[0]).powi(2) + (r.y - o.center[1]).powi(2)).sqrt() - o.radius
                })
                .fold(f64::INFINITY, f64::min);
            let a = (it.alpha[k].x + it.alpha[k].y) / 2.0;
            if d < 1.0 {
                near.push(a)
            } else {
                far.push(a)
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "mean planar α within 1 m of obstacles {:.3}, in open space {:.3}",
            mean(&near),
            mean(&far)
        );
        assert!(mean(&near) > mean(&far));
    }

    fn named(file: &str) -> CollisionScenario {
        Scenario::load(&scenarios_dir().join(file))
            .unwrap()
            .into_collision()
            .unwrap()
    }

    /// Every plan of the shipped collision scenarios — the plan, each receding-horizon
    /// segment, the minimum-time plan — is a converged SCP solution (`Solved`), not one cut
    /// off at the iteration limit. (With the trust radius at 2 and `|v_i|` linearised at
    /// `v_i = 0`, a receding-horizon segment ended at the limit, chattering on tiny steps.)
    #[test]
    fn every_shipped_collision_plan_converges() {
        for file in [
            "collision-dtmpc.toml",
            "collision-fixed-alpha.toml",
            "collision-receding.toml",
            "adtmpc-min-time.toml",
        ] {
            let sc = Scenario::load(&scenarios_dir().join(file)).unwrap();
            let planned =
                host_planner::planning::plan_scenario(&sc, &ScpSettings::default(), |_| {})
                    .unwrap();
            assert_eq!(planned.plan.status, PlanStatus::Solved, "{file}");
            assert!(planned.plan.certificate.certified, "{file}");
            for s in &planned.segments {
                assert_eq!(
                    s.plan.status,
                    PlanStatus::Solved,
                    "{file} at {} s",
                    s.t_start
                );
            }
        }
    }

    /// Local certification on finer grids: `collision-dtmpc` at 80 and 100 intervals is
    /// certified in at most 8 SCP iterations. (How close these plans are to the exact
    /// optimum of the same plan-grid problem is measured against IPOPT in the same run, by
    /// `plan_grid_optimum.rs`: that reference is an NLP solve, not a number kept here.)
    #[test]
    fn finer_grids_certify_in_few_iterations() {
        for intervals in [80, 100] {
            let mut sc = scenario();
            sc.intervals = intervals;
            let (p, _) = CollisionProblem::new(&sc)
                .unwrap()
                .solve(&ScpSettings::default());
            println!(
                "{intervals} intervals: {:?}, {} SCP iterations, cost {:.4}",
                p.status, p.scp_iterations, p.cost
            );
            assert_eq!(p.status, PlanStatus::Solved, "{intervals} intervals");
            assert!(p.certificate.certified, "{intervals} intervals");
            assert!(p.scp_iterations <= 8, "{intervals}: {}", p.scp_iterations);
        }
    }

    /// The warm-started subproblem solver against the reference path (every subproblem by
    /// Clarabel from its own start, `warm_start: false`) on every shipped collision scenario
    /// with a distinct plan (the `adtmpc-noise-*` files plan `adtmpc-min-time`'s; the wing-rock
    /// planner is Clarabel's alone): the warm path was taken (and not by the reference), the
    /// same outcome (usable and certified, or not), and the warm plan's cost at most 0.5 %
    /// above the reference's (minimum time: its horizon within the scenario's tolerance of the
    /// reference's or shorter).
    #[test]
    fn warm_started_plans_match_the_reference_solver() {
        for file in [
            "collision-dtmpc.toml",
            "collision-fixed-alpha.toml",
            "collision-receding.toml",
            "collision-constant-bound.toml",
            "adtmpc-min-time.toml",
            "adtmpc-min-time-shrunk.toml",
            "adtmpc-input-gain.toml",
            "planar-drag.toml",
        ] {
            let sc = Scenario::load(&scenarios_dir().join(file)).unwrap();
            let run = |warm_start: bool| {
                let settings = ScpSettings {
                    warm_start,
                    ..ScpSettings::default()
                };
                host_planner::planning::plan_scenario(&sc, &settings, |_| {})
                    .unwrap()
                    .plan
            };
            let (warm, reference) = (run(true), run(false));
            println!(
                "{file}: warm {:?} cost {:.4} t_f {:.3} {:?}, reference {:?} cost {:.4} t_f {:.3} {:?}",
                warm.status,
                warm.cost,
                warm.t.last().unwrap(),
                warm.solves,
                reference.status,
                reference.cost,
                reference.t.last().unwrap(),
                reference.solves
            );
            assert!(warm.solves.warm > 0, "{file}: {:?}", warm.solves);
            assert_eq!(reference.solves.warm, 0, "{file}");
            assert_eq!(reference.solves.warm_abandoned, 0, "{file}");
            let usable = |p: &Plan| p.status.is_usable() && p.certificate.certified;
            assert_eq!(usable(&warm), usable(&reference), "{file}");
            if !usable(&reference) {
                continue;
            }
            let horizon = |p: &Plan| *p.t.last().unwrap();
            let tolerance = match &sc.problem {
                host_planner::scenario::Problem::Collision(c) => {
                    c.minimum_time.map(|m| m.tolerance)
                }
                host_planner::scenario::Problem::WingRock(_) => None,
            };
            match tolerance {
                Some(tolerance) => assert!(
                    horizon(&warm) <= horizon(&reference) + tolerance,
                    "{file}: t_f {} against {}",
                    horizon(&warm),
                    horizon(&reference)
                ),
                None => assert!(
                    warm.cost <= 1.005 * reference.cost + 1e-9,
                    "{file}: cost {} against {}",
                    warm.cost,
                    reference.cost
                ),
            }
        }
    }

    /// Minimum time in one SCP run (the horizon a decision, SPEC §5), as the files ship.
    fn min_time(file: &str) -> host_planner::problems::collision::MinimumTimePlan {
        use host_planner::problems::collision::minimum_time;
        let m = minimum_time(
            CollisionProblem::new(&named(file)).unwrap(),
            &ScpSettings::default(),
        )
        .unwrap();
        println!(
            "{file}: t_f {:?}, {} SCP iterations, {:?}",
            m.t_min_feasible, m.plan.scp_iterations, m.plan.status
        );
        m
    }

    /// Thesis Fig. 6-2: the tighter box that SMID returns gives a shorter minimum time; and
    /// the free-horizon SCP beats the bisection it replaced (23.125 s and 19.22 s at a 0.25 s
    /// bracket, 8 horizons each) in far fewer SCP iterations than the bisection's 77.
    #[test]
    fn a_tighter_parameter_box_gives_a_shorter_minimum_time() {
        let wide = min_time("adtmpc-min-time.toml");
        let tight = min_time("adtmpc-min-time-shrunk.toml");
        assert!(wide.plan.certificate.certified && tight.plan.certificate.certified);
        let (t_wide, t_tight) = (wide.t_min_feasible.unwrap(), tight.t_min_feasible.unwrap());
        assert!(t_tight < t_wide - 1.0, "{t_tight} vs {t_wide}");
        assert!(t_wide <= 23.125 && t_tight <= 19.22, "{t_wide}, {t_tight}");
        assert!(wide.plan.scp_iterations <= 15 && tight.plan.scp_iterations <= 15);
    }

    /// A re-plan starts from the plan in flight (SPEC §5, §7): from a knot of the minimum-time
    /// plan with a tighter box, the warm-started search is certified, continues the flown
    /// reference at that knot and arrives no later than the flown plan.
    #[test]
    fn a_warm_re_plan_continues_the_flown_plan_and_arrives_no_later() {
        use host_planner::problems::collision::adaptive_replan;
        let flown = min_time("adtmpc-min-time.toml");
        let k = 4;
        let shrunk = host_planner::firmware_core::model::ParamBox::new(
            nalgebra::Vector1::new(0.1),
            nalgebra::Vector1::new(0.2),
        )
        .unwrap();
        let re = adaptive_replan(&flown, k, shrunk, &ScpSettings::default()).unwrap();
        assert!(re.plan.certificate.certified, "{:?}", re.plan.status);
        let (a, b) = (
            flown.iterate.as_ref().unwrap(),
            re.iterate.as_ref().unwrap(),
        );
        assert!((b.r[0] - a.r[k]).norm() < 1e-9 && (b.v[0] - a.v[k]).norm() < 1e-9);
        assert!((b.a[0] - a.a[k]).norm() < 1e-6, "C² at the switch");
        let arrival = flown.plan.t[k] + re.plan.t.last().unwrap();
        let before = flown.plan.t.last().unwrap();
        println!(
            "re-plan from knot {k}: arrival {arrival:.3} s (flown {before:.3} s), {} SCP iterations",
            re.plan.scp_iterations
        );
        assert!(arrival <= before + 1e-9, "{arrival} vs {before}");
    }

    /// Thesis Fig. 4-4: with α fixed and the state-dependent bound the minimum-time plan
    /// goes through the narrow gap slower than it flies the rest of the course;
    /// with the constant worst-case bound the same problem has no certified plan, and that
    /// is a status naming the binding constraint.
    #[test]
    fn state_dependent_uncertainty_slows_near_obstacles_and_a_constant_bound_is_infeasible() {
        let m = min_time("collision-fixed-alpha.toml");
        assert!(m.plan.certificate.certified, "{:?}", m.plan.status);
        let it = m.iterate.as_ref().unwrap();
        let sc = m.problem.scenario();
        // The gap: the two cylinders at y = 5 (obstacles 0 and 1); through it = knots whose
        // y lies within their extent.
        let gap = &sc.obstacles[..2];
        assert!(gap.iter().all(|o| o.center[1] == 5.0));
        let (mut through, mut rest) = (vec![], vec![]);
        for (r, v) in it.r.iter().zip(&it.v) {
            if (r.y - 5.0).abs() <= gap[0].radius {
                through.push(v.norm())
            } else {
                rest.push(v.norm())
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "mean speed through the gap {:.3} m/s ({} knots), elsewhere {:.3} m/s",
            mean(&through),
            through.len(),
            mean(&rest)
        );
        assert!(through.len() >= 2);
        assert!(mean(&through) < mean(&rest));

        let constant = min_time("collision-constant-bound.toml");
        assert!(constant.t_min_feasible.is_none());
        assert!(!constant.plan.certificate.certified);
        match &constant.plan.status {
            PlanStatus::Infeasible { binding } => assert!(!binding.to_string().is_empty()),
            PlanStatus::CertificationFailed { constraint, .. } => {
                assert!(!constraint.name().is_empty())
            }
            other => panic!("expected no plan, got {other:?}"),
        }
        // The state-dependent problem over the same horizon range is certified.
        let sc_c = constant.problem.scenario();
        assert!(m.attempts[0].feasible && sc.t_final == sc_c.t_final);
    }

    /// Thesis Fig. 4-3: obstacles revealed on the way cause re-plans from the reference
    /// state; every plan is certified for the obstacles it knew, the stitched reference is
    /// continuous, and it clears every obstacle with its certified tube at the knots.
    #[test]
    fn receding_horizon_replans_when_obstacles_appear_and_clears_them_all() {
        use host_planner::problems::collision::receding_horizon;
        let sc = named("collision-receding.toml");
        let segments = receding_horizon(
            &CollisionProblem::new(&sc).unwrap(),
            &sc,
            &ScpSettings::default(),
        )
        .unwrap();
        for s in &segments {
            println!(
                "t = {:.2} s: knows {:?}, {:?}, {} iterations, switch at knot {}",
                s.t_start, s.known, s.plan.status, s.plan.scp_iterations, s.switch_knot
            );
        }
        assert!(segments.len() >= 2, "no re-plan");
        assert!(segments[0].known.len() < sc.obstacles.len());
        assert_eq!(segments.last().unwrap().known.len(), sc.obstacles.len());
        for (n, s) in segments.iter().enumerate() {
            assert!(s.plan.status.is_usable() && s.plan.certificate.certified);
            let it = s.iterate.as_ref().unwrap();
            if let Some(next) = segments.get(n + 1) {
                let nx = next.iterate.as_ref().unwrap();
                let k = s.switch_knot;
                assert!((nx.r[0] - it.r[k]).norm() < 1e-6);
                assert!((nx.v[0] - it.v[k]).norm() < 1e-6);
                assert!((nx.a[0] - it.a[k]).norm() < 1e-6);
                assert!((next.t_start - s.t_start - s.plan.t[k]).abs() < 1e-9);
            }
            for k in 0..=s.switch_knot {
                let r = it.r[k];
                for o in &sc.obstacles {
                    let d = ((r.x - o.center[0]).powi(2) + (r.y - o.center[1]).powi(2)).sqrt();
                    let om = (s.plan.outputs[0].omega[k].powi(2)
                        + s.plan.outputs[1].omega[k].powi(2))
                    .sqrt();
                    assert!(d - o.radius - om >= 0.0, "segment {n} knot {k}");
                }
            }
        }
        let last = segments.last().unwrap();
        let it = last.iterate.as_ref().unwrap();
        assert!(
            (it.r[it.r.len() - 1] - nalgebra::Vector3::from_column_slice(&sc.rf)).norm() < 1e-6
        );
    }

    #[test]
    fn bad_collision_scenarios_name_the_key() {
        let text = std::fs::read_to_string(scenarios_dir().join("collision-dtmpc.toml")).unwrap();
        let cases = [
            (
                "radius = 1.2",
                "radius = -1.0",
                "collision.obstacles[0].radius",
            ),
            (
                "r0 = [0.0, 0.0, 1.0]",
                "r0 = [-1.5, 5.0, 1.0]",
                "collision.obstacles[0]",
            ),
            ("alpha_lo = 0.5", "alpha_lo = 5.0", "collision.alpha_lo"),
            ("intervals = 40", "intervals = 1", "collision.intervals"),
            ("cd_hi = 0.2", "cd_hi = nan", "collision.cd_hi"),
            (
                "weight_alpha_final = 2.0",
                "weight_alpha_final = 2.0\n[collision.minimum_time]\nt_min = 30.0\ntolerance = 0.5",
                "collision.minimum_time.t_min",
            ),
            (
                "weight_alpha_final = 2.0",
                "weight_alpha_final = 2.0\n[collision.minimum_time]\nt_min = 10.0\ntolerance = 0.5\nreplan_iterations = 0",
                "collision.minimum_time.replan_iterations",
            ),
        ];
        for (find, replace, key) in cases {
            let err = Scenario::parse(&text.replacen(find, replace, 1), "bad.toml").unwrap_err();
            assert_eq!(err.key, key, "{err}");
        }
    }
}

/// `extends` merges a variant over its base table by table; `[flight]` is validated by key;
/// cycles and missing bases are errors naming the file.
#[test]
fn scenario_variants_extend_a_base_file_and_flight_settings_are_checked() {
    let dir = scenarios_dir();
    let base = Scenario::load(&dir.join("adtmpc-min-time.toml")).unwrap();
    let noisy = Scenario::load(&dir.join("adtmpc-noise-d.toml")).unwrap();
    assert_eq!(noisy.collision(), base.collision());
    assert_eq!(noisy.flight.noise_over_d, 1.0);
    assert_eq!(base.flight, host_planner::scenario::Flight::default());
    let shrunk = Scenario::load(&dir.join("adtmpc-min-time-shrunk.toml")).unwrap();
    let (b, s) = (
        base.into_collision().unwrap(),
        shrunk.into_collision().unwrap(),
    );
    assert_eq!((s.cd_lo, s.cd_hi), (0.1, 0.2));
    assert_eq!(s.obstacles, b.obstacles);
    assert_eq!(s.minimum_time, b.minimum_time);
    let wr = Scenario::load(&dir.join("wing-rock-adtmpc.toml")).unwrap();
    let wd = Scenario::load(&dir.join("wing-rock-dtmpc.toml")).unwrap();
    let (wr, wd) = (wr.into_wing_rock().unwrap(), wd.into_wing_rock().unwrap());
    assert_ne!(wr.theta_lo, wd.theta_lo);
    assert_eq!(wr.reference, wd.reference);

    let tmp = std::env::temp_dir().join(format!("dtmpc-extends-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let write = |name: &str, text: &str| std::fs::write(tmp.join(name), text).unwrap();
    write("a.toml", "extends = \"b.toml\"\nname = \"a\"\n");
    write("b.toml", "extends = \"a.toml\"\nname = \"b\"\n");
    let err = Scenario::load(&tmp.join("a.toml")).unwrap_err();
    assert_eq!(err.key, "extends", "{err}");
    write("c.toml", "extends = \"missing.toml\"\nname = \"c\"\n");
    let err = Scenario::load(&tmp.join("c.toml")).unwrap_err();
    assert!(err.file.ends_with("missing.toml"), "{err}");
    let variant = |flight: &str| {
        format!(
            "extends = \"{}\"\nname = \"v\"\n[flight]\n{flight}\n",
            dir.join("collision-dtmpc.toml").display()
        )
    };
    write("d.toml", &variant("drop = 1.5"));
    let err = Scenario::load(&tmp.join("d.toml")).unwrap_err();
    assert_eq!(err.key, "flight.drop", "{err}");
    write("e.toml", &variant("noise_over_d = -1.0"));
    let err = Scenario::load(&tmp.join("e.toml")).unwrap_err();
    assert_eq!(err.key, "flight.noise_over_d", "{err}");
    write("f.toml", &variant("nosie_over_d = 1.0"));
    let err = Scenario::load(&tmp.join("f.toml")).unwrap_err();
    assert!(err.reason.contains("nosie_over_d"), "{err}");
    write("g.toml", &variant("seed = 9"));
    let ok = Scenario::load(&tmp.join("g.toml")).unwrap();
    assert_eq!(ok.flight.seed, 9);
    assert_eq!(ok.name, "v");
    let _ = std::fs::remove_dir_all(&tmp);
}
