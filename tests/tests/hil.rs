//! Host-in-the-loop ADTMPC end to end (harness `hil`): plant and planner talk to the
//! firmware-core node through frames only.

use harness::hil::missions::{collision_hil, wing_rock_hil, HilOptions, NodeSite};
use harness::hil::HilSummary;
use harness::link::FaultConfig;
use host_planner::scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap()
}

fn collision(noise_over_d: f64, faults: FaultConfig) -> HilSummary {
    let sc = scenario("adtmpc-min-time.toml");
    let opts = HilOptions {
        noise_over_d,
        seed: 3,
        faults,
        record_trace: false,
        clock: harness::hil::Clock::LockStep,
    };
    let s = collision_hil::<3>(
        sc.collision().unwrap(),
        sc.truth_table().unwrap(),
        &opts,
        NodeSite::InProcess,
        |l| eprintln!("{l}"),
    )
    .unwrap()
    .summary;
    eprintln!("{}", serde_json::to_string(&s).unwrap());
    s
}

/// What every run must show: no tube exit, no collision, the truth in every box, no
/// corrupted frame accepted, a command every period.
fn assert_safe(s: &HilSummary) {
    assert_eq!(s.plans[0].outcome, "flown", "{:?}", s.plans);
    assert!(s.final_plan.is_some());
    assert_eq!(s.violations, 0, "tube exits");
    assert_eq!(s.collisions, 0, "collisions, deepest {}", s.max_penetration);
    assert!(s.truth_always_inside);
    assert_eq!(s.accepted_corrupt_frames, 0);
    assert_eq!(s.missing_commands, 0);
}

/// Thesis Fig. 6-2 / Algorithm 3: every flown re-plan arrives no later than the plan it
/// replaced (recursive feasibility), and the mission ends sooner than the first plan said.
fn assert_replans_speed_up(s: &HilSummary) {
    let flown: Vec<_> = s.plans.iter().filter(|p| p.outcome == "flown").collect();
    assert!(flown.len() >= 3, "{:?}", s.plans);
    // Arrivals are sums of f64 times (plan start + horizon); the node's clock counts whole
    // microseconds, so "no later" is decided at that resolution (a re-plan that gains
    // nothing reproduces the flown arrival to ~1e-15 s, either side).
    for p in &flown[1..] {
        assert!(p.t_end <= p.replaced_end + 1e-6, "{p:?}");
    }
    let first = flown[0].t_end;
    let last = flown.last().unwrap().t_end;
    assert!(last < first - 1.0, "{first} -> {last}");
    assert!((s.sim_seconds - last).abs() < 0.01);
}

#[test]
fn adtmpc_collision_without_noise_shrinks_the_box_and_arrives_sooner() {
    let s = collision(0.0, FaultConfig::default());
    assert_safe(&s);
    assert_replans_speed_up(&s);
    assert!(s.reduction_percent[0] > 95.0, "{:?}", s.reduction_percent);
    // The scenario's re-plans are real-time iterations (`replan_iterations = 1`): a plan the
    // budget stopped is refined on its own box, without new bounds; a refinement is flown
    // only if it arrives sooner, and one that does not ends the refinements until new
    // bounds come.
    assert_refinements_gain_or_stop(&s);
}

fn assert_refinements_gain_or_stop(s: &HilSummary) {
    let refinements: Vec<_> = (1..s.plans.len()).filter(|&i| s.plans[i].refines).collect();
    assert!(!refinements.is_empty(), "{:?}", s.plans);
    for i in refinements {
        let p = &s.plans[i];
        let in_flight = s.plans[..i]
            .iter()
            .rev()
            .find(|q| q.outcome == "flown")
            .unwrap();
        assert_eq!(
            (&p.theta_lo, &p.theta_hi),
            (&in_flight.theta_lo, &in_flight.theta_hi)
        );
        assert_eq!(p.replaced_end, in_flight.t_end, "{p:?}");
        if p.outcome.starts_with("no gain") {
            assert!(p.t_end >= p.replaced_end - harness::hil::NO_GAIN, "{p:?}");
            // No refinement follows before a plan on new bounds.
            assert!(
                s.plans.get(i + 1).is_none_or(|q| !q.refines),
                "{:?}",
                s.plans
            );
        } else {
            // Streamed (flown, or refused or missed as any plan may be): it gains.
            assert!(p.t_end < p.replaced_end - harness::hil::NO_GAIN, "{p:?}");
        }
    }
}

