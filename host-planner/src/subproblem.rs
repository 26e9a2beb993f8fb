//! The convex subproblem of one SCP iteration, assembled for Clarabel:
//! `min ½xᵀPx + qᵀx  s.t.  Ax + s = b, s ∈ K` with `K` = zero cone (equalities), then the
//! non-negative cone (`a·x ≤ b`), then second-order cones.
//!
//! [`Subproblem`] collects rows by kind as sparse triplets, then [`Subproblem::solve`] orders
//! them as Clarabel wants and returns the solution or a [`SolveFailure`].
//!
//! Across SCP iterations the subproblems of one problem usually share their sparsity
//! pattern and cones; [`Subproblem::solve_reusing`] then updates the values of the solver
//! kept in a [`SolverCache`] (Clarabel's data updating) instead of building a new one,
//! which skips the KKT's symbolic factorisation and the allocations, and gives the same
//! bits as a fresh solver (the solvers run without equilibration, so nothing of the first
//! data is kept). The problems emit every coefficient, zeros included, so that the pattern
//! depends only on the problem's structure. Clarabel runs without iterative refinement and
//! without equilibration (see [`Subproblem::solve_reusing`]).

use crate::plan::SolveCounts;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// A sparse linear form `Σ c_j x_j`.
pub type Linear = Vec<(usize, f64)>;

/// Why a subproblem has no usable solution.
#[derive(Clone, Debug, PartialEq)]
pub enum SolveFailure {
    /// Clarabel proved the subproblem infeasible.
    Infeasible,
    /// Any other non-solved status, as Clarabel gave it (iteration limit, numerical
    /// trouble, …).
    Solver(SolverStatus),
    /// The data could not be assembled (a malformed row) or Clarabel refused them.
    Setup(String),
}

impl std::fmt::Display for SolveFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Infeasible => f.write_str("Clarabel proved a subproblem infeasible"),
            Self::Solver(status) => write!(f, "Clarabel stopped with status {status:?}"),
            Self::Setup(why) => write!(f, "a subproblem could not be set up: {why}"),
        }
    }
}

impl std::error::Error for SolveFailure {}

/// A subproblem under assembly.
#[derive(Clone, Debug, Default)]
pub struct Subproblem {
    n: usize,
    p_diag: Vec<(usize, f64)>,
    q: Vec<f64>,
    eq: Vec<(Linear, f64)>,
    ineq: Vec<(Linear, f64)>,
    soc: Vec<Vec<(Linear, f64)>>,
}

/// The solution of a subproblem.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    /// Primal solution.
    pub x: Vec<f64>,
    /// Objective value `½xᵀPx + qᵀx`.
    pub objective: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// The multipliers (`≥ 0`) of the `a·x ≤ b` rows, in the order they were added
    /// ([`Subproblem::inequalities`] numbers them): the first-order sensitivity of the
    /// optimal objective to each row's `b`, `−∂J*/∂b`.
    pub inequality_duals: Vec<f64>,
}

