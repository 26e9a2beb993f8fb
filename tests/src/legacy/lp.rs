//! The dense LP that firmware-core shipped until the dual-simplex rework (a primal
//! active-set method in `aᵀx ≤ b` form), kept verbatim as a test oracle: the rework must
//! identify at least as tightly as this solver did (`tests/tests/smid_quality.rs`).
#![allow(missing_docs, clippy::all)]

use firmware_core::Real;
use heapless::Vec;
use nalgebra::SVector;

/// Outcome of a solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LpStatus {
    /// An optimal point was found (KKT within tolerance).
    Optimal,
    /// No point satisfies all rows (within the feasibility tolerance).
    Infeasible,
    /// The objective decreases without bound along a feasible ray.
    Unbounded,
    /// The iteration limit was hit first; the point returned is feasible but not optimal
    /// (or, in phase 1, not yet feasible).
    IterationLimit,
}

/// A malformed problem (as opposed to a solver outcome, which is an [`LpStatus`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LpError {
    /// The objective has a NaN/±∞ entry.
    NonFiniteObjective,
    /// Row `i` has a NaN/±∞ entry.
    NonFiniteRow(usize),
    /// Row `i` was announced by [`LpRows::count`] but not delivered by [`LpRows::row`].
    MissingRow(usize),
    /// The warm-start point or working set is malformed.
    BadStart,
}

/// The rows `(a_i, b_i)` of `a_iᵀx ≤ b_i`, read on demand.
pub trait LpRows<T: Real, const N: usize> {
    /// Number of rows.
    fn count(&self) -> usize;
    /// Row `i < count()`.
    fn row(&self, i: usize) -> Option<(SVector<T, N>, T)>;
}

/// Solver tolerances and limits (see the module docs for their meaning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LpSettings<T: Real> {
    /// Relative feasibility tolerance on unit-norm rows.
    pub feasibility_tol: T,
    /// Multiplier tolerance.
    pub optimality_tol: T,
    /// Smallest `a_iᵀd` (unit `a_i`, `d`) for a row to block a direction.
    pub pivot_tol: T,
    /// Relative size below which a projected gradient counts as zero.
    pub direction_tol: T,
    /// Iteration limit (each iteration is one ratio test or one multiplier check).
    pub max_iterations: usize,
}

impl<T: Real> LpSettings<T> {
    /// The documented defaults for the float type (`ε` its machine epsilon).
    pub fn for_type() -> Self {
        let eps = T::default_epsilon();
        Self {
            feasibility_tol: eps.pow_libm(T::lit(2.0 / 3.0)),
            optimality_tol: eps * T::lit(1.0e4),
            pivot_tol: eps.sqrt(),
            direction_tol: eps.sqrt(),
            max_iterations: 10_000,
        }
    }
}

impl<T: Real> Default for LpSettings<T> {
    fn default() -> Self {
        Self::for_type()
    }
}

/// A feasible point with its working set of active rows (a warm start for [`minimize`]).
#[derive(Clone, Debug, PartialEq)]
pub struct FeasiblePoint<T: Real, const N: usize> {
    /// The point.
    pub x: SVector<T, N>,
    /// Indices of linearly independent rows active at `x`.
    pub active: Vec<usize, N>,
}

/// The result of a solve.
#[derive(Clone, Debug, PartialEq)]
pub struct LpSolution<T: Real, const N: usize> {
    /// Outcome.
    pub status: LpStatus,
    /// Final point (feasible unless `status` is `Infeasible`, or `IterationLimit` in phase 1).
    pub x: SVector<T, N>,
    /// `cᵀx`.
    pub objective: T,
    /// Active rows at `x` (the working set).
    pub active: Vec<usize, N>,
    /// At `Optimal`: multipliers `μ_j ≥ 0` of the active rows **as given by the caller**
    /// (not normalised), with `c + Σ μ_j a_j ≈ 0`; empty otherwise.
    pub multipliers: Vec<T, N>,
    /// Iterations used (phase 1 and phase 2).
    pub iterations: usize,
    /// At `Infeasible`: the first row `i` found infeasible together with rows `0..i`, and
    /// its weight `w` in the Farkas combination `w a_i + Σ μ_j a_j ≈ 0`,
    /// `w b_i + Σ μ_j b_j < 0` (with `active`, `multipliers`): a certificate the caller can
    /// check rigorously with [`dual_bound`] and `c = 0`. `None` otherwise.
    pub infeasible_row: Option<(usize, T)>,
}

