//! Plans a scenario file whatever its problem (thesis Problems 6, 7, 9 and the variants of
//! Chapter 4): the front door of the planner (`harness plan`, `harness run` and `harness reproduce` use it).

use crate::plan::{Constraint, Plan};
use crate::problems::collision::{
    minimum_time, receding_horizon, stitch, CollisionProblem, Proximity,
};
use crate::problems::wing_rock::WingRockProblem;
use crate::scenario::CollisionScenario;
use crate::scenario::{Problem, Scenario};
use crate::scp::ScpSettings;
use crate::Error;
use serde_json::{json, Map, Value};

/// One plan of a receding-horizon run
/// ([`crate::problems::collision::Segment`] without its iterate).
#[derive(Clone, Debug)]
pub struct PlannedSegment {
    /// Start time of the plan on the mission clock (s).
    pub t_start: f64,
    /// Indices (into the scenario's list) of the obstacles known to this plan.
    pub known: Vec<usize>,
    /// The plan (its own clock starts at 0).
    pub plan: Plan,
    /// The knot at which the next plan took over (the last knot if none did).
    pub switch_knot: usize,
}

/// A planned scenario.
#[derive(Clone, Debug)]
pub struct Planned {
    /// The plan (receding horizon: the flown parts of every plan, stitched).
    pub plan: Plan,
    /// Receding horizon: every plan, in order (empty otherwise).
    pub segments: Vec<PlannedSegment>,
    /// Collision: bandwidth and speed near obstacles versus in the open (thesis Figs. 4-1,
    /// 4-4).
    pub proximity: Option<Proximity>,
    /// Problem-specific results for the summary (minimum-time attempts, receding segments).
    pub details: Map<String, Value>,
}

impl Planned {
    /// A plan made elsewhere (e.g. a mission's first plan), without details.
    pub fn of(plan: Plan) -> Self {
        Self {
            plan,
            segments: Vec::new(),
            proximity: None,
            details: Map::new(),
        }
    }

    /// Usable and certified.
    pub fn certified(&self) -> bool {
        self.plan.status.is_usable() && self.plan.certificate.certified
    }

    /// The least certified obstacle margin `‖H(r* − p_c)‖ − r_o − ‖HΩ‖` (collision with
    /// obstacles only; `NaN` when the certificate has no obstacle entry).
    pub fn min_obstacle_margin(&self, sc: &Scenario) -> Option<f64> {
        let c = sc.collision()?;
        (!c.obstacles.is_empty()).then(|| {
            self.plan
                .certificate
                .margins
                .iter()
                .find(|(n, _)| *n == Constraint::Obstacle)
                .map_or(f64::NAN, |(_, m)| *m)
        })
    }

    /// The `summary.json` object of `harness plan` (issue 3's fields and the details).
    pub fn summary(&self, sc: &Scenario) -> Value {
        let plan = &self.plan;
        let mut s = json!({
            "scenario": sc.name,
            "status": plan.status,
            "certified": plan.certificate.certified,
            "scp_iterations": plan.scp_iterations,
            "solves": plan.solves,
            "solve_ms": plan.solve_ms,
            "cost": plan.cost,
            "mean_alpha": plan.mean_alpha(),
            "max_omega": plan.max_omega(),
            "max_velocity_margin_violation": plan.certificate.margins.iter()
                .find(|(n, _)| *n == Constraint::Velocity).map_or(0.0, |(_, m)| (-m).max(0.0)),
            "certificate_margins": plan.certificate.margins,
            "certify_dt": plan.certificate.fine_dt,
            "certified_points": plan.certificate.points,
            "t_final": plan.t.last().copied().unwrap_or(0.0),
        });
        if let Some(m) = self.min_obstacle_margin(sc) {
            s["min_obstacle_margin"] = json!(m);
        }
        if let Some(px) = &self.proximity {
            s["proximity"] = json!({
                "within": px.within,
                "mean_alpha_near": px.mean_alpha_near, "mean_alpha_open": px.mean_alpha_open,
                "mean_speed_near": px.mean_speed_near, "mean_speed_open": px.mean_speed_open,
            });
        }
        if let Some((name, m)) = plan.certificate.binding() {
            s["binding_constraint"] = json!({"name": name, "margin": m});
        }
        if let Some(obj) = s.as_object_mut() {
            obj.extend(self.details.clone());
        }
        s
    }
}

