//! The thesis's experiments (harness `reproduce`), small enough for CI.

use host_planner::scenario::Scenario;

/// Table 4.2: on the same reference and the same disturbance, the DTMPC-optimised bandwidth
/// needs less closed-loop effort than the static α_max, and neither flight leaves its tube.
#[test]
fn optimised_bandwidth_needs_less_effort_than_static_alpha_max() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-dtmpc.toml");
    let sc = Scenario::load(&path).unwrap().into_collision().unwrap();
    let t = harness::experiments::table_4_2(&sc, 24, 7).unwrap();
    assert_eq!(t.runs_with_violations, 0);
    assert_eq!(t.runs_optimised_lower, t.runs, "{:?}", t.per_run);
    assert!(t.reduction_percent > 0.0);
    assert!(t.plan_mean_alpha < t.alpha_max);
}

/// A campaign split into shards and merged is the campaign run whole: the same runs, the
/// same results (each run draws from its own stream); a run in two shards is refused.
#[test]
fn sharded_campaign_merges_into_the_whole_campaign() {
    use harness::experiments::{collision_campaign, PlanCampaign, Shard};
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-dtmpc.toml");
    let sc = Scenario::load(&path).unwrap().into_collision().unwrap();
    let whole = collision_campaign("c", &sc, 12, 5, Shard { index: 0, count: 1 }, &|| {}).unwrap();
    let parts: Vec<PlanCampaign> = (0..3)
        .map(|i| collision_campaign("c", &sc, 12, 5, Shard { index: i, count: 3 }, &|| {}).unwrap())
        .collect();
    let merged = PlanCampaign::merge(parts.clone()).unwrap();
    assert!(merged.complete());
    assert_eq!(merged.per_run, whole.per_run);
    assert_eq!(merged.runs_with_violations, 0);
    assert!(PlanCampaign::merge(vec![parts[0].clone(), parts[0].clone()]).is_err());
}

/// The wing-rock campaign: every run stays in the tube (true coefficients anywhere in Θ,
/// adversarial disturbances among them), and shards merge into the whole campaign.
#[test]
fn wing_rock_campaign_stays_in_the_tube_and_shards_merge() {
    use harness::experiments::{wing_rock_campaign, PlanCampaign, Shard};
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/wing-rock-dtmpc.toml");
    let sc = Scenario::load(&path).unwrap().into_wing_rock().unwrap();
    let whole = wing_rock_campaign("w", &sc, 40, 9, Shard { index: 0, count: 1 }, &|| {}).unwrap();
    assert_eq!(whole.runs_with_violations, 0, "{:?}", whole.per_run);
    assert!(whole.adversarial_runs > 0);
    assert!(whole.max_s_over_phi <= 1.0 && whole.max_err_over_omega <= 1.0);
    assert!(whole
        .per_run
        .iter()
        .all(|r| sc.theta_lo[0] <= r.parameter && r.parameter <= sc.theta_hi[0]));
    let parts: Vec<PlanCampaign> = (0..2)
        .map(|i| wing_rock_campaign("w", &sc, 40, 9, Shard { index: i, count: 2 }, &|| {}).unwrap())
        .collect();
    assert_eq!(PlanCampaign::merge(parts).unwrap().per_run, whole.per_run);
}

/// The top view draws every obstacle, every tube cross-section and every reference segment.
#[test]
fn top_view_draws_obstacles_tube_sections_and_reference() {
    use host_planner::plan::{Certificate, OutputPlan, Plan, PlanModel, PlanStatus};
    let n = 5;
    let axis = |y: Vec<f64>, v: f64| OutputPlan {
        y,
        ydot: vec![v; n],
        alpha: vec![2.0; n],
        omega: vec![0.1; n],
        ..OutputPlan::default()
    };
    let plan = Plan {
        t: (0..n).map(|k| k as f64).collect(),
        outputs: vec![
            axis(vec![0.0; n], 0.0),
            axis((0..n).map(|k| k as f64).collect(), 1.0),
            axis(vec![1.0; n], 0.0),
        ],
        model: PlanModel::default(),
        phi0: vec![0.3; 3],
        omega0: vec![0.1; 3],
        status: PlanStatus::Solved,
        scp_iterations: 1,
        solves: Default::default(),
        solve_ms: 0.0,
        cost: 0.0,
        certificate: Certificate::default(),
    };
    let obstacles = vec![
        host_planner::scenario::Obstacle {
            center: vec![1.0, 2.0, 0.0],
            radius: 0.5,
            shape: Some(vec![1.0, 1.0, 0.0]),
        },
        host_planner::scenario::Obstacle {
            center: vec![-1.0, 3.0, 0.0],
            radius: 0.4,
            shape: Some(vec![1.0, 1.0, 0.0]),
        },
    ];
    let stem = std::env::temp_dir().join("dtmpc-top-view-test");
    let written = harness::report::plots::plan_top_view(
        &plan,
        &obstacles,
        harness::report::plots::Colouring::Speed,
        "t",
        &stem,
    )
    .unwrap();
    assert_eq!(written.len(), 2);
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    assert_eq!(svg.matches("<polygon").count(), obstacles.len());
    // Tube cross-sections: black circles of 73 points; the reference: n − 1 coloured
    // segments of width 3 (the axes and ticks are black and not 73 points long).
    let polylines: Vec<&str> = svg.split("<polyline").skip(1).collect();
    let circles = polylines
        .iter()
        .filter(|p| p.contains("stroke=\"#000000\"") && p.matches(',').count() == 73)
        .count();
    assert_eq!(circles, n);
    let reference = polylines
        .iter()
        .filter(|p| !p.contains("stroke=\"#000000\"") && p.contains("stroke-width=\"3\""))
        .count();
    assert_eq!(reference, n - 1);
    // The PNG is a real image of the figure's size.
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let width = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
    assert_eq!(width, 420);
}

