//! A small dense linear program over a box, without heap (SPEC §6):
//!
//! ```text
//! min cᵀx   s.t.   lo_l ≤ x_l ≤ hi_l      (l < N, a finite box)
//!                  l_i ≤ g_iᵀx ≤ u_i      (i < m, two-sided rows read on demand)
//! ```
//!
//! SMID (SPEC §6) solves `2p` of these per update: `N = p ≤` a handful of variables, one
//! two-sided row per slab. Rows are read through [`LpRows`] (the SMID window caches them), and
//! the solver's whole state is a **basis** of `N` active constraints and its `N × N` inverse.
//!
//! **Algorithm — the bounded dual simplex in active-set form.** A basis is `N` constraints
//! held at equality (a variable at one of its bounds, or a row at one of its sides) with
//! independent normals `n_k`; its point `x` solves them, and its multipliers `λ` solve
//! `c = Σ λ_k n_k`. The basis is *dual feasible* when `λ_k ≥ 0` for every lower side and
//! `λ_k ≤ 0` for every upper side; then `cᵀx = Σ λ_k rhs_k` is a lower bound of the optimum
//! (weak duality), and it never decreases from one iteration to the next.
//! - **Start.** Because the box is finite, a dual feasible basis exists for every `c`: every
//!   variable at its lower bound when `c_l > 0`, at its upper bound when `c_l < 0` (either when
//!   `c_l = 0`), so `λ = c`. No phase 1 is needed. A caller may instead pass the basis of an
//!   earlier solve ([`solve`]'s `start`): it is used when it is still dual feasible (SMID keeps
//!   each bound's last basis: the rows of a new sample only add constraints).
//! - **Iteration.** The most violated constraint `q` (largest violation of a side; in Bland
//!   mode the first violated one) enters. With `n_q = Σ α_k n_k` the multipliers move as
//!   `λ_k(t) = λ_k − σ t α_k` (`σ = ±1` the side of `q`, `λ_q = σ t`); the ratio test stops at
//!   the first basic multiplier to reach zero, which leaves. No basic multiplier limiting `t`
//!   is a Farkas ray: the problem is infeasible ([`LpSolution::ray`]).
//! - **Optimality** is primal feasibility: no constraint violated by more than
//!   `feasibility_tol · (1 + |side| + Σ_l |g_l x_l|)` (the size of the evaluation's rounding;
//!   rows should be scaled to unit norm, SMID's are), then at most `N` *polishing* pivots on
//!   violations above `64 ε` of that scale (each only raises the dual bound; one that finds no
//!   leaving position ends the solve there). Nothing in the test depends on the size of `c`:
//!   the ratio test is homogeneous in `λ`, so scaling `c` by any positive factor gives the same
//!   iterates (the old solver's absolute multiplier test did not; a test pins it).
//! - **Termination.** A pivot with `t = 0` (dual degenerate, common at the start where most
//!   `λ_k = 0`) does not raise the bound; after `N + 1` of them in a row the solver switches
//!   to **Bland's rule** (first violated constraint enters, ties in the ratio test leave by
//!   smallest index) until a pivot raises the bound, which excludes cycling. A pivot budget
//!   ([`LpSettings::max_iterations`]) ends a solve early with [`LpStatus::IterationLimit`]: the
//!   basis is still dual feasible, so its bound is valid, only looser, and the solve can be
//!   resumed from it.
//! - **Numerics.** The basis inverse is recomputed from the basis normals at every iteration
//!   (Gauss–Jordan with partial pivoting, `O(N³)` for `N ≤ 4`), so errors do not accumulate; a
//!   pivot element below `pivot_tol · max(1, |α|∞)` is never taken, which keeps the basis regular.
//!   The ratio test is Harris's (a stable pivot among the near-ties), and a basic multiplier
//!   that rounding gave the wrong sign is zeroed by shifting the objective (cost shifting), so
//!   every basis is dual feasible for the shifted objective and no pivot amplifies the error.
//!
//! Callers that need a *sound* bound (SMID) must not trust `cᵀx` in floating point: they
//! take the multipliers ([`LpSolution::multipliers`]) and evaluate a dual certificate with
//! a rigorous rounding allowance ([`crate::smid`]); any multipliers give a valid certificate,
//! accurate ones give a tight one.

use crate::Real;
use heapless::Vec;
use nalgebra::SVector;

