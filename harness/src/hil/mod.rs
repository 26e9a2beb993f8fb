//! Host-in-the-loop adaptive DTMPC (SPEC §7, DESIGN "The node"): the plant and the host
//! planner talk to a controller node through frames only.
//!
//! Every control period `h`:
//! 1. the host sends what is due on the host link — a heartbeat `Hello`, the next
//!    [`PlanSegment`]s of the active and the candidate plan (at most `lookahead` not yet
//!    flown per plan), retransmissions of un-acknowledged frames — over the link wrapped
//!    in a [`FaultyLink`] (its injectors fault the host link both ways);
//! 2. the sensor reads the plant (`x`, the held `u`, `d(t)`, bounded noise) and the
//!    [`Measurement`] goes on the bus; the node answers with a [`Command`](firmware_core::protocol::Command);
//! 3. the node's host-link output (telemetry, parameter bounds, acks, faults) comes back
//!    through the second injector; every accepted frame is re-encoded and compared with what
//!    its sender sent under that sequence number ([`FaultyLink::intact`]: a corrupted frame
//!    that got through would show up in `accepted_corrupt_frames`);
//! 4. on a [`ParameterBounds`](firmware_core::protocol::ParameterBounds) the host re-plans with the identified box ([`Mission`]) from
//!    a knot at least `replan_lead` ahead, sends the new [`ModelUpdate`] and segments, and
//!    treats the plan as flown once telemetry reports it (a Nack drops it);
//! 5. the plant integrates `substeps` RK4 steps with `u` held; collisions are checked on
//!    that grid against the true position.
//!
//! Tube violations are the node's own monitor (`|s| ≤ Φ`, `|ỹ| ≤ Ω` at every control
//! step), read from its telemetry and fault frames. Disturbances here do not depend on `s`.

use crate::link::{Direction, FaultConfig, FaultStats, FaultyLink, NodeLink};
use crate::sim::disturbance::Disturbance;
use crate::sim::plant::{hold_period, Plant};
use crate::sim::sensor::AccelSensor;
use crate::Error;
use firmware_core::model::OutputState;
use firmware_core::protocol::{
    encode_frame, values, FaultCode, Frame, FrameReceiver, Hello, Knot, Measurement, Message,
    ModelKind, ModelUpdate, NackReason, PlanSegment, Telemetry, KNOTS_PER_SEGMENT, MAX_FRAME,
};
use nalgebra::SVector;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

pub mod firmware_timing;
pub mod missions;

/// A plan as the host streams it: knots on a uniform grid from `t0` (mission clock).
#[derive(Clone, Debug, PartialEq)]
pub struct HostPlan<const M: usize> {
    /// Mission time of the first knot (s).
    pub t0: f64,
    /// Knot spacing (s).
    pub dt: f64,
    /// `y*` per knot.
    pub y: Vec<[f64; M]>,
    /// `ẏ*` per knot.
    pub ydot: Vec<[f64; M]>,
    /// `α` per knot.
    pub alpha: Vec<[f64; M]>,
    /// Parameter box the plan was computed with (exactly as sent).
    pub theta_lo: Vec<f32>,
    /// See `theta_lo`.
    pub theta_hi: Vec<f32>,
    /// Certified `Φ`, `Ω` at the first knot.
    pub phi0: [f64; M],
    /// See `phi0`.
    pub omega0: [f64; M],
    /// Planner wall time (ms).
    pub solve_ms: f64,
}

impl<const M: usize> HostPlan<M> {
    /// Mission time of the last knot.
    pub fn t_end(&self) -> f64 {
        self.t0 + self.dt * self.y.len().saturating_sub(1) as f64
    }
    fn t0_us(&self) -> u32 {
        (self.t0 * 1e6).round() as u32
    }
    fn dt_us(&self) -> u32 {
        (self.dt * 1e6).round().max(1.0) as u32
    }
    /// The plan as wire segments of [`KNOTS_PER_SEGMENT`] knots sharing their boundary knots.
    pub fn segments(&self, plan: u16) -> Vec<PlanSegment> {
        let n = self.y.len();
        let step = KNOTS_PER_SEGMENT - 1;
        let mut out = Vec::new();
        let mut start = 0;
        while start + 1 < n {
            let end = (start + step).min(n - 1);
            let knots = (start..=end)
                .map(|k| Knot {
                    y: values(self.y[k].iter().map(|v| *v as f32)),
                    ydot: values(self.ydot[k].iter().map(|v| *v as f32)),
                    alpha: values(self.alpha[k].iter().map(|v| *v as f32)),
                })
                .collect();
            out.push(PlanSegment {
                plan,
                index: out.len() as u16,
                last: end == n - 1,
                t0_us: self.t0_us() + self.dt_us() * start as u32,
                dt_us: self.dt_us(),
                knots,
            });
            start = end;
        }
        out
    }
    /// The model update (Φ0, Ω0 rounded up to `f32`).
    pub fn model_update(&self, plan: u16) -> ModelUpdate {
        ModelUpdate {
            plan,
            theta_lo: values(self.theta_lo.iter().copied()),
            theta_hi: values(self.theta_hi.iter().copied()),
            phi0: values(self.phi0.iter().map(|v| round_up(*v))),
            omega0: values(self.omega0.iter().map(|v| round_up(*v))),
        }
    }
}

/// The smallest `f32` not below `x`.
pub fn round_up(x: f64) -> f32 {
    let f = x as f32;
    if f64::from(f) < x {
        f.next_up()
    } else {
        f
    }
}

/// A re-plan as computed: the plan to stream and the mission's own record of it
/// (`Ok(None)`: no certified plan, keep flying the current one).
pub type Replan<const M: usize, C> = Result<Option<(HostPlan<M>, C)>, Error>;

/// A re-plan that can run away from the loop, on the planner's own thread
/// ([`Clock::Wall`]); it owns everything it needs.
pub type ReplanJob<const M: usize, C> = Box<dyn FnOnce() -> Replan<M, C> + Send>;

