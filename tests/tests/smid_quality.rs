//! Identification quality of the dual-simplex SMID (issue 13): every bound is compared with
//! the solver firmware-core shipped before (kept in `dtmpc_tests::legacy`) and with the exact
//! box (vertex enumeration in f64 on the unwidened slabs), on random wing-rock windows with
//! the disturbance and noise at or inside their bounds.

use dtmpc_tests::legacy::smid::Smid as LegacySmid;
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::WingRock;
use firmware_core::smid::{Sample, Smid};
use firmware_core::Real;
use nalgebra::{DMatrix, DVector, SVector, Vector1, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CENTER: [f64; 4] = [-32.7, 1.43, -5.48, 0.1];
const HALF: [f64; 4] = [2.5, 0.5, 1.2, 0.02];
const D: f64 = 1.0;

struct Window {
    truth: Vector4<f64>,
    noise: f64,
    /// `(φ, φ̇, u, a)` per sample.
    samples: Vec<(f64, f64, f64, f64)>,
}

fn window(rng: &mut ChaCha8Rng, len: usize) -> Window {
    let truth = Vector4::from_fn(|j, _| CENTER[j] + HALF[j] * rng.random_range(-1.0..=1.0));
    let noise = if rng.random_bool(0.5) {
        0.0
    } else {
        rng.random_range(0.0..0.5)
    };
    let at_bound = |rng: &mut ChaCha8Rng| match rng.random_range(0..3) {
        0 => 1.0,
        1 => -1.0,
        _ => rng.random_range(-1.0..1.0),
    };
    // A roll oscillation sampled every 10 ms (consecutive slabs nearly parallel) or
    // scattered states.
    let smooth = rng.random_bool(0.5);
    let (w, ph) = (rng.random_range(1.0..6.0), rng.random_range(0.0..6.3));
    let samples = (0..len)
        .map(|k| {
            let (p, r) = if smooth {
                let t = 0.01 * k as f64;
                (0.5 * (w * t + ph).sin(), 0.5 * w * (w * t + ph).cos())
            } else {
                (rng.random_range(-1.0..1.0), rng.random_range(-2.0..2.0))
            };
            let u = rng.random_range(-20.0..20.0);
            let a = truth[0] * p
                + truth[1] * r
                + truth[2] * p.abs() * r
                + truth[3] * r.abs() * r
                + u
                + at_bound(rng) * D
                + at_bound(rng) * noise;
            (p, r, u, a)
        })
        .collect();
    Window {
        truth,
        noise,
        samples,
    }
}

/// Table 4.3's box in `T`, rounded outward (so it holds the f64 box and every truth in it).
fn prior<T: Real>() -> ParamBox<T, 4> {
    ParamBox::new(
        Vector4::from_fn(|j, _| T::lit_down(CENTER[j] - HALF[j])),
        Vector4::from_fn(|j, _| T::lit_up(CENTER[j] + HALF[j])),
    )
    .unwrap()
}

fn sample<T: Real>(s: &(f64, f64, f64, f64)) -> Sample<T, 1> {
    Sample {
        x: OutputState::new(Vector1::new(T::lit(s.0)), Vector1::new(T::lit(s.1))),
        u: Vector1::new(T::lit(s.2)),
        accel: Vector1::new(T::lit(s.3)),
    }
}

/// The new SMID's box after one update over the window.
fn new_box<T: Real, const W: usize>(w: &Window) -> ParamBox<f64, 4> {
    let b = prior::<T>();
    let unc = Uncertainty::new(b, Vector1::new(T::lit(D))).unwrap();
    let mut smid: Smid<T, 1, 4, W> = Smid::new(b, Vector1::new(T::lit(w.noise))).unwrap();
    for s in &w.samples {
        smid.push(&WingRock, &unc, &sample(s)).unwrap();
    }
    smid.update();
    ParamBox::new(
        smid.theta().lo().map(T::to_f64),
        smid.theta().hi().map(T::to_f64),
    )
    .unwrap()
}

/// The legacy SMID's box after one update over the window.
fn legacy_box<T: Real, const W: usize>(w: &Window) -> ParamBox<f64, 4> {
    let b = prior::<T>();
    let unc = Uncertainty::new(b, Vector1::new(T::lit(D))).unwrap();
    let mut smid: LegacySmid<T, 1, 4, W> =
        LegacySmid::new(b, Vector1::new(T::lit(w.noise))).unwrap();
    for s in &w.samples {
        smid.push(&WingRock, &unc, &sample(s)).unwrap();
    }
    smid.update();
    ParamBox::new(
        smid.theta().lo().map(T::to_f64),
        smid.theta().hi().map(T::to_f64),
    )
    .unwrap()
}

/// The exact box: min and max of every θ_j over the feasible vertices of the prior box and
/// the exact slabs `|a − u − φᵀθ| ≤ D + N` (vertex enumeration in f64).
fn exact_box(w: &Window) -> Option<ParamBox<f64, 4>> {
    let mut planes: Vec<(SVector<f64, 4>, f64)> = Vec::new();
    let mut slabs: Vec<(SVector<f64, 4>, f64, f64)> = Vec::new();
    for j in 0..4 {
        let e = SVector::<f64, 4>::from_fn(|i, _| if i == j { 1.0 } else { 0.0 });
        planes.push((e, CENTER[j] - HALF[j]));
        planes.push((e, CENTER[j] + HALF[j]));
    }
    for &(p, r, u, a) in &w.samples {
        let phi = SVector::<f64, 4>::new(p, r, p.abs() * r, r.abs() * r);
        let (c, h) = (a - u, D + w.noise);
        planes.push((phi, c - h));
        planes.push((phi, c + h));
        slabs.push((phi, c, h));
    }
    let inside = |x: &SVector<f64, 4>| {
        (0..4).all(|j| (x[j] - CENTER[j]).abs() <= HALF[j] * (1.0 + 1e-12) + 1e-12)
            && slabs
                .iter()
                .all(|(phi, c, h)| (c - phi.dot(x)).abs() <= h + 1e-9 * (1.0 + c.abs()))
    };
    let (mut lo, mut hi) = (
        SVector::<f64, 4>::repeat(f64::INFINITY),
        SVector::<f64, 4>::repeat(f64::NEG_INFINITY),
    );
    let n = planes.len();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                for d in c + 1..n {
                    let idx = [a, b, c, d];
                    let m = DMatrix::<f64>::from_fn(4, 4, |r, k| planes[idx[r]].0[k]);
                    if m.determinant().abs() < 1e-12 {
                        continue;
                    }
                    let rhs = DVector::<f64>::from_fn(4, |r, _| planes[idx[r]].1);
                    let Some(x) = m.lu().solve(&rhs) else {
                        continue;
                    };
                    let x = SVector::<f64, 4>::from_column_slice(x.as_slice());
                    if inside(&x) {
                        lo = lo.inf(&x);
                        hi = hi.sup(&x);
                    }
                }
            }
        }
    }
    ParamBox::new(lo, hi).ok()
}

