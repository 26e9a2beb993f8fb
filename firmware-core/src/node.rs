//! The controller node (DESIGN "The node", SPEC §7): everything the microcontroller does
//! with the frames it receives, in three calls per control period so that nothing delays a
//! command:
//!
//! ```text
//! handle(Bus, Measurement)   validate (lengths, finite, plausible, time increasing) ─▶ switch to
//!                            a pending plan whose start has come, after |s| ≤ Φ0, |ỹ| ≤ Ω0 ─▶
//!                            link timeout ─▶ reference and α ─▶ u (control_period step 1)
//!                            ─▶ Command                                  (the latency path)
//! finish_period()            free the flown segments ─▶ monitor, forcing bound with the
//!                            held-command excess, tube step (control_period steps 2–4)
//!                            ─▶ Telemetry (every `telemetry_every` periods with a plan)
//!                            ─▶ SMID sample (x_k, u_{k−1}, a_k)
//! identify()                 SMID update work within its budget ─▶ ParameterBounds when a
//!                            width has dropped by `report_fraction`, Fault when inconsistent
//! ```
//!
//! [`Endpoint::receive`] calls `finish_period` right after it has sent the Command, and
//! [`Endpoint::idle`] calls `identify` (the firmware: after each exchange, or at a lower
//! priority on hardware).
//!
//! **Channels** ([`Channel`]). The sensor bus carries Measurements in and Commands out, and
//! nothing else: any other frame arriving on the bus is dropped and counted
//! (`bus_frames_refused`), with no reply and no state change. The host link carries
//! everything else; a Measurement there is Nacked (`WrongChannel`) and counted
//! (`host_frames_refused`) without driving the controller. Only host-link frames the node
//! takes (a Hello for its own model, ModelUpdate, PlanSegment, ConfigRequest) re-arm the
//! link timer.
//!
//! **The tube's certificate.** A period of the flown plan that goes without its sound tube
//! step (a rejected measurement, a refused controller or tube step) leaves the node holding a
//! tube that is no bound: it says so once (`Fault TubeUncertified`), counts such periods and
//! claims no output inside in its Telemetry until the next plan starts.
//!
//! **Plans and honest Acks.** Plans arrive as segments ([`crate::plan_buffer`]) with a
//! [`ModelUpdate`] carrying the box `Θ` and `Φ0`, `Ω0` they were computed with. Plan and
//! model switch together at the plan's first knot, and only if the plan's box contains the
//! box SMID has identified (then it contains the truth) and the state is inside the new
//! tube; otherwise the plan is dropped and its `ModelUpdate` frame is Nacked with the reason.
//! An Ack means the content was taken: a repeat of a held ModelUpdate or segment is Acked
//! only when it equals what the node holds (else `ConflictingRepeat`), every segment is
//! validated before it is compared, a segment already flown gets `AlreadyFlown` and one
//! after the segment marked `last` `PastLastSegment` (both final). When the buffer runs out
//! (link loss, or the plan's end) the node holds the last knot's position at rest and says
//! so. A rejected measurement is answered with the previous command, so the actuator always
//! has a defined, finite command. Every capacity is a const generic: `W` SMID samples, `S`
//! plan segments.

use crate::boundary_layer::SlidingGains;
use crate::control_period::{PeriodReference, Tracker};
use crate::model::{Model, OutputState, ParamBox, Uncertainty};
use crate::plan_buffer::{PlanBuffer, Segment, SegmentError};
use crate::protocol::{
    values, Ack, Command, ConfigReport, Fault, FaultCode, FaultCounters, Frame, Hello, Measurement,
    Message, ModelKind, ModelUpdate, Nack, NackReason, NodeMode, ParameterBounds, PlanSegment,
    Telemetry,
};
use crate::smid::{Identifier, Sample, Schedule, Smid, SmidStatus};
use crate::tube::{BandwidthLimits, TubeState};
use crate::{InputError, Real};
use nalgebra::SVector;

/// Replies of the command phase at most: Command, the Nack of a plan refused at its switch,
/// LinkLost, PlanExhausted, ControllerError (or Command, MeasurementRejected and
/// TubeUncertified).
pub const COMMAND_REPLIES: usize = 5;
/// Replies of [`Node::finish_period`] at most: TubeExit, ControllerError, TubeUncertified,
/// Telemetry.
pub const FINISH_REPLIES: usize = 4;
/// Replies of [`Node::identify`] at most: ParameterBounds or SmidInconsistent.
pub const IDENTIFY_REPLIES: usize = 1;
/// Replies to one host-link frame at most: the node's Hello and a ModelMismatch Nack.
pub const HOST_REPLIES: usize = 2;
/// The outbox of one call: the most any single call produces.
pub const MAX_REPLIES: usize = COMMAND_REPLIES;
const _: () = assert!(
    MAX_REPLIES >= FINISH_REPLIES && MAX_REPLIES >= IDENTIFY_REPLIES && MAX_REPLIES >= HOST_REPLIES
);