/// A dense problem with at most `M` rows stored inline (const-generic capacity).
#[derive(Clone, Debug, Default)]
pub struct DenseLp<T: Real, const N: usize, const M: usize> {
    rows: Vec<(SVector<T, N>, T), M>,
}

impl<T: Real, const N: usize, const M: usize> DenseLp<T, N, M> {
    /// An empty problem.
    pub fn new() -> Self {
        Self { rows: Vec::new() }
    }
    /// Adds `aᵀx ≤ b`; hands the row back when the capacity `M` is full.
    pub fn push(&mut self, a: SVector<T, N>, b: T) -> Result<(), (SVector<T, N>, T)> {
        self.rows.push((a, b))
    }
    /// Adds `lo ≤ x_j ≤ hi` as two rows; hands the bounds back when there is no room for both.
    pub fn push_bounds(&mut self, j: usize, lo: T, hi: T) -> Result<(), (T, T)> {
        if j >= N || self.rows.len() + 2 > M {
            return Err((lo, hi));
        }
        let e = SVector::<T, N>::from_fn(|i, _| if i == j { T::one() } else { T::zero() });
        self.push(-e, -lo).map_err(|_| (lo, hi))?;
        self.push(e, hi).map_err(|_| (lo, hi))
    }
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// `true` without rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    /// Solves `min cᵀx` over the stored rows from `x = 0`.
    pub fn solve(
        &self,
        c: &SVector<T, N>,
        settings: &LpSettings<T>,
    ) -> Result<LpSolution<T, N>, LpError> {
        solve(c, self, &SVector::zeros(), settings)
    }
}

impl<T: Real, const N: usize, const M: usize> LpRows<T, N> for DenseLp<T, N, M> {
    fn count(&self) -> usize {
        self.rows.len()
    }
    fn row(&self, i: usize) -> Option<(SVector<T, N>, T)> {
        self.rows.get(i).copied()
    }
}

/// Solves `min cᵀx` over `rows`: phase 1 from `x0`, then phase 2.
pub fn solve<T: Real, const N: usize>(
    c: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
    x0: &SVector<T, N>,
    settings: &LpSettings<T>,
) -> Result<LpSolution<T, N>, LpError> {
    let mut iterations = 0;
    match find_feasible(rows, x0, settings, &mut iterations)? {
        Ok(start) => {
            let mut sol = minimize(c, rows, &start, settings)?;
            sol.iterations += iterations;
            Ok(sol)
        }
        Err(mut sol) => {
            sol.objective = c.dot(&sol.x);
            Ok(sol)
        }
    }
}

/// Phase 1: a feasible point (with its active rows) or, as `Err`, an `Infeasible` or
/// `IterationLimit` solution. `iterations` accumulates the work done.
pub fn find_feasible<T: Real, const N: usize>(
    rows: &impl LpRows<T, N>,
    x0: &SVector<T, N>,
    settings: &LpSettings<T>,
    iterations: &mut usize,
) -> Result<Result<FeasiblePoint<T, N>, LpSolution<T, N>>, LpError> {
    if !x0.iter().all(|v| v.is_finite()) {
        return Err(LpError::BadStart);
    }
    let mut state = Active {
        x: *x0,
        w: Vec::new(),
    };
    let m = rows.count();
    for i in 0..m {
        let row = normalized(rows, i)?;
        let Some((a, b, norm)) = row else {
            // A zero row: `0 ≤ b` must hold.
            let (_, b) = rows.row(i).ok_or(LpError::MissingRow(i))?;
            if b < -settings.feasibility_tol {
                return Ok(Err(state.into_failure(
                    LpStatus::Infeasible,
                    *iterations,
                    Some((i, T::one())),
                    Vec::new(),
                )));
            }
            continue;
        };
        if violation(&a, b, &state.x, settings) <= T::zero() {
            continue;
        }
        match state.descend(rows, &a, i, Some((a, b)), settings, iterations)? {
            Descent::Reached => {
                if state.w.push(i).is_err() {
                    // Cannot happen (the projected gradient was non-zero, so |W| < N);
                    // dropping the hint keeps the point feasible and the solver correct.
                }
            }
            Descent::Optimal(mu) => {
                // The minimum of a_iᵀx over rows 0..i. On a degenerate vertex it can sit
                // exactly on b_i (within tolerance): then row i is satisfied and active.
                if violation(&a, b, &state.x, settings) > T::zero() {
                    // â_i + Σ μ_j a_j ≈ 0 with â_i = a_i/‖a_i‖: row i's weight is 1/‖a_i‖.
                    return Ok(Err(state.into_failure(
                        LpStatus::Infeasible,
                        *iterations,
                        Some((i, T::one() / norm)),
                        mu,
                    )));
                }
                // A full working set already spans Rᴺ; the row is then redundant in it.
                let _ = state.w.push(i);
            }
            Descent::Unbounded | Descent::IterationLimit => {
                return Ok(Err(state.into_failure(
                    LpStatus::IterationLimit,
                    *iterations,
                    None,
                    Vec::new(),
                )));
            }
        }
    }
    Ok(Ok(FeasiblePoint {
        x: state.x,
        active: state.w,
    }))
}

