//! One closed-loop flight of a scenario file's plan (`harness fly`, and the Python
//! package's `fly`): the plan's reference and `α(t)` flown by the firmware core in `f32` or
//! `f64` against the true plant, with a chosen disturbance, sensor noise and seed, the
//! tube checked on the fine grid ([`crate::sim::closed_loop`], SPEC §3) and SMID running on
//! the node's schedule. The result is the run's summary and its trace, one row per logged
//! control period.

use crate::experiments::montecarlo::FloatKind;
use crate::sim::closed_loop::{run, LogRow, LoopConfig, RunSummary, Scenario};
use crate::sim::disturbance::{Disturbance, DisturbanceKind};
use crate::sim::plant::DragPlant;
use crate::sim::scenarios::{drag_timing, wing_rock_plan_flight};
use crate::sim::sensor::{AccelSensor, NoiseMode};
use crate::Error;
use firmware_core::model::OutputState;
use firmware_core::models::Drag;
use firmware_core::Real;
use host_planner::plan::Plan;
use host_planner::problems::collision::CollisionProblem;
use host_planner::problems::wing_rock::WingRockProblem;
use host_planner::scenario::{CollisionScenario, Problem, WingRockScenario};
use host_planner::trajectory::{BandwidthProfile, CubicSpline, Trajectory};
use nalgebra::{SMatrix, SVector, Vector1};
use serde::Serialize;

/// The conditions of a flight.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightSpec {
    /// The firmware core's float type.
    pub float: FloatKind,
    /// The disturbance (each output its own realisation, bound `D` of the scenario).
    pub disturbance: DisturbanceKind,
    /// Accelerometer noise bound as a multiple of `D` (uniform in `±N`).
    pub noise_over_d: f64,
    /// Seed of the disturbance and the sensor noise.
    pub seed: u64,
    /// The true parameters `θ*` (`None`: the scenario's `[truth]`).
    pub truth: Option<Vec<f64>>,
    /// Log every control period (`false`: the problem's default logging rate).
    pub every_period: bool,
}

impl Default for FlightSpec {
    /// `f32`, a 0.5 Hz sinusoid reaching `±D` (thesis Figs. 6-1, 6-9), no noise, seed 0, the
    /// scenario's truth, the default logging rate.
    fn default() -> Self {
        Self {
            float: FloatKind::F32,
            disturbance: DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
            noise_over_d: 0.0,
            seed: 0,
            truth: None,
            every_period: false,
        }
    }
}

/// A flight's trace: per logged control period, each quantity as a row-major
/// `rows × outputs` (or `rows × params`) table.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Trace {
    /// Logged periods.
    pub rows: usize,
    /// Outputs `m`.
    pub outputs: usize,
    /// Parameters `p`.
    pub params: usize,
    /// Times (s).
    pub t: Vec<f64>,
    /// `y`.
    pub y: Vec<f64>,
    /// `ẏ`.
    pub ydot: Vec<f64>,
    /// The reference `y*`.
    pub yref: Vec<f64>,
    /// The reference `ẏ*`.
    pub ydotref: Vec<f64>,
    /// The command `u`.
    pub u: Vec<f64>,
    /// The sliding variable `s` (SPEC §2).
    pub s: Vec<f64>,
    /// `Φ` (the firmware's tube, SPEC §3).
    pub phi: Vec<f64>,
    /// `Ω`.
    pub omega: Vec<f64>,
    /// `α`.
    pub alpha: Vec<f64>,
    /// The disturbance `d`.
    pub d: Vec<f64>,
    /// The accelerometer's reading at `t` (with the previous period's command; what SMID
    /// got).
    pub accel: Vec<f64>,
    /// SMID box lower corner (`rows × params`).
    pub theta_lo: Vec<f64>,
    /// SMID box upper corner (`rows × params`).
    pub theta_hi: Vec<f64>,
}

