//! A warm-started primal-dual interior-point method for the subproblem's conic form
//! (`min ½xᵀPx + qᵀx  s.t.  Ax + s = b, s ∈ K`, `K` a product of zero, non-negative and
//! second-order cones: the form [`crate::subproblem::Subproblem`] assembles for Clarabel).
//!
//! Why a second solver beside Clarabel: Clarabel 0.11 cannot be started from a given point,
//! and every SCP iteration of the collision planner solves a subproblem close to the last
//! one. From its own start Clarabel spends about half of its ≈ 19 iterations getting near
//! the central path (measured on `collision-dtmpc`: objective −1.6·10⁶ at the start, steps
//! of 0.3–0.6 for ten iterations). This method starts from the last subproblem's solution
//! instead, pushed a little into the cones' interiors, and uses the same sparse `LDLᵀ`
//! factorisation ([`clarabel::qdldl`], with AMD). It is used only for such warm starts: a
//! cold subproblem, or a warm solve that does not converge within its iteration limit, is
//! Clarabel's ([`crate::subproblem::Subproblem::solve_reusing`]), and the tests compare both.
//!
//! The method is the standard infeasible-start path-following method with Nesterov–Todd
//! scaling and Mehrotra's predictor–corrector (as in CVXOPT's `coneqp`, Vandenberghe 2010,
//! §4–5). With the scaling `W` (`W z = W⁻¹ s = λ`; non-negative cone: `W = diag √(s/z)`;
//! second-order cone: `W² = β²(2vvᵀ − J)`, the form of ECOS and Clarabel), each iteration
//! solves the quasi-definite system
//!
//! ```text
//! [ P   Aᵀ  ] [Δx]   [ −r_x                 ]      r_x = Px + q + Aᵀz,
//! [ A  −W²  ] [Δz] = [ −r_z − W (λ \ d_s)   ]      r_z = Ax + s − b,
//! Δs = W (λ \ d_s − W Δz),
//! ```
//!
//! first with `d_s = −λ∘λ` (the affine direction, step `α_a`), then with
//! `d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμe`, `σ = (1 − α_a)³`, and steps 0.99 of the way to the
//! cones' boundary. Zero-cone rows (equalities) have `s = 0` and a zero block. It stops by
//! Clarabel's own tests at the caller's tolerance ([`solve_warm`]), so a warm solution is as
//! accurate as Clarabel's would be — though not the same point inside that tolerance.

use clarabel::algebra::CscMatrix;
use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};
use clarabel::solver::SupportedConeT;

/// Static regularisation of the KKT system's diagonal (`+ε` on the `x` block, `−ε` on the
/// `z` block): keeps it quasi-definite where `P` or `W²` vanish.
const REGULARISATION: f64 = 1e-9;
/// A warm start is pushed at least this far into each cone's interior.
const WARM_MARGIN: f64 = 1e-2;
/// Fraction of the step to the cones' boundary.
const STEP_FRACTION: f64 = 0.99;

/// One cone of the product, as a row range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Cone {
    Zero(usize, usize),
    Nonnegative(usize, usize),
    SecondOrder(usize, usize),
}

/// The cones of a problem, with their rows.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Cones {
    cones: Vec<Cone>,
    rows: usize,
    /// `ν`: the number of non-negative rows plus the number of second-order cones.
    degree: usize,
}

impl Cones {
    /// The cones in Clarabel's order; `None` for a cone this method does not handle.
    pub(crate) fn new(cones: &[SupportedConeT<f64>]) -> Option<Self> {
        let (mut out, mut at, mut degree) = (Vec::new(), 0, 0);
        for c in cones {
            let (cone, d) = match c {
                SupportedConeT::ZeroConeT(d) => (Cone::Zero(at, *d), *d),
                SupportedConeT::NonnegativeConeT(d) => {
                    degree += d;
                    (Cone::Nonnegative(at, *d), *d)
                }
                SupportedConeT::SecondOrderConeT(d) if *d >= 2 => {
                    degree += 1;
                    (Cone::SecondOrder(at, *d), *d)
                }
                _ => return None,
            };
            out.push(cone);
            at += d;
        }
        Some(Self {
            cones: out,
            rows: at,
            degree,
        })
    }
}