/// Messages produced by one call (a Command first, when there is one).
pub type Outbox = heapless::Vec<Message, MAX_REPLIES>;

/// `u16::MAX`: no plan.
pub const NO_PLAN: u16 = u16::MAX;

/// Fixed configuration of a node (what the firmware is built or set up with).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig<T: Real, const M: usize, const P: usize> {
    /// Model structure announced in Hello (a shipped kind only with its own `m`, `p`).
    pub kind: ModelKind,
    /// The id announced with a `User` kind (0 for a shipped kind): the host's Hello must
    /// carry the same.
    pub model_id: u16,
    /// `λ`, `η`.
    pub gains: SlidingGains<T, M>,
    /// Prior parameter box `Θ⁰` (SMID starts here) and disturbance bound `D`.
    pub prior: Uncertainty<T, M, P>,
    /// Accelerometer noise bound `N`.
    pub noise_bound: SVector<T, M>,
    /// Bandwidth limits every plan must respect.
    pub limits: BandwidthLimits<T>,
    /// Control period `h` (µs); the tube step spans `[t, t + h]`.
    pub control_period_us: u32,
    /// SMID samples every this many control steps (0: no SMID).
    pub smid_sample_every: u16,
    /// SMID updates every this many samples.
    pub smid_update_every: u16,
    /// Units of SMID update work per control period ([`crate::smid::Smid::step`]: one per
    /// LP pivot or LP started; the row transformation takes a period of its own).
    pub smid_budget: u16,
    /// Send ParameterBounds when some parameter's width is at most `(1 − f)` times its width
    /// at the last report.
    pub report_fraction: T,
    /// Telemetry every this many control steps (0: never).
    pub telemetry_every: u16,
    /// LinkLost after this long without a host frame (µs of plant time).
    pub link_timeout_us: u32,
    /// Plausibility limits of a measurement: `|y| ≤ y_max`, `|ẏ| ≤ ydot_max`, `|a| ≤ accel_max`.
    pub y_max: SVector<T, M>,
    /// See `y_max`.
    pub ydot_max: SVector<T, M>,
    /// See `y_max`.
    pub accel_max: SVector<T, M>,
}

#[derive(Clone, Debug, PartialEq)]
struct PlanModel<T: Real, const M: usize, const P: usize> {
    id: u16,
    seq: u16,
    unc: Uncertainty<T, M, P>,
    tube0: TubeState<T, M>,
    /// The update as received, for the honest repeat test.
    wire: ModelUpdate,
}

/// What the command phase leaves for [`Node::finish_period`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pending<T: Real, const M: usize> {
    t_us: u32,
    x: OutputState<T, M>,
    accel: SVector<T, M>,
    /// The input applied when `accel` was measured.
    u_applied: SVector<T, M>,
    /// The period's reference and command, when a plan is flown.
    flown: Option<(
        PeriodReference<T, M>,
        crate::boundary_layer::ControlOutput<T, M>,
    )>,
    /// The command as sent (rounded to the wire's f32): what the plant holds.
    u_sent: SVector<T, M>,
}

/// The controller node: `M` outputs, `P` parameters, SMID window `W`, `S` plan segments.
#[derive(Clone, Debug)]
pub struct Node<T: Real, Mo, const M: usize, const P: usize, const W: usize, const S: usize> {
    cfg: NodeConfig<T, M, P>,
    model: Mo,
    plans: PlanBuffer<T, M, S>,
    active: Option<PlanModel<T, M, P>>,
    pending_plan: Option<PlanModel<T, M, P>>,
    tracker: Option<Tracker<T, M>>,
    identifier: Identifier<T, M, P, W>,
    reported: ParamBox<T, P>,
    last_t: Option<u32>,
    last_host_t: Option<u32>,
    link_lost: bool,
    u_prev: SVector<T, M>,
    mode: NodeMode,
    inside: bool,
    steps: u32,
    period: Option<Pending<T, M>>,
    /// The tube is a certified bound (module docs: lost after a period without its step).
    certified: bool,
    faults: FaultCounters,
    last_telemetry: Option<Telemetry>,
}

fn wire<T: Real, const M: usize, const C: usize>(v: &SVector<T, M>) -> heapless::Vec<f32, C> {
    values(v.iter().map(|x| x.to_f64() as f32))
}

