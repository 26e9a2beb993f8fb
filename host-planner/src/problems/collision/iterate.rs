//! The SCP's decision ([`Iterate`]): the nominal trajectory and bandwidth on the knots, and
//! the dynamics it must meet between them.
//!
//! The acceleration is linear between knots, so the reference is a C² cubic spline whose
//! jerk is known, and the knots meet the exact rows
//!
//! ```text
//! r_{k+1} = r_k + Δt v_k + Δt²(2a_k + a_{k+1})/6,   v_{k+1} = v_k + Δt (a_k + a_{k+1})/2.
//! ```

use nalgebra::SVector;

/// A nominal trajectory with its bandwidth on the knots.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate<const M: usize> {
    /// Positions.
    pub r: Vec<SVector<f64, M>>,
    /// Velocities.
    pub v: Vec<SVector<f64, M>>,
    /// Accelerations.
    pub a: Vec<SVector<f64, M>>,
    /// Bandwidths.
    pub alpha: Vec<SVector<f64, M>>,
    /// The knot spacing `Δt = t_f/N` (s): a decision of the minimum-time problem.
    pub dt: f64,
}

impl<const M: usize> Iterate<M> {
    /// The knot times `kΔt`.
    pub fn times(&self) -> Vec<f64> {
        (0..self.r.len()).map(|k| k as f64 * self.dt).collect()
    }

    /// The horizon `t_f = NΔt`.
    pub fn t_final(&self) -> f64 {
        (self.r.len().saturating_sub(1)) as f64 * self.dt
    }

    /// The knots from `k` on, as an iterate of their own (clock restarted at knot `k`): the
    /// warm start of a re-plan from knot `k` of a flown plan.
    pub fn from_knot(&self, k: usize) -> Iterate<M> {
        Iterate {
            r: self.r[k..].to_vec(),
            v: self.v[k..].to_vec(),
            a: self.a[k..].to_vec(),
            alpha: self.alpha[k..].to_vec(),
            dt: self.dt,
        }
    }

    /// `self + τ (other − self)`: on the segment between two iterates. The dynamics and
    /// boundary rows of the subproblem are linear, so a point between two of their
    /// solutions satisfies them too.
    pub(super) fn towards(&self, other: &Self, tau: f64) -> Self {
        let mix = |a: &[SVector<f64, M>], b: &[SVector<f64, M>]| -> Vec<SVector<f64, M>> {
            a.iter().zip(b).map(|(x, y)| x + (y - x) * tau).collect()
        };
        Iterate {
            r: mix(&self.r, &other.r),
            v: mix(&self.v, &other.v),
            a: mix(&self.a, &other.a),
            alpha: mix(&self.alpha, &other.alpha),
            dt: self.dt + (other.dt - self.dt) * tau,
        }
    }

    /// `Σ |r_{k+1} − r_k − Δt v_k − Δt²(2a_k + a_{k+1})/6| + |v_{k+1} − v_k − Δt(a_k + a_{k+1})/2|`
    /// (componentwise): zero for a subproblem solution at a fixed horizon (the rows are
    /// linear); with a free horizon the rows are linearised in `Δt`, and what the step leaves
    /// of them is a violation like any other (SCvx's virtual control, priced by the merit).
    pub fn dynamics_defect(&self) -> f64 {
        let dt = self.dt;
        (0..self.r.len().saturating_sub(1))
            .map(|k| {
                let dr = self.r[k + 1]
                    - self.r[k]
                    - self.v[k] * dt
                    - (self.a[k] * 2.0 + self.a[k + 1]) * (dt * dt / 6.0);
                let dv = self.v[k + 1] - self.v[k] - (self.a[k] + self.a[k + 1]) * (dt / 2.0);
                dr.abs().sum() + dv.abs().sum()
            })
            .sum()
    }

    /// The spline through the iterate's positions at its own knot spacing: velocities and
    /// accelerations re-derived from the exact dynamics rows and the boundary data (`r_0`,
    /// `v_0`, `r_N`, `v_N`; with `fixed_a0` the first acceleration is kept and the position
    /// of knot 1 re-derived instead), per axis a `2N × 2N` linear solve. The iterate itself
    /// when it is consistent already (defect ≤ `1e-12`) or when the solve fails.
    pub fn consistent(self, fixed_a0: bool) -> Self {
        if self.dynamics_defect() <= 1e-12 {
            return self;
        }
        let n = self.r.len() - 1;
        if n < 2 && fixed_a0 {
            return self;
        }
        let t = self.dt;
        let mut out = self.clone();
        for i in 0..M {
            // Unknowns: v_1..v_{N-1} (N−1), a_0..a_N (N+1), or with a_0 fixed a_1..a_N and r_1.
            let nv = n - 1;
            let col_v = |k: usize| k - 1;
            let col_a = |k: usize| if fixed_a0 { nv + k - 1 } else { nv + k };
            let col_r1 = nv + n;
            let mut m = nalgebra::DMatrix::<f64>::zeros(2 * n, 2 * n);
            let mut b = nalgebra::DVector::<f64>::zeros(2 * n);
            for k in 0..n {
                let (e1, e2) = (2 * k, 2 * k + 1);
                // r_{k+1} − r_k − T v_k − T²(2a_k + a_{k+1})/6 = 0
                let mut rhs1 = 0.0;
                for (kk, sign) in [(k + 1, 1.0), (k, -1.0)] {
                    if fixed_a0 && kk == 1 {
                        m[(e1, col_r1)] += sign;
                    } else {
                        rhs1 -= sign * self.r[kk][i];
                    }
                }
                // v_{k+1} − v_k − T(a_k + a_{k+1})/2 = 0
                let mut rhs2 = 0.0;
                for (kk, cv1, cv2) in [(k, -t, -1.0), (k + 1, 0.0, 1.0)] {
                    if kk == 0 || kk == n {
                        let v = self.v[kk][i];
                        rhs1 -= cv1 * v;
                        rhs2 -= cv2 * v;
                    } else {
                        m[(e1, col_v(kk))] += cv1;
                        m[(e2, col_v(kk))] += cv2;
                    }
                }
                for (kk, ca1, ca2) in [(k, -t * t / 3.0, -t / 2.0), (k + 1, -t * t / 6.0, -t / 2.0)]
                {
                    if fixed_a0 && kk == 0 {
                        rhs1 -= ca1 * self.a[0][i];
                        rhs2 -= ca2 * self.a[0][i];
                    } else {
                        m[(e1, col_a(kk))] += ca1;
                        m[(e2, col_a(kk))] += ca2;
                    }
                }
                b[e1] = rhs1;
                b[e2] = rhs2;
            }
            let Some(x) = m.lu().solve(&b) else {
                return self;
            };
            if x.iter().any(|v| !v.is_finite()) {
                return self;
            }
            for k in 1..n {
                out.v[k][i] = x[col_v(k)];
            }
            for k in usize::from(fixed_a0)..=n {
                out.a[k][i] = x[col_a(k)];
            }
            if fixed_a0 {
                out.r[1][i] = x[col_r1];
            }
        }
        out
    }
}