/// Phase 2: `min cᵀx` from a feasible point (e.g. from [`find_feasible`] or a previous solve).
pub fn minimize<T: Real, const N: usize>(
    c: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
    start: &FeasiblePoint<T, N>,
    settings: &LpSettings<T>,
) -> Result<LpSolution<T, N>, LpError> {
    if !c.iter().all(|v| v.is_finite()) {
        return Err(LpError::NonFiniteObjective);
    }
    let m = rows.count();
    if !start.x.iter().all(|v| v.is_finite()) || start.active.iter().any(|&j| j >= m) {
        return Err(LpError::BadStart);
    }
    let mut state = Active {
        x: start.x,
        w: start.active.clone(),
    };
    let mut iterations = 0;
    let outcome = state.descend(rows, c, m, None, settings, &mut iterations)?;
    let (status, multipliers) = match outcome {
        Descent::Optimal(mu) => (LpStatus::Optimal, mu),
        Descent::Unbounded => (LpStatus::Unbounded, Vec::new()),
        Descent::Reached | Descent::IterationLimit => (LpStatus::IterationLimit, Vec::new()),
    };
    Ok(LpSolution {
        status,
        objective: c.dot(&state.x),
        x: state.x,
        active: state.w,
        multipliers,
        iterations,
        infeasible_row: None,
    })
}

/// A rigorous lower bound of `cᵀx` over every `x` that satisfies the rows **and**
/// `|x| ≤ x_abs` (element-wise), from any weights `y_j ≥ 0` on rows `j` (weak duality):
/// with `r = c + Σ y_j a_j`, `cᵀx = rᵀx − Σ y_j a_jᵀx ≥ −Σ y_j b_j − Σ_l |r_l| x_abs_l`.
/// It holds whatever the accuracy of the weights (negative ones are clamped to 0). The
/// floating-point evaluation is made safe by subtracting
/// `2 γ_{k+N+2} (Σ y_j |b_j| + Σ_l (|r_l| + e_l) x_abs_l)`, with `e_l = γ_{k+1}(|c_l| + Σ y_j |a_jl|)`
/// bounding the rounding of `r_l` (Higham's `γ_n`). With `c = 0`, a bound `> 0` proves the
/// rows infeasible within the box (a Farkas certificate). `None` on a missing row or a
/// non-finite result.
pub fn dual_bound<T: Real, const N: usize>(
    rows: &impl LpRows<T, N>,
    c: &SVector<T, N>,
    weights: impl IntoIterator<Item = (usize, T)>,
    x_abs: &SVector<T, N>,
) -> Option<T> {
    let mut k = 0;
    let mut r = *c;
    let mut r_err = c.abs();
    let (mut yb, mut yb_abs) = (T::zero(), T::zero());
    for (j, y) in weights {
        let (a, b) = rows.row(j)?;
        let y = y.max(T::zero());
        r += a * y;
        r_err += a.abs() * y;
        yb += y * b;
        yb_abs += y * b.abs();
        k += 1;
    }
    let r_bar = r.abs() + r_err * T::gamma(k + 1);
    let residual = r_bar.dot(x_abs);
    let allowance = T::gamma(k + N + 2) * (yb_abs + residual) * T::lit(2.0);
    let bound = -yb - residual - allowance;
    bound.is_finite().then_some(bound)
}

/// Row `i`, checked finite.
fn finite_row<T: Real, const N: usize>(
    rows: &impl LpRows<T, N>,
    i: usize,
) -> Result<(SVector<T, N>, T), LpError> {
    let (a, b) = rows.row(i).ok_or(LpError::MissingRow(i))?;
    if !(a.iter().all(|v| v.is_finite()) && b.is_finite()) {
        return Err(LpError::NonFiniteRow(i));
    }
    Ok((a, b))
}

/// `(a/‖a‖, b/‖a‖, ‖a‖)`; `None` for a zero row.
fn unit<T: Real, const N: usize>(a: SVector<T, N>, b: T) -> Option<(SVector<T, N>, T, T)> {
    let norm = a.norm();
    // Rows shorter than this are treated as `0 ≤ b` (representable in f32 and f64).
    let tiny = T::lit(1.0e-30);
    if !norm.is_finite() || norm <= tiny {
        return None;
    }
    Some((a / norm, b / norm, norm))
}