impl Subproblem {
    /// A subproblem in `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            q: vec![0.0; n],
            ..Self::default()
        }
    }
    /// Number of variables.
    pub fn variables(&self) -> usize {
        self.n
    }
    /// Adds `½ w x_j²` to the cost.
    pub fn add_square(&mut self, j: usize, w: f64) {
        self.p_diag.push((j, w));
    }
    /// Adds `c x_j` to the cost.
    pub fn add_linear(&mut self, j: usize, c: f64) {
        if let Some(q) = self.q.get_mut(j) {
            *q += c;
        }
    }
    /// `Σ c_j x_j = b`.
    pub fn equal(&mut self, form: Linear, b: f64) {
        self.eq.push((form, b));
    }
    /// The number of `a·x ≤ b` rows so far: the index the next one gets in
    /// [`Solution::inequality_duals`] (a bound with a finite upper side adds that row first).
    pub fn inequalities(&self) -> usize {
        self.ineq.len()
    }
    /// `Σ c_j x_j ≤ b`.
    pub fn at_most(&mut self, form: Linear, b: f64) {
        self.ineq.push((form, b));
    }
    /// `lo ≤ x_j ≤ hi` (either side may be infinite).
    pub fn bounds(&mut self, j: usize, lo: f64, hi: f64) {
        if hi.is_finite() {
            self.at_most(vec![(j, 1.0)], hi);
        }
        if lo.is_finite() {
            self.at_most(vec![(j, -1.0)], -lo);
        }
    }
    /// `‖(f_1(x) + c_1, …)‖ ≤ f_0(x) + c_0`, each entry an affine form `(Σ c_j x_j, c)`.
    pub fn second_order_cone(&mut self, entries: Vec<(Linear, f64)>) {
        self.soc.push(entries);
    }

    /// Solves with Clarabel at its default tolerances (`1e-8`).
    pub fn solve(&self) -> Result<Solution, SolveFailure> {
        self.solve_to(1e-8)
    }

    /// Solves with Clarabel to the given gap and feasibility tolerance.
    pub fn solve_to(&self, tolerance: f64) -> Result<Solution, SolveFailure> {
        self.solve_reusing(tolerance, &mut SolverCache::default())
    }

    /// The data in Clarabel's form: `(P, q, A, b, cones)`.
    #[allow(clippy::type_complexity)]
    fn assemble(
        &self,
    ) -> Result<
        (
            CscMatrix<f64>,
            CscMatrix<f64>,
            Vec<f64>,
            Vec<SupportedConeT<f64>>,
        ),
        SolveFailure,
    > {
        // Clarabel: A x + s = b, s ∈ K. Equalities: s = 0. Inequalities a·x ≤ b: s = b − a·x ≥ 0.
        // SOC (t, u) with t = f0 + c0: s = (f0 + c0, …) means A = −coefficients, b = constants.
        let mut triplets: Vec<(usize, usize, f64)> = Vec::new();
        let mut b = Vec::new();
        let mut row = 0;
        let mut push = |form: &Linear,
                        rhs: f64,
                        sign: f64,
                        triplets: &mut Vec<(usize, usize, f64)>,
                        b: &mut Vec<f64>| {
            for &(j, c) in form {
                triplets.push((row, j, sign * c));
            }
            b.push(rhs);
            row += 1;
        };
        for (form, rhs) in &self.eq {
            push(form, *rhs, 1.0, &mut triplets, &mut b);
        }
        for (form, rhs) in &self.ineq {
            push(form, *rhs, 1.0, &mut triplets, &mut b);
        }
        for cone in &self.soc {
            for (form, c) in cone {
                push(form, *c, -1.0, &mut triplets, &mut b);
            }
        }
        if let Some(&(r, j, v)) = triplets
            .iter()
            .find(|(_, j, v)| *j >= self.n || !v.is_finite())
        {
            return Err(SolveFailure::Setup(format!(
                "row {r}: variable {j} coefficient {v}"
            )));
        }
        if let Some(v) = b.iter().chain(self.q.iter()).find(|v| !v.is_finite()) {
            return Err(SolveFailure::Setup(format!("non-finite constant {v}")));
        }
        let a = csc(row, self.n, &triplets);
        let p = csc(
            self.n,
            self.n,
            &self
                .p_diag
                .iter()
                .map(|&(j, w)| (j, j, w))
                .collect::<Vec<_>>(),
        );
        let mut cones = Vec::new();
        if !self.eq.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        if !self.ineq.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.ineq.len()));
        }
        for cone in &self.soc {
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        Ok((p, a, b, cones))
    }

    /// Solves like [`Self::solve_to`], updating the solver in `cache` when this subproblem
    /// has the same pattern, cones and tolerance as the one it was built for (else it is
    /// rebuilt and kept).
    pub fn solve_reusing(
        &self,
        tolerance: f64,
        cache: &mut SolverCache,
    ) -> Result<Solution, SolveFailure> {
        let (p, a, b, cones) = self.assemble()?;
        let keys: Vec<(u8, usize)> = cones.iter().map(cone_key).collect();
        let reusable = cache.solver.as_ref().is_some_and(|(_, q)| {
            q.p.0 == p.colptr
                && q.p.1 == p.rowval
                && q.a.0 == a.colptr
                && q.a.1 == a.rowval
                && q.cones == keys
                && q.tolerance == tolerance.to_bits()
        });
        if cache.warm_start && reusable {
            if let Some(solution) = self.solve_warm(&p, &a, &b, &cones, tolerance, cache) {
                return Ok(solution);
            }
        }
        let solver = match (reusable, cache.solver.take()) {
            (true, Some((mut solver, pattern))) => match solver.update_data(&p, &self.q, &a, &b) {
                Ok(()) => {
                    cache.reused += 1;
                    cache.solver.insert((solver, pattern))
                }
                Err(e) => return Err(SolveFailure::Setup(format!("{e:?}"))),
            },
            _ => {
                let settings = DefaultSettingsBuilder::default()
                    .verbose(false)
                    .max_iter(200)
                    .tol_gap_abs(tolerance)
                    .tol_gap_rel(tolerance)
                    .tol_feas(tolerance)
                    // Data updates need the problem as given: no presolve, zeros kept.
                    .presolve_enable(false)
                    .input_sparse_dropzeros(false)
                    // No iterative refinement of the KKT solves: it cost a third of the
                    // solve time and changed neither the iteration counts nor the plans
                    // (every iterate is re-propagated and the plan certified anyway).
                    .iterative_refinement_enable(false)
                    // No equilibration: a kept solver would keep the scaling computed for
                    // its first data, which suits the later iterates worse than none (24 %
                    // more interior-point iterations for wing rock, 16 % for collision). The
                    // problems are stated in SI units, within a few decades of 1.
                    .equilibrate_enable(false)
                    .build()
                    .map_err(|e| SolveFailure::Setup(format!("{e:?}")))?;
                let solver = DefaultSolver::new(&p, &self.q, &a, &b, &cones, settings)
                    .map_err(|e| SolveFailure::Setup(format!("{e:?}")))?;
                cache.built += 1;
                // A new pattern: the warm start and the warm solver's KKT system are of the
                // old one.
                cache.last = None;
                cache.kkt = None;
                // The pattern is copied only when a solver is built.
                let pattern = Pattern {
                    p: (p.colptr, p.rowval),
                    a: (a.colptr, a.rowval),
                    cones: keys,
                    tolerance: tolerance.to_bits(),
                };
                cache.solver.insert((solver, pattern))
            }
        };
        let solver = &mut solver.0;
        solver.solve();
        cache.counts.clarabel += 1;
        cache.counts.interior_point_iterations += solver.solution.iterations as usize;
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let sol = &solver.solution;
                if cache.warm_start {
                    cache.last = Some((sol.x.clone(), sol.s.clone(), sol.z.clone()));
                }
                Ok(Solution {
                    x: sol.x.clone(),
                    objective: sol.obj_val,
                    iterations: sol.iterations,
                    inequality_duals: self.inequality_duals(&sol.z),
                })
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(SolveFailure::Infeasible)
            }
            other => Err(SolveFailure::Solver(other)),
        }
    }

    /// The multipliers of the `a·x ≤ b` rows in a dual vector of all rows.
    fn inequality_duals(&self, z: &[f64]) -> Vec<f64> {
        z.iter()
            .skip(self.eq.len())
            .take(self.ineq.len())
            .copied()
            .collect()
    }

    /// The warm-started solve ([`crate::ipm`]) from the last solution of the same pattern in
    /// `cache`, or `None` (no warm start kept, or it did not converge within
    /// [`WARM_ITERATIONS`]: the caller solves with Clarabel).
    fn solve_warm(
        &self,
        p: &CscMatrix<f64>,
        a: &CscMatrix<f64>,
        b: &[f64],
        cones: &[SupportedConeT<f64>],
        tolerance: f64,
        cache: &mut SolverCache,
    ) -> Option<Solution> {
        let (x, s, z) = cache.last.take()?;
        if cache.kkt.is_none() {
            cache.kkt = crate::ipm::Kkt::new(p, a, cones);
        }
        let kkt = cache.kkt.as_mut()?;
        let w = crate::ipm::solve_warm(
            kkt,
            (p, &self.q),
            (a, b),
            (&x, &s, &z),
            tolerance,
            WARM_ITERATIONS,
        );
        let w = match w {
            Ok(w) => w,
            Err(spent) => {
                cache.counts.warm_abandoned += 1;
                cache.counts.interior_point_iterations += spent as usize;
                return None;
            }
        };
        cache.counts.warm += 1;
        cache.counts.interior_point_iterations += w.iterations as usize;
        let solution = Solution {
            x: w.x.clone(),
            objective: w.objective,
            iterations: w.iterations,
            inequality_duals: self.inequality_duals(&w.z),
        };
        cache.last = Some((w.x, w.s, w.z));
        Some(solution)
    }
}

