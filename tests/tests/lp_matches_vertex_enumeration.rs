//! The dense LP against brute-force vertex enumeration, and its statuses.

use firmware_core::lp::{dual_bound, DenseLp, LpSettings, LpStatus};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

const N: usize = 3;
const CAP: usize = 32;

/// Minimum of cᵀx over all feasible vertices (every N-subset of rows whose system is
/// regular). `None` when no vertex is feasible.
fn brute_force(rows: &[(SVector<f64, N>, f64)], c: &SVector<f64, N>) -> Option<f64> {
    let m = rows.len();
    let mut best: Option<f64> = None;
    for i in 0..m {
        for j in (i + 1)..m {
            for k in (j + 1)..m {
                let a = SMatrix::<f64, N, N>::from_rows(&[
                    rows[i].0.transpose(),
                    rows[j].0.transpose(),
                    rows[k].0.transpose(),
                ]);
                let b = SVector::<f64, N>::new(rows[i].1, rows[j].1, rows[k].1);
                if a.determinant().abs() < 1e-9 {
                    continue;
                }
                let Some(x) = a.lu().solve(&b) else { continue };
                let scale = 1.0 + x.norm();
                if rows.iter().all(|(ar, br)| ar.dot(&x) <= br + 1e-9 * scale) {
                    let v = c.dot(&x);
                    best = Some(best.map_or(v, |b: f64| b.min(v)));
                }
            }
        }
    }
    best
}

fn row() -> impl Strategy<Value = (SVector<f64, N>, f64)> {
    (prop::array::uniform3(-1.0..1.0f64), -1.0..2.0f64).prop_map(|(a, b)| (SVector::from(a), b))
}

fn problem(rows: &[(SVector<f64, N>, f64)], with_box: bool) -> DenseLp<f64, N, CAP> {
    let mut lp = DenseLp::new();
    if with_box {
        for j in 0..N {
            lp.push_bounds(j, -3.0, 3.0).unwrap();
        }
    }
    for (a, b) in rows {
        lp.push(*a, *b).unwrap();
    }
    lp
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, rng_seed: proptest::test_runner::RngSeed::Fixed(0x1b2c3d), ..ProptestConfig::default() })]

    /// Bounded (box) problems: same optimum as vertex enumeration (relative 1e-6), and the
    /// same verdict on feasibility.
    #[test]
    fn optimum_matches_brute_force_vertex_enumeration(rows in prop::collection::vec(row(), 0..8), c in prop::array::uniform3(-1.0..1.0f64)) {
        let c = SVector::from(c);
        let lp = problem(&rows, true);
        let all: Vec<_> = (0..lp.len()).map(|i| firmware_core::lp::LpRows::row(&lp, i).unwrap()).collect();
        let sol = lp.solve(&c, &LpSettings::for_type()).unwrap();
        match brute_force(&all, &c) {
            Some(best) => {
                prop_assert_eq!(sol.status, LpStatus::Optimal);
                prop_assert!((sol.objective - best).abs() <= 1e-6 * (1.0 + best.abs()), "lp {} brute {}", sol.objective, best);
                for (a, b) in &all {
                    prop_assert!(a.dot(&sol.x) <= b + 1e-9 * (1.0 + b.abs()) * a.norm());
                }
            }
            None => {
                prop_assert_eq!(sol.status, LpStatus::Infeasible);
                // The Farkas combination proves it (every feasible x lies in the ±3 box).
                let (row, weight) = sol.infeasible_row.unwrap();
                let weights = sol.active.iter().copied().zip(sol.multipliers.iter().copied()).chain([(row, weight)]);
                let proof = dual_bound(&lp, &SVector::zeros(), weights, &SVector::repeat(3.0)).unwrap();
                prop_assert!(proof > 0.0, "unproven infeasibility: {}", proof);
            }
        }
    }

    /// Degenerate problems — many rows through the same vertex, duplicated rows — terminate
    /// with the right optimum.
    #[test]
    fn degenerate_problems_terminate(normals in prop::collection::vec(prop::array::uniform3(-1.0..1.0f64), 3..10), vertex in prop::array::uniform3(-1.0..1.0f64), c in prop::array::uniform3(-1.0..1.0f64)) {
        let v = SVector::from(vertex);
        let mut rows: Vec<(SVector<f64, N>, f64)> = normals.iter().map(|a| { let a = SVector::from(*a); (a, a.dot(&v)) }).collect();
        rows.extend(rows.clone());
        let lp = problem(&rows, true);
        let all: Vec<_> = (0..lp.len()).map(|i| firmware_core::lp::LpRows::row(&lp, i).unwrap()).collect();
        let c = SVector::from(c);
        let sol = lp.solve(&c, &LpSettings::for_type()).unwrap();
        prop_assert_eq!(sol.status, LpStatus::Optimal);
        let best = brute_force(&all, &c).unwrap();
        prop_assert!((sol.objective - best).abs() <= 1e-6 * (1.0 + best.abs()));
    }
}