/// The scaling of one second-order cone: `W² = β²(2vvᵀ − J)`, `vᵀJv = 1`.
#[derive(Clone, Debug, Default)]
struct SocScaling {
    beta: f64,
    v: Vec<f64>,
}

/// The Nesterov–Todd scaling of the whole product at a point `(s, z)`.
#[derive(Clone, Debug, Default)]
struct Scaling {
    /// Non-negative rows: `√(s/z)` (zero-cone rows: 0).
    diag: Vec<f64>,
    /// One per second-order cone, in order.
    soc: Vec<SocScaling>,
}

fn soc_det(u: &[f64]) -> f64 {
    u[0] * u[0] - u[1..].iter().map(|x| x * x).sum::<f64>()
}

impl Scaling {
    fn new(cones: &Cones, s: &[f64], z: &[f64]) -> Option<Self> {
        let mut out = Scaling {
            diag: vec![0.0; cones.rows],
            soc: Vec::new(),
        };
        for c in &cones.cones {
            match *c {
                Cone::Zero(..) => {}
                Cone::Nonnegative(a, d) => {
                    for r in a..a + d {
                        out.diag[r] = (s[r] / z[r]).sqrt();
                    }
                }
                Cone::SecondOrder(a, d) => {
                    let (su, zu) = (&s[a..a + d], &z[a..a + d]);
                    let (sd, zd) = (soc_det(su), soc_det(zu));
                    if [sd, zd, su[0], zu[0]]
                        .iter()
                        .any(|v| v.is_nan() || *v <= 0.0)
                    {
                        return None;
                    }
                    let (sn, zn) = (sd.sqrt(), zd.sqrt());
                    // w = s̄ + J z̄, normalised to wᵀJw = 1 (Clarabel's and ECOS's form).
                    let mut v: Vec<f64> = (0..d)
                        .map(|i| su[i] / sn + if i == 0 { zu[0] } else { -zu[i] } / zn)
                        .collect();
                    let wd = soc_det(&v);
                    if wd.is_nan() || wd <= 0.0 {
                        return None;
                    }
                    let k = 1.0 / wd.sqrt();
                    v.iter_mut().for_each(|x| *x *= k);
                    v[0] = (1.0 + v[1..].iter().map(|x| x * x).sum::<f64>()).sqrt();
                    out.soc.push(SocScaling {
                        beta: (sn / zn).sqrt(),
                        v,
                    });
                }
            }
        }
        Some(out)
    }

    /// `W u` (`inverse`: `W⁻¹ u`), cone by cone; zero-cone rows give 0.
    fn apply(&self, cones: &Cones, u: &[f64], inverse: bool) -> Vec<f64> {
        let mut out = vec![0.0; u.len()];
        let mut j = 0;
        for c in &cones.cones {
            match *c {
                Cone::Zero(..) => {}
                Cone::Nonnegative(a, d) => {
                    for r in a..a + d {
                        out[r] = if inverse {
                            u[r] / self.diag[r]
                        } else {
                            u[r] * self.diag[r]
                        };
                    }
                }
                Cone::SecondOrder(a, d) => {
                    let w = &self.soc[j];
                    j += 1;
                    let (x, v, eta) = (&u[a..a + d], &w.v, w.beta);
                    // W x = η (w0 x0 + ζ, x1 + (x0 + ζ/(1 + w0)) w1), ζ = w1ᵀx1;
                    // W⁻¹ x = (w0 x0 − ζ, x1 + (−x0 + ζ/(1 + w0)) w1)/η  (the ECOS form).
                    let zeta: f64 = (1..d).map(|i| v[i] * x[i]).sum();
                    let (k, sign) = if inverse {
                        (1.0 / eta, -1.0)
                    } else {
                        (eta, 1.0)
                    };
                    let c = sign * x[0] + zeta / (1.0 + v[0]);
                    out[a] = k * (v[0] * x[0] + sign * zeta);
                    for i in 1..d {
                        out[a + i] = k * (x[i] + c * v[i]);
                    }
                }
            }
        }
        out
    }
}

