//! Reference trajectories `y*(t)` with analytic derivatives and a global jerk bound (which
//! the firmware's sound tube step needs, see [`firmware_core::reference::ReferenceBounds`]),
//! and bandwidth profiles `α(t)` within `[α_lo, α_hi]` with `|α̇| ≤ v_max`.

use firmware_core::reference::Reference;
use nalgebra::SVector;

use crate::Error;

/// A smooth reference with a known bound on its third derivative.
pub trait Trajectory<const M: usize>: Sync {
    /// `(y*, ẏ*, ÿ*)` at `t`.
    fn sample(&self, t: f64) -> Reference<f64, M>;
    /// A bound of `|d³y*/dt³|` valid for all `t`.
    fn jerk_bound(&self) -> SVector<f64, M>;
}

/// One minimum-jerk move of every output from `from` to `to` over `[t0, t1]`:
/// `y = from + Δ (10τ³ − 15τ⁴ + 6τ⁵)`, `τ = (t − t0)/(t1 − t0)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerkMove<const M: usize> {
    /// Start time.
    pub t0: f64,
    /// End time (`> t0`).
    pub t1: f64,
    /// Start value.
    pub from: SVector<f64, M>,
    /// End value.
    pub to: SVector<f64, M>,
}

/// A sequence of minimum-jerk moves with holds in between (rest before the first move,
/// hold after the last).
#[derive(Clone, Debug, PartialEq)]
pub struct MinJerkSteps<const M: usize> {
    moves: Vec<MinJerkMove<M>>,
    start: SVector<f64, M>,
}

impl<const M: usize> MinJerkSteps<M> {
    /// Moves must be sorted, non-overlapping, each `t1 > t0`, each starting where the
    /// previous ended.
    pub fn new(start: SVector<f64, M>, moves: Vec<MinJerkMove<M>>) -> Result<Self, Error> {
        let mut at = start;
        let mut time = f64::NEG_INFINITY;
        for (i, m) in moves.iter().enumerate() {
            if !(m.t0.is_finite() && m.t1.is_finite()) || m.t1 <= m.t0 || m.t0 < time {
                return Err(Error::InvalidInput(format!(
                    "move {i}: times must satisfy t1 > t0 >= previous t1"
                )));
            }
            if (m.from - at).norm() > 1e-12 {
                return Err(Error::InvalidInput(format!(
                    "move {i}: starts away from the previous end"
                )));
            }
            at = m.to;
            time = m.t1;
        }
        Ok(Self { moves, start })
    }

    /// SPEC §8's wing-rock roll manoeuvre: 0 → 30° over [1, 3] s, 30° → −30° over
    /// [5, 8] s, −30° → 0 over [9, 11] s (then hold; the scenario ends at 12 s).
    pub fn wing_rock_roll() -> MinJerkSteps<1> {
        let deg = std::f64::consts::PI / 180.0;
        let v = |a: f64| SVector::<f64, 1>::new(a * deg);
        MinJerkSteps {
            start: v(0.0),
            moves: vec![
                MinJerkMove {
                    t0: 1.0,
                    t1: 3.0,
                    from: v(0.0),
                    to: v(30.0),
                },
                MinJerkMove {
                    t0: 5.0,
                    t1: 8.0,
                    from: v(30.0),
                    to: v(-30.0),
                },
                MinJerkMove {
                    t0: 9.0,
                    t1: 11.0,
                    from: v(-30.0),
                    to: v(0.0),
                },
            ],
        }
    }
}

impl<const M: usize> Trajectory<M> for MinJerkSteps<M> {
    fn sample(&self, t: f64) -> Reference<f64, M> {
        let mut y = self.start;
        for m in &self.moves {
            if t < m.t0 {
                break;
            }
            let dur = m.t1 - m.t0;
            let delta = m.to - m.from;
            if t >= m.t1 {
                y = m.to;
                continue;
            }
            let s = (t - m.t0) / dur;
            let (s2, s3) = (s * s, s * s * s);
            let pos = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2;
            let vel = (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2) / dur;
            let acc = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (dur * dur);
            return Reference::new(m.from + delta * pos, delta * vel, delta * acc);
        }
        Reference::hold(y)
    }
    fn jerk_bound(&self) -> SVector<f64, M> {
        // |jerk| = |Δ|/T³ |60 − 360τ + 360τ²| ≤ 60 |Δ|/T³.
        self.moves
            .iter()
            .fold(SVector::zeros(), |acc: SVector<f64, M>, m| {
                let dur = m.t1 - m.t0;
                acc.zip_map(
                    &((m.to - m.from).abs() * (60.0 / (dur * dur * dur))),
                    f64::max,
                )
            })
    }
}

