//! The adaptive missions the host-in-the-loop runner flies ([`crate::hil::Mission`]):
//! ADTMPC collision avoidance (thesis Problem 9 re-solved as SMID shrinks the `C_d` box) and
//! ADTMPC wing rock (Problem 10: the bandwidth re-optimised with the identified box).

use crate::hil::{HostPlan, Mission, ReplanJob};
use crate::Error;
use firmware_core::model::Model;
use firmware_core::model::ParamBox;
use firmware_core::models::Drag;
use firmware_core::models::WingRock;
use firmware_core::protocol::ModelKind;
use host_planner::plan::{Plan, PlanStatus};
use host_planner::problems::bandwidth::{BandwidthProblem, BandwidthSpec};
use host_planner::problems::collision::{
    adaptive_replan, minimum_time, CollisionProblem, MinimumTimePlan,
};
use host_planner::problems::trajectory_model::TrajectoryModel;
use host_planner::problems::wing_rock::WingRockProblem;
use host_planner::scenario::{CollisionScenario, Obstacle, Truth, WingRockScenario};
use host_planner::scp::ScpSettings;
use host_planner::trajectory::{MinJerkSteps, Trajectory};
use nalgebra::SVector;

fn usable(p: &Plan) -> bool {
    p.status.is_usable() && p.certificate.certified
}

/// Knots `k..` of a plan as a [`HostPlan`] starting at mission time `t0`.
fn host_plan<const M: usize>(
    p: &Plan,
    k: usize,
    t0: f64,
    theta_lo: &[f32],
    theta_hi: &[f32],
) -> HostPlan<M> {
    let pick = |f: fn(&host_planner::plan::OutputPlan) -> &Vec<f64>| -> Vec<[f64; M]> {
        (k..p.t.len())
            .map(|j| std::array::from_fn(|i| f(&p.outputs[i])[j]))
            .collect()
    };
    let dt = if p.t.len() > 1 {
        (p.t[p.t.len() - 1] - p.t[0]) / (p.t.len() - 1) as f64
    } else {
        0.0
    };
    HostPlan {
        t0,
        dt,
        y: pick(|o| &o.y),
        ydot: pick(|o| &o.ydot),
        alpha: pick(|o| &o.alpha),
        theta_lo: theta_lo.to_vec(),
        theta_hi: theta_hi.to_vec(),
        phi0: std::array::from_fn(|i| p.outputs[i].phi[k]),
        omega0: std::array::from_fn(|i| p.outputs[i].omega[k]),
        solve_ms: p.solve_ms,
    }
}

/// A box in `f32` that contains `[lo, hi]` (each corner rounded outward).
fn outward(lo: &[f64], hi: &[f64]) -> (Vec<f32>, Vec<f32>) {
    let down = |d: &f64| {
        let f = *d as f32;
        if f64::from(f) > *d {
            f.next_down()
        } else {
            f
        }
    };
    let up = |d: &f64| {
        let f = *d as f32;
        if f64::from(f) < *d {
            f.next_up()
        } else {
            f
        }
    };
    (lo.iter().map(down).collect(), hi.iter().map(up).collect())
}

/// `sc` with its `C_d` box rounded outward and its `Δ_B` rounded up to `f32` values: what
/// the node can hold exactly, so a plan made with it is certified for the uncertainty the
/// node flies with.
pub fn with_f32_box(sc: &CollisionScenario) -> CollisionScenario {
    let (lo, hi) = outward(&[sc.cd_lo], &[sc.cd_hi]);
    let (_, gain) = outward(&[], &[sc.input_gain_bound]);
    let mut s = sc.clone();
    s.cd_lo = lo.first().map_or(sc.cd_lo, |v| f64::from(*v));
    s.cd_hi = hi.first().map_or(sc.cd_hi, |v| f64::from(*v));
    s.input_gain_bound = gain.first().map_or(sc.input_gain_bound, |v| f64::from(*v));
    s
}

/// How far inside the nearest obstacle `y` is (`None` when clear).
fn penetration<const M: usize>(obstacles: &[Obstacle], y: &SVector<f64, M>) -> Option<f64> {
    let d = obstacles
        .iter()
        .map(|o| o.surface_distance(y.as_slice()))
        .fold(f64::INFINITY, f64::min);
    (d < 0.0).then_some(-d)
}

/// How the drag node in `M` outputs announces itself: [`ModelKind::Drag3d`] with three
/// outputs, else a user model ([`firmware_core::presets::drag_model_id`]).
fn drag_kind<const M: usize>() -> (ModelKind, u16) {
    let c = firmware_core::presets::drag_adtmpc::<f32, M>(0.0);
    c.map_or(
        (ModelKind::User, firmware_core::presets::drag_model_id(M)),
        |c| (c.kind, c.model_id),
    )
}