/// The Jordan product `u ∘ v`, cone by cone (zero-cone rows 0).
fn product(cones: &Cones, u: &[f64], v: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; u.len()];
    for c in &cones.cones {
        match *c {
            Cone::Zero(..) => {}
            Cone::Nonnegative(a, d) => {
                for r in a..a + d {
                    out[r] = u[r] * v[r];
                }
            }
            Cone::SecondOrder(a, d) => {
                out[a] = (a..a + d).map(|r| u[r] * v[r]).sum();
                for r in a + 1..a + d {
                    out[r] = u[a] * v[r] + v[a] * u[r];
                }
            }
        }
    }
    out
}

/// The inverse product `λ \ v`: the `w` with `λ ∘ w = v`, cone by cone.
fn quotient(cones: &Cones, lambda: &[f64], v: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; v.len()];
    for c in &cones.cones {
        match *c {
            Cone::Zero(..) => {}
            Cone::Nonnegative(a, d) => {
                for r in a..a + d {
                    out[r] = v[r] / lambda[r];
                }
            }
            Cone::SecondOrder(a, d) => {
                let l = &lambda[a..a + d];
                let det = soc_det(l);
                let l1v1: f64 = (1..d).map(|i| l[i] * v[a + i]).sum();
                let w0 = (l[0] * v[a] - l1v1) / det;
                out[a] = w0;
                for i in 1..d {
                    out[a + i] = (v[a + i] - w0 * l[i]) / l[0];
                }
            }
        }
    }
    out
}

/// The largest `α ≥ 0` (capped at `cap`) with `u + α du` in the cones (zero-cone rows
/// ignored).
fn step_to_boundary(cones: &Cones, u: &[f64], du: &[f64], cap: f64) -> f64 {
    let mut alpha = cap;
    for c in &cones.cones {
        match *c {
            Cone::Zero(..) => {}
            Cone::Nonnegative(a, d) => {
                for r in a..a + d {
                    if du[r] < 0.0 {
                        alpha = alpha.min(-u[r] / du[r]);
                    }
                }
            }
            Cone::SecondOrder(a, d) => {
                let (x, dx) = (&u[a..a + d], &du[a..a + d]);
                // (x0 + α d0)² − ‖x1 + α d1‖² ≥ 0 and x0 + α d0 ≥ 0.
                let qa = soc_det(dx);
                let qb = 2.0 * (x[0] * dx[0] - (1..d).map(|i| x[i] * dx[i]).sum::<f64>());
                let qc = soc_det(x).max(0.0);
                let mut first = f64::INFINITY;
                let disc = qb * qb - 4.0 * qa * qc;
                if qa.abs() <= 1e-300 {
                    if qb < 0.0 {
                        first = -qc / qb;
                    }
                } else if disc >= 0.0 {
                    let root = disc.sqrt();
                    let qq = -0.5 * (qb + qb.signum() * root);
                    for r in [qq / qa, if qq != 0.0 { qc / qq } else { f64::INFINITY }] {
                        if r > 0.0 {
                            first = first.min(r);
                        }
                    }
                }
                if dx[0] < 0.0 {
                    first = first.min(-x[0] / dx[0]);
                }
                alpha = alpha.min(first);
            }
        }
    }
    alpha.max(0.0)
}

/// Pushes `u` into the cones' interiors by at least `margin` (zero-cone rows set to 0).
fn into_interior(cones: &Cones, u: &mut [f64], margin: f64, zero_rows: bool) {
    for c in &cones.cones {
        match *c {
            Cone::Zero(a, d) => {
                if zero_rows {
                    u[a..a + d].iter_mut().for_each(|x| *x = 0.0);
                }
            }
            Cone::Nonnegative(a, d) => {
                for x in &mut u[a..a + d] {
                    *x = x.max(margin);
                }
            }
            Cone::SecondOrder(a, d) => {
                let n1 = u[a + 1..a + d].iter().map(|x| x * x).sum::<f64>().sqrt();
                if u[a] < n1 + margin {
                    u[a] = n1 + margin;
                }
            }
        }
    }
}

/// A solve's result: `(x, s, z)`, the objective and the iterations.
pub(crate) struct WarmSolution {
    pub(crate) x: Vec<f64>,
    pub(crate) s: Vec<f64>,
    pub(crate) z: Vec<f64>,
    pub(crate) objective: f64,
    pub(crate) iterations: u32,
}