/// How much wider than `reference` the box is at each bound, as a fraction of the prior
/// width (positive: looser).
fn excess(b: &ParamBox<f64, 4>, reference: &ParamBox<f64, 4>) -> [f64; 8] {
    let mut out = [0.0; 8];
    for j in 0..4 {
        let w = 2.0 * HALF[j];
        out[2 * j] = (reference.lo()[j] - b.lo()[j]) / w;
        out[2 * j + 1] = (b.hi()[j] - reference.hi()[j]) / w;
    }
    out
}

#[test]
fn new_bounds_are_sound_and_at_least_as_tight_as_the_previous_solver() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5a1d);
    // (tighter, looser) counts per precision: f32, f64.
    let mut counts = [(0usize, 0usize); 2];
    let mut compared = 0;
    let (mut worst_new, mut worst_old) = (0.0f64, 0.0f64);
    let (mut worst_vs_old32, mut worst_vs_old64) = (0.0f64, 0.0f64);
    let (mut width_new32, mut width_old32) = (0.0f64, 0.0f64);
    for _ in 0..150 {
        let w = window(&mut rng, 32);
        let new32 = new_box::<f32, 32>(&w);
        let old32 = legacy_box::<f32, 32>(&w);
        let new64 = new_box::<f64, 32>(&w);
        let old64 = legacy_box::<f64, 32>(&w);
        for b in [&new32, &new64] {
            assert!(b.contains(&w.truth), "truth {:?} excluded: {b:?}", w.truth);
        }
        // Against the old solver in the same precision, bound by bound.
        for (new, old, tol, worst, count) in [
            (&new32, &old32, 1e-4, &mut worst_vs_old32, 0),
            (&new64, &old64, 1e-6, &mut worst_vs_old64, 1),
        ] {
            for (k, e) in excess(new, old).iter().enumerate() {
                compared += 1;
                assert!(*e <= tol, "bound {k}: the new solver is looser by {e} of the width\n new {new:?}\n old {old:?}");
                *worst = worst.max(*e);
                counts[count].0 += usize::from(*e < -1e-6);
                counts[count].1 += usize::from(*e > 1e-6);
            }
        }
        width_new32 += (0..4)
            .map(|j| new32.width()[j] / (2.0 * HALF[j]))
            .sum::<f64>();
        width_old32 += (0..4)
            .map(|j| old32.width()[j] / (2.0 * HALF[j]))
            .sum::<f64>();
        // f32 against f64 (the same slabs up to rounding): how loose f32 is.
        worst_new = excess(&new32, &new64)
            .iter()
            .fold(worst_new, |m, e| m.max(*e));
        worst_old = excess(&old32, &old64)
            .iter()
            .fold(worst_old, |m, e| m.max(*e));
    }
    println!(
        "{compared} bounds: new tighter / looser by more than 1e-6 of the width in {:?} (f32) and {:?} (f64), looser by at most {worst_vs_old32:.2e} (f32), {worst_vs_old64:.2e} (f64); \
         mean f32 width {:.4} (previous solver {:.4}); f32 looser than f64 by at most {worst_new:.2e} (previous solver {worst_old:.2e})",
        counts[0], counts[1], width_new32 / 600.0, width_old32 / 600.0
    );
    // In aggregate at least as tight as before, and never much looser than f64.
    assert!(width_new32 <= width_old32, "{width_new32} > {width_old32}");
    assert!(
        worst_new <= worst_old + 1e-6,
        "f32 got looser: {worst_new} vs {worst_old}"
    );
}

