//! The controller node's contract (firmware-core `node`): plan and model switch together
//! after the tube check, refused plans are Nacked with the reason, bad measurements are
//! answered with the previous command, and an exhausted buffer is held.

use firmware_core::models::Drag3d;
use firmware_core::node::{Channel, Node, NodeConfig, Outbox};
use firmware_core::protocol::*;
use nalgebra::Vector3;

type DragNode = Node<f32, Drag3d<f32>, 3, 1, 16, 4>;

fn node() -> DragNode {
    let cfg = NodeConfig {
        noise_bound: Vector3::repeat(0.0),
        smid_sample_every: 0,
        telemetry_every: 1,
        link_timeout_us: 1_000_000,
        ..firmware_core::presets::drag3d_adtmpc(0.0).unwrap()
    };
    Node::new(cfg, Drag3d::new(Vector3::new(0.0, 0.0, -9.8))).unwrap()
}

/// Segment `index` of a straight flight `y = (0, t, 1)`, `ẏ = (0, 1, 0)`, `α = 2`, knots
/// every 0.5 s from `t_start`; segments share their boundary knots.
fn segment(plan: u16, index: u16, t_start: f64, last: bool) -> PlanSegment {
    let knots = (0..KNOTS_PER_SEGMENT)
        .map(|k| {
            let t = t_start + 0.5 * (7 * index as usize + k) as f64;
            Knot {
                y: values([0.0, t as f32, 1.0]),
                ydot: values([0.0, 1.0, 0.0]),
                alpha: values([2.0, 2.0, 2.0]),
            }
        })
        .collect();
    PlanSegment {
        plan,
        index,
        last,
        t0_us: ((t_start + 3.5 * index as f64) * 1e6) as u32,
        dt_us: 500_000,
        knots,
    }
}

fn model_update(plan: u16, lo: f32, hi: f32) -> ModelUpdate {
    ModelUpdate {
        plan,
        theta_lo: values([lo]),
        theta_hi: values([hi]),
        phi0: values([0.3; 3]),
        omega0: values([0.1; 3]),
    }
}

/// Everything the node sends back for one frame on `channel`, as the endpoint runs it: the
/// frame's replies, then the rest of the period, then the identification work.
fn on(n: &mut DragNode, channel: Channel, seq: u16, m: Message) -> Vec<Message> {
    let mut all = Vec::new();
    let mut out = Outbox::new();
    n.handle(channel, &Frame { seq, message: m }, &mut out);
    all.extend(out.iter().cloned());
    out.clear();
    n.finish_period(&mut out);
    all.extend(out.iter().cloned());
    out.clear();
    n.identify(&mut out);
    all.extend(out.iter().cloned());
    all
}

/// A host-link frame.
fn send(n: &mut DragNode, seq: u16, m: Message) -> Vec<Message> {
    on(n, Channel::Host, seq, m)
}

fn measurement(t: f64, y: [f32; 3], ydot: [f32; 3]) -> Message {
    Message::Measurement(Measurement {
        t_us: (t * 1e6).round() as u32,
        y: values(y),
        ydot: values(ydot),
        accel: values([0.0, 0.0, 0.0]),
    })
}

/// A measurement on the bus.
fn measure(n: &mut DragNode, t: f64, y: [f32; 3], ydot: [f32; 3]) -> Vec<Message> {
    on(n, Channel::Bus, 0, measurement(t, y, ydot))
}

fn command(out: &[Message]) -> &Command {
    match out.first() {
        Some(Message::Command(c)) => c,
        other => panic!("no command first: {other:?}"),
    }
}

fn has(out: &[Message], pred: impl Fn(&Message) -> bool) -> bool {
    out.iter().any(pred)
}