impl Trace {
    fn push<const M: usize, const P: usize>(&mut self, r: &LogRow<M, P>) {
        self.rows += 1;
        self.outputs = M;
        self.params = P;
        self.t.push(r.t);
        let per_output = [
            (&mut self.y, &r.x.y),
            (&mut self.ydot, &r.x.ydot),
            (&mut self.yref, &r.r.y),
            (&mut self.ydotref, &r.r.ydot),
            (&mut self.u, &r.u),
            (&mut self.s, &r.s),
            (&mut self.phi, &r.phi),
            (&mut self.omega, &r.omega),
            (&mut self.alpha, &r.alpha),
            (&mut self.d, &r.d),
            (&mut self.accel, &r.accel_measured),
        ];
        for (column, v) in per_output {
            column.extend(v.iter());
        }
        self.theta_lo.extend(r.theta_lo.iter());
        self.theta_hi.extend(r.theta_hi.iter());
    }
}

/// What a flight showed: the runner's summary (fine-grid violations, worst ratios, SMID)
/// and the trace.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightRecord {
    /// The run's summary.
    pub summary: RunSummary,
    /// The trace.
    pub trace: Trace,
}

/// Flies `plan` (a certified plan of `sc`'s problem, [`host_planner::planning::plan_scenario`])
/// closed loop under `spec`.
pub fn fly_plan(
    sc: &host_planner::scenario::Scenario,
    plan: &Plan,
    spec: &FlightSpec,
) -> Result<FlightRecord, Error> {
    if !(plan.status.is_usable() && plan.certificate.certified) {
        return Err(Error::no_certified_plan("plan to fly", &plan.status));
    }
    let truth = match &spec.truth {
        Some(t) => t.clone(),
        None => sc.truth()?.to_vec(),
    };
    // The true input gain `b` (`B = bI`): the scenario's `[truth]`, else known (`b = 1`).
    let gain = sc.input_gain_truth();
    spec.disturbance.check()?;
    if !(spec.noise_over_d.is_finite() && spec.noise_over_d >= 0.0) {
        return Err(Error::Invalid(format!(
            "noise_over_d must be a finite number >= 0, not {}",
            spec.noise_over_d
        )));
    }
    match &sc.problem {
        Problem::Collision(c) => match c.outputs() {
            1 => fly_collision::<1>(c, plan, (&truth, gain), spec),
            2 => fly_collision::<2>(c, plan, (&truth, gain), spec),
            3 => fly_collision::<3>(c, plan, (&truth, gain), spec),
            m => Err(Error::Invalid(format!("{m} position outputs"))),
        },
        Problem::WingRock(w) => fly_wing_rock(w, plan, &truth, spec),
    }
}