/// DTMPC: one certified collision plan flown as it is (no re-plans; the node's SMID still
/// runs and reports, and the host logs the boxes).
pub struct FixedPlanMission<const M: usize = 3> {
    plan: Plan,
    obstacles: Vec<Obstacle>,
    theta: (Vec<f32>, Vec<f32>),
    flown: Vec<FlownPlan>,
}

impl<const M: usize> FixedPlanMission<M> {
    /// A mission flying `plan` (planned with the scenario's box) among the scenario's
    /// obstacles. The plan's knots must be uniform (every planner here makes them so).
    pub fn new(sc: &CollisionScenario, plan: Plan) -> Result<Self, Error> {
        if !usable(&plan) {
            return Err(Error::Invalid(format!(
                "the plan is not certified: {:?}",
                plan.status
            )));
        }
        let dt = plan.t.get(1).zip(plan.t.first()).map(|(b, a)| b - a);
        if plan
            .t
            .windows(2)
            .any(|w| dt.is_none_or(|d| ((w[1] - w[0]) - d).abs() > 1e-9 * d.max(1.0)))
        {
            return Err(Error::Invalid(
                "the plan's knots are not uniform; the node's segments need one step".into(),
            ));
        }
        Ok(Self {
            plan,
            obstacles: sc.obstacles.clone(),
            theta: outward(&[sc.cd_lo], &[sc.cd_hi]),
            flown: Vec::new(),
        })
    }
}

impl<const M: usize> Mission<M> for FixedPlanMission<M> {
    type Candidate = ();
    fn kind(&self) -> ModelKind {
        drag_kind::<M>().0
    }
    fn model_id(&self) -> u16 {
        drag_kind::<M>().1
    }
    fn first_plan(&mut self) -> Result<HostPlan<M>, Error> {
        Ok(host_plan(&self.plan, 0, 0.0, &self.theta.0, &self.theta.1))
    }
    fn replan_job(&self, _: f64, _: &[f32], _: &[f32]) -> Result<Option<ReplanJob<M, ()>>, Error> {
        Ok(None)
    }
    fn adopt(&mut self, (): ()) {}
    fn confirm(&mut self) {
        if self.flown.is_empty() {
            self.flown.push(FlownPlan {
                offset: 0.0,
                from: 0.0,
                plan: self.plan.clone(),
            });
        }
    }
    fn reject(&mut self) {}
    fn penetration(&self, y: &SVector<f64, M>) -> Option<f64> {
        penetration(&self.obstacles, y)
    }
    fn describe_candidate(&self) -> String {
        String::new()
    }
}

/// A plan the node took, with its place on the mission clock.
#[derive(Clone, Debug)]
pub struct FlownPlan {
    /// Mission time of the plan's own `t = 0` (s).
    pub offset: f64,
    /// Mission time from which the node flew it (s).
    pub from: f64,
    /// The plan.
    pub plan: Plan,
}

impl FlownPlan {
    /// Mission time of the plan's last knot (s): where it arrives.
    pub fn arrival(&self) -> f64 {
        self.offset + self.plan.t.last().copied().unwrap_or(0.0)
    }
}

/// A host-in-the-loop mission's outcome: the run's summary and every plan the node took.
#[derive(Clone, Debug)]
pub struct MissionRun {
    /// The run.
    pub summary: crate::hil::HilSummary,
    /// The plans the node flew, in order.
    pub plans: Vec<FlownPlan>,
}

impl MissionRun {
    /// Each flown plan's arrival (s), in order.
    pub fn arrivals(&self) -> Vec<f64> {
        self.plans.iter().map(FlownPlan::arrival).collect()
    }
}

/// ADTMPC collision avoidance, for any [`TrajectoryModel`]: a minimum-time plan with the
/// prior box, re-planned from a knot ahead with every identified box
/// ([`adaptive_replan`]). The drag model's is [`CollisionMission::new`]; a user's model
/// gets the same mission from [`CollisionMission::with_model`].
pub struct CollisionMission<
    Mo: TrajectoryModel<M, P> = Drag<f64, 3>,
    const M: usize = 3,
    const P: usize = 1,
> {
    kind: ModelKind,
    model_id: u16,
    model: Mo,
    /// The prior box, as the node holds it (f32, rounded outward).
    theta: ParamBox<f64, P>,
    sc: CollisionScenario,
    settings: ScpSettings,
    /// The flown plan and its start on the mission clock.
    current: Option<(MinimumTimePlan<Mo, M, P>, f64)>,
    candidate: Option<(MinimumTimePlan<Mo, M, P>, f64)>,
    flown: Vec<FlownPlan>,
}

impl CollisionMission {
    /// A mission for a minimum-time collision scenario of the thesis's vehicle (the drag
    /// model in three outputs; [`CollisionMission::drag`] for any number).
    pub fn new(sc: &CollisionScenario, settings: ScpSettings) -> Result<Self, Error> {
        Self::drag(sc, settings)
    }
}