#[test]
fn plan_and_model_switch_only_when_the_state_is_inside_the_new_tube() {
    let mut n = node();
    assert_eq!(
        send(&mut n, 10, Message::ModelUpdate(model_update(1, 0.0, 0.5)))[0],
        Message::Ack(Ack { seq: 10 })
    );
    assert_eq!(
        send(&mut n, 11, Message::PlanSegment(segment(1, 0, 0.0, false)))[0],
        Message::Ack(Ack { seq: 11 })
    );
    // 0.5 m off the reference with Ω0 = 0.1: refused, the ModelUpdate's frame is Nacked.
    let out = measure(&mut n, 0.0, [0.5, 0.0, 1.0], [0.0, 1.0, 0.0]);
    assert!(
        has(&out, |m| *m
            == Message::Nack(Nack {
                seq: 10,
                reason: NackReason::TubeCheckFailed
            })),
        "{out:?}"
    );
    assert_eq!(command(&out).mode, NodeMode::Idle);
    assert!(command(&out).u.iter().all(|u| *u == 0.0));
    assert_eq!(n.active_plan(), firmware_core::node::NO_PLAN);
    // The same plan again, started later, with the state on the reference: flown.
    send(&mut n, 12, Message::ModelUpdate(model_update(2, 0.0, 0.5)));
    send(&mut n, 13, Message::PlanSegment(segment(2, 0, 1.0, false)));
    let out = measure(&mut n, 0.5, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]);
    assert_eq!(command(&out).mode, NodeMode::Idle);
    let out = measure(&mut n, 1.0, [0.0, 1.0, 1.0], [0.0, 1.0, 0.0]);
    assert_eq!(command(&out).mode, NodeMode::Tracking);
    assert_eq!(n.active_plan(), 2);
    // Hovering against gravity: the command's z component holds the weight.
    assert!(
        (command(&out).u[2] - 9.8).abs() < 1.0,
        "{:?}",
        command(&out)
    );
    assert!(has(
        &out,
        |m| matches!(m, Message::Telemetry(t) if t.plan == 2 && t.in_tube == 0b111)
    ));
}

#[test]
fn a_plan_whose_box_excludes_the_identified_set_is_refused() {
    let mut n = node();
    let out = send(&mut n, 4, Message::ModelUpdate(model_update(1, 0.2, 0.5)));
    assert_eq!(
        out[0],
        Message::Nack(Nack {
            seq: 4,
            reason: NackReason::ModelExcludesIdentifiedSet
        })
    );
    let out = send(&mut n, 5, Message::ModelUpdate(model_update(1, 0.4, 0.3)));
    assert_eq!(
        out[0],
        Message::Nack(Nack {
            seq: 5,
            reason: NackReason::InvalidValue
        })
    );
    let mut wrong = model_update(1, 0.0, 0.5);
    wrong.phi0 = values([0.3; 2]);
    let out = send(&mut n, 6, Message::ModelUpdate(wrong));
    assert_eq!(
        out[0],
        Message::Nack(Nack {
            seq: 6,
            reason: NackReason::WrongDimensions
        })
    );
    assert_eq!(n.faults().plans_rejected, 3);
}