/// `harness reproduce` items write their figure (SVG and a real PNG), CSV and JSON, and the
/// numbers show what the thesis's figures show: with α_lo the wing-rock tube breaks the
/// requirement, with α_hi and with the optimised α(t) it holds (Fig. 4-8); the optimised
/// bandwidth is higher at large roll angles (Fig. 4-7); C_d identification is sound at every
/// noise level, converges without noise and loosens with noise (Figs. 6-3 to 6-7).
#[test]
fn reproduce_items_write_their_files_and_show_the_thesis_properties() {
    use harness::experiments::reproduce::{reproduce, Context};
    let out = std::env::temp_dir().join(format!("dtmpc-reproduce-{}", std::process::id()));
    let mut ctx = Context::new(&out, 10, 7);
    let mut lines = Vec::new();
    let mut say = |l: &str| lines.push(l.to_string());
    let f48 = reproduce(&mut ctx, "fig-4-8", &mut say).unwrap();
    assert!(f48.ok);
    let tubes = &f48.summary["tubes"];
    assert_eq!(tubes["α = α_lo"]["meets_omega_max"], false);
    assert_eq!(tubes["α = α_hi"]["meets_omega_max"], true);
    assert_eq!(tubes["optimised α(t)"]["meets_omega_max"], true);
    let f47 = reproduce(&mut ctx, "fig-4-7", &mut say).unwrap();
    assert!(
        f47.summary["mean_alpha_large_roll"].as_f64().unwrap()
            > f47.summary["mean_alpha_small_roll"].as_f64().unwrap()
    );
    for o in [&f48, &f47] {
        for ext in ["svg", "png", "csv", "json"] {
            assert!(o
                .files
                .iter()
                .any(|f| f.extension().is_some_and(|e| e == ext)));
        }
        for f in &o.files {
            assert!(std::fs::metadata(f).unwrap().len() > 100, "{}", f.display());
        }
        let png = o
            .files
            .iter()
            .find(|f| f.extension().is_some_and(|e| e == "png"));
        let bytes = std::fs::read(png.unwrap()).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    }
    let mut reductions = Vec::new();
    for id in ["fig-6-3", "fig-6-4", "fig-6-5", "fig-6-6", "fig-6-7"] {
        let o = reproduce(&mut ctx, id, &mut say).unwrap();
        assert!(o.ok, "{id}: {}", o.summary);
        let (lo, hi) = (
            o.summary["cd_lo"].as_f64().unwrap(),
            o.summary["cd_hi"].as_f64().unwrap(),
        );
        assert!(lo <= 0.15 && 0.15 <= hi, "{id}: [{lo}, {hi}]");
        reductions.push(o.summary["reduction_percent"].as_f64().unwrap());
    }
    assert!(reductions[0] > 99.0, "{reductions:?}");
    assert!(reductions[4] < reductions[0], "{reductions:?}");
    let t62 = reproduce(&mut ctx, "table-6.2", &mut say).unwrap();
    assert_eq!(t62.summary.as_array().unwrap().len(), 5);
    assert!(reproduce(&mut ctx, "fig-9-9", &mut say).is_err());
    let _ = std::fs::remove_dir_all(&out);
}

/// `harness run`: a DTMPC scenario is planned, flown host in the loop and reported with its
/// trace, boxes and figures; the constant-bound variant has no certified plan, is reported
/// with its status, and nothing is flown.
#[test]
fn run_flies_a_certified_plan_and_reports_an_infeasible_one() {
    use harness::experiments::mission_run::run_scenario;
    use host_planner::scenario::Scenario;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let out = std::env::temp_dir().join(format!("dtmpc-run-{}", std::process::id()));
    let sc = Scenario::load(&dir.join("collision-dtmpc.toml")).unwrap();
    let r = run_scenario(&sc, &sc.flight, &out.join("dtmpc"), &mut |_| {}).unwrap();
    assert!(r.ok, "{}", r.summary);
    assert_eq!(r.summary["flown"], true);
    assert_eq!(r.summary["mission"], "fixed-plan");
    assert_eq!(r.summary["flight"]["violations"], 0);
    assert_eq!(r.summary["flight"]["collisions"], 0);
    assert_eq!(r.summary["plan"]["certified"], true);
    let trace = std::fs::read_to_string(out.join("dtmpc/trace.csv")).unwrap();
    // 20 s at 500 Hz, one row per control period, and a header.
    assert!(trace.lines().count() > 9_900, "{}", trace.lines().count());
    assert!(trace.starts_with("t,y_x,y_y,y_z,ydot_x"));
    for f in [
        "plan.csv",
        "bounds.csv",
        "summary.json",
        "top-view.png",
        "top-view.svg",
        "flight.png",
    ] {
        assert!(out.join("dtmpc").join(f).exists(), "{f}");
    }

    let sc = Scenario::load(&dir.join("collision-constant-bound.toml")).unwrap();
    let r = run_scenario(&sc, &sc.flight, &out.join("constant"), &mut |_| {}).unwrap();
    assert!(!r.ok);
    assert_eq!(r.summary["flown"], false);
    assert_eq!(r.summary["plan"]["certified"], false);
    assert_eq!(r.summary["plan"]["status"]["kind"], "infeasible");
    assert!(r.summary["plan"]["status"]["binding"]
        .as_str()
        .is_some_and(|b| !b.is_empty()));
    assert!(!out.join("constant/trace.csv").exists());
    let _ = std::fs::remove_dir_all(&out);
}
