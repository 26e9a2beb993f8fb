//! The collision planner against an independent optimum, recomputed in the same run: the
//! plan-grid problem of `collision-dtmpc` (40, 80 and 100 intervals) written as one NLP
//! (`tests/nlp/plan_grid_nlp.py`, CasADi + IPOPT, each row stated exactly instead of
//! linearised), with the planner's final tightening, solved from the planner's plan so that
//! it stays on the same side of every obstacle.
//!
//! Two references: the **local** optimum of the planner's own basin (IPOPT started at the
//! plan with a barrier parameter too small to push it away), against which the planner's
//! certified plan must cost at most 1 % more, in at most 8 SCP iterations — what an SCP that
//! converges can be held to; and the optimum IPOPT reaches from the same start with its
//! default barrier (0.1), which may lie in another basin: on this field's fine grids it does
//! (the knots pass the gap at y = 5 in another order), 1.8–2.3 % below, and the test prints
//! that gap rather than asserting it. Both NLP plans are certified by the planner's own
//! fine-grid certificate.
//!
//! Needs Python with CasADi (`pip install casadi`): ignored by `cargo test`, run by CI with
//! `DTMPC_NLP_PYTHON=<python> cargo test -p dtmpc-tests --test plan_grid_optimum -- --ignored`.

use host_planner::plan::PlanStatus;
use host_planner::problems::collision::{CollisionProblem, Iterate};
use host_planner::problems::trajectory_model::NORM_SMOOTHING;
use host_planner::scenario::{CollisionScenario, Scenario};
use host_planner::scp::ScpSettings;
use nalgebra::Vector3;
use serde_json::{json, Value};
use std::path::Path;

fn scenario() -> CollisionScenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-dtmpc.toml");
    Scenario::load(&path).unwrap().into_collision().unwrap()
}

/// The plan-grid problem of `problem` as the NLP script reads it, started at `it` with the
/// tube `(phi, omega)`.
fn problem_json(
    problem: &CollisionProblem,
    it: &Iterate<3>,
    tube: (&[Vec<f64>], &[Vec<f64>]),
) -> Value {
    let sc = problem.scenario();
    let theta = &problem.uncertainty().theta;
    let t = problem.tightening();
    let rows = |x: &[Vector3<f64>]| x.iter().map(|v| v.as_slice().to_vec()).collect::<Vec<_>>();
    json!({
        "intervals": sc.intervals, "dt": it.dt,
        "r0": sc.r0, "rf": sc.rf, "v0": sc.v0, "vf": sc.vf, "phi0": sc.phi0, "omega0": sc.omega0,
        "gravity": sc.gravity, "c_hat": theta.estimate()[0], "c_tilde": theta.half_width()[0],
        "disturbance_bound": sc.disturbance_bound, "eta": sc.eta, "lambda": sc.lambda,
        "input_gain_bound": sc.input_gain_bound, "norm_smoothing": NORM_SMOOTHING,
        "alpha_lo": sc.alpha_lo, "alpha_hi": sc.alpha_hi, "alpha_rate_max": sc.alpha_rate_max,
        "alpha_fixed": sc.alpha_fixed, "u_max": sc.u_max, "speed_max": sc.speed_max,
        "weight_effort": sc.weight_effort, "weight_alpha": sc.weight_alpha,
        "weight_alpha_final": sc.weight_alpha_final,
        "obstacles": sc.obstacles.iter().map(|o| json!({
            "center": o.center, "radius": o.radius, "shape": o.shape(),
        })).collect::<Vec<_>>(),
        "tightening": {"clearance": t.clearance, "speed": t.speed, "actuator": t.actuator},
        "start": {
            "r": rows(&it.r), "v": rows(&it.v), "a": rows(&it.a), "alpha": rows(&it.alpha),
            "phi": tube.0, "omega": tube.1,
        },
    })
}