#[test]
fn segments_are_acked_once_and_refused_with_a_reason() {
    let mut n = node();
    let nack = |out: &[Message]| match &out[0] {
        Message::Nack(k) => Some(k.reason),
        _ => None,
    };
    assert_eq!(
        nack(&send(
            &mut n,
            1,
            Message::PlanSegment(segment(9, 0, 0.0, false))
        )),
        Some(NackReason::UnknownPlan)
    );
    send(&mut n, 2, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    assert_eq!(
        nack(&send(
            &mut n,
            3,
            Message::PlanSegment(segment(1, 1, 0.0, false))
        )),
        Some(NackReason::OutOfOrder)
    );
    for (seq, i) in [(4, 0), (5, 1), (6, 1), (7, 2), (8, 3)] {
        // A retransmitted segment (seq 6) is acknowledged again and not stored twice.
        assert_eq!(
            send(&mut n, seq, Message::PlanSegment(segment(1, i, 0.0, false)))[0],
            Message::Ack(Ack { seq })
        );
    }
    assert_eq!(n.buffered(), 4);
    assert_eq!(
        nack(&send(
            &mut n,
            9,
            Message::PlanSegment(segment(1, 4, 0.0, false))
        )),
        Some(NackReason::BufferFull)
    );
    let mut fast = segment(1, 4, 0.0, false);
    fast.knots[3].alpha = values([4.5, 2.0, 2.0]);
    assert_eq!(
        nack(&send(&mut n, 10, Message::PlanSegment(fast))),
        Some(NackReason::BandwidthOutOfRange)
    );
    assert_eq!(
        nack(&send(
            &mut n,
            11,
            Message::Command(Command {
                t_us: 0,
                u: values([0.0]),
                mode: NodeMode::Idle
            })
        )),
        Some(NackReason::Unexpected)
    );
    // A new plan starting in the past is stale.
    measure(&mut n, 2.0, [0.0, 2.0, 1.0], [0.0, 1.0, 0.0]);
    send(&mut n, 12, Message::ModelUpdate(model_update(3, 0.0, 0.5)));
    assert_eq!(
        nack(&send(
            &mut n,
            13,
            Message::PlanSegment(segment(3, 0, 1.0, false))
        )),
        Some(NackReason::Stale)
    );
}

#[test]
fn bad_measurements_get_the_previous_command_and_a_fault() {
    let mut n = node();
    send(&mut n, 1, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    send(&mut n, 2, Message::PlanSegment(segment(1, 0, 0.0, false)));
    let good = measure(&mut n, 0.0, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
    let u0 = command(&good).u.clone();
    let bad = [
        measure(&mut n, 0.002, [f32::NAN, 0.0, 1.0], [0.0, 1.0, 0.0]),
        measure(&mut n, 0.004, [0.0, 0.0, 1e6], [0.0, 1.0, 0.0]),
        measure(&mut n, 0.0, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        on(
            &mut n,
            Channel::Bus,
            0,
            Message::Measurement(Measurement {
                t_us: 8000,
                y: values([0.0]),
                ydot: values([0.0]),
                accel: values([0.0]),
            }),
        ),
    ];
    for out in &bad {
        assert_eq!(command(out).u, u0);
        assert!(has(
            out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::MeasurementRejected)
        ));
    }
    assert_eq!(n.faults().measurements_rejected, 4);
}

#[test]
fn an_exhausted_buffer_is_tracked_to_its_end_then_held() {
    let mut n = node();
    send(&mut n, 1, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    send(&mut n, 2, Message::PlanSegment(segment(1, 0, 0.0, false)));
    // Fly the plan exactly (state on the reference) to its end at 3.5 s and beyond.
    let mut saw_exhausted = false;
    for k in 0..2000u32 {
        let t = f64::from(k) * 0.002;
        let y = t.min(3.5) as f32;
        let v = if t <= 3.5 { 1.0 } else { 0.0 };
        let out = measure(&mut n, t, [0.0, y, 1.0], [0.0, v, 0.0]);
        let c = command(&out);
        assert!(c.u.iter().all(|u| u.is_finite()));
        assert_eq!(
            c.mode,
            if t <= 3.5 {
                NodeMode::Tracking
            } else {
                NodeMode::Holding
            },
            "t = {t}"
        );
        saw_exhausted |= has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::PlanExhausted),
        );
    }
    assert!(saw_exhausted);
    assert!(n.faults().holding_periods > 0);
    // Held exactly at the last knot: never outside the tube.
    assert!(n.faults().tube_exits == 0, "{:?}", n.faults());
}

fn nack_reason(out: &[Message]) -> Option<NackReason> {
    out.iter().find_map(|m| match m {
        Message::Nack(k) => Some(k.reason),
        _ => None,
    })
}

fn hello_from_host() -> Message {
    Message::Hello(Hello {
        model: ModelKind::Drag3d,
        model_id: 0,
        outputs: 3,
        params: 1,
        segment_capacity: 0,
        control_period_us: 2000,
    })
}

#[test]
fn only_host_link_frames_re_arm_the_link_timer() {
    let mut n = node();
    send(&mut n, 1, hello_from_host());
    measure(&mut n, 0.0, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
    // A device keeps sending Hello on the bus: refused, counted, and the host is still dead.
    let mut lost_at = None;
    for k in 1..=700u32 {
        let t = f64::from(k) * 0.002;
        assert!(
            on(&mut n, Channel::Bus, k as u16, hello_from_host()).is_empty(),
            "no reply on the bus"
        );
        let out = measure(&mut n, t, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
        if has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::LinkLost),
        ) {
            lost_at.get_or_insert(t);
        }
    }
    let lost_at = lost_at.expect("LinkLost while only the bus talks");
    assert!((lost_at - 1.002).abs() < 0.003, "lost at {lost_at}");
    assert_eq!(n.faults().bus_frames_refused, 700);
    // A host frame re-arms it: LinkLost again only after another full timeout.
    send(&mut n, 2, hello_from_host());
    let mut again = 0;
    for k in 701..=1300u32 {
        let out = measure(
            &mut n,
            f64::from(k) * 0.002,
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
        );
        again += usize::from(has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::LinkLost),
        ));
    }
    assert_eq!(again, 1);
}

