//! The dense LP (bounded dual simplex) against brute-force vertex enumeration, its statuses,
//! its invariance to the size of the objective, warm starts, and the certificate.

use firmware_core::lp::{
    certified_bound, solve, Active, DenseLp, DualTerm, LpRows, LpSettings, LpStatus, Row,
};
use firmware_core::Real;
use nalgebra::{DMatrix, DVector, SVector};
use proptest::prelude::*;

const N: usize = 3;
const CAP: usize = 32;
const BOX: f64 = 3.0;

/// Every constraint of a problem as `(normal, value)` meaning `normalᵀx = value` on it, and
/// the feasibility test of a point.
fn constraints<const D: usize>(rows: &[Row<f64, D>]) -> Vec<(SVector<f64, D>, f64)> {
    let mut out = Vec::new();
    for l in 0..D {
        let e = SVector::<f64, D>::from_fn(|i, _| if i == l { 1.0 } else { 0.0 });
        out.push((e, -BOX));
        out.push((e, BOX));
    }
    for r in rows {
        out.push((r.normal, r.lower));
        out.push((r.normal, r.upper));
    }
    out
}

fn feasible<const D: usize>(rows: &[Row<f64, D>], x: &SVector<f64, D>, tol: f64) -> bool {
    x.iter().all(|v| v.abs() <= BOX + tol)
        && rows.iter().all(|r| {
            let v = r.normal.dot(x);
            v >= r.lower - tol && v <= r.upper + tol
        })
}

/// Minimum of cᵀx over all feasible vertices (every D-subset of constraints whose system is
/// regular). `None` when no vertex is feasible (the box is bounded, so then none is).
fn brute_force<const D: usize>(rows: &[Row<f64, D>], c: &SVector<f64, D>) -> Option<f64> {
    let all = constraints(rows);
    let mut best: Option<f64> = None;
    let mut idx = [0usize; D];
    fn rec<const D: usize>(
        all: &[(SVector<f64, D>, f64)],
        rows: &[Row<f64, D>],
        c: &SVector<f64, D>,
        idx: &mut [usize; D],
        depth: usize,
        from: usize,
        best: &mut Option<f64>,
    ) {
        if depth == D {
            let a = DMatrix::<f64>::from_fn(D, D, |r, k| all[idx[r]].0[k]);
            if a.determinant().abs() < 1e-9 {
                return;
            }
            let b = DVector::<f64>::from_fn(D, |r, _| all[idx[r]].1);
            let Some(x) = a.lu().solve(&b) else { return };
            let x = SVector::<f64, D>::from_column_slice(x.as_slice());
            if feasible(rows, &x, 1e-9 * (1.0 + x.norm())) {
                let v = c.dot(&x);
                *best = Some(best.map_or(v, |b: f64| b.min(v)));
            }
            return;
        }
        for i in from..all.len() {
            idx[depth] = i;
            rec(all, rows, c, idx, depth + 1, i + 1, best);
        }
    }
    rec(&all, rows, c, &mut idx, 0, 0, &mut best);
    best
}

/// A random two-sided unit row.
fn row<const D: usize>() -> impl Strategy<Value = Row<f64, D>> {
    (
        prop::collection::vec(-1.0..1.0f64, D),
        -1.5..1.5f64,
        0.0..1.0f64,
    )
        .prop_filter_map("zero normal", |(a, mid, half)| {
            let n = SVector::<f64, D>::from_column_slice(&a);
            let norm = n.norm();
            (norm > 1e-3).then(|| Row {
                normal: n / norm,
                lower: mid - half,
                upper: mid + half,
            })
        })
}

fn problem<const D: usize>(rows: &[Row<f64, D>]) -> DenseLp<f64, D, CAP> {
    let mut lp = DenseLp::new();
    for r in rows {
        lp.push(*r).unwrap();
    }
    lp
}

fn cube<const D: usize>() -> (SVector<f64, D>, SVector<f64, D>) {
    (SVector::repeat(-BOX), SVector::repeat(BOX))
}

/// A basis position's row side as a certificate term (`None` for a box bound).
fn term<const D: usize, const C: usize>(
    lp: &DenseLp<f64, D, C>,
    a: &Active,
    y: f64,
) -> Option<DualTerm<f64, D>> {
    let r = lp.row(a.row()?)?;
    Some(DualTerm::of_row(&r, matches!(a, Active::RowLower(_)), y))
}

/// The certificate of a solution's multipliers (rows only; the box is the residual's).
fn certificate<const D: usize>(
    lp: &DenseLp<f64, D, CAP>,
    c: &SVector<f64, D>,
    basis: &[Active; D],
    multipliers: &SVector<f64, D>,
) -> f64 {
    let (lo, hi) = cube::<D>();
    let terms = basis
        .iter()
        .zip(multipliers.iter())
        .filter_map(|(a, y)| term(lp, a, *y));
    certified_bound(c, &lo, &hi, terms).unwrap()
}