/// Row `i` scaled to unit norm: `(a/‖a‖, b/‖a‖, ‖a‖)`; `None` for a zero row.
fn normalized<T: Real, const N: usize>(
    rows: &impl LpRows<T, N>,
    i: usize,
) -> Result<Option<(SVector<T, N>, T, T)>, LpError> {
    let (a, b) = finite_row(rows, i)?;
    Ok(unit(a, b))
}

/// Row `i` as [`normalized`] gives it, or `None` when it is zero or the direction `d` does
/// not move towards it (`aᵀd ≤ 0`, so it cannot block a step along `d`).
fn unit_if_ahead<T: Real, const N: usize>(
    rows: &impl LpRows<T, N>,
    i: usize,
    d: &SVector<T, N>,
) -> Result<Option<(SVector<T, N>, T)>, LpError> {
    let (a, b) = finite_row(rows, i)?;
    if a.dot(d) <= T::zero() {
        return Ok(None);
    }
    Ok(unit(a, b).map(|(a, b, _)| (a, b)))
}

/// Violation of a unit row beyond its tolerance (`≤ 0` means satisfied).
fn violation<T: Real, const N: usize>(
    a: &SVector<T, N>,
    b: T,
    x: &SVector<T, N>,
    s: &LpSettings<T>,
) -> T {
    a.dot(x) - b - s.feasibility_tol * (T::one() + b.abs() + x.amax())
}

enum Descent<T: Real, const N: usize> {
    /// Optimal over the rows considered, with multipliers of the working set (caller units).
    Optimal(Vec<T, N>),
    /// A feasible descent ray without a blocking row.
    Unbounded,
    /// Phase 1: the target row's hyperplane was reached.
    Reached,
    /// Out of iterations.
    IterationLimit,
}

/// Orthonormal basis `Q` of the working-set rows and `R` with `a_j = Σ_l R[l][j] q_l`.
struct Basis<T: Real, const N: usize> {
    q: Vec<SVector<T, N>, N>,
    r: [[T; N]; N],
}

struct Active<T: Real, const N: usize> {
    x: SVector<T, N>,
    w: Vec<usize, N>,
}

impl<T: Real, const N: usize> Active<T, N> {
    fn into_failure(
        self,
        status: LpStatus,
        iterations: usize,
        infeasible_row: Option<(usize, T)>,
        multipliers: Vec<T, N>,
    ) -> LpSolution<T, N> {
        LpSolution {
            status,
            objective: T::zero(),
            x: self.x,
            active: self.w,
            multipliers,
            iterations,
            infeasible_row,
        }
    }

    /// Modified Gram–Schmidt (twice) on the unit working-set rows. A row that is
    /// numerically dependent on earlier ones is dropped from the working set (it is
    /// active but redundant).
    fn basis(
        &mut self,
        rows: &impl LpRows<T, N>,
        s: &LpSettings<T>,
    ) -> Result<Basis<T, N>, LpError> {
        let mut basis = Basis {
            q: Vec::new(),
            r: [[T::zero(); N]; N],
        };
        let mut kept: Vec<usize, N> = Vec::new();
        let dependent = s.pivot_tol * T::lit(0.5);
        for &j in self.w.iter() {
            let Some((a, _, _)) = normalized(rows, j)? else {
                continue;
            };
            let mut v = a;
            let k = basis.q.len();
            let mut coeffs = [T::zero(); N];
            for _pass in 0..2 {
                for (q, c) in basis.q.iter().zip(coeffs.iter_mut()) {
                    let proj = q.dot(&v);
                    v -= q * proj;
                    *c += proj;
                }
            }
            let norm = v.norm();
            if norm <= dependent {
                continue;
            }
            if basis.q.push(v / norm).is_err() || kept.push(j).is_err() {
                continue;
            }
            // Column k of R (in the order rows were kept).
            for (l, c) in coeffs.iter().enumerate().take(k) {
                if let Some(cell) = basis.r.get_mut(l).and_then(|r| r.get_mut(k)) {
                    *cell = *c;
                }
            }
            if let Some(cell) = basis.r.get_mut(k).and_then(|r| r.get_mut(k)) {
                *cell = norm;
            }
        }
        self.w = kept;
        Ok(basis)
    }

