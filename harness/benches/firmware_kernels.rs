//! Host benchmarks of the firmware kernels (no timing assertions anywhere; numbers go in
//! the issue notes): one controller step for each model, one SMID update from a full window
//! of cutting slabs (wing rock p = 4, drag p = 1, W = 32), in f32 and f64 — the same
//! workloads (`firmware_core::workloads`) the firmware image counts instructions of.
//!
//! Run: `cargo bench -p harness --bench firmware_kernels`.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use firmware_core::boundary_layer::BoundaryLayerController;
use firmware_core::model::Model;
use firmware_core::models::WingRock;
use firmware_core::workloads::{
    drag_control, drag_window, wing_rock_control, wing_rock_window, ControlCase,
};
use firmware_core::Real;

fn control<T: Real, const M: usize, const P: usize>(
    c: &mut Criterion,
    name: &str,
    model: &impl Model<T, M, P>,
    case: ControlCase<T, M, P>,
) {
    let ctrl = BoundaryLayerController::new(case.gains);
    c.bench_function(name, |b| {
        b.iter(|| {
            ctrl.command(
                model,
                black_box(&case.unc),
                black_box(&case.x),
                black_box(&case.r),
                &case.phi,
                &case.alpha,
            )
        })
    });
}

fn kernels<T: Real>(c: &mut Criterion, name: &str) {
    control(
        c,
        &format!("controller_step/wing_rock/{name}"),
        &WingRock,
        wing_rock_control::<T>().unwrap(),
    );
    control(
        c,
        &format!("controller_step/drag3d/{name}"),
        &firmware_core::presets::drag3d_model::<T>(),
        drag_control::<T>().unwrap(),
    );
    let smid = wing_rock_window::<T>().unwrap();
    eprintln!(
        "smid_update/wing_rock_p4_w32/{name}: {:?}",
        smid.clone().update()
    );
    c.bench_function(&format!("smid_update/wing_rock_p4_w32/{name}"), |b| {
        b.iter_batched(|| smid.clone(), |mut s| s.update(), BatchSize::SmallInput)
    });
    let smid = drag_window::<T>().unwrap();
    eprintln!(
        "smid_update/drag_p1_w32/{name}: {:?}",
        smid.clone().update()
    );
    c.bench_function(&format!("smid_update/drag_p1_w32/{name}"), |b| {
        b.iter_batched(|| smid.clone(), |mut s| s.update(), BatchSize::SmallInput)
    });
}

fn benches(c: &mut Criterion) {
    kernels::<f32>(c, "f32");
    kernels::<f64>(c, "f64");
}

criterion_group!(kernels_group, benches);
criterion_main!(kernels_group);