fn fly_collision<const M: usize>(
    sc: &CollisionScenario,
    plan: &Plan,
    (truth, gain): (&[f64], f64),
    spec: &FlightSpec,
) -> Result<FlightRecord, Error> {
    let &[drag] = truth else {
        return Err(Error::Invalid(format!(
            "the drag truth is [C_d], not {truth:?}"
        )));
    };
    let problem = CollisionProblem::<_, M, 1>::drag(sc)?;
    let theta = &problem.uncertainty().theta;
    host_planner::scenario::Truth {
        theta: truth.to_vec(),
        input_gain: None,
    }
    .check(theta.lo().as_slice(), theta.hi().as_slice())?;
    // Checks the plan has M outputs with a value at every knot before reading them.
    let alpha = plan.bandwidth_profile::<M>()?;
    if plan.outputs.iter().any(|o| {
        [&o.y, &o.ydot, &o.yddot]
            .iter()
            .any(|v| v.len() != plan.t.len())
    }) {
        return Err(Error::Invalid(
            "the plan lacks y, ydot or yddot at some knot".into(),
        ));
    }
    let knots = |f: fn(&host_planner::plan::OutputPlan) -> &Vec<f64>| {
        (0..plan.t.len())
            .map(|k| SVector::<f64, M>::from_fn(|i, _| f(&plan.outputs[i])[k]))
            .collect::<Vec<_>>()
    };
    let reference = CubicSpline::new(
        plan.t.clone(),
        knots(|o| &o.y),
        knots(|o| &o.ydot),
        knots(|o| &o.yddot),
    )?;
    let horizon = plan.t.last().copied().unwrap_or(0.0);
    let mut cfg = drag_timing(horizon);
    if spec.every_period {
        cfg.log_every = 1;
    }
    let r0 = Trajectory::sample(&reference, 0.0);
    let d = SVector::<f64, M>::repeat(sc.disturbance_bound);
    let (disturbance, sensor, x0) = (
        Disturbance::new(spec.disturbance, d, horizon + 1.0, spec.seed),
        AccelSensor::new(d * spec.noise_over_d, NoiseMode::Uniform, spec.seed),
        OutputState::new(r0.y, r0.ydot),
    );
    let path = (reference, Box::new(alpha) as Box<dyn BandwidthProfile<M>>);
    Ok(match spec.float {
        FloatKind::F32 => record::<f32, M, 1, _, _>(
            drag_flight(&problem, path, (drag, gain), disturbance, sensor, x0)?,
            &cfg,
        ),
        FloatKind::F64 => record::<f64, M, 1, _, _>(
            drag_flight(&problem, path, (drag, gain), disturbance, sensor, x0)?,
            &cfg,
        ),
    })
}

/// The closed loop of the drag plant (true `C_d` and true input gain `b`, `B = bI`, of
/// `(drag, gain)`) flying `(reference, alpha)` from `x0`, with the problem's own
/// uncertainty (its `Δ_B` included), gains, bandwidth limits and initial tube, and the
/// firmware's drag model in `T` (the flight's float type).
pub(crate) fn drag_flight<T: Real, const M: usize>(
    problem: &CollisionProblem<Drag<f64, M>, M, 1>,
    (reference, alpha): (CubicSpline<M>, Box<dyn BandwidthProfile<M>>),
    (drag, gain): (f64, f64),
    disturbance: Disturbance<M>,
    sensor: AccelSensor<M>,
    x0: OutputState<f64, M>,
) -> Result<Scenario<M, 1, Drag<T, M>, DragPlant<M>>, Error> {
    let gravity = problem.model().gravity;
    Ok(Scenario {
        model: Drag::new(gravity.map(T::lit)),
        plant: DragPlant {
            drag,
            gravity,
            input_gain: SMatrix::identity() * gain,
        },
        true_theta: Vector1::new(drag),
        uncertainty: *problem.uncertainty(),
        gains: *problem.gains(),
        reference: Box::new(reference),
        alpha,
        alpha_limits: problem.limits()?,
        disturbance,
        sensor,
        x0,
        tube0: problem.tube0(),
    })
}

fn fly_wing_rock(
    sc: &WingRockScenario,
    plan: &Plan,
    truth: &[f64],
    spec: &FlightSpec,
) -> Result<FlightRecord, Error> {
    let coefficients: [f64; 4] = truth.try_into().map_err(|_| {
        Error::Invalid(format!(
            "the wing-rock truth is [a1, a2, a3, a4], not {truth:?}"
        ))
    })?;
    let problem = WingRockProblem::new(sc)?;
    host_planner::scenario::Truth {
        theta: truth.to_vec(),
        input_gain: None,
    }
    .check(&sc.theta_lo, &sc.theta_hi)?;
    let (mut scenario, mut cfg) = wing_rock_plan_flight(
        &problem,
        plan,
        coefficients,
        spec.disturbance,
        0.0,
        spec.seed,
    )?;
    let d = Vector1::new(sc.disturbance_bound);
    scenario.sensor = AccelSensor::new(d * spec.noise_over_d, NoiseMode::Uniform, spec.seed);
    if spec.every_period {
        cfg.log_every = 1;
    }
    Ok(match spec.float {
        FloatKind::F32 => record::<f32, 1, 4, _, _>(scenario, &cfg),
        FloatKind::F64 => record::<f64, 1, 4, _, _>(scenario, &cfg),
    })
}