#[test]
fn infeasible_problem_is_reported() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    lp.push(SVector::<f64, 2>::new(1.0, 0.0), -1.0).unwrap(); // x ≤ −1
    lp.push(SVector::<f64, 2>::new(-1.0, 0.0), -1.0).unwrap(); // x ≥ 1
    let sol = lp
        .solve(&SVector::<f64, 2>::new(0.0, 1.0), &LpSettings::for_type())
        .unwrap();
    assert_eq!(sol.status, LpStatus::Infeasible);
    let (row, weight) = sol.infeasible_row.unwrap();
    assert_eq!(row, 1);
    let weights = sol
        .active
        .iter()
        .copied()
        .zip(sol.multipliers.iter().copied())
        .chain([(row, weight)]);
    let proof = dual_bound(
        &lp,
        &SVector::zeros(),
        weights,
        &SVector::<f64, 2>::repeat(10.0),
    )
    .unwrap();
    assert!(
        proof > 0.0,
        "Farkas certificate does not prove infeasibility: {proof}"
    );
}

#[test]
fn unbounded_problem_is_reported() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    lp.push(SVector::<f64, 2>::new(-1.0, 0.0), 0.0).unwrap(); // x ≥ 0
    let sol = lp
        .solve(&SVector::<f64, 2>::new(-1.0, 0.5), &LpSettings::for_type())
        .unwrap();
    assert_eq!(sol.status, LpStatus::Unbounded);
    let empty: DenseLp<f64, 2, 8> = DenseLp::new();
    assert_eq!(
        empty
            .solve(&SVector::<f64, 2>::new(1.0, 0.0), &LpSettings::for_type())
            .unwrap()
            .status,
        LpStatus::Unbounded
    );
    assert_eq!(
        empty
            .solve(&SVector::<f64, 2>::zeros(), &LpSettings::for_type())
            .unwrap()
            .status,
        LpStatus::Optimal
    );
}

#[test]
fn iteration_limit_is_a_status() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    for j in 0..2 {
        lp.push_bounds(j, -1.0, 1.0).unwrap();
    }
    let settings = LpSettings {
        max_iterations: 1,
        ..LpSettings::for_type()
    };
    let sol = lp
        .solve(&SVector::<f64, 2>::new(1.0, 1.0), &settings)
        .unwrap();
    assert_eq!(sol.status, LpStatus::IterationLimit);
}

#[test]
fn non_finite_rows_and_objectives_are_errors() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    lp.push(SVector::<f64, 2>::new(f64::NAN, 0.0), 0.0).unwrap();
    assert!(lp
        .solve(&SVector::<f64, 2>::new(1.0, 0.0), &LpSettings::for_type())
        .is_err());
    let lp: DenseLp<f64, 2, 8> = DenseLp::new();
    assert!(lp
        .solve(
            &SVector::<f64, 2>::new(f64::INFINITY, 0.0),
            &LpSettings::for_type()
        )
        .is_err());
    let mut full: DenseLp<f64, 2, 1> = DenseLp::new();
    full.push(SVector::<f64, 2>::new(1.0, 0.0), 0.0).unwrap();
    assert!(
        full.push(SVector::<f64, 2>::new(1.0, 0.0), 0.0).is_err(),
        "capacity is enforced"
    );
}

fn nearly_parallel<T: firmware_core::Real>(
    base: [f64; 3],
    spread: f64,
    offsets: &[([f64; 3], f64)],
    c: [f64; 3],
) -> Result<(), TestCaseError> {
    let mut lp: DenseLp<T, N, CAP> = DenseLp::new();
    for j in 0..N {
        lp.push_bounds(j, T::lit(-3.0), T::lit(3.0)).unwrap();
    }
    for (dir, b) in offsets {
        let a = SVector::<T, N>::from_fn(|i, _| T::lit(base[i] + spread * dir[i]));
        lp.push(a, T::lit(*b)).unwrap();
        lp.push(-a, T::lit(*b)).unwrap();
    }
    let c = SVector::<T, N>::from_fn(|i, _| T::lit(c[i]));
    let sol = lp.solve(&c, &LpSettings::for_type()).unwrap();
    prop_assert!(
        matches!(sol.status, LpStatus::Optimal | LpStatus::Infeasible),
        "{:?} after {} iterations",
        sol.status,
        sol.iterations
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, rng_seed: proptest::test_runner::RngSeed::Fixed(0x9a7a), ..ProptestConfig::default() })]

    /// SMID-like windows: slabs from consecutive samples are nearly parallel. The solver
    /// must finish (Optimal or Infeasible), never cycle into its iteration limit, in f32 and f64.
    #[test]
    fn nearly_parallel_slabs_terminate(base in prop::array::uniform3(-1.0..1.0f64), spread in prop_oneof![Just(0.0), 1e-9..1e-6f64, 1e-6..1e-2f64], offsets in prop::collection::vec((prop::array::uniform3(-1.0..1.0f64), 0.0..0.5f64), 1..12), c in prop::array::uniform3(-1.0..1.0f64)) {
        nearly_parallel::<f64>(base, spread, &offsets, c)?;
        nearly_parallel::<f32>(base, spread, &offsets, c)?;
    }
}