/// Runs the NLP script with the interpreter of `DTMPC_NLP_PYTHON` (default `python3`).
fn solve_nlp(input: &Value, name: &str) -> Value {
    let dir = std::env::temp_dir().join(format!("dtmpc-nlp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (inp, out) = (
        dir.join(format!("{name}.json")),
        dir.join(format!("{name}-solution.json")),
    );
    std::fs::write(&inp, input.to_string()).unwrap();
    let python = std::env::var("DTMPC_NLP_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("nlp/plan_grid_nlp.py");
    let status = std::process::Command::new(&python)
        .arg(&script)
        .arg(&inp)
        .arg(&out)
        .status()
        .unwrap_or_else(|e| {
            panic!("cannot run {python}: {e} (set DTMPC_NLP_PYTHON to a Python with CasADi)")
        });
    assert!(
        status.success(),
        "{python} {}: {status} (does it have CasADi? pip install casadi)",
        script.display()
    );
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

fn knots(v: &Value, key: &str) -> Vec<Vector3<f64>> {
    v[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| Vector3::from_fn(|i, _| r[i].as_f64().unwrap()))
        .collect()
}

#[test]
#[ignore = "needs Python with CasADi: DTMPC_NLP_PYTHON=<python> cargo test -p dtmpc-tests --test plan_grid_optimum -- --ignored"]
fn the_planner_is_within_one_percent_of_the_nlp_optimum_of_its_basin_on_finer_grids() {
    for intervals in [40, 80, 100] {
        let mut sc = scenario();
        sc.intervals = intervals;
        let mut problem = CollisionProblem::new(&sc).unwrap();
        let (plan, it) = problem.solve(&ScpSettings::default());
        let it = it.unwrap();
        assert_eq!(plan.status, PlanStatus::Solved, "{intervals} intervals");
        assert!(plan.certificate.certified, "{intervals} intervals");
        let tube = |f: fn(&host_planner::plan::OutputPlan) -> &Vec<f64>| -> Vec<Vec<f64>> {
            (0..plan.t.len())
                .map(|k| plan.outputs.iter().map(|o| f(o)[k]).collect())
                .collect()
        };
        let (phi, omega) = (tube(|o| &o.phi), tube(|o| &o.omega));
        let mut input = problem_json(&problem, &it, (&phi, &omega));
        let mut optima = vec![];
        for local in [true, false] {
            input["local"] = json!(local);
            let nlp = solve_nlp(&input, &format!("n{intervals}-{local}"));
            assert_eq!(nlp["success"], json!(true), "IPOPT: {}", nlp["status"]);
            // IPOPT meets bounds to its tolerance (1e-8): the bandwidth clamped into its
            // range, as the planner reads a subproblem's, and the knots made one spline.
            let alpha = knots(&nlp, "alpha")
                .iter()
                .map(|a| a.map(|x| x.clamp(sc.alpha_lo, sc.alpha_hi)))
                .collect();
            let exact = Iterate {
                r: knots(&nlp, "r"),
                v: knots(&nlp, "v"),
                a: knots(&nlp, "a"),
                alpha,
                dt: it.dt,
            }
            .consistent(false);
            let cert = problem
                .certify(&exact)
                .expect("the NLP's knots are one spline");
            assert!(
                cert.margins.hold(),
                "{intervals}: the NLP's optimum is not certified: {:?}",
                cert.margins
            );
            optima.push((nlp["cost"].as_f64().unwrap(), nlp["iterations"].clone()));
        }
        let ((local, local_iterations), (default, default_iterations)) =
            (optima[0].clone(), optima[1].clone());
        println!(
            "{intervals} intervals: planner {:.4} in {} SCP iterations ({:.0} ms); NLP optimum of its basin {local:.4} ({local_iterations} IPOPT iterations): planner {:+.2} %; IPOPT from the plan with its default barrier {default:.4} ({default_iterations} iterations): planner {:+.2} %",
            plan.cost,
            plan.scp_iterations,
            plan.solve_ms,
            100.0 * (plan.cost / local - 1.0),
            100.0 * (plan.cost / default - 1.0),
        );
        assert!(
            plan.scp_iterations <= 8,
            "{intervals}: {}",
            plan.scp_iterations
        );
        assert!(
            plan.cost <= 1.01 * local,
            "{intervals}: {} against the basin's optimum {local}",
            plan.cost
        );
    }
}
