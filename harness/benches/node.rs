//! Host benchmarks of the node and the wire (no timing assertions; numbers go in the
//! issue notes): one node control step (Measurement → Command: validation, plan sample and
//! step bounds, controller, monitor, tube step) on the drag model in `f32`, and one frame
//! encode and decode of a Measurement and of a full PlanSegment.
//!
//! Run: `cargo bench -p harness --bench node`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use firmware_core::node::{Channel, Outbox};
use firmware_core::protocol::*;
use firmware_core::workloads::{drag_node_on_straight_plan, frame_workloads, straight_measurement};

fn benches(c: &mut Criterion) {
    // 1000 control steps (2 s of a 14 s plan, state on the reference) per iteration.
    c.bench_function("node_steps_x1000/drag3d/f32", |b| {
        b.iter_batched_ref(
            || drag_node_on_straight_plan::<f32>(4).unwrap(),
            |n| {
                for k in 0..1000u32 {
                    let m = straight_measurement(k * 2000);
                    let mut out = Outbox::new();
                    n.handle(
                        Channel::Bus,
                        black_box(&Frame { seq: 0, message: m }),
                        &mut out,
                    );
                    black_box(&out);
                    out.clear();
                    n.finish_period(&mut out);
                    black_box(out);
                }
            },
            criterion::BatchSize::LargeInput,
        )
    });
    for (name, msg) in frame_workloads() {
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
