//! The convex subproblem of one SCP iteration, assembled for Clarabel:
//! `min ½xᵀPx + qᵀx  s.t.  Ax + s = b, s ∈ K` with `K` = zero cone (equalities), then the
//! non-negative cone (`a·x ≤ b`), then second-order cones.
//!
//! [`Subproblem`] collects rows by kind as sparse triplets, then [`Subproblem::solve`] orders
//! them as Clarabel wants and returns the solution or a [`SolveFailure`].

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
    /// Any other non-solved status (iteration limit, numerical trouble, …).
    Solver(String),
    /// The data could not be assembled (a malformed row).
    Setup(String),
}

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
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(200)
            .tol_gap_abs(tolerance)
            .tol_gap_rel(tolerance)
            .tol_feas(tolerance)
            .build()
            .map_err(|e| SolveFailure::Setup(format!("{e:?}")))?;
        let mut solver = DefaultSolver::new(&p, &self.q, &a, &b, &cones, settings)
            .map_err(|e| SolveFailure::Setup(format!("{e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(Solution {
                x: solver.solution.x.clone(),
                objective: solver.solution.obj_val,
                iterations: solver.solution.iterations,
            }),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(SolveFailure::Infeasible)
            }
            other => Err(SolveFailure::Solver(format!("{other:?}"))),
        }
    }
}

/// A CSC matrix from triplets (duplicates summed).
fn csc(m: usize, n: usize, triplets: &[(usize, usize, f64)]) -> CscMatrix<f64> {
    let mut sorted: Vec<(usize, usize, f64)> = triplets.to_vec();
    sorted.sort_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(sorted.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(sorted.len());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in sorted {
        if last == Some((r, c)) {
            if let Some(x) = nzval.last_mut() {
                *x += v;
            }
            continue;
        }
        rowval.push(r);
        nzval.push(v);
        colptr[c + 1] += 1;
        last = Some((r, c));
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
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
}
