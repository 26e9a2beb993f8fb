//! The controller node (DESIGN "The node", SPEC §7): everything the microcontroller does
//! with the messages it receives.
//!
//! One control step, on every [`Measurement`]:
//!
//! ```text
//! validate (lengths, finite, plausible, time increasing) ─▶ switch to a pending plan whose
//! start has come, after |s| ≤ Φ0 and |ỹ| ≤ Ω0 ─▶ reference and α from the plan buffer ─▶
//! SMID sample (x_k, u_{k−1}, a_k) and, at its rate, update ─▶ u = controller(x, r, Φ, α)
//! ─▶ tube monitor ─▶ sound tube step over the period (reference box over the step) ─▶
//! Command (+ Telemetry, + ParameterBounds when the box has shrunk, + Fault)
//! ```
//!
//! Plans arrive as segments ([`crate::plan_buffer`]) with a [`ModelUpdate`] carrying the box
//! `Θ` and `Φ0`, `Ω0` they were computed with. Plan and model switch together at the plan's
//! first knot, and only if the plan's box contains the box SMID has identified (then it
//! contains the truth) and the state is inside the new tube; otherwise the plan is dropped
//! and its `ModelUpdate` frame is Nacked with the reason. When the buffer runs out (link
//! loss, or the plan's end) the node holds the last knot's position at rest and says so.
//! A rejected measurement is answered with the previous command, so the actuator always
//! has a defined, finite command. Every capacity is a const generic: `W` SMID samples,
//! `S` plan segments.

use crate::boundary_layer::{BoundaryLayerController, SlidingGains};
use crate::model::{Model, OutputState, ParamBox, Uncertainty};
use crate::plan_buffer::{PlanBuffer, Segment, SegmentError};
use crate::protocol::{
    values, Ack, Command, Fault, FaultCode, FaultCounters, Frame, Hello, Measurement, Message,
    ModelKind, ModelUpdate, Nack, NackReason, NodeMode, ParameterBounds, Telemetry,
};
use crate::smid::{Sample, Smid, SmidStatus};
use crate::tube::{forcing_bound, monitor, BandwidthLimits, TubeState};
use crate::{InputError, Real};
use nalgebra::SVector;

/// Messages produced by one call of [`Node::handle`] (a Command first, when there is one).
pub type Outbox = heapless::Vec<Message, 6>;

/// `u16::MAX`: no plan.
pub const NO_PLAN: u16 = u16::MAX;

/// Fixed configuration of a node (what the firmware is built or set up with).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig<T: Real, const M: usize, const P: usize> {
    /// Model structure announced in Hello.
    pub kind: ModelKind,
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

#[derive(Clone, Copy, Debug, PartialEq)]
struct PlanModel<T: Real, const M: usize, const P: usize> {
    id: u16,
    seq: u16,
    unc: Uncertainty<T, M, P>,
    tube0: TubeState<T, M>,
}