proptest! {
    #![proptest_config(dtmpc_tests::fixed_config(400, 0x1b2c3d))]

    /// Same optimum as vertex enumeration (relative 1e-9), the same verdict on feasibility,
    /// and a certificate within 1e-9 of the optimum that never exceeds it.
    #[test]
    fn optimum_matches_brute_force_vertex_enumeration(rows in prop::collection::vec(row::<N>(), 0..8), c in prop::array::uniform3(-1.0..1.0f64)) {
        let c = SVector::from(c);
        let lp = problem(&rows);
        let (lo, hi) = cube::<N>();
        let sol = lp.solve(&c, &lo, &hi, &LpSettings::for_type()).unwrap();
        match brute_force(&rows, &c) {
            Some(best) => {
                prop_assert_eq!(sol.status, LpStatus::Optimal);
                prop_assert!((sol.objective - best).abs() <= 1e-9 * (1.0 + best.abs()), "lp {} brute {}", sol.objective, best);
                prop_assert!(feasible(&rows, &sol.x, 1e-9));
                let cert = certificate(&lp, &c, &sol.basis, &sol.multipliers);
                prop_assert!(cert <= best && best - cert <= 1e-9 * (1.0 + best.abs()), "certificate {} optimum {}", cert, best);
            }
            None => {
                prop_assert_eq!(sol.status, LpStatus::Infeasible);
                // The Farkas ray proves it (every feasible x lies in the box).
                let (q, wq, w) = sol.ray.unwrap();
                let mut basis = sol.basis.to_vec();
                basis.push(q);
                let mut weights: Vec<f64> = w.iter().copied().collect();
                weights.push(wq);
                let terms = basis.iter().zip(&weights).filter_map(|(a, y)| term(&lp, a, *y));
                let proof = certified_bound(&SVector::zeros(), &lo, &hi, terms).unwrap();
                prop_assert!(proof > 0.0, "unproven infeasibility: {}", proof);
            }
        }
    }

    /// Degenerate problems — many rows through the same vertex, duplicated rows — terminate
    /// with the right optimum.
    #[test]
    fn degenerate_problems_terminate(normals in prop::collection::vec(prop::array::uniform3(-1.0..1.0f64), 3..10), vertex in prop::array::uniform3(-1.0..1.0f64), c in prop::array::uniform3(-1.0..1.0f64)) {
        let v = SVector::from(vertex);
        let mut rows: Vec<Row<f64, N>> = normals.iter().filter_map(|a| {
            let a = SVector::from(*a);
            let n = a.norm();
            (n > 1e-3).then(|| { let a = a / n; Row { normal: a, lower: f64::NEG_INFINITY, upper: a.dot(&v) } })
        }).collect();
        rows.extend(rows.clone());
        let lp = problem(&rows);
        let (lo, hi) = cube::<N>();
        let c = SVector::from(c);
        let sol = lp.solve(&c, &lo, &hi, &LpSettings::for_type()).unwrap();
        prop_assert_eq!(sol.status, LpStatus::Optimal);
        let best = brute_force(&rows, &c).unwrap();
        prop_assert!((sol.objective - best).abs() <= 1e-9 * (1.0 + best.abs()));
    }

    /// The optimality test is relative: an objective scaled by 1e-3 or 1e-6 gives the same
    /// point, in f64 and f32, four variables and five rows (the case where the old solver's
    /// absolute multiplier test stopped at a non-optimal vertex).
    #[test]
    fn small_objectives_reach_the_same_optimum(rows in prop::collection::vec(row::<4>(), 5), c in prop::array::uniform4(-1.0..1.0f64)) {
        let c = SVector::from(c);
        let (lo, hi) = cube::<4>();
        let lp = problem(&rows);
        let Some(best) = brute_force(&rows, &c) else { return Ok(()) };
        for scale in [1.0, 1e-3, 1e-6] {
            let sol = lp.solve(&(c * scale), &lo, &hi, &LpSettings::for_type()).unwrap();
            prop_assert_eq!(sol.status, LpStatus::Optimal);
            prop_assert!((sol.objective / scale - best).abs() <= 1e-9 * (1.0 + best.abs()), "scale {}: {} vs {}", scale, sol.objective / scale, best);
            let r32: Vec<Row<f32, 4>> = rows.iter().map(|r| Row { normal: r.normal.map(|v| v as f32), lower: r.lower as f32, upper: r.upper as f32 }).collect();
            let mut lp32: DenseLp<f32, 4, CAP> = DenseLp::new();
            for r in &r32 { lp32.push(*r).unwrap(); }
            let c32 = c.map(|v| (v * scale) as f32);
            let s32 = lp32.solve(&c32, &lo.map(|v| v as f32), &hi.map(|v| v as f32), &LpSettings::for_type()).unwrap();
            prop_assert_eq!(s32.status, LpStatus::Optimal);
            let got = f64::from(s32.objective) / scale;
            prop_assert!((got - best).abs() <= 1e-4 * (1.0 + best.abs()), "f32, scale {}: {} vs {}", scale, got, best);
        }
    }

    /// Any multipliers give a valid bound (weak duality with the rigorous allowance): random
    /// weights on random rows never certify more than the true minimum.
    #[test]
    fn any_multipliers_certify_a_valid_bound(rows in prop::collection::vec(row::<N>(), 1..8), weights in prop::collection::vec(-2.0..2.0f64, 8), c in prop::array::uniform3(-1.0..1.0f64)) {
        let c = SVector::from(c);
        let (lo, hi) = cube::<N>();
        let Some(best) = brute_force(&rows, &c) else { return Ok(()) };
        let terms = rows.iter().zip(&weights).map(|(r, y)| {
            let lower = *y >= 0.0;
            DualTerm::of_row(r, lower, *y)
        });
        let b = certified_bound(&c, &lo, &hi, terms).unwrap();
        prop_assert!(b <= best, "certified {} above the minimum {}", b, best);
    }

    /// A warm start from the basis of a smaller problem (rows only added, as SMID's window
    /// grows) reaches the same optimum, and the budget-stopped solve resumes to it.
    #[test]
    fn warm_starts_and_resumed_solves_reach_the_optimum(rows in prop::collection::vec(row::<N>(), 2..10), c in prop::array::uniform3(-1.0..1.0f64)) {
        let c = SVector::from(c);
        let (lo, hi) = cube::<N>();
        let full = problem(&rows);
        let Some(best) = brute_force(&rows, &c) else { return Ok(()) };
        let half = problem(&rows[..rows.len() / 2]);
        let first = half.solve(&c, &lo, &hi, &LpSettings::for_type()).unwrap();
        let warm = solve(&c, &lo, &hi, &full, Some(&first.basis), &LpSettings::for_type()).unwrap();
        prop_assert_eq!(warm.status, LpStatus::Optimal);
        prop_assert!((warm.objective - best).abs() <= 1e-9 * (1.0 + best.abs()));
        let one = LpSettings { max_iterations: 1, ..LpSettings::for_type() };
        let mut sol = full.solve(&c, &lo, &hi, &one).unwrap();
        let mut rounds = 0;
        while sol.status == LpStatus::IterationLimit {
            // A stopped solve's bound is valid: never above the optimum.
            prop_assert!(certificate(&full, &c, &sol.basis, &sol.multipliers) <= best);
            sol = solve(&c, &lo, &hi, &full, Some(&sol.basis), &one).unwrap();
            rounds += 1;
            prop_assert!(rounds < 100);
        }
        prop_assert_eq!(sol.status, LpStatus::Optimal);
        prop_assert!((sol.objective - best).abs() <= 1e-9 * (1.0 + best.abs()));
    }
}