fn vector<T: Real, const N: usize>(v: &[f32]) -> Result<SVector<T, N>, NackReason> {
    if v.len() != N {
        return Err(NackReason::WrongDimensions);
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(NackReason::InvalidValue);
    }
    Ok(SVector::from_iterator(
        v.iter().map(|&x| T::lit(f64::from(x))),
    ))
}

fn bump(counter: &mut u32) {
    *counter = counter.saturating_add(1);
}

impl<
        T: Real,
        Mo: Model<T, M, P>,
        const M: usize,
        const P: usize,
        const W: usize,
        const S: usize,
    > Node<T, Mo, M, P, W, S>
{
    /// A node with no plan (commands zero until a plan starts).
    pub fn new(cfg: NodeConfig<T, M, P>, model: Mo) -> Result<Self, InputError> {
        if cfg.control_period_us == 0 {
            return Err(InputError::NotPositive("control_period_us"));
        }
        // A shipped kind is announced only with its own dimensions and id 0: a user's
        // model cannot pass for one.
        if let Some(dims) = cfg.kind.dimensions() {
            if dims != (M, P) || cfg.model_id != 0 {
                return Err(InputError::OutOfRange("kind"));
            }
        }
        let smid = Smid::new(cfg.prior.theta, cfg.noise_bound)?;
        let schedule = Schedule {
            sample_every: cfg.smid_sample_every,
            update_every: cfg.smid_update_every,
            budget: cfg.smid_budget,
        };
        Ok(Self {
            cfg,
            model,
            plans: PlanBuffer::new(),
            active: None,
            pending_plan: None,
            tracker: None,
            identifier: Identifier::new(smid, schedule),
            reported: cfg.prior.theta,
            last_t: None,
            last_host_t: None,
            link_lost: false,
            u_prev: SVector::zeros(),
            mode: NodeMode::Idle,
            inside: true,
            steps: 0,
            period: None,
            certified: true,
            faults: FaultCounters::default(),
            last_telemetry: None,
        })
    }
    /// The node's Hello.
    pub fn hello(&self) -> Hello {
        Hello {
            model: self.cfg.kind,
            model_id: self.cfg.model_id,
            outputs: u8::try_from(M).unwrap_or(u8::MAX),
            params: u8::try_from(P).unwrap_or(u8::MAX),
            segment_capacity: u8::try_from(S).unwrap_or(u8::MAX),
            control_period_us: self.cfg.control_period_us,
        }
    }
    /// The node's configuration and identification state, as a [`ConfigReport`].
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    pub fn config_report(&self) -> ConfigReport {
        let hello = self.hello();
        let c = &self.cfg;
        let f = |x: T| x.to_f64() as f32;
        let theta = self.identifier.smid().theta();
        ConfigReport {
            model: hello.model,
            model_id: hello.model_id,
            outputs: hello.outputs,
            params: hello.params,
            segment_capacity: hello.segment_capacity,
            control_period_us: c.control_period_us,
            link_timeout_us: c.link_timeout_us,
            telemetry_every: c.telemetry_every,
            smid_sample_every: c.smid_sample_every,
            smid_update_every: c.smid_update_every,
            smid_budget: c.smid_budget,
            report_fraction: f(c.report_fraction),
            alpha_lo: f(c.limits.alpha_lo),
            alpha_hi: f(c.limits.alpha_hi),
            alpha_rate_max: f(c.limits.rate_max),
            lambda: wire(c.gains.lambda()),
            eta: wire(c.gains.eta()),
            disturbance: wire(&c.prior.disturbance),
            noise: wire(&c.noise_bound),
            y_max: wire(&c.y_max),
            ydot_max: wire(&c.ydot_max),
            accel_max: wire(&c.accel_max),
            prior_lo: wire(c.prior.theta.lo()),
            prior_hi: wire(c.prior.theta.hi()),
            theta_lo: wire(theta.lo()),
            theta_hi: wire(theta.hi()),
            smid_updates: self.identifier.smid().updates(),
        }
    }
    /// The identified box.
    pub fn theta(&self) -> &ParamBox<T, P> {
        self.identifier.smid().theta()
    }
    /// The identification state (SMID window, box, counters).
    pub fn identifier(&self) -> &Identifier<T, M, P, W> {
        &self.identifier
    }
    /// The active plan's id ([`NO_PLAN`] when none).
    pub fn active_plan(&self) -> u16 {
        self.active.as_ref().map_or(NO_PLAN, |p| p.id)
    }
    /// The pending plan's id ([`NO_PLAN`] when none).
    pub fn pending_plan(&self) -> u16 {
        self.pending_plan.as_ref().map_or(NO_PLAN, |p| p.id)
    }
    /// The tube now (`None` before the first plan starts).
    pub fn tube(&self) -> Option<&TubeState<T, M>> {
        self.tracker.as_ref().map(|t| t.tube())
    }
    /// Fault counters.
    pub fn faults(&self) -> &FaultCounters {
        &self.faults
    }
    /// Mode.
    pub fn mode(&self) -> NodeMode {
        self.mode
    }
    /// Plan segments buffered.
    pub fn buffered(&self) -> usize {
        self.plans.len()
    }
    /// SMID updates so far.
    pub fn smid_updates(&self) -> u32 {
        self.identifier.smid().updates()
    }
    /// The latest telemetry produced.
    pub fn last_telemetry(&self) -> Option<&Telemetry> {
        self.last_telemetry.as_ref()
    }
    /// Records the receivers' rejected-frame count (reported in telemetry).
    pub fn set_frames_rejected(&mut self, n: u32) {
        self.faults.frames_rejected = n;
    }

    /// Queues a reply; a full outbox (impossible by [`MAX_REPLIES`]) is counted, not silent.
    fn send(&mut self, out: &mut Outbox, msg: Message) {
        if out.push(msg).is_err() {
            bump(&mut self.faults.messages_dropped);
        }
    }

    /// Handles one frame received on `channel`; replies go to `out` (module docs). A
    /// Measurement on the bus runs the command phase: the Command is `out`'s first message,
    /// and [`Node::finish_period`] must follow once it is sent.
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    pub fn handle(&mut self, channel: Channel, frame: &Frame, out: &mut Outbox) {
        let seq = frame.seq;
        match (channel, &frame.message) {
            (Channel::Bus, Message::Measurement(m)) => self.command_phase(m, out),
            (Channel::Bus, _) => bump(&mut self.faults.bus_frames_refused),
            (Channel::Host, Message::Measurement(_)) => {
                bump(&mut self.faults.host_frames_refused);
                self.send(
                    out,
                    Message::Nack(Nack {
                        seq,
                        reason: NackReason::WrongChannel,
                    }),
                );
            }
            (Channel::Host, Message::Hello(h)) => {
                let mine = self.hello();
                self.send(out, Message::Hello(mine.clone()));
                if (h.model, h.model_id, h.outputs, h.params)
                    == (mine.model, mine.model_id, mine.outputs, mine.params)
                {
                    self.rearm();
                } else {
                    // A host for another model is not this node's host: no re-arm.
                    bump(&mut self.faults.host_frames_refused);
                    self.send(
                        out,
                        Message::Nack(Nack {
                            seq,
                            reason: NackReason::ModelMismatch,
                        }),
                    );
                }
            }
            (Channel::Host, Message::ModelUpdate(mu)) => {
                self.rearm();
                let r = self.model_update(seq, mu);
                let reply = self.ack(seq, r);
                self.send(out, reply);
            }
            (Channel::Host, Message::PlanSegment(ps)) => {
                self.rearm();
                let r = self.plan_segment(ps);
                let reply = self.ack(seq, r);
                self.send(out, reply);
            }
            (Channel::Host, Message::ConfigRequest(_)) => {
                self.rearm();
                let report = self.config_report();
                self.send(out, Message::ConfigReport(report));
            }
            (Channel::Host, _) => {
                bump(&mut self.faults.host_frames_refused);
                self.send(
                    out,
                    Message::Nack(Nack {
                        seq,
                        reason: NackReason::Unexpected,
                    }),
                );
            }
        }
    }

    fn rearm(&mut self) {
        self.last_host_t = self.last_t.or(Some(0));
        self.link_lost = false;
    }

    fn ack(&mut self, seq: u16, r: Result<(), NackReason>) -> Message {
        match r {
            Ok(()) => Message::Ack(Ack { seq }),
            Err(reason) => {
                if reason.is_transient() {
                    bump(&mut self.faults.transient_nacks);
                } else {
                    bump(&mut self.faults.plans_rejected);
                }
                Message::Nack(Nack { seq, reason })
            }
        }
    }

    fn model_update(&mut self, seq: u16, mu: &ModelUpdate) -> Result<(), NackReason> {
        let held = [self.active.as_ref(), self.pending_plan.as_ref()]
            .into_iter()
            .flatten()
            .find(|p| p.id == mu.plan);
        if let Some(h) = held {
            // A repeat: taken only if it is the update the node holds.
            return if h.wire == *mu {
                Ok(())
            } else {
                Err(NackReason::ConflictingRepeat)
            };
        }
        if mu.plan == NO_PLAN {
            return Err(NackReason::InvalidValue);
        }
        let lo = vector::<T, P>(&mu.theta_lo)?;
        let hi = vector::<T, P>(&mu.theta_hi)?;
        let phi0 = vector::<T, M>(&mu.phi0)?;
        let omega0 = vector::<T, M>(&mu.omega0)?;
        let theta = ParamBox::new(lo, hi).map_err(|_| NackReason::InvalidValue)?;
        let tube0 = TubeState::new(phi0, omega0).map_err(|_| NackReason::InvalidValue)?;
        if !self.theta().is_subset_of(&theta) {
            return Err(NackReason::ModelExcludesIdentifiedSet);
        }
        let unc = Uncertainty {
            theta,
            ..self.cfg.prior
        };
        if let Some(old) = self.pending_plan.take() {
            self.plans.drop_plan(old.id);
        }
        self.pending_plan = Some(PlanModel {
            id: mu.plan,
            seq,
            unc,
            tube0,
            wire: mu.clone(),
        });
        Ok(())
    }

    fn plan_segment(&mut self, ps: &PlanSegment) -> Result<(), NackReason> {
        let known =
            ps.plan != NO_PLAN && [self.active_plan(), self.pending_plan()].contains(&ps.plan);
        if !known {
            return Err(NackReason::UnknownPlan);
        }
        let seg = Segment::from_wire(ps, &self.cfg.limits).map_err(|e| match e {
            SegmentError::WrongDimensions => NackReason::WrongDimensions,
            SegmentError::InvalidValue => NackReason::InvalidValue,
            SegmentError::BandwidthOutOfRange => NackReason::BandwidthOutOfRange,
            SegmentError::OutOfOrder => NackReason::OutOfOrder,
            SegmentError::BufferFull => NackReason::BufferFull,
        })?;
        if let Some(held) = self.plans.find(ps.plan, ps.index) {
            return if *held == seg {
                Ok(())
            } else {
                Err(NackReason::ConflictingRepeat)
            };
        }
        if let Some(last) = self.plans.last_of(ps.plan) {
            if ps.index <= last.index {
                return Err(NackReason::AlreadyFlown);
            }
            if last.last {
                return Err(NackReason::PastLastSegment);
            }
        }
        let starts_plan = ps.index == 0 && ps.plan == self.pending_plan();
        if starts_plan && self.last_t.is_some_and(|t| ps.t0_us < t) {
            return Err(NackReason::Stale);
        }
        self.plans.push(seg).map_err(|e| match e {
            SegmentError::BufferFull => NackReason::BufferFull,
            _ => NackReason::OutOfOrder,
        })
    }

    fn fault(&mut self, t_us: u32, code: FaultCode, out: &mut Outbox) {
        self.send(out, Message::Fault(Fault { t_us, code }));
    }

    fn measurement(&self, m: &Measurement) -> Option<(OutputState<T, M>, SVector<T, M>)> {
        let y = vector::<T, M>(&m.y).ok()?;
        let ydot = vector::<T, M>(&m.ydot).ok()?;
        let accel = vector::<T, M>(&m.accel).ok()?;
        let within = |v: &SVector<T, M>, max: &SVector<T, M>| {
            v.iter().zip(max.iter()).all(|(a, b)| a.abs() <= *b)
        };
        let plausible = within(&y, &self.cfg.y_max)
            && within(&ydot, &self.cfg.ydot_max)
            && within(&accel, &self.cfg.accel_max);
        let monotone = self.last_t.is_none_or(|t| m.t_us > t);
        (plausible && monotone).then(|| (OutputState::new(y, ydot), accel))
    }

    /// Switches to the pending plan when its first knot's time has come (module docs).
    fn try_switch(&mut self, t: u32, x: &OutputState<T, M>, out: &mut Outbox) {
        let Some(start) = self
            .pending_plan
            .as_ref()
            .and_then(|p| self.plans.first_of(p.id))
            .map(|s| s.t0_us)
        else {
            return;
        };
        if t < start {
            return;
        }
        let Some(p) = self.pending_plan.take() else {
            return;
        };
        let verdict = match self.plans.sample(p.id, t) {
            _ if !self.theta().is_subset_of(&p.unc.theta) => {
                Err(NackReason::ModelExcludesIdentifiedSet)
            }
            Some(r) => {
                let rep = crate::tube::monitor(x, &r.reference, &p.tube0, self.cfg.gains.lambda());
                if rep.outputs.iter().all(|o| o.in_layer && o.error_in_tube) {
                    Ok(())
                } else {
                    Err(NackReason::TubeCheckFailed)
                }
            }
            None => Err(NackReason::TubeCheckFailed),
        };
        match verdict {
            Ok(()) => {
                self.tracker = Some(Tracker::new(self.cfg.gains, p.tube0));
                self.certified = true;
                if let Some(old) = self.active.replace(p) {
                    self.plans.drop_plan(old.id);
                }
            }
            Err(reason) => {
                self.plans.drop_plan(p.id);
                let nack = self.ack(p.seq, Err(reason));
                self.send(out, nack);
            }
        }
    }

    /// The command phase of a period (module docs): the Command is always `out`'s first
    /// message.
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    fn command_phase(&mut self, m: &Measurement, out: &mut Outbox) {
        let first = out.len();
        self.send(
            out,
            Message::Command(Command {
                t_us: m.t_us,
                u: wire(&self.u_prev),
                mode: self.mode,
            }),
        );
        // The plant holds the command as the wire carries it (f32): that is the input SMID
        // and the tube step must assume (the same value for an f32 node).
        let u = self
            .command(m, out)
            .map(|v| T::lit(f64::from(v.to_f64() as f32)));
        if let Some(slot) = out.get_mut(first) {
            *slot = Message::Command(Command {
                t_us: m.t_us,
                u: wire(&u),
                mode: self.mode,
            });
        }
        if let Some(p) = self.period.as_mut() {
            p.u_sent = u;
        }
        self.u_prev = u;
    }

    /// The tube's certificate is lost: a period of the flown plan went without its sound step
    /// (a rejected measurement, a refused controller or tube step), so the tube held from then
    /// on is no bound. Telemetry claims no output inside until the next plan starts (its
    /// switch checks the state against a fresh tube).
    fn lose_certificate(&mut self, t: u32, out: &mut Outbox) {
        if self.certified {
            self.certified = false;
            self.fault(t, FaultCode::TubeUncertified, out);
        }
    }

    fn command(&mut self, m: &Measurement, out: &mut Outbox) -> SVector<T, M> {
        let t = m.t_us;
        self.period = None;
        let Some((x, accel)) = self.measurement(m) else {
            bump(&mut self.faults.measurements_rejected);
            self.fault(t, FaultCode::MeasurementRejected, out);
            if self.tracker.is_some() {
                bump(&mut self.faults.uncertified_periods);
                self.lose_certificate(t, out);
            }
            return self.u_prev;
        };
        self.last_t = Some(t);
        self.try_switch(t, &x, out);
        let host = self.last_host_t.unwrap_or(0);
        if !self.link_lost && t.saturating_sub(host) > self.cfg.link_timeout_us {
            self.link_lost = true;
            self.fault(t, FaultCode::LinkLost, out);
        }
        self.steps = self.steps.wrapping_add(1);
        let mut pending = Pending {
            t_us: t,
            x,
            accel,
            u_applied: self.u_prev,
            flown: None,
            u_sent: self.u_prev,
        };
        let (Some(plan), Some(tracker)) = (self.active.as_ref(), self.tracker) else {
            self.mode = NodeMode::Idle;
            self.period = Some(pending);
            return SVector::zeros();
        };
        let (id, unc) = (plan.id, plan.unc);
        // (Flown segments are freed in `finish_period`, outside the command's latency.)
        let Some(r) = self.plans.sample(id, t) else {
            self.fault(t, FaultCode::ControllerError, out);
            self.period = Some(pending);
            return self.u_prev;
        };
        if r.holding {
            bump(&mut self.faults.holding_periods);
            if self.mode != NodeMode::Holding {
                self.fault(t, FaultCode::PlanExhausted, out);
            }
        }
        self.mode = if r.holding {
            NodeMode::Holding
        } else {
            NodeMode::Tracking
        };
        // The step's bounds are the tube step's, after the Command: here the point values.
        let period = PeriodReference {
            reference: r.reference,
            alpha: r.alpha,
            bounds: crate::reference::ReferenceBounds::at(&r.reference),
            alpha_min: r.alpha,
        };
        match tracker.command(&self.model, &unc, &x, &period) {
            Ok(c) => {
                pending.flown = Some((period, c));
                self.period = Some(pending);
                c.u
            }
            Err(_) => {
                self.fault(t, FaultCode::ControllerError, out);
                self.period = Some(pending);
                self.u_prev
            }
        }
    }

    /// The rest of the period whose Command was just sent (module docs): monitor and tube
    /// step, telemetry, the SMID sample. Does nothing when no measurement was taken.
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    pub fn finish_period(&mut self, out: &mut Outbox) {
        let Some(p) = self.period.take() else {
            return;
        };
        let t = p.t_us;
        // Free the flown plan's segments that ended before this period.
        if let Some(id) = self.active.as_ref().map(|a| a.id) {
            self.plans.consume(id, t);
        }
        if let (Some((mut period, command)), Some(plan)) = (p.flown, self.active.as_ref()) {
            let (id, unc) = (plan.id, plan.unc);
            let h = T::lit(f64::from(self.cfg.control_period_us) * 1e-6);
            let t1 = t.saturating_add(self.cfg.control_period_us);
            let tube_now = self.tracker.as_ref().map(|tr| *tr.tube());
            let step = match self.plans.bounds_over(id, t, t1) {
                Some((bounds, alpha_min)) => {
                    period.bounds = bounds;
                    period.alpha_min = alpha_min;
                    self.tracker.as_mut().map(|tr| {
                        tr.advance(&self.model, &unc, &p.x, &period, &command, &p.u_sent, h)
                    })
                }
                None => None,
            };
            match step {
                Some(Ok(rep)) => {
                    if rep.excess.iter().any(|e| *e > T::zero()) {
                        bump(&mut self.faults.held_excess_periods);
                    }
                    let certified = self.certified;
                    if !certified {
                        bump(&mut self.faults.uncertified_periods);
                    }
                    let inside = rep
                        .monitor
                        .outputs
                        .iter()
                        .all(|o| o.in_layer && o.error_in_tube);
                    if certified && !inside {
                        bump(&mut self.faults.tube_exits);
                        if self.inside {
                            self.fault(t, FaultCode::TubeExit, out);
                        }
                    }
                    self.inside = inside;
                    let every = u32::from(self.cfg.telemetry_every);
                    if let Some(tube) =
                        tube_now.filter(|_| every > 0 && self.steps.is_multiple_of(every))
                    {
                        let mut in_tube = 0u8;
                        for (i, o) in rep.monitor.outputs.iter().enumerate().take(8) {
                            if certified && o.in_layer && o.error_in_tube {
                                in_tube |= 1 << i;
                            }
                        }
                        let tel = Telemetry {
                            t_us: t,
                            plan: id,
                            s: wire(&command.s),
                            phi: wire(tube.phi()),
                            omega: wire(tube.omega()),
                            in_tube,
                            buffered: u8::try_from(self.plans.len()).unwrap_or(u8::MAX),
                            faults: self.faults,
                        };
                        self.last_telemetry = Some(tel.clone());
                        self.send(out, Message::Telemetry(tel));
                    }
                }
                _ => {
                    self.fault(t, FaultCode::ControllerError, out);
                    bump(&mut self.faults.uncertified_periods);
                    self.lose_certificate(t, out);
                }
            }
        } else if p.flown.is_none() && self.tracker.is_some() && self.active.is_some() {
            // The controller refused its input: the period was flown on the previous command.
            bump(&mut self.faults.uncertified_periods);
            self.lose_certificate(t, out);
        }
        let sample = Sample {
            x: p.x,
            u: p.u_applied,
            accel: p.accel,
        };
        let prior = self.cfg.prior;
        let _ = self.identifier.sample(&self.model, &prior, &sample);
        self.faults.smid_samples_dropped = self.identifier.smid().samples_dropped();
    }

    /// The period's identification work (module docs): at most the configured budget of
    /// SMID update work; reports the box when it has shrunk enough. Returns the report of an
    /// update that completed in this call.
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    pub fn identify(&mut self, out: &mut Outbox) -> Option<crate::smid::SmidReport> {
        let report = self.identifier.work()?;
        let t = self.last_t.unwrap_or(0);
        match report.status {
            SmidStatus::Inconsistent => {
                bump(&mut self.faults.smid_inconsistent);
                self.fault(t, FaultCode::SmidInconsistent, out);
            }
            SmidStatus::Updated { shrunk: true } | SmidStatus::SolverLimit => {
                let now = self.theta().width();
                let then = self.reported.width();
                let keep = T::one() - self.cfg.report_fraction;
                let enough = now
                    .iter()
                    .zip(then.iter())
                    .any(|(n, w)| *w > T::zero() && *n <= keep * *w);
                if enough {
                    self.reported = *self.theta();
                    let msg = Message::ParameterBounds(ParameterBounds {
                        t_us: t,
                        theta_lo: wire(self.reported.lo()),
                        theta_hi: wire(self.reported.hi()),
                        updates: self.smid_updates(),
                    });
                    self.send(out, msg);
                }
            }
            _ => {}
        }
        Some(report)
    }
}

