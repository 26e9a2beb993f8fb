//! The thesis's experiments (harness `reproduce`), small enough for CI.

use host_planner::scenario::Scenario;

/// Table 4.2: on the same reference and the same disturbance, the DTMPC-optimised bandwidth
/// needs less closed-loop effort than the static α_max, and neither flight leaves its tube.
#[test]
fn optimised_bandwidth_needs_less_effort_than_static_alpha_max() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/collision-dtmpc.toml");
    let sc = Scenario::load(&path).unwrap().collision.unwrap();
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
    let sc = Scenario::load(&path).unwrap().collision.unwrap();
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
        solve_ms: 0.0,
        cost: 0.0,
        certificate: Certificate::default(),
    };
    let obstacles = vec![
        host_planner::scenario::Obstacle {
            center: [1.0, 2.0, 0.0],
            radius: 0.5,
            shape: [1.0, 1.0, 0.0],
        },
        host_planner::scenario::Obstacle {
            center: [-1.0, 3.0, 0.0],
            radius: 0.4,
            shape: [1.0, 1.0, 0.0],
        },
    ];
    let path = std::env::temp_dir().join("dtmpc-top-view-test.svg");
    harness::plots::plan_top_view(
        &plan,
        &obstacles,
        harness::plots::Colouring::Speed,
        "t",
        &path,
    )
    .unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert_eq!(svg.matches("<polygon").count(), obstacles.len());
    // Coloured polylines: n tube sections (width 1) and n − 1 reference segments (width 3);
    // the axes and ticks are black.
    let coloured: Vec<&str> = svg
        .split("<polyline")
        .skip(1)
        .filter(|p| !p.contains("stroke=\"#000000\""))
        .collect();
    assert_eq!(
        coloured
            .iter()
            .filter(|p| p.contains("stroke-width=\"1\""))
            .count(),
        n
    );
    assert_eq!(
        coloured
            .iter()
            .filter(|p| p.contains("stroke-width=\"3\""))
            .count(),
        n - 1
    );
}