/// One entry of the KKT matrix's `−W² − εI` block.
#[derive(Clone, Copy, Debug)]
struct ScalingEntry {
    /// Its index in the matrix's values.
    index: usize,
    /// The row of a zero or non-negative cone (a diagonal entry) …
    row: usize,
    /// … or the second-order cone (its number) and the pair `(i, j)`, `i ≤ j`, in it.
    soc: Option<(usize, usize, usize)>,
}

/// The KKT matrix `[P + εI, Aᵀ; A, −W² − εI]` (upper triangle) of a problem's pattern and
/// cones, with where each entry of `P`, `A` and `−W²` sits in its values, and its
/// factorisation (kept between the solves of one pattern: the ordering and the symbolic
/// factorisation are done once).
pub(crate) struct Kkt {
    cones: Cones,
    /// Columns of `A` (`x`) and rows of `A` (`z`).
    n: usize,
    m: usize,
    system: System,
}

/// The factorised KKT matrix and where its data sit in its values.
struct System {
    /// Per entry of `P` in its upper triangle, then per entry of `A` (in CSC order): its
    /// index in the matrix's values.
    data: Vec<usize>,
    /// The entries of the `z` block, in cone order.
    w2: Vec<ScalingEntry>,
    factor: QDLDLFactorisation<f64>,
}

impl Kkt {
    /// The KKT system of `P`, `A` and the cones (in Clarabel's order), or `None` for a cone
    /// this method does not handle or a matrix it cannot factorise.
    pub(crate) fn new(
        p: &CscMatrix<f64>,
        a: &CscMatrix<f64>,
        cones: &[SupportedConeT<f64>],
    ) -> Option<Self> {
        let cones = Cones::new(cones)?;
        let (n, m) = (a.n, a.m);
        // Column lists of the upper triangle: x columns (P's upper part, diagonal forced),
        // then z columns (A's row, then the W² block above the diagonal).
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n + m];
        for (c, col) in cols.iter_mut().enumerate().take(n) {
            let mut diag = false;
            for k in p.colptr[c]..p.colptr[c + 1] {
                let r = p.rowval[k];
                if r <= c {
                    col.push((r, p.nzval[k] + if r == c { REGULARISATION } else { 0.0 }));
                    diag |= r == c;
                }
            }
            if !diag {
                col.push((c, REGULARISATION));
            }
        }
        for c in 0..n {
            for k in a.colptr[c]..a.colptr[c + 1] {
                cols[n + a.rowval[k]].push((c, a.nzval[k]));
            }
        }
        // The z block: a diagonal for the zero and non-negative rows, a dense upper
        // triangle per second-order cone.
        let mut pairs = Vec::new();
        let mut socs = 0;
        for cone in &cones.cones {
            match *cone {
                Cone::Zero(st, d) | Cone::Nonnegative(st, d) => {
                    pairs.extend((st..st + d).map(|r| (r, r, None)));
                }
                Cone::SecondOrder(st, d) => {
                    for j in 0..d {
                        pairs.extend((0..=j).map(|i| (st + i, st + j, Some((socs, i, j)))));
                    }
                    socs += 1;
                }
            }
        }
        for &(r1, r2, _) in &pairs {
            cols[n + r2].push((n + r1, -REGULARISATION));
        }
        let mut colptr = vec![0usize];
        let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
        for (c, col) in cols.iter_mut().enumerate() {
            col.sort_by_key(|e| e.0);
            for &(r, v) in col.iter() {
                if rowval.len() > colptr[c] && rowval.last() == Some(&r) {
                    if let Some(x) = nzval.last_mut() {
                        *x += v;
                    }
                    continue;
                }
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        let at = |r: usize, c: usize| {
            let rows = &rowval[colptr[c]..colptr[c + 1]];
            rows.binary_search(&r).ok().map(|i| colptr[c] + i)
        };
        let w2 = pairs
            .iter()
            .map(|&(r1, r2, soc)| {
                Some(ScalingEntry {
                    index: at(n + r1, n + r2)?,
                    row: r2,
                    soc,
                })
            })
            .collect::<Option<Vec<_>>>()?;
        let mut data = Vec::with_capacity(p.nzval.len() + a.nzval.len());
        for c in 0..n {
            for &r in p.rowval[p.colptr[c]..p.colptr[c + 1]]
                .iter()
                .filter(|&&r| r <= c)
            {
                data.push(at(r, c)?);
            }
        }
        for c in 0..n {
            for &r in &a.rowval[a.colptr[c]..a.colptr[c + 1]] {
                data.push(at(c, n + r)?);
            }
        }
        let matrix = CscMatrix::new(n + m, n + m, colptr, rowval, nzval);
        let mut signs = vec![1i8; n];
        signs.extend(std::iter::repeat_n(-1i8, m));
        let settings = QDLDLSettingsBuilder::default().Dsigns(signs).build().ok()?;
        let factor = QDLDLFactorisation::new(&matrix, Some(settings)).ok()?;
        Some(Self {
            cones,
            n,
            m,
            system: System { data, w2, factor },
        })
    }
}

impl System {
    /// Takes the values of `P` and `A` of another problem with the same pattern.
    fn load(&mut self, p: &CscMatrix<f64>, a: &CscMatrix<f64>) {
        let mut values = Vec::with_capacity(self.data.len());
        for c in 0..p.n {
            for (r, v) in column(p, c).filter(|&(r, _)| r <= c) {
                values.push(v + if r == c { REGULARISATION } else { 0.0 });
            }
        }
        values.extend_from_slice(&a.nzval);
        self.factor.update_values(&self.data, &values);
    }