#[test]
fn plans_on_the_bus_and_measurements_on_the_host_link_change_nothing() {
    let mut n = node();
    // A bus device cannot give the node a plan.
    assert!(on(
        &mut n,
        Channel::Bus,
        1,
        Message::ModelUpdate(model_update(1, 0.0, 0.5))
    )
    .is_empty());
    assert!(on(
        &mut n,
        Channel::Bus,
        2,
        Message::PlanSegment(segment(1, 0, 0.0, false))
    )
    .is_empty());
    assert_eq!(n.pending_plan(), firmware_core::node::NO_PLAN);
    assert_eq!(n.buffered(), 0);
    assert_eq!(n.faults().bus_frames_refused, 2);
    // A measurement on the host link is Nacked and does not drive the controller.
    let out = on(
        &mut n,
        Channel::Host,
        3,
        measurement(0.5, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
    );
    assert_eq!(nack_reason(&out), Some(NackReason::WrongChannel));
    assert!(!has(&out, |m| matches!(m, Message::Command(_))));
    assert_eq!(n.faults().host_frames_refused, 1);
    // ... nor move its clock: the bus may still deliver an earlier time.
    let out = measure(&mut n, 0.1, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
    assert!(!has(
        &out,
        |m| matches!(m, Message::Fault(f) if f.code == FaultCode::MeasurementRejected)
    ));
    assert_eq!(n.faults().measurements_rejected, 0);
}

#[test]
fn a_repeat_is_acked_only_when_it_equals_what_the_node_holds() {
    let mut n = node();
    let mu = model_update(1, 0.0, 0.5);
    assert_eq!(
        send(&mut n, 1, Message::ModelUpdate(mu.clone()))[0],
        Message::Ack(Ack { seq: 1 })
    );
    assert_eq!(
        send(&mut n, 2, Message::ModelUpdate(mu.clone()))[0],
        Message::Ack(Ack { seq: 2 })
    );
    let mut nan = mu.clone();
    nan.phi0 = values([f32::NAN, 0.3, 0.3]);
    assert_eq!(
        nack_reason(&send(&mut n, 3, Message::ModelUpdate(nan))),
        Some(NackReason::ConflictingRepeat)
    );
    let mut wider = mu.clone();
    wider.theta_hi = values([0.6]);
    assert_eq!(
        nack_reason(&send(&mut n, 4, Message::ModelUpdate(wider))),
        Some(NackReason::ConflictingRepeat)
    );
    // Segments: an equal repeat is Acked, one with NaN knots is refused for its values, one
    // with other valid knots as conflicting.
    for seq in [5, 6] {
        assert_eq!(
            send(&mut n, seq, Message::PlanSegment(segment(1, 0, 0.0, false)))[0],
            Message::Ack(Ack { seq })
        );
    }
    let mut bad = segment(1, 0, 0.0, false);
    bad.knots[2].y = values([f32::NAN, 1.0, 1.0]);
    assert_eq!(
        nack_reason(&send(&mut n, 7, Message::PlanSegment(bad))),
        Some(NackReason::InvalidValue)
    );
    let mut other = segment(1, 0, 0.0, false);
    other.knots[2].y = values([0.1, 1.0, 1.0]);
    assert_eq!(
        nack_reason(&send(&mut n, 8, Message::PlanSegment(other))),
        Some(NackReason::ConflictingRepeat)
    );
    assert_eq!(n.buffered(), 1);
    assert_eq!(n.faults().plans_rejected, 4, "final refusals only");
}

#[test]
fn flown_and_past_the_end_segments_are_final_refusals_and_transient_nacks_are_counted_apart() {
    let mut n = node();
    send(&mut n, 1, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    // Transient: out of order, unknown plan.
    assert_eq!(
        nack_reason(&send(
            &mut n,
            2,
            Message::PlanSegment(segment(1, 1, 0.0, false))
        )),
        Some(NackReason::OutOfOrder)
    );
    assert_eq!(
        nack_reason(&send(
            &mut n,
            3,
            Message::PlanSegment(segment(7, 0, 0.0, false))
        )),
        Some(NackReason::UnknownPlan)
    );
    assert_eq!(n.faults().transient_nacks, 2);
    assert_eq!(n.faults().plans_rejected, 0);
    for (seq, i) in [(4, 0), (5, 1)] {
        send(
            &mut n,
            seq,
            Message::PlanSegment(segment(1, i, 0.0, i == 1)),
        );
    }
    // After the segment marked last: final.
    assert_eq!(
        nack_reason(&send(
            &mut n,
            6,
            Message::PlanSegment(segment(1, 2, 0.0, false))
        )),
        Some(NackReason::PastLastSegment)
    );
    // Fly past segment 0: it is consumed, and its repeat can no longer be compared.
    for k in 0..=1800u32 {
        let t = f64::from(k) * 0.002;
        measure(&mut n, t, [0.0, t as f32, 1.0], [0.0, 1.0, 0.0]);
    }
    assert_eq!(n.buffered(), 1);
    assert_eq!(
        nack_reason(&send(
            &mut n,
            7,
            Message::PlanSegment(segment(1, 0, 0.0, false))
        )),
        Some(NackReason::AlreadyFlown)
    );
    assert_eq!(n.faults().plans_rejected, 2);
    assert_eq!(n.faults().transient_nacks, 2);
    for r in [
        NackReason::BufferFull,
        NackReason::OutOfOrder,
        NackReason::UnknownPlan,
    ] {
        assert!(r.is_transient());
    }
    for r in [
        NackReason::AlreadyFlown,
        NackReason::PastLastSegment,
        NackReason::ConflictingRepeat,
        NackReason::WrongChannel,
    ] {
        assert!(!r.is_transient());
    }
}

#[test]
fn the_busiest_command_phase_fits_the_outbox() {
    // One measurement that refuses a pending plan at its switch, finds the link lost, runs
    // out of plan and starts holding: every one of its replies is kept.
    let mut n = node();
    // Plan 1 from 0.5 s to 4 s; the host falls silent at 3 s after sending plan 2 (from 4 s).
    send(&mut n, 1, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    send(&mut n, 2, Message::PlanSegment(segment(1, 0, 0.5, true)));
    for k in 0..2000u32 {
        let t = f64::from(k) * 0.002;
        if k == 1500 {
            send(&mut n, 3, Message::ModelUpdate(model_update(2, 0.0, 0.5)));
            send(&mut n, 4, Message::PlanSegment(segment(2, 0, 4.0, true)));
        }
        let y = t.min(4.0) as f32;
        measure(&mut n, t, [0.0, y, 1.0], [0.0, 1.0, 0.0]);
    }
    let mut out = Outbox::new();
    let m = measurement(4.002, [2.0, 3.5, 1.0], [0.0, 0.0, 0.0]);
    n.handle(Channel::Bus, &Frame { seq: 9, message: m }, &mut out);
    assert!(matches!(out[0], Message::Command(_)));
    assert!(
        has(
            &out,
            |m| matches!(m, Message::Nack(k) if k.reason == NackReason::TubeCheckFailed)
        ),
        "{out:?}"
    );
    assert!(
        has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::LinkLost)
        ),
        "{out:?}"
    );
    assert!(
        has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::PlanExhausted)
        ),
        "{out:?}"
    );
    assert!(out.len() <= firmware_core::node::COMMAND_REPLIES);
    out.clear();
    n.finish_period(&mut out);
    assert!(out.len() <= firmware_core::node::FINISH_REPLIES);
    assert_eq!(n.faults().messages_dropped, 0);
}