/// The iteration limit of a warm-started solve: beyond it the start was not close enough,
/// and Clarabel solves the subproblem from its own start.
const WARM_ITERATIONS: u32 = 30;

/// What must match for a kept solver to take new data.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Pattern {
    p: (Vec<usize>, Vec<usize>),
    a: (Vec<usize>, Vec<usize>),
    cones: Vec<(u8, usize)>,
    tolerance: u64,
}

fn cone_key(c: &SupportedConeT<f64>) -> (u8, usize) {
    match c {
        SupportedConeT::ZeroConeT(n) => (0, *n),
        SupportedConeT::NonnegativeConeT(n) => (1, *n),
        SupportedConeT::SecondOrderConeT(n) => (2, *n),
        // Not emitted by `Subproblem`; never matched, so never reused.
        _ => (3, usize::MAX),
    }
}

/// A Clarabel solver kept between the subproblems of one SCP run
/// ([`Subproblem::solve_reusing`]), with counts of how often it was built and reused; and,
/// with `warm_start`, the last solution of its pattern, from which the next subproblem of
/// that pattern is solved by the warm-started method of [`crate::ipm`] (Clarabel when that
/// does not converge).
#[derive(Default)]
pub struct SolverCache {
    solver: Option<(DefaultSolver<f64>, Pattern)>,
    /// Solvers built (a new pattern).
    pub built: usize,
    /// Solves that updated the kept solver's data.
    pub reused: usize,
    /// How the subproblems were solved.
    pub counts: SolveCounts,
    /// Warm-start a subproblem of the kept pattern from the last solution.
    pub warm_start: bool,
    last: Option<(Vec<f64>, Vec<f64>, Vec<f64>)>,
    kkt: Option<crate::ipm::Kkt>,
}