#[test]
fn new_bounds_are_close_to_the_exact_box() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xe8ac7);
    let (mut worst32, mut worst64, mut worst_old32, mut windows) = (0.0f64, 0.0f64, 0.0f64, 0);
    for _ in 0..40 {
        let w = window(&mut rng, 8);
        let Some(exact) = exact_box(&w) else { continue };
        windows += 1;
        let new32 = new_box::<f32, 8>(&w);
        let new64 = new_box::<f64, 8>(&w);
        // Sound: the exact box is inside (it holds the truth, and every bound is outward), up to
        // the rounding of the enumeration's own vertex solves.
        for b in [&new32, &new64] {
            let e = excess(b, &exact);
            assert!(
                e.iter().all(|v| *v >= -1e-12),
                "exact {exact:?}\n got {b:?}"
            );
        }
        let old32 = legacy_box::<f32, 8>(&w);
        let e32 = excess(&new32, &exact).iter().fold(0.0f64, |m, e| m.max(*e));
        let old = excess(&old32, &exact).iter().fold(0.0f64, |m, e| m.max(*e));
        // f32 is far from exact on smooth windows (the rounding widening ρ of nearly
        // parallel slabs, the same data for both solvers); it must not be worse than before.
        assert!(e32 <= old + 1e-4, "new f32 {e32} looser than the previous solver's {old}\n new {new32:?}\n old {old32:?}\n exact {exact:?}");
        worst_old32 = worst_old32.max(old);
        worst32 = worst32.max(e32);
        worst64 = excess(&new64, &exact)
            .iter()
            .fold(worst64, |m, e| m.max(*e));
    }
    println!("{windows} windows: looser than exact by at most {worst32:.2e} (f32; previous solver {worst_old32:.2e}), {worst64:.2e} (f64) of the prior width");
    assert!(worst64 < 1e-6, "f64 {worst64}");
}