/// The planning side of an adaptive mission.
///
/// A re-plan is split in two so that the planner can run on its own thread while the
/// loop flies on: [`Mission::replan_job`] takes a snapshot of the flown plan and returns a
/// job, and [`Mission::adopt`] makes the job's plan the candidate once it is back.
pub trait Mission<const M: usize> {
    /// What the mission keeps of a re-plan (its plan with its start on the mission clock).
    type Candidate: Send + 'static;
    /// The model structure the node must run.
    fn kind(&self) -> ModelKind;
    /// The id of a `User` kind, which the node must run too (0, the default, for the
    /// shipped kinds).
    fn model_id(&self) -> u16 {
        0
    }
    /// The first plan, with the prior box.
    fn first_plan(&mut self) -> Result<HostPlan<M>, Error>;
    /// A re-plan with the identified box, starting at a knot no earlier than `t_earliest`,
    /// from the plan in flight (`Ok(None)`: nothing left to re-plan).
    fn replan_job(
        &self,
        t_earliest: f64,
        theta_lo: &[f32],
        theta_hi: &[f32],
    ) -> Result<Option<ReplanJob<M, Self::Candidate>>, Error>;
    /// A finished job's plan becomes the candidate until [`Mission::confirm`] or
    /// [`Mission::reject`].
    fn adopt(&mut self, candidate: Self::Candidate);
    /// The node flies the candidate.
    fn confirm(&mut self);
    /// The node refused the candidate.
    fn reject(&mut self);
    /// How far inside an obstacle the true output is (`None` when clear).
    fn penetration(&self, y: &SVector<f64, M>) -> Option<f64>;
    /// A one-line description of the candidate's improvement, for the log.
    fn describe_candidate(&self) -> String;
    /// Whether the plan in flight stopped at an iteration budget rather than converging
    /// (a real-time re-plan, the scenario's `replan_iterations`, or any plan that hit
    /// `max_iterations`), so that a re-plan with the same box may still improve it: the
    /// host then re-plans without new bounds, and streams the result only if it arrives
    /// sooner. `false` (the default): plans are never refined.
    fn refinable(&self) -> bool {
        false
    }
}

/// How the loop's time relates to the planner's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "mode")]
pub enum Clock {
    /// Time waits for the planner: a re-plan is computed within the control period that
    /// received its bounds (deterministic; the default).
    LockStep,
    /// The loop advances at `speed` × wall-clock time while the planner runs on its own
    /// thread; a re-plan is streamed only if it is back in time for its first knot.
    Wall {
        /// Simulated seconds per wall-clock second.
        speed: f64,
    },
}

/// Host-side settings of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HilConfig {
    /// Control period (s).
    pub control_dt: f64,
    /// RK4 sub-steps per period.
    pub substeps: usize,
    /// Plans start at a knot at least this far ahead of the bounds that triggered them (s).
    pub replan_lead: f64,
    /// Segments per plan streamed ahead of the flown one.
    pub lookahead: usize,
    /// Resend an un-acknowledged frame after this long (s).
    pub retransmit_after: f64,
    /// Heartbeat period (s).
    pub heartbeat: f64,
    /// Faults on the host link, node → host direction uses `seed + 1`.
    pub faults: FaultConfig,
    /// Keep the state and command of every control period in [`HilSummary::trace`].
    pub record_trace: bool,
    /// Lock-step or wall-clock time.
    pub clock: Clock,
    /// Wall-clock mode: a re-plan starts at a knot at least
    /// `speed · (latency_factor · L̂ + replan_margin)` ahead of its bounds, where `L̂` is
    /// the largest planning latency measured so far in the run (the first plan's before
    /// any re-plan) (wall s).
    pub replan_margin: f64,
    /// See `replan_margin`.
    pub latency_factor: f64,
    /// Wall-clock mode: a re-plan that comes back less than this much simulated time
    /// before its first knot is discarded unsent (a missed switch): the model update and
    /// the first segments need this long to be delivered and acknowledged (s).
    pub send_window: f64,
}

/// One control period of a recorded run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TraceRow {
    /// Time (s).
    pub t: f64,
    /// `y`.
    pub y: Vec<f64>,
    /// `ẏ`.
    pub ydot: Vec<f64>,
    /// The command applied over the period.
    pub u: Vec<f64>,
    /// The disturbance at `t`.
    pub d: Vec<f64>,
    /// The true acceleration at `t` (with the previous command).
    pub accel_true: Vec<f64>,
    /// The accelerometer's reading of it (what the node got).
    pub accel_measured: Vec<f64>,
}

/// A parameter box the node reported.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BoundsReport {
    /// Mission time of its arrival at the host (s).
    pub t: f64,
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
}

/// One (re-)plan of the run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanRecord {
    /// Plan id.
    pub plan: u16,
    /// Mission time of its first knot (s).
    pub t_start: f64,
    /// Its end (s).
    pub t_end: f64,
    /// The end of the plan it replaces (s; equal to `t_end` for the first plan).
    pub replaced_end: f64,
    /// Mission time of the bounds that asked for it (s; 0 for the first plan).
    pub requested_at: f64,
    /// Mission time it was back from the planner (s; in lock-step equal to `requested_at`).
    pub ready_at: f64,
    /// Box.
    pub theta_lo: Vec<f32>,
    /// Box.
    pub theta_hi: Vec<f32>,
    /// Planner wall time (ms).
    pub solve_ms: f64,
    /// Whether it refines the plan in flight on the same box ([`Mission::refinable`])
    /// rather than answering new bounds (streamed only if it arrives sooner, else its
    /// outcome is `no gain: …`).
    pub refines: bool,
    /// `flown`, `rejected: …`, `missed: …` (wall clock: back too late for its first knot,
    /// counted in `missed_switches`, a refinement too), `no gain: …` (a refinement not
    /// streamed) or `pending`.
    pub outcome: String,
}