#[test]
fn adtmpc_collision_with_noise_at_the_disturbance_bound_shrinks_the_box() {
    let s = collision(1.0, FaultConfig::default());
    assert_safe(&s);
    assert_replans_speed_up(&s);
    assert!(s.reduction_percent[0] > 80.0, "{:?}", s.reduction_percent);
}

#[test]
fn adtmpc_collision_over_a_lossy_corrupting_link_completes_safely() {
    let faults = FaultConfig {
        drop: 0.05,
        corrupt: 0.01,
        seed: 17,
        ..FaultConfig::default()
    };
    let s = collision(1.0, faults);
    assert_safe(&s);
    assert_replans_speed_up(&s);
    assert_refinements_gain_or_stop(&s);
    // Every corrupted frame was rejected (a corruption that creates a delimiter splits the
    // frame: both halves are rejected).
    let corrupted = s.link_down.corrupted + s.link_up.corrupted;
    assert!(s.frames_rejected >= corrupted, "{s:?}");
    assert!(s.link_down.dropped + s.link_up.dropped > 0);
}

#[test]
fn adtmpc_collision_survives_heavy_loss_duplication_and_reordering() {
    let faults = FaultConfig {
        drop: 0.25,
        corrupt: 0.05,
        duplicate: 0.05,
        delay: 0.05,
        max_delay_ticks: 20,
        seed: 23,
    };
    let s = collision(0.5, faults);
    assert_safe(&s);
    assert!(s.retransmissions > 0);
    let corrupted = s.link_down.corrupted + s.link_up.corrupted;
    assert!(corrupted > 0 && s.frames_rejected >= corrupted, "{s:?}");
    assert!(s.replans >= 1, "{:?}", s.plans);
}

#[test]
fn adtmpc_wing_rock_identifies_the_coefficients_and_keeps_the_tube() {
    let sc = scenario("wing-rock-dtmpc.toml");
    let opts = HilOptions {
        noise_over_d: 0.0,
        seed: 5,
        faults: FaultConfig::default(),
        record_trace: false,
        clock: harness::hil::Clock::LockStep,
    };
    let run = wing_rock_hil(
        sc.wing_rock().unwrap(),
        sc.truth_table().unwrap(),
        &opts,
        NodeSite::InProcess,
        |l| eprintln!("{l}"),
    )
    .unwrap();
    let s = &run.summary;
    eprintln!("{}", serde_json::to_string(s).unwrap());
    assert_safe(s);
    assert!(s.replans >= 1);
    // Every plan the node took is kept, switched in order, and the boxes reported over time
    // only shrink.
    assert_eq!(run.plans.len(), s.replans + 1);
    assert!(run.plans.windows(2).all(|p| p[0].from < p[1].from));
    assert!(!s.bounds_history.is_empty());
    assert!(s.bounds_history.windows(2).all(|b| b[0].t <= b[1].t
        && b[1].lo.iter().zip(&b[0].lo).all(|(n, o)| n >= o)
        && b[1].hi.iter().zip(&b[0].hi).all(|(n, o)| n <= o)));
    // Thesis Table 6.4: a1 98.7 %, a2 39.6 %, a3 71.3 %, a4 0 %.
    assert!(s.reduction_percent[0] > 80.0, "{:?}", s.reduction_percent);
    assert!(s.reduction_percent.iter().all(|r| *r >= 0.0));
}

/// A prior box that `f32` cannot hold exactly ([0.1, 0.2]) is planned with its outward
/// `f32` rounding — the box the node holds — so the first plan is made and is certified
/// for a box containing the node's. (It used to be refused.)
#[test]
fn a_box_not_exact_in_f32_is_planned_with_its_outward_rounding() {
    use harness::hil::missions::{with_f32_box, CollisionMission};
    use harness::hil::Mission;
    let sc = scenario("adtmpc-min-time-shrunk.toml")
        .into_collision()
        .unwrap();
    let f = with_f32_box(&sc);
    assert!(f.cd_lo <= sc.cd_lo && sc.cd_hi <= f.cd_hi);
    assert_eq!(f64::from(f.cd_lo as f32), f.cd_lo);
    assert_eq!(f64::from(f.cd_hi as f32), f.cd_hi);
    assert!((f.cd_hi - f.cd_lo) - (sc.cd_hi - sc.cd_lo) < 1e-7);
    let mut m = CollisionMission::new(&sc, Default::default()).unwrap();
    let first = m.first_plan().unwrap();
    assert_eq!(first.theta_lo, vec![f.cd_lo as f32]);
    assert_eq!(first.theta_hi, vec![f.cd_hi as f32]);
}