/// `y*_i(t) = c_i + Σ_k A_ik sin(ω_k t + ϕ_ik)`: a smooth random reference.
#[derive(Clone, Debug, PartialEq)]
pub struct SumOfSines<const M: usize> {
    /// Offset `c`.
    pub offset: SVector<f64, M>,
    /// Components `(A, ω, ϕ)`.
    pub components: Vec<(SVector<f64, M>, f64, SVector<f64, M>)>,
}

impl<const M: usize> Trajectory<M> for SumOfSines<M> {
    fn sample(&self, t: f64) -> Reference<f64, M> {
        let mut r = Reference::hold(self.offset);
        for (a, w, p) in &self.components {
            let arg = p.map(|p| w * t + p);
            r.y += a.component_mul(&arg.map(f64::sin));
            r.ydot += a.component_mul(&arg.map(f64::cos)) * *w;
            r.yddot -= a.component_mul(&arg.map(f64::sin)) * (w * w);
        }
        r
    }
    fn jerk_bound(&self) -> SVector<f64, M> {
        self.components
            .iter()
            .fold(SVector::zeros(), |acc, (a, w, _)| {
                acc + a.abs() * w.abs().powi(3)
            })
    }
}

/// A bandwidth schedule `α(t)`.
pub trait BandwidthProfile<const M: usize>: Sync {
    /// `α(t)`.
    fn at(&self, t: f64) -> SVector<f64, M>;
}

/// `α(t)` linear between knots (a plan's bandwidth), held beyond the ends.
#[derive(Clone, Debug, PartialEq)]
pub struct PiecewiseLinearAlpha<const M: usize> {
    t: Vec<f64>,
    alpha: Vec<SVector<f64, M>>,
}

impl<const M: usize> PiecewiseLinearAlpha<M> {
    /// Knots `(t_k, α_k)`, `t` strictly increasing and as long as `alpha`.
    pub fn new(t: Vec<f64>, alpha: Vec<SVector<f64, M>>) -> Result<Self, Error> {
        if t.len() != alpha.len() || t.is_empty() {
            return Err(Error::InvalidInput(
                "need as many knot times as bandwidth values, at least one".into(),
            ));
        }
        if t.windows(2).any(|w| w[1] <= w[0]) {
            return Err(Error::InvalidInput("knot times must increase".into()));
        }
        Ok(Self { t, alpha })
    }
}

impl<const M: usize> BandwidthProfile<M> for PiecewiseLinearAlpha<M> {
    fn at(&self, t: f64) -> SVector<f64, M> {
        let k = self.t.partition_point(|tk| *tk <= t);
        match (k.checked_sub(1), self.t.get(k)) {
            (None, _) => self.alpha[0],
            (Some(i), None) => self.alpha[i],
            (Some(i), Some(t1)) => {
                let s = (t - self.t[i]) / (t1 - self.t[i]);
                self.alpha[i] + (self.alpha[i + 1] - self.alpha[i]) * s
            }
        }
    }
}

/// `α_i(t) = mean_i + amp_i sin(ω_i t + ϕ_i)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlphaProfile<const M: usize> {
    /// Mean.
    pub mean: SVector<f64, M>,
    /// Amplitude (`≥ 0`).
    pub amplitude: SVector<f64, M>,
    /// Angular frequency.
    pub omega: SVector<f64, M>,
    /// Phase.
    pub phase: SVector<f64, M>,
}

impl<const M: usize> AlphaProfile<M> {
    /// A constant bandwidth.
    pub fn constant(alpha: SVector<f64, M>) -> Self {
        Self {
            mean: alpha,
            amplitude: SVector::zeros(),
            omega: SVector::zeros(),
            phase: SVector::zeros(),
        }
    }
    /// `α(t)`.
    pub fn at(&self, t: f64) -> SVector<f64, M> {
        SVector::from_fn(|i, _| {
            self.mean[i] + self.amplitude[i] * (self.omega[i] * t + self.phase[i]).sin()
        })
    }
    /// `true` when `α(t) ∈ [lo, hi]` and `|α̇| ≤ rate_max` for all `t`.
    pub fn within(&self, lo: f64, hi: f64, rate_max: f64) -> bool {
        (0..M).all(|i| {
            let a = self.amplitude[i].abs();
            self.mean[i] - a >= lo && self.mean[i] + a <= hi && a * self.omega[i].abs() <= rate_max
        })
    }
}