    /// Refactors with the scaling `W`: the `z` block is `−W² − εI`.
    fn refactor(&mut self, w: &Scaling) -> Option<()> {
        let (idx, val): (Vec<usize>, Vec<f64>) = self
            .w2
            .iter()
            .map(|e| {
                let w2 = match e.soc {
                    // W² = β²(2vvᵀ − J).
                    Some((c, i, j)) => {
                        let sc = &w.soc[c];
                        let jij = match (i == j, i) {
                            (false, _) => 0.0,
                            (true, 0) => 1.0,
                            (true, _) => -1.0,
                        };
                        sc.beta * sc.beta * (2.0 * sc.v[i] * sc.v[j] - jij)
                    }
                    None => w.diag[e.row] * w.diag[e.row],
                };
                let diagonal = e.soc.is_none_or(|(_, i, j)| i == j);
                (e.index, -w2 - if diagonal { REGULARISATION } else { 0.0 })
            })
            .unzip();
        self.factor.update_values(&idx, &val);
        self.factor.refactor().ok()
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        self.factor.solve(rhs);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `‖a‖∞` (NaN if any entry is).
fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(
        0.0,
        |m: f64, x| if x.is_nan() { f64::NAN } else { m.max(x.abs()) },
    )
}

/// `‖a‖₂`.
fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// The entries `(row, value)` of column `c` of a CSC matrix.
fn column(a: &CscMatrix<f64>, c: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
    let range = a.colptr[c]..a.colptr[c + 1];
    a.rowval[range.clone()]
        .iter()
        .copied()
        .zip(a.nzval[range].iter().copied())
}

/// `y += A x` for a CSC `A`.
fn mul(a: &CscMatrix<f64>, x: &[f64], y: &mut [f64]) {
    for (c, &xc) in x.iter().enumerate().take(a.n) {
        for (r, v) in column(a, c) {
            y[r] += v * xc;
        }
    }
}

/// `y += Aᵀ z` for a CSC `A`.
fn mul_t(a: &CscMatrix<f64>, z: &[f64], y: &mut [f64]) {
    for (c, yc) in y.iter_mut().enumerate().take(a.n) {
        *yc += column(a, c).map(|(r, v)| v * z[r]).sum::<f64>();
    }
}

/// `y += P x` for the upper triangle `P` of a symmetric matrix.
fn mul_sym(p: &CscMatrix<f64>, x: &[f64], y: &mut [f64]) {
    for c in 0..p.n {
        for (r, v) in column(p, c) {
            y[r] += v * x[c];
            if r != c {
                y[c] += v * x[r];
            }
        }
    }
}

/// Solves from `start = (x, s, z)` (the last subproblem's solution) to the tolerance `tol`
/// in at most `max_iterations`, stopping by Clarabel 0.11's own tests (without
/// equilibration, as the caller runs it):
/// `‖r_z‖₂ ≤ tol · max(1, ‖b‖∞ + ‖x‖₂ + ‖s‖₂)`, `‖r_x‖₂ ≤ tol · max(1, ‖q‖∞ + ‖x‖₂ + ‖z‖₂)`
/// and a duality gap `|pobj − dobj|` below `tol` absolutely or relative to
/// `max(1, min(|pobj|, |dobj|))`. `Err(iterations spent)` when it does not converge (the
/// caller solves cold): the iteration limit, a step of no length, a value that is not
/// finite, a scaling that leaves the cones, or divergence (the complementarity `μ` grown a
/// hundredfold over the start's, or the primal residual tenfold: a start too far from the
/// new problem's solution).
pub(crate) fn solve_warm(
    kkt: &mut Kkt,
    (p, q): (&CscMatrix<f64>, &[f64]),
    (a, b): (&CscMatrix<f64>, &[f64]),
    start: (&[f64], &[f64], &[f64]),
    tol: f64,
    max_iterations: u32,
) -> Result<WarmSolution, u32> {
    let (n, m) = (a.n, a.m);
    if start.0.len() != n
        || start.1.len() != m
        || start.2.len() != m
        || (kkt.n, kkt.m) != (n, m)
        || a.nzval.len() + p.nzval.len() < kkt.system.data.len()
    {
        return Err(0);
    }
    let Kkt { cones, system, .. } = kkt;
    let cones = &*cones;
    system.load(p, a);
    let (mut x, mut s, mut z) = (start.0.to_vec(), start.1.to_vec(), start.2.to_vec());
    into_interior(cones, &mut s, WARM_MARGIN, true);
    into_interior(cones, &mut z, WARM_MARGIN, false);
    let nu = cones.degree.max(1) as f64;
    let (bnorm, qnorm) = (inf_norm(b), inf_norm(q));
    let mut first: Option<(f64, f64)> = None;
    let mut rhs = vec![0.0; n + m];
    for iteration in 0..=max_iterations {
        // Residuals and the gap.
        let mut px = vec![0.0; n];
        mul_sym(p, &x, &mut px);
        let mut rx: Vec<f64> = px.iter().zip(q).map(|(a, b)| a + b).collect();
        mul_t(a, &z, &mut rx);
        let mut rz: Vec<f64> = s.iter().zip(b).map(|(s, b)| s - b).collect();
        mul(a, &x, &mut rz);
        let xpx = dot(&x, &px);
        let pobj = 0.5 * xpx + dot(q, &x);
        let dobj = -0.5 * xpx - dot(b, &z);
        let mu = dot(&s, &z) / nu;
        let (xn, sn, zn) = (norm(&x), norm(&s), norm(&z));
        let pres = norm(&rz) / (bnorm + xn + sn).max(1.0);
        let dres = norm(&rx) / (qnorm + xn + zn).max(1.0);
        let gap = (pobj - dobj).abs();
        if ![pres, dres, gap, mu].iter().all(|v| v.is_finite()) {
            return Err(iteration);
        }
        if pres < tol
            && dres < tol
            && (gap < tol || gap / pobj.abs().min(dobj.abs()).max(1.0) < tol)
        {
            return Ok(WarmSolution {
                x,
                s,
                z,
                objective: pobj,
                iterations: iteration,
            });
        }
        let (mu0, pres0) = *first.get_or_insert((mu, pres));
        let diverging = mu > 100.0 * mu0 || pres > 10.0 * pres0.max(tol);
        if iteration == max_iterations || diverging {
            return Err(iteration);
        }
        let w = Scaling::new(cones, &s, &z).ok_or(iteration)?;
        let lambda = w.apply(cones, &z, false);
        system.refactor(&w).ok_or(iteration)?;
        // The direction for a complementarity target d_s.
        let mut direction = |ds: &[f64]| -> (Vec<f64>, Vec<f64>, Vec<f64>) {
            let quo = quotient(cones, &lambda, ds);
            let wq = w.apply(cones, &quo, false);
            for (r, v) in rhs[..n].iter_mut().zip(&rx) {
                *r = -v;
            }
            for ((r, v), t) in rhs[n..].iter_mut().zip(&rz).zip(&wq) {
                *r = -v - t;
            }
            system.solve(&mut rhs);
            let (dx, dz) = (rhs[..n].to_vec(), rhs[n..].to_vec());
            let wdz = w.apply(cones, &dz, false);
            let diff: Vec<f64> = quo.iter().zip(&wdz).map(|(a, b)| a - b).collect();
            let ds = w.apply(cones, &diff, false);
            (dx, ds, dz)
        };
        let longest = |ds: &[f64], dz: &[f64], cap: f64| {
            step_to_boundary(cones, &s, ds, cap).min(step_to_boundary(cones, &z, dz, cap))
        };
        // Predictor: the affine direction.
        let ll = product(cones, &lambda, &lambda);
        let ds_aff: Vec<f64> = ll.iter().map(|v| -v).collect();
        let (_, dsa, dza) = direction(&ds_aff);
        let alpha_aff = longest(&dsa, &dza, 1.0);
        // Corrector: Mehrotra's second-order term and the centring σμ.
        let sigma = (1.0 - alpha_aff).clamp(0.0, 1.0).powi(3);
        let corr = product(
            cones,
            &w.apply(cones, &dsa, true),
            &w.apply(cones, &dza, false),
        );
        let mut ds_comb: Vec<f64> = ll.iter().zip(&corr).map(|(l, c)| -l - c).collect();
        for cone in &cones.cones {
            match *cone {
                Cone::Zero(..) => {}
                Cone::Nonnegative(st, d) => ds_comb[st..st + d]
                    .iter_mut()
                    .for_each(|v| *v += sigma * mu),
                Cone::SecondOrder(st, _) => ds_comb[st] += sigma * mu,
            }
        }
        let (dx, ds, dz) = direction(&ds_comb);
        let alpha = (STEP_FRACTION * longest(&ds, &dz, f64::INFINITY)).min(1.0);
        if alpha.is_nan() || alpha <= 1e-10 {
            return Err(iteration + 1);
        }
        for (v, d) in x.iter_mut().zip(&dx) {
            *v += alpha * d;
        }
        for (v, d) in s.iter_mut().zip(&ds) {
            *v += alpha * d;
        }
        for (v, d) in z.iter_mut().zip(&dz) {
            *v += alpha * d;
        }
    }
    Err(max_iterations)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Nesterov–Todd scaling of a second-order cone maps `z` and `s` to the same point:
    /// `W z = W⁻¹ s = λ`, and `W⁻¹ W` is the identity.
    #[test]
    fn the_nt_scaling_maps_s_and_z_to_the_same_point() {
        let cones = Cones::new(&[
            SupportedConeT::SecondOrderConeT(4),
            SupportedConeT::NonnegativeConeT(2),
        ])
        .unwrap();
        let s = [2.0, 0.3, -0.5, 1.1, 0.7, 2.0];
        let z = [1.5, -0.2, 0.4, 0.9, 3.0, 0.1];
        let w = Scaling::new(&cones, &s, &z).unwrap();
        let wz = w.apply(&cones, &z, false);
        let wis = w.apply(&cones, &s, true);
        for (a, b) in wz.iter().zip(&wis) {
            assert!((a - b).abs() < 1e-12, "{wz:?} vs {wis:?}");
        }
        let u = [0.3, -1.0, 2.0, 0.5, 1.0, -2.0];
        let back = w.apply(&cones, &w.apply(&cones, &u, false), true);
        for (a, b) in back.iter().zip(&u) {
            assert!((a - b).abs() < 1e-12);
        }
        // λ \ (λ ∘ u) = u.
        let lu = product(&cones, &wz, &u);
        let q = quotient(&cones, &wz, &lu);
        for (a, b) in q.iter().zip(&u) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
    }

    /// The step to a second-order cone's boundary lands on it.
    #[test]
    fn the_step_to_the_boundary_lands_on_it() {
        let cones = Cones::new(&[SupportedConeT::SecondOrderConeT(3)]).unwrap();
        let u = [2.0, 0.5, 0.5];
        let du = [-1.0, 1.0, 0.0];
        let a = step_to_boundary(&cones, &u, &du, f64::INFINITY);
        let v: Vec<f64> = u.iter().zip(&du).map(|(x, d)| x + a * d).collect();
        assert!(soc_det(&v).abs() < 1e-12 && v[0] > 0.0, "{a} {v:?}");
    }
}