#[test]
fn the_host_can_read_the_configuration_and_the_identified_box() {
    let mut n = node();
    let out = send(&mut n, 1, Message::ConfigRequest(ConfigRequest));
    let Some(Message::ConfigReport(c)) = out.first() else {
        panic!("no report: {out:?}");
    };
    let cfg = firmware_core::presets::drag3d_adtmpc::<f32>(0.0).unwrap();
    assert_eq!(
        (c.model, c.outputs, c.params, c.segment_capacity),
        (ModelKind::Drag3d, 3, 1, 4)
    );
    assert_eq!(c.control_period_us, cfg.control_period_us);
    assert_eq!(c.link_timeout_us, 1_000_000);
    assert_eq!((c.alpha_lo, c.alpha_hi, c.alpha_rate_max), (0.5, 4.0, 5.0));
    assert_eq!(c.y_max.as_slice(), cfg.y_max.as_slice());
    assert_eq!(c.accel_max.as_slice(), cfg.accel_max.as_slice());
    assert_eq!(
        (c.prior_lo.as_slice(), c.prior_hi.as_slice()),
        (&[0.0][..], &[0.5][..])
    );
    assert_eq!(
        (c.theta_lo.as_slice(), c.theta_hi.as_slice()),
        (&[0.0][..], &[0.5][..])
    );
    assert_eq!(c.smid_budget, firmware_core::presets::SMID_BUDGET);
    // A Hello for another model is refused as such (and answered with the node's own).
    let mut wrong = hello_from_host();
    if let Message::Hello(h) = &mut wrong {
        h.model = ModelKind::WingRock;
        h.outputs = 1;
    }
    let out = send(&mut n, 2, wrong);
    assert!(matches!(&out[0], Message::Hello(h) if h.model == ModelKind::Drag3d));
    assert_eq!(nack_reason(&out), Some(NackReason::ModelMismatch));
    assert!(nack_reason(&send(&mut n, 3, hello_from_host())).is_none());
    // So is a user model with the node's dimensions: the kind and the id must match too.
    let mut user = hello_from_host();
    if let Message::Hello(h) = &mut user {
        h.model = ModelKind::User;
        h.model_id = 7;
    }
    assert_eq!(
        nack_reason(&send(&mut n, 4, user)),
        Some(NackReason::ModelMismatch)
    );
}

