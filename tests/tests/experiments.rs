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