/// What a host-in-the-loop run showed.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct HilSummary {
    /// Control steps in which the node's monitor saw some output outside its tube.
    pub violations: u32,
    /// Fine-grid points with the true position inside an obstacle.
    pub collisions: usize,
    /// Deepest penetration (m; 0 when none).
    pub max_penetration: f64,
    /// The node's last reported box.
    pub final_theta_lo: Vec<f64>,
    /// See `final_theta_lo`.
    pub final_theta_hi: Vec<f64>,
    /// The true parameters.
    pub true_theta: Vec<f64>,
    /// Width reduction of each parameter from the first plan's box to the last reported one
    /// (percent; thesis Tables 6.2 and 6.4).
    pub reduction_percent: Vec<f64>,
    /// The truth stayed inside every reported box.
    pub truth_always_inside: bool,
    /// Plans flown after the first.
    pub replans: usize,
    /// Every plan computed and certified (a re-plan without a certified plan has a
    /// `replan_latency_ms` entry but no record).
    pub plans: Vec<PlanRecord>,
    /// Frames sent on the host link (both directions) and on the bus.
    pub frames_sent: u64,
    /// Of which on the bus.
    pub bus_frames: u64,
    /// Frames rejected by the node's and the host's receivers.
    pub frames_rejected: u64,
    /// Accepted frames whose content differs from what was sent under that sequence number.
    pub accepted_corrupt_frames: u64,
    /// Injector, host → node.
    pub link_down: FaultStats,
    /// Injector, node → host.
    pub link_up: FaultStats,
    /// Retransmitted frames.
    pub retransmissions: u64,
    /// Nacks by reason.
    pub nacks: BTreeMap<String, u64>,
    /// Fault frames by code.
    pub faults: BTreeMap<String, u64>,
    /// Host-link exchanges before the plant clock started (first plan on the node).
    pub preflight_exchanges: usize,
    /// Control periods without a command (the previous one was held).
    pub missing_commands: u64,
    /// Simulated time (s).
    pub sim_seconds: f64,
    /// Wall time of the whole run (s).
    pub wall_seconds: f64,
    /// Of which planning (s).
    pub planning_seconds: f64,
    /// `sim_seconds / wall_seconds`.
    pub realtime_factor: f64,
    /// `sim_seconds / (wall_seconds − planning_seconds)`: the loop and the link alone.
    pub realtime_factor_without_planning: f64,
    /// The node's static memory (bytes: node, plan buffer, SMID window, receivers).
    pub node_static_bytes: Option<usize>,
    /// The plan the node reported flying last.
    pub final_plan: Option<u16>,
    /// The node's counters in its last telemetry (refused frames, transient and final
    /// Nacks, periods that needed the held-command excess, dropped samples, …).
    pub node_counters: Option<firmware_core::protocol::FaultCounters>,
    /// `lock-step` or `wall` ([`Clock`]).
    pub clock: String,
    /// Simulated seconds per wall-clock second (`None` in lock-step).
    pub speed: Option<f64>,
    /// Re-plans that did not become the flown plan at their first knot: back from the
    /// planner too late to be sent ([`HilConfig::send_window`]), refused by the node as
    /// starting in its past (`Stale`), or not taken within a second of their start.
    pub missed_switches: u32,
    /// Wall time from a re-plan's bounds to its plan on the host, per re-plan (ms; in
    /// lock-step the planner call itself).
    pub replan_latency_ms: Vec<f64>,
    /// Where each flown plan arrives (s), in order.
    pub arrivals: Vec<f64>,
    /// Wall-clock mode: periods that started more than one period (of wall time) behind
    /// their schedule.
    pub late_periods: u64,
    /// Wall-clock mode: the largest delay of a period's start behind its schedule (ms).
    pub max_lag_ms: f64,
    /// Every control period, when recorded.
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
    /// Every box the node reported, in order of arrival.
    #[serde(skip)]
    pub bounds_history: Vec<BoundsReport>,
    /// The node's timing record of every exchange, when its link carries one (QEMU).
    #[serde(skip)]
    pub timings: Vec<crate::link::ExchangeTiming>,
}

struct Sent {
    msg: Message,
    at: f64,
}

/// What a queued host frame is about (for the Nack logic).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum About {
    Model(u16),
    Segment(u16, u16),
}

struct Streamed<const M: usize> {
    id: u16,
    plan: HostPlan<M>,
    segments: Vec<PlanSegment>,
    next: usize,
}

impl<const M: usize> Streamed<M> {
    fn new(id: u16, plan: HostPlan<M>) -> Self {
        let segments = plan.segments(id);
        Self {
            id,
            plan,
            segments,
            next: 0,
        }
    }
    /// Segments to send at `t`: those not yet sent whose predecessors up to `lookahead`
    /// unflown segments are out.
    fn due(&mut self, t_us: u32, lookahead: usize) -> Vec<PlanSegment> {
        let flown = self
            .segments
            .iter()
            .filter(|s| s.t0_us + s.dt_us * (s.knots.len() as u32 - 1) <= t_us)
            .count();
        let mut out = Vec::new();
        while self.next < self.segments.len() && self.next < flown + lookahead {
            out.push(self.segments[self.next].clone());
            self.next += 1;
        }
        out
    }
}

struct HostEnd {
    seq: u16,
    bus_seq: u16,
    rx: FrameReceiver<MAX_FRAME>,
    bus_rx: FrameReceiver<MAX_FRAME>,
    outstanding: BTreeMap<u16, (Sent, About)>,
    about: HashMap<u16, About>,
    /// Host-link bytes sent since the last exchange.
    pending: Vec<u8>,
    bus_frames: u64,
}

fn encode(seq: u16, msg: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    match encode_frame(seq, msg, &mut buf) {
        Ok(n) => buf[..n].to_vec(),
        Err(_) => Vec::new(),
    }
}