/// A node announces a shipped kind only with that model's dimensions and id 0, so a user's
/// model cannot pass for one; a `User` node answers a Hello only with its own id.
#[test]
fn a_user_model_cannot_pass_for_a_shipped_one_and_is_told_apart_by_its_id() {
    use firmware_core::models::WingRock;
    let wing_rock = firmware_core::presets::wing_rock_adtmpc::<f32>(0.0).unwrap();
    assert!(Node::<f32, _, 1, 4, 32, 8>::new(wing_rock, WingRock).is_ok());
    let with_id = firmware_core::node::NodeConfig {
        model_id: 3,
        ..wing_rock
    };
    assert!(Node::<f32, _, 1, 4, 32, 8>::new(with_id, WingRock).is_err());
    let drag = firmware_core::presets::drag3d_adtmpc::<f32>(0.0).unwrap();
    let as_wing_rock = firmware_core::node::NodeConfig {
        kind: ModelKind::WingRock,
        ..drag
    };
    let model = firmware_core::presets::drag3d_model();
    assert!(DragNode::new(as_wing_rock, model).is_err());
    let user = firmware_core::node::NodeConfig {
        kind: ModelKind::User,
        model_id: 0x0701,
        ..drag
    };
    let mut n = DragNode::new(user, model).unwrap();
    let hello = |id: u16| {
        Message::Hello(Hello {
            model: ModelKind::User,
            model_id: id,
            outputs: 3,
            params: 1,
            segment_capacity: 0,
            control_period_us: 2000,
        })
    };
    let out = send(&mut n, 1, hello(0x0702));
    assert!(
        matches!(&out[0], Message::Hello(h) if (h.model, h.model_id) == (ModelKind::User, 0x0701))
    );
    assert_eq!(nack_reason(&out), Some(NackReason::ModelMismatch));
    assert!(nack_reason(&send(&mut n, 2, hello(0x0701))).is_none());
}