/// Which byte stream a frame travels on: the host link (plans, models, bounds, telemetry)
/// or the sensor/actuator bus (measurements in, commands out).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Host ↔ node (planner traffic).
    Host,
    /// Plant ↔ node (measurements and commands).
    Bus,
}

/// A node with its two frame receivers (`N`-byte buffers) and transmit sequence numbers:
/// bytes in, encoded frames out. This is the firmware's whole main loop body.
#[derive(Clone, Debug)]
pub struct Endpoint<
    T: Real,
    Mo,
    const M: usize,
    const P: usize,
    const W: usize,
    const S: usize,
    const N: usize,
> {
    node: Node<T, Mo, M, P, W, S>,
    host_rx: crate::protocol::FrameReceiver<N>,
    bus_rx: crate::protocol::FrameReceiver<N>,
    host_seq: u16,
    bus_seq: u16,
    /// A plan segment was handled since the last [`Endpoint::idle`].
    streamed: bool,
}

impl<
        T: Real,
        Mo: Model<T, M, P>,
        const M: usize,
        const P: usize,
        const W: usize,
        const S: usize,
        const N: usize,
    > Endpoint<T, Mo, M, P, W, S, N>
{
    /// Wraps a node.
    pub fn new(node: Node<T, Mo, M, P, W, S>) -> Self {
        Self {
            node,
            host_rx: crate::protocol::FrameReceiver::new(),
            bus_rx: crate::protocol::FrameReceiver::new(),
            host_seq: 0,
            bus_seq: 0,
            streamed: false,
        }
    }
    /// The node.
    pub fn node(&self) -> &Node<T, Mo, M, P, W, S> {
        &self.node
    }
    /// Receiver counters of the host link and the bus.
    pub fn rx_stats(&self) -> (crate::protocol::RxStats, crate::protocol::RxStats) {
        (*self.host_rx.stats(), *self.bus_rx.stats())
    }

    /// Encodes `out` and hands each frame to `tx` with its channel (Commands on the bus).
    // Not inlined: its locals (messages of a few hundred bytes) then share the stack with
    // the other phases' instead of adding to one frame (the drag image's stack, measured).
    #[inline(never)]
    fn transmit(&mut self, out: &Outbox, tx: &mut impl FnMut(Channel, &[u8])) {
        for msg in out {
            let ch = if matches!(msg, Message::Command(_)) {
                Channel::Bus
            } else {
                Channel::Host
            };
            let seq = match ch {
                Channel::Host => &mut self.host_seq,
                Channel::Bus => &mut self.bus_seq,
            };
            let mut buf = [0u8; crate::protocol::MAX_FRAME];
            if let Ok(n) = crate::protocol::encode_frame(*seq, msg, &mut buf) {
                *seq = seq.wrapping_add(1);
                if let Some(bytes) = buf.get(..n) {
                    tx(ch, bytes);
                }
            }
        }
    }

    /// Takes bytes from `channel`; `inspect` sees every accepted frame; replies are encoded
    /// and handed to `tx` with the channel they go out on. A Measurement's Command is sent
    /// before the rest of its period runs ([`Node::finish_period`]).
    #[inline(never)]
    pub fn receive(
        &mut self,
        channel: Channel,
        bytes: &[u8],
        mut inspect: impl FnMut(&Frame),
        mut tx: impl FnMut(Channel, &[u8]),
    ) {
        for &b in bytes {
            let rx = match channel {
                Channel::Host => &mut self.host_rx,
                Channel::Bus => &mut self.bus_rx,
            };
            let Some(result) = rx.push(b) else {
                continue;
            };
            let rejected = self
                .host_rx
                .stats()
                .rejected()
                .saturating_add(self.bus_rx.stats().rejected());
            self.node.set_frames_rejected(rejected);
            let Ok(frame) = result else {
                continue;
            };
            inspect(&frame);
            self.streamed |=
                channel == Channel::Host && matches!(frame.message, Message::PlanSegment(_));
            let mut out = Outbox::new();
            self.node.handle(channel, &frame, &mut out);
            self.transmit(&out, &mut tx);
            out.clear();
            self.node.finish_period(&mut out);
            self.transmit(&out, &mut tx);
        }
    }

    /// The period's background work after its frames: the node's identification
    /// ([`Node::identify`]); replies go to `tx` (on the host link). Returns the report of an
    /// SMID update that completed. A period that handled a plan segment (its decode is the
    /// node's largest piece of host work) leaves the identification to the next one, so the
    /// two never add up in one period.
    #[inline(never)]
    pub fn idle(&mut self, mut tx: impl FnMut(Channel, &[u8])) -> Option<crate::smid::SmidReport> {
        if core::mem::take(&mut self.streamed) {
            return None;
        }
        let mut out = Outbox::new();
        let report = self.node.identify(&mut out);
        self.transmit(&out, &mut tx);
        report
    }
}