impl HostEnd {
    fn send(&mut self, msg: Message, about: Option<About>, t: f64) {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        self.pending.extend_from_slice(&encode(seq, &msg));
        if let Some(a) = about {
            self.about.insert(seq, a);
            self.outstanding.insert(seq, (Sent { msg, at: t }, a));
        }
    }
}

/// The host's mutable state during a run.
struct Runner<'a, const M: usize, Mi: Mission<M>> {
    mission: &'a mut Mi,
    cfg: HilConfig,
    host: HostEnd,
    summary: HilSummary,
    active: Option<Streamed<M>>,
    candidate: Option<Streamed<M>>,
    next_id: u16,
    latest_bounds: Option<(Vec<f32>, Vec<f32>)>,
    /// New bounds whose re-plan was not flown (no certified plan, missed, refused): asked
    /// once more, from a later knot, unless newer bounds arrive first.
    retry_bounds: Option<(Vec<f32>, Vec<f32>)>,
    /// The last bounds asked again ([`Runner::retry_bounds`]): a second failure on them is
    /// not retried.
    retried: Option<(Vec<f32>, Vec<f32>)>,
    /// A refinement came back and the node has not taken it (yet, or at all: no certified
    /// plan, no gain, too late, refused): no further refinement until the node takes a plan
    /// or a re-plan on new bounds comes back.
    refinement_blocked: bool,
    last_heartbeat: f64,
    end: f64,
    last_telemetry: Option<Telemetry>,
    hello: Message,
    planning: f64,
    true_theta: Vec<f64>,
    job: Option<InFlight<M, Mi::Candidate>>,
    /// The largest planning latency so far (wall s).
    latency_estimate: f64,
    /// The node's last Hello.
    node_hello: Option<Hello>,
    /// The node answered a Hello with `Nack ModelMismatch`: it runs another model.
    mismatch: bool,
}

/// A re-plan running on the planner's thread.
struct InFlight<const M: usize, C> {
    handle: std::thread::JoinHandle<Replan<M, C>>,
    started: std::time::Instant,
    request: Request,
}

/// What a re-plan was asked for.
struct Request {
    /// The box.
    bounds: (Vec<f32>, Vec<f32>),
    /// The end of the plan in flight when it was asked (s).
    replaced_end: f64,
    /// Mission time it was asked (s).
    requested_at: f64,
    /// A refinement on the same box ([`Mission::refinable`]).
    refines: bool,
}

/// Drops every outstanding frame of plan `p`.
fn forget(host: &mut HostEnd, p: u16) {
    host.outstanding.retain(|_, (_, a)| match a {
        About::Model(q) | About::Segment(q, _) => *q != p,
    });
}

