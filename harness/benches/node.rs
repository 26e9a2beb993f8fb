//! Host benchmarks of the node and the wire (no timing assertions; numbers go in the
//! issue notes): one node control step (Measurement → Command: validation, plan sample and
//! step bounds, controller, monitor, tube step) on the drag model in `f32`, and one frame
//! encode and decode of a Measurement and of a full PlanSegment.
//!
//! Run: `cargo bench -p harness --bench node`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use firmware_core::models::Drag3d;
use firmware_core::node::{Node, NodeConfig, Outbox};
use firmware_core::protocol::*;
use nalgebra::Vector3;

fn segment(index: u16) -> PlanSegment {
    PlanSegment {
        plan: 1,
        index,
        last: false,
        t0_us: 3_500_000 * u32::from(index),
        dt_us: 500_000,
        knots: (0..KNOTS_PER_SEGMENT)
            .map(|k| {
                let t = 0.5 * (7 * index as usize + k) as f32;
                Knot {
                    y: values([0.0, t, 1.0]),
                    ydot: values([0.0, 1.0, 0.0]),
                    alpha: values([2.0, 2.0, 2.0]),
                }
            })
            .collect(),
    }
}

fn node() -> Node<f32, Drag3d<f32>, 3, 1, 32, 8> {
    let cfg = NodeConfig {
        smid_sample_every: 0,
        telemetry_every: 0,
        link_timeout_us: u32::MAX,
        ..firmware_core::presets::drag3d_adtmpc(0.0).unwrap()
    };
    let mut n = Node::new(cfg, Drag3d::new(Vector3::new(0.0, 0.0, -9.8))).unwrap();
    let mut out = Outbox::new();
    let mu = ModelUpdate {
        plan: 1,
        theta_lo: values([0.0]),
        theta_hi: values([0.5]),
        phi0: values([0.3; 3]),
        omega0: values([0.1; 3]),
    };
    n.handle(
        &Frame {
            seq: 0,
            message: Message::ModelUpdate(mu),
        },
        &mut out,
    );
    for i in 0..4 {
        n.handle(
            &Frame {
                seq: 1 + i,
                message: Message::PlanSegment(segment(i)),
            },
            &mut out,
        );
    }
    n
}

fn benches(c: &mut Criterion) {
    // 1000 control steps (2 s of a 14 s plan, state on the reference) per iteration.
    c.bench_function("node_steps_x1000/drag3d/f32", |b| {
        b.iter_batched_ref(
            node,
            |n| {
                for k in 0..1000u32 {
                    let t = k * 2000;
                    let m = Message::Measurement(Measurement {
                        t_us: t,
                        y: values([0.0, t as f32 * 1e-6, 1.0]),
                        ydot: values([0.0, 1.0, 0.0]),
                        accel: values([0.0, 0.0, 0.0]),
                    });
                    let mut out = Outbox::new();
                    n.handle(black_box(&Frame { seq: 0, message: m }), &mut out);
                    black_box(out);
                }
            },
            criterion::BatchSize::LargeInput,
        )
    });
    let meas = Message::Measurement(Measurement {
        t_us: 123_456,
        y: values([0.1, 5.0, 1.0]),
        ydot: values([0.0, 1.2, -0.1]),
        accel: values([0.3, -9.8, 0.0]),
    });
    for (name, msg) in [
        ("measurement", meas),
        ("plan_segment", Message::PlanSegment(segment(2))),
    ] {
        let mut buf = [0u8; MAX_FRAME];
        c.bench_function(&format!("frame_encode/{name}"), |b| {
            b.iter(|| encode_frame(7, black_box(&msg), &mut buf).unwrap())
        });
        let n = encode_frame(7, &msg, &mut buf).unwrap();
        let frame = buf[..n].to_vec();
        c.bench_function(&format!("frame_decode/{name}"), |b| {
            b.iter(|| {
                let mut rx = FrameReceiver::<MAX_FRAME>::new();
                let mut got = None;
                rx.feed(black_box(&frame), |r| got = Some(r));
                black_box(got)
            })
        });
    }
}

criterion_group!(node_benches, benches);
criterion_main!(node_benches);