/// Outcome of a solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LpStatus {
    /// Optimal: the basis is dual feasible and its point violates no constraint beyond the
    /// feasibility tolerance.
    Optimal,
    /// No point satisfies the box and the rows: [`LpSolution::ray`] holds the Farkas ray.
    Infeasible,
    /// The pivot budget ran out first. The basis is dual feasible, so `objective` (and a
    /// certificate from the multipliers) is a valid lower bound, not the optimum; passing the
    /// basis back as `start` resumes the solve.
    IterationLimit,
}

/// A malformed problem (as opposed to a solver outcome, which is an [`LpStatus`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LpError {
    /// The objective has a NaN/±∞ entry.
    NonFiniteObjective,
    /// The box has a non-finite bound or `lo_l > hi_l`.
    BadBox,
}

/// One two-sided row `lower ≤ normalᵀx ≤ upper` (a side may be infinite).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row<T: Real, const N: usize> {
    /// `g_i`.
    pub normal: SVector<T, N>,
    /// `l_i` (may be `−∞`).
    pub lower: T,
    /// `u_i` (may be `+∞`).
    pub upper: T,
}

/// The rows of a problem, read on demand. Rows should have unit-norm normals (the tolerances
/// assume it) and finite normal entries; a row whose value at a basis point is not finite is
/// never taken into the basis.
pub trait LpRows<T: Real, const N: usize> {
    /// Number of row slots.
    fn count(&self) -> usize;
    /// Row `i < count()`, or `None` when slot `i` holds no constraint (it is skipped).
    fn row(&self, i: usize) -> Option<Row<T, N>>;
    /// Every row with its index, in index order (the pricing pass: an implementation may
    /// walk its storage directly instead of locating each index).
    fn for_each_row(&self, mut f: impl FnMut(usize, &Row<T, N>)) {
        for i in 0..self.count() {
            if let Some(r) = self.row(i) {
                f(i, &r);
            }
        }
    }
}

/// Which constraint a basis position holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Active {
    /// Variable `l` at its lower bound.
    Lower(usize),
    /// Variable `l` at its upper bound.
    Upper(usize),
    /// Row `i` at its lower side.
    RowLower(usize),
    /// Row `i` at its upper side.
    RowUpper(usize),
}

impl Active {
    /// `+1` for a lower side (multiplier `≥ 0`), `−1` for an upper side (multiplier `≤ 0`).
    fn sign<T: Real>(self) -> T {
        match self {
            Active::Lower(_) | Active::RowLower(_) => T::one(),
            Active::Upper(_) | Active::RowUpper(_) => -T::one(),
        }
    }
    /// The row index, for a row side.
    pub fn row(self) -> Option<usize> {
        match self {
            Active::RowLower(i) | Active::RowUpper(i) => Some(i),
            _ => None,
        }
    }
    /// Order for Bland's rule: the box first, then the rows.
    fn index(self) -> usize {
        match self {
            Active::Lower(l) | Active::Upper(l) => l,
            Active::RowLower(i) | Active::RowUpper(i) => i.saturating_add(usize::MAX / 2),
        }
    }
}

/// A basis: `N` active constraints.
pub type Basis<const N: usize> = [Active; N];

/// Solver tolerances and limits (see the module docs for their meaning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LpSettings<T: Real> {
    /// Relative feasibility tolerance (on rows of unit norm).
    pub feasibility_tol: T,
    /// Smallest pivot element `|α_k|`, relative to `max(1, |α|∞)`.
    pub pivot_tol: T,
    /// Pivot budget of one call (the basis comes back with [`LpStatus::IterationLimit`]).
    pub max_iterations: usize,
}

impl<T: Real> LpSettings<T> {
    /// The documented defaults for the float type (`ε` its machine epsilon):
    /// `feasibility_tol = ε^{2/3}` (2.4e-5 in f32, 3.7e-11 in f64: a vertex of nearly parallel
    /// unit rows is accurate to `ε` times its conditioning, and SMID's slivers of slabs need
    /// that much; a tighter tolerance called thin but non-empty f32 windows infeasible),
    /// `pivot_tol = 64 ε` (the rounding of `α` for a well-conditioned basis: a floor of `√ε`
    /// refused genuine pivots of nearly parallel SMID slabs, whose small parameters' components
    /// are all that tells them apart), 200 pivots.
    pub fn for_type() -> Self {
        let eps = T::default_epsilon();
        Self {
            feasibility_tol: eps.pow_libm(T::lit(2.0 / 3.0)),
            pivot_tol: eps * T::lit(64.0),
            max_iterations: 200,
        }
    }
}