impl<const M: usize, Mi: Mission<M>> Runner<'_, M, Mi> {
    /// Host → node traffic due at host time `t` (plant time `t_us`).
    fn pump_down(&mut self, t: f64, t_us: u32) -> Vec<u8> {
        if t - self.last_heartbeat >= self.cfg.heartbeat {
            self.host.send(self.hello.clone(), None, t);
            self.last_heartbeat = t;
        }
        for s in [&mut self.active, &mut self.candidate]
            .into_iter()
            .flatten()
        {
            for seg in s.due(t_us, self.cfg.lookahead) {
                let about = About::Segment(seg.plan, seg.index);
                self.host.send(Message::PlanSegment(seg), Some(about), t);
            }
        }
        let stale: Vec<u16> = self
            .host
            .outstanding
            .iter()
            .filter(|(_, (s, _))| t - s.at >= self.cfg.retransmit_after)
            .map(|(seq, _)| *seq)
            .collect();
        for seq in stale {
            if let Some((s, about)) = self.host.outstanding.remove(&seq) {
                self.summary.retransmissions += 1;
                self.host.send(s.msg, Some(about), t);
            }
        }
        std::mem::take(&mut self.host.pending)
    }

    fn reject_candidate(&mut self, t: f64, why: String, retry: bool, log: &mut impl FnMut(&str)) {
        let Some(c) = self.candidate.take() else {
            return;
        };
        self.mission.reject();
        if let Some(r) = self.summary.plans.iter_mut().find(|r| r.plan == c.id) {
            r.outcome = format!("rejected: {why}");
            if retry {
                let (bounds, refines) = ((r.theta_lo.clone(), r.theta_hi.clone()), r.refines);
                self.retry_later(bounds, refines);
            }
        }
        log(&format!("t = {t:.3} s: plan {} dropped: {why}", c.id));
        forget(&mut self.host, c.id);
    }

    /// A re-plan on `bounds` was not flown (no certified plan, back too late, refused as
    /// `Stale` or `TubeCheckFailed`, never taken): unless it refined the plan in flight,
    /// newer bounds are waiting, or these bounds were asked again already, ask them once
    /// more (the node reports bounds only when they shrink, so without a retry the box would
    /// wait for the next report, or for ever once identification has converged). Bounds
    /// with no re-plan to make (no knot left ahead: `Mission::replan_job` gives none) are
    /// not retried.
    fn retry_later(&mut self, bounds: (Vec<f32>, Vec<f32>), refines: bool) {
        if !refines && self.latest_bounds.is_none() && self.retried.as_ref() != Some(&bounds) {
            self.retry_bounds = Some(bounds);
        }
    }

    /// Node → host traffic (the node's host-link bytes as `link` delivered them).
    fn absorb_up<L: NodeLink>(
        &mut self,
        bytes: &[u8],
        t: f64,
        link: &FaultyLink<L>,
        log: &mut impl FnMut(&str),
    ) {
        let mut received = Vec::new();
        self.host.rx.feed(bytes, |r| {
            if let Ok(f) = r {
                received.push(f);
            }
        });
        for f in received {
            if !link.intact(Direction::Up, &f) {
                self.summary.accepted_corrupt_frames += 1;
            }
            self.on_message(f.message, t, log);
        }
    }

    fn on_message(&mut self, message: Message, t: f64, log: &mut impl FnMut(&str)) {
        match message {
            Message::Ack(a) => {
                self.host.outstanding.remove(&a.seq);
            }
            Message::Nack(n) => {
                *self
                    .summary
                    .nacks
                    .entry(format!("{:?}", n.reason))
                    .or_default() += 1;
                let about = self.host.about.get(&n.seq).copied();
                let sent = self.host.outstanding.remove(&n.seq);
                let plan = match about {
                    Some(About::Model(p) | About::Segment(p, _)) => Some(p),
                    None => None,
                };
                self.mismatch |= n.reason == NackReason::ModelMismatch;
                match n.reason {
                    // Transient: the model update or a predecessor is missing, or the buffer
                    // is full. Resend with the next retransmissions.
                    NackReason::BufferFull | NackReason::OutOfOrder | NackReason::UnknownPlan => {
                        if let Some((s, a)) = sent {
                            let at = t - self.cfg.retransmit_after;
                            self.host
                                .outstanding
                                .insert(n.seq, (Sent { msg: s.msg, at }, a));
                        }
                    }
                    reason if plan.is_some() && plan == self.candidate.as_ref().map(|c| c.id) => {
                        self.summary.missed_switches += u32::from(reason == NackReason::Stale);
                        // A refusal that a later start can cure (too late, or the state
                        // outside the plan's first tube at the switch) is worth a retry;
                        // one about the plan itself (its box, its content) would recur.
                        let retry =
                            matches!(reason, NackReason::Stale | NackReason::TubeCheckFailed);
                        self.reject_candidate(t, format!("{reason:?}"), retry, log);
                    }
                    _ => {}
                }
            }
            Message::Telemetry(tel) => {
                self.summary.violations = self.summary.violations.max(tel.faults.tube_exits);
                if self.candidate.as_ref().is_some_and(|c| c.id == tel.plan) {
                    if let Some(c) = self.candidate.take() {
                        self.mission.confirm();
                        self.refinement_blocked = false;
                        self.end = c.plan.t_end();
                        if let Some(r) = self.summary.plans.iter_mut().find(|r| r.plan == c.id) {
                            r.outcome = "flown".into();
                        }
                        if c.id != 0 {
                            self.summary.replans += 1;
                        }
                        log(&format!(
                            "t = {t:.3} s: node flies plan {} (ends at {:.3} s)",
                            c.id,
                            c.plan.t_end()
                        ));
                        if let Some(old) = self.active.take() {
                            forget(&mut self.host, old.id);
                        }
                        self.active = Some(c);
                    }
                }
                self.last_telemetry = Some(tel);
            }
            Message::ParameterBounds(pb) => {
                let inside = self.true_theta.iter().enumerate().all(|(j, v)| {
                    pb.theta_lo.get(j).is_some_and(|lo| f64::from(*lo) <= *v)
                        && pb.theta_hi.get(j).is_some_and(|hi| *v <= f64::from(*hi))
                });
                self.summary.truth_always_inside &= inside;
                self.summary.final_theta_lo = pb.theta_lo.iter().map(|v| f64::from(*v)).collect();
                self.summary.final_theta_hi = pb.theta_hi.iter().map(|v| f64::from(*v)).collect();
                self.summary.bounds_history.push(BoundsReport {
                    t,
                    lo: self.summary.final_theta_lo.clone(),
                    hi: self.summary.final_theta_hi.clone(),
                });
                self.latest_bounds = Some((pb.theta_lo.to_vec(), pb.theta_hi.to_vec()));
                self.retry_bounds = None;
            }
            Message::Fault(fc) => {
                *self
                    .summary
                    .faults
                    .entry(format!("{:?}", fc.code))
                    .or_default() += 1;
                if fc.code == FaultCode::TubeExit {
                    self.summary.violations = self.summary.violations.max(1);
                }
            }
            Message::Hello(h) => self.node_hello = Some(h),
            _ => {}
        }
    }

    /// An error when the node has refused this host's Hello: it runs another model (kind,
    /// id or dimensions), so nothing it does would be about this mission.
    fn check_model(&self) -> Result<(), Error> {
        if !self.mismatch {
            return Ok(());
        }
        let show = |h: &Hello| {
            format!(
                "{:?} id {:#06x} (m {}, p {})",
                h.model, h.model_id, h.outputs, h.params
            )
        };
        let mine = match &self.hello {
            Message::Hello(h) => show(h),
            _ => String::new(),
        };
        let node = self.node_hello.as_ref().map_or("?".into(), show);
        Err(Error::ModelMismatch {
            node,
            mission: mine,
        })
    }

    /// Re-plans on new bounds when no candidate and no job is in flight; takes back a
    /// finished job.
    fn maybe_replan(&mut self, t: f64, log: &mut impl FnMut(&str)) -> Result<(), Error> {
        // A candidate the node never took (its Nack lost): give up a second after its start.
        if let (Some(c), Some(tel)) = (&self.candidate, &self.last_telemetry) {
            if c.id != 0 && t > c.plan.t0 + 1.0 && tel.plan != c.id {
                self.summary.missed_switches += 1;
                self.reject_candidate(t, "not taken".into(), true, log);
            }
        }
        if self.job.as_ref().is_some_and(|j| j.handle.is_finished()) {
            if let Some(j) = self.job.take() {
                let latency = j.started.elapsed().as_secs_f64();
                let r = j
                    .handle
                    .join()
                    .map_err(|_| Error::Invalid("the planner thread panicked".into()))?;
                self.take_replan(t, r, latency, j.request, log)?;
            }
        }
        if self.candidate.is_some() || self.job.is_some() {
            return Ok(());
        }
        let Some(a) = &self.active else {
            return Ok(());
        };
        // New bounds (or bounds whose re-plan was not flown, once more), or else a
        // refinement of a plan stopped by its iteration budget.
        let fresh = self
            .latest_bounds
            .take()
            .or_else(|| {
                let b = self.retry_bounds.take()?;
                self.retried = Some(b.clone());
                Some(b)
            })
            .filter(|(lo, hi)| *lo != a.plan.theta_lo || *hi != a.plan.theta_hi);
        let refines = fresh.is_none();
        let Some((lo, hi)) = fresh.or_else(|| {
            (!self.refinement_blocked && self.mission.refinable())
                .then(|| (a.plan.theta_lo.clone(), a.plan.theta_hi.clone()))
        }) else {
            return Ok(());
        };
        let replaced_end = a.plan.t_end();
        let lead = match self.cfg.clock {
            Clock::LockStep => self.cfg.replan_lead,
            Clock::Wall { speed } => self.cfg.replan_lead.max(
                speed * (self.cfg.latency_factor * self.latency_estimate + self.cfg.replan_margin),
            ),
        };
        let Some(job) = self.mission.replan_job(t + lead, &lo, &hi)? else {
            self.refinement_blocked = refines;
            return Ok(());
        };
        let request = Request {
            bounds: (lo, hi),
            replaced_end,
            requested_at: t,
            refines,
        };
        let started = std::time::Instant::now();
        match self.cfg.clock {
            Clock::LockStep => {
                let r = job();
                let latency = started.elapsed().as_secs_f64();
                self.take_replan(t, r, latency, request, log)
            }
            Clock::Wall { .. } => {
                self.job = Some(InFlight {
                    handle: std::thread::spawn(job),
                    started,
                    request,
                });
                Ok(())
            }
        }
    }

    /// A re-plan is back at host time `t`: stream it, or discard it when it is too late
    /// for its first knot.
    fn take_replan(
        &mut self,
        t: f64,
        r: Replan<M, Mi::Candidate>,
        latency: f64,
        request: Request,
        log: &mut impl FnMut(&str),
    ) -> Result<(), Error> {
        let Request {
            bounds: (lo, hi),
            replaced_end,
            requested_at,
            refines,
        } = request;
        self.planning += latency;
        self.summary.replan_latency_ms.push(latency * 1e3);
        self.latency_estimate = self.latency_estimate.max(latency);
        // After a refinement comes back, no further one until the node takes it (or new
        // bounds arrive): one that brings nothing — no certified plan, no gain, one too
        // late, one refused — would bring nothing again.
        self.refinement_blocked = refines;
        let Some((p, c)) = r? else {
            self.retry_later((lo, hi), refines);
            return Ok(());
        };
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1) % u16::MAX;
        let mut record = PlanRecord {
            plan: id,
            t_start: p.t0,
            t_end: p.t_end(),
            replaced_end,
            requested_at,
            ready_at: t,
            theta_lo: lo,
            theta_hi: hi,
            solve_ms: p.solve_ms,
            refines,
            outcome: "pending".into(),
        };
        // A refinement that does not arrive sooner than the plan it would replace is not
        // streamed (it would be a switch for nothing) and ends the refinements.
        if refines && p.t_end() >= replaced_end - NO_GAIN {
            record.outcome = format!(
                "no gain: arrives at {:.6} s, the plan in flight at {replaced_end:.6} s",
                p.t_end()
            );
            log(&format!("t = {t:.3} s: refinement {id} {}", record.outcome));
            self.summary.plans.push(record);
            return Ok(());
        }
        if matches!(self.cfg.clock, Clock::Wall { .. }) && p.t0 - t < self.cfg.send_window {
            self.summary.missed_switches += 1;
            record.outcome = format!(
                "missed: back at {t:.3} s, {:.0} ms of planning, for a first knot at {:.3} s",
                latency * 1e3,
                p.t0
            );
            log(&format!("t = {t:.3} s: plan {id} {}", record.outcome));
            let bounds = (record.theta_lo.clone(), record.theta_hi.clone());
            self.summary.plans.push(record);
            self.retry_later(bounds, refines);
            return Ok(());
        }
        self.mission.adopt(c);
        log(&format!(
            "t = {t:.3} s: {} {:?}..{:?}: plan {id} from {:.3} s, {}",
            if refines { "refining" } else { "bounds" },
            record.theta_lo,
            record.theta_hi,
            p.t0,
            self.mission.describe_candidate()
        ));
        self.summary.plans.push(record);
        self.host.send(
            Message::ModelUpdate(p.model_update(id)),
            Some(About::Model(id)),
            t,
        );
        self.candidate = Some(Streamed::new(id, p));
        Ok(())
    }
}