    /// Minimises `gᵀx` over rows `0..limit` from the current feasible point. In phase 1,
    /// `target` is the unit row being enforced and the descent stops on its hyperplane.
    fn descend(
        &mut self,
        rows: &impl LpRows<T, N>,
        g: &SVector<T, N>,
        limit: usize,
        target: Option<(SVector<T, N>, T)>,
        s: &LpSettings<T>,
        iterations: &mut usize,
    ) -> Result<Descent<T, N>, LpError> {
        let g_norm = g.norm();
        loop {
            if *iterations >= s.max_iterations {
                return Ok(Descent::IterationLimit);
            }
            *iterations += 1;
            let basis = self.basis(rows, s)?;
            let mut p = *g;
            for q in basis.q.iter() {
                p -= q * q.dot(&p);
            }
            let p_norm = p.norm();
            if p_norm > s.direction_tol * g_norm {
                // Re-orthogonalise: a short p carries relative rounding error ε‖g‖/‖p‖, and a
                // direction not orthogonal to the working set would let a row that `basis`
                // prunes as dependent block it again (a cycle found in f32).
                let mut d = -p / p_norm;
                for q in basis.q.iter() {
                    d -= q * q.dot(&d);
                }
                let d_norm = d.norm();
                if !d_norm.is_finite() || d_norm <= T::zero() {
                    return Ok(Descent::IterationLimit);
                }
                let d = d / d_norm;
                let mut best: Option<(usize, T)> = None;
                for j in 0..limit {
                    if self.w.contains(&j) {
                        continue;
                    }
                    // Only rows the step moves towards (`aᵀd > 0`) can block it: the others
                    // are skipped before their normalisation (a square root and N + 1
                    // divisions), the inner loop of SMID on a target. For the rest the unit
                    // row is formed exactly as `normalized` forms it.
                    let Some((a, b)) = unit_if_ahead(rows, j, &d)? else {
                        continue;
                    };
                    let ad = a.dot(&d);
                    if ad <= s.pivot_tol {
                        continue;
                    }
                    let t = ((b - a.dot(&self.x)) / ad).max(T::zero());
                    let tie = s.feasibility_tol * (T::one() + b.abs()) / ad;
                    match best {
                        Some((_, bt)) if t >= bt - tie => {}
                        _ => best = Some((j, t)),
                    }
                }
                if let Some((a_t, b_t)) = target {
                    let ad = a_t.dot(&d);
                    if ad < T::zero() {
                        let t = ((a_t.dot(&self.x) - b_t) / -ad).max(T::zero());
                        let tie = s.feasibility_tol * (T::one() + b_t.abs()) / -ad;
                        if best.is_none_or(|(_, bt)| t <= bt + tie) {
                            self.x += d * t;
                            return Ok(Descent::Reached);
                        }
                    }
                }
                match best {
                    None => return Ok(Descent::Unbounded),
                    Some((j, t)) => {
                        self.x += d * t;
                        if self.w.push(j).is_err() {
                            return Ok(Descent::IterationLimit);
                        }
                    }
                }
            } else {
                // Multipliers: A_Wᵀ μ = −g with A_Wᵀ = Q R  ⇒  R μ = −Qᵀ g (back substitution).
                let k = basis.q.len();
                let mut mu = [T::zero(); N];
                for i in (0..k).rev() {
                    let rhs = -basis.q.get(i).map_or(T::zero(), |q| q.dot(g));
                    let row = basis.r.get(i).copied().unwrap_or([T::zero(); N]);
                    let tail = row
                        .iter()
                        .zip(mu.iter())
                        .skip(i + 1)
                        .take(k.saturating_sub(i + 1))
                        .fold(T::zero(), |acc, (r, m)| acc + *r * *m);
                    let diag = row.get(i).copied().unwrap_or_else(T::one);
                    if let Some(m) = mu.get_mut(i) {
                        *m = (rhs - tail) / diag;
                    }
                }
                // Bland: the leaving row is the smallest row index with a negative multiplier.
                let leaving = self
                    .w
                    .iter()
                    .zip(mu.iter())
                    .filter(|(_, m)| **m < -s.optimality_tol * g_norm.max(T::one()))
                    .map(|(j, _)| *j)
                    .min();
                match leaving {
                    Some(j) => self.w.retain(|&i| i != j),
                    None => {
                        let mut out = Vec::new();
                        for (&j, m) in self.w.iter().zip(mu.iter()) {
                            let scale = match normalized(rows, j)? {
                                Some((_, _, norm)) => norm,
                                None => T::one(),
                            };
                            // μ for the unit row is μ/‖a‖ for the caller's row.
                            if out.push(m.max(T::zero()) / scale).is_err() {
                                break;
                            }
                        }
                        return Ok(Descent::Optimal(out));
                    }
                }
            }
        }
    }
}