#[test]
fn infeasible_problem_is_reported() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    let e = SVector::<f64, 2>::new(1.0, 0.0);
    lp.push(Row {
        normal: e,
        lower: f64::NEG_INFINITY,
        upper: -1.0,
    })
    .unwrap(); // x ≤ −1
    lp.push(Row {
        normal: e,
        lower: 1.0,
        upper: f64::INFINITY,
    })
    .unwrap(); // x ≥ 1
    let (lo, hi) = (SVector::repeat(-10.0), SVector::repeat(10.0));
    let sol = lp
        .solve(
            &SVector::<f64, 2>::new(0.0, 1.0),
            &lo,
            &hi,
            &LpSettings::for_type(),
        )
        .unwrap();
    assert_eq!(sol.status, LpStatus::Infeasible);
    let (q, wq, w) = sol.ray.unwrap();
    let terms = sol
        .basis
        .iter()
        .chain([&q])
        .zip(w.iter().chain([&wq]))
        .filter_map(|(a, y)| term(&lp, a, *y));
    let proof = certified_bound(&SVector::zeros(), &lo, &hi, terms).unwrap();
    assert!(
        proof > 0.0,
        "Farkas certificate does not prove infeasibility: {proof}"
    );
}

#[test]
fn iteration_limit_is_a_status() {
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    let s = 0.5f64.sqrt();
    lp.push(Row {
        normal: SVector::<f64, 2>::new(s, s),
        lower: 0.5,
        upper: 1.0,
    })
    .unwrap();
    lp.push(Row {
        normal: SVector::<f64, 2>::new(s, -s),
        lower: -0.2,
        upper: 0.2,
    })
    .unwrap();
    let settings = LpSettings {
        max_iterations: 0,
        ..LpSettings::for_type()
    };
    let (lo, hi) = (SVector::repeat(-1.0), SVector::repeat(1.0));
    let sol = lp
        .solve(&SVector::<f64, 2>::new(1.0, 1.0), &lo, &hi, &settings)
        .unwrap();
    assert_eq!(sol.status, LpStatus::IterationLimit);
    assert_eq!(sol.iterations, 0);
}