impl<T: Real> Default for LpSettings<T> {
    fn default() -> Self {
        Self::for_type()
    }
}

/// The result of a solve.
#[derive(Clone, Debug, PartialEq)]
pub struct LpSolution<T: Real, const N: usize> {
    /// Outcome.
    pub status: LpStatus,
    /// The basis point.
    pub x: SVector<T, N>,
    /// `cᵀx`: the optimum at `Optimal`, a lower bound at `IterationLimit` (in exact
    /// arithmetic; see the module docs for sound use).
    pub objective: T,
    /// The final basis (dual feasible unless `Infeasible`).
    pub basis: Basis<N>,
    /// Multipliers `λ_k` of the basis positions, `c ≈ Σ λ_k n_k` (sign conventions of the
    /// module docs), exact for the objective as shifted by the solver (module docs, Numerics):
    /// certify with the true `c`.
    pub multipliers: SVector<T, N>,
    /// Pivots taken.
    pub iterations: usize,
    /// The objective after cost shifting (module docs, Numerics), for which `multipliers` is
    /// exact: a caller refining the multipliers refines them towards this one.
    pub shifted: SVector<T, N>,
    /// `B⁻¹` of the final basis (row `k` of `B` is basis position `k`'s normal): for
    /// refining multipliers in a caller's own precision ([`LpSolution::solve_transposed`]).
    pub inverse: [[T; N]; N],
    /// At `Infeasible`: the violated constraint that proved it and the ray's weights on the
    /// basis positions, `Σ w_k n_k + w_q n_q = 0` with every weight on its side's sign;
    /// `None` otherwise.
    pub ray: Option<(Active, T, SVector<T, N>)>,
}

impl<T: Real, const N: usize> LpSolution<T, N> {
    /// `B⁻ᵀ v`: the multipliers `μ` with `Σ μ_k n_k = v` over the final basis (a caller that
    /// computes the residual of its multipliers in higher precision corrects them with this).
    pub fn solve_transposed(&self, v: &SVector<T, N>) -> SVector<T, N> {
        mul_t(&self.inverse, v)
    }
}

/// A problem with at most `M` rows stored inline (const-generic capacity).
#[derive(Clone, Debug, Default)]
pub struct DenseLp<T: Real, const N: usize, const M: usize> {
    rows: Vec<Row<T, N>, M>,
}

impl<T: Real, const N: usize, const M: usize> DenseLp<T, N, M> {
    /// An empty problem.
    pub fn new() -> Self {
        Self { rows: Vec::new() }
    }
    /// Adds `lower ≤ normalᵀx ≤ upper`; hands the row back when the capacity `M` is full or
    /// the row is malformed (a non-finite normal entry, a NaN side, `lower > upper`).
    pub fn push(&mut self, row: Row<T, N>) -> Result<(), Row<T, N>> {
        let sides_ok = matches!(
            row.lower.partial_cmp(&row.upper),
            Some(core::cmp::Ordering::Less | core::cmp::Ordering::Equal)
        );
        if !row.normal.iter().all(|v| v.is_finite()) || !sides_ok {
            return Err(row);
        }
        self.rows.push(row)
    }
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// `true` without rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    /// Solves `min cᵀx` over the box `[lo, hi]` and the stored rows, from the corner basis.
    pub fn solve(
        &self,
        c: &SVector<T, N>,
        lo: &SVector<T, N>,
        hi: &SVector<T, N>,
        settings: &LpSettings<T>,
    ) -> Result<LpSolution<T, N>, LpError> {
        solve(c, lo, hi, self, None, settings)
    }
}

impl<T: Real, const N: usize, const M: usize> LpRows<T, N> for DenseLp<T, N, M> {
    fn count(&self) -> usize {
        self.rows.len()
    }
    fn row(&self, i: usize) -> Option<Row<T, N>> {
        self.rows.get(i).copied()
    }
}