/// The controller node: `M` outputs, `P` parameters, SMID window `W`, `S` plan segments.
#[derive(Clone, Debug)]
pub struct Node<T: Real, Mo, const M: usize, const P: usize, const W: usize, const S: usize> {
    cfg: NodeConfig<T, M, P>,
    model: Mo,
    controller: BoundaryLayerController<T, M>,
    plans: PlanBuffer<T, M, S>,
    active: Option<PlanModel<T, M, P>>,
    pending: Option<PlanModel<T, M, P>>,
    tube: Option<TubeState<T, M>>,
    smid: Smid<T, M, P, W>,
    reported: ParamBox<T, P>,
    last_t: Option<u32>,
    last_host_t: Option<u32>,
    link_lost: bool,
    u_prev: SVector<T, M>,
    mode: NodeMode,
    inside: bool,
    steps: u32,
    smid_samples: u32,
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
        let smid = Smid::new(cfg.prior.theta, cfg.noise_bound)?;
        Ok(Self {
            cfg,
            model,
            controller: BoundaryLayerController::new(cfg.gains),
            plans: PlanBuffer::new(),
            active: None,
            pending: None,
            tube: None,
            smid,
            reported: cfg.prior.theta,
            last_t: None,
            last_host_t: None,
            link_lost: false,
            u_prev: SVector::zeros(),
            mode: NodeMode::Idle,
            inside: true,
            steps: 0,
            smid_samples: 0,
            faults: FaultCounters::default(),
            last_telemetry: None,
        })
    }
    /// The node's Hello.
    pub fn hello(&self) -> Hello {
        Hello {
            model: self.cfg.kind,
            outputs: u8::try_from(M).unwrap_or(u8::MAX),
            params: u8::try_from(P).unwrap_or(u8::MAX),
            segment_capacity: u8::try_from(S).unwrap_or(u8::MAX),
            control_period_us: self.cfg.control_period_us,
        }
    }
    /// The identified box.
    pub fn theta(&self) -> &ParamBox<T, P> {
        self.smid.theta()
    }
    /// The active plan's id ([`NO_PLAN`] when none).
    pub fn active_plan(&self) -> u16 {
        self.active.map_or(NO_PLAN, |p| p.id)
    }
    /// The pending plan's id ([`NO_PLAN`] when none).
    pub fn pending_plan(&self) -> u16 {
        self.pending.map_or(NO_PLAN, |p| p.id)
    }
    /// The tube now (`None` before the first plan starts).
    pub fn tube(&self) -> Option<&TubeState<T, M>> {
        self.tube.as_ref()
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
        self.smid.updates()
    }
    /// The latest telemetry produced.
    pub fn last_telemetry(&self) -> Option<&Telemetry> {
        self.last_telemetry.as_ref()
    }
    /// Records the receivers' rejected-frame count (reported in telemetry).
    pub fn set_frames_rejected(&mut self, n: u32) {
        self.faults.frames_rejected = n;
    }

    /// Handles one received frame; replies go to `out`.
    pub fn handle(&mut self, frame: &Frame, out: &mut Outbox) {
        let seq = frame.seq;
        if !matches!(frame.message, Message::Measurement(_)) {
            self.last_host_t = self.last_t.or(Some(0));
            self.link_lost = false;
        }
        let reply = match &frame.message {
            Message::Measurement(m) => {
                self.step(m, out);
                return;
            }
            Message::Hello(_) => Message::Hello(self.hello()),
            Message::ModelUpdate(mu) => {
                let r = self.model_update(seq, mu);
                self.ack(seq, r)
            }
            Message::PlanSegment(ps) => {
                let r = self.plan_segment(ps);
                self.ack(seq, r)
            }
            _ => self.ack(seq, Err(NackReason::Unexpected)),
        };
        let _ = out.push(reply);
    }

    fn ack(&mut self, seq: u16, r: Result<(), NackReason>) -> Message {
        match r {
            Ok(()) => Message::Ack(Ack { seq }),
            Err(reason) => {
                self.faults.plans_rejected = self.faults.plans_rejected.saturating_add(1);
                Message::Nack(Nack { seq, reason })
            }
        }
    }

    fn model_update(&mut self, seq: u16, mu: &ModelUpdate) -> Result<(), NackReason> {
        if [self.active_plan(), self.pending_plan()].contains(&mu.plan) {
            return Ok(()); // a retransmission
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
        if !self.smid.theta().is_subset_of(&theta) {
            return Err(NackReason::ModelExcludesIdentifiedSet);
        }
        let unc = Uncertainty {
            theta,
            ..self.cfg.prior
        };
        if let Some(old) = self.pending.take() {
            self.plans.drop_plan(old.id);
        }
        self.pending = Some(PlanModel {
            id: mu.plan,
            seq,
            unc,
            tube0,
        });
        Ok(())
    }

    fn plan_segment(&mut self, ps: &crate::protocol::PlanSegment) -> Result<(), NackReason> {
        let known =
            ps.plan != NO_PLAN && [self.active_plan(), self.pending_plan()].contains(&ps.plan);
        if !known {
            return Err(NackReason::UnknownPlan);
        }
        if self.plans.is_duplicate(ps.plan, ps.index) {
            return Ok(());
        }
        let seg = Segment::from_wire(ps, &self.cfg.limits).map_err(|e| match e {
            SegmentError::WrongDimensions => NackReason::WrongDimensions,
            SegmentError::InvalidValue => NackReason::InvalidValue,
            SegmentError::BandwidthOutOfRange => NackReason::BandwidthOutOfRange,
            SegmentError::OutOfOrder => NackReason::OutOfOrder,
            SegmentError::BufferFull => NackReason::BufferFull,
        })?;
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
        let _ = out.push(Message::Fault(Fault { t_us, code }));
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
        let Some(p) = self.pending else {
            return;
        };
        let Some(start) = self.plans.first_of(p.id).map(|s| s.t0_us) else {
            return;
        };
        if t < start {
            return;
        }
        let verdict = match self.plans.sample(p.id, t) {
            _ if !self.smid.theta().is_subset_of(&p.unc.theta) => {
                Err(NackReason::ModelExcludesIdentifiedSet)
            }
            Some(r) => {
                let rep = monitor(x, &r.reference, &p.tube0, self.cfg.gains.lambda());
                if rep.outputs.iter().all(|o| o.in_layer && o.error_in_tube) {
                    Ok(())
                } else {
                    Err(NackReason::TubeCheckFailed)
                }
            }
            None => Err(NackReason::TubeCheckFailed),
        };
        self.pending = None;
        match verdict {
            Ok(()) => {
                if let Some(old) = self.active.replace(p) {
                    self.plans.drop_plan(old.id);
                }
                self.tube = Some(p.tube0);
            }
            Err(reason) => {
                self.plans.drop_plan(p.id);
                let nack = self.ack(p.seq, Err(reason));
                let _ = out.push(nack);
            }
        }
    }

    fn identify(&mut self, t: u32, x: &OutputState<T, M>, accel: &SVector<T, M>, out: &mut Outbox) {
        let every = u32::from(self.cfg.smid_sample_every);
        if every == 0 || !self.steps.is_multiple_of(every) {
            return;
        }
        let sample = Sample {
            x: *x,
            u: self.u_prev,
            accel: *accel,
        };
        if self
            .smid
            .push(&self.model, &self.cfg.prior, &sample)
            .is_err()
        {
            return;
        }
        self.smid_samples = self.smid_samples.wrapping_add(1);
        if !self
            .smid_samples
            .is_multiple_of(u32::from(self.cfg.smid_update_every.max(1)))
        {
            return;
        }
        match self.smid.update().status {
            SmidStatus::Inconsistent => {
                self.faults.smid_inconsistent = self.faults.smid_inconsistent.saturating_add(1);
                self.fault(t, FaultCode::SmidInconsistent, out);
            }
            SmidStatus::Updated { shrunk: true } => {
                let now = self.smid.theta().width();
                let then = self.reported.width();
                let keep = T::one() - self.cfg.report_fraction;
                let enough = now
                    .iter()
                    .zip(then.iter())
                    .any(|(n, w)| *w > T::zero() && *n <= keep * *w);
                if enough {
                    self.reported = *self.smid.theta();
                    let _ = out.push(Message::ParameterBounds(ParameterBounds {
                        t_us: t,
                        theta_lo: wire(self.reported.lo()),
                        theta_hi: wire(self.reported.hi()),
                        updates: self.smid.updates(),
                    }));
                }
            }
            _ => {}
        }
    }

    /// One control step (module docs). The Command is always the first message in `out`.
    fn step(&mut self, m: &Measurement, out: &mut Outbox) {
        // The Command goes first: reserve its slot, fill it in once `u` is known (one
        // outbox on the stack, not two).
        let first = out.len();
        let _ = out.push(Message::Command(Command {
            t_us: m.t_us,
            u: wire(&self.u_prev),
            mode: self.mode,
        }));
        let u = self.control(m, out);
        self.u_prev = u;
        if let Some(slot) = out.get_mut(first) {
            *slot = Message::Command(Command {
                t_us: m.t_us,
                u: wire(&u),
                mode: self.mode,
            });
        }
    }

    fn control(&mut self, m: &Measurement, out: &mut Outbox) -> SVector<T, M> {
        let t = m.t_us;
        let Some((x, accel)) = self.measurement(m) else {
            self.faults.measurements_rejected = self.faults.measurements_rejected.saturating_add(1);
            self.fault(t, FaultCode::MeasurementRejected, out);
            return self.u_prev;
        };
        self.last_t = Some(t);
        self.try_switch(t, &x, out);
        let host = self.last_host_t.unwrap_or(0);
        if !self.link_lost && t.saturating_sub(host) > self.cfg.link_timeout_us {
            self.link_lost = true;
            self.fault(t, FaultCode::LinkLost, out);
        }
        self.identify(t, &x, &accel, out);
        self.steps = self.steps.wrapping_add(1);
        let (Some(plan), Some(tube)) = (self.active, self.tube) else {
            self.mode = NodeMode::Idle;
            return SVector::zeros();
        };
        self.plans.consume(plan.id, t);
        let t1 = t.saturating_add(self.cfg.control_period_us);
        let (Some(r), Some((bounds, alpha_min))) = (
            self.plans.sample(plan.id, t),
            self.plans.bounds_over(plan.id, t, t1),
        ) else {
            self.fault(t, FaultCode::ControllerError, out);
            return self.u_prev;
        };
        if r.holding {
            self.faults.holding_periods = self.faults.holding_periods.saturating_add(1);
            if self.mode != NodeMode::Holding {
                self.fault(t, FaultCode::PlanExhausted, out);
            }
        }
        self.mode = if r.holding {
            NodeMode::Holding
        } else {
            NodeMode::Tracking
        };
        let lambda = *self.cfg.gains.lambda();
        let rep = monitor(&x, &r.reference, &tube, &lambda);
        let inside = rep.outputs.iter().all(|o| o.in_layer && o.error_in_tube);
        if !inside {
            self.faults.tube_exits = self.faults.tube_exits.saturating_add(1);
            if self.inside {
                self.fault(t, FaultCode::TubeExit, out);
            }
        }
        self.inside = inside;
        let h = T::lit(f64::from(self.cfg.control_period_us) * 1e-6);
        let command = self.controller.command(
            &self.model,
            &plan.unc,
            &x,
            &r.reference,
            tube.phi(),
            &r.alpha,
        );
        let forcing = forcing_bound(&self.model, &plan.unc, &self.cfg.gains, &bounds);
        let next = tube.propagate(h, &alpha_min, &alpha_min, &forcing, &lambda);
        let u = match (command, next) {
            (Ok(c), Ok(next)) => {
                self.tube = Some(next);
                c.u
            }
            _ => {
                self.fault(t, FaultCode::ControllerError, out);
                self.u_prev
            }
        };
        let every = u32::from(self.cfg.telemetry_every);
        if every > 0 && self.steps.is_multiple_of(every) {
            let mut in_tube = 0u8;
            for (i, o) in rep.outputs.iter().enumerate().take(8) {
                if o.in_layer && o.error_in_tube {
                    in_tube |= 1 << i;
                }
            }
            let s = crate::boundary_layer::sliding_variable(&x, &r.reference, &lambda);
            let tel = Telemetry {
                t_us: t,
                plan: plan.id,
                s: wire(&s),
                phi: wire(tube.phi()),
                omega: wire(tube.omega()),
                in_tube,
                buffered: u8::try_from(self.plans.len()).unwrap_or(u8::MAX),
                faults: self.faults,
            };
            self.last_telemetry = Some(tel.clone());
            let _ = out.push(Message::Telemetry(tel));
        }
        u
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
    /// Takes bytes from `channel`; `inspect` sees every accepted frame; replies are encoded
    /// and handed to `tx` with the channel they go out on.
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
            let mut out = Outbox::new();
            self.node.handle(&frame, &mut out);
            for msg in &out {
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
    }
}