/// A refinement must arrive at least this much sooner than the plan it would replace to be
/// streamed (s; the node's clock counts whole microseconds).
pub const NO_GAIN: f64 = 1e-6;

/// Pre-flight exchanges allowed before the first plan's model and first segment are on
/// the node (each one control period of host time; the plant clock has not started).
pub const PREFLIGHT_TICKS: usize = 5000;

/// Runs one adaptive mission host-in-the-loop. `true_theta` is only used to check that the
/// reported boxes keep the truth. Before the plant clock starts, the host streams the first
/// plan until the node has acknowledged its model and first segment (pre-flight; the
/// vehicle waits), so a lossy link cannot make the first plan start in the past.
#[allow(clippy::too_many_arguments)]
pub fn run<const M: usize>(
    mission: &mut impl Mission<M>,
    link: &mut (impl NodeLink + ?Sized),
    plant: &impl Plant<M>,
    disturbance: &Disturbance<M>,
    sensor: &mut AccelSensor<M>,
    true_theta: &[f64],
    cfg: &HilConfig,
    mut log: impl FnMut(&str),
) -> Result<HilSummary, Error> {
    if let Clock::Wall { speed } = cfg.clock {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(Error::Invalid(format!(
                "the wall-clock speed must be a positive number, not {speed}"
            )));
        }
    }
    let mut link = FaultyLink::new(link, cfg.faults);
    let wall = std::time::Instant::now();
    let clock = std::time::Instant::now();
    let first = mission.first_plan()?;
    let planning = clock.elapsed().as_secs_f64();
    let x0 = OutputState::new(SVector::from(first.y[0]), SVector::from(first.ydot[0]));
    let hello = Message::Hello(Hello {
        model: mission.kind(),
        model_id: mission.model_id(),
        outputs: M as u8,
        params: first.theta_lo.len() as u8,
        segment_capacity: 0,
        control_period_us: (cfg.control_dt * 1e6).round() as u32,
    });
    let mut r = Runner {
        cfg: *cfg,
        host: HostEnd {
            seq: 0,
            bus_seq: 0,
            rx: FrameReceiver::new(),
            bus_rx: FrameReceiver::new(),
            outstanding: BTreeMap::new(),
            about: HashMap::new(),
            pending: Vec::new(),
            bus_frames: 0,
        },
        summary: HilSummary {
            true_theta: true_theta.to_vec(),
            truth_always_inside: true,
            node_static_bytes: link.node_static_bytes(),
            ..HilSummary::default()
        },
        active: None,
        candidate: None,
        next_id: 1,
        latest_bounds: None,
        retry_bounds: None,
        retried: None,
        refinement_blocked: false,
        last_heartbeat: f64::NEG_INFINITY,
        end: first.t_end(),
        last_telemetry: None,
        hello,
        planning,
        true_theta: true_theta.to_vec(),
        job: None,
        latency_estimate: planning,
        node_hello: None,
        mismatch: false,
        mission,
    };
    r.summary.plans.push(PlanRecord {
        plan: 0,
        t_start: first.t0,
        t_end: first.t_end(),
        replaced_end: first.t_end(),
        requested_at: 0.0,
        ready_at: 0.0,
        theta_lo: first.theta_lo.clone(),
        theta_hi: first.theta_hi.clone(),
        solve_ms: first.solve_ms,
        refines: false,
        outcome: "pending".into(),
    });
    r.host.send(
        Message::ModelUpdate(first.model_update(0)),
        Some(About::Model(0)),
        0.0,
    );
    r.candidate = Some(Streamed::new(0, first));
    let h = cfg.control_dt;
    let h_us = (h * 1e6).round() as u32;

    // Pre-flight: host time runs, the plant clock does not.
    let mut host_t = 0.0;
    let on_node = |r: &Runner<'_, M, _>| {
        !r.host
            .outstanding
            .values()
            .any(|(_, a)| matches!(a, About::Model(0) | About::Segment(0, 0)))
    };
    let mut ticks = 0;
    while !on_node(&r) {
        ticks += 1;
        if ticks > PREFLIGHT_TICKS {
            return Err(Error::Invalid(format!(
                "the node did not take the first plan in {PREFLIGHT_TICKS} exchanges"
            )));
        }
        let down = r.pump_down(host_t, 0);
        let replies = link.exchange(&down, &[])?;
        r.absorb_up(&replies.host, host_t, &link, &mut log);
        r.check_model()?;
        host_t += h;
    }
    let t_offset = host_t;
    let loop_start = std::time::Instant::now();

    let substeps = cfg.substeps.max(1);
    let mut x = x0;
    let mut u = SVector::<f64, M>::zeros();
    let mut step: u32 = 0;
    loop {
        let t_us = step * h_us;
        let t = f64::from(t_us) * 1e-6;
        if t >= r.end {
            break;
        }
        let down = r.pump_down(t_offset + t, t_us);
        // The bus: measurement in, command out.
        let d = disturbance.value(t, &SVector::zeros());
        let accel_true = plant.accel(&x, &u, &d);
        let accel = sensor.measure(&accel_true);
        let meas = Message::Measurement(Measurement {
            t_us,
            y: values(x.y.iter().map(|v| *v as f32)),
            ydot: values(x.ydot.iter().map(|v| *v as f32)),
            accel: values(accel.iter().map(|v| *v as f32)),
        });
        let bus = encode(r.host.bus_seq, &meas);
        r.host.bus_seq = r.host.bus_seq.wrapping_add(1);
        r.host.bus_frames += 1;
        let replies = link.exchange(&down, &bus)?;
        if let Some(t) = replies.timing {
            r.summary.timings.push(t);
        }
        for f in &replies.accepted_by_node {
            if !link.intact(Direction::Down, f) {
                r.summary.accepted_corrupt_frames += 1;
            }
        }
        let mut got_command = false;
        r.host.bus_rx.feed(&replies.bus, |res| {
            if let Ok(Frame {
                message: Message::Command(c),
                ..
            }) = res
            {
                if c.u.len() == M && c.u.iter().all(|v| v.is_finite()) {
                    u = SVector::from_iterator(c.u.iter().map(|v| f64::from(*v)));
                    got_command = true;
                }
            }
        });
        r.summary.missing_commands += u64::from(!got_command);
        if cfg.record_trace {
            r.summary.trace.push(TraceRow {
                t,
                y: x.y.iter().copied().collect(),
                ydot: x.ydot.iter().copied().collect(),
                u: u.iter().copied().collect(),
                d: d.iter().copied().collect(),
                accel_true: accel_true.iter().copied().collect(),
                accel_measured: accel.iter().copied().collect(),
            });
        }
        r.absorb_up(&replies.host, t, &link, &mut log);
        r.check_model()?;
        r.maybe_replan(t, &mut log)?;
        // The plant.
        x = hold_period(
            plant,
            t,
            &x,
            &u,
            h,
            substeps,
            &mut |tt, _| disturbance.value(tt, &SVector::zeros()),
            &mut |_, x| {
                if let Some(depth) = r.mission.penetration(&x.y) {
                    r.summary.collisions += 1;
                    r.summary.max_penetration = r.summary.max_penetration.max(depth);
                }
            },
        );
        step += 1;
        if let Clock::Wall { speed } = cfg.clock {
            // The next period starts at its place on the wall clock.
            let schedule =
                std::time::Duration::from_secs_f64(f64::from(step * h_us) * 1e-6 / speed);
            let now = loop_start.elapsed();
            if now < schedule {
                std::thread::sleep(schedule - now);
            } else {
                let lag = (now - schedule).as_secs_f64();
                r.summary.max_lag_ms = r.summary.max_lag_ms.max(lag * 1e3);
                r.summary.late_periods += u64::from(lag > h / speed);
            }
        }
    }
    // A re-plan still running when the mission ends is waited for and left unused.
    if let Some(j) = r.job.take() {
        let _ = j.handle.join();
    }
    let mut summary = r.summary;
    let host = r.host;
    let last_telemetry = r.last_telemetry;
    let planning = r.planning;
    summary.preflight_exchanges = ticks;
    summary.sim_seconds = f64::from(step * h_us) * 1e-6;
    let (down, up) = link.stats();
    // Every host-link frame offered to the link, both ways, and every bus frame.
    summary.frames_sent = down.frames + up.frames + host.bus_frames;
    summary.bus_frames = host.bus_frames;
    summary.link_down = down;
    summary.link_up = up;
    summary.frames_rejected = u64::from(host.rx.stats().rejected())
        + u64::from(host.bus_rx.stats().rejected())
        + last_telemetry
            .as_ref()
            .map_or(0, |t| u64::from(t.faults.frames_rejected));
    summary.final_plan = last_telemetry.as_ref().map(|t| t.plan);
    summary.node_counters = last_telemetry.as_ref().map(|t| t.faults);
    if let Some(p0) = summary.plans.first() {
        if summary.final_theta_lo.is_empty() {
            summary.final_theta_lo = p0.theta_lo.iter().map(|v| f64::from(*v)).collect();
            summary.final_theta_hi = p0.theta_hi.iter().map(|v| f64::from(*v)).collect();
        }
        summary.reduction_percent = (0..p0.theta_lo.len())
            .map(|j| {
                let w0 = f64::from(p0.theta_hi[j]) - f64::from(p0.theta_lo[j]);
                let w = summary.final_theta_hi[j] - summary.final_theta_lo[j];
                if w0 > 0.0 {
                    100.0 * (1.0 - w / w0)
                } else {
                    0.0
                }
            })
            .collect();
    }
    summary.wall_seconds = wall.elapsed().as_secs_f64();
    summary.planning_seconds = planning;
    summary.realtime_factor = summary.sim_seconds / summary.wall_seconds.max(1e-9);
    // In wall-clock mode the planner runs beside the loop and does not stop it.
    let stopped = match cfg.clock {
        Clock::LockStep => planning,
        Clock::Wall { .. } => 0.0,
    };
    summary.realtime_factor_without_planning =
        summary.sim_seconds / (summary.wall_seconds - stopped).max(1e-9);
    (summary.clock, summary.speed) = match cfg.clock {
        Clock::LockStep => ("lock-step".into(), None),
        Clock::Wall { speed } => ("wall".into(), Some(speed)),
    };
    summary.arrivals = summary
        .plans
        .iter()
        .filter(|p| p.outcome == "flown")
        .map(|p| p.t_end)
        .collect();
    Ok(summary)
}