/// The basis a solve starts from without a warm start: every variable at the bound its
/// objective coefficient points to (`λ = c`, dual feasible); where `c_l = 0`, the bound
/// nearer to `hint` (the lower one without a hint).
pub fn corner_basis<T: Real, const N: usize>(
    c: &SVector<T, N>,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    hint: Option<&SVector<T, N>>,
) -> Basis<N> {
    core::array::from_fn(|l| {
        let cl = c.get(l).copied().unwrap_or_else(T::zero);
        let upper = if cl > T::zero() {
            false
        } else if cl < T::zero() {
            true
        } else {
            match (hint.and_then(|h| h.get(l)), lo.get(l), hi.get(l)) {
                (Some(&h), Some(&a), Some(&b)) => h + h > a + b,
                _ => false,
            }
        };
        if upper {
            Active::Upper(l)
        } else {
            Active::Lower(l)
        }
    })
}

/// Normal and side value of an active constraint.
fn constraint<T: Real, const N: usize>(
    a: Active,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
) -> Option<(SVector<T, N>, T)> {
    let unit =
        |l: usize| SVector::<T, N>::from_fn(|i, _| if i == l { T::one() } else { T::zero() });
    match a {
        Active::Lower(l) => Some((unit(l), *lo.get(l)?)),
        Active::Upper(l) => Some((unit(l), *hi.get(l)?)),
        Active::RowLower(i) => rows.row(i).map(|r| (r.normal, r.lower)),
        Active::RowUpper(i) => rows.row(i).map(|r| (r.normal, r.upper)),
    }
}

/// `B⁻¹` of the matrix whose row `k` is `normals[k]`, by Gauss–Jordan with partial pivoting;
/// `None` when a pivot is below `tiny` (numerically singular).
fn inverse<T: Real, const N: usize>(normals: &[SVector<T, N>; N], tiny: T) -> Option<[[T; N]; N]> {
    let mut a: [[T; N]; N] = core::array::from_fn(|k| {
        core::array::from_fn(|l| {
            normals
                .get(k)
                .and_then(|n| n.get(l))
                .copied()
                .unwrap_or_else(T::zero)
        })
    });
    let mut inv: [[T; N]; N] = core::array::from_fn(|k| {
        core::array::from_fn(|l| if k == l { T::one() } else { T::zero() })
    });
    for col in 0..N {
        // Partial pivoting: the largest entry of the column at or below the diagonal.
        let mut p = col;
        let mut best = T::zero();
        for (r, row) in a.iter().enumerate().skip(col) {
            let v = row.get(col).copied().unwrap_or_else(T::zero).abs();
            if v > best {
                best = v;
                p = r;
            }
        }
        if best.partial_cmp(&tiny) != Some(core::cmp::Ordering::Greater) {
            return None;
        }
        // Row exchange through `get` (`slice::swap` would link a bounds-check panic).
        if p != col {
            swap_rows(&mut a, col, p)?;
            swap_rows(&mut inv, col, p)?;
        }
        let (Some(arow), Some(irow)) = (a.get(col).copied(), inv.get(col).copied()) else {
            return None;
        };
        let piv = arow.get(col).copied().unwrap_or_else(T::one);
        let scale = T::one() / piv;
        let arow: [T; N] =
            core::array::from_fn(|l| arow.get(l).copied().unwrap_or_else(T::zero) * scale);
        let irow: [T; N] =
            core::array::from_fn(|l| irow.get(l).copied().unwrap_or_else(T::zero) * scale);
        for (r, (ar, ir)) in a.iter_mut().zip(inv.iter_mut()).enumerate() {
            if r == col {
                *ar = arow;
                *ir = irow;
                continue;
            }
            let f = ar.get(col).copied().unwrap_or_else(T::zero);
            if f == T::zero() {
                continue;
            }
            for (x, y) in ar.iter_mut().zip(arow.iter()) {
                *x -= f * *y;
            }
            for (x, y) in ir.iter_mut().zip(irow.iter()) {
                *x -= f * *y;
            }
        }
    }
    // `inv` now holds B⁻¹ with rows swapped back in place (row operations on [B | I]).
    Some(inv)
}

/// Exchanges rows `i` and `j` of a square array.
fn swap_rows<T: Copy, const N: usize>(m: &mut [[T; N]; N], i: usize, j: usize) -> Option<()> {
    let (ri, rj) = (*m.get(i)?, *m.get(j)?);
    *m.get_mut(i)? = rj;
    *m.get_mut(j)? = ri;
    Some(())
}