fn record<T: Real, const M: usize, const P: usize, Mo, Pl>(
    scenario: Scenario<M, P, Mo, Pl>,
    cfg: &LoopConfig,
) -> FlightRecord
where
    Mo: firmware_core::model::Model<T, M, P>,
    Pl: crate::sim::plant::Plant<M>,
{
    let mut trace = Trace::default();
    let summary = run::<T, M, P, _, _>(scenario, cfg, |row| trace.push(&row));
    trace.outputs = M;
    trace.params = P;
    FlightRecord { summary, trace }
}

/// The trace as the rows of `harness fly`'s `trace.csv` (full precision): the columns `t`,
/// then per output `y, ydot, yref, ydotref, u, s, Phi, Omega, alpha, d` and the measured
/// acceleration `accel`, then per parameter `theta_lo, theta_hi`.
pub fn trace_rows(trace: &Trace) -> (Vec<String>, Vec<Vec<f64>>) {
    let (m, p) = (trace.outputs, trace.params);
    let mut header = vec!["t".to_string()];
    let names = [
        "y", "ydot", "yref", "ydotref", "u", "s", "Phi", "Omega", "alpha", "d", "accel",
    ];
    for i in 0..m {
        header.extend(names.iter().map(|n| format!("{n}{i}")));
    }
    for j in 0..p {
        header.push(format!("theta_lo{j}"));
        header.push(format!("theta_hi{j}"));
    }
    let columns = [
        &trace.y,
        &trace.ydot,
        &trace.yref,
        &trace.ydotref,
        &trace.u,
        &trace.s,
        &trace.phi,
        &trace.omega,
        &trace.alpha,
        &trace.d,
        &trace.accel,
    ];
    let rows = (0..trace.rows)
        .map(|k| {
            let mut row = vec![trace.t[k]];
            for i in 0..m {
                row.extend(columns.iter().map(|c| c[k * m + i]));
            }
            for j in 0..p {
                row.push(trace.theta_lo[k * p + j]);
                row.push(trace.theta_hi[k * p + j]);
            }
            row
        })
        .collect();
    (header, rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use host_planner::planning::plan_scenario;
    use host_planner::scp::ScpSettings;

    fn shipped(name: &str) -> host_planner::scenario::Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios")
            .join(name);
        host_planner::scenario::Scenario::load(&path).unwrap()
    }

    #[test]
    fn a_plan_of_another_problem_or_a_bad_condition_is_refused_not_flown() {
        let wing_rock = shipped("wing-rock-dtmpc.toml");
        let plan = plan_scenario(&wing_rock, &ScpSettings::default(), |_| {})
            .unwrap()
            .plan;
        let collision = shipped("collision-dtmpc.toml");
        let spec = FlightSpec::default();
        let e = fly_plan(&collision, &plan, &spec).unwrap_err();
        assert!(e.to_string().contains("outputs"), "{e}");
        let bad = [
            FlightSpec {
                noise_over_d: f64::NAN,
                ..FlightSpec::default()
            },
            FlightSpec {
                truth: Some(vec![0.0; 4]),
                ..FlightSpec::default()
            },
            FlightSpec {
                disturbance: DisturbanceKind::BangBang { mean_switch_s: 0.0 },
                ..FlightSpec::default()
            },
        ];
        for spec in bad {
            assert!(fly_plan(&wing_rock, &plan, &spec).is_err(), "{spec:?}");
        }
        let ok = fly_plan(&wing_rock, &plan, &FlightSpec::default()).unwrap();
        assert_eq!(ok.summary.violations, 0);
        assert_eq!(ok.trace.rows * ok.trace.outputs, ok.trace.y.len());
    }
}