/// Plans `sc` (wing rock: Problem 7; collision: Problem 6, receding horizon when the file
/// has `[collision.receding_horizon]`, minimum time when it has
/// `[collision.minimum_time]`); `log` gets one line per plan or horizon tried. An
/// uncertified plan is returned (with its status), not an error; errors are bad scenarios.
pub fn plan_scenario(
    sc: &Scenario,
    settings: &ScpSettings,
    mut log: impl FnMut(&str),
) -> Result<Planned, Error> {
    let c = match &sc.problem {
        Problem::WingRock(w) => return Ok(Planned::of(WingRockProblem::new(w)?.solve(settings))),
        Problem::Collision(c) => c,
    };
    match c.outputs() {
        1 => plan_collision::<1>(c, settings, &mut log),
        2 => plan_collision::<2>(c, settings, &mut log),
        3 => plan_collision::<3>(c, settings, &mut log),
        m => Err(Error::InvalidInput(format!(
            "1, 2 or 3 position outputs are planned, not {m}"
        ))),
    }
}

/// [`plan_scenario`] for a collision scenario of the drag model in `M` position outputs.
fn plan_collision<const M: usize>(
    c: &CollisionScenario,
    settings: &ScpSettings,
    log: &mut dyn FnMut(&str),
) -> Result<Planned, Error> {
    let planned = Planned::of;
    if c.receding_horizon.is_some() {
        let segments = receding_horizon(&CollisionProblem::<_, M, 1>::drag(c)?, c, settings)?;
        for s in &segments {
            log(&format!(
                "t = {:6.2} s: plan with obstacles {:?}: {:?}, certified {} ({} SCP iterations, {:.0} ms), flown to knot {}",
                s.t_start, s.known, s.plan.status, s.plan.certificate.certified,
                s.plan.scp_iterations, s.plan.solve_ms, s.switch_knot
            ));
        }
        let mut p = planned(
            stitch(&segments)
                .ok_or_else(|| Error::Replan("the receding horizon planned no segment".into()))?,
        );
        p.details
            .insert("replans".into(), json!(segments.len().saturating_sub(1)));
        p.details.insert(
            "segments".into(),
            json!(segments
                .iter()
                .map(|s| json!({
                    "t_start": s.t_start, "known_obstacles": s.known, "status": s.plan.status,
                    "certified": s.plan.certificate.certified,
                    "scp_iterations": s.plan.scp_iterations, "solve_ms": s.plan.solve_ms,
                }))
                .collect::<Vec<_>>()),
        );
        p.segments = segments
            .into_iter()
            .map(|s| PlannedSegment {
                t_start: s.t_start,
                known: s.known,
                plan: s.plan,
                switch_knot: s.switch_knot,
            })
            .collect();
        return Ok(p);
    }
    if c.minimum_time.is_some() {
        let m = minimum_time(CollisionProblem::<_, M, 1>::drag(c)?, settings)?;
        for a in &m.attempts {
            log(&format!(
                "t_f = {:7.3} s: {} ({} SCP iterations, {:.0} ms)",
                a.t_final,
                if a.feasible {
                    "certified plan"
                } else {
                    "no certified plan"
                },
                a.scp_iterations,
                a.solve_ms
            ));
        }
        let proximity = m.iterate.as_ref().map(|it| m.problem.proximity(it, 1.0));
        let mut p = planned(m.plan);
        p.proximity = proximity;
        p.details.insert(
            "minimum_time".into(),
            json!({
                "t_min_feasible": m.t_min_feasible,
                "t_max_infeasible": m.t_max_infeasible,
                "attempts": m.attempts.iter().map(|a| json!({
                    "t_final": a.t_final, "feasible": a.feasible, "status": a.status,
                    "scp_iterations": a.scp_iterations, "solve_ms": a.solve_ms,
                })).collect::<Vec<_>>(),
                "total_solve_ms": m.attempts.iter().map(|a| a.solve_ms).sum::<f64>(),
            }),
        );
        return Ok(p);
    }
    let mut problem = CollisionProblem::<_, M, 1>::drag(c)?;
    let (plan, it) = problem.solve(settings);
    let mut p = planned(plan);
    p.proximity = it.as_ref().map(|it| problem.proximity(it, 1.0));
    Ok(p)
}