/// `B⁻¹ v` for `B⁻¹` as [`inverse`] returns it.
fn mul<T: Real, const N: usize>(inv: &[[T; N]; N], v: &SVector<T, N>) -> SVector<T, N> {
    SVector::from_fn(|r, _| {
        inv.get(r).map_or(T::zero(), |row| {
            row.iter()
                .zip(v.iter())
                .fold(T::zero(), |s, (a, b)| s + *a * *b)
        })
    })
}

/// `B⁻ᵀ v`.
fn mul_t<T: Real, const N: usize>(inv: &[[T; N]; N], v: &SVector<T, N>) -> SVector<T, N> {
    SVector::from_fn(|k, _| {
        inv.iter().zip(v.iter()).fold(T::zero(), |s, (row, vr)| {
            s + row.get(k).copied().unwrap_or_else(T::zero) * *vr
        })
    })
}

/// A factorised basis: its point, its multipliers and its inverse.
struct Factor<T: Real, const N: usize> {
    inv: [[T; N]; N],
    normals: [SVector<T, N>; N],
    x: SVector<T, N>,
    lambda: SVector<T, N>,
}

impl<T: Real, const N: usize> Factor<T, N> {
    /// Cost shifting: a basic multiplier of the wrong sign (rounding on an ill-conditioned
    /// basis) is set to zero by moving the objective, `c ← c − λ_k n_k`, so the basis is dual
    /// feasible for the shifted objective exactly. Without it, the next pivot divides that
    /// wrong sign by its pivot element, which on nearly parallel rows turns a rounding error
    /// into a large one. The shifts only move the multipliers' objective: a certificate with
    /// the true `c` charges them in its residual.
    fn shift(&mut self, basis: &Basis<N>, c: &mut SVector<T, N>) {
        for ((a, l), n) in basis
            .iter()
            .zip(self.lambda.iter_mut())
            .zip(self.normals.iter())
        {
            if a.sign::<T>() * *l < T::zero() {
                *c -= n * *l;
                *l = T::zero();
            }
        }
    }
}

fn factor<T: Real, const N: usize>(
    basis: &Basis<N>,
    c: &SVector<T, N>,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
) -> Option<Factor<T, N>> {
    let mut normals = [SVector::<T, N>::zeros(); N];
    let mut rhs = SVector::<T, N>::zeros();
    for ((a, n), r) in basis.iter().zip(normals.iter_mut()).zip(rhs.iter_mut()) {
        let (normal, side) = constraint(*a, lo, hi, rows)?;
        if !side.is_finite() {
            return None;
        }
        *n = normal;
        *r = side;
    }
    let inv = inverse(&normals, T::default_epsilon() * T::lit(16.0))?;
    let x = mul(&inv, &rhs);
    let lambda = mul_t(&inv, c);
    (x.iter().all(|v| v.is_finite()) && lambda.iter().all(|v| v.is_finite())).then_some(Factor {
        inv,
        normals,
        x,
        lambda,
    })
}

/// The most violated constraint at `x` (Bland: the first one) beyond the tolerance
/// `tol · (1 + |side| + Σ_l |g_l x_l|)`, with its violation. A basic constraint is met with
/// equality, so it never qualifies. A row whose value is not finite never enters.
fn price<T: Real, const N: usize>(
    x: &SVector<T, N>,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
    tol: T,
    bland: bool,
) -> Option<Active> {
    let mut entering: Option<(Active, T)> = None;
    let mut consider = |a: Active, violation: T, scale: T| {
        if violation > tol * scale {
            let better = match entering {
                None => true,
                Some((_, best)) => !bland && violation > best,
            };
            if better {
                entering = Some((a, violation));
            }
        }
    };
    for (l, ((x, a), b)) in x.iter().zip(lo.iter()).zip(hi.iter()).enumerate() {
        let mag = T::one() + x.abs();
        consider(Active::Lower(l), *a - *x, mag + a.abs());
        consider(Active::Upper(l), *x - *b, mag + b.abs());
    }
    rows.for_each_row(|i, r| {
        let v = r.normal.dot(x);
        let (below, above) = (r.lower - v, v - r.upper);
        // The usual case, one comparison each: the row is satisfied.
        if below <= T::zero() && above <= T::zero() {
            return;
        }
        if !v.is_finite() {
            return;
        }
        let mag = r
            .normal
            .iter()
            .zip(x.iter())
            .fold(T::one(), |s, (g, x)| s + (*g * *x).abs());
        consider(Active::RowLower(i), below, mag + r.lower.abs());
        consider(Active::RowUpper(i), above, mag + r.upper.abs());
    });
    entering.map(|(a, _)| a)
}