/// How two runs of the same scenario compare, period by period.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Agreement {
    /// Periods compared.
    pub periods: usize,
    /// Largest `|u_a − u_b|` over periods and outputs.
    pub max_command_difference: f64,
    /// Largest `|y_a − y_b|`.
    pub max_output_difference: f64,
    /// Largest `|ẏ_a − ẏ_b|`.
    pub max_rate_difference: f64,
    /// Every command and state equal bit for bit, the same number of periods, and at least
    /// one period recorded (runs without [`HilConfig::record_trace`] are never identical:
    /// there is nothing to compare).
    pub bit_identical: bool,
    /// The same plans were computed and flown.
    pub same_plans: bool,
}

/// Compares two recorded runs (both with [`HilConfig::record_trace`]).
pub fn compare(a: &HilSummary, b: &HilSummary) -> Agreement {
    let mut g = Agreement {
        periods: a.trace.len().min(b.trace.len()),
        bit_identical: a.trace.len() == b.trace.len() && !a.trace.is_empty(),
        same_plans: a.plans.len() == b.plans.len()
            && a.plans.iter().zip(&b.plans).all(|(p, q)| {
                p.t_start == q.t_start && p.theta_lo == q.theta_lo && p.theta_hi == q.theta_hi
            }),
        ..Agreement::default()
    };
    let diff = |x: &[f64], y: &[f64]| {
        x.iter()
            .zip(y)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
    };
    for (p, q) in a.trace.iter().zip(&b.trace) {
        g.max_command_difference = g.max_command_difference.max(diff(&p.u, &q.u));
        g.max_output_difference = g.max_output_difference.max(diff(&p.y, &q.y));
        g.max_rate_difference = g.max_rate_difference.max(diff(&p.ydot, &q.ydot));
        g.bit_identical &= p == q;
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two runs without a recorded trace are not "bit-identical": there was nothing to
    /// compare (a processor-in-the-loop check must record the trace).
    #[test]
    fn runs_without_a_trace_are_never_bit_identical() {
        let empty = HilSummary::default();
        let a = compare(&empty, &empty);
        assert_eq!(a.periods, 0);
        assert!(!a.bit_identical);
        let row = TraceRow::default();
        let one = HilSummary {
            trace: vec![row.clone(), row],
            ..HilSummary::default()
        };
        assert!(compare(&one, &one).bit_identical);
        assert!(!compare(&one, &empty).bit_identical);
    }
}