impl<const M: usize> CollisionMission<Drag<f64, M>, M, 1> {
    /// A mission for a minimum-time collision scenario of the drag model in `M` outputs.
    pub fn drag(sc: &CollisionScenario, settings: ScpSettings) -> Result<Self, Error> {
        // `with_model` plans with the box the node holds (f32, rounded outward).
        let theta = ParamBox::new(
            nalgebra::Vector1::new(sc.cd_lo),
            nalgebra::Vector1::new(sc.cd_hi),
        )?;
        if sc.outputs() != M {
            return Err(Error::Invalid(format!(
                "the scenario has {} position outputs, the mission {M}",
                sc.outputs()
            )));
        }
        let gravity = SVector::from_fn(|i, _| sc.gravity[i]);
        Self::with_model(drag_kind::<M>(), Drag::new(gravity), theta, sc, settings)
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> CollisionMission<Mo, M, P> {
    /// A mission for `model` (announced as `kind` with `model_id`) with the prior box
    /// `theta` on a minimum-time collision scenario (its `cd_lo`, `cd_hi` and `gravity`
    /// unused, [`CollisionProblem::with_model`]). The box is planned as the f32 node holds
    /// it, rounded outward.
    pub fn with_model(
        (kind, model_id): (ModelKind, u16),
        model: Mo,
        theta: ParamBox<f64, P>,
        sc: &CollisionScenario,
        settings: ScpSettings,
    ) -> Result<Self, Error> {
        if sc.minimum_time.is_none() {
            return Err(Error::Invalid(
                "an ADTMPC collision mission needs [collision.minimum_time]".into(),
            ));
        }
        let (lo, hi) = outward(theta.lo().as_slice(), theta.hi().as_slice());
        let theta = ParamBox::new(
            SVector::from_fn(|j, _| f64::from(lo[j])),
            SVector::from_fn(|j, _| f64::from(hi[j])),
        )?;
        Ok(Self {
            kind,
            model_id,
            model,
            theta,
            sc: with_f32_box(sc),
            settings,
            current: None,
            candidate: None,
            flown: Vec::new(),
        })
    }
    fn obstacles(&self) -> &[Obstacle] {
        &self.sc.obstacles
    }
    /// The plans the node took, in order.
    pub fn flown_plans(&self) -> &[FlownPlan] {
        &self.flown
    }
}

impl<Mo: TrajectoryModel<M, P> + Send + 'static, const M: usize, const P: usize> Mission<M>
    for CollisionMission<Mo, M, P>
{
    /// The re-plan and its start on the mission clock.
    type Candidate = (MinimumTimePlan<Mo, M, P>, f64);
    fn kind(&self) -> ModelKind {
        self.kind
    }
    fn model_id(&self) -> u16 {
        self.model_id
    }
    fn first_plan(&mut self) -> Result<HostPlan<M>, Error> {
        let clock = std::time::Instant::now();
        let problem = CollisionProblem::with_model(self.model.clone(), self.theta, &self.sc)?;
        let m = minimum_time(problem, &self.settings)?;
        if !usable(&m.plan) {
            return Err(Error::no_certified_plan("first plan", &m.plan.status));
        }
        // Exact: the box was rounded to f32 outward when the mission was made.
        let lo: Vec<f32> = self.theta.lo().iter().map(|v| *v as f32).collect();
        let hi: Vec<f32> = self.theta.hi().iter().map(|v| *v as f32).collect();
        let mut p = host_plan(&m.plan, 0, 0.0, &lo, &hi);
        p.solve_ms = clock.elapsed().as_secs_f64() * 1e3;
        self.candidate = Some((m, 0.0));
        Ok(p)
    }
    fn replan_job(
        &self,
        t_earliest: f64,
        theta_lo: &[f32],
        theta_hi: &[f32],
    ) -> Result<Option<ReplanJob<M, Self::Candidate>>, Error> {
        let Some((cur, offset)) = &self.current else {
            return Ok(None);
        };
        if theta_lo.len() != P || theta_hi.len() != P {
            return Err(Error::Invalid(format!(
                "the identified box has {} and {} entries, the model {P}",
                theta_lo.len(),
                theta_hi.len()
            )));
        }
        let (lo, hi) = (theta_lo.to_vec(), theta_hi.to_vec());
        let theta = ParamBox::new(
            SVector::from_fn(|j, _| f64::from(lo[j])),
            SVector::from_fn(|j, _| f64::from(hi[j])),
        )?;
        let Some(k) = cur.plan.t.iter().position(|t| offset + t >= t_earliest) else {
            return Ok(None);
        };
        if k + 2 >= cur.plan.t.len() {
            return Ok(None);
        }
        let (cur, t0, settings) = (cur.clone(), offset + cur.plan.t[k], self.settings);
        Ok(Some(Box::new(move || {
            let clock = std::time::Instant::now();
            let new = adaptive_replan(&cur, k, theta, &settings)?;
            if !usable(&new.plan) {
                return Ok(None);
            }
            let mut hp = host_plan(&new.plan, 0, t0, &lo, &hi);
            hp.solve_ms = clock.elapsed().as_secs_f64() * 1e3;
            Ok(Some((hp, (new, t0))))
        })))
    }
    fn adopt(&mut self, candidate: Self::Candidate) {
        self.candidate = Some(candidate);
    }
    fn confirm(&mut self) {
        if let Some(c) = self.candidate.take() {
            self.flown.push(FlownPlan {
                offset: c.1,
                from: c.1,
                plan: c.0.plan.clone(),
            });
            self.current = Some(c);
        }
    }
    fn reject(&mut self) {
        self.candidate = None;
    }
    fn penetration(&self, y: &SVector<f64, M>) -> Option<f64> {
        penetration(self.obstacles(), y)
    }
    /// The plan in flight stopped at an iteration budget (the scenario's
    /// `replan_iterations`, or `max_iterations`), certified: status `IterationLimit`.
    fn refinable(&self) -> bool {
        self.current
            .as_ref()
            .is_some_and(|(c, _)| c.plan.status == PlanStatus::IterationLimit)
    }
    fn describe_candidate(&self) -> String {
        match (&self.candidate, &self.current) {
            (Some((c, t0)), Some((cur, offset))) => format!(
                "arrives at {:.3} s instead of {:.3} s",
                t0 + c.plan.t.last().copied().unwrap_or(0.0),
                offset + cur.plan.t.last().copied().unwrap_or(0.0)
            ),
            _ => String::new(),
        }
    }
}

/// ADTMPC with a planned bandwidth, for any model with `M` outputs (thesis Problems 7 and 10,
/// [`BandwidthProblem`]): the first plan with the prior box, then a re-plan with each
/// identified box, keeping the flown bandwidth up to the switch knot
/// ([`BandwidthProblem::fix_prefix`]). Wing rock is [`WingRockMission`]; a user's model
/// gets the same mission from [`BandwidthMission::with_model`].
pub struct BandwidthMission<Mo, R, const P: usize, const M: usize = 1> {
    kind: ModelKind,
    model_id: u16,
    model: Mo,
    spec: BandwidthSpec<P, M>,
    reference: R,
    settings: ScpSettings,
    current: Option<Plan>,
    /// A candidate and the mission time from which it would be flown.
    candidate: Option<(Plan, f64)>,
    flown: Vec<FlownPlan>,
}

/// ADTMPC wing rock (Tables 4.3 and 4.4): [`BandwidthMission`] of the wing-rock model.
pub type WingRockMission = BandwidthMission<WingRock, MinJerkSteps<1>, 4>;

impl WingRockMission {
    /// A mission for a wing-rock scenario.
    pub fn new(sc: &WingRockScenario, settings: ScpSettings) -> Result<Self, Error> {
        let problem = WingRockProblem::new(sc)?;
        Ok(Self::with_model(
            (ModelKind::WingRock, 0),
            WingRock,
            problem.spec(),
            problem.reference().clone(),
            settings,
        ))
    }
}

impl<Mo, R, const P: usize, const M: usize> BandwidthMission<Mo, R, P, M>
where
    Mo: Model<f64, M, P> + Clone + Send + 'static,
    R: Trajectory<M> + Clone + Send + 'static,
{
    /// A mission for `model` (announced as `(kind, model_id)`, which the node must run:
    /// `(ModelKind::User, id)` for a model of your own) along `reference`, planned with
    /// `spec` and `settings`. The plans use `spec`'s box rounded outward to `f32`, the box
    /// the node holds exactly.
    pub fn with_model(
        (kind, model_id): (ModelKind, u16),
        model: Mo,
        spec: &BandwidthSpec<P, M>,
        reference: R,
        settings: ScpSettings,
    ) -> Self {
        let (lo, hi) = outward(&spec.theta_lo, &spec.theta_hi);
        let mut spec = spec.clone();
        for j in 0..P {
            spec.theta_lo[j] = lo.get(j).map_or(spec.theta_lo[j], |v| f64::from(*v));
            spec.theta_hi[j] = hi.get(j).map_or(spec.theta_hi[j], |v| f64::from(*v));
        }
        Self {
            kind,
            model_id,
            model,
            spec,
            reference,
            settings,
            current: None,
            candidate: None,
            flown: Vec::new(),
        }
    }
    /// The plans the node took, in order (each on the mission clock from 0; the later ones
    /// keep the flown bandwidth up to their switch time).
    pub fn flown_plans(&self) -> &[FlownPlan] {
        &self.flown
    }
    /// The spec the plans use (its box rounded outward to `f32`).
    pub fn spec(&self) -> &BandwidthSpec<P, M> {
        &self.spec
    }
    /// Mean `α` of a plan from knot `k` on (over every output).
    fn mean_alpha_from(p: &Plan, k: usize) -> f64 {
        let from = k.min(p.t.len().saturating_sub(1));
        let a: Vec<f64> = p
            .outputs
            .iter()
            .flat_map(|o| o.alpha[from..].iter().copied())
            .collect();
        a.iter().sum::<f64>() / a.len().max(1) as f64
    }
}

impl<Mo, R, const P: usize, const M: usize> Mission<M> for BandwidthMission<Mo, R, P, M>
where
    Mo: Model<f64, M, P> + Clone + Send + 'static,
    R: Trajectory<M> + Clone + Send + 'static,
{
    /// The re-plan and the mission time from which it would be flown.
    type Candidate = (Plan, f64);
    fn kind(&self) -> ModelKind {
        self.kind
    }
    fn model_id(&self) -> u16 {
        self.model_id
    }
    fn first_plan(&mut self) -> Result<HostPlan<M>, Error> {
        let problem =
            BandwidthProblem::with_model(self.model.clone(), &self.spec, self.reference.clone())?;
        let plan = problem.solve(&self.settings);
        if !usable(&plan) {
            return Err(Error::no_certified_plan("first plan", &plan.status));
        }
        // The node's prior is the f32 box rounded outward; plan with that box.
        let (lo, hi) = outward(&self.spec.theta_lo, &self.spec.theta_hi);
        let hp = host_plan(&plan, 0, 0.0, &lo, &hi);
        self.candidate = Some((plan, 0.0));
        Ok(hp)
    }
    fn replan_job(
        &self,
        t_earliest: f64,
        theta_lo: &[f32],
        theta_hi: &[f32],
    ) -> Result<Option<ReplanJob<M, Self::Candidate>>, Error> {
        let Some(cur) = &self.current else {
            return Ok(None);
        };
        let Some(k) = cur.t.iter().position(|t| *t >= t_earliest) else {
            return Ok(None);
        };
        if k + 2 >= cur.t.len()
            || theta_lo.len() != P
            || theta_hi.len() != P
            || cur.outputs.len() != M
        {
            return Ok(None);
        }
        let mut spec = self.spec.clone();
        spec.theta_lo = std::array::from_fn(|j| f64::from(theta_lo[j]));
        spec.theta_hi = std::array::from_fn(|j| f64::from(theta_hi[j]));
        // Knot-major, as BandwidthProblem::fix_prefix takes it.
        let flown_alpha: Vec<f64> = (0..=k)
            .flat_map(|kk| cur.outputs.iter().map(move |o| o.alpha[kk]))
            .collect();
        let (t0, settings) = (cur.t[k], self.settings);
        let (lo, hi) = (theta_lo.to_vec(), theta_hi.to_vec());
        let (model, reference) = (self.model.clone(), self.reference.clone());
        Ok(Some(Box::new(move || {
            let mut problem = BandwidthProblem::with_model(model, &spec, reference)?;
            problem.fix_prefix(&flown_alpha);
            let plan = problem.solve(&settings);
            if !usable(&plan) {
                return Ok(None);
            }
            let hp = host_plan(&plan, k, t0, &lo, &hi);
            Ok(Some((hp, (plan, t0))))
        })))
    }
    fn adopt(&mut self, candidate: Self::Candidate) {
        self.candidate = Some(candidate);
    }
    fn confirm(&mut self) {
        if let Some((plan, from)) = self.candidate.take() {
            self.flown.push(FlownPlan {
                offset: 0.0,
                from,
                plan: plan.clone(),
            });
            self.current = Some(plan);
        }
    }
    fn reject(&mut self) {
        self.candidate = None;
    }
    fn penetration(&self, _y: &SVector<f64, M>) -> Option<f64> {
        None
    }
    fn describe_candidate(&self) -> String {
        match (&self.candidate, &self.current) {
            (Some((c, _)), Some(cur)) => format!(
                "mean alpha {:.3} (was {:.3}), max Omega {:.3}",
                Self::mean_alpha_from(c, 0),
                Self::mean_alpha_from(cur, 0),
                c.max_omega()
            ),
            _ => String::new(),
        }
    }
}

/// Options of a host-in-the-loop run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct HilOptions {
    /// Accelerometer noise bound as a multiple of `D` (thesis Table 6.2's `N`).
    pub noise_over_d: f64,
    /// Seed of the disturbance phases and the sensor noise.
    pub seed: u64,
    /// Faults on the host link.
    pub faults: crate::link::FaultConfig,
    /// Record every control period ([`crate::hil::HilSummary::trace`]).
    pub record_trace: bool,
    /// Lock-step (the default) or wall-clock time.
    pub clock: crate::hil::Clock,
}

/// Where the node runs.
pub enum NodeSite<'a> {
    /// firmware-core in this process.
    InProcess,
    /// An already started link (the QEMU image), with its compiled-in configuration: the
    /// scenario's node configuration must equal it.
    External(&'a mut dyn crate::link::NodeLink),
}

/// The node's SMID window (samples).
pub const NODE_SMID_WINDOW: usize = 32;
/// The node's plan buffer (segments).
pub const NODE_SEGMENTS: usize = 8;

/// The collision node: `f32`, drag model in `M` outputs, window 32, 8 segments.
pub type CollisionNode<const M: usize = 3> = firmware_core::node::Node<
    f32,
    firmware_core::models::Drag<f32, M>,
    M,
    1,
    NODE_SMID_WINDOW,
    NODE_SEGMENTS,
>;
/// The wing-rock node: `f32`, window 32, 8 segments.
pub type WingRockNode = firmware_core::node::Node<
    f32,
    firmware_core::models::WingRock,
    1,
    4,
    NODE_SMID_WINDOW,
    NODE_SEGMENTS,
>;

fn f32v<const N: usize>(v: [f64; N]) -> SVector<f32, N> {
    SVector::from(v.map(|x| x as f32))
}

/// The node configuration of a collision mission: [`firmware_core::presets::drag_adtmpc`]
/// in the scenario's `M` outputs with its `λ`, `η`, `D`, `Δ_B` (rounded up to `f32`), prior
/// box (rounded outward to `f32`) and bandwidth limits.
pub fn collision_node_config<const M: usize>(
    sc: &CollisionScenario,
    noise: f64,
) -> Result<firmware_core::node::NodeConfig<f32, M, 1>, Error> {
    use firmware_core::boundary_layer::SlidingGains;
    use firmware_core::model::Uncertainty;
    use firmware_core::tube::BandwidthLimits;
    use firmware_core::Real;
    let theta = firmware_core::presets::outward_box([sc.cd_lo], [sc.cd_hi])?;
    Ok(firmware_core::node::NodeConfig {
        gains: SlidingGains::new(f32v([sc.lambda; M]), f32v([sc.eta; M]))?,
        prior: Uncertainty::with_input_gain(
            theta,
            f32v([sc.disturbance_bound; M]),
            nalgebra::SMatrix::identity() * f32::lit_up(sc.input_gain_bound),
        )?,
        limits: BandwidthLimits::new(
            sc.alpha_lo as f32,
            sc.alpha_hi as f32,
            sc.alpha_rate_max as f32,
        )?,
        ..firmware_core::presets::drag_adtmpc(noise)?
    })
}

/// The node configuration of a wing-rock mission: [`firmware_core::presets::wing_rock_adtmpc`]
/// with the scenario's box (rounded outward to `f32`, as in the preset and in the plans'
/// model updates), `λ`, `η`, `D` and bandwidth limits.
pub fn wing_rock_node_config(
    sc: &WingRockScenario,
    noise: f64,
) -> Result<firmware_core::node::NodeConfig<f32, 1, 4>, Error> {
    use firmware_core::boundary_layer::SlidingGains;
    use firmware_core::model::Uncertainty;
    use firmware_core::tube::BandwidthLimits;
    use firmware_core::Real;
    let theta = firmware_core::presets::outward_box(sc.theta_lo, sc.theta_hi)?;
    Ok(firmware_core::node::NodeConfig {
        gains: SlidingGains::new(f32v([sc.lambda]), f32v([sc.eta]))?,
        prior: Uncertainty::with_input_gain(
            theta,
            f32v([sc.disturbance_bound]),
            nalgebra::SMatrix::identity() * f32::lit_up(sc.input_gain_bound),
        )?,
        limits: BandwidthLimits::new(
            sc.alpha_lo as f32,
            sc.alpha_hi as f32,
            sc.alpha_rate_max as f32,
        )?,
        ..firmware_core::presets::wing_rock_adtmpc(noise)?
    })
}

/// Host-side settings shared by the missions.
pub fn hil_config(control_dt: f64, opts: &HilOptions) -> crate::hil::HilConfig {
    crate::hil::HilConfig {
        record_trace: opts.record_trace,
        control_dt,
        substeps: 4,
        replan_lead: 1.0,
        lookahead: 3,
        retransmit_after: 0.05,
        heartbeat: 0.5,
        faults: opts.faults,
        clock: opts.clock,
        // Wall clock: the start knot is 1.5 × the worst latency so far + 0.1 s ahead, and
        // a plan back less than 0.1 s before its first knot (50 collision periods, two
        // retransmission timeouts) is not sent.
        latency_factor: 1.5,
        replan_margin: 0.1,
        send_window: 0.1,
    }
}

/// Flies `mission` host-in-the-loop against `plant`: on the node of `site`, built by `node`
/// when in process; a 0.5 Hz sinusoidal disturbance reaching `±D` on every output (over
/// `horizon` s) and uniform accelerometer noise `±noise`, seeded from `opts.seed`. Generic
/// in the model: the door for a user's own system (its [`Mission`], its plant, its node).
#[allow(clippy::too_many_arguments)]
pub fn fly_mission<const M: usize, const P: usize, Mo: firmware_core::model::Model<f32, M, P>>(
    mission: &mut impl Mission<M>,
    site: NodeSite<'_>,
    node: impl FnOnce() -> Result<
        firmware_core::node::Node<f32, Mo, M, P, NODE_SMID_WINDOW, NODE_SEGMENTS>,
        Error,
    >,
    plant: &impl crate::sim::plant::Plant<M>,
    (disturbance_bound, horizon, noise): (f64, f64, f64),
    truth: &[f64],
    control_dt: f64,
    opts: &HilOptions,
    log: impl FnMut(&str),
) -> Result<crate::hil::HilSummary, Error> {
    use crate::sim::disturbance::{Disturbance, DisturbanceKind};
    use crate::sim::sensor::{AccelSensor, NoiseMode};
    let disturbance = Disturbance::new(
        DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
        SVector::repeat(disturbance_bound),
        horizon,
        opts.seed,
    );
    let mut sensor = AccelSensor::new(SVector::repeat(noise), NoiseMode::Uniform, opts.seed + 1);
    let mut inproc;
    let link: &mut dyn crate::link::NodeLink = match site {
        NodeSite::InProcess => {
            inproc = crate::link::InProcessLink {
                endpoint: firmware_core::node::Endpoint::<
                    _,
                    _,
                    M,
                    P,
                    NODE_SMID_WINDOW,
                    NODE_SEGMENTS,
                    { firmware_core::protocol::MAX_FRAME },
                >::new(node()?),
            };
            &mut inproc
        }
        NodeSite::External(l) => l,
    };
    crate::hil::run(
        mission,
        link,
        plant,
        &disturbance,
        &mut sensor,
        truth,
        &hil_config(control_dt, opts),
        log,
    )
}

/// A mission that records the plans the node flew (each mission here keeps them in order).
trait RecordsFlights {
    fn into_flown(self) -> Vec<FlownPlan>;
}

impl<const M: usize> RecordsFlights for FixedPlanMission<M> {
    fn into_flown(self) -> Vec<FlownPlan> {
        self.flown
    }
}

impl<Mo: TrajectoryModel<M, P>, const M: usize, const P: usize> RecordsFlights
    for CollisionMission<Mo, M, P>
{
    fn into_flown(self) -> Vec<FlownPlan> {
        self.flown
    }
}

impl<Mo, R, const P: usize, const M: usize> RecordsFlights for BandwidthMission<Mo, R, P, M> {
    fn into_flown(self) -> Vec<FlownPlan> {
        self.flown
    }
}

/// Flies `mission` with `fly` and keeps the plans it flew.
fn run_mission<Mi: RecordsFlights>(
    mut mission: Mi,
    fly: impl FnOnce(&mut Mi) -> Result<crate::hil::HilSummary, Error>,
) -> Result<MissionRun, Error> {
    let summary = fly(&mut mission)?;
    Ok(MissionRun {
        summary,
        plans: mission.into_flown(),
    })
}

/// A node image runs a compiled-in preset: an external node (`site`) refuses a scenario
/// whose node settings are not that preset's (`same`, asked only for an external node).
fn require_preset(
    site: &NodeSite<'_>,
    same: impl FnOnce() -> Result<bool, Error>,
    preset: &str,
) -> Result<(), Error> {
    if matches!(site, NodeSite::External(_)) && !same()? {
        return Err(Error::Invalid(format!(
            "the firmware image runs firmware_core::presets::{preset}; this scenario's node settings differ"
        )));
    }
    Ok(())
}

/// Flies the ADTMPC collision mission: true `C_d` `truth` (the scenario's `[truth]`), a
/// 0.5 Hz sinusoidal disturbance reaching `±D` on every axis, noise `N = noise_over_d · D`,
/// in the scenario's `M` outputs.
pub fn collision_hil<const M: usize>(
    sc: &CollisionScenario,
    truth: &Truth,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<MissionRun, Error> {
    run_mission(
        CollisionMission::<_, M, 1>::drag(sc, ScpSettings::default())?,
        |m| fly_collision(m, sc, truth, opts, site, log),
    )
}

/// Flies one certified DTMPC collision plan host-in-the-loop ([`FixedPlanMission`]), with
/// the plant, disturbance and noise of [`collision_hil`].
pub fn fixed_plan_hil<const M: usize>(
    sc: &CollisionScenario,
    truth: &Truth,
    plan: Plan,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<MissionRun, Error> {
    run_mission(FixedPlanMission::<M>::new(sc, plan)?, |m| {
        fly_collision(m, sc, truth, opts, site, log)
    })
}

/// Flies any collision mission (its plans and re-plans) on the drag plant in `M` outputs
/// (true `C_d` `truth = [C_d]`, true input gain the scenario's `[truth] input_gain`) and
/// the node of `site`, with the disturbance and noise of [`collision_hil`]. A node image
/// (an external site) runs the three-output preset only.
pub fn fly_collision<const M: usize>(
    mission: &mut impl Mission<M>,
    sc: &CollisionScenario,
    truth: &Truth,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<crate::hil::HilSummary, Error> {
    let noise = opts.noise_over_d * sc.disturbance_bound;
    let cfg = collision_node_config::<M>(sc, noise)?;
    let gravity: [f64; M] = std::array::from_fn(|i| sc.gravity.get(i).copied().unwrap_or(0.0));
    let model = Drag::<f32, M>::new(f32v(gravity));
    require_preset(
        &site,
        || {
            Ok(M == 3
                && cfg == firmware_core::presets::drag_adtmpc::<f32, M>(noise)?
                && model.gravity.as_slice()
                    == firmware_core::presets::drag3d_model::<f32>()
                        .gravity
                        .as_slice())
        },
        "drag3d_adtmpc",
    )?;
    let &[drag] = truth.theta.as_slice() else {
        return Err(Error::Invalid(format!(
            "the drag truth is [C_d], not {:?}",
            truth.theta
        )));
    };
    let plant = crate::sim::plant::DragPlant {
        drag,
        gravity: SVector::from(gravity),
        input_gain: nalgebra::SMatrix::identity() * truth.input_gain.unwrap_or(1.0),
    };
    fly_mission(
        mission,
        site,
        || Ok(CollisionNode::<M>::new(cfg, model)?),
        &plant,
        (sc.disturbance_bound, sc.t_final + 5.0, noise),
        &truth.theta,
        2e-3,
        opts,
        log,
    )
}

/// Flies the ADTMPC wing-rock mission: the true coefficients `truth` (the scenario's
/// `[truth]`), a 0.5 Hz sinusoidal disturbance reaching `±D`, noise `N = noise_over_d · D`.
pub fn wing_rock_hil(
    sc: &WingRockScenario,
    truth: &Truth,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<MissionRun, Error> {
    run_mission(WingRockMission::new(sc, ScpSettings::default())?, |m| {
        fly_wing_rock(m, sc, truth, opts, site, log)
    })
}

/// Flies any wing-rock mission on the wing-rock plant (true coefficients `truth`) and the
/// node of `site`, with the disturbance and noise of [`wing_rock_hil`].
pub fn fly_wing_rock(
    mission: &mut impl Mission<1>,
    sc: &WingRockScenario,
    truth: &Truth,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<crate::hil::HilSummary, Error> {
    let noise = opts.noise_over_d * sc.disturbance_bound;
    let cfg = wing_rock_node_config(sc, noise)?;
    require_preset(
        &site,
        || Ok(cfg == firmware_core::presets::wing_rock_adtmpc::<f32>(noise)?),
        "wing_rock_adtmpc",
    )?;
    let coefficients: [f64; 4] = truth.theta.as_slice().try_into().map_err(|_| {
        Error::Invalid(format!(
            "the wing-rock truth is [a1, a2, a3, a4], not {:?}",
            truth.theta
        ))
    })?;
    let plant = crate::sim::plant::WingRockPlant {
        coefficients,
        input_gain: truth.input_gain.unwrap_or(1.0),
    };
    fly_mission(
        mission,
        site,
        || Ok(WingRockNode::new(cfg, firmware_core::models::WingRock)?),
        &plant,
        (sc.disturbance_bound, sc.t_final + 5.0, noise),
        &truth.theta,
        1e-3,
        opts,
        log,
    )
}

impl HilOptions {
    /// Checks the conditions as a scenario's `[flight]` table is checked: `N/D` finite and
    /// `≥ 0`, every fault probability in `[0, 1]`.
    pub fn check(&self) -> Result<(), Error> {
        let f = &self.faults;
        host_planner::scenario::Flight {
            noise_over_d: self.noise_over_d,
            seed: self.seed,
            drop: f.drop,
            corrupt: f.corrupt,
            duplicate: f.duplicate,
            delay: f.delay,
        }
        .check()?;
        Ok(())
    }
}

/// Flies a scenario file's mission host-in-the-loop: [`collision_hil`] for a minimum-time
/// collision scenario, [`wing_rock_hil`] for a wing-rock one.
pub fn scenario_hil(
    sc: &host_planner::scenario::Scenario,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<MissionRun, Error> {
    let truth = sc.truth_table()?;
    opts.check()?;
    match &sc.problem {
        host_planner::scenario::Problem::Collision(c) => match c.outputs() {
            1 => collision_hil::<1>(c, truth, opts, site, log),
            2 => collision_hil::<2>(c, truth, opts, site, log),
            3 => collision_hil::<3>(c, truth, opts, site, log),
            m => Err(Error::Invalid(format!("{m} position outputs"))),
        },
        host_planner::scenario::Problem::WingRock(w) => wing_rock_hil(w, truth, opts, site, log),
    }
}