/// A mission whose planner takes at least `delay` of wall time for each of its next
/// `slow` re-plans (then its own time).
struct SlowPlanner<Mi> {
    inner: Mi,
    delay: std::time::Duration,
    slow: std::cell::Cell<usize>,
}

impl<const M: usize, Mi: harness::hil::Mission<M>> harness::hil::Mission<M> for SlowPlanner<Mi> {
    type Candidate = Mi::Candidate;
    fn kind(&self) -> firmware_core::protocol::ModelKind {
        self.inner.kind()
    }
    fn first_plan(&mut self) -> Result<harness::hil::HostPlan<M>, harness::Error> {
        self.inner.first_plan()
    }
    fn replan_job(
        &self,
        t_earliest: f64,
        lo: &[f32],
        hi: &[f32],
    ) -> Result<Option<harness::hil::ReplanJob<M, Mi::Candidate>>, harness::Error> {
        let left = self.slow.get();
        self.slow.set(left.saturating_sub(1));
        let delay = if left > 0 {
            self.delay
        } else {
            std::time::Duration::ZERO
        };
        Ok(self.inner.replan_job(t_earliest, lo, hi)?.map(|job| {
            Box::new(move || {
                std::thread::sleep(delay);
                job()
            }) as harness::hil::ReplanJob<M, Mi::Candidate>
        }))
    }
    fn adopt(&mut self, c: Mi::Candidate) {
        self.inner.adopt(c)
    }
    fn confirm(&mut self) {
        self.inner.confirm()
    }
    fn reject(&mut self) {
        self.inner.reject()
    }
    fn penetration(&self, y: &nalgebra::SVector<f64, M>) -> Option<f64> {
        self.inner.penetration(y)
    }
    fn describe_candidate(&self) -> String {
        self.inner.describe_candidate()
    }
    fn refinable(&self) -> bool {
        self.inner.refinable()
    }
}

/// Wall clock (issue 14): the loop does not wait for the planner. A re-plan that takes
/// 0.6 s of wall time at 4× speed (2.4 s of mission time, more than the first start knot's
/// lead of 1 s) comes back after its first knot: it is discarded unsent and counted, the
/// node flies on with its plan, and the next re-plan starts from a knot chosen from that
/// measured latency, so it is in time and flown.
#[test]
fn on_the_wall_clock_a_late_re_plan_is_discarded_and_the_next_one_leads_by_its_latency() {
    use harness::hil::missions::{fly_wing_rock, WingRockMission};
    let file = scenario("wing-rock-dtmpc.toml");
    let truth = file.truth_table().unwrap().clone();
    let sc = file.into_wing_rock().unwrap();
    let speed = 4.0;
    let opts = HilOptions {
        noise_over_d: 0.0,
        seed: 5,
        faults: FaultConfig::default(),
        record_trace: false,
        clock: harness::hil::Clock::Wall { speed },
    };
    let delay = std::time::Duration::from_millis(600);
    let mut mission = SlowPlanner {
        inner: WingRockMission::new(&sc, Default::default()).unwrap(),
        delay,
        slow: usize::MAX.into(),
    };
    let s = fly_wing_rock(&mut mission, &sc, &truth, &opts, NodeSite::InProcess, |l| {
        eprintln!("{l}")
    })
    .unwrap();
    eprintln!("{}", serde_json::to_string(&s).unwrap());
    assert_safe(&s);
    assert_eq!((s.clock.as_str(), s.speed), ("wall", Some(speed)));
    assert!(s
        .replan_latency_ms
        .iter()
        .all(|l| *l >= delay.as_secs_f64() * 1e3));
    let send_window = 0.1;
    let missed: Vec<_> = s
        .plans
        .iter()
        .filter(|p| p.outcome.starts_with("missed"))
        .collect();
    assert!(!missed.is_empty(), "{:?}", s.plans);
    assert!(s.missed_switches as usize >= missed.len());
    assert!(missed.iter().all(|p| p.ready_at + send_window > p.t_start));
    let flown: Vec<_> = s.plans[1..]
        .iter()
        .filter(|p| p.outcome == "flown")
        .collect();
    assert!(!flown.is_empty(), "{:?}", s.plans);
    assert!(flown
        .iter()
        .all(|p| p.ready_at + send_window <= p.t_start && p.requested_at < p.ready_at));
    assert_eq!(s.arrivals.len(), s.replans + 1);
}

