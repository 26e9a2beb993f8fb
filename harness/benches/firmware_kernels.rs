//! Host benchmarks of the firmware kernels (no timing assertions anywhere; numbers go in
//! the issue notes): one controller step for each model, one SMID update (wing rock,
//! p = 4, W = 32) from a full window of cutting slabs, in f32 and f64.
//!
//! Run: `cargo bench -p harness --bench firmware_kernels`.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use firmware_core::boundary_layer::{BoundaryLayerController, SlidingGains};
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::reference::Reference;
use firmware_core::smid::{Sample, Smid};
use firmware_core::Real;
use nalgebra::{Vector1, Vector3, Vector4};

fn wing_rock_box<T: Real>() -> ParamBox<T, 4> {
    ParamBox::from_center(
        Vector4::new(-32.7, 1.43, -5.48, 0.1).map(T::lit),
        Vector4::new(2.5, 0.5, 1.2, 0.02).map(T::lit),
    )
    .unwrap()
}

fn controller_steps<T: Real>(c: &mut Criterion, name: &str) {
    let unc = Uncertainty::new(wing_rock_box::<T>(), Vector1::new(T::one())).unwrap();
    let ctrl = BoundaryLayerController::new(
        SlidingGains::new(Vector1::new(T::lit(2.0)), Vector1::new(T::lit(0.1))).unwrap(),
    );
    let x = OutputState::new(Vector1::new(T::lit(0.31)), Vector1::new(T::lit(0.42)));
    let r = Reference::new(
        Vector1::new(T::lit(0.3)),
        Vector1::new(T::lit(0.4)),
        Vector1::new(T::lit(-1.0)),
    );
    let (phi, alpha) = (Vector1::new(T::lit(0.2)), Vector1::new(T::lit(6.0)));
    c.bench_function(&format!("controller_step/wing_rock/{name}"), |b| {
        b.iter(|| {
            ctrl.command(
                &WingRock,
                black_box(&unc),
                black_box(&x),
                black_box(&r),
                &phi,
                &alpha,
            )
        })
    });

    let box1 = ParamBox::new(Vector1::new(T::zero()), Vector1::new(T::lit(0.2))).unwrap();
    let unc = Uncertainty::new(box1, Vector3::repeat(T::lit(0.5))).unwrap();
    let ctrl = BoundaryLayerController::new(
        SlidingGains::new(Vector3::repeat(T::lit(2.0)), Vector3::repeat(T::lit(0.1))).unwrap(),
    );
    let model = Drag3d::<T>::with_earth_gravity();
    let x = OutputState::new(
        Vector3::new(T::lit(0.1), T::lit(5.0), T::lit(1.0)),
        Vector3::new(T::lit(0.2), T::lit(1.9), T::zero()),
    );
    let r = Reference::new(
        Vector3::new(T::zero(), T::lit(5.1), T::one()),
        Vector3::new(T::zero(), T::lit(2.0), T::zero()),
        Vector3::new(T::lit(0.3), T::zero(), T::zero()),
    );
    let (phi, alpha) = (Vector3::repeat(T::lit(0.3)), Vector3::repeat(T::lit(2.0)));
    c.bench_function(&format!("controller_step/drag3d/{name}"), |b| {
        b.iter(|| {
            ctrl.command(
                &model,
                black_box(&unc),
                black_box(&x),
                black_box(&r),
                &phi,
                &alpha,
            )
        })
    });
}

/// A window of 32 wing-rock samples along a roll oscillation with the disturbance at ±D.
fn full_window<T: Real>() -> Smid<T, 1, 4, 32> {
    let truth = [-31.2, 1.71, -6.1, 0.093];
    let b = wing_rock_box::<T>();
    let unc = Uncertainty::new(b, Vector1::new(T::one())).unwrap();
    let mut smid = Smid::new(b, Vector1::new(T::lit(0.1))).unwrap();
    for k in 0..32 {
        let t = k as f64 * 0.05;
        let (p, r) = (0.5 * (2.0 * t).sin(), (2.0 * t).cos());
        let u = 5.0 * (3.0 * t).sin();
        let d = if (t * 2.0).sin() > 0.0 { 1.0 } else { -1.0 };
        let a =
            truth[0] * p + truth[1] * r + truth[2] * p.abs() * r + truth[3] * r.abs() * r + u + d;
        let x = OutputState::new(Vector1::new(T::lit(p)), Vector1::new(T::lit(r)));
        smid.push(
            &WingRock,
            &unc,
            &Sample {
                x,
                u: Vector1::new(T::lit(u)),
                accel: Vector1::new(T::lit(a)),
            },
        )
        .unwrap();
    }
    smid
}

fn smid_update<T: Real>(c: &mut Criterion, name: &str) {
    let smid = full_window::<T>();
    let report = smid.clone().update();
    eprintln!("smid_update/wing_rock_p4_w32/{name}: {report:?}");
    c.bench_function(&format!("smid_update/wing_rock_p4_w32/{name}"), |b| {
        b.iter_batched(|| smid.clone(), |mut s| s.update(), BatchSize::SmallInput)
    });
}

fn benches(c: &mut Criterion) {
    controller_steps::<f32>(c, "f32");
    controller_steps::<f64>(c, "f64");
    smid_update::<f32>(c, "f32");
    smid_update::<f64>(c, "f64");
}

criterion_group!(kernels, benches);
criterion_main!(kernels);