/// Solves `min cᵀx` over the box `[lo, hi]` and `rows` by the bounded dual simplex (module
/// docs), from `start` when that basis is valid and dual feasible, else from the corner basis.
pub fn solve<T: Real, const N: usize>(
    c: &SVector<T, N>,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    rows: &impl LpRows<T, N>,
    start: Option<&Basis<N>>,
    settings: &LpSettings<T>,
) -> Result<LpSolution<T, N>, LpError> {
    if !c.iter().all(|v| v.is_finite()) {
        return Err(LpError::NonFiniteObjective);
    }
    if !lo.iter().chain(hi.iter()).all(|v| v.is_finite())
        || lo.iter().zip(hi.iter()).any(|(a, b)| a > b)
    {
        return Err(LpError::BadBox);
    }
    let objective = *c;
    let mut c = *c;
    let c = &mut c;
    let corner = corner_basis(c, lo, hi, None);
    let mut basis = corner;
    let mut f = None;
    if let Some(s) = start {
        if let Some(g) = factor(s, c, lo, hi, rows) {
            // Dual feasible within a relative rounding allowance of the multipliers.
            let scale = g.lambda.amax().max(c.amax());
            let tol = T::default_epsilon() * T::lit(64.0) * scale;
            if s.iter()
                .zip(g.lambda.iter())
                .all(|(a, l)| a.sign::<T>() * *l >= -tol)
            {
                basis = *s;
                f = Some(g);
            }
        }
    }
    let mut f = match f {
        Some(f) => f,
        // The corner's matrix is ±I: always regular.
        None => factor(&corner, c, lo, hi, rows).ok_or(LpError::BadBox)?,
    };
    f.shift(&basis, c);
    let mut iterations = 0;
    let mut degenerate_run = 0usize;
    let mut polished = 0usize;
    let done = |status, f: &Factor<T, N>, basis: Basis<N>, iterations, ray, shifted| LpSolution {
        status,
        objective: objective.dot(&f.x),
        x: f.x,
        basis,
        multipliers: f.lambda,
        iterations,
        shifted,
        inverse: f.inv,
        ray,
    };
    loop {
        let bland = degenerate_run > N;
        // Optimal at the feasibility tolerance, then up to N polishing pivots on violations
        // above `64 ε` (the dual bound only rises; a polishing pivot that finds no leaving
        // position or a singular basis ends the solve at the last basis, not as infeasible).
        let mut entering = price(&f.x, lo, hi, rows, settings.feasibility_tol, bland);
        let polishing = entering.is_none();
        if polishing {
            if polished >= N {
                return Ok(done(LpStatus::Optimal, &f, basis, iterations, None, *c));
            }
            entering = price(
                &f.x,
                lo,
                hi,
                rows,
                T::default_epsilon() * T::lit(64.0),
                bland,
            );
        }
        let Some(q) = entering else {
            return Ok(done(LpStatus::Optimal, &f, basis, iterations, None, *c));
        };
        let entering_row = if iterations < settings.max_iterations {
            constraint(q, lo, hi, rows)
        } else {
            None
        };
        let Some((n_q, _)) = entering_row else {
            return Ok(done(
                LpStatus::IterationLimit,
                &f,
                basis,
                iterations,
                None,
                *c,
            ));
        };
        let sigma = q.sign::<T>();
        let alpha = mul_t(&f.inv, &n_q);
        let floor = settings.pivot_tol * alpha.amax().max(T::one());
        // Ratio test (Harris's two passes): the largest step any basic multiplier allows when
        // each may overshoot zero by `δ`, then, among the positions whose exact ratio is within
        // it, the one with the largest pivot element. Taking the exact first ratio instead can
        // force a tiny pivot on nearly parallel rows, whose inverse amplifies a rounding-size
        // wrong sign into a large one (found on SMID windows in f32). Bland mode takes the exact
        // first ratio, smallest index first.
        let delta = settings.feasibility_tol * f.lambda.amax().max(c.amax());
        let ratios = basis
            .iter()
            .zip(f.lambda.iter().zip(alpha.iter()))
            .map(|(a, (l, al))| {
                let s = a.sign::<T>();
                let d = sigma * s * *al;
                (d > floor).then(|| ((s * *l).max(T::zero()), d))
            });
        let mut bound: Option<T> = None;
        for (num, d) in ratios.clone().flatten() {
            let t = if bland { num / d } else { (num + delta) / d };
            bound = Some(bound.map_or(t, |b: T| b.min(t)));
        }
        let mut leaving: Option<(usize, T, T)> = None;
        if let Some(t_max) = bound {
            for (k, r) in ratios.enumerate() {
                let Some((num, d)) = r else {
                    continue;
                };
                let t = num / d;
                if t > t_max {
                    continue;
                }
                let replace = match leaving {
                    None => true,
                    Some((kb, _, db)) => {
                        if bland {
                            basis.get(k).map(|x| x.index()) < basis.get(kb).map(|x| x.index())
                        } else {
                            d > db
                        }
                    }
                };
                if replace {
                    leaving = Some((k, t, d));
                }
            }
        }
        let Some((k, t, _)) = leaving else {
            if polishing {
                return Ok(done(LpStatus::Optimal, &f, basis, iterations, None, *c));
            }
            // A Farkas ray: w_q = σ, w_k = −σ α_k (every weight on its side's sign).
            return Ok(done(
                LpStatus::Infeasible,
                &f,
                basis,
                iterations,
                Some((q, sigma, -alpha * sigma)),
                *c,
            ));
        };
        let mut next = basis;
        if let Some(slot) = next.get_mut(k) {
            *slot = q;
        }
        iterations += 1;
        // A fresh factorisation at every pivot, not a product-form update of the inverse: on
        // SMID's slivers of nearly parallel slabs the updates' rounding made the solver cycle
        // and call feasible windows infeasible, even in f64 (found by the exact-box test).
        let updated = factor(&next, c, lo, hi, rows);
        match updated {
            Some(g) => {
                basis = next;
                f = g;
                f.shift(&basis, c);
                polished += usize::from(polishing);
            }
            None if polishing => {
                return Ok(done(LpStatus::Optimal, &f, basis, iterations, None, *c));
            }
            // A numerically singular basis (cannot happen above the pivot floor): stop with
            // the last dual feasible basis.
            None => {
                return Ok(done(
                    LpStatus::IterationLimit,
                    &f,
                    basis,
                    iterations,
                    None,
                    *c,
                ))
            }
        }
        degenerate_run = if t > T::zero() { 0 } else { degenerate_run + 1 };
    }
}