impl SolverCache {
    /// An empty cache; with `warm_start`, each subproblem after the first of a pattern is
    /// solved from the last one's solution ([`crate::scp::ScpSettings::warm_start`]).
    pub fn new(warm_start: bool) -> Self {
        Self {
            warm_start,
            ..Self::default()
        }
    }
}

impl std::fmt::Debug for SolverCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverCache")
            .field("built", &self.built)
            .field("reused", &self.reused)
            .field("counts", &self.counts)
            .finish()
    }
}

/// A CSC matrix from triplets (duplicates summed, in the order given): bucketed by column
/// (a counting sort), then each column's few entries sorted by row.
fn csc(m: usize, n: usize, triplets: &[(usize, usize, f64)]) -> CscMatrix<f64> {
    let mut start = vec![0usize; n + 1];
    for &(_, c, _) in triplets {
        start[c + 1] += 1;
    }
    for c in 0..n {
        start[c + 1] += start[c];
    }
    let mut next = start.clone();
    let mut bucketed = vec![(0usize, 0.0f64); triplets.len()];
    for &(r, c, v) in triplets {
        bucketed[next[c]] = (r, v);
        next[c] += 1;
    }
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(triplets.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(triplets.len());
    for c in 0..n {
        let column = &mut bucketed[start[c]..start[c + 1]];
        // Stable: duplicates are summed in the order they were given.
        column.sort_by_key(|&(r, _)| r);
        let first = rowval.len();
        for &(r, v) in column.iter() {
            if rowval.len() > first && rowval.last() == Some(&r) {
                if let Some(x) = nzval.last_mut() {
                    *x += v;
                }
                continue;
            }
            rowval.push(r);
            nzval.push(v);
        }
        colptr[c + 1] = rowval.len();
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_socp_with_known_optimum() {
        // min x0 + x1  s.t. ‖(x0, x1)‖ ≤ 1  ⇒  x = −(1, 1)/√2, value −√2.
        let mut sp = Subproblem::new(2);
        sp.add_linear(0, 1.0);
        sp.add_linear(1, 1.0);
        sp.second_order_cone(vec![
            (vec![], 1.0),
            (vec![(0, 1.0)], 0.0),
            (vec![(1, 1.0)], 0.0),
        ]);
        let s = sp.solve().unwrap();
        assert!((s.objective + 2f64.sqrt()).abs() < 1e-6, "{s:?}");
    }

    /// A kept solver takes new values when the pattern holds (and then solves the new
    /// problem, not the old one), and is rebuilt when the pattern or the cones change.
    #[test]
    fn a_kept_solver_is_updated_for_the_same_pattern_and_rebuilt_otherwise() {
        // min ½‖x‖² − c·x  s.t.  x0 + x1 ≤ u,  ‖x‖ ≤ 10:  x = c/2 projected.
        let problem = |c: [f64; 2], u: f64| {
            let mut sp = Subproblem::new(2);
            sp.add_square(0, 1.0);
            sp.add_square(1, 1.0);
            sp.add_linear(0, -c[0]);
            sp.add_linear(1, -c[1]);
            sp.at_most(vec![(0, 1.0), (1, 1.0)], u);
            sp.second_order_cone(vec![
                (vec![], 10.0),
                (vec![(0, 1.0)], 0.0),
                (vec![(1, 1.0)], 0.0),
            ]);
            sp
        };
        let mut cache = SolverCache::default();
        let a = problem([1.0, 2.0], 100.0)
            .solve_reusing(1e-9, &mut cache)
            .unwrap();
        assert!(
            (a.x[0] - 1.0).abs() < 1e-6 && (a.x[1] - 2.0).abs() < 1e-6,
            "{a:?}"
        );
        // New values, same pattern: updated, and the answer is the new problem's
        // (x0 + x1 = 1 binds with multiplier 1.5: x = (2.5, −1.5)).
        let b = problem([4.0, 0.0], 1.0)
            .solve_reusing(1e-9, &mut cache)
            .unwrap();
        assert_eq!((cache.built, cache.reused), (1, 1));
        assert!(
            (b.x[0] - 2.5).abs() < 1e-6 && (b.x[1] + 1.5).abs() < 1e-6,
            "{b:?}"
        );
        // A fresh solver gives the same bits: without equilibration the kept solver carries
        // nothing over from its first data.
        let fresh = problem([4.0, 0.0], 1.0).solve_to(1e-9).unwrap();
        assert_eq!(b.x, fresh.x);
        // A new row: rebuilt.
        let mut c = problem([4.0, 0.0], 1.0);
        c.at_most(vec![(0, 1.0)], 0.5);
        let c = c.solve_reusing(1e-9, &mut cache).unwrap();
        assert_eq!((cache.built, cache.reused), (2, 1));
        assert!((c.x[0] - 0.5).abs() < 1e-6, "{c:?}");
        // A different tolerance: rebuilt too.
        problem([4.0, 0.0], 1.0)
            .solve_reusing(1e-6, &mut cache)
            .unwrap();
        assert_eq!(cache.built, 3);
    }

    /// The CSC matrix holds every triplet, duplicates summed, with rows sorted in each column
    /// (compared entry by entry with a dense accumulation; columns left empty stay empty).
    #[test]
    fn csc_sums_duplicates_and_sorts_rows_within_columns() {
        let (m, n) = (7, 5);
        let triplets: Vec<(usize, usize, f64)> = (0..40)
            .map(|i: usize| ((i * 5 + 3) % m, (i * 3) % 4, i as f64 * 0.5 - 3.0))
            .collect();
        let a = csc(m, n, &triplets);
        let mut dense = vec![vec![None::<f64>; m]; n];
        for &(r, c, v) in &triplets {
            *dense[c][r].get_or_insert(0.0) += v;
        }
        assert_eq!(a.colptr.len(), n + 1);
        assert_eq!(a.colptr[n], a.rowval.len());
        for (c, column) in dense.iter().enumerate() {
            let rows = &a.rowval[a.colptr[c]..a.colptr[c + 1]];
            assert!(rows.windows(2).all(|w| w[0] < w[1]), "column {c}: {rows:?}");
            let expected: Vec<(usize, f64)> = column
                .iter()
                .enumerate()
                .filter_map(|(r, v)| v.map(|v| (r, v)))
                .collect();
            let got: Vec<(usize, f64)> = (a.colptr[c]..a.colptr[c + 1])
                .map(|i| (a.rowval[i], a.nzval[i]))
                .collect();
            assert_eq!(got, expected, "column {c}");
        }
        assert_eq!(a.colptr[4], a.colptr[5], "column 4 has no triplet");
    }

    /// The multipliers of the inequality rows are the sensitivities of the optimum to their
    /// right-hand sides: `min x0 + 2 x1` with `x0 ≥ 1`, `x1 ≥ 3`, `x0 + x1 ≤ 10` has
    /// multipliers `(1, 2, 0)`, in the order the rows were added.
    #[test]
    fn inequality_duals_are_the_sensitivities_of_the_optimum() {
        let mut sp = Subproblem::new(2);
        sp.add_linear(0, 1.0);
        sp.add_linear(1, 2.0);
        assert_eq!(sp.inequalities(), 0);
        sp.at_most(vec![(0, -1.0)], -1.0);
        sp.at_most(vec![(1, -1.0)], -3.0);
        assert_eq!(sp.inequalities(), 2);
        sp.at_most(vec![(0, 1.0), (1, 1.0)], 10.0);
        let s = sp.solve().unwrap();
        assert!((s.objective - 7.0).abs() < 1e-6, "{s:?}");
        let expected = [1.0, 2.0, 0.0];
        assert_eq!(s.inequality_duals.len(), 3);
        for (z, e) in s.inequality_duals.iter().zip(expected) {
            assert!((z - e).abs() < 1e-6, "{:?}", s.inequality_duals);
        }
    }

    #[test]
    fn solves_a_qp_with_equality_and_reports_infeasibility() {
        // min ½(x0² + x1²) s.t. x0 + x1 = 2 ⇒ x = (1, 1).
        let mut sp = Subproblem::new(2);
        sp.add_square(0, 1.0);
        sp.add_square(1, 1.0);
        sp.equal(vec![(0, 1.0), (1, 1.0)], 2.0);
        let s = sp.solve().unwrap();
        assert!((s.x[0] - 1.0).abs() < 1e-6 && (s.x[1] - 1.0).abs() < 1e-6);
        sp.bounds(0, f64::NEG_INFINITY, 0.0);
        sp.bounds(1, f64::NEG_INFINITY, 0.0);
        assert_eq!(sp.solve(), Err(SolveFailure::Infeasible));
    }

    /// A chain of nearby problems of one pattern, as an SCP makes them (a moving target and
    /// moving bounds; an equality, inequalities, bounds and a second-order cone that binds,
    /// fixed seed): each after the first is solved warm from the last one's solution. At a
    /// tight tolerance each warm answer is the reference's (Clarabel from its own start) —
    /// objective, point and inequality multipliers — and the chain takes fewer
    /// interior-point iterations; at the planner's 1e-3 the warm objective is within the
    /// tolerance of the reference's and the point meets every row to it. A new row (a new
    /// pattern, from step 8 on) goes back to Clarabel, and the next solve is warm again.
    #[test]
    fn warm_solves_of_a_chain_of_nearby_problems_match_the_reference() {
        use rand::{Rng, SeedableRng};
        let n = 6;
        let problem = |target: &[f64], shift: f64| {
            let mut sp = Subproblem::new(n);
            for (j, &t) in target.iter().enumerate() {
                sp.add_square(j, 1.0 + j as f64 * 0.1);
                sp.add_linear(j, -(1.0 + j as f64 * 0.1) * t);
            }
            sp.equal(vec![(0, 1.0), (1, -1.0), (5, 0.5)], 0.2 + shift);
            sp.at_most(vec![(0, 1.0), (1, 1.0), (2, 1.0)], 1.5 - shift);
            sp.at_most(vec![(3, -1.0), (4, 2.0)], 0.8);
            sp.bounds(2, -0.5, 0.5 + shift);
            sp.bounds(4, -1.0, 1.0);
            // ‖(x3, x4 + 0.1)‖ ≤ 0.6 + x5 / 4: binds (the targets of x3, x4 lie outside it).
            sp.second_order_cone(vec![
                (vec![(5, 0.25)], 0.6),
                (vec![(3, 1.0)], 0.0),
                (vec![(4, 1.0)], 0.1),
            ]);
            sp
        };
        for tolerance in [1e-8, 1e-3] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(27);
            let mut cache = SolverCache::new(true);
            let mut target: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
            target[3] = 1.5;
            target[4] = -1.2;
            let (mut warm_iterations, mut cold_iterations) = (0, 0);
            for step in 0..12 {
                let shift = 0.02 * step as f64;
                let mut sp = problem(&target, shift);
                if step >= 8 {
                    sp.at_most(vec![(0, 1.0)], 5.0);
                }
                let warm = sp.solve_reusing(tolerance, &mut cache).unwrap();
                let cold = sp.solve_to(tolerance).unwrap();
                let scale = cold.objective.abs().max(1.0);
                let close = if tolerance < 1e-6 {
                    1e-6
                } else {
                    2.0 * tolerance
                };
                assert!(
                    (warm.objective - cold.objective).abs() <= close * scale,
                    "tolerance {tolerance}, step {step}: {} vs {}",
                    warm.objective,
                    cold.objective
                );
                // The cone binds at the warm point.
                let (x3, x4, x5) = (warm.x[3], warm.x[4] + 0.1, warm.x[5]);
                assert!(
                    ((x3 * x3 + x4 * x4).sqrt() - (0.6 + x5 / 4.0)).abs() < 1e-2,
                    "{warm:?}"
                );
                // Every row met to the tolerance (the equality, the inequalities, the cone).
                let x = &warm.x;
                let slack = 2.0 * tolerance * 10.0;
                assert!(
                    (x[0] - x[1] + 0.5 * x[5] - 0.2 - shift).abs() <= slack,
                    "{x:?}"
                );
                assert!(x[0] + x[1] + x[2] <= 1.5 - shift + slack, "{x:?}");
                assert!(-x[3] + 2.0 * x[4] <= 0.8 + slack, "{x:?}");
                assert!(
                    (-0.5 - slack..=0.5 + shift + slack).contains(&x[2]),
                    "{x:?}"
                );
                assert!(
                    (x3 * x3 + x4 * x4).sqrt() <= 0.6 + x5 / 4.0 + slack,
                    "{x:?}"
                );
                if tolerance < 1e-6 {
                    for (a, b) in warm
                        .x
                        .iter()
                        .zip(&cold.x)
                        .chain(warm.inequality_duals.iter().zip(&cold.inequality_duals))
                    {
                        assert!((a - b).abs() <= 1e-4, "step {step}: {warm:?} vs {cold:?}");
                    }
                }
                if step > 0 && step != 8 {
                    warm_iterations += warm.iterations;
                    cold_iterations += cold.iterations;
                }
                for t in &mut target {
                    *t += rng.random_range(-0.05..0.05);
                }
            }
            // Steps 0 and 8 (a new pattern) by Clarabel, the other ten warm.
            assert_eq!(cache.built, 2);
            assert_eq!(
                (
                    cache.counts.warm,
                    cache.counts.clarabel,
                    cache.counts.warm_abandoned
                ),
                (10, 2, 0),
                "tolerance {tolerance}"
            );
            assert!(
                warm_iterations < cold_iterations,
                "tolerance {tolerance}: {warm_iterations} warm against {cold_iterations} cold iterations"
            );
        }
    }
}