impl<const M: usize> BandwidthProfile<M> for AlphaProfile<M> {
    fn at(&self, t: f64) -> SVector<f64, M> {
        AlphaProfile::at(self, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives<const M: usize>(traj: &impl Trajectory<M>, t_end: f64) {
        let h = 1e-5;
        let jerk = traj.jerk_bound();
        let mut t = 0.0;
        while t < t_end {
            let (a, b) = (traj.sample(t), traj.sample(t + h));
            let fd_v = (b.y - a.y) / h;
            let fd_a = (b.ydot - a.ydot) / h;
            let fd_j = (b.yddot - a.yddot) / h;
            for i in 0..M {
                assert!((fd_v[i] - a.ydot[i]).abs() < 1e-3, "velocity at {t}");
                assert!((fd_a[i] - a.yddot[i]).abs() < 1e-3, "acceleration at {t}");
                assert!(
                    fd_j[i].abs() <= jerk[i] * (1.0 + 1e-3) + 1e-6,
                    "jerk bound at {t}"
                );
            }
            t += 0.01;
        }
    }

    #[test]
    fn min_jerk_roll_has_consistent_derivatives_and_jerk_bound() {
        let r = MinJerkSteps::<1>::wing_rock_roll();
        check_derivatives(&r, 12.0);
        assert!((r.sample(4.0).y.x - 30f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn sum_of_sines_has_consistent_derivatives_and_jerk_bound() {
        let r = SumOfSines::<2> {
            offset: SVector::<f64, 2>::new(1.0, -1.0),
            components: vec![
                (
                    SVector::<f64, 2>::new(0.5, 0.2),
                    1.3,
                    SVector::<f64, 2>::new(0.1, 2.0),
                ),
                (
                    SVector::<f64, 2>::new(0.1, 0.3),
                    0.4,
                    SVector::<f64, 2>::new(1.0, 0.0),
                ),
            ],
        };
        check_derivatives(&r, 10.0);
    }
}

/// A piecewise-cubic reference through knots `(t_k, y_k, ẏ_k, ÿ_k)` with constant jerk
/// `(ÿ_{k+1} − ÿ_k)/Δt_k` on each interval (C² — the planner's nominal trajectory); before
/// the first knot it is the first cubic, after the last it keeps the last acceleration.
#[derive(Clone, Debug, PartialEq)]
pub struct CubicSpline<const M: usize> {
    t: Vec<f64>,
    y: Vec<SVector<f64, M>>,
    ydot: Vec<SVector<f64, M>>,
    yddot: Vec<SVector<f64, M>>,
    jerk: SVector<f64, M>,
}

impl<const M: usize> CubicSpline<M> {
    /// Knots with strictly increasing times. Each interval is the cubic from its start knot
    /// with the interval's constant jerk, so the knots should be consistent
    /// (`y_{k+1} = y_k + ẏ_kΔ + (2ÿ_k + ÿ_{k+1})Δ²/6`, `ẏ_{k+1} = ẏ_k + (ÿ_k + ÿ_{k+1})Δ/2`), as the
    /// planner's discretisation makes them.
    pub fn new(
        t: Vec<f64>,
        y: Vec<SVector<f64, M>>,
        ydot: Vec<SVector<f64, M>>,
        yddot: Vec<SVector<f64, M>>,
    ) -> Result<Self, Error> {
        let n = t.len();
        if n < 2 || y.len() != n || ydot.len() != n || yddot.len() != n {
            return Err(Error::InvalidInput(
                "a spline needs at least two knots with y, ydot, yddot each".into(),
            ));
        }
        if t.windows(2)
            .any(|w| !w[0].is_finite() || !w[1].is_finite() || w[1] <= w[0])
        {
            return Err(Error::InvalidInput("knot times must increase".into()));
        }
        let jerk = (0..n - 1).fold(SVector::zeros(), |acc: SVector<f64, M>, k| {
            acc.zip_map(
                &((yddot[k + 1] - yddot[k]).abs() / (t[k + 1] - t[k])),
                f64::max,
            )
        });
        Ok(Self {
            t,
            y,
            ydot,
            yddot,
            jerk,
        })
    }
}

impl<const M: usize> Trajectory<M> for CubicSpline<M> {
    fn sample(&self, t: f64) -> Reference<f64, M> {
        let last = self.t.len() - 1;
        let k = self
            .t
            .partition_point(|tk| *tk <= t)
            .saturating_sub(1)
            .min(last - 1);
        let tau = (t - self.t[k]).clamp(0.0, self.t[k + 1] - self.t[k]);
        if t >= self.t[last] {
            // Beyond the last knot: constant acceleration (zero jerk, inside the bound).
            let tau = t - self.t[last];
            let (p, v, a) = (self.y[last], self.ydot[last], self.yddot[last]);
            return Reference::new(p + v * tau + a * (tau * tau / 2.0), v + a * tau, a);
        }
        let j = (self.yddot[k + 1] - self.yddot[k]) / (self.t[k + 1] - self.t[k]);
        let (a, v, p) = (self.yddot[k], self.ydot[k], self.y[k]);
        Reference::new(
            p + v * tau + a * (tau * tau / 2.0) + j * (tau * tau * tau / 6.0),
            v + a * tau + j * (tau * tau / 2.0),
            a + j * tau,
        )
    }
    fn jerk_bound(&self) -> SVector<f64, M> {
        self.jerk
    }
}