/// One term of a dual certificate: a constraint `normalᵀx ≥ value` (`lower`) or
/// `normalᵀx ≤ value` (not `lower`) and its multiplier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DualTerm<T: Real, const N: usize> {
    /// The constraint's normal.
    pub normal: SVector<T, N>,
    /// Its side value.
    pub value: T,
    /// `true` for `normalᵀx ≥ value`, `false` for `normalᵀx ≤ value`.
    pub lower: bool,
    /// Its multiplier: `≥ 0` for a lower side, `≤ 0` for an upper side (a multiplier of the
    /// wrong sign is taken as 0).
    pub multiplier: T,
}

impl<T: Real, const N: usize> DualTerm<T, N> {
    /// The term of `row`'s lower side (`lower`) or upper side with `multiplier`.
    pub fn of_row(row: &Row<T, N>, lower: bool, multiplier: T) -> Self {
        Self {
            normal: row.normal,
            value: if lower { row.lower } else { row.upper },
            lower,
            multiplier,
        }
    }
}

/// A rigorous lower bound of `cᵀx` over every `x` in the box `[lo, hi]` that satisfies the
/// constraints of `terms`, from **any** multipliers (weak duality):
///
/// ```text
/// r = c − Σ y_k n_k,    cᵀx = rᵀx + Σ y_k n_kᵀx ≥ Σ_l min(r_l lo_l, r_l hi_l) + Σ y_k b_k
/// ```
///
/// (`y_k n_kᵀx ≥ y_k b_k` on either side when `y_k` has its side's sign). It holds whatever the
/// accuracy of the multipliers: inaccurate ones leave a larger residual `r`, which the box
/// term charges. **Floating point.** With `k` terms, `e_l = γ_{k+1}(|c_l| + Σ|y_k||n_kl|)`
/// bounds the rounding of `r_l` (Higham's `γ_n = nu/(1 − nu)`), `γ_k Σ|y_k b_k|` that of the
/// sum, `u |r_l| max(|lo_l|, |hi_l|)` and `e_l max(|lo_l|, |hi_l|)` that of each box term and
/// `γ_{N+1}` their sum. The returned value subtracts twice
/// `A = γ_{k+N+2} (Σ|y_k b_k| + Σ_l (|r_l| + |c_l| + Σ|y_k||n_kl|) max(|lo_l|, |hi_l|) + |S|)`
/// from the computed sum `S`, which covers all of these and the rounding of the final
/// subtraction, plus `(4(k + N) + 8)` times the smallest normal number for results that
/// underflow. With `c = 0`, a bound `> 0` proves the constraints infeasible within the box
/// (a Farkas certificate). `None` for a non-finite result.
pub fn certified_bound<T: Real, const N: usize>(
    c: &SVector<T, N>,
    lo: &SVector<T, N>,
    hi: &SVector<T, N>,
    terms: impl IntoIterator<Item = DualTerm<T, N>>,
) -> Option<T> {
    let mut k = 0usize;
    let mut r = *c;
    let mut r_mag = c.abs();
    let (mut yb, mut yb_abs) = (T::zero(), T::zero());
    for term in terms {
        let y = if term.lower {
            term.multiplier.max(T::zero())
        } else {
            term.multiplier.min(T::zero())
        };
        if y == T::zero() || !y.is_finite() {
            continue;
        }
        r -= term.normal * y;
        r_mag += term.normal.abs() * y.abs();
        yb += y * term.value;
        yb_abs += (y * term.value).abs();
        k += 1;
    }
    let mut boxed = T::zero();
    let mut charged = T::zero();
    for (((rl, a), b), m) in r.iter().zip(lo.iter()).zip(hi.iter()).zip(r_mag.iter()) {
        boxed += (*rl * *a).min(*rl * *b);
        charged += (rl.abs() + *m) * a.abs().max(b.abs());
    }
    let sum = yb + boxed;
    // The relative allowance, and an absolute one for underflow: every operation may lose up
    // to the smallest normal number when its result is subnormal.
    let tiny = T::smallest_normal();
    let ops = T::lit((4 * (k + N) + 8) as f64);
    let allowance = T::gamma(k + N + 2) * (yb_abs + charged + sum.abs()) + tiny * ops;
    let bound = sum - allowance * T::lit(2.0);
    bound.is_finite().then_some(bound)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn row(a: f64, b: f64, lower: f64, upper: f64) -> Row<f64, 2> {
        Row {
            normal: Vector2::new(a, b),
            lower,
            upper,
        }
    }

    #[test]
    fn a_small_problem_has_its_known_optimum_and_multipliers() {
        // min −x − y  s.t. x + y ≤ 1.5 (unit row), 0 ≤ x, y ≤ 1: optimum −1.5 on the row.
        let s = 0.5f64.sqrt();
        let mut lp: DenseLp<f64, 2, 4> = DenseLp::new();
        lp.push(row(s, s, f64::NEG_INFINITY, 1.5 * s)).unwrap();
        let c = Vector2::new(-1.0, -1.0);
        let sol = lp
            .solve(
                &c,
                &Vector2::zeros(),
                &Vector2::repeat(1.0),
                &LpSettings::for_type(),
            )
            .unwrap();
        assert_eq!(sol.status, LpStatus::Optimal);
        assert!((sol.objective + 1.5).abs() < 1e-12, "{sol:?}");
        assert!(sol.basis.contains(&Active::RowUpper(0)));
    }

    #[test]
    fn an_inverted_slab_pair_is_infeasible_with_a_ray() {
        let mut lp: DenseLp<f64, 2, 4> = DenseLp::new();
        lp.push(row(1.0, 0.0, 0.6, 0.7)).unwrap();
        lp.push(row(1.0, 0.0, -0.2, 0.1)).unwrap();
        let sol = lp
            .solve(
                &Vector2::new(0.0, 1.0),
                &Vector2::repeat(-1.0),
                &Vector2::repeat(1.0),
                &LpSettings::for_type(),
            )
            .unwrap();
        assert_eq!(sol.status, LpStatus::Infeasible);
        assert!(sol.ray.is_some());
    }
}
