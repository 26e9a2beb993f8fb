//! Planner benchmarks (no timing assertions anywhere; numbers go in the issue notes): one
//! full solve — SCP from the initial guess, certification included — of the shipped
//! collision-avoidance scenario (Problem 6: 40 intervals = 41 knots, 34 + 5 variables per
//! knot), of the wing-rock scenarios (Problems 7/10: 241 knots), the minimum-time plans of
//! `adtmpc-min-time.toml` and its shrunk box (Problem 9: one SCP run with the horizon a
//! decision), and a warm ADTMPC re-plan (from knot 4 of the first, with the box [0.1, 0.2]) —
//! what bounds the host-in-the-loop collision runs — with the scenario's re-plan budget
//! (`replan_iterations`, `adtmpc_warm_replan`) and run to convergence
//! (`adtmpc_warm_replan_converged`). Each benchmark prints the SCP iterations of its solve
//! once.
//!
//! Run: `cargo bench -p host-planner --bench planner`.

use criterion::{criterion_group, criterion_main, Criterion};
use host_planner::firmware_core::model::ParamBox;
use host_planner::problems::collision::{adaptive_replan, minimum_time, CollisionProblem};
use host_planner::problems::wing_rock::WingRockProblem;
use host_planner::scenario::Scenario;
use host_planner::scp::ScpSettings;
use nalgebra::Vector1;
use std::path::Path;

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn collision(c: &mut Criterion) {
    let sc = load("collision-dtmpc.toml").into_collision().unwrap();
    let settings = ScpSettings::default();
    let (plan, _) = CollisionProblem::new(&sc).unwrap().solve(&settings);
    println!(
        "collision-dtmpc: {:?}, {} SCP iterations, {} knots",
        plan.status,
        plan.scp_iterations,
        plan.t.len()
    );
    let mut g = c.benchmark_group("planner");
    g.sample_size(10);
    g.bench_function("collision_dtmpc_solve", |b| {
        b.iter(|| CollisionProblem::new(&sc).unwrap().solve(&settings))
    });
    g.finish();
}

fn wing_rock(c: &mut Criterion) {
    let settings = ScpSettings::default();
    let mut g = c.benchmark_group("planner");
    g.sample_size(20);
    for name in ["wing-rock-dtmpc", "wing-rock-adtmpc"] {
        let sc = load(&format!("{name}.toml")).into_wing_rock().unwrap();
        let problem = WingRockProblem::new(&sc).unwrap();
        let plan = problem.solve(&settings);
        println!(
            "{name}: {:?}, {} SCP iterations, {} knots",
            plan.status,
            plan.scp_iterations,
            plan.t.len()
        );
        g.bench_function(format!("{}_solve", name.replace('-', "_")), |b| {
            b.iter(|| problem.solve(&settings))
        });
    }
    g.finish();
}

fn minimum_time_search(c: &mut Criterion) {
    let settings = ScpSettings::default();
    let mut g = c.benchmark_group("planner");
    g.sample_size(10);
    let mut first = None;
    for name in ["adtmpc-min-time", "adtmpc-min-time-shrunk"] {
        let sc = load(&format!("{name}.toml")).into_collision().unwrap();
        let m = minimum_time(CollisionProblem::new(&sc).unwrap(), &settings)
            .unwrap_or_else(|e| panic!("{e}"));
        println!(
            "{name}: t_f {:?} s, {} SCP iterations, {:?}",
            m.t_min_feasible, m.plan.scp_iterations, m.plan.status
        );
        g.bench_function(format!("{}_minimum_time", name.replace('-', "_")), |b| {
            b.iter(|| minimum_time(CollisionProblem::new(&sc).unwrap(), &settings))
        });
        first.get_or_insert(m);
    }
    let shrunk = ParamBox::new(Vector1::new(0.1), Vector1::new(0.2)).unwrap();
    if let Some(flown) = first {
        // The scenario's re-plan (its `replan_iterations` budget) and the same re-plan run to
        // convergence.
        let mut sc = load("adtmpc-min-time.toml").into_collision().unwrap();
        if let Some(m) = sc.minimum_time.as_mut() {
            m.replan_iterations = None;
        }
        let converging = minimum_time(CollisionProblem::new(&sc).unwrap(), &settings)
            .unwrap_or_else(|e| panic!("{e}"));
        for (name, flown) in [
            ("adtmpc_warm_replan", &flown),
            ("adtmpc_warm_replan_converged", &converging),
        ] {
            let re = adaptive_replan(flown, 4, shrunk, &settings).unwrap_or_else(|e| panic!("{e}"));
            println!(
                "{name} from knot 4 with [0.1, 0.2]: t_f {:?} s, {} SCP iterations, {:?}",
                re.t_min_feasible, re.plan.scp_iterations, re.plan.status
            );
            g.bench_function(name, |b| {
                b.iter(|| adaptive_replan(flown, 4, shrunk, &settings))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, collision, wing_rock, minimum_time_search);
criterion_main!(benches);