#[test]
fn a_period_without_its_tube_step_loses_the_certificate_until_the_next_plan() {
    let mut n = node();
    send(&mut n, 1, Message::ModelUpdate(model_update(1, 0.0, 0.5)));
    send(&mut n, 2, Message::PlanSegment(segment(1, 0, 0.0, false)));
    send(&mut n, 3, Message::PlanSegment(segment(1, 1, 0.0, false)));
    let on_plan = |n: &mut DragNode, t: f64| measure(n, t, [0.0, t as f32, 1.0], [0.0, 1.0, 0.0]);
    let in_tube = |out: &[Message]| {
        out.iter().find_map(|m| match m {
            Message::Telemetry(tel) => Some(tel.in_tube),
            _ => None,
        })
    };
    assert_eq!(in_tube(&on_plan(&mut n, 0.0)), Some(0b111));
    assert_eq!(in_tube(&on_plan(&mut n, 0.002)), Some(0b111));
    // A rejected measurement: the period is flown on the previous command without a step.
    let out = measure(&mut n, 0.004, [f32::NAN, 0.0, 1.0], [0.0, 1.0, 0.0]);
    assert!(has(
        &out,
        |m| matches!(m, Message::Fault(f) if f.code == FaultCode::TubeUncertified)
    ));
    let mut faults = 0;
    for k in 3..20u32 {
        let out = on_plan(&mut n, f64::from(k) * 0.002);
        assert_eq!(
            in_tube(&out),
            Some(0),
            "no output is claimed inside an uncertified tube"
        );
        faults += out
            .iter()
            .filter(|m| matches!(m, Message::Fault(f) if f.code == FaultCode::TubeUncertified))
            .count();
    }
    assert_eq!(faults, 0, "reported once per loss");
    assert_eq!(n.faults().uncertified_periods, 18);
    assert_eq!(n.faults().tube_exits, 0);
    // The next plan restores it: its switch checks the state against a fresh tube.
    send(&mut n, 4, Message::ModelUpdate(model_update(2, 0.0, 0.5)));
    send(&mut n, 5, Message::PlanSegment(segment(2, 0, 0.05, false)));
    for k in 20..25u32 {
        on_plan(&mut n, f64::from(k) * 0.002);
    }
    assert_eq!(in_tube(&on_plan(&mut n, 0.05)), Some(0b111));
    assert_eq!(n.active_plan(), 2);
}

#[test]
fn a_hello_for_another_model_does_not_keep_the_link_alive() {
    let mut n = node();
    send(&mut n, 1, hello_from_host());
    let mut wrong = hello_from_host();
    if let Message::Hello(h) = &mut wrong {
        h.params = 4;
    }
    let mut lost = false;
    for k in 0..600u32 {
        let t = f64::from(k) * 0.002;
        if k % 50 == 0 {
            send(&mut n, k as u16, wrong.clone());
        }
        let out = measure(&mut n, t, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
        lost |= has(
            &out,
            |m| matches!(m, Message::Fault(f) if f.code == FaultCode::LinkLost),
        );
    }
    assert!(lost, "a mismatching host re-armed the link timer");
}

#[test]
fn plan_segments_on_the_bus_do_not_hold_back_identification() {
    use firmware_core::node::Endpoint;
    let cfg = NodeConfig {
        noise_bound: Vector3::repeat(0.0),
        smid_sample_every: 1,
        smid_update_every: 1,
        link_timeout_us: u32::MAX,
        ..firmware_core::presets::drag3d_adtmpc(0.0).unwrap()
    };
    let node: DragNode = Node::new(cfg, Drag3d::new(Vector3::new(0.0, 0.0, -9.8))).unwrap();
    let mut ep: Endpoint<f32, Drag3d<f32>, 3, 1, 16, 4, MAX_FRAME> = Endpoint::new(node);
    let frame = |seq: u16, m: &Message| {
        let mut b = [0u8; MAX_FRAME];
        let n = encode_frame(seq, m, &mut b).unwrap();
        b[..n].to_vec()
    };
    let seg = Message::PlanSegment(segment(1, 0, 0.0, false));
    for k in 0..40u16 {
        let t = f64::from(k) * 0.002;
        let v = 0.5 + 0.01 * f64::from(k);
        let m = Message::Measurement(Measurement {
            t_us: (t * 1e6) as u32,
            y: values([0.0, 0.0, 1.0]),
            ydot: values([v as f32, 0.0, 0.0]),
            accel: values([(-0.15 * v * v + 0.5) as f32, 0.0, -9.8]),
        });
        let mut bus = frame(2 * k, &seg);
        bus.extend(frame(2 * k + 1, &m));
        ep.receive(Channel::Bus, &bus, |_| {}, |_, _| {});
        ep.idle(|_, _| {});
    }
    assert_eq!(ep.node().faults().bus_frames_refused, 40);
    assert!(
        ep.node().smid_updates() >= 5,
        "{} updates",
        ep.node().smid_updates()
    );
}