#[test]
fn non_finite_rows_boxes_and_objectives_are_errors() {
    let (lo, hi) = (
        SVector::<f64, 2>::repeat(-1.0),
        SVector::<f64, 2>::repeat(1.0),
    );
    let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
    let e = SVector::<f64, 2>::new(1.0, 0.0);
    let nan = SVector::<f64, 2>::new(f64::NAN, 0.0);
    assert!(lp
        .push(Row {
            normal: nan,
            lower: 0.0,
            upper: 1.0
        })
        .is_err());
    assert!(lp
        .push(Row {
            normal: e,
            lower: f64::NAN,
            upper: 1.0
        })
        .is_err());
    assert!(lp
        .push(Row {
            normal: e,
            lower: 1.0,
            upper: 0.0
        })
        .is_err());
    assert!(lp.is_empty(), "malformed rows are handed back");
    let lp: DenseLp<f64, 2, 8> = DenseLp::new();
    assert!(lp
        .solve(
            &SVector::<f64, 2>::new(f64::INFINITY, 0.0),
            &lo,
            &hi,
            &LpSettings::for_type()
        )
        .is_err());
    assert!(
        lp.solve(
            &SVector::<f64, 2>::new(1.0, 0.0),
            &hi,
            &lo,
            &LpSettings::for_type()
        )
        .is_err(),
        "an inverted box"
    );
    assert!(lp
        .solve(
            &SVector::<f64, 2>::new(1.0, 0.0),
            &lo,
            &SVector::repeat(f64::INFINITY),
            &LpSettings::for_type()
        )
        .is_err());
    let mut full: DenseLp<f64, 2, 1> = DenseLp::new();
    let r = Row {
        normal: SVector::<f64, 2>::new(1.0, 0.0),
        lower: 0.0,
        upper: 1.0,
    };
    full.push(r).unwrap();
    assert!(full.push(r).is_err(), "capacity is enforced");
}

fn nearly_parallel<T: Real>(
    base: [f64; 3],
    spread: f64,
    offsets: &[([f64; 3], f64)],
    c: [f64; 3],
) -> Result<(), TestCaseError> {
    let mut lp: DenseLp<T, N, CAP> = DenseLp::new();
    for (dir, b) in offsets {
        let a = SVector::<f64, N>::from_fn(|i, _| base[i] + spread * dir[i]);
        let n = a.norm();
        if n < 1e-3 {
            continue;
        }
        lp.push(Row {
            normal: (a / n).map(T::lit),
            lower: T::lit(-*b),
            upper: T::lit(*b),
        })
        .unwrap();
    }
    let c = SVector::<T, N>::from_fn(|i, _| T::lit(c[i]));
    let (lo, hi) = (SVector::repeat(T::lit(-BOX)), SVector::repeat(T::lit(BOX)));
    let sol = lp.solve(&c, &lo, &hi, &LpSettings::for_type()).unwrap();
    prop_assert!(
        matches!(sol.status, LpStatus::Optimal | LpStatus::Infeasible),
        "{:?} after {} iterations",
        sol.status,
        sol.iterations
    );
    Ok(())
}

proptest! {
    #![proptest_config(dtmpc_tests::fixed_config(300, 0x9a7a))]

    /// SMID-like windows: slabs from consecutive samples are nearly parallel. The solver
    /// must finish (Optimal or Infeasible), never cycle into its pivot budget, in f32 and f64.
    #[test]
    fn nearly_parallel_slabs_terminate(base in prop::array::uniform3(-1.0..1.0f64), spread in prop_oneof![Just(0.0), 1e-9..1e-6f64, 1e-6..1e-2f64], offsets in prop::collection::vec((prop::array::uniform3(-1.0..1.0f64), 0.0..0.5f64), 1..12), c in prop::array::uniform3(-1.0..1.0f64)) {
        nearly_parallel::<f64>(base, spread, &offsets, c)?;
        nearly_parallel::<f32>(base, spread, &offsets, c)?;
    }
}