/// Wall clock: a re-plan on new bounds that misses its knot is asked again, once, from a
/// later knot, when no newer bounds have come (the node reports bounds only when they
/// shrink). Here only the first re-plan is slow (0.4 s of wall time at 4×, 1.6 s of mission
/// time against a first knot 1.1 s ahead): it is missed, and the same box is re-planned at
/// once, from a knot led by the measured latency (2.8 s), and flown. Such a lead keeps a
/// pending plan's segments in the node's buffer while the flown plan streams 8 more behind
/// them: before stop 25 the node never freed the flown ones (`PlanBuffer::consume`), the
/// flown plan ran out, and this run left its tube in 386 periods (1428 with the retry).
#[test]
fn on_the_wall_clock_missed_bounds_are_re_planned_once_more() {
    use harness::hil::missions::{fly_wing_rock, WingRockMission};
    let file = scenario("wing-rock-dtmpc.toml");
    let truth = file.truth_table().unwrap().clone();
    let sc = file.into_wing_rock().unwrap();
    let opts = HilOptions {
        noise_over_d: 0.0,
        seed: 5,
        faults: FaultConfig::default(),
        record_trace: false,
        clock: harness::hil::Clock::Wall { speed: 4.0 },
    };
    let mut mission = SlowPlanner {
        inner: WingRockMission::new(&sc, Default::default()).unwrap(),
        delay: std::time::Duration::from_millis(400),
        slow: 1.into(),
    };
    let s = fly_wing_rock(&mut mission, &sc, &truth, &opts, NodeSite::InProcess, |l| {
        eprintln!("{l}")
    })
    .unwrap();
    assert_safe(&s);
    let plans = &s.plans;
    assert!(plans[1].outcome.starts_with("missed"), "{plans:?}");
    // The next re-plan asks the same box (no newer bounds came during the slow one) and is
    // flown; no box is asked a third time after a miss.
    let next = &plans[2];
    assert_eq!(
        (&next.theta_lo, &next.theta_hi, next.refines),
        (&plans[1].theta_lo, &plans[1].theta_hi, false),
        "{plans:?}"
    );
    assert_eq!(next.outcome, "flown", "{plans:?}");
    assert!(next.requested_at >= plans[1].ready_at);
    for (j, p) in plans.iter().enumerate() {
        let same = |q: &&harness::hil::PlanRecord| {
            !q.refines && q.theta_lo == p.theta_lo && q.theta_hi == p.theta_hi
        };
        assert!(plans[j..].iter().filter(same).count() <= 2, "{plans:?}");
    }
}

/// Issue 27 items 2 and 3, host in the loop: the planar vehicle (two position outputs,
/// `planar-drag.toml`) and the vehicle with an uncertain input gain (`adtmpc-input-gain.toml`,
/// `Δ_B = 0.05`, true gain 0.96) fly their ADTMPC missions safely with re-plans on the
/// identified boxes; and wing rock with `Δ_B = 0.02` and a true gain of 1.015 (the bandwidth
/// planner and its mission with an uncertain gain).
#[test]
fn the_planar_vehicle_and_uncertain_input_gains_fly_adtmpc_safely() {
    let opts = HilOptions {
        noise_over_d: 0.5,
        seed: 3,
        faults: FaultConfig::default(),
        record_trace: false,
        clock: harness::hil::Clock::LockStep,
    };
    for name in ["planar-drag.toml", "adtmpc-input-gain.toml"] {
        let sc = scenario(name);
        let run =
            harness::hil::missions::scenario_hil(&sc, &opts, NodeSite::InProcess, |_| {}).unwrap();
        let s = &run.summary;
        eprintln!("{name}: {}", serde_json::to_string(s).unwrap());
        assert_safe(s);
        assert!(s.replans >= 1, "{name}: {:?}", s.plans);
        let flown: Vec<_> = s.plans.iter().filter(|p| p.outcome == "flown").collect();
        for p in &flown[1..] {
            assert!(p.t_end <= p.replaced_end + 1e-6, "{name}: {p:?}");
        }
    }
    let mut sc = scenario("wing-rock-dtmpc.toml");
    if let host_planner::scenario::Problem::WingRock(w) = &mut sc.problem {
        w.input_gain_bound = 0.02;
    }
    if let Some(t) = sc.truth.as_mut() {
        t.input_gain = Some(1.015);
    }
    let run = wing_rock_hil(
        sc.wing_rock().unwrap(),
        sc.truth_table().unwrap(),
        &opts,
        NodeSite::InProcess,
        |_| {},
    )
    .unwrap();
    eprintln!(
        "wing rock, Δ_B = 0.02: {}",
        serde_json::to_string(&run.summary).unwrap()
    );
    assert_safe(&run.summary);
    assert!(run.summary.replans >= 1);
    assert!(run
        .plans
        .iter()
        .all(|p| p.plan.model.input_gain == vec![vec![0.02]]));
}
